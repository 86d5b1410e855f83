//! Shared-memory hygiene: find (and remove) what a run's iceoryx2 prefix left behind.
//!
//! iceoryx2 keeps segments in the POSIX shared-memory tmpfs and small files under its root
//! dir, all named with the run's prefix. After a clean shutdown none remain; after a crash
//! the dead-node cleanup removes them. This module checks, and removes what slipped through.

use std::path::{Path, PathBuf};

/// Where iceoryx2 leaves files on Linux: the shm tmpfs and its root dir.
pub fn search_roots() -> Vec<PathBuf> {
    vec![
        PathBuf::from("/dev/shm"),
        std::env::temp_dir().join("iceoryx2"),
    ]
}

/// Every file under `roots` whose name contains `prefix`.
pub fn leftover_files(prefix: &str, roots: &[PathBuf]) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for root in roots {
        walk(root, prefix, &mut found, 0);
    }
    found.sort();
    found
}

fn walk(dir: &Path, prefix: &str, found: &mut Vec<PathBuf>, depth: usize) {
    if depth > 6 {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_dir {
            walk(&path, prefix, found, depth + 1);
        } else if name.to_string_lossy().contains(prefix) {
            found.push(path);
        }
    }
}

/// The run's files, leaving out the global management segment that iceoryx2 keeps on
/// purpose after the last node of a prefix is gone (it holds the run's prefix, so it is
/// removed at the end of the run like the rest).
pub fn unexpected_leftovers(files: &[PathBuf]) -> Vec<PathBuf> {
    files
        .iter()
        .filter(|f| !f.to_string_lossy().ends_with(".global_mgmt"))
        .cloned()
        .collect()
}

/// Removes every file of a finished run's prefix; returns (what was found, what could not
/// be removed).
pub fn remove_run_files(prefix: &str) -> (Vec<PathBuf>, Vec<(PathBuf, std::io::Error)>) {
    let found = leftover_files(prefix, &search_roots());
    let failed = remove_files(&found);
    (found, failed)
}

/// Removes the given files, returning the ones that could not be removed.
pub fn remove_files(files: &[PathBuf]) -> Vec<(PathBuf, std::io::Error)> {
    files
        .iter()
        .filter_map(|f| std::fs::remove_file(f).err().map(|e| (f.clone(), e)))
        .filter(|(_, e)| e.kind() != std::io::ErrorKind::NotFound)
        .collect()
}

/// A fresh prefix for one run: unique per process and time, short enough for iceoryx2.
pub fn fresh_prefix() -> String {
    let now = crate::monotonic_ns();
    format!("fs{}x{:x}_", std::process::id(), now & 0xff_ffff_ffff)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_and_removes_prefixed_files_only() {
        let dir = tempfile::tempdir().expect("tempdir");
        let sub = dir.path().join("nodes");
        std::fs::create_dir(&sub).expect("mkdir");
        std::fs::write(dir.path().join("abc_run1_x"), b"").expect("w");
        std::fs::write(sub.join("abc_run1_y"), b"").expect("w");
        std::fs::write(sub.join("other_z"), b"").expect("w");
        let roots = vec![dir.path().to_owned()];
        let found = leftover_files("abc_run1_", &roots);
        assert_eq!(found.len(), 2);
        assert!(remove_files(&found).is_empty());
        assert!(leftover_files("abc_run1_", &roots).is_empty());
        assert!(sub.join("other_z").exists());
    }

    #[test]
    fn prefixes_differ() {
        let a = fresh_prefix();
        std::thread::sleep(std::time::Duration::from_millis(1));
        assert_ne!(a, fresh_prefix());
        assert!(a.len() < 40);
    }
}
