//! The calibration procedure as a pure state machine.
//!
//! The user is asked, phase by phase, to hold the head upright (rest), then tilted to the
//! left, to the right, forward and backward, each to a stated angle (`tilt_deg`, 90 deg by
//! default: the head resting on the shoulder or chest is easy to reproduce). The caller
//! (the `freespace calibrate` CLI, a test) shows [`CalibrationPhase::instruction`], feeds
//! the sensor's voltages with their stamps to [`Calibrator::push`], and when it reports
//! [`PhaseStatus::Complete`] calls [`Calibrator::finish_phase`]. A phase that fails (too few
//! samples, too noisy, no tilt seen, the wrong way) returns a clear error and stays the
//! current phase, with its samples cleared, so it can be repeated.
//!
//! In each phase the first `settle_s` seconds are ignored (the head is still moving), then
//! `hold_s` seconds are averaged. Rest gives both rest voltages; each tilt gives one
//! sensitivity, `S = |V_tilt - V_rest| / sin(tilt)`.
//!
//! ```
//! use user_input::calibrator::{Calibrator, CalibratorConfig, PhaseStatus};
//! use user_input::HeadCalibration;
//!
//! let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
//! let truth = HeadCalibration::default().sensor_model();
//! let mut t_ns = 0u64;
//! while let Some(phase) = cal.phase() {
//!     let target = phase.target_angles_rad(cal.config().tilt_deg);
//!     loop {
//!         t_ns += 20_000_000;
//!         if cal.push(t_ns, truth.voltages_v(target)).unwrap() == PhaseStatus::Complete {
//!             break;
//!         }
//!     }
//!     cal.finish_phase().unwrap();
//! }
//! let result = cal.result(&HeadCalibration::default()).unwrap();
//! assert!((result.roll.left_v_per_g - 1.7).abs() < 1e-9);
//! ```

use serde::{Deserialize, Serialize};

use crate::calibration::HeadCalibration;
use crate::sensor::Axis;

/// One phase of the procedure, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationPhase {
    /// head upright and still: rest voltages of both axes
    Rest,
    /// head tilted to the left: roll, positive side
    Left,
    /// head tilted to the right: roll, negative side
    Right,
    /// head tilted forward: pitch, positive side
    Forward,
    /// head tilted backward: pitch, negative side
    Backward,
}

impl CalibrationPhase {
    /// Every phase, in the order they run.
    pub const ALL: [CalibrationPhase; 5] = [
        CalibrationPhase::Rest,
        CalibrationPhase::Left,
        CalibrationPhase::Right,
        CalibrationPhase::Forward,
        CalibrationPhase::Backward,
    ];

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Rest => "rest",
            Self::Left => "left",
            Self::Right => "right",
            Self::Forward => "forward",
            Self::Backward => "backward",
        }
    }

    /// What to tell the user, for a tilt of `tilt_deg`.
    pub fn instruction(self, tilt_deg: f64) -> String {
        match self {
            Self::Rest => "Sit upright, look straight ahead and hold your head still.".into(),
            Self::Left => {
                format!("Tilt your head to the left by {tilt_deg:.0} degrees and hold it.")
            }
            Self::Right => {
                format!("Tilt your head to the right by {tilt_deg:.0} degrees and hold it.")
            }
            Self::Forward => {
                format!("Tilt your head forward by {tilt_deg:.0} degrees and hold it.")
            }
            Self::Backward => {
                format!("Tilt your head backward by {tilt_deg:.0} degrees and hold it.")
            }
        }
    }

    /// The axis this phase measures, and the sign of its tilt (`None` for rest).
    pub fn axis_and_sign(self) -> Option<(Axis, f64)> {
        match self {
            Self::Rest => None,
            Self::Left => Some((Axis::Roll, 1.0)),
            Self::Right => Some((Axis::Roll, -1.0)),
            Self::Forward => Some((Axis::Pitch, 1.0)),
            Self::Backward => Some((Axis::Pitch, -1.0)),
        }
    }

    /// The `[pitch, roll]` head angles this phase asks for, rad (for simulators and tests).
    pub fn target_angles_rad(self, tilt_deg: f64) -> [f64; 2] {
        let mut a = [0.0; 2];
        if let Some((axis, sign)) = self.axis_and_sign() {
            a[axis.index()] = sign * tilt_deg.to_radians();
        }
        a
    }

    fn next(self) -> Option<Self> {
        let i = Self::ALL.iter().position(|&p| p == self)?;
        Self::ALL.get(i + 1).copied()
    }
}

impl std::fmt::Display for CalibrationPhase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the procedure runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibratorConfig {
    /// the tilt the user is asked for in each tilt phase, degrees
    pub tilt_deg: f64,
    /// samples in the first seconds of a phase are ignored (the head is still moving), s
    pub settle_s: f64,
    /// samples are averaged for this long after settling, s
    pub hold_s: f64,
    /// a phase needs at least this many averaged samples
    pub min_samples: usize,
    /// a phase whose measured axis has a larger standard deviation is too noisy, V
    pub max_std_v: f64,
    /// a tilt must move the voltage at least this far from rest, V
    pub min_deflection_v: f64,
}

impl Default for CalibratorConfig {
    fn default() -> Self {
        Self {
            tilt_deg: 90.0,
            settle_s: 1.0,
            hold_s: 2.0,
            min_samples: 25,
            max_std_v: 0.05,
            min_deflection_v: 0.2,
        }
    }
}

impl CalibratorConfig {
    /// Every problem, each naming the field and the value; empty when valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(self.tilt_deg >= 20.0 && self.tilt_deg <= 90.0) {
            p.push(format!("tilt_deg = {} must be in 20..=90", self.tilt_deg));
        }
        if !(0.0..=30.0).contains(&self.settle_s) {
            p.push(format!("settle_s = {} must be in 0..=30", self.settle_s));
        }
        if !(self.hold_s > 0.0 && self.hold_s <= 60.0) {
            p.push(format!("hold_s = {} must be in (0, 60]", self.hold_s));
        }
        if !(2..=100_000).contains(&self.min_samples) {
            p.push(format!(
                "min_samples = {} must be in 2..=100000",
                self.min_samples
            ));
        }
        if !(self.max_std_v > 0.0 && self.max_std_v <= 1.0) {
            p.push(format!("max_std_v = {} must be in (0, 1]", self.max_std_v));
        }
        if !(self.min_deflection_v > 0.0 && self.min_deflection_v <= 2.0) {
            p.push(format!(
                "min_deflection_v = {} must be in (0, 2]",
                self.min_deflection_v
            ));
        }
        p
    }
}

/// The procedure could not go on, or a phase must be repeated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibratorError {
    /// The procedure's own settings are invalid.
    #[error("calibrator settings: {}", problems.join("; "))]
    InvalidConfig {
        /// every problem
        problems: Vec<String>,
    },
    /// A sample's voltage is NaN or infinite.
    #[error("{phase}: {axis} voltage is not finite: {voltage_v}")]
    NotFinite {
        /// the phase
        phase: CalibrationPhase,
        /// the axis
        axis: Axis,
        /// the value
        voltage_v: f64,
    },
    /// A sample is stamped before the previous one.
    #[error("{phase}: sample stamped {stamp_ns} ns, before the previous one at {previous_ns} ns")]
    StampBackwards {
        /// the phase
        phase: CalibrationPhase,
        /// this sample's stamp
        stamp_ns: u64,
        /// the previous sample's stamp
        previous_ns: u64,
    },
    /// The phase ended with too few samples: repeat it (and hold for longer).
    #[error(
        "{phase}: only {count} samples after settling, at least {min} needed; repeat the phase"
    )]
    TooFewSamples {
        /// the phase
        phase: CalibrationPhase,
        /// samples collected
        count: usize,
        /// samples needed
        min: usize,
    },
    /// The head (or the sensor) was not still: repeat the phase.
    #[error("{phase}: the {axis} voltage varied by {std_v:.3} V (standard deviation), more than {max_std_v} V; hold still and repeat the phase")]
    TooNoisy {
        /// the phase
        phase: CalibrationPhase,
        /// the noisy axis
        axis: Axis,
        /// standard deviation of the axis' samples
        std_v: f64,
        /// the limit
        max_std_v: f64,
    },
    /// The voltage hardly moved from rest: the head was not tilted (or the sensor is off).
    #[error("{phase}: the {axis} voltage moved only {deflection_v:+.3} V from rest, at least {min_v} V expected; tilt further and repeat the phase")]
    NoTilt {
        /// the phase
        phase: CalibrationPhase,
        /// the axis
        axis: Axis,
        /// mean voltage minus the rest voltage
        deflection_v: f64,
        /// the smallest deflection accepted
        min_v: f64,
    },
    /// The voltage moved the wrong way for this tilt: the wrong side was tilted, or the
    /// sensor is mounted turned round.
    #[error("{phase}: the {axis} voltage moved {deflection_v:+.3} V from rest, the wrong way for this tilt; check the direction and the sensor's mounting")]
    WrongDirection {
        /// the phase
        phase: CalibrationPhase,
        /// the axis
        axis: Axis,
        /// mean voltage minus the rest voltage
        deflection_v: f64,
    },
    /// A sample or a phase end came after the last phase.
    #[error("the calibration is complete; no phase is running")]
    AlreadyComplete,
    /// The result was asked for before every phase passed.
    #[error("the calibration is not complete: phase {phase} is next")]
    NotComplete {
        /// the next phase
        phase: CalibrationPhase,
    },
    /// The measured values do not make a valid calibration.
    #[error("the measured calibration is invalid: {}", problems.join("; "))]
    Invalid {
        /// every problem
        problems: Vec<String>,
    },
}

/// Where the current phase stands after a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseStatus {
    /// inside the settle time: the sample was not used
    Settling,
    /// averaging: this many samples so far
    Collecting {
        /// samples averaged so far
        samples: usize,
    },
    /// the hold time is over: call [`Calibrator::finish_phase`]
    Complete,
}

/// The outcome of a phase that passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseResult {
    /// the phase
    pub phase: CalibrationPhase,
    /// samples averaged
    pub samples: usize,
    /// mean `[pitch, roll]` voltages, V
    pub mean_v: [f64; 2],
    /// standard deviation of `[pitch, roll]`, V
    pub std_v: [f64; 2],
    /// the sensitivity this tilt gives, V per g (`None` for rest)
    pub sensitivity_v_per_g: Option<f64>,
}

/// The calibration procedure.
#[derive(Debug, Clone)]
pub struct Calibrator {
    cfg: CalibratorConfig,
    phase: Option<CalibrationPhase>,
    phase_start_ns: Option<u64>,
    last_ns: Option<u64>,
    samples: Vec<[f64; 2]>,
    rest_v: [f64; 2],
    /// `[left, right, forward, backward]`
    sensitivity_v_per_g: [f64; 4],
}

impl Calibrator {
    /// A procedure at its first phase (rest).
    pub fn new(cfg: CalibratorConfig) -> Result<Self, CalibratorError> {
        let problems = cfg.problems();
        if !problems.is_empty() {
            return Err(CalibratorError::InvalidConfig { problems });
        }
        Ok(Self {
            cfg,
            phase: Some(CalibrationPhase::Rest),
            phase_start_ns: None,
            last_ns: None,
            samples: Vec::new(),
            rest_v: [0.0; 2],
            sensitivity_v_per_g: [0.0; 4],
        })
    }

    /// The settings.
    pub fn config(&self) -> &CalibratorConfig {
        &self.cfg
    }

    /// The current phase; `None` once every phase passed.
    pub fn phase(&self) -> Option<CalibrationPhase> {
        self.phase
    }

    /// What to tell the user now (`None` once complete).
    pub fn instruction(&self) -> Option<String> {
        self.phase.map(|p| p.instruction(self.cfg.tilt_deg))
    }

    /// Starts the current phase over (the user moved, or asked to repeat).
    pub fn restart_phase(&mut self) {
        self.samples.clear();
        self.phase_start_ns = None;
    }

    /// Feeds one `[pitch, roll]` voltage sample taken at `stamp_ns`. The first sample of a
    /// phase starts its clock.
    pub fn push(
        &mut self,
        stamp_ns: u64,
        voltage_v: [f64; 2],
    ) -> Result<PhaseStatus, CalibratorError> {
        let phase = self.phase.ok_or(CalibratorError::AlreadyComplete)?;
        for axis in Axis::BOTH {
            let v = voltage_v[axis.index()];
            if !v.is_finite() {
                return Err(CalibratorError::NotFinite {
                    phase,
                    axis,
                    voltage_v: v,
                });
            }
        }
        if let Some(previous_ns) = self.last_ns {
            if stamp_ns < previous_ns {
                return Err(CalibratorError::StampBackwards {
                    phase,
                    stamp_ns,
                    previous_ns,
                });
            }
        }
        self.last_ns = Some(stamp_ns);
        let start = *self.phase_start_ns.get_or_insert(stamp_ns);
        let elapsed_s = (stamp_ns - start) as f64 * 1e-9;
        if elapsed_s < self.cfg.settle_s {
            return Ok(PhaseStatus::Settling);
        }
        if elapsed_s >= self.cfg.settle_s + self.cfg.hold_s {
            return Ok(PhaseStatus::Complete);
        }
        self.samples.push(voltage_v);
        Ok(PhaseStatus::Collecting {
            samples: self.samples.len(),
        })
    }

    /// Ends the current phase: checks its samples and, when they pass, records the result
    /// and moves to the next phase. On an error the phase stays, with its samples cleared.
    pub fn finish_phase(&mut self) -> Result<PhaseResult, CalibratorError> {
        let phase = self.phase.ok_or(CalibratorError::AlreadyComplete)?;
        let result = self.evaluate(phase);
        self.restart_phase();
        let result = result?;
        match phase.axis_and_sign() {
            None => self.rest_v = result.mean_v,
            Some(_) => {
                let slot = match phase {
                    CalibrationPhase::Left => 0,
                    CalibrationPhase::Right => 1,
                    CalibrationPhase::Forward => 2,
                    CalibrationPhase::Backward | CalibrationPhase::Rest => 3,
                };
                self.sensitivity_v_per_g[slot] = result.sensitivity_v_per_g.unwrap_or(0.0);
            }
        }
        self.phase = phase.next();
        Ok(result)
    }

    fn evaluate(&self, phase: CalibrationPhase) -> Result<PhaseResult, CalibratorError> {
        let n = self.samples.len();
        if n < self.cfg.min_samples {
            return Err(CalibratorError::TooFewSamples {
                phase,
                count: n,
                min: self.cfg.min_samples,
            });
        }
        let mut mean_v = [0.0; 2];
        let mut std_v = [0.0; 2];
        for axis in Axis::BOTH {
            let i = axis.index();
            let mean = self.samples.iter().map(|s| s[i]).sum::<f64>() / n as f64;
            let var = self
                .samples
                .iter()
                .map(|s| (s[i] - mean).powi(2))
                .sum::<f64>()
                / (n - 1) as f64;
            mean_v[i] = mean;
            std_v[i] = var.sqrt();
        }
        let checked: &[Axis] = match phase.axis_and_sign() {
            None => &Axis::BOTH,
            Some((Axis::Pitch, _)) => &[Axis::Pitch],
            Some((Axis::Roll, _)) => &[Axis::Roll],
        };
        for &axis in checked {
            if std_v[axis.index()] > self.cfg.max_std_v {
                return Err(CalibratorError::TooNoisy {
                    phase,
                    axis,
                    std_v: std_v[axis.index()],
                    max_std_v: self.cfg.max_std_v,
                });
            }
        }
        let sensitivity_v_per_g = match phase.axis_and_sign() {
            None => None,
            Some((axis, sign)) => {
                let deflection_v = mean_v[axis.index()] - self.rest_v[axis.index()];
                if deflection_v * sign < 0.0 && deflection_v.abs() >= self.cfg.min_deflection_v {
                    return Err(CalibratorError::WrongDirection {
                        phase,
                        axis,
                        deflection_v,
                    });
                }
                if deflection_v.abs() < self.cfg.min_deflection_v {
                    return Err(CalibratorError::NoTilt {
                        phase,
                        axis,
                        deflection_v,
                        min_v: self.cfg.min_deflection_v,
                    });
                }
                Some(deflection_v.abs() / self.cfg.tilt_deg.to_radians().sin())
            }
        };
        Ok(PhaseResult {
            phase,
            samples: n,
            mean_v,
            std_v,
            sensitivity_v_per_g,
        })
    }

    /// The calibration the procedure measured: rest voltages and sensitivities from the
    /// phases, everything else (user, model, windows, filter, valid range) from `template`.
    /// Validated.
    pub fn result(&self, template: &HeadCalibration) -> Result<HeadCalibration, CalibratorError> {
        if let Some(phase) = self.phase {
            return Err(CalibratorError::NotComplete { phase });
        }
        let [left, right, forward, backward] = self.sensitivity_v_per_g;
        let mut cal = template.clone();
        cal.pitch.rest_v = self.rest_v[0];
        cal.pitch.forward_v_per_g = forward;
        cal.pitch.backward_v_per_g = backward;
        cal.roll.rest_v = self.rest_v[1];
        cal.roll.left_v_per_g = left;
        cal.roll.right_v_per_g = right;
        let problems = cal.problems();
        if problems.is_empty() {
            Ok(cal)
        } else {
            Err(CalibratorError::Invalid { problems })
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::calibration::{PitchCalibration, RollCalibration};
    use crate::rng::SplitMix64;

    const MS: u64 = 1_000_000;

    fn truth() -> HeadCalibration {
        HeadCalibration {
            pitch: PitchCalibration {
                rest_v: 2.46,
                forward_v_per_g: 1.55,
                backward_v_per_g: 1.25,
            },
            roll: RollCalibration {
                rest_v: 2.53,
                left_v_per_g: 1.72,
                right_v_per_g: 1.38,
            },
            ..HeadCalibration::default()
        }
    }

    /// Runs one phase at 50 Hz from `*t` with the true sensor plus noise; the user holds the
    /// head at `actual_deg` off the asked-for tilt.
    fn run_phase(
        cal: &mut Calibrator,
        truth: &HeadCalibration,
        rng: &mut SplitMix64,
        noise_v: f64,
        t: &mut u64,
    ) -> Result<PhaseResult, CalibratorError> {
        let phase = cal.phase().unwrap();
        let target = phase.target_angles_rad(cal.config().tilt_deg);
        let model = truth.sensor_model();
        loop {
            *t += 20 * MS;
            let v = model.voltages_v(target);
            let v = [
                v[0] + noise_v * rng.gaussian(),
                v[1] + noise_v * rng.gaussian(),
            ];
            if cal.push(*t, v)? == PhaseStatus::Complete {
                break;
            }
        }
        cal.finish_phase()
    }

    #[test]
    fn recovers_the_true_sensitivities_within_2_percent() {
        for tilt_deg in [90.0, 60.0, 45.0] {
            let truth = truth();
            let mut cal = Calibrator::new(CalibratorConfig {
                tilt_deg,
                ..CalibratorConfig::default()
            })
            .unwrap();
            let mut rng = SplitMix64::new(42);
            let mut t = 1_000 * MS;
            let mut phases = Vec::new();
            while cal.phase().is_some() {
                phases.push(
                    run_phase(&mut cal, &truth, &mut rng, 0.01, &mut t)
                        .unwrap()
                        .phase,
                );
            }
            assert_eq!(phases, CalibrationPhase::ALL.to_vec());
            let got = cal.result(&HeadCalibration::default()).unwrap();
            let pairs = [
                (got.pitch.forward_v_per_g, truth.pitch.forward_v_per_g),
                (got.pitch.backward_v_per_g, truth.pitch.backward_v_per_g),
                (got.roll.left_v_per_g, truth.roll.left_v_per_g),
                (got.roll.right_v_per_g, truth.roll.right_v_per_g),
            ];
            for (g, w) in pairs {
                assert!((g / w - 1.0).abs() < 0.02, "tilt {tilt_deg}: {g} vs {w}");
            }
            assert!((got.pitch.rest_v - 2.46).abs() < 0.01);
            assert!((got.roll.rest_v - 2.53).abs() < 0.01);
            // and it serialises to the calibration file format
            let text = got.to_toml().unwrap();
            assert_eq!(HeadCalibration::parse(&text, "measured").unwrap(), got);
        }
    }

    #[test]
    fn settle_time_samples_are_ignored_and_the_phase_completes_after_the_hold() {
        let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
        assert_eq!(cal.push(0, [2.5, 2.5]).unwrap(), PhaseStatus::Settling);
        assert_eq!(
            cal.push(999 * MS, [9.9, 9.9]).unwrap(),
            PhaseStatus::Settling
        );
        assert_eq!(
            cal.push(1_000 * MS, [2.5, 2.5]).unwrap(),
            PhaseStatus::Collecting { samples: 1 }
        );
        assert_eq!(
            cal.push(3_000 * MS, [2.5, 2.5]).unwrap(),
            PhaseStatus::Complete
        );
        assert!(cal.instruction().unwrap().contains("upright"));
    }

    #[test]
    fn too_few_samples_is_an_error_and_the_phase_can_be_repeated() {
        let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
        // 0.2 s sampling: 10 samples in the 2 s hold, 25 needed
        let mut t = 0;
        while cal.push(t, [2.5, 2.5]).unwrap() != PhaseStatus::Complete {
            t += 200 * MS;
        }
        let err = cal.finish_phase().unwrap_err();
        assert!(
            matches!(
                err,
                CalibratorError::TooFewSamples {
                    phase: CalibrationPhase::Rest,
                    count: 10,
                    min: 25
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("repeat the phase"), "{err}");
        assert_eq!(cal.phase(), Some(CalibrationPhase::Rest));
        // repeated properly, it passes
        let mut rng = SplitMix64::new(1);
        let mut t = t + 1_000 * MS;
        let r = run_phase(&mut cal, &truth(), &mut rng, 0.005, &mut t).unwrap();
        assert_eq!(r.phase, CalibrationPhase::Rest);
        assert_eq!(cal.phase(), Some(CalibrationPhase::Left));
    }

    #[test]
    fn a_noisy_phase_is_rejected_naming_the_axis() {
        let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
        let mut rng = SplitMix64::new(5);
        let mut t = 0;
        let err = run_phase(&mut cal, &truth(), &mut rng, 0.2, &mut t).unwrap_err();
        match &err {
            CalibratorError::TooNoisy { phase, std_v, .. } => {
                assert_eq!(*phase, CalibrationPhase::Rest);
                assert!(*std_v > 0.1, "{std_v}");
            }
            other => panic!("expected TooNoisy, got {other:?}"),
        }
        assert!(err.to_string().contains("hold still"), "{err}");
        assert_eq!(cal.phase(), Some(CalibrationPhase::Rest));
    }

    #[test]
    fn no_tilt_and_the_wrong_direction_are_told_apart() {
        let cfg = CalibratorConfig::default();
        let mut cal = Calibrator::new(cfg).unwrap();
        let mut rng = SplitMix64::new(9);
        let mut t = 0;
        run_phase(&mut cal, &truth(), &mut rng, 0.005, &mut t).unwrap();
        assert_eq!(cal.phase(), Some(CalibrationPhase::Left));
        // the user does not tilt: the head stays upright
        let rest = truth().sensor_model().voltages_v([0.0, 0.0]);
        let feed = |cal: &mut Calibrator, v: [f64; 2], t: &mut u64| loop {
            *t += 20 * MS;
            if cal.push(*t, v).unwrap() == PhaseStatus::Complete {
                break cal.finish_phase();
            }
        };
        let err = feed(&mut cal, rest, &mut t).unwrap_err();
        assert!(
            matches!(
                err,
                CalibratorError::NoTilt {
                    axis: Axis::Roll,
                    ..
                }
            ),
            "{err:?}"
        );
        // the user tilts right when asked for left
        let right = truth()
            .sensor_model()
            .voltages_v([0.0, -std::f64::consts::FRAC_PI_2]);
        let err = feed(&mut cal, right, &mut t).unwrap_err();
        assert!(
            matches!(
                err,
                CalibratorError::WrongDirection {
                    axis: Axis::Roll,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("wrong way"), "{err}");
        assert_eq!(cal.phase(), Some(CalibrationPhase::Left));
    }

    #[test]
    fn bad_samples_settings_and_order_are_errors() {
        assert!(matches!(
            Calibrator::new(CalibratorConfig { tilt_deg: 5.0, min_samples: 1, ..CalibratorConfig::default() }),
            Err(CalibratorError::InvalidConfig { problems }) if problems.len() == 2
        ));
        let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
        assert!(matches!(
            cal.push(10, [f64::NAN, 2.5]),
            Err(CalibratorError::NotFinite {
                axis: Axis::Pitch,
                ..
            })
        ));
        cal.push(10, [2.5, 2.5]).unwrap();
        assert!(matches!(
            cal.push(5, [2.5, 2.5]),
            Err(CalibratorError::StampBackwards { .. })
        ));
        assert!(matches!(
            cal.result(&HeadCalibration::default()),
            Err(CalibratorError::NotComplete {
                phase: CalibrationPhase::Rest
            })
        ));
    }

    #[test]
    fn after_the_last_phase_nothing_more_is_taken() {
        let truth = truth();
        let mut cal = Calibrator::new(CalibratorConfig::default()).unwrap();
        let mut rng = SplitMix64::new(3);
        let mut t = 0;
        while cal.phase().is_some() {
            run_phase(&mut cal, &truth, &mut rng, 0.0, &mut t).unwrap();
        }
        assert_eq!(cal.instruction(), None);
        assert_eq!(
            cal.push(t + MS, [2.5, 2.5]),
            Err(CalibratorError::AlreadyComplete)
        );
        assert!(matches!(
            cal.finish_phase(),
            Err(CalibratorError::AlreadyComplete)
        ));
        // noise-free data: exact
        let got = cal.result(&HeadCalibration::default()).unwrap();
        assert!((got.roll.right_v_per_g - 1.38).abs() < 1e-9);
    }
}
