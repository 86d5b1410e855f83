//! The local planner over the fused local map ([`crate::local_map`]), with the chair's
//! real footprint (the rectangle, the rear included, not a circle).
//!
//! Per frame, [`Planner::plan`]:
//! 1. distances: per cell of the window the distance to the nearest *blocked* cell
//!    (occupied or unknown: absence of evidence is never free) and to the nearest occupied
//!    one, by a two-pass chamfer transform (steps 1 and sqrt 2 cells);
//! 2. cost to go: a Dijkstra wavefront from the target (the chosen freespace's far side,
//!    or the goal; a target outside the window is brought to its border along the line
//!    from the chair) over the window. A cell costs its length, more near obstacles (so
//!    the wavefront follows the middle of a door), [`UNKNOWN_FACTOR`] times more where the
//!    chair's inscribed circle would touch the unknown, and [`BLOCKED_FACTOR`] times more
//!    where it would touch an obstacle: the wavefront reaches everywhere (it stops
//!    [`WAVEFRONT_BEYOND_CHAIR_M`] beyond the chair's own cost), and the cheapest way is the
//!    one through seen floor;
//! 3. candidate trajectories: constant commanded (speed, yaw rate) pairs over
//!    [`HORIZON_S`], reached from the chair's applied speed and yaw rate within the
//!    actuator's acceleration limits, simulated in steps of [`STEP_S`]. A trajectory is
//!    admissible when at every step every point of the footprint's outline (at most 5 cm
//!    apart) is at least `margin_m` from every blocked cell, or no nearer than it was at
//!    the start (the rear of a chair that has just started stands next to what it has
//!    never seen; driving on, its rear enters its own trail);
//! 4. score: the lowest cost to go along the trajectory (plus a little for the time it
//!    takes to get there, so a trajectory does not gain by stopping short), plus the
//!    misalignment of its final heading with the way the cost to go falls there (a chair
//!    lined up with the way through a door before its mouth need not turn in it), plus a clearance term below
//!    `preferred_clearance_m`, plus a smoothness term on the change of yaw rate. The
//!    lowest score wins; a winner that gets no nearer the target than
//!    [`MIN_PROGRESS_M`] is reported as no progress, for the caller's recovery.
//!
//! Everything is allocated in [`Planner::new`]; nothing is allocated per frame.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::local_map::{classify, CellState, Footprint, LocalMap, Pose, CELL_M, SIDE_CELLS};

/// How far ahead the candidates are simulated, seconds.
pub const HORIZON_S: f32 = 2.5;
/// Simulation step, seconds.
pub const STEP_S: f32 = 0.1;
/// Cost factor of a cell where the inscribed circle touches the unknown.
pub const UNKNOWN_FACTOR: f32 = 4.0;
/// Cost factor of a cell where the inscribed circle touches an obstacle.
pub const BLOCKED_FACTOR: f32 = 60.0;
/// The wavefront stops this far (in cost) beyond the chair's cell: cells it leaves at an
/// infinite cost to go are ones no candidate would gain by reaching (a candidate travels at
/// most 1.5 m in the horizon), metres.
pub const WAVEFRONT_BEYOND_CHAIR_M: f32 = 3.0;
/// A plan must bring the chair at least this much nearer the target (cost to go), metres.
pub const MIN_PROGRESS_M: f32 = 0.05;
/// Weight of the time a trajectory takes to come nearest the target, metres per second
/// (of two that come as near, the sooner wins).
const TIME_WEIGHT_MPS: f32 = 0.05;
/// Weight of the heading's misalignment with the way the cost to go falls at a
/// trajectory's end, metres per radian (a chair that arrives lined up with the way through
/// a door need not turn in it).
const ALIGN_WEIGHT_M: f32 = 0.3;
/// Commanded forward speeds tried, as fractions of the speed limit.
const SPEED_FRACTIONS: [f32; 6] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
/// Commanded yaw rates tried, as fractions of the yaw-rate limit.
const YAW_FRACTIONS: [f32; 15] = [
    -1.0, -0.75, -0.5, -0.35, -0.2, -0.1, -0.04, 0.0, 0.04, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0,
];
/// Most outline points of a footprint.
const MAX_OUTLINE: usize = 128;
/// A distance in the transform meaning "none within the window", metres.
const FAR_M: f32 = 100.0;

/// The planner's limits and weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerConfig {
    /// the chair's footprint
    pub footprint: Footprint,
    /// forward speed limit, m/s
    pub max_speed_mps: f32,
    /// reverse speed used by recovery, m/s (positive)
    pub reverse_speed_mps: f32,
    /// yaw-rate limit, rad/s
    pub max_yaw_rate_radps: f32,
    /// forward acceleration limit, m/s^2
    pub accel_mps2: f32,
    /// yaw acceleration limit, rad/s^2
    pub yaw_accel_radps2: f32,
    /// smallest distance from the outline to a blocked cell, metres
    pub margin_m: f32,
    /// clearance below this is penalised, metres
    pub preferred_clearance_m: f32,
}

/// One candidate trajectory, as scored.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Trajectory {
    /// commanded forward speed, m/s
    pub speed_mps: f32,
    /// commanded yaw rate, rad/s
    pub yaw_rate_radps: f32,
    /// smallest distance of the outline from a blocked cell along it, metres (outline
    /// points that started nearer than the margin not counted)
    pub clearance_m: f32,
    /// the lowest cost to go along it, metres
    pub cost_to_go_m: f32,
    /// the score (lower is better)
    pub score: f32,
}

/// What one planning step found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlanOutcome {
    /// the best admissible trajectory makes progress
    Drive(Trajectory),
    /// admissible trajectories exist, none makes progress (the best is given)
    NoProgress(Trajectory),
    /// no trajectory is admissible, not even standing still (the chair is already within
    /// the margin of something: only the safety stop remains)
    Blocked,
}

/// What kind of motions one planning step may choose from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motions {
    /// forward arcs and standing still
    Forward,
    /// turning in place only, either way
    TurnInPlace,
    /// turning in place to the left only
    TurnLeft,
    /// turning in place to the right only
    TurnRight,
    /// straight back at the reverse speed only
    Reverse,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Queued {
    cost: f32,
    slot: u32,
}

impl Eq for Queued {}

impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        // a min-heap on cost
        other.cost.total_cmp(&self.cost)
    }
}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The planner. See the module documentation.
#[derive(Debug, Clone)]
pub struct Planner {
    cfg: PlannerConfig,
    /// per window cell (row-major from the lower-left corner, rows along +y)
    blocked_m: Vec<f32>,
    occupied_m: Vec<f32>,
    cost_m: Vec<f32>,
    heap: BinaryHeap<Queued>,
    outline: Vec<(f32, f32)>,
    start_clear: Vec<f32>,
    origin: (i64, i64),
}

impl Planner {
    /// A planner for `cfg`, allocated once.
    pub fn new(cfg: PlannerConfig) -> Self {
        let n = SIDE_CELLS * SIDE_CELLS;
        let mut outline = Vec::with_capacity(MAX_OUTLINE);
        let fp = cfg.footprint;
        let (len, wid) = (fp.front_m + fp.rear_m, 2.0 * fp.half_width_m);
        let nx = ((len / 0.05).ceil() as usize).clamp(1, MAX_OUTLINE / 4);
        let ny = ((wid / 0.05).ceil() as usize).clamp(1, MAX_OUTLINE / 4);
        for i in 0..nx {
            let x = -fp.rear_m + len * i as f32 / nx as f32;
            outline.push((x, fp.half_width_m));
            outline.push((x + len / nx as f32, -fp.half_width_m));
        }
        for j in 0..ny {
            let y = -fp.half_width_m + wid * j as f32 / ny as f32;
            outline.push((fp.front_m, y));
            outline.push((-fp.rear_m, y + wid / ny as f32));
        }
        Self {
            cfg,
            blocked_m: vec![FAR_M; n],
            occupied_m: vec![FAR_M; n],
            cost_m: vec![f32::INFINITY; n],
            heap: BinaryHeap::with_capacity(n * 4),
            start_clear: vec![0.0; outline.len()],
            outline,
            origin: (0, 0),
        }
    }

    /// Steps 1 and 2 of the module documentation, for `map` and a target at world
    /// `target`, seen from `pose`. Call before [`Planner::best`].
    pub fn prepare(&mut self, map: &LocalMap, pose: Pose, target: (f64, f64)) {
        self.prepare_distances(map);
        self.wavefront(pose, target);
    }

    /// Step 1 alone (then [`Planner::reachable_along`] and [`Planner::prepare_wavefront`]).
    pub fn prepare_distances(&mut self, map: &LocalMap) {
        self.origin = map.origin_index();
        self.distances(map);
    }

    /// Step 2 alone, after [`Planner::prepare_distances`].
    pub fn prepare_wavefront(&mut self, pose: Pose, target: (f64, f64)) {
        self.wavefront(pose, target);
    }

    /// The farthest point from `from` along the direction `dir_rad` (world), at most
    /// `max_m`, up to which the chair's inscribed circle clears every occupied cell: where to
    /// aim beyond a freespace without aiming into the wall behind it. `from` itself when
    /// even it does not clear (after [`Planner::prepare_distances`]).
    pub fn reachable_along(&self, from: (f64, f64), dir_rad: f64, max_m: f64) -> (f64, f64) {
        let (s, c) = dir_rad.sin_cos();
        let inscribed = self.cfg.footprint.half_width_m;
        let mut best = from;
        let steps = (max_m.max(0.0) / CELL_M).ceil() as usize;
        for i in 0..=steps {
            let d = (i as f64 * CELL_M).min(max_m.max(0.0));
            let p = (from.0 + d * c, from.1 + d * s);
            match self.slot_of(p.0, p.1) {
                Some(k) if self.occupied_m[k] >= inscribed => best = p,
                _ if i == 0 => continue,
                _ => break,
            }
        }
        best
    }

    fn distances(&mut self, map: &LocalMap) {
        // the log-odds in window order, through the cost buffer (the wavefront refills it)
        map.window_log_odds_into(&mut self.cost_m);
        for (k, &l) in self.cost_m.iter().enumerate() {
            let st = classify(l);
            self.blocked_m[k] = if st == CellState::Free { FAR_M } else { 0.0 };
            self.occupied_m[k] = if st == CellState::Occupied {
                0.0
            } else {
                FAR_M
            };
        }
        chamfer(&mut self.blocked_m);
        chamfer(&mut self.occupied_m);
    }

    fn wavefront(&mut self, pose: Pose, target: (f64, f64)) {
        let n = SIDE_CELLS as i64;
        self.cost_m.fill(f32::INFINITY);
        self.heap.clear();
        // the target, brought into the window along the line from the chair
        let (ox, oy) = (self.origin.0 as f64 * CELL_M, self.origin.1 as f64 * CELL_M);
        let side = SIDE_CELLS as f64 * CELL_M;
        let inner = |v: f64, lo: f64| v >= lo + CELL_M && v <= lo + side - CELL_M;
        let (mut tx, mut ty) = target;
        if !(tx.is_finite() && ty.is_finite()) {
            (tx, ty) = (pose.0, pose.1);
        }
        if !(inner(tx, ox) && inner(ty, oy)) {
            let (dx, dy) = (tx - pose.0, ty - pose.1);
            let mut t = 1.0f64;
            for (d, p, lo) in [(dx, pose.0, ox), (dy, pose.1, oy)] {
                if d > 0.0 {
                    t = t.min((lo + side - 1.5 * CELL_M - p) / d);
                } else if d < 0.0 {
                    t = t.min((lo + 1.5 * CELL_M - p) / d);
                }
            }
            let t = t.max(0.0);
            tx = pose.0 + dx * t;
            ty = pose.1 + dy * t;
        }
        let tc = ((tx - ox) / CELL_M).floor() as i64;
        let tr = ((ty - oy) / CELL_M).floor() as i64;
        if !(0..n).contains(&tc) || !(0..n).contains(&tr) {
            return;
        }
        let start = (tr * n + tc) as usize;
        self.cost_m[start] = 0.0;
        self.heap.push(Queued {
            cost: 0.0,
            slot: start as u32,
        });
        let inscribed = self.cfg.footprint.half_width_m;
        let prefer = self.cfg.preferred_clearance_m;
        const STEPS: [(i64, i64, f32); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, core::f32::consts::SQRT_2),
            (1, -1, core::f32::consts::SQRT_2),
            (-1, 1, core::f32::consts::SQRT_2),
            (-1, -1, core::f32::consts::SQRT_2),
        ];
        // the chair's cell: once it is settled, only what the candidates can reach matters
        let chair = self.slot_of(pose.0, pose.1).unwrap_or(usize::MAX);
        let mut bound = f32::INFINITY;
        while let Some(Queued { cost, slot }) = self.heap.pop() {
            let slot = slot as usize;
            if cost > self.cost_m[slot] {
                continue;
            }
            if cost > bound {
                break;
            }
            if slot == chair {
                bound = cost + WAVEFRONT_BEYOND_CHAIR_M;
            }
            let (r, c) = ((slot / SIDE_CELLS) as i64, (slot % SIDE_CELLS) as i64);
            for (dr, dc, len) in STEPS {
                let (nr, nc) = (r + dr, c + dc);
                if !(0..n).contains(&nr) || !(0..n).contains(&nc) {
                    continue;
                }
                let k = (nr * n + nc) as usize;
                let occ = self.occupied_m[k];
                let blk = self.blocked_m[k];
                let mut factor = 1.0 + 2.0 * ((prefer + inscribed - occ) / prefer).clamp(0.0, 1.0);
                if occ < inscribed {
                    factor *= BLOCKED_FACTOR;
                } else if blk < inscribed {
                    factor *= UNKNOWN_FACTOR;
                }
                let next = cost + len * CELL_M as f32 * factor;
                if next < self.cost_m[k] {
                    self.cost_m[k] = next;
                    self.heap.push(Queued {
                        cost: next,
                        slot: k as u32,
                    });
                }
            }
        }
    }

    /// The window slot of world point `(x, y)`.
    fn slot_of(&self, x_m: f64, y_m: f64) -> Option<usize> {
        let c = (x_m / CELL_M).floor() - self.origin.0 as f64;
        let r = (y_m / CELL_M).floor() - self.origin.1 as f64;
        let n = SIDE_CELLS as f64;
        (c >= 0.0 && r >= 0.0 && c < n && r < n).then(|| r as usize * SIDE_CELLS + c as usize)
    }

    /// The distance to the nearest blocked cell at world point `(x, y)` (0 outside the
    /// window), metres.
    pub fn blocked_distance_m(&self, x_m: f64, y_m: f64) -> f32 {
        self.slot_of(x_m, y_m).map_or(0.0, |k| self.blocked_m[k])
    }

    /// The cost to go at world point `(x, y)` (infinite outside the window), metres.
    pub fn cost_to_go_m(&self, x_m: f64, y_m: f64) -> f32 {
        self.slot_of(x_m, y_m)
            .map_or(f32::INFINITY, |k| self.cost_m[k])
    }

    /// The direction in which the cost to go falls fastest at world point `(x, y)` (central
    /// differences over two cells), radians; `None` where it is flat or unknown.
    fn descent_rad(&self, x_m: f64, y_m: f64) -> Option<f64> {
        let d = 2.0 * CELL_M;
        let c = |dx: f64, dy: f64| self.cost_to_go_m(x_m + dx, y_m + dy);
        let gx = c(d, 0.0) - c(-d, 0.0);
        let gy = c(0.0, d) - c(0.0, -d);
        let g = (f64::from(gx), f64::from(gy));
        (g.0.is_finite() && g.1.is_finite() && g.0.hypot(g.1) > 1.0e-6).then(|| (-g.1).atan2(-g.0))
    }

    /// The smallest distance of the footprint's outline at `pose` from a blocked cell,
    /// metres.
    pub fn footprint_clearance_m(&self, pose: Pose) -> f32 {
        let (s, c) = pose.2.sin_cos();
        self.outline
            .iter()
            .map(|&(x, y)| {
                let (x, y) = (f64::from(x), f64::from(y));
                self.blocked_distance_m(pose.0 + c * x - s * y, pose.1 + s * x + c * y)
            })
            .fold(FAR_M, f32::min)
    }

    /// The free distance along the arc of commanded `(v, w)` from `pose` (the curvature
    /// `w / v`; straight for `v <= 0`), at most `max_m`: where the footprint's outline first
    /// comes nearer than `margin_m` to a blocked cell, and nearer than it is at `pose` (the
    /// k_s rule's swept corridor, on the fused map). After [`Planner::prepare_distances`].
    pub fn free_distance_along(
        &self,
        pose: Pose,
        v_mps: f32,
        w_radps: f32,
        margin_m: f32,
        max_m: f32,
    ) -> ArcFree {
        let kappa = if v_mps > 1.0e-3 {
            f64::from(w_radps / v_mps)
        } else {
            0.0
        };
        let (s0, c0) = pose.2.sin_cos();
        let step = 0.025f64;
        let n = (f64::from(max_m.max(0.0)) / step).ceil() as usize;
        // each outline point's distance at `pose`, once
        let mut start_d = [0.0f32; MAX_OUTLINE];
        for (d, &(x, y)) in start_d.iter_mut().zip(&self.outline) {
            let (x, y) = (f64::from(x), f64::from(y));
            *d = self.blocked_distance_m(pose.0 + c0 * x - s0 * y, pose.1 + s0 * x + c0 * y);
        }
        for k in 1..=n {
            let sdist = k as f64 * step;
            let yaw = pose.2 + kappa * sdist;
            let (x, y) = if kappa.abs() < 1.0e-6 {
                (pose.0 + sdist * c0, pose.1 + sdist * s0)
            } else {
                (
                    pose.0 + (yaw.sin() - s0) / kappa,
                    pose.1 - (yaw.cos() - c0) / kappa,
                )
            };
            let (s, c) = yaw.sin_cos();
            for (i, &(px, py)) in self.outline.iter().enumerate() {
                let (px, py) = (f64::from(px), f64::from(py));
                let (wx, wy) = (x + c * px - s * py, y + s * px + c * py);
                let d = self.blocked_distance_m(wx, wy);
                if d < margin_m && d < start_d[i] - 1.0e-4 {
                    let obstacle = self
                        .slot_of(wx, wy)
                        .is_none_or(|k| self.occupied_m[k] < margin_m);
                    return ArcFree {
                        distance_m: ((k - 1) as f64 * step) as f32,
                        obstacle,
                    };
                }
            }
        }
        ArcFree {
            distance_m: max_m,
            obstacle: false,
        }
    }

    /// Step 3 and 4: the best trajectory of `motions` from `pose`, with the applied speed
    /// and yaw rate `(v0, w0)` and the last commanded yaw rate `w_prev`. Call after
    /// [`Planner::prepare`].
    pub fn best(
        &mut self,
        pose: Pose,
        v0: f32,
        w0: f32,
        w_prev: f32,
        motions: Motions,
    ) -> PlanOutcome {
        let (s, c) = pose.2.sin_cos();
        for (i, &(x, y)) in self.outline.iter().enumerate() {
            let (x, y) = (f64::from(x), f64::from(y));
            self.start_clear[i] =
                self.blocked_distance_m(pose.0 + c * x - s * y, pose.1 + s * x + c * y);
        }
        let start_cost = self.cost_to_go_m(pose.0, pose.1);
        let cfg = self.cfg;
        let mut best: Option<Trajectory> = None;
        let mut consider = |t: Option<Trajectory>| {
            if let Some(t) = t {
                if best.is_none_or(|b| t.score < b.score) {
                    best = Some(t);
                }
            }
        };
        match motions {
            Motions::Forward => {
                for fv in SPEED_FRACTIONS {
                    for fw in YAW_FRACTIONS {
                        if fv == 0.0 && fw != 0.0 {
                            continue;
                        }
                        let v = fv * cfg.max_speed_mps;
                        let w = fw * cfg.max_yaw_rate_radps;
                        consider(self.rollout(pose, (v0, w0), (v, w), w_prev));
                    }
                }
            }
            Motions::TurnInPlace | Motions::TurnLeft | Motions::TurnRight => {
                let ways: &[f32] = match motions {
                    Motions::TurnLeft => &[0.5],
                    Motions::TurnRight => &[-0.5],
                    _ => &[-0.5, 0.5],
                };
                for &fw in ways {
                    let w = fw * cfg.max_yaw_rate_radps;
                    consider(self.rollout(pose, (v0, w0), (0.0, w), w_prev));
                }
            }
            Motions::Reverse => {
                consider(self.rollout(pose, (v0, w0), (-cfg.reverse_speed_mps, 0.0), w_prev));
            }
        }
        match best {
            None => PlanOutcome::Blocked,
            Some(t) if t.cost_to_go_m <= start_cost - MIN_PROGRESS_M && t.speed_mps > 0.0 => {
                PlanOutcome::Drive(t)
            }
            Some(t) if motions != Motions::Forward && t.cost_to_go_m.is_finite() => {
                // recovery motions are judged by the caller (looking, backing off)
                PlanOutcome::Drive(t)
            }
            Some(t) => PlanOutcome::NoProgress(t),
        }
    }

    /// Simulates one commanded `(v, w)` from `pose` with the applied `(v0, w0)`; `None`
    /// when inadmissible.
    fn rollout(
        &self,
        pose: Pose,
        applied: (f32, f32),
        cmd: (f32, f32),
        w_prev: f32,
    ) -> Option<Trajectory> {
        let cfg = &self.cfg;
        let (mut v, mut w) = applied;
        let (mut x, mut y, mut yaw) = pose;
        let steps = (HORIZON_S / STEP_S).round() as usize;
        let dv = cfg.accel_mps2 * STEP_S;
        let dw = cfg.yaw_accel_radps2 * STEP_S;
        let mut clearance = FAR_M;
        // the nearest the trajectory comes to the target, and when
        let (mut best_ctg, mut best_t) = (self.cost_to_go_m(x, y), 0.0f32);
        for step in 0..steps {
            v += (cmd.0 - v).clamp(-dv, dv);
            w += (cmd.1 - w).clamp(-dw, dw);
            let dt = f64::from(STEP_S);
            let mid = yaw + 0.5 * f64::from(w) * dt;
            x += f64::from(v) * dt * mid.cos();
            y += f64::from(v) * dt * mid.sin();
            yaw += f64::from(w) * dt;
            let (s, c) = yaw.sin_cos();
            for (i, &(px, py)) in self.outline.iter().enumerate() {
                let (px, py) = (f64::from(px), f64::from(py));
                let d = self.blocked_distance_m(x + c * px - s * py, y + s * px + c * py);
                let start = self.start_clear[i];
                if d < cfg.margin_m && d < start - 1.0e-4 {
                    return None;
                }
                if start >= cfg.margin_m {
                    clearance = clearance.min(d);
                }
            }
            let ctg = self.cost_to_go_m(x, y);
            if ctg < best_ctg {
                best_ctg = ctg;
                best_t = (step + 1) as f32 * STEP_S;
            }
        }
        let ctg = best_ctg;
        // heading at the end against the way the cost to go falls there
        let align = match self.descent_rad(x, y) {
            Some(g) => crate::tracks::wrap_angle_rad(yaw - g).abs() as f32,
            None => 0.0,
        };
        let score = ctg
            + ALIGN_WEIGHT_M * align
            + TIME_WEIGHT_MPS * best_t
            + 2.0 * (cfg.preferred_clearance_m - clearance).max(0.0)
            + 0.1 * (cmd.1 - w_prev).abs();
        Some(Trajectory {
            speed_mps: cmd.0,
            yaw_rate_radps: cmd.1,
            clearance_m: clearance,
            cost_to_go_m: ctg,
            score,
        })
    }
}

/// How far the chair can go along an arc before its outline, grown by a margin, meets the
/// occupied or the unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcFree {
    /// distance along the arc, metres (the cap when nothing is met)
    pub distance_m: f32,
    /// what was met first: an obstacle (true) or the unknown (false); false when nothing
    pub obstacle: bool,
}

/// Two-pass chamfer distance transform in place: 0 cells are the sources, the rest hold
/// [`FAR_M`] on entry and the distance to the nearest source on exit, metres.
fn chamfer(d: &mut [f32]) {
    let n = SIDE_CELLS;
    let a = CELL_M as f32;
    let b = a * core::f32::consts::SQRT_2;
    for r in 0..n {
        for c in 0..n {
            let k = r * n + c;
            let mut v = d[k];
            if c > 0 {
                v = v.min(d[k - 1] + a);
            }
            if r > 0 {
                v = v.min(d[k - n] + a);
                if c > 0 {
                    v = v.min(d[k - n - 1] + b);
                }
                if c + 1 < n {
                    v = v.min(d[k - n + 1] + b);
                }
            }
            d[k] = v;
        }
    }
    for r in (0..n).rev() {
        for c in (0..n).rev() {
            let k = r * n + c;
            let mut v = d[k];
            if c + 1 < n {
                v = v.min(d[k + 1] + a);
            }
            if r + 1 < n {
                v = v.min(d[k + n] + a);
                if c + 1 < n {
                    v = v.min(d[k + n + 1] + b);
                }
                if c > 0 {
                    v = v.min(d[k + n - 1] + b);
                }
            }
            d[k] = v;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    use crate::local_map::tests::FP;

    fn cfg() -> PlannerConfig {
        PlannerConfig {
            footprint: FP,
            max_speed_mps: 0.6,
            reverse_speed_mps: 0.15,
            max_yaw_rate_radps: 0.8,
            accel_mps2: 0.8,
            yaw_accel_radps2: 2.0,
            margin_m: 0.08,
            preferred_clearance_m: 0.3,
        }
    }

    /// A map centred on the origin whose every cell is `world(x, y)`.
    fn world_map(world: impl Fn(f64, f64) -> CellState) -> LocalMap {
        world_map_at((0.0, 0.0), world)
    }

    /// A map centred on `centre` whose every cell is `world(x, y)`.
    fn world_map_at(centre: (f64, f64), world: impl Fn(f64, f64) -> CellState) -> LocalMap {
        let mut m = LocalMap::new();
        assert!(m.centre_on(centre.0, centre.1));
        let (ox, oy) = m.origin_m();
        for r in 0..SIDE_CELLS {
            for c in 0..SIDE_CELLS {
                let (x, y) = (
                    ox + (c as f64 + 0.5) * CELL_M,
                    oy + (r as f64 + 0.5) * CELL_M,
                );
                m.set_state_at(x, y, world(x, y));
            }
        }
        m
    }

    /// Where the exact rectangle of the footprint at `pose` comes nearest a set of
    /// axis-aligned boxes `(x0, y0, x1, y1)`: the smallest distance of its corners and
    /// edge samples to any box, metres.
    pub(crate) fn exact_clearance(pose: Pose, boxes: &[(f64, f64, f64, f64)]) -> f64 {
        let (s, c) = pose.2.sin_cos();
        let mut best = f64::MAX;
        let (f, r, h) = (0.85, -0.25, 0.32);
        for i in 0..=100 {
            let t = f64::from(i) / 100.0;
            for (x, y) in [
                (r + (f - r) * t, h),
                (r + (f - r) * t, -h),
                (f, -h + 2.0 * h * t),
                (r, -h + 2.0 * h * t),
            ] {
                let (wx, wy) = (pose.0 + c * x - s * y, pose.1 + s * x + c * y);
                for &(x0, y0, x1, y1) in boxes {
                    let dx = (x0 - wx).max(wx - x1).max(0.0);
                    let dy = (y0 - wy).max(wy - y1).max(0.0);
                    best = best.min(dx.hypot(dy));
                }
            }
        }
        best
    }

    fn in_boxes(x: f64, y: f64, boxes: &[(f64, f64, f64, f64)]) -> bool {
        boxes
            .iter()
            .any(|&(x0, y0, x1, y1)| x >= x0 && x < x1 && y >= y0 && y < y1)
    }

    /// Drives the planner's choice for `seconds` from `pose` (applied = commanded): the
    /// poses, and the outcomes seen.
    fn drive(
        world: &dyn Fn(f64, f64) -> CellState,
        mut pose: Pose,
        target: (f64, f64),
        seconds: f64,
    ) -> (Vec<Pose>, Vec<PlanOutcome>) {
        let mut p = Planner::new(cfg());
        let (mut v, mut w) = (0.0f32, 0.0f32);
        let (mut poses, mut outs) = (vec![pose], vec![]);
        let dt = 1.0 / 15.0;
        for _ in 0..(seconds / dt) as usize {
            let map = world_map_at((pose.0, pose.1), world);
            p.prepare(&map, pose, target);
            let out = p.best(pose, v, w, w, Motions::Forward);
            let (cv, cw) = match out {
                PlanOutcome::Drive(t) => (t.speed_mps, t.yaw_rate_radps),
                _ => (0.0, 0.0),
            };
            if std::env::var_os("PLANNER_DEBUG").is_some() {
                eprintln!("{pose:.3?} {out:?}");
            }
            outs.push(out);
            let (dv, dw) = (0.8 * dt as f32, 2.0 * dt as f32);
            v += (cv - v).clamp(-dv, dv);
            w += (cw - w).clamp(-dw, dw);
            let mid = pose.2 + 0.5 * f64::from(w) * dt;
            pose = (
                pose.0 + f64::from(v) * dt * mid.cos(),
                pose.1 + f64::from(v) * dt * mid.sin(),
                pose.2 + f64::from(w) * dt,
            );
            poses.push(pose);
        }
        (poses, outs)
    }

    /// Drives from the origin for `seconds` among `boxes` (seen occupied, all else free):
    /// the last pose and the smallest exact clearance on the way.
    fn drive_among(
        boxes: &[(f64, f64, f64, f64)],
        target: (f64, f64),
        seconds: f64,
    ) -> (Pose, f64) {
        let world = |x, y| {
            if in_boxes(x, y, boxes) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        };
        let (poses, _) = drive(&world, (0.0, 0.0, 0.0), target, seconds);
        let min = poses
            .iter()
            .map(|&q| exact_clearance(q, boxes))
            .fold(f64::MAX, f64::min);
        (poses[poses.len() - 1], min)
    }

    #[test]
    fn open_floor_drives_straight_to_the_target() {
        let map = world_map(|_, _| CellState::Free);
        let mut p = Planner::new(cfg());
        p.prepare(&map, (0.0, 0.0, 0.0), (3.0, 0.0));
        match p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::Forward) {
            PlanOutcome::Drive(t) => {
                assert!(t.speed_mps >= 0.5, "{t:?}");
                assert!(t.yaw_rate_radps.abs() < 0.05, "{t:?}");
            }
            o => panic!("{o:?}"),
        }
    }

    #[test]
    fn a_door_off_the_line_is_passed_with_clearance() {
        // a wall 2.5 m ahead, 0.15 m thick, with a 0.90 m door centred 0.7 m to the right
        let boxes = [(2.5, -4.0, 2.65, -1.15), (2.5, -0.25, 2.65, 4.0)];
        let (end, min) = drive_among(&boxes, (4.5, -0.7), 14.0);
        assert!(end.0 > 3.4, "not through the door: {end:?}");
        assert!(min >= 0.05, "clearance {min} m");
    }

    #[test]
    fn boxes_in_sequence_are_woven_through() {
        // a 3 m wide room, boxes 0.6 m square staggered left and right
        let boxes = [
            (-4.0, 1.5, 6.0, 1.7),
            (-4.0, -1.7, 6.0, -1.5),
            (1.8, 0.0, 2.4, 1.5),
            (3.6, -1.5, 4.2, 0.0),
        ];
        let (end, min) = drive_among(&boxes, (6.5, 0.0), 25.0);
        assert!(end.0 > 4.6, "stood before the boxes: {end:?}");
        assert!(min >= 0.05, "clearance {min} m");
    }

    #[test]
    fn the_unknown_is_never_entered() {
        // free floor to 2.5 m ahead, unknown beyond (a plain wall, unseen)
        let world = |x: f64, _| {
            if x < 2.5 {
                CellState::Free
            } else {
                CellState::Unknown
            }
        };
        let (poses, outs) = drive(&world, (0.0, 0.0, 0.0), (6.0, 0.0), 10.0);
        for q in &poses {
            let mut p = Planner::new(cfg());
            let map = world_map_at((q.0, q.1), world);
            p.prepare(&map, *q, (6.0, 0.0));
            assert!(
                p.footprint_clearance_m(*q) > 0.0,
                "entered the unknown at {q:?}"
            );
        }
        assert!(poses[poses.len() - 1].0 + 0.85 <= 2.5);
        assert!(
            matches!(outs[outs.len() - 1], PlanOutcome::NoProgress(_)),
            "{:?}",
            outs[outs.len() - 1]
        );
    }

    #[test]
    fn turning_in_place_sweeps_the_rectangle_not_a_circle() {
        // a post 0.6 m from the base, 60 degrees left of ahead: a left turn sweeps the
        // front-left side into it, a right turn sweeps the side away from it
        let post = |x: f64, y: f64| (0.25..0.35).contains(&x) && (0.47..0.57).contains(&y);
        let map = world_map(|x, y| {
            if post(x, y) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        let mut p = Planner::new(cfg());
        p.prepare(&map, (0.0, 0.0, 0.0), (0.0, -3.0));
        match p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::TurnInPlace) {
            PlanOutcome::Drive(t) => assert!(t.yaw_rate_radps < 0.0, "{t:?}"),
            o => panic!("{o:?}"),
        }
        // a post 0.6 m from the base, 120 degrees left (beside the rear): inside the
        // circle round the footprint (0.91 m), out of reach of the rectangle either way
        let post = |x: f64, y: f64| (-0.35..-0.25).contains(&x) && (0.47..0.57).contains(&y);
        let map = world_map(|x, y| {
            if post(x, y.abs()) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        p.prepare(&map, (0.0, 0.0, 0.0), (0.0, 3.0));
        match p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::TurnInPlace) {
            PlanOutcome::Drive(t) => assert!(t.yaw_rate_radps > 0.0, "{t:?}"),
            o => panic!("{o:?}"),
        }
        // posts on both sides ahead: no turn in place at all
        let post = |x: f64, y: f64| (0.25..0.35).contains(&x) && (0.47..0.57).contains(&y);
        let map = world_map(|x, y| {
            if post(x, y.abs()) {
                CellState::Occupied
            } else {
                CellState::Free
            }
        });
        p.prepare(&map, (0.0, 0.0, 0.0), (0.0, 3.0));
        assert_eq!(
            p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::TurnInPlace),
            PlanOutcome::Blocked
        );
    }

    #[test]
    fn a_fresh_start_with_nothing_seen_behind_may_go_forward_but_not_turn() {
        // seen free ahead and under the chair; never seen beside and behind
        let map = world_map(|x, y| {
            if (x >= -0.25 && y.abs() <= 0.32) || (x >= 0.85 && y.abs() < 2.0) {
                CellState::Free
            } else {
                CellState::Unknown
            }
        });
        let mut p = Planner::new(cfg());
        p.prepare(&map, (0.0, 0.0, 0.0), (4.0, 0.0));
        assert!(matches!(
            p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::Forward),
            PlanOutcome::Drive(t) if t.speed_mps > 0.0
        ));
        assert_eq!(
            p.best((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, Motions::TurnInPlace),
            PlanOutcome::Blocked
        );
    }
}
