//! The per-frame control decision (`algorithms.md` sections 5, 6, 8 and 9): one pure
//! [`Estimator::step`] per distance map, from (map, chair state, head command, now) to a
//! drive command. No IPC and no clock: `now_ns` is passed in and compared with the stamps in
//! the messages' headers.
//!
//! Per frame:
//! 1. the map and chair state are validated (an invalid one is an error: the caller skips
//!    the sample and publishes [`Estimator::stop_output`]); a map not newer than the last one
//!    is an error too (no double update);
//! 2. inputs older than the staleness limit (the map's camera frame, the chair state) give a
//!    stop with reason `StaleInputs` and change no belief;
//! 3. the tracks move by the ego-motion between the last two odometry poses, predict, and
//!    take this frame's freespaces ([`crate::tracks`]);
//! 4. the head command becomes an observation: lost (none, stale, invalid, or quality
//!    Lost), no command (neutral or rejected), or a command toward a direction, whose
//!    evidence is scaled by the P(pass) of that direction ([`crate::intention`]);
//! 5. the mode: user when P(u_user) > `user_threshold`, else auto;
//! 6. auto: the freespace the user's last head command pointed at (the track ahead
//!    nearest the commanded bearing, kept in the world frame so a command given before the
//!    freespace is seen still counts, until a freespace has been passed: the
//!    semi-autonomous choice of section 8), else the freespace being passed through, else the passable track (by the configured
//!    decision mode) nearest the goal direction, else the goal direction itself; the dynamic freespace along that path
//!    ([`crate::dynamic`]); the steering law ([`crate::control`]) with d_f from the scan
//!    ([`crate::path`]) or, heading through the chosen freespace, its mouth distance plus
//!    the gap depth; while the dynamic freespace is not passable the speed is scaled down and
//!    d_f is the distance to where the path narrows below d_s, so the chair stops at k_s
//!    there and waits;
//! 7. user: the head's proportional command, forward speed limited by d_f and k_s;
//! 8. safety, in every mode: an obstacle in the corridor straight ahead or along the
//!    steering direction nearer than k_s stops the chair (`obstacle_too_close`), and so
//!    does the unknown (`unknown_ahead`: the seen floor ends there, [`crate::path`]), which
//!    also slows the chair like an obstacle; a lost head stream in user mode stops it; the
//!    output is clamped to the configured limits and checked against
//!    `DriveCommand::validate`.

use ipc_types::{
    ChairState, DistanceMap, DriveCommand, DriveMode, DriveReason, HeadCommand, HeadQuality,
    HeadWindow, Header, MessageError,
};

use crate::config::{ConfigError, EstimationConfig, Steering};
use crate::control::{speed_limit_mps, steer_toward_angle};
use crate::drops::DropMemory;
use crate::dynamic::{DynamicEstimate, DynamicFreespace};
use crate::histogram::FilterError;
use crate::intention::{HeadObservation, IntentionFilter};
use crate::local_map::{Footprint, LocalMap};
use crate::path::{scan_path, scan_path_via, PathScan};
use crate::planner::{Motions, PlanOutcome, Planner, PlannerConfig};
use crate::recovery::{Action, Plans, Recovery};
use crate::tracks::{wrap_angle_rad, EgoMotion, TrackEstimate, TrackTable};
use crate::unseen::UnseenMemory;

/// Errors of one estimator step (and of building one).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimationError {
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The distance map failed `DistanceMap::validate`.
    #[error("distance map rejected: {0}")]
    InvalidMap(MessageError),
    /// The chair state failed `ChairState::validate`.
    #[error("chair state rejected: {0}")]
    InvalidChairState(MessageError),
    /// The distance map is not newer than the last one processed.
    #[error("distance map source stamp {source_stamp_ns} ns is not after the last one, {last_source_stamp_ns} ns")]
    OutOfOrder {
        /// the map's source stamp
        source_stamp_ns: u64,
        /// the source stamp of the last map processed
        last_source_stamp_ns: u64,
    },
    /// A filter rejected an input.
    #[error(transparent)]
    Filter(#[from] FilterError),
}

/// Where the autonomous mode wants to go.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Goal {
    /// straight ahead of the chair
    #[default]
    StraightAhead,
    /// a heading in the current `base`, radians (left positive)
    HeadingInBase {
        /// the heading
        heading_rad: f32,
    },
    /// a point in the odometry (world) frame of `ChairState`; reached within
    /// `goal_tolerance_m`
    PointInWorld {
        /// x, metres
        x_m: f64,
        /// y, metres
        y_m: f64,
    },
    /// the direction of the user's last head command (semi-autonomous), straight ahead
    /// before the first
    UserDirection,
}

/// Remembered drop-off points at most (one per polar bin and frame, merged within 5 cm).
fn cfg_drop_capacity() -> usize {
    2048
}

/// The world-frame point of `(x_m, y_m)` in the `base` of `pose` (x, y, yaw).
fn to_world(pose: (f64, f64, f64), x_m: f32, y_m: f32) -> (f64, f64) {
    let (s, c) = pose.2.sin_cos();
    let (x, y) = (f64::from(x_m), f64::from(y_m));
    (pose.0 + c * x - s * y, pose.1 + s * x + c * y)
}

/// What one step decided, with the estimates behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorOutput {
    /// drive mode
    pub mode: DriveMode,
    /// forward speed, m/s (0 in `Stop`)
    pub speed_mps: f32,
    /// yaw rate, rad/s, left positive (0 in `Stop`)
    pub yaw_rate_radps: f32,
    /// P(u_user)
    pub p_user: f32,
    /// P(pass) of the chosen freespace (by the decision mode), else P(W_d >= d_s)
    pub p_pass: f32,
    /// why
    pub reason: DriveReason,
    /// capture stamp of the map this decision used (0 when none)
    pub source_stamp_ns: u64,
    /// the freespace track steered to, if any
    pub chosen: Option<TrackEstimate>,
    /// the dynamic freespace along the path
    pub dynamic: DynamicEstimate,
    /// the scan along the path
    pub path: PathScan,
    /// steering angle theta, radians
    pub steering_rad: f32,
    /// the free distance d_f the speed was limited by, metres
    pub free_distance_m: f32,
    /// live tracks after this step
    pub live_tracks: u32,
}

impl EstimatorOutput {
    /// The wire message, with the given sequence number and creation stamp; its
    /// `source_stamp_ns` is the map's (capped at `stamp_ns`).
    pub fn to_drive_command(&self, seq: u64, stamp_ns: u64) -> DriveCommand {
        DriveCommand {
            header: Header::new(seq, stamp_ns, self.source_stamp_ns.min(stamp_ns)),
            mode: self.mode as u32,
            speed_mps: self.speed_mps,
            yaw_rate_radps: self.yaw_rate_radps,
            p_user: self.p_user,
            p_pass: self.p_pass,
            reason: self.reason as u32,
            chosen_width_m: self
                .chosen
                .map_or(0.0, |t| t.width_mean_m.clamp(0.0, 100.0)),
            chosen_height_m: self
                .chosen
                .map_or(0.0, |t| t.height_mean_m.clamp(0.0, 100.0)),
            chosen_centre_x_m: self
                .chosen
                .map_or(0.0, |t| t.centre_x_m.clamp(-1000.0, 1000.0)),
            chosen_centre_y_m: self
                .chosen
                .map_or(0.0, |t| t.centre_y_m.clamp(-1000.0, 1000.0)),
        }
    }
}

/// The head input of one frame, as the estimator reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum HeadInput {
    Lost,
    Neutral,
    Command { forward: f32, turn: f32 },
}

/// The estimation stage: freespace tracks, dynamic freespace, user intention and the drive
/// decision. Everything is allocated in [`Estimator::new`].
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimationConfig,
    tracks: TrackTable,
    dynamic: DynamicFreespace,
    intention: IntentionFilter,
    goal: Goal,
    last_source_ns: Option<u64>,
    last_pose: Option<(f64, f64, f64)>,
    last_user_direction_rad: Option<f32>,
    /// the world-frame bearing of the user's last head command, until a freespace has been
    /// passed
    user_bearing_w: Option<f64>,
    /// the freespace the chair is committed to pass through
    passage: Option<Passage>,
    /// drop-offs seen, for when their edge is out of view
    drops: DropMemory,
    /// where the unknown began, for when that is in the blind zone
    unseen: UnseenMemory,
    /// the fused local map
    local_map: LocalMap,
    /// the local planner over it
    planner: Planner,
    /// what the planner does when no way makes progress
    recovery: Recovery,
    /// the last commanded yaw rate, rad/s
    last_yaw_cmd_radps: f32,
    /// since when the autonomous mode has stood still by the forward plan, ns
    stall_since_ns: Option<u64>,
}

/// A forward plan whose command comes to a standstill (the speed ramp before k_s, say) for
/// this long is no progress, seconds: the recovery takes over.
const STALL_S: f64 = 1.0;

/// The path direction scanned for a forward plan: the chord of its arc over this time,
/// seconds (half the yaw turned in it).
const PLAN_CHORD_S: f32 = 1.5;

/// The footprint of a configuration.
pub fn footprint_of(cfg: &EstimationConfig) -> Footprint {
    Footprint {
        front_m: cfg.chair_front_m,
        rear_m: cfg.chair_rear_m,
        half_width_m: 0.5 * cfg.chair_width_m,
    }
}

/// The planner configuration of an estimation configuration.
pub fn planner_config_of(cfg: &EstimationConfig) -> PlannerConfig {
    PlannerConfig {
        footprint: footprint_of(cfg),
        max_speed_mps: cfg.max_auto_speed_mps,
        reverse_speed_mps: cfg.recovery_reverse_speed_mps,
        max_yaw_rate_radps: cfg.max_yaw_rate_radps,
        accel_mps2: cfg.accel_mps2,
        yaw_accel_radps2: cfg.yaw_accel_radps2,
        margin_m: cfg.planner_margin_m,
        preferred_clearance_m: cfg.planner_clearance_m,
    }
}

/// A committed passage may be given up (blocked, its freespace gone) only while the chair's
/// front is at least this far before the mouth's centre line, metres.
const RELEASE_BEFORE_MOUTH_M: f64 = 0.2;
/// ... and only when its way ends within this of the safe distance k_s, metres.
const RELEASE_BLOCKED_MARGIN_M: f32 = 0.25;
/// A committed passage whose way is so blocked is passed once the base is this far beyond
/// the mouth's centre (the rear, 0.25 m behind the base, is then out of a shallow mouth),
/// metres.
const RELEASE_PAST_CENTRE_M: f64 = 0.4;

/// A freespace the chair has come within `commit_distance_m` of while steering to it: kept
/// in the odometry (world) frame, so that the chair still drives through it after the
/// camera has lost its edges (they leave the view about a metre before the mouth) and
/// does not turn to the goal or to another freespace half-way through.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Passage {
    /// the track
    id: u32,
    /// centre in the world frame, metres
    centre_w: (f64, f64),
    /// direction of passage in the world frame (the approach), radians
    dir_w: f64,
}

impl Passage {
    /// How far the base is past the centre along the direction of passage, metres.
    fn progress_m(&self, pose: (f64, f64, f64)) -> f64 {
        let (s, c) = self.dir_w.sin_cos();
        (pose.0 - self.centre_w.0) * c + (pose.1 - self.centre_w.1) * s
    }

    /// The point `ahead_m` beyond the centre along the direction of passage, in `base`.
    fn aim_in_base(&self, pose: (f64, f64, f64), ahead_m: f64) -> (f64, f64) {
        let (s, c) = self.dir_w.sin_cos();
        let (ax, ay) = (
            self.centre_w.0 + ahead_m * c - pose.0,
            self.centre_w.1 + ahead_m * s - pose.1,
        );
        let (sy, cy) = pose.2.sin_cos();
        (cy * ax + sy * ay, -sy * ax + cy * ay)
    }
}

impl Estimator {
    /// An estimator with a validated configuration.
    pub fn new(cfg: EstimationConfig) -> Result<Self, EstimationError> {
        let cfg = cfg.validated()?;
        let planner = Planner::new(planner_config_of(&cfg));
        let mut local_map = LocalMap::new();
        local_map.set_camera(cfg.camera_forward_m, cfg.camera_height_m);
        Ok(Self {
            tracks: TrackTable::new(&cfg)?,
            dynamic: DynamicFreespace::new(&cfg)?,
            intention: IntentionFilter::new(&cfg),
            cfg,
            goal: Goal::default(),
            last_source_ns: None,
            last_pose: None,
            last_user_direction_rad: None,
            user_bearing_w: None,
            passage: None,
            drops: DropMemory::new(cfg_drop_capacity()),
            unseen: UnseenMemory::new(cfg_drop_capacity()),
            local_map,
            planner,
            recovery: Recovery::new(),
            last_yaw_cmd_radps: 0.0,
            stall_since_ns: None,
        })
    }

    /// Forgets everything: no tracks, priors, no last frame (the goal stays).
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.dynamic.reset();
        self.intention.reset(&self.cfg);
        self.last_source_ns = None;
        self.last_pose = None;
        self.last_user_direction_rad = None;
        self.user_bearing_w = None;
        self.passage = None;
        self.drops.clear();
        self.unseen.clear();
        self.local_map.clear();
        self.recovery.reset();
        self.last_yaw_cmd_radps = 0.0;
        self.stall_since_ns = None;
    }

    /// The fused local map.
    pub fn local_map(&self) -> &LocalMap {
        &self.local_map
    }

    /// The fused local map as `map/local` carries it, with the pose of the last update,
    /// into `out`; the caller stamps the header. False (and `out` untouched) before the
    /// first map.
    pub fn local_map_message_into(&self, out: &mut ipc_types::LocalMap) -> bool {
        let Some(pose) = self.last_pose else {
            return false;
        };
        self.local_map.message_cells_into(out);
        (out.pose_x_m, out.pose_y_m, out.pose_yaw_rad) = pose;
        true
    }

    /// The recovery's state.
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }

    /// The world point the planner heads for: beyond the committed passage's centre along
    /// its direction, else beyond the chosen freespace's centre (seen from the chair), in
    /// both cases no farther than the chair's inscribed circle clears what is occupied
    /// there; else the goal point, else 4 m along the goal direction. After the planner's
    /// distances.
    fn planner_target(
        &self,
        pose: (f64, f64, f64),
        chosen: Option<&TrackEstimate>,
        passage: Option<Passage>,
        goal_dir_rad: f32,
    ) -> (f64, f64) {
        let beyond = f64::from(self.cfg.target_beyond_m);
        if let Some(p) = passage {
            return self.planner.reachable_along(p.centre_w, p.dir_w, beyond);
        }
        if let Some(e) = chosen {
            let (cx, cy) = to_world(pose, e.centre_x_m, e.centre_y_m);
            let dir = (cy - pose.1).atan2(cx - pose.0);
            return self.planner.reachable_along((cx, cy), dir, beyond);
        }
        if let Goal::PointInWorld { x_m, y_m } = self.goal {
            if x_m.is_finite() && y_m.is_finite() {
                return (x_m, y_m);
            }
        }
        let (s, c) = (pose.2 + f64::from(goal_dir_rad)).sin_cos();
        (pose.0 + 4.0 * c, pose.1 + 4.0 * s)
    }

    /// The planner's and the recovery's decision for this frame.
    fn plan(
        &mut self,
        now_ns: u64,
        pose: (f64, f64, f64),
        chair: &ChairState,
        target: (f64, f64),
        mover_blocks: bool,
    ) -> Action {
        let (v0, w0) = (chair.applied_speed_mps, chair.applied_yaw_rate_radps);
        let (v0, w0) = (
            if v0.is_finite() { v0 } else { 0.0 },
            if w0.is_finite() { w0 } else { 0.0 },
        );
        self.planner.prepare_wavefront(pose, target);
        let w_prev = self.last_yaw_cmd_radps;
        let mut forward = self.planner.best(pose, v0, w0, w_prev, Motions::Forward);
        let stalled = self
            .stall_since_ns
            .is_some_and(|s| now_ns.saturating_sub(s) as f64 * 1.0e-9 >= STALL_S);
        if let (true, PlanOutcome::Drive(t)) = (stalled, forward) {
            forward = PlanOutcome::NoProgress(t);
        }
        let plans = Plans {
            forward,
            left: self.planner.best(pose, v0, w0, w_prev, Motions::TurnLeft),
            right: self.planner.best(pose, v0, w0, w_prev, Motions::TurnRight),
            reverse: self.planner.best(pose, v0, w0, w_prev, Motions::Reverse),
        };
        tracing::trace!(
            target_x_m = target.0,
            target_y_m = target.1,
            cost_to_go_m = self.planner.cost_to_go_m(pose.0, pose.1),
            clearance_m = self.planner.footprint_clearance_m(pose),
            forward = ?plans.forward,
            left = ?plans.left,
            right = ?plans.right,
            reverse = ?plans.reverse,
            "planner step"
        );
        self.recovery
            .step(now_ns, pose, &plans, mover_blocks, &self.cfg)
    }

    /// The configuration.
    pub fn config(&self) -> &EstimationConfig {
        &self.cfg
    }

    /// Sets the autonomous goal.
    pub fn set_goal(&mut self, goal: Goal) {
        self.goal = goal;
    }

    /// The track table.
    pub fn tracks(&self) -> &TrackTable {
        &self.tracks
    }

    /// The world-frame bearing of the user's last head command, radians, until a freespace
    /// has been passed.
    pub fn user_bearing_w(&self) -> Option<f64> {
        self.user_bearing_w
    }

    /// The track the user's head command points at, seen from a chair with heading
    /// `yaw_rad`: of the tracks ahead on the commanded side (less than 90 deg from the
    /// bearing), the one nearest the bearing. A sideways command (a pure turn, +-90 deg)
    /// thus picks the freespace farthest that way.
    fn track_toward(&self, bearing_w: f64, yaw_rad: f64) -> Option<TrackEstimate> {
        self.tracks
            .estimates()
            .filter(|e| e.centre_x_m > 0.0)
            .map(|e| {
                (
                    e,
                    wrap_angle_rad(f64::from(e.heading_rad) + yaw_rad - bearing_w).abs(),
                )
            })
            .filter(|&(_, off)| off < core::f64::consts::FRAC_PI_2)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(e, _)| *e)
    }

    /// P(u_user).
    pub fn p_user(&self) -> f32 {
        self.intention.p_user() as f32
    }

    /// A stop with `reason`, carrying the current beliefs.
    pub fn stop_output(&self, reason: DriveReason, source_stamp_ns: u64) -> EstimatorOutput {
        EstimatorOutput {
            mode: DriveMode::Stop,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            p_user: self.p_user(),
            p_pass: 0.0,
            reason,
            source_stamp_ns,
            chosen: None,
            dynamic: self.dynamic.estimate(&self.cfg),
            path: PathScan::default(),
            steering_rad: 0.0,
            free_distance_m: 0.0,
            live_tracks: self.tracks.live_count() as u32,
        }
    }

    fn head_input(&self, head: Option<&HeadCommand>, now_ns: u64) -> HeadInput {
        let Some(h) = head else {
            return HeadInput::Lost;
        };
        if h.validate().is_err()
            || h.header.age_ns(now_ns) > self.cfg.staleness_limit_ns()
            || h.quality == HeadQuality::Lost as u32
        {
            return HeadInput::Lost;
        }
        if h.window == HeadWindow::Command as u32 {
            HeadInput::Command {
                forward: h.forward_cmd,
                turn: h.turn_cmd,
            }
        } else {
            HeadInput::Neutral
        }
    }

    /// P(pass) of the direction a head command points to: the best freespace in its sector,
    /// the dynamic freespace for forward commands, and 1 when the corridor that way is free
    /// for `open_direction_m` (or the command is backward, where nothing is seen).
    fn direction_p_pass(&self, map: &DistanceMap, forward: f32, turn: f32) -> f32 {
        if forward < 0.0 && forward.abs() >= turn.abs() {
            return 1.0;
        }
        let dir = turn.atan2(forward.max(0.0));
        let sector = self.cfg.direction_sector_deg.to_radians();
        let mode = self.cfg.decision_mode;
        let mut p = 0.0f32;
        for e in self.tracks.estimates() {
            if (wrap_angle_rad(f64::from(e.heading_rad - dir))).abs() <= f64::from(sector) {
                p = p.max(e.p_pass_for(mode));
            }
        }
        if dir.abs() <= sector {
            p = p.max(self.dynamic.p_pass(&self.cfg));
        }
        let lo = map.polar_start_rad;
        let hi = map.polar_start_rad + ipc_types::POLAR_BINS as f32 * map.polar_bin_rad;
        let look = scan_path(map, dir.clamp(lo, hi), &self.cfg);
        if look.free_distance_m >= self.cfg.open_direction_m {
            p = 1.0;
        }
        p
    }

    /// One frame. See the module documentation for the order of things.
    pub fn step(
        &mut self,
        map: &DistanceMap,
        chair: &ChairState,
        head: Option<&HeadCommand>,
        now_ns: u64,
    ) -> Result<EstimatorOutput, EstimationError> {
        map.validate().map_err(EstimationError::InvalidMap)?;
        chair
            .validate()
            .map_err(EstimationError::InvalidChairState)?;
        let src = map.header.source_stamp_ns;
        if let Some(last) = self.last_source_ns {
            if src <= last {
                return Err(EstimationError::OutOfOrder {
                    source_stamp_ns: src,
                    last_source_stamp_ns: last,
                });
            }
        }
        let limit = self.cfg.staleness_limit_ns();
        if map.header.source_age_ns(now_ns) > limit || chair.header.age_ns(now_ns) > limit {
            return Ok(self.stop_output(DriveReason::StaleInputs, src));
        }
        let cfg = &self.cfg;
        let dt_s = match self.last_source_ns {
            Some(last) => ((src - last) as f64 * 1.0e-9).min(f64::from(cfg.max_frame_interval_s)),
            None => 0.0,
        };
        let pose = (chair.x_m, chair.y_m, chair.yaw_rad);
        let motion = self
            .last_pose
            .map(|p| EgoMotion::from_world_poses(p, pose))
            .unwrap_or_default();
        let count = (map.freespace_count as usize).min(ipc_types::MAX_FREESPACES);
        self.tracks.step(&motion, &map.freespaces[..count], cfg)?;
        let first = self.last_source_ns.is_none();
        self.last_source_ns = Some(src);
        self.last_pose = Some(pose);
        let footprint = footprint_of(&self.cfg);
        self.local_map.update(map, pose, &footprint);
        if first {
            self.local_map
                .assume_free_around(pose, &footprint, self.cfg.start_clearance_m);
        }
        // the scan every decision below reads: this frame's, with the drop-offs and the
        // unknown's boundaries remembered in the blind zone near the chair
        self.drops.observe(map, pose);
        self.unseen.observe(map, pose);
        let mut scan_map = *map;
        self.drops
            .apply(&mut scan_map, pose, self.cfg.drop_memory_range_m);
        self.unseen
            .apply(&mut scan_map, pose, self.cfg.drop_memory_range_m);
        let map = &scan_map;
        let cfg = &self.cfg;

        // user intention
        let head_in = self.head_input(head, now_ns);
        let obs = match head_in {
            HeadInput::Lost => HeadObservation::Lost,
            HeadInput::Neutral => HeadObservation::NoCommand,
            HeadInput::Command { forward, turn } => {
                if forward >= 0.0 || turn.abs() > forward.abs() {
                    let dir = turn.atan2(forward.max(0.0));
                    self.last_user_direction_rad = Some(dir);
                    self.user_bearing_w = Some(chair.yaw_rad + f64::from(dir));
                }
                HeadObservation::Command {
                    direction_p_pass: self.direction_p_pass(map, forward, turn),
                }
            }
        };
        let p_user = self.intention.step(obs, cfg) as f32;
        let user_mode = p_user > cfg.user_threshold;

        // the goal direction, and whether the goal is reached
        let mut goal_reached = false;
        let goal_dir = match self.goal {
            Goal::StraightAhead => 0.0,
            Goal::HeadingInBase { heading_rad } if heading_rad.is_finite() => heading_rad,
            Goal::HeadingInBase { .. } => 0.0,
            Goal::PointInWorld { x_m, y_m } => {
                let (dxw, dyw) = (x_m - chair.x_m, y_m - chair.y_m);
                goal_reached = dxw.hypot(dyw) <= f64::from(cfg.goal_tolerance_m);
                let (s, c) = chair.yaw_rad.sin_cos();
                let (bx, by) = (c * dxw + s * dyw, -s * dxw + c * dyw);
                if bx.is_finite() && by.is_finite() {
                    by.atan2(bx) as f32
                } else {
                    0.0
                }
            }
            Goal::UserDirection => self.last_user_direction_rad.unwrap_or(0.0),
        };

        // the auto target: the user's freespace while it is live, passable and ahead, else
        // the freespace being passed through, else the passable track nearest the goal
        // direction
        let mode = cfg.decision_mode;
        let live = |id: Option<u32>| {
            id.and_then(|id| self.tracks.estimates().find(|e| e.id == id).copied())
        };
        if self
            .passage
            .is_some_and(|p| p.progress_m(pose) > f64::from(cfg.passage_clear_m))
        {
            // through: the next freespace is chosen freely again, and the user's choice,
            // which led here or was not followed, is spent
            self.passage = None;
            self.user_bearing_w = None;
        }
        let user_pick = self
            .user_bearing_w
            .and_then(|b| self.track_toward(b, chair.yaw_rad));
        // the passage's track: its own, or (once that is lost) a new track of the same
        // freespace, whose centre lies within the association gate of the passage's
        let passage_track = self.passage.and_then(|p| {
            live(Some(p.id)).or_else(|| {
                self.tracks
                    .estimates()
                    .find(|e| {
                        let (wx, wy) = to_world(pose, e.centre_x_m, e.centre_y_m);
                        (wx - p.centre_w.0).hypot(wy - p.centre_w.1) <= f64::from(cfg.gate_m)
                    })
                    .copied()
            })
        });
        let usable = |e: &TrackEstimate| e.passes(mode) && e.centre_x_m > 0.0;
        let chosen = if user_mode {
            None
        } else if let Some(u) = user_pick.filter(usable) {
            if u.distance_m <= cfg.commit_distance_m {
                // the user's freespace becomes the committed passage: the choice is
                // consumed (a freespace farther that way seen later does not take over)
                self.user_bearing_w = None;
            }
            Some(u)
        } else if self.passage.is_some() {
            // committed: no other freespace until this one is passed
            passage_track.filter(usable)
        } else {
            self.tracks
                .estimates()
                .filter(|e| usable(e))
                .min_by(|a, b| {
                    let da = wrap_angle_rad(f64::from(a.heading_rad - goal_dir)).abs();
                    let db = wrap_angle_rad(f64::from(b.heading_rad - goal_dir)).abs();
                    da.total_cmp(&db)
                })
                .copied()
        };
        // commit to the chosen freespace once its mouth is near; a passage whose track
        // has retired is still driven through (toward a point beyond its centre)
        if let Some(e) = &chosen {
            let near = e.distance_m <= cfg.commit_distance_m;
            let same = passage_track.is_some_and(|t| t.id == e.id);
            let measured_w = to_world(pose, e.centre_x_m, e.centre_y_m);
            // a measurement of the passage's track farther than the association gate from
            // the committed centre is of something else (the track took another gap's
            // mouth, or a far one, near the mouth where its edges leave the view): it
            // moves neither the centre nor the direction of passage
            let strays = self.passage.is_some_and(|p| {
                same && (measured_w.0 - p.centre_w.0).hypot(measured_w.1 - p.centre_w.1)
                    > f64::from(cfg.gate_m)
            });
            if strays {
                tracing::debug!(
                    track = e.id,
                    x_m = measured_w.0,
                    y_m = measured_w.1,
                    "a measurement of the committed passage's track far from its centre: ignored"
                );
            }
            if (near || same) && !strays {
                let (cx, cyb) = (f64::from(e.centre_x_m), f64::from(e.centre_y_m));
                // the centre follows the track until the mouth's edges leave the view
                let centre_w = match self.passage {
                    Some(p) if same && -p.progress_m(pose) < f64::from(cfg.passage_freeze_m) => {
                        p.centre_w
                    }
                    _ => measured_w,
                };
                // the direction of passage is the approach's, frozen close to the mouth
                // where the bearing to the centre turns unsteady
                let freeze = f64::from(cfg.commit_distance_m) * 0.75;
                let dir_w = match self.passage {
                    Some(p) if same && cx.hypot(cyb) < freeze => p.dir_w,
                    _ => pose.2 + cyb.atan2(cx),
                };
                self.passage = Some(Passage {
                    id: e.id,
                    centre_w,
                    dir_w,
                });
            }
        }
        // steering through the committed passage: toward a point beyond its centre, which
        // lines the chair up with the approach instead of swinging to the centre's bearing
        // at close range
        let through_passage = match (&chosen, self.passage) {
            (None, Some(p)) if !user_mode => Some(p),
            (Some(e), Some(p)) if p.id == e.id => Some(p),
            _ => None,
        };
        let planned = if !user_mode && !goal_reached && cfg.steering == Steering::Planner {
            self.planner.prepare_distances(&self.local_map);
            let target = self.planner_target(pose, chosen.as_ref(), through_passage, goal_dir);
            let mover_blocks = !self.dynamic.estimate(&self.cfg).passing;
            Some(self.plan(now_ns, pose, chair, target, mover_blocks))
        } else {
            self.recovery.reset();
            None
        };
        let cfg = &self.cfg;
        let max_steer = cfg.max_goal_steer_deg.to_radians();
        let theta = if user_mode {
            0.0
        } else if let Some(action) = planned {
            match action {
                Action::Drive(t) => {
                    (0.5 * t.yaw_rate_radps * PLAN_CHORD_S).clamp(-max_steer, max_steer)
                }
                _ => 0.0,
            }
        } else {
            match (&chosen, through_passage) {
                // passed (the base `passage_clear_m` beyond the mouth's centre, so the
                // chair's sides are out of the passage): on toward the goal. Until then
                // straight along the passage: turning while the sides are still between
                // its edges sweeps them into an edge
                (_, Some(p)) if p.progress_m(pose) >= f64::from(cfg.passage_clear_m) => {
                    goal_dir.clamp(-max_steer, max_steer)
                }
                (_, Some(p)) => {
                    let (ax, ay) = p.aim_in_base(pose, f64::from(cfg.passage_aim_m));
                    (ay.atan2(ax) as f32).clamp(-max_steer, max_steer)
                }
                (Some(e), None) => e.centre_y_m.atan2(e.centre_x_m),
                (None, None) => goal_dir.clamp(-max_steer, max_steer),
            }
        };

        // the path, its dynamic freespace and the straight-ahead corridor
        let path = scan_path_via(map, theta, chosen.map(|e| e.distance_m), cfg);
        let ahead = if theta == 0.0 {
            path
        } else {
            scan_path(map, 0.0, cfg)
        };
        let dynamic = self.dynamic.step(
            dt_s,
            f64::from(path.width_m),
            f64::from(path.width_sigma_m),
            cfg,
        )?;
        let cfg = &self.cfg;
        let mut out = EstimatorOutput {
            mode: DriveMode::Stop,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
            p_user,
            p_pass: chosen.map_or(dynamic.p_pass, |e| e.p_pass_for(mode)),
            reason: DriveReason::NoPassableFreespace,
            source_stamp_ns: src,
            chosen,
            dynamic,
            path,
            steering_rad: theta,
            free_distance_m: path.free_distance_m,
            live_tracks: self.tracks.live_count() as u32,
        };

        // the planner's arc on the fused map: its swept corridor (the footprint grown by the
        // corridor margin) replaces the straight-ahead corridor of the steering law. It is
        // checked as far as the plan goes in its horizon plus k_s (the plan turns later,
        // beyond: the arc's own continuation is not the chair's path), so the speed ramp
        // keeps k_s free beyond the planned path
        let arc = match planned {
            Some(Action::Drive(t)) => Some(
                self.planner.free_distance_along(
                    pose,
                    t.speed_mps,
                    t.yaw_rate_radps,
                    cfg.corridor_margin_m,
                    (t.speed_mps.max(0.0) * crate::planner::HORIZON_S + cfg.safe_distance_m)
                        .min(cfg.free_distance_cap_m),
                ),
            ),
            _ => None,
        };
        // (an obstacle seen once on floor seen free reads unknown on the fused map: blocked
        // all the same, from its first frame)
        let (nearest_in_path, nearest_obstacle) = match arc {
            Some(a) => (
                a.distance_m,
                if a.obstacle {
                    a.distance_m
                } else {
                    f32::INFINITY
                },
            ),
            None => (
                path.free_distance_m.min(ahead.free_distance_m),
                path.obstacle_distance_m.min(ahead.obstacle_distance_m),
            ),
        };
        // what is nearer than k_s: an obstacle, or else the unknown (the seen floor ends)
        let too_close = if nearest_obstacle < cfg.safe_distance_m {
            DriveReason::ObstacleTooClose
        } else {
            DriveReason::UnknownAhead
        };
        if user_mode {
            out.reason = DriveReason::UserCommand;
            match head_in {
                HeadInput::Lost => out.reason = DriveReason::HeadLost,
                _ if nearest_in_path < cfg.safe_distance_m => {
                    out.reason = too_close;
                }
                HeadInput::Neutral => out.mode = DriveMode::User,
                HeadInput::Command { forward, turn } => {
                    out.mode = DriveMode::User;
                    let limit = speed_limit_mps(ahead.free_distance_m, cfg.max_user_speed_mps, cfg);
                    out.speed_mps = if forward >= 0.0 {
                        (forward * cfg.max_user_speed_mps).min(limit)
                    } else {
                        forward * cfg.max_reverse_speed_mps
                    };
                    out.yaw_rate_radps = turn * cfg.max_yaw_rate_radps;
                    out.free_distance_m = ahead.free_distance_m;
                }
            }
        } else if goal_reached {
            out.reason = DriveReason::GoalReached;
        } else if let Some(a @ (Action::Turn(_) | Action::Reverse(_))) = planned {
            // the planner checked the whole footprint's sweep against the local map: a turn
            // in place and backing up do not approach what is ahead
            out.mode = DriveMode::Auto;
            out.reason = DriveReason::Recovering;
            (out.speed_mps, out.yaw_rate_radps) = match a {
                Action::Turn(w) => (0.0, w),
                Action::Reverse(v) => (v, 0.0),
                _ => (0.0, 0.0),
            };
        } else if planned == Some(Action::Handover) {
            out.reason = DriveReason::NoWayFound;
        } else if planned == Some(Action::Wait) {
            // a mover blocks the way: wait for it
            out.reason = DriveReason::NoPassableFreespace;
        } else if nearest_in_path < cfg.safe_distance_m {
            out.reason = too_close;
        } else {
            // heading through the chosen freespace: its own edges do not shorten d_f (the
            // mouth distance is from the base origin, d_f from the chair's front)
            let front = cfg.chair_front_m;
            let through = |d: f32| match &chosen {
                Some(e) if d + front >= e.distance_m - cfg.mouth_tolerance_m => {
                    d.max(e.distance_m - front + cfg.gap_depth_m)
                }
                _ => d,
            };
            // the unknown is never the freespace's own edge but at its mouth
            // (`scan_path_via`), and never extended through it
            let mut d_f = match arc {
                Some(a) => a.distance_m,
                None => through(path.obstacle_distance_m).min(path.unknown_distance_m),
            };
            let mut v_max = cfg.max_auto_speed_mps;
            if !dynamic.passing {
                // the law: slow down and stop at k_s where the path narrows below d_s; the
                // planner checks the whole footprint on the fused map, and only slows
                if arc.is_none() {
                    d_f = d_f
                        .min(through(path.safe_obstacle_distance_m))
                        .min(path.safe_unknown_distance_m);
                }
                v_max *= cfg.slow_down_factor;
            }
            let unknown_limits = match arc {
                Some(a) => !a.obstacle,
                None => {
                    d_f >= path.unknown_distance_m
                        || (!dynamic.passing && d_f >= path.safe_unknown_distance_m)
                }
            };
            let (speed, yaw) = match planned {
                Some(Action::Drive(t)) => (
                    t.speed_mps.min(speed_limit_mps(d_f, v_max, cfg)),
                    t.yaw_rate_radps,
                ),
                _ => steer_toward_angle(theta, d_f, v_max, cfg),
            };
            out.free_distance_m = d_f;
            out.reason = if chosen.is_some() || through_passage.is_some() || dynamic.passing {
                DriveReason::Freespace
            } else {
                DriveReason::NoPassableFreespace
            };
            // A committed passage whose freespace is gone (no live, passable track of it)
            // and whose way ends at k_s before the chair has reached its mouth was no
            // passage: a gap that opened beside a crossing person, say, and closed against
            // a wall. Holding on to it would hold the chair there for good (stopped, or
            // creeping ever slower toward k_s), so it is given up and the next frame
            // chooses freely. Never once the front is near the mouth: turning then sweeps
            // the chair's sides into its edges.
            // Past its centre, a passage whose line runs into an obstacle (a wall beyond a
            // deep mouth, at an angle) is passed as soon as its way ends within the margin
            // of k_s: the chair would otherwise creep ever slower along the line and stand
            // there for good, short of `passage_clear_m`. The base is then far enough past
            // the mouth's centre for the chair's rear to be out of it.
            if let Some(p) = through_passage {
                let progress_m = p.progress_m(pose);
                let before_mouth_m = -(f64::from(cfg.chair_front_m) + RELEASE_BEFORE_MOUTH_M);
                let blocked = d_f <= cfg.safe_distance_m + RELEASE_BLOCKED_MARGIN_M;
                if blocked && chosen.is_none() && progress_m < before_mouth_m {
                    tracing::debug!(track = p.id, "committed passage blocked and gone: released");
                    self.passage = None;
                } else if blocked && progress_m >= RELEASE_PAST_CENTRE_M {
                    tracing::debug!(
                        track = p.id,
                        progress_m,
                        "committed passage blocked beyond its mouth: passed"
                    );
                    self.passage = None;
                    self.user_bearing_w = None;
                }
            }
            if unknown_limits && d_f <= cfg.safe_distance_m {
                // at k_s before the unknown: stop (nothing seen there can be waited for)
                out.reason = DriveReason::UnknownAhead;
            } else if !dynamic.passing && d_f <= cfg.safe_distance_m {
                // at k_s: stop and wait until the belief recovers
                out.reason = DriveReason::NoPassableFreespace;
            } else {
                out.mode = DriveMode::Auto;
                out.speed_mps = speed;
                out.yaw_rate_radps = yaw;
            }
        }
        tracing::trace!(
            x_m = pose.0,
            y_m = pose.1,
            yaw_rad = pose.2,
            steering_rad = theta,
            measured = ?map.freespaces[..(map.freespace_count as usize).min(ipc_types::MAX_FREESPACES)]
                .iter()
                .map(|f| (f.centre_x_m, f.centre_y_m, f.width_m))
                .collect::<Vec<_>>(),
            chosen = ?chosen.map(|e| (e.id, e.centre_x_m, e.centre_y_m, e.distance_m)),
            passage = ?self.passage.map(|p| (p.id, p.centre_w, p.dir_w)),
            free_distance_m = out.free_distance_m,
            obstacle_m = path.obstacle_distance_m,
            unknown_m = path.unknown_distance_m,
            ahead_obstacle_m = ahead.obstacle_distance_m,
            ahead_unknown_m = ahead.unknown_distance_m,
            reason = ?out.reason,
            plan = ?planned,
            arc = ?arc,
            recovery = ?self.recovery.phase(),
            "estimator step"
        );
        let out = self.finish(out, now_ns);
        // a forward plan that stands still is a stall (the recovery takes over after
        // STALL_S); any motion, a named recovery or the user ends it
        let standing =
            out.speed_mps.abs() < self.cfg.min_speed_mps && out.yaw_rate_radps.abs() < 0.05;
        let by_plan = matches!(planned, Some(Action::Drive(_)));
        if by_plan && standing {
            self.stall_since_ns.get_or_insert(now_ns);
        } else {
            self.stall_since_ns = None;
        }
        self.last_yaw_cmd_radps = out.yaw_rate_radps;
        Ok(out)
    }

    /// Clamps the output to the limits, zeroes a stop, and checks it against the wire rules.
    fn finish(&self, mut out: EstimatorOutput, now_ns: u64) -> EstimatorOutput {
        let cfg = &self.cfg;
        let clean = |v: f32, lo: f32, hi: f32| if v.is_finite() { v.clamp(lo, hi) } else { 0.0 };
        if out.mode == DriveMode::Stop {
            out.speed_mps = 0.0;
            out.yaw_rate_radps = 0.0;
        }
        let top = if out.mode == DriveMode::User {
            cfg.max_user_speed_mps
        } else {
            cfg.max_auto_speed_mps
        };
        out.speed_mps = clean(out.speed_mps, -cfg.max_reverse_speed_mps, top);
        out.yaw_rate_radps = clean(
            out.yaw_rate_radps,
            -cfg.max_yaw_rate_radps,
            cfg.max_yaw_rate_radps,
        );
        out.p_user = clean(out.p_user, 0.0, 1.0);
        out.p_pass = clean(out.p_pass, 0.0, 1.0);
        if let Err(e) = out.to_drive_command(0, now_ns.max(1)).validate() {
            tracing::warn!(error = %e, "estimator output failed validation, stopping");
            out.mode = DriveMode::Stop;
            out.speed_mps = 0.0;
            out.yaw_rate_radps = 0.0;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{chair_at, open_map};
    use crate::path::tests::{put_gap_wall, put_point, put_unknown};
    use ipc_types::Freespace;
    use proptest::prelude::*;

    const PERIOD_NS: u64 = 66_666_667;

    fn gap(x: f32, y: f32, width: f32, height: f32) -> Freespace {
        Freespace {
            width_m: width,
            height_m: height,
            centre_x_m: x,
            centre_y_m: y,
            heading_rad: y.atan2(x),
            distance_m: x.hypot(y),
            width_sigma_m: 0.02,
            height_sigma_m: 0.02,
        }
    }

    /// The defaults with the per-frame steering law: these tests' maps carry a polar scan
    /// and no grid (the local map reads them as unknown), and they test the law's rules.
    fn law_cfg() -> EstimationConfig {
        EstimationConfig {
            steering: Steering::Law,
            ..EstimationConfig::default()
        }
    }

    /// A wall at `x` with one gap of `width` centred at `y`, its freespace in the message.
    fn gap_map(x: f32, y: f32, width: f32, height: f32) -> DistanceMap {
        let mut m = open_map();
        put_gap_wall(&mut m, x, y - 0.5 * width, y + 0.5 * width);
        m.freespace_count = 1;
        m.freespaces[0] = gap(x, y, width, height);
        m
    }

    fn head(window: HeadWindow, forward: f32, turn: f32, stamp_ns: u64) -> HeadCommand {
        HeadCommand {
            header: Header::new(0, stamp_ns, 0),
            raw_voltage_v: [2.5, 2.5],
            window: window as u32,
            quality: HeadQuality::Good as u32,
            forward_cmd: forward,
            turn_cmd: turn,
            ..HeadCommand::default()
        }
    }

    /// Runs `frames` frames of the same map, the chair still; returns the last output.
    fn run(
        est: &mut Estimator,
        map: &DistanceMap,
        frames: u64,
        first_frame: u64,
        head_of: &dyn Fn(u64) -> Option<HeadCommand>,
    ) -> EstimatorOutput {
        let mut out = None;
        for k in first_frame..first_frame + frames {
            let src = 1_000_000_000 + k * PERIOD_NS;
            let mut m = *map;
            m.header = Header::new(k, src + 30_000_000, src);
            let now = src + 31_000_000;
            let h = head_of(now);
            out = Some(
                est.step(
                    &m,
                    &chair_at(0.0, 0.0, 0.0, now - 1_000_000),
                    h.as_ref(),
                    now,
                )
                .unwrap(),
            );
        }
        out.unwrap()
    }

    fn estimator() -> Estimator {
        Estimator::new(law_cfg()).unwrap()
    }

    fn neutral(now: u64) -> Option<HeadCommand> {
        Some(head(HeadWindow::Neutral, 0.0, 0.0, now))
    }

    #[test]
    fn drives_through_a_passable_gap_and_steers_to_its_centre() {
        let mut est = estimator();
        let out = run(&mut est, &gap_map(2.5, 0.3, 1.0, f32::MAX), 10, 0, &neutral);
        assert_eq!(out.mode, DriveMode::Auto, "{out:?}");
        assert_eq!(out.reason, DriveReason::Freespace);
        assert!(out.speed_mps > 0.3 && out.speed_mps <= 0.6, "{out:?}");
        let theta = 0.3f32.atan2(2.5);
        assert!((out.steering_rad - theta).abs() < 0.01);
        assert!((out.yaw_rate_radps - 1.5 * theta).abs() < 0.02);
        assert!(out.chosen.is_some_and(|e| e.histogram_pass));
        assert!(out.p_pass > 0.9);
        let cmd = out.to_drive_command(1, 2);
        assert!(cmd.validate().is_ok());
        // the command carries the chosen track's filtered width and where it is
        assert!((cmd.chosen_width_m - 1.0).abs() < 0.05, "{cmd:?}");
        assert!(cmd.chosen_height_m > 1.35, "{cmd:?}");
        assert!((cmd.chosen_centre_y_m - 0.3).abs() < 0.05, "{cmd:?}");
        assert!(cmd.chosen_centre_x_m > 2.0, "{cmd:?}");
    }

    #[test]
    fn a_narrow_gap_slows_the_chair_and_it_waits_at_the_safe_distance() {
        let mut est = estimator();
        let far = run(
            &mut est,
            &gap_map(2.0, 0.0, 0.76, f32::MAX),
            10,
            0,
            &neutral,
        );
        assert!(far.chosen.is_none());
        assert!(!far.dynamic.passing);
        assert_eq!(far.reason, DriveReason::NoPassableFreespace);
        // slowed: half speed at most, and limited by the narrowing 2 m ahead
        assert!(far.speed_mps <= 0.3 + 1e-6, "{far:?}");
        let mut est = estimator();
        let near = run(
            &mut est,
            &gap_map(0.5, 0.0, 0.76, f32::MAX),
            10,
            0,
            &neutral,
        );
        assert_eq!(near.mode, DriveMode::Stop, "{near:?}");
        assert_eq!(near.reason, DriveReason::NoPassableFreespace);
        assert_eq!(near.speed_mps, 0.0);
    }

    /// A frame with nothing seen where the view begins: zero free distance, a stop with
    /// its own reason, in every mode.
    #[test]
    fn nothing_seen_ahead_stops_with_unknown_ahead_in_every_mode() {
        let mut m = open_map();
        put_unknown(&mut m, 0.0, 0.6, 0.0);
        let mut est = estimator();
        let out = run(&mut est, &m, 5, 0, &neutral);
        assert_eq!(out.mode, DriveMode::Stop, "{out:?}");
        assert_eq!(out.reason, DriveReason::UnknownAhead);
        assert_eq!(out.path.free_distance_m, 0.0);
        let mut est = estimator();
        let forward = |now| Some(head(HeadWindow::Command, 1.0, 0.0, now));
        let out = run(&mut est, &m, 5, 0, &forward);
        assert!(out.p_user > 0.8);
        assert_eq!(out.mode, DriveMode::Stop);
        assert_eq!(out.reason, DriveReason::UnknownAhead);
    }

    /// The unknown 2 m ahead (a plain wall): the chair slows for it like for an obstacle
    /// and, at k_s, stops with reason `unknown_ahead`.
    #[test]
    fn the_chair_slows_for_the_unknown_and_stops_at_the_safe_distance() {
        let mut far = open_map();
        put_unknown(&mut far, 0.0, 0.6, 2.0);
        let out = run(&mut estimator(), &far, 5, 0, &neutral);
        assert_eq!(out.mode, DriveMode::Auto, "{out:?}");
        // d_f = 2.0 - 0.85 (the front) = 1.15 m (1.12 where the corridor's edge meets it);
        // across the path the unknown closes the dynamic freespace too, so at most
        // (1.15 - 0.5) / 1.5 of the slowed speed
        assert!((out.free_distance_m - 1.12).abs() < 0.03, "{out:?}");
        assert!(!out.dynamic.passing);
        let slowed = 0.6 * law_cfg().slow_down_factor;
        assert!(
            out.speed_mps > 0.0 && out.speed_mps <= slowed * 0.65 / 1.5 + 1e-3,
            "{out:?}"
        );
        let mut near = open_map();
        put_unknown(&mut near, 0.0, 0.6, 1.3);
        let out = run(&mut estimator(), &near, 5, 0, &neutral);
        assert_eq!(out.mode, DriveMode::Stop, "{out:?}");
        assert_eq!(out.reason, DriveReason::UnknownAhead);
    }

    #[test]
    fn an_obstacle_nearer_than_the_safe_distance_stops_in_every_mode() {
        let mut m = open_map();
        put_point(&mut m, 0.4, 0.05);
        let mut est = estimator();
        let out = run(&mut est, &m, 5, 0, &neutral);
        assert_eq!(out.mode, DriveMode::Stop);
        assert_eq!(out.reason, DriveReason::ObstacleTooClose);
        // the user cannot drive into it either
        let mut est = estimator();
        let forward = |now| Some(head(HeadWindow::Command, 1.0, 0.0, now));
        let out = run(&mut est, &m, 5, 0, &forward);
        assert!(out.p_user > 0.8);
        assert_eq!(out.mode, DriveMode::Stop);
        assert_eq!(out.reason, DriveReason::ObstacleTooClose);
    }

    #[test]
    fn speed_is_limited_by_the_free_distance_in_user_mode() {
        let mut m = open_map();
        // 2.10 m from the base: 1.25 m from the chair's front
        put_point(&mut m, 2.10, 0.0);
        let mut est = estimator();
        let forward = |now| Some(head(HeadWindow::Command, 1.0, 0.2, now));
        let out = run(&mut est, &m, 5, 0, &forward);
        assert_eq!(out.mode, DriveMode::User);
        assert_eq!(out.reason, DriveReason::UserCommand);
        // (1.25 - 0.5) / 1.5 of 1.0 m/s
        assert!((out.speed_mps - 0.5).abs() < 0.02, "{out:?}");
        assert!((out.yaw_rate_radps - 0.16).abs() < 1e-5);
    }

    #[test]
    fn head_lost_in_user_mode_stops_and_stays_stopped() {
        let mut est = estimator();
        let m = open_map();
        let forward = |now| Some(head(HeadWindow::Command, 0.5, 0.0, now));
        let out = run(&mut est, &m, 5, 0, &forward);
        assert_eq!(out.mode, DriveMode::User);
        for (i, lost) in [
            &(|_| None) as &dyn Fn(u64) -> Option<HeadCommand>,
            &|now| {
                let mut h = head(HeadWindow::Command, 0.5, 0.0, now);
                h.quality = HeadQuality::Lost as u32;
                Some(h)
            },
            // stale head message
            &|now: u64| Some(head(HeadWindow::Command, 0.5, 0.0, now - 400_000_000)),
            // invalid head message
            &|now| Some(head(HeadWindow::Command, f32::NAN, 0.0, now)),
        ]
        .into_iter()
        .enumerate()
        {
            let out = run(&mut est, &m, 30, 5 + 30 * i as u64, lost);
            assert_eq!(out.mode, DriveMode::Stop, "{out:?}");
            assert_eq!(out.reason, DriveReason::HeadLost);
        }
        // the head comes back neutral: the filter hands back to auto
        let out = run(&mut est, &m, 5, 125, &neutral);
        assert_eq!(out.mode, DriveMode::Auto, "{out:?}");
    }

    #[test]
    fn stale_inputs_never_drive_and_change_nothing() {
        let mut est = estimator();
        let m = gap_map(2.5, 0.0, 1.0, f32::MAX);
        run(&mut est, &m, 5, 0, &neutral);
        let tracks_before: Vec<TrackEstimate> = est.tracks().estimates().copied().collect();
        let src = 1_000_000_000 + 5 * PERIOD_NS;
        let mut mm = m;
        mm.header = Header::new(5, src + 30_000_000, src);
        // the frame is 300 ms old
        let now = src + 300_000_000;
        let out = est
            .step(&mm, &chair_at(0.0, 0.0, 0.0, now), None, now)
            .unwrap();
        assert_eq!(
            (out.mode, out.reason),
            (DriveMode::Stop, DriveReason::StaleInputs)
        );
        // the chair state is 300 ms old
        let now = src + 31_000_000;
        let out = est
            .step(&mm, &chair_at(0.0, 0.0, 0.0, now - 300_000_000), None, now)
            .unwrap();
        assert_eq!(
            (out.mode, out.reason),
            (DriveMode::Stop, DriveReason::StaleInputs)
        );
        let tracks_after: Vec<TrackEstimate> = est.tracks().estimates().copied().collect();
        assert_eq!(tracks_before, tracks_after);
        // a map with no source frame is stale too
        let mut none = mm;
        none.header = Header::new(5, now, 0);
        let mut fresh = estimator();
        let out = fresh
            .step(&none, &chair_at(0.0, 0.0, 0.0, now), None, now)
            .unwrap();
        assert_eq!(out.reason, DriveReason::StaleInputs);
    }

    #[test]
    fn bad_and_out_of_order_maps_are_errors() {
        let mut est = estimator();
        let m = gap_map(2.5, 0.0, 1.0, f32::MAX);
        run(&mut est, &m, 2, 0, &neutral);
        let src = 1_000_000_000 + PERIOD_NS;
        let mut again = m;
        again.header = Header::new(1, src + 30_000_000, src);
        let now = src + 31_000_000;
        let chair = chair_at(0.0, 0.0, 0.0, now);
        assert!(matches!(
            est.step(&again, &chair, None, now),
            Err(EstimationError::OutOfOrder { .. })
        ));
        let mut bad = m;
        bad.header = Header::new(9, now + PERIOD_NS, now);
        bad.freespaces[0].width_m = f32::NAN;
        assert!(matches!(
            est.step(&bad, &chair, None, now + PERIOD_NS),
            Err(EstimationError::InvalidMap(_))
        ));
        let mut bad_chair = chair;
        bad_chair.x_m = f64::INFINITY;
        let mut ok = m;
        ok.header = Header::new(9, now + PERIOD_NS, now);
        assert!(matches!(
            est.step(&ok, &bad_chair, None, now + PERIOD_NS),
            Err(EstimationError::InvalidChairState(_))
        ));
        let bad_cfg = EstimationConfig {
            pass_threshold: 2.0,
            ..law_cfg()
        };
        assert!(matches!(
            Estimator::new(bad_cfg),
            Err(EstimationError::Config(_))
        ));
    }

    #[test]
    fn the_goal_picks_the_freespace_and_a_reached_goal_stops() {
        let mut m = open_map();
        put_gap_wall(&mut m, 2.5, -1.5, -0.5);
        m.freespace_count = 2;
        m.freespaces[0] = gap(2.5, -1.0, 1.0, f32::MAX);
        m.freespaces[1] = gap(2.5, 1.0, 1.0, f32::MAX);
        for (goal, side) in [
            (Goal::HeadingInBase { heading_rad: 0.6 }, 1.0f32),
            (Goal::HeadingInBase { heading_rad: -0.6 }, -1.0),
            (Goal::PointInWorld { x_m: 5.0, y_m: 3.0 }, 1.0),
        ] {
            let mut est = estimator();
            est.set_goal(goal);
            let out = run(&mut est, &m, 8, 0, &neutral);
            let chosen = out.chosen.unwrap();
            assert_eq!(chosen.centre_y_m.signum(), side, "{goal:?}: {out:?}");
            assert_eq!(out.yaw_rate_radps.signum(), side);
        }
        let mut est = estimator();
        est.set_goal(Goal::PointInWorld { x_m: 0.1, y_m: 0.1 });
        let out = run(&mut est, &m, 3, 0, &neutral);
        assert_eq!(
            (out.mode, out.reason),
            (DriveMode::Stop, DriveReason::GoalReached)
        );
    }

    #[test]
    fn the_user_direction_goal_follows_the_last_head_command() {
        let mut m = open_map();
        m.freespace_count = 2;
        m.freespaces[0] = gap(2.5, -1.0, 1.0, f32::MAX);
        m.freespaces[1] = gap(2.5, 1.0, 1.0, f32::MAX);
        let mut est = estimator();
        est.set_goal(Goal::UserDirection);
        // one short right twitch: not enough for user mode, but it sets the direction
        run(&mut est, &m, 1, 0, &|now| {
            Some(head(HeadWindow::Command, 0.0, -0.5, now))
        });
        let out = run(&mut est, &m, 10, 1, &neutral);
        assert_eq!(out.mode, DriveMode::Auto);
        assert!(out.chosen.unwrap().centre_y_m < 0.0, "{out:?}");
    }

    #[test]
    fn a_head_turn_picks_the_freespace_that_way_and_auto_keeps_it() {
        // two passable gaps; the goal lies nearest the left one
        let mut m = open_map();
        for (right, left) in [(-2.0, -1.4), (-0.4, 0.2), (1.2, 2.0)] {
            crate::path::tests::put_wall(&mut m, 3.0, right, left);
        }
        m.freespace_count = 2;
        m.freespaces[0] = gap(3.0, 0.7, 1.0, f32::MAX);
        m.freespaces[1] = gap(3.0, -0.9, 1.0, f32::MAX);
        let mut est = estimator();
        est.set_goal(Goal::PointInWorld { x_m: 6.5, y_m: 0.3 });
        let out = run(&mut est, &m, 10, 0, &neutral);
        assert!(out.chosen.unwrap().centre_y_m > 0.0, "{out:?}");
        assert_eq!(est.user_bearing_w(), None);
        // the user turns the head right: user mode, turning right in place
        let right = |now| Some(head(HeadWindow::Command, 0.0, -0.5, now));
        let out = run(&mut est, &m, 6, 10, &right);
        assert_eq!(out.mode, DriveMode::User, "{out:?}");
        assert!(out.yaw_rate_radps < 0.0);
        let bearing = est.user_bearing_w().unwrap();
        assert!(
            (bearing + core::f64::consts::FRAC_PI_2).abs() < 1e-6,
            "{bearing}"
        );
        // head upright again: back to auto, through the user's gap, not the goal's
        let out = run(&mut est, &m, 10, 16, &neutral);
        assert_eq!(out.mode, DriveMode::Auto, "{out:?}");
        assert!(out.chosen.unwrap().centre_y_m < 0.0, "{out:?}");
        assert!(out.yaw_rate_radps < 0.0 && out.speed_mps > 0.0, "{out:?}");
        // a left turn picks the left gap back
        let left = |now| Some(head(HeadWindow::Command, 0.0, 0.5, now));
        run(&mut est, &m, 3, 26, &left);
        let out = run(&mut est, &m, 10, 29, &neutral);
        assert!(out.chosen.unwrap().centre_y_m > 0.0, "{out:?}");
        // a choice made before any freespace is seen counts once one appears that way
        let mut early = estimator();
        early.set_goal(Goal::PointInWorld { x_m: 6.5, y_m: 0.3 });
        run(&mut early, &open_map(), 5, 0, &neutral);
        run(&mut early, &open_map(), 3, 5, &right);
        let out = run(&mut early, &m, 10, 8, &neutral);
        assert!(out.chosen.unwrap().centre_y_m < 0.0, "{out:?}");
        // with no freespace on the commanded side the goal decides
        let only_left = gap_map(3.0, 0.7, 1.0, f32::MAX);
        let mut est = estimator();
        run(&mut est, &only_left, 5, 0, &neutral);
        run(&mut est, &only_left, 3, 5, &right);
        let out = run(&mut est, &only_left, 10, 8, &neutral);
        assert!(out.chosen.unwrap().centre_y_m > 0.0, "{out:?}");
    }

    /// Drives the estimator's own commands with a unicycle for `frames` frames from `pose`;
    /// `map_at` gives the map seen from a pose. Returns the last output and the final pose.
    fn drive(
        est: &mut Estimator,
        mut pose: (f64, f64, f64),
        first_frame: u64,
        frames: u64,
        map_at: &dyn Fn((f64, f64, f64)) -> DistanceMap,
    ) -> (EstimatorOutput, (f64, f64, f64)) {
        let dt = PERIOD_NS as f64 * 1e-9;
        let mut out = None;
        for k in first_frame..first_frame + frames {
            let src = 1_000_000_000 + k * PERIOD_NS;
            let mut m = map_at(pose);
            m.header = Header::new(k, src + 30_000_000, src);
            let now = src + 31_000_000;
            let o = est
                .step(
                    &m,
                    &chair_at(pose.0, pose.1, pose.2, now - 1_000_000),
                    None,
                    now,
                )
                .unwrap();
            pose.2 += f64::from(o.yaw_rate_radps) * dt;
            pose.0 += f64::from(o.speed_mps) * dt * pose.2.cos();
            pose.1 += f64::from(o.speed_mps) * dt * pose.2.sin();
            out = Some(o);
        }
        (out.unwrap(), pose)
    }

    /// World point `(wx, wy)` in the base frame of the chair at `p`.
    fn to_base_at(p: (f64, f64, f64), wx: f64, wy: f64) -> (f32, f32) {
        let (s, c) = p.2.sin_cos();
        let (dx, dy) = (wx - p.0, wy - p.1);
        ((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32)
    }

    /// The scan points of a wall along world y from -2 to 2 m at world x `x_w`, seen from
    /// the chair at `p`; with `gap_y`, a 1.0 m gap in it centred there.
    fn put_world_wall(m: &mut DistanceMap, p: (f64, f64, f64), x_w: f64, gap_y: Option<f64>) {
        for k in 0..=400 {
            let wy = -2.0 + f64::from(k) * 0.01;
            if gap_y.is_none_or(|gy| (wy - gy).abs() > 0.5) {
                let (x, y) = to_base_at(p, x_w, wy);
                put_point(m, x, y);
            }
        }
    }

    /// Drives 150 frames (10 s) from the origin toward a goal far to the right behind the
    /// wall line x = `centre.0`: the y where the base crosses that line, and how far the
    /// committed passage's centre ever was from `centre`.
    fn cross_wall_line(
        est: &mut Estimator,
        centre: (f64, f64),
        map_at: &dyn Fn((f64, f64, f64)) -> DistanceMap,
    ) -> (Option<f64>, f64) {
        est.set_goal(Goal::PointInWorld {
            x_m: 6.0,
            y_m: -2.0,
        });
        let mut pose = (0.0, 0.0, 0.0);
        let mut crossed_at = None;
        let mut centre_error = 0.0f64;
        for k in 0..150 {
            let before = pose.0;
            pose = drive(est, pose, k, 1, map_at).1;
            if before < centre.0 && pose.0 >= centre.0 {
                crossed_at = Some(pose.1);
            }
            if let Some(p) = est.passage {
                let e = (p.centre_w.0 - centre.0).hypot(p.centre_w.1 - centre.1);
                centre_error = centre_error.max(e);
            }
        }
        (crossed_at, centre_error)
    }

    #[test]
    fn a_committed_freespace_is_driven_through_after_its_track_is_lost() {
        // a 1.0 m gap centred at world (3.0, 0.6) in a wall along y; the goal lies far to
        // the right behind the wall. The camera sees the gap only while its mouth is more
        // than 1.2 m ahead: nearer, the map has no freespace and no points (nothing seen).
        let (gx, gy) = (3.0f64, 0.6f64);
        let map_at = |p: (f64, f64, f64)| {
            let mut m = open_map();
            let to_base = |wx: f64, wy: f64| to_base_at(p, wx, wy);
            let (bx, by) = to_base(gx, gy);
            if bx > 1.2 {
                put_world_wall(&mut m, p, gx, Some(gy));
                m.freespace_count = 1;
                m.freespaces[0] = gap(bx, by, 1.0, f32::MAX);
            }
            m
        };
        // the y where the base crosses the wall line
        let crossing = |est: &mut Estimator| cross_wall_line(est, (gx, gy), &map_at).0;
        // through the gap (its edges at y = 0.1 and 1.1: the 0.64 m chair's centre must
        // stay within 0.18 m of the gap's), not cut toward the goal
        let committed = crossing(&mut estimator());
        assert!(
            committed.is_some_and(|y| (y - gy).abs() < 0.15),
            "{committed:?}"
        );
        // without the commitment the chair turns to the goal once the track is lost and
        // crosses the wall line outside the gap
        let mut loose = Estimator::new(EstimationConfig {
            commit_distance_m: 0.1,
            ..law_cfg()
        })
        .unwrap();
        let loose = crossing(&mut loose);
        assert!(loose.is_none_or(|y| (y - gy).abs() > 0.18), "{loose:?}");
    }

    #[test]
    fn the_committed_centre_is_kept_once_the_mouths_edges_leave_the_view() {
        // a 1.0 m gap centred at world (3.0, 0.6); the goal far to the right behind the
        // wall. Nearer than 1.3 m the mapper's measurement of it slides 0.3 m deeper and
        // 0.25 m toward the goal side (as the real track does once the mouth's edges are
        // out of view) until the mouth is 0.8 m ahead, then it is gone
        let (gx, gy) = (3.0f64, 0.6f64);
        let map_at = |p: (f64, f64, f64)| {
            let mut m = open_map();
            let to_base = |wx: f64, wy: f64| to_base_at(p, wx, wy);
            let (bx, _) = to_base(gx, gy);
            if bx > 0.8 {
                let (cx, cy) = if bx > 1.3 {
                    (gx, gy)
                } else {
                    (gx + 0.3, gy - 0.25)
                };
                let (bx, by) = to_base(cx, cy);
                m.freespace_count = 1;
                m.freespaces[0] = gap(bx, by, 1.0, f32::MAX);
            }
            m
        };
        let crossing = |est: &mut Estimator| cross_wall_line(est, (gx, gy), &map_at);
        let (kept, kept_error) = crossing(&mut estimator());
        assert!(kept_error < 0.05, "{kept_error}");
        assert!(kept.is_some_and(|y| (y - gy).abs() < 0.15), "{kept:?}");
        // following the sliding measurement to the end moves the centre and pulls the
        // chair toward the edge
        let mut following = Estimator::new(EstimationConfig {
            passage_freeze_m: 0.0,
            ..law_cfg()
        })
        .unwrap();
        let (followed, followed_error) = crossing(&mut following);
        assert!(followed_error > 0.3, "{followed_error}");
        assert!(
            followed.is_some_and(|y| (y - gy).abs() > (kept.unwrap_or(gy) - gy).abs() + 0.05),
            "{followed:?} against {kept:?}"
        );
    }

    #[test]
    fn measurements_far_from_the_committed_centre_move_nothing() {
        // a 1.0 m gap centred at world (3.0, 0.6); the goal far to the right behind the
        // wall. After the committed centre is kept (1.4 m before it), the track's
        // measurement creeps, each step within the track's own gate, as the real-time
        // loop's did near the mouth: 0.3 m deeper from 1.35 m, then 0.3 m deeper still and
        // 0.35 m to the left from 1.2 m (0.69 m from the centre: another gap taken for
        // this one); gone from 0.9 m
        let (gx, gy) = (3.0f64, 0.6f64);
        let map_at = |p: (f64, f64, f64)| {
            let mut m = open_map();
            let to_base = |wx: f64, wy: f64| to_base_at(p, wx, wy);
            let (bx, _) = to_base(gx, gy);
            let offset = match bx {
                b if b > 1.35 => Some((0.0, 0.0)),
                b if b > 1.2 => Some((0.3, 0.0)),
                b if b > 0.9 => Some((0.6, 0.35)),
                _ => None,
            };
            if let Some((ox, oy)) = offset {
                let (bx, by) = to_base(gx + ox, gy + oy);
                m.freespace_count = 1;
                m.freespaces[0] = gap(bx, by, 1.0, f32::MAX);
            }
            m
        };
        // the passage when the last step starts, and the last one before it was passed
        let run = |est: &mut Estimator| {
            est.set_goal(Goal::PointInWorld {
                x_m: 6.0,
                y_m: -2.0,
            });
            let mut pose = (0.0, 0.0, 0.0);
            let (mut before_step, mut last) = (None, None);
            for k in 0..150 {
                pose = drive(est, pose, k, 1, &map_at).1;
                if before_step.is_none() && to_base_at(pose, gx, gy).0 <= 1.2 {
                    before_step = Some(last);
                }
                last = est.passage.or(last);
            }
            (before_step.flatten(), last)
        };
        let (before, end) = run(&mut estimator());
        let (before, end) = (before.expect("committed by then"), end.expect("a passage"));
        assert_eq!(before.centre_w, end.centre_w);
        assert!(
            (end.dir_w - before.dir_w).abs() < 0.5f64.to_radians(),
            "{before:?} -> {end:?}"
        );
        // taking every measurement of the track (a gate wider than the creep) turns the
        // direction of passage toward the other gap
        let mut credulous = Estimator::new(EstimationConfig {
            gate_m: 5.0,
            ..law_cfg()
        })
        .unwrap();
        let (before, end) = run(&mut credulous);
        let (before, end) = (before.unwrap(), end.unwrap());
        assert!(
            (end.dir_w - before.dir_w).abs() > 3f64.to_radians(),
            "{before:?} -> {end:?}"
        );
    }

    #[test]
    fn a_passage_whose_line_runs_into_a_wall_is_passed_not_stood_in() {
        // a 1.0 m gap centred at world (3.0, 0.6) in a wall along y, a second wall 2 m
        // beyond it across the way, the goal to the right between the two. The line of
        // passage (the approach's bearing, about 11 deg left) meets the far wall before
        // the base is passage_clear_m past the mouth: holding it, the chair would creep
        // toward k_s and stand there
        let (gx, gy) = (3.0f64, 0.6f64);
        let map_at = |p: (f64, f64, f64)| {
            let mut m = open_map();
            put_world_wall(&mut m, p, gx, Some(gy));
            put_world_wall(&mut m, p, 5.0, None);
            let (bx, by) = to_base_at(p, gx, gy);
            if bx > 1.2 {
                m.freespace_count = 1;
                m.freespaces[0] = gap(bx, by, 1.0, f32::MAX);
            }
            m
        };
        let mut est = estimator();
        est.set_goal(Goal::PointInWorld {
            x_m: 4.0,
            y_m: -1.5,
        });
        let mut pose = (0.0, 0.0, 0.0);
        let mut through = false;
        for k in 0..300 {
            pose = drive(&mut est, pose, k, 1, &map_at).1;
            through |= pose.0 > gx + 0.3;
        }
        assert!(through, "never through the gap: {pose:?}");
        // on toward the goal, not standing before the far wall on the passage's line
        assert!(pose.1 < 0.0, "{pose:?}");
        assert!(est.passage.is_none());
    }

    #[test]
    fn a_committed_passage_that_closes_before_the_mouth_is_given_up() {
        // the goal straight ahead down an open floor; to the right front a 1.0 m freespace
        // centred at world (3.0, -1.8), the only one seen (while its mouth is more than
        // 1.2 m ahead), so the chair steers to it and commits; its edges are not mapped
        let (gx, gy) = (3.0f64, -1.8f64);
        let scene = |closed: bool| {
            move |p: (f64, f64, f64)| {
                let mut m = open_map();
                let (s, c) = p.2.sin_cos();
                let to_base = |wx: f64, wy: f64| {
                    let (dx, dy) = (wx - p.0, wy - p.1);
                    ((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32)
                };
                if closed {
                    // a person steps into it: a wall across its mouth, and no freespace
                    for k in 0..=100 {
                        let (x, y) = to_base(gx, gy - 0.5 + f64::from(k) * 0.01);
                        put_point(&mut m, x, y);
                    }
                } else {
                    let (bx, by) = to_base(gx, gy);
                    if bx > 1.2 {
                        m.freespace_count = 1;
                        m.freespaces[0] = gap(bx, by, 1.0, f32::MAX);
                    }
                }
                m
            }
        };
        let mut est = estimator();
        est.set_goal(Goal::PointInWorld { x_m: 8.0, y_m: 0.0 });
        let mut pose = (0.0, 0.0, 0.0);
        let mut k = 0;
        while est.passage.is_none() && k < 60 {
            pose = drive(&mut est, pose, k, 1, &scene(false)).1;
            k += 1;
        }
        assert!(est.passage.is_some(), "never committed ({pose:?})");
        // it closes before the chair is there: the chair gives the passage up and steers
        // for the goal again (left), instead of holding on to the closed gap for good. Where
        // it gets to from there is the obstacle rules' business: here the closed gap ends
        // up ahead within k_s while it turns, so it stops (`ObstacleTooClose`)
        let mut min_wall_distance = f64::INFINITY;
        let mut released_steering = None;
        for k in k..k + 100 {
            let was_released = est.passage.is_none();
            let (out, next) = drive(&mut est, pose, k, 1, &scene(true));
            pose = next;
            if was_released && released_steering.is_none() {
                released_steering = Some(out.steering_rad);
            }
            let front = (pose.0 + 0.85 * pose.2.cos(), pose.1 + 0.85 * pose.2.sin());
            let wall_y = front.1.clamp(gy - 0.5, gy + 0.5);
            min_wall_distance = min_wall_distance.min((front.0 - gx).hypot(front.1 - wall_y));
        }
        assert!(est.passage.is_none());
        assert!(
            released_steering.is_some_and(|t| t > 0.1),
            "{released_steering:?}"
        );
        assert!(min_wall_distance > 0.5, "{min_wall_distance}");
    }

    #[test]
    fn a_command_toward_a_wall_is_slower_to_hand_over() {
        let mut wall = open_map();
        crate::path::tests::put_wall(&mut wall, 0.9, -2.0, 2.0);
        let open = open_map();
        let forward = |now| Some(head(HeadWindow::Command, 0.5, 0.0, now));
        let mut a = estimator();
        let mut b = estimator();
        run(&mut a, &open, 20, 0, &neutral);
        run(&mut b, &wall, 20, 0, &neutral);
        let pa = run(&mut a, &open, 2, 20, &forward).p_user;
        let pb = run(&mut b, &wall, 2, 20, &forward).p_user;
        assert!(pa > 0.8, "{pa}");
        assert!(pb < pa && pb < 0.8, "{pb}");
    }

    #[test]
    fn ego_motion_keeps_one_track_over_an_approach() {
        let mut est = estimator();
        let mut x = 3.0f32;
        for k in 0..40u64 {
            let src = 1_000_000_000 + k * PERIOD_NS;
            let mut m = gap_map(x, 0.4, 0.9, 2.0);
            m.header = Header::new(k, src + 30_000_000, src);
            let now = src + 31_000_000;
            let chair = chair_at(f64::from(3.0 - x), 0.0, 0.0, now - 1_000_000);
            est.step(&m, &chair, None, now).unwrap();
            x -= 0.05;
        }
        assert_eq!(est.tracks().live_count(), 1);
        assert_eq!(est.tracks().estimates().next().unwrap().hits, 40);
    }

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::MAX),
            Just(0.0f32),
            -3.0f32..6.0,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn every_output_is_a_valid_command_and_stale_never_drives(
            frames in proptest::collection::vec(
                (
                    proptest::collection::vec((any_f32(), any_f32(), any_f32(), any_f32()), 0..4),
                    proptest::collection::vec((0usize..POLAR_BINS_FOR_TEST, any_f32()), 0..20),
                    0u64..400_000_000,
                    0u32..3,
                    any_f32(),
                    any_f32(),
                ),
                1..20,
            )
        ) {
            let mut est = estimator();
            for (k, (fs, scan, age_ns, window, fwd, turn)) in frames.into_iter().enumerate() {
                let src = 1_000_000_000 + k as u64 * PERIOD_NS;
                let mut m = open_map();
                m.header = Header::new(k as u64, src + 1, src);
                for (i, r) in scan {
                    m.polar_range_m[i] = r;
                }
                m.freespace_count = fs.len() as u32;
                for (slot, (w, h, x, y)) in fs.into_iter().enumerate() {
                    m.freespaces[slot] = Freespace {
                        width_m: w, height_m: h, centre_x_m: x, centre_y_m: y,
                        heading_rad: 0.0, distance_m: x.abs(), width_sigma_m: 0.02, height_sigma_m: 0.02,
                    };
                }
                let now = src + age_ns;
                let mut hc = head(HeadWindow::Neutral, fwd, turn, now);
                hc.window = window;
                let chair = chair_at(0.0, 0.0, 0.0, now);
                match est.step(&m, &chair, Some(&hc), now) {
                    Ok(out) => {
                        prop_assert!(out.to_drive_command(k as u64, now.max(1)).validate().is_ok(), "{out:?}");
                        if out.mode == DriveMode::Stop {
                            prop_assert_eq!(out.speed_mps, 0.0);
                            prop_assert_eq!(out.yaw_rate_radps, 0.0);
                        }
                        if age_ns > 250_000_000 {
                            prop_assert_eq!(out.mode, DriveMode::Stop);
                            prop_assert_eq!(out.reason, DriveReason::StaleInputs);
                        }
                        prop_assert!(out.speed_mps <= 1.0 && out.speed_mps >= -0.3);
                        prop_assert!(out.yaw_rate_radps.abs() <= 0.8);
                    }
                    Err(EstimationError::InvalidMap(_)) => {}
                    Err(e) => prop_assert!(false, "unexpected error {e}"),
                }
            }
        }
    }

    const POLAR_BINS_FOR_TEST: usize = ipc_types::POLAR_BINS;
}
