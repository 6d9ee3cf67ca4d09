//! Errors of the viewer library; each names the file it is about.

use std::path::PathBuf;

/// Why the viewer could not open, export or save something.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a readable `.unif` model.
    #[error("{path}: not a .unif model: {source}")]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// The model-file reader's error.
        #[source]
        source: unif_core::model_file::ModelFileError,
    },
    /// A motion file that cannot be used (format, joint count, values; says why).
    #[error("{path}: {message}")]
    Motion {
        /// The motion file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading a motion or writing a mesh failed in the data layer.
    #[error(transparent)]
    Data(#[from] unif_data::DataError),
    /// The GPU could not be opened or failed.
    #[error(transparent)]
    Gpu(#[from] unif_gpu::GpuError),
    /// Meshing failed.
    #[error(transparent)]
    Mesh(#[from] unif_mesh::MeshError),
    /// A mesh that cannot be exported there (unknown extension).
    #[error("{path}: {message}")]
    Export {
        /// The path asked for.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// Writing a screenshot failed.
    #[error("{path}: writing the picture")]
    Image {
        /// The picture file.
        path: PathBuf,
        /// The encoder's error.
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
