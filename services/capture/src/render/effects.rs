//! The camera effects after shading: motion blur and noise (the gain and vignetting are
//! applied to the light before it is rounded, in the shading; see [`crate::look`]).
//!
//! Both run rayon-parallel over rows and allocate nothing: the blur reads a copy of the
//! image and the pixels' depths from the caller's [`RenderScratch`], the noise works in
//! place. The noise of a pixel channel is a function of the look's seed, the frame time,
//! the camera and the channel's index in the image (a counter-based hash), so strips of a
//! frame get the noise of the whole frame.

use rayon::prelude::*;

use super::{CameraModel, CameraMount, FrameInput, RenderError, MAX_DEPTH_M};
use crate::look::Look;
use crate::texture::hash_u64;

/// The most taps of the motion blur per pixel (longer flows get sparser taps).
const MAX_TAPS: usize = 12;
/// Flows are clamped to this length per axis, pixels (the largest image side).
const MAX_FLOW_PX: f32 = super::MAX_SIDE_PX as f32;
/// Flows shorter than this (pixels over the exposure) leave the pixel as it is.
const MIN_FLOW_PX: f32 = 0.5;
/// Standard deviation of a sum of four uniform bytes: `sqrt(4 (256^2 - 1) / 12)`.
const SUM4_SD: f32 = 147.800_54;

/// Buffers for [`super::Renderer::render_frame_into`], allocated once per camera model:
/// each pixel's depth for both cameras (the blur's flow needs it) and a copy of one image
/// (the blur gathers from it).
#[derive(Debug, Clone)]
pub struct RenderScratch {
    width_px: u32,
    height_px: u32,
    depth_left_m: Vec<f32>,
    depth_right_m: Vec<f32>,
    copy: Vec<u8>,
}

impl RenderScratch {
    /// Scratch for images of `camera` (about 11 bytes per pixel).
    pub fn new(camera: &CameraModel) -> Self {
        let n = camera.pixel_count();
        Self {
            width_px: camera.width_px,
            height_px: camera.height_px,
            depth_left_m: vec![0.0; n],
            depth_right_m: vec![0.0; n],
            copy: vec![0; 3 * n],
        }
    }

    /// The depth (ray parameter, metres along the left camera's optical axis;
    /// [`MAX_DEPTH_M`] for the sky) of every pixel of camera `camera` (0 left, 1 right) as
    /// last rendered.
    pub fn depth_m(&self, camera: usize) -> &[f32] {
        if camera == 0 {
            &self.depth_left_m
        } else {
            &self.depth_right_m
        }
    }

    pub(super) fn check(&self, camera: &CameraModel) -> Result<(), RenderError> {
        if (self.width_px, self.height_px) == (camera.width_px, camera.height_px) {
            Ok(())
        } else {
            Err(RenderError::BufferSize {
                buffer: "scratch",
                expected: camera.pixel_count(),
                found: self.width_px as usize * self.height_px as usize,
            })
        }
    }

    pub(super) fn depths_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.depth_left_m, &mut self.depth_right_m)
    }

    /// Blurs `image` of camera `camera` along `flow`, through the copy.
    pub(super) fn blur(&mut self, camera: usize, flow: &FlowModel, image: &mut [u8]) {
        if self.copy.len() != image.len() {
            return;
        }
        self.copy.copy_from_slice(image);
        let depth = if camera == 0 {
            &self.depth_left_m
        } else {
            &self.depth_right_m
        };
        blur_into(
            &self.copy,
            depth,
            self.width_px as usize,
            self.height_px as usize,
            flow,
            image,
        );
    }
}

/// The camera-frame motion of one camera over the exposure, for the image motion field.
#[derive(Debug, Clone, Copy)]
pub(super) struct FlowModel {
    /// linear velocity of the camera centre in its own frame, m/s
    v_cam: [f64; 3],
    /// angular velocity in the camera frame, rad/s
    w_cam: [f64; 3],
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    exposure_s: f64,
}

impl FlowModel {
    /// Camera `camera` (0 left, 1 right) of a chair moving as `frame` says.
    pub(super) fn new(
        camera_model: &CameraModel,
        mount: &CameraMount,
        camera: usize,
        frame: &FrameInput,
        exposure_s: f64,
    ) -> Self {
        let cols = mount.rotation_columns();
        let offset = if camera == 0 {
            0.0
        } else {
            camera_model.baseline_m
        };
        // the camera centre in the base frame
        let c = [
            mount.forward_m + offset * cols[0][0],
            offset * cols[0][1],
            mount.height_m + offset * cols[0][2],
        ];
        let w = frame.yaw_rate_radps;
        // velocity of the centre in the base frame: v x + w z x c
        let v_base = [frame.speed_mps - w * c[1], w * c[0], 0.0];
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        Self {
            v_cam: [
                dot(cols[0], v_base),
                dot(cols[1], v_base),
                dot(cols[2], v_base),
            ],
            w_cam: [cols[0][2] * w, cols[1][2] * w, cols[2][2] * w],
            fx: camera_model.fx_px,
            fy: camera_model.fy_px,
            cx: camera_model.cx_px,
            cy: camera_model.cy_px,
            exposure_s,
        }
    }

    /// The image motion (pixels) over the exposure of the static point seen at pixel
    /// (u, v) at depth `depth_m` (the rigid-scene motion field; infinite depth: rotation
    /// only).
    /// The plain reference the blur's row form ([`FlowModel::row`]) is checked against.
    #[cfg(test)]
    pub(super) fn flow_px(&self, u: f64, v: f64, depth_m: f64) -> (f64, f64) {
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        let iz = if depth_m.is_finite() && depth_m > 0.0 && depth_m < MAX_DEPTH_M {
            1.0 / depth_m
        } else {
            0.0
        };
        let [vx, vy, vz] = self.v_cam;
        let [wx, wy, wz] = self.w_cam;
        let xd = (-vx + x * vz) * iz + wx * x * y - wy * (1.0 + x * x) + wz * y;
        let yd = (-vy + y * vz) * iz + wx * (1.0 + y * y) - wy * x * y - wz * x;
        (
            self.fx * xd * self.exposure_s,
            self.fy * yd * self.exposure_s,
        )
    }
}

/// `x * 2^16` rounded to the nearest integer, as i32 (two's complement), for `|x| < 2^14`:
/// the 2^52 + 2^51 trick, a few instructions where `as i32` checks for saturation.
#[inline]
fn to_fixed_16(x: f64) -> i32 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    // the low 32 bits of the sum's mantissa are the rounded value
    (x * 65536.0 + MAGIC).to_bits() as u32 as i32
}

/// [`FlowModel::flow_px`] along one image row: the terms that depend on the row only.
#[derive(Debug, Clone, Copy)]
struct RowFlow {
    // x flow = (-vx + x vz) iz + x (x_rot_a - wy x) + x_rot_b
    vx: f64,
    vz: f64,
    wy: f64,
    x_rot_a: f64,
    x_rot_b: f64,
    // y flow = y_trans iz + x y_rot_a + y_rot_b
    y_trans: f64,
    y_rot_a: f64,
    y_rot_b: f64,
    /// pixels per unit of normalised flow over the exposure
    kx: f64,
    ky: f64,
}

impl RowFlow {
    /// The flow (pixels over the exposure) at normalised column `x` and inverse depth
    /// `iz` (0 at infinity).
    #[inline]
    fn at(&self, x: f64, iz: f64) -> (f64, f64) {
        let xd = (-self.vx + x * self.vz) * iz + x * (self.x_rot_a - self.wy * x) + self.x_rot_b;
        let yd = self.y_trans * iz + x * self.y_rot_a + self.y_rot_b;
        (self.kx * xd, self.ky * yd)
    }
}

impl FlowModel {
    /// The row terms of the flow at image row `v`.
    fn row(&self, v: f64) -> RowFlow {
        let y = (v - self.cy) / self.fy;
        let [vx, vy, vz] = self.v_cam;
        let [wx, wy, wz] = self.w_cam;
        RowFlow {
            vx,
            vz,
            wy,
            x_rot_a: wx * y,
            x_rot_b: -wy + wz * y,
            y_trans: -vy + y * vz,
            y_rot_a: -wy * y - wz,
            y_rot_b: wx * (1.0 + y * y),
            kx: self.fx * self.exposure_s,
            ky: self.fy * self.exposure_s,
        }
    }
}

/// The gather blur: each pixel of `dst` is the mean of taps of `src` spread evenly along
/// its flow, centred on it (nearest-pixel taps, clamped to the image; about one tap per
/// pixel of flow, at most [`MAX_TAPS`]). The flow is [`FlowModel::flow_px`] with its row
/// terms taken once per row; no libm call and no integer division in the pixel loop.
fn blur_into(
    src: &[u8],
    depth: &[f32],
    width: usize,
    height: usize,
    flow: &FlowModel,
    dst: &mut [u8],
) {
    if width == 0 || height == 0 {
        return;
    }
    let (max_u, max_v) = ((width - 1) as i32, (height - 1) as i32);
    let inv_fx = 1.0 / flow.fx;
    // 1 / (taps - 1), per tap count
    let inv_steps: [f32; MAX_TAPS + 1] =
        std::array::from_fn(|n| 1.0 / n.saturating_sub(1).max(1) as f32);
    // 2^16 / taps, rounded
    let recip_taps: [u32; MAX_TAPS + 1] =
        std::array::from_fn(|n| ((1u32 << 16) + n as u32 / 2) / n.max(1) as u32);
    dst.par_chunks_mut(width * 3)
        .zip(depth.par_chunks(width))
        .enumerate()
        .for_each(|(v, (row, depth_row))| {
            let row_flow = flow.row(v as f64);
            for (u, (px, &z)) in row.chunks_exact_mut(3).zip(depth_row).enumerate() {
                let z = f64::from(z);
                let iz = if z > 0.0 && z < MAX_DEPTH_M {
                    1.0 / z
                } else {
                    0.0
                };
                let (du, dv) = row_flow.at((u as f64 - flow.cx) * inv_fx, iz);
                // a flow longer than the largest image is no blur anyone can tell from that
                let (du, dv) = (
                    (du as f32).clamp(-MAX_FLOW_PX, MAX_FLOW_PX),
                    (dv as f32).clamp(-MAX_FLOW_PX, MAX_FLOW_PX),
                );
                let len2 = du * du + dv * dv;
                if len2.is_nan() || len2 < MIN_FLOW_PX * MIN_FLOW_PX {
                    continue;
                }
                // ceil(len) + 1 taps (len is not an integer but on a set of measure zero):
                // 2 plus the whole pixels in len
                let mut taps = 2;
                while taps < MAX_TAPS && ((taps - 1) * (taps - 1)) as f32 <= len2 {
                    taps += 1;
                }
                // the taps in 16.16 fixed point (the image and the flow are below 2^13 px,
                // so every tap is inside +-2^14 px); the first tap + 0.5 so that the floor
                // rounds
                let fixed = |x: f32| to_fixed_16(f64::from(x));
                let (step_u, step_v) = (fixed(du * inv_steps[taps]), fixed(dv * inv_steps[taps]));
                let (mut tu, mut tv) = (
                    fixed(u as f32 - 0.5 * du + 0.5),
                    fixed(v as f32 - 0.5 * dv + 0.5),
                );
                let mut acc = [0u32; 3];
                for _ in 0..taps {
                    let su = (tu >> 16).clamp(0, max_u) as usize;
                    let sv = (tv >> 16).clamp(0, max_v) as usize;
                    let i = (sv * width + su) * 3;
                    if let Some(p) = src.get(i..i + 3) {
                        for c in 0..3 {
                            acc[c] += u32::from(p[c]);
                        }
                    }
                    tu = tu.wrapping_add(step_u);
                    tv = tv.wrapping_add(step_v);
                }
                let recip = recip_taps[taps];
                for c in 0..3 {
                    // the mean of bytes, rounded: a byte (acc <= 12 * 255, so the product
                    // stays far inside u32)
                    px[c] = ((acc[c] * recip + (1 << 15)) >> 16).min(255) as u8;
                }
            }
        });
}

/// The noise of one camera in one frame (see the noise model in [`crate::look`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct NoiseModel {
    key: u32,
    /// the standard deviation at each byte value, DN
    sigma: [f32; 256],
}

impl NoiseModel {
    /// Camera `camera` (0 left, 1 right) at scenario time `t_s`, its gain `gain`.
    pub(crate) fn new(look: &Look, t_s: f64, camera: usize, gain: f64) -> Self {
        let c = &look.camera;
        let key = hash_u64(
            look.seed
                ^ hash_u64(t_s.to_bits())
                ^ (camera as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03),
        );
        let read_var = c.read_noise_dn * c.read_noise_dn;
        let shot = c.shot_noise * gain;
        let mut sigma = [0.0f32; 256];
        for (dn, s) in sigma.iter_mut().enumerate() {
            *s = (read_var + shot * dn as f64).max(0.0).sqrt() as f32;
        }
        Self {
            key: (key >> 32) as u32 ^ key as u32,
            sigma,
        }
    }

    /// The standard normal deviate of the channel with index `i` in the image.
    #[inline]
    pub(crate) fn deviate(&self, i: u32) -> f32 {
        let h = lowbias32(i.wrapping_mul(0x9E37_79B9).wrapping_add(self.key));
        let sum = (h & 0xFF) + ((h >> 8) & 0xFF) + ((h >> 16) & 0xFF) + (h >> 24);
        (sum as f32 - 510.0) * (1.0 / SUM4_SD)
    }

    /// Adds the noise to `bytes`, whose first byte is channel `first` of the image
    /// (`row_len` bytes per row), in parallel over rows.
    pub(crate) fn apply(&self, bytes: &mut [u8], first: usize, row_len: usize) {
        bytes
            .par_chunks_mut(row_len.max(1))
            .enumerate()
            .for_each(|(r, row)| {
                let base = (first + r * row_len) as u32;
                self.apply_row(row, base);
            });
    }

    #[inline]
    fn apply_row(&self, row: &mut [u8], base: u32) {
        for (k, px) in row.iter_mut().enumerate() {
            let dn = *px;
            let z = self.deviate(base.wrapping_add(k as u32));
            let v = f32::from(dn) + self.sigma[usize::from(dn)] * z;
            let noisy = (v.clamp(0.0, 255.0) + 0.5) as u8;
            // a saturated channel stays saturated
            *px = if dn == 255 { 255 } else { noisy };
        }
    }
}

/// A 32-bit integer hash with good avalanche (Wellons' "lowbias32").
#[inline]
fn lowbias32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7FEB_352D);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846C_A68B);
    x ^= x >> 16;
    x
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn the_deviates_are_standard_normal_and_independent() {
        let look = Look::default();
        let a = NoiseModel::new(&look, 1.0, 0, 1.0);
        let b = NoiseModel::new(&look, 1.0, 1, 1.0);
        let n = 200_000u32;
        let (mut s1, mut s2, mut s4, mut cross, mut next) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let z = f64::from(a.deviate(i));
            s1 += z;
            s2 += z * z;
            s4 += z * z * z * z;
            cross += z * f64::from(b.deviate(i));
            next += z * f64::from(a.deviate(i + 1));
        }
        let n = f64::from(n);
        assert!((s1 / n).abs() < 0.01, "mean {}", s1 / n);
        assert!((s2 / n - 1.0).abs() < 0.01, "variance {}", s2 / n);
        // a sum of four uniforms: kurtosis 3 - 1.2 / 4
        assert!((s4 / n - 2.7).abs() < 0.05, "kurtosis {}", s4 / n);
        assert!((cross / n).abs() < 0.01, "left-right {}", cross / n);
        assert!((next / n).abs() < 0.01, "neighbours {}", next / n);
    }

    #[test]
    fn the_flow_of_a_turn_is_fx_times_the_angle_at_the_centre() {
        let cam = CameraModel::default();
        let mount = CameraMount {
            pitch_down_rad: 0.0,
            forward_m: 0.0,
            ..CameraMount::default()
        };
        let frame = FrameInput {
            yaw_rate_radps: 0.5,
            ..FrameInput::default()
        };
        let f = FlowModel::new(&cam, &mount, 0, &frame, 0.01);
        let (du, dv) = f.flow_px(cam.cx_px, cam.cy_px, 3.0);
        // turning left (counter-clockwise) moves the scene to the right in the image
        assert!((du - 493.0 * 0.5 * 0.01).abs() < 1e-9, "{du}");
        assert!(dv.abs() < 1e-12);
        // driving forward: the scene flows out of the centre, more when nearer
        let frame = FrameInput {
            speed_mps: 1.0,
            ..FrameInput::default()
        };
        let f = FlowModel::new(&cam, &mount, 0, &frame, 0.01);
        let (du, _) = f.flow_px(cam.cx_px, cam.cy_px, 3.0);
        assert!(du.abs() < 1e-12);
        let (near, _) = f.flow_px(cam.cx_px + 100.0, cam.cy_px, 2.0);
        let (far, _) = f.flow_px(cam.cx_px + 100.0, cam.cy_px, 4.0);
        assert!(
            near > 0.0 && (near - 2.0 * far).abs() < 1e-9,
            "{near} {far}"
        );
    }

    #[test]
    fn the_fixed_point_conversion_rounds() {
        for x in [
            0.0,
            1.0,
            -1.0,
            0.25,
            -3.5,
            1000.123,
            -8191.99,
            0.5 / 65536.0 * 3.0,
        ] {
            assert_eq!(to_fixed_16(x), (x * 65536.0).round() as i32, "{x}");
        }
    }

    #[test]
    fn the_blurs_row_form_of_the_flow_is_the_motion_field() {
        let cam = CameraModel::default();
        let mut next = crate::texture::unit_random(0xF10);
        for camera in [0, 1] {
            for _ in 0..200 {
                let frame = FrameInput {
                    speed_mps: (next() - 0.3) * 2.0,
                    yaw_rate_radps: (next() - 0.5) * 2.0,
                    ..FrameInput::default()
                };
                let f = FlowModel::new(&cam, &CameraMount::default(), camera, &frame, 0.02);
                let (u, v) = (next() * 640.0, next() * 480.0);
                let depth = if next() < 0.1 {
                    MAX_DEPTH_M
                } else {
                    0.3 + next() * 20.0
                };
                let (a, b) = f.flow_px(u, v, depth);
                let iz = if depth < MAX_DEPTH_M {
                    1.0 / depth
                } else {
                    0.0
                };
                let (c, d) = f.row(v).at((u - cam.cx_px) / cam.fx_px, iz);
                assert!(
                    (a - c).abs() < 1e-9 && (b - d).abs() < 1e-9,
                    "{a} {b} vs {c} {d}"
                );
            }
        }
    }
}
