//! `unif-viewer [MODEL.unif] [--motion FILE] [--z-up] [--cpu|--gpu] [--res N] [--refine N] [--no-vsync]
//! [--size WxH]`
//!
//! Without a model it opens the demo avatar. Scripted runs (CI):
//! `UNIF_VIEWER_SCREENSHOT=out.png` poses a sample pose, waits for the
//! refined mesh, saves a screenshot of the window and exits;
//! `UNIF_VIEWER_POSE_BENCH=SECONDS` swings a joint every frame and prints
//! frames per second and mesh updates.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use unif_viewer::{Automation, MesherBackend, ViewerApp, ViewerOptions};

/// Settings of the binary beyond the app's.
struct Args {
    opts: ViewerOptions,
    no_vsync: bool,
    /// Window inner size, points.
    size: [f32; 2],
}

fn parse_args() -> anyhow::Result<Args> {
    let mut opts = ViewerOptions::default();
    let mut no_vsync = false;
    let mut size = [1100.0f32, 720.0];
    let mut args = std::env::args().skip(1);
    let pow2 = |v: Option<String>, flag: &str| -> anyhow::Result<u32> {
        let v = v.with_context(|| format!("{flag} needs a value"))?;
        let n: u32 = v
            .parse()
            .with_context(|| format!("{flag} {v}: not a number"))?;
        if !(8..=512).contains(&n) || !n.is_power_of_two() {
            bail!("{flag} {n}: must be a power of two from 8 to 512");
        }
        Ok(n)
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--motion" => {
                opts.motion_path =
                    Some(PathBuf::from(args.next().context("--motion needs a path")?))
            }
            "--cpu" => opts.backend = MesherBackend::Cpu,
            "--z-up" => opts.z_up = true,
            "--no-vsync" => no_vsync = true,
            "--size" => {
                let v = args.next().context("--size needs WIDTHxHEIGHT")?;
                let parsed = v
                    .split_once('x')
                    .and_then(|(w, h)| Some([w.parse::<f32>().ok()?, h.parse::<f32>().ok()?]))
                    .filter(|[w, h]| (200.0..=8192.0).contains(w) && (200.0..=8192.0).contains(h));
                size = parsed.with_context(|| {
                    format!("--size {v}: expected WIDTHxHEIGHT, 200 to 8192 each")
                })?;
            }
            "--gpu" => opts.backend = MesherBackend::Gpu,
            "--res" => opts.interactive_resolution = pow2(args.next(), "--res")?,
            "--refine" => opts.refined_resolution = pow2(args.next(), "--refine")?,
            "-h" | "--help" => {
                println!(
                    "unif-viewer [MODEL.unif] [--motion sequence.json|poses.json|poses.npz|motion.bvh] [--z-up (the motion is z-up, AMASS)] [--cpu|--gpu] \
                     [--res N (while posing, default 32)] [--refine N (when still, default 64)] \
                     [--no-vsync] [--size WxH (default 1100x720)]"
                );
                std::process::exit(0);
            }
            s if s.starts_with('-') => bail!("unknown option {s} (see --help)"),
            s => {
                if opts.model_path.is_some() {
                    bail!("more than one model path given ({s})");
                }
                opts.model_path = Some(PathBuf::from(s));
            }
        }
    }
    if let Ok(p) = std::env::var("UNIF_VIEWER_SCREENSHOT") {
        opts.automation = Some(Automation::Screenshot(PathBuf::from(p)));
    } else if let Ok(s) = std::env::var("UNIF_VIEWER_POSE_BENCH") {
        let seconds: f32 = s
            .parse()
            .with_context(|| format!("UNIF_VIEWER_POSE_BENCH={s}: not a number of seconds"))?;
        opts.automation = Some(Automation::PoseBench { seconds });
    }
    Ok(Args {
        opts,
        no_vsync,
        size,
    })
}

fn run() -> anyhow::Result<Option<String>> {
    let Args {
        opts,
        no_vsync,
        size,
    } = parse_args()?;
    let scripted = opts.automation.is_some();
    let app = ViewerApp::new(opts).context("opening the viewer")?;
    let outcome = app.outcome();
    let mut native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size(size)
            .with_title("unif viewer"),
        ..Default::default()
    };
    if no_vsync {
        native.wgpu_options.surface.present_mode = eframe::wgpu::PresentMode::AutoNoVsync;
    }
    eframe::run_native("unif viewer", native, Box::new(|_cc| Ok(Box::new(app))))
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("running the window")?;
    if !scripted {
        return Ok(None);
    }
    match outcome.lock().expect("outcome lock").take() {
        Some(Ok(msg)) => Ok(Some(msg)),
        Some(Err(e)) => bail!("{e}"),
        None => bail!("the window closed before the scripted run finished"),
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .init();
    match run() {
        Ok(Some(msg)) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Ok(None) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("unif-viewer: {e:#}");
            ExitCode::FAILURE
        }
    }
}
