//! The files of a run directory as a run writes them, whoever drives its search: `aurora
//! run` ([`super::run`]) or a caller evaluating a task of its own ([`RunDirectory`]), so
//! that `aurora plot`, `compare` and `analyse` read both alike.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use serde::Serialize;

use super::lock::RunLock;
use super::output::{metrics_csv, search_archive_csv, training_csv, GenerationRecord};
use crate::files::{atomic_write, format_f64};
use crate::search::{GenerationStats, Search, Settings, TrainingEvent};
use crate::task::{Layout, Task};

/// Generations between rewrites of `metrics.csv` during a run.
pub(crate) const METRICS_FLUSH_EVERY: u64 = 100;

/// The files a run writes as it goes: its metrics rows and log lines so far (also what a
/// checkpoint saves), and where they go.
pub(crate) struct RunFiles {
    pub dir: PathBuf,
    pub records: Vec<GenerationRecord>,
    pub log: Vec<String>,
    /// Whether the task has a fitness (the fitness columns).
    fitness: bool,
    /// Whether the archive's sensory data is saved beside it (a caller's task, which aurora
    /// cannot simulate again).
    sensory: bool,
}

impl RunFiles {
    pub fn new(
        dir: &Path,
        search: &Search,
        records: Vec<GenerationRecord>,
        log: Vec<String>,
    ) -> Self {
        Self {
            dir: dir.to_path_buf(),
            records,
            log,
            fitness: search.task().fitness_bounds().is_some(),
            sensory: false,
        }
    }

    /// Takes the search's trainings since the last call and writes each one's
    /// `training-<G>.csv`, `model-<G>.json` and lines of `log.txt` (also shown above the
    /// progress bar); returns them.
    pub fn trainings(
        &mut self,
        search: &mut Search,
        bar: &ProgressBar,
    ) -> Result<Vec<TrainingEvent>> {
        let trainings = search.take_trainings();
        for event in &trainings {
            self.training(event, bar)?;
        }
        Ok(trainings)
    }

    fn training(&mut self, event: &TrainingEvent, bar: &ProgressBar) -> Result<()> {
        let g = event.generation;
        atomic_write(
            &self.dir.join(format!("training-{g}.csv")),
            training_csv(&event.report).as_bytes(),
        )?;
        event
            .model
            .save(&self.dir.join(format!("model-{g}.json")))?;
        for line in event.lines() {
            bar.println(&line);
            self.log.push(line);
        }
        let mut text = self.log.join("\n");
        text.push('\n');
        atomic_write(&self.dir.join("log.txt"), text.as_bytes())
    }

    /// Records a generation `seconds` into the run: its metrics row, its trainings, the
    /// archive's snapshot at generation 0 and after a training, and `metrics.csv` every
    /// [`METRICS_FLUSH_EVERY`] generations or when `flush`. Returns the trainings.
    pub fn generation(
        &mut self,
        search: &mut Search,
        stats: &GenerationStats,
        seconds: f64,
        flush: bool,
        bar: &ProgressBar,
    ) -> Result<Vec<TrainingEvent>> {
        self.records.push(GenerationRecord::of(stats, seconds));
        let trainings = self.trainings(search, bar)?;
        if stats.generation == 0 || !trainings.is_empty() {
            self.snapshot(search, stats.generation)?;
        }
        if flush || search.generation.is_multiple_of(METRICS_FLUSH_EVERY) {
            self.write_metrics()?;
        }
        Ok(trainings)
    }

    /// `metrics.csv` of the rows so far.
    pub fn write_metrics(&self) -> Result<()> {
        atomic_write(
            &self.dir.join("metrics.csv"),
            metrics_csv(&self.records, self.fitness).as_bytes(),
        )
    }

    /// Saves the archive as it stands into `archives/g<generation>.csv` (for the figures),
    /// with its sensory data where the run keeps it.
    fn snapshot(&self, search: &Search, generation: u64) -> Result<()> {
        let folder = self.dir.join("archives");
        std::fs::create_dir_all(&folder)
            .with_context(|| format!("cannot create {}", folder.display()))?;
        if self.sensory {
            let path = folder.join(format!("g{generation}-sensory.csv"));
            atomic_write(&path, sensory_csv(search).as_bytes())?;
        }
        let csv = search_archive_csv(search);
        atomic_write(&folder.join(format!("g{generation}.csv")), csv.as_bytes())
    }

    /// The final `metrics.csv` and `archive.csv` (written last: the run is complete once it
    /// exists), after the archive's sensory data where the run keeps it.
    pub fn finish(&self, search: &Search) -> Result<()> {
        self.write_metrics()?;
        if self.sensory {
            atomic_write(
                &self.dir.join("sensory.csv"),
                sensory_csv(search).as_bytes(),
            )?;
        }
        atomic_write(
            &self.dir.join("archive.csv"),
            search_archive_csv(search).as_bytes(),
        )
    }
}

/// The archive's sensory data, one row per member in `archive.csv`'s order: columns
/// `s0..s{n-1}`, the values as the task flattens them (its `[own_task]` layout).
fn sensory_csv(search: &Search) -> String {
    let n = search.task().sensory_shape().len();
    let header: Vec<String> = (0..n).map(|i| format!("s{i}")).collect();
    let mut out = header.join(",");
    out.push('\n');
    for m in search.archive.members() {
        let row: Vec<String> = m
            .evaluation
            .sensory
            .iter()
            .map(|&v| format_f64(v))
            .collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// What `config.toml` says of a task of the caller's own (its `[own_task]` table), so that
/// the figures and comparisons can read its run without its simulator.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct OwnTask {
    pub genotype_len: usize,
    pub gene_bounds: [f64; 2],
    /// Sensory data: `steps` × `channels`, flattened in `layout` order.
    pub steps: usize,
    pub channels: usize,
    pub layout: Layout,
    /// The ground truth's labels, bounds and scatter limits, when the task declares one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<OwnGroundTruth>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fitness_bounds: Option<[f64; 2]>,
}

/// A caller's ground-truth declaration, as `config.toml` holds it.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct OwnGroundTruth {
    pub labels: [String; 2],
    pub bounds: [[f64; 2]; 2],
    pub view: [[f64; 2]; 2],
}

impl OwnTask {
    /// The declaration of `task`.
    pub fn of(task: &dyn Task) -> Self {
        let shape = task.sensory_shape();
        let (lo, hi) = task.gene_bounds();
        let pair = |(a, b): (f64, f64)| [a, b];
        Self {
            genotype_len: task.genotype_len(),
            gene_bounds: [lo, hi],
            steps: shape.steps,
            channels: shape.channels,
            layout: shape.layout,
            ground_truth: task.ground_truth().map(|g| OwnGroundTruth {
                labels: g.labels,
                bounds: g.bounds.map(pair),
                view: g.view.map(pair),
            }),
            fitness_bounds: task.fitness_bounds().map(|b| [b.min, b.max]),
        }
    }
}

/// `config.toml` of a caller's task's run: the task's key, the generations, the search's
/// settings at the top level (as `aurora run` writes them) and the `[own_task]` table.
#[derive(Serialize)]
struct OwnConfig<'a> {
    task: String,
    generations: u64,
    #[serde(flatten)]
    search: &'a Settings,
    own_task: OwnTask,
}

/// A run directory that a caller writes while driving a search of its own task with ask and
/// tell: the same files as `aurora run`'s (`config.toml`, `metrics.csv`, `archive.csv`,
/// `archives/`, `training-<G>.csv`, `model-<G>.json`, `log.txt`), plus the archive's
/// sensory data (`sensory.csv`, and `archives/g<G>-sensory.csv` beside each snapshot),
/// since aurora cannot simulate the task again. `aurora plot`, `compare` and `analyse
/// shuffle` read it; `config.toml`'s `[own_task]` table describes the task. It has no
/// checkpoints: save the search itself to continue it. One process writes it at a time.
pub struct RunDirectory {
    files: RunFiles,
    start: Instant,
    _lock: RunLock,
}

impl RunDirectory {
    /// Makes `dir` the run directory of `search`, a search of the caller's own task to run
    /// for `generations`, before its first batch is asked. Refuses a directory that holds
    /// files unless `force` (and even then one that holds no run), as `aurora run` does.
    pub fn create(dir: &Path, search: &Search, generations: u64, force: bool) -> Result<Self> {
        let lock = super::prepare_run_dir(dir, force)?;
        let config = OwnConfig {
            task: search.task().key(),
            generations,
            search: search.settings(),
            own_task: OwnTask::of(search.task().as_ref()),
        };
        let text = format!(
            "# aurora run of a task of the caller's own: its [own_task] table describes the task; aurora cannot run it again, a script with the task's simulator can.\n{}",
            toml::to_string(&config).context("the settings serialise")?
        );
        atomic_write(&dir.join("config.toml"), text.as_bytes())?;
        let mut files = RunFiles::new(dir, search, Vec::new(), Vec::new());
        files.sensory = true;
        Ok(Self {
            files,
            start: Instant::now(),
            _lock: lock,
        })
    }

    /// Records what the search did in the `tell` that returned `stats`: a generation's row,
    /// files and snapshot, or (for a batch before the first generation, `None`) its
    /// trainings. Returns the trainings, which it takes from the search.
    pub fn record(
        &mut self,
        search: &mut Search,
        stats: Option<&GenerationStats>,
    ) -> Result<Vec<TrainingEvent>> {
        let hidden = ProgressBar::hidden();
        match stats {
            Some(stats) => {
                let seconds = self.start.elapsed().as_secs_f64();
                self.files
                    .generation(search, stats, seconds, false, &hidden)
            }
            None => self.files.trainings(search, &hidden),
        }
    }

    /// The metrics rows so far.
    pub fn records(&self) -> &[GenerationRecord] {
        &self.files.records
    }

    /// Writes the final files and the figures; returns the directory. Refused before the
    /// first generation was recorded (a run directory has at least one metrics row).
    pub fn finish(self, search: &Search) -> Result<PathBuf> {
        if self.files.records.is_empty() {
            return Err(crate::UsageError(format!(
                "{} has no generation recorded yet: record the statistics of at least one tell of a generation before finishing it",
                self.files.dir.display()
            ))
            .into());
        }
        self.files.finish(search)?;
        crate::plot::draw_run(&self.files.dir)?;
        Ok(self.files.dir)
    }
}
