//! The user-intention targets of issue 5, measured through the real head chain.
//!
//! Every trial plays a head script through the product's own code, end to end except for
//! IPC: [`user_input::HeadSimulator`] turns scripted head angles into sensor voltages with
//! the user's calibration (the asin model, per-side sensitivities) plus Gaussian voltage
//! noise and tremor; [`user_input::HeadProcessor`] converts them back, low-pass filters
//! them and applies the command windows, exactly as `freespace-user-input` does at 50 Hz;
//! [`user_input::service::to_message`] makes the `input/head` message; and the real
//! [`estimation::Estimator`] steps at 15 Hz, at a random phase to the head samples, on an
//! open distance map with the chair standing still, and reports P(u_user).
//!
//! - **Deliberate tilts:** 3 s (plus a random 0-0.1 s) of upright head, then a tilt of
//!   `tilt_deg` forward, left or right (at random) that takes `tilt_ramp_s` to reach and is
//!   held. A trial counts when P(u_user) exceeds the estimator's `user_threshold` within
//!   `deadline_s` of the tilt's onset; a crossing before the onset is reported as early.
//! - **Neutral head:** `minutes` of upright head with the same noise and tremor; every
//!   crossing of P(u_user) above the threshold is a false switch to user mode.
//!
//! Noise is in volts, the unit of the sensor and of the calibration: `freespace calibrate`
//! accepts a posture only while the voltage's standard deviation stays under its
//! `max_std_v` (0.05 V by default), so 0.05 V is the noisiest sensor a calibrated user can
//! have; the simulator's default is 0.01 V.

use anyhow::Context as _;
use estimation::eval::{chair_at, open_map, TiltStats, TiltTally, TiltTrial};
use estimation::{EstimationConfig, Estimator};
use ipc_types::Header;
use serde::Serialize;
use user_input::sim::{HeadScript, HeadSegment, HeadSimulator};
use user_input::{HeadCalibration, HeadProcessor, QualityConfig};

/// The parameters of one head condition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntentionSim {
    /// seed of every trial (same seed, same figures)
    pub seed: u64,
    /// Gaussian noise on each sensor voltage, standard deviation, V
    pub noise_v: f64,
    /// tremor amplitude on both axes, degrees (0: none)
    pub tremor_deg: f64,
    /// tremor frequency, Hz
    pub tremor_hz: f64,
    /// deliberate tilt, degrees
    pub tilt_deg: f64,
    /// time the head takes to reach the tilt, s
    pub tilt_ramp_s: f64,
    /// a tilt counts when P(u_user) is above the threshold within this of its onset, s
    pub deadline_s: f64,
    /// head sensor sample rate, Hz (the user-input service's 50 Hz)
    pub sample_hz: f64,
    /// estimator frame rate, Hz (the camera's 15 Hz)
    pub frame_hz: f64,
}

impl Default for IntentionSim {
    fn default() -> Self {
        Self {
            seed: 1,
            noise_v: 0.01,
            tremor_deg: 0.0,
            tremor_hz: 5.0,
            tilt_deg: 20.0,
            tilt_ramp_s: 0.2,
            deadline_s: 0.5,
            sample_hz: 50.0,
            frame_hz: 15.0,
        }
    }
}

impl IntentionSim {
    /// A one-line description of the head condition, for tables.
    pub fn label(&self) -> String {
        let mut s = format!("noise {:.3} V", self.noise_v);
        if self.tremor_deg > 0.0 {
            s.push_str(&format!(
                ", tremor {} deg at {} Hz",
                self.tremor_deg, self.tremor_hz
            ));
        }
        s
    }

    /// Every problem with the parameters, each naming the value; empty when valid.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(self.noise_v.is_finite() && (0.0..=1.0).contains(&self.noise_v)) {
            p.push(format!("noise_v = {} must be in 0..=1 V", self.noise_v));
        }
        if !(self.tremor_deg.is_finite() && (0.0..=30.0).contains(&self.tremor_deg)) {
            p.push(format!(
                "tremor_deg = {} must be in 0..=30",
                self.tremor_deg
            ));
        }
        if !(self.tremor_hz.is_finite() && self.tremor_hz > 0.0 && self.tremor_hz <= 25.0) {
            p.push(format!("tremor_hz = {} must be in (0, 25]", self.tremor_hz));
        }
        if !(self.tilt_deg.is_finite() && self.tilt_deg > 0.0 && self.tilt_deg < 90.0) {
            p.push(format!("tilt_deg = {} must be in (0, 90)", self.tilt_deg));
        }
        if !(self.tilt_ramp_s.is_finite() && (0.0..=2.0).contains(&self.tilt_ramp_s)) {
            p.push(format!(
                "tilt_ramp_s = {} must be in 0..=2",
                self.tilt_ramp_s
            ));
        }
        if !(self.deadline_s.is_finite() && self.deadline_s > 0.0) {
            p.push(format!("deadline_s = {} must be > 0", self.deadline_s));
        }
        for (name, v) in [("sample_hz", self.sample_hz), ("frame_hz", self.frame_hz)] {
            if !(v.is_finite() && v > 0.0 && v <= 1000.0) {
                p.push(format!("{name} = {v} must be in (0, 1000]"));
            }
        }
        p
    }
}

/// What [`run_tilts`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TiltOutcome {
    /// the head condition
    pub sim: IntentionSim,
    /// the figures (the same scoring as `estimation-eval`'s modelled head)
    #[serde(flatten)]
    pub stats: TiltStats,
}

/// What [`run_neutral`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeutralOutcome {
    /// the head condition
    pub sim: IntentionSim,
    /// simulated minutes
    pub minutes: f64,
    /// crossings of P(u_user) above the threshold
    pub false_switches: u32,
    /// the same per 10 minutes
    pub false_switches_per_10_min: f64,
    /// estimator frames
    pub frames: u64,
    /// frames whose head message was in the command window
    pub command_window_frames: u64,
    /// largest P(u_user) seen
    pub max_p_user: f32,
}

/// Plays `script` through the sensor, the head processor and the estimator for
/// `duration_s`; `on_frame(t_s, p_user, in_command_window)` sees every estimator frame.
fn play(
    est: &mut Estimator,
    cal: &HeadCalibration,
    sim: &IntentionSim,
    script: HeadScript,
    frame_offset_s: f64,
    duration_s: f64,
    on_frame: &mut dyn FnMut(f64, f32, bool),
) -> anyhow::Result<()> {
    let mut sensor = HeadSimulator::new(script, cal.sensor_model());
    let mut head = HeadProcessor::new(cal, QualityConfig::default());
    let mut map = open_map();
    let to_ns = |t_s: f64| 1_000_000_000u64 + (t_s * 1.0e9).round() as u64;
    let sample_dt_s = 1.0 / sim.sample_hz;
    let frame_dt_s = 1.0 / sim.frame_hz;
    let samples = (duration_s / sample_dt_s).round() as u64;
    let mut next_frame_s = frame_offset_s;
    let mut seq = 0u64;
    for i in 0..samples {
        let t_s = i as f64 * sample_dt_s;
        if let Some(volts) = sensor.sample(t_s) {
            head.push(to_ns(t_s), volts)
                .with_context(|| format!("head reading at {t_s:.3} s: {volts:?} V"))?;
        }
        while next_frame_s <= t_s + 0.5 * sample_dt_s {
            // The map of this frame was taken 20 ms ago; the head message is the
            // user-input service's latest, published at its last sample.
            let now_ns = to_ns(next_frame_s) + 1_000_000;
            let src_ns = now_ns - 21_000_000;
            map.header = Header::new(seq, src_ns + 20_000_000, src_ns);
            let msg = user_input::service::to_message(&head.output(to_ns(t_s)), seq, to_ns(t_s));
            let chair = chair_at(0.0, 0.0, 0.0, now_ns - 1_000_000);
            let out = est
                .step(&map, &chair, Some(&msg), now_ns)
                .with_context(|| format!("estimator step at {next_frame_s:.3} s"))?;
            on_frame(
                next_frame_s,
                out.p_user,
                msg.window == ipc_types::HeadWindow::Command as u32,
            );
            seq += 1;
            next_frame_s += frame_dt_s;
        }
    }
    Ok(())
}

/// A SplitMix64 step: the per-trial seeds and draws (same seed, same figures).
fn mix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn uniform(state: &mut u64) -> f64 {
    (mix(state) >> 11) as f64 / (1u64 << 53) as f64
}

fn base_script(sim: &IntentionSim, seed: u64) -> HeadScript {
    HeadScript {
        noise_v: sim.noise_v,
        seed,
        tremor_amplitude_deg: sim.tremor_deg,
        tremor_frequency_hz: sim.tremor_hz,
        segments: Vec::new(),
        dropouts: Vec::new(),
    }
}

fn check(sim: &IntentionSim, cal: &HeadCalibration) -> anyhow::Result<()> {
    let mut problems = sim.problems();
    problems.extend(cal.problems());
    if problems.is_empty() {
        Ok(())
    } else {
        anyhow::bail!(
            "{} problem(s) with the simulation:\n  - {}",
            problems.len(),
            problems.join("\n  - ")
        )
    }
}

/// `trials` deliberate tilts (see the module docs).
pub fn run_tilts(
    sim: &IntentionSim,
    cal: &HeadCalibration,
    cfg: &EstimationConfig,
    trials: u32,
) -> anyhow::Result<TiltOutcome> {
    check(sim, cal)?;
    let mut est = Estimator::new(cfg.clone()).context("estimator config")?;
    let mut tally = TiltTally::new(sim.deadline_s);
    let mut rng = sim.seed ^ 0x7117_0000;
    for _ in 0..trials {
        est.reset();
        let offset_s = uniform(&mut rng) / sim.frame_hz;
        let onset_s = 3.0 + 0.1 * uniform(&mut rng);
        let (pitch_deg, roll_deg) = match (uniform(&mut rng) * 3.0) as u32 {
            0 => (sim.tilt_deg, 0.0),
            1 => (0.0, sim.tilt_deg),
            _ => (0.0, -sim.tilt_deg),
        };
        let mut script = base_script(sim, mix(&mut rng));
        script.segments.push(HeadSegment {
            start_s: onset_s,
            duration_s: 2.0 + 2.0 * sim.tilt_ramp_s,
            pitch_deg,
            roll_deg,
            ramp_s: sim.tilt_ramp_s,
        });
        let mut score = TiltTrial::new(onset_s, cfg.user_threshold);
        play(
            &mut est,
            cal,
            sim,
            script,
            offset_s,
            onset_s + 1.5,
            &mut |t_s, p_user, _| score.frame(t_s, p_user),
        )?;
        tally.add(&score);
    }
    Ok(TiltOutcome {
        sim: sim.clone(),
        stats: tally.stats(),
    })
}

/// `minutes` of neutral head (see the module docs).
pub fn run_neutral(
    sim: &IntentionSim,
    cal: &HeadCalibration,
    cfg: &EstimationConfig,
    minutes: f64,
) -> anyhow::Result<NeutralOutcome> {
    check(sim, cal)?;
    if !(minutes.is_finite() && minutes > 0.0) {
        anyhow::bail!("neutral minutes = {minutes} must be > 0");
    }
    let mut est = Estimator::new(cfg.clone()).context("estimator config")?;
    let threshold = cfg.user_threshold;
    let mut rng = sim.seed ^ 0x4e75_0000;
    let script = base_script(sim, mix(&mut rng));
    let (mut switches, mut frames, mut command_frames) = (0u32, 0u64, 0u64);
    let mut was_user = false;
    let mut max_p_user = 0.0f32;
    play(
        &mut est,
        cal,
        sim,
        script,
        uniform(&mut rng) / sim.frame_hz,
        minutes * 60.0,
        &mut |_, p_user, command| {
            frames += 1;
            command_frames += u64::from(command);
            max_p_user = max_p_user.max(p_user);
            let user = p_user > threshold;
            switches += u32::from(user && !was_user);
            was_user = user;
        },
    )?;
    Ok(NeutralOutcome {
        sim: sim.clone(),
        minutes,
        false_switches: switches,
        false_switches_per_10_min: f64::from(switches) * 10.0 / minutes,
        frames,
        command_window_frames: command_frames,
        max_p_user,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CI sample: at the noisiest sensor a calibration accepts (0.05 V), every one of
    /// 60 tilts hands over within 0.5 s, and five minutes of upright head never do.
    #[test]
    fn tilts_hand_over_in_time_and_a_neutral_head_never_does() {
        let sim = IntentionSim {
            noise_v: 0.05,
            ..IntentionSim::default()
        };
        let cal = HeadCalibration::default();
        let cfg = EstimationConfig::default();
        let tilts = run_tilts(&sim, &cal, &cfg, 60).unwrap();
        assert_eq!(tilts.stats.within_deadline, 60, "{tilts:#?}");
        assert_eq!(tilts.stats.early, 0, "{tilts:#?}");
        assert!(tilts.stats.median_latency_s > 0.05, "{tilts:#?}");
        let neutral = run_neutral(&sim, &cal, &cfg, 5.0).unwrap();
        assert!(neutral.frames >= 4490, "{neutral:#?}");
        assert_eq!(neutral.false_switches, 0, "{neutral:#?}");
    }

    /// A tilt below the command window is not an intention: nothing hands over.
    #[test]
    fn a_small_tilt_never_hands_over() {
        let sim = IntentionSim {
            tilt_deg: 6.0,
            ..IntentionSim::default()
        };
        let tilts = run_tilts(
            &sim,
            &HeadCalibration::default(),
            &EstimationConfig::default(),
            20,
        )
        .unwrap();
        assert_eq!(tilts.stats.within_deadline, 0, "{tilts:#?}");
        assert_eq!(tilts.stats.never, 20, "{tilts:#?}");
    }

    #[test]
    fn bad_parameters_are_named() {
        let sim = IntentionSim {
            noise_v: f64::NAN,
            tilt_deg: 120.0,
            ..IntentionSim::default()
        };
        let err = run_tilts(
            &sim,
            &HeadCalibration::default(),
            &EstimationConfig::default(),
            1,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("noise_v = NaN"), "{err}");
        assert!(err.contains("tilt_deg = 120"), "{err}");
    }
}
