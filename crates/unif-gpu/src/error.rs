//! Errors of the GPU crate.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter (Vulkan/Metal/DX12; install mesa-vulkan-drivers for lavapipe)")]
    NoAdapter(#[source] wgpu::RequestAdapterError),
    #[error("could not open the GPU device {adapter}")]
    Device {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    #[error("GPU buffer readback failed while {what}")]
    Readback {
        what: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    #[error("the model is not valid")]
    InvalidModel(#[source] unif_core::model::ModelError),
    #[error("model does not fit the shader: {0}")]
    Model(String),
    #[error("pose: {0}")]
    Pose(#[from] unif_core::model::ModelError),
    #[error("bad mesh config: {0}")]
    Config(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: image encoding failed: {source}")]
    Image {
        path: PathBuf,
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
    fn from(e: GpuError) -> Self {
        unif_mesh::MeshError::field("the WGSL field failed", e)
    }
}
