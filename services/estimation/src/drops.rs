//! Drop-offs remembered in the odometry (world) frame.
//!
//! The camera sees the floor only from about 1.7 m ahead of the base (1.0 m high, pitched
//! 10 deg down, 26 deg half view): once a step down is nearer, its edge is out of view, and
//! the nearest missing floor the mapping reports recedes with the chair (the rays now land
//! on the lower floor beyond the edge). Without a memory the chair would creep on and drop
//! over the edge. A drop-off does not move, so its cells are remembered in the world frame
//! and put back into the scan wherever they lie nearer than `drop_memory_range_m` (the blind
//! zone); farther out the current scan is authoritative. Obstacles that can move (people)
//! are not remembered.
//!
//! A point is put back only once it has been seen in [`CONFIRM_FRAMES`] frames (within
//! 5 cm in the world): a real step is seen in every frame of the approach (about 20 frames
//! from 3 m to 1.7 m at 0.6 m/s), but the matcher's holes in a floor make a "missing floor"
//! cell now and then for one frame, and remembered for good such a cell became a wall in
//! the middle of a free corridor that stopped the chair at k_s for ever.

use ipc_types::{cell, DistanceMap, GRID_COLS, GRID_ROWS, POLAR_BINS};

/// Remembered drop-off points, world frame, with a fixed capacity (when it is full an
/// unconfirmed point goes first, else the oldest).
#[derive(Debug, Clone)]
pub struct DropMemory {
    points: Vec<DropPoint>,
    next: usize,
    capacity: usize,
    /// frames observed so far
    frame: u64,
    /// two sightings closer than this are one point, metres
    merge_m: f64,
}

#[derive(Debug, Clone, Copy)]
struct DropPoint {
    x_m: f64,
    y_m: f64,
    /// frames it was seen in, capped at [`CONFIRM_FRAMES`]
    frames: u32,
    /// the last frame it was counted in
    last_frame: u64,
}

/// Two remembered drop-off points closer than this are one, metres.
const MERGE_M: f64 = 0.05;

/// A remembered point counts once it was seen in this many frames.
pub const CONFIRM_FRAMES: u32 = 3;

impl DropMemory {
    /// An empty memory for at most `capacity` points (allocated here, once).
    pub fn new(capacity: usize) -> Self {
        Self::with_merge(capacity, MERGE_M)
    }

    /// An empty memory whose sightings closer than `merge_m` are one point.
    pub(crate) fn with_merge(capacity: usize, merge_m: f64) -> Self {
        Self {
            points: Vec::with_capacity(capacity),
            next: 0,
            capacity: capacity.max(1),
            frame: 0,
            merge_m,
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.points.clear();
        self.next = 0;
        self.frame = 0;
    }

    /// Points remembered, confirmed or not.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Points seen in at least [`CONFIRM_FRAMES`] frames (the ones [`Self::apply`] uses).
    pub fn confirmed(&self) -> usize {
        self.points
            .iter()
            .filter(|p| p.frames >= CONFIRM_FRAMES)
            .count()
    }

    /// Whether nothing is remembered.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Starts the next frame's sightings ([`Self::remember`] counts a point once per frame).
    pub(crate) fn next_frame(&mut self) {
        self.frame += 1;
    }

    /// The confirmed points (seen in at least [`CONFIRM_FRAMES`] frames), world frame.
    pub(crate) fn confirmed_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .filter(|p| p.frames >= CONFIRM_FRAMES)
            .map(|p| (p.x_m, p.y_m))
    }

    /// Forgets every point for which `gone(x_m, y_m)` holds.
    pub(crate) fn forget_where(&mut self, mut gone: impl FnMut(f64, f64) -> bool) {
        self.points.retain(|p| !gone(p.x_m, p.y_m));
        self.next = self.next.min(self.points.len().saturating_sub(1));
    }

    /// One frame's sighting of a point: counts (once per frame) for a point already
    /// remembered within the merge distance ([`MERGE_M`] for drop-offs), else remembers a
    /// new one.
    pub(crate) fn remember(&mut self, x_m: f64, y_m: f64) {
        let frame = self.frame;
        if let Some(q) = self
            .points
            .iter_mut()
            .find(|q| (q.x_m - x_m).hypot(q.y_m - y_m) < self.merge_m)
        {
            if q.last_frame != frame {
                q.last_frame = frame;
                q.frames = (q.frames + 1).min(CONFIRM_FRAMES);
            }
            return;
        }
        let new = DropPoint {
            x_m,
            y_m,
            frames: 1,
            last_frame: frame,
        };
        if self.points.len() < self.capacity {
            self.points.push(new);
            return;
        }
        // full: an unconfirmed point (noise seen once or twice) goes before a confirmed one
        match self.points.iter().position(|q| q.frames < CONFIRM_FRAMES) {
            Some(i) => self.points[i] = new,
            None => {
                self.points[self.next] = new;
                self.next = (self.next + 1) % self.capacity;
            }
        }
    }

    /// Remembers this map's drop-off cells (the nearest of each polar bin), seen from `pose`
    /// (world x, y, yaw).
    pub fn observe(&mut self, map: &DistanceMap, pose: (f64, f64, f64)) {
        let mut nearest = [(f32::INFINITY, 0.0f32, 0.0f32); POLAR_BINS];
        let c = map.grid_cell_m;
        if !(c.is_finite() && c > 0.0 && map.polar_bin_rad > 0.0) {
            return;
        }
        for r in 0..GRID_ROWS {
            for k in 0..GRID_COLS {
                if map.grid[r * GRID_COLS + k] != cell::DROP_OFF {
                    continue;
                }
                let x = map.grid_origin_x_m + (r as f32 + 0.5) * c;
                let y = map.grid_origin_y_m - (k as f32 + 0.5) * c;
                if let Some(b) = bin_of(map, y.atan2(x)) {
                    let range = x.hypot(y);
                    if range < nearest[b].0 {
                        nearest[b] = (range, x, y);
                    }
                }
            }
        }
        let (s, co) = pose.2.sin_cos();
        self.next_frame();
        for &(range, x, y) in &nearest {
            if range.is_finite() {
                let (x, y) = (f64::from(x), f64::from(y));
                self.remember(pose.0 + co * x - s * y, pose.1 + s * x + co * y);
            }
        }
    }

    /// Puts the remembered points nearer than `range_m` to the base at `pose` into the scan
    /// of `map` (the nearer range wins).
    pub fn apply(&self, map: &mut DistanceMap, pose: (f64, f64, f64), range_m: f32) {
        let (s, c) = pose.2.sin_cos();
        for p in &self.points {
            if p.frames < CONFIRM_FRAMES {
                continue;
            }
            let (dx, dy) = (p.x_m - pose.0, p.y_m - pose.1);
            let (x, y) = ((c * dx + s * dy) as f32, (-s * dx + c * dy) as f32);
            let range = x.hypot(y);
            // a NaN range is never nearer
            if range.is_nan() || range >= range_m {
                continue;
            }
            if let Some(b) = bin_of(map, y.atan2(x)) {
                if range < map.polar_range_m[b] {
                    map.polar_range_m[b] = range;
                }
            }
        }
    }
}

/// The polar bin of `angle_rad` in `map`'s scan.
pub(crate) fn bin_of(map: &DistanceMap, angle_rad: f32) -> Option<usize> {
    let b = ((angle_rad - map.polar_start_rad) / map.polar_bin_rad).floor();
    (b.is_finite() && b >= 0.0 && (b as usize) < POLAR_BINS).then_some(b as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::open_map;

    /// A map whose grid has a drop-off row at `x_m` ahead, from y = -0.5 to 0.5.
    fn drop_at(x_m: f32) -> DistanceMap {
        let mut m = open_map();
        m.grid_cell_m = 0.05;
        m.grid_origin_x_m = 0.0;
        m.grid_origin_y_m = 2.0;
        let r = (x_m / 0.05) as usize;
        for k in 30..50 {
            m.grid[r * GRID_COLS + k] = cell::DROP_OFF;
        }
        m
    }

    #[test]
    fn a_drop_seen_far_stays_in_the_scan_once_out_of_view() {
        let mut mem = DropMemory::new(256);
        // seen 2.5 m ahead from the start, in three frames
        for _ in 0..CONFIRM_FRAMES {
            mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        }
        assert!(!mem.is_empty());
        assert_eq!(mem.confirmed(), mem.len());
        // 1.5 m later the camera no longer sees it: the scan is empty, the memory is not
        let mut m = open_map();
        mem.apply(&mut m, (1.5, 0.0, 0.0), 2.0);
        let ahead = ((0.0 - m.polar_start_rad) / m.polar_bin_rad).floor() as usize;
        let nearest = m.polar_range_m[ahead - 6..=ahead + 6]
            .iter()
            .copied()
            .fold(f32::INFINITY, f32::min);
        assert!((nearest - 1.025).abs() < 0.03, "{nearest}");
        // farther than the blind zone the current scan decides
        let mut m = open_map();
        mem.apply(&mut m, (0.0, 0.0, 0.0), 2.0);
        assert!(m.polar_range_m.iter().all(|r| r.is_infinite()));
        // seen again from the same place: no duplicates
        let n = mem.len();
        mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        assert_eq!(mem.len(), n);
    }

    /// One frame's "missing floor" (a hole in the matcher's floor) is not a step: it is
    /// never put back into the scan, however near the chair comes.
    #[test]
    fn a_drop_seen_in_one_frame_only_is_not_put_back() {
        let mut mem = DropMemory::new(256);
        mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        mem.observe(&open_map(), (0.0, 0.0, 0.0));
        mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0)); // the same frame's point, seen twice
        assert_eq!(mem.confirmed(), 0);
        let mut m = open_map();
        mem.apply(&mut m, (1.5, 0.0, 0.0), 2.0);
        assert!(m.polar_range_m.iter().all(|r| r.is_infinite()));
        // a third sighting confirms it
        mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        assert!(mem.confirmed() > 0);
        mem.apply(&mut m, (1.5, 0.0, 0.0), 2.0);
        assert!(m.polar_range_m.iter().any(|r| r.is_finite()));
    }

    /// When the memory is full, noise seen once goes before a confirmed step.
    #[test]
    fn a_full_memory_drops_unconfirmed_points_first() {
        let mut mem = DropMemory::new(64);
        for _ in 0..CONFIRM_FRAMES {
            mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        }
        let confirmed = mem.confirmed();
        assert!(confirmed > 0 && confirmed < 64, "{confirmed}");
        for i in 0..40 {
            mem.observe(&drop_at(2.5), (10.0 + f64::from(i), 0.0, 0.0));
        }
        assert_eq!(mem.len(), 64);
        assert_eq!(mem.confirmed(), confirmed);
    }

    #[test]
    fn the_capacity_is_kept() {
        let mut mem = DropMemory::new(8);
        for i in 0..20 {
            mem.observe(&drop_at(2.5), (f64::from(i), 0.0, 0.0));
        }
        assert_eq!(mem.len(), 8);
    }
}
