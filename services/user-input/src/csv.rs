//! Replay of a recorded head stream from CSV.
//!
//! ```text
//! t_s,voltage_pitch_v,voltage_roll_v
//! 0.00,2.501,2.498
//! 0.02,2.503,2.512
//! ```
//!
//! The first line is the header, exactly these three names. `t_s` is scenario time (from
//! the run's start), strictly increasing. Blank lines and lines starting with `#` are
//! skipped. Every error names the line.

use std::path::Path;

/// The header line a recording must start with.
pub const CSV_HEADER: &str = "t_s,voltage_pitch_v,voltage_roll_v";

/// One recorded reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvRow {
    /// scenario time, s
    pub t_s: f64,
    /// `[pitch, roll]` voltages, V
    pub voltage_v: [f64; 2],
}

/// A recording could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file could not be read.
    #[error("head recording {path}: {source}")]
    Io {
        /// the file
        path: std::path::PathBuf,
        /// why
        source: std::io::Error,
    },
    /// The first line is not the header.
    #[error("{origin}:1: header is {found:?}, expected {CSV_HEADER:?}")]
    Header {
        /// the file or a label
        origin: String,
        /// the first line
        found: String,
    },
    /// A line does not have three fields.
    #[error("{origin}:{line}: {count} fields, expected 3 ({CSV_HEADER}): {text:?}")]
    FieldCount {
        /// the file or a label
        origin: String,
        /// line number, from 1
        line: usize,
        /// fields found
        count: usize,
        /// the line
        text: String,
    },
    /// A field is not a finite number.
    #[error("{origin}:{line}: {column} = {text:?} is not a finite number")]
    Number {
        /// the file or a label
        origin: String,
        /// line number, from 1
        line: usize,
        /// the column's name
        column: &'static str,
        /// the field's text
        text: String,
    },
    /// Time does not increase.
    #[error("{origin}:{line}: t_s = {t_s} does not come after the previous line's {previous_t_s}")]
    NotIncreasing {
        /// the file or a label
        origin: String,
        /// line number, from 1
        line: usize,
        /// this line's time
        t_s: f64,
        /// the previous line's time
        previous_t_s: f64,
    },
    /// A time before the run's start.
    #[error("{origin}:{line}: t_s = {t_s} must be >= 0")]
    Negative {
        /// the file or a label
        origin: String,
        /// line number, from 1
        line: usize,
        /// the time
        t_s: f64,
    },
    /// No reading at all.
    #[error("{origin}: no readings after the header")]
    Empty {
        /// the file or a label
        origin: String,
    },
}

const COLUMNS: [&str; 3] = ["t_s", "voltage_pitch_v", "voltage_roll_v"];

/// Parses a whole recording; `origin` names it in errors.
pub fn parse_csv(text: &str, origin: &str) -> Result<Vec<CsvRow>, CsvError> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, l)| l.trim()).unwrap_or_default();
    if header != CSV_HEADER {
        return Err(CsvError::Header {
            origin: origin.to_owned(),
            found: header.to_owned(),
        });
    }
    let mut rows: Vec<CsvRow> = Vec::new();
    for (i, raw) in lines {
        let line = i + 1;
        let text = raw.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        if fields.len() != 3 {
            return Err(CsvError::FieldCount {
                origin: origin.to_owned(),
                line,
                count: fields.len(),
                text: text.to_owned(),
            });
        }
        let mut values = [0.0; 3];
        for (k, (field, column)) in fields.iter().zip(COLUMNS).enumerate() {
            values[k] = field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| CsvError::Number {
                    origin: origin.to_owned(),
                    line,
                    column,
                    text: (*field).to_owned(),
                })?;
        }
        let t_s = values[0];
        if t_s < 0.0 {
            return Err(CsvError::Negative {
                origin: origin.to_owned(),
                line,
                t_s,
            });
        }
        if let Some(prev) = rows.last() {
            if t_s <= prev.t_s {
                return Err(CsvError::NotIncreasing {
                    origin: origin.to_owned(),
                    line,
                    t_s,
                    previous_t_s: prev.t_s,
                });
            }
        }
        rows.push(CsvRow {
            t_s,
            voltage_v: [values[1], values[2]],
        });
    }
    if rows.is_empty() {
        return Err(CsvError::Empty {
            origin: origin.to_owned(),
        });
    }
    Ok(rows)
}

/// Reads and parses a recording.
pub fn load_csv(path: &Path) -> Result<Vec<CsvRow>, CsvError> {
    let text = std::fs::read_to_string(path).map_err(|source| CsvError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_csv(&text, &path.display().to_string())
}

/// Plays a recording against scenario time.
#[derive(Debug, Clone)]
pub struct CsvReplay {
    rows: Vec<CsvRow>,
    next: usize,
}

impl CsvReplay {
    /// A replay from the first row.
    pub fn new(rows: Vec<CsvRow>) -> Self {
        Self { rows, next: 0 }
    }

    /// The rows due by scenario time `t_s` that were not yet returned.
    pub fn due(&mut self, t_s: f64) -> &[CsvRow] {
        let start = self.next;
        while self.next < self.rows.len() && self.rows[self.next].t_s <= t_s {
            self.next += 1;
        }
        &self.rows[start..self.next]
    }

    /// Whether every row was returned.
    pub fn finished(&self) -> bool {
        self.next >= self.rows.len()
    }

    /// The time of the last row, s.
    pub fn end_s(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.t_s)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_replays_in_time() {
        let text = "t_s,voltage_pitch_v,voltage_roll_v\n0.0,2.5,2.5\n\n# a comment\n0.02, 2.6 ,2.4\n0.04,2.7,2.3\n";
        let rows = parse_csv(text, "mem").unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            rows[1],
            CsvRow {
                t_s: 0.02,
                voltage_v: [2.6, 2.4]
            }
        );
        let mut r = CsvReplay::new(rows);
        assert_eq!(r.due(-1.0).len(), 0);
        assert_eq!(r.due(0.03).len(), 2);
        assert_eq!(r.due(0.03).len(), 0);
        assert!(!r.finished());
        assert_eq!(r.due(10.0)[0].t_s, 0.04);
        assert!(r.finished());
        assert_eq!(r.end_s(), 0.04);
    }

    #[test]
    fn errors_name_the_line() {
        let h = CSV_HEADER;
        let cases: [(String, &str); 7] = [
            (
                "t,v1,v2\n0,2.5,2.5\n".into(),
                "mem:1: header is \"t,v1,v2\"",
            ),
            (format!("{h}\n0.0,2.5\n"), "mem:2: 2 fields, expected 3"),
            (
                format!("{h}\n0.0,2.5,2.5\n0.1,abc,2.5\n"),
                "mem:3: voltage_pitch_v = \"abc\" is not a finite number",
            ),
            (
                format!("{h}\n0.0,2.5,NaN\n"),
                "mem:2: voltage_roll_v = \"NaN\"",
            ),
            (
                format!("{h}\n0.1,2.5,2.5\n\n0.1,2.5,2.5\n"),
                "mem:4: t_s = 0.1 does not come after the previous line's 0.1",
            ),
            (
                format!("{h}\n-0.1,2.5,2.5\n"),
                "mem:2: t_s = -0.1 must be >= 0",
            ),
            (
                format!("{h}\n# nothing\n"),
                "mem: no readings after the header",
            ),
        ];
        for (text, want) in cases {
            let err = parse_csv(&text, "mem").unwrap_err().to_string();
            assert!(err.starts_with(want), "{err:?} should start with {want:?}");
        }
        let err = load_csv(Path::new("/nonexistent/head.csv")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/head.csv"), "{err}");
    }
}
