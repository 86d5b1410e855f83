//! Fault injection over real processes (issue 7): the service-assisted faults need the
//! run's switch, a short fault campaign stops the chair after every injection and brings
//! every service back, a swap to a binary that dies at start leaves the old stage driving,
//! and a launcher killed with SIGKILL leaves a stopped chair and nothing the next launcher
//! does not clean up.
//!
//! Every test starts its own `freespace run` with its own prefix; the tests of this file
//! run one at a time. No test asserts a maximum runtime: the campaign measures the times
//! and `RELIABILITY.md` reports them.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers: a panic is how a test fails

use std::os::unix::fs::PermissionsExt;
use std::time::{Duration, Instant};

use freespace_tests::{
    base_config, bin, fixture_service, kind, leftover_files, observer_node, serial, TestRun,
};
use ipc_types::{ChairState, FaultKind, GateState, CHAIR_STATE};
use launcher::campaign::{restarts, run_campaign, CampaignOptions, CAMPAIGN_KINDS};
use service_runtime::open_topic;

const WAIT: Duration = Duration::from_secs(30);

fn driving(e: &serde_json::Value) -> bool {
    kind(e) == "actuator_state" && e["state"] == "driving"
}

fn finish(mut run: TestRun) -> Option<i32> {
    let code = run.stop(Duration::from_secs(15));
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    code
}

fn fixture_config() -> String {
    base_config(&fixture_service(&["--speed-mps", "0.4"], ""), "")
}

#[test]
fn service_assisted_faults_need_the_runs_switch() {
    let _g = serial();
    let mut run = TestRun::start("noswitch", &fixture_config(), &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "capture"
    });
    std::thread::sleep(Duration::from_millis(500));
    for fault in ["panic", "garbage", "slow", "stale"] {
        let (code, out) = run.ctl(&["fault", "capture", fault]);
        assert_eq!(code, 1, "{fault}: {out}");
        assert!(
            out.contains(&format!("fault `{fault}` needs the service's help"))
                && out.contains("--fault-injection"),
            "{out}"
        );
    }
    assert!(
        !run.events.iter().any(|e| kind(e) == "fault_injected"),
        "nothing was injected"
    );
    assert_eq!(finish(run), Some(0));
}

/// One trial of every kind into capture, and a crash of the fixture and a crash and a panic
/// of actuation, through the campaign's own code (the same as `freespace faults`). A
/// panicking service logs its panic and aborts (the watchdog sees SIGABRT, as it sees the
/// SIGKILL of a crash); a panicking actuator's last state is `stopping` with reason
/// `actuator_panic`.
#[test]
fn a_short_fault_campaign_stops_the_chair_after_every_injection() {
    let _g = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("freespace.toml");
    std::fs::write(&config, fixture_config()).expect("config");
    let mut report = None;
    for (services, kinds, only) in [
        (vec!["capture".to_owned()], CAMPAIGN_KINDS.to_vec(), vec![]),
        (
            vec![],
            vec![],
            vec![
                ("drive-fixture".to_owned(), FaultKind::Crash),
                ("actuation".to_owned(), FaultKind::Crash),
                ("actuation".to_owned(), FaultKind::Panic),
            ],
        ),
    ] {
        let opts = CampaignOptions {
            config: config.clone(),
            scenario: None,
            trials: 1,
            services,
            kinds,
            only,
            seed: 11,
            injections_per_run: 4,
            fault_hold_ms: 600,
            cap_service: None,
            launcher_death: false,
            freespace_bin: bin("freespace"),
            work_dir: dir.path().join("campaign"),
            drive_timeout_s: 60,
        };
        let r = run_campaign(&opts).expect("campaign");
        let report = report.get_or_insert_with(Vec::new);
        report.push(r);
    }
    let reports = report.unwrap_or_default();
    let text: String = reports.iter().map(|r| r.markdown()).collect();
    let trials: Vec<_> = reports.iter().flat_map(|r| r.trials.iter()).collect();
    assert_eq!(trials.len(), 10, "{text}");
    for t in &trials {
        let what = format!("{} {}", t.service, t.kind.as_str());
        assert!(t.error.is_none(), "{what}: {:?}\n{text}", t.error);
        assert!(t.driving_at_injection, "{what}\n{text}");
        assert!(
            t.stop_ms.is_some(),
            "{what}: the chair did not stop\n{text}"
        );
        if restarts(t.kind) {
            assert!(t.restart_ms.is_some(), "{what}: not running again\n{text}");
        }
        assert!(t.drive_ms.is_some(), "{what}: never drove again\n{text}");
    }
    for r in reports.iter().flat_map(|r| r.runs.iter()) {
        assert!(r.files_left.is_empty(), "{}: {:?}", r.prefix, r.files_left);
    }
    let actuation_panic = trials
        .iter()
        .find(|t| t.service == "actuation" && t.kind == FaultKind::Panic)
        .expect("an actuation panic trial");
    assert_eq!(
        actuation_panic.stop_reason,
        Some(ipc_types::StopReason::ActuatorPanic),
        "the panicking actuator's last words\n{text}"
    );
    // every panic: the message at ERROR in the run's output, and the process aborted
    let mut logs = String::new();
    let mut aborted = Vec::new();
    for entry in std::fs::read_dir(dir.path().join("campaign")).expect("campaign dir") {
        let path = entry.expect("entry").path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.ends_with("launcher.log") {
            logs.push_str(&std::fs::read_to_string(&path).expect("log"));
        } else if name.ends_with("events.jsonl") {
            let text = std::fs::read_to_string(&path).expect("events");
            let events: Vec<serde_json::Value> = text
                .lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect();
            for (i, e) in events.iter().enumerate() {
                if kind(e) == "fault_injected" && e["kind"] == "panic" {
                    let service = e["service"].clone();
                    let exit = events[i..]
                        .iter()
                        .find(|x| kind(x) == "service_exited" && x["service"] == service)
                        .unwrap_or_else(|| panic!("no exit after the panic of {service}"));
                    aborted.push((service, exit["status"].clone()));
                }
            }
        }
    }
    assert_eq!(aborted.len(), 2, "{aborted:?}");
    for (service, status) in &aborted {
        assert_eq!(status["signal"], 6, "{service}: {status} (SIGABRT)");
    }
    for service in ["capture", "actuation"] {
        let said = format!("panic: fault injection: {service} panics inside its loop");
        let line = logs
            .lines()
            .find(|l| l.contains(&said))
            .unwrap_or_else(|| panic!("no panic line of {service} in the output:\n{logs}"));
        assert!(
            line.contains("ERROR") && line.contains("faults.rs"),
            "{line}"
        );
    }
}

/// The chair's last reported state is driving, or a driving state comes.
fn drives_now_or_soon(run: &mut TestRun) {
    run.poll_events();
    let from = run.events.len();
    let last = run
        .events
        .iter()
        .rev()
        .find(|e| kind(e) == "actuator_state");
    if last.is_none_or(|e| !driving(e)) {
        run.wait_event(from, WAIT, driving);
    }
}

fn pid_of(status: &str, service: &str) -> Option<u32> {
    status
        .lines()
        .find(|l| l.split_whitespace().next() == Some(service))
        .and_then(|l| l.split_whitespace().nth(2))
        .and_then(|p| p.parse().ok())
}

#[test]
fn a_swap_to_a_binary_that_dies_at_start_keeps_the_old_stage_driving() {
    let _g = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    let broken = dir.path().join("broken-capture");
    std::fs::write(
        &broken,
        "#!/bin/sh\necho 'cannot open the camera' >&2\nexit 3\n",
    )
    .expect("script");
    std::fs::set_permissions(&broken, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let mut run = TestRun::start("swapcrash", &fixture_config(), &[]);
    let i = run.wait_event(0, WAIT, driving);
    let (_, before) = run.ctl(&["status"]);
    let from = run.events.len().max(i);
    let (code, out) = run.ctl(&["swap", "capture", "--bin", broken.to_str().expect("utf8")]);
    assert_eq!(code, 0, "{out}");
    let f = run.wait_event(from, WAIT, |e| {
        kind(e) == "swap_failed" && e["service"] == "capture"
    });
    let reason = run.events[f]["reason"].as_str().unwrap_or("");
    assert!(reason.contains("exit code 3"), "{reason}");
    let (_, after) = run.ctl(&["status"]);
    for service in ["capture", "actuation", "drive-fixture"] {
        assert_eq!(
            pid_of(&before, service),
            pid_of(&after, service),
            "{service}\n{before}\n{after}"
        );
    }
    // the old capture still feeds the chair: it drives (again, if a busy machine made the
    // gate stop for a moment)
    drives_now_or_soon(&mut run);
    // a good binary swaps in while the chair drives; the others keep their pids
    let from = run.events.len();
    let capture = bin("freespace-capture");
    let (code, out) = run.ctl(&["swap", "capture", "--bin", capture.to_str().expect("utf8")]);
    assert_eq!(code, 0, "{out}");
    let d = run.wait_event(from, WAIT, |e| {
        kind(e) == "swap_done" && e["service"] == "capture"
    });
    run.poll_events();
    assert!(run.events.len() > d);
    // make-before-break: the chair may not even stop; it drives once the new one runs
    drives_now_or_soon(&mut run);
    let (_, swapped) = run.ctl(&["status"]);
    assert_ne!(pid_of(&swapped, "capture"), pid_of(&before, "capture"));
    for service in ["actuation", "drive-fixture"] {
        assert_eq!(
            pid_of(&before, service),
            pid_of(&swapped, service),
            "{swapped}"
        );
    }
    assert_eq!(finish(run), Some(0));
}

fn alive(pid: u32) -> bool {
    launcher::orphans::process_alive(pid)
}

#[test]
fn a_killed_launcher_leaves_a_stopped_chair_and_the_next_run_cleans_up() {
    let _g = serial();
    let dir = tempfile::tempdir().expect("tempdir");
    // a service that ignores SIGTERM and SIGHUP: it outlives the launcher (an orphan)
    let stubborn = dir.path().join("stubborn");
    std::fs::write(
        &stubborn,
        "#!/bin/sh\ntrap '' TERM HUP INT\nwhile :; do sleep 0.2; done\n",
    )
    .expect("script");
    std::fs::set_permissions(&stubborn, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let extra = format!(
        "{}\n[[service]]\nname = \"stubborn\"\nbin = \"{}\"\nsection = \"\"\n[service.policy]\nrequired = false\nstartup_grace_ms = 600000\n",
        fixture_service(&["--speed-mps", "0.4"], ""),
        stubborn.display()
    );
    let mut run = TestRun::start("ldeath", &base_config(&extra, ""), &[]);
    run.wait_event(0, WAIT, driving);
    let run_dir = std::env::temp_dir().join("freespace-test-runs");
    let record = launcher::orphans::read_run_record(&run_dir, &run.prefix).expect("run record");
    assert_eq!(record.pid, run.pid());
    assert_eq!(record.children.len(), 4, "{record:?}");
    let (_, status) = run.ctl(&["status"]);
    let capture = pid_of(&status, "capture").expect("capture pid");
    let actuation = pid_of(&status, "actuation").expect("actuation pid");
    let orphan = pid_of(&status, "stubborn").expect("stubborn pid");
    // a stopped child cannot act on the SIGTERM of the launcher's death; the kernel
    // continues and hangs up a stopped member of a group that loses its parent
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(capture as i32),
        nix::sys::signal::Signal::SIGSTOP,
    )
    .expect("SIGSTOP capture");

    let node = observer_node(&run.prefix);
    let svc = open_topic::<ChairState>(&node, &CHAIR_STATE).expect("chair/state");
    let sub = svc.subscriber_builder().create().expect("subscribe");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.pid() as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("SIGKILL the launcher");
    assert_eq!(run.wait_exit(WAIT), None, "killed, no exit code");

    // the actuator stops the chair and exits, and so does the stopped capture
    let start = Instant::now();
    let mut stopped = false;
    while alive(actuation) || alive(capture) || !stopped {
        assert!(
            start.elapsed() < WAIT,
            "actuation alive {}, capture alive {}, stopped {stopped}",
            alive(actuation),
            alive(capture)
        );
        while let Ok(Some(s)) = sub.receive() {
            if s.validate().is_ok() && s.gate_state != GateState::Driving as u32 {
                stopped = true;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(sub);
    drop(svc);
    drop(node);
    assert!(alive(orphan), "the stubborn service outlives its launcher");

    // the next launcher kills the orphan and removes the dead run's files
    let old_prefix = run.prefix.clone();
    let mut next = TestRun::start("ldeath2", &fixture_config(), &[]);
    next.wait_event(0, WAIT, |e| kind(e) == "run_started");
    let start = Instant::now();
    while alive(orphan) {
        if start.elapsed() > WAIT {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(orphan as i32),
                nix::sys::signal::Signal::SIGKILL,
            );
            panic!("the orphan {orphan} lives on");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let left = leftover_files(&old_prefix);
    assert!(left.is_empty(), "the dead run's files: {left:?}");
    assert!(launcher::orphans::read_run_record(&run_dir, &old_prefix).is_none());
    assert_eq!(finish(next), Some(0));
}
