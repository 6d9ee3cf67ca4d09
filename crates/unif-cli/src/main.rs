//! `unif`: mesh a trained model in one pose (`unif mesh`), along a motion
//! (`unif animate`), export it as a rigged GLB (`unif export-rig`), print
//! the posed joints of a frame (`unif joints`) or check its shells in a few
//! poses (`unif check`). Poses come from a sequence
//! manifest, a unif pose file, CAPE/AMASS npz or BVH (see
//! `docs/pose-format.md`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Parser, Subcommand, ValueEnum};
use glam::Vec3;
use unif_cli::{
    FrameSpec, PoseOptions, PoseSet, check_output_file, load_poses, prepare_output_folder,
};
use unif_core::{Pose, UnifModel};
use unif_gpu::GpuContext;
use unif_gpu::render::{Camera, Look, RenderConfig, Renderer, write_gif, write_png};
use unif_mesh::extract::{MAX_RESOLUTION, MeshConfig};
use unif_mesh::gltf::RigMotion;
use unif_mesh::rig::{Rig, floor_offset};
use unif_mesh::{FieldChoice, Mesh, Mesher};

/// Largest picture side, pixels.
const MAX_PICTURE_SIZE: u32 = 8192;

#[derive(Parser)]
#[command(name = "unif", version, about = "Mesh, animate and rig UNIF avatars")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Mesh the model in one pose (rest pose without --pose).
    Mesh(MeshArgs),
    /// Mesh every frame of a motion: one PLY/OBJ per frame, a flip-book GLB, a GIF.
    Animate(AnimateArgs),
    /// One rest-pose mesh on a glTF skin of the model's skeleton (Blender
    /// imports an armature), optionally with a motion as one animation.
    ExportRig(RigArgs),
    /// Print the posed joints of one frame as JSON (to check a skeleton
    /// convention).
    Joints(JointsArgs),
    /// Mesh the model in the rest pose and in walk, squat and arms-overhead
    /// frames and measure each mesh: connected shells, closed internal
    /// cavities, how far each part reaches from its bone.
    Check(CheckArgs),
}

#[derive(Args)]
struct ModelArgs {
    /// The `.unif` model file.
    model: PathBuf,
    /// Finest grid cells along the body box's longest axis (32·2ᵏ, at most 1024).
    #[arg(long, default_value_t = 256)]
    resolution: u32,
    /// Which evaluator meshes: auto = the GPU on a hardware adapter, else
    /// the CPU field; gpu = the GPU (an error without an adapter).
    #[arg(long, default_value = "auto")]
    field: FieldChoice,
}

#[derive(Args)]
struct SourceArgs {
    /// BVH units in metres (0.01 for centimetres); default: inferred.
    #[arg(long, allow_negative_numbers = true)]
    bvh_scale: Option<f32>,
    /// BVH joint-name overrides (JSON, see docs/pose-format.md).
    #[arg(long)]
    joint_map: Option<PathBuf>,
    /// The pose source is z-up (AMASS): turn it to unif's y-up world.
    #[arg(long)]
    z_up: bool,
}

#[derive(Args)]
struct PictureArgs {
    /// Picture width and height, pixels.
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Camera azimuth about +y, degrees (0 = from the front, +z).
    #[arg(long, default_value_t = 25.0, allow_negative_numbers = true)]
    azimuth: f32,
    /// Camera elevation, degrees.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    elevation: f32,
    /// Colours of the picture: parts (the part palette; the default of
    /// mesh and animate) or clay (one uniform grey, shaded: the shape
    /// alone; the default of check).
    #[arg(long, value_enum)]
    look: Option<LookArg>,
}

/// `--look`: how pictures colour the mesh.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LookArg {
    /// The part palette.
    Parts,
    /// Uniform grey, shaded.
    Clay,
}

/// A GIF frame's longest delay: 65 535 hundredths of a second.
const MAX_GIF_FRAME_MS: u32 = 655_350;

/// Free margin around the framed box at every side, as a fraction of the
/// picture's width.
const PICTURE_MARGIN: f32 = 0.04;

/// Where the written files put the origin.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Origin {
    /// On the floor under the pelvis: x and z of the pelvis and the lowest
    /// point of the surface at 0 (the default for GLB).
    Floor,
    /// The model's own frame, as the scans and poses (the default for PLY/OBJ).
    Model,
}

/// The origin an output gets: the flag, or floor for GLB and the model's
/// frame for PLY/OBJ.
fn origin_for(flag: Option<Origin>, glb: bool) -> Origin {
    flag.unwrap_or(if glb { Origin::Floor } else { Origin::Model })
}

#[derive(Args)]
struct MeshArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    source: SourceArgs,
    #[command(flatten)]
    picture: PictureArgs,
    /// Pose source: sequence.json, *.poses.json, *.npz or *.bvh.
    #[arg(long)]
    pose: Option<PathBuf>,
    /// Frame of the pose source: a global index (a manifest's frames count
    /// on across its clips, in manifest order) or clip:index [default: 0].
    #[arg(long)]
    frame: Option<FrameSpec>,
    /// Output mesh: .ply, .obj or .glb.
    #[arg(long)]
    out: PathBuf,
    /// Also render a PNG picture.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Origin of the written mesh (default: floor for .glb, model for .ply/.obj).
    #[arg(long, value_enum)]
    origin: Option<Origin>,
}

#[derive(Clone, Copy, ValueEnum)]
enum FrameFormat {
    Ply,
    Obj,
}

#[derive(Args)]
struct AnimateArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    source: SourceArgs,
    #[command(flatten)]
    picture: PictureArgs,
    /// Pose source: sequence.json, *.poses.json, *.npz or *.bvh.
    #[arg(long)]
    poses: PathBuf,
    /// Folder for one mesh per frame, named after the source's frames
    /// (walk_0002.ply, …); created if missing.
    #[arg(long)]
    out_dir: PathBuf,
    /// Per-frame mesh format.
    #[arg(long, value_enum, default_value_t = FrameFormat::Ply)]
    format: FrameFormat,
    /// Also write the animation as one GLB (a flip-book of meshes; see
    /// export-rig for a skinned one).
    #[arg(long)]
    glb: Option<PathBuf>,
    /// Also render an animated GIF.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// Use every N-th frame.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Origin of the written meshes (default: floor for the GLB, model for
    /// the per-frame files).
    #[arg(long, value_enum)]
    origin: Option<Origin>,
}

#[derive(Args)]
struct RigArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    source: SourceArgs,
    /// The rigged GLB.
    #[arg(long)]
    out: PathBuf,
    /// A motion to add as one animation: sequence.json, *.poses.json, *.npz or *.bvh.
    #[arg(long)]
    motion: Option<PathBuf>,
    /// Use every N-th frame of the motion.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Skinning sharpness k, per metre: weights exp(−k (f_n − min f)) over
    /// the parts (docs/rig.md); smaller blends over a wider band.
    #[arg(long, default_value_t = unif_mesh::rig::DEFAULT_SHARPNESS_PER_M, allow_negative_numbers = true)]
    skin_sharpness: f32,
    /// Frames of the motion at which the skinned mesh is compared with the
    /// model's own surface (0: none).
    #[arg(long, default_value_t = 3)]
    check_frames: usize,
    /// Origin of the rig (default: floor).
    #[arg(long, value_enum)]
    origin: Option<Origin>,
}

#[derive(Args)]
struct CheckArgs {
    /// The `.unif` model file.
    model: PathBuf,
    /// Finest grid cells along the body box's longest axis (32·2ᵏ, at
    /// most 1024). Gaps and pockets narrower than a cell (~2 cm at 128)
    /// can hide: 256 finds gaps 128 does not (the demo avatar shipped
    /// before 2026-12-18 showed its detached right hand only at 256).
    #[arg(long, default_value_t = 128)]
    resolution: u32,
    /// Which evaluator meshes (as for `unif mesh`).
    #[arg(long, default_value = "auto")]
    field: FieldChoice,
    /// Also write the full report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write each frame's mesh here (`rest.ply`, `walk_025.ply`, …,
    /// the model's frame) and, where a GPU adapter is found, a clay
    /// picture of it (`rest.png`, …); created if missing.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    #[command(flatten)]
    picture: PictureArgs,
}

#[derive(Args)]
struct JointsArgs {
    /// The `.unif` model file.
    model: PathBuf,
    #[command(flatten)]
    source: SourceArgs,
    /// Pose source (default: the rest pose).
    #[arg(long)]
    pose: Option<PathBuf>,
    /// Frame of the pose source: a global index or clip:index [default: 0].
    #[arg(long)]
    frame: Option<FrameSpec>,
    /// Write the JSON here instead of standard output.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn load_model(path: &Path) -> Result<UnifModel> {
    let bytes = unif_data::input::read_bytes(
        path,
        unif_data::input::limits::MAX_MODEL_FILE_BYTES,
        "model",
    )?;
    let decoded = unif_core::model_file::decode_file(&bytes)
        .with_context(|| format!("{}: not a readable .unif model", path.display()))?;
    for w in &decoded.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(decoded.model)
}

fn check_model_args(m: &ModelArgs) -> Result<MeshConfig> {
    ensure!(
        m.resolution <= MAX_RESOLUTION,
        "--resolution {}: at most {MAX_RESOLUTION}",
        m.resolution
    );
    let cfg = MeshConfig::with_resolution(m.resolution);
    cfg.refinements()
        .map_err(|e| anyhow::anyhow!("--resolution {}: {e}", m.resolution))?;
    Ok(cfg)
}

/// The pose-source options, given the source (its flag and path) if any:
/// an option nothing would read is an error, not ignored.
fn check_source_args(s: &SourceArgs, source: (&str, Option<&Path>)) -> Result<()> {
    if let Some(k) = s.bvh_scale {
        ensure!(
            k.is_finite() && k > 0.0,
            "--bvh-scale {k}: metres per BVH unit must be a finite number > 0"
        );
    }
    let bvh_only = [
        ("--bvh-scale", s.bvh_scale.is_some()),
        ("--joint-map", s.joint_map.is_some()),
    ];
    let (source_flag, path) = source;
    let Some(path) = path else {
        for (flag, given) in bvh_only.into_iter().chain([("--z-up", s.z_up)]) {
            ensure!(
                !given,
                "{flag} applies to a pose source, and no {source_flag} is given"
            );
        }
        return Ok(());
    };
    if unif_cli::output::extension(path).as_deref() != Some("bvh") {
        for (flag, given) in bvh_only {
            ensure!(
                !given,
                "{flag} applies to BVH files only, and {source_flag} {} is not a .bvh",
                path.display()
            );
        }
    }
    Ok(())
}

/// `--frame`, which only a pose source has: frame 0 when not given.
fn frame_of(
    frame: &Option<FrameSpec>,
    source: Option<&Path>,
    source_flag: &str,
) -> Result<FrameSpec> {
    match (frame, source) {
        (Some(_), None) => {
            anyhow::bail!("--frame picks a frame of a pose source, and no {source_flag} is given")
        }
        (Some(f), Some(_)) => Ok(f.clone()),
        (None, _) => Ok(FrameSpec::Global(0)),
    }
}

fn check_picture_args(p: &PictureArgs) -> Result<()> {
    ensure!(
        (1..=MAX_PICTURE_SIZE).contains(&p.size),
        "--size {}: pictures are 1 to {MAX_PICTURE_SIZE} pixels wide",
        p.size
    );
    for (flag, v) in [("--azimuth", p.azimuth), ("--elevation", p.elevation)] {
        ensure!(v.is_finite(), "{flag} {v}: not a finite angle");
    }
    Ok(())
}

fn pose_options(s: &SourceArgs) -> PoseOptions {
    PoseOptions {
        bvh_metres_per_unit: s.bvh_scale,
        joint_map: s.joint_map.clone(),
        z_up: s.z_up,
    }
}

/// Every frame of a pose source; says what a BVH retargeting inferred.
fn load_source(path: &Path, model: &UnifModel, s: &SourceArgs) -> Result<PoseSet> {
    let set = load_poses(path, &model.skeleton, &pose_options(s))?;
    if let Some(r) = &set.retarget {
        for line in r.lines() {
            eprintln!("{}: {line}", path.display());
        }
    }
    Ok(set)
}

/// The mesher on the field `field` picks, and the GPU it uses (if any),
/// so that pictures render on the same device.
struct Meshing<'m> {
    mesher: Mesher<'m>,
    gpu: Option<GpuContext>,
}

impl<'m> std::ops::Deref for Meshing<'m> {
    type Target = Mesher<'m>;
    fn deref(&self) -> &Mesher<'m> {
        &self.mesher
    }
}

impl std::ops::DerefMut for Meshing<'_> {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.mesher
    }
}

fn mesher<'m>(model: &'m UnifModel, cfg: MeshConfig, field: FieldChoice) -> Result<Meshing<'m>> {
    let resolution = cfg.resolution;
    let (f, gpu) = unif_gpu::open_field(model, field).context("setting up the field")?;
    let m = Mesher::new(model, f, cfg).context("setting up the field")?;
    eprintln!("meshing at {resolution}³ on the {}", m.describe());
    Ok(Meshing { mesher: m, gpu })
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

/// The floor offset of meshes in poses: pelvis x/z of the first pose, the
/// lowest vertex of all meshes.
fn floor_of(model: &UnifModel, first_pose: &Pose, meshes: &[Mesh]) -> Result<Vec3> {
    let pelvis = model.skeleton.forward_kinematics(first_pose)?.joints[0];
    let floor = meshes
        .iter()
        .filter_map(|m| m.bounds())
        .map(|(lo, _)| lo.y)
        .fold(f32::INFINITY, f32::min);
    Ok(floor_offset(pelvis, floor))
}

/// A renderer on the meshing GPU, or on a fresh context (lavapipe is fine
/// for pictures).
fn renderer(m: &Meshing<'_>) -> Result<Renderer> {
    let ctx = match &m.gpu {
        Some(c) => c.clone(),
        None => GpuContext::new().context("opening a GPU adapter for the pictures")?,
    };
    Ok(Renderer::new(&ctx))
}

fn picture_config(p: &PictureArgs) -> RenderConfig {
    RenderConfig {
        width: p.size,
        height: p.size,
        look: match p.look {
            Some(LookArg::Parts) | None => Look::Parts,
            Some(LookArg::Clay) => Look::Clay,
        },
        ..RenderConfig::default()
    }
}

/// One camera for every mesh: the box of all of them (a whole motion)
/// fills the square picture, seen from the flags' direction.
fn picture_camera(meshes: &[Mesh], p: &PictureArgs) -> Result<Camera> {
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for (l, h) in meshes.iter().filter_map(|m| m.bounds()) {
        lo = lo.min(l);
        hi = hi.max(h);
    }
    ensure!(lo.cmple(hi).all(), "nothing to picture (empty meshes)");
    Ok(Camera::fitting(
        lo,
        hi,
        p.azimuth,
        p.elevation,
        1.0,
        PICTURE_MARGIN,
    ))
}

fn run_mesh(a: MeshArgs) -> Result<()> {
    let cfg = check_model_args(&a.model)?;
    check_source_args(&a.source, ("--pose", a.pose.as_deref()))?;
    let frame = frame_of(&a.frame, a.pose.as_deref(), "--pose")?;
    check_picture_args(&a.picture)?;
    check_output_file(&a.out, "--out", &["ply", "obj", "glb"])?;
    if let Some(png) = &a.png {
        check_output_file(png, "--png", &["png"])?;
    }
    let model = load_model(&a.model.model)?;
    let (pose, name) = match &a.pose {
        Some(p) => {
            let set = load_source(p, &model, &a.source)?.frame(&frame, p)?;
            (set.poses[0].clone(), set.names[0].clone())
        }
        None => (Pose::rest(model.skeleton.len()), "rest pose".to_string()),
    };
    let mut m = mesher(&model, cfg, a.model.field)?;
    let mesh = mesh_one(&mut m, &pose, &name)?;
    let glb = unif_cli::output::extension(&a.out).as_deref() == Some("glb");
    let mut written = mesh.clone();
    if origin_for(a.origin, glb) == Origin::Floor {
        written.translate(floor_of(&model, &pose, std::slice::from_ref(&mesh))?);
    }
    unif_data::export::write_mesh(&written, &a.out)?;
    eprintln!("wrote {}", a.out.display());
    if let Some(png) = &a.png {
        let r = renderer(&m)?;
        let camera = picture_camera(std::slice::from_ref(&mesh), &a.picture)?;
        let img = r.render(&mesh, &camera, &picture_config(&a.picture))?;
        write_png(&img, png)?;
        eprintln!("wrote {}", png.display());
    }
    Ok(())
}

fn run_animate(a: AnimateArgs) -> Result<()> {
    let cfg = check_model_args(&a.model)?;
    check_source_args(&a.source, ("--poses", Some(&a.poses)))?;
    check_picture_args(&a.picture)?;
    ensure!(a.every >= 1, "--every {}: must be at least 1", a.every);
    if let Some(glb) = &a.glb {
        check_output_file(glb, "--glb", &["glb"])?;
    }
    if let Some(gif) = &a.gif {
        check_output_file(gif, "--gif", &["gif"])?;
    }
    prepare_output_folder(&a.out_dir, "--out-dir")?;
    let model = load_model(&a.model.model)?;
    let set = load_source(&a.poses, &model, &a.source)?.every(a.every);
    eprintln!("{}: {} frames", a.poses.display(), set.poses.len());
    let mut m = mesher(&model, cfg, a.model.field)?;
    let ext = match a.format {
        FrameFormat::Ply => "ply",
        FrameFormat::Obj => "obj",
    };
    let stems = set.file_stems();
    let mut meshes = Vec::with_capacity(set.poses.len());
    for (i, (pose, name)) in set.poses.iter().zip(&set.names).enumerate() {
        meshes.push(mesh_one(&mut m, pose, &format!("frame {i} ({name})"))?);
    }
    let floor = floor_of(&model, &set.poses[0], &meshes)?;
    let placed = |mesh: &Mesh, glb: bool| {
        let mut out = mesh.clone();
        if origin_for(a.origin, glb) == Origin::Floor {
            out.translate(floor);
        }
        out
    };
    for (mesh, stem) in meshes.iter().zip(&stems) {
        let path = a.out_dir.join(format!("{stem}.{ext}"));
        unif_data::export::write_mesh(&placed(mesh, false), &path)?;
    }
    eprintln!(
        "wrote {} frames to {} ({}.{ext} … {}.{ext})",
        meshes.len(),
        a.out_dir.display(),
        stems[0],
        stems[stems.len() - 1]
    );
    if let Some(glb) = &a.glb {
        let frames: Vec<Mesh> = meshes.iter().map(|m| placed(m, true)).collect();
        unif_mesh::gltf::write_glb(&frames, set.frame_seconds, glb)?;
        eprintln!("wrote {}", glb.display());
    }
    if let Some(gif) = &a.gif {
        let r = renderer(&m)?;
        // One camera for every frame: the box of all frames, so that no
        // frame is cut off and the avatar does not jump.
        let camera = picture_camera(&meshes, &a.picture)?;
        let cfg = picture_config(&a.picture);
        let frames = meshes
            .iter()
            .map(|mesh| r.render(mesh, &camera, &cfg))
            .collect::<Result<Vec<_>, _>>()?;
        let frame_ms = (set.frame_seconds * 1000.0).round().max(20.0) as u32;
        if frame_ms > MAX_GIF_FRAME_MS {
            eprintln!(
                "warning: {}: a GIF frame lasts at most {:.2} s, so the source's {} s frames play at that",
                gif.display(),
                MAX_GIF_FRAME_MS as f64 / 1000.0,
                set.frame_seconds
            );
        }
        let frame_ms = frame_ms.min(MAX_GIF_FRAME_MS);
        write_gif(&frames, frame_ms, gif)?;
        eprintln!("wrote {}", gif.display());
    }
    Ok(())
}

/// Mean and 95th percentile of |F| (mm) at the skinned vertices: how far
/// skinning puts the surface from the model's own in that pose.
fn skinning_error_mm(
    m: &mut Mesher<'_>,
    rig: &Rig,
    pose: &Pose,
    shift: Vec3,
) -> Result<(f64, f64)> {
    let skinned: Vec<Vec3> = rig.skin(pose)?.into_iter().map(|p| p - shift).collect();
    let values = m.values(pose, &skinned)?;
    let mut d: Vec<f64> = values.sdf.iter().map(|f| 1000.0 * f.abs() as f64).collect();
    d.sort_by(f64::total_cmp);
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    let p95 = d[((d.len() as f64 * 0.95) as usize).min(d.len() - 1)];
    Ok((mean, p95))
}

fn run_export_rig(a: RigArgs) -> Result<()> {
    let cfg = check_model_args(&a.model)?;
    check_source_args(&a.source, ("--motion", a.motion.as_deref()))?;
    ensure!(a.every >= 1, "--every {}: must be at least 1", a.every);
    ensure!(
        a.skin_sharpness.is_finite() && a.skin_sharpness > 0.0,
        "--skin-sharpness {}: must be a finite number > 0 (per metre)",
        a.skin_sharpness
    );
    check_output_file(&a.out, "--out", &["glb"])?;
    let model = load_model(&a.model.model)?;
    let motion = match &a.motion {
        Some(p) => {
            let set = load_source(p, &model, &a.source)?.every(a.every);
            eprintln!("{}: {} frames", p.display(), set.poses.len());
            Some((p, set))
        }
        None => None,
    };
    let mut m = mesher(&model, cfg, a.model.field)?;
    let rest = Pose::rest(model.skeleton.len());
    let mesh = mesh_one(&mut m, &rest, "rest pose")?;
    let values = m.values(&rest, &mesh.positions)?;
    let rig = Rig::new(
        mesh,
        model.skeleton.clone(),
        &model.parts,
        &values,
        a.skin_sharpness,
    )?;
    let shift = match origin_for(a.origin, true) {
        Origin::Floor => floor_of(&model, &rest, std::slice::from_ref(&rig.mesh))?,
        Origin::Model => Vec3::ZERO,
    };
    let rig = rig.shifted(shift)?;
    let influences = rig
        .weights
        .iter()
        .map(|w| w.iter().filter(|&&x| x > 0.0).count())
        .max()
        .unwrap_or(0);
    eprintln!(
        "skin: {} vertices on {} joints, up to {influences} influences per vertex (sharpness {} per m)",
        rig.mesh.vertex_count(),
        rig.skeleton.len(),
        a.skin_sharpness
    );
    let name = motion
        .as_ref()
        .and_then(|(p, _)| p.file_stem())
        .map(|s| s.to_string_lossy().trim_end_matches(".poses").to_string());
    let glb_motion = motion.as_ref().map(|(_, set)| RigMotion {
        name: name.as_deref().unwrap_or("motion"),
        poses: &set.poses,
        frame_seconds: set.frame_seconds,
    });
    unif_mesh::gltf::write_rig_glb(&rig, glb_motion, &a.out)?;
    let bytes = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "wrote {} ({:.2} MB{})",
        a.out.display(),
        bytes as f64 / 1e6,
        match &motion {
            Some((_, set)) => format!(", {} keyframes", set.poses.len()),
            None => String::new(),
        }
    );
    if let Some((_, set)) = &motion
        && a.check_frames > 0
    {
        let n = set.poses.len();
        let picks: Vec<usize> = if a.check_frames >= n {
            (0..n).collect()
        } else {
            (0..a.check_frames)
                .map(|i| i * (n - 1) / (a.check_frames - 1).max(1))
                .collect()
        };
        for i in picks {
            let (mean, p95) = skinning_error_mm(&mut m, &rig, &set.poses[i], shift)?;
            eprintln!(
                "skinning vs the model's surface at {}: |F| at the skinned vertices mean {mean:.1} mm, p95 {p95:.1} mm",
                set.names[i]
            );
        }
    }
    Ok(())
}

fn run_joints(a: JointsArgs) -> Result<()> {
    check_source_args(&a.source, ("--pose", a.pose.as_deref()))?;
    let frame = frame_of(&a.frame, a.pose.as_deref(), "--pose")?;
    if let Some(out) = &a.out {
        check_output_file(out, "--out", &["json"])?;
        let mut inputs = vec![("the model", a.model.as_path())];
        inputs.extend(a.pose.as_deref().map(|p| ("--pose", p)));
        unif_cli::output::check_not_an_input(out, "--out", &inputs)?;
    }
    let model = load_model(&a.model)?;
    let (pose, name) = match &a.pose {
        Some(p) => {
            let set = load_source(p, &model, &a.source)?.frame(&frame, p)?;
            (set.poses[0].clone(), set.names[0].clone())
        }
        None => (Pose::rest(model.skeleton.len()), "rest pose".to_string()),
    };
    let posed = model.skeleton.forward_kinematics(&pose)?;
    let joints: Vec<serde_json::Value> = (0..model.skeleton.len())
        .map(|j| {
            let g = posed.global_rotations[j];
            serde_json::json!({
                "index": j,
                "name": model.skeleton.names()[j],
                "parent": model.skeleton.parent(j),
                "position_m": posed.joints[j].to_array(),
                "rest_position_m": model.skeleton.rest_joints()[j].to_array(),
                "local_axis_angle_rad": pose.local_axis_angles[j].to_array(),
                // Rows of G_j (world from joint).
                "global_rotation": [g.row(0).to_array(), g.row(1).to_array(), g.row(2).to_array()],
            })
        })
        .collect();
    let doc = serde_json::json!({
        "frame": name,
        "frame_spec": a.pose.as_ref().map(|_| frame.to_string()),
        "root_translation_m": pose.root_translation.to_array(),
        "frame_convention": "world: metres, y up, +x the body's left (SMPL)",
        "joints": joints,
    });
    let text = serde_json::to_string_pretty(&doc)? + "\n";
    match &a.out {
        Some(out) => {
            std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
            eprintln!("wrote {}", out.display());
        }
        None => print!("{text}"),
    }
    Ok(())
}

fn run_check(a: CheckArgs) -> Result<()> {
    let cfg = check_model_args(&ModelArgs {
        model: a.model.clone(),
        resolution: a.resolution,
        field: a.field,
    })?;
    if let Some(json) = &a.json {
        check_output_file(json, "--json", &["json"])?;
    }
    check_picture_args(&a.picture)?;
    if let Some(dir) = &a.out_dir {
        prepare_output_folder(dir, "--out-dir")?;
    }
    let model = load_model(&a.model)?;
    let mut m = mesher(&model, cfg, a.field)?;
    let pictures = match &a.out_dir {
        Some(_) => match renderer(&m) {
            Ok(r) => Some(r),
            Err(e) => {
                eprintln!(
                    "no pictures: {}",
                    unif_core::report::error_report(e.as_ref())
                );
                None
            }
        },
        None => None,
    };
    let mut picture = a.picture;
    // Clay by default here: the shape is what is checked.
    picture.look = picture.look.or(Some(LookArg::Clay));
    let t = Instant::now();
    let report = unif_cli::check::check_model(&model, &mut m, |frame, c, mesh| -> Result<()> {
        println!("{}", c.summary());
        if let Some(dir) = &a.out_dir {
            let stem = frame.file_stem();
            unif_data::export::write_mesh(mesh, &dir.join(format!("{stem}.ply")))?;
            if let Some(r) = &pictures {
                let camera = picture_camera(std::slice::from_ref(mesh), &picture)?;
                let img = r.render(mesh, &camera, &picture_config(&picture))?;
                write_png(&img, &dir.join(format!("{stem}.png")))?;
            }
        }
        Ok(())
    })
    .with_context(|| format!("checking {}", a.model.display()))?;
    println!(
        "{}: {} frames in {:.1} s at {}³: one shell in every frame: {}; no cavities: {}; at most {} shells ({} pieces), {:.1} cm³ of cavities, part reach {:.1} cm, excess {:.1} cm",
        a.model.display(),
        report.frames.len(),
        t.elapsed().as_secs_f64(),
        report.resolution,
        yes_no(report.one_shell_everywhere),
        yes_no(report.no_cavities_anywhere),
        report.max_shells,
        report.max_outer_shells,
        report.max_cavity_volume_cm3,
        report.max_reach_cm,
        report.max_excess_cm
    );
    if let Some(json) = &a.json {
        let doc = serde_json::json!({
            "model": a.model.display().to_string(),
            "units": "cm, cm², cm³; positions (*_m) in metres, world frame (y up)",
            "report": report,
        });
        let text = serde_json::to_string_pretty(&doc)? + "\n";
        std::fs::write(json, text).with_context(|| format!("writing {}", json.display()))?;
        eprintln!("wrote {}", json.display());
    }
    Ok(())
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

/// Options given on the command line that the command would not use
/// (they have defaults, so only the parse knows they were typed): an
/// error, not ignored.
fn check_unused_options(matches: &clap::ArgMatches) -> Result<()> {
    use clap::parser::ValueSource;
    let Some((sub, m)) = matches.subcommand() else {
        return Ok(());
    };
    let given = |id: &str| m.value_source(id) == Some(ValueSource::CommandLine);
    let (needs, unused): (&str, &[(&str, &str)]) = match sub {
        "export-rig" if !given("motion") => (
            "--motion",
            &[("every", "--every"), ("check_frames", "--check-frames")],
        ),
        "check" if !given("out_dir") => (
            "--out-dir (the pictures go there)",
            &[
                ("size", "--size"),
                ("azimuth", "--azimuth"),
                ("elevation", "--elevation"),
                ("look", "--look"),
            ],
        ),
        _ => return Ok(()),
    };
    for (id, flag) in unused {
        ensure!(
            !given(id),
            "{flag} applies only with {needs}, and it is not given"
        );
    }
    Ok(())
}

// Unsafe: the private XDG_RUNTIME_DIR is set before any thread exists.
#[allow(unsafe_code)]
fn main() -> ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    // SAFETY: no other thread exists yet (clap has parsed, nothing else
    // has started), so no one reads the environment concurrently.
    unsafe { unif_gpu::runtime_dir::ensure_xdg_runtime_dir() };
    if let Err(e) = check_unused_options(&matches) {
        eprintln!("error: {}", unif_core::report::error_report(e.as_ref()));
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Mesh(a) => run_mesh(a),
        Command::Animate(a) => run_animate(a),
        Command::ExportRig(a) => run_export_rig(a),
        Command::Joints(a) => run_joints(a),
        Command::Check(a) => run_check(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", unif_core::report::error_report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
