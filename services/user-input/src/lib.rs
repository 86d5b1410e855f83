//! Freespace user input: the head-movement sensor (`algorithms.md` section 7).
//!
//! A two-axis accelerometer on the user's head gives two voltages; this crate turns them
//! into head angles ([`sensor`]), low-pass filters them ([`filter`]), classifies them into
//! neutral / command / rejected windows with proportional commands ([`command`]), and rates
//! the stream's quality ([`processor`]). A per-user calibration file ([`calibration`]) holds
//! the rest voltages, sensitivities, windows and filter; the [`calibrator`] measures one
//! with a guided procedure.
//!
//! Readings come from a scripted simulator ([`sim`]), a microcontroller on a serial port
//! ([`protocol`], [`source::SerialSource`]) or a CSV recording ([`csv`]). The service
//! ([`service`], binary `freespace-user-input`) publishes `input/head` at 50 Hz.
//!
//! The algorithm modules know nothing of IPC or clocks: they take samples with stamps or
//! `dt`. Only [`source`] and [`service`] touch devices, files and shared memory.

pub mod calibration;
pub mod calibrator;
pub mod command;
pub mod csv;
pub mod filter;
pub mod processor;
pub mod protocol;
pub mod rng;
pub mod sensor;
pub mod service;
pub mod sim;
pub mod source;

pub use calibration::{CalibrationError, HeadCalibration};
pub use calibrator::{CalibrationPhase, Calibrator, CalibratorConfig, CalibratorError};
pub use command::{HeadDecision, WindowConfig};
pub use processor::{HeadOutput, HeadProcessor, QualityConfig, ReadingError};
pub use sensor::{Axis, SensorModel, SensorModelKind};
pub use sim::{HeadScript, HeadSimulator};
