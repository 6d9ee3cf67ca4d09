//! Training-step benchmark: step time (forward + backward + Adam), the fused
//! kernel's matrix-product rate and peak resident memory at a given batch
//! (default: the paper's 4 frames × 15 000 points = 5k surface + 5k near +
//! 5k uniform, width 64).
//!
//! `cargo run --release -p unif-train --bin unif-train-bench -- [--device cpu|wgpu|cuda] [--mlp all|fused|composite] [--simd auto|all|portable|avx2|avx512] [--aps fused|composite|both] [--losses fused|composite|both] [--negligible default|0,…] [--rounds 1] [--cores N [--smt]] [--plain-malloc] [--frames 4] [--points 5000] [--steps 5] [--json out.json]`
//!
//! Each implementation of the part MLPs the device has is measured in one
//! run: the fused op (its CPU kernel on `cpu`, its CubeCL kernels on
//! `wgpu`/`cuda`) and the composite of burn ops (the reference), with the
//! ratio. `--mlp fused|composite` measures one. `--simd`
//! picks the fused kernel's instruction-set path(s): `auto` the best this
//! CPU has, `all` every one it has, one after the other in this run.
//! `--aps` picks how the fused runs on `cpu` evaluate APS: the fused op
//! (`crate::fused_aps`, default), the composite of burn ops, or `both`, one
//! after the other (the composite run is always composite throughout).
//! `--losses` does the same for the soft union and the losses
//! (`crate::fused_losses`); with `both` for both, every combination runs.
//! `--negligible` lists the fused kernel's row-skip fractions to run
//! (`model.fused_negligible_gradient`, the backward's rows and the
//! forward's sweeps at surface rows; `0` skips exactly zero rows and
//! weights only), and `--rounds N` runs the whole list N times, alternating, with
//! each run's minimum and the median of its medians at the end: on a
//! shared host, variants compare best within one process, round by round.
//!
//! `--cores N` pins the process to N of the machine's logical CPUs, each
//! on its own physical core (`--smt`: SMT siblings, as few cores as
//! possible), before any thread starts: "2 cores" of a large machine
//! measured the way a 2-core machine runs (`unif_train::cores`).
//!
//! Printed with the figures: the CPU model, the load average and the core
//! clock before and after (other processes on the machine slow the steps;
//! a shared host's clock changes), rayon threads,
//! and the machine's sgemm rate on the kernel's matrix shapes, measured in
//! this run with the `gemm` crate and with each path's micro-kernel, and
//! each path's activation rate on the kernel's blocks.

use anyhow::{Result, bail};
use clap::{Parser, ValueEnum};
use unif_train::bench::{
    StepBench, StepTimes, available_memory, core_clock_ghz, cpu_model, load_average,
    load_average_text, peak_rss_mib, reset_peak_rss, rss_mib, run_step_bench_on,
};
use unif_train::config::DeviceChoice;
use unif_train::cores;
use unif_train::device;
use unif_train::fused_kernel::{self, BLOCK_ROWS, SimdPath};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Variant {
    Fused,
    Composite,
    /// The fused op, then the composite.
    Both,
}

impl Variant {
    fn fused(self) -> Vec<bool> {
        match self {
            Variant::Fused => vec![true],
            Variant::Composite => vec![false],
            Variant::Both => vec![true, false],
        }
    }
}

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
    /// Fused-kernel path(s): auto, all, portable, avx2, avx512.
    #[arg(long, default_value = "auto")]
    simd: String,
    /// APS in the fused runs on `cpu`: fused op, composite, or both.
    #[arg(long, value_enum, default_value = "fused")]
    aps: Variant,
    /// Soft union and losses in the fused runs on `cpu`: fused op, composite, or both.
    #[arg(long, value_enum, default_value = "fused")]
    losses: Variant,
    /// The fused kernel backward's row-skip fraction(s), comma-separated:
    /// `default` (2⁻²⁴) or numbers in [0, 1) (0: exactly zero rows only).
    #[arg(long, default_value = "default")]
    negligible: String,
    /// Runs of the whole list of variants, alternating.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Frames per batch.
    #[arg(long, default_value_t = 4)]
    frames: usize,
    /// Surface points per frame (near and uniform use the same count).
    #[arg(long, default_value_t = 5000)]
    points: usize,
    /// Timed steps (after one warm-up step).
    #[arg(long, default_value_t = 5)]
    steps: usize,
    /// Hidden width of the part MLPs.
    #[arg(long, default_value_t = 64)]
    width: usize,
    /// Seconds spent measuring each sgemm rate and each activation rate (0: skip both).
    #[arg(long, default_value_t = 1.0)]
    sgemm_seconds: f64,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Run on this many logical CPUs only (pinned before any thread
    /// starts), each on its own physical core.
    #[arg(long)]
    cores: Option<usize>,
    /// With `--cores`: SMT siblings sharing as few physical cores as
    /// possible instead (a VM whose vCPUs are one core's hyperthreads).
    #[arg(long, requires = "cores")]
    smt: bool,
    /// Leave glibc's malloc as it is (freed memory unmapped or trimmed):
    /// the comparison for `unif_train::allocator`, run by run.
    #[arg(long)]
    plain_malloc: bool,
    /// Only open the device, print what it is and exit (status 1 if it
    /// cannot be opened).
    #[arg(long)]
    probe: bool,
}

/// A row-skip fraction as printed: `0`, or 2⁻²⁴ as `5.9604645e-8`.
fn fraction(n: f32) -> String {
    if n == 0.0 {
        "0".into()
    } else {
        format!("{n:e}")
    }
}

/// The fractions `--negligible` lists (their range is checked with the
/// rest of the config, `model.fused_negligible_gradient`).
fn negligible_list(arg: &str) -> Result<Vec<f32>> {
    arg.split(',')
        .map(|v| match v.trim() {
            "default" => Ok(fused_kernel::NEGLIGIBLE_GRADIENT),
            v => v.parse::<f32>().map_err(|_| {
                anyhow::anyhow!("--negligible {arg}: '{v}' is not `default` or a number")
            }),
        })
        .collect()
}

/// The paths `--simd` names, each checked against this CPU.
fn simd_paths(arg: &str) -> Result<Vec<SimdPath>> {
    match arg {
        "auto" => Ok(vec![SimdPath::detected()]),
        "all" => Ok(SimdPath::supported()),
        name => {
            let Some(p) = SimdPath::parse(name) else {
                bail!("--simd {name}: unknown path; expected auto, all, portable, avx2 or avx512")
            };
            if !p.is_supported() {
                // The error says what the path needs and what this CPU has.
                fused_kernel::force_simd_path(Some(p))?;
            }
            Ok(vec![p])
        }
    }
}

fn clock_string(ghz: Option<f64>) -> String {
    match ghz {
        Some(g) => format!(
            "{g:.2} GHz (a chain of dependent integer adds, one a cycle; a shared host's clock varies, so compare runs at the same clock)"
        ),
        None => "not measured on this architecture".into(),
    }
}

/// One variant measured (every round runs all of them).
#[derive(Clone)]
struct Setup {
    name: String,
    /// The fused op (else the composite).
    fused: bool,
    /// The fused kernel's path (CPU only).
    simd: Option<SimdPath>,
    /// APS through the fused op.
    fused_aps: bool,
    /// Union and losses through the fused op.
    fused_losses: bool,
    /// The kernel's row-skip fraction (`model.fused_negligible_gradient`:
    /// the backward's rows, the forward's union sweeps).
    negligible: f32,
}

struct Run {
    /// The setup's name, with the round when there are several.
    name: String,
    setup: Setup,
    round: usize,
    times: StepTimes,
    /// Peak RSS over the run, MiB: in one process it includes what the
    /// runs before left resident (the heap keeps freed memory), which
    /// `rss_start_mib` shows; the first run's is the clean figure.
    peak_rss_mib: f64,
    /// RSS when the run started, MiB.
    rss_start_mib: f64,
    load_after: Option<[f64; 3]>,
}

/// One setup over all its rounds.
struct Summary<'a> {
    setup: &'a Setup,
    rounds: usize,
    /// The fastest step of any round.
    min_s: f64,
    /// The median of the rounds' median steps (of an even count, the mean
    /// of the middle two).
    median_of_medians_s: f64,
    /// The largest of the rounds' peak RSS.
    peak_rss_mib: f64,
}

/// The CPUs `--cores` pinned the process to, and how many it had.
struct Pinned {
    cpus: Vec<cores::LogicalCpu>,
    spread: cores::Spread,
    of: usize,
    topology_known: bool,
}

impl Pinned {
    /// How the CPUs sit on physical cores, as printed and in the JSON.
    fn spread(&self) -> &'static str {
        if self.topology_known {
            self.spread.describe()
        } else {
            "unknown (this system gives no CPU topology)"
        }
    }
}

// Unsafe: the private XDG_RUNTIME_DIR is set before any thread exists.
#[allow(unsafe_code)]
fn main() -> Result<()> {
    // SAFETY: the first statement, so no other thread exists to read the
    // environment (wgpu's Vulkan instance would print libwayland's false
    // "XDG_RUNTIME_DIR is invalid" error without it; unif_host::runtime_dir).
    unsafe { unif_host::runtime_dir::ensure_xdg_runtime_dir() };
    let args = Args::parse();
    // First, while this is the only thread: every thread started later
    // (rayon's pool, burn's) inherits the affinity.
    let pinned = match args.cores {
        Some(n) => {
            let allowed = cores::allowed()?;
            let spread = if args.smt {
                cores::Spread::SharedCores
            } else {
                cores::Spread::DistinctCores
            };
            Some(Pinned {
                cpus: cores::pin(&allowed, n, spread)?,
                spread,
                of: allowed.cpus.len(),
                topology_known: allowed.topology_known,
            })
        }
        None => None,
    };
    // As unif-train does (and says so below, with the figures).
    let kept = !args.plain_malloc && unif_train::allocator::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    // FTZ/DAZ as in training (the training binary's opt-in).
    unif_train::runtime::with_flushed_subnormals(|| bench(args, kept, pinned))
}

fn bench(args: Args, kept_freed_memory: bool, pinned: Option<Pinned>) -> Result<()> {
    // Before opening a device, which can take seconds on a GPU.
    if args.steps == 0 {
        bail!("--steps 0: no step would be timed");
    }
    if args.rounds == 0 {
        bail!("--rounds 0: nothing would run");
    }
    // The JSON is written after every variant has run (minutes).
    if let Some(path) = &args.json {
        unif_data::output::check_output_file(path, "--json", &["json"])?;
    }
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
    let (cpu, logical) = cpu_model();
    let threads = rayon::current_num_threads();
    let load_before = load_average();
    println!("cpu {cpu}, {logical} logical CPUs, rayon threads {threads}");
    if let Some(p) = &pinned {
        let list = |v: Vec<String>| v.join(", ");
        let ids = list(p.cpus.iter().map(|c| c.id.to_string()).collect());
        let where_ = if p.topology_known {
            format!(
                ": physical cores {}",
                list(
                    cores::physical_cores(&p.cpus)
                        .iter()
                        .map(|(pkg, core)| format!("{core} (package {pkg})"))
                        .collect()
                )
            )
        } else {
            ", so whether they share physical cores (SMT siblings) is unknown".into()
        };
        println!(
            "pinned (--cores {}) to logical CPUs {ids} of the {} this process had, {}{where_}",
            p.cpus.len(),
            p.of,
            p.spread(),
        );
    }
    println!(
        "allocator: {}",
        if kept_freed_memory {
            "glibc malloc, freed memory kept for reuse (no mmap per block, no trimming; unif_train::allocator, as in training)"
        } else {
            "the system's, as it is (--plain-malloc, or not glibc)"
        }
    );
    println!(
        "load average before: {} — the machine may be shared; figures include that load",
        load_average_text()
    );
    let clock_before = core_clock_ghz(0.3);
    println!("core clock before: {}", clock_string(clock_before));
    let mut b = StepBench {
        frames: args.frames,
        points: args.points,
        width: args.width,
        steps: args.steps,
        fused_aps: true,
        fused_losses: true,
        negligible: fused_kernel::NEGLIGIBLE_GRADIENT,
    };
    let negligible = negligible_list(&args.negligible)?;
    // Bad sizes and fractions are refused here, before the sgemm figures,
    // by the checks a config file gets.
    if let Err(why) = b.config(true).validate() {
        bail!(
            "--frames {} --points {} --width {}: {why}",
            args.frames,
            args.points,
            args.width
        );
    }
    for &n in &negligible {
        b.negligible = n;
        if let Err(why) = b.config(true).validate() {
            bail!("--negligible {}: {why}", args.negligible);
        }
    }
    // The fused op's CPU kernel has SIMD paths; on a GPU device it is the
    // CubeCL kernels (`fused_cube`).
    let fused_here = args.device == DeviceChoice::Cpu;
    let paths = simd_paths(&args.simd)?;
    let default_n = fused_kernel::NEGLIGIBLE_GRADIENT;
    let unfused = |name: &str, fused: bool| Setup {
        name: name.into(),
        fused,
        simd: None,
        fused_aps: false,
        fused_losses: false,
        negligible: default_n,
    };
    let mut setups: Vec<Setup> = Vec::new();
    if !fused_here && args.mlp != Mlp::Composite {
        setups.push(unfused("fused[gpu]", true));
    }
    if fused_here && args.mlp != Mlp::Composite {
        println!(
            "fused kernel paths this CPU supports: {}; detected best: {}",
            SimdPath::supported()
                .iter()
                .map(|p| p.name())
                .collect::<Vec<_>>()
                .join(", "),
            SimdPath::detected()
        );
        for &p in &paths {
            for fa in args.aps.fused() {
                for fl in args.losses.fused() {
                    let aps = if fa { "" } else { "+composite-aps" };
                    let losses = if fl { "" } else { "+composite-losses" };
                    for &n in &negligible {
                        let skip = if negligible == [default_n] {
                            String::new()
                        } else {
                            format!("+negligible={}", fraction(n))
                        };
                        setups.push(Setup {
                            name: format!("fused[{p}]{aps}{losses}{skip}"),
                            fused: true,
                            simd: Some(p),
                            fused_aps: fa,
                            fused_losses: fl,
                            negligible: n,
                        });
                    }
                }
            }
        }
    }
    if args.mlp != Mlp::Fused {
        setups.push(unfused("composite", false));
        // burn's autodiff keeps the composite's every part value and
        // tangent in host memory: refuse a batch that cannot fit rather
        // than be killed by the kernel halfway.
        let excess = b.config(false).composite_exceeds(available_memory());
        if let (true, Some((need, have))) = (args.device == DeviceChoice::Cpu, excess) {
            bail!(
                "--mlp {}: the composite step at --frames {} --points {} --width {} needs \
                     about {need:.1} GiB (burn's autodiff keeps every part's values and \
                     tangents, about 0.48 MiB a point at width 64) and this machine has \
                     {have:.1} GiB available: measure the composite at fewer frames or points \
                     (e.g. --frames 1), or --mlp fused",
                args.mlp
                    .to_possible_value()
                    .map_or("?".into(), |v| v.get_name().to_string()),
                args.frames,
                args.points,
                args.width
            );
        }
    }
    // The machine's sgemm rate on the kernel's shapes, in this run.
    let mut sgemm: Vec<(SimdPath, f64)> = Vec::new();
    let mut activation: Vec<(SimdPath, f64)> = Vec::new();
    if fused_here && args.mlp != Mlp::Composite && args.sgemm_seconds > 0.0 {
        let mut measure: Vec<SimdPath> = vec![SimdPath::Portable];
        measure.extend(paths.iter().copied().filter(|&p| p != SimdPath::Portable));
        for p in measure {
            let rate = fused_kernel::matmul_rate(p, args.width, args.sgemm_seconds);
            let what = if p == SimdPath::Portable {
                "gemm crate (the portable path's matmul)".to_owned()
            } else {
                format!("{p} micro-kernel")
            };
            println!(
                "sgemm {what}: {rate:.1} GFLOP/s on {BLOCK_ROWS}×{w}×{w} products, {threads} threads",
                w = args.width
            );
            sgemm.push((p, rate));
        }
        // And each path's activation rate (the step's other large cost
        // after the products).
        for &p in &paths {
            let rate = fused_kernel::activation_rate(p, args.width, args.sgemm_seconds);
            println!(
                "activation {p}: {rate:.2} G elements/s on {BLOCK_ROWS}×{w} blocks, {threads} threads ({:.3} ns an element on one thread)",
                threads as f64 / rate,
                w = args.width
            );
            activation.push((p, rate));
        }
    }
    let mut runs: Vec<Run> = Vec::new();
    let rounds = (1..=args.rounds).flat_map(|r| setups.iter().map(move |s| (r, s.clone())));
    for (round, setup) in rounds {
        let Setup {
            fused,
            simd,
            fused_aps,
            fused_losses,
            negligible: n,
            ..
        } = setup;
        if let Some(p) = simd {
            fused_kernel::force_simd_path(Some(p))?;
        }
        b.fused_aps = fused_aps;
        b.fused_losses = fused_losses;
        b.negligible = n;
        let name = if args.rounds > 1 {
            format!("{} (round {round})", setup.name)
        } else {
            setup.name.clone()
        };
        let how = |f: bool| if f { "fused op" } else { "composite" };
        println!(
            "{name}: part MLPs {}, APS {}, union and losses {}",
            how(fused),
            how(fused_aps),
            how(fused_losses)
        );
        let rss_start = rss_mib();
        reset_peak_rss();
        let times = run_step_bench_on(&b, &opened.device, fused, |k, s| {
            println!("{name} step {k}: {s:.3} s")
        })?;
        let peak = peak_rss_mib();
        println!(
            "{name}: batch {} frames × {} points (width {}): warm-up {:.3} s, min step {:.3} s, median {:.3} s over {} steps; peak RSS {peak:.0} MiB ({rss_start:.0} MiB resident at the run's start{})",
            b.frames,
            3 * b.points,
            b.width,
            times.warmup,
            times.min(),
            times.median(),
            times.steps.len(),
            if runs.is_empty() {
                ""
            } else {
                ", some of it kept from the runs before"
            },
        );
        println!(
            "{name}: CPU time per step (median, all threads) {:.3} s = {:.3} s on {threads} idle cores",
            times.cpu_median(),
            times.cpu_median() / threads as f64
        );
        if simd.is_some() {
            let (secs, flops) = times.kernel_median();
            let rate = times.kernel_rate() * 1e-9;
            let gemm = sgemm
                .iter()
                .find(|(p, _)| *p == SimdPath::Portable)
                .map_or("—".to_owned(), |(_, r)| format!("{r:.1}"));
            let own = sgemm
                .iter()
                .find(|(p, _)| Some(*p) == simd)
                .map_or("—".to_owned(), |(_, r)| format!("{r:.1}"));
            println!(
                "{name}: fused kernel {secs:.3} s a step (median; forward + backward), {:.1} GFLOP of matrix products (median): {rate:.1} GFLOP/s achieved over the timed steps (sgemm on its shapes: {})",
                flops * 1e-9,
                if simd == Some(SimdPath::Portable) {
                    format!("{gemm} gemm crate, which this path uses")
                } else {
                    format!("{own} this path's micro-kernel, {gemm} gemm crate")
                }
            );
            let (rows, skipped) = times.backward_rows();
            println!(
                "{name}: the kernel's backward skipped {:.1} % of its part rows (output gradient zero or at most {} of the part's largest in every component: parts far from a surface point, padding limit points)",
                100.0 * skipped as f64 / rows.max(1) as f64,
                fraction(n)
            );
            let (union, left_out) = times.union_rows();
            let all = rows.max(1) as f64;
            println!(
                "{name}: the kernel's forward left out the reverse sweep at {:.1} % of its part rows ({:.1} % of the surface rows', whose ∂f/∂x̄ only the union reads: parts whose share of ∇F is negligible)",
                100.0 * left_out as f64 / all,
                100.0 * left_out as f64 / union.max(1) as f64,
            );
        }
        let load_after = load_average();
        println!("load average after {name}: {}", load_average_text());
        runs.push(Run {
            name,
            setup,
            round,
            times,
            peak_rss_mib: peak,
            rss_start_mib: rss_start,
            load_after,
        });
    }
    let clock_after = core_clock_ghz(0.3);
    println!("core clock after: {}", clock_string(clock_after));
    // Each setup over its rounds (printed when there are several; always
    // in the JSON): the fastest step, and the median of the rounds'
    // medians.
    let summaries: Vec<Summary> = setups
        .iter()
        .enumerate()
        .map(|(k, setup)| {
            let mine: Vec<&Run> = runs.iter().skip(k).step_by(setups.len()).collect();
            let medians: Vec<f64> = mine.iter().map(|r| r.times.median()).collect();
            let min = mine
                .iter()
                .map(|r| r.times.min())
                .fold(f64::INFINITY, f64::min);
            Summary {
                setup,
                rounds: mine.len(),
                min_s: min,
                median_of_medians_s: unif_train::bench::median(&medians),
                peak_rss_mib: mine.iter().map(|r| r.peak_rss_mib).fold(0.0, f64::max),
            }
        })
        .collect();
    if args.rounds > 1 {
        println!("over {} alternating rounds:", args.rounds);
        for s in &summaries {
            println!(
                "{}: min step {:.3} s, median of the rounds' medians {:.3} s",
                s.setup.name, s.min_s, s.median_of_medians_s
            );
        }
    }
    // Ratios between setups, each over all its rounds (the median of the
    // rounds' medians; with one round, the median step).
    let what = if args.rounds > 1 {
        "median of the rounds' medians"
    } else {
        "median step"
    };
    let fused_setups: Vec<&Summary> = summaries.iter().filter(|s| s.setup.fused).collect();
    if let Some(c) = summaries.iter().find(|s| !s.setup.fused) {
        let software = if opened.software_adapter {
            " (software adapter: correctness-grade)"
        } else {
            ""
        };
        for f in &fused_setups {
            println!(
                "{} / {} ({what}) on {}: {:.2}×{software}",
                c.setup.name,
                f.setup.name,
                device::device_name(args.device),
                c.median_of_medians_s / f.median_of_medians_s
            );
        }
    }
    if let [first, rest @ ..] = fused_setups.as_slice() {
        for s in rest {
            println!(
                "{} / {} ({what}): {:.2}×",
                first.setup.name,
                s.setup.name,
                first.median_of_medians_s / s.median_of_medians_s
            );
        }
    }
    if let Some(path) = &args.json {
        let out: Vec<serde_json::Value> = runs
            .iter()
            .map(|r| {
                let (ks, kf) = r.times.kernel_median();
                let (rows, skipped) = r.times.backward_rows();
                let (union, left_out) = r.times.union_rows();
                serde_json::json!({
                    "mlp": r.name,
                    "fused": r.setup.fused,
                    "fused_aps": r.setup.fused_aps,
                    "fused_losses": r.setup.fused_losses,
                    "negligible_gradient": r.setup.negligible,
                    "round": r.round,
                    "simd": r.setup.simd.map(|p| p.name()),
                    "warmup_s": r.times.warmup,
                    "steps_s": r.times.steps,
                    "median_s": r.times.median(),
                    "min_s": r.times.min(),
                    "cpu_s": r.times.cpu,
                    "kernel_median_s": ks,
                    "kernel_matmul_gflop": kf * 1e-9,
                    "kernel_gflop_per_s": r.times.kernel_rate() * 1e-9,
                    "backward_rows_skipped_fraction": skipped as f64 / rows.max(1) as f64,
                    "forward_sweeps_left_out_fraction": left_out as f64 / rows.max(1) as f64,
                    "forward_union_rows_fraction": union as f64 / rows.max(1) as f64,
                    "peak_rss_mib": r.peak_rss_mib,
                    "rss_start_mib": r.rss_start_mib,
                    "load_average_after": r.load_after,
                })
            })
            .collect();
        let doc = serde_json::json!({
            "device": opened.description,
            "software_adapter": opened.software_adapter,
            "cpu": cpu,
            "logical_cpus": logical,
            "allocator_keeps_freed_memory": kept_freed_memory,
            "threads": threads,
            "pinned_cpus": pinned.as_ref().map(|p| p.cpus.iter().map(|c| serde_json::json!({"cpu": c.id, "package": c.package, "core": c.core})).collect::<Vec<_>>()),
            "pinned_spread": pinned.as_ref().map(Pinned::spread),
            "logical_cpus_before_pinning": pinned.as_ref().map(|p| p.of),
            "load_average_before": load_before,
            "core_clock_ghz_before": clock_before,
            "core_clock_ghz_after": clock_after,
            "frames": b.frames,
            "points_per_frame": 3 * b.points,
            "width": b.width,
            "sgemm_gflops": sgemm.iter().map(|(p, r)| serde_json::json!({"path": p.name(), "gflops": r})).collect::<Vec<_>>(),
            "activation_gelements_per_s": activation.iter().map(|(p, r)| serde_json::json!({"path": p.name(), "gelements_per_s": r})).collect::<Vec<_>>(),
            "runs": out,
            "setups": summaries.iter().map(|s| serde_json::json!({
                "mlp": s.setup.name,
                "simd": s.setup.simd.map(|p| p.name()),
                "rounds": s.rounds,
                "min_s": s.min_s,
                "median_of_medians_s": s.median_of_medians_s,
                "peak_rss_mib": s.peak_rss_mib,
            })).collect::<Vec<_>>(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}
