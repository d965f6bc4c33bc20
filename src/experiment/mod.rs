//! The experiment runner: configuration and presets, the run directory and its files, and
//! the benchmark.

pub mod bench;
pub mod config;
pub mod output;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::metrics::{reference, GroundTruthHistogram};
use crate::search::{GenerationStats, Search};
use crate::UsageError;
use config::Config;
use output::{archive_csv, atomic_write, metrics_csv, GenerationRecord};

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
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub last: GenerationRecord,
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

/// Makes `dir` ready to hold a new run, refusing to touch existing results unless `force`
/// is given, and even then only a directory that holds a run.
fn prepare_run_dir(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() {
        anyhow::ensure!(
            dir.is_dir(),
            UsageError(format!(
                "--out {} is a file, not a directory",
                dir.display()
            ))
        );
        let empty = std::fs::read_dir(dir)?.next().is_none();
        if !empty {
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
            std::fs::remove_dir_all(dir)
                .with_context(|| format!("cannot clear {}", dir.display()))?;
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))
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

/// Runs a configuration to the end and writes its run directory.
pub fn run(config: &Config, options: &RunOptions) -> Result<RunSummary> {
    let dir = options
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(config));
    prepare_run_dir(&dir, options.force)?;
    atomic_write(&dir.join("config.toml"), config.to_toml().as_bytes())?;
    let points = reference_points(config)?;
    atomic_write(
        &dir.join("reference.csv"),
        reference::to_csv(&points).as_bytes(),
    )?;
    let reference = GroundTruthHistogram::from_points(&points);

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads)
        .build()
        .context("cannot start the worker threads")?;
    let start = Instant::now();
    let mut search = Search::new(config, &pool, &reference);
    let bar = progress_bar(config.generations, options.quiet);
    let mut records = Vec::with_capacity(config.generations as usize);
    for _ in 0..config.generations {
        let stats = search.step();
        let rec = record(&stats, start.elapsed().as_secs_f64());
        bar.set_message(format!("archive {} | KLC {:.4}", rec.size, rec.klc_mean));
        bar.inc(1);
        records.push(rec);
        if (stats.generation + 1).is_multiple_of(METRICS_FLUSH_EVERY) {
            atomic_write(&dir.join("metrics.csv"), metrics_csv(&records).as_bytes())?;
        }
    }
    bar.finish_and_clear();
    atomic_write(&dir.join("metrics.csv"), metrics_csv(&records).as_bytes())?;
    let archive = archive_csv(
        search.archive.members(),
        config.task().genotype_len(),
        search.archive.descriptor_dim(),
    );
    atomic_write(&dir.join("archive.csv"), archive.as_bytes())?;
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
    Ok(RunSummary { dir, last })
}
