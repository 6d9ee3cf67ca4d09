//! `unif-data`: everything of UNIF that touches files or makes data.
//!
//! - [`manifest`], [`sequence`]: the versioned on-disk sequence format
//!   (`sequence.json` + PLY/OBJ scans) and its in-memory form
//!   ([`Sequence`], [`ScanFrame`]); see `docs/data-format.md`.
//! - [`ply`], [`obj`], [`export`], [`normals`]: the files of meshes and point
//!   clouds (`unif_mesh::Mesh`; GLB bytes come from `unif_mesh::gltf`), and
//!   the normals policy (file → faces → kNN estimate).
//! - [`cape`], [`clothseq`], [`smpl`], [`npz`]: loaders for the two real
//!   datasets and the user-supplied SMPL model.
//! - [`pose_file`], [`pose_npz`], [`bvh`], [`retarget`]: pose sequences
//!   (the project's JSON pose file, CAPE/AMASS npz, BVH motion retargeted
//!   to SMPL), and [`bvh_writer`] (poses written as BVH, the shipped
//!   `assets/walk.bvh`); see `docs/pose-format.md`.
//! - [`splits`], [`sampling`]: the paper's train/test splits and training
//!   point sampling.
//! - [`synthetic`]: a deterministic synthetic clothed human (body, clothing,
//!   motions, scan simulation) and the embedded demo sequence.
//! - [`input`], [`output`]: every file read goes through `input`'s size and
//!   file-type checks; `output` checks output paths before heavy work.
//!
//! Units: metres inside, world frame (y up, +x the body's left).

pub mod bvh;
pub mod bvh_writer;
pub mod cape;
pub mod clothseq;
pub mod error;
pub mod export;
pub mod input;
pub mod manifest;
pub mod normals;
pub mod npz;
pub mod obj;
pub mod output;
pub mod ply;
pub mod pose_file;
pub mod pose_npz;
pub mod retarget;
pub mod rng;
pub mod sampling;
pub mod sequence;
pub mod smpl;
pub mod splits;
pub mod synthetic;

pub use error::DataError;
pub use sampling::{SamplingConfig, TrainingSamples, sample_training_points};
pub use sequence::{Clip, FrameInfo, ScanFrame, Sequence, SequenceWriter, load_sequence};
pub use splits::{Split, SplitConfig};

/// The names in folder `dir`, sorted (for tests).
#[doc(hidden)]
pub fn test_entries(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("read test dir")
        .map(|e| {
            e.expect("read test dir entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    v.sort();
    v
}

/// A fresh, empty scratch folder for a test (under the system temp dir).
#[doc(hidden)]
pub fn test_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir()
        .join(format!("unif-data-test-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create test dir");
    dir
}
