//! Checks on output paths made before any heavy work: a report, mesh or
//! picture whose folder is missing or takes no file is refused at start,
//! naming the flag, not after minutes of meshing. The counterpart of
//! [`crate::input`]; used by the `unif` and `unif-eval` binaries. And
//! [`atomic_write`], the one way files that replace others are written
//! (manifests, previews, and every file of a training run's folder).

use std::fs::File;
use std::io::{self, Write};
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
    /// An output file path where something other than a regular file
    /// stands (a FIFO would block the write for good, a device or socket
    /// takes no file).
    #[error(
        "{flag} {path}: exists and is not a regular file (a FIFO, device or socket); give a file path"
    )]
    NotAFile {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
    },
    /// An output file that is one of the command's inputs: writing it
    /// would destroy what was read.
    #[error("{flag} {path}: is the same file as {input_flag} {input}, which it would overwrite")]
    IsAnInput {
        /// The command-line flag the path was given with.
        flag: &'static str,
        /// The path given.
        path: PathBuf,
        /// The flag (or argument name) of the input it is.
        input_flag: &'static str,
        /// The input's path as given.
        input: PathBuf,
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
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
        return Err(OutputError::NotAFile {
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

/// `path` (given as `flag`) is not the file of any of `inputs` (each with
/// its flag): the same file under another name or through a link counts.
/// A path that does not exist yet is no input.
pub fn check_not_an_input(
    path: &Path,
    flag: &'static str,
    inputs: &[(&'static str, &Path)],
) -> Result<(), OutputError> {
    for &(input_flag, input) in inputs {
        if same_file(path, input) {
            return Err(OutputError::IsAnInput {
                flag,
                path: path.into(),
                input_flag,
                input: input.into(),
            });
        }
    }
    Ok(())
}

/// Whether both paths exist and are one file (device and inode on Unix,
/// the canonical path elsewhere).
pub fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
    }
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

/// Removes the file `path`; one that is not there is not an error.
pub fn remove_file_if_present(path: &Path) -> io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Suffix of the temporary files of [`atomic_write`].
pub const TMP_SUFFIX: &str = ".tmp";

/// The temporary name of `path`: `<path>.tmp`.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(TMP_SUFFIX);
    PathBuf::from(s)
}

/// Writes `path` atomically from `body`: to [`temp_path`], flushed,
/// `fsync`ed, then renamed over the old file, so a reader sees the old file
/// or the whole new one. If any step fails (a full disk, a quota) the
/// temporary file is removed, the old file is untouched and the error is
/// returned.
pub fn atomic_write(
    path: &Path,
    body: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<()> {
    atomic_write_via(path, |p| File::create(p), body)
}

/// What [`atomic_write_via`] writes into: a file that can be synced.
pub trait SyncWrite: Write {
    /// Flushes the file's data to disk (`fsync`).
    fn sync(&mut self) -> io::Result<()>;
}

impl SyncWrite for File {
    fn sync(&mut self) -> io::Result<()> {
        self.sync_all()
    }
}

/// [`atomic_write`] with the temporary file opened by `create` (tests pass
/// a writer that fails like a full disk).
pub fn atomic_write_via<W: SyncWrite>(
    path: &Path,
    create: impl FnOnce(&Path) -> io::Result<W>,
    body: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = io::BufWriter::new(create(&tmp)?);
        body(&mut w)?;
        // Flush explicitly: BufWriter's drop ignores the error.
        w.flush()?;
        let mut f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        // Best effort (a training run removes its folder's temporaries on
        // its next start); the write error is what the caller must see.
        let _ = std::fs::remove_file(&tmp);
    }
    result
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
    fn atomic_write_replaces_whole_or_not_at_all() {
        let d = temp("replacing");
        let path = d.join("a.json");
        atomic_write(&path, |w| w.write_all(b"old")).unwrap();
        atomic_write(&path, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        // A write that fails half-way leaves the file as it was.
        let e = atomic_write(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("failed on purpose"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("failed on purpose"), "{e}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        // No temporary file is left, whatever happened.
        assert_eq!(crate::test_entries(&d), ["a.json"]);
        std::fs::remove_dir_all(&d).ok();
    }

    /// A FIFO as output blocked the write after all the work; an output
    /// that is an input (the manifest given again as the report) replaced it.
    #[test]
    fn fifos_and_inputs_are_refused_as_outputs() {
        let d = temp("fifo");
        let input = d.join("sequence.json");
        std::fs::write(&input, "{}").unwrap();
        let e = check_not_an_input(&input, "--out", &[("--manifest", &input)]).unwrap_err();
        assert!(matches!(e, OutputError::IsAnInput { .. }), "{e}");
        assert!(e.to_string().contains("--manifest"), "{e}");
        // The same file by another name.
        let other = d.join("sub/../sequence.json");
        std::fs::create_dir_all(d.join("sub")).unwrap();
        assert!(check_not_an_input(&other, "--out", &[("--manifest", &input)]).is_err());
        #[cfg(unix)]
        {
            let link = d.join("link.json");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink(&input, &link).unwrap();
            assert!(check_not_an_input(&link, "--out", &[("--manifest", &input)]).is_err());
        }
        // A new file or another file is fine.
        check_not_an_input(&d.join("report.json"), "--out", &[("--manifest", &input)]).unwrap();
        std::fs::write(d.join("b.json"), "{}").unwrap();
        check_not_an_input(&d.join("b.json"), "--out", &[("--manifest", &input)]).unwrap();
        #[cfg(target_os = "linux")]
        {
            let fifo = d.join("fo.ply");
            let _ = std::fs::remove_file(&fifo);
            let made = std::process::Command::new("mkfifo").arg(&fifo).status();
            assert!(made.is_ok_and(|s| s.success()), "mkfifo");
            let e = check_output_file(&fifo, "--out", &["ply"]).unwrap_err();
            assert!(matches!(e, OutputError::NotAFile { .. }), "{e}");
            assert!(e.to_string().contains("FIFO"), "{e}");
        }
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
