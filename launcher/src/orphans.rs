//! What a dead launcher leaves behind, and how the next one cleans it up.
//!
//! Every run keeps a record in the run dir, `run-<prefix>.json` (a [`RunFile`]: the
//! prefix, the launcher's pid, the config and the pids of its live children), rewritten
//! whenever a child starts or ends, and removed at the end of a clean run. The children
//! run under `PR_SET_PDEATHSIG = SIGTERM`: when the launcher dies they stop on their own
//! (the actuator ramps the chair to a stop first; it also stops on its own once
//! `system/health` is older than 300 ms). What can remain is a child that cannot act on
//! SIGTERM (a SIGSTOPped or stuck one) and the shared-memory files of the dead launcher's
//! node.
//!
//! So `freespace run` first looks at every record in its run dir: a record whose launcher
//! is gone belongs to a dead run. Its children that are still alive and still carry the
//! dead run's prefix in their environment (never a stranger that reused a pid) get SIGKILL
//! and SIGCONT; then the dead nodes of that prefix are cleaned up and every file with the
//! prefix is removed, and the record goes. Records of live launchers are left alone.

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::*;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use service_runtime::cleanup::remove_run_files;
use service_runtime::iox2_config;

use crate::run::RunFile;

/// The record of the run with `prefix` in `run_dir`.
pub fn run_record_path(run_dir: &Path, prefix: &str) -> PathBuf {
    run_dir.join(format!("run-{prefix}.json"))
}

/// Reads the record of the run with `prefix`, if there is one.
pub fn read_run_record(run_dir: &Path, prefix: &str) -> Option<RunFile> {
    let text = std::fs::read_to_string(run_record_path(run_dir, prefix)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Writes (replaces) the record of a run.
pub fn write_run_record(run_dir: &Path, record: &RunFile) -> std::io::Result<()> {
    let path = run_record_path(run_dir, &record.prefix);
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string(record)?)?;
    std::fs::rename(&tmp, &path)
}

/// Whether a process with this pid exists (a zombie counts as gone).
pub fn process_alive(pid: u32) -> bool {
    if pid == 0 {
        return false;
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // the state is the first field after the parenthesised command name
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// Whether process `pid` runs with `FREESPACE_IOX2_PREFIX=prefix` in its environment.
fn belongs_to_run(pid: u32, prefix: &str) -> bool {
    let Ok(env) = std::fs::read(format!("/proc/{pid}/environ")) else {
        return false;
    };
    let wanted = format!("{}={prefix}", ipc_types::ENV_IOX2_PREFIX);
    env.split(|&b| b == 0).any(|kv| kv == wanted.as_bytes())
}

/// What cleaning up one dead run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadRun {
    /// the dead run's prefix
    pub prefix: String,
    /// its launcher's pid
    pub launcher_pid: u32,
    /// children that were still alive and got SIGKILL
    pub killed: Vec<u32>,
    /// children that were still alive after the kill (should be none)
    pub survivors: Vec<u32>,
    /// stale iceoryx2 nodes removed
    pub dead_nodes: usize,
    /// files of the prefix removed
    pub files_removed: usize,
}

impl std::fmt::Display for DeadRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the launcher of run {} (pid {}) died without cleaning up: killed {} orphaned \
             service process(es) {:?}, removed {} dead iceoryx2 node(s) and {} shared-memory \
             file(s)",
            self.prefix,
            self.launcher_pid,
            self.killed.len(),
            self.killed,
            self.dead_nodes,
            self.files_removed
        )?;
        if !self.survivors.is_empty() {
            write!(f, "; still alive after SIGKILL: {:?}", self.survivors)?;
        }
        Ok(())
    }
}

/// Removes the iceoryx2 resources of every dead node of `prefix`; returns how many.
fn clean_dead_nodes(prefix: &str) -> usize {
    let Ok(cfg) = iox2_config(prefix) else {
        return 0;
    };
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    dead.into_iter()
        .filter_map(|view| view.try_remove_stale_resources().ok())
        .count()
}

/// Cleans up one dead run: kills its orphans, removes its nodes and files and its record.
pub fn clean_dead_run(run_dir: &Path, record: &RunFile) -> DeadRun {
    let orphans: Vec<u32> = record
        .children
        .iter()
        .copied()
        .filter(|&pid| process_alive(pid) && belongs_to_run(pid, &record.prefix))
        .collect();
    for &pid in &orphans {
        let p = Pid::from_raw(pid as i32);
        let _ = kill(p, Signal::SIGKILL);
        let _ = kill(p, Signal::SIGCONT);
    }
    // they are not our children: init reaps them; give it a moment
    for _ in 0..100 {
        if orphans.iter().all(|&pid| !process_alive(pid)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let survivors: Vec<u32> = orphans
        .iter()
        .copied()
        .filter(|&pid| process_alive(pid))
        .collect();
    let dead_nodes = clean_dead_nodes(&record.prefix);
    let (found, _failed) = remove_run_files(&record.prefix);
    let _ = std::fs::remove_file(run_record_path(run_dir, &record.prefix));
    DeadRun {
        prefix: record.prefix.clone(),
        launcher_pid: record.pid,
        killed: orphans,
        survivors,
        dead_nodes,
        files_removed: found.len(),
    }
}

/// Every run record in `run_dir` whose launcher is gone, cleaned up (see the module docs).
/// `own_pid` is this launcher (never a dead run).
pub fn clean_dead_runs(run_dir: &Path, own_pid: u32) -> Vec<DeadRun> {
    let Ok(entries) = std::fs::read_dir(run_dir) else {
        return Vec::new();
    };
    let mut cleaned = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with("run-") && name.ends_with(".json")) {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(entry.path()) else {
            continue;
        };
        let Ok(record) = serde_json::from_str::<RunFile>(&text) else {
            tracing::warn!(file = %entry.path().display(), "unreadable run record; left alone");
            continue;
        };
        if record.pid == own_pid || process_alive(record.pid) {
            continue;
        }
        cleaned.push(clean_dead_run(run_dir, &record));
    }
    cleaned
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_liveness_is_from_proc() {
        let dir = tempfile::tempdir().expect("tempdir");
        let rec = RunFile {
            prefix: "fsorph_".into(),
            pid: std::process::id(),
            config: PathBuf::from("c.toml"),
            children: vec![1, 2],
        };
        write_run_record(dir.path(), &rec).expect("write");
        let back = read_run_record(dir.path(), "fsorph_").expect("read");
        assert_eq!(back.children, vec![1, 2]);
        assert!(process_alive(std::process::id()));
        assert!(!process_alive(0));
        // our own record: a live launcher, left alone
        assert!(clean_dead_runs(dir.path(), 0).is_empty());
        assert!(run_record_path(dir.path(), "fsorph_").exists());
    }

    #[test]
    fn a_dead_launchers_orphan_is_killed_and_its_record_removed() {
        let dir = tempfile::tempdir().expect("tempdir");
        let prefix = format!("fsorphan{}x_", std::process::id());
        // an "orphan": a process with the dead run's prefix in its environment
        let mut orphan = std::process::Command::new("sleep")
            .arg("30")
            .env(ipc_types::ENV_IOX2_PREFIX, &prefix)
            .spawn()
            .expect("spawn sleep");
        // a stranger with another prefix must survive
        let mut stranger = std::process::Command::new("sleep")
            .arg("30")
            .env(ipc_types::ENV_IOX2_PREFIX, "someone_else_")
            .spawn()
            .expect("spawn sleep");
        // a launcher pid that is surely gone: a child that already exited and was reaped
        let mut gone = std::process::Command::new("true").spawn().expect("true");
        let gone_pid = gone.id();
        let _ = gone.wait();
        let rec = RunFile {
            prefix: prefix.clone(),
            pid: gone_pid,
            config: PathBuf::from("c.toml"),
            children: vec![orphan.id(), stranger.id()],
        };
        write_run_record(dir.path(), &rec).expect("write");
        let shm_file = PathBuf::from("/dev/shm").join(format!("{prefix}leftover"));
        let _ = std::fs::write(&shm_file, b"x");
        let cleaned = clean_dead_runs(dir.path(), std::process::id());
        assert_eq!(cleaned.len(), 1, "{cleaned:?}");
        assert_eq!(cleaned[0].killed, vec![orphan.id()]);
        // our own child: reap it to see it gone
        let status = orphan.wait().expect("wait");
        assert!(!status.success());
        assert!(process_alive(stranger.id()));
        assert!(!run_record_path(dir.path(), &prefix).exists());
        assert!(!shm_file.exists(), "the dead run's files are removed");
        assert!(cleaned[0].to_string().contains("killed 1 orphaned"));
        let _ = stranger.kill();
        let _ = stranger.wait();
    }
}
