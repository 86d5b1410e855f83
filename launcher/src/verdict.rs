//! The end of a simulated run: the verdict table, its JSON, the time series (`--out`:
//! `series.csv` and `series.png`) and the snapshot pictures at key moments.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use capture::scenario::Passage;
use ipc_types::{ChairState, DistanceMap, DriveCommand, DriveMode};
use mapping::pictures::{font, palette, Rgb, RgbImage};
use serde::Serialize;

use crate::closed_loop::{LatencyReport, LoopStats, RateReport, SeenReport};
use crate::referee::{Pose, Referee, RefereeReport, Verdict};

/// Exit code of `freespace run` when the referee's verdict is a failure.
pub const EXIT_VERDICT_FAILURE: i32 = 2;

/// Everything the verdict table shows, as written by `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunVerdict {
    /// the scenario's name and file
    pub scenario: String,
    /// the outcome asked for (`reach_goal through 'gap'`), or none
    pub criterion: Option<String>,
    /// what the referee found
    pub referee: RefereeReport,
    /// contacts of the footprint with an obstacle (0 or 1: the first ends the run)
    pub collisions: usize,
    /// service restarts during the run
    pub restarts: u32,
    /// latency from the message stamps
    pub latency: LatencyReport,
    /// frame rate and stereo drops
    pub rates: RateReport,
    /// what the camera saw: disparity density, the unknown share of the distance map
    pub seen: SeenReport,
}

impl RunVerdict {
    /// Collects the figures of a finished run.
    pub fn new(scenario: String, referee: &Referee, stats: &LoopStats, restarts: u32) -> Self {
        let criterion = referee.criteria().map(|c| {
            let mut s = c.outcome.as_str().to_string();
            if let Some(t) = &c.through {
                let _ = write!(s, " through '{t}'");
            }
            if let Some(o) = &c.obstacle {
                let _ = write!(s, " '{o}'");
            }
            let _ = write!(
                s,
                ", min clearance {} m, time limit {} s",
                c.min_clearance_m, c.time_limit_s
            );
            s
        });
        let report = referee.report().clone();
        Self {
            scenario,
            criterion,
            collisions: usize::from(report.first_contact.is_some()),
            referee: report,
            restarts,
            latency: stats.latency(),
            rates: stats.rates(),
            seen: stats.seen(),
        }
    }

    /// The process exit code for this verdict: 0 on success, and for a run stopped on
    /// request (Ctrl-C, `--duration`, `freespace stop`) before its criteria were decided
    /// (the launcher did what it was asked; the table says "undecided"), or
    /// [`EXIT_VERDICT_FAILURE`].
    pub fn exit_code(&self) -> i32 {
        match &self.referee.verdict {
            Verdict::Success | Verdict::Undecided => 0,
            Verdict::Failure(_) => EXIT_VERDICT_FAILURE,
        }
    }

    /// The verdict table, plain text with aligned columns.
    pub fn table(&self) -> String {
        let r = &self.referee;
        let mut rows: Vec<(String, String)> = Vec::new();
        let mut row = |k: &str, v: String| rows.push((k.to_string(), v));
        row("scenario", self.scenario.clone());
        row(
            "criterion",
            self.criterion
                .clone()
                .unwrap_or_else(|| "none (only collisions are judged)".into()),
        );
        let outcome = match &r.verdict {
            Verdict::Success => format!(
                "SUCCESS at t = {:.1} s",
                r.decided_t_s.unwrap_or(r.last_t_s)
            ),
            Verdict::Failure(why) => format!("FAILURE: {}", why.join("; ")),
            Verdict::Undecided if self.criterion.is_none() => "no verdict (no criteria)".into(),
            Verdict::Undecided => format!(
                "UNDECIDED: the run ended at t = {:.1} s before the outcome",
                r.last_t_s
            ),
        };
        row("outcome", outcome);
        row(
            "collisions",
            match &r.first_contact {
                None => "0".into(),
                Some(c) => format!(
                    "1: {} at t = {:.2} s, base at ({:.2}, {:.2}) m, near ({:.2}, {:.2}) m",
                    c.item, c.t_s, c.base.x_m, c.base.y_m, c.point_m[0], c.point_m[1]
                ),
            },
        );
        row(
            "min clearance",
            match &r.min_clearance {
                None => "-".into(),
                Some(c) => format!(
                    "{:.3} m to {} at t = {:.1} s, base at ({:.2}, {:.2}) m",
                    c.distance_m, c.item, c.t_s, c.base.x_m, c.base.y_m
                ),
            },
        );
        if let Some(d) = r.stop_distance_m {
            row("stood before", format!("{d:.3} m from the obstacle"));
        }
        row(
            "time to goal",
            r.time_to_goal_s
                .map_or("not reached".into(), |t| format!("{t:.1} s")),
        );
        let crossings: Vec<String> = r
            .crossings
            .iter()
            .map(|c| {
                format!(
                    "'{}' at {:.1} s{}",
                    c.passage,
                    c.t_s,
                    if c.towards_goal {
                        ""
                    } else {
                        " (away from the goal)"
                    }
                )
            })
            .collect();
        row(
            "passages",
            if crossings.is_empty() {
                "none crossed".into()
            } else {
                crossings.join(", ")
            },
        );
        let mut reasons: Vec<(String, usize, f64)> = Vec::new();
        for s in &r.stops {
            match reasons.iter_mut().find(|(k, _, _)| *k == s.reason) {
                Some(e) => e.1 += 1,
                None => reasons.push((s.reason.clone(), 1, s.t_s)),
            }
        }
        row(
            "stops",
            if reasons.is_empty() {
                "none".into()
            } else {
                reasons
                    .iter()
                    .map(|(k, n, t)| format!("{k} x{n} (first at {t:.1} s)"))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        );
        row(
            "unexplained standstill",
            r.longest_unexplained_standstill.map_or("none".into(), |l| {
                format!(
                    "{:.1} s from t = {:.1} s (standing in auto with no stop commanded)",
                    l.duration_s, l.from_t_s
                )
            }),
        );
        row("restarts", self.restarts.to_string());
        let p = |x: &Option<crate::closed_loop::Percentiles>| {
            x.map_or("-".into(), |p| {
                format!(
                    "p50 {:.1} ms, p99 {:.1} ms (n = {})",
                    p.p50_ms, p.p99_ms, p.count
                )
            })
        };
        row("end-to-end latency", p(&self.latency.end_to_end));
        for (name, stage) in &self.latency.stages {
            row(&format!("  {name}"), p(stage));
        }
        let q = &self.rates;
        row(
            "pipeline frame rate",
            q.disparity_rate_hz.map_or("-".into(), |hz| {
                format!(
                    "{hz:.1} Hz ({} disparity maps of {} frames)",
                    q.disparities, q.frames
                )
            }),
        );
        row(
            "stereo drops",
            format!(
                "{} frame(s) without a disparity map{}{}{}",
                q.stereo_drops,
                drop_times(&q.stereo_drop_times_s),
                if q.frames_unseen > 0 {
                    format!(" ({} frame(s) not seen by the launcher)", q.frames_unseen)
                } else {
                    String::new()
                },
                if q.frames_before_stereo_start > 0 {
                    format!(
                        "; {} frame(s) before the stereo service's first map",
                        q.frames_before_stereo_start
                    )
                } else {
                    String::new()
                }
            ),
        );
        let v = &self.seen;
        let share = |x: Option<f64>| x.map_or("-".into(), |x| format!("{:.0} %", 100.0 * x));
        row(
            "seen",
            format!(
                "disparity density {} (lowest {}, {} maps); distance map unknown {} (highest {}, {} maps)",
                share(v.density_mean),
                share(v.density_min),
                v.disparities,
                share(v.unknown_share_mean),
                share(v.unknown_share_max),
                v.maps
            ),
        );
        let width = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
        let mut out = String::from("verdict\n");
        for (k, v) in rows {
            let _ = writeln!(out, "  {k:<width$}  {v}");
        }
        out
    }
}

/// " (at 0.13, 0.20 s ...)": the first few drop times, for the verdict table.
fn drop_times(times_s: &[f64]) -> String {
    const SHOWN: usize = 6;
    if times_s.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = times_s
        .iter()
        .take(SHOWN)
        .map(|t| format!("{t:.2}"))
        .collect();
    let more = if times_s.len() > SHOWN { ", ..." } else { "" };
    format!(" (at {}{more} s)", shown.join(", "))
}

/// One row of the time series.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SeriesPoint {
    /// scenario time, s
    pub t_s: f64,
    /// base pose
    pub x_m: f64,
    /// base pose
    pub y_m: f64,
    /// applied speed, m/s
    pub speed_mps: f64,
    /// applied yaw rate, rad/s
    pub yaw_rate_radps: f64,
    /// drive mode of the newest command
    pub mode: u32,
    /// P(pass) of the chosen freespace
    pub p_pass: f64,
    /// P(u_user)
    pub p_user: f64,
    /// the width mapping measured for the freespace at the named passage, m (NaN: not seen)
    pub width_m: f64,
    /// the filtered width (posterior mean) of the freespace estimation steers to, when it is
    /// the one at the named passage (or any, without a passage), m (NaN: none)
    pub estimated_width_m: f64,
    /// the same freespace's filtered height, m (NaN: none)
    pub estimated_height_m: f64,
}

/// The time series of a run, one row per drive command.
#[derive(Debug, Clone)]
pub struct Series {
    passage: Option<Passage>,
    rows: Vec<SeriesPoint>,
    chair: SeriesPoint,
    chair_yaw_rad: f64,
    width_m: f64,
}

impl Series {
    /// A series that follows the freespace at `passage` (the `through` passage).
    pub fn new(passage: Option<Passage>) -> Self {
        Self {
            passage,
            rows: Vec::new(),
            chair: SeriesPoint::default(),
            chair_yaw_rad: 0.0,
            width_m: f64::NAN,
        }
    }

    /// The rows so far.
    pub fn rows(&self) -> &[SeriesPoint] {
        &self.rows
    }

    /// A chair state.
    pub fn chair(&mut self, t_s: f64, s: &ChairState) {
        self.chair.t_s = t_s;
        self.chair.x_m = s.x_m;
        self.chair.y_m = s.y_m;
        self.chair.speed_mps = f64::from(s.applied_speed_mps);
        self.chair.yaw_rate_radps = f64::from(s.applied_yaw_rate_radps);
        self.chair_yaw_rad = s.yaw_rad;
    }

    /// The passage's midpoint in the world, if there is a passage.
    fn passage_mid(&self) -> Option<[f64; 2]> {
        self.passage
            .as_ref()
            .map(|p| [0.5 * (p.from[0] + p.to[0]), 0.5 * (p.from[1] + p.to[1])])
    }

    /// A map: the width of its freespace whose centre (in the world, by the chair's pose)
    /// is nearest the passage's midpoint, within half a metre; NaN when none is.
    pub fn map(&mut self, _t_s: f64, map: &DistanceMap, pose: Pose) {
        let Some(mid) = self.passage_mid() else {
            return;
        };
        let (s, c) = pose.yaw_rad.sin_cos();
        let n = (map.freespace_count as usize).min(map.freespaces.len());
        self.width_m = map.freespaces[..n]
            .iter()
            .map(|f| {
                let (bx, by) = (f64::from(f.centre_x_m), f64::from(f.centre_y_m));
                let wx = pose.x_m + c * bx - s * by;
                let wy = pose.y_m + s * bx + c * by;
                ((wx - mid[0]).hypot(wy - mid[1]), f64::from(f.width_m))
            })
            .filter(|(d, _)| *d <= 0.5)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(f64::NAN, |(_, w)| w);
    }

    /// A drive command: one row.
    ///
    /// The command carries the filtered width and height of the freespace estimation steers
    /// to, and its centre in `base`; with a named passage they count only when that centre
    /// lies (by the chair's latest pose) within half a metre of the passage's midpoint.
    pub fn drive(&mut self, t_s: f64, d: &DriveCommand) {
        let chosen = d.chosen_width_m > 0.0;
        let at_passage = match self.passage_mid() {
            None => chosen,
            Some(mid) => {
                let (s, c) = self.chair_yaw_rad.sin_cos();
                let (bx, by) = (
                    f64::from(d.chosen_centre_x_m),
                    f64::from(d.chosen_centre_y_m),
                );
                let wx = self.chair.x_m + c * bx - s * by;
                let wy = self.chair.y_m + s * bx + c * by;
                chosen && (wx - mid[0]).hypot(wy - mid[1]) <= 0.5
            }
        };
        let (estimated_width_m, estimated_height_m) = if at_passage {
            (f64::from(d.chosen_width_m), f64::from(d.chosen_height_m))
        } else {
            (f64::NAN, f64::NAN)
        };
        self.rows.push(SeriesPoint {
            t_s,
            mode: d.mode,
            p_pass: f64::from(d.p_pass),
            p_user: f64::from(d.p_user),
            width_m: self.width_m,
            estimated_width_m,
            estimated_height_m,
            ..self.chair
        });
    }

    /// The CSV text.
    pub fn csv(&self) -> String {
        let true_w = self
            .passage
            .as_ref()
            .map_or(String::new(), |p| format!("{:.3}", p.width_m()));
        let mut out = String::from(
            "t_s,x_m,y_m,speed_mps,yaw_rate_radps,mode,p_pass,p_user,measured_width_m,\
             estimated_width_m,estimated_height_m,true_width_m\n",
        );
        let cell = |v: f64| {
            if v.is_finite() {
                format!("{v:.3}")
            } else {
                String::new()
            }
        };
        for r in &self.rows {
            let mode = DriveMode::from_code(r.mode).map_or("?", DriveMode::as_str);
            let _ = writeln!(
                out,
                "{:.3},{:.3},{:.3},{:.3},{:.3},{mode},{:.3},{:.3},{},{},{},{true_w}",
                r.t_s,
                r.x_m,
                r.y_m,
                r.speed_mps,
                r.yaw_rate_radps,
                r.p_pass,
                r.p_user,
                cell(r.width_m),
                cell(r.estimated_width_m),
                cell(r.estimated_height_m)
            );
        }
        out
    }

    /// Writes `series.csv` and `series.png` into `dir` (created if missing).
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("series.csv"), self.csv())?;
        self.plot()
            .save(dir.join("series.png"))
            .map_err(std::io::Error::other)
    }

    /// The plot over scenario time: P(pass) (0..1), the measured width, the filtered
    /// (estimated) width and the passage's true width (0..2.5 m, right scale).
    pub fn plot(&self) -> RgbImage {
        const W: u32 = 900;
        const H: u32 = 420;
        const L: i64 = 70;
        const R: i64 = 70;
        const T: i64 = 40;
        const B: i64 = 50;
        const MAX_WIDTH_M: f64 = 2.5;
        let mut img = RgbImage::from_pixel(W, H, palette::BACKGROUND);
        let t_max = self.rows.last().map_or(1.0, |r| r.t_s.max(1.0));
        let (pw, ph) = (i64::from(W) - L - R, i64::from(H) - T - B);
        let px = |t: f64| L as f64 + t / t_max * pw as f64;
        let py = |frac: f64| (T + ph) as f64 - frac.clamp(0.0, 1.0) * ph as f64;
        // frame and grid
        for k in 0..=5 {
            let y = py(k as f64 / 5.0);
            line(
                &mut img,
                (L as f64, y),
                ((L + pw) as f64, y),
                palette::GRID_LINE,
            );
            font::draw_text(
                &mut img,
                8,
                y as i64 - 4,
                &format!("{:.1}", k as f64 / 5.0),
                1,
                palette::INK,
            );
            font::draw_text(
                &mut img,
                L + pw + 8,
                y as i64 - 4,
                &format!("{:.1} m", k as f64 / 5.0 * MAX_WIDTH_M),
                1,
                palette::INK,
            );
        }
        let step = nice_step(t_max / 8.0);
        let mut t = 0.0;
        while t <= t_max + 1e-9 {
            let x = px(t);
            line(
                &mut img,
                (x, T as f64),
                (x, (T + ph) as f64),
                palette::GRID_LINE,
            );
            font::draw_text(
                &mut img,
                x as i64 - 6,
                T + ph + 8,
                &format!("{t:.0}"),
                1,
                palette::INK,
            );
            t += step;
        }
        for (a, b) in [
            ((L, T), (L + pw, T)),
            ((L, T + ph), (L + pw, T + ph)),
            ((L, T), (L, T + ph)),
            ((L + pw, T), (L + pw, T + ph)),
        ] {
            line(
                &mut img,
                (a.0 as f64, a.1 as f64),
                (b.0 as f64, b.1 as f64),
                palette::INK,
            );
        }
        font::draw_text(
            &mut img,
            L + pw / 2 - 60,
            T + ph + 26,
            "scenario time, s",
            1,
            palette::INK,
        );
        const PASS: Rgb<u8> = Rgb([0, 110, 200]);
        const MEASURED: Rgb<u8> = Rgb([120, 190, 120]);
        const ESTIMATED: Rgb<u8> = Rgb([0, 110, 0]);
        const TRUE: Rgb<u8> = Rgb([215, 40, 40]);
        let title = match &self.passage {
            Some(p) => format!(
                "P(pass) (left) and width of '{}' (right): measured, estimated, true",
                p.name
            ),
            None => "P(pass) of the chosen freespace (no named passage)".to_string(),
        };
        font::draw_text(&mut img, L, 10, &title, 2, palette::INK);
        if let Some(p) = &self.passage {
            let y = py(p.width_m() / MAX_WIDTH_M);
            line(&mut img, (L as f64, y), ((L + pw) as f64, y), TRUE);
        }
        let mut prev: Option<(f64, &SeriesPoint)> = None;
        for r in &self.rows {
            let x = px(r.t_s);
            if let Some((x0, r0)) = prev {
                line(&mut img, (x0, py(r0.p_pass)), (x, py(r.p_pass)), PASS);
                for (w0, w1, colour) in [
                    (r0.width_m, r.width_m, MEASURED),
                    (r0.estimated_width_m, r.estimated_width_m, ESTIMATED),
                ] {
                    if w0.is_finite() && w1.is_finite() {
                        line(
                            &mut img,
                            (x0, py(w0 / MAX_WIDTH_M)),
                            (x, py(w1 / MAX_WIDTH_M)),
                            colour,
                        );
                    }
                }
            }
            prev = Some((x, r));
        }
        for (i, (c, label)) in [
            (PASS, "P(pass)"),
            (MEASURED, "measured width"),
            (ESTIMATED, "estimated width"),
            (TRUE, "true width"),
        ]
        .iter()
        .enumerate()
        {
            let x = L + 10 + 170 * i as i64;
            let y = T + 8;
            line(
                &mut img,
                (x as f64, (y + 4) as f64),
                ((x + 20) as f64, (y + 4) as f64),
                *c,
            );
            font::draw_text(&mut img, x + 26, y, label, 1, palette::INK);
        }
        img
    }
}

fn nice_step(raw: f64) -> f64 {
    [1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 60.0, 120.0]
        .into_iter()
        .find(|s| *s >= raw)
        .unwrap_or(300.0)
}

/// A one-pixel line, clipped to the picture.
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 10_000);
    for k in 0..=n {
        let f = k as f64 / n as f64;
        let (x, y) = (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}

/// Snapshot pictures at key moments, each taken in its own thread (the supervision loop
/// never waits for one) with `freespace snapshot --live`'s reader.
#[derive(Debug)]
pub struct Snapshots {
    dir: PathBuf,
    mapping: mapping::MappingConfig,
    taken: Vec<String>,
    wanted: Vec<String>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Snapshots {
    /// Snapshots into sub-folders of `dir`, mapped with `mapping`.
    pub fn new(dir: &Path, mapping: mapping::MappingConfig) -> Self {
        Self {
            dir: dir.to_path_buf(),
            mapping,
            taken: Vec::new(),
            wanted: Vec::new(),
            threads: Vec::new(),
        }
    }

    /// Whether a snapshot of this name was taken or asked for.
    pub fn has(&self, name: &str) -> bool {
        self.taken.iter().chain(&self.wanted).any(|n| n == name)
    }

    /// Asks for a snapshot named `name` (once).
    pub fn want(&mut self, name: &str) {
        if !self.has(name) {
            self.wanted.push(name.to_string());
        }
    }

    /// Starts the asked-for snapshots of the run on `prefix`.
    pub fn take_wanted(&mut self, prefix: &str) {
        for name in std::mem::take(&mut self.wanted) {
            let dir = self.dir.join(format!("{:02}-{name}", self.taken.len()));
            let prefix = prefix.to_string();
            let mapping = self.mapping.clone();
            self.threads.push(std::thread::spawn(move || {
                let shot = crate::snapshot::live_frame(&prefix, std::time::Duration::from_secs(2))
                    .and_then(|frame| crate::snapshot::write_snapshot(&frame, &mapping, &dir));
                match shot {
                    Ok(_) => tracing::info!(dir = %dir.display(), "snapshot written"),
                    Err(e) => {
                        tracing::warn!(dir = %dir.display(), error = %e, "snapshot not written")
                    }
                }
            }));
            self.taken.push(name);
        }
    }

    /// Waits for the snapshots still being written.
    pub fn join(&mut self) {
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn series_rows_csv_and_plot() {
        let passage = Passage {
            name: "gap".into(),
            from: [2.75, 0.5],
            to: [2.75, -0.5],
        };
        let mut s = Series::new(Some(passage));
        let mut map = DistanceMap {
            freespace_count: 1,
            ..Default::default()
        };
        map.freespaces[0].width_m = 0.97;
        map.freespaces[0].centre_x_m = 2.0;
        // the chair at x = 0.75: the freespace's centre is at the passage
        s.map(
            0.0,
            &map,
            Pose {
                x_m: 0.75,
                y_m: 0.0,
                yaw_rad: 0.0,
            },
        );
        // the chair stands at x = 0.75 (a chair state), estimation steers to a freespace
        // whose centre is 2.0 m ahead: at the passage
        s.chair(
            1.0,
            &ChairState {
                x_m: 0.75,
                ..Default::default()
            },
        );
        let d = DriveCommand {
            mode: DriveMode::Auto as u32,
            p_pass: 0.9,
            chosen_width_m: 0.95,
            chosen_height_m: 1.6,
            chosen_centre_x_m: 2.0,
            ..Default::default()
        };
        s.drive(1.0, &d);
        // far from the passage: no width, measured or estimated
        s.chair(
            2.0,
            &ChairState {
                x_m: 5.0,
                ..Default::default()
            },
        );
        s.map(
            0.0,
            &map,
            Pose {
                x_m: 5.0,
                y_m: 0.0,
                yaw_rad: 0.0,
            },
        );
        s.drive(2.0, &d);
        let csv = s.csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3, "{csv}");
        assert!(
            lines[1].starts_with("1.000,")
                && lines[1].ends_with(",auto,0.900,0.000,0.970,0.950,1.600,1.000"),
            "{csv}"
        );
        assert!(lines[2].ends_with(",auto,0.900,0.000,,,,1.000"), "{csv}");
        let img = s.plot();
        assert_eq!(img.dimensions(), (900, 420));
        // the true width (1.0 of 2.5 m) is drawn in red across the plot
        let y = (420 - 50) as f64 - 0.4 * (420 - 40 - 50) as f64;
        assert_eq!(img.get_pixel(400, y as u32), &Rgb([215, 40, 40]));
        // no command says "no freespace chosen": nothing estimated
        let mut none = Series::new(None);
        none.drive(0.0, &DriveCommand::default());
        assert!(
            none.csv().lines().nth(1).unwrap().ends_with(",,,"),
            "{}",
            none.csv()
        );
    }
}
