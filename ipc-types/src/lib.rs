//! Freespace messages: everything that crosses shared memory between the processes.
//!
//! Every payload is `#[repr(C)]`, derives [`ZeroCopySend`], carries an explicit, versioned
//! `type_name`, and has a compile-time size and alignment check, so a binary built from a
//! different revision of this crate is rejected by iceoryx2 (`IncompatibleTypes`) instead of
//! misreading memory. Every message starts with the common [`Header`].
//!
//! Large frames (`stereo/frame`, `stereo/disparity`) are slices (`[u8]`, `[u16]`) with a
//! user header, allocated `Static`ally at the exact frame size and written in place into the
//! loaned sample.
//!
//! Every message has a `validate` function that the consuming stage calls on every sample:
//! it checks sizes, ranges and NaNs and returns a [`MessageError`] naming the field and the
//! value. A stage skips a sample that fails and keeps running.
//!
//! Topic names, service sizes ("QoS") and the safety deadlines live here as constants, so
//! every process agrees on them.

use iceoryx2::prelude::ZeroCopySend;

pub mod topics;

pub use topics::*;

/// Wire protocol version. Bump it whenever a layout in this crate changes; the `type_name`s
/// carry it too, so mismatched binaries fail at service open.
pub const PROTOCOL_VERSION: u32 = 3;

/// A message failed validation. Every variant names the field and the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MessageError {
    /// The header's protocol version is not ours.
    #[error("protocol version {found}, expected {expected}")]
    ProtocolVersion {
        /// version in the message
        found: u32,
        /// version this binary speaks
        expected: u32,
    },
    /// `stamp_ns` is zero or `source_stamp_ns` is after `stamp_ns`.
    #[error("bad stamps: stamp_ns {stamp_ns}, source_stamp_ns {source_stamp_ns}")]
    Stamps {
        /// creation stamp
        stamp_ns: u64,
        /// stamp of the camera frame this message derives from
        source_stamp_ns: u64,
    },
    /// A float field is NaN or infinite.
    #[error("{field} is not finite: {value}")]
    NotFinite {
        /// field name
        field: &'static str,
        /// the value
        value: f32,
    },
    /// A numeric field lies outside its allowed range.
    #[error("{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// field name
        field: &'static str,
        /// the value
        value: f64,
        /// lower bound (inclusive)
        min: f64,
        /// upper bound (inclusive)
        max: f64,
    },
    /// An enum-coded field holds an unknown code.
    #[error("{field} has unknown code {value}")]
    UnknownCode {
        /// field name
        field: &'static str,
        /// the code
        value: u32,
    },
    /// The slice payload length does not match the header.
    #[error("payload has {found} elements, the header implies {expected}")]
    PayloadLength {
        /// elements in the payload
        found: usize,
        /// elements the header's geometry implies
        expected: usize,
    },
    /// A fixed-size string is not UTF-8 or not NUL-terminated within its capacity.
    #[error("{field} is not a valid name")]
    BadName {
        /// field name
        field: &'static str,
    },
}

fn finite(field: &'static str, value: f32) -> Result<(), MessageError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(MessageError::NotFinite { field, value })
    }
}

fn in_range(field: &'static str, value: f32, min: f32, max: f32) -> Result<(), MessageError> {
    finite(field, value)?;
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(MessageError::OutOfRange {
            field,
            value: f64::from(value),
            min: f64::from(min),
            max: f64::from(max),
        })
    }
}

fn in_range_u32(field: &'static str, value: u32, min: u32, max: u32) -> Result<(), MessageError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(MessageError::OutOfRange {
            field,
            value: f64::from(value),
            min: f64::from(min),
            max: f64::from(max),
        })
    }
}

/// Checks at compile time that a message has the size and alignment the wire layout expects.
macro_rules! assert_layout {
    ($t:ty, size = $size:expr, align = $align:expr) => {
        const _: () = assert!(
            core::mem::size_of::<$t>() == $size,
            "size changed: bump PROTOCOL_VERSION"
        );
        const _: () = assert!(
            core::mem::align_of::<$t>() == $align,
            "alignment changed: bump PROTOCOL_VERSION"
        );
    };
}

// ---------------------------------------------------------------------------------------------
// Header
// ---------------------------------------------------------------------------------------------

/// The common header of every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("freespace.v3.Header")]
#[repr(C)]
pub struct Header {
    /// [`PROTOCOL_VERSION`] of the writer.
    pub protocol_version: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Per-publisher sequence number, starting at 0 and advancing by one per message.
    pub seq: u64,
    /// CLOCK_MONOTONIC nanoseconds when this message was created.
    pub stamp_ns: u64,
    /// CLOCK_MONOTONIC nanoseconds of the camera frame this message derives from (equal to
    /// `stamp_ns` for the frame itself; 0 for messages that derive from no frame).
    pub source_stamp_ns: u64,
}
assert_layout!(Header, size = 32, align = 8);

impl Header {
    /// A header of the current protocol version.
    pub fn new(seq: u64, stamp_ns: u64, source_stamp_ns: u64) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            reserved: 0,
            seq,
            stamp_ns,
            source_stamp_ns,
        }
    }

    /// Version and stamp checks common to every message.
    pub fn validate(&self) -> Result<(), MessageError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(MessageError::ProtocolVersion {
                found: self.protocol_version,
                expected: PROTOCOL_VERSION,
            });
        }
        if self.stamp_ns == 0 || self.source_stamp_ns > self.stamp_ns {
            return Err(MessageError::Stamps {
                stamp_ns: self.stamp_ns,
                source_stamp_ns: self.source_stamp_ns,
            });
        }
        Ok(())
    }

    /// Age of the message at `now_ns`, saturating at zero for stamps from the future.
    pub fn age_ns(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.stamp_ns)
    }

    /// Age of the source camera frame at `now_ns`. `u64::MAX` when there is no source frame.
    pub fn source_age_ns(&self, now_ns: u64) -> u64 {
        if self.source_stamp_ns == 0 {
            u64::MAX
        } else {
            now_ns.saturating_sub(self.source_stamp_ns)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Fixed-size names
// ---------------------------------------------------------------------------------------------

/// Capacity of a service name, in bytes (NUL padded).
pub const NAME_CAPACITY: usize = 32;

/// Writes `name` into a NUL-padded fixed buffer, cutting it at a character boundary.
pub fn encode_name<const N: usize>(name: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = name.len().min(N.saturating_sub(1));
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&name.as_bytes()[..end]);
    out
}

/// Reads a NUL-padded fixed buffer back into a `&str`.
pub fn decode_name<'a>(field: &'static str, raw: &'a [u8]) -> Result<&'a str, MessageError> {
    let end = raw
        .iter()
        .position(|&b| b == 0)
        .ok_or(MessageError::BadName { field })?;
    core::str::from_utf8(&raw[..end]).map_err(|_| MessageError::BadName { field })
}

// ---------------------------------------------------------------------------------------------
// stereo/frame
// ---------------------------------------------------------------------------------------------

/// Pinhole intrinsics of the rectified left camera and the stereo baseline.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.StereoGeometry")]
#[repr(C)]
pub struct StereoGeometry {
    /// focal length along x, pixels
    pub fx_px: f32,
    /// focal length along y, pixels
    pub fy_px: f32,
    /// principal point x, pixels
    pub cx_px: f32,
    /// principal point y, pixels
    pub cy_px: f32,
    /// distance between the camera centres, metres
    pub baseline_m: f32,
    /// reserved, zero
    pub reserved: u32,
}
assert_layout!(StereoGeometry, size = 24, align = 4);

impl StereoGeometry {
    /// Finite, positive focal lengths and baseline; principal point inside the image.
    pub fn validate(&self, width_px: u32, height_px: u32) -> Result<(), MessageError> {
        in_range("fx_px", self.fx_px, 1.0, 1.0e5)?;
        in_range("fy_px", self.fy_px, 1.0, 1.0e5)?;
        in_range("cx_px", self.cx_px, 0.0, width_px as f32)?;
        in_range("cy_px", self.cy_px, 0.0, height_px as f32)?;
        in_range("baseline_m", self.baseline_m, 1.0e-3, 10.0)
    }
}

/// Pixel format code of [`StereoFrameHeader::pixel_format`]: 8-bit RGB, interleaved.
pub const PIXEL_FORMAT_RGB8: u32 = 1;

/// Largest accepted image side, pixels.
pub const MAX_IMAGE_SIDE_PX: u32 = 4096;

/// User header of `stereo/frame`. The payload is one `[u8]` slice: the left image's rows,
/// then the right image's rows, each `width_px * 3` bytes of RGB8.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.StereoFrameHeader")]
#[repr(C)]
pub struct StereoFrameHeader {
    /// common header; `source_stamp_ns == stamp_ns` = the capture time
    pub header: Header,
    /// image width, pixels
    pub width_px: u32,
    /// image height, pixels
    pub height_px: u32,
    /// [`PIXEL_FORMAT_RGB8`]
    pub pixel_format: u32,
    /// 1 when the pair is rectified (every consumer expects rectified images)
    pub rectified: u32,
    /// geometry of the rectified pair
    pub geometry: StereoGeometry,
    /// 1 when `pose_in_world` holds the pose the sim rendered from
    pub has_pose: u32,
    /// sim only: x, y (metres) and yaw (radians) of the chair base in the world
    pub pose_in_world: [f32; 3],
}
assert_layout!(StereoFrameHeader, size = 88, align = 8);

impl StereoFrameHeader {
    /// Bytes of one image of the pair. Saturates at `usize::MAX` for a garbage header (sides
    /// up to `u32::MAX`), which [`Self::validate`] rejects by its sides.
    pub fn image_bytes(&self) -> usize {
        (self.width_px as usize)
            .saturating_mul(self.height_px as usize)
            .saturating_mul(3)
    }

    /// Bytes of the whole payload (both images); saturating like [`Self::image_bytes`].
    pub fn payload_bytes(&self) -> usize {
        self.image_bytes().saturating_mul(2)
    }

    /// Validates the header and the length of its payload.
    pub fn validate(&self, payload_len: usize) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range_u32("width_px", self.width_px, 8, MAX_IMAGE_SIDE_PX)?;
        in_range_u32("height_px", self.height_px, 8, MAX_IMAGE_SIDE_PX)?;
        if self.pixel_format != PIXEL_FORMAT_RGB8 {
            return Err(MessageError::UnknownCode {
                field: "pixel_format",
                value: self.pixel_format,
            });
        }
        in_range_u32("rectified", self.rectified, 0, 1)?;
        in_range_u32("has_pose", self.has_pose, 0, 1)?;
        self.geometry.validate(self.width_px, self.height_px)?;
        if self.has_pose == 1 {
            finite("pose_in_world.x", self.pose_in_world[0])?;
            finite("pose_in_world.y", self.pose_in_world[1])?;
            finite("pose_in_world.yaw", self.pose_in_world[2])?;
        }
        if payload_len != self.payload_bytes() {
            return Err(MessageError::PayloadLength {
                found: payload_len,
                expected: self.payload_bytes(),
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// stereo/disparity
// ---------------------------------------------------------------------------------------------

/// Disparity encoding: u16 fixed point with [`DISPARITY_FRACTION_BITS`] fractional bits.
pub const DISPARITY_ENCODING_U16_Q4: u32 = 1;
/// Fractional bits of the u16 disparity encoding.
pub const DISPARITY_FRACTION_BITS: u32 = 4;
/// The u16 code of an invalid disparity.
pub const DISPARITY_INVALID: u16 = u16::MAX;

/// User header of `stereo/disparity`; the payload is `width_px * height_px` u16 values.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.DisparityFrameHeader")]
#[repr(C)]
pub struct DisparityFrameHeader {
    /// common header; `source_stamp_ns` = the stereo frame's capture stamp
    pub header: Header,
    /// width, pixels
    pub width_px: u32,
    /// height, pixels
    pub height_px: u32,
    /// [`DISPARITY_ENCODING_U16_Q4`]
    pub encoding: u32,
    /// smallest disparity searched, pixels
    pub min_disparity_px: u32,
    /// number of disparities searched
    pub num_disparities: u32,
    /// the matcher's mask size M, pixels (odd; 0 when unknown): within `M / 2` of the
    /// image's border it measures nothing
    pub block_px: u32,
    /// rectified geometry of the left camera
    pub geometry: StereoGeometry,
}
assert_layout!(DisparityFrameHeader, size = 80, align = 8);

impl DisparityFrameHeader {
    /// Validates the header and the length of its payload (in u16 elements).
    pub fn validate(&self, payload_len: usize) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range_u32("width_px", self.width_px, 8, MAX_IMAGE_SIDE_PX)?;
        in_range_u32("height_px", self.height_px, 8, MAX_IMAGE_SIDE_PX)?;
        if self.encoding != DISPARITY_ENCODING_U16_Q4 {
            return Err(MessageError::UnknownCode {
                field: "encoding",
                value: self.encoding,
            });
        }
        in_range_u32("num_disparities", self.num_disparities, 1, 1024)?;
        in_range_u32("min_disparity_px", self.min_disparity_px, 0, 1024)?;
        in_range_u32("block_px", self.block_px, 0, 255)?;
        self.geometry.validate(self.width_px, self.height_px)?;
        let expected = self.width_px as usize * self.height_px as usize;
        if payload_len != expected {
            return Err(MessageError::PayloadLength {
                found: payload_len,
                expected,
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// map/distance
// ---------------------------------------------------------------------------------------------

/// Bins of the polar range scan (0.5 deg each: 128 deg of field of view).
pub const POLAR_BINS: usize = 256;
/// Rows of the top-down grid (forward, 5 cm cells: 6 m).
pub const GRID_ROWS: usize = 120;
/// Columns of the top-down grid (lateral, 5 cm cells: 4 m).
pub const GRID_COLS: usize = 80;
/// Most freespaces one distance map carries.
pub const MAX_FREESPACES: usize = 8;

/// Grid cell codes. A cell is an obstacle, a drop-off or overhead by the points in it, free
/// when floor was seen in it, and otherwise either unknown (the camera could have seen its
/// floor and did not: something unseen may stand there) or out of view (the camera cannot
/// see its floor at all: outside the image, nearer than the matcher resolves, or farther
/// than the mapping trusts). Neither of the last two is free.
pub mod cell {
    /// in view, nothing seen in the cell
    pub const UNKNOWN: u8 = 0;
    /// floor seen, no obstacle
    pub const FREE: u8 = 1;
    /// an obstacle between the floor and the chair height
    pub const OBSTACLE: u8 = 2;
    /// only points above the chair height (passable under)
    pub const OVERHEAD: u8 = 3;
    /// floor missing or below the floor (a step down)
    pub const DROP_OFF: u8 = 4;
    /// nothing seen, and the camera cannot see the cell's floor from where it is
    pub const OUT_OF_VIEW: u8 = 5;
}

/// One freespace (a gap the chair might pass through), in the `base` frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.Freespace")]
#[repr(C)]
pub struct Freespace {
    /// gap width, metres
    pub width_m: f32,
    /// clear height over the gap (lowest overhead point), metres; `f32::MAX` when open
    pub height_m: f32,
    /// gap centre x in `base`, metres
    pub centre_x_m: f32,
    /// gap centre y in `base`, metres
    pub centre_y_m: f32,
    /// heading from the base origin to the gap centre, radians (left positive)
    pub heading_rad: f32,
    /// distance to the mouth of the gap, metres
    pub distance_m: f32,
    /// one-sigma uncertainty of the width, metres
    pub width_sigma_m: f32,
    /// one-sigma uncertainty of the height, metres
    pub height_sigma_m: f32,
}
assert_layout!(Freespace, size = 32, align = 4);

impl Freespace {
    fn validate(&self) -> Result<(), MessageError> {
        in_range("freespace.width_m", self.width_m, 0.0, 100.0)?;
        if self.height_m != f32::MAX {
            in_range("freespace.height_m", self.height_m, 0.0, 100.0)?;
        }
        finite("freespace.centre_x_m", self.centre_x_m)?;
        finite("freespace.centre_y_m", self.centre_y_m)?;
        in_range("freespace.heading_rad", self.heading_rad, -4.0, 4.0)?;
        in_range("freespace.distance_m", self.distance_m, 0.0, 100.0)?;
        in_range("freespace.width_sigma_m", self.width_sigma_m, 0.0, 100.0)?;
        in_range("freespace.height_sigma_m", self.height_sigma_m, 0.0, 100.0)
    }
}

/// `map/distance`: the 2D distance map (polar scan and top-down grid) with its freespaces.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("freespace.v3.DistanceMap")]
#[repr(C)]
pub struct DistanceMap {
    /// common header; `source_stamp_ns` = the capture stamp of the frame
    pub header: Header,
    /// angle of the first polar bin's right edge in `base`, radians; bins run leftward
    pub polar_start_rad: f32,
    /// width of one polar bin, radians
    pub polar_bin_rad: f32,
    /// range to the nearest obstacle per bin, metres; `f32::INFINITY` when none seen
    pub polar_range_m: [f32; POLAR_BINS],
    /// range per bin at which the camera's view of the floor begins (nearer, the floor is
    /// below the image or nearer than the matcher resolves), metres; `f32::INFINITY` when
    /// the bin's floor is nowhere in view
    pub polar_view_m: [f32; POLAR_BINS],
    /// range per bin up to which floor was seen, from where the view begins, without a gap
    /// an obstacle could hide in, metres; 0 when none was
    pub polar_floor_m: [f32; POLAR_BINS],
    /// range per bin at which the unknown begins: where the seen floor ends inside the
    /// view with neither an obstacle nor the edge of the view ending it (a surface no
    /// disparity was measured on stands there, or beyond), metres. 0 when the floor where
    /// the view begins is not seen (something unseen may stand anywhere from the chair
    /// on); `f32::INFINITY` when nothing along the bin is unknown (floor seen up to an
    /// obstacle or to the end of the view, or the bin out of view)
    pub polar_unknown_m: [f32; POLAR_BINS],
    /// grid cell side, metres
    pub grid_cell_m: f32,
    /// x in `base` of the grid's first row, metres
    pub grid_origin_x_m: f32,
    /// y in `base` of the grid's first column, metres (the leftmost)
    pub grid_origin_y_m: f32,
    /// number of valid entries in `freespaces`
    pub freespace_count: u32,
    /// cell codes ([`cell`]), row-major, rows forward, columns from left to right
    pub grid: [u8; GRID_ROWS * GRID_COLS],
    /// the freespaces, nearest first
    pub freespaces: [Freespace; MAX_FREESPACES],
}
assert_layout!(
    DistanceMap,
    size = 32 + 8 + 4 * POLAR_BINS * 4 + 16 + GRID_ROWS * GRID_COLS + MAX_FREESPACES * 32,
    align = 8
);

impl Default for DistanceMap {
    fn default() -> Self {
        Self {
            header: Header::default(),
            polar_start_rad: 0.0,
            polar_bin_rad: 0.0,
            polar_range_m: [f32::INFINITY; POLAR_BINS],
            polar_view_m: [f32::INFINITY; POLAR_BINS],
            polar_floor_m: [0.0; POLAR_BINS],
            polar_unknown_m: [f32::INFINITY; POLAR_BINS],
            grid_cell_m: 0.05,
            grid_origin_x_m: 0.0,
            grid_origin_y_m: 0.0,
            freespace_count: 0,
            grid: [cell::UNKNOWN; GRID_ROWS * GRID_COLS],
            freespaces: [Freespace::default(); MAX_FREESPACES],
        }
    }
}

impl DistanceMap {
    /// The share of the grid cells in view (every code but `OUT_OF_VIEW`) that are unknown
    /// (in view, nothing seen); `None` when no cell is in view.
    pub fn unknown_share(&self) -> Option<f64> {
        let (mut in_view, mut unknown) = (0u32, 0u32);
        for &c in &self.grid {
            in_view += u32::from(c != cell::OUT_OF_VIEW);
            unknown += u32::from(c == cell::UNKNOWN);
        }
        (in_view > 0).then(|| f64::from(unknown) / f64::from(in_view))
    }

    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        finite("polar_start_rad", self.polar_start_rad)?;
        in_range("polar_bin_rad", self.polar_bin_rad, 1.0e-4, 0.1)?;
        for (field, ranges) in [
            ("polar_range_m", &self.polar_range_m),
            ("polar_view_m", &self.polar_view_m),
            ("polar_unknown_m", &self.polar_unknown_m),
        ] {
            // +inf is a range ("none"); NaN is not, nor a negative one
            if let Some(&r) = ranges.iter().find(|r| r.is_nan()) {
                return Err(MessageError::NotFinite { field, value: r });
            }
            if let Some(&r) = ranges.iter().find(|r| **r < 0.0) {
                return Err(MessageError::OutOfRange {
                    field,
                    value: f64::from(r),
                    min: 0.0,
                    max: f64::INFINITY,
                });
            }
        }
        if let Some(&r) = self.polar_floor_m.iter().find(|r| !r.is_finite()) {
            return Err(MessageError::NotFinite {
                field: "polar_floor_m",
                value: r,
            });
        }
        if let Some(&r) = self.polar_floor_m.iter().find(|r| **r < 0.0) {
            return Err(MessageError::OutOfRange {
                field: "polar_floor_m",
                value: f64::from(r),
                min: 0.0,
                max: f64::INFINITY,
            });
        }
        in_range("grid_cell_m", self.grid_cell_m, 0.01, 1.0)?;
        finite("grid_origin_x_m", self.grid_origin_x_m)?;
        finite("grid_origin_y_m", self.grid_origin_y_m)?;
        in_range_u32(
            "freespace_count",
            self.freespace_count,
            0,
            MAX_FREESPACES as u32,
        )?;
        if let Some(&bad) = self.grid.iter().find(|&&c| c > cell::OUT_OF_VIEW) {
            return Err(MessageError::UnknownCode {
                field: "grid",
                value: u32::from(bad),
            });
        }
        self.freespaces[..self.freespace_count as usize]
            .iter()
            .try_for_each(Freespace::validate)
    }
}

// ---------------------------------------------------------------------------------------------
// map/local
// ---------------------------------------------------------------------------------------------

/// Side of the fused local map, cells (8 m at 5 cm).
pub const LOCAL_MAP_SIDE: usize = 160;

/// Cell codes of [`LocalMap`].
pub mod local_cell {
    /// no evidence either way (never seen, or in view and unseen)
    pub const UNKNOWN: u8 = 0;
    /// floor seen free
    pub const FREE: u8 = 1;
    /// free by a stated assumption only (the blind zone in front of floor seen, the
    /// start-up ring round the chair); never over evidence
    pub const ASSUMED_FREE: u8 = 2;
    /// an obstacle (standing, or hanging lower than the chair)
    pub const OCCUPIED: u8 = 3;
    /// a step down
    pub const DROP_OFF: u8 = 4;
    /// the largest code
    pub const MAX: u8 = DROP_OFF;
}

/// `map/local`: estimation's fused local map, the rolling occupancy grid around the chair
/// in the odometry frame that the planner drives on, one per distance map.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("freespace.v3.LocalMap")]
#[repr(C)]
pub struct LocalMap {
    /// common header; `source_stamp_ns` = the capture stamp of the distance map's frame
    pub header: Header,
    /// cell side, metres
    pub cell_m: f32,
    /// cells per side, [`LOCAL_MAP_SIDE`]
    pub side_cells: u32,
    /// odometry-frame x of the grid's first column's left edge, metres
    pub origin_x_m: f64,
    /// odometry-frame y of the grid's first row's lower edge, metres
    pub origin_y_m: f64,
    /// the chair's pose at the update: x of `base` in the odometry frame, metres
    pub pose_x_m: f64,
    /// y of `base` in the odometry frame, metres
    pub pose_y_m: f64,
    /// yaw of `base` in the odometry frame, radians
    pub pose_yaw_rad: f64,
    /// cell codes ([`local_cell`]), row-major: row 0 at the smallest y, columns from the
    /// smallest x
    pub cells: [u8; LOCAL_MAP_SIDE * LOCAL_MAP_SIDE],
}
assert_layout!(
    LocalMap,
    size = 32 + 8 + 40 + LOCAL_MAP_SIDE * LOCAL_MAP_SIDE,
    align = 8
);

impl Default for LocalMap {
    fn default() -> Self {
        Self {
            header: Header::default(),
            cell_m: 0.05,
            side_cells: LOCAL_MAP_SIDE as u32,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            pose_x_m: 0.0,
            pose_y_m: 0.0,
            pose_yaw_rad: 0.0,
            cells: [local_cell::UNKNOWN; LOCAL_MAP_SIDE * LOCAL_MAP_SIDE],
        }
    }
}

impl LocalMap {
    /// The code of the cell at odometry-frame `(x, y)`; `None` outside the grid.
    pub fn cell_at(&self, x_m: f64, y_m: f64) -> Option<u8> {
        let c = f64::from(self.cell_m);
        let col = ((x_m - self.origin_x_m) / c).floor();
        let row = ((y_m - self.origin_y_m) / c).floor();
        let n = LOCAL_MAP_SIDE as f64;
        (col >= 0.0 && row >= 0.0 && col < n && row < n)
            .then(|| self.cells[row as usize * LOCAL_MAP_SIDE + col as usize])
    }

    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range("cell_m", self.cell_m, 0.01, 1.0)?;
        in_range_u32(
            "side_cells",
            self.side_cells,
            LOCAL_MAP_SIDE as u32,
            LOCAL_MAP_SIDE as u32,
        )?;
        for (field, v) in [
            ("origin_x_m", self.origin_x_m),
            ("origin_y_m", self.origin_y_m),
            ("pose_x_m", self.pose_x_m),
            ("pose_y_m", self.pose_y_m),
            ("pose_yaw_rad", self.pose_yaw_rad),
        ] {
            if !v.is_finite() {
                return Err(MessageError::NotFinite {
                    field,
                    value: v as f32,
                });
            }
        }
        if let Some(&code) = self.cells.iter().find(|&&c| c > local_cell::MAX) {
            return Err(MessageError::UnknownCode {
                field: "cells",
                value: u32::from(code),
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// input/head
// ---------------------------------------------------------------------------------------------

/// Command window of a head angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum HeadWindow {
    /// under the neutral threshold: no command
    Neutral = 0,
    /// inside the command window: proportional command
    Command = 1,
    /// beyond the rejection threshold: ignored
    Rejected = 2,
}

/// Quality of the head-sensor stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum HeadQuality {
    /// fresh, in-range readings
    Good = 0,
    /// readings arrive but some were rejected (garbage, out of range)
    Degraded = 1,
    /// the stream is lost: no command may be taken from this message
    Lost = 2,
}

/// `input/head`: one head-movement sensor reading and the command it gives.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.HeadCommand")]
#[repr(C)]
pub struct HeadCommand {
    /// common header (`source_stamp_ns` 0: not derived from a frame)
    pub header: Header,
    /// raw sensor voltages: [pitch axis, roll axis], volts
    pub raw_voltage_v: [f32; 2],
    /// filtered head angles: [pitch (forward +), roll (left +)], radians
    pub angle_rad: [f32; 2],
    /// [`HeadWindow`] of the dominant axis
    pub window: u32,
    /// [`HeadQuality`]
    pub quality: u32,
    /// proportional forward command in [-1, 1]
    pub forward_cmd: f32,
    /// proportional turn command in [-1, 1], left positive
    pub turn_cmd: f32,
}
assert_layout!(HeadCommand, size = 64, align = 8);

impl HeadCommand {
    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range("raw_voltage_v[0]", self.raw_voltage_v[0], -1.0, 30.0)?;
        in_range("raw_voltage_v[1]", self.raw_voltage_v[1], -1.0, 30.0)?;
        in_range("angle_rad[0]", self.angle_rad[0], -3.2, 3.2)?;
        in_range("angle_rad[1]", self.angle_rad[1], -3.2, 3.2)?;
        in_range_u32("window", self.window, 0, 2)?;
        in_range_u32("quality", self.quality, 0, 2)?;
        in_range("forward_cmd", self.forward_cmd, -1.0, 1.0)?;
        in_range("turn_cmd", self.turn_cmd, -1.0, 1.0)
    }
}

// ---------------------------------------------------------------------------------------------
// control/drive
// ---------------------------------------------------------------------------------------------

/// Drive mode of a [`DriveCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum DriveMode {
    /// stop (speed and yaw rate are ignored)
    Stop = 0,
    /// the chair drives itself
    Auto = 1,
    /// the user drives by head movement
    User = 2,
}

impl DriveMode {
    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Stop),
            1 => Some(Self::Auto),
            2 => Some(Self::User),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Stop => "stop",
            Self::Auto => "auto",
            Self::User => "user",
        }
    }
}

/// Largest speed any message may carry, m/s (class 2 chair: 6.4 km/h).
pub const MAX_SPEED_MPS: f32 = 1.78;
/// Largest yaw rate any message may carry, rad/s.
pub const MAX_YAW_RATE_RADPS: f32 = 3.0;

/// `control/drive`: what estimation wants the chair to do.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.DriveCommand")]
#[repr(C)]
pub struct DriveCommand {
    /// common header; `source_stamp_ns` = capture stamp of the newest frame it used
    pub header: Header,
    /// [`DriveMode`]
    pub mode: u32,
    /// forward speed, m/s (negative: reverse)
    pub speed_mps: f32,
    /// yaw rate, rad/s, left positive
    pub yaw_rate_radps: f32,
    /// probability that the user wants control, [0, 1]
    pub p_user: f32,
    /// probability that the chosen freespace is passable, [0, 1]
    pub p_pass: f32,
    /// why this command (a [`DriveReason`] code)
    pub reason: u32,
    /// the chosen freespace's filtered width (posterior mean of its track), m; 0 when no
    /// freespace is chosen
    pub chosen_width_m: f32,
    /// the chosen freespace's filtered height (posterior mean), m; 0 when none is chosen
    pub chosen_height_m: f32,
    /// the chosen freespace's centre in `base` at the map's stamp, x forward, m (0: none)
    pub chosen_centre_x_m: f32,
    /// the same, y left, m (0: none)
    pub chosen_centre_y_m: f32,
}
assert_layout!(DriveCommand, size = 72, align = 8);

/// Why estimation chose a command (the `reason` of [`DriveCommand`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum DriveReason {
    /// heading for a passable freespace
    Freespace = 0,
    /// following the user's head command
    UserCommand = 1,
    /// no passable freespace
    NoPassableFreespace = 2,
    /// an obstacle nearer than the safe distance
    ObstacleTooClose = 3,
    /// inputs older than the staleness limit
    StaleInputs = 4,
    /// head stream lost in user mode
    HeadLost = 5,
    /// a scripted command (test fixtures)
    Scripted = 6,
    /// goal reached
    GoalReached = 7,
    /// the way ahead is not seen: the seen floor ends (a surface without texture, a dark
    /// or glaring region, the end of the matcher's range) nearer than the safe distance
    UnknownAhead = 8,
    /// no way forward the planner can take: turning in place to look, or backing up over
    /// floor seen free (bounded; the chair moves slowly)
    Recovering = 9,
    /// no way found after looking and backing up: stopped, the user is to take over
    NoWayFound = 10,
}

impl DriveReason {
    /// Every reason, in code order.
    pub const ALL: [DriveReason; 11] = [
        DriveReason::Freespace,
        DriveReason::UserCommand,
        DriveReason::NoPassableFreespace,
        DriveReason::ObstacleTooClose,
        DriveReason::StaleInputs,
        DriveReason::HeadLost,
        DriveReason::Scripted,
        DriveReason::GoalReached,
        DriveReason::UnknownAhead,
        DriveReason::Recovering,
        DriveReason::NoWayFound,
    ];

    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| *r as u32 == code)
    }

    /// snake_case name (as in the events log, the verdict and the status line).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Freespace => "freespace",
            Self::UserCommand => "user_command",
            Self::NoPassableFreespace => "no_passable_freespace",
            Self::ObstacleTooClose => "obstacle_too_close",
            Self::StaleInputs => "stale_inputs",
            Self::HeadLost => "head_lost",
            Self::Scripted => "scripted",
            Self::GoalReached => "goal_reached",
            Self::UnknownAhead => "unknown_ahead",
            Self::Recovering => "recovering",
            Self::NoWayFound => "no_way_found",
        }
    }
}

impl DriveCommand {
    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        if DriveMode::from_code(self.mode).is_none() {
            return Err(MessageError::UnknownCode {
                field: "mode",
                value: self.mode,
            });
        }
        in_range("speed_mps", self.speed_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
        in_range(
            "yaw_rate_radps",
            self.yaw_rate_radps,
            -MAX_YAW_RATE_RADPS,
            MAX_YAW_RATE_RADPS,
        )?;
        in_range("p_user", self.p_user, 0.0, 1.0)?;
        in_range("p_pass", self.p_pass, 0.0, 1.0)?;
        if DriveReason::from_code(self.reason).is_none() {
            return Err(MessageError::UnknownCode {
                field: "reason",
                value: self.reason,
            });
        }
        in_range("chosen_width_m", self.chosen_width_m, 0.0, 100.0)?;
        in_range("chosen_height_m", self.chosen_height_m, 0.0, 100.0)?;
        in_range("chosen_centre_x_m", self.chosen_centre_x_m, -1000.0, 1000.0)?;
        in_range("chosen_centre_y_m", self.chosen_centre_y_m, -1000.0, 1000.0)
    }
}

// ---------------------------------------------------------------------------------------------
// chair/state
// ---------------------------------------------------------------------------------------------

/// State of the actuator's safety gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum GateState {
    /// applying commands
    Driving = 0,
    /// ramping down to zero at the deceleration limit
    Stopping = 1,
    /// at rest, holding zero
    Stopped = 2,
}

impl GateState {
    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Driving),
            1 => Some(Self::Stopping),
            2 => Some(Self::Stopped),
            _ => None,
        }
    }

    /// Lower-case name (as in the events log).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Driving => "driving",
            Self::Stopping => "stopping",
            Self::Stopped => "stopped",
        }
    }
}

/// Why the actuator is not applying the command (the `stop_reason` of [`ChairState`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StopReason {
    /// not stopping
    None = 0,
    /// no command within the deadman period
    Deadman = 1,
    /// the command's source frame is older than the staleness limit
    StaleSource = 2,
    /// no fresh `system/health`
    HealthStale = 3,
    /// a required service is not running
    ServiceDown = 4,
    /// the command asked for a stop
    CommandedStop = 5,
    /// the command failed validation
    InvalidCommand = 6,
    /// the actuator is shutting down
    Shutdown = 7,
    /// no command received since start
    Startup = 8,
    /// the drive link failed (serial write error)
    DriverFault = 9,
    /// the actuator itself panicked: its last act was to put the drive in neutral, and the
    /// process is gone (the watchdog restarts it)
    ActuatorPanic = 10,
}

impl StopReason {
    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        use StopReason::*;
        [
            None,
            Deadman,
            StaleSource,
            HealthStale,
            ServiceDown,
            CommandedStop,
            InvalidCommand,
            Shutdown,
            Startup,
            DriverFault,
            ActuatorPanic,
        ]
        .into_iter()
        .find(|r| *r as u32 == code)
    }

    /// snake_case name (as in the events log).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Deadman => "deadman",
            Self::StaleSource => "stale_source",
            Self::HealthStale => "health_stale",
            Self::ServiceDown => "service_down",
            Self::CommandedStop => "commanded_stop",
            Self::InvalidCommand => "invalid_command",
            Self::Shutdown => "shutdown",
            Self::Startup => "startup",
            Self::DriverFault => "driver_fault",
            Self::ActuatorPanic => "actuator_panic",
        }
    }
}

/// `chair/state`: what the actuator applied, why it stops, and the odometry pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("freespace.v3.ChairState")]
#[repr(C)]
pub struct ChairState {
    /// common header; `source_stamp_ns` = source stamp of the command last applied
    pub header: Header,
    /// applied forward speed, m/s
    pub applied_speed_mps: f32,
    /// applied yaw rate, rad/s
    pub applied_yaw_rate_radps: f32,
    /// [`GateState`]
    pub gate_state: u32,
    /// [`StopReason`]
    pub stop_reason: u32,
    /// the [`DriveReason`] of the command last received (valid or not: `Startup` before
    /// the first, as [`DriveReason::StaleInputs`]); with `stop_reason` = `CommandedStop` it
    /// says why estimation asked for the stop (`unknown_ahead`, `obstacle_too_close`, ...)
    pub command_reason: u32,
    /// reserved, zero
    pub reserved: u32,
    /// odometry: x of `base` in the world (odometry) frame, metres
    pub x_m: f64,
    /// odometry: y of `base` in the world frame, metres
    pub y_m: f64,
    /// odometry: yaw of `base` in the world frame, radians
    pub yaw_rad: f64,
    /// `seq` of the command last applied (u64::MAX: none)
    pub applied_command_seq: u64,
    /// the service that is down when `stop_reason` is `ServiceDown`
    pub down_service: [u8; NAME_CAPACITY],
}
assert_layout!(ChairState, size = 32 + 16 + 8 + 32 + 32, align = 8);

impl ChairState {
    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range(
            "applied_speed_mps",
            self.applied_speed_mps,
            -MAX_SPEED_MPS,
            MAX_SPEED_MPS,
        )?;
        in_range(
            "applied_yaw_rate_radps",
            self.applied_yaw_rate_radps,
            -MAX_YAW_RATE_RADPS,
            MAX_YAW_RATE_RADPS,
        )?;
        if GateState::from_code(self.gate_state).is_none() {
            return Err(MessageError::UnknownCode {
                field: "gate_state",
                value: self.gate_state,
            });
        }
        if StopReason::from_code(self.stop_reason).is_none() {
            return Err(MessageError::UnknownCode {
                field: "stop_reason",
                value: self.stop_reason,
            });
        }
        if DriveReason::from_code(self.command_reason).is_none() {
            return Err(MessageError::UnknownCode {
                field: "command_reason",
                value: self.command_reason,
            });
        }
        for (field, v) in [
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("yaw_rad", self.yaw_rad),
        ] {
            if !v.is_finite() {
                return Err(MessageError::NotFinite {
                    field,
                    value: v as f32,
                });
            }
        }
        decode_name("down_service", &self.down_service).map(|_| ())
    }
}

// ---------------------------------------------------------------------------------------------
// system/health and system/heartbeat
// ---------------------------------------------------------------------------------------------

/// Most services one health message describes.
pub const MAX_SERVICES: usize = 16;

/// Lifecycle state of a supervised service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ServiceState {
    /// spawned, no heartbeat yet
    Starting = 0,
    /// heartbeats arrive in time
    Running = 1,
    /// heartbeat deadline missed
    Hung = 2,
    /// exited; waiting for its restart backoff
    Restarting = 3,
    /// exceeded its restart cap, or exited with restart policy `never`
    Failed = 4,
    /// stopped on request (shutdown)
    Stopped = 5,
}

impl ServiceState {
    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        use ServiceState::*;
        [Starting, Running, Hung, Restarting, Failed, Stopped]
            .into_iter()
            .find(|s| *s as u32 == code)
    }

    /// snake_case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Hung => "hung",
            Self::Restarting => "restarting",
            Self::Failed => "failed",
            Self::Stopped => "stopped",
        }
    }
}

/// Health of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("freespace.v3.ServiceHealth")]
#[repr(C)]
pub struct ServiceHealth {
    /// service name, NUL padded
    pub name: [u8; NAME_CAPACITY],
    /// [`ServiceState`]
    pub state: u32,
    /// 1 when the chair may not drive without this service running
    pub required: u32,
    /// process id (0 when not running)
    pub pid: u32,
    /// restarts so far
    pub restarts: u32,
    /// CLOCK_MONOTONIC ns of the last heartbeat (0: none)
    pub last_heartbeat_ns: u64,
    /// sequence number of the last heartbeat
    pub heartbeat_seq: u64,
}
assert_layout!(ServiceHealth, size = 64, align = 8);

/// `system/health`: the launcher's view of every service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("freespace.v3.SystemHealth")]
#[repr(C)]
pub struct SystemHealth {
    /// common header (`source_stamp_ns` 0)
    pub header: Header,
    /// number of valid entries in `services`
    pub service_count: u32,
    /// 1 while the launcher shuts the run down
    pub shutting_down: u32,
    /// the services
    pub services: [ServiceHealth; MAX_SERVICES],
}
assert_layout!(SystemHealth, size = 40 + MAX_SERVICES * 64, align = 8);

impl SystemHealth {
    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        in_range_u32("service_count", self.service_count, 0, MAX_SERVICES as u32)?;
        in_range_u32("shutting_down", self.shutting_down, 0, 1)?;
        for s in self.entries() {
            decode_name("services.name", &s.name)?;
            if ServiceState::from_code(s.state).is_none() {
                return Err(MessageError::UnknownCode {
                    field: "services.state",
                    value: s.state,
                });
            }
            in_range_u32("services.required", s.required, 0, 1)?;
        }
        Ok(())
    }

    /// The valid entries.
    pub fn entries(&self) -> &[ServiceHealth] {
        &self.services[..(self.service_count as usize).min(MAX_SERVICES)]
    }

    /// The first required service that is not running, if any.
    pub fn first_required_down(&self) -> Option<&ServiceHealth> {
        self.entries()
            .iter()
            .find(|s| s.required == 1 && s.state != ServiceState::Running as u32)
    }
}

/// `system/heartbeat`: one per service cycle, at least 20 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("freespace.v3.Heartbeat")]
#[repr(C)]
pub struct Heartbeat {
    /// common header; `seq` must advance by one per heartbeat
    pub header: Header,
    /// the service's name as the launcher knows it, NUL padded
    pub service: [u8; NAME_CAPACITY],
    /// the process id of the sender
    pub pid: u32,
    /// reserved, zero
    pub reserved: u32,
}
assert_layout!(Heartbeat, size = 72, align = 8);

impl Heartbeat {
    /// Validates every field.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        decode_name("service", &self.service).map(|_| ())
    }
}

// ---------------------------------------------------------------------------------------------
// launcher control (request-response)
// ---------------------------------------------------------------------------------------------

/// Capacity of a path in a control request, bytes.
pub const PATH_CAPACITY: usize = 512;
/// Capacity of a control response's text, bytes.
pub const RESPONSE_CAPACITY: usize = 4096;

/// What a control request asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlKind {
    /// report the state of every service
    Status = 0,
    /// restart one service
    Restart = 1,
    /// replace one service's binary
    Swap = 2,
    /// inject a fault into one service
    Fault = 3,
    /// stop the run
    Stop = 4,
}

impl ControlKind {
    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        use ControlKind::*;
        [Status, Restart, Swap, Fault, Stop]
            .into_iter()
            .find(|k| *k as u32 == code)
    }
}

/// Fault kinds a control request can inject.
///
/// `Crash`, `Hang`, `Resume` and `Term` are signals the launcher sends. `Panic`, `Garbage`,
/// `Slow` and `Stale` need the service's help: the launcher forwards them on
/// [`FAULT_REQUEST`] and the service's runtime carries them out, but only in a run started
/// with fault injection on ([`ENV_FAULT_INJECTION`]); otherwise they are refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum FaultKind {
    /// SIGKILL
    Crash = 0,
    /// SIGSTOP (resumed by `Resume`, or killed by the watchdog)
    Hang = 1,
    /// SIGCONT after a hang, and the end of a `Garbage`, `Slow` or `Stale` fault
    Resume = 2,
    /// SIGTERM
    Term = 3,
    /// the service panics inside its loop
    Panic = 4,
    /// the service publishes malformed samples (wrong sizes, NaN, out-of-range values) with
    /// a frozen sequence number, until `Resume`
    Garbage = 5,
    /// each cycle of the service takes longer than its heartbeat deadline, until `Resume`
    Slow = 6,
    /// the service republishes the stamps of its last sample before the fault, until
    /// `Resume`
    Stale = 7,
}

impl FaultKind {
    /// Every kind, in code order.
    pub const ALL: [FaultKind; 8] = [
        FaultKind::Crash,
        FaultKind::Hang,
        FaultKind::Resume,
        FaultKind::Term,
        FaultKind::Panic,
        FaultKind::Garbage,
        FaultKind::Slow,
        FaultKind::Stale,
    ];

    /// Decodes a wire code.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == code)
    }

    /// The name on the command line and in the events log.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Crash => "crash",
            Self::Hang => "hang",
            Self::Resume => "resume",
            Self::Term => "term",
            Self::Panic => "panic",
            Self::Garbage => "garbage",
            Self::Slow => "slow",
            Self::Stale => "stale",
        }
    }

    /// The kind of a name ([`Self::as_str`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == name)
    }

    /// True for the kinds the service itself carries out (they need fault injection on).
    pub fn needs_service(self) -> bool {
        matches!(self, Self::Panic | Self::Garbage | Self::Slow | Self::Stale)
    }
}

/// `fault/request`: the launcher asks one service process to start (or end) a
/// service-assisted fault. Only published in a run with fault injection on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("freespace.v3.FaultRequest")]
#[repr(C)]
pub struct FaultRequest {
    /// common header (no source frame)
    pub header: Header,
    /// the service's name as the launcher knows it, NUL padded
    pub service: [u8; NAME_CAPACITY],
    /// the process that must act; others of the same name (a swap candidate, a restarted
    /// instance) ignore the request
    pub pid: u32,
    /// [`FaultKind`]: `Panic`, `Garbage`, `Slow` or `Stale` start a fault, `Resume` ends it
    pub kind: u32,
}
assert_layout!(FaultRequest, size = 72, align = 8);

impl FaultRequest {
    /// Validates every field: a known, service-assisted kind (or `Resume`) and a name.
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        decode_name("service", &self.service)?;
        match FaultKind::from_code(self.kind) {
            Some(k) if k.needs_service() || k == FaultKind::Resume => Ok(()),
            _ => Err(MessageError::UnknownCode {
                field: "kind",
                value: self.kind,
            }),
        }
    }
}

/// A request to the running launcher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("freespace.v3.ControlRequest")]
#[repr(C)]
pub struct ControlRequest {
    /// [`ControlKind`]
    pub kind: u32,
    /// [`FaultKind`] for `Fault`
    pub fault: u32,
    /// target service for restart, swap, fault
    pub service: [u8; NAME_CAPACITY],
    /// new binary for swap
    pub bin_path: [u8; PATH_CAPACITY],
}
assert_layout!(
    ControlRequest,
    size = 8 + NAME_CAPACITY + PATH_CAPACITY,
    align = 4
);

/// The launcher's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("freespace.v3.ControlResponse")]
#[repr(C)]
pub struct ControlResponse {
    /// 1 when the request was carried out
    pub ok: u32,
    /// length of the text in `text`
    pub text_len: u32,
    /// human-readable answer (UTF-8; JSON for `status`)
    pub text: [u8; RESPONSE_CAPACITY],
}
assert_layout!(ControlResponse, size = 8 + RESPONSE_CAPACITY, align = 4);

impl ControlResponse {
    /// A response carrying `text` (cut to capacity at a character boundary).
    pub fn new(ok: bool, text: &str) -> Self {
        let mut end = text.len().min(RESPONSE_CAPACITY);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut buf = [0u8; RESPONSE_CAPACITY];
        buf[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self {
            ok: u32::from(ok),
            text_len: end as u32,
            text: buf,
        }
    }

    /// The text, or a note that it was not UTF-8.
    pub fn text(&self) -> &str {
        let len = (self.text_len as usize).min(RESPONSE_CAPACITY);
        core::str::from_utf8(&self.text[..len]).unwrap_or("<response text is not UTF-8>")
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_local_map_with_a_bad_field_is_refused_and_named() {
        let m = LocalMap {
            header: Header::new(0, 10, 5),
            ..Default::default()
        };
        assert_eq!(m.validate(), Ok(()));
        let mut bad = m;
        bad.pose_yaw_rad = f64::NAN;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::NotFinite {
                field: "pose_yaw_rad",
                ..
            })
        ));
        let mut bad = m;
        bad.cells[17] = 9;
        assert_eq!(
            bad.validate(),
            Err(MessageError::UnknownCode {
                field: "cells",
                value: 9
            })
        );
        let mut bad = m;
        bad.side_cells = 100;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::OutOfRange {
                field: "side_cells",
                ..
            })
        ));
        let mut bad = m;
        bad.cell_m = 0.0;
        assert!(bad.validate().is_err());
    }
    use super::*;

    fn header() -> Header {
        Header::new(0, 1_000, 900)
    }

    #[test]
    fn header_rejects_wrong_version_and_future_source() {
        let mut h = header();
        assert!(h.validate().is_ok());
        h.protocol_version = 7;
        assert_eq!(
            h.validate(),
            Err(MessageError::ProtocolVersion {
                found: 7,
                expected: PROTOCOL_VERSION
            })
        );
        let h = Header::new(0, 1_000, 2_000);
        assert!(matches!(h.validate(), Err(MessageError::Stamps { .. })));
        assert!(matches!(
            Header::new(0, 0, 0).validate(),
            Err(MessageError::Stamps { .. })
        ));
    }

    #[test]
    fn ages_saturate() {
        let h = header();
        assert_eq!(h.age_ns(500), 0);
        assert_eq!(h.age_ns(1_500), 500);
        assert_eq!(h.source_age_ns(1_900), 1_000);
        assert_eq!(Header::new(0, 10, 0).source_age_ns(20), u64::MAX);
    }

    fn frame_header() -> StereoFrameHeader {
        StereoFrameHeader {
            header: Header::new(0, 1_000, 1_000),
            width_px: 640,
            height_px: 480,
            pixel_format: PIXEL_FORMAT_RGB8,
            rectified: 1,
            geometry: StereoGeometry {
                fx_px: 493.0,
                fy_px: 493.0,
                cx_px: 320.0,
                cy_px: 240.0,
                baseline_m: 0.12,
                reserved: 0,
            },
            has_pose: 0,
            pose_in_world: [0.0; 3],
        }
    }

    #[test]
    fn stereo_frame_checks_payload_and_geometry() {
        let h = frame_header();
        assert_eq!(h.payload_bytes(), 1_843_200);
        assert!(h.validate(1_843_200).is_ok());
        assert_eq!(
            h.validate(100),
            Err(MessageError::PayloadLength {
                found: 100,
                expected: 1_843_200
            })
        );
        let mut bad = h;
        bad.geometry.fx_px = f32::NAN;
        assert!(matches!(
            bad.validate(1_843_200),
            Err(MessageError::NotFinite { field: "fx_px", .. })
        ));
        let mut bad = h;
        bad.width_px = 0;
        assert!(matches!(
            bad.validate(0),
            Err(MessageError::OutOfRange {
                field: "width_px",
                ..
            })
        ));
    }

    /// Regression (fuzzing, issue 7): a garbage header with both sides near `u32::MAX`
    /// overflowed `payload_bytes` (a panic in a build with overflow checks).
    #[test]
    fn payload_bytes_of_a_garbage_header_saturates() {
        let mut h = frame_header();
        h.width_px = u32::MAX;
        h.height_px = u32::MAX;
        assert_eq!(h.payload_bytes(), usize::MAX);
        assert!(matches!(
            h.validate(0),
            Err(MessageError::OutOfRange {
                field: "width_px",
                ..
            })
        ));
    }

    #[test]
    fn drive_command_rejects_nan_and_out_of_range() {
        let ok = DriveCommand {
            header: header(),
            mode: DriveMode::Auto as u32,
            speed_mps: 0.5,
            yaw_rate_radps: 0.1,
            p_user: 0.1,
            p_pass: 0.9,
            reason: DriveReason::Freespace as u32,
            chosen_width_m: 0.95,
            chosen_height_m: 2.0,
            chosen_centre_x_m: 2.4,
            chosen_centre_y_m: -0.1,
        };
        assert!(ok.validate().is_ok());
        let mut bad = ok;
        bad.chosen_width_m = f32::NAN;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::NotFinite {
                field: "chosen_width_m",
                ..
            })
        ));
        let mut bad = ok;
        bad.chosen_height_m = -1.0;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::OutOfRange {
                field: "chosen_height_m",
                ..
            })
        ));
        let mut bad = ok;
        bad.speed_mps = f32::NAN;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::NotFinite { .. })
        ));
        let mut bad = ok;
        bad.speed_mps = 5.0;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::OutOfRange { .. })
        ));
        let mut bad = ok;
        bad.mode = 9;
        assert!(matches!(
            bad.validate(),
            Err(MessageError::UnknownCode { field: "mode", .. })
        ));
    }

    #[test]
    fn names_round_trip_and_cut_at_char_boundary() {
        let raw: [u8; NAME_CAPACITY] = encode_name("capture");
        assert_eq!(decode_name("n", &raw), Ok("capture"));
        let long = "é".repeat(40);
        let raw: [u8; NAME_CAPACITY] = encode_name(&long);
        let back = decode_name("n", &raw).map(str::len);
        assert_eq!(back, Ok(30));
        assert!(decode_name("n", &[b'a'; 4]).is_err());
    }

    #[test]
    fn health_finds_required_service_down() {
        let mut h = SystemHealth {
            header: header(),
            service_count: 2,
            ..Default::default()
        };
        h.services[0] = ServiceHealth {
            name: encode_name("capture"),
            state: ServiceState::Running as u32,
            required: 1,
            ..Default::default()
        };
        h.services[1] = ServiceHealth {
            name: encode_name("actuation"),
            state: ServiceState::Running as u32,
            required: 1,
            ..Default::default()
        };
        assert!(h.validate().is_ok());
        assert!(h.first_required_down().is_none());
        h.services[0].state = ServiceState::Hung as u32;
        assert_eq!(
            h.first_required_down().map(|s| s.name),
            Some(encode_name("capture"))
        );
        h.services[1].state = 77;
        assert!(h.validate().is_err());
    }

    #[test]
    fn distance_map_rejects_bad_cells_and_nan_range() {
        let mut m = DistanceMap {
            header: header(),
            polar_bin_rad: 0.5f32.to_radians(),
            ..Default::default()
        };
        assert!(m.validate().is_ok());
        m.polar_range_m[3] = f32::NAN;
        assert!(m.validate().is_err());
        m.polar_range_m[3] = 2.0;
        m.grid[10] = 9;
        assert!(m.validate().is_err());
        m.grid[10] = cell::OUT_OF_VIEW;
        assert!(m.validate().is_ok());
        // the unknown and the view may be "none" (+inf), the seen floor may not
        m.polar_unknown_m[4] = f32::INFINITY;
        m.polar_view_m[4] = f32::INFINITY;
        assert!(m.validate().is_ok());
        m.polar_floor_m[4] = f32::INFINITY;
        assert!(m.validate().is_err());
        m.polar_floor_m[4] = 1.5;
        m.polar_unknown_m[4] = -0.5;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("polar_unknown_m") && e.contains("-0.5"), "{e}");
    }

    #[test]
    fn the_unknown_share_counts_the_cells_in_view() {
        let mut m = DistanceMap::default();
        // the default grid: every cell unknown
        assert_eq!(m.unknown_share(), Some(1.0));
        m.grid.fill(cell::OUT_OF_VIEW);
        assert_eq!(m.unknown_share(), None);
        m.grid[..4].copy_from_slice(&[cell::UNKNOWN, cell::FREE, cell::FREE, cell::OBSTACLE]);
        assert_eq!(m.unknown_share(), Some(0.25));
    }

    #[test]
    fn control_response_text_round_trips() {
        let r = ControlResponse::new(true, "hello");
        assert_eq!(r.text(), "hello");
        let long = "x".repeat(RESPONSE_CAPACITY + 10);
        assert_eq!(
            ControlResponse::new(false, &long).text().len(),
            RESPONSE_CAPACITY
        );
    }
}
