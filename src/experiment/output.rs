//! The files a run writes. Their names and CSV headers are a contract with users' scripts:
//! columns may be appended, never reordered or renamed.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};

use crate::archive::Individual;

/// Header of `metrics.csv`.
pub const METRICS_HEADER: &str = "generation,size,threshold,klc_x,klc_y,klc_mean,klc_joint,coverage,offspring_evaluated,added,replaced,rejected,seconds,rmse,dropped";

/// Shortest decimal form that parses back to the same `f64` (e.g. `0.1`, `1e-10`).
pub fn format_f64(v: f64) -> String {
    if v.is_finite() {
        ryu::Buffer::new().format_finite(v).to_string()
    } else if v.is_nan() {
        "NaN".into()
    } else if v > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a half-written file and a failed write leaves the old one intact.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().context("output path has no file name")?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.with_context(|| format!("cannot write {}", path.display()))
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GenerationRecord {
    pub generation: u64,
    pub size: usize,
    pub threshold: f64,
    pub klc_x: f64,
    pub klc_y: f64,
    pub klc_mean: f64,
    pub klc_joint: f64,
    pub coverage: f64,
    pub offspring_evaluated: usize,
    pub added: usize,
    pub replaced: usize,
    /// Rejected by the archive rule, dead throws included.
    pub rejected: usize,
    /// Wall-clock seconds since the run started (the one column that varies between
    /// otherwise identical runs).
    pub seconds: f64,
    /// Mean reconstruction RMSE of the live offspring (empty without an encoder).
    pub rmse: Option<f64>,
    /// Members dropped by a re-insertion after retraining (empty in other generations).
    pub dropped: Option<usize>,
}

impl GenerationRecord {
    pub fn csv_row(&self) -> String {
        let f = format_f64;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            self.generation,
            self.size,
            f(self.threshold),
            f(self.klc_x),
            f(self.klc_y),
            f(self.klc_mean),
            f(self.klc_joint),
            f(self.coverage),
            self.offspring_evaluated,
            self.added,
            self.replaced,
            self.rejected,
            f(self.seconds),
            self.rmse.map(f).unwrap_or_default(),
            self.dropped.map(|d| d.to_string()).unwrap_or_default(),
        )
    }
}

/// `training-<generation>.csv` of one training: `epoch,split,train_loss,validation_loss,
/// learning_rate,note`, the note saying on its last row why a training was abandoned.
pub fn training_csv(report: &crate::encoder::train::TrainingReport) -> String {
    let mut out = String::from("epoch,split,train_loss,validation_loss,learning_rate,note\n");
    let last = report.epochs.len().saturating_sub(1);
    for (i, e) in report.epochs.iter().enumerate() {
        let note = match &report.abandoned {
            Some(reason) if i == last => reason.replace(',', ";"),
            _ => String::new(),
        };
        out.push_str(&format!(
            "{},{},{},{},{},{}\n",
            e.epoch,
            e.split,
            format_f64(e.train_loss),
            format_f64(e.validation_loss),
            format_f64(e.learning_rate),
            note
        ));
    }
    out
}

/// `metrics.csv` for the rows so far.
pub fn metrics_csv(records: &[GenerationRecord]) -> String {
    let mut out = String::with_capacity(128 * (records.len() + 1));
    out.push_str(METRICS_HEADER);
    out.push('\n');
    for r in records {
        out.push_str(&r.csv_row());
    }
    out
}

/// `archive.csv`: `g0..g{n-1},gt0,gt1,bd0..bd{d-1},curiosity`, one row per member in slot
/// order.
pub fn archive_csv(members: &[Individual], genes: usize, descriptor_dim: usize) -> String {
    let mut cols: Vec<String> = (0..genes).map(|i| format!("g{i}")).collect();
    cols.extend(["gt0".to_string(), "gt1".to_string()]);
    cols.extend((0..descriptor_dim).map(|i| format!("bd{i}")));
    cols.push("curiosity".into());
    let mut out = cols.join(",");
    out.push('\n');
    for m in members {
        let values = m
            .genes
            .iter()
            .chain(&m.evaluation.ground_truth)
            .chain(&m.descriptor)
            .chain(std::iter::once(&m.curiosity));
        let row: Vec<String> = values.map(|&v| format_f64(v)).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip_in_shortest_form() {
        for v in [
            0.1,
            1e-10,
            -0.525_671_343_136_799_5,
            1.0 / 3.0,
            5e-324,
            1e300,
            0.0,
        ] {
            let s = format_f64(v);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
        assert_eq!(format_f64(0.1), "0.1");
        assert_eq!(format_f64(2.0), "2.0");
    }

    #[test]
    fn atomic_write_replaces_whole_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        // No temporary files are left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // A write into a missing folder fails and names the file.
        let err = atomic_write(&dir.path().join("no/such/b.csv"), b"x").unwrap_err();
        assert!(format!("{err:#}").contains("b.csv"));
    }
}
