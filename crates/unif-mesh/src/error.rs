//! Errors of the meshing layer.

use std::path::PathBuf;

/// A boxed error of a field backend (the WGSL pipeline's `MeshError`), kept
/// as the source of [`MeshError::Field`].
pub type BackendError = Box<dyn std::error::Error + Send + Sync + 'static>;

#[derive(Debug, thiserror::Error)]
/// Why a field could not be evaluated or a mesh made or written.
pub enum MeshError {
    /// A meshing setting out of range (names the setting and the range).
    #[error("bad mesh config: {0}")]
    Config(String),
    /// A rig's skeleton that `unif_core::Skeleton::new` no longer accepts
    /// after moving it (f32 rounding at its limits).
    #[error("{0}")]
    RigSkeleton(String),
    /// The model cannot be evaluated by this field (names the limit).
    #[error("model does not fit the field: {0}")]
    Model(String),
    /// The field gave a value that is not finite: F or a part's f_n is NaN
    /// or infinite at a world point (metres). Meshing it would give
    /// non-finite vertices or, since NaN wins no comparison, an empty mesh.
    #[error(
        "the model's field is not finite at ({:.3}, {:.3}, {:.3}) m (world): {what} (a model \
         whose weights overflow f32, or a degenerate skeleton such as a zero-length bone)",
        at[0], at[1], at[2]
    )]
    NotFinite {
        /// The point, world frame, metres.
        at: [f32; 3],
        /// Which values are not finite (`part 14 is NaN`, `F is inf`).
        what: String,
    },
    /// Points and part masks of different lengths were given to a field.
    #[error("{points} points but {masks} part masks")]
    Lengths {
        /// Points given.
        points: usize,
        /// Masks given.
        masks: usize,
    },
    /// The pose does not fit the model.
    #[error("pose")]
    Pose(#[from] unif_core::model::ModelError),
    /// A mesh that cannot be written (out-of-range index, non-finite value).
    #[error("mesh cannot be written")]
    Invalid(#[from] crate::mesh::InvalidMesh),
    /// The field backend failed (e.g. the GPU device or a readback).
    #[error("{what}")]
    Field {
        /// What was being done.
        what: String,
        /// The backend's error.
        #[source]
        source: BackendError,
    },
    /// An explicit field choice that cannot be honoured here.
    #[error("the {choice} field was asked for but is not available")]
    Unavailable {
        /// The choice asked for (`"gpu"`).
        choice: &'static str,
        /// Why it cannot be honoured (no adapter, no pipeline).
        #[source]
        source: BackendError,
    },
    /// Writing a file failed.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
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
