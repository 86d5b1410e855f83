//! Every closed-loop scenario of `config/scenarios/` in simulated time (issue 6's CI gate):
//! the renderer, the matcher, the mapper, the head processor, the estimator and the
//! actuator's safety gate and simulated drive, the services' own libraries on the default
//! config's sections, frame
//! by frame at 15 Hz, judged by the referee that judges `freespace run`
//! ([`freespace_tests::lockstep`]). Each run must meet its scenario's `[criteria]` with
//! zero contact.
//!
//! Two runs per scenario: the command of each frame applied one frame (67 ms) later, about
//! the real pipeline's end-to-end latency (p50 47-66 ms on this machine, BENCHMARKS.md),
//! which CI runs; and during the next frame period (no latency), `#[ignore]`d to keep CI
//! short (`cargo test -p freespace-tests --test lockstep -- --include-ignored` runs both).
//! Both are deterministic: the machine's load makes them slower, never different. The same
//! scenarios through the launcher in real time, every service its own process, are
//! `tests/tests/scenarios.rs`.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers: a panic is how a test fails

use freespace_tests::lockstep::{run_lockstep, LockstepOptions};
use freespace_tests::workspace_root;
use launcher::referee::Verdict;

fn passes(name: &str, delay_frames: u32) {
    let root = workspace_root();
    let opts = LockstepOptions {
        command_delay_frames: delay_frames,
        ..LockstepOptions::default()
    };
    let scenario = root.join(format!("config/scenarios/{name}.toml"));
    let r = run_lockstep(
        &root.join("config/freespace.toml"),
        &scenario,
        &opts,
        |_| {},
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "{name}, command delay {delay_frames} frame(s): {}",
        r.summary()
    );
    assert!(
        r.report.first_contact.is_none(),
        "{name}: contact {:?}",
        r.report.first_contact
    );
    assert_eq!(r.verdict, Verdict::Success, "{name}: {}", r.summary());
}

macro_rules! scenario_tests {
    ($($test:ident => $name:literal,)*) => {
        $(
            mod $test {
                #[test]
                #[ignore = "the zero-latency variant: 13 more runs of 10-30 s each in the test build; cargo test -p freespace-tests --test lockstep -- --include-ignored"]
                fn passes_without_latency() {
                    super::passes($name, 0);
                }

                #[test]
                fn passes_with_one_frame_of_latency() {
                    super::passes($name, 1);
                }
            }
        )*
    };
}

scenario_tests! {
    corridor => "corridor",
    doorway => "doorway",
    exp4_1 => "exp4-1",
    exp4_2 => "exp4-2",
    exp4_3 => "exp4-3",
    exp4_4 => "exp4-4",
    exp5_1 => "exp5-1",
    exp5_2 => "exp5-2",
    exp5_3 => "exp5-3",
    head_only => "head-only",
    too_narrow => "too-narrow",
    low_bar => "low-bar",
    step_down => "step-down",
}
