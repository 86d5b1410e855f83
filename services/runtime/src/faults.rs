//! The fault-injection hook every service loop carries: one shared mechanism, not a copy
//! per service.
//!
//! The faults that need the service's help (`panic`, `garbage`, `slow`, `stale`) are
//! compiled into every service but stay inert unless the launcher started the process with
//! [`ENV_FAULT_INJECTION`]` = 1`, which it does only in a run with `[launcher]
//! fault_injection = true` or `freespace run --fault-injection`. With the switch off the
//! hook holds no subscriber and every call returns at its first branch.
//!
//! With the switch on, the hook subscribes to [`FAULT_REQUEST`]; the launcher publishes a
//! [`FaultRequest`] naming the service and the pid that must act.
//! [`ServiceContext::cycle`](crate::ServiceContext::cycle) calls [`FaultHook::poll`] once
//! per turn of the loop:
//!
//! - `panic`: the loop panics right there (in a service binary the panic hook of
//!   [`crate::panic`] logs it and aborts the process at once);
//! - `slow`: every later cycle sleeps [`SLOW_CYCLE_NS`] (twice the heartbeat deadline) on
//!   top of its work, so the watchdog sees the heartbeat deadline pass;
//! - `garbage` and `stale` change what the service publishes: the service passes every
//!   sample it is about to send through [`FaultHook::tamper`]. Garbage breaks the sample
//!   in one of three ways in turn (a wrong size or count, a NaN, an out-of-range value or
//!   code; see [`Tamper::corrupt`]) and freezes the header's sequence number, so the
//!   consumers' own validators must reject it. Stale republishes the stamps of the last
//!   sample sent before the fault, so the consumers' age checks must reject it;
//! - `resume` ends `garbage`, `slow` and `stale`.
//!
//! A restarted or swapped-in process starts without a fault (the topic has no history,
//! and requests carry the pid).

use std::cell::Cell;
use std::fmt::Debug;

use iceoryx2::prelude::*;
use ipc_types::{
    decode_name, ChairState, DisparityFrameHeader, DistanceMap, DriveCommand, FaultKind,
    FaultRequest, HeadCommand, Header, StereoFrameHeader, ENV_FAULT_INJECTION, FAULT_REQUEST,
    HEARTBEAT_DEADLINE_NS, MAX_FREESPACES,
};

use crate::context::{open_topic, ContextError};

/// How long one cycle of a `slow` service sleeps on top of its work: twice the default
/// heartbeat deadline, and more than the longest deadline a required service may have.
pub const SLOW_CYCLE_NS: u64 = 2 * HEARTBEAT_DEADLINE_NS;

/// Whether this process was started with fault injection on.
pub fn fault_injection_enabled() -> bool {
    std::env::var(ENV_FAULT_INJECTION).is_ok_and(|v| v == "1")
}

/// A message a service publishes, as the garbage and stale faults see it.
pub trait Tamper {
    /// The common header.
    fn header_mut(&mut self) -> &mut Header;
    /// Makes the sample invalid in way `n % 3`: 0 a wrong size or count, 1 a NaN, 2 an
    /// out-of-range value or an unknown code. Each must fail the type's `validate`.
    fn corrupt(&mut self, n: u64);
}

impl Tamper for DriveCommand {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            0 => self.mode = 77,
            1 => self.speed_mps = f32::NAN,
            _ => self.speed_mps = 99.0,
        }
    }
}

impl Tamper for DistanceMap {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            0 => self.freespace_count = MAX_FREESPACES as u32 + 5,
            1 => self.polar_range_m[0] = f32::NAN,
            _ => self.grid_cell_m = 50.0,
        }
    }
}

impl Tamper for HeadCommand {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            0 => self.window = 9,
            1 => self.raw_voltage_v[0] = f32::NAN,
            _ => self.raw_voltage_v[1] = 99.0,
        }
    }
}

impl Tamper for ChairState {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    // the gate state is left alone, so an observer can still tell what the gate did
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            0 => self.stop_reason = 999,
            1 => self.x_m = f64::NAN,
            _ => self.applied_speed_mps = 99.0,
        }
    }
}

impl Tamper for StereoFrameHeader {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            // the payload no longer matches the size the header gives
            0 => self.width_px = self.width_px.saturating_add(2),
            1 => self.geometry.fx_px = f32::NAN,
            _ => self.height_px = 99_999,
        }
    }
}

impl Tamper for DisparityFrameHeader {
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn corrupt(&mut self, n: u64) {
        match n % 3 {
            0 => self.width_px = self.width_px.saturating_add(2),
            1 => self.geometry.baseline_m = f32::NAN,
            _ => self.num_disparities = 5000,
        }
    }
}

/// The per-process fault state. See the module docs.
pub struct FaultHook {
    service: String,
    pid: u32,
    /// fault injection is on for this process
    enabled: bool,
    requests: Option<iceoryx2::port::subscriber::Subscriber<ipc::Service, FaultRequest, ()>>,
    active: Cell<Option<FaultKind>>,
    garbage_count: Cell<u64>,
    frozen_seq: Cell<Option<u64>>,
    last_stamps: Cell<Option<(u64, u64)>>,
    frozen_stamps: Cell<Option<(u64, u64)>>,
}

impl Debug for FaultHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultHook")
            .field("enabled", &self.enabled)
            .field("active", &self.active.get())
            .finish_non_exhaustive()
    }
}

impl FaultHook {
    /// A hook that never acts (fault injection off).
    pub fn disabled(service: &str) -> Self {
        Self {
            service: service.to_owned(),
            pid: std::process::id(),
            enabled: false,
            requests: None,
            active: Cell::new(None),
            garbage_count: Cell::new(0),
            frozen_seq: Cell::new(None),
            last_stamps: Cell::new(None),
            frozen_stamps: Cell::new(None),
        }
    }

    /// The hook of a service: subscribed to [`FAULT_REQUEST`] when the process was started
    /// with fault injection on, inert otherwise.
    pub fn new(node: &Node<ipc::Service>, service: &str) -> Result<Self, ContextError> {
        let mut hook = Self::disabled(service);
        if !fault_injection_enabled() {
            return Ok(hook);
        }
        let topic = open_topic::<FaultRequest>(node, &FAULT_REQUEST)?;
        let sub = topic
            .subscriber_builder()
            .buffer_size(FAULT_REQUEST.subscriber_buffer)
            .create()
            .map_err(|e| ContextError::ipc("subscribe fault/request", e))?;
        tracing::warn!(
            service,
            "fault injection is on: this process obeys fault requests"
        );
        hook.requests = Some(sub);
        hook.enabled = true;
        Ok(hook)
    }

    /// The fault in force, if any.
    pub fn active(&self) -> Option<FaultKind> {
        self.active.get()
    }

    /// Applies the fault requests that arrived (panics on `panic`) and returns how long
    /// this cycle must sleep on top of its work (non-zero while `slow`).
    pub fn poll(&self) -> std::time::Duration {
        let Some(sub) = &self.requests else {
            return std::time::Duration::ZERO;
        };
        while let Ok(Some(sample)) = sub.receive() {
            let req = *sample;
            if let Err(e) = req.validate() {
                tracing::warn!(error = %e, "rejected fault request");
                continue;
            }
            let name = decode_name("service", &req.service).unwrap_or("");
            if name != self.service || req.pid != self.pid {
                continue;
            }
            let Some(kind) = FaultKind::from_code(req.kind) else {
                continue;
            };
            self.apply(kind);
        }
        if self.active.get() == Some(FaultKind::Slow) {
            std::time::Duration::from_nanos(SLOW_CYCLE_NS)
        } else {
            std::time::Duration::ZERO
        }
    }

    fn apply(&self, kind: FaultKind) {
        tracing::warn!(service = %self.service, kind = kind.as_str(), "fault injection");
        match kind {
            FaultKind::Panic => {
                #[allow(clippy::panic)] // the injected fault itself: a panic inside the loop
                {
                    panic!(
                        "fault injection: {} panics inside its loop, as requested",
                        self.service
                    );
                }
            }
            FaultKind::Resume => {
                self.active.set(None);
                self.frozen_seq.set(None);
                self.frozen_stamps.set(None);
            }
            FaultKind::Garbage | FaultKind::Slow | FaultKind::Stale => {
                self.active.set(Some(kind));
                self.frozen_seq.set(None);
                self.frozen_stamps.set(None);
            }
            FaultKind::Crash | FaultKind::Hang | FaultKind::Term => {}
        }
    }

    /// Passes one sample the service is about to publish through the fault in force (none:
    /// the sample is untouched). Call it on every sample, after the service's own checks,
    /// right before sending.
    pub fn tamper<T: Tamper>(&self, msg: &mut T) {
        if !self.enabled {
            return;
        }
        match self.active.get() {
            Some(FaultKind::Garbage) => {
                let seq = match self.frozen_seq.get() {
                    Some(s) => s,
                    None => {
                        let s = msg.header_mut().seq;
                        self.frozen_seq.set(Some(s));
                        s
                    }
                };
                msg.header_mut().seq = seq;
                let n = self.garbage_count.get();
                self.garbage_count.set(n.wrapping_add(1));
                msg.corrupt(n);
            }
            Some(FaultKind::Stale) => {
                let h = msg.header_mut();
                let stamps = match (self.frozen_stamps.get(), self.last_stamps.get()) {
                    (Some(s), _) => s,
                    (None, Some(last)) => last,
                    (None, None) => (h.stamp_ns, h.source_stamp_ns),
                };
                self.frozen_stamps.set(Some(stamps));
                h.stamp_ns = stamps.0;
                h.source_stamp_ns = stamps.1;
            }
            _ => {
                let h = msg.header_mut();
                self.last_stamps.set(Some((h.stamp_ns, h.source_stamp_ns)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{DriveMode, GateState, StereoGeometry, PIXEL_FORMAT_RGB8};

    fn enabled() -> FaultHook {
        FaultHook {
            enabled: true,
            ..FaultHook::disabled("estimation")
        }
    }

    #[test]
    fn a_disabled_hook_never_touches_a_sample() {
        let hook = FaultHook::disabled("estimation");
        hook.apply(FaultKind::Garbage);
        let mut d = drive(3, 100);
        hook.tamper(&mut d);
        assert_eq!(d, drive(3, 100));
        assert_eq!(hook.poll(), std::time::Duration::ZERO);
    }

    #[test]
    fn garbage_breaks_every_sample_with_a_frozen_seq_until_resume() {
        let hook = enabled();
        let mut d = drive(1, 100);
        hook.tamper(&mut d);
        assert!(d.validate().is_ok(), "no fault yet");
        hook.apply(FaultKind::Garbage);
        for seq in 2..8 {
            let mut d = drive(seq, 100 + seq);
            hook.tamper(&mut d);
            assert!(d.validate().is_err(), "seq {seq} must be garbage");
            assert_eq!(d.header.seq, 2, "the sequence number is frozen");
        }
        hook.apply(FaultKind::Resume);
        let mut d = drive(9, 200);
        hook.tamper(&mut d);
        assert_eq!(d, drive(9, 200));
    }

    #[test]
    fn stale_republishes_the_stamps_of_the_last_sample_before_the_fault() {
        let hook = enabled();
        let mut d = drive(1, 100);
        hook.tamper(&mut d);
        hook.apply(FaultKind::Stale);
        for seq in 2..5 {
            let mut d = drive(seq, 100 + 10 * seq);
            hook.tamper(&mut d);
            assert!(d.validate().is_ok(), "stale samples are well formed");
            assert_eq!((d.header.stamp_ns, d.header.source_stamp_ns), (100, 99));
            assert_eq!(d.header.seq, seq, "only the stamps are old");
        }
        hook.apply(FaultKind::Resume);
        let mut d = drive(6, 500);
        hook.tamper(&mut d);
        assert_eq!(d.header.stamp_ns, 500);
    }

    #[test]
    fn slow_asks_for_a_cycle_longer_than_the_heartbeat_deadline() {
        const { assert!(SLOW_CYCLE_NS > 250 * ipc_types::NS_PER_MS) };
        let hook = enabled();
        hook.apply(FaultKind::Slow);
        assert_eq!(hook.active(), Some(FaultKind::Slow));
        hook.apply(FaultKind::Resume);
        assert_eq!(hook.active(), None);
    }

    #[test]
    #[should_panic(expected = "fault injection: estimation panics")]
    fn panic_panics() {
        enabled().apply(FaultKind::Panic);
    }

    fn drive(seq: u64, stamp: u64) -> DriveCommand {
        DriveCommand {
            header: Header::new(seq, stamp, stamp - 1),
            mode: DriveMode::Auto as u32,
            speed_mps: 0.4,
            yaw_rate_radps: 0.0,
            p_user: 0.1,
            p_pass: 0.9,
            reason: 0,
            ..Default::default()
        }
    }

    #[test]
    fn every_corruption_fails_the_validators() {
        for n in 0..6 {
            let mut d = drive(1, 100);
            d.corrupt(n);
            assert!(d.validate().is_err(), "drive {n}");
            let mut m = DistanceMap {
                header: Header::new(1, 100, 90),
                polar_bin_rad: 0.01,
                ..DistanceMap::default()
            };
            assert!(m.validate().is_ok());
            m.corrupt(n);
            assert!(m.validate().is_err(), "map {n}");
            let mut h = HeadCommand {
                header: Header::new(1, 100, 0),
                raw_voltage_v: [2.5, 2.5],
                ..HeadCommand::default()
            };
            assert!(h.validate().is_ok());
            h.corrupt(n);
            assert!(h.validate().is_err(), "head {n}");
            let mut c = ChairState {
                header: Header::new(1, 100, 90),
                gate_state: GateState::Driving as u32,
                ..ChairState::default()
            };
            assert!(c.validate().is_ok());
            c.corrupt(n);
            assert!(c.validate().is_err(), "chair {n}");
            assert_eq!(c.gate_state, GateState::Driving as u32);
            let geometry = StereoGeometry {
                fx_px: 246.5,
                fy_px: 246.5,
                cx_px: 160.0,
                cy_px: 120.0,
                baseline_m: 0.12,
                reserved: 0,
            };
            let mut f = StereoFrameHeader {
                header: Header::new(1, 100, 100),
                width_px: 320,
                height_px: 240,
                pixel_format: PIXEL_FORMAT_RGB8,
                rectified: 1,
                geometry,
                has_pose: 0,
                pose_in_world: [0.0; 3],
            };
            let len = f.payload_bytes();
            assert!(f.validate(len).is_ok());
            f.corrupt(n);
            assert!(f.validate(len).is_err(), "frame {n}");
            let mut d = DisparityFrameHeader {
                header: Header::new(1, 100, 100),
                width_px: 320,
                height_px: 240,
                encoding: ipc_types::DISPARITY_ENCODING_U16_Q4,
                min_disparity_px: 0,
                num_disparities: 64,
                block_px: 9,
                geometry,
            };
            assert!(d.validate(320 * 240).is_ok());
            d.corrupt(n);
            assert!(d.validate(320 * 240).is_err(), "disparity {n}");
        }
    }
}
