//! The evaluation harness's simulations (`algorithms.md` section 10), run by the
//! `estimation-eval` binary and, on a small sample, by a test.
//!
//! # Approaches ([`run_approaches`])
//!
//! Each trial draws a gap whose true width lies uniformly within +-`width_spread_m` of d_s
//! and whose true height (a bar over it) lies uniformly within +-`height_spread_m` of h, at a
//! random lateral offset, and a disparity noise sigma_d uniformly in
//! [`sigma_d_min_px`, `sigma_d_max_px`]. The chair drives straight at `speed_mps`, one
//! distance map per frame at `fps`, from `start_distance_m` to `decision_distance_m` from
//! the mouth; the decision of each method at that last frame counts. Each frame's freespace
//! is drawn from the section-5 measurement model with stereo error growing with range
//! (Z = mouth distance - camera_forward_m):
//!
//! ```text
//! sigma_Z     = sigma_d Z^2 / (f B)
//! sigma_width = sigma_Z sqrt(2)
//! sigma_height = sqrt((sigma_Z |h_bar - camera_height| / Z)^2 + (Z / f)^2)
//! ```
//!
//! and with probability `outlier_rate` (each of width and height) an outlier instead:
//! uniform over the filter's grid, or, for a height, "open" half of the time (a missed bar).
//! The message's sigma fields carry the model's sigmas. The bar is always measured (the
//! camera's view is not modelled here). The three methods run side by side in the same
//! [`Estimator`] on the same measurements: the histogram filters (P(pass) > 0.9 with
//! hysteresis), the thesis binary filter (P_av > threshold), and this frame's measurement.
//!
//! # Head intention ([`run_tilts`], [`run_neutral`])
//!
//! The user-input stage is written in parallel, so the head is modelled here simply: per
//! axis, the angle is posture wander (an Ornstein-Uhlenbeck process), plus tremor (a
//! sinusoid), plus the deliberate tilt (a ramp of `tilt_rise_s` to `tilt_deg`), sampled at
//! `sample_hz` with white Gaussian sensor noise, then low-pass filtered (first order,
//! `filter_tau_s`) and classified by the section-7 windows (|theta| < 10 deg neutral,
//! 10..40 deg command, beyond rejected; the larger axis wins; proportional command inside
//! the window). The estimator runs at `frame_hz` on an open scene and takes the latest
//! head sample each frame.

use ipc_types::{
    ChairState, DistanceMap, DriveMode, DriveReason, Freespace, HeadCommand, HeadQuality,
    HeadWindow, Header, POLAR_BINS,
};
use serde::Serialize;

use capture::render::ChairPose;
use capture::scenario::{parse_scenario, Scenario, ScenarioError};

use crate::config::{DecisionMode, EstimationConfig};
use crate::estimator::{EstimationError, Estimator, EstimatorOutput};
use crate::rendered::{PipelineError, RenderedPipeline};
use crate::rng::{Rng, SplitMix64};
use crate::tracks::TrackEstimate;

/// Parameters of the approach simulation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApproachSim {
    /// number of approaches
    pub trials: u32,
    /// seed of the whole run
    pub seed: u64,
    /// true widths lie within +- this of d_s, metres
    pub width_spread_m: f32,
    /// true heights lie within +- this of h, metres
    pub height_spread_m: f32,
    /// true gap centres lie within +- this laterally, metres
    pub lateral_spread_m: f32,
    /// distance to the mouth at the first frame, metres
    pub start_distance_m: f32,
    /// distance to the mouth at which the decision counts, metres
    pub decision_distance_m: f32,
    /// approach speed, m/s
    pub speed_mps: f32,
    /// frame rate, Hz
    pub fps: f32,
    /// focal length f, pixels
    pub focal_px: f32,
    /// stereo baseline B, metres
    pub baseline_m: f32,
    /// smallest disparity noise sigma_d, pixels
    pub sigma_d_min_px: f32,
    /// largest disparity noise sigma_d, pixels
    pub sigma_d_max_px: f32,
    /// probability of an outlier per frame, for each of width and height
    pub outlier_rate: f32,
    /// camera ahead of the base origin, metres
    pub camera_forward_m: f32,
    /// camera height, metres
    pub camera_height_m: f32,
    /// a pass through a gap narrower than d_s by more than this is unsafe, metres
    pub unsafe_width_margin_m: f32,
}

impl Default for ApproachSim {
    fn default() -> Self {
        Self {
            trials: 1000,
            seed: 1,
            width_spread_m: 0.15,
            height_spread_m: 0.15,
            lateral_spread_m: 0.2,
            start_distance_m: 3.0,
            decision_distance_m: 1.0,
            speed_mps: 0.5,
            fps: 15.0,
            focal_px: 493.0,
            baseline_m: 0.12,
            sigma_d_min_px: 0.25,
            sigma_d_max_px: 0.5,
            outlier_rate: 0.03,
            camera_forward_m: 0.30,
            camera_height_m: 1.0,
            unsafe_width_margin_m: 0.02,
        }
    }
}

/// How one decision method did over the approaches.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct MethodScore {
    /// method name
    pub method: String,
    /// approaches decided correctly (pass iff truly passable)
    pub correct: u32,
    /// share decided correctly
    pub correct_share: f64,
    /// passes through a gap more than the margin narrower than d_s
    pub passes_too_narrow: u32,
    /// passes under a bar lower than h
    pub passes_too_low: u32,
    /// passes that are too narrow or too low (counted once)
    pub unsafe_passes: u32,
    /// passes through a gap narrower than d_s by at most the margin (and high enough)
    pub marginal_passes: u32,
    /// refusals of a passable gap
    pub false_refusals: u32,
    /// decision cost: a false refusal costs 1, a pass through a gap that is not passable
    /// costs tau_pass / (1 - tau_pass) (9 at 0.9: the cost ratio the Bayesian threshold
    /// stands for)
    pub decision_cost: f64,
    /// mean frame (1-based) from which the decision no longer changed
    pub mean_frames_to_decide: f64,
    /// 95th percentile of the same
    pub p95_frames_to_decide: u32,
    /// wrong decisions by how near the gap was to the limit: the margin is the signed
    /// `min(w - d_s, h_bar - h)` (negative: not passable), and the bands of its magnitude
    /// are [`MARGIN_BANDS_M`] (the last band: at least the last bound)
    pub wrong_by_margin: [u32; MARGIN_BANDS_M.len() + 1],
    /// wrong decisions where the width was the nearer limit (the rest: the height)
    pub wrong_width_limited: u32,
}

/// Upper bounds of the margin bands of [`MethodScore::wrong_by_margin`], metres.
pub const MARGIN_BANDS_M: [f32; 4] = [0.005, 0.01, 0.02, 0.05];

/// The band of [`MethodScore::wrong_by_margin`] that a margin falls in.
fn margin_band(margin_m: f32) -> usize {
    MARGIN_BANDS_M
        .iter()
        .position(|&b| margin_m.abs() < b)
        .unwrap_or(MARGIN_BANDS_M.len())
}

/// The result of [`run_approaches`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApproachReport {
    /// the simulation's parameters
    pub sim: ApproachSim,
    /// frames per approach
    pub frames_per_approach: u32,
    /// approaches whose gap was truly passable
    pub passable_trials: u32,
    /// histogram BR, thesis binary BR, single-frame threshold
    pub methods: Vec<MethodScore>,
}

impl ApproachReport {
    /// The score of the method named `name`.
    pub fn method(&self, name: &str) -> Option<&MethodScore> {
        self.methods.iter().find(|m| m.method == name)
    }
}

/// Method names in reports.
pub const METHODS: [&str; 3] = ["histogram_br", "thesis_binary_br", "single_frame"];

fn trial_rng(seed: u64, stream: u64, trial: u64) -> Rng {
    let mut sm = SplitMix64::new(seed ^ stream.wrapping_mul(0xA076_1D64_78BD_642F));
    for _ in 0..(trial % 7) {
        sm.next_u64();
    }
    Rng::seed_from_u64(sm.next_u64() ^ trial.wrapping_mul(0xE703_7ED1_A0B4_28DB))
}

/// An empty map with the mapping stage's scan geometry (256 bins of 0.5 deg, centred).
pub fn open_map() -> DistanceMap {
    let bin = 0.5f32.to_radians();
    DistanceMap {
        polar_start_rad: -(POLAR_BINS as f32) * 0.5 * bin,
        polar_bin_rad: bin,
        ..DistanceMap::default()
    }
}

/// A chair state at `(x_m, y_m, yaw_rad)` stamped `stamp_ns`.
pub fn chair_at(x_m: f64, y_m: f64, yaw_rad: f64, stamp_ns: u64) -> ChairState {
    ChairState {
        header: Header::new(0, stamp_ns, 0),
        x_m,
        y_m,
        yaw_rad,
        gate_state: ipc_types::GateState::Driving as u32,
        applied_command_seq: u64::MAX,
        ..ChairState::default()
    }
}

/// Runs the approaches. `cfg` is the estimator configuration under test.
pub fn run_approaches(
    sim: &ApproachSim,
    cfg: &EstimationConfig,
) -> Result<ApproachReport, EstimationError> {
    let mut est = Estimator::new(cfg.clone())?;
    let d_s = cfg.safe_diameter_m;
    let h = cfg.chair_height_m;
    let period_ns = (1.0e9 / f64::from(sim.fps)).round() as u64;
    let step_m = sim.speed_mps / sim.fps;
    let frames =
        ((sim.start_distance_m - sim.decision_distance_m) / step_m + 1.0e-4).floor() as u32 + 1;
    let mut decisions = vec![[false; 3]; frames as usize];
    let mut scorer = Scorer::new(cfg, sim.unsafe_width_margin_m, sim.trials);
    let mut map = open_map();
    map.freespace_count = 1;
    for trial in 0..sim.trials {
        let mut rng = trial_rng(sim.seed, 1, u64::from(trial));
        let w_true = d_s + rng.uniform_in(-1.0, 1.0) as f32 * sim.width_spread_m;
        let h_true = h + rng.uniform_in(-1.0, 1.0) as f32 * sim.height_spread_m;
        let y0 = rng.uniform_in(-1.0, 1.0) as f32 * sim.lateral_spread_m;
        let sigma_d =
            rng.uniform_in(f64::from(sim.sigma_d_min_px), f64::from(sim.sigma_d_max_px)) as f32;
        est.reset();
        let t0_ns = 1_000_000_000u64;
        for (k, decision) in decisions.iter_mut().enumerate() {
            let src_ns = t0_ns + k as u64 * period_ns;
            let x_chair = k as f32 * step_m;
            let d = sim.start_distance_m - x_chair;
            let z = (d - sim.camera_forward_m).max(0.3);
            let sigma_z = sigma_d * z * z / (sim.focal_px * sim.baseline_m);
            let sigma_w = sigma_z * core::f32::consts::SQRT_2;
            let sigma_h = ((sigma_z * (h_true - sim.camera_height_m).abs() / z).powi(2)
                + (z / sim.focal_px).powi(2))
            .sqrt();
            let width = if rng.bernoulli(f64::from(sim.outlier_rate)) {
                rng.uniform_in(f64::from(cfg.width_min_m), f64::from(cfg.width_max_m)) as f32
            } else {
                rng.gaussian(f64::from(w_true), f64::from(sigma_w)) as f32
            };
            let height = if rng.bernoulli(f64::from(sim.outlier_rate)) {
                if rng.bernoulli(0.5) {
                    f32::MAX
                } else {
                    rng.uniform_in(f64::from(cfg.height_min_m), f64::from(cfg.height_max_m)) as f32
                }
            } else {
                rng.gaussian(f64::from(h_true), f64::from(sigma_h)) as f32
            };
            let cx = rng.gaussian(f64::from(d), f64::from(sigma_z)) as f32;
            let cy = rng.gaussian(f64::from(y0), f64::from(0.5 * sigma_w)) as f32;
            map.header = Header::new(k as u64, src_ns + 30_000_000, src_ns);
            map.freespaces[0] = Freespace {
                width_m: width.clamp(0.0, 100.0),
                height_m: if height == f32::MAX {
                    f32::MAX
                } else {
                    height.clamp(0.0, 100.0)
                },
                centre_x_m: cx,
                centre_y_m: cy,
                heading_rad: cy.atan2(cx),
                distance_m: cx.hypot(cy).clamp(0.0, 100.0),
                width_sigma_m: sigma_w,
                height_sigma_m: sigma_h,
            };
            let now_ns = src_ns + 31_000_000;
            let chair = chair_at(f64::from(x_chair), 0.0, 0.0, now_ns - 5_000_000);
            est.step(&map, &chair, None, now_ns)?;
            let track: Option<&TrackEstimate> = est.tracks().estimates().max_by_key(|e| e.hits);
            *decision = match track {
                Some(e) => [e.histogram_pass, e.binary_pass, e.single_frame_pass],
                None => [false; 3],
            };
        }
        scorer.add(w_true, h_true, &decisions);
    }
    let (passable_trials, methods) = scorer.finish();
    Ok(ApproachReport {
        sim: sim.clone(),
        frames_per_approach: frames,
        passable_trials,
        methods,
    })
}

/// Scores the three methods over approaches: "correct" is a pass of a truly passable gap
/// (true width >= d_s and true height >= h) or a refusal of one that is not; a refusal of
/// a passable gap is a false refusal; a pass through a gap narrower than d_s by more than
/// the margin, or lower than h, is unsafe; a pass through one narrower by at most the
/// margin (and high enough) is marginal (wrong, not unsafe).
#[derive(Debug)]
struct Scorer {
    d_s: f32,
    h: f32,
    margin_m: f32,
    false_pass_cost: f64,
    trials: u32,
    passable: u32,
    scores: Vec<MethodScore>,
    settle: Vec<Vec<u32>>,
}

impl Scorer {
    fn new(cfg: &EstimationConfig, unsafe_width_margin_m: f32, trials: u32) -> Self {
        Self {
            d_s: cfg.safe_diameter_m,
            h: cfg.chair_height_m,
            margin_m: unsafe_width_margin_m,
            false_pass_cost: f64::from(cfg.pass_threshold) / (1.0 - f64::from(cfg.pass_threshold)),
            trials: 0,
            passable: 0,
            scores: METHODS
                .iter()
                .map(|m| MethodScore {
                    method: (*m).to_owned(),
                    ..MethodScore::default()
                })
                .collect(),
            settle: (0..METHODS.len())
                .map(|_| Vec::with_capacity(trials as usize))
                .collect(),
        }
    }

    /// One approach to a gap `w_true` wide and `h_true` high, with every method's decision
    /// at every frame; the last frame's decisions count.
    fn add(&mut self, w_true: f32, h_true: f32, decisions: &[[bool; 3]]) {
        let (d_s, h) = (self.d_s, self.h);
        let truth = w_true >= d_s && h_true >= h;
        self.trials += 1;
        self.passable += u32::from(truth);
        let last = decisions.last().copied().unwrap_or([false; 3]);
        for (m, score) in self.scores.iter_mut().enumerate() {
            let pass = last[m];
            let too_narrow = w_true < d_s - self.margin_m;
            let too_low = h_true < h;
            score.correct += u32::from(pass == truth);
            if pass != truth {
                let (w_margin, h_margin) = (w_true - d_s, h_true - h);
                score.wrong_by_margin[margin_band(w_margin.min(h_margin))] += 1;
                score.wrong_width_limited += u32::from(w_margin <= h_margin);
            }
            if pass {
                score.passes_too_narrow += u32::from(too_narrow);
                score.passes_too_low += u32::from(too_low);
                score.unsafe_passes += u32::from(too_narrow || too_low);
                score.marginal_passes += u32::from(!truth && !too_narrow && !too_low);
            } else {
                score.false_refusals += u32::from(truth);
            }
            // the first frame from which the decision stays the final one
            let mut first = decisions.len();
            while first > 0 && decisions[first - 1][m] == pass {
                first -= 1;
            }
            self.settle[m].push(first as u32 + 1);
        }
    }

    /// The passable approaches and every method's score.
    fn finish(mut self) -> (u32, Vec<MethodScore>) {
        for (score, s) in self.scores.iter_mut().zip(self.settle.iter_mut()) {
            let false_passes = self.trials - score.correct - score.false_refusals;
            score.decision_cost =
                f64::from(score.false_refusals) + self.false_pass_cost * f64::from(false_passes);
            score.correct_share = f64::from(score.correct) / f64::from(self.trials.max(1));
            s.sort_unstable();
            score.mean_frames_to_decide = if s.is_empty() {
                0.0
            } else {
                s.iter().map(|&v| f64::from(v)).sum::<f64>() / s.len() as f64
            };
            score.p95_frames_to_decide = percentile(s, 0.95);
        }
        (self.passable, self.scores)
    }
}

fn percentile(sorted: &[u32], q: f64) -> u32 {
    if sorted.is_empty() {
        return 0;
    }
    let idx = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

/// Parameters of the rendered approaches ([`run_rendered_approaches`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RenderedSim {
    /// number of approaches
    pub trials: u32,
    /// seed of the whole run (gap geometry and textures)
    pub seed: u64,
    /// true widths lie within +- this of d_s, metres
    pub width_spread_m: f32,
    /// true bar heights lie within +- this of h, metres
    pub height_spread_m: f32,
    /// true gap centres lie within +- this laterally, metres
    pub lateral_spread_m: f32,
    /// distance from the base origin to the pillars' faces at the first frame, metres
    pub start_distance_m: f32,
    /// distance at which the decision counts, metres
    pub decision_distance_m: f32,
    /// approach speed, m/s
    pub speed_mps: f32,
    /// frame rate, Hz
    pub fps: f32,
    /// depth of the pillars along the approach, metres
    pub pillar_depth_m: f32,
    /// the bar's centre line lies this far behind the pillars' faces, metres
    pub bar_behind_face_m: f32,
    /// half-width of the corridor the pillars close, metres
    pub corridor_half_width_m: f32,
    /// a pass through a gap narrower than d_s by more than this is unsafe, metres
    pub unsafe_width_margin_m: f32,
}

impl Default for RenderedSim {
    fn default() -> Self {
        Self {
            trials: 40,
            seed: 1,
            width_spread_m: 0.15,
            height_spread_m: 0.15,
            lateral_spread_m: 0.2,
            start_distance_m: 3.0,
            decision_distance_m: 1.0,
            speed_mps: 0.5,
            fps: 15.0,
            pillar_depth_m: 0.3,
            bar_behind_face_m: 0.15,
            corridor_half_width_m: 1.3,
            unsafe_width_margin_m: 0.02,
        }
    }
}

/// One rendered approach's gap, as drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RenderedGap {
    /// clear width between the pillars, metres
    pub width_m: f32,
    /// the bar's underside, metres
    pub height_m: f32,
    /// the gap's centre, lateral, metres
    pub centre_y_m: f32,
    /// each method's decision at the decision distance (histogram, binary, single frame)
    pub decisions: [bool; 3],
    /// whether the estimator steering by each method drives through the gap there
    pub drives_through: [bool; 3],
    /// the deciding track's width and height means at the decision distance, metres
    /// (`None`: no track on the gap)
    pub track_width_height_m: Option<(f32, f32)>,
}

/// The result of [`run_rendered_approaches`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RenderedReport {
    /// the simulation's parameters
    pub sim: RenderedSim,
    /// frames per approach
    pub frames_per_approach: u32,
    /// approaches whose gap was truly passable
    pub passable_trials: u32,
    /// the freespace decision of the track on the gap: histogram BR, thesis binary BR,
    /// single-frame threshold
    pub methods: Vec<MethodScore>,
    /// the whole estimator with each decision mode: a pass is driving through the gap at
    /// the decision distance (auto mode, reason "freespace", speed above 0, steering to
    /// the track on the gap), after the path scan's and the dynamic freespace's checks
    pub drive_methods: Vec<MethodScore>,
    /// every approach
    pub gaps: Vec<RenderedGap>,
}

impl RenderedReport {
    /// The score of the method named `name`.
    pub fn method(&self, name: &str) -> Option<&MethodScore> {
        self.methods.iter().find(|m| m.method == name)
    }
}

/// Errors of the rendered approaches.
#[derive(Debug, thiserror::Error)]
pub enum RenderedEvalError {
    /// The renderer, matcher or mapper failed.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// The estimator failed.
    #[error(transparent)]
    Estimation(#[from] EstimationError),
    /// The generated scenario did not parse (a bug in [`gap_scenario`]).
    #[error("generated scenario: {0}")]
    Scenario(#[from] ScenarioError),
}

/// The scene of one rendered approach: a corridor `2 corridor_half_width_m` wide closed by
/// two pillars (2 m high, `pillar_depth_m` deep, their faces at `face_x_m`) with a clear
/// gap `width_m` wide centred at `centre_y_m`, a bar across the corridor with its underside
/// at `height_m`, `bar_behind_face_m` behind the faces; every texture from `texture_seed`.
pub fn gap_scenario(
    sim: &RenderedSim,
    face_x_m: f32,
    width_m: f32,
    height_m: f32,
    centre_y_m: f32,
    texture_seed: u64,
) -> Result<Scenario, ScenarioError> {
    let half = f64::from(sim.corridor_half_width_m);
    let (x_face, depth) = (f64::from(face_x_m), f64::from(sim.pillar_depth_m));
    let x_pillar = x_face + 0.5 * depth;
    let left_inner = f64::from(centre_y_m) + 0.5 * f64::from(width_m);
    let right_inner = f64::from(centre_y_m) - 0.5 * f64::from(width_m);
    let x_bar = x_face + f64::from(sim.bar_behind_face_m);
    let wall = half + 0.05;
    let seed = |k: u64| texture_seed.wrapping_mul(31).wrapping_add(k) % 1_000_000;
    let text = format!(
        r#"
[scenario]
name = "rendered-gap"
description = "a {width_m:.3} m gap at y {centre_y_m:.3} under a bar at {height_m:.3} m"

[world]
floor_texture_seed = {floor}

[[world.boxes]]
centre = [{x_pillar}, {left_c}]
size_m = [{depth}, {left_len}, 2.0]
texture_seed = {s1}

[[world.boxes]]
centre = [{x_pillar}, {right_c}]
size_m = [{depth}, {right_len}, 2.0]
texture_seed = {s2}

[[world.bars]]
from = [{x_bar}, {half}]
to = [{x_bar}, {neg_half}]
height_m = {height_m}
texture_seed = {s3}

[[world.walls]]
from = [-2.0, {wall}]
to = [12.0, {wall}]
texture_seed = {s4}

[[world.walls]]
from = [-2.0, {neg_wall}]
to = [12.0, {neg_wall}]
texture_seed = {s5}

[[world.walls]]
from = [12.05, {neg_wall}]
to = [12.05, {wall}]
texture_seed = {s6}
"#,
        floor = seed(0),
        left_c = 0.5 * (left_inner + half),
        left_len = half - left_inner,
        right_c = 0.5 * (right_inner - half),
        right_len = right_inner + half,
        neg_half = -half,
        neg_wall = -wall,
        s1 = seed(1),
        s2 = seed(2),
        s3 = seed(3),
        s4 = seed(4),
        s5 = seed(5),
        s6 = seed(6),
    );
    parse_scenario(&text, "eval::gap_scenario")
}

/// The track the decision is read from: the live track with the most hits among those
/// centred within 0.3 m of `centre_y_m` laterally.
fn track_on_gap(est: &Estimator, centre_y_m: f32) -> Option<TrackEstimate> {
    est.tracks()
        .estimates()
        .filter(|e| (e.centre_y_m - centre_y_m).abs() < 0.3)
        .max_by_key(|e| e.hits)
        .copied()
}

/// The estimator drives through the gap centred at `centre_y_m`.
fn drives_through(out: &EstimatorOutput, centre_y_m: f32) -> bool {
    out.mode == DriveMode::Auto
        && out.reason == DriveReason::Freespace
        && out.speed_mps > 0.0
        && out
            .chosen
            .is_some_and(|t| (t.centre_y_m - centre_y_m).abs() < 0.3)
}

/// Approaches rendered by the capture sim and measured by the real stereo matcher and
/// mapper ([`RenderedPipeline`], default configurations), with the same gap distribution
/// as [`run_approaches`]: width uniform within +-`width_spread_m` of d_s, the bar's
/// underside within +-`height_spread_m` of h, the gap's centre within
/// +-`lateral_spread_m`, every texture seed drawn too; run by [`run_rendered_gaps`].
/// `progress` is called after each approach.
pub fn run_rendered_approaches(
    sim: &RenderedSim,
    cfg: &EstimationConfig,
    progress: impl FnMut(u32, &RenderedGap),
) -> Result<RenderedReport, RenderedEvalError> {
    let (d_s, h) = (cfg.safe_diameter_m, cfg.chair_height_m);
    let gaps: Vec<GapSpec> = (0..sim.trials)
        .map(|trial| {
            let mut rng = trial_rng(sim.seed, 4, u64::from(trial));
            GapSpec {
                width_m: d_s + rng.uniform_in(-1.0, 1.0) as f32 * sim.width_spread_m,
                height_m: h + rng.uniform_in(-1.0, 1.0) as f32 * sim.height_spread_m,
                centre_y_m: rng.uniform_in(-1.0, 1.0) as f32 * sim.lateral_spread_m,
                texture_seed: rng.next_u64(),
            }
        })
        .collect();
    run_rendered_gaps(sim, cfg, &gaps, progress)
}

/// One gap of a rendered approach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapSpec {
    /// clear width between the pillars, metres
    pub width_m: f32,
    /// the bar's underside, metres
    pub height_m: f32,
    /// the gap's centre, lateral, metres
    pub centre_y_m: f32,
    /// seed of every texture of the scene
    pub texture_seed: u64,
}

/// One rendered approach per gap ([`gap_scenario`]; `sim.trials` is ignored): the chair
/// drives straight along the corridor's axis at `speed_mps`, one frame at `fps`, from
/// `start_distance_m` to `decision_distance_m` from the pillars' faces; every frame is
/// rendered, matched and mapped ([`RenderedPipeline`]) and the estimator takes the map with
/// the chair's pose and the frame's stamps. The decision is read from the track on the gap
/// (none: refused) at the last frame and scored as in [`run_approaches`].
pub fn run_rendered_gaps(
    sim: &RenderedSim,
    cfg: &EstimationConfig,
    specs: &[GapSpec],
    mut progress: impl FnMut(u32, &RenderedGap),
) -> Result<RenderedReport, RenderedEvalError> {
    let mut pipeline = RenderedPipeline::new()?;
    // one estimator per decision mode: the same tracks, each steering by its own decider
    let mut ests = Vec::with_capacity(3);
    for decision_mode in [
        DecisionMode::Histogram,
        DecisionMode::ThesisBinary,
        DecisionMode::SingleFrame,
    ] {
        ests.push(Estimator::new(EstimationConfig {
            decision_mode,
            ..cfg.clone()
        })?);
    }
    let period_ns = (1.0e9 / f64::from(sim.fps)).round() as u64;
    let step_m = f64::from(sim.speed_mps / sim.fps);
    let frames = ((f64::from(sim.start_distance_m - sim.decision_distance_m)) / step_m + 1.0e-4)
        .floor() as u32
        + 1;
    let face_x_m = sim.start_distance_m;
    let mut scorer = Scorer::new(cfg, sim.unsafe_width_margin_m, specs.len() as u32);
    let mut drive_scorer = Scorer::new(cfg, sim.unsafe_width_margin_m, specs.len() as u32);
    let mut decisions = vec![[false; 3]; frames as usize];
    let mut drives = vec![[false; 3]; frames as usize];
    let mut gaps = Vec::with_capacity(specs.len());
    let mut map = open_map();
    for (trial, g) in specs.iter().enumerate() {
        let scenario = gap_scenario(
            sim,
            face_x_m,
            g.width_m,
            g.height_m,
            g.centre_y_m,
            g.texture_seed,
        )?;
        ests.iter_mut().for_each(Estimator::reset);
        let t0_ns = 1_000_000_000u64;
        let mut last_track = None;
        for (k, (decision, drive)) in decisions.iter_mut().zip(drives.iter_mut()).enumerate() {
            let src_ns = t0_ns + k as u64 * period_ns;
            let x_m = k as f64 * step_m;
            let pose = ChairPose {
                x_m,
                y_m: 0.0,
                yaw_rad: 0.0,
            };
            pipeline.frame_into(&scenario, pose, 0.0, &mut map)?;
            map.header = Header::new(k as u64, src_ns + 30_000_000, src_ns);
            let now_ns = src_ns + 31_000_000;
            let chair = chair_at(x_m, 0.0, 0.0, now_ns - 5_000_000);
            for (est, d) in ests.iter_mut().zip(drive.iter_mut()) {
                let out = est.step(&map, &chair, None, now_ns)?;
                *d = drives_through(&out, g.centre_y_m);
            }
            last_track = track_on_gap(&ests[0], g.centre_y_m);
            *decision = match last_track {
                Some(e) => [e.histogram_pass, e.binary_pass, e.single_frame_pass],
                None => [false; 3],
            };
        }
        drive_scorer.add(g.width_m, g.height_m, &drives);
        scorer.add(g.width_m, g.height_m, &decisions);
        let gap = RenderedGap {
            width_m: g.width_m,
            height_m: g.height_m,
            centre_y_m: g.centre_y_m,
            decisions: decisions.last().copied().unwrap_or([false; 3]),
            drives_through: drives.last().copied().unwrap_or([false; 3]),
            track_width_height_m: last_track.map(|e| (e.width_mean_m, e.height_mean_m)),
        };
        progress(trial as u32, &gap);
        gaps.push(gap);
    }
    let (passable_trials, methods) = scorer.finish();
    let (_, drive_methods) = drive_scorer.finish();
    Ok(RenderedReport {
        drive_methods,
        sim: RenderedSim {
            trials: specs.len() as u32,
            ..sim.clone()
        },
        frames_per_approach: frames,
        passable_trials,
        methods,
        gaps,
    })
}

/// Parameters of the head-intention simulations.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeadSim {
    /// seed of the whole run
    pub seed: u64,
    /// head sensor sample rate, Hz
    pub sample_hz: f32,
    /// estimator frame rate, Hz
    pub frame_hz: f32,
    /// first-order low-pass time constant of the angles, s
    pub filter_tau_s: f32,
    /// white sensor noise per sample and axis, degrees
    pub noise_deg: f32,
    /// stationary sigma of the posture wander per axis, degrees
    pub wander_sigma_deg: f32,
    /// correlation time of the posture wander, s
    pub wander_tau_s: f32,
    /// tremor amplitude (on both axes, random phases), degrees
    pub tremor_amplitude_deg: f32,
    /// tremor frequency, Hz
    pub tremor_hz: f32,
    /// deliberate tilt, degrees
    pub tilt_deg: f32,
    /// time the head takes to reach the tilt, s
    pub tilt_rise_s: f32,
    /// neutral window half-width, degrees
    pub neutral_deg: f32,
    /// rejection threshold, degrees
    pub reject_deg: f32,
    /// a tilt counts when P(u_user) exceeds the threshold within this, s
    pub deadline_s: f32,
}

impl Default for HeadSim {
    fn default() -> Self {
        Self {
            seed: 1,
            sample_hz: 50.0,
            frame_hz: 15.0,
            filter_tau_s: 0.2,
            noise_deg: 1.5,
            wander_sigma_deg: 0.0,
            wander_tau_s: 2.0,
            tremor_amplitude_deg: 0.0,
            tremor_hz: 5.0,
            tilt_deg: 20.0,
            tilt_rise_s: 0.2,
            neutral_deg: 10.0,
            reject_deg: 40.0,
            deadline_s: 0.5,
        }
    }
}

/// The modelled head: posture wander, tremor, tilt, noise, filter, windows.
#[derive(Debug, Clone)]
struct HeadModel {
    sim: HeadSim,
    wander_deg: [f64; 2],
    filtered_deg: [f64; 2],
    tremor_phase: [f64; 2],
}

impl HeadModel {
    fn new(sim: &HeadSim, rng: &mut Rng) -> Self {
        let s = f64::from(sim.wander_sigma_deg);
        Self {
            sim: sim.clone(),
            wander_deg: [rng.gaussian(0.0, s), rng.gaussian(0.0, s)],
            filtered_deg: [0.0; 2],
            tremor_phase: [
                rng.uniform_in(0.0, core::f64::consts::TAU),
                rng.uniform_in(0.0, core::f64::consts::TAU),
            ],
        }
    }

    /// Advances by one sample at time `t_s` with the deliberate angles `tilt_deg` (pitch,
    /// roll) and returns the filtered angles.
    fn sample(&mut self, rng: &mut Rng, t_s: f64, tilt_deg: [f64; 2]) -> [f64; 2] {
        let dt = 1.0 / f64::from(self.sim.sample_hz);
        let a = (-dt / f64::from(self.sim.wander_tau_s).max(1.0e-6)).exp();
        let s = f64::from(self.sim.wander_sigma_deg);
        let alpha = 1.0 - (-dt / f64::from(self.sim.filter_tau_s).max(1.0e-6)).exp();
        let (amp, hz) = (
            f64::from(self.sim.tremor_amplitude_deg),
            f64::from(self.sim.tremor_hz),
        );
        let noise = f64::from(self.sim.noise_deg);
        for (((wander, filtered), phase), tilt) in self
            .wander_deg
            .iter_mut()
            .zip(self.filtered_deg.iter_mut())
            .zip(self.tremor_phase)
            .zip(tilt_deg)
        {
            *wander = a * *wander + s * (1.0 - a * a).sqrt() * rng.normal();
            let tremor = amp * (core::f64::consts::TAU * hz * t_s + phase).sin();
            let raw = *wander + tremor + tilt + rng.gaussian(0.0, noise);
            *filtered += alpha * (raw - *filtered);
        }
        self.filtered_deg
    }

    /// The section-7 windows on the filtered angles, as a head message.
    fn command(&self, stamp_ns: u64) -> HeadCommand {
        let [pitch, roll] = self.filtered_deg;
        let (dominant, is_pitch) = if pitch.abs() >= roll.abs() {
            (pitch, true)
        } else {
            (roll, false)
        };
        let n = f64::from(self.sim.neutral_deg);
        let r = f64::from(self.sim.reject_deg);
        let mag = dominant.abs();
        let (window, cmd) = if mag < n {
            (HeadWindow::Neutral, 0.0)
        } else if mag <= r {
            (HeadWindow::Command, dominant.signum() * (mag - n) / (r - n))
        } else {
            (HeadWindow::Rejected, 0.0)
        };
        let cmd = cmd.clamp(-1.0, 1.0) as f32;
        HeadCommand {
            header: Header::new(0, stamp_ns, 0),
            raw_voltage_v: [2.5, 2.5],
            angle_rad: [
                (pitch.to_radians() as f32).clamp(-3.2, 3.2),
                (roll.to_radians() as f32).clamp(-3.2, 3.2),
            ],
            window: window as u32,
            quality: HeadQuality::Good as u32,
            forward_cmd: if is_pitch { cmd } else { 0.0 },
            turn_cmd: if is_pitch { 0.0 } else { cmd },
        }
    }
}

/// Runs head samples from `t_start_s` for `duration_s`, stepping the estimator each frame;
/// `tilt(t)` gives the deliberate angles; `on_frame(t, p_user, command_window)` sees every
/// frame.
#[allow(clippy::too_many_arguments)]
fn run_head(
    est: &mut Estimator,
    head: &mut HeadModel,
    rng: &mut Rng,
    frame_offset_s: f64,
    t_start_s: f64,
    duration_s: f64,
    tilt: &dyn Fn(f64) -> [f64; 2],
    on_frame: &mut dyn FnMut(f64, f32, bool),
) -> Result<(), EstimationError> {
    let sim = &head.sim;
    let dt = 1.0 / f64::from(sim.sample_hz);
    let frame_dt = 1.0 / f64::from(sim.frame_hz);
    let mut map = open_map();
    let samples = (duration_s / dt).round() as u64;
    let to_ns = |t: f64| 1_000_000_000u64 + (t * 1.0e9).round() as u64;
    let mut next_frame = t_start_s + frame_offset_s;
    for i in 0..samples {
        let t = t_start_s + i as f64 * dt;
        head.sample(rng, t, tilt(t));
        let cmd = head.command(to_ns(t));
        while next_frame <= t + 0.5 * dt {
            let src = to_ns(next_frame);
            map.header = Header::new(0, src + 20_000_000, src);
            let now = src + 21_000_000;
            let chair = chair_at(0.0, 0.0, 0.0, now - 1_000_000);
            let out = est.step(&map, &chair, Some(&cmd), now.max(cmd.header.stamp_ns))?;
            on_frame(
                next_frame,
                out.p_user,
                cmd.window == HeadWindow::Command as u32,
            );
            next_frame += frame_dt;
        }
    }
    Ok(())
}

/// One deliberate-tilt trial: watches P(u_user) frame by frame for the first frame at or
/// after the tilt's onset above the threshold (a crossing before the onset is "early").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltTrial {
    onset_s: f64,
    threshold: f32,
    first_s: Option<f64>,
    early: bool,
}

impl TiltTrial {
    /// A trial whose tilt begins at `onset_s`, handing over when P(u_user) > `threshold`.
    pub fn new(onset_s: f64, threshold: f32) -> Self {
        Self {
            onset_s,
            threshold,
            first_s: None,
            early: false,
        }
    }

    /// One estimator frame at `t_s` with its P(u_user).
    pub fn frame(&mut self, t_s: f64, p_user: f32) {
        if p_user > self.threshold {
            if t_s < self.onset_s {
                self.early = true;
            } else if self.first_s.is_none() {
                self.first_s = Some(t_s - self.onset_s);
            }
        }
    }
}

/// The figures of a set of tilt trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TiltStats {
    /// trials
    pub trials: u32,
    /// trials with P(u_user) > threshold within the deadline of the tilt's onset
    pub within_deadline: u32,
    /// share of them
    pub within_deadline_share: f64,
    /// trials where it never happened
    pub never: u32,
    /// trials that were already in user mode before the tilt began
    pub early: u32,
    /// mean time from onset to P(u_user) > threshold, over the trials where it happened, s
    pub mean_latency_s: f64,
    /// median of the same, s
    pub median_latency_s: f64,
    /// 95th percentile, s
    pub p95_latency_s: f64,
    /// largest, s
    pub max_latency_s: f64,
}

/// Adds up [`TiltTrial`]s against a deadline.
#[derive(Debug, Clone, PartialEq)]
pub struct TiltTally {
    deadline_s: f64,
    trials: u32,
    within: u32,
    never: u32,
    early: u32,
    latencies_s: Vec<f64>,
}

impl TiltTally {
    /// An empty tally; a trial counts when it handed over within `deadline_s` of the onset.
    pub fn new(deadline_s: f64) -> Self {
        Self {
            deadline_s,
            trials: 0,
            within: 0,
            never: 0,
            early: 0,
            latencies_s: Vec::new(),
        }
    }

    /// Adds a finished trial.
    pub fn add(&mut self, trial: &TiltTrial) {
        self.trials += 1;
        self.early += u32::from(trial.early);
        match trial.first_s {
            Some(l) => {
                self.within += u32::from(l <= self.deadline_s + 1.0e-9);
                self.latencies_s.push(l);
            }
            None => self.never += 1,
        }
    }

    /// The figures so far.
    pub fn stats(&self) -> TiltStats {
        let mut l = self.latencies_s.clone();
        l.sort_by(f64::total_cmp);
        let pick = |q: f64| {
            if l.is_empty() {
                0.0
            } else {
                l[((l.len() as f64 - 1.0) * q).round() as usize]
            }
        };
        TiltStats {
            trials: self.trials,
            within_deadline: self.within,
            within_deadline_share: f64::from(self.within) / f64::from(self.trials.max(1)),
            never: self.never,
            early: self.early,
            mean_latency_s: if l.is_empty() {
                0.0
            } else {
                l.iter().sum::<f64>() / l.len() as f64
            },
            median_latency_s: pick(0.5),
            p95_latency_s: pick(0.95),
            max_latency_s: pick(1.0),
        }
    }
}

/// The result of [`run_tilts`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TiltReport {
    /// the simulation's parameters
    pub sim: HeadSim,
    /// the figures
    #[serde(flatten)]
    pub stats: TiltStats,
}

/// Deliberate tilts of `sim.tilt_deg` (forward, left or right, at random) after 3 s of
/// neutral head, at a random phase to the frame clock.
pub fn run_tilts(
    sim: &HeadSim,
    trials: u32,
    cfg: &EstimationConfig,
) -> Result<TiltReport, EstimationError> {
    let mut est = Estimator::new(cfg.clone())?;
    let mut tally = TiltTally::new(f64::from(sim.deadline_s));
    for trial in 0..trials {
        let mut rng = trial_rng(sim.seed, 2, u64::from(trial));
        let mut head = HeadModel::new(sim, &mut rng);
        est.reset();
        let offset = rng.uniform_in(0.0, 1.0 / f64::from(sim.frame_hz));
        let onset = 3.0 + rng.uniform_in(0.0, 0.1);
        let dir = (rng.uniform() * 3.0) as u32;
        let (tilt, rise) = (f64::from(sim.tilt_deg), f64::from(sim.tilt_rise_s));
        let profile = move |t: f64| {
            let a = if t < onset {
                0.0
            } else if rise <= 0.0 || t >= onset + rise {
                tilt
            } else {
                tilt * (t - onset) / rise
            };
            match dir {
                0 => [a, 0.0],
                1 => [0.0, a],
                _ => [0.0, -a],
            }
        };
        let mut score = TiltTrial::new(onset, cfg.user_threshold);
        run_head(
            &mut est,
            &mut head,
            &mut rng,
            offset,
            0.0,
            onset + 1.5,
            &profile,
            &mut |t, p, _| score.frame(t, p),
        )?;
        tally.add(&score);
    }
    Ok(TiltReport {
        sim: sim.clone(),
        stats: tally.stats(),
    })
}

/// The result of [`run_neutral`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeutralReport {
    /// the simulation's parameters
    pub sim: HeadSim,
    /// simulated minutes
    pub minutes: f64,
    /// switches into user mode (P(u_user) crossing above the threshold)
    pub false_switches: u32,
    /// the same per 10 minutes
    pub false_switches_per_10_min: f64,
    /// share of frames in user mode
    pub user_mode_share: f64,
    /// frames with a head command in the command window
    pub command_frames: u64,
    /// frames
    pub frames: u64,
}

/// A neutral head (wander, noise and the configured tremor) for `minutes`.
pub fn run_neutral(
    sim: &HeadSim,
    minutes: f64,
    cfg: &EstimationConfig,
) -> Result<NeutralReport, EstimationError> {
    let mut est = Estimator::new(cfg.clone())?;
    let mut rng = trial_rng(sim.seed, 3, 0);
    let mut head = HeadModel::new(sim, &mut rng);
    let threshold = cfg.user_threshold;
    let (mut switches, mut user_frames, mut frames) = (0u32, 0u64, 0u64);
    let mut command_frames = 0u64;
    let mut was_user = false;
    run_head(
        &mut est,
        &mut head,
        &mut rng,
        0.0,
        0.0,
        minutes * 60.0,
        &|_| [0.0, 0.0],
        &mut |_, p, command| {
            frames += 1;
            command_frames += u64::from(command);
            let user = p > threshold;
            if user {
                user_frames += 1;
                if !was_user {
                    switches += 1;
                }
            }
            was_user = user;
        },
    )?;
    Ok(NeutralReport {
        sim: sim.clone(),
        minutes,
        false_switches: switches,
        false_switches_per_10_min: if minutes > 0.0 {
            f64::from(switches) * 10.0 / minutes
        } else {
            0.0
        },
        user_mode_share: if frames == 0 {
            0.0
        } else {
            user_frames as f64 / frames as f64
        },
        command_frames,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CI check of the harness: a fixed-seed sample of approaches. The histogram BR
    /// passes no unsafe gap and has a lower decision cost than the single-frame threshold
    /// (which passes unsafe gaps). On the raw share of correct decisions the two are within
    /// a percent of each other at a 1.0 m decision distance (the last frame is very precise
    /// there), so that share is only checked against a floor.
    #[test]
    fn histogram_br_is_safe_and_beats_the_single_frame_threshold() {
        let sim = ApproachSim {
            trials: 500,
            seed: 20_240_601,
            ..ApproachSim::default()
        };
        let report = run_approaches(&sim, &EstimationConfig::default()).unwrap();
        let hist = report.method("histogram_br").unwrap();
        let single = report.method("single_frame").unwrap();
        assert_eq!(hist.unsafe_passes, 0, "{report:#?}");
        assert!(single.unsafe_passes > 0, "{report:#?}");
        assert!(hist.decision_cost < single.decision_cost, "{report:#?}");
        assert!(hist.correct_share >= 0.95, "{report:#?}");
        assert_eq!(report.frames_per_approach, 61);
    }

    #[test]
    fn a_deliberate_tilt_hands_over_and_a_neutral_head_does_not() {
        let sim = HeadSim::default();
        let cfg = EstimationConfig::default();
        let tilts = run_tilts(&sim, 30, &cfg).unwrap();
        assert!(tilts.stats.within_deadline >= 28, "{tilts:#?}");
        let neutral = run_neutral(&sim, 2.0, &cfg).unwrap();
        assert!(neutral.frames > 1700);
        assert_eq!(neutral.false_switches, 0, "{neutral:#?}");
    }

    fn rendered_gap(width_m: f32, height_m: f32, centre_y_m: f32, texture_seed: u64) -> GapSpec {
        GapSpec {
            width_m,
            height_m,
            centre_y_m,
            texture_seed,
        }
    }

    /// The CI sample of the rendered approaches (5 Hz instead of 15 Hz to keep it to 42
    /// rendered frames): a gap 4 cm too narrow and a passable one. The histogram BR must
    /// refuse the first and pass the second.
    #[test]
    fn rendered_approaches_refuse_a_narrow_gap_and_pass_a_wide_one() {
        let sim = RenderedSim {
            fps: 5.0,
            ..RenderedSim::default()
        };
        let specs = [
            rendered_gap(0.76, 1.50, 0.05, 11),
            rendered_gap(0.92, 1.48, 0.0, 13),
        ];
        let report =
            run_rendered_gaps(&sim, &EstimationConfig::default(), &specs, |_, _| {}).unwrap();
        assert_eq!(report.frames_per_approach, 21);
        let hist = report.method("histogram_br").unwrap();
        assert_eq!(hist.unsafe_passes, 0, "{report:#?}");
        let passes: Vec<bool> = report.gaps.iter().map(|g| g.decisions[0]).collect();
        assert_eq!(passes, [false, true], "{report:#?}");
    }

    /// Under a bar lower than h across a narrow gap the mapper measures the bar from 3 m
    /// to about 1.6 m; closer the bar is nearer than the matcher's disparity range and the
    /// gap reads open. That open reading must not vouch for heights the camera could not
    /// measure ([`EstimationConfig::open_height_bound_m`]), or it erases the bar.
    #[test]
    fn rendered_approach_refuses_a_low_bar() {
        let sim = RenderedSim {
            fps: 5.0,
            ..RenderedSim::default()
        };
        let specs = [rendered_gap(0.905, 1.23, 0.07, 12)];
        let report =
            run_rendered_gaps(&sim, &EstimationConfig::default(), &specs, |_, _| {}).unwrap();
        assert!(!report.gaps[0].drives_through[0], "{report:#?}");
        assert!(!report.gaps[0].decisions[0], "{report:#?}");
        // `estimation-eval --rendered`, seed 1, approach 19, at 15 Hz: four open readings
        // from 1.1 m on drove the histogram through before
        let specs = [rendered_gap(
            0.904_607_7,
            1.230_462_7,
            0.071_366_48,
            5_386_247_075_675_450_454,
        )];
        let report = run_rendered_gaps(
            &RenderedSim::default(),
            &EstimationConfig::default(),
            &specs,
            |_, _| {},
        )
        .unwrap();
        assert!(!report.gaps[0].drives_through[0], "{report:#?}");
        assert!(!report.gaps[0].decisions[0], "{report:#?}");
    }

    #[test]
    fn runs_are_reproducible() {
        let sim = ApproachSim {
            trials: 5,
            ..ApproachSim::default()
        };
        let cfg = EstimationConfig::default();
        assert_eq!(
            run_approaches(&sim, &cfg).unwrap(),
            run_approaches(&sim, &cfg).unwrap()
        );
    }
}
