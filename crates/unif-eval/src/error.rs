//! The one error type of unif-eval: what was being done, with the cause
//! kept as the source (`unif_core::report::error_report` prints the chain).

use std::path::PathBuf;

/// Why an evaluation or benchmark failed: what was being done, the cause as the source.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading or writing a file failed.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Reading or generating data failed.
    #[error("{what}")]
    Data {
        /// What was being done.
        what: String,
        /// The data layer's error.
        #[source]
        source: unif_data::DataError,
    },
    /// The training frames a benchmark run names could not be loaded.
    #[error("loading the training frames")]
    Load(#[from] unif_train::data::LoadError),
    /// Training a benchmark variant failed.
    #[error("{what}")]
    Train {
        /// What was being trained.
        what: String,
        /// The trainer's error.
        #[source]
        source: unif_train::trainer::TrainError,
    },
    /// A file that is not a readable `.unif` model.
    #[error("{path}: not a .unif model")]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// The model-file reader's error.
        #[source]
        source: unif_core::model_file::ModelFileError,
    },
    /// Meshing failed.
    #[error("meshing")]
    Mesh(#[from] unif_mesh::MeshError),
    /// The model could not be posed.
    #[error("posing the model")]
    Pose(#[from] unif_core::model::ModelError),
    /// The skeleton gives no valid part table.
    #[error("the part table")]
    Parts(#[from] unif_core::parts::PartError),
    /// Evaluating one frame failed.
    #[error("frame {index} ('{name}'): {what}")]
    Frame {
        /// Global index of the frame.
        index: usize,
        /// Its name.
        name: String,
        /// What was being done.
        what: &'static str,
        /// The cause.
        #[source]
        source: Box<EvalError>,
    },
    /// Encoding a report as JSON failed.
    #[error("encoding the report")]
    Json(#[from] serde_json::Error),
    /// A request refused before any work: `what` names it, `message` says
    /// why.
    #[error("{what}: {message}")]
    Invalid {
        /// The request or input refused.
        what: String,
        /// Why, and what to change.
        message: String,
    },
    /// A training preset that does not read, parse or validate.
    #[error("training preset {path}")]
    Config {
        /// The preset file as given.
        path: PathBuf,
        /// What was wrong with it.
        #[source]
        source: Box<unif_train::config::ConfigError>,
    },
}

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn frame(
        index: usize,
        name: &str,
        what: &'static str,
    ) -> impl FnOnce(EvalError) -> EvalError {
        let name = name.to_string();
        move |source| EvalError::Frame {
            index,
            name,
            what,
            source: Box::new(source),
        }
    }
}
