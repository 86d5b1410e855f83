//! Freespace estimation, `algorithms.md` sections 5, 6, 8 and 9 (thesis chapters 4 and 5):
//! Bayesian recursive estimation of each freespace's width and height, the dynamic
//! freespace on the chair's path, the user's intention from the head commands, the
//! autonomous controls and the drive decision with its safety rules.
//!
//! The algorithm modules know nothing of IPC or clocks: [`Estimator::step`] takes the
//! messages and `now_ns`, and returns an [`EstimatorOutput`] that
//! [`EstimatorOutput::to_drive_command`] turns into the wire message. Every buffer (the
//! fixed-capacity track table, every belief) is allocated in [`Estimator::new`]; nothing is
//! allocated per frame. [`service`] is the thin adapter that the `freespace-estimation`
//! binary runs: subscriptions, the command rate and the staleness rule.
//!
//! | module | what |
//! |---|---|
//! | [`histogram`] | histogram Bayes filter: random-walk prediction, Gaussian + outlier and censored updates |
//! | [`binary`] | thesis parity: binary filter with a fixed sensor table, P_av |
//! | [`tracks`] | ego-motion, association, the track table with per-track filters and decisions |
//! | [`path`] | the polar scan along a path: free distance d_f, path width W_d |
//! | [`dynamic`] | the dynamic freespace filter |
//! | [`intention`] | the user intention filter |
//! | [`control`] | the autonomous steering and speed law |
//! | [`local_map`] | the fused local map: a rolling log-odds occupancy grid in the odometry frame |
//! | [`planner`] | the local planner: footprint trajectories over the local map, scored on cost to go and clearance |
//! | [`recovery`] | when no way makes progress: wait, look, back up, hand over (`no_way_found`) |
//! | [`estimator`] | the per-frame decision and the safety rules |
//! | [`eval`] | the evaluation harness's simulations (used by `estimation-eval` and a test) |
//! | [`rendered`] | rendered frames through the real matcher and mapper (the harness's rendered approaches, the approach tests) |
//! | [`rng`] | seeded xoshiro256** with normals |
//! | [`drops`], [`unseen`] | drop-offs and the unknown's boundaries remembered in the world frame for the blind zone |
//! | [`service`] | the `freespace-estimation` service (IPC): `[estimation]` config, goal, command rate |

pub mod binary;
pub mod config;
pub mod control;
pub mod drops;
pub mod dynamic;
pub mod estimator;
pub mod eval;
pub mod histogram;
pub mod intention;
pub mod local_map;
pub mod path;
pub mod planner;
#[cfg(test)]
mod planner_loop_tests;
pub mod recovery;
pub mod rendered;
pub mod rng;
pub mod service;
pub mod tracks;
pub mod unseen;

pub use config::{ConfigError, DecisionMode, EstimationConfig, Steering};
pub use estimator::{EstimationError, Estimator, EstimatorOutput, Goal};
pub use histogram::{FilterError, HistogramFilter};
pub use tracks::{EgoMotion, TrackEstimate, TrackTable};
