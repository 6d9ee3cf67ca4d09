//! `--device wgpu|cuda` where the build lacks the feature (or the machine
//! the adapter or driver) stops at start with an error naming the device,
//! never a panic, and before the run folder is written.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::process::Command;

use unif_train::config::DeviceChoice;
use unif_train::device::{DeviceError, is_built, is_cpu, open};
use unif_train::fused_kernel::BLOCK_ROWS;

/// `unif-train-bench` run with `args`, without backtraces.
fn run_bench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unif-train-bench"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

#[test]
fn a_device_not_built_is_a_clear_error() {
    for (choice, name) in [(DeviceChoice::Wgpu, "wgpu"), (DeviceChoice::Cuda, "cuda")] {
        match open(choice) {
            Ok(d) => {
                assert!(is_built(choice));
                assert!(d.description.starts_with(name), "{}", d.description);
            }
            Err(e @ DeviceError::NotBuilt { .. }) => {
                assert!(!is_built(choice));
                let m = e.to_string();
                assert!(
                    m.contains(&format!("'{name}'")) && m.contains(&format!("--features {name}")),
                    "{m}"
                );
            }
            Err(e @ DeviceError::Unavailable { .. }) => {
                assert!(is_built(choice));
                assert!(e.to_string().contains(&format!("'{name}'")), "{e}");
            }
        }
    }
    assert!(open(DeviceChoice::Cpu).is_ok());
}

/// The CPU-only fused APS op is chosen by `is_cpu`: the CPU device with
/// and without autodiff, and no other device this build and machine open.
#[test]
fn is_cpu_tells_the_cpu_backend_from_the_others() {
    let cpu = open(DeviceChoice::Cpu).unwrap().device;
    assert!(is_cpu(&cpu) && is_cpu(&cpu.clone().autodiff()));
    for choice in [DeviceChoice::Wgpu, DeviceChoice::Cuda] {
        if let Ok(d) = open(choice) {
            assert!(!is_cpu(&d.device) && !is_cpu(&d.device.autodiff()));
        }
    }
}

#[test]
fn the_cli_refuses_an_unavailable_device_before_writing_anything() {
    // cuda is not built in the test configurations CI runs (see
    // docs/training.md), so this exercises the refusal path of the binary.
    if is_built(DeviceChoice::Cuda) {
        eprintln!("cuda is built here; the refusal path is covered by the unit test above");
        return;
    }
    let dir = std::env::temp_dir().join(format!("unif-train-device-{}", std::process::id()));
    let out = dir.join("run");
    let out_arg = out.to_str().unwrap().to_string();
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/demo.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_unif-train"))
        .args([config, "--device", "cuda", "--out-dir", &out_arg])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("'cuda'") && stderr.contains("--features cuda"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists(), "the run folder was created");
    std::fs::remove_dir_all(&dir).ok();
}

/// The clock probe's chain of dependent adds runs at one add a cycle: a
/// loop the compiler or the assembler made shorter would read far above
/// any core's clock, a loop that did not end would hang.
#[test]
fn the_clock_probe_reads_a_core_clock() {
    let ghz = unif_train::bench::core_clock_ghz(0.2);
    if cfg!(target_arch = "x86_64") {
        let g = ghz.expect("measured on x86-64");
        assert!((0.2..8.0).contains(&g), "{g} GHz");
    } else {
        assert_eq!(ghz, None);
    }
}

#[test]
fn the_bench_refuses_an_empty_batch_before_measuring() {
    for (args, key) in [
        (["--points", "0"], "sampling.surface_points = 0"),
        (["--frames", "0"], "schedule.frames_per_batch = 0"),
        (["--width", "0"], "model.width = 0"),
        (
            ["--negligible", "1.5"],
            "model.fused_negligible_gradient = 1.5 must be finite and in [0, 1)",
        ),
        (["--negligible", "0,x"], "'x'"),
        (["--rounds", "0"], "nothing would run"),
        (["--cores", "0"], "at least one CPU is needed"),
        (["--cores", "100000"], "this process may run on"),
    ] {
        let o = run_bench(&[&args[..], &["--steps", "1", "--sgemm-seconds", "0"]].concat());
        let stderr = String::from_utf8_lossy(&o.stderr);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(!o.status.success(), "{args:?}: {stdout}");
        assert!(
            stderr.contains(key) && stderr.contains(&args.join(" ")),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(!stdout.contains("step 0"), "{args:?}: a step ran: {stdout}");
    }
    // Refused before the device is opened: --steps 0 (the loop above
    // times one step), and a JSON path whose folder is missing (it was
    // found when writing, after every variant had run).
    for (args, says) in [
        (&["--steps", "0"][..], "--steps 0: no step would be timed"),
        (
            &["--json", "/nonexistent/unif/x.json"][..],
            "--json /nonexistent/unif/x.json",
        ),
    ] {
        let o = run_bench(&[args, &["--sgemm-seconds", "0"]].concat());
        let stderr = String::from_utf8_lossy(&o.stderr);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(!o.status.success(), "{args:?}: {stdout}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
        assert!(
            !stdout.contains("device "),
            "{args:?} opened the device: {stdout}"
        );
    }
}

/// `--cores 1` pins the whole process (rayon's pool, burn's device) to one
/// CPU before any thread starts, says which, and writes it and every field
/// `scripts/cpu-step-check.sh` reads to the JSON.
#[test]
fn the_bench_pins_itself_to_the_cores_asked_for() {
    let json = std::env::temp_dir().join(format!("unif-bench-cores-{}.json", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_unif-train-bench"))
        .args([
            "--cores", "1", "--mlp", "fused", "--frames", "1", "--points", "100",
        ])
        .args([
            "--width",
            "16",
            "--steps",
            "1",
            "--sgemm-seconds",
            "0.05",
            "--json",
        ])
        .arg(&json)
        .env("RUST_BACKTRACE", "0")
        .env_remove("RAYON_NUM_THREADS")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for line in [
        "device cpu: burn-flex, 1 threads",
        "1 logical CPUs, rayon threads 1",
        "pinned (--cores 1) to logical CPUs ",
        &format!(" G elements/s on {BLOCK_ROWS}×16 blocks, 1 threads ("),
    ] {
        assert!(stdout.contains(line), "no '{line}' in {stdout}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    std::fs::remove_file(&json).ok();
    assert_eq!(doc["threads"], 1);
    assert_eq!(
        doc["pinned_cpus"].as_array().map(Vec::len),
        Some(1),
        "{doc}"
    );
    assert!(
        doc["logical_cpus_before_pinning"].as_u64() >= Some(1),
        "{doc}"
    );
    assert!(doc["pinned_spread"].is_string(), "{doc}");
    // The rates of the path it ran, measured in the same run: sgemm and
    // the activation, both positive.
    for (key, rate) in [
        ("sgemm_gflops", "gflops"),
        ("activation_gelements_per_s", "gelements_per_s"),
    ] {
        let simd = doc["runs"][0]["simd"].as_str().unwrap_or("?");
        let of_run = doc[key]
            .as_array()
            .and_then(|a| a.iter().find(|x| x["path"] == simd))
            .and_then(|x| x[rate].as_f64());
        assert!(of_run > Some(0.0), "{key} of '{simd}': {doc}");
    }
    for key in [
        "cpu",
        "frames",
        "points_per_frame",
        "width",
        "load_average_before",
    ] {
        assert!(!doc[key].is_null(), "{key} missing: {doc}");
    }
    for key in ["core_clock_ghz_before", "core_clock_ghz_after"] {
        assert!(doc.get(key).is_some(), "{key} missing: {doc}");
    }
    let run = &doc["runs"][0];
    for key in [
        "simd",
        "min_s",
        "median_s",
        "peak_rss_mib",
        "kernel_matmul_gflop",
    ] {
        assert!(!run[key].is_null(), "runs[0].{key} missing: {doc}");
    }
    // The setup's summary over its rounds, which the script reports: one
    // round here, so the run's own figures.
    let setup = &doc["setups"][0];
    for key in [
        "simd",
        "rounds",
        "min_s",
        "median_of_medians_s",
        "peak_rss_mib",
    ] {
        assert!(!setup[key].is_null(), "setups[0].{key} missing: {doc}");
    }
    assert_eq!(setup["rounds"], 1);
    assert_eq!(setup["median_of_medians_s"], run["median_s"]);
    assert_eq!(setup["min_s"], run["min_s"]);
}

/// A composite batch far beyond any machine's memory (64 frames × 15 000
/// points: about 450 GiB by the bench's estimate) is refused with the
/// estimate and what is available, before a step runs, instead of the
/// kernel killing the process halfway; a small one runs.
#[test]
fn the_bench_refuses_a_composite_batch_larger_than_memory() {
    let run = |frames: &str, points: &str| {
        run_bench(&[
            "--mlp",
            "composite",
            "--frames",
            frames,
            "--points",
            points,
            "--steps",
            "1",
            "--sgemm-seconds",
            "0",
        ])
    };
    let o = run("64", "5000");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{stdout}");
    assert!(
        stderr.contains("--mlp composite: the composite step at --frames 64 --points 5000")
            && stderr.contains("GiB available"),
        "{stderr}"
    );
    assert!(!stdout.contains("step 0"), "a step ran: {stdout}");
    let o = run("1", "100");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("composite step 0"),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Training through the composite of burn ops (`model.fused_mlp = false`)
/// on the CPU with a batch far beyond any machine's memory (4 frames × 3
/// million points: terabytes by the estimate) is refused with the
/// estimate and what is available, before the run folder is written.
#[test]
fn the_cli_refuses_a_composite_batch_larger_than_memory_before_writing_anything() {
    let dir = std::env::temp_dir().join(format!("unif-train-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("huge.toml");
    std::fs::write(
        &config,
        "[data]\nkind = \"synthetic_demo\"\n\n[sampling]\nsurface_points = 1000000\n\
         near_points = 1000000\nuniform_points = 1000000\n\n[model]\nwidth = 64\n\
         fused_mlp = false\n\n[schedule]\nepochs = 1\nframes_per_batch = 4\n",
    )
    .unwrap();
    let out = dir.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_unif-train"))
        .arg(&config)
        .arg("--out-dir")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(
        stderr.contains("huge.toml")
            && stderr.contains("model.fused_mlp = false")
            && stderr.contains("3000000 points a frame")
            && stderr.contains("GiB available"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists(), "the run folder was created");
    std::fs::remove_dir_all(&dir).ok();
}
