//! The burn forward pass (values and forward-mode gradients) equals the
//! unif-core reference evaluator on random models, poses and points.
//! Tolerances (f32): SDF 2e-5 m absolute, gradients 2e-4 absolute.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use burn::tensor::{Device, Tensor, TensorData};
use glam::Vec3;
use rand::{RngExt, SeedableRng, rngs::StdRng};
use unif_core::parts::section_normals;
use unif_core::{Pose, UnifModel, WeightGradient};
use unif_train::frame::{FrameConstants, FrameTensors};
use unif_train::net::{FrameInput, NetSpec, UnifNet};

/// The shared fixture (`unif_core::fixtures::model`) at width 32 with the
/// paper's Softplus β = 100.
fn random_model(seed: u64, weight_gradient: WeightGradient, aps: bool) -> UnifModel {
    unif_core::fixtures::model(&unif_core::fixtures::ModelCase {
        seed,
        width: 32,
        aps,
        weight_gradient,
        softplus_beta: 100.0,
        ..Default::default()
    })
}

fn spec(m: &UnifModel) -> NetSpec {
    NetSpec {
        parts: m.part_count(),
        groups: unif_train::frame::padded_groups(&m.parts),
        sdf_arch: m.sdf.arch.clone(),
        projector_arch: m.projector.arch.clone(),
        options: m.options.clone(),
        weight_norm: true,
        fused: false,
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn random_pose(rng: &mut StdRng) -> Pose {
    Pose {
        local_axis_angles: (0..24)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-0.7..0.7),
                    rng.random_range(-0.7..0.7),
                    rng.random_range(-0.7..0.7),
                )
            })
            .collect(),
        root_translation: Vec3::new(
            rng.random_range(-0.5..0.5),
            0.1,
            rng.random_range(-0.5..0.5),
        ),
    }
}

fn check(weight_gradient: WeightGradient, aps: bool, seed: u64) {
    let device = Device::flex();
    let m = random_model(seed, weight_gradient, aps);
    let net = UnifNet::from_core(&m, true, &device);
    // Export round trip: effective weights survive weight normalisation.
    let exported = net.to_core(&m);
    for (a, b) in exported.sdf.layers.iter().zip(&m.sdf.layers) {
        for (x, y) in a.weight.iter().zip(&b.weight) {
            assert!((x - y).abs() < 1e-5);
        }
    }
    let normals = section_normals(&m.skeleton, &m.parts);
    let mut rng = StdRng::seed_from_u64(seed + 100);
    let mut frames = Vec::new();
    let mut cases = Vec::new();
    for _ in 0..2 {
        let pose = random_pose(&mut rng);
        let posed = m.pose(&pose).unwrap();
        let pts: Vec<Vec3> = (0..40)
            .map(|_| {
                posed.joints[rng.random_range(0..24)]
                    + Vec3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    )
            })
            .collect();
        let c = FrameConstants::new(&m.skeleton, &m.parts, &pose, &normals).unwrap();
        let flat: Vec<f32> = pts.iter().flat_map(|p| p.to_array()).collect();
        frames.push(FrameInput {
            constants: FrameTensors::new(&c, &device),
            points: Tensor::from_data(TensorData::new(flat, [pts.len(), 3]), &device),
        });
        cases.push((pose, pts, c));
    }
    let out = net.forward(&spec(&m), &frames);
    let (mut worst_f, mut worst_g) = (0.0f32, 0.0f32);
    for ((pose, pts, c), o) in cases.iter().zip(out) {
        let posed = m.pose(pose).unwrap();
        let b = pts.len();
        let f = to_vec(o.part_sdf);
        let gx = to_vec(o.part_grad.x);
        let gy = to_vec(o.part_grad.y);
        let gz = to_vec(o.part_grad.z);
        let uf = to_vec(o.sdf);
        let ug = [to_vec(o.grad.x), to_vec(o.grad.y), to_vec(o.grad.z)];
        for (i, x) in pts.iter().enumerate() {
            let e = posed.evaluate(*x);
            for n in 0..20 {
                let r = &e.parts[n];
                worst_f = worst_f.max((f[n * b + i] - r.sdf).abs());
                let g = Vec3::new(gx[n * b + i], gy[n * b + i], gz[n * b + i]);
                worst_g = worst_g.max((g - r.gradient).abs().max_element());
            }
            worst_f = worst_f.max((uf[i] - e.sdf).abs());
            let g = Vec3::new(ug[0][i], ug[1][i], ug[2][i]);
            worst_g = worst_g.max((g - e.gradient).abs().max_element());
        }
        // Limit points: f_n at its adjacent joints in its own frame (no APS).
        let lf = to_vec(o.limit_sdf);
        let lg = to_vec(o.limit_grad);
        for n in 0..20 {
            for k in 0..c.groups {
                if c.limit_mask[n * c.groups + k] == 0.0 {
                    continue;
                }
                let i = (n * c.groups + k) * 3;
                let mut input = c.limit_points[i..i + 3].to_vec();
                input.extend_from_slice(&posed.latents[n]);
                let tang: Vec<Vec<f32>> = (0..3)
                    .map(|d| {
                        (0..input.len())
                            .map(|j| if j == d { 1.0 } else { 0.0 })
                            .collect()
                    })
                    .collect();
                let (v, t) = m.sdf.forward(n, &input, &tang);
                worst_f = worst_f.max((lf[n * c.groups + k] - v[0]).abs());
                for d in 0..3 {
                    worst_g = worst_g.max((lg[i + d] - t[d][0]).abs());
                }
            }
        }
    }
    println!(
        "{weight_gradient:?} aps={aps}: worst |Δf| = {worst_f:.2e} m, worst |Δ∇f| = {worst_g:.2e}"
    );
    assert!(worst_f < 2e-5, "sdf differs by {worst_f}");
    assert!(worst_g < 2e-4, "gradient differs by {worst_g}");
}

#[test]
fn burn_matches_reference_with_exact_aps_jacobian() {
    check(WeightGradient::Include, true, 1);
}

#[test]
fn burn_matches_reference_without_weight_gradient() {
    check(WeightGradient::Exclude, true, 2);
}

#[test]
fn burn_matches_reference_without_aps() {
    check(WeightGradient::Include, false, 3);
}

/// The fused CPU op (values, gradients and every parameter and input
/// gradient of a loss built from them) equals the composite reference, on
/// every kernel path this CPU has, with row counts (points of both frames
/// plus their limit points) below, at and above the kernel's block size.
#[test]
fn fused_op_matches_composite_reference_forward_and_backward() {
    use unif_train::fused_kernel::{BLOCK_ROWS, SimdPath, force_simd_path};
    // Limit points per frame and part after padding (SMPL: 4).
    let max_groups = unif_train::frame::padded_groups(
        &unif_core::PartTable::smpl(&unif_core::Skeleton::smpl_mean()).unwrap(),
    );
    // 2 frames × (points + the limit points) rows per part.
    let points = |rows: usize| rows / 2 - max_groups;
    let cases = [
        points(BLOCK_ROWS / 2 + 20),
        points(BLOCK_ROWS),
        points(2 * BLOCK_ROWS + 52),
    ];
    let rows: Vec<usize> = cases.iter().map(|p| 2 * (p + max_groups)).collect();
    assert!(rows[0] < BLOCK_ROWS && rows[1] == BLOCK_ROWS && rows[2] > 2 * BLOCK_ROWS);
    let paths = SimdPath::supported();
    println!(
        "kernel paths compared with the composite: {:?}, rows {rows:?} (block {BLOCK_ROWS})",
        paths.iter().map(|p| p.name()).collect::<Vec<_>>()
    );
    for (n, &pts) in cases.iter().enumerate() {
        fused_case(pts, 19 + n as u64, &paths);
    }
    force_simd_path(None).unwrap();
}

type Results = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<Vec<f32>>);

fn fused_case(points: usize, seed: u64, paths: &[unif_train::fused_kernel::SimdPath]) {
    use unif_train::losses::{FrameTargets, LossConfig, losses};
    let device = Device::flex().autodiff();
    let m = random_model(9, WeightGradient::Include, true);
    let normals = section_normals(&m.skeleton, &m.parts);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut frames = Vec::new();
    let mut targets = Vec::new();
    let surface = 10;
    for _ in 0..2 {
        let pose = random_pose(&mut rng);
        let posed = m.pose(&pose).unwrap();
        let pts: Vec<Vec3> = (0..points)
            .map(|_| {
                posed.joints[rng.random_range(0..24)]
                    + Vec3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    )
            })
            .collect();
        let c = FrameConstants::new(&m.skeleton, &m.parts, &pose, &normals).unwrap();
        let flat: Vec<f32> = pts.iter().flat_map(|p| p.to_array()).collect();
        let ft = FrameTensors::new(&c, &device);
        let nrm: Vec<f32> = (0..3 * surface)
            .map(|i| if i % 3 == 1 { 1.0 } else { 0.0 })
            .collect();
        let row = |k: usize| {
            Tensor::<2>::from_data(
                TensorData::new(
                    nrm.iter().skip(k).step_by(3).copied().collect::<Vec<f32>>(),
                    [1, surface],
                ),
                &device,
            )
        };
        targets.push(FrameTargets {
            normals: unif_train::frame::V3 {
                x: row(0),
                y: row(1),
                z: row(2),
            },
            surface,
            free: points - surface,
            limit_mask: ft.limit_mask.clone(),
            section_normals: ft.section_normals.clone(),
            surface_owner: None,
            interior_mask: None,
            support_mask: None,
        });
        frames.push(FrameInput {
            constants: ft,
            points: Tensor::from_data(TensorData::new(flat, [pts.len(), 3]), &device),
        });
    }
    let run = |fused: bool| -> Results {
        let net = UnifNet::from_core(&m, true, &device);
        let mut sp = spec(&m);
        sp.fused = fused;
        let out = net.forward(&sp, &frames);
        let part_sdf = to_vec(out[0].part_sdf.clone());
        let grad = to_vec(out[1].grad.y.clone());
        let limit = to_vec(out[0].limit_grad.clone());
        let terms = losses(&LossConfig::default(), &out, &targets);
        let grads = terms.total.backward();
        let g = |t: Tensor<3>| to_vec(t.grad(&grads).map(Tensor::from_inner).unwrap());
        let g1 = |t: Tensor<1>| to_vec(t.grad(&grads).map(Tensor::from_inner).unwrap());
        let pg = vec![
            g(net.sdf[0].v.val()),
            g(net.sdf[4].v.val()),
            g(net.sdf[8].b.val()),
            g(net.sdf[2].g.as_ref().unwrap().val()),
            g(net.projector[0].v.val()),
            g1(net.alpha_raw.val()),
            g1(net.beta.val()),
        ];
        (part_sdf, grad, limit, pg)
    };
    let close = |a: &[f32], b: &[f32], tol: f32, what: &str| {
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = a
            .iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        println!("{what}: max |Δ| = {worst:.2e} (scale {scale:.2e})");
        assert!(
            worst <= tol * scale,
            "{what}: fused differs by {worst} (scale {scale})"
        );
    };
    let reference = run(false);
    let names = [
        "sdf.0.v",
        "sdf.4.v",
        "sdf.8.b",
        "sdf.2.g",
        "projector.0.v",
        "alpha_raw",
        "beta",
    ];
    for &path in paths {
        unif_train::fused_kernel::force_simd_path(Some(path)).unwrap();
        let a = run(true);
        let b = &reference;
        let tag = |w: &str| format!("{path}, {points} points a frame: {w}");
        close(&a.0, &b.0, 1e-5, &tag("part sdf"));
        close(&a.1, &b.1, 1e-4, &tag("union gradient"));
        close(&a.2, &b.2, 1e-4, &tag("limit gradient"));
        for (k, name) in names.iter().enumerate() {
            close(&a.3[k], &b.3[k], 2e-3, &tag(name));
        }
    }
}
