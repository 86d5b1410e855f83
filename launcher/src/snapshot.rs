//! `freespace snapshot`: one frame through the real matcher and mapper, written out as the
//! pictures of issue 4 for a person to look at.
//!
//! The frame comes from one of three sources ([`SnapshotSource`]):
//! - a scenario rendered by the capture sim at a pose (the scenario's start by default),
//!   then matched with [`StereoMatcher`] and the config's `[stereo.matcher]`;
//! - a rectified PNG pair with the config's `[capture.camera]` geometry, matched the same
//!   way;
//! - the running system (`--live`): the newest `stereo/disparity` map of the run together
//!   with the `stereo/frame` it was computed from, read as a plain subscriber.
//!
//! Each is mapped with [`Mapper`] and the config's `[mapping.map]`, and [`write_snapshot`]
//! writes into the output folder: `left.png`, `disparity.png` (Turbo colour map, near is
//! red, black is no estimate), `front.png` and `side.png` (the 3D point map),
//! `map.png` (the 2D distance map with the freespaces labelled w1/h1 ...), `sheet.png`
//! (all panels), `freespaces.json` and `scan.csv` (the polar scan in the Hokuyo URG
//! layout, for the laser comparison of thesis 3.4).

use std::collections::VecDeque;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use capture::render::{ChairPose, RenderError, Renderer};
use capture::scenario::{list_scenarios, load_scenario, resolve_scenario, ScenarioError};
use capture::service::{CameraConfig, CaptureConfig, SimConfig};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use ipc_types::{
    DisparityFrameHeader, DistanceMap, StereoFrameHeader, StereoGeometry, TopicQos,
    DISPARITY_FRACTION_BITS, DISPARITY_INVALID, MAP_LOCAL, STEREO_DISPARITY, STEREO_FRAME,
};
use mapping::pictures::{self, ChairFootprint, Panel, PictureError, PictureStyle, RgbImage};
use mapping::service::MappingServiceConfig;
use mapping::{DisparitySearch, DisparityView, FrameStats, Mapper, MappingConfig, MappingError};
use serde::Serialize;
use service_runtime::config::{read_table, section_from_table};
use service_runtime::context::SliceTopic;
use service_runtime::{apply_qos, iox2_config, ConfigError};
use stereo::matcher::{MatchError, MatcherConfig, StereoMatcher};
use stereo::service::StereoConfig;

use crate::config::LauncherSection;
use crate::control::{self, ControlError};

/// The config file a snapshot reads when none is given.
pub const DEFAULT_CONFIG: &str = "config/freespace.toml";

/// How many of the newest frames and disparity maps a live snapshot keeps while it looks
/// for a pair with the same source stamp.
pub const LIVE_KEEP: usize = 4;

/// The files a snapshot writes, in order.
pub const FILES: [&str; 8] = [
    "left.png",
    "disparity.png",
    "front.png",
    "side.png",
    "map.png",
    "sheet.png",
    "freespaces.json",
    "scan.csv",
];

/// A snapshot could not be taken or written. Every variant carries the offending value.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// The config file is unreadable, or a section it has is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// No scenario file for the name.
    #[error("unknown scenario {name:?}: {} does not exist (scenarios there: {})", .path.display(), .known.join(", "))]
    UnknownScenario {
        /// the name or path asked for
        name: String,
        /// the file it resolved to
        path: PathBuf,
        /// the scenario names in the folder
        known: Vec<String>,
    },
    /// The scenario file is there but does not load.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// An input image does not exist.
    #[error("image {} does not exist", .path.display())]
    MissingImage {
        /// the file
        path: PathBuf,
    },
    /// An input image is not a readable image.
    #[error("image {} cannot be decoded: {message}", .path.display())]
    BadImage {
        /// the file
        path: PathBuf,
        /// the decoder's message
        message: String,
    },
    /// An input image does not have the camera's size.
    #[error(
        "image {} is {width_px}x{height_px}, but [capture.camera] of {} says {expected_width_px}x{expected_height_px}",
        .path.display(), .config.display()
    )]
    ImageSize {
        /// the file
        path: PathBuf,
        /// its width, pixels
        width_px: u32,
        /// its height, pixels
        height_px: u32,
        /// the camera's width, pixels
        expected_width_px: u32,
        /// the camera's height, pixels
        expected_height_px: u32,
        /// the config file
        config: PathBuf,
    },
    /// A pose or time given on the command line is not a finite number.
    #[error("{what} = {value} must be a finite number")]
    NotFinite {
        /// the option
        what: &'static str,
        /// its value
        value: f64,
    },
    /// The sim could not render the scenario.
    #[error("rendering the scenario: {0}")]
    Render(#[from] RenderError),
    /// The matcher refused the images or its settings.
    #[error("stereo matcher: {0}")]
    Match(#[from] MatchError),
    /// The mapper refused the frame or its settings.
    #[error("mapping: {0}")]
    Mapping(#[from] MappingError),
    /// A picture could not be drawn.
    #[error("picture {what}: {source}")]
    Picture {
        /// which picture
        what: &'static str,
        /// why
        source: PictureError,
    },
    /// An output file or folder could not be written.
    #[error("cannot write {}: {message}", .path.display())]
    Write {
        /// the file or folder
        path: PathBuf,
        /// why
        message: String,
    },
    /// No running launcher found for `--live`.
    #[error(transparent)]
    Run(#[from] ControlError),
    /// iceoryx2 failed on the run's prefix.
    #[error("iceoryx2 on prefix {prefix:?}: {what}: {message}")]
    Ipc {
        /// the run's prefix
        prefix: String,
        /// what was being done
        what: String,
        /// iceoryx2's error
        message: String,
    },
    /// Nothing of a run with this prefix exists in shared memory.
    #[error(
        "no run on prefix {prefix:?}: none of its shared-memory files exist \
         (is `freespace run` up? `freespace status` names the current run)"
    )]
    NoRunOnPrefix {
        /// the prefix
        prefix: String,
    },
    /// A topic has no subscriber slot left: the snapshot would have to displace a service.
    #[error(
        "{topic} on prefix {prefix:?} has no free subscriber slot (at most {max_subscribers}); \
         close another observer, or raise max_subscribers of the topic in ipc-types/src/topics.rs"
    )]
    NoSubscriberSlot {
        /// the topic
        topic: &'static str,
        /// the run's prefix
        prefix: String,
        /// its subscriber limit
        max_subscribers: usize,
    },
    /// The live run gave no matching frame and disparity map in time.
    #[error(
        "no disparity map with its stereo frame on prefix {prefix:?} within {timeout_ms} ms \
         ({frames} frame(s), {disparities} disparity map(s), {rejected} rejected received){}",
        live_hint(.frames, .disparities)
    )]
    LiveTimeout {
        /// the run's prefix
        prefix: String,
        /// how long it waited, ms
        timeout_ms: u64,
        /// stereo frames received
        frames: u64,
        /// disparity maps received
        disparities: u64,
        /// samples whose header or length was invalid
        rejected: u64,
    },
    /// A live disparity map and its frame disagree in size.
    #[error("the disparity map is {disparity_width_px}x{disparity_height_px} but its frame is {frame_width_px}x{frame_height_px}")]
    PairSize {
        /// width of the disparity map, pixels
        disparity_width_px: u32,
        /// height of the disparity map, pixels
        disparity_height_px: u32,
        /// width of the frame, pixels
        frame_width_px: u32,
        /// height of the frame, pixels
        frame_height_px: u32,
    },
    /// A frame handed to [`write_snapshot`] has buffers of the wrong length.
    #[error("snapshot frame: {what} has {found} values, {expected} expected")]
    FrameLength {
        /// which buffer
        what: &'static str,
        /// its length
        found: usize,
        /// the length the frame's size needs
        expected: usize,
    },
    /// Ctrl-C or SIGTERM while waiting for the live run.
    #[error("interrupted while waiting for the live run")]
    Interrupted,
}

/// The hint after a live timeout in which nothing at all arrived.
fn live_hint(frames: &u64, disparities: &u64) -> &'static str {
    if *frames == 0 && *disparities == 0 {
        "; is the run up, and does it run capture and stereo?"
    } else {
        ""
    }
}

impl SnapshotError {
    /// True when the problem is in the configuration (exit code 78), not in the inputs or
    /// the run.
    pub fn is_config(&self) -> bool {
        match self {
            Self::Config(_) | Self::UnknownScenario { .. } | Self::Scenario(_) => true,
            Self::Match(e) => matches!(
                e,
                MatchError::InvalidConfig { .. } | MatchError::Size { .. }
            ),
            Self::Mapping(e) => matches!(e, MappingError::InvalidConfig { .. }),
            Self::Render(e) => matches!(e, RenderError::InvalidSetup { .. }),
            _ => false,
        }
    }
}

/// Where the snapshot's frame comes from.
#[derive(Debug, Clone)]
pub enum SnapshotSource {
    /// Render a scenario with the capture sim and match it.
    Scenario {
        /// a name from the config's scenarios folder, or a path
        name: String,
        /// base x in the world, metres (default: the scenario's start)
        x_m: Option<f64>,
        /// base y in the world, metres (default: the scenario's start)
        y_m: Option<f64>,
        /// heading, radians (default: the scenario's start)
        yaw_rad: Option<f64>,
        /// scenario time (moving obstacles), seconds
        t_s: f64,
    },
    /// Match a rectified PNG pair with the config's camera geometry.
    Files {
        /// left image
        left: PathBuf,
        /// right image
        right: PathBuf,
    },
    /// The newest disparity map of the running system with its frame.
    Live {
        /// the run's iceoryx2 prefix (default: the run file's)
        prefix: Option<String>,
        /// how long to wait for a pair
        timeout: Duration,
    },
}

/// What `freespace snapshot` was asked.
#[derive(Debug, Clone)]
pub struct SnapshotArgs {
    /// where the frame comes from
    pub source: SnapshotSource,
    /// output folder (created)
    pub out: PathBuf,
    /// the run config; `None`: [`DEFAULT_CONFIG`], or for `--live` the running run's
    pub config: Option<PathBuf>,
}

/// The sections of a run config a snapshot reads; a missing section takes its defaults.
#[derive(Debug, Clone)]
pub struct SnapshotConfig {
    /// the file
    pub path: PathBuf,
    /// `[capture.camera]`
    pub camera: CameraConfig,
    /// `[capture.sim]`
    pub sim: SimConfig,
    /// `[stereo.matcher]`
    pub matcher: MatcherConfig,
    /// `[mapping.map]`
    pub mapping: MappingConfig,
    /// `[launcher] run_dir`
    pub run_dir: PathBuf,
}

impl SnapshotConfig {
    /// Reads the file and validates the sections it has (every problem at once per
    /// section, as the services do).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let table = read_table(path)?;
        let capture: Option<CaptureConfig> = table
            .contains_key("capture")
            .then(|| section_from_table(&table, path, "capture"))
            .transpose()?;
        let stereo: Option<StereoConfig> = table
            .contains_key("stereo")
            .then(|| section_from_table(&table, path, "stereo"))
            .transpose()?;
        let mapping: Option<MappingServiceConfig> = table
            .contains_key("mapping")
            .then(|| section_from_table(&table, path, "mapping"))
            .transpose()?;
        let launcher: Option<LauncherSection> = table
            .contains_key("launcher")
            .then(|| section_from_table(&table, path, "launcher"))
            .transpose()?;
        let (camera, sim) = capture.map_or_else(Default::default, |c| (c.camera, c.sim));
        Ok(Self {
            path: path.to_owned(),
            camera,
            sim,
            matcher: stereo.map(|s| s.matcher).unwrap_or_default(),
            mapping: mapping.map(|m| m.map).unwrap_or_default(),
            run_dir: launcher.unwrap_or_default().run_dir,
        })
    }
}

/// One frame ready to be mapped: the left image and its disparity map in the wire
/// encoding (u16, [`DISPARITY_FRACTION_BITS`] fractional bits, [`DISPARITY_INVALID`]).
#[derive(Debug, Clone)]
pub struct SnapshotFrame {
    /// width, pixels
    pub width_px: u32,
    /// height, pixels
    pub height_px: u32,
    /// the rectified left image, RGB8
    pub left_rgb: Vec<u8>,
    /// the disparity map
    pub disparity_q4: Vec<u16>,
    /// the rectified left camera's geometry
    pub geometry: StereoGeometry,
    /// the top of the disparity colour scale (the end of the searched range), pixels
    pub max_disparity_px: f32,
    /// what the matcher searched (the mapping's view of what it could measure)
    pub search: DisparitySearch,
    /// what the frame shows, for titles and the summary ("scenario exp4-1")
    pub source: String,
    /// the chair pose in the world the frame was taken from, when known
    pub pose: Option<ChairPose>,
    /// scenario time, seconds, when known
    pub t_s: Option<f64>,
    /// estimation's fused local map (`map/local`) of a live run, when it publishes one
    pub local_map: Option<Box<ipc_types::LocalMap>>,
}

/// One freespace as `freespaces.json` lists it (frame: `base`, metres and radians).
#[derive(Debug, Clone, Serialize)]
pub struct FreespaceRecord {
    /// "w1", "w2", ... as the pictures label it
    pub label: String,
    /// gap width, metres
    pub width_m: f32,
    /// clear height over the gap, metres; `null` when nothing is over it
    pub height_m: Option<f32>,
    /// gap centre x in `base`, metres
    pub centre_x_m: f32,
    /// gap centre y in `base` (left positive), metres
    pub centre_y_m: f32,
    /// distance to the mouth of the gap, metres
    pub distance_m: f32,
    /// heading to the gap centre (left positive), radians
    pub heading_rad: f32,
    /// one-sigma width uncertainty, metres
    pub width_sigma_m: f32,
    /// one-sigma height uncertainty, metres
    pub height_sigma_m: f32,
}

impl FreespaceRecord {
    fn new(index: usize, f: &ipc_types::Freespace) -> Self {
        let open = f.height_m == f32::MAX || !f.height_m.is_finite();
        Self {
            label: format!("w{}", index + 1),
            width_m: f.width_m,
            height_m: (!open).then_some(f.height_m),
            centre_x_m: f.centre_x_m,
            centre_y_m: f.centre_y_m,
            distance_m: f.distance_m,
            heading_rad: f.heading_rad,
            width_sigma_m: f.width_sigma_m,
            height_sigma_m: f.height_sigma_m,
        }
    }
}

/// The pose as `freespaces.json` writes it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PoseRecord {
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// radians
    pub yaw_rad: f64,
}

/// What `freespaces.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct SnapshotRecord {
    /// what the frame shows
    pub source: String,
    /// the pose in the world, when known
    pub pose: Option<PoseRecord>,
    /// scenario time, seconds, when known
    pub t_s: Option<f64>,
    /// image width, pixels
    pub width_px: u32,
    /// image height, pixels
    pub height_px: u32,
    /// share of pixels with a disparity, 0..=1
    pub disparity_density: f64,
    /// 3D points made
    pub points: u32,
    /// true when the floor plane was fitted in this frame
    pub ground_plane_fitted: bool,
    /// freespaces found before the cut to the message's capacity
    pub freespaces_found: u32,
    /// the freespaces, nearest first
    pub freespaces: Vec<FreespaceRecord>,
}

/// What a snapshot wrote, for the summary.
#[derive(Debug, Clone)]
pub struct SnapshotSummary {
    /// the output folder
    pub out_dir: PathBuf,
    /// what `freespaces.json` holds
    pub record: SnapshotRecord,
    /// the mapper's statistics
    pub stats: FrameStats,
    /// whether the fused local map's picture ([`LOCAL_MAP_FILE`]) was written
    pub local_map: bool,
}

impl fmt::Display for SnapshotSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.record;
        write!(f, "snapshot of {}", r.source)?;
        if let Some(p) = r.pose {
            write!(
                f,
                " at x = {:.2} m, y = {:.2} m, yaw = {:.3} rad",
                p.x_m, p.y_m, p.yaw_rad
            )?;
        }
        if let Some(t) = r.t_s {
            write!(f, ", t = {t:.2} s")?;
        }
        writeln!(
            f,
            " ({}x{}, disparity density {:.0} %, {} points)",
            r.width_px,
            r.height_px,
            r.disparity_density * 100.0,
            r.points
        )?;
        if r.freespaces.is_empty() {
            writeln!(f, "no freespace found")?;
        } else {
            writeln!(f, "{} freespace(s), nearest first:", r.freespaces.len())?;
            for (i, fs) in r.freespaces.iter().enumerate() {
                let n = i + 1;
                let h = fs
                    .height_m
                    .map_or_else(|| format!("h{n} = open"), |h| format!("h{n} = {h:.2} m"));
                writeln!(
                    f,
                    "  w{n} = {:.2} m  {h:<13} centre x = {:.2} m, y = {:+.2} m, {:.2} m away",
                    fs.width_m, fs.centre_x_m, fs.centre_y_m, fs.distance_m
                )?;
            }
        }
        let local = if self.local_map {
            format!(", {LOCAL_MAP_FILE}")
        } else {
            String::new()
        };
        write!(
            f,
            "wrote {}{local} to {}",
            FILES.join(", "),
            self.out_dir.display()
        )
    }
}

fn finite(what: &'static str, value: f64) -> Result<f64, SnapshotError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SnapshotError::NotFinite { what, value })
    }
}

/// Renders scenario `name` (resolved against the config's scenarios folder) at the pose
/// (the scenario's start for every component not given) and matches the pair.
pub fn scenario_frame(
    cfg: &SnapshotConfig,
    name: &str,
    pose: [Option<f64>; 3],
    t_s: f64,
) -> Result<SnapshotFrame, SnapshotError> {
    let base = cfg.path.parent().unwrap_or(Path::new("."));
    let dir = base.join(&cfg.sim.scenarios_dir);
    let path = resolve_scenario(name, &dir);
    if !path.is_file() {
        let known = list_scenarios(&dir)
            .map(|l| l.into_iter().map(|(n, _, _)| n).collect())
            .unwrap_or_default();
        return Err(SnapshotError::UnknownScenario {
            name: name.to_owned(),
            path,
            known,
        });
    }
    let scenario = load_scenario(&path)?;
    let start = scenario.start;
    let pose = ChairPose {
        x_m: finite("--x-m", pose[0].unwrap_or(start.x_m))?,
        y_m: finite("--y-m", pose[1].unwrap_or(start.y_m))?,
        yaw_rad: finite("--yaw-rad", pose[2].unwrap_or(start.yaw_rad))?,
    };
    let t_s = finite("--t-s", t_s)?;
    warn_mount_mismatch(&cfg.camera, &cfg.mapping);
    let renderer = Renderer::new(cfg.camera.model(), cfg.camera.mount())?;
    let c = *renderer.camera();
    let mut left = vec![0u8; c.rgb_len()];
    let mut right = vec![0u8; c.rgb_len()];
    renderer.render_into(&scenario, pose, t_s, &mut left, &mut right)?;
    let mut frame = match_pair(cfg, left, &right)?;
    frame.source = format!("scenario {}", scenario.info.name);
    frame.pose = Some(pose);
    frame.t_s = Some(t_s);
    Ok(frame)
}

/// The render uses `[capture.camera]`'s mount and the map `[mapping.map]`'s: say so when
/// they differ, since the map is then off by the difference.
fn warn_mount_mismatch(camera: &CameraConfig, mapping: &MappingConfig) {
    let pairs = [
        (
            "height",
            camera.mount_height_m,
            mapping.camera_height_m,
            "mount_height_m",
            "camera_height_m",
        ),
        (
            "forward offset",
            camera.mount_forward_m,
            mapping.camera_forward_m,
            "mount_forward_m",
            "camera_forward_m",
        ),
        (
            "pitch",
            camera.mount_pitch_down_deg,
            mapping.camera_pitch_down_deg,
            "mount_pitch_down_deg",
            "camera_pitch_down_deg",
        ),
    ];
    for (what, render, map, render_key, map_key) in pairs {
        if (render - map).abs() > 1e-6 {
            tracing::warn!(
                "camera {what}: [capture.camera] {render_key} = {render} renders the scene, \
                 [mapping.map] {map_key} = {map} maps it; the map is off by the difference"
            );
        }
    }
}

/// Reads an RGB image, naming the file in every error.
fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), SnapshotError> {
    if !path.is_file() {
        return Err(SnapshotError::MissingImage {
            path: path.to_owned(),
        });
    }
    let img = image::open(path)
        .map_err(|e| SnapshotError::BadImage {
            path: path.to_owned(),
            message: e.to_string(),
        })?
        .to_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

/// Reads a rectified PNG pair (each of the size of `[capture.camera]`) and matches it.
pub fn files_frame(
    cfg: &SnapshotConfig,
    left: &Path,
    right: &Path,
) -> Result<SnapshotFrame, SnapshotError> {
    let mut images = Vec::with_capacity(2);
    for path in [left, right] {
        let (w, h, rgb) = read_rgb(path)?;
        if (w, h) != (cfg.camera.width_px, cfg.camera.height_px) {
            return Err(SnapshotError::ImageSize {
                path: path.to_owned(),
                width_px: w,
                height_px: h,
                expected_width_px: cfg.camera.width_px,
                expected_height_px: cfg.camera.height_px,
                config: cfg.path.clone(),
            });
        }
        images.push(rgb);
    }
    let right_rgb = images.pop().unwrap_or_default();
    let left_rgb = images.pop().unwrap_or_default();
    let mut frame = match_pair(cfg, left_rgb, &right_rgb)?;
    frame.source = format!("{} + {}", left.display(), right.display());
    Ok(frame)
}

/// Matches a rectified pair of the camera's size with the config's matcher.
fn match_pair(
    cfg: &SnapshotConfig,
    left_rgb: Vec<u8>,
    right_rgb: &[u8],
) -> Result<SnapshotFrame, SnapshotError> {
    let (w, h) = (cfg.camera.width_px, cfg.camera.height_px);
    let mut matcher = StereoMatcher::new(cfg.matcher.clone(), w, h)?;
    let mut q4 = vec![DISPARITY_INVALID; w as usize * h as usize];
    matcher.compute_u16_into(&left_rgb, right_rgb, &mut q4)?;
    let mc = matcher.config();
    Ok(SnapshotFrame {
        width_px: w,
        height_px: h,
        left_rgb,
        disparity_q4: q4,
        geometry: cfg.camera.geometry(),
        max_disparity_px: (mc.min_disparity + mc.num_disparities) as f32,
        search: DisparitySearch {
            min_disparity_px: mc.min_disparity,
            num_disparities: mc.num_disparities,
            block_px: mc.block_size,
        },
        source: String::new(),
        pose: None,
        t_s: None,
        local_map: None,
    })
}

// ---------------------------------------------------------------------------------------
// live
// ---------------------------------------------------------------------------------------

/// The newest few samples of one topic, copied out of shared memory (a subscriber may
/// borrow only one sample at a time), with their buffers reused.
#[derive(Debug)]
struct Recent<H, T> {
    keep: usize,
    items: VecDeque<(H, Vec<T>)>,
}

impl<H, T: Copy> Recent<H, T> {
    fn new(keep: usize) -> Self {
        Self {
            keep: keep.max(1),
            items: VecDeque::with_capacity(keep.max(1)),
        }
    }

    fn push(&mut self, header: H, payload: &[T]) {
        let mut buf = if self.items.len() >= self.keep {
            self.items.pop_front().map(|(_, b)| b).unwrap_or_default()
        } else {
            Vec::with_capacity(payload.len())
        };
        buf.clear();
        buf.extend_from_slice(payload);
        self.items.push_back((header, buf));
    }
}

/// The newest disparity map whose source stamp is one of the frames': (frame index,
/// disparity index) into the two slices of source stamps, oldest first.
fn newest_pair(frame_stamps: &[u64], disparity_stamps: &[u64]) -> Option<(usize, usize)> {
    disparity_stamps
        .iter()
        .enumerate()
        .rev()
        .find_map(|(d, s)| frame_stamps.iter().rposition(|f| f == s).map(|f| (f, d)))
}

/// Opens an existing topic of the run (never creates one: a snapshot must not set up the
/// run's services), waiting until `deadline` while it does not exist yet.
pub(crate) fn open_run_topic<T: fmt::Debug + ZeroCopySend, H: fmt::Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    qos: &TopicQos,
    prefix: &str,
    deadline: Instant,
) -> Result<Option<SliceTopic<T, H>>, SnapshotError> {
    let name: ServiceName = qos.name.try_into().map_err(|e| SnapshotError::Ipc {
        prefix: prefix.to_owned(),
        what: format!("topic name {}", qos.name),
        message: format!("{e:?}"),
    })?;
    loop {
        let builder = node
            .service_builder(&name)
            .publish_subscribe::<[T]>()
            .user_header::<H>();
        match apply_qos(builder, qos).open() {
            Ok(topic) => return Ok(Some(topic)),
            Err(PublishSubscribeOpenError::DoesNotExist) if Instant::now() < deadline => {
                if node.wait(Duration::from_millis(20)).is_err() {
                    return Err(SnapshotError::Interrupted);
                }
            }
            Err(PublishSubscribeOpenError::DoesNotExist) => return Ok(None),
            Err(e) => {
                return Err(SnapshotError::Ipc {
                    prefix: prefix.to_owned(),
                    what: format!("open {}", qos.name),
                    message: format!("{e:?}"),
                })
            }
        }
    }
}

pub(crate) fn subscribe<T: fmt::Debug + ZeroCopySend, H: fmt::Debug + ZeroCopySend>(
    topic: &SliceTopic<T, H>,
    qos: &TopicQos,
    prefix: &str,
) -> Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, [T], H>, SnapshotError> {
    use iceoryx2::port::subscriber::SubscriberCreateError;
    topic
        .subscriber_builder()
        .buffer_size(qos.subscriber_buffer)
        .create()
        .map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                SnapshotError::NoSubscriberSlot {
                    topic: qos.name,
                    prefix: prefix.to_owned(),
                    max_subscribers: qos.max_subscribers,
                }
            }
            e => SnapshotError::Ipc {
                prefix: prefix.to_owned(),
                what: format!("subscribe {}", qos.name),
                message: format!("{e:?}"),
            },
        })
}

/// How long a live snapshot waits at least for the fused local map once it has its frame.
const LOCAL_MAP_WAIT: Duration = Duration::from_millis(300);

/// The newest valid `map/local` of the run, when estimation publishes one (the topic has
/// a history of one, so a new subscriber gets it on connecting), waiting until `deadline`
/// (at least [`LOCAL_MAP_WAIT`]). Never an error: a run without it, or a full topic, gives
/// a snapshot without the local map, and says why.
fn newest_local_map(
    node: &Node<ipc::Service>,
    prefix: &str,
    deadline: Instant,
) -> Option<Box<ipc_types::LocalMap>> {
    let name: ServiceName = MAP_LOCAL.name.try_into().ok()?;
    let topic = match apply_qos(
        node.service_builder(&name)
            .publish_subscribe::<ipc_types::LocalMap>(),
        &MAP_LOCAL,
    )
    .open()
    {
        Ok(t) => t,
        Err(e) => {
            tracing::info!(prefix, error = ?e, "no local map in this snapshot: map/local not open");
            return None;
        }
    };
    let sub = match topic
        .subscriber_builder()
        .buffer_size(MAP_LOCAL.subscriber_buffer)
        .create()
    {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(prefix, error = ?e, "no local map in this snapshot: cannot subscribe to map/local");
            return None;
        }
    };
    let deadline = deadline.max(Instant::now() + LOCAL_MAP_WAIT);
    let mut newest: Option<Box<ipc_types::LocalMap>> = None;
    loop {
        loop {
            match sub.receive() {
                Ok(Some(sample)) => match sample.validate() {
                    Ok(()) => newest = Some(Box::new(*sample)),
                    Err(e) => tracing::warn!(error = %e, "rejected a local map"),
                },
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "map/local receive failed");
                    break;
                }
            }
        }
        if newest.is_some()
            || Instant::now() >= deadline
            || node.wait(Duration::from_millis(5)).is_err()
        {
            if newest.is_none() {
                tracing::info!(prefix, "no local map in this snapshot: none arrived");
            }
            return newest;
        }
    }
}

/// Waits for the newest `stereo/disparity` map of the run on `prefix` whose
/// `source_stamp_ns` matches a `stereo/frame` received alongside it, as a plain
/// subscriber of both (the run's services are not touched).
pub fn live_frame(prefix: &str, timeout: Duration) -> Result<SnapshotFrame, SnapshotError> {
    let ipc_err = |what: &str, e: &dyn fmt::Debug| SnapshotError::Ipc {
        prefix: prefix.to_owned(),
        what: what.to_owned(),
        message: format!("{e:?}"),
    };
    let mut iox = iox2_config(prefix).map_err(|e| ipc_err("config", &e))?;
    // An observer only: removing the resources of a stage that just died is the launcher's
    // job (it restarts the stage in that order), not a snapshot's.
    iox.global.node.cleanup_dead_nodes_on_creation = false;
    iox.global.node.cleanup_dead_nodes_on_destruction = false;
    iox.global.service.cleanup_dead_nodes_on_open = false;
    // Creating a node on a prefix no run uses would leave iceoryx2's management segment
    // of that prefix behind: ask the file system first.
    let files =
        service_runtime::cleanup::leftover_files(prefix, &service_runtime::cleanup::search_roots());
    if files.is_empty() {
        return Err(SnapshotError::NoRunOnPrefix {
            prefix: prefix.to_owned(),
        });
    }
    let node_name: NodeName = "freespace-snapshot"
        .try_into()
        .map_err(|e| ipc_err("node name", &e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&iox)
        .create::<ipc::Service>()
        .map_err(|e| ipc_err("create node", &e))?;
    let start = Instant::now();
    let deadline = start + timeout;
    let timed_out = |frames, disparities, rejected| SnapshotError::LiveTimeout {
        prefix: prefix.to_owned(),
        timeout_ms: timeout.as_millis() as u64,
        frames,
        disparities,
        rejected,
    };
    let Some(frame_topic) =
        open_run_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME, prefix, deadline)?
    else {
        return Err(timed_out(0, 0, 0));
    };
    let Some(disp_topic) =
        open_run_topic::<u16, DisparityFrameHeader>(&node, &STEREO_DISPARITY, prefix, deadline)?
    else {
        return Err(timed_out(0, 0, 0));
    };
    let frame_sub = subscribe(&frame_topic, &STEREO_FRAME, prefix)?;
    let disp_sub = subscribe(&disp_topic, &STEREO_DISPARITY, prefix)?;

    let mut frames: Recent<StereoFrameHeader, u8> = Recent::new(LIVE_KEEP);
    let mut disps: Recent<DisparityFrameHeader, u16> = Recent::new(LIVE_KEEP);
    let (mut n_frames, mut n_disps, mut rejected) = (0u64, 0u64, 0u64);
    loop {
        // frames first: a disparity map is published after its frame
        while let Some(s) = frame_sub
            .receive()
            .map_err(|e| ipc_err("receive stereo/frame", &e))?
        {
            let h = *s.user_header();
            match h.validate(s.payload().len()) {
                Ok(()) => {
                    n_frames += 1;
                    frames.push(h, s.payload());
                }
                Err(e) => {
                    rejected += 1;
                    tracing::warn!(error = %e, "rejected a stereo frame");
                }
            }
        }
        while let Some(s) = disp_sub
            .receive()
            .map_err(|e| ipc_err("receive stereo/disparity", &e))?
        {
            let h = *s.user_header();
            match h.validate(s.payload().len()) {
                Ok(()) => {
                    n_disps += 1;
                    disps.push(h, s.payload());
                }
                Err(e) => {
                    rejected += 1;
                    tracing::warn!(error = %e, "rejected a disparity map");
                }
            }
        }
        let frame_stamps: Vec<u64> = frames
            .items
            .iter()
            .map(|(h, _)| h.header.source_stamp_ns)
            .collect();
        let disp_stamps: Vec<u64> = disps
            .items
            .iter()
            .map(|(h, _)| h.header.source_stamp_ns)
            .collect();
        if let Some((fi, di)) = newest_pair(&frame_stamps, &disp_stamps) {
            let (fh, fpayload) = &frames.items[fi];
            let (dh, dpayload) = &disps.items[di];
            if (fh.width_px, fh.height_px) != (dh.width_px, dh.height_px) {
                return Err(SnapshotError::PairSize {
                    disparity_width_px: dh.width_px,
                    disparity_height_px: dh.height_px,
                    frame_width_px: fh.width_px,
                    frame_height_px: fh.height_px,
                });
            }
            tracing::debug!(
                frames = n_frames,
                disparities = n_disps,
                waited_ms = start.elapsed().as_millis() as u64,
                "live pair found"
            );
            let local_map = newest_local_map(&node, prefix, deadline);
            return Ok(SnapshotFrame {
                width_px: dh.width_px,
                height_px: dh.height_px,
                left_rgb: fpayload[..fh.image_bytes()].to_vec(),
                disparity_q4: dpayload.clone(),
                geometry: dh.geometry,
                max_disparity_px: (dh.min_disparity_px + dh.num_disparities) as f32,
                search: DisparitySearch::from_header(dh),
                source: format!("live run {prefix}, frame {}", fh.header.seq),
                pose: (fh.has_pose == 1).then(|| ChairPose {
                    x_m: f64::from(fh.pose_in_world[0]),
                    y_m: f64::from(fh.pose_in_world[1]),
                    yaw_rad: f64::from(fh.pose_in_world[2]),
                }),
                t_s: None,
                local_map,
            });
        }
        if Instant::now() >= deadline {
            return Err(timed_out(n_frames, n_disps, rejected));
        }
        if node.wait(Duration::from_millis(2)).is_err() {
            return Err(SnapshotError::Interrupted);
        }
    }
}

// ---------------------------------------------------------------------------------------
// output
// ---------------------------------------------------------------------------------------

/// Disparities in pixels (+inf invalid) from the wire encoding.
fn decode_q4(q4: &[u16]) -> Vec<f32> {
    let scale = 1.0 / (1u32 << DISPARITY_FRACTION_BITS) as f32;
    q4.iter()
        .map(|&q| {
            if q == DISPARITY_INVALID {
                f32::INFINITY
            } else {
                f32::from(q) * scale
            }
        })
        .collect()
}

fn save_png(out_dir: &Path, file: &str, img: &RgbImage) -> Result<(), SnapshotError> {
    let path = out_dir.join(file);
    img.save(&path).map_err(|e| SnapshotError::Write {
        path,
        message: e.to_string(),
    })
}

fn picture(what: &'static str) -> impl FnOnce(PictureError) -> SnapshotError {
    move |source| SnapshotError::Picture { what, source }
}

/// The picture of the fused local map a live snapshot adds (when the run publishes
/// `map/local`).
pub const LOCAL_MAP_FILE: &str = "local.png";

const LOCAL_MAP_TITLE: &str = "fused local map, 8 m around the chair, +x right (white free, \
pale blue assumed, grey unknown, black obstacle, red step down)";

/// Pixels per local-map cell in the picture.
const LOCAL_MAP_SCALE: u32 = 3;

/// The fused local map as a picture: [`estimation::local_map::message_picture_rgb`], each
/// cell `LOCAL_MAP_SCALE` pixels, the chair outlined at the map's pose.
fn local_map_picture(m: &ipc_types::LocalMap, chair: &ChairFootprint) -> RgbImage {
    let footprint = estimation::local_map::Footprint {
        front_m: chair.front_m,
        rear_m: chair.length_m - chair.front_m,
        half_width_m: 0.5 * chair.width_m,
    };
    let n = ipc_types::LOCAL_MAP_SIDE as u32;
    let rgb = estimation::local_map::message_picture_rgb(
        m,
        (m.pose_x_m, m.pose_y_m, m.pose_yaw_rad),
        &footprint,
    );
    RgbImage::from_fn(n * LOCAL_MAP_SCALE, n * LOCAL_MAP_SCALE, |x, y| {
        let k = ((y / LOCAL_MAP_SCALE) * n + x / LOCAL_MAP_SCALE) as usize * 3;
        image::Rgb([rgb[k], rgb[k + 1], rgb[k + 2]])
    })
}

/// Maps `frame` with `mapping` and writes every file of [`FILES`] into `out_dir`
/// (created if missing).
pub fn write_snapshot(
    frame: &SnapshotFrame,
    mapping: &MappingConfig,
    out_dir: &Path,
) -> Result<SnapshotSummary, SnapshotError> {
    let (w, h) = (frame.width_px, frame.height_px);
    std::fs::create_dir_all(out_dir).map_err(|e| SnapshotError::Write {
        path: out_dir.to_owned(),
        message: e.to_string(),
    })?;
    let mut mapper = Mapper::new(mapping.clone(), w, h)?;
    let mut map = Box::new(DistanceMap::default());
    let stats = mapper.process_into(
        DisparityView::q4(&frame.disparity_q4, w, h, frame.geometry).with_search(frame.search),
        &mut map,
    )?;

    let pixels = w as usize * h as usize;
    let left =
        RgbImage::from_raw(w, h, frame.left_rgb.clone()).ok_or(SnapshotError::FrameLength {
            what: "left_rgb",
            found: frame.left_rgb.len(),
            expected: pixels * 3,
        })?;
    let disp_px = decode_q4(&frame.disparity_q4);
    let valid = disp_px.iter().filter(|d| d.is_finite()).count();
    let mut disp_rgb = vec![0u8; disp_px.len() * 3];
    stereo::colormap::disparity_to_rgb(&disp_px, frame.max_disparity_px, &mut disp_rgb);
    let disparity = RgbImage::from_raw(w, h, disp_rgb).ok_or(SnapshotError::FrameLength {
        what: "disparity_q4",
        found: disp_px.len(),
        expected: pixels,
    })?;

    let style = PictureStyle::default();
    let chair = ChairFootprint::from_config(mapping);
    let fs = pictures::freespaces(&map);
    let front = pictures::front_view(mapper.points(), fs, &chair, &Default::default(), &style)
        .map_err(picture("front view"))?;
    let side = pictures::side_view(
        mapper.points(),
        &chair,
        &pictures::SideView::for_chair(&chair),
        &style,
    )
    .map_err(picture("side view"))?;
    let top = pictures::distance_map_view(&map, &chair, &Default::default(), &style)
        .map_err(picture("distance map"))?;
    let mut title = frame.source.clone();
    if let Some(p) = frame.pose {
        title.push_str(&format!(
            ", x = {:.2} m y = {:.2} m yaw = {:.3} rad",
            p.x_m, p.y_m, p.yaw_rad
        ));
    }
    if let Some(t) = frame.t_s {
        title.push_str(&format!(", t = {t:.2} s"));
    }
    let disparity_title = format!(
        "disparity, 0..{:.0} px (near is red, black: none)",
        frame.max_disparity_px
    );
    let local = frame
        .local_map
        .as_deref()
        .map(|m| local_map_picture(m, &chair));
    let mut panels = vec![
        Panel {
            title: "left image",
            image: &left,
        },
        Panel {
            title: &disparity_title,
            image: &disparity,
        },
        Panel {
            title: "3D point map, front",
            image: &front,
        },
        Panel {
            title: "3D point map, right side",
            image: &side,
        },
        Panel {
            title: "2D distance map",
            image: &top,
        },
    ];
    if let Some(img) = &local {
        panels.push(Panel {
            title: LOCAL_MAP_TITLE,
            image: img,
        });
    }
    let sheet = pictures::contact_sheet(&title, &panels, &Default::default())
        .map_err(picture("contact sheet"))?;
    for (file, img) in [
        (FILES[0], &left),
        (FILES[1], &disparity),
        (FILES[2], &front),
        (FILES[3], &side),
        (FILES[4], &top),
        (FILES[5], &sheet),
    ] {
        save_png(out_dir, file, img)?;
    }
    if let Some(img) = &local {
        save_png(out_dir, LOCAL_MAP_FILE, img)?;
    }

    let record = SnapshotRecord {
        source: frame.source.clone(),
        pose: frame.pose.map(|p| PoseRecord {
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        }),
        t_s: frame.t_s,
        width_px: w,
        height_px: h,
        disparity_density: valid as f64 / disp_px.len().max(1) as f64,
        points: stats.points,
        ground_plane_fitted: stats.ground_plane_fitted,
        freespaces_found: stats.freespaces_found,
        freespaces: fs
            .iter()
            .enumerate()
            .map(|(i, f)| FreespaceRecord::new(i, f))
            .collect(),
    };
    let json_path = out_dir.join(FILES[6]);
    let write_err = |path: &Path, e: &dyn fmt::Display| SnapshotError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let text = serde_json::to_string_pretty(&record).map_err(|e| write_err(&json_path, &e))?;
    std::fs::write(&json_path, text + "\n").map_err(|e| write_err(&json_path, &e))?;
    let csv_path = out_dir.join(FILES[7]);
    let file = std::fs::File::create(&csv_path).map_err(|e| write_err(&csv_path, &e))?;
    mapping::write_urg_csv(&map, std::io::BufWriter::new(file))
        .map_err(|e| write_err(&csv_path, &e))?;
    Ok(SnapshotSummary {
        out_dir: out_dir.to_owned(),
        record,
        stats,
        local_map: local.is_some(),
    })
}

/// Takes the snapshot `args` asks for and writes it.
pub fn run_snapshot(args: &SnapshotArgs) -> Result<SnapshotSummary, SnapshotError> {
    let (cfg, frame) = match &args.source {
        SnapshotSource::Scenario {
            name,
            x_m,
            y_m,
            yaw_rad,
            t_s,
        } => {
            let cfg =
                SnapshotConfig::load(args.config.as_deref().unwrap_or(DEFAULT_CONFIG.as_ref()))?;
            let frame = scenario_frame(&cfg, name, [*x_m, *y_m, *yaw_rad], *t_s)?;
            (cfg, frame)
        }
        SnapshotSource::Files { left, right } => {
            let cfg =
                SnapshotConfig::load(args.config.as_deref().unwrap_or(DEFAULT_CONFIG.as_ref()))?;
            let frame = files_frame(&cfg, left, right)?;
            (cfg, frame)
        }
        SnapshotSource::Live { prefix, timeout } => {
            let (cfg, prefix) = live_target(args.config.as_deref(), prefix.as_deref())?;
            let frame = live_frame(&prefix, *timeout)?;
            (cfg, frame)
        }
    };
    write_snapshot(&frame, &cfg.mapping, &args.out)
}

/// The config and prefix of a live snapshot. The run file is looked for in the run dir
/// of `config` (else of [`DEFAULT_CONFIG`], else the default run dir); `prefix` overrides
/// the run file's. The mapping settings come from `config`, else from the config file the
/// run itself was started with (when the run file names this run), else the default.
fn live_target(
    config: Option<&Path>,
    prefix: Option<&str>,
) -> Result<(SnapshotConfig, String), SnapshotError> {
    let default = Path::new(DEFAULT_CONFIG);
    let given = config.map(SnapshotConfig::load).transpose()?;
    let run_dir = match &given {
        Some(cfg) => cfg.run_dir.clone(),
        None if default.is_file() => SnapshotConfig::load(default)?.run_dir,
        None => LauncherSection::default().run_dir,
    };
    let (prefix, run) = match prefix {
        Some(p) => (
            p.to_owned(),
            control::read_run_file(&run_dir)
                .ok()
                .filter(|r| r.prefix == p),
        ),
        None => {
            let r = control::read_run_file(&run_dir)?;
            (r.prefix.clone(), Some(r))
        }
    };
    let cfg = match (given, run) {
        (Some(cfg), _) => cfg,
        (None, Some(r)) => SnapshotConfig::load(&r.config)?,
        (None, None) if default.is_file() => SnapshotConfig::load(default)?,
        (None, None) => default_snapshot_config(),
    };
    Ok((cfg, prefix))
}

fn default_snapshot_config() -> SnapshotConfig {
    SnapshotConfig {
        path: PathBuf::from(DEFAULT_CONFIG),
        camera: CameraConfig::default(),
        sim: SimConfig::default(),
        matcher: MatcherConfig::default(),
        mapping: MappingConfig::default(),
        run_dir: LauncherSection::default().run_dir,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_disparity_with_a_frame_wins() {
        // frames 10, 20, 30; disparity maps of 5 (before the subscription), 20, 30, 40
        assert_eq!(newest_pair(&[10, 20, 30], &[5, 20, 30, 40]), Some((2, 2)));
        assert_eq!(newest_pair(&[10, 20], &[5, 20, 40]), Some((1, 1)));
        assert_eq!(newest_pair(&[10, 20], &[5, 40]), None);
        assert_eq!(newest_pair(&[], &[5]), None);
        assert_eq!(newest_pair(&[5], &[]), None);
    }

    #[test]
    fn recent_keeps_the_newest_and_reuses_buffers() {
        let mut r: Recent<u32, u8> = Recent::new(2);
        r.push(1, &[1, 1]);
        r.push(2, &[2, 2, 2]);
        r.push(3, &[3]);
        let got: Vec<(u32, Vec<u8>)> = r.items.iter().cloned().collect();
        assert_eq!(got, vec![(2, vec![2, 2, 2]), (3, vec![3])]);
    }

    #[test]
    fn q4_decodes_to_pixels_with_inf_for_invalid() {
        let d = decode_q4(&[0, 16, 24, DISPARITY_INVALID]);
        assert_eq!(&d[..3], &[0.0, 1.0, 1.5]);
        assert!(d[3].is_infinite());
    }

    #[test]
    fn config_problems_exit_78_and_input_problems_1() {
        let unknown = SnapshotError::UnknownScenario {
            name: "nope".into(),
            path: "x/nope.toml".into(),
            known: vec!["bar".into()],
        };
        assert!(unknown.is_config());
        assert!(unknown.to_string().contains("nope"), "{unknown}");
        let missing = SnapshotError::MissingImage {
            path: "l.png".into(),
        };
        assert!(!missing.is_config());
        assert!(missing.to_string().contains("l.png"));
    }

    #[test]
    fn a_missing_section_takes_defaults_and_a_bad_one_is_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("f.toml");
        std::fs::write(&path, "[stereo.matcher]\nnum_disparities = 48\n").expect("write");
        let cfg = SnapshotConfig::load(&path).expect("valid");
        assert_eq!(cfg.matcher.num_disparities, 48);
        assert_eq!(cfg.camera.width_px, CameraConfig::default().width_px);
        std::fs::write(&path, "[mapping.map]\nchair_width_m = -1.0\n").expect("write");
        let err = SnapshotConfig::load(&path).expect_err("invalid");
        assert!(err.to_string().contains("chair_width_m"), "{err}");
    }

    #[test]
    fn a_pair_of_the_wrong_size_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let left = dir.path().join("l.png");
        RgbImage::new(32, 24).save(&left).expect("save");
        let cfg = default_snapshot_config();
        let err = files_frame(&cfg, &left, &left).expect_err("wrong size");
        let text = err.to_string();
        assert!(text.contains("l.png") && text.contains("32x24"), "{text}");
        assert!(text.contains("640x480"), "{text}");
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").expect("write");
        let err = files_frame(&cfg, &bad, &left).expect_err("bad png");
        assert!(matches!(err, SnapshotError::BadImage { .. }), "{err}");
        assert!(err.to_string().contains("bad.png"), "{err}");
    }
}
