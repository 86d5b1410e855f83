//! `freespace calibrate`: the per-user head-sensor calibration, guided on the terminal with
//! the live voltages of the running system's `input/head` topic.
//!
//! The procedure itself is [`user_input::Calibrator`] (rest, left, right, forward,
//! backward). This module drives it:
//!
//! - [`run_calibration`] is the core loop. It takes any stream of [`HeadSample`]s and a
//!   [`CalibrationUi`], so it runs without a terminal and without IPC (the tests feed it a
//!   scripted person). A phase that fails (too noisy, too few samples, no tilt, the wrong
//!   way) is told to the user and repeated; a lost sensor stream restarts the phase once
//!   the stream is back.
//! - [`HeadSubscription`] is the IPC adapter: a subscriber on `input/head` of a running
//!   launcher's prefix ([`find_running_prefix`]), yielding samples until a timeout.
//! - [`TerminalUi`] prints the instructions, a live line and the summary.
//! - [`check_output`] and [`write_output`] refuse to overwrite a calibration unless forced.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::*;
use ipc_types::{HeadCommand, HeadQuality, INPUT_HEAD};
use service_runtime::{apply_qos, iox2_config, monotonic_ns};
use user_input::calibrator::{PhaseResult, PhaseStatus};
use user_input::{CalibrationError, CalibrationPhase, Calibrator, CalibratorConfig};
use user_input::{CalibratorError, HeadCalibration};

use crate::control::{discover_prefix, ControlError};
use crate::run::{current_run_file, RunFile};

/// Polling period of the subscription when no message is waiting.
const POLL_PERIOD: Duration = Duration::from_millis(5);

/// The calibration could not be done or saved.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// No run file (no `freespace run` on this machine) or an unreadable one.
    #[error(transparent)]
    NoRun(#[from] ControlError),
    /// The run file names a launcher that is no longer running.
    #[error("no running system: the run file {path} names launcher pid {pid} (prefix {prefix:?}), which is not running; start one with `freespace run`")]
    LauncherGone {
        /// the run file
        path: PathBuf,
        /// the launcher's pid in it
        pid: u32,
        /// the prefix in it
        prefix: String,
    },
    /// The run has no `input/head` topic (no user-input service was ever started).
    #[error("the run on prefix {prefix:?} has no {topic} topic (is the user-input service part of the run?): {message}")]
    NoHeadTopic {
        /// the prefix
        prefix: String,
        /// the topic
        topic: &'static str,
        /// iceoryx2's error
        message: String,
    },
    /// iceoryx2 refused a node or a port (for a subscriber: all slots may be taken).
    #[error("iceoryx2: {what}: {message}")]
    Ipc {
        /// what was being created
        what: String,
        /// iceoryx2's error
        message: String,
    },
    /// No `input/head` message arrived within the timeout after subscribing.
    #[error("no head-sensor messages on {topic} of prefix {prefix:?} within {timeout_s} s: is the user-input service running?")]
    NoHeadPublisher {
        /// the prefix
        prefix: String,
        /// the topic
        topic: &'static str,
        /// how long we waited, s
        timeout_s: f64,
    },
    /// The head messages stopped for longer than the timeout during the calibration.
    #[error("the head-sensor messages on {topic} of prefix {prefix:?} stopped for {timeout_s} s: the user-input service is gone")]
    HeadStreamStopped {
        /// the prefix
        prefix: String,
        /// the topic
        topic: &'static str,
        /// the timeout, s
        timeout_s: f64,
    },
    /// The sensor stream stayed lost for longer than the timeout.
    #[error("the head-sensor stream was lost for {lost_s:.1} s during phase {phase} (limit {timeout_s} s): check the sensor and its cable")]
    StreamLost {
        /// the phase running
        phase: CalibrationPhase,
        /// how long it was lost, s
        lost_s: f64,
        /// the limit, s
        timeout_s: f64,
    },
    /// The sample stream ended before every phase passed.
    #[error("the head samples ended during phase {phase}, before the calibration was complete")]
    SourceEnded {
        /// the phase running
        phase: CalibrationPhase,
    },
    /// A phase failed too many times in a row.
    #[error("phase {phase} failed {attempts} times; the last: {last}")]
    PhaseFailed {
        /// the phase
        phase: CalibrationPhase,
        /// attempts made
        attempts: u32,
        /// the last failure
        last: CalibratorError,
    },
    /// The calibrator refused its settings, or the measured calibration is invalid.
    #[error(transparent)]
    Calibrator(#[from] CalibratorError),
    /// The output file exists and `--force` was not given.
    #[error("{path} exists; pass --force to overwrite it")]
    OutputExists {
        /// the file
        path: PathBuf,
    },
    /// The output file cannot be written.
    #[error("cannot write the calibration to {path}: {error}")]
    OutputUnwritable {
        /// the file
        path: PathBuf,
        /// why (in the message, not as a source, so it is printed once)
        error: std::io::Error,
    },
    /// The calibration could not be turned into TOML.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// Ctrl-C or SIGTERM.
    #[error("calibration interrupted; nothing was written")]
    Interrupted,
    /// The timeout is not a positive number of seconds.
    #[error("--timeout-s = {timeout_s} must be a positive number of seconds (at most 3600)")]
    BadTimeout {
        /// the value given
        timeout_s: f64,
    },
}

/// The timeout of `--timeout-s`, checked.
pub fn timeout_from_secs(timeout_s: f64) -> Result<Duration, CalibrateError> {
    if !(timeout_s > 0.0 && timeout_s <= 3600.0) {
        return Err(CalibrateError::BadTimeout { timeout_s });
    }
    Duration::try_from_secs_f64(timeout_s).map_err(|_| CalibrateError::BadTimeout { timeout_s })
}

/// One reading of the head sensor as the calibration sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadSample {
    /// when it was taken (CLOCK_MONOTONIC), ns
    pub stamp_ns: u64,
    /// raw `[pitch, roll]` voltages, V
    pub voltage_v: [f64; 2],
    /// `[pitch, roll]` head angles under the calibration currently in use, rad (shown only)
    pub angle_rad: [f64; 2],
    /// the stream is lost: the voltages mean nothing
    pub lost: bool,
}

impl HeadSample {
    /// The sample an `input/head` message carries.
    pub fn from_message(m: &HeadCommand) -> Self {
        Self {
            stamp_ns: m.header.stamp_ns,
            voltage_v: m.raw_voltage_v.map(f64::from),
            angle_rad: m.angle_rad.map(f64::from),
            lost: m.quality == HeadQuality::Lost as u32,
        }
    }
}

/// Where the current phase stands, for the live line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// the phase
    pub phase: CalibrationPhase,
    /// what the calibrator said of the last sample
    pub status: PhaseStatus,
    /// time since the phase's first sample, s
    pub elapsed_s: f64,
    /// settle plus hold time of a phase, s
    pub total_s: f64,
    /// the last sample
    pub sample: HeadSample,
}

impl Progress {
    /// Share of the phase done, 0..=1.
    pub fn fraction(&self) -> f64 {
        if self.total_s > 0.0 {
            (self.elapsed_s / self.total_s).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }
}

/// What the person at the chair is told. Every call is one event of the procedure.
pub trait CalibrationUi {
    /// A phase starts (`attempt` 1) or is repeated (`attempt` > 1).
    fn phase_started(&mut self, phase: CalibrationPhase, instruction: &str, attempt: u32);
    /// A sample was taken in the current phase.
    fn progress(&mut self, progress: &Progress);
    /// The phase passed.
    fn phase_passed(&mut self, result: &PhaseResult);
    /// The phase failed and will be repeated.
    fn phase_failed(&mut self, error: &CalibratorError);
    /// A sample was not usable (not finite, stamped backwards) and was skipped.
    fn sample_rejected(&mut self, error: &CalibratorError);
    /// The sensor stream is lost; the phase waits for it.
    fn stream_lost(&mut self, phase: CalibrationPhase);
    /// The sensor stream is back; the phase starts over.
    fn stream_back(&mut self, phase: CalibrationPhase);
}

/// How [`run_calibration`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationOptions {
    /// the procedure's settings (tilt, settle and hold times, limits)
    pub calibrator: CalibratorConfig,
    /// everything the procedure does not measure (user, model, windows, filter, valid range)
    pub template: HeadCalibration,
    /// a phase that fails this many times in a row ends the calibration
    pub max_attempts: u32,
    /// a sensor stream lost for longer than this ends the calibration, s
    pub lost_timeout_s: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            calibrator: CalibratorConfig::default(),
            template: HeadCalibration::default(),
            max_attempts: 5,
            lost_timeout_s: 60.0,
        }
    }
}

/// Whether a phase error means "repeat the phase" (the person can fix it).
fn is_repeatable(e: &CalibratorError) -> bool {
    matches!(
        e,
        CalibratorError::TooFewSamples { .. }
            | CalibratorError::TooNoisy { .. }
            | CalibratorError::NoTilt { .. }
            | CalibratorError::WrongDirection { .. }
    )
}

/// Walks the person through every phase with the samples of `source`, and returns the
/// measured calibration (validated; the unmeasured fields from `opts.template`).
///
/// Lost samples are never used: the phase waits for the stream and starts over when it is
/// back. A repeatable phase error is told to `ui` and the phase runs again, up to
/// `opts.max_attempts` times. An error item of `source` ends the calibration with it.
pub fn run_calibration<S, U>(
    source: S,
    ui: &mut U,
    opts: &CalibrationOptions,
) -> Result<HeadCalibration, CalibrateError>
where
    S: IntoIterator<Item = Result<HeadSample, CalibrateError>>,
    U: CalibrationUi + ?Sized,
{
    let mut cal = Calibrator::new(opts.calibrator)?;
    let total_s = opts.calibrator.settle_s + opts.calibrator.hold_s;
    let tilt_deg = opts.calibrator.tilt_deg;
    let mut phase = CalibrationPhase::Rest;
    let mut attempt = 1;
    let mut phase_start_ns: Option<u64> = None;
    let mut lost_since_ns: Option<u64> = None;
    ui.phase_started(phase, &phase.instruction(tilt_deg), attempt);

    for item in source {
        let sample = item?;
        if sample.lost {
            match lost_since_ns {
                None => {
                    lost_since_ns = Some(sample.stamp_ns);
                    cal.restart_phase();
                    phase_start_ns = None;
                    ui.stream_lost(phase);
                }
                Some(since) => {
                    let lost_s = sample.stamp_ns.saturating_sub(since) as f64 * 1e-9;
                    if lost_s > opts.lost_timeout_s {
                        return Err(CalibrateError::StreamLost {
                            phase,
                            lost_s,
                            timeout_s: opts.lost_timeout_s,
                        });
                    }
                }
            }
            continue;
        }
        if lost_since_ns.take().is_some() {
            ui.stream_back(phase);
            ui.phase_started(phase, &phase.instruction(tilt_deg), attempt);
        }
        let status = match cal.push(sample.stamp_ns, sample.voltage_v) {
            Ok(status) => status,
            Err(
                e @ (CalibratorError::NotFinite { .. } | CalibratorError::StampBackwards { .. }),
            ) => {
                ui.sample_rejected(&e);
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let start_ns = *phase_start_ns.get_or_insert(sample.stamp_ns);
        ui.progress(&Progress {
            phase,
            status,
            elapsed_s: sample.stamp_ns.saturating_sub(start_ns) as f64 * 1e-9,
            total_s,
            sample,
        });
        if status != PhaseStatus::Complete {
            continue;
        }
        phase_start_ns = None;
        match cal.finish_phase() {
            Ok(result) => {
                ui.phase_passed(&result);
                match cal.phase() {
                    None => return Ok(cal.result(&opts.template)?),
                    Some(next) => {
                        phase = next;
                        attempt = 1;
                        ui.phase_started(phase, &phase.instruction(tilt_deg), attempt);
                    }
                }
            }
            Err(e) if is_repeatable(&e) => {
                if attempt >= opts.max_attempts {
                    return Err(CalibrateError::PhaseFailed {
                        phase,
                        attempts: attempt,
                        last: e,
                    });
                }
                ui.phase_failed(&e);
                attempt += 1;
                ui.phase_started(phase, &phase.instruction(tilt_deg), attempt);
            }
            Err(e) => return Err(e.into()),
        }
    }
    Err(CalibrateError::SourceEnded { phase })
}

/// The prefix of the running launcher: `explicit` if given, else the one in the run file of
/// `run_dir`, whose launcher must still be alive.
pub fn find_running_prefix(
    explicit: Option<&str>,
    run_dir: &Path,
) -> Result<String, CalibrateError> {
    if let Some(p) = explicit {
        return Ok(p.to_owned());
    }
    let prefix = discover_prefix(run_dir)?;
    let path = current_run_file(run_dir);
    // discover_prefix parsed it already; read the pid too
    let run: Option<RunFile> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    if let Some(run) = run {
        if !process_alive(run.pid) {
            return Err(CalibrateError::LauncherGone {
                path,
                pid: run.pid,
                prefix,
            });
        }
    }
    Ok(prefix)
}

/// Whether a process with this pid exists (signal 0).
fn process_alive(pid: u32) -> bool {
    let Ok(raw) = i32::try_from(pid) else {
        return false;
    };
    match nix::sys::signal::kill(nix::unistd::Pid::from_raw(raw), None) {
        Ok(()) => true,
        // it exists, it is just not ours to signal
        Err(e) => e == nix::errno::Errno::EPERM,
    }
}

type HeadSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, HeadCommand, ()>;

/// A subscriber on a run's `input/head`, as an iterator of samples. It ends with an error
/// when no message comes within the timeout (none at all: [`CalibrateError::NoHeadPublisher`];
/// after some: [`CalibrateError::HeadStreamStopped`]) or when `stop` is set
/// ([`CalibrateError::Interrupted`]). Invalid messages are skipped.
pub struct HeadSubscription {
    prefix: String,
    timeout_ns: u64,
    stop: Arc<AtomicBool>,
    last_message_ns: u64,
    any_message: bool,
    finished: bool,
    // the subscriber before its node: fields drop in order
    subscriber: HeadSubscriber,
    _node: Node<ipc::Service>,
}

impl HeadSubscription {
    /// Subscribes to `input/head` of the run on `prefix`. The topic must exist (it is opened,
    /// never created, so no run leaves nothing behind).
    pub fn open(
        prefix: &str,
        timeout: Duration,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, CalibrateError> {
        let ipc = |what: &str, e: &dyn std::fmt::Debug| CalibrateError::Ipc {
            what: what.to_owned(),
            message: format!("{e:?}"),
        };
        let cfg = iox2_config(prefix).map_err(|e| ipc("config", &e))?;
        let node_name: NodeName = "freespace-calibrate"
            .try_into()
            .map_err(|e| ipc("node name", &e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| ipc("create node", &e))?;
        let name: ServiceName = INPUT_HEAD
            .name
            .try_into()
            .map_err(|e| ipc("topic name", &e))?;
        let svc = apply_qos(
            node.service_builder(&name)
                .publish_subscribe::<HeadCommand>(),
            &INPUT_HEAD,
        )
        .open()
        .map_err(|e| CalibrateError::NoHeadTopic {
            prefix: prefix.to_owned(),
            topic: INPUT_HEAD.name,
            message: format!("{e:?}"),
        })?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(INPUT_HEAD.subscriber_buffer)
            .create()
            .map_err(|e| {
                ipc(
                    &format!(
                        "subscribe to {} (at most {} subscribers)",
                        INPUT_HEAD.name, INPUT_HEAD.max_subscribers
                    ),
                    &e,
                )
            })?;
        Ok(Self {
            prefix: prefix.to_owned(),
            timeout_ns: timeout.as_nanos().min(u128::from(u64::MAX)) as u64,
            stop,
            last_message_ns: monotonic_ns(),
            any_message: false,
            finished: false,
            subscriber,
            _node: node,
        })
    }

    fn next_sample(&mut self) -> Result<HeadSample, CalibrateError> {
        loop {
            if self.stop.load(Ordering::SeqCst) {
                return Err(CalibrateError::Interrupted);
            }
            match self.subscriber.receive() {
                Ok(Some(s)) => {
                    let m: HeadCommand = *s;
                    self.last_message_ns = monotonic_ns();
                    self.any_message = true;
                    match m.validate() {
                        Ok(()) => return Ok(HeadSample::from_message(&m)),
                        Err(e) => {
                            tracing::warn!("invalid {} message skipped: {e}", INPUT_HEAD.name)
                        }
                    }
                }
                Ok(None) => {
                    let silent_ns = monotonic_ns().saturating_sub(self.last_message_ns);
                    if silent_ns > self.timeout_ns {
                        let timeout_s = self.timeout_ns as f64 * 1e-9;
                        return Err(if self.any_message {
                            CalibrateError::HeadStreamStopped {
                                prefix: self.prefix.clone(),
                                topic: INPUT_HEAD.name,
                                timeout_s,
                            }
                        } else {
                            CalibrateError::NoHeadPublisher {
                                prefix: self.prefix.clone(),
                                topic: INPUT_HEAD.name,
                                timeout_s,
                            }
                        });
                    }
                    std::thread::sleep(POLL_PERIOD);
                }
                Err(e) => {
                    return Err(CalibrateError::Ipc {
                        what: format!("receive {}", INPUT_HEAD.name),
                        message: format!("{e:?}"),
                    })
                }
            }
        }
    }
}

impl std::fmt::Debug for HeadSubscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HeadSubscription")
            .field("prefix", &self.prefix)
            .field("timeout_ns", &self.timeout_ns)
            .field("any_message", &self.any_message)
            .field("finished", &self.finished)
            .finish_non_exhaustive()
    }
}

impl Iterator for HeadSubscription {
    type Item = Result<HeadSample, CalibrateError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.finished {
            return None;
        }
        let item = self.next_sample();
        self.finished = item.is_err();
        Some(item)
    }
}

/// Checks before the calibration starts that `path` may be written: it must not exist
/// (unless `force`) and its folder must take a new file.
pub fn check_output(path: &Path, force: bool) -> Result<(), CalibrateError> {
    if path.exists() && !force {
        return Err(CalibrateError::OutputExists {
            path: path.to_owned(),
        });
    }
    if path.is_dir() {
        return Err(CalibrateError::OutputUnwritable {
            path: path.to_owned(),
            error: std::io::Error::new(std::io::ErrorKind::IsADirectory, "it is a directory"),
        });
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let probe = dir.join(format!(".freespace-calibrate-probe-{}", std::process::id()));
    std::fs::File::create(&probe).map_err(|source| CalibrateError::OutputUnwritable {
        path: path.to_owned(),
        error: source,
    })?;
    // the probe only showed the folder is writable; failing to remove it changes nothing
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes the calibration TOML to `path`. Without `force` an existing file is never
/// replaced (checked atomically, at the moment of creation).
pub fn write_output(cal: &HeadCalibration, path: &Path, force: bool) -> Result<(), CalibrateError> {
    let text = cal.to_toml()?;
    let mut options = std::fs::OpenOptions::new();
    options.write(true);
    if force {
        options.create(true).truncate(true);
    } else {
        options.create_new(true);
    }
    let mut file = options.open(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            CalibrateError::OutputExists {
                path: path.to_owned(),
            }
        } else {
            CalibrateError::OutputUnwritable {
                path: path.to_owned(),
                error: source,
            }
        }
    })?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(|source| CalibrateError::OutputUnwritable {
            path: path.to_owned(),
            error: source,
        })
}

/// The summary printed at the end: rest voltages and the sensitivity per side and axis.
pub fn summary(cal: &HeadCalibration, path: &Path) -> String {
    format!(
        "calibration written to {}\n\
         pitch: rest {:.3} V, forward {:.3} V/g, backward {:.3} V/g\n\
         roll:  rest {:.3} V, left {:.3} V/g, right {:.3} V/g",
        path.display(),
        cal.pitch.rest_v,
        cal.pitch.forward_v_per_g,
        cal.pitch.backward_v_per_g,
        cal.roll.rest_v,
        cal.roll.left_v_per_g,
        cal.roll.right_v_per_g,
    )
}

/// The terminal: instructions and results as lines, and a live line (rewritten in place on
/// a terminal, one line a second otherwise).
#[derive(Debug)]
pub struct TerminalUi<W: Write> {
    out: W,
    tty: bool,
    live_shown: bool,
    last_live_ns: Option<u64>,
}

impl<W: Write> TerminalUi<W> {
    /// A UI writing to `out`; `tty` says whether it is a terminal (live line in place).
    pub fn new(out: W, tty: bool) -> Self {
        Self {
            out,
            tty,
            live_shown: false,
            last_live_ns: None,
        }
    }

    /// What was written (for tests).
    pub fn into_inner(self) -> W {
        self.out
    }

    // A failed write to the terminal cannot be told to anyone; the procedure goes on.
    fn line(&mut self, text: &str) {
        if self.live_shown {
            let _ = writeln!(self.out);
            self.live_shown = false;
        }
        let _ = writeln!(self.out, "{text}");
        let _ = self.out.flush();
    }
}

impl<W: Write> TerminalUi<W> {
    /// Ends a live line still open, so what follows starts on its own line.
    pub fn finish(&mut self) {
        if self.live_shown {
            let _ = writeln!(self.out);
            let _ = self.out.flush();
            self.live_shown = false;
        }
    }
}

impl TerminalUi<std::io::Stdout> {
    /// A UI on standard output.
    pub fn stdout() -> Self {
        let out = std::io::stdout();
        let tty = out.is_terminal();
        Self::new(out, tty)
    }
}

/// The live line of one sample.
pub fn live_line(p: &Progress) -> String {
    const BAR: usize = 20;
    let filled = (p.fraction() * BAR as f64).round() as usize;
    let bar: String = (0..BAR)
        .map(|i| if i < filled { '#' } else { '.' })
        .collect();
    let state = match p.status {
        PhaseStatus::Settling => "settling".to_owned(),
        PhaseStatus::Collecting { samples } => format!("holding, {samples} samples"),
        PhaseStatus::Complete => "done".to_owned(),
    };
    format!(
        "{:<8} [{bar}] {:>3.0}%  pitch {:.3} V  roll {:.3} V  (angle pitch {:+.0} deg, roll {:+.0} deg)  {state}",
        p.phase.as_str(),
        p.fraction() * 100.0,
        p.sample.voltage_v[0],
        p.sample.voltage_v[1],
        p.sample.angle_rad[0].to_degrees(),
        p.sample.angle_rad[1].to_degrees(),
    )
}

impl<W: Write> CalibrationUi for TerminalUi<W> {
    fn phase_started(&mut self, phase: CalibrationPhase, instruction: &str, attempt: u32) {
        let n = CalibrationPhase::ALL
            .iter()
            .position(|&p| p == phase)
            .map_or(0, |i| i + 1);
        let again = if attempt > 1 {
            format!(" (attempt {attempt})")
        } else {
            String::new()
        };
        self.line(&format!(
            "\nstep {n} of {}: {phase}{again}\n  {instruction}",
            CalibrationPhase::ALL.len()
        ));
        self.last_live_ns = None;
    }

    fn progress(&mut self, p: &Progress) {
        let period_ns = if self.tty { 100_000_000 } else { 1_000_000_000 };
        let due = self
            .last_live_ns
            .is_none_or(|t| p.sample.stamp_ns.saturating_sub(t) >= period_ns);
        if !due {
            return;
        }
        self.last_live_ns = Some(p.sample.stamp_ns);
        let text = live_line(p);
        if self.tty {
            let _ = write!(self.out, "\r\x1b[K{text}");
            let _ = self.out.flush();
            self.live_shown = true;
        } else {
            self.line(&format!("  {text}"));
        }
    }

    fn phase_passed(&mut self, r: &PhaseResult) {
        let what = match r.sensitivity_v_per_g {
            Some(s) => format!("sensitivity {s:.3} V/g"),
            None => format!("rest pitch {:.3} V, roll {:.3} V", r.mean_v[0], r.mean_v[1]),
        };
        self.line(&format!(
            "  ok: {}: {what} ({} samples)",
            r.phase, r.samples
        ));
    }

    fn phase_failed(&mut self, error: &CalibratorError) {
        self.line(&format!("  not accepted: {error}"));
    }

    fn sample_rejected(&mut self, error: &CalibratorError) {
        tracing::debug!("sample skipped: {error}");
    }

    fn stream_lost(&mut self, phase: CalibrationPhase) {
        self.line(&format!(
            "  sensor stream lost during {phase}; waiting for it (the phase starts over)"
        ));
    }

    fn stream_back(&mut self, phase: CalibrationPhase) {
        self.line(&format!("  sensor stream back; {phase} starts over"));
    }
}

/// What `freespace calibrate` was asked for.
#[derive(Debug, Clone)]
pub struct CalibrateArgs {
    /// the calibration file to write
    pub out: PathBuf,
    /// replace `out` if it exists
    pub force: bool,
    /// the tilt asked for, degrees
    pub tilt_deg: f64,
    /// settle time of each phase (to read the instruction and move), s
    pub settle_s: f64,
    /// no head message (or a lost stream) for this long ends the calibration, s
    pub timeout_s: f64,
    /// the user's name for the file
    pub user: String,
    /// the iceoryx2 prefix of the run (default: the running launcher's)
    pub prefix: Option<String>,
    /// where the launcher leaves its run file
    pub run_dir: PathBuf,
}

/// `freespace calibrate`: finds the running system, walks the person through the phases on
/// the terminal, writes the calibration and returns the summary.
pub fn calibrate(args: &CalibrateArgs) -> Result<String, CalibrateError> {
    let timeout = timeout_from_secs(args.timeout_s)?;
    check_output(&args.out, args.force)?;
    let opts = CalibrationOptions {
        calibrator: CalibratorConfig {
            tilt_deg: args.tilt_deg,
            settle_s: args.settle_s,
            ..CalibratorConfig::default()
        },
        template: HeadCalibration {
            user: args.user.clone(),
            ..HeadCalibration::default()
        },
        lost_timeout_s: args.timeout_s,
        ..CalibrationOptions::default()
    };
    // settings first: a bad --tilt-deg is reported before anything is opened
    Calibrator::new(opts.calibrator)?;
    let prefix = find_running_prefix(args.prefix.as_deref(), &args.run_dir)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let flag = Arc::clone(&stop);
        ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)).map_err(|e| {
            CalibrateError::Ipc {
                what: "install the Ctrl-C handler".into(),
                message: e.to_string(),
            }
        })?;
    }
    let source = HeadSubscription::open(&prefix, timeout, stop)?;
    let mut ui = TerminalUi::stdout();
    ui.line(&format!(
        "head calibration on run {prefix:?}: {} steps; follow each instruction and hold still until the bar is full (Ctrl-C to abort)",
        CalibrationPhase::ALL.len()
    ));
    let cal = run_calibration(source, &mut ui, &opts);
    ui.finish();
    let cal = cal?;
    write_output(&cal, &args.out, args.force)?;
    Ok(summary(&cal, &args.out))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use std::cell::Cell;
    use std::rc::Rc;
    use user_input::calibration::{PitchCalibration, RollCalibration};
    use user_input::rng::SplitMix64;

    const MS: u64 = 1_000_000;

    /// The person's true sensor (what the calibration must find).
    fn truth() -> HeadCalibration {
        HeadCalibration {
            pitch: PitchCalibration {
                rest_v: 2.44,
                forward_v_per_g: 1.62,
                backward_v_per_g: 1.31,
            },
            roll: RollCalibration {
                rest_v: 2.56,
                left_v_per_g: 1.78,
                right_v_per_g: 1.35,
            },
            ..HeadCalibration::default()
        }
    }

    /// What the scripted person does in one attempt of one phase.
    #[derive(Debug, Clone, Copy)]
    struct Act {
        /// the head angles held, rad
        angles_rad: [f64; 2],
        /// voltage noise (a wobbling head), V
        noise_v: f64,
    }

    /// A person who does what they are told, holding still.
    fn obeys(phase: CalibrationPhase, tilt_deg: f64) -> Act {
        Act {
            angles_rad: phase.target_angles_rad(tilt_deg),
            noise_v: 0.01,
        }
    }

    /// The phase and attempt the person last heard announced.
    type Heard = Rc<Cell<(CalibrationPhase, u32)>>;

    /// The samples of a scripted person at 50 Hz: they act on the last instruction heard
    /// (`act`); samples with an index in `lost` are lost (carrying garbage voltages). Ends
    /// after 60 s.
    fn person(
        heard: Heard,
        act: impl Fn(CalibrationPhase, u32) -> Act,
        lost: std::ops::Range<usize>,
    ) -> impl Iterator<Item = Result<HeadSample, CalibrateError>> {
        let model = truth().sensor_model();
        let mut rng = SplitMix64::new(7);
        (0..3000).map(move |i| {
            let (phase, attempt) = heard.get();
            let a = act(phase, attempt);
            let v = model.voltages_v(a.angles_rad);
            let lost = lost.contains(&i);
            Ok(HeadSample {
                stamp_ns: 5_000 * MS + i as u64 * 20 * MS,
                voltage_v: if lost {
                    [0.0, 0.0]
                } else {
                    [
                        v[0] + a.noise_v * rng.gaussian(),
                        v[1] + a.noise_v * rng.gaussian(),
                    ]
                },
                angle_rad: a.angles_rad,
                lost,
            })
        })
    }

    /// Every event, as text, for assertions; tells the person what was announced.
    struct Recorder {
        heard: Heard,
        events: Vec<String>,
        progress: usize,
    }

    fn new_heard() -> Heard {
        Rc::new(Cell::new((CalibrationPhase::Rest, 1)))
    }

    impl Default for Recorder {
        fn default() -> Self {
            Self {
                heard: new_heard(),
                events: Vec::new(),
                progress: 0,
            }
        }
    }

    impl CalibrationUi for Recorder {
        fn phase_started(&mut self, phase: CalibrationPhase, _: &str, attempt: u32) {
            self.heard.set((phase, attempt));
            self.events.push(format!("start {phase} {attempt}"));
        }
        fn progress(&mut self, _: &Progress) {
            self.progress += 1;
        }
        fn phase_passed(&mut self, r: &PhaseResult) {
            self.events.push(format!("pass {}", r.phase));
        }
        fn phase_failed(&mut self, e: &CalibratorError) {
            let kind = match e {
                CalibratorError::TooNoisy { .. } => "noisy",
                CalibratorError::TooFewSamples { .. } => "few",
                CalibratorError::NoTilt { .. } => "notilt",
                CalibratorError::WrongDirection { .. } => "wrongway",
                _ => "other",
            };
            self.events.push(format!("fail {kind}"));
        }
        fn sample_rejected(&mut self, _: &CalibratorError) {
            self.events.push("rejected".into());
        }
        fn stream_lost(&mut self, phase: CalibrationPhase) {
            self.events.push(format!("lost {phase}"));
        }
        fn stream_back(&mut self, phase: CalibrationPhase) {
            self.events.push(format!("back {phase}"));
        }
    }

    fn assert_matches_truth(got: &HeadCalibration) {
        let want = truth();
        let pairs = [
            (
                "forward",
                got.pitch.forward_v_per_g,
                want.pitch.forward_v_per_g,
            ),
            (
                "backward",
                got.pitch.backward_v_per_g,
                want.pitch.backward_v_per_g,
            ),
            ("left", got.roll.left_v_per_g, want.roll.left_v_per_g),
            ("right", got.roll.right_v_per_g, want.roll.right_v_per_g),
        ];
        for (side, g, w) in pairs {
            assert!((g / w - 1.0).abs() < 0.02, "{side}: {g} vs {w}");
        }
        assert!((got.pitch.rest_v - want.pitch.rest_v).abs() < 0.01);
        assert!((got.roll.rest_v - want.roll.rest_v).abs() < 0.01);
    }

    const NEVER: std::ops::Range<usize> = 0..0;

    #[test]
    fn a_person_following_the_instructions_gives_the_true_sensitivities() {
        for tilt_deg in [90.0, 60.0] {
            let opts = CalibrationOptions {
                calibrator: CalibratorConfig {
                    tilt_deg,
                    ..CalibratorConfig::default()
                },
                template: HeadCalibration {
                    user: "test person".into(),
                    ..HeadCalibration::default()
                },
                ..CalibrationOptions::default()
            };
            let mut ui = Recorder::default();
            let source = person(ui.heard.clone(), move |p, _| obeys(p, tilt_deg), NEVER);
            let got = run_calibration(source, &mut ui, &opts).unwrap();
            assert_matches_truth(&got);
            assert_eq!(got.user, "test person");
            assert_eq!(
                ui.events,
                [
                    "start rest 1",
                    "pass rest",
                    "start left 1",
                    "pass left",
                    "start right 1",
                    "pass right",
                    "start forward 1",
                    "pass forward",
                    "start backward 1",
                    "pass backward"
                ]
            );
            // settle 1 s + hold 2 s at 50 Hz, per phase
            assert_eq!(ui.progress, 5 * 151);
        }
    }

    #[test]
    fn a_noisy_phase_is_said_and_repeated_and_then_passes() {
        // the head wobbles during the first left tilt, then the person holds still
        let act = |p, attempt| match (p, attempt) {
            (CalibrationPhase::Left, 1) => Act {
                noise_v: 0.2,
                ..obeys(p, 90.0)
            },
            _ => obeys(p, 90.0),
        };
        let mut ui = Recorder::default();
        let source = person(ui.heard.clone(), act, NEVER);
        let got = run_calibration(source, &mut ui, &CalibrationOptions::default()).unwrap();
        assert_matches_truth(&got);
        assert_eq!(
            &ui.events[..6],
            [
                "start rest 1",
                "pass rest",
                "start left 1",
                "fail noisy",
                "start left 2",
                "pass left"
            ]
        );
        assert_eq!(ui.events.len(), 12, "{:?}", ui.events);
    }

    #[test]
    fn the_wrong_way_and_no_tilt_are_said_and_the_phase_repeated() {
        // asked for left: first tilts right, then does not tilt at all, then gets it right
        let act = |p, attempt| match (p, attempt) {
            (CalibrationPhase::Left, 1) => obeys(CalibrationPhase::Right, 90.0),
            (CalibrationPhase::Left, 2) => obeys(CalibrationPhase::Rest, 90.0),
            _ => obeys(p, 90.0),
        };
        let mut ui = Recorder::default();
        let source = person(ui.heard.clone(), act, NEVER);
        let got = run_calibration(source, &mut ui, &CalibrationOptions::default()).unwrap();
        assert_matches_truth(&got);
        assert_eq!(
            &ui.events[2..8],
            [
                "start left 1",
                "fail wrongway",
                "start left 2",
                "fail notilt",
                "start left 3",
                "pass left"
            ]
        );
    }

    #[test]
    fn a_phase_failing_every_attempt_ends_the_calibration_naming_it() {
        // never tilts
        let act = |_, _| obeys(CalibrationPhase::Rest, 90.0);
        let opts = CalibrationOptions {
            max_attempts: 3,
            ..CalibrationOptions::default()
        };
        let mut ui = Recorder::default();
        let source = person(ui.heard.clone(), act, NEVER);
        let err = run_calibration(source, &mut ui, &opts).unwrap_err();
        match &err {
            CalibrateError::PhaseFailed {
                phase: CalibrationPhase::Left,
                attempts: 3,
                last: CalibratorError::NoTilt { .. },
            } => {}
            other => panic!("expected PhaseFailed, got {other:?}"),
        }
        assert!(
            err.to_string().contains("phase left failed 3 times"),
            "{err}"
        );
        assert_eq!(ui.events.iter().filter(|e| *e == "fail notilt").count(), 2);
    }

    #[test]
    fn lost_samples_are_not_used_and_the_phase_starts_over_when_the_stream_is_back() {
        // half-way into the left tilt's hold (rest takes samples 0..=150), the stream is
        // lost for 1 s; the lost samples carry 0 V, which would spoil the mean
        let mut ui = Recorder::default();
        let source = person(ui.heard.clone(), |p, _| obeys(p, 90.0), 251..301);
        let got = run_calibration(source, &mut ui, &CalibrationOptions::default()).unwrap();
        assert_matches_truth(&got);
        assert_eq!(
            &ui.events[2..7],
            [
                "start left 1",
                "lost left",
                "back left",
                "start left 1",
                "pass left"
            ]
        );
        // rest, 100 samples of the left tilt before the loss, then four full phases
        assert_eq!(ui.progress, 151 + 100 + 4 * 151);
    }

    #[test]
    fn a_stream_lost_for_longer_than_the_limit_is_an_error() {
        let opts = CalibrationOptions {
            lost_timeout_s: 2.0,
            ..CalibrationOptions::default()
        };
        let mut ui = Recorder::default();
        let source = person(ui.heard.clone(), |p, _| obeys(p, 90.0), 50..3000);
        let err = run_calibration(source, &mut ui, &opts).unwrap_err();
        assert!(
            matches!(
                err,
                CalibrateError::StreamLost {
                    phase: CalibrationPhase::Rest,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("lost for 2.0"), "{err}");
        assert_eq!(ui.events, ["start rest 1", "lost rest"]);
    }

    #[test]
    fn bad_samples_are_skipped_and_source_errors_and_ends_stop_the_calibration() {
        let mut ui = Recorder::default();
        let mut samples: Vec<_> = person(ui.heard.clone(), |p, _| obeys(p, 90.0), NEVER)
            .take(10)
            .collect();
        samples.insert(
            3,
            Ok(HeadSample {
                stamp_ns: 5_000 * MS + 50 * MS,
                voltage_v: [f64::NAN, 2.5],
                angle_rad: [0.0; 2],
                lost: false,
            }),
        );
        let err = run_calibration(samples, &mut ui, &CalibrationOptions::default()).unwrap_err();
        assert!(
            ui.events.contains(&"rejected".to_owned()),
            "{:?}",
            ui.events
        );
        assert!(
            matches!(
                err,
                CalibrateError::SourceEnded {
                    phase: CalibrationPhase::Rest
                }
            ),
            "{err:?}"
        );
        let mut samples: Vec<_> = person(ui.heard.clone(), |p, _| obeys(p, 90.0), NEVER)
            .take(10)
            .collect();
        samples.push(Err(CalibrateError::Interrupted));
        let err = run_calibration(samples, &mut ui, &CalibrationOptions::default()).unwrap_err();
        assert!(matches!(err, CalibrateError::Interrupted), "{err:?}");
    }

    #[test]
    fn bad_settings_are_refused_before_any_sample() {
        let opts = CalibrationOptions {
            calibrator: CalibratorConfig {
                tilt_deg: 120.0,
                ..CalibratorConfig::default()
            },
            ..CalibrationOptions::default()
        };
        let err = run_calibration(Vec::new(), &mut Recorder::default(), &opts).unwrap_err();
        assert!(err.to_string().contains("tilt_deg = 120"), "{err}");
    }

    /// A terminal UI that also tells the scripted person what it announced.
    struct Listening<'a> {
        ui: &'a mut TerminalUi<Vec<u8>>,
        heard: Heard,
    }

    impl CalibrationUi for Listening<'_> {
        fn phase_started(&mut self, phase: CalibrationPhase, instruction: &str, attempt: u32) {
            self.heard.set((phase, attempt));
            self.ui.phase_started(phase, instruction, attempt);
        }
        fn progress(&mut self, p: &Progress) {
            self.ui.progress(p);
        }
        fn phase_passed(&mut self, r: &PhaseResult) {
            self.ui.phase_passed(r);
        }
        fn phase_failed(&mut self, e: &CalibratorError) {
            self.ui.phase_failed(e);
        }
        fn sample_rejected(&mut self, e: &CalibratorError) {
            self.ui.sample_rejected(e);
        }
        fn stream_lost(&mut self, phase: CalibrationPhase) {
            self.ui.stream_lost(phase);
        }
        fn stream_back(&mut self, phase: CalibrationPhase) {
            self.ui.stream_back(phase);
        }
    }

    #[test]
    fn the_terminal_shows_instructions_live_values_failures_and_the_summary() {
        let act = |p, attempt| match (p, attempt) {
            (CalibrationPhase::Rest, 1) => Act {
                noise_v: 0.2,
                ..obeys(p, 90.0)
            },
            _ => obeys(p, 90.0),
        };
        let mut term = TerminalUi::new(Vec::new(), false);
        let heard = new_heard();
        let mut ui = Listening {
            ui: &mut term,
            heard: heard.clone(),
        };
        let source = person(heard, act, 700..720);
        let cal = run_calibration(source, &mut ui, &CalibrationOptions::default()).unwrap();
        let text = String::from_utf8(term.into_inner()).unwrap();
        assert!(text.contains("step 1 of 5: rest\n  Sit upright"), "{text}");
        assert!(text.contains("step 1 of 5: rest (attempt 2)"), "{text}");
        assert!(text.contains("not accepted: rest:"), "{text}");
        assert!(text.contains("hold still and repeat the phase"), "{text}");
        assert!(
            text.contains("step 2 of 5: left\n  Tilt your head to the left by 90 degrees"),
            "{text}"
        );
        assert!(
            text.contains("roll 4.3"),
            "the live voltage of the left tilt: {text}"
        );
        assert!(text.contains("angle pitch +0 deg, roll +90 deg"), "{text}");
        assert!(text.contains("ok: left: sensitivity 1.7"), "{text}");
        assert!(text.contains("sensor stream lost during"), "{text}");
        assert!(text.contains("sensor stream back"), "{text}");
        let s = summary(&cal, Path::new("/x/cal.toml"));
        assert!(s.contains("/x/cal.toml"), "{s}");
        assert!(s.contains("roll:  rest 2.56"), "{s}");
        assert!(s.contains("left 1.7"), "{s}");
        assert!(s.contains("backward 1.3"), "{s}");
    }

    #[test]
    fn the_live_line_shows_progress_voltages_and_angles() {
        let line = live_line(&Progress {
            phase: CalibrationPhase::Forward,
            status: PhaseStatus::Collecting { samples: 12 },
            elapsed_s: 1.5,
            total_s: 3.0,
            sample: HeadSample {
                stamp_ns: 1,
                voltage_v: [4.123, 2.5],
                angle_rad: [std::f64::consts::FRAC_PI_4, 0.0],
                lost: false,
            },
        });
        assert!(
            line.starts_with("forward  [##########..........]  50%"),
            "{line}"
        );
        assert!(line.contains("pitch 4.123 V"), "{line}");
        assert!(line.contains("angle pitch +45 deg"), "{line}");
        assert!(line.contains("holding, 12 samples"), "{line}");
    }

    #[test]
    fn the_timeout_must_be_positive() {
        assert_eq!(timeout_from_secs(1.5).unwrap(), Duration::from_millis(1500));
        for bad in [0.0, -1.0, f64::NAN, 1e9] {
            let err = timeout_from_secs(bad).unwrap_err();
            assert!(matches!(err, CalibrateError::BadTimeout { .. }), "{err:?}");
            assert!(err.to_string().contains(&format!("{bad}")), "{err}");
        }
    }

    #[test]
    fn the_output_is_never_overwritten_without_force() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cal.toml");
        check_output(&path, false).unwrap();
        let cal = truth();
        write_output(&cal, &path, false).unwrap();
        assert_eq!(HeadCalibration::load(&path).unwrap(), cal);
        assert!(matches!(
            check_output(&path, false),
            Err(CalibrateError::OutputExists { .. })
        ));
        let err = write_output(&cal, &path, false).unwrap_err();
        assert!(err.to_string().contains("pass --force"), "{err}");
        let other = HeadCalibration {
            user: "second".into(),
            ..truth()
        };
        check_output(&path, true).unwrap();
        write_output(&other, &path, true).unwrap();
        assert_eq!(HeadCalibration::load(&path).unwrap().user, "second");
        // nothing else was left in the folder (the probe is gone)
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_unwritable_output_is_reported_before_the_calibration() {
        let err = check_output(Path::new("/nonexistent-dir/cal.toml"), false).unwrap_err();
        assert!(
            matches!(err, CalibrateError::OutputUnwritable { .. }),
            "{err:?}"
        );
        assert!(
            err.to_string().contains("/nonexistent-dir/cal.toml"),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let err = check_output(dir.path(), true).unwrap_err();
        assert!(
            matches!(err, CalibrateError::OutputUnwritable { .. }),
            "{err:?}"
        );
    }

    #[test]
    fn no_run_file_and_a_dead_launcher_are_no_running_system() {
        let dir = tempfile::tempdir().unwrap();
        let err = find_running_prefix(None, dir.path()).unwrap_err();
        assert!(err.to_string().contains("no running launcher"), "{err}");
        // a run file naming a pid that cannot exist
        let run = RunFile {
            prefix: "fs_gone_".into(),
            pid: i32::MAX as u32,
            config: PathBuf::from("x.toml"),
            children: Vec::new(),
        };
        std::fs::write(
            current_run_file(dir.path()),
            serde_json::to_string(&run).unwrap(),
        )
        .unwrap();
        let err = find_running_prefix(None, dir.path()).unwrap_err();
        assert!(
            matches!(&err, CalibrateError::LauncherGone { pid, .. } if *pid == i32::MAX as u32),
            "{err:?}"
        );
        // this process is alive
        let run = RunFile {
            pid: std::process::id(),
            ..run
        };
        std::fs::write(
            current_run_file(dir.path()),
            serde_json::to_string(&run).unwrap(),
        )
        .unwrap();
        assert_eq!(find_running_prefix(None, dir.path()).unwrap(), "fs_gone_");
        assert_eq!(
            find_running_prefix(Some("given_"), dir.path()).unwrap(),
            "given_"
        );
    }

    /// Fails the test if the prefix left anything in the shm tmpfs or the iceoryx2 root.
    fn assert_nothing_left(prefix: &str) {
        let files = service_runtime::cleanup::leftover_files(
            prefix,
            &service_runtime::cleanup::search_roots(),
        );
        let unexpected = service_runtime::cleanup::unexpected_leftovers(&files);
        // the global management segment is kept by iceoryx2 on purpose; remove it too
        service_runtime::cleanup::remove_files(&files);
        assert!(unexpected.is_empty(), "left behind: {unexpected:?}");
    }

    fn publisher_node(prefix: &str) -> Node<ipc::Service> {
        NodeBuilder::new()
            .config(&iox2_config(prefix).unwrap())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap()
    }

    #[test]
    fn a_run_without_the_head_topic_is_reported_and_nothing_is_created() {
        let prefix = format!("{}cal_notopic_", service_runtime::cleanup::fresh_prefix());
        let stop = Arc::new(AtomicBool::new(false));
        let err = HeadSubscription::open(&prefix, Duration::from_millis(100), stop).unwrap_err();
        assert!(matches!(err, CalibrateError::NoHeadTopic { .. }), "{err:?}");
        assert!(err.to_string().contains("freespace/input/head"), "{err}");
        assert_nothing_left(&prefix);
    }

    #[test]
    fn the_subscription_yields_the_published_samples_then_times_out() {
        let prefix = format!("{}cal_sub_", service_runtime::cleanup::fresh_prefix());
        {
            let node = publisher_node(&prefix);
            let topic = service_runtime::open_topic::<HeadCommand>(&node, &INPUT_HEAD).unwrap();
            let publisher = topic.publisher_builder().create().unwrap();
            let stop = Arc::new(AtomicBool::new(false));
            // nothing published yet: no head publisher within the timeout
            let mut idle =
                HeadSubscription::open(&prefix, Duration::from_millis(200), Arc::clone(&stop))
                    .unwrap();
            let err = idle.next().unwrap().unwrap_err();
            assert!(
                matches!(err, CalibrateError::NoHeadPublisher { .. }),
                "{err:?}"
            );
            assert!(idle.next().is_none());

            let mut sub =
                HeadSubscription::open(&prefix, Duration::from_millis(200), Arc::clone(&stop))
                    .unwrap();
            let msg = |seq: u64, quality: HeadQuality| HeadCommand {
                header: ipc_types::Header::new(seq, 1_000 + seq, 0),
                raw_voltage_v: [2.5, 4.25],
                angle_rad: [0.0, 1.5],
                quality: quality as u32,
                ..HeadCommand::default()
            };
            publisher.send_copy(msg(1, HeadQuality::Good)).unwrap();
            // an invalid message (stamp 0) is skipped
            let mut bad = msg(2, HeadQuality::Good);
            bad.header.stamp_ns = 0;
            publisher.send_copy(bad).unwrap();
            publisher.send_copy(msg(3, HeadQuality::Lost)).unwrap();
            let a = sub.next().unwrap().unwrap();
            assert_eq!(a.stamp_ns, 1_001);
            assert_eq!(a.voltage_v, [2.5, 4.25]);
            assert!(!a.lost);
            let b = sub.next().unwrap().unwrap();
            assert_eq!(b.stamp_ns, 1_003);
            assert!(b.lost);
            // the publisher goes quiet: the stream stopped
            let err = sub.next().unwrap().unwrap_err();
            assert!(
                matches!(err, CalibrateError::HeadStreamStopped { .. }),
                "{err:?}"
            );
            // Ctrl-C ends it at once
            let mut sub =
                HeadSubscription::open(&prefix, Duration::from_secs(60), Arc::clone(&stop))
                    .unwrap();
            stop.store(true, Ordering::SeqCst);
            assert!(matches!(sub.next(), Some(Err(CalibrateError::Interrupted))));
        }
        assert_nothing_left(&prefix);
    }
}
