//! Helpers shared by the process tests and their fixture binaries.

pub mod joystick_emulator;
