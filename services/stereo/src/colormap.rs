//! Disparity maps as colour images: Google's Turbo colour map (perceptual, near is red,
//! far is blue), black where there is no estimate.

use std::path::Path;

/// Errors of [`write_disparity_png`].
#[derive(Debug, thiserror::Error)]
pub enum ColormapError {
    /// The map does not have `width * height` values.
    #[error("disparity map has {found} values, expected {width} x {height} = {expected}")]
    Size {
        /// width, px
        width: u32,
        /// height, px
        height: u32,
        /// `width * height`
        expected: usize,
        /// values given
        found: usize,
    },
    /// The PNG could not be encoded or written.
    #[error("writing {path}: {source}")]
    Image {
        /// the file
        path: String,
        /// the cause
        source: image::ImageError,
    },
}

/// Turbo at `t in [0, 1]` (Mikhailov's polynomial approximation), as RGB8.
pub fn turbo(t: f32) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (t2, t3, t4, t5) = (t * t, t * t * t, t * t * t * t, t * t * t * t * t);
    let r = 0.135_721_4 + 4.615_392_6 * t - 42.660_324 * t2 + 132.131_08 * t3 - 152.942_39 * t4
        + 59.286_38 * t5;
    let g = 0.091_402_6 + 2.194_188_4 * t + 4.842_966_6 * t2 - 14.185_034 * t3
        + 4.277_298_6 * t4
        + 2.829_566 * t5;
    let b = 0.106_673_3 + 12.641_946 * t - 60.582_05 * t2 + 110.362_77 * t3 - 89.903_11 * t4
        + 27.348_25 * t5;
    let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// Colours `disp_px` (+inf or NaN = invalid, black) into `out_rgb` (3 bytes per value),
/// 0 px blue to `max_disp_px` red. Writes `min(disp.len(), out.len() / 3)` pixels.
pub fn disparity_to_rgb(disp_px: &[f32], max_disp_px: f32, out_rgb: &mut [u8]) {
    let scale = if max_disp_px > 0.0 {
        1.0 / max_disp_px
    } else {
        0.0
    };
    for (&d, px) in disp_px.iter().zip(out_rgb.chunks_exact_mut(3)) {
        let c = if d.is_finite() {
            turbo(d * scale)
        } else {
            [0, 0, 0]
        };
        px.copy_from_slice(&c);
    }
}

/// Writes `disp_px` (`width x height`, row-major) as a Turbo-coloured PNG.
pub fn write_disparity_png(
    path: &Path,
    disp_px: &[f32],
    width: u32,
    height: u32,
    max_disp_px: f32,
) -> Result<(), ColormapError> {
    let expected = width as usize * height as usize;
    if disp_px.len() != expected {
        return Err(ColormapError::Size {
            width,
            height,
            expected,
            found: disp_px.len(),
        });
    }
    let mut rgb = vec![0u8; expected * 3];
    disparity_to_rgb(disp_px, max_disp_px, &mut rgb);
    image::save_buffer(path, &rgb, width, height, image::ExtendedColorType::Rgb8).map_err(
        |source| ColormapError::Image {
            path: path.display().to_string(),
            source,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_is_black_and_ends_differ() {
        let d = [f32::INFINITY, 0.0, 64.0, f32::NAN];
        let mut rgb = [7u8; 12];
        disparity_to_rgb(&d, 64.0, &mut rgb);
        assert_eq!(&rgb[0..3], &[0, 0, 0]);
        assert_eq!(&rgb[9..12], &[0, 0, 0]);
        // far is dark, the middle green, near red
        assert!(rgb[3..6].iter().all(|&v| v < 64), "{rgb:?}");
        assert!(turbo(0.5)[1] > 200, "{:?}", turbo(0.5));
        assert!(rgb[6] > 100 && rgb[6] > rgb[8], "{rgb:?}");
    }

    #[test]
    fn writes_a_png() {
        let dir = match tempfile::tempdir() {
            Ok(d) => d,
            Err(e) => panic!("{e}"),
        };
        let path = dir.path().join("d.png");
        let d: Vec<f32> = (0..64).map(|i| i as f32).collect();
        assert!(write_disparity_png(&path, &d, 8, 8, 63.0).is_ok());
        assert!(path.exists());
        assert!(matches!(
            write_disparity_png(&path, &d, 9, 8, 63.0),
            Err(ColormapError::Size { found: 64, .. })
        ));
    }
}
