//! Errors of the viewer library; each names the file it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a .unif model: {source}")]
    ModelFile {
        path: PathBuf,
        #[source]
        source: unif_core::model_file::ModelFileError,
    },
    #[error("{path}: {message}")]
    Motion { path: PathBuf, message: String },
    #[error(transparent)]
    Data(#[from] unif_data::DataError),
    #[error(transparent)]
    Gpu(#[from] unif_gpu::GpuError),
    #[error(transparent)]
    Mesh(#[from] unif_mesh::MeshError),
    #[error("{path}: {message}")]
    Export { path: PathBuf, message: String },
    #[error("{path}: writing the picture")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
}

impl ViewerError {
    pub(crate) fn motion(path: &std::path::Path, message: impl Into<String>) -> Self {
        Self::Motion {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}
