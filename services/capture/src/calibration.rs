//! Stereo calibration files: the intrinsics, lens distortion and rectification of a raw
//! stereo pair (thesis 3.2.2-3.2.3).
//!
//! Two file formats are read, each by a small, strict parser of exactly the YAML subset the
//! format uses (no general YAML crate is involved):
//!
//! * **ROS `camera_info`** (as written by `camera_calibration_parsers`): per camera
//!   `image_width`, `image_height`, `camera_name` (optional, ignored), `camera_matrix`,
//!   `distortion_model` (`plumb_bob`), `distortion_coefficients`, `rectification_matrix`,
//!   `projection_matrix`, each matrix a map `{rows, cols, data: [..]}`. Either one file with
//!   a `left:` and a `right:` section holding those keys ([`load_stereo_calibration`]), or
//!   one file per camera ([`load_ros_pair`]).
//! * **OpenCV `FileStorage` YAML** (`%YAML:1.0`, `---`): `K1 D1 R1 P1 K2 D2 R2 P2` as
//!   `!!opencv-matrix` maps `{rows, cols, dt, data}`, plus `image_width`/`image_height` or
//!   `width`/`height`. `R T E F Q` (what `cv::stereoRectify` users often save alongside) are
//!   accepted and ignored.
//!
//! The YAML subset: `key: value` lines, nested maps by indentation (spaces only), inline
//! lists `[a, b, c]` that may continue over several lines, plain or quoted scalars, `#`
//! comments, an optional `%YAML` directive and `---` document start, and the
//! `!!opencv-matrix` tag. Anything else (block lists, flow maps, anchors, other tags,
//! unknown keys, duplicate keys) is an error naming the file and line.
//!
//! Conventions are OpenCV's and ROS's: `K` maps camera coordinates to raw pixels, `D` is
//! plumb_bob (`k1 k2 p1 p2 k3`), `R` turns the camera frame into the rectified frame and `P`
//! projects rectified points (`P2[0][3] = -fx * baseline`). Every problem of a file is
//! reported at once, each with its file, line and key.

use std::fmt;
use std::path::{Path, PathBuf};

/// The largest image side accepted, pixels.
pub const MAX_SIDE_PX: u32 = 4096;
/// The smallest image side accepted, pixels.
pub const MIN_SIDE_PX: u32 = 8;
/// How far `R R^T` may be from the identity, per element.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-6;
/// Relative tolerance when the two projection matrices must agree.
const CONSISTENCY_TOLERANCE: f64 = 1e-9;

/// One camera of a calibrated stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    /// raw (and rectified) image width, pixels
    pub width_px: u32,
    /// raw (and rectified) image height, pixels
    pub height_px: u32,
    /// camera matrix: camera coordinates to raw pixels
    pub k: [[f64; 3]; 3],
    /// plumb_bob distortion `k1 k2 p1 p2 k3`; 0, 4 or 5 values (missing ones are zero)
    pub d: Vec<f64>,
    /// rectification rotation: camera frame to rectified frame
    pub r: [[f64; 3]; 3],
    /// projection of the rectified frame to rectified pixels
    pub p: [[f64; 4]; 3],
}

impl CameraCalibration {
    /// The five plumb_bob coefficients `[k1, k2, p1, p2, k3]`, missing ones zero.
    pub fn distortion5(&self) -> [f64; 5] {
        let mut out = [0.0; 5];
        for (o, d) in out.iter_mut().zip(&self.d) {
            *o = *d;
        }
        out
    }

    /// This camera as a ROS `camera_info` YAML document (one file per camera).
    pub fn to_ros_yaml(&self, camera_name: &str) -> String {
        let mut s = String::new();
        write_ros_camera(&mut s, "", camera_name, self);
        s
    }
}

/// A calibrated, horizontally rectified stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCalibration {
    /// the left camera (the reference of the disparity map)
    pub left: CameraCalibration,
    /// the right camera, `baseline` to the left camera's +x after rectification
    pub right: CameraCalibration,
}

impl StereoCalibration {
    /// The rectified geometry for the frame headers: `(fx, fy, cx, cy, baseline_m)`,
    /// pixels and metres, from `P1` and `P2` (baseline = `-P2[0][3] / P2[0][0]`).
    pub fn rectified_geometry(&self) -> (f64, f64, f64, f64, f64) {
        let p1 = &self.left.p;
        let p2 = &self.right.p;
        (p1[0][0], p1[1][1], p1[0][2], p1[1][2], -p2[0][3] / p2[0][0])
    }

    /// Checks every rule of a usable calibration and lists every problem at once: sizes in
    /// [`MIN_SIDE_PX`]..=[`MAX_SIDE_PX`] and equal, finite values, positive focal lengths,
    /// 0, 4 or 5 distortion coefficients, orthonormal `R`, `P` of a horizontal
    /// zero-disparity rectification (`P1` and `P2` with the same fx, fy, cx, cy; only
    /// `P2[0][3]` non-zero in the last column) and a positive baseline.
    pub fn validate(&self) -> Result<(), Vec<Problem>> {
        let origin = StereoOrigin::memory();
        let mut problems = Vec::new();
        validate_stereo(self, &origin, &mut problems);
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems)
        }
    }

    /// Both cameras as one ROS YAML file with a `left:` and a `right:` section.
    pub fn to_ros_yaml(&self) -> String {
        let mut s = String::from("# Stereo calibration: one ROS camera_info section per camera.\n");
        for (name, cam) in [("left", &self.left), ("right", &self.right)] {
            s.push_str(name);
            s.push_str(":\n");
            write_ros_camera(&mut s, "  ", name, cam);
        }
        s
    }

    /// Both cameras as an OpenCV `FileStorage` YAML file (`K1 D1 R1 P1 K2 D2 R2 P2`).
    pub fn to_opencv_yaml(&self) -> String {
        let mut s = String::from("%YAML:1.0\n---\n");
        s.push_str(&format!("image_width: {}\n", self.left.width_px));
        s.push_str(&format!("image_height: {}\n", self.left.height_px));
        for (i, cam) in [(1, &self.left), (2, &self.right)] {
            let k: Vec<f64> = cam.k.iter().flatten().copied().collect();
            let r: Vec<f64> = cam.r.iter().flatten().copied().collect();
            let p: Vec<f64> = cam.p.iter().flatten().copied().collect();
            write_opencv_matrix(&mut s, &format!("K{i}"), 3, 3, &k);
            write_opencv_matrix(&mut s, &format!("D{i}"), 1, cam.d.len(), &cam.d);
            write_opencv_matrix(&mut s, &format!("R{i}"), 3, 3, &r);
            write_opencv_matrix(&mut s, &format!("P{i}"), 3, 4, &p);
        }
        s
    }
}

/// What is wrong with one value of a calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProblemKind {
    /// a required key is absent
    MissingKey,
    /// a key the format does not have
    UnknownKey,
    /// a value of the wrong type (not a number, not a list, not a map)
    BadValue,
    /// a matrix with the wrong rows, cols or number of data
    Shape,
    /// a NaN or infinite number
    NotFinite,
    /// a focal length that is not positive
    FocalLength,
    /// an image side outside the accepted range, or different between the cameras
    ImageSize,
    /// a rectification matrix that is not a rotation
    NotOrthonormal,
    /// projection matrices that do not describe one horizontal rectified pair
    Inconsistent,
    /// a baseline that is not positive
    Baseline,
    /// a distortion model other than plumb_bob, or a wrong number of coefficients
    Distortion,
}

/// One problem of a calibration, with where it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// the file, when the calibration came from one
    pub path: Option<PathBuf>,
    /// the 1-based line of the key, when known
    pub line: Option<usize>,
    /// the key, dotted from the top of the file (`left.camera_matrix.data`, `P2`)
    pub key: String,
    /// what kind of problem
    pub kind: ProblemKind,
    /// the explanation, with the offending value
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(path) = &self.path {
            write!(f, "{}:", path.display())?;
            if let Some(line) = self.line {
                write!(f, "{line}:")?;
            }
            write!(f, " ")?;
        }
        write!(f, "{}: {}", self.key, self.message)
    }
}

/// Errors of loading a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file cannot be read.
    #[error("cannot read calibration file {}: {source}", .path.display())]
    Io {
        /// the file
        path: PathBuf,
        /// the cause
        source: std::io::Error,
    },
    /// A line is not in the YAML subset the formats use.
    #[error("{}:{line}: {message}", .path.display())]
    Syntax {
        /// the file
        path: PathBuf,
        /// 1-based line
        line: usize,
        /// what is wrong, quoting the text
        message: String,
    },
    /// The file is YAML but neither of the accepted calibration formats.
    #[error("{}: not a stereo calibration: {reason} (top-level keys: {keys:?})", .path.display())]
    UnknownFormat {
        /// the file
        path: PathBuf,
        /// why it was not recognised
        reason: &'static str,
        /// the top-level keys found
        keys: Vec<String>,
    },
    /// Keys are missing or values are wrong; every problem is listed.
    #[error("invalid stereo calibration:\n{}", .problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid {
        /// one entry per problem, each naming its file, line and key
        problems: Vec<Problem>,
    },
}

/// Loads a stereo calibration from one file: a ROS YAML with `left:` and `right:`
/// sections, or an OpenCV `FileStorage` YAML (recognised by its `K1`..`P2` keys).
pub fn load_stereo_calibration(path: &Path) -> Result<StereoCalibration, CalibrationError> {
    let doc = read_doc(path)?;
    let keys: Vec<String> = doc.root.entries.iter().map(|e| e.key.clone()).collect();
    let has = |k: &str| doc.root.get(k).is_some();
    let mut problems = Vec::new();
    let mut reader = Reader {
        path,
        problems: &mut problems,
    };
    let parsed = if has("left") || has("right") {
        reader.unknown_keys(&doc.root, "", &["left", "right"]);
        let left = reader.section(&doc.root, "left", None);
        let right = reader.section(&doc.root, "right", None);
        match (left, right) {
            (Some((lmap, lline)), Some((rmap, rline))) => {
                let l = reader.ros_camera(lmap, "left.", Some(lline));
                let r = reader.ros_camera(rmap, "right.", Some(rline));
                l.zip(r)
            }
            _ => None,
        }
    } else if OPENCV_KEYS.iter().any(|k| has(k)) {
        reader.opencv(&doc.root)
    } else if has("camera_matrix") || has("projection_matrix") {
        return Err(CalibrationError::UnknownFormat {
            path: path.to_path_buf(),
            reason: "a single-camera ROS camera_info file; load it with load_ros_pair together \
                     with the other camera's file",
            keys,
        });
    } else {
        return Err(CalibrationError::UnknownFormat {
            path: path.to_path_buf(),
            reason: "expected `left:` and `right:` ROS camera_info sections or OpenCV keys \
                     K1 D1 R1 P1 K2 D2 R2 P2",
            keys,
        });
    };
    finish(parsed, problems)
}

/// Loads a stereo calibration from two ROS `camera_info` YAML files, one per camera.
pub fn load_ros_pair(
    left_path: &Path,
    right_path: &Path,
) -> Result<StereoCalibration, CalibrationError> {
    let left_doc = read_doc(left_path)?;
    let right_doc = read_doc(right_path)?;
    let mut problems = Vec::new();
    let l = Reader {
        path: left_path,
        problems: &mut problems,
    }
    .ros_camera(&left_doc.root, "", None);
    let r = Reader {
        path: right_path,
        problems: &mut problems,
    }
    .ros_camera(&right_doc.root, "", None);
    finish(l.zip(r), problems)
}

fn finish(
    parsed: Option<(
        (CameraCalibration, CameraOrigin),
        (CameraCalibration, CameraOrigin),
    )>,
    mut problems: Vec<Problem>,
) -> Result<StereoCalibration, CalibrationError> {
    if let Some(((left, lo), (right, ro))) = parsed {
        let cal = StereoCalibration { left, right };
        if problems.is_empty() {
            validate_stereo(
                &cal,
                &StereoOrigin {
                    left: lo,
                    right: ro,
                },
                &mut problems,
            );
        }
        if problems.is_empty() {
            return Ok(cal);
        }
    }
    Err(CalibrationError::Invalid { problems })
}

// ---------------------------------------------------------------------------------------
// Where each value came from, for the messages.

/// The key and line of one field.
#[derive(Debug, Clone, Default)]
struct Loc {
    key: String,
    line: Option<usize>,
}

#[derive(Debug, Clone, Default)]
struct CameraOrigin {
    path: Option<PathBuf>,
    width: Loc,
    height: Loc,
    k: Loc,
    d: Loc,
    r: Loc,
    p: Loc,
}

impl CameraOrigin {
    fn memory(prefix: &str) -> Self {
        let loc = |k: &str| Loc {
            key: format!("{prefix}.{k}"),
            line: None,
        };
        Self {
            path: None,
            width: loc("width_px"),
            height: loc("height_px"),
            k: loc("k"),
            d: loc("d"),
            r: loc("r"),
            p: loc("p"),
        }
    }

    fn problem(&self, loc: &Loc, kind: ProblemKind, message: String) -> Problem {
        Problem {
            path: self.path.clone(),
            line: loc.line,
            key: loc.key.clone(),
            kind,
            message,
        }
    }
}

#[derive(Debug, Clone)]
struct StereoOrigin {
    left: CameraOrigin,
    right: CameraOrigin,
}

impl StereoOrigin {
    fn memory() -> Self {
        Self {
            left: CameraOrigin::memory("left"),
            right: CameraOrigin::memory("right"),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Validation.

fn validate_camera(cam: &CameraCalibration, o: &CameraOrigin, out: &mut Vec<Problem>) {
    for (loc, v) in [(&o.width, cam.width_px), (&o.height, cam.height_px)] {
        if !(MIN_SIDE_PX..=MAX_SIDE_PX).contains(&v) {
            out.push(o.problem(
                loc,
                ProblemKind::ImageSize,
                format!("{v} px must be in {MIN_SIDE_PX}..={MAX_SIDE_PX}"),
            ));
        }
    }
    let mut finite = |loc: &Loc, values: &mut dyn Iterator<Item = f64>| {
        let bad: Vec<f64> = values.filter(|v| !v.is_finite()).collect();
        if !bad.is_empty() {
            out.push(o.problem(
                loc,
                ProblemKind::NotFinite,
                format!("non-finite values {bad:?}"),
            ));
            false
        } else {
            true
        }
    };
    let k_ok = finite(&o.k, &mut cam.k.iter().flatten().copied());
    let d_ok = finite(&o.d, &mut cam.d.iter().copied());
    let r_ok = finite(&o.r, &mut cam.r.iter().flatten().copied());
    let p_ok = finite(&o.p, &mut cam.p.iter().flatten().copied());
    if k_ok {
        let k = &cam.k;
        for (name, v) in [("fx = K[0][0]", k[0][0]), ("fy = K[1][1]", k[1][1])] {
            if v <= 0.0 {
                out.push(o.problem(
                    &o.k,
                    ProblemKind::FocalLength,
                    format!("{name} is {v}, must be > 0"),
                ));
            }
        }
        if k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            out.push(o.problem(
                &o.k,
                ProblemKind::BadValue,
                format!(
                    "must be upper triangular with last row [0, 0, 1], is {:?}",
                    cam.k
                ),
            ));
        }
    }
    if d_ok && !matches!(cam.d.len(), 0 | 4 | 5) {
        out.push(o.problem(
            &o.d,
            ProblemKind::Distortion,
            format!(
                "{} coefficients; plumb_bob has 5 (k1 k2 p1 p2 k3; 0 or 4 also accepted)",
                cam.d.len()
            ),
        ));
    }
    if r_ok {
        let r = nalgebra::Matrix3::from_fn(|i, j| cam.r[i][j]);
        let err = (r * r.transpose() - nalgebra::Matrix3::identity())
            .abs()
            .max();
        let det = r.determinant();
        if err > ORTHONORMAL_TOLERANCE || det <= 0.0 {
            out.push(o.problem(
                &o.r,
                ProblemKind::NotOrthonormal,
                format!(
                    "not a rotation: max |R R^T - I| = {err:.3e} (tolerance \
                     {ORTHONORMAL_TOLERANCE:e}), det = {det}"
                ),
            ));
        }
    }
    if p_ok {
        let p = &cam.p;
        for (name, v) in [("fx = P[0][0]", p[0][0]), ("fy = P[1][1]", p[1][1])] {
            if v <= 0.0 {
                out.push(o.problem(
                    &o.p,
                    ProblemKind::FocalLength,
                    format!("{name} is {v}, must be > 0"),
                ));
            }
        }
        if p[0][1] != 0.0 || p[1][0] != 0.0 || p[2] != [0.0, 0.0, 1.0, 0.0] {
            out.push(o.problem(
                &o.p,
                ProblemKind::Inconsistent,
                format!(
                    "must be [[fx, 0, cx, Tx], [0, fy, cy, 0], [0, 0, 1, 0]], is {:?}",
                    cam.p
                ),
            ));
        }
    }
}

fn validate_stereo(cal: &StereoCalibration, o: &StereoOrigin, out: &mut Vec<Problem>) {
    let before = out.len();
    validate_camera(&cal.left, &o.left, out);
    validate_camera(&cal.right, &o.right, out);
    let (l, r) = (&cal.left, &cal.right);
    if (l.width_px, l.height_px) != (r.width_px, r.height_px) {
        out.push(o.right.problem(
            &o.right.width,
            ProblemKind::ImageSize,
            format!(
                "right image is {}x{}, left is {}x{}: both must be the same",
                r.width_px, r.height_px, l.width_px, l.height_px
            ),
        ));
    }
    if out.len() > before {
        // the pair checks below need sound single-camera values
        return;
    }
    let close = |a: f64, b: f64| (a - b).abs() <= CONSISTENCY_TOLERANCE * a.abs().max(b.abs());
    for (name, i, j) in [
        ("fx [0][0]", 0, 0),
        ("fy [1][1]", 1, 1),
        ("cx [0][2]", 0, 2),
        ("cy [1][2]", 1, 2),
    ] {
        if !close(l.p[i][j], r.p[i][j]) {
            out.push(o.right.problem(
                &o.right.p,
                ProblemKind::Inconsistent,
                format!(
                    "{name} is {} in the right projection but {} in the left ({}): a \
                     zero-disparity horizontal rectification has the same value",
                    r.p[i][j], l.p[i][j], o.left.p.key
                ),
            ));
        }
    }
    if l.p[0][3] != 0.0 || l.p[1][3] != 0.0 {
        out.push(o.left.problem(
            &o.left.p,
            ProblemKind::Inconsistent,
            format!(
                "the left projection's last column is [{}, {}, 0], must be [0, 0, 0]",
                l.p[0][3], l.p[1][3]
            ),
        ));
    }
    if r.p[1][3] != 0.0 {
        out.push(o.right.problem(
            &o.right.p,
            ProblemKind::Inconsistent,
            format!(
                "P[1][3] is {}: vertical stereo is not supported, must be 0",
                r.p[1][3]
            ),
        ));
    }
    let baseline = -r.p[0][3] / r.p[0][0];
    if baseline.is_nan() || baseline <= 0.0 {
        out.push(o.right.problem(
            &o.right.p,
            ProblemKind::Baseline,
            format!(
                "baseline -P[0][3] / P[0][0] = {baseline} m must be > 0 (the right camera to \
                 the left camera's +x; were left and right swapped?)"
            ),
        ));
    }
}

// ---------------------------------------------------------------------------------------
// Reading the formats from the parsed tree.

const OPENCV_KEYS: [&str; 8] = ["K1", "D1", "R1", "P1", "K2", "D2", "R2", "P2"];
const OPENCV_IGNORED: [&str; 5] = ["R", "T", "E", "F", "Q"];
const ROS_KEYS: [&str; 8] = [
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
];

struct Reader<'a> {
    path: &'a Path,
    problems: &'a mut Vec<Problem>,
}

impl Reader<'_> {
    fn push(&mut self, line: Option<usize>, key: String, kind: ProblemKind, message: String) {
        self.problems.push(Problem {
            path: Some(self.path.to_path_buf()),
            line,
            key,
            kind,
            message,
        });
    }

    /// Flags every key of `map` not in `allowed`.
    fn unknown_keys(&mut self, map: &Map, prefix: &str, allowed: &[&str]) {
        for e in &map.entries {
            if !allowed.contains(&e.key.as_str()) {
                self.push(
                    Some(e.line),
                    format!("{prefix}{}", e.key),
                    ProblemKind::UnknownKey,
                    format!("unknown key; expected one of {allowed:?}"),
                );
            }
        }
    }

    /// The entry `key` of `map`, or a missing-key problem at `parent_line`.
    fn entry<'m>(
        &mut self,
        map: &'m Map,
        prefix: &str,
        key: &str,
        parent_line: Option<usize>,
    ) -> Option<&'m Entry> {
        let e = map.get(key);
        if e.is_none() {
            self.push(
                parent_line,
                format!("{prefix}{key}"),
                ProblemKind::MissingKey,
                "required key is missing".to_string(),
            );
        }
        e
    }

    fn section<'m>(
        &mut self,
        map: &'m Map,
        key: &str,
        parent_line: Option<usize>,
    ) -> Option<(&'m Map, usize)> {
        let e = self.entry(map, "", key, parent_line)?;
        match &e.value {
            Value::Map { map, tag: None } => Some((map, e.line)),
            other => {
                self.push(
                    Some(e.line),
                    key.to_string(),
                    ProblemKind::BadValue,
                    format!("must be a map of camera_info keys, is {}", other.describe()),
                );
                None
            }
        }
    }

    fn scalar<'m>(&mut self, e: &'m Entry, key: &str) -> Option<&'m str> {
        match &e.value {
            Value::Scalar(s) => Some(s),
            other => {
                self.push(
                    Some(e.line),
                    key.to_string(),
                    ProblemKind::BadValue,
                    format!("must be a single value, is {}", other.describe()),
                );
                None
            }
        }
    }

    fn uint(&mut self, e: &Entry, key: &str) -> Option<u32> {
        let s = self.scalar(e, key)?;
        match s.parse::<u32>() {
            Ok(v) => Some(v),
            Err(_) => {
                self.push(
                    Some(e.line),
                    key.to_string(),
                    ProblemKind::BadValue,
                    format!("'{s}' is not a non-negative integer"),
                );
                None
            }
        }
    }

    fn uint_key(
        &mut self,
        map: &Map,
        prefix: &str,
        key: &str,
        parent_line: Option<usize>,
    ) -> Option<(u32, Loc)> {
        let e = self.entry(map, prefix, key, parent_line)?;
        let full = format!("{prefix}{key}");
        let v = self.uint(e, &full)?;
        Some((
            v,
            Loc {
                key: full,
                line: Some(e.line),
            },
        ))
    }

    /// A matrix map (`rows`, `cols`, `data`, and with `opencv` also `dt`) of `key`.
    /// `shapes` lists the accepted (rows, cols); `None` for cols accepts any count of a
    /// one-row or one-column matrix (distortion vectors).
    fn matrix(
        &mut self,
        map: &Map,
        prefix: &str,
        key: &str,
        parent_line: Option<usize>,
        opencv: bool,
        shapes: &[(usize, Option<usize>)],
    ) -> Option<(Vec<f64>, Loc)> {
        let full = format!("{prefix}{key}");
        let e = self.entry(map, prefix, key, parent_line)?;
        let loc = Loc {
            key: full.clone(),
            line: Some(e.line),
        };
        let m = match (&e.value, opencv) {
            (Value::Map { map, tag: None }, false) => map,
            (Value::Map { map, tag: Some(t) }, true) if t == "opencv-matrix" => map,
            (other, _) => {
                let want = if opencv {
                    "a `!!opencv-matrix` map with rows, cols, dt, data"
                } else {
                    "a map with rows, cols, data"
                };
                self.push(
                    Some(e.line),
                    full,
                    ProblemKind::BadValue,
                    format!("must be {want}, is {}", other.describe()),
                );
                return None;
            }
        };
        let mp = format!("{full}.");
        let allowed: &[&str] = if opencv {
            &["rows", "cols", "dt", "data"]
        } else {
            &["rows", "cols", "data"]
        };
        self.unknown_keys(m, &mp, allowed);
        let before = self.problems.len();
        let rows = self.uint_key(m, &mp, "rows", Some(e.line));
        let cols = self.uint_key(m, &mp, "cols", Some(e.line));
        if opencv {
            if let Some(dt) = self.entry(m, &mp, "dt", Some(e.line)) {
                let dkey = format!("{mp}dt");
                if let Some(s) = self.scalar(dt, &dkey) {
                    if s != "d" && s != "f" {
                        self.push(
                            Some(dt.line),
                            dkey,
                            ProblemKind::BadValue,
                            format!("'{s}' must be d (double) or f (float)"),
                        );
                    }
                }
            }
        }
        let data = self.entry(m, &mp, "data", Some(e.line));
        let dkey = format!("{mp}data");
        let values = data.and_then(|d| match &d.value {
            Value::List(items) => {
                let mut out = Vec::with_capacity(items.len());
                let mut ok = true;
                for (i, s) in items.iter().enumerate() {
                    match parse_f64(s) {
                        Some(v) => out.push(v),
                        None => {
                            ok = false;
                            self.push(
                                Some(d.line),
                                format!("{dkey}[{i}]"),
                                ProblemKind::BadValue,
                                format!("'{s}' is not a number"),
                            );
                        }
                    }
                }
                ok.then_some((out, d.line))
            }
            other => {
                self.push(
                    Some(d.line),
                    dkey.clone(),
                    ProblemKind::BadValue,
                    format!(
                        "must be an inline list [a, b, ...], is {}",
                        other.describe()
                    ),
                );
                None
            }
        });
        if self.problems.len() > before {
            return None;
        }
        let ((rows, _), (cols, _), (values, data_line)) = (rows?, cols?, values?);
        let (rows, cols) = (rows as usize, cols as usize);
        let shape_ok = shapes.iter().any(|&(r, c)| match c {
            Some(c) => rows == r && cols == c,
            None => (rows == 1 || cols == 1) && rows * cols <= r,
        });
        if !shape_ok {
            self.push(
                Some(e.line),
                full,
                ProblemKind::Shape,
                format!("is {rows}x{cols}, expected {}", describe_shapes(shapes)),
            );
            return None;
        }
        if values.len() != rows * cols {
            self.push(
                Some(data_line),
                dkey,
                ProblemKind::Shape,
                format!(
                    "has {} values, a {rows}x{cols} matrix needs {}",
                    values.len(),
                    rows * cols
                ),
            );
            return None;
        }
        Some((values, loc))
    }

    /// One camera from a map of ROS camera_info keys.
    fn ros_camera(
        &mut self,
        map: &Map,
        prefix: &str,
        parent_line: Option<usize>,
    ) -> Option<(CameraCalibration, CameraOrigin)> {
        self.unknown_keys(map, prefix, &ROS_KEYS);
        let before = self.problems.len();
        let width = self.uint_key(map, prefix, "image_width", parent_line);
        let height = self.uint_key(map, prefix, "image_height", parent_line);
        if let Some(e) = map.get("camera_name") {
            self.scalar(e, &format!("{prefix}camera_name"));
        }
        let k = self.matrix(
            map,
            prefix,
            "camera_matrix",
            parent_line,
            false,
            &[(3, Some(3))],
        );
        let model = self.entry(map, prefix, "distortion_model", parent_line);
        if let Some(e) = model {
            let key = format!("{prefix}distortion_model");
            if let Some(s) = self.scalar(e, &key) {
                if s != "plumb_bob" {
                    self.push(
                        Some(e.line),
                        key,
                        ProblemKind::Distortion,
                        format!("'{s}' is not supported; only plumb_bob (k1 k2 p1 p2 k3)"),
                    );
                }
            }
        }
        let d = self.matrix(
            map,
            prefix,
            "distortion_coefficients",
            parent_line,
            false,
            &[(5, None)],
        );
        let r = self.matrix(
            map,
            prefix,
            "rectification_matrix",
            parent_line,
            false,
            &[(3, Some(3))],
        );
        let p = self.matrix(
            map,
            prefix,
            "projection_matrix",
            parent_line,
            false,
            &[(3, Some(4))],
        );
        if self.problems.len() > before {
            return None;
        }
        let ((w, wl), (h, hl), (k, kl), (d, dl), (r, rl), (p, pl)) =
            (width?, height?, k?, d?, r?, p?);
        Some(build_camera(
            self.path,
            (w, wl),
            (h, hl),
            (k, kl),
            (d, dl),
            (r, rl),
            (p, pl),
        ))
    }

    /// Both cameras from an OpenCV FileStorage map.
    #[allow(clippy::type_complexity)]
    fn opencv(
        &mut self,
        root: &Map,
    ) -> Option<(
        (CameraCalibration, CameraOrigin),
        (CameraCalibration, CameraOrigin),
    )> {
        let mut allowed: Vec<&str> = vec!["image_width", "image_height", "width", "height"];
        allowed.extend(OPENCV_KEYS);
        allowed.extend(OPENCV_IGNORED);
        self.unknown_keys(root, "", &allowed);
        let before = self.problems.len();
        let mut size = |names: [&str; 2]| -> Option<(u32, Loc)> {
            match (root.get(names[0]), root.get(names[1])) {
                (Some(a), Some(b)) => {
                    self.push(
                        Some(b.line),
                        names[1].to_string(),
                        ProblemKind::BadValue,
                        format!(
                            "given together with {} (line {}); give one",
                            names[0], a.line
                        ),
                    );
                    None
                }
                (None, None) => {
                    self.push(
                        None,
                        names[0].to_string(),
                        ProblemKind::MissingKey,
                        format!("required key is missing (or {})", names[1]),
                    );
                    None
                }
                (Some(e), None) | (None, Some(e)) => {
                    let v = self.uint(e, &e.key)?;
                    Some((
                        v,
                        Loc {
                            key: e.key.clone(),
                            line: Some(e.line),
                        },
                    ))
                }
            }
        };
        let width = size(["image_width", "width"]);
        let height = size(["image_height", "height"]);
        for key in OPENCV_IGNORED {
            if let Some(e) = root.get(key) {
                if !matches!(&e.value, Value::Map { tag: Some(t), .. } if t == "opencv-matrix") {
                    self.push(
                        Some(e.line),
                        key.to_string(),
                        ProblemKind::BadValue,
                        format!("must be an `!!opencv-matrix`, is {}", e.value.describe()),
                    );
                }
            }
        }
        let mut cams = Vec::with_capacity(2);
        for i in 1..=2 {
            let k = self.matrix(root, "", &format!("K{i}"), None, true, &[(3, Some(3))]);
            let d = self.matrix(root, "", &format!("D{i}"), None, true, &[(5, None)]);
            let r = self.matrix(root, "", &format!("R{i}"), None, true, &[(3, Some(3))]);
            let p = self.matrix(root, "", &format!("P{i}"), None, true, &[(3, Some(4))]);
            cams.push((k, d, r, p));
        }
        if self.problems.len() > before {
            return None;
        }
        let (w, h) = (width?, height?);
        let mut built = cams.into_iter().map(|(k, d, r, p)| {
            Some(build_camera(
                self.path,
                w.clone(),
                h.clone(),
                k?,
                d?,
                r?,
                p?,
            ))
        });
        let left = built.next()??;
        let right = built.next()??;
        Some((left, right))
    }
}

fn describe_shapes(shapes: &[(usize, Option<usize>)]) -> String {
    shapes
        .iter()
        .map(|&(r, c)| match c {
            Some(c) => format!("{r}x{c}"),
            None => format!("1xN or Nx1 with N <= {r}"),
        })
        .collect::<Vec<_>>()
        .join(" or ")
}

fn build_camera(
    path: &Path,
    (width_px, width): (u32, Loc),
    (height_px, height): (u32, Loc),
    (k, kl): (Vec<f64>, Loc),
    (d, dl): (Vec<f64>, Loc),
    (r, rl): (Vec<f64>, Loc),
    (p, pl): (Vec<f64>, Loc),
) -> (CameraCalibration, CameraOrigin) {
    let m3 = |v: &[f64]| -> [[f64; 3]; 3] {
        let mut m = [[0.0; 3]; 3];
        for (i, x) in v.iter().take(9).enumerate() {
            m[i / 3][i % 3] = *x;
        }
        m
    };
    let mut pm = [[0.0; 4]; 3];
    for (i, x) in p.iter().take(12).enumerate() {
        pm[i / 4][i % 4] = *x;
    }
    (
        CameraCalibration {
            width_px,
            height_px,
            k: m3(&k),
            d,
            r: m3(&r),
            p: pm,
        },
        CameraOrigin {
            path: Some(path.to_path_buf()),
            width,
            height,
            k: kl,
            d: dl,
            r: rl,
            p: pl,
        },
    )
}

/// A YAML number: what Rust parses, plus YAML's `.inf`, `-.inf` and `.nan` spellings.
fn parse_f64(s: &str) -> Option<f64> {
    match s {
        ".inf" | ".Inf" | ".INF" | "+.inf" | "+.Inf" | "+.INF" => Some(f64::INFINITY),
        "-.inf" | "-.Inf" | "-.INF" => Some(f64::NEG_INFINITY),
        ".nan" | ".NaN" | ".NAN" | ".Nan" => Some(f64::NAN),
        _ => s.parse().ok(),
    }
}

// ---------------------------------------------------------------------------------------
// Writers.

fn list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

fn write_ros_camera(s: &mut String, ind: &str, name: &str, cam: &CameraCalibration) {
    let k: Vec<f64> = cam.k.iter().flatten().copied().collect();
    let r: Vec<f64> = cam.r.iter().flatten().copied().collect();
    let p: Vec<f64> = cam.p.iter().flatten().copied().collect();
    s.push_str(&format!("{ind}image_width: {}\n", cam.width_px));
    s.push_str(&format!("{ind}image_height: {}\n", cam.height_px));
    s.push_str(&format!("{ind}camera_name: {name}\n"));
    let matrix = |s: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]| {
        s.push_str(&format!(
            "{ind}{key}:\n{ind}  rows: {rows}\n{ind}  cols: {cols}\n{ind}  data: {}\n",
            list(data)
        ));
    };
    matrix(s, "camera_matrix", 3, 3, &k);
    s.push_str(&format!("{ind}distortion_model: plumb_bob\n"));
    matrix(s, "distortion_coefficients", 1, cam.d.len(), &cam.d);
    matrix(s, "rectification_matrix", 3, 3, &r);
    matrix(s, "projection_matrix", 3, 4, &p);
}

fn write_opencv_matrix(s: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    s.push_str(&format!(
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: {}\n",
        list(data)
    ));
}

// ---------------------------------------------------------------------------------------
// The YAML subset.

#[derive(Debug, Clone, PartialEq)]
enum Value {
    Scalar(String),
    List(Vec<String>),
    Map { tag: Option<String>, map: Map },
}

impl Value {
    fn describe(&self) -> String {
        match self {
            Value::Scalar(s) => format!("the value '{s}'"),
            Value::List(items) => format!("a list of {} items", items.len()),
            Value::Map { tag: Some(t), .. } => format!("a `!!{t}` map"),
            Value::Map { tag: None, .. } => "a map".to_string(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    key: String,
    line: usize,
    value: Value,
}

#[derive(Debug, Clone, PartialEq, Default)]
struct Map {
    entries: Vec<Entry>,
}

impl Map {
    fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.key == key)
    }
}

#[derive(Debug)]
struct Doc {
    root: Map,
}

/// One logical line: 1-based line number, indentation, text (comments stripped, a flow
/// list joined over its continuation lines).
#[derive(Debug)]
struct Line {
    no: usize,
    indent: usize,
    text: String,
}

fn read_doc(path: &Path) -> Result<Doc, CalibrationError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_doc(&text).map_err(|(line, message)| CalibrationError::Syntax {
        path: path.to_path_buf(),
        line,
        message,
    })
}

type SyntaxResult<T> = Result<T, (usize, String)>;

/// Removes a `#` comment (at the start or after whitespace, outside quotes).
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && prev_space => return &s[..i],
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    s
}

fn logical_lines(text: &str) -> SyntaxResult<Vec<Line>> {
    let mut out: Vec<Line> = Vec::new();
    let mut started = false; // content or `---` seen
    let mut doc_start_seen = false;
    let mut ended = false;
    let mut open_list: Option<usize> = None; // index in `out` of a flow list still open
    for (i, raw) in text.lines().enumerate() {
        let no = i + 1;
        let line = strip_comment(raw).trim_end();
        if line.trim().is_empty() {
            continue;
        }
        if let Some(idx) = open_list {
            if line.contains('[') {
                return Err((no, "nested lists are not supported".to_string()));
            }
            let closes = line.contains(']');
            if let Some(l) = out.get_mut(idx) {
                l.text.push(' ');
                l.text.push_str(line.trim());
            }
            if closes {
                open_list = None;
            }
            continue;
        }
        if ended {
            return Err((
                no,
                format!("'{}' after the end of the document ('...')", line.trim()),
            ));
        }
        let body = line.trim_start_matches(' ');
        let indent = line.len() - body.len();
        if body.starts_with('\t') {
            return Err((no, "tab in indentation; use spaces".to_string()));
        }
        if body.starts_with('%') {
            if started {
                return Err((no, format!("directive '{body}' after the content began")));
            }
            if !(body == "%YAML:1.0" || body.starts_with("%YAML 1.")) {
                return Err((
                    no,
                    format!("unsupported directive '{body}' (only %YAML:1.0 or %YAML 1.x)"),
                ));
            }
            continue;
        }
        if body == "---" {
            if started || doc_start_seen {
                return Err((
                    no,
                    "a second document ('---'); one document per file".to_string(),
                ));
            }
            doc_start_seen = true;
            continue;
        }
        if body == "..." {
            ended = true;
            continue;
        }
        started = true;
        let text = body.to_string();
        if let Some(pos) = text.find('[') {
            if !text[pos..].contains(']') {
                open_list = Some(out.len());
            }
        }
        out.push(Line { no, indent, text });
    }
    if let Some(idx) = open_list {
        let no = out.get(idx).map_or(0, |l| l.no);
        return Err((no, "list '[' is never closed with ']'".to_string()));
    }
    Ok(out)
}

fn parse_doc(text: &str) -> SyntaxResult<Doc> {
    let lines = logical_lines(text)?;
    let mut idx = 0;
    let root = match lines.first() {
        None => Map::default(),
        Some(first) => {
            if first.indent != 0 {
                return Err((first.no, "the first key must not be indented".to_string()));
            }
            parse_map(&lines, &mut idx, 0)?
        }
    };
    if let Some(l) = lines.get(idx) {
        return Err((l.no, format!("unexpected indentation of '{}'", l.text)));
    }
    Ok(Doc { root })
}

fn parse_map(lines: &[Line], idx: &mut usize, indent: usize) -> SyntaxResult<Map> {
    let mut map = Map::default();
    while let Some(line) = lines.get(*idx) {
        if line.indent < indent {
            break;
        }
        if line.indent > indent {
            return Err((
                line.no,
                format!("unexpected indentation of '{}'", line.text),
            ));
        }
        *idx += 1;
        let (key, rest) = split_key(line)?;
        if map.get(&key).is_some() {
            return Err((line.no, format!("duplicate key '{key}'")));
        }
        let (tag, rest) = if let Some(t) = rest.strip_prefix("!!") {
            let (tag, after) = t.split_once(' ').unwrap_or((t, ""));
            if tag != "opencv-matrix" {
                return Err((
                    line.no,
                    format!("{key}: unsupported tag '!!{tag}' (only !!opencv-matrix)"),
                ));
            }
            if !after.trim().is_empty() {
                return Err((
                    line.no,
                    format!("{key}: '!!opencv-matrix' must be followed by an indented map"),
                ));
            }
            (Some(tag.to_string()), "")
        } else {
            (None, rest)
        };
        if let Some(next) = lines.get(*idx) {
            if next.text.starts_with("- ") || next.text == "-" {
                return Err((
                    next.no,
                    "block lists ('- item') are not supported; write [a, b, c]".to_string(),
                ));
            }
        }
        let child_indent = lines.get(*idx).map(|l| l.indent).filter(|&i| i > indent);
        let value = if rest.is_empty() {
            let Some(ci) = child_indent else {
                return Err((
                    line.no,
                    format!("{key}: no value, and no indented map follows"),
                ));
            };
            let child = parse_map(lines, idx, ci)?;
            Value::Map { tag, map: child }
        } else {
            if child_indent.is_some() {
                if let Some(next) = lines.get(*idx) {
                    return Err((
                        next.no,
                        format!(
                            "unexpected indentation of '{}' after '{key}' which has a value",
                            next.text
                        ),
                    ));
                }
            }
            parse_value(rest, line.no, &key)?
        };
        map.entries.push(Entry {
            key,
            line: line.no,
            value,
        });
    }
    Ok(map)
}

fn split_key(line: &Line) -> SyntaxResult<(String, &str)> {
    let t = line.text.as_str();
    if t.starts_with("- ") || t == "-" {
        return Err((
            line.no,
            "block lists ('- item') are not supported; write [a, b, c]".to_string(),
        ));
    }
    let (key, rest) = if let Some(k) = t.strip_suffix(':') {
        (k, "")
    } else if let Some((k, r)) = t.split_once(": ") {
        (k, r.trim())
    } else {
        return Err((line.no, format!("expected 'key: value', found '{t}'")));
    };
    let key_ok = !key.is_empty() && key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !key_ok {
        return Err((
            line.no,
            format!("bad key '{key}' (letters, digits and '_' only), in '{t}'"),
        ));
    }
    Ok((key.to_string(), rest))
}

fn parse_value(rest: &str, no: usize, key: &str) -> SyntaxResult<Value> {
    if let Some(inner) = rest.strip_prefix('[') {
        let Some(inner) = inner.strip_suffix(']') else {
            return Err((no, format!("{key}: text after the closing ']' in '{rest}'")));
        };
        if inner.contains(['[', ']', '{', '}']) {
            return Err((no, format!("{key}: nested lists or maps in '{rest}'")));
        }
        if inner.trim().is_empty() {
            return Ok(Value::List(Vec::new()));
        }
        let mut items = Vec::new();
        for item in inner.split(',') {
            let item = item.trim();
            if item.is_empty() {
                return Err((no, format!("{key}: empty list item in '{rest}'")));
            }
            items.push(unquote(item, no, key)?);
        }
        return Ok(Value::List(items));
    }
    if rest.starts_with('{') {
        return Err((
            no,
            format!("{key}: inline maps '{{..}}' are not supported; use an indented map"),
        ));
    }
    if rest.starts_with(['&', '*', '|', '>', '!']) {
        return Err((
            no,
            format!("{key}: anchors, aliases, block scalars and tags other than !!opencv-matrix are not supported: '{rest}'"),
        ));
    }
    Ok(Value::Scalar(unquote(rest, no, key)?))
}

fn unquote(s: &str, no: usize, key: &str) -> SyntaxResult<String> {
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q) {
            return match inner.strip_suffix(q) {
                Some(body) if !body.contains(q) && !body.contains('\\') => Ok(body.to_string()),
                _ => Err((
                    no,
                    format!("{key}: bad quoted string {s} (no escapes or inner quotes)"),
                )),
            };
        }
    }
    if s.contains(": ") {
        return Err((no, format!("{key}: a value may not contain ': ' ('{s}')")));
    }
    Ok(s.to_string())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn ideal() -> StereoCalibration {
        let k = [[493.0, 0.0, 320.0], [0.0, 493.0, 240.0], [0.0, 0.0, 1.0]];
        let i3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let p1 = [
            [493.0, 0.0, 320.0, 0.0],
            [0.0, 493.0, 240.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let mut p2 = p1;
        p2[0][3] = -493.0 * 0.12;
        let cam = |p| CameraCalibration {
            width_px: 640,
            height_px: 480,
            k,
            d: vec![-0.25, 0.05, 0.0, 0.0, 0.0],
            r: i3,
            p,
        };
        StereoCalibration {
            left: cam(p1),
            right: cam(p2),
        }
    }

    #[test]
    fn parser_reads_nested_maps_lists_and_tags() {
        let doc = parse_doc(
            "%YAML:1.0\n---\na: 1 # c\nb:\n  c: [1, 2,\n    3]\n  d: 'x y'\ne: !!opencv-matrix\n   rows: 1\n",
        )
        .unwrap();
        let r = &doc.root;
        assert_eq!(r.get("a").unwrap().value, Value::Scalar("1".into()));
        let Value::Map { map: b, tag: None } = &r.get("b").unwrap().value else {
            panic!()
        };
        assert_eq!(
            b.get("c").unwrap().value,
            Value::List(vec!["1".into(), "2".into(), "3".into()])
        );
        assert_eq!(b.get("d").unwrap().value, Value::Scalar("x y".into()));
        assert_eq!(r.get("e").unwrap().line, 8);
        assert!(
            matches!(&r.get("e").unwrap().value, Value::Map { tag: Some(t), .. } if t == "opencv-matrix")
        );
    }

    #[test]
    fn parser_rejects_what_it_does_not_know() {
        for (text, line, needle) in [
            ("a: 1\n  b: 2\n", 2, "unexpected indentation"),
            ("a: 1\na: 2\n", 2, "duplicate key 'a'"),
            ("a:\n- 1\n", 2, "block lists"),
            ("a: {b: 1}\n", 1, "inline maps"),
            ("a: [1, 2\n", 1, "never closed"),
            ("a: !!str x\n", 1, "unsupported tag"),
            ("a\n", 1, "expected 'key: value'"),
            ("a: 1\n---\nb: 2\n", 2, "second document"),
            ("a:\n", 1, "no value"),
            ("\ta: 1\n", 1, "tab"),
            ("a: [1, , 2]\n", 1, "empty list item"),
            ("%TAG ! x\na: 1\n", 1, "unsupported directive"),
        ] {
            let (l, msg) = parse_doc(text).unwrap_err();
            assert_eq!(l, line, "{text:?}: {msg}");
            assert!(msg.contains(needle), "{text:?}: {msg}");
        }
    }

    #[test]
    fn geometry_and_validation_of_an_ideal_pair() {
        let cal = ideal();
        cal.validate().unwrap();
        let (fx, fy, cx, cy, b) = cal.rectified_geometry();
        assert_eq!((fx, fy, cx, cy), (493.0, 493.0, 320.0, 240.0));
        assert!((b - 0.12).abs() < 1e-12);
    }

    #[test]
    fn validation_lists_every_problem() {
        let mut cal = ideal();
        cal.left.k[0][0] = -1.0;
        cal.left.width_px = 5000;
        cal.right.r[0][1] = 0.1;
        cal.right.d.push(f64::NAN);
        let problems = cal.validate().unwrap_err();
        let kinds: Vec<ProblemKind> = problems.iter().map(|p| p.kind).collect();
        assert!(kinds.contains(&ProblemKind::FocalLength), "{problems:#?}");
        assert!(kinds.contains(&ProblemKind::ImageSize));
        assert!(kinds.contains(&ProblemKind::NotOrthonormal));
        assert!(kinds.contains(&ProblemKind::NotFinite));
        assert!(problems.iter().any(|p| p.key == "right.r"));
    }

    #[test]
    fn validation_checks_the_pair() {
        let mut cal = ideal();
        cal.right.p[1][2] = 241.0;
        cal.right.p[0][3] = 10.0;
        let problems = cal.validate().unwrap_err();
        assert_eq!(problems.len(), 2, "{problems:#?}");
        assert_eq!(problems[0].kind, ProblemKind::Inconsistent);
        assert!(problems[0].message.contains("cy"));
        assert_eq!(problems[1].kind, ProblemKind::Baseline);
    }

    #[test]
    fn writers_round_trip_through_the_parser() {
        let cal = ideal();
        let dir = tempfile::tempdir().unwrap();
        let ros = dir.path().join("ros.yaml");
        let cv = dir.path().join("cv.yaml");
        std::fs::write(&ros, cal.to_ros_yaml()).unwrap();
        std::fs::write(&cv, cal.to_opencv_yaml()).unwrap();
        assert_eq!(load_stereo_calibration(&ros).unwrap(), cal);
        assert_eq!(load_stereo_calibration(&cv).unwrap(), cal);
    }
}
