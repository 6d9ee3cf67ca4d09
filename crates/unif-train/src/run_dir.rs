//! The run folder: an exclusive lock (one training run per folder), removal
//! of temporary files a killed run left, and atomic writes that never lose
//! the file they replace.
//!
//! Every file of the run folder is written by [`atomic_write`]: to
//! `<name>.tmp`, flushed, `fsync`ed, then renamed over the old file. If any
//! step fails (a full disk, a quota) the temporary file is removed and the
//! old file is untouched, and the error is returned.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Name of the lock file inside the run folder.
pub const LOCK_FILE: &str = "run.lock";
// The atomic write is unif-data's (the data crates write their manifests
// and previews the same way); the run folder removes its temporaries.
pub use unif_data::output::{SyncWrite, TMP_SUFFIX, atomic_write, atomic_write_via, temp_path};

/// Why a run folder could not be prepared or locked.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// Creating, locking or cleaning the folder failed.
    #[error("run folder {dir}: {source}")]
    Io {
        /// The run folder.
        dir: PathBuf,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// Another live process holds the folder's lock.
    #[error(
        "run folder {dir} is in use by another training run (process {holder}); \
         wait for it to finish or use another run.out_dir"
    )]
    Locked {
        /// The run folder.
        dir: PathBuf,
        /// What the lock file says of its holder (its PID).
        holder: String,
    },
}

/// An exclusive lock on a run folder, held until dropped (or the process
/// dies: the operating system releases it, so a lock file left by a killed
/// run is not stale — the next run simply takes it).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    /// The lock file.
    pub path: PathBuf,
}

impl RunLock {
    /// Takes the lock of `dir` (creating the folder), or says which process
    /// holds it. The lock file holds the holder's PID.
    pub fn acquire(dir: &Path) -> Result<Self, RunDirError> {
        let io = |source| RunDirError::Io {
            dir: dir.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|source| RunDirError::Io {
                dir: path.clone(),
                source,
            })?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&path)
                    .ok()
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .unwrap_or_else(|| "unknown".into());
                return Err(RunDirError::Locked {
                    dir: dir.to_path_buf(),
                    holder,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        // Ours now: replace whatever PID a dead holder left.
        file.set_len(0).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.sync_all().map_err(io)?;
        Ok(Self { _file: file, path })
    }
}

/// Removes the temporaries ([`temp_path`]) of `outputs`, the files a run
/// writes atomically into `dir`, that a killed or failed run left; returns
/// their paths. Other files, a user's own `*.tmp` among them, stay. Call it
/// while holding the [`RunLock`].
pub fn remove_stale_temp_files(dir: &Path, outputs: &[&Path]) -> Result<Vec<PathBuf>, RunDirError> {
    let io = |source| RunDirError::Io {
        dir: dir.to_path_buf(),
        source,
    };
    let mut removed = Vec::new();
    for out in outputs {
        let tmp = temp_path(out);
        match std::fs::symlink_metadata(&tmp) {
            Ok(m) if m.is_file() => {
                std::fs::remove_file(&tmp).map_err(io)?;
                removed.push(tmp);
            }
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(e)),
        }
    }
    removed.sort();
    Ok(removed)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A file that fails with "no space left" after `room` bytes, like a
    /// full disk (the bytes before go to a real file, so a bug that renamed
    /// it anyway would be seen).
    pub(crate) struct FullDisk {
        pub file: File,
        pub room: usize,
    }

    impl Write for FullDisk {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.room == 0 {
                return Err(io::Error::from_raw_os_error(28)); // ENOSPC
            }
            let n = buf.len().min(self.room);
            self.room -= n;
            self.file.write(&buf[..n])
        }
        fn flush(&mut self) -> io::Result<()> {
            self.file.flush()
        }
    }

    impl SyncWrite for FullDisk {
        fn sync(&mut self) -> io::Result<()> {
            self.file.sync_all()
        }
    }

    pub(crate) fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir()
            .join(format!("unif-run-dir-{}", std::process::id()))
            .join(name);
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_full_disk_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = scratch("full-disk");
        let path = dir.join("log.csv");
        std::fs::write(&path, b"the old content\n").unwrap();
        for room in [0, 3, 8191, 8192, 20000] {
            let e = atomic_write_via(
                &path,
                |p| {
                    Ok(FullDisk {
                        file: File::create(p)?,
                        room,
                    })
                },
                |w| w.write_all(&vec![b'x'; 30000]),
            )
            .unwrap_err();
            assert_eq!(e.raw_os_error(), Some(28), "room {room}: {e}");
            assert_eq!(std::fs::read(&path).unwrap(), b"the old content\n");
            assert!(!temp_path(&path).exists(), "room {room}: temporary left");
        }
        atomic_write(&path, |w| w.write_all(b"new\n")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new\n");
        assert!(!temp_path(&path).exists());
    }

    #[test]
    fn the_lock_is_exclusive_names_the_holder_and_survives_a_dead_holder() {
        let dir = scratch("lock");
        // A lock file left by a dead process (a PID that is not running).
        std::fs::write(dir.join(LOCK_FILE), "4000000000\n").unwrap();
        let lock = RunLock::acquire(&dir).unwrap();
        let me = std::process::id().to_string();
        assert_eq!(
            std::fs::read_to_string(&lock.path).unwrap().trim(),
            me.as_str()
        );
        // flock locks belong to the open file: a second open in this
        // process conflicts like another process would.
        let e = RunLock::acquire(&dir).unwrap_err().to_string();
        assert!(e.contains("in use") && e.contains(&me), "{e}");
        drop(lock);
        RunLock::acquire(&dir).unwrap();
    }

    #[test]
    fn stale_temporaries_are_removed() {
        let dir = scratch("stale");
        for n in [
            "checkpoint.ckpt.tmp",
            "log.csv.tmp",
            "keep.csv",
            "thesis.tmp",
        ] {
            std::fs::write(dir.join(n), b"x").unwrap();
        }
        let (ckpt, log, model) = (
            dir.join("checkpoint.ckpt"),
            dir.join("log.csv"),
            dir.join("a.unif"),
        );
        let removed = remove_stale_temp_files(&dir, &[&ckpt, &log, &model]).unwrap();
        assert_eq!(removed, vec![temp_path(&ckpt), temp_path(&log)]);
        assert!(dir.join("keep.csv").exists());
        // A user's own temporary is not the run's to remove.
        assert!(dir.join("thesis.tmp").exists());
        assert!(!dir.join("log.csv.tmp").exists());
    }
}
