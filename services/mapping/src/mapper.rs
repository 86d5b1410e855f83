//! [`Mapper`]: the per-frame pipeline over buffers it owns.
//!
//! How a frame is run (the results are those of the plain per-point formulas, bit for
//! bit): Q4 codes go through a code-to-depth table built once per `f B`; with the floor
//! fit on, a light first pass over the disparities collects the fit's points only; the
//! second pass then makes, classifies and bins every point in one go, one image row at a
//! time, the row's arithmetic on several pixels at once ([`RowScratch`]). The grid's
//! small per-cell counts are cleared every frame, its large per-cell details only where
//! the previous frame wrote them.

use ipc_types::{
    cell, DistanceMap, Freespace, StereoGeometry, DISPARITY_FRACTION_BITS, DISPARITY_INVALID,
    GRID_COLS, GRID_ROWS, MAX_FREESPACES, POLAR_BINS,
};
use nalgebra::{Matrix3, Point3, Vector3};

use crate::seen::{
    empty_cell_code, trace_bins, CameraPose, CellEvidence, GridPlacement, ViewTable, WalkEnd,
    WalkParams, Walks, VIEW_IN,
};
use crate::{
    ClassifiedPoint, DisparityData, DisparityView, FrameStats, GroundPlane, MappingConfig,
    MappingError, PointClass,
};

/// Largest image side accepted, pixels.
const MAX_SIDE_PX: u32 = ipc_types::MAX_IMAGE_SIDE_PX;
const CELLS: usize = GRID_ROWS * GRID_COLS;
const NO_CELL: u32 = u32::MAX;
/// A gap-scan owner at or above this is no cell but the unknown boundary of polar bin
/// `owner - UNKNOWN_OWNER` (where the seen floor ends in the unknown).
const UNKNOWN_OWNER: u32 = CELLS as u32;

/// How near a gap's edge point (in grid cells) a bin's walk must end for the bin to belong
/// to that edge ([`Mapper::floor_seen_through`]).
const EDGE_WALK_CELLS: f32 = 1.5;
/// The floor fit uses every this many points.
const FIT_STRIDE: usize = 4;
/// Refits on the floor band after the seed fit.
const FIT_REFITS: usize = 3;

/// A point kept as a cell's representative.
#[derive(Debug, Clone, Copy, Default)]
struct EdgePoint {
    x_m: f32,
    y_m: f32,
    depth_m: f32,
    sigma_z_m: f32,
    /// the point is one of the outermost measured pixels of its image row (within
    /// `CUT_PX` of the first or last pixel with a depth): the field of view, or the
    /// matcher's unmeasurable border, cuts its surface there, which may go on unseen. As a
    /// cell's representative ([`Extremes::points`]): some point of the cell is such a cut
    cut: bool,
}

impl EdgePoint {
    // plain square roots: `hypot` guards against overflow these ranges never reach, at
    // the cost of a library call (the edge search makes tens of thousands per gap)
    fn dist_m(&self, o: &EdgePoint) -> f32 {
        let (dx, dy) = (self.x_m - o.x_m, self.y_m - o.y_m);
        (dx * dx + dy * dy).sqrt()
    }

    fn range_m(&self) -> f32 {
        (self.x_m * self.x_m + self.y_m * self.y_m).sqrt()
    }

    fn angle_rad(&self) -> f32 {
        self.y_m.atan2(self.x_m)
    }
}

/// The nearest, rightmost and leftmost (by angle seen from the base origin) points of a
/// set of points in one cell.
#[derive(Debug, Clone, Copy)]
struct Extremes {
    near: EdgePoint,
    near_r2: f32,
    right: EdgePoint,
    right_key: f32,
    left: EdgePoint,
    left_key: f32,
    /// some point of the set is a cut of the view ([`EdgePoint::cut`])
    cut: bool,
}

impl Default for Extremes {
    fn default() -> Self {
        Self {
            near: EdgePoint::default(),
            near_r2: f32::INFINITY,
            right: EdgePoint::default(),
            right_key: f32::INFINITY,
            left: EdgePoint::default(),
            left_key: f32::NEG_INFINITY,
            cut: false,
        }
    }
}

impl Extremes {
    /// `key` grows with the angle (left positive) within the cell.
    fn add(&mut self, p: EdgePoint, key: f32) {
        let r2 = p.x_m * p.x_m + p.y_m * p.y_m;
        self.add_r2(p, key, r2);
    }

    /// [`Extremes::add`] with the point's squared range `r2` already worked out.
    #[inline(always)]
    fn add_r2(&mut self, p: EdgePoint, key: f32, r2: f32) {
        self.cut |= p.cut;
        if r2 < self.near_r2 {
            self.near_r2 = r2;
            self.near = p;
        }
        if key < self.right_key {
            self.right_key = key;
            self.right = p;
        }
        if key > self.left_key {
            self.left_key = key;
            self.left = p;
        }
    }

    /// The three points, each marked cut where the cell holds a cut of the view: the
    /// surface in the cell goes on out of view there, whichever point stands for it.
    fn points(&self) -> [EdgePoint; 3] {
        [self.near, self.right, self.left].map(|p| EdgePoint { cut: self.cut, ..p })
    }
}

/// A gap's mouth is hidden where the scan holds standing obstacles more than this many
/// grid cells nearer than it (a cell's nearest point lies up to about a cell from the
/// surface).
const MOUTH_HIDDEN_CELLS: f32 = 2.0;

/// The share of a gap's mouth over which something must hang in the approach (from the
/// base to the corridor before the mouth) to bound the gap's height.
const APPROACH_SHARE: f32 = 0.5;

/// The most strips of one cell across a gap's mouth that the approach is measured in
/// (wider mouths count their first strips only: 256 cells of 5 cm are 12.8 m).
const APPROACH_STRIPS: usize = 256;

/// Height step of the rows through a gap's mouth that [`Mapper::unseen_height_m`] samples,
/// metres (also the sigma of a height cut there).
const UNSEEN_ROW_M: f32 = 0.05;

/// Pixels within this many columns of a row's outermost measured pixel are cuts of the
/// field of view ([`EdgePoint::cut`]).
const CUT_PX: usize = 2;

/// A gap with an edge the view cuts is no gap where its mouth runs within this angle of
/// the line of sight to that edge, degrees ([`Mapper::mouth_along_a_cut`]).
const CUT_MOUTH_MAX_DEG: f32 = 30.0;

/// A cell's height over a gap is its `HEIGHT_RANK`-th lowest point above the standing
/// height: one or two stray points (mismatches) do not set it.
const HEIGHT_RANK: usize = 3;

/// The lowest point of a cell above the standing height (anything that can limit a gap's
/// height).
#[derive(Debug, Clone, Copy)]
struct HighPoint {
    /// the cell's `HEIGHT_RANK` lowest heights above the standing height, ascending
    lowest_m: [f32; HEIGHT_RANK],
    height_m: f32,
    x_m: f32,
    y_m: f32,
    /// z in `base`, depth and depth sigma: the height's sigma is worked out from them
    /// only for the few points that bound a gap
    z_m: f32,
    depth_m: f32,
    sigma_z_m: f32,
}

impl Default for HighPoint {
    fn default() -> Self {
        Self {
            lowest_m: [f32::INFINITY; HEIGHT_RANK],
            height_m: f32::INFINITY,
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            depth_m: 0.0,
            sigma_z_m: 0.0,
        }
    }
}

impl HighPoint {
    /// One-sigma height uncertainty for a camera at height `camera_z_m` in `base` with
    /// vertical focal length `fy_px`: depth error along the ray's vertical share, and
    /// one pixel across it.
    fn sigma_height_m(&self, camera_z_m: f32, fy_px: f32) -> f32 {
        // vertical share of the ray per metre of depth
        let up = (self.z_m - camera_z_m) / self.depth_m;
        let pixel_m = self.depth_m / fy_px;
        ((self.sigma_z_m * up).powi(2) + pixel_m * pixel_m).sqrt()
    }
}

/// `floor(x)` for `0 <= x < 2^22`, any value for other x. Adding 2^23 rounds x to an
/// integer held in the low mantissa bits; one less where that rounded up. Unlike `as`,
/// which saturates, this runs on several values at once.
#[inline(always)]
fn floor_small(x: f32) -> u32 {
    const TWO_23: f32 = 8_388_608.0;
    let r = x + TWO_23;
    let i = r.to_bits().wrapping_sub(TWO_23.to_bits());
    i.wrapping_sub(u32::from(r - TWO_23 > x))
}

/// Angle key within a cell: tan of the angle from the direction of the cell's centre
/// `centre_m` (grows leftward); `None` where the cell holds the base origin.
fn angle_key(centre_m: [f32; 2], x_m: f32, y_m: f32) -> Option<f32> {
    let [cx, cy] = centre_m;
    let dot = cx * x_m + cy * y_m;
    (dot > 1.0e-6).then(|| (cx * y_m - cy * x_m) / dot)
}

/// The point counts of one cell: small, so the whole grid of them is cleared every frame.
#[derive(Debug, Clone, Copy)]
struct CellCounts {
    floor: u32,
    obstacle: u32,
    overhead: u32,
    /// drop-off points plus missing-floor rays
    drop: u32,
    obstacle_min_height_m: f32,
    /// obstacle points up to the standing height
    standing: u32,
    /// the cell's [`CellDetail`] was written this frame (it is on `Cells::touched`)
    touched: bool,
}

impl Default for CellCounts {
    fn default() -> Self {
        Self {
            floor: 0,
            obstacle: 0,
            overhead: 0,
            drop: 0,
            obstacle_min_height_m: f32::INFINITY,
            standing: 0,
            touched: false,
        }
    }
}

/// The representative points of one cell: large, so only the cells a frame wrote are
/// cleared for the next one.
#[derive(Debug, Clone, Copy, Default)]
struct CellDetail {
    /// obstacle points up to the standing height
    obstacle_ext: Extremes,
    /// obstacle points above it (used when the cell has none lower)
    obstacle_high_ext: Extremes,
    drop_ext: Extremes,
    high: HighPoint,
}

/// The per-cell statistics of one frame. Invariant between frames: every `detail` not
/// listed in `touched` is at its default.
#[derive(Debug)]
struct Cells {
    counts: Vec<CellCounts>,
    detail: Vec<CellDetail>,
    /// cells whose `detail` this frame wrote, each once (capacity `CELLS`)
    touched: Vec<u32>,
    /// the centre of every cell in `base` (fixed), metres
    centre_m: Vec<[f32; 2]>,
}

impl Cells {
    fn new(geo: &GridGeom) -> Self {
        Self {
            counts: vec![CellCounts::default(); CELLS],
            detail: vec![CellDetail::default(); CELLS],
            touched: Vec::with_capacity(CELLS),
            centre_m: (0..CELLS)
                .map(|idx| {
                    let (x, y) = geo.cell_centre(idx);
                    [x, y]
                })
                .collect(),
        }
    }

    /// Back to an empty grid: the counts all, the details only where the last frame wrote.
    fn reset(&mut self) {
        for &idx in &self.touched {
            if let Some(d) = self.detail.get_mut(idx as usize) {
                *d = CellDetail::default();
            }
        }
        self.touched.clear();
        self.counts.fill(CellCounts::default());
    }

    /// The counts and the detail (marked as written) of cell `idx`.
    #[inline(always)]
    fn detail_only_mut(&mut self, idx: usize) -> Option<(&mut CellCounts, &mut CellDetail)> {
        let c = self.counts.get_mut(idx)?;
        let d = self.detail.get_mut(idx)?;
        if !c.touched {
            c.touched = true;
            // each cell at most once: never beyond the capacity of `CELLS`
            self.touched.push(idx as u32);
        }
        Some((c, d))
    }

    /// The counts, the detail (marked as written) and the centre of cell `idx`.
    fn detail_mut(&mut self, idx: usize) -> Option<(&mut CellCounts, &mut CellDetail, [f32; 2])> {
        let c = self.counts.get_mut(idx)?;
        let d = self.detail.get_mut(idx)?;
        let centre = *self.centre_m.get(idx)?;
        if !c.touched {
            c.touched = true;
            // each cell at most once: never beyond the capacity of `CELLS`
            self.touched.push(idx as u32);
        }
        Some((c, d, centre))
    }
}

/// A run of polar bins holding one cluster of standing obstacles.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    first_bin: usize,
    last_bin: usize,
}

/// Where a freespace lies: the bins of its clusters' facing ends and its edge points.
#[derive(Debug, Clone, Copy)]
struct GapInfo {
    right_bin: usize,
    left_bin: usize,
    left: EdgePoint,
    right: EdgePoint,
    /// where a gap lower than the chair is blocked, across the mouth (negative: nearer the
    /// base), metres: the mouth (0), or where the approach is lower than the chair, its
    /// nearest cell lower than the chair
    low_offset_m: f32,
}

/// The camera rays in `base` per metre of depth, per row and per column, for one
/// geometry: the ray of pixel (u, v) is `row_m[v] + col_m[..][u]`.
#[derive(Debug)]
struct Rays {
    geometry: StereoGeometry,
    /// `b R.col1 + R.col2` per row, b = (v - cy) / fy
    row_m: Vec<[f32; 3]>,
    /// `a R.col0` per column, a = (u - cx) / fx
    col_m: Vec<[f32; 3]>,
    /// the same, one vector per component
    col_each_m: [Vec<f32>; 3],
    /// the row can hold floor-fit candidates ([`Mapper::fit_height_bound_m`])
    fit_row: Vec<bool>,
}

impl Rays {
    fn width_px(&self) -> usize {
        self.col_m.len()
    }
}

/// The ray of the pixel whose row and column parts are `row` and `col`.
fn ray(row: &[f32; 3], col: &[f32; 3]) -> [f32; 3] {
    [row[0] + col[0], row[1] + col[1], row[2] + col[2]]
}

/// The grid's placement and what the per-point binning needs of the mount, copied out of
/// the configuration once per frame.
#[derive(Debug, Clone, Copy)]
struct GridGeom {
    origin_x_m: f32,
    origin_y_m: f32,
    cell_m: f32,
    /// `1 / cell_m`
    per_cell: f32,
    translation_m: [f32; 3],
    drop_off_max_range_m: f32,
}

impl GridGeom {
    fn new(cfg: &MappingConfig, translation_m: [f32; 3]) -> Self {
        Self {
            origin_x_m: cfg.grid_origin_x_m,
            origin_y_m: cfg.grid_origin_y_m(),
            cell_m: cfg.grid_cell_m,
            per_cell: 1.0 / cfg.grid_cell_m,
            translation_m,
            drop_off_max_range_m: cfg.drop_off_max_range_m,
        }
    }

    fn cell_of(&self, x_m: f32, y_m: f32) -> Option<usize> {
        let code = self.cell_code(x_m, y_m);
        (code != NO_CELL).then_some(code as usize)
    }

    /// The index of the cell holding (x, y), `NO_CELL` outside the grid (branch-free,
    /// for the per-row pass).
    #[inline(always)]
    fn cell_code(&self, x_m: f32, y_m: f32) -> u32 {
        let row = (x_m - self.origin_x_m) * self.per_cell;
        let col = (self.origin_y_m - y_m) * self.per_cell;
        // below 0 (and NaN) fails the test
        let inside =
            (row >= 0.0) & (col >= 0.0) & (row < GRID_ROWS as f32) & (col < GRID_COLS as f32);
        let idx = floor_small(row)
            .wrapping_mul(GRID_COLS as u32)
            .wrapping_add(floor_small(col));
        if inside {
            idx
        } else {
            NO_CELL
        }
    }

    fn cell_centre(&self, idx: usize) -> (f32, f32) {
        let c = self.cell_m;
        let row = (idx / GRID_COLS) as f32;
        let col = (idx % GRID_COLS) as f32;
        (
            self.origin_x_m + (row + 0.5) * c,
            self.origin_y_m - (col + 0.5) * c,
        )
    }

    /// Where a ray from the camera (direction `ray` per metre of depth) meets the floor
    /// plane, and the depth there.
    fn floor_hit(&self, plane: &GroundPlane, ray: [f32; 3]) -> Option<(f32, f32, f32)> {
        let n = plane.normal;
        let t = self.translation_m;
        let n_ray = n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2];
        if n_ray > -1.0e-6 {
            return None;
        }
        let s = -plane.height_m(t) / n_ray;
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let x = t[0] + s * ray[0];
        let y = t[1] + s * ray[1];
        let max = self.drop_off_max_range_m;
        (x * x + y * y <= max * max).then_some((x, y, s))
    }

    fn vote_missing_floor(
        &self,
        cells: &mut Cells,
        plane: &GroundPlane,
        ray: [f32; 3],
        sigma_k: f32,
    ) {
        let Some((x, y, s)) = self.floor_hit(plane, ray) else {
            return;
        };
        let Some(idx) = self.cell_of(x, y) else {
            return;
        };
        let Some((c, d, centre)) = cells.detail_mut(idx) else {
            return;
        };
        c.drop += 1;
        if let Some(key) = angle_key(centre, x, y) {
            d.drop_ext.add(
                EdgePoint {
                    x_m: x,
                    y_m: y,
                    depth_m: s,
                    sigma_z_m: s * s * sigma_k,
                    cut: false,
                },
                key,
            );
        }
    }
}

/// What the per-point pass needs, copied out of the configuration once per frame.
#[derive(Debug, Clone, Copy)]
struct PointParams {
    geo: GridGeom,
    /// the floor heights are measured from
    plane: GroundPlane,
    max_range_m: f32,
    /// `sigma_d / (f B)`: `sigma_Z = Z^2 sigma_k`
    sigma_k: f32,
    floor_band_m: f32,
    /// the floor band widens to this many height sigmas
    floor_band_sigmas: f32,
    chair_height_m: f32,
    standing_max_base_m: f32,
    /// fringe filter reach (0: off), pixels
    fringe_px: usize,
    /// fringe filter disparity step, pixels
    fringe_step_px: f32,
}

/// Pixel and point counts of the per-point pass.
#[derive(Debug, Clone, Copy, Default)]
struct PointCounts {
    /// points made (the first this many of the point buffer)
    points: u32,
    invalid_px: u32,
    too_far_px: u32,
    /// floor, obstacle, overhead and drop-off points
    by_class: [u32; 4],
    /// pixels dropped as the background fringe of a depth edge
    fringe_px: u32,
}

/// Z per Q4 disparity code for one `f B`: NaN where the code is invalid or zero. Each
/// entry is `f B / (code / 16)` computed exactly as from the decoded disparity.
#[derive(Debug)]
struct DepthTable {
    fb: f32,
    depth_m: Box<[f32; DEPTH_TABLE_LEN]>,
}

/// One entry per u16 code.
const DEPTH_TABLE_LEN: usize = u16::MAX as usize + 1;

impl DepthTable {
    fn new() -> Self {
        Self {
            fb: f32::NAN,
            depth_m: Box::new([f32::NAN; DEPTH_TABLE_LEN]),
        }
    }

    fn set(&mut self, fb: f32) {
        if self.fb == fb {
            return;
        }
        let scale = 1.0 / (1u32 << DISPARITY_FRACTION_BITS) as f32;
        for (code, z) in (0..=u16::MAX).zip(self.depth_m.iter_mut()) {
            let d = f32::from(code) * scale;
            *z = if code == DISPARITY_INVALID || !(d > 0.0 && d < f32::INFINITY) {
                f32::NAN
            } else {
                fb / d
            };
        }
        self.fb = fb;
    }

    fn depth_m(&self, code: u16) -> f32 {
        self.depth_m[usize::from(code)]
    }
}

/// Whether a ray from the camera at `t` (direction `ray` per metre of depth, in `base`)
/// can pass within `height_m` of the nominal floor no farther than `range_m` from the base
/// origin (horizontally): conservative, it may say yes where the ray does not.
fn may_reach_floor(t: [f32; 3], ray: [f32; 3], height_m: f32, range_m: f32) -> bool {
    if t[2] <= height_m {
        // the camera itself is within the height
        return true;
    }
    if ray[2] >= 0.0 {
        return false;
    }
    // the depth where the ray comes down to the height, then its horizontal range there
    // (at least the ray's horizontal run less the camera's own offset)
    let s = (t[2] - height_m) / -ray[2];
    let run = s * (ray[0] * ray[0] + ray[1] * ray[1]).sqrt();
    run - (t[0] * t[0] + t[1] * t[1]).sqrt() <= range_m
}

/// Pass 1 of a fitted frame: the points of every `FIT_STRIDE`th column of the rows that
/// can see floor within the fit's range, where within that range and within
/// `height_bound_m` of the nominal floor, in `base`.
#[allow(clippy::too_many_arguments)]
fn collect_fit_points<T: Copy>(
    data: &[T],
    rays: &Rays,
    translation_m: [f32; 3],
    max_range_m: f32,
    fit_max_range_m: f32,
    height_bound_m: f32,
    depth_of: impl Fn(T) -> f32,
    fit_points: &mut Vec<[f32; 3]>,
) {
    fit_points.clear();
    let fit_max_r2 = fit_max_range_m * fit_max_range_m;
    let t = translation_m;
    let w = rays.width_px();
    for ((row_data, row), _) in data
        .chunks_exact(w)
        .zip(&rays.row_m)
        .zip(&rays.fit_row)
        .filter(|(_, &fit)| fit)
    {
        let cols = rays.col_m.iter().step_by(FIT_STRIDE);
        for (&raw, col) in row_data.iter().step_by(FIT_STRIDE).zip(cols) {
            let z = depth_of(raw);
            // NaN (invalid) fails this test too
            if z <= max_range_m {
                let ray = ray(row, col);
                let q = [t[0] + ray[0] * z, t[1] + ray[1] * z, t[2] + ray[2] * z];
                if q[0] * q[0] + q[1] * q[1] <= fit_max_r2 && q[2].abs() <= height_bound_m {
                    fit_points.push(q);
                }
            }
        }
    }
}

/// One image row of pass 2 before the per-point work, as structure of arrays (so that
/// the arithmetic runs on several pixels at once): depth (NaN: invalid), point in
/// `base`, height and grid cell (`NO_CELL` outside) per pixel. One slot per column.
#[derive(Debug)]
struct RowScratch {
    depth_m: Vec<f32>,
    fringe_rows: FringeRows,
    /// the pixel was dropped as occlusion fringe
    fringe: Vec<bool>,
    x_m: Vec<f32>,
    y_m: Vec<f32>,
    z_m: Vec<f32>,
    height_m: Vec<f32>,
    /// depth sigma `Z^2 sigma_k`, metres
    sigma_z_m: Vec<f32>,
    /// half-width of the floor band at the point, metres
    band_m: Vec<f32>,
    cell: Vec<u32>,
    /// [`angle_key`] within the point's cell, NaN where there is none
    key: Vec<f32>,
    /// squared horizontal range from the base origin, m^2
    r2_m2: Vec<f32>,
}

/// The per-pixel outputs of [`project_row`], separate slices (so that the compiler knows
/// they do not overlap and runs the row on several pixels at once).
struct ProjectedRow<'a> {
    x_m: &'a mut [f32],
    y_m: &'a mut [f32],
    z_m: &'a mut [f32],
    height_m: &'a mut [f32],
    sigma_z_m: &'a mut [f32],
    band_m: &'a mut [f32],
    cell: &'a mut [u32],
    key: &'a mut [f32],
    r2_m2: &'a mut [f32],
}

impl RowScratch {
    fn new(width_px: usize) -> Self {
        Self {
            depth_m: vec![0.0; width_px],
            fringe_rows: FringeRows {
                q4: FringeRow::new(width_px),
                f32: FringeRow::new(width_px),
            },
            fringe: vec![false; width_px],
            x_m: vec![0.0; width_px],
            y_m: vec![0.0; width_px],
            z_m: vec![0.0; width_px],
            height_m: vec![0.0; width_px],
            sigma_z_m: vec![0.0; width_px],
            band_m: vec![0.0; width_px],
            cell: vec![NO_CELL; width_px],
            key: vec![0.0; width_px],
            r2_m2: vec![0.0; width_px],
        }
    }

    /// Points, heights, depth sigmas, floor bands and cells of the row whose ray part is
    /// `row` from the depths already in `depth_m`; every pixel, valid or not (invalid
    /// ones give NaN).
    #[inline(always)]
    fn project(&mut self, row: &[f32; 3], rays: &Rays, p: &PointParams) {
        project_row(
            row,
            &rays.col_each_m,
            p,
            &self.depth_m,
            ProjectedRow {
                x_m: &mut self.x_m,
                y_m: &mut self.y_m,
                z_m: &mut self.z_m,
                height_m: &mut self.height_m,
                sigma_z_m: &mut self.sigma_z_m,
                band_m: &mut self.band_m,
                cell: &mut self.cell,
                key: &mut self.key,
                r2_m2: &mut self.r2_m2,
            },
        );
    }
}

/// [`RowScratch::project`] over separate slices, so the compiler knows they do not
/// overlap and can run it on several pixels at once.
#[inline(always)]
fn project_row(
    row: &[f32; 3],
    col_each_m: &[Vec<f32>; 3],
    p: &PointParams,
    depth_m: &[f32],
    out: ProjectedRow<'_>,
) {
    let n = depth_m.len();
    let t = p.geo.translation_m;
    let nrm = p.plane.normal;
    let off = p.plane.offset_m;
    let geo = &p.geo;
    let z = &depth_m[..n];
    let (x, y, zz) = (&mut out.x_m[..n], &mut out.y_m[..n], &mut out.z_m[..n]);
    let (h, cell) = (&mut out.height_m[..n], &mut out.cell[..n]);
    let (sigma, band) = (&mut out.sigma_z_m[..n], &mut out.band_m[..n]);
    let (key, r2) = (&mut out.key[..n], &mut out.r2_m2[..n]);
    let (c0, c1, c2) = (
        &col_each_m[0][..n],
        &col_each_m[1][..n],
        &col_each_m[2][..n],
    );
    for i in 0..n {
        // as `ray` and `GroundPlane::height_m`, operation for operation
        let ray = [row[0] + c0[i], row[1] + c1[i], row[2] + c2[i]];
        let q = [
            t[0] + ray[0] * z[i],
            t[1] + ray[1] * z[i],
            t[2] + ray[2] * z[i],
        ];
        x[i] = q[0];
        y[i] = q[1];
        zz[i] = q[2];
        h[i] = nrm[0] * q[0] + nrm[1] * q[1] + nrm[2] * q[2] - off;
        cell[i] = geo.cell_code(q[0], q[1]);
        let sigma_z = z[i] * z[i] * p.sigma_k;
        sigma[i] = sigma_z;
        // the floor band widens with the height error a disparity error makes here: the
        // depth error times the ray's vertical share per metre of depth
        let b = max_plain(p.floor_band_m, p.floor_band_sigmas * sigma_z * ray[2].abs());
        band[i] = b;
        // the centre of the point's cell as `GridGeom::cell_centre` works it out (for a
        // point inside the grid), then `angle_key` there, operation for operation
        let cell_row = floor_small((q[0] - geo.origin_x_m) * geo.per_cell) as i32 as f32;
        let cell_col = floor_small((geo.origin_y_m - q[1]) * geo.per_cell) as i32 as f32;
        let cx = geo.origin_x_m + (cell_row + 0.5) * geo.cell_m;
        let cy = geo.origin_y_m - (cell_col + 0.5) * geo.cell_m;
        let dot = cx * q[0] + cy * q[1];
        let k = (cx * q[1] - cy * q[0]) / dot;
        key[i] = if dot > 1.0e-6 { k } else { f32::NAN };
        r2[i] = q[0] * q[0] + q[1] * q[1];
    }
}

/// A disparity as it arrives, a Q4 code or an f32 in pixels, as the occlusion-fringe
/// filter sees it: a key in the input's own units that is 0 where the disparity is invalid
/// (below every valid one), so the filter runs on the codes themselves.
trait RawDisparity: Copy {
    type Key: FringeKey;
    fn fringe_key(self) -> Self::Key;
    /// `step_px` in key units, such that `key + step < max` holds exactly when the
    /// disparity is more than `step_px` below the maximum's
    fn fringe_step(step_px: f32) -> Self::Key;
    /// this input's fringe buffers
    fn fringe_row(s: &mut FringeRows) -> &mut FringeRow<Self::Key>;
}

impl RawDisparity for u16 {
    type Key = u16;

    #[inline(always)]
    fn fringe_key(self) -> u16 {
        if self == DISPARITY_INVALID {
            0
        } else {
            self
        }
    }

    /// `code < max - 16 s` for integer codes is `code + floor(16 s) < max`.
    fn fringe_step(step_px: f32) -> u16 {
        let codes = (step_px * (1u32 << DISPARITY_FRACTION_BITS) as f32).floor();
        codes.clamp(0.0, f32::from(u16::MAX)) as u16
    }

    fn fringe_row(s: &mut FringeRows) -> &mut FringeRow<u16> {
        &mut s.q4
    }
}

impl RawDisparity for f32 {
    type Key = f32;

    #[inline(always)]
    fn fringe_key(self) -> f32 {
        // NaN, +inf and d <= 0 are invalid
        if self > 0.0 && self < f32::INFINITY {
            self
        } else {
            0.0
        }
    }

    fn fringe_step(step_px: f32) -> f32 {
        step_px
    }

    fn fringe_row(s: &mut FringeRows) -> &mut FringeRow<f32> {
        &mut s.f32
    }
}

/// A fringe key: non-negative, never NaN, 0 for an invalid disparity.
trait FringeKey: Copy + PartialOrd + Default {
    /// `self + step`, saturating for integer keys
    fn plus(self, step: Self) -> Self;
}

impl FringeKey for u16 {
    #[inline(always)]
    fn plus(self, step: u16) -> u16 {
        self.saturating_add(step)
    }
}

impl FringeKey for f32 {
    #[inline(always)]
    fn plus(self, step: f32) -> f32 {
        self + step
    }
}

/// Widest fringe reach the configuration allows, pixels.
const MAX_FRINGE_PX: usize = 32;

/// The fringe filter's buffers for Q4 codes and for f32 disparities.
#[derive(Debug)]
struct FringeRows {
    q4: FringeRow<u16>,
    f32: FringeRow<f32>,
}

/// The fringe filter's buffers for one row of keys.
#[derive(Debug)]
struct FringeRow<K> {
    key: Vec<K>,
    /// the largest key within the reach of each pixel
    max: Vec<K>,
    /// the row padded with `MAX_FRINGE_PX` zeros either side, and the sliding maximum's
    /// second buffer
    ping: Vec<K>,
    pong: Vec<K>,
}

impl<K: FringeKey> FringeRow<K> {
    fn new(width_px: usize) -> Self {
        let padded = width_px + 2 * MAX_FRINGE_PX;
        Self {
            key: vec![K::default(); width_px],
            max: vec![K::default(); width_px],
            ping: vec![K::default(); padded],
            pong: vec![K::default(); padded],
        }
    }
}

/// The occlusion fringe of one row: a pixel whose disparity is more than
/// `fringe_step_px` below the largest within `fringe_px` pixels of it in the row is
/// dropped (its depth set to NaN and its `fringe` flag set). That is the background side
/// of a depth edge, where a block matcher's window straddles both surfaces (foreground
/// fattening, the ramp of the half-occluded band) and puts points along the ray behind the
/// edge. The foreground side is kept, so gap edges never move outward. Runs on the input's
/// own disparities (Q4 codes: integer maxima, no division).
#[inline(always)]
fn drop_fringe<T: RawDisparity>(row: &[T], s: &mut RowScratch, p: &PointParams) {
    let step = T::fringe_step(p.fringe_step_px);
    let f = T::fringe_row(&mut s.fringe_rows);
    for (k, &raw) in f.key.iter_mut().zip(row) {
        *k = raw.fringe_key();
    }
    sliding_max(&f.key, p.fringe_px, &mut f.ping, &mut f.pong, &mut f.max);
    let zero = T::Key::default();
    for (((z, fl), &d), &m) in s
        .depth_m
        .iter_mut()
        .zip(s.fringe.iter_mut())
        .zip(&f.key)
        .zip(&f.max)
    {
        let fringe = (d > zero) & (d.plus(step) < m);
        *fl = fringe;
        *z = if fringe { f32::NAN } else { *z };
    }
}

/// The larger of two non-NaN values, as one `max` instruction (`f32::max` must handle
/// NaN and does not vectorise as well).
#[inline(always)]
fn max_plain<K: PartialOrd>(a: K, b: K) -> K {
    if a > b {
        a
    } else {
        b
    }
}

/// `out[u]` = the largest value of `row[u - k ..= u + k]` for rows of non-negative,
/// non-NaN values (invalid pixels carry 0), `k <= MAX_FRINGE_PX`. The row, padded with
/// `k` zeros either side, goes through maxima over windows that double (1, 2, 4, ...
/// up to the largest power of two `p <= 2k + 1`), each pass one `max` per pixel between
/// two buffers (several pixels at once); a window of `2k + 1` is then the larger of two
/// overlapping windows of `p`. No allocation (`ping` and `pong` have room for the padded
/// row).
#[inline(always)]
fn sliding_max<K: FringeKey>(row: &[K], k: usize, ping: &mut [K], pong: &mut [K], out: &mut [K]) {
    let k = k.min(MAX_FRINGE_PX);
    let n = row.len().min(out.len());
    let len = (n + 2 * k).min(ping.len()).min(pong.len());
    if len < n + 2 * k {
        return;
    }
    let zero = K::default();
    let (mut src, mut dst) = (&mut ping[..len], &mut pong[..len]);
    src[..k].fill(zero);
    src[k..k + n].copy_from_slice(&row[..n]);
    src[k + n..].fill(zero);
    let w = 2 * k + 1;
    let mut p = 1;
    // src[i] = the maximum of the padded row's [i, i + p), for i <= len - p
    while 2 * p <= w {
        let m = len - p;
        for ((d, &a), &b) in dst[..m].iter_mut().zip(&src[..m]).zip(&src[p..]) {
            *d = max_plain(a, b);
        }
        std::mem::swap(&mut src, &mut dst);
        p *= 2;
    }
    let off = w - p;
    for ((o, &a), &b) in out[..n].iter_mut().zip(&src[..n]).zip(&src[off..]) {
        *o = max_plain(a, b);
    }
}

/// Pass 2: disparity to points in `base`, their heights and classes, and the per-cell
/// statistics. `depth_of` gives Z, NaN for an invalid or non-positive disparity. Where
/// the CPU has AVX2 the same code runs compiled for it (the row loops on eight pixels at
/// once instead of four; no fused multiply-add, so the results are the same bit for bit).
#[allow(clippy::too_many_arguments)]
fn map_points<T: RawDisparity>(
    data: &[T],
    rays: &Rays,
    p: &PointParams,
    depth_of: impl Fn(T) -> f32,
    scratch: &mut RowScratch,
    points: &mut [ClassifiedPoint],
    far_rays: &mut [[f32; 3]],
    cells: &mut Cells,
) -> PointCounts {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above
        return unsafe {
            map_points_avx2(data, rays, p, depth_of, scratch, points, far_rays, cells)
        };
    }
    map_points_body(data, rays, p, depth_of, scratch, points, far_rays, cells)
}

/// [`map_points_body`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn map_points_avx2<T: RawDisparity>(
    data: &[T],
    rays: &Rays,
    p: &PointParams,
    depth_of: impl Fn(T) -> f32,
    scratch: &mut RowScratch,
    points: &mut [ClassifiedPoint],
    far_rays: &mut [[f32; 3]],
    cells: &mut Cells,
) -> PointCounts {
    map_points_body(data, rays, p, depth_of, scratch, points, far_rays, cells)
}

/// The body of [`map_points`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn map_points_body<T: RawDisparity>(
    data: &[T],
    rays: &Rays,
    p: &PointParams,
    depth_of: impl Fn(T) -> f32,
    scratch: &mut RowScratch,
    points: &mut [ClassifiedPoint],
    far_rays: &mut [[f32; 3]],
    cells: &mut Cells,
) -> PointCounts {
    cells.reset();
    let mut counts = PointCounts::default();
    let w = rays.width_px();
    for (row_data, row) in data.chunks_exact(w).zip(&rays.row_m) {
        for (z, &raw) in scratch.depth_m.iter_mut().zip(row_data) {
            *z = depth_of(raw);
        }
        if p.fringe_px > 0 {
            drop_fringe(row_data, scratch, p);
        }
        scratch.project(row, rays, p);
        let s = &*scratch;
        let n = s.depth_m.len();
        let (zs, xs, ys, zzs) = (&s.depth_m[..n], &s.x_m[..n], &s.y_m[..n], &s.z_m[..n]);
        let (hs, cs) = (&s.height_m[..n], &s.cell[..n]);
        let (sigmas, bands) = (&s.sigma_z_m[..n], &s.band_m[..n]);
        let (keys, r2s) = (&s.key[..n], &s.r2_m2[..n]);
        // the row's outermost measured pixels (NaN: invalid or fringe); beyond them the
        // surfaces go on unseen
        let first = zs.iter().position(|z| !z.is_nan()).unwrap_or(n);
        let last = zs.iter().rposition(|z| !z.is_nan()).unwrap_or(0);
        let (cut_lo, cut_hi) = (first + CUT_PX, last.saturating_sub(CUT_PX));
        for u in 0..n {
            let z = zs[u];
            // NaN (invalid) fails this test too
            let point = z <= p.max_range_m;
            if !point {
                if z.is_nan() {
                    if s.fringe[u] {
                        counts.fringe_px += 1;
                    } else {
                        counts.invalid_px += 1;
                    }
                } else {
                    if let (Some(r), Some(col)) = (
                        far_rays.get_mut(counts.too_far_px as usize),
                        rays.col_m.get(u),
                    ) {
                        *r = ray(row, col);
                    }
                    counts.too_far_px += 1;
                }
                continue;
            }
            let q = [xs[u], ys[u], zzs[u]];
            let height = hs[u];
            let (sigma_z, band) = (sigmas[u], bands[u]);
            let class = if height.abs() <= band {
                PointClass::Floor
            } else if height > p.chair_height_m {
                PointClass::Overhead
            } else if height > band {
                PointClass::Obstacle
            } else {
                PointClass::DropOff
            };
            counts.by_class[class as usize] += 1;
            if let Some(pt) = points.get_mut(counts.points as usize) {
                *pt = ClassifiedPoint {
                    point_in_base: Point3::new(q[0], q[1], q[2]),
                    height_m: height,
                    depth_m: z,
                    sigma_z_m: sigma_z,
                    class,
                };
            }
            counts.points += 1;
            let fine = BinnedPoint {
                key: keys[u],
                r2_m2: r2s[u],
                u_px: u,
                cut_px: (cut_lo, cut_hi),
            };
            add_point(cells, p, q, z, sigma_z, height, class, cs[u], fine);
        }
    }
    let far = far_rays.get(..counts.too_far_px as usize).unwrap_or(&[]);
    for &ray in far {
        p.geo.vote_missing_floor(cells, &p.plane, ray, p.sigma_k);
    }
    counts
}

/// What the row pass worked out for a point's binning besides its coordinates.
#[derive(Debug, Clone, Copy)]
struct BinnedPoint {
    /// [`angle_key`] within its cell, NaN where there is none
    key: f32,
    /// squared horizontal range from the base origin, m^2
    r2_m2: f32,
    /// image column, and the columns up to and from which [`EdgePoint::cut`] holds
    u_px: usize,
    cut_px: (usize, usize),
}

/// One classified point into the cell statistics.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn add_point(
    cells: &mut Cells,
    p: &PointParams,
    q: [f32; 3],
    depth_m: f32,
    sigma_z_m: f32,
    height_m: f32,
    class: PointClass,
    cell: u32,
    fine: BinnedPoint,
) {
    let geo = &p.geo;
    let t = geo.translation_m;
    if class == PointClass::DropOff {
        let ray = [
            (q[0] - t[0]) / depth_m,
            (q[1] - t[1]) / depth_m,
            (q[2] - t[2]) / depth_m,
        ];
        geo.vote_missing_floor(cells, &p.plane, ray, p.sigma_k);
    }
    if cell == NO_CELL {
        return;
    }
    let idx = cell as usize;
    let high = height_m > p.standing_max_base_m;
    if class == PointClass::Floor && !high {
        if let Some(c) = cells.counts.get_mut(idx) {
            c.floor += 1;
        }
        return;
    }
    let Some((c, d)) = cells.detail_only_mut(idx) else {
        return;
    };
    let ep = || EdgePoint {
        x_m: q[0],
        y_m: q[1],
        depth_m,
        sigma_z_m,
        cut: fine.u_px <= fine.cut_px.0 || fine.u_px >= fine.cut_px.1,
    };
    // NaN: the cell holds the base origin, no angle key
    let key = fine.key;
    let has_key = !key.is_nan();
    match class {
        PointClass::Floor => c.floor += 1,
        PointClass::Obstacle => {
            c.obstacle += 1;
            c.obstacle_min_height_m = c.obstacle_min_height_m.min(height_m);
            if has_key {
                if high {
                    d.obstacle_high_ext.add_r2(ep(), key, fine.r2_m2);
                } else {
                    d.obstacle_ext.add_r2(ep(), key, fine.r2_m2);
                }
            }
            if !high {
                c.standing += 1;
            }
        }
        PointClass::Overhead => c.overhead += 1,
        PointClass::DropOff => {
            c.drop += 1;
            if has_key {
                d.drop_ext.add_r2(ep(), key, fine.r2_m2);
            }
        }
    }
    if high && height_m < d.high.lowest_m[HEIGHT_RANK - 1] {
        let low = &mut d.high.lowest_m;
        let mut k = HEIGHT_RANK - 1;
        while k > 0 && low[k - 1] > height_m {
            low[k] = low[k - 1];
            k -= 1;
        }
        low[k] = height_m;
        if height_m < d.high.height_m {
            d.high.height_m = height_m;
            d.high.x_m = q[0];
            d.high.y_m = q[1];
            d.high.z_m = q[2];
            d.high.depth_m = depth_m;
            d.high.sigma_z_m = sigma_z_m;
        }
    }
}

/// The mapping pipeline with every buffer it needs.
#[derive(Debug)]
pub struct Mapper {
    cfg: MappingConfig,
    width_px: u32,
    height_px: u32,
    rotation: [[f32; 3]; 3],
    translation_m: [f32; 3],
    rays: Rays,
    scratch: RowScratch,
    /// one slot per pixel; the first `points_len` hold the last frame's points
    points: Vec<ClassifiedPoint>,
    points_len: usize,
    /// write the points into `points` ([`Mapper::set_keep_points`])
    keep_points: bool,
    /// one slot per pixel: unit-depth rays of pixels beyond the maximum range
    far_rays: Vec<[f32; 3]>,
    /// the floor fit's candidates (every `FIT_STRIDE`th column, in `base`)
    fit_points: Vec<[f32; 3]>,
    /// Z per Q4 code for the last frame's `f B`
    depth_table: DepthTable,
    cells: Cells,
    standing: Vec<bool>,
    /// gap scan: nearest standing cell per bin
    gap_range_m: [f32; POLAR_BINS],
    gap_owner: [u32; POLAR_BINS],
    clusters: Vec<Cluster>,
    found: Vec<Freespace>,
    /// where each found freespace lies in the scan, parallel to `found`
    found_gaps: Vec<GapInfo>,
    /// (height, sigma) of the cells over one gap's corridor
    gap_heights: Vec<(f32, f32, f32)>,
    /// which cells' floor the camera can see, for the last geometry and search
    view: ViewTable,
    /// this frame's floor walk per polar bin
    walks: Walks,
    /// this frame's counts of what was seen ([`FrameStats`])
    seen_stats: SeenStats,
}

/// One frame's cells as the floor walk reads them.
struct FrameCells<'a> {
    grid: &'a [u8],
    standing: &'a [bool],
    counts: &'a [CellCounts],
    floor_min: u32,
}

impl CellEvidence for FrameCells<'_> {
    fn blocks(&self, idx: usize) -> bool {
        match self.grid.get(idx).copied() {
            Some(cell::OBSTACLE) => self.standing.get(idx).copied().unwrap_or(true),
            Some(cell::DROP_OFF) => true,
            _ => false,
        }
    }

    /// Enough floor points, in a cell that is free, overhead, or a hanging obstacle (a bar
    /// or a table top over seen floor).
    fn floor_seen(&self, idx: usize) -> bool {
        let code = self.grid.get(idx).copied().unwrap_or(cell::UNKNOWN);
        let floor_kind = code == cell::FREE
            || code == cell::OVERHEAD
            || (code == cell::OBSTACLE && !self.standing.get(idx).copied().unwrap_or(true));
        floor_kind
            && self
                .counts
                .get(idx)
                .is_some_and(|c| c.floor >= self.floor_min)
    }
}

/// What one frame saw and did not see.
#[derive(Debug, Clone, Copy, Default)]
struct SeenStats {
    cells_in_view: u32,
    cells_unknown: u32,
    gaps_without_floor: u32,
    heights_cut_by_unseen: u32,
}

/// What a stereo camera's geometry can be: focal lengths of 1 px to 100 000 px, a baseline
/// of 1 mm to 10 m, a principal point within 100 000 px of the origin. Outside, the depths
/// and their sigmas mean nothing (and overflow the message's ranges).
const GEOMETRY_RANGES: [(&str, f32, f32); 5] = [
    ("fx_px", 1.0, 1.0e5),
    ("fy_px", 1.0, 1.0e5),
    ("baseline_m", 1.0e-3, 10.0),
    ("cx_px", -1.0e5, 1.0e5),
    ("cy_px", -1.0e5, 1.0e5),
];

fn geometry_ok(g: &StereoGeometry) -> Result<(), MappingError> {
    let values = [g.fx_px, g.fy_px, g.baseline_m, g.cx_px, g.cy_px];
    for ((field, min, max), value) in GEOMETRY_RANGES.into_iter().zip(values) {
        // NaN fails this test too
        if !(min..=max).contains(&value) {
            return Err(MappingError::Geometry {
                field,
                value,
                min,
                max,
            });
        }
    }
    Ok(())
}

impl Mapper {
    /// Checks the configuration and allocates every buffer for `width_px` x `height_px`
    /// frames.
    pub fn new(cfg: MappingConfig, width_px: u32, height_px: u32) -> Result<Self, MappingError> {
        let problems = cfg.validate();
        if !problems.is_empty() {
            return Err(MappingError::InvalidConfig { problems });
        }
        if width_px == 0 || height_px == 0 || width_px > MAX_SIDE_PX || height_px > MAX_SIDE_PX {
            return Err(MappingError::ImageSize {
                width_px,
                height_px,
                max: MAX_SIDE_PX,
            });
        }
        let iso = cfg.base_from_camera();
        let r = iso.rotation.to_rotation_matrix();
        let m = r.matrix();
        let rotation = [0, 1, 2].map(|c| [0, 1, 2].map(|row| m[(row, c)] as f32));
        let t = iso.translation.vector;
        let translation_m = [t.x as f32, t.y as f32, t.z as f32];
        let pixels = width_px as usize * height_px as usize;
        let mut mapper = Self {
            width_px,
            height_px,
            rotation,
            translation_m,
            rays: Rays {
                geometry: StereoGeometry::default(),
                row_m: vec![[0.0; 3]; height_px as usize],
                col_m: vec![[0.0; 3]; width_px as usize],
                col_each_m: [0, 1, 2].map(|_| vec![0.0; width_px as usize]),
                fit_row: vec![true; height_px as usize],
            },
            scratch: RowScratch::new(width_px as usize),
            points: vec![ClassifiedPoint::default(); pixels],
            points_len: 0,
            keep_points: true,
            far_rays: vec![[0.0; 3]; pixels],
            fit_points: Vec::with_capacity(pixels / FIT_STRIDE + 1),
            depth_table: DepthTable::new(),
            cells: Cells::new(&GridGeom::new(&cfg, translation_m)),
            standing: vec![false; CELLS],
            gap_range_m: [f32::INFINITY; POLAR_BINS],
            gap_owner: [NO_CELL; POLAR_BINS],
            clusters: Vec::with_capacity(POLAR_BINS),
            found: Vec::with_capacity(POLAR_BINS),
            found_gaps: Vec::with_capacity(POLAR_BINS),
            gap_heights: Vec::with_capacity(CELLS),
            view: ViewTable::new(),
            walks: Walks::default(),
            seen_stats: SeenStats::default(),
            cfg,
        };
        mapper.set_rays(StereoGeometry {
            fx_px: 1.0,
            fy_px: 1.0,
            ..StereoGeometry::default()
        });
        Ok(mapper)
    }

    /// Width of the disparity maps this mapper takes, pixels.
    pub fn width_px(&self) -> u32 {
        self.width_px
    }

    /// Height of the disparity maps this mapper takes, pixels.
    pub fn height_px(&self) -> u32 {
        self.height_px
    }

    /// The configuration.
    pub fn config(&self) -> &MappingConfig {
        &self.cfg
    }

    /// The points of the last frame (for pictures and checks); empty while
    /// [`Mapper::set_keep_points`] has them off.
    pub fn points(&self) -> &[ClassifiedPoint] {
        self.points.get(..self.points_len).unwrap_or(&[])
    }

    /// Whether each frame's points are written for [`Mapper::points`] (on by default).
    /// The distance map does not need them: a caller that never looks at the points (the
    /// mapping service) turns this off and saves writing up to one point per pixel (bar-120:
    /// 41.9 M instructions per frame with them, 38.3 M without). The frame's statistics
    /// count the points either way.
    pub fn set_keep_points(&mut self, keep: bool) {
        self.keep_points = keep;
        if !keep {
            self.points_len = 0;
        }
    }

    fn set_rays(&mut self, g: StereoGeometry) {
        let [c0, c1, c2] = self.rotation;
        for (v, row) in self.rays.row_m.iter_mut().enumerate() {
            let b = (v as f32 - g.cy_px) / g.fy_px;
            *row = [0, 1, 2].map(|i| b * c1[i] + c2[i]);
        }
        for (u, col) in self.rays.col_m.iter_mut().enumerate() {
            let a = (u as f32 - g.cx_px) / g.fx_px;
            *col = [0, 1, 2].map(|i| a * c0[i]);
        }
        for (k, each) in self.rays.col_each_m.iter_mut().enumerate() {
            for (e, col) in each.iter_mut().zip(&self.rays.col_m) {
                *e = col[k];
            }
        }
        let (bound_m, range_m) = (self.fit_height_bound_m(), self.cfg.ground_fit_max_range_m);
        let t = self.translation_m;
        for (fit, row) in self.rays.fit_row.iter_mut().zip(&self.rays.row_m) {
            *fit = self
                .rays
                .col_m
                .iter()
                .any(|col| may_reach_floor(t, ray(row, col), bound_m, range_m));
        }
        self.rays.geometry = g;
    }

    /// Maps one disparity frame into `out`: grid, polar scan and freespaces, plus the
    /// grid and scan conventions (`polar_start_rad`, `polar_bin_rad`, `grid_cell_m`,
    /// `grid_origin_*`). The header is left to the caller. No allocation.
    pub fn process_into(
        &mut self,
        disparity: DisparityView<'_>,
        out: &mut DistanceMap,
    ) -> Result<FrameStats, MappingError> {
        if disparity.width_px != self.width_px || disparity.height_px != self.height_px {
            return Err(MappingError::FrameSize {
                found_width_px: disparity.width_px,
                found_height_px: disparity.height_px,
                width_px: self.width_px,
                height_px: self.height_px,
            });
        }
        let expected = self.width_px as usize * self.height_px as usize;
        if disparity.len() != expected {
            return Err(MappingError::DisparityLength {
                found: disparity.len(),
                expected,
                width_px: self.width_px,
                height_px: self.height_px,
            });
        }
        let g = disparity.geometry;
        geometry_ok(&g)?;
        if g != self.rays.geometry {
            self.set_rays(g);
        }
        let (camera, placement) = (self.camera_pose(), self.placement());
        self.view.update(
            g,
            disparity.search,
            &camera,
            &placement,
            (self.width_px, self.height_px),
            self.cfg.max_range_m,
        );
        self.seen_stats = SeenStats::default();
        let fb = g.fx_px * g.baseline_m;
        if let DisparityData::Q4(_) = disparity.data {
            self.depth_table.set(fb);
        }
        let f32_depth = |d: f32| {
            // NaN, +inf and d <= 0 all fail this test
            if d > 0.0 && d < f32::INFINITY {
                fb / d
            } else {
                f32::NAN
            }
        };
        let (plane, fitted) = if self.cfg.ground_plane_fit {
            let (t, max, fit_max, bound) = (
                self.translation_m,
                self.cfg.max_range_m,
                self.cfg.ground_fit_max_range_m,
                self.fit_height_bound_m(),
            );
            match disparity.data {
                DisparityData::Q4(d) => collect_fit_points(
                    d,
                    &self.rays,
                    t,
                    max,
                    fit_max,
                    bound,
                    |c| self.depth_table.depth_m(c),
                    &mut self.fit_points,
                ),
                DisparityData::F32(d) => collect_fit_points(
                    d,
                    &self.rays,
                    t,
                    max,
                    fit_max,
                    bound,
                    f32_depth,
                    &mut self.fit_points,
                ),
            }
            match self.fit_plane() {
                Some(p) => (p, true),
                None => (GroundPlane::NOMINAL, false),
            }
        } else {
            self.fit_points.clear();
            (GroundPlane::NOMINAL, false)
        };
        let params = PointParams {
            geo: self.grid_geom(),
            plane,
            max_range_m: self.cfg.max_range_m,
            sigma_k: self.cfg.sigma_disparity_px / fb,
            floor_band_m: self.cfg.floor_band_m,
            floor_band_sigmas: self.cfg.floor_band_sigmas,
            chair_height_m: self.cfg.chair_height_m,
            standing_max_base_m: self.cfg.standing_max_base_m,
            fringe_px: self.cfg.fringe_px as usize,
            fringe_step_px: self.cfg.fringe_step_px,
        };
        // an empty slice takes no point: `map_points` writes only where a slot exists
        let point_slots: &mut [ClassifiedPoint] = if self.keep_points {
            &mut self.points
        } else {
            &mut []
        };
        let PointCounts {
            points,
            invalid_px,
            too_far_px,
            by_class: counts,
            fringe_px,
        } = match disparity.data {
            DisparityData::Q4(d) => map_points(
                d,
                &self.rays,
                &params,
                |c| self.depth_table.depth_m(c),
                &mut self.scratch,
                point_slots,
                &mut self.far_rays,
                &mut self.cells,
            ),
            DisparityData::F32(d) => map_points(
                d,
                &self.rays,
                &params,
                f32_depth,
                &mut self.scratch,
                point_slots,
                &mut self.far_rays,
                &mut self.cells,
            ),
        };
        self.points_len = if self.keep_points { points as usize } else { 0 };
        self.fill_grid(out);
        self.fill_scans(out);
        self.trace_floor(out);
        self.find_freespaces(out, &disparity);
        let found = self.found.len() as u32;
        self.mark_low_gaps(out);
        out.freespace_count = self.found.len().min(MAX_FREESPACES) as u32;
        out.freespaces = [Freespace::default(); MAX_FREESPACES];
        for (o, f) in out.freespaces.iter_mut().zip(&self.found) {
            *o = *f;
        }
        tracing::trace!(
            points,
            invalid_px,
            too_far_px,
            fitted,
            freespaces = found,
            "mapped frame"
        );
        Ok(FrameStats {
            points,
            invalid_px,
            too_far_px,
            fringe_px,
            floor_points: counts[0],
            obstacle_points: counts[1],
            overhead_points: counts[2],
            drop_off_points: counts[3],
            ground_plane: plane,
            ground_plane_fitted: fitted,
            freespaces_found: found,
            cells_in_view: self.seen_stats.cells_in_view,
            cells_unknown: self.seen_stats.cells_unknown,
            gaps_without_floor: self.seen_stats.gaps_without_floor,
            heights_cut_by_unseen: self.seen_stats.heights_cut_by_unseen,
        })
    }

    /// The camera's pose in `base`, as the view table and the unknown's edge points use it.
    fn camera_pose(&self) -> CameraPose {
        CameraPose {
            axes: self.rotation,
            translation_m: self.translation_m,
        }
    }

    fn placement(&self) -> GridPlacement {
        GridPlacement {
            origin_x_m: self.cfg.grid_origin_x_m,
            origin_y_m: self.cfg.grid_origin_y_m(),
            cell_m: self.cfg.grid_cell_m,
        }
    }

    /// The seen floor per polar bin ([`crate::seen::trace_bins`]) into the map's
    /// `polar_view_m`, `polar_floor_m` and `polar_unknown_m`; then the unknown within the
    /// look-ahead into the gap scan as standing obstacles: a surface no disparity was
    /// measured on stands where the seen floor ends, and it bounds gaps like any other.
    fn trace_floor(&mut self, out: &mut DistanceMap) {
        let params = WalkParams {
            polar_start_rad: self.cfg.polar_start_rad(),
            polar_bin_rad: self.cfg.polar_bin_rad(),
            step_m: 0.5 * self.cfg.grid_cell_m,
            max_range_m: self.cfg.max_range_m,
            hide_height_m: self.cfg.floor_hide_height_m,
        };
        let evidence = FrameCells {
            grid: &out.grid,
            standing: &self.standing,
            counts: &self.cells.counts,
            floor_min: self.cfg.floor_min_points,
        };
        trace_bins(
            &evidence,
            &self.view,
            &self.placement(),
            &self.camera_pose(),
            &params,
            &mut self.walks,
        );
        out.polar_view_m = self.walks.view_m;
        out.polar_floor_m = self.walks.floor_m;
        out.polar_unknown_m = self.walks.unknown_m;
        let look_ahead = self.cfg.look_ahead_m;
        for (b, &r) in self.walks.unknown_m.iter().enumerate() {
            if r > 0.0 && r <= look_ahead && r < self.gap_range_m[b] {
                self.gap_range_m[b] = r;
                self.gap_owner[b] = UNKNOWN_OWNER + b as u32;
            }
        }
    }

    /// The edge point of the unknown boundary of bin `b`: on the bin's centre ray where its
    /// seen floor ends, with the depth and depth sigma of that floor point.
    fn unknown_edge_point(&self, out: &DistanceMap, b: usize) -> EdgePoint {
        let r = out.polar_unknown_m.get(b).copied().unwrap_or(0.0);
        let theta = self.cfg.polar_start_rad() + (b as f32 + 0.5) * self.cfg.polar_bin_rad();
        let (x, y) = (r * theta.cos(), r * theta.sin());
        let depth = self.camera_pose().in_camera([x, y, 0.0])[2].max(1.0e-3);
        let g = &self.rays.geometry;
        let sigma_k = self.cfg.sigma_disparity_px / (g.fx_px * g.baseline_m);
        EdgePoint {
            x_m: x,
            y_m: y,
            depth_m: depth,
            sigma_z_m: depth * depth * sigma_k,
            cut: false,
        }
    }

    /// Least-squares floor plane z = a x + b y + c on the fit's candidates: first on the
    /// seed band round the nominal floor, then up to `FIT_REFITS` times on the floor band
    /// round the previous fit (which drops what the wide seed band let in, e.g. the floor
    /// beyond a step down).
    fn fit_plane(&self) -> Option<GroundPlane> {
        let mut plane = GroundPlane::NOMINAL;
        let mut band = self.cfg.ground_fit_seed_band_m;
        for _ in 0..=FIT_REFITS {
            // sums of x x, x y, x, y y, y, 1, x z, y z, z
            let mut acc = [0.0f64; 9];
            let mut n = 0u32;
            for &q in &self.fit_points {
                if plane.height_m(q).abs() > band {
                    continue;
                }
                let (x, y, z) = (f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
                acc[0] += x * x;
                acc[1] += x * y;
                acc[2] += x;
                acc[3] += y * y;
                acc[4] += y;
                acc[5] += 1.0;
                acc[6] += x * z;
                acc[7] += y * z;
                acc[8] += z;
                n += 1;
            }
            if (n * FIT_STRIDE as u32) < self.cfg.ground_fit_min_points {
                return None;
            }
            let m = Matrix3::new(
                acc[0], acc[1], acc[2], acc[1], acc[3], acc[4], acc[2], acc[4], acc[5],
            );
            let rhs = Vector3::new(acc[6], acc[7], acc[8]);
            let abc = m.lu().solve(&rhs)?;
            let (a, b, c) = (abc[0], abc[1], abc[2]);
            let k = (1.0 + a * a + b * b).sqrt();
            if !(k.is_finite() && c.is_finite()) {
                return None;
            }
            let fitted = GroundPlane {
                normal: [(-a / k) as f32, (-b / k) as f32, (1.0 / k) as f32],
                offset_m: (c / k) as f32,
                inliers: n * FIT_STRIDE as u32,
            };
            // a refit that returns the plane it started from selects the same points
            // again: the remaining refits would repeat it exactly
            let converged = band == self.cfg.floor_band_m && fitted == plane;
            plane = fitted;
            if converged {
                break;
            }
            band = self.cfg.floor_band_m;
        }
        let tilt_ok = plane.tilt_rad() <= self.cfg.ground_fit_max_tilt_deg.to_radians();
        let offset_ok = plane.offset_m.abs() <= self.cfg.ground_fit_max_offset_m;
        (tilt_ok && offset_ok).then_some(plane)
    }

    /// Fit candidates are points within this height of the nominal floor: farther from
    /// it, a point lies off every plane the fit may accept (tilt and offset within their
    /// limits) by more than either band anywhere within the fit's range.
    fn fit_height_bound_m(&self) -> f32 {
        let c = &self.cfg;
        let tilt = c.ground_fit_max_tilt_deg.to_radians();
        let band = c.ground_fit_seed_band_m.max(c.floor_band_m);
        c.ground_fit_max_offset_m + c.ground_fit_max_range_m * tilt.tan() + band / tilt.cos()
    }

    fn grid_geom(&self) -> GridGeom {
        GridGeom::new(&self.cfg, self.translation_m)
    }

    fn cell_of(&self, x_m: f32, y_m: f32) -> Option<usize> {
        self.grid_geom().cell_of(x_m, y_m)
    }

    /// Cell codes, and which cells are standing obstacles (they shape widths).
    fn fill_grid(&mut self, out: &mut DistanceMap) {
        let min = self.cfg.min_points_per_cell;
        let floor_min = self.cfg.floor_min_points;
        let standing_max = self.cfg.standing_max_base_m;
        for (idx, ((code, stand), c)) in out
            .grid
            .iter_mut()
            .zip(self.standing.iter_mut())
            .zip(&self.cells.counts)
            .enumerate()
        {
            // floor points a disparity error lifts out of the floor band (at depth
            // discontinuities) are low and a minority among the cell's floor points: a
            // cell whose obstacle points are all low must have more of them than of floor
            // (a real low obstacle's face does); one with points higher up (a table top
            // over visible floor) need not
            let low_only = c.obstacle == c.standing;
            let (k, s) = if c.obstacle >= min && (!low_only || c.obstacle >= c.floor) {
                let hanging = c.obstacle_min_height_m > standing_max && c.floor > 0;
                (cell::OBSTACLE, !hanging)
            } else if c.drop >= min && c.drop > c.floor {
                (cell::DROP_OFF, true)
            } else if c.overhead >= min {
                (cell::OVERHEAD, false)
            } else if c.floor >= floor_min {
                (cell::FREE, false)
            } else {
                (empty_cell_code(self.view.code(idx)), false)
            };
            *code = k;
            *stand = s;
            if self.view.code(idx) == VIEW_IN {
                self.seen_stats.cells_in_view += 1;
                self.seen_stats.cells_unknown += u32::from(k == cell::UNKNOWN);
            }
        }
        out.grid_cell_m = self.cfg.grid_cell_m;
        out.grid_origin_x_m = self.cfg.grid_origin_x_m;
        out.grid_origin_y_m = self.cfg.grid_origin_y_m();
    }

    fn bin_of(&self, angle_rad: f32) -> Option<usize> {
        let b = ((angle_rad - self.cfg.polar_start_rad()) / self.cfg.polar_bin_rad()).floor();
        (b >= 0.0 && b < POLAR_BINS as f32).then_some(b as usize)
    }

    /// The cell's representative points: obstacle points for obstacle cells, drop-off
    /// evidence otherwise.
    fn cell_extremes(&self, code: u8, idx: usize) -> &Extremes {
        let c = &self.cells.detail[idx];
        if code == cell::OBSTACLE {
            // standing points shape widths; a cell seen only higher up uses those
            if c.obstacle_ext.near_r2.is_finite() {
                &c.obstacle_ext
            } else {
                &c.obstacle_high_ext
            }
        } else {
            &c.drop_ext
        }
    }

    /// The output scan (every obstacle and drop-off cell) and the gap scan (standing cells
    /// within the look-ahead).
    fn fill_scans(&mut self, out: &mut DistanceMap) {
        out.polar_start_rad = self.cfg.polar_start_rad();
        out.polar_bin_rad = self.cfg.polar_bin_rad();
        out.polar_range_m = [f32::INFINITY; POLAR_BINS];
        self.gap_range_m = [f32::INFINITY; POLAR_BINS];
        self.gap_owner = [NO_CELL; POLAR_BINS];
        let look_ahead = self.cfg.look_ahead_m;
        for idx in 0..CELLS {
            let code = out.grid[idx];
            if code != cell::OBSTACLE && code != cell::DROP_OFF {
                continue;
            }
            let ext = *self.cell_extremes(code, idx);
            if !ext.near_r2.is_finite() {
                continue;
            }
            let range = ext.near_r2.sqrt();
            let (Some(lo), Some(hi)) = (
                self.bin_of(ext.right.angle_rad()),
                self.bin_of(ext.left.angle_rad()),
            ) else {
                continue;
            };
            let stand = self.standing[idx] && range <= look_ahead;
            for b in lo.min(hi)..=hi.max(lo) {
                if range < out.polar_range_m[b] {
                    out.polar_range_m[b] = range;
                }
                if stand && range < self.gap_range_m[b] {
                    self.gap_range_m[b] = range;
                    self.gap_owner[b] = idx as u32;
                }
            }
        }
    }

    fn owner_points(&self, out: &DistanceMap, bin: usize) -> Option<[EdgePoint; 3]> {
        let owner = self.gap_owner[bin];
        if owner == NO_CELL {
            return None;
        }
        if owner >= UNKNOWN_OWNER {
            let p = self.unknown_edge_point(out, (owner - UNKNOWN_OWNER) as usize);
            return Some([p; 3]);
        }
        let idx = owner as usize;
        Some(self.cell_extremes(out.grid[idx], idx).points())
    }

    /// Clusters in the gap scan, then one freespace per pair of neighbouring clusters.
    fn find_freespaces(&mut self, out: &DistanceMap, disparity: &DisparityView<'_>) {
        let fx_px = disparity.geometry.fx_px;
        self.clusters.clear();
        self.found.clear();
        self.found_gaps.clear();
        let brk = self.cfg.cluster_break_m;
        let mut prev: Option<usize> = None;
        for b in 0..POLAR_BINS {
            if self.gap_owner[b] == NO_CELL {
                continue;
            }
            let joined = match prev {
                Some(pb) if self.gap_owner[pb] == self.gap_owner[b] => true,
                Some(pb) => match (self.owner_points(out, pb), self.owner_points(out, b)) {
                    (Some(a), Some(c)) => a.iter().any(|p| c.iter().any(|q| p.dist_m(q) <= brk)),
                    _ => false,
                },
                None => false,
            };
            match (joined, self.clusters.last_mut()) {
                (true, Some(cl)) => cl.last_bin = b,
                _ => self.clusters.push(Cluster {
                    first_bin: b,
                    last_bin: b,
                }),
            }
            prev = Some(b);
        }
        self.drop_clusters_seen_through_gaps();
        let search = self.cfg.edge_search_bins as usize;
        for k in 1..self.clusters.len() {
            let right = self.clusters[k - 1];
            let left = self.clusters[k];
            let right_bins = right
                .first_bin
                .max((right.last_bin + 1).saturating_sub(search))
                ..=right.last_bin;
            let left_bins = left.first_bin..=left.last_bin.min(left.first_bin + search - 1);
            let mut best: Option<(f32, EdgePoint, EdgePoint)> = None;
            // a cell spans several bins: each run of bins with one owner is one candidate
            let mut right_owner = NO_CELL;
            for rb in right_bins {
                if std::mem::replace(&mut right_owner, self.gap_owner[rb]) == right_owner {
                    continue;
                }
                let Some(rp) = self.owner_points(out, rb) else {
                    continue;
                };
                let mut left_owner = NO_CELL;
                for lb in left_bins.clone() {
                    if std::mem::replace(&mut left_owner, self.gap_owner[lb]) == left_owner {
                        continue;
                    }
                    let Some(lp) = self.owner_points(out, lb) else {
                        continue;
                    };
                    for a in &rp {
                        for c in &lp {
                            // the closest pair; among near-equal pairs the nearer one
                            let score = a.dist_m(c) + 0.005 * (a.range_m() + c.range_m());
                            if best.is_none_or(|(s, _, _)| score < s) {
                                best = Some((score, *a, *c));
                            }
                        }
                    }
                }
            }
            if let Some((_, edge_right, edge_left)) = best {
                if self.mouth_hidden(edge_left, edge_right) {
                    continue;
                }
                if self.mouth_along_a_cut(&edge_left, &edge_right) {
                    continue;
                }
                if edge_left.dist_m(&edge_right) < self.cfg.min_freespace_width_m
                    || self.seen_width_m(&edge_left, &edge_right) < self.cfg.min_freespace_width_m
                {
                    continue;
                }
                let interior = right.last_bin + 1..left.first_bin;
                if !self.floor_seen_through(out, interior, &edge_left, &edge_right) {
                    self.seen_stats.gaps_without_floor += 1;
                    continue;
                }
                let mut heights = std::mem::take(&mut self.gap_heights);
                let (mut f, low_offset_m) =
                    self.measure_gap(edge_left, edge_right, fx_px, &mut heights);
                self.gap_heights = heights;
                if let Some(h) = self.unseen_height_m(out, disparity, &edge_left, &edge_right) {
                    if h < f.height_m {
                        f.height_m = h;
                        f.height_sigma_m = f.height_sigma_m.max(UNSEEN_ROW_M);
                        self.seen_stats.heights_cut_by_unseen += 1;
                    }
                }
                self.found.push(f);
                self.found_gaps.push(GapInfo {
                    right_bin: right.last_bin,
                    left_bin: left.first_bin,
                    left: edge_left,
                    right: edge_right,
                    low_offset_m,
                });
            }
        }
        // nearest first, a stable order for equal distances
        let n = self.found.len();
        for i in 1..n {
            let mut j = i;
            while j > 0 && self.found[j].distance_m < self.found[j - 1].distance_m {
                self.found.swap(j, j - 1);
                self.found_gaps.swap(j, j - 1);
                j -= 1;
            }
        }
    }

    /// Removes every run of clusters seen through a gap between the two clusters either
    /// side of it: a run wholly farther than both neighbours' facing ends by more than
    /// `cluster_break_m` (the walls of the room behind a doorway). Left in, it would split
    /// the doorway into false gaps with each side and hide the real one. A cluster between
    /// the neighbours' ranges stays: it may narrow the passage.
    fn drop_clusters_seen_through_gaps(&mut self) {
        let brk = self.cfg.cluster_break_m;
        let ranges = &self.gap_range_m;
        let nearest = |cl: &Cluster| {
            ranges[cl.first_bin..=cl.last_bin]
                .iter()
                .copied()
                .fold(f32::INFINITY, f32::min)
        };
        let mut k = 1;
        while k + 1 < self.clusters.len() {
            let right_end = ranges[self.clusters[k - 1].last_bin];
            let mut run_nearest = f32::INFINITY;
            let mut dropped = false;
            // runs k..=m with a neighbour m + 1 on the left
            for m in k..self.clusters.len() - 1 {
                run_nearest = run_nearest.min(nearest(&self.clusters[m]));
                let left_start = ranges[self.clusters[m + 1].first_bin];
                if run_nearest > right_end.max(left_start) + brk {
                    self.clusters.drain(k..=m);
                    dropped = true;
                    break;
                }
                // a run nearer than its right neighbour's end cannot become a behind-run
                if run_nearest <= right_end + brk {
                    break;
                }
            }
            if !dropped {
                k += 1;
            }
        }
    }

    /// Whether the mouth between a gap's edge points lies behind the standing obstacles
    /// of the scan: in most of the bins between the two edges' bearings the gap scan holds
    /// a standing obstacle nearer than the mouth by more than `MOUTH_HIDDEN_CELLS` cells.
    /// Through a real gap the scan looks past the mouth (nothing in those bins, or the
    /// clusters' own sides behind it); a mouth hidden behind one of its own clusters is
    /// where that cluster meets the other out of view (a box against a wall, whose join
    /// the box itself hides), not a way through.
    fn mouth_hidden(&self, left: EdgePoint, right: EdgePoint) -> bool {
        let (Some(lb), Some(rb)) = (
            self.bin_of(left.angle_rad()),
            self.bin_of(right.angle_rad()),
        ) else {
            return false;
        };
        let tol_m = MOUTH_HIDDEN_CELLS * self.cfg.grid_cell_m;
        let (mut between, mut hidden) = (0u32, 0u32);
        for b in lb.min(rb) + 1..lb.max(rb) {
            let Some(mouth_m) = self.bin_range_to_segment_m(b, &left, &right) else {
                continue;
            };
            between += 1;
            hidden += u32::from(self.gap_range_m[b] < mouth_m - tol_m);
        }
        hidden > 0 && 2 * hidden > between
    }

    /// The width of a gap's mouth as the camera sees it: across its line of sight to the
    /// mouth's centre, metres. A mouth seen at a grazing angle (between two stretches of one
    /// wall, along the wall) shows the camera a sliver through which nothing is seen, however
    /// far apart its edges are.
    fn seen_width_m(&self, left: &EdgePoint, right: &EdgePoint) -> f32 {
        let [tx, ty, _] = self.translation_m;
        let (cx, cy) = (
            0.5 * (left.x_m + right.x_m) - tx,
            0.5 * (left.y_m + right.y_m) - ty,
        );
        let (mx, my) = (right.x_m - left.x_m, right.y_m - left.y_m);
        let norm = cx.hypot(cy);
        if norm <= 1.0e-6 {
            return mx.hypot(my);
        }
        (cx * my - cy * mx).abs() / norm
    }

    /// Whether a gap's mouth runs along the edge of the view from one of its edge points
    /// that the view cuts ([`EdgePoint::cut`]): within `CUT_MOUTH_MAX_DEG` of the
    /// camera's line of sight to that point. The cut surface goes on out of view, and a
    /// mouth seen end-on at the view's edge (a box's back corner and the wall's first point
    /// at the edge of the view, the wall between them out of view; a box top's corner the
    /// view cuts and the wall beyond) has nothing seen through it. The mouth of a real gap
    /// whose sides the view cuts runs across the view.
    fn mouth_along_a_cut(&self, left: &EdgePoint, right: &EdgePoint) -> bool {
        let [tx, ty, _] = self.translation_m;
        let along = |cut: &EdgePoint, other: &EdgePoint| {
            let (rx, ry) = (cut.x_m - tx, cut.y_m - ty);
            let (mx, my) = (other.x_m - cut.x_m, other.y_m - cut.y_m);
            let norms = (rx * rx + ry * ry).sqrt() * (mx * mx + my * my).sqrt();
            // |sin| of the angle between the line of sight and the mouth
            norms > 0.0 && (rx * my - ry * mx).abs() < CUT_MOUTH_MAX_DEG.to_radians().sin() * norms
        };
        (left.cut && along(left, right)) || (right.cut && along(right, left))
    }

    /// Whether floor is seen through a gap's mouth: in at least `floor_through_share` of
    /// the polar bins between its two clusters (`interior`), floor was seen from the view's
    /// start to `corridor_beyond_m` beyond the mouth, or up to an obstacle seen at or
    /// beyond the mouth (the passage's own sides, seen obliquely), and in at least half of
    /// them, the middle third of them included, through to `corridor_beyond_m`. A bin whose
    /// walk runs into the gap's own edge before its floor comes into view (an edge nearer
    /// than the view of the floor begins, whose cells reach into the bins beside it: a
    /// table's leg) belongs to the edge and is not counted. A bin whose
    /// seen floor ends sooner in the unknown or at the end of the view fails. A gap with nothing seen inside it is
    /// unknown, not a freespace; so is one seen end-on (no bin between its edges), and a
    /// recess (a wall right behind the whole mouth).
    fn floor_seen_through(
        &self,
        out: &DistanceMap,
        interior: std::ops::Range<usize>,
        left: &EdgePoint,
        right: &EdgePoint,
    ) -> bool {
        let beyond = self.cfg.corridor_beyond_m;
        // the bins at either end whose walk runs into that end's own edge before the floor
        // comes into view belong to the edge (its cells reach into them), not to the mouth
        let at_edge = |b: usize, edge: &EdgePoint| {
            let theta = self.cfg.polar_start_rad() + (b as f32 + 0.5) * self.cfg.polar_bin_rad();
            let end_m = self.walks.end_m[b];
            self.walks.end[b] == WalkEnd::Obstacle
                && self.walks.view_m[b].is_infinite()
                && (end_m * theta.cos() - edge.x_m).hypot(end_m * theta.sin() - edge.y_m)
                    <= EDGE_WALK_CELLS * self.cfg.grid_cell_m
        };
        let (mut first, mut last) = (interior.start, interior.end);
        while first < last && at_edge(first, right) {
            first += 1;
        }
        while last > first && at_edge(last - 1, left) {
            last -= 1;
        }
        let n = last - first;
        // the middle third of the bins (at least one): the way through the centre
        let middle = first + n / 3..(first + n - n / 3).max(first + n / 3 + 1);
        let (mut bins, mut through, mut sides, mut middle_blocked) = (0u32, 0u32, 0u32, false);
        for b in first..last {
            bins += 1;
            let Some(mouth_m) = self.bin_range_to_segment_m(b, left, right) else {
                middle_blocked |= middle.contains(&b);
                continue;
            };
            let floor_m = out.polar_floor_m[b];
            if floor_m >= mouth_m + beyond {
                through += 1;
                continue;
            }
            middle_blocked |= middle.contains(&b);
            if self.walks.end[b] == WalkEnd::Obstacle
                && floor_m >= mouth_m - 2.0 * self.cfg.grid_cell_m
            {
                sides += 1;
            }
        }
        // every bin sees floor through the mouth or up to the passage's seen sides (but
        // for `1 - floor_through_share` of them), at least half see through, and every
        // bin of the middle third does: a wall right behind the mouth makes a recess, and
        // a sliver along a wall seen at a grazing angle is no way through
        let share = self.cfg.floor_through_share * bins as f32;
        bins > 0 && (through + sides) as f32 >= share && 2 * through >= bins && !middle_blocked
    }

    /// Where the rays through a gap's mouth stop being seen: the lowest height (in steps of
    /// [`UNSEEN_ROW_M`] from `standing_max_base_m` up to `chair_height_m`) at which at
    /// least `unseen_height_share` of the samples across the mouth (inside the image and
    /// the matcher's reach) have no disparity that nothing seen explains. A ray without
    /// disparity is explained when it passes beyond the seen floor of its polar bin and
    /// that floor ended in the unknown (it meets the unseen surface standing there) or at
    /// the end of the view; it is unexplained when it comes down to seen floor (something
    /// hangs in its way: a bar or a table top without texture) or runs into an obstacle
    /// that was seen (which would have given a disparity). `None`: every row is seen.
    fn unseen_height_m(
        &self,
        out: &DistanceMap,
        disparity: &DisparityView<'_>,
        left: &EdgePoint,
        right: &EdgePoint,
    ) -> Option<f32> {
        let width = left.dist_m(right);
        let inset = self.cfg.corridor_inset_m;
        if width <= 2.0 * inset {
            return None;
        }
        let camera = self.camera_pose();
        let g = &disparity.geometry;
        let h_cam = camera.translation_m[2];
        let (border, d_max) = disparity.search.map_or((0.0, f32::INFINITY), |s| {
            (
                (s.block_px / 2) as f32,
                (s.min_disparity_px + s.num_disparities.max(1) - 1) as f32,
            )
        });
        let (w, h) = (self.width_px as f32, self.height_px as f32);
        let samples = ((width - 2.0 * inset) / 0.025).ceil().clamp(4.0, 48.0) as usize;
        let rows = ((self.cfg.chair_height_m - self.cfg.standing_max_base_m) / UNSEEN_ROW_M)
            .floor()
            .max(0.0) as usize;
        let fb = g.fx_px * g.baseline_m;
        for row in 0..=rows {
            let z = self.cfg.standing_max_base_m + row as f32 * UNSEEN_ROW_M;
            let (mut counted, mut unexplained) = (0u32, 0u32);
            for k in 0..samples {
                let a = (inset + (width - 2.0 * inset) * (k as f32 + 0.5) / samples as f32) / width;
                let (px, py) = (
                    left.x_m + a * (right.x_m - left.x_m),
                    left.y_m + a * (right.y_m - left.y_m),
                );
                let [cx, cy, cz] = camera.in_camera([px, py, z]);
                if cz <= 1.0e-3 {
                    continue;
                }
                let (u, v) = (g.fx_px * cx / cz + g.cx_px, g.fy_px * cy / cz + g.cy_px);
                if !(u >= border && u <= w - 1.0 - border && v >= border && v <= h - 1.0 - border) {
                    continue;
                }
                let d_here = fb / cz;
                if disparity.search.is_some() && (d_here > d_max || d_here > u - border) {
                    // the matcher cannot measure this ray at the mouth's depth
                    continue;
                }
                counted += 1;
                if disparity
                    .disparity_px(u.round() as usize, v.round() as usize)
                    .is_some()
                {
                    continue;
                }
                let Some(b) = self.bin_of(py.atan2(px)) else {
                    continue;
                };
                let d_mouth = camera.ground_distance_m(px, py);
                // where the ray comes down to the floor (never, going up)
                let d_floor = if z < h_cam {
                    d_mouth * h_cam / (h_cam - z)
                } else {
                    f32::INFINITY
                };
                let floor_r = out.polar_floor_m[b];
                let theta =
                    self.cfg.polar_start_rad() + (b as f32 + 0.5) * self.cfg.polar_bin_rad();
                let d_seen = camera.ground_distance_m(floor_r * theta.cos(), floor_r * theta.sin());
                let ends_at_obstacle = self.walks.end[b] == WalkEnd::Obstacle;
                if d_floor <= d_seen || ends_at_obstacle {
                    unexplained += 1;
                }
            }
            if counted >= 3 && unexplained as f32 >= self.cfg.unseen_height_share * counted as f32 {
                return Some(z);
            }
        }
        None
    }

    /// Range along the centre ray of bin `b` to the segment from `a` to `c` (the line
    /// through them where the ray runs parallel to it: `None`).
    fn bin_range_to_segment_m(&self, b: usize, a: &EdgePoint, c: &EdgePoint) -> Option<f32> {
        let theta = self.cfg.polar_start_rad() + (b as f32 + 0.5) * self.cfg.polar_bin_rad();
        let (dx, dy) = (theta.cos(), theta.sin());
        let (mx, my) = (c.x_m - a.x_m, c.y_m - a.y_m);
        // s (dx, dy) = a + t (mx, my)
        let denom = dx * my - dy * mx;
        (denom.abs() > 1.0e-6).then(|| (a.x_m * my - a.y_m * mx) / denom)
    }

    /// Width, height and the rest of one gap between its left and right edge points, and
    /// where a gap lower than the chair is blocked across its mouth (see
    /// [`GapInfo::low_offset_m`]).
    ///
    /// The height is a low quantile of the overhead cells in the corridor from
    /// `corridor_before_m` before the mouth to `corridor_beyond_m` beyond it. The chair also
    /// passes under everything between it and the mouth, and between parallel walls the
    /// mouth is merely where the walls first come into view, so a table top can stand
    /// nearer than that: the approach, from the base to the corridor, bounds the height
    /// too, where something hangs over at least half of the mouth's width
    /// ([`APPROACH_SHARE`]; a few stray points beside a door frame do not).
    fn measure_gap(
        &self,
        left: EdgePoint,
        right: EdgePoint,
        fx_px: f32,
        heights: &mut Vec<(f32, f32, f32)>,
    ) -> (Freespace, f32) {
        let width = left.dist_m(&right);
        let (cx, cy) = (0.5 * (left.x_m + right.x_m), 0.5 * (left.y_m + right.y_m));
        let (mx, my, nx, ny) = mouth_axes(&left, &right);
        let inset = self.cfg.corridor_inset_m;
        let before = self.cfg.corridor_before_m;
        let approach = before.max(cx * nx + cy * ny);
        let beyond = self.cfg.corridor_beyond_m;
        let min_standing = self.cfg.min_points_per_cell;
        heights.clear();
        // the approach: per strip of the mouth one cell wide, its lowest overhead cell, and
        // the nearest cell lower than the chair
        let c = self.cfg.grid_cell_m;
        let mut strips = [f32::INFINITY; APPROACH_STRIPS];
        let strip_count =
            (((width - 2.0 * inset) / c).ceil().max(0.0) as usize).min(APPROACH_STRIPS);
        let mut approach_low_across = 0.0f32;
        // the corridor's bounding box on the grid
        let corners = [
            (left.x_m - approach * nx, left.y_m - approach * ny),
            (left.x_m + beyond * nx, left.y_m + beyond * ny),
            (right.x_m - approach * nx, right.y_m - approach * ny),
            (right.x_m + beyond * nx, right.y_m + beyond * ny),
        ];
        let ox = self.cfg.grid_origin_x_m;
        let oy = self.cfg.grid_origin_y_m();
        let to_row = |x: f32| ((x - ox) / c).floor().clamp(0.0, GRID_ROWS as f32 - 1.0) as usize;
        let to_col = |y: f32| ((oy - y) / c).floor().clamp(0.0, GRID_COLS as f32 - 1.0) as usize;
        let rows = corners.iter().map(|p| to_row(p.0));
        let cols = corners.iter().map(|p| to_col(p.1));
        let (r0, r1) = (rows.clone().min().unwrap_or(0), rows.max().unwrap_or(0));
        let (c0, c1) = (cols.clone().min().unwrap_or(0), cols.max().unwrap_or(0));
        for r in r0..=r1 {
            for k in c0..=c1 {
                // a standing obstacle inside the corridor narrows the gap (its width
                // says so); its upper part is not an overhead point, nor are the stray
                // points of its face that noise puts in the next cell
                let near_standing = (r.saturating_sub(1)..=(r + 1).min(GRID_ROWS - 1)).any(|rr| {
                    (k.saturating_sub(1)..=(k + 1).min(GRID_COLS - 1))
                        .any(|kk| self.cells.counts[rr * GRID_COLS + kk].standing >= min_standing)
                });
                if near_standing {
                    continue;
                }
                let hp = self.cells.detail[r * GRID_COLS + k].high;
                let value = hp.lowest_m[HEIGHT_RANK - 1];
                if !value.is_finite() {
                    continue;
                }
                let along = (hp.x_m - left.x_m) * mx + (hp.y_m - left.y_m) * my;
                let across = (hp.x_m - cx) * nx + (hp.y_m - cy) * ny;
                if !(along >= inset && along <= width - inset && across <= beyond) {
                    continue;
                }
                if across >= -before {
                    heights.push((
                        value,
                        hp.sigma_height_m(self.translation_m[2], self.rays.geometry.fy_px),
                        across,
                    ));
                } else if across >= -approach && strip_count > 0 {
                    let strip = (((along - inset) / c) as usize).min(strip_count - 1);
                    strips[strip] = strips[strip].min(value);
                    if value < self.cfg.chair_height_m {
                        approach_low_across = approach_low_across.min(across);
                    }
                }
            }
        }
        // a low quantile over the corridor's cells, not the minimum: the minimum of
        // thousands of noisy points lies several sigmas below the surface
        let (mut height, mut height_sigma) = if heights.is_empty() {
            (f32::INFINITY, 0.0)
        } else {
            let k = ((heights.len() - 1) as f32 * self.cfg.height_quantile).floor() as usize;
            let (_, &mut nth, _) = heights.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
            (nth.0, nth.1)
        };
        // a gap lower than the chair is blocked at its mouth, or nearer where the approach
        // is lower than the chair
        let mut low_offset_m = 0.0f32;
        // the approach: the height under which at least APPROACH_SHARE of the strips hang
        if strip_count > 0 {
            let strips = &mut strips[..strip_count];
            let k = ((strip_count as f32 * (1.0 - APPROACH_SHARE)).floor() as usize)
                .min(strip_count - 1);
            let (_, &mut over, _) = strips.select_nth_unstable_by(k, f32::total_cmp);
            if over < height {
                height = over;
                height_sigma = height_sigma.max(c);
                if over < self.cfg.chair_height_m {
                    low_offset_m = approach_low_across;
                }
            }
        }
        let edge_sigma = |p: &EdgePoint| {
            let r = p.range_m().max(1.0e-6);
            let along_ray = ((p.x_m * mx + p.y_m * my) / r).abs();
            let pixel_m = p.depth_m / fx_px;
            pixel_m * pixel_m + (p.sigma_z_m * along_ray).powi(2)
        };
        let f = Freespace {
            width_m: width,
            height_m: if height.is_finite() { height } else { f32::MAX },
            centre_x_m: cx,
            centre_y_m: cy,
            heading_rad: cy.atan2(cx),
            distance_m: cx.hypot(cy),
            // at most the message's limit: a sigma that large is "not measured", and the
            // estimator's filters learn nothing from it
            width_sigma_m: clamp_sigma((edge_sigma(&left) + edge_sigma(&right)).sqrt()),
            height_sigma_m: clamp_sigma(height_sigma),
        };
        (f, low_offset_m)
    }

    /// A gap lower than the chair is an obstacle: its mouth goes into the grid and the
    /// bins between its edges into the scan.
    fn mark_low_gaps(&self, out: &mut DistanceMap) {
        let h = self.cfg.chair_height_m;
        let c = self.cfg.grid_cell_m;
        for (f, g) in self.found.iter().zip(&self.found_gaps) {
            if f.height_m >= h {
                continue;
            }
            // the line where it is blocked: the mouth, or nearer (a table top before it)
            let (_, _, nx, ny) = mouth_axes(&g.left, &g.right);
            let (ox, oy) = (g.low_offset_m * nx, g.low_offset_m * ny);
            let (lx, ly) = (g.left.x_m + ox, g.left.y_m + oy);
            let (rx, ry) = (g.right.x_m + ox, g.right.y_m + oy);
            let steps = ((f.width_m / (0.5 * c)).ceil() as usize).max(1);
            for s in 0..=steps {
                let a = s as f32 / steps as f32;
                if let Some(idx) = self.cell_of(lx + a * (rx - lx), ly + a * (ry - ly)) {
                    out.grid[idx] = cell::OBSTACLE;
                }
            }
            let (mx, my) = (rx - lx, ry - ly);
            for b in g.right_bin.min(g.left_bin)..=g.left_bin.max(g.right_bin) {
                let theta =
                    self.cfg.polar_start_rad() + (b as f32 + 0.5) * self.cfg.polar_bin_rad();
                let range = mouth_range_m(theta, (lx, ly), (mx, my), f.distance_m);
                if range > 0.0 && range < out.polar_range_m[b] {
                    out.polar_range_m[b] = range;
                }
            }
        }
    }
}

/// The unit vectors along a gap's mouth (left to right) and across it (away from the
/// base): `(mx, my, nx, ny)`.
fn mouth_axes(left: &EdgePoint, right: &EdgePoint) -> (f32, f32, f32, f32) {
    let width = left.dist_m(right);
    let (cx, cy) = (0.5 * (left.x_m + right.x_m), 0.5 * (left.y_m + right.y_m));
    let (mx, my) = if width > 1.0e-6 {
        (
            (right.x_m - left.x_m) / width,
            (right.y_m - left.y_m) / width,
        )
    } else {
        (0.0, -1.0)
    };
    let (mut nx, mut ny) = (-my, mx);
    if nx * cx + ny * cy < 0.0 {
        nx = -nx;
        ny = -ny;
    }
    (mx, my, nx, ny)
}

/// Where the ray at `theta_rad` from the base origin meets a gap's mouth, the segment from
/// `left` to `left + span` (metres, `base`): its range, metres. A bin's centre ray can miss
/// the segment when the mouth is seen nearly end-on (its edges at different ranges on
/// almost the same bearing): the line through the edges then meets the ray anywhere, even
/// beside the chair, so a miss takes the nearer edge's range instead. `fallback_m` is the
/// range when the ray runs parallel to the mouth.
/// The largest sigma `map/distance` carries, metres (`Freespace::validate`).
const MAX_SIGMA_M: f32 = 100.0;

/// A sigma as the message carries it: at most [`MAX_SIGMA_M`] (NaN too: a sigma that cannot
/// be worked out is as good as none).
fn clamp_sigma(sigma_m: f32) -> f32 {
    if (0.0..=MAX_SIGMA_M).contains(&sigma_m) {
        sigma_m
    } else {
        MAX_SIGMA_M
    }
}

fn mouth_range_m(theta_rad: f32, left: (f32, f32), span: (f32, f32), fallback_m: f32) -> f32 {
    let (dx, dy) = (theta_rad.cos(), theta_rad.sin());
    let ((lx, ly), (mx, my)) = (left, span);
    // s (dx, dy) = left + t (mx, my)
    let denom = dx * my - dy * mx;
    if denom.abs() <= 1.0e-6 {
        return fallback_m;
    }
    let s = (lx * my - ly * mx) / denom;
    let t = (dx * ly - dy * lx) / (mx * dy - my * dx);
    if s > 0.0 && (0.0..=1.0).contains(&t) {
        s
    } else {
        lx.hypot(ly).min((lx + mx).hypot(ly + my))
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_mouth_seen_end_on_never_comes_nearer_than_its_nearer_edge() {
        // across the ray: the ray meets it at x = 2
        let r = mouth_range_m(0.0, (2.0, 1.0), (0.0, -2.0), 9.0);
        assert!((r - 2.0).abs() < 1e-5, "{r}");
        // nearly end-on (edges at 2.9 m and 3.4 m on almost the same bearing): a ray just
        // beside it meets the line through the edges near the chair, and takes the nearer
        // edge's range instead
        let (l, rgt) = ((2.9f32, 1.10f32), (3.4f32, 1.16f32));
        let span = (rgt.0 - l.0, rgt.1 - l.1);
        let theta = l.1.atan2(l.0) + 0.004;
        let r = mouth_range_m(theta, l, span, 9.0);
        assert!((r - l.0.hypot(l.1)).abs() < 1e-4, "{r}");
        // parallel: the fallback
        assert_eq!(mouth_range_m(0.0, (1.0, 1.0), (1.0, 0.0), 7.0), 7.0);
    }

    use super::*;
    use crate::DisparitySearch;

    #[test]
    fn sliding_max_matches_the_plain_window_maximum() {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for n in [1usize, 2, 5, 9, 10, 17, 19, 64, 640] {
            for k in [0usize, 1, 2, 3, 4, 9, MAX_FRINGE_PX] {
                let codes: Vec<u16> = (0..n)
                    .map(|_| {
                        let r = next();
                        if r % 5 == 0 {
                            0
                        } else {
                            (r % 65535) as u16
                        }
                    })
                    .collect();
                let row: Vec<f32> = codes.iter().map(|&c| f32::from(c) * 0.1).collect();
                let (mut ping, mut pong) = (vec![0.0; n + 2 * k], vec![0.0; n + 2 * k]);
                let mut out = vec![0.0; n];
                sliding_max(&row, k, &mut ping, &mut pong, &mut out);
                let (mut ping, mut pong) = (vec![0u16; n + 2 * k], vec![0u16; n + 2 * k]);
                let mut out_codes = vec![0u16; n];
                sliding_max(&codes, k, &mut ping, &mut pong, &mut out_codes);
                for u in 0..n {
                    let lo = u.saturating_sub(k);
                    let hi = (u + k).min(n - 1);
                    let plain = row[lo..=hi].iter().copied().fold(0.0, f32::max);
                    let plain_code = codes[lo..=hi].iter().copied().max().unwrap_or(0);
                    assert!(
                        out[u] == plain && out_codes[u] == plain_code,
                        "n {n} k {k} u {u}: {} vs {plain}, {} vs {plain_code}",
                        out[u],
                        out_codes[u]
                    );
                }
            }
        }
    }

    #[test]
    fn the_fringe_step_in_codes_is_the_step_in_pixels() {
        for step_px in [0.0f32, 0.5, 1.0, 1.03, 2.0, 2.99, 7.5] {
            let step = u16::fringe_step(step_px);
            for max in [0u16, 1, 31, 32, 33, 100, 1000, 65534] {
                for code in 1..=1100u16 {
                    let by_px = f32::from(code) / 16.0 < f32::from(max) / 16.0 - step_px;
                    assert_eq!(
                        code.plus(step) < max,
                        by_px,
                        "step {step_px} px, code {code}, max {max}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_background_fringe_of_a_depth_edge_is_dropped_the_foreground_kept() {
        // a wall 2 m ahead, with a near box (disparity +10 px) over columns 60..100, and a
        // ramp of in-between disparities on the 6 columns left of the box
        let cfg = MappingConfig::default();
        let mut m = Mapper::new(cfg.clone(), W, H).unwrap();
        let fb = 493.0 * 0.12;
        let wall = fb / 2.0;
        let mut d = vec![wall; (W * H) as usize];
        for row in d.chunks_exact_mut(W as usize) {
            for (u, v) in row.iter_mut().enumerate() {
                if (60..100).contains(&u) {
                    *v = wall + 10.0;
                } else if (54..60).contains(&u) {
                    *v = wall + (u - 53) as f32 * 1.5;
                }
            }
        }
        let mut out = DistanceMap::default();
        let stats = m
            .process_into(DisparityView::f32(&d, W, H, geometry()), &mut out)
            .unwrap();
        // per row, the pixels more than 2 px below the largest within 4 px: the wall's
        // columns 51..=53 (the ramp's upper part within reach), the ramp's 54..=58 (its
        // top, 59, is within 2 px of the box) and the wall's 100..=103 right of the box
        assert_eq!(stats.fringe_px, 12 * H, "{stats:?}");
        // the box's own columns are all kept: fringe never drops a local maximum
        let mut off = cfg;
        off.fringe_px = 0;
        let mut m0 = Mapper::new(off, W, H).unwrap();
        let s0 = m0
            .process_into(DisparityView::f32(&d, W, H, geometry()), &mut out)
            .unwrap();
        assert_eq!(s0.fringe_px, 0);
        assert_eq!(s0.points, stats.points + stats.fringe_px);
    }

    const W: u32 = 160;
    const H: u32 = 120;

    fn geometry() -> StereoGeometry {
        StereoGeometry {
            fx_px: 123.25,
            fy_px: 123.25,
            cx_px: 80.0,
            cy_px: 60.0,
            baseline_m: 0.12,
            reserved: 0,
        }
    }

    /// f32 disparity of a flat floor and, optionally, a wall across at `wall_x_m`.
    fn synthetic(cfg: &MappingConfig, wall_x_m: Option<f64>) -> Vec<f32> {
        let g = geometry();
        let iso = cfg.base_from_camera();
        let mut out = vec![f32::INFINITY; (W * H) as usize];
        for v in 0..H {
            for u in 0..W {
                let a = (f64::from(u) - f64::from(g.cx_px)) / f64::from(g.fx_px);
                let b = (f64::from(v) - f64::from(g.cy_px)) / f64::from(g.fy_px);
                let ray = iso.rotation * Vector3::new(a, b, 1.0);
                let t = iso.translation.vector;
                let mut z = f64::INFINITY;
                if ray.z < 0.0 {
                    z = -t.z / ray.z;
                }
                if let Some(wx) = wall_x_m {
                    if ray.x > 0.0 {
                        z = z.min((wx - t.x) / ray.x);
                    }
                }
                if z.is_finite() {
                    out[(v * W + u) as usize] = (f64::from(g.fx_px * g.baseline_m) / z) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn a_mouth_along_a_wall_is_seen_as_a_sliver_a_mouth_across_the_view_whole() {
        let m = Mapper::new(MappingConfig::default(), W, H).unwrap();
        let point = |x_m: f32, y_m: f32| EdgePoint {
            x_m,
            y_m,
            depth_m: x_m,
            sigma_z_m: 0.01,
            cut: false,
        };
        // two stretches of a wall 0.6 m to the right, 0.35 m apart along it, 3.5 m ahead:
        // the camera sees about 6 cm of the mouth across its line of sight
        let along = m.seen_width_m(&point(3.7, -0.6), &point(3.35, -0.6));
        assert!(along < 0.1, "{along}");
        // a door across the view, 1 m wide: all of it
        let across = m.seen_width_m(&point(3.0, 0.5), &point(3.0, -0.5));
        assert!((across - 1.0).abs() < 0.01, "{across}");
    }

    #[test]
    fn rejects_bad_sizes_and_geometry() {
        let mut m = Mapper::new(MappingConfig::default(), W, H).unwrap();
        let mut out = DistanceMap::default();
        let d = vec![1.0f32; 10];
        let err = m.process_into(DisparityView::f32(&d, W, H, geometry()), &mut out);
        assert!(matches!(
            err,
            Err(MappingError::DisparityLength { found: 10, .. })
        ));
        let err = m.process_into(DisparityView::f32(&d, 5, 2, geometry()), &mut out);
        assert!(matches!(
            err,
            Err(MappingError::FrameSize {
                found_width_px: 5,
                ..
            })
        ));
        let d = vec![1.0f32; (W * H) as usize];
        let mut g = geometry();
        g.baseline_m = f32::NAN;
        let err = m.process_into(DisparityView::f32(&d, W, H, g), &mut out);
        assert!(matches!(
            err,
            Err(MappingError::Geometry {
                field: "baseline_m",
                ..
            })
        ));
        assert!(matches!(
            Mapper::new(MappingConfig::default(), 0, 10),
            Err(MappingError::ImageSize { width_px: 0, .. })
        ));
        let bad = MappingConfig {
            floor_band_m: -1.0,
            ..MappingConfig::default()
        };
        assert!(matches!(
            Mapper::new(bad, W, H),
            Err(MappingError::InvalidConfig { .. })
        ));
    }

    #[test]
    fn an_impossible_rig_is_refused_and_an_extreme_one_still_gives_a_valid_map() {
        // found by the million-case fuzz run: fx 4.7e7 px with a baseline of 8e-22 m made
        // a freespace whose width sigma (7.7e13 m) failed the message's check
        let mut m = Mapper::new(MappingConfig::default(), W, H).unwrap();
        let mut out = DistanceMap::default();
        let d = vec![1.0f32; (W * H) as usize];
        let mut g = geometry();
        g.fx_px = 47_155_796.0;
        g.baseline_m = 8.396_031e-22;
        let err = m
            .process_into(DisparityView::f32(&d, W, H, g), &mut out)
            .unwrap_err();
        assert!(matches!(err, MappingError::Geometry { field: "fx_px", .. }));
        assert!(err.to_string().contains("fx_px = 47155796"), "{err}");
        g.fx_px = geometry().fx_px;
        let err = m
            .process_into(DisparityView::f32(&d, W, H, g), &mut out)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("baseline_m") && err.contains("[0.001, 10]"),
            "{err}"
        );
        // the most extreme usable rig (1 px focal length, 1 mm baseline): sigmas beyond the
        // message's range are carried as its limit, and the map is valid
        let extreme = StereoGeometry {
            fx_px: 1.0,
            fy_px: 1.0,
            baseline_m: 1.0e-3,
            ..geometry()
        };
        let frame = synthetic(&MappingConfig::default(), Some(3.0));
        m.process_into(DisparityView::f32(&frame, W, H, extreme), &mut out)
            .unwrap();
        out.header = ipc_types::Header::new(1, 2_000, 1_000);
        out.validate().unwrap();
        assert_eq!(clamp_sigma(7.7e13), MAX_SIGMA_M);
        assert_eq!(clamp_sigma(f32::NAN), MAX_SIGMA_M);
        assert_eq!(clamp_sigma(0.25), 0.25);
    }

    #[test]
    fn invalid_zero_and_far_disparities_are_dropped() {
        let cfg = MappingConfig::default();
        let mut m = Mapper::new(cfg, W, H).unwrap();
        let mut out = DistanceMap::default();
        let mut q4 = vec![DISPARITY_INVALID; (W * H) as usize];
        // far enough apart for the fringe filter to leave them alone
        q4[0] = 0; // d = 0
        q4[10] = 1; // d = 1/16 px: Z = 237 m, beyond the range
        q4[20] = 16 * 20; // d = 20 px: Z = 0.74 m
        let stats = m
            .process_into(DisparityView::q4(&q4, W, H, geometry()), &mut out)
            .unwrap();
        assert_eq!(stats.points, 1);
        assert_eq!(stats.too_far_px, 1);
        assert_eq!(stats.invalid_px, W * H - 2);
        let p = m.points()[0];
        assert!((p.depth_m - 123.25 * 0.12 / 20.0).abs() < 1e-5);
        assert!(!stats.ground_plane_fitted);
    }

    #[test]
    fn flat_floor_and_wall_give_free_cells_and_a_straight_scan() {
        let cfg = MappingConfig::default();
        let d = synthetic(&cfg, Some(4.0));
        let mut m = Mapper::new(cfg, W, H).unwrap();
        let mut out = DistanceMap::default();
        let stats = m
            .process_into(DisparityView::f32(&d, W, H, geometry()), &mut out)
            .unwrap();
        assert!(stats.ground_plane_fitted, "{stats:?}");
        assert!(stats.ground_plane.offset_m.abs() < 1e-3);
        let at = |x: f32, y: f32| {
            let row = ((x - out.grid_origin_x_m) / out.grid_cell_m) as usize;
            let col = ((out.grid_origin_y_m - y) / out.grid_cell_m) as usize;
            out.grid[row * GRID_COLS + col]
        };
        assert_eq!(at(3.0, 0.0), cell::FREE);
        assert_eq!(at(4.01, 0.0), cell::OBSTACLE);
        assert_eq!(at(4.01, 0.5), cell::OBSTACLE);
        assert_eq!(at(1.0, 0.0), cell::OUT_OF_VIEW, "below the field of view");
        let ahead = ((0.0 - out.polar_start_rad) / out.polar_bin_rad) as usize;
        assert!((out.polar_range_m[ahead] - 4.0).abs() < 0.01);
        assert_eq!(stats.drop_off_points, 0);
        assert_eq!(out.freespace_count, 0, "a wall has no gap");
    }

    /// The ahead bin's index.
    fn ahead_bin(out: &DistanceMap) -> usize {
        ((0.0 - out.polar_start_rad) / out.polar_bin_rad) as usize
    }

    /// A frame with no disparity at all (a camera looking at nothing it can match): no
    /// freespace, nothing free, and the unknown begins at the chair (a zero free distance).
    #[test]
    fn a_frame_without_disparity_is_unknown_from_the_chair_with_no_freespace() {
        let mut m = Mapper::new(MappingConfig::default(), W, H).unwrap();
        let mut out = DistanceMap::default();
        let q4 = vec![DISPARITY_INVALID; (W * H) as usize];
        let search = DisparitySearch {
            min_disparity_px: 0,
            num_disparities: 16,
            block_px: 5,
        };
        let stats = m
            .process_into(
                DisparityView::q4(&q4, W, H, geometry()).with_search(search),
                &mut out,
            )
            .unwrap();
        assert_eq!(out.freespace_count, 0);
        assert!(out
            .grid
            .iter()
            .all(|&c| c == cell::UNKNOWN || c == cell::OUT_OF_VIEW));
        assert!(stats.cells_in_view > 0 && stats.cells_unknown == stats.cells_in_view);
        let ahead = ahead_bin(&out);
        assert!(out.polar_view_m[ahead].is_finite());
        assert_eq!(out.polar_floor_m[ahead], 0.0);
        assert_eq!(out.polar_unknown_m[ahead], 0.0);
        assert!(out.polar_range_m.iter().all(|r| r.is_infinite()));
        out.header = ipc_types::Header::new(1, 10, 5);
        assert!(out.validate().is_ok(), "{:?}", out.validate());
    }

    /// A wall without texture across the way 3 m ahead (its pixels have no disparity): the
    /// floor is seen up to its base, the unknown begins there, and the wide stretch of
    /// nothing between the corridor's sides is no freespace.
    #[test]
    fn a_plain_wall_is_where_the_unknown_begins() {
        let cfg = MappingConfig::default();
        let floor_only = synthetic(&cfg, None);
        let with_wall = synthetic(&cfg, Some(3.0));
        // the wall's pixels (nearer than the floor behind them) lose their disparity
        let plain: Vec<f32> = with_wall
            .iter()
            .zip(&floor_only)
            .map(|(&w, &f)| {
                if w > f || f.is_infinite() && w.is_finite() {
                    f32::INFINITY
                } else {
                    w
                }
            })
            .collect();
        let mut m = Mapper::new(cfg, W, H).unwrap();
        let mut out = DistanceMap::default();
        m.process_into(DisparityView::f32(&plain, W, H, geometry()), &mut out)
            .unwrap();
        let ahead = ahead_bin(&out);
        assert!(
            (out.polar_floor_m[ahead] - 3.0).abs() < 0.06,
            "{}",
            out.polar_floor_m[ahead]
        );
        assert!(
            (out.polar_unknown_m[ahead] - 3.0).abs() < 0.06,
            "{}",
            out.polar_unknown_m[ahead]
        );
        assert!(
            out.polar_range_m[ahead].is_infinite(),
            "nothing was seen on the wall"
        );
        assert_eq!(out.freespace_count, 0);
        // the textured wall: an obstacle, nothing unknown
        let mut out = DistanceMap::default();
        m.process_into(DisparityView::f32(&with_wall, W, H, geometry()), &mut out)
            .unwrap();
        assert!((out.polar_range_m[ahead] - 3.0).abs() < 0.02);
        assert!(out.polar_unknown_m[ahead].is_infinite());
    }

    #[test]
    fn pitched_chair_floor_is_fitted() {
        // the chair pitched 2 degrees nose-down relative to the configured mount
        let pitched = MappingConfig {
            camera_pitch_down_deg: 12.0,
            ..MappingConfig::default()
        };
        let d = synthetic(&pitched, None);
        let mut out = DistanceMap::default();
        let mut fit = Mapper::new(MappingConfig::default(), W, H).unwrap();
        let stats = fit
            .process_into(DisparityView::f32(&d, W, H, geometry()), &mut out)
            .unwrap();
        assert!(stats.ground_plane_fitted, "{stats:?}");
        assert!((stats.ground_plane.tilt_rad().to_degrees() - 2.0).abs() < 0.05);
        assert_eq!(
            stats.obstacle_points + stats.drop_off_points,
            0,
            "{stats:?}"
        );
        let mut nominal = Mapper::new(
            MappingConfig {
                ground_plane_fit: false,
                // a fixed band: the widening one would hide the tilt far away
                floor_band_sigmas: 0.0,
                ..MappingConfig::default()
            },
            W,
            H,
        )
        .unwrap();
        let stats = nominal
            .process_into(DisparityView::f32(&d, W, H, geometry()), &mut out)
            .unwrap();
        assert!(
            stats.obstacle_points + stats.drop_off_points > 0,
            "without the fit the far floor leaves the floor band: {stats:?}"
        );
    }

    /// xorshift64: reproducible noise without a dependency.
    struct Noise(u64);

    impl Noise {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }

        /// uniform in [lo, hi)
        fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * ((self.next() >> 40) as f32 / (1u64 << 24) as f32)
        }
    }

    #[test]
    fn floor_small_is_the_floor() {
        let mut noise = Noise(0x1234_5678_9abc_def1);
        let mut values: Vec<f32> = (0..200_000).map(|_| noise.uniform(0.0, 130.0)).collect();
        for k in 0..=130u16 {
            let x = f32::from(k);
            values.extend([x, x.next_down(), x.next_up()]);
        }
        values.extend([
            0.0,
            f32::MIN_POSITIVE,
            4_194_303.5,
            4_194_303.0_f32.next_down(),
        ]);
        for x in values
            .into_iter()
            .filter(|x| (0.0..4_194_304.0).contains(x))
        {
            assert_eq!(floor_small(x), x.floor() as u32, "x = {x}");
        }
    }

    #[test]
    fn cell_code_matches_a_plain_floor_and_cell_of() {
        let cfg = MappingConfig::default();
        let geo = GridGeom::new(&cfg, [0.3, 0.0, 1.0]);
        let mut noise = Noise(0x0dd_ba11);
        let mut points: Vec<(f32, f32)> = (0..200_000)
            .map(|_| (noise.uniform(-1.0, 7.0), noise.uniform(-3.0, 3.0)))
            .collect();
        // cell edges and the grid's borders, and a point that is not a number
        for k in 0..=GRID_ROWS {
            let x = geo.origin_x_m + k as f32 * geo.cell_m;
            points.extend([(x, 0.01), (x.next_down(), 0.01), (x.next_up(), -0.01)]);
        }
        for k in 0..=GRID_COLS {
            let y = geo.origin_y_m - k as f32 * geo.cell_m;
            points.extend([(1.0, y), (1.0, y.next_down()), (1.0, y.next_up())]);
        }
        points.extend([(f32::NAN, 0.0), (1.0, f32::NAN), (f32::INFINITY, 0.0)]);
        for (x, y) in points {
            let row = ((x - geo.origin_x_m) * geo.per_cell).floor();
            let col = ((geo.origin_y_m - y) * geo.per_cell).floor();
            let expected =
                (row >= 0.0 && col >= 0.0 && row < GRID_ROWS as f32 && col < GRID_COLS as f32)
                    .then(|| row as usize * GRID_COLS + col as usize);
            assert_eq!(geo.cell_of(x, y), expected, "({x}, {y})");
            assert_eq!(
                geo.cell_code(x, y),
                expected.map_or(NO_CELL, |i| i as u32),
                "({x}, {y})"
            );
        }
    }

    #[test]
    fn depth_table_is_f_b_over_the_decoded_disparity() {
        let mut table = DepthTable::new();
        let fb = 493.0f32 * 0.12;
        table.set(fb);
        assert!(table.depth_m(DISPARITY_INVALID).is_nan());
        assert!(table.depth_m(0).is_nan());
        for code in 1..DISPARITY_INVALID {
            let d = f32::from(code) / 16.0;
            assert_eq!(table.depth_m(code).to_bits(), (fb / d).to_bits(), "{code}");
        }
        // a new f B rebuilds it
        table.set(2.0 * fb);
        assert_eq!(table.depth_m(16).to_bits(), (2.0 * fb).to_bits());
    }

    /// Q4 codes of a floor with a wall, noisy and with holes.
    fn noisy_q4(cfg: &MappingConfig, seed: u64) -> Vec<u16> {
        let mut noise = Noise(seed);
        synthetic(cfg, Some(3.0))
            .iter()
            .map(|&d| {
                let r = noise.next() % 100;
                if !d.is_finite() || r < 5 {
                    DISPARITY_INVALID
                } else {
                    let jitter = noise.uniform(-3.0, 3.0);
                    ((d + jitter).max(0.0) * 16.0).round().min(65534.0) as u16
                }
            })
            .collect()
    }

    #[test]
    fn q4_and_f32_frames_give_identical_results() {
        for fit in [true, false] {
            let cfg = MappingConfig {
                ground_plane_fit: fit,
                ..MappingConfig::default()
            };
            let q4 = noisy_q4(&cfg, 7);
            let f: Vec<f32> = q4
                .iter()
                .map(|&c| {
                    if c == DISPARITY_INVALID {
                        f32::INFINITY
                    } else {
                        f32::from(c) / 16.0
                    }
                })
                .collect();
            let mut m = Mapper::new(cfg, W, H).unwrap();
            let (mut a, mut b) = (DistanceMap::default(), DistanceMap::default());
            let sa = m
                .process_into(DisparityView::q4(&q4, W, H, geometry()), &mut a)
                .unwrap();
            let pa = m.points().to_vec();
            let sb = m
                .process_into(DisparityView::f32(&f, W, H, geometry()), &mut b)
                .unwrap();
            assert_eq!(sa, sb);
            assert_eq!(a, b);
            assert_eq!(pa, m.points());
            assert!(sa.obstacle_points > 0 && sa.drop_off_points > 0, "{sa:?}");
        }
    }

    #[test]
    fn a_frame_after_another_maps_as_on_a_fresh_mapper() {
        // the grid's details are only cleared where the previous frame wrote
        let cfg = MappingConfig::default();
        let first = noisy_q4(&cfg, 11);
        let second = {
            let mut d = synthetic(&cfg, Some(2.0));
            for v in d.iter_mut().skip(W as usize * 70) {
                *v = f32::INFINITY;
            }
            d
        };
        let mut used = Mapper::new(cfg.clone(), W, H).unwrap();
        let mut fresh = Mapper::new(cfg, W, H).unwrap();
        let (mut a, mut b) = (DistanceMap::default(), DistanceMap::default());
        used.process_into(DisparityView::q4(&first, W, H, geometry()), &mut a)
            .unwrap();
        let sa = used
            .process_into(DisparityView::f32(&second, W, H, geometry()), &mut a)
            .unwrap();
        let sb = fresh
            .process_into(DisparityView::f32(&second, W, H, geometry()), &mut b)
            .unwrap();
        assert_eq!(sa, sb);
        assert_eq!(a, b);
        assert_eq!(used.points(), fresh.points());
        assert_eq!(used.cells.touched.len(), fresh.cells.touched.len());
    }

    #[test]
    fn keeping_the_points_or_not_maps_the_same() {
        let cfg = MappingConfig::default();
        let frame = noisy_q4(&cfg, 5);
        let mut kept = Mapper::new(cfg.clone(), W, H).unwrap();
        let mut dropped = Mapper::new(cfg, W, H).unwrap();
        dropped.set_keep_points(false);
        let (mut a, mut b) = (DistanceMap::default(), DistanceMap::default());
        let sa = kept
            .process_into(DisparityView::q4(&frame, W, H, geometry()), &mut a)
            .unwrap();
        let sb = dropped
            .process_into(DisparityView::q4(&frame, W, H, geometry()), &mut b)
            .unwrap();
        assert_eq!(sa, sb);
        assert_eq!(a, b);
        assert!(sa.points > 0);
        assert_eq!(kept.points().len(), sa.points as usize);
        assert!(dropped.points().is_empty());
        // turned off after a frame, the old frame's points are gone too
        kept.set_keep_points(false);
        assert!(kept.points().is_empty());
    }
}
