//! The mapping service: `stereo/disparity` in, `map/distance` out, with the frame's
//! `source_stamp_ns` carried through. Bad or stale maps are rejected with a clear error.

use std::time::Duration;

use ipc_types::{
    DisparityFrameHeader, DistanceMap, Header, MAP_DISTANCE, STALENESS_NS, STEREO_DISPARITY,
};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{
    monotonic_ns, open_slice_topic, open_topic, ServiceContext, Throttle, Validate,
};

use crate::{DisparitySearch, DisparityView, Mapper, MappingConfig};

/// The `[mapping]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingServiceConfig {
    /// the mapping stage (`[mapping.map]`); every field has a default
    #[serde(default)]
    pub map: MappingConfig,
    /// disparity maps whose source frame is older than this are skipped, ms
    #[serde(default = "default_max_age_ms")]
    pub max_frame_age_ms: u64,
}

fn default_max_age_ms() -> u64 {
    STALENESS_NS / 1_000_000
}

impl Validate for MappingServiceConfig {
    fn problems(&self) -> Vec<String> {
        let mut p: Vec<String> = self
            .map
            .validate()
            .into_iter()
            .map(|m| format!("map.{m}"))
            .collect();
        check_range(&mut p, "max_frame_age_ms", self.max_frame_age_ms, 10, 5000);
        p
    }
}

/// Runs the mapping stage until SIGTERM/SIGINT.
pub fn run(ctx: &mut ServiceContext, cfg: &MappingServiceConfig) -> anyhow::Result<()> {
    let node = ctx.node();
    let disp_svc = open_slice_topic::<u16, DisparityFrameHeader>(node, &STEREO_DISPARITY)?;
    let disparities = disp_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", STEREO_DISPARITY.name))?;
    let map_svc = open_topic::<DistanceMap>(node, &MAP_DISTANCE)?;
    let publisher = create_publisher_with_retry(node, || {
        map_svc
            .publisher_builder()
            .max_loaned_samples(MAP_DISTANCE.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", MAP_DISTANCE.name))?;

    let max_age_ns = cfg.max_frame_age_ms * 1_000_000;
    let mut mapper: Option<Mapper> = None;
    let mut seq = 0u64;
    let mut error_log = Throttle::default();
    loop {
        let sample = loop {
            match disparities.receive() {
                Ok(Some(s)) if disparities.has_samples().unwrap_or(false) => drop(s),
                Ok(Some(s)) => break Some(s),
                Ok(None) => break None,
                Err(e) => {
                    tracing::warn!(error = ?e, "stereo/disparity receive failed");
                    break None;
                }
            }
        };
        let Some(sample) = sample else {
            if !ctx.cycle(Duration::from_millis(2)) {
                return Ok(());
            }
            continue;
        };
        let now = monotonic_ns();
        let h = *sample.user_header();
        let problem = if let Err(e) = h.validate(sample.payload().len()) {
            Some(format!("rejected disparity map: {e}"))
        } else if h.header.source_age_ns(now) > max_age_ns {
            Some(format!(
                "skipped a stale disparity map: its frame is {} ms old",
                h.header.source_age_ns(now) / 1_000_000
            ))
        } else {
            None
        };
        match problem {
            Some(text) => {
                if let Some(held) = error_log.ready(now) {
                    tracing::error!(held, "{text}");
                }
            }
            None => {
                if mapper
                    .as_ref()
                    .is_none_or(|m| (m.width_px(), m.height_px()) != (h.width_px, h.height_px))
                {
                    let mut m = Mapper::new(cfg.map.clone(), h.width_px, h.height_px)?;
                    // the service publishes the distance map only, never the points
                    m.set_keep_points(false);
                    mapper = Some(m);
                    tracing::info!(
                        width = h.width_px,
                        height = h.height_px,
                        "mapping stream started"
                    );
                    // set-up of the stream is work, not a hang
                    ctx.beat(monotonic_ns());
                }
                if let (Some(m), Ok(out)) = (mapper.as_mut(), publisher.loan()) {
                    let mut out = out;
                    let view =
                        DisparityView::q4(sample.payload(), h.width_px, h.height_px, h.geometry)
                            .with_search(DisparitySearch::from_header(&h));
                    match m.process_into(view, &mut out) {
                        Ok(_) => {
                            out.header = Header::new(seq, monotonic_ns(), h.header.source_stamp_ns);
                            ctx.tamper(&mut *out);
                            match out.send() {
                                Ok(_) => seq += 1,
                                Err(e) => tracing::error!(error = ?e, "distance map not sent"),
                            }
                        }
                        Err(e) => tracing::error!(error = %e, "mapping failed; frame dropped"),
                    }
                }
            }
        }
        drop(sample);
        if !ctx.cycle(Duration::ZERO) {
            return Ok(());
        }
    }
}
