//! One model, one field, many poses → meshes (metres, world frame).

use glam::Vec3;
use unif_core::{Pose, UnifModel};
use unif_gpu::evaluator::all_parts;
use unif_gpu::extract::{Aabb, ExtractStats, MeshConfig, extract_mesh};
use unif_gpu::{
    CpuField, FieldValues, GpuContext, GpuError, GpuField, Mesh, SdfPipeline, UnionField, mesh_pose,
};

/// Which evaluator meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FieldKind {
    /// The GPU pipeline on a hardware adapter, else the CPU field (a CPU
    /// Vulkan driver such as lavapipe is slower than the CPU field).
    Auto,
    /// The WGSL pipeline on whatever adapter wgpu opens (lavapipe too).
    Gpu,
    /// The batched parallel CPU field (`unif_gpu::CpuField`).
    Cpu,
}

/// Meshes one model in any number of poses.
pub struct Mesher<'m> {
    model: &'m UnifModel,
    gpu: Option<(GpuContext, SdfPipeline)>,
    pub config: MeshConfig,
}

impl<'m> Mesher<'m> {
    pub fn new(
        model: &'m UnifModel,
        kind: FieldKind,
        config: MeshConfig,
    ) -> Result<Self, GpuError> {
        config.refinements()?;
        let gpu = match kind {
            FieldKind::Cpu => None,
            FieldKind::Gpu => {
                let ctx = GpuContext::new()?;
                let pipeline = SdfPipeline::new(&ctx, model)?;
                Some((ctx, pipeline))
            }
            FieldKind::Auto => match GpuContext::new() {
                Ok(ctx) if ctx.info.device_type != wgpu::DeviceType::Cpu => {
                    let pipeline = SdfPipeline::new(&ctx, model)?;
                    Some((ctx, pipeline))
                }
                _ => None,
            },
        };
        Ok(Self { model, gpu, config })
    }

    /// What evaluates the field, in words.
    pub fn describe(&self) -> String {
        match &self.gpu {
            Some((ctx, _)) => format!("GPU field on {}", ctx.describe()),
            None => format!(
                "CPU field ({} threads)",
                std::thread::available_parallelism().map_or(1, |n| n.get())
            ),
        }
    }

    /// The GPU context when the GPU field is in use (for pictures).
    pub fn gpu_context(&self) -> Option<&GpuContext> {
        self.gpu.as_ref().map(|g| &g.0)
    }

    /// The mesh of one pose in the posed joints' body box ([`Aabb::body`]).
    pub fn mesh(&mut self, pose: &Pose) -> Result<(Mesh, ExtractStats), GpuError> {
        match &mut self.gpu {
            Some((_, pipeline)) => mesh_pose(pipeline, self.model, pose, None, &self.config),
            None => {
                let posed = self.model.pose(pose)?;
                let bounds = Aabb::body(&posed.joints);
                extract_mesh(&mut CpuField { posed: &posed }, bounds, &self.config)
            }
        }
    }

    /// The field at world points in `pose`, every part evaluated (F, labels
    /// and the part values f_n, metres).
    pub fn values(&mut self, pose: &Pose, points: &[Vec3]) -> Result<FieldValues, GpuError> {
        let posed = self.model.pose(pose)?;
        let masks = vec![all_parts(self.model.part_count()); points.len()];
        match &mut self.gpu {
            Some((_, pipeline)) => GpuField::new(pipeline, &posed)?.evaluate(points, &masks),
            None => CpuField { posed: &posed }.evaluate(points, &masks),
        }
    }
}
