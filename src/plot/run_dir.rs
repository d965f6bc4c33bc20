//! What the figures read from a run directory: the configuration's identity (variant,
//! encoder, seed), the per-generation metrics, archives and training logs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::table::Table;

/// The settings that name a run in titles and legends. Read from `config.toml` as plain
/// TOML rather than through [`crate::experiment::config::Config`], so a run written by
/// another version of aurora (other keys, other variants) still plots.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct RunIdentity {
    /// The task (`ballistic` when the file names none).
    pub task: String,
    pub variant: String,
    /// The learned encoder, for the variants that have one.
    pub encoder: Option<String>,
    pub seed: i64,
    /// The `[own_task]` table of a run of a caller's task.
    pub own_task: Option<crate::experiment::OwnTask>,
}

impl RunIdentity {
    pub(crate) fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("config.toml");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let table: toml::Table = text
            .parse()
            .with_context(|| format!("{}: not valid TOML", path.display()))?;
        let string = |key: &str| -> Result<Option<String>> {
            match table.get(key) {
                None => Ok(None),
                Some(toml::Value::String(s)) => Ok(Some(s.clone())),
                Some(_) => anyhow::bail!("{}: key {key} is not a string", path.display()),
            }
        };
        let variant = string("variant")?
            .with_context(|| format!("{}: missing key variant", path.display()))?;
        let seed = match table.get("seed") {
            Some(toml::Value::Integer(seed)) => *seed,
            Some(_) => anyhow::bail!("{}: key seed is not an integer", path.display()),
            None => anyhow::bail!("{}: missing key seed", path.display()),
        };
        let own_task = match table.get("own_task") {
            Some(t) => Some(
                t.clone()
                    .try_into()
                    .with_context(|| format!("{}: [own_task] is damaged", path.display()))?,
            ),
            None => None,
        };
        Ok(Self {
            task: string("task")?.unwrap_or_else(|| "ballistic".into()),
            variant,
            encoder: string("encoder")?,
            seed,
            own_task,
        })
    }

    /// The axes of the task's ground-truth scatters: a caller's task's declared ones, or a
    /// built-in task's.
    pub(crate) fn ground_truth_axes(&self) -> super::figure::GroundTruthAxes {
        let declared = self.own_task.as_ref().and_then(|t| t.ground_truth.as_ref());
        match declared {
            Some(g) => super::figure::GroundTruthAxes {
                x_label: g.labels[0].clone(),
                y_label: g.labels[1].clone(),
                x_range: g.view[0][0]..g.view[0][1],
                y_range: g.view[1][0]..g.view[1][1],
            },
            None => super::figure::GroundTruthAxes::of_named(&self.task),
        }
    }

    /// Whether the descriptor the archive searched is the ground truth itself, which makes a
    /// latent scatter a copy of the ground-truth one (spec section 3: only `handcoded`).
    pub(crate) fn searches_ground_truth(&self) -> bool {
        self.variant == "handcoded"
    }

    /// The variant and encoder, as legends and titles name a group of runs.
    pub(crate) fn group_label(&self) -> String {
        match &self.encoder {
            Some(encoder) => format!("{} ({encoder})", self.variant),
            None => self.variant.clone(),
        }
    }
}

/// The per-generation quantities that are plotted and summarised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Metric {
    Size,
    KlcX,
    KlcY,
    KlcMean,
    Coverage,
    /// Only for variants with an encoder; an empty cell or a missing column otherwise.
    Rmse,
    /// The quality-diversity metrics of spec section 16, recorded by later versions (the
    /// fitness ones only for a task with a fitness).
    GridCoverage,
    Entropy,
    Uniformity,
    MaxFitness,
    MeanFitness,
    QdScore,
    GridMeanFitness,
    GridQdScore,
}

impl Metric {
    pub(crate) const ALL: [Metric; 14] = [
        Metric::Size,
        Metric::KlcX,
        Metric::KlcY,
        Metric::KlcMean,
        Metric::Coverage,
        Metric::Rmse,
        Metric::GridCoverage,
        Metric::Entropy,
        Metric::Uniformity,
        Metric::MaxFitness,
        Metric::MeanFitness,
        Metric::QdScore,
        Metric::GridMeanFitness,
        Metric::GridQdScore,
    ];

    /// The metrics a summary gives after the settings column (appended later).
    pub(crate) const QUALITY_DIVERSITY: [Metric; 8] = [
        Metric::GridCoverage,
        Metric::Entropy,
        Metric::Uniformity,
        Metric::MaxFitness,
        Metric::MeanFitness,
        Metric::QdScore,
        Metric::GridMeanFitness,
        Metric::GridQdScore,
    ];

    /// The `metrics.csv` column; also the stem of the metric's figure files.
    pub(crate) fn column(self) -> &'static str {
        match self {
            Metric::Size => "size",
            Metric::KlcX => "klc_x",
            Metric::KlcY => "klc_y",
            Metric::KlcMean => "klc_mean",
            Metric::Coverage => "coverage",
            Metric::Rmse => "rmse",
            Metric::GridCoverage => "grid_coverage",
            Metric::Entropy => "entropy",
            Metric::Uniformity => "uniformity",
            Metric::MaxFitness => "max_fitness",
            Metric::MeanFitness => "mean_fitness",
            Metric::QdScore => "qd_score",
            Metric::GridMeanFitness => "grid_mean_fitness",
            Metric::GridQdScore => "grid_qd_score",
        }
    }

    /// Axis label, in the thesis's words (spec section 12).
    pub(crate) fn label(self) -> &'static str {
        match self {
            Metric::Size => "Repertoire size",
            Metric::KlcX => "KLC, x dimension",
            Metric::KlcY => "KLC, y dimension",
            Metric::KlcMean => "KLC, mean of x and y",
            Metric::Coverage => "Coverage of the reference cells",
            Metric::Rmse => "Reconstruction RMSE",
            Metric::GridCoverage => "Share of the ground-truth grid's cells occupied",
            Metric::Entropy => "Normalised entropy (10 x 10 grid)",
            Metric::Uniformity => "Uniformity, 1 - JSD (10 x 10 grid)",
            Metric::MaxFitness => "Maximum fitness",
            Metric::MeanFitness => "Mean fitness",
            Metric::QdScore => "QD-score, sum of (f - f_min)",
            Metric::GridMeanFitness => "Grid mean fitness",
            Metric::GridQdScore => "Grid QD-score",
        }
    }

    /// Whether every `metrics.csv` has it (the others may be missing or empty: the KLC
    /// and coverage cells of a search without a reference distribution are empty).
    fn required(self) -> bool {
        matches!(self, Metric::Size)
    }

    /// Whether every `metrics.csv` has its column (empty cells or not).
    fn always_a_column(self) -> bool {
        matches!(
            self,
            Metric::Size | Metric::KlcX | Metric::KlcY | Metric::KlcMean | Metric::Coverage
        )
    }
}

/// `metrics.csv`, one entry per row.
pub(crate) struct Metrics {
    pub generation: Vec<u64>,
    /// Indexed by `Metric as usize`; `None` where a cell is empty.
    values: Vec<Vec<Option<f64>>>,
    /// Wall-clock seconds since the run started.
    pub seconds: Vec<f64>,
}

impl Metrics {
    pub(crate) fn read(dir: &Path) -> Result<Self> {
        let table = Table::read(&dir.join("metrics.csv"))?;
        let path = table.path();
        anyhow::ensure!(table.len() > 0, "{}: no rows", path.display());
        let generation = table.counts("generation")?;
        if let Some(i) = generation.windows(2).position(|w| w[0] >= w[1]) {
            anyhow::bail!(
                "{}: generation {} follows generation {}; generations must increase",
                path.display(),
                generation[i + 1],
                generation[i]
            );
        }
        let values = Metric::ALL
            .iter()
            .map(|&m| {
                if m.required() {
                    Ok(table.numbers(m.column())?.into_iter().map(Some).collect())
                } else if m.always_a_column() || table.has(m.column()) {
                    table.optional_numbers(m.column())
                } else {
                    Ok(vec![None; table.len()])
                }
            })
            .collect::<Result<_>>()?;
        let seconds = table.numbers("seconds")?;
        Ok(Self {
            generation,
            values,
            seconds,
        })
    }

    /// (generation, value) for every row that recorded `metric`, in generation order.
    pub(crate) fn series(&self, metric: Metric) -> Vec<(u64, f64)> {
        self.generation
            .iter()
            .zip(&self.values[metric as usize])
            .filter_map(|(&g, v)| v.map(|v| (g, v)))
            .collect()
    }

    /// The value of `metric` in the final row, if recorded there.
    pub(crate) fn last(&self, metric: Metric) -> Option<f64> {
        *self.values[metric as usize]
            .last()
            .expect("at least one row")
    }

    pub(crate) fn last_generation(&self) -> u64 {
        *self.generation.last().expect("at least one row")
    }

    /// Wall-clock time of the whole run: the final row's `seconds`.
    pub(crate) fn wall_seconds(&self) -> f64 {
        *self.seconds.last().expect("at least one row")
    }
}

/// An archive file (`archive.csv` or a snapshot): genes, ground truth and, when asked for,
/// the first two descriptor dimensions of each member, in file order.
pub(crate) struct Archive {
    /// The genes `g0, g1, …` of each member.
    pub genes: Vec<Vec<f64>>,
    pub ground_truth: Vec<[f64; 2]>,
    /// Empty unless read with `with_descriptor`.
    pub descriptor: Vec<[f64; 2]>,
    /// Number of `bd` columns (the latent scatter shows the first two).
    pub descriptor_dim: usize,
    /// Every descriptor dimension, `descriptor_dim` per member; empty unless read with
    /// `with_descriptor`.
    pub latent: Vec<f64>,
    /// Each member's curiosity score (empty when the file has no `curiosity` column).
    pub curiosity: Vec<f64>,
    /// Each member's fitness, when the file has a `fitness` column.
    pub fitness: Option<Vec<f64>>,
}

impl Archive {
    pub(crate) fn read(path: &Path, with_descriptor: bool) -> Result<Self> {
        let table = Table::read(path)?;
        let pairs = |a: &str, b: &str| -> Result<Vec<[f64; 2]>> {
            let xs = table.numbers(a)?;
            let ys = table.numbers(b)?;
            Ok(xs.into_iter().zip(ys).map(|(x, y)| [x, y]).collect())
        };
        let descriptor_dim = (0..).take_while(|i| table.has(&format!("bd{i}"))).count();
        let gene_columns = (0..)
            .map(|i| format!("g{i}"))
            .take_while(|name| table.has(name))
            .map(|name| table.numbers(&name))
            .collect::<Result<Vec<_>>>()?;
        let genes = (0..table.len())
            .map(|row| gene_columns.iter().map(|column| column[row]).collect())
            .collect();
        let mut latent = Vec::new();
        if with_descriptor {
            let columns = (0..descriptor_dim)
                .map(|i| table.numbers(&format!("bd{i}")))
                .collect::<Result<Vec<_>>>()?;
            latent = (0..table.len())
                .flat_map(|row| columns.iter().map(move |column| column[row]))
                .collect();
        }
        Ok(Self {
            genes,
            ground_truth: pairs("gt0", "gt1")?,
            descriptor: if with_descriptor {
                pairs("bd0", "bd1")?
            } else {
                Vec::new()
            },
            descriptor_dim,
            latent,
            curiosity: if table.has("curiosity") {
                table.numbers("curiosity")?
            } else {
                Vec::new()
            },
            fitness: if table.has("fitness") {
                Some(table.numbers("fitness")?)
            } else {
                None
            },
        })
    }
}

/// One training's loss curves (`training-<generation>.csv`).
pub(crate) struct TrainingLog {
    pub epoch: Vec<u64>,
    pub train_loss: Vec<Option<f64>>,
    /// Empty cells where no validation split was held out.
    pub validation_loss: Vec<Option<f64>>,
}

impl TrainingLog {
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let table = Table::read(path)?;
        Ok(Self {
            epoch: table.counts("epoch")?,
            train_loss: table.optional_numbers("train_loss")?,
            validation_loss: table.optional_numbers("validation_loss")?,
        })
    }
}

/// The files `<prefix><generation>.csv` in `dir`, by increasing generation; none when `dir`
/// does not exist. Other names (such as the hidden temporary files of an atomic write in
/// progress) are not matched.
pub(crate) fn numbered_files(dir: &Path, prefix: &str) -> Result<Vec<(u64, PathBuf)>> {
    numbered(dir, prefix, ".csv")
}

/// [`numbered_files`] for any suffix, e.g. the `model-<generation>.json` files.
pub(crate) fn numbered(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<(u64, PathBuf)>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    let mut found = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot list {}", dir.display()))?;
        let name = entry.file_name();
        let generation = name
            .to_str()
            .and_then(|n| n.strip_prefix(prefix))
            .and_then(|n| n.strip_suffix(suffix))
            .filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(generation) = generation {
            found.push((generation, entry.path()));
        }
    }
    found.sort();
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_tolerate_appended_columns_and_empty_rmse() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("metrics.csv"),
            "generation,size,threshold,klc_x,klc_y,klc_mean,klc_joint,coverage,offspring_evaluated,added,replaced,rejected,seconds,rmse,later\n\
             0,5,0.1,1,3,2,9,0.5,10,5,0,5,0.25,,a\n\
             1,7,0.1,1,2,1.5,8,0.6,10,2,0,8,0.5,0.125,b\n",
        )
        .unwrap();
        let m = Metrics::read(dir.path()).unwrap();
        assert_eq!(m.series(Metric::Size), vec![(0, 5.0), (1, 7.0)]);
        assert_eq!(m.series(Metric::KlcMean), vec![(0, 2.0), (1, 1.5)]);
        assert_eq!(m.series(Metric::Rmse), vec![(1, 0.125)]);
        assert_eq!(m.last(Metric::Rmse), Some(0.125));
        assert_eq!((m.last_generation(), m.wall_seconds()), (1, 0.5));
    }

    #[test]
    fn metrics_without_rmse_column_have_no_rmse() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("metrics.csv"),
            "generation,size,klc_x,klc_y,klc_mean,coverage,seconds\n3,5,1,3,2,0.5,1\n",
        )
        .unwrap();
        let m = Metrics::read(dir.path()).unwrap();
        assert!(m.series(Metric::Rmse).is_empty());
        assert_eq!(m.last(Metric::Rmse), None);
    }

    #[test]
    fn generations_must_increase() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("metrics.csv"),
            "generation,size,klc_x,klc_y,klc_mean,coverage,seconds\n1,5,1,3,2,0.5,1\n1,5,1,3,2,0.5,1\n",
        )
        .unwrap();
        let e = Metrics::read(dir.path()).err().unwrap().to_string();
        assert!(
            e.contains("metrics.csv: generation 1 follows generation 1"),
            "{e}"
        );
    }

    #[test]
    fn identity_comes_from_plain_toml() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("config.toml");
        std::fs::write(
            &config,
            "variant = \"incremental\"\nseed = 4\nencoder = \"lstm\"\nfuture_key = 1\n",
        )
        .unwrap();
        let id = RunIdentity::read(dir.path()).unwrap();
        assert_eq!(id.group_label(), "incremental (lstm)");
        assert_eq!(id.seed, 4);
        assert_eq!(id.task, "ballistic");
        assert!(!id.searches_ground_truth());
        std::fs::write(&config, "variant = \"handcoded\"\n").unwrap();
        let e = RunIdentity::read(dir.path()).err().unwrap().to_string();
        assert!(e.ends_with("config.toml: missing key seed"), "{e}");
    }

    #[test]
    fn numbered_files_ignore_other_names() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "g10.csv",
            "g2.csv",
            ".g3.csv.tmp-1",
            "gx.csv",
            "g.csv",
            "g4.txt",
        ] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        let found = numbered_files(dir.path(), "g").unwrap();
        let generations: Vec<u64> = found.iter().map(|(g, _)| *g).collect();
        assert_eq!(generations, vec![2, 10]);
        assert!(numbered_files(&dir.path().join("absent"), "g")
            .unwrap()
            .is_empty());
    }
}
