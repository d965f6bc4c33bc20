//! `aurora explore`: one self-contained HTML page of a run, to look at it member by member.
//!
//! The page (`page.html` and `page.js` beside this file) holds the run's data and a small program that draws it: the
//! ground-truth and latent scatters side by side, linked (hover and box selection), coloured
//! as the run's figures are (rank of the ground truth's distance from the origin) or by
//! fitness or curiosity; a slider over the archive's snapshots (`archives/g<G>.csv`, then
//! `archive.csv`); the curves of `metrics.csv` with the chosen generation marked; and, for a
//! clicked member, its genes, ground truth, descriptor, curiosity and fitness, its
//! trajectory (a built-in task's simulated again from the genes here, a caller's task's read
//! from the sensory data its run saved) overlaid with the reconstruction by the model in
//! force at that snapshot, and its nearest neighbours in the latent space.
//!
//! Everything is embedded: numbers as little-endian typed arrays in base64 (`f32` values,
//! `u16` trajectories quantised per channel, `u32` indices), the script as a classic
//! `<script>` with no library, no module and no request, so the file opens from `file://`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use base64::Engine;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use super::figure::rank_colours;
use super::run_dir::{numbered, numbered_files, Archive, Metric, Metrics, RunIdentity};
use crate::encoder::model::Model;
use crate::experiment::config::Config;
use crate::task::{Layout, SensoryShape, Task};
use crate::UsageError;

/// The page's template: styles, markup, and the places the script and the data go.
const TEMPLATE: &str = include_str!("page.html");
/// The page's program.
const SCRIPT: &str = include_str!("page.js");

/// A written page and what it holds, for the command's closing line.
pub struct Page {
    pub html: String,
    /// Rows over all snapshots (a member kept across snapshots counts in each).
    pub rows: usize,
    /// Distinct genotypes, each with one trajectory.
    pub genotypes: usize,
    pub snapshots: usize,
    /// The run's snapshots, of which the page shows `snapshots` ([`Snapshots`]).
    pub snapshots_in_run: usize,
    /// The generation of the last snapshot, and whether the run is still going (no
    /// `archive.csv` yet).
    pub last_generation: u64,
    pub in_progress: bool,
}

impl Page {
    /// One line for the terminal: what the page shows and its size.
    pub fn summary(&self) -> String {
        let state = if self.in_progress {
            format!(
                "a run in progress, latest snapshot generation {}",
                self.last_generation
            )
        } else {
            format!("complete at generation {}", self.last_generation)
        };
        let shown = match self.snapshots == self.snapshots_in_run {
            true => format!("{} snapshots", self.snapshots),
            false => format!(
                "{} of the run's {} snapshots, evenly spread (--snapshots chooses how many)",
                self.snapshots, self.snapshots_in_run
            ),
        };
        format!(
            "{shown} ({state}), {} archive rows, {} distinct genotypes; {:.1} MB, {:.0} bytes per row",
            self.rows,
            self.genotypes,
            self.html.len() as f64 / 1e6,
            self.html.len() as f64 / self.rows.max(1) as f64
        )
    }
}

/// The memory, in bytes, that the trajectories and reconstructions of a page of
/// [`Snapshots::Fit`] may take while it is built (`f64` values, before they are quantised
/// and compressed into the page). An image task holds thousands of values per member and
/// per reconstruction (the maze's top view, 7500), so all the snapshots of a 10 000-
/// generation maze run would need some 50 GB; a ballistic run's 100 values per member fit
/// many times over.
pub const MEMORY_BUDGET: usize = 2_000_000_000;

/// Which of a run's snapshots a page shows; the last is always among them, and the others
/// are spread evenly over the run's list (the first among them when two or more are shown).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Snapshots {
    /// Every snapshot.
    All,
    /// At most this many (at least 1).
    AtMost(usize),
    /// As many as keep the values the page is built from within [`MEMORY_BUDGET`]; the
    /// last alone where even it is over.
    Fit,
}

impl Snapshots {
    /// What `--snapshots K` (and Python's `snapshots=K`) asks: [`Snapshots::Fit`] when not
    /// given, every one for 0, else at most K.
    pub fn from_count(count: Option<usize>) -> Self {
        match count {
            None => Self::Fit,
            Some(0) => Self::All,
            Some(k) => Self::AtMost(k),
        }
    }
}

/// Writes the page of the run in `dir` to `out` (`DIR/explore.html` when `None`), showing
/// [`Snapshots::Fit`], atomically, refusing an existing file unless `force`; returns the
/// path and the page.
pub fn write(dir: &Path, out: Option<&Path>, force: bool) -> Result<(PathBuf, Page)> {
    write_showing(dir, out, force, Snapshots::Fit, &ProgressBar::hidden())
}

/// [`write()`] with the `snapshots` chosen, advancing `bar` ([`progress_bar`]) over the
/// members it simulates again and the reconstructions it computes.
pub fn write_showing(
    dir: &Path,
    out: Option<&Path>,
    force: bool,
    snapshots: Snapshots,
    bar: &ProgressBar,
) -> Result<(PathBuf, Page)> {
    let out = out.map_or_else(|| dir.join("explore.html"), Path::to_path_buf);
    crate::files::check_output(&out, force, &[])?;
    let page = explore_showing(dir, snapshots, bar);
    bar.finish_and_clear();
    let page = page?;
    crate::files::atomic_write(&out, page.html.as_bytes())?;
    Ok((out, page))
}

/// A bar on the terminal for [`write_showing`] (hidden when `quiet`) over what the page's
/// data costs, a built-in task's members simulated again and each snapshot's members
/// reconstructed, with the stage it is at and an ETA.
pub fn progress_bar(quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} | {msg} | ETA {eta}",
        )
        .expect("valid template"),
    );
    bar.set_message("reading the run");
    bar
}

/// Builds the page of the run in `dir` ([`Snapshots::Fit`] of its snapshots; in progress,
/// its latest snapshot is the last).
/// Reads `config.toml`, `metrics.csv`, `archives/g*.csv`, `archive.csv`,
/// `model-*.json` and, for a caller's task, the saved sensory files; simulates a built-in
/// task's members again for their trajectories. An error names the file and what is wrong.
pub fn explore(dir: &Path) -> Result<Page> {
    explore_showing(dir, Snapshots::Fit, &ProgressBar::hidden())
}

/// [`explore`] of the `snapshots` chosen, advancing `bar` as [`write_showing`] says.
fn explore_showing(dir: &Path, snapshots: Snapshots, bar: &ProgressBar) -> Result<Page> {
    if !dir.exists() {
        return Err(UsageError(format!("{} does not exist", dir.display())).into());
    }
    if !dir.is_dir() {
        return Err(UsageError(format!(
            "{} is a file; give the run directory that `aurora run --out` wrote",
            dir.display()
        ))
        .into());
    }
    if !dir.join("config.toml").is_file() {
        return Err(UsageError(format!(
            "{} is not a run directory (no config.toml); give the directory that `aurora run --out` wrote",
            dir.display()
        ))
        .into());
    }
    let id = RunIdentity::read(dir)?;
    let metrics_path = dir.join("metrics.csv");
    // A run writes metrics.csv every 100 generations: a young run may have none yet.
    let metrics = match metrics_path.exists() {
        true => Some(Metrics::read(dir)?),
        false => None,
    };
    let mut files: Vec<(u64, bool, PathBuf)> = numbered_files(&dir.join("archives"), "g")?
        .into_iter()
        .map(|(g, path)| (g, false, path))
        .collect();
    let final_archive = dir.join("archive.csv");
    let in_progress = !final_archive.exists();
    if !in_progress {
        let generation = metrics
            .as_ref()
            .map(Metrics::last_generation)
            .with_context(|| format!("cannot read {}", metrics_path.display()))?;
        files.push((generation, true, final_archive));
    }
    if files.is_empty() {
        return Err(UsageError(format!(
            "{} holds no archive yet (no archive.csv, no archives/g*.csv); wait for the run's first generation",
            dir.display()
        ))
        .into());
    }
    let models = numbered(dir, "model-", ".json")?;
    let (shape, task) = task_of(dir, &id)?;
    let in_run = files.len();
    let files = chosen(&files, snapshots, shape, &models)?;
    let snapshots: Vec<(u64, bool, Archive)> = files
        .iter()
        .map(|(g, last, path)| Ok((*g, *last, Archive::read(path, true)?)))
        .collect::<Result<_>>()?;
    let (genotypes, uids, sensory) = trajectories(
        dir,
        &files,
        &snapshots,
        shape,
        task.as_deref(),
        &models,
        bar,
    )?;
    let mut loaded: HashMap<u64, Model> = HashMap::new();
    let mut views = Vec::with_capacity(snapshots.len());
    let mut reconstructions = Vec::with_capacity(snapshots.len());
    for (((generation, last, archive), uid), path) in snapshots.iter().zip(&uids).zip(&files) {
        let model = match models.iter().rev().find(|(g, _)| g <= generation) {
            Some((g, path)) => {
                if !loaded.contains_key(g) {
                    loaded.insert(*g, Model::load(path)?);
                }
                Some((*g, &loaded[g]))
            }
            None => None,
        };
        if let Some((g, m)) = model {
            anyhow::ensure!(
                m.scaler.shape().len() == shape.len(),
                "{}: model-{g}.json reads trajectories of {} values, the task's have {}",
                dir.display(),
                m.scaler.shape().len(),
                shape.len()
            );
        }
        if model.is_some() {
            bar.set_message(format!(
                "reconstructing the members of {}",
                path.2.display()
            ));
        }
        let (view, reconstruction) = SnapshotData::of(
            *generation,
            *last,
            archive,
            uid,
            &sensory,
            model,
            shape,
            &path.2,
            bar,
        )?;
        views.push(view);
        reconstructions.push(reconstruction);
    }
    let gene_count = snapshots[0].2.genes.first().map_or(0, Vec::len);
    let axes = id.ground_truth_axes();
    let (x_range, y_range) = widened(&axes, &snapshots);
    let data = PageData {
        run: RunData {
            name: super::run::run_name(&id),
            task: id.task.clone(),
            variant: id.variant.clone(),
            encoder: id.encoder.clone(),
            seed: id.seed,
            in_progress,
            metrics_generation: metrics.as_ref().map(Metrics::last_generation),
            own_task: id.own_task.is_some(),
        },
        ground_truth: AxesData {
            labels: [axes.x_label.clone(), axes.y_label.clone()],
            x: x_range,
            y: y_range,
        },
        genes: Packed::f32(&genotypes.concat()),
        gene_count,
        sensory: SensoryData::of(shape),
        snapshots: views,
        metrics: metrics.as_ref().map(MetricsData::of).unwrap_or_default(),
        viridis: Packed(
            (0..256)
                .flat_map(|i| {
                    let c = colorous::VIRIDIS.eval_continuous(i as f64 / 255.0);
                    [c.r, c.g, c.b]
                })
                .collect(),
        ),
    };
    let bulk = BulkData {
        trajectories: Quantised::of(&sensory, shape),
        reconstructions,
    };
    let html = TEMPLATE
        .replacen("/*SCRIPT*/", SCRIPT, 1)
        .replacen("{\"DATA\":0}", &script_json(&data), 1)
        .replacen("{\"BULK\":0}", &script_json(&bulk), 1);
    Ok(Page {
        html,
        rows: snapshots.iter().map(|s| s.2.genes.len()).sum(),
        genotypes: genotypes.len(),
        snapshots: snapshots.len(),
        snapshots_in_run: in_run,
        last_generation: snapshots.last().expect("at least one snapshot").0,
        in_progress,
    })
}

/// The ground-truth view: the task's declared limits, widened to every snapshot's points (as
/// the figures widen them), so every member is drawn.
fn widened(
    axes: &super::figure::GroundTruthAxes,
    snapshots: &[(u64, bool, Archive)],
) -> ([f64; 2], [f64; 2]) {
    let mut x = [axes.x_range.start, axes.x_range.end];
    let mut y = [axes.y_range.start, axes.y_range.end];
    for p in snapshots.iter().flat_map(|s| &s.2.ground_truth) {
        if p[0].is_finite() && p[1].is_finite() {
            x = [x[0].min(p[0]), x[1].max(p[0])];
            y = [y[0].min(p[1]), y[1].max(p[1])];
        }
    }
    (x, y)
}

/// The run's trajectories' shape, and its task where it is a built-in one (a caller's
/// task's run saved its members' sensory data instead).
fn task_of(dir: &Path, id: &RunIdentity) -> Result<(SensoryShape, Option<Arc<dyn Task>>)> {
    if let Some(own) = &id.own_task {
        let shape = SensoryShape {
            steps: own.steps,
            channels: own.channels,
            layout: own.layout,
        };
        return Ok((shape, None));
    }
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let config =
        Config::parse(&text).map_err(|e| UsageError(format!("{}: {e}", path.display())))?;
    let task = config.task();
    Ok((task.sensory_shape(), Some(task)))
}

/// The `k` of `n` list positions a page shows: the last, and for two or more, positions
/// spread evenly from the first.
fn spread(n: usize, k: usize) -> Vec<usize> {
    match k {
        _ if k >= n => (0..n).collect(),
        0 | 1 => vec![n - 1],
        _ => (0..k)
            .map(|i| (i * (n - 1) + (k - 1) / 2) / (k - 1))
            .collect(),
    }
}

/// The snapshot files a page of `snapshots` shows. [`Snapshots::Fit`] bounds each file's
/// share of the memory from its rows (counted by lines): a trajectory of 8-byte values
/// per row, and as much again where a model reconstructs them (a member kept across
/// snapshots is one trajectory, so this bounds from above), and shows the most snapshots
/// whose sum is within [`MEMORY_BUDGET`].
fn chosen(
    files: &[(u64, bool, PathBuf)],
    snapshots: Snapshots,
    shape: SensoryShape,
    models: &[(u64, PathBuf)],
) -> Result<Vec<(u64, bool, PathBuf)>> {
    let n = files.len();
    let k = match snapshots {
        Snapshots::All => n,
        Snapshots::AtMost(k) => k,
        Snapshots::Fit => {
            let bytes = files
                .iter()
                .map(|(g, _, path)| {
                    let text = std::fs::read(path)
                        .with_context(|| format!("cannot read {}", path.display()))?;
                    let rows = text
                        .iter()
                        .filter(|&&b| b == b'\n')
                        .count()
                        .saturating_sub(1);
                    let copies = 1 + usize::from(models.iter().any(|(m, _)| m <= g));
                    Ok(rows * copies * shape.len() * std::mem::size_of::<f64>())
                })
                .collect::<Result<Vec<usize>>>()?;
            (1..=n)
                .rev()
                .find(|&k| spread(n, k).iter().map(|&i| bytes[i]).sum::<usize>() <= MEMORY_BUDGET)
                .unwrap_or(1)
        }
    };
    Ok(spread(n, k).into_iter().map(|i| files[i].clone()).collect())
}

/// The distinct genotypes (in order of first appearance), each snapshot row's genotype
/// index, and each genotype's trajectory: a built-in `task`'s simulated again from the
/// genes, a caller's task's read from the sensory data its run saved beside each archive.
#[allow(clippy::type_complexity)]
fn trajectories(
    dir: &Path,
    files: &[(u64, bool, PathBuf)],
    snapshots: &[(u64, bool, Archive)],
    shape: SensoryShape,
    task: Option<&dyn Task>,
    models: &[(u64, PathBuf)],
    bar: &ProgressBar,
) -> Result<(Vec<Vec<f64>>, Vec<Vec<u32>>, Vec<Vec<f64>>)> {
    let mut index: HashMap<Vec<u64>, u32> = HashMap::new();
    let mut genotypes: Vec<Vec<f64>> = Vec::new();
    // (snapshot, row) where each genotype first appears.
    let mut first: Vec<(usize, usize)> = Vec::new();
    let uids: Vec<Vec<u32>> = snapshots
        .iter()
        .enumerate()
        .map(|(s, (_, _, archive))| {
            archive
                .genes
                .iter()
                .enumerate()
                .map(|(row, genes)| {
                    let key: Vec<u64> = genes.iter().map(|g| g.to_bits()).collect();
                    *index.entry(key).or_insert_with(|| {
                        genotypes.push(genes.clone());
                        first.push((s, row));
                        (genotypes.len() - 1) as u32
                    })
                })
                .collect()
        })
        .collect();
    // The work ahead: the members to simulate again (a built-in task's), and the rows of
    // every snapshot with a model in force.
    let reconstructed: usize = snapshots
        .iter()
        .filter(|(g, _, _)| models.iter().any(|(m, _)| m <= g))
        .map(|(_, _, archive)| archive.genes.len())
        .sum();
    let simulated = if task.is_some() { genotypes.len() } else { 0 };
    bar.set_length((simulated + reconstructed) as u64);
    let sensory = match task {
        None => {
            let saved: Vec<Vec<Vec<f64>>> = files
                .iter()
                .zip(snapshots)
                .map(|((g, last, _), (_, _, archive))| {
                    let path = match last {
                        true => dir.join("sensory.csv"),
                        false => dir.join("archives").join(format!("g{g}-sensory.csv")),
                    };
                    if !path.exists() {
                        return Err(UsageError(format!(
                            "{} is missing: a run of a caller's task saves its members' sensory data beside each archive, and the page shows it",
                            path.display()
                        ))
                        .into());
                    }
                    let rows = super::analyse::saved_sensory(&path, archive.genes.len())?;
                    if let Some(row) = rows.iter().find(|r| r.len() != shape.len()) {
                        anyhow::bail!(
                            "{}: rows of {} values, the task's [own_task] declares {}",
                            path.display(),
                            row.len(),
                            shape.len()
                        );
                    }
                    Ok(rows)
                })
                .collect::<Result<_>>()?;
            first
                .iter()
                .map(|&(s, row)| saved[s][row].clone())
                .collect()
        }
        Some(task) => {
            bar.set_message(format!(
                "simulating the {} distinct members again",
                genotypes.len()
            ));
            genotypes
                .par_iter()
                .zip(&first)
                .map(|(genes, &(s, row))| {
                    let evaluation = task.evaluate(genes).with_context(|| {
                        format!(
                            "{}: line {} is a dead controller when simulated again; was this archive written with this config.toml?",
                            files[s].2.display(),
                            row + 2
                        )
                    })?;
                    bar.inc(1);
                    Ok(evaluation.sensory)
                })
                .collect::<Result<Vec<_>>>()?
        }
    };
    Ok((genotypes, uids, sensory))
}

/// `value` as JSON to sit inside a `<script>` element: `</` would end the element, and `<\/`
/// is the same JSON string.
fn script_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value)
        .expect("the page's data serialises")
        .replace("</", "<\\/")
}

/// The bulk of the page's data, which follows its program in the file so that the page is
/// drawn before the browser has read it: each distinct genotype's trajectory, and each
/// snapshot's reconstructions (none without a model).
#[derive(Serialize)]
struct BulkData {
    trajectories: Quantised,
    reconstructions: Vec<Option<Quantised>>,
}

/// Everything else the page's program reads (`DATA` in `page.js`).
#[derive(Serialize)]
struct PageData {
    run: RunData,
    ground_truth: AxesData,
    /// Distinct genotypes, `gene_count` genes each.
    genes: Packed,
    gene_count: usize,
    sensory: SensoryData,
    snapshots: Vec<SnapshotData>,
    metrics: Vec<MetricsData>,
    /// 256 RGB colours of the Viridis map, which the figures' fitness colouring uses.
    viridis: Packed,
}

#[derive(Serialize)]
struct RunData {
    name: String,
    task: String,
    variant: String,
    encoder: Option<String>,
    seed: i64,
    in_progress: bool,
    /// The last generation in `metrics.csv` (none before its first write).
    metrics_generation: Option<u64>,
    own_task: bool,
}

#[derive(Serialize)]
struct AxesData {
    labels: [String; 2],
    x: [f64; 2],
    y: [f64; 2],
}

#[derive(Serialize)]
struct SensoryData {
    steps: usize,
    channels: usize,
    /// `blocks`, `interleaved` or `image`.
    layout: &'static str,
    /// An image's size (0 otherwise).
    height: usize,
    width: usize,
}

impl SensoryData {
    fn of(shape: SensoryShape) -> Self {
        let (height, width) = shape.image_size().unwrap_or((0, 0));
        Self {
            steps: shape.steps,
            channels: shape.channels,
            layout: match shape.layout {
                Layout::Blocks => "blocks",
                Layout::Interleaved => "interleaved",
                Layout::Image { .. } => "image",
            },
            height,
            width,
        }
    }
}

/// One archive file: its members' values and colours, and the reconstructions of their
/// trajectories by the model in force then.
#[derive(Serialize)]
struct SnapshotData {
    generation: u64,
    /// `archive.csv` (the run's end).
    last: bool,
    file: String,
    size: usize,
    /// Each row's genotype (an index into the page's genes and trajectories).
    genotype: Packed,
    ground_truth: Packed,
    descriptor_dim: usize,
    descriptor: Packed,
    curiosity: Packed,
    fitness: Option<Packed>,
    /// The figures' rank colouring, RGB per row.
    rank_colour: Packed,
    /// The generation of the model in force (`model-<G>.json`, the latest at or before the
    /// snapshot), none for a variant without an encoder.
    model_generation: Option<u64>,
    /// Each reconstruction's RMSE in the model's scaled units.
    reconstruction_rmse: Option<Packed>,
}

impl SnapshotData {
    #[allow(clippy::too_many_arguments)]
    fn of(
        generation: u64,
        last: bool,
        archive: &Archive,
        genotype: &[u32],
        sensory: &[Vec<f64>],
        model: Option<(u64, &Model)>,
        shape: SensoryShape,
        path: &Path,
        bar: &ProgressBar,
    ) -> Result<(Self, Option<Quantised>)> {
        let (reconstruction, rmse) = match model {
            Some((_, model)) => {
                // Chunks in parallel; each result depends only on its own trajectory.
                let passes: Vec<(Vec<f64>, f64)> = genotype
                    .par_chunks(256)
                    .flat_map_iter(|chunk| {
                        let rows: Vec<&[f64]> = chunk
                            .iter()
                            .map(|&u| sensory[u as usize].as_slice())
                            .collect();
                        let passes = model.reconstruct_with_error(&rows);
                        bar.inc(chunk.len() as u64);
                        passes
                    })
                    .collect();
                let (rebuilt, errors): (Vec<Vec<f64>>, Vec<f64>) = passes.into_iter().unzip();
                (
                    Some(Quantised::of(&rebuilt, shape)),
                    Some(Packed::f32(&errors)),
                )
            }
            None => (None, None),
        };
        let gt: Vec<f64> = archive.ground_truth.iter().flatten().copied().collect();
        let snapshot = Self {
            generation,
            last,
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            size: archive.genes.len(),
            genotype: Packed::u32(genotype),
            ground_truth: Packed::f32(&gt),
            descriptor_dim: archive.descriptor_dim,
            descriptor: Packed::f32(&archive.latent),
            curiosity: Packed::f32(&archive.curiosity),
            fitness: archive.fitness.as_deref().map(Packed::f32),
            rank_colour: Packed(
                rank_colours(&archive.ground_truth)
                    .iter()
                    .flat_map(|c| [c.0, c.1, c.2])
                    .collect(),
            ),
            model_generation: model.map(|(g, _)| g),
            reconstruction_rmse: rmse,
        };
        Ok((snapshot, reconstruction))
    }
}

/// One `metrics.csv` column: the generations that recorded it and its values.
#[derive(Serialize)]
struct MetricsData {
    column: &'static str,
    label: &'static str,
    generation: Packed,
    value: Packed,
}

impl MetricsData {
    fn of(metrics: &Metrics) -> Vec<Self> {
        Metric::ALL
            .iter()
            .filter_map(|&m| {
                let series = metrics.series(m);
                (!series.is_empty()).then(|| Self {
                    column: m.column(),
                    label: m.label(),
                    generation: Packed::u32(
                        &series.iter().map(|&(g, _)| g as u32).collect::<Vec<_>>(),
                    ),
                    value: Packed::f32(&series.iter().map(|&(_, v)| v).collect::<Vec<_>>()),
                })
            })
            .collect()
    }
}

/// Numbers packed as little-endian bytes (`f32`, `u32`, `u16` or `u8`, as the field says),
/// serialised as one base64 string for the page to view as a typed array.
struct Packed(Vec<u8>);

impl Packed {
    fn f32(values: &[f64]) -> Self {
        Self(
            values
                .iter()
                .flat_map(|&v| (v as f32).to_le_bytes())
                .collect(),
        )
    }

    fn u32(values: &[u32]) -> Self {
        Self(values.iter().flat_map(|v| v.to_le_bytes()).collect())
    }
}

impl Serialize for Packed {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(&self.0))
    }
}

/// Trajectories of one shape as `u16`, each channel mapped linearly from its own range over
/// all of them (`lo`..`hi`) onto 0..=65535: a value is off by at most (hi − lo) / 131070,
/// far below what a panel of a few hundred pixels shows. Packed small for the page: each
/// trajectory's channels one after another, each as its steps' differences (mod 2^16) from
/// the step before (the first from 0); all low bytes, then all high bytes; compressed with
/// zlib (which the page's `DecompressionStream("deflate")` reads). Smooth trajectories
/// compress about fivefold so.
#[derive(Serialize)]
struct Quantised {
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// Values in all (trajectories × channels × steps).
    count: usize,
    deltas: Packed,
}

impl Quantised {
    fn of(trajectories: &[Vec<f64>], shape: SensoryShape) -> Self {
        let mut lo = vec![f64::INFINITY; shape.channels];
        let mut hi = vec![f64::NEG_INFINITY; shape.channels];
        for t in trajectories {
            for step in 0..shape.steps {
                for c in 0..shape.channels {
                    let v = t[shape.index(step, c)];
                    if v.is_finite() {
                        lo[c] = lo[c].min(v);
                        hi[c] = hi[c].max(v);
                    }
                }
            }
        }
        for c in 0..shape.channels {
            if lo[c] > hi[c] {
                (lo[c], hi[c]) = (0.0, 0.0);
            }
        }
        let count = trajectories.len() * shape.len();
        let mut planes = vec![0u8; 2 * count];
        let mut at = 0;
        for t in trajectories {
            for c in 0..shape.channels {
                let span = hi[c] - lo[c];
                let mut previous = 0u16;
                for step in 0..shape.steps {
                    let v = t[shape.index(step, c)];
                    let q = match span > 0.0 && v.is_finite() {
                        true => (((v - lo[c]) / span) * 65535.0).round() as u16,
                        false => 0,
                    };
                    let delta = q.wrapping_sub(previous);
                    previous = q;
                    planes[at] = delta as u8;
                    planes[count + at] = (delta >> 8) as u8;
                    at += 1;
                }
            }
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut z, &planes).expect("writing to memory cannot fail");
        Self {
            lo,
            hi,
            count,
            deltas: Packed(z.finish().expect("writing to memory cannot fail")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_keeps_the_ends_and_rounds_between() {
        assert_eq!(spread(46, 2), [0, 45]);
        assert_eq!(spread(10, 4), [0, 3, 6, 9]); // 0, 3, 6, 9 exactly
        assert_eq!(spread(5, 3), [0, 2, 4]);
        assert_eq!(spread(6, 3), [0, 3, 5]); // 2.5 rounds up
        assert_eq!(spread(7, 1), [6]);
        assert_eq!(spread(3, 5), [0, 1, 2]);
    }

    #[test]
    fn fit_keeps_the_most_snapshots_within_the_memory_budget() {
        let t = tempfile::tempdir().unwrap();
        // A maze top view (7500 values) per member: 60 000 bytes a row, or 120 000 with a
        // model; the budget of 2e9 holds 16 666 rows with a model.
        let shape = SensoryShape::image(50, 50, 3);
        let files: Vec<(u64, bool, PathBuf)> = [100usize, 10_000, 10_000, 10_000]
            .iter()
            .enumerate()
            .map(|(i, &rows)| {
                let path = t.path().join(format!("g{i}.csv"));
                std::fs::write(&path, "header\n".to_string() + &"1\n".repeat(rows)).unwrap();
                (i as u64, i == 3, path)
            })
            .collect();
        let generations = |models: &[(u64, PathBuf)]| -> Vec<u64> {
            chosen(&files, Snapshots::Fit, shape, models)
                .unwrap()
                .iter()
                .map(|f| f.0)
                .collect()
        };
        // With a model from generation 0: 100 + 10 000 rows (1.21e9) fit, 20 100 do not.
        assert_eq!(generations(&[(0, PathBuf::new())]), [0, 3]);
        // Without one, half as much a row: all four, 30 100 rows (1.806e9), fit.
        assert_eq!(generations(&[]), [0, 1, 2, 3]);
        // A model from generation 2 only: the first two cost 60 000 a row, the others
        // twice that: all four 0.606e9 + 2.4e9 are over; three (0, 2, 3) 2.406e9 over;
        // two (0, 3) 1.206e9 within.
        assert_eq!(generations(&[(2, PathBuf::new())]), [0, 3]);
    }
}
