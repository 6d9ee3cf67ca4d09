//! The training-step benchmark shared by `unif-train-bench` and
//! `unif-eval bench --speed`: time forward + backward + Adam on a batch of
//! capsule-body frames (timing does not depend on the scans' content) and
//! read the peak resident memory.

use std::time::Instant;

use burn::tensor::Device;
use unif_core::{PartTable, Skeleton};
use unif_data::SamplingConfig;

use crate::config::{DataConfig, ModelConfig, RunConfig, ScheduleConfig, TrainConfig};
use crate::fused_kernel::{self, KernelStats};
use crate::losses::LossConfig;
use crate::toy::capsule_frames;
use crate::trainer::{TrainData, TrainError, Trainer};

/// The machine the figures come from and their statistics (the meshing
/// benchmarks share them): re-exported where the training benchmarks
/// always found them.
pub use unif_host::{
    available_memory, core_clock_ghz, cpu_model, cpu_model_of, load_average, load_average_text,
    median, peak_rss_mib, process_cpu_seconds, reset_peak_rss, rss_mib,
};

/// Batch shape of the benchmark (paper: 4 frames × 5000 of each point kind, width 64).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepBench {
    /// Frames per batch.
    pub frames: usize,
    /// Surface points per frame; near and uniform use the same count.
    pub points: usize,
    /// Hidden width of the part networks.
    pub width: usize,
    /// Timed steps after one warm-up step.
    pub steps: usize,
    /// APS through the fused op (`model.fused_aps`; CPU only) when the part
    /// MLPs are fused.
    pub fused_aps: bool,
    /// The soft union and the losses through the fused op
    /// (`model.fused_losses`; CPU only) when the part MLPs are fused.
    pub fused_losses: bool,
    /// The fused kernel backward's row skip
    /// (`model.fused_negligible_gradient`).
    pub negligible: f32,
}

impl StepBench {
    /// The training config the benchmark runs (`fused`: the fused ops),
    /// checked by [`TrainConfig::validate`] before a step runs.
    pub fn config(&self, fused: bool) -> TrainConfig {
        TrainConfig {
            data: DataConfig::Sequence {
                manifest: "bench".into(),
            },
            split: None,
            sampling: SamplingConfig {
                surface_points: self.points,
                near_points: self.points,
                uniform_points: self.points,
                ..Default::default()
            },
            model: ModelConfig {
                width: self.width,
                fused_mlp: fused,
                fused_aps: fused && self.fused_aps,
                fused_losses: fused && self.fused_losses,
                fused_negligible_gradient: self.negligible,
                ..Default::default()
            },
            loss: LossConfig::default(),
            schedule: ScheduleConfig {
                frames_per_batch: self.frames,
                ..Default::default()
            },
            run: RunConfig::default(),
        }
    }
}

impl Default for StepBench {
    fn default() -> Self {
        Self {
            frames: 4,
            points: 5000,
            width: 64,
            steps: 3,
            fused_aps: true,
            fused_losses: true,
            negligible: crate::fused_kernel::NEGLIGIBLE_GRADIENT,
        }
    }
}

/// Seconds of the warm-up and of each timed step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepTimes {
    /// Seconds of the warm-up step.
    pub warmup: f64,
    /// Seconds of each timed step.
    pub steps: Vec<f64>,
    /// The fused kernel's figures of each timed step (zero without it).
    pub kernel: Vec<KernelStats>,
    /// CPU seconds (user + system, all threads) of each timed step: on a
    /// machine shared with other work, CPU time / threads is what the step
    /// would take on idle cores (rayon's idle spinning included).
    pub cpu: Vec<f64>,
}

impl StepTimes {
    /// Median seconds of a timed step (NaN without steps).
    pub fn median(&self) -> f64 {
        median(&self.steps)
    }
    /// Median CPU seconds of a timed step.
    pub fn cpu_median(&self) -> f64 {
        median(&self.cpu)
    }
    /// Fastest timed step, seconds (NaN without steps).
    pub fn min(&self) -> f64 {
        unif_host::min(&self.steps)
    }
    /// Medians over the timed steps of the fused kernel's seconds
    /// (forward + backward) and of its matrix-product flops (which vary
    /// from step to step with the rows the kernel leaves out).
    pub fn kernel_median(&self) -> (f64, f64) {
        let s: Vec<f64> = self
            .kernel
            .iter()
            .map(|k| k.forward_seconds + k.backward_seconds)
            .collect();
        let flops: Vec<f64> = self.kernel.iter().map(|k| k.matmul_flops as f64).collect();
        (
            median(&s),
            if flops.is_empty() {
                0.0
            } else {
                median(&flops)
            },
        )
    }
    /// The fused kernel's achieved rate over the timed steps, flop/s: all
    /// their matrix-product flops over all their kernel seconds (a ratio of
    /// the two medians would mix different steps); 0 without steps.
    pub fn kernel_rate(&self) -> f64 {
        let (secs, flops) = self.kernel.iter().fold((0.0, 0.0), |(s, f), k| {
            (
                s + k.forward_seconds + k.backward_seconds,
                f + k.matmul_flops as f64,
            )
        });
        if secs > 0.0 { flops / secs } else { 0.0 }
    }
    /// Over the timed steps: (part × row) rows the kernel's backward was
    /// given, and those it skipped for a zero output gradient.
    pub fn backward_rows(&self) -> (u64, u64) {
        self.kernel.iter().fold((0, 0), |(a, b), k| {
            (a + k.backward_rows, b + k.skipped_rows)
        })
    }
    /// Over the timed steps: (part × row) union rows the kernel's forward
    /// was given ([`crate::fused_losses::UnionRows`]), and those whose
    /// reverse sweep it left out.
    pub fn union_rows(&self) -> (u64, u64) {
        self.kernel
            .iter()
            .fold((0, 0), |(a, b), k| (a + k.union_rows, b + k.union_skipped))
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
/// part MLPs as the fused op (`fused`: burn-flex, or the Cube backend when
/// built with `wgpu`/`cuda`) or as the composite
/// of burn ops. A step's time ends with the read of its loss terms (the one
/// readback of every step), so device work is included; the parameter
/// update's kernels are queued by then and finish within the next step.
pub fn run_step_bench_on(
    b: &StepBench,
    device: &Device,
    fused: bool,
    mut on_step: impl FnMut(usize, f64),
) -> Result<StepTimes, TrainError> {
    let cfg = b.config(fused);
    cfg.validate().map_err(TrainError::InvalidConfig)?;
    let skeleton = Skeleton::smpl_mean();
    let table = PartTable::smpl(&skeleton).expect("SMPL part table");
    let frames = capsule_frames(&skeleton, b.frames, 20_000, 1);
    let data = TrainData::new(skeleton, table, frames)?;
    let mut t = Trainer::new(cfg, data, device.clone().autodiff());
    let ids: Vec<usize> = (0..b.frames).collect();
    let start = Instant::now();
    t.train_step(0, &ids)?;
    let warmup = start.elapsed().as_secs_f64();
    let mut steps = Vec::with_capacity(b.steps);
    let mut kernel = Vec::with_capacity(b.steps);
    let mut cpu = Vec::with_capacity(b.steps);
    for k in 0..b.steps {
        fused_kernel::reset_kernel_stats();
        let cpu0 = process_cpu_seconds();
        let start = Instant::now();
        t.train_step(0, &ids)?;
        steps.push(start.elapsed().as_secs_f64());
        cpu.push(process_cpu_seconds() - cpu0);
        kernel.push(fused_kernel::kernel_stats());
        on_step(k, steps[k]);
    }
    Ok(StepTimes {
        warmup,
        steps,
        kernel,
        cpu,
    })
}
