//! Freespace stereo: disparity from a rectified pair.
//!
//! [`matcher`] is the thesis's SAD matcher (colour intensity function or grey), with box
//! sums, the refinements (left-right check, uniqueness, texture, subpixel, speckle), caller-
//! owned buffers and a plain scalar reference path; it knows nothing of IPC. [`service`] is
//! the `stereo/frame` to `stereo/disparity` adapter.

pub mod colormap;
pub mod eval;
pub mod matcher;
pub mod service;
