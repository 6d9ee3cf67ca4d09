//! The one error type of this crate: every variant names the file (or the
//! item) and the problem.

use std::path::PathBuf;

/// Why data could not be read, written or generated.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file whose format a parser rejected; the parser's error is kept.
    #[error("{path}: malformed {format}")]
    Parse {
        path: PathBuf,
        format: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    #[error("{path}: array '{name}' cannot be read")]
    NpzArray {
        path: PathBuf,
        name: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: malformed {format}: {message}")]
    Malformed {
        path: PathBuf,
        format: &'static str,
        message: String,
    },
    #[error("{path}: {what} is not finite at index {index}")]
    NonFinite {
        path: PathBuf,
        what: &'static str,
        index: usize,
    },
    #[error("{path}: the scan has no points")]
    EmptyScan { path: PathBuf },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: bad skeleton: {source}")]
    Skeleton {
        path: PathBuf,
        #[source]
        source: unif_core::skeleton::SkeletonError,
    },
    #[error("{path}: the mesh cannot be written")]
    InvalidMesh {
        path: PathBuf,
        #[source]
        source: unif_mesh::mesh::InvalidMesh,
    },
    #[error("{path}: unknown mesh extension (use .ply, .obj or .glb)")]
    MeshExtension { path: PathBuf },
    #[error("{path}: GLB")]
    Glb {
        path: PathBuf,
        #[source]
        source: unif_mesh::MeshError,
    },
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
