//! CLOCK_MONOTONIC, the one clock every stamp in the system uses.

use nix::time::{clock_gettime, ClockId};

/// CLOCK_MONOTONIC in nanoseconds. Shared by every process on the machine, so stamps from
/// different processes compare directly.
pub fn monotonic_ns() -> u64 {
    match clock_gettime(ClockId::CLOCK_MONOTONIC) {
        Ok(ts) => (ts.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(ts.tv_nsec() as u64),
        // CLOCK_MONOTONIC cannot fail on Linux; if it ever did, a zero stamp makes every
        // message look ancient and so stops the chair.
        Err(_) => 0,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_advances() {
        let a = super::monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = super::monotonic_ns();
        assert!(b > a && a > 0);
    }
}
