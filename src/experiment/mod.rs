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

use crate::files::{atomic_write, enum_name};
use crate::metrics::reference;
use crate::search::{memory, GenerationStats, Search, SearchState, TrainingEvent};
use crate::UsageError;
use checkpoint::Checkpoint;
use config::Config;
use lock::{RunLock, LOCK_FILE};
use output::{metrics_csv, search_archive_csv, training_csv, GenerationRecord};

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
        }
    }
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub last: GenerationRecord,
    /// Where the search's time went (since the run started or resumed).
    pub phases: crate::search::Phases,
    /// Time spent writing the run directory: metrics, snapshots, trainings' files and
    /// checkpoints (handing them to the writer thread; its own work overlaps the search).
    pub write: std::time::Duration,
}

impl RunSummary {
    /// Where the run's time went: seconds and share of `total` seconds per phase.
    pub fn phase_line(&self, total: f64) -> String {
        let mut parts = self.phases.named().to_vec();
        parts.push(("write", self.write));
        let shown: Vec<String> = parts
            .iter()
            .map(|(what, d)| {
                let secs = d.as_secs_f64();
                format!("{what} {secs:.1} s ({:.0}%)", 100.0 * secs / total)
            })
            .collect();
        shown.join(", ")
    }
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

/// A run stopped by a signal after saving its state (it can be resumed).
#[derive(Debug, thiserror::Error)]
#[error("interrupted after generation {generation}; the run in {} is saved", dir.display())]
pub struct Interrupted {
    pub dir: PathBuf,
    pub generation: u64,
}

/// Why the runner refused or stopped a run. Each names the directory, so that a caller can
/// say how to go on (the CLI adds its flags and commands).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The run directory's path is a file.
    #[error("{} is a file, not a directory", .0.display())]
    NotADirectory(PathBuf),
    /// The run directory holds results (replaceable with `force`).
    #[error("run directory {} already exists", .0.display())]
    Exists(PathBuf),
    /// The directory holds files but no run, so nothing may replace them.
    #[error("{} is not empty and holds no aurora config.toml, so it is not a run directory; refusing to overwrite it", .0.display())]
    NotARunDirectory(PathBuf),
    /// There is no run to resume.
    #[error("{} holds no run (no config.toml)", .0.display())]
    NoRun(PathBuf),
    /// The run failed after its last checkpoint (it can be resumed once the cause is fixed).
    #[error("run stopped at generation {generation}")]
    Stopped { generation: u64, dir: PathBuf },
}

impl RunError {
    /// Whether the user must fix something (rather than the machine failing).
    pub fn is_usage(&self) -> bool {
        !matches!(self, RunError::Stopped { .. })
    }
}

/// Generations between rewrites of `metrics.csv` during a run.
const METRICS_FLUSH_EVERY: u64 = 100;

/// The default run directory: `runs/<variant>-<preset>-s<seed>-<time>`.
pub fn default_run_dir(config: &Config) -> PathBuf {
    let name = format!(
        "{}-{}-s{}-{}",
        enum_name(&config.search.variant),
        enum_name(&config.preset),
        config.search.seed,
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

/// Whether `dir` holds a run: a `config.toml` that reads as an aurora configuration.
fn holds_a_run(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("config.toml")).is_ok_and(|t| Config::parse(&t).is_ok())
}

/// The run directory `path` lies in, itself or a folder above it (resolved, so that a
/// relative path or `..` cannot hide one), if any: outputs go outside runs, which only
/// their own run writes into.
pub fn enclosing_run(path: &Path) -> Option<PathBuf> {
    let path = if path.as_os_str().is_empty() {
        Path::new(".")
    } else {
        path
    };
    let target = crate::files::resolved(path);
    target
        .ancestors()
        .find(|a| holds_a_run(a))
        .map(Path::to_path_buf)
}

/// Refuses an output folder that is a file or lies inside a run directory (the rule of
/// every command's `--out`; a run's own directory is checked by its parent).
pub fn check_output_folder(out: &Path) -> Result<(), UsageError> {
    if out.exists() && !out.is_dir() {
        return Err(UsageError(format!(
            "--out {} is a file, not a folder; choose another --out",
            out.display()
        )));
    }
    refuse_inside_run(out, out)
}

/// Refuses `path` when `from` (itself or a folder above it) lies inside a run directory.
fn refuse_inside_run(path: &Path, from: &Path) -> Result<(), UsageError> {
    match enclosing_run(from) {
        Some(run) => Err(UsageError(format!(
            "{} is inside the run directory {}; choose a folder outside any run directory",
            path.display(),
            run.display()
        ))),
        None => Ok(()),
    }
}

/// Whether an entry of a run directory is one a run writes (so `--force` may remove it):
/// the files and folders of the README's run-directory layout, and the temporary files of
/// their atomic writes.
fn written_by_a_run(name: &str) -> bool {
    const NAMES: &[&str] = &[
        "config.toml",
        "metrics.csv",
        "archive.csv",
        "reference.csv",
        "log.txt",
        "figures",
        "archives",
        "checkpoints",
    ];
    let numbered = |prefix: &str, suffix: &str| crate::files::is_numbered(name, prefix, suffix);
    NAMES.contains(&name)
        || numbered("training-", ".csv")
        || numbered("model-", ".json")
        || crate::files::is_temporary(name)
}

/// Removes a run's folder `name` with what a run wrote into it (checkpoints, archive
/// snapshots, the figures its index lists) and keeps anything else a user put there.
fn remove_run_folder(dir: &Path, name: &str) -> Result<()> {
    let folder = dir.join(name);
    match name {
        "checkpoints" => crate::files::remove_ours(&folder, &checkpoint::is_checkpoint_name),
        "archives" => {
            crate::files::remove_ours(&folder, &|n| crate::files::is_numbered(n, "g", ".csv"))
        }
        _ => {
            let index = folder.join(crate::plot::FIGURE_INDEX);
            let listed = std::fs::read_to_string(&index).unwrap_or_default();
            let listed: Vec<&str> = listed.lines().collect();
            crate::files::remove_ours(&folder, &|n| {
                n == crate::plot::FIGURE_INDEX || listed.contains(&n)
            })
        }
    }
}

/// Makes `dir` ready to hold a new run and locks it, refusing to touch existing results
/// unless `force` is given, and even then only a directory that holds a run and that no live
/// process is writing; `force` removes only what a run writes, never a user's own files.
fn prepare_run_dir(dir: &Path, force: bool) -> Result<RunLock> {
    if let Some(parent) = dir.parent() {
        refuse_inside_run(dir, parent)?;
    }
    let mut holds_files = false;
    if dir.exists() {
        anyhow::ensure!(dir.is_dir(), RunError::NotADirectory(dir.into()));
        // A lock file alone is what a run killed before writing its config leaves.
        holds_files = entries_but_lock(dir)?.next().is_some();
        if holds_files {
            if !force {
                return Err(RunError::Exists(dir.into()).into());
            }
            if !holds_a_run(dir) {
                return Err(RunError::NotARunDirectory(dir.into()).into());
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock = RunLock::acquire(dir)?;
    if holds_files {
        // The lock file stays: removing it would let a later process lock a new file
        // while this one still holds the old.
        let ours =
            entries_but_lock(dir)?.filter(|e| e.file_name().to_str().is_some_and(written_by_a_run));
        for entry in ours {
            let path = entry.path();
            // A link is removed, never followed.
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                let name = entry.file_name();
                remove_run_folder(dir, &name.to_string_lossy())?;
            } else {
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot clear {}", path.display()))?;
            }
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
        config.task().as_ref(),
        &config.reference_key(),
        &config.reference_spec(),
    )
}

fn record(stats: &GenerationStats, seconds: f64) -> GenerationRecord {
    let coverage = stats.coverage.expect("a run's search tracks its reference");
    GenerationRecord {
        generation: stats.generation,
        size: stats.size,
        threshold: stats.threshold,
        klc_x: coverage.klc_x,
        klc_y: coverage.klc_y,
        klc_mean: coverage.klc_mean,
        klc_joint: coverage.klc_joint,
        coverage: coverage.coverage,
        offspring_evaluated: stats.offspring_evaluated,
        added: stats.added,
        replaced: stats.replaced,
        rejected: stats.rejected,
        seconds,
        rmse: stats.rmse,
        dropped: stats.dropped,
        min_curiosity: stats.min_curiosity,
        diversity: stats.diversity,
        quality: stats.quality,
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

/// Loads the reference of a configuration and writes it into the run directory.
fn write_reference(dir: &Path, points: &[[f64; 2]]) -> Result<()> {
    atomic_write(
        &dir.join("reference.csv"),
        reference::to_csv(points).as_bytes(),
    )
}

/// The allocations a run of `config` makes at once before its archive grows: the search's
/// ([`crate::search::memory::parts`]) and the reference design's genotypes.
pub fn memory_parts(config: &Config) -> Vec<memory::Part> {
    let task = config.task();
    let mut parts = memory::parts(&config.search, task.as_ref());
    parts.push(memory::genotypes(
        "reference_grid",
        task.design_len(config.reference_grid) as u128,
        &config.search,
        task.as_ref(),
    ));
    parts
}

/// Refuses settings whose data cannot fit in this machine's memory, before anything is
/// computed or written.
fn check_memory(config: &Config) -> Result<()> {
    memory::check(memory_parts(config)).map_err(|e| UsageError(e).into())
}

/// The reference distribution of a configuration, refusing one under which no controller of
/// the task's reference design is alive: its initial population could never be drawn.
fn live_reference(config: &Config) -> Result<Vec<[f64; 2]>> {
    check_memory(config)?;
    let points = reference_points(config)?;
    if points.is_empty() {
        let table = enum_name(&config.task).replace('-', "_");
        return Err(UsageError(format!(
            "no controller of the task's reference design ({} per gene or in all) is alive under these settings, so no initial population exists; check the [{table}] settings",
            config.reference_grid
        ))
        .into());
    }
    Ok(points)
}

/// The search of a configuration, tracking its reference: new, or restored from `state`.
fn search(
    config: &Config,
    reference: &[[f64; 2]],
    threads: usize,
    state: Option<SearchState>,
) -> Result<Search> {
    let (settings, task, pool) = (
        config.search.clone(),
        config.task(),
        crate::search::worker_pool(threads)?,
    );
    let search = match state {
        Some(state) => Search::restore(settings, task, pool, state),
        None => Search::new(settings, task, pool),
    };
    Ok(search.and_then(|s| s.with_reference(reference))?)
}

/// Runs a configuration to the end and writes its run directory.
pub fn run(config: &Config, options: &RunOptions) -> Result<RunSummary> {
    let start = Instant::now();
    let reference = live_reference(config)?;
    // Built before the directory is made: whatever it refuses leaves nothing behind.
    let search = search(config, &reference, options.threads, None)?;
    let dir = options
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(config));
    let _lock = prepare_run_dir(&dir, options.force)?;
    atomic_write(&dir.join("config.toml"), config.to_toml().as_bytes())?;
    write_reference(&dir, &reference)?;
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
        return Err(RunError::NoRun(dir.into()).into());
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
            checkpoint_config(dir, &c.config_toml)?,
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
    let reference = live_reference(&config)?;
    write_reference(dir, &reference)?;
    let search = search(&config, &reference, options.threads, state)?;
    drive(dir, &config, search, progress, start, options).map(Some)
}

/// The configuration a checkpoint was saved with, refused when the run's `config.toml` now
/// says otherwise (the checkpoint's settings would silently win over the file).
fn checkpoint_config(dir: &Path, saved: &str) -> Result<Config> {
    let config = Config::parse(saved)?;
    let file = Config::resolve(Some(&dir.join("config.toml")), toml::Table::new())?;
    if file != config {
        let as_table = |c: &Config| toml::Table::try_from(c).expect("a config serialises");
        let mut changed = Vec::new();
        changed_keys(&as_table(&config), &as_table(&file), "", &mut changed);
        return Err(UsageError(format!(
            "{} differs from the settings the run was checkpointed with ({}); undo the edit to resume, or start a new run with the edited file",
            dir.join("config.toml").display(),
            changed.join(", ")
        ))
        .into());
    }
    Ok(config)
}

/// The dotted keys whose values differ between two configuration tables.
fn changed_keys(a: &toml::Table, b: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for key in keys {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match (a.get(key), b.get(key)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                changed_keys(x, y, &path, out)
            }
            (x, y) if x != y => out.push(path),
            _ => {}
        }
    }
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
    let fitness = search.task().fitness_bounds().is_some();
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
    let mut write = std::time::Duration::ZERO;
    let mut generations = || -> Result<()> {
        if !search.is_initialised() {
            // Batch by batch, so that a signal stops even a slow start (pretraining, or
            // settings under which few controllers live).
            while !search.is_initialised() {
                if STOP.load(Ordering::SeqCst) {
                    return Err(Interrupted {
                        dir: dir.into(),
                        generation: 0,
                    }
                    .into());
                }
                search.step();
            }
            let started = Instant::now();
            for event in search.take_trainings() {
                record_training(dir, &event, &mut log, &bar)?;
            }
            save(&search, &records, &log)?;
            write += started.elapsed();
        }
        while search.generation < config.generations {
            let stats = search
                .step()
                .expect("an initialised search runs generations");
            let rec = record(&stats, offset + start.elapsed().as_secs_f64());
            bar.set_message(format!("archive {} | KLC {:.4}", rec.size, rec.klc_mean));
            bar.inc(1);
            records.push(rec);
            let started = Instant::now();
            let trainings = search.take_trainings();
            for event in &trainings {
                record_training(dir, event, &mut log, &bar)?;
            }
            if stats.generation == 0 || !trainings.is_empty() {
                write_snapshot(dir, &search, stats.generation)?;
            }
            let done = search.generation;
            let stop = STOP.load(Ordering::SeqCst);
            if stop || done.is_multiple_of(METRICS_FLUSH_EVERY) {
                atomic_write(
                    &dir.join("metrics.csv"),
                    metrics_csv(&records, fitness).as_bytes(),
                )?;
            }
            let periodic =
                options.checkpoint_every > 0 && done.is_multiple_of(options.checkpoint_every);
            if stop || periodic || !trainings.is_empty() {
                save(&search, &records, &log)?;
            }
            write += started.elapsed();
            if stop {
                return Err(Interrupted {
                    dir: dir.into(),
                    generation: done,
                }
                .into());
            }
        }
        Ok(())
    };
    let outcome = generations();
    // The last checkpoint must be on disk before the run reports anything.
    let started = Instant::now();
    let outcome = writer.finish().and(outcome);
    bar.finish_and_clear();
    outcome.map_err(|e| {
        if e.is::<Interrupted>() {
            e
        } else {
            e.context(RunError::Stopped {
                generation: search.generation,
                dir: dir.into(),
            })
        }
    })?;
    atomic_write(
        &dir.join("metrics.csv"),
        metrics_csv(&records, fitness).as_bytes(),
    )?;
    atomic_write(
        &dir.join("archive.csv"),
        search_archive_csv(&search).as_bytes(),
    )?;
    if !options.keep_checkpoints {
        checkpoint::remove_all(dir)?;
    }
    write += started.elapsed();
    let last = records.pop().expect("at least one generation");
    let summary = RunSummary {
        dir: dir.to_path_buf(),
        last,
        phases: search.phases(),
        write,
    };
    if !options.quiet {
        let last = &summary.last;
        eprintln!(
            "done: {} | {} generations in {:.1} s | archive {} | KLC mean {:.4} | coverage {:.3}",
            dir.display(),
            config.generations,
            last.seconds,
            last.size,
            last.klc_mean,
            last.coverage
        );
        let this_session = start.elapsed().as_secs_f64();
        eprintln!("time this session: {}", summary.phase_line(this_session));
    }
    Ok(summary)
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

/// Saves the archive as it stands into `archives/g<generation>.csv` (for the figures).
fn write_snapshot(dir: &Path, search: &Search, generation: u64) -> Result<()> {
    let folder = dir.join("archives");
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("cannot create {}", folder.display()))?;
    let csv = search_archive_csv(search);
    atomic_write(&folder.join(format!("g{generation}.csv")), csv.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::descriptor::Variant;
    use config::Preset;

    #[test]
    fn the_memory_estimate_counts_the_largest_batch_of_genotypes() {
        let largest = |c: &Config| {
            let p = memory_parts(c).into_iter().max_by_key(|p| p.bytes).unwrap();
            (p.bytes, p.key)
        };
        // Thesis defaults: the 300 × 300 reference grid is the largest, each genotype 2 genes,
        // 100 sensory values and a 2-D descriptor: 8·104 + 160 = 992 bytes.
        let c = Config::preset(Preset::Thesis, Variant::Handcoded);
        assert_eq!(largest(&c), (90_000 * 992, "reference_grid"));
        let mut c = Config::preset(Preset::Thesis, Variant::Pretrained);
        c.search.pretrain_grid = 1000;
        assert_eq!(largest(&c), (1_000_000 * 992, "pretrain_grid"));
        c.search.offspring = 10_000_000;
        assert_eq!(largest(&c).1, "offspring");
        // The encoder's parameters, four copies of 8 bytes: an LSTM of H = 10⁶ over 2 × 267
        // one-hot tokens has 4·H·(534 + H + 1) weights; its Dense(H → 2) and the section-9
        // network add about 2·H.
        let mut c = Config::preset(Preset::Thesis, Variant::Incremental);
        c.search.encoder = Some(crate::encoder::EncoderKind::Lstm);
        c.search.network.hidden = 1_000_000;
        let lstm = 4 * 1_000_000 * (534 + 1_000_000 + 1);
        let p = memory_parts(&c)
            .into_iter()
            .max_by_key(|p| p.bytes)
            .unwrap();
        assert_eq!(p.key, "network.hidden");
        assert!(
            p.bytes >= 32 * lstm && p.bytes < 32 * (lstm + 3_000_000),
            "{}",
            p.bytes
        );
    }
}
