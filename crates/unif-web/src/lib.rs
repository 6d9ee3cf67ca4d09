//! `unif-web`: the UNIF demo avatar in a browser.
//!
//! Compiled to `wasm32-unknown-unknown` (see `docs/web.md`), the page loads
//! the demo avatar shipped in `assets/demo.unif` (embedded in the .wasm),
//! poses it with sliders and plays built-in motions. Meshing runs on
//! WebGPU compute (`shaders/union_sdf.wgsl`) when the browser has WebGPU;
//! otherwise on unif-mesh's CPU field at a lower resolution, with
//! egui drawing through WebGL2. The page says which path runs in its
//! header, and the same for tests in a hidden machine-readable status
//! element (`#status`, JSON).
//!
//! - [`meshing`]: non-blocking meshing jobs on either path.
//! - [`app`]: the egui app (sliders, motion, 3-D view).
//! - [`status`]: what the page reports about itself.
//! - `serve` (native only): the static file server for the built page.
//!
//! Units: metres and radians inside, world frame (y up); sliders show
//! degrees.

pub mod app;
pub mod meshing;
#[cfg(not(target_arch = "wasm32"))]
pub mod serve;
pub mod status;
#[cfg(target_arch = "wasm32")]
mod web;

pub use app::WebApp;
pub use meshing::WebMesher;
pub use status::Status;

/// The demo avatar shipped in `assets/` (trained by `configs/demo.toml`).
pub const DEMO_MODEL: &[u8] = include_bytes!("../../../assets/demo.unif");

/// The shipped demo avatar, decoded.
pub fn demo_model() -> Result<unif_core::UnifModel, unif_core::model_file::ModelFileError> {
    unif_core::model_file::decode(DEMO_MODEL).map(|(model, _)| model)
}
