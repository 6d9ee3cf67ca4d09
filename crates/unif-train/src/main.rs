//! `unif-train <config.toml>`: trains a UNIF model, with a progress bar,
//! a per-epoch CSV log, atomic checkpoints (resumed automatically) and the
//! exported `.unif` model in the run folder.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use unif_train::config::{ConfigError, DeviceChoice, TrainConfig};
use unif_train::losses::TERM_NAMES;
use unif_train::trainer::Trainer;

#[derive(Parser)]
#[command(version, about = "Train a UNIF avatar from a scan sequence")]
struct Args {
    /// Training configuration (TOML).
    config: PathBuf,
    /// Compute device (overrides `run.device`).
    #[arg(long, value_enum)]
    device: Option<DeviceChoice>,
    /// Ignore an existing checkpoint and start over.
    #[arg(long)]
    fresh: bool,
    /// Resume even though the training config (learning rate, losses,
    /// data, ...) differs from the checkpoint's; the differences are listed.
    /// A different model or seed is never resumed.
    #[arg(long, conflicts_with = "fresh")]
    allow_config_change: bool,
    /// Override `schedule.epochs`.
    #[arg(long)]
    epochs: Option<usize>,
    /// Override `run.out_dir`.
    #[arg(long)]
    out_dir: Option<PathBuf>,
}

/// Trains as `args` and the config (`loaded`, read once in `main`) say.
fn run(args: Args, loaded: Result<TrainConfig, ConfigError>) -> Result<()> {
    let mut cfg = loaded?;
    if let Some(e) = args.epochs {
        cfg.schedule.epochs = e;
    }
    if let Some(d) = args.out_dir {
        cfg.run.out_dir = std::env::current_dir()?.join(d);
    }
    if let Some(d) = args.device {
        cfg.run.device = d;
    }
    // The overrides are options too.
    cfg.validate().map_err(|m| {
        anyhow::anyhow!(
            "{} with the command-line overrides: {m}",
            args.config.display()
        )
    })?;
    // Open the device before anything is written: a missing feature, adapter
    // or driver is an error naming the device, not a panic mid-run.
    let opened = unif_train::device::open(cfg.run.device)?;
    // The composite of burn ops keeps every part's values and tangents in
    // host memory: a batch that cannot fit is refused before anything is
    // written, not killed by the kernel halfway through an epoch.
    if unif_train::device::is_cpu(&opened.device)
        && !cfg.model.fused_mlp
        && let Some((need, have)) = cfg.composite_exceeds(unif_train::bench::available_memory())
    {
        let s = &cfg.sampling;
        anyhow::bail!(
            "{}: model.fused_mlp = false trains through the composite of burn ops, which at \
                 {} frames a batch × {} points a frame (width {}) needs about {need:.1} GiB \
                 (about 0.48 MiB a point at width 64), and this machine has {have:.1} GiB \
                 available: set model.fused_mlp = true (the fused CPU op, about 260 MiB at the \
                 paper batch), or lower schedule.frames_per_batch or the sampling's point counts",
            args.config.display(),
            cfg.schedule.frames_per_batch,
            s.surface_points + s.near_points + s.uniform_points,
            cfg.model.width
        );
    }
    if cfg.run.out_dir.exists() && !cfg.run.out_dir.is_dir() {
        anyhow::bail!(
            "{}: run.out_dir {} is a file, not a folder (the run's files go in a folder)",
            args.config.display(),
            cfg.run.out_dir.display()
        );
    }
    // The data before the folder: a manifest or scan that does not load
    // leaves no run folder behind (it left one holding only run.lock).
    let loaded = unif_train::data::load(&cfg)?;
    let data = loaded.train_data()?;
    std::fs::create_dir_all(&cfg.run.out_dir)
        .with_context(|| format!("creating run folder {}", cfg.run.out_dir.display()))?;
    // One run per folder: taken before anything in it is written.
    let _lock = unif_train::run_dir::RunLock::acquire(&cfg.run.out_dir)?;
    // Absolute and without `..`, so the paths printed at the end are clean.
    cfg.run.out_dir = cfg.run.out_dir.canonicalize()?;
    let out = cfg.run.out_dir.clone();
    let config_path = out.join("config.toml");
    let csv = out.join("log.csv");
    let ckpt = Trainer::checkpoint_path(&out);
    let model_path = out.join(format!("{}.unif", cfg.run.name));
    // The config in the run folder as its config.toml: the run rewrites
    // that file as resolved, so a hand-written one would lose its comments
    // and relative paths. Running a saved (resolved) one again is fine.
    if unif_data::output::same_file(&config_path, &args.config)
        && std::fs::read_to_string(&config_path).ok() != Some(toml::to_string(&cfg)?)
    {
        anyhow::bail!(
            "{}: the config is the run folder's config.toml, which the run rewrites as resolved \
             (its comments and relative paths would be lost): keep the config outside \
             run.out_dir",
            args.config.display()
        );
    }
    // What the run writes after training must take a file: found now, not
    // after hours (a FIFO as log.csv hung, a folder failed at the end).
    unif_train::log::existing_rows(&csv).with_context(|| format!("checking {}", csv.display()))?;
    for p in [&model_path, &ckpt] {
        if std::fs::metadata(p).is_ok_and(|m| !m.is_file()) {
            anyhow::bail!(
                "{}: exists and is not a regular file, so the run cannot write it",
                p.display()
            );
        }
    }
    // Only this run's own temporaries: a user's `*.tmp` in the folder stays.
    for p in unif_train::run_dir::remove_stale_temp_files(
        &out,
        &[&config_path, &csv, &ckpt, &model_path],
    )? {
        eprintln!("removed {} (left by an earlier run)", p.display());
    }

    eprintln!(
        "data: {} ({} frames, {} for training); device {}",
        loaded.sequence.manifest_path.display(),
        loaded.sequence.frames.len(),
        data.frames.len(),
        opened.description
    );
    let mut trainer = Trainer::new(cfg.clone(), data, opened.device.autodiff());
    trainer.device_description = opened.description.clone();
    if ckpt.exists() && !args.fresh {
        let report = trainer
            .resume_with(&ckpt, args.allow_config_change)
            .with_context(|| format!("resuming from {}", ckpt.display()))?;
        for w in &report.warnings {
            eprintln!("warning: {w}");
        }
        for c in &report.changed {
            eprintln!("note: resuming with a changed option: {c}");
        }
        eprintln!("resumed from {} at epoch {}", ckpt.display(), trainer.epoch);
    }
    let epochs = cfg.schedule.epochs;
    if trainer.epoch > epochs {
        anyhow::bail!(
            "{} is at epoch {}, past schedule.epochs = {epochs}{}: there is nothing to train and \
             the model would not be the one asked for; raise the epochs to continue, or use \
             --fresh to train {epochs} epochs from the start",
            ckpt.display(),
            trainer.epoch,
            if args.epochs.is_some() {
                " (--epochs)"
            } else {
                ""
            },
        );
    }
    // Written once the run is sure to go ahead: a refused resume leaves
    // the folder's config.toml describing its checkpoint.
    let config_text = toml::to_string(&cfg)?;
    unif_train::run_dir::atomic_write(&config_path, |w| w.write_all(config_text.as_bytes()))
        .with_context(|| format!("saving {}", config_path.display()))?;
    let steps = trainer.steps_per_epoch();
    let bar = ProgressBar::new((epochs * steps) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] epoch {prefix} ETA {eta} {msg}",
        )?
        .progress_chars("=> "),
    );
    bar.set_position((trainer.epoch * steps) as u64);
    while trainer.epoch < epochs {
        let e = trainer.epoch;
        bar.set_prefix(format!("{}/{}", e + 1, epochs));
        let row = trainer
            .run_epoch(|_, v| {
                bar.inc(1);
                bar.set_message(format!(
                    "loss {:.4} recon {:.4} lim {:.4}",
                    v[0], v[1], v[5]
                ));
            })
            .inspect_err(|_| bar.abandon())?
            .clone();
        if let Some(b) = unif_train::log::write_csv(&csv, &trainer.log)
            .with_context(|| format!("writing {}", csv.display()))?
        {
            eprintln!(
                "note: {} held more epochs than this run has; kept as {}",
                csv.display(),
                b.display()
            );
        }
        if (e + 1).is_multiple_of(cfg.run.checkpoint_every) || e + 1 == epochs {
            trainer
                .save_checkpoint(&ckpt)
                .with_context(|| format!("writing {}", ckpt.display()))?;
        }
        tracing::debug!(epoch = row.epoch, total = row.terms[0]);
    }
    bar.finish();
    trainer
        .write_model(&model_path)
        .with_context(|| format!("writing {}", model_path.display()))?;
    let first = trainer
        .log
        .first()
        .map(|r| r.terms.clone())
        .unwrap_or_default();
    let last = trainer
        .log
        .last()
        .map(|r| r.terms.clone())
        .unwrap_or_default();
    println!("trained {} epochs ({} steps)", trainer.epoch, trainer.step);
    for (k, name) in TERM_NAMES.iter().enumerate() {
        if let (Some(a), Some(b)) = (first.get(k), last.get(k)) {
            println!("  {name:<16} first epoch {a:>10.5}   last epoch {b:>10.5}");
        }
    }
    let exported = trainer.export();
    let agreement: Vec<f32> = trainer
        .data
        .frames
        .iter()
        .take(4)
        .map(|f| unif_train::partition::nearest_bone_agreement(&exported, f, 1500))
        .collect();
    let mean = agreement.iter().sum::<f32>() / agreement.len().max(1) as f32;
    println!(
        "part labels agreeing with the nearest bone on training scans: {:.1} % (random ≈ 5 %)",
        100.0 * mean
    );
    println!("model: {}", model_path.display());
    if trainer.log.is_empty() {
        println!("log:   none (no epoch trained: the model is the initialisation)");
    } else {
        println!("log:   {}", csv.display());
    }
    Ok(())
}

// Unsafe: the private XDG_RUNTIME_DIR is set before any thread exists.
#[allow(unsafe_code)]
fn main() -> ExitCode {
    let args = Args::parse();
    // Read here, before any thread, to know the device (a config that does
    // not load says so in `run`).
    let loaded = TrainConfig::load(&args.config);
    let device = args
        .device
        .or_else(|| loaded.as_ref().ok().map(|c| c.run.device));
    // A wgpu run's Vulkan instance would print libwayland's false
    // "XDG_RUNTIME_DIR is invalid" error on a headless host
    // (unif_host::runtime_dir). Only for wgpu: on the CPU no Vulkan device
    // opens, and the tests see one opened by mistake by that error.
    if device == Some(DeviceChoice::Wgpu) {
        // SAFETY: no other thread exists yet (only parsing has run), so
        // no one reads the environment concurrently.
        unsafe { unif_host::runtime_dir::ensure_xdg_runtime_dir() };
    }
    // Before any thread: a resume's optimizer state is loaded on the CPU,
    // not on a GPU the run does not use (unif_train::device).
    unif_train::device::cpu_as_burn_default_device();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    // Freed step buffers stay in malloc's heap for the next step instead of
    // being unmapped and page-faulted in again (unif_train::allocator).
    unif_train::allocator::keep_freed_memory();
    // FTZ/DAZ for the whole training run (this binary's explicit opt-in;
    // see unif_train::runtime), undone when it ends.
    match unif_train::runtime::with_flushed_subnormals(|| run(args, loaded)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", unif_core::report::error_report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
