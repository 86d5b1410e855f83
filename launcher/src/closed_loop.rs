//! What `freespace run` measures of the closed loop, from the message stamps (no IPC here):
//! end-to-end latency (capture stamp to the chair state that applied the command derived
//! from that frame) with its split over the stages, the pipeline's frame rate, the frames
//! the stereo stage dropped, and the time series written by `--out`.
//!
//! Stages, for each frame whose command reached the actuator (every stamp is
//! CLOCK_MONOTONIC): capture = the frame seen by the launcher - the frame's stamp (render
//! and publish, plus up to one launcher tick); stereo = the disparity's stamp - that;
//! mapping = the map's stamp - the disparity's; estimation = the drive command's stamp -
//! the map's; actuation = the chair state's stamp - the command's. They add up to the end
//! to end latency.

use std::collections::VecDeque;

use serde::Serialize;

/// How long a frame may wait for its disparity before it counts as dropped, ns.
pub const DROP_AFTER_NS: u64 = 1_000_000_000;
/// Stamps remembered per topic for matching.
const KEEP: usize = 128;

/// p50 / p99 of a set of durations, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// samples
    pub count: usize,
    /// median, ms
    pub p50_ms: f64,
    /// 99th percentile, ms
    pub p99_ms: f64,
    /// largest, ms
    pub max_ms: f64,
}

/// The nearest-rank percentiles of `samples_ms` (None when empty).
pub fn percentiles(samples_ms: &[f64]) -> Option<Percentiles> {
    if samples_ms.is_empty() {
        return None;
    }
    let mut v = samples_ms.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Some(Percentiles {
        count: v.len(),
        p50_ms: rank(0.50),
        p99_ms: rank(0.99),
        max_ms: v[v.len() - 1],
    })
}

/// The stage names, in pipeline order.
pub const STAGES: [&str; 5] = ["capture", "stereo", "mapping", "estimation", "actuation"];

/// Latency figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatencyReport {
    /// capture stamp to the command applied at the actuator
    pub end_to_end: Option<Percentiles>,
    /// per stage, in [`STAGES`] order (only frames seen at every stage)
    pub stages: Vec<(String, Option<Percentiles>)>,
}

/// Frame-rate figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RateReport {
    /// frames the launcher saw on stereo/frame
    pub frames: u64,
    /// disparity maps seen on stereo/disparity
    pub disparities: u64,
    /// mean disparity rate between the first and the last map, Hz
    pub disparity_rate_hz: Option<f64>,
    /// frames that never got a disparity map (within [`DROP_AFTER_NS`]); frames still in
    /// flight when the run was decided are not counted (see [`LoopStats::freeze`])
    pub stereo_drops: u64,
    /// run time of each dropped frame's capture stamp, s (the first [`KEEP_DROP_TIMES`])
    pub stereo_drop_times_s: Vec<f64>,
    /// frames the launcher itself missed (gaps in stereo/frame's seq; not stereo drops)
    pub frames_unseen: u64,
    /// frames published before the one the stereo stage's first map is of (the stereo
    /// service was still starting and never received them; not drops, unless older than
    /// [`DROP_AFTER_NS`] by then)
    pub frames_before_stereo_start: u64,
}

/// What the camera saw over a run: per disparity map its density (valid pixels), per
/// distance map the share of the grid in view that is unknown.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SeenReport {
    /// disparity maps counted
    pub disparities: u64,
    /// mean share of valid pixels per disparity map
    pub density_mean: Option<f64>,
    /// the lowest share of one map
    pub density_min: Option<f64>,
    /// distance maps counted
    pub maps: u64,
    /// mean share of the grid in view that is unknown, per distance map
    pub unknown_share_mean: Option<f64>,
    /// the highest share of one map
    pub unknown_share_max: Option<f64>,
}

/// Sums for [`SeenReport`].
#[derive(Debug, Default)]
struct SeenSums {
    density: (u64, f64, f64),
    unknown: (u64, f64, f64),
}

impl SeenSums {
    fn add(acc: &mut (u64, f64, f64), v: f64, keep_max: bool) {
        if acc.0 == 0 {
            acc.2 = v;
        } else if keep_max {
            acc.2 = acc.2.max(v);
        } else {
            acc.2 = acc.2.min(v);
        }
        acc.0 += 1;
        acc.1 += v;
    }
}

/// The share of valid pixels of a Q4 disparity map.
pub fn q4_density(q4: &[u16]) -> Option<f64> {
    let valid = q4
        .iter()
        .filter(|&&c| c != ipc_types::DISPARITY_INVALID)
        .count();
    (!q4.is_empty()).then(|| valid as f64 / q4.len() as f64)
}

/// One frame's end-to-end sample (`latency.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencySample {
    /// the frame's capture stamp, CLOCK_MONOTONIC ns
    pub source_stamp_ns: u64,
    /// capture stamp to the chair state that applied its command, ms
    pub end_to_end_ms: f64,
    /// per stage, in [`STAGES`] order, ms (None: a stage's message was not seen)
    pub stages_ms: Option<[f64; 5]>,
}

/// Collects stamps and computes the figures.
#[derive(Debug, Default)]
pub struct LoopStats {
    /// (source stamp, seen by the launcher), frames still waiting for a disparity
    pending_frames: VecDeque<(u64, u64)>,
    /// (source stamp, seen) of matched frames
    frames: VecDeque<(u64, u64)>,
    disparities: VecDeque<(u64, u64)>,
    maps: VecDeque<(u64, u64)>,
    /// (seq, stamp, source stamp)
    drives: VecDeque<(u64, u64, u64)>,
    last_frame_seq: Option<u64>,
    last_applied_source_ns: u64,
    frame_count: u64,
    disparity_count: u64,
    first_disparity_ns: Option<u64>,
    last_disparity_ns: u64,
    drops: u64,
    /// capture stamps of the dropped frames (the first [`KEEP_DROP_TIMES`])
    drop_stamps_ns: Vec<u64>,
    /// the run's start, CLOCK_MONOTONIC ns (drop times are given from it)
    run_start_ns: u64,
    /// set when the run is decided: no new frames are counted, nor are frames in flight
    frozen: bool,
    /// frames before the one the stereo service's first map is of
    before_start: u64,
    unseen: u64,
    /// every end-to-end sample in order, with its stage split when every stage was seen
    samples: Vec<LatencySample>,
    /// disparity stamps of the last second, for the status line
    recent_disparities: VecDeque<u64>,
    /// end-to-end samples of the last second
    recent_end_to_end: VecDeque<(u64, f64)>,
    seen: SeenSums,
}

fn push_bounded<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == KEEP {
        q.pop_front();
    }
    q.push_back(v);
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// How many drop times a report keeps.
pub const KEEP_DROP_TIMES: usize = 1000;

impl LoopStats {
    /// Empty statistics of a run that started at `run_start_ns` (CLOCK_MONOTONIC).
    pub fn new(run_start_ns: u64) -> Self {
        Self {
            run_start_ns,
            ..Self::default()
        }
    }

    /// The run is decided (the launcher is stopping the services): from now on frames are
    /// not counted, and a frame still waiting for its disparity is in flight, not dropped.
    pub fn freeze(&mut self) {
        self.frozen = true;
    }

    fn dropped(&mut self, stamp_ns: u64) {
        self.drops += 1;
        if self.drop_stamps_ns.len() < KEEP_DROP_TIMES {
            self.drop_stamps_ns.push(stamp_ns);
        }
    }

    /// A stereo/frame seen at `seen_ns`.
    pub fn frame(&mut self, seq: u64, stamp_ns: u64, seen_ns: u64) {
        if self.frozen {
            return;
        }
        if let Some(last) = self.last_frame_seq {
            if seq > last + 1 {
                self.unseen += seq - last - 1;
            }
        }
        self.last_frame_seq = Some(seq);
        self.frame_count += 1;
        push_bounded(&mut self.pending_frames, (stamp_ns, seen_ns));
    }

    /// A stereo/disparity map.
    pub fn disparity(&mut self, stamp_ns: u64, source_stamp_ns: u64) {
        self.disparity_count += 1;
        let first = self.first_disparity_ns.is_none();
        self.first_disparity_ns.get_or_insert(stamp_ns);
        self.last_disparity_ns = stamp_ns;
        push_bounded(&mut self.disparities, (source_stamp_ns, stamp_ns));
        if let Some(i) = self
            .pending_frames
            .iter()
            .position(|(s, _)| *s == source_stamp_ns)
        {
            // frames before it that are still pending were skipped by stereo, or, before its
            // first map, published while it was starting
            for _ in 0..i {
                if let Some((stamp, _)) = self.pending_frames.pop_front() {
                    if first {
                        self.before_start += 1;
                    } else {
                        self.dropped(stamp);
                    }
                }
            }
            if let Some(f) = self.pending_frames.pop_front() {
                push_bounded(&mut self.frames, f);
            }
        }
        self.recent_disparities.push_back(stamp_ns);
    }

    /// A map/distance message.
    pub fn map(&mut self, stamp_ns: u64, source_stamp_ns: u64) {
        push_bounded(&mut self.maps, (source_stamp_ns, stamp_ns));
    }

    /// A control/drive command.
    pub fn drive(&mut self, seq: u64, stamp_ns: u64, source_stamp_ns: u64) {
        push_bounded(&mut self.drives, (seq, stamp_ns, source_stamp_ns));
    }

    /// A chair/state: the first state that applies a command from a new frame gives one
    /// end-to-end sample (and a stage split, when every stage's message was seen).
    pub fn chair_state(&mut self, stamp_ns: u64, source_stamp_ns: u64, applied_seq: u64) {
        if source_stamp_ns == 0
            || source_stamp_ns <= self.last_applied_source_ns
            || stamp_ns < source_stamp_ns
        {
            return;
        }
        self.last_applied_source_ns = source_stamp_ns;
        let e2e = ms(stamp_ns - source_stamp_ns);
        self.recent_end_to_end.push_back((stamp_ns, e2e));
        let find = |q: &VecDeque<(u64, u64)>| {
            q.iter()
                .rev()
                .find(|(s, _)| *s == source_stamp_ns)
                .map(|x| x.1)
        };
        let frame_seen = find(&self.frames);
        let disparity = find(&self.disparities);
        let map = find(&self.maps);
        // the command the actuator applied, or (a commanded stop is acted on, not applied,
        // so `applied_seq` stays at the last drive) the first command made from this frame
        let drive = self
            .drives
            .iter()
            .rev()
            .find(|(seq, _, src)| *seq == applied_seq && *src == source_stamp_ns)
            .or_else(|| {
                self.drives
                    .iter()
                    .find(|(_, _, src)| *src == source_stamp_ns)
            })
            .map(|x| x.1);
        let mut stages_ms = None;
        if let (Some(f), Some(d), Some(m), Some(c)) = (frame_seen, disparity, map, drive) {
            let points = [source_stamp_ns, f, d, m, c, stamp_ns];
            if points.windows(2).all(|w| w[0] <= w[1]) {
                let mut split = [0.0; 5];
                for (i, w) in points.windows(2).enumerate() {
                    split[i] = ms(w[1] - w[0]);
                }
                stages_ms = Some(split);
            }
        }
        self.samples.push(LatencySample {
            source_stamp_ns,
            end_to_end_ms: e2e,
            stages_ms,
        });
    }

    /// The samples as CSV: scenario time of the capture stamp (from `run_start_ns`), end to
    /// end and the stage split, ms (empty cells where a stage was not seen).
    pub fn latency_csv(&self, run_start_ns: u64) -> String {
        let mut out = String::from("t_s,end_to_end_ms");
        for s in STAGES {
            out.push_str(&format!(",{s}_ms"));
        }
        out.push('\n');
        for s in &self.samples {
            let t_s = s.source_stamp_ns.saturating_sub(run_start_ns) as f64 * 1e-9;
            out.push_str(&format!("{t_s:.3},{:.2}", s.end_to_end_ms));
            match s.stages_ms {
                Some(split) => split.iter().for_each(|v| out.push_str(&format!(",{v:.2}"))),
                None => out.push_str(&",".repeat(STAGES.len())),
            }
            out.push('\n');
        }
        out
    }

    /// Frames older than [`DROP_AFTER_NS`] without a disparity count as dropped.
    pub fn expire(&mut self, now_ns: u64) {
        while let Some(&(stamp, seen)) = self.pending_frames.front() {
            if self.frozen || now_ns.saturating_sub(seen) < DROP_AFTER_NS {
                break;
            }
            self.pending_frames.pop_front();
            self.dropped(stamp);
        }
        while self
            .recent_disparities
            .front()
            .is_some_and(|&s| now_ns.saturating_sub(s) > 1_000_000_000)
        {
            self.recent_disparities.pop_front();
        }
        while self
            .recent_end_to_end
            .front()
            .is_some_and(|&(s, _)| now_ns.saturating_sub(s) > 1_000_000_000)
        {
            self.recent_end_to_end.pop_front();
        }
    }

    /// Disparity maps in the last second (call [`LoopStats::expire`] first).
    pub fn recent_rate_hz(&self) -> usize {
        self.recent_disparities.len()
    }

    /// The median end-to-end latency of the last second, ms.
    pub fn recent_end_to_end_ms(&self) -> Option<f64> {
        let v: Vec<f64> = self.recent_end_to_end.iter().map(|x| x.1).collect();
        percentiles(&v).map(|p| p.p50_ms)
    }

    /// The latency figures so far.
    pub fn latency(&self) -> LatencyReport {
        let end_to_end: Vec<f64> = self.samples.iter().map(|s| s.end_to_end_ms).collect();
        let splits: Vec<[f64; 5]> = self.samples.iter().filter_map(|s| s.stages_ms).collect();
        LatencyReport {
            end_to_end: percentiles(&end_to_end),
            stages: STAGES
                .iter()
                .enumerate()
                .map(|(i, name)| {
                    let v: Vec<f64> = splits.iter().map(|split| split[i]).collect();
                    (name.to_string(), percentiles(&v))
                })
                .collect(),
        }
    }

    /// One disparity map's density (share of valid pixels).
    pub fn disparity_density(&mut self, density: f64) {
        if !self.frozen && density.is_finite() {
            SeenSums::add(&mut self.seen.density, density, false);
        }
    }

    /// One distance map's unknown share ([`ipc_types::DistanceMap::unknown_share`]).
    pub fn map_unknown_share(&mut self, share: f64) {
        if !self.frozen && share.is_finite() {
            SeenSums::add(&mut self.seen.unknown, share, true);
        }
    }

    /// What the camera saw so far.
    pub fn seen(&self) -> SeenReport {
        let (dn, ds, dmin) = self.seen.density;
        let (un, us, umax) = self.seen.unknown;
        SeenReport {
            disparities: dn,
            density_mean: (dn > 0).then(|| ds / dn as f64),
            density_min: (dn > 0).then_some(dmin),
            maps: un,
            unknown_share_mean: (un > 0).then(|| us / un as f64),
            unknown_share_max: (un > 0).then_some(umax),
        }
    }

    /// The frame-rate figures so far.
    pub fn rates(&self) -> RateReport {
        let span_ns = self
            .first_disparity_ns
            .map_or(0, |f| self.last_disparity_ns.saturating_sub(f));
        RateReport {
            frames: self.frame_count,
            disparities: self.disparity_count,
            disparity_rate_hz: (span_ns > 0 && self.disparity_count > 1)
                .then(|| (self.disparity_count - 1) as f64 / (span_ns as f64 * 1e-9)),
            stereo_drops: self.drops,
            stereo_drop_times_s: self
                .drop_stamps_ns
                .iter()
                .map(|&t| t.saturating_sub(self.run_start_ns) as f64 * 1e-9)
                .collect(),
            frames_unseen: self.unseen,
            frames_before_stereo_start: self.before_start,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn what_was_seen_is_averaged_and_bounded() {
        let mut s = LoopStats::new(0);
        assert_eq!(s.seen().density_mean, None);
        for d in [0.9, 0.5, 0.7] {
            s.disparity_density(d);
        }
        for u in [0.1, 0.3] {
            s.map_unknown_share(u);
        }
        let seen = s.seen();
        assert_eq!(seen.disparities, 3);
        assert!((seen.density_mean.unwrap() - 0.7).abs() < 1e-12);
        assert_eq!(seen.density_min, Some(0.5));
        assert!((seen.unknown_share_mean.unwrap() - 0.2).abs() < 1e-12);
        assert_eq!(seen.unknown_share_max, Some(0.3));
        assert_eq!(
            q4_density(&[0, ipc_types::DISPARITY_INVALID, 5, 7]),
            Some(0.75)
        );
        assert_eq!(q4_density(&[]), None);
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let p = percentiles(&v).unwrap();
        assert_eq!(
            (p.count, p.p50_ms, p.p99_ms, p.max_ms),
            (100, 50.0, 99.0, 100.0)
        );
        assert_eq!(percentiles(&[7.0]).unwrap().p99_ms, 7.0);
        assert!(percentiles(&[]).is_none());
    }

    #[test]
    fn a_commanded_stop_is_split_too_and_every_sample_is_in_the_csv() {
        let mut s = LoopStats::default();
        let t0 = 1_000 * MS;
        s.frame(0, t0, t0 + 40 * MS);
        s.disparity(t0 + 48 * MS, t0);
        s.map(t0 + 53 * MS, t0);
        // a stop: the actuator acts on it but applies nothing, so its state still names the
        // last applied command (3) while carrying this frame's stamp
        s.drive(9, t0 + 54 * MS, t0);
        s.drive(10, t0 + 104 * MS, t0); // the hold's repeat of it
        s.chair_state(t0 + 55 * MS, t0, 3);
        let lat = s.latency();
        let stages: Vec<f64> = lat.stages.iter().map(|(_, p)| p.unwrap().p50_ms).collect();
        assert_eq!(stages, vec![40.0, 8.0, 5.0, 1.0, 1.0]);
        let csv = s.latency_csv(t0 - 500 * MS);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines,
            vec![
                "t_s,end_to_end_ms,capture_ms,stereo_ms,mapping_ms,estimation_ms,actuation_ms",
                "0.500,55.00,40.00,8.00,5.00,1.00,1.00",
            ]
        );
        // a sample without its stage messages has empty cells
        s.chair_state(t0 + 200 * MS, t0 + 100 * MS, 3);
        assert!(s.latency_csv(t0).ends_with("0.100,100.00,,,,,\n"));
    }

    #[test]
    fn stages_add_up_to_end_to_end_and_drops_are_counted() {
        let mut s = LoopStats::default();
        let t0 = 1_000 * MS;
        // frame 0: through every stage
        s.frame(0, t0, t0 + 20 * MS);
        s.disparity(t0 + 50 * MS, t0);
        s.map(t0 + 60 * MS, t0);
        s.drive(7, t0 + 62 * MS, t0);
        s.chair_state(t0 + 70 * MS, t0, 7);
        // a repeat of the same command is no new sample
        s.chair_state(t0 + 80 * MS, t0, 7);
        // frames 1 and 2: stereo skips 1, takes 2
        let t1 = t0 + 66 * MS;
        let t2 = t0 + 133 * MS;
        s.frame(1, t1, t1 + 20 * MS);
        s.frame(2, t2, t2 + 20 * MS);
        s.disparity(t2 + 40 * MS, t2);
        // frame 5 after a gap the launcher missed (3, 4)
        s.frame(5, t0 + 333 * MS, t0 + 350 * MS);
        s.expire(t0 + 2_000 * MS);
        let lat = s.latency();
        let e2e = lat.end_to_end.unwrap();
        assert_eq!((e2e.count, e2e.p50_ms), (1, 70.0));
        let stages: Vec<f64> = lat.stages.iter().map(|(_, p)| p.unwrap().p50_ms).collect();
        assert_eq!(stages, vec![20.0, 30.0, 10.0, 2.0, 8.0]);
        let r = s.rates();
        assert_eq!(
            (r.frames, r.disparities, r.stereo_drops, r.frames_unseen),
            (4, 2, 2, 2)
        );
        // frame 1 skipped, frame 5 expired: their capture stamps, as run time
        let ms_of = |t: &[f64]| t.iter().map(|t| (t * 1e3).round()).collect::<Vec<_>>();
        assert_eq!(ms_of(&r.stereo_drop_times_s), vec![1066.0, 1333.0]);
        assert!(r.disparity_rate_hz.unwrap() > 0.0);
    }

    #[test]
    fn frames_in_flight_when_the_run_is_decided_are_not_drops() {
        let mut s = LoopStats::new(500 * MS);
        let t0 = 1_000 * MS;
        s.frame(0, t0, t0 + 20 * MS);
        s.disparity(t0 + 50 * MS, t0);
        // frame 1 is being matched when the referee decides; the services then stop
        s.frame(1, t0 + 66 * MS, t0 + 86 * MS);
        s.freeze();
        // frames published while the services shut down are not counted
        s.frame(2, t0 + 133 * MS, t0 + 150 * MS);
        s.expire(t0 + 5_000 * MS);
        let r = s.rates();
        assert_eq!((r.frames, r.stereo_drops), (2, 0));
        assert!(r.stereo_drop_times_s.is_empty());
        // a frame stereo skipped before the decision still counts when a later map shows it
        let mut s = LoopStats::new(0);
        s.frame(0, t0, t0 + 20 * MS);
        s.disparity(t0 + 50 * MS, t0);
        s.frame(1, t0 + 66 * MS, t0 + 86 * MS);
        s.frame(2, t0 + 133 * MS, t0 + 153 * MS);
        s.freeze();
        s.disparity(t0 + 180 * MS, t0 + 133 * MS);
        assert_eq!(s.rates().stereo_drop_times_s, vec![1.066]);
    }

    #[test]
    fn frames_before_the_first_map_are_startup_unless_they_expired() {
        let mut s = LoopStats::new(0);
        let t0 = 1_000 * MS;
        // three frames while the stereo service is still starting, then its first map
        for k in 0..3 {
            s.frame(k, t0 + k * 66 * MS, t0 + k * 66 * MS + 20 * MS);
        }
        s.frame(3, t0 + 200 * MS, t0 + 220 * MS);
        s.disparity(t0 + 250 * MS, t0 + 200 * MS);
        // a later skip is a drop
        s.frame(4, t0 + 266 * MS, t0 + 286 * MS);
        s.frame(5, t0 + 333 * MS, t0 + 353 * MS);
        s.disparity(t0 + 380 * MS, t0 + 333 * MS);
        let r = s.rates();
        assert_eq!((r.frames_before_stereo_start, r.stereo_drops), (3, 1));
        // a stereo stage that starts more than a second late has dropped what expired
        let mut s = LoopStats::new(0);
        s.frame(0, t0, t0 + 20 * MS);
        s.expire(t0 + 1_500 * MS);
        s.frame(1, t0 + 1_500 * MS, t0 + 1_520 * MS);
        s.frame(2, t0 + 1_566 * MS, t0 + 1_586 * MS);
        s.disparity(t0 + 1_600 * MS, t0 + 1_566 * MS);
        let r = s.rates();
        assert_eq!((r.frames_before_stereo_start, r.stereo_drops), (1, 1));
    }
}
