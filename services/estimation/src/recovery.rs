//! Recovery, never a silent standstill: what the autonomous mode does when the planner
//! ([`crate::planner`]) finds no trajectory that brings the chair nearer its target.
//!
//! A pure state machine: [`Recovery::step`] takes this frame's plans (forward, turning in
//! place either way, backing up), whether a mover blocks the way (the dynamic freespace is
//! not passable) and the chair's pose, and returns an [`Action`]. In order:
//! 1. **wait** while a mover blocks the way, at most `recovery_wait_s` (a person who steps
//!    aside is waited for; one who stays is not);
//! 2. **look**: turn in place (only where the whole footprint can turn, checked by the
//!    planner against the local map), at most `recovery_turn_deg`, the way the planner
//!    finds cheaper; turning shows the camera more of the room, which fills the map;
//! 3. **back up** at most `recovery_reverse_m`, only over cells seen free (the trail the
//!    chair came along);
//! 4. **look** the other way, at most twice `recovery_turn_deg` (less than half a turn);
//! 5. **hand over**: stop with `no_way_found` until the user takes over or the forward plan
//!    has made progress in [`RESUME_FRAMES`] frames in a row (the way opened).
//!
//! At every step a forward plan with progress ends the recovery; a recovery that begins
//! near where the last one began (the way that opened closed again) counts on, and after
//! [`MAX_CYCLES`] of them the chair hands over at once.

use crate::config::EstimationConfig;
use crate::local_map::Pose;
use crate::planner::{PlanOutcome, Trajectory};
use crate::tracks::wrap_angle_rad;

/// Frames in a row with a forward plan that makes progress before a handed-over chair
/// drives on by itself.
pub const RESUME_FRAMES: u32 = 15;

/// A recovery that begins within this of where the last one began, metres, continues the
/// count of [`MAX_CYCLES`]: a way that opens while looking and closes again as soon as the
/// chair drives on is no way.
pub const CYCLE_RADIUS_M: f64 = 0.5;

/// Recoveries in a row near one place before the chair hands over at once.
pub const MAX_CYCLES: u32 = 3;

/// What the chair does this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// follow the forward plan
    Drive(Trajectory),
    /// stand and wait for a mover
    Wait,
    /// turn in place at this yaw rate, rad/s
    Turn(f32),
    /// back up straight at this speed, m/s (negative)
    Reverse(f32),
    /// stop and hand over to the user (`no_way_found`)
    Handover,
}

/// Where the recovery is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// driving by the forward plan
    Driving,
    /// waiting for a mover since this stamp
    Waiting {
        /// when the wait began, ns
        since_ns: u64,
    },
    /// turning in place to look
    Looking {
        /// heading when the look began, radians
        start_yaw_rad: f64,
        /// +1 left, -1 right, 0 not chosen yet
        way: f32,
        /// the second look (after backing up)
        second: bool,
    },
    /// backing up
    Backing {
        /// where the backing began (world x, y)
        start: (f64, f64),
        /// the way the first look turned (the second turns the other way)
        first_way: f32,
    },
    /// handed over to the user
    Handover {
        /// forward plans with progress in a row
        good_frames: u32,
    },
}

/// This frame's plans, as [`Recovery::step`] reads them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plans {
    /// forward arcs
    pub forward: PlanOutcome,
    /// turning in place to the left
    pub left: PlanOutcome,
    /// turning in place to the right
    pub right: PlanOutcome,
    /// backing up straight
    pub reverse: PlanOutcome,
}

/// The recovery state machine. See the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recovery {
    phase: Phase,
    /// where the last recovery began (world x, y)
    last_start: Option<(f64, f64)>,
    /// recoveries begun in a row within [`CYCLE_RADIUS_M`] of each other
    cycles: u32,
}

impl Default for Recovery {
    fn default() -> Self {
        Self::new()
    }
}

fn admissible(o: PlanOutcome) -> Option<Trajectory> {
    match o {
        PlanOutcome::Drive(t) | PlanOutcome::NoProgress(t) => Some(t),
        PlanOutcome::Blocked => None,
    }
}

impl Recovery {
    /// Driving.
    pub fn new() -> Self {
        Self {
            phase: Phase::Driving,
            last_start: None,
            cycles: 0,
        }
    }

    /// Where the recovery is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Back to driving (the user took over, the goal changed).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// One frame. See the module documentation.
    pub fn step(
        &mut self,
        now_ns: u64,
        pose: Pose,
        plans: &Plans,
        mover_blocks: bool,
        cfg: &EstimationConfig,
    ) -> Action {
        let progress = match plans.forward {
            PlanOutcome::Drive(t) => Some(t),
            _ => None,
        };
        // a chosen look direction: the cheaper admissible turn
        let look_way = || match (admissible(plans.left), admissible(plans.right)) {
            (Some(l), Some(r)) => {
                if l.score <= r.score {
                    1.0
                } else {
                    -1.0
                }
            }
            (Some(_), None) => 1.0,
            (None, Some(_)) => -1.0,
            (None, None) => 0.0,
        };
        let turn_rate = 0.5 * cfg.max_yaw_rate_radps;
        // a few transitions can follow each other in one frame; bounded
        for _ in 0..6 {
            match self.phase {
                Phase::Handover { good_frames } => {
                    if progress.is_some() {
                        if good_frames + 1 >= RESUME_FRAMES {
                            self.phase = Phase::Driving;
                            continue;
                        }
                        self.phase = Phase::Handover {
                            good_frames: good_frames + 1,
                        };
                    } else {
                        self.phase = Phase::Handover { good_frames: 0 };
                    }
                    return Action::Handover;
                }
                _ if progress.is_some() => {
                    self.phase = Phase::Driving;
                    // progress is Some here
                    return progress.map_or(Action::Wait, Action::Drive);
                }
                Phase::Driving => {
                    let here = (pose.0, pose.1);
                    let near = self
                        .last_start
                        .is_some_and(|s| (s.0 - here.0).hypot(s.1 - here.1) < CYCLE_RADIUS_M);
                    self.cycles = if near { self.cycles + 1 } else { 1 };
                    self.last_start = Some(here);
                    if self.cycles > MAX_CYCLES {
                        self.phase = Phase::Handover { good_frames: 0 };
                        continue;
                    }
                    self.phase = if mover_blocks {
                        Phase::Waiting { since_ns: now_ns }
                    } else {
                        Phase::Looking {
                            start_yaw_rad: pose.2,
                            way: 0.0,
                            second: false,
                        }
                    };
                }
                Phase::Waiting { since_ns } => {
                    let waited_s = now_ns.saturating_sub(since_ns) as f64 * 1.0e-9;
                    if mover_blocks && waited_s < f64::from(cfg.recovery_wait_s) {
                        return Action::Wait;
                    }
                    self.phase = Phase::Looking {
                        start_yaw_rad: pose.2,
                        way: 0.0,
                        second: false,
                    };
                }
                Phase::Looking {
                    start_yaw_rad,
                    way,
                    second,
                } => {
                    let way = if way == 0.0 { look_way() } else { way };
                    // the second look sweeps the other side too (less than half a turn:
                    // the angle turned is measured wrapped)
                    let limit = f64::from(cfg.recovery_turn_deg.to_radians())
                        * if second { 2.0 } else { 1.0 };
                    let limit = limit.min(179f64.to_radians());
                    let turned = wrap_angle_rad(pose.2 - start_yaw_rad).abs();
                    let can = if way > 0.0 {
                        admissible(plans.left).is_some()
                    } else {
                        way < 0.0 && admissible(plans.right).is_some()
                    };
                    if can && turned < limit {
                        self.phase = Phase::Looking {
                            start_yaw_rad,
                            way,
                            second,
                        };
                        return Action::Turn(way * turn_rate);
                    }
                    self.phase = if second {
                        Phase::Handover { good_frames: 0 }
                    } else {
                        Phase::Backing {
                            start: (pose.0, pose.1),
                            first_way: way,
                        }
                    };
                }
                Phase::Backing { start, first_way } => {
                    let backed = (pose.0 - start.0).hypot(pose.1 - start.1);
                    if backed < f64::from(cfg.recovery_reverse_m)
                        && admissible(plans.reverse).is_some()
                    {
                        return Action::Reverse(-cfg.recovery_reverse_speed_mps);
                    }
                    self.phase = Phase::Looking {
                        start_yaw_rad: pose.2,
                        way: if first_way == 0.0 { 0.0 } else { -first_way },
                        second: true,
                    };
                }
            }
        }
        self.phase = Phase::Handover { good_frames: 0 };
        Action::Handover
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(score: f32) -> Trajectory {
        Trajectory {
            speed_mps: 0.3,
            score,
            ..Trajectory::default()
        }
    }

    fn plans(forward: PlanOutcome, left: bool, right: bool, reverse: bool) -> Plans {
        let or_blocked = |ok: bool, s: f32| {
            if ok {
                PlanOutcome::NoProgress(t(s))
            } else {
                PlanOutcome::Blocked
            }
        };
        Plans {
            forward,
            left: or_blocked(left, 1.0),
            right: or_blocked(right, 2.0),
            reverse: or_blocked(reverse, 1.0),
        }
    }

    const S: u64 = 1_000_000_000;

    #[test]
    fn progress_drives() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let p = plans(PlanOutcome::Drive(t(0.5)), true, true, true);
        assert_eq!(
            r.step(0, (0.0, 0.0, 0.0), &p, false, &cfg),
            Action::Drive(t(0.5))
        );
        assert_eq!(r.phase(), Phase::Driving);
    }

    #[test]
    fn a_mover_is_waited_for_then_the_chair_looks() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let stuck = plans(PlanOutcome::NoProgress(t(3.0)), true, true, true);
        let pose = (0.0, 0.0, 0.0);
        assert_eq!(r.step(0, pose, &stuck, true, &cfg), Action::Wait);
        assert_eq!(r.step(4 * S, pose, &stuck, true, &cfg), Action::Wait);
        // 5 s: look, the cheaper way (left)
        assert!(matches!(r.step(5 * S, pose, &stuck, true, &cfg), Action::Turn(w) if w > 0.0));
    }

    #[test]
    fn a_dead_end_looks_backs_up_looks_again_and_hands_over() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let stuck = plans(PlanOutcome::NoProgress(t(3.0)), true, true, true);
        let mut pose = (0.0, 0.0, 0.0);
        let mut now = 0;
        let mut seen = Vec::new();
        for _ in 0..2000 {
            let a = r.step(now, pose, &stuck, false, &cfg);
            match a {
                Action::Turn(w) => pose.2 += f64::from(w) / 15.0,
                Action::Reverse(v) => pose.0 += f64::from(v) / 15.0,
                Action::Handover => break,
                other => panic!("{other:?}"),
            }
            let kind = std::mem::discriminant(&a);
            if seen.last() != Some(&kind) {
                seen.push(kind);
            }
            now += S / 15;
        }
        assert_eq!(r.phase(), Phase::Handover { good_frames: 0 });
        // look, back up, look
        assert_eq!(seen.len(), 3, "{seen:?}");
        assert!(pose.0 <= -0.29, "backed {}", pose.0);
        // a way that opens for RESUME_FRAMES frames in a row ends the handover
        let open = plans(PlanOutcome::Drive(t(0.1)), true, true, true);
        for _ in 1..RESUME_FRAMES {
            assert_eq!(r.step(now, pose, &open, false, &cfg), Action::Handover);
        }
        assert_eq!(r.step(now, pose, &open, false, &cfg), Action::Drive(t(0.1)));
    }

    #[test]
    fn a_way_that_keeps_closing_hands_over() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let stuck = plans(PlanOutcome::NoProgress(t(3.0)), true, true, true);
        let open = plans(PlanOutcome::Drive(t(0.1)), true, true, true);
        let pose = (0.0, 0.0, 0.0);
        for _ in 0..MAX_CYCLES {
            assert!(matches!(
                r.step(0, pose, &stuck, false, &cfg),
                Action::Turn(_)
            ));
            assert!(matches!(
                r.step(0, pose, &open, false, &cfg),
                Action::Drive(_)
            ));
        }
        assert_eq!(r.step(0, pose, &stuck, false, &cfg), Action::Handover);
    }

    #[test]
    fn with_nothing_admissible_the_chair_hands_over_at_once() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let stuck = plans(PlanOutcome::Blocked, false, false, false);
        assert_eq!(
            r.step(0, (0.0, 0.0, 0.0), &stuck, false, &cfg),
            Action::Handover
        );
    }

    #[test]
    fn a_look_stops_where_the_footprint_can_turn_no_further() {
        let cfg = EstimationConfig::default();
        let mut r = Recovery::new();
        let stuck = plans(PlanOutcome::NoProgress(t(3.0)), true, false, true);
        let pose = (0.0, 0.0, 0.0);
        assert!(matches!(r.step(0, pose, &stuck, false, &cfg), Action::Turn(w) if w > 0.0));
        // the left turn becomes blocked: back up
        let blocked = plans(PlanOutcome::NoProgress(t(3.0)), false, false, true);
        assert!(matches!(r.step(S, pose, &blocked, false, &cfg), Action::Reverse(v) if v < 0.0));
    }
}
