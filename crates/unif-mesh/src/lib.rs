//! `unif-mesh`: the meshing layer of UNIF — from a model's union SDF to a
//! triangle mesh, on the CPU; the WGSL field (unif-gpu) plugs in through
//! [`ModelField`].
//!
//! - [`field`]: the [`UnionField`] trait, [`FieldValues`], the masked soft
//!   union, closed-form [`AnalyticField`], [`FieldChoice`] (the one
//!   Auto/Gpu/Cpu policy) and [`FieldPath`] (what a choice resolved to).
//! - [`cpu_field`]: the batched parallel CPU field ([`CpuModel`] packs a
//!   model once; [`CpuField`] is it in one pose) and the per-point
//!   [`ReferenceField`] it is tested against.
//! - [`extract`]: MISE-like refinement with part pruning ([`MeshConfig`],
//!   the resumable [`Extraction`]); [`marching`]: marching cubes.
//! - [`mesher`]: [`Mesher`], one model meshed in many poses.
//! - [`mesh`]: the workspace's triangle mesh ([`Mesh`]: positions,
//!   triangles, optional normals, colours and part labels); [`sample`]:
//!   seeded area-weighted samples on it; [`palette`]: part colours.
//! - [`gltf`]: GLB flip-books and the skinned rig ([`rig`]).
//! - [`point_index`]: [`PointIndex`], nearest points of a point set
//!   (kd-tree), for scan hints in training and for the metrics.
//! - [`topology`]: shell checks — connected shells after welding, closed
//!   internal cavities, how far each part reaches from its posed bone.
//!
//! Units: metres, world frame (y up) unless a name says otherwise. No GPU,
//! no IO beyond writing GLB files; unif-data reads and writes PLY/OBJ.

pub mod cpu_field;
pub mod error;
pub mod extract;
pub mod field;
pub mod gltf;
pub mod marching;
pub mod mesh;
pub mod mesher;
pub mod palette;
pub mod point_index;
pub mod rig;
pub mod sample;
pub mod topology;

pub use cpu_field::{CpuField, CpuModel, ReferenceField};
pub use error::MeshError;
pub use extract::{Aabb, ExtractStats, Extraction, MeshConfig, extract_mesh};
pub use field::{
    AnalyticField, FieldChoice, FieldPath, FieldValues, SKIPPED, UnionField, all_parts,
};
pub use mesh::Mesh;
pub use mesher::{CpuModelField, Mesher, ModelField};
pub use point_index::PointIndex;
pub use rig::Rig;
