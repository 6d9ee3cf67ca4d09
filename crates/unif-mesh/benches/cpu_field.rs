//! CPU field speed: points per second of the batched parallel [`CpuField`]
//! against the per-point [`ReferenceField`], and the time to mesh one pose
//! on the CPU field at 128³ (and 256³ with `UNIF_BENCH_RES=128,256`).
//!
//! `cargo bench -p unif-mesh --bench cpu_field`; the model is `UNIF_MODEL`
//! (a `.unif` file), else `runs/demo/demo.unif` when it exists, else the
//! bone-centred initial model (7 cm spheres).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::time::Instant;

use glam::Vec3;
use unif_core::init::{InitConfig, SplitMix64, init_model};
use unif_core::{PartTable, Pose, Skeleton, UnifModel};
use unif_host::min_median;
use unif_mesh::all_parts;
use unif_mesh::{CpuModel, MeshConfig, ReferenceField, UnionField, extract::Aabb, extract_mesh};

fn load_model() -> (UnifModel, String) {
    let path = std::env::var("UNIF_MODEL").ok().or_else(|| {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../../runs/demo/demo.unif");
        std::path::Path::new(p).exists().then(|| p.to_string())
    });
    if let Some(p) = path {
        let bytes = std::fs::read(&p).expect("read the model");
        let (m, _) = unif_core::model_file::decode(&bytes).expect("decode the model");
        return (m, p);
    }
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let cfg = InitConfig {
        radius: 0.07,
        ..Default::default()
    };
    (
        init_model(s, t, &cfg),
        "initial model (7 cm spheres)".into(),
    )
}

fn main() {
    println!("host: {}", unif_host::summary());
    let (model, name) = load_model();
    println!(
        "model: {name}; {} parts, width {}; {} rayon threads",
        model.part_count(),
        model.sdf.arch.hidden.first().copied().unwrap_or(0),
        rayon::current_num_threads()
    );
    let mut pose = Pose::rest(24);
    pose.local_axis_angles[16] = Vec3::new(0.0, 0.0, -0.9);
    pose.local_axis_angles[18] = Vec3::new(0.0, -1.0, 0.0);
    pose.local_axis_angles[4] = Vec3::new(0.7, 0.0, 0.0);
    let posed = model.pose(&pose).unwrap();
    let bounds = Aabb::body(&posed.joints);
    let mut rng = SplitMix64::new(1);
    let mut points = |n: usize| -> Vec<Vec3> {
        (0..n)
            .map(|_| {
                let u = Vec3::new(
                    rng.uniform() as f32,
                    rng.uniform() as f32,
                    rng.uniform() as f32,
                );
                bounds.min + u * bounds.size()
            })
            .collect()
    };
    let full = all_parts(model.part_count());
    let parts = model.part_count() as f64;
    let pr = points(2000);
    let t = Instant::now();
    let a = ReferenceField { posed: &posed }
        .evaluate(&pr, &vec![full; pr.len()])
        .unwrap();
    let ref_rate = pr.len() as f64 / t.elapsed().as_secs_f64();
    let pf = points(100_000);
    let packed = CpuModel::new(&model);
    let t = Instant::now();
    let b = packed
        .field(&posed)
        .evaluate(&pf, &vec![full; pf.len()])
        .unwrap();
    let fast_rate = pf.len() as f64 / t.elapsed().as_secs_f64();
    let c = packed
        .field(&posed)
        .evaluate(&pr, &vec![full; pr.len()])
        .unwrap();
    let worst = a
        .sdf
        .iter()
        .zip(&c.sdf)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert_eq!(b.sdf.len(), pf.len());
    println!(
        "all {parts} parts per point: reference {ref_rate:.0} points/s ({:.0} part evaluations/s, one thread); \
         CpuField {fast_rate:.0} points/s ({:.0} part evaluations/s): {:.1}× ; worst |ΔF| {worst:e} m",
        ref_rate * parts,
        fast_rate * parts,
        fast_rate / ref_rate
    );
    let resolutions: Vec<u32> = match std::env::var("UNIF_BENCH_RES") {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => vec![128],
    };
    let repeat: usize = std::env::var("UNIF_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
        .max(1);
    for res in resolutions {
        let cfg = MeshConfig::with_resolution(res);
        let mut walls = Vec::new();
        let mut evals = Vec::new();
        for _ in 1..repeat {
            let t0 = Instant::now();
            let (_, st) = extract_mesh(&mut packed.field(&posed), bounds, &cfg).unwrap();
            walls.push(t0.elapsed().as_secs_f64());
            evals.push(st.seconds_evaluating);
        }
        let t0 = Instant::now();
        let (mesh, st) = extract_mesh(&mut packed.field(&posed), bounds, &cfg).unwrap();
        walls.push(t0.elapsed().as_secs_f64());
        evals.push(st.seconds_evaluating);
        if repeat > 1 {
            let (wmin, wmed) = min_median(&walls);
            let (emin, emed) = min_median(&evals);
            println!(
                "{res}³ on the CPU field over {repeat} runs: total min {wmin:.3} s, median {wmed:.3} s; evaluating min {emin:.3} s, median {emed:.3} s"
            );
        }
        println!(
            "{res}³ on the CPU field (grid {:?}, h = {:.1} mm): {:.2} s total, {:.2} s evaluating, {:.3} s marching; \
             {} vertices; {} points, {} part evaluations ({:.0} points/s; pruning saves {:.1} %)",
            st.grid,
            st.cell_size * 1000.0,
            t0.elapsed().as_secs_f64(),
            st.seconds_evaluating,
            st.seconds_marching,
            mesh.vertex_count(),
            st.points_evaluated,
            st.part_evaluations,
            st.points_evaluated as f64 / st.seconds_evaluating,
            100.0 * (1.0 - st.part_evaluations as f64 / st.part_evaluations_unpruned as f64)
        );
    }
}
