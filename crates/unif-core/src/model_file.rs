//! The exported model file (`.unif`): one self-describing file with the
//! skeleton, part table, options, Competing Parts parameters, all weights
//! and the training configuration, readable without burn.
//!
//! Layout (little-endian): magic `b"UNIFMDL\0"` (8 bytes), format version
//! `u32`, header length `u32`, the header as UTF-8 JSON, zero padding to a
//! multiple of 4, then the weights as `f32`. The header lists every tensor by
//! name with its shape and offset (in floats) into the weight block.

use serde::{Deserialize, Serialize};

use crate::aps::PairParams;
use crate::mlp::{GroupedLinear, GroupedMlp, MlpArchitecture};
use crate::model::{ModelOptions, UnifModel};
use crate::parts::PartTable;
use crate::skeleton::Skeleton;

pub const MAGIC: &[u8; 8] = b"UNIFMDL\0";
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    #[error("not a UNIF model file (bad magic bytes)")]
    BadMagic,
    #[error("model file is truncated: {0}")]
    Truncated(String),
    #[error(
        "model file format version {0} is not supported (this build reads version {FORMAT_VERSION})"
    )]
    Version(u32),
    #[error("model file header is not valid: {0}")]
    Header(#[from] serde_json::Error),
    #[error("model file is inconsistent: {0}")]
    Inconsistent(String),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TensorEntry {
    name: String,
    shape: Vec<usize>,
    offset: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    skeleton: Skeleton,
    parts: PartTable,
    options: ModelOptions,
    sdf_arch: MlpArchitecture,
    projector_arch: MlpArchitecture,
    pair_params: Vec<PairParams>,
    tensors: Vec<TensorEntry>,
    /// Free-form metadata: training config, epoch, dataset, units.
    metadata: serde_json::Value,
}

fn push_mlp(prefix: &str, m: &GroupedMlp, tensors: &mut Vec<TensorEntry>, data: &mut Vec<f32>) {
    for (l, layer) in m.layers.iter().enumerate() {
        tensors.push(TensorEntry {
            name: format!("{prefix}.{l}.weight"),
            shape: vec![m.parts, layer.in_dim, layer.out_dim],
            offset: data.len(),
        });
        data.extend_from_slice(&layer.weight);
        tensors.push(TensorEntry {
            name: format!("{prefix}.{l}.bias"),
            shape: vec![m.parts, layer.out_dim],
            offset: data.len(),
        });
        data.extend_from_slice(&layer.bias);
    }
}

/// Serialises a model and free-form metadata (e.g. the training config).
pub fn encode(model: &UnifModel, metadata: serde_json::Value) -> Vec<u8> {
    let mut tensors = Vec::new();
    let mut data = Vec::new();
    push_mlp("sdf", &model.sdf, &mut tensors, &mut data);
    push_mlp("projector", &model.projector, &mut tensors, &mut data);
    let header = Header {
        skeleton: model.skeleton.clone(),
        parts: model.parts.clone(),
        options: model.options.clone(),
        sdf_arch: model.sdf.arch.clone(),
        projector_arch: model.projector.arch.clone(),
        pair_params: model.pair_params.clone(),
        tensors,
        metadata,
    };
    let json = serde_json::to_vec(&header).expect("header serialises");
    let mut out = Vec::with_capacity(16 + json.len() + 4 * data.len() + 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    while out.len() % 4 != 0 {
        out.push(0);
    }
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn read_u32(bytes: &[u8], at: usize) -> Result<u32, ModelFileError> {
    bytes
        .get(at..at + 4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .ok_or_else(|| ModelFileError::Truncated(format!("no 4 bytes at offset {at}")))
}

fn take_mlp(
    prefix: &str,
    arch: MlpArchitecture,
    parts: usize,
    tensors: &[TensorEntry],
    data: &[f32],
) -> Result<GroupedMlp, ModelFileError> {
    let find = |name: String, shape: Vec<usize>| -> Result<Vec<f32>, ModelFileError> {
        let t = tensors
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| ModelFileError::Inconsistent(format!("tensor '{name}' is missing")))?;
        if t.shape != shape {
            return Err(ModelFileError::Inconsistent(format!(
                "tensor '{name}' has shape {:?}, expected {shape:?}",
                t.shape
            )));
        }
        let len: usize = shape.iter().product();
        data.get(t.offset..t.offset + len)
            .map(|s| s.to_vec())
            .ok_or_else(|| ModelFileError::Truncated(format!("tensor '{name}' runs past the end")))
    };
    let layers = arch
        .layer_dims()
        .into_iter()
        .enumerate()
        .map(|(l, (i, o))| {
            Ok(GroupedLinear {
                in_dim: i,
                out_dim: o,
                weight: find(format!("{prefix}.{l}.weight"), vec![parts, i, o])?,
                bias: find(format!("{prefix}.{l}.bias"), vec![parts, o])?,
            })
        })
        .collect::<Result<Vec<_>, ModelFileError>>()?;
    Ok(GroupedMlp {
        arch,
        parts,
        layers,
    })
}

/// Parses a model file; returns the model and its metadata.
pub fn decode(bytes: &[u8]) -> Result<(UnifModel, serde_json::Value), ModelFileError> {
    if bytes.len() < 16 {
        return Err(ModelFileError::Truncated(format!(
            "only {} bytes",
            bytes.len()
        )));
    }
    if &bytes[..8] != MAGIC {
        return Err(ModelFileError::BadMagic);
    }
    let version = read_u32(bytes, 8)?;
    if version != FORMAT_VERSION {
        return Err(ModelFileError::Version(version));
    }
    let header_len = read_u32(bytes, 12)? as usize;
    let json = bytes.get(16..16 + header_len).ok_or_else(|| {
        ModelFileError::Truncated(format!("header of {header_len} bytes is cut off"))
    })?;
    let header: Header = serde_json::from_slice(json)?;
    let start = (16 + header_len).div_ceil(4) * 4;
    let body = bytes.get(start..).unwrap_or(&[]);
    if body.len() % 4 != 0 {
        return Err(ModelFileError::Truncated(
            "weight block is not a whole number of floats".into(),
        ));
    }
    let data: Vec<f32> = body
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let parts = header.parts.part_count();
    let sdf = take_mlp("sdf", header.sdf_arch, parts, &header.tensors, &data)?;
    let projector = take_mlp(
        "projector",
        header.projector_arch,
        parts,
        &header.tensors,
        &data,
    )?;
    let model = UnifModel {
        skeleton: header.skeleton,
        parts: header.parts,
        options: header.options,
        sdf,
        projector,
        pair_params: header.pair_params,
    };
    model
        .validate()
        .map_err(|e| ModelFileError::Inconsistent(e.to_string()))?;
    Ok((model, header.metadata))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::random_model;

    #[test]
    fn round_trip_is_exact() {
        let m = random_model(71, 100.0);
        let meta = serde_json::json!({"epoch": 12, "units": "metres"});
        let bytes = encode(&m, meta.clone());
        let (back, meta_back) = decode(&bytes).unwrap();
        assert_eq!(back, m);
        assert_eq!(meta_back, meta);
    }

    #[test]
    fn bad_files_are_rejected_with_reasons() {
        let m = random_model(72, 100.0);
        let bytes = encode(&m, serde_json::Value::Null);
        assert!(matches!(
            decode(&bytes[..10]),
            Err(ModelFileError::Truncated(_))
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 8]),
            Err(ModelFileError::Truncated(_))
        ));
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(matches!(decode(&bad), Err(ModelFileError::BadMagic)));
        let mut bad = bytes.clone();
        bad[8] = 9;
        assert!(matches!(decode(&bad), Err(ModelFileError::Version(9))));
        let mut bad = bytes.clone();
        bad[20] = b'}';
        assert!(matches!(decode(&bad), Err(ModelFileError::Header(_))));
    }
}
