//! `unif-eval`: measuring UNIF avatars the way the paper does.
//!
//! - [`surface`]: seeded samples on meshes and raw scans, point-to-triangle
//!   distance.
//! - [`metrics`]: p2s, Chamfer, recall/precision/F1 within τ, per-part
//!   figures, normal consistency (millimetres, percent).
//! - [`occupancy`]: ray-parity inside tests and IoU.
//! - [`evaluate`]: a model on the frames of a split.
//! - [`bench`]: the Table-1 benchmark (full model, ablations, NASA-like
//!   baseline) and the speed benchmark.
//!
//! The union SDF is evaluated with unif-gpu's fields (`CpuField` on all
//! cores, or the WGSL `GpuField`).
//!
//! Units: metres inside, millimetres and percent in reports.

pub mod bench;
pub mod evaluate;
pub mod metrics;
pub mod occupancy;
pub mod surface;
