//! The files a run writes. Their names and CSV headers are a contract with users' scripts:
//! columns may be appended, never reordered or renamed.

use crate::archive::Individual;
use crate::files::format_f64;
use crate::metrics::quality::{Diversity, Quality};

/// Header of `metrics.csv`, less the fitness columns.
pub const METRICS_HEADER: &str = "generation,size,threshold,klc_x,klc_y,klc_mean,klc_joint,coverage,offspring_evaluated,added,replaced,rejected,seconds,rmse,dropped,min_curiosity,grid_coverage,entropy,uniformity";

/// The last columns of `metrics.csv` for a task with a fitness (spec section 16).
pub const FITNESS_COLUMNS: &str =
    "max_fitness,mean_fitness,qd_score,grid_mean_fitness,grid_qd_score,grid_qd_score_norm";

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
    /// The lowest curiosity in the archive after the generation (the `thesis` wheel stalls
    /// until it is first negative, spec section 15).
    pub min_curiosity: f64,
    /// Grid coverage, entropy and uniformity of the ground truths (spec section 16).
    pub diversity: Option<Diversity>,
    /// The fitness metrics (a task with a fitness).
    pub quality: Option<Quality>,
}

impl GenerationRecord {
    /// The row, with the fitness columns when `fitness` (empty where a value is missing).
    pub fn csv_row(&self, fitness: bool) -> String {
        let f = format_f64;
        let opt = |v: Option<f64>| v.map(f).unwrap_or_default();
        let d = self.diversity.as_ref();
        let mut row = format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
            f(self.min_curiosity),
            opt(d.map(|d| d.grid_coverage)),
            opt(d.map(|d| d.entropy)),
            opt(d.map(|d| d.uniformity)),
        );
        if fitness {
            let q = self.quality.as_ref();
            let g = q.and_then(|q| q.grid.as_ref());
            let values = [
                q.map(|q| q.max_fitness),
                q.map(|q| q.mean_fitness),
                q.map(|q| q.qd_score),
                g.map(|g| g.mean_fitness),
                g.map(|g| g.qd_score),
                g.map(|g| g.qd_score_norm),
            ];
            for v in values {
                row.push(',');
                row.push_str(&opt(v));
            }
        }
        row.push('\n');
        row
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

/// `metrics.csv` for the rows so far, with the fitness columns when the task has a fitness.
pub fn metrics_csv(records: &[GenerationRecord], fitness: bool) -> String {
    let mut out = String::with_capacity(160 * (records.len() + 1));
    out.push_str(METRICS_HEADER);
    if fitness {
        out.push(',');
        out.push_str(FITNESS_COLUMNS);
    }
    out.push('\n');
    for r in records {
        out.push_str(&r.csv_row(fitness));
    }
    out
}

/// A search's archive as it stands, as `archive.csv`.
pub fn search_archive_csv(search: &crate::search::Search) -> String {
    let task = search.task();
    archive_csv(
        search.archive.members(),
        task.genotype_len(),
        search.archive.descriptor_dim(),
        task.fitness_bounds().is_some(),
    )
}

/// `archive.csv`: `g0..g{n-1},gt0,gt1,bd0..bd{d-1},curiosity`, and `fitness` last when the
/// task has one, one row per member in slot order.
pub fn archive_csv(
    members: &[Individual],
    genes: usize,
    descriptor_dim: usize,
    fitness: bool,
) -> String {
    let mut cols: Vec<String> = (0..genes).map(|i| format!("g{i}")).collect();
    cols.extend(["gt0".to_string(), "gt1".to_string()]);
    cols.extend((0..descriptor_dim).map(|i| format!("bd{i}")));
    cols.push("curiosity".into());
    if fitness {
        cols.push("fitness".into());
    }
    let mut out = cols.join(",");
    out.push('\n');
    for m in members {
        let values = m
            .genes
            .iter()
            .chain(&m.evaluation.ground_truth)
            .chain(&m.descriptor)
            .chain(std::iter::once(&m.curiosity));
        let mut row: Vec<String> = values.map(|&v| format_f64(v)).collect();
        if fitness {
            row.push(m.evaluation.fitness.map(format_f64).unwrap_or_default());
        }
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}
