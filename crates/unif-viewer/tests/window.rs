//! A real window: the `unif-viewer` binary under Xvfb (egui-wgpu on
//! lavapipe in CI) in its screenshot mode poses the sample pose, waits for
//! the refined mesh, saves the window as PNG and exits. The picture must
//! hold the coloured body, the skeleton and the highlighted joint. The run
//! starts without `XDG_RUNTIME_DIR` (as from a headless shell) and must
//! print no `error` line: the binary gives itself a private runtime dir
//! (see `unif_gpu::runtime_dir`). `UNIF_VIEWER_WINDOW_PNG=path` keeps
//! a copy of the picture (how `docs/unif-viewer.png` is made).
//! Skips (loudly) where `xvfb-run` is not installed.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Background of the 3-D view (sRGB).
const BACKGROUND: [u8; 3] = [238, 240, 244];
/// The selected joint's dot (sRGB).
const SELECTED: [u8; 3] = [255, 140, 0];

#[test]
fn the_window_under_xvfb_shows_the_posed_avatar() {
    if Command::new("xvfb-run").arg("--help").output().is_err() {
        unif_core::fixtures::unavailable(
            "the_window_under_xvfb_shows_the_posed_avatar",
            "xvfb-run is not installed (apt-get install xvfb)",
        );
        return;
    }
    let dir = std::env::temp_dir().join("unif-viewer-window-test");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let model_path = dir.join("init.unif");
    let model = unif_viewer::model_source::initialised_model();
    std::fs::write(
        &model_path,
        unif_core::model_file::encode(&model, serde_json::Value::Null),
    )
    .unwrap();
    let png = dir.join("window.png");
    let mut child = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x800x24"])
        .arg(env!("CARGO_BIN_EXE_unif-viewer"))
        .arg(&model_path)
        .args(["--cpu", "--res", "8", "--refine", "32", "--no-vsync"])
        .env("UNIF_VIEWER_SCREENSHOT", &png)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting xvfb-run");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            panic!("the viewer did not finish within 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(status.success(), "viewer failed: {stdout}\n{stderr}");
    assert!(stdout.contains("wrote"), "{stdout}\n{stderr}");
    // A successful run says nothing alarming (xvfb-run's own lines aside).
    for line in stderr.lines() {
        assert!(
            !line.contains("XDG_RUNTIME_DIR") && !line.to_lowercase().contains("error"),
            "a false error on a successful run: {line}\n{stderr}"
        );
    }
    if let Some(keep) = std::env::var_os("UNIF_VIEWER_WINDOW_PNG") {
        std::fs::copy(&png, keep).unwrap();
    }

    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1100, 720), "the window's inner size");
    // The 3-D view is right of the side panel.
    let (mut background, mut coloured, mut selected, mut view) = (0, 0, 0, 0);
    for (x, _, p) in img.enumerate_pixels() {
        if x < 330 {
            continue;
        }
        view += 1;
        let c = p.0;
        if c == BACKGROUND {
            background += 1;
        }
        let (hi, lo) = (*c.iter().max().unwrap(), *c.iter().min().unwrap());
        if hi - lo > 60 {
            coloured += 1;
        }
        if c.iter().zip(SELECTED).all(|(a, b)| a.abs_diff(b) < 20) {
            selected += 1;
        }
    }
    eprintln!(
        "view {view} px: background {background}, saturated {coloured}, selected-joint {selected}"
    );
    assert!(
        background > view / 2,
        "the view's background fills most of it"
    );
    assert!(coloured > 5000, "too few part-coloured pixels: {coloured}");
    assert!(
        selected > 40,
        "the selected joint's dot is missing: {selected}"
    );
}
