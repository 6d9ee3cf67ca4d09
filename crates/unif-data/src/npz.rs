//! Reading numeric arrays from `.npz` / `.npy` files (through npyz) as f64
//! in C (row-major) order, whatever their stored dtype and order.

use std::path::Path;

use npyz::{NpyFile, Order};

use crate::error::DataError;

/// A dense array: shape and row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

fn convert<R: std::io::Read>(npy: NpyFile<R>, path: &Path, name: &str) -> Result<Array, DataError> {
    use npyz::{DType, TypeChar};
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let order = npy.order();
    let bad = |m: String| DataError::malformed(path, "npz", format!("array '{name}': {m}"));
    let DType::Plain(ts) = npy.dtype() else {
        return Err(bad("not a plain numeric array".into()));
    };
    let size = ts.size_field();
    let data: Vec<f64> = match (ts.type_char(), size) {
        (TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(|e| bad(e.to_string()))?,
        (TypeChar::Float, 4) => npy
            .into_vec::<f32>()
            .map_err(|e| bad(e.to_string()))?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Int, 8) => npy
            .into_vec::<i64>()
            .map_err(|e| bad(e.to_string()))?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Int, 4) => npy
            .into_vec::<i32>()
            .map_err(|e| bad(e.to_string()))?
            .into_iter()
            .map(f64::from)
            .collect(),
        (TypeChar::Uint, 8) => npy
            .into_vec::<u64>()
            .map_err(|e| bad(e.to_string()))?
            .into_iter()
            .map(|x| x as f64)
            .collect(),
        (TypeChar::Uint, 4) => npy
            .into_vec::<u32>()
            .map_err(|e| bad(e.to_string()))?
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

/// Opens an npz archive (error names the file).
pub fn open_npz(
    path: &Path,
) -> Result<npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>, DataError> {
    if !path.is_file() {
        return Err(DataError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        ));
    }
    npyz::npz::NpzArchive::open(path).map_err(|e| DataError::malformed(path, "npz", e.to_string()))
}

/// Reads array `name` from an npz archive.
pub fn read_npz_array(path: &Path, name: &str) -> Result<Array, DataError> {
    let mut npz = open_npz(path)?;
    let npy = npz
        .by_name(name)
        .map_err(|e| DataError::malformed(path, "npz", format!("array '{name}': {e}")))?
        .ok_or_else(|| DataError::malformed(path, "npz", format!("has no array '{name}'")))?;
    convert(npy, path, name)
}

/// Reads a `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let npy =
        NpyFile::new(&bytes[..]).map_err(|e| DataError::malformed(path, "npy", e.to_string()))?;
    convert(npy, path, "npy")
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
