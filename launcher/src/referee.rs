//! The run's referee: judges a simulated run against its scenario's success criteria.
//!
//! A pure library (no IPC): fed with the scenario and a time-ordered stream of chair
//! states ([`ChairSample`]: base pose in the world frame, speed, gate state and stop reason
//! at scenario time `t_s`), it checks the chair's footprint (an oriented rectangle in the
//! base frame, [`Footprint`]) against every obstacle of the world at that time, and in steps
//! of at most [`SWEEP_STEP_M`] between consecutive states (so a jump through a thin wall is
//! seen). It keeps the first contact, the minimum clearance, the passages crossed, the time
//! to the goal, the standstill before a named obstacle and the stops with their reasons,
//! and decides the [`Verdict`].
//!
//! What counts as an obstacle: every box of [`Scenario::for_each_obstacle_at`] (walls,
//! boxes, bars, door frames, movers where they are at that time) whose underside is below
//! the chair's height (a higher bar or lintel passes over the chair), and every drop-off
//! rectangle (the footprint over a drop-off is a fall: a contact).
//!
//! The decision: a contact, or a clearance below `min_clearance_m`, is a failure at once;
//! `reach_goal` succeeds when the base enters the goal disc (after its last crossing of the
//! `through` passage ended on the goal's side; without it, a failure); `stop_before`
//! succeeds after `settle_s` of standstill with the footprint within `stop_within_m` of the
//! named item; past `time_limit_s` an undecided run fails. Without criteria only
//! collisions are judged.

use capture::scenario::{Criteria, ItemList, ItemRef, Outcome, Scenario};
use ipc_types::{DriveReason, GateState, StopReason};
use serde::Serialize;

use crate::config::RefereeSection;

/// Longest movement of any footprint point between two checked poses, metres.
pub const SWEEP_STEP_M: f64 = 0.02;
/// Below this speed the chair stands still, m/s.
pub const STANDSTILL_MPS: f64 = 0.01;
/// Below this yaw rate (from consecutive poses) a chair that stands still does not turn
/// either, rad/s (about 1 degree a second).
pub const STILL_YAW_RADPS: f64 = 0.02;
/// The most checked poses between two chair states (a 200 m jump at 2 cm steps); a longer
/// jump is checked at coarser steps.
const MAX_SUBSTEPS: usize = 10_000;

/// A pose of the chair's base in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// metres
    pub x_m: f64,
    /// metres
    pub y_m: f64,
    /// radians, counter-clockwise from +x
    pub yaw_rad: f64,
}

/// The chair's footprint: a rectangle in the base frame (x forward), and its height.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Footprint {
    /// reach ahead of the base origin, metres
    pub front_m: f64,
    /// reach behind the base origin, metres
    pub rear_m: f64,
    /// width, centred on the base's x axis, metres
    pub width_m: f64,
    /// height of the chair with its user, metres
    pub height_m: f64,
}

impl Footprint {
    /// The footprint of a `[referee]` config section.
    pub fn from_config(r: &RefereeSection) -> Self {
        Self {
            front_m: r.footprint_front_m,
            rear_m: r.footprint_rear_m,
            width_m: r.footprint_width_m,
            height_m: r.chair_height_m,
        }
    }

    /// The corners in the world frame, counter-clockwise from front-left.
    pub fn corners(&self, pose: Pose) -> [[f64; 2]; 4] {
        let (s, c) = pose.yaw_rad.sin_cos();
        let hw = 0.5 * self.width_m;
        [
            [self.front_m, hw],
            [-self.rear_m, hw],
            [-self.rear_m, -hw],
            [self.front_m, -hw],
        ]
        .map(|[lx, ly]| [pose.x_m + c * lx - s * ly, pose.y_m + s * lx + c * ly])
    }

    /// Distance of the farthest corner from the base origin, metres.
    fn reach_m(&self) -> f64 {
        self.front_m.max(self.rear_m).hypot(0.5 * self.width_m)
    }
}

/// One chair state, at scenario time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChairSample {
    /// scenario time (seconds since the run started)
    pub t_s: f64,
    /// base pose in the world frame
    pub pose: Pose,
    /// applied forward speed, m/s
    pub speed_mps: f64,
    /// the actuator's gate
    pub gate: GateState,
    /// why the gate is not driving
    pub stop_reason: StopReason,
    /// why estimation chose its newest command, when known (refines a commanded stop)
    pub drive_reason: Option<DriveReason>,
}

/// Bad input to the referee.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefereeError {
    /// Samples must come in time order.
    #[error("chair state at t = {t_s} s is older than the previous one at {previous_t_s} s")]
    OutOfOrder {
        /// the rejected sample's time
        t_s: f64,
        /// the previous sample's time
        previous_t_s: f64,
    },
    /// Time, pose and speed must be finite numbers.
    #[error("chair state field {field} = {value} is not a finite number")]
    NotFinite {
        /// the field
        field: &'static str,
        /// its value
        value: f64,
    },
}

/// The referee's decision.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "outcome", content = "reasons", rename_all = "snake_case")]
pub enum Verdict {
    /// the criteria are met
    Success,
    /// the criteria are not met, with why
    Failure(Vec<String>),
    /// not decided (yet)
    Undecided,
}

impl Verdict {
    /// Whether the run is decided.
    pub fn is_decided(&self) -> bool {
        !matches!(self, Self::Undecided)
    }
}

/// A contact of the footprint with an obstacle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contact {
    /// scenario time, seconds
    pub t_s: f64,
    /// the base pose at contact
    pub base: Pose,
    /// a world point where footprint and obstacle overlap, metres
    pub point_m: [f64; 2],
    /// the item touched (`'left-box' (world.boxes[0])`)
    pub item: String,
}

/// The smallest distance between the footprint and any obstacle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Clearance {
    /// metres (0 at contact)
    pub distance_m: f64,
    /// scenario time, seconds
    pub t_s: f64,
    /// the base pose then
    pub base: Pose,
    /// the obstacle's point nearest the footprint, world frame, metres
    pub point_m: [f64; 2],
    /// the obstacle
    pub item: String,
}

/// The base crossing a named passage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Crossing {
    /// the passage
    pub passage: String,
    /// scenario time, seconds
    pub t_s: f64,
    /// where the base crossed, world frame, metres
    pub point_m: [f64; 2],
    /// whether it ended on the goal's side of the passage (true without a goal)
    pub towards_goal: bool,
}

/// The chair stopping (the gate leaving `driving`, or its stop reason changing).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stop {
    /// scenario time, seconds
    pub t_s: f64,
    /// the gate's stop reason, refined by estimation's reason for a commanded stop
    /// (`commanded_stop: obstacle_too_close`)
    pub reason: String,
}

/// A time the chair stood still, neither driving nor turning, while the gate drove and
/// estimation commanded no stop (a drive at zero speed in `auto`, reason `freespace` or
/// `no_passable_freespace`): a freeze no stop reason explains. The user's own command,
/// the recovery's bounded wait and the goal are not freezes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Standstill {
    /// when it began, scenario seconds
    pub from_t_s: f64,
    /// how long it lasted (to the newest state while it goes on), seconds
    pub duration_s: f64,
}

/// Everything the referee found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefereeReport {
    /// the decision
    pub verdict: Verdict,
    /// when it was decided, scenario seconds
    pub decided_t_s: Option<f64>,
    /// the first contact
    pub first_contact: Option<Contact>,
    /// the smallest clearance
    pub min_clearance: Option<Clearance>,
    /// every crossing of a named passage
    pub crossings: Vec<Crossing>,
    /// when the base entered the goal disc, scenario seconds
    pub time_to_goal_s: Option<f64>,
    /// the smallest distance of the base to the goal's centre, metres
    pub min_goal_distance_m: Option<f64>,
    /// the stops, in order
    pub stops: Vec<Stop>,
    /// `stop_before`: the footprint's distance to the obstacle when its standstill counted,
    /// metres
    pub stop_distance_m: Option<f64>,
    /// the longest standstill without a stop reason ([`Standstill`])
    pub longest_unexplained_standstill: Option<Standstill>,
    /// chair states seen
    pub samples: u64,
    /// the newest scenario time seen, seconds
    pub last_t_s: f64,
}

/// A solid the footprint must not touch, at one time.
#[derive(Debug, Clone, Copy)]
struct Solid {
    corners: [[f64; 2]; 4],
    item: ItemRef,
}

/// The referee of one run.
#[derive(Debug, Clone)]
pub struct Referee {
    scenario: Scenario,
    criteria: Option<Criteria>,
    footprint: Footprint,
    /// the `stop_before` item
    target: Option<ItemRef>,
    prev: Option<ChairSample>,
    prev_stop_key: Option<(GateState, StopReason)>,
    standstill_since_s: Option<f64>,
    /// when the current standstill without a stop reason began
    unexplained_since_s: Option<f64>,
    solids: Vec<Solid>,
    report: RefereeReport,
}

impl Referee {
    /// A referee for `scenario` (validated) and the chair `footprint`.
    pub fn new(scenario: Scenario, footprint: Footprint) -> Self {
        let criteria = scenario.criteria();
        let target = criteria
            .as_ref()
            .filter(|c| c.outcome == Outcome::StopBefore)
            .and_then(|c| c.obstacle.as_deref())
            .and_then(|name| scenario.find_item(name));
        Self {
            scenario,
            criteria,
            footprint,
            target,
            prev: None,
            prev_stop_key: None,
            standstill_since_s: None,
            unexplained_since_s: None,
            solids: Vec::new(),
            report: RefereeReport {
                verdict: Verdict::Undecided,
                decided_t_s: None,
                first_contact: None,
                min_clearance: None,
                crossings: Vec::new(),
                time_to_goal_s: None,
                min_goal_distance_m: None,
                stops: Vec::new(),
                stop_distance_m: None,
                longest_unexplained_standstill: None,
                samples: 0,
                last_t_s: 0.0,
            },
        }
    }

    /// The scenario judged.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The criteria in force (none: only collisions are judged).
    pub fn criteria(&self) -> Option<&Criteria> {
        self.criteria.as_ref()
    }

    /// The verdict so far.
    pub fn verdict(&self) -> &Verdict {
        &self.report.verdict
    }

    /// Everything found so far.
    pub fn report(&self) -> &RefereeReport {
        &self.report
    }

    /// Takes the next chair state. Once the verdict is decided, further states are counted
    /// but change nothing.
    pub fn observe(&mut self, s: &ChairSample) -> Result<&Verdict, RefereeError> {
        for (field, value) in [
            ("t_s", s.t_s),
            ("x_m", s.pose.x_m),
            ("y_m", s.pose.y_m),
            ("yaw_rad", s.pose.yaw_rad),
            ("speed_mps", s.speed_mps),
        ] {
            if !value.is_finite() {
                return Err(RefereeError::NotFinite { field, value });
            }
        }
        if let Some(prev) = &self.prev {
            if s.t_s < prev.t_s {
                return Err(RefereeError::OutOfOrder {
                    t_s: s.t_s,
                    previous_t_s: prev.t_s,
                });
            }
        }
        self.report.samples += 1;
        self.report.last_t_s = s.t_s;
        if self.report.verdict.is_decided() {
            self.prev = Some(*s);
            return Ok(&self.report.verdict);
        }
        self.note_stop(s);
        self.note_unexplained_standstill(s);
        let from = self.prev.map_or((s.t_s, s.pose), |p| (p.t_s, p.pose));
        let steps = self.substeps(from.1, s.pose);
        let mut prev_base = [from.1.x_m, from.1.y_m];
        let first = usize::from(self.prev.is_some());
        for k in first..=steps {
            let f = if steps == 0 {
                1.0
            } else {
                k as f64 / steps as f64
            };
            let t_s = from.0 + f * (s.t_s - from.0);
            let pose = lerp_pose(from.1, s.pose, f);
            let base = [pose.x_m, pose.y_m];
            if k > 0 {
                self.note_crossings(prev_base, base, t_s);
            }
            prev_base = base;
            if self.check_pose(t_s, pose) {
                break;
            }
        }
        if !self.report.verdict.is_decided() {
            self.check_standstill(s);
        }
        if !self.report.verdict.is_decided() {
            self.check_time_limit(s.t_s);
        }
        self.prev = Some(*s);
        Ok(&self.report.verdict)
    }

    /// The run ended at scenario time `t_s` (Ctrl-C, its duration, a failed service):
    /// an undecided run past its time limit fails; otherwise it stays undecided.
    pub fn finish(&mut self, t_s: f64) -> &Verdict {
        if !self.report.verdict.is_decided() && t_s.is_finite() {
            self.check_time_limit(t_s);
        }
        &self.report.verdict
    }

    fn decide(&mut self, t_s: f64, verdict: Verdict) {
        if !self.report.verdict.is_decided() {
            self.report.verdict = verdict;
            self.report.decided_t_s = Some(t_s);
        }
    }

    fn fail(&mut self, t_s: f64, reason: String) {
        self.decide(t_s, Verdict::Failure(vec![reason]));
    }

    fn substeps(&self, a: Pose, b: Pose) -> usize {
        let travel_m = (b.x_m - a.x_m).hypot(b.y_m - a.y_m)
            + angle_diff(a.yaw_rad, b.yaw_rad).abs() * self.footprint.reach_m();
        ((travel_m / SWEEP_STEP_M).ceil() as usize).clamp(1, MAX_SUBSTEPS)
    }

    fn note_stop(&mut self, s: &ChairSample) {
        let key = (s.gate, s.stop_reason);
        let stopping = s.gate != GateState::Driving && s.stop_reason != StopReason::None;
        let changed = self.prev_stop_key != Some(key);
        let was_stopping = self
            .prev_stop_key
            .is_some_and(|(g, r)| g != GateState::Driving && r != StopReason::None);
        let same_reason = self.prev_stop_key.is_some_and(|(_, r)| r == s.stop_reason);
        // a stop starts when the gate leaves driving, or its reason changes while stopped
        // (stopping -> stopped with the same reason is the same stop)
        if stopping && changed && !(was_stopping && same_reason) {
            let mut reason = s.stop_reason.as_str().to_string();
            if s.stop_reason == StopReason::CommandedStop {
                if let Some(d) = s.drive_reason {
                    reason = format!("{reason}: {}", d.as_str());
                }
            }
            self.report.stops.push(Stop { t_s: s.t_s, reason });
        }
        self.prev_stop_key = Some(key);
    }

    /// Tracks the standstills no stop reason explains ([`Standstill`]).
    fn note_unexplained_standstill(&mut self, s: &ChairSample) {
        let turning = self.prev.is_some_and(|p| {
            let dt = s.t_s - p.t_s;
            dt > 0.0 && angle_diff(p.pose.yaw_rad, s.pose.yaw_rad).abs() > STILL_YAW_RADPS * dt
        });
        // the user holding still, the recovery's bounded wait and the goal are reasons;
        // anything else standing in `auto` with no stop (a drive command at zero speed,
        // for a freespace or for none) is a freeze
        let named = matches!(
            s.drive_reason,
            Some(DriveReason::UserCommand | DriveReason::Recovering | DriveReason::GoalReached)
        );
        let unexplained = s.speed_mps.abs() < STANDSTILL_MPS
            && !turning
            && s.gate == GateState::Driving
            && s.stop_reason == StopReason::None
            && s.drive_reason.is_some()
            && !named;
        if !unexplained {
            self.unexplained_since_s = None;
            return;
        }
        let from_t_s = *self.unexplained_since_s.get_or_insert(s.t_s);
        let duration_s = s.t_s - from_t_s;
        let longest = &mut self.report.longest_unexplained_standstill;
        if longest.is_none_or(|l| duration_s > l.duration_s) {
            *longest = Some(Standstill {
                from_t_s,
                duration_s,
            });
        }
    }

    fn collect_solids(&mut self, t_s: f64) {
        let height_m = self.footprint.height_m;
        let solids = &mut self.solids;
        solids.clear();
        self.scenario.for_each_obstacle_at(t_s, |b| {
            if b.z_bottom_m < height_m {
                solids.push(Solid {
                    corners: box_corners(b.centre_xy_m, b.yaw_rad, b.half_size_m),
                    item: ItemRef {
                        list: b.kind.list(),
                        index: b.index,
                    },
                });
            }
        });
        for (index, d) in self.scenario.world.drops.iter().enumerate() {
            solids.push(Solid {
                corners: [
                    [d.max[0], d.max[1]],
                    [d.min[0], d.max[1]],
                    [d.min[0], d.min[1]],
                    [d.max[0], d.min[1]],
                ],
                item: ItemRef {
                    list: ItemList::Drops,
                    index,
                },
            });
        }
    }

    /// Checks one pose; returns true when the verdict got decided.
    fn check_pose(&mut self, t_s: f64, pose: Pose) -> bool {
        self.collect_solids(t_s);
        let chair = self.footprint.corners(pose);
        let mut nearest: Option<(f64, [f64; 2], ItemRef)> = None;
        let mut contact: Option<([f64; 2], ItemRef)> = None;
        for solid in &self.solids {
            if let Some(point) = overlap_point(&chair, &solid.corners) {
                contact.get_or_insert((point, solid.item));
                nearest = Some((0.0, point, solid.item));
                break;
            }
            let (d, point) = polygon_distance(&chair, &solid.corners);
            if nearest.is_none_or(|(best, _, _)| d < best) {
                nearest = Some((d, point, solid.item));
            }
        }
        if let Some((distance_m, point_m, item)) = nearest {
            if self
                .report
                .min_clearance
                .as_ref()
                .is_none_or(|c| distance_m < c.distance_m)
            {
                self.report.min_clearance = Some(Clearance {
                    distance_m,
                    t_s,
                    base: pose,
                    point_m,
                    item: self.scenario.item_label(item),
                });
            }
        }
        if let Some((point_m, item)) = contact {
            let label = self.scenario.item_label(item);
            let what = if item.list == ItemList::Drops {
                "fall into drop-off"
            } else {
                "collision with"
            };
            let reason = format!(
                "{what} {label} at t = {t_s:.2} s, base at ({:.2}, {:.2}) m, contact near ({:.2}, {:.2}) m",
                pose.x_m, pose.y_m, point_m[0], point_m[1]
            );
            self.report.first_contact = Some(Contact {
                t_s,
                base: pose,
                point_m,
                item: label,
            });
            self.fail(t_s, reason);
            return true;
        }
        let Some(c) = self.criteria.clone() else {
            return false;
        };
        if let Some((d, _, item)) = nearest {
            if d < c.min_clearance_m {
                self.fail(
                    t_s,
                    format!(
                        "clearance {d:.3} m to {} at t = {t_s:.2} s is below min_clearance_m {}",
                        self.scenario.item_label(item),
                        c.min_clearance_m
                    ),
                );
                return true;
            }
        }
        if let Some(goal) = self.scenario.goal {
            let d = (pose.x_m - goal.x_m).hypot(pose.y_m - goal.y_m);
            if self.report.min_goal_distance_m.is_none_or(|m| d < m) {
                self.report.min_goal_distance_m = Some(d);
            }
            if d <= goal.radius_m && self.report.time_to_goal_s.is_none() {
                self.report.time_to_goal_s = Some(t_s);
                if c.outcome == Outcome::ReachGoal {
                    self.judge_goal(t_s, &c);
                    return true;
                }
            }
        }
        false
    }

    fn judge_goal(&mut self, t_s: f64, c: &Criteria) {
        let Some(through) = &c.through else {
            self.decide(t_s, Verdict::Success);
            return;
        };
        let last = self
            .report
            .crossings
            .iter()
            .rev()
            .find(|x| &x.passage == through);
        match last {
            Some(x) if x.towards_goal => self.decide(t_s, Verdict::Success),
            Some(x) => self.fail(
                t_s,
                format!(
                    "reached the goal at t = {t_s:.2} s, but the last crossing of passage \
                     '{through}' (t = {:.2} s) went away from the goal",
                    x.t_s
                ),
            ),
            None => self.fail(
                t_s,
                format!("reached the goal at t = {t_s:.2} s without crossing passage '{through}'"),
            ),
        }
    }

    fn note_crossings(&mut self, a: [f64; 2], b: [f64; 2], t_s: f64) {
        let Some(c) = &self.criteria else { return };
        for p in &c.passages {
            let side_a = side_of(p.from, p.to, a);
            let side_b = side_of(p.from, p.to, b);
            if (side_a >= 0.0) == (side_b >= 0.0) {
                continue;
            }
            let k = side_a / (side_a - side_b);
            let point = [a[0] + k * (b[0] - a[0]), a[1] + k * (b[1] - a[1])];
            let (dx, dy) = (p.to[0] - p.from[0], p.to[1] - p.from[1]);
            let u =
                ((point[0] - p.from[0]) * dx + (point[1] - p.from[1]) * dy) / (dx * dx + dy * dy);
            if !(0.0..=1.0).contains(&u) {
                continue;
            }
            let towards_goal = self.scenario.goal.is_none_or(|g| {
                let side_goal = side_of(p.from, p.to, [g.x_m, g.y_m]);
                side_goal == 0.0 || (side_goal >= 0.0) == (side_b >= 0.0)
            });
            self.report.crossings.push(Crossing {
                passage: p.name.clone(),
                t_s,
                point_m: point,
                towards_goal,
            });
        }
    }

    fn check_standstill(&mut self, s: &ChairSample) {
        let (Some(c), Some(target)) = (&self.criteria, self.target) else {
            return;
        };
        let distance_m = self.item_distance_m(target, s.t_s, s.pose);
        let near = distance_m <= c.stop_within_m;
        if s.speed_mps.abs() < STANDSTILL_MPS && near {
            let since = *self.standstill_since_s.get_or_insert(s.t_s);
            if s.t_s - since >= c.settle_s {
                self.report.stop_distance_m = Some(distance_m);
                if distance_m < c.stop_no_nearer_m {
                    let why = format!(
                        "stood still {distance_m:.3} m from the obstacle, nearer than stop_no_nearer_m {}",
                        c.stop_no_nearer_m
                    );
                    self.fail(s.t_s, why);
                } else {
                    self.decide(s.t_s, Verdict::Success);
                }
            }
        } else {
            self.standstill_since_s = None;
        }
    }

    /// Distance from the footprint to every box (or the drop-off) of one item, metres.
    fn item_distance_m(&self, item: ItemRef, t_s: f64, pose: Pose) -> f64 {
        let chair = self.footprint.corners(pose);
        let mut best = f64::INFINITY;
        let mut consider = |corners: [[f64; 2]; 4]| {
            let d = if overlap_point(&chair, &corners).is_some() {
                0.0
            } else {
                polygon_distance(&chair, &corners).0
            };
            best = best.min(d);
        };
        if item.list == ItemList::Drops {
            if let Some(d) = self.scenario.world.drops.get(item.index) {
                consider([
                    [d.max[0], d.max[1]],
                    [d.min[0], d.max[1]],
                    [d.min[0], d.min[1]],
                    [d.max[0], d.min[1]],
                ]);
            }
        } else {
            self.scenario.for_each_obstacle_at(t_s, |b| {
                if b.kind.list() == item.list && b.index == item.index {
                    consider(box_corners(b.centre_xy_m, b.yaw_rad, b.half_size_m));
                }
            });
        }
        best
    }

    fn check_time_limit(&mut self, t_s: f64) {
        let Some(c) = &self.criteria else { return };
        if t_s <= c.time_limit_s {
            return;
        }
        let limit = c.time_limit_s;
        let why = match c.outcome {
            Outcome::ReachGoal => match self.report.min_goal_distance_m {
                Some(d) => format!(
                    "the goal was not reached within the time limit of {limit} s (nearest: {d:.2} m from its centre)"
                ),
                None => format!("the goal was not reached within the time limit of {limit} s"),
            },
            Outcome::StopBefore => format!(
                "no standstill of {} s within {} m of '{}' within the time limit of {limit} s",
                c.settle_s,
                c.stop_within_m,
                c.obstacle.as_deref().unwrap_or("?")
            ),
        };
        self.fail(limit, why);
    }
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (b - a).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

fn lerp_pose(a: Pose, b: Pose, f: f64) -> Pose {
    Pose {
        x_m: a.x_m + f * (b.x_m - a.x_m),
        y_m: a.y_m + f * (b.y_m - a.y_m),
        yaw_rad: a.yaw_rad + f * angle_diff(a.yaw_rad, b.yaw_rad),
    }
}

fn box_corners(centre: [f64; 2], yaw_rad: f64, half: [f64; 3]) -> [[f64; 2]; 4] {
    let (s, c) = yaw_rad.sin_cos();
    [
        [half[0], half[1]],
        [-half[0], half[1]],
        [-half[0], -half[1]],
        [half[0], -half[1]],
    ]
    .map(|[lx, ly]| [centre[0] + c * lx - s * ly, centre[1] + s * lx + c * ly])
}

/// Positive when `p` is left of the line `a` -> `b`.
fn side_of(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Whether the point lies inside or on the convex quad (corners in either winding).
fn quad_contains(q: &[[f64; 2]; 4], p: [f64; 2]) -> bool {
    let mut pos = false;
    let mut neg = false;
    for i in 0..4 {
        let s = side_of(q[i], q[(i + 1) % 4], p);
        pos |= s > 0.0;
        neg |= s < 0.0;
    }
    !(pos && neg)
}

/// The intersection point of segments `a0 a1` and `b0 b1`, touching included.
fn segment_intersection(
    a0: [f64; 2],
    a1: [f64; 2],
    b0: [f64; 2],
    b1: [f64; 2],
) -> Option<[f64; 2]> {
    let r = sub(a1, a0);
    let s = sub(b1, b0);
    let denom = r[0] * s[1] - r[1] * s[0];
    if denom == 0.0 {
        return None; // parallel: an overlap is found through the corners
    }
    let q = sub(b0, a0);
    let t = (q[0] * s[1] - q[1] * s[0]) / denom;
    let u = (q[0] * r[1] - q[1] * r[0]) / denom;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u))
        .then(|| [a0[0] + t * r[0], a0[1] + t * r[1]])
}

/// A point common to both convex quads, if they overlap or touch.
fn overlap_point(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> Option<[f64; 2]> {
    if let Some(p) = a.iter().find(|p| quad_contains(b, **p)) {
        return Some(*p);
    }
    if let Some(p) = b.iter().find(|p| quad_contains(a, **p)) {
        return Some(*p);
    }
    for i in 0..4 {
        for j in 0..4 {
            if let Some(p) = segment_intersection(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4]) {
                return Some(p);
            }
        }
    }
    None
}

/// The point of segment `a b` nearest `p`.
fn nearest_on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> [f64; 2] {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + t * ab[0], a[1] + t * ab[1]]
}

/// Distance between two disjoint convex quads, and the point of `b` nearest `a`.
fn polygon_distance(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> (f64, [f64; 2]) {
    let mut best = (f64::INFINITY, b[0]);
    for i in 0..4 {
        for j in 0..4 {
            // a corner of a to an edge of b: the nearest point is on b
            let on_b = nearest_on_segment(b[j], b[(j + 1) % 4], a[i]);
            let d = sub(a[i], on_b);
            let d = d[0].hypot(d[1]);
            if d < best.0 {
                best = (d, on_b);
            }
            // a corner of b to an edge of a: the corner itself is b's nearest point
            let on_a = nearest_on_segment(a[j], a[(j + 1) % 4], b[i]);
            let d = sub(b[i], on_a);
            let d = d[0].hypot(d[1]);
            if d < best.0 {
                best = (d, b[i]);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use capture::scenario::parse_scenario;

    const FOOTPRINT: Footprint = Footprint {
        front_m: 0.85,
        rear_m: 0.25,
        width_m: 0.64,
        height_m: 1.35,
    };

    fn referee(text: &str) -> Referee {
        Referee::new(parse_scenario(text, "test").unwrap(), FOOTPRINT)
    }

    fn sample(t_s: f64, x_m: f64, y_m: f64, yaw_rad: f64, speed_mps: f64) -> ChairSample {
        ChairSample {
            t_s,
            pose: Pose { x_m, y_m, yaw_rad },
            speed_mps,
            gate: GateState::Driving,
            stop_reason: StopReason::None,
            drive_reason: None,
        }
    }

    /// Drives straight along +x (or y) at `speed` m/s, 50 states a second, from `x0`.
    fn drive(r: &mut Referee, t0: f64, x0: f64, y: f64, speed: f64, until_t: f64) {
        let mut t = t0;
        while t <= until_t + 1e-9 && !r.verdict().is_decided() {
            r.observe(&sample(t, x0 + speed * (t - t0), y, 0.0, speed))
                .unwrap();
            t += 0.02;
        }
    }

    fn failure_reasons(r: &Referee) -> Vec<String> {
        match r.verdict() {
            Verdict::Failure(reasons) => reasons.clone(),
            other => panic!("expected a failure, got {other:?}"),
        }
    }

    const BOX_AHEAD: &str = r#"
[scenario]
name = "t"
[[world.boxes]]
name = "crate"
centre = [2.0, 0.0]
size_m = [0.5, 0.5, 0.9]
"#;

    #[test]
    fn quad_geometry() {
        let unit = box_corners([0.0, 0.0], 0.0, [0.5, 0.5, 0.5]);
        let far = box_corners([3.0, 0.0], 0.0, [0.5, 0.5, 0.5]);
        let (d, p) = polygon_distance(&unit, &far);
        assert!((d - 2.0).abs() < 1e-12, "{d}");
        assert!((p[0] - 2.5).abs() < 1e-12, "{p:?}");
        assert!(overlap_point(&unit, &far).is_none());
        // a diamond whose corner pokes into the square, no corner of the square inside it
        let diamond = box_corners([1.2, 0.0], std::f64::consts::FRAC_PI_4, [0.5, 0.5, 0.5]);
        let p = overlap_point(&unit, &diamond).unwrap();
        assert!(
            quad_contains(&unit, p) && quad_contains(&diamond, p),
            "{p:?}"
        );
        // a cross: two long thin bars, no corner inside the other
        let bar_x = box_corners([0.0, 0.0], 0.0, [2.0, 0.1, 0.5]);
        let bar_y = box_corners([0.0, 0.0], 0.0, [0.1, 2.0, 0.5]);
        assert!(overlap_point(&bar_x, &bar_y).is_some());
        assert!((angle_diff(3.0, -3.0) - (std::f64::consts::TAU - 6.0)).abs() < 1e-12);
    }

    #[test]
    fn a_corner_touching_a_box_corner_is_a_contact() {
        // The box's corner at (1.0, 0.5); the footprint's front-left corner is at
        // (x + 0.85, y + 0.32): the two meet corner to corner only.
        let text = r#"
[scenario]
name = "t"
[[world.boxes]]
name = "corner"
centre = [1.5, 1.0]
size_m = [1.0, 1.0, 0.9]
"#;
        let mut r = referee(text);
        // front-left corner at (0.99, 0.49): 1.4 cm from the box's corner (1.0, 0.5)
        r.observe(&sample(0.0, 0.14, 0.17, 0.0, 0.0)).unwrap();
        assert_eq!(r.verdict(), &Verdict::Undecided);
        let c = r.report().min_clearance.clone().unwrap();
        assert!((c.distance_m - 0.01f64.hypot(0.01)).abs() < 1e-9, "{c:?}");
        assert_eq!(c.point_m, [1.0, 0.5]);
        assert_eq!(c.item, "'corner' (world.boxes[0])");
        // corner into corner by 1 mm
        r.observe(&sample(0.1, 0.151, 0.181, 0.0, 0.0)).unwrap();
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].starts_with("collision with 'corner' (world.boxes[0]) at t = 0.10 s"),
            "{reasons:?}"
        );
        let contact = r.report().first_contact.clone().unwrap();
        assert!(
            (contact.point_m[0] - 1.0).abs() < 2e-3 && (contact.point_m[1] - 0.5).abs() < 2e-3,
            "{contact:?}"
        );
        assert_eq!(r.report().min_clearance.as_ref().unwrap().distance_m, 0.0);
    }

    #[test]
    fn a_sweep_through_a_thin_wall_is_caught() {
        let text = r#"
[scenario]
name = "t"
[[world.walls]]
name = "thin"
from = [3.0, -2.0]
to = [3.0, 2.0]
thickness_m = 0.02
"#;
        let mut r = referee(text);
        r.observe(&sample(0.0, 0.0, 0.0, 0.0, 0.5)).unwrap();
        assert_eq!(r.verdict(), &Verdict::Undecided);
        // one state later the whole footprint is beyond the wall: only the sweep sees it
        r.observe(&sample(1.0, 5.0, 0.0, 0.0, 0.5)).unwrap();
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].starts_with("collision with 'thin' (world.walls[0])"),
            "{reasons:?}"
        );
        let contact = r.report().first_contact.clone().unwrap();
        // first contact where the front (0.85 m ahead) meets the wall face at x = 2.99,
        // within one 2 cm step
        assert!(
            (contact.base.x_m + 0.85 - 2.99).abs() <= SWEEP_STEP_M,
            "{contact:?}"
        );
        assert!(contact.t_s > 0.0 && contact.t_s < 1.0, "{contact:?}");
    }

    #[test]
    fn a_turn_on_the_spot_sweeps_the_corners() {
        // a box beside the chair, clear of the footprint at yaw 0 and at yaw pi, but in
        // the way of the front corners while turning
        let text = r#"
[scenario]
name = "t"
[[world.boxes]]
centre = [0.0, 0.8]
size_m = [0.2, 0.2, 0.9]
"#;
        let mut r = referee(text);
        r.observe(&sample(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        r.observe(&sample(0.1, 0.0, 0.0, std::f64::consts::PI - 0.01, 0.0))
            .unwrap();
        let reasons = failure_reasons(&r);
        assert!(reasons[0].contains("world.boxes[0]"), "{reasons:?}");
    }

    #[test]
    fn a_moving_box_is_checked_where_it_is_at_that_time() {
        // a person crossing at x = 2: at y = 3 until t = 2 s, then walking to y = -3 at 1 m/s
        let text = r#"
[scenario]
name = "t"
[[world.movers]]
name = "person"
size_m = [0.4, 0.5, 1.7]
from = [2.0, 3.0]
to = [2.0, -3.0]
speed_mps = 1.0
start_s = 2.0
"#;
        // standing at x = 0.8 (front at 1.65, 15 cm short of the person's back at 1.8):
        // the person walks past in front; no contact
        let mut r = referee(text);
        let mut t = 0.0;
        while t < 10.0 {
            r.observe(&sample(t, 0.8, 0.0, 0.0, 0.0)).unwrap();
            t += 0.02;
        }
        assert_eq!(r.verdict(), &Verdict::Undecided);
        let c = r.report().min_clearance.clone().unwrap();
        assert!((c.distance_m - 0.15).abs() < 1e-9, "{c:?}");
        assert!(c.t_s > 4.4 && c.t_s < 5.6, "{c:?}");
        assert_eq!(c.item, "'person' (world.movers[0])");
        // standing at x = 1.2, the person walks into the chair at about t = 2 + 3 - 0.57
        let mut r = referee(text);
        let mut t = 0.0;
        while t < 10.0 && !r.verdict().is_decided() {
            r.observe(&sample(t, 1.2, 0.0, 0.0, 0.0)).unwrap();
            t += 0.02;
        }
        let contact = r.report().first_contact.clone().unwrap();
        assert_eq!(contact.item, "'person' (world.movers[0])");
        // the person's near edge (y - 0.25) meets the footprint's left side (0.32)
        assert!(
            (contact.t_s - (2.0 + 3.0 - 0.57)).abs() < 0.03,
            "{contact:?}"
        );
    }

    #[test]
    fn a_drop_off_is_a_fall() {
        let text = r#"
[scenario]
name = "t"
[[world.drops]]
name = "step"
min = [3.0, -1.0]
max = [8.0, 1.0]
depth_m = 0.1
"#;
        let mut r = referee(text);
        drive(&mut r, 0.0, 0.0, 0.0, 0.5, 10.0);
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].starts_with("fall into drop-off 'step' (world.drops[0])"),
            "{reasons:?}"
        );
        let contact = r.report().first_contact.clone().unwrap();
        assert!(
            (contact.base.x_m + 0.85 - 3.0).abs() <= SWEEP_STEP_M,
            "{contact:?}"
        );
    }

    #[test]
    fn high_bars_pass_over_the_chair_low_bars_do_not() {
        let bar = |h: f64| {
            format!(
                "[scenario]\nname = \"t\"\n[[world.bars]]\nname = \"bar\"\nfrom = [2, 1]\nto = [2, -1]\nheight_m = {h}\n"
            )
        };
        let mut r = referee(&bar(1.40));
        drive(&mut r, 0.0, 0.0, 0.0, 0.5, 8.0);
        assert_eq!(r.verdict(), &Verdict::Undecided);
        let mut r = referee(&bar(1.20));
        drive(&mut r, 0.0, 0.0, 0.0, 0.5, 8.0);
        assert!(failure_reasons(&r)[0].starts_with("collision with 'bar'"));
    }

    const GAP: &str = r#"
[scenario]
name = "t"
[start]
x_m = 0.0
[goal]
x_m = 6.0
y_m = 0.0
radius_m = 0.5
[criteria]
outcome = "reach_goal"
through = "gap"
time_limit_s = 30
[[criteria.passage]]
name = "gap"
from = [2.75, 0.5]
to = [2.75, -0.5]
[[criteria.passage]]
name = "elsewhere"
from = [2.75, 3.0]
to = [2.75, 2.0]
[[world.boxes]]
name = "left-box"
centre = [2.75, 0.75]
size_m = [0.5, 0.5, 0.9]
[[world.boxes]]
name = "right-box"
centre = [2.75, -0.75]
size_m = [0.5, 0.5, 0.9]
"#;

    #[test]
    fn reaching_the_goal_through_the_passage_is_a_success() {
        let mut r = referee(GAP);
        let mut stopped = sample(0.0, 0.0, 0.0, 0.0, 0.0);
        stopped.gate = GateState::Stopped;
        stopped.stop_reason = StopReason::Startup;
        r.observe(&stopped).unwrap();
        drive(&mut r, 0.5, 0.0, 0.0, 0.5, 20.0);
        assert_eq!(r.verdict(), &Verdict::Success);
        let rep = r.report();
        assert_eq!(rep.crossings.len(), 1, "{:?}", rep.crossings);
        assert_eq!(rep.crossings[0].passage, "gap");
        assert!(rep.crossings[0].towards_goal);
        assert!((rep.crossings[0].t_s - (0.5 + 2.75 / 0.5)).abs() < 0.03);
        // the base enters the disc at x = 5.5
        assert!((rep.time_to_goal_s.unwrap() - (0.5 + 5.5 / 0.5)).abs() < 0.03);
        assert!(rep.decided_t_s.is_some());
        // the gap is 1.0 m, the chair 0.64 m: 18 cm on each side
        let c = rep.min_clearance.clone().unwrap();
        assert!((c.distance_m - 0.18).abs() < 1e-9, "{c:?}");
        assert_eq!(rep.stops.len(), 1);
        assert_eq!(rep.stops[0].reason, "startup");
    }

    #[test]
    fn crossing_direction_counts() {
        // forward through the gap, back again, then around by y = 2.5 ("elsewhere") to the
        // goal: the last crossing of the gap went away from the goal
        let mut r = referee(&GAP.replace("time_limit_s = 30", "time_limit_s = 100"));
        let mut t = 0.0;
        let path: [[f64; 2]; 6] = [
            [0.0, 0.0],
            [4.0, 0.0],
            [1.0, 0.0],
            [1.0, 2.5],
            [5.0, 2.5],
            [6.0, 0.0],
        ];
        for leg in path.windows(2) {
            let (a, b) = (leg[0], leg[1]);
            let n = ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.01) as usize;
            for k in 0..n {
                let f = k as f64 / n as f64;
                let x = a[0] + f * (b[0] - a[0]);
                let y = a[1] + f * (b[1] - a[1]);
                // drive along the leg sideways-safe: yaw along the leg
                let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
                let _ = r.observe(&sample(t, x, y, if b[0] < a[0] { 0.0 } else { yaw }, 0.5));
                t += 0.02;
            }
        }
        let rep = r.report();
        let gap: Vec<bool> = rep
            .crossings
            .iter()
            .filter(|c| c.passage == "gap")
            .map(|c| c.towards_goal)
            .collect();
        assert_eq!(gap, vec![true, false], "{:?}", rep.crossings);
        assert!(rep
            .crossings
            .iter()
            .any(|c| c.passage == "elsewhere" && c.towards_goal));
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].contains("last crossing of passage 'gap'"),
            "{reasons:?}"
        );
    }

    #[test]
    fn reaching_the_goal_without_the_passage_fails() {
        let text = GAP.replace(
            "[[world.boxes]]\nname = \"left-box\"\ncentre = [2.75, 0.75]",
            "[[world.boxes]]\nname = \"left-box\"\ncentre = [2.75, 5.75]",
        );
        // past the gap on its left (the left box moved away), then to the goal
        let mut r = referee(&text);
        let mut t = 0.0;
        for k in 0..700 {
            let x = k as f64 * 0.01;
            let y = if x < 4.0 { 1.2 } else { 1.2 - (x - 4.0) * 0.6 };
            let _ = r.observe(&sample(t, x, y.max(0.0), 0.0, 0.5));
            t += 0.02;
        }
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].contains("without crossing passage 'gap'"),
            "{reasons:?}"
        );
        assert!(r.report().time_to_goal_s.is_some());
    }

    #[test]
    fn the_time_limit_fails_an_undecided_run() {
        let mut r = referee(GAP);
        let mut t = 0.0;
        while t < 30.0 {
            r.observe(&sample(t, 0.0, 0.0, 0.0, 0.0)).unwrap();
            t += 0.5;
        }
        assert_eq!(r.verdict(), &Verdict::Undecided);
        r.observe(&sample(30.5, 0.0, 0.0, 0.0, 0.0)).unwrap();
        let reasons = failure_reasons(&r);
        assert_eq!(
            reasons,
            vec!["the goal was not reached within the time limit of 30 s (nearest: 6.00 m from its centre)".to_string()]
        );
        assert_eq!(r.report().decided_t_s, Some(30.0));
        // finish() past the limit decides too; before it, the run stays undecided
        let mut r = referee(GAP);
        r.observe(&sample(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(r.finish(10.0), &Verdict::Undecided);
        assert!(matches!(r.finish(31.0), Verdict::Failure(_)));
    }

    #[test]
    fn clearance_below_the_minimum_fails() {
        let text = GAP.replace(
            "time_limit_s = 30",
            "time_limit_s = 30\nmin_clearance_m = 0.2",
        );
        let mut r = referee(&text);
        drive(&mut r, 0.0, 0.0, 0.0, 0.5, 20.0);
        let reasons = failure_reasons(&r);
        assert!(reasons[0].starts_with("clearance 0.19"), "{reasons:?}");
        assert!(
            reasons[0].contains("below min_clearance_m 0.2"),
            "{reasons:?}"
        );
    }

    const STOP: &str = r#"
[scenario]
name = "t"
[criteria]
outcome = "stop_before"
obstacle = "bar"
time_limit_s = 30
settle_s = 2.0
stop_within_m = 1.0
[[world.bars]]
name = "bar"
from = [3.0, 0.6]
to = [3.0, -0.6]
height_m = 1.2
"#;

    #[test]
    fn a_standstill_before_the_obstacle_is_a_success() {
        let mut r = referee(STOP);
        // standing at the start (front 2.15 m from the bar) is not a stop before it
        let mut t = 0.0;
        while t < 5.0 {
            r.observe(&sample(t, 0.0, 0.0, 0.0, 0.0)).unwrap();
            t += 0.02;
        }
        assert_eq!(r.verdict(), &Verdict::Undecided);
        // drive to 0.5 m before the bar (front at 2.5 m), then stand
        drive(&mut r, 5.0, 0.0, 0.0, 0.5, 5.0 + 1.3 / 0.5);
        let x = 1.3;
        let mut stop = sample(t, x, 0.0, 0.0, 0.0);
        stop.gate = GateState::Stopping;
        stop.stop_reason = StopReason::CommandedStop;
        stop.drive_reason = Some(DriveReason::ObstacleTooClose);
        let t0 = 5.0 + 1.3 / 0.5 + 0.02;
        let mut t = t0;
        while !r.verdict().is_decided() && t < t0 + 5.0 {
            stop.t_s = t;
            stop.gate = if t > t0 + 0.2 {
                GateState::Stopped
            } else {
                GateState::Stopping
            };
            r.observe(&stop).unwrap();
            t += 0.02;
        }
        assert_eq!(r.verdict(), &Verdict::Success);
        assert!((r.report().decided_t_s.unwrap() - (t0 + 2.0)).abs() < 0.03);
        // the standstill's distance: the footprint's front (0.85 m ahead of the base at
        // 1.3 m) to the bar's face (2.975 m)
        let d = r.report().stop_distance_m.unwrap();
        assert!((d - 0.825).abs() < 0.01, "{d}");
        // stopping -> stopped with the same reason is one stop
        assert_eq!(r.report().stops.len(), 1, "{:?}", r.report().stops);
        assert_eq!(
            r.report().stops[0].reason,
            "commanded_stop: obstacle_too_close"
        );
    }

    #[test]
    fn a_short_standstill_does_not_count_and_running_into_it_fails() {
        let mut r = referee(STOP);
        drive(&mut r, 0.0, 0.0, 0.0, 0.5, 2.6);
        let x = r.report().min_clearance.as_ref().unwrap().base.x_m;
        let mut t = 2.62;
        for _ in 0..50 {
            r.observe(&sample(t, x, 0.0, 0.0, 0.0)).unwrap();
            t += 0.02;
        }
        assert_eq!(r.verdict(), &Verdict::Undecided);
        drive(&mut r, t, x, 0.0, 0.5, t + 5.0);
        assert!(failure_reasons(&r)[0].starts_with("collision with 'bar' (world.bars[0])"));
    }

    #[test]
    fn a_standstill_only_a_reason_explains_is_kept_with_its_length() {
        let mut r = referee(BOX_AHEAD);
        // 50 states a second; state k at t = k / 50 s
        let t = |k: u32| f64::from(k) * 0.02;
        let feed = |r: &mut Referee,
                    ks: std::ops::Range<u32>,
                    yaw: &dyn Fn(f64) -> f64,
                    gate: GateState,
                    stop_reason: StopReason,
                    why: DriveReason| {
            for k in ks {
                r.observe(&ChairSample {
                    gate,
                    stop_reason,
                    drive_reason: Some(why),
                    ..sample(t(k), 0.0, 0.0, yaw(t(k)), 0.0)
                })
                .unwrap();
            }
        };
        let (driving, none, freespace) =
            (GateState::Driving, StopReason::None, DriveReason::Freespace);
        let turned = 0.3 * 5.0;
        // 0-2 s heading for a freespace, standing: unexplained (the state at 2 s is the
        // last still one)
        feed(&mut r, 0..100, &|_| 0.0, driving, none, freespace);
        // 2-7 s turning in place at 0.3 rad/s: not a standstill
        feed(
            &mut r,
            100..350,
            &|t| 0.3 * (t - 2.0),
            driving,
            none,
            freespace,
        );
        // 7-13 s stopped for an obstacle: a named stop
        let (stopped, obstacle) = (GateState::Stopped, DriveReason::ObstacleTooClose);
        feed(
            &mut r,
            350..650,
            &|_| turned,
            stopped,
            StopReason::CommandedStop,
            obstacle,
        );
        // 13-15 s in user mode, the user holding still: the user's choice
        feed(
            &mut r,
            650..750,
            &|_| turned,
            driving,
            none,
            DriveReason::UserCommand,
        );
        // 15-17 s the recovery's wait: a named, bounded phase
        let recovering = DriveReason::Recovering;
        feed(&mut r, 750..850, &|_| turned, driving, none, recovering);
        // 17-20.5 s heading for a freespace again, standing: the longest
        feed(&mut r, 850..1025, &|_| turned, driving, none, freespace);
        let l = r.report().longest_unexplained_standstill.unwrap();
        assert!((l.from_t_s - 17.0).abs() < 1e-9, "{l:?}");
        assert!((l.duration_s - 3.48).abs() < 1e-9, "{l:?}");
        // 20.5-25 s in auto with no passable freespace, commanded to zero speed but not
        // stopped: a freeze too (the staggered boxes' standstill of issue 19)
        let nothing = DriveReason::NoPassableFreespace;
        feed(&mut r, 1025..1250, &|_| turned, driving, none, nothing);
        let l = r.report().longest_unexplained_standstill.unwrap();
        assert!(
            (l.from_t_s - 17.0).abs() < 1e-9,
            "one standstill, two reasons: {l:?}"
        );
        assert!((l.duration_s - 7.98).abs() < 1e-9, "{l:?}");
    }

    #[test]
    fn a_standstill_is_as_long_as_it_lasted() {
        let mut r = referee(BOX_AHEAD);
        for k in 0..=100u32 {
            r.observe(&ChairSample {
                drive_reason: Some(DriveReason::Freespace),
                ..sample(f64::from(k) * 0.02, 0.0, 0.0, 0.0, 0.0)
            })
            .unwrap();
        }
        let l = r.report().longest_unexplained_standstill.unwrap();
        assert!(
            l.from_t_s == 0.0 && (l.duration_s - 2.0).abs() < 1e-9,
            "{l:?}"
        );
        // a drive ends it; the longest is kept
        r.observe(&ChairSample {
            drive_reason: Some(DriveReason::Freespace),
            ..sample(2.04, 0.01, 0.0, 0.0, 0.3)
        })
        .unwrap();
        assert_eq!(r.report().longest_unexplained_standstill, Some(l));
    }

    #[test]
    fn without_criteria_only_collisions_count() {
        let mut r = referee(BOX_AHEAD);
        assert!(r.criteria().is_none());
        let mut t = 0.0;
        while t < 100.0 {
            r.observe(&sample(t, 0.0, 0.0, 0.0, 0.0)).unwrap();
            t += 1.0;
        }
        assert_eq!(r.finish(1000.0), &Verdict::Undecided);
        drive(&mut r, 100.0, 0.0, 0.0, 0.5, 110.0);
        assert!(failure_reasons(&r)[0].starts_with("collision with 'crate'"));
    }

    #[test]
    fn bad_samples_are_typed_errors() {
        let mut r = referee(BOX_AHEAD);
        r.observe(&sample(1.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            r.observe(&sample(0.5, 0.0, 0.0, 0.0, 0.0)).unwrap_err(),
            RefereeError::OutOfOrder {
                t_s: 0.5,
                previous_t_s: 1.0
            }
        );
        let err = r
            .observe(&sample(2.0, f64::NAN, 0.0, 0.0, 0.0))
            .unwrap_err();
        assert!(err.to_string().contains("x_m = NaN"), "{err}");
        assert_eq!(r.report().samples, 1);
    }

    #[test]
    fn a_box_over_the_start_is_a_collision_at_once() {
        let text = "[scenario]\nname = \"t\"\n[[world.boxes]]\ncentre = [0.3, 0]\nsize_m = [0.2, 0.2, 0.5]\n";
        let mut r = referee(text);
        r.observe(&sample(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        let reasons = failure_reasons(&r);
        assert!(
            reasons[0].starts_with("collision with world.boxes[0] at t = 0.00 s"),
            "{reasons:?}"
        );
        assert_eq!(r.report().decided_t_s, Some(0.0));
    }
}
