//! The per-user calibration file (TOML): rest voltages, sensitivities per side and axis,
//! window limits, filter time constant. See `config/head-calibration.sample.toml`.
//!
//! Every field has the default of `algorithms.md` section 7, so an empty file is the
//! uncalibrated default. Unknown keys are errors; [`HeadCalibration::problems`] lists every
//! bad value at once.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::command::WindowConfig;
use crate::sensor::{AxisModel, SensorModel, SensorModelKind};

/// Full scale of the sensor's supply (and of the ADC), V.
pub const SUPPLY_V: f64 = 5.0;

/// The pitch axis: nodding forward (voltage rises) and backward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PitchCalibration {
    /// voltage with the head upright, V
    pub rest_v: f64,
    /// sensitivity towards forward, V per g
    pub forward_v_per_g: f64,
    /// sensitivity towards backward, V per g
    pub backward_v_per_g: f64,
}

impl Default for PitchCalibration {
    fn default() -> Self {
        Self {
            rest_v: 2.5,
            forward_v_per_g: 1.7,
            backward_v_per_g: 1.4,
        }
    }
}

/// The roll axis: tilting left (voltage rises) and right.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RollCalibration {
    /// voltage with the head upright, V
    pub rest_v: f64,
    /// sensitivity towards the left, V per g
    pub left_v_per_g: f64,
    /// sensitivity towards the right, V per g
    pub right_v_per_g: f64,
}

impl Default for RollCalibration {
    fn default() -> Self {
        Self {
            rest_v: 2.5,
            left_v_per_g: 1.7,
            right_v_per_g: 1.4,
        }
    }
}

/// One user's head calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadCalibration {
    /// who this calibration is for (free text, for the person at the chair)
    pub user: String,
    /// `"asin"` (default) or `"linear"` (the thesis's fit)
    pub model: SensorModelKind,
    /// time constant of the angle low-pass, s (0: no filter)
    pub filter_time_constant_s: f64,
    /// readings below this voltage are rejected as a sensor fault (a wire off), V
    pub min_valid_v: f64,
    /// readings above this voltage are rejected as a sensor fault, V
    pub max_valid_v: f64,
    /// the pitch axis
    pub pitch: PitchCalibration,
    /// the roll axis
    pub roll: RollCalibration,
    /// the command windows
    pub windows: WindowConfig,
}

impl Default for HeadCalibration {
    fn default() -> Self {
        Self {
            user: String::new(),
            model: SensorModelKind::Asin,
            filter_time_constant_s: 0.2,
            min_valid_v: 0.05,
            max_valid_v: 4.95,
            pitch: PitchCalibration::default(),
            roll: RollCalibration::default(),
            windows: WindowConfig::default(),
        }
    }
}

/// A calibration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read or written.
    #[error("calibration file {path}: {source}")]
    Io {
        /// the file
        path: PathBuf,
        /// why
        source: std::io::Error,
    },
    /// The text is not valid TOML or does not match the schema (unknown key, wrong type).
    #[error("calibration {origin}: {message}")]
    Parse {
        /// the file or a label
        origin: String,
        /// the parser's message, with line and column
        message: String,
    },
    /// Values are out of range or inconsistent.
    #[error("calibration {origin}: {} problem(s):\n  - {}", problems.len(), problems.join("\n  - "))]
    Invalid {
        /// the file or a label
        origin: String,
        /// every problem found
        problems: Vec<String>,
    },
    /// The calibration could not be written as TOML.
    #[error("calibration cannot be written as TOML: {message}")]
    Serialize {
        /// the serializer's message
        message: String,
    },
}

fn check_sensitivity(p: &mut Vec<String>, field: &str, value: f64) {
    if !(0.05..=SUPPLY_V).contains(&value) {
        p.push(format!(
            "{field} = {value} must be in 0.05..={SUPPLY_V} V/g"
        ));
    }
}

impl HeadCalibration {
    /// Every problem, each naming the field and the value; empty when valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(0.0..=5.0).contains(&self.filter_time_constant_s) {
            p.push(format!(
                "filter_time_constant_s = {} must be in 0..=5 s",
                self.filter_time_constant_s
            ));
        }
        let range_ok = (0.0..SUPPLY_V).contains(&self.min_valid_v)
            && self.max_valid_v > self.min_valid_v
            && self.max_valid_v <= SUPPLY_V;
        if !range_ok {
            p.push(format!(
                "min_valid_v = {} and max_valid_v = {} must satisfy 0 <= min < max <= {SUPPLY_V}",
                self.min_valid_v, self.max_valid_v
            ));
        }
        for (axis, rest) in [("pitch", self.pitch.rest_v), ("roll", self.roll.rest_v)] {
            if !(rest > self.min_valid_v && rest < self.max_valid_v) {
                p.push(format!(
                    "{axis}.rest_v = {rest} must lie inside the valid readings ({}, {}) V",
                    self.min_valid_v, self.max_valid_v
                ));
            }
        }
        check_sensitivity(&mut p, "pitch.forward_v_per_g", self.pitch.forward_v_per_g);
        check_sensitivity(
            &mut p,
            "pitch.backward_v_per_g",
            self.pitch.backward_v_per_g,
        );
        check_sensitivity(&mut p, "roll.left_v_per_g", self.roll.left_v_per_g);
        check_sensitivity(&mut p, "roll.right_v_per_g", self.roll.right_v_per_g);
        p.extend(
            self.windows
                .problems()
                .into_iter()
                .map(|w| format!("windows.{w}")),
        );
        p
    }

    /// `Ok` when valid, else every problem at once, `origin` naming the file.
    pub fn validate(&self, origin: &str) -> Result<(), CalibrationError> {
        let problems = self.problems();
        if problems.is_empty() {
            Ok(())
        } else {
            Err(CalibrationError::Invalid {
                origin: origin.to_owned(),
                problems,
            })
        }
    }

    /// Parses and validates calibration text; `origin` (a path or a label) names it in
    /// errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, CalibrationError> {
        let cal: Self = toml::from_str(text).map_err(|e| CalibrationError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cal.validate(origin)?;
        Ok(cal)
    }

    /// Reads and validates a calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The calibration as TOML text (what [`Self::parse`] reads back).
    pub fn to_toml(&self) -> Result<String, CalibrationError> {
        let body = toml::to_string_pretty(self).map_err(|e| CalibrationError::Serialize {
            message: e.to_string(),
        })?;
        Ok(format!(
            "# Head-movement calibration (freespace user-input; algorithms.md section 7).\n\
             # Voltages in V, sensitivities in V per g, angles in degrees.\n\n{body}"
        ))
    }

    /// Writes the calibration to `path` (replacing it).
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        let text = self.to_toml()?;
        std::fs::write(path, text).map_err(|source| CalibrationError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// The sensor model of this calibration.
    pub fn sensor_model(&self) -> SensorModel {
        SensorModel {
            kind: self.model,
            axes: [
                AxisModel {
                    rest_v: self.pitch.rest_v,
                    positive_v_per_g: self.pitch.forward_v_per_g,
                    negative_v_per_g: self.pitch.backward_v_per_g,
                },
                AxisModel {
                    rest_v: self.roll.rest_v,
                    positive_v_per_g: self.roll.left_v_per_g,
                    negative_v_per_g: self.roll.right_v_per_g,
                },
            ],
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn problems(err: CalibrationError) -> Vec<String> {
        match err {
            CalibrationError::Invalid { problems, .. } => problems,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn an_empty_file_is_the_default_of_the_spec() {
        let cal = HeadCalibration::parse("", "mem").unwrap();
        assert_eq!(cal, HeadCalibration::default());
        assert_eq!(cal.roll.left_v_per_g, 1.7);
        assert_eq!(cal.roll.right_v_per_g, 1.4);
        assert_eq!(cal.pitch.forward_v_per_g, 1.7);
        assert_eq!(cal.pitch.backward_v_per_g, 1.4);
        assert_eq!(cal.windows.neutral_deg, 10.0);
        assert_eq!(cal.windows.command_max_deg, 40.0);
        assert_eq!(cal.filter_time_constant_s, 0.2);
    }

    #[test]
    fn the_sample_file_is_valid_and_says_what_the_defaults_say() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/head-calibration.sample.toml");
        let cal = HeadCalibration::load(&path).unwrap();
        let expected = HeadCalibration {
            user: cal.user.clone(),
            ..HeadCalibration::default()
        };
        assert_eq!(cal, expected);
    }

    #[test]
    fn round_trip_through_toml() {
        let cal = HeadCalibration {
            user: "test user".into(),
            model: SensorModelKind::Linear,
            filter_time_constant_s: 0.15,
            pitch: PitchCalibration {
                rest_v: 2.43,
                forward_v_per_g: 1.61,
                backward_v_per_g: 1.33,
            },
            ..HeadCalibration::default()
        };
        let text = cal.to_toml().unwrap();
        assert!(text.contains("model = \"linear\""), "{text}");
        assert_eq!(HeadCalibration::parse(&text, "round trip").unwrap(), cal);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cal.toml");
        cal.save(&path).unwrap();
        assert_eq!(HeadCalibration::load(&path).unwrap(), cal);
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_parse_errors_with_the_line() {
        let err =
            HeadCalibration::parse("[roll]\nleft_v_per_g = 1.6\nleft_v_per_gg = 1\n", "u.toml")
                .unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, CalibrationError::Parse { .. }), "{msg}");
        assert!(msg.starts_with("calibration u.toml: "), "{msg}");
        assert!(
            msg.contains("left_v_per_gg") && msg.contains("line 3"),
            "{msg}"
        );
        let err = HeadCalibration::parse("model = \"cubic\"\n", "m").unwrap_err();
        assert!(err.to_string().contains("cubic"), "{err}");
        let err = HeadCalibration::parse("[pitch]\nrest_v = \"high\"\n", "t").unwrap_err();
        assert!(matches!(err, CalibrationError::Parse { .. }), "{err}");
    }

    #[test]
    fn every_bad_value_is_listed_at_once() {
        let text = "filter_time_constant_s = -1.0\n\
                    [pitch]\nrest_v = 7.0\nforward_v_per_g = 0.0\n\
                    [roll]\nright_v_per_g = nan\n\
                    [windows]\nneutral_deg = 45.0\ncommand_max_deg = 40.0\n";
        let p = problems(HeadCalibration::parse(text, "bad.toml").unwrap_err());
        assert_eq!(p.len(), 5, "{p:#?}");
        assert!(p
            .iter()
            .any(|s| s.starts_with("filter_time_constant_s = -1 ")));
        assert!(p.iter().any(|s| s.starts_with("pitch.rest_v = 7 ")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("pitch.forward_v_per_g = 0 ")));
        assert!(p.iter().any(|s| s.starts_with("roll.right_v_per_g = NaN ")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("windows.command_max_deg = 40 ")));
        let err = HeadCalibration::parse(text, "bad.toml").unwrap_err();
        assert!(err.to_string().contains("bad.toml: 5 problem(s)"), "{err}");
    }

    #[test]
    fn the_valid_range_must_hold_the_rest_voltage() {
        let text = "min_valid_v = 3.0\nmax_valid_v = 2.0\n";
        let p = problems(HeadCalibration::parse(text, "r").unwrap_err());
        assert!(
            p[0].starts_with("min_valid_v = 3 and max_valid_v = 2"),
            "{p:?}"
        );
        assert!(p
            .iter()
            .any(|s| s.starts_with("pitch.rest_v = 2.5 must lie inside")));
    }

    #[test]
    fn a_missing_file_names_the_path() {
        let err = HeadCalibration::load(Path::new("/nonexistent/cal.toml")).unwrap_err();
        assert!(matches!(err, CalibrationError::Io { .. }));
        assert!(err.to_string().contains("/nonexistent/cal.toml"), "{err}");
    }

    #[test]
    fn the_model_maps_sides_to_sensitivities() {
        let m = HeadCalibration::default().sensor_model();
        assert_eq!(m.axes[1].positive_v_per_g, 1.7);
        assert_eq!(m.axes[1].negative_v_per_g, 1.4);
        let v = m.voltages_v([0.0, std::f64::consts::FRAC_PI_2]);
        assert!((v[0] - 2.5).abs() < 1e-12 && (v[1] - 4.2).abs() < 1e-12);
    }
}
