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

/// Data rows of an existing CSV log (lines after the header), 0 if absent.
fn existing_rows(path: &Path) -> std::io::Result<usize> {
    match std::fs::read(path) {
        Ok(b) => Ok(b
            .split(|&c| c == b'\n')
            .filter(|l| !l.is_empty())
            .count()
            .saturating_sub(1)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(0),
        Err(e) => Err(e),
    }
}

/// Where a longer log is kept when a shorter one replaces it:
/// `log-<rows>-rows.csv` beside it.
pub fn backup_path(path: &Path, rows: usize) -> PathBuf {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("log");
    path.with_file_name(format!("{stem}-{rows}-rows.csv"))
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
        unif_data::output::remove_file_if_present(&b)?;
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
    }
}
