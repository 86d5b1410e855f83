//! Freespace actuation: the last authority before the wheels.
//!
//! The [`gate`] decides what may be applied (any doubt means stop); [`drivers`] turn the
//! gate's output into motion (the simulated chair, or the serial joystick emulator whose
//! wire contract is in [`joystick_protocol`]).

pub mod drivers;
pub mod gate;
pub mod joystick_protocol;
pub mod service;
