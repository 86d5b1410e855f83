//! What the camera saw of the floor (`algorithms.md` section 3, "unknown is its own state").
//!
//! A surface without texture gives no disparity, so no points: without a record of what was
//! *seen*, a plain wall looks exactly like empty space. This module keeps that record.
//!
//! - [`ViewTable`]: for every grid cell, whether the camera can see the floor there at all,
//!   from the geometry alone (worked out once per geometry and disparity search): the
//!   cell's floor point must project into the image, inside the matcher's border (half its
//!   mask), with a disparity the matcher searches (nearer than `f B / d_max` it cannot
//!   resolve, nor where the search near the left border is cut to `u - M / 2`), and no
//!   farther than the mapping trusts (`max_range_m`). A cell outside the view is
//!   [`ipc_types::cell::OUT_OF_VIEW`] unless something was seen in it; a cell in view with
//!   nothing seen is [`ipc_types::cell::UNKNOWN`].
//! - [`trace_bins`]: per polar bin, the seen floor along the bin's centre ray from the base
//!   origin through the grid: where the view of the floor begins (`polar_view_m`), how far
//!   floor was seen from there (`polar_floor_m`) and where the unknown begins
//!   (`polar_unknown_m`). The walk skips the blind zone before the view (nothing there can
//!   be seen in this frame), stops at the first obstacle or drop-off cell (the obstacle
//!   ends the seen floor, nothing is unknown), and stops where the view ends (beyond the
//!   grid, the sides of the image or the trusted range: that is out of view, not unknown).
//!   A stretch of cells in view without floor between two of seen floor counts as seen when
//!   nothing taller than `floor_hide_height_m` could stand in it unseen: an object standing
//!   in it would hide the floor seen beyond it, up to the height at which the ray to that
//!   floor crosses the stretch's near end (`h_cam (d2 - d1) / d2`, with `d` the horizontal
//!   distances from the camera). A longer stretch ends the seen floor: the unknown begins
//!   there. When the floor where the view begins is itself not seen, something unseen may
//!   stand anywhere between the chair and there: the unknown begins at 0. Where the view of a
//!   bin begins at the side of the image rather than below it, nothing between the chair and
//!   there is in the camera's line of sight to that floor, and the unknown begins where the
//!   view does.
//!
//! Nothing here allocates per frame.

use ipc_types::{cell, StereoGeometry, GRID_COLS, GRID_ROWS, POLAR_BINS};

/// The camera can see the cell's floor.
pub(crate) const VIEW_IN: u8 = 0;
/// Below the image, or nearer than the matcher resolves: the blind zone in front.
pub(crate) const VIEW_NEAR: u8 = 1;
/// Beside the image, or beyond the matcher's search near its left border.
pub(crate) const VIEW_SIDE: u8 = 2;
/// Farther than the mapping trusts (or above the image).
pub(crate) const VIEW_FAR: u8 = 3;

/// The disparity range a matcher searched and its mask: what it can measure at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DisparitySearch {
    /// smallest disparity searched, pixels
    pub min_disparity_px: u32,
    /// number of disparities searched
    pub num_disparities: u32,
    /// the mask side M, pixels (0 when unknown: no border)
    pub block_px: u32,
}

impl DisparitySearch {
    /// What the matcher that made a `stereo/disparity` frame searched.
    pub fn from_header(h: &ipc_types::DisparityFrameHeader) -> Self {
        Self {
            min_disparity_px: h.min_disparity_px,
            num_disparities: h.num_disparities,
            block_px: h.block_px,
        }
    }
}

/// Where the camera sits: `base_from_camera` as rotation columns (the camera's x, y, z axes
/// in `base`) and translation, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CameraPose {
    pub(crate) axes: [[f32; 3]; 3],
    pub(crate) translation_m: [f32; 3],
}

impl CameraPose {
    /// `point_in_base` in the camera's optical frame.
    pub(crate) fn in_camera(&self, p: [f32; 3]) -> [f32; 3] {
        let t = self.translation_m;
        let r = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
        self.axes.map(|a| a[0] * r[0] + a[1] * r[1] + a[2] * r[2])
    }

    /// Horizontal distance of `(x_m, y_m)` in `base` from the point under the camera.
    pub(crate) fn ground_distance_m(&self, x_m: f32, y_m: f32) -> f32 {
        let t = self.translation_m;
        (x_m - t[0]).hypot(y_m - t[1])
    }
}

/// What the table was worked out for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ViewKey {
    geometry: StereoGeometry,
    search: Option<DisparitySearch>,
}

/// The view code ([`VIEW_IN`], ...) of every grid cell, for one geometry and search.
#[derive(Debug)]
pub(crate) struct ViewTable {
    key: Option<ViewKey>,
    cells: Vec<u8>,
}

/// The grid's placement, as the table needs it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GridPlacement {
    pub(crate) origin_x_m: f32,
    pub(crate) origin_y_m: f32,
    pub(crate) cell_m: f32,
}

impl GridPlacement {
    /// The cell holding `(x_m, y_m)`, if any.
    pub(crate) fn cell_of(&self, x_m: f32, y_m: f32) -> Option<usize> {
        let row = ((x_m - self.origin_x_m) / self.cell_m).floor();
        let col = ((self.origin_y_m - y_m) / self.cell_m).floor();
        let inside = row >= 0.0 && col >= 0.0 && row < GRID_ROWS as f32 && col < GRID_COLS as f32;
        inside.then(|| row as usize * GRID_COLS + col as usize)
    }

    fn centre_of(&self, idx: usize) -> (f32, f32) {
        let (row, col) = ((idx / GRID_COLS) as f32, (idx % GRID_COLS) as f32);
        (
            self.origin_x_m + (row + 0.5) * self.cell_m,
            self.origin_y_m - (col + 0.5) * self.cell_m,
        )
    }
}

impl ViewTable {
    pub(crate) fn new() -> Self {
        Self {
            key: None,
            cells: vec![VIEW_FAR; GRID_ROWS * GRID_COLS],
        }
    }

    /// The view code of cell `idx` ([`VIEW_FAR`] outside the grid).
    pub(crate) fn code(&self, idx: usize) -> u8 {
        self.cells.get(idx).copied().unwrap_or(VIEW_FAR)
    }

    /// Works the table out again if the geometry or the search changed.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn update(
        &mut self,
        geometry: StereoGeometry,
        search: Option<DisparitySearch>,
        camera: &CameraPose,
        grid: &GridPlacement,
        image_px: (u32, u32),
        max_range_m: f32,
    ) {
        let key = ViewKey { geometry, search };
        if self.key == Some(key) {
            return;
        }
        for (idx, code) in self.cells.iter_mut().enumerate() {
            let (x, y) = grid.centre_of(idx);
            *code = view_of_floor_point(x, y, &key, camera, image_px, max_range_m);
        }
        self.key = Some(key);
    }
}

/// Whether the camera sees the floor point `(x_m, y_m, 0)` of `base`.
fn view_of_floor_point(
    x_m: f32,
    y_m: f32,
    key: &ViewKey,
    camera: &CameraPose,
    (width_px, height_px): (u32, u32),
    max_range_m: f32,
) -> u8 {
    let g = &key.geometry;
    let [cx, cy, cz] = camera.in_camera([x_m, y_m, 0.0]);
    if cz <= 1.0e-3 {
        // behind the camera (under it: the floor point is below its view)
        return VIEW_NEAR;
    }
    let u = g.fx_px * cx / cz + g.cx_px;
    let v = g.fy_px * cy / cz + g.cy_px;
    let (border, d_lo, d_hi) = match key.search {
        Some(s) => (
            (s.block_px / 2) as f32,
            s.min_disparity_px as f32,
            (s.min_disparity_px + s.num_disparities.max(1) - 1) as f32,
        ),
        None => (0.0, 0.0, f32::INFINITY),
    };
    let (w, h) = (width_px as f32, height_px as f32);
    if v > h - 1.0 - border {
        return VIEW_NEAR;
    }
    if v < border || cz > max_range_m {
        return VIEW_FAR;
    }
    if u < border || u > w - 1.0 - border {
        return VIEW_SIDE;
    }
    let d = g.fx_px * g.baseline_m / cz;
    if d > d_hi {
        return VIEW_NEAR;
    }
    if d < d_lo {
        return VIEW_FAR;
    }
    // near the left border the search is cut to what lies inside the right image
    if key.search.is_some() && d > u - border {
        return VIEW_SIDE;
    }
    VIEW_IN
}

/// The grid code of a cell with no evidence in it: unknown where the camera could have
/// seen its floor, out of view elsewhere.
pub(crate) fn empty_cell_code(view: u8) -> u8 {
    if view == VIEW_IN {
        cell::UNKNOWN
    } else {
        cell::OUT_OF_VIEW
    }
}

/// Cells of seen floor in a row that end a stretch without floor (see [`walk_bin`]).
const RESUME_CELLS: u32 = 2;

/// What one frame's floor walk needs besides the grid.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WalkParams {
    pub(crate) polar_start_rad: f32,
    pub(crate) polar_bin_rad: f32,
    /// step along the bin, metres (half a cell)
    pub(crate) step_m: f32,
    /// the walk ends this far from the base at the latest, metres
    pub(crate) max_range_m: f32,
    /// [`super`]'s `floor_hide_height_m`
    pub(crate) hide_height_m: f32,
}

/// How one bin's walk ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) enum WalkEnd {
    /// at an obstacle standing on the floor, or a drop-off
    Obstacle,
    /// where the view ends (out of the grid, beyond the trusted range)
    #[default]
    ViewEnd,
    /// in the unknown
    Unknown,
}

/// One bin's walk, as [`trace_bins`] writes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BinWalk {
    pub(crate) view_m: f32,
    pub(crate) floor_m: f32,
    pub(crate) unknown_m: f32,
    pub(crate) end: WalkEnd,
    /// where an obstacle ended the walk (the walk's range at its cell), metres; infinite
    /// when the walk ended otherwise
    pub(crate) end_m: f32,
}

/// The walks of every bin.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Walks {
    pub(crate) view_m: [f32; POLAR_BINS],
    pub(crate) floor_m: [f32; POLAR_BINS],
    pub(crate) unknown_m: [f32; POLAR_BINS],
    pub(crate) end: [WalkEnd; POLAR_BINS],
    pub(crate) end_m: [f32; POLAR_BINS],
}

impl Default for Walks {
    fn default() -> Self {
        Self {
            view_m: [f32::INFINITY; POLAR_BINS],
            floor_m: [0.0; POLAR_BINS],
            unknown_m: [f32::INFINITY; POLAR_BINS],
            end: [WalkEnd::ViewEnd; POLAR_BINS],
            end_m: [f32::INFINITY; POLAR_BINS],
        }
    }
}

/// What the walk asks of a cell.
pub(crate) trait CellEvidence {
    /// An obstacle standing on the floor, or a drop-off: the seen floor ends there.
    fn blocks(&self, idx: usize) -> bool;
    /// Floor was seen in the cell (under an overhead or a hanging obstacle, too).
    fn floor_seen(&self, idx: usize) -> bool;
}

/// Walks every polar bin (see the module documentation) into `out`, from what `cells` says
/// of each grid cell.
pub(crate) fn trace_bins(
    cells: &impl CellEvidence,
    view: &ViewTable,
    placement: &GridPlacement,
    camera: &CameraPose,
    p: &WalkParams,
    out: &mut Walks,
) {
    for b in 0..POLAR_BINS {
        let theta = p.polar_start_rad + (b as f32 + 0.5) * p.polar_bin_rad;
        let w = walk_bin(theta, cells, view, placement, camera, p);
        out.view_m[b] = w.view_m;
        out.floor_m[b] = w.floor_m;
        out.unknown_m[b] = w.unknown_m;
        out.end[b] = w.end;
        out.end_m[b] = w.end_m;
    }
}

/// One bin's walk along the ray at `theta_rad` from the base origin.
fn walk_bin(
    theta_rad: f32,
    cells: &impl CellEvidence,
    view: &ViewTable,
    placement: &GridPlacement,
    camera: &CameraPose,
    p: &WalkParams,
) -> BinWalk {
    let (dy, dx) = theta_rad.sin_cos();
    let h_cam = camera.translation_m[2].max(1.0e-3);
    // hidden height h_cam (d2 - d1) / d2 <= hide: a stretch from d1 can be bridged while
    // d2 <= d1 / (1 - hide / h_cam)
    let bridge = 1.0 - (p.hide_height_m / h_cam).min(0.999);
    let mut out = BinWalk {
        view_m: f32::INFINITY,
        floor_m: 0.0,
        unknown_m: f32::INFINITY,
        end: WalkEnd::ViewEnd,
        end_m: f32::INFINITY,
    };
    let mut prev_view = VIEW_NEAR;
    let mut near_start = false;
    // the range up to which floor is seen (the far edge of the last floor sample), and its
    // distance from the camera
    let mut seen: Option<(f32, f32)> = None;
    // in a stretch without floor, and the floor cells seen in a row since it
    let (mut in_gap, mut resumed) = (false, 0u32);
    let mut last_idx = usize::MAX;
    let mut r = 0.5 * p.step_m;
    while r <= p.max_range_m {
        let (x, y) = (r * dx, r * dy);
        let Some(idx) = placement.cell_of(x, y) else {
            break;
        };
        if idx == last_idx {
            r += p.step_m;
            continue;
        }
        last_idx = idx;
        if cells.blocks(idx) {
            // an obstacle ends the seen floor; nothing beyond it is this bin's unknown
            out.end = WalkEnd::Obstacle;
            out.end_m = r;
            return out;
        }
        let v = view.code(idx);
        if out.view_m.is_infinite() {
            if v != VIEW_IN {
                prev_view = v;
                r += p.step_m;
                continue;
            }
            out.view_m = r;
            near_start = prev_view == VIEW_NEAR;
        } else if v == VIEW_FAR {
            // the view ends: beyond is out of view, not unknown
            break;
        } else if v != VIEW_IN {
            // the cells along the edge of the view (beside the image, at the matcher's
            // reach) are out of view on one side of their centre, in on the other: neither
            // floor nor unknown
            r += p.step_m;
            continue;
        }
        let d = camera.ground_distance_m(x, y);
        let floor = cells.floor_seen(idx);
        // after a stretch without floor, floor counts again only once it is seen in
        // RESUME_CELLS cells in a row: a stray floor point or two behind a plain wall (a
        // chance match of its noise) must not carry the seen floor through the wall
        if floor && in_gap {
            resumed += 1;
        }
        if floor && (!in_gap || resumed >= RESUME_CELLS) {
            // up to where the walk entered the cell: its last floor cell may hold the base
            // of a plain surface (its lowest points are in the floor band), whose face can
            // be anywhere in the cell
            seen = Some(((r - 0.5 * p.step_m).max(0.0), d));
            in_gap = false;
            resumed = 0;
        } else {
            if !floor {
                in_gap = true;
                resumed = 0;
            }
            // a stretch without floor: still bridgeable while floor seen at d would be
            // hidden by nothing taller than the limit
            let (from_r, from_d) = match seen {
                Some(s) => s,
                None => (
                    out.view_m,
                    camera.ground_distance_m(out.view_m * dx, out.view_m * dy),
                ),
            };
            if d * bridge > from_d {
                out.floor_m = seen.map_or(0.0, |s| s.0);
                out.unknown_m = match seen {
                    Some(_) => from_r,
                    None if near_start
                        && !occluded_by_obstacle(
                            out.view_m, dx, dy, cells, placement, camera, p,
                        ) =>
                    {
                        0.0
                    }
                    None => out.view_m,
                };
                out.end = WalkEnd::Unknown;
                return out;
            }
        }
        out.floor_m = seen.map_or(0.0, |s| s.0);
        r += p.step_m;
    }
    out.floor_m = seen.map_or(0.0, |s| s.0);
    out
}

/// Whether a seen obstacle stands between the camera and the floor point `r_m` along the
/// bin with direction `(dx, dy)`: on the floor projection of that line of sight, from the
/// point under the camera. Such an obstacle explains why that floor was not seen: what lies
/// behind it (its shadow) is unknown, but nothing unseen need stand nearer.
fn occluded_by_obstacle(
    r_m: f32,
    dx: f32,
    dy: f32,
    cells: &impl CellEvidence,
    placement: &GridPlacement,
    camera: &CameraPose,
    p: &WalkParams,
) -> bool {
    let [cx, cy, _] = camera.translation_m;
    let (ex, ey) = (r_m * dx, r_m * dy);
    let len = (ex - cx).hypot(ey - cy);
    let steps = (len / p.step_m).ceil().max(1.0) as usize;
    (0..steps).any(|k| {
        let a = (k as f32 + 0.5) / steps as f32;
        placement
            .cell_of(cx + a * (ex - cx), cy + a * (ey - cy))
            .is_some_and(|idx| cells.blocks(idx))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> CameraPose {
        // 1 m high, 0.3 m ahead, pitched 10 deg down (the default mount)
        let (s, c) = 10f32.to_radians().sin_cos();
        CameraPose {
            axes: [[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]],
            translation_m: [0.3, 0.0, 1.0],
        }
    }

    fn geometry() -> StereoGeometry {
        StereoGeometry {
            fx_px: 493.0,
            fy_px: 493.0,
            cx_px: 320.0,
            cy_px: 240.0,
            baseline_m: 0.12,
            reserved: 0,
        }
    }

    fn placement() -> GridPlacement {
        GridPlacement {
            origin_x_m: 0.0,
            origin_y_m: 2.0,
            cell_m: 0.05,
        }
    }

    fn table(search: Option<DisparitySearch>) -> ViewTable {
        let mut t = ViewTable::new();
        t.update(geometry(), search, &camera(), &placement(), (640, 480), 8.0);
        t
    }

    fn search() -> Option<DisparitySearch> {
        Some(DisparitySearch {
            min_disparity_px: 0,
            num_disparities: 64,
            block_px: 9,
        })
    }

    fn params() -> WalkParams {
        WalkParams {
            polar_start_rad: -(POLAR_BINS as f32) * 0.5 * 0.5f32.to_radians(),
            polar_bin_rad: 0.5f32.to_radians(),
            step_m: 0.025,
            max_range_m: 8.0,
            hide_height_m: 0.1,
        }
    }

    fn code_at(t: &ViewTable, x: f32, y: f32) -> u8 {
        t.code(placement().cell_of(x, y).unwrap())
    }

    #[test]
    fn the_view_of_the_floor_begins_below_the_image_and_ends_at_its_sides() {
        let t = table(search());
        // the bottom row of a 1 m high camera pitched 10 deg down with a 26 deg half view
        // sees the floor about 1.37 m ahead of the camera (1.67 m ahead of the base)
        assert_eq!(code_at(&t, 1.5, 0.0), VIEW_NEAR);
        assert_eq!(code_at(&t, 1.8, 0.0), VIEW_IN);
        assert_eq!(code_at(&t, 5.5, 0.0), VIEW_IN);
        // 33 deg half view from the camera: at x = 2 m it reaches |y| = 1.1 m
        assert_eq!(code_at(&t, 2.0, 1.5), VIEW_SIDE);
        assert_eq!(code_at(&t, 2.0, -1.5), VIEW_SIDE);
        // the matcher's left-border limit: near floor at the left edge of the image (the
        // scene's left) cannot be matched, the same floor farther out can
        assert_eq!(code_at(&t, 2.0, 1.12), VIEW_SIDE);
        let no_search = table(None);
        assert_eq!(code_at(&no_search, 2.0, 1.12), VIEW_IN);
        // farther than trusted
        let mut near = ViewTable::new();
        near.update(
            geometry(),
            search(),
            &camera(),
            &placement(),
            (640, 480),
            3.0,
        );
        assert_eq!(code_at(&near, 4.0, 0.0), VIEW_FAR);
    }

    /// A grid with floor seen from x = `from` to `to` across the whole width, obstacle
    /// cells where `obstacle` says.
    fn floor_grid(from: f32, to: f32, obstacle: impl Fn(f32, f32) -> bool) -> (Vec<u8>, Vec<bool>) {
        let n = GRID_ROWS * GRID_COLS;
        let (mut codes, mut floor) = (vec![cell::UNKNOWN; n], vec![false; n]);
        for idx in 0..n {
            let (x, y) = placement().centre_of(idx);
            if obstacle(x, y) {
                codes[idx] = cell::OBSTACLE;
            } else if x >= from && x < to {
                codes[idx] = cell::FREE;
                floor[idx] = true;
            }
        }
        (codes, floor)
    }

    struct Cells<'a> {
        codes: &'a [u8],
        floor: &'a [bool],
    }

    impl CellEvidence for Cells<'_> {
        fn blocks(&self, idx: usize) -> bool {
            self.codes[idx] == cell::OBSTACLE
        }
        fn floor_seen(&self, idx: usize) -> bool {
            self.floor[idx]
        }
    }

    fn walk(codes: &[u8], floor: &[bool], theta: f32) -> BinWalk {
        walk_bin(
            theta,
            &Cells { codes, floor },
            &table(search()),
            &placement(),
            &camera(),
            &params(),
        )
    }

    #[test]
    fn floor_seen_up_to_a_plain_wall_ends_in_the_unknown() {
        // floor up to x = 3 m, nothing beyond (a wall without texture)
        let (codes, floor) = floor_grid(0.0, 3.0, |_, _| false);
        let w = walk(&codes, &floor, 0.0);
        assert!((w.view_m - 1.69).abs() < 0.05, "{w:?}");
        // the last floor cell (2.95 .. 3.00 m) may hold the wall's base: the seen floor
        // ends where the walk enters it
        assert!((w.floor_m - 2.95).abs() < 0.02, "{w:?}");
        assert!((w.unknown_m - 2.95).abs() < 0.02, "{w:?}");
    }

    #[test]
    fn an_obstacle_ends_the_floor_and_nothing_is_unknown() {
        let (codes, floor) = floor_grid(0.0, 3.0, |x, _| (3.0..3.1).contains(&x));
        let w = walk(&codes, &floor, 0.0);
        assert!((w.floor_m - 2.95).abs() < 0.02, "{w:?}");
        assert_eq!(w.unknown_m, f32::INFINITY, "{w:?}");
        assert_eq!(w.end, WalkEnd::Obstacle);
        assert!((w.end_m - 3.0).abs() < 0.05, "{w:?}");
        // an obstacle in the blind zone (seen by its upper part) ends the walk too, where
        // it stands, before the view of the floor begins
        let (codes, floor) = floor_grid(0.0, 3.0, |x, _| (1.2..1.3).contains(&x));
        let w = walk(&codes, &floor, 0.0);
        assert_eq!((w.floor_m, w.unknown_m), (0.0, f32::INFINITY), "{w:?}");
        assert_eq!(
            (w.end, w.view_m),
            (WalkEnd::Obstacle, f32::INFINITY),
            "{w:?}"
        );
        assert!((w.end_m - 1.2).abs() < 0.05, "{w:?}");
    }

    #[test]
    fn unseen_floor_where_the_view_begins_is_unknown_from_the_chair() {
        let (codes, floor) = floor_grid(2.5, 6.0, |_, _| false);
        let w = walk(&codes, &floor, 0.0);
        assert_eq!(w.unknown_m, 0.0, "{w:?}");
        assert_eq!(w.floor_m, 0.0, "{w:?}");
        // nothing seen at all: the same
        let (codes, floor) = floor_grid(9.0, 9.0, |_, _| false);
        assert_eq!(walk(&codes, &floor, 0.0).unknown_m, 0.0);
    }

    /// The floor where a bin's view begins hidden behind a seen obstacle beside the bin (the
    /// camera, 0.3 m ahead of the base, looks past it): unknown from there, not from the
    /// chair.
    #[test]
    fn a_shadow_of_a_seen_obstacle_is_unknown_from_where_the_view_begins() {
        // the bin 0.3 rad left; the obstacle, a post at x 0.55..0.65 m, y 0.10..0.15 m, is
        // right of the bin's ray but on the line of sight from the camera to the bin's
        // first floor
        let post = |x: f32, y: f32| (0.55..0.65).contains(&x) && (0.10..0.15).contains(&y);
        let theta = 0.3f32;
        let (codes, floor) = floor_grid(2.5, 6.0, post);
        let w = walk(&codes, &floor, theta);
        assert!(w.view_m.is_finite() && w.unknown_m == w.view_m, "{w:?}");
        // without the post the same unseen floor is unknown from the chair
        let (codes, floor) = floor_grid(2.5, 6.0, |_, _| false);
        assert_eq!(walk(&codes, &floor, theta).unknown_m, 0.0);
    }

    #[test]
    fn a_short_hole_in_the_floor_is_bridged_a_long_one_is_not() {
        // a 10 cm hole at 3 m: an object hiding in it would be at most 1 * 0.1 / 2.8 =
        // 3.6 cm tall
        let (mut codes, mut floor) = floor_grid(0.0, 6.0, |_, _| false);
        let hole = |codes: &mut Vec<u8>, floor: &mut Vec<bool>, from: f32, to: f32| {
            for idx in 0..codes.len() {
                let (x, _) = placement().centre_of(idx);
                if x >= from && x < to {
                    codes[idx] = cell::UNKNOWN;
                    floor[idx] = false;
                }
            }
        };
        hole(&mut codes, &mut floor, 3.0, 3.1);
        let w = walk(&codes, &floor, 0.0);
        assert_eq!(w.unknown_m, f32::INFINITY, "{w:?}");
        assert!(w.floor_m > 5.9, "{w:?}");
        // a 60 cm hole at 3 m could hide a 20 cm box
        hole(&mut codes, &mut floor, 3.0, 3.6);
        let w = walk(&codes, &floor, 0.0);
        assert!((w.unknown_m - 2.95).abs() < 0.02, "{w:?}");
    }

    #[test]
    fn floor_seen_to_the_end_of_the_view_is_not_unknown() {
        let (codes, floor) = floor_grid(0.0, 10.0, |_, _| false);
        let w = walk(&codes, &floor, 0.0);
        assert_eq!(w.unknown_m, f32::INFINITY, "{w:?}");
        assert!(w.floor_m > 5.9, "{w:?}");
        // far to the side no floor is ever in view: no statement at all
        let w = walk(&codes, &floor, 60f32.to_radians());
        assert_eq!(w.view_m, f32::INFINITY, "{w:?}");
        assert_eq!((w.floor_m, w.unknown_m), (0.0, f32::INFINITY), "{w:?}");
    }

    #[test]
    fn a_bin_whose_view_begins_at_the_side_is_unknown_from_there() {
        // 29 deg left: the bin enters the view beside the image, about 2.3 m out
        let (codes, floor) = floor_grid(9.0, 9.0, |_, _| false);
        let w = walk(&codes, &floor, 29f32.to_radians());
        assert!(w.view_m.is_finite() && w.view_m > 2.0, "{w:?}");
        assert_eq!(w.unknown_m, w.view_m, "{w:?}");
    }
}
