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
//! instead of 40-200 ms later at a time the machine decides), the services' health (always
//! fresh here) and the processes' restarts. The real loop is `freespace run --scenario
//! NAME` (`tests/tests/scenarios.rs`, `scripts/test-realtime.sh`).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use actuation::drivers::{DriveDriver, Pose2, SimDrive};
use actuation::gate::{CommandView, GateConfig, GateInputs, HealthView, SafetyGate};
use capture::render::{ChairPose, Renderer};
use capture::scenario::load_scenario;
use capture::service::CameraConfig;
use estimation::{EstimationConfig, Estimator, EstimatorOutput, Goal};
use ipc_types::{ChairState, DistanceMap, GateState, Header, StopReason, SystemHealth};
use launcher::config::RunConfig;
use launcher::referee::{ChairSample, Footprint, Pose, Referee, RefereeReport, Verdict};
use mapping::{DisparityView, Mapper, MappingConfig};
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
}

impl Default for LockstepOptions {
    fn default() -> Self {
        Self {
            fps: 15.0,
            seconds: None,
            truth: false,
            command_delay_frames: 0,
            run_past_verdict: false,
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
}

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
        format!(
            "{}: {verdict} | min clearance {clearance} | time to goal {goal} | contact {} | {} frames, {:.1} s | final pose ({:.2}, {:.2}, {:.1} deg)",
            self.scenario,
            if self.report.first_contact.is_some() { "yes" } else { "none" },
            self.frames,
            self.last_t_s,
            self.final_pose.0,
            self.final_pose.1,
            self.final_pose.2.to_degrees(),
        )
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
    let est_cfg = cfg
        .estimation
        .as_ref()
        .map_or_else(EstimationConfig::default, |e| e.estimator.clone());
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
    let mut pose = (
        scenario.start.x_m,
        scenario.start.y_m,
        scenario.start.yaw_rad,
    );
    let mut gate = SafetyGate::new(gate_cfg);
    let mut drive = SimDrive::new(Pose2 {
        x_m: pose.0,
        y_m: pose.1,
        yaw_rad: pose.2,
    });
    let (mut v, mut wz) = (0.0f64, 0.0f64);
    let dt = 1.0 / opts.fps;
    // the actuator's loop: gate steps of this period, ns
    let step_ns = (1e9 / loop_hz).round() as u64;
    let frames = (seconds * opts.fps).ceil() as u64;
    let base_ns = 1_000_000_000u64;
    let head_step_s = 0.02;
    let mut head_t = 0.0;
    // commands waiting to reach the actuator
    let mut pending: VecDeque<ipc_types::DriveCommand> = VecDeque::new();
    let mut command: Option<CommandView> = None;
    let mut gate_now_ns = base_ns;
    let mut frame = 0;
    let mut t = 0.0;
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
    while frame < frames {
        t = frame as f64 * dt;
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
            renderer
                .render_into(&scenario, cp, t, &mut left, &mut right)
                .map_err(|e| stage_error(frame, t, "render", e))?;
            matcher
                .compute_u16_into(&left, &right, &mut q4)
                .map_err(|e| stage_error(frame, t, "stereo", e))?;
        }
        let mut map = DistanceMap::default();
        mapper
            .process_into(DisparityView::q4(&q4, w, h, geometry), &mut map)
            .map_err(|e| stage_error(frame, t, "mapping", e))?;
        let src = base_ns + (t * 1e9) as u64;
        let now = src + 40_000_000;
        map.header = Header::new(frame, now - 1_000_000, src);
        while head_t <= t + 0.04 {
            let stamp = base_ns + (head_t * 1e9) as u64;
            // a dropout sends nothing; a rejected reading is the processor's to count
            if let Some(volts) = head_sim.sample(head_t) {
                let _ = head_proc.push(stamp, volts);
            }
            head_t += head_step_s;
        }
        let head_msg = user_input::service::to_message(&head_proc.output(now), frame, now);
        let chair = ChairState {
            header: Header::new(frame, now - 2_000_000, 0),
            x_m: pose.0,
            y_m: pose.1,
            yaw_rad: pose.2,
            applied_speed_mps: v as f32,
            applied_yaw_rate_radps: wz as f32,
            ..ChairState::default()
        };
        let out = est
            .step(&map, &chair, Some(&head_msg), now)
            .map_err(|e| stage_error(frame, t, "estimation", e))?;
        on_frame(&FrameRecord {
            frame,
            t_s: t,
            pose,
            speed_mps: v,
            map: &map,
            output: &out,
        });

        // the actuator: the command reaches it `command_delay_frames` frame periods after
        // its frame (at the start of that period), and its safety gate and the sim's drive
        // step at the actuator's loop rate through the period, with a fresh system health
        pending.push_back(out.to_drive_command(frame, now));
        if pending.len() > opts.command_delay_frames as usize {
            if let Some(c) = pending.pop_front() {
                command = Some(CommandView {
                    received_ns: src,
                    command: c,
                });
            }
        }
        let period_end_ns = src + (dt * 1e9) as u64;
        let mut decided = referee.verdict().is_decided();
        while gate_now_ns < period_end_ns {
            let gate_t_ns = gate_now_ns.max(src);
            let health = HealthView {
                received_ns: gate_t_ns,
                health: SystemHealth {
                    header: Header::new(0, gate_t_ns, 0),
                    ..SystemHealth::default()
                },
            };
            let g = gate.step(
                &GateInputs {
                    now_ns: gate_t_ns,
                    command: command.as_ref(),
                    health: Some(&health),
                    invalid_command_at_ns: None,
                    shutting_down: false,
                    driver_fault: false,
                },
                step_ns as f32 * 1e-9,
            );
            drive
                .apply(g.speed_mps, g.yaw_rate_radps, gate_t_ns)
                .map_err(|e| stage_error(frame, t, "actuation", e))?;
            gate_now_ns = gate_t_ns + step_ns;
            drive.coast_to(gate_now_ns);
            let p = drive.odometry();
            pose = (p.x_m, p.y_m, p.yaw_rad);
            (v, wz) = (f64::from(g.speed_mps), f64::from(g.yaw_rate_radps));
            let sample = ChairSample {
                t_s: (gate_now_ns - base_ns) as f64 * 1e-9,
                pose: Pose {
                    x_m: pose.0,
                    y_m: pose.1,
                    yaw_rad: pose.2,
                },
                speed_mps: v,
                gate: g.state,
                stop_reason: g.reason,
                drive_reason: Some(out.reason),
            };
            decided = referee
                .observe(&sample)
                .map_err(|e| stage_error(frame, t, "referee", e))?
                .is_decided();
            if decided && !opts.run_past_verdict {
                break;
            }
        }
        frame += 1;
        if decided && !opts.run_past_verdict {
            break;
        }
    }
    let last_t_s = t + dt;
    referee.finish(last_t_s);
    Ok(LockstepResult {
        scenario: scenario.info.name.clone(),
        verdict: referee.verdict().clone(),
        report: referee.report().clone(),
        frames: frame,
        last_t_s,
        final_pose: pose,
    })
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
        assert_eq!(r.frames, 1, "the run ends once the referee has decided");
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
