//! The `freespace-estimation` binary as a process. The test plays mapping and actuation:
//! it publishes synthetic distance maps (a wall 2.5 m ahead with a wide gap straight
//! ahead) and chair states on its own iceoryx2 prefix, and reads `control/drive`:
//!
//! - before any map the commands are stops with reason `StaleInputs`;
//! - with fresh maps the chair is driven through the gap (auto, speed > 0, no turn), and
//!   the decision is repeated between maps;
//! - a garbage map (NaN width) is skipped with an error naming it, and driving goes on;
//! - when the maps stop, the commands become stops (`StaleInputs`) once the last map's
//!   frame is older than the staleness limit, and a map that arrives already stale is
//!   skipped; when the chair state stops, the commands become stops too;
//! - no drive command ever derives from a frame older than the staleness limit;
//! - the head stream is required in every mode (the default `head_timeout_ms`): the test
//!   plays user-input too (neutral head commands at 50 Hz); when they stop, or turn to
//!   garbage, the autonomous chair is stopped with reason `HeadLost`, and it drives again
//!   once good ones return; a SIGCONT does not stop the service;
//! - SIGTERM: exit 0 and no shared memory left. An invalid section: exit 78, every
//!   problem listed.
//!
//! The tests of this file run one at a time (a lock). No test asserts a maximum runtime:
//! waits are generous guards that fail with what was seen.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use estimation::eval::{chair_at, open_map};
use iceoryx2::prelude::*;
use ipc_types::{
    ChairState, DistanceMap, DriveCommand, DriveMode, DriveReason, Freespace, HeadCommand,
    HeadQuality, HeadWindow, Header, CHAIR_STATE, CONTROL_DRIVE, INPUT_HEAD, MAP_DISTANCE,
    POLAR_BINS,
};
use service_runtime::cleanup::{
    leftover_files, remove_run_files, search_roots, unexpected_leftovers,
};
use service_runtime::{monotonic_ns, open_topic};

const GUARD: Duration = Duration::from_secs(60);
const MS: u64 = 1_000_000;
/// The staleness limit the tests configure (the default).
const LIMIT_NS: u64 = 250 * MS;
/// Slack on top of the staleness limit for the stop to go out: two command periods and a
/// scheduling hiccup of a busy machine.
const STOP_MARGIN_NS: u64 = 1_000 * MS;

fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn unique_prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("fses{tag}{}x{nanos:x}_", std::process::id())
}

/// One running `freespace-estimation` with its own prefix, config and log.
struct Service {
    child: Option<Child>,
    prefix: String,
    log: PathBuf,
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
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_freespace-estimation"));
        cmd.arg("--config")
            .arg(&config_path)
            .env(ipc_types::ENV_IOX2_PREFIX, &prefix)
            .env(ipc_types::ENV_SERVICE_NAME, "estimation")
            .env_remove(ipc_types::ENV_SCENARIO)
            .env(service_runtime::logging::ENV_LOG, "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap());
        if let Some(s) = scenario {
            cmd.env(ipc_types::ENV_SCENARIO, dir.path().join(s));
        }
        let child = cmd.spawn().expect("start freespace-estimation");
        Self {
            child: Some(child),
            prefix,
            log,
            _dir: dir,
        }
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Fails the test with the log when the process has exited.
    fn assert_running(&mut self) {
        if let Some(c) = self.child.as_mut() {
            if let Some(status) = c.try_wait().unwrap() {
                panic!("the service exited ({status}); log:\n{}", self.log_text());
            }
        }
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

/// A node on the service's prefix for the test (signal handling off: the test process must
/// not swallow the harness's signals).
fn observer(prefix: &str) -> Node<ipc::Service> {
    let cfg = service_runtime::iox2_config(prefix).unwrap();
    NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

/// Marks the nearest obstacle at `(x, y)` in the polar scan.
fn put_point(map: &mut DistanceMap, x: f32, y: f32) {
    let b = ((y.atan2(x) - map.polar_start_rad) / map.polar_bin_rad).floor();
    if b >= 0.0 && (b as usize) < POLAR_BINS {
        let r = &mut map.polar_range_m[b as usize];
        *r = r.min(x.hypot(y));
    }
}

/// A wall across the path 2.5 m ahead, from y = -3 to 3, with a 1.2 m gap straight ahead
/// (open overhead), and that gap as the map's freespace.
fn gap_map() -> DistanceMap {
    let (x, half) = (2.5f32, 0.6f32);
    let mut m = open_map();
    for k in 0..=600 {
        let y = -3.0 + k as f32 * 0.01;
        if y.abs() > half {
            put_point(&mut m, x, y);
        }
    }
    m.freespace_count = 1;
    m.freespaces[0] = Freespace {
        width_m: 2.0 * half,
        height_m: f32::MAX,
        centre_x_m: x,
        centre_y_m: 0.0,
        heading_rad: 0.0,
        distance_m: x,
        width_sigma_m: 0.02,
        height_sigma_m: 0.02,
    };
    m
}

/// A received command.
#[derive(Debug, Clone, Copy)]
struct Seen {
    cmd: DriveCommand,
}

/// What the test's head stream publishes at 50 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum HeadFeed {
    /// neutral head commands of good quality
    Good,
    /// head commands that fail validation (an unknown window code), as user-input's
    /// garbage fault sends
    Garbage,
    /// nothing
    Off,
}

/// The test's side of the loop: map, chair-state and head publishers, a command subscriber.
struct Harness {
    maps: iceoryx2::port::publisher::Publisher<ipc::Service, DistanceMap, ()>,
    chairs: iceoryx2::port::publisher::Publisher<ipc::Service, ChairState, ()>,
    heads: iceoryx2::port::publisher::Publisher<ipc::Service, HeadCommand, ()>,
    drive: iceoryx2::port::subscriber::Subscriber<ipc::Service, DriveCommand, ()>,
    /// what the head stream sends: good neutral commands, garbage (invalid), or nothing
    head: HeadFeed,
    head_seq: u64,
    next_head_ns: u64,
    map: DistanceMap,
    map_seq: u64,
    chair_seq: u64,
    next_map_ns: u64,
    next_chair_ns: u64,
    /// source stamp of the last map published
    last_map_src_ns: u64,
    /// every command received, in order
    seen: Vec<Seen>,
}

impl Harness {
    fn new(node: &Node<ipc::Service>) -> Self {
        let map_svc = open_topic::<DistanceMap>(node, &MAP_DISTANCE).unwrap();
        let chair_svc = open_topic::<ChairState>(node, &CHAIR_STATE).unwrap();
        let drive_svc = open_topic::<DriveCommand>(node, &CONTROL_DRIVE).unwrap();
        let head_svc = open_topic::<HeadCommand>(node, &INPUT_HEAD).unwrap();
        let now = monotonic_ns();
        Self {
            maps: map_svc.publisher_builder().create().unwrap(),
            chairs: chair_svc.publisher_builder().create().unwrap(),
            heads: head_svc.publisher_builder().create().unwrap(),
            head: HeadFeed::Good,
            head_seq: 0,
            next_head_ns: now,
            drive: drive_svc
                .subscriber_builder()
                .buffer_size(CONTROL_DRIVE.subscriber_buffer)
                .create()
                .unwrap(),
            map: gap_map(),
            map_seq: 0,
            chair_seq: 0,
            next_map_ns: now,
            next_chair_ns: now,
            last_map_src_ns: 0,
            seen: Vec::new(),
        }
    }

    /// Publishes one map whose frame was captured `age_ns` ago.
    fn publish_map(&mut self, map: DistanceMap, age_ns: u64) -> u64 {
        let now = monotonic_ns();
        let mut m = map;
        let src = now - age_ns;
        m.header = Header::new(self.map_seq, now, src);
        self.map_seq += 1;
        self.maps.send_copy(m).unwrap();
        self.last_map_src_ns = src;
        src
    }

    /// Runs the loop for as long as `until` says no: maps at 15 Hz when `maps_on`, chair
    /// states at 50 Hz when `chair_on`, every command received and checked.
    fn run(
        &mut self,
        svc: &mut Service,
        maps_on: bool,
        chair_on: bool,
        until: impl Fn(&[Seen]) -> bool,
    ) {
        let start = Instant::now();
        let from = self.seen.len();
        loop {
            let now = monotonic_ns();
            if chair_on && now >= self.next_chair_ns {
                let mut c = chair_at(0.0, 0.0, 0.0, now);
                c.header.seq = self.chair_seq;
                self.chair_seq += 1;
                self.chairs.send_copy(c).unwrap();
                self.next_chair_ns = now + 20 * MS;
            }
            if self.head != HeadFeed::Off && now >= self.next_head_ns {
                let h = HeadCommand {
                    header: Header::new(self.head_seq, now, now),
                    raw_voltage_v: [2.5, 2.5],
                    window: if self.head == HeadFeed::Good {
                        HeadWindow::Neutral as u32
                    } else {
                        9
                    },
                    quality: HeadQuality::Good as u32,
                    ..HeadCommand::default()
                };
                self.head_seq += 1;
                self.heads.send_copy(h).unwrap();
                self.next_head_ns = now + 20 * MS;
            }
            if maps_on && now >= self.next_map_ns {
                self.publish_map(self.map, 30 * MS);
                self.next_map_ns = now + 66 * MS;
            }
            while let Some(s) = self.drive.receive().unwrap() {
                let cmd = *s;
                cmd.validate()
                    .unwrap_or_else(|e| panic!("invalid command {cmd:?}: {e}"));
                self.seen.push(Seen { cmd });
            }
            if until(&self.seen[from..]) {
                return;
            }
            if start.elapsed() > GUARD {
                let tail: Vec<String> = self.seen[from..]
                    .iter()
                    .rev()
                    .take(10)
                    .map(|s| format!("{:?}", s.cmd))
                    .collect();
                panic!(
                    "condition not met; {} commands, the last:\n{}\nlog:\n{}",
                    self.seen.len() - from,
                    tail.join("\n"),
                    svc.log_text()
                );
            }
            svc.assert_running();
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

fn mode(c: &DriveCommand) -> Option<DriveMode> {
    DriveMode::from_code(c.mode)
}

fn is_stale_stop(c: &DriveCommand) -> bool {
    mode(c) == Some(DriveMode::Stop) && c.reason == DriveReason::StaleInputs as u32
}

fn is_head_lost_stop(c: &DriveCommand) -> bool {
    mode(c) == Some(DriveMode::Stop) && c.reason == DriveReason::HeadLost as u32
}

fn is_driving_through_the_gap(c: &DriveCommand) -> bool {
    mode(c) == Some(DriveMode::Auto)
        && c.reason == DriveReason::Freespace as u32
        && c.speed_mps > 0.0
}

const CONFIG: &str =
    "[estimation]\nrate_hz = 20.0\n\n[estimation.estimator]\nstaleness_limit_ms = 250\n";

/// The scenario's goal lies straight ahead, beyond the gap.
const SCENARIO: &str = "[scenario]\nname = \"gap-ahead\"\n[goal]\nx_m = 6.0\ny_m = 0.0\n";

#[test]
fn drives_through_the_gap_skips_garbage_and_stops_on_stale_inputs() {
    let _g = serial();
    let mut svc = Service::start(
        "run",
        CONFIG,
        &[("scenario.toml", SCENARIO)],
        Some("scenario.toml"),
    );
    let node = observer(&svc.prefix);
    let mut h = Harness::new(&node);

    // 1. no map yet (the chair state flows): stops, at the command rate
    h.run(&mut svc, false, true, |seen| {
        seen.iter().filter(|s| is_stale_stop(&s.cmd)).count() >= 3
    });
    assert!(
        h.seen.iter().all(|s| is_stale_stop(&s.cmd)),
        "before any map only stale-input stops: {:?}",
        h.seen
    );

    // 2. fresh maps with a wide gap straight ahead: auto, forward, no turn, and the decision
    // is repeated between maps
    h.run(&mut svc, true, true, |seen| {
        seen.iter()
            .filter(|s| is_driving_through_the_gap(&s.cmd))
            .count()
            >= 20
    });
    let driving: Vec<DriveCommand> = h
        .seen
        .iter()
        .map(|s| s.cmd)
        .filter(is_driving_through_the_gap)
        .collect();
    for c in &driving {
        assert!(c.speed_mps <= 0.6 + 1e-6, "{c:?}");
        assert!(c.yaw_rate_radps.abs() < 0.05, "toward the gap: {c:?}");
        assert!(c.p_pass > 0.9, "{c:?}");
    }
    assert!(
        driving
            .windows(2)
            .any(|w| w[1].header.source_stamp_ns == w[0].header.source_stamp_ns),
        "the decision must be repeated between maps: {driving:?}"
    );
    let log = svc.log_text();
    assert!(log.contains("goal: the scenario's point"), "{log}");

    // 3. one garbage map: skipped with an error naming the field, driving goes on with maps
    // newer than it
    let mut bad = h.map;
    bad.freespaces[0].width_m = f32::NAN;
    let bad_src = h.publish_map(bad, 30 * MS);
    h.next_map_ns = monotonic_ns() + 66 * MS;
    h.run(&mut svc, true, true, |seen| {
        seen.iter()
            .filter(|s| {
                is_driving_through_the_gap(&s.cmd) && s.cmd.header.source_stamp_ns > bad_src
            })
            .count()
            >= 5
    });
    assert!(
        h.seen
            .iter()
            .all(|s| s.cmd.header.source_stamp_ns != bad_src),
        "no command may derive from the garbage map"
    );
    let log = svc.log_text();
    assert!(
        log.contains("distance map rejected") && log.contains("freespace.width_m"),
        "{log}"
    );

    // 4. the maps stop (the chair state flows): stops once the last frame is stale
    let last_src = h.last_map_src_ns;
    let from = h.seen.len();
    h.run(&mut svc, false, true, |seen| {
        seen.iter().any(|s| is_stale_stop(&s.cmd))
    });
    let first_stop = h.seen[from..]
        .iter()
        .find(|s| is_stale_stop(&s.cmd))
        .copied()
        .unwrap();
    let stop_after_ns = first_stop.cmd.header.stamp_ns.saturating_sub(last_src);
    assert!(
        stop_after_ns <= LIMIT_NS + STOP_MARGIN_NS,
        "the stop came {} ms after the last frame",
        stop_after_ns / MS
    );
    // and it stays stopped while no fresh map comes: a map whose frame is already stale (a
    // dead publisher's unread sample) is skipped
    let stale_src = h.publish_map(h.map, LIMIT_NS + 150 * MS);
    let n = h.seen.len();
    h.run(&mut svc, false, true, |seen| seen.len() >= 5);
    assert!(h.seen[n..].iter().all(|s| is_stale_stop(&s.cmd)));
    assert!(h
        .seen
        .iter()
        .all(|s| s.cmd.header.source_stamp_ns != stale_src));
    let log = svc.log_text();
    assert!(log.contains("skipped a stale distance map"), "{log}");

    // 5. maps again: driving again; then the chair state stops: stops too
    h.next_map_ns = monotonic_ns();
    h.run(&mut svc, true, true, |seen| {
        seen.iter()
            .filter(|s| is_driving_through_the_gap(&s.cmd))
            .count()
            >= 3
    });
    h.run(&mut svc, true, false, |seen| {
        seen.iter().filter(|s| is_stale_stop(&s.cmd)).count() >= 3
    });

    // never a drive command from a frame older than the limit, and the sequence advances
    for s in &h.seen {
        let c = &s.cmd;
        if mode(c) != Some(DriveMode::Stop) {
            assert!(
                c.header.stamp_ns - c.header.source_stamp_ns <= LIMIT_NS,
                "drive command from a stale frame: {c:?}"
            );
        }
    }
    assert!(h
        .seen
        .windows(2)
        .all(|w| w[1].cmd.header.seq > w[0].cmd.header.seq));

    drop(h);
    drop(node);
    assert_eq!(svc.stop(), Some(0), "log:\n{}", svc.log_text());
    svc.check_no_shared_memory_left();
}

#[test]
fn a_broken_head_stream_stops_the_autonomous_chair_until_it_is_good_again() {
    let _g = serial();
    let mut svc = Service::start(
        "head",
        CONFIG,
        &[("scenario.toml", SCENARIO)],
        Some("scenario.toml"),
    );
    let node = observer(&svc.prefix);
    let mut h = Harness::new(&node);
    for (feed, what) in [
        (HeadFeed::Off, "the head stream stopped"),
        (HeadFeed::Garbage, "the head stream turned to garbage"),
    ] {
        h.head = HeadFeed::Good;
        h.run(&mut svc, true, true, |seen| {
            seen.iter().any(|s| is_driving_through_the_gap(&s.cmd))
        });
        h.head = feed;
        let from = h.seen.len();
        h.run(&mut svc, true, true, |seen| {
            seen.last().is_some_and(|s| is_head_lost_stop(&s.cmd))
        });
        let after = &h.seen[from..];
        let first_stop = after
            .iter()
            .position(|s| is_head_lost_stop(&s.cmd))
            .unwrap();
        // once stopped for the head, it stays stopped while the head is broken
        h.run(&mut svc, true, true, |seen| seen.len() >= 10);
        let tail = &h.seen[from + first_stop..];
        assert!(
            tail.iter().all(|s| is_head_lost_stop(&s.cmd)),
            "{what}: every command after the first HeadLost stop is one: {:?}",
            tail.iter().map(|s| s.cmd).collect::<Vec<_>>()
        );
    }
    // and a good stream again drives again
    h.head = HeadFeed::Good;
    h.run(&mut svc, true, true, |seen| {
        seen.iter().any(|s| is_driving_through_the_gap(&s.cmd))
    });
    // a signal that is no stop request (SIGCONT: the launcher's `resume` after a hang
    // fault) wakes the service's wait early; it goes on, it does not stop
    let pid = svc.child.as_ref().map(|c| c.id()).unwrap();
    let sent = Command::new("kill")
        .args(["-CONT", &pid.to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    h.run(&mut svc, true, true, |seen| {
        seen.iter()
            .filter(|s| is_driving_through_the_gap(&s.cmd))
            .count()
            >= 10
    });
    svc.assert_running();
    assert!(
        !svc.log_text().contains("stopping"),
        "SIGCONT is no stop request: {}",
        svc.log_text()
    );
    if std::env::var_os("FREESPACE_TEST_VERBOSE").is_some() {
        eprintln!("{}", svc.log_text());
    }
    assert!(
        svc.log_text().contains("head command rejected"),
        "the garbage is named in the log: {}",
        svc.log_text()
    );
    drop(h);
    drop(node);
    assert_eq!(svc.stop(), Some(0));
    svc.check_no_shared_memory_left();
}

#[test]
fn an_invalid_section_is_a_config_error_naming_every_problem() {
    let _g = serial();
    let config = "[estimation]\nrate_hz = 2.0\n[estimation.estimator]\nkeep_threshold = 1.5\n";
    let mut svc = Service::start("cfg", config, &[], None);
    assert_eq!(svc.wait_exit(), Some(service_runtime::EXIT_CONFIG));
    let log = svc.log_text();
    assert!(log.contains("rate_hz = 2 must be in"), "{log}");
    assert!(log.contains("estimator.keep_threshold"), "{log}");
    svc.check_no_shared_memory_left();
    // a scenario that does not load is one too
    let mut svc = Service::start(
        "scn",
        "[estimation]\n",
        &[(
            "bad.toml",
            "[scenario]\nname = \"x\"\n[goal]\nx_m = nan\ny_m = 0\n",
        )],
        Some("bad.toml"),
    );
    assert_eq!(svc.wait_exit(), Some(service_runtime::EXIT_CONFIG));
    let log = svc.log_text();
    assert!(log.contains("goal.x_m"), "{log}");
    svc.check_no_shared_memory_left();
}
