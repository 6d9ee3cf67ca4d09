//! GPU tests: parity of the WGSL union SDF with the unif-core reference,
//! pruning invariance of meshes, headless rendering. They run for real on
//! lavapipe and skip (printing why) only when no adapter exists.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::sync::{Mutex, OnceLock};

use glam::Vec3;
use rand::{RngExt, SeedableRng, rngs::StdRng};
use unif_core::fixtures::assert_points_close;
use unif_core::init::{InitConfig, init_model};
use unif_core::{PartTable, Pose, Skeleton, UnifModel};
use unif_gpu::{
    Camera, GpuContext, GpuError, GpuField, RenderConfig, Renderer, SdfPipeline, WeightSource,
};
use unif_mesh::field::{all_parts, masked_soft_union};
use unif_mesh::{Aabb, CpuModel, MeshConfig, UnionField, extract_mesh};

/// One device for all tests, created on first use; `None` without adapter.
fn gpu() -> Option<&'static Mutex<GpuContext>> {
    static CTX: OnceLock<Option<Mutex<GpuContext>>> = OnceLock::new();
    CTX.get_or_init(|| match GpuContext::new() {
        Ok(c) => {
            eprintln!("GPU tests run on {}", c.describe());
            Some(Mutex::new(c))
        }
        Err(e) => {
            GPU_ERROR.get_or_init(|| e.to_string());
            None
        }
    })
    .as_ref()
}

static GPU_ERROR: OnceLock<String> = OnceLock::new();

macro_rules! gpu_or_skip {
    () => {
        match gpu() {
            Some(c) => c.lock().unwrap_or_else(|e| e.into_inner()),
            None => {
                let why = format!(
                    "no GPU adapter ({})",
                    GPU_ERROR.get().map_or("unknown", |e| e.as_str())
                );
                unif_core::fixtures::unavailable(module_path!(), &why);
                return;
            }
        }
    };
}

fn random_model(seed: u64, width: usize, beta: f32) -> UnifModel {
    unif_core::fixtures::model(&unif_core::fixtures::ModelCase {
        seed,
        width,
        softplus_beta: beta,
        ..Default::default()
    })
}

fn random_pose(rng: &mut StdRng, scale: f32) -> Pose {
    let mut p = Pose::rest(24);
    for a in &mut p.local_axis_angles {
        *a = Vec3::new(
            rng.random_range(-scale..scale),
            rng.random_range(-scale..scale),
            rng.random_range(-scale..scale),
        );
    }
    p.root_translation = Vec3::new(rng.random_range(-0.2..0.2), 0.1, 0.0);
    p
}

fn sphere_model(width: usize, radius: f32) -> UnifModel {
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    init_model(
        s,
        t,
        &InitConfig {
            width,
            radius,
            seed: 5,
            ..Default::default()
        },
    )
}

/// [`check_parity_of`] for both weight sources, which must also agree with
/// each other within 1e-6 m (the same products in the same order).
fn check_parity(ctx: &GpuContext, model: &UnifModel, seed: u64, poses: usize, points: usize) {
    let staged = check_parity_of(ctx, model, WeightSource::Workgroup, seed, poses, points);
    let fetched = check_parity_of(ctx, model, WeightSource::Texture, seed, poses, points);
    assert_eq!(staged.len(), fetched.len());
    let worst = staged
        .iter()
        .zip(&fetched)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("seed {seed}: workgroup vs texture weights, worst |Δ| = {worst:.2e} m");
    assert!(worst < 1e-6, "the weight sources differ by {worst} m");
}

/// F agrees within 1e-5 m (absolute; f32 through 9 layers; measured worst
/// 8e-7 m on lavapipe), every part
/// value within 1e-5 m, labels agree except at near ties (< 1e-5 m).
/// Returns every F and part value evaluated, in order.
fn check_parity_of(
    ctx: &GpuContext,
    model: &UnifModel,
    source: WeightSource,
    seed: u64,
    poses: usize,
    points: usize,
) -> Vec<f32> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut pipeline = SdfPipeline::with_weight_source(ctx, model, source).unwrap();
    assert_eq!(pipeline.weight_source(), source);
    let mut values = Vec::new();
    let parts = model.part_count();
    let mut worst = 0.0f32;
    for _ in 0..poses {
        let pose = random_pose(&mut rng, 0.7);
        let posed = model.pose(&pose).unwrap();
        pipeline.set_pose(&posed).unwrap();
        let xs: Vec<Vec3> = (0..points)
            .map(|_| {
                posed.joints[rng.random_range(0..24)]
                    + Vec3::new(
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                        rng.random_range(-0.15..0.15),
                    )
            })
            .collect();
        // Half the points with every part, half with a random subset.
        let masks: Vec<u32> = (0..points)
            .map(|i| {
                if i % 2 == 0 {
                    all_parts(parts)
                } else {
                    rng.random_range(1..=all_parts(parts))
                }
            })
            .collect();
        let got = pipeline.evaluate(&xs, &masks).unwrap();
        values.extend_from_slice(&got.sdf);
        for (i, &x) in xs.iter().enumerate() {
            let reference: Vec<f32> = (0..parts).map(|n| posed.part_sdf(n, x).sdf).collect();
            values.extend(
                (0..parts)
                    .filter(|&n| masks[i] & (1 << n) != 0)
                    .map(|n| got.parts[i * parts + n]),
            );
            for n in 0..parts {
                if masks[i] & (1 << n) != 0 {
                    let d = (got.parts[i * parts + n] - reference[n]).abs();
                    worst = worst.max(d);
                    assert!(
                        d < 1e-5,
                        "point {i} part {n}: {} vs {}",
                        got.parts[i * parts + n],
                        reference[n]
                    );
                }
            }
            let (f, label) = if masks[i] == all_parts(parts) {
                let e = posed.evaluate(x);
                (e.sdf, e.label as u32)
            } else {
                masked_soft_union(&reference, masks[i], model.options.union_k)
            };
            let d = (got.sdf[i] - f).abs();
            worst = worst.max(d);
            assert!(d < 1e-5, "point {i}: F {} vs {f}", got.sdf[i]);
            if got.label[i] != label {
                let gap = (reference[got.label[i] as usize] - reference[label as usize]).abs();
                assert!(gap < 1e-5, "point {i}: label {} vs {label}", got.label[i]);
            }
        }
    }
    eprintln!(
        "parity seed {seed}, {} weights: worst |Δ| = {worst:.2e} m",
        source.name()
    );
    values
}

#[test]
fn weight_source_names_round_trip() {
    for w in WeightSource::ALL {
        assert_eq!(WeightSource::parse(w.name()), Some(w));
    }
    assert_eq!(WeightSource::parse("storage"), None);
}

#[test]
fn the_weight_source_follows_the_adapter() {
    let ctx = gpu_or_skip!();
    let expected = if ctx.info.device_type == wgpu::DeviceType::Cpu {
        WeightSource::Texture
    } else {
        WeightSource::Workgroup
    };
    let pipeline = SdfPipeline::new(&ctx, &random_model(4, 16, 100.0)).unwrap();
    assert_eq!(pipeline.weight_source(), expected, "{}", ctx.describe());
}

#[test]
fn wgsl_matches_reference_on_random_weights() {
    let ctx = gpu_or_skip!();
    check_parity(&ctx, &random_model(1, 16, 100.0), 11, 3, 200);
    check_parity(&ctx, &random_model(2, 24, 10.0), 12, 2, 200);
    let mut rigid = random_model(3, 16, 100.0);
    rigid.options.aps = false;
    rigid.options.pose_condition = false;
    check_parity(&ctx, &rigid, 13, 2, 100);
}

#[test]
fn wgsl_matches_reference_on_initial_weights() {
    let ctx = gpu_or_skip!();
    // The paper's width (64) with the bone-centred initialisation.
    check_parity(&ctx, &sphere_model(64, 0.05), 21, 2, 100);
}

#[test]
fn bad_inputs_are_errors() {
    let ctx = gpu_or_skip!();
    let model = random_model(4, 16, 100.0);
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    assert!(
        pipeline.evaluate(&[Vec3::ZERO], &[1]).is_err(),
        "no pose yet"
    );
    let posed = model.pose(&Pose::rest(24)).unwrap();
    pipeline.set_pose(&posed).unwrap();
    assert!(matches!(
        pipeline.evaluate(&[Vec3::ZERO], &[]),
        Err(GpuError::Lengths {
            points: 1,
            masks: 0
        })
    ));
    assert!(pipeline.evaluate(&[Vec3::ZERO], &[0]).is_err());
    // Through the `UnionField` the same check gives the mesh layer's type.
    let mut field = GpuField::new(&mut pipeline, &posed).unwrap();
    assert!(matches!(
        UnionField::evaluate(&mut field, &[Vec3::ZERO; 2], &[1]),
        Err(unif_mesh::MeshError::Lengths {
            points: 2,
            masks: 1
        })
    ));
    let mut wide = random_model(4, 16, 100.0);
    wide.sdf = unif_core::mlp::GroupedMlp::zeros(unif_core::mlp::MlpArchitecture::igr(7, 200), 20);
    assert!(SdfPipeline::new(&ctx, &wide).is_err());
    // Another model's pose (same parts, latent 8 for 4) is an error, not
    // a write past the latent buffer (a panic) or stale latents.
    let s = Skeleton::smpl_mean();
    let other = unif_core::model::zero_model(s.clone(), PartTable::smpl(&s).unwrap(), 16, 8);
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    let e = pipeline
        .set_pose(&other.pose(&Pose::rest(24)).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("latent of 8") && e.contains("model 4"), "{e}");
}

/// A model whose packed weights exceed the adapter's storage binding is an
/// error when the pipeline is made, not a panic in wgpu at the first
/// evaluation (lavapipe and WebGPU bind at most 128 MiB).
#[test]
fn weights_beyond_the_binding_limit_are_an_error() {
    let ctx = gpu_or_skip!();
    let limit = ctx
        .device
        .limits()
        .max_storage_buffer_binding_size
        .min(ctx.device.limits().max_buffer_size);
    // The largest network the shader takes: 32 parts of 64 hidden layers of
    // width 128, the input appended every fourth layer: 135.5 MB packed.
    let largest = 135_546_880u64;
    if largest <= limit {
        unif_core::fixtures::unavailable(
            module_path!(),
            &format!("this adapter binds {limit} bytes, more than the largest model takes"),
        );
        return;
    }
    let n = 32usize;
    let names: Vec<String> = (0..n).map(|i| format!("j{i}")).collect();
    let parents: Vec<Option<usize>> = (0..n).map(|i| i.checked_sub(1)).collect();
    let rest: Vec<Vec3> = (0..n).map(|i| Vec3::Y * 0.05 * i as f32).collect();
    let s = Skeleton::new(names, parents, rest).unwrap();
    let t = PartTable::new(&s, &[]).unwrap();
    let mut m = unif_core::model::zero_model(s, t, 128, 4);
    let mut arch = m.sdf.arch.clone();
    arch.hidden = vec![128; 64];
    arch.skip_layers = (1..=16).map(|i| 4 * i).collect();
    m.sdf = unif_core::mlp::GroupedMlp::zeros(arch, m.part_count());
    m.validate().unwrap();
    let e = match SdfPipeline::new(&ctx, &m) {
        Ok(_) => panic!("a pipeline over {limit} bytes of weights was made"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("the packed weights take") && e.contains("at most"),
        "{e}"
    );
}

/// Far from the body (|x| ~ 1e36 m) the shader's softplus returns x where
/// βx > 20, as the reference does, instead of overflowing βx to ∞ and then
/// NaN through the next layer.
#[test]
fn far_points_are_finite_as_on_the_reference() {
    let ctx = gpu_or_skip!();
    // The shipped avatar (β = 100): its trained weights carry such points
    // past 3.4e38/β in the first layers.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/demo.unif");
    let model = unif_core::model_file::decode(&std::fs::read(path).unwrap())
        .unwrap()
        .0;
    let posed = model.pose(&Pose::rest(24)).unwrap();
    let points = [Vec3::new(1e36, 0.0, 0.0), Vec3::new(0.0, -1e36, 3e35)];
    for source in WeightSource::ALL {
        let mut pipeline = SdfPipeline::with_weight_source(&ctx, &model, source).unwrap();
        pipeline.set_pose(&posed).unwrap();
        let got = pipeline.evaluate(&points, &[all_parts(20); 2]).unwrap();
        for (i, &x) in points.iter().enumerate() {
            let want = posed.evaluate(x).sdf;
            assert!(want.is_finite(), "the reference at {x}: {want}");
            let rel = (got.sdf[i] - want).abs() / want.abs();
            assert!(rel < 1e-5, "{source:?} at {x}: {} vs {want}", got.sdf[i]);
        }
    }
}

fn mesh_cfg(prune: bool) -> MeshConfig {
    MeshConfig {
        resolution: 64,
        coarse_resolution: 16,
        prune,
        ..Default::default()
    }
}

#[test]
fn pruning_changes_nothing_and_saves_work() {
    let ctx = gpu_or_skip!();
    let model = sphere_model(16, 0.06);
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    let mut pose = Pose::rest(24);
    pose.local_axis_angles[18] = Vec3::new(0.0, 0.0, 1.0);
    pose.local_axis_angles[4] = Vec3::new(0.8, 0.0, 0.0);
    let posed = model.pose(&pose).unwrap();
    let bounds = Aabb::body(&posed.joints);
    let mut field = GpuField::new(&mut pipeline, &posed).unwrap();
    let (pruned, sp) = extract_mesh(&mut field, bounds, &mesh_cfg(true)).unwrap();
    let (full, sf) = extract_mesh(&mut field, bounds, &mesh_cfg(false)).unwrap();
    eprintln!(
        "pruned: {} of {} part evaluations; unpruned: {}",
        sp.part_evaluations, sp.part_evaluations_unpruned, sf.part_evaluations
    );
    assert!(!pruned.triangles.is_empty());
    assert_eq!(sp.points_evaluated, sf.points_evaluated, "same refinement");
    assert!(
        sp.part_evaluations * 2 < sf.part_evaluations,
        "pruning saves at least half"
    );
    assert_eq!(pruned.triangles, full.triangles);
    assert_eq!(pruned.labels, full.labels);
    assert_points_close(
        "pruned vs full vertices",
        &pruned.positions,
        &full.positions,
        1e-5,
    );
    // The surface is closed and lies on the reference zero level: linear
    // interpolation on edges of h ≈ 2.2 cm misses curvature by < 0.2 h.
    // No cracks: the only open edges lie on the box faces (this narrow
    // init net's zero level leaves the body box), never inside.
    let h = sp.cell_size;
    let on_box = |p: Vec3| {
        (0..3).any(|a| {
            (p[a] - bounds.min[a]).abs() < 1e-4
                || p[a] > bounds.min[a] + h * sp.grid[a] as f32 - 1e-4
        })
    };
    for (a, b) in pruned.boundary_edges() {
        let (pa, pb) = (pruned.positions[a as usize], pruned.positions[b as usize]);
        assert!(
            on_box(pa) && on_box(pb),
            "open edge inside the box: {pa} {pb}"
        );
    }
    for (i, &p) in pruned.positions.iter().enumerate().step_by(97) {
        let e = posed.evaluate(p);
        assert!(e.sdf.abs() < 0.2 * h, "vertex {i}: F = {}", e.sdf);
    }
}

#[test]
fn gpu_and_cpu_fields_give_the_same_mesh() {
    let ctx = gpu_or_skip!();
    let model = sphere_model(16, 0.06);
    let posed = model.pose(&Pose::rest(24)).unwrap();
    // A box around the left arm keeps the CPU reference quick.
    let arm: Vec<Vec3> = [16, 18, 20].iter().map(|&j| posed.joints[j]).collect();
    let bounds = Aabb::around(&arm, 0.12);
    let cfg = MeshConfig {
        resolution: 32,
        coarse_resolution: 8,
        ..Default::default()
    };
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    let (g, _) = extract_mesh(
        &mut GpuField::new(&mut pipeline, &posed).unwrap(),
        bounds,
        &cfg,
    )
    .unwrap();
    let (c, _) = extract_mesh(&mut CpuModel::new(&model).field(&posed), bounds, &cfg).unwrap();
    assert!(!g.triangles.is_empty());
    assert_eq!(g.triangles.len(), c.triangles.len());
    assert_eq!(g.labels, c.labels);
    assert_points_close("GPU vs CPU vertices", &g.positions, &c.positions, 1e-4);
}

#[test]
fn renders_a_part_coloured_picture() {
    let ctx = gpu_or_skip!();
    let model = sphere_model(16, 0.06);
    let posed = model.pose(&Pose::rest(24)).unwrap();
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    let (mesh, _) = extract_mesh(
        &mut GpuField::new(&mut pipeline, &posed).unwrap(),
        Aabb::body(&posed.joints),
        &mesh_cfg(true),
    )
    .unwrap();
    let renderer = Renderer::new(&ctx);
    let (lo, hi) = mesh.bounds().unwrap();
    let cfg = RenderConfig {
        width: 96,
        height: 128,
        ..Default::default()
    };
    let img = renderer
        .render(&mesh, &Camera::framing(lo, hi, 0.0, 10.0), &cfg)
        .unwrap();
    assert_eq!(img.dimensions(), (96, 128));
    // Corners show the white background; the body covers part of the frame
    // with more than one part colour.
    assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255, 255]);
    let covered = img.pixels().filter(|p| p.0[..3] != [255, 255, 255]).count();
    let share = covered as f32 / (96.0 * 128.0);
    assert!(share > 0.03 && share < 0.7, "body covers {share}");
    let mut hues = std::collections::BTreeSet::new();
    for p in img.pixels() {
        let [r, g, b, _] = p.0;
        if [r, g, b] != [255, 255, 255] {
            hues.insert((r / 64, g / 64, b / 64));
        }
    }
    assert!(hues.len() >= 5, "only {} colour classes", hues.len());
    let empty = renderer
        .render(
            &unif_mesh::Mesh::default(),
            &Camera::framing(lo, hi, 0.0, 0.0),
            &cfg,
        )
        .unwrap();
    assert!(empty.pixels().all(|p| p.0 == [255, 255, 255, 255]));
    let dir = std::env::temp_dir().join("unif-gpu-test");
    std::fs::create_dir_all(&dir).unwrap();
    unif_gpu::render::write_png(&img, &dir.join("spheres.png")).unwrap();
    let frames = unif_gpu::render::turntable(&renderer, &mesh, 3, 10.0, &cfg).unwrap();
    unif_gpu::render::write_gif(&frames, 100, &dir.join("turntable.gif")).unwrap();
    let gif = std::fs::read(dir.join("turntable.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
}
