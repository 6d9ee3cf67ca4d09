//! `unif-train`: the UNIF model and its training in burn.
//!
//! - [`frame`]: per-frame pose constants (from unif-core) as tensors.
//! - [`net`]: the grouped part MLPs, APS, soft union, forward-mode ∇ₓ.
//! - [`losses`]: reconstruction, unit gradient, bone limit, section normal,
//!   minimal perimeter.
//! - [`assignment`]: nearest-bone parts (the NASA-like baseline's option).
//! - [`config`], [`trainer`], [`checkpoint`], [`log`]: the run.

pub mod allocator;
pub mod assignment;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod cores;
pub mod data;
pub mod device;
pub mod frame;
pub mod fused;
pub mod fused_aps;
#[cfg(any(feature = "wgpu", feature = "cuda"))]
pub mod fused_cube;
pub mod fused_kernel;
pub mod fused_losses;
pub mod fused_rows;
pub mod interior;
pub mod log;
pub mod losses;
pub mod net;
pub mod partition;
pub mod run_dir;
pub mod runtime;
pub mod support;
pub mod toy;
pub mod trainer;
