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
        fused_aps: false,
        fused_losses: false,
        fused_negligible_gradient: unif_train::fused_kernel::NEGLIGIBLE_GRADIENT,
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

type Results = (Vec<f32>, Vec<[Vec<f32>; 3]>, Vec<f32>, Vec<Vec<f32>>);

/// A random model (Softplus(100), width 32, with APS), two random poses with
/// `points` points each near the joints, and their loss targets.
fn fused_fixture(
    points: usize,
    seed: u64,
    weight_gradient: WeightGradient,
) -> (
    UnifModel,
    Vec<FrameInput>,
    Vec<unif_train::losses::FrameTargets>,
) {
    use unif_train::losses::FrameTargets;
    let device = Device::flex().autodiff();
    let m = random_model(9, weight_gradient, true);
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
    (m, frames, targets)
}

/// Names of the parameter gradients [`fused_run`] returns, in order.
const GRAD_NAMES: [&str; 7] = [
    "sdf.0.v",
    "sdf.4.v",
    "sdf.8.b",
    "sdf.2.g",
    "projector.0.v",
    "alpha_raw",
    "beta",
];

/// Both frames' part SDFs and world part gradients, the first frame's limit
/// gradients, and the [`GRAD_NAMES`] gradients of the paper's total loss.
fn fused_run(
    m: &UnifModel,
    frames: &[FrameInput],
    targets: &[unif_train::losses::FrameTargets],
    sp: &NetSpec,
) -> Results {
    use unif_train::losses::{LossConfig, losses};
    let device = Device::flex().autodiff();
    let net = UnifNet::from_core(m, true, &device);
    let out = net.forward(sp, frames);
    let part_sdf: Vec<f32> = out
        .iter()
        .flat_map(|o| to_vec(o.part_sdf.clone()))
        .collect();
    let grad = out
        .iter()
        .map(|o| {
            [
                to_vec(o.part_grad.x.clone()),
                to_vec(o.part_grad.y.clone()),
                to_vec(o.part_grad.z.clone()),
            ]
        })
        .collect();
    let limit = to_vec(out[0].limit_grad.clone());
    let terms = losses(&LossConfig::default(), &out, targets);
    let grads = terms.total.backward();
    let pg = param_grads(&net, &grads);
    (part_sdf, grad, limit, pg)
}

/// The [`GRAD_NAMES`] gradients of a backward pass.
fn param_grads(net: &UnifNet, grads: &burn::tensor::Gradients) -> Vec<Vec<f32>> {
    let g = |t: Tensor<3>| to_vec(t.grad(grads).map(Tensor::from_inner).unwrap());
    let g1 = |t: Tensor<1>| to_vec(t.grad(grads).map(Tensor::from_inner).unwrap());
    vec![
        g(net.sdf[0].v.val()),
        g(net.sdf[4].v.val()),
        g(net.sdf[8].b.val()),
        g(net.sdf[2].g.as_ref().unwrap().val()),
        g(net.projector[0].v.val()),
        g1(net.alpha_raw.val()),
        g1(net.beta.val()),
    ]
}

/// Asserts `a` equals `b` within `tol` of b's largest magnitude.
fn close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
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
}

/// Compares two runs: values to `tol_value`, parameter gradients to `tol_grad`
/// (relative to each quantity's largest magnitude).
fn compare_runs(
    a: &Results,
    b: &Results,
    tol_value: f32,
    tol_grad: f32,
    tag: &dyn Fn(&str) -> String,
) {
    close(&a.0, &b.0, tol_value, &tag("part sdf"));
    for (frame, (ga, gb)) in a.1.iter().zip(&b.1).enumerate() {
        for (axis, (x, y)) in ga.iter().zip(gb).enumerate() {
            close(
                x,
                y,
                10.0 * tol_value,
                &tag(&format!("frame {frame} part gradient {axis}")),
            );
        }
    }
    close(&a.2, &b.2, 10.0 * tol_value, &tag("limit gradient"));
    for (k, name) in GRAD_NAMES.iter().enumerate() {
        close(&a.3[k], &b.3[k], tol_grad, &tag(name));
    }
}

fn fused_case(points: usize, seed: u64, paths: &[unif_train::fused_kernel::SimdPath]) {
    let (m, frames, targets) = fused_fixture(points, seed, WeightGradient::Include);
    let reference = fused_run(&m, &frames, &targets, &spec(&m));
    for &path in paths {
        unif_train::fused_kernel::force_simd_path(Some(path)).unwrap();
        let mut sp = spec(&m);
        sp.fused = true;
        let a = fused_run(&m, &frames, &targets, &sp);
        let tag = |w: &str| format!("{path}, {points} points a frame: {w}");
        compare_runs(&a, &reference, 1e-5, 2e-3, &tag);
    }
}

/// The fused APS op (canonical points, their Jacobian with and without the
/// weight-gradient term, and the α/β gradients of a loss built on them)
/// equals the composite of burn ops, alone and together with the fused MLP.
#[test]
fn fused_aps_matches_composite_reference_forward_and_backward() {
    for (k, wg) in [WeightGradient::Include, WeightGradient::Exclude]
        .into_iter()
        .enumerate()
    {
        let (m, frames, targets) = fused_fixture(150, 40 + k as u64, wg);
        let reference = fused_run(&m, &frames, &targets, &spec(&m));
        // The fixture's poses bend joints: APS moves points, and the α/β
        // gradients are not zero (a comparison of zeros would prove nothing).
        for name in ["alpha_raw", "beta"] {
            let i = GRAD_NAMES.iter().position(|n| *n == name).unwrap();
            let norm = reference.3[i].iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!(norm > 1e-6, "{wg:?}: composite {name} gradient is zero");
        }
        for mlp_fused in [false, true] {
            let mut sp = spec(&m);
            sp.fused_aps = true;
            sp.fused = mlp_fused;
            let a = fused_run(&m, &frames, &targets, &sp);
            let tag = |w: &str| format!("fused APS ({wg:?}, fused MLP {mlp_fused}): {w}");
            compare_runs(&a, &reference, 1e-5, 2e-3, &tag);
        }
    }
}

/// The fused APS op's backward equals the composite's autodiff for a random
/// weighting of all twelve outputs (x̄ and the three Jacobian columns), with
/// and without the weight-gradient term; its values equal the composite's.
#[test]
fn fused_aps_backward_matches_composite_for_any_upstream() {
    use unif_train::frame::V3;
    let device = Device::flex().autodiff();
    for (k, wg) in [WeightGradient::Include, WeightGradient::Exclude]
        .into_iter()
        .enumerate()
    {
        let m = random_model(60 + k as u64, wg, true);
        let normals = section_normals(&m.skeleton, &m.parts);
        let mut rng = StdRng::seed_from_u64(70 + k as u64);
        let pose = random_pose(&mut rng);
        let posed = m.pose(&pose).unwrap();
        let b = 300;
        let flat: Vec<f32> = (0..b)
            .flat_map(|_| {
                (posed.joints[rng.random_range(0..24)]
                    + Vec3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    ))
                .to_array()
            })
            .collect();
        let parts = m.part_count();
        let weights: Vec<Vec<f32>> = (0..12)
            .map(|_| {
                (0..parts * b)
                    .map(|_| rng.random_range(-1.0..1.0))
                    .collect()
            })
            .collect();
        let c = FrameConstants::new(&m.skeleton, &m.parts, &pose, &normals).unwrap();
        let ft = FrameTensors::new(&c, &device);
        let points = Tensor::<2>::from_data(TensorData::new(flat.clone(), [b, 3]), &device);
        let comp = |i: usize| {
            Tensor::<2>::from_data(
                TensorData::new(
                    flat.iter().skip(i).step_by(3).copied().collect::<Vec<_>>(),
                    [1, b],
                ),
                &device,
            )
        };
        let x = V3 {
            x: comp(0),
            y: comp(1),
            z: comp(2),
        };
        let run = |fused: bool| {
            let net = UnifNet::from_core(&m, true, &device);
            let mut sp = spec(&m);
            sp.fused_aps = fused;
            let (xbar, cols) = net.canonical(&sp, &ft, &points, &x);
            let outs: Vec<Tensor<2>> = std::iter::once(xbar)
                .chain(cols)
                .flat_map(|v| [v.x, v.y, v.z])
                .collect();
            let values: Vec<f32> = outs.iter().flat_map(|t| to_vec(t.clone())).collect();
            let loss = outs
                .into_iter()
                .zip(&weights)
                .map(|(t, w)| {
                    (t * Tensor::<2>::from_data(TensorData::new(w.clone(), [parts, b]), &device))
                        .sum()
                })
                .reduce(|a, b| a + b)
                .unwrap();
            let grads = loss.backward();
            let g = |t: Tensor<1>| to_vec(t.grad(&grads).map(Tensor::from_inner).unwrap());
            (values, g(net.alpha_raw.val()), g(net.beta.val()))
        };
        let (rv, ra, rb) = run(false);
        let (fv, fa, fb) = run(true);
        // The pose bends joints, so APS moves points and α, β get gradients.
        let moved = (0..parts * b).any(|i| {
            let p = ft_local_unbent(&c, &flat, b, i);
            (0..3).any(|d| (rv[d * parts * b + i] - p[d]).abs() > 1e-4)
        });
        assert!(
            moved,
            "{wg:?}: APS moved no point (the test would prove nothing)"
        );
        for (name, g) in [("alpha_raw", &ra), ("beta", &rb)] {
            assert!(
                g.iter().any(|v| v.abs() > 1e-3),
                "{wg:?}: composite {name} gradient ~0"
            );
        }
        let tag = |w: &str| format!("fused APS, random upstream ({wg:?}): {w}");
        close(&fv, &rv, 1e-5, &tag("x̄ and ∂x̄/∂x"));
        close(&fa, &ra, 1e-4, &tag("alpha_raw"));
        close(&fb, &rb, 1e-4, &tag("beta"));
    }
}

/// p = R_nᵀ (x − t_n) of point `i % b` for part `i / b`: x̄ without APS.
fn ft_local_unbent(c: &FrameConstants, flat: &[f32], b: usize, i: usize) -> [f32; 3] {
    let (n, r) = (i / b, i % b);
    let rot = &c.rotation[n * 9..n * 9 + 9];
    let d: [f32; 3] = std::array::from_fn(|j| flat[3 * r + j] - c.translation[n * 3 + j]);
    std::array::from_fn(|col| (0..3).map(|j| rot[j * 3 + col] * d[j]).sum())
}

/// Every loss term and the [`GRAD_NAMES`] gradients of the total, through
/// [`UnifNet::forward_losses`].
fn losses_run(
    m: &UnifModel,
    frames: &[FrameInput],
    targets: &[unif_train::losses::FrameTargets],
    sp: &NetSpec,
    cfg: &unif_train::losses::LossConfig,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let device = Device::flex().autodiff();
    let net = UnifNet::from_core(m, true, &device);
    let terms = net.forward_losses(sp, frames, cfg, targets);
    let values: Vec<f32> = terms
        .tensors()
        .iter()
        .map(|t| to_vec((*t).clone())[0])
        .collect();
    let grads = terms.total.backward();
    let pg = param_grads(&net, &grads);
    (values, pg)
}

/// The fused union-and-losses op gives the composite's loss terms (soft
/// union, then `losses::losses`) and the same parameter gradients of the
/// total: with the paper's weights, and with every term weighted 1, the
/// authors' section reduction and the interior and support terms on, with
/// the union or the nearest-bone owner supervising the surface; with APS
/// fused and composite.
#[test]
fn fused_losses_match_composite_terms_and_gradients() {
    use unif_train::losses::{LossConfig, SectionReduction, TERM_NAMES};
    let (m, frames, base) = fused_fixture(150, 60, WeightGradient::Include);
    let device = Device::flex().autodiff();
    let parts = m.part_count();
    let mut rng = StdRng::seed_from_u64(61);
    let mut masked = base.clone();
    for t in &mut masked {
        let free = t.free;
        let bits = |rng: &mut StdRng, n: usize| -> Vec<f32> {
            (0..n).map(|_| f32::from(rng.random_bool(0.5))).collect()
        };
        let t2 = |v: Vec<f32>, shape: [usize; 2]| {
            Tensor::<2>::from_data(TensorData::new(v, shape), &device)
        };
        let margin: Vec<f32> = (0..free).map(|_| rng.random_range(0.0..0.5)).collect();
        t.interior_mask = Some((t2(bits(&mut rng, free), [1, free]), t2(margin, [1, free])));
        t.support_mask = Some(t2(bits(&mut rng, parts * free), [parts, free]));
    }
    let mut owned = masked.clone();
    for t in &mut owned {
        let s = t.surface;
        let mut owner = vec![0.0f32; parts * s];
        for k in 0..s {
            owner[rng.random_range(0..parts) * s + k] = 1.0;
        }
        t.surface_owner = Some(Tensor::from_data(
            TensorData::new(owner, [parts, s]),
            &device,
        ));
    }
    let every = LossConfig {
        normal_weight: 1.0,
        unit: 1.0,
        limit: 1.0,
        section: 1.0,
        section_reduction: SectionReduction::AuthorsL2,
        perimeter: 1.0,
        interior: 1.0,
        support: 1.0,
        ..Default::default()
    };
    let cases = [
        ("paper", LossConfig::default(), &base),
        ("every term", every.clone(), &masked),
        ("every term, nearest-bone owner", every, &owned),
    ];
    for (name, cfg, targets) in cases {
        for fused_aps in [true, false] {
            let mut sp = spec(&m);
            sp.fused = true;
            sp.fused_aps = fused_aps;
            let reference = losses_run(&m, &frames, targets, &sp, &cfg);
            sp.fused_losses = true;
            let a = losses_run(&m, &frames, targets, &sp, &cfg);
            let tag = |w: &str| format!("{name}, fused APS {fused_aps}: {w}");
            for (k, term) in TERM_NAMES.iter().enumerate() {
                close(&a.0[k..=k], &reference.0[k..=k], 1e-5, &tag(term));
            }
            // The optional terms are on where their masks are given.
            let on =
                |term: &str| reference.0[TERM_NAMES.iter().position(|t| *t == term).unwrap()] > 0.0;
            assert_eq!(on("interior"), name != "paper", "{name}: interior");
            assert_eq!(on("support"), name != "paper", "{name}: support");
            for (k, g) in GRAD_NAMES.iter().enumerate() {
                close(&a.1[k], &reference.1[k], 1e-4, &tag(g));
            }
        }
    }
}

/// The fused rows op against the composite it replaces (per frame: x̄
/// narrowed from the packed APS output, the latent expanded, both
/// concatenated with the limit rows, then all frames concatenated): the
/// same rows exactly, and the same gradients of a random weighting of them
/// for packed, latent and limits.
#[test]
fn fused_rows_match_the_composite_rows_and_gradients() {
    use std::sync::Arc;
    use unif_train::fused_rows::{RowPlan, fused_rows};
    let device = Device::flex().autodiff();
    let mut rng = StdRng::seed_from_u64(91);
    let (parts, groups, latent) = (5, 3, 4);
    let points = vec![7usize, 1, 12];
    let (frames, total) = (points.len(), points.iter().sum::<usize>());
    let mut random =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let packed_v = random(parts * total * 12);
    let latent_v = random(parts * frames * latent);
    let limits_v = random(parts * frames * groups * 3);
    let plan = RowPlan {
        points: points.clone(),
        groups,
        latent,
    };
    let weights = random(parts * plan.rows() * plan.width());
    let run = |fused: bool| {
        let t = |v: &Vec<f32>, shape: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.clone(), shape), &device).require_grad()
        };
        let packed = t(&packed_v, [parts, total, 12]);
        let lat = t(&latent_v, [parts, frames, latent]);
        let limits = t(&limits_v, [parts, frames * groups, 3]);
        let rows = if fused {
            fused_rows(
                packed.clone(),
                lat.clone(),
                limits.clone(),
                Arc::new(plan.clone()),
            )
        } else {
            let mut pieces = Vec::new();
            let mut b0 = 0;
            for (f, &b) in points.iter().enumerate() {
                let z = lat.clone().narrow(1, f, 1);
                let xbar = packed.clone().narrow(1, b0, b).narrow(2, 0, 3);
                pieces.push(Tensor::cat(
                    vec![xbar, z.clone().expand([parts, b, latent])],
                    2,
                ));
                let lim = limits.clone().narrow(1, f * groups, groups);
                pieces.push(Tensor::cat(vec![lim, z.expand([parts, groups, latent])], 2));
                b0 += b;
            }
            Tensor::cat(pieces, 1)
        };
        assert_eq!(rows.dims(), [parts, plan.rows(), plan.width()]);
        let values = to_vec(rows.clone());
        let w = Tensor::<3>::from_data(
            TensorData::new(weights.clone(), [parts, plan.rows(), plan.width()]),
            &device,
        );
        let grads = (rows * w).sum().backward();
        let g = |t: &Tensor<3>| to_vec(t.grad(&grads).map(Tensor::from_inner).unwrap());
        (values, g(&packed), g(&lat), g(&limits))
    };
    let (rv, rp, rl, rm) = run(false);
    let (fv, fp, fl, fm) = run(true);
    assert_eq!(fv, rv, "rows differ");
    assert!(rp.iter().any(|&v| v != 0.0) && rl.iter().any(|&v| v != 0.0));
    // Only x̄'s columns of packed get a gradient.
    assert!(
        fp.chunks_exact(12)
            .all(|r| r[3..].iter().all(|&v| v == 0.0))
    );
    close(&fp, &rp, 1e-6, "fused rows: packed gradient");
    close(
        &fl,
        &rl,
        1e-5,
        "fused rows: latent gradient (sums over rows)",
    );
    close(&fm, &rm, 1e-6, "fused rows: limits gradient");
}

/// The fused kernel's skip of negligible backward rows
/// (`model.fused_negligible_gradient`, 2⁻²⁴ of a part's largest output
/// gradient) moves the parameter gradients of the paper's loss through the
/// fused ops by f32 rounding only, and does move them (it skipped rows that
/// exact-zero skipping runs).
#[test]
fn skipping_negligible_kernel_rows_changes_the_gradients_by_rounding_only() {
    use unif_train::fused_kernel::NEGLIGIBLE_GRADIENT;
    use unif_train::losses::LossConfig;
    let (m, frames, targets) = fused_fixture(150, 70, WeightGradient::Include);
    let mut sp = spec(&m);
    sp.fused = true;
    sp.fused_aps = true;
    sp.fused_losses = true;
    let cfg = LossConfig::default();
    sp.fused_negligible_gradient = 0.0;
    let exact = losses_run(&m, &frames, &targets, &sp, &cfg);
    sp.fused_negligible_gradient = NEGLIGIBLE_GRADIENT;
    let skip = losses_run(&m, &frames, &targets, &sp, &cfg);
    assert_eq!(skip.0, exact.0, "the loss terms (forward) changed");
    let mut moved = false;
    for (k, name) in GRAD_NAMES.iter().enumerate() {
        close(
            &skip.1[k],
            &exact.1[k],
            1e-5,
            &format!("negligible rows skipped: {name}"),
        );
        moved |= skip.1[k] != exact.1[k];
    }
    assert!(moved, "no gradient changed: no negligible row was skipped");
}
