//! Per-row preprocessing shared by the fast path and the reference: RGB8 to channel planes
//! (colour planes or luminance), the texture gradient, and the prefilters.
//!
//! Plane layout: row-interleaved planes, `[y][c][x]`, so a band of rows is contiguous.

use super::{MatcherConfig, PrefilterKind, MEAN_PREFILTER_SIZE};

/// OpenCV's BGR2GRAY fixed-point weights (shift 14).
const LUMA_R: u32 = 4899;
const LUMA_G: u32 = 9617;
const LUMA_B: u32 = 1868;
const LUMA_SHIFT: u32 = 14;

/// Luminance of one RGB pixel, as `cv2.cvtColor(.., COLOR_BGR2GRAY)` computes it.
#[inline]
pub(crate) fn luma(r: u8, g: u8, b: u8) -> u8 {
    let y = (u32::from(r) * LUMA_R
        + u32::from(g) * LUMA_G
        + u32::from(b) * LUMA_B
        + (1 << (LUMA_SHIFT - 1)))
        >> LUMA_SHIFT;
    // the weights sum to 2^14, so y <= 255
    y.min(255) as u8
}

/// Converts rows of RGB8 (`rgb`, whole rows) into `channels` planes `[y][c][x]` (`planes`,
/// the same rows): R, G, B (3), R, G, B and the luminance (4), or the luminance (1). When
/// `grad` is given, also the texture gradient `g(x) = sum_c |I_c(x + 1) - I_c(x - 1)|`
/// (x clamped) per pixel, over R, G, B (3 or 4 planes) or the luminance (1).
#[inline(always)]
pub(crate) fn base_rows(
    channels: usize,
    width: usize,
    rgb: &[u8],
    planes: &mut [u8],
    grad: Option<&mut [u16]>,
) {
    let row_planes = channels * width;
    for (src, dst) in rgb
        .chunks_exact(3 * width)
        .zip(planes.chunks_exact_mut(row_planes))
    {
        if channels >= 3 {
            let (p0, rest) = dst.split_at_mut(width);
            let (p1, rest) = rest.split_at_mut(width);
            let (p2, p3) = rest.split_at_mut(width);
            for (((px, a), b), c) in src.chunks_exact(3).zip(p0).zip(p1).zip(p2) {
                *a = px[0];
                *b = px[1];
                *c = px[2];
            }
            if channels == 4 {
                for (px, y) in src.chunks_exact(3).zip(p3.iter_mut()) {
                    *y = luma(px[0], px[1], px[2]);
                }
            }
        } else {
            for (px, y) in src.chunks_exact(3).zip(dst.iter_mut()) {
                *y = luma(px[0], px[1], px[2]);
            }
        }
    }
    if let Some(grad) = grad {
        let tex = channels.min(3);
        for (p, g) in planes
            .chunks_exact(row_planes)
            .zip(grad.chunks_exact_mut(width))
        {
            gradient_row(p, tex, width, g);
        }
    }
}

/// `g(x) = sum_c |I_c(x + 1) - I_c(x - 1)|` for one row of planes.
#[inline(always)]
fn gradient_row(planes: &[u8], channels: usize, width: usize, out: &mut [u16]) {
    out.fill(0);
    for plane in planes.chunks_exact(width).take(channels) {
        let at = |x: usize| {
            let a = plane[x.saturating_sub(1)];
            let b = plane[(x + 1).min(width - 1)];
            u16::from(a.max(b) - a.min(b))
        };
        if width < 3 {
            for (x, o) in out.iter_mut().enumerate() {
                *o += at(x);
            }
            continue;
        }
        // interior without clamps (vectorises), then the two ends
        let inner = &mut out[1..width - 1];
        for ((o, &a), &b) in inner.iter_mut().zip(&plane[..width - 2]).zip(&plane[2..]) {
            *o += u16::from(a.max(b) - a.min(b));
        }
        out[0] += at(0);
        out[width - 1] += at(width - 1);
    }
}

/// Writes the prefiltered row `y` of `base` (planes `[y][c][x]`, `height` rows) into `out`:
/// plane c at `out[c * stride ..]`, in image order, or reversed (`x` at `width - 1 - x`) when
/// `reverse` is set. `scratch` holds at least `width` i32.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn filter_row(
    cfg: &MatcherConfig,
    base: &[u8],
    width: usize,
    height: usize,
    y: usize,
    out: &mut [u8],
    stride: usize,
    reverse: bool,
    scratch: &mut [i32],
) {
    let channels = cfg.channels();
    let cap = i32::from(cfg.prefilter_cap);
    let row = |yy: usize, c: usize| -> &[u8] {
        let start = (yy * channels + c) * width;
        &base[start..start + width]
    };
    for c in 0..channels {
        let dst = &mut out[c * stride..c * stride + width];
        match cfg.prefilter {
            PrefilterKind::None => dst.copy_from_slice(row(y, c)),
            PrefilterKind::XSobel => {
                let up = row(y.saturating_sub(1), c);
                let mid = row(y, c);
                let down = row((y + 1).min(height - 1), c);
                let at = |x: usize| -> u8 {
                    let l = x.saturating_sub(1);
                    let r = (x + 1).min(width - 1);
                    let d = |p: &[u8]| i32::from(p[r]) - i32::from(p[l]);
                    let s = d(up) + 2 * d(mid) + d(down);
                    // clamp to [0, 2 cap] <= 126
                    (s.clamp(-cap, cap) + cap) as u8
                };
                if width >= 3 {
                    // interior without clamps, in i16 (|s| <= 4 * 255), vectorises
                    let cap16 = cap as i16;
                    let it = dst[1..width - 1]
                        .iter_mut()
                        .zip(up[..width - 2].iter().zip(&up[2..]))
                        .zip(mid[..width - 2].iter().zip(&mid[2..]))
                        .zip(down[..width - 2].iter().zip(&down[2..]));
                    for (((o, (&ul, &ur)), (&ml, &mr)), (&dl, &dr)) in it {
                        let s = (i16::from(ur) - i16::from(ul))
                            + 2 * (i16::from(mr) - i16::from(ml))
                            + (i16::from(dr) - i16::from(dl));
                        *o = (s.clamp(-cap16, cap16) + cap16) as u8;
                    }
                    dst[0] = at(0);
                    dst[width - 1] = at(width - 1);
                } else {
                    for (x, o) in dst.iter_mut().enumerate() {
                        *o = at(x);
                    }
                }
            }
            PrefilterKind::MeanNormalised => {
                let half = MEAN_PREFILTER_SIZE / 2;
                let col = &mut scratch[..width];
                col.fill(0);
                for j in 0..MEAN_PREFILTER_SIZE {
                    let yy = (y + j).saturating_sub(half).min(height - 1);
                    for (s, &v) in col.iter_mut().zip(row(yy, c)) {
                        *s += i32::from(v);
                    }
                }
                let n = (MEAN_PREFILTER_SIZE * MEAN_PREFILTER_SIZE) as i32;
                let mid = row(y, c);
                for x in 0..width {
                    let mut sum = 0;
                    for i in 0..MEAN_PREFILTER_SIZE {
                        sum += col[(x + i).saturating_sub(half).min(width - 1)];
                    }
                    let v = (n * i32::from(mid[x]) - sum) / n;
                    dst[x] = (v.clamp(-cap, cap) + cap) as u8;
                }
            }
        }
        if reverse {
            dst.reverse();
        }
    }
}
