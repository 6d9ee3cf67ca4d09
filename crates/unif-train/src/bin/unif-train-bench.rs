//! Training-step benchmark: step time (forward + backward + Adam) and peak
//! resident memory at a given batch (default: the paper's 4 frames × 15 000
//! points = 5k surface + 5k near + 5k uniform, width 64).
//!
//! `cargo run --release -p unif-train --bin unif-train-bench -- [--device cpu|wgpu|cuda] [--frames 4] [--points 5000] [--steps 3] [--json out.json]`
//!
//! Each implementation of the part MLPs the device has is measured in one
//! run: on the CPU the fused op and the composite of burn ops (with the
//! ratio); on wgpu/cuda the composite (the fused op has a CPU kernel only,
//! see docs/training.md). `--mlp fused|composite` measures one.

use anyhow::Result;
use clap::{Parser, ValueEnum};
use unif_train::bench::{StepBench, StepTimes, peak_rss_mib, run_step_bench_on};
use unif_train::config::DeviceChoice;
use unif_train::device;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mlp {
    /// Every implementation the device has.
    All,
    Fused,
    Composite,
}

#[derive(Parser)]
struct Args {
    /// Compute device.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceChoice,
    /// Part-MLP implementation(s) to measure.
    #[arg(long, value_enum, default_value = "all")]
    mlp: Mlp,
    /// Frames per batch.
    #[arg(long, default_value_t = 4)]
    frames: usize,
    /// Surface points per frame (near and uniform use the same count).
    #[arg(long, default_value_t = 5000)]
    points: usize,
    /// Timed steps (after one warm-up step).
    #[arg(long, default_value_t = 3)]
    steps: usize,
    /// Hidden width of the part MLPs.
    #[arg(long, default_value_t = 64)]
    width: usize,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Only open the device, print what it is and exit (status 1 if it
    /// cannot be opened).
    #[arg(long)]
    probe: bool,
}

fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    unif_train::runtime::init_cpu_runtime();
    let opened = device::open(args.device)?;
    println!("device {}", opened.description);
    if opened.software_adapter {
        println!(
            "note: {} is a GPU API run on the CPU (e.g. Mesa's lavapipe): the figures below are correctness-grade, not a GPU's",
            device::device_name(args.device)
        );
    }
    if args.probe {
        return Ok(());
    }
    let b = StepBench {
        frames: args.frames,
        points: args.points,
        width: args.width,
        steps: args.steps.max(1),
    };
    // The fused op is a burn-flex kernel; GPU devices have the composite.
    let fused_here = args.device == DeviceChoice::Cpu;
    let mut kinds = Vec::new();
    if fused_here && args.mlp != Mlp::Composite {
        kinds.push(("fused", true));
    }
    if args.mlp != Mlp::Fused {
        kinds.push(("composite", false));
    }
    if kinds.is_empty() {
        anyhow::bail!(
            "--mlp fused: the fused part-MLP op has a CPU kernel only, not one for device '{}'",
            device::device_name(args.device)
        );
    }
    let mut results: Vec<(&str, StepTimes)> = Vec::new();
    for (name, fused) in kinds {
        let times = run_step_bench_on(&b, &opened.device, fused, |k, s| {
            println!("{name} step {k}: {s:.3} s")
        })?;
        println!(
            "{name}: batch {} frames × {} points (width {}): warm-up {:.3} s, median step {:.3} s, min {:.3} s",
            b.frames,
            3 * b.points,
            b.width,
            times.warmup,
            times.median(),
            times.min(),
        );
        results.push((name, times));
    }
    if let [(_, fused), (_, composite)] = results.as_slice() {
        println!(
            "composite / fused (median step): {:.2}×",
            composite.median() / fused.median()
        );
    }
    println!(
        "peak RSS {:.0} MiB, rayon threads {}",
        peak_rss_mib(),
        rayon::current_num_threads()
    );
    if let Some(path) = &args.json {
        let runs: Vec<serde_json::Value> = results
            .iter()
            .map(|(name, t)| {
                serde_json::json!({
                    "mlp": name,
                    "warmup_s": t.warmup,
                    "steps_s": t.steps,
                    "median_s": t.median(),
                    "min_s": t.min(),
                })
            })
            .collect();
        let doc = serde_json::json!({
            "device": opened.description,
            "frames": b.frames,
            "points_per_frame": 3 * b.points,
            "width": b.width,
            "runs": runs,
            "peak_rss_mib": peak_rss_mib(),
            "threads": rayon::current_num_threads(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}
