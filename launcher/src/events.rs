//! The events log: one JSON object per line, `mono_ns` = CLOCK_MONOTONIC nanoseconds.
//! Tests and benchmarks read it while the run goes on, so every line is flushed.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde_json::{json, Map, Value};

/// Writes events to a file (when one was given) and mirrors important ones to tracing.
#[derive(Debug)]
pub struct EventLog {
    out: Option<BufWriter<File>>,
    failed: bool,
}

impl EventLog {
    /// An events log at `path`, or a log that only traces when `None`.
    pub fn open(path: Option<&Path>) -> std::io::Result<Self> {
        let out = match path {
            Some(p) => Some(BufWriter::new(File::create(p)?)),
            None => None,
        };
        Ok(Self { out, failed: false })
    }

    /// Writes `{"mono_ns": now, "event": kind, ...fields}`.
    pub fn emit(&mut self, now_ns: u64, kind: &str, fields: Value) {
        let mut obj = Map::new();
        obj.insert("mono_ns".into(), json!(now_ns));
        obj.insert("event".into(), json!(kind));
        if let Value::Object(extra) = fields {
            obj.extend(extra);
        }
        let line = Value::Object(obj);
        tracing::debug!(%line, "event");
        if let Some(out) = &mut self.out {
            let r = writeln!(out, "{line}").and_then(|()| out.flush());
            if let Err(e) = r {
                if !self.failed {
                    tracing::error!(error = %e, "events log write failed; further events are lost");
                    self.failed = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_json_lines() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("e.jsonl");
        let mut log = EventLog::open(Some(&path)).expect("open");
        log.emit(
            5,
            "service_started",
            json!({"service": "capture", "pid": 7}),
        );
        log.emit(9, "swap_done", json!({}));
        let text = std::fs::read_to_string(&path).expect("read");
        let lines: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).expect("json"))
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["mono_ns"], 5);
        assert_eq!(lines[0]["event"], "service_started");
        assert_eq!(lines[0]["pid"], 7);
        assert_eq!(lines[1]["event"], "swap_done");
    }
}
