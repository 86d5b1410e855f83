//! The head sensor's serial protocol: a microcontroller samples the accelerometer with its
//! 12-bit ADC and streams one text line per reading.
//!
//! ```text
//! $HEAD,<seq>,<adc_pitch>,<adc_roll>*<XX>\r\n
//! ```
//!
//! - `seq`: decimal 0..=65535, one more per reading, wrapping to 0 after 65535; a jump is a
//!   gap (readings lost on the way).
//! - `adc_pitch`, `adc_roll`: decimal ADC counts 0..=4095 for 0..5 V
//!   ([`adc_to_voltage_v`]: `V = counts * 5 / 4095`).
//! - `XX`: the NMEA checksum, the XOR of every byte between `$` and `*` (exclusive), as two
//!   hex digits (either case).
//! - The line ends with `\r\n` (a bare `\n` is accepted). At most [`MAX_LINE_BYTES`] bytes
//!   from `$` to the end.
//!
//! [`HeadLineParser`] never panics on any input. Garbage is reported with the offending
//! bytes and the parser resynchronises on the next `$`. [`SequenceTracker`] detects gaps.

/// The longest line accepted, `$` to `\n` inclusive.
pub const MAX_LINE_BYTES: usize = 64;
/// The largest ADC count (12 bits).
pub const ADC_MAX_COUNTS: u16 = 4095;
/// The voltage at [`ADC_MAX_COUNTS`], V.
pub const ADC_FULL_SCALE_V: f64 = 5.0;
/// Garbage between lines is reported in chunks of at most this many bytes.
const MAX_GARBAGE_BYTES: usize = 64;

/// Converts ADC counts to volts: `counts * 5 / 4095`.
pub fn adc_to_voltage_v(counts: u16) -> f64 {
    f64::from(counts) * ADC_FULL_SCALE_V / f64::from(ADC_MAX_COUNTS)
}

/// Converts volts to the nearest ADC count, clamped to 0..=4095 (for emulators and tests).
pub fn voltage_to_adc(voltage_v: f64) -> u16 {
    let counts = (voltage_v / ADC_FULL_SCALE_V * f64::from(ADC_MAX_COUNTS)).round();
    if counts.is_nan() {
        return 0;
    }
    // clamped to 0..=4095 first: the cast cannot wrap
    counts.clamp(0.0, f64::from(ADC_MAX_COUNTS)) as u16
}

/// The NMEA checksum: XOR of the bytes.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |acc, b| acc ^ b)
}

/// One decoded reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeadFrame {
    /// sequence number
    pub seq: u16,
    /// `[pitch, roll]` ADC counts, 0..=4095
    pub adc: [u16; 2],
}

impl HeadFrame {
    /// The `[pitch, roll]` voltages, V.
    pub fn voltages_v(&self) -> [f64; 2] {
        [adc_to_voltage_v(self.adc[0]), adc_to_voltage_v(self.adc[1])]
    }

    /// The line that carries this frame, `\r\n` included.
    pub fn encode(&self) -> String {
        let body = format!("HEAD,{},{},{}", self.seq, self.adc[0], self.adc[1]);
        format!("${body}*{:02X}\r\n", checksum(body.as_bytes()))
    }
}

/// Printable form of raw bytes for an error message (`\r`, `\n`, `\x00`, ... escaped).
fn escaped(bytes: &[u8]) -> String {
    bytes.escape_ascii().to_string()
}

/// A line (or bytes between lines) that is not a valid reading. Every variant carries the
/// offending bytes, escaped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Bytes outside a line (before a `$`).
    #[error("{count} bytes of garbage outside a line: \"{bytes}\"")]
    Garbage {
        /// how many bytes
        count: usize,
        /// the bytes
        bytes: String,
    },
    /// A line longer than [`MAX_LINE_BYTES`] without an end.
    #[error("line longer than {MAX_LINE_BYTES} bytes: \"{bytes}\"")]
    TooLong {
        /// the line so far
        bytes: String,
    },
    /// A new `$` before the line ended.
    #[error("line cut short by a new '$': \"{bytes}\"")]
    Unterminated {
        /// the unfinished line
        bytes: String,
    },
    /// No `*` with two checksum digits at the end.
    #[error("no '*XX' checksum at the end of the line: \"{bytes}\"")]
    MissingChecksum {
        /// the line
        bytes: String,
    },
    /// The checksum digits are not hex.
    #[error("checksum digits are not hex: \"{bytes}\"")]
    BadChecksumDigits {
        /// the line
        bytes: String,
    },
    /// The checksum does not match the line.
    #[error(
        "checksum mismatch: the line says {stated:02X}, its bytes give {computed:02X}: \"{bytes}\""
    )]
    ChecksumMismatch {
        /// the checksum the line carries
        stated: u8,
        /// the checksum of its bytes
        computed: u8,
        /// the line
        bytes: String,
    },
    /// The sentence is not `HEAD`.
    #[error("unknown sentence {tag:?}, expected \"HEAD\": \"{bytes}\"")]
    UnknownSentence {
        /// the sentence tag
        tag: String,
        /// the line
        bytes: String,
    },
    /// Not four comma-separated fields.
    #[error("{count} fields, expected 4 (HEAD,seq,adc_pitch,adc_roll): \"{bytes}\"")]
    FieldCount {
        /// fields found
        count: usize,
        /// the line
        bytes: String,
    },
    /// A field is not a number in its range.
    #[error("field {field} = {text:?} is not a number in 0..={max}: \"{bytes}\"")]
    BadNumber {
        /// which field
        field: &'static str,
        /// its text
        text: String,
        /// its largest value
        max: u32,
        /// the line
        bytes: String,
    },
}

/// What the parser made of the bytes so far.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParseEvent {
    /// a valid reading
    Frame(HeadFrame),
    /// something that is not
    Error(FrameError),
}

/// Splits a byte stream into readings; resynchronises on `$` after any error.
#[derive(Debug, Clone, Default)]
pub struct HeadLineParser {
    /// bytes of the line being read (from `$`), when inside one
    line: Vec<u8>,
    in_line: bool,
    garbage: Vec<u8>,
    garbage_count: usize,
}

impl HeadLineParser {
    /// A parser waiting for the first `$`.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds bytes as they arrive (lines may be split anywhere), appending what they
    /// complete to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<ParseEvent>) {
        for &b in bytes {
            self.push_byte(b, out);
        }
    }

    /// Convenience: feeds bytes and returns the events.
    pub fn parse(&mut self, bytes: &[u8]) -> Vec<ParseEvent> {
        let mut out = Vec::new();
        self.feed(bytes, &mut out);
        out
    }

    fn flush_garbage(&mut self, out: &mut Vec<ParseEvent>) {
        if self.garbage_count > 0 {
            out.push(ParseEvent::Error(FrameError::Garbage {
                count: self.garbage_count,
                bytes: escaped(&self.garbage),
            }));
            self.garbage.clear();
            self.garbage_count = 0;
        }
    }

    fn push_byte(&mut self, b: u8, out: &mut Vec<ParseEvent>) {
        if b == b'$' {
            self.flush_garbage(out);
            if self.in_line {
                out.push(ParseEvent::Error(FrameError::Unterminated {
                    bytes: escaped(&self.line),
                }));
            }
            self.line.clear();
            self.line.push(b);
            self.in_line = true;
            return;
        }
        if !self.in_line {
            // A lone line end between lines is no garbage worth reporting (a "\r\n\r\n").
            if b == b'\r' || b == b'\n' {
                if self.garbage_count > 0 {
                    self.garbage_count += 1;
                    self.garbage.push(b);
                }
                return;
            }
            self.garbage_count += 1;
            self.garbage.push(b);
            if self.garbage_count >= MAX_GARBAGE_BYTES {
                self.flush_garbage(out);
            }
            return;
        }
        if b == b'\n' {
            self.in_line = false;
            let event = match parse_line(&self.line) {
                Ok(frame) => ParseEvent::Frame(frame),
                Err(e) => ParseEvent::Error(e),
            };
            self.line.clear();
            out.push(event);
            return;
        }
        self.line.push(b);
        if self.line.len() >= MAX_LINE_BYTES {
            out.push(ParseEvent::Error(FrameError::TooLong {
                bytes: escaped(&self.line),
            }));
            self.line.clear();
            self.in_line = false;
        }
    }
}

fn parse_number(
    field: &'static str,
    text: &[u8],
    max: u32,
    line: &[u8],
) -> Result<u32, FrameError> {
    let bad = || FrameError::BadNumber {
        field,
        text: escaped(text),
        max,
        bytes: escaped(line),
    };
    if text.is_empty() || text.len() > 5 || !text.iter().all(u8::is_ascii_digit) {
        return Err(bad());
    }
    let value = text
        .iter()
        .fold(0u32, |acc, d| acc * 10 + u32::from(d - b'0'));
    if value > max {
        return Err(bad());
    }
    Ok(value)
}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

/// Parses one line from `$` up to (without) `\n`; a trailing `\r` is allowed.
pub fn parse_line(line: &[u8]) -> Result<HeadFrame, FrameError> {
    let trimmed = line.strip_suffix(b"\r").unwrap_or(line);
    let Some(content) = trimmed.strip_prefix(b"$") else {
        return Err(FrameError::Garbage {
            count: line.len(),
            bytes: escaped(line),
        });
    };
    let n = content.len();
    if n < 3 || content[n - 3] != b'*' {
        return Err(FrameError::MissingChecksum {
            bytes: escaped(line),
        });
    }
    let (body, digits) = (&content[..n - 3], &content[n - 2..]);
    let stated = match (hex_digit(digits[0]), hex_digit(digits[1])) {
        (Some(hi), Some(lo)) => hi << 4 | lo,
        _ => {
            return Err(FrameError::BadChecksumDigits {
                bytes: escaped(line),
            })
        }
    };
    let computed = checksum(body);
    if stated != computed {
        return Err(FrameError::ChecksumMismatch {
            stated,
            computed,
            bytes: escaped(line),
        });
    }
    let fields: Vec<&[u8]> = body.split(|&b| b == b',').collect();
    if fields.first() != Some(&&b"HEAD"[..]) {
        return Err(FrameError::UnknownSentence {
            tag: escaped(fields.first().copied().unwrap_or_default()),
            bytes: escaped(line),
        });
    }
    if fields.len() != 4 {
        return Err(FrameError::FieldCount {
            count: fields.len(),
            bytes: escaped(line),
        });
    }
    let seq = parse_number("seq", fields[1], u32::from(u16::MAX), line)?;
    let pitch = parse_number("adc_pitch", fields[2], u32::from(ADC_MAX_COUNTS), line)?;
    let roll = parse_number("adc_roll", fields[3], u32::from(ADC_MAX_COUNTS), line)?;
    // every value is in range of u16 after the checks above
    Ok(HeadFrame {
        seq: u16::try_from(seq).unwrap_or(u16::MAX),
        adc: [
            u16::try_from(pitch).unwrap_or(ADC_MAX_COUNTS),
            u16::try_from(roll).unwrap_or(ADC_MAX_COUNTS),
        ],
    })
}

/// A break in the sequence numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SequenceGap {
    /// the sequence number that was due
    pub expected: u16,
    /// the one that came
    pub found: u16,
    /// readings missing between them (modulo 65536: a repeat or a step back shows as a
    /// large number)
    pub missing: u16,
}

/// Follows the sequence numbers of the frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct SequenceTracker {
    last: Option<u16>,
}

impl SequenceTracker {
    /// A tracker that has seen no frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records `seq`; returns the gap when it is not the one after the previous.
    pub fn observe(&mut self, seq: u16) -> Option<SequenceGap> {
        let gap = self.last.and_then(|last| {
            let expected = last.wrapping_add(1);
            (seq != expected).then(|| SequenceGap {
                expected,
                found: seq,
                missing: seq.wrapping_sub(expected),
            })
        });
        self.last = Some(seq);
        gap
    }

    /// Forgets the last number (after the link was reopened).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frames(events: &[ParseEvent]) -> Vec<HeadFrame> {
        events
            .iter()
            .filter_map(|e| match e {
                ParseEvent::Frame(f) => Some(*f),
                ParseEvent::Error(_) => None,
            })
            .collect()
    }

    fn errors(events: &[ParseEvent]) -> Vec<FrameError> {
        events
            .iter()
            .filter_map(|e| match e {
                ParseEvent::Error(e) => Some(e.clone()),
                ParseEvent::Frame(_) => None,
            })
            .collect()
    }

    #[test]
    fn good_lines_decode() {
        let f = HeadFrame {
            seq: 7,
            adc: [2048, 3439],
        };
        let line = f.encode();
        assert_eq!(
            line,
            format!(
                "$HEAD,7,2048,3439*{:02X}\r\n",
                checksum(b"HEAD,7,2048,3439")
            )
        );
        let mut p = HeadLineParser::new();
        assert_eq!(p.parse(line.as_bytes()), vec![ParseEvent::Frame(f)]);
        // lower-case checksum digits and a bare \n are fine too
        let lower = line
            .to_lowercase()
            .replace("$head", "$HEAD")
            .replace("\r\n", "\n");
        assert_eq!(p.parse(lower.as_bytes()), vec![ParseEvent::Frame(f)]);
        // extremes
        let ends = HeadFrame {
            seq: 65_535,
            adc: [0, 4095],
        };
        assert_eq!(
            p.parse(ends.encode().as_bytes()),
            vec![ParseEvent::Frame(ends)]
        );
        let v = ends.voltages_v();
        assert_eq!(v, [0.0, 5.0]);
    }

    #[test]
    fn adc_conversion() {
        assert_eq!(adc_to_voltage_v(0), 0.0);
        assert_eq!(adc_to_voltage_v(4095), 5.0);
        assert!((adc_to_voltage_v(2048) - 2.5006).abs() < 1e-4);
        assert_eq!(voltage_to_adc(2.5), 2048);
        assert_eq!(voltage_to_adc(-1.0), 0);
        assert_eq!(voltage_to_adc(9.0), 4095);
        assert_eq!(voltage_to_adc(f64::NAN), 0);
        for c in [0u16, 1, 1000, 2047, 4094, 4095] {
            assert_eq!(voltage_to_adc(adc_to_voltage_v(c)), c);
        }
    }

    #[test]
    fn a_bad_checksum_is_rejected_with_both_values_and_the_line() {
        let mut p = HeadLineParser::new();
        let good = HeadFrame {
            seq: 1,
            adc: [2000, 2100],
        }
        .encode();
        let bad = good.replace("2100", "2101");
        let e = errors(&p.parse(bad.as_bytes()));
        assert_eq!(e.len(), 1);
        match &e[0] {
            FrameError::ChecksumMismatch {
                stated,
                computed,
                bytes,
            } => {
                assert_ne!(stated, computed);
                assert!(bytes.contains("$HEAD,1,2000,2101*"), "{bytes}");
                assert!(bytes.ends_with("\\r"), "{bytes}");
            }
            other => panic!("{other:?}"),
        }
        assert!(e[0].to_string().contains("checksum mismatch"), "{}", e[0]);
        // and the next good line is taken
        assert_eq!(frames(&p.parse(good.as_bytes())).len(), 1);
    }

    #[test]
    fn garbage_is_reported_with_its_bytes_and_the_parser_resynchronises() {
        let mut p = HeadLineParser::new();
        let good = HeadFrame {
            seq: 3,
            adc: [1, 2],
        }
        .encode();
        let input = format!("xx\x01yy{good}");
        let ev = p.parse(input.as_bytes());
        assert_eq!(frames(&ev).len(), 1);
        assert_eq!(
            errors(&ev),
            vec![FrameError::Garbage {
                count: 5,
                bytes: "xx\\x01yy".into()
            }]
        );
        // a line cut short by the next '$'
        let ev = p.parse(format!("$HEAD,4,1{good}").as_bytes());
        assert_eq!(frames(&ev).len(), 1);
        assert!(
            matches!(&errors(&ev)[..], [FrameError::Unterminated { bytes }] if bytes == "$HEAD,4,1")
        );
        // an endless line
        let long = format!("${}", "A".repeat(100));
        let ev = p.parse(format!("{long}{good}").as_bytes());
        let e = errors(&ev);
        assert!(matches!(e[0], FrameError::TooLong { .. }), "{e:?}");
        assert!(e.iter().any(|e| matches!(e, FrameError::Garbage { .. })));
        assert_eq!(frames(&ev).len(), 1);
        // line ends between lines are not garbage
        assert!(p.parse(b"\r\n\r\n").is_empty());
    }

    #[test]
    fn malformed_lines_name_the_problem() {
        let line = |body: &str| format!("${body}*{:02X}\r\n", checksum(body.as_bytes()));
        let mut p = HeadLineParser::new();
        let one = |p: &mut HeadLineParser, s: &str| {
            let e = errors(&p.parse(s.as_bytes()));
            assert_eq!(e.len(), 1, "{s:?}: {e:?}");
            e[0].clone()
        };
        assert!(
            matches!(one(&mut p, &line("GPGGA,1,2,3")), FrameError::UnknownSentence { tag, .. } if tag == "GPGGA")
        );
        assert!(matches!(
            one(&mut p, &line("HEAD,1,2")),
            FrameError::FieldCount { count: 3, .. }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,1,2,3,4")),
            FrameError::FieldCount { count: 5, .. }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,1,4096,3")),
            FrameError::BadNumber {
                field: "adc_pitch",
                ..
            }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,1,2,-3")),
            FrameError::BadNumber {
                field: "adc_roll",
                ..
            }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,65536,2,3")),
            FrameError::BadNumber { field: "seq", .. }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,,2,3")),
            FrameError::BadNumber { field: "seq", .. }
        ));
        assert!(matches!(
            one(&mut p, &line("HEAD,1,2 ,3")),
            FrameError::BadNumber {
                field: "adc_pitch",
                ..
            }
        ));
        assert!(matches!(
            one(&mut p, "$HEAD,1,2,3\r\n"),
            FrameError::MissingChecksum { .. }
        ));
        assert!(matches!(
            one(&mut p, "$HEAD,1,2,3*G1\r\n"),
            FrameError::BadChecksumDigits { .. }
        ));
        assert!(matches!(
            one(&mut p, "$\r\n"),
            FrameError::MissingChecksum { .. }
        ));
        let e = one(&mut p, &line("HEAD,1,99999,3"));
        assert_eq!(
            e.to_string(),
            format!(
                "field adc_pitch = \"99999\" is not a number in 0..=4095: \"{}\\r\"",
                line("HEAD,1,99999,3").trim_end()
            )
        );
    }

    #[test]
    fn lines_split_anywhere_decode_the_same() {
        let stream: String = (0..5u16)
            .map(|i| {
                HeadFrame {
                    seq: i,
                    adc: [100 * i, 4095 - i],
                }
                .encode()
            })
            .collect();
        let bytes = stream.as_bytes();
        let whole = HeadLineParser::new().parse(bytes);
        assert_eq!(frames(&whole).len(), 5);
        for split in 0..bytes.len() {
            let mut p = HeadLineParser::new();
            let mut ev = p.parse(&bytes[..split]);
            ev.extend(p.parse(&bytes[split..]));
            assert_eq!(ev, whole, "split at {split}");
        }
        // byte by byte
        let mut p = HeadLineParser::new();
        let ev: Vec<ParseEvent> = bytes.iter().flat_map(|b| p.parse(&[*b])).collect();
        assert_eq!(ev, whole);
    }

    #[test]
    fn sequence_gaps_are_detected_across_the_wrap() {
        let mut s = SequenceTracker::new();
        assert_eq!(s.observe(65_534), None);
        assert_eq!(s.observe(65_535), None);
        assert_eq!(s.observe(0), None);
        assert_eq!(
            s.observe(3),
            Some(SequenceGap {
                expected: 1,
                found: 3,
                missing: 2
            })
        );
        // a repeat
        assert_eq!(s.observe(3).map(|g| g.missing), Some(65_535));
        s.reset();
        assert_eq!(s.observe(100), None);
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let mut p = HeadLineParser::new();
            let ev = p.parse(&bytes);
            for e in &ev {
                if let ParseEvent::Error(e) = e {
                    prop_assert!(!e.to_string().is_empty());
                }
            }
        }

        #[test]
        fn a_good_line_after_any_garbage_is_decoded(
            garbage in proptest::collection::vec(any::<u8>(), 0..200),
            seq: u16, a in 0u16..=4095, b in 0u16..=4095,
        ) {
            let f = HeadFrame { seq, adc: [a, b] };
            let mut p = HeadLineParser::new();
            let mut ev = p.parse(&garbage);
            ev.extend(p.parse(f.encode().as_bytes()));
            prop_assert_eq!(ev.last(), Some(&ParseEvent::Frame(f)));
        }

        #[test]
        fn any_frame_round_trips(seq: u16, a in 0u16..=4095, b in 0u16..=4095) {
            let f = HeadFrame { seq, adc: [a, b] };
            prop_assert_eq!(HeadLineParser::new().parse(f.encode().as_bytes()), vec![ParseEvent::Frame(f)]);
        }
    }
}
