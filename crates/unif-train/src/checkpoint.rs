//! Atomic training checkpoints: parameters, optimiser state, epoch, step and
//! the per-epoch log, in one file written to a temporary name, synced and
//! renamed, so a killed run always finds the last complete checkpoint (and a
//! failed write, e.g. a full disk, leaves the last one and no temporary).
//!
//! Layout: magic `b"UNIFCKPT"`, version `u32`, header length `u32`, JSON
//! header, parameter floats (`f32` LE, offsets in the header), optimiser
//! bytes (burn's burnpack record). Version 2 (written since) ends with the
//! CRC-32 of every byte before it; version 1 (no checksum) is still read,
//! with a warning in [`Checkpoint::warnings`].

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use unif_core::model_file::{crc32, crc32_update};

use crate::log::EpochLog;
use crate::run_dir::atomic_write;

/// The first 8 bytes of every checkpoint file.
pub const MAGIC: &[u8; 8] = b"UNIFCKPT";
/// The version [`Checkpoint::save`] writes.
pub const VERSION: u32 = 2;
/// Largest checkpoint [`Checkpoint::load`] reads, bytes.
pub const MAX_CHECKPOINT_BYTES: u64 = 2 << 30;
/// Largest checkpoint header, bytes.
pub const MAX_HEADER_BYTES: usize = 256 << 20;

/// One named parameter tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    /// The parameter's name: `sdf.<layer>.v` / `.g` / `.b`, the same under `projector.`, `alpha_raw`, `beta`.
    pub name: String,
    /// Tensor shape, outermost first.
    pub shape: Vec<usize>,
    /// Row-major values (stored after the header, not in its JSON).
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
    /// Epochs completed.
    pub epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    /// The training config of the run, as JSON (a resume compares it with its own).
    pub config: serde_json::Value,
    /// One entry per epoch completed.
    pub log: Vec<EpochLog>,
    /// The model's parameters.
    pub params: Vec<NamedTensor>,
    /// burn's optimiser record (Adam moments), as its bytes.
    pub optimizer: Vec<u8>,
    /// Set by [`Checkpoint::load`]: things to tell the user (an old
    /// version without a checksum). Not saved.
    pub warnings: Vec<String>,
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Writing the file failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A file that is not a checkpoint this build reads (magic, version, checksum, sizes; says which).
    #[error("checkpoint {path} is not valid: {message}")]
    Invalid {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// Reading the file failed (missing, too large, IO).
    #[error("checkpoint {path} cannot be read")]
    Read {
        /// The checkpoint file.
        path: PathBuf,
        /// The reader's error.
        #[source]
        source: Box<unif_data::DataError>,
    },
}

/// A writer that keeps the CRC-32 of what passes through.
struct CrcWriter<'a> {
    inner: &'a mut dyn Write,
    crc: u32,
}

impl Write for CrcWriter<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.crc = crc32_update(self.crc, &buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Checkpoint {
    /// Writes atomically: `<path>.tmp`, fsync, rename over `path`; on any
    /// error the temporary is removed and `path` is untouched.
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
        atomic_write(path, |w| {
            let mut f = CrcWriter {
                inner: &mut *w,
                crc: 0,
            };
            f.write_all(MAGIC)?;
            f.write_all(&VERSION.to_le_bytes())?;
            f.write_all(&(json.len() as u32).to_le_bytes())?;
            f.write_all(&json)?;
            for p in &self.params {
                for v in &p.data {
                    f.write_all(&v.to_le_bytes())?;
                }
            }
            f.write_all(&self.optimizer)?;
            let crc = f.crc;
            w.write_all(&crc.to_le_bytes())
        })
        .map_err(io)
    }

    /// Reads and checks a checkpoint (magic, version, checksum, sizes).
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = unif_data::input::read_bytes(path, MAX_CHECKPOINT_BYTES, "checkpoint")
            .map_err(|source| CheckpointError::Read {
                path: path.to_path_buf(),
                source: Box::new(source),
            })?;
        Self::decode(&bytes, path)
    }

    /// Parses checkpoint bytes (`path` names them in errors).
    pub fn decode(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let bad = |message: String| CheckpointError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(bad("not a unif checkpoint (bad magic or too short)".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        let mut warnings = Vec::new();
        let bytes = match version {
            2 => {
                if bytes.len() < 20 {
                    return Err(bad("truncated: no checksum".into()));
                }
                let (body, tail) = bytes.split_at(bytes.len() - 4);
                let stored = u32::from_le_bytes(tail.try_into().expect("4 bytes"));
                let computed = crc32(body);
                if stored != computed {
                    return Err(bad(format!(
                        "corrupt: checksum {stored:#010x} stored, {computed:#010x} computed \
                         (a changed or missing byte; truncated?)"
                    )));
                }
                body
            }
            1 => {
                warnings.push(format!(
                    "checkpoint {} is version 1, without a checksum: corruption cannot be \
                     detected (the next checkpoint is written as version {VERSION})",
                    path.display()
                ));
                bytes
            }
            v => {
                return Err(bad(format!(
                    "version {v}, this build reads versions 1 and {VERSION}"
                )));
            }
        };
        let hlen = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        if hlen > MAX_HEADER_BYTES {
            return Err(bad(format!(
                "header of {hlen} bytes is larger than the limit of {MAX_HEADER_BYTES}"
            )));
        }
        let json = bytes
            .get(16..16 + hlen)
            .ok_or_else(|| bad("header is truncated".into()))?;
        let header: Header =
            serde_json::from_slice(json).map_err(|e| bad(format!("header: {e}")))?;
        let mut at = 16 + hlen;
        let total = header
            .param_floats
            .checked_mul(4)
            .and_then(|b| b.checked_add(at))
            .and_then(|b| b.checked_add(header.optimizer_bytes));
        if total != Some(bytes.len()) {
            return Err(bad(format!(
                "{} bytes, the header describes {} (truncated or trailing data?)",
                bytes.len(),
                total.map_or("an impossible size".to_string(), |t| t.to_string())
            )));
        }
        let floats_end = at + 4 * header.param_floats;
        let mut params = header.params;
        for p in &mut params {
            let n = p
                .shape
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .and_then(|n| n.checked_mul(4))
                .filter(|&b| at + b <= floats_end)
                .ok_or_else(|| {
                    bad(format!(
                        "parameter '{}' of shape {:?} runs past the stored floats",
                        p.name, p.shape
                    ))
                })?;
            p.data = bytes[at..at + n]
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if let Some(i) = p.data.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "parameter '{}' has a non-finite value at index {i}",
                    p.name
                )));
            }
            at += n;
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
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        Checkpoint {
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
            warnings: vec![],
        }
    }

    #[test]
    fn round_trip_and_truncation() {
        let dir = crate::run_dir::tests::scratch("ckpt");
        let path = dir.join("c.ckpt");
        let c = sample();
        c.save(&path).unwrap();
        assert!(!crate::run_dir::temp_path(&path).exists());
        let back = Checkpoint::load(&path).unwrap();
        assert_eq!(back.epoch, 3);
        assert_eq!(back.step, 17);
        assert_eq!(back.params, c.params);
        assert_eq!(back.params[0].data, c.params[0].data);
        assert_eq!(back.optimizer, vec![9, 8, 7]);
        assert!(back.warnings.is_empty());
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 2]).unwrap();
        let e = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }

    #[test]
    fn every_flipped_byte_and_trailing_data_is_refused() {
        let dir = crate::run_dir::tests::scratch("ckpt-flip");
        let path = dir.join("c.ckpt");
        sample().save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        for i in 0..bytes.len() {
            for flip in [0x01u8, 0x80] {
                let mut bad = bytes.clone();
                bad[i] ^= flip;
                assert!(
                    Checkpoint::decode(&bad, &path).is_err(),
                    "flip {flip:#x} at byte {i} accepted"
                );
            }
        }
        let mut long = bytes.clone();
        long.push(0);
        assert!(Checkpoint::decode(&long, &path).is_err());
    }

    #[test]
    fn version_1_loads_with_a_warning() {
        let dir = crate::run_dir::tests::scratch("ckpt-v1");
        let path = dir.join("c.ckpt");
        sample().save(&path).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() - 4);
        bytes[8..12].copy_from_slice(&1u32.to_le_bytes());
        let back = Checkpoint::decode(&bytes, &path).unwrap();
        assert_eq!(back.params, sample().params);
        assert!(
            back.warnings[0].contains("version 1"),
            "{:?}",
            back.warnings
        );
    }

    #[test]
    fn a_failed_save_keeps_the_last_checkpoint() {
        let dir = crate::run_dir::tests::scratch("ckpt-fail");
        let path = dir.join("c.ckpt");
        sample().save(&path).unwrap();
        let before = std::fs::read(&path).unwrap();
        // A directory where the temporary should go makes the write fail.
        std::fs::create_dir_all(crate::run_dir::temp_path(&path).join("x")).unwrap();
        let mut c = sample();
        c.epoch = 4;
        assert!(c.save(&path).is_err());
        assert_eq!(std::fs::read(&path).unwrap(), before);
    }
}
