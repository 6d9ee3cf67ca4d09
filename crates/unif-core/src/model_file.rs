//! The exported model file (`.unif`): one self-describing file with the
//! skeleton, part table, options, Competing Parts parameters, all weights
//! and the training configuration, readable without burn.
//!
//! Layout (little-endian): magic `b"UNIFMDL\0"` (8 bytes), format version
//! `u32`, header length `u32`, the header as UTF-8 JSON, zero padding to a
//! multiple of 4, then the weights as `f32`. The header lists every tensor by
//! name with its shape and offset (in floats) into the weight block; the
//! tensors tile the block exactly. Version 2 (written since) ends with the
//! CRC-32 (IEEE) of every byte before it, as a `u32`; version 1 has no
//! checksum and is still read, with a warning. Nothing may follow.
//!
//! Everything the constructors check is checked on load, through the same
//! code: the skeleton deserialises through [`Skeleton::new`], the part table
//! must equal what [`PartTable::new`] builds, and [`UnifModel::validate`]
//! checks shapes, options, Competing Parts parameters and finiteness.

use serde::{Deserialize, Serialize};

use crate::aps::PairParams;
use crate::mlp::{GroupedLinear, GroupedMlp, MlpArchitecture};
use crate::model::{ModelOptions, UnifModel};
use crate::parts::PartTable;
use crate::skeleton::Skeleton;

/// The first 8 bytes of every `.unif` file.
pub const MAGIC: &[u8; 8] = b"UNIFMDL\0";
/// The version [`encode`] writes.
pub const FORMAT_VERSION: u32 = 2;
/// The oldest version [`decode`] still reads (no checksum).
pub const OLDEST_READ_VERSION: u32 = 1;
/// Largest header, bytes.
pub const MAX_HEADER_BYTES: usize = 16 << 20;

/// Why a `.unif` model file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file does not start with [`MAGIC`].
    #[error("not a UNIF model file (bad magic bytes)")]
    BadMagic,
    /// The file ends before a length, the header or a tensor it declares (says where).
    #[error("model file is truncated: {0}")]
    Truncated(String),
    /// A format version outside [`OLDEST_READ_VERSION`]..=[`FORMAT_VERSION`].
    #[error(
        "model file format version {0} is not supported (this build reads versions \
         {OLDEST_READ_VERSION} to {FORMAT_VERSION})"
    )]
    Version(u32),
    /// The JSON header does not parse as a model header.
    #[error("model file header is not valid: {0}")]
    Header(#[from] serde_json::Error),
    /// The header and the tensors disagree (missing tensor, wrong shape, missing option).
    #[error("model file is inconsistent: {0}")]
    Inconsistent(String),
    /// The stored CRC-32 differs from the one computed over header and weights.
    #[error(
        "model file is corrupt: checksum {stored:#010x} stored, {computed:#010x} computed \
         (a changed byte in the header or the weights)"
    )]
    Checksum {
        /// The CRC-32 in the file.
        stored: u32,
        /// The CRC-32 of the bytes read.
        computed: u32,
    },

    /// This many bytes follow the last tensor.
    #[error("model file has {0} bytes after its end (trailing data)")]
    TrailingBytes(usize),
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

/// A decoded model file.
#[derive(Debug, Clone)]
pub struct DecodedModel {
    /// The model, effective weights.
    pub model: UnifModel,
    /// Free-form metadata from the header (training config, epoch, dataset, units).
    pub metadata: serde_json::Value,
    /// The file's format version.
    pub version: u32,
    /// Things the caller should tell the user (e.g. an old version without
    /// a checksum); the library prints nothing.
    pub warnings: Vec<String>,
}

const fn crc_table() -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static CRC_TABLE: [u32; 256] = crc_table();

/// CRC-32 (IEEE 802.3, as in zip and PNG) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32_update(0, bytes)
}

/// Continues a CRC-32: `crc32_update(crc32(a), b) == crc32(a ++ b)`.
pub fn crc32_update(crc: u32, bytes: &[u8]) -> u32 {
    let mut c = !crc;
    for &b in bytes {
        c = CRC_TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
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

/// Serialises a model and free-form metadata (e.g. the training config),
/// as format version [`FORMAT_VERSION`] with its checksum.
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
    let mut out = Vec::with_capacity(16 + json.len() + 4 * data.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    while !out.len().is_multiple_of(4) {
        out.push(0);
    }
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

fn read_u32(bytes: &[u8], at: usize) -> Result<u32, ModelFileError> {
    bytes
        .get(at..at + 4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .ok_or_else(|| ModelFileError::Truncated(format!("no 4 bytes at offset {at}")))
}

fn inconsistent(m: impl Into<String>) -> ModelFileError {
    ModelFileError::Inconsistent(m.into())
}

/// Number of floats a tensor of `shape` holds (None on overflow).
fn shape_len(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
}

/// Checks that the tensors tile `0..floats` exactly (no gap, overlap or
/// overrun) and that names are unique.
fn check_tiling(tensors: &[TensorEntry], floats: usize) -> Result<(), ModelFileError> {
    let mut spans = Vec::with_capacity(tensors.len());
    for t in tensors {
        let len = shape_len(&t.shape).ok_or_else(|| {
            inconsistent(format!("tensor '{}' shape {:?} overflows", t.name, t.shape))
        })?;
        let end = t.offset.checked_add(len).ok_or_else(|| {
            inconsistent(format!("tensor '{}' offset {} overflows", t.name, t.offset))
        })?;
        spans.push((t.offset, end, t.name.as_str()));
    }
    spans.sort_unstable();
    let mut at = 0usize;
    for &(start, end, name) in &spans {
        if start != at {
            return Err(inconsistent(format!(
                "tensor '{name}' starts at float {start}, expected {at} (gap or overlap)"
            )));
        }
        at = end;
    }
    if at > floats {
        return Err(ModelFileError::Truncated(format!(
            "the tensors need {at} floats, the weight block holds {floats}"
        )));
    }
    if at < floats {
        return Err(ModelFileError::TrailingBytes(4 * (floats - at)));
    }
    let mut names: Vec<&str> = tensors.iter().map(|t| t.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(inconsistent(format!("tensor '{}' is listed twice", w[0])));
    }
    Ok(())
}

fn take_mlp(
    prefix: &str,
    arch: MlpArchitecture,
    parts: usize,
    tensors: &[TensorEntry],
    data: &[u8],
) -> Result<GroupedMlp, ModelFileError> {
    arch.validate()
        .map_err(|e| inconsistent(format!("{prefix}_arch: {e}")))?;
    let find = |name: String, shape: Vec<usize>| -> Result<Vec<f32>, ModelFileError> {
        let t = tensors
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| inconsistent(format!("tensor '{name}' is missing")))?;
        if t.shape != shape {
            return Err(inconsistent(format!(
                "tensor '{name}' has shape {:?}, expected {shape:?}",
                t.shape
            )));
        }
        // The tiling check bounds offset + len by the block.
        let len = shape_len(&shape).expect("checked by the tiling");
        let bytes = data
            .get(4 * t.offset..4 * (t.offset + len))
            .ok_or_else(|| {
                ModelFileError::Truncated(format!("tensor '{name}' runs past the end"))
            })?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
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

/// Parses a model file; returns the model and its metadata. Warnings (an
/// old version without a checksum) are dropped: use [`decode_file`] to get
/// them.
/// The keys of the header's `options` object, read straight from the
/// header's text. (Parsing the header into a `serde_json::Value` and the
/// `Header` from that would put a second deserializer, `Value`'s, into
/// every binary that reads models: about 5 KB of the web page.)
#[derive(Deserialize)]
struct OptionKeys {
    #[serde(default)]
    options: Option<std::collections::BTreeMap<String, serde::de::IgnoredAny>>,
}

/// `ModelOptions` fills missing keys with defaults (for training configs);
/// a model file must state every option, so that a hand-edited header
/// cannot change the surface by omission.
fn require_every_option(header_json: &[u8]) -> Result<(), ModelFileError> {
    let Some(given) = serde_json::from_slice::<OptionKeys>(header_json)?.options else {
        return Err(inconsistent("the header has no options object"));
    };
    let defaults = serde_json::to_value(ModelOptions::default()).expect("options serialise");
    for key in defaults.as_object().expect("options are a struct").keys() {
        if !given.contains_key(key) {
            return Err(inconsistent(format!("options.{key} is missing")));
        }
    }
    Ok(())
}

/// [`decode_file`] keeping only the model and its metadata.
pub fn decode(bytes: &[u8]) -> Result<(UnifModel, serde_json::Value), ModelFileError> {
    decode_file(bytes).map(|d| (d.model, d.metadata))
}

/// Parses and checks a model file: magic, version, checksum (version 2),
/// exact length, header, tensor tiling, and everything
/// [`UnifModel::validate`] checks.
pub fn decode_file(bytes: &[u8]) -> Result<DecodedModel, ModelFileError> {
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
    if !(OLDEST_READ_VERSION..=FORMAT_VERSION).contains(&version) {
        return Err(ModelFileError::Version(version));
    }
    let mut warnings = Vec::new();
    let bytes = if version >= 2 {
        let n = bytes.len();
        if n < 20 {
            return Err(ModelFileError::Truncated(format!("only {n} bytes")));
        }
        let (body, tail) = bytes.split_at(n - 4);
        let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
        let computed = crc32(body);
        if stored != computed {
            return Err(ModelFileError::Checksum { stored, computed });
        }
        body
    } else {
        warnings.push(format!(
            "model file format version {version} has no checksum, so corruption cannot be \
             detected; re-export it (unif-train writes version {FORMAT_VERSION})"
        ));
        bytes
    };
    let header_len = read_u32(bytes, 12)? as usize;
    if header_len > MAX_HEADER_BYTES {
        return Err(inconsistent(format!(
            "header of {header_len} bytes is larger than the limit of {MAX_HEADER_BYTES}"
        )));
    }
    let json = bytes.get(16..16 + header_len).ok_or_else(|| {
        ModelFileError::Truncated(format!("header of {header_len} bytes is cut off"))
    })?;
    let start = (16 + header_len).div_ceil(4) * 4;
    let padding = bytes.get(16 + header_len..start).ok_or_else(|| {
        ModelFileError::Truncated("the padding after the header is cut off".into())
    })?;
    if padding.iter().any(|&b| b != 0) {
        return Err(inconsistent("the padding after the header is not zero"));
    }
    require_every_option(json)?;
    let header: Header = serde_json::from_slice(json)?;
    let body = &bytes[start..];
    if body.len() % 4 != 0 {
        return Err(ModelFileError::Truncated(
            "weight block is not a whole number of floats".into(),
        ));
    }
    check_tiling(&header.tensors, body.len() / 4)?;
    header
        .parts
        .check_against(&header.skeleton)
        .map_err(|e| inconsistent(format!("parts: {e}")))?;
    let parts = header.parts.part_count();
    let sdf = take_mlp("sdf", header.sdf_arch, parts, &header.tensors, body)?;
    let projector = take_mlp(
        "projector",
        header.projector_arch,
        parts,
        &header.tensors,
        body,
    )?;
    let used: usize = 2 * (sdf.layers.len() + projector.layers.len());
    if header.tensors.len() != used {
        return Err(inconsistent(format!(
            "{} tensors listed, the architectures use {used}",
            header.tensors.len()
        )));
    }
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
    Ok(DecodedModel {
        model,
        metadata: header.metadata,
        version,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::random_model;

    /// Splits a version-2 file into its header JSON and weight bytes.
    fn parts_of(bytes: &[u8]) -> (serde_json::Value, Vec<u8>) {
        let hlen = read_u32(bytes, 12).unwrap() as usize;
        let header = serde_json::from_slice(&bytes[16..16 + hlen]).unwrap();
        let start = (16 + hlen).div_ceil(4) * 4;
        (header, bytes[start..bytes.len() - 4].to_vec())
    }

    /// Writes a file of `version` from a header and weights (with a
    /// checksum for version ≥ 2).
    pub(crate) fn assemble(version: u32, header: &serde_json::Value, weights: &[u8]) -> Vec<u8> {
        let json = serde_json::to_vec(header).unwrap();
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&version.to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&json);
        while !out.len().is_multiple_of(4) {
            out.push(0);
        }
        out.extend_from_slice(weights);
        if version >= 2 {
            let c = crc32(&out);
            out.extend_from_slice(&c.to_le_bytes());
        }
        out
    }

    /// A valid file with its header edited by `f` (checksum recomputed).
    fn edited(f: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
        let bytes = encode(&random_model(73, 100.0), serde_json::Value::Null);
        let (mut h, w) = parts_of(&bytes);
        f(&mut h);
        assemble(FORMAT_VERSION, &h, &w)
    }

    fn err_of(bytes: &[u8]) -> String {
        decode_file(bytes).unwrap_err().to_string()
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32_update(crc32(b"1234"), b"56789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn round_trip_is_exact() {
        let m = random_model(71, 100.0);
        let meta = serde_json::json!({"epoch": 12, "units": "metres"});
        let bytes = encode(&m, meta.clone());
        let d = decode_file(&bytes).unwrap();
        assert_eq!(d.model, m);
        assert_eq!(d.metadata, meta);
        assert_eq!(d.version, FORMAT_VERSION);
        assert!(d.warnings.is_empty());
        // A re-assembled file (header re-serialised) decodes to the same.
        let (h, w) = parts_of(&bytes);
        assert_eq!(decode_file(&assemble(2, &h, &w)).unwrap().model, m);
    }

    #[test]
    fn every_flipped_byte_is_detected() {
        let bytes = encode(&random_model(74, 100.0), serde_json::json!({"k": 1}));
        // Every byte of the header's start, then ~300 spread over the rest
        // (each decode checksums the whole file).
        let stride = (bytes.len() / 300).max(1);
        let positions: Vec<usize> = (0..bytes.len().min(600))
            .chain((600..bytes.len()).step_by(stride))
            .chain([bytes.len() - 1])
            .collect();
        for (k, &i) in positions.iter().enumerate() {
            let flip = [0x01u8, 0x80, 0x10][k % 3];
            let mut bad = bytes.clone();
            bad[i] ^= flip;
            assert!(
                decode_file(&bad).is_err(),
                "flip {flip:#x} at byte {i} was accepted"
            );
        }
    }

    #[test]
    fn version_1_files_load_with_a_warning() {
        let m = random_model(75, 100.0);
        let (h, w) = parts_of(&encode(&m, serde_json::Value::Null));
        let d = decode_file(&assemble(1, &h, &w)).unwrap();
        assert_eq!(d.model, m);
        assert_eq!(d.version, 1);
        assert!(d.warnings[0].contains("no checksum"), "{:?}", d.warnings);
        // The shipped demo model (the web demo embeds it; version 1 until
        // 2026-12-18) is the current version, checksummed: no warning.
        let demo = include_bytes!("../../../assets/demo.unif");
        let d = decode_file(demo).unwrap();
        assert_eq!(d.version, FORMAT_VERSION);
        assert!(d.warnings.is_empty(), "{:?}", d.warnings);
        // Trailing data after a version 1 weight block is refused.
        let mut long = assemble(1, &h, &w);
        long.extend_from_slice(&[0; 4]);
        assert!(err_of(&long).contains("after its end"), "{}", err_of(&long));
    }

    #[test]
    fn bad_files_are_rejected_with_reasons() {
        let m = random_model(72, 100.0);
        let bytes = encode(&m, serde_json::Value::Null);
        assert!(matches!(
            decode_file(&bytes[..10]),
            Err(ModelFileError::Truncated(_))
        ));
        assert!(matches!(
            decode_file(&bytes[..bytes.len() - 8]),
            Err(ModelFileError::Checksum { .. })
        ));
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(matches!(decode_file(&bad), Err(ModelFileError::BadMagic)));
        let mut bad = bytes.clone();
        bad[8] = 9;
        assert!(matches!(decode_file(&bad), Err(ModelFileError::Version(9))));
        let (h, w) = parts_of(&bytes);
        // Trailing bytes, checksum recomputed over them.
        let mut more = w.clone();
        more.extend_from_slice(&[0; 8]);
        assert!(matches!(
            decode_file(&assemble(2, &h, &more)),
            Err(ModelFileError::TrailingBytes(8))
        ));
        // Missing floats.
        assert!(matches!(
            decode_file(&assemble(2, &h, &w[..w.len() - 4])),
            Err(ModelFileError::Truncated(_))
        ));
        // Junk after the checksum.
        let mut junk = bytes.clone();
        junk.push(0);
        assert!(decode_file(&junk).is_err());
    }

    #[test]
    fn crafted_headers_are_refused_naming_the_problem() {
        type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|h| h["skeleton"]["parents"][5] = 9.into()),
                "not an earlier joint",
            ),
            (
                Box::new(|h| h["skeleton"]["parents"][0] = 0.into()),
                "must be the root",
            ),
            (
                Box::new(|h| {
                    h["skeleton"]["names"].as_array_mut().unwrap().pop();
                }),
                "must agree",
            ),
            (
                Box::new(|h| h["skeleton"]["rest_joints"][3][1] = 1e39.into()),
                "header is not valid",
            ),
            (
                Box::new(|h| h["parts"]["part_joint"][2] = 23.into()),
                "part table",
            ),
            (
                Box::new(|h| {
                    h["options"].as_object_mut().unwrap().remove("union_k");
                }),
                "options.union_k is missing",
            ),
            (
                Box::new(|h| h["parts"]["groups"][1][0]["pair"] = 999.into()),
                "part table",
            ),
            (
                Box::new(|h| {
                    h["parts"]["joint_part"].as_array_mut().unwrap().pop();
                }),
                "joints",
            ),
            (
                Box::new(|h| h["options"]["union_k"] = 0.0.into()),
                "union_k",
            ),
            (
                Box::new(|h| h["options"]["union_k"] = (-5.0).into()),
                "union_k",
            ),
            (
                Box::new(|h| h["sdf_arch"]["softplus_beta"] = 0.0.into()),
                "softplus_beta",
            ),
            (
                Box::new(|h| h["sdf_arch"]["hidden"][0] = 100000.into()),
                "hidden[0]",
            ),
            (
                Box::new(|h| h["sdf_arch"]["skip_layers"][0] = 99.into()),
                "skip_layers",
            ),
            (
                Box::new(|h| h["projector_arch"]["input_dim"] = 0.into()),
                "input_dim",
            ),
            (
                Box::new(|h| h["pair_params"][0]["alpha"] = (-1.0).into()),
                "alpha",
            ),
            (
                Box::new(|h| h["tensors"][0]["shape"] = serde_json::json!([usize::MAX, 2, 2])),
                "overflows",
            ),
            (
                Box::new(|h| h["tensors"][1]["offset"] = 3.into()),
                "gap or overlap",
            ),
            (
                Box::new(|h| h["tensors"][0]["name"] = "sdf.0.bias".into()),
                "listed twice",
            ),
        ];
        for (i, (f, want)) in cases.into_iter().enumerate() {
            let e = err_of(&edited(f));
            assert!(e.contains(want), "case {i}: '{e}' lacks '{want}'");
        }
        // A non-finite weight is refused too.
        let bytes = encode(&random_model(76, 100.0), serde_json::Value::Null);
        let (h, mut w) = parts_of(&bytes);
        w[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(err_of(&assemble(2, &h, &w)).contains("non-finite"));
    }
}
