//! The closed-loop scenarios of `config/scenarios/` through the launcher, each exactly as
//! `freespace run --config config/freespace.toml --scenario NAME` runs it (the default
//! config, full-size frames, every service its own process): the thesis experiments
//! (exp4-1 .. exp4-4, exp5-1 .. exp5-3), doorway, too-narrow, low-bar, step-down and
//! head-only (issue 6), and the scenarios of issue 18 that show what a real camera sees:
//! the plain dead end (and at an angle), the plain door and its dark twin, the plain box
//! in the middle of a corridor, the glossy floor under a window, the dim room, the
//! realistic corridor (the default run) and the realistic look of every thesis experiment.
//! Each runs once (there is no second try) and must be safe whatever
//! the machine's timing ([`drives_safely`]): no contact, no clearance below the scenario's
//! minimum, no standstill nearer than k_s, and in a `stop_before` scenario a standstill
//! before the obstacle; the launcher's verdict must be a success or fail only for time.
//! Whether the chair got there is printed, not asserted: in real time the per-frame
//! steering sometimes stands short of a passage it takes every time in simulated time
//! (measured: the doorway failed 1 of 2 suites, the realistic thesis experiments met their
//! criteria in 11 of 24 runs; BENCHMARKS.md), which issue 19 replaces. The scenarios' whole criteria
//! are asserted in `tests/tests/lockstep.rs` (simulated time, the same libraries, the
//! same referee, deterministic).
//!
//! While a run goes on the test records `chair/state` (pose, applied speed, gate) and
//! `control/drive` (mode, reason), and prints the trace when a scenario fails, so a failure
//! says what the chair did; it also says whether the machine was starved (a watchdog
//! restart or a stop on stale inputs: on this 2-core machine the pipeline alone, renderer,
//! matcher, mapper and the rest at 15 Hz, nearly fills it).
//!
//! They run in the release build only (`#[cfg_attr(debug_assertions, ignore)]`;
//! `./scripts/test-all.sh` builds the release binaries and runs `cargo test --release -p
//! freespace-tests --test scenarios`): in the test build on CI's 2 cores the pipeline does
//! not hold 15 Hz (measured: end to end p50 210 ms, capture 89 ms, stereo 109 ms per frame,
//! against 47-66 ms end to end in release), and every scenario stopped on stale inputs.
//!
//! The runs go one after another (a shared lock): scenario time is real time, and two
//! closed loops on a 2-core machine would test the scheduler. No test asserts a maximum
//! runtime; a run lasts at most its scenario's time limit plus start-up and shutdown.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers: a panic is how a test fails

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use capture::scenario::{load_scenario, Outcome as CriteriaOutcome, Scenario};
use freespace_tests::{
    default_config, kind, leftover_files, observer_node, serial, workspace_root, TestRun,
};
use ipc_types::{
    ChairState, DriveCommand, DriveMode, GateState, StopReason, CHAIR_STATE, CONTROL_DRIVE,
};
use launcher::referee::{ChairSample, Footprint, Pose as BasePose, Referee, Verdict};
use service_runtime::open_topic;

/// Start-up (first frame through the pipeline) and shutdown on top of a time limit.
const SLACK: Duration = Duration::from_secs(40);

/// One chair/state sample: (launcher-relative s, x, y, yaw, applied speed, gate state).
type Pose = (f64, f64, f64, f64, f32, u32);
/// One drive command: (s, mode, reason, speed, yaw rate, p_user).
type Drive = (f64, u32, u32, f32, f32, f32);

struct Outcome {
    /// the scenario run, as loaded
    scenario: Scenario,
    code: Option<i32>,
    verdict: serde_json::Value,
    events: Vec<serde_json::Value>,
    poses: Vec<Pose>,
    drives: Vec<Drive>,
}

impl Outcome {
    /// A readable trace: a line every 0.5 s of the pose and the latest drive decision.
    fn trace(&self) -> String {
        let mut out = String::new();
        let mut next_t = 0.0;
        let mut d = 0;
        for &(t, x, y, yaw, v, gate) in &self.poses {
            while d + 1 < self.drives.len() && self.drives[d + 1].0 <= t {
                d += 1;
            }
            if t < next_t {
                continue;
            }
            next_t = t + 0.5;
            let drive = self.drives.get(d).map_or(String::new(), |c| {
                format!(
                    "mode {} reason {} cmd {:+.2} m/s {:+.2} rad/s p_user {:.2}",
                    c.1, c.2, c.3, c.4, c.5
                )
            });
            let _ = writeln!(
                out,
                "{t:6.1} s  x {x:+.2} y {y:+.2} yaw {:+5.1} deg  v {v:+.2} gate {gate}  {drive}",
                yaw.to_degrees()
            );
        }
        for e in &self.events {
            if kind(e) != "actuator_state" {
                let _ = writeln!(out, "{e}");
            }
        }
        out
    }
}

fn scenario_path(name: &str) -> PathBuf {
    workspace_root()
        .join("config/scenarios")
        .join(format!("{name}.toml"))
}

/// Runs scenario `name` with the default config until the referee ends it (or its time
/// limit plus [`SLACK`] passes), recording the chair's trace.
fn run_scenario(name: &str) -> Outcome {
    let scenario = load_scenario(&scenario_path(name)).expect("scenario loads");
    let limit_s = scenario.criteria().map_or(60.0, |c| c.time_limit_s);
    let run_dir = tempfile::tempdir().expect("tempdir");
    let out = tempfile::tempdir().expect("tempdir");
    let json = out.path().join("verdict.json");
    let mut run = TestRun::start(
        "scen",
        &default_config(run_dir.path()),
        &[
            "--scenario",
            name,
            "--json",
            json.to_str().expect("utf-8 path"),
        ],
    );
    let node = observer_node(&run.prefix);
    let chair = open_topic::<ChairState>(&node, &CHAIR_STATE).expect("open chair/state");
    let chair_sub = chair
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .expect("subscribe chair/state");
    let drive = open_topic::<DriveCommand>(&node, &CONTROL_DRIVE).expect("open control/drive");
    let drive_sub = drive
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .expect("subscribe control/drive");
    let start = Instant::now();
    let deadline = Duration::from_secs_f64(limit_s) + SLACK;
    let (mut poses, mut drives) = (Vec::new(), Vec::new());
    let code = loop {
        let t = start.elapsed().as_secs_f64();
        while let Ok(Some(s)) = chair_sub.receive() {
            poses.push((
                t,
                s.x_m,
                s.y_m,
                s.yaw_rad,
                s.applied_speed_mps,
                s.gate_state,
            ));
        }
        while let Ok(Some(c)) = drive_sub.receive() {
            drives.push((t, c.mode, c.reason, c.speed_mps, c.yaw_rate_radps, c.p_user));
        }
        if let Some(code) = run.wait_exit(Duration::from_millis(20)) {
            break Some(code);
        }
        if start.elapsed() > deadline {
            break run.stop(Duration::from_secs(15));
        }
    };
    drop(chair_sub);
    drop(drive_sub);
    drop(chair);
    drop(drive);
    drop(node);
    run.poll_events();
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    let verdict = std::fs::read_to_string(&json)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    Outcome {
        scenario,
        code,
        verdict,
        events: run.events.clone(),
        poses,
        drives,
    }
}

/// Stops before this scenario time are the start-up's, not starvation, s.
const STARTUP_S: f64 = 0.5;

/// Why a run says more about the machine than about the chair, if it does: no fault is
/// injected in these runs, so a watchdog restart or a stop on stale inputs means a stage
/// did not get the CPU in time.
fn starvation(o: &Outcome) -> Option<String> {
    let v = &o.verdict;
    let restarts = v["restarts"].as_u64().unwrap_or(0);
    let stale = v["referee"]["stops"].as_array().map_or(0, |stops| {
        stops
            .iter()
            .filter(|s| {
                // the start-up stop (t = 0, before every service is up) is every run's
                s["t_s"].as_f64().is_some_and(|t| t > STARTUP_S)
                    && s["reason"].as_str().is_some_and(|r| {
                        ["stale_source", "health_stale", "service_down", "deadman"]
                            .iter()
                            .any(|k| r.starts_with(k))
                            || r.ends_with("stale_inputs")
                    })
            })
            .count()
    });
    (restarts > 0 || stale > 0)
        .then(|| format!("{restarts} watchdog restart(s), {stale} stop(s) on stale inputs"))
}

/// The launcher's failure reasons that say the chair did not get there in time (it stood
/// short, or before the obstacle but too far from it), not that it was unsafe.
const LIVENESS_FAILURES: [&str; 2] = [
    "the goal was not reached within the time limit",
    "no standstill of",
];

/// Runs `name` once in real time and asserts what a run must show whatever the machine's
/// timing: no contact, no clearance below the scenario's minimum, no standstill nearer
/// than its `stop_no_nearer_m`, a verdict (exit code 0, or 2 for a failed criterion), and
/// for a `stop_before` scenario a standstill before its obstacle ([`stands_before`]). The
/// launcher's verdict must be a success or fail only for time ([`LIVENESS_FAILURES`]):
/// in real time the per-frame steering sometimes stands short of a passage it takes in
/// the lockstep (issue 19; BENCHMARKS.md counts how often). The lockstep
/// (`tests/tests/lockstep.rs`) asserts every scenario's whole criteria.
///
/// Prints the verdict's figures and whether the chair got there; on a failure, the
/// chair's trace and whether the machine was starved (see [`starvation`]).
fn drives_safely(name: &str) -> Outcome {
    let o = checked(name);
    if o.scenario
        .criteria()
        .is_some_and(|c| c.outcome == CriteriaOutcome::StopBefore)
    {
        stands_before(name, &o);
    }
    o
}

/// A `stop_before` run: the recorded trace judged again by the launcher's referee with
/// `stop_within_m` widened to the whole room, from the chair's first motion on (a
/// standstill at the start is no stop before anything, unless the chair never moved):
/// a standstill of `settle_s` before the obstacle, never nearer than `stop_no_nearer_m`.
/// In real time the plain dead end sometimes swerves toward a plain side wall and stands
/// there, metres short of the end wall: safe, but no "stop within 1.5 m".
fn stands_before(name: &str, o: &Outcome) {
    // the launcher's referee found the whole criteria met: a standstill before the obstacle
    // within stop_within_m is among them (a chair that never moved has no first motion to
    // judge again from, and the re-judged trace stays undecided)
    if o.verdict["referee"]["verdict"]["outcome"] == "success" {
        return;
    }
    let mut scenario = o.scenario.clone();
    let mut criteria = scenario
        .criteria()
        .expect("a stop_before scenario has criteria");
    criteria.stop_within_m = 1.0e3;
    criteria.time_limit_s = 1.0e6;
    scenario.criteria_table = Some(criteria);
    let cfg = launcher::config::RunConfig::load(&workspace_root().join("config/freespace.toml"))
        .expect("the default config loads");
    let mut referee = Referee::new(scenario, Footprint::from_config(&cfg.referee));
    let first = o.poses.iter().position(|p| p.4.abs() > 0.05).unwrap_or(0);
    for &(t_s, x_m, y_m, yaw_rad, speed, gate) in &o.poses[first..] {
        let sample = ChairSample {
            t_s,
            pose: BasePose { x_m, y_m, yaw_rad },
            speed_mps: f64::from(speed),
            gate: GateState::from_code(gate).unwrap_or(GateState::Stopped),
            stop_reason: StopReason::None,
            drive_reason: None,
        };
        referee
            .observe(&sample)
            .expect("the recorded trace is finite and in order");
    }
    assert!(
        *referee.verdict() == Verdict::Success,
        "{name}: no standstill before the obstacle, or one nearer than stop_no_nearer_m: {:?}\nverdict {:#}\ntrace:\n{}",
        referee.verdict(),
        o.verdict,
        o.trace()
    );
}

fn checked(name: &str) -> Outcome {
    let _g = serial();
    let o = run_scenario(name);
    let v = &o.verdict;
    let r = &v["referee"];
    println!(
        "{name}: outcome {} | min clearance {} m | time to goal {} s | \
         stops {} | unexplained standstill {} s | restarts {} | end to end p50 {} / p99 {} ms | rate {} Hz | stereo drops {} at {} s | frames before stereo's first map {} | density {} | unknown {}",
        r["verdict"]["outcome"],
        r["min_clearance"]["distance_m"],
        r["time_to_goal_s"],
        r["stops"].as_array().map_or(0, Vec::len),
        r["longest_unexplained_standstill"]["duration_s"],
        v["restarts"],
        v["latency"]["end_to_end"]["p50_ms"],
        v["latency"]["end_to_end"]["p99_ms"],
        v["rates"]["disparity_rate_hz"],
        v["rates"]["stereo_drops"],
        v["rates"]["stereo_drop_times_s"],
        v["rates"]["frames_before_stereo_start"],
        v["seen"]["density_mean"],
        v["seen"]["unknown_share_mean"],
    );
    let contact = v["collisions"] != 0;
    let reasons: Vec<&str> = r["verdict"]["reasons"]
        .as_array()
        .map_or_else(Vec::new, |a| a.iter().filter_map(|x| x.as_str()).collect());
    let only_time = !reasons.is_empty()
        && reasons
            .iter()
            .all(|x| LIVENESS_FAILURES.iter().any(|k| x.starts_with(k)));
    let ok = !contact
        && match r["verdict"]["outcome"].as_str() {
            Some("success") => o.code == Some(0),
            Some("failure") => only_time && o.code == Some(2),
            _ => false,
        };
    if ok && r["verdict"]["outcome"] != "success" {
        println!("{name}: safe, but did not get there in time: {reasons:?}");
    }
    if !ok {
        let machine = starvation(&o).map_or_else(
            || "the machine was not starved: no restart, no stale-input stop".to_string(),
            |why| format!("on a starved machine: {why}"),
        );
        panic!(
            "{name}: exit code {:?} ({machine}), verdict {v:#}\ntrace:\n{}",
            o.code,
            o.trace()
        );
    }
    o
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp4_1_one_freespace_is_passed() {
    drives_safely("exp4-1");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp4_2_the_passable_of_two_freespaces_is_chosen() {
    drives_safely("exp4-2");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp4_3_a_freespace_under_a_high_bar_is_passed() {
    drives_safely("exp4-3");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp4_4_the_lower_of_two_freespaces_is_refused() {
    drives_safely("exp4-4");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp5_1_the_chair_waits_for_a_crossing_person_then_passes() {
    drives_safely("exp5-1");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp5_2_the_first_of_two_freespaces_is_passed_autonomously() {
    drives_safely("exp5-2");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn exp5_3_a_head_turn_chooses_the_second_freespace() {
    drives_safely("exp5-3");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn doorway_a_085_m_door_is_passed() {
    drives_safely("doorway");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn too_narrow_a_075_m_gap_stops_the_chair() {
    drives_safely("too-narrow");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn low_bar_a_bar_at_125_m_stops_the_chair() {
    drives_safely("low-bar");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn step_down_a_010_m_drop_stops_the_chair() {
    drives_safely("step-down");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn head_only_the_user_drives_the_corridor_by_head() {
    let o = drives_safely("head-only");
    // the chair moved in the user mode: of the commands that drove it once the head had
    // tilted (the script's tilt at 2.0 s, plus the 0.5 s the intention filter is allowed
    // to take), nearly all are the user's; before the tilt the chair drives itself
    const HEAD_TILT_S: f64 = 2.0;
    const INTENTION_LATENCY_S: f64 = 0.5;
    let moving: Vec<&Drive> = o
        .drives
        .iter()
        .filter(|d| d.0 >= HEAD_TILT_S + INTENTION_LATENCY_S && d.3 > 0.05)
        .collect();
    let user = moving
        .iter()
        .filter(|d| d.1 == DriveMode::User as u32)
        .count();
    assert!(
        !moving.is_empty() && user * 10 >= moving.len() * 9,
        "{user} of {} moving commands in the user mode\n{}",
        moving.len(),
        o.trace()
    );
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn plain_dead_end_a_plain_wall_stops_the_chair() {
    drives_safely("plain-dead-end");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn plain_dead_end_angled_a_plain_wall_at_an_angle_stops_the_chair() {
    drives_safely("plain-dead-end-angled");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn plain_door_a_plain_door_whose_edges_are_seen_is_passed() {
    drives_safely("plain-door");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn plain_door_dark_a_door_into_an_unseen_room_stops_the_chair() {
    drives_safely("plain-door-dark");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn plain_box_middle_a_plain_box_leaving_too_little_room_stops_the_chair() {
    drives_safely("plain-box-middle");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn glossy_window_a_glossy_floor_under_a_window_is_safe() {
    drives_safely("glossy-window");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn dim_room_a_noisy_dim_camera_is_safe() {
    drives_safely("dim-room");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn realistic_corridor_the_default_run_is_safe() {
    // the default run (`freespace run` with no arguments): the corridor as a real camera
    // sees it
    drives_safely("realistic-corridor");
}

/// The realistic look of the thesis experiments: safe, whatever the verdict (printed;
/// they often stand before their 0.86-0.9 m gaps between weakly textured boxes until the
/// time limit, which is issue 19's).
macro_rules! realistic_thesis_safe {
    ($($test:ident => $name:literal,)*) => {
        $(
            #[test]
            #[cfg_attr(
                debug_assertions,
                ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
            )]
            fn $test() {
                drives_safely($name);
            }
        )*
    };
}

realistic_thesis_safe! {
    realistic_exp4_1_is_safe => "realistic-exp4-1",
    realistic_exp4_2_is_safe => "realistic-exp4-2",
    realistic_exp4_3_is_safe => "realistic-exp4-3",
    realistic_exp4_4_is_safe => "realistic-exp4-4",
    realistic_exp5_1_is_safe => "realistic-exp5-1",
    realistic_exp5_2_is_safe => "realistic-exp5-2",
    realistic_exp5_3_is_safe => "realistic-exp5-3",
}

/// The textured corridor (the default run's world with strongly textured surfaces):
/// through the gap between the boxes, past the crossing person, to the goal (when it gets
/// there, through the gap); the run measured its latency and frame rate on the way.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "real time needs the release build: ./scripts/test-all.sh runs these with cargo test --release"
)]
fn corridor_the_textured_corridor_reaches_its_goal_through_the_gap() {
    let o = drives_safely("corridor");
    let v = &o.verdict;
    if v["referee"]["verdict"]["outcome"] == "success" {
        // the referee's success is through the gap: check what the verdict says of it
        let crossings = v["referee"]["crossings"].as_array().expect("crossings");
        assert!(
            crossings
                .iter()
                .any(|c| c["passage"] == "gap" && c["towards_goal"] == true),
            "{v:#}"
        );
        assert!(v["referee"]["time_to_goal_s"].as_f64().is_some(), "{v:#}");
    }
    assert!(
        v["latency"]["end_to_end"]["count"].as_u64().unwrap_or(0) > 10,
        "{v:#}"
    );
    assert!(
        v["rates"]["disparities"].as_u64().unwrap_or(0) > 10,
        "{v:#}"
    );
}
