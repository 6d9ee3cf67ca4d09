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

/// The median of `values` (the mean of the two middle ones of an even
/// count; NaN when empty).
pub fn median(values: &[f64]) -> f64 {
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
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
        self.steps.iter().copied().fold(f64::NAN, f64::min)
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

/// Peak resident set size of this process in MiB (`VmHWM`; NaN where
/// `/proc` is unavailable).
pub fn peak_rss_mib() -> f64 {
    status_mib("VmHWM:")
}

/// Resident set size of this process now, MiB (`VmRSS`; NaN where `/proc`
/// is unavailable): what a later [`peak_rss_mib`] after
/// [`reset_peak_rss`] starts from.
pub fn rss_mib() -> f64 {
    status_mib("VmRSS:")
}

/// A `kB` field of `/proc/self/status`, in MiB.
fn status_mib(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with(field)).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// Resets the peak resident set size (`VmHWM`) to the current one, so that
/// [`peak_rss_mib`] measures what follows (Linux `clear_refs`; false where
/// that is unavailable).
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The CPU's model name (`/proc/cpuinfo`) with its family and model
/// numbers, and its logical CPU count.
pub fn cpu_model() -> (String, usize) {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    (cpu_model_of(&info), cpus)
}

/// The first processor's model name in `/proc/cpuinfo` text, then `(family
/// F, model M)` where both are given: virtual machines often name only
/// the brand ("AMD EPYC"), and the numbers tell a Zen 3 (family 25 model
/// 1) from a Zen 5 (family 26).
pub fn cpu_model_of(info: &str) -> String {
    let first = info.split("\n\n").next().unwrap_or("");
    let field = |key: &str| {
        first
            .lines()
            .filter_map(|l| l.split_once(':'))
            .find(|(k, _)| k.trim() == key)
            .map(|(_, v)| v.trim().to_owned())
    };
    let name =
        field("model name").unwrap_or_else(|| "unknown (no /proc/cpuinfo model name)".into());
    match (field("cpu family"), field("model")) {
        (Some(f), Some(m)) => format!("{name} (family {f}, model {m})"),
        _ => name,
    }
}

/// `n` (a multiple of 4, at least 4) integer additions, each depending on
/// the one before: one a cycle on x86-64 cores.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn dependent_adds(n: u64) {
    let (mut x, mut left) = (0u64, n.max(4) / 4 * 4);
    // SAFETY: register arithmetic and a backward branch only; `left` is a
    // positive multiple of 4, so the loop ends at zero.
    unsafe {
        std::arch::asm!(
            "2:",
            "add {x}, 1",
            "add {x}, 1",
            "add {x}, 1",
            "add {x}, 1",
            "sub {n}, 4",
            "jnz 2b",
            x = inout(reg) x,
            n = inout(reg) left,
            options(nomem, nostack),
        );
    }
    std::hint::black_box((x, left));
}

/// The clock this thread's core runs at now, GHz, from the time a chain of
/// dependent integer additions takes (the best of a few runs over about
/// `seconds` in all): figures of different runs and hosts compare only at
/// the same clock, and a shared host's clock changes during a session.
/// `None` off x86-64.
pub fn core_clock_ghz(seconds: f64) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let runs = 5;
        let mut n: u64 = 1 << 22;
        let mut best = 0.0f64;
        // Grow the chain until one run takes its share of `seconds`.
        loop {
            let t0 = std::time::Instant::now();
            dependent_adds(n);
            let s = t0.elapsed().as_secs_f64();
            if s >= seconds / runs as f64 || n >= 1 << 40 {
                best = best.max(n as f64 / s);
                break;
            }
            n *= 2;
        }
        for _ in 1..runs {
            let t0 = std::time::Instant::now();
            dependent_adds(n);
            best = best.max(n as f64 / t0.elapsed().as_secs_f64());
        }
        Some(best * 1e-9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = seconds;
        None
    }
}

/// Available memory (`MemAvailable` of `/proc/meminfo`), bytes; None
/// where unknown.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The 1-, 5- and 15-minute load averages (`/proc/loadavg`).
pub fn load_average() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// User + system CPU seconds of this process, all threads (`/proc/self/stat`
/// in USER_HZ = 100 ticks a second; NaN where unavailable).
pub fn process_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // Fields after the parenthesised command name; utime, stime are 14, 15.
            let rest = &s[s.rfind(')')? + 1..];
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[2.0, 1.0]), 1.5);
        assert_eq!(median(&[4.0, 1.0, 3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
