//! The capture service: fills each loaned `stereo/frame` sample in place from the
//! configured source and publishes it at the camera rate.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use iceoryx2::prelude::*;
use ipc_types::{
    ChairState, Header, StereoFrameHeader, StereoGeometry, CHAIR_STATE, PIXEL_FORMAT_RGB8,
    STEREO_FRAME,
};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{monotonic_ns, open_slice_topic, open_topic, ServiceContext, Validate};

use crate::calibration::{load_stereo_calibration, StereoCalibration};
use crate::dir::{DirSource, DirSourceConfig};
use crate::rectify::StereoRectifier;
use crate::render::{
    CameraModel, CameraMount, ChairPose, FrameInput, LensModel, RawOptics, RenderScratch, Renderer,
};
use crate::scenario::{load_scenario, resolve_scenario, Scenario};

/// A sim frame is rendered in this many strips, with a heartbeat after each.
const RENDER_STRIPS: usize = 4;

/// Environment variable with the run's start time (CLOCK_MONOTONIC ns), so scenario time
/// (moving obstacles) continues across a capture restart.
pub const ENV_RUN_START_NS: &str = "FREESPACE_RUN_START_NS";
/// Environment variable with the chair's start pose `x_m,y_m,yaw_rad`.
pub const ENV_START_POSE: &str = "FREESPACE_START_POSE";

/// Where the frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// render the scenario world from the chair's odometry pose
    Sim,
    /// replay a folder of PNG pairs
    Dir,
    /// a side-by-side UVC stereo camera (cargo feature `v4l2`)
    V4l2,
}

/// Camera geometry: rectified intrinsics, baseline, and where it sits on the chair.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// image width, pixels
    pub width_px: u32,
    /// image height, pixels
    pub height_px: u32,
    /// focal length, pixels
    pub fx_px: f64,
    /// focal length, pixels
    pub fy_px: f64,
    /// principal point x, pixels
    pub cx_px: f64,
    /// principal point y, pixels
    pub cy_px: f64,
    /// stereo baseline, metres
    pub baseline_m: f64,
    /// camera height above the floor, metres
    pub mount_height_m: f64,
    /// camera position ahead of the drive axle, metres
    pub mount_forward_m: f64,
    /// downward pitch, degrees
    pub mount_pitch_down_deg: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            fx_px: 493.0,
            fy_px: 493.0,
            cx_px: 320.0,
            cy_px: 240.0,
            baseline_m: 0.12,
            mount_height_m: 1.0,
            mount_forward_m: 0.30,
            mount_pitch_down_deg: 10.0,
        }
    }
}

impl CameraConfig {
    fn problems(&self, p: &mut Vec<String>) {
        check_range(p, "camera.width_px", self.width_px, 16, 4096);
        check_range(p, "camera.height_px", self.height_px, 16, 4096);
        check_range(p, "camera.fx_px", self.fx_px, 1.0, 1.0e5);
        check_range(p, "camera.fy_px", self.fy_px, 1.0, 1.0e5);
        check_range(p, "camera.cx_px", self.cx_px, 0.0, f64::from(self.width_px));
        check_range(
            p,
            "camera.cy_px",
            self.cy_px,
            0.0,
            f64::from(self.height_px),
        );
        check_range(p, "camera.baseline_m", self.baseline_m, 0.01, 2.0);
        check_range(p, "camera.mount_height_m", self.mount_height_m, 0.1, 3.0);
        check_range(p, "camera.mount_forward_m", self.mount_forward_m, -2.0, 2.0);
        check_range(
            p,
            "camera.mount_pitch_down_deg",
            self.mount_pitch_down_deg,
            -45.0,
            80.0,
        );
    }

    /// The renderer's camera model.
    pub fn model(&self) -> CameraModel {
        CameraModel {
            width_px: self.width_px,
            height_px: self.height_px,
            fx_px: self.fx_px,
            fy_px: self.fy_px,
            cx_px: self.cx_px,
            cy_px: self.cy_px,
            baseline_m: self.baseline_m,
        }
    }

    /// The renderer's camera mount.
    pub fn mount(&self) -> CameraMount {
        CameraMount {
            height_m: self.mount_height_m,
            forward_m: self.mount_forward_m,
            pitch_down_rad: self.mount_pitch_down_deg.to_radians(),
        }
    }

    /// The geometry that goes into every frame header.
    pub fn geometry(&self) -> StereoGeometry {
        StereoGeometry {
            fx_px: self.fx_px as f32,
            fy_px: self.fy_px as f32,
            cx_px: self.cx_px as f32,
            cy_px: self.cy_px as f32,
            baseline_m: self.baseline_m as f32,
            reserved: 0,
        }
    }
}

/// `[capture.sim]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// scenario name (a file in `scenarios_dir`) or a path; `freespace run --scenario`
    /// overrides it
    #[serde(default = "default_scenario")]
    pub scenario: String,
    /// folder of scenario files, relative to the config file
    #[serde(default = "default_scenarios_dir")]
    pub scenarios_dir: PathBuf,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scenario: default_scenario(),
            scenarios_dir: default_scenarios_dir(),
        }
    }
}

fn default_scenario() -> String {
    "corridor".into()
}

fn default_scenarios_dir() -> PathBuf {
    PathBuf::from("scenarios")
}

/// `[capture.dir]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirConfig {
    /// the folder
    pub path: PathBuf,
    /// file name pattern of left images; `{index}` or `{index:06}` stands for the number
    #[serde(default = "default_left_pattern")]
    pub left_pattern: String,
    /// file name pattern of right images
    #[serde(default = "default_right_pattern")]
    pub right_pattern: String,
    /// first index
    #[serde(default)]
    pub first_index: u64,
    /// start again at the first pair after the last
    #[serde(default)]
    pub loop_playback: bool,
}

fn default_left_pattern() -> String {
    "left_{index:06}.png".into()
}

fn default_right_pattern() -> String {
    "right_{index:06}.png".into()
}

/// `[capture.v4l2]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct V4l2SectionConfig {
    /// the device, e.g. `/dev/video0`
    pub device: PathBuf,
    /// driver buffers
    #[serde(default = "default_buffers")]
    pub buffers: u32,
}

fn default_buffers() -> u32 {
    4
}

/// `[capture.rectify]`: rectify raw images before publishing (thesis 3.2.2-3.2.3), so every
/// consumer sees rectified images.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectifyConfig {
    /// a stereo calibration: ROS `camera_info` YAML with `left:` and `right:` sections, or
    /// an OpenCV stereo YAML (`K1 D1 R1 P1 K2 D2 R2 P2`); relative to the config file. For
    /// the `dir` and `v4l2` sources.
    #[serde(default)]
    pub calibration: Option<PathBuf>,
    /// sim only: render a raw (unrectified) rig and rectify it with its own calibration;
    /// shows the rectification at work
    #[serde(default)]
    pub sim_raw: Option<SimRawConfig>,
}

/// A raw rig for the sim: lens distortion (plumb_bob) on both cameras and a small rotation
/// of the right camera.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimRawConfig {
    /// `[k1, k2, p1, p2, k3]` of both lenses
    pub distortion: [f64; 5],
    /// rotation of the right camera, degrees: `[pitch, yaw, roll]` in its optical frame
    pub right_rotation_deg: [f64; 3],
}

/// The `[capture]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureConfig {
    /// `sim`, `dir` or `v4l2`
    pub source: SourceKind,
    /// frames per second
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// camera geometry
    #[serde(default)]
    pub camera: CameraConfig,
    /// sim source
    #[serde(default)]
    pub sim: SimConfig,
    /// dir source
    #[serde(default)]
    pub dir: Option<DirConfig>,
    /// v4l2 source
    #[serde(default)]
    pub v4l2: Option<V4l2SectionConfig>,
    /// rectification of raw sources
    #[serde(default)]
    pub rectify: RectifyConfig,
}

fn default_fps() -> f64 {
    15.0
}

impl Validate for CaptureConfig {
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        check_range(&mut p, "fps", self.fps, 0.1, 120.0);
        self.camera.problems(&mut p);
        match self.source {
            SourceKind::Dir if self.dir.is_none() => {
                p.push("source = \"dir\" needs a [capture.dir] section with a path".into())
            }
            SourceKind::V4l2 if self.v4l2.is_none() => {
                p.push("source = \"v4l2\" needs a [capture.v4l2] section with a device".into())
            }
            SourceKind::V4l2 if !cfg!(feature = "v4l2") => p.push(
                "source = \"v4l2\": this build has no V4L2 support (build with --features capture/v4l2)"
                    .into(),
            ),
            _ => {}
        }
        if let Some(d) = &self.dir {
            for (field, pat) in [
                ("dir.left_pattern", &d.left_pattern),
                ("dir.right_pattern", &d.right_pattern),
            ] {
                if !pat.contains("{index") {
                    p.push(format!("{field} = {pat:?} has no {{index}} field"));
                }
            }
        }
        if let Some(v) = &self.v4l2 {
            check_range(&mut p, "v4l2.buffers", v.buffers, 2, 32);
        }
        if self.rectify.sim_raw.is_some() && self.source != SourceKind::Sim {
            p.push("rectify.sim_raw applies to source = \"sim\" only".into());
        }
        if self.rectify.calibration.is_some() && self.rectify.sim_raw.is_some() {
            p.push("rectify: give either calibration (a file) or sim_raw, not both".into());
        }
        if let Some(raw) = &self.rectify.sim_raw {
            if raw
                .distortion
                .iter()
                .chain(&raw.right_rotation_deg)
                .any(|v| !v.is_finite())
            {
                p.push(format!("rectify.sim_raw = {raw:?} must be finite"));
            }
            for (i, v) in raw.right_rotation_deg.iter().enumerate() {
                check_range(
                    &mut p,
                    &format!("rectify.sim_raw.right_rotation_deg[{i}]"),
                    *v,
                    -5.0,
                    5.0,
                );
            }
        }
        p
    }
}

impl CaptureConfig {
    /// The scenario file the sim source renders: the launcher's `FREESPACE_SCENARIO`, else
    /// `sim.scenario` resolved against `sim.scenarios_dir` next to the config file.
    pub fn scenario_path(&self, config_path: &Path) -> PathBuf {
        if let Ok(p) = std::env::var(ipc_types::ENV_SCENARIO) {
            return PathBuf::from(p);
        }
        let base = config_path.parent().unwrap_or(Path::new("."));
        resolve_scenario(&self.sim.scenario, &base.join(&self.sim.scenarios_dir))
    }
}

/// A source of rectified stereo pairs.
enum Source {
    Sim {
        renderer: Box<Renderer>,
        scenario: Box<Scenario>,
        /// the depths and image copy of the motion blur, allocated once
        scratch: Box<RenderScratch>,
    },
    Dir {
        source: DirSource,
        finished: bool,
    },
    #[cfg(feature = "v4l2")]
    V4l2(crate::v4l2::V4l2Source),
}

/// Rectification of a raw source: the remap tables and the raw images they read.
struct Rectification {
    rectifier: StereoRectifier,
    raw_left: Vec<u8>,
    raw_right: Vec<u8>,
    geometry: StereoGeometry,
}

impl Rectification {
    fn new(cal: &StereoCalibration, camera: &CameraConfig, origin: &str) -> anyhow::Result<Self> {
        let (w, h) = (cal.left.width_px, cal.left.height_px);
        if (w, h) != (camera.width_px, camera.height_px) {
            anyhow::bail!(
                "{origin}: the calibration is for {w}x{h} images, but [capture.camera] says {}x{}",
                camera.width_px,
                camera.height_px
            );
        }
        let rectifier = StereoRectifier::new(cal)?;
        let (fx, fy, cx, cy, baseline) = cal.rectified_geometry();
        let n = w as usize * h as usize * 3;
        Ok(Self {
            rectifier,
            raw_left: vec![0; n],
            raw_right: vec![0; n],
            geometry: StereoGeometry {
                fx_px: fx as f32,
                fy_px: fy as f32,
                cx_px: cx as f32,
                cy_px: cy as f32,
                baseline_m: baseline as f32,
                reserved: 0,
            },
        })
    }
}

/// What filling one frame gave.
enum Fill {
    /// the buffers hold a new pair
    Frame,
    /// nothing this time (end of replay, camera timeout, a bad file already reported)
    Skip,
}

impl Source {
    fn open(cfg: &CaptureConfig, config_path: &Path) -> anyhow::Result<Self> {
        match cfg.source {
            SourceKind::Sim => {
                let path = cfg.scenario_path(config_path);
                let scenario = load_scenario(&path)?;
                let mut renderer = Renderer::new(cfg.camera.model(), cfg.camera.mount())?;
                if let Some(raw) = &cfg.rectify.sim_raw {
                    let [k1, k2, p1, p2, k3] = raw.distortion;
                    let lens = LensModel { k1, k2, p1, p2, k3 };
                    renderer = renderer.with_raw_optics(RawOptics {
                        left_lens: lens,
                        right_lens: lens,
                        right_rotation_rad: raw.right_rotation_deg.map(f64::to_radians),
                    })?;
                }
                let look = scenario.look();
                tracing::info!(
                    scenario = %path.display(),
                    look = look.preset.as_str(),
                    "sim source ready"
                );
                Ok(Self::Sim {
                    scratch: Box::new(RenderScratch::new(renderer.camera())),
                    renderer: Box::new(renderer),
                    scenario: Box::new(scenario),
                })
            }
            SourceKind::Dir => {
                let d = cfg.dir.as_ref().context("source = \"dir\" needs [capture.dir]")?;
                let base = config_path.parent().unwrap_or(Path::new("."));
                let source = DirSource::open(&DirSourceConfig {
                    path: base.join(&d.path),
                    left_pattern: d.left_pattern.clone(),
                    right_pattern: d.right_pattern.clone(),
                    first_index: d.first_index,
                    loop_playback: d.loop_playback,
                })?;
                let (w, h) = source.frame_size();
                if (w, h) != (cfg.camera.width_px, cfg.camera.height_px) {
                    anyhow::bail!(
                        "the images in {} are {w}x{h}, but [capture.camera] says {}x{}",
                        d.path.display(),
                        cfg.camera.width_px,
                        cfg.camera.height_px
                    );
                }
                Ok(Self::Dir {
                    source,
                    finished: false,
                })
            }
            #[cfg(feature = "v4l2")]
            SourceKind::V4l2 => {
                let v = cfg.v4l2.as_ref().context("source = \"v4l2\" needs [capture.v4l2]")?;
                let source = crate::v4l2::V4l2Source::open(&crate::v4l2::V4l2Config {
                    device: v.device.clone(),
                    width_px: cfg.camera.width_px,
                    height_px: cfg.camera.height_px,
                    fps: cfg.fps.round() as u32,
                    pixel_format: crate::v4l2::V4l2PixelFormat::Yuyv,
                    buffers: v.buffers,
                })?;
                Ok(Self::V4l2(source))
            }
            #[cfg(not(feature = "v4l2"))]
            SourceKind::V4l2 => anyhow::bail!(
                "source = \"v4l2\": this build has no V4L2 support (build with --features capture/v4l2)"
            ),
        }
    }

    fn fill(
        &mut self,
        frame: &FrameInput,
        left: &mut [u8],
        right: &mut [u8],
        beat: &dyn Fn(),
    ) -> Fill {
        match self {
            Self::Sim {
                renderer,
                scenario,
                scratch,
            } => {
                // In strips, with a heartbeat between them: a frame that takes long on a
                // busy machine is work, not a hang. Then the look's motion blur and noise
                // on the whole frame.
                let height = renderer.camera().height_px as usize;
                let strip = height.div_ceil(RENDER_STRIPS);
                for start in (0..height).step_by(strip.max(1)) {
                    let rows = start..(start + strip).min(height);
                    if let Err(e) = renderer
                        .render_rows_into_scratch(scenario, frame, rows, left, right, scratch)
                    {
                        tracing::error!(error = %e, "render failed; frame dropped");
                        return Fill::Skip;
                    }
                    beat();
                }
                if let Err(e) = renderer.finish_frame(scenario, frame, left, right, scratch) {
                    tracing::error!(error = %e, "camera effects failed; frame dropped");
                    return Fill::Skip;
                }
                Fill::Frame
            }
            Self::Dir { source, finished } => {
                if *finished {
                    return Fill::Skip;
                }
                match source.next_into(left, right) {
                    Ok(Some(_)) => Fill::Frame,
                    Ok(None) => {
                        tracing::info!(
                            "replay finished: no more frames (the chair stops on stale frames)"
                        );
                        *finished = true;
                        Fill::Skip
                    }
                    Err(e) => {
                        tracing::error!(error = %e, "bad image pair skipped");
                        Fill::Skip
                    }
                }
            }
            #[cfg(feature = "v4l2")]
            Self::V4l2(source) => match source.next_into(left, right, 30) {
                Ok(Some(_)) => Fill::Frame,
                Ok(None) => Fill::Skip,
                Err(e) => {
                    tracing::error!(error = %e, "camera frame dropped");
                    Fill::Skip
                }
            },
        }
    }

    fn renders_pose(&self) -> bool {
        matches!(self, Self::Sim { .. })
    }

    /// Fills the rectified pair: straight into `left`/`right`, or through the raw buffers
    /// and the remap tables when the source is raw.
    fn fill_rectified(
        &mut self,
        rect: Option<&mut Rectification>,
        frame: &FrameInput,
        left: &mut [u8],
        right: &mut [u8],
        beat: &dyn Fn(),
    ) -> Fill {
        let Some(rect) = rect else {
            return self.fill(frame, left, right, beat);
        };
        match self.fill(frame, &mut rect.raw_left, &mut rect.raw_right, beat) {
            Fill::Frame => {
                match rect
                    .rectifier
                    .rectify_into(&rect.raw_left, &rect.raw_right, left, right)
                {
                    Ok(()) => Fill::Frame,
                    Err(e) => {
                        tracing::error!(error = %e, "rectification failed; frame dropped");
                        Fill::Skip
                    }
                }
            }
            Fill::Skip => Fill::Skip,
        }
    }
}

fn start_pose() -> anyhow::Result<Option<ChairPose>> {
    let Ok(text) = std::env::var(ENV_START_POSE) else {
        return Ok(None);
    };
    let v: Result<Vec<f64>, _> = text.split(',').map(|s| s.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => Ok(Some(ChairPose {
            x_m: v[0],
            y_m: v[1],
            yaw_rad: v[2],
        })),
        _ => {
            anyhow::bail!("{ENV_START_POSE} = {text:?} is not three finite numbers x_m,y_m,yaw_rad")
        }
    }
}

/// Runs capture until SIGTERM/SIGINT.
pub fn run(
    ctx: &mut ServiceContext,
    cfg: &CaptureConfig,
    config_path: &Path,
) -> anyhow::Result<()> {
    let mut source = Source::open(cfg, config_path)?;
    let mut rectification = match (&cfg.rectify.calibration, &source) {
        (Some(file), _) => {
            let base = config_path.parent().unwrap_or(Path::new("."));
            let path = base.join(file);
            let cal = load_stereo_calibration(&path)?;
            Some(Rectification::new(
                &cal,
                &cfg.camera,
                &path.display().to_string(),
            )?)
        }
        (None, Source::Sim { renderer, .. }) if cfg.rectify.sim_raw.is_some() => Some(
            Rectification::new(&renderer.calibration(), &cfg.camera, "the sim's raw rig")?,
        ),
        _ => None,
    };
    if rectification.is_some() {
        tracing::info!("raw source: every frame is rectified before it is published");
    }
    let start = match (start_pose()?, &source) {
        (Some(p), _) => p,
        (None, Source::Sim { scenario, .. }) => ChairPose {
            x_m: scenario.start.x_m,
            y_m: scenario.start.y_m,
            yaw_rad: scenario.start.yaw_rad,
        },
        (None, _) => ChairPose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
    };
    let run_start_ns = std::env::var(ENV_RUN_START_NS)
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or_else(monotonic_ns);

    let node = ctx.node();
    let frame_svc = open_slice_topic::<u8, StereoFrameHeader>(node, &STEREO_FRAME)?;
    let image_bytes = cfg.camera.width_px as usize * cfg.camera.height_px as usize * 3;
    let frame_bytes = 2 * image_bytes;
    let publisher = create_publisher_with_retry(node, || {
        frame_svc
            .publisher_builder()
            .initial_max_slice_len(frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(STEREO_FRAME.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", STEREO_FRAME.name))?;
    let state_svc = open_topic::<ChairState>(node, &CHAIR_STATE)?;
    let state_sub = state_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", CHAIR_STATE.name))?;

    let period_ns = (1.0e9 / cfg.fps) as u64;
    let geometry = rectification
        .as_ref()
        .map_or_else(|| cfg.camera.geometry(), |r| r.geometry);
    let mut pose = start;
    // the chair's applied motion (m/s, rad/s), for the look's motion blur
    let mut motion = (0.0, 0.0);
    let mut seq = 0u64;
    let mut next_frame_ns = monotonic_ns();
    let mut late_frames = 0u64;
    tracing::info!(
        width = cfg.camera.width_px,
        height = cfg.camera.height_px,
        fps = cfg.fps,
        frame_bytes,
        "capture running"
    );
    loop {
        let now = monotonic_ns();
        if now >= next_frame_ns {
            while let Ok(Some(sample)) = state_sub.receive() {
                match sample.validate() {
                    Ok(()) => {
                        pose = ChairPose {
                            x_m: sample.x_m,
                            y_m: sample.y_m,
                            yaw_rad: sample.yaw_rad,
                        };
                        motion = (
                            f64::from(sample.applied_speed_mps),
                            f64::from(sample.applied_yaw_rate_radps),
                        );
                    }
                    Err(e) => tracing::warn!(error = %e, "rejected chair/state"),
                }
            }
            ctx.beat(now);
            let stamp_ns = monotonic_ns();
            let t_s = stamp_ns.saturating_sub(run_start_ns) as f64 * 1e-9;
            match publisher.loan_slice_uninit(frame_bytes) {
                Ok(mut uninit) => {
                    // The source writes straight into shared memory. Zeroing first makes the
                    // bytes initialised (a memset, not a copy) so they can be handed out as
                    // `&mut [u8]` soundly.
                    let payload = uninit.payload_mut();
                    // SAFETY: `payload` is a valid, exclusively borrowed region of
                    // `frame_bytes` bytes; writing zeros initialises every byte.
                    unsafe { std::ptr::write_bytes(payload.as_mut_ptr(), 0, payload.len()) };
                    // SAFETY: every byte was initialised just above.
                    let mut sample = unsafe { uninit.assume_init() };
                    let (left, right) = sample.payload_mut().split_at_mut(image_bytes);
                    let beat = || ctx.beat(monotonic_ns());
                    let frame = FrameInput {
                        pose,
                        t_s,
                        speed_mps: motion.0,
                        yaw_rate_radps: motion.1,
                    };
                    match source.fill_rectified(rectification.as_mut(), &frame, left, right, &beat)
                    {
                        Fill::Frame => {
                            *sample.user_header_mut() = StereoFrameHeader {
                                header: Header::new(seq, stamp_ns, stamp_ns),
                                width_px: cfg.camera.width_px,
                                height_px: cfg.camera.height_px,
                                pixel_format: PIXEL_FORMAT_RGB8,
                                rectified: 1,
                                geometry,
                                has_pose: u32::from(source.renders_pose()),
                                pose_in_world: [
                                    pose.x_m as f32,
                                    pose.y_m as f32,
                                    pose.yaw_rad as f32,
                                ],
                            };
                            ctx.tamper(sample.user_header_mut());
                            match sample.send() {
                                Ok(_) => seq += 1,
                                Err(e) => tracing::error!(error = ?e, "frame not sent"),
                            }
                        }
                        Fill::Skip => drop(sample),
                    }
                }
                Err(e) => tracing::error!(error = ?e, "no sample to loan; frame dropped"),
            }
            next_frame_ns += period_ns;
            let after = monotonic_ns();
            if after > next_frame_ns + period_ns {
                late_frames += 1;
                if late_frames.is_power_of_two() {
                    tracing::warn!(
                        late_frames,
                        "capture cannot keep the frame rate; skipping ahead"
                    );
                }
                next_frame_ns = after;
            }
        }
        let wait_ns = next_frame_ns.saturating_sub(monotonic_ns());
        if !ctx.cycle(Duration::from_nanos(wait_ns)) {
            return Ok(());
        }
    }
}
