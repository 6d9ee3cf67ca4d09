//! `unif-viewer [MODEL.unif] [--motion FILE] [--z-up] [--cpu|--gpu] [--res N] [--refine N] [--no-vsync]
//! [--size WxH]` (see [`USAGE`]).
//!
//! Without a model it opens the demo avatar. Scripted runs (CI):
//! `UNIF_VIEWER_SCREENSHOT=out.png` poses a sample pose, waits for the
//! refined mesh, saves a screenshot of the window and exits;
//! `UNIF_VIEWER_POSE_BENCH=SECONDS` swings a joint every frame and prints
//! frames per second and mesh updates.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use unif_mesh::FieldChoice;
use unif_viewer::{Automation, ViewerApp, ViewerOptions};

const USAGE: &str = "\
Usage: unif-viewer [MODEL.unif] [OPTIONS]

Looks at and poses a UNIF avatar: joint sliders, motion playback, PLY/GLB/PNG
export. Without MODEL it opens the demo avatar (assets/demo.unif).

Options:
  --motion FILE   a motion to play: sequence.json, poses.json, poses.npz or
                  motion.bvh (a BVH prints its inferred scale and the mapped
                  and unmapped joints)
  --z-up          the motion is z-up (AMASS): turn it to unif's y-up world
  --cpu | --gpu   mesh on the CPU field or on wgpu (default: wgpu on a
                  hardware GPU, else the CPU field; --gpu takes any
                  adapter, lavapipe too)
  --res N         cells along the body box while posing (power of two,
                  8 to 512; default 32)
  --refine N      cells once the pose is still (power of two, 8 to 512;
                  default 64)
  --no-vsync      present without waiting for the display
  --size WxH      window inner size in points, each 200 to 8192
                  (default 1100x720)
  -h, --help      this text

View: left drag orbits, middle or shift + left drag pans, scroll zooms toward
the pointer, F frames the model, Home resets the view; click a joint to
select it.

Environment: UNIF_VIEWER_SCREENSHOT=out.png (pose a sample pose, save the
window, exit), UNIF_VIEWER_POSE_BENCH=SECONDS (measure posing, exit),
RUST_LOG (log filter, default warn,winit=error).";

/// Window sizes accepted by `--size`, points.
const SIZE_RANGE: std::ops::RangeInclusive<f32> = 200.0..=8192.0;

/// Settings of the binary beyond the app's.
struct Args {
    opts: ViewerOptions,
    no_vsync: bool,
    /// Window inner size, points.
    size: [f32; 2],
}

/// What the command line asks for.
enum Command {
    Run(Box<Args>),
    Help,
}

/// `WIDTHxHEIGHT` in points, each finite and within [`SIZE_RANGE`].
fn parse_size(v: &str) -> anyhow::Result<[f32; 2]> {
    let bad = || {
        anyhow::anyhow!(
            "--size {v}: expected WIDTHxHEIGHT in points, each from {} to {} (e.g. 1280x720)",
            SIZE_RANGE.start(),
            SIZE_RANGE.end()
        )
    };
    let (w, h) = v.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: f32 = w.trim().parse().map_err(|_| bad())?;
    let h: f32 = h.trim().parse().map_err(|_| bad())?;
    if !(w.is_finite() && h.is_finite() && SIZE_RANGE.contains(&w) && SIZE_RANGE.contains(&h)) {
        return Err(bad());
    }
    Ok([w, h])
}

fn parse_args(args: impl IntoIterator<Item = String>) -> anyhow::Result<Command> {
    let mut opts = ViewerOptions::default();
    let mut no_vsync = false;
    let mut size = [1100.0f32, 720.0];
    let mut args = args.into_iter();
    let pow2 = |v: Option<String>, flag: &str| -> anyhow::Result<u32> {
        let v = v.with_context(|| format!("{flag} needs a value"))?;
        let n: u32 = v
            .parse()
            .map_err(|_| anyhow::anyhow!("{flag} {v}: not a whole number"))?;
        if !(8..=512).contains(&n) || !n.is_power_of_two() {
            bail!("{flag} {n}: must be a power of two from 8 to 512");
        }
        Ok(n)
    };
    let mut seen: Vec<String> = Vec::new();
    while let Some(a) = args.next() {
        // An option twice (or --cpu with --gpu): the last would win unseen.
        if a.starts_with("--") {
            let key = if a == "--gpu" {
                "--cpu".to_string()
            } else {
                a.clone()
            };
            if seen.contains(&key) {
                bail!(if key == "--cpu" {
                    "give one of --cpu and --gpu".to_string()
                } else {
                    format!("{a} is given twice")
                });
            }
            seen.push(key);
        }
        match a.as_str() {
            "--motion" => {
                opts.motion_path =
                    Some(PathBuf::from(args.next().context("--motion needs a path")?))
            }
            "--cpu" => opts.backend = FieldChoice::Cpu,
            "--z-up" => opts.z_up = true,
            "--no-vsync" => no_vsync = true,
            "--size" => size = parse_size(&args.next().context("--size needs WIDTHxHEIGHT")?)?,
            "--gpu" => opts.backend = FieldChoice::Gpu,
            "--res" => opts.interactive_resolution = pow2(args.next(), "--res")?,
            "--refine" => opts.refined_resolution = pow2(args.next(), "--refine")?,
            "-h" | "--help" => return Ok(Command::Help),
            s if s.starts_with('-') => bail!("unknown option {s}"),
            s => {
                if let Some(first) = &opts.model_path {
                    bail!(
                        "more than one model path given ({} and {s})",
                        first.display()
                    );
                }
                opts.model_path = Some(PathBuf::from(s));
            }
        }
    }
    let screenshot = std::env::var("UNIF_VIEWER_SCREENSHOT");
    let bench = std::env::var("UNIF_VIEWER_POSE_BENCH");
    if screenshot.is_ok() && bench.is_ok() {
        bail!(
            "UNIF_VIEWER_SCREENSHOT and UNIF_VIEWER_POSE_BENCH are both set: one scripted run at a time"
        );
    }
    if let Ok(p) = screenshot {
        let path = PathBuf::from(p);
        // Before the window opens, not when the picture is taken.
        unif_data::output::check_output_file(&path, "UNIF_VIEWER_SCREENSHOT", &["png"])?;
        opts.automation = Some(Automation::Screenshot(path));
    } else if let Ok(s) = bench {
        let seconds: f32 = s
            .parse()
            .ok()
            .filter(|v: &f32| v.is_finite() && *v > 0.0)
            .with_context(|| {
                format!("UNIF_VIEWER_POSE_BENCH={s}: not a positive number of seconds")
            })?;
        opts.automation = Some(Automation::PoseBench { seconds });
    }
    Ok(Command::Run(Box::new(Args {
        opts,
        no_vsync,
        size,
    })))
}

fn run(args: Args) -> anyhow::Result<Option<String>> {
    let Args {
        opts,
        no_vsync,
        size,
    } = args;
    let scripted = opts.automation.is_some();
    let motion_asked = opts.motion_path.clone();
    let app = ViewerApp::new(opts).context("opening the viewer")?;
    // What opening said (a fallback model, a motion's frames, a BVH's
    // scale and joints, a motion that failed) also goes to the terminal.
    for line in &app.log {
        if line.starts_with("error") {
            eprintln!("unif-viewer: {line}");
        } else {
            println!("unif-viewer: {line}");
        }
    }
    // A motion named on the command line that did not open: stop here
    // (the window would open without it, the error only in its log).
    if let Some(p) = &motion_asked
        && app.motion.is_none()
    {
        bail!("--motion {}: could not be opened (above)", p.display());
    }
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

/// The error and its causes on one line, each said once: a cause whose
/// text its parent already contains (`"{path}: {source}"` messages) is
/// not repeated.
/// The error and its causes, each said once (`unif_core::report`).
fn report(e: &anyhow::Error) -> String {
    unif_core::report::error_report(e.as_ref())
}

// Unsafe: the private XDG_RUNTIME_DIR is set before any thread exists.
#[allow(unsafe_code)]
fn main() -> ExitCode {
    // SAFETY: first thing in main, before any thread exists.
    unsafe { unif_gpu::runtime_dir::ensure_xdg_runtime_dir() };
    let args = match parse_args(std::env::args().skip(1)) {
        Ok(Command::Help) => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Ok(Command::Run(args)) => *args,
        Err(e) => {
            eprintln!("unif-viewer: {} (see --help)", report(&e));
            return ExitCode::from(2);
        }
    };
    // winit's X11 warnings are about the display server, not the viewer
    // (under Xvfb: "error setting XSETTINGS", "XRandR reported that the
    // display's 0mm in size"): only its errors are shown unless RUST_LOG
    // asks for more.
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "warn,winit=error".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match run(args) {
        Ok(Some(msg)) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Ok(None) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("unif-viewer: {}", report(&e));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> anyhow::Result<Command> {
        parse_args(v.iter().map(|s| s.to_string()))
    }

    #[test]
    fn size_is_checked_and_errors_name_the_flag() {
        assert_eq!(parse_size("1280x720").unwrap(), [1280.0, 720.0]);
        assert_eq!(parse_size("200X8192").unwrap(), [200.0, 8192.0]);
        for bad in [
            "0x0",
            "1280",
            "1280x",
            "x720",
            "infxinf",
            "NaNx720",
            "1280x-720",
            "9000x720",
            "1e9x720",
            "1280x720x3",
            "wide",
        ] {
            let e = parse_size(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--size {bad}:")), "{bad}: {e}");
        }
        let e = args(&["--size"]).err().unwrap().to_string();
        assert!(e.contains("--size"), "{e}");
        assert!(
            matches!(args(&["--size", "640x480"]), Ok(Command::Run(a)) if a.size == [640.0, 480.0])
        );
    }

    #[test]
    fn help_options_and_errors() {
        assert!(matches!(args(&["--cpu", "--help"]), Ok(Command::Help)));
        assert!(matches!(args(&["-h"]), Ok(Command::Help)));
        let e = args(&["--res", "100"]).err().unwrap().to_string();
        assert!(e.contains("--res 100") && e.contains("power of two"), "{e}");
        let e = args(&["--bogus"]).err().unwrap().to_string();
        assert!(e.contains("--bogus"), "{e}");
        let e = args(&["a.unif", "b.unif"]).err().unwrap().to_string();
        assert!(e.contains("a.unif") && e.contains("b.unif"), "{e}");
        // The last of two used to win without a word.
        let e = args(&["--cpu", "--gpu"]).err().unwrap().to_string();
        assert!(e.contains("give one of --cpu and --gpu"), "{e}");
        let e = args(&["--res", "32", "--res", "64"])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--res is given twice"), "{e}");
        for flag in [
            "--motion", "--size", "--res", "--refine", "--z-up", "--cpu", "--gpu",
        ] {
            assert!(USAGE.contains(flag), "--help does not mention {flag}");
        }
    }

    #[test]
    fn a_cause_contained_in_its_parent_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        #[derive(Debug, thiserror::Error)]
        #[error("model.unif: {source}")]
        struct Wrapped {
            #[source]
            source: std::io::Error,
        }
        let e = anyhow::Error::new(Wrapped { source: io }).context("opening the viewer");
        assert_eq!(report(&e), "opening the viewer: model.unif: no such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(report(&e), "outer: inner");
    }
}
