//! Reading numeric arrays from `.npz` / `.npy` files (through npyz) as f64
//! in C (row-major) order, whatever their stored dtype and order.

use std::io::Read;
use std::path::{Path, PathBuf};

use npyz::{NpyFile, Order};

use crate::error::DataError;
use crate::input::{limits, open_regular, read_bytes};

/// A dense array: shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Values in row-major order, converted to f64.
    pub data: Vec<f64>,
}

/// Converts to f64; `available` (the bytes of the whole `.npy`) bounds the
/// declared shape before anything of its size is allocated.
fn convert<R: std::io::Read>(
    npy: NpyFile<R>,
    path: &Path,
    name: &str,
    available: usize,
) -> Result<Array, DataError> {
    use npyz::{DType, TypeChar};
    let order = npy.order();
    let bad = |m: String| DataError::malformed(path, "npz", format!("array '{name}': {m}"));
    let unreadable = |e: std::io::Error| DataError::NpzArray {
        path: path.to_path_buf(),
        name: name.to_string(),
        source: e,
    };
    let shape: Vec<usize> = npy
        .shape()
        .iter()
        .map(|&s| usize::try_from(s).ok())
        .collect::<Option<_>>()
        .ok_or_else(|| bad(format!("shape {:?} does not fit in memory", npy.shape())))?;
    let DType::Plain(ts) = npy.dtype() else {
        return Err(bad("not a plain numeric array".into()));
    };
    let size = ts.size_field();
    let declared = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .and_then(|n| n.checked_mul(usize::try_from(size.max(1)).ok()?));
    match declared {
        Some(b) if b <= available => {}
        _ => {
            return Err(bad(format!(
                "shape {shape:?} of {size}-byte values needs more bytes than the {available} \
                 the array holds (truncated or a false shape)"
            )));
        }
    }
    let data: Vec<f64> = match (ts.type_char(), size) {
        (TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(unreadable)?,
        (TypeChar::Float, 4) => npy
            .into_vec::<f32>()
            .map_err(unreadable)?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Int, 8) => npy
            .into_vec::<i64>()
            .map_err(unreadable)?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Int, 4) => npy
            .into_vec::<i32>()
            .map_err(unreadable)?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Uint, 8) => npy
            .into_vec::<u64>()
            .map_err(unreadable)?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Uint, 4) => npy
            .into_vec::<u32>()
            .map_err(unreadable)?
            .into_iter()
            .map(f64::from)
            .collect(),
        (c, s) => return Err(bad(format!("unsupported dtype {c:?}{s}"))),
    };
    let count: usize = shape.iter().product();
    if data.len() != count {
        return Err(bad(format!(
            "{} values for shape {shape:?} (truncated?)",
            data.len()
        )));
    }
    let data = if order == Order::Fortran && shape.len() > 1 {
        fortran_to_c(&data, &shape)
    } else {
        data
    };
    Ok(Array { shape, data })
}

/// Reorders column-major data of `shape` into row-major.
fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let mut idx = vec![0usize; shape.len()];
    for (c_pos, o) in out.iter_mut().enumerate() {
        // c_pos → multi-index (row-major), then its column-major offset.
        let mut rem = c_pos;
        for d in (0..shape.len()).rev() {
            idx[d] = rem % shape[d];
            rem /= shape[d];
        }
        let mut f = 0;
        for d in (0..shape.len()).rev() {
            f = f * shape[d] + idx[d];
        }
        *o = data[f];
    }
    out
}

/// An opened `.npz` archive. Arrays are inflated into memory one at a time,
/// at most [`limits::MAX_NPZ_ARRAY_BYTES`] each, whatever sizes the archive
/// declares.
pub struct NpzFile<R = std::io::BufReader<std::fs::File>> {
    path: PathBuf,
    zip: zip::ZipArchive<R>,
}

/// Opens an npz archive (a regular file of at most
/// [`limits::MAX_NPZ_FILE_BYTES`]; errors name the file).
pub fn open_npz(path: &Path) -> Result<NpzFile, DataError> {
    let f = open_regular(path, limits::MAX_NPZ_FILE_BYTES, "npz file")?;
    let zip = zip::ZipArchive::new(std::io::BufReader::new(f))
        .map_err(|e| DataError::parse(path, "npz", e))?;
    Ok(NpzFile {
        path: path.to_path_buf(),
        zip,
    })
}

impl NpzFile<std::io::Cursor<Vec<u8>>> {
    /// An archive held in memory (`path` names it in errors).
    pub fn from_bytes(bytes: Vec<u8>, path: &Path) -> Result<Self, DataError> {
        let zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
            .map_err(|e| DataError::parse(path, "npz", e))?;
        Ok(Self {
            path: path.to_path_buf(),
            zip,
        })
    }
}

impl<R: std::io::Read + std::io::Seek> NpzFile<R> {
    /// Names of the arrays (`x.npy` entries, without `.npy`).
    pub fn array_names(&self) -> impl Iterator<Item = &str> {
        self.zip
            .file_names()
            .filter_map(npyz::npz::array_name_from_file_name)
    }

    /// Array `name`, or None when the archive has no such array.
    pub fn array(&mut self, name: &str) -> Result<Option<Array>, DataError> {
        let path = self.path.clone();
        let bad = |m: String| DataError::malformed(&path, "npz", format!("array '{name}': {m}"));
        let mut entry = match self
            .zip
            .by_name(&npyz::npz::file_name_from_array_name(name))
        {
            Ok(e) => e,
            Err(zip::result::ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(bad(e.to_string())),
        };
        let limit = limits::MAX_NPZ_ARRAY_BYTES;
        if entry.size() > limit {
            return Err(bad(format!(
                "inflates to {} bytes, more than the limit of {limit} bytes (see docs/limits.md)",
                entry.size()
            )));
        }
        let mut bytes = Vec::new();
        // The declared size may lie: stop reading at the limit.
        (&mut entry)
            .take(limit + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| bad(format!("cannot inflate: {e}")))?;
        if bytes.len() as u64 > limit {
            return Err(bad(format!(
                "inflates to more than the limit of {limit} bytes (see docs/limits.md)"
            )));
        }
        parse_npy(&bytes, &path, name).map(Some)
    }
}

/// Checks an npy header's own length field against the bytes present, so
/// that a header claiming 4 GB is refused before it is read.
fn check_npy_preheader(bytes: &[u8], path: &Path, name: &str) -> Result<(), DataError> {
    let bad = |m: String| DataError::malformed(path, "npz", format!("array '{name}': {m}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("not an .npy array (bad magic or too short)".into()));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(bad(format!("unsupported .npy version {v}"))),
    };
    if start + header_len > bytes.len() {
        return Err(bad(format!(
            "header of {header_len} bytes runs past the end of the array ({} bytes)",
            bytes.len()
        )));
    }
    Ok(())
}

fn parse_npy(bytes: &[u8], path: &Path, name: &str) -> Result<Array, DataError> {
    check_npy_preheader(bytes, path, name)?;
    let npy = NpyFile::new(bytes)
        .map_err(|e| DataError::malformed(path, "npz", format!("array '{name}': {e}")))?;
    convert(npy, path, name, bytes.len())
}

/// Reads array `name` from an npz archive.
pub fn read_npz_array(path: &Path, name: &str) -> Result<Array, DataError> {
    open_npz(path)?
        .array(name)?
        .ok_or_else(|| DataError::malformed(path, "npz", format!("has no array '{name}'")))
}

/// Reads a `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array, DataError> {
    let bytes = read_bytes(path, limits::MAX_NPZ_ARRAY_BYTES, "npy file")?;
    parse_npy(&bytes, path, "npy")
}

impl Array {
    /// Checks the shape (`None` = any length on that axis).
    pub fn expect_shape(
        &self,
        want: &[Option<usize>],
        path: &Path,
        name: &str,
    ) -> Result<(), DataError> {
        let ok = self.shape.len() == want.len()
            && self
                .shape
                .iter()
                .zip(want)
                .all(|(s, w)| w.is_none_or(|w| w == *s));
        if !ok {
            return Err(DataError::malformed(
                path,
                "npz",
                format!(
                    "array '{name}' has shape {:?}, expected {want:?}",
                    self.shape
                ),
            ));
        }
        if let Some(i) = self.data.iter().position(|x| !x.is_finite()) {
            return Err(DataError::malformed(
                path,
                "npz",
                format!("array '{name}' has a non-finite value at flat index {i}"),
            ));
        }
        Ok(())
    }
}

/// One array to write: name, shape, row-major values.
pub type NpzArray<'a> = (&'a str, Vec<u64>, Vec<f64>);

/// Writes an `.npz` archive of f64 arrays (creating the parent folder),
/// e.g. CAPE/AMASS-style pose files; the error names the file.
pub fn write_npz(path: &Path, arrays: &[NpzArray<'_>]) -> Result<(), DataError> {
    use npyz::WriterBuilder;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    let bad = |e: std::io::Error| DataError::io(path, e);
    let mut npz = npyz::npz::NpzWriter::create(path).map_err(bad)?;
    for (name, shape, data) in arrays {
        let expected: u64 = shape.iter().product();
        if expected != data.len() as u64 {
            return Err(DataError::invalid(
                path,
                format!(
                    "array '{name}': shape {shape:?} holds {expected} values, got {}",
                    data.len()
                ),
            ));
        }
        let mut w = npz
            .array::<f64>(name, zip::write::FileOptions::default())
            .map_err(bad)?
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .map_err(bad)?;
        w.extend(data.iter().copied()).map_err(bad)?;
        w.finish().map_err(bad)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_arrays_read_back_and_bad_shapes_are_refused() {
        let dir = crate::test_dir("npz-write");
        let path = dir.join("sub/poses.npz");
        let poses: Vec<f64> = (0..6).map(|i| i as f64 * 0.5).collect();
        write_npz(
            &path,
            &[
                ("pose", vec![2, 3], poses.clone()),
                ("transl", vec![3], vec![1.0, 2.0, 3.0]),
            ],
        )
        .unwrap();
        let back = read_npz_array(&path, "pose").unwrap();
        assert_eq!(back.shape, vec![2, 3]);
        assert_eq!(back.data, poses);
        assert_eq!(
            read_npz_array(&path, "transl").unwrap().data,
            vec![1.0, 2.0, 3.0]
        );
        let e = write_npz(&dir.join("bad.npz"), &[("pose", vec![2, 3], vec![0.0; 5])]).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("bad.npz") && msg.contains("6 values, got 5"),
            "{msg}"
        );
    }

    #[test]
    fn fortran_order_is_transposed() {
        // 2×3 matrix [[1,2,3],[4,5,6]] stored column-major: 1 4 2 5 3 6.
        assert_eq!(
            fortran_to_c(&[1., 4., 2., 5., 3., 6.], &[2, 3]),
            vec![1., 2., 3., 4., 5., 6.]
        );
    }
}
