//! `unif-gpu`: the UNIF union SDF evaluated by WGSL compute shaders through
//! wgpu (a real GPU or Mesa's lavapipe), and headless pictures (PNG, GIF).
//! Meshing itself (extraction, marching cubes, the CPU field, the mesh type
//! and its files) is `unif-mesh`'s; this crate plugs the WGSL field into it.
//!
//! - [`context`]: one wgpu device and queue, created headlessly.
//! - [`layout`]: host mirrors of the WGSL structs.
//! - [`wgsl_field`]: the compute pipeline ([`SdfPipeline`]), a
//!   `unif_mesh::UnionField` ([`GpuField`]) and `unif_mesh::ModelField`
//!   ([`GpuModelField`]) over it, and [`open_field`], the one place where
//!   `unif_mesh::FieldChoice` becomes a field.
//! - [`render`]: headless shaded pictures and GIFs.
//! - [`runtime_dir`]: a private `XDG_RUNTIME_DIR` for binaries started
//!   without one (Mesa's device-select layer makes libwayland print a false
//!   error otherwise).
//!
//! Units: metres, world frame (y up) unless a name says otherwise.

pub mod context;
pub mod error;
pub mod layout;
pub mod render;
/// Re-exported from unif-host, where the training binaries reach it too.
pub use unif_host::runtime_dir;
pub mod wgsl_field;

pub use context::GpuContext;
pub use error::GpuError;
pub use render::{Camera, Look, RenderConfig, Renderer};
pub use wgsl_field::{EvalTimings, GpuField, GpuModelField, SdfPipeline, WeightSource, open_field};

/// The WGSL sources in `shaders/`, by file name.
pub const SHADERS: &[(&str, &str)] = &[
    (
        "union_sdf.wgsl",
        include_str!("../../../shaders/union_sdf.wgsl"),
    ),
    ("render.wgsl", include_str!("../../../shaders/render.wgsl")),
];
