//! The `freespace` launcher: starts, supervises, restarts and swaps the services of a run.
//!
//! - [`supervisor`]: the lifecycle as a pure state machine `(state, input, now) -> actions`;
//! - [`run`]: the executor that spawns, signals and reaps, and publishes `system/health`;
//! - [`control`]: the client of the launcher's request-response control service;
//! - [`config`]: the run's config file, validated whole before anything starts;
//! - [`events`]: the JSON-lines events log; [`disparity`]: the offline matcher CLI;
//! - [`snapshot`]: one frame through the matcher and mapper, written as pictures;
//! - [`referee`]: judges a simulated run against its scenario's success criteria;
//! - [`closed_loop`]: latency, stage split, frame rate and drops from the message stamps;
//! - [`verdict`]: the verdict table and JSON, the time series and its plot;
//! - [`calibrate`]: the guided head-sensor calibration (`freespace calibrate`).

pub mod calibrate;
pub mod closed_loop;
pub mod config;
pub mod control;
pub mod disparity;
pub mod events;
pub mod referee;
pub mod run;
pub mod snapshot;
pub mod supervisor;
pub mod verdict;
