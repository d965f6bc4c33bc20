//! The experiment runner: configuration and presets, the run directory and its files, and
//! the benchmark.

pub mod bench;
pub mod config;
pub mod output;
pub mod slurm;
pub mod sweep;

pub mod checkpoint;
pub mod lock;

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::metrics::{reference, GroundTruthHistogram};
use crate::search::{GenerationStats, Search, TrainingEvent};
use crate::UsageError;
use checkpoint::Checkpoint;
use config::Config;
use lock::{RunLock, LOCK_FILE};
use output::{archive_csv, atomic_write, metrics_csv, training_csv, GenerationRecord};

/// How a run is carried out (none of it changes the results).
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The run directory; `None` makes a new one under `runs/`.
    pub out: Option<PathBuf>,
    /// Replace an existing run directory.
    pub force: bool,
    /// No progress bar or summary.
    pub quiet: bool,
    /// Worker threads for evaluation; 0 means one per core.
    pub threads: usize,
    /// Generations between checkpoints; 0 disables them.
    pub checkpoint_every: u64,
    /// Keep the checkpoints of a completed run (they are removed by default).
    pub keep_checkpoints: bool,
    /// Draw the run's figures into `DIR/figures/` when it completes.
    pub figures: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            out: None,
            force: false,
            quiet: false,
            threads: 0,
            checkpoint_every: 100,
            keep_checkpoints: false,
            figures: true,
        }
    }
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub last: GenerationRecord,
}

/// Set by Ctrl-C or SIGTERM: runs stop after the current generation, with a checkpoint.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Routes SIGINT and SIGTERM to [`STOP`]; a second signal ends the process at once.
pub fn install_interrupt_handler() -> Result<()> {
    // ctrlc runs this on a thread of its own, so printing here is safe.
    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping after the current generation (a training may take a while); press Ctrl-C again to quit at once");
    })
    .context("cannot install the Ctrl-C handler")
}

/// A run stopped by a signal after saving its state.
#[derive(Debug, thiserror::Error)]
#[error("interrupted after generation {generation}; the run is saved: continue it with `aurora resume {dir}`")]
pub struct Interrupted {
    pub dir: String,
    pub generation: u64,
}

/// Generations between rewrites of `metrics.csv` during a run.
const METRICS_FLUSH_EVERY: u64 = 100;

/// The default run directory: `runs/<variant>-<preset>-s<seed>-<time>`.
pub fn default_run_dir(config: &Config) -> PathBuf {
    let name = format!(
        "{}-{}-s{}-{}",
        enum_name(&config.variant),
        enum_name(&config.preset),
        config.seed,
        chrono::Local::now().format("%Y%m%d-%H%M%S")
    );
    let base = Path::new("runs").join(&name);
    let mut dir = base.clone();
    let mut n = 2;
    while dir.exists() {
        dir = PathBuf::from(format!("{}-{n}", base.display()));
        n += 1;
    }
    dir
}

/// The serialised name of a config enum value.
pub fn enum_name<T: serde::Serialize>(v: &T) -> String {
    toml::Value::try_from(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// Makes `dir` ready to hold a new run and locks it, refusing to touch existing results
/// unless `force` is given, and even then only a directory that holds a run and that no live
/// process is writing.
fn prepare_run_dir(dir: &Path, force: bool) -> Result<RunLock> {
    let mut holds_files = false;
    if dir.exists() {
        anyhow::ensure!(
            dir.is_dir(),
            UsageError(format!(
                "--out {} is a file, not a directory",
                dir.display()
            ))
        );
        // A lock file alone is what a run killed before writing its config leaves.
        holds_files = entries_but_lock(dir)?.next().is_some();
        if holds_files {
            if !force {
                return Err(UsageError(format!(
                    "run directory {} already exists; pass --force to overwrite it or choose another --out",
                    dir.display()
                ))
                .into());
            }
            if !dir.join("config.toml").exists() {
                return Err(UsageError(format!(
                    "{} is not empty and holds no config.toml, so it is not a run directory; refusing to overwrite it",
                    dir.display()
                ))
                .into());
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock = RunLock::acquire(dir)?;
    if holds_files {
        // The lock file stays: removing it would let a later process lock a new file
        // while this one still holds the old.
        for entry in entries_but_lock(dir)? {
            let path = entry.path();
            // A link is removed, never followed.
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            }
            .with_context(|| format!("cannot clear {}", path.display()))?;
        }
    }
    Ok(lock)
}

/// The entries of `dir` other than its lock file.
fn entries_but_lock(dir: &Path) -> Result<impl Iterator<Item = std::fs::DirEntry>> {
    let entries: Vec<_> = std::fs::read_dir(dir)
        .and_then(|d| d.collect::<std::io::Result<Vec<_>>>())
        .with_context(|| format!("cannot list {}", dir.display()))?;
    Ok(entries.into_iter().filter(|e| e.file_name() != LOCK_FILE))
}

/// The reference distribution of a configuration, from the cache when possible.
pub fn reference_points(config: &Config) -> Result<Vec<[f64; 2]>> {
    reference::cached(
        config.task(),
        &config.reference_key(),
        &config.reference_spec(),
    )
}

fn record(stats: &GenerationStats, seconds: f64) -> GenerationRecord {
    GenerationRecord {
        generation: stats.generation,
        size: stats.size,
        threshold: stats.threshold,
        klc_x: stats.coverage.klc_x,
        klc_y: stats.coverage.klc_y,
        klc_mean: stats.coverage.klc_mean,
        klc_joint: stats.coverage.klc_joint,
        coverage: stats.coverage.coverage,
        offspring_evaluated: stats.offspring_evaluated,
        added: stats.added,
        replaced: stats.replaced,
        rejected: stats.rejected,
        seconds,
        rmse: stats.rmse,
        dropped: stats.dropped,
    }
}

fn progress_bar(generations: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(generations);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} gen {pos}/{len} | {msg} | ETA {eta}",
        )
        .expect("valid template"),
    );
    bar
}

/// A run is complete once its `archive.csv` is written (the last file a run writes).
pub fn is_complete(dir: &Path) -> bool {
    dir.join("archive.csv").exists()
}

/// Loads the reference of a configuration, writes it into the run directory and returns its
/// histogram.
fn reference_histogram(config: &Config, dir: &Path) -> Result<GroundTruthHistogram> {
    let points = reference_points(config)?;
    atomic_write(
        &dir.join("reference.csv"),
        reference::to_csv(&points).as_bytes(),
    )?;
    Ok(GroundTruthHistogram::from_points(&points))
}

pub(crate) fn worker_pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")
}

/// Runs a configuration to the end and writes its run directory.
pub fn run(config: &Config, options: &RunOptions) -> Result<RunSummary> {
    let start = Instant::now();
    let dir = options
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(config));
    let _lock = prepare_run_dir(&dir, options.force)?;
    atomic_write(&dir.join("config.toml"), config.to_toml().as_bytes())?;
    let reference = reference_histogram(config, &dir)?;
    let pool = worker_pool(options.threads)?;
    let search = Search::new(config, &pool, &reference);
    drive(&dir, config, search, Progress::default(), start, options)
}

/// What a run has written so far besides its search state.
#[derive(Clone, Debug, Default)]
struct Progress {
    records: Vec<GenerationRecord>,
    log: Vec<String>,
}

/// Continues a run from its newest intact checkpoint (or, when it has none, runs it again
/// from its `config.toml`, which gives the same results). `Ok(None)`: it was complete.
pub fn resume(dir: &Path, options: &RunOptions) -> Result<Option<RunSummary>> {
    let start = Instant::now();
    if !dir.join("config.toml").is_file() {
        return Err(UsageError(format!(
            "{} holds no run (no config.toml); start one with `aurora run --out {}`",
            dir.display(),
            dir.display()
        ))
        .into());
    }
    // Checked before locking too, so that a complete run in a read-only folder needs no
    // lock file, and again after, since a live run may have just completed.
    if is_complete(dir) {
        return Ok(None);
    }
    let _lock = RunLock::acquire(dir)?;
    if is_complete(dir) {
        return Ok(None);
    }
    let (config, progress, state) = match checkpoint::latest_good(dir)? {
        Some(c) => (
            Config::parse(&c.config_toml)?,
            Progress {
                records: c.records.into_owned(),
                log: c.log.into_owned(),
            },
            Some(c.search),
        ),
        None => {
            if !options.quiet {
                eprintln!(
                    "no usable checkpoint in {}: running it again from generation 0 (same seed, same results)",
                    dir.display()
                );
            }
            (
                Config::resolve(Some(&dir.join("config.toml")), toml::Table::new())?,
                Progress::default(),
                None,
            )
        }
    };
    let reference = reference_histogram(&config, dir)?;
    let pool = worker_pool(options.threads)?;
    let search = match state {
        Some(state) => Search::restore(&config, &pool, &reference, state),
        None => Search::new(&config, &pool, &reference),
    };
    drive(dir, &config, search, progress, start, options).map(Some)
}

/// Runs the remaining generations of a search, checkpointing as it goes, and writes the
/// final files. An I/O failure ends the run with the last checkpoint intact.
fn drive(
    dir: &Path,
    config: &Config,
    mut search: Search,
    progress: Progress,
    start: Instant,
    options: &RunOptions,
) -> Result<RunSummary> {
    let Progress {
        mut records,
        mut log,
    } = progress;
    let config_toml = config.to_toml();
    let mut writer = checkpoint::Writer::default();
    let mut save = |search: &Search, records: &[GenerationRecord], log: &[String]| -> Result<()> {
        if options.checkpoint_every == 0 {
            return Ok(());
        }
        writer.submit(
            dir,
            &Checkpoint {
                config_toml: Cow::Borrowed(&config_toml),
                records: Cow::Borrowed(records),
                log: Cow::Borrowed(log),
                search: search.state(),
            },
        )
    };
    // Seconds go on from where a resumed run stopped; the clock started with the run (or
    // the resume), so pretraining and the initial training count.
    let offset = records.last().map_or(0.0, |r| r.seconds);
    let bar = progress_bar(config.generations, options.quiet);
    bar.set_position(search.generation);
    let mut generations = || -> Result<()> {
        if search.generation == 0 {
            for event in search.take_trainings() {
                record_training(dir, &event, &mut log, &bar)?;
            }
            save(&search, &records, &log)?;
        }
        while search.generation < config.generations {
            let stats = search.step();
            let rec = record(&stats, offset + start.elapsed().as_secs_f64());
            bar.set_message(format!("archive {} | KLC {:.4}", rec.size, rec.klc_mean));
            bar.inc(1);
            records.push(rec);
            let trainings = search.take_trainings();
            for event in &trainings {
                record_training(dir, event, &mut log, &bar)?;
            }
            if stats.generation == 0 || !trainings.is_empty() {
                write_snapshot(dir, config, &search, stats.generation)?;
            }
            let done = search.generation;
            let stop = STOP.load(Ordering::SeqCst);
            if stop || done.is_multiple_of(METRICS_FLUSH_EVERY) {
                atomic_write(&dir.join("metrics.csv"), metrics_csv(&records).as_bytes())?;
            }
            let periodic =
                options.checkpoint_every > 0 && done.is_multiple_of(options.checkpoint_every);
            if stop || periodic || !trainings.is_empty() {
                save(&search, &records, &log)?;
            }
            if stop {
                return Err(Interrupted {
                    dir: dir.display().to_string(),
                    generation: done,
                }
                .into());
            }
        }
        Ok(())
    };
    let outcome = generations();
    // The last checkpoint must be on disk before the run reports anything.
    let outcome = writer.finish().and(outcome);
    bar.finish_and_clear();
    outcome.map_err(|e| {
        if e.is::<Interrupted>() {
            e
        } else {
            e.context(format!(
                "run stopped at generation {}; once that is fixed, continue it with `aurora resume {}`",
                search.generation,
                dir.display()
            ))
        }
    })?;
    atomic_write(&dir.join("metrics.csv"), metrics_csv(&records).as_bytes())?;
    atomic_write(
        &dir.join("archive.csv"),
        archive_text(config, &search).as_bytes(),
    )?;
    if !options.keep_checkpoints {
        checkpoint::remove_all(dir)?;
    }
    if options.figures {
        crate::plot::draw_run(dir).context(
            "the run is complete, but its figures failed (redraw them with `aurora plot`)",
        )?;
    }
    let last = records.pop().expect("at least one generation");
    if !options.quiet {
        eprintln!(
            "done: {} | {} generations in {:.1} s | archive {} | KLC mean {:.4} | coverage {:.3}",
            dir.display(),
            config.generations,
            last.seconds,
            last.size,
            last.klc_mean,
            last.coverage
        );
    }
    Ok(RunSummary {
        dir: dir.to_path_buf(),
        last,
    })
}

/// Writes a training's `training-<generation>.csv` and `model-<generation>.json`, and adds
/// its line to `log.txt` (and to the terminal).
fn record_training(
    dir: &Path,
    event: &TrainingEvent,
    log: &mut Vec<String>,
    bar: &ProgressBar,
) -> Result<()> {
    let g = event.generation;
    atomic_write(
        &dir.join(format!("training-{g}.csv")),
        training_csv(&event.report).as_bytes(),
    )?;
    event.model.save(&dir.join(format!("model-{g}.json")))?;
    let what = match &event.report.abandoned {
        Some(reason) => format!("training failed: {reason}"),
        None => format!("trained for {} epochs", event.report.epochs.len()),
    };
    let dropped = event
        .dropped
        .map(|d| format!("; re-insertion dropped {d} members"))
        .unwrap_or_default();
    let line = format!("generation {g}: {what}{dropped}");
    bar.println(&line);
    log.push(line);
    let mut text = log.join("\n");
    text.push('\n');
    atomic_write(&dir.join("log.txt"), text.as_bytes())
}

/// The archive as it stands, as `archive.csv`.
fn archive_text(config: &Config, search: &Search) -> String {
    archive_csv(
        search.archive.members(),
        config.task().genotype_len(),
        search.archive.descriptor_dim(),
    )
}

/// Saves the archive as it stands into `archives/g<generation>.csv` (for the figures).
fn write_snapshot(dir: &Path, config: &Config, search: &Search, generation: u64) -> Result<()> {
    let folder = dir.join("archives");
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot create {}", folder.display()))?;
    let csv = archive_text(config, search);
    atomic_write(&folder.join(format!("g{generation}.csv")), csv.as_bytes())
}
