//! Meshes an initial model (bone-centred spheres) in a pose and writes a
//! PNG, a turntable GIF, a GLB, a PLY and an OBJ into the given folder.
//!
//! `cargo run --release -p unif-gpu --example pictures -- <out-dir> [resolution]`

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use glam::Vec3;
use unif_core::init::{InitConfig, init_model};
use unif_core::{PartTable, Pose, Skeleton};
use unif_gpu::render::{turntable, write_gif, write_png};
use unif_gpu::{Camera, GpuContext, GpuModelField, RenderConfig, Renderer};
use unif_mesh::{MeshConfig, Mesher};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: pictures <out-dir> [resolution]")?,
    );
    let res: u32 = args.next().map(|r| r.parse()).transpose()?.unwrap_or(128);
    std::fs::create_dir_all(&out)?;
    let ctx = GpuContext::new()?;
    eprintln!("device: {}", ctx.describe());
    let s = Skeleton::smpl_mean();
    let t = PartTable::smpl(&s)?;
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
    let field = GpuModelField::new(&ctx, &model)?;
    let mut mesher = Mesher::new(&model, Box::new(field), MeshConfig::with_resolution(res))?;
    let (mesh, stats) = mesher.mesh(&pose)?;
    eprintln!(
        "{} vertices, {} triangles in {:.2} s",
        mesh.vertex_count(),
        mesh.triangles.len(),
        stats.seconds_total
    );
    let renderer = Renderer::new(&ctx);
    let (lo, hi) = mesh.bounds().ok_or("empty mesh")?;
    let cfg = RenderConfig {
        width: 320,
        height: 400,
        ..Default::default()
    };
    let img = renderer.render(&mesh, &Camera::framing(lo, hi, 20.0, 10.0), &cfg)?;
    write_png(&img, &out.join("unif-init-spheres.png"))?;
    let small = RenderConfig {
        width: 160,
        height: 200,
        ..Default::default()
    };
    write_gif(
        &turntable(&renderer, &mesh, 24, 10.0, &small)?,
        80,
        &out.join("turntable.gif"),
    )?;
    unif_mesh::gltf::write_glb(std::slice::from_ref(&mesh), 1.0, &out.join("mesh.glb"))?;
    unif_data::export::write_mesh(&mesh, &out.join("mesh.ply"))?;
    unif_data::export::write_mesh(&mesh, &out.join("mesh.obj"))?;
    Ok(())
}
