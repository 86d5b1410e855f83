//! Autonomous controls (`algorithms.md` section 8, thesis 5.2.2.2), toward a point
//! (x_c, y_c) in `base`:
//!
//! ```text
//! theta    = atan2(y_c, x_c)
//! yaw_rate = clamp(K_w theta, +-max_yaw_rate)
//! speed    = v_max clamp((d_f - k_s) / ramp, 0, 1) max(cos theta, 0)
//! ```

use crate::config::EstimationConfig;

/// The speed limit that the free distance `free_distance_m` allows at top speed
/// `v_max_mps`: zero at k_s and nearer, full at k_s + ramp and farther, and zero where the
/// ramp gives less than `min_speed_mps` (the approach to k_s ends in a standstill).
pub fn speed_limit_mps(free_distance_m: f32, v_max_mps: f32, cfg: &EstimationConfig) -> f32 {
    if !free_distance_m.is_finite() || !v_max_mps.is_finite() {
        return 0.0;
    }
    let ramp = ((free_distance_m - cfg.safe_distance_m) / cfg.speed_ramp_m).clamp(0.0, 1.0);
    at_least_min(v_max_mps.max(0.0) * ramp, cfg)
}

/// `speed_mps`, or 0 when it is below `min_speed_mps`.
fn at_least_min(speed_mps: f32, cfg: &EstimationConfig) -> f32 {
    if speed_mps < cfg.min_speed_mps {
        0.0
    } else {
        speed_mps
    }
}

/// Speed and yaw rate toward the point `(x_m, y_m)` in `base` with free distance
/// `free_distance_m` and top speed `v_max_mps`. Non-finite inputs give `(0, 0)`.
pub fn steer_to(
    x_m: f32,
    y_m: f32,
    free_distance_m: f32,
    v_max_mps: f32,
    cfg: &EstimationConfig,
) -> (f32, f32) {
    if !(x_m.is_finite() && y_m.is_finite()) {
        return (0.0, 0.0);
    }
    steer_toward_angle(y_m.atan2(x_m), free_distance_m, v_max_mps, cfg)
}

/// Speed and yaw rate toward the steering angle `theta_rad`.
pub fn steer_toward_angle(
    theta_rad: f32,
    free_distance_m: f32,
    v_max_mps: f32,
    cfg: &EstimationConfig,
) -> (f32, f32) {
    if !theta_rad.is_finite() {
        return (0.0, 0.0);
    }
    let yaw =
        (cfg.steer_gain_per_s * theta_rad).clamp(-cfg.max_yaw_rate_radps, cfg.max_yaw_rate_radps);
    let speed = speed_limit_mps(free_distance_m, v_max_mps, cfg) * theta_rad.cos().max(0.0);
    (at_least_min(speed, cfg), yaw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The ramp ends in a standstill a little before k_s, not in a creep toward it.
    #[test]
    fn the_approach_to_the_safe_distance_ends_in_a_standstill() {
        let cfg = EstimationConfig::default();
        // 0.3 m/s (slowed) x (d_f - 0.5) / 1.5 < 0.02 below d_f = 0.6
        assert!(speed_limit_mps(0.62, 0.3, &cfg) > 0.0);
        assert_eq!(speed_limit_mps(0.59, 0.3, &cfg), 0.0);
        let (v, yaw) = steer_toward_angle(0.3, 0.59, 0.3, &cfg);
        assert_eq!(v, 0.0);
        assert!(yaw > 0.0, "the chair may still turn");
        let creeping = EstimationConfig {
            min_speed_mps: 0.0,
            ..EstimationConfig::default()
        };
        assert!(speed_limit_mps(0.51, 0.3, &creeping) > 0.0);
    }

    #[test]
    fn straight_ahead_far_is_full_speed() {
        let cfg = EstimationConfig::default();
        let (v, w) = steer_to(3.0, 0.0, 5.0, 0.6, &cfg);
        assert!((v - 0.6).abs() < 1e-6 && w == 0.0);
    }

    #[test]
    fn speed_ramps_to_zero_at_the_safe_distance() {
        let cfg = EstimationConfig::default();
        assert_eq!(speed_limit_mps(0.5, 0.6, &cfg), 0.0);
        assert_eq!(speed_limit_mps(0.2, 0.6, &cfg), 0.0);
        assert!((speed_limit_mps(1.25, 0.6, &cfg) - 0.3).abs() < 1e-6);
        assert!((speed_limit_mps(2.0, 0.6, &cfg) - 0.6).abs() < 1e-6);
        assert_eq!(speed_limit_mps(f32::NAN, 0.6, &cfg), 0.0);
    }

    #[test]
    fn steering_saturates_and_sideways_targets_turn_in_place() {
        let cfg = EstimationConfig::default();
        let (v, w) = steer_to(1.0, 1.0, 5.0, 0.6, &cfg);
        // theta = 45 deg: K_w theta = 1.18 -> 0.8; speed * cos 45
        assert!((w - 0.8).abs() < 1e-6);
        assert!((v - 0.6 * core::f32::consts::FRAC_1_SQRT_2).abs() < 1e-5);
        let (v, w) = steer_to(-1.0, -0.1, 5.0, 0.6, &cfg);
        assert_eq!(v, 0.0);
        assert!((w + 0.8).abs() < 1e-6);
        let (v, w) = steer_to(2.0, 0.2, 5.0, 0.6, &cfg);
        assert!((w - 1.5 * 0.1f32.atan()).abs() < 1e-5 && v > 0.59);
    }

    proptest! {
        #[test]
        fn outputs_are_bounded(x in -1e6f32..1e6, y in -1e6f32..1e6, d in -10.0f32..100.0) {
            let cfg = EstimationConfig::default();
            let (v, w) = steer_to(x, y, d, 0.6, &cfg);
            prop_assert!(v.is_finite() && (0.0..=0.6).contains(&v));
            prop_assert!(w.is_finite() && w.abs() <= 0.8);
        }
    }
}
