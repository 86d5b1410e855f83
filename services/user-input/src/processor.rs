//! From voltage readings to what `input/head` carries: angles, window, commands, quality.
//!
//! [`HeadProcessor`] knows nothing of IPC or clocks: it takes readings with their stamps and
//! is asked for its output at a stamp. Quality:
//! - **Lost** when no valid reading arrived within `staleness_ms` (or none ever did). Lost
//!   commands nothing (window neutral, commands 0), and when readings come back the filter
//!   starts again from the upright head, so a command ramps in instead of jumping.
//! - **Degraded** when a reading was rejected (garbage, bad checksum, out of range, a gap in
//!   the sequence) within the last `degraded_hold_ms`.
//! - **Good** otherwise.

use ipc_types::{HeadQuality, HeadWindow};

use crate::calibration::HeadCalibration;
use crate::command::WindowConfig;
use crate::filter::LowPass;
use crate::sensor::{Axis, SensorModel};

const NS_PER_MS: u64 = 1_000_000;

/// How quickly the stream is declared lost or degraded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QualityConfig {
    /// no valid reading for longer than this: the stream is lost, ms
    pub staleness_ms: u64,
    /// a rejected reading keeps the stream degraded for this long, ms
    pub degraded_hold_ms: u64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            staleness_ms: 100,
            degraded_hold_ms: 500,
        }
    }
}

/// A reading was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadingError {
    /// A voltage is NaN or infinite.
    #[error("{axis} voltage is not finite: {voltage_v}")]
    NotFinite {
        /// the axis
        axis: Axis,
        /// the value
        voltage_v: f64,
    },
    /// A voltage lies outside the valid range of the calibration (a sensor fault).
    #[error("{axis} voltage {voltage_v} V is outside the valid {min_v}..={max_v} V")]
    OutOfRange {
        /// the axis
        axis: Axis,
        /// the value
        voltage_v: f64,
        /// lowest valid reading
        min_v: f64,
        /// highest valid reading
        max_v: f64,
    },
    /// The stamp is older than the previous reading's.
    #[error("reading stamped {stamp_ns} ns, before the previous one at {previous_ns} ns")]
    StampBackwards {
        /// this reading's stamp
        stamp_ns: u64,
        /// the previous reading's stamp
        previous_ns: u64,
    },
}

/// What the processor says at one moment: the content of one `input/head` message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadOutput {
    /// the last raw voltages, `[pitch, roll]`, V (0 before the first reading)
    pub raw_voltage_v: [f64; 2],
    /// filtered angles, `[pitch (forward +), roll (left +)]`, rad (0 when lost)
    pub angle_rad: [f64; 2],
    /// window of the dominant axis (neutral when lost)
    pub window: HeadWindow,
    /// stream quality
    pub quality: HeadQuality,
    /// forward command in [-1, 1] (0 when lost)
    pub forward_cmd: f64,
    /// turn command in [-1, 1], left positive (0 when lost)
    pub turn_cmd: f64,
}

/// Sensor model, filter, windows and quality for one head sensor.
#[derive(Debug, Clone)]
pub struct HeadProcessor {
    model: SensorModel,
    windows: WindowConfig,
    valid_v: (f64, f64),
    quality: QualityConfig,
    filters: [LowPass; 2],
    last_valid_ns: Option<u64>,
    last_rejected_ns: Option<u64>,
    last_raw_v: [f64; 2],
}

impl HeadProcessor {
    /// A processor for a (validated) calibration.
    pub fn new(cal: &HeadCalibration, quality: QualityConfig) -> Self {
        let tau = cal.filter_time_constant_s;
        Self {
            model: cal.sensor_model(),
            windows: cal.windows,
            valid_v: (cal.min_valid_v, cal.max_valid_v),
            quality,
            filters: [LowPass::new(tau, 0.0), LowPass::new(tau, 0.0)],
            last_valid_ns: None,
            last_rejected_ns: None,
            last_raw_v: [0.0; 2],
        }
    }

    fn check(&self, stamp_ns: u64, voltage_v: [f64; 2]) -> Result<(), ReadingError> {
        for axis in Axis::BOTH {
            let v = voltage_v[axis.index()];
            if !v.is_finite() {
                return Err(ReadingError::NotFinite { axis, voltage_v: v });
            }
            let (min_v, max_v) = self.valid_v;
            if !(min_v..=max_v).contains(&v) {
                return Err(ReadingError::OutOfRange {
                    axis,
                    voltage_v: v,
                    min_v,
                    max_v,
                });
            }
        }
        if let Some(previous_ns) = self.last_valid_ns {
            if stamp_ns < previous_ns {
                return Err(ReadingError::StampBackwards {
                    stamp_ns,
                    previous_ns,
                });
            }
        }
        Ok(())
    }

    /// Feeds one reading of `[pitch, roll]` voltages taken at `stamp_ns`. A bad reading is
    /// not used, marks the stream degraded, and is returned as the error.
    pub fn push(&mut self, stamp_ns: u64, voltage_v: [f64; 2]) -> Result<(), ReadingError> {
        if let Err(e) = self.check(stamp_ns, voltage_v) {
            self.mark_rejected(stamp_ns);
            return Err(e);
        }
        self.last_raw_v = voltage_v;
        let angles = self.model.angles_rad(voltage_v);
        match self.last_valid_ns {
            Some(previous_ns) if stamp_ns - previous_ns <= self.staleness_ns() => {
                let dt_s = (stamp_ns - previous_ns) as f64 * 1e-9;
                for (f, a) in self.filters.iter_mut().zip(angles) {
                    f.update(a, dt_s);
                }
            }
            // First reading, or the first after a loss: start from the upright head.
            _ => {
                for f in &mut self.filters {
                    f.reset(0.0);
                }
            }
        }
        self.last_valid_ns = Some(stamp_ns);
        Ok(())
    }

    /// Records a reading the source had to throw away (a garbage line, a bad checksum, a
    /// gap in the sequence) at `stamp_ns`: the stream is degraded for a while.
    pub fn mark_rejected(&mut self, stamp_ns: u64) {
        self.last_rejected_ns = Some(self.last_rejected_ns.map_or(stamp_ns, |t| t.max(stamp_ns)));
    }

    fn staleness_ns(&self) -> u64 {
        self.quality.staleness_ms.saturating_mul(NS_PER_MS)
    }

    /// The quality of the stream at `now_ns`.
    pub fn quality(&self, now_ns: u64) -> HeadQuality {
        let fresh = self
            .last_valid_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.staleness_ns());
        let recently_rejected = self.last_rejected_ns.is_some_and(|t| {
            now_ns.saturating_sub(t) <= self.quality.degraded_hold_ms.saturating_mul(NS_PER_MS)
        });
        if !fresh {
            HeadQuality::Lost
        } else if recently_rejected {
            HeadQuality::Degraded
        } else {
            HeadQuality::Good
        }
    }

    /// The output at `now_ns`.
    pub fn output(&self, now_ns: u64) -> HeadOutput {
        let quality = self.quality(now_ns);
        if quality == HeadQuality::Lost {
            return HeadOutput {
                raw_voltage_v: self.last_raw_v,
                angle_rad: [0.0; 2],
                window: HeadWindow::Neutral,
                quality,
                forward_cmd: 0.0,
                turn_cmd: 0.0,
            };
        }
        let angle_rad = [self.filters[0].value(), self.filters[1].value()];
        let d = self.windows.decide(angle_rad);
        HeadOutput {
            raw_voltage_v: self.last_raw_v,
            angle_rad,
            window: d.window,
            quality,
            forward_cmd: d.forward_cmd,
            turn_cmd: d.turn_cmd,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn processor() -> (HeadProcessor, SensorModel) {
        let cal = HeadCalibration::default();
        (
            HeadProcessor::new(&cal, QualityConfig::default()),
            cal.sensor_model(),
        )
    }

    /// Feeds a held posture at 50 Hz for `ms` from `*t`.
    fn hold(p: &mut HeadProcessor, m: &SensorModel, deg: [f64; 2], ms: u64, t: &mut u64) {
        let v = m.voltages_v([deg[0].to_radians(), deg[1].to_radians()]);
        for _ in 0..ms / 20 {
            *t += 20 * MS;
            p.push(*t, v).unwrap();
        }
    }

    #[test]
    fn lost_before_the_first_reading_and_after_the_staleness_limit() {
        let (mut p, m) = processor();
        assert_eq!(p.output(1_000 * MS).quality, HeadQuality::Lost);
        let mut t = 1_000 * MS;
        hold(&mut p, &m, [0.0, 25.0], 2_000, &mut t);
        let o = p.output(t);
        assert_eq!(
            (o.quality, o.window),
            (HeadQuality::Good, HeadWindow::Command)
        );
        assert!((o.turn_cmd - 0.5).abs() < 1e-3, "{o:?}");
        assert_eq!(p.output(t + 100 * MS).quality, HeadQuality::Good);
        let o = p.output(t + 101 * MS);
        assert_eq!(o.quality, HeadQuality::Lost);
        assert_eq!(
            (o.window, o.forward_cmd, o.turn_cmd),
            (HeadWindow::Neutral, 0.0, 0.0)
        );
        assert_eq!(o.angle_rad, [0.0, 0.0]);
    }

    #[test]
    fn after_a_loss_the_command_ramps_in_again() {
        let (mut p, m) = processor();
        let mut t = 0;
        hold(&mut p, &m, [30.0, 0.0], 2_000, &mut t);
        assert!(p.output(t).forward_cmd > 0.6);
        t += 500 * MS;
        hold(&mut p, &m, [30.0, 0.0], 20, &mut t);
        let o = p.output(t);
        assert_eq!(o.quality, HeadQuality::Good);
        assert_eq!(
            (o.window, o.forward_cmd),
            (HeadWindow::Neutral, 0.0),
            "{o:?}"
        );
        hold(&mut p, &m, [30.0, 0.0], 1_000, &mut t);
        assert!((p.output(t).forward_cmd - 2.0 / 3.0).abs() < 0.01);
    }

    #[test]
    fn the_filter_smooths_a_step() {
        let (mut p, m) = processor();
        let mut t = 0;
        hold(&mut p, &m, [0.0, 0.0], 200, &mut t);
        hold(&mut p, &m, [0.0, -40.0], 200, &mut t);
        // one time constant after the step: 63 % of the way
        let a = p.output(t).angle_rad[1].to_degrees();
        assert!((a + 40.0 * (1.0 - (-1.0f64).exp())).abs() < 1e-6, "{a}");
        assert_eq!(p.output(t).window, HeadWindow::Command);
    }

    #[test]
    fn bad_readings_are_rejected_and_degrade_the_stream() {
        let (mut p, m) = processor();
        let mut t = 0;
        hold(&mut p, &m, [0.0, 20.0], 1_000, &mut t);
        let before = p.output(t);
        assert!(matches!(
            p.push(t + MS, [f64::NAN, 2.5]),
            Err(ReadingError::NotFinite {
                axis: Axis::Pitch,
                ..
            })
        ));
        assert!(matches!(
            p.push(t + MS, [2.5, 5.0]),
            Err(ReadingError::OutOfRange {
                axis: Axis::Roll,
                ..
            })
        ));
        let err = p.push(t - 5 * MS, [2.5, 2.5]).unwrap_err();
        assert!(matches!(err, ReadingError::StampBackwards { .. }));
        assert!(err.to_string().contains("before the previous"), "{err}");
        let o = p.output(t + MS);
        assert_eq!(o.quality, HeadQuality::Degraded);
        // the bad readings changed nothing else
        assert_eq!(o.angle_rad, before.angle_rad);
        assert_eq!(o.raw_voltage_v, before.raw_voltage_v);
        // degraded for the hold time, then good again while readings keep coming
        hold(&mut p, &m, [0.0, 20.0], 520, &mut t);
        assert_eq!(p.output(t).quality, HeadQuality::Good);
        p.mark_rejected(t);
        assert_eq!(p.output(t).quality, HeadQuality::Degraded);
    }

    #[test]
    fn a_dropped_head_commands_nothing() {
        let (mut p, m) = processor();
        let mut t = 0;
        hold(&mut p, &m, [70.0, 5.0], 2_000, &mut t);
        let o = p.output(t);
        assert_eq!(o.quality, HeadQuality::Good);
        assert_eq!(
            (o.window, o.forward_cmd, o.turn_cmd),
            (HeadWindow::Rejected, 0.0, 0.0)
        );
    }
}
