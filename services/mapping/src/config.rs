//! [`MappingConfig`]: every number of the mapping stage, with the defaults of
//! `algorithms.md` sections 0, 2, 3 and 4.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::MappingError;

/// Configuration of the mapping stage. Unknown keys are errors; [`MappingConfig::validate`]
/// lists every problem at once.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MappingConfig {
    /// height of the left camera centre above the floor, metres
    pub camera_height_m: f64,
    /// distance of the camera centre ahead of the axle (base origin), metres
    pub camera_forward_m: f64,
    /// lateral offset of the left camera centre, metres (left positive)
    pub camera_left_m: f64,
    /// downward pitch of the optical axis, degrees
    pub camera_pitch_down_deg: f64,
    /// chair width, metres
    pub chair_width_m: f32,
    /// height of the chair with its user, h, metres: points up to it are obstacles
    pub chair_height_m: f32,
    /// safe diameter d_s, metres: a narrower freespace is not passable
    pub safe_diameter_m: f32,
    /// safe distance k_s, metres (carried for later stages)
    pub safe_distance_m: f32,
    /// freespace detection range, metres: only obstacles this near (range from the base
    /// origin) shape freespaces
    pub look_ahead_m: f32,
    /// half-height of the floor band, metres: |z| <= it is floor
    pub floor_band_m: f32,
    /// the floor band widens to this many sigmas of a point's height error (its depth
    /// sigma times the vertical share of its ray) where that is more than `floor_band_m`;
    /// 0 keeps the fixed band
    pub floor_band_sigmas: f32,
    /// points farther than this depth Z are dropped, metres
    pub max_range_m: f32,
    /// one-sigma disparity error sigma_d, pixels
    pub sigma_disparity_px: f32,
    /// grid cell side, metres (the grid has `GRID_ROWS` x `GRID_COLS` cells)
    pub grid_cell_m: f32,
    /// x in `base` of the near edge of the grid's first row, metres
    pub grid_origin_x_m: f32,
    /// obstacle (and overhead, drop-off) points a cell needs to count as such
    pub min_points_per_cell: u32,
    /// floor points a cell needs to count as seen floor (free); with fewer, and no other
    /// evidence, it is unknown
    pub floor_min_points: u32,
    /// a stretch of floor in view that was not seen counts as seen when nothing taller than
    /// this could stand in it unseen (the floor seen again beyond it would be hidden);
    /// a longer stretch ends the seen floor, metres
    pub floor_hide_height_m: f32,
    /// share of a gap's mouth (its polar bins) through which floor must be seen from the
    /// mouth to `corridor_beyond_m` beyond it: with less, the gap is no freespace, in
    /// (0, 1]
    pub floor_through_share: f32,
    /// gaps narrower than this are not reported, metres, nor gaps whose mouth the camera
    /// sees narrower than this across its line of sight (a mouth along a wall, seen at a
    /// grazing angle): a few grid cells beside a surface are within the cells' error, and
    /// far below any chair
    pub min_freespace_width_m: f32,
    /// a freespace's clear height ends at the lowest height (from `standing_max_base_m`
    /// up to `chair_height_m`, across its mouth) at which at least this share of the rays
    /// through the mouth has no disparity that nothing seen behind the gap explains, in
    /// (0, 1]
    pub unseen_height_share: f32,
    /// width of one polar bin, degrees (`POLAR_BINS` bins, centred on straight ahead)
    pub polar_bin_deg: f32,
    /// fit the floor plane per frame and measure heights from it
    pub ground_plane_fit: bool,
    /// band around the nominal floor that seeds the fit, metres
    pub ground_fit_seed_band_m: f32,
    /// only floor points nearer than this (horizontal range from the base) enter the fit
    pub ground_fit_max_range_m: f32,
    /// fewer floor points than this: keep the nominal floor
    pub ground_fit_min_points: u32,
    /// a fitted plane tilted more than this from the nominal floor is rejected, degrees
    pub ground_fit_max_tilt_deg: f32,
    /// a fitted plane whose height under the base differs more than this is rejected
    pub ground_fit_max_offset_m: f32,
    /// missing-floor evidence is only taken where the floor ray lands nearer than this
    /// (horizontal range from the base, metres): "near enough to be resolved"
    pub drop_off_max_range_m: f32,
    /// an obstacle cell whose lowest point is higher than this, with floor seen under it,
    /// is hanging (a bar, a table top): it bounds a gap's height, not its width, metres
    pub standing_max_base_m: f32,
    /// consecutive scan points farther apart than this start a new cluster, metres
    pub cluster_break_m: f32,
    /// points this near the gap's edges (along the mouth) are not over the gap, metres
    pub corridor_inset_m: f32,
    /// the corridor starts this far before the mouth, metres (covers the depth of a
    /// passage: the mouth may be found at either end of its sides)
    pub corridor_before_m: f32,
    /// and reaches this far beyond it, metres
    pub corridor_beyond_m: f32,
    /// at most this many bins of each cluster, nearest the gap, are searched for its edge
    pub edge_search_bins: u32,
    /// a gap's height is this quantile of its corridor cells' heights (each cell's third
    /// lowest point above the standing height), in [0, 0.5]; 0 is the lowest cell
    pub height_quantile: f32,
    /// occlusion fringe: a pixel whose disparity is more than `fringe_step_px` below the
    /// largest within this many pixels of it in its row is dropped (0: off); about half the
    /// matcher's mask size
    pub fringe_px: u32,
    /// disparity step that makes a depth edge for the fringe filter, pixels
    pub fringe_step_px: f32,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            camera_height_m: 1.0,
            camera_forward_m: 0.3,
            camera_left_m: 0.0,
            camera_pitch_down_deg: 10.0,
            chair_width_m: 0.64,
            chair_height_m: 1.35,
            safe_diameter_m: 0.80,
            safe_distance_m: 0.50,
            look_ahead_m: 4.0,
            floor_band_m: 0.05,
            floor_band_sigmas: 3.0,
            max_range_m: 8.0,
            sigma_disparity_px: 0.5,
            grid_cell_m: 0.05,
            grid_origin_x_m: 0.0,
            min_points_per_cell: 3,
            floor_min_points: 2,
            floor_hide_height_m: 0.10,
            floor_through_share: 0.9,
            unseen_height_share: 0.5,
            min_freespace_width_m: 0.3,
            polar_bin_deg: 0.5,
            ground_plane_fit: true,
            ground_fit_seed_band_m: 0.15,
            ground_fit_max_range_m: 2.5,
            ground_fit_min_points: 2000,
            ground_fit_max_tilt_deg: 8.0,
            ground_fit_max_offset_m: 0.04,
            drop_off_max_range_m: 4.0,
            standing_max_base_m: 0.30,
            cluster_break_m: 0.30,
            corridor_inset_m: 0.03,
            corridor_before_m: 0.40,
            corridor_beyond_m: 0.50,
            edge_search_bins: 64,
            height_quantile: 0.1,
            fringe_px: 4,
            fringe_step_px: 2.0,
        }
    }
}

fn positive(problems: &mut Vec<String>, name: &str, value: f64, max: f64) {
    if !(value.is_finite() && value > 0.0 && value <= max) {
        problems.push(format!("{name}: {value} must be a number in (0, {max}]"));
    }
}

impl MappingConfig {
    /// Parses TOML text and validates it; `origin` names the text in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, MappingError> {
        let cfg: Self = toml::from_str(text).map_err(|e| MappingError::ConfigParse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        let problems = cfg.validate();
        if problems.is_empty() {
            Ok(cfg)
        } else {
            Err(MappingError::InvalidConfig { problems })
        }
    }

    /// Every problem with the configuration, each naming its field and value; empty when
    /// the configuration is usable.
    pub fn validate(&self) -> Vec<String> {
        let mut p = Vec::new();
        positive(&mut p, "camera_height_m", self.camera_height_m, 5.0);
        if !(self.camera_forward_m.is_finite() && self.camera_forward_m.abs() <= 5.0) {
            p.push(format!(
                "camera_forward_m: {} must be a number in [-5, 5]",
                self.camera_forward_m
            ));
        }
        if !(self.camera_left_m.is_finite() && self.camera_left_m.abs() <= 5.0) {
            p.push(format!(
                "camera_left_m: {} must be a number in [-5, 5]",
                self.camera_left_m
            ));
        }
        if !(self.camera_pitch_down_deg.is_finite() && self.camera_pitch_down_deg.abs() < 80.0) {
            p.push(format!(
                "camera_pitch_down_deg: {} must be a number in (-80, 80)",
                self.camera_pitch_down_deg
            ));
        }
        for (name, v, max) in [
            ("chair_width_m", self.chair_width_m, 5.0),
            ("chair_height_m", self.chair_height_m, 5.0),
            ("safe_diameter_m", self.safe_diameter_m, 5.0),
            ("safe_distance_m", self.safe_distance_m, 10.0),
            ("look_ahead_m", self.look_ahead_m, 50.0),
            ("floor_band_m", self.floor_band_m, 1.0),
            ("max_range_m", self.max_range_m, 1000.0),
            ("sigma_disparity_px", self.sigma_disparity_px, 100.0),
            ("grid_cell_m", self.grid_cell_m, 1.0),
            ("polar_bin_deg", self.polar_bin_deg, 1.40),
            ("ground_fit_seed_band_m", self.ground_fit_seed_band_m, 2.0),
            ("ground_fit_max_range_m", self.ground_fit_max_range_m, 100.0),
            (
                "ground_fit_max_tilt_deg",
                self.ground_fit_max_tilt_deg,
                45.0,
            ),
            ("ground_fit_max_offset_m", self.ground_fit_max_offset_m, 2.0),
            ("drop_off_max_range_m", self.drop_off_max_range_m, 100.0),
            ("standing_max_base_m", self.standing_max_base_m, 5.0),
            ("cluster_break_m", self.cluster_break_m, 10.0),
            ("corridor_beyond_m", self.corridor_beyond_m, 10.0),
            ("fringe_step_px", self.fringe_step_px, 64.0),
            ("floor_hide_height_m", self.floor_hide_height_m, 1.0),
            ("floor_through_share", self.floor_through_share, 1.0),
            ("unseen_height_share", self.unseen_height_share, 1.0),
            ("min_freespace_width_m", self.min_freespace_width_m, 10.0),
        ] {
            positive(&mut p, name, f64::from(v), max);
        }
        for (name, v) in [
            ("corridor_inset_m", self.corridor_inset_m),
            ("corridor_before_m", self.corridor_before_m),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                p.push(format!("{name}: {v} must be a number in [0, 1]"));
            }
        }
        if !(self.floor_band_sigmas.is_finite() && (0.0..=10.0).contains(&self.floor_band_sigmas)) {
            p.push(format!(
                "floor_band_sigmas: {} must be a number in [0, 10] (0: a fixed band)",
                self.floor_band_sigmas
            ));
        }
        if !(self.height_quantile.is_finite() && (0.0..=0.5).contains(&self.height_quantile)) {
            p.push(format!(
                "height_quantile: {} must be a number in [0, 0.5]",
                self.height_quantile
            ));
        }
        if self.fringe_px > 32 {
            p.push(format!(
                "fringe_px: {} must be in 0..=32 (0: off)",
                self.fringe_px
            ));
        }
        if !self.grid_origin_x_m.is_finite() || self.grid_origin_x_m.abs() > 10.0 {
            p.push(format!(
                "grid_origin_x_m: {} must be a number in [-10, 10]",
                self.grid_origin_x_m
            ));
        }
        if self.grid_cell_m > 0.0 && self.grid_cell_m < 0.01 {
            p.push(format!(
                "grid_cell_m: {} must be at least 0.01 (the wire's lower bound)",
                self.grid_cell_m
            ));
        }
        if self.polar_bin_deg > 0.0 && self.polar_bin_deg < 0.0058 {
            p.push(format!(
                "polar_bin_deg: {} must be at least 0.0058 (the wire's lower bound)",
                self.polar_bin_deg
            ));
        }
        if self.min_points_per_cell == 0 || self.min_points_per_cell > 10_000 {
            p.push(format!(
                "min_points_per_cell: {} must be in 1..=10000",
                self.min_points_per_cell
            ));
        }
        if self.floor_min_points == 0 || self.floor_min_points > 10_000 {
            p.push(format!(
                "floor_min_points: {} must be in 1..=10000",
                self.floor_min_points
            ));
        }
        if self.edge_search_bins == 0 || self.edge_search_bins as usize > ipc_types::POLAR_BINS {
            p.push(format!(
                "edge_search_bins: {} must be in 1..={}",
                self.edge_search_bins,
                ipc_types::POLAR_BINS
            ));
        }
        if self.ground_fit_min_points < 3 {
            p.push(format!(
                "ground_fit_min_points: {} must be at least 3",
                self.ground_fit_min_points
            ));
        }
        if self.floor_band_m.is_finite()
            && self.chair_height_m.is_finite()
            && self.floor_band_m >= self.chair_height_m
        {
            p.push(format!(
                "floor_band_m: {} must be below chair_height_m {}",
                self.floor_band_m, self.chair_height_m
            ));
        }
        if self.standing_max_base_m.is_finite()
            && self.chair_height_m.is_finite()
            && self.standing_max_base_m >= self.chair_height_m
        {
            p.push(format!(
                "standing_max_base_m: {} must be below chair_height_m {}",
                self.standing_max_base_m, self.chair_height_m
            ));
        }
        if self.safe_diameter_m.is_finite()
            && self.chair_width_m.is_finite()
            && self.safe_diameter_m < self.chair_width_m
        {
            p.push(format!(
                "safe_diameter_m: {} must not be below chair_width_m {}",
                self.safe_diameter_m, self.chair_width_m
            ));
        }
        p
    }

    /// The camera mount as `base_from_camera`: base x forward, y left, z up; camera optical
    /// frame z forward, x right, y down, looking along base +x pitched down.
    pub fn base_from_camera(&self) -> Isometry3<f64> {
        let (s, c) = self.camera_pitch_down_deg.to_radians().sin_cos();
        // columns: the camera's x, y and z axes in the base frame
        let m = Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-s, 0.0, -c),
            Vector3::new(c, 0.0, -s),
        ]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Isometry3::from_parts(
            Translation3::new(
                self.camera_forward_m,
                self.camera_left_m,
                self.camera_height_m,
            ),
            rotation,
        )
    }

    /// y in `base` of the grid's left edge (the grid is centred on the base's x axis).
    pub fn grid_origin_y_m(&self) -> f32 {
        self.grid_cell_m * ipc_types::GRID_COLS as f32 / 2.0
    }

    /// Angle in `base` of the first polar bin's right edge (the bins are centred on
    /// straight ahead), radians.
    pub fn polar_start_rad(&self) -> f32 {
        -self.polar_bin_rad() * ipc_types::POLAR_BINS as f32 / 2.0
    }

    /// Width of one polar bin, radians.
    pub fn polar_bin_rad(&self) -> f32 {
        self.polar_bin_deg.to_radians()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_spec() {
        let cfg = MappingConfig::default();
        assert!(cfg.validate().is_empty(), "{:?}", cfg.validate());
        assert_eq!(cfg.chair_height_m, 1.35);
        assert_eq!(cfg.safe_diameter_m, 0.80);
        assert_eq!(cfg.look_ahead_m, 4.0);
        assert_eq!(cfg.min_points_per_cell, 3);
        assert!((cfg.polar_start_rad() + 64f32.to_radians()).abs() < 1e-6);
        assert_eq!(cfg.grid_origin_y_m(), 2.0);
    }

    #[test]
    fn validate_lists_every_problem() {
        let cfg = MappingConfig {
            chair_height_m: f32::NAN,
            grid_cell_m: -1.0,
            min_points_per_cell: 0,
            camera_pitch_down_deg: 95.0,
            ..MappingConfig::default()
        };
        let problems = cfg.validate();
        assert_eq!(problems.len(), 4, "{problems:?}");
        assert!(problems
            .iter()
            .any(|p| p.starts_with("chair_height_m: NaN")));
        assert!(problems.iter().any(|p| p.starts_with("grid_cell_m: -1")));
    }

    #[test]
    fn unknown_keys_are_errors() {
        let err = MappingConfig::from_toml_str("chair_hieght_m = 1.2\n", "test");
        assert!(
            matches!(err, Err(MappingError::ConfigParse { .. })),
            "{err:?}"
        );
        let ok = MappingConfig::from_toml_str("chair_height_m = 1.2\n", "test");
        assert_eq!(ok.map(|c| c.chair_height_m).ok(), Some(1.2));
    }

    #[test]
    fn sample_file_parses() {
        let text = include_str!("../mapping.sample.toml");
        let cfg = MappingConfig::from_toml_str(text, "mapping.sample.toml");
        assert_eq!(cfg.ok(), Some(MappingConfig::default()));
    }

    #[test]
    fn mount_matches_the_renderer_convention() {
        let cfg = MappingConfig::default();
        let iso = cfg.base_from_camera();
        // the optical axis points forward and 10 degrees down
        let z_axis = iso.rotation * Vector3::new(0.0, 0.0, 1.0);
        assert!((z_axis.z + 10f64.to_radians().sin()).abs() < 1e-12);
        assert!((iso.translation.vector.z - 1.0).abs() < 1e-12);
        // camera x (right) is base -y
        let x_axis = iso.rotation * Vector3::new(1.0, 0.0, 0.0);
        assert!((x_axis.y + 1.0).abs() < 1e-12);
    }
}
