//! `scenario-lockstep`: one scenario's closed loop in one process, in simulated time
//! ([`freespace_tests::lockstep`]): the sim renders the pair from the chair's pose, the
//! matcher (or, with `--truth`, the renderer's ground-truth disparity) and the mapper build
//! the distance map, the head script goes through the head processor, the estimator
//! decides, and the actuator's safety gate and simulated drive move the chair through the
//! frame period at the actuator's loop rate. The same
//! libraries and config sections as the services, without processes, IPC or a clock: a
//! loaded machine makes it slower, not different, which is what judging the decisions
//! needs. The referee of `freespace run` gives the verdict; the exit code is 0 on success.
//! The real closed loop is `freespace run --scenario NAME` (tests/tests/scenarios.rs).
//!
//! Prints a line every half second (pose, decision) and the verdict with the smallest
//! footprint clearance.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use freespace_tests::lockstep::{
    parse_range_ms, parse_steering, run_lockstep, Latency, LockstepOptions,
};
use launcher::referee::Verdict;

#[derive(Debug, Parser)]
#[command(
    about = "Run one scenario's closed loop frame by frame in simulated time, judged by the referee",
    long_about = "Run one scenario's closed loop frame by frame in simulated time: renderer, \
matcher, mapper, head processor, estimator and the actuator's safety gate and simulated \
drive, the services' own \
libraries on the run config's sections, without processes or a clock. The referee of \
`freespace run` judges it; exit code 0 on success, 1 on failure, 2 on an error."
)]
struct Cli {
    /// The scenario file (config/scenarios/NAME.toml).
    #[arg(long)]
    scenario: PathBuf,
    /// The run config whose [capture.camera], [stereo], [mapping], [estimation],
    /// [actuation.gate] and [referee] sections are used.
    #[arg(long, default_value = "config/freespace.toml")]
    config: PathBuf,
    /// Simulated seconds at most (default: the scenario's time limit plus 1 s).
    #[arg(long)]
    seconds: Option<f64>,
    /// Frames per second.
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// Map the renderer's ground-truth disparity instead of the matcher's.
    #[arg(long)]
    truth: bool,
    /// Frames between a frame and the chair step that first applies its command (a
    /// model of the pipeline's latency; 0: the next frame period).
    #[arg(long, default_value_t = 0)]
    delay_frames: u32,
    /// The pipeline's latency drawn per frame, uniform between MIN and MAX ms (less than a
    /// frame period): the chair moves on under the previous command until each frame's
    /// decision, which sees the chair state of that moment (the real loop's timing;
    /// instead of --delay-frames).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_range_ms)]
    latency_ms: Option<(f64, f64)>,
    /// Seed of the latency draws (the same seed gives the same run).
    #[arg(long, default_value_t = 1)]
    latency_seed: u64,
    /// Keep running after the referee's verdict until --seconds.
    #[arg(long)]
    run_past_verdict: bool,
    /// Print the scan points nearer than 2.5 m whenever the chair stops for an obstacle,
    /// and the drop-off cells of every map.
    #[arg(long)]
    debug: bool,

    /// Write the estimator's fused local map as a PNG into this directory every
    /// --map-png-every-s seconds (map-TTT.TT.png: 8 m a side around the chair, +x right;
    /// free white, assumed free pale blue, unknown grey, obstacles black, steps down red,
    /// the chair's footprint green)
    #[arg(long, value_name = "DIR")]
    map_png: Option<std::path::PathBuf>,

    /// What steers the autonomous mode ("law" or "planner"), instead of the run config's
    /// [estimation.estimator] steering
    #[arg(long, value_parser = parse_steering)]
    steering: Option<estimation::Steering>,

    /// Seconds between two --map-png pictures
    #[arg(long, default_value_t = 1.0)]
    map_png_every_s: f64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let opts = LockstepOptions {
        fps: cli.fps,
        seconds: cli.seconds,
        truth: cli.truth,
        command_delay_frames: cli.delay_frames,
        run_past_verdict: cli.run_past_verdict,
        latency: cli.latency_ms.map(|(min_ms, max_ms)| Latency {
            seed: cli.latency_seed,
            min_ms,
            max_ms,
        }),
        steering: cli.steering,
    };
    let mut last_print = -1.0;
    let mut last_map_png = -1.0;
    if let Some(dir) = &cli.map_png {
        if let Err(e) = std::fs::create_dir_all(dir) {
            eprintln!("scenario-lockstep: cannot create {}: {e}", dir.display());
            return ExitCode::from(2);
        }
    }
    let result = run_lockstep(&cli.config, &cli.scenario, &opts, |f| {
        let (t, out, map) = (f.t_s, f.output, f.map);
        if cli.debug {
            let c = map.grid_cell_m;
            for r in 0..ipc_types::GRID_ROWS {
                for k in 0..ipc_types::GRID_COLS {
                    if map.grid[r * ipc_types::GRID_COLS + k] == ipc_types::cell::DROP_OFF {
                        let x = map.grid_origin_x_m + (r as f32 + 0.5) * c;
                        let y = map.grid_origin_y_m - (k as f32 + 0.5) * c;
                        println!("  t {t:.1} drop-off cell at base ({x:.2}, {y:+.2})");
                    }
                }
            }
            if matches!(out.reason, ipc_types::DriveReason::ObstacleTooClose)
                || out.speed_mps < 0.05
            {
                for (i, &r) in map.polar_range_m.iter().enumerate() {
                    if r.is_finite() && r < 2.5 {
                        let a = map.polar_start_rad + (i as f32 + 0.5) * map.polar_bin_rad;
                        println!(
                            "  t {t:.1} scan bin {i} angle {:+.1} deg range {r:.2}",
                            a.to_degrees()
                        );
                    }
                }
            }
        }
        if let Some(dir) = &cli.map_png {
            if t - last_map_png >= cli.map_png_every_s {
                last_map_png = t;
                let est = f.estimator;
                let fp = estimation::estimator::footprint_of(est.config());
                let side = estimation::local_map::SIDE_CELLS as u32;
                let px = est.local_map().picture_rgb(f.pose, &fp);
                let path = dir.join(format!("map-{:06.2}.png", t));
                match image::RgbImage::from_raw(side, side, px) {
                    Some(img) => {
                        let img = image::imageops::resize(
                            &img,
                            side * 4,
                            side * 4,
                            image::imageops::FilterType::Nearest,
                        );
                        if let Err(e) = img.save(&path) {
                            eprintln!("scenario-lockstep: cannot write {}: {e}", path.display());
                        }
                    }
                    None => eprintln!("scenario-lockstep: local map picture has the wrong size"),
                }
            }
        }
        if t - last_print >= 0.5 {
            last_print = t;
            println!(
                "{t:5.1} x {:+.2} y {:+.2} yaw {:+6.1} v {:+.2} | mode {:?} {:?} cmd {:+.2} {:+.2} p_user {:.2} p_pass {:.2} theta {:+.1} d_f {:.2} (path {:.2} safe {:.2}) W_d {:.2}{} tracks {} chosen {} | {:?}",
                f.pose.0,
                f.pose.1,
                f.pose.2.to_degrees(),
                f.speed_mps,
                out.mode,
                out.reason,
                out.speed_mps,
                out.yaw_rate_radps,
                out.p_user,
                out.p_pass,
                out.steering_rad.to_degrees(),
                out.free_distance_m,
                out.path.free_distance_m,
                out.path.safe_free_distance_m,
                out.dynamic.width_mean_m,
                if out.dynamic.passing { " passing" } else { "" },
                out.live_tracks,
                out.chosen.map_or("-".to_owned(), |e| format!(
                    "#{} ({:.2},{:+.2}) w {:.2} h {:.2} p {:.2}",
                    e.id, e.centre_x_m, e.centre_y_m, e.width_mean_m, e.height_mean_m, e.p_pass
                )),
                f.estimator.recovery().phase(),
            );
        }
    });
    match result {
        Ok(r) => {
            println!("summary: {}", r.summary());
            for p in &r.phantoms {
                println!("phantom freespace: {p}");
            }
            if r.verdict == Verdict::Success {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("scenario-lockstep: {e}");
            ExitCode::from(2)
        }
    }
}
