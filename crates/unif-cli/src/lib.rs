//! `unif-cli`: the `unif` binary's library side — choosing a pose source by
//! its file, choosing the field (GPU pipeline or the parallel CPU field) and
//! meshing, so that tests and other front ends drive the same code.
//!
//! - [`source`]: poses from a sequence manifest, a unif pose file, an npz
//!   or a BVH file (formats in unif-data; see `docs/pose-format.md`).
//! - [`mesher`]: one model, one field, many poses → meshes (metres, world).
//! - [`output`]: output paths checked before any heavy work.

pub mod mesher;
pub mod output;
pub mod source;

pub use mesher::{FieldKind, Mesher};
pub use output::{OutputError, check_output_file, prepare_output_folder};
pub use source::{FrameSpec, PoseOptions, PoseSet, load_poses};
