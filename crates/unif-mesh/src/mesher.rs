//! One model, one field, any number of poses → meshes (metres, world
//! frame). [`Mesher`] is what the CLI, the viewer's worker and eval mesh
//! with; the field behind it is a [`ModelField`]: the CPU field here
//! ([`CpuModelField`], weights packed once), or unif-gpu's WGSL pipeline,
//! chosen by [`crate::FieldChoice`] in `unif_gpu::open_field`.

use glam::Vec3;
use unif_core::{Pose, PosedModel, UnifModel};

use crate::cpu_field::CpuModel;
use crate::extract::{Aabb, ExtractStats, MeshConfig, extract_mesh};
use crate::field::{FieldValues, UnionField, all_parts};
use crate::{Mesh, MeshError};

/// A model's union SDF that can be posed: made once per model (weights
/// uploaded or packed), then posed for each pose.
pub trait ModelField {
    /// What evaluates, in words (device and threads).
    fn describe(&self) -> String;
    /// Whether this is the WGSL field on a GPU adapter.
    fn is_gpu(&self) -> bool;
    /// The field in one pose (`posed` from the model this field was made
    /// for).
    fn posed<'a>(
        &'a mut self,
        posed: &'a PosedModel<'_>,
    ) -> Result<Box<dyn UnionField + 'a>, MeshError>;
}

/// The CPU field ([`crate::cpu_field::CpuField`]) of one model.
pub struct CpuModelField {
    packed: CpuModel,
}

impl CpuModelField {
    /// Packs `model`'s part networks.
    pub fn new(model: &UnifModel) -> Self {
        Self {
            packed: CpuModel::new(model),
        }
    }
}

impl ModelField for CpuModelField {
    fn describe(&self) -> String {
        format!("CPU field ({} threads)", rayon::current_num_threads())
    }
    fn is_gpu(&self) -> bool {
        false
    }
    fn posed<'a>(
        &'a mut self,
        posed: &'a PosedModel<'_>,
    ) -> Result<Box<dyn UnionField + 'a>, MeshError> {
        Ok(Box::new(self.packed.field(posed)))
    }
}

/// Meshes one model in any number of poses with one field.
pub struct Mesher<'m> {
    model: &'m UnifModel,
    field: Box<dyn ModelField + 'm>,
    /// The extraction settings of the next meshes.
    pub config: MeshConfig,
}

impl<'m> Mesher<'m> {
    /// A mesher on `field` (made for `model`); the config is checked here.
    pub fn new(
        model: &'m UnifModel,
        field: Box<dyn ModelField + 'm>,
        config: MeshConfig,
    ) -> Result<Self, MeshError> {
        config.refinements()?;
        Ok(Self {
            model,
            field,
            config,
        })
    }

    /// A mesher on the CPU field.
    pub fn cpu(model: &'m UnifModel, config: MeshConfig) -> Result<Self, MeshError> {
        Self::new(model, Box::new(CpuModelField::new(model)), config)
    }

    /// The model this mesher meshes.
    pub fn model(&self) -> &'m UnifModel {
        self.model
    }

    /// What evaluates the field, in words.
    pub fn describe(&self) -> String {
        self.field.describe()
    }

    /// Whether the field is the WGSL one on a GPU adapter.
    pub fn is_gpu(&self) -> bool {
        self.field.is_gpu()
    }

    /// The mesh of one pose in the posed joints' body box ([`Aabb::body`]).
    pub fn mesh(&mut self, pose: &Pose) -> Result<(Mesh, ExtractStats), MeshError> {
        self.mesh_in(pose, None)
    }

    /// The mesh of one pose in `bounds` (default: the body box).
    pub fn mesh_in(
        &mut self,
        pose: &Pose,
        bounds: Option<Aabb>,
    ) -> Result<(Mesh, ExtractStats), MeshError> {
        let posed = self.model.pose(pose)?;
        let bounds = bounds.unwrap_or_else(|| Aabb::body(&posed.joints));
        self.mesh_posed(&posed, bounds)
    }

    /// The mesh of an already posed model (of this mesher's model) in
    /// `bounds`.
    pub fn mesh_posed(
        &mut self,
        posed: &PosedModel<'_>,
        bounds: Aabb,
    ) -> Result<(Mesh, ExtractStats), MeshError> {
        let mut field = self.field.posed(posed)?;
        extract_mesh(field.as_mut(), bounds, &self.config)
    }

    /// The field at world points in `pose`, every part evaluated (F, labels
    /// and the part values f_n, metres).
    pub fn values(&mut self, pose: &Pose, points: &[Vec3]) -> Result<FieldValues, MeshError> {
        let posed = self.model.pose(pose)?;
        let masks = vec![all_parts(self.model.part_count()); points.len()];
        self.field.posed(&posed)?.evaluate(points, &masks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unif_core::init::{InitConfig, init_model};
    use unif_core::{PartTable, Skeleton};

    #[test]
    fn the_cpu_mesher_meshes_the_initial_spheres() {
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
        let mut m = Mesher::cpu(&model, MeshConfig::with_resolution(32)).unwrap();
        assert!(!m.is_gpu() && m.describe().contains("CPU"));
        let (mesh, stats) = m.mesh(&Pose::rest(24)).unwrap();
        assert!(mesh.triangles.len() > 100 && stats.points_evaluated > 0);
        assert_eq!(
            mesh.labels.as_ref().map(Vec::len),
            Some(mesh.positions.len())
        );
        let v = m.values(&Pose::rest(24), &mesh.positions[..10]).unwrap();
        assert_eq!(v.sdf.len(), 10);
        assert!(v.sdf.iter().all(|f| f.abs() < 0.02), "{:?}", v.sdf);
        let bad = MeshConfig {
            resolution: 3,
            ..MeshConfig::default()
        };
        assert!(Mesher::cpu(&model, bad).is_err());
    }
}
