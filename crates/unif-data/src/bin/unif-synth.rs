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
        /// Side of each frame's picture, pixels (16..=4096).
        #[arg(long, default_value_t = 360)]
        size: usize,
        /// The picture (.png).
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
            // Before the avatar is built (seconds to a minute).
            unif_data::output::prepare_output_folder(&out, "--out")?;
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
            // Before anything is loaded or rendered.
            preview::check_row(size, frames.len())
                .map_err(|m| anyhow::anyhow!("--size {size}: {m}"))?;
            unif_data::output::check_output_file(&out, "--out", &["png"])?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run_args(args: &[&str]) -> Result<()> {
        run(Cli::try_parse_from(
            std::iter::once("unif-synth").chain(args.iter().copied()),
        )?)
    }

    /// `--out` used to be checked only after the avatar was built (41 s
    /// and 2 GB for a benchmark preset), and a file there gave only "File
    /// exists".
    #[test]
    fn generate_checks_the_output_folder_first() {
        let d = unif_data::test_dir("synth-cli-generate");
        let file = d.join("afile");
        std::fs::write(&file, "x").unwrap();
        let t = std::time::Instant::now();
        let f = file.to_str().unwrap();
        let e = run_args(&["generate", "--preset", "bench-long", "--out", f]).unwrap_err();
        assert_eq!(e.to_string(), format!("--out {f}: {f} is not a folder"));
        #[cfg(target_os = "linux")]
        {
            let e = run_args(&["generate", "--preset", "bench-long", "--out", "/proc/nope"])
                .unwrap_err();
            assert!(
                e.to_string()
                    .starts_with("--out /proc/nope: cannot write in"),
                "{e}"
            );
        }
        assert!(t.elapsed().as_secs_f32() < 5.0, "{:?}", t.elapsed());
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    }

    /// `preview --size` was unchecked (100000 aborted on allocation,
    /// 4294967296 wrapped and panicked) and `--out` was checked only by the
    /// PNG writer, after loading and rendering.
    #[test]
    fn preview_checks_size_and_out_before_loading() {
        let d = unif_data::test_dir("synth-cli-preview");
        let manifest = d.join("none/sequence.json");
        let m = manifest.to_str().unwrap();
        let png = d.join("a.png");
        let p = png.to_str().unwrap();
        for size in ["100000", "4294967296", "0"] {
            let e = run_args(&["preview", "--manifest", m, "--size", size, "--out", p])
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(&format!("--size {size}: ")), "{e}");
            assert!(e.contains("16..=4096"), "{e}");
        }
        let jpg = d.join("z.jpg");
        let j = jpg.to_str().unwrap();
        let e = run_args(&["preview", "--manifest", m, "--out", j]).unwrap_err();
        assert!(
            e.to_string().contains("unknown extension (use .png)"),
            "{e}"
        );
        assert!(!jpg.exists() && !png.exists());
        // With good flags the missing manifest is what fails.
        let e = run_args(&["preview", "--manifest", m, "--out", p]).unwrap_err();
        assert!(e.to_string().starts_with("loading"), "{e}");
    }
}
