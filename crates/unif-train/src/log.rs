//! Per-epoch training log (mean of every loss term over the epoch's steps).

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::losses::TERM_NAMES;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub lr: f64,
    /// Mean of each term in [`TERM_NAMES`] order.
    pub terms: Vec<f64>,
    /// Wall-clock seconds of the epoch.
    pub seconds: f64,
}

/// Writes the whole log as CSV (header + one row per epoch), atomically.
pub fn write_csv(path: &Path, rows: &[EpochLog]) -> std::io::Result<()> {
    let tmp = path.with_extension("csv.tmp");
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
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
    }
    std::fs::rename(tmp, path)
}
