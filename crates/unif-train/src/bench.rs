//! The training-step benchmark shared by `unif-train-bench` and
//! `unif-eval bench --speed`: time forward + backward + Adam on a batch of
//! capsule-body frames (timing does not depend on the scans' content) and
//! read the peak resident memory.

use std::time::Instant;

use burn::tensor::Device;
use unif_core::{PartTable, Skeleton};
use unif_data::SamplingConfig;

use crate::config::{DataConfig, ModelConfig, RunConfig, ScheduleConfig, TrainConfig};
use crate::losses::LossConfig;
use crate::toy::capsule_frames;
use crate::trainer::{TrainData, TrainError, Trainer};

/// Batch shape of the benchmark (paper: 4 frames × 5000 of each point kind, width 64).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepBench {
    pub frames: usize,
    /// Surface points per frame; near and uniform use the same count.
    pub points: usize,
    pub width: usize,
    /// Timed steps after one warm-up step.
    pub steps: usize,
}

impl Default for StepBench {
    fn default() -> Self {
        Self {
            frames: 4,
            points: 5000,
            width: 64,
            steps: 3,
        }
    }
}

/// Seconds of the warm-up and of each timed step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepTimes {
    pub warmup: f64,
    pub steps: Vec<f64>,
}

impl StepTimes {
    pub fn median(&self) -> f64 {
        let mut s = self.steps.clone();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
    }
    pub fn min(&self) -> f64 {
        self.steps.iter().copied().fold(f64::NAN, f64::min)
    }
}

/// Runs the benchmark on the CPU with the fused op; `on_step(k, seconds)`
/// after each timed step.
pub fn run_step_bench(
    b: &StepBench,
    on_step: impl FnMut(usize, f64),
) -> Result<StepTimes, TrainError> {
    run_step_bench_on(b, &Device::flex(), true, on_step)
}

/// Runs the benchmark on `device` (without autodiff; it is added here), the
/// part MLPs as the fused op (`fused`; burn-flex only) or as the composite
/// of burn ops. A step's time ends with the read of its loss terms (the one
/// readback of every step), so device work is included; the parameter
/// update's kernels are queued by then and finish within the next step.
pub fn run_step_bench_on(
    b: &StepBench,
    device: &Device,
    fused: bool,
    mut on_step: impl FnMut(usize, f64),
) -> Result<StepTimes, TrainError> {
    let skeleton = Skeleton::smpl_mean();
    let table = PartTable::smpl(&skeleton).expect("SMPL part table");
    let frames = capsule_frames(&skeleton, b.frames, 20_000, 1);
    let data = TrainData::new(skeleton, table, frames)?;
    let cfg = TrainConfig {
        data: DataConfig::Sequence {
            manifest: "bench".into(),
        },
        split: None,
        sampling: SamplingConfig {
            surface_points: b.points,
            near_points: b.points,
            uniform_points: b.points,
            ..Default::default()
        },
        model: ModelConfig {
            width: b.width,
            fused_mlp: fused,
            ..Default::default()
        },
        loss: LossConfig::default(),
        schedule: ScheduleConfig {
            frames_per_batch: b.frames,
            ..Default::default()
        },
        run: RunConfig::default(),
    };
    let mut t = Trainer::new(cfg, data, device.clone().autodiff());
    let ids: Vec<usize> = (0..b.frames).collect();
    let start = Instant::now();
    t.train_step(0, &ids)?;
    let warmup = start.elapsed().as_secs_f64();
    let mut steps = Vec::with_capacity(b.steps);
    for k in 0..b.steps {
        let start = Instant::now();
        t.train_step(0, &ids)?;
        steps.push(start.elapsed().as_secs_f64());
        on_step(k, steps[k]);
    }
    Ok(StepTimes { warmup, steps })
}

/// Peak resident set size of this process in MiB (`VmHWM`; NaN where
/// `/proc` is unavailable).
pub fn peak_rss_mib() -> f64 {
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
