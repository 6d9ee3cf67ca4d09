//! The one error type of unif-eval: what was being done, with the cause
//! kept as the source (`unif_core::report::error_report` prints the chain).

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{what}")]
    Data {
        what: String,
        #[source]
        source: unif_data::DataError,
    },
    #[error("loading the training frames")]
    Load(#[from] unif_train::data::LoadError),
    #[error("{what}")]
    Train {
        what: String,
        #[source]
        source: unif_train::trainer::TrainError,
    },
    #[error("{path}: not a .unif model")]
    ModelFile {
        path: PathBuf,
        #[source]
        source: unif_core::model_file::ModelFileError,
    },
    #[error("meshing")]
    Mesh(#[from] unif_mesh::MeshError),
    #[error("posing the model")]
    Pose(#[from] unif_core::model::ModelError),
    #[error("the part table")]
    Parts(#[from] unif_core::parts::PartError),
    #[error("frame {index} ('{name}'): {what}")]
    Frame {
        index: usize,
        name: String,
        what: &'static str,
        #[source]
        source: Box<EvalError>,
    },
    #[error("encoding the report")]
    Json(#[from] serde_json::Error),
    /// A request refused before any work: `what` names it, `message` says
    /// why.
    #[error("{what}: {message}")]
    Invalid { what: String, message: String },
    /// A training preset that does not read, parse or validate.
    #[error("training preset {path}")]
    Config {
        path: PathBuf,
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
