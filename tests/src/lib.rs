//! Helpers shared by the process tests, the benchmarks, and their fixture binaries.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)] // test support: a panic is how a test fails
//!
//! A [`TestRun`] starts the real `freespace` launcher with a config written for the test,
//! its own iceoryx2 prefix and its own events log, and offers waits on the events. Every
//! run is stopped (SIGTERM, then SIGKILL) when the value is dropped, and the test checks
//! that no shared-memory file of its prefix remains.

pub mod bench;
pub mod intention;
pub mod joystick_emulator;
pub mod lockstep;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The folder that holds the workspace's binaries (`target/debug` or `target/release`),
/// found from the running test binary (`target/<profile>/deps/<test>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let mut dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir
}

/// A workspace binary by name; panics with a clear message when it was not built (tests
/// only).
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} is missing: build the workspace first (`cargo build --workspace --bins`)",
        p.display()
    );
    p
}

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// A unique iceoryx2 prefix for one test.
pub fn unique_prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("fst{}{}x{:x}_", tag, std::process::id(), nanos)
}

/// Every file in the shm tmpfs and the iceoryx2 root dir whose name holds `prefix`.
pub fn leftover_files(prefix: &str) -> Vec<PathBuf> {
    use service_runtime::cleanup::{leftover_files, search_roots};
    leftover_files(prefix, &search_roots())
}

/// A small capture + actuation config for tests: 320x240 frames (the debug build renders
/// them quickly), the sim chair, and whatever extra services the test adds.
pub fn base_config(extra_services: &str, capture_policy: &str) -> String {
    let scenarios = workspace_root().join("config/scenarios");
    format!(
        r#"
[launcher]
tick_ms = 5
status_line = false
run_dir = "{run_dir}"

[[service]]
name = "capture"
bin = "freespace-capture"
[service.policy]
{capture_policy}

[[service]]
name = "actuation"
bin = "freespace-actuation"
[service.policy]
term_grace_ms = 3000

{extra_services}

[capture]
source = "sim"
fps = 15.0
[capture.camera]
width_px = 320
height_px = 240
fx_px = 246.5
fy_px = 246.5
cx_px = 160.0
cy_px = 120.0
baseline_m = 0.12
mount_height_m = 1.0
mount_forward_m = 0.30
mount_pitch_down_deg = 10.0
[capture.sim]
scenario = "corridor"
scenarios_dir = "{scenarios}"

[actuation]
driver = "sim"
"#,
        run_dir = std::env::temp_dir().join("freespace-test-runs").display(),
        scenarios = scenarios.display(),
    )
}

/// `config/freespace.toml` as it ships, with only what a test must change: a run dir of
/// its own (the run file must not meet another run's) and the scenarios folder by its
/// absolute path (the copy lives elsewhere).
pub fn default_config(run_dir: &Path) -> String {
    let root = workspace_root();
    let text = std::fs::read_to_string(root.join("config/freespace.toml")).expect("read");
    let scenarios = "scenarios_dir = \"scenarios\"";
    assert!(text.contains(scenarios), "the default config changed");
    assert!(
        text.contains("\n[launcher]\n"),
        "the default config changed"
    );
    text.replace(
        scenarios,
        &format!(
            "scenarios_dir = \"{}\"",
            root.join("config/scenarios").display()
        ),
    )
    .replace(
        "\n[launcher]\n",
        &format!("\n[launcher]\nrun_dir = \"{}\"\n", run_dir.display()),
    )
}

/// A `[[service]]` entry for the drive fixture with the given arguments and policy lines.
pub fn fixture_service(args: &[&str], policy: &str) -> String {
    let args: Vec<String> = args.iter().map(|a| format!("{a:?}")).collect();
    format!(
        "[[service]]\nname = \"drive-fixture\"\nbin = \"drive-fixture\"\nsection = \"\"\nargs = [{}]\n[service.policy]\n{policy}\n",
        args.join(", ")
    )
}

/// A running `freespace run` under test.
#[derive(Debug)]
pub struct TestRun {
    /// the run's iceoryx2 prefix
    pub prefix: String,
    /// the events log
    pub events_path: PathBuf,
    /// the config file
    pub config_path: PathBuf,
    child: Option<Child>,
    _dir: tempfile::TempDir,
    read_pos: usize,
    /// every event read so far
    pub events: Vec<Value>,
}

impl TestRun {
    /// Writes `config` to a temp dir and starts `freespace run` on it.
    pub fn start(tag: &str, config: &str, extra_args: &[&str]) -> Self {
        Self::start_logged(tag, config, extra_args, None)
    }

    /// [`TestRun::start`] with the launcher's and its services' output (the tracing log,
    /// the verdict table) written to `log` instead of this process's stdout and stderr.
    pub fn start_logged(tag: &str, config: &str, extra_args: &[&str], log: Option<&Path>) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let config_path = dir.path().join("freespace.toml");
        std::fs::write(&config_path, config).expect("write config");
        let events_path = dir.path().join("events.jsonl");
        let prefix = unique_prefix(tag);
        let mut command = Command::new(bin("freespace"));
        command
            .arg("run")
            .arg("--config")
            .arg(&config_path)
            .arg("--events")
            .arg(&events_path)
            .arg("--prefix")
            .arg(&prefix)
            .arg("--quiet")
            .args(extra_args)
            .stdin(Stdio::null());
        if let Some(log) = log {
            let out = std::fs::File::create(log).expect("create the run's log file");
            let err = out.try_clone().expect("clone the log file handle");
            command.stdout(out).stderr(err);
        }
        let child = command.spawn().expect("start freespace run");
        Self {
            prefix,
            events_path,
            config_path,
            child: Some(child),
            _dir: dir,
            read_pos: 0,
            events: Vec::new(),
        }
    }

    /// The launcher's pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Reads the events that arrived since the last call.
    pub fn poll_events(&mut self) {
        let Ok(f) = std::fs::File::open(&self.events_path) else {
            return;
        };
        let reader = BufReader::new(f);
        for (i, line) in reader.lines().enumerate() {
            let Ok(line) = line else { break };
            if i < self.read_pos {
                continue;
            }
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                self.events.push(v);
                self.read_pos = i + 1;
            } else {
                // a line being written: read it next time
                break;
            }
        }
    }

    /// Waits until an event after index `from` satisfies `pred`; returns its index.
    /// Panics (the test fails) after `timeout`, printing the events seen.
    pub fn wait_event(
        &mut self,
        from: usize,
        timeout: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> usize {
        let start = Instant::now();
        loop {
            self.poll_events();
            if let Some(i) = self.events.iter().skip(from).position(&pred) {
                return from + i;
            }
            if start.elapsed() > timeout {
                let tail: Vec<String> = self.events.iter().map(Value::to_string).collect();
                panic!(
                    "event not seen within {timeout:?}; events:\n{}",
                    tail.join("\n")
                );
            }
            if let Some(child) = self.child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    self.poll_events();
                    if let Some(i) = self.events.iter().skip(from).position(&pred) {
                        return from + i;
                    }
                    panic!(
                        "the launcher exited ({status}) before the event; events:\n{:#?}",
                        self.events
                    );
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Runs `freespace <args> --prefix P` against this run and returns (exit code, stdout).
    pub fn ctl(&self, args: &[&str]) -> (i32, String) {
        let out = Command::new(bin("freespace"))
            .args(args)
            .arg("--prefix")
            .arg(&self.prefix)
            .output()
            .expect("run freespace control command");
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned()
                + &String::from_utf8_lossy(&out.stderr),
        )
    }

    /// Sends SIGTERM to the launcher and waits for it (SIGKILL after `timeout`); returns
    /// its exit code.
    pub fn stop(&mut self, timeout: Duration) -> Option<i32> {
        let mut child = self.child.take()?;
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let start = Instant::now();
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                self.poll_events();
                return status.code();
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                let _ = child.wait();
                self.poll_events();
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits for the launcher to exit on its own; returns its exit code.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let child = self.child.as_mut()?;
        let start = Instant::now();
        loop {
            if let Ok(Some(status)) = child.try_wait() {
                self.child = None;
                self.poll_events();
                return status.code();
            }
            if start.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        let _ = self.stop(Duration::from_secs(10));
    }
}

/// A node on a test run's prefix for the test itself to observe or inject on (signal
/// handling off: the test process must not swallow the harness's signals).
pub fn observer_node(prefix: &str) -> iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service> {
    use iceoryx2::prelude::*;
    let cfg = service_runtime::iox2_config(prefix).expect("prefix");
    NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node")
}

/// Serialises the process tests of one test binary: several runs of a 2-core machine's
/// worth of processes at once would test the scheduler, not the software.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// `event` field of an event.
pub fn kind(v: &Value) -> &str {
    v["event"].as_str().unwrap_or("")
}

/// `mono_ns` field of an event.
pub fn mono_ns(v: &Value) -> u64 {
    v["mono_ns"].as_u64().unwrap_or(0)
}
