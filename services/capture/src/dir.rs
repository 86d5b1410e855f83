//! Replays a folder of rectified left/right PNG pairs.
//!
//! File names follow two patterns with one index field each:
//!
//! - `{index}`: the decimal index without padding (`left_{index}.png` → `left_7.png`);
//! - `{index:0N}`: zero-padded to N digits, N in 1..=20 (`left_{index:06}.png` →
//!   `left_000007.png`; an index with more than N digits is written in full).
//!
//! [`DirSource::open`] lists the folder once: every file matching the left pattern with an
//! index at or above `first_index`, in index order (gaps are allowed), each of which must have
//! its right file. Frames are then decoded one pair per [`DirSource::next_into`] call straight
//! into caller-owned RGB8 buffers. A pair that fails to decode is reported and skipped: the
//! next call moves on to the next pair, so one corrupt file never stalls the source.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use image::codecs::png::PngDecoder;
use image::{ColorType, DynamicImage, ImageDecoder, Limits};
use serde::Deserialize;

/// The largest image side accepted, pixels.
pub const MAX_SIDE_PX: u32 = 4096;

/// Where the pairs are and how their files are named.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirSourceConfig {
    /// the folder holding the PNG files
    pub path: PathBuf,
    /// file name pattern of left images (default `left_{index:06}.png`)
    #[serde(default = "default_left_pattern")]
    pub left_pattern: String,
    /// file name pattern of right images (default `right_{index:06}.png`)
    #[serde(default = "default_right_pattern")]
    pub right_pattern: String,
    /// pairs with a smaller index are skipped (default 0)
    #[serde(default)]
    pub first_index: u64,
    /// start again from the first pair after the last (default false)
    #[serde(default)]
    pub loop_playback: bool,
}

fn default_left_pattern() -> String {
    "left_{index:06}.png".to_string()
}

fn default_right_pattern() -> String {
    "right_{index:06}.png".to_string()
}

impl DirSourceConfig {
    /// A configuration for `path` with the default patterns, from index 0, not looping.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            left_pattern: default_left_pattern(),
            right_pattern: default_right_pattern(),
            first_index: 0,
            loop_playback: false,
        }
    }
}

/// Errors of the folder source; each names the file or folder and the problem.
#[derive(Debug, thiserror::Error)]
pub enum DirError {
    /// The folder does not exist.
    #[error("image folder {} does not exist", .path.display())]
    MissingFolder {
        /// the folder
        path: PathBuf,
    },
    /// The path exists but is not a folder.
    #[error("{} is not a folder", .path.display())]
    NotAFolder {
        /// the path
        path: PathBuf,
    },
    /// The folder could not be listed.
    #[error("cannot list image folder {}: {source}", .path.display())]
    ReadFolder {
        /// the folder
        path: PathBuf,
        /// what the operating system said
        source: std::io::Error,
    },
    /// A file name pattern is not usable.
    #[error("bad file name pattern {pattern:?}: {message}")]
    Pattern {
        /// the pattern as given
        pattern: String,
        /// what is wrong with it
        message: String,
    },
    /// No left file matches the pattern (at or above the first index).
    #[error(
        "no image pairs in {}: no file matches {left_pattern:?} with index >= {first_index} \
         (right pattern {right_pattern:?})",
        .path.display()
    )]
    NoPairs {
        /// the folder
        path: PathBuf,
        /// the left pattern
        left_pattern: String,
        /// the right pattern
        right_pattern: String,
        /// the first index asked for
        first_index: u64,
    },
    /// A left image has no right image.
    #[error("{} has no right image: {} is missing", .left.display(), .right.display())]
    MissingRight {
        /// the left file
        left: PathBuf,
        /// the right file that should exist
        right: PathBuf,
    },
    /// A file could not be read or is not a valid PNG.
    #[error("cannot decode {}: {message}", .path.display())]
    Decode {
        /// the file
        path: PathBuf,
        /// the decoder's or the operating system's message
        message: String,
    },
    /// An image's size differs from the first pair's.
    #[error(
        "{} is {}x{} pixels, expected {}x{} (the size of the first pair)",
        .path.display(), .found.0, .found.1, .expected.0, .expected.1
    )]
    SizeMismatch {
        /// the file
        path: PathBuf,
        /// (width, height) of the first pair
        expected: (u32, u32),
        /// (width, height) of this file
        found: (u32, u32),
    },
    /// A caller buffer has the wrong length.
    #[error("{buffer} buffer has {found} bytes, expected {expected} (width * height * 3)")]
    BufferSize {
        /// "left_rgb" or "right_rgb"
        buffer: &'static str,
        /// the length the frame size needs
        expected: usize,
        /// the length given
        found: usize,
    },
}

/// A file name pattern with one `{index}` / `{index:0N}` index field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FilePattern {
    prefix: String,
    suffix: String,
    /// minimum digits (zero padding); 0 for none
    width: usize,
}

impl FilePattern {
    /// Parses a pattern such as `left_{index:06}.png`.
    pub fn parse(pattern: &str) -> Result<Self, DirError> {
        let bad = |message: &str| DirError::Pattern {
            pattern: pattern.to_string(),
            message: message.to_string(),
        };
        if pattern.contains('/') || pattern.contains(std::path::MAIN_SEPARATOR) {
            return Err(bad("must be a file name without a folder"));
        }
        let Some(open) = pattern.find('{') else {
            return Err(bad("needs a {index} or {index:0N} field"));
        };
        let Some(close_rel) = pattern[open..].find('}') else {
            return Err(bad("unclosed '{'"));
        };
        let close = open + close_rel;
        let (prefix, rest) = (&pattern[..open], &pattern[close + 1..]);
        if rest.contains('{') || rest.contains('}') || prefix.contains('}') {
            return Err(bad("must hold exactly one {index} field"));
        }
        let inner = &pattern[open + 1..close];
        let width = match inner.strip_prefix("index") {
            Some("") => 0,
            Some(spec) => {
                let digits = spec
                    .strip_prefix(":0")
                    .ok_or_else(|| bad("the index field is {index} or {index:0N}"))?;
                match digits.parse::<usize>() {
                    Ok(n)
                        if (1..=20).contains(&n) && digits.bytes().all(|b| b.is_ascii_digit()) =>
                    {
                        n
                    }
                    _ => return Err(bad("the padding N in {index:0N} must be 1..=20")),
                }
            }
            None => return Err(bad("the index field is {index} or {index:0N}")),
        };
        Ok(Self {
            prefix: prefix.to_string(),
            suffix: rest.to_string(),
            width,
        })
    }

    /// The file name for `index`.
    pub fn format(&self, index: u64) -> String {
        format!(
            "{}{:0width$}{}",
            self.prefix,
            index,
            self.suffix,
            width = self.width
        )
    }

    /// The index of a file name that this pattern produces, if it is one.
    pub fn match_name(&self, name: &str) -> Option<u64> {
        let digits = name
            .strip_prefix(&self.prefix)?
            .strip_suffix(&self.suffix)?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let index = digits.parse::<u64>().ok()?;
        // only the canonical spelling (padding as the pattern writes it) counts
        (self.format(index) == name).then_some(index)
    }
}

/// One pair of files found at open.
#[derive(Debug, Clone, PartialEq, Eq)]
struct PairPaths {
    index: u64,
    left: PathBuf,
    right: PathBuf,
}

/// What [`DirSource::next_into`] decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PairInfo {
    /// the index in the file names
    pub index: u64,
    /// the left file
    pub left_path: PathBuf,
    /// the right file
    pub right_path: PathBuf,
}

/// A source of stereo pairs from a folder of PNG files.
#[derive(Debug)]
pub struct DirSource {
    pairs: Vec<PairPaths>,
    cursor: usize,
    loop_playback: bool,
    frame_size: (u32, u32),
}

impl DirSource {
    /// Lists the folder and reads the first pair's PNG header for the frame size.
    pub fn open(cfg: &DirSourceConfig) -> Result<Self, DirError> {
        let left_pattern = FilePattern::parse(&cfg.left_pattern)?;
        let right_pattern = FilePattern::parse(&cfg.right_pattern)?;
        if left_pattern == right_pattern {
            return Err(DirError::Pattern {
                pattern: cfg.right_pattern.clone(),
                message: "the right pattern must differ from the left pattern".to_string(),
            });
        }
        let folder = &cfg.path;
        if !folder.exists() {
            return Err(DirError::MissingFolder {
                path: folder.clone(),
            });
        }
        if !folder.is_dir() {
            return Err(DirError::NotAFolder {
                path: folder.clone(),
            });
        }
        let list_err = |source| DirError::ReadFolder {
            path: folder.clone(),
            source,
        };
        let mut lefts = Vec::new();
        for entry in std::fs::read_dir(folder).map_err(list_err)? {
            let entry = entry.map_err(list_err)?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else {
                continue;
            };
            if let Some(index) = left_pattern.match_name(name) {
                if index >= cfg.first_index {
                    lefts.push((index, entry.path()));
                }
            }
        }
        lefts.sort();
        let mut pairs = Vec::with_capacity(lefts.len());
        for (index, left) in lefts {
            let right = folder.join(right_pattern.format(index));
            if !right.is_file() {
                return Err(DirError::MissingRight { left, right });
            }
            pairs.push(PairPaths { index, left, right });
        }
        let Some(first) = pairs.first() else {
            return Err(DirError::NoPairs {
                path: folder.clone(),
                left_pattern: cfg.left_pattern.clone(),
                right_pattern: cfg.right_pattern.clone(),
                first_index: cfg.first_index,
            });
        };
        let frame_size = open_png(&first.left)?.dimensions();
        Ok(Self {
            pairs,
            cursor: 0,
            loop_playback: cfg.loop_playback,
            frame_size,
        })
    }

    /// (width, height) of every frame, from the first pair's PNG header.
    pub fn frame_size(&self) -> (u32, u32) {
        self.frame_size
    }

    /// How many pairs were found at open.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pairs were found (never true for an opened source).
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Bytes of one RGB8 frame.
    pub fn rgb_len(&self) -> usize {
        self.frame_size.0 as usize * self.frame_size.1 as usize * 3
    }

    /// Decodes the next pair into caller-owned RGB8 buffers (left, then right, each
    /// `w * h * 3` bytes); `Ok(None)` after the last pair when not looping. On a decode or
    /// size error the pair is skipped (the next call decodes the following pair) and the
    /// buffers' contents are unspecified. A wrong buffer length is reported before anything
    /// is read and does not skip the pair.
    pub fn next_into(
        &mut self,
        left_rgb: &mut [u8],
        right_rgb: &mut [u8],
    ) -> Result<Option<PairInfo>, DirError> {
        let expected = self.rgb_len();
        for (buffer, found) in [("left_rgb", left_rgb.len()), ("right_rgb", right_rgb.len())] {
            if found != expected {
                return Err(DirError::BufferSize {
                    buffer,
                    expected,
                    found,
                });
            }
        }
        if self.cursor >= self.pairs.len() {
            if self.loop_playback {
                self.cursor = 0;
            } else {
                return Ok(None);
            }
        }
        let Some(pair) = self.pairs.get(self.cursor) else {
            return Ok(None);
        };
        self.cursor += 1;
        decode_into(&pair.left, self.frame_size, left_rgb)?;
        decode_into(&pair.right, self.frame_size, right_rgb)?;
        Ok(Some(PairInfo {
            index: pair.index,
            left_path: pair.left.clone(),
            right_path: pair.right.clone(),
        }))
    }
}

fn decode_error(path: &Path, message: impl ToString) -> DirError {
    DirError::Decode {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

fn open_png(path: &Path) -> Result<PngDecoder<BufReader<File>>, DirError> {
    let file = File::open(path).map_err(|e| decode_error(path, e))?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE_PX);
    limits.max_image_height = Some(MAX_SIDE_PX);
    PngDecoder::with_limits(BufReader::new(file), limits).map_err(|e| decode_error(path, e))
}

/// Decodes `path` into `out` (RGB8, `expected` size): straight into the slice when the PNG
/// is RGB8, through a conversion otherwise.
fn decode_into(path: &Path, expected: (u32, u32), out: &mut [u8]) -> Result<(), DirError> {
    let decoder = open_png(path)?;
    let found = decoder.dimensions();
    if found != expected {
        return Err(DirError::SizeMismatch {
            path: path.to_path_buf(),
            expected,
            found,
        });
    }
    if decoder.color_type() == ColorType::Rgb8 {
        if decoder.total_bytes() != out.len() as u64 {
            return Err(decode_error(path, "decoded size does not match the frame"));
        }
        decoder.read_image(out).map_err(|e| decode_error(path, e))
    } else {
        let rgb = DynamicImage::from_decoder(decoder)
            .map_err(|e| decode_error(path, e))?
            .into_rgb8();
        let raw = rgb.as_raw();
        if raw.len() != out.len() {
            return Err(decode_error(path, "decoded size does not match the frame"));
        }
        out.copy_from_slice(raw);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use image::{GrayImage, ImageBuffer, Rgb, RgbImage, Rgba, RgbaImage};

    fn rgb(w: u32, h: u32, seed: u8) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            Rgb([
                (x as u8).wrapping_mul(3).wrapping_add(seed),
                (y as u8).wrapping_mul(5),
                seed,
            ])
        })
    }

    fn write_pair(dir: &Path, index: u64, w: u32, h: u32) {
        rgb(w, h, index as u8)
            .save(dir.join(format!("left_{index:06}.png")))
            .unwrap();
        rgb(w, h, 100 + index as u8)
            .save(dir.join(format!("right_{index:06}.png")))
            .unwrap();
    }

    fn buffers(src: &DirSource) -> (Vec<u8>, Vec<u8>) {
        (vec![0; src.rgb_len()], vec![0; src.rgb_len()])
    }

    #[test]
    fn patterns_parse_format_and_match() {
        let p = FilePattern::parse("left_{index:06}.png").unwrap();
        assert_eq!(p.format(7), "left_000007.png");
        assert_eq!(p.format(1_234_567), "left_1234567.png");
        assert_eq!(p.match_name("left_000007.png"), Some(7));
        assert_eq!(p.match_name("left_1234567.png"), Some(1_234_567));
        assert_eq!(p.match_name("left_7.png"), None);
        assert_eq!(p.match_name("left_00007.png"), None);
        assert_eq!(p.match_name("left_00000x.png"), None);
        assert_eq!(p.match_name("right_000007.png"), None);
        let q = FilePattern::parse("{index}-L.png").unwrap();
        assert_eq!(q.format(12), "12-L.png");
        assert_eq!(q.match_name("12-L.png"), Some(12));
        assert_eq!(q.match_name("012-L.png"), None);
        for bad in [
            "left.png",
            "l_{idx}.png",
            "l_{index:6}.png",
            "l_{index}_{index}.png",
            "a/{index}.png",
            "l_{index:00}.png",
            "l_{index",
        ] {
            let err = FilePattern::parse(bad).unwrap_err();
            assert!(matches!(err, DirError::Pattern { .. }), "{bad}");
            assert!(err.to_string().contains(bad), "{err}");
        }
    }

    #[test]
    fn happy_path_with_loop_wrap_around() {
        let dir = tempfile::tempdir().unwrap();
        for i in [3, 4, 6] {
            write_pair(dir.path(), i, 8, 6);
        }
        // a stray file and one below first_index are ignored
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        write_pair(dir.path(), 1, 8, 6);
        let cfg = DirSourceConfig {
            first_index: 2,
            loop_playback: true,
            ..DirSourceConfig::new(dir.path())
        };
        let mut src = DirSource::open(&cfg).unwrap();
        assert_eq!(src.frame_size(), (8, 6));
        assert_eq!(src.len(), 3);
        let (mut l, mut r) = buffers(&src);
        let mut seen = Vec::new();
        for _ in 0..5 {
            let info = src.next_into(&mut l, &mut r).unwrap().unwrap();
            assert_eq!(l, rgb(8, 6, info.index as u8).into_raw());
            assert_eq!(r, rgb(8, 6, 100 + info.index as u8).into_raw());
            assert_eq!(
                info.left_path,
                dir.path().join(format!("left_{:06}.png", info.index))
            );
            seen.push(info.index);
        }
        assert_eq!(seen, vec![3, 4, 6, 3, 4]);
    }

    #[test]
    fn end_without_loop() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 4, 4);
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let (mut l, mut r) = buffers(&src);
        assert!(src.next_into(&mut l, &mut r).unwrap().is_some());
        assert!(src.next_into(&mut l, &mut r).unwrap().is_none());
        assert!(src.next_into(&mut l, &mut r).unwrap().is_none());
    }

    #[test]
    fn missing_folder_is_named() {
        let err = DirSource::open(&DirSourceConfig::new("/nonexistent/pairs")).unwrap_err();
        assert!(matches!(err, DirError::MissingFolder { .. }));
        assert!(err.to_string().contains("/nonexistent/pairs"), "{err}");
        let file = tempfile::NamedTempFile::new().unwrap();
        let err = DirSource::open(&DirSourceConfig::new(file.path())).unwrap_err();
        assert!(matches!(err, DirError::NotAFolder { .. }), "{err}");
    }

    #[test]
    fn no_pairs_names_the_patterns() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 1, 4, 4);
        let cfg = DirSourceConfig {
            left_pattern: "L{index}.png".to_string(),
            right_pattern: "R{index}.png".to_string(),
            ..DirSourceConfig::new(dir.path())
        };
        let err = DirSource::open(&cfg).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, DirError::NoPairs { .. }));
        assert!(
            msg.contains("L{index}.png") && msg.contains("R{index}.png"),
            "{msg}"
        );
        // the same when every pair is below first_index
        let cfg = DirSourceConfig {
            first_index: 5,
            ..DirSourceConfig::new(dir.path())
        };
        assert!(matches!(
            DirSource::open(&cfg),
            Err(DirError::NoPairs { first_index: 5, .. })
        ));
    }

    #[test]
    fn left_without_right_is_named() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 4, 4);
        rgb(4, 4, 0)
            .save(dir.path().join("left_000001.png"))
            .unwrap();
        let err = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, DirError::MissingRight { .. }));
        assert!(
            msg.contains("left_000001.png") && msg.contains("right_000001.png"),
            "{msg}"
        );
    }

    #[test]
    fn corrupt_png_is_reported_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        for i in 0..3 {
            write_pair(dir.path(), i, 6, 5);
        }
        std::fs::write(dir.path().join("right_000001.png"), b"not a png at all").unwrap();
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let (mut l, mut r) = buffers(&src);
        assert_eq!(src.next_into(&mut l, &mut r).unwrap().unwrap().index, 0);
        let err = src.next_into(&mut l, &mut r).unwrap_err();
        assert!(matches!(err, DirError::Decode { .. }));
        assert!(err.to_string().contains("right_000001.png"), "{err}");
        // the source moved on
        assert_eq!(src.next_into(&mut l, &mut r).unwrap().unwrap().index, 2);
        assert!(src.next_into(&mut l, &mut r).unwrap().is_none());
    }

    #[test]
    fn truncated_png_is_a_decode_error() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 64, 64);
        write_pair(dir.path(), 1, 64, 64);
        let path = dir.path().join("left_000001.png");
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let (mut l, mut r) = buffers(&src);
        src.next_into(&mut l, &mut r).unwrap();
        let err = src.next_into(&mut l, &mut r).unwrap_err();
        assert!(
            matches!(err, DirError::Decode { ref path, .. } if path.ends_with("left_000001.png")),
            "{err}"
        );
    }

    #[test]
    fn first_left_unreadable_fails_open() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 4, 4);
        std::fs::write(dir.path().join("left_000000.png"), b"junk").unwrap();
        let err = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap_err();
        assert!(matches!(err, DirError::Decode { .. }), "{err}");
    }

    #[test]
    fn size_mismatches_are_reported_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 8, 6);
        write_pair(dir.path(), 1, 10, 6); // both differ from the first pair
        write_pair(dir.path(), 2, 8, 6);
        rgb(8, 6, 3)
            .save(dir.path().join("left_000003.png"))
            .unwrap();
        rgb(8, 7, 3)
            .save(dir.path().join("right_000003.png"))
            .unwrap(); // right differs from left
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let (mut l, mut r) = buffers(&src);
        assert_eq!(src.next_into(&mut l, &mut r).unwrap().unwrap().index, 0);
        match src.next_into(&mut l, &mut r).unwrap_err() {
            DirError::SizeMismatch {
                path,
                expected,
                found,
            } => {
                assert!(path.ends_with("left_000001.png"));
                assert_eq!((expected, found), ((8, 6), (10, 6)));
            }
            other => panic!("{other}"),
        }
        assert_eq!(src.next_into(&mut l, &mut r).unwrap().unwrap().index, 2);
        let err = src.next_into(&mut l, &mut r).unwrap_err();
        assert!(
            err.to_string()
                .contains("right_000003.png is 8x7 pixels, expected 8x6"),
            "{err}"
        );
        assert!(src.next_into(&mut l, &mut r).unwrap().is_none());
    }

    #[test]
    fn non_rgb8_images_are_converted() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (5, 3);
        // grey left, RGBA right
        GrayImage::from_fn(w, h, |x, _| image::Luma([x as u8 * 40]))
            .save(dir.path().join("left_000000.png"))
            .unwrap();
        RgbaImage::from_fn(w, h, |x, y| Rgba([x as u8, y as u8, 7, 128]))
            .save(dir.path().join("right_000000.png"))
            .unwrap();
        // 16-bit RGB pair
        let deep: ImageBuffer<Rgb<u16>, Vec<u16>> =
            ImageBuffer::from_fn(w, h, |x, _| Rgb([x as u16 * 257 * 50, 65535, 0]));
        deep.save(dir.path().join("left_000001.png")).unwrap();
        deep.save(dir.path().join("right_000001.png")).unwrap();
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let (mut l, mut r) = buffers(&src);
        src.next_into(&mut l, &mut r).unwrap().unwrap();
        assert_eq!(&l[..6], &[0, 0, 0, 40, 40, 40]);
        assert_eq!(&r[3..9], &[1, 0, 7, 2, 0, 7]);
        src.next_into(&mut l, &mut r).unwrap().unwrap();
        assert_eq!(&l[..6], &[0, 255, 0, 50, 255, 0]);
        assert_eq!(l, r);
    }

    #[test]
    fn wrong_buffer_size_does_not_skip() {
        let dir = tempfile::tempdir().unwrap();
        write_pair(dir.path(), 0, 4, 4);
        let mut src = DirSource::open(&DirSourceConfig::new(dir.path())).unwrap();
        let mut small = vec![0u8; 3];
        let mut ok = vec![0u8; src.rgb_len()];
        let err = src.next_into(&mut small, &mut ok).unwrap_err();
        assert!(matches!(
            err,
            DirError::BufferSize {
                buffer: "left_rgb",
                expected: 48,
                found: 3
            }
        ));
        let err = src.next_into(&mut ok.clone(), &mut small).unwrap_err();
        assert!(matches!(
            err,
            DirError::BufferSize {
                buffer: "right_rgb",
                ..
            }
        ));
        let mut ok2 = vec![0u8; src.rgb_len()];
        assert_eq!(src.next_into(&mut ok, &mut ok2).unwrap().unwrap().index, 0);
    }

    #[test]
    fn config_deserialises_with_defaults() {
        let cfg: DirSourceConfig =
            toml::from_str("path = \"/data/run1\"\nloop_playback = true\n").unwrap();
        assert_eq!(cfg.left_pattern, "left_{index:06}.png");
        assert!(cfg.loop_playback);
        assert!(toml::from_str::<DirSourceConfig>("path = \"x\"\nlooping = true\n").is_err());
    }
}
