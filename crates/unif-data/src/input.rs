//! Opening input files safely: every reader of this crate (and of the
//! training and synthesis configs) goes through [`read_bytes`] /
//! [`read_text`] / [`open_regular`], which refuse anything that is not a
//! regular file (devices such as `/dev/zero`, FIFOs, sockets, directories,
//! and symlinks to any of them) and files larger than the reader's limit,
//! before reading a byte. The limits are listed in [`limits`] and in
//! `docs/limits.md`.

use std::io::Read;
use std::path::Path;

use crate::error::DataError;

/// Every size limit of the readers (bytes unless named otherwise). Inputs
/// above a limit are refused with an error naming the file and the field
/// before anything of that size is allocated.
pub mod limits {
    /// Scans and meshes (PLY, OBJ), whole file.
    pub const MAX_MESH_FILE_BYTES: u64 = 512 << 20;
    /// JSON/TOML documents: manifests, configs, joint maps.
    pub const MAX_DOCUMENT_BYTES: u64 = 64 << 20;
    /// Pose files (JSON) and BVH motions, whole file.
    pub const MAX_MOTION_FILE_BYTES: u64 = 256 << 20;
    /// `.npz` / `.npy` files, whole (compressed) file.
    pub const MAX_NPZ_FILE_BYTES: u64 = 512 << 20;
    /// One array of an `.npz` after inflating (header + data).
    pub const MAX_NPZ_ARRAY_BYTES: u64 = 256 << 20;
    /// Exported `.unif` models, whole file.
    pub const MAX_MODEL_FILE_BYTES: u64 = 256 << 20;
    /// BVH: nesting depth of `JOINT` blocks.
    pub const MAX_BVH_DEPTH: usize = 128;
    /// BVH: joints in the hierarchy.
    pub const MAX_BVH_JOINTS: usize = 1024;
    /// BVH: the `Frames:` count.
    pub const MAX_BVH_FRAMES: usize = 1_000_000;
    /// BVH: frames × channels (values held in memory).
    pub const MAX_BVH_VALUES: usize = 64 << 20;
    /// PLY: items of one element (u32 vertex indices).
    pub const MAX_PLY_ELEMENT_COUNT: usize = u32::MAX as usize;
    /// PLY: entries of one list property (vertices of one polygon).
    pub const MAX_PLY_LIST_LEN: usize = 1 << 16;
    /// Poses: largest axis-angle magnitude, radians (1e30 is not a pose).
    pub const MAX_ROTATION_RAD: f32 = 1.0e3;
    /// Poses: largest root translation component, metres.
    pub const MAX_TRANSLATION_M: f32 = 1.0e4;
    /// Scans and meshes: largest absolute vertex coordinate,
    /// metres, after the unit conversion (1e30 is not a person, and the
    /// losses would overflow without a word; a millimetre scan some
    /// loaders read as metres before they rescale it stays far below).
    pub const MAX_SCAN_COORDINATE_M: f32 = 1.0e6;
    /// Manifests: frames of one sequence.
    pub const MAX_SEQUENCE_FRAMES: usize = 1_000_000;
    /// Shortest frame duration, seconds (pose files, npz frame rates, BVH
    /// `Frame Time`, read and written): 10 000 frames a second.
    pub const MIN_FRAME_SECONDS: f32 = 1.0e-4;
    /// Longest frame duration, seconds: one hour.
    pub const MAX_FRAME_SECONDS: f32 = 3600.0;
    /// Whether `s` seconds is a usable frame duration: finite and in
    /// [`MIN_FRAME_SECONDS`, `MAX_FRAME_SECONDS`].
    pub fn frame_seconds_ok(s: f32) -> bool {
        (MIN_FRAME_SECONDS..=MAX_FRAME_SECONDS).contains(&s)
    }
}

/// What a path points to, in words, for errors.
fn kind_of(ft: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if ft.is_char_device() {
            return "a character device";
        }
        if ft.is_block_device() {
            return "a block device";
        }
        if ft.is_socket() {
            return "a socket";
        }
    }
    if ft.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

fn not_regular(path: &Path, ft: &std::fs::FileType) -> DataError {
    DataError::invalid(
        path,
        format!(
            "is {} (after following symlinks), not a regular file; refusing to read it",
            kind_of(ft)
        ),
    )
}

/// Checks, without opening it, that `path` (symlinks followed) is a regular
/// file; returns its size in bytes.
pub fn check_regular(path: &Path) -> Result<u64, DataError> {
    let meta = std::fs::metadata(path).map_err(|e| DataError::io(path, e))?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta.file_type()));
    }
    Ok(meta.len())
}

fn too_big(path: &Path, what: &str, size: u64, limit: u64) -> DataError {
    DataError::invalid(
        path,
        format!(
            "{what} of {size} bytes is larger than the limit of {limit} bytes \
             (see docs/limits.md)"
        ),
    )
}

/// Opens a regular file of at most `limit` bytes (`what` names the kind of
/// file in the error). A FIFO is refused before it is opened (opening one
/// would block).
pub fn open_regular(path: &Path, limit: u64, what: &str) -> Result<std::fs::File, DataError> {
    let size = check_regular(path)?;
    if size > limit {
        return Err(too_big(path, what, size, limit));
    }
    let f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    // The path may have been swapped between the check and the open.
    let meta = f.metadata().map_err(|e| DataError::io(path, e))?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta.file_type()));
    }
    if meta.len() > limit {
        return Err(too_big(path, what, meta.len(), limit));
    }
    Ok(f)
}

/// Reads a whole regular file of at most `limit` bytes.
pub fn read_bytes(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, DataError> {
    let f = open_regular(path, limit, what)?;
    let mut out = Vec::new();
    // A file that grows while being read stops at the limit.
    f.take(limit + 1)
        .read_to_end(&mut out)
        .map_err(|e| DataError::io(path, e))?;
    if out.len() as u64 > limit {
        return Err(too_big(path, what, out.len() as u64, limit));
    }
    Ok(out)
}

/// The `format` field of a JSON document (a sequence manifest, a pose
/// file, ...), read through these checks: at most the larger of the JSON
/// limits (`MAX_MOTION_FILE_BYTES`), since the reader the format picks
/// applies its own. `None` where the document has no string `format`.
pub fn json_format(path: &Path) -> Result<Option<String>, DataError> {
    let text = read_text(path, limits::MAX_MOTION_FILE_BYTES, "JSON document")?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| DataError::Parse {
        path: path.into(),
        format: "json",
        source: Box::new(e),
    })?;
    Ok(v.get("format").and_then(|f| f.as_str()).map(str::to_string))
}

/// Reads a whole regular UTF-8 text file of at most `limit` bytes.
pub fn read_text(path: &Path, limit: u64, what: &str) -> Result<String, DataError> {
    let bytes = read_bytes(path, limit, what)?;
    let mut text = String::from_utf8(bytes).map_err(|e| {
        DataError::invalid(
            path,
            format!(
                "{what} is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })?;
    // A byte-order mark (editors on Windows write one) is not content: the
    // JSON and BVH parsers would fail on it with an invisible character.
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A UTF-8 byte-order mark failed JSON ("expected value at line 1
    /// column 1") and BVH ("found '\u{feff}HIERARCHY'") while TOML took it.
    #[test]
    fn a_byte_order_mark_is_not_content() {
        let dir = crate::test_dir("input-bom");
        let path = dir.join("bom.json");
        std::fs::write(&path, "\u{feff}{\"a\": 1}").unwrap();
        let text = read_text(&path, 1000, "manifest").unwrap();
        assert_eq!(text, "{\"a\": 1}");
        assert_eq!(json_format(&path).unwrap(), None);
    }

    #[test]
    fn special_files_are_refused_before_reading() {
        let dir = crate::test_dir("input-special");
        let e = read_bytes(Path::new("/dev/zero"), 1 << 20, "scan")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/dev/zero") && e.contains("character device"),
            "{e}"
        );
        #[cfg(unix)]
        {
            let link = dir.join("zero.ply");
            std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
            let e = read_text(&link, 1 << 20, "scan").unwrap_err().to_string();
            assert!(
                e.contains("zero.ply") && e.contains("character device"),
                "{e}"
            );
            let fifo = dir.join("fifo.json");
            let ok = std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .is_ok_and(|s| s.success());
            if ok {
                let e = read_text(&fifo, 1 << 20, "manifest")
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("FIFO"), "{e}");
            } else {
                assert!(
                    std::env::var("CI").is_err(),
                    "mkfifo is needed for this test under CI"
                );
                eprintln!("mkfifo not available: FIFO case skipped");
            }
        }
        let e = read_text(&dir, 1 << 20, "manifest")
            .unwrap_err()
            .to_string();
        assert!(e.contains("directory"), "{e}");
        std::fs::write(dir.join("big.json"), vec![b' '; 2000]).unwrap();
        let e = read_text(&dir.join("big.json"), 1000, "manifest")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("big.json") && e.contains("2000 bytes") && e.contains("1000"),
            "{e}"
        );
        std::fs::write(dir.join("bin.json"), [b'{', 0xff, b'}']).unwrap();
        let e = read_text(&dir.join("bin.json"), 1000, "manifest")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not UTF-8") && e.contains("offset 1"), "{e}");
        assert_eq!(
            read_text(&dir.join("big.json"), 5000, "manifest")
                .unwrap()
                .len(),
            2000
        );
    }
}
