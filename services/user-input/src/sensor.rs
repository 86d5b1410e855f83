//! The head accelerometer: voltage to head angle and back (`algorithms.md` section 7).
//!
//! A two-axis accelerometer worn on the head gives one voltage per axis, `rest_v` (about
//! 2.5 V) when the head is upright. Tilting moves the axis' voltage by `S * sin(angle)`,
//! with one sensitivity `S` (volts per g) per side of the axis, because the sensor and its
//! mounting are not symmetric (defaults: 1.7 V/g to the left and forward, 1.4 V/g to the
//! right and backward). The angle is
//!
//! ```text
//! asin model:    angle = asin(clamp((V - rest_v) / S, -1, 1))
//! linear model:  angle = clamp((V - rest_v) / S, -1, 1) * 90 deg     (the thesis's fit)
//! ```
//!
//! where `S` is the sensitivity of the side `V` lies on. Both agree at rest and at +-90 deg.
//!
//! Axis convention (as in `ipc_types::HeadCommand`): index 0 is pitch, forward positive;
//! index 1 is roll, left positive. A voltage above rest is forward (pitch) or left (roll).

use std::f64::consts::FRAC_PI_2;

use serde::{Deserialize, Serialize};

/// One of the sensor's two axes; the value is the index into `[pitch, roll]` arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// nodding: forward positive
    Pitch = 0,
    /// tilting sideways: left positive
    Roll = 1,
}

impl Axis {
    /// Both axes, in index order.
    pub const BOTH: [Axis; 2] = [Axis::Pitch, Axis::Roll];

    /// The index into `[pitch, roll]` arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Axis::Pitch => "pitch",
            Axis::Roll => "roll",
        }
    }
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How a voltage deflection becomes an angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorModelKind {
    /// `asin(dV / S)`: the accelerometer measures the sine of the tilt
    #[default]
    Asin,
    /// `dV / S * 90 deg`: the thesis's linear fit
    Linear,
}

/// One axis of the sensor: rest voltage and a sensitivity per side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisModel {
    /// voltage with the head upright, V
    pub rest_v: f64,
    /// sensitivity on the positive side (forward or left), V per g
    pub positive_v_per_g: f64,
    /// sensitivity on the negative side (backward or right), V per g
    pub negative_v_per_g: f64,
}

impl AxisModel {
    /// The head angle for a voltage, radians in [-pi/2, pi/2] (NaN for a NaN voltage).
    pub fn angle_rad(&self, voltage_v: f64, kind: SensorModelKind) -> f64 {
        let dv = voltage_v - self.rest_v;
        let s = if dv >= 0.0 {
            self.positive_v_per_g
        } else {
            self.negative_v_per_g
        };
        let ratio = (dv / s).clamp(-1.0, 1.0);
        match kind {
            SensorModelKind::Asin => ratio.asin(),
            SensorModelKind::Linear => ratio * FRAC_PI_2,
        }
    }

    /// The voltage the sensor gives at `angle_rad` (clamped to +-pi/2): the inverse of
    /// [`Self::angle_rad`], for the simulator.
    pub fn voltage_v(&self, angle_rad: f64, kind: SensorModelKind) -> f64 {
        let a = angle_rad.clamp(-FRAC_PI_2, FRAC_PI_2);
        let s = if a >= 0.0 {
            self.positive_v_per_g
        } else {
            self.negative_v_per_g
        };
        let ratio = match kind {
            SensorModelKind::Asin => a.sin(),
            SensorModelKind::Linear => a / FRAC_PI_2,
        };
        self.rest_v + s * ratio
    }
}

/// Both axes and the model kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// asin or linear
    pub kind: SensorModelKind,
    /// `[pitch, roll]`
    pub axes: [AxisModel; 2],
}

impl SensorModel {
    /// `[pitch, roll]` angles for `[pitch, roll]` voltages, radians.
    pub fn angles_rad(&self, voltage_v: [f64; 2]) -> [f64; 2] {
        [
            self.axes[0].angle_rad(voltage_v[0], self.kind),
            self.axes[1].angle_rad(voltage_v[1], self.kind),
        ]
    }

    /// `[pitch, roll]` voltages for `[pitch, roll]` angles, V.
    pub fn voltages_v(&self, angle_rad: [f64; 2]) -> [f64; 2] {
        [
            self.axes[0].voltage_v(angle_rad[0], self.kind),
            self.axes[1].voltage_v(angle_rad[1], self.kind),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn axis() -> AxisModel {
        AxisModel {
            rest_v: 2.5,
            positive_v_per_g: 1.7,
            negative_v_per_g: 1.4,
        }
    }

    #[test]
    fn defaults_of_the_spec() {
        let a = axis();
        let k = SensorModelKind::Asin;
        assert_eq!(a.angle_rad(2.5, k), 0.0);
        // left 4.2 V at +90 deg, right 1.1 V at -90 deg
        assert!((a.angle_rad(4.2, k) - FRAC_PI_2).abs() < 1e-12);
        assert!((a.angle_rad(1.1, k) + FRAC_PI_2).abs() < 1e-12);
        assert!((a.voltage_v(FRAC_PI_2, k) - 4.2).abs() < 1e-12);
        assert!((a.voltage_v(-FRAC_PI_2, k) - 1.1).abs() < 1e-12);
        // 30 deg left: 2.5 + 1.7 * 0.5
        assert!((a.voltage_v(30f64.to_radians(), k) - 3.35).abs() < 1e-12);
        // beyond the extremes: clamped, never NaN
        assert_eq!(a.angle_rad(5.0, k), FRAC_PI_2);
        assert_eq!(a.angle_rad(0.0, k), -FRAC_PI_2);
        assert!(a.angle_rad(f64::NAN, k).is_nan());
    }

    #[test]
    fn linear_fit_agrees_at_rest_and_at_the_extremes_and_is_linear_between() {
        let a = axis();
        let k = SensorModelKind::Linear;
        assert_eq!(a.angle_rad(2.5, k), 0.0);
        assert!((a.angle_rad(4.2, k) - FRAC_PI_2).abs() < 1e-12);
        assert!((a.angle_rad(1.1, k) + FRAC_PI_2).abs() < 1e-12);
        // half the deflection is half of 90 deg
        assert!((a.angle_rad(2.5 + 0.85, k) - FRAC_PI_2 / 2.0).abs() < 1e-12);
        // the asin model reads the same voltage as 30 deg
        let asin = a.angle_rad(2.5 + 0.85, SensorModelKind::Asin).to_degrees();
        assert!((asin - 30.0).abs() < 1e-9, "{asin}");
    }

    #[test]
    fn the_side_picks_the_sensitivity() {
        let a = axis();
        let k = SensorModelKind::Asin;
        let left = a.voltage_v(20f64.to_radians(), k) - 2.5;
        let right = 2.5 - a.voltage_v((-20f64).to_radians(), k);
        assert!((left / right - 1.7 / 1.4).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn angle_voltage_round_trip(deg in -89.0f64..89.0, rest in 2.0f64..3.0,
                                    pos in 0.5f64..2.5, neg in 0.5f64..2.5, linear: bool) {
            let a = AxisModel { rest_v: rest, positive_v_per_g: pos, negative_v_per_g: neg };
            let k = if linear { SensorModelKind::Linear } else { SensorModelKind::Asin };
            let angle = deg.to_radians();
            let v = a.voltage_v(angle, k);
            prop_assert!((a.angle_rad(v, k) - angle).abs() < 1e-9);
        }

        #[test]
        fn voltage_angle_round_trip_inside_the_range(v in 1.2f64..4.1, linear: bool) {
            let a = axis();
            let k = if linear { SensorModelKind::Linear } else { SensorModelKind::Asin };
            let back = a.voltage_v(a.angle_rad(v, k), k);
            prop_assert!((back - v).abs() < 1e-9);
        }

        #[test]
        fn angles_stay_in_range_for_any_voltage(v in -100.0f64..100.0, linear: bool) {
            let k = if linear { SensorModelKind::Linear } else { SensorModelKind::Asin };
            let angle = axis().angle_rad(v, k);
            prop_assert!(angle.abs() <= FRAC_PI_2);
        }
    }
}
