//! Training-step benchmark: step time (forward + backward + Adam) and peak
//! resident memory at a given batch (default: the paper's 4 frames × 15 000
//! points = 5k surface + 5k near + 5k uniform, width 64).
//!
//! `cargo run --release -p unif-train --bin unif-train-bench -- [--frames 4] [--points 5000] [--steps 3]`

use anyhow::Result;
use clap::Parser;
use unif_train::bench::{StepBench, peak_rss_mib, run_step_bench};

#[derive(Parser)]
struct Args {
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
}

fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    unif_train::runtime::init_cpu_runtime();
    let b = StepBench {
        frames: args.frames,
        points: args.points,
        width: args.width,
        steps: args.steps.max(1),
    };
    let times = run_step_bench(&b, |k, s| println!("step {k}: {s:.2} s"))?;
    println!("warm-up step: {:.2} s", times.warmup);
    println!(
        "batch {} frames × {} points (width {}): median step {:.2} s, min {:.2} s, peak RSS {:.0} MiB, threads {}",
        b.frames,
        3 * b.points,
        b.width,
        times.median(),
        times.min(),
        peak_rss_mib(),
        rayon::current_num_threads()
    );
    Ok(())
}
