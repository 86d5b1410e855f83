//! Pictures of one frame's mapping, after the thesis's figures 3.24-3.26: the 3D point map
//! seen from the front and from the side, the 2D distance map with its freespaces, and a
//! contact sheet that puts them (with the camera image and the disparity colour map, drawn
//! elsewhere) side by side.
//!
//! Pictures are made on request, not per frame: each function allocates the image it
//! returns. Every metric picture has a fixed scale ([`PictureStyle::pixels_per_metre`]) and
//! an extent per axis ([`AxisRange`]); whatever lies outside is clipped, and NaN or
//! infinite coordinates are skipped, never a panic.
//!
//! Views (frames as in the crate docs, REP 103 `base`):
//! - [`front_view`]: looking along +x; y horizontal (left on the left), z up; nearer points
//!   (smaller x) hide farther ones.
//! - [`side_view`]: seen from the right side (looking along +y); x forward to the right,
//!   z up; only the points of a lateral slab (the chair's corridor by default), nearer
//!   points (smaller y) hide farther ones.
//! - [`distance_map_view`]: top down; x forward up, y left on the left; the grid cells by
//!   code, the polar scan, range rings, the chair footprint and the freespaces.
//!
//! Labels use the crate's own 5x7 bitmap font ([`font`]).

pub mod font;

mod draw;

use ipc_types::{cell, DistanceMap, Freespace, GRID_COLS, GRID_ROWS, MAX_FREESPACES};

use crate::{ClassifiedPoint, MappingConfig, PointClass};
use draw::{Pen, Rect};
pub use image::{Rgb, RgbImage};

/// Largest side of any picture, pixels.
pub const MAX_PICTURE_SIDE_PX: u32 = 8192;

/// Largest font scale accepted.
pub const MAX_FONT_SCALE: u32 = 16;

/// Largest point size accepted, pixels.
pub const MAX_POINT_SIZE_PX: u32 = 64;

/// Smallest spacing of grid lines, ticks or range rings, pixels.
pub const MIN_STEP_PX: f32 = 4.0;

/// Errors of the picture functions. Every variant carries the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PictureError {
    /// A scale, size or length is NaN, infinite, zero or negative.
    #[error("{field} = {value} must be a finite number > 0")]
    NotPositive {
        /// the argument's field
        field: &'static str,
        /// the value
        value: f32,
    },
    /// An axis range is not finite or empty.
    #[error("{field} = {min_m}..{max_m} m must be finite with min < max")]
    Range {
        /// the argument's field
        field: &'static str,
        /// lower end, metres
        min_m: f32,
        /// upper end, metres
        max_m: f32,
    },
    /// An integer setting is outside its bounds.
    #[error("{field} = {value} must be within {min}..={max}")]
    OutOfBounds {
        /// the argument's field
        field: &'static str,
        /// the value
        value: u32,
        /// smallest accepted
        min: u32,
        /// largest accepted
        max: u32,
    },
    /// Grid lines, ticks or rings would be closer than [`MIN_STEP_PX`].
    #[error("{field} = {step_m} m is {step_px} px at this scale, under {MIN_STEP_PX} px")]
    StepTooSmall {
        /// the argument's field
        field: &'static str,
        /// the step, metres
        step_m: f32,
        /// the step at the picture's scale, pixels
        step_px: f32,
    },
    /// The picture would be empty or larger than [`MAX_PICTURE_SIDE_PX`] on a side.
    #[error("{what} would be {width_px}x{height_px} px; each side must be within 1..={MAX_PICTURE_SIDE_PX}")]
    ImageSize {
        /// which picture
        what: &'static str,
        /// width it would have, pixels
        width_px: u64,
        /// height it would have, pixels
        height_px: u64,
    },
    /// A field of the distance map makes it impossible to place its grid.
    #[error("distance map {field} = {value} is not usable")]
    Map {
        /// the map's field
        field: &'static str,
        /// the value
        value: f32,
    },
    /// A contact sheet was asked for without panels.
    #[error("a contact sheet needs at least one panel")]
    NoPanels,
    /// A contact sheet panel has no pixels.
    #[error("panel {index} ({title:?}) is {width_px}x{height_px} px")]
    EmptyPanel {
        /// position in the list
        index: usize,
        /// its title
        title: String,
        /// width, pixels
        width_px: u32,
        /// height, pixels
        height_px: u32,
    },
}

/// The colours of the pictures.
pub mod palette {
    use image::Rgb;

    /// paper, outside the plots and under the labels
    pub const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);
    /// text, tick labels and the plot frame
    pub const INK: Rgb<u8> = Rgb([0, 0, 0]);
    /// the metric grid of the point views
    pub const GRID_LINE: Rgb<u8> = Rgb([222, 222, 222]);
    /// range rings of the distance map
    pub const RING: Rgb<u8> = Rgb([95, 95, 95]);
    /// floor points
    pub const FLOOR: Rgb<u8> = Rgb([105, 170, 105]);
    /// obstacle points and cells (floor band to the chair height)
    pub const OBSTACLE: Rgb<u8> = Rgb([215, 40, 40]);
    /// overhead points and cells (above the chair height)
    pub const OVERHEAD: Rgb<u8> = Rgb([50, 100, 230]);
    /// drop-off points and cells (below the floor band, missing floor)
    pub const DROP_OFF: Rgb<u8> = Rgb([240, 150, 0]);
    /// cells in view nothing was seen in
    pub const UNKNOWN: Rgb<u8> = Rgb([176, 176, 176]);
    /// cells whose floor the camera cannot see from where it is
    pub const OUT_OF_VIEW: Rgb<u8> = Rgb([236, 236, 236]);
    /// where the seen floor ends in the unknown (the polar scan's `polar_unknown_m`)
    pub const UNKNOWN_EDGE: Rgb<u8> = Rgb([150, 0, 150]);
    /// cells with floor and no obstacle
    pub const FREE: Rgb<u8> = Rgb([222, 242, 212]);
    /// cells with a code outside `ipc_types::cell`
    pub const INVALID_CELL: Rgb<u8> = Rgb([255, 0, 255]);
    /// the polar range scan
    pub const SCAN: Rgb<u8> = Rgb([0, 0, 0]);
    /// the chair's outline and footprint
    pub const CHAIR: Rgb<u8> = Rgb([0, 0, 150]);
    /// the chair-height line h
    pub const CHAIR_HEIGHT: Rgb<u8> = Rgb([160, 0, 160]);
    /// the floor line
    pub const FLOOR_LINE: Rgb<u8> = Rgb([70, 70, 70]);
    /// freespace mouths, markers and label frames
    pub const FREESPACE: Rgb<u8> = Rgb([0, 140, 0]);
    /// background of a contact sheet
    pub const SHEET: Rgb<u8> = Rgb([236, 236, 236]);
}

/// The colour of a point of class `class`.
pub fn class_colour(class: PointClass) -> Rgb<u8> {
    match class {
        PointClass::Floor => palette::FLOOR,
        PointClass::Obstacle => palette::OBSTACLE,
        PointClass::Overhead => palette::OVERHEAD,
        PointClass::DropOff => palette::DROP_OFF,
    }
}

/// The colour of a grid cell with code `code` (`ipc_types::cell`); an unknown code is
/// [`palette::INVALID_CELL`].
pub fn cell_colour(code: u8) -> Rgb<u8> {
    match code {
        cell::UNKNOWN => palette::UNKNOWN,
        cell::FREE => palette::FREE,
        cell::OBSTACLE => palette::OBSTACLE,
        cell::OVERHEAD => palette::OVERHEAD,
        cell::DROP_OFF => palette::DROP_OFF,
        cell::OUT_OF_VIEW => palette::OUT_OF_VIEW,
        _ => palette::INVALID_CELL,
    }
}

/// One axis of a view, metres: `min_m < max_m`, both finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisRange {
    /// lower end, metres
    pub min_m: f32,
    /// upper end, metres
    pub max_m: f32,
}

impl AxisRange {
    /// The range `min_m..max_m`.
    pub const fn new(min_m: f32, max_m: f32) -> Self {
        Self { min_m, max_m }
    }

    /// True when `v_m` lies within the range (ends included); false for NaN.
    pub fn contains(&self, v_m: f32) -> bool {
        v_m >= self.min_m && v_m <= self.max_m
    }

    fn span_m(&self) -> f32 {
        self.max_m - self.min_m
    }

    fn check(&self, field: &'static str) -> Result<(), PictureError> {
        if self.min_m.is_finite() && self.max_m.is_finite() && self.min_m < self.max_m {
            Ok(())
        } else {
            Err(PictureError::Range {
                field,
                min_m: self.min_m,
                max_m: self.max_m,
            })
        }
    }
}

/// How the metric pictures are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PictureStyle {
    /// scale, pixels per metre (default 100: one pixel is 1 cm)
    pub pixels_per_metre: f32,
    /// scale of the 5x7 font, 1..=[`MAX_FONT_SCALE`] (default 2: 10x14 px capitals)
    pub font_scale: u32,
    /// spacing of the metric grid and the ticks of the point views, metres (default 0.5)
    pub grid_step_m: f32,
    /// side of the square drawn for each point, 1..=[`MAX_POINT_SIZE_PX`] px (default 2)
    pub point_size_px: u32,
    /// draw a colour legend right of the plot (default true)
    pub legend: bool,
}

impl Default for PictureStyle {
    fn default() -> Self {
        Self {
            pixels_per_metre: 100.0,
            font_scale: 2,
            grid_step_m: 0.5,
            point_size_px: 2,
            legend: true,
        }
    }
}

impl PictureStyle {
    fn check(&self) -> Result<(), PictureError> {
        positive("pixels_per_metre", self.pixels_per_metre)?;
        bounded("font_scale", self.font_scale, 1, MAX_FONT_SCALE)?;
        bounded("point_size_px", self.point_size_px, 1, MAX_POINT_SIZE_PX)?;
        self.step("grid_step_m", self.grid_step_m)
    }

    fn step(&self, field: &'static str, step_m: f32) -> Result<(), PictureError> {
        positive(field, step_m)?;
        let step_px = step_m * self.pixels_per_metre;
        if step_px < MIN_STEP_PX {
            return Err(PictureError::StepTooSmall {
                field,
                step_m,
                step_px,
            });
        }
        Ok(())
    }
}

fn positive(field: &'static str, value: f32) -> Result<(), PictureError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PictureError::NotPositive { field, value })
    }
}

fn bounded(field: &'static str, value: u32, min: u32, max: u32) -> Result<(), PictureError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(PictureError::OutOfBounds {
            field,
            value,
            min,
            max,
        })
    }
}

/// The chair as the pictures draw it: its footprint in the distance map and its outline
/// (footprint times height) in the point views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChairFootprint {
    /// width across, metres (default 0.64)
    pub width_m: f32,
    /// length along x, metres (default 1.10)
    pub length_m: f32,
    /// how far the footprint reaches ahead of the base origin (the axle), metres; the rear
    /// is `front_m - length_m` (default 0.55: centred on the axle)
    pub front_m: f32,
    /// height with its user, h, metres (default 1.35)
    pub height_m: f32,
}

impl Default for ChairFootprint {
    fn default() -> Self {
        Self {
            width_m: 0.64,
            length_m: 1.10,
            front_m: 0.55,
            height_m: 1.35,
        }
    }
}

impl ChairFootprint {
    /// Width and height h from the mapping configuration; length and placement default
    /// (the configuration has no chair length).
    pub fn from_config(cfg: &MappingConfig) -> Self {
        Self {
            width_m: cfg.chair_width_m,
            height_m: cfg.chair_height_m,
            ..Self::default()
        }
    }

    fn check(&self) -> Result<(), PictureError> {
        positive("chair.width_m", self.width_m)?;
        positive("chair.length_m", self.length_m)?;
        positive("chair.height_m", self.height_m)?;
        if !self.front_m.is_finite() {
            return Err(PictureError::NotPositive {
                field: "chair.front_m",
                value: self.front_m,
            });
        }
        Ok(())
    }
}

/// Extent of [`front_view`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontView {
    /// lateral extent, metres (default -2.5..2.5; drawn with +y on the left)
    pub y_m: AxisRange,
    /// vertical extent, metres (default -0.5..2.5)
    pub z_m: AxisRange,
    /// only points with x in this range are drawn, metres (default 0..10: all in front)
    pub x_m: AxisRange,
}

impl Default for FrontView {
    fn default() -> Self {
        Self {
            y_m: AxisRange::new(-2.5, 2.5),
            z_m: AxisRange::new(-0.5, 2.5),
            x_m: AxisRange::new(0.0, 10.0),
        }
    }
}

/// Extent of [`side_view`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SideView {
    /// forward extent, metres (default -1.0..8.5)
    pub x_m: AxisRange,
    /// vertical extent, metres (default -0.5..2.5)
    pub z_m: AxisRange,
    /// only points with y in this slab are drawn, metres. The default -0.42..0.42 is the
    /// default chair's corridor plus 10 cm a side: walls beside the path would otherwise
    /// hide everything in front.
    pub y_m: AxisRange,
}

impl Default for SideView {
    fn default() -> Self {
        Self::for_chair(&ChairFootprint::default())
    }
}

impl SideView {
    /// The default extent with the slab of `chair`'s corridor plus 10 cm a side.
    pub fn for_chair(chair: &ChairFootprint) -> Self {
        let half = chair.width_m / 2.0 + 0.10;
        Self {
            x_m: AxisRange::new(-1.0, 8.5),
            z_m: AxisRange::new(-0.5, 2.5),
            y_m: AxisRange::new(-half, half),
        }
    }
}

/// Extent and marks of [`distance_map_view`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopView {
    /// forward extent, metres (default -0.8..6.3: the chair and the whole default grid)
    pub x_m: AxisRange,
    /// lateral extent, metres (default -2.3..2.3; drawn with +y on the left)
    pub y_m: AxisRange,
    /// spacing of the range rings round the base origin, metres (default 1.0)
    pub ring_step_m: f32,
    /// neighbouring scan points farther apart than this are not joined, metres
    /// (default 0.3)
    pub scan_break_m: f32,
}

impl Default for TopView {
    fn default() -> Self {
        Self {
            x_m: AxisRange::new(-0.8, 6.3),
            y_m: AxisRange::new(-2.3, 2.3),
            ring_step_m: 1.0,
            scan_break_m: 0.3,
        }
    }
}

/// The valid freespaces of `map` (its first `freespace_count`, at most `MAX_FREESPACES`).
pub fn freespaces(map: &DistanceMap) -> &[Freespace] {
    let n = (map.freespace_count as usize).min(MAX_FREESPACES);
    &map.freespaces[..n]
}

/// The label of freespace `index` (0-based; shown 1-based): `"w1=1.00 m h1=1.60 m"`, or
/// `"w1=1.00 m h1=open"` when nothing is over it (`f32::MAX` or not finite).
pub fn freespace_label(index: usize, f: &Freespace) -> String {
    let n = index + 1;
    let w = if f.width_m.is_finite() {
        format!("w{n}={:.2} m", f.width_m)
    } else {
        format!("w{n}=?")
    };
    let h = if f.height_m == f32::MAX || !f.height_m.is_finite() {
        format!("h{n}=open")
    } else {
        format!("h{n}={:.2} m", f.height_m)
    };
    format!("{w} {h}")
}

// ---------------------------------------------------------------------------------------
// layout shared by the metric pictures
// ---------------------------------------------------------------------------------------

/// Where a metric picture puts its plot and how it maps metres to pixels: the layout
/// of [`front_view`] (horizontal y, vertical z), [`side_view`] (x, z) and
/// [`distance_map_view`] (y, x), as [`front_view_axes`], [`side_view_axes`] and
/// [`distance_map_axes`] give it. For tests and for drawing more on a picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotAxes {
    image_w: u32,
    image_h: u32,
    plot: Rect,
    h: AxisRange,
    v: AxisRange,
    /// the horizontal axis grows to the left (y in `base`)
    h_left: bool,
    ppm: f32,
}

impl PlotAxes {
    /// Size of the whole picture, pixels: (width, height).
    pub fn image_size_px(&self) -> (u32, u32) {
        (self.image_w, self.image_h)
    }

    /// The plot area in the picture, pixels: (left, top, width, height).
    pub fn plot_px(&self) -> (u32, u32, u32, u32) {
        let c = |v: i64| u32::try_from(v).unwrap_or(0);
        (
            c(self.plot.x0),
            c(self.plot.y0),
            c(self.plot.width()),
            c(self.plot.height()),
        )
    }

    /// The pixel (column, row) that shows the point at `horizontal_m`, `vertical_m`
    /// (y and z in the front view, x and z in the side view, y and x in the distance
    /// map), or `None` when it lies outside the plot or is not finite.
    pub fn pixel_of(&self, horizontal_m: f32, vertical_m: f32) -> Option<(u32, u32)> {
        self.pixel(horizontal_m, vertical_m)
            .and_then(|(x, y)| Some((u32::try_from(x).ok()?, u32::try_from(y).ok()?)))
    }

    /// Pixel coordinates (continuous) of (h, v) metres; may be far outside or non-finite.
    fn px(&self, h_m: f32, v_m: f32) -> (f32, f32) {
        let x = if self.h_left {
            (self.h.max_m - h_m) * self.ppm
        } else {
            (h_m - self.h.min_m) * self.ppm
        };
        (
            self.plot.x0 as f32 + x,
            self.plot.y0 as f32 + (self.v.max_m - v_m) * self.ppm,
        )
    }

    /// Metres at the centre of pixel (x, y).
    fn metres(&self, x_px: i64, y_px: i64) -> (f32, f32) {
        let dx = ((x_px - self.plot.x0) as f32 + 0.5) / self.ppm;
        let dy = ((y_px - self.plot.y0) as f32 + 0.5) / self.ppm;
        let h = if self.h_left {
            self.h.max_m - dx
        } else {
            self.h.min_m + dx
        };
        (h, self.v.max_m - dy)
    }

    /// The pixel holding (h, v) metres, when it is in the plot.
    fn pixel(&self, h_m: f32, v_m: f32) -> Option<(i64, i64)> {
        let (x, y) = self.px(h_m, v_m);
        let inside = x >= self.plot.x0 as f32
            && x < self.plot.x1 as f32
            && y >= self.plot.y0 as f32
            && y < self.plot.y1 as f32;
        // the comparisons are false for NaN
        inside.then(|| (x.floor() as i64, y.floor() as i64))
    }

    fn line(&self, img: &mut RgbImage, a_m: (f32, f32), b_m: (f32, f32), pen: Pen) {
        let a = self.px(a_m.0, a_m.1);
        let b = self.px(b_m.0, b_m.1);
        draw::line(img, self.plot, a, b, pen);
    }
}

/// What a legend row shows before its text.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Fill(Rgb<u8>),
    Line(Pen),
    Dot(Rgb<u8>),
}

/// Text metrics at a font scale.
#[derive(Debug, Clone, Copy)]
struct Type {
    scale: u32,
}

impl Type {
    fn char_w(&self) -> i64 {
        i64::from(font::ADVANCE_PX * self.scale)
    }

    fn line_h(&self) -> i64 {
        i64::from(font::LINE_HEIGHT_PX * self.scale)
    }

    fn width(&self, text: &str) -> i64 {
        i64::from(font::text_size_px(text, self.scale).0)
    }

    fn cap_h(&self) -> i64 {
        i64::from(7 * self.scale)
    }
}

const LEGEND_SWATCH_PX: i64 = 18;

fn legend_size(t: Type, entries: &[(Swatch, &str)]) -> (i64, i64) {
    let pad = 2 * t.scale as i64 + 4;
    let text_w = entries.iter().map(|(_, s)| t.width(s)).max().unwrap_or(0);
    let row_h = t.line_h() + 4;
    (
        pad * 2 + LEGEND_SWATCH_PX + 8 + text_w,
        pad * 2 + row_h * entries.len() as i64,
    )
}

fn draw_legend(img: &mut RgbImage, t: Type, x0: i64, y0: i64, entries: &[(Swatch, &str)]) {
    let (w, h) = legend_size(t, entries);
    let all = Rect::of(img);
    let frame = Rect::new(x0, y0, w, h);
    draw::fill_rect(img, all, frame, palette::BACKGROUND);
    draw::outline_rect(img, all, frame, 1, palette::INK);
    let pad = 2 * t.scale as i64 + 4;
    let row_h = t.line_h() + 4;
    for (i, (swatch, text)) in entries.iter().enumerate() {
        let y = y0 + pad + row_h * i as i64;
        let mid = y + t.cap_h() / 2;
        let sx = x0 + pad;
        match *swatch {
            Swatch::Fill(c) => {
                let r = Rect::new(sx, y, LEGEND_SWATCH_PX, t.cap_h());
                draw::fill_rect(img, all, r, c);
                draw::outline_rect(img, all, r, 1, palette::FLOOR_LINE);
            }
            Swatch::Line(pen) => draw::line(
                img,
                all,
                (sx as f32, mid as f32 + 0.5),
                ((sx + LEGEND_SWATCH_PX) as f32, mid as f32 + 0.5),
                pen,
            ),
            Swatch::Dot(c) => {
                let r = (t.cap_h() as f32 / 3.0).max(2.0);
                let centre = ((sx + LEGEND_SWATCH_PX / 2) as f32, mid as f32 + 0.5);
                draw::disc(img, all, centre, r, c);
            }
        }
        font::draw_text(
            img,
            sx + LEGEND_SWATCH_PX + 8,
            y,
            text,
            t.scale,
            palette::INK,
        );
    }
}

/// Text on a box of paper with a frame, `pad` pixels round it.
fn draw_label(
    img: &mut RgbImage,
    t: Type,
    at: (i64, i64),
    text: &str,
    frame: Rgb<u8>,
    colour: Rgb<u8>,
) {
    let r = label_rect(t, at, text);
    let all = Rect::of(img);
    draw::fill_rect(img, all, r, palette::BACKGROUND);
    draw::outline_rect(img, all, r, 1, frame);
    let pad = label_pad(t);
    font::draw_text(img, at.0 + pad, at.1 + pad, text, t.scale, colour);
}

fn label_pad(t: Type) -> i64 {
    i64::from(t.scale) + 2
}

/// The box [`draw_label`] fills for `text` with its top left corner at `at`.
fn label_rect(t: Type, at: (i64, i64), text: &str) -> Rect {
    let pad = label_pad(t);
    Rect::new(
        at.0,
        at.1,
        t.width(text) + 2 * pad,
        i64::from(font::GLYPH_HEIGHT_PX * t.scale) + 2 * pad,
    )
}

/// Places labels so they do not overlap: the first candidate corner that keeps the label
/// inside `bounds` and clear of the labels placed so far, else the first inside, else the
/// first.
#[derive(Debug)]
struct Placer {
    bounds: Rect,
    placed: Vec<Rect>,
}

impl Placer {
    fn place(&mut self, t: Type, text: &str, candidates: &[(i64, i64)]) -> Option<(i64, i64)> {
        let rect = |c: (i64, i64)| label_rect(t, c, text);
        let pick = candidates
            .iter()
            .copied()
            .find(|&c| {
                let r = rect(c);
                self.bounds.contains_rect(&r) && !self.placed.iter().any(|p| p.overlaps(&r))
            })
            .or_else(|| {
                candidates
                    .iter()
                    .copied()
                    .find(|&c| self.bounds.contains_rect(&rect(c)))
            })
            .or_else(|| candidates.first().copied())?;
        self.placed.push(rect(pick).grow(2));
        Some(pick)
    }
}

/// Candidate corners for a label about pixel `anchor`: centred above it at growing
/// distances, then below (below first when `below_first`), then beside.
fn label_candidates(
    t: Type,
    anchor: (f32, f32),
    text: &str,
    gap_px: i64,
    below_first: bool,
) -> Vec<(i64, i64)> {
    let probe = label_rect(t, (0, 0), text);
    let (w, h) = (probe.width(), probe.height());
    let ax = anchor.0.clamp(-1.0e6, 1.0e6) as i64;
    let ay = anchor.1.clamp(-1.0e6, 1.0e6) as i64;
    let above = (0..8).map(|k| (ax - w / 2, ay - gap_px - h - k * (h + 4)));
    let below = (0..8).map(|k| (ax - w / 2, ay + gap_px + k * (h + 4)));
    let mut out: Vec<(i64, i64)> = if below_first {
        below.chain(above).collect()
    } else {
        above.chain(below).collect()
    };
    for k in 0..4 {
        let dy = k * (h + 4);
        out.push((ax + gap_px, ay - h / 2 - dy));
        out.push((ax - gap_px - w, ay - h / 2 - dy));
        out.push((ax + gap_px, ay - h / 2 + dy));
        out.push((ax - gap_px - w, ay - h / 2 + dy));
    }
    out
}

/// Decimals for tick labels of `step_m`.
fn decimals(step_m: f32) -> usize {
    let frac = |s: f32| (s - s.round()).abs() < 1.0e-4;
    if frac(step_m) {
        0
    } else if frac(step_m * 10.0) {
        1
    } else {
        2
    }
}

fn fmt_m(v_m: f32, decimals: usize) -> String {
    let v = if v_m.abs() < 1.0e-4 { 0.0 } else { v_m };
    format!("{v:.decimals$}")
}

/// Multiples of `step_m` within `r`.
fn ticks(r: AxisRange, step_m: f32) -> impl Iterator<Item = f32> {
    let k0 = (r.min_m / step_m - 1.0e-4).ceil() as i64;
    let k1 = (r.max_m / step_m + 1.0e-4).floor() as i64;
    (k0..=k1).map(move |k| k as f32 * step_m)
}

/// Every `n`th tick is labelled so that labels `label_px` wide keep a gap.
fn label_every(step_px: f32, label_px: i64) -> i64 {
    ((label_px as f32 + 8.0) / step_px).ceil().max(1.0) as i64
}

/// Builds the paper and the axes of a metric picture.
struct Frame {
    what: &'static str,
    h: AxisRange,
    v: AxisRange,
    h_left: bool,
    h_title: &'static str,
    v_title: String,
    legend: &'static [(Swatch, &'static str)],
}

fn layout(style: &PictureStyle, f: &Frame) -> Result<PlotAxes, PictureError> {
    let t = Type {
        scale: style.font_scale,
    };
    let ppm = style.pixels_per_metre;
    let plot_w = (f64::from(f.h.span_m()) * f64::from(ppm)).ceil();
    let plot_h = (f64::from(f.v.span_m()) * f64::from(ppm)).ceil();
    let tick_label_w = t.char_w() * 5;
    let left = tick_label_w + 12;
    let top = t.line_h() + 12;
    let bottom = 2 * t.line_h() + 20;
    let (legend_w, legend_h) = if style.legend {
        legend_size(t, f.legend)
    } else {
        (0, 0)
    };
    let right = if style.legend { legend_w + 24 } else { 16 };
    let width = plot_w + (left + right) as f64;
    let height = (plot_h + (top + bottom) as f64).max((legend_h + top + 12) as f64);
    let max = f64::from(MAX_PICTURE_SIDE_PX);
    if !(plot_w >= 1.0 && plot_h >= 1.0 && width <= max && height <= max) {
        return Err(PictureError::ImageSize {
            what: f.what,
            width_px: width.clamp(0.0, u64::MAX as f64) as u64,
            height_px: height.clamp(0.0, u64::MAX as f64) as u64,
        });
    }
    Ok(PlotAxes {
        image_w: width as u32,
        image_h: height as u32,
        plot: Rect::new(left, top, plot_w as i64, plot_h as i64),
        h: f.h,
        v: f.v,
        h_left: f.h_left,
        ppm,
    })
}

fn make_frame(style: &PictureStyle, f: &Frame) -> Result<(RgbImage, PlotAxes), PictureError> {
    let axes = layout(style, f)?;
    let t = Type {
        scale: style.font_scale,
    };
    let mut img = RgbImage::from_pixel(axes.image_w, axes.image_h, palette::BACKGROUND);
    let all = Rect::of(&img);
    // titles: the horizontal one centred under the tick labels, the vertical one above
    // the plot's top left corner
    let tw = t.width(f.h_title);
    font::draw_text(
        &mut img,
        axes.plot.x0 + (axes.plot.width() - tw) / 2,
        axes.plot.y1 + t.line_h() + 14,
        f.h_title,
        t.scale,
        palette::INK,
    );
    font::draw_text(&mut img, 4, 4, &f.v_title, t.scale, palette::INK);
    if style.legend {
        draw_legend(&mut img, t, axes.plot.x1 + 16, axes.plot.y0, f.legend);
    }
    draw::outline_rect(&mut img, all, axes.plot.grow(1), 1, palette::INK);
    Ok((img, axes))
}

/// Grid lines and tick labels every `step_m` on both axes (the point views).
fn draw_grid(img: &mut RgbImage, axes: &PlotAxes, t: Type, step_m: f32, lines: bool) {
    let d = decimals(step_m);
    let step_px = step_m * axes.ppm;
    let all = Rect::of(img);
    let widest = |r: AxisRange| {
        ticks(r, step_m)
            .map(|v| t.width(&fmt_m(v, d)))
            .max()
            .unwrap_or(0)
    };
    let every_h = label_every(step_px, widest(axes.h));
    let every_v = label_every(step_px, t.line_h());
    for v in ticks(axes.h, step_m) {
        let (x, _) = axes.px(v, axes.v.max_m);
        if lines {
            axes.line(
                img,
                (v, axes.v.min_m),
                (v, axes.v.max_m),
                Pen::solid(palette::GRID_LINE, 1),
            );
        }
        let xi = x.floor() as i64;
        draw::fill_rect(
            img,
            all,
            Rect::new(xi, axes.plot.y1 + 1, 1, 6),
            palette::INK,
        );
        if ((v / step_m).round() as i64) % every_h == 0 {
            let s = fmt_m(v, d);
            let w = t.width(&s);
            font::draw_text(img, xi - w / 2, axes.plot.y1 + 9, &s, t.scale, palette::INK);
        }
    }
    for v in ticks(axes.v, step_m) {
        let (_, y) = axes.px(axes.h.min_m, v);
        if lines {
            axes.line(
                img,
                (axes.h.min_m, v),
                (axes.h.max_m, v),
                Pen::solid(palette::GRID_LINE, 1),
            );
        }
        let yi = y.floor() as i64;
        draw::fill_rect(
            img,
            all,
            Rect::new(axes.plot.x0 - 7, yi, 6, 1),
            palette::INK,
        );
        if ((v / step_m).round() as i64) % every_v == 0 {
            let s = fmt_m(v, d);
            let w = t.width(&s);
            font::draw_text(
                img,
                axes.plot.x0 - 10 - w,
                yi - t.cap_h() / 2,
                &s,
                t.scale,
                palette::INK,
            );
        }
    }
}

/// Points by class with a depth test: `project` gives (horizontal, vertical, depth) in
/// metres or `None` when the point is not drawn; smaller depth hides larger.
fn draw_points(
    img: &mut RgbImage,
    axes: &PlotAxes,
    size_px: u32,
    points: &[ClassifiedPoint],
    project: impl Fn(&ClassifiedPoint) -> Option<(f32, f32, f32)>,
) {
    let plot = axes.plot;
    let (w, h) = (plot.width().max(0) as usize, plot.height().max(0) as usize);
    let mut depth = vec![f32::INFINITY; w * h];
    let s = i64::from(size_px);
    for p in points {
        let Some((hm, vm, dm)) = project(p) else {
            continue;
        };
        if !dm.is_finite() {
            continue;
        }
        let Some((x, y)) = axes.pixel(hm, vm) else {
            continue;
        };
        let c = class_colour(p.class);
        let x0 = (x - (s - 1) / 2).max(plot.x0);
        let y0 = (y - (s - 1) / 2).max(plot.y0);
        let x1 = (x - (s - 1) / 2 + s).min(plot.x1);
        let y1 = (y - (s - 1) / 2 + s).min(plot.y1);
        for yy in y0..y1 {
            for xx in x0..x1 {
                let k = (yy - plot.y0) as usize * w + (xx - plot.x0) as usize;
                if dm < depth[k] {
                    depth[k] = dm;
                    // within the plot, which is within the image
                    img.put_pixel(xx as u32, yy as u32, c);
                }
            }
        }
    }
}

/// The floor line (z = 0) and the chair-height line with its label, across the plot.
fn draw_floor_and_h(img: &mut RgbImage, axes: &PlotAxes, t: Type, h_m: f32) {
    let (a, b) = (axes.h.min_m, axes.h.max_m);
    axes.line(img, (a, 0.0), (b, 0.0), Pen::solid(palette::FLOOR_LINE, 1));
    axes.line(
        img,
        (a, h_m),
        (b, h_m),
        Pen::dashed(palette::CHAIR_HEIGHT, 2, 10, 6),
    );
    let text = format!("h={h_m:.2} m");
    let (_, y) = axes.px(a, h_m);
    if y.is_finite() && y >= axes.plot.y0 as f32 && y < axes.plot.y1 as f32 {
        let r = label_rect(t, (0, 0), &text);
        let x = axes.plot.x1 - r.width() - 4;
        let y = (y as i64 - r.height() - 3).max(axes.plot.y0 + 2);
        draw_label(
            img,
            t,
            (x, y),
            &text,
            palette::CHAIR_HEIGHT,
            palette::CHAIR_HEIGHT,
        );
    }
}

const SIDE_LEGEND: [(Swatch, &str); 6] = [
    (Swatch::Fill(palette::FLOOR), "floor"),
    (Swatch::Fill(palette::OBSTACLE), "obstacle"),
    (Swatch::Fill(palette::OVERHEAD), "overhead"),
    (Swatch::Fill(palette::DROP_OFF), "drop-off"),
    (
        Swatch::Line(Pen::dashed(palette::CHAIR_HEIGHT, 2, 6, 3)),
        "h",
    ),
    (Swatch::Line(Pen::dashed(palette::CHAIR, 2, 4, 3)), "chair"),
];

const POINT_LEGEND: [(Swatch, &str); 7] = [
    (Swatch::Fill(palette::FLOOR), "floor"),
    (Swatch::Fill(palette::OBSTACLE), "obstacle"),
    (Swatch::Fill(palette::OVERHEAD), "overhead"),
    (Swatch::Fill(palette::DROP_OFF), "drop-off"),
    (
        Swatch::Line(Pen::dashed(palette::CHAIR_HEIGHT, 2, 6, 3)),
        "h",
    ),
    (Swatch::Line(Pen::dashed(palette::CHAIR, 2, 4, 3)), "chair"),
    (Swatch::Line(Pen::solid(palette::FREESPACE, 3)), "freespace"),
];

fn front_frame(view: &FrontView, style: &PictureStyle) -> Result<Frame, PictureError> {
    style.check()?;
    view.y_m.check("front.y_m")?;
    view.z_m.check("front.z_m")?;
    view.x_m.check("front.x_m")?;
    Ok(Frame {
        what: "front view",
        h: view.y_m,
        v: view.z_m,
        h_left: true,
        h_title: "<- left    y (m)    right ->",
        v_title: "z (m), seen from the front".to_owned(),
        legend: &POINT_LEGEND,
    })
}

fn side_frame(view: &SideView, style: &PictureStyle) -> Result<Frame, PictureError> {
    style.check()?;
    view.x_m.check("side.x_m")?;
    view.z_m.check("side.z_m")?;
    view.y_m.check("side.y_m")?;
    Ok(Frame {
        what: "side view",
        h: view.x_m,
        v: view.z_m,
        h_left: false,
        h_title: "x forward (m) ->",
        v_title: format!(
            "z (m), seen from the right, y in {:.2}..{:.2} m",
            view.y_m.min_m, view.y_m.max_m
        ),
        legend: &SIDE_LEGEND,
    })
}

fn top_frame(view: &TopView, style: &PictureStyle) -> Result<Frame, PictureError> {
    style.check()?;
    view.x_m.check("top.x_m")?;
    view.y_m.check("top.y_m")?;
    style.step("top.ring_step_m", view.ring_step_m)?;
    positive("top.scan_break_m", view.scan_break_m)?;
    Ok(Frame {
        what: "distance map",
        h: view.y_m,
        v: view.x_m,
        h_left: true,
        h_title: "<- left    y (m)    right ->",
        v_title: "x forward (m), top down".to_owned(),
        legend: &MAP_LEGEND,
    })
}

/// The layout of [`front_view`] with these arguments: `pixel_of(y_m, z_m)`.
pub fn front_view_axes(view: &FrontView, style: &PictureStyle) -> Result<PlotAxes, PictureError> {
    layout(style, &front_frame(view, style)?)
}

/// The layout of [`side_view`] with these arguments: `pixel_of(x_m, z_m)`.
pub fn side_view_axes(view: &SideView, style: &PictureStyle) -> Result<PlotAxes, PictureError> {
    layout(style, &side_frame(view, style)?)
}

/// The layout of [`distance_map_view`] with these arguments: `pixel_of(y_m, x_m)`.
pub fn distance_map_axes(view: &TopView, style: &PictureStyle) -> Result<PlotAxes, PictureError> {
    layout(style, &top_frame(view, style)?)
}

/// The 3D point map seen from the front (thesis fig. 3.24a): looking along +x of `base`,
/// y horizontal with left on the left, z up. Points are coloured by class
/// ([`class_colour`]); nearer points hide farther ones; only points with x in
/// `view.x_m` are drawn. On top: a metric grid every `style.grid_step_m` with labelled
/// ticks, the floor line, the chair-height line h (labelled), the chair's outline
/// (width x h, centred on y = 0) and each freespace of `freespaces` between its edges
/// (its mouth at the floor, its clear height when it has one) with its
/// [`freespace_label`].
pub fn front_view(
    points: &[ClassifiedPoint],
    freespaces: &[Freespace],
    chair: &ChairFootprint,
    view: &FrontView,
    style: &PictureStyle,
) -> Result<RgbImage, PictureError> {
    chair.check()?;
    let (mut img, axes) = make_frame(style, &front_frame(view, style)?)?;
    let t = Type {
        scale: style.font_scale,
    };
    draw_grid(&mut img, &axes, t, style.grid_step_m, true);
    draw_points(&mut img, &axes, style.point_size_px, points, |p| {
        let q = p.point_in_base;
        view.x_m.contains(q.x).then_some((q.y, q.z, q.x))
    });
    draw_floor_and_h(&mut img, &axes, t, chair.height_m);
    // the chair's outline
    let (hw, h) = (chair.width_m / 2.0, chair.height_m);
    let pen = Pen::dashed(palette::CHAIR, 2, 6, 4);
    for (a, b) in [
        ((hw, 0.0), (hw, h)),
        ((-hw, 0.0), (-hw, h)),
        ((hw, h), (-hw, h)),
    ] {
        axes.line(&mut img, a, b, pen);
    }
    // freespaces: edges, mouth at the floor and clear height
    let mut placer = Placer {
        bounds: axes.plot,
        placed: Vec::new(),
    };
    let mouth = Pen::solid(palette::FREESPACE, 3);
    let edge = Pen::solid(palette::FREESPACE, 1);
    for (i, f) in freespaces.iter().enumerate().filter(|(_, f)| drawable(f)) {
        let half = f.width_m / 2.0 * f.heading_rad.cos().abs();
        let (yl, yr) = (f.centre_y_m + half, f.centre_y_m - half);
        let open = f.height_m == f32::MAX || !f.height_m.is_finite();
        let top = if open { view.z_m.max_m } else { f.height_m };
        axes.line(&mut img, (yl, 0.0), (yr, 0.0), mouth);
        axes.line(&mut img, (yl, 0.0), (yl, top), edge);
        axes.line(&mut img, (yr, 0.0), (yr, top), edge);
        if !open {
            // thin, so the points that bound the height stay visible
            axes.line(&mut img, (yl, top), (yr, top), edge);
        }
        let text = freespace_label(i, f);
        let anchor_z = if open { chair.height_m + 0.35 } else { top };
        let anchor = axes.px(f.centre_y_m, anchor_z);
        let candidates = label_candidates(t, anchor, &text, 6, false);
        if let Some(at) = placer.place(t, &text, &candidates) {
            draw_label(&mut img, t, at, &text, palette::FREESPACE, palette::INK);
        }
    }
    Ok(img)
}

/// The 3D point map seen from the right side (thesis fig. 3.24b): x forward to the right,
/// z up, only the points with y in `view.y_m` (the chair's corridor by default), nearer
/// points (smaller y) hiding farther ones; coloured by class. On top: a metric grid every
/// `style.grid_step_m` with labelled ticks, the floor line, the chair-height line h
/// (labelled) and the chair's outline (length x h).
pub fn side_view(
    points: &[ClassifiedPoint],
    chair: &ChairFootprint,
    view: &SideView,
    style: &PictureStyle,
) -> Result<RgbImage, PictureError> {
    chair.check()?;
    let (mut img, axes) = make_frame(style, &side_frame(view, style)?)?;
    let t = Type {
        scale: style.font_scale,
    };
    draw_grid(&mut img, &axes, t, style.grid_step_m, true);
    draw_points(&mut img, &axes, style.point_size_px, points, |p| {
        let q = p.point_in_base;
        view.y_m.contains(q.y).then_some((q.x, q.z, q.y))
    });
    draw_floor_and_h(&mut img, &axes, t, chair.height_m);
    let (front, rear, h) = (
        chair.front_m,
        chair.front_m - chair.length_m,
        chair.height_m,
    );
    let pen = Pen::dashed(palette::CHAIR, 2, 6, 4);
    for (a, b) in [
        ((rear, 0.0), (rear, h)),
        ((front, 0.0), (front, h)),
        ((rear, h), (front, h)),
    ] {
        axes.line(&mut img, a, b, pen);
    }
    Ok(img)
}

const MAP_LEGEND: [(Swatch, &str); 11] = [
    (Swatch::Fill(palette::OUT_OF_VIEW), "out of view"),
    (Swatch::Fill(palette::UNKNOWN), "unknown"),
    (Swatch::Fill(palette::FREE), "free"),
    (Swatch::Fill(palette::OBSTACLE), "obstacle"),
    (Swatch::Fill(palette::OVERHEAD), "overhead"),
    (Swatch::Fill(palette::DROP_OFF), "drop-off"),
    (Swatch::Dot(palette::SCAN), "scan"),
    (Swatch::Dot(palette::UNKNOWN_EDGE), "unknown from"),
    (Swatch::Line(Pen::solid(palette::CHAIR, 2)), "chair"),
    (Swatch::Line(Pen::solid(palette::FREESPACE, 3)), "freespace"),
    (Swatch::Line(Pen::solid(palette::RING, 1)), "range ring"),
];

/// The 2D distance map top down (thesis fig. 3.26): x forward up, y left on the left.
/// Draws the grid cells by code ([`cell_colour`]), range rings every `view.ring_step_m`
/// round the base origin (labelled in metres), the polar scan (points, joined where
/// neighbours are nearer than `view.scan_break_m`), the chair footprint at the origin and
/// each freespace: a segment across its mouth from centre - width/2 to centre + width/2
/// perpendicular to its heading, a marker at the centre and its [`freespace_label`]
/// (numbered in the map's order). Metric ticks every metre on both axes.
pub fn distance_map_view(
    map: &DistanceMap,
    chair: &ChairFootprint,
    view: &TopView,
    style: &PictureStyle,
) -> Result<RgbImage, PictureError> {
    chair.check()?;
    let frame = top_frame(view, style)?;
    let cell_m = map.grid_cell_m;
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return Err(PictureError::Map {
            field: "grid_cell_m",
            value: cell_m,
        });
    }
    for (field, value) in [
        ("grid_origin_x_m", map.grid_origin_x_m),
        ("grid_origin_y_m", map.grid_origin_y_m),
    ] {
        if !value.is_finite() {
            return Err(PictureError::Map { field, value });
        }
    }
    let t = Type {
        scale: style.font_scale,
    };
    let (mut img, axes) = make_frame(style, &frame)?;
    // cells, sampled at each pixel's centre
    let plot = axes.plot;
    for py in plot.y0..plot.y1 {
        for px in plot.x0..plot.x1 {
            let (y_m, x_m) = axes.metres(px, py);
            let r = ((x_m - map.grid_origin_x_m) / cell_m).floor();
            let k = ((map.grid_origin_y_m - y_m) / cell_m).floor();
            let c = if (0.0..GRID_ROWS as f32).contains(&r) && (0.0..GRID_COLS as f32).contains(&k)
            {
                cell_colour(map.grid[r as usize * GRID_COLS + k as usize])
            } else {
                palette::BACKGROUND
            };
            // within the plot, which is within the image
            img.put_pixel(px as u32, py as u32, c);
        }
    }
    // the grid's outline
    let (gx0, gx1) = (
        map.grid_origin_x_m,
        map.grid_origin_x_m + GRID_ROWS as f32 * cell_m,
    );
    let (gy0, gy1) = (
        map.grid_origin_y_m,
        map.grid_origin_y_m - GRID_COLS as f32 * cell_m,
    );
    let edge = Pen::solid(palette::FLOOR_LINE, 1);
    for (a, b) in [
        ((gy0, gx0), (gy1, gx0)),
        ((gy0, gx1), (gy1, gx1)),
        ((gy0, gx0), (gy0, gx1)),
        ((gy1, gx0), (gy1, gx1)),
    ] {
        axes.line(&mut img, a, b, edge);
    }
    draw_grid(&mut img, &axes, t, 1.0_f32.max(style.grid_step_m), false);
    draw_rings(&mut img, &axes, t, view);
    draw_unknown_edge(&mut img, &axes, map);
    draw_scan(&mut img, &axes, map, view.scan_break_m);
    draw_footprint(&mut img, &axes, chair);
    draw_map_freespaces(&mut img, &axes, t, freespaces(map));
    Ok(img)
}

fn draw_rings(img: &mut RgbImage, axes: &PlotAxes, t: Type, view: &TopView) {
    let corners = [
        (view.x_m.min_m, view.y_m.min_m),
        (view.x_m.min_m, view.y_m.max_m),
        (view.x_m.max_m, view.y_m.min_m),
        (view.x_m.max_m, view.y_m.max_m),
    ];
    let far = corners
        .iter()
        .map(|(x, y)| x.hypot(*y))
        .fold(0.0f32, f32::max);
    let n = (far / view.ring_step_m).floor() as u32;
    let centre = axes.px(0.0, 0.0);
    let d = decimals(view.ring_step_m);
    for k in 1..=n {
        let r_m = k as f32 * view.ring_step_m;
        draw::circle(
            img,
            axes.plot,
            centre,
            r_m * axes.ppm,
            Pen::solid(palette::RING, 1),
        );
        // the label on the ring, as far right of straight ahead as fits (up to 40 deg)
        let text = format!("{} m", fmt_m(r_m, d));
        let (tw, th) = (t.width(&text), i64::from(font::GLYPH_HEIGHT_PX * t.scale));
        let spot = (0..=40).rev().find_map(|deg| {
            let a = -(deg as f32).to_radians();
            let (px, py) = axes.px(r_m * a.sin(), r_m * a.cos());
            let r = Rect::new(px as i64 + 3, py as i64 - th - 2, tw, th);
            (px.is_finite() && py.is_finite() && axes.plot.contains_rect(&r.grow(2)))
                .then_some((r.x0, r.y0))
        });
        if let Some((x, y)) = spot {
            let paper = Rect::new(x, y, tw, th).grow(2);
            draw::fill_rect(img, axes.plot, paper, palette::BACKGROUND);
            font::draw_text(img, x, y, &text, t.scale, palette::RING);
        }
    }
}

fn draw_scan(img: &mut RgbImage, axes: &PlotAxes, map: &DistanceMap, break_m: f32) {
    let bin = map.polar_bin_rad;
    let mut prev: Option<(f32, f32)> = None;
    let pen = Pen::solid(palette::SCAN, 1);
    for (i, &r) in map.polar_range_m.iter().enumerate() {
        let a = map.polar_start_rad + (i as f32 + 0.5) * bin;
        let p = (r.is_finite() && r >= 0.0 && a.is_finite()).then(|| (r * a.cos(), r * a.sin()));
        let Some((x, y)) = p else {
            prev = None;
            continue;
        };
        if let Some((px, py)) = prev {
            if (x - px).hypot(y - py) <= break_m {
                axes.line(img, (py, px), (y, x), pen);
            }
        }
        draw::disc(img, axes.plot, axes.px(y, x), 1.6, palette::SCAN);
        prev = Some((x, y));
    }
}

/// A dot per bin where the seen floor ends in the unknown; a bin unknown from the chair on
/// (0) gets a short dash from the base origin along it.
fn draw_unknown_edge(img: &mut RgbImage, axes: &PlotAxes, map: &DistanceMap) {
    let bin = map.polar_bin_rad;
    for (i, &r) in map.polar_unknown_m.iter().enumerate() {
        let a = map.polar_start_rad + (i as f32 + 0.5) * bin;
        if !(r.is_finite() && r >= 0.0 && a.is_finite()) {
            continue;
        }
        let (c, s) = (a.cos(), a.sin());
        if r == 0.0 {
            let (r0, r1) = (0.9, 1.2);
            let pen = Pen::solid(palette::UNKNOWN_EDGE, 1);
            axes.line(img, (r0 * s, r0 * c), (r1 * s, r1 * c), pen);
        } else {
            draw::disc(
                img,
                axes.plot,
                axes.px(r * s, r * c),
                1.6,
                palette::UNKNOWN_EDGE,
            );
        }
    }
}

fn draw_footprint(img: &mut RgbImage, axes: &PlotAxes, chair: &ChairFootprint) {
    let (front, rear, hw) = (
        chair.front_m,
        chair.front_m - chair.length_m,
        chair.width_m / 2.0,
    );
    let pen = Pen::solid(palette::CHAIR, 2);
    for (a, b) in [
        ((hw, rear), (-hw, rear)),
        ((hw, front), (-hw, front)),
        ((hw, rear), (hw, front)),
        ((-hw, rear), (-hw, front)),
        // an arrow head: forward
        ((hw * 0.6, front - 0.2), (0.0, front - 0.05)),
        ((-hw * 0.6, front - 0.2), (0.0, front - 0.05)),
    ] {
        axes.line(img, a, b, pen);
    }
    // the base origin
    let thin = Pen::solid(palette::CHAIR, 1);
    axes.line(img, (0.08, 0.0), (-0.08, 0.0), thin);
    axes.line(img, (0.0, 0.08), (0.0, -0.08), thin);
}

/// The pixel box spanned by two points (clamped to +-1e6 px).
fn bounding_rect(a: (f32, f32), b: (f32, f32)) -> Rect {
    let c = |v: f32| v.clamp(-1.0e6, 1.0e6) as i64;
    Rect {
        x0: c(a.0.min(b.0)),
        y0: c(a.1.min(b.1)),
        x1: c(a.0.max(b.0)) + 1,
        y1: c(a.1.max(b.1)) + 1,
    }
}

/// A freespace with finite width, centre and heading (others are not drawn).
fn drawable(f: &Freespace) -> bool {
    [f.width_m, f.centre_x_m, f.centre_y_m, f.heading_rad]
        .iter()
        .all(|v| v.is_finite())
}

fn draw_map_freespaces(img: &mut RgbImage, axes: &PlotAxes, t: Type, fs: &[Freespace]) {
    let mouth = Pen::solid(palette::FREESPACE, 3);
    let mut spots = Vec::with_capacity(fs.len());
    let mut keep_clear = Vec::with_capacity(2 * fs.len());
    for (i, f) in fs.iter().enumerate().filter(|(_, f)| drawable(f)) {
        let (s, c) = f.heading_rad.sin_cos();
        // across the mouth: perpendicular to the heading
        let (ux, uy) = (-s, c);
        let half = f.width_m / 2.0;
        let a = (f.centre_y_m + uy * half, f.centre_x_m + ux * half);
        let b = (f.centre_y_m - uy * half, f.centre_x_m - ux * half);
        axes.line(img, a, b, mouth);
        let (pa, pb) = (axes.px(a.0, a.1), axes.px(b.0, b.1));
        keep_clear.push(bounding_rect(pa, pb).grow(3));
        let centre = axes.px(f.centre_y_m, f.centre_x_m);
        keep_clear.push(bounding_rect(centre, centre).grow(7));
        draw::disc(img, axes.plot, centre, 6.0, palette::BACKGROUND);
        draw::disc(img, axes.plot, centre, 4.5, palette::FREESPACE);
        spots.push((i, f, centre));
    }
    // labels after every mark, so no mark covers a label
    let mut placer = Placer {
        bounds: axes.plot,
        placed: keep_clear,
    };
    for &(i, f, spot) in &spots {
        let text = freespace_label(i, f);
        // toward the chair first: the approach is less worth seeing than the obstacles
        let candidates = label_candidates(t, spot, &text, 10, true);
        if let Some(at) = placer.place(t, &text, &candidates) {
            draw_label(img, t, at, &text, palette::FREESPACE, palette::INK);
        }
    }
}

// ---------------------------------------------------------------------------------------
// contact sheet
// ---------------------------------------------------------------------------------------

/// One picture of a contact sheet with its title.
#[derive(Debug, Clone, Copy)]
pub struct Panel<'a> {
    /// drawn above the picture
    pub title: &'a str,
    /// the picture
    pub image: &'a RgbImage,
}

/// How [`contact_sheet`] lays its panels out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SheetStyle {
    /// panels go left to right and wrap before a row grows wider than this, pixels
    /// (default 2200; a wider panel gets a row of its own)
    pub max_width_px: u32,
    /// space round and between panels, pixels (default 16)
    pub gap_px: u32,
    /// font scale of the panel titles, 1..=[`MAX_FONT_SCALE`]; the sheet's title is one
    /// step larger (default 2)
    pub font_scale: u32,
}

impl Default for SheetStyle {
    fn default() -> Self {
        Self {
            max_width_px: 2200,
            gap_px: 16,
            font_scale: 2,
        }
    }
}

/// Composes already drawn pictures (for example the left image, the disparity colour
/// map, [`front_view`], [`side_view`] and [`distance_map_view`]) into one sheet: a title
/// line (none when `title` is empty), then the panels in rows, in order, each with its
/// title above it, on a light grey background.
pub fn contact_sheet(
    title: &str,
    panels: &[Panel<'_>],
    style: &SheetStyle,
) -> Result<RgbImage, PictureError> {
    bounded("sheet.font_scale", style.font_scale, 1, MAX_FONT_SCALE - 1)?;
    bounded(
        "sheet.max_width_px",
        style.max_width_px,
        1,
        MAX_PICTURE_SIDE_PX,
    )?;
    bounded("sheet.gap_px", style.gap_px, 0, 1024)?;
    if panels.is_empty() {
        return Err(PictureError::NoPanels);
    }
    for (index, p) in panels.iter().enumerate() {
        if p.image.width() == 0 || p.image.height() == 0 {
            return Err(PictureError::EmptyPanel {
                index,
                title: p.title.to_owned(),
                width_px: p.image.width(),
                height_px: p.image.height(),
            });
        }
    }
    let t = Type {
        scale: style.font_scale,
    };
    let big = Type {
        scale: style.font_scale + 1,
    };
    let gap = i64::from(style.gap_px);
    let title_h = t.line_h() + 6;
    let head = if title.is_empty() {
        0
    } else {
        big.line_h() + gap
    };
    // shelves: (first panel, end, height)
    let mut rows: Vec<(usize, usize, i64)> = Vec::new();
    let mut start = 0;
    let mut row_w = gap;
    let mut sheet_w = gap;
    for (i, p) in panels.iter().enumerate() {
        let w = i64::from(p.image.width()) + gap;
        if i > start && row_w + w > i64::from(style.max_width_px) {
            rows.push((start, i, 0));
            start = i;
            row_w = gap;
        }
        row_w += w;
        sheet_w = sheet_w.max(row_w);
    }
    rows.push((start, panels.len(), 0));
    for row in &mut rows {
        row.2 = panels[row.0..row.1]
            .iter()
            .map(|p| i64::from(p.image.height()))
            .max()
            .unwrap_or(0)
            + title_h;
    }
    let sheet_h = gap + head + rows.iter().map(|r| r.2 + gap).sum::<i64>();
    let sheet_w = sheet_w.max(gap * 2 + big.width(title));
    let max = i64::from(MAX_PICTURE_SIDE_PX);
    if sheet_w > max || sheet_h > max {
        return Err(PictureError::ImageSize {
            what: "contact sheet",
            width_px: sheet_w as u64,
            height_px: sheet_h as u64,
        });
    }
    let mut img = RgbImage::from_pixel(sheet_w as u32, sheet_h as u32, palette::SHEET);
    if !title.is_empty() {
        font::draw_text(&mut img, gap, gap, title, big.scale, palette::INK);
    }
    let mut y = gap + head;
    for &(a, b, h) in &rows {
        let mut x = gap;
        for p in &panels[a..b] {
            font::draw_text(&mut img, x, y, p.title, t.scale, palette::INK);
            // offsets are within the sheet by construction
            image::imageops::replace(&mut img, p.image, x, y + title_h);
            x += i64::from(p.image.width()) + gap;
        }
        y += h + gap;
    }
    Ok(img)
}

#[cfg(test)]
mod tests;
