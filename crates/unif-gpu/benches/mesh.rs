//! Meshing speed: one pose at 128³ and 256³ (paper-size networks, width
//! 64, bone-centred initial spheres of 7 cm), points evaluated per second,
//! and the part evaluations that pruning saves.
//!
//! `cargo bench -p unif-gpu` (set `UNIF_BENCH_RES=128` to skip 256³;
//! `UNIF_MODEL=assets/demo.unif` meshes a trained model instead of the
//! initial one; `UNIF_BENCH_REPEAT=N` meshes each resolution N times and
//! prints the min and median; `UNIF_BENCH_CPU=1` meshes each time on the
//! CPU field too, alternating, and prints the GPU/CPU time ratio, the load
//! average and each level's time on both fields, and the raw rate on both;
//! `UNIF_BENCH_WIDTH=N` sets the initial model's width;
//! `UNIF_BENCH_WEIGHTS=workgroup,texture` runs everything once per weight
//! source of `part_sdf`, in that order; the default is the one the adapter
//! gets).

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::time::Instant;

use glam::Vec3;
use unif_core::init::{InitConfig, init_model};
use unif_core::{PartTable, Pose, Skeleton};
use unif_gpu::{GpuContext, GpuField, SdfPipeline, WeightSource};
use unif_host::min_median;
use unif_mesh::{Aabb, CpuModel, MeshConfig, UnionField, extract_mesh};

fn main() {
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("no GPU adapter, nothing to measure: {e}");
            return;
        }
    };
    println!("device: {}", ctx.describe());
    println!("host: {}", unif_host::summary());
    let model = match std::env::var("UNIF_MODEL") {
        Ok(path) => {
            let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            println!("model: {path}");
            unif_core::model_file::decode(&bytes)
                .unwrap_or_else(|e| panic!("{path}: {e}"))
                .0
        }
        Err(_) => {
            println!("model: initial (7 cm spheres)");
            let s = Skeleton::smpl_mean();
            let t = PartTable::smpl(&s).unwrap();
            let width = std::env::var("UNIF_BENCH_WIDTH")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(InitConfig::default().width);
            println!("width {width}");
            init_model(
                s,
                t,
                &InitConfig {
                    radius: 0.07,
                    width,
                    ..Default::default()
                },
            )
        }
    };
    let repeat: usize = std::env::var("UNIF_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
        .max(1);
    let mut pose = Pose::rest(24);
    pose.local_axis_angles[16] = Vec3::new(0.0, 0.0, -0.9);
    pose.local_axis_angles[18] = Vec3::new(0.0, -1.0, 0.0);
    pose.local_axis_angles[4] = Vec3::new(0.7, 0.0, 0.0);
    let sources: Vec<WeightSource> = match std::env::var("UNIF_BENCH_WEIGHTS") {
        Ok(v) => v
            .split(',')
            .map(|s| {
                WeightSource::parse(s.trim()).unwrap_or_else(|| {
                    panic!("UNIF_BENCH_WEIGHTS: {s:?} is not workgroup or texture")
                })
            })
            .collect(),
        Err(_) => vec![WeightSource::for_adapter(&ctx.info)],
    };
    for source in sources {
        println!("== part_sdf weights from: {}", source.name());
        let mut pipeline = SdfPipeline::with_weight_source(&ctx, &model, source).unwrap();
        run(&model, &pose, repeat, &mut pipeline);
    }
}

/// The raw rate and the meshings on one pipeline.
fn run(model: &unif_core::UnifModel, pose: &Pose, repeat: usize, pipeline: &mut SdfPipeline) {
    // Raw field rate: `UNIF_BENCH_POINTS` random points in the body's box,
    // every part at every point (as the CPU field bench's rate).
    let n_rate: usize = std::env::var("UNIF_BENCH_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    if n_rate > 0 {
        let posed = model.pose(pose).unwrap();
        let bounds = unif_mesh::Aabb::body(&posed.joints);
        let mut rng = unif_core::init::SplitMix64::new(1);
        let xs: Vec<Vec3> = (0..n_rate)
            .map(|_| {
                let u = Vec3::new(
                    rng.uniform() as f32,
                    rng.uniform() as f32,
                    rng.uniform() as f32,
                );
                bounds.min + u * bounds.size()
            })
            .collect();
        let masks = vec![unif_mesh::all_parts(model.part_count()); n_rate];
        pipeline.set_pose(&posed).unwrap();
        pipeline.evaluate(&xs[..64], &masks[..64]).unwrap(); // compile/warm
        let mut secs = Vec::new();
        for _ in 0..repeat {
            let t0 = Instant::now();
            pipeline.evaluate(&xs, &masks).unwrap();
            secs.push(t0.elapsed().as_secs_f64());
        }
        let (min, med) = min_median(&secs);
        println!(
            "all {} parts at {n_rate} points: min {min:.3} s, median {med:.3} s ({:.0} points/s, {:.0} part evaluations/s at the min)",
            model.part_count(),
            n_rate as f64 / min,
            (n_rate * model.part_count()) as f64 / min
        );
        if std::env::var("UNIF_BENCH_CPU").is_ok_and(|v| v == "1") {
            let cpu = CpuModel::new(model);
            let mut secs = Vec::new();
            for _ in 0..repeat {
                let t0 = Instant::now();
                cpu.field(&posed).evaluate(&xs, &masks).unwrap();
                secs.push(t0.elapsed().as_secs_f64());
            }
            let (cmin, cmed) = min_median(&secs);
            println!(
                "  the same on the CPU field: min {cmin:.3} s, median {cmed:.3} s; GPU/CPU {:.2} at the min (load average {})",
                min / cmin,
                unif_host::load_average_text()
            );
        }
    }
    let resolutions: Vec<u32> = match std::env::var("UNIF_BENCH_RES") {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => vec![128, 256],
    };
    // With UNIF_BENCH_CPU=1 every GPU meshing is followed by one on the CPU
    // field (unif-mesh's `CpuField`, all cores) of the same pose and box, in
    // this process: on a shared, loaded machine the two then see the same
    // load, and the ratio of their times is what the bench reports.
    let compare = std::env::var("UNIF_BENCH_CPU").is_ok_and(|v| v == "1");
    let cpu_model = compare.then(|| CpuModel::new(model));
    let posed = model.pose(pose).unwrap();
    let bounds = Aabb::body(&posed.joints);
    for res in resolutions {
        let cfg = MeshConfig::with_resolution(res);
        println!(
            "load average before {res}³: {}",
            unif_host::load_average_text()
        );
        let mut walls = Vec::new();
        let mut evals = Vec::new();
        let mut cpu_walls = Vec::new();
        let mut last = None;
        let mut cpu_last = None;
        let timings_before = pipeline.timings;
        for _ in 0..repeat {
            let t0 = Instant::now();
            let mut field = GpuField::new(pipeline, &posed).unwrap();
            let (mesh, st) = extract_mesh(&mut field, bounds, &cfg).unwrap();
            walls.push(t0.elapsed().as_secs_f64());
            evals.push(st.seconds_evaluating);
            last = Some((mesh, st));
            if let Some(cpu) = &cpu_model {
                let t0 = Instant::now();
                let (mesh, st) = extract_mesh(&mut cpu.field(&posed), bounds, &cfg).unwrap();
                cpu_walls.push(t0.elapsed().as_secs_f64());
                cpu_last = Some((mesh, st));
            }
        }
        let t = pipeline.timings;
        let (mesh, st) = last.expect("at least one run");
        let wall = walls[walls.len() - 1];
        let (wmin, wmed) = min_median(&walls);
        if repeat > 1 {
            let (emin, emed) = min_median(&evals);
            println!(
                "{res}³ over {repeat} runs: total min {wmin:.3} s, median {wmed:.3} s; evaluating min {emin:.3} s, median {emed:.3} s"
            );
        }
        println!(
            "  GPU field time by phase over the runs: host job lists {:.3} s, upload+submit {:.3} s, \
             device (both passes) + map {:.3} s, unpack {:.3} s",
            t.prepare - timings_before.prepare,
            t.submit - timings_before.submit,
            t.device - timings_before.device,
            t.unpack - timings_before.unpack
        );
        println!(
            "{res}³ (grid {:?}, h = {:.1} mm): {:.2} s total, {:.2} s evaluating, {:.3} s marching cubes (CPU); \
             {} vertices, {} triangles",
            st.grid,
            st.cell_size * 1000.0,
            wall,
            st.seconds_evaluating,
            st.seconds_marching,
            mesh.vertex_count(),
            mesh.triangles.len()
        );
        println!(
            "  points evaluated {} ({:.0} points/s, {:.0} part evaluations/s); part evaluations {} of {} \
             without pruning: pruning saves {:.1} %",
            st.points_evaluated,
            st.points_evaluated as f64 / st.seconds_evaluating,
            st.part_evaluations as f64 / st.seconds_evaluating,
            st.part_evaluations,
            st.part_evaluations_unpruned,
            100.0 * (1.0 - st.part_evaluations as f64 / st.part_evaluations_unpruned as f64)
        );
        let cpu_levels = cpu_last.as_ref().map(|(_, s)| &s.levels);
        for (i, l) in st.levels.iter().enumerate() {
            let cpu = cpu_levels
                .and_then(|c| c.get(i))
                .map(|c| format!(", CPU field {:.3} s", c.seconds_evaluating))
                .unwrap_or_default();
            println!(
                "  level {:>4}: {:>8} cells, {:>8} new nodes, {:>9} part evaluations, GPU field {:.3} s{cpu}",
                l.resolution,
                l.active_cells,
                l.nodes_evaluated,
                l.part_evaluations,
                l.seconds_evaluating
            );
        }
        if let Some((cpu_mesh, cpu_st)) = cpu_last {
            let (cmin, cmed) = min_median(&cpu_walls);
            println!(
                "{res}³ CPU field ({} rayon threads), alternating with the GPU runs: total min {cmin:.3} s, median {cmed:.3} s; \
                 {} triangles ({} on the GPU field), {} part evaluations",
                rayon_threads(),
                cpu_mesh.triangles.len(),
                mesh.triangles.len(),
                cpu_st.part_evaluations
            );
            println!(
                "{res}³ GPU/CPU time ratio: {:.2} at the min, {:.2} at the median (load average after: {})",
                wmin / cmin,
                wmed / cmed,
                unif_host::load_average_text()
            );
        }
    }
}

/// Threads the CPU field runs on (rayon's global pool).
fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
