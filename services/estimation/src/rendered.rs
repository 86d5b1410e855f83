//! Rendered frames through the real perception code: the capture sim renders the stereo
//! pair from the chair's pose, the stereo matcher computes the disparity as on the wire
//! (u16 Q4) and the mapper builds the distance map. No processes and no IPC: the libraries
//! the services wrap, each with its default configuration unless given one.
//!
//! Used by the evaluation harness's rendered approaches ([`crate::eval::run_rendered_approaches`])
//! and by the workspace's approach tests (`tests/tests/approach.rs`).

use capture::render::{CameraModel, CameraMount, ChairPose, RenderError, Renderer};
use capture::scenario::Scenario;
use ipc_types::DistanceMap;
use mapping::{DisparitySearch, DisparityView, Mapper, MappingConfig, MappingError};
use stereo::matcher::{MatchError, MatcherConfig, StereoMatcher};

/// Errors of one stage of the rendered pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The renderer failed (its set-up or a frame).
    #[error("render: {0}")]
    Render(#[from] RenderError),
    /// The stereo matcher failed.
    #[error("stereo matcher: {0}")]
    Match(#[from] MatchError),
    /// The mapper failed.
    #[error("mapping: {0}")]
    Mapping(#[from] MappingError),
}

/// Renderer, matcher and mapper with their frame buffers (allocated once).
#[derive(Debug)]
pub struct RenderedPipeline {
    renderer: Renderer,
    matcher: StereoMatcher,
    mapper: Mapper,
    left: Vec<u8>,
    right: Vec<u8>,
    q4: Vec<u16>,
}

impl RenderedPipeline {
    /// The default camera and mount, matcher and mapping configurations.
    pub fn new() -> Result<Self, PipelineError> {
        Self::with_configs(
            CameraModel::default(),
            CameraMount::default(),
            MatcherConfig::default(),
            MappingConfig::default(),
        )
    }

    /// The given camera, mount and stage configurations.
    pub fn with_configs(
        camera: CameraModel,
        mount: CameraMount,
        matcher: MatcherConfig,
        mapping: MappingConfig,
    ) -> Result<Self, PipelineError> {
        let (w, h) = (camera.width_px, camera.height_px);
        let n = camera.pixel_count();
        Ok(Self {
            renderer: Renderer::new(camera, mount)?,
            matcher: StereoMatcher::new(matcher, w, h)?,
            mapper: Mapper::new(mapping, w, h)?,
            left: vec![0; n * 3],
            right: vec![0; n * 3],
            q4: vec![0; n],
        })
    }

    /// The camera model frames are rendered with.
    pub fn camera(&self) -> &CameraModel {
        self.renderer.camera()
    }

    /// Renders, matches and maps one frame of `scenario` at time `t_s` with the chair at
    /// `pose` into `map` (the header is left to the caller).
    pub fn frame_into(
        &mut self,
        scenario: &Scenario,
        pose: ChairPose,
        t_s: f64,
        map: &mut DistanceMap,
    ) -> Result<(), PipelineError> {
        self.renderer
            .render_into(scenario, pose, t_s, &mut self.left, &mut self.right)?;
        self.matcher
            .compute_u16_into(&self.left, &self.right, &mut self.q4)?;
        let c = *self.renderer.camera();
        let mc = self.matcher.config();
        let search = DisparitySearch {
            min_disparity_px: mc.min_disparity,
            num_disparities: mc.num_disparities,
            block_px: mc.block_size,
        };
        self.mapper.process_into(
            DisparityView::q4(&self.q4, c.width_px, c.height_px, c.stereo_geometry())
                .with_search(search),
            map,
        )?;
        Ok(())
    }

    /// As [`RenderedPipeline::frame_into`] at time 0 with the chair at `x_m` on the x axis
    /// facing +x, into a new map.
    pub fn frame_at_x(
        &mut self,
        scenario: &Scenario,
        x_m: f64,
    ) -> Result<DistanceMap, PipelineError> {
        let mut map = DistanceMap::default();
        let pose = ChairPose {
            x_m,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        self.frame_into(scenario, pose, 0.0, &mut map)?;
        Ok(map)
    }
}
