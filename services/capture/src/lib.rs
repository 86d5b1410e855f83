//! Freespace capture: produces rectified stereo pairs on `stereo/frame`.
//!
//! Sources: `sim` renders a scenario world from the chair's odometry pose, `dir` replays a
//! folder of PNG pairs, `v4l2` (cargo feature) reads a side-by-side UVC stereo camera.

pub mod calibration;
pub mod dir;
pub mod look;
pub mod pfm;
pub mod rectify;
pub mod render;
pub mod scenario;
pub mod service;
pub mod texture;
#[cfg(feature = "v4l2")]
pub mod v4l2;
