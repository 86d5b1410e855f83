//! The user-input service: a head source in, `input/head` out at `rate_hz` with the stream's
//! quality. A lost stream is published as lost (zero commands), never papered over.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ipc_types::{HeadCommand, HeadQuality, HeadWindow, Header, INPUT_HEAD};
use serde::Deserialize;
use service_runtime::config::check_range;
use service_runtime::context::create_publisher_with_retry;
use service_runtime::{monotonic_ns, open_topic, ConfigError, ServiceContext, Throttle, Validate};

use crate::calibration::HeadCalibration;
use crate::csv::{load_csv, CsvReplay};
use crate::processor::{HeadOutput, HeadProcessor, QualityConfig};
use crate::sim::{HeadScript, HeadSimulator};
use crate::source::{CsvSource, HeadSource, SerialSource, SimSource, SourceEvent};

/// Environment variable with the run's start (CLOCK_MONOTONIC ns): scenario time 0 of the
/// head script and the CSV replay, so a restarted service continues the same timeline.
pub const ENV_RUN_START_NS: &str = "FREESPACE_RUN_START_NS";
/// The config section.
pub const SECTION: &str = "user_input";
/// The source is polled at least this often, whatever `rate_hz` is.
const POLL_PERIOD: Duration = Duration::from_millis(5);

/// Where the head readings come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// the scripted head of the scenario's `[head]` table
    #[default]
    Sim,
    /// the microcontroller on a serial port (`$HEAD` lines)
    Serial,
    /// a CSV recording
    Csv,
}

/// The `[user_input]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UserInputConfig {
    /// `"sim"`, `"serial"` or `"csv"`
    pub source: SourceKind,
    /// `input/head` messages per second (the sim also samples at this rate), Hz
    pub rate_hz: f64,
    /// no valid reading for longer than this: the stream is lost, ms
    pub staleness_ms: u64,
    /// a rejected reading keeps the stream degraded for this long, ms
    pub degraded_hold_ms: u64,
    /// serial device of the microcontroller (`source = "serial"`)
    pub port: String,
    /// its baud rate
    pub baud: u32,
    /// the recording (`source = "csv"`), relative to the config file
    pub csv_path: Option<PathBuf>,
    /// sim: the scenario whose `[head]` table is played when the launcher gives none
    /// (`FREESPACE_SCENARIO`), relative to the config file
    pub scenario: Option<PathBuf>,
    /// the user's calibration file, relative to the config file
    pub calibration_file: Option<PathBuf>,
    /// an inline calibration instead of a file (every field has the default)
    pub calibration: Option<HeadCalibration>,
}

impl Default for UserInputConfig {
    fn default() -> Self {
        Self {
            source: SourceKind::Sim,
            rate_hz: 50.0,
            staleness_ms: 100,
            degraded_hold_ms: 500,
            port: "/dev/ttyACM0".into(),
            baud: 115_200,
            csv_path: None,
            scenario: None,
            calibration_file: None,
            calibration: None,
        }
    }
}

impl Validate for UserInputConfig {
    fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        check_range(&mut p, "rate_hz", self.rate_hz, 10.0, 200.0);
        check_range(&mut p, "staleness_ms", self.staleness_ms, 20, 1000);
        check_range(&mut p, "degraded_hold_ms", self.degraded_hold_ms, 0, 10_000);
        // the sim samples at rate_hz: a staleness limit under two periods would flicker
        if self.rate_hz.is_finite()
            && self.rate_hz > 0.0
            && (self.staleness_ms as f64) < 2000.0 / self.rate_hz
        {
            p.push(format!(
                "staleness_ms = {} must be at least two periods of rate_hz = {} ({:.0} ms)",
                self.staleness_ms,
                self.rate_hz,
                2000.0 / self.rate_hz
            ));
        }
        match self.source {
            SourceKind::Serial => {
                if self.port.trim().is_empty() {
                    p.push(format!("port = {:?} must name a serial device", self.port));
                }
                if !(1_200..=4_000_000).contains(&self.baud) {
                    p.push(format!("baud = {} must be in 1200..=4000000", self.baud));
                }
            }
            SourceKind::Csv if self.csv_path.is_none() => {
                p.push("source = \"csv\" needs csv_path".into())
            }
            SourceKind::Csv | SourceKind::Sim => {}
        }
        if self.calibration_file.is_some() && self.calibration.is_some() {
            p.push("give calibration_file or a [user_input.calibration] table, not both".into());
        }
        if let Some(cal) = &self.calibration {
            p.extend(
                cal.problems()
                    .into_iter()
                    .map(|c| format!("calibration.{c}")),
            );
        }
        p
    }
}

impl UserInputConfig {
    /// The quality limits of this config.
    pub fn quality(&self) -> QualityConfig {
        QualityConfig {
            staleness_ms: self.staleness_ms,
            degraded_hold_ms: self.degraded_hold_ms,
        }
    }
}

/// A file the config names could not be used: a config error (exit code 78), since a
/// restart would not help.
fn file_problem(config_path: &Path, problem: impl std::fmt::Display) -> anyhow::Error {
    ConfigError::Invalid {
        path: config_path.to_owned(),
        section: SECTION.into(),
        problems: vec![problem.to_string()],
    }
    .into()
}

/// The calibration in force: the file, else the inline table, else the defaults.
pub fn load_calibration(
    cfg: &UserInputConfig,
    config_path: &Path,
) -> anyhow::Result<HeadCalibration> {
    let base = config_path.parent().unwrap_or(Path::new("."));
    match (&cfg.calibration_file, &cfg.calibration) {
        (Some(file), _) => {
            HeadCalibration::load(&base.join(file)).map_err(|e| file_problem(config_path, e))
        }
        (None, Some(inline)) => Ok(inline.clone()),
        (None, None) => Ok(HeadCalibration::default()),
    }
}

/// The scenario file for the sim source: the launcher's `FREESPACE_SCENARIO`, else
/// `scenario` relative to the config file.
pub fn scenario_path(cfg: &UserInputConfig, config_path: &Path) -> Option<PathBuf> {
    if let Ok(p) = std::env::var(ipc_types::ENV_SCENARIO) {
        return Some(PathBuf::from(p));
    }
    let base = config_path.parent().unwrap_or(Path::new("."));
    cfg.scenario.as_ref().map(|s| base.join(s))
}

/// Opens the configured source.
pub fn open_source(
    cfg: &UserInputConfig,
    config_path: &Path,
    cal: &HeadCalibration,
    run_start_ns: u64,
) -> anyhow::Result<Box<dyn HeadSource>> {
    let base = config_path.parent().unwrap_or(Path::new("."));
    let period_ns = (1e9 / cfg.rate_hz) as u64;
    Ok(match cfg.source {
        SourceKind::Sim => {
            let script = match scenario_path(cfg, config_path) {
                Some(path) => HeadScript::from_scenario_file(&path)
                    .map_err(|e| file_problem(config_path, e))?
                    .unwrap_or_else(|| {
                        tracing::info!(scenario = %path.display(), "the scenario has no [head] table: the simulated head stays upright");
                        HeadScript::default()
                    }),
                None => {
                    tracing::info!("no scenario: the simulated head stays upright");
                    HeadScript::default()
                }
            };
            let sim = HeadSimulator::new(script, cal.sensor_model());
            Box::new(SimSource::new(sim, run_start_ns, period_ns))
        }
        SourceKind::Serial => Box::new(SerialSource::open(&cfg.port, cfg.baud)?),
        SourceKind::Csv => {
            let file = cfg
                .csv_path
                .as_ref()
                .ok_or_else(|| file_problem(config_path, "source = \"csv\" needs csv_path"))?;
            let rows = load_csv(&base.join(file)).map_err(|e| file_problem(config_path, e))?;
            Box::new(CsvSource::new(CsvReplay::new(rows), run_start_ns))
        }
    })
}

/// The message for one output. Commands are clamped to [-1, 1] (they are by construction).
pub fn to_message(out: &HeadOutput, seq: u64, now_ns: u64) -> HeadCommand {
    HeadCommand {
        header: Header::new(seq, now_ns.max(1), 0),
        raw_voltage_v: out.raw_voltage_v.map(|v| v as f32),
        angle_rad: out.angle_rad.map(|a| a as f32),
        window: out.window as u32,
        quality: out.quality as u32,
        forward_cmd: (out.forward_cmd as f32).clamp(-1.0, 1.0),
        turn_cmd: (out.turn_cmd as f32).clamp(-1.0, 1.0),
    }
}

/// A message that says "lost" and commands nothing (valid by construction).
fn lost_message(seq: u64, now_ns: u64) -> HeadCommand {
    HeadCommand {
        header: Header::new(seq, now_ns.max(1), 0),
        raw_voltage_v: [0.0; 2],
        angle_rad: [0.0; 2],
        window: HeadWindow::Neutral as u32,
        quality: HeadQuality::Lost as u32,
        forward_cmd: 0.0,
        turn_cmd: 0.0,
    }
}

fn quality_name(q: HeadQuality) -> &'static str {
    match q {
        HeadQuality::Good => "good",
        HeadQuality::Degraded => "degraded",
        HeadQuality::Lost => "lost",
    }
}

/// Runs the service until SIGTERM/SIGINT.
pub fn run(
    ctx: &mut ServiceContext,
    cfg: &UserInputConfig,
    config_path: &Path,
) -> anyhow::Result<()> {
    let cal = load_calibration(cfg, config_path)?;
    let run_start_ns = std::env::var(ENV_RUN_START_NS)
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or_else(monotonic_ns);
    let mut source = open_source(cfg, config_path, &cal, run_start_ns)?;
    let mut processor = HeadProcessor::new(&cal, cfg.quality());
    tracing::info!(
        source = source.name(),
        user = %cal.user,
        rate_hz = cfg.rate_hz,
        "head input running"
    );

    let node = ctx.node();
    let svc = open_topic::<HeadCommand>(node, &INPUT_HEAD)?;
    let publisher = create_publisher_with_retry(node, || {
        svc.publisher_builder()
            .max_loaned_samples(INPUT_HEAD.publisher_loaned)
            .create()
    })
    .map_err(|e| anyhow::anyhow!("publish {}: {e:?}", INPUT_HEAD.name))?;

    let period_ns = (1e9 / cfg.rate_hz) as u64;
    let mut next_publish_ns = monotonic_ns();
    let mut seq = 0u64;
    let mut events = Vec::new();
    let mut last_quality: Option<HeadQuality> = None;
    let mut last_window = HeadWindow::Neutral;
    let mut last_problem = String::new();
    let mut problem_log = Throttle::default();
    let mut invalid_log = Throttle::default();
    let mut finished_reported = false;

    loop {
        let now = monotonic_ns();
        source.poll(now, &mut events);
        for event in events.drain(..) {
            let (stamp_ns, problem) = match event {
                SourceEvent::Reading {
                    stamp_ns,
                    voltage_v,
                } => match processor.push(stamp_ns, voltage_v) {
                    Ok(()) => continue,
                    Err(e) => (stamp_ns, e.to_string()),
                },
                SourceEvent::Problem { stamp_ns, problem } => {
                    processor.mark_rejected(stamp_ns);
                    (stamp_ns, problem.to_string())
                }
            };
            if let Some(held) = problem_log.ready(now) {
                tracing::warn!(held, stamp_ns, "head reading rejected: {problem}");
            }
            last_problem = problem;
        }
        if source.finished() && !finished_reported {
            tracing::warn!(source = source.name(), "the head recording ended");
            finished_reported = true;
        }

        if now >= next_publish_ns {
            let out = processor.output(now);
            if last_quality != Some(out.quality) {
                match out.quality {
                    HeadQuality::Lost => tracing::error!(
                        source = source.name(),
                        staleness_ms = cfg.staleness_ms,
                        "head stream lost: no valid reading; commanding nothing"
                    ),
                    HeadQuality::Degraded => tracing::warn!(
                        source = source.name(),
                        last_problem = %last_problem,
                        "head stream degraded"
                    ),
                    HeadQuality::Good => tracing::info!(source = source.name(), "head stream good"),
                }
                last_quality = Some(out.quality);
            }
            if out.window != last_window {
                tracing::debug!(window = ?out.window, forward = out.forward_cmd, turn = out.turn_cmd, "head window");
                last_window = out.window;
            }
            let mut msg = to_message(&out, seq, now);
            if let Err(e) = msg.validate() {
                if let Some(held) = invalid_log.ready(now) {
                    tracing::error!(error = %e, held, "head message invalid; sending lost instead");
                }
                msg = lost_message(seq, now);
            }
            ctx.tamper(&mut msg);
            match publisher.send_copy(msg) {
                Ok(_) => seq += 1,
                Err(e) => tracing::warn!(error = ?e, "input/head not sent"),
            }
            tracing::trace!(quality = quality_name(out.quality), seq, "input/head");
            next_publish_ns = next_publish_ns.saturating_add(period_ns);
            if next_publish_ns <= now {
                next_publish_ns = now.saturating_add(period_ns);
            }
        }

        let until_publish = Duration::from_nanos(next_publish_ns.saturating_sub(monotonic_ns()));
        if !ctx.cycle(until_publish.min(POLL_PERIOD)) {
            return Ok(());
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<UserInputConfig, toml::de::Error> {
        toml::from_str(text)
    }

    #[test]
    fn defaults_are_valid_and_sim() {
        let cfg = parse("").unwrap();
        assert_eq!(cfg, UserInputConfig::default());
        assert_eq!(cfg.source, SourceKind::Sim);
        assert!(cfg.problems().is_empty());
    }

    #[test]
    fn the_shipped_config_section_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/freespace.toml");
        let cfg: UserInputConfig = service_runtime::load_section(&path, SECTION).unwrap();
        assert_eq!(cfg.source, SourceKind::Sim);
        assert_eq!(cfg.rate_hz, 50.0);
    }

    #[test]
    fn every_problem_is_listed() {
        let cfg = parse(
            "source = \"serial\"\nport = \"\"\nbaud = 10\nrate_hz = 500.0\nstaleness_ms = 5\n\
             calibration_file = \"c.toml\"\n[calibration]\nfilter_time_constant_s = 9.0\n",
        )
        .unwrap();
        let p = cfg.problems();
        assert_eq!(p.len(), 6, "{p:#?}");
        assert!(p.iter().any(|s| s.starts_with("rate_hz = 500 ")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("staleness_ms = 5 must be in")));
        assert!(p.iter().any(|s| s.starts_with("port = \"\"")));
        assert!(p.iter().any(|s| s.starts_with("baud = 10 ")));
        assert!(p.iter().any(|s| s.contains("not both")));
        assert!(p
            .iter()
            .any(|s| s.starts_with("calibration.filter_time_constant_s = 9 ")));
        let cfg = parse("source = \"csv\"\nstaleness_ms = 30\n").unwrap();
        let p = cfg.problems();
        assert_eq!(p.len(), 2, "{p:#?}");
        assert!(p.iter().any(|s| s.contains("needs csv_path")));
        assert!(p.iter().any(|s| s.contains("at least two periods")));
        assert!(parse("sorce = \"sim\"\n").is_err());
        assert!(parse("source = \"joystick\"\n").is_err());
    }

    #[test]
    fn calibration_comes_from_the_file_the_table_or_the_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let config_path = dir.path().join("freespace.toml");
        std::fs::write(
            dir.path().join("me.toml"),
            "user = \"me\"\n[roll]\nleft_v_per_g = 1.6\n",
        )
        .unwrap();
        let cfg = UserInputConfig {
            calibration_file: Some("me.toml".into()),
            ..UserInputConfig::default()
        };
        let cal = load_calibration(&cfg, &config_path).unwrap();
        assert_eq!((cal.user.as_str(), cal.roll.left_v_per_g), ("me", 1.6));
        let inline = HeadCalibration {
            user: "inline".into(),
            ..HeadCalibration::default()
        };
        let cfg = UserInputConfig {
            calibration: Some(inline.clone()),
            ..UserInputConfig::default()
        };
        assert_eq!(load_calibration(&cfg, &config_path).unwrap(), inline);
        let cal = load_calibration(&UserInputConfig::default(), &config_path).unwrap();
        assert_eq!(cal, HeadCalibration::default());
        // a bad file is a config error naming the file
        let cfg = UserInputConfig {
            calibration_file: Some("missing.toml".into()),
            ..UserInputConfig::default()
        };
        let err = load_calibration(&cfg, &config_path).unwrap_err();
        assert!(err.downcast_ref::<ConfigError>().is_some());
        assert!(format!("{err:#}").contains("missing.toml"), "{err:#}");
        assert_eq!(
            service_runtime::exit_code(&Err(err)),
            service_runtime::EXIT_CONFIG
        );
    }

    #[test]
    fn messages_validate_and_lost_commands_nothing() {
        let out = HeadOutput {
            raw_voltage_v: [2.5, 3.35],
            angle_rad: [0.0, 0.5],
            window: HeadWindow::Command,
            quality: HeadQuality::Good,
            forward_cmd: 0.0,
            turn_cmd: 0.66,
        };
        let m = to_message(&out, 3, 1_000);
        m.validate().unwrap();
        assert_eq!(
            (m.header.seq, m.header.stamp_ns, m.header.source_stamp_ns),
            (3, 1_000, 0)
        );
        assert_eq!(m.window, HeadWindow::Command as u32);
        let lost = lost_message(4, 2_000);
        lost.validate().unwrap();
        assert_eq!(lost.quality, HeadQuality::Lost as u32);
        assert_eq!((lost.forward_cmd, lost.turn_cmd), (0.0, 0.0));
        assert_eq!(quality_name(HeadQuality::Degraded), "degraded");
    }
}
