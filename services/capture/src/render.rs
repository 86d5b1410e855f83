//! Ray-cast stereo renderer for the simulator.
//!
//! Renders the rectified left and right RGB8 images of a [`Scenario`] seen from a chair
//! pose, and the left camera's ground truth (disparity and depth), into caller-owned
//! buffers. The cameras are ideal pinholes with identical orientation; the right camera
//! sits `baseline_m` to the left camera's +x (the chair's right), so a surface point at
//! depth Z seen at left pixel (u, v) is at right pixel (u - fx * B / Z, v).
//!
//! Pixel centres are at integer coordinates: the ray of pixel (u, v) goes through
//! ((u - cx) / fx, (v - cy) / fy, 1) in the camera frame, the convention the point-map
//! stage uses (`X = (u - c_x) Z / f`).
//!
//! Geometry: the floor plane z = 0 with drop-off rectangles cut into it (their bottoms and
//! vertical step faces are drawn), every box of [`Scenario::for_each_obstacle_at`] (slab
//! test in the box's own frame), the windows (`world.windows`, drawn a millimetre in front
//! of their plane; not in the ground truth, they are not obstacles), and either a flat
//! ceiling (`world.ceiling_height_m`) or a textured sky at infinity.
//!
//! Shading follows the scenario's look ([`crate::look`], where the models are): the
//! surface texture (its noise scaled by the surface's contrast, its cells by its scale, on
//! its tint) times Lambert with the look's ambient and directional light plus the sunlight
//! through the windows, plus, on satin and glossy surfaces, a view-dependent highlight and
//! (glossy) the mirror image of the windows; then the camera's gain and vignetting, both
//! applied to the light before it is rounded to bytes. Without a `[look]` the scenario is
//! the `textured` look, and the bytes are those of the renderer before looks (every surface
//! fully textured, 0.5 ambient and 0.5 directional light, an ideal camera): the tests hold
//! checksums of that renderer's frames.
//!
//! Frames: [`Renderer::render_into`] (and [`Renderer::render_rows_into`], in strips) render
//! a standing chair, noise included; [`Renderer::render_frame_into`] (and, in strips,
//! [`Renderer::render_rows_into_scratch`] then [`Renderer::finish_frame`]) take the chair's
//! speed and yaw rate ([`FrameInput`]) and add the motion blur over the look's exposure
//! time, from each pixel's depth kept in a caller-owned [`RenderScratch`]. The noise and the
//! blur run after shading (`render/effects.rs`).
//!
//! Speed: the ray direction is the same for both cameras and separable in the base frame
//! (x and z depend only on the row, y only on the column), so it is precomputed per row and
//! per column and turned by the chair's yaw per pixel; the ray parameter is the depth along
//! the optical axis, so ground truth needs no extra work. Per frame each box gets its
//! camera-relative origin and its bounding rectangle on the image (corners projected, clipped
//! at the near plane), so a pixel tests only the boxes that can cover it (the windows the
//! same way). Rows render in parallel with rayon; nothing is allocated per frame.
//!
//! Raw-camera mode ([`Renderer::with_raw_optics`], off by default): the images are what an
//! uncalibrated rig delivers, with plumb_bob lens distortion ([`LensModel`]) and a small
//! rotation of the right camera about its own axes. Each raw pixel's ray is then found
//! once (undistorted by Newton iteration, turned by the right camera's rotation) and kept
//! per pixel; [`Renderer::calibration`] gives the matching calibration with a Bouguet
//! rectification, so [`crate::rectify::StereoRectifier`] turns the raw pair back into a
//! rectified one. With [`RawOptics::default`] nothing changes, bit for bit.

use rayon::prelude::*;

use crate::calibration::{CameraCalibration, StereoCalibration};
use crate::look::{
    Light, Look, Material, SurfaceLook, GLOSSY_R0, GLOSSY_SHININESS, GLOSSY_SPECULAR, MAX_WINDOWS,
    SATIN_SHININESS, SATIN_SPECULAR,
};
use crate::rectify::{distort_normalized, fold_radius2};
use crate::scenario::{ItemList, OrientedBox, Scenario, MAX_DROPS, MAX_OBSTACLES};
use crate::texture::{shade_rgb_with, Lookup, NoiseCache, ShadeIsa, SurfaceTexture, MEAN};

mod effects;
#[cfg(test)]
mod look_tests;
pub use effects::RenderScratch;

/// The largest image side the renderer accepts, pixels.
pub const MAX_SIDE_PX: u32 = 4096;
/// Rays travelling farther than this (depth, metres) see the sky.
pub const MAX_DEPTH_M: f64 = 1000.0;
/// Hits nearer than this depth (metres) are ignored (the near plane).
const NEAR_M: f64 = 1e-3;
/// The sky is textured as if on a cube this far away (metres), at infinite depth.
const SKY_DISTANCE_M: f64 = 20.0;
/// The sky's brightness (share of 255 before the camera) under the full light (ambient plus
/// directional 1, the textured look's); it scales with the look's light.
const SKY_GAIN: f64 = 0.9;
/// The footprint's incidence term is clamped here so grazing surfaces keep some detail.
const MIN_INCIDENCE: f64 = 0.05;
/// A window is drawn this far (metres) in front of its plane, on the camera's side, so it
/// wins over the wall face it is placed on.
const WINDOW_OFFSET_M: f64 = 1e-3;

/// One frame to render: where the chair is, the scenario time, and how the chair moves
/// (for the motion blur over the look's `exposure_s`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameInput {
    /// the chair's base pose in the world
    pub pose: ChairPose,
    /// scenario time, seconds (movers, the gain drift and the noise depend on it)
    pub t_s: f64,
    /// forward speed of the base, m/s
    pub speed_mps: f64,
    /// yaw rate, rad/s, counter-clockwise
    pub yaw_rate_radps: f64,
}

impl FrameInput {
    /// A frame of a standing chair (no motion blur).
    pub fn standing(pose: ChairPose, t_s: f64) -> Self {
        Self {
            pose,
            t_s,
            speed_mps: 0.0,
            yaw_rate_radps: 0.0,
        }
    }
}

/// Intrinsics of the rectified stereo pair (both cameras share them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// image width, pixels
    pub width_px: u32,
    /// image height, pixels
    pub height_px: u32,
    /// focal length along x, pixels
    pub fx_px: f64,
    /// focal length along y, pixels
    pub fy_px: f64,
    /// principal point x, pixels
    pub cx_px: f64,
    /// principal point y, pixels
    pub cy_px: f64,
    /// distance from the left to the right camera centre, metres
    pub baseline_m: f64,
}

impl Default for CameraModel {
    /// 640x480, f = 493 px, c = (320, 240), B = 0.12 m (Bumblebee2 with a 3.8 mm lens).
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            fx_px: 493.0,
            fy_px: 493.0,
            cx_px: 320.0,
            cy_px: 240.0,
            baseline_m: 0.12,
        }
    }
}

impl CameraModel {
    /// The geometry a disparity frame carries (`ipc_types::StereoGeometry`, f32).
    pub fn stereo_geometry(&self) -> ipc_types::StereoGeometry {
        ipc_types::StereoGeometry {
            fx_px: self.fx_px as f32,
            fy_px: self.fy_px as f32,
            cx_px: self.cx_px as f32,
            cy_px: self.cy_px as f32,
            baseline_m: self.baseline_m as f32,
            reserved: 0,
        }
    }

    /// Pixels per image.
    pub fn pixel_count(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    /// Bytes of one RGB8 image.
    pub fn rgb_len(&self) -> usize {
        self.pixel_count() * 3
    }
}

/// Where the left camera sits on the chair: `base_from_camera`, with the base frame x
/// forward, y left, z up, origin on the floor between the drive wheels, and the camera's
/// optical frame z forward, x right, y down. The camera looks along base +x, pitched down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    /// height of the left camera centre above the floor, metres
    pub height_m: f64,
    /// distance of the camera centre ahead of the axle, metres
    pub forward_m: f64,
    /// downward pitch of the optical axis, radians
    pub pitch_down_rad: f64,
}

impl Default for CameraMount {
    /// 1.00 m high, 0.30 m ahead of the axle, pitched 10 degrees down.
    fn default() -> Self {
        Self {
            height_m: 1.0,
            forward_m: 0.3,
            pitch_down_rad: 10f64.to_radians(),
        }
    }
}

impl CameraMount {
    /// Rotation base_from_camera as columns: the camera's x, y and z axes in the base frame.
    pub fn rotation_columns(&self) -> [[f64; 3]; 3] {
        let (s, c) = self.pitch_down_rad.sin_cos();
        [[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]]
    }

    /// The left camera's pose in the base frame (`base_from_camera * p_in_camera`).
    pub fn base_from_left_camera(&self) -> nalgebra::Isometry3<f64> {
        let [x, y, z] = self.rotation_columns();
        let m = nalgebra::Matrix3::from_columns(&[
            nalgebra::Vector3::from(x),
            nalgebra::Vector3::from(y),
            nalgebra::Vector3::from(z),
        ]);
        let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(
            &nalgebra::Rotation3::from_matrix_unchecked(m),
        );
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.forward_m, 0.0, self.height_m),
            rotation,
        )
    }

    /// The right camera's pose in the base frame: `baseline_m` along the camera's +x.
    pub fn base_from_right_camera(&self, baseline_m: f64) -> nalgebra::Isometry3<f64> {
        let left = self.base_from_left_camera();
        left * nalgebra::Translation3::new(baseline_m, 0.0, 0.0)
    }
}

/// The chair's base pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChairPose {
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// heading, radians, counter-clockwise from world +x
    pub yaw_rad: f64,
}

/// Plumb_bob (Brown-Conrady) lens distortion on normalised image coordinates, the model of
/// OpenCV and ROS: `[k1, k2, p1, p2, k3]`. All zero is an ideal pinhole.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LensModel {
    /// radial, r^2 term
    pub k1: f64,
    /// radial, r^4 term
    pub k2: f64,
    /// tangential
    pub p1: f64,
    /// tangential
    pub p2: f64,
    /// radial, r^6 term
    pub k3: f64,
}

impl LensModel {
    /// `[k1, k2, p1, p2, k3]`.
    pub fn coefficients(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Every coefficient is zero.
    pub fn is_ideal(&self) -> bool {
        self.coefficients().iter().all(|&c| c == 0.0)
    }

    /// Where the normalised point (x, y) = (X / Z, Y / Z) appears through the lens.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        distort_normalized(&self.coefficients(), x, y)
    }

    /// The normalised point that the lens shows at (xd, yd): Newton iteration on
    /// [`LensModel::distort`]. `None` when there is none inside the lens's fold-over radius
    /// (a strong barrel lens's image has corners that no ray reaches).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let d = self.coefficients();
        let fold = fold_radius2(&d);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = distort_normalized(&d, x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-13 && ey.abs() < 1e-13 {
                return (x * x + y * y < fold).then_some((x, y));
            }
            // Jacobian by central differences (the map is smooth and cheap)
            let h = 1e-7;
            let (ax, ay) = distort_normalized(&d, x + h, y);
            let (bx, by) = distort_normalized(&d, x - h, y);
            let (cx, cy) = distort_normalized(&d, x, y + h);
            let (dx, dy) = distort_normalized(&d, x, y - h);
            let (j00, j10) = ((ax - bx) / (2.0 * h), (ay - by) / (2.0 * h));
            let (j01, j11) = ((cx - dx) / (2.0 * h), (cy - dy) / (2.0 * h));
            let det = j00 * j11 - j01 * j10;
            if !(det.is_finite() && det.abs() > 1e-12) {
                return None;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (j00 * ey - j10 * ex) / det;
            if !(x.is_finite() && y.is_finite()) || x * x + y * y > 4.0 * fold.min(1e6) {
                return None;
            }
        }
        None
    }
}

/// Raw-camera options of the renderer: what an unrectified rig looks like.
/// [`RawOptics::default`] (all zero) is the ideal rectified pair.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawOptics {
    /// the left camera's lens
    pub left_lens: LensModel,
    /// the right camera's lens
    pub right_lens: LensModel,
    /// the right camera's rotation relative to the left one, as a rotation vector (axis
    /// times angle, radians) in the camera's optical frame (x right, y down, z forward):
    /// `[pitch about x, yaw about y, roll about the optical axis]` for small angles
    pub right_rotation_rad: [f64; 3],
}

impl RawOptics {
    /// Largest accepted rotation of the right camera (norm of the rotation vector), radians.
    pub const MAX_ROTATION_RAD: f64 = 0.2;

    /// No distortion and no rotation: the renderer's ideal pair.
    pub fn is_ideal(&self) -> bool {
        self.left_lens.is_ideal()
            && self.right_lens.is_ideal()
            && self.right_rotation_rad.iter().all(|&a| a == 0.0)
    }

    /// `left_from_right`: the right camera's axes in the left camera's optical frame.
    pub fn left_from_right(&self) -> nalgebra::Rotation3<f64> {
        nalgebra::Rotation3::from_scaled_axis(nalgebra::Vector3::from(self.right_rotation_rad))
    }
}

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The camera model or mount is unusable; every problem is listed.
    #[error("invalid camera setup:\n{}", .problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    InvalidSetup {
        /// one message per problem, naming the field and value
        problems: Vec<String>,
    },
    /// A caller buffer has the wrong length.
    #[error("{buffer} buffer has {found} elements, expected {expected}")]
    BufferSize {
        /// which buffer ("left_rgb", "right_rgb", "disparity_px", "depth_m")
        buffer: &'static str,
        /// the length the camera model needs
        expected: usize,
        /// the length given
        found: usize,
    },
    /// The scenario holds more boxes than the renderer's fixed per-frame table.
    #[error("scenario '{scenario}' has {count} boxes, the renderer holds at most {max}")]
    TooManyObstacles {
        /// scenario name
        scenario: String,
        /// boxes after expansion
        count: usize,
        /// [`MAX_OBSTACLES`]
        max: usize,
    },
    /// The scenario holds more drop-offs than the renderer's fixed per-frame table.
    #[error("scenario '{scenario}' has {count} drops, the renderer holds at most {max}")]
    TooManyDrops {
        /// scenario name
        scenario: String,
        /// drops in the world
        count: usize,
        /// [`MAX_DROPS`]
        max: usize,
    },
    /// The scenario holds more windows than the renderer's fixed per-frame table.
    #[error("scenario '{scenario}' has {count} windows, the renderer holds at most {max}")]
    TooManyWindows {
        /// scenario name
        scenario: String,
        /// windows in the world
        count: usize,
        /// [`MAX_WINDOWS`]
        max: usize,
    },
    /// The pose, time or motion is not a finite number.
    #[error("{what} is {value}, must be finite")]
    NonFinite {
        /// which input ("pose.x_m", "pose.y_m", "pose.yaw_rad", "t_s", "speed_mps",
        /// "yaw_rate_radps")
        what: &'static str,
        /// its value
        value: f64,
    },
}

/// A ray-cast stereo renderer for one camera model and mount.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: CameraModel,
    mount: CameraMount,
    /// per row: the (x, z) base-frame components of the ray (y is 0 for the row part)
    row_xz: Vec<[f64; 2]>,
    /// per column: the y base-frame component of the ray
    col_y: Vec<f64>,
    optics: RawOptics,
    /// the per-pixel rays of raw-camera mode (`None`: ideal pair, the separable rays)
    raw: Option<RawRays>,
    /// the range of ideal pixel coordinates box rectangles are clipped to
    bounds: CullBounds,
    /// the code of the texture pass (the best the CPU runs unless set otherwise)
    shade_isa: ShadeIsa,
}

/// Inclusive ideal-pixel ranges the per-frame box rectangles are clipped to: the image in
/// the ideal mode, wider in raw mode (a distorted or turned ray can look past the ideal
/// image's edge).
#[derive(Debug, Clone, Copy, PartialEq)]
struct CullBounds {
    u: (i32, i32),
    v: (i32, i32),
}

/// One raw pixel's ray.
#[derive(Debug, Clone, Copy)]
struct RawPixel {
    /// base-frame direction, scaled so its component along the left camera's optical
    /// axis is 1 (the ray parameter is the left-axis depth, as the box culling assumes)
    d: [f32; 3],
    /// the column where the ideal left-axis pinhole sees this ray, for box culling;
    /// [`NO_RAY`] when no ray reaches this pixel (black)
    u: i32,
}

const NO_RAY: i32 = i32::MIN;

/// The raw-camera rays of both cameras.
#[derive(Debug, Clone)]
struct RawRays {
    left: Vec<RawPixel>,
    right: Vec<RawPixel>,
    /// per camera and row: the inclusive range of ideal rows the row's rays see
    left_rows: Vec<(i32, i32)>,
    right_rows: Vec<(i32, i32)>,
}

/// One box prepared for one camera in one frame.
#[derive(Debug, Clone, Copy, Default)]
struct FrameBox {
    /// ray origin in the box's frame (centre at the box centre)
    o: [f64; 3],
    /// half sizes and their inverses
    h: [f64; 3],
    inv_h: [f64; 3],
    /// the smallest depth any visible part of the box has (boxes are sorted by it)
    min_depth: f64,
    /// box yaw in the world
    cos: f64,
    sin: f64,
    /// yaw is 0 (after folding quarter turns into the sizes): local and world axes agree
    aligned: bool,
    /// inclusive pixel rectangle that may show the box (empty when u0 > u1 or v0 > v1)
    u0: i32,
    u1: i32,
    v0: i32,
    v1: i32,
    skin: Skin,
}

/// A surface's texture with its look, prepared for a frame.
#[derive(Debug, Clone, Copy)]
struct Skin {
    tex: SurfaceTexture,
    /// factor on the noise term (f32, as the texture pass takes it)
    contrast: f32,
    /// 1 / the look's scale: texture coordinates and footprints are multiplied by it
    inv_scale: f64,
    material: Material,
}

impl Default for Skin {
    fn default() -> Self {
        Self::new(0, &SurfaceLook::default())
    }
}

impl Skin {
    fn new(seed: u64, look: &SurfaceLook) -> Self {
        let tex = SurfaceTexture::new(seed);
        Self {
            tex: look.tint.map_or(tex, |t| tex.with_tint(t)),
            contrast: look.contrast as f32,
            inv_scale: 1.0 / look.scale,
            material: look.material,
        }
    }
}

/// One drop-off prepared for a frame.
#[derive(Debug, Clone, Copy, Default)]
struct FrameDrop {
    min: [f64; 2],
    max: [f64; 2],
    depth: f64,
    /// texture of the step faces and of the lowered floor
    side: Skin,
    bottom: Skin,
}

/// One window prepared for one camera in one frame.
#[derive(Debug, Clone, Copy, Default)]
struct FrameWindow {
    /// one end of the bottom edge, world x y
    from: [f64; 2],
    /// unit vector along the window, and its length
    along: [f64; 2],
    len: f64,
    /// unit horizontal normal of its plane
    normal: [f64; 2],
    /// `from . normal`: the plane's constant
    plane: f64,
    /// the drawn plane's constant (moved towards the camera) minus `origin . normal`
    drawn_minus_origin: f64,
    bottom: f64,
    top: f64,
    /// brightness (units of a white surface under full light)
    brightness: f64,
    /// unit direction to the sun and its strength (strength 0: no sunlight)
    sun: [f64; 3],
    sun_strength: f64,
    skin: Skin,
    /// inclusive pixel rectangle that may show the window
    u0: i32,
    u1: i32,
    v0: i32,
    v1: i32,
}

impl FrameWindow {
    /// Where the line `p + s r` (s > 0) crosses the window's rectangle (its undisplaced
    /// plane): `s`, or None.
    #[inline]
    fn crossing(&self, p: [f64; 3], r: [f64; 3]) -> Option<f64> {
        let den = r[0] * self.normal[0] + r[1] * self.normal[1];
        if den == 0.0 {
            return None;
        }
        let s = (self.plane - (p[0] * self.normal[0] + p[1] * self.normal[1])) / den;
        if s.is_nan() || s <= 1e-9 {
            return None;
        }
        let q = [p[0] + s * r[0], p[1] + s * r[1], p[2] + s * r[2]];
        let a = (q[0] - self.from[0]) * self.along[0] + (q[1] - self.from[1]) * self.along[1];
        (a >= 0.0 && a <= self.len && q[2] >= self.bottom && q[2] <= self.top).then_some(s)
    }
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Surface {
    Sky,
    Floor,
    Ceiling,
    /// index into the frame's boxes
    Box(u16),
    /// drop index and face: 0 = -x side, 1 = +x side, 2 = -y, 3 = +y, 4 = bottom
    Pit(u8, u8),
    /// index into the frame's windows
    Window(u8),
}

/// Everything one camera needs for one frame.
struct View {
    /// camera centre, world
    origin: [f64; 3],
    /// chair yaw in the world
    cos_yaw: f64,
    sin_yaw: f64,
    boxes: [FrameBox; MAX_OBSTACLES],
    n_boxes: usize,
    drops: [FrameDrop; MAX_DROPS],
    n_drops: usize,
    windows: [FrameWindow; MAX_WINDOWS],
    n_windows: usize,
    /// whether any window brings sunlight
    sunlit: bool,
    floor: Skin,
    ceiling_z: Option<f64>,
    ceiling: Skin,
    /// one texture per cube face of the sky (with the ceiling's look)
    sky: [Skin; 6],
    light: Light,
    /// the camera's gain this frame (exposure, drift, the right camera's ratio)
    gain: f64,
    /// `vignetting / (1 - cos^4 of the corner's angle)`: the light at a pixel whose ray
    /// is at angle q off the axis is scaled by `1 - vignette_scale (1 - cos^4 q)`
    vignette_scale: f64,
    /// the gain is 1 and there is no vignetting: the lookups' gains stay as shaded
    unit_gain: bool,
    fx: f64,
    fy: f64,
    cy: f64,
    shade_isa: ShadeIsa,
}

impl Renderer {
    /// Checks the camera and mount and precomputes the pixel rays.
    pub fn new(camera: CameraModel, mount: CameraMount) -> Result<Self, RenderError> {
        let mut problems = Vec::new();
        for (name, v) in [
            ("width_px", camera.width_px),
            ("height_px", camera.height_px),
        ] {
            if v == 0 || v > MAX_SIDE_PX {
                problems.push(format!("camera.{name}: {v} must be in 1..={MAX_SIDE_PX}"));
            }
        }
        for (name, v) in [("fx_px", camera.fx_px), ("fy_px", camera.fy_px)] {
            if !(v.is_finite() && v > 0.0) {
                problems.push(format!("camera.{name}: {v} must be a finite number > 0"));
            }
        }
        for (name, v) in [("cx_px", camera.cx_px), ("cy_px", camera.cy_px)] {
            if !v.is_finite() {
                problems.push(format!("camera.{name}: {v} must be finite"));
            }
        }
        if !(camera.baseline_m.is_finite() && camera.baseline_m > 0.0) {
            problems.push(format!(
                "camera.baseline_m: {} must be a finite number > 0",
                camera.baseline_m
            ));
        }
        if !(mount.height_m.is_finite() && mount.height_m > 0.0) {
            problems.push(format!(
                "mount.height_m: {} must be a finite number > 0 (above the floor)",
                mount.height_m
            ));
        }
        if !mount.forward_m.is_finite() {
            problems.push(format!(
                "mount.forward_m: {} must be finite",
                mount.forward_m
            ));
        }
        if !(mount.pitch_down_rad.is_finite()
            && mount.pitch_down_rad.abs() < std::f64::consts::FRAC_PI_2)
        {
            problems.push(format!(
                "mount.pitch_down_rad: {} must be finite and within (-pi/2, pi/2)",
                mount.pitch_down_rad
            ));
        }
        if !problems.is_empty() {
            return Err(RenderError::InvalidSetup { problems });
        }
        let (s, c) = mount.pitch_down_rad.sin_cos();
        // ray in base = a * x_cam + b * y_cam + z_cam with x_cam = (0,-1,0),
        // y_cam = (-s,0,-c), z_cam = (c,0,-s): (c - b s, -a, -s - b c)
        let row_xz = (0..camera.height_px)
            .map(|v| {
                let b = (f64::from(v) - camera.cy_px) / camera.fy_px;
                [c - b * s, -s - b * c]
            })
            .collect();
        let col_y = (0..camera.width_px)
            .map(|u| -(f64::from(u) - camera.cx_px) / camera.fx_px)
            .collect();
        Ok(Self {
            camera,
            mount,
            row_xz,
            col_y,
            optics: RawOptics::default(),
            raw: None,
            bounds: CullBounds {
                u: (0, camera.width_px as i32 - 1),
                v: (0, camera.height_px as i32 - 1),
            },
            shade_isa: ShadeIsa::detect(),
        })
    }

    /// The same renderer with its texture pass on `isa` (for comparisons: every choice
    /// renders the same bytes; `Avx2` on a CPU without it runs the portable code).
    pub fn with_shade_isa(mut self, isa: ShadeIsa) -> Self {
        self.shade_isa = isa;
        self
    }

    /// Switches raw-camera mode on (or, with [`RawOptics::default`], off): the images get
    /// lens distortion and the right camera's rotation. Precomputes every pixel's ray
    /// (16 bytes per pixel and camera). Ground truth stays that of the ideal left camera.
    pub fn with_raw_optics(mut self, optics: RawOptics) -> Result<Self, RenderError> {
        let mut problems = Vec::new();
        for (name, lens) in [
            ("left_lens", optics.left_lens),
            ("right_lens", optics.right_lens),
        ] {
            let c = lens.coefficients();
            if c.iter().any(|v| !v.is_finite()) {
                problems.push(format!("optics.{name}: {c:?} must be finite"));
            }
        }
        let rv = optics.right_rotation_rad;
        let norm = (rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]).sqrt();
        if !(norm.is_finite() && norm <= RawOptics::MAX_ROTATION_RAD) {
            problems.push(format!(
                "optics.right_rotation_rad: {rv:?} (angle {norm} rad) must be finite and at \
                 most {} rad",
                RawOptics::MAX_ROTATION_RAD
            ));
        }
        if !problems.is_empty() {
            return Err(RenderError::InvalidSetup { problems });
        }
        let cam = self.camera;
        self.optics = optics;
        self.bounds = CullBounds {
            u: (0, cam.width_px as i32 - 1),
            v: (0, cam.height_px as i32 - 1),
        };
        if optics.is_ideal() {
            self.raw = None;
            return Ok(self);
        }
        let identity = nalgebra::Rotation3::identity();
        let (left, left_rows, lb) = self.raw_rays(&optics.left_lens, &identity);
        let (right, right_rows, rb) = self.raw_rays(&optics.right_lens, &optics.left_from_right());
        for b in [lb, rb] {
            self.bounds.u.0 = self.bounds.u.0.min(b.u.0);
            self.bounds.u.1 = self.bounds.u.1.max(b.u.1);
            self.bounds.v.0 = self.bounds.v.0.min(b.v.0);
            self.bounds.v.1 = self.bounds.v.1.max(b.v.1);
        }
        self.raw = Some(RawRays {
            left,
            right,
            left_rows,
            right_rows,
        });
        Ok(self)
    }

    /// The rays of one raw camera: per pixel, per row the ideal rows seen, and the ideal
    /// pixel range of all of them.
    fn raw_rays(
        &self,
        lens: &LensModel,
        left_from_cam: &nalgebra::Rotation3<f64>,
    ) -> (Vec<RawPixel>, Vec<(i32, i32)>, CullBounds) {
        let cam = self.camera;
        let (s, c) = self.mount.pitch_down_rad.sin_cos();
        let mut pixels = Vec::with_capacity(cam.pixel_count());
        let mut rows = Vec::with_capacity(cam.height_px as usize);
        let mut bounds = CullBounds {
            u: (i32::MAX, i32::MIN),
            v: (i32::MAX, i32::MIN),
        };
        for v in 0..cam.height_px {
            let mut row = (i32::MAX, i32::MIN);
            for u in 0..cam.width_px {
                let xd = (f64::from(u) - cam.cx_px) / cam.fx_px;
                let yd = (f64::from(v) - cam.cy_px) / cam.fy_px;
                let ray = lens
                    .undistort(xd, yd)
                    .map(|(x, y)| left_from_cam * nalgebra::Vector3::new(x, y, 1.0))
                    .filter(|r| r.z > 1e-3);
                let Some(r) = ray else {
                    pixels.push(RawPixel {
                        d: [0.0; 3],
                        u: NO_RAY,
                    });
                    continue;
                };
                // left-axis ray (a, b, 1) in the base frame, as in `new`
                let (a, b) = (r.x / r.z, r.y / r.z);
                let d = [c - b * s, -a, -s - b * c];
                let ui = cam.cx_px + cam.fx_px * a;
                let vi = cam.cy_px + cam.fy_px * b;
                let u_round = ui.round().clamp(-1e6, 1e6) as i32;
                row.0 = row.0.min(vi.floor().clamp(-1e6, 1e6) as i32);
                row.1 = row.1.max(vi.ceil().clamp(-1e6, 1e6) as i32);
                bounds.u.0 = bounds.u.0.min(u_round - 1);
                bounds.u.1 = bounds.u.1.max(u_round + 1);
                pixels.push(RawPixel {
                    d: d.map(|x| x as f32),
                    u: u_round,
                });
            }
            if row.0 <= row.1 {
                bounds.v.0 = bounds.v.0.min(row.0 - 1);
                bounds.v.1 = bounds.v.1.max(row.1 + 1);
            }
            rows.push(row);
        }
        (pixels, rows, bounds)
    }

    /// The raw-camera options in use.
    pub fn raw_optics(&self) -> &RawOptics {
        &self.optics
    }

    /// The calibration of the rendered pair, as a stereo calibration tool would find it:
    /// `K` of the camera model, `D` of each lens, and a Bouguet rectification (both cameras
    /// turned half-way towards each other, then together so the baseline lies along x;
    /// OpenCV's `stereoRectify` with `CALIB_ZERO_DISPARITY`). `P1` and `P2` keep `K`'s focal
    /// lengths and principal point; `P2[0][3] = -fx * baseline`. For the ideal pair `R1 =
    /// R2 = I` and `P = [K | 0]`.
    pub fn calibration(&self) -> StereoCalibration {
        use nalgebra::{Rotation3, Vector3};
        let cam = self.camera;
        // OpenCV's R, T: p_right = R p_left + T
        let r = self.optics.left_from_right().inverse();
        let t = -(r * Vector3::new(cam.baseline_m, 0.0, 0.0));
        let r_half = Rotation3::from_scaled_axis(-0.5 * r.scaled_axis());
        let t_half = r_half * t;
        let c = t_half.x;
        let uu = Vector3::new(if c > 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0);
        let ww = t_half.cross(&uu);
        let nw = ww.norm();
        let w_rot = if nw > 0.0 {
            let angle = (c.abs() / t_half.norm()).clamp(-1.0, 1.0).acos();
            Rotation3::from_scaled_axis(ww * (angle / nw))
        } else {
            Rotation3::identity()
        };
        let r1 = w_rot * r_half.inverse();
        let r2 = w_rot * r_half;
        let tx = (r2 * t).x;
        let k = [
            [cam.fx_px, 0.0, cam.cx_px],
            [0.0, cam.fy_px, cam.cy_px],
            [0.0, 0.0, 1.0],
        ];
        let p = |tx_px: f64| {
            [
                [cam.fx_px, 0.0, cam.cx_px, tx_px],
                [0.0, cam.fy_px, cam.cy_px, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ]
        };
        let m3 = |m: &Rotation3<f64>| {
            let m = m.matrix();
            [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)]))
        };
        let camera = |lens: &LensModel, rect: [[f64; 3]; 3], p| CameraCalibration {
            width_px: cam.width_px,
            height_px: cam.height_px,
            k,
            d: lens.coefficients().to_vec(),
            r: rect,
            p,
        };
        StereoCalibration {
            left: camera(&self.optics.left_lens, m3(&r1), p(0.0)),
            right: camera(&self.optics.right_lens, m3(&r2), p(cam.fx_px * tx)),
        }
    }

    /// The camera model.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The camera mount.
    pub fn mount(&self) -> &CameraMount {
        &self.mount
    }

    /// Renders the rectified left and right RGB8 images into caller-owned buffers (each
    /// `width * height * 3` bytes, row-major, interleaved RGB), rayon-parallel over rows,
    /// in the scenario's look (its light, materials, gain, vignetting and noise) for a
    /// standing chair: no motion blur ([`Renderer::render_frame_into`] has it). No
    /// allocation per frame.
    pub fn render_into(
        &self,
        scenario: &Scenario,
        pose: ChairPose,
        t_s: f64,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
    ) -> Result<(), RenderError> {
        let rows = 0..self.camera.height_px as usize;
        self.render_rows_into(scenario, pose, t_s, rows, left_rgb, right_rgb)
    }

    /// Renders only the image rows in `rows` of both images (the buffers are whole
    /// images; other rows are left as they are), in the look as [`Renderer::render_into`]
    /// (noise included: it is a function of the pixel, so strips give the bytes of a
    /// whole frame). A caller that must stay responsive (the capture service beats its
    /// heartbeat between strips) renders a frame in strips.
    pub fn render_rows_into(
        &self,
        scenario: &Scenario,
        pose: ChairPose,
        t_s: f64,
        rows: std::ops::Range<usize>,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
    ) -> Result<(), RenderError> {
        let frame = FrameInput::standing(pose, t_s);
        let look = scenario.look();
        let rows = self.shade_rows(scenario, &look, &frame, rows, left_rgb, right_rgb, None)?;
        if look.camera.has_noise() {
            let row_len = self.camera.width_px as usize * 3;
            for (camera, image) in [(0, left_rgb), (1, right_rgb)] {
                let gain = look.camera.gain_at(look.seed, t_s, camera);
                effects::NoiseModel::new(&look, t_s, camera, gain).apply(
                    &mut image[rows.start * row_len..rows.end * row_len],
                    rows.start * row_len,
                    row_len,
                );
            }
        }
        Ok(())
    }

    /// Renders a whole frame of a chair that moves: [`Renderer::render_into`] plus the
    /// motion blur of the chair's `speed_mps` and `yaw_rate_radps` over the look's
    /// `exposure_s`. With zero motion (or `exposure_s = 0`) the bytes are
    /// `render_into`'s. `scratch` (from [`RenderScratch::new`] for this camera) keeps each
    /// pixel's depth and a copy of the image for the blur.
    pub fn render_frame_into(
        &self,
        scenario: &Scenario,
        frame: &FrameInput,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
        scratch: &mut RenderScratch,
    ) -> Result<(), RenderError> {
        let rows = 0..self.camera.height_px as usize;
        self.render_rows_into_scratch(scenario, frame, rows, left_rgb, right_rgb, scratch)?;
        self.finish_frame(scenario, frame, left_rgb, right_rgb, scratch)
    }

    /// The first half of [`Renderer::render_frame_into`] for the rows in `rows`: shading
    /// (light, materials, gain, vignetting), each pixel's depth kept in `scratch`, no blur
    /// and no noise yet. Render every row of a frame this way (in strips, as the capture
    /// service does), then call [`Renderer::finish_frame`] once with the same `frame`.
    pub fn render_rows_into_scratch(
        &self,
        scenario: &Scenario,
        frame: &FrameInput,
        rows: std::ops::Range<usize>,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
        scratch: &mut RenderScratch,
    ) -> Result<(), RenderError> {
        scratch.check(&self.camera)?;
        let look = scenario.look();
        let (dl, dr) = scratch.depths_mut();
        self.shade_rows(
            scenario,
            &look,
            frame,
            rows,
            left_rgb,
            right_rgb,
            Some((dl, dr)),
        )?;
        Ok(())
    }

    /// The second half of [`Renderer::render_frame_into`], on whole images whose every row
    /// [`Renderer::render_rows_into_scratch`] rendered for this `frame`: the motion blur
    /// (a gather along each pixel's flow over the exposure), then the noise.
    pub fn finish_frame(
        &self,
        scenario: &Scenario,
        frame: &FrameInput,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
        scratch: &mut RenderScratch,
    ) -> Result<(), RenderError> {
        let expected = self.camera.rgb_len();
        check_len("left_rgb", expected, left_rgb.len())?;
        check_len("right_rgb", expected, right_rgb.len())?;
        check_frame(frame)?;
        scratch.check(&self.camera)?;
        let look = scenario.look();
        let moving = frame.speed_mps != 0.0 || frame.yaw_rate_radps != 0.0;
        let row_len = self.camera.width_px as usize * 3;
        for (camera, image) in [(0, left_rgb), (1, right_rgb)] {
            if moving && look.camera.exposure_s > 0.0 {
                let flow = effects::FlowModel::new(
                    &self.camera,
                    &self.mount,
                    camera,
                    frame,
                    look.camera.exposure_s,
                );
                scratch.blur(camera, &flow, image);
            }
            if look.camera.has_noise() {
                let gain = look.camera.gain_at(look.seed, frame.t_s, camera);
                effects::NoiseModel::new(&look, frame.t_s, camera, gain).apply(image, 0, row_len);
            }
        }
        Ok(())
    }

    /// The shading of `rows` (clipped to the image) of both images; with `depth`, each
    /// pixel's depth (the ray parameter, metres; [`MAX_DEPTH_M`] for the sky) too. Returns
    /// the clipped rows.
    #[allow(clippy::too_many_arguments)]
    fn shade_rows(
        &self,
        scenario: &Scenario,
        look: &Look,
        frame: &FrameInput,
        rows: std::ops::Range<usize>,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
        depth: Option<(&mut [f32], &mut [f32])>,
    ) -> Result<std::ops::Range<usize>, RenderError> {
        let expected = self.camera.rgb_len();
        check_len("left_rgb", expected, left_rgb.len())?;
        check_len("right_rgb", expected, right_rgb.len())?;
        check_inputs(scenario, frame.pose, frame.t_s)?;
        check_frame(frame)?;
        let height = self.camera.height_px as usize;
        let rows = rows.start.min(height)..rows.end.min(height);
        let (pose, t_s) = (frame.pose, frame.t_s);
        let left = self.view(scenario, look, pose, t_s, 0);
        let right = self.view(scenario, look, pose, t_s, 1);
        let w = self.camera.width_px as usize;
        let row_len = w * 3;
        let byte_range = rows.start * row_len..rows.end * row_len;
        let pix = rows.start * w..rows.end * w;
        let left_rgb = &mut left_rgb[byte_range.clone()];
        let right_rgb = &mut right_rgb[byte_range];
        let (depth_l, depth_r) = match depth {
            Some((dl, dr)) => (dl.get_mut(pix.clone()), dr.get_mut(pix.clone())),
            None => (None, None),
        };
        let (dl_rows, dr_rows) = (
            depth_rows(depth_l, w, rows.len()),
            depth_rows(depth_r, w, rows.len()),
        );
        if let Some(raw) = &self.raw {
            left_rgb
                .par_chunks_mut(row_len)
                .zip(right_rgb.par_chunks_mut(row_len))
                .zip(
                    raw.left[pix.clone()]
                        .par_chunks(w)
                        .zip(raw.right[pix].par_chunks(w)),
                )
                .zip(dl_rows.zip(dr_rows))
                .enumerate()
                .for_each(|(i, (((l, r), (lp, rp)), (ld, rd)))| {
                    let v = rows.start + i;
                    let lrow = raw.left_rows.get(v).copied().unwrap_or((1, 0));
                    let rrow = raw.right_rows.get(v).copied().unwrap_or((1, 0));
                    self.render_row_raw(&left, v, lp, lrow, l, ld);
                    self.render_row_raw(&right, v, rp, rrow, r, rd);
                });
            return Ok(rows);
        }
        left_rgb
            .par_chunks_mut(row_len)
            .zip(right_rgb.par_chunks_mut(row_len))
            .zip(dl_rows.zip(dr_rows))
            .enumerate()
            .for_each(|(i, ((l, r), (ld, rd)))| {
                self.render_row(&left, rows.start + i, l, ld);
                self.render_row(&right, rows.start + i, r, rd);
            });
        Ok(rows)
    }

    /// Ground truth for the left camera: disparity in pixels (`fx * B / Z`, +inf where the
    /// ray hits nothing) and depth along the optical axis Z (metres, +inf where nothing).
    /// Always of the ideal pinhole pair, also in raw-camera mode.
    pub fn ground_truth_into(
        &self,
        scenario: &Scenario,
        pose: ChairPose,
        t_s: f64,
        disparity_px: &mut [f32],
        depth_m: &mut [f32],
    ) -> Result<(), RenderError> {
        let expected = self.camera.pixel_count();
        check_len("disparity_px", expected, disparity_px.len())?;
        check_len("depth_m", expected, depth_m.len())?;
        check_inputs(scenario, pose, t_s)?;
        // the geometry only: the look and the windows (not obstacles) play no part
        let left = self.view(scenario, &Look::default(), pose, t_s, 0);
        let width = self.camera.width_px as usize;
        let fb = self.camera.fx_px * self.camera.baseline_m;
        disparity_px
            .par_chunks_mut(width)
            .zip(depth_m.par_chunks_mut(width))
            .enumerate()
            .for_each(|(v, (disp_row, depth_row))| {
                let mut cand = [0u16; MAX_OBSTACLES];
                let n = left.row_candidates(v as i32, &mut cand);
                let cand = &cand[..n];
                let Some(&[bx, bz]) = self.row_xz.get(v) else {
                    return;
                };
                let cells = disp_row.iter_mut().zip(depth_row.iter_mut());
                for (u, ((disp, depth), &by)) in cells.zip(&self.col_y).enumerate() {
                    let d = left.ray(bx, by, bz);
                    let (t, surface) = left.trace(cand, u as i32, d);
                    if surface == Surface::Sky {
                        *disp = f32::INFINITY;
                        *depth = f32::INFINITY;
                    } else {
                        *disp = (fb / t) as f32;
                        *depth = t as f32;
                    }
                }
            });
        Ok(())
    }

    /// Renders row `v` of one camera. Pixels go in chunks through two passes, geometry
    /// then texture, which keeps each loop short enough for the CPU to overlap pixels.
    /// With `depth`, each pixel's ray parameter goes there too.
    fn render_row(&self, view: &View, v: usize, out: &mut [u8], mut depth: Option<&mut [f32]>) {
        const CHUNK: usize = 64;
        let mut cand = [0u16; MAX_OBSTACLES];
        let n = view.row_candidates(v as i32, &mut cand);
        let cand = &cand[..n];
        let windows = view.row_windows(v as i32, v as i32);
        let Some(&[bx, bz]) = self.row_xz.get(v) else {
            return;
        };
        let y = (v as f64 - view.cy) / view.fy;
        let y2 = y * y;
        let mut samples = [view.black(); CHUNK];
        let mut cache = NoiseCache::new();
        for (c, (out_chunk, col_chunk)) in out
            .chunks_mut(CHUNK * 3)
            .zip(self.col_y.chunks(CHUNK))
            .enumerate()
        {
            let u0 = c * CHUNK;
            for (k, (sample, &by)) in samples.iter_mut().zip(col_chunk).enumerate() {
                let u = (u0 + k) as i32;
                let d = view.ray(bx, by, bz);
                let hit = view.trace(cand, u, d);
                let (t, surface) = view.trace_windows(windows, u, d, hit);
                *sample = view.sample(t, surface, d);
                if !view.unit_gain {
                    // the column's ray x in the camera is -by
                    view.expose(sample, by * by + y2);
                }
                if let Some(depth) = depth.as_deref_mut() {
                    if let Some(z) = depth.get_mut(u0 + k) {
                        *z = t as f32;
                    }
                }
            }
            shade_rgb_with(
                view.shade_isa,
                &samples[..col_chunk.len()],
                out_chunk,
                &mut cache,
            );
        }
    }

    /// Renders row `v` of a raw camera: per-pixel rays, boxes culled by the ideal rows the
    /// row's rays see (`rows`) and each ray's ideal column.
    fn render_row_raw(
        &self,
        view: &View,
        v: usize,
        pixels: &[RawPixel],
        rows: (i32, i32),
        out: &mut [u8],
        mut depth: Option<&mut [f32]>,
    ) {
        const CHUNK: usize = 64;
        let mut cand = [0u16; MAX_OBSTACLES];
        let n = view.span_candidates(rows, &mut cand);
        let cand = &cand[..n];
        let windows = view.row_windows(rows.0, rows.1);
        let black = view.black();
        let mut samples = [black; CHUNK];
        let mut cache = NoiseCache::new();
        let cam = &self.camera;
        let y = (v as f64 - cam.cy_px) / cam.fy_px;
        let y2 = y * y;
        for (c, (out_chunk, px_chunk)) in out
            .chunks_mut(CHUNK * 3)
            .zip(pixels.chunks(CHUNK))
            .enumerate()
        {
            for (k, (sample, p)) in samples.iter_mut().zip(px_chunk).enumerate() {
                let col = c * CHUNK + k;
                if p.u == NO_RAY {
                    *sample = black;
                    if let Some(z) = depth.as_deref_mut().and_then(|d| d.get_mut(col)) {
                        *z = MAX_DEPTH_M as f32;
                    }
                    continue;
                }
                let d = view.ray(f64::from(p.d[0]), f64::from(p.d[1]), f64::from(p.d[2]));
                let hit = view.trace(cand, p.u, d);
                let (t, surface) = view.trace_windows(windows, p.u, d, hit);
                *sample = view.sample(t, surface, d);
                if !view.unit_gain {
                    let x = (col as f64 - cam.cx_px) / cam.fx_px;
                    view.expose(sample, x * x + y2);
                }
                if let Some(z) = depth.as_deref_mut().and_then(|d| d.get_mut(col)) {
                    *z = t as f32;
                }
            }
            shade_rgb_with(
                view.shade_isa,
                &samples[..px_chunk.len()],
                out_chunk,
                &mut cache,
            );
        }
    }

    /// Prepares camera `camera` (0 left, 1 right: `baseline_m` along the camera's +x) in
    /// `look`.
    fn view(
        &self,
        scenario: &Scenario,
        look: &Look,
        pose: ChairPose,
        t_s: f64,
        camera: usize,
    ) -> View {
        let offset_m = if camera == 0 {
            0.0
        } else {
            self.camera.baseline_m
        };
        let (sin_yaw, cos_yaw) = pose.yaw_rad.sin_cos();
        let cols = self.mount.rotation_columns();
        // world_from_camera rotation columns: yaw applied to the base-frame columns
        let to_world = |v: [f64; 3]| {
            [
                cos_yaw * v[0] - sin_yaw * v[1],
                sin_yaw * v[0] + cos_yaw * v[1],
                v[2],
            ]
        };
        let cam_x = to_world(cols[0]);
        let cam_y = to_world(cols[1]);
        let cam_z = to_world(cols[2]);
        let origin_base = [
            self.mount.forward_m + offset_m * cols[0][0],
            offset_m * cols[0][1],
            self.mount.height_m + offset_m * cols[0][2],
        ];
        let ob = to_world(origin_base);
        let origin = [pose.x_m + ob[0], pose.y_m + ob[1], ob[2]];
        let w = &scenario.world;
        let surfaces = &look.surfaces;
        let gain = look.camera.gain_at(look.seed, t_s, camera);
        let vignetting = look.camera.vignetting;
        let vignette_scale = if vignetting > 0.0 {
            let cam = &self.camera;
            let (w_px, h_px) = (f64::from(cam.width_px - 1), f64::from(cam.height_px - 1));
            let corner_r2 = [(0.0, 0.0), (w_px, 0.0), (0.0, h_px), (w_px, h_px)]
                .iter()
                .map(|&(u, v)| {
                    let x = (u - cam.cx_px) / cam.fx_px;
                    let y = (v - cam.cy_px) / cam.fy_px;
                    x * x + y * y
                })
                .fold(0.0, f64::max);
            let cos4 = 1.0 / ((1.0 + corner_r2) * (1.0 + corner_r2));
            vignetting / (1.0 - cos4).max(1e-12)
        } else {
            0.0
        };
        let ceiling_seed = w.ceiling_texture_seed;
        let mut view = View {
            origin,
            cos_yaw,
            sin_yaw,
            boxes: [FrameBox::default(); MAX_OBSTACLES],
            n_boxes: 0,
            drops: [FrameDrop::default(); MAX_DROPS],
            n_drops: 0,
            windows: [FrameWindow::default(); MAX_WINDOWS],
            n_windows: 0,
            sunlit: false,
            floor: Skin::new(w.floor_texture_seed, &surfaces.floor),
            ceiling_z: w.ceiling_height_m,
            ceiling: Skin::new(ceiling_seed, &surfaces.ceiling),
            sky: [0u64, 1, 2, 3, 4, 5].map(|face| {
                Skin::new(
                    ceiling_seed ^ (face + 1).wrapping_mul(0x9E37_79B9),
                    &surfaces.ceiling,
                )
            }),
            light: look.light,
            gain,
            vignette_scale,
            unit_gain: gain == 1.0 && vignetting == 0.0,
            fx: self.camera.fx_px,
            fy: self.camera.fy_px,
            cy: self.camera.cy_px,
            shade_isa: self.shade_isa,
        };
        let projector = Projector {
            origin,
            axes: [cam_x, cam_y, cam_z],
            camera: self.camera,
            bounds: self.bounds,
        };
        scenario.for_each_obstacle_at(t_s, |b| {
            if view.n_boxes < MAX_OBSTACLES {
                let skin = Skin::new(
                    b.texture_seed,
                    &scenario.surface_look(look, b.kind.list(), b.index),
                );
                view.boxes[view.n_boxes] = frame_box(&b, origin, &projector, skin);
                view.n_boxes += 1;
            }
        });
        // front to back, so a ray can stop testing once the next box starts beyond its hit
        view.boxes[..view.n_boxes].sort_unstable_by(|a, b| a.min_depth.total_cmp(&b.min_depth));
        for (i, d) in w.drops.iter().enumerate().take(MAX_DROPS) {
            let drop_look = scenario.surface_look(look, ItemList::Drops, i);
            view.drops[i] = FrameDrop {
                min: d.min,
                max: d.max,
                depth: d.depth_m,
                side: Skin::new(scenario.drop_texture_seed(i), &drop_look),
                bottom: Skin::new(scenario.drop_texture_seed(i) ^ 0x5EED, &drop_look),
            };
            view.n_drops = i + 1;
        }
        for (i, win) in w.windows.iter().enumerate().take(MAX_WINDOWS) {
            let dx = win.to[0] - win.from[0];
            let dy = win.to[1] - win.from[1];
            let len = dx.hypot(dy);
            let along = [dx / len, dy / len];
            let normal = [-along[1], along[0]];
            let plane = win.from[0] * normal[0] + win.from[1] * normal[1];
            let origin_n = origin[0] * normal[0] + origin[1] * normal[1];
            // drawn a millimetre towards the camera's side
            let side = if origin_n >= plane { 1.0 } else { -1.0 };
            let (sun, sun_strength) = win
                .sun_direction()
                .map_or(([0.0, 0.0, 1.0], 0.0), |s| (s, win.sun_strength));
            let corners = {
                let (a, b) = (win.from, win.to);
                let o = [
                    side * WINDOW_OFFSET_M * normal[0],
                    side * WINDOW_OFFSET_M * normal[1],
                ];
                let c = |p: [f64; 2], z: f64| [p[0] + o[0], p[1] + o[1], z];
                let (lo, hi) = (win.bottom_m, win.top_m);
                [
                    c(a, lo),
                    c(b, lo),
                    c(a, hi),
                    c(b, hi),
                    c(a, lo),
                    c(b, lo),
                    c(a, hi),
                    c(b, hi),
                ]
            };
            let ((u0, u1, v0, v1), _) = projector.rect(&corners);
            view.windows[i] = FrameWindow {
                from: win.from,
                along,
                len,
                normal,
                plane,
                drawn_minus_origin: plane + side * WINDOW_OFFSET_M - origin_n,
                bottom: win.bottom_m,
                top: win.top_m,
                brightness: win.brightness,
                sun,
                sun_strength,
                skin: Skin::new(
                    scenario.window_texture_seed(i),
                    &scenario.window_surface_look(i),
                ),
                u0,
                u1,
                v0,
                v1,
            };
            view.sunlit |= sun_strength > 0.0;
            view.n_windows = i + 1;
        }
        view
    }
}

fn check_len(buffer: &'static str, expected: usize, found: usize) -> Result<(), RenderError> {
    if expected == found {
        Ok(())
    } else {
        Err(RenderError::BufferSize {
            buffer,
            expected,
            found,
        })
    }
}

fn check_inputs(scenario: &Scenario, pose: ChairPose, t_s: f64) -> Result<(), RenderError> {
    for (what, value) in [
        ("pose.x_m", pose.x_m),
        ("pose.y_m", pose.y_m),
        ("pose.yaw_rad", pose.yaw_rad),
        ("t_s", t_s),
    ] {
        if !value.is_finite() {
            return Err(RenderError::NonFinite { what, value });
        }
    }
    let count = scenario.obstacle_count();
    if count > MAX_OBSTACLES {
        return Err(RenderError::TooManyObstacles {
            scenario: scenario.info.name.clone(),
            count,
            max: MAX_OBSTACLES,
        });
    }
    let drops = scenario.world.drops.len();
    if drops > MAX_DROPS {
        return Err(RenderError::TooManyDrops {
            scenario: scenario.info.name.clone(),
            count: drops,
            max: MAX_DROPS,
        });
    }
    let windows = scenario.world.windows.len();
    if windows > MAX_WINDOWS {
        return Err(RenderError::TooManyWindows {
            scenario: scenario.info.name.clone(),
            count: windows,
            max: MAX_WINDOWS,
        });
    }
    Ok(())
}

fn check_frame(frame: &FrameInput) -> Result<(), RenderError> {
    for (what, value) in [
        ("speed_mps", frame.speed_mps),
        ("yaw_rate_radps", frame.yaw_rate_radps),
    ] {
        if !value.is_finite() {
            return Err(RenderError::NonFinite { what, value });
        }
    }
    Ok(())
}

/// The rows of a depth buffer `width` wide as a parallel iterator of `Some(row)`, or `rows`
/// times `None` without one.
fn depth_rows(
    depth: Option<&mut [f32]>,
    width: usize,
    rows: usize,
) -> impl IndexedParallelIterator<Item = Option<&mut [f32]>> {
    match depth {
        Some(d) => rayon::iter::Either::Left(d.par_chunks_mut(width.max(1)).map(Some)),
        None => rayon::iter::Either::Right(rayon::iter::repeat_n((), rows).map(|()| None)),
    }
}

/// Projects world points into one camera's image.
struct Projector {
    origin: [f64; 3],
    /// camera x, y, z axes in the world
    axes: [[f64; 3]; 3],
    camera: CameraModel,
    bounds: CullBounds,
}

impl Projector {
    fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let r = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        let dot = |a: [f64; 3]| a[0] * r[0] + a[1] * r[1] + a[2] * r[2];
        [dot(self.axes[0]), dot(self.axes[1]), dot(self.axes[2])]
    }

    /// The inclusive pixel rectangle covering the part of a convex solid (given by its 8
    /// corners, index bits = which extreme per axis) in front of the near plane, and the
    /// smallest depth of that part.
    fn rect(&self, corners_world: &[[f64; 3]; 8]) -> ((i32, i32, i32, i32), f64) {
        let cam = corners_world.map(|p| self.to_camera(p));
        let mut umin = f64::INFINITY;
        let mut umax = f64::NEG_INFINITY;
        let mut vmin = f64::INFINITY;
        let mut vmax = f64::NEG_INFINITY;
        let mut zmin = f64::INFINITY;
        let mut add = |p: [f64; 3]| {
            zmin = zmin.min(p[2]);
            let u = self.camera.cx_px + self.camera.fx_px * p[0] / p[2];
            let v = self.camera.cy_px + self.camera.fy_px * p[1] / p[2];
            umin = umin.min(u);
            umax = umax.max(u);
            vmin = vmin.min(v);
            vmax = vmax.max(v);
        };
        for (i, p) in cam.iter().enumerate() {
            if p[2] >= NEAR_M {
                add(*p);
            }
            for bit in [1usize, 2, 4] {
                let j = i ^ bit;
                if j > i {
                    let q = cam[j];
                    if (p[2] >= NEAR_M) != (q[2] >= NEAR_M) {
                        let k = (NEAR_M - p[2]) / (q[2] - p[2]);
                        add([p[0] + k * (q[0] - p[0]), p[1] + k * (q[1] - p[1]), NEAR_M]);
                    }
                }
            }
        }
        // the ideal image (or, in raw mode, the wider ideal range the rays see) plus margin
        let clamp =
            |x: f64, (lo, hi): (i32, i32)| x.clamp(f64::from(lo) - 2.0, f64::from(hi) + 3.0);
        let (bu, bv) = (self.bounds.u, self.bounds.v);
        if umin > umax || vmin > vmax {
            return ((1, 0, 1, 0), f64::INFINITY);
        }
        // one pixel of margin for rounding in the projection
        let u0 = (clamp(umin, bu).floor() as i32 - 1).max(bu.0);
        let u1 = (clamp(umax, bu).ceil() as i32 + 1).min(bu.1);
        let v0 = (clamp(vmin, bv).floor() as i32 - 1).max(bv.0);
        let v1 = (clamp(vmax, bv).ceil() as i32 + 1).min(bv.1);
        ((u0, u1, v0, v1), zmin)
    }
}

fn frame_box(b: &OrientedBox, origin: [f64; 3], projector: &Projector, skin: Skin) -> FrameBox {
    let mut h = b.half_size_m;
    let quarter = std::f64::consts::FRAC_PI_2;
    let turns = (b.yaw_rad / quarter).round();
    let aligned = (b.yaw_rad - turns * quarter).abs() < 1e-12;
    let (sin, cos) = if aligned {
        if (turns as i64).rem_euclid(2) == 1 {
            h.swap(0, 1);
        }
        (0.0, 1.0)
    } else {
        b.yaw_rad.sin_cos()
    };
    let centre = [b.centre_xy_m[0], b.centre_xy_m[1], b.z_bottom_m + h[2]];
    let r = [
        origin[0] - centre[0],
        origin[1] - centre[1],
        origin[2] - centre[2],
    ];
    let o = [cos * r[0] + sin * r[1], -sin * r[0] + cos * r[1], r[2]];
    let mut corners = [[0.0; 3]; 8];
    for (i, c) in corners.iter_mut().enumerate() {
        let lx = if i & 1 == 0 { -h[0] } else { h[0] };
        let ly = if i & 2 == 0 { -h[1] } else { h[1] };
        let lz = if i & 4 == 0 { -h[2] } else { h[2] };
        *c = [
            centre[0] + cos * lx - sin * ly,
            centre[1] + sin * lx + cos * ly,
            centre[2] + lz,
        ];
    }
    let ((u0, u1, v0, v1), min_depth) = projector.rect(&corners);
    FrameBox {
        o,
        h,
        inv_h: h.map(|x| 1.0 / x),
        min_depth,
        cos,
        sin,
        aligned,
        u0,
        u1,
        v0,
        v1,
        skin,
    }
}

impl View {
    /// Indices of the boxes whose rectangle spans row `v`.
    #[inline]
    fn row_candidates(&self, v: i32, out: &mut [u16; MAX_OBSTACLES]) -> usize {
        self.span_candidates((v, v), out)
    }

    /// Indices of the boxes whose rectangle overlaps the rows `v0..=v1`.
    #[inline]
    fn span_candidates(&self, (v0, v1): (i32, i32), out: &mut [u16; MAX_OBSTACLES]) -> usize {
        let mut n = 0;
        for (i, b) in self.boxes[..self.n_boxes].iter().enumerate() {
            if b.v0 <= v1 && v0 <= b.v1 && b.u0 <= b.u1 {
                out[n] = i as u16;
                n += 1;
            }
        }
        n
    }

    /// World-frame ray direction from its base-frame components.
    #[inline]
    fn ray(&self, bx: f64, by: f64, bz: f64) -> [f64; 3] {
        [
            self.cos_yaw * bx - self.sin_yaw * by,
            self.sin_yaw * bx + self.cos_yaw * by,
            bz,
        ]
    }

    /// Nearest hit along `origin + t d` (t = depth along the optical axis). `cand` are the
    /// indices of the boxes that may cover this pixel's row, front to back.
    #[inline]
    fn trace(&self, cand: &[u16], u: i32, d: [f64; 3]) -> (f64, Surface) {
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best_t = MAX_DEPTH_M;
        let mut best = Surface::Sky;
        // the floor (or a pit in it) or the ceiling first: it bounds the box search
        let oz = self.origin[2];
        if d[2] < 0.0 && oz > 0.0 {
            let t_floor = -oz * inv[2];
            if t_floor < best_t {
                let px = self.origin[0] + t_floor * d[0];
                let py = self.origin[1] + t_floor * d[1];
                match self.drop_at(px, py) {
                    None => {
                        best_t = t_floor;
                        best = Surface::Floor;
                    }
                    Some(k) => {
                        if let Some((t, face)) = self.pit_exit(k, inv) {
                            if t < best_t {
                                best_t = t;
                                best = Surface::Pit(k as u8, face);
                            }
                        }
                    }
                }
            }
        } else if d[2] > 0.0 {
            if let Some(cz) = self.ceiling_z {
                if cz > oz {
                    let t_ceiling = (cz - oz) * inv[2];
                    if t_ceiling < best_t {
                        best_t = t_ceiling;
                        best = Surface::Ceiling;
                    }
                }
            }
        }
        for &i in cand {
            let Some(b) = self.boxes.get(usize::from(i)) else {
                continue;
            };
            if b.min_depth >= best_t {
                // sorted front to back: every later box starts farther away
                break;
            }
            if u < b.u0 || u > b.u1 {
                continue;
            }
            let (ix, iy) = if b.aligned {
                (inv[0], inv[1])
            } else {
                let lx = b.cos * d[0] + b.sin * d[1];
                let ly = -b.sin * d[0] + b.cos * d[1];
                (1.0 / lx, 1.0 / ly)
            };
            let tx0 = (-b.h[0] - b.o[0]) * ix;
            let tx1 = (b.h[0] - b.o[0]) * ix;
            let ty0 = (-b.h[1] - b.o[1]) * iy;
            let ty1 = (b.h[1] - b.o[1]) * iy;
            let tz0 = (-b.h[2] - b.o[2]) * inv[2];
            let tz1 = (b.h[2] - b.o[2]) * inv[2];
            let near = tx0.min(tx1).max(ty0.min(ty1)).max(tz0.min(tz1));
            let far = tx0.max(tx1).min(ty0.max(ty1)).min(tz0.max(tz1));
            if near <= far && near > NEAR_M && near < best_t {
                best_t = near;
                best = Surface::Box(i);
            }
        }
        (best_t, best)
    }

    #[inline]
    fn drop_at(&self, x: f64, y: f64) -> Option<usize> {
        self.drops[..self.n_drops]
            .iter()
            .position(|d| x >= d.min[0] && x <= d.max[0] && y >= d.min[1] && y <= d.max[1])
    }

    /// Where a ray that entered drop `k` through its top leaves the pit: (t, face).
    #[inline]
    fn pit_exit(&self, k: usize, inv: [f64; 3]) -> Option<(f64, u8)> {
        let p = self.drops.get(k)?;
        let o = self.origin;
        // choose the exit side by the sign of the inverse (a zero component may be -0.0)
        let (tx, fx) = if inv[0] >= 0.0 {
            ((p.max[0] - o[0]) * inv[0], 1)
        } else {
            ((p.min[0] - o[0]) * inv[0], 0)
        };
        let (ty, fy) = if inv[1] >= 0.0 {
            ((p.max[1] - o[1]) * inv[1], 3)
        } else {
            ((p.min[1] - o[1]) * inv[1], 2)
        };
        let tz = (-p.depth - o[2]) * inv[2];
        // a zero component gives an infinite (or NaN) exit along that axis: never the nearest
        let tx = if tx.is_nan() { f64::INFINITY } else { tx };
        let ty = if ty.is_nan() { f64::INFINITY } else { ty };
        let mut best = (tz, 4u8);
        if tx < best.0 {
            best = (tx, fx);
        }
        if ty < best.0 {
            best = (ty, fy);
        }
        Some(best)
    }

    /// The texture lookup and light of a hit (the geometric half of shading), before the
    /// camera's gain and vignetting ([`View::expose`]).
    #[inline]
    fn sample(&self, t: f64, surface: Surface, d: [f64; 3]) -> Lookup<'_> {
        let p = [
            self.origin[0] + t * d[0],
            self.origin[1] + t * d[1],
            self.origin[2] + t * d[2],
        ];
        // the skin, texture coordinates, normal, and whether sunlight can reach it
        let (skin, uv, n, sun) = match surface {
            Surface::Sky => return self.sky(d),
            Surface::Window(k) => return self.window_sample(usize::from(k), t, p, d),
            Surface::Floor => (&self.floor, [p[0], p[1]], [0.0, 0.0, 1.0], true),
            Surface::Ceiling => (&self.ceiling, [p[0], p[1]], [0.0, 0.0, -1.0], false),
            Surface::Pit(k, face) => {
                let Some(drop) = self.drops.get(usize::from(k)) else {
                    return self.sky(d);
                };
                let (skin, uv, n) = match face {
                    0 => (&drop.side, [p[1], p[2]], [1.0, 0.0, 0.0]),
                    1 => (&drop.side, [p[1], p[2]], [-1.0, 0.0, 0.0]),
                    2 => (&drop.side, [p[0], p[2]], [0.0, 1.0, 0.0]),
                    3 => (&drop.side, [p[0], p[2]], [0.0, -1.0, 0.0]),
                    _ => (&drop.bottom, [p[0], p[1]], [0.0, 0.0, 1.0]),
                };
                (skin, uv, n, true)
            }
            Surface::Box(i) => {
                let Some(b) = self.boxes.get(usize::from(i)) else {
                    return self.sky(d);
                };
                let dl = [
                    b.cos * d[0] + b.sin * d[1],
                    -b.sin * d[0] + b.cos * d[1],
                    d[2],
                ];
                let l = [b.o[0] + t * dl[0], b.o[1] + t * dl[1], b.o[2] + t * dl[2]];
                // the face is the axis where the point is relatively nearest the surface
                let rx = (l[0] * b.inv_h[0]).abs();
                let ry = (l[1] * b.inv_h[1]).abs();
                let rz = (l[2] * b.inv_h[2]).abs();
                let (uv, nl) = if rx >= ry && rx >= rz {
                    ([l[1], l[2]], [l[0].signum(), 0.0, 0.0])
                } else if ry >= rz {
                    ([l[0], l[2]], [0.0, l[1].signum(), 0.0])
                } else {
                    ([l[0], l[1]], [0.0, 0.0, l[2].signum()])
                };
                let nw = [
                    b.cos * nl[0] - b.sin * nl[1],
                    b.sin * nl[0] + b.cos * nl[1],
                    nl[2],
                ];
                (&b.skin, uv, nw, true)
            }
        };
        let dn = (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]).abs();
        // footprint of one pixel on the surface: Z / f on a fronto-parallel plane, stretched
        // by 1 / sqrt(|d . n|) (geometric mean of the two axes) when inclined
        let footprint = t / (self.fx * dn.max(MIN_INCIDENCE).sqrt());
        let light = &self.light;
        let l = light.direction;
        let lambert = (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0);
        let mut shade = light.ambient + light.directional * lambert;
        if sun && self.sunlit {
            shade += self.sunlight(p, n);
        }
        let add = match skin.material {
            Material::Matte => 0.0,
            shiny => self.specular(shiny, p, n, d),
        };
        Lookup {
            tex: &skin.tex,
            uv_m: [uv[0] * skin.inv_scale, uv[1] * skin.inv_scale],
            footprint_m: footprint * skin.inv_scale,
            gain: shade * 255.0,
            contrast: skin.contrast,
            add,
        }
    }

    /// The sunlight at `p` (normal `n`) through every sunlit window: `sun_strength * max(0,
    /// n . sun)` where the ray towards the sun passes through the window (no occlusion).
    #[inline]
    fn sunlight(&self, p: [f64; 3], n: [f64; 3]) -> f64 {
        let mut sum = 0.0;
        for w in &self.windows[..self.n_windows] {
            if w.sun_strength > 0.0 && w.crossing(p, w.sun).is_some() {
                let ns = n[0] * w.sun[0] + n[1] * w.sun[1] + n[2] * w.sun[2];
                sum += w.sun_strength * ns.max(0.0);
            }
        }
        sum
    }

    /// The light a shiny surface adds at `p` (normal `n`, view ray `d`), byte units before
    /// the camera: the Blinn-Phong highlight of the directional light and, when glossy,
    /// the mirror image of the windows (see [`crate::look`]).
    #[inline]
    fn specular(&self, material: Material, p: [f64; 3], n: [f64; 3], d: [f64; 3]) -> f64 {
        let light = &self.light;
        let l = light.direction;
        let d_len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let (k, shininess) = match material {
            Material::Glossy => (GLOSSY_SPECULAR, GLOSSY_SHININESS),
            _ => (SATIN_SPECULAR, SATIN_SHININESS),
        };
        let mut add = 0.0;
        let ndl = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
        if ndl > 0.0 && light.directional > 0.0 {
            // half vector of the light and the direction to the camera (-d)
            let h = [
                l[0] - d[0] / d_len,
                l[1] - d[1] / d_len,
                l[2] - d[2] / d_len,
            ];
            let h_len = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
            if h_len > 0.0 {
                let nh = (n[0] * h[0] + n[1] * h[1] + n[2] * h[2]) / h_len;
                if nh > 0.0 {
                    add += k * light.directional * nh.powi(shininess) * 255.0;
                }
            }
        }
        if material == Material::Glossy && self.n_windows > 0 {
            let dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
            let r = [
                d[0] - 2.0 * dn * n[0],
                d[1] - 2.0 * dn * n[1],
                d[2] - 2.0 * dn * n[2],
            ];
            let mut nearest = (f64::INFINITY, 0.0);
            for w in &self.windows[..self.n_windows] {
                if let Some(s) = w.crossing(p, r) {
                    if s < nearest.0 {
                        nearest = (s, w.brightness);
                    }
                }
            }
            if nearest.0.is_finite() {
                let cos = (dn.abs() / d_len).min(1.0);
                let fresnel = GLOSSY_R0 + (1.0 - GLOSSY_R0) * (1.0 - cos).powi(5);
                add += fresnel * nearest.1 * 255.0;
            }
        }
        add
    }

    /// A window's pixel: its brightness times its albedo over the texture mean (so a
    /// plain white window is `brightness * 255`), whatever the light.
    #[inline]
    fn window_sample(&self, k: usize, t: f64, p: [f64; 3], d: [f64; 3]) -> Lookup<'_> {
        let Some(w) = self.windows.get(k) else {
            return self.sky(d);
        };
        let a = (p[0] - w.from[0]) * w.along[0] + (p[1] - w.from[1]) * w.along[1];
        let dn = (d[0] * w.normal[0] + d[1] * w.normal[1]).abs();
        let footprint = t / (self.fx * dn.max(MIN_INCIDENCE).sqrt());
        let s = &w.skin;
        Lookup {
            tex: &s.tex,
            uv_m: [a * s.inv_scale, p[2] * s.inv_scale],
            footprint_m: footprint * s.inv_scale,
            gain: w.brightness * 255.0 / f64::from(MEAN),
            contrast: s.contrast,
            add: 0.0,
        }
    }

    /// The sky at infinity: a cube map of the direction, so both cameras see the same
    /// colour for the same direction (zero disparity). It has the ceiling's look and the
    /// look's full light (ambient plus directional, as a surface facing the light).
    #[inline]
    fn sky(&self, d: [f64; 3]) -> Lookup<'_> {
        let a = d.map(f64::abs);
        let (face, uv) = if a[2] >= a[0] && a[2] >= a[1] {
            (if d[2] > 0.0 { 4 } else { 5 }, [d[0] / a[2], d[1] / a[2]])
        } else if a[0] >= a[1] {
            (if d[0] > 0.0 { 0 } else { 1 }, [d[1] / a[0], d[2] / a[0]])
        } else {
            (if d[1] > 0.0 { 2 } else { 3 }, [d[0] / a[1], d[2] / a[1]])
        };
        let skin = self.sky.get(face).unwrap_or(&self.ceiling);
        Lookup {
            tex: &skin.tex,
            uv_m: [
                uv[0] * SKY_DISTANCE_M * skin.inv_scale,
                uv[1] * SKY_DISTANCE_M * skin.inv_scale,
            ],
            footprint_m: SKY_DISTANCE_M / self.fx * skin.inv_scale,
            gain: SKY_GAIN * (self.light.ambient + self.light.directional) * 255.0,
            contrast: skin.contrast,
            add: 0.0,
        }
    }

    /// A black pixel (no ray reaches it).
    #[inline]
    fn black(&self) -> Lookup<'_> {
        Lookup {
            tex: &self.floor.tex,
            uv_m: [0.0; 2],
            footprint_m: 1.0,
            gain: 0.0,
            contrast: 1.0,
            add: 0.0,
        }
    }

    /// The camera's gain and vignetting on a lookup whose ray has `r2 = x^2 + y^2` in
    /// normalised image coordinates.
    #[inline]
    fn expose(&self, sample: &mut Lookup<'_>, r2: f64) {
        let mut f = self.gain;
        if self.vignette_scale > 0.0 {
            let q = 1.0 + r2;
            f *= 1.0 - self.vignette_scale * (1.0 - 1.0 / (q * q));
        }
        sample.gain *= f;
        sample.add *= f;
    }

    /// Bit mask of the windows whose rectangle overlaps the rows `v0..=v1`.
    #[inline]
    fn row_windows(&self, v0: i32, v1: i32) -> u16 {
        let mut mask = 0u16;
        for (i, w) in self.windows[..self.n_windows].iter().enumerate() {
            if w.v0 <= v1 && v0 <= w.v1 && w.u0 <= w.u1 {
                mask |= 1 << i;
            }
        }
        mask
    }

    /// `hit` (the nearest hit of [`View::trace`]), or a window of `mask` in front of it.
    #[inline]
    fn trace_windows(&self, mask: u16, u: i32, d: [f64; 3], hit: (f64, Surface)) -> (f64, Surface) {
        if mask == 0 {
            return hit;
        }
        let (mut best_t, mut best) = hit;
        for (i, w) in self.windows[..self.n_windows].iter().enumerate() {
            if mask & (1 << i) == 0 || u < w.u0 || u > w.u1 {
                continue;
            }
            let den = d[0] * w.normal[0] + d[1] * w.normal[1];
            if den == 0.0 {
                continue;
            }
            let t = w.drawn_minus_origin / den;
            if !(t > NEAR_M && t < best_t) {
                continue;
            }
            let p = [
                self.origin[0] + t * d[0],
                self.origin[1] + t * d[1],
                self.origin[2] + t * d[2],
            ];
            let a = (p[0] - w.from[0]) * w.along[0] + (p[1] - w.from[1]) * w.along[1];
            if a >= 0.0 && a <= w.len && p[2] >= w.bottom && p[2] <= w.top {
                best_t = t;
                best = Surface::Window(i as u8);
            }
        }
        (best_t, best)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::scenario::parse_scenario;

    fn scenario(world: &str) -> Scenario {
        parse_scenario(&format!("[scenario]\nname = \"test\"\n{world}"), "test").unwrap()
    }

    fn gt(r: &Renderer, s: &Scenario, pose: ChairPose, t: f64) -> (Vec<f32>, Vec<f32>) {
        let n = r.camera().pixel_count();
        let mut disp = vec![0.0; n];
        let mut depth = vec![0.0; n];
        r.ground_truth_into(s, pose, t, &mut disp, &mut depth)
            .unwrap();
        (disp, depth)
    }

    fn render(r: &Renderer, s: &Scenario, pose: ChairPose, t: f64) -> (Vec<u8>, Vec<u8>) {
        let n = r.camera().rgb_len();
        let mut left = vec![0; n];
        let mut right = vec![0; n];
        r.render_into(s, pose, t, &mut left, &mut right).unwrap();
        (left, right)
    }

    fn default_renderer() -> Renderer {
        Renderer::new(CameraModel::default(), CameraMount::default()).unwrap()
    }

    #[test]
    fn flat_floor_has_the_analytic_disparity() {
        let r = default_renderer();
        let s = scenario("");
        let (disp, depth) = gt(&r, &s, ChairPose::default(), 0.0);
        let cam = CameraModel::default();
        let pitch = 10f64.to_radians();
        for (u, v) in [(320u32, 400u32), (10, 300), (600, 479), (320, 260)] {
            let b = (f64::from(v) - 240.0) / 493.0;
            // camera ray z in base = -sin(p) - b cos(p); the floor is 1.0 m below
            let z = 1.0 / (pitch.sin() + b * pitch.cos());
            let want = cam.fx_px * cam.baseline_m / z;
            let i = (v * cam.width_px + u) as usize;
            assert!(
                (f64::from(disp[i]) - want).abs() < 0.01,
                "({u},{v}) {} vs {want}",
                disp[i]
            );
            assert!((f64::from(depth[i]) - z).abs() < 1e-4 * z, "({u},{v})");
        }
        // above the horizon nothing is hit
        let top = 5 * cam.width_px as usize + 320;
        assert!(disp[top].is_infinite() && depth[top].is_infinite());
    }

    #[test]
    fn wall_ahead_has_the_analytic_depth() {
        let r = default_renderer();
        // near face of the wall at x = 4.0 m
        let s = scenario("[[world.boxes]]\ncentre = [4.05, 0]\nsize_m = [0.1, 20, 5]\n");
        let (disp, depth) = gt(&r, &s, ChairPose::default(), 0.0);
        let pitch = 10f64.to_radians();
        for (u, v) in [(320u32, 240u32), (100, 100), (500, 260)] {
            let b = (f64::from(v) - 240.0) / 493.0;
            let z = (4.0 - 0.30) / (pitch.cos() - b * pitch.sin());
            let i = (v * 640 + u) as usize;
            assert!(
                (f64::from(depth[i]) - z).abs() < 1e-5 * z,
                "({u},{v}) {} vs {z}",
                depth[i]
            );
            let want = 493.0 * 0.12 / z;
            assert!((f64::from(disp[i]) - want).abs() < 0.01, "({u},{v})");
        }
    }

    #[test]
    fn rotated_chair_sees_the_same_wall() {
        // the same wall straight ahead of a chair turned to face +y
        let r = default_renderer();
        let s = scenario(
            "[[world.boxes]]\ncentre = [0, 4.05]\nsize_m = [20, 0.1, 5]\nyaw_rad = 0.3\n\
             [[world.boxes]]\ncentre = [1, 1.05]\nsize_m = [0.1, 0.1, 0.1]\nz_bottom_m = 3\n",
        );
        let s_ref = scenario("[[world.boxes]]\ncentre = [0, 4.05]\nsize_m = [20, 0.1, 5]\n");
        let pose = ChairPose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let (_, depth) = gt(&r, &s_ref, pose, 0.0);
        let pitch = 10f64.to_radians();
        let z = (4.0 - 0.30) / pitch.cos();
        let i = 240 * 640 + 320;
        assert!((f64::from(depth[i]) - z).abs() < 1e-5 * z);
        // an oriented (non-axis-aligned) box is hit too
        let (_, depth2) = gt(&r, &s, pose, 0.0);
        assert!(depth2[i].is_finite());
    }

    #[test]
    fn right_image_is_the_left_shifted_by_the_disparity() {
        let cam = CameraModel::default();
        let mount = CameraMount {
            pitch_down_rad: 0.0,
            ..CameraMount::default()
        };
        let r = Renderer::new(cam, mount).unwrap();
        let d_px = 20.0;
        let z = cam.fx_px * cam.baseline_m / d_px;
        let near_face = mount.forward_m + z;
        let s = scenario(&format!(
            "[[world.boxes]]\ncentre = [{}, 0]\nsize_m = [0.2, 30, 6]\ntexture_seed = 99\n",
            near_face + 0.1
        ));
        let (disp, _) = gt(&r, &s, ChairPose::default(), 0.0);
        assert!((f64::from(disp[240 * 640 + 320]) - d_px).abs() < 1e-3);
        let (left, right) = render(&r, &s, ChairPose::default(), 0.0);
        let mut differ = 0;
        let mut checked = 0;
        for v in (10..400).step_by(23) {
            for u in (40..620).step_by(7) {
                let l = (v * 640 + u) * 3;
                let rr = (v * 640 + u - 20) * 3;
                for c in 0..3 {
                    let a = i32::from(left[l + c]);
                    let b = i32::from(right[rr + c]);
                    assert!((a - b).abs() <= 1, "({u},{v}) channel {c}: {a} vs {b}");
                    if left[l + c] != right[l + c] {
                        differ += 1;
                    }
                    checked += 1;
                }
            }
        }
        // the wall is textured: without the shift the images differ almost everywhere
        assert!(differ * 10 > checked * 8, "{differ} of {checked}");
    }

    #[test]
    fn sky_is_textured_at_zero_disparity() {
        let r = default_renderer();
        let s = scenario("");
        let (left, right) = render(&r, &s, ChairPose::default(), 0.0);
        let (disp, _) = gt(&r, &s, ChairPose::default(), 0.0);
        // the top rows look above the horizon: nothing is hit there
        let rows = 0..40usize;
        assert!(rows.clone().all(|v| disp[v * 640 + 320].is_infinite()));
        let top = &left[..40 * 640 * 3];
        assert_eq!(
            top,
            &right[..40 * 640 * 3],
            "the sky must not shift between the cameras"
        );
        let distinct: std::collections::HashSet<&[u8]> = top.chunks(3).collect();
        assert!(
            distinct.len() > 1000,
            "sky is flat: {} colours",
            distinct.len()
        );
    }

    #[test]
    fn mover_position_changes_with_time() {
        let r = default_renderer();
        let s = scenario(
            "[[world.movers]]\nsize_m = [0.5, 0.4, 1.7]\nfrom = [3, 2]\nto = [3, -2]\nspeed_mps = 1.0\n",
        );
        let i = 240 * 640 + 320;
        let (_, at0) = gt(&r, &s, ChairPose::default(), 0.0);
        let (_, at2) = gt(&r, &s, ChairPose::default(), 2.0);
        // at t = 0 the mover is off to the left: the centre pixel sees the floor far away
        let pitch = 10f64.to_radians();
        assert!((f64::from(at0[i]) - 1.0 / pitch.sin()).abs() < 1e-3);
        // at t = 2 s it is straight ahead; its near face is at x = 2.75 m
        let z = (2.75 - 0.30) / pitch.cos();
        assert!((f64::from(at2[i]) - z).abs() < 1e-4, "{} vs {z}", at2[i]);
        let (l0, _) = render(&r, &s, ChairPose::default(), 0.0);
        let (l2, _) = render(&r, &s, ChairPose::default(), 2.0);
        assert_ne!(l0, l2);
    }

    #[test]
    fn drop_off_lowers_the_floor() {
        let r = default_renderer();
        let s = scenario("[[world.drops]]\nmin = [2, -5]\nmax = [9, 5]\ndepth_m = 0.10\n");
        let (_, depth) = gt(&r, &s, ChairPose::default(), 0.0);
        let pitch = 10f64.to_radians();
        // the centre row looks at the floor about 5.7 m ahead: inside the drop
        let i = 240 * 640 + 320;
        let z = 1.10 / pitch.sin();
        assert!(
            (f64::from(depth[i]) - z).abs() < 1e-3,
            "{} vs {z}",
            depth[i]
        );
        // just beyond the near edge (x = 2 m) the ray falls into the pit and meets its
        // bottom (the near step face looks away from the camera)
        let tan = pitch.tan();
        let b_edge = (1.0 - 1.7 * tan) / (1.7 + tan);
        let v_beyond = (240.0 + 493.0 * b_edge).floor() as usize - 1;
        let bv = (v_beyond as f64 - 240.0) / 493.0;
        let z_bottom = 1.1 / (pitch.sin() + bv * pitch.cos());
        let j = v_beyond * 640 + 320;
        assert!(
            (f64::from(depth[j]) - z_bottom).abs() < 1e-4,
            "{} vs {z_bottom}",
            depth[j]
        );
        // near the far edge (x = 9 m) the ray meets the step face coming back up
        let bf = (211.0 - 240.0) / 493.0;
        let z_face = (9.0 - 0.3) / (pitch.cos() - bf * pitch.sin());
        let f = 211 * 640 + 320;
        assert!(
            (f64::from(depth[f]) - z_face).abs() < 1e-4,
            "{} vs {z_face}",
            depth[f]
        );
        // floor before the drop is unchanged
        let k = 470 * 640 + 320;
        let bk = (470.0 - 240.0) / 493.0;
        let zk = 1.0 / (pitch.sin() + bk * pitch.cos());
        assert!((f64::from(depth[k]) - zk).abs() < 1e-4);
    }

    #[test]
    fn ceiling_is_hit_when_configured() {
        let r = default_renderer();
        let s = scenario("[world]\nceiling_height_m = 2.5\n");
        let (disp, depth) = gt(&r, &s, ChairPose::default(), 0.0);
        let pitch = 10f64.to_radians();
        let v = 10usize;
        let b = (v as f64 - 240.0) / 493.0;
        let z = 1.5 / (-pitch.sin() - b * pitch.cos());
        let i = v * 640 + 320;
        assert!(
            (f64::from(depth[i]) - z).abs() < 1e-4,
            "{} vs {z}",
            depth[i]
        );
        assert!(disp[i].is_finite());
    }

    #[test]
    fn bar_is_seen_floating() {
        let r = default_renderer();
        let s = scenario(
            "[[world.bars]]\nfrom = [3, -1]\nto = [3, 1]\nheight_m = 1.2\nthickness_m = 0.05\n",
        );
        let (_, depth) = gt(&r, &s, ChairPose::default(), 0.0);
        let pitch = 10f64.to_radians();
        // the bar's centre line (x = 3, z = 1.225) is seen at this row
        let cam = [3.0 - 0.3, 1.225 - 1.0];
        let zc = cam[0] * pitch.cos() - cam[1] * pitch.sin();
        let yc = -(cam[0] * pitch.sin() + cam[1] * pitch.cos());
        let v = (240.0 + 493.0 * yc / zc).round() as usize;
        // its near face is at x = 2.975 m: depth (2.975 - 0.3) cos p - (z - 1) sin p
        let d = f64::from(depth[v * 640 + 320]);
        let want = 2.675 * pitch.cos() - 0.225 * pitch.sin();
        assert!((d - want).abs() < 0.01, "{d} vs {want}");
        // a few rows above and below it the floor or the sky is seen, far beyond
        assert!(depth[(v - 6) * 640 + 320] > 4.0);
        assert!(depth[(v + 6) * 640 + 320] > 4.0);
    }

    #[test]
    fn parallel_rows_match_a_sequential_render() {
        let r = default_renderer();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios/corridor.toml");
        let s = crate::scenario::load_scenario(&path).unwrap();
        let pose = ChairPose {
            x_m: 0.5,
            y_m: 0.1,
            yaw_rad: 0.1,
        };
        let (left, right) = render(&r, &s, pose, 7.0);
        let look = s.look();
        let view_l = r.view(&s, &look, pose, 7.0, 0);
        let view_r = r.view(&s, &look, pose, 7.0, 1);
        let mut seq_l = vec![0u8; r.camera().rgb_len()];
        let mut seq_r = vec![0u8; r.camera().rgb_len()];
        for (v, (l, rr)) in seq_l
            .chunks_mut(640 * 3)
            .zip(seq_r.chunks_mut(640 * 3))
            .enumerate()
        {
            r.render_row(&view_l, v, l, None);
            r.render_row(&view_r, v, rr, None);
        }
        assert!(left == seq_l && right == seq_r);
        // culling by rectangles changes nothing: trace every box at every pixel
        let all: Vec<u16> = (0..view_l.n_boxes as u16).collect();
        let mut unculled = view_l.boxes;
        for b in unculled.iter_mut() {
            (b.u0, b.u1, b.v0, b.v1) = (0, 639, 0, 479);
        }
        let view_all = View {
            boxes: unculled,
            ..view_l
        };
        for v in (0..480).step_by(7) {
            let [bx, bz] = r.row_xz[v];
            for u in 0..640 {
                let d = view_all.ray(bx, r.col_y[u], bz);
                let a = view_all.trace(&all, u as i32, d);
                let mut cand = [0u16; MAX_OBSTACLES];
                let n = view_l.row_candidates(v as i32, &mut cand);
                let b = view_l.trace(&cand[..n], u as i32, d);
                assert_eq!(a, b, "pixel ({u},{v})");
            }
        }
        // and the corridor render is textured, not flat
        let distinct: std::collections::HashSet<&[u8]> = left.chunks(3).collect();
        assert!(distinct.len() > 5000, "{}", distinct.len());
    }

    #[test]
    fn buffer_sizes_are_checked() {
        let r = default_renderer();
        let s = scenario("");
        let mut small = vec![0u8; 10];
        let mut ok = vec![0u8; r.camera().rgb_len()];
        let err = r
            .render_into(&s, ChairPose::default(), 0.0, &mut small, &mut ok)
            .unwrap_err();
        assert!(
            matches!(
                err,
                RenderError::BufferSize {
                    buffer: "left_rgb",
                    expected: 921_600,
                    found: 10
                }
            ),
            "{err}"
        );
        let mut ok2 = vec![0u8; r.camera().rgb_len()];
        let err = r
            .render_into(&s, ChairPose::default(), 0.0, &mut ok2, &mut small)
            .unwrap_err();
        assert!(matches!(
            err,
            RenderError::BufferSize {
                buffer: "right_rgb",
                ..
            }
        ));
        let mut d = vec![0f32; 3];
        let mut z = vec![0f32; r.camera().pixel_count()];
        let err = r
            .ground_truth_into(&s, ChairPose::default(), 0.0, &mut d, &mut z)
            .unwrap_err();
        assert!(matches!(
            err,
            RenderError::BufferSize {
                buffer: "disparity_px",
                ..
            }
        ));
        assert!(err.to_string().contains("307200"), "{err}");
        let mut d = vec![0f32; r.camera().pixel_count()];
        let mut z = vec![0f32; 1];
        let err = r
            .ground_truth_into(&s, ChairPose::default(), 0.0, &mut d, &mut z)
            .unwrap_err();
        assert!(matches!(
            err,
            RenderError::BufferSize {
                buffer: "depth_m",
                ..
            }
        ));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let r = default_renderer();
        let s = scenario("");
        let mut l = vec![0u8; r.camera().rgb_len()];
        let mut rr = vec![0u8; r.camera().rgb_len()];
        let pose = ChairPose {
            x_m: f64::NAN,
            ..ChairPose::default()
        };
        let err = r.render_into(&s, pose, 0.0, &mut l, &mut rr).unwrap_err();
        assert!(matches!(
            err,
            RenderError::NonFinite {
                what: "pose.x_m",
                ..
            }
        ));
        let err = r
            .render_into(&s, ChairPose::default(), f64::INFINITY, &mut l, &mut rr)
            .unwrap_err();
        assert!(matches!(err, RenderError::NonFinite { what: "t_s", .. }));
    }

    #[test]
    fn invalid_camera_lists_every_problem() {
        let cam = CameraModel {
            width_px: 0,
            height_px: 5000,
            fx_px: f64::NAN,
            baseline_m: -0.1,
            ..CameraModel::default()
        };
        let mount = CameraMount {
            height_m: 0.0,
            pitch_down_rad: 2.0,
            ..CameraMount::default()
        };
        let Err(RenderError::InvalidSetup { problems }) = Renderer::new(cam, mount) else {
            panic!("expected InvalidSetup");
        };
        assert_eq!(problems.len(), 6, "{problems:#?}");
        assert!(problems[0].starts_with("camera.width_px: 0"));
        assert!(problems.iter().any(|p| p.starts_with("camera.fx_px: NaN")));
        assert!(problems
            .iter()
            .any(|p| p.starts_with("mount.pitch_down_rad: 2")));
    }

    /// The scenario in the looks the vector pass must agree on: as it is, realistic, plain
    /// with a glossy floor, satin boxes and a sunlit window, and dim with tinted walls.
    fn look_variants(s: &Scenario) -> Vec<Scenario> {
        use crate::look::{LookSpec, SurfaceSpec, SurfacesSpec};
        let spec = |preset: &str| LookSpec {
            preset: Some(preset.into()),
            seed: 3,
            ..LookSpec::default()
        };
        let mut realistic = s.clone();
        realistic.look_spec = spec("realistic");
        let mut shiny = s.clone();
        shiny.look_spec = LookSpec {
            surfaces: SurfacesSpec {
                floor: Some(SurfaceSpec {
                    material: Some("glossy".into()),
                    ..SurfaceSpec::default()
                }),
                boxes: Some(SurfaceSpec {
                    material: Some("satin".into()),
                    contrast: Some(0.4),
                    ..SurfaceSpec::default()
                }),
                ..SurfacesSpec::default()
            },
            ..spec("plain")
        };
        shiny.world.windows.push(crate::scenario::Window {
            name: None,
            from: [s.start.x_m + 4.0, s.start.y_m - 1.0],
            to: [s.start.x_m + 4.0, s.start.y_m + 1.0],
            bottom_m: 0.4,
            top_m: 1.8,
            brightness: 2.0,
            sun: Some([0.5, 0.2, 0.6]),
            sun_strength: 0.7,
            texture_seed: None,
            surface: Some(SurfaceSpec {
                contrast: Some(0.1),
                ..SurfaceSpec::default()
            }),
        });
        let mut dim = s.clone();
        dim.look_spec = LookSpec {
            surfaces: SurfacesSpec {
                walls: Some(SurfaceSpec {
                    tint: Some([0.9, 0.7, 0.5]),
                    scale: Some(2.5),
                    ..SurfaceSpec::default()
                }),
                ..SurfacesSpec::default()
            },
            ..spec("dim")
        };
        vec![s.clone(), realistic, shiny, dim]
    }

    #[test]
    fn the_vector_texture_pass_renders_the_same_bytes() {
        // every scenario (boxes, bars, movers, the drop, the ceiling-less sky), ideal and raw
        // cameras, each in several looks (contrast, tints, scales, shiny surfaces, windows,
        // gains, vignetting, noise): the AVX2 pass against the portable one, byte for byte
        // (on a CPU without AVX2 both run the portable code and this only checks the
        // fallback)
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
        let raw = RawOptics {
            left_lens: LensModel {
                k1: -0.05,
                k2: 0.01,
                p1: 0.001,
                p2: -0.001,
                k3: 0.0,
            },
            right_lens: LensModel::default(),
            right_rotation_rad: [0.002, -0.003, 0.004],
        };
        let renderers = [
            default_renderer(),
            default_renderer().with_raw_optics(raw).unwrap(),
        ];
        let mut scenarios = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if !(path.is_file() && path.extension().is_some_and(|e| e == "toml")) {
                continue;
            }
            let s = crate::scenario::load_scenario(&path).unwrap();
            scenarios += 1;
            let pose = ChairPose {
                x_m: s.start.x_m,
                y_m: s.start.y_m,
                yaw_rad: s.start.yaw_rad + 0.05,
            };
            // a scenario with a look of its own is checked in it; the others in the variants
            let variants = if s.look_spec == crate::look::LookSpec::default() {
                look_variants(&s)
            } else {
                vec![s.clone()]
            };
            for (k, s) in variants.iter().enumerate() {
                s.validate("variant").unwrap();
                for r in &renderers {
                    let portable = r.clone().with_shade_isa(ShadeIsa::Portable);
                    let vector = r.clone().with_shade_isa(ShadeIsa::Avx2);
                    assert!(
                        render(&portable, s, pose, 3.0) == render(&vector, s, pose, 3.0),
                        "{} look {k}",
                        path.display()
                    );
                }
            }
        }
        assert!(scenarios >= 13, "{scenarios}");
    }

    #[test]
    fn zero_raw_optics_render_bit_identically() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios/corridor.toml");
        let s = crate::scenario::load_scenario(&path).unwrap();
        let pose = ChairPose {
            x_m: 0.5,
            y_m: 0.1,
            yaw_rad: 0.1,
        };
        let r = default_renderer();
        let zero = default_renderer()
            .with_raw_optics(RawOptics::default())
            .unwrap();
        assert_eq!(render(&r, &s, pose, 7.0), render(&zero, &s, pose, 7.0));
        let tiny = default_renderer()
            .with_raw_optics(RawOptics {
                right_rotation_rad: [0.0, 0.0, 1e-3],
                ..RawOptics::default()
            })
            .unwrap();
        let (l0, r0) = render(&r, &s, pose, 7.0);
        let (l1, r1) = render(&tiny, &s, pose, 7.0);
        // the left camera is untouched (up to the f32 rays), the right one turns
        let diff =
            |a: &[u8], b: &[u8]| a.iter().zip(b).filter(|(x, y)| x.abs_diff(**y) > 2).count();
        assert!(diff(&l0, &l1) * 100 < l0.len(), "{}", diff(&l0, &l1));
        assert!(diff(&r0, &r1) * 10 > r0.len(), "{}", diff(&r0, &r1));
    }

    #[test]
    fn raw_mode_culling_matches_tracing_every_box() {
        // with distortion and rotation, the rays look past the ideal image: the culling
        // rectangles must still cover every box a ray hits
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/scenarios/corridor.toml");
        let s = crate::scenario::load_scenario(&path).unwrap();
        let r = default_renderer()
            .with_raw_optics(RawOptics {
                left_lens: LensModel {
                    k1: -0.3,
                    k2: 0.08,
                    ..LensModel::default()
                },
                right_lens: LensModel {
                    k1: -0.3,
                    k2: 0.08,
                    ..LensModel::default()
                },
                right_rotation_rad: [0.02, -0.03, 0.05],
            })
            .unwrap();
        let pose = ChairPose {
            x_m: 0.5,
            y_m: 0.1,
            yaw_rad: 0.1,
        };
        let raw = r.raw.as_ref().unwrap();
        let look = s.look();
        for (camera, pixels, rows) in [
            (0, &raw.left, &raw.left_rows),
            (1, &raw.right, &raw.right_rows),
        ] {
            let view = r.view(&s, &look, pose, 7.0, camera);
            let all: Vec<u16> = (0..view.n_boxes as u16).collect();
            let mut unculled = view.boxes;
            for b in unculled.iter_mut() {
                (b.u0, b.u1, b.v0, b.v1) = (i32::MIN, i32::MAX, i32::MIN, i32::MAX);
            }
            let view_all = View {
                boxes: unculled,
                ..r.view(&s, &look, pose, 7.0, camera)
            };
            let mut hits = 0;
            for v in (0..480).step_by(5) {
                let mut cand = [0u16; MAX_OBSTACLES];
                let n = view.span_candidates(rows[v], &mut cand);
                for u in 0..640 {
                    let p = pixels[v * 640 + u];
                    if p.u == NO_RAY {
                        continue;
                    }
                    let d = view.ray(f64::from(p.d[0]), f64::from(p.d[1]), f64::from(p.d[2]));
                    let a = view_all.trace(&all, p.u, d);
                    let b = view.trace(&cand[..n], p.u, d);
                    assert_eq!(a, b, "pixel ({u},{v})");
                    hits += usize::from(matches!(a.1, Surface::Box(_)));
                }
            }
            assert!(hits > 1000, "{hits}");
        }
    }

    #[test]
    fn lens_undistort_inverts_distort() {
        let lens = LensModel {
            k1: -0.25,
            k2: 0.02,
            p1: 0.0005,
            p2: -0.0003,
            k3: 0.001,
        };
        for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.6, 0.45), (0.65, 0.5)] {
            let (xd, yd) = lens.distort(x, y);
            let (ux, uy) = lens.undistort(xd, yd).unwrap();
            assert!(
                (ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10,
                "({x},{y})"
            );
        }
        // k1 alone: r (1 - r^2 / 4) never exceeds 0.770, a corner at 0.81 has no ray
        let barrel = LensModel {
            k1: -0.25,
            ..LensModel::default()
        };
        assert!(barrel.undistort(0.65, 0.487).is_none());
        assert!(barrel.undistort(0.5, 0.3).is_some());
    }

    #[test]
    fn calibration_of_the_ideal_pair_is_k_and_identity() {
        let cal = default_renderer().calibration();
        cal.validate().unwrap();
        let i3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert_eq!(cal.left.r, i3);
        assert_eq!(cal.right.r, i3);
        assert_eq!(
            cal.left.k,
            [[493.0, 0.0, 320.0], [0.0, 493.0, 240.0], [0.0, 0.0, 1.0]]
        );
        assert_eq!(cal.left.p[0], [493.0, 0.0, 320.0, 0.0]);
        assert!((cal.right.p[0][3] + 493.0 * 0.12).abs() < 1e-12);
        assert_eq!(cal.left.d, vec![0.0; 5]);
    }

    #[test]
    fn bouguet_rectification_makes_rows_epipolar() {
        let optics = RawOptics {
            right_rotation_rad: [
                0.3f64.to_radians(),
                -0.2f64.to_radians(),
                0.5f64.to_radians(),
            ],
            ..RawOptics::default()
        };
        let r = default_renderer().with_raw_optics(optics).unwrap();
        let cal = r.calibration();
        cal.validate().unwrap();
        let m = |a: &[[f64; 3]; 3]| nalgebra::Matrix3::from_fn(|i, j| a[i][j]);
        let (r1, r2) = (m(&cal.left.r), m(&cal.right.r));
        let left_from_right = optics.left_from_right();
        let centre = nalgebra::Vector3::new(0.12, 0.0, 0.0);
        for p_left in [
            nalgebra::Vector3::new(0.3, -0.2, 2.0),
            nalgebra::Vector3::new(-1.0, 0.5, 5.0),
        ] {
            let p_right = left_from_right.inverse() * (p_left - centre);
            let a = r1 * p_left;
            let b = r2 * p_right;
            // same point, rectified frames offset by the baseline along x only
            assert!((a - b - nalgebra::Vector3::new(0.12, 0.0, 0.0)).norm() < 1e-12);
            // so the rows agree
            assert!((a.y / a.z - b.y / b.z).abs() < 1e-12);
        }
        // the baseline stays the left camera's x axis: R1 only turns about it, by half the
        // right camera's pitch (Bouguet: half-way each, then x onto the baseline)
        let x = nalgebra::Vector3::x();
        assert!((r1 * x - x).norm() < 1e-12);
        let angle = nalgebra::Rotation3::from_matrix_unchecked(r1).angle();
        let half_pitch = 0.15f64.to_radians();
        assert!((angle - half_pitch).abs() < 0.05 * half_pitch, "{angle}");
        let (_, _, _, _, b) = cal.rectified_geometry();
        assert!((b - 0.12).abs() < 1e-12);
    }

    #[test]
    fn raw_optics_are_checked() {
        let Err(RenderError::InvalidSetup { problems }) =
            default_renderer().with_raw_optics(RawOptics {
                left_lens: LensModel {
                    k1: f64::NAN,
                    ..LensModel::default()
                },
                right_rotation_rad: [0.3, 0.0, 0.0],
                ..RawOptics::default()
            })
        else {
            panic!("expected InvalidSetup");
        };
        assert_eq!(problems.len(), 2, "{problems:#?}");
        assert!(problems[0].starts_with("optics.left_lens"));
        assert!(problems[1].starts_with("optics.right_rotation_rad"));
    }

    #[test]
    fn mount_isometry_matches_the_rays() {
        let mount = CameraMount::default();
        let iso = mount.base_from_left_camera();
        let p = iso * nalgebra::Point3::new(0.0, 0.0, 1.0);
        let pitch = 10f64.to_radians();
        assert!((p.x - (0.3 + pitch.cos())).abs() < 1e-12);
        assert!((p.y - 0.0).abs() < 1e-12);
        assert!((p.z - (1.0 - pitch.sin())).abs() < 1e-12);
        let right = mount.base_from_right_camera(0.12) * nalgebra::Point3::origin();
        assert!((right.y + 0.12).abs() < 1e-12 && (right.x - 0.3).abs() < 1e-12);
    }
}
