//! `unif-synth`: writes synthetic clothed-human sequences and preview PNGs.
//!
//! ```sh
//! unif-synth generate --preset demo --out /tmp/demo
//! unif-synth generate --config configs/synthetic-bench-long.toml --out data/long
//! unif-synth preview --manifest /tmp/demo/sequence.json --frames 0,12,28 --out demo.png
//! unif-synth print-config --preset bench-long > my.toml
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use unif_data::synthetic::{GeneratorConfig, generate_sequence, preview};

#[derive(Parser)]
#[command(version, about = "Synthetic clothed-human sequences for unif")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a sequence (manifest, scans, ground-truth meshes).
    Generate {
        /// Generator config (TOML); see `print-config`.
        #[arg(long, conflicts_with = "preset")]
        config: Option<PathBuf>,
        /// demo | bench-long | bench-short
        #[arg(long)]
        preset: Option<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a preset's config as TOML.
    PrintConfig {
        #[arg(long, default_value = "demo")]
        preset: String,
    },
    /// Render frames of a sequence (ground-truth meshes, or scans) to a PNG.
    Preview {
        #[arg(long)]
        manifest: PathBuf,
        /// Comma-separated global frame indices.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        frames: Vec<usize>,
        /// Draw the scans' points instead of the ground-truth meshes.
        #[arg(long)]
        scans: bool,
        #[arg(long, default_value_t = 360)]
        size: usize,
        #[arg(long)]
        out: PathBuf,
    },
}

fn preset(name: &str) -> Result<GeneratorConfig> {
    Ok(match name {
        "demo" => GeneratorConfig::demo(),
        "bench-long" => GeneratorConfig::benchmark(true),
        "bench-short" => GeneratorConfig::benchmark(false),
        other => bail!("unknown preset '{other}' (demo, bench-long, bench-short)"),
    })
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Generate {
            config,
            preset: p,
            out,
        } => {
            let cfg = match (config, p) {
                (Some(path), _) => {
                    let text = unif_data::input::read_text(
                        &path,
                        unif_data::input::limits::MAX_DOCUMENT_BYTES,
                        "generator config",
                    )?;
                    let cfg: GeneratorConfig = toml::from_str(&text)
                        .with_context(|| format!("parsing {}", path.display()))?;
                    cfg.validate()
                        .with_context(|| format!("checking {}", path.display()))?;
                    cfg
                }
                (None, Some(p)) => preset(&p)?,
                (None, None) => bail!("give --config or --preset"),
            };
            let t = std::time::Instant::now();
            let manifest = generate_sequence(&cfg, &out)
                .with_context(|| format!("generating into {}", out.display()))?;
            let frames: usize = cfg.clips.iter().map(|c| c.frames).sum();
            tracing::info!(
                "wrote {} ({frames} frames) in {:.1} s",
                manifest.display(),
                t.elapsed().as_secs_f32()
            );
            println!("{}", manifest.display());
        }
        Command::PrintConfig { preset: p } => {
            print!("{}", toml::to_string(&preset(&p)?)?);
        }
        Command::Preview {
            manifest,
            frames,
            scans,
            size,
            out,
        } => {
            let seq = unif_data::load_sequence(&manifest)
                .with_context(|| format!("loading {}", manifest.display()))?;
            let mut meshes = Vec::new();
            for &f in &frames {
                if f >= seq.frames.len() {
                    bail!(
                        "frame {f} is out of range: the sequence has {} frames",
                        seq.frames.len()
                    );
                }
                let m = if scans {
                    let fr = &seq.frames[f];
                    unif_mesh::Mesh {
                        positions: fr.points.clone(),
                        triangles: vec![],
                        normals: Some(fr.normals.clone()),
                        colors: None,
                        labels: None,
                    }
                } else {
                    seq.ground_truth_mesh(f)?
                        .with_context(|| format!("frame {f} has no ground-truth mesh"))?
                };
                meshes.push(m);
            }
            preview::render_row(&meshes, size, &out)?;
            println!("{}", out.display());
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", unif_core::report::error_report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
