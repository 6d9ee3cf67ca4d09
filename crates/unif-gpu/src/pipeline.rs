//! Library entry points for the CLI: mesh a model in one pose or a sequence.

use unif_core::{Pose, UnifModel};

use crate::evaluator::{GpuField, SdfPipeline};
use crate::extract::{Aabb, ExtractStats, MeshConfig, extract_mesh};
use crate::{GpuError, Mesh};

/// Meshes `model` in `pose` on the GPU. `bounds` defaults to the posed
/// joints' box enlarged to hold the body ([`Aabb::body`]). `pipeline` must
/// have been made from this model.
pub fn mesh_pose(
    pipeline: &mut SdfPipeline,
    model: &UnifModel,
    pose: &Pose,
    bounds: Option<Aabb>,
    cfg: &MeshConfig,
) -> Result<(Mesh, ExtractStats), GpuError> {
    let posed = model.pose(pose)?;
    let bounds = bounds.unwrap_or_else(|| Aabb::body(&posed.joints));
    let mut field = GpuField::new(pipeline, &posed)?;
    extract_mesh(&mut field, bounds, cfg)
}

/// [`mesh_pose`] for every pose; a failure names the frame.
pub fn mesh_poses(
    pipeline: &mut SdfPipeline,
    model: &UnifModel,
    poses: &[Pose],
    bounds: Option<Aabb>,
    cfg: &MeshConfig,
) -> Result<Vec<(Mesh, ExtractStats)>, GpuError> {
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            mesh_pose(pipeline, model, p, bounds, cfg).map_err(|e| match e {
                GpuError::Pose(p) => GpuError::Config(format!("frame {i}: {p}")),
                other => other,
            })
        })
        .collect()
}
