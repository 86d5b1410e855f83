//! First-order low-pass filter of the head angles, driven by the time between samples.
//!
//! `y += (1 - exp(-dt / tau)) * (x - y)`: the exact discretisation of `tau * dy/dt = x - y`
//! for an input held between samples, so the response does not depend on the sample rate.
//! `tau = 0` passes the input through.

/// One first-order low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    time_constant_s: f64,
    value: f64,
}

impl LowPass {
    /// A filter with time constant `time_constant_s` (negative or NaN counts as 0), at
    /// `initial`.
    pub fn new(time_constant_s: f64, initial: f64) -> Self {
        Self {
            time_constant_s: if time_constant_s > 0.0 {
                time_constant_s
            } else {
                0.0
            },
            value: initial,
        }
    }

    /// The time constant, s.
    pub fn time_constant_s(&self) -> f64 {
        self.time_constant_s
    }

    /// The filtered value.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Sets the filtered value (start-up, or after a loss of the input).
    pub fn reset(&mut self, value: f64) {
        self.value = value;
    }

    /// Feeds `input`, held for `dt_s` seconds; returns the new value. A negative or NaN
    /// `dt_s` counts as 0 (no change); a non-finite input leaves the value unchanged.
    pub fn update(&mut self, input: f64, dt_s: f64) -> f64 {
        if !input.is_finite() {
            return self.value;
        }
        let dt_s = if dt_s > 0.0 { dt_s } else { 0.0 };
        let alpha = if self.time_constant_s == 0.0 {
            1.0
        } else {
            1.0 - (-dt_s / self.time_constant_s).exp()
        };
        self.value += alpha * (input - self.value);
        self.value
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn step_response_reaches_63_percent_after_one_time_constant() {
        let mut f = LowPass::new(0.2, 0.0);
        let mut t = 0.0;
        while t < 0.2 - 1e-9 {
            f.update(1.0, 0.01);
            t += 0.01;
        }
        let expected = 1.0 - (-1.0f64).exp();
        assert!((f.value() - expected).abs() < 1e-9, "{}", f.value());
        // five time constants: within 1 %
        for _ in 0..80 {
            f.update(1.0, 0.01);
        }
        assert!((1.0 - f.value()) < 0.01 && f.value() < 1.0);
    }

    #[test]
    fn the_response_does_not_depend_on_the_sample_rate() {
        let mut fast = LowPass::new(0.2, 0.0);
        let mut slow = LowPass::new(0.2, 0.0);
        for _ in 0..100 {
            fast.update(1.0, 0.002);
        }
        for _ in 0..4 {
            slow.update(1.0, 0.05);
        }
        assert!((fast.value() - slow.value()).abs() < 1e-9);
    }

    #[test]
    fn zero_time_constant_passes_through_and_bad_inputs_change_nothing() {
        let mut f = LowPass::new(0.0, 0.0);
        assert_eq!(f.update(0.7, 0.02), 0.7);
        let mut f = LowPass::new(0.2, 0.3);
        assert_eq!(f.update(f64::NAN, 0.02), 0.3);
        assert_eq!(f.update(1.0, 0.0), 0.3);
        assert_eq!(f.update(1.0, -1.0), 0.3);
        assert_eq!(f.update(1.0, f64::NAN), 0.3);
        f.reset(0.0);
        assert_eq!(f.value(), 0.0);
        assert_eq!(LowPass::new(f64::NAN, 0.0).time_constant_s(), 0.0);
    }

    proptest! {
        #[test]
        fn output_stays_between_the_old_value_and_the_input(
            start in -2.0f64..2.0, input in -2.0f64..2.0, dt in 0.0f64..10.0, tau in 0.0f64..2.0
        ) {
            let mut f = LowPass::new(tau, start);
            let y = f.update(input, dt);
            prop_assert!(y >= start.min(input) - 1e-12 && y <= start.max(input) + 1e-12);
        }
    }
}
