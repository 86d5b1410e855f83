//! One scenario's closed loop in one process, in simulated time, judged by the launcher's
//! referee.
//!
//! Each frame the sim renders the pair from the chair's pose, the matcher (or the
//! renderer's ground-truth disparity) and the mapper build the distance map, the head
//! script goes through the head processor, the estimator decides, and its drive command
//! goes to the actuator's own safety gate ([`SafetyGate`], with a fresh system health) and
//! the sim's drive ([`SimDrive`]), stepped at the actuator's loop rate through the frame
//! period; the referee sees the chair after every gate step. Every stage is the service's
//! own library with the run config's sections (`[stereo]`, `[mapping]`, `[estimation]`,
//! `[capture.camera]`, `[actuation]`, `[referee]`), without processes, IPC or a clock: a
//! loaded machine makes it slower, not different, so its verdict is deterministic. The
//! referee ([`launcher::referee::Referee`]) is the one that judges `freespace run`.
//!
//! What it leaves out of the real loop: the pipeline's latency (the command of frame k
//! reaches the actuator at the start of frame k + `command_delay_frames`, 0 by default,
//! instead of 40-200 ms later at a time the machine decides; or, with a [`Latency`] model,
//! a drawn time under a frame period after the capture, the chair moving on meanwhile and
//! the estimator seeing the chair state of its decision's moment, which is the real loop's
//! timing without its stalls), the services' health (always fresh here) and the
//! processes' restarts. The real loop is `freespace run --scenario
//! NAME` (`tests/tests/scenarios.rs`, `scripts/test-realtime.sh`).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use actuation::drivers::{DriveDriver, Pose2, SimDrive};
use actuation::gate::{CommandView, GateConfig, GateInputs, HealthView, SafetyGate};
use capture::render::{ChairPose, FrameInput, RenderScratch, Renderer};
use capture::scenario::{load_scenario, Scenario};
use capture::service::CameraConfig;
use estimation::rng::SplitMix64;
use estimation::{EstimationConfig, Estimator, EstimatorOutput, Goal, Steering};
use ipc_types::{
    ChairState, DistanceMap, DriveReason, GateState, Header, StopReason, SystemHealth,
};
use launcher::closed_loop::{q4_density, LoopStats, SeenReport};
use launcher::config::RunConfig;
use launcher::referee::{ChairSample, Footprint, Pose, Referee, RefereeReport, Verdict};
use mapping::{DisparitySearch, DisparityView, Mapper, MappingConfig};
use stereo::matcher::{MatcherConfig, StereoMatcher};
use user_input::{HeadCalibration, HeadProcessor, HeadScript, HeadSimulator, QualityConfig};

/// How a lockstep run goes.
#[derive(Debug, Clone, PartialEq)]
pub struct LockstepOptions {
    /// frames per second of simulated time
    pub fps: f64,
    /// simulated seconds at most; `None`: the scenario's time limit plus one second (the
    /// run ends earlier once the referee has decided)
    pub seconds: Option<f64>,
    /// map the renderer's ground-truth disparity instead of the matcher's
    pub truth: bool,
    /// frames between a frame and the first chair step that applies its command (0: the
    /// command acts during the frame period that follows the frame)
    pub command_delay_frames: u32,
    /// keep running after the referee's verdict, until `seconds`
    pub run_past_verdict: bool,
    /// the pipeline's latency drawn frame by frame (instead of `command_delay_frames`):
    /// the estimator decides on frame k's map with the chair state of its decision time,
    /// and the command acts from then on, as in the real loop
    pub latency: Option<Latency>,
    /// what steers the autonomous mode, instead of the run config's `steering`
    pub steering: Option<Steering>,
}

/// A model of the real loop's timing: each frame's decision comes `min_ms..max_ms`
/// (uniform, drawn per frame from `seed`) after its capture, with the chair state of that
/// moment, and its command reaches the actuator then. The chair keeps moving on the
/// previous command in between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latency {
    /// seed of the draws: the same seed gives the same run
    pub seed: u64,
    /// the shortest time from a frame's capture to its command at the actuator, ms
    pub min_ms: f64,
    /// the longest, ms (less than a frame period)
    pub max_ms: f64,
}

impl Default for LockstepOptions {
    fn default() -> Self {
        Self {
            fps: 15.0,
            seconds: None,
            truth: false,
            command_delay_frames: 0,
            run_past_verdict: false,
            latency: None,
            steering: None,
        }
    }
}

/// Why a lockstep run could not run.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// the run config could not be loaded
    #[error("run config {path}: {message}")]
    Config {
        /// the file
        path: PathBuf,
        /// what is wrong
        message: String,
    },
    /// the scenario could not be loaded
    #[error("scenario {path}: {message}")]
    Scenario {
        /// the file
        path: PathBuf,
        /// what is wrong
        message: String,
    },
    /// an option is out of range
    #[error("lockstep option {name} = {value}: {why}")]
    Option {
        /// the option
        name: &'static str,
        /// its value
        value: f64,
        /// the rule
        why: &'static str,
    },
    /// a stage failed on a frame
    #[error("frame {frame} (t = {t_s:.2} s), {stage}: {message}")]
    Stage {
        /// the frame index
        frame: u64,
        /// scenario time, seconds
        t_s: f64,
        /// the stage
        stage: &'static str,
        /// its error
        message: String,
    },
}

/// What one frame of the loop saw and decided, for a caller that prints or checks it.
#[derive(Debug)]
pub struct FrameRecord<'a> {
    /// frame index
    pub frame: u64,
    /// scenario time of the frame, seconds
    pub t_s: f64,
    /// the chair's pose when the frame was taken (x m, y m, yaw rad, world frame)
    pub pose: (f64, f64, f64),
    /// the chair's forward speed then, m/s
    pub speed_mps: f64,
    /// the distance map of the frame
    pub map: &'a DistanceMap,
    /// the estimator's decision on it
    pub output: &'a EstimatorOutput,
    /// the estimator after it (its local map, its recovery)
    pub estimator: &'a Estimator,
}

/// `MIN,MAX` in milliseconds (a command-line value: `--latency-ms 40,65`).
pub fn parse_range_ms(text: &str) -> Result<(f64, f64), String> {
    let bad = || format!("'{text}' is not MIN,MAX in milliseconds (say 40,65)");
    let (a, b) = text.split_once(',').ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let b: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
        return Err(format!(
            "latency {a},{b} ms: MIN and MAX must be 0 <= MIN <= MAX"
        ));
    }
    Ok((a, b))
}

/// What steers the autonomous mode, by name (a command-line value: `--steering planner`).
pub fn parse_steering(text: &str) -> Result<Steering, String> {
    match text {
        "law" => Ok(Steering::Law),
        "planner" => Ok(Steering::Planner),
        other => Err(format!(
            "steering {other:?} is neither \"law\" nor \"planner\""
        )),
    }
}

/// The end of a lockstep run.
#[derive(Debug, Clone)]
pub struct LockstepResult {
    /// the scenario's name
    pub scenario: String,
    /// the referee's verdict
    pub verdict: Verdict,
    /// everything the referee found
    pub report: RefereeReport,
    /// frames run
    pub frames: u64,
    /// the last scenario time, seconds
    pub last_t_s: f64,
    /// the chair's pose at the end (x m, y m, yaw rad)
    pub final_pose: (f64, f64, f64),
    /// what the camera saw: disparity density per frame, the unknown share of each map
    pub seen: SeenReport,
    /// freespaces reported where the world has an obstacle ([`phantom_freespaces`]),
    /// summed over the frames
    pub phantom_freespaces: u64,
    /// the first few of them, described
    pub phantoms: Vec<String>,
}

/// Phantom freespaces described in a [`LockstepResult`] at most.
const KEEP_PHANTOMS: usize = 10;

impl LockstepResult {
    /// One line: verdict, clearance, time to goal, frames.
    pub fn summary(&self) -> String {
        let verdict = match &self.verdict {
            Verdict::Success => "success".to_owned(),
            Verdict::Failure(why) => format!("failure ({})", why.join("; ")),
            Verdict::Undecided => "undecided".to_owned(),
        };
        let clearance = self.report.min_clearance.as_ref().map_or_else(
            || "-".to_owned(),
            |c| format!("{:.3} m to '{}' at {:.1} s", c.distance_m, c.item, c.t_s),
        );
        let goal = self
            .report
            .time_to_goal_s
            .map_or_else(|| "-".to_owned(), |t| format!("{t:.1} s"));
        let pct =
            |x: Option<f64>| x.map_or_else(|| "-".to_owned(), |x| format!("{:.0} %", 100.0 * x));
        let mut stops: Vec<(String, usize)> = Vec::new();
        for s in &self.report.stops {
            match stops.iter_mut().find(|(r, _)| *r == s.reason) {
                Some(e) => e.1 += 1,
                None => stops.push((s.reason.clone(), 1)),
            }
        }
        let stops = if stops.is_empty() {
            "none".to_owned()
        } else {
            stops
                .iter()
                .map(|(r, n)| format!("{r} x{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "{}: {verdict} | min clearance {clearance} | time to goal {goal} | contact {} | stops {stops} | unexplained standstill {} | density {} (lowest {}) | unknown {} (highest {}) | phantom freespaces {} | {} frames, {:.1} s | final pose ({:.2}, {:.2}, {:.1} deg)",
            self.scenario,
            if self.report.first_contact.is_some() { "yes" } else { "none" },
            self.report
                .longest_unexplained_standstill
                .map_or("none".to_owned(), |l| format!("{:.1} s at {:.1} s", l.duration_s, l.from_t_s)),
            pct(self.seen.density_mean),
            pct(self.seen.density_min),
            pct(self.seen.unknown_share_mean),
            pct(self.seen.unknown_share_max),
            self.phantom_freespaces,
            self.frames,
            self.last_t_s,
            self.final_pose.0,
            self.final_pose.1,
            self.final_pose.2.to_degrees(),
        )
    }
}

/// The stamp of scenario time 0, ns.
const BASE_NS: u64 = 1_000_000_000;

/// The actuator of the loop: its safety gate and the sim's drive, stepped at the loop rate.
struct Actuator {
    gate: SafetyGate,
    drive: SimDrive,
    /// the drive command the gate holds
    command: Option<CommandView>,
    /// the next gate step's time, ns
    now_ns: u64,
    /// the gate's period, ns
    step_ns: u64,
    /// the chair after the last step (x m, y m, yaw rad, world frame)
    pose: (f64, f64, f64),
    /// what the gate applied at the last step
    speed_mps: f64,
    yaw_rate_radps: f64,
}

impl Actuator {
    /// Steps the gate and the drive until `until_ns` (no step before `floor_ns`), the
    /// referee seeing the chair after every step with the decision's `reason`. Returns
    /// whether the referee has decided; with `stop_at_verdict` it stops stepping then.
    fn run_until(
        &mut self,
        until_ns: u64,
        floor_ns: u64,
        referee: &mut Referee,
        reason: Option<DriveReason>,
        stop_at_verdict: bool,
    ) -> Result<bool, String> {
        let mut decided = referee.verdict().is_decided();
        while self.now_ns < until_ns {
            let t_ns = self.now_ns.max(floor_ns);
            let health = HealthView {
                received_ns: t_ns,
                health: SystemHealth {
                    header: Header::new(0, t_ns, 0),
                    ..SystemHealth::default()
                },
            };
            let g = self.gate.step(
                &GateInputs {
                    now_ns: t_ns,
                    command: self.command.as_ref(),
                    health: Some(&health),
                    invalid_command_at_ns: None,
                    shutting_down: false,
                    driver_fault: false,
                },
                self.step_ns as f32 * 1e-9,
            );
            self.drive
                .apply(g.speed_mps, g.yaw_rate_radps, t_ns)
                .map_err(|e| e.to_string())?;
            self.now_ns = t_ns + self.step_ns;
            self.drive.coast_to(self.now_ns);
            let p = self.drive.odometry();
            self.pose = (p.x_m, p.y_m, p.yaw_rad);
            (self.speed_mps, self.yaw_rate_radps) =
                (f64::from(g.speed_mps), f64::from(g.yaw_rate_radps));
            let sample = ChairSample {
                t_s: (self.now_ns - BASE_NS) as f64 * 1e-9,
                pose: Pose {
                    x_m: self.pose.0,
                    y_m: self.pose.1,
                    yaw_rad: self.pose.2,
                },
                speed_mps: self.speed_mps,
                gate: g.state,
                stop_reason: g.reason,
                drive_reason: reason,
            };
            decided = referee
                .observe(&sample)
                .map_err(|e| e.to_string())?
                .is_decided();
            if decided && stop_at_verdict {
                break;
            }
        }
        Ok(decided)
    }
}

/// The error of `stage` on frame `frame` (scenario time `t_s`; frame 0 at 0 s while setting
/// up).
fn stage_error(
    frame: u64,
    t_s: f64,
    stage: &'static str,
    e: impl std::fmt::Display,
) -> LockstepError {
    LockstepError::Stage {
        frame,
        t_s,
        stage,
        message: e.to_string(),
    }
}

/// Runs `scenario_path` in lockstep with the services' sections of `config_path`, calling
/// `on_frame` after every frame's decision.
pub fn run_lockstep(
    config_path: &Path,
    scenario_path: &Path,
    opts: &LockstepOptions,
    mut on_frame: impl FnMut(&FrameRecord<'_>),
) -> Result<LockstepResult, LockstepError> {
    if !(opts.fps.is_finite() && opts.fps >= 1.0 && opts.fps <= 1000.0) {
        return Err(LockstepError::Option {
            name: "fps",
            value: opts.fps,
            why: "must be between 1 and 1000",
        });
    }
    if let Some(s) = opts.seconds {
        if !(s.is_finite() && s > 0.0 && s <= 3600.0) {
            return Err(LockstepError::Option {
                name: "seconds",
                value: s,
                why: "must be more than 0 and at most 3600",
            });
        }
    }
    if let Some(l) = opts.latency {
        let period_ms = 1e3 / opts.fps;
        if !(l.min_ms.is_finite() && l.min_ms >= 0.0) {
            return Err(LockstepError::Option {
                name: "latency min_ms",
                value: l.min_ms,
                why: "must be 0 or more",
            });
        }
        if !(l.max_ms.is_finite() && l.max_ms >= l.min_ms && l.max_ms < period_ms) {
            return Err(LockstepError::Option {
                name: "latency max_ms",
                value: l.max_ms,
                why: "must be at least min_ms and less than a frame period",
            });
        }
        if opts.command_delay_frames != 0 {
            return Err(LockstepError::Option {
                name: "command_delay_frames",
                value: f64::from(opts.command_delay_frames),
                why: "must be 0 with a latency model (they are two models of the same delay)",
            });
        }
    }
    let cfg = RunConfig::load(config_path).map_err(|e| LockstepError::Config {
        path: config_path.to_owned(),
        message: e.to_string(),
    })?;
    let scenario_err = |message: String| LockstepError::Scenario {
        path: scenario_path.to_owned(),
        message,
    };
    let scenario = load_scenario(scenario_path).map_err(|e| scenario_err(e.to_string()))?;
    let head = HeadScript::from_scenario_file(scenario_path)
        .map_err(|e| scenario_err(e.to_string()))?
        .unwrap_or_default();
    // a section the config leaves out is the library's default, as in the service
    let camera_cfg = cfg
        .capture
        .as_ref()
        .map_or_else(CameraConfig::default, |c| c.camera.clone());
    let matcher_cfg = cfg
        .stereo
        .as_ref()
        .map_or_else(MatcherConfig::default, |s| s.matcher.clone());
    let map_cfg = cfg
        .mapping
        .as_ref()
        .map_or_else(MappingConfig::default, |m| m.map.clone());
    let mut est_cfg = cfg
        .estimation
        .as_ref()
        .map_or_else(EstimationConfig::default, |e| e.estimator.clone());
    if let Some(steering) = opts.steering {
        est_cfg.steering = steering;
    }
    let gate_cfg = cfg
        .actuation
        .as_ref()
        .map_or_else(GateConfig::default, |a| a.gate.clone());
    let loop_hz = cfg
        .actuation
        .as_ref()
        .map_or(actuation::service::DEFAULT_LOOP_HZ, |a| a.loop_hz);

    let cal = HeadCalibration::default();
    let mut head_sim = HeadSimulator::new(head, cal.sensor_model());
    let mut head_proc = HeadProcessor::new(&cal, QualityConfig::default());
    let renderer = Renderer::new(camera_cfg.model(), camera_cfg.mount())
        .map_err(|e| stage_error(0, 0.0, "renderer", e))?;
    let camera = *renderer.camera();
    let (w, h) = (camera.width_px, camera.height_px);
    let n = camera.pixel_count();
    let geometry = camera.stereo_geometry();
    let mut matcher =
        StereoMatcher::new(matcher_cfg, w, h).map_err(|e| stage_error(0, 0.0, "stereo", e))?;
    let search = {
        let mc = matcher.config();
        DisparitySearch {
            min_disparity_px: mc.min_disparity,
            num_disparities: mc.num_disparities,
            block_px: mc.block_size,
        }
    };
    let mut mapper = Mapper::new(map_cfg, w, h).map_err(|e| stage_error(0, 0.0, "mapping", e))?;
    let mut est = Estimator::new(est_cfg).map_err(|e| stage_error(0, 0.0, "estimation", e))?;
    if let Some(g) = scenario.goal {
        est.set_goal(Goal::PointInWorld {
            x_m: g.x_m,
            y_m: g.y_m,
        });
    }
    let mut referee = Referee::new(scenario.clone(), Footprint::from_config(&cfg.referee));
    let seconds = opts.seconds.unwrap_or_else(|| {
        referee
            .criteria()
            .map_or(30.0, |c| c.time_limit_s + 1.0)
            .min(3600.0)
    });

    let (mut left, mut right, mut q4) = (vec![0u8; n * 3], vec![0u8; n * 3], vec![0u16; n]);
    let (mut disp, mut depth) = (vec![0f32; n], vec![0f32; n]);
    let mut scratch = RenderScratch::new(&camera);
    let mut pose = (
        scenario.start.x_m,
        scenario.start.y_m,
        scenario.start.yaw_rad,
    );
    let mut act = Actuator {
        gate: SafetyGate::new(gate_cfg),
        drive: SimDrive::new(Pose2 {
            x_m: pose.0,
            y_m: pose.1,
            yaw_rad: pose.2,
        }),
        command: None,
        now_ns: BASE_NS,
        step_ns: (1e9 / loop_hz).round() as u64,
        pose,
        speed_mps: 0.0,
        yaw_rate_radps: 0.0,
    };
    let dt = 1.0 / opts.fps;
    let frames = (seconds * opts.fps).ceil() as u64;
    let head_step_s = 0.02;
    let mut head_t = 0.0;
    // commands waiting to reach the actuator
    let mut pending: VecDeque<ipc_types::DriveCommand> = VecDeque::new();
    // only its counts of what was seen (the stamps are simulated)
    let mut seen = LoopStats::new(BASE_NS);
    let (mut phantom_count, mut phantoms) = (0u64, Vec::new());
    let mut rng = SplitMix64::new(opts.latency.map_or(0, |l| l.seed));
    let mut frame = 0;
    let mut t = 0.0;
    let mut reason = None;
    // the start, standing: a box in the start footprint is a contact at t = 0
    referee
        .observe(&ChairSample {
            t_s: 0.0,
            pose: Pose {
                x_m: pose.0,
                y_m: pose.1,
                yaw_rad: pose.2,
            },
            speed_mps: 0.0,
            gate: GateState::Stopped,
            stop_reason: StopReason::Startup,
            drive_reason: None,
        })
        .map_err(|e| stage_error(0, 0.0, "referee", e))?;
    let stop_at_verdict = !opts.run_past_verdict;
    while frame < frames {
        t = frame as f64 * dt;
        let src = BASE_NS + (t * 1e9) as u64;
        let period_end_ns = src + (dt * 1e9) as u64;
        let mut decided = act
            .run_until(src, src, &mut referee, reason, stop_at_verdict)
            .map_err(|e| stage_error(frame, t, "actuation", e))?;
        if decided && stop_at_verdict {
            break;
        }
        pose = act.pose;
        let cp = ChairPose {
            x_m: pose.0,
            y_m: pose.1,
            yaw_rad: pose.2,
        };
        if opts.truth {
            renderer
                .ground_truth_into(&scenario, cp, t, &mut disp, &mut depth)
                .map_err(|e| stage_error(frame, t, "render", e))?;
            for (q, d) in q4.iter_mut().zip(&disp) {
                *q = if d.is_finite() && *d >= 0.0 && *d < 4000.0 {
                    (d * 16.0).round() as u16
                } else {
                    0xFFFF
                };
            }
        } else {
            // the sim drive's motion at this moment: the look's motion blur
            let (speed_mps, yaw_rate_radps) = act.drive.velocity();
            let moving = FrameInput {
                pose: cp,
                t_s: t,
                speed_mps: f64::from(speed_mps),
                yaw_rate_radps: f64::from(yaw_rate_radps),
            };
            renderer
                .render_frame_into(&scenario, &moving, &mut left, &mut right, &mut scratch)
                .map_err(|e| stage_error(frame, t, "render", e))?;
            matcher
                .compute_u16_into(&left, &right, &mut q4)
                .map_err(|e| stage_error(frame, t, "stereo", e))?;
        }
        let mut map = DistanceMap::default();
        // the matcher's search bounds what the mapping counts as seen (ground truth: all)
        let view = DisparityView::q4(&q4, w, h, geometry);
        let view = if opts.truth {
            view
        } else {
            view.with_search(search)
        };
        mapper
            .process_into(view, &mut map)
            .map_err(|e| stage_error(frame, t, "mapping", e))?;
        if let Some(d) = q4_density(&q4) {
            seen.disparity_density(d);
        }
        for p in phantom_freespaces(&scenario, &map, pose, t) {
            phantom_count += 1;
            if phantoms.len() < KEEP_PHANTOMS {
                phantoms.push(p);
            }
        }
        if let Some(u) = map.unknown_share() {
            seen.map_unknown_share(u);
        }
        // the decision: with a latency model the chair moves on until its moment and the
        // estimator sees the chair state of then; without, it decides on the frame's pose
        // 40 ms "later" (the stamps' ages only)
        let now = match opts.latency {
            Some(l) => {
                let lat_ms = l.min_ms + (l.max_ms - l.min_ms) * rng.uniform();
                let decide_ns = src + (lat_ms * 1e6) as u64;
                decided = act
                    .run_until(decide_ns, src, &mut referee, reason, stop_at_verdict)
                    .map_err(|e| stage_error(frame, t, "actuation", e))?;
                if decided && stop_at_verdict {
                    break;
                }
                decide_ns
            }
            None => src + 40_000_000,
        };
        map.header = Header::new(frame, now - 1_000_000, src);
        // the chair state of the decision's moment (the frame's pose without a latency model)
        let chair_pose = act.pose;
        while head_t <= (now - BASE_NS) as f64 * 1e-9 {
            let stamp = BASE_NS + (head_t * 1e9) as u64;
            // a dropout sends nothing; a rejected reading is the processor's to count
            if let Some(volts) = head_sim.sample(head_t) {
                let _ = head_proc.push(stamp, volts);
            }
            head_t += head_step_s;
        }
        let head_msg = user_input::service::to_message(&head_proc.output(now), frame, now);
        let chair = ChairState {
            header: Header::new(frame, now - 2_000_000, 0),
            x_m: chair_pose.0,
            y_m: chair_pose.1,
            yaw_rad: chair_pose.2,
            applied_speed_mps: act.speed_mps as f32,
            applied_yaw_rate_radps: act.yaw_rate_radps as f32,
            ..ChairState::default()
        };
        let out = est
            .step(&map, &chair, Some(&head_msg), now)
            .map_err(|e| stage_error(frame, t, "estimation", e))?;
        on_frame(&FrameRecord {
            frame,
            t_s: t,
            pose,
            speed_mps: act.speed_mps,
            map: &map,
            output: &out,
            estimator: &est,
        });
        reason = Some(out.reason);

        // the actuator: without a latency model the command reaches it
        // `command_delay_frames` frame periods after its frame (at the start of that
        // period); its safety gate and the sim's drive step at the actuator's loop rate
        // through the period, with a fresh system health
        let cmd = out.to_drive_command(frame, now);
        if opts.latency.is_some() {
            act.command = Some(CommandView {
                received_ns: now,
                command: cmd,
            });
        } else {
            pending.push_back(cmd);
            if pending.len() > opts.command_delay_frames as usize {
                if let Some(c) = pending.pop_front() {
                    act.command = Some(CommandView {
                        received_ns: src,
                        command: c,
                    });
                }
            }
        }
        decided = act
            .run_until(period_end_ns, src, &mut referee, reason, stop_at_verdict)
            .map_err(|e| stage_error(frame, t, "actuation", e))?;
        frame += 1;
        if decided && stop_at_verdict {
            break;
        }
    }
    pose = act.pose;
    let last_t_s = t + dt;
    referee.finish(last_t_s);
    Ok(LockstepResult {
        scenario: scenario.info.name.clone(),
        verdict: referee.verdict().clone(),
        report: referee.report().clone(),
        frames: frame,
        last_t_s,
        final_pose: pose,
        seen: seen.seen(),
        phantom_freespaces: phantom_count,
        phantoms,
    })
}

/// How far beyond a freespace's reported centre the world must be clear for it to be real,
/// metres: the mapping must have seen floor `corridor_beyond_m` (0.5 m) beyond the mouth
/// through its middle; this leaves 0.15 m for the grid's cells and the edges' errors.
const PHANTOM_BEYOND_M: f64 = 0.35;

/// The freespaces of `map` (seen from `pose` at scenario time `t_s`) that the world does not
/// have: an obstacle of the scenario stands on their centre, or within
/// [`PHANTOM_BEYOND_M`] beyond it along the bearing from the chair, below its reported
/// clear height (between 0.05 m above the floor and 1.3 m, under the chair's height: a
/// bar over a gap whose height was measured at or below the bar is that freespace's
/// height, not a phantom). A plain wall mapped as a freespace (issue 18) is one.
pub fn phantom_freespaces(
    scenario: &Scenario,
    map: &DistanceMap,
    pose: (f64, f64, f64),
    t_s: f64,
) -> Vec<String> {
    let count = (map.freespace_count as usize).min(ipc_types::MAX_FREESPACES);
    let (s, c) = pose.2.sin_cos();
    let mut phantom = Vec::new();
    for f in &map.freespaces[..count] {
        let (bx, by) = (f64::from(f.centre_x_m), f64::from(f.centre_y_m));
        let (wx, wy) = (pose.0 + c * bx - s * by, pose.1 + s * bx + c * by);
        let bearing = pose.2 + by.atan2(bx);
        let (ds, dc) = bearing.sin_cos();
        let mut blocked: Option<String> = None;
        scenario.for_each_obstacle_at(t_s, |b| {
            for k in 0..=10 {
                let a = PHANTOM_BEYOND_M * f64::from(k) / 10.0;
                let (px, py) = (wx + a * dc, wy + a * ds);
                if blocked.is_none()
                    && [0.05, 0.5, 1.0, 1.3]
                        .iter()
                        .filter(|&&z| z < f64::from(f.height_m))
                        .any(|&z| b.contains([px, py, z]))
                {
                    let item = scenario
                        .item_name(capture::scenario::ItemRef {
                            list: b.kind.list(),
                            index: b.index,
                        })
                        .map_or_else(|| format!("{:?} {}", b.kind, b.index), str::to_owned);
                    blocked = Some(format!(
                        "t = {t_s:.2} s, chair at ({:.2}, {:.2}, {:.1} deg): freespace w = {:.2} m h = {:.2} m at ({wx:.2}, {wy:.2}), {a:.2} m beyond it: {item}",
                        pose.0,
                        pose.1,
                        pose.2.to_degrees(),
                        f.width_m,
                        f.height_m.min(99.0),
                    ));
                }
            }
        });
        phantom.extend(blocked);
    }
    phantom
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_in_the_start_footprint_is_a_contact_at_once() {
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let text = std::fs::read_to_string(here.join("config/scenarios/exp4-1.toml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let scn = dir.path().join("boxed.toml");
        let boxed = format!(
            "{text}\n[[world.boxes]]\nname = \"in-the-way\"\ncentre = [0.5, 0.0]\nsize_m = [0.2, 0.2, 1.0]\ntexture_seed = 9\n"
        );
        std::fs::write(&scn, boxed).unwrap();
        let r = run_lockstep(
            &here.join("config/freespace.toml"),
            &scn,
            &LockstepOptions::default(),
            |_| {},
        )
        .unwrap();
        let contact = r.report.first_contact.as_ref().expect("a contact");
        assert_eq!(contact.t_s, 0.0, "{contact:?}");
        assert!(matches!(r.verdict, Verdict::Failure(_)), "{}", r.summary());
        assert_eq!(
            r.frames, 0,
            "the run ends once the referee has decided: here before the first frame"
        );
    }

    #[test]
    fn a_latency_model_is_deterministic_per_seed_and_moves_the_chair_differently() {
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let cfg = here.join("config/freespace.toml");
        let scn = here.join("config/scenarios/exp4-1.toml");
        let run = |seed| {
            let opts = LockstepOptions {
                seconds: Some(2.5),
                latency: Some(Latency {
                    seed,
                    min_ms: 30.0,
                    max_ms: 60.0,
                }),
                ..LockstepOptions::default()
            };
            run_lockstep(&cfg, &scn, &opts, |_| {}).unwrap()
        };
        let (a, b, c) = (run(7), run(7), run(8));
        assert_eq!(a.final_pose, b.final_pose);
        assert!(a.final_pose.0 > 0.5, "the chair drove: {}", a.summary());
        assert_ne!(a.final_pose, c.final_pose, "another seed, other timings");
        let plain = run_lockstep(
            &cfg,
            &scn,
            &LockstepOptions {
                seconds: Some(2.5),
                ..LockstepOptions::default()
            },
            |_| {},
        )
        .unwrap();
        assert_ne!(a.final_pose, plain.final_pose);
    }

    #[test]
    fn bad_options_are_named() {
        let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let cfg = here.join("config/freespace.toml");
        let scn = here.join("config/scenarios/exp4-1.toml");
        let opts = LockstepOptions {
            fps: f64::NAN,
            ..LockstepOptions::default()
        };
        let e = run_lockstep(&cfg, &scn, &opts, |_| {}).unwrap_err();
        assert!(e.to_string().contains("fps = NaN"), "{e}");
        let opts = LockstepOptions {
            seconds: Some(-1.0),
            ..LockstepOptions::default()
        };
        let e = run_lockstep(&cfg, &scn, &opts, |_| {}).unwrap_err();
        assert!(e.to_string().contains("seconds = -1"), "{e}");
        let latency = |min_ms, max_ms| LockstepOptions {
            latency: Some(Latency {
                seed: 1,
                min_ms,
                max_ms,
            }),
            ..LockstepOptions::default()
        };
        let e = run_lockstep(&cfg, &scn, &latency(30.0, 70.0), |_| {}).unwrap_err();
        assert!(e.to_string().contains("latency max_ms = 70"), "{e}");
        let e = run_lockstep(&cfg, &scn, &latency(f64::NAN, 50.0), |_| {}).unwrap_err();
        assert!(e.to_string().contains("latency min_ms = NaN"), "{e}");
        let e = run_lockstep(&cfg, &scn, &latency(40.0, 30.0), |_| {}).unwrap_err();
        assert!(e.to_string().contains("latency max_ms = 30"), "{e}");
        let both = LockstepOptions {
            command_delay_frames: 1,
            ..latency(30.0, 50.0)
        };
        let e = run_lockstep(&cfg, &scn, &both, |_| {}).unwrap_err();
        assert!(e.to_string().contains("command_delay_frames = 1"), "{e}");
        let e = run_lockstep(
            &cfg,
            &here.join("no/such.toml"),
            &LockstepOptions::default(),
            |_| {},
        )
        .unwrap_err();
        assert!(e.to_string().contains("no/such.toml"), "{e}");
    }
}
