//! Freespace mapping: disparity to 3D points, the 2D distance map and the freespaces
//! (`algorithms.md` sections 2, 3 and 4; thesis 3.3.2-3.3.4). No IPC and no clock: the
//! service around it fills the message header.
//!
//! Per frame, [`Mapper::process_into`]:
//! 1. turns every valid disparity into a point in the camera frame
//!    (`Z = f B / d, X = (u - cx) Z / f, Y = (v - cy) Z / f`), then
//!    `point_in_base = base_from_camera * point_in_camera`, with
//!    `sigma_Z = Z^2 sigma_d / (f B)`; drops `d <= 0`, invalid codes and `Z > max_range_m`;
//! 2. optionally fits the floor plane (least squares, seeded round the nominal floor) and
//!    measures heights from it;
//! 3. classifies each point by its height: floor, obstacle (up to the chair height h),
//!    overhead, drop-off (below the floor band, which widens with the point's height
//!    error far away); a ray that passes below the floor where it
//!    should have met it, near enough to be resolved, marks the floor cell where it should
//!    have landed as missing floor (a step down);
//! 4. fills the top-down grid (`ipc_types::cell` codes) and the polar range scan;
//! 5. finds the freespaces: gaps between neighbouring clusters of standing obstacles in
//!    the scan within the look-ahead h_obs. Width is the distance between the two closest
//!    ("inner") edge points of the clusters, height the lowest point over the gap's
//!    corridor that is not floor and not standing obstacle. A gap lower than h is an
//!    obstacle in the grid and the scan (thesis fig. 3.26) and is still reported. A pair
//!    of edges whose mouth the scan sees behind standing obstacles (most bins between
//!    their bearings hold one nearer than the mouth) is no gap: a box hiding where it
//!    meets the wall behind it.
//!
//! Frames follow REP 103: `base` x forward, y left, z up; camera optical z forward, x right,
//! y down. Grid: row r spans `x in [grid_origin_x_m + r c, grid_origin_x_m + (r + 1) c)`,
//! column k spans `y in (grid_origin_y_m - (k + 1) c, grid_origin_y_m - k c]` (columns from
//! the left). Polar bin i spans angles `[polar_start_rad + i b, polar_start_rad + (i + 1) b)`
//! (left positive), ranges measured horizontally from the base origin.
//!
//! Every buffer is allocated in [`Mapper::new`]; nothing is allocated per frame.

mod config;
mod mapper;
pub mod pictures;
mod scan_csv;
mod seen;
pub mod service;

pub use config::MappingConfig;
pub use mapper::Mapper;
pub use scan_csv::write_urg_csv;
pub use seen::DisparitySearch;

use ipc_types::StereoGeometry;

/// Errors of the mapping stage. Every variant carries the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingError {
    /// The configuration text is not valid TOML for [`MappingConfig`] (or has unknown keys).
    #[error("{origin}: {message}")]
    ConfigParse {
        /// where the text came from
        origin: String,
        /// the parser's message, with line and column
        message: String,
    },
    /// The configuration has problems (every one listed).
    #[error("invalid mapping configuration: {}", problems.join("; "))]
    InvalidConfig {
        /// one line per problem, naming the field and value
        problems: Vec<String>,
    },
    /// The image size given to [`Mapper::new`] is zero or too large.
    #[error("image size {width_px}x{height_px} must be within 1..={max} per side")]
    ImageSize {
        /// width, pixels
        width_px: u32,
        /// height, pixels
        height_px: u32,
        /// largest side accepted
        max: u32,
    },
    /// A frame's size differs from the size the mapper was built for.
    #[error("frame is {found_width_px}x{found_height_px}, the mapper was built for {width_px}x{height_px}")]
    FrameSize {
        /// width of the frame, pixels
        found_width_px: u32,
        /// height of the frame, pixels
        found_height_px: u32,
        /// width the mapper expects, pixels
        width_px: u32,
        /// height the mapper expects, pixels
        height_px: u32,
    },
    /// The disparity slice does not hold `width * height` values.
    #[error("disparity has {found} values, {width_px}x{height_px} needs {expected}")]
    DisparityLength {
        /// values in the slice
        found: usize,
        /// values the size implies
        expected: usize,
        /// width, pixels
        width_px: u32,
        /// height, pixels
        height_px: u32,
    },
    /// A geometry field is not finite or outside what a stereo camera can have.
    #[error("geometry {field} = {value} is not usable (must be in [{min}, {max}])")]
    Geometry {
        /// field name
        field: &'static str,
        /// the value
        value: f32,
        /// the smallest usable value
        min: f32,
        /// the largest usable value
        max: f32,
    },
}

/// The disparity samples of one frame.
#[derive(Debug, Clone, Copy)]
pub enum DisparityData<'a> {
    /// u16 fixed point with `ipc_types::DISPARITY_FRACTION_BITS` fractional bits,
    /// `ipc_types::DISPARITY_INVALID` invalid (the wire encoding)
    Q4(&'a [u16]),
    /// pixels; invalid is +inf or NaN (the PFM convention)
    F32(&'a [f32]),
}

/// One disparity frame, row-major, with the rectified left camera's geometry.
#[derive(Debug, Clone, Copy)]
pub struct DisparityView<'a> {
    /// the samples
    pub data: DisparityData<'a>,
    /// width, pixels
    pub width_px: u32,
    /// height, pixels
    pub height_px: u32,
    /// focal lengths, principal point, baseline (as in `ipc_types::DisparityFrameHeader`)
    pub geometry: StereoGeometry,
    /// what the matcher searched (range and mask), so the mapping knows where it could
    /// have measured the floor at all; `None` (ground truth): every pixel, every depth
    pub search: Option<DisparitySearch>,
}

impl<'a> DisparityView<'a> {
    /// A view of wire-encoded (u16 Q4) disparities.
    pub fn q4(data: &'a [u16], width_px: u32, height_px: u32, geometry: StereoGeometry) -> Self {
        Self {
            data: DisparityData::Q4(data),
            width_px,
            height_px,
            geometry,
            search: None,
        }
    }

    /// A view of f32 disparities (+inf invalid).
    pub fn f32(data: &'a [f32], width_px: u32, height_px: u32, geometry: StereoGeometry) -> Self {
        Self {
            data: DisparityData::F32(data),
            width_px,
            height_px,
            geometry,
            search: None,
        }
    }

    /// The same view, made by a matcher that searched `search`.
    pub fn with_search(self, search: DisparitySearch) -> Self {
        Self {
            search: Some(search),
            ..self
        }
    }

    /// The disparity at pixel (u, v), pixels; `None` where it is invalid or outside.
    fn disparity_px(&self, u: usize, v: usize) -> Option<f32> {
        let w = self.width_px as usize;
        if u >= w || v >= self.height_px as usize {
            return None;
        }
        let i = v * w + u;
        let d = match self.data {
            DisparityData::Q4(d) => {
                let c = *d.get(i)?;
                if c == ipc_types::DISPARITY_INVALID {
                    return None;
                }
                f32::from(c) / (1u32 << ipc_types::DISPARITY_FRACTION_BITS) as f32
            }
            DisparityData::F32(d) => *d.get(i)?,
        };
        // NaN, +inf and d <= 0 are all invalid
        (d > 0.0 && d < f32::INFINITY).then_some(d)
    }

    fn len(&self) -> usize {
        match self.data {
            DisparityData::Q4(d) => d.len(),
            DisparityData::F32(d) => d.len(),
        }
    }
}

/// What a point is, by its height above the floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointClass {
    /// within the floor band
    #[default]
    Floor,
    /// above the floor band, up to the chair height h
    Obstacle,
    /// above the chair height (passable under)
    Overhead,
    /// below the floor band (a step down)
    DropOff,
}

/// One point of the frame's point map.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClassifiedPoint {
    /// the point in `base`, metres
    pub point_in_base: nalgebra::Point3<f32>,
    /// height above the floor (the fitted plane when there is one), metres
    pub height_m: f32,
    /// depth along the optical axis Z, metres
    pub depth_m: f32,
    /// one-sigma depth uncertainty `Z^2 sigma_d / (f B)`, metres
    pub sigma_z_m: f32,
    /// the class by height
    pub class: PointClass,
}

/// The floor plane heights are measured from: `height = normal . p - offset_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    /// unit normal in `base`, pointing up
    pub normal: [f32; 3],
    /// signed distance of the plane from the base origin along the normal, metres
    pub offset_m: f32,
    /// floor points the plane was fitted to (0 for the nominal floor)
    pub inliers: u32,
}

impl GroundPlane {
    /// The nominal floor z = 0.
    pub const NOMINAL: Self = Self {
        normal: [0.0, 0.0, 1.0],
        offset_m: 0.0,
        inliers: 0,
    };

    /// Height of `p` above the plane, metres.
    pub fn height_m(&self, p: [f32; 3]) -> f32 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] - self.offset_m
    }

    /// Tilt of the plane from the nominal floor, radians.
    pub fn tilt_rad(&self) -> f32 {
        self.normal[2].clamp(-1.0, 1.0).acos()
    }
}

/// What one frame gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameStats {
    /// points made (valid disparity, within range)
    pub points: u32,
    /// pixels with an invalid or non-positive disparity
    pub invalid_px: u32,
    /// pixels whose depth is beyond `max_range_m`
    pub too_far_px: u32,
    /// pixels dropped as the background fringe of a depth edge (`fringe_px`)
    pub fringe_px: u32,
    /// points by class
    pub floor_points: u32,
    /// points by class
    pub obstacle_points: u32,
    /// points by class
    pub overhead_points: u32,
    /// points by class
    pub drop_off_points: u32,
    /// the floor heights were measured from
    pub ground_plane: GroundPlane,
    /// true when `ground_plane` was fitted in this frame (false: nominal floor)
    pub ground_plane_fitted: bool,
    /// freespaces found before the cut to `MAX_FREESPACES`
    pub freespaces_found: u32,
    /// grid cells whose floor the camera can see from here ([`ipc_types::cell`] codes
    /// other than `OUT_OF_VIEW`)
    pub cells_in_view: u32,
    /// of them, cells with nothing seen in them (`UNKNOWN`)
    pub cells_unknown: u32,
    /// gaps between obstacles refused because no floor was seen through them
    pub gaps_without_floor: u32,
    /// freespaces whose height was cut to where the rays through the mouth see nothing
    pub heights_cut_by_unseen: u32,
}
