//! `unif-cli`: the `unif` binary's library side — choosing a pose source by
//! its file and checking outputs, so that tests and other front ends drive
//! the same code. Meshing is `unif_mesh::Mesher` on the field
//! `unif_gpu::open_field` picks.
//!
//! - [`source`]: poses from a sequence manifest, a unif pose file, an npz
//!   or a BVH file (formats in unif-data; see `docs/pose-format.md`).
//! - [`output`]: output paths checked before any heavy work (unif-data's,
//!   shared with `unif-eval`).
//! - [`check`]: `unif check` — shells, cavities and part reach of a model
//!   meshed in the rest pose and frames of walk, squat and arms overhead.

pub mod check;
pub mod source;
pub use unif_data::output;

pub use output::{OutputError, check_output_file, prepare_output_folder};
pub use source::{FrameSpec, PoseOptions, PoseSet, load_poses};
