//! The stereo service: `stereo/frame` in, `stereo/disparity` out.
//!
//! The matcher reads the left and right images straight from the shared-memory sample and
//! writes the disparity straight into the loaned output sample (u16, 4 fractional bits,
//! 0xFFFF invalid), which carries the frame's geometry and its `source_stamp_ns`.

use std::time::Duration;

use iceoryx2::prelude::*;
use ipc_types::{
    DisparityFrameHeader, Header, StereoFrameHeader, DISPARITY_ENCODING_U16_Q4,
    DISPARITY_FRACTION_BITS, DISPARITY_INVALID, STALENESS_NS, STEREO_DISPARITY, STEREO_FRAME,
};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{monotonic_ns, open_slice_topic, ServiceContext, Throttle, Validate};

use crate::matcher::{MatcherConfig, StereoMatcher, FRACTION_BITS, INVALID_U16};

const _: () = assert!(FRACTION_BITS == DISPARITY_FRACTION_BITS);
const _: () = assert!(INVALID_U16 == DISPARITY_INVALID);

/// The `[stereo]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoConfig {
    /// the matcher (`[stereo.matcher]`); every field has a default
    #[serde(default)]
    pub matcher: MatcherConfig,
    /// frames older than this when they arrive are skipped, ms
    #[serde(default = "default_max_age_ms")]
    pub max_frame_age_ms: u64,
    /// catch-up limit, ms: a frame with newer ones queued behind it is still matched (in
    /// order) while it is at most this old, and skipped for the newer ones once older;
    /// 0 = always skip to the newest. At most `max_frame_age_ms`.
    #[serde(default = "default_catch_up_ms")]
    pub catch_up_max_age_ms: u64,
}

fn default_max_age_ms() -> u64 {
    STALENESS_NS / 1_000_000
}

fn default_catch_up_ms() -> u64 {
    DEFAULT_CATCH_UP_MAX_AGE_MS
}

/// Default of `[stereo] catch_up_max_age_ms`: a 100-300 ms scheduling gap of the host
/// leaves up to 9 frames of a 30 Hz camera queued; the ones younger than 200 ms are
/// matched in order once the service runs again (about 80 maps/s), the older ones skipped.
pub const DEFAULT_CATCH_UP_MAX_AGE_MS: u64 = 200;

/// What the service does with the oldest frame of its queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameAction {
    /// match it
    Match,
    /// older than `max_frame_age_ms`: never matched
    SkipStale,
    /// newer frames are queued and it is older than `catch_up_max_age_ms`: skipped for them
    SkipForNewer,
}

/// The queue policy: a frame older than `max_age_ns` is never matched; one with newer
/// frames queued behind it is matched while it is at most `catch_up_age_ns` old (catching
/// up on a backlog in order), else skipped for the newer ones; the newest queued frame is
/// matched while it is not stale. `age_ns`: now minus the frame's source stamp.
pub fn frame_action(
    age_ns: u64,
    newer_queued: bool,
    max_age_ns: u64,
    catch_up_age_ns: u64,
) -> FrameAction {
    if age_ns > max_age_ns {
        FrameAction::SkipStale
    } else if newer_queued && age_ns > catch_up_age_ns {
        FrameAction::SkipForNewer
    } else {
        FrameAction::Match
    }
}

impl Validate for StereoConfig {
    fn problems(&self) -> Vec<String> {
        let mut p: Vec<String> = self
            .matcher
            .validate()
            .into_iter()
            .map(|m| format!("matcher.{m}"))
            .collect();
        check_range(&mut p, "max_frame_age_ms", self.max_frame_age_ms, 10, 5000);
        if self.catch_up_max_age_ms > self.max_frame_age_ms {
            p.push(format!(
                "catch_up_max_age_ms = {} must be at most max_frame_age_ms = {}",
                self.catch_up_max_age_ms, self.max_frame_age_ms
            ));
        }
        p
    }
}

type DisparityPublisher =
    iceoryx2::port::publisher::Publisher<ipc::Service, [u16], DisparityFrameHeader>;

/// The matcher and the publisher of one stream size.
type Stage = (StereoMatcher, DisparityPublisher, (u32, u32));

/// Runs the stereo stage until SIGTERM/SIGINT.
pub fn run(ctx: &mut ServiceContext, cfg: &StereoConfig) -> anyhow::Result<()> {
    let node = ctx.node();
    let frame_svc = open_slice_topic::<u8, StereoFrameHeader>(node, &STEREO_FRAME)?;
    let frames = frame_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscribe {}: {e:?}", STEREO_FRAME.name))?;
    let disp_svc = open_slice_topic::<u16, DisparityFrameHeader>(node, &STEREO_DISPARITY)?;

    // Sized by the first valid frame: the publisher's `Static` segment holds exactly one
    // disparity map of that size.
    let mut stage: Option<Stage> = None;
    let max_age_ns = cfg.max_frame_age_ms * 1_000_000;
    let catch_up_ns = cfg.catch_up_max_age_ms * 1_000_000;
    let mut seq = 0u64;
    let mut bad_log = Throttle::default();
    let mut old_log = Throttle::default();
    let mut frames_in = 0u64;
    let mut skipped_newer = 0u64;
    let mut skipped_stale = 0u64;
    let mut last_loop_ns = monotonic_ns();
    loop {
        let sample = loop {
            match frames.receive() {
                Ok(Some(s)) => {
                    // Catch up on a backlog of young frames in order; skip the old ones
                    // for the newest (see `frame_action`).
                    let age_ns = s.user_header().header.source_age_ns(monotonic_ns());
                    let newer = frames.has_samples().unwrap_or(false);
                    let action = frame_action(age_ns, newer, max_age_ns, catch_up_ns);
                    if action == FrameAction::SkipForNewer {
                        skipped_newer += 1;
                        continue;
                    }
                    break Some(s);
                }
                Ok(None) => break None,
                Err(e) => {
                    tracing::warn!(error = ?e, "stereo/frame receive failed");
                    break None;
                }
            }
        };
        if let Some(sample) = sample {
            frames_in += 1;
            let now = monotonic_ns();
            let t_loop = last_loop_ns;
            let h = *sample.user_header();
            let payload = sample.payload();
            if let Err(e) = h.validate(payload.len()) {
                if let Some(held) = bad_log.ready(now) {
                    tracing::error!(error = %e, seq = h.header.seq, held, "rejected stereo frame");
                }
            } else if frame_action(h.header.source_age_ns(now), false, max_age_ns, catch_up_ns)
                == FrameAction::SkipStale
            {
                skipped_stale += 1;
                if let Some(held) = old_log.ready(now) {
                    tracing::warn!(
                        age_ms = h.header.source_age_ns(now) / 1_000_000,
                        held,
                        "skipped a stale stereo frame"
                    );
                }
            } else {
                let size = (h.width_px, h.height_px);
                if stage.as_ref().is_some_and(|(_, _, s)| *s != size) {
                    if let Some(held) = bad_log.ready(now) {
                        tracing::error!(
                            got = ?size,
                            expected = ?stage.as_ref().map(|s| s.2),
                            held,
                            "rejected a stereo frame of another size than the stream's"
                        );
                    }
                } else {
                    if stage.is_none() {
                        let matcher = StereoMatcher::new(cfg.matcher.clone(), size.0, size.1)?;
                        let n = size.0 as usize * size.1 as usize;
                        let publisher = create_publisher_with_retry(node, || {
                            disp_svc
                                .publisher_builder()
                                .initial_max_slice_len(n)
                                .allocation_strategy(AllocationStrategy::Static)
                                .max_loaned_samples(STEREO_DISPARITY.publisher_loaned)
                                .create()
                        })
                        .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", STEREO_DISPARITY.name))?;
                        tracing::info!(width = size.0, height = size.1, "stereo stream started");
                        stage = Some((matcher, publisher, size));
                        // set-up of the stream is work, not a hang
                        ctx.beat(monotonic_ns());
                    }
                    if let Some((matcher, publisher, _)) = stage.as_mut() {
                        let (left, right) = payload.split_at(h.image_bytes());
                        let n = size.0 as usize * size.1 as usize;
                        match publisher.loan_slice_uninit(n) {
                            Ok(mut uninit) => {
                                let out = uninit.payload_mut();
                                // SAFETY: `out` is an exclusively borrowed region of `n`
                                // u16 values; filling it makes every byte initialised.
                                unsafe { std::ptr::write_bytes(out.as_mut_ptr(), 0xff, out.len()) };
                                // SAFETY: initialised just above.
                                let mut out = unsafe { uninit.assume_init() };
                                let t_m0 = monotonic_ns();
                                let res = matcher.compute_u16_into(left, right, out.payload_mut());
                                let t_m1 = monotonic_ns();
                                match res {
                                    Ok(_) => {
                                        let mc = matcher.config();
                                        *out.user_header_mut() = DisparityFrameHeader {
                                            header: Header::new(
                                                seq,
                                                monotonic_ns(),
                                                h.header.source_stamp_ns,
                                            ),
                                            width_px: size.0,
                                            height_px: size.1,
                                            encoding: DISPARITY_ENCODING_U16_Q4,
                                            min_disparity_px: mc.min_disparity,
                                            num_disparities: mc.num_disparities,
                                            block_px: mc.block_size,
                                            geometry: h.geometry,
                                        };
                                        ctx.tamper(out.user_header_mut());
                                        let sent = out.send();
                                        let t_s = monotonic_ns();
                                        tracing::trace!(
                                            seq,
                                            age_ms = now.saturating_sub(h.header.source_stamp_ns)
                                                as f64
                                                / 1e6,
                                            idle_gap_ms = now.saturating_sub(t_loop) as f64 / 1e6,
                                            pre_ms = t_m0.saturating_sub(now) as f64 / 1e6,
                                            match_ms = t_m1.saturating_sub(t_m0) as f64 / 1e6,
                                            send_ms = t_s.saturating_sub(t_m1) as f64 / 1e6,
                                            "frame"
                                        );
                                        match sent {
                                            Ok(_) => seq += 1,
                                            Err(e) => {
                                                tracing::error!(error = ?e, "disparity not sent")
                                            }
                                        }
                                    }
                                    Err(e) => {
                                        tracing::error!(error = %e, "matching failed; frame dropped")
                                    }
                                }
                            }
                            Err(e) => tracing::error!(error = ?e, "no disparity sample to loan"),
                        }
                    }
                }
            }
            if frames_in.is_multiple_of(300) {
                tracing::debug!(
                    frames_in,
                    skipped_newer,
                    skipped_stale,
                    published = seq,
                    "stereo progress"
                );
            }
            drop(sample);
            if !ctx.cycle(Duration::ZERO) {
                break;
            }
            last_loop_ns = monotonic_ns();
            continue;
        }
        if !ctx.cycle(Duration::from_millis(2)) {
            break;
        }
        last_loop_ns = monotonic_ns();
    }
    // frames taken in, frames passed over for a newer one, stale frames, maps published:
    // what a rate benchmark needs to tell a skipped frame from a lost one
    tracing::debug!(
        frames_in,
        skipped_newer,
        skipped_stale,
        published = seq,
        "stereo stopping"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_stale_frame_is_never_matched() {
        for newer in [false, true] {
            for catch_up in [0, 200 * MS, 250 * MS] {
                assert_eq!(
                    frame_action(251 * MS, newer, 250 * MS, catch_up),
                    FrameAction::SkipStale
                );
                assert_eq!(
                    frame_action(u64::MAX, newer, 250 * MS, catch_up),
                    FrameAction::SkipStale
                );
            }
        }
        // the limit itself is still fresh
        assert_eq!(
            frame_action(250 * MS, false, 250 * MS, 200 * MS),
            FrameAction::Match
        );
    }

    #[test]
    fn a_young_backlog_is_caught_up_in_order_and_an_old_one_skipped() {
        use FrameAction::{Match, SkipForNewer};
        // (age, newer frames queued, catch-up age, expected)
        let cases = [
            // newer frames queued: matched up to the catch-up age, skipped beyond it
            (120 * MS, true, 200 * MS, Match),
            (200 * MS, true, 200 * MS, Match),
            (201 * MS, true, 200 * MS, SkipForNewer),
            // the newest frame of the queue is matched at any fresh age
            (240 * MS, false, 200 * MS, Match),
            // catch-up off: always skip to the newest, as before
            (MS, true, 0, SkipForNewer),
            (0, true, 0, Match),
        ];
        for (age, newer, catch_up, expected) in cases {
            assert_eq!(
                frame_action(age, newer, 250 * MS, catch_up),
                expected,
                "age {age} ns, newer queued {newer}, catch-up {catch_up} ns"
            );
        }
    }

    /// A 300 ms stall with a 30 Hz camera and an 8-deep queue: the policy, applied frame
    /// by frame at the service's pace, matches every queued frame that is still young and
    /// none that is stale.
    #[test]
    fn catching_up_after_a_stall_keeps_the_young_frames() {
        let period = 33 * MS;
        let match_ns = 12 * MS;
        // frames 0..=8 published during a stall that ends at t = 300 ms; the 8-deep queue
        // holds the newest 8 of them (frame 0 was overwritten)
        let mut queue: Vec<u64> = (1..=8).map(|i| i * period).collect();
        let mut now = 300 * MS;
        let (mut matched, mut skipped) = (Vec::new(), Vec::new());
        while let Some(stamp) = (!queue.is_empty()).then(|| queue.remove(0)) {
            match frame_action(now - stamp, !queue.is_empty(), 250 * MS, 200 * MS) {
                FrameAction::Match => {
                    matched.push(stamp / period);
                    now += match_ns;
                }
                FrameAction::SkipForNewer | FrameAction::SkipStale => skipped.push(stamp / period),
            }
        }
        // ages at take: frame 1 is 267 ms old (skipped), 2 is 234 ms (> 200: skipped for
        // the newer ones), 3 is 201 ms (skipped), 4 is 168 ms and every later one younger
        assert_eq!(skipped, vec![1, 2, 3]);
        assert_eq!(matched, vec![4, 5, 6, 7, 8]);
    }

    #[test]
    fn the_catch_up_age_must_not_exceed_the_frame_age_limit() {
        let parse = |text: &str| -> StereoConfig { toml::from_str(text).expect("parses") };
        let cfg = parse("max_frame_age_ms = 250");
        assert_eq!(cfg.catch_up_max_age_ms, DEFAULT_CATCH_UP_MAX_AGE_MS);
        assert!(cfg.problems().is_empty());
        let bad = parse("max_frame_age_ms = 150\ncatch_up_max_age_ms = 200");
        let problems = bad.problems();
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(
            problems[0].contains("catch_up_max_age_ms = 200"),
            "{problems:?}"
        );
        assert!(
            problems[0].contains("max_frame_age_ms = 150"),
            "{problems:?}"
        );
        assert!(parse("catch_up_max_age_ms = 0").problems().is_empty());
    }
}
