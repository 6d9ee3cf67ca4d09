//! Atomic training checkpoints: parameters, optimiser state, epoch, step and
//! the per-epoch log, in one file written to a temporary name, synced and
//! renamed, so a killed run always finds the last complete checkpoint.
//!
//! Layout: magic `b"UNIFCKPT"`, version `u32`, header length `u32`, JSON
//! header, parameter floats (`f32` LE, offsets in the header), optimiser
//! bytes (burn's burnpack record).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::log::EpochLog;

pub const MAGIC: &[u8; 8] = b"UNIFCKPT";
pub const VERSION: u32 = 1;

/// One named parameter tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    #[serde(skip)]
    pub data: Vec<f32>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    /// Epochs completed.
    epoch: usize,
    step: u64,
    /// The configuration the run was started with (JSON of `TrainConfig`).
    config: serde_json::Value,
    log: Vec<EpochLog>,
    params: Vec<NamedTensor>,
    param_floats: usize,
    optimizer_bytes: usize,
}

/// Everything needed to resume.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub epoch: usize,
    pub step: u64,
    pub config: serde_json::Value,
    pub log: Vec<EpochLog>,
    pub params: Vec<NamedTensor>,
    pub optimizer: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("checkpoint {path} is not valid: {message}")]
    Invalid { path: PathBuf, message: String },
}

impl Checkpoint {
    /// Writes atomically: `<path>.tmp`, fsync, rename over `path`.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let header = Header {
            epoch: self.epoch,
            step: self.step,
            config: self.config.clone(),
            log: self.log.clone(),
            params: self.params.clone(),
            param_floats: self.params.iter().map(|p| p.data.len()).sum(),
            optimizer_bytes: self.optimizer.len(),
        };
        let json = serde_json::to_vec(&header).expect("header serialises");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = path.with_extension("tmp");
        {
            let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(io)?);
            f.write_all(MAGIC).map_err(io)?;
            f.write_all(&VERSION.to_le_bytes()).map_err(io)?;
            f.write_all(&(json.len() as u32).to_le_bytes())
                .map_err(io)?;
            f.write_all(&json).map_err(io)?;
            for p in &self.params {
                for v in &p.data {
                    f.write_all(&v.to_le_bytes()).map_err(io)?;
                }
            }
            f.write_all(&self.optimizer).map_err(io)?;
            let f = f.into_inner().map_err(|e| io(e.into_error()))?;
            f.sync_all().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |message: String| CheckpointError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(bad("not a unif checkpoint (bad magic or too short)".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != VERSION {
            return Err(bad(format!(
                "version {version}, this build reads {VERSION}"
            )));
        }
        let hlen = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        let json = bytes
            .get(16..16 + hlen)
            .ok_or_else(|| bad("header is truncated".into()))?;
        let header: Header =
            serde_json::from_slice(json).map_err(|e| bad(format!("header: {e}")))?;
        let mut at = 16 + hlen;
        let floats_end = at + 4 * header.param_floats;
        let total = floats_end + header.optimizer_bytes;
        if bytes.len() != total {
            return Err(bad(format!(
                "{} bytes, expected {total} (truncated?)",
                bytes.len()
            )));
        }
        let mut params = header.params;
        for p in &mut params {
            let n: usize = p.shape.iter().product();
            p.data = bytes[at..at + 4 * n]
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            at += 4 * n;
        }
        if at != floats_end {
            return Err(bad(
                "parameter shapes do not add up to the stored floats".into()
            ));
        }
        Ok(Self {
            epoch: header.epoch,
            step: header.step,
            config: header.config,
            log: header.log,
            params,
            optimizer: bytes[floats_end..].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let dir = std::env::temp_dir().join(format!("unif-ckpt-{}", std::process::id()));
        let path = dir.join("c.ckpt");
        let c = Checkpoint {
            epoch: 3,
            step: 17,
            config: serde_json::json!({"a": 1}),
            log: vec![],
            params: vec![NamedTensor {
                name: "w".into(),
                shape: vec![2, 3],
                data: vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.5],
            }],
            optimizer: vec![9, 8, 7],
        };
        c.save(&path).unwrap();
        assert!(!path.with_extension("tmp").exists());
        let back = Checkpoint::load(&path).unwrap();
        assert_eq!(back.epoch, 3);
        assert_eq!(back.step, 17);
        assert_eq!(back.params, c.params);
        assert_eq!(back.params[0].data, c.params[0].data);
        assert_eq!(back.optimizer, vec![9, 8, 7]);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 2]).unwrap();
        let e = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
