//! Typed config sections from the run's TOML file.
//!
//! The whole run is one file (`config/freespace.toml`); each service reads its own section
//! (`[capture]`, `[actuation]`, ...) into a serde struct with `deny_unknown_fields`, then
//! [`Validate::problems`] lists every problem at once, before anything starts.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A config value that can check itself.
pub trait Validate {
    /// Every problem, each naming the field and the value ("fps = 0 must be in 1..=120").
    /// Empty when the value is valid.
    fn problems(&self) -> Vec<String>;
}

/// A config file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// why
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a section does not match its schema.
    #[error("config file {path}: {message}")]
    Parse {
        /// the file
        path: PathBuf,
        /// the parser's message (with line and column)
        message: String,
    },
    /// The section the service needs is missing.
    #[error("config file {path} has no [{section}] section")]
    MissingSection {
        /// the file
        path: PathBuf,
        /// the section
        section: String,
    },
    /// Values are out of range or inconsistent.
    #[error("config file {path}, [{section}]: {} problem(s):\n  - {}", problems.len(), problems.join("\n  - "))]
    Invalid {
        /// the file
        path: PathBuf,
        /// the section
        section: String,
        /// every problem found
        problems: Vec<String>,
    },
}

/// Reads and parses a whole TOML file.
pub fn read_table(path: &Path) -> Result<toml::Table, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_owned(),
        source,
    })?;
    text.parse::<toml::Table>().map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Deserializes one section of an already parsed table and validates it.
pub fn section_from_table<T: DeserializeOwned + Validate>(
    table: &toml::Table,
    path: &Path,
    section: &str,
) -> Result<T, ConfigError> {
    let value = table
        .get(section)
        .cloned()
        .ok_or_else(|| ConfigError::MissingSection {
            path: path.to_owned(),
            section: section.to_owned(),
        })?;
    let parsed: T = value
        .try_into()
        .map_err(|e: toml::de::Error| ConfigError::Parse {
            path: path.to_owned(),
            message: format!("[{section}]: {e}"),
        })?;
    let problems = parsed.problems();
    if problems.is_empty() {
        Ok(parsed)
    } else {
        Err(ConfigError::Invalid {
            path: path.to_owned(),
            section: section.to_owned(),
            problems,
        })
    }
}

/// Loads `[section]` of the file at `path` into `T` and validates it.
pub fn load_section<T: DeserializeOwned + Validate>(
    path: &Path,
    section: &str,
) -> Result<T, ConfigError> {
    let table = read_table(path)?;
    section_from_table(&table, path, section)
}

/// Pushes a problem when `value` lies outside `range`.
pub fn check_range<T: PartialOrd + std::fmt::Display>(
    problems: &mut Vec<String>,
    field: &str,
    value: T,
    min: T,
    max: T,
) {
    // NaN fails both comparisons and so is reported too.
    if !(value >= min && value <= max) {
        problems.push(format!("{field} = {value} must be in {min}..={max}"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        fps: u32,
        gain: f32,
    }

    impl Validate for Demo {
        fn problems(&self) -> Vec<String> {
            let mut p = Vec::new();
            check_range(&mut p, "fps", self.fps, 1, 120);
            check_range(&mut p, "gain", self.gain, 0.0, 1.0);
            p
        }
    }

    fn write(text: &str) -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().expect("temp file");
        std::fs::write(f.path(), text).expect("write");
        f
    }

    #[test]
    fn reports_every_problem_at_once() {
        let f = write("[demo]\nfps = 0\ngain = nan\n");
        let err = load_section::<Demo>(f.path(), "demo").expect_err("invalid");
        let text = err.to_string();
        assert!(text.contains("2 problem(s)"), "{text}");
        assert!(text.contains("fps = 0 must be in 1..=120"), "{text}");
        assert!(text.contains("gain = NaN"), "{text}");
    }

    #[test]
    fn unknown_field_missing_section_and_missing_file() {
        let f = write("[demo]\nfps = 10\ngain = 0.5\nbogus = 1\n");
        let text = load_section::<Demo>(f.path(), "demo")
            .expect_err("unknown")
            .to_string();
        assert!(text.contains("bogus"), "{text}");
        let text = load_section::<Demo>(f.path(), "other")
            .expect_err("missing")
            .to_string();
        assert!(text.contains("no [other] section"), "{text}");
        let text = load_section::<Demo>(Path::new("/nonexistent/x.toml"), "demo")
            .expect_err("no file")
            .to_string();
        assert!(text.contains("/nonexistent/x.toml"), "{text}");
        let f = write("[demo\n");
        let text = load_section::<Demo>(f.path(), "demo")
            .expect_err("syntax")
            .to_string();
        assert!(text.contains("line 1"), "{text}");
    }
}
