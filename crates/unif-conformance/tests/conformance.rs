//! The conformance suite: one table of cases, run against every port of
//! the model (`unif_conformance::Port`), each compared with the unif-core
//! reference within a stated tolerance. The cases cross part-network widths
//! (16, 64), the skip layer on and off, and APS modes (exact Jacobian,
//! ∂w/∂x excluded, rigid parts), with row counts below, at and above every
//! block size of the batched ports (CPU field: 4-point tiles, 64-point
//! blocks; WGSL: 256-point workgroup blocks; fused op: 256-row blocks, rows
//! = points + the frame's limit points; its GPU kernels: 64-row blocks),
//! from the shared seeded fixtures of
//! `unif_core::fixtures` (points near the posed joints, where APS blends and
//! parts compete).
//!
//! It prints one line per port (cases run, worst differences) and, for a
//! port that cannot run here, why; under `CI=true` a missing port (no
//! Vulkan adapter for the WGSL field or burn's wgpu backend) is a failure.
//!
//! Tolerances (absolute; metres for values, dimensionless for gradients):
//! - CPU field and WGSL (both of its weight sources), F and f_n: 1e-5 m —
//!   the same sums in the same order as the reference, with `fast_math`'s
//!   polynomial softplus (relative error < 5·10⁻⁷) on the CPU field and
//!   the shader's exp/log one, through nine layers;
//! - burn composite and fused op (CPU and GPU), F and f_n: 2e-5 m, ∇ₓF and
//!   ∇ₓf_n: 2e-4
//!   — burn's matmuls sum in another order and the tangents pass through
//!   APS's Jacobian (as in unif-train's parity tests).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::io::Write;

use unif_conformance::{Port, PortValues, burn, burn_on, cpu_field, reference, wgsl};
use unif_core::WeightGradient;
use unif_core::fixtures::{ModelCase, in_ci, model, points_near_joints, pose, worst_difference};

/// Row counts: 1, around the 4-point tile and the 64-point CPU block, around
/// the 256-point WGSL block and the 256-row fused block (B + 38 limit rows
/// on SMPL), and several blocks.
const ROWS: [usize; 9] = [1, 3, 63, 64, 65, 217, 256, 257, 600];

struct Tally {
    cases: usize,
    worst_value: f32,
    worst_grad: f32,
    skipped: Option<String>,
}

fn compare(
    what: &str,
    port: Port,
    got: &PortValues,
    want: &PortValues,
    tol_value: f32,
    tol_grad: f32,
    tally: &mut Tally,
) -> Result<(), String> {
    let check = |name: &str, g: &[f32], w: &[f32], tol: f32| -> Result<f32, String> {
        let (d, i) =
            worst_difference(g, w).map_err(|e| format!("{what} {} {name}: {e}", port.name()))?;
        if d > tol {
            return Err(format!(
                "{what} {} {name}: |Δ| {d:e} at {i} ({} vs reference {}) exceeds {tol:e}",
                port.name(),
                g[i],
                w[i]
            ));
        }
        Ok(d)
    };
    let v = check("F", &got.sdf, &want.sdf, tol_value)?.max(check(
        "f_n",
        &got.parts,
        &want.parts,
        tol_value,
    )?);
    tally.worst_value = tally.worst_value.max(v);
    if let (Some(g), Some(w)) = (&got.grad, &want.grad) {
        let d = check("∇F", g, w, tol_grad)?;
        tally.worst_grad = tally.worst_grad.max(d);
    }
    if let (Some(g), Some(w)) = (&got.part_grad, &want.part_grad) {
        let d = check("∇f_n", g, w, tol_grad)?;
        tally.worst_grad = tally.worst_grad.max(d);
    }
    tally.cases += 1;
    Ok(())
}

fn main() {
    let mut out = std::io::stderr();
    let mut tallies: Vec<Tally> = Port::ALL
        .iter()
        .map(|_| Tally {
            cases: 0,
            worst_value: 0.0,
            worst_grad: 0.0,
            skipped: None,
        })
        .collect();
    let slot = |p: Port| Port::ALL.iter().position(|&q| q == p).unwrap();
    let gpu = match unif_gpu::GpuContext::new() {
        Ok(ctx) => {
            let _ = writeln!(out, "conformance: WGSL field on {}", ctx.describe());
            Some(ctx)
        }
        Err(e) => {
            for port in [Port::WgslWorkgroup, Port::WgslTexture] {
                tallies[slot(port)].skipped = Some(format!("no Vulkan adapter ({e})"));
            }
            None
        }
    };
    let burn_gpu = match unif_train::device::open(unif_train::config::DeviceChoice::Wgpu) {
        Ok(d) => {
            let _ = writeln!(out, "conformance: fused GPU op on {}", d.description);
            Some(d.device)
        }
        Err(e) => {
            tallies[slot(Port::FusedGpu)].skipped = Some(e.to_string());
            None
        }
    };
    let mut failures = Vec::new();
    let mut cases = Vec::new();
    for width in [16, 64] {
        for skip in [true, false] {
            for (aps, wg) in [
                (true, WeightGradient::Include),
                (true, WeightGradient::Exclude),
                (false, WeightGradient::Include),
            ] {
                cases.push(ModelCase {
                    seed: cases.len() as u64 + 1,
                    width,
                    skip,
                    aps,
                    weight_gradient: wg,
                    ..ModelCase::default()
                });
            }
        }
    }
    for case in &cases {
        let m = model(case);
        let p = pose(case.seed + 100, 0.6);
        let all = points_near_joints(&m, &p, *ROWS.iter().max().unwrap(), case.seed + 200, 0.08);
        // Both weight sources on whatever adapter opened: lavapipe's own
        // choice is the texture, every hardware GPU's the workgroup one.
        let mut pipelines: Vec<(Port, unif_gpu::SdfPipeline)> = gpu
            .as_ref()
            .map(|ctx| {
                [
                    (Port::WgslWorkgroup, unif_gpu::WeightSource::Workgroup),
                    (Port::WgslTexture, unif_gpu::WeightSource::Texture),
                ]
                .map(|(port, source)| {
                    let pl = unif_gpu::SdfPipeline::with_weight_source(ctx, &m, source)
                        .expect("the model fits the shader");
                    assert_eq!(pl.weight_source(), source);
                    (port, pl)
                })
                .into()
            })
            .unwrap_or_default();
        for rows in ROWS {
            let pts = &all[..rows];
            let what = format!("[{} · {rows} rows]", case.name());
            let want = reference(&m, &p, pts);
            let mut run = |port: Port, got: PortValues, tv: f32, tg: f32, tally: &mut Tally| {
                if let Err(e) = compare(&what, port, &got, &want, tv, tg, tally) {
                    failures.push(e);
                }
            };
            run(
                Port::BurnComposite,
                burn(&m, &p, pts, false),
                2e-5,
                2e-4,
                &mut tallies[slot(Port::BurnComposite)],
            );
            run(
                Port::FusedCpu,
                burn(&m, &p, pts, true),
                2e-5,
                2e-4,
                &mut tallies[slot(Port::FusedCpu)],
            );
            if let Some(d) = &burn_gpu {
                run(
                    Port::FusedGpu,
                    burn_on(d, &m, &p, pts, true),
                    2e-5,
                    2e-4,
                    &mut tallies[slot(Port::FusedGpu)],
                );
            }
            run(
                Port::CpuField,
                cpu_field(&m, &p, pts),
                1e-5,
                0.0,
                &mut tallies[slot(Port::CpuField)],
            );
            for (port, pl) in &mut pipelines {
                run(
                    *port,
                    wgsl(pl, &m, &p, pts),
                    1e-5,
                    0.0,
                    &mut tallies[slot(*port)],
                );
            }
        }
    }
    let _ = writeln!(
        out,
        "conformance: {} model cases × {} row counts",
        cases.len(),
        ROWS.len()
    );
    for (port, t) in Port::ALL.iter().zip(&tallies) {
        let line = match &t.skipped {
            Some(why) => format!("  {:<22} SKIPPED: {why}", port.name()),
            None => format!(
                "  {:<22} {} cases, worst |ΔF|,|Δf_n| {:.1e} m{}",
                port.name(),
                t.cases,
                t.worst_value,
                if t.worst_grad > 0.0
                    || matches!(port, Port::BurnComposite | Port::FusedCpu | Port::FusedGpu)
                {
                    format!(", worst |Δ∇| {:.1e}", t.worst_grad)
                } else {
                    String::new()
                }
            ),
        };
        let _ = writeln!(out, "{line}");
    }
    for f in &failures {
        let _ = writeln!(out, "FAILED {f}");
    }
    let skipped_in_ci = in_ci() && tallies.iter().any(|t| t.skipped.is_some());
    if skipped_in_ci {
        let _ = writeln!(out, "FAILED: a port could not run under CI=true");
    }
    if !failures.is_empty() || skipped_in_ci {
        std::process::exit(1);
    }
    let _ = writeln!(out, "conformance: every port agrees with the reference");
}
