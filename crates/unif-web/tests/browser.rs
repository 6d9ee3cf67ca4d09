//! End to end: the built page (`scripts/build-web.sh` → `target/web`)
//! served on localhost by `unif_web::serve`, opened by Debian's headless
//! Chromium with no network and driven over the DevTools protocol. Twice:
//! with WebGPU (SwiftShader's Vulkan) the page must mesh on WebGPU compute;
//! with plain flags (WebGL2, no compute) on the CPU field. Each time
//! the avatar must render (view pixels differ from the background), a
//! click on a pose slider must change the picture, and so must Play; on
//! the CPU run a model opened through the page's file input replaces the
//! demo and is meshed. The page's state is read from its `#status` JSON,
//! which must not be visible to visitors.
//!
//! Skips loudly where Chromium or the built page is missing, except under
//! `CI=true`, where that is a failure. Screenshots go to
//! `$UNIF_WEB_SCREENSHOTS` (default: this crate's test temp folder).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]
#![cfg(not(target_arch = "wasm32"))]

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use image::RgbaImage;
use serde_json::{Value, json};
use tungstenite::{Message, WebSocket};

const BACKGROUND: [u8; 3] = [238, 240, 244];
const VIEWPORT: (u32, u32) = (1200, 760);

/// Skips (or fails under CI) with a reason, visibly.
fn unavailable(why: &str) {
    unif_core::fixtures::unavailable("the headless-Chromium test", why);
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A DevTools-protocol connection with one attached page session.
struct Cdp {
    ws: WebSocket<TcpStream>,
    next_id: u64,
    session: Option<String>,
    /// Console lines and exceptions seen so far (for failure messages).
    console: Vec<String>,
}

impl Cdp {
    fn connect(port: u16, path: &str) -> Self {
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connecting to DevTools");
        stream
            .set_read_timeout(Some(Duration::from_secs(120)))
            .unwrap();
        let url = format!("ws://127.0.0.1:{port}{path}");
        let (ws, _) =
            tungstenite::client::client(url.as_str(), stream).expect("websocket handshake");
        Self {
            ws,
            next_id: 1,
            session: None,
            console: Vec::new(),
        }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = &self.session {
            msg["sessionId"] = json!(s);
        }
        self.ws
            .send(Message::text(msg.to_string()))
            .expect("sending a DevTools command");
        loop {
            let m = self.ws.read().expect("reading from DevTools");
            let Message::Text(text) = m else { continue };
            let v: Value = serde_json::from_str(text.as_str()).expect("DevTools sends JSON");
            if v["id"] == json!(id) {
                if let Some(e) = v.get("error") {
                    panic!("{method} failed: {e}");
                }
                return v["result"].clone();
            }
            match v["method"].as_str() {
                Some("Runtime.consoleAPICalled") => {
                    let args: Vec<String> = v["params"]["args"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|a| a["value"].to_string())
                        .collect();
                    self.console.push(format!("console: {}", args.join(" ")));
                }
                Some("Runtime.exceptionThrown") => {
                    self.console.push(format!(
                        "exception: {}",
                        v["params"]["exceptionDetails"]["exception"]["description"]
                    ));
                }
                _ => {}
            }
        }
    }

    fn eval(&mut self, expression: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({ "expression": expression, "returnByValue": true }),
        );
        r["result"]["value"].clone()
    }

    fn status(&mut self) -> Value {
        let text = self.eval("document.getElementById('status')?.textContent ?? ''");
        serde_json::from_str(text.as_str().unwrap_or("")).unwrap_or(Value::Null)
    }

    fn screenshot(&mut self) -> RgbaImage {
        let r = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        let png = base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().expect("screenshot data"))
            .expect("base64 screenshot");
        image::load_from_memory(&png)
            .expect("a PNG screenshot")
            .to_rgba8()
    }

    fn click(&mut self, x: f64, y: f64) {
        for (kind, buttons) in [("mouseMoved", 0), ("mousePressed", 1), ("mouseReleased", 0)] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({ "type": kind, "x": x, "y": y, "button": "left",
                        "buttons": buttons, "clickCount": 1 }),
            );
            std::thread::sleep(Duration::from_millis(60));
        }
    }

    /// Polls the page status until `done` holds; panics after `timeout`.
    fn wait_status(
        &mut self,
        what: &str,
        timeout: Duration,
        done: impl Fn(&Value) -> bool,
    ) -> Value {
        let t0 = Instant::now();
        loop {
            let s = self.status();
            if s["phase"] == "error" {
                panic!(
                    "the page reports an error: {s}\n{}",
                    self.console.join("\n")
                );
            }
            if done(&s) {
                return s;
            }
            if t0.elapsed() > timeout {
                panic!(
                    "timed out after {timeout:?} waiting for {what}; status: {s}\n{}",
                    self.console.join("\n")
                );
            }
            std::thread::sleep(Duration::from_millis(250));
        }
    }
}

struct Browser {
    child: Child,
    _profile: PathBuf,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts headless Chromium with `flags`; returns it and its DevTools
/// (port, browser path).
fn launch(chromium: &str, flags: &[&str], tag: &str) -> (Browser, u16, String) {
    let profile = std::env::temp_dir().join(format!(
        "unif-web-chromium-{tag}-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    let _ = std::fs::remove_dir_all(&profile);
    std::fs::create_dir_all(&profile).unwrap();
    let mut cmd = Command::new(chromium);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--remote-debugging-port=0",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-extensions",
        "--no-proxy-server",
        &format!("--window-size={},{}", VIEWPORT.0, VIEWPORT.1),
        &format!("--user-data-dir={}", profile.display()),
    ])
    .args(flags)
    .arg("about:blank")
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    let child = cmd.spawn().expect("starting chromium");
    let browser = Browser {
        child,
        _profile: profile.clone(),
    };
    let port_file = profile.join("DevToolsActivePort");
    let t0 = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&port_file) {
            let mut lines = text.lines();
            if let (Some(port), Some(path)) = (lines.next(), lines.next()) {
                return (browser, port.parse().expect("a port"), path.to_string());
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "chromium did not open DevTools within 60 s"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn view_region(status: &Value, canvas: &Value) -> (u32, u32, u32, u32) {
    let r = &status["view_rect"];
    let x = canvas["x"].as_f64().unwrap() + r[0].as_f64().unwrap();
    let y = canvas["y"].as_f64().unwrap() + r[1].as_f64().unwrap();
    (
        x.ceil() as u32,
        y.ceil() as u32,
        r[2].as_f64().unwrap().floor() as u32,
        r[3].as_f64().unwrap().floor() as u32,
    )
}

/// Fraction of the region's pixels for which `differs` holds.
fn fraction(
    img: &RgbaImage,
    (x0, y0, w, h): (u32, u32, u32, u32),
    differs: impl Fn(u32, u32, [u8; 3]) -> bool,
) -> f64 {
    let mut n = 0usize;
    let mut total = 0usize;
    for y in y0..(y0 + h).min(img.height()) {
        for x in x0..(x0 + w).min(img.width()) {
            let p = img.get_pixel(x, y).0;
            total += 1;
            n += differs(x, y, [p[0], p[1], p[2]]) as usize;
        }
    }
    n as f64 / total.max(1) as f64
}

fn far(a: [u8; 3], b: [u8; 3]) -> bool {
    a.iter()
        .zip(b)
        .any(|(&x, y)| (x as i32 - y as i32).abs() > 24)
}

/// One browser run: a line of figures and the triangle counts of the
/// first and the edited pose's meshes.
fn run_mode(
    chromium: &str,
    url: &str,
    tag: &str,
    flags: &[&str],
    expect_path: &str,
    pick: Option<&Path>,
) -> (String, [u64; 2]) {
    let (_browser, port, path) = launch(chromium, flags, tag);
    let mut cdp = Cdp::connect(port, &path);
    let target = cdp.call("Target.createTarget", json!({ "url": "about:blank" }));
    let attached = cdp.call(
        "Target.attachToTarget",
        json!({ "targetId": target["targetId"], "flatten": true }),
    );
    cdp.session = Some(attached["sessionId"].as_str().unwrap().to_string());
    cdp.call("Runtime.enable", json!({}));
    cdp.call("Page.enable", json!({}));
    cdp.call(
        "Emulation.setDeviceMetricsOverride",
        json!({ "width": VIEWPORT.0, "height": VIEWPORT.1, "deviceScaleFactor": 1, "mobile": false }),
    );
    let t0 = Instant::now();
    cdp.call("Page.navigate", json!({ "url": url }));
    let ready = cdp.wait_status("the first mesh", Duration::from_secs(300), |s| {
        s["phase"] == "ready" && s["meshes"].as_u64().unwrap_or(0) >= 1
    });
    let load_s = t0.elapsed().as_secs_f64();
    let timing = cdp.eval(
        "(() => { const n = performance.getEntriesByType('navigation')[0]; \
         const w = performance.getEntriesByType('resource').find(e => e.name.endsWith('.wasm')); \
         return `DOMContentLoaded ${n.domContentLoadedEventEnd.toFixed(0)} ms, \
         .wasm fetched by ${w ? w.responseEnd.toFixed(0) : '?'} ms`; })()",
    );
    assert_eq!(
        ready["path"], expect_path,
        "{tag}: the page took another path: {ready}"
    );
    // The status JSON is for this test, not for visitors: present in the
    // page but not rendered.
    let shown = cdp.eval(
        "(() => { const s = document.getElementById('status'); const r = s.getBoundingClientRect(); \
         return { hidden: s.hidden, display: getComputedStyle(s).display, h: r.height, w: r.width }; })()",
    );
    assert!(
        shown["hidden"] == true
            && shown["display"] == "none"
            && shown["h"].as_f64() == Some(0.0)
            && shown["w"].as_f64() == Some(0.0),
        "{tag}: the status JSON is visible to visitors: {shown}"
    );
    let banner = cdp.eval("document.getElementById('path').textContent");
    let want = if expect_path == "gpu" {
        "WebGPU compute"
    } else {
        "CPU field"
    };
    assert!(
        banner.as_str().unwrap_or("").contains(want),
        "{tag}: the header does not say which path runs: {banner}"
    );
    let canvas = cdp.eval(
        "(() => { const r = document.getElementById('unif_canvas').getBoundingClientRect(); \
         return { x: r.x, y: r.y, w: r.width, h: r.height }; })()",
    );
    // Rendering is a frame behind the status at most.
    std::thread::sleep(Duration::from_millis(500));
    let before = cdp.screenshot();
    let view = view_region(&ready, &canvas);
    let covered = fraction(&before, view, |_, _, p| far(p, BACKGROUND));
    let dir = std::env::var_os("UNIF_WEB_SCREENSHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_TARGET_TMPDIR")));
    std::fs::create_dir_all(&dir).unwrap();
    before
        .save(dir.join(format!("web-demo-{tag}.png")))
        .unwrap();
    assert!(
        covered > 0.03,
        "{tag}: only {:.2} % of the view differs from the background",
        100.0 * covered
    );

    // Click at 30 % of the left shoulder's Z slider (−72°: the arm drops).
    let s = &ready["slider_rects"][2];
    let x = canvas["x"].as_f64().unwrap() + s[0].as_f64().unwrap() + 0.3 * s[2].as_f64().unwrap();
    let y = canvas["y"].as_f64().unwrap() + s[1].as_f64().unwrap() + 0.5 * s[3].as_f64().unwrap();
    let meshes = ready["meshes"].as_u64().unwrap();
    cdp.click(x, y);
    let t1 = Instant::now();
    let after_status =
        cdp.wait_status("a mesh of the edited pose", Duration::from_secs(300), |s| {
            s["slider_edits"].as_u64().unwrap_or(0) >= 1
                && s["phase"] == "ready"
                && s["meshes"].as_u64().unwrap_or(0) > meshes
        });
    let remesh_s = t1.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(500));
    let after = cdp.screenshot();
    after
        .save(dir.join(format!("web-demo-{tag}-posed.png")))
        .unwrap();
    let changed = fraction(&after, view, |x, y, p| {
        let q = before.get_pixel(x, y).0;
        far(p, [q[0], q[1], q[2]])
    });
    assert!(
        changed > 0.003,
        "{tag}: the slider changed only {:.3} % of the view",
        100.0 * changed
    );

    // Play the built-in motion: frames advance and the (rigidly carried)
    // avatar moves at once, before any new mesh.
    let p = &after_status["play_rect"];
    let x = canvas["x"].as_f64().unwrap() + p[0].as_f64().unwrap() + 0.5 * p[2].as_f64().unwrap();
    let y = canvas["y"].as_f64().unwrap() + p[1].as_f64().unwrap() + 0.5 * p[3].as_f64().unwrap();
    cdp.click(x, y);
    let playing = cdp.wait_status("the motion to play", Duration::from_secs(60), |s| {
        s["playing"] == true && s["motion_frames"].as_u64().unwrap_or(0) >= 5
    });
    let moving = cdp.screenshot();
    moving
        .save(dir.join(format!("web-demo-{tag}-playing.png")))
        .unwrap();
    let moved = fraction(&moving, view, |x, y, p| {
        let q = after.get_pixel(x, y).0;
        far(p, [q[0], q[1], q[2]])
    });
    assert!(
        moved > 0.003,
        "{tag}: playing the motion changed only {:.3} % of the view ({playing})",
        100.0 * moved
    );

    // Open a model through the page's file input: it replaces the demo
    // (and stops the motion) and is meshed.
    if let Some(file) = pick {
        let meshes = playing["meshes"].as_u64().unwrap();
        let root = cdp.call("DOM.getDocument", json!({}));
        let input = cdp.call(
            "DOM.querySelector",
            json!({ "nodeId": root["root"]["nodeId"], "selector": "#model_file" }),
        );
        cdp.call(
            "DOM.setFileInputFiles",
            json!({ "files": [file.display().to_string()], "nodeId": input["nodeId"] }),
        );
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        cdp.wait_status("the picked model's mesh", Duration::from_secs(300), |s| {
            s["model"] == json!(name)
                && s["playing"] == false
                && s["phase"] == "ready"
                && s["meshes"].as_u64().unwrap_or(0) > meshes
        });
    }
    let triangles = [
        ready["triangles"].as_u64().unwrap_or(0),
        after_status["triangles"].as_u64().unwrap_or(0),
    ];
    let line = format!(
        "{tag}: path {} ({}, {}): {timing}, ready {load_s:.1} s after navigation (first mesh at {} ms page time, {} triangles at {}³, {:.0} ms), \
         slider → new mesh {remesh_s:.1} s, {:.1} % of the view covered, {:.1} % changed",
        ready["path"],
        ready["renderer"],
        ready["adapter"],
        ready["first_mesh_at_ms"],
        ready["triangles"],
        ready["resolution"],
        ready["last_mesh_ms"].as_f64().unwrap_or(0.0),
        100.0 * covered,
        100.0 * changed,
    ) + &format!("; after: {} triangles", after_status["triangles"]);
    (line, triangles)
}

#[test]
fn the_page_renders_the_avatar_and_a_slider_changes_it() {
    let dist = std::env::var_os("UNIF_WEB_DIST")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target/web"));
    if !dist.join("unif_web_bg.wasm").is_file() {
        return unavailable(&format!(
            "{} has no built page: run scripts/build-web.sh first",
            dist.display()
        ));
    }
    let chromium = std::env::var("UNIF_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    if Command::new(&chromium).arg("--version").output().is_err() {
        return unavailable(&format!(
            "{chromium} is not installed (apt-get install chromium)"
        ));
    }
    let bytes: u64 = std::fs::read_dir(&dist)
        .unwrap()
        .flatten()
        .filter_map(|e| e.metadata().ok())
        .map(|m| m.len())
        .sum();
    eprintln!(
        "page: {} ({:.2} MiB in all)",
        dist.display(),
        bytes as f64 / 1048576.0
    );
    let server = unif_web::serve::serve(&dist, "127.0.0.1:0".parse().unwrap()).unwrap();
    let url = server.url();
    let webgpu = [
        "--enable-unsafe-webgpu",
        "--enable-features=Vulkan",
        "--use-vulkan=swiftshader",
        "--use-angle=swiftshader",
    ];
    // SwiftShader runs WebGPU compute on these CPU cores: the default 128³
    // takes minutes there, so the test asks for 64³.
    // UNIF_WEB_MODES=webgpu,webgl2 (the default) picks the runs.
    let modes = std::env::var("UNIF_WEB_MODES").unwrap_or_else(|_| "webgpu,webgl2".into());
    let mut counts = Vec::new();
    if modes.contains("webgpu") {
        let (line, t) = run_mode(
            &chromium,
            &format!("{url}?resolution=64"),
            "webgpu",
            &webgpu,
            "gpu",
            None,
        );
        eprintln!("{line}");
        counts.push(t);
    }
    if modes.contains("webgl2") {
        // A copy of the demo under another name, to open from the page.
        let picked = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("picked-demo.unif");
        std::fs::write(&picked, unif_web::DEMO_MODEL).unwrap();
        let (line, t) = run_mode(&chromium, &url, "webgl2", &[], "cpu", Some(&picked));
        eprintln!("{line}");
        counts.push(t);
    }
    // Both paths mesh the same poses at 64³: WGSL on WebGPU and the CPU
    // evaluator in wasm must agree (the native parity tests allow 1e-4 m
    // per value; a sign flip at a node changes a few triangles at most).
    if let [g, c] = counts[..] {
        for k in 0..2 {
            let (a, b) = (g[k] as f64, c[k] as f64);
            assert!(
                (a - b).abs() <= 0.02 * b,
                "WebGPU meshed {a} triangles, the CPU path {b}"
            );
        }
    }
}
