//! Where the unknown began, remembered in the odometry (world) frame for the blind zone.
//!
//! The mapping reports, per polar bin, the range at which the seen floor ends in the
//! unknown (`DistanceMap::polar_unknown_m`): the base of a surface no disparity was measured
//! on, a plain wall, a plain box. The camera sees the floor only from about 1.7 m ahead of
//! the base, so once such a base is nearer, the floor where the bin's view begins is hidden
//! behind the surface and the mapping can only say "unknown from the chair on" (range 0):
//! without a memory the chair would stand still about a metre before every plain surface,
//! a door in a plain wall among them, and a low plain box that no longer hides the floor
//! beyond it would be forgotten altogether. A surface does not move by itself (people do:
//! they are seen as obstacles while they move, and the memory below forgets what the
//! camera later sees floor at), so each such boundary is remembered in the world frame, and
//! put back into the scan where it lies in its bin's blind zone (nearer than the bin's view
//! begins) and within `unseen_memory_range_m` of the base:
//! - a bin unknown from the chair (0) takes the nearest remembered boundary in it: the
//!   unknown begins there, the floor before it having been seen on the way;
//! - any other bin takes a remembered boundary nearer than its own unknown.
//!
//! A boundary is put back only once it has been seen in
//! [`crate::drops::CONFIRM_FRAMES`] frames (a one-frame hole in the matcher's floor is no
//! surface), and is forgotten as soon as a frame sees floor where it lies. What was never
//! seen is never remembered: a bin unknown from the chair with no boundary remembered in it
//! stays unknown from the chair.

use ipc_types::{DistanceMap, POLAR_BINS};

use crate::drops::{bin_of, DropMemory};
use crate::path::bin_angle_rad;

/// Boundaries are remembered only this near the base, metres (farther ones are seen again
/// before they matter).
const OBSERVE_RANGE_M: f32 = 5.0;

/// A remembered boundary seen inside a bin's seen floor by more than this is gone, metres
/// (the seen floor ends within a grid cell of a boundary that is still there).
const CLEAR_MARGIN_M: f32 = 0.2;

/// Sightings of a boundary closer than this are one remembered point, metres.
const MERGE_M: f64 = 0.03;

/// A remembered point stands for the boundary this far either side of it (a little more
/// than half the spacing of remembered points), metres: it goes into every bin whose centre
/// ray passes that near.
const SPREAD_M: f32 = 0.02;

/// The remembered boundaries of the unknown.
#[derive(Debug, Clone)]
pub struct UnseenMemory {
    points: DropMemory,
}

impl UnseenMemory {
    /// An empty memory for at most `capacity` points (allocated here, once).
    pub fn new(capacity: usize) -> Self {
        Self {
            points: DropMemory::with_merge(capacity, MERGE_M),
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.points.clear();
    }

    /// Points remembered, confirmed or not.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether nothing is remembered.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Points seen often enough to be put back.
    pub fn confirmed(&self) -> usize {
        self.points.confirmed()
    }

    /// Takes this map's boundaries, seen from `pose` (world x, y, yaw), and forgets the
    /// remembered ones it sees floor at.
    pub fn observe(&mut self, map: &DistanceMap, pose: (f64, f64, f64)) {
        let (s, c) = pose.2.sin_cos();
        let to_base = |x: f64, y: f64| {
            let (dx, dy) = (x - pose.0, y - pose.1);
            ((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32)
        };
        self.points.forget_where(|x, y| {
            let (bx, by) = to_base(x, y);
            let r = bx.hypot(by);
            bin_of(map, by.atan2(bx)).is_some_and(|b| {
                r >= map.polar_view_m[b] && r + CLEAR_MARGIN_M < map.polar_floor_m[b]
            })
        });
        self.points.next_frame();
        for b in 0..POLAR_BINS {
            let r = map.polar_unknown_m[b];
            if !(r > 0.0 && r <= OBSERVE_RANGE_M) {
                continue;
            }
            let a = bin_angle_rad(map, b);
            let (x, y) = (f64::from(r * a.cos()), f64::from(r * a.sin()));
            self.points
                .remember(pose.0 + c * x - s * y, pose.1 + s * x + c * y);
        }
    }

    /// Puts the confirmed boundaries in the blind zone of their bins, nearer than
    /// `range_m` to the base at `pose`, into `map.polar_unknown_m` (see the module
    /// documentation).
    pub fn apply(&self, map: &mut DistanceMap, pose: (f64, f64, f64), range_m: f32) {
        let (s, c) = pose.2.sin_cos();
        let mut nearest = [f32::INFINITY; POLAR_BINS];
        for (px, py) in self.points.confirmed_points() {
            let (dx, dy) = (px - pose.0, py - pose.1);
            let (x, y) = ((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32);
            let r = x.hypot(y);
            // a NaN range is never nearer
            if r.is_nan() || r >= range_m {
                continue;
            }
            let a = y.atan2(x);
            let spread = (SPREAD_M / r.max(SPREAD_M)).atan();
            let (Some(lo), Some(hi)) = (bin_of(map, a - spread), bin_of(map, a + spread)) else {
                continue;
            };
            for (n, &view_m) in nearest[lo..=hi].iter_mut().zip(&map.polar_view_m[lo..=hi]) {
                if r < view_m && r < *n {
                    *n = r;
                }
            }
        }
        for (u, n) in map.polar_unknown_m.iter_mut().zip(nearest) {
            if !n.is_finite() {
                continue;
            }
            if *u == 0.0 || n < *u {
                *u = n;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drops::CONFIRM_FRAMES;
    use crate::path::tests::empty_map;

    /// A map seen from a chair `wall_m` before a plain wall across its way: floor seen up
    /// to the wall, the unknown from there (or from the chair, once the wall's base is in
    /// the blind zone before the view's start at 1.7 m).
    fn plain_wall_at(wall_m: f32) -> DistanceMap {
        let mut m = empty_map();
        for b in 0..POLAR_BINS {
            let a = bin_angle_rad(&m, b);
            if a.abs() > 0.5 {
                continue;
            }
            m.polar_view_m[b] = 1.7 / a.cos();
            let r = wall_m / a.cos();
            if r < m.polar_view_m[b] {
                m.polar_floor_m[b] = 0.0;
                m.polar_unknown_m[b] = 0.0;
            } else {
                m.polar_floor_m[b] = r;
                m.polar_unknown_m[b] = r;
            }
        }
        m
    }

    fn ahead(m: &DistanceMap) -> f32 {
        let b = ((0.0 - m.polar_start_rad) / m.polar_bin_rad).floor() as usize;
        m.polar_unknown_m[b]
    }

    #[test]
    fn a_plain_wall_seen_on_the_way_bounds_the_unknown_once_in_the_blind_zone() {
        let mut mem = UnseenMemory::new(2048);
        // approaching a wall at x = 3.0 (world), seen from x = 0.0, 0.3, 0.6, 0.9
        for k in 0..=CONFIRM_FRAMES {
            let x = 0.3 * f64::from(k);
            mem.observe(&plain_wall_at((3.0 - x) as f32), (x, 0.0, 0.0));
        }
        assert!(mem.confirmed() > 0);
        // from x = 1.8 the wall is 1.2 m ahead, inside the blind zone: the map says
        // "unknown from the chair", the memory puts the wall back where it is
        let mut m = plain_wall_at(1.2);
        assert_eq!(ahead(&m), 0.0);
        mem.apply(&mut m, (1.8, 0.0, 0.0), 2.0);
        assert!((ahead(&m) - 1.2).abs() < 0.06, "{}", ahead(&m));
    }

    #[test]
    fn what_was_never_seen_stays_unknown_from_the_chair() {
        let mem = UnseenMemory::new(256);
        let mut m = plain_wall_at(1.2);
        mem.apply(&mut m, (0.0, 0.0, 0.0), 2.0);
        assert_eq!(ahead(&m), 0.0);
    }

    #[test]
    fn a_boundary_later_seen_as_floor_is_forgotten() {
        let mut mem = UnseenMemory::new(2048);
        for _ in 0..CONFIRM_FRAMES {
            mem.observe(&plain_wall_at(3.0), (0.0, 0.0, 0.0));
        }
        assert!(mem.confirmed() > 0);
        // the "wall" was a hole in the floor: the next frame sees floor through to 5 m
        let mut open = empty_map();
        for b in 0..POLAR_BINS {
            open.polar_view_m[b] = 1.7;
            open.polar_floor_m[b] = 5.0;
        }
        mem.observe(&open, (0.0, 0.0, 0.0));
        assert_eq!(mem.len(), 0);
    }

    #[test]
    fn a_boundary_seen_once_is_not_put_back() {
        let mut mem = UnseenMemory::new(2048);
        mem.observe(&plain_wall_at(3.0), (0.0, 0.0, 0.0));
        let mut m = plain_wall_at(1.2);
        mem.apply(&mut m, (1.8, 0.0, 0.0), 2.0);
        assert_eq!(ahead(&m), 0.0);
    }
}
