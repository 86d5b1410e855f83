//! What the polar scan says about one straight path from the base origin (`algorithms.md`
//! sections 6 and 8).
//!
//! Only the scan is read (the grid's obstacle and drop-off cells, and the mouths of gaps
//! lower than h, are already in it at 0.5 deg resolution). Each bin with a finite range r is
//! an obstacle point at the bin's centre angle a: `(r cos a, r sin a)` in `base`. In the
//! path's frame (s along the path direction theta, l to its left):
//!
//! - free distance d_f: the smallest `s - chair_front_m` (at least 0) of the points with
//!   s > 0 and `|l| <= corridor half-width` (half the chair plus a margin): how far the
//!   chair's front is from the nearest obstacle in its swept corridor (the safe distance
//!   k_s is kept from the front, 0.85 m ahead of the base origin, not from the base);
//! - safe free distance: the same in the corridor of the safe diameter `|l| <= d_s / 2`:
//!   where the path first becomes narrower than d_s, from the front;
//! - path width W_d (the dynamic freespace measurement of section 6): among the points with
//!   `0 < s <= h_obs` and `r < h_obs`, the nearest lateral clearance on the left plus the
//!   nearest on the right, each side capped at half the dynamic grid (a side with no
//!   obstacle within the look-ahead is "open"). Its sigma is the two bounding points'
//!   lateral sigmas added in quadrature, each `max(floor, k r^2)`.
//!
//! The unknown counts like an obstacle, never as free (`algorithms.md` section 3): each bin
//! whose floor was in view carries the range at which its unknown begins
//! (`DistanceMap::polar_unknown_m`: where the seen floor ends short of an obstacle and of
//! the view's end). That boundary is a point on the bin's centre ray like an obstacle's,
//! and the whole unknown beyond it along the bin is behind it: a corridor from the base
//! origin meets the bin's ray beyond the boundary only farther along (or not at all). A bin
//! whose view begins unseen (range 0) may hide something anywhere from the chair on: its
//! point sits at the chair's front. The unknown shortens both free distances and the path
//! width exactly as an obstacle does; [`PathScan`] keeps the unknown's own distances apart,
//! so that a stop can say which of the two it was.
//!
//! Limits: the scan only covers the camera's field of view, so obstacles right beside the
//! chair are not seen; a bin out of view altogether (beside the chair) makes no statement.

use ipc_types::{DistanceMap, POLAR_BINS};
use serde::Serialize;

use crate::config::EstimationConfig;

/// The scan along one path direction.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PathScan {
    /// direction of the path in `base`, radians
    pub direction_rad: f32,
    /// nearest obstacle or unknown in the swept corridor along the path, from the chair's
    /// front, metres (capped): the free distance d_f
    pub free_distance_m: f32,
    /// nearest obstacle or unknown in the corridor of the safe diameter, from the chair's
    /// front, metres (capped)
    pub safe_free_distance_m: f32,
    /// measured path width W_d (obstacles and the unknown bound it), metres
    pub width_m: f32,
    /// one-sigma uncertainty of `width_m`, metres
    pub width_sigma_m: f32,
    /// nearest obstacle alone in the swept corridor, from the chair's front, metres (capped)
    pub obstacle_distance_m: f32,
    /// nearest obstacle alone in the corridor of the safe diameter, metres (capped)
    pub safe_obstacle_distance_m: f32,
    /// nearest unknown alone (where the seen floor ends) in the swept corridor, from the
    /// chair's front, metres (capped)
    pub unknown_distance_m: f32,
    /// nearest unknown alone in the corridor of the safe diameter, metres (capped)
    pub safe_unknown_distance_m: f32,
}

impl PathScan {
    /// Whether the unknown, not an obstacle, is what comes first in the swept corridor.
    pub fn unknown_first(&self) -> bool {
        self.unknown_distance_m < self.obstacle_distance_m
    }
}

/// The centre angle of polar bin `i`, radians.
pub fn bin_angle_rad(map: &DistanceMap, i: usize) -> f32 {
    map.polar_start_rad + (i as f32 + 0.5) * map.polar_bin_rad
}

/// The range at which bin `i`'s unknown begins, as a point of the scan: `None` when nothing
/// on it is unknown; a bin unseen from where its view begins (0) at the chair's front.
pub fn unknown_range_m(map: &DistanceMap, i: usize, cfg: &EstimationConfig) -> Option<f32> {
    let r = *map.polar_unknown_m.get(i)?;
    r.is_finite().then(|| r.max(cfg.chair_front_m))
}

/// Scans the path in direction `direction_rad`.
pub fn scan_path(map: &DistanceMap, direction_rad: f32, cfg: &EstimationConfig) -> PathScan {
    scan_path_via(map, direction_rad, None, cfg)
}

/// [`scan_path`] heading through a freespace whose mouth is `mouth_m` from the base origin:
/// the unknown at the mouth (within `mouth_tolerance_m` of it along the path) is the
/// freespace's own edges (a door frame without texture) and does not shorten the free
/// distances; it still bounds the path width. Obstacles count as in [`scan_path`] (the
/// estimator treats those at the mouth itself).
pub fn scan_path_via(
    map: &DistanceMap,
    direction_rad: f32,
    mouth_m: Option<f32>,
    cfg: &EstimationConfig,
) -> PathScan {
    let cap = cfg.free_distance_cap_m;
    let half = cfg.corridor_half_width_m();
    let safe_half = 0.5 * cfg.safe_diameter_m;
    let side_cap = 0.5 * cfg.dynamic_width_max_m;
    let look = cfg.look_ahead_m;
    let front = cfg.chair_front_m;
    let tol = cfg.mouth_tolerance_m;
    let (sin_t, cos_t) = direction_rad.sin_cos();
    // [obstacles, unknown] per corridor
    let mut free = [cap; 2];
    let mut safe = [cap; 2];
    let (mut left, mut left_r) = (side_cap, f32::NAN);
    let (mut right, mut right_r) = (side_cap, f32::NAN);
    let mut take = |kind: usize, a: f32, r: f32| {
        let (x, y) = (r * a.cos(), r * a.sin());
        let s = x * cos_t + y * sin_t;
        let l = -x * sin_t + y * cos_t;
        if s <= 0.0 {
            return;
        }
        let ahead = (s - front).max(0.0);
        let own_edge = kind == 1 && mouth_m.is_some_and(|m| (s - m).abs() <= tol);
        if !own_edge && l.abs() <= half && ahead < free[kind] {
            free[kind] = ahead;
        }
        if !own_edge && l.abs() <= safe_half && ahead < safe[kind] {
            safe[kind] = ahead;
        }
        if r < look && s <= look {
            if l >= 0.0 {
                if l < left {
                    left = l;
                    left_r = r;
                }
            } else if -l < right {
                right = -l;
                right_r = r;
            }
        }
    };
    for (i, &r) in map.polar_range_m.iter().enumerate().take(POLAR_BINS) {
        let a = bin_angle_rad(map, i);
        if r.is_finite() && r >= 0.0 {
            take(0, a, r);
        }
        if let Some(u) = unknown_range_m(map, i, cfg) {
            take(1, a, u);
        }
    }
    let sigma = |r: f32| {
        if r.is_finite() {
            cfg.dynamic_sigma_floor_m
                .max(cfg.scan_sigma_per_range2_per_m * r * r)
        } else {
            0.0
        }
    };
    let (sl, sr) = (sigma(left_r), sigma(right_r));
    PathScan {
        direction_rad,
        free_distance_m: free[0].min(free[1]),
        safe_free_distance_m: safe[0].min(safe[1]),
        width_m: left + right,
        width_sigma_m: (sl * sl + sr * sr).sqrt().max(cfg.dynamic_sigma_floor_m),
        obstacle_distance_m: free[0],
        safe_obstacle_distance_m: safe[0],
        unknown_distance_m: free[1],
        safe_unknown_distance_m: safe[1],
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An empty map with the mapping stage's scan geometry (256 bins of 0.5 deg, centred).
    pub(crate) fn empty_map() -> DistanceMap {
        let bin = 0.5f32.to_radians();
        DistanceMap {
            polar_start_rad: -(POLAR_BINS as f32) * 0.5 * bin,
            polar_bin_rad: bin,
            ..DistanceMap::default()
        }
    }

    /// Puts an obstacle point at `(x, y)` in `base` into the scan.
    pub(crate) fn put_point(map: &mut DistanceMap, x: f32, y: f32) {
        let a = y.atan2(x);
        let b = ((a - map.polar_start_rad) / map.polar_bin_rad).floor();
        if b >= 0.0 && (b as usize) < POLAR_BINS {
            let r = x.hypot(y);
            let cur = &mut map.polar_range_m[b as usize];
            if r < *cur {
                *cur = r;
            }
        }
    }

    /// A wall across the path at `x` from `y_right` to `y_left` (dense points).
    pub(crate) fn put_wall(map: &mut DistanceMap, x: f32, y_right: f32, y_left: f32) {
        let n = ((y_left - y_right) / 0.01).ceil() as usize;
        for k in 0..=n {
            put_point(map, x, y_right + k as f32 * 0.01);
        }
    }

    /// A wall with a gap: from y = -2 to `gap_right` and from `gap_left` to y = 2, at `x`.
    pub(crate) fn put_gap_wall(map: &mut DistanceMap, x: f32, gap_right: f32, gap_left: f32) {
        put_wall(map, x, -2.0, gap_right);
        put_wall(map, x, gap_left, 2.0);
    }

    /// Marks the bins whose centre lies within `half_angle_rad` of `dir_rad` as unknown
    /// from `range_m` on.
    pub(crate) fn put_unknown(
        map: &mut DistanceMap,
        dir_rad: f32,
        half_angle_rad: f32,
        range_m: f32,
    ) {
        for i in 0..POLAR_BINS {
            if (bin_angle_rad(map, i) - dir_rad).abs() <= half_angle_rad {
                map.polar_unknown_m[i] = range_m;
            }
        }
    }

    #[test]
    fn the_unknown_ends_the_free_distance_like_an_obstacle() {
        let cfg = EstimationConfig::default();
        // the unknown 3 m ahead across the path (a plain surface): floor seen up to it,
        // nothing on it; the corridor's edge (0.37 m aside) meets it at s = 2.977 m
        let mut m = empty_map();
        put_unknown(&mut m, 0.0, 0.6, 3.0);
        let p = scan_path(&m, 0.0, &cfg);
        assert!((p.free_distance_m - 2.13).abs() < 0.02, "{p:?}");
        assert!((p.unknown_distance_m - 2.13).abs() < 0.02, "{p:?}");
        assert_eq!(p.obstacle_distance_m, cfg.free_distance_cap_m);
        assert!(p.unknown_first());
        assert!((p.safe_free_distance_m - 2.13).abs() < 0.02, "{p:?}");
        // an obstacle nearer than the unknown comes first
        put_point(&mut m, 2.0, 0.0);
        let p = scan_path(&m, 0.0, &cfg);
        assert!(!p.unknown_first(), "{p:?}");
        assert!((p.free_distance_m - 1.15).abs() < 0.02, "{p:?}");
    }

    /// A frame with no floor seen where the view begins: the free distance is zero (the
    /// unknown may begin right at the chair's front).
    #[test]
    fn nothing_seen_in_front_is_a_zero_free_distance() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        put_unknown(&mut m, 0.0, 0.6, 0.0);
        let p = scan_path(&m, 0.0, &cfg);
        assert_eq!(p.free_distance_m, 0.0, "{p:?}");
        assert_eq!(p.safe_free_distance_m, 0.0, "{p:?}");
        assert!(p.unknown_first());
    }

    #[test]
    fn the_unknown_beside_the_corridor_narrows_the_path_but_does_not_stop_it() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        // plain walls 0.6 m to either side from 1.7 m on (their bases, where the floor ends)
        for k in 0..=30 {
            let x = 1.7 + 0.1 * k as f32;
            for y in [0.6f32, -0.6] {
                let a = y.atan2(x);
                let b = ((a - m.polar_start_rad) / m.polar_bin_rad).floor() as usize;
                m.polar_unknown_m[b] = m.polar_unknown_m[b].min(x.hypot(y));
            }
        }
        let p = scan_path(&m, 0.0, &cfg);
        assert_eq!(p.free_distance_m, cfg.free_distance_cap_m, "{p:?}");
        assert!((p.width_m - 1.2).abs() < 0.05, "{p:?}");
    }

    #[test]
    fn the_unknown_at_a_freespace_mouth_is_its_edges() {
        let cfg = EstimationConfig::default();
        // a plain door frame 2.5 m ahead: the unknown at its jambs, slightly in the path
        let mut m = empty_map();
        for y in [0.36f32, -0.36] {
            let a = y.atan2(2.5);
            let b = ((a - m.polar_start_rad) / m.polar_bin_rad).floor() as usize;
            m.polar_unknown_m[b] = 2.5f32.hypot(y);
        }
        let plain = scan_path(&m, 0.0, &cfg);
        assert!((plain.free_distance_m - 1.65).abs() < 0.03, "{plain:?}");
        let via = scan_path_via(&m, 0.0, Some(2.5), &cfg);
        assert_eq!(via.free_distance_m, cfg.free_distance_cap_m, "{via:?}");
        // a plain wall behind the door is no edge of it
        put_unknown(&mut m, 0.0, 0.05, 3.3);
        let via = scan_path_via(&m, 0.0, Some(2.5), &cfg);
        assert!((via.free_distance_m - 2.45).abs() < 0.03, "{via:?}");
    }

    #[test]
    fn empty_scan_is_free_and_open() {
        let cfg = EstimationConfig::default();
        let p = scan_path(&empty_map(), 0.0, &cfg);
        assert_eq!(p.free_distance_m, cfg.free_distance_cap_m);
        assert_eq!(p.safe_free_distance_m, cfg.free_distance_cap_m);
        assert!((p.width_m - cfg.dynamic_width_max_m).abs() < 1e-6);
    }

    #[test]
    fn an_obstacle_in_the_corridor_sets_the_free_distance() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        put_point(&mut m, 1.5, 0.1);
        put_point(&mut m, 1.0, 0.9); // beside the corridor
        let p = scan_path(&m, 0.0, &cfg);
        // from the chair's front, 0.85 m ahead of the base
        assert!((p.free_distance_m - 0.65).abs() < 0.02, "{p:?}");
        // the person in the path bounds the left side; the right side is open
        assert!((p.width_m - 1.6).abs() < 0.02, "{p:?}");
    }

    #[test]
    fn a_gap_sets_the_path_width_and_not_the_corridor() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        put_gap_wall(&mut m, 2.0, -0.45, 0.45);
        let p = scan_path(&m, 0.0, &cfg);
        assert!((p.width_m - 0.90).abs() < 0.03, "{p:?}");
        assert_eq!(p.free_distance_m, cfg.free_distance_cap_m);
        assert_eq!(p.safe_free_distance_m, cfg.free_distance_cap_m);
        // a gap wider than the corridor but narrower than d_s: the safe corridor meets its
        // edges at the mouth
        let mut m = empty_map();
        put_gap_wall(&mut m, 2.0, -0.38, 0.38);
        let p = scan_path(&m, 0.0, &cfg);
        assert!((p.width_m - 0.76).abs() < 0.03, "{p:?}");
        assert!((p.safe_free_distance_m - 1.15).abs() < 0.02, "{p:?}");
        assert_eq!(p.free_distance_m, cfg.free_distance_cap_m);
    }

    #[test]
    fn obstacles_beyond_the_look_ahead_do_not_narrow_the_path() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        put_gap_wall(&mut m, 3.5, -0.3, 0.3);
        let p = scan_path(&m, 0.0, &cfg);
        assert!((p.width_m - cfg.dynamic_width_max_m).abs() < 1e-6, "{p:?}");
        assert!((p.safe_free_distance_m - 2.65).abs() < 0.02);
    }

    #[test]
    fn a_turned_path_sees_the_wall_at_its_slant_distance() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        put_wall(&mut m, 2.0, -2.0, 2.0);
        let p = scan_path(&m, 0.5, &cfg);
        assert!(
            (p.free_distance_m - (2.0 / 0.5f32.cos() - 0.85)).abs() < 0.4,
            "{p:?}"
        );
    }

    #[test]
    fn free_distance_is_from_the_chair_front_and_never_negative() {
        let cfg = EstimationConfig::default();
        let mut m = empty_map();
        // 1.35 m from the base: 0.5 m (k_s) from the front
        put_point(&mut m, 1.35, 0.0);
        let p = scan_path(&m, 0.0, &cfg);
        assert!((p.free_distance_m - 0.5).abs() < 0.01, "{p:?}");
        // an obstacle beside the chair's own length is at distance 0, not negative
        let mut m = empty_map();
        put_point(&mut m, 0.5, 0.1);
        let p = scan_path(&m, 0.0, &cfg);
        assert_eq!(p.free_distance_m, 0.0);
        assert_eq!(p.safe_free_distance_m, 0.0);
        // with the front at the base origin the old reading comes back
        let at_base = EstimationConfig {
            chair_front_m: 0.0,
            ..EstimationConfig::default()
        };
        let p = scan_path(&m, 0.0, &at_base);
        assert!((p.free_distance_m - 0.51).abs() < 0.02, "{p:?}");
    }
}
