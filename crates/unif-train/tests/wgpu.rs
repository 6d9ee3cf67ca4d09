//! Training on `--device wgpu` (lavapipe in CI) against the CPU (burn-flex):
//! a tiny run (4 capsule-body frames, 300 + 200 + 100 points per frame,
//! width 16, 2 frames per batch) trains 3 steps on both devices from the
//! same seed and the loss terms of every step agree.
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
use unif_train::losses::{LossConfig, TERM_COUNT, TERM_NAMES, TermValues};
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
        // The interior and support terms on, so that their masks and hinges
        // are compared too.
        loss: LossConfig {
            interior: 1.0,
            support: 1.0,
            ..Default::default()
        },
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
fn three_steps(cfg: TrainConfig, device: Device) -> Vec<TermValues> {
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
    // The GPU's fused op (CubeCL kernels, the default on wgpu) is checked
    // against the CPU composite with the same tolerances.
    let on_gpu = three_steps(tiny_config(false), gpu.clone().autodiff());
    let on_gpu_fused = three_steps(tiny_config(true), gpu.autodiff());
    let on_cpu = three_steps(tiny_config(false), Device::flex().autodiff());
    let on_cpu_fused = three_steps(tiny_config(true), Device::flex().autodiff());
    let mut worst = 0.0f64;
    let mut worst_gpu_fused = 0.0f64;
    for (step, ((g, c), f)) in on_gpu.iter().zip(&on_cpu).zip(&on_cpu_fused).enumerate() {
        let gf = &on_gpu_fused[step];
        for k in 0..TERM_COUNT {
            let rel = |a: f64, b: f64| (a - b).abs() / (b.abs() + 1e-4);
            let (d, d_fused) = (rel(g[k], c[k]), rel(g[k], f[k]));
            let d_gf = rel(gf[k], c[k]);
            eprintln!(
                "step {step} {:<16} wgpu {:>12.6e} wgpu-fused {:>12.6e} cpu {:>12.6e} cpu-fused {:>12.6e} rel {d:.1e} / {d_fused:.1e} / {d_gf:.1e}",
                TERM_NAMES[k], g[k], gf[k], c[k], f[k]
            );
            worst = worst.max(d).max(d_fused);
            worst_gpu_fused = worst_gpu_fused.max(d_gf);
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
                d < tol && d_fused < tol && d_gf < tol,
                "step {step} term {}: wgpu {} / wgpu fused {} vs cpu {} / cpu fused {}",
                TERM_NAMES[k],
                g[k],
                gf[k],
                c[k],
                f[k]
            );
        }
    }
    let _ = writeln!(
        std::io::stderr(),
        "wgpu vs cpu, 3 steps × {TERM_COUNT} loss terms: worst relative difference {worst:.2e}; wgpu fused vs cpu composite {worst_gpu_fused:.2e}"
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
    // Written by the fused CPU op, resumed by the fused op on wgpu (its
    // CubeCL kernels, the default there) and by the composite on wgpu.
    let mut cpu = Trainer::new(tiny_config(true), data.clone(), Device::flex().autodiff());
    cpu.train_step(0, &[0, 1]).unwrap();
    let dir = std::env::temp_dir().join(format!("unif-train-wgpu-resume-{}", std::process::id()));
    let ckpt = dir.join("checkpoint.ckpt");
    cpu.save_checkpoint(&ckpt).unwrap();
    let next_cpu = cpu.train_step(0, &[2, 3]).unwrap();
    let mut next = Vec::new();
    for fused in [true, false] {
        let mut gpu_run = Trainer::new(tiny_config(fused), data.clone(), gpu.clone().autodiff());
        gpu_run.resume(&ckpt).unwrap();
        next.push((fused, gpu_run.train_step(0, &[2, 3]).unwrap()));
    }
    std::fs::remove_dir_all(&dir).ok();
    for (fused, next_gpu) in next {
        for k in 0..TERM_COUNT {
            let rel = (next_gpu[k] - next_cpu[k]).abs() / (next_cpu[k].abs() + 1e-4);
            // Same parameters and Adam state: rounding only, as at step 0 of the
            // 3-step test (measured on lavapipe: ≤ 1e-6).
            assert!(
                rel < 2e-5,
                "{} (wgpu fused: {fused}): wgpu {} vs cpu {}",
                TERM_NAMES[k],
                next_gpu[k],
                next_cpu[k]
            );
        }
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
            // As in a headless shell: a wgpu run sets a private one, so
            // libwayland's false "XDG_RUNTIME_DIR is invalid" stays away.
            .env_remove("XDG_RUNTIME_DIR")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        let _ = writeln!(std::io::stderr(), "{vars:?}: {}", stderr.trim());
        assert!(!o.status.success(), "{vars:?}: {stderr}");
        assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{vars:?}: {stderr}");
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
    // The demo config with the part MLPs as the composite of burn ops, whose
    // tangent activations are the 205 MB buffer (the fused op's scratch is
    // held below 128 MiB, so it would not fault here).
    let demo = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/demo.toml"
    ))
    .unwrap();
    assert!(demo.contains("[model]\n"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("demo-composite.toml");
    std::fs::write(
        &config,
        demo.replace("[model]\n", "[model]\nfused_mlp = false\n"),
    )
    .unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_unif-train"))
        .arg(&config)
        .args(["--device", "wgpu", "--epochs", "1", "--out-dir"])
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
    // cubecl reports a failed allocation at the first read that waits on
    // the failed work: the loss terms when the forward faulted, or the
    // parameters the checkpoint reads first when the backward did (which
    // one comes first depends on the memory pool; both were seen here).
    assert!(
        stderr.contains("device wgpu: ")
            && (stderr.contains("failed while reading the loss terms of epoch 0, step ")
                || stderr.contains("failed while reading parameter "))
            && stderr.contains("the last good checkpoint is kept"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!ckpt_written, "a checkpoint was written from a failed step");
}

/// The GPU op's cases (they need the `wgpu` feature's `fused_cube`).
#[cfg(feature = "wgpu")]
mod fused_gpu {
    use super::*;

    /// One case of the GPU fused op against the composite on the same device.
    #[derive(Debug, Clone, Copy)]
    struct OpCase {
        width: usize,
        skip: bool,
        rows: usize,
        /// Workgroups a part's rows are split into at most (`None`: automatic);
        /// 2 makes one workgroup walk several blocks of rows.
        chunks: Option<usize>,
    }

    /// Worst |Δ| / max |reference| of each compared quantity of one case.
    fn op_case(gpu: &Device, case: OpCase) -> Vec<(String, f32)> {
        use burn::tensor::{Tensor, TensorData};
        use rand::{RngExt, SeedableRng, rngs::StdRng};
        use unif_train::net::{UnifNet, grouped_mlp_tangents};
        let m = unif_core::fixtures::model(&unif_core::fixtures::ModelCase {
            seed: 5 + case.rows as u64,
            width: case.width,
            skip: case.skip,
            softplus_beta: 100.0,
            ..Default::default()
        });
        let arch = m.sdf.arch.clone();
        let (parts, rows, ni) = (m.part_count(), case.rows, arch.input_dim);
        let mut rng = StdRng::seed_from_u64(case.rows as u64 * 31 + case.width as u64);
        // Coordinates within ±0.3 m of the bone frame's origin, latents ±1.
        let x: Vec<f32> = (0..parts * rows * ni)
            .map(|k| {
                if k % ni < 3 {
                    rng.random_range(-0.3..0.3)
                } else {
                    rng.random_range(-1.0..1.0)
                }
            })
            .collect();
        let weights: Vec<f32> = (0..parts * rows * 4)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let device = gpu.clone().autodiff();
        let skip = arch
            .skip_layers
            .first()
            .copied()
            .unwrap_or(arch.hidden.len());
        let run = |fused: bool| {
            let net = UnifNet::from_core(&m, true, &device);
            let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [parts, rows, ni]), &device)
                .require_grad();
            let out = if fused {
                unif_train::fused_cube::force_chunks(case.chunks);
                unif_train::fused::fused_mlp(
                    xt.clone(),
                    net.packed_sdf_weights(),
                    arch.hidden[0],
                    arch.hidden.len(),
                    skip,
                    arch.softplus_beta,
                    unif_train::fused_kernel::NEGLIGIBLE_GRADIENT,
                    std::sync::Arc::default(),
                )
            } else {
                // Tangent rows: e_k for the three coordinates, direction-major.
                let e: Vec<f32> = (0..3 * rows * ni)
                    .map(|k| if k % ni == k / (rows * ni) { 1.0 } else { 0.0 })
                    .collect();
                let t = Tensor::<3>::from_data(TensorData::new(e, [1, 3 * rows, ni]), &device)
                    .expand([parts, 3 * rows, ni]);
                let (v, t) = grouped_mlp_tangents(&net.sdf, &arch, xt.clone(), t);
                let t = t.reshape([parts, 3, rows]).swap_dims(1, 2);
                Tensor::cat(vec![v, t], 2)
            };
            let w =
                Tensor::<3>::from_data(TensorData::new(weights.clone(), [parts, rows, 4]), &device);
            let loss = (out.clone() * w).sum();
            let grads = loss.backward();
            let v = |t: Tensor<3>| t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
            let mut got = vec![
                (
                    "f".to_string(),
                    v(out.clone().slice([0..parts, 0..rows, 0..1])),
                ),
                ("∂f/∂x̄".to_string(), v(out.slice([0..parts, 0..rows, 1..4]))),
                (
                    "x̄ grad".to_string(),
                    v(Tensor::from_inner(xt.grad(&grads).unwrap())),
                ),
            ];
            for (l, layer) in net.sdf.iter().enumerate() {
                let g = |t: Tensor<3>| v(Tensor::from_inner(t.grad(&grads).unwrap()));
                got.push((format!("sdf.{l}.v"), g(layer.v.val())));
                got.push((format!("sdf.{l}.b"), g(layer.b.val())));
                if let Some(gain) = &layer.g {
                    got.push((format!("sdf.{l}.g"), g(gain.val())));
                }
            }
            got
        };
        let reference = run(false);
        let fused = run(true);
        unif_train::fused_cube::force_chunks(None);
        reference
            .into_iter()
            .zip(fused)
            .map(|((name, r), (_, f))| {
                let scale = r.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
                let worst = r
                    .iter()
                    .zip(&f)
                    .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    f.iter().all(|v| v.is_finite()),
                    "{case:?} {name}: not finite"
                );
                (name, worst / scale)
            })
            .collect()
    }

    /// Runs every case and asserts the tolerances (see the test).
    pub fn check_all(gpu: &Device) {
        let block = unif_train::fused_cube::BLOCK;
        let mut cases = Vec::new();
        for (width, skip) in [(16, true), (16, false), (64, true), (64, false)] {
            for (rows, chunks) in [(block / 2 + 5, None), (block, None), (block + 1, None)] {
                cases.push(OpCase {
                    width,
                    skip,
                    rows,
                    chunks,
                });
            }
            // 4 blocks, the last with 7 rows, through 1 or 2 workgroups a part
            // (4 or 2 rounds of launches of the backward, the forward's
            // workgroups walking 4 or 2 blocks).
            for chunks in [1, 2] {
                cases.push(OpCase {
                    width,
                    skip,
                    rows: 3 * block + 7,
                    chunks: Some(chunks),
                });
            }
        }
        let mut worst: Vec<(String, f32)> = Vec::new();
        for case in cases {
            let got = op_case(gpu, case);
            for (name, rel) in &got {
                let tol = match name.as_str() {
                    "f" | "∂f/∂x̄" => 1e-5,
                    _ => 1e-4,
                };
                eprintln!("{case:?} {name}: max |Δ| / scale = {rel:.2e} (tolerance {tol:.0e})");
                assert!(
                    *rel <= tol,
                    "{case:?} {name}: fused differs by {rel:.2e} of the scale"
                );
                let group = name.split('.').take(2).collect::<Vec<_>>().join(".");
                let group = if name.starts_with("sdf.") {
                    format!("sdf.*.{}", name.rsplit('.').next().unwrap())
                } else {
                    group
                };
                match worst.iter_mut().find(|(n, _)| *n == group) {
                    Some((_, w)) => *w = w.max(*rel),
                    None => worst.push((group, *rel)),
                }
            }
        }
        let _ = writeln!(
            std::io::stderr(),
            "fused GPU op vs composite on wgpu, worst relative differences: {worst:?}"
        );
    }
}

/// The fused op's GPU kernels (`fused_cube`) against the composite of burn
/// ops on the same wgpu device: f, ∂f/∂x̄, and the gradients of a random
/// linear loss of all four outputs with respect to x̄ and to every layer's
/// V, gain and bias (θ through weight normalisation). Rows below, at and
/// above the kernels' block of 64 rows, with one workgroup walking several
/// blocks (chunks forced to 2) and a partial last block; widths 16 and 64;
/// with and without the skip layer; Softplus β = 100 (the paper's).
///
/// Tolerances, relative to the largest |reference value| of each quantity:
/// f and ∂f/∂x̄ 1e-5 (f32 sums of ≤ 64 products in another order, ~√64·6e-8
/// a layer over 9 layers, the composite's matmuls tiled differently);
/// every gradient (x̄ and the parameters) 1e-4: second-order terms through
/// σ' = βσ(1−σ) ≤ 25 amplify rounding, and the weight gradients are sums
/// over all rows of a part. Measured on lavapipe (llvmpipe, LLVM 15): worst
/// 5.3e-7 (f), 9.3e-7 (∂f/∂x̄), 1.7e-6 (x̄), 2.9e-6 (parameters), so the
/// margins are 19×, 11×, 58× and 35×; a wrong term of the hand-written
/// backward is off by O(1) of the scale.
#[test]
fn fused_gpu_op_matches_the_composite_on_wgpu() {
    let Some(gpu) = wgpu_or_skip("fused_gpu_op_matches_the_composite_on_wgpu") else {
        return;
    };
    #[cfg(feature = "wgpu")]
    fused_gpu::check_all(&gpu);
    // Unreachable without the feature: `device::open` refuses wgpu there.
    #[cfg(not(feature = "wgpu"))]
    let _ = gpu;
}
