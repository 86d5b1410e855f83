//! Command windows: filtered head angles to a window class and proportional commands
//! (`algorithms.md` section 7).
//!
//! Per axis: `|angle| < neutral_deg` is neutral; `neutral_deg..=command_max_deg` is a
//! command, proportional from 0 at `neutral_deg` to +-1 at `command_max_deg`; beyond
//! `command_max_deg` the posture is rejected as not intentional (a dropped head). The axis
//! with the larger angle decides: when it is rejected, nothing is commanded; when both axes
//! are in their command window, only the larger one commands. Pitch gives `forward_cmd`
//! (forward positive), roll gives `turn_cmd` (left positive).

use ipc_types::HeadWindow;
use serde::{Deserialize, Serialize};

use crate::sensor::Axis;

/// The window limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowConfig {
    /// below this angle the head is neutral, degrees
    pub neutral_deg: f64,
    /// above this angle the posture is rejected; the command is full here, degrees
    pub command_max_deg: f64,
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            neutral_deg: 10.0,
            command_max_deg: 40.0,
        }
    }
}

impl WindowConfig {
    /// Every problem, each naming the field and the value; empty when valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(self.neutral_deg > 0.0 && self.neutral_deg < 90.0) {
            p.push(format!(
                "neutral_deg = {} must be in (0, 90)",
                self.neutral_deg
            ));
        }
        if !(self.command_max_deg > 0.0 && self.command_max_deg <= 90.0) {
            p.push(format!(
                "command_max_deg = {} must be in (0, 90]",
                self.command_max_deg
            ));
        }
        // (NaN fails the checks above)
        if self.neutral_deg.is_finite()
            && self.command_max_deg.is_finite()
            && self.command_max_deg - self.neutral_deg < 1.0
        {
            p.push(format!(
                "command_max_deg = {} must be at least 1 deg above neutral_deg = {}",
                self.command_max_deg, self.neutral_deg
            ));
        }
        p
    }

    /// The window of one axis' angle (a NaN angle is rejected).
    pub fn classify(&self, angle_rad: f64) -> HeadWindow {
        let deg = angle_rad.to_degrees().abs();
        if deg < self.neutral_deg {
            HeadWindow::Neutral
        } else if deg <= self.command_max_deg {
            HeadWindow::Command
        } else {
            HeadWindow::Rejected
        }
    }

    /// The proportional command of one axis: 0 at `neutral_deg`, +-1 at `command_max_deg`,
    /// signed like the angle; 0 outside the command window.
    pub fn proportional(&self, angle_rad: f64) -> f64 {
        match self.classify(angle_rad) {
            HeadWindow::Command => {
                let deg = angle_rad.to_degrees();
                let share =
                    (deg.abs() - self.neutral_deg) / (self.command_max_deg - self.neutral_deg);
                share.clamp(0.0, 1.0).copysign(deg)
            }
            HeadWindow::Neutral | HeadWindow::Rejected => 0.0,
        }
    }

    /// The decision for both `[pitch, roll]` angles.
    pub fn decide(&self, angle_rad: [f64; 2]) -> HeadDecision {
        let [pitch, roll] = angle_rad;
        // NaN compares false: a NaN pitch makes roll dominant only if roll is not NaN.
        let dominant = if roll.abs() > pitch.abs() || pitch.is_nan() {
            Axis::Roll
        } else {
            Axis::Pitch
        };
        let window = self.classify(angle_rad[dominant.index()]);
        let cmd = match window {
            HeadWindow::Command => self.proportional(angle_rad[dominant.index()]),
            HeadWindow::Neutral | HeadWindow::Rejected => 0.0,
        };
        let (forward_cmd, turn_cmd) = match dominant {
            Axis::Pitch => (cmd, 0.0),
            Axis::Roll => (0.0, cmd),
        };
        HeadDecision {
            window,
            dominant,
            forward_cmd,
            turn_cmd,
        }
    }
}

/// What the head angles command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadDecision {
    /// the window of the dominant axis
    pub window: HeadWindow,
    /// the axis with the larger angle
    pub dominant: Axis,
    /// forward command in [-1, 1], forward positive
    pub forward_cmd: f64,
    /// turn command in [-1, 1], left positive
    pub turn_cmd: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rad(deg: f64) -> f64 {
        deg.to_radians()
    }

    #[test]
    fn windows_at_their_boundaries() {
        let w = WindowConfig::default();
        assert_eq!(w.classify(rad(0.0)), HeadWindow::Neutral);
        assert_eq!(w.classify(rad(9.999)), HeadWindow::Neutral);
        assert_eq!(w.classify(rad(-9.999)), HeadWindow::Neutral);
        assert_eq!(w.classify(rad(10.0)), HeadWindow::Command);
        assert_eq!(w.classify(rad(-10.0)), HeadWindow::Command);
        assert_eq!(w.classify(rad(40.0)), HeadWindow::Command);
        assert_eq!(w.classify(rad(40.001)), HeadWindow::Rejected);
        assert_eq!(w.classify(rad(-75.0)), HeadWindow::Rejected);
        assert_eq!(w.classify(f64::NAN), HeadWindow::Rejected);
    }

    #[test]
    fn command_is_proportional_from_zero_to_full() {
        let w = WindowConfig::default();
        assert_eq!(w.proportional(rad(5.0)), 0.0);
        assert!(w.proportional(rad(10.0)).abs() < 1e-12);
        assert!((w.proportional(rad(25.0)) - 0.5).abs() < 1e-12);
        assert!((w.proportional(rad(-25.0)) + 0.5).abs() < 1e-12);
        assert!((w.proportional(rad(40.0)) - 1.0).abs() < 1e-12);
        assert!((w.proportional(rad(-40.0)) + 1.0).abs() < 1e-12);
        assert_eq!(w.proportional(rad(41.0)), 0.0);
        assert_eq!(w.proportional(rad(-60.0)), 0.0);
    }

    #[test]
    fn the_larger_axis_decides() {
        let w = WindowConfig::default();
        // forward 25, left 15: forward only
        let d = w.decide([rad(25.0), rad(15.0)]);
        assert_eq!((d.window, d.dominant), (HeadWindow::Command, Axis::Pitch));
        assert!((d.forward_cmd - 0.5).abs() < 1e-12 && d.turn_cmd == 0.0);
        // right 31 beats backward 20
        let d = w.decide([rad(-20.0), rad(-31.0)]);
        assert_eq!((d.window, d.dominant), (HeadWindow::Command, Axis::Roll));
        assert!((d.turn_cmd + 0.7).abs() < 1e-12 && d.forward_cmd == 0.0);
        // a dropped head forward (60) with a small roll: rejected, nothing commanded
        let d = w.decide([rad(60.0), rad(20.0)]);
        assert_eq!(
            (d.window, d.forward_cmd, d.turn_cmd),
            (HeadWindow::Rejected, 0.0, 0.0)
        );
        // both neutral
        let d = w.decide([rad(3.0), rad(-4.0)]);
        assert_eq!(
            (d.window, d.forward_cmd, d.turn_cmd),
            (HeadWindow::Neutral, 0.0, 0.0)
        );
        // NaN never commands
        let d = w.decide([f64::NAN, rad(20.0)]);
        assert!(d.forward_cmd == 0.0);
        let d = w.decide([f64::NAN, f64::NAN]);
        assert_eq!(
            (d.window, d.forward_cmd, d.turn_cmd),
            (HeadWindow::Rejected, 0.0, 0.0)
        );
    }

    #[test]
    fn invalid_windows_are_listed() {
        let p = WindowConfig {
            neutral_deg: 0.0,
            command_max_deg: 95.0,
        }
        .problems();
        assert_eq!(p.len(), 2, "{p:?}");
        let p = WindowConfig {
            neutral_deg: 30.0,
            command_max_deg: 20.0,
        }
        .problems();
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("command_max_deg = 20"), "{p:?}");
        let p = WindowConfig {
            neutral_deg: f64::NAN,
            command_max_deg: 40.0,
        }
        .problems();
        assert!(p[0].starts_with("neutral_deg = NaN"), "{p:?}");
        assert!(WindowConfig::default().problems().is_empty());
    }

    proptest! {
        #[test]
        fn commands_stay_in_range_and_one_axis_at_most(p in -3.2f64..3.2, r in -3.2f64..3.2) {
            let d = WindowConfig::default().decide([p, r]);
            prop_assert!(d.forward_cmd.abs() <= 1.0 && d.turn_cmd.abs() <= 1.0);
            prop_assert!(d.forward_cmd == 0.0 || d.turn_cmd == 0.0);
            if d.window != HeadWindow::Command {
                prop_assert!(d.forward_cmd == 0.0 && d.turn_cmd == 0.0);
            }
        }

        #[test]
        fn command_grows_with_the_angle(a in 10.0f64..40.0, b in 10.0f64..40.0) {
            let w = WindowConfig::default();
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            prop_assert!(w.proportional(rad(lo)) <= w.proportional(rad(hi)) + 1e-12);
        }
    }
}
