//! Training-step benchmark: step time (forward + backward + Adam) and peak
//! resident memory at a given batch (default: the paper's 4 frames × 15 000
//! points = 5k surface + 5k near + 5k uniform, width 64).
//!
//! `cargo run --release -p unif-train --bin unif-train-bench -- [--frames 4] [--points 5000] [--steps 3]`

use std::time::Instant;

use anyhow::Result;
use burn::tensor::Device;
use clap::Parser;
use unif_core::{PartTable, Skeleton};
use unif_data::SamplingConfig;
use unif_train::config::{DataConfig, ModelConfig, RunConfig, ScheduleConfig, TrainConfig};
use unif_train::losses::LossConfig;
use unif_train::toy::capsule_frames;
use unif_train::trainer::{TrainData, Trainer};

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

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn main() -> Result<()> {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    unif_train::runtime::init_cpu_runtime();
    let skeleton = Skeleton::smpl_mean();
    let table = PartTable::smpl(&skeleton)?;
    let frames = capsule_frames(&skeleton, args.frames, 20_000, 1);
    let data = TrainData::new(skeleton, table, frames)?;
    let cfg = TrainConfig {
        data: DataConfig::Sequence {
            manifest: "bench".into(),
        },
        split: None,
        sampling: SamplingConfig {
            surface_points: args.points,
            near_points: args.points,
            uniform_points: args.points,
            ..Default::default()
        },
        model: ModelConfig {
            width: args.width,
            ..Default::default()
        },
        loss: LossConfig::default(),
        schedule: ScheduleConfig {
            frames_per_batch: args.frames,
            ..Default::default()
        },
        run: RunConfig::default(),
    };
    let mut t = Trainer::new(cfg, data, Device::flex().autodiff());
    let ids: Vec<usize> = (0..args.frames).collect();
    let start = Instant::now();
    t.train_step(0, &ids)?;
    println!("warm-up step: {:.2} s", start.elapsed().as_secs_f64());
    let mut times = Vec::new();
    for s in 0..args.steps {
        let start = Instant::now();
        let v = t.train_step(0, &ids)?;
        times.push(start.elapsed().as_secs_f64());
        println!("step {s}: {:.2} s (loss {:.4})", times[s], v[0]);
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "batch {} frames × {} points (width {}): median step {:.2} s, min {:.2} s, peak RSS {:.0} MiB, threads {}",
        args.frames,
        3 * args.points,
        args.width,
        times[times.len() / 2],
        times[0],
        peak_rss_mib(),
        rayon::current_num_threads()
    );
    Ok(())
}
