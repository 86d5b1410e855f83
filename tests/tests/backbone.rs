//! The backbone over real processes: frames flow, the actuator stops on every doubt, the
//! watchdog restarts and fails services, swap keeps the other services, shutdown leaves no
//! shared memory, bad configs are rejected with every problem listed.
//!
//! Every test starts its own `freespace run` with its own iceoryx2 prefix. The tests of
//! this file run one at a time (a shared lock): several runs of a 2-core machine's worth
//! of processes at once would test the machine's scheduler, not the software. No test
//! asserts a maximum runtime; waits are generous timeouts that fail with the events seen.

#![allow(clippy::expect_used)] // test helpers: a panic is how a test fails

use std::time::{Duration, Instant};

use freespace_tests::{
    base_config, bin, fixture_service, kind, leftover_files, observer_node, serial, TestRun,
};
use ipc_types::{ChairState, StereoFrameHeader, CHAIR_STATE, STEREO_FRAME};
use service_runtime::{open_slice_topic, open_topic};

const WAIT: Duration = Duration::from_secs(30);

/// Stops the run and checks it left no shared memory behind.
fn finish(mut run: TestRun) -> Option<i32> {
    let code = run.stop(Duration::from_secs(15));
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    code
}

fn driving(e: &serde_json::Value) -> bool {
    kind(e) == "actuator_state" && e["state"] == "driving"
}

#[test]
fn frames_flow_from_capture_to_a_subscriber() {
    let _g = serial();
    let mut run = TestRun::start("flow", &base_config("", ""), &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "capture"
    });
    let node = observer_node(&run.prefix);
    let svc =
        open_slice_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME).expect("open stereo/frame");
    let sub = svc.subscriber_builder().create().expect("subscribe");
    let start = Instant::now();
    let mut got: Vec<(StereoFrameHeader, f64, f64, bool)> = Vec::new();
    while got.len() < 10 {
        assert!(start.elapsed() < WAIT, "only {} frames arrived", got.len());
        match sub.receive().expect("receive") {
            Some(s) => {
                let h = *s.user_header();
                h.validate(s.payload().len()).expect("valid frame");
                let (left, right) = s.payload().split_at(h.image_bytes());
                let mean =
                    |img: &[u8]| img.iter().map(|&b| f64::from(b)).sum::<f64>() / img.len() as f64;
                let var = |img: &[u8]| {
                    let m = mean(img);
                    img.iter().map(|&b| (f64::from(b) - m).powi(2)).sum::<f64>() / img.len() as f64
                };
                got.push((h, var(left), var(right), left != right));
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    for w in got.windows(2) {
        assert!(
            w[1].0.header.seq > w[0].0.header.seq,
            "sequence must advance"
        );
        assert!(
            w[1].0.header.stamp_ns > w[0].0.header.stamp_ns,
            "stamps must advance"
        );
    }
    for (h, var_l, var_r, differ) in &got {
        assert_eq!((h.width_px, h.height_px), (320, 240));
        assert_eq!(
            h.header.source_stamp_ns, h.header.stamp_ns,
            "a frame is its own source"
        );
        assert_eq!(h.has_pose, 1, "the sim source reports its pose");
        assert!(
            *var_l > 50.0 && *var_r > 50.0,
            "images must be textured (variance {var_l}, {var_r})"
        );
        assert!(*differ, "left and right must differ (stereo)");
    }
    drop(sub);
    drop(svc);
    drop(node);
    assert_eq!(finish(run), Some(0));
}

#[test]
fn actuation_stops_when_commands_stop() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(
            &["--speed-mps", "0.4"],
            "restart = \"never\"\nrequired = false",
        ),
        "",
    );
    let mut run = TestRun::start("deadman", &cfg, &[]);
    let i = run.wait_event(0, WAIT, driving);
    std::thread::sleep(Duration::from_millis(500));
    let (code, out) = run.ctl(&["fault", "drive-fixture", "crash"]);
    assert_eq!(code, 0, "{out}");
    // (a scheduling hiccup of the machine may stop the chair earlier, for a moment: the
    // safety gate doing its job; what is checked is the stop this fault causes)
    let inj = run.wait_event(i, WAIT, |e| kind(e) == "fault_injected");
    let j = run.wait_event(inj, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopping" && e["reason"] == "deadman"
    });
    // Once stopped it stays so; by then the last command's frame is older than the
    // staleness limit too, which the gate ranks above the deadman.
    let k = run.wait_event(j, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopped"
    });
    let reason = run.events[k]["reason"].as_str().unwrap_or("");
    assert!(
        reason == "deadman" || reason == "stale_source",
        "{:?}",
        run.events[k]
    );
    finish(run);
}

#[test]
fn actuation_stops_when_the_source_frame_goes_stale() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(
            &["--speed-mps", "0.4", "--freeze-source-after-s", "4"],
            "required = false",
        ),
        "",
    );
    let mut run = TestRun::start("stale", &cfg, &[]);
    let i = run.wait_event(0, WAIT, driving);
    let j = run.wait_event(i, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopping" && e["reason"] == "stale_source"
    });
    run.wait_event(j, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopped" && e["reason"] == "stale_source"
    });
    finish(run);
}

#[test]
fn actuation_stops_when_health_reports_a_dead_service() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(&["--speed-mps", "0.4"], "required = false"),
        "restart = \"never\"",
    );
    let mut run = TestRun::start("svcdown", &cfg, &[]);
    let i = run.wait_event(0, WAIT, driving);
    let (code, out) = run.ctl(&["fault", "capture", "crash"]);
    assert_eq!(code, 0, "{out}");
    let inj = run.wait_event(i, WAIT, |e| kind(e) == "fault_injected");
    let j = run.wait_event(inj, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopping" && e["reason"] == "service_down"
    });
    assert_eq!(run.events[j]["down_service"], "capture");
    run.wait_event(i, WAIT, |e| {
        kind(e) == "service_failed" && e["service"] == "capture"
    });
    run.wait_event(j, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopped"
    });
    // a failed required service: the run reports failure
    assert_eq!(finish(run), Some(1));
}

#[test]
fn actuation_never_applies_a_command_outside_the_limits() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(
            &["--speed-mps", "1.5", "--yaw-rate-radps", "-2.0"],
            "required = false",
        ),
        "",
    );
    let mut run = TestRun::start("limits", &cfg, &[]);
    run.wait_event(0, WAIT, driving);
    let node = observer_node(&run.prefix);
    let svc = open_topic::<ChairState>(&node, &CHAIR_STATE).expect("open chair/state");
    let sub = svc
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .expect("subscribe");
    let start = Instant::now();
    let (mut n, mut max_speed, mut max_yaw) = (0, 0.0f32, 0.0f32);
    while start.elapsed() < Duration::from_secs(4) {
        while let Ok(Some(s)) = sub.receive() {
            s.validate().expect("valid chair/state");
            assert!(s.applied_speed_mps.is_finite() && s.applied_yaw_rate_radps.is_finite());
            max_speed = max_speed.max(s.applied_speed_mps.abs());
            max_yaw = max_yaw.max(s.applied_yaw_rate_radps.abs());
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(n > 50, "too few chair/state samples: {n}");
    assert!(
        max_speed <= 0.6 + 1e-4,
        "applied speed {max_speed} over the auto limit 0.6"
    );
    assert!(
        max_yaw <= 0.8 + 1e-4,
        "applied yaw rate {max_yaw} over the limit 0.8"
    );
    assert!(
        max_speed > 0.3,
        "the chair should have driven (max {max_speed})"
    );
    drop(sub);
    drop(svc);
    drop(node);
    finish(run);
}

#[test]
fn actuation_rejects_garbage_commands_and_stops() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(
            &["--speed-mps", "0.4", "--garbage-every", "10"],
            "required = false",
        ),
        "",
    );
    let mut run = TestRun::start("garbage", &cfg, &[]);
    let i = run.wait_event(0, WAIT, driving);
    run.wait_event(i, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopping" && e["reason"] == "invalid_command"
    });
    finish(run);
}

#[test]
fn watchdog_restarts_a_killed_and_a_hung_capture() {
    let _g = serial();
    let mut run = TestRun::start("restart", &base_config("", ""), &[]);
    let i = run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "capture"
    });
    std::thread::sleep(Duration::from_millis(500));
    let (code, out) = run.ctl(&["fault", "capture", "crash"]);
    assert_eq!(code, 0, "{out}");
    let j = run.wait_event(i, WAIT, |e| {
        kind(e) == "service_exited" && e["service"] == "capture"
    });
    assert_eq!(run.events[j]["status"]["signal"], 9, "{:?}", run.events[j]);
    let k = run.wait_event(j, WAIT, |e| {
        kind(e) == "service_restarted" && e["service"] == "capture"
    });
    std::thread::sleep(Duration::from_millis(800));
    let (code, out) = run.ctl(&["fault", "capture", "hang"]);
    assert_eq!(code, 0, "{out}");
    let h = run.wait_event(k, WAIT, |e| {
        kind(e) == "service_hung" && e["service"] == "capture"
    });
    let r = run.wait_event(h, WAIT, |e| {
        kind(e) == "service_restarted" && e["service"] == "capture"
    });
    // an operator restart
    std::thread::sleep(Duration::from_millis(800));
    let (code, out) = run.ctl(&["restart", "capture"]);
    assert_eq!(code, 0, "{out}");
    run.wait_event(r, WAIT, |e| {
        kind(e) == "restart_requested" && e["service"] == "capture"
    });
    run.wait_event(r, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "capture"
    });
    let (code, out) = run.ctl(&["restart", "no-such-service"]);
    assert_ne!(code, 0, "{out}");
    assert!(out.contains("no service"), "{out}");
    let (code, status) = run.ctl(&["status"]);
    assert_eq!(code, 0, "{status}");
    assert!(status.contains("capture"), "{status}");
    assert_eq!(finish(run), Some(0));
}

#[test]
fn restart_cap_marks_capture_failed_and_the_chair_stays_stopped() {
    let _g = serial();
    let cfg = base_config(
        &fixture_service(&["--speed-mps", "0.3"], "required = false"),
        "restart_cap = 2\nbackoff_initial_ms = 10\nbackoff_max_ms = 10",
    );
    let mut run = TestRun::start("cap", &cfg, &[]);
    run.wait_event(0, WAIT, driving);
    // Crash capture each time it runs again, until the watchdog gives up on it.
    let mut from = 0;
    let mut crashes = 0;
    let f = loop {
        let started = run.wait_event(from, WAIT, |e| {
            (kind(e) == "service_started" || kind(e) == "service_failed")
                && e["service"] == "capture"
        });
        if kind(&run.events[started]) == "service_failed" {
            break started;
        }
        std::thread::sleep(Duration::from_millis(300));
        let (code, out) = run.ctl(&["fault", "capture", "crash"]);
        assert!(code == 0 || out.contains("no running process"), "{out}");
        crashes += 1;
        assert!(crashes <= 10, "capture was never marked failed");
        from = started + 1;
    };
    let restarts = run.events[..f]
        .iter()
        .filter(|e| kind(e) == "service_restarted" && e["service"] == "capture")
        .count();
    assert_eq!(restarts, 2, "restart_cap = 2: two restarts, then failed");
    run.wait_event(f, WAIT, |e| {
        kind(e) == "actuator_state" && e["state"] == "stopped"
    });
    // it stays stopped: no "driving" after the failure
    std::thread::sleep(Duration::from_secs(2));
    run.poll_events();
    assert!(
        !run.events[f..].iter().any(driving),
        "the chair drove again without capture: {:#?}",
        &run.events[f..]
    );
    assert_eq!(finish(run), Some(1));
}

fn pid_of(status: &str, service: &str) -> String {
    status
        .lines()
        .find(|l| l.split_whitespace().next() == Some(service))
        .and_then(|l| l.split_whitespace().nth(2))
        .unwrap_or("")
        .to_owned()
}

#[test]
fn swap_replaces_capture_while_actuation_keeps_its_pid() {
    let _g = serial();
    let mut run = TestRun::start("swap", &base_config("", ""), &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "actuation"
    });
    std::thread::sleep(Duration::from_millis(800));
    let (_, before) = run.ctl(&["status"]);
    let capture_bin = bin("freespace-capture");
    let from = run.events.len();
    let (code, out) = run.ctl(&[
        "swap",
        "capture",
        "--bin",
        capture_bin.to_str().expect("utf8"),
    ]);
    assert_eq!(code, 0, "{out}");
    let d = run.wait_event(from, WAIT, |e| {
        kind(e) == "swap_done" && e["service"] == "capture"
    });
    let new_pid = run.events[d]["new_pid"].as_u64().expect("new pid");
    let (_, after) = run.ctl(&["status"]);
    assert_eq!(
        pid_of(&before, "actuation"),
        pid_of(&after, "actuation"),
        "{before}\n{after}"
    );
    assert_ne!(pid_of(&before, "capture"), pid_of(&after, "capture"));
    assert_eq!(pid_of(&after, "capture"), new_pid.to_string());

    // a binary that dies at start leaves the running capture in place
    let from = run.events.len();
    let (code, out) = run.ctl(&["swap", "capture", "--bin", "/bin/false"]);
    assert_eq!(code, 0, "{out}");
    run.wait_event(from, WAIT, |e| {
        kind(e) == "swap_failed" && e["service"] == "capture"
    });
    let (_, last) = run.ctl(&["status"]);
    assert_eq!(pid_of(&last, "capture"), new_pid.to_string(), "{last}");
    assert_eq!(finish(run), Some(0));
}

#[test]
fn sigint_stops_everything_and_leaves_no_shared_memory() {
    let _g = serial();
    let mut run = TestRun::start("sigint", &base_config("", ""), &[]);
    run.wait_event(0, WAIT, |e| kind(e) == "actuator_state");
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.pid() as i32),
        nix::sys::signal::Signal::SIGINT,
    );
    assert_eq!(run.wait_exit(WAIT), Some(0));
    run.wait_event(0, WAIT, |e| kind(e) == "all_stopped");
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn bad_configs_are_rejected_with_every_problem_listed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        r#"
[launcher]
tick_ms = 0
[[service]]
name = "capture"
bin = "freespace-capture"
[capture]
source = "sim"
fps = -1
colour = "blue"
[actuation]
driver = "sim"
[actuation.gate]
decel_mps2 = 0
"#,
    )
    .expect("write");
    let out = std::process::Command::new(bin("freespace"))
        .args(["run", "--config"])
        .arg(&path)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "config errors exit 78: {err}");
    for needle in ["tick_ms = 0", "colour"] {
        assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
    }
    // a second pass with only value problems lists each
    std::fs::write(
        &path,
        "[[service]]\nname = \"capture\"\nbin = \"freespace-capture\"\n[capture]\nsource = \"sim\"\nfps = -1\n[capture.camera]\nwidth_px = 0\nheight_px = 480\nfx_px = 493.0\nfy_px = 493.0\ncx_px = 320.0\ncy_px = 240.0\nbaseline_m = 0.12\nmount_height_m = 1.0\nmount_forward_m = 0.3\nmount_pitch_down_deg = 10.0\n",
    )
    .expect("write");
    let out = std::process::Command::new(bin("freespace"))
        .args(["run", "--config"])
        .arg(&path)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    for needle in ["fps = -1", "camera.width_px = 0", "camera.cx_px = 320"] {
        assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
    }

    // a bad scenario file: every problem, and the file's name
    let scen = dir.path().join("broken.toml");
    std::fs::write(&scen, "[scenario]\nname = \"broken\"\n[[world.boxes]]\ncentre = [1.0, 0.0]\nsize_m = [-1.0, 1.0, 1.0]\nwobble = 3\n").expect("write");
    let good = freespace_tests::workspace_root().join("config/freespace.toml");
    let out = std::process::Command::new(bin("freespace"))
        .args(["run", "--config"])
        .arg(&good)
        .arg("--scenario")
        .arg(&scen)
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(err.contains("broken.toml"), "the file must be named: {err}");
}

#[test]
fn dir_source_replays_png_pairs_and_skips_a_corrupt_one() {
    let _g = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    // one rendered pair, with its ground truth, through the capture binary's render tool
    let cfg_path = dir.path().join("render.toml");
    std::fs::write(&cfg_path, base_config("", "")).expect("write");
    let gt = dir.path().join("gt");
    let out = std::process::Command::new(bin("freespace-capture"))
        .arg("--config")
        .arg(&cfg_path)
        .args(["render", "--scenario"])
        .arg(freespace_tests::workspace_root().join("config/scenarios/corridor.toml"))
        .arg("--out")
        .arg(&gt)
        .output()
        .expect("render");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["left.png", "right.png", "disparity.pfm", "depth.pfm"] {
        assert!(gt.join(f).is_file(), "{f} not written");
    }
    let pfm = std::fs::read(gt.join("disparity.pfm")).expect("pfm");
    assert!(pfm.starts_with(b"Pf\n320 240\n-1.0\n"));
    assert_eq!(pfm.len(), b"Pf\n320 240\n-1.0\n".len() + 320 * 240 * 4);

    let seq = dir.path().join("seq");
    std::fs::create_dir(&seq).expect("mkdir");
    for i in 0..3 {
        std::fs::copy(gt.join("left.png"), seq.join(format!("left_{i:06}.png"))).expect("copy");
        std::fs::copy(gt.join("right.png"), seq.join(format!("right_{i:06}.png"))).expect("copy");
    }
    std::fs::write(seq.join("left_000003.png"), b"this is not a png").expect("write");
    std::fs::copy(gt.join("right.png"), seq.join("right_000003.png")).expect("copy");
    let expected = image::open(gt.join("left.png"))
        .expect("decode")
        .to_rgb8()
        .into_raw();

    let cfg = base_config("", "").replace("source = \"sim\"", "source = \"dir\"")
        + &format!(
            "\n[capture.dir]\npath = \"{}\"\nloop_playback = true\n",
            seq.display()
        );
    let mut run = TestRun::start("dir", &cfg, &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "capture"
    });
    let node = observer_node(&run.prefix);
    let svc =
        open_slice_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME).expect("open stereo/frame");
    let sub = svc.subscriber_builder().create().expect("subscribe");
    let start = Instant::now();
    let mut frames = 0;
    // 4 pairs a loop, one corrupt: 8 good frames take at least two loops past the bad one
    while frames < 8 {
        assert!(start.elapsed() < WAIT, "only {frames} frames");
        match sub.receive().expect("receive") {
            Some(s) => {
                let h = *s.user_header();
                h.validate(s.payload().len()).expect("valid");
                assert_eq!(h.has_pose, 0);
                assert!(
                    s.payload()[..h.image_bytes()] == expected[..],
                    "left image differs from the PNG"
                );
                frames += 1;
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    run.poll_events();
    assert!(
        !run.events.iter().any(|e| kind(e) == "service_exited"),
        "capture must survive a corrupt file: {:#?}",
        run.events
    );
    drop(sub);
    drop(svc);
    drop(node);
    assert_eq!(finish(run), Some(0));
}
