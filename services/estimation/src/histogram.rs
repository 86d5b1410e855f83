//! The histogram Bayes filter of `algorithms.md` section 5 (thesis 4.2.1) over one scalar on
//! a regular grid:
//!
//! ```text
//! bel_bar(x_t) = sum_{x_{t-1}} p(x_t | u_t, x_{t-1}) bel(x_{t-1})     (prediction)
//! bel(x_t)     = eta * p(z_t | x_t) * bel_bar(x_t)                      (update)
//! ```
//!
//! - Prediction is a Gaussian random walk: each bin's mass spreads over its neighbours with
//!   weights integrated over each bin (so a sigma below one bin still spreads correctly),
//!   renormalised per source bin over the part of the kernel that lies inside the grid, so no
//!   mass leaves at the ends.
//! - A measurement z with standard deviation sigma_z has the likelihood
//!   `(1 - eps) N(z; x, sigma_z^2) + eps / span` (span = the grid's extent): the uniform
//!   outlier term keeps one bad frame from zeroing the belief. Each bin stands for a cell
//!   of one step around its value, and the Gaussian term is its mass over that cell divided
//!   by the step, so a sigma below the step is used as it is.
//! - A censored measurement "at least z_min" (an open gap: nothing seen overhead up to
//!   z_min) has the likelihood `(1 - eps) Phi((x - z_min) / sigma) + eps q`, where q is the
//!   probability that an outlier reads "open".
//!
//! Every input is checked: a NaN or infinite measurement or sigma returns a [`FilterError`]
//! and leaves the belief untouched. The belief is kept in f64; its buffers are allocated in
//! [`HistogramFilter::new`] and nothing is allocated afterwards.

/// Errors of the histogram filters. Every variant carries the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// The grid bounds or step cannot make a grid.
    #[error("grid {min_m}..{max_m} step {step_m} is not a usable grid (finite, min < max, step > 0, at most 100000 bins)")]
    Grid {
        /// lower bound
        min_m: f32,
        /// upper bound
        max_m: f32,
        /// bin step
        step_m: f32,
    },
    /// A measurement, sigma or threshold is NaN or infinite.
    #[error("{what} is not finite: {value}")]
    NotFinite {
        /// which input
        what: &'static str,
        /// the value
        value: f64,
    },
    /// A standard deviation is negative (or zero where a positive one is needed).
    #[error("{what} = {value} must be positive")]
    NonPositive {
        /// which input
        what: &'static str,
        /// the value
        value: f64,
    },
    /// A probability lies outside its allowed range.
    #[error("{what} = {value} must lie in [{min}, {max}]")]
    Probability {
        /// which input
        what: &'static str,
        /// the value
        value: f64,
        /// lower bound
        min: f64,
        /// upper bound
        max: f64,
    },
}

/// The standard normal CDF, `Phi(x)`, from a Chebyshev fit of erfc (Numerical Recipes
/// `erfcc`, fractional error below 1.2e-7 everywhere, so tails keep their relative accuracy).
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * core::f64::consts::FRAC_1_SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let ans = t * poly.exp();
    if x >= 0.0 {
        ans
    } else {
        2.0 - ans
    }
}

/// P(lo <= X < hi) for X ~ N(mean, sigma^2), each tail from the side that keeps its
/// relative precision.
fn gaussian_mass(mean: f64, sigma: f64, lo: f64, hi: f64) -> f64 {
    let m = if lo >= mean {
        normal_cdf((mean - lo) / sigma) - normal_cdf((mean - hi) / sigma)
    } else if hi <= mean {
        normal_cdf((hi - mean) / sigma) - normal_cdf((lo - mean) / sigma)
    } else {
        1.0 - normal_cdf((lo - mean) / sigma) - normal_cdf((mean - hi) / sigma)
    };
    m.max(0.0)
}

fn check_finite(what: &'static str, value: f64) -> Result<(), FilterError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(FilterError::NotFinite { what, value })
    }
}

fn check_probability(
    what: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<(), FilterError> {
    check_finite(what, value)?;
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(FilterError::Probability {
            what,
            value,
            min,
            max,
        })
    }
}

/// A histogram Bayes filter over one scalar (a width or a height, metres) on the grid
/// `min_m, min_m + step_m, ..., max_m`. Bin `i` stands for the value `min_m + i step_m`.
#[derive(Debug, Clone)]
pub struct HistogramFilter {
    min_m: f64,
    step_m: f64,
    belief: Vec<f64>,
    scratch: Vec<f64>,
    kernel: Vec<f64>,
}

impl HistogramFilter {
    /// A filter with a uniform prior over `min_m..=max_m` in steps of `step_m`.
    pub fn new(min_m: f32, max_m: f32, step_m: f32) -> Result<Self, FilterError> {
        let bad = FilterError::Grid {
            min_m,
            max_m,
            step_m,
        };
        if !(min_m.is_finite() && max_m.is_finite() && step_m.is_finite())
            || max_m <= min_m
            || step_m <= 0.0
        {
            return Err(bad);
        }
        let bins = (f64::from(max_m - min_m) / f64::from(step_m)).round() + 1.0;
        if !(2.0..=100_000.0).contains(&bins) {
            return Err(bad);
        }
        let len = bins as usize;
        let mut f = Self {
            min_m: f64::from(min_m),
            step_m: f64::from(step_m),
            belief: vec![0.0; len],
            scratch: vec![0.0; len],
            kernel: vec![0.0; 2 * len + 1],
        };
        f.reset_uniform();
        Ok(f)
    }

    /// Back to the uniform prior.
    pub fn reset_uniform(&mut self) {
        let p = 1.0 / self.belief.len() as f64;
        self.belief.iter_mut().for_each(|b| *b = p);
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        self.belief.len()
    }

    /// Always false: a filter has at least two bins.
    pub fn is_empty(&self) -> bool {
        self.belief.is_empty()
    }

    /// The value bin `i` stands for, metres.
    pub fn value_m(&self, i: usize) -> f64 {
        self.min_m + i as f64 * self.step_m
    }

    /// The lowest grid value, metres.
    pub fn min_m(&self) -> f64 {
        self.min_m
    }

    /// The highest grid value, metres.
    pub fn max_m(&self) -> f64 {
        self.value_m(self.len() - 1)
    }

    /// The grid step, metres.
    pub fn step_m(&self) -> f64 {
        self.step_m
    }

    /// The posterior P_pr(x_t), one probability per bin (sums to 1).
    pub fn belief(&self) -> &[f64] {
        &self.belief
    }

    /// Prediction with a Gaussian random walk of standard deviation `sigma_m` (0: no change).
    pub fn predict_random_walk(&mut self, sigma_m: f64) -> Result<(), FilterError> {
        check_finite("random walk sigma_m", sigma_m)?;
        if sigma_m < 0.0 {
            return Err(FilterError::NonPositive {
                what: "random walk sigma_m",
                value: sigma_m,
            });
        }
        let n = self.len();
        let s = sigma_m / self.step_m;
        if s < 1.0e-3 {
            return Ok(());
        }
        let half = ((4.0 * s + 0.5).ceil() as usize).min(n - 1);
        // weights integrated over each bin: P(k - 1/2 < X / step < k + 1/2)
        for k in 0..=2 * half {
            let off = k as f64 - half as f64;
            self.kernel[k] = (normal_cdf((off + 0.5) / s) - normal_cdf((off - 0.5) / s)).max(0.0);
        }
        self.scratch.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let mass = self.belief[i];
            if mass == 0.0 {
                continue;
            }
            let lo = i.saturating_sub(half);
            let hi = (i + half).min(n - 1);
            let k0 = lo + half - i;
            let weights = &self.kernel[k0..k0 + (hi - lo) + 1];
            let total: f64 = weights.iter().sum();
            if total <= 0.0 {
                self.scratch[i] += mass;
                continue;
            }
            let scale = mass / total;
            for (out, w) in self.scratch[lo..=hi].iter_mut().zip(weights) {
                *out += scale * w;
            }
        }
        core::mem::swap(&mut self.belief, &mut self.scratch);
        self.normalise();
        Ok(())
    }

    /// Mixes the belief with the uniform distribution: `(1 - weight) bel + weight / n` (a
    /// transition that lets the value jump anywhere with probability `weight`).
    pub fn mix_uniform(&mut self, weight: f64) -> Result<(), FilterError> {
        check_probability("uniform mixing weight", weight, 0.0, 1.0)?;
        if weight > 0.0 {
            let u = weight / self.len() as f64;
            self.belief
                .iter_mut()
                .for_each(|b| *b = (1.0 - weight) * *b + u);
            self.normalise();
        }
        Ok(())
    }

    /// Update with a Gaussian measurement `z_m` of standard deviation `sigma_m` mixed with a
    /// uniform outlier term of weight `outlier_weight`. Each bin's likelihood is the
    /// Gaussian's mass over the bin's cell `[v - step/2, v + step/2)` divided by the step
    /// (the same cell model as [`HistogramFilter::prob_at_least`]): for a sigma well above
    /// the step it is the Gaussian density at the bin's value, and a sigma below the step
    /// (a precise measurement close up) still puts its mass in the cells it falls in rather
    /// than between two bin values.
    pub fn update_gaussian(
        &mut self,
        z_m: f64,
        sigma_m: f64,
        outlier_weight: f64,
    ) -> Result<(), FilterError> {
        check_finite("measurement z_m", z_m)?;
        check_finite("measurement sigma_m", sigma_m)?;
        if sigma_m <= 0.0 {
            return Err(FilterError::NonPositive {
                what: "measurement sigma_m",
                value: sigma_m,
            });
        }
        check_probability("outlier_weight", outlier_weight, 0.0, 0.999)?;
        let span = self.max_m() - self.min_m + self.step_m;
        let outlier = outlier_weight / span;
        let scale = (1.0 - outlier_weight) / self.step_m;
        let half = 0.5 * self.step_m;
        for i in 0..self.len() {
            let v = self.value_m(i);
            let mass = gaussian_mass(z_m, sigma_m, v - half, v + half);
            self.belief[i] *= scale * mass + outlier;
        }
        self.normalise();
        Ok(())
    }

    /// Update with a censored measurement "the value is at least `z_min_m`" (soft edge of
    /// width `sigma_m`), mixed with an outlier term: an outlier reads "at least" with
    /// probability `outlier_at_least_prob`.
    pub fn update_at_least(
        &mut self,
        z_min_m: f64,
        sigma_m: f64,
        outlier_weight: f64,
        outlier_at_least_prob: f64,
    ) -> Result<(), FilterError> {
        check_finite("censored measurement z_min_m", z_min_m)?;
        check_finite("censored measurement sigma_m", sigma_m)?;
        if sigma_m <= 0.0 {
            return Err(FilterError::NonPositive {
                what: "censored measurement sigma_m",
                value: sigma_m,
            });
        }
        check_probability("outlier_weight", outlier_weight, 0.0, 0.999)?;
        check_probability("outlier_at_least_prob", outlier_at_least_prob, 0.0, 1.0)?;
        let sigma = sigma_m.max(0.5 * self.step_m);
        let outlier = outlier_weight * outlier_at_least_prob;
        for i in 0..self.len() {
            let like =
                (1.0 - outlier_weight) * normal_cdf((self.value_m(i) - z_min_m) / sigma) + outlier;
            self.belief[i] *= like;
        }
        self.normalise();
        Ok(())
    }

    /// Rescales the belief to sum to one; a belief that underflowed (or went non-finite)
    /// goes back to the uniform prior, so the posterior always stays a distribution.
    fn normalise(&mut self) {
        let total: f64 = self.belief.iter().sum();
        if total.is_finite() && total > 1.0e-300 {
            let inv = 1.0 / total;
            self.belief.iter_mut().for_each(|b| *b *= inv);
        } else {
            tracing::debug!(
                total,
                "histogram belief degenerate, back to the uniform prior"
            );
            self.reset_uniform();
        }
    }

    /// Posterior mean, metres.
    pub fn mean_m(&self) -> f64 {
        self.belief
            .iter()
            .enumerate()
            .map(|(i, p)| p * self.value_m(i))
            .sum()
    }

    /// Posterior standard deviation, metres.
    pub fn std_m(&self) -> f64 {
        let mean = self.mean_m();
        let var: f64 = self
            .belief
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = self.value_m(i) - mean;
                p * d * d
            })
            .sum();
        var.max(0.0).sqrt()
    }

    /// Maximum a posteriori value (the first of equal maxima), metres.
    pub fn map_m(&self) -> f64 {
        let mut best = 0;
        for (i, &p) in self.belief.iter().enumerate() {
            if p > self.belief[best] {
                best = i;
            }
        }
        self.value_m(best)
    }

    /// P(x >= threshold_m), with each bin a uniform cell `[v - step/2, v + step/2)`: the bins
    /// above the threshold count whole, the bin it falls in counts with the share of its cell
    /// above it (half for a threshold at a bin's value). NaN thresholds give 0.
    pub fn prob_at_least(&self, threshold_m: f64) -> f64 {
        if threshold_m.is_nan() {
            return 0.0;
        }
        // position of the threshold in bin units, cell i spanning [i - 1/2, i + 1/2)
        let u = (threshold_m - self.min_m) / self.step_m;
        if u <= -0.5 {
            return 1.0;
        }
        let n = self.len();
        if u >= n as f64 - 0.5 {
            return 0.0;
        }
        let cell = (u + 0.5).floor();
        let i = cell as usize;
        let above_share = (cell + 0.5 - u).clamp(0.0, 1.0);
        let p: f64 = self.belief[i] * above_share + self.belief[i + 1..].iter().sum::<f64>();
        p.clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn width_filter() -> HistogramFilter {
        HistogramFilter::new(0.30, 2.50, 0.01).unwrap()
    }

    fn sum(f: &HistogramFilter) -> f64 {
        f.belief().iter().sum()
    }

    #[test]
    fn grid_has_the_spec_sizes() {
        assert_eq!(width_filter().len(), 221);
        assert_eq!(HistogramFilter::new(0.50, 3.00, 0.01).unwrap().len(), 251);
        assert!((width_filter().max_m() - 2.50).abs() < 1e-6);
    }

    #[test]
    fn bad_grids_are_rejected() {
        for (a, b, s) in [
            (1.0, 0.5, 0.01),
            (0.0, 1.0, 0.0),
            (f32::NAN, 1.0, 0.01),
            (0.0, 1.0e6, 1.0e-3),
        ] {
            assert!(matches!(
                HistogramFilter::new(a, b, s),
                Err(FilterError::Grid { .. })
            ));
        }
    }

    #[test]
    fn normal_cdf_matches_known_values() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 1e-6);
        assert!((normal_cdf(-1.959_964) - 0.025).abs() < 1e-6);
        // relative accuracy in the far tail
        let tail = normal_cdf(-6.0);
        assert!((tail / 9.865_876_45e-10 - 1.0).abs() < 1e-5, "{tail}");
    }

    #[test]
    fn prior_is_uniform_and_mean_is_the_midpoint() {
        let f = width_filter();
        assert!((sum(&f) - 1.0).abs() < 1e-12);
        assert!((f.mean_m() - 1.40).abs() < 1e-6);
    }

    #[test]
    fn repeated_measurements_concentrate_on_the_value() {
        let mut f = width_filter();
        for _ in 0..20 {
            f.predict_random_walk(0.01).unwrap();
            f.update_gaussian(0.87, 0.03, 0.05).unwrap();
        }
        assert!((f.mean_m() - 0.87).abs() < 0.01, "{}", f.mean_m());
        assert!((f.map_m() - 0.87).abs() < 0.011, "{}", f.map_m());
        assert!(f.std_m() < 0.02);
        assert!(f.prob_at_least(0.80) > 0.99);
        assert!(f.prob_at_least(0.95) < 0.01);
    }

    #[test]
    fn a_sigma_below_the_step_puts_the_mass_in_the_cell_it_falls_in() {
        // cells are [v - 5 mm, v + 5 mm): 0.8045 lies in the 0.80 cell, 0.8055 in the 0.81 one
        let mut f = width_filter();
        f.update_gaussian(0.8045, 0.0002, 0.0).unwrap();
        let i80 = 50;
        assert!((f.value_m(i80) - 0.80).abs() < 1e-9);
        assert!(f.belief()[i80] > 0.99, "{}", f.belief()[i80]);
        let mut g = width_filter();
        g.update_gaussian(0.8055, 0.0002, 0.0).unwrap();
        assert!(g.belief()[i80 + 1] > 0.99, "{}", g.belief()[i80 + 1]);
        // a measurement on a cell edge splits its mass between the two cells
        let mut e = width_filter();
        e.update_gaussian(0.805, 0.003, 0.0).unwrap();
        assert!((e.belief()[i80] - e.belief()[i80 + 1]).abs() < 1e-6);
        // and a wide sigma is the Gaussian density at the bin values
        let mut w = width_filter();
        w.update_gaussian(1.40, 0.10, 0.0).unwrap();
        let ratio = w.belief()[110 + 10] / w.belief()[110];
        assert!((ratio - (-0.5f64).exp()).abs() < 0.01, "{ratio}");
    }

    #[test]
    fn one_outlier_does_not_zero_the_belief() {
        let mut f = width_filter();
        for _ in 0..10 {
            f.update_gaussian(0.90, 0.02, 0.05).unwrap();
        }
        f.update_gaussian(2.30, 0.01, 0.05).unwrap();
        assert!((f.mean_m() - 0.90).abs() < 0.02, "{}", f.mean_m());
        // and the belief recovers at once with the next good frame
        f.update_gaussian(0.90, 0.02, 0.05).unwrap();
        assert!(f.prob_at_least(0.85) > 0.95);
    }

    #[test]
    fn random_walk_keeps_mass_at_the_ends_and_spreads() {
        let mut f = width_filter();
        for _ in 0..30 {
            f.update_gaussian(0.30, 0.01, 0.0).unwrap();
        }
        let before = f.belief()[0];
        f.predict_random_walk(0.02).unwrap();
        assert!((sum(&f) - 1.0).abs() < 1e-12);
        assert!(f.belief()[0] < before);
        assert!(f.belief()[2] > 0.0);
        // a zero sigma is the identity
        let copy = f.belief().to_vec();
        f.predict_random_walk(0.0).unwrap();
        assert_eq!(f.belief(), &copy[..]);
    }

    #[test]
    fn random_walk_variance_grows_by_sigma_squared() {
        let mut f = width_filter();
        for _ in 0..50 {
            f.update_gaussian(1.40, 0.005, 0.0).unwrap();
        }
        let v0 = f.std_m().powi(2);
        f.predict_random_walk(0.05).unwrap();
        let v1 = f.std_m().powi(2);
        // discretisation adds about step^2 / 12
        assert!((v1 - v0 - 0.0025).abs() < 0.0002, "{v0} -> {v1}");
    }

    #[test]
    fn censored_measurement_moves_mass_above_its_bound() {
        let mut f = HistogramFilter::new(0.50, 3.00, 0.01).unwrap();
        for _ in 0..5 {
            f.update_at_least(1.80, 0.02, 0.05, 0.5).unwrap();
        }
        assert!(f.prob_at_least(1.35) > 0.99);
        assert!(f.mean_m() > 1.8);
        // but a clear low measurement outweighs one open reading
        let mut g = HistogramFilter::new(0.50, 3.00, 0.01).unwrap();
        g.update_gaussian(1.30, 0.02, 0.05).unwrap();
        g.update_at_least(3.00, 0.02, 0.05, 0.5).unwrap();
        assert!(g.prob_at_least(1.35) < 0.1, "{}", g.prob_at_least(1.35));
    }

    #[test]
    fn non_finite_inputs_are_rejected_and_leave_the_belief() {
        let mut f = width_filter();
        f.update_gaussian(0.9, 0.05, 0.05).unwrap();
        let copy = f.belief().to_vec();
        for (z, s) in [
            (f64::NAN, 0.05),
            (f64::INFINITY, 0.05),
            (0.9, f64::NAN),
            (0.9, 0.0),
            (0.9, -1.0),
        ] {
            assert!(f.update_gaussian(z, s, 0.05).is_err());
            assert!(f.update_at_least(z, s, 0.05, 0.5).is_err());
        }
        assert!(f.update_gaussian(0.9, 0.05, f64::NAN).is_err());
        assert!(f.update_gaussian(0.9, 0.05, 1.0).is_err());
        assert!(f.predict_random_walk(f64::NAN).is_err());
        assert!(f.predict_random_walk(-0.1).is_err());
        assert_eq!(f.belief(), &copy[..]);
        assert_eq!(f.prob_at_least(f64::NAN), 0.0);
    }

    #[test]
    fn prob_at_least_counts_the_threshold_cell_by_its_share() {
        let f = width_filter();
        // bins 0.81..=2.50 (170) and half of the 0.80 cell, of 221
        assert!((f.prob_at_least(0.80) - 170.5 / 221.0).abs() < 1e-6);
        assert!((f.prob_at_least(0.8025) - 170.25 / 221.0).abs() < 1e-6);
        assert!((f.prob_at_least(0.295) - 1.0).abs() < 1e-6);
        assert_eq!(f.prob_at_least(-5.0), 1.0);
        assert_eq!(f.prob_at_least(9.0), 0.0);
    }

    fn measurement() -> impl Strategy<Value = (f64, f64, bool)> {
        (
            prop_oneof![
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(f64::NEG_INFINITY),
                Just(0.0),
                Just(1.0e30),
                Just(-1.0e30),
                -10.0f64..10.0,
            ],
            prop_oneof![
                Just(f64::NAN),
                Just(0.0),
                Just(1.0e-12),
                Just(1.0e12),
                0.0f64..1.0,
            ],
            any::<bool>(),
        )
    }

    proptest! {
        #[test]
        fn posterior_sums_to_one_and_stays_finite(
            steps in proptest::collection::vec((measurement(), prop_oneof![Just(f64::NAN), 0.0f64..0.5]), 1..40)
        ) {
            let mut f = width_filter();
            for ((z, s, censored), walk) in steps {
                let _ = f.predict_random_walk(walk);
                let _ = if censored {
                    f.update_at_least(z, s, 0.05, 0.5)
                } else {
                    f.update_gaussian(z, s, 0.05)
                };
                let total = sum(&f);
                prop_assert!((total - 1.0).abs() < 1e-9, "sum {}", total);
                prop_assert!(f.belief().iter().all(|p| p.is_finite() && *p >= 0.0));
                let p = f.prob_at_least(0.8);
                prop_assert!((0.0..=1.0).contains(&p));
                prop_assert!(f.mean_m().is_finite());
            }
        }
    }
}
