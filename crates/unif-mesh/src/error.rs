//! Errors of the meshing layer.

use std::path::PathBuf;

/// A boxed error of a field backend (the WGSL pipeline's `MeshError`), kept
/// as the source of [`MeshError::Field`].
pub type BackendError = Box<dyn std::error::Error + Send + Sync + 'static>;

#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// A meshing setting out of range (names the setting and the range).
    #[error("bad mesh config: {0}")]
    Config(String),
    /// The model cannot be evaluated by this field (names the limit).
    #[error("model does not fit the field: {0}")]
    Model(String),
    /// Points and part masks of different lengths were given to a field.
    #[error("{points} points but {masks} part masks")]
    Lengths { points: usize, masks: usize },
    #[error("pose")]
    Pose(#[from] unif_core::model::ModelError),
    /// A mesh that cannot be written (out-of-range index, non-finite value).
    #[error("mesh cannot be written")]
    Invalid(#[from] crate::mesh::InvalidMesh),
    /// The field backend failed (e.g. the GPU device or a readback).
    #[error("{what}")]
    Field {
        what: String,
        #[source]
        source: BackendError,
    },
    /// An explicit field choice that cannot be honoured here.
    #[error("the {choice} field was asked for but is not available")]
    Unavailable {
        choice: &'static str,
        #[source]
        source: BackendError,
    },
    #[error("{path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl MeshError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A backend's error, with a line saying what was being done.
    pub fn field(what: impl Into<String>, source: impl Into<BackendError>) -> Self {
        Self::Field {
            what: what.into(),
            source: source.into(),
        }
    }
}
