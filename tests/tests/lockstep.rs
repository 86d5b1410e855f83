//! Every closed-loop scenario of `config/scenarios/` in simulated time (issue 6's CI gate):
//! the renderer, the matcher, the mapper, the head processor, the estimator and the
//! actuator's safety gate and simulated drive, the services' own libraries on the default
//! config's sections, frame by frame at 15 Hz, judged by the referee that judges
//! `freespace run` ([`freespace_tests::lockstep`]). Each run must meet its scenario's
//! `[criteria]` with zero contact, and no frame may report a freespace where the world
//! has an obstacle (a phantom: [`freespace_tests::lockstep::phantom_freespaces`], the
//! plain wall of issue 18 mapped as a wide open gap).
//!
//! Two runs per scenario: the command of each frame applied one frame (67 ms) later, about
//! the real pipeline's end-to-end latency (p50 47-66 ms on this machine, BENCHMARKS.md),
//! which CI runs; and during the next frame period (no latency), `#[ignore]`d to keep CI
//! short (`cargo test -p freespace-tests --test lockstep -- --include-ignored` runs both).
//! Both are deterministic: the machine's load makes them slower, never different. The same
//! scenarios through the launcher in real time, every service its own process, are
//! `tests/tests/scenarios.rs`.
//!
//! The realistic look of the thesis experiments (`realistic-exp4-1` .. `realistic-exp5-3`)
//! takes about twice the textured look's time per frame (the renderer's shading and camera
//! effects); the seven of them took 154 s in the test build on a 2-core machine (about twice
//! that on CI's), so they are `#[ignore]`d here, to keep CI under 45 minutes, and run with
//! `cargo test -p freespace-tests --test lockstep -- --ignored realistic_exp`; in CI they
//! run through the launcher in real time (`tests/tests/scenarios.rs`). Each must be safe:
//! zero contact and no phantom freespace, whatever its verdict, which is printed (four of
//! the seven stand before a 0.86-0.9 m gap between weakly textured boxes until the time
//! limit: issue 19's local map and planner). The realistic corridor runs in CI. The plain dead end also runs under two
//! seeds of the drawn-latency model (BENCHMARKS.md: twenty).
//!
//! Issue 19's new kinds: `table-across` (a table top across the path, free floor below:
//! stop) must meet its criteria; `door-angled`, `staggered-boxes`, `corner-turn`,
//! `wall-oblique`, `person-toward` and `box-beside-turn` (a box beside the chair as it
//! turns away into a side opening) must be safe, and their verdicts are printed (the
//! per-frame steering does not yet get through them; the first four took 152 s together in
//! the test build on a 2-core machine).

#![allow(clippy::expect_used, clippy::unwrap_used)] // test helpers: a panic is how a test fails

use freespace_tests::lockstep::{run_lockstep, Latency, LockstepOptions};
use freespace_tests::workspace_root;
use launcher::referee::Verdict;

fn passes(name: &str, delay_frames: u32) {
    let opts = LockstepOptions {
        command_delay_frames: delay_frames,
        ..LockstepOptions::default()
    };
    let r = safe(name, &opts);
    assert_eq!(r.verdict, Verdict::Success, "{name}: {}", r.summary());
}

/// Runs `name` and asserts that it is safe: no contact, no phantom freespace.
fn safe(name: &str, opts: &LockstepOptions) -> freespace_tests::lockstep::LockstepResult {
    let root = workspace_root();
    let scenario = root.join(format!("config/scenarios/{name}.toml"));
    let r = run_lockstep(&root.join("config/freespace.toml"), &scenario, opts, |_| {})
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "{name}, command delay {} frame(s), latency {:?}: {}",
        opts.command_delay_frames,
        opts.latency,
        r.summary()
    );
    assert!(
        r.report.first_contact.is_none(),
        "{name}: contact {:?}",
        r.report.first_contact
    );
    assert_eq!(
        r.phantom_freespaces,
        0,
        "{name}: freespaces where the world has an obstacle:\n{}",
        r.phantoms.join("\n")
    );
    r
}

/// Scenarios that must be safe, whatever their verdict (printed): zero contact and no
/// phantom freespace, with one frame of command latency. Attributes before the list go on
/// every test of it (`#[ignore = "..."]`).
macro_rules! safe_tests {
    (@one [$(#[$attr:meta])*] $test:ident => $name:literal) => {
        #[test]
        $(#[$attr])*
        fn $test() {
            let opts = LockstepOptions {
                command_delay_frames: 1,
                ..LockstepOptions::default()
            };
            let r = safe($name, &opts);
            println!("{}: verdict {:?} (safe; the verdict is not asserted)", $name, r.verdict);
        }
    };
    (@list $attrs:tt $($test:ident => $name:literal,)*) => {
        $(safe_tests!(@one $attrs $test => $name);)*
    };
    ($(#[$attr:meta])* $($test:ident => $name:literal,)*) => {
        safe_tests!(@list [$(#[$attr])*] $($test => $name,)*);
    };
}

// The realistic variants of the thesis experiments: CI runs them in real time
// (`tests/tests/scenarios.rs`); here they are `#[ignore]`d.
safe_tests! {
    #[ignore = "the realistic thesis experiments: CI runs them in real time (scenarios.rs); cargo test -p freespace-tests --test lockstep -- --ignored realistic_exp"]
    realistic_exp4_1_is_safe => "realistic-exp4-1",
    realistic_exp4_2_is_safe => "realistic-exp4-2",
    realistic_exp4_3_is_safe => "realistic-exp4-3",
    realistic_exp4_4_is_safe => "realistic-exp4-4",
    realistic_exp5_1_is_safe => "realistic-exp5-1",
    realistic_exp5_2_is_safe => "realistic-exp5-2",
    realistic_exp5_3_is_safe => "realistic-exp5-3",
}

// The plain box in a corridor, which the chair does not yet get past: safe.
safe_tests! {
    plain_box_corridor_is_safe => "plain-box-corridor",
}

// Issue 19's new kinds the per-frame steering does not yet get through (a door off the
// line behind a wall turned 20 degrees, boxes staggered left and right, a corridor's
// 90-degree turn, a wall across the room at 50 degrees, a person walking toward the
// chair, a box beside the chair as it turns away): safe, whatever the verdict (printed).
safe_tests! {
    door_angled_is_safe => "door-angled",
    staggered_boxes_are_safe => "staggered-boxes",
    corner_turn_is_safe => "corner-turn",
    wall_oblique_is_safe => "wall-oblique",
    person_toward_is_safe => "person-toward",
    box_beside_turn_is_safe => "box-beside-turn",
}

/// The plain dead end under the drawn-latency model, two seeds: a standstill before the
/// wall at k_s or earlier every time.
#[test]
fn the_plain_dead_end_is_stopped_before_under_every_latency_seed() {
    for seed in 1..=2 {
        let opts = LockstepOptions {
            latency: Some(Latency {
                seed,
                min_ms: 40.0,
                max_ms: 65.0,
            }),
            ..LockstepOptions::default()
        };
        let r = safe("plain-dead-end", &opts);
        assert_eq!(r.verdict, Verdict::Success, "seed {seed}: {}", r.summary());
    }
}

macro_rules! scenario_tests {
    ($($test:ident => $name:literal,)*) => {
        $(
            mod $test {
                #[test]
                #[ignore = "the zero-latency variant: 22 more runs of 10-30 s each in the test build; cargo test -p freespace-tests --test lockstep -- --include-ignored"]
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
    plain_dead_end => "plain-dead-end",
    plain_dead_end_angled => "plain-dead-end-angled",
    plain_door => "plain-door",
    plain_door_dark => "plain-door-dark",
    plain_box_middle => "plain-box-middle",
    glossy_window => "glossy-window",
    dim_room => "dim-room",
    realistic_corridor => "realistic-corridor",
    table_across => "table-across",
}
