//! Meshing speed: one pose at 128³ and 256³ (paper-size networks, width
//! 64, bone-centred initial spheres of 7 cm), points evaluated per second,
//! and the part evaluations that pruning saves.
//!
//! `cargo bench -p unif-gpu` (set `UNIF_BENCH_RES=128` to skip 256³).

use std::time::Instant;

use glam::Vec3;
use unif_core::init::{InitConfig, init_model};
use unif_core::{PartTable, Pose, Skeleton};
use unif_gpu::{GpuContext, MeshConfig, SdfPipeline, mesh_pose};

fn main() {
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("no GPU adapter, nothing to measure: {e}");
            return;
        }
    };
    println!("device: {}", ctx.describe());
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s).unwrap();
    let model = init_model(
        s,
        t,
        &InitConfig {
            radius: 0.07,
            ..Default::default()
        },
    );
    let mut pose = Pose::rest(24);
    pose.local_axis_angles[16] = Vec3::new(0.0, 0.0, -0.9);
    pose.local_axis_angles[18] = Vec3::new(0.0, -1.0, 0.0);
    pose.local_axis_angles[4] = Vec3::new(0.7, 0.0, 0.0);
    let mut pipeline = SdfPipeline::new(&ctx, &model).unwrap();
    let resolutions: Vec<u32> = match std::env::var("UNIF_BENCH_RES") {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => vec![128, 256],
    };
    for res in resolutions {
        let cfg = MeshConfig::with_resolution(res);
        let t0 = Instant::now();
        let (mesh, st) = mesh_pose(&mut pipeline, &model, &pose, None, &cfg).unwrap();
        let wall = t0.elapsed().as_secs_f64();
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
        for l in &st.levels {
            println!(
                "  level {:>4}: {:>8} cells, {:>8} new nodes, {:>9} part evaluations",
                l.resolution, l.active_cells, l.nodes_evaluated, l.part_evaluations
            );
        }
    }
}
