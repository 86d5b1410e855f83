//! The run's config file: the launcher's own section, the services it starts, and every
//! service's section, all validated before anything starts.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use service_runtime::config::{check_range, read_table, section_from_table};
use service_runtime::{ConfigError, Validate};

use crate::supervisor::Policy;

/// The `[launcher]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LauncherSection {
    /// period of the supervision loop, ms (child exits and heartbeats are seen this often)
    pub tick_ms: u64,
    /// period of `system/health` when nothing changes, ms
    pub health_period_ms: u64,
    /// period of the iceoryx2 dead-node scan (the backstop behind waitpid), ms
    pub node_scan_period_ms: u64,
    /// how long a shutdown may take before the remaining children are killed, ms
    pub shutdown_timeout_ms: u64,
    /// folder where a running launcher leaves its address for `freespace status` and friends
    pub run_dir: PathBuf,
    /// print a status line about once a second
    pub status_line: bool,
    /// let `freespace fault` inject the faults that need the service's help (panic,
    /// garbage, slow, stale); off unless a run asks for it
    pub fault_injection: bool,
}

impl Default for LauncherSection {
    fn default() -> Self {
        Self {
            tick_ms: 5,
            health_period_ms: 100,
            node_scan_period_ms: 50,
            shutdown_timeout_ms: 6000,
            run_dir: std::env::temp_dir().join("freespace-runs"),
            status_line: true,
            fault_injection: false,
        }
    }
}

impl Validate for LauncherSection {
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        check_range(&mut p, "tick_ms", self.tick_ms, 1, 20);
        check_range(&mut p, "health_period_ms", self.health_period_ms, 10, 200);
        check_range(
            &mut p,
            "node_scan_period_ms",
            self.node_scan_period_ms,
            10,
            1000,
        );
        check_range(
            &mut p,
            "shutdown_timeout_ms",
            self.shutdown_timeout_ms,
            100,
            60_000,
        );
        p
    }
}

/// The `[referee]` section: the chair's body as the run's referee checks it against the
/// scenario's obstacles (see `crate::referee`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefereeSection {
    /// how far the footprint rectangle reaches ahead of the base origin (the floor point
    /// between the drive wheels), base frame, metres
    pub footprint_front_m: f64,
    /// how far it reaches behind the base origin, metres
    pub footprint_rear_m: f64,
    /// its width, centred on the base's x axis, metres; not below the estimator's
    /// `chair_width_m`
    pub footprint_width_m: f64,
    /// height of the chair with its user, metres: a box whose underside is at or above it
    /// (a high bar, a lintel) cannot be touched
    pub chair_height_m: f64,
}

impl Default for RefereeSection {
    fn default() -> Self {
        Self {
            footprint_front_m: 0.85,
            footprint_rear_m: 0.25,
            footprint_width_m: 0.64,
            chair_height_m: 1.35,
        }
    }
}

impl RefereeSection {
    /// The footprint's length, front to rear, metres.
    pub fn footprint_length_m(&self) -> f64 {
        self.footprint_front_m + self.footprint_rear_m
    }
}

impl Validate for RefereeSection {
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        check_range(
            &mut p,
            "footprint_front_m",
            self.footprint_front_m,
            0.0,
            5.0,
        );
        check_range(&mut p, "footprint_rear_m", self.footprint_rear_m, 0.0, 5.0);
        check_range(
            &mut p,
            "footprint_width_m",
            self.footprint_width_m,
            0.1,
            5.0,
        );
        check_range(&mut p, "chair_height_m", self.chair_height_m, 0.3, 3.0);
        if self.footprint_length_m() < 0.1 {
            p.push(format!(
                "footprint_front_m + footprint_rear_m = {} must be at least 0.1 m",
                self.footprint_length_m()
            ));
        }
        p
    }
}

/// One `[[service]]` entry: a process the launcher starts and supervises.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceEntry {
    /// name (heartbeats, health, CLI)
    pub name: String,
    /// the binary: a bare name is looked up next to the `freespace` binary, a path is
    /// taken as it is (relative to the config file)
    pub bin: String,
    /// extra arguments after `--config FILE`
    #[serde(default)]
    pub args: Vec<String>,
    /// the config section the service reads; the launcher validates it before starting.
    /// Default: the service's name. `""` for a binary with no section.
    #[serde(default)]
    pub section: Option<String>,
    /// leave the entry in the file but do not start it
    #[serde(default = "yes")]
    pub enabled: bool,
    /// supervision policy
    #[serde(default)]
    pub policy: Policy,
}

fn yes() -> bool {
    true
}

impl ServiceEntry {
    /// The config section this service reads, if any.
    pub fn section(&self) -> Option<&str> {
        match self.section.as_deref() {
            Some("") => None,
            Some(s) => Some(s),
            None => Some(self.name.as_str()),
        }
    }
}

/// A validated run config.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// the file it came from (absolute)
    pub path: PathBuf,
    /// `[launcher]`
    pub launcher: LauncherSection,
    /// the enabled services, in start order
    pub services: Vec<ServiceEntry>,
    /// `[capture]`, when present
    pub capture: Option<capture::service::CaptureConfig>,
    /// `[actuation]`, when present
    pub actuation: Option<actuation::service::ActuationConfig>,
    /// `[stereo]`, when present
    pub stereo: Option<stereo::service::StereoConfig>,
    /// `[mapping]`, when present
    pub mapping: Option<mapping::service::MappingServiceConfig>,
    /// `[estimation]`, when present
    pub estimation: Option<estimation::service::EstimationServiceConfig>,
    /// `[referee]` (defaults when absent)
    pub referee: RefereeSection,
}

/// Sections this launcher knows how to validate. Any other top-level key is an error (a
/// typo must not silently fall back to defaults).
pub const KNOWN_SECTIONS: [&str; 9] = [
    "launcher",
    "referee",
    "service",
    "capture",
    "actuation",
    "stereo",
    "mapping",
    "user_input",
    "estimation",
];

fn collect<T>(problems: &mut Vec<String>, r: Result<T, ConfigError>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(ConfigError::Invalid {
            problems: list,
            section,
            ..
        }) => {
            problems.extend(list.into_iter().map(|p| format!("[{section}] {p}")));
            None
        }
        Err(ConfigError::Parse { message, .. }) => {
            problems.push(message);
            None
        }
        Err(e) => {
            problems.push(e.to_string());
            None
        }
    }
}

impl RunConfig {
    /// Loads and validates the whole file, reporting every problem at once.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let path = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
        let table = read_table(&path)?;
        let mut problems = Vec::new();
        for key in table.keys() {
            if !KNOWN_SECTIONS.contains(&key.as_str()) {
                problems.push(format!(
                    "unknown section [{key}] (known: {})",
                    KNOWN_SECTIONS.join(", ")
                ));
            }
        }
        let launcher = if table.contains_key("launcher") {
            collect(&mut problems, section_from_table(&table, &path, "launcher"))
        } else {
            Some(LauncherSection::default())
        };
        let services: Vec<ServiceEntry> = match table.get("service") {
            None => {
                problems.push("no [[service]] entries: nothing to start".into());
                Vec::new()
            }
            Some(v) => match v.clone().try_into::<Vec<ServiceEntry>>() {
                Ok(s) => s,
                Err(e) => {
                    problems.push(format!("[[service]]: {e}"));
                    Vec::new()
                }
            },
        };
        let services: Vec<ServiceEntry> = services.into_iter().filter(|s| s.enabled).collect();
        for (i, s) in services.iter().enumerate() {
            if s.name.is_empty() || s.name.len() >= ipc_types::NAME_CAPACITY {
                problems.push(format!(
                    "service[{i}].name = {:?} must be 1..{} bytes",
                    s.name,
                    ipc_types::NAME_CAPACITY - 1
                ));
            }
            if !s
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                problems.push(format!(
                    "service[{i}].name = {:?} may only hold letters, digits, '-' and '_'",
                    s.name
                ));
            }
            if services[..i].iter().any(|o| o.name == s.name) {
                problems.push(format!("service name {:?} appears twice", s.name));
            }
            problems.extend(s.policy.validate(&s.name));
            if let Some(section) = s.section() {
                if !table.contains_key(section) {
                    problems.push(format!(
                        "service {:?} reads section [{section}], which the file does not have",
                        s.name
                    ));
                }
            }
        }
        if services.len() > ipc_types::MAX_SERVICES {
            problems.push(format!(
                "{} services enabled; at most {} fit in system/health",
                services.len(),
                ipc_types::MAX_SERVICES
            ));
        }
        let capture = if table.contains_key("capture") {
            collect(&mut problems, section_from_table(&table, &path, "capture"))
        } else {
            None
        };
        let actuation = if table.contains_key("actuation") {
            collect(
                &mut problems,
                section_from_table(&table, &path, "actuation"),
            )
        } else {
            None
        };
        let stereo = if table.contains_key("stereo") {
            collect(&mut problems, section_from_table(&table, &path, "stereo"))
        } else {
            None
        };
        let mapping = if table.contains_key("mapping") {
            collect(&mut problems, section_from_table(&table, &path, "mapping"))
        } else {
            None
        };
        let estimation: Option<estimation::service::EstimationServiceConfig> =
            if table.contains_key("estimation") {
                collect(
                    &mut problems,
                    section_from_table(&table, &path, "estimation"),
                )
            } else {
                None
            };
        let referee = if table.contains_key("referee") {
            collect(&mut problems, section_from_table(&table, &path, "referee"))
        } else {
            Some(RefereeSection::default())
        };
        if let (Some(r), Some(e)) = (&referee, &estimation) {
            let chair_width_m = f64::from(e.estimator.chair_width_m);
            if r.footprint_width_m < chair_width_m - 1e-6 {
                problems.push(format!(
                    "[referee] footprint_width_m = {} must not be below [estimation.estimator] \
                     chair_width_m = {}: the referee would judge a narrower chair \
                     than the one estimation plans for",
                    r.footprint_width_m, e.estimator.chair_width_m
                ));
            }
        }
        if let Some(e) = &estimation {
            let runs_estimation = services.iter().any(|s| s.section() == Some("estimation"));
            let runs_user_input = services.iter().any(|s| s.section() == Some("user_input"));
            if runs_estimation && !runs_user_input && e.head_timeout_ms != 0 {
                problems.push(format!(
                    "[estimation] head_timeout_ms = {} requires the head stream in every mode, \
                     but no service reads [user_input]: the chair would never drive (set \
                     head_timeout_ms = 0 for a run without user input)",
                    e.head_timeout_ms
                ));
            }
        }
        match (launcher, referee) {
            (Some(launcher), Some(referee)) if problems.is_empty() => Ok(Self {
                path,
                launcher,
                services,
                capture,
                actuation,
                stereo,
                mapping,
                estimation,
                referee,
            }),
            _ => Err(ConfigError::Invalid {
                path,
                section: "all".into(),
                problems,
            }),
        }
    }

    /// Resolves a service's binary: a bare name next to the running `freespace` binary,
    /// a path relative to the config file.
    pub fn resolve_bin(&self, bin: &str) -> Result<PathBuf, String> {
        let candidate = if bin.contains('/') {
            let p = PathBuf::from(bin);
            if p.is_absolute() {
                p
            } else {
                self.path.parent().unwrap_or(Path::new(".")).join(p)
            }
        } else {
            let exe =
                std::env::current_exe().map_err(|e| format!("cannot find own binary: {e}"))?;
            exe.parent().unwrap_or(Path::new(".")).join(bin)
        };
        if candidate.is_file() {
            Ok(candidate)
        } else {
            Err(format!(
                "binary {bin:?} not found at {} (build it with `cargo build --release --workspace`)",
                candidate.display()
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<RunConfig, ConfigError> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("f.toml");
        std::fs::write(&path, text).expect("write");
        RunConfig::load(&path)
    }

    #[test]
    fn every_problem_is_listed() {
        let text = r#"
[launcher]
tick_ms = 0
[bogus]
x = 1
[[service]]
name = "capture"
bin = "freespace-capture"
[service.policy]
backoff_factor = 0.5
[[service]]
name = "capture"
bin = "x"
section = ""
[capture]
source = "sim"
fps = 0
[actuation]
driver = "serial"
[estimation]
rate_hz = 1.0
"#;
        let err = load(text).expect_err("invalid").to_string();
        for needle in [
            "[launcher] tick_ms = 0",
            "unknown section [bogus]",
            "appears twice",
            "fps = 0",
            "needs an [actuation.serial] section",
            "backoff_factor",
            "[estimation] rate_hz = 1 must be in",
        ] {
            assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
        }
    }

    #[test]
    fn referee_section_is_validated() {
        let text = r#"
[[service]]
name = "estimation"
bin = "x"
[estimation]
[estimation.estimator]
chair_width_m = 0.7
[referee]
footprint_front_m = -1.0
chair_height_m = 9
"#;
        let err = load(text).expect_err("invalid").to_string();
        for needle in [
            "[referee] footprint_front_m = -1 must be in",
            "[referee] chair_height_m = 9 must be in",
        ] {
            assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
        }
        let narrow = text
            .replace("footprint_front_m = -1.0", "footprint_width_m = 0.66")
            .replace("chair_height_m = 9", "");
        let err = load(&narrow)
            .expect_err("narrower than estimation's chair")
            .to_string();
        let needle = "[referee] footprint_width_m = 0.66 must not be below [estimation.estimator] chair_width_m = 0.7";
        assert!(err.contains(needle), "missing {needle:?} in:\n{err}");
        let err = load(
            "[[service]]\nname = \"a\"\nbin = \"x\"\nsection = \"\"\n[referee]\nwidth_m = 1\n",
        )
        .expect_err("unknown key")
        .to_string();
        assert!(err.contains("width_m"), "{err}");
    }

    #[test]
    fn estimation_without_user_input_must_not_require_the_head() {
        let text = "[[service]]\nname = \"estimation\"\nbin = \"x\"\n[estimation]\n";
        let err = load(text)
            .expect_err("head required, no user input")
            .to_string();
        assert!(
            err.contains("[estimation] head_timeout_ms = 150 requires the head stream"),
            "{err}"
        );
        load(&format!("{text}head_timeout_ms = 0\n")).expect("head not required");
        let with_head = format!(
            "{text}[[service]]\nname = \"user-input\"\nbin = \"y\"\nsection = \"user_input\"\n[user_input]\n"
        );
        load(&with_head).expect("user input runs");
    }

    #[test]
    fn shipped_default_config_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/freespace.toml");
        let cfg = RunConfig::load(&path).expect("config/freespace.toml must be valid");
        assert!(cfg.services.iter().any(|s| s.name == "actuation"));
        assert!(cfg.services.iter().any(|s| s.name == "estimation"));
        assert!(cfg.estimation.is_some());
        assert_eq!(cfg.referee, RefereeSection::default());
    }
}
