//! Freespace tracks (`algorithms.md` section 5): each frame's freespaces are associated to
//! tracks by centre position after moving the previous estimates by the chair's own motion,
//! and every track runs a width and a height histogram filter, the thesis-parity binary
//! filter and the single-frame verdict side by side.
//!
//! - Ego-motion: [`EgoMotion`] is the new `base` pose in the old `base` frame, from two
//!   odometry poses ([`EgoMotion::between`]) or given directly; a point moves as
//!   `p_in_new = new_from_old * p_in_old`.
//! - Association: greedy nearest pair first (centre distance after ego-motion), each pair
//!   within the gate `gate_m`; a measurement left over starts a track in a free slot (or in
//!   the slot of the longest-unseen track, if every slot is taken and one was missed this
//!   frame), a track unseen for more than `max_missed_frames` frames is retired.
//! - Heights: a measured height is a Gaussian measurement; an open gap (`height_m ==
//!   f32::MAX`) is the censored measurement "at least `EstimationConfig::open_height_bound_m`
//!   at this mouth distance": at least the top of the grid when the camera sees that high
//!   over the mouth, otherwise only as high as the camera can see there, because a bar out of
//!   view is not proof of an open gap.
//!
//! The table has a fixed capacity; every filter is allocated in [`TrackTable::new`].

use ipc_types::{ChairState, Freespace};
use nalgebra::{Isometry2, Point2, Vector2};
use serde::Serialize;

use crate::binary::{BinaryPassFilter, BinarySensorTable};
use crate::config::{DecisionMode, EstimationConfig};
use crate::histogram::{FilterError, HistogramFilter};

/// The chair's own motion between two frames: the new `base` pose in the old `base` frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EgoMotion {
    /// forward displacement in the old `base`, metres
    pub dx_m: f64,
    /// leftward displacement in the old `base`, metres
    pub dy_m: f64,
    /// yaw change, radians (left positive)
    pub dyaw_rad: f64,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle_rad(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    let mut r = a.rem_euclid(two_pi);
    if r > core::f64::consts::PI {
        r -= two_pi;
    }
    r
}

impl EgoMotion {
    /// The motion from the odometry pose of `prev` to that of `cur` (world frame poses).
    pub fn between(prev: &ChairState, cur: &ChairState) -> Self {
        Self::from_world_poses(
            (prev.x_m, prev.y_m, prev.yaw_rad),
            (cur.x_m, cur.y_m, cur.yaw_rad),
        )
    }

    /// The motion between two world poses `(x_m, y_m, yaw_rad)`.
    pub fn from_world_poses(prev: (f64, f64, f64), cur: (f64, f64, f64)) -> Self {
        let (dxw, dyw) = (cur.0 - prev.0, cur.1 - prev.1);
        let (s, c) = prev.2.sin_cos();
        Self {
            dx_m: c * dxw + s * dyw,
            dy_m: -s * dxw + c * dyw,
            dyaw_rad: wrap_angle_rad(cur.2 - prev.2),
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.dx_m.is_finite() && self.dy_m.is_finite() && self.dyaw_rad.is_finite()
    }

    /// `new_from_old`: maps a point in the old `base` to the new `base`.
    pub fn new_from_old(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.dx_m, self.dy_m), self.dyaw_rad).inverse()
    }

    /// A point `(x, y)` in the old `base`, in the new `base`.
    pub fn move_point(&self, x_m: f32, y_m: f32) -> (f32, f32) {
        let p = self.new_from_old() * Point2::new(f64::from(x_m), f64::from(y_m));
        (p.x as f32, p.y as f32)
    }
}

/// What one track knows, as plain numbers (a copy; no references into the table).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrackEstimate {
    /// track id (unique within an estimator's life)
    pub id: u32,
    /// centre x in the current `base`, metres
    pub centre_x_m: f32,
    /// centre y in the current `base`, metres
    pub centre_y_m: f32,
    /// heading to the centre, radians
    pub heading_rad: f32,
    /// distance to the mouth at the last measurement, moved by the ego-motion since, metres
    pub distance_m: f32,
    /// posterior mean width, metres
    pub width_mean_m: f32,
    /// MAP width, metres
    pub width_map_m: f32,
    /// posterior mean height, metres
    pub height_mean_m: f32,
    /// MAP height, metres
    pub height_map_m: f32,
    /// P(width >= d_s)
    pub p_width: f32,
    /// P(height >= h)
    pub p_height: f32,
    /// P(pass) = P(width >= d_s) P(height >= h)
    pub p_pass: f32,
    /// histogram decision with hysteresis
    pub histogram_pass: bool,
    /// thesis parity: binary posterior
    pub binary_posterior: f32,
    /// thesis parity: P_av
    pub binary_average: f32,
    /// thesis parity: P_av > threshold
    pub binary_pass: bool,
    /// the last frame's measured width and height say passable
    pub single_frame_pass: bool,
    /// frames with a measurement
    pub hits: u32,
    /// frames without a measurement since the last one
    pub misses: u32,
}

impl TrackEstimate {
    /// The verdict of the given decision mode.
    pub fn passes(&self, mode: DecisionMode) -> bool {
        match mode {
            DecisionMode::Histogram => self.histogram_pass,
            DecisionMode::ThesisBinary => self.binary_pass,
            DecisionMode::SingleFrame => self.single_frame_pass,
        }
    }

    /// The probability of passing that goes with the given decision mode.
    pub fn p_pass_for(&self, mode: DecisionMode) -> f32 {
        match mode {
            DecisionMode::Histogram => self.p_pass,
            DecisionMode::ThesisBinary => self.binary_average,
            DecisionMode::SingleFrame => {
                if self.single_frame_pass {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// One freespace track: its filters and the last estimate.
#[derive(Debug, Clone)]
struct Track {
    live: bool,
    width: HistogramFilter,
    height: HistogramFilter,
    binary: BinaryPassFilter,
    est: TrackEstimate,
}

/// A freespace message's fields, checked finite before anything is touched.
fn check_freespace(f: &Freespace) -> Result<(), FilterError> {
    for (what, v) in [
        ("freespace width_m", f.width_m),
        ("freespace centre_x_m", f.centre_x_m),
        ("freespace centre_y_m", f.centre_y_m),
        ("freespace distance_m", f.distance_m),
        ("freespace width_sigma_m", f.width_sigma_m),
        ("freespace height_sigma_m", f.height_sigma_m),
    ] {
        if !v.is_finite() {
            return Err(FilterError::NotFinite {
                what,
                value: f64::from(v),
            });
        }
    }
    if f.height_m != f32::MAX && !f.height_m.is_finite() {
        return Err(FilterError::NotFinite {
            what: "freespace height_m",
            value: f64::from(f.height_m),
        });
    }
    Ok(())
}

/// The fixed-capacity table of freespace tracks.
#[derive(Debug, Clone)]
pub struct TrackTable {
    tracks: Vec<Track>,
    next_id: u32,
    /// per track slot: index of the measurement it took this frame
    matched_meas: Vec<Option<usize>>,
}

impl TrackTable {
    /// A table with `cfg.max_tracks` slots, every filter allocated.
    pub fn new(cfg: &EstimationConfig) -> Result<Self, FilterError> {
        let mut tracks = Vec::with_capacity(cfg.max_tracks);
        for _ in 0..cfg.max_tracks {
            tracks.push(Track {
                live: false,
                width: HistogramFilter::new(cfg.width_min_m, cfg.width_max_m, cfg.width_step_m)?,
                height: HistogramFilter::new(
                    cfg.height_min_m,
                    cfg.height_max_m,
                    cfg.height_step_m,
                )?,
                binary: BinaryPassFilter::new(),
                est: TrackEstimate::default(),
            });
        }
        Ok(Self {
            tracks,
            next_id: 0,
            matched_meas: vec![None; cfg.max_tracks],
        })
    }

    /// Retires every track.
    pub fn clear(&mut self) {
        self.tracks.iter_mut().for_each(|t| t.live = false);
    }

    /// Capacity of the table.
    pub fn capacity(&self) -> usize {
        self.tracks.len()
    }

    /// Number of live tracks.
    pub fn live_count(&self) -> usize {
        self.tracks.iter().filter(|t| t.live).count()
    }

    /// The estimates of the live tracks.
    pub fn estimates(&self) -> impl Iterator<Item = &TrackEstimate> + '_ {
        self.tracks.iter().filter(|t| t.live).map(|t| &t.est)
    }

    /// The estimate of the live track with id `id`.
    pub fn get(&self, id: u32) -> Option<&TrackEstimate> {
        self.estimates().find(|e| e.id == id)
    }

    /// The width posterior of the live track `id`.
    pub fn width_posterior(&self, id: u32) -> Option<&[f64]> {
        self.tracks
            .iter()
            .find(|t| t.live && t.est.id == id)
            .map(|t| t.width.belief())
    }

    /// The height posterior of the live track `id`.
    pub fn height_posterior(&self, id: u32) -> Option<&[f64]> {
        self.tracks
            .iter()
            .find(|t| t.live && t.est.id == id)
            .map(|t| t.height.belief())
    }

    /// One frame: move every track by `motion`, predict, associate `freespaces`, update,
    /// start and retire tracks. Every measurement is checked first: one NaN or infinite field
    /// rejects the whole frame with an error and leaves the table as it was.
    pub fn step(
        &mut self,
        motion: &EgoMotion,
        freespaces: &[Freespace],
        cfg: &EstimationConfig,
    ) -> Result<(), FilterError> {
        freespaces.iter().try_for_each(check_freespace)?;
        if !motion.is_finite() {
            return Err(FilterError::NotFinite {
                what: "ego-motion",
                value: motion.dx_m + motion.dy_m + motion.dyaw_rad,
            });
        }
        let walk = f64::from(cfg.random_walk_sigma_m);
        for t in self.tracks.iter_mut().filter(|t| t.live) {
            let (x, y) = motion.move_point(t.est.centre_x_m, t.est.centre_y_m);
            let (x0, y0) = (t.est.centre_x_m, t.est.centre_y_m);
            t.est.centre_x_m = x;
            t.est.centre_y_m = y;
            // the mouth distance moves with the centre
            t.est.distance_m = (t.est.distance_m + (x.hypot(y) - x0.hypot(y0))).max(0.0);
            t.est.heading_rad = y.atan2(x);
            t.width.predict_random_walk(walk)?;
            t.height.predict_random_walk(walk)?;
        }
        self.associate(freespaces, cfg);
        let mut taken = [false; ipc_types::MAX_FREESPACES];
        for slot in 0..self.tracks.len() {
            match self.matched_meas[slot] {
                Some(m) => {
                    taken[m] = true;
                    Self::update(&mut self.tracks[slot], &freespaces[m], cfg)?;
                }
                None => {
                    let t = &mut self.tracks[slot];
                    if t.live {
                        t.est.misses = t.est.misses.saturating_add(1);
                        if t.est.misses > cfg.max_missed_frames {
                            t.live = false;
                        }
                    }
                }
            }
        }
        for (m, f) in freespaces.iter().enumerate().take(taken.len()) {
            if taken[m] {
                continue;
            }
            let Some(slot) = self.free_slot() else {
                tracing::debug!(
                    centre_x_m = f.centre_x_m,
                    centre_y_m = f.centre_y_m,
                    "track table full, freespace not tracked this frame"
                );
                continue;
            };
            let id = self.next_id;
            self.next_id = self.next_id.wrapping_add(1);
            let t = &mut self.tracks[slot];
            t.live = true;
            t.width.reset_uniform();
            t.height.reset_uniform();
            t.binary = BinaryPassFilter::new();
            t.est = TrackEstimate {
                id,
                ..TrackEstimate::default()
            };
            Self::update(t, f, cfg)?;
        }
        Ok(())
    }

    /// Greedy association, nearest pair first, within the gate. Fills `matched_meas`.
    fn associate(&mut self, freespaces: &[Freespace], cfg: &EstimationConfig) {
        self.matched_meas.iter_mut().for_each(|m| *m = None);
        let n = freespaces.len().min(ipc_types::MAX_FREESPACES);
        let mut meas_used = [false; ipc_types::MAX_FREESPACES];
        let gate2 = cfg.gate_m * cfg.gate_m;
        loop {
            let mut best: Option<(f32, usize, usize)> = None;
            for (slot, t) in self.tracks.iter().enumerate() {
                if !t.live || self.matched_meas[slot].is_some() {
                    continue;
                }
                for (m, f) in freespaces.iter().enumerate().take(n) {
                    if meas_used[m] {
                        continue;
                    }
                    let d2 = (f.centre_x_m - t.est.centre_x_m).powi(2)
                        + (f.centre_y_m - t.est.centre_y_m).powi(2);
                    if d2 <= gate2 && best.is_none_or(|(b, _, _)| d2 < b) {
                        best = Some((d2, slot, m));
                    }
                }
            }
            let Some((_, slot, m)) = best else { break };
            self.matched_meas[slot] = Some(m);
            meas_used[m] = true;
        }
    }

    /// A slot for a new track: a dead one, else the longest-unseen live one that was missed.
    fn free_slot(&self) -> Option<usize> {
        if let Some(i) = self.tracks.iter().position(|t| !t.live) {
            return Some(i);
        }
        self.tracks
            .iter()
            .enumerate()
            .filter(|(_, t)| t.est.misses > 0)
            .max_by_key(|(_, t)| t.est.misses)
            .map(|(i, _)| i)
    }

    fn update(t: &mut Track, f: &Freespace, cfg: &EstimationConfig) -> Result<(), FilterError> {
        let eps = f64::from(cfg.outlier_weight);
        let w_sigma = f
            .width_sigma_m
            .max(cfg.width_sigma_model_m(f.distance_m))
            .max(cfg.width_sigma_floor_m);
        t.width
            .update_gaussian(f64::from(f.width_m), f64::from(w_sigma), eps)?;
        let open = f.height_m == f32::MAX;
        // an open reading's edge: the model at the height it vouches for
        let h_model = cfg.height_sigma_model_m(
            f.distance_m,
            if open {
                cfg.open_height_bound_m(f.distance_m)
            } else {
                f.height_m
            },
        );
        let h_sigma = f.height_sigma_m.max(h_model).max(cfg.height_sigma_floor_m);
        if open {
            t.height.update_at_least(
                f64::from(cfg.open_height_bound_m(f.distance_m)),
                f64::from(h_sigma),
                eps,
                f64::from(cfg.open_outlier_prob),
            )?;
        } else {
            t.height
                .update_gaussian(f64::from(f.height_m), f64::from(h_sigma), eps)?;
        }
        let frame_pass =
            f.width_m >= cfg.safe_diameter_m && (open || f.height_m >= cfg.chair_height_m);
        t.binary.update(
            frame_pass,
            &BinarySensorTable {
                p_pass_given_passable: f64::from(cfg.binary_p_pass_given_passable),
                p_pass_given_blocked: f64::from(cfg.binary_p_pass_given_blocked),
            },
        );
        let p_width = t.width.prob_at_least(f64::from(cfg.safe_diameter_m));
        let p_height = t.height.prob_at_least(f64::from(cfg.chair_height_m));
        let p_pass = (p_width * p_height) as f32;
        let e = &mut t.est;
        // this measurement counts (`hits` is incremented below)
        let evidence = e.hits.saturating_add(1) >= cfg.min_pass_hits;
        e.histogram_pass = evidence
            && if e.histogram_pass {
                p_pass > cfg.keep_threshold
            } else {
                p_pass > cfg.pass_threshold
            };
        e.centre_x_m = f.centre_x_m;
        e.centre_y_m = f.centre_y_m;
        e.heading_rad = f.centre_y_m.atan2(f.centre_x_m);
        e.distance_m = f.distance_m;
        e.width_mean_m = t.width.mean_m() as f32;
        e.width_map_m = t.width.map_m() as f32;
        e.height_mean_m = t.height.mean_m() as f32;
        e.height_map_m = t.height.map_m() as f32;
        e.p_width = p_width as f32;
        e.p_height = p_height as f32;
        e.p_pass = p_pass;
        e.binary_posterior = t.binary.posterior() as f32;
        e.binary_average = t.binary.average() as f32;
        e.binary_pass = t.binary.average() > f64::from(cfg.binary_threshold);
        e.single_frame_pass = frame_pass;
        e.hits = e.hits.saturating_add(1);
        e.misses = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    #[test]
    fn ego_motion_moves_points_into_the_new_base() {
        // forward 1 m: a point 3 m ahead is 2 m ahead
        let m = EgoMotion::from_world_poses((0.0, 0.0, 0.0), (1.0, 0.0, 0.0));
        let (x, y) = m.move_point(3.0, 0.5);
        assert!((x - 2.0).abs() < 1e-6 && (y - 0.5).abs() < 1e-6);
        // turn left 90 deg in place: a point ahead is now on the right
        let m = EgoMotion::from_world_poses(
            (5.0, 5.0, 1.0),
            (5.0, 5.0, 1.0 + core::f64::consts::FRAC_PI_2),
        );
        let (x, y) = m.move_point(2.0, 0.0);
        assert!(x.abs() < 1e-6 && (y + 2.0).abs() < 1e-6, "{x} {y}");
        // world displacement seen from a rotated base
        let m = EgoMotion::from_world_poses(
            (0.0, 0.0, core::f64::consts::FRAC_PI_2),
            (0.0, 1.0, core::f64::consts::FRAC_PI_2),
        );
        assert!((m.dx_m - 1.0).abs() < 1e-9 && m.dy_m.abs() < 1e-9);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        assert!((wrap_angle_rad(3.0 * core::f64::consts::PI) - core::f64::consts::PI).abs() < 1e-9);
        assert!((wrap_angle_rad(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_static_gap_keeps_its_track_while_the_chair_approaches() {
        let cfg = EstimationConfig::default();
        let mut table = TrackTable::new(&cfg).unwrap();
        let step = EgoMotion {
            dx_m: 0.1,
            ..EgoMotion::default()
        };
        let mut x = 3.0;
        table
            .step(&EgoMotion::default(), &[gap(x, 0.2, 0.9, f32::MAX)], &cfg)
            .unwrap();
        for _ in 0..15 {
            x -= 0.1;
            table
                .step(&step, &[gap(x, 0.2, 0.9, f32::MAX)], &cfg)
                .unwrap();
        }
        assert_eq!(table.live_count(), 1);
        let e = *table.estimates().next().unwrap();
        assert_eq!(e.id, 0);
        assert_eq!(e.hits, 16);
        assert!((e.width_mean_m - 0.9).abs() < 0.02);
        assert!(e.p_pass > 0.9 && e.histogram_pass && e.single_frame_pass);
        assert!(e.binary_pass);
    }

    #[test]
    fn without_ego_motion_a_fast_approach_breaks_the_track() {
        let cfg = EstimationConfig::default();
        let mut table = TrackTable::new(&cfg).unwrap();
        table
            .step(&EgoMotion::default(), &[gap(3.0, 0.0, 0.9, 2.0)], &cfg)
            .unwrap();
        // the chair moved 0.6 m but we claim it stood still: outside the gate
        table
            .step(&EgoMotion::default(), &[gap(2.4, 0.0, 0.9, 2.0)], &cfg)
            .unwrap();
        assert_eq!(table.live_count(), 2);
        let mut t2 = TrackTable::new(&cfg).unwrap();
        t2.step(&EgoMotion::default(), &[gap(3.0, 0.0, 0.9, 2.0)], &cfg)
            .unwrap();
        let moved = EgoMotion {
            dx_m: 0.6,
            ..EgoMotion::default()
        };
        t2.step(&moved, &[gap(2.4, 0.0, 0.9, 2.0)], &cfg).unwrap();
        assert_eq!(t2.live_count(), 1);
    }

    #[test]
    fn tracks_retire_after_missed_frames_and_capacity_holds() {
        let cfg = EstimationConfig {
            max_tracks: 2,
            ..EstimationConfig::default()
        };
        let mut table = TrackTable::new(&cfg).unwrap();
        let three = [
            gap(2.0, -1.0, 0.9, 2.0),
            gap(2.0, 0.0, 0.9, 2.0),
            gap(2.0, 1.0, 0.9, 2.0),
        ];
        table.step(&EgoMotion::default(), &three, &cfg).unwrap();
        assert_eq!(table.live_count(), 2);
        for _ in 0..=cfg.max_missed_frames {
            table.step(&EgoMotion::default(), &[], &cfg).unwrap();
        }
        assert_eq!(table.live_count(), 0);
    }

    #[test]
    fn a_narrow_gap_is_refused_and_a_low_one_too() {
        let cfg = EstimationConfig::default();
        let mut table = TrackTable::new(&cfg).unwrap();
        for _ in 0..20 {
            table
                .step(
                    &EgoMotion::default(),
                    &[gap(2.0, -0.6, 0.75, f32::MAX), gap(2.0, 0.6, 1.2, 1.25)],
                    &cfg,
                )
                .unwrap();
        }
        for e in table.estimates() {
            assert!(!e.histogram_pass, "{e:?}");
            assert!(e.p_pass < 0.1);
        }
    }

    #[test]
    fn an_open_reading_close_up_does_not_erase_a_low_bar_seen_from_afar() {
        let cfg = EstimationConfig::default();
        let mut table = TrackTable::new(&cfg).unwrap();
        let step = EgoMotion {
            dx_m: 0.05,
            ..EgoMotion::default()
        };
        let mut x = 3.0;
        // the bar at 1.30 m is in view down to about 1.4 m, then the mapping reports "open"
        table
            .step(&EgoMotion::default(), &[gap(x, 0.0, 1.2, 1.30)], &cfg)
            .unwrap();
        while x > 1.0 {
            x -= 0.05;
            let h = if x > 1.4 { 1.30 } else { f32::MAX };
            table.step(&step, &[gap(x, 0.0, 1.2, h)], &cfg).unwrap();
        }
        let e = *table.estimates().next().unwrap();
        assert!(!e.histogram_pass, "{e:?}");
        // the random walk forgets a little while the open readings vouch only for ~1.2-1.3 m
        assert!(e.p_height < 0.3, "{e:?}");
    }

    #[test]
    fn nan_measurements_are_rejected_before_any_change() {
        let cfg = EstimationConfig::default();
        let mut table = TrackTable::new(&cfg).unwrap();
        table
            .step(&EgoMotion::default(), &[gap(2.0, 0.0, 0.9, 2.0)], &cfg)
            .unwrap();
        let before = *table.estimates().next().unwrap();
        for bad in [
            gap(2.0, 0.0, f32::NAN, 2.0),
            gap(2.0, 0.0, 0.9, f32::INFINITY),
            gap(f32::NAN, 0.0, 0.9, 2.0),
            Freespace {
                width_sigma_m: f32::NAN,
                ..gap(2.0, 0.0, 0.9, 2.0)
            },
        ] {
            assert!(table
                .step(&EgoMotion::default(), &[gap(2.0, 0.0, 0.9, 2.0), bad], &cfg)
                .is_err());
        }
        let bad_motion = EgoMotion {
            dx_m: f64::NAN,
            ..EgoMotion::default()
        };
        assert!(table.step(&bad_motion, &[], &cfg).is_err());
        assert_eq!(*table.estimates().next().unwrap(), before);
    }

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::MAX),
            Just(0.0f32),
            -5.0f32..5.0,
        ]
    }

    proptest! {
        #[test]
        fn posteriors_stay_distributions_under_any_measurement(
            frames in proptest::collection::vec(
                proptest::collection::vec((any_f32(), any_f32(), any_f32(), any_f32(), any_f32()), 0..4),
                1..12)
        ) {
            let cfg = EstimationConfig::default();
            let mut table = TrackTable::new(&cfg).unwrap();
            for frame in frames {
                let fs: Vec<Freespace> = frame
                    .iter()
                    .map(|&(w, h, x, y, s)| Freespace {
                        width_m: w,
                        height_m: h,
                        centre_x_m: x,
                        centre_y_m: y,
                        heading_rad: 0.0,
                        distance_m: x.abs(),
                        width_sigma_m: s,
                        height_sigma_m: s,
                    })
                    .collect();
                let _ = table.step(&EgoMotion { dx_m: 0.03, ..EgoMotion::default() }, &fs, &cfg);
                let ids: Vec<u32> = table.estimates().map(|e| e.id).collect();
                for id in ids {
                    for post in [table.width_posterior(id).unwrap(), table.height_posterior(id).unwrap()] {
                        let total: f64 = post.iter().sum();
                        prop_assert!((total - 1.0).abs() < 1e-9);
                        prop_assert!(post.iter().all(|p| p.is_finite() && *p >= 0.0));
                    }
                    let e = table.get(id).unwrap();
                    prop_assert!((0.0..=1.0).contains(&e.p_pass));
                    prop_assert!(e.width_mean_m.is_finite() && e.height_mean_m.is_finite());
                }
            }
        }
    }
}
