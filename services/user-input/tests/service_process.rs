//! The `freespace-user-input` binary as a process: it plays a head script (or a CSV
//! recording) and publishes `input/head`; the test subscribes with its own iceoryx2 prefix,
//! checks that window, commands and quality follow the script by the messages' stamps
//! (scenario time), then stops it with SIGTERM and checks that no shared memory is left.
//!
//! The tests of this file run one at a time (a lock): a 2-core machine's worth of processes
//! at once would test the scheduler. No test asserts a maximum runtime; waits are generous
//! guards that fail with what was seen.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use ipc_types::{HeadCommand, HeadQuality, HeadWindow, INPUT_HEAD};
use service_runtime::cleanup::{
    leftover_files, remove_run_files, search_roots, unexpected_leftovers,
};
use service_runtime::{monotonic_ns, open_topic};

const GUARD: Duration = Duration::from_secs(60);

fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn unique_prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("fsui{tag}{}x{nanos:x}_", std::process::id())
}

/// One running `freespace-user-input` with its own prefix, config and log.
struct Service {
    child: Option<Child>,
    prefix: String,
    log: PathBuf,
    run_start_ns: u64,
    _dir: tempfile::TempDir,
}

impl Service {
    /// Writes `config` (and `files`) into a temp dir and starts the binary there.
    fn start(tag: &str, config: &str, files: &[(&str, &str)], scenario: Option<&str>) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let config_path = dir.path().join("freespace.toml");
        std::fs::write(&config_path, config).unwrap();
        for (name, text) in files {
            std::fs::write(dir.path().join(name), text).unwrap();
        }
        let log = dir.path().join("service.log");
        let prefix = unique_prefix(tag);
        // Scenario time 0 lies 1.5 s ahead: the process has time to start before the
        // script begins, however busy the machine is (before 0 the head is upright).
        let run_start_ns = monotonic_ns() + 1_500_000_000;
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_freespace-user-input"));
        cmd.arg("--config")
            .arg(&config_path)
            .env(ipc_types::ENV_IOX2_PREFIX, &prefix)
            .env(ipc_types::ENV_SERVICE_NAME, "user-input")
            .env(
                user_input::service::ENV_RUN_START_NS,
                run_start_ns.to_string(),
            )
            .env_remove(ipc_types::ENV_SCENARIO)
            .env(service_runtime::logging::ENV_LOG, "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap());
        if let Some(s) = scenario {
            cmd.env(ipc_types::ENV_SCENARIO, dir.path().join(s));
        }
        let child = cmd.spawn().expect("start freespace-user-input");
        Self {
            child: Some(child),
            prefix,
            log,
            run_start_ns,
            _dir: dir,
        }
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Scenario time of a message, s.
    fn t_s(&self, m: &HeadCommand) -> f64 {
        (m.header.stamp_ns as f64 - self.run_start_ns as f64) * 1e-9
    }

    /// SIGTERM, then the exit code (SIGKILL and a failure after the guard).
    fn stop(&mut self) -> Option<i32> {
        let mut child = self.child.take()?;
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .unwrap();
        let start = Instant::now();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                return status.code();
            }
            if start.elapsed() > GUARD {
                let _ = child.kill();
                let _ = child.wait();
                panic!("did not stop on SIGTERM; log:\n{}", self.log_text());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits for the process to exit on its own.
    fn wait_exit(&mut self) -> Option<i32> {
        let child = self.child.as_mut()?;
        let start = Instant::now();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                self.child = None;
                return status.code();
            }
            assert!(
                start.elapsed() < GUARD,
                "did not exit; log:\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// After the process and every observer are gone: nothing of the prefix may be left but
    /// iceoryx2's global management segment, which is then removed like the launcher does.
    fn check_no_shared_memory_left(&self) {
        let files = leftover_files(&self.prefix, &search_roots());
        let unexpected = unexpected_leftovers(&files);
        let (_, failed) = remove_run_files(&self.prefix);
        assert!(
            unexpected.is_empty(),
            "shared-memory files left behind: {unexpected:?}"
        );
        assert!(failed.is_empty(), "could not remove {failed:?}");
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = remove_run_files(&self.prefix);
    }
}

fn observer(prefix: &str) -> Node<ipc::Service> {
    let cfg = service_runtime::iox2_config(prefix).unwrap();
    NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

/// Receives `input/head` until `done` says so; every message must validate.
fn collect(
    svc: &Service,
    node: &Node<ipc::Service>,
    done: impl Fn(&Service, &[HeadCommand]) -> bool,
) -> Vec<HeadCommand> {
    let topic = open_topic::<HeadCommand>(node, &INPUT_HEAD).unwrap();
    let sub = topic
        .subscriber_builder()
        .buffer_size(INPUT_HEAD.subscriber_buffer)
        .create()
        .unwrap();
    let start = Instant::now();
    let mut got: Vec<HeadCommand> = Vec::new();
    while !done(svc, &got) {
        assert!(
            start.elapsed() < GUARD,
            "{} messages, the last: {:?}\nlog:\n{}",
            got.len(),
            got.last(),
            svc.log_text()
        );
        match sub.receive().unwrap() {
            Some(s) => {
                let m = *s;
                m.validate()
                    .unwrap_or_else(|e| panic!("invalid message {m:?}: {e}"));
                got.push(m);
            }
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    got
}

/// The messages stamped inside `[from_s, to_s]` of scenario time.
fn between(svc: &Service, msgs: &[HeadCommand], from_s: f64, to_s: f64) -> Vec<HeadCommand> {
    msgs.iter()
        .filter(|m| (from_s..=to_s).contains(&svc.t_s(m)))
        .copied()
        .collect()
}

fn assert_all(
    svc: &Service,
    msgs: &[HeadCommand],
    (from_s, to_s): (f64, f64),
    what: &str,
    ok: impl Fn(&HeadCommand) -> bool,
) {
    let part = between(svc, msgs, from_s, to_s);
    assert!(
        part.len() >= 5,
        "{what}: only {} messages in {from_s}..{to_s} s",
        part.len()
    );
    for m in &part {
        assert!(ok(m), "{what} at t = {:.3} s: {m:?}", svc.t_s(m));
    }
}

const CONFIG_SIM: &str = "[user_input]\nsource = \"sim\"\nrate_hz = 50.0\n";

const SCENARIO: &str = r#"
[scenario]
name = "head-test"

[head]
noise_v = 0.005
seed = 3

# left 25 deg: turn command 0.5
[[head.segment]]
start_s = 1.0
duration_s = 2.0
roll_deg = 25.0
ramp_s = 0.1

# backward 32.5 deg: forward command -0.75
[[head.segment]]
start_s = 3.5
duration_s = 1.5
pitch_deg = -32.5
ramp_s = 0.1

# a dropped head: rejected
[[head.segment]]
start_s = 5.5
duration_s = 1.0
pitch_deg = 60.0

# the sensor goes silent for good
[[head.dropout]]
start_s = 7.0
duration_s = inf
"#;

fn quality(m: &HeadCommand) -> u32 {
    m.quality
}

#[test]
fn the_published_commands_follow_the_head_script_and_loss_is_reported() {
    let _g = serial();
    let mut svc = Service::start(
        "sim",
        CONFIG_SIM,
        &[("scenario.toml", SCENARIO)],
        Some("scenario.toml"),
    );
    let node = observer(&svc.prefix);
    let msgs = collect(&svc, &node, |svc, got| {
        got.last().is_some_and(|m| svc.t_s(m) > 7.5)
    });
    let good = HeadQuality::Good as u32;
    let lost = HeadQuality::Lost as u32;
    assert_all(&svc, &msgs, (0.3, 0.9), "upright", |m| {
        quality(m) == good
            && m.window == HeadWindow::Neutral as u32
            && m.forward_cmd == 0.0
            && m.turn_cmd == 0.0
    });
    assert_all(&svc, &msgs, (2.0, 2.85), "left 25 deg", |m| {
        quality(m) == good
            && m.window == HeadWindow::Command as u32
            && (m.turn_cmd - 0.5).abs() < 0.05
            && m.forward_cmd == 0.0
            && (m.angle_rad[1].to_degrees() - 25.0).abs() < 1.5
    });
    assert_all(&svc, &msgs, (4.5, 4.85), "backward 32.5 deg", |m| {
        quality(m) == good
            && m.window == HeadWindow::Command as u32
            && (m.forward_cmd + 0.75).abs() < 0.05
            && m.turn_cmd == 0.0
    });
    assert_all(&svc, &msgs, (6.2, 6.5), "dropped head", |m| {
        quality(m) == good
            && m.window == HeadWindow::Rejected as u32
            && m.forward_cmd == 0.0
            && m.turn_cmd == 0.0
    });
    assert_all(&svc, &msgs, (7.2, 100.0), "sensor silent", |m| {
        quality(m) == lost
            && m.window == HeadWindow::Neutral as u32
            && m.forward_cmd == 0.0
            && m.turn_cmd == 0.0
    });
    // raw voltages: the pitch axis of the dropped head reads 2.5 + 1.7 sin 60
    let dropped = between(&svc, &msgs, 6.0, 6.4);
    let v = dropped[0].raw_voltage_v[0];
    assert!(
        (v - (2.5 + 1.7 * 60f32.to_radians().sin())).abs() < 0.03,
        "{v}"
    );
    // sequence numbers advance by one (the subscriber's queue may drop some under load)
    assert!(msgs.windows(2).all(|w| w[1].header.seq > w[0].header.seq));
    assert!(msgs
        .windows(2)
        .all(|w| w[1].header.stamp_ns > w[0].header.stamp_ns));
    drop(node);
    assert_eq!(svc.stop(), Some(0), "log:\n{}", svc.log_text());
    let log = svc.log_text();
    assert!(
        log.contains("head stream lost"),
        "the loss must be logged:\n{log}"
    );
    svc.check_no_shared_memory_left();
}

#[test]
fn the_stream_is_lost_when_the_csv_recording_ends() {
    let _g = serial();
    let roll_v = 2.5 + 1.7 * 25f64.to_radians().sin();
    let mut csv = String::from("t_s,voltage_pitch_v,voltage_roll_v\n");
    for i in 0..=75 {
        let t = f64::from(i) * 0.02;
        let v = if t >= 0.3 { roll_v } else { 2.5 };
        csv.push_str(&format!("{t:.2},2.5,{v:.4}\n"));
    }
    let config = "[user_input]\nsource = \"csv\"\ncsv_path = \"head.csv\"\n";
    let mut svc = Service::start("csv", config, &[("head.csv", &csv)], None);
    let node = observer(&svc.prefix);
    let msgs = collect(&svc, &node, |svc, got| {
        got.last().is_some_and(|m| svc.t_s(m) > 2.0)
    });
    // the recording's end (1.5 s) plus the staleness limit (0.1 s), with a frame of slack
    assert_all(&svc, &msgs, (1.65, 100.0), "after the recording", |m| {
        m.quality == HeadQuality::Lost as u32 && m.forward_cmd == 0.0 && m.turn_cmd == 0.0
    });
    // before its end, the recorded tilt commanded a left turn
    let during = between(&svc, &msgs, 1.3, 1.5);
    assert!(during.len() >= 5, "{} messages in 1.3..1.5 s", during.len());
    for m in &during {
        assert_eq!(m.quality, HeadQuality::Good as u32, "{m:?}");
        assert!((m.turn_cmd - 0.5).abs() < 0.05, "{m:?}");
    }
    drop(node);
    assert_eq!(svc.stop(), Some(0));
    let log = svc.log_text();
    assert!(log.contains("the head recording ended"), "{log}");
    assert!(log.contains("head stream lost"), "{log}");
    svc.check_no_shared_memory_left();
}

#[test]
fn a_bad_calibration_file_is_a_config_error_naming_every_problem() {
    let _g = serial();
    let config = "[user_input]\ncalibration_file = \"me.toml\"\n";
    let cal = "[roll]\nleft_v_per_g = 0.0\n[windows]\nneutral_deg = 50.0\n";
    let mut svc = Service::start("cal", config, &[("me.toml", cal)], None);
    assert_eq!(svc.wait_exit(), Some(service_runtime::EXIT_CONFIG));
    let log = svc.log_text();
    assert!(log.contains("me.toml"), "{log}");
    assert!(log.contains("roll.left_v_per_g = 0"), "{log}");
    assert!(log.contains("windows.command_max_deg = 40"), "{log}");
    svc.check_no_shared_memory_left();
    // and an invalid section is one too, before anything starts
    let mut svc = Service::start(
        "cfg",
        "[user_input]\nrate_hz = 0.0\nsource = \"csv\"\n",
        &[],
        None,
    );
    assert_eq!(svc.wait_exit(), Some(service_runtime::EXIT_CONFIG));
    let log = svc.log_text();
    assert!(
        log.contains("rate_hz = 0") && log.contains("needs csv_path"),
        "{log}"
    );
    svc.check_no_shared_memory_left();
}
