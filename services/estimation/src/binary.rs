//! Thesis-parity decision (`algorithms.md` section 5, thesis 4.2.2): a binary Bayes filter
//! over {passable, not passable} with a fixed sensor table, and the average of its posteriors
//! over the approach, `P_av(x(t))`, compared to a threshold.
//!
//! Each frame the measurement is the single-frame verdict "this frame's freespace is
//! passable" (`w >= d_s` and `h_l >= h`). The state is static (a freespace does not change
//! what it is), so the update is
//!
//! ```text
//! P_pr(pass)_t = eta * p(z_t | pass) * P_pr(pass)_{t-1}
//! ```
//!
//! kept in log-odds (clamped to +-30) so it never saturates to exactly 0 or 1.

/// The fixed sensor table of the binary filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinarySensorTable {
    /// p(frame says passable | passable)
    pub p_pass_given_passable: f64,
    /// p(frame says passable | not passable)
    pub p_pass_given_blocked: f64,
}

/// The binary filter with its running average of posteriors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BinaryPassFilter {
    log_odds: f64,
    sum_posteriors: f64,
    frames: u32,
}

const MAX_LOG_ODDS: f64 = 30.0;

impl BinaryPassFilter {
    /// Prior 0.5, no frames averaged yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Updates with one frame's verdict and adds the posterior to the average.
    pub fn update(&mut self, frame_says_passable: bool, table: &BinarySensorTable) {
        let (a, b) = if frame_says_passable {
            (table.p_pass_given_passable, table.p_pass_given_blocked)
        } else {
            (
                1.0 - table.p_pass_given_passable,
                1.0 - table.p_pass_given_blocked,
            )
        };
        let step = (a.max(1.0e-12) / b.max(1.0e-12)).ln();
        if step.is_finite() {
            self.log_odds = (self.log_odds + step).clamp(-MAX_LOG_ODDS, MAX_LOG_ODDS);
        }
        self.sum_posteriors += self.posterior();
        self.frames = self.frames.saturating_add(1);
    }

    /// The current posterior P_pr(passable).
    pub fn posterior(&self) -> f64 {
        1.0 / (1.0 + (-self.log_odds).exp())
    }

    /// `P_av`: the mean of the posteriors of every frame so far (0.5 before the first).
    pub fn average(&self) -> f64 {
        if self.frames == 0 {
            0.5
        } else {
            self.sum_posteriors / f64::from(self.frames)
        }
    }

    /// Frames averaged so far.
    pub fn frames(&self) -> u32 {
        self.frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const TABLE: BinarySensorTable = BinarySensorTable {
        p_pass_given_passable: 0.8,
        p_pass_given_blocked: 0.2,
    };

    #[test]
    fn consistent_frames_drive_the_posterior_and_average() {
        let mut f = BinaryPassFilter::new();
        assert_eq!(f.average(), 0.5);
        f.update(true, &TABLE);
        assert!((f.posterior() - 0.8).abs() < 1e-12);
        for _ in 0..20 {
            f.update(true, &TABLE);
        }
        assert!(f.posterior() > 0.999);
        // the average lags: it still remembers the first frames
        assert!(f.average() < f.posterior());
        assert!(f.average() > 0.9);
        assert_eq!(f.frames(), 21);
    }

    #[test]
    fn opposite_verdicts_cancel() {
        let mut f = BinaryPassFilter::new();
        f.update(true, &TABLE);
        f.update(false, &TABLE);
        assert!((f.posterior() - 0.5).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn posterior_and_average_stay_probabilities(
            verdicts in proptest::collection::vec(any::<bool>(), 0..500),
            p1 in 0.0f64..=1.0,
            p2 in 0.0f64..=1.0,
        ) {
            let table = BinarySensorTable { p_pass_given_passable: p1, p_pass_given_blocked: p2 };
            let mut f = BinaryPassFilter::new();
            for v in verdicts {
                f.update(v, &table);
                prop_assert!((0.0..=1.0).contains(&f.posterior()));
                prop_assert!((0.0..=1.0).contains(&f.average()));
            }
        }
    }
}
