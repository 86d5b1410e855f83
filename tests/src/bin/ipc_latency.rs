//! `ipc-latency`: frame delivery latency through iceoryx2, beside a plain memcpy of the
//! same buffer, measured in the same run.
//!
//! The publisher (this process) loans a `Static` slice sample of the frame's exact size,
//! writes the frame into it in place (as capture does), stamps CLOCK_MONOTONIC right
//! before `send()`, and wakes the subscriber through an event. The subscriber is a second
//! process (this binary again, `subscribe` mode) that blocks on the event, receives the
//! sample, touches it, and records `now - stamp`. Between sends the publisher times a
//! `copy_from_slice` of the same number of bytes into a heap buffer: the cost a copying
//! transport pays per hop. Run it for the 640x480 stereo frame (1.84 MB) and for 1 kB:
//! zero-copy delivery must not grow with the payload.
//!
//! Output: one JSON line per size, and a markdown table on stderr.

use std::process::{Command, Stdio};
use std::time::Duration;

use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use ipc_types::Header;
use service_runtime::{iox2_config, monotonic_ns};

#[derive(Debug, Parser)]
#[command(about = "Zero-copy frame delivery latency vs memcpy, in one run")]
struct Cli {
    #[command(subcommand)]
    mode: Option<Mode>,
    /// Samples per payload size.
    #[arg(long, default_value_t = 300)]
    samples: usize,
    /// Publish rate, Hz.
    #[arg(long, default_value_t = 15.0)]
    rate_hz: f64,
    /// Payload sizes in bytes.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1_843_200usize, 1_024])]
    sizes: Vec<usize>,
}

#[derive(Debug, Subcommand)]
enum Mode {
    /// internal: the subscriber process
    Subscribe {
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        samples: usize,
    },
}

const SERVICE: &str = "freespace/bench/frame";

fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

type BenchTopic =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], Header>;

/// The node and the frame topic of one measurement, the same on both sides.
fn open_bench(prefix: &str) -> anyhow::Result<(Node<ipc::Service>, BenchTopic)> {
    let cfg = iox2_config(prefix)?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let svc = node
        .service_builder(&SERVICE.try_into()?)
        .publish_subscribe::<[u8]>()
        .user_header::<Header>()
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok((node, svc))
}

fn subscribe(prefix: &str, samples: usize) -> anyhow::Result<()> {
    let (node, svc) = open_bench(prefix)?;
    let sub = svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let ev = node
        .service_builder(&SERVICE.try_into()?)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let listener = ev
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    println!("ready");
    let mut got = 0;
    let mut checksum = 0u64;
    while got < samples {
        listener
            .timed_wait(|_| {}, Duration::from_secs(5))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        while let Some(sample) = sub.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
            let now = monotonic_ns();
            let stamp = sample.user_header().stamp_ns;
            // touch the first and last byte so the sample is really mapped and read
            let p = sample.payload();
            checksum = checksum.wrapping_add(u64::from(p[0]) + u64::from(p[p.len() - 1]));
            println!("{}", now.saturating_sub(stamp));
            got += 1;
        }
    }
    eprintln!("subscriber done (checksum {checksum})");
    Ok(())
}

struct Result1 {
    size: usize,
    ipc: Vec<u64>,
    memcpy: Vec<u64>,
}

fn publish(size: usize, samples: usize, rate_hz: f64) -> anyhow::Result<Result1> {
    let prefix = format!("fsbench{}x{}_", std::process::id(), size);
    let (node, svc) = open_bench(&prefix)?;
    let publisher = svc
        .publisher_builder()
        .initial_max_slice_len(size)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let ev = node
        .service_builder(&SERVICE.try_into()?)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let notifier = ev
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;

    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args([
            "subscribe",
            "--prefix",
            &prefix,
            "--samples",
            &samples.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stdout));
    match lines.next() {
        Some(Ok(l)) if l == "ready" => {}
        other => anyhow::bail!("subscriber did not start: {other:?}"),
    }
    // let the subscriber connect
    std::thread::sleep(Duration::from_millis(200));

    let source: Vec<u8> = (0..size).map(|i| (i * 31 % 251) as u8).collect();
    let mut heap = vec![0u8; size];
    let mut memcpy = Vec::with_capacity(samples);
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    for i in 0..samples {
        let mut sample = publisher
            .loan_slice_uninit(size)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        // in-place write, as the capture source does
        let sample_payload = sample.payload_mut();
        for (dst, &src) in sample_payload.iter_mut().zip(source.iter()) {
            dst.write(src);
        }
        // SAFETY: every byte was written just above.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = Header::new(i as u64, monotonic_ns(), 0);
        sample.send().map_err(|e| anyhow::anyhow!("{e:?}"))?;
        notifier.notify().map_err(|e| anyhow::anyhow!("{e:?}"))?;

        std::thread::sleep(period / 2);
        let t0 = monotonic_ns();
        heap.copy_from_slice(&source);
        std::hint::black_box(&heap);
        memcpy.push(monotonic_ns() - t0);
        std::thread::sleep(period / 2);
    }
    let mut ipc = Vec::with_capacity(samples);
    for line in lines.by_ref().take(samples) {
        ipc.push(line?.trim().parse::<u64>()?);
    }
    let _ = child.wait();
    drop(notifier);
    drop(ev);
    drop(publisher);
    drop(svc);
    drop(node);
    service_runtime::cleanup::remove_run_files(&prefix);
    Ok(Result1 { size, ipc, memcpy })
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Some(Mode::Subscribe { prefix, samples }) = &cli.mode {
        return subscribe(prefix, *samples);
    }
    let mut table = String::from(
        "| payload | zero-copy p50 | zero-copy p99 | zero-copy max | memcpy p50 | memcpy p99 | samples |\n|---|---|---|---|---|---|---|\n",
    );
    for &size in &cli.sizes {
        let mut r = publish(size, cli.samples, cli.rate_hz)?;
        r.ipc.sort_unstable();
        r.memcpy.sort_unstable();
        let us = |v: u64| v as f64 / 1000.0;
        println!(
            "{}",
            serde_json::json!({
                "payload_bytes": r.size,
                "ipc_p50_us": us(percentile(&r.ipc, 0.5)),
                "ipc_p99_us": us(percentile(&r.ipc, 0.99)),
                "ipc_max_us": us(*r.ipc.last().unwrap_or(&0)),
                "memcpy_p50_us": us(percentile(&r.memcpy, 0.5)),
                "memcpy_p99_us": us(percentile(&r.memcpy, 0.99)),
                "samples": r.ipc.len(),
            })
        );
        table.push_str(&format!(
            "| {} B | {:.1} µs | {:.1} µs | {:.1} µs | {:.1} µs | {:.1} µs | {} |\n",
            r.size,
            us(percentile(&r.ipc, 0.5)),
            us(percentile(&r.ipc, 0.99)),
            us(*r.ipc.last().unwrap_or(&0)),
            us(percentile(&r.memcpy, 0.5)),
            us(percentile(&r.memcpy, 0.99)),
            r.ipc.len()
        ));
    }
    eprintln!("{table}");
    Ok(())
}
