//! The fused local map: a rolling occupancy grid in the odometry (world) frame around the
//! chair, updated from every distance map by a Bayesian log-odds update per cell (the
//! thesis's recursive estimation, applied to space instead of to a freespace's width).
//!
//! The camera sees 66 degrees ahead and no floor nearer than about 0.9 m before the chair's
//! front; one frame's scan forgets the box the chair is passing beside, the jambs of the
//! door it is in and the drop-off under its front casters. The map keeps them.
//!
//! Per cell the map holds `L = log(p / (1 - p))` of "occupied" (an obstacle between the
//! floor and the chair height, or a step down), starting at 0 (no evidence), and two flags:
//! whether the cell was ever in view, and whether its freedom is only assumed (below).
//!
//! Per distance map, seen from the chair's pose `(x, y, yaw)`:
//! 1. the window re-centres on the chair; rows and columns that leave it are forgotten
//!    (they are farther than [`HALF_SIDE_M`] and are seen again before they matter);
//! 2. every obstacle and drop-off cell of the frame's grid adds [`L_HIT`] to the local cell
//!    its centre falls in (a forward splat, so a one-cell wall at an angle has no holes);
//! 3. every other local cell inside the frame's grid takes the frame cell under its centre:
//!    floor seen ([`cell::FREE`], and [`cell::OVERHEAD`], which the chair passes under) adds
//!    [`L_MISS`]; in view and unseen ([`cell::UNKNOWN`]) adds nothing and marks the cell
//!    as viewed; out of view adds nothing. So a person who walked on is cleared as soon as
//!    the camera sees floor where they stood, and what is out of view keeps what was seen;
//! 4. the blind zone in front: a cell never in view, nearer than where its polar bin's
//!    view of the floor begins, in a bin whose floor is seen from where the view begins
//!    (the mapping's `polar_unknown_m` is not 0) and with no obstacle before it, is
//!    *assumed* free at [`L_ASSUMED`]: this is the statement the per-frame scan has always
//!    made about the blind zone (an object there tall enough to matter hides the floor
//!    seen beyond it), made once and never over evidence. A cell that was ever in view and
//!    unseen is never assumed free;
//! 5. the chair's own footprint is free (the chair stands there): [`L_MIN`]; at the first
//!    frame the cells within the estimator's `start_clearance_m` around it are assumed free
//!    too ([`LocalMap::assume_free_around`]: the camera never sees beside the chair, and a
//!    chair that could not turn before it had driven its own length would be useless);
//! 6. movers: an obstacle seen on a cell whose floor had been seen free marks the cell
//!    *transient* (a person walked there; a static object is seen as an obstacle from the
//!    first sight). Where such a cell has no floor in view (the person's feet hide it, or
//!    it has entered the blind zone), it is still seen through: when the frame's polar bin
//!    through it has no obstacle nearer than the cell plus [`TRANSIENT_MARGIN_M`], and the
//!    camera sees everything taller than [`TRANSIENT_HEIGHT_M`] at the cell's range (the
//!    lower edge of the view, from where the floor view begins up to the camera), the cell
//!    takes [`L_MISS`]: a person who walked on is cleared even where the floor under them
//!    cannot be seen. A static object lower than that height which was first seen as
//!    floor (matcher noise far away) and is in that band would be cleared wrongly; the
//!    band is narrow (about 1.3 to 1.7 m from the base with the default camera).
//!
//! `L` is clamped to `[L_MIN, L_MAX]` so that a stale belief changes in a few frames: an
//! obstacle on floor seen free for long needs two hits, a person gone from cells seen
//! occupied for long is cleared in seven misses (half a second at 15 Hz).
//!
//! A cell reads [`CellState::Occupied`] above [`L_OCCUPIED`], [`CellState::Free`] below
//! [`L_FREE`], else [`CellState::Unknown`]: absence of evidence is unknown, never free.
//! Everything is allocated in [`LocalMap::new`]; nothing is allocated per frame.

use ipc_types::{cell, DistanceMap, GRID_COLS, GRID_ROWS, POLAR_BINS};

/// Cells per side of the window.
pub const SIDE_CELLS: usize = 160;
/// Cell side, metres.
pub const CELL_M: f64 = 0.05;
/// Half the window's side, metres: what is farther from the chair is forgotten.
pub const HALF_SIDE_M: f64 = SIDE_CELLS as f64 * CELL_M / 2.0;

/// Log-odds added by an obstacle or drop-off seen in a cell.
pub const L_HIT: f32 = 0.9;
/// Log-odds added by floor seen in a cell.
pub const L_MISS: f32 = -0.4;
/// Log-odds of a blind-zone cell assumed free (step 4 of the module documentation).
pub const L_ASSUMED: f32 = -0.6;
/// Lowest log-odds (also the chair's own footprint).
pub const L_MIN: f32 = -1.2;
/// Highest log-odds.
pub const L_MAX: f32 = 2.0;
/// A cell is occupied above this log-odds (p > 0.62: one hit on a cell without evidence).
pub const L_OCCUPIED: f32 = 0.5;
/// A cell is free below this log-odds (p < 0.38: two misses on a cell without evidence).
pub const L_FREE: f32 = -0.5;

/// Where an obstacle cell of the frame is splatted, in cell units from its corner.
const SUBPOINTS: [(f64, f64); 4] = [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)];

const VIEWED: u8 = 1;
const ASSUMED: u8 = 2;
const DROP: u8 = 4;
const TRANSIENT: u8 = 8;

/// A transient obstacle (step 6 of the module documentation) is cleared only where the
/// camera sees everything taller than this, metres.
pub const TRANSIENT_HEIGHT_M: f32 = 0.3;
/// ... and only nearer than the bin's nearest obstacle by this, metres.
pub const TRANSIENT_MARGIN_M: f32 = 0.2;

/// What the map says about one cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// no evidence either way, or evidence that does not decide
    Unknown,
    /// floor seen (or under the chair, or the blind zone's assumption)
    Free,
    /// an obstacle or a step down
    Occupied,
}

/// The chair's footprint: a rectangle in `base` (x forward from the base origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// front ahead of the base origin, metres
    pub front_m: f32,
    /// rear behind the base origin, metres (positive)
    pub rear_m: f32,
    /// half the width, metres
    pub half_width_m: f32,
}

impl Footprint {
    /// Whether `(x, y)` in `base` lies in the footprint grown by `margin_m`.
    pub fn contains(&self, x_m: f32, y_m: f32, margin_m: f32) -> bool {
        x_m <= self.front_m + margin_m
            && x_m >= -self.rear_m - margin_m
            && y_m.abs() <= self.half_width_m + margin_m
    }
}

/// A world pose: x, y (metres) and yaw (radians, left positive).
pub type Pose = (f64, f64, f64);

/// The rolling occupancy grid. See the module documentation.
#[derive(Debug, Clone)]
pub struct LocalMap {
    log_odds: Vec<f32>,
    flags: Vec<u8>,
    /// frame number of the last hit per cell (one hit per frame)
    hit_frame: Vec<u32>,
    frame: u32,
    /// world cell index of the window's first column (x) and row (y)
    min_ix: i64,
    min_iy: i64,
    centred: bool,
    /// the camera ahead of the base and above the floor, metres
    camera_forward_m: f32,
    camera_height_m: f32,
}

impl Default for LocalMap {
    fn default() -> Self {
        Self::new()
    }
}

/// The world cell index of a coordinate, metres (`None` when not a number or absurdly far).
fn cell_index(v_m: f64) -> Option<i64> {
    let i = (v_m / CELL_M).floor();
    (i.is_finite() && i.abs() < 1.0e12).then_some(i as i64)
}

impl LocalMap {
    /// An empty map (everything unknown), allocated once.
    pub fn new() -> Self {
        let n = SIDE_CELLS * SIDE_CELLS;
        Self {
            log_odds: vec![0.0; n],
            flags: vec![0; n],
            hit_frame: vec![0; n],
            frame: 0,
            min_ix: 0,
            min_iy: 0,
            centred: false,
            camera_forward_m: 0.30,
            camera_height_m: 1.0,
        }
    }

    /// Sets where the camera is (ahead of the base origin and above the floor, metres;
    /// defaults 0.30 and 1.0): step 6 of the module documentation needs it. Values that
    /// are not positive numbers are ignored.
    pub fn set_camera(&mut self, forward_m: f32, height_m: f32) {
        if forward_m.is_finite() && height_m.is_finite() && height_m > 0.0 {
            self.camera_forward_m = forward_m;
            self.camera_height_m = height_m;
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.forget_all();
        self.frame = 0;
        self.centred = false;
    }

    /// World cell index of the window's lower-left corner (x, y).
    pub fn origin_index(&self) -> (i64, i64) {
        (self.min_ix, self.min_iy)
    }

    /// The world coordinates of the window's lower-left corner, metres.
    pub fn origin_m(&self) -> (f64, f64) {
        (self.min_ix as f64 * CELL_M, self.min_iy as f64 * CELL_M)
    }

    /// The ring slot of world cell `(ix, iy)`, when it lies in the window.
    fn slot(&self, ix: i64, iy: i64) -> Option<usize> {
        let n = SIDE_CELLS as i64;
        if !self.centred
            || ix < self.min_ix
            || iy < self.min_iy
            || ix >= self.min_ix + n
            || iy >= self.min_iy + n
        {
            return None;
        }
        Some((iy.rem_euclid(n) * n + ix.rem_euclid(n)) as usize)
    }

    /// The state of world cell `(ix, iy)`; outside the window it is unknown.
    pub fn state_at_index(&self, ix: i64, iy: i64) -> CellState {
        match self.slot(ix, iy) {
            Some(s) => classify(self.log_odds[s]),
            None => CellState::Unknown,
        }
    }

    /// The state of the cell holding world point `(x, y)`, metres.
    pub fn state_at(&self, x_m: f64, y_m: f64) -> CellState {
        match (cell_index(x_m), cell_index(y_m)) {
            (Some(ix), Some(iy)) => self.state_at_index(ix, iy),
            _ => CellState::Unknown,
        }
    }

    /// The log-odds of world cell `(ix, iy)` (0 outside the window).
    pub fn log_odds_at_index(&self, ix: i64, iy: i64) -> f32 {
        self.slot(ix, iy).map_or(0.0, |s| self.log_odds[s])
    }

    /// Whether world cell `(ix, iy)` holds a step down seen (and not yet seen cleared).
    pub fn is_drop_at_index(&self, ix: i64, iy: i64) -> bool {
        self.slot(ix, iy).is_some_and(|s| {
            self.flags[s] & DROP != 0 && classify(self.log_odds[s]) == CellState::Occupied
        })
    }

    /// Whether world cell `(ix, iy)` is free only by the blind zone's assumption.
    pub fn is_assumed_at_index(&self, ix: i64, iy: i64) -> bool {
        self.slot(ix, iy)
            .is_some_and(|s| self.flags[s] & (ASSUMED | VIEWED) == ASSUMED)
    }

    /// The window as `map/local` carries it: the cell codes ([`ipc_types::local_cell`]),
    /// row-major from its lower-left corner (rows along +y, columns along +x), and its
    /// corner in the odometry frame, into `out` (the header and pose are the caller's).
    pub fn message_cells_into(&self, out: &mut ipc_types::LocalMap) {
        use ipc_types::local_cell;
        const _: () = assert!(SIDE_CELLS == ipc_types::LOCAL_MAP_SIDE);
        let n = SIDE_CELLS;
        out.cell_m = CELL_M as f32;
        out.side_cells = n as u32;
        let (ox, oy) = self.origin_m();
        out.origin_x_m = ox;
        out.origin_y_m = oy;
        for r in 0..n {
            let iy = self.min_iy + r as i64;
            for c in 0..n {
                let ix = self.min_ix + c as i64;
                out.cells[r * n + c] = match self.slot(ix, iy) {
                    None => local_cell::UNKNOWN,
                    Some(s) => match classify(self.log_odds[s]) {
                        CellState::Unknown => local_cell::UNKNOWN,
                        CellState::Free if self.flags[s] & (ASSUMED | VIEWED) == ASSUMED => {
                            local_cell::ASSUMED_FREE
                        }
                        CellState::Free => local_cell::FREE,
                        CellState::Occupied if self.flags[s] & DROP != 0 => local_cell::DROP_OFF,
                        CellState::Occupied => local_cell::OCCUPIED,
                    },
                };
            }
        }
    }

    /// The log-odds of the window, row-major from its lower-left corner (rows along +y,
    /// columns along +x), into `out` (`SIDE_CELLS^2` entries; nothing when shorter): each
    /// row is its ring row rotated, two copies.
    pub fn window_log_odds_into(&self, out: &mut [f32]) {
        let n = SIDE_CELLS;
        if out.len() < n * n {
            return;
        }
        if !self.centred {
            out[..n * n].fill(0.0);
            return;
        }
        let shift = self.min_ix.rem_euclid(n as i64) as usize;
        for r in 0..n {
            let ring = (self.min_iy + r as i64).rem_euclid(n as i64) as usize;
            let src = &self.log_odds[ring * n..(ring + 1) * n];
            let dst = &mut out[r * n..(r + 1) * n];
            dst[..n - shift].copy_from_slice(&src[shift..]);
            dst[n - shift..].copy_from_slice(&src[..shift]);
        }
    }

    /// Centres the window on world point `(x, y)` without an observation (for building a
    /// map by hand: tests, benches, previews). Returns false when the point is not a number.
    pub fn centre_on(&mut self, x_m: f64, y_m: f64) -> bool {
        self.recentre(x_m, y_m)
    }

    /// Sets the cell holding world point `(x, y)` to `state` as if seen so (for building a
    /// map by hand); a point outside the window changes nothing.
    pub fn set_state_at(&mut self, x_m: f64, y_m: f64, state: CellState) {
        let (Some(ix), Some(iy)) = (cell_index(x_m), cell_index(y_m)) else {
            return;
        };
        if let Some(s) = self.slot(ix, iy) {
            (self.log_odds[s], self.flags[s]) = match state {
                CellState::Unknown => (0.0, 0),
                CellState::Free => (L_MIN, VIEWED),
                CellState::Occupied => (L_MAX, VIEWED),
            };
        }
    }

    /// Centres the window on `(x, y)`, forgetting the rows and columns that leave it.
    /// Returns false (and changes nothing) when the point is not a number.
    fn recentre(&mut self, x_m: f64, y_m: f64) -> bool {
        let (Some(cx), Some(cy)) = (cell_index(x_m), cell_index(y_m)) else {
            return false;
        };
        let n = SIDE_CELLS as i64;
        let (new_x, new_y) = (cx - n / 2, cy - n / 2);
        if !self.centred {
            self.min_ix = new_x;
            self.min_iy = new_y;
            self.centred = true;
            return true;
        }
        // columns (x) and rows (y) that leave: their slots are reused by the ones that
        // enter
        self.roll(self.min_ix, new_x, |k| {
            (0..SIDE_CELLS).map(move |r| r * SIDE_CELLS + k)
        });
        self.min_ix = new_x;
        self.roll(self.min_iy, new_y, |k| {
            (0..SIDE_CELLS).map(move |c| k * SIDE_CELLS + c)
        });
        self.min_iy = new_y;
        true
    }

    /// Forgets the slots of the lines that enter when the window's first line moves from
    /// `old` to `new` (world indices); `line(k)` lists the slots of ring line k.
    fn roll<I: Iterator<Item = usize>>(&mut self, old: i64, new: i64, line: impl Fn(usize) -> I) {
        let n = SIDE_CELLS as i64;
        let d = new - old;
        if d.abs() >= n {
            self.forget_all();
            return;
        }
        let entering = if d > 0 {
            (old + n)..(new + n)
        } else {
            new..old
        };
        for i in entering {
            for s in line(i.rem_euclid(n) as usize) {
                self.forget(s);
            }
        }
    }

    fn forget(&mut self, s: usize) {
        self.log_odds[s] = 0.0;
        self.flags[s] = 0;
        self.hit_frame[s] = 0;
    }

    fn forget_all(&mut self) {
        self.log_odds.fill(0.0);
        self.flags.fill(0);
        self.hit_frame.fill(0);
    }

    /// Takes one distance map seen from `pose`, and the chair's footprint there. A map
    /// whose grid geometry is unusable (its cell side not a positive number) only marks the
    /// footprint; a pose that is not a number changes nothing (returns false).
    pub fn update(&mut self, map: &DistanceMap, pose: Pose, footprint: &Footprint) -> bool {
        if !(pose.0.is_finite() && pose.1.is_finite() && pose.2.is_finite()) {
            return false;
        }
        if !self.recentre(pose.0, pose.1) {
            return false;
        }
        self.frame = self.frame.wrapping_add(1).max(1);
        let c = map.grid_cell_m;
        let usable = c.is_finite()
            && c > 0.0
            && map.grid_origin_x_m.is_finite()
            && map.grid_origin_y_m.is_finite()
            && map.polar_bin_rad.is_finite()
            && map.polar_bin_rad > 0.0
            && map.polar_start_rad.is_finite();
        if usable {
            self.splat_hits(map, pose);
            self.sample_frame(map, pose);
        }
        self.mark_footprint(pose, footprint);
        true
    }

    /// Step 2: obstacle and drop-off cells of the frame's grid, forward.
    fn splat_hits(&mut self, map: &DistanceMap, pose: Pose) {
        let (s, co) = pose.2.sin_cos();
        let c = f64::from(map.grid_cell_m);
        let (ox, oy) = (
            f64::from(map.grid_origin_x_m),
            f64::from(map.grid_origin_y_m),
        );
        for r in 0..GRID_ROWS {
            for k in 0..GRID_COLS {
                let code = map.grid[r * GRID_COLS + k];
                if code != cell::OBSTACLE && code != cell::DROP_OFF {
                    continue;
                }
                // four points per cell: a wall one cell thick at an angle stays closed
                for (sx, sy) in SUBPOINTS {
                    let x = ox + (r as f64 + sx) * c;
                    let y = oy - (k as f64 + sy) * c;
                    let (wx, wy) = (pose.0 + co * x - s * y, pose.1 + s * x + co * y);
                    let (Some(ix), Some(iy)) = (cell_index(wx), cell_index(wy)) else {
                        continue;
                    };
                    if let Some(slot) = self.slot(ix, iy) {
                        self.hit(slot, code == cell::DROP_OFF);
                    }
                }
            }
        }
    }

    /// One hit on `slot` (at most one per frame).
    fn hit(&mut self, slot: usize, drop: bool) {
        if self.hit_frame[slot] == self.frame {
            return;
        }
        self.hit_frame[slot] = self.frame;
        let was = self.flags[slot];
        if classify(self.log_odds[slot]) == CellState::Free && was & (VIEWED | ASSUMED) == VIEWED {
            // an obstacle on floor seen free: something moved there
            self.flags[slot] |= TRANSIENT;
        }
        self.log_odds[slot] = (self.log_odds[slot] + L_HIT).clamp(L_MIN, L_MAX);
        self.flags[slot] = (self.flags[slot] | VIEWED) & !ASSUMED;
        if drop {
            self.flags[slot] |= DROP;
        }
    }

    /// Steps 3 and 4: every local cell inside the frame's grid, by the frame cell under its
    /// centre.
    fn sample_frame(&mut self, map: &DistanceMap, pose: Pose) {
        let (s, co) = pose.2.sin_cos();
        let c = f64::from(map.grid_cell_m);
        let (ox, oy) = (
            f64::from(map.grid_origin_x_m),
            f64::from(map.grid_origin_y_m),
        );
        let (len_x, len_y) = (GRID_ROWS as f64 * c, GRID_COLS as f64 * c);
        // the frame grid's corners in the world, for the window cells to visit
        let corners = [
            (ox, oy),
            (ox + len_x, oy),
            (ox, oy - len_y),
            (ox + len_x, oy - len_y),
        ];
        let (mut lo_x, mut hi_x, mut lo_y, mut hi_y) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in corners {
            let (wx, wy) = (pose.0 + co * x - s * y, pose.1 + s * x + co * y);
            lo_x = lo_x.min(wx);
            hi_x = hi_x.max(wx);
            lo_y = lo_y.min(wy);
            hi_y = hi_y.max(wy);
        }
        let n = SIDE_CELLS as i64;
        let (Some(a), Some(b), Some(e), Some(f)) = (
            cell_index(lo_x),
            cell_index(hi_x),
            cell_index(lo_y),
            cell_index(hi_y),
        ) else {
            return;
        };
        let (ix0, ix1) = (a.max(self.min_ix), b.min(self.min_ix + n - 1));
        let (iy0, iy1) = (e.max(self.min_iy), f.min(self.min_iy + n - 1));
        let bin_end = map.polar_start_rad + POLAR_BINS as f32 * map.polar_bin_rad;
        for iy in iy0..=iy1 {
            let wy = (iy as f64 + 0.5) * CELL_M - pose.1;
            for ix in ix0..=ix1 {
                let wx = (ix as f64 + 0.5) * CELL_M - pose.0;
                // into base
                let (x, y) = (co * wx + s * wy, -s * wx + co * wy);
                let r = ((x - ox) / c).floor();
                let k = ((oy - y) / c).floor();
                if !(r >= 0.0 && k >= 0.0 && r < GRID_ROWS as f64 && k < GRID_COLS as f64) {
                    continue;
                }
                let code = map.grid[r as usize * GRID_COLS + k as usize];
                let Some(slot) = self.slot(ix, iy) else {
                    continue;
                };
                if self.hit_frame[slot] == self.frame {
                    continue;
                }
                match code {
                    cell::FREE | cell::OVERHEAD => {
                        self.log_odds[slot] = (self.log_odds[slot] + L_MISS).clamp(L_MIN, L_MAX);
                        self.flags[slot] |= VIEWED;
                        self.flags[slot] &= !ASSUMED;
                        if classify(self.log_odds[slot]) != CellState::Occupied {
                            self.flags[slot] &= !DROP;
                        }
                        if classify(self.log_odds[slot]) == CellState::Free {
                            self.flags[slot] &= !TRANSIENT;
                        }
                    }
                    cell::UNKNOWN | cell::OUT_OF_VIEW
                        if self.flags[slot] & TRANSIENT != 0
                            && self.seen_through(map, x as f32, y as f32, bin_end) =>
                    {
                        self.log_odds[slot] = (self.log_odds[slot] + L_MISS).clamp(L_MIN, L_MAX);
                        if classify(self.log_odds[slot]) == CellState::Free {
                            self.flags[slot] &= !(TRANSIENT | DROP);
                        }
                    }
                    cell::UNKNOWN => {
                        self.flags[slot] |= VIEWED;
                    }
                    cell::OUT_OF_VIEW if self.flags[slot] & (VIEWED | ASSUMED) == 0 => {
                        let (xf, yf) = (x as f32, y as f32);
                        if blind_zone_seen(map, xf, yf, bin_end) {
                            self.log_odds[slot] = L_ASSUMED;
                            self.flags[slot] |= ASSUMED;
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// Step 6: whether `(x, y)` in `base` is seen through for a transient obstacle.
    fn seen_through(&self, map: &DistanceMap, x: f32, y: f32, bin_end: f32) -> bool {
        let Some(b) = bin_in_view(map, x, y, bin_end) else {
            return false;
        };
        let range = x.hypot(y);
        let view = map.polar_view_m[b];
        if !(view.is_finite() && range + TRANSIENT_MARGIN_M < map.polar_range_m[b]) {
            return false;
        }
        // the lower edge of the view at `range`: 0 where the floor view begins, the
        // camera's height at the camera
        let span = (view - self.camera_forward_m).max(1.0e-3);
        let low = self.camera_height_m * ((view - range) / span).clamp(0.0, 1.0);
        low <= TRANSIENT_HEIGHT_M
    }

    /// The start-up assumption: cells within `grow_m` of the footprint at `pose` (the
    /// footprint itself excluded, it is free anyway) that hold no evidence are assumed free
    /// like the blind zone. Called once, at the first frame: the camera never sees beside or
    /// behind the chair, so without it a chair that has not yet driven its own length could
    /// not turn at all. A pose that is not a number changes nothing.
    pub fn assume_free_around(&mut self, pose: Pose, fp: &Footprint, grow_m: f32) {
        let usable = pose.0.is_finite()
            && pose.1.is_finite()
            && pose.2.is_finite()
            && grow_m.is_finite()
            && grow_m > 0.0;
        if !usable {
            return;
        }
        if !self.centred && !self.recentre(pose.0, pose.1) {
            return;
        }
        let grown = Footprint {
            front_m: fp.front_m + grow_m,
            rear_m: fp.rear_m + grow_m,
            half_width_m: fp.half_width_m + grow_m,
        };
        self.each_cell_in(pose, &grown, |map, slot| {
            if map.flags[slot] & (VIEWED | ASSUMED) == 0 && map.log_odds[slot] == 0.0 {
                map.log_odds[slot] = L_ASSUMED;
                map.flags[slot] |= ASSUMED;
            }
        });
    }

    /// Calls `f` with every window slot whose cell centre lies in `fp` at `pose`.
    fn each_cell_in(&mut self, pose: Pose, fp: &Footprint, mut f: impl FnMut(&mut Self, usize)) {
        let (s, co) = pose.2.sin_cos();
        let reach = f64::from(fp.front_m.max(fp.rear_m).hypot(fp.half_width_m)) + CELL_M;
        let (Some(a), Some(b), Some(e), Some(g)) = (
            cell_index(pose.0 - reach),
            cell_index(pose.0 + reach),
            cell_index(pose.1 - reach),
            cell_index(pose.1 + reach),
        ) else {
            return;
        };
        for iy in e..=g {
            let wy = (iy as f64 + 0.5) * CELL_M - pose.1;
            for ix in a..=b {
                let wx = (ix as f64 + 0.5) * CELL_M - pose.0;
                let (x, y) = ((co * wx + s * wy) as f32, (-s * wx + co * wy) as f32);
                if !fp.contains(x, y, 0.0) {
                    continue;
                }
                if let Some(slot) = self.slot(ix, iy) {
                    f(self, slot);
                }
            }
        }
    }

    /// Step 5: the chair's footprint at `pose` is free.
    fn mark_footprint(&mut self, pose: Pose, fp: &Footprint) {
        self.each_cell_in(pose, fp, |map, slot| {
            map.log_odds[slot] = L_MIN;
            map.flags[slot] = (map.flags[slot] | VIEWED) & !(ASSUMED | DROP | TRANSIENT);
        });
    }
}

/// Colours of [`LocalMap::picture_rgb`].
pub mod palette {
    /// floor seen free
    pub const FREE: [u8; 3] = [250, 250, 250];
    /// free by the blind zone's assumption only
    pub const ASSUMED: [u8; 3] = [205, 225, 245];
    /// unknown (no evidence, or in view and unseen)
    pub const UNKNOWN: [u8; 3] = [150, 150, 150];
    /// an obstacle
    pub const OCCUPIED: [u8; 3] = [20, 20, 20];
    /// a step down
    pub const DROP: [u8; 3] = [200, 40, 40];
    /// the chair's footprint
    pub const CHAIR: [u8; 3] = [30, 160, 60];
}

impl LocalMap {
    /// The window as an RGB picture (`SIDE_CELLS` pixels a side, +x to the right, +y up),
    /// the footprint at `pose` outlined: free white, assumed free pale blue, unknown grey,
    /// obstacles black, steps down red, the chair green.
    pub fn picture_rgb(&self, pose: Pose, footprint: &Footprint) -> Vec<u8> {
        let mut msg = ipc_types::LocalMap::default();
        self.message_cells_into(&mut msg);
        message_picture_rgb(&msg, pose, footprint)
    }
}

/// A `map/local` message as an RGB picture (`side_cells` pixels a side, +x to the right, +y
/// up; [`palette`]), the footprint at `pose` (odometry frame) outlined.
pub fn message_picture_rgb(
    msg: &ipc_types::LocalMap,
    pose: Pose,
    footprint: &Footprint,
) -> Vec<u8> {
    use ipc_types::local_cell;
    let n = ipc_types::LOCAL_MAP_SIDE;
    let cell = f64::from(msg.cell_m);
    let mut px = vec![0u8; n * n * 3];
    let (s, c) = pose.2.sin_cos();
    for row in 0..n {
        let r = n - 1 - row;
        for col in 0..n {
            let mut rgb = match msg.cells[r * n + col] {
                local_cell::FREE => palette::FREE,
                local_cell::ASSUMED_FREE => palette::ASSUMED,
                local_cell::OCCUPIED => palette::OCCUPIED,
                local_cell::DROP_OFF => palette::DROP,
                _ => palette::UNKNOWN,
            };
            // the footprint's outline: cells inside it with a neighbour outside
            let (wx, wy) = (
                msg.origin_x_m + (col as f64 + 0.5) * cell - pose.0,
                msg.origin_y_m + (r as f64 + 0.5) * cell - pose.1,
            );
            let (x, y) = ((c * wx + s * wy) as f32, (-s * wx + c * wy) as f32);
            if footprint.contains(x, y, 0.0) && !footprint.contains(x, y, -(cell as f32)) {
                rgb = palette::CHAIR;
            }
            px[(row * n + col) * 3..(row * n + col) * 3 + 3].copy_from_slice(&rgb);
        }
    }
    px
}

/// The state of a log-odds value.
pub fn classify(l: f32) -> CellState {
    if l > L_OCCUPIED {
        CellState::Occupied
    } else if l < L_FREE {
        CellState::Free
    } else {
        CellState::Unknown
    }
}

/// The polar bin of `(x, y)` in `base`, ahead of the base and inside the scan.
fn bin_in_view(map: &DistanceMap, x: f32, y: f32, bin_end: f32) -> Option<usize> {
    if x <= 0.0 {
        return None;
    }
    let a = y.atan2(x);
    if !(a >= map.polar_start_rad && a < bin_end) {
        return None;
    }
    let b = ((a - map.polar_start_rad) / map.polar_bin_rad).floor();
    (b >= 0.0 && (b as usize) < POLAR_BINS).then_some(b as usize)
}

/// Whether `(x, y)` in `base` lies in a polar bin's blind zone in front, nearer than where
/// the bin's view of the floor begins, in a bin whose floor is seen from there with no
/// obstacle nearer than the point.
fn blind_zone_seen(map: &DistanceMap, x: f32, y: f32, bin_end: f32) -> bool {
    let Some(b) = bin_in_view(map, x, y, bin_end) else {
        return false;
    };
    let range = x.hypot(y);
    let view = map.polar_view_m[b];
    view.is_finite()
        && range < view
        && map.polar_floor_m[b] > 0.0
        && map.polar_unknown_m[b] != 0.0
        && map.polar_range_m[b] > range
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::eval::open_map;

    /// The referee's default footprint.
    pub(crate) const FP: Footprint = Footprint {
        front_m: 0.85,
        rear_m: 0.25,
        half_width_m: 0.32,
    };

    /// A frame seen from `pose` whose grid sees floor from 1.7 m to 6 m everywhere in a
    /// 66-degree view, except where `world(x, y)` (world coordinates) gives another code.
    fn frame_at(pose: Pose, world: impl Fn(f64, f64) -> Option<u8>) -> DistanceMap {
        let mut m = open_map();
        m.grid_cell_m = 0.05;
        m.grid_origin_x_m = 0.0;
        m.grid_origin_y_m = 2.0;
        let half_fov = 33.0f32.to_radians();
        let (s, c) = pose.2.sin_cos();
        for r in 0..GRID_ROWS {
            for k in 0..GRID_COLS {
                let x = (r as f32 + 0.5) * 0.05;
                let y = 2.0 - (k as f32 + 0.5) * 0.05;
                let in_view = y.atan2(x).abs() < half_fov && x.hypot(y) >= 1.7;
                let (xd, yd) = (f64::from(x), f64::from(y));
                let (wx, wy) = (pose.0 + c * xd - s * yd, pose.1 + s * xd + c * yd);
                m.grid[r * GRID_COLS + k] = if in_view {
                    world(wx, wy).unwrap_or(cell::FREE)
                } else {
                    cell::OUT_OF_VIEW
                };
            }
        }
        for b in 0..POLAR_BINS {
            let a = crate::path::bin_angle_rad(&m, b);
            if a.abs() < half_fov {
                m.polar_view_m[b] = 1.7;
                m.polar_floor_m[b] = 4.0;
                m.polar_unknown_m[b] = f32::INFINITY;
            }
        }
        m
    }

    /// [`frame_at`] from the origin with obstacle cells where `obstacle(x, y)`.
    fn frame(obstacle: impl Fn(f32, f32) -> bool) -> DistanceMap {
        frame_at((0.0, 0.0, 0.0), |x, y| {
            obstacle(x as f32, y as f32).then_some(cell::OBSTACLE)
        })
    }

    fn pose_x(x_m: f64) -> Pose {
        (x_m, 0.0, 0.0)
    }

    #[test]
    fn an_obstacle_seen_stays_known_when_it_leaves_the_view() {
        let mut lm = LocalMap::new();
        // a box 2.5 m ahead, 0.3 m wide, left of the path
        let world = |x: f64, y: f64| {
            ((2.4..2.7).contains(&x) && (0.5..0.8).contains(&y)).then_some(cell::OBSTACLE)
        };
        for _ in 0..3 {
            assert!(lm.update(&frame_at(pose_x(0.0), world), pose_x(0.0), &FP));
        }
        assert_eq!(lm.state_at(2.5, 0.6), CellState::Occupied);
        assert_eq!(lm.state_at(3.5, 0.0), CellState::Free, "floor seen");
        // the chair drives 2 m on: the box is beside it, out of view
        for i in 1..=20 {
            let p = pose_x(0.1 * f64::from(i));
            lm.update(&frame_at(p, world), p, &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.6), CellState::Occupied);
        assert_eq!(lm.state_at(2.55, 0.65), CellState::Occupied);
    }

    #[test]
    fn a_person_who_walked_on_leaves_no_ghost() {
        let mut lm = LocalMap::new();
        let person = frame(|x, y| (3.0..3.3).contains(&x) && y.abs() < 0.15);
        for _ in 0..30 {
            lm.update(&person, (0.0, 0.0, 0.0), &FP);
        }
        assert_eq!(lm.state_at(3.1, 0.0), CellState::Occupied);
        let gone = frame(|_, _| false);
        let mut frames = 0;
        while lm.state_at(3.1, 0.0) != CellState::Free {
            lm.update(&gone, (0.0, 0.0, 0.0), &FP);
            frames += 1;
            assert!(frames <= 8, "still not free after {frames} frames");
        }
    }

    #[test]
    fn a_person_who_walked_on_in_the_blind_zone_is_seen_through() {
        let mut lm = LocalMap::new();
        // floor seen free first, then a person stands 2.5 m ahead
        let person =
            |x: f64, y: f64| ((2.45..2.65).contains(&x) && y.abs() < 0.2).then_some(cell::OBSTACLE);
        for _ in 0..3 {
            lm.update(&frame_at(pose_x(0.0), |_, _| None), pose_x(0.0), &FP);
        }
        for _ in 0..10 {
            lm.update(&frame_at(pose_x(0.0), person), pose_x(0.0), &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Occupied);
        // the chair comes to 1.0 m (the cell is 1.5 m ahead, in the blind zone): with the
        // person gone, the scan sees far past it
        let gone = |_: f64, _: f64| None;
        let mut frames = 0;
        let p = pose_x(1.0);
        while lm.state_at(2.5, 0.0) != CellState::Free {
            let mut m = frame_at(p, gone);
            m.polar_range_m = [4.0; POLAR_BINS];
            lm.update(&m, p, &FP);
            frames += 1;
            assert!(frames <= 8, "still not free after {frames} frames");
        }
        // a static box seen as an obstacle from the first sight is kept in the same place
        let mut lm = LocalMap::new();
        for _ in 0..10 {
            lm.update(&frame_at(pose_x(0.0), person), pose_x(0.0), &FP);
        }
        for _ in 0..20 {
            let mut m = frame_at(p, gone);
            m.polar_range_m = [4.0; POLAR_BINS];
            lm.update(&m, p, &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Occupied);
        // and a transient one is kept while the scan still sees something there
        let mut lm = LocalMap::new();
        lm.update(&frame_at(pose_x(0.0), |_, _| None), pose_x(0.0), &FP);
        lm.update(&frame_at(pose_x(0.0), |_, _| None), pose_x(0.0), &FP);
        for _ in 0..10 {
            lm.update(&frame_at(pose_x(0.0), person), pose_x(0.0), &FP);
        }
        for _ in 0..20 {
            let mut m = frame_at(p, gone);
            m.polar_range_m = [1.5; POLAR_BINS];
            lm.update(&m, p, &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Occupied);
    }

    #[test]
    fn in_view_unseen_is_unknown_and_never_assumed_free() {
        let mut lm = LocalMap::new();
        // a plain region: in view, nothing seen, from 3 m on
        let world = |x: f64, _y: f64| (x >= 3.0).then_some(cell::UNKNOWN);
        let m = frame_at(pose_x(0.0), world);
        lm.update(&m, (0.0, 0.0, 0.0), &FP);
        assert_eq!(lm.state_at(3.5, 0.0), CellState::Unknown);
        assert_eq!(
            lm.state_at(2.5, 0.0),
            CellState::Unknown,
            "one miss decides nothing"
        );
        lm.update(&m, (0.0, 0.0, 0.0), &FP);
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Free);
        // drive 1.2 m on: the region's near edge is in the blind zone now, and stays
        // unknown
        for i in 1..=12 {
            let p = pose_x(0.1 * f64::from(i));
            lm.update(&frame_at(p, world), p, &FP);
        }
        assert_eq!(lm.state_at(3.05, 0.0), CellState::Unknown);
        assert_eq!(lm.state_at(2.9, 0.0), CellState::Free);
    }

    #[test]
    fn the_blind_zone_is_assumed_free_only_where_its_floor_is_seen_beyond() {
        let mut lm = LocalMap::new();
        let mut m = frame(|_, _| false);
        // bins left of the axis: the floor where the view begins is not seen
        for b in 0..POLAR_BINS {
            if crate::path::bin_angle_rad(&m, b) > 0.1 {
                m.polar_unknown_m[b] = 0.0;
            }
        }
        lm.update(&m, (0.0, 0.0, 0.0), &FP);
        assert_eq!(lm.state_at(1.2, -0.05), CellState::Free, "assumed free");
        assert!(
            lm.is_assumed_at_index(cell_index(1.2).unwrap_or(0), cell_index(-0.05).unwrap_or(0))
        );
        assert_eq!(
            lm.state_at(1.2, 0.4),
            CellState::Unknown,
            "unknown from the chair"
        );
        assert_eq!(lm.state_at(0.5, 0.0), CellState::Free, "under the chair");
        assert_eq!(
            lm.state_at(-0.6, 0.0),
            CellState::Unknown,
            "behind, never seen"
        );
    }

    #[test]
    fn a_drop_off_is_remembered_in_the_blind_zone() {
        let mut lm = LocalMap::new();
        // a step down from x = 2.5 m on, seen at its edge
        let world =
            |x: f64, y: f64| ((2.5..2.55).contains(&x) && y.abs() < 0.5).then_some(cell::DROP_OFF);
        for _ in 0..2 {
            lm.update(&frame_at(pose_x(0.0), world), pose_x(0.0), &FP);
        }
        let (ix, iy) = (cell_index(2.52).unwrap_or(0), cell_index(0.0).unwrap_or(0));
        assert!(lm.is_drop_at_index(ix, iy));
        // 1.2 m on the drop-off is 1.3 m ahead, inside the blind zone
        for i in 1..=12 {
            let p = pose_x(0.1 * f64::from(i));
            lm.update(&frame_at(p, world), p, &FP);
        }
        assert!(lm.is_drop_at_index(ix, iy));
        assert_eq!(lm.state_at(2.52, 0.0), CellState::Occupied);
    }

    #[test]
    fn the_window_rolls_and_forgets_what_leaves_it() {
        let mut lm = LocalMap::new();
        let boxed = frame(|x, y| (2.4..2.7).contains(&x) && y.abs() < 0.2);
        lm.update(&boxed, (0.0, 0.0, 0.0), &FP);
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Occupied);
        // drive backwards 7 m (the box is 9.5 m away, beyond the 4 m half side)
        let nothing = DistanceMap::default();
        for i in 1..=70 {
            lm.update(&nothing, (-0.1 * f64::from(i), 0.0, 0.0), &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Unknown);
        // back again: the slot holds nothing of the box
        for i in (0..70).rev() {
            lm.update(&nothing, (-0.1 * f64::from(i), 0.0, 0.0), &FP);
        }
        assert_eq!(lm.state_at(2.5, 0.0), CellState::Unknown);
        // the trail the footprint left is free
        assert_eq!(lm.state_at(-3.0, 0.0), CellState::Free);
    }

    #[test]
    fn the_window_copy_is_the_cells_in_window_order() {
        let mut lm = LocalMap::new();
        let boxed = frame(|x, y| (2.4..2.7).contains(&x) && y.abs() < 0.2);
        // a pose whose window straddles the ring's seams
        let p = (1.37, -2.11, 0.3);
        lm.update(&boxed, p, &FP);
        lm.update(&boxed, (1.41, -2.05, 0.31), &FP);
        let mut out = vec![0.0f32; SIDE_CELLS * SIDE_CELLS];
        lm.window_log_odds_into(&mut out);
        let (ox, oy) = lm.origin_index();
        for r in (0..SIDE_CELLS).step_by(7) {
            for c in 0..SIDE_CELLS {
                assert_eq!(
                    out[r * SIDE_CELLS + c],
                    lm.log_odds_at_index(ox + c as i64, oy + r as i64)
                );
            }
        }
    }

    #[test]
    fn the_message_carries_every_cell_where_the_odometry_frame_puts_it() {
        let mut lm = LocalMap::new();
        let boxed = frame(|x, y| (2.4..2.7).contains(&x) && y.abs() < 0.2);
        let p = (1.37, -2.11, 0.3);
        lm.update(&boxed, p, &FP);
        lm.update(&boxed, (1.41, -2.05, 0.31), &FP);
        let mut msg = ipc_types::LocalMap::default();
        lm.message_cells_into(&mut msg);
        msg.header = ipc_types::Header::new(0, 10, 5);
        assert_eq!(msg.validate(), Ok(()));
        let (ox, oy) = lm.origin_index();
        let mut seen = [0usize; 5];
        for r in 0..SIDE_CELLS {
            for c in 0..SIDE_CELLS {
                let (ix, iy) = (ox + c as i64, oy + r as i64);
                let want = match lm.state_at_index(ix, iy) {
                    CellState::Unknown => ipc_types::local_cell::UNKNOWN,
                    CellState::Free if lm.is_assumed_at_index(ix, iy) => {
                        ipc_types::local_cell::ASSUMED_FREE
                    }
                    CellState::Free => ipc_types::local_cell::FREE,
                    CellState::Occupied if lm.is_drop_at_index(ix, iy) => {
                        ipc_types::local_cell::DROP_OFF
                    }
                    CellState::Occupied => ipc_types::local_cell::OCCUPIED,
                };
                let code = msg.cells[r * SIDE_CELLS + c];
                assert_eq!(code, want, "cell ({ix}, {iy})");
                seen[usize::from(code)] += 1;
                // and the message's own lookup finds it at the cell's centre
                let (x, y) = ((ix as f64 + 0.5) * CELL_M, (iy as f64 + 0.5) * CELL_M);
                assert_eq!(msg.cell_at(x, y), Some(code));
            }
        }
        assert!(
            seen[usize::from(ipc_types::local_cell::OCCUPIED)] > 0,
            "{seen:?}"
        );
        assert!(
            seen[usize::from(ipc_types::local_cell::FREE)] > 0,
            "{seen:?}"
        );
        assert!(
            seen[usize::from(ipc_types::local_cell::UNKNOWN)] > 0,
            "{seen:?}"
        );
        // the box, in the odometry frame
        let (s, c) = 0.31f64.sin_cos();
        let (bx, by) = (1.41 + c * 2.55, -2.05 + s * 2.55);
        assert_eq!(msg.cell_at(bx, by), Some(ipc_types::local_cell::OCCUPIED));
        assert_eq!(msg.cell_at(1.0e3, 0.0), None);
    }

    #[test]
    fn a_rotated_wall_has_no_holes() {
        let mut lm = LocalMap::new();
        // a wall across the view 3 m ahead, seen from a chair turned by 0.4 rad
        let wall = frame(|x, _| (3.0..3.05).contains(&x));
        lm.update(&wall, (0.0, 0.0, 0.4), &FP);
        let (s, c) = 0.4f64.sin_cos();
        for i in -16..=16 {
            let y = f64::from(i) * 0.05;
            let (wx, wy) = (c * 3.025 - s * y, s * 3.025 + c * y);
            assert_eq!(lm.state_at(wx, wy), CellState::Occupied, "hole at y = {y}");
        }
    }

    #[test]
    fn the_start_up_assumption_frees_a_ring_round_the_chair_once() {
        let mut lm = LocalMap::new();
        let boxed = frame(|x, y| (1.9..2.0).contains(&x) && y.abs() < 0.3);
        lm.update(&boxed, (0.0, 0.0, 0.0), &FP);
        lm.update(&boxed, (0.0, 0.0, 0.0), &FP);
        assert_eq!(lm.state_at(0.0, 0.5), CellState::Unknown);
        lm.assume_free_around((0.0, 0.0, 0.0), &FP, 0.3);
        assert_eq!(lm.state_at(0.0, 0.5), CellState::Free);
        assert_eq!(lm.state_at(-0.45, 0.0), CellState::Free);
        assert_eq!(lm.state_at(0.0, 0.7), CellState::Unknown, "beyond the ring");
        // evidence is never overruled: the box seen within the ring stays
        lm.assume_free_around((0.9, 0.0, 0.0), &FP, 0.3);
        assert_eq!(lm.state_at(1.95, 0.0), CellState::Occupied);
    }

    #[test]
    fn a_pose_that_is_not_a_number_changes_nothing() {
        let mut lm = LocalMap::new();
        let m = frame(|_, _| false);
        lm.update(&m, (0.0, 0.0, 0.0), &FP);
        lm.update(&m, (0.0, 0.0, 0.0), &FP);
        assert!(!lm.update(&m, (f64::NAN, 0.0, 0.0), &FP));
        assert!(!lm.update(&m, (0.0, 0.0, f64::INFINITY), &FP));
        assert_eq!(lm.state_at(3.0, 0.0), CellState::Free);
        assert_eq!(lm.state_at(f64::NAN, 0.0), CellState::Unknown);
        let mut bad = m;
        bad.grid_cell_m = f32::NAN;
        assert!(lm.update(&bad, (0.0, 0.0, 0.0), &FP));
        assert_eq!(lm.state_at(3.0, 0.0), CellState::Free);
    }
}
