//! `unif`: mesh a trained model in one pose (`unif mesh`) or along a motion
//! (`unif animate`). Poses come from a sequence manifest, a unif pose file,
//! CAPE/AMASS npz or BVH (see `docs/pose-format.md`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use unif_cli::{FieldKind, Mesher, PoseOptions, PoseSet, load_poses};
use unif_core::{Pose, UnifModel};
use unif_gpu::extract::MeshConfig;
use unif_gpu::render::{Camera, RenderConfig, Renderer, write_gif, write_png};
use unif_gpu::{GpuContext, Mesh};

#[derive(Parser)]
#[command(name = "unif", version, about = "Mesh and animate UNIF avatars")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Mesh the model in one pose (rest pose without --pose).
    Mesh(MeshArgs),
    /// Mesh every frame of a motion: one PLY/OBJ per frame, a GLB, a GIF.
    Animate(AnimateArgs),
}

#[derive(Args)]
struct Common {
    /// The `.unif` model file.
    model: PathBuf,
    /// Finest grid cells along the body box's longest axis (32·2ᵏ).
    #[arg(long, default_value_t = 256)]
    resolution: u32,
    /// Which evaluator meshes.
    #[arg(long, value_enum, default_value_t = FieldKind::Auto)]
    field: FieldKind,
    /// BVH units in metres (0.01 for centimetres); default: inferred.
    #[arg(long)]
    bvh_scale: Option<f32>,
    /// BVH joint-name overrides (JSON, see docs/pose-format.md).
    #[arg(long)]
    joint_map: Option<PathBuf>,
    /// The pose source is z-up (AMASS): turn it to unif's y-up world.
    #[arg(long)]
    z_up: bool,
    /// Picture width and height, pixels.
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Camera azimuth about +y, degrees (0 = from the front, +z).
    #[arg(long, default_value_t = 25.0)]
    azimuth: f32,
    /// Camera elevation, degrees.
    #[arg(long, default_value_t = 10.0)]
    elevation: f32,
}

#[derive(Args)]
struct MeshArgs {
    #[command(flatten)]
    common: Common,
    /// Pose source: sequence.json, *.poses.json, *.npz or *.bvh.
    #[arg(long)]
    pose: Option<PathBuf>,
    /// Frame of the pose source.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Output mesh: .ply, .obj or .glb.
    #[arg(long)]
    out: PathBuf,
    /// Also render a PNG picture.
    #[arg(long)]
    png: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
enum FrameFormat {
    Ply,
    Obj,
}

#[derive(Args)]
struct AnimateArgs {
    #[command(flatten)]
    common: Common,
    /// Pose source: sequence.json, *.poses.json, *.npz or *.bvh.
    #[arg(long)]
    poses: PathBuf,
    /// Folder for one mesh per frame (frame_0000.ply, …).
    #[arg(long)]
    out_dir: PathBuf,
    /// Per-frame mesh format.
    #[arg(long, value_enum, default_value_t = FrameFormat::Ply)]
    format: FrameFormat,
    /// Also write the animation as one GLB (a flip-book of frames).
    #[arg(long)]
    glb: Option<PathBuf>,
    /// Also render an animated GIF.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Use every N-th frame.
    #[arg(long, default_value_t = 1)]
    every: usize,
}

fn load_model(path: &Path) -> Result<UnifModel> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (model, _) = unif_core::model_file::decode(&bytes)
        .with_context(|| format!("{}: not a readable .unif model", path.display()))?;
    Ok(model)
}

fn pose_options(c: &Common) -> PoseOptions {
    PoseOptions {
        bvh_metres_per_unit: c.bvh_scale,
        joint_map: c.joint_map.clone(),
        z_up: c.z_up,
    }
}

fn mesher<'m>(model: &'m UnifModel, c: &Common) -> Result<Mesher<'m>> {
    let m = Mesher::new(model, c.field, MeshConfig::with_resolution(c.resolution))
        .context("setting up the field")?;
    eprintln!("meshing at {}³ on the {}", c.resolution, m.describe());
    Ok(m)
}

fn mesh_one(m: &mut Mesher<'_>, pose: &Pose, name: &str) -> Result<Mesh> {
    let t = Instant::now();
    let (mesh, st) = m.mesh(pose).with_context(|| format!("meshing {name}"))?;
    eprintln!(
        "{name}: {} vertices, {} triangles in {:.2} s ({} points, pruning saved {:.0} % of part evaluations)",
        mesh.vertex_count(),
        mesh.triangles.len(),
        t.elapsed().as_secs_f64(),
        st.points_evaluated,
        100.0 * (1.0 - st.part_evaluations as f64 / st.part_evaluations_unpruned.max(1) as f64)
    );
    if mesh.triangles.is_empty() {
        bail!("{name}: the surface does not cross the body box (empty mesh)");
    }
    Ok(mesh)
}

/// A renderer on the meshing GPU, or on a fresh context (lavapipe is fine
/// for pictures).
fn renderer(m: &Mesher<'_>) -> Result<Renderer> {
    let ctx = match m.gpu_context() {
        Some(c) => c.clone(),
        None => GpuContext::new().context("opening a GPU adapter for the pictures")?,
    };
    Ok(Renderer::new(&ctx))
}

fn picture_config(c: &Common) -> RenderConfig {
    RenderConfig {
        width: c.size,
        height: c.size,
        ..RenderConfig::default()
    }
}

fn run_mesh(a: MeshArgs) -> Result<()> {
    let c = &a.common;
    let model = load_model(&c.model)?;
    let (pose, name) = match &a.pose {
        Some(p) => {
            let set = load_poses(p, &model.skeleton, &pose_options(c))?.frame(a.frame, p)?;
            (set.poses[0].clone(), set.names[0].clone())
        }
        None => (Pose::rest(model.skeleton.len()), "rest pose".to_string()),
    };
    let mut m = mesher(&model, c)?;
    let mesh = mesh_one(&mut m, &pose, &name)?;
    unif_gpu::export::write_mesh(&mesh, &a.out)?;
    eprintln!("wrote {}", a.out.display());
    if let Some(png) = &a.png {
        let r = renderer(&m)?;
        let (lo, hi) = mesh.bounds().expect("non-empty mesh");
        let img = r.render(
            &mesh,
            &Camera::framing(lo, hi, c.azimuth, c.elevation),
            &picture_config(c),
        )?;
        write_png(&img, png)?;
        eprintln!("wrote {}", png.display());
    }
    Ok(())
}

fn run_animate(a: AnimateArgs) -> Result<()> {
    let c = &a.common;
    if a.every == 0 {
        bail!("--every must be at least 1");
    }
    let model = load_model(&c.model)?;
    let set: PoseSet = load_poses(&a.poses, &model.skeleton, &pose_options(c))?.every(a.every);
    eprintln!("{}: {} frames", a.poses.display(), set.poses.len());
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let mut m = mesher(&model, c)?;
    let ext = match a.format {
        FrameFormat::Ply => "ply",
        FrameFormat::Obj => "obj",
    };
    let mut meshes = Vec::with_capacity(set.poses.len());
    for (i, (pose, name)) in set.poses.iter().zip(&set.names).enumerate() {
        let mesh = mesh_one(&mut m, pose, &format!("frame {i} ({name})"))?;
        let path = a.out_dir.join(format!("frame_{i:04}.{ext}"));
        unif_gpu::export::write_mesh(&mesh, &path)?;
        meshes.push(mesh);
    }
    eprintln!("wrote {} frames to {}", meshes.len(), a.out_dir.display());
    if let Some(glb) = &a.glb {
        unif_gpu::gltf::write_glb(&meshes, set.frame_seconds, glb)?;
        eprintln!("wrote {}", glb.display());
    }
    if let Some(gif) = &a.gif {
        let r = renderer(&m)?;
        // One camera for every frame: the box of all frames.
        let (mut lo, mut hi) = meshes[0].bounds().expect("non-empty mesh");
        for mesh in &meshes[1..] {
            let (l, h) = mesh.bounds().expect("non-empty mesh");
            lo = lo.min(l);
            hi = hi.max(h);
        }
        let camera = Camera::framing(lo, hi, c.azimuth, c.elevation);
        let cfg = picture_config(c);
        let frames = meshes
            .iter()
            .map(|mesh| r.render(mesh, &camera, &cfg))
            .collect::<Result<Vec<_>, _>>()?;
        let frame_ms = (set.frame_seconds * 1000.0).round().max(20.0) as u32;
        write_gif(&frames, frame_ms, gif)?;
        eprintln!("wrote {}", gif.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Mesh(a) => run_mesh(a),
        Command::Animate(a) => run_animate(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
