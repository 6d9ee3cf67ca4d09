//! `unif-gpu`: the UNIF union SDF evaluated by WGSL compute shaders through
//! wgpu (a real GPU or Mesa's lavapipe), multiresolution extraction with
//! part pruning and marching cubes, mesh export (PLY, OBJ, GLB) and headless
//! pictures (PNG, GIF).
//!
//! - [`context`]: one wgpu device and queue, created headlessly.
//! - [`layout`]: host mirrors of the WGSL structs.
//! - [`evaluator`]: the compute pipeline ([`SdfPipeline`]) and the
//!   [`UnionField`] trait it shares with CPU fields (the unif-core reference,
//!   analytic shapes); [`cpu_field`]: the batched parallel CPU field.
//! - [`extract`]: MISE-like refinement and part pruning ([`MeshConfig`]).
//! - [`marching`]: marching cubes with a table generated from a face rule.
//! - [`mesh`], [`palette`], [`export`], [`gltf`]: meshes with part labels,
//!   colours and writers.
//! - [`rig`]: a rest-pose mesh skinned to the skeleton with weights from
//!   the model's soft union (written by [`gltf::rig_glb_bytes`]).
//! - [`render`]: headless shaded pictures and GIFs.
//!
//! Units: metres, world frame (y up) unless a name says otherwise.

pub mod context;
pub mod cpu_field;
pub mod error;
pub mod evaluator;
pub mod export;
pub mod extract;
pub mod gltf;
pub mod layout;
pub mod marching;
pub mod mesh;
pub mod palette;
pub mod pipeline;
pub mod render;
pub mod rig;

pub use context::GpuContext;
pub use error::GpuError;
pub use evaluator::{
    AnalyticField, CpuField, FieldValues, GpuField, ReferenceField, SdfPipeline, UnionField,
};
pub use extract::{Aabb, ExtractStats, MeshConfig, extract_mesh};
pub use mesh::Mesh;
pub use pipeline::{mesh_pose, mesh_poses};
pub use render::{Camera, RenderConfig, Renderer};
pub use rig::Rig;

/// The WGSL sources in `shaders/`, by file name.
pub const SHADERS: &[(&str, &str)] = &[
    (
        "union_sdf.wgsl",
        include_str!("../../../shaders/union_sdf.wgsl"),
    ),
    ("render.wgsl", include_str!("../../../shaders/render.wgsl")),
];
