//! Where the head readings come from: the scripted simulator, a serial microcontroller, or
//! a CSV recording. Every source is polled with the current time and appends what arrived
//! to a list of [`SourceEvent`]s; none of them decides anything about commands.

use std::io::Read;
use std::time::Duration;

use crate::csv::CsvReplay;
use crate::protocol::{FrameError, HeadLineParser, ParseEvent, SequenceGap, SequenceTracker};
use crate::sim::HeadSimulator;

const NS_PER_S: f64 = 1e9;

/// Something a source had to report instead of (or besides) a reading.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SourceProblem {
    /// A line from the microcontroller was not a valid reading.
    #[error("bad line from the head sensor: {0}")]
    Frame(FrameError),
    /// Readings were lost on the line.
    #[error("sequence gap: expected {}, got {} ({} readings missing)", .0.expected, .0.found, .0.missing)]
    Gap(SequenceGap),
    /// The serial link failed; the source tries to reopen it.
    #[error("serial link {port}: {message}")]
    Link {
        /// the device
        port: String,
        /// what went wrong
        message: String,
    },
}

/// What a source delivered.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    /// A reading of the `[pitch, roll]` voltages taken at `stamp_ns`.
    Reading {
        /// when it was taken (or arrived), CLOCK_MONOTONIC ns
        stamp_ns: u64,
        /// `[pitch, roll]`, V
        voltage_v: [f64; 2],
    },
    /// A problem at `stamp_ns`.
    Problem {
        /// when, CLOCK_MONOTONIC ns
        stamp_ns: u64,
        /// what
        problem: SourceProblem,
    },
}

/// A source of head readings.
pub trait HeadSource: std::fmt::Debug {
    /// Appends what arrived up to `now_ns` to `out`.
    fn poll(&mut self, now_ns: u64, out: &mut Vec<SourceEvent>);
    /// Short name for logs.
    fn name(&self) -> &'static str;
    /// Whether the source will never deliver again (a finished recording).
    fn finished(&self) -> bool {
        false
    }
}

fn scenario_s(now_ns: u64, start_ns: u64) -> f64 {
    if now_ns >= start_ns {
        (now_ns - start_ns) as f64 / NS_PER_S
    } else {
        -((start_ns - now_ns) as f64 / NS_PER_S)
    }
}

/// The scripted head, sampled at a fixed rate on scenario time.
#[derive(Debug)]
pub struct SimSource {
    sim: HeadSimulator,
    run_start_ns: u64,
    period_ns: u64,
    next_ns: Option<u64>,
}

impl SimSource {
    /// Samples `sim` every `period_ns` (at least 1 ms); scenario time 0 is `run_start_ns`.
    pub fn new(sim: HeadSimulator, run_start_ns: u64, period_ns: u64) -> Self {
        Self {
            sim,
            run_start_ns,
            period_ns: period_ns.max(1_000_000),
            next_ns: None,
        }
    }
}

impl HeadSource for SimSource {
    fn poll(&mut self, now_ns: u64, out: &mut Vec<SourceEvent>) {
        let mut next = self.next_ns.unwrap_or(now_ns);
        // After a stall, catch up a few samples, then skip to now (a real sensor's readings
        // of the stall would be gone too).
        if now_ns.saturating_sub(next) > 10 * self.period_ns {
            next = now_ns;
        }
        while next <= now_ns {
            if let Some(voltage_v) = self.sim.sample(scenario_s(next, self.run_start_ns)) {
                out.push(SourceEvent::Reading {
                    stamp_ns: next,
                    voltage_v,
                });
            }
            next += self.period_ns;
        }
        self.next_ns = Some(next);
    }

    fn name(&self) -> &'static str {
        "sim"
    }
}

/// A CSV recording replayed on scenario time; each reading carries its recorded time.
#[derive(Debug)]
pub struct CsvSource {
    replay: CsvReplay,
    run_start_ns: u64,
}

impl CsvSource {
    /// Replays `replay`; scenario time 0 is `run_start_ns`.
    pub fn new(replay: CsvReplay, run_start_ns: u64) -> Self {
        Self {
            replay,
            run_start_ns,
        }
    }
}

impl HeadSource for CsvSource {
    fn poll(&mut self, now_ns: u64, out: &mut Vec<SourceEvent>) {
        let start = self.run_start_ns;
        for row in self.replay.due(scenario_s(now_ns, start)) {
            out.push(SourceEvent::Reading {
                stamp_ns: start.saturating_add((row.t_s * NS_PER_S) as u64),
                voltage_v: row.voltage_v,
            });
        }
    }

    fn name(&self) -> &'static str {
        "csv"
    }

    fn finished(&self) -> bool {
        self.replay.finished()
    }
}

/// Opening the serial device failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot open the head sensor's serial port {port} at {baud} Bd: {source}")]
pub struct SerialOpenError {
    /// the device
    pub port: String,
    /// the baud rate
    pub baud: u32,
    /// why
    pub source: serialport::Error,
}

/// How often a lost serial link is reopened.
pub const REOPEN_PERIOD_NS: u64 = 1_000_000_000;
/// At most this many bytes are read per poll (a flood cannot starve the loop).
const MAX_READ_PER_POLL: usize = 8 * 1024;

/// The microcontroller on a serial port, streaming `$HEAD` lines
/// ([`crate::protocol`]). Readings are stamped when they arrive. When the link fails the
/// source reports it, delivers nothing (so the stream goes lost) and reopens the port
/// every [`REOPEN_PERIOD_NS`].
pub struct SerialSource {
    port_name: String,
    baud: u32,
    port: Option<Box<dyn serialport::SerialPort>>,
    parser: HeadLineParser,
    sequence: SequenceTracker,
    next_open_ns: u64,
    buf: Vec<u8>,
    events: Vec<ParseEvent>,
}

impl std::fmt::Debug for SerialSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialSource")
            .field("port", &self.port_name)
            .field("baud", &self.baud)
            .field("open", &self.port.is_some())
            .finish_non_exhaustive()
    }
}

fn open_port(port: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, SerialOpenError> {
    // 8N1, no flow control (the defaults); reads never block: the loop polls.
    serialport::new(port, baud)
        .timeout(Duration::ZERO)
        .open()
        .map_err(|source| SerialOpenError {
            port: port.to_owned(),
            baud,
            source,
        })
}

impl SerialSource {
    /// Opens the port; it must exist at start (a wrong device name fails loudly).
    pub fn open(port: &str, baud: u32) -> Result<Self, SerialOpenError> {
        let opened = open_port(port, baud)?;
        Ok(Self {
            port_name: port.to_owned(),
            baud,
            port: Some(opened),
            parser: HeadLineParser::new(),
            sequence: SequenceTracker::new(),
            next_open_ns: 0,
            buf: vec![0; 1024],
            events: Vec::new(),
        })
    }

    /// Whether the port is open now.
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    fn link_failed(&mut self, now_ns: u64, message: String, out: &mut Vec<SourceEvent>) {
        self.port = None;
        self.next_open_ns = now_ns.saturating_add(REOPEN_PERIOD_NS);
        out.push(SourceEvent::Problem {
            stamp_ns: now_ns,
            problem: SourceProblem::Link {
                port: self.port_name.clone(),
                message,
            },
        });
    }
}

impl HeadSource for SerialSource {
    fn poll(&mut self, now_ns: u64, out: &mut Vec<SourceEvent>) {
        if self.port.is_none() && now_ns >= self.next_open_ns {
            match open_port(&self.port_name, self.baud) {
                Ok(p) => {
                    tracing::info!(port = %self.port_name, "head sensor's serial port reopened");
                    self.port = Some(p);
                    self.parser = HeadLineParser::new();
                    self.sequence.reset();
                }
                Err(e) => {
                    tracing::debug!(error = %e, "head sensor's serial port still unavailable");
                    self.next_open_ns = now_ns.saturating_add(REOPEN_PERIOD_NS);
                }
            }
        }
        let mut read_total = 0;
        while read_total < MAX_READ_PER_POLL {
            let Some(port) = self.port.as_mut() else {
                break;
            };
            match port.read(&mut self.buf) {
                Ok(0) => {
                    self.link_failed(now_ns, "end of file".into(), out);
                    break;
                }
                Ok(n) => {
                    read_total += n;
                    self.parser.feed(&self.buf[..n], &mut self.events);
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => break,
                Err(e) => {
                    self.link_failed(now_ns, e.to_string(), out);
                    break;
                }
            }
        }
        for event in self.events.drain(..) {
            match event {
                ParseEvent::Frame(frame) => {
                    if let Some(gap) = self.sequence.observe(frame.seq) {
                        out.push(SourceEvent::Problem {
                            stamp_ns: now_ns,
                            problem: SourceProblem::Gap(gap),
                        });
                    }
                    out.push(SourceEvent::Reading {
                        stamp_ns: now_ns,
                        voltage_v: frame.voltages_v(),
                    });
                }
                ParseEvent::Error(e) => out.push(SourceEvent::Problem {
                    stamp_ns: now_ns,
                    problem: SourceProblem::Frame(e),
                }),
            }
        }
    }

    fn name(&self) -> &'static str {
        "serial"
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::calibration::HeadCalibration;
    use crate::csv::CsvRow;
    use crate::sim::{Dropout, HeadScript, HeadSegment};

    const MS: u64 = 1_000_000;

    #[test]
    fn sim_samples_at_its_rate_on_scenario_time_and_skips_dropouts() {
        let script = HeadScript {
            noise_v: 0.0,
            segments: vec![HeadSegment {
                start_s: 1.0,
                duration_s: 1.0,
                pitch_deg: 0.0,
                roll_deg: 90.0,
                ramp_s: 0.0,
            }],
            dropouts: vec![Dropout {
                start_s: 3.0,
                duration_s: 1.0,
            }],
            ..HeadScript::default()
        };
        let sim = HeadSimulator::new(script, HeadCalibration::default().sensor_model());
        let start = 10_000 * MS;
        let mut src = SimSource::new(sim, start, 20 * MS);
        let mut out = Vec::new();
        src.poll(start + 1_500 * MS, &mut out);
        assert_eq!(out.len(), 1, "the first poll samples once");
        src.poll(start + 1_560 * MS, &mut out);
        assert_eq!(out.len(), 4);
        for e in &out {
            let SourceEvent::Reading { voltage_v, .. } = e else {
                panic!("{e:?}")
            };
            assert!((voltage_v[1] - 4.2).abs() < 1e-9, "{voltage_v:?}");
        }
        out.clear();
        src.poll(start + 3_500 * MS, &mut out); // a stall: skipped to now, inside the dropout
        assert!(out.is_empty(), "{out:?}");
        src.poll(start + 4_100 * MS, &mut out);
        assert!(!out.is_empty());
        assert!(!src.finished());
    }

    #[test]
    fn csv_replays_rows_with_their_recorded_stamps_and_finishes() {
        let rows = vec![
            CsvRow {
                t_s: 0.5,
                voltage_v: [2.5, 2.5],
            },
            CsvRow {
                t_s: 0.52,
                voltage_v: [2.6, 2.5],
            },
        ];
        let start = 5_000 * MS;
        let mut src = CsvSource::new(CsvReplay::new(rows), start);
        let mut out = Vec::new();
        src.poll(start + 100 * MS, &mut out);
        assert!(out.is_empty());
        src.poll(start + 600 * MS, &mut out);
        assert_eq!(
            out,
            vec![
                SourceEvent::Reading {
                    stamp_ns: start + 500 * MS,
                    voltage_v: [2.5, 2.5]
                },
                SourceEvent::Reading {
                    stamp_ns: start + 520 * MS,
                    voltage_v: [2.6, 2.5]
                },
            ]
        );
        assert!(src.finished());
    }

    #[test]
    fn a_missing_serial_port_fails_to_open_naming_it() {
        let err = SerialSource::open("/nonexistent/tty-head", 115_200).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/tty-head"), "{err}");
    }
}
