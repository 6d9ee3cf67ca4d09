//! Errors of the GPU crate.

use std::path::PathBuf;

/// Why the GPU could not be opened, a model uploaded, a field evaluated or a picture made.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter on a native backend, not even lavapipe.
    #[error("no GPU adapter (Vulkan/Metal/DX12; install mesa-vulkan-drivers for lavapipe)")]
    NoAdapter(#[source] wgpu::RequestAdapterError),
    /// The adapter was found but its device could not be opened.
    #[error("could not open the GPU device {adapter}")]
    Device {
        /// The adapter's description.
        adapter: String,
        /// wgpu's error.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// Mapping a buffer back to the host failed.
    #[error("GPU buffer readback failed while {what}")]
    Readback {
        /// What was being read back.
        what: &'static str,
        /// wgpu's error (poll, map or mapped range).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The model fails [`unif_core::UnifModel::validate`].
    #[error("the model is not valid")]
    InvalidModel(#[source] unif_core::model::ModelError),
    /// The model exceeds a limit of the shader (width, groups, parts, offsets; names it).
    #[error("model does not fit the shader: {0}")]
    Model(String),
    /// Points and part masks of different lengths were given to the
    /// pipeline (becomes [`unif_mesh::MeshError::Lengths`] through a
    /// `UnionField`).
    #[error("{points} points but {masks} part masks")]
    Lengths {
        /// Points given.
        points: usize,
        /// Masks given.
        masks: usize,
    },
    /// The pose does not fit the model.
    #[error("pose: {0}")]
    Pose(#[from] unif_core::model::ModelError),
    /// A picture size out of range, or an empty mesh for a turntable (says which).
    #[error("bad mesh config: {0}")]
    Config(String),
    /// Writing a picture failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Encoding a PNG failed.
    #[error("{path}: image encoding failed: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
}

impl GpuError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

impl From<GpuError> for unif_mesh::MeshError {
    /// The caller's mistake stays typed ([`GpuError::Lengths`] →
    /// `MeshError::Lengths`); the rest is the backend's failure.
    fn from(e: GpuError) -> Self {
        match e {
            GpuError::Lengths { points, masks } => unif_mesh::MeshError::Lengths { points, masks },
            e => unif_mesh::MeshError::field("the WGSL field failed", e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mismatched_lengths_stay_typed_as_a_mesh_error() {
        let e = unif_mesh::MeshError::from(GpuError::Lengths {
            points: 3,
            masks: 2,
        });
        assert!(
            matches!(
                e,
                unif_mesh::MeshError::Lengths {
                    points: 3,
                    masks: 2
                }
            ),
            "{e:?}"
        );
        let e = unif_mesh::MeshError::from(GpuError::Config("x".into()));
        assert!(matches!(e, unif_mesh::MeshError::Field { .. }), "{e:?}");
    }
}
