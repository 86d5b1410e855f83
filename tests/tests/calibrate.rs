//! `freespace calibrate` end to end: the real binary against a real `freespace-user-input`
//! (its scripted simulated head playing the person), and the "no running system" errors.
//!
//! Build the binaries first: `cargo build -p launcher -p user-input --bins`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use freespace_tests::{bin, leftover_files, unique_prefix};
use service_runtime::monotonic_ns;
use user_input::HeadCalibration;

/// A guard against a hung process, never a timing assertion.
const GUARD: Duration = Duration::from_secs(180);

/// Seconds each calibration phase waits before it measures (the head is moving).
const SETTLE_S: f64 = 5.0;
/// Settle plus the calibrator's 2 s hold.
const PHASE_S: f64 = SETTLE_S + 2.0;

/// The scripted person: upright until the first phase is done, then each tilt for one
/// phase. Segment k starts at `k * PHASE_S + 2.0` scenario seconds, so the calibration's
/// first sample may come anywhere from 2.7 s before to 1.7 s after scenario time 0 and
/// every hold still falls inside its posture.
fn head_script() -> String {
    let mut s = String::from("[head]\nnoise_v = 0.005\nseed = 3\n");
    let postures = [(0.0, 90.0), (0.0, -90.0), (90.0, 0.0), (-90.0, 0.0)];
    for (k, (pitch, roll)) in postures.iter().enumerate() {
        let start = (k + 1) as f64 * PHASE_S + 2.0;
        s.push_str(&format!(
            "[[head.segment]]\nstart_s = {start}\nduration_s = {PHASE_S}\npitch_deg = {pitch}\nroll_deg = {roll}\nramp_s = 0.3\n"
        ));
    }
    s
}

/// Waits for a child, killing it when it outlives the guard.
fn wait_output(mut child: Child) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > GUARD {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

/// No file of the prefix may remain but iceoryx2's global management segment (kept on
/// purpose, as after every run); that one is removed too.
fn assert_clean(prefix: &str) {
    let files = leftover_files(prefix);
    let unexpected = service_runtime::cleanup::unexpected_leftovers(&files);
    service_runtime::cleanup::remove_files(&files);
    assert!(unexpected.is_empty(), "left behind: {unexpected:?}");
}

/// `freespace calibrate ARGS`; with `tmpdir`, the default run dir (temp dir /
/// freespace-runs) is the test's own.
fn calibrate(args: &[&str], tmpdir: Option<&Path>) -> Command {
    let mut cmd = Command::new(bin("freespace"));
    cmd.arg("calibrate").args(args);
    if let Some(t) = tmpdir {
        cmd.env("TMPDIR", t);
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

#[test]
fn a_scripted_head_on_the_live_topic_gives_its_true_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("freespace.toml");
    std::fs::write(&config, "[user_input]\nsource = \"sim\"\n").unwrap();
    let scenario = dir.path().join("head.toml");
    std::fs::write(&scenario, head_script()).unwrap();
    let prefix = unique_prefix("cal");
    let run_start_ns = monotonic_ns() + 1_500_000_000;
    let mut service = Command::new(bin("freespace-user-input"))
        .arg("--config")
        .arg(&config)
        .env(ipc_types::ENV_IOX2_PREFIX, &prefix)
        .env(ipc_types::ENV_SERVICE_NAME, "user-input")
        .env(ipc_types::ENV_SCENARIO, &scenario)
        .env(
            user_input::service::ENV_RUN_START_NS,
            run_start_ns.to_string(),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();

    let out = dir.path().join("cal.toml");
    let out_text = out.display().to_string();
    let settle = SETTLE_S.to_string();
    // calibrate opens input/head and never creates it: wait until the service has made it
    // (a subscription of our own, dropped at once), then calibrate once
    let start = Instant::now();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    while launcher::calibrate::HeadSubscription::open(&prefix, Duration::from_secs(1), stop.clone())
        .is_err()
    {
        assert!(
            start.elapsed() < GUARD,
            "user-input never made its input/head topic"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let output = wait_output(
        calibrate(
            &[
                "--out",
                &out_text,
                "--prefix",
                &prefix,
                "--settle-s",
                &settle,
                "--timeout-s",
                "10",
                "--user",
                "e2e",
            ],
            None,
        )
        .spawn()
        .unwrap(),
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(service.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let status = service.wait().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "calibrate failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(status.success(), "user-input exited {status:?}");

    let cal = HeadCalibration::load(&out).unwrap();
    assert_eq!(cal.user, "e2e");
    // the simulator's sensor is the default calibration
    let truth = HeadCalibration::default();
    for (side, got, want) in [
        ("left", cal.roll.left_v_per_g, truth.roll.left_v_per_g),
        ("right", cal.roll.right_v_per_g, truth.roll.right_v_per_g),
        (
            "forward",
            cal.pitch.forward_v_per_g,
            truth.pitch.forward_v_per_g,
        ),
        (
            "backward",
            cal.pitch.backward_v_per_g,
            truth.pitch.backward_v_per_g,
        ),
    ] {
        assert!(
            (got / want - 1.0).abs() < 0.02,
            "{side}: {got} vs {want}\n{stdout}"
        );
    }
    assert!((cal.pitch.rest_v - 2.5).abs() < 0.01 && (cal.roll.rest_v - 2.5).abs() < 0.01);
    assert!(stdout.contains("step 5 of 5: backward"), "{stdout}");
    assert!(stdout.contains("calibration written to"), "{stdout}");
    assert!(stdout.contains("roll:  rest 2.50"), "{stdout}");

    // a second calibration would overwrite it: refused before anything starts
    let output = wait_output(
        calibrate(&["--out", &out_text, "--prefix", &prefix], None)
            .spawn()
            .unwrap(),
    );
    assert_eq!(output.status.code(), Some(service_runtime::EXIT_RUNTIME));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("pass --force"), "{stderr}");
    assert_clean(&prefix);
}

#[test]
fn without_a_running_system_it_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cal.toml");
    let out_text = out.display().to_string();
    // no run file at all
    let output = wait_output(
        calibrate(&["--out", &out_text], Some(dir.path()))
            .spawn()
            .unwrap(),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(service_runtime::EXIT_RUNTIME),
        "{stderr}"
    );
    assert!(stderr.contains("no running launcher found"), "{stderr}");

    // a run file left by a launcher that is gone
    let run_dir = dir.path().join("freespace-runs");
    std::fs::create_dir_all(&run_dir).unwrap();
    let prefix = unique_prefix("calgone");
    std::fs::write(
        run_dir.join("current.json"),
        format!(
            r#"{{"prefix":"{prefix}","pid":{},"config":"x.toml"}}"#,
            i32::MAX
        ),
    )
    .unwrap();
    let output = wait_output(
        calibrate(&["--out", &out_text], Some(dir.path()))
            .spawn()
            .unwrap(),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("which is not running"), "{stderr}");

    // a prefix with no user-input service
    let output = wait_output(
        calibrate(
            &["--out", &out_text, "--prefix", &prefix, "--timeout-s", "1"],
            None,
        )
        .spawn()
        .unwrap(),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("has no freespace/input/head topic"),
        "{stderr}"
    );
    assert!(!out.exists());
    assert_clean(&prefix);
}
