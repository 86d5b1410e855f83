//! The dynamic freespace of `algorithms.md` section 6 (thesis 5.2.2.1): W_d, the width of
//! the freespace on the chair's path, estimated with the histogram recursion of section 5
//! but a transition that lets it change: a random walk with sigma = `edge_speed_mps` * dt
//! (0.5 m/s of edge motion). The measurement is [`crate::path::PathScan::width_m`] (only
//! obstacles nearer than h_obs count). Decision: drive through when P(W_d >= d_s) exceeds
//! tau_pass, with the same hysteresis as the static decision (keep while above the keep
//! threshold); otherwise the estimator slows down and stops at k_s until the belief recovers.

use serde::Serialize;

use crate::config::EstimationConfig;
use crate::histogram::{FilterError, HistogramFilter};

/// The dynamic freespace filter.
#[derive(Debug, Clone)]
pub struct DynamicFreespace {
    filter: HistogramFilter,
    passing: bool,
}

/// What the dynamic freespace filter knows.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DynamicEstimate {
    /// posterior mean of W_d, metres
    pub width_mean_m: f32,
    /// P(W_d >= d_s)
    pub p_pass: f32,
    /// the decision (with hysteresis)
    pub passing: bool,
}

impl DynamicFreespace {
    /// A filter over the dynamic grid with a uniform prior.
    pub fn new(cfg: &EstimationConfig) -> Result<Self, FilterError> {
        Ok(Self {
            filter: HistogramFilter::new(
                cfg.dynamic_width_min_m,
                cfg.dynamic_width_max_m,
                cfg.dynamic_width_step_m,
            )?,
            passing: false,
        })
    }

    /// Back to the uniform prior, not passing.
    pub fn reset(&mut self) {
        self.filter.reset_uniform();
        self.passing = false;
    }

    /// One frame: predict over `dt_s`, then update with the measured width and sigma.
    /// Non-finite inputs return an error and leave the belief unchanged.
    pub fn step(
        &mut self,
        dt_s: f64,
        width_m: f64,
        sigma_m: f64,
        cfg: &EstimationConfig,
    ) -> Result<DynamicEstimate, FilterError> {
        for (what, v) in [
            ("dynamic dt_s", dt_s),
            ("dynamic width_m", width_m),
            ("dynamic sigma_m", sigma_m),
        ] {
            if !v.is_finite() {
                return Err(FilterError::NotFinite { what, value: v });
            }
        }
        if dt_s < 0.0 {
            return Err(FilterError::NonPositive {
                what: "dynamic dt_s",
                value: dt_s,
            });
        }
        self.filter
            .predict_random_walk(f64::from(cfg.edge_speed_mps) * dt_s)?;
        self.filter.mix_uniform(f64::from(cfg.dynamic_jump_prob))?;
        self.filter.update_gaussian(
            width_m,
            sigma_m.max(f64::from(cfg.dynamic_sigma_floor_m)),
            f64::from(cfg.outlier_weight),
        )?;
        let p = self.p_pass(cfg);
        self.passing = if self.passing {
            p > cfg.keep_threshold
        } else {
            p > cfg.pass_threshold
        };
        Ok(self.estimate(cfg))
    }

    /// P(W_d >= d_s).
    pub fn p_pass(&self, cfg: &EstimationConfig) -> f32 {
        self.filter.prob_at_least(f64::from(cfg.safe_diameter_m)) as f32
    }

    /// The current estimate.
    pub fn estimate(&self, cfg: &EstimationConfig) -> DynamicEstimate {
        DynamicEstimate {
            width_mean_m: self.filter.mean_m() as f32,
            p_pass: self.p_pass(cfg),
            passing: self.passing,
        }
    }

    /// The posterior P_pr(W_d).
    pub fn posterior(&self) -> &[f64] {
        self.filter.belief()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Frames until the decision flips to "blocked" after W_d falls from 1.53 m to 0.60 m,
    /// and until it flips back after it rises again.
    fn crossing(cfg: &EstimationConfig) -> (Option<usize>, Option<usize>) {
        // thesis table 5.1: w_d 1.53 m -> 0.60 m while a person crosses -> 1.53 m
        let mut d = DynamicFreespace::new(cfg).unwrap();
        let dt = 1.0 / 15.0;
        for _ in 0..15 {
            d.step(dt, 1.53, 0.05, cfg).unwrap();
        }
        assert!(d.estimate(cfg).passing);
        let mut block = None;
        for k in 0..30 {
            let e = d.step(dt, 0.60, 0.05, cfg).unwrap();
            if !e.passing && block.is_none() {
                block = Some(k + 1);
            }
        }
        assert!((d.estimate(cfg).width_mean_m - 0.60).abs() < 0.05);
        let mut recover = None;
        for k in 0..30 {
            let e = d.step(dt, 1.53, 0.05, cfg).unwrap();
            if e.passing && recover.is_none() {
                recover = Some(k + 1);
            }
        }
        (block, recover)
    }

    #[test]
    fn the_belief_follows_a_crossing_at_the_edge_speed() {
        // the pure random walk moves the belief at about 0.5 m/s: a 0.93 m drop takes
        // over half a second to believe (the swept-corridor stop does not wait for it)
        let (block, recover) = crossing(&EstimationConfig::default());
        assert!(block.is_some_and(|k| (5..=20).contains(&k)), "{block:?}");
        assert!(recover.is_some_and(|k| k <= 20), "{recover:?}");
        // with a jump term the belief follows within a few frames
        let jumpy = EstimationConfig {
            dynamic_jump_prob: 0.01,
            ..EstimationConfig::default()
        };
        let (block, recover) = crossing(&jumpy);
        assert!(block.is_some_and(|k| k <= 4), "{block:?}");
        assert!(recover.is_some_and(|k| k <= 4), "{recover:?}");
    }

    #[test]
    fn a_single_bad_scan_does_not_block_the_path() {
        let cfg = EstimationConfig {
            dynamic_jump_prob: 0.01,
            ..EstimationConfig::default()
        };
        let mut d = DynamicFreespace::new(&cfg).unwrap();
        let dt = 1.0 / 15.0;
        for _ in 0..15 {
            d.step(dt, 1.53, 0.05, &cfg).unwrap();
        }
        assert!(d.estimate(&cfg).passing);
        d.step(dt, 0.60, 0.05, &cfg).unwrap();
        assert!(d.estimate(&cfg).passing);
        d.step(dt, 1.53, 0.05, &cfg).unwrap();
        assert!(d.estimate(&cfg).passing);
    }

    #[test]
    fn non_finite_inputs_are_errors() {
        let cfg = EstimationConfig::default();
        let mut d = DynamicFreespace::new(&cfg).unwrap();
        d.step(0.1, 1.2, 0.05, &cfg).unwrap();
        let before = d.posterior().to_vec();
        assert!(d.step(f64::NAN, 1.0, 0.05, &cfg).is_err());
        assert!(d.step(0.1, f64::INFINITY, 0.05, &cfg).is_err());
        assert!(d.step(0.1, 1.0, f64::NAN, &cfg).is_err());
        assert!(d.step(-0.1, 1.0, 0.05, &cfg).is_err());
        assert_eq!(d.posterior(), &before[..]);
    }

    proptest! {
        #[test]
        fn posterior_sums_to_one(
            steps in proptest::collection::vec((0.0f64..2.0, -10.0f64..10.0, 0.0f64..3.0), 1..50)
        ) {
            let cfg = EstimationConfig::default();
            let mut d = DynamicFreespace::new(&cfg).unwrap();
            for (dt, w, s) in steps {
                let e = d.step(dt, w, s, &cfg).unwrap();
                let total: f64 = d.posterior().iter().sum();
                prop_assert!((total - 1.0).abs() < 1e-9);
                prop_assert!((0.0..=1.0).contains(&e.p_pass));
            }
        }
    }
}
