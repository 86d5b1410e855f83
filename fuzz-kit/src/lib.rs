//! Shared pieces of the decoder fuzz tests (issue 7): how many cases to run, strategies
//! that turn a valid file into structured-but-wrong input, and the check that turns a panic
//! into a failed case with its message.
//!
//! Every decoder of the system has a `fuzz_*` proptest beside its crate's tests. The normal
//! `cargo test` runs a small number of cases per target; the long run sets
//! [`CASES_ENV`] (see `scripts/fuzz-all.sh`):
//!
//! ```text
//! FREESPACE_FUZZ_CASES=1000000 cargo test --release -p ipc-types --test fuzz_messages
//! ```
//!
//! The strategies mix four kinds of input: the valid seed files themselves (they must be
//! accepted), seeds with a few [`Mutation`]s (flipped bits, cuts, inserted bytes, a value
//! replaced by one of [`SPECIAL_VALUES`], lines dropped, repeated or swapped), arbitrary
//! Unicode text, and arbitrary bytes.

use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError};

/// Environment variable with the number of cases per fuzz target.
pub const CASES_ENV: &str = "FREESPACE_FUZZ_CASES";

/// Cases per target: the value of [`CASES_ENV`] when set, else `default`.
///
/// # Panics
///
/// When [`CASES_ENV`] is set but is not a positive whole number: a long run that silently
/// fell back to the default would report a case count it never ran.
pub fn cases(default: u32) -> u32 {
    match std::env::var(CASES_ENV) {
        Err(_) => default,
        Ok(text) => match text.trim().parse::<u32>() {
            Ok(n) if n > 0 => n,
            _ => panic!("{CASES_ENV} = {text:?} must be a whole number of cases, at least 1"),
        },
    }
}

/// The proptest configuration of one fuzz target: [`cases`] cases, no regression files
/// written into the source tree (a failure found is turned into a named regression test).
///
/// The reject limits grow with the case count: a property that skips a few per cent of its
/// inputs (`prop_assume!`) must not fail a long run for having skipped more than proptest's
/// fixed default of 1024.
pub fn config(default_cases: u32) -> Config {
    let cases = cases(default_cases);
    Config {
        cases,
        max_global_rejects: (cases / 2).max(1024),
        max_local_rejects: cases.saturating_mul(2).max(65_536),
        failure_persistence: None,
        max_shrink_iters: 4096,
        ..Config::default()
    }
}

/// Runs `f` and turns a panic into a failed case that says what panicked and why.
pub fn no_panic<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|payload| {
        let why = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a non-string panic payload".to_string());
        TestCaseError::fail(format!("{what} panicked: {why}"))
    })
}

/// Checks that an error's message is not empty and contains at least one of `needles` (the
/// field, the value, the origin or the line the problem is in).
pub fn check_message(error: &dyn Display, needles: &[&str]) -> Result<(), TestCaseError> {
    let text = error.to_string();
    if text.trim().is_empty() {
        return Err(TestCaseError::fail("the error's message is empty"));
    }
    if needles.iter().any(|n| text.contains(n)) {
        Ok(())
    } else {
        Err(TestCaseError::fail(format!(
            "the error {text:?} names none of {needles:?}"
        )))
    }
}

/// Values that break parsers and validators: non-finite and huge numbers, numbers at and
/// past integer limits, wrong types, broken quoting and odd Unicode.
pub const SPECIAL_VALUES: &[&str] = &[
    "nan",
    "-nan",
    "+nan",
    "NaN",
    ".nan",
    "inf",
    "-inf",
    "+inf",
    ".inf",
    "-.inf",
    "1e309",
    "-1e309",
    "1e-320",
    "3.5e38",
    "-3.5e38",
    "1e19",
    "0",
    "-0",
    "-0.0",
    "-1",
    "-1e-9",
    "0.000001",
    "255",
    "256",
    "4095",
    "4096",
    "65535",
    "65536",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775809",
    "18446744073709551616",
    "99999999999999999999999999999999",
    "0x7fffffff",
    "1_000_000",
    "1979-05-27T07:32:00Z",
    "\"\"",
    "\"nan\"",
    "\"fuzz\"",
    "\"\u{e9}\u{202e}\u{0}\u{fffd}\"",
    "'single'",
    "\"unterminated",
    "[]",
    "[1, 2, 3]",
    "[nan, inf]",
    "[[1], [2]]",
    "{}",
    "{ a = 1 }",
    "true",
    "false",
    "null",
    "~",
    "[",
    "{",
    "\"",
    "#",
    "\u{feff}",
    "\u{e9}",
    "\u{1F9BD}",
    "",
];

/// Values of another type than a number; every decoder must reject one of these where it
/// expects a number.
pub const WRONG_TYPE_VALUES: &[&str] = &["\"fuzz\"", "true", "\"nan\"", "\"12\""];

/// One change to a file.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// flip one bit of the byte at `at` (modulo the length)
    FlipBit {
        /// byte index
        at: usize,
        /// bit 0..=7
        bit: u8,
    },
    /// overwrite the byte at `at`
    SetByte {
        /// byte index
        at: usize,
        /// new value
        byte: u8,
    },
    /// cut the file at `at`
    Truncate {
        /// new length
        at: usize,
    },
    /// delete `len` bytes from `at`
    Delete {
        /// first byte deleted
        at: usize,
        /// how many
        len: usize,
    },
    /// insert bytes before `at`
    Insert {
        /// where
        at: usize,
        /// what
        bytes: Vec<u8>,
    },
    /// replace what follows the first `=` or `:` of a line by `value`
    ReplaceValue {
        /// line index (modulo the line count)
        line: usize,
        /// the new value, one of [`SPECIAL_VALUES`]
        value: &'static str,
    },
    /// repeat a line
    DuplicateLine {
        /// line index
        line: usize,
    },
    /// drop a line
    DeleteLine {
        /// line index
        line: usize,
    },
    /// swap two lines
    SwapLines {
        /// one line
        a: usize,
        /// the other
        b: usize,
    },
}

/// Any [`Mutation`].
pub fn mutation() -> impl Strategy<Value = Mutation> {
    let index = any::<usize>();
    prop_oneof![
        1 => (index, 0u8..8).prop_map(|(at, bit)| Mutation::FlipBit { at, bit }),
        1 => (index, any::<u8>()).prop_map(|(at, byte)| Mutation::SetByte { at, byte }),
        1 => index.prop_map(|at| Mutation::Truncate { at }),
        1 => (index, 1usize..16).prop_map(|(at, len)| Mutation::Delete { at, len }),
        1 => (index, insert_bytes()).prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        3 => (index, proptest::sample::select(SPECIAL_VALUES))
            .prop_map(|(line, value)| Mutation::ReplaceValue { line, value }),
        1 => index.prop_map(|line| Mutation::DuplicateLine { line }),
        1 => index.prop_map(|line| Mutation::DeleteLine { line }),
        1 => (index, index).prop_map(|(a, b)| Mutation::SwapLines { a, b }),
    ]
}

/// Bytes to insert: random bytes, or a special value as text.
fn insert_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 1..8),
        proptest::sample::select(SPECIAL_VALUES).prop_map(|v| v.as_bytes().to_vec()),
    ]
}

fn split_lines(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect()
}

fn join_lines(lines: &[Vec<u8>]) -> Vec<u8> {
    lines.join(&b'\n')
}

impl Mutation {
    /// Applies the change to `bytes`.
    pub fn apply(&self, bytes: &mut Vec<u8>) {
        let n = bytes.len();
        match self {
            Self::FlipBit { at, bit } if n > 0 => bytes[at % n] ^= 1 << bit,
            Self::SetByte { at, byte } if n > 0 => bytes[at % n] = *byte,
            Self::Truncate { at } => bytes.truncate(at % (n + 1)),
            Self::Delete { at, len } if n > 0 => {
                let start = at % n;
                let end = (start + len).min(n);
                bytes.drain(start..end);
            }
            Self::Insert { at, bytes: new } => {
                let at = at % (n + 1);
                bytes.splice(at..at, new.iter().copied());
            }
            Self::ReplaceValue { line, value } => {
                let mut lines = split_lines(bytes);
                let i = line % lines.len();
                lines[i] = replace_value_bytes(&lines[i], value);
                *bytes = join_lines(&lines);
            }
            Self::DuplicateLine { line } => {
                let mut lines = split_lines(bytes);
                let i = line % lines.len();
                let copy = lines[i].clone();
                lines.insert(i, copy);
                *bytes = join_lines(&lines);
            }
            Self::DeleteLine { line } => {
                let mut lines = split_lines(bytes);
                lines.remove(line % lines.len());
                *bytes = join_lines(&lines);
            }
            Self::SwapLines { a, b } => {
                let mut lines = split_lines(bytes);
                let len = lines.len();
                lines.swap(a % len, b % len);
                *bytes = join_lines(&lines);
            }
            // the byte-wise changes of an empty input
            Self::FlipBit { .. } | Self::SetByte { .. } | Self::Delete { .. } => {}
        }
    }
}

/// The line with what follows its first `=` or `:` replaced by `value` (the line unchanged
/// when it has neither).
fn replace_value_bytes(line: &[u8], value: &str) -> Vec<u8> {
    match line.iter().position(|&b| b == b'=' || b == b':') {
        Some(p) => {
            let mut out = line[..=p].to_vec();
            out.push(b' ');
            out.extend_from_slice(value.as_bytes());
            out
        }
        None => line.to_vec(),
    }
}

/// `seed` with one to four mutations.
pub fn mutated_bytes(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(mutation(), 1..=4).prop_map(move |ms| {
        let mut bytes = seed.clone();
        for m in &ms {
            m.apply(&mut bytes);
        }
        bytes
    })
}

/// Input for a byte decoder: a seed as it is, a mutated seed (most cases), or random bytes.
pub fn bytes_input(seeds: Vec<Vec<u8>>) -> BoxedStrategy<Vec<u8>> {
    let seed = proptest::sample::select(seeds);
    prop_oneof![
        1 => seed.clone(),
        8 => seed.prop_flat_map(mutated_bytes),
        1 => proptest::collection::vec(any::<u8>(), 0..512),
    ]
    .boxed()
}

/// Input for a text decoder: a seed as it is, a mutated seed (most cases, made valid UTF-8
/// by replacing broken sequences), arbitrary Unicode text, or random bytes read as text.
pub fn text_input(seeds: &[&'static str]) -> BoxedStrategy<String> {
    let seed = proptest::sample::select(seeds.to_vec());
    prop_oneof![
        1 => seed.clone().prop_map(str::to_string),
        8 => seed.prop_flat_map(|s| mutated_bytes(s.as_bytes().to_vec()))
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
        1 => any::<String>(),
        1 => proptest::collection::vec(any::<u8>(), 0..512)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
    .boxed()
}

/// The `key = number` (or `key: number`) lines of `text`: (line index, key).
pub fn numeric_fields(text: &str) -> Vec<(usize, String)> {
    text.lines()
        .enumerate()
        .filter_map(|(i, line)| {
            let code = line.split('#').next().unwrap_or_default();
            let p = code.find(['=', ':'])?;
            let key = code[..p].trim().trim_start_matches("- ");
            let value = code[p + 1..].trim();
            let plain_key = !key.is_empty()
                && key
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.');
            (plain_key && value.parse::<f64>().is_ok()).then(|| (i, key.to_string()))
        })
        .collect()
}

/// `text` with the value of line `line` replaced by `value`.
pub fn replace_value(text: &str, line: usize, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if let Some(l) = lines.get_mut(line) {
        *l = String::from_utf8_lossy(&replace_value_bytes(l.as_bytes(), value)).into_owned();
    }
    lines.join("\n") + "\n"
}

/// One numeric field of one seed given a value of the wrong type (one of
/// [`WRONG_TYPE_VALUES`]): (the changed text, the field's key, the value).
pub fn wrong_type_field(seeds: &[&'static str]) -> BoxedStrategy<(String, String, &'static str)> {
    let fields: Vec<(&'static str, usize, String)> = seeds
        .iter()
        .flat_map(|s| numeric_fields(s).into_iter().map(move |(l, k)| (*s, l, k)))
        .collect();
    assert!(
        !fields.is_empty(),
        "the seeds have no `key = number` line to change"
    );
    (
        proptest::sample::select(fields),
        proptest::sample::select(WRONG_TYPE_VALUES),
    )
        .prop_map(|((seed, line, key), value)| (replace_value(seed, line, value), key, value))
        .boxed()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn mutations_change_what_they_say() {
        let mut b = b"a = 1\nb = 2".to_vec();
        Mutation::ReplaceValue {
            line: 1,
            value: "nan",
        }
        .apply(&mut b);
        assert_eq!(b, b"a = 1\nb = nan");
        Mutation::SwapLines { a: 0, b: 1 }.apply(&mut b);
        assert_eq!(b, b"b = nan\na = 1");
        Mutation::Truncate { at: 3 }.apply(&mut b);
        assert_eq!(b, b"b =");
        Mutation::FlipBit { at: 0, bit: 0 }.apply(&mut b);
        assert_eq!(b, b"c =");
        let mut empty = Vec::new();
        Mutation::SetByte { at: 5, byte: 1 }.apply(&mut empty);
        assert!(empty.is_empty());
    }

    #[test]
    fn numeric_fields_finds_numbers_only() {
        let text = "[a]\nx_m = 1.5 # metres\nname = \"n\"\n  fx: 400\n- k: -2\n";
        assert_eq!(
            numeric_fields(text),
            vec![(1, "x_m".into()), (3, "fx".into()), (4, "k".into())]
        );
        assert_eq!(
            replace_value(text, 1, "true").lines().nth(1),
            Some("x_m = true")
        );
    }

    #[test]
    fn no_panic_reports_the_message() {
        let err = no_panic("demo", || panic!("boom {}", 7)).unwrap_err();
        assert!(err.to_string().contains("demo panicked: boom 7"), "{err}");
        assert_eq!(no_panic("demo", || 3).unwrap(), 3);
        assert!(check_message(&"width = 0", &["width"]).is_ok());
        assert!(check_message(&"something", &["width"]).is_err());
        assert!(check_message(&" ", &[""]).is_err());
    }
}
