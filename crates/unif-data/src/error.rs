//! The one error type of this crate: every variant names the file (or the
//! item) and the problem.

use std::path::PathBuf;

/// Why data could not be read, written or generated.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file whose format a parser rejected; the parser's error is kept.
    #[error("{path}: malformed {format}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The format it was read as.
        format: &'static str,
        /// The parser's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// An array of an `.npz` that cannot be read (decompression, IO).
    #[error("{path}: array '{name}' cannot be read")]
    NpzArray {
        /// The `.npz` file.
        path: PathBuf,
        /// The array's name.
        name: String,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A file that breaks its format, found by this crate's own checks (says how).
    #[error("{path}: malformed {format}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The format it was read as.
        format: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A NaN or infinite value in the file.
    #[error("{path}: {what} is not finite at index {index}")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// What holds it (vertices, normals, ...).
        what: &'static str,
        /// Index of the first bad element.
        index: usize,
    },
    /// A scan file without any points.
    #[error("{path}: the scan has no points")]
    EmptyScan {
        /// The scan file.
        path: PathBuf,
    },
    /// Contents that parse but make no sense (counts, shapes, limits; says which).
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A skeleton the file gives is rejected.
    #[error("{path}: bad skeleton: {source}")]
    Skeleton {
        /// The file.
        path: PathBuf,
        /// Why the skeleton was rejected.
        #[source]
        source: unif_core::skeleton::SkeletonError,
    },
    /// A mesh that cannot be written (out-of-range index, non-finite value).
    #[error("{path}: the mesh cannot be written")]
    InvalidMesh {
        /// The file being written.
        path: PathBuf,
        /// What is wrong with the mesh.
        #[source]
        source: unif_mesh::mesh::InvalidMesh,
    },
    /// An output mesh path without a `.ply`, `.obj` or `.glb` extension.
    #[error("{path}: unknown mesh extension (use .ply, .obj or .glb)")]
    MeshExtension {
        /// The path given.
        path: PathBuf,
    },

    /// Writing a GLB failed.
    #[error("{path}: GLB")]
    Glb {
        /// The file.
        path: PathBuf,
        /// The meshing layer's error.
        #[source]
        source: unif_mesh::MeshError,
    },
    /// A setting the generator, the BVH writer or the retargeter cannot use (says which).
    #[error("bad configuration: {0}")]
    Config(String),
}

impl DataError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn malformed(
        path: impl Into<PathBuf>,
        format: &'static str,
        message: impl Into<String>,
    ) -> Self {
        Self::Malformed {
            path: path.into(),
            format,
            message: message.into(),
        }
    }

    pub(crate) fn parse(
        path: impl Into<PathBuf>,
        format: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Self::Parse {
            path: path.into(),
            format,
            source: Box::new(source),
        }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// Checks that every point is finite; names the first bad index.
pub(crate) fn check_finite(
    path: &std::path::Path,
    what: &'static str,
    v: &[glam::Vec3],
) -> Result<(), DataError> {
    match v.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(DataError::NonFinite {
            path: path.to_path_buf(),
            what,
            index,
        }),
        None => Ok(()),
    }
}
