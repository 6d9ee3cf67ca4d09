//! Training on `--device wgpu` (lavapipe in CI) against the CPU (burn-flex):
//! a tiny run (4 capsule-body frames, 300 + 200 + 100 points per frame,
//! width 16, 2 frames per batch) trains 3 steps on both devices from the
//! same seed and the nine loss terms of every step agree.
//!
//! `wgpu` is a default feature of unif-train, so the README's `cargo test
//! --release --workspace` runs these. Built without it
//! (`--no-default-features`) or without a wgpu adapter, the tests fail under
//! `CI=true` and otherwise say on the terminal that they were skipped.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::io::Write;

use unif_core::fixtures::unavailable;

use burn::tensor::Device;
use unif_core::{PartTable, Skeleton};
use unif_data::SamplingConfig;
use unif_train::config::{
    DataConfig, DeviceChoice, ModelConfig, RunConfig, ScheduleConfig, TrainConfig,
};
use unif_train::device;
use unif_train::losses::{LossConfig, TERM_NAMES};
use unif_train::toy::capsule_frames;
use unif_train::trainer::{TrainData, Trainer};

fn tiny_config(fused: bool) -> TrainConfig {
    TrainConfig {
        data: DataConfig::Sequence {
            manifest: "toy".into(),
        },
        split: None,
        sampling: SamplingConfig {
            surface_points: 300,
            near_points: 200,
            uniform_points: 100,
            ..Default::default()
        },
        model: ModelConfig {
            width: 16,
            fused_mlp: fused,
            ..Default::default()
        },
        loss: LossConfig::default(),
        schedule: ScheduleConfig {
            epochs: 1,
            frames_per_batch: 2,
            lr: 3e-3,
            ..Default::default()
        },
        run: RunConfig {
            seed: 11,
            ..Default::default()
        },
    }
}

/// The wgpu device, or `None` (after saying so) where there is no adapter
/// or the build lacks the feature.
fn wgpu_or_skip(test: &str) -> Option<Device> {
    match device::open(DeviceChoice::Wgpu) {
        Ok(d) => {
            eprintln!("{test}: {}", d.description);
            Some(d.device)
        }
        Err(e) => {
            unavailable(test, &e.to_string());
            None
        }
    }
}

/// Whether the `unif-train` binary has the wgpu backend (said if not).
fn wgpu_built_or_skip(test: &str) -> bool {
    let built = device::is_built(DeviceChoice::Wgpu);
    if !built {
        unavailable(test, "unif-train was built without the wgpu feature");
    }
    built
}

/// Loss terms of 3 steps (the same two batches of frames each epoch order).
fn three_steps(cfg: TrainConfig, device: Device) -> Vec<[f64; 9]> {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let frames = capsule_frames(&s, 4, 2000, 3);
    let mut tr = Trainer::new(cfg, TrainData::new(s, t, frames).unwrap(), device);
    [[0usize, 1], [2, 3], [1, 2]]
        .iter()
        .map(|ids| tr.train_step(0, ids).unwrap())
        .collect()
}

#[test]
fn three_steps_on_wgpu_match_the_cpu() {
    let Some(gpu) = wgpu_or_skip("three_steps_on_wgpu_match_the_cpu") else {
        return;
    };
    // The composite of burn ops on both devices: the same graph, so the only
    // differences are f32 rounding (reduction order of matmuls and sums,
    // exp/log implementations) — and the fused CPU op as a second reference.
    let on_gpu = three_steps(tiny_config(false), gpu.autodiff());
    let on_cpu = three_steps(tiny_config(false), Device::flex().autodiff());
    let on_cpu_fused = three_steps(tiny_config(true), Device::flex().autodiff());
    let mut worst = 0.0f64;
    for (step, ((g, c), f)) in on_gpu.iter().zip(&on_cpu).zip(&on_cpu_fused).enumerate() {
        for k in 0..9 {
            let rel = |a: f64, b: f64| (a - b).abs() / (b.abs() + 1e-4);
            let (d, d_fused) = (rel(g[k], c[k]), rel(g[k], f[k]));
            eprintln!(
                "step {step} {:<16} wgpu {:>12.6e} cpu {:>12.6e} cpu-fused {:>12.6e} rel {d:.1e} / {d_fused:.1e}",
                TERM_NAMES[k], g[k], c[k], f[k]
            );
            worst = worst.max(d).max(d_fused);
            // Step 0 is the same parameters on two devices, so only f32
            // rounding differs: the reduction order of the matmuls (sums of
            // ≤ 64 products, tiled on the GPU) and of the loss means (sums of
            // ≤ 1200 terms), exp/log/sqrt implementations. Each sum is good
            // to ~√n·2⁻²⁴ ≈ 2e-6 relative; measured on lavapipe (llvmpipe,
            // LLVM 15) the worst term differs by 4.7e-7, so 2e-5 leaves 40×.
            // Steps 1–2 follow Adam updates: the first Adam step moves every
            // parameter by ≈ lr·sign(g), so a parameter whose gradient is at
            // f32 noise level may move the other way on the other device and
            // the difference grows with each step (measured: worst 1.4e-6 at
            // step 1, 2.4e-5 at step 2). Those parameters hardly affect the
            // loss; 2e-3 (+1e-4 absolute floor in the denominator, for terms
            // near zero) leaves 80× over the measurement without hiding a real
            // error — a wrong gradient on either device changes the terms by
            // > 1e-2 after one step at lr = 3e-3.
            let tol = if step == 0 { 2e-5 } else { 2e-3 };
            assert!(
                d < tol && d_fused < tol,
                "step {step} term {}: wgpu {} vs cpu {} / cpu fused {}",
                TERM_NAMES[k],
                g[k],
                c[k],
                f[k]
            );
        }
    }
    let _ = writeln!(
        std::io::stderr(),
        "wgpu vs cpu, 3 steps × 9 loss terms: worst relative difference {worst:.2e}"
    );
}

#[test]
fn a_cpu_checkpoint_resumes_on_wgpu() {
    let Some(gpu) = wgpu_or_skip("a_cpu_checkpoint_resumes_on_wgpu") else {
        return;
    };
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let frames = capsule_frames(&s, 4, 2000, 3);
    let data = TrainData::new(s, t, frames).unwrap();
    // Written by the fused CPU op, resumed by the composite on wgpu.
    let mut cpu = Trainer::new(tiny_config(true), data.clone(), Device::flex().autodiff());
    cpu.train_step(0, &[0, 1]).unwrap();
    let dir = std::env::temp_dir().join(format!("unif-train-wgpu-resume-{}", std::process::id()));
    let ckpt = dir.join("checkpoint.ckpt");
    cpu.save_checkpoint(&ckpt).unwrap();
    let next_cpu = cpu.train_step(0, &[2, 3]).unwrap();
    let mut gpu_run = Trainer::new(tiny_config(false), data, gpu.autodiff());
    gpu_run.resume(&ckpt).unwrap();
    let next_gpu = gpu_run.train_step(0, &[2, 3]).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    for k in 0..9 {
        let rel = (next_gpu[k] - next_cpu[k]).abs() / (next_cpu[k].abs() + 1e-4);
        // Same parameters and Adam state: rounding only, as at step 0 of the
        // 3-step test (measured on lavapipe: ≤ 1e-6).
        assert!(
            rel < 2e-5,
            "{}: wgpu {} vs cpu {}",
            TERM_NAMES[k],
            next_gpu[k],
            next_cpu[k]
        );
    }
}

/// `--device wgpu` where no adapter matches what was asked stops at start:
/// an error naming the device and the selector, no panic, no run folder.
/// The selector asked for is the 100th discrete GPU (through cubecl's
/// `CUBECL_WGPU_DEFAULT_DEVICE`), which no machine has; a second case hides
/// every driver: Vulkan (`VK_ICD_FILENAMES`) and EGL, wgpu's OpenGL
/// fallback (`__EGL_VENDOR_LIBRARY_FILENAMES`), each naming a file that does
/// not exist.
#[test]
fn an_unavailable_wgpu_adapter_is_a_clear_error_at_start() {
    if !wgpu_built_or_skip("an_unavailable_wgpu_adapter_is_a_clear_error_at_start") {
        return;
    }
    let dir = std::env::temp_dir().join(format!("unif-train-no-adapter-{}", std::process::id()));
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/demo.toml");
    let no_file = "/nonexistent/unif-no-such-driver.json";
    let cases: [(Vec<(&str, &str)>, &str); 2] = [
        (
            vec![("CUBECL_WGPU_DEFAULT_DEVICE", "DiscreteGpu(99)")],
            "No adapter available for WgpuDevice { kind: DiscreteGpu(99)",
        ),
        (
            vec![
                ("VK_ICD_FILENAMES", no_file),
                ("__EGL_VENDOR_LIBRARY_FILENAMES", no_file),
            ],
            "No adapter available for WgpuDevice { kind: DefaultDevice",
        ),
    ];
    for (k, (vars, names)) in cases.into_iter().enumerate() {
        let out = dir.join(format!("run-{k}"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_unif-train"))
            .args([config, "--device", "wgpu", "--out-dir"])
            .arg(&out)
            .envs(vars.iter().copied())
            .env_remove("VK_DRIVER_FILES")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        let _ = writeln!(std::io::stderr(), "{vars:?}: {}", stderr.trim());
        assert!(!o.status.success(), "{vars:?}: {stderr}");
        assert!(
            stderr.contains("device 'wgpu' was asked for, but it cannot be opened")
                && stderr.contains(names),
            "{vars:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{vars:?}: {stderr}");
        assert!(!out.exists(), "{vars:?}: the run folder was created");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A device fault mid-run is an error naming the device and what it was
/// doing, never a panic, and no checkpoint comes from the failed step. The
/// fault here is real, not injected: with no Vulkan driver visible, wgpu
/// falls back to Mesa's llvmpipe through OpenGL (EGL), whose storage-buffer
/// limit (128 MiB on Mesa 22) is below a 205 MB buffer the demo config's
/// batch needs, so the first read of the loss terms reports the failed
/// allocation. Without that GL adapter (no EGL) the case cannot be made:
/// it says so, and fails under `CI=true` (`.ci/run` installs libegl-mesa0).
#[test]
fn a_device_fault_mid_run_is_a_clear_error() {
    let test = "a_device_fault_mid_run_is_a_clear_error";
    if !wgpu_built_or_skip(test) {
        return;
    }
    let dir = std::env::temp_dir().join(format!("unif-train-gl-fault-{}", std::process::id()));
    let out = dir.join("run");
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/demo.toml");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_unif-train"))
        .args([config, "--device", "wgpu", "--epochs", "1", "--out-dir"])
        .arg(&out)
        .env("VK_ICD_FILENAMES", "/nonexistent/unif-no-such-icd.json")
        .env_remove("VK_DRIVER_FILES")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let _ = writeln!(std::io::stderr(), "{}", stderr.trim());
    let on_gl = stderr.contains("(Gl, ");
    let ckpt = out.join("checkpoint.ckpt");
    let ckpt_written = ckpt.exists();
    std::fs::remove_dir_all(&dir).ok();
    if !on_gl {
        unavailable(test, &format!("no GL adapter to fault on: {stderr}"));
        return;
    }
    assert!(!o.status.success(), "{stderr}");
    assert!(
        stderr.contains("device wgpu: ")
            && stderr.contains("failed while reading the loss terms of epoch 0, step 0")
            && stderr.contains("the last good checkpoint is kept"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!ckpt_written, "a checkpoint was written from a failed step");
}
