//! Evaluation of disparity maps against public stereo pairs with ground truth.
//!
//! The pairs live in `tests/data/stereo/` (Middlebury 2001/2003 and the scikit-image quarter-size
//! 2014 Motorcycle, with their citations and terms in that folder's README), described by its
//! `manifest.json`. This module reads the manifest ([`Manifest`]), loads a pair with its
//! ground truth (GT) and evaluation region ([`load_pair`]), reads PFM maps ([`read_pfm`]) and
//! scores an estimate ([`metrics`]) with exactly the definitions of the project's OpenCV
//! baseline (`scripts/opencv_baseline.py`), so that the figures compare one to one:
//!
//! * the **evaluation region** is every pixel with known GT, intersected with the pair's mask
//!   image (`== 255`) when the manifest names one;
//! * an estimate is **valid** when it is finite and `>= 0`; `+inf`, `NaN` and negative values
//!   mean "no estimate" (OpenCV's `-16` becomes `-1.0`);
//! * `invalid` is the share of the region without a valid estimate; `bad1` and `bad2` are the
//!   shares of *estimated* region pixels with `|d - gt| > 1` or `> 2` px; `bad2, inv=bad`
//!   counts the missing estimates as bad too; `mae` is the mean `|d - gt|` over estimated
//!   region pixels. Errors are computed in `f32`, as numpy does for `float32` arrays.
//!
//! It also holds the small pieces the `stereo-eval` binary needs and that deserve tests: the
//! median of timings, the replacement of a marked section in a Markdown file and a UTC date.
//! Nothing here knows of IPC.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::matcher::MatcherConfig;

/// The data folder, from the repository root.
pub const DATA_DIR_FROM_REPO_ROOT: &str = "tests/data/stereo";

/// The data folder of this checkout (an absolute path fixed at compile time). Binaries use it
/// when [`DATA_DIR_FROM_REPO_ROOT`] does not exist below the working directory.
pub fn checkout_data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(DATA_DIR_FROM_REPO_ROOT)
}

/// Loading or scoring evaluation data failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// why
        source: std::io::Error,
    },
    /// `manifest.json` is not valid JSON for a [`Manifest`].
    #[error("{path} is not a valid stereo manifest: {source}")]
    ManifestJson {
        /// the manifest
        path: PathBuf,
        /// what serde reported, with line and column
        source: serde_json::Error,
    },
    /// The manifest parsed but is inconsistent; every problem found is listed.
    #[error("{path}: {}", problems.join("; "))]
    ManifestInvalid {
        /// the manifest
        path: PathBuf,
        /// one message per problem, each naming the pair and the value
        problems: Vec<String>,
    },
    /// No pair of that name is in the manifest.
    #[error("no pair named {name:?} in {path} (it has: {})", known.join(", "))]
    UnknownPair {
        /// the manifest
        path: PathBuf,
        /// the name asked for
        name: String,
        /// the names the manifest has
        known: Vec<String>,
    },
    /// A matcher configuration file is not TOML, not a matcher table, or has bad values.
    #[error("{path}: {message}")]
    MatcherConfig {
        /// the file
        path: PathBuf,
        /// what is wrong (the parser's message, or every bad value)
        message: String,
    },
    /// An image could not be decoded.
    #[error("cannot decode image {path}: {source}")]
    Image {
        /// the image
        path: PathBuf,
        /// what the decoder reported
        source: image::ImageError,
    },
    /// An image or map does not have the size the manifest gives for the pair.
    #[error("{path} is {found_w}x{found_h}, the manifest says {expected_w}x{expected_h}")]
    Size {
        /// the file
        path: PathBuf,
        /// width from the manifest
        expected_w: usize,
        /// height from the manifest
        expected_h: usize,
        /// width of the file
        found_w: usize,
        /// height of the file
        found_h: usize,
    },
    /// A GT or mask image is not 8-bit grey (or a palette or RGB image whose colours are all grey).
    #[error("{path} must be 8-bit grey for {role}, found {found}")]
    PixelFormat {
        /// the image
        path: PathBuf,
        /// "ground truth" or "mask"
        role: &'static str,
        /// the decoded colour type, or the first non-grey pixel
        found: String,
    },
    /// The PFM header is malformed.
    #[error("{path}: bad PFM header: {problem}")]
    PfmHeader {
        /// the file
        path: PathBuf,
        /// what is wrong, with the offending token
        problem: String,
    },
    /// The PFM data section does not hold exactly width x height floats.
    #[error(
        "{path}: PFM {width}x{height} needs {expected} data bytes after the header, found {found}"
    )]
    PfmLength {
        /// the file
        path: PathBuf,
        /// width from the header
        width: usize,
        /// height from the header
        height: usize,
        /// bytes needed
        expected: usize,
        /// bytes present
        found: usize,
    },
    /// An estimate does not have one value per pixel of the pair.
    #[error("estimate for {pair} has {found} values, the pair has {expected} pixels")]
    EstimateLength {
        /// the pair
        pair: String,
        /// width x height
        expected: usize,
        /// values given
        found: usize,
    },
    /// The evaluation region of the pair is empty, so no metric is defined.
    #[error("the evaluation region of {pair} is empty")]
    EmptyRegion {
        /// the pair
        pair: String,
    },
}

/// `manifest.json` of the data folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Free text: conventions of the folder.
    #[serde(default)]
    pub description: String,
    /// The pairs, in the order they are evaluated.
    pub pairs: Vec<PairEntry>,
}

/// How a pair's GT file is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GtFormat {
    /// 8-bit grey PNG: disparity = value / `gt_scale`, value `gt_invalid` = unknown.
    Png8,
    /// One-channel PFM in px (times `gt_scale`); non-finite = unknown.
    Pfm,
}

/// The marker of unknown GT in the manifest: a raw PNG value, or `"inf"` for float maps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum GtInvalid {
    /// This raw 8-bit value means unknown.
    Value(u8),
    /// `"inf"`: non-finite values mean unknown.
    Named(InfMarker),
}

/// The string `"inf"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum InfMarker {
    /// `"inf"`
    #[serde(rename = "inf")]
    Inf,
}

/// One pair of `manifest.json`. Paths are relative to the manifest's folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairEntry {
    /// Short unique name, e.g. `teddy`.
    pub name: String,
    /// Dataset folder, e.g. `middlebury2001_2003`.
    pub dataset: String,
    /// Year of the Middlebury set.
    pub year: String,
    /// Citation key of the README's reference list.
    pub cite: String,
    /// Left image (8-bit RGB PNG).
    pub left: String,
    /// Right image (8-bit RGB PNG).
    pub right: String,
    /// Left-view GT disparity.
    pub gt: String,
    /// Encoding of [`PairEntry::gt`].
    pub gt_format: GtFormat,
    /// Stored value per pixel of disparity.
    pub gt_scale: f64,
    /// Marker of unknown GT.
    pub gt_invalid: GtInvalid,
    /// Where the GT was published when the file here is a derivative.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt_published: Option<String>,
    /// Mask images by name (`nonocc`, `all`, `disc`); 255 = in the region.
    #[serde(default)]
    pub masks: BTreeMap<String, String>,
    /// The mask that defines the evaluation region; `None`: every pixel with known GT.
    pub eval_mask: Option<String>,
    /// Image width in px.
    pub width: usize,
    /// Image height in px.
    pub height: usize,
    /// The dataset's official search range `[min, max]`, when it has one.
    pub official_disp_range: Option<[u32; 2]>,
    /// Search range `d in [0, ndisp)` (a multiple of 16).
    pub ndisp: u32,
    /// Smallest known GT disparity in px.
    pub gt_min: f64,
    /// Largest known GT disparity in px.
    pub gt_max: f64,
    /// Share of pixels with known GT.
    pub gt_valid_frac: f64,
}

impl Manifest {
    /// Reads and validates `root/manifest.json`.
    pub fn load(root: &Path) -> Result<Self, EvalError> {
        let path = root.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|source| EvalError::Io {
            path: path.clone(),
            source,
        })?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|source| EvalError::ManifestJson {
                path: path.clone(),
                source,
            })?;
        let problems = manifest.problems();
        if problems.is_empty() {
            Ok(manifest)
        } else {
            Err(EvalError::ManifestInvalid { path, problems })
        }
    }

    /// Every inconsistency of the manifest, one message each (empty when it is valid).
    pub fn problems(&self) -> Vec<String> {
        let mut problems = Vec::new();
        if self.pairs.is_empty() {
            problems.push("no pairs".to_string());
        }
        let mut seen = std::collections::BTreeSet::new();
        for p in &self.pairs {
            let n = &p.name;
            if !seen.insert(n.as_str()) {
                problems.push(format!("pair name {n:?} appears twice"));
            }
            if p.width == 0 || p.height == 0 {
                problems.push(format!("{n}: size {}x{} is empty", p.width, p.height));
            }
            if p.ndisp == 0 {
                problems.push(format!("{n}: ndisp is 0"));
            }
            if !(p.gt_scale.is_finite() && p.gt_scale > 0.0) {
                problems.push(format!("{n}: gt_scale {} is not positive", p.gt_scale));
            }
            match (p.gt_format, p.gt_invalid) {
                (GtFormat::Png8, GtInvalid::Value(_)) | (GtFormat::Pfm, GtInvalid::Named(_)) => {}
                (GtFormat::Png8, GtInvalid::Named(_)) => problems.push(format!(
                    "{n}: gt_format png8 needs a numeric gt_invalid, found \"inf\""
                )),
                (GtFormat::Pfm, GtInvalid::Value(v)) => problems.push(format!(
                    "{n}: gt_format pfm needs gt_invalid \"inf\", found {v}"
                )),
            }
            if let Some(m) = &p.eval_mask {
                if !p.masks.contains_key(m) {
                    problems.push(format!(
                        "{n}: eval_mask {m:?} is not among its masks ({})",
                        p.masks.keys().cloned().collect::<Vec<_>>().join(", ")
                    ));
                }
            }
            if p.gt_min.partial_cmp(&p.gt_max).is_none_or(|o| o.is_gt()) {
                problems.push(format!("{n}: gt_min {} > gt_max {}", p.gt_min, p.gt_max));
            }
            if p.gt_max >= f64::from(p.ndisp) {
                problems.push(format!(
                    "{n}: gt_max {} is outside the search range [0, {})",
                    p.gt_max, p.ndisp
                ));
            }
            if !(0.0..=1.0).contains(&p.gt_valid_frac) {
                problems.push(format!(
                    "{n}: gt_valid_frac {} is not in [0, 1]",
                    p.gt_valid_frac
                ));
            }
            let files = [&p.left, &p.right, &p.gt]
                .into_iter()
                .chain(p.masks.values());
            for f in files {
                let rel = Path::new(f);
                if rel.is_absolute()
                    || rel
                        .components()
                        .any(|c| matches!(c, std::path::Component::ParentDir))
                {
                    problems.push(format!("{n}: path {f:?} must stay inside the data folder"));
                }
            }
        }
        problems
    }

    /// The pair called `name`; `manifest_path` is only for the error.
    pub fn pair(&self, name: &str, manifest_path: &Path) -> Result<&PairEntry, EvalError> {
        self.pairs
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| EvalError::UnknownPair {
                path: manifest_path.to_path_buf(),
                name: name.to_string(),
                known: self.pairs.iter().map(|p| p.name.clone()).collect(),
            })
    }
}

/// A decoded pair with its GT and evaluation region, row-major, left view.
#[derive(Clone, PartialEq)]
pub struct StereoPair {
    /// The manifest's name.
    pub name: String,
    /// Width in px.
    pub width: usize,
    /// Height in px.
    pub height: usize,
    /// Left image, RGB, 3 bytes per pixel.
    pub left_rgb: Vec<u8>,
    /// Right image, RGB, 3 bytes per pixel.
    pub right_rgb: Vec<u8>,
    /// GT disparity in px of the left view; `+inf` = unknown.
    pub gt_px: Vec<f32>,
    /// Evaluation region: known GT, and inside the manifest's `eval_mask` when it names one.
    pub mask: Vec<bool>,
    /// Search range `d in [0, ndisp)`.
    pub ndisp: u32,
    /// Which region [`StereoPair::mask`] is: the mask's name, or `all-valid-GT`.
    pub region: String,
}

impl fmt::Debug for StereoPair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("StereoPair")
            .field("name", &self.name)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("ndisp", &self.ndisp)
            .field("region", &self.region)
            .field("eval_px", &self.eval_px())
            .finish_non_exhaustive()
    }
}

impl StereoPair {
    /// Number of pixels in the evaluation region.
    pub fn eval_px(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Nominal disparity evaluations per frame, `W * H * ndisp` (the baseline's MDE accounting).
    pub fn evaluations_per_frame(&self) -> u64 {
        (self.width as u64) * (self.height as u64) * u64::from(self.ndisp)
    }
}

/// Loads one pair: both images as RGB, the GT in px (`+inf` unknown) and the evaluation region.
/// Every file must have the manifest's size.
pub fn load_pair(root: &Path, entry: &PairEntry) -> Result<StereoPair, EvalError> {
    let (w, h) = (entry.width, entry.height);
    let left_rgb = load_rgb(&root.join(&entry.left), w, h)?;
    let right_rgb = load_rgb(&root.join(&entry.right), w, h)?;
    let gt_path = root.join(&entry.gt);
    // The manifest's scale, rounded to f32 as numpy does (`raw.astype(float32) / float(scale)`).
    let scale = entry.gt_scale as f32;
    let gt_px: Vec<f32> = match (entry.gt_format, entry.gt_invalid) {
        (GtFormat::Png8, GtInvalid::Value(unknown)) => load_grey(&gt_path, w, h, "ground truth")?
            .into_iter()
            .map(|v| {
                if v == unknown {
                    f32::INFINITY
                } else {
                    f32::from(v) / scale
                }
            })
            .collect(),
        (GtFormat::Pfm, GtInvalid::Named(InfMarker::Inf)) => {
            let (fw, fh, values) = read_pfm(&gt_path)?;
            check_size(&gt_path, w, h, fw, fh)?;
            values
                .into_iter()
                .map(|v| {
                    if v.is_finite() {
                        v / scale
                    } else {
                        f32::INFINITY
                    }
                })
                .collect()
        }
        (format, invalid) => {
            return Err(EvalError::ManifestInvalid {
                path: root.join("manifest.json"),
                problems: vec![format!(
                    "{}: gt_format {format:?} does not go with gt_invalid {invalid:?}",
                    entry.name
                )],
            })
        }
    };
    let mut mask: Vec<bool> = gt_px.iter().map(|g| g.is_finite()).collect();
    let region = match &entry.eval_mask {
        Some(name) => {
            let rel = entry
                .masks
                .get(name)
                .ok_or_else(|| EvalError::ManifestInvalid {
                    path: root.join("manifest.json"),
                    problems: vec![format!(
                        "{}: eval_mask {name:?} is not among its masks",
                        entry.name
                    )],
                })?;
            let m = load_grey(&root.join(rel), w, h, "mask")?;
            for (keep, v) in mask.iter_mut().zip(m) {
                *keep &= v == 255;
            }
            name.clone()
        }
        None => "all-valid-GT".to_string(),
    };
    Ok(StereoPair {
        name: entry.name.clone(),
        width: w,
        height: h,
        left_rgb,
        right_rgb,
        gt_px,
        mask,
        ndisp: entry.ndisp,
        region,
    })
}

fn check_size(
    path: &Path,
    expected_w: usize,
    expected_h: usize,
    found_w: usize,
    found_h: usize,
) -> Result<(), EvalError> {
    if (found_w, found_h) == (expected_w, expected_h) {
        Ok(())
    } else {
        Err(EvalError::Size {
            path: path.to_path_buf(),
            expected_w,
            expected_h,
            found_w,
            found_h,
        })
    }
}

fn decode(path: &Path) -> Result<image::DynamicImage, EvalError> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    image::load_from_memory(&bytes).map_err(|source| EvalError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn load_rgb(path: &Path, w: usize, h: usize) -> Result<Vec<u8>, EvalError> {
    let img = decode(path)?.to_rgb8();
    check_size(path, w, h, img.width() as usize, img.height() as usize)?;
    Ok(img.into_raw())
}

/// 8-bit grey values of a GT or mask image. Palette and RGB(A) images are accepted when every
/// pixel is grey (r = g = b), which is how OpenCV's `IMREAD_GRAYSCALE` sees them too.
fn load_grey(path: &Path, w: usize, h: usize, role: &'static str) -> Result<Vec<u8>, EvalError> {
    let img = decode(path)?;
    check_size(path, w, h, img.width() as usize, img.height() as usize)?;
    let format_error = |found: String| EvalError::PixelFormat {
        path: path.to_path_buf(),
        role,
        found,
    };
    match img {
        image::DynamicImage::ImageLuma8(g) => Ok(g.into_raw()),
        image::DynamicImage::ImageLumaA8(_) => Ok(img.to_luma8().into_raw()),
        image::DynamicImage::ImageRgb8(_) | image::DynamicImage::ImageRgba8(_) => {
            let rgb = img.to_rgb8();
            let mut out = Vec::with_capacity(w * h);
            for (i, p) in rgb.pixels().enumerate() {
                let [r, g, b] = p.0;
                if r != g || g != b {
                    return Err(format_error(format!(
                        "non-grey pixel ({r}, {g}, {b}) at x={} y={}",
                        i % w.max(1),
                        i / w.max(1)
                    )));
                }
                out.push(r);
            }
            Ok(out)
        }
        other => Err(format_error(format!("{:?}", other.color()))),
    }
}

/// Reads a one-channel PFM (`Pf`): returns `(width, height, values)` with rows top to bottom.
///
/// Both endiannesses are read (negative scale = little-endian, positive = big-endian); the
/// scale's magnitude is not applied (Middlebury writes 1). The data must be exactly
/// `width * height` floats. Three-channel `PF` files are refused.
pub fn read_pfm(path: &Path) -> Result<(usize, usize, Vec<f32>), EvalError> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pfm(&bytes, path)
}

/// [`read_pfm`] on bytes already in memory; `path` names them in errors.
pub fn parse_pfm(bytes: &[u8], path: &Path) -> Result<(usize, usize, Vec<f32>), EvalError> {
    let header = |problem: String| EvalError::PfmHeader {
        path: path.to_path_buf(),
        problem,
    };
    let mut pos = 0usize;
    let mut token = |what: &str| -> Result<String, EvalError> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() && pos - start < 32 {
            pos += 1;
        }
        if start == pos {
            return Err(header(format!("missing {what} (file ends at byte {pos})")));
        }
        let t = String::from_utf8_lossy(&bytes[start..pos]).into_owned();
        if pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            return Err(header(format!("{what} token {t:?}... is too long")));
        }
        Ok(t)
    };
    let magic = token("magic")?;
    match magic.as_str() {
        "Pf" => {}
        "PF" => {
            return Err(header(
                "three-channel PF maps are not supported, need Pf".to_string(),
            ))
        }
        other => return Err(header(format!("magic {other:?}, expected \"Pf\""))),
    }
    let dim = |t: String, what: &str| -> Result<usize, EvalError> {
        match t.parse::<usize>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(header(format!("{what} {t:?} is not a positive integer"))),
        }
    };
    let w_token = token("width")?;
    let h_token = token("height")?;
    let s_token = token("scale")?;
    let width = dim(w_token, "width")?;
    let height = dim(h_token, "height")?;
    let little_endian = match s_token.parse::<f64>() {
        Ok(s) if s < 0.0 => true,
        Ok(s) if s > 0.0 => false,
        _ => {
            return Err(header(format!(
                "scale {s_token:?} is not a non-zero number (its sign gives the byte order)"
            )))
        }
    };
    // Exactly one whitespace byte separates the scale from the data.
    if pos >= bytes.len() {
        return Err(header("no data after the scale".to_string()));
    }
    pos += 1;
    let data = &bytes[pos..];
    let expected = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| header(format!("size {width}x{height} overflows")))?;
    if data.len() != expected {
        return Err(EvalError::PfmLength {
            path: path.to_path_buf(),
            width,
            height,
            expected,
            found: data.len(),
        });
    }
    let mut values = vec![0.0f32; width * height];
    // Rows are stored bottom to top.
    for (stored_row, chunk) in data.chunks_exact(width * 4).enumerate() {
        let row = height - 1 - stored_row;
        let out = &mut values[row * width..(row + 1) * width];
        for (v, b) in out.iter_mut().zip(chunk.chunks_exact(4)) {
            let b = [b[0], b[1], b[2], b[3]];
            *v = if little_endian {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            };
        }
    }
    Ok((width, height, values))
}

/// Scores of one disparity map over a pair's evaluation region (see the module docs).
/// Shares are in percent; `NaN` when no region pixel has an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Estimated region pixels with `|d - gt| > 1` px, % of estimated.
    pub bad1_pct: f64,
    /// Estimated region pixels with `|d - gt| > 2` px, % of estimated.
    pub bad2_pct: f64,
    /// Region pixels without an estimate, % of the region.
    pub invalid_pct: f64,
    /// `> 2` px or no estimate, % of the region.
    pub bad2_inv_bad_pct: f64,
    /// Mean `|d - gt|` over estimated region pixels, px.
    pub mae_px: f64,
    /// Pixels in the region.
    pub eval_px: usize,
    /// Region pixels with an estimate.
    pub est_px: usize,
}

/// A matcher configuration from a TOML file: its `[stereo.matcher]` table (a run config),
/// or the whole file as a bare matcher table; validated.
pub fn load_matcher_config(path: &Path) -> Result<MatcherConfig, EvalError> {
    let bad = |message: String| EvalError::MatcherConfig {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let doc: toml::Table =
        toml::from_str(&text).map_err(|e| bad(format!("not valid TOML: {e}")))?;
    let table = match doc.get("stereo") {
        Some(toml::Value::Table(stereo)) => match stereo.get("matcher") {
            Some(toml::Value::Table(m)) => m.clone(),
            Some(other) => {
                return Err(bad(format!(
                    "stereo.matcher is a {}, not a table",
                    other.type_str()
                )))
            }
            None => return Err(bad("has [stereo] but no [stereo.matcher]".into())),
        },
        _ => doc,
    };
    let cfg: MatcherConfig = toml::Value::Table(table)
        .try_into()
        .map_err(|e| bad(format!("not a valid matcher table: {e}")))?;
    let problems = cfg.validate();
    if problems.is_empty() {
        Ok(cfg)
    } else {
        Err(bad(problems.join("; ")))
    }
}

/// Whether an estimate counts as one: finite and not negative.
pub fn is_estimate(d_px: f32) -> bool {
    d_px.is_finite() && d_px >= 0.0
}

/// Scores `est_px` (one value per pixel, row-major; `+inf`, `NaN` or `< 0` = no estimate)
/// against `pair`, with the OpenCV baseline's definitions.
pub fn metrics(est_px: &[f32], pair: &StereoPair) -> Result<Metrics, EvalError> {
    let expected = pair.width * pair.height;
    if est_px.len() != expected || pair.gt_px.len() != expected || pair.mask.len() != expected {
        return Err(EvalError::EstimateLength {
            pair: pair.name.clone(),
            expected,
            found: est_px.len(),
        });
    }
    let (mut n, mut ne, mut b1, mut b2) = (0usize, 0usize, 0usize, 0usize);
    let mut err_sum = 0.0f64;
    for ((&d, &g), &m) in est_px.iter().zip(&pair.gt_px).zip(&pair.mask) {
        if !m {
            continue;
        }
        n += 1;
        if !is_estimate(d) {
            continue;
        }
        ne += 1;
        let err = (d - g).abs();
        b1 += usize::from(err > 1.0);
        b2 += usize::from(err > 2.0);
        err_sum += f64::from(err);
    }
    if n == 0 {
        return Err(EvalError::EmptyRegion {
            pair: pair.name.clone(),
        });
    }
    let pct = |k: usize, of: usize| {
        if of == 0 {
            f64::NAN
        } else {
            100.0 * k as f64 / of as f64
        }
    };
    Ok(Metrics {
        bad1_pct: pct(b1, ne),
        bad2_pct: pct(b2, ne),
        invalid_pct: 100.0 * (1.0 - ne as f64 / n as f64),
        bad2_inv_bad_pct: pct(b2 + (n - ne), n),
        mae_px: if ne == 0 {
            f64::NAN
        } else {
            err_sum / ne as f64
        },
        eval_px: n,
        est_px: ne,
    })
}

/// Median of `values` (mean of the two middle ones for an even count); `None` when empty or
/// when a value is `NaN`.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[mid]
    } else {
        (v[mid - 1] + v[mid]) / 2.0
    })
}

/// Opening marker of the section `stereo-eval --write-benchmarks` owns.
pub const SECTION_BEGIN: &str = "<!-- stereo-eval:begin -->";
/// Closing marker of that section.
pub const SECTION_END: &str = "<!-- stereo-eval:end -->";

/// The marked section of a Markdown document could not be replaced.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SectionError {
    /// Only one of the two markers is present, or they come in the wrong order or twice.
    #[error("{begin} begin marker(s) and {end} end marker(s), or end before begin: fix the markers by hand")]
    Markers {
        /// count of [`SECTION_BEGIN`]
        begin: usize,
        /// count of [`SECTION_END`]
        end: usize,
    },
}

/// Opening marker of the section `stereo-sweep --write-benchmarks` owns.
pub const SWEEP_SECTION_BEGIN: &str = "<!-- stereo-sweep:begin -->";
/// Closing marker of that section.
pub const SWEEP_SECTION_END: &str = "<!-- stereo-sweep:end -->";

/// Replaces what lies between [`SECTION_BEGIN`] and [`SECTION_END`] in `doc` by `body`; appends
/// the markers with `body` at the end when neither is present.
pub fn replace_marked_section(doc: &str, body: &str) -> Result<String, SectionError> {
    replace_section_between(doc, SECTION_BEGIN, SECTION_END, body)
}

/// Replaces what lies between the markers `begin_marker` and `end_marker` in `doc` by `body`;
/// appends the markers with `body` at the end when neither is present. Each marker must
/// occur at most once, the begin marker first.
pub fn replace_section_between(
    doc: &str,
    begin_marker: &str,
    end_marker: &str,
    body: &str,
) -> Result<String, SectionError> {
    let begin = doc.matches(begin_marker).count();
    let end = doc.matches(end_marker).count();
    let body = body.trim_matches('\n');
    match (begin, end, doc.find(begin_marker), doc.find(end_marker)) {
        (0, 0, _, _) => {
            let mut out = doc.trim_end_matches('\n').to_string();
            if !out.is_empty() {
                out.push_str("\n\n");
            }
            out.push_str(&format!("{begin_marker}\n{body}\n{end_marker}\n"));
            Ok(out)
        }
        (1, 1, Some(b), Some(e)) if b < e => {
            let head = &doc[..b + begin_marker.len()];
            let tail = &doc[e..];
            Ok(format!("{head}\n{body}\n{tail}"))
        }
        _ => Err(SectionError::Markers { begin, end }),
    }
}

/// The UTC calendar date `YYYY-MM-DD` of `unix_s` seconds since 1970-01-01.
pub fn utc_date(unix_s: u64) -> String {
    // Howard Hinnant's civil_from_days.
    let z = (unix_s / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(w: usize, h: usize, gt: Vec<f32>, mask: Vec<bool>) -> StereoPair {
        StereoPair {
            name: "tiny".into(),
            width: w,
            height: h,
            left_rgb: vec![0; w * h * 3],
            right_rgb: vec![0; w * h * 3],
            gt_px: gt,
            mask,
            ndisp: 16,
            region: "test".into(),
        }
    }

    #[test]
    fn pfm_round_trip_with_the_capture_writer() {
        let (w, h) = (5, 3);
        let values: Vec<f32> = (0..w * h)
            .map(|i| {
                if i == 7 {
                    f32::INFINITY
                } else {
                    i as f32 * 0.25 - 1.0
                }
            })
            .collect();
        let bytes = capture::pfm::encode_pfm(&values, w, h).unwrap();
        let (rw, rh, back) = parse_pfm(&bytes, Path::new("mem.pfm")).unwrap();
        assert_eq!((rw, rh), (w, h));
        assert_eq!(
            back.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            values.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.pfm");
        capture::pfm::write_pfm(&path, &values, w, h).unwrap();
        let (_, _, from_file) = read_pfm(&path).unwrap();
        assert_eq!(from_file.len(), values.len());
        assert!(from_file[7].is_infinite());
        assert_eq!(from_file[8], values[8]);
    }

    #[test]
    fn pfm_big_endian_and_bottom_up() {
        // 2x2, big-endian (positive scale); stored bottom row first.
        let mut bytes = b"Pf\n2 2\n1.0\n".to_vec();
        for v in [3.0f32, 4.0, 1.0, 2.0] {
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        let (w, h, v) = parse_pfm(&bytes, Path::new("be.pfm")).unwrap();
        assert_eq!((w, h), (2, 2));
        assert_eq!(v, vec![1.0, 2.0, 3.0, 4.0]);
        // Same map little-endian, header on one line with spaces.
        let mut le = b"Pf 2 2 -1\n".to_vec();
        for v in [3.0f32, 4.0, 1.0, 2.0] {
            le.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(parse_pfm(&le, Path::new("le.pfm")).unwrap().2, v);
    }

    #[test]
    fn pfm_header_errors_name_the_file_and_the_token() {
        let p = Path::new("bad.pfm");
        let err = |b: &[u8]| parse_pfm(b, p).unwrap_err().to_string();
        let e = err(b"P5\n2 2\n-1\n");
        assert!(e.contains("bad.pfm") && e.contains("\"P5\""), "{e}");
        assert!(err(b"PF\n2 2\n-1\n").contains("three-channel"));
        assert!(err(b"Pf\nx 2\n-1\n").contains("width \"x\""));
        assert!(err(b"Pf\n2 0\n-1\n").contains("height \"0\""));
        assert!(err(b"Pf\n2 2\n0\n").contains("scale \"0\""));
        assert!(err(b"Pf\n2 2\nabc\n").contains("scale \"abc\""));
        assert!(err(b"Pf\n2").contains("missing height"));
        assert!(err(b"").contains("missing magic"));
        let e = parse_pfm(b"Pf\n2 2\n-1\n\0\0\0\0", p).unwrap_err();
        assert!(
            matches!(
                e,
                EvalError::PfmLength {
                    expected: 16,
                    found: 4,
                    ..
                }
            ),
            "{e}"
        );
        let huge = format!("Pf\n{} {}\n-1\n ", usize::MAX, 2);
        assert!(err(huge.as_bytes()).contains("overflows"));
    }

    #[test]
    fn metrics_on_a_hand_made_case() {
        // 4x2; mask drops pixel 7; gt unknown at pixel 6 (also outside the region).
        let gt = vec![10.0, 10.0, 10.0, 10.0, 10.0, 10.0, f32::INFINITY, 10.0];
        let mut mask: Vec<bool> = gt.iter().map(|g| g.is_finite()).collect();
        mask[7] = false;
        let p = pair(4, 2, gt, mask);
        // px0 exact, px1 err 1.0 (not bad1: strictly greater), px2 err 1.5 (bad1),
        // px3 err 3 (bad1, bad2), px4 +inf (invalid), px5 NaN (invalid), px6/px7 outside.
        let est = vec![10.0, 11.0, 8.5, 13.0, f32::INFINITY, f32::NAN, 0.0, 99.0];
        let m = metrics(&est, &p).unwrap();
        assert_eq!(m.eval_px, 6);
        assert_eq!(m.est_px, 4);
        assert!((m.bad1_pct - 50.0).abs() < 1e-12, "{m:?}");
        assert!((m.bad2_pct - 25.0).abs() < 1e-12);
        assert!((m.invalid_pct - 100.0 * 2.0 / 6.0).abs() < 1e-12);
        assert!((m.bad2_inv_bad_pct - 50.0).abs() < 1e-12);
        assert!((m.mae_px - (0.0 + 1.0 + 1.5 + 3.0) / 4.0).abs() < 1e-12);
    }

    #[test]
    fn negative_estimates_are_missing_and_zero_is_an_estimate() {
        let p = pair(3, 1, vec![0.5, 2.0, 2.0], vec![true; 3]);
        // OpenCV's invalid -16/16 = -1; -0.0 and 0.0 are estimates.
        let m = metrics(&[-1.0, 0.0, -0.0], &p).unwrap();
        assert_eq!(m.est_px, 2);
        assert_eq!(m.bad1_pct, 100.0);
        assert_eq!(m.bad2_pct, 0.0); // |0 - 2| = 2 is not > 2
        assert!((m.invalid_pct - 100.0 / 3.0).abs() < 1e-12);
        assert!(!is_estimate(f32::NEG_INFINITY));
    }

    #[test]
    fn metrics_edge_cases() {
        let p = pair(2, 1, vec![1.0, 1.0], vec![true, true]);
        let m = metrics(&[f32::INFINITY, f32::NAN], &p).unwrap();
        assert_eq!(m.invalid_pct, 100.0);
        assert_eq!(m.bad2_inv_bad_pct, 100.0);
        assert!(m.bad1_pct.is_nan() && m.bad2_pct.is_nan() && m.mae_px.is_nan());
        assert!(matches!(
            metrics(&[1.0], &p),
            Err(EvalError::EstimateLength {
                expected: 2,
                found: 1,
                ..
            })
        ));
        let empty = pair(2, 1, vec![1.0, 1.0], vec![false, false]);
        assert!(matches!(
            metrics(&[1.0, 1.0], &empty),
            Err(EvalError::EmptyRegion { .. })
        ));
    }

    fn entry_json(extra: &str) -> String {
        format!(
            r#"{{"pairs": [{{"name": "a", "dataset": "d", "year": "2001", "cite": "X",
            "left": "l.png", "right": "r.png", "gt": "g.png", "gt_format": "png8",
            "gt_scale": 4, "gt_invalid": 0, "masks": {{"nonocc": "n.png"}},
            "eval_mask": "nonocc", "width": 3, "height": 2, "official_disp_range": [0, 15],
            "ndisp": 16, "gt_min": 0.25, "gt_max": 2.0, "gt_valid_frac": 0.5{extra}}}]}}"#
        )
    }

    #[test]
    fn manifest_parses_and_reports_every_problem() {
        let m: Manifest = serde_json::from_str(&entry_json("")).unwrap();
        assert!(m.problems().is_empty(), "{:?}", m.problems());
        assert_eq!(m.pairs[0].gt_invalid, GtInvalid::Value(0));
        assert!(serde_json::from_str::<Manifest>(&entry_json(r#", "typo": 1"#)).is_err());

        let mut bad = m.clone();
        bad.pairs[0].gt_format = GtFormat::Pfm;
        bad.pairs[0].eval_mask = Some("all".into());
        bad.pairs[0].ndisp = 2;
        bad.pairs[0].left = "../outside.png".into();
        let problems = bad.problems();
        assert_eq!(problems.len(), 4, "{problems:?}");
        assert!(problems.iter().any(|p| p.contains("\"all\"")));

        let pfm: GtInvalid = serde_json::from_str("\"inf\"").unwrap();
        assert_eq!(pfm, GtInvalid::Named(InfMarker::Inf));
        assert!(serde_json::from_str::<GtInvalid>("\"nan\"").is_err());
        let e = m.pair("b", Path::new("m.json")).unwrap_err().to_string();
        assert!(e.contains("\"b\"") && e.contains("a"), "{e}");
    }

    #[test]
    fn load_pair_decodes_png8_gt_and_mask() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let (w, h) = (3u32, 2u32);
        let rgb = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        rgb.save(root.join("l.png")).unwrap();
        rgb.save(root.join("r.png")).unwrap();
        // raw 0 = unknown, scale 4.
        image::GrayImage::from_raw(w, h, vec![0, 4, 8, 1, 2, 3])
            .unwrap()
            .save(root.join("g.png"))
            .unwrap();
        image::GrayImage::from_raw(w, h, vec![255, 255, 0, 255, 128, 255])
            .unwrap()
            .save(root.join("n.png"))
            .unwrap();
        let m: Manifest = serde_json::from_str(&entry_json("")).unwrap();
        let p = load_pair(root, &m.pairs[0]).unwrap();
        assert_eq!(p.left_rgb[3..6], [1, 0, 7]);
        assert!(p.gt_px[0].is_infinite());
        assert_eq!(p.gt_px[1..], [1.0, 2.0, 0.25, 0.5, 0.75]);
        assert_eq!(p.mask, vec![false, true, false, true, false, true]);
        assert_eq!(p.eval_px(), 3);

        // A non-grey RGB GT is refused, naming the pixel.
        image::RgbImage::from_fn(w, h, |x, _| image::Rgb([x as u8, 0, 0]))
            .save(root.join("g.png"))
            .unwrap();
        let e = load_pair(root, &m.pairs[0]).unwrap_err().to_string();
        assert!(e.contains("g.png") && e.contains("x=1 y=0"), "{e}");

        // Wrong size.
        image::GrayImage::new(4, 2)
            .save(root.join("g.png"))
            .unwrap();
        let e = load_pair(root, &m.pairs[0]).unwrap_err();
        assert!(
            matches!(
                e,
                EvalError::Size {
                    found_w: 4,
                    expected_w: 3,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn marked_section_is_replaced_or_appended() {
        let doc = "# B\n\ntext\n";
        let once = replace_marked_section(doc, "table 1").unwrap();
        assert_eq!(
            once,
            format!("# B\n\ntext\n\n{SECTION_BEGIN}\ntable 1\n{SECTION_END}\n")
        );
        let twice = replace_marked_section(&once, "\ntable 2\n").unwrap();
        assert_eq!(
            twice,
            format!("# B\n\ntext\n\n{SECTION_BEGIN}\ntable 2\n{SECTION_END}\n")
        );
        let with_tail = format!("{twice}\n## after\n");
        assert!(replace_marked_section(&with_tail, "t3")
            .unwrap()
            .ends_with(&format!("t3\n{SECTION_END}\n\n## after\n")));
        assert_eq!(
            replace_marked_section(&format!("{SECTION_END}{SECTION_BEGIN}"), "x"),
            Err(SectionError::Markers { begin: 1, end: 1 })
        );
        assert!(replace_marked_section(SECTION_BEGIN, "x").is_err());
        assert_eq!(
            replace_marked_section("", "x").unwrap(),
            format!("{SECTION_BEGIN}\nx\n{SECTION_END}\n")
        );
    }

    #[test]
    fn two_marked_sections_are_replaced_independently() {
        let doc = replace_marked_section("# B\n", "eval 1").unwrap();
        let doc = replace_section_between(&doc, SWEEP_SECTION_BEGIN, SWEEP_SECTION_END, "sweep 1")
            .unwrap();
        let doc = replace_marked_section(&doc, "eval 2").unwrap();
        let doc = replace_section_between(&doc, SWEEP_SECTION_BEGIN, SWEEP_SECTION_END, "sweep 2")
            .unwrap();
        assert_eq!(
            doc,
            format!(
                "# B\n\n{SECTION_BEGIN}\neval 2\n{SECTION_END}\n\n{SWEEP_SECTION_BEGIN}\nsweep 2\n{SWEEP_SECTION_END}\n"
            )
        );
        let twice = format!("{doc}{SWEEP_SECTION_BEGIN}");
        assert_eq!(
            replace_section_between(&twice, SWEEP_SECTION_BEGIN, SWEEP_SECTION_END, "x"),
            Err(SectionError::Markers { begin: 2, end: 1 })
        );
    }

    #[test]
    fn median_and_date() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[1.0, f64::NAN]), None);
        assert_eq!(utc_date(0), "1970-01-01");
        assert_eq!(utc_date(951_782_400), "2000-02-29");
        assert_eq!(utc_date(1_767_225_599), "2025-12-31");
    }
}
