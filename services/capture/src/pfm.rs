//! Portable float maps (PFM), the Middlebury format for disparity and depth: `Pf` (one
//! channel), width and height, a negative scale for little-endian data, then rows from the
//! bottom of the image to the top. Invalid values are `+inf`.

use std::io::Write;
use std::path::Path;

/// Writing a PFM failed.
#[derive(Debug, thiserror::Error)]
pub enum PfmError {
    /// `values` does not hold `width * height` numbers.
    #[error("{found} values for a {width}x{height} map (expected {})", expected_len(.width, .height))]
    Size {
        /// width
        width: usize,
        /// height
        height: usize,
        /// values given
        found: usize,
    },
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// the file
        path: String,
        /// why
        source: std::io::Error,
    },
}

/// `width * height` for an error message, without overflowing on a garbage size.
fn expected_len(width: &usize, height: &usize) -> String {
    width
        .checked_mul(*height)
        .map_or_else(|| "more than usize::MAX".to_string(), |n| n.to_string())
}

/// Encodes a one-channel map as PFM bytes.
pub fn encode_pfm(values: &[f32], width: usize, height: usize) -> Result<Vec<u8>, PfmError> {
    // checked: a garbage size must be an error, not an overflow
    if width.checked_mul(height) != Some(values.len()) {
        return Err(PfmError::Size {
            width,
            height,
            found: values.len(),
        });
    }
    let mut out = format!("Pf\n{width} {height}\n-1.0\n").into_bytes();
    out.reserve(values.len() * 4);
    for row in (0..height).rev() {
        for v in &values[row * width..(row + 1) * width] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

/// Writes a one-channel map to `path`.
pub fn write_pfm(path: &Path, values: &[f32], width: usize, height: usize) -> Result<(), PfmError> {
    let bytes = encode_pfm(values, width, height)?;
    let io = |source| PfmError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut f = std::fs::File::create(path).map_err(io)?;
    f.write_all(&bytes).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_bottom_up_little_endian() {
        let bytes = encode_pfm(&[1.0, 2.0, 3.0, f32::INFINITY], 2, 2).expect("encode");
        let header = b"Pf\n2 2\n-1.0\n";
        assert_eq!(&bytes[..header.len()], header);
        let data: Vec<f32> = bytes[header.len()..]
            .chunks(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(data[..2], [3.0, f32::INFINITY]);
        assert_eq!(data[2..], [1.0, 2.0]);
        assert!(matches!(
            encode_pfm(&[1.0], 2, 2),
            Err(PfmError::Size { found: 1, .. })
        ));
    }

    /// Regression (fuzzing, issue 7): a size whose product overflows panicked in the check
    /// and in the error's message instead of being reported.
    #[test]
    fn an_overflowing_size_is_an_error() {
        let err = encode_pfm(&[1.0], usize::MAX, 2).expect_err("overflowing size");
        let text = err.to_string();
        assert!(text.contains(&format!("{}x2", usize::MAX)), "{text}");
        assert!(text.contains("more than usize::MAX"), "{text}");
    }
}
