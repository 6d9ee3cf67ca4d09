//! Per-epoch training log (mean of every loss term over the epoch's steps).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::losses::TERM_NAMES;
use crate::run_dir::atomic_write;

/// One epoch's line of the training log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// The epoch (0-based).
    pub epoch: usize,
    /// Learning rate used during the epoch.
    pub lr: f64,
    /// Mean of each term in [`TERM_NAMES`] order.
    pub terms: Vec<f64>,
    /// Wall-clock seconds of the epoch.
    pub seconds: f64,
}

/// Most bytes of a log this reads back: 64 MiB, about 300 000 epochs of
/// rows (the epoch limit is 10⁷, but no run logs that many by hand).
const MAX_LOG_BYTES: u64 = 64 << 20;

/// Data rows of an existing CSV log (lines after the header), 0 if absent.
/// Read through unif-data's input checks: a FIFO, a device or a folder in
/// its place is an error naming it, not a hang or gigabytes read.
pub fn existing_rows(path: &Path) -> std::io::Result<usize> {
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(0);
    }
    let b = unif_data::input::read_bytes(path, MAX_LOG_BYTES, "training log")
        .map_err(|e| std::io::Error::other(unif_core::report::error_report(&e)))?;
    Ok(b.split(|&c| c == b'\n')
        .filter(|l| !l.is_empty())
        .count()
        .saturating_sub(1))
}

/// Where a longer log is kept when a shorter one replaces it:
/// `log-<rows>-rows.csv` beside it, or `log-<rows>-rows-2.csv`, `-3`, …
/// when that name is taken (an earlier backup, or a file of the user's).
pub fn backup_path(path: &Path, rows: usize) -> PathBuf {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("log");
    let mut b = path.with_file_name(format!("{stem}-{rows}-rows.csv"));
    let mut k = 2;
    while std::fs::symlink_metadata(&b).is_ok() {
        b = path.with_file_name(format!("{stem}-{rows}-rows-{k}.csv"));
        k += 1;
    }
    b
}

/// Writes the whole log as CSV (header + one row per epoch), atomically
/// (a failed write leaves the old file). A log is never replaced by a
/// shorter one: when the file holds more rows than `rows` (a resume from an
/// earlier checkpoint, a `--fresh` start), the old file is first kept as
/// [`backup_path`]; returns that path then.
pub fn write_csv(path: &Path, rows: &[EpochLog]) -> std::io::Result<Option<PathBuf>> {
    let old = existing_rows(path)?;
    let mut backup = None;
    if old > rows.len() {
        // A hard link costs no space, and log.csv stays until the new one
        // is complete (a full disk then loses nothing).
        let b = backup_path(path, old);
        if std::fs::hard_link(path, &b).is_err() {
            std::fs::copy(path, &b)?;
        }
        backup = Some(b);
    }
    atomic_write(path, |f| {
        write!(f, "epoch,lr,seconds")?;
        for n in TERM_NAMES {
            write!(f, ",{n}")?;
        }
        writeln!(f)?;
        for r in rows {
            write!(f, "{},{:e},{:.3}", r.epoch, r.lr, r.seconds)?;
            for t in &r.terms {
                write!(f, ",{t:.6e}")?;
            }
            writeln!(f)?;
        }
        Ok(())
    })?;
    Ok(backup)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(n: usize) -> Vec<EpochLog> {
        (0..n)
            .map(|e| EpochLog {
                epoch: e,
                lr: 1e-3,
                terms: vec![0.5; TERM_NAMES.len()],
                seconds: 1.0,
            })
            .collect()
    }

    #[test]
    fn a_log_is_never_replaced_by_a_shorter_one() {
        let dir = crate::run_dir::tests::scratch("log-shorter");
        let path = dir.join("log.csv");
        assert_eq!(write_csv(&path, &rows(5)).unwrap(), None);
        assert_eq!(existing_rows(&path).unwrap(), 5);
        assert_eq!(write_csv(&path, &rows(6)).unwrap(), None);
        let long = std::fs::read(&path).unwrap();
        let b = write_csv(&path, &rows(2)).unwrap().unwrap();
        assert_eq!(b, dir.join("log-6-rows.csv"));
        assert_eq!(std::fs::read(&b).unwrap(), long);
        assert_eq!(existing_rows(&path).unwrap(), 2);
        // The name taken (by an earlier backup, or the user's file): the
        // next free one, nothing removed.
        std::fs::write(dir.join("log-5-rows.csv"), "mine").unwrap();
        write_csv(&path, &rows(5)).unwrap();
        let b = write_csv(&path, &rows(1)).unwrap().unwrap();
        assert_eq!(b, dir.join("log-5-rows-2.csv"));
        assert_eq!(
            std::fs::read_to_string(dir.join("log-5-rows.csv")).unwrap(),
            "mine"
        );
        assert_eq!(existing_rows(&b).unwrap(), 5);
        // Something that is not a file where the log goes: an error naming
        // it, not a read that never ends.
        let folder = dir.join("folder.csv");
        std::fs::create_dir_all(&folder).unwrap();
        let e = existing_rows(&folder).unwrap_err().to_string();
        assert!(e.contains("folder.csv"), "{e}");
    }
}
