//! The simulated head: a scripted timeline of head angles, turned into sensor voltages.
//!
//! The script is the `[head]` table of a scenario file (the same file capture renders):
//!
//! ```toml
//! [head]
//! noise_v = 0.01                # Gaussian sensor noise, V (standard deviation)
//! seed = 1                      # noise seed: the same seed, the same run
//! tremor_amplitude_deg = 0.0    # optional tremor, a sinusoid on both axes
//! tremor_frequency_hz = 5.0
//!
//! [[head.segment]]              # a held posture; between segments the head is upright
//! start_s = 2.0
//! duration_s = 3.0
//! roll_deg = 25.0               # left positive
//! pitch_deg = 0.0               # forward positive
//! ramp_s = 0.3                  # time to move into and out of the posture
//!
//! [[head.dropout]]              # the sensor goes silent (a loose plug)
//! start_s = 9.0
//! duration_s = 1.0
//! ```
//!
//! Times are scenario seconds (from the run's start). The angles go through the inverse of
//! the sensor model ([`crate::sensor::AxisModel::voltage_v`]), then the noise is added and
//! the voltage clipped to the supply (0..5 V), like a real ADC would.

use std::path::Path;

use serde::Deserialize;

use crate::calibration::SUPPLY_V;
use crate::rng::SplitMix64;
use crate::sensor::SensorModel;

/// One held posture of the script.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadSegment {
    /// when the head starts to move into the posture, scenario s
    pub start_s: f64,
    /// how long the segment lasts, ramps included, s
    pub duration_s: f64,
    /// pitch of the posture, degrees, forward positive
    #[serde(default)]
    pub pitch_deg: f64,
    /// roll of the posture, degrees, left positive
    #[serde(default)]
    pub roll_deg: f64,
    /// time to move into the posture, and out of it at the end, s (0: a step)
    #[serde(default)]
    pub ramp_s: f64,
}

/// A stretch of time in which the sensor sends nothing.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dropout {
    /// start, scenario s
    pub start_s: f64,
    /// length, s
    pub duration_s: f64,
}

/// The `[head]` table of a scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadScript {
    /// Gaussian sensor noise (standard deviation), V
    pub noise_v: f64,
    /// seed of the noise
    pub seed: u64,
    /// tremor amplitude on both axes, degrees (0: none)
    pub tremor_amplitude_deg: f64,
    /// tremor frequency, Hz
    pub tremor_frequency_hz: f64,
    /// the postures, in time order, not overlapping
    #[serde(rename = "segment")]
    pub segments: Vec<HeadSegment>,
    /// sensor silences
    #[serde(rename = "dropout")]
    pub dropouts: Vec<Dropout>,
}

impl Default for HeadScript {
    fn default() -> Self {
        Self {
            noise_v: 0.01,
            seed: 1,
            tremor_amplitude_deg: 0.0,
            tremor_frequency_hz: 5.0,
            segments: Vec::new(),
            dropouts: Vec::new(),
        }
    }
}

/// A head script could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    /// The scenario file could not be read.
    #[error("scenario {path}: {source}")]
    Io {
        /// the file
        path: std::path::PathBuf,
        /// why
        source: std::io::Error,
    },
    /// The text is not TOML, or the `[head]` table does not match the schema.
    #[error("{origin}: [head]: {message}")]
    Parse {
        /// the file or a label
        origin: String,
        /// the parser's message
        message: String,
    },
    /// Values are out of range or inconsistent.
    #[error("{origin}: [head]: {} problem(s):\n  - {}", problems.len(), problems.join("\n  - "))]
    Invalid {
        /// the file or a label
        origin: String,
        /// every problem
        problems: Vec<String>,
    },
}

/// Only the `[head]` table of a scenario; the rest belongs to capture.
#[derive(Debug, Deserialize)]
struct ScenarioHead {
    head: Option<HeadScript>,
}

impl HeadScript {
    /// Every problem, each naming the field and the value; empty when valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(0.0..=1.0).contains(&self.noise_v) {
            p.push(format!("noise_v = {} must be in 0..=1 V", self.noise_v));
        }
        if !(0.0..=30.0).contains(&self.tremor_amplitude_deg) {
            p.push(format!(
                "tremor_amplitude_deg = {} must be in 0..=30",
                self.tremor_amplitude_deg
            ));
        }
        if !(self.tremor_frequency_hz > 0.0 && self.tremor_frequency_hz <= 25.0) {
            p.push(format!(
                "tremor_frequency_hz = {} must be in (0, 25]",
                self.tremor_frequency_hz
            ));
        }
        let mut previous_end_s = f64::NEG_INFINITY;
        for (i, s) in self.segments.iter().enumerate() {
            let f = format!("segment[{i}]");
            if !(s.start_s >= 0.0 && s.start_s.is_finite()) {
                p.push(format!(
                    "{f}.start_s = {} must be finite and >= 0",
                    s.start_s
                ));
            }
            if !(s.duration_s > 0.0 && s.duration_s.is_finite()) {
                p.push(format!(
                    "{f}.duration_s = {} must be finite and > 0",
                    s.duration_s
                ));
            }
            for (name, deg) in [("pitch_deg", s.pitch_deg), ("roll_deg", s.roll_deg)] {
                if !(-90.0..=90.0).contains(&deg) {
                    p.push(format!("{f}.{name} = {deg} must be in -90..=90"));
                }
            }
            if !(s.ramp_s >= 0.0 && 2.0 * s.ramp_s <= s.duration_s) {
                p.push(format!(
                    "{f}.ramp_s = {} must be >= 0 and at most half of duration_s = {}",
                    s.ramp_s, s.duration_s
                ));
            }
            if s.start_s < previous_end_s {
                p.push(format!(
                    "{f}.start_s = {} overlaps the previous segment, which ends at {previous_end_s} s",
                    s.start_s
                ));
            }
            previous_end_s = s.start_s + s.duration_s;
        }
        for (i, d) in self.dropouts.iter().enumerate() {
            if !(d.start_s >= 0.0 && d.start_s.is_finite()) {
                p.push(format!(
                    "dropout[{i}].start_s = {} must be finite and >= 0",
                    d.start_s
                ));
            }
            // an infinite duration is fine: the sensor never comes back
            if d.duration_s.is_nan() || d.duration_s <= 0.0 {
                p.push(format!(
                    "dropout[{i}].duration_s = {} must be > 0",
                    d.duration_s
                ));
            }
        }
        p
    }

    /// Parses the `[head]` table of scenario text (`None` when it has none) and validates
    /// it; the other tables are not looked at. `origin` names the text in errors.
    pub fn from_scenario_text(text: &str, origin: &str) -> Result<Option<Self>, ScriptError> {
        let parsed: ScenarioHead = toml::from_str(text).map_err(|e| ScriptError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        Self::checked(parsed, origin)
    }

    /// The `[head]` of a parsed scenario, validated (`None` when it has none).
    fn checked(parsed: ScenarioHead, origin: &str) -> Result<Option<Self>, ScriptError> {
        let Some(script) = parsed.head else {
            return Ok(None);
        };
        let problems = script.problems();
        if problems.is_empty() {
            Ok(Some(script))
        } else {
            Err(ScriptError::Invalid {
                origin: origin.to_owned(),
                problems,
            })
        }
    }

    /// Reads the `[head]` table of a scenario file, following its `extends` chain (a
    /// scenario inherits `[head]` from its base like any other table).
    pub fn from_scenario_file(path: &Path) -> Result<Option<Self>, ScriptError> {
        let origin = path.display().to_string();
        let table = service_runtime::extends::load_merged(path).map_err(|e| match e {
            service_runtime::extends::ExtendsError::Io { path, source } => {
                ScriptError::Io { path, source }
            }
            other => ScriptError::Parse {
                origin: origin.clone(),
                message: other.to_string(),
            },
        })?;
        let parsed: ScenarioHead =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| ScriptError::Parse {
                    origin: origin.clone(),
                    message: e.to_string().trim_end().to_owned(),
                })?;
        Self::checked(parsed, &origin)
    }

    /// The scripted `[pitch, roll]` head angles at scenario time `t_s`, without tremor, rad.
    pub fn angles_rad(&self, t_s: f64) -> [f64; 2] {
        for s in &self.segments {
            let into = t_s - s.start_s;
            if into < 0.0 || into > s.duration_s {
                continue;
            }
            let share = if s.ramp_s > 0.0 {
                let left = s.duration_s - into;
                (into.min(left) / s.ramp_s).clamp(0.0, 1.0)
            } else {
                1.0
            };
            return [
                (s.pitch_deg * share).to_radians(),
                (s.roll_deg * share).to_radians(),
            ];
        }
        [0.0, 0.0]
    }

    /// Whether the sensor is silent at `t_s`.
    pub fn in_dropout(&self, t_s: f64) -> bool {
        self.dropouts
            .iter()
            .any(|d| t_s >= d.start_s && t_s - d.start_s < d.duration_s)
    }

    /// The tremor at `t_s`, `[pitch, roll]`, rad (roll a quarter period behind pitch).
    pub fn tremor_rad(&self, t_s: f64) -> [f64; 2] {
        if self.tremor_amplitude_deg == 0.0 {
            return [0.0, 0.0];
        }
        let a = self.tremor_amplitude_deg.to_radians();
        // the phase in whole cycles, wrapped first: at any finite time it stays a small
        // angle (2 pi f t itself overflows to infinity, and its sine is NaN, past about
        // 1e307 s; found by the million-case fuzz run)
        let cycles = self.tremor_frequency_hz * t_s;
        let within = if cycles.is_finite() {
            cycles.rem_euclid(1.0)
        } else {
            0.0
        };
        let phase = std::f64::consts::TAU * within;
        [a * phase.sin(), a * phase.cos()]
    }
}

/// Plays a [`HeadScript`] through a sensor model.
#[derive(Debug, Clone)]
pub struct HeadSimulator {
    script: HeadScript,
    model: SensorModel,
    rng: SplitMix64,
}

impl HeadSimulator {
    /// A simulator of `script` whose sensor behaves like `model` (the user's calibration).
    pub fn new(script: HeadScript, model: SensorModel) -> Self {
        let rng = SplitMix64::new(script.seed);
        Self { script, model, rng }
    }

    /// The script.
    pub fn script(&self) -> &HeadScript {
        &self.script
    }

    /// The sensor's `[pitch, roll]` voltages at scenario time `t_s`, V; `None` while the
    /// script has the sensor silent.
    pub fn sample(&mut self, t_s: f64) -> Option<[f64; 2]> {
        if self.script.in_dropout(t_s) {
            return None;
        }
        let a = self.script.angles_rad(t_s);
        let tremor = self.script.tremor_rad(t_s);
        let v = self.model.voltages_v([a[0] + tremor[0], a[1] + tremor[1]]);
        let noise = self.script.noise_v;
        Some([
            (v[0] + noise * self.rng.gaussian()).clamp(0.0, SUPPLY_V),
            (v[1] + noise * self.rng.gaussian()).clamp(0.0, SUPPLY_V),
        ])
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::calibration::HeadCalibration;

    const SCENARIO: &str = r#"
[scenario]
name = "head test"

[world]
floor_texture_seed = 1

[head]
noise_v = 0.0
tremor_amplitude_deg = 0.0

[[head.segment]]
start_s = 1.0
duration_s = 2.0
roll_deg = 30.0
ramp_s = 0.5

[[head.segment]]
start_s = 4.0
duration_s = 1.0
pitch_deg = -20.0

[[head.dropout]]
start_s = 6.0
duration_s = inf
"#;

    fn deg(a: [f64; 2]) -> [f64; 2] {
        [a[0].to_degrees(), a[1].to_degrees()]
    }

    #[test]
    fn the_timeline_ramps_holds_and_returns_to_neutral() {
        let s = HeadScript::from_scenario_text(SCENARIO, "mem")
            .unwrap()
            .unwrap();
        assert_eq!(s.segments.len(), 2);
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9;
        assert!(close(deg(s.angles_rad(0.5)), [0.0, 0.0]));
        assert!(close(deg(s.angles_rad(1.25)), [0.0, 15.0]));
        assert!(close(deg(s.angles_rad(2.0)), [0.0, 30.0]));
        assert!(close(deg(s.angles_rad(2.75)), [0.0, 15.0]));
        assert!(close(deg(s.angles_rad(3.5)), [0.0, 0.0]));
        assert!(close(deg(s.angles_rad(4.0)), [-20.0, 0.0]));
        assert!(close(deg(s.angles_rad(5.5)), [0.0, 0.0]));
        assert!(!s.in_dropout(5.99));
        assert!(s.in_dropout(6.0) && s.in_dropout(1e9));
    }

    #[test]
    fn the_simulator_gives_the_inverse_sensor_model_plus_noise() {
        let s = HeadScript::from_scenario_text(SCENARIO, "mem")
            .unwrap()
            .unwrap();
        let model = HeadCalibration::default().sensor_model();
        let mut sim = HeadSimulator::new(s.clone(), model);
        let v = sim.sample(2.0).unwrap();
        assert!((v[0] - 2.5).abs() < 1e-12);
        assert!((v[1] - (2.5 + 1.7 * 0.5)).abs() < 1e-12, "{v:?}");
        assert_eq!(sim.sample(6.5), None);
        // with noise: mean still right, spread as asked
        let noisy = HeadScript { noise_v: 0.02, ..s };
        let mut sim = HeadSimulator::new(noisy.clone(), model);
        let xs: Vec<f64> = (0..20_000).map(|_| sim.sample(0.0).unwrap()[1]).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let std = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        assert!(
            (mean - 2.5).abs() < 1e-3 && (std - 0.02).abs() < 1e-3,
            "{mean} {std}"
        );
        // the same seed, the same noise
        let mut a = HeadSimulator::new(noisy.clone(), model);
        let mut b = HeadSimulator::new(noisy, model);
        assert_eq!(a.sample(1.0), b.sample(1.0));
    }

    #[test]
    fn tremor_is_a_sinusoid_on_both_axes() {
        let s = HeadScript {
            tremor_amplitude_deg: 2.0,
            tremor_frequency_hz: 4.0,
            ..HeadScript::default()
        };
        let t = deg(s.tremor_rad(1.0 / 16.0));
        assert!((t[0] - 2.0).abs() < 1e-9 && t[1].abs() < 1e-9, "{t:?}");
        assert_eq!(HeadScript::default().tremor_rad(0.3), [0.0, 0.0]);
    }

    #[test]
    fn no_head_table_is_none_and_other_tables_are_not_looked_at() {
        let text = "[scenario]\nname = \"x\"\n[world]\nwhatever = 3\n";
        assert_eq!(HeadScript::from_scenario_text(text, "mem").unwrap(), None);
        let s = HeadScript::from_scenario_text("[head]\n", "mem")
            .unwrap()
            .unwrap();
        assert_eq!(s, HeadScript::default());
    }

    #[test]
    fn bad_scripts_list_every_problem() {
        let text = r#"
[head]
noise_v = -0.1
[[head.segment]]
start_s = 2.0
duration_s = 1.0
roll_deg = 100.0
ramp_s = 0.6
[[head.segment]]
start_s = 2.5
duration_s = 1.0
[[head.dropout]]
start_s = 1.0
duration_s = 0.0
"#;
        let err = HeadScript::from_scenario_text(text, "s.toml").unwrap_err();
        let ScriptError::Invalid { problems, .. } = &err else {
            panic!("expected Invalid, got {err:?}");
        };
        assert_eq!(problems.len(), 5, "{problems:#?}");
        assert!(problems
            .iter()
            .any(|p| p.starts_with("segment[1].start_s = 2.5 overlaps")));
        assert!(problems
            .iter()
            .any(|p| p.starts_with("segment[0].roll_deg = 100")));
        assert!(problems
            .iter()
            .any(|p| p.starts_with("segment[0].ramp_s = 0.6")));
        assert!(
            err.to_string().starts_with("s.toml: [head]: 5 problem(s)"),
            "{err}"
        );
        let err = HeadScript::from_scenario_text(
            "[head]\n[[head.segment]]\nstart_s = 1\nduration_s = 1\nyaw_deg = 3\n",
            "y",
        )
        .unwrap_err();
        assert!(
            matches!(err, ScriptError::Parse { .. }) && err.to_string().contains("yaw_deg"),
            "{err}"
        );
        let err = HeadScript::from_scenario_file(Path::new("/nonexistent/s.toml")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/s.toml"), "{err}");
    }
    /// A scenario that extends another (a realistic variant of a thesis experiment) plays
    /// its base's head script.
    #[test]
    fn a_scenario_inherits_the_head_script_of_its_base() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("base.toml"),
            "[scenario]\nname = \"b\"\n[head]\n[[head.segment]]\nstart_s = 1.5\nduration_s = 2\nroll_deg = -25\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("look.toml"),
            "extends = \"base.toml\"\n[scenario]\nname = \"l\"\n[look]\npreset = \"realistic\"\n",
        )
        .unwrap();
        let script = HeadScript::from_scenario_file(&dir.path().join("look.toml"))
            .unwrap()
            .unwrap();
        assert_eq!(script.segments.len(), 1);
        assert!((script.angles_rad(2.5)[1] + 25f64.to_radians()).abs() < 1e-9);
    }

    #[test]
    fn the_tremor_is_finite_at_any_finite_time() {
        let script = HeadScript::from_scenario_text(
            "[head]\ntremor_amplitude_deg = 2.0\ntremor_frequency_hz = 5.0\n",
            "t.toml",
        )
        .unwrap()
        .unwrap();
        for t_s in [
            0.0,
            0.05,
            1.0e6,
            2.237_391_881_250_162_5e307,
            f64::MAX,
            -f64::MAX,
        ] {
            let tremor = script.tremor_rad(t_s);
            assert!(tremor.iter().all(|v| v.is_finite()), "{tremor:?} at {t_s}");
        }
        // a quarter period in: the sine at its top
        let q = script.tremor_rad(0.05);
        assert!((q[0] - 2.0f64.to_radians()).abs() < 1e-12, "{q:?}");
    }
}
