//! `unif-eval`: measuring UNIF avatars the way the paper does.
//!
//! - [`surface`]: point-to-triangle distance (samples on meshes and scans
//!   are `unif_mesh::sample`'s).
//! - [`metrics`]: p2s, Chamfer, recall/precision/F1 within τ, per-part
//!   figures, normal consistency (millimetres, percent).
//! - [`occupancy`]: ray-parity inside tests and IoU.
//! - [`evaluate`]: a model on the frames of a split.
//! - [`mod@bench`]: the Table-1 benchmark (full model, ablations, NASA-like
//!   baseline) and the speed benchmark.
//! - [`curve`]: quality against training time, per training preset.
//! - [`plot`]: line plots of those figures as PNG.
//!
//! Meshes come from `unif_mesh::Mesher` on the field `EvalConfig::field`
//! chooses (the CPU field by default, through `unif_gpu::open_field`).
//!
//! Units: metres inside, millimetres and percent in reports.

pub mod bench;
pub mod curve;
pub mod error;
pub mod evaluate;
pub mod metrics;
pub mod occupancy;
pub mod plot;
pub mod surface;

pub use error::EvalError;
