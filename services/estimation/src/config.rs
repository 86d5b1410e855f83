//! [`EstimationConfig`]: every number of the estimation stage, with the defaults of
//! `algorithms.md` sections 0, 5, 6, 8 and 9.

use serde::{Deserialize, Serialize};

/// Errors of loading a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The text is not valid TOML for [`EstimationConfig`] (or has unknown keys).
    #[error("{origin}: {message}")]
    Parse {
        /// where the text came from
        origin: String,
        /// the parser's message, with line and column
        message: String,
    },
    /// The configuration has problems (every one listed).
    #[error("invalid estimation configuration: {}", problems.join("; "))]
    Invalid {
        /// one line per problem, naming the field and value
        problems: Vec<String>,
    },
}

/// Which decision drives the chair through a freespace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecisionMode {
    /// histogram Bayes filters over width and height, P(pass) > tau_pass with hysteresis
    /// (the default)
    Histogram,
    /// thesis parity: binary filter with a fixed sensor table, P_av > `binary_threshold`
    ThesisBinary,
    /// this frame's measured width and height only (for comparison; never use on a chair)
    SingleFrame,
}

/// What steers the autonomous mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Steering {
    /// the local planner over the fused local map, with recovery ([`crate::planner`])
    Planner,
    /// the per-frame steering law toward the chosen freespace ([`crate::control`])
    Law,
}

/// Configuration of the estimation stage. Unknown keys are errors; missing keys take the
/// defaults; [`EstimationConfig::validate`] lists every problem at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimationConfig {
    // --- chair geometry (section 0) ---
    /// chair width, metres
    pub chair_width_m: f32,
    /// height of the chair with its user, h, metres: a lower freespace is not passable
    pub chair_height_m: f32,
    /// safe diameter d_s, metres: a narrower freespace is not passable
    pub safe_diameter_m: f32,
    /// safe distance k_s, metres: stop when an obstacle in the path is nearer than this to
    /// the chair's front
    pub safe_distance_m: f32,
    /// the chair's front ahead of the base origin (the floor point between the drive
    /// wheels), metres: free distances are measured from the front, not from the base
    pub chair_front_m: f32,
    /// look-ahead h_obs, metres: obstacles beyond it do not shape the dynamic freespace
    pub look_ahead_m: f32,

    // --- freespace tracks (section 5) ---
    /// capacity of the track table (allocated at construction)
    pub max_tracks: usize,
    /// a measured centre farther than this from a track's predicted centre is not that
    /// track, metres
    pub gate_m: f32,
    /// a track unseen for more than this many frames is retired
    pub max_missed_frames: u32,

    // --- histogram filters (section 5) ---
    /// lowest width of the width grid, metres
    pub width_min_m: f32,
    /// highest width of the width grid, metres
    pub width_max_m: f32,
    /// width grid step, metres (2 mm, not the spec's 1 cm: close up a measurement's sigma is
    /// 3-6 mm, and the 1 cm cell that straddles d_s could never be decided)
    pub width_step_m: f32,
    /// lowest height of the height grid, metres
    pub height_min_m: f32,
    /// highest height of the height grid, metres (an open gap reads "at least this")
    pub height_max_m: f32,
    /// height grid step, metres
    pub height_step_m: f32,
    /// random-walk sigma of the width and height per frame (re-segmentation), metres
    pub random_walk_sigma_m: f32,
    /// smallest measurement sigma of a width, metres (the message's sigma is raised to it)
    pub width_sigma_floor_m: f32,
    /// smallest measurement sigma of a height, metres
    pub height_sigma_floor_m: f32,
    /// range term of the stereo depth error the filters assume, sigma_Z = this * Z^2 with Z
    /// the mouth's distance ahead of the camera (sigma_d / (f B) = 0.5 / (493 * 0.12)),
    /// 1/m: a measurement's sigma is at least this model's (the width's sigma_Z sqrt 2, the
    /// height's `sqrt((sigma_Z |h - camera_height| / Z)^2 + (Z / f)^2)`), whatever the
    /// message says; 0 trusts the message's sigmas (above the floors)
    pub range_sigma_per_range2_per_m: f32,
    /// focal length f of the height model's pixel term, pixels
    pub camera_focal_px: f32,
    /// weight of the uniform outlier term of the measurement model
    pub outlier_weight: f32,
    /// probability that an outlier reads "open" (nothing overhead) for a height
    pub open_outlier_prob: f32,
    /// camera height above the floor, metres: with the two below it bounds what an "open"
    /// reading can vouch for
    pub camera_height_m: f32,
    /// camera ahead of the base origin, metres
    pub camera_forward_m: f32,
    /// elevation of the top edge of the camera's view above the horizontal, degrees
    /// (atan(c_y / f_y) - pitch = atan(240 / 493) - 10 = 15.96); 90 makes an open reading
    /// always mean "at least `height_max_m`"
    pub camera_top_elevation_deg: f32,
    /// camera pitch below the horizontal, degrees
    pub camera_pitch_down_deg: f32,
    /// nearest depth the stereo matcher measures, metres (`f B / num_disparities` =
    /// 493 * 0.12 / 64): nearer than it a bar gives no point and the mapping reads open
    pub camera_min_depth_m: f32,
    /// how far before a gap's reported mouth the mapping looks for what bounds its height
    /// (mapping's `corridor_before_m`), metres: an open reading vouches only for heights
    /// measurable there too
    pub open_near_margin_m: f32,

    // --- decision (section 5) ---
    /// which decision drives the chair
    pub decision_mode: DecisionMode,
    /// tau_pass: pass when P(pass) exceeds it
    pub pass_threshold: f32,
    /// once passing, keep going while P(pass) exceeds it (hysteresis)
    pub keep_threshold: f32,
    /// the histogram decision passes a track only after this many frames with a
    /// measurement: a track born close to a gap (its first track lost where the gap leaves
    /// the view, a bar read at the edge of the matcher's range) must not pass on one or two
    /// readings against all the evidence its predecessor had gathered
    pub min_pass_hits: u32,
    /// thesis parity: p(frame says passable | passable)
    pub binary_p_pass_given_passable: f32,
    /// thesis parity: p(frame says passable | not passable)
    pub binary_p_pass_given_blocked: f32,
    /// thesis parity: pass when P_av exceeds it
    pub binary_threshold: f32,

    // --- dynamic freespace (section 6) ---
    /// lowest path width of the dynamic grid, metres
    pub dynamic_width_min_m: f32,
    /// highest path width of the dynamic grid, metres (an unbounded side counts half of it)
    pub dynamic_width_max_m: f32,
    /// dynamic grid step, metres
    pub dynamic_width_step_m: f32,
    /// edge speed of the dynamic random walk: sigma = this * dt, m/s
    pub edge_speed_mps: f32,
    /// not in the spec (0 = its pure random walk): probability per frame that W_d jumps
    /// anywhere on the grid (a person stepping into the path moves an edge faster than
    /// `edge_speed_mps`)
    pub dynamic_jump_prob: f32,
    /// range term of a scan point's lateral sigma, sigma = this * r^2 (sigma_d / (f B) =
    /// 0.5 / (493 * 0.12)), 1/m
    pub scan_sigma_per_range2_per_m: f32,
    /// smallest sigma of a measured path width, metres
    pub dynamic_sigma_floor_m: f32,
    /// speed factor while the dynamic freespace is not passable
    pub slow_down_factor: f32,
    /// the swept corridor is the chair width plus this on each side, metres
    pub corridor_margin_m: f32,
    /// heading through a freespace, obstacles at most this much before its mouth count as
    /// its own edges, metres
    pub mouth_tolerance_m: f32,
    /// heading through a freespace, d_f = the front's distance to its mouth + this (the
    /// passage, a chair length and k_s, so the chair does not stop in the mouth), metres
    pub gap_depth_m: f32,
    /// d_f when nothing is seen in the corridor, metres
    pub free_distance_cap_m: f32,
    /// steering to a freespace whose mouth is this near (from the base), the chair commits
    /// to it: it keeps it over other freespaces and drives through it after its track is
    /// lost, metres
    pub commit_distance_m: f32,
    /// driving through a committed freespace whose track is lost, the chair steers to the
    /// point this far beyond its centre along the direction of approach, metres
    pub passage_aim_m: f32,
    /// a committed freespace is passed once the base is this far beyond its centre (the
    /// rear, 0.25 m behind the base, out of a 0.5 m deep mouth before the chair turns on),
    /// metres
    pub passage_clear_m: f32,
    /// the committed freespace's centre follows its track until the base is this near the
    /// centre (along the direction of passage), and is kept from then on: nearer, the
    /// camera no longer sees the mouth's edges and the track slides deeper into the gap and
    /// sideways, metres (0: it follows the track to the end)
    pub passage_freeze_m: f32,
    /// drop-offs seen earlier, and where the seen floor ended in the unknown, are put back
    /// into the scan nearer than this to the base (the camera's blind zone for the floor,
    /// which starts about 1.7 m ahead), metres
    pub drop_memory_range_m: f32,

    // --- autonomous controls (section 8) ---
    /// steering gain K_w, 1/s
    pub steer_gain_per_s: f32,
    /// yaw-rate limit, rad/s
    pub max_yaw_rate_radps: f32,
    /// speed ramp: full speed at d_f - k_s >= this, metres
    pub speed_ramp_m: f32,
    /// a forward speed below this is no speed: the ramp comes to a standstill a little
    /// before k_s instead of creeping toward it for ever (a chair cannot creep that slowly
    /// anyway), m/s
    pub min_speed_mps: f32,
    /// speed limit in the autonomous mode, m/s
    pub max_auto_speed_mps: f32,
    /// speed limit in the user mode, m/s
    pub max_user_speed_mps: f32,
    /// reverse speed limit, m/s
    pub max_reverse_speed_mps: f32,
    /// a goal point nearer than this is reached, metres
    pub goal_tolerance_m: f32,
    /// the goal direction is clamped to this steering angle when no freespace leads there,
    /// degrees
    pub max_goal_steer_deg: f32,

    // --- local map and planner (how the chair gets through the freespace it chose) ---
    /// what steers the autonomous mode: the per-frame steering law of section 8 with the
    /// committed passage (the default), or the local planner over the fused map (not yet
    /// the default: it does not pass every scenario yet)
    pub steering: Steering,
    /// the chair's rear behind the base origin, metres (the footprint is `chair_front_m`
    /// ahead, this behind and `chair_width_m` wide)
    pub chair_rear_m: f32,
    /// the planner keeps the footprint's outline at least this far from every occupied or
    /// unknown cell of the local map, metres
    pub planner_margin_m: f32,
    /// the planner prefers trajectories at least this far from everything, metres
    pub planner_clearance_m: f32,
    /// forward acceleration the planner assumes (the actuator's `accel_mps2`), m/s^2
    pub accel_mps2: f32,
    /// yaw acceleration the planner assumes (the actuator's `yaw_accel_radps2`), rad/s^2
    pub yaw_accel_radps2: f32,
    /// the planner aims this far beyond the chosen freespace's centre, metres
    pub target_beyond_m: f32,
    /// at start-up the local map takes the cells within this of the chair's footprint as
    /// free (the camera never sees beside or behind the chair; without room to turn the
    /// chair would first have to drive its own length straight), metres; 0 assumes nothing
    /// (a chair parked against a wall)
    pub start_clearance_m: f32,
    /// recovery: a mover in the way is waited for this long before looking around, s
    pub recovery_wait_s: f32,
    /// recovery: turning in place to look goes at most this far each way, degrees
    pub recovery_turn_deg: f32,
    /// recovery: backing up goes at most this far, metres (only over cells seen free)
    pub recovery_reverse_m: f32,
    /// recovery: backing up at this speed, m/s
    pub recovery_reverse_speed_mps: f32,

    // --- user intention (section 9) ---
    /// prior P(u_user)
    pub p_user_prior: f32,
    /// sticky transition p(C_t = C_{t-1})
    pub intention_stay_prob: f32,
    /// p(command seen | u_user)
    pub p_command_given_user: f32,
    /// p(command seen | u_auto)
    pub p_command_given_auto: f32,
    /// follow the user when P(u_user) exceeds it
    pub user_threshold: f32,
    /// the scale of p(command | u_user) never falls below this, however blocked the
    /// commanded direction is
    pub direction_weight_floor: f32,
    /// freespaces within this angle of a commanded direction lie in that direction, degrees
    pub direction_sector_deg: f32,
    /// a commanded direction whose corridor is free this far counts as passable, metres
    pub open_direction_m: f32,

    // --- safety (section 9, architecture) ---
    /// inputs older than this never give a drive command, ms
    pub staleness_limit_ms: u64,
    /// a frame interval longer than this is treated as this long, s
    pub max_frame_interval_s: f32,
}

impl Default for EstimationConfig {
    fn default() -> Self {
        Self {
            chair_width_m: 0.64,
            chair_height_m: 1.35,
            safe_diameter_m: 0.80,
            safe_distance_m: 0.50,
            chair_front_m: 0.85,
            look_ahead_m: 3.0,
            max_tracks: 16,
            gate_m: 0.5,
            max_missed_frames: 5,
            width_min_m: 0.30,
            width_max_m: 2.50,
            width_step_m: 0.002,
            height_min_m: 0.50,
            height_max_m: 3.00,
            height_step_m: 0.002,
            random_walk_sigma_m: 0.01,
            width_sigma_floor_m: 0.002,
            height_sigma_floor_m: 0.002,
            range_sigma_per_range2_per_m: 0.0085,
            camera_focal_px: 493.0,
            outlier_weight: 0.05,
            open_outlier_prob: 0.5,
            camera_height_m: 1.0,
            camera_forward_m: 0.30,
            camera_top_elevation_deg: 15.96,
            camera_pitch_down_deg: 10.0,
            camera_min_depth_m: 0.924,
            open_near_margin_m: 0.40,
            decision_mode: DecisionMode::Histogram,
            pass_threshold: 0.9,
            keep_threshold: 0.7,
            min_pass_hits: 8,
            binary_p_pass_given_passable: 0.8,
            binary_p_pass_given_blocked: 0.2,
            binary_threshold: 0.9,
            dynamic_width_min_m: 0.0,
            dynamic_width_max_m: 3.0,
            dynamic_width_step_m: 0.01,
            edge_speed_mps: 0.5,
            dynamic_jump_prob: 0.0,
            scan_sigma_per_range2_per_m: 0.0085,
            dynamic_sigma_floor_m: 0.03,
            slow_down_factor: 0.5,
            corridor_margin_m: 0.05,
            mouth_tolerance_m: 0.15,
            gap_depth_m: 1.35,
            free_distance_cap_m: 8.0,
            commit_distance_m: 2.0,
            passage_aim_m: 1.5,
            passage_clear_m: 0.75,
            passage_freeze_m: 1.4,
            drop_memory_range_m: 2.0,
            steer_gain_per_s: 1.5,
            max_yaw_rate_radps: 0.8,
            speed_ramp_m: 1.5,
            min_speed_mps: 0.02,
            max_auto_speed_mps: 0.6,
            max_user_speed_mps: 1.0,
            max_reverse_speed_mps: 0.3,
            goal_tolerance_m: 0.3,
            max_goal_steer_deg: 30.0,
            steering: Steering::Law,
            chair_rear_m: 0.25,
            planner_margin_m: 0.05,
            planner_clearance_m: 0.3,
            accel_mps2: 0.8,
            yaw_accel_radps2: 2.0,
            target_beyond_m: 1.5,
            start_clearance_m: 0.3,
            recovery_wait_s: 5.0,
            recovery_turn_deg: 90.0,
            recovery_reverse_m: 0.3,
            recovery_reverse_speed_mps: 0.15,
            p_user_prior: 0.5,
            intention_stay_prob: 0.95,
            p_command_given_user: 0.94,
            p_command_given_auto: 0.02,
            user_threshold: 0.8,
            direction_weight_floor: 0.05,
            direction_sector_deg: 30.0,
            open_direction_m: 1.5,
            staleness_limit_ms: 250,
            max_frame_interval_s: 1.0,
        }
    }
}

fn in_range(p: &mut Vec<String>, name: &str, v: f32, lo: f32, hi: f32) {
    if !(v.is_finite() && v >= lo && v <= hi) {
        p.push(format!("{name}: {v} must be a number in [{lo}, {hi}]"));
    }
}

fn positive(p: &mut Vec<String>, name: &str, v: f32, hi: f32) {
    if !(v.is_finite() && v > 0.0 && v <= hi) {
        p.push(format!("{name}: {v} must be a number in (0, {hi}]"));
    }
}

fn open_unit(p: &mut Vec<String>, name: &str, v: f32) {
    if !(v.is_finite() && v > 0.0 && v < 1.0) {
        p.push(format!("{name}: {v} must be a probability in (0, 1)"));
    }
}

fn grid(p: &mut Vec<String>, name: &str, lo: f32, hi: f32, step: f32) {
    if lo.is_finite() && hi.is_finite() && lo >= hi {
        p.push(format!("{name}: min {lo} must be below max {hi}"));
    }
    if step.is_finite() && step > 0.0 && lo.is_finite() && hi.is_finite() {
        let bins = (hi - lo) / step;
        if bins > 20_000.0 {
            p.push(format!(
                "{name}: {lo}..{hi} in steps of {step} has {bins:.0} bins, at most 20000"
            ));
        }
    }
}

impl EstimationConfig {
    /// Parses TOML text and validates it; `origin` names the text in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        cfg.validated()
    }

    /// `self` when [`EstimationConfig::validate`] finds nothing, else every problem.
    pub fn validated(self) -> Result<Self, ConfigError> {
        let problems = self.validate();
        if problems.is_empty() {
            Ok(self)
        } else {
            Err(ConfigError::Invalid { problems })
        }
    }

    /// Every problem with the configuration, each naming its field and value; empty when the
    /// configuration is usable.
    pub fn validate(&self) -> Vec<String> {
        let mut p = Vec::new();
        for (name, v, hi) in [
            ("chair_width_m", self.chair_width_m, 5.0),
            ("chair_height_m", self.chair_height_m, 5.0),
            ("safe_diameter_m", self.safe_diameter_m, 5.0),
            ("safe_distance_m", self.safe_distance_m, 10.0),
            ("look_ahead_m", self.look_ahead_m, 50.0),
            ("gate_m", self.gate_m, 10.0),
            ("width_step_m", self.width_step_m, 1.0),
            ("height_step_m", self.height_step_m, 1.0),
            ("dynamic_width_step_m", self.dynamic_width_step_m, 1.0),
            ("width_sigma_floor_m", self.width_sigma_floor_m, 10.0),
            ("height_sigma_floor_m", self.height_sigma_floor_m, 10.0),
            ("dynamic_sigma_floor_m", self.dynamic_sigma_floor_m, 10.0),
            ("camera_height_m", self.camera_height_m, 5.0),
            ("camera_focal_px", self.camera_focal_px, 100_000.0),
            ("free_distance_cap_m", self.free_distance_cap_m, 100.0),
            ("commit_distance_m", self.commit_distance_m, 100.0),
            ("passage_aim_m", self.passage_aim_m, 100.0),
            ("passage_clear_m", self.passage_clear_m, 100.0),
            ("drop_memory_range_m", self.drop_memory_range_m, 100.0),
            ("chair_rear_m", self.chair_rear_m, 5.0),
            ("planner_margin_m", self.planner_margin_m, 1.0),
            ("planner_clearance_m", self.planner_clearance_m, 5.0),
            ("accel_mps2", self.accel_mps2, 20.0),
            ("yaw_accel_radps2", self.yaw_accel_radps2, 50.0),
            ("target_beyond_m", self.target_beyond_m, 4.0),
            ("recovery_wait_s", self.recovery_wait_s, 600.0),
            ("recovery_turn_deg", self.recovery_turn_deg, 180.0),
            ("recovery_reverse_m", self.recovery_reverse_m, 2.0),
            ("steer_gain_per_s", self.steer_gain_per_s, 100.0),
            (
                "max_yaw_rate_radps",
                self.max_yaw_rate_radps,
                ipc_types::MAX_YAW_RATE_RADPS,
            ),
            ("speed_ramp_m", self.speed_ramp_m, 100.0),
            (
                "max_auto_speed_mps",
                self.max_auto_speed_mps,
                ipc_types::MAX_SPEED_MPS,
            ),
            (
                "max_user_speed_mps",
                self.max_user_speed_mps,
                ipc_types::MAX_SPEED_MPS,
            ),
            ("goal_tolerance_m", self.goal_tolerance_m, 100.0),
            ("direction_sector_deg", self.direction_sector_deg, 180.0),
            ("open_direction_m", self.open_direction_m, 100.0),
            ("max_frame_interval_s", self.max_frame_interval_s, 60.0),
        ] {
            positive(&mut p, name, v, hi);
        }
        for (name, v, lo, hi) in [
            ("width_min_m", self.width_min_m, 0.0, 100.0),
            ("width_max_m", self.width_max_m, 0.0, 100.0),
            ("height_min_m", self.height_min_m, 0.0, 100.0),
            ("height_max_m", self.height_max_m, 0.0, 100.0),
            ("dynamic_width_min_m", self.dynamic_width_min_m, 0.0, 100.0),
            ("dynamic_width_max_m", self.dynamic_width_max_m, 0.0, 100.0),
            ("random_walk_sigma_m", self.random_walk_sigma_m, 0.0, 1.0),
            (
                "range_sigma_per_range2_per_m",
                self.range_sigma_per_range2_per_m,
                0.0,
                10.0,
            ),
            ("edge_speed_mps", self.edge_speed_mps, 0.0, 20.0),
            (
                "scan_sigma_per_range2_per_m",
                self.scan_sigma_per_range2_per_m,
                0.0,
                10.0,
            ),
            ("camera_forward_m", self.camera_forward_m, -5.0, 5.0),
            ("chair_front_m", self.chair_front_m, 0.0, 5.0),
            (
                "camera_top_elevation_deg",
                self.camera_top_elevation_deg,
                -89.0,
                90.0,
            ),
            ("open_outlier_prob", self.open_outlier_prob, 0.0, 1.0),
            (
                "camera_pitch_down_deg",
                self.camera_pitch_down_deg,
                -80.0,
                80.0,
            ),
            ("camera_min_depth_m", self.camera_min_depth_m, 0.0, 10.0),
            ("open_near_margin_m", self.open_near_margin_m, 0.0, 5.0),
            ("dynamic_jump_prob", self.dynamic_jump_prob, 0.0, 0.5),
            ("slow_down_factor", self.slow_down_factor, 0.0, 1.0),
            ("min_speed_mps", self.min_speed_mps, 0.0, 0.2),
            ("corridor_margin_m", self.corridor_margin_m, 0.0, 2.0),
            ("mouth_tolerance_m", self.mouth_tolerance_m, 0.0, 5.0),
            ("gap_depth_m", self.gap_depth_m, 0.0, 10.0),
            ("passage_freeze_m", self.passage_freeze_m, 0.0, 100.0),
            (
                "max_reverse_speed_mps",
                self.max_reverse_speed_mps,
                0.0,
                ipc_types::MAX_SPEED_MPS,
            ),
            ("max_goal_steer_deg", self.max_goal_steer_deg, 0.0, 180.0),
            ("start_clearance_m", self.start_clearance_m, 0.0, 2.0),
            (
                "recovery_reverse_speed_mps",
                self.recovery_reverse_speed_mps,
                0.0,
                self.max_reverse_speed_mps,
            ),
            (
                "direction_weight_floor",
                self.direction_weight_floor,
                0.0,
                1.0,
            ),
        ] {
            in_range(&mut p, name, v, lo, hi);
        }
        for (name, v) in [
            ("outlier_weight", self.outlier_weight),
            ("pass_threshold", self.pass_threshold),
            ("keep_threshold", self.keep_threshold),
            (
                "binary_p_pass_given_passable",
                self.binary_p_pass_given_passable,
            ),
            (
                "binary_p_pass_given_blocked",
                self.binary_p_pass_given_blocked,
            ),
            ("binary_threshold", self.binary_threshold),
            ("p_user_prior", self.p_user_prior),
            ("intention_stay_prob", self.intention_stay_prob),
            ("p_command_given_user", self.p_command_given_user),
            ("p_command_given_auto", self.p_command_given_auto),
            ("user_threshold", self.user_threshold),
        ] {
            open_unit(&mut p, name, v);
        }
        grid(
            &mut p,
            "width grid",
            self.width_min_m,
            self.width_max_m,
            self.width_step_m,
        );
        grid(
            &mut p,
            "height grid",
            self.height_min_m,
            self.height_max_m,
            self.height_step_m,
        );
        grid(
            &mut p,
            "dynamic width grid",
            self.dynamic_width_min_m,
            self.dynamic_width_max_m,
            self.dynamic_width_step_m,
        );
        if self.max_tracks == 0 || self.max_tracks > 64 {
            p.push(format!("max_tracks: {} must be in 1..=64", self.max_tracks));
        }
        if self.min_pass_hits > 1000 {
            p.push(format!(
                "min_pass_hits: {} must be at most 1000",
                self.min_pass_hits
            ));
        }
        if self.max_missed_frames > 1000 {
            p.push(format!(
                "max_missed_frames: {} must be at most 1000",
                self.max_missed_frames
            ));
        }
        if self.staleness_limit_ms == 0 || self.staleness_limit_ms > 10_000 {
            p.push(format!(
                "staleness_limit_ms: {} must be in 1..=10000",
                self.staleness_limit_ms
            ));
        }
        if self.keep_threshold > self.pass_threshold {
            p.push(format!(
                "keep_threshold: {} must not exceed pass_threshold {}",
                self.keep_threshold, self.pass_threshold
            ));
        }
        if self.binary_p_pass_given_passable <= self.binary_p_pass_given_blocked {
            p.push(format!(
                "binary_p_pass_given_passable: {} must exceed binary_p_pass_given_blocked {}",
                self.binary_p_pass_given_passable, self.binary_p_pass_given_blocked
            ));
        }
        if self.p_command_given_user <= self.p_command_given_auto {
            p.push(format!(
                "p_command_given_user: {} must exceed p_command_given_auto {}",
                self.p_command_given_user, self.p_command_given_auto
            ));
        }
        if self.safe_diameter_m < self.chair_width_m {
            p.push(format!(
                "safe_diameter_m: {} must not be below chair_width_m {}",
                self.safe_diameter_m, self.chair_width_m
            ));
        }
        if !(self.width_min_m..=self.width_max_m).contains(&self.safe_diameter_m) {
            p.push(format!(
                "safe_diameter_m: {} must lie on the width grid {}..{}",
                self.safe_diameter_m, self.width_min_m, self.width_max_m
            ));
        }
        if !(self.dynamic_width_min_m..=self.dynamic_width_max_m).contains(&self.safe_diameter_m) {
            p.push(format!(
                "safe_diameter_m: {} must lie on the dynamic grid {}..{}",
                self.safe_diameter_m, self.dynamic_width_min_m, self.dynamic_width_max_m
            ));
        }
        if !(self.height_min_m..=self.height_max_m).contains(&self.chair_height_m) {
            p.push(format!(
                "chair_height_m: {} must lie on the height grid {}..{}",
                self.chair_height_m, self.height_min_m, self.height_max_m
            ));
        }
        p
    }

    /// The staleness limit in nanoseconds.
    pub fn staleness_limit_ns(&self) -> u64 {
        self.staleness_limit_ms.saturating_mul(1_000_000)
    }

    /// Half-width of the swept corridor (half the chair plus the margin), metres.
    pub fn corridor_half_width_m(&self) -> f32 {
        0.5 * self.chair_width_m + self.corridor_margin_m
    }

    /// The width sigma the range model gives a freespace whose mouth is `distance_m` from
    /// the base origin: `sqrt 2 k Z^2`, Z = `distance_m - camera_forward_m` (within 0.1..100 m).
    pub fn width_sigma_model_m(&self, distance_m: f32) -> f32 {
        let z = (distance_m - self.camera_forward_m).clamp(0.1, 100.0);
        core::f32::consts::SQRT_2 * self.range_sigma_per_range2_per_m * z * z
    }

    /// The height sigma the range model gives a height `height_m` over a mouth
    /// `distance_m` from the base origin: `sqrt((k Z |h - camera_height|)^2 + (Z / f)^2)`
    /// (sigma_Z |h - camera_height| / Z with sigma_Z = k Z^2, and a pixel of the edge).
    pub fn height_sigma_model_m(&self, distance_m: f32, height_m: f32) -> f32 {
        let z = (distance_m - self.camera_forward_m).clamp(0.1, 100.0);
        let above_m = (height_m - self.camera_height_m).abs().min(100.0);
        let depth_term = self.range_sigma_per_range2_per_m * z * above_m;
        let pixel_term = if self.range_sigma_per_range2_per_m > 0.0 {
            z / self.camera_focal_px
        } else {
            0.0
        };
        depth_term.hypot(pixel_term)
    }

    /// The highest height an "open" reading at mouth distance `distance_m` vouches for:
    /// the lower of the height grid's top and the top of the camera's view over the mouth
    /// (`camera_height_m + (distance_m - camera_forward_m) tan(camera_top_elevation_deg)`,
    /// never below the camera itself), and no higher than the matcher measures
    /// `open_near_margin_m` before the mouth: there a point above the camera at depth
    /// below `camera_min_depth_m` gives no disparity, so a bar there reads open too.
    pub fn open_height_bound_m(&self, distance_m: f32) -> f32 {
        let elevation = self.camera_top_elevation_deg.to_radians();
        if elevation >= core::f32::consts::FRAC_PI_2 - 1.0e-4 {
            return self.height_max_m;
        }
        let ahead = (distance_m - self.camera_forward_m).max(0.0);
        let top = self.camera_height_m + ahead * elevation.tan();
        // depth of a point `dz` above the camera `a` ahead: a cos(p) - dz sin(p)
        let near = (distance_m - self.open_near_margin_m - self.camera_forward_m).max(0.0);
        let (sin_p, cos_p) = self.camera_pitch_down_deg.to_radians().sin_cos();
        let measurable = if sin_p > 1.0e-4 {
            self.camera_height_m + (near * cos_p - self.camera_min_depth_m) / sin_p
        } else if near * cos_p >= self.camera_min_depth_m {
            f32::INFINITY
        } else {
            self.camera_height_m
        };
        top.min(measurable)
            .max(self.camera_height_m)
            .min(self.height_max_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(EstimationConfig::default().validate(), Vec::<String>::new());
    }

    #[test]
    fn empty_toml_gives_defaults_and_unknown_keys_fail() {
        let cfg = EstimationConfig::from_toml_str("", "empty").unwrap();
        assert_eq!(cfg, EstimationConfig::default());
        let err = EstimationConfig::from_toml_str("pass_treshold = 0.8", "typo").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
        let cfg =
            EstimationConfig::from_toml_str("decision_mode = \"thesis_binary\"", "mode").unwrap();
        assert_eq!(cfg.decision_mode, DecisionMode::ThesisBinary);
    }

    #[test]
    fn validate_lists_every_problem() {
        let cfg = EstimationConfig {
            pass_threshold: 1.5,
            keep_threshold: f32::NAN,
            max_tracks: 0,
            width_min_m: 3.0,
            staleness_limit_ms: 0,
            ..EstimationConfig::default()
        };
        let problems = cfg.validate();
        for name in [
            "pass_threshold",
            "keep_threshold",
            "max_tracks",
            "width grid",
            "staleness_limit_ms",
        ] {
            assert!(
                problems.iter().any(|p| p.starts_with(name)),
                "{name} missing from {problems:?}"
            );
        }
        assert!(matches!(
            cfg.validated(),
            Err(ConfigError::Invalid { problems }) if problems.len() >= 5
        ));
    }

    #[test]
    fn sample_file_parses_to_the_defaults() {
        let text = include_str!("../estimation.sample.toml");
        let cfg = EstimationConfig::from_toml_str(text, "estimation.sample.toml").unwrap();
        assert_eq!(cfg, EstimationConfig::default());
    }

    #[test]
    fn range_sigma_model_matches_the_stereo_error() {
        let cfg = EstimationConfig::default();
        // 3.0 m to the mouth: Z = 2.7 m, sigma_Z = 0.0085 * 7.29 = 6.2 cm
        assert!((cfg.width_sigma_model_m(3.0) - 0.0876).abs() < 0.001);
        // 1.0 m: Z = 0.7 m, sigma_Z = 4.2 mm
        assert!((cfg.width_sigma_model_m(1.0) - 0.00589).abs() < 0.0001);
        // height 1.35 m at Z = 0.7 m: sqrt((0.0085 * 0.7 * 0.35)^2 + (0.7 / 493)^2)
        let h = cfg.height_sigma_model_m(1.0, 1.35);
        assert!((h - 0.00251).abs() < 0.0001, "{h}");
        let off = EstimationConfig {
            range_sigma_per_range2_per_m: 0.0,
            ..EstimationConfig::default()
        };
        assert_eq!(off.width_sigma_model_m(3.0), 0.0);
        assert_eq!(off.height_sigma_model_m(3.0, 2.0), 0.0);
    }

    #[test]
    fn open_height_bound_follows_the_view() {
        let cfg = EstimationConfig::default();
        // 3 m to the mouth: 1.0 + 2.7 tan(15.96 deg) = 1.77 m
        assert!((cfg.open_height_bound_m(3.0) - 1.772).abs() < 0.01);
        // close up the camera sees less than the chair height
        assert!(cfg.open_height_bound_m(1.0) < cfg.chair_height_m);
        let straight_up = EstimationConfig {
            camera_top_elevation_deg: 90.0,
            ..EstimationConfig::default()
        };
        assert_eq!(straight_up.open_height_bound_m(0.5), 3.0);
    }

    #[test]
    fn open_height_bound_stops_where_the_matcher_cannot_measure() {
        let cfg = EstimationConfig::default();
        // rendered approach to a 0.905 m gap under a bar at 1.23 m: at 1.1 m the mapping
        // put the mouth at 1.35 m and read open; the bar (0.9 m deep) was too near to match
        assert!(
            cfg.open_height_bound_m(1.35) < 1.23,
            "{}",
            cfg.open_height_bound_m(1.35)
        );
        assert_eq!(cfg.open_height_bound_m(1.0), cfg.camera_height_m);
        // far away the view's top edge bounds it, as before
        assert!((cfg.open_height_bound_m(3.0) - 1.772).abs() < 0.01);
    }
}
