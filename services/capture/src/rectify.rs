//! Rectification of raw stereo images (thesis 3.2.3).
//!
//! For every pixel (u, v) of a rectified image the source position in the raw image is
//! precomputed once, the way OpenCV's `initUndistortRectifyMap` does: undo the new camera
//! (`P[:, :3]`), turn back into the raw camera frame (`R^T`), apply the plumb_bob lens
//! distortion `D` and project with `K`. Per frame [`StereoRectifier::rectify_into`] only
//! reads the table: a bilinear blend of four raw pixels in fixed point, black where the
//! source falls outside the raw image or beyond the lens's fold-over radius.
//!
//! The table holds, per pixel, the index of the top-left source pixel and the two
//! fractional offsets in 1/1024 pixel (8 bytes a pixel). Rows go in parallel with rayon;
//! nothing is allocated per frame.

use rayon::prelude::*;

use crate::calibration::{CameraCalibration, Problem, StereoCalibration};

/// Fixed-point scale of the bilinear weights (10 fractional bits).
const WEIGHT_ONE: u32 = 1 << WEIGHT_BITS;
const WEIGHT_BITS: u32 = 10;
/// Marks a rectified pixel with no source (black).
const NO_SOURCE: u32 = u32::MAX;

/// Errors of rectification.
#[derive(Debug, thiserror::Error)]
pub enum RectifyError {
    /// The calibration is unusable; every problem is listed.
    #[error("invalid calibration for rectification:\n{}", .problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    InvalidCalibration {
        /// one entry per problem
        problems: Vec<Problem>,
    },
    /// A caller buffer has the wrong length.
    #[error("{buffer} buffer has {found} bytes, expected {expected}")]
    BufferSize {
        /// which buffer ("raw_left_rgb", "raw_right_rgb", "out_left_rgb", "out_right_rgb")
        buffer: &'static str,
        /// width * height * 3
        expected: usize,
        /// the length given
        found: usize,
    },
}

/// Applies plumb_bob distortion `[k1, k2, p1, p2, k3]` to normalised image coordinates
/// (x, y) = (X / Z, Y / Z).
#[inline]
pub fn distort_normalized(d: &[f64; 5], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let xy = x * y;
    (
        x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy,
    )
}

/// The squared normalised radius where the radial part of the distortion folds over (its
/// derivative `1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6` first reaches zero), or infinity when
/// it does not within r = 4. Points beyond it have no meaningful image.
pub fn fold_radius2(d: &[f64; 5]) -> f64 {
    let [k1, k2, _, _, k3] = *d;
    let slope = |s: f64| 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3));
    const STEPS: u32 = 4096;
    const S_MAX: f64 = 16.0;
    let mut prev = 0.0;
    for i in 1..=STEPS {
        let s = S_MAX * f64::from(i) / f64::from(STEPS);
        if slope(s) <= 0.0 {
            // bisect between the last positive and this sample
            let (mut lo, mut hi) = (prev, s);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if slope(mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return lo;
        }
        prev = s;
    }
    f64::INFINITY
}

/// One rectified pixel's source: top-left raw pixel index and the fractional offsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct MapEntry {
    /// `y0 * width + x0`, or [`NO_SOURCE`]
    src: u32,
    /// x - x0 in 1/1024 px (0..=1024)
    wx: u16,
    /// y - y0 in 1/1024 px (0..=1024)
    wy: u16,
}

/// The rectification table of one camera, precomputed once.
#[derive(Debug, Clone)]
pub struct RectifyMaps {
    width_px: u32,
    height_px: u32,
    /// `(P[:, :3] R)^-1`: rectified pixel to a ray in the raw camera frame
    inv: nalgebra::Matrix3<f64>,
    k: [[f64; 3]; 3],
    d: [f64; 5],
    fold_r2: f64,
    entries: Vec<MapEntry>,
}

impl RectifyMaps {
    /// Builds the table of one camera. The calibration is assumed valid (see
    /// [`StereoCalibration::validate`]); an `R` or `P` that cannot be inverted is an error.
    pub fn new(cal: &CameraCalibration) -> Result<Self, RectifyError> {
        let p3 = nalgebra::Matrix3::from_fn(|i, j| cal.p[i][j]);
        let r = nalgebra::Matrix3::from_fn(|i, j| cal.r[i][j]);
        let Some(inv) = (p3 * r).try_inverse() else {
            return Err(RectifyError::InvalidCalibration {
                problems: vec![Problem {
                    path: None,
                    line: None,
                    key: "p".to_string(),
                    kind: crate::calibration::ProblemKind::Inconsistent,
                    message: format!("P[:, :3] R is singular (P = {:?})", cal.p),
                }],
            });
        };
        let d = cal.distortion5();
        let mut maps = Self {
            width_px: cal.width_px,
            height_px: cal.height_px,
            inv,
            k: cal.k,
            d,
            fold_r2: fold_radius2(&d),
            entries: Vec::new(),
        };
        let w = cal.width_px as usize;
        let mut entries = vec![
            MapEntry {
                src: NO_SOURCE,
                wx: 0,
                wy: 0,
            };
            w * cal.height_px as usize
        ];
        if w > 0 {
            entries
                .par_chunks_mut(w)
                .enumerate()
                .for_each(|(v, row)| maps.fill_row(v, row));
        }
        maps.entries = entries;
        Ok(maps)
    }

    fn fill_row(&self, v: usize, row: &mut [MapEntry]) {
        let w = self.width_px;
        let h = self.height_px;
        for (u, e) in row.iter_mut().enumerate() {
            let Some((xs, ys)) = self.remap_point(u as f64, v as f64) else {
                continue;
            };
            // the 2x2 neighbourhood stays inside: a source on the last column or row
            // blends with weight 1 on it
            let x0 = (xs.floor() as u32).min(w - 2);
            let y0 = (ys.floor() as u32).min(h - 2);
            let fx = (xs - f64::from(x0)).clamp(0.0, 1.0);
            let fy = (ys - f64::from(y0)).clamp(0.0, 1.0);
            *e = MapEntry {
                src: y0 * w + x0,
                wx: (fx * f64::from(WEIGHT_ONE)).round() as u16,
                wy: (fy * f64::from(WEIGHT_ONE)).round() as u16,
            };
        }
    }

    /// Image width, pixels.
    pub fn width_px(&self) -> u32 {
        self.width_px
    }

    /// Image height, pixels.
    pub fn height_px(&self) -> u32 {
        self.height_px
    }

    /// Where rectified pixel (u, v) comes from in the raw image (pixel centres at integer
    /// coordinates), exactly in f64; `None` when that is outside `[0, w-1] x [0, h-1]`,
    /// behind the camera or beyond the lens's fold-over radius.
    pub fn remap_point(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let ray = self.inv * nalgebra::Vector3::new(u, v, 1.0);
        if ray.z.is_nan() || ray.z <= 0.0 {
            return None;
        }
        let x = ray.x / ray.z;
        let y = ray.y / ray.z;
        if x * x + y * y >= self.fold_r2 {
            return None;
        }
        let (xd, yd) = distort_normalized(&self.d, x, y);
        let k = &self.k;
        let us = k[0][0] * xd + k[0][1] * yd + k[0][2];
        let vs = k[1][1] * yd + k[1][2];
        let inside = (0.0..=f64::from(self.width_px - 1)).contains(&us)
            && (0.0..=f64::from(self.height_px - 1)).contains(&vs);
        inside.then_some((us, vs))
    }

    /// How many rectified pixels have a source in the raw image.
    pub fn covered_pixels(&self) -> usize {
        self.entries.iter().filter(|e| e.src != NO_SOURCE).count()
    }

    /// Rectifies one RGB8 image (lengths checked by the caller) row by row.
    fn remap_rows(&self, raw: &[u8], out: &mut [u8]) {
        let row_len = self.width_px as usize * 3;
        let w = self.width_px as usize;
        out.par_chunks_mut(row_len)
            .zip(self.entries.par_chunks(w))
            .for_each(|(out_row, map_row)| remap_row(raw, row_len, map_row, out_row));
    }
}

#[inline]
fn remap_row(raw: &[u8], stride: usize, map_row: &[MapEntry], out_row: &mut [u8]) {
    const HALF: u32 = 1 << (2 * WEIGHT_BITS - 1);
    for (px, e) in out_row.chunks_exact_mut(3).zip(map_row) {
        let i = e.src as usize * 3;
        let (Some(top), Some(bottom)) = (raw.get(i..i + 6), raw.get(i + stride..i + stride + 6))
        else {
            // NO_SOURCE (or, impossibly, a table entry past the image): black
            px.fill(0);
            continue;
        };
        let wx = u32::from(e.wx);
        let wy = u32::from(e.wy);
        let w00 = (WEIGHT_ONE - wx) * (WEIGHT_ONE - wy);
        let w10 = wx * (WEIGHT_ONE - wy);
        let w01 = (WEIGHT_ONE - wx) * wy;
        let w11 = wx * wy;
        for c in 0..3 {
            let s = u32::from(top[c]) * w00
                + u32::from(top[c + 3]) * w10
                + u32::from(bottom[c]) * w01
                + u32::from(bottom[c + 3]) * w11;
            px[c] = ((s + HALF) >> (2 * WEIGHT_BITS)) as u8;
        }
    }
}

/// Rectifies raw stereo pairs with the tables of both cameras.
#[derive(Debug, Clone)]
pub struct StereoRectifier {
    left: RectifyMaps,
    right: RectifyMaps,
}

impl StereoRectifier {
    /// Validates the calibration (every problem at once) and builds both tables.
    pub fn new(cal: &StereoCalibration) -> Result<Self, RectifyError> {
        cal.validate()
            .map_err(|problems| RectifyError::InvalidCalibration { problems })?;
        Ok(Self {
            left: RectifyMaps::new(&cal.left)?,
            right: RectifyMaps::new(&cal.right)?,
        })
    }

    /// The left camera's table.
    pub fn left(&self) -> &RectifyMaps {
        &self.left
    }

    /// The right camera's table.
    pub fn right(&self) -> &RectifyMaps {
        &self.right
    }

    /// Bytes of one RGB8 image (raw and rectified have the same size).
    pub fn rgb_len(&self) -> usize {
        self.left.width_px as usize * self.left.height_px as usize * 3
    }

    /// Rectifies a raw RGB8 pair (row-major, interleaved, `width * height * 3` bytes each)
    /// into caller-owned buffers of the same size: bilinear, black outside the raw image,
    /// rayon-parallel over rows, no allocation.
    pub fn rectify_into(
        &self,
        raw_left_rgb: &[u8],
        raw_right_rgb: &[u8],
        out_left_rgb: &mut [u8],
        out_right_rgb: &mut [u8],
    ) -> Result<(), RectifyError> {
        let expected = self.rgb_len();
        for (buffer, found) in [
            ("raw_left_rgb", raw_left_rgb.len()),
            ("raw_right_rgb", raw_right_rgb.len()),
            ("out_left_rgb", out_left_rgb.len()),
            ("out_right_rgb", out_right_rgb.len()),
        ] {
            if found != expected {
                return Err(RectifyError::BufferSize {
                    buffer,
                    expected,
                    found,
                });
            }
        }
        rayon::join(
            || self.left.remap_rows(raw_left_rgb, out_left_rgb),
            || self.right.remap_rows(raw_right_rgb, out_right_rgb),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn camera(d: Vec<f64>, r: [[f64; 3]; 3], tx: f64) -> CameraCalibration {
        CameraCalibration {
            width_px: 64,
            height_px: 48,
            k: [[50.0, 0.0, 32.0], [0.0, 52.0, 24.0], [0.0, 0.0, 1.0]],
            d,
            r,
            p: [
                [45.0, 0.0, 31.0, tx],
                [0.0, 45.0, 23.5, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
        }
    }

    fn roll(rad: f64) -> [[f64; 3]; 3] {
        let (s, c) = rad.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    }

    fn pair() -> StereoCalibration {
        StereoCalibration {
            left: camera(vec![-0.2, 0.03, 0.001, -0.002, 0.0], roll(0.01), 0.0),
            right: camera(vec![-0.1, 0.0, 0.0, 0.0, 0.01], roll(-0.02), -45.0 * 0.1),
        }
    }

    #[test]
    fn remap_point_inverts_the_camera_model() {
        let cal = pair();
        let maps = RectifyMaps::new(&cal.left).unwrap();
        // a point in the raw camera frame, projected both ways
        let p = nalgebra::Vector3::new(0.1, -0.05, 1.0);
        let r = nalgebra::Matrix3::from_fn(|i, j| cal.left.r[i][j]);
        let q = r * p;
        let (u, v) = (45.0 * q.x / q.z + 31.0, 45.0 * q.y / q.z + 23.5);
        let (xd, yd) = distort_normalized(&cal.left.distortion5(), p.x, p.y);
        let want = (50.0 * xd + 32.0, 52.0 * yd + 24.0);
        let got = maps.remap_point(u, v).unwrap();
        assert!((got.0 - want.0).abs() < 1e-9 && (got.1 - want.1).abs() < 1e-9);
        assert!(maps.remap_point(-500.0, 10.0).is_none());
    }

    #[test]
    fn identity_calibration_copies_the_image() {
        let i3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut cam = camera(vec![0.0; 5], i3, 0.0);
        cam.p = [
            [50.0, 0.0, 32.0, 0.0],
            [0.0, 52.0, 24.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let mut right = cam.clone();
        right.p[0][3] = -5.0;
        let rect = StereoRectifier::new(&StereoCalibration { left: cam, right }).unwrap();
        let raw: Vec<u8> = (0..rect.rgb_len()).map(|i| (i * 7 % 251) as u8).collect();
        let mut l = vec![1u8; rect.rgb_len()];
        let mut r = vec![1u8; rect.rgb_len()];
        rect.rectify_into(&raw, &raw, &mut l, &mut r).unwrap();
        assert_eq!(l, raw);
        assert_eq!(r, raw);
    }

    #[test]
    fn fixed_point_table_matches_a_plain_f64_reference() {
        let cal = pair();
        let rect = StereoRectifier::new(&cal).unwrap();
        let n = rect.rgb_len();
        let mut seed = 0x1234_5678_u64;
        let raw: Vec<u8> = (0..n)
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed >> 24) as u8
            })
            .collect();
        let mut l = vec![0u8; n];
        let mut r = vec![0u8; n];
        rect.rectify_into(&raw, &raw, &mut l, &mut r).unwrap();
        let (w, h) = (64usize, 48usize);
        let mut black = 0;
        for (maps, out) in [(rect.left(), &l), (rect.right(), &r)] {
            for v in 0..h {
                for u in 0..w {
                    let o = (v * w + u) * 3;
                    let Some((x, y)) = maps.remap_point(u as f64, v as f64) else {
                        assert_eq!(&out[o..o + 3], &[0, 0, 0]);
                        black += 1;
                        continue;
                    };
                    let x0 = (x.floor() as usize).min(w - 2);
                    let y0 = (y.floor() as usize).min(h - 2);
                    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                    for c in 0..3 {
                        let at = |xx: usize, yy: usize| f64::from(raw[(yy * w + xx) * 3 + c]);
                        let want = at(x0, y0) * (1.0 - fx) * (1.0 - fy)
                            + at(x0 + 1, y0) * fx * (1.0 - fy)
                            + at(x0, y0 + 1) * (1.0 - fx) * fy
                            + at(x0 + 1, y0 + 1) * fx * fy;
                        let got = f64::from(out[o + c]);
                        assert!((got - want).abs() <= 1.0, "({u},{v}) {c}: {got} vs {want}");
                    }
                }
            }
        }
        // black only where the source is outside the raw image
        assert!(black < w * h / 2, "{black} of {}", 2 * w * h);
    }

    #[test]
    fn fold_radius_of_barrel_lens() {
        // r (1 + k1 r^2) peaks at r^2 = -1 / (3 k1)
        let r2 = fold_radius2(&[-0.25, 0.0, 0.0, 0.0, 0.0]);
        assert!((r2 - 4.0 / 3.0).abs() < 1e-9, "{r2}");
        assert!(fold_radius2(&[0.0; 5]).is_infinite());
    }

    #[test]
    fn buffer_sizes_are_checked() {
        let rect = StereoRectifier::new(&pair()).unwrap();
        let n = rect.rgb_len();
        let ok = vec![0u8; n];
        let mut a = vec![0u8; n];
        let mut b = vec![0u8; n - 3];
        let err = rect.rectify_into(&ok, &ok, &mut a, &mut b).unwrap_err();
        assert!(matches!(
            err,
            RectifyError::BufferSize {
                buffer: "out_right_rgb",
                expected: 9216,
                found: 9213
            }
        ));
        let err = rect
            .rectify_into(&ok[1..], &ok, &mut a, &mut b)
            .unwrap_err();
        assert!(err.to_string().contains("raw_left_rgb"), "{err}");
    }

    #[test]
    fn invalid_calibration_is_refused() {
        let mut cal = pair();
        cal.right.r[0][0] = 2.0;
        let err = StereoRectifier::new(&cal).unwrap_err();
        assert!(err.to_string().contains("right.r"), "{err}");
    }
}
