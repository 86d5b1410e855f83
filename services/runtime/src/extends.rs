//! TOML files that extend others: `extends = "base.toml"` at the top of a file (a path
//! relative to that file) reads the base, merges this file's tables over it key by key
//! (tables merge recursively; values and arrays, arrays of tables too, replace) and drops
//! `extends`. Bases may extend further bases, at most [`MAX_EXTENDS_DEPTH`] levels and
//! never in a cycle.
//!
//! Scenario files use it (`capture::scenario`), and every reader of a scenario file's
//! tables must read the merged table, not the file's own text: the head script of
//! user-input reads `[head]`, which a scenario inherits from its base like any other table.

use std::path::{Path, PathBuf};

/// The most levels of `extends` a file may have (a file, its base, the base's base, ...).
pub const MAX_EXTENDS_DEPTH: usize = 8;

/// Why a file and its bases could not be merged. Each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ExtendsError {
    /// The file itself could not be read.
    #[error("cannot read {}: {source}", .path.display())]
    Io {
        /// the file
        path: PathBuf,
        /// what the operating system said
        source: std::io::Error,
    },
    /// A file of the chain is not valid TOML; the message has the line and column.
    #[error("{origin}: {message}")]
    Parse {
        /// the file
        origin: String,
        /// the parser's message
        message: String,
    },
    /// `extends` is not a string.
    #[error("{origin}: extends = {value} must be a string (a path relative to this file)")]
    NotAPath {
        /// the file
        origin: String,
        /// what it says instead
        value: String,
    },
    /// The base file named by `extends` could not be read.
    #[error("{origin}: extends {}: cannot read it: {source}", .base.display())]
    Base {
        /// the extending file
        origin: String,
        /// the base file's path
        base: PathBuf,
        /// what the operating system said
        source: std::io::Error,
    },
    /// The chain comes back to a file already in it.
    #[error("files extend each other in a cycle: {}", .chain.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" -> "))]
    Cycle {
        /// the files of the chain, ending with the first one repeated
        chain: Vec<PathBuf>,
    },
    /// The chain is longer than [`MAX_EXTENDS_DEPTH`].
    #[error("{origin}: more than {limit} levels of extends")]
    TooDeep {
        /// the file whose base would be one level too many
        origin: String,
        /// [`MAX_EXTENDS_DEPTH`]
        limit: usize,
    },
}

fn parse_error(origin: &str, e: impl std::fmt::Display) -> ExtendsError {
    ExtendsError::Parse {
        origin: origin.to_string(),
        message: e.to_string().trim_end().to_string(),
    }
}

/// The table of the file at `path` with its `extends` chain merged in, without `extends`.
pub fn load_merged(path: &Path) -> Result<toml::Table, ExtendsError> {
    let text = std::fs::read_to_string(path).map_err(|source| ExtendsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let origin = path.display().to_string();
    let table: toml::Table = toml::from_str(&text).map_err(|e| parse_error(&origin, e))?;
    merge_bases(
        table,
        &origin,
        path.parent().unwrap_or(Path::new(".")),
        vec![canonical(path)],
    )
}

/// The path as the cycle check compares it.
pub fn canonical(path: &Path) -> PathBuf {
    path.canonicalize().unwrap_or_else(|_| path.to_path_buf())
}

/// `table` (of the file `origin` in folder `dir`) merged over the file its `extends`
/// names, recursively; `chain` holds the files read so far (for the cycle check).
pub fn merge_bases(
    mut table: toml::Table,
    origin: &str,
    dir: &Path,
    mut chain: Vec<PathBuf>,
) -> Result<toml::Table, ExtendsError> {
    let Some(extends) = table.remove("extends") else {
        return Ok(table);
    };
    let toml::Value::String(relative) = extends else {
        return Err(ExtendsError::NotAPath {
            origin: origin.to_string(),
            value: extends.to_string(),
        });
    };
    if chain.len() > MAX_EXTENDS_DEPTH {
        return Err(ExtendsError::TooDeep {
            origin: origin.to_string(),
            limit: MAX_EXTENDS_DEPTH,
        });
    }
    let base = dir.join(&relative);
    let read_error = |source| ExtendsError::Base {
        origin: origin.to_string(),
        base: base.clone(),
        source,
    };
    let canonical = base.canonicalize().map_err(read_error)?;
    if chain.contains(&canonical) {
        chain.push(canonical);
        return Err(ExtendsError::Cycle { chain });
    }
    chain.push(canonical);
    let text = std::fs::read_to_string(&base).map_err(read_error)?;
    let base_origin = base.display().to_string();
    let base_table: toml::Table =
        toml::from_str(&text).map_err(|e| parse_error(&base_origin, e))?;
    let base_dir = base.parent().unwrap_or(Path::new("."));
    let resolved = merge_bases(base_table, &base_origin, base_dir, chain)?;
    Ok(merge_tables(resolved, table))
}

/// `over` merged into `base` key by key: tables merge recursively, anything else (values,
/// arrays, arrays of tables) replaces.
pub fn merge_tables(mut base: toml::Table, over: toml::Table) -> toml::Table {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => {
                let b_owned = std::mem::take(b);
                *b = merge_tables(b_owned, o);
            }
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
    base
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn a_file_inherits_its_bases_tables_and_overrides_them() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("base.toml"),
            "[head]\nnoise = 1\n[world]\nseed = 3\n[[world.boxes]]\nx = 1\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("top.toml"),
            "extends = \"base.toml\"\n[world]\nseed = 4\n",
        )
        .unwrap();
        let t = load_merged(&dir.path().join("top.toml")).unwrap();
        assert!(!t.contains_key("extends"));
        assert_eq!(t["head"]["noise"].as_integer(), Some(1));
        assert_eq!(t["world"]["seed"].as_integer(), Some(4));
        assert_eq!(t["world"]["boxes"].as_array().map(Vec::len), Some(1));
    }

    #[test]
    fn a_cycle_and_a_missing_base_are_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.toml"), "extends = \"b.toml\"\n").unwrap();
        std::fs::write(dir.path().join("b.toml"), "extends = \"a.toml\"\n").unwrap();
        let e = load_merged(&dir.path().join("a.toml")).unwrap_err();
        assert!(
            matches!(e, ExtendsError::Cycle { ref chain } if chain.len() == 3),
            "{e}"
        );
        std::fs::write(dir.path().join("c.toml"), "extends = \"nope.toml\"\n").unwrap();
        let e = load_merged(&dir.path().join("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope.toml"), "{e}");
        std::fs::write(dir.path().join("d.toml"), "extends = 3\n").unwrap();
        let e = load_merged(&dir.path().join("d.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must be a string"), "{e}");
    }
}
