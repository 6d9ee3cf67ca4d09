//! Loading the training frames a config names (train split only).

use std::path::PathBuf;

use unif_core::PartTable;
use unif_data::{DataError, Sequence, load_sequence};

use crate::config::{DataConfig, TrainConfig};
use crate::trainer::{TrainData, TrainError};

/// Why the training frames could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Generating or finding the synthetic demo sequence failed.
    #[error("preparing the synthetic demo sequence{}", .dir.as_ref().map(|d| format!(" in {}", d.display())).unwrap_or_default())]
    Demo {
        /// The demo folder the config names, if any.
        dir: Option<PathBuf>,
        /// The generator's or reader's error.
        #[source]
        source: DataError,
    },
    /// The sequence could not be read.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The split leaves no frame to train on.
    #[error("the split of {manifest} has no training frames")]
    NoTrainFrames {
        /// The sequence's manifest.
        manifest: PathBuf,
    },

    /// The skeleton gives no valid part table.
    #[error("the skeleton's part table")]
    Parts(#[from] unif_core::parts::PartError),
    /// The loaded frames do not make training data.
    #[error(transparent)]
    Train(#[from] TrainError),
}

/// The loaded sequence and the indices of its training frames.
pub struct LoadedData {
    /// The whole sequence.
    pub sequence: Sequence,
    /// Global indices of its training frames.
    pub train: Vec<usize>,
}

/// Loads the sequence of `cfg.data` and its train split.
pub fn load(cfg: &TrainConfig) -> Result<LoadedData, LoadError> {
    let (sequence, split) = match &cfg.data {
        DataConfig::SyntheticDemo { dir } => {
            let manifest = match dir {
                Some(dir) => unif_data::synthetic::ensure_demo_sequence(dir),
                None => unif_data::synthetic::demo_manifest(),
            }
            .map_err(|source| LoadError::Demo {
                dir: dir.clone(),
                source,
            })?;
            let s = load_sequence(&manifest)?;
            let split = s.split(cfg.split.as_ref());
            (s, split)
        }
        DataConfig::Sequence { manifest } => {
            let s = load_sequence(manifest)?;
            let split = s.split(cfg.split.as_ref());
            (s, split)
        }
        DataConfig::Cape {
            root,
            subject,
            clips,
            smpl_model,
            betas,
            frame_stride,
        } => {
            let s = unif_data::cape::load_cape(&unif_data::cape::CapeConfig {
                root: root.clone(),
                subject: subject.clone(),
                clips: clips.clone(),
                smpl_model: smpl_model.clone(),
                betas: betas.clone(),
                frame_stride: *frame_stride,
            })?;
            let split = s.split(cfg.split.as_ref());
            (s, split)
        }
        DataConfig::Clothseq {
            registration,
            scans,
            smpl_model,
        } => {
            let c = unif_data::clothseq::load_clothseq(registration, scans, smpl_model)?;
            let split = c.split(&cfg.split.clone().unwrap_or_default());
            (c.sequence, split)
        }
    };
    let mut train = split.train.clone();
    if cfg.run.max_train_frames > 0 && train.len() > cfg.run.max_train_frames {
        let n = cfg.run.max_train_frames;
        train = (0..n).map(|i| train[i * train.len() / n]).collect();
    }
    if train.is_empty() {
        return Err(LoadError::NoTrainFrames {
            manifest: sequence.manifest_path.clone(),
        });
    }
    Ok(LoadedData { sequence, train })
}

impl LoadedData {
    /// The training frames with their constants.
    pub fn train_data(&self) -> Result<TrainData, LoadError> {
        let table = PartTable::smpl(&self.sequence.skeleton)?;
        let frames = self
            .train
            .iter()
            .map(|&i| self.sequence.frames[i].clone())
            .collect();
        Ok(TrainData::new(
            self.sequence.skeleton.clone(),
            table,
            frames,
        )?)
    }
}
