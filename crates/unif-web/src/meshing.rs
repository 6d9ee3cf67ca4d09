//! Meshing that never blocks a browser's only thread.
//!
//! Each job is one [`Extraction`] (unif-mesh's multiresolution extraction,
//! resumable level by level). The page resolves `FieldChoice::Auto` as the
//! other front ends do, into a [`FieldPath`], with WebGPU in the role of the
//! hardware adapter:
//! `Gpu` evaluates a level with the WGSL pipeline and waits for the readback
//! asynchronously; `Cpu` evaluates it with unif-mesh's CPU field (weights
//! packed once per model) in slices of a few milliseconds per frame, at a
//! lower resolution.
//! Requests made while a job runs are coalesced: the newest pose is meshed
//! next.

use std::cell::RefCell;
use std::future::Future;
use std::rc::Rc;

use glam::Vec3;
use unif_core::{PartFrame, Pose, UnifModel};
use unif_gpu::{GpuContext, GpuError, SdfPipeline};
use unif_mesh::{
    Aabb, CpuModel, Extraction, FieldPath, FieldValues, Mesh, MeshConfig, MeshError, UnionField,
};
use web_time::{Duration, Instant};

/// Finest cells along the body box's longest axis on a resolved field
/// (`Gpu`: WebGPU compute, `Cpu`: one browser thread).
pub fn resolution(path: FieldPath) -> u32 {
    match path {
        FieldPath::Gpu => 128,
        FieldPath::Cpu => 64,
    }
}

/// The extraction settings of a resolved field.
pub fn mesh_config(path: FieldPath) -> MeshConfig {
    unif_viewer::mesher::mesh_config(resolution(path))
}

/// The resolved field in words.
pub fn describe(path: FieldPath) -> &'static str {
    match path {
        FieldPath::Gpu => "WebGPU compute (union_sdf.wgsl)",
        FieldPath::Cpu => "CPU field (unif-mesh, one thread)",
    }
}

/// A finished mesh with the pose it was meshed in.
#[derive(Debug, Clone)]
pub struct MeshedPose {
    /// The mesh, world frame, metres.
    pub mesh: Mesh,
    /// The pose it was meshed in.
    pub pose: Pose,
    /// World-from-part frames of `pose` (to carry the mesh rigidly).
    pub frames: Vec<PartFrame>,
    /// Wall time from the job's start to its mesh, seconds.
    pub seconds: f32,
    /// Points the field evaluated.
    pub points_evaluated: u64,
}

/// A GPU evaluation in flight: the pipeline comes back with the values.
type Inbox = Rc<RefCell<Option<(SdfPipeline, Result<FieldValues, GpuError>)>>>;

struct Job {
    pose: Pose,
    extraction: Extraction,
    started: Instant,
    /// Values gathered so far for the current request (CPU slices).
    partial: FieldValues,
    /// The GPU evaluation of the current request, once sent.
    inflight: Option<Inbox>,
}

/// Runs a future to completion: `spawn_local` in a browser, at once
/// natively (wgpu's native futures are ready after a device poll).
pub fn spawn(future: impl Future<Output = ()> + 'static) {
    #[cfg(target_arch = "wasm32")]
    wasm_bindgen_futures::spawn_local(future);
    #[cfg(not(target_arch = "wasm32"))]
    unif_gpu::context::block_on(future);
}

/// Meshes poses of one model, a job at a time, driven by [`WebMesher::step`].
pub struct WebMesher {
    model: Rc<UnifModel>,
    path: FieldPath,
    cfg: MeshConfig,
    /// The WGSL pipeline while it is not in flight (WebGPU path only).
    pipeline: Option<SdfPipeline>,
    /// The CPU field's packed weights (CPU path only).
    packed: Option<CpuModel>,
    job: Option<Job>,
    queued: Option<Pose>,
    /// The pose of the newest request taken (queued, meshing or meshed at
    /// the current resolution): asking for it again is a no-op, since the
    /// page asks every frame while a motion plays and a 30 fps motion on a
    /// 60 Hz display repeats each pose.
    latest: Option<Pose>,
    /// CPU time spent per [`WebMesher::step`] on the CPU path.
    pub slice_budget: Duration,
    /// Points per CPU field call within a slice.
    pub slice_points: usize,
}

impl WebMesher {
    /// The CPU path.
    pub fn cpu(model: Rc<UnifModel>) -> Self {
        Self::with_path(model, FieldPath::Cpu, None)
    }

    /// The WebGPU path on `ctx` (the device egui draws with).
    pub fn gpu(model: Rc<UnifModel>, ctx: &GpuContext) -> Result<Self, GpuError> {
        let pipeline = SdfPipeline::new(ctx, &model)?;
        Ok(Self::with_path(model, FieldPath::Gpu, Some(pipeline)))
    }

    fn with_path(model: Rc<UnifModel>, path: FieldPath, pipeline: Option<SdfPipeline>) -> Self {
        let packed = pipeline.is_none().then(|| CpuModel::new(&model));
        Self {
            model,
            path,
            cfg: mesh_config(path),
            pipeline,
            packed,
            job: None,
            queued: None,
            latest: None,
            slice_budget: Duration::from_millis(25),
            slice_points: 1024,
        }
    }

    /// The resolved field: `Gpu` or `Cpu`.
    pub fn path(&self) -> FieldPath {
        self.path
    }

    /// Finest cells along the body box's longest axis.
    pub fn resolution(&self) -> u32 {
        self.cfg.resolution
    }

    /// Meshes later jobs at `resolution` (a power of two, 8 to 512).
    pub fn set_resolution(&mut self, resolution: u32) {
        self.cfg = unif_viewer::mesher::mesh_config(resolution);
        self.latest = None;
    }

    /// Asks for a mesh of `pose`; replaces any pose not yet started. The
    /// pose of the newest request (queued, meshing or meshed) is not meshed
    /// again.
    pub fn request(&mut self, pose: Pose) {
        if self.latest.as_ref() == Some(&pose) {
            return;
        }
        self.latest = Some(pose.clone());
        self.queued = Some(pose);
    }

    /// A job runs or waits.
    pub fn is_busy(&self) -> bool {
        self.job.is_some() || self.queued.is_some()
    }

    /// The next [`WebMesher::step`] has work that no readback will wake the
    /// app for: CPU slices, or a queued pose waiting for the GPU to be free
    /// (after a job finished, nothing else would ask for the frame that
    /// starts it).
    pub fn wants_frames(&self) -> bool {
        match self.path {
            FieldPath::Gpu => self.job.is_none() && self.queued.is_some(),
            FieldPath::Cpu => self.is_busy(),
        }
    }

    /// (levels done, levels) of the running job.
    pub fn progress(&self) -> Option<(u32, u32)> {
        self.job.as_ref().map(|j| j.extraction.progress())
    }

    /// Moves the work on (call once per frame): starts the queued pose,
    /// spends one CPU slice or collects a GPU readback. `wake` is called
    /// when an asynchronous readback lands (to ask for a repaint). Returns
    /// a mesh when a job finishes, or the error that ended it.
    pub fn step(&mut self, wake: impl Fn() + 'static) -> Option<Result<MeshedPose, String>> {
        let out = self.advance(wake)?;
        // A pose that failed may be asked for again (unless a newer one is
        // already queued, which `latest` then names).
        if out.is_err() && self.queued.is_none() {
            self.latest = None;
        }
        Some(out)
    }

    /// [`WebMesher::step`] before its bookkeeping of failed poses.
    fn advance(&mut self, wake: impl Fn() + 'static) -> Option<Result<MeshedPose, String>> {
        if self.job.is_none() {
            let pose = self.queued.take()?;
            if let Err(e) = self.start(pose) {
                return Some(Err(e));
            }
        }
        let result = match self.path {
            FieldPath::Gpu => self.gpu_step(wake),
            FieldPath::Cpu => self.cpu_slice(),
        };
        match result {
            Ok(false) => None,
            Ok(true) => Some(self.finish()),
            Err(e) => {
                self.job = None;
                Some(Err(e.to_string()))
            }
        }
    }

    fn start(&mut self, pose: Pose) -> Result<(), String> {
        let posed = self.model.pose(&pose).map_err(|e| e.to_string())?;
        let bounds = Aabb::body(&posed.joints);
        let extraction = Extraction::new(self.model.part_count(), bounds, &self.cfg)
            .map_err(|e| e.to_string())?;
        self.job = Some(Job {
            pose,
            extraction,
            started: Instant::now(),
            partial: FieldValues::default(),
            inflight: None,
        });
        Ok(())
    }

    fn finish(&mut self) -> Result<MeshedPose, String> {
        let job = self.job.take().expect("a finished job");
        let seconds = job.started.elapsed().as_secs_f32();
        let (mesh, stats) = job.extraction.finish().map_err(|e| e.to_string())?;
        let frames =
            unif_viewer::preview::frames_for(&self.model, &job.pose).ok_or("pose lost its fit")?;
        Ok(MeshedPose {
            mesh,
            pose: job.pose,
            frames,
            seconds,
            points_evaluated: stats.points_evaluated,
        })
    }

    /// Evaluates CPU slices for up to `slice_budget`; true when the job's
    /// extraction is complete.
    fn cpu_slice(&mut self) -> Result<bool, StepError> {
        let t0 = Instant::now();
        let job = self.job.as_mut().expect("a running job");
        let posed = self.model.pose(&job.pose)?;
        let packed = self
            .packed
            .as_ref()
            .ok_or_else(|| MeshError::Model("the CPU field is not packed".into()))?;
        let mut field = packed.field(&posed);
        loop {
            let Some((points, masks)) = job.extraction.request() else {
                return Ok(true);
            };
            let from = job.partial.sdf.len();
            let to = (from + self.slice_points).min(points.len());
            let values = field.evaluate(&points[from..to], &masks[from..to])?;
            append(&mut job.partial, values);
            if to == points.len() {
                job.extraction.supply(std::mem::take(&mut job.partial))?;
            }
            if t0.elapsed() >= self.slice_budget {
                return Ok(job.extraction.request().is_none());
            }
        }
    }

    /// Sends the current request to the GPU, or takes back its values.
    fn gpu_step(&mut self, wake: impl Fn() + 'static) -> Result<bool, StepError> {
        let job = self.job.as_mut().expect("a running job");
        if let Some(inbox) = &job.inflight {
            let Some((pipeline, values)) = inbox.borrow_mut().take() else {
                return Ok(false);
            };
            self.pipeline = Some(pipeline);
            job.inflight = None;
            job.extraction.supply(values?)?;
        }
        let Some((points, masks)) = job.extraction.request() else {
            return Ok(true);
        };
        let (points, masks): (Vec<Vec3>, Vec<u32>) = (points.to_vec(), masks.to_vec());
        let mut pipeline = self
            .pipeline
            .take()
            .ok_or_else(|| MeshError::Model("the GPU pipeline is lost".into()))?;
        pipeline.set_pose(&self.model.pose(&job.pose)?)?;
        let inbox: Inbox = Rc::new(RefCell::new(None));
        job.inflight = Some(inbox.clone());
        spawn(async move {
            let values = pipeline.evaluate_async(&points, &masks).await;
            *inbox.borrow_mut() = Some((pipeline, values));
            wake();
        });
        Ok(false)
    }
}

/// Why a meshing step failed, shown to the visitor as text. The WGSL
/// pipeline's error stays a [`GpuError`] here instead of going through
/// `MeshError::from`, which boxes it as a `dyn Error`: that vtable brings
/// `GpuError`'s `Debug` and its sources' (wgpu's device and naga's
/// validation error trees) into the page, about 70 KB of formatting code
/// and names that the page never prints.
enum StepError {
    /// The extraction, the pose or the CPU field.
    Mesh(MeshError),
    /// The WGSL pipeline.
    Gpu(GpuError),
}

impl From<MeshError> for StepError {
    fn from(e: MeshError) -> Self {
        Self::Mesh(e)
    }
}

impl From<GpuError> for StepError {
    fn from(e: GpuError) -> Self {
        Self::Gpu(e)
    }
}

impl From<unif_core::model::ModelError> for StepError {
    fn from(e: unif_core::model::ModelError) -> Self {
        Self::Mesh(e.into())
    }
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mesh(e) => e.fmt(f),
            Self::Gpu(e) => e.fmt(f),
        }
    }
}

fn append(to: &mut FieldValues, more: FieldValues) {
    to.sdf.extend(more.sdf);
    to.label.extend(more.label);
    to.parts.extend(more.parts);
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_mesh::extract_mesh;

    fn demo() -> Rc<UnifModel> {
        Rc::new(crate::demo_model().expect("the shipped demo model decodes"))
    }

    fn bent(model: &UnifModel) -> Pose {
        let mut pose = Pose::rest(model.skeleton.len());
        let elbow = model.skeleton.joint_index("left_elbow").unwrap();
        pose.local_axis_angles[elbow] = Vec3::new(0.0, 1.1, 0.0);
        pose
    }

    fn run(mesher: &mut WebMesher) -> MeshedPose {
        for _ in 0..100_000 {
            if let Some(r) = mesher.step(|| {}) {
                return r.expect("meshing succeeds");
            }
        }
        panic!("the job did not finish");
    }

    /// Slicing the CPU evaluation over many tiny steps gives exactly the
    /// mesh of one synchronous extraction.
    #[test]
    fn sliced_cpu_meshing_equals_one_extraction() {
        let model = demo();
        let pose = bent(&model);
        let mut mesher = WebMesher::cpu(model.clone());
        mesher.slice_points = 700;
        mesher.slice_budget = Duration::ZERO;
        mesher.request(pose.clone());
        let sliced = run(&mut mesher);
        assert!(!mesher.is_busy());

        let posed = model.pose(&pose).unwrap();
        let packed = CpuModel::new(&model);
        let mut field = packed.field(&posed);
        let cfg = mesh_config(FieldPath::Cpu);
        let (whole, _) = extract_mesh(&mut field, Aabb::body(&posed.joints), &cfg).unwrap();
        assert!(
            whole.triangles.len() > 1000,
            "{} triangles",
            whole.triangles.len()
        );
        assert_eq!(sliced.mesh.triangles, whole.triangles);
        assert_eq!(sliced.mesh.positions, whole.positions);
        assert_eq!(sliced.pose, pose);
    }

    /// Requests made while busy are coalesced to the newest.
    #[test]
    fn the_newest_queued_pose_is_meshed_next() {
        let model = demo();
        let mut mesher = WebMesher::cpu(model.clone());
        mesher.request(Pose::rest(model.skeleton.len()));
        let first = run(&mut mesher);
        assert_eq!(first.pose, Pose::rest(model.skeleton.len()));
        let mut a = Pose::rest(model.skeleton.len());
        a.local_axis_angles[1] = Vec3::new(0.3, 0.0, 0.0);
        let b = bent(&model);
        assert!(!mesher.wants_frames(), "idle");
        mesher.request(a);
        assert!(mesher.wants_frames(), "CPU work needs frames");
        mesher.request(b.clone());
        let next = run(&mut mesher);
        assert_eq!(next.pose, b);
        assert!(mesher.step(|| {}).is_none(), "nothing else was queued");
        assert!(!mesher.wants_frames());
        // The page asks for the shown pose every frame while a motion
        // plays: the pose just meshed, or being meshed, is not meshed again.
        mesher.request(b.clone());
        assert!(!mesher.is_busy(), "the pose just meshed was queued again");
        let c = Pose::rest(model.skeleton.len());
        mesher.request(c.clone());
        // One step starts the job (and may finish it); the pose asked for
        // again while it runs is not queued behind it.
        let first = mesher.step(|| {});
        mesher.request(c.clone());
        let meshed = match first {
            Some(r) => r.expect("meshing succeeds"),
            None => run(&mut mesher),
        };
        assert_eq!(meshed.pose, c);
        assert!(!mesher.is_busy(), "the pose being meshed was queued again");
        // At another resolution the same pose is meshed again.
        mesher.set_resolution(16);
        mesher.request(c);
        assert!(mesher.is_busy());
    }

    /// The GPU path (lavapipe here) goes through the same job flow and
    /// agrees with the CPU path at the same resolution.
    #[test]
    fn gpu_path_matches_cpu_path() {
        let ctx = match GpuContext::new() {
            Ok(c) => c,
            Err(e) => {
                unif_core::fixtures::unavailable(
                    "gpu_path_matches_cpu_path",
                    &format!("no wgpu adapter ({e})"),
                );
                return;
            }
        };
        let model = demo();
        let pose = bent(&model);
        let mut gpu = WebMesher::gpu(model.clone(), &ctx).unwrap();
        // The CPU path's resolution keeps this quick on lavapipe.
        gpu.set_resolution(resolution(FieldPath::Cpu));
        assert!(!gpu.wants_frames(), "idle");
        gpu.request(pose.clone());
        assert!(gpu.wants_frames(), "a queued pose needs a frame to start");
        let g = run(&mut gpu);
        assert!(!gpu.wants_frames(), "idle again");
        let mut cpu = WebMesher::cpu(model);
        cpu.request(pose);
        let c = run(&mut cpu);
        let (ga, ca) = (g.mesh.area(), c.mesh.area());
        assert!(ca > 0.5, "area {ca} m²");
        assert!((ga - ca).abs() / ca < 0.01, "GPU area {ga} vs CPU {ca} m²");
    }
}
