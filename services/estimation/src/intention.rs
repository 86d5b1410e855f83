//! User intention (`algorithms.md` section 9, thesis 5.2.3.1): a binary Bayes filter over
//! C_t in {u_user, u_auto}, prior 0.5, sticky transition p(C_t = C_{t-1}) = 0.95, and the head
//! command window as the measurement:
//!
//! ```text
//! p(command seen | u_user) = 0.94 * w      p(command seen | u_auto) = 0.02
//! p(no command   | u_user) = 0.06          p(no command   | u_auto) = 0.98
//! ```
//!
//! where w = max(P(pass) of the commanded direction, `direction_weight_floor`) conditions the
//! evidence on the freespace: a command toward a direction with no passable freespace is
//! weaker evidence (below w = 0.02 / 0.94 it even counts against the user, down to the
//! floor). A lost head stream is no measurement: the filter holds its state (no prediction
//! either), so a user who loses the sensor stays in user mode, and the estimator stops.

use serde::Serialize;

use crate::config::EstimationConfig;

/// One frame's head measurement for the intention filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum HeadObservation {
    /// a head command in the command window, toward a direction whose freespace has
    /// P(pass) = `direction_p_pass`
    Command {
        /// P(pass) of the commanded direction, [0, 1]
        direction_p_pass: f32,
    },
    /// neutral or rejected (beyond the command window): no command
    NoCommand,
    /// the stream is lost, stale or invalid: no measurement
    Lost,
}

/// The intention filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntentionFilter {
    p_user: f64,
}

impl IntentionFilter {
    /// A filter at the prior.
    pub fn new(cfg: &EstimationConfig) -> Self {
        Self {
            p_user: f64::from(cfg.p_user_prior),
        }
    }

    /// Back to the prior.
    pub fn reset(&mut self, cfg: &EstimationConfig) {
        *self = Self::new(cfg);
    }

    /// P(u_user).
    pub fn p_user(&self) -> f64 {
        self.p_user
    }

    /// One frame: predict with the sticky transition, update with the observation.
    pub fn step(&mut self, obs: HeadObservation, cfg: &EstimationConfig) -> f64 {
        let (l_user, l_auto) = match obs {
            HeadObservation::Lost => return self.p_user,
            HeadObservation::Command { direction_p_pass } => {
                let w = if direction_p_pass.is_finite() {
                    direction_p_pass.clamp(0.0, 1.0)
                } else {
                    0.0
                }
                .max(cfg.direction_weight_floor);
                (
                    f64::from(cfg.p_command_given_user) * f64::from(w),
                    f64::from(cfg.p_command_given_auto),
                )
            }
            HeadObservation::NoCommand => (
                1.0 - f64::from(cfg.p_command_given_user),
                1.0 - f64::from(cfg.p_command_given_auto),
            ),
        };
        let stay = f64::from(cfg.intention_stay_prob);
        let prior = stay * self.p_user + (1.0 - stay) * (1.0 - self.p_user);
        let num = l_user * prior;
        let den = num + l_auto * (1.0 - prior);
        if den.is_finite() && den > 0.0 {
            self.p_user = (num / den).clamp(0.0, 1.0);
        } else {
            self.p_user = prior.clamp(0.0, 1.0);
        }
        self.p_user
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const OPEN: HeadObservation = HeadObservation::Command {
        direction_p_pass: 1.0,
    };

    fn settled(cfg: &EstimationConfig) -> IntentionFilter {
        let mut f = IntentionFilter::new(cfg);
        for _ in 0..30 {
            f.step(HeadObservation::NoCommand, cfg);
        }
        f
    }

    #[test]
    fn two_command_frames_hand_over_and_one_does_not() {
        let cfg = EstimationConfig::default();
        let mut f = settled(&cfg);
        assert!(f.p_user() < 0.01);
        let one = f.step(OPEN, &cfg);
        assert!(one < 0.8, "{one}");
        let two = f.step(OPEN, &cfg);
        assert!(two > 0.8, "{two}");
        // a single twitch decays back
        let mut g = settled(&cfg);
        g.step(OPEN, &cfg);
        g.step(HeadObservation::NoCommand, &cfg);
        assert!(g.p_user() < 0.2);
    }

    #[test]
    fn a_command_toward_a_wall_is_weaker_evidence() {
        let cfg = EstimationConfig::default();
        let mut open = settled(&cfg);
        let mut wall = settled(&cfg);
        for _ in 0..2 {
            open.step(OPEN, &cfg);
            wall.step(
                HeadObservation::Command {
                    direction_p_pass: 0.0,
                },
                &cfg,
            );
        }
        assert!(open.p_user() > 0.8);
        assert!(wall.p_user() < 0.5, "{}", wall.p_user());
        // but a user who insists gets control in the end
        for _ in 0..20 {
            wall.step(
                HeadObservation::Command {
                    direction_p_pass: 0.0,
                },
                &cfg,
            );
        }
        assert!(wall.p_user() > 0.8, "{}", wall.p_user());
    }

    #[test]
    fn a_lost_stream_holds_the_state() {
        let cfg = EstimationConfig::default();
        let mut f = settled(&cfg);
        f.step(OPEN, &cfg);
        f.step(OPEN, &cfg);
        let p = f.p_user();
        for _ in 0..100 {
            f.step(HeadObservation::Lost, &cfg);
        }
        assert_eq!(f.p_user(), p);
    }

    fn obs() -> impl Strategy<Value = HeadObservation> {
        prop_oneof![
            Just(HeadObservation::NoCommand),
            Just(HeadObservation::Lost),
            prop_oneof![Just(f32::NAN), Just(f32::INFINITY), -2.0f32..2.0].prop_map(|p| {
                HeadObservation::Command {
                    direction_p_pass: p,
                }
            }),
        ]
    }

    proptest! {
        #[test]
        fn p_user_stays_a_probability(seq in proptest::collection::vec(obs(), 0..300)) {
            let cfg = EstimationConfig::default();
            let mut f = IntentionFilter::new(&cfg);
            for o in seq {
                let p = f.step(o, &cfg);
                prop_assert!(p.is_finite() && (0.0..=1.0).contains(&p));
            }
        }
    }
}
