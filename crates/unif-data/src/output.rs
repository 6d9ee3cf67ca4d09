//! Checks on output paths made before any heavy work: a report, mesh or
//! picture whose folder is missing or takes no file is refused at start,
//! naming the flag, not after minutes of meshing. The counterpart of
//! [`crate::input`]; used by the `unif` and `unif-eval` binaries.

use std::path::{Path, PathBuf};

/// A problem with an output path, found before anything is computed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The file's extension is not one the flag takes.
    #[error("{flag} {path}: unknown extension (use {allowed})")]
    Extension {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
        /// The extensions the flag takes (`.ply, .obj, ...`).
        allowed: String,
    },
    /// The folder the output would go in does not exist.
    #[error("{flag} {path}: the folder {dir} does not exist")]
    NoFolder {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
        /// The missing folder.
        dir: PathBuf,
    },
    /// Something that is not a folder stands where the output's folder should be.
    #[error("{flag} {path}: {dir} is not a folder")]
    NotAFolder {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
        /// The would-be folder.
        dir: PathBuf,
    },
    /// The folder cannot be created or a file cannot be created in it.
    #[error("{flag} {path}: cannot write in {dir}: {source}")]
    NotWritable {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
        /// The folder.
        dir: PathBuf,
        /// The OS error of the probe file or the creation.
        #[source]
        source: std::io::Error,
    },
    /// An output file path that is an existing folder.
    #[error("{flag} {path}: is a folder, not a file")]
    IsAFolder {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
    },
}

/// The lower-case extension of `path`, if any.
pub fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

/// `path` (given as `flag`) has one of `allowed` extensions (lower case,
/// without the dot), is not a folder, and its folder exists and takes a new
/// file (a probe file is created and removed).
pub fn check_output_file(
    path: &Path,
    flag: &'static str,
    allowed: &[&str],
) -> Result<(), OutputError> {
    if !extension(path).is_some_and(|e| allowed.contains(&e.as_str())) {
        return Err(OutputError::Extension {
            flag,
            path: path.into(),
            allowed: allowed
                .iter()
                .map(|e| format!(".{e}"))
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    if path.is_dir() {
        return Err(OutputError::IsAFolder {
            flag,
            path: path.into(),
        });
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    check_writable_folder(&dir, path, flag)
}

/// `dir` (given as `flag`) is created if missing (with its parents) and
/// takes a new file.
pub fn prepare_output_folder(dir: &Path, flag: &'static str) -> Result<(), OutputError> {
    if dir.exists() && !dir.is_dir() {
        return Err(OutputError::NotAFolder {
            flag,
            path: dir.into(),
            dir: dir.into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| OutputError::NotWritable {
        flag,
        path: dir.into(),
        dir: dir.into(),
        source,
    })?;
    check_writable_folder(dir, dir, flag)
}

fn check_writable_folder(dir: &Path, path: &Path, flag: &'static str) -> Result<(), OutputError> {
    if !dir.exists() {
        return Err(OutputError::NoFolder {
            flag,
            path: path.into(),
            dir: dir.into(),
        });
    }
    if !dir.is_dir() {
        return Err(OutputError::NotAFolder {
            flag,
            path: path.into(),
            dir: dir.into(),
        });
    }
    let probe = dir.join(format!(".unif-write-probe-{}", std::process::id()));
    let created = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe);
    match created {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(source) => Err(OutputError::NotWritable {
            flag,
            path: path.into(),
            dir: dir.into(),
            source,
        }),
    }
}

/// Writes `path` through `write` into a temporary file beside it, flushes
/// that to disk, then renames it over `path`: a reader sees the old file or
/// the whole new one, never a part, and a failed write leaves the old file
/// as it was (and no temporary file). The temporary name is unique to the
/// call, so threads writing the same path do not share one.
pub fn write_replacing<E: From<crate::error::DataError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let file = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = path.with_file_name(format!(".{file}.tmp-{}-{call}", std::process::id()));
    let io = |p: &Path, e| E::from(crate::error::DataError::io(p, e));
    let written = write(&tmp).and_then(|()| {
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| io(path, e))
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("unif-data-out-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn write_replacing_replaces_whole_or_not_at_all() {
        use crate::error::DataError;
        let d = temp("replacing");
        let path = d.join("a.json");
        let put = |text: &'static str| {
            move |tmp: &Path| std::fs::write(tmp, text).map_err(|e| DataError::io(tmp, e))
        };
        write_replacing(&path, put("old")).unwrap();
        write_replacing(&path, put("new")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        // A write that fails half-way leaves the file as it was.
        let e = write_replacing(&path, |tmp: &Path| {
            std::fs::write(tmp, "partial").map_err(|e| DataError::io(tmp, e))?;
            Err(DataError::invalid(tmp, "failed on purpose"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("failed on purpose"), "{e}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        // No temporary file is left, whatever happened.
        let names: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.json"]);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn extensions_folders_and_permissions_are_checked() {
        let d = temp("checks");
        check_output_file(&d.join("a.GLB"), "--out", &["glb"]).unwrap();
        let e = check_output_file(&d.join("a.stl"), "--out", &["ply", "obj", "glb"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "--out {}: unknown extension (use .ply, .obj, .glb)",
                d.join("a.stl").display()
            )
        );
        let missing = d.join("no/such/a.ply");
        let e = check_output_file(&missing, "--out", &["ply"]).unwrap_err();
        assert!(matches!(e, OutputError::NoFolder { .. }), "{e}");
        assert!(e.to_string().contains("does not exist"), "{e}");
        let file = d.join("plain");
        std::fs::write(&file, b"x").unwrap();
        let e = check_output_file(&file.join("a.ply"), "--out", &["ply"]).unwrap_err();
        assert!(matches!(e, OutputError::NotAFolder { .. }), "{e}");
        let e = prepare_output_folder(&file, "--out-dir").unwrap_err();
        assert!(matches!(e, OutputError::NotAFolder { .. }), "{e}");
        let sub = d.join("x.ply");
        std::fs::create_dir_all(&sub).unwrap();
        let e = check_output_file(&sub, "--out", &["ply"]).unwrap_err();
        assert!(matches!(e, OutputError::IsAFolder { .. }), "{e}");
        prepare_output_folder(&d.join("new/frames"), "--out-dir").unwrap();
        assert!(d.join("new/frames").is_dir());
        // No probe file is left behind.
        assert!(
            std::fs::read_dir(d.join("new/frames"))
                .unwrap()
                .next()
                .is_none()
        );
    }

    /// `/proc` takes no new files, not even from root (CI runs as root,
    /// which ignores permission bits).
    #[cfg(target_os = "linux")]
    #[test]
    fn folders_that_take_no_files_are_refused() {
        let e = check_output_file(Path::new("/proc/unif-test.ply"), "--out", &["ply"]).unwrap_err();
        assert!(matches!(e, OutputError::NotWritable { .. }), "{e}");
        assert!(
            e.to_string()
                .starts_with("--out /proc/unif-test.ply: cannot write in /proc"),
            "{e}"
        );
    }
}
