//! `unif-eval`: evaluate a trained model on a split (`eval`), run the
//! Table-1 benchmark (`bench --budget quick|paper`) or the speed benchmark
//! (`bench --speed`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use unif_eval::bench::{BenchBudget, SpeedConfig, run_benchmark, run_speed};
use unif_eval::curve::{CurveConfig, run_curve};
use unif_eval::evaluate::{
    EvalConfig, TrainedOn, evaluate_split, format_part_table, format_split_table,
    sparse_scan_caveat,
};
use unif_mesh::FieldChoice;

#[derive(Parser)]
#[command(version, about = "Measure UNIF avatars the way the paper does")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum SplitChoice {
    Interpolation,
    Extrapolation,
    Train,
}

#[derive(Clone, Copy, ValueEnum)]
enum BudgetChoice {
    /// 2 CPU cores, under an hour.
    Quick,
    /// The paper's protocol (a GPU, days).
    Paper,
    /// Seconds; a smoke test of the code path.
    Tiny,
}

/// `bench` has three modes: the Table-1 benchmark (`--budget`, `--epochs`;
/// the default), the speed benchmark (`--speed`: `--steps`, `--model`) and
/// the curve (`--curve`: `--preset`, `--minutes`, `--every`, `--fresh`);
/// `--max-eval-frames`, `--subject` and `--work` are the Table-1
/// benchmark's and the curve's, `--field` and `--out` every mode's. An
/// option of another mode is an error, not ignored. A mode's own options
/// `requires` its flag; they also conflict with the other modes' options,
/// since clap does not ask for a required flag that conflicts with an option
/// given (`--budget tiny --steps 9` would pass).
const NOT_WITH_SPEED: [&str; 10] = [
    "budget",
    "epochs",
    "max_eval_frames",
    "subject",
    "work",
    "curve",
    "preset",
    "minutes",
    "every",
    "fresh",
];
/// The options `--curve` and its own options refuse (see [`NOT_WITH_SPEED`]).
const NOT_WITH_CURVE: [&str; 5] = ["budget", "epochs", "speed", "steps", "model"];

#[derive(Subcommand)]
enum Command {
    /// Mesh every frame of a split and compare it with the raw scans.
    Eval {
        /// Trained model (`.unif`).
        model: PathBuf,
        /// Sequence manifest (`sequence.json`).
        #[arg(long)]
        manifest: PathBuf,
        #[arg(long, value_enum, default_value = "extrapolation")]
        split: SplitChoice,
        /// Threshold τ of recall/precision/F1, in millimetres (the paper's
        /// published tables correspond to τ = 1 cm = 10 mm).
        #[arg(long, default_value_t = 10.0)]
        tau_mm: f64,
        /// Marching-cubes cells along the body box's longest axis.
        #[arg(long, default_value_t = 128)]
        resolution: u32,
        /// Points sampled on the mesh and on a scan with faces (a point-cloud
        /// scan gives at most its own points)
        #[arg(long, default_value_t = 100_000)]
        points: usize,
        /// Points in the box for IoU (needs ground-truth meshes; 0: off).
        #[arg(long, default_value_t = 20_000)]
        iou_points: usize,
        /// Evaluate at most this many frames, evenly spaced (0: all).
        #[arg(long, default_value_t = 0)]
        max_frames: usize,
        /// Which field meshes: cpu, gpu or auto (a hardware GPU, else the CPU).
        #[arg(long, default_value = "cpu")]
        field: FieldChoice,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// JSON report.
        #[arg(long)]
        out: PathBuf,
    },
    /// The Table-1 benchmark or (`--speed`) the speed benchmark.
    Bench {
        #[arg(long, value_enum, default_value = "quick")]
        budget: BudgetChoice,
        /// Output folder (table.md, benchmark.json or speed.json).
        #[arg(long, default_value = "docs/benchmark")]
        out: PathBuf,
        /// Folder for the generated subjects and the trained runs.
        #[arg(long, default_value = "runs/benchmark")]
        work: PathBuf,
        /// Time training steps and meshing instead (takes --steps, --model,
        /// --field and --out only).
        #[arg(long, conflicts_with_all = NOT_WITH_SPEED)]
        speed: bool,
        /// Override the budget's epochs.
        #[arg(long)]
        epochs: Option<usize>,
        /// Override the budget's evaluated frames per split.
        #[arg(long)]
        max_eval_frames: Option<usize>,
        /// Only these subjects: `long`, `short` (repeatable).
        #[arg(long)]
        subject: Vec<String>,
        /// Speed: timed training steps (0: meshing only).
        #[arg(long, default_value_t = 3, requires = "speed", conflicts_with_all = NOT_WITH_SPEED)]
        steps: usize,
        /// Speed: mesh this trained model instead of an initialised one.
        #[arg(long, requires = "speed", conflicts_with_all = NOT_WITH_SPEED)]
        model: Option<PathBuf>,
        /// Which field meshes: cpu, gpu or auto (a hardware GPU, else the CPU).
        #[arg(long, default_value = "cpu")]
        field: FieldChoice,
        /// The quality-vs-time curve instead: train the long-sleeve subject
        /// with each --preset for --minutes of training wall time, GT-CD and
        /// GT-F1 (10 and 5 mm) every --every minutes; curve.json and
        /// curve.png in --out (resumes from its last point).
        #[arg(long, conflicts_with_all = NOT_WITH_CURVE)]
        curve: bool,
        /// Curve: training presets (unif-train configs; repeatable).
        #[arg(long, requires = "curve", conflicts_with_all = NOT_WITH_CURVE, default_values = ["configs/synthetic.toml", "configs/accelerated.toml", "configs/avatar.toml"])]
        preset: Vec<PathBuf>,
        /// Curve: training minutes per preset.
        #[arg(long, default_value_t = 60.0, requires = "curve", conflicts_with_all = NOT_WITH_CURVE)]
        minutes: f64,
        /// Curve: a point every this many training minutes (a point is also
        /// taken at 0 minutes and at the end).
        #[arg(long, default_value_t = 5.0, requires = "curve", conflicts_with_all = NOT_WITH_CURVE)]
        every: f64,
        /// Curve: discard a stored curve and its checkpoints (removed before
        /// anything else is done).
        #[arg(long, requires = "curve", conflicts_with_all = NOT_WITH_CURVE)]
        fresh: bool,
    },
}

fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Eval {
            model,
            manifest,
            split,
            tau_mm,
            resolution,
            points,
            iou_points,
            max_frames,
            field,
            seed,
            out,
        } => {
            let cfg = EvalConfig {
                tau_mm,
                resolution,
                points,
                iou_points,
                seed,
                field,
            };
            cfg.validate().map_err(anyhow::Error::msg)?;
            // The report's folder must exist before minutes of meshing.
            unif_data::output::check_output_file(&out, "--out", &["json"])?;
            unif_data::output::check_not_an_input(
                &out,
                "--out",
                &[("--manifest", &manifest), ("the model", &model)],
            )?;
            let bytes = unif_data::input::read_bytes(
                &model,
                unif_data::input::limits::MAX_MODEL_FILE_BYTES,
                "model",
            )?;
            let decoded = unif_core::model_file::decode_file(&bytes)
                .with_context(|| format!("decoding model {}", model.display()))?;
            for w in &decoded.warnings {
                eprintln!("warning: {}: {w}", model.display());
            }
            let model_data = decoded.model;
            let trained = TrainedOn::from_metadata(&decoded.metadata);
            if let Some(w) = &trained.warning {
                eprintln!("warning: {}: {w}", model.display());
            }
            // The manifest alone first (no scans) to find the split's frames.
            let index = unif_data::sequence::load_sequence_filtered(&manifest, |_| false)
                .with_context(|| format!("loading sequence {}", manifest.display()))?;
            if let Some(why) = index.skeleton.pose_mismatch(&model_data.skeleton) {
                anyhow::bail!(
                    "sequence {} is not on the skeleton of model {}: {why}",
                    manifest.display(),
                    model.display()
                );
            }
            // The split the model was trained with (its config's `[split]`
            // under its data's protocol), else the manifest's: frames it
            // trained on are not held out.
            let s = trained.split_of(&index);
            if trained.protocol == unif_eval::evaluate::SplitProtocol::ClothSeq {
                let cfg = trained.split.clone().unwrap_or_default();
                eprintln!(
                    "note: {} was trained on a ClothSeq sequence: the {} frames of {} are split \
                     as its training split them (ClothSeq protocol: the first {:.0} % of the \
                     frames, stride {}, train; the rest are extrapolation), which assumes the \
                     manifest lists that sequence's frames in order",
                    model.display(),
                    index.frames.len(),
                    manifest.display(),
                    cfg.train_fraction * 100.0,
                    cfg.stride,
                );
                let named: Vec<&str> = s
                    .train
                    .iter()
                    .map(|&g| index.frames[g].name.as_str())
                    .collect();
                // It trained on these frames or on a subset of them
                // (`run.max_train_frames` thins them evenly).
                let outside = trained
                    .frames
                    .iter()
                    .filter(|t| !named.contains(&t.as_str()))
                    .count();
                if outside > 0 {
                    eprintln!(
                        "warning: {outside} of the {} frames {} trained on are not among the \
                         manifest's {} training frames under that protocol: if the manifest is \
                         not that sequence in its order, the test frames may not be held out",
                        trained.frames.len(),
                        model.display(),
                        named.len(),
                    );
                }
            }
            let (name, frames) = match split {
                SplitChoice::Interpolation => ("interpolation", s.interpolation),
                SplitChoice::Extrapolation => ("extrapolation", s.extrapolation),
                SplitChoice::Train => ("train", s.train),
            };
            anyhow::ensure!(
                !frames.is_empty(),
                "the {name} split of {} is empty{}",
                manifest.display(),
                if trained.split.is_some() {
                    format!(" under the split {} was trained with", model.display())
                } else {
                    String::new()
                }
            );
            let frames = unif_eval::bench::evenly(&frames, max_frames);
            if !matches!(split, SplitChoice::Train) {
                let seen: Vec<&str> = frames
                    .iter()
                    .map(|&g| index.frames[g].name.as_str())
                    .filter(|n| trained.frames.iter().any(|t| t == n))
                    .collect();
                if !seen.is_empty() {
                    eprintln!(
                        "warning: {} of the {} {name} frames have the names of frames {} was \
                         trained on ({}{}): if it trained on this sequence, their figures are \
                         not held out",
                        seen.len(),
                        frames.len(),
                        model.display(),
                        seen[..seen.len().min(3)].join(", "),
                        if seen.len() > 3 { ", ..." } else { "" }
                    );
                }
            }
            // Only the scans of the evaluated frames are read.
            let wanted: std::collections::HashSet<usize> = frames.iter().copied().collect();
            let seq =
                unif_data::sequence::load_sequence_filtered(&manifest, |g| wanted.contains(&g))
                    .with_context(|| format!("loading sequence {}", manifest.display()))?;
            let mut mesher = unif_eval::evaluate::open_mesher(&model_data, &cfg)?;
            let total = frames.len();
            let mut done = 0;
            let report = evaluate_split(
                &model_data,
                &seq,
                name,
                &frames,
                &cfg,
                &mut mesher,
                |r| {
                    done += 1;
                    eprintln!(
                        "[{done}/{total}] {}: CD {:.2} mm, F1 {:.2} % (meshing {:.1} s, metrics {:.1} s)",
                        r.name,
                        r.metrics.chamfer_mm,
                        r.metrics.f1_pct,
                        r.seconds_meshing,
                        r.seconds_metrics
                    );
                },
            )?;
            print!("{}", format_split_table(&report));
            println!("\nper part, worst first (means over the frames):");
            print!("{}", format_part_table(&report.parts));
            for f in &report.frames {
                for w in &f.warnings {
                    eprintln!("warning: {w}");
                }
            }
            if let Some(note) = sparse_scan_caveat(&report) {
                println!("\n{note}");
            }
            let json = serde_json::json!({
                "model": model,
                "manifest": manifest,
                "config": cfg,
                "report": report,
            });
            std::fs::write(&out, serde_json::to_string_pretty(&json)?)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("report: {}", out.display());
        }
        Command::Bench {
            budget,
            out,
            work,
            speed,
            epochs,
            max_eval_frames,
            subject,
            steps,
            model,
            field,
            curve,
            preset,
            minutes,
            every,
            fresh,
        } => {
            // The curve and the Table-1 benchmark check their request and
            // create --out themselves: a refused one writes nothing.
            if curve {
                let mut cfg = CurveConfig::standard(preset);
                cfg.minutes = minutes;
                cfg.every_minutes = every;
                cfg.eval.field = field;
                if let Some(m) = max_eval_frames {
                    cfg.eval_frames = m;
                }
                match subject.as_slice() {
                    [] => {}
                    [s] => cfg.long_sleeves = long_sleeves(s)?,
                    more => anyhow::bail!(
                        "the curve trains one subject; --subject was given {} times",
                        more.len()
                    ),
                }
                let r = run_curve(&cfg, &work.join("curve"), &out, fresh, |l| eprintln!("{l}"))?;
                for p in &r.presets {
                    if let Some(last) = p.points.last() {
                        println!(
                            "{}: after {:.1} training minutes (epoch {}): {}",
                            p.name,
                            last.train_minutes,
                            last.epoch,
                            last.splits
                                .iter()
                                .map(|s| format!(
                                    "{} GT-CD {:.2} mm, GT-F1 {} %",
                                    s.split,
                                    s.gt_chamfer_mm,
                                    s.gt_f1_pct
                                        .iter()
                                        .zip(&cfg.taus_mm)
                                        .map(|(f, t)| format!("{f:.1} @{t} mm"))
                                        .collect::<Vec<_>>()
                                        .join(", ")
                                ))
                                .collect::<Vec<_>>()
                                .join("; ")
                        );
                    }
                }
                return Ok(());
            }
            if speed {
                let cfg = SpeedConfig {
                    steps,
                    field,
                    model,
                    ..SpeedConfig::default()
                };
                // speed.json is written after minutes of timing: its
                // folder and the model are checked first.
                std::fs::create_dir_all(&out)
                    .with_context(|| format!("creating {}", out.display()))?;
                let path = out.join("speed.json");
                unif_data::output::check_output_file(&path, "--out", &["json"])?;
                if let Some(m) = &cfg.model {
                    let bytes = unif_data::input::read_bytes(
                        m,
                        unif_data::input::limits::MAX_MODEL_FILE_BYTES,
                        "model",
                    )?;
                    unif_core::model_file::decode_file(&bytes)
                        .with_context(|| format!("{}: not a readable .unif model", m.display()))?;
                }
                let r = run_speed(&cfg, |l| eprintln!("{l}"))?;
                println!(
                    "training step at {} frames × {} points (width {}): median {:.2} s; peak RSS {:.0} MiB; {} threads",
                    cfg.frames,
                    3 * cfg.points,
                    cfg.width,
                    r.median_step_seconds,
                    r.peak_rss_mib,
                    r.threads
                );
                for m in &r.meshing {
                    println!(
                        "meshing {}³ ({:?}): {:.2} s per pose, {:.0} points evaluated",
                        m.resolution, field, m.seconds_per_pose, m.points_evaluated_per_pose
                    );
                }
                std::fs::write(&path, serde_json::to_string_pretty(&r)?)
                    .with_context(|| format!("writing {}", path.display()))?;
                println!("json: {}", path.display());
                return Ok(());
            }
            let mut b = match budget {
                BudgetChoice::Quick => BenchBudget::quick(),
                BudgetChoice::Paper => BenchBudget::paper(),
                BudgetChoice::Tiny => BenchBudget::tiny(),
            };
            if let Some(e) = epochs {
                b.epochs = e;
                b.lr_milestones.retain(|&m| m < e);
            }
            if let Some(m) = max_eval_frames {
                b.max_eval_frames = m;
            }
            b.eval.field = field;
            if !subject.is_empty() {
                b.subjects = subject
                    .iter()
                    .map(|s| long_sleeves(s))
                    .collect::<Result<_>>()?;
            }
            let r = run_benchmark(&b, &work.join(&b.name), &out, |l| eprintln!("{l}"))?;
            print!("{}", unif_eval::bench::markdown_table(&r));
            println!(
                "{:.0} s in all; table: {}, json: {}",
                r.seconds,
                out.join("table.md").display(),
                out.join("benchmark.json").display()
            );
        }
    }
    Ok(())
}

/// `--subject`: `long` (long sleeves + trousers) is `true`, `short` (short
/// sleeves + skirt) `false`.
fn long_sleeves(subject: &str) -> Result<bool> {
    match subject {
        "long" => Ok(true),
        "short" => Ok(false),
        other => anyhow::bail!("unknown subject '{other}' (long or short)"),
    }
}

// Unsafe: the private XDG_RUNTIME_DIR is set before any thread exists.
#[allow(unsafe_code)]
fn main() -> ExitCode {
    // SAFETY: the first statement, so no other thread exists to read the
    // environment (wgpu's Vulkan instance would print libwayland's false
    // "XDG_RUNTIME_DIR is invalid" error without it; unif_host::runtime_dir).
    unsafe { unif_gpu::runtime_dir::ensure_xdg_runtime_dir() };
    // Before any thread: the curve's resumed optimizer state is loaded on
    // the CPU it trains on (unif_train::device).
    unif_train::device::cpu_as_burn_default_device();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    // The curve trains: freed step buffers stay in malloc's heap
    // (unif_train::allocator), as in unif-train.
    unif_train::allocator::keep_freed_memory();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", unif_core::report::error_report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;
    use clap::error::ErrorKind;

    use super::*;

    fn parse(line: &str) -> Result<Args, clap::Error> {
        Args::try_parse_from(std::iter::once("unif-eval").chain(line.split_whitespace()))
    }

    #[test]
    fn bench_refuses_the_options_of_another_mode() {
        Args::command().debug_assert();
        // Every `bench` command of README.md and docs/benchmark.md.
        for ok in [
            "bench --budget quick",
            "bench --budget paper",
            "bench --speed",
            "bench --curve",
            "bench --budget quick --subject long --epochs 60 --max-eval-frames 3",
            "bench --budget quick --subject short --epochs 60 --max-eval-frames 3",
            "bench --curve --preset configs/synthetic.toml --preset configs/accelerated.toml \
             --preset configs/avatar.toml --minutes 60 --every 5 --max-eval-frames 3 \
             --subject long --out docs/benchmark --work runs/benchmark --fresh",
            "bench --curve --preset P --minutes 60 --every 10 --max-eval-frames 2 --out D",
            "bench --curve --minutes 60 --every 10 --max-eval-frames 2",
            "bench --speed --steps 0 --model runs/demo/demo.unif",
            "bench --speed --steps 5 --field gpu --out D",
            "bench --budget tiny --field cpu --out D --work W",
        ] {
            parse(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        for (bad, says) in [
            // The reviewer's two commands.
            (
                "bench --speed --steps 0 --subject bogus --epochs 7 --budget paper \
                 --minutes=-5 --max-eval-frames 9",
                "--speed",
            ),
            (
                "bench --budget tiny --minutes=-5 --every 0 --preset x.toml --fresh --steps 9",
                "cannot be used with",
            ),
            ("bench --budget tiny --steps 9", "--steps"),
            ("bench --budget tiny --minutes 5", "--minutes"),
            ("bench --epochs 3 --fresh", "--fresh"),
            ("bench --subject long --model m.unif", "--model"),
            // Table-1 options with --speed.
            ("bench --speed --subject long", "--subject"),
            ("bench --speed --epochs 7", "--epochs"),
            ("bench --speed --budget paper", "--budget"),
            ("bench --speed --max-eval-frames 9", "--max-eval-frames"),
            ("bench --speed --work W", "--work"),
            // Curve options without --curve.
            ("bench --speed --minutes 5", "--minutes"),
            ("bench --every 2", "--curve"),
            ("bench --preset x.toml", "--curve"),
            ("bench --fresh", "--curve"),
            // Speed options without --speed.
            ("bench --steps 9", "--speed"),
            ("bench --model m.unif", "--speed"),
            ("bench --curve --steps 9", "--steps"),
            ("bench --curve --model m.unif", "--model"),
            // Table-1 options with --curve.
            ("bench --curve --epochs 3", "--epochs"),
            ("bench --curve --budget tiny", "--budget"),
            ("bench --curve --speed", "--speed"),
        ] {
            let e = match parse(bad) {
                Ok(_) => panic!("accepted: {bad}"),
                Err(e) => e,
            };
            assert!(
                matches!(
                    e.kind(),
                    ErrorKind::ArgumentConflict | ErrorKind::MissingRequiredArgument
                ),
                "{bad}: {:?} {e}",
                e.kind()
            );
            assert!(e.to_string().contains(says), "{bad}: {e}");
        }
    }
}
