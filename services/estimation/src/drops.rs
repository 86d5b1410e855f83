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

use ipc_types::{cell, DistanceMap, GRID_COLS, GRID_ROWS, POLAR_BINS};

/// Remembered drop-off points, world frame, with a fixed capacity (the oldest go first).
#[derive(Debug, Clone)]
pub struct DropMemory {
    points: Vec<(f64, f64)>,
    next: usize,
    capacity: usize,
}

/// Two remembered points closer than this are one, metres.
const MERGE_M: f64 = 0.05;

impl DropMemory {
    /// An empty memory for at most `capacity` points (allocated here, once).
    pub fn new(capacity: usize) -> Self {
        Self {
            points: Vec::with_capacity(capacity),
            next: 0,
            capacity: capacity.max(1),
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.points.clear();
        self.next = 0;
    }

    /// Points remembered.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether nothing is remembered.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    fn remember(&mut self, p: (f64, f64)) {
        if self
            .points
            .iter()
            .any(|q| (q.0 - p.0).hypot(q.1 - p.1) < MERGE_M)
        {
            return;
        }
        if self.points.len() < self.capacity {
            self.points.push(p);
        } else {
            self.points[self.next] = p;
            self.next = (self.next + 1) % self.capacity;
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
        for &(range, x, y) in &nearest {
            if range.is_finite() {
                let (x, y) = (f64::from(x), f64::from(y));
                self.remember((pose.0 + co * x - s * y, pose.1 + s * x + co * y));
            }
        }
    }

    /// Puts the remembered points nearer than `range_m` to the base at `pose` into the scan
    /// of `map` (the nearer range wins).
    pub fn apply(&self, map: &mut DistanceMap, pose: (f64, f64, f64), range_m: f32) {
        let (s, c) = pose.2.sin_cos();
        for &(wx, wy) in &self.points {
            let (dx, dy) = (wx - pose.0, wy - pose.1);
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

fn bin_of(map: &DistanceMap, angle_rad: f32) -> Option<usize> {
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
        // seen 2.5 m ahead from the start
        mem.observe(&drop_at(2.5), (0.0, 0.0, 0.0));
        assert!(!mem.is_empty());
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

    #[test]
    fn the_capacity_is_kept() {
        let mut mem = DropMemory::new(8);
        for i in 0..20 {
            mem.observe(&drop_at(2.5), (f64::from(i), 0.0, 0.0));
        }
        assert_eq!(mem.len(), 8);
    }
}
