//! `aurora_qd._core`: the native half of the Python package. Arrays cross as `bytes` of
//! native-endian `f64` (one Python object per array, never one per element); the Python
//! half (`aurora_qd/__init__.py`) turns them into numpy arrays and pandas frames.
//!
//! Every entry point catches panics (a `RuntimeError` in Python) and maps the library's
//! errors onto Python's exceptions: what the user must fix is a `ValueError`, a missing file
//! a `FileNotFoundError`, another failure of the machine an `OSError`, a run stopped by
//! Ctrl-C a `KeyboardInterrupt`.

use std::borrow::Cow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyKeyboardInterrupt, PyOSError,
    PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use aurora::encoder::model::{Model, TOO_FAR};
use aurora::experiment::checkpoint::{self, Checkpoint};
use aurora::experiment::config::Config;
use aurora::experiment::output::GenerationRecord;
use aurora::experiment::{Interrupted, RunDirectory, RunError, RunOptions, STOP};
use aurora::files::one_line;
use aurora::search::{self, GenerationStats, Search as CoreSearch, Settings, TrainingEvent};
use aurora::task::{Evaluation, FitnessBounds, GroundTruth, Layout, SensoryShape, Task};
use aurora::UsageError;

/// The Python exception for a library error.
fn to_py(e: anyhow::Error) -> PyErr {
    let msg = one_line(&format!("{e:#}"));
    if e.downcast_ref::<Interrupted>().is_some() {
        return PyKeyboardInterrupt::new_err(msg);
    }
    if let Some(RunError::NoRun(_)) = e.downcast_ref::<RunError>() {
        return PyFileNotFoundError::new_err(msg);
    }
    let usage = e.downcast_ref::<UsageError>().is_some()
        || e.downcast_ref::<RunError>().is_some_and(RunError::is_usage)
        || e.downcast_ref::<search::Error>().is_some()
        || e.downcast_ref::<aurora::plot::CompareError>().is_some();
    if usage {
        return PyValueError::new_err(msg);
    }
    match e.chain().find_map(|c| c.downcast_ref::<std::io::Error>()) {
        Some(io) if io.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        Some(_) => PyOSError::new_err(msg),
        None => PyRuntimeError::new_err(msg),
    }
}

/// Runs `f`, turning a panic into a `RuntimeError` rather than letting it cross into Python.
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        Err(PyRuntimeError::new_err(format!(
            "internal error in aurora (please report it): {what}"
        )))
    })
}

fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// `f64` values from native-endian bytes.
fn floats(bytes: &[u8]) -> PyResult<Vec<f64>> {
    if !bytes.len().is_multiple_of(8) {
        return Err(value_error("an array of float64 has a multiple of 8 bytes"));
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|b| f64::from_ne_bytes(b.try_into().expect("8 bytes")))
        .collect())
}

fn bytes<'py>(py: Python<'py>, values: impl IntoIterator<Item = f64>) -> Bound<'py, PyBytes> {
    let raw: Vec<u8> = values.into_iter().flat_map(f64::to_ne_bytes).collect();
    PyBytes::new(py, &raw)
}

/// A configuration from settings given as JSON (the Python keywords, dotted keys nested),
/// resolved and checked as `aurora run` resolves a config file.
fn resolve(settings_json: &str) -> anyhow::Result<(Config, toml::Table)> {
    let (table, own) = settings_table(settings_json)?;
    Ok((Config::resolve_tables(table, toml::Table::new())?, own))
}

/// [`resolve`] for a search of the caller's own task, whose settings the search itself
/// checks against that task.
fn resolve_for_own_task(settings_json: &str) -> anyhow::Result<(Config, toml::Table)> {
    let (table, own) = settings_table(settings_json)?;
    Ok((Config::resolve_settings(table, toml::Table::new())?, own))
}

/// The settings JSON as a TOML table (twice: one to resolve, one to keep).
fn settings_table(settings_json: &str) -> anyhow::Result<(toml::Table, toml::Table)> {
    let json: serde_json::Value = serde_json::from_str(settings_json)
        .map_err(|e| UsageError(format!("settings: {e} (a number out of range?)")))?;
    match to_toml(json) {
        Some(toml::Value::Table(t)) => Ok((t.clone(), t)),
        _ => Err(UsageError("settings must be a table of keys".into()).into()),
    }
}

/// The key under which the Python half sends a float JSON cannot hold (NaN, ±infinity).
const NON_FINITE: &str = "$non-finite-float";

/// JSON to TOML; `null`s are dropped (a keyword left at `None`).
fn to_toml(v: serde_json::Value) -> Option<toml::Value> {
    use serde_json::Value as J;
    Some(match v {
        J::Object(o) if o.len() == 1 && o.contains_key(NON_FINITE) => {
            toml::Value::Float(o[NON_FINITE].as_str()?.parse().ok()?)
        }
        J::Null => return None,
        J::Bool(b) => toml::Value::Boolean(b),
        J::Number(n) => match n.as_i64() {
            Some(i) => toml::Value::Integer(i),
            None => toml::Value::Float(n.as_f64()?),
        },
        J::String(s) => toml::Value::String(s),
        J::Array(a) => toml::Value::Array(a.into_iter().filter_map(to_toml).collect()),
        J::Object(o) => toml::Value::Table(
            o.into_iter()
                .filter_map(|(k, v)| Some((k, to_toml(v)?)))
                .collect(),
        ),
    })
}

/// Runs a run directory from settings, or resumes it when `settings_json` is `None`, with
/// the GIL released; Ctrl-C in Python stops it after the current generation, with a
/// checkpoint, as a `KeyboardInterrupt`. Returns whether it ran (`False`: already complete).
#[pyfunction]
#[pyo3(signature = (out, settings_json=None, *, quiet=true, threads=0, force=false, figures=true))]
fn run_dir(
    py: Python<'_>,
    out: PathBuf,
    settings_json: Option<String>,
    quiet: bool,
    threads: usize,
    force: bool,
    figures: bool,
) -> PyResult<bool> {
    guarded(|| {
        // A stop left by an earlier run of this process must not stop this one.
        STOP.store(false, Ordering::SeqCst);
        let config = match &settings_json {
            Some(json) => Some(resolve(json).map_err(to_py)?.0),
            None => None,
        };
        let options = RunOptions {
            out: Some(out.clone()),
            force,
            quiet,
            threads,
            ..RunOptions::default()
        };
        let worker = std::thread::spawn(move || -> anyhow::Result<bool> {
            let ran = match config {
                Some(config) => aurora::experiment::run(&config, &options).map(|_| true)?,
                None => aurora::experiment::resume(&out, &options)?.is_some(),
            };
            if figures && (ran || !aurora::plot::figures_complete(&out)) {
                aurora::plot::draw_run(&out)?;
            }
            Ok(ran)
        });
        // Runs of one process share the stop flag: a Ctrl-C stops every run in flight.
        let mut pending: Option<PyErr> = None;
        while !worker.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(20)));
            if pending.is_none() {
                if let Err(e) = py.check_signals() {
                    // Python's own handler saw the signal: the run stops after this
                    // generation, with a checkpoint.
                    pending = Some(e);
                    STOP.store(true, Ordering::SeqCst);
                }
            }
        }
        let joined = worker.join();
        STOP.store(false, Ordering::SeqCst);
        let outcome = joined.map_err(|_| PyRuntimeError::new_err("the run's thread panicked"))?;
        match (outcome, pending) {
            (Err(e), _) => Err(to_py(e)),
            // The signal came after the last generation: the run is complete, and Python
            // still gets its exception.
            (Ok(_), Some(e)) => Err(e),
            (Ok(ran), None) => Ok(ran),
        }
    })
}

/// A task the caller evaluates: its genotype, sensory shape (steps × channels, step after
/// step), ground-truth box and fitness bounds (if it has a fitness); `evaluate` has no
/// simulator behind it and says every controller is dead, so only ask/tell drives it.
struct Declared {
    genotype_len: usize,
    gene_bounds: (f64, f64),
    shape: SensoryShape,
    ground_truth: [(f64, f64); 2],
    fitness_bounds: Option<FitnessBounds>,
}

impl Task for Declared {
    fn genotype_len(&self) -> usize {
        self.genotype_len
    }

    fn gene_bounds(&self) -> (f64, f64) {
        self.gene_bounds
    }

    fn evaluate(&self, _genes: &[f64]) -> Option<Evaluation> {
        None
    }

    fn sensory_shape(&self) -> SensoryShape {
        self.shape
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["gt0".into(), "gt1".into()],
            bounds: self.ground_truth,
            view: self.ground_truth,
        })
    }

    fn fitness_bounds(&self) -> Option<FitnessBounds> {
        self.fitness_bounds
    }

    fn key(&self) -> String {
        "declared".into()
    }
}

/// What a saved search needs besides its state: its settings and, for a declared task, the
/// task's facts. Stored as the checkpoint's `config_toml`.
#[derive(serde::Serialize, serde::Deserialize)]
struct Saved {
    settings_json: String,
    declared: Option<DeclaredSpec>,
    reference: Option<Vec<[f64; 2]>>,
}

/// A declared task as Python passes it: genotype length, gene bounds, steps, channels, the
/// ground truth's box and the fitness bounds (`None`: no fitness).
type DeclaredArgs = (
    usize,
    (f64, f64),
    usize,
    usize,
    [(f64, f64); 2],
    Option<(f64, f64)>,
);

#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct DeclaredSpec {
    genotype_len: usize,
    gene_bounds: (f64, f64),
    steps: usize,
    channels: usize,
    ground_truth: [(f64, f64); 2],
    #[serde(default)]
    fitness_bounds: Option<FitnessBounds>,
}

/// `n` rows of step-major values (Python's (n, steps, channels) arrays), each reordered
/// into `shape`'s layout; `what` ends the shape error's first part.
fn rows(values: &[f64], n: usize, shape: SensoryShape, what: &str) -> PyResult<Vec<Vec<f64>>> {
    let per = shape.len();
    if values.len() != n * per {
        return Err(value_error(format!(
            "sensory data must have shape ({n}, {}, {}){what}; got {} values",
            shape.steps,
            shape.channels,
            values.len()
        )));
    }
    Ok(values
        .chunks_exact(per.max(1))
        .map(|row| {
            let mut out = vec![0.0; per];
            for t in 0..shape.steps {
                for c in 0..shape.channels {
                    out[shape.index(t, c)] = row[t * shape.channels + c];
                }
            }
            out
        })
        .collect())
}

/// [`rows`], refusing a value that is not finite with its row (what `tell` leaves to the
/// search's own check).
fn finite_rows(
    values: &[f64],
    n: usize,
    shape: SensoryShape,
    what: &str,
) -> PyResult<Vec<Vec<f64>>> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "sensory data row {} holds a value that is not finite (NaN or infinite)",
            i / shape.len().max(1)
        )));
    }
    rows(values, n, shape, what)
}

/// The ask/tell search (see `aurora_qd.Search` for the documented API).
#[pyclass(module = "aurora_qd._core")]
struct Search {
    inner: CoreSearch,
    settings_json: String,
    declared: Option<DeclaredSpec>,
    reference: Option<Vec<[f64; 2]>>,
    /// Rows of the last ask, until its tell.
    asked: Option<usize>,
    /// Every training since the search was made or loaded, as the dicts `trainings()` gives
    /// (their models dropped: a long run would otherwise keep one per training).
    trainings: Vec<Py<PyDict>>,
    /// The generations the search is to run (its run directory's `config.toml`).
    generations: u64,
    /// Its `metrics.csv` rows so far (saved and loaded with it).
    records: Vec<GenerationRecord>,
    /// When it was made or loaded; a loaded one's rows go on from its last `seconds`.
    started: Instant,
    seconds_offset: f64,
    /// The run directory it writes, when asked for one.
    run: Option<RunDirectory>,
}

impl Search {
    fn training<'py>(py: Python<'py>, t: &TrainingEvent) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("generation", t.generation)?;
        d.set_item("epochs", t.report.epochs.len())?;
        d.set_item("abandoned", t.report.abandoned.clone())?;
        if let Some(g) = &t.diagnosis {
            d.set_item("loss_first", g.loss_first)?;
            d.set_item("loss_last", g.loss_last)?;
            d.set_item("relative_rmse", g.relative_rmse)?;
            d.set_item("code_spread", g.code_spread)?;
            d.set_item("collapsed", g.collapsed)?;
        }
        d.set_item("dropped", t.dropped)?;
        d.set_item("size_before", t.size_before)?;
        d.set_item("threshold_before", t.threshold.0)?;
        d.set_item("threshold_after", t.threshold.1)?;
        d.set_item("lines", t.lines())?;
        Ok(d)
    }

    fn build(
        settings_json: &str,
        declared: Option<DeclaredSpec>,
        reference: Option<Vec<[f64; 2]>>,
        threads: usize,
        state: Option<aurora::search::SearchState<'_>>,
    ) -> anyhow::Result<Self> {
        let (config, given) = match &declared {
            Some(_) => resolve_for_own_task(settings_json)?,
            None => resolve(settings_json)?,
        };
        let mut settings = config.search.clone();
        let mut generations = config.generations;
        let task: Arc<dyn Task> = match &declared {
            None => config.task(),
            Some(d) => {
                let task = Declared {
                    genotype_len: d.genotype_len,
                    gene_bounds: d.gene_bounds,
                    shape: SensoryShape {
                        steps: d.steps,
                        channels: d.channels,
                        layout: Layout::Interleaved,
                    },
                    ground_truth: d.ground_truth,
                    fitness_bounds: d.fitness_bounds,
                };
                // What the presets tuned to the built-in tasks does not apply to the
                // caller's: the defaults of a task of one's own do (its budget, l from the
                // data, the retraining schedule scaled to the generations), where not given.
                if !given.contains_key("generations") {
                    generations = task.budget().generations;
                }
                let own = Settings::for_task(
                    config.preset,
                    settings.variant,
                    settings.encoder,
                    &task,
                    generations,
                );
                let keep = |key: &str| given.contains_key(key);
                if !keep("offspring") {
                    settings.offspring = own.offspring;
                }
                if !keep("pretrain_grid") {
                    settings.pretrain_grid = own.pretrain_grid;
                }
                if !keep("initial_threshold") {
                    settings.initial_threshold = own.initial_threshold;
                }
                if !keep("retrain_after") {
                    settings.retrain_after = own.retrain_after;
                }
                Arc::new(task)
            }
        };
        let pool = search::worker_pool(threads)?;
        let mut inner = match state {
            Some(state) => CoreSearch::restore(settings, task, pool, state)?,
            None => CoreSearch::new(settings, task, pool)?,
        };
        if let Some(points) = &reference {
            inner = inner.with_reference(points)?;
        }
        Ok(Self {
            inner,
            settings_json: settings_json.into(),
            declared,
            reference,
            asked: None,
            trainings: Vec::new(),
            generations,
            records: Vec::new(),
            started: Instant::now(),
            seconds_offset: 0.0,
            run: None,
        })
    }

    /// After a tell or step that returned `stats`: the metrics row, and the run directory's
    /// files where there is one, and the trainings as dicts.
    fn after_tell(&mut self, py: Python<'_>, stats: Option<&GenerationStats>) -> PyResult<()> {
        let events = match &mut self.run {
            Some(run) => {
                let events = run.record(&mut self.inner, stats).map_err(to_py)?;
                // The row the run directory wrote, so that metrics() and its metrics.csv agree.
                if stats.is_some() {
                    self.records.extend(run.records().last().cloned());
                }
                events
            }
            None => {
                if let Some(s) = stats {
                    let seconds = self.seconds_offset + self.started.elapsed().as_secs_f64();
                    self.records.push(GenerationRecord::of(s, seconds));
                }
                self.inner.take_trainings()
            }
        };
        for event in events {
            self.trainings.push(Self::training(py, &event)?.unbind());
        }
        Ok(())
    }

    fn stats<'py>(py: Python<'py>, s: &GenerationStats) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("generation", s.generation)?;
        d.set_item("size", s.size)?;
        d.set_item("threshold", s.threshold)?;
        if let Some(c) = &s.coverage {
            d.set_item("klc_x", c.klc_x)?;
            d.set_item("klc_y", c.klc_y)?;
            d.set_item("klc_mean", c.klc_mean)?;
            d.set_item("klc_joint", c.klc_joint)?;
            d.set_item("coverage", c.coverage)?;
        }
        d.set_item("offspring_evaluated", s.offspring_evaluated)?;
        d.set_item("added", s.added)?;
        d.set_item("replaced", s.replaced)?;
        d.set_item("rejected", s.rejected)?;
        d.set_item("rmse", s.rmse)?;
        d.set_item("dropped", s.dropped)?;
        d.set_item("min_curiosity", s.min_curiosity)?;
        if let Some(v) = &s.diversity {
            d.set_item("grid_coverage", v.grid_coverage)?;
            d.set_item("entropy", v.entropy)?;
            d.set_item("uniformity", v.uniformity)?;
        }
        if let Some(q) = &s.quality {
            d.set_item("max_fitness", q.max_fitness)?;
            d.set_item("mean_fitness", q.mean_fitness)?;
            d.set_item("qd_score", q.qd_score)?;
            if let Some(g) = &q.grid {
                d.set_item("grid_mean_fitness", g.mean_fitness)?;
                d.set_item("grid_qd_score", g.qd_score)?;
                d.set_item("grid_qd_score_norm", g.qd_score_norm)?;
            }
        }
        Ok(d)
    }

    /// Rows of step-major sensory values, each in the task's own layout.
    fn rows(&self, values: &[f64], n: usize) -> PyResult<Vec<Vec<f64>>> {
        rows(
            values,
            n,
            self.inner.task().sensory_shape(),
            " for the genotypes asked",
        )
    }
}

#[pymethods]
impl Search {
    #[new]
    #[pyo3(signature = (settings_json, declared=None, reference=None, threads=0))]
    fn new(
        settings_json: &str,
        declared: Option<DeclaredArgs>,
        reference: Option<&[u8]>,
        threads: usize,
    ) -> PyResult<Self> {
        guarded(|| {
            if let Some((g, bounds, steps, channels, gt, _)) = &declared {
                let interval = |(lo, hi): (f64, f64)| lo.is_finite() && hi.is_finite() && lo < hi;
                if *g < 1 || *steps < 1 || *channels < 1 {
                    return Err(value_error(format!(
                        "genotype_len, and the steps and channels of sensory_shape, must be at least 1 (got {g}, ({steps}, {channels}))"
                    )));
                }
                if !interval(*bounds) || !gt.iter().copied().all(interval) {
                    return Err(value_error(format!(
                        "gene_bounds and ground_truth_bounds must be finite intervals (lo, hi) with lo < hi (got {bounds:?} and {gt:?})"
                    )));
                }
            }
            let declared = match declared {
                Some((g, b, steps, channels, gt, fitness)) => Some(DeclaredSpec {
                    genotype_len: g,
                    gene_bounds: b,
                    steps,
                    channels,
                    ground_truth: gt,
                    fitness_bounds: match fitness {
                        Some((lo, hi)) => Some(FitnessBounds::new(lo, hi).map_err(value_error)?),
                        None => None,
                    },
                }),
                None => None,
            };
            let reference = match reference {
                Some(r) => Some(floats(r)?.chunks_exact(2).map(|p| [p[0], p[1]]).collect()),
                None => None,
            };
            Self::build(settings_json, declared, reference, threads, None).map_err(to_py)
        })
    }

    /// The next genotypes: (bytes of float64, rows, genes per row).
    fn ask<'py>(&mut self, py: Python<'py>) -> PyResult<(Bound<'py, PyBytes>, usize, usize)> {
        guarded(|| {
            let genotypes = self.inner.ask().map_err(|e| to_py(e.into()))?;
            self.asked = Some(genotypes.len());
            let g = self.inner.task().genotype_len();
            let n = genotypes.len();
            Ok((bytes(py, genotypes.into_iter().flatten()), n, g))
        })
    }

    #[pyo3(signature = (sensory, n, ground_truth=None, alive=None, fitness=None))]
    fn tell<'py>(
        &mut self,
        py: Python<'py>,
        sensory: &[u8],
        n: usize,
        ground_truth: Option<&[u8]>,
        alive: Option<Vec<bool>>,
        fitness: Option<&[u8]>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        guarded(|| {
            let Some(expected) = self.asked else {
                return Err(value_error(
                    "tell was called without an ask; ask for the genotypes to evaluate first",
                ));
            };
            if n != expected {
                return Err(value_error(format!(
                    "tell got {n} rows for the {expected} genotypes asked"
                )));
            }
            let rows = self.rows(&floats(sensory)?, n)?;
            let settings = self.inner.settings();
            let reads_truth = settings.variant == aurora::descriptor::Variant::Handcoded
                || self.reference.is_some();
            if ground_truth.is_none() && reads_truth {
                return Err(value_error(format!(
                    "this search reads the ground truth (the handcoded variant, or a reference for the metrics): tell it with ground_truth of shape ({n}, 2)"
                )));
            }
            let truths = match ground_truth {
                Some(g) => {
                    let g = floats(g)?;
                    if g.len() != 2 * n {
                        return Err(value_error(format!(
                            "ground_truth must have shape ({n}, 2); got {} values",
                            g.len()
                        )));
                    }
                    g.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
                }
                None => vec![[0.0; 2]; n],
            };
            let alive = alive.unwrap_or_else(|| vec![true; n]);
            if alive.len() != n {
                return Err(value_error(format!(
                    "alive must have shape ({n},); got {} values",
                    alive.len()
                )));
            }
            let fitness: Vec<Option<f64>> = match fitness {
                Some(f) => {
                    let f = floats(f)?;
                    if f.len() != n {
                        return Err(value_error(format!(
                            "fitness must have shape ({n},); got {} values",
                            f.len()
                        )));
                    }
                    f.into_iter().map(Some).collect()
                }
                None => vec![None; n],
            };
            let evaluations = rows
                .into_iter()
                .zip(truths)
                .zip(alive)
                .zip(fitness)
                .map(|(((sensory, ground_truth), live), fitness)| {
                    live.then_some(Evaluation {
                        sensory,
                        ground_truth,
                        fitness,
                    })
                })
                .collect();
            let stats = self.inner.tell(evaluations).map_err(|e| to_py(e.into()))?;
            self.asked = None;
            self.after_tell(py, stats.as_ref())?;
            stats.map(|s| Self::stats(py, &s)).transpose()
        })
    }

    /// One round with the built-in task's own simulator.
    fn step<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        guarded(|| {
            if self.declared.is_some() {
                return Err(value_error(
                    "step needs a built-in task; a task of your own is driven by ask and tell",
                ));
            }
            if let Some(n) = self.asked {
                return Err(value_error(format!(
                    "step was called with {n} genotypes asked and not told; tell them first"
                )));
            }
            let inner = &mut self.inner;
            let stats = py.detach(|| inner.step());
            self.after_tell(py, stats.as_ref())?;
            stats.map(|s| Self::stats(py, &s)).transpose()
        })
    }

    /// `metrics.csv` of the generations so far (a task with a fitness gets its columns).
    fn metrics_csv(&self) -> String {
        let fitness = self.inner.task().fitness_bounds().is_some();
        aurora::experiment::output::metrics_csv(&self.records, fitness)
    }

    /// Makes `out` the search's run directory (`aurora run`'s files, written as the search
    /// goes, and the archive's sensory data); before the first ask.
    #[pyo3(signature = (out, force=false))]
    fn record_to(&mut self, out: PathBuf, force: bool) -> PyResult<()> {
        guarded(|| {
            if self.inner.is_initialised() || self.asked.is_some() || self.inner.generation > 0 {
                return Err(value_error(
                    "a run directory records a search from its start: call record_to before the first ask",
                ));
            }
            if self.run.is_some() {
                return Err(value_error(
                    "this search already records to a run directory",
                ));
            }
            let run =
                RunDirectory::create(&out, &self.inner, self.generations, force).map_err(to_py)?;
            self.run = Some(run);
            Ok(())
        })
    }

    /// Writes the run directory's final files and figures; returns its path.
    fn finish(&mut self) -> PyResult<PathBuf> {
        guarded(|| {
            let run = self.run.take().ok_or_else(|| {
                value_error("this search records to no run directory: pass out= to Search")
            })?;
            run.finish(&self.inner).map_err(to_py)
        })
    }

    /// Every training since the search was made or loaded: its numbers and its log lines.
    fn trainings<'py>(&self, py: Python<'py>) -> Vec<Bound<'py, PyDict>> {
        self.trainings.iter().map(|t| t.bind(py).clone()).collect()
    }

    #[getter]
    fn generation(&self) -> u64 {
        self.inner.generation
    }

    #[getter]
    fn threshold(&self) -> f64 {
        self.inner.archive.threshold
    }

    #[getter]
    fn genotype_len(&self) -> usize {
        self.inner.task().genotype_len()
    }

    #[getter]
    fn sensory_shape(&self) -> (usize, usize) {
        let s = self.inner.task().sensory_shape();
        (s.steps, s.channels)
    }

    #[getter]
    fn asked(&self) -> Option<usize> {
        self.asked
    }

    fn __len__(&self) -> usize {
        self.inner.archive.len()
    }

    /// Every member: genes, ground truth, descriptor and curiosity as bytes, with the sizes.
    fn data<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let members = self.inner.archive.members();
        let d = PyDict::new(py);
        d.set_item("n", members.len())?;
        d.set_item("genotype_len", self.inner.task().genotype_len())?;
        d.set_item("descriptor_dim", self.inner.archive.descriptor_dim())?;
        d.set_item(
            "genes",
            bytes(py, members.iter().flat_map(|m| m.genes.iter().copied())),
        )?;
        d.set_item(
            "ground_truth",
            bytes(py, members.iter().flat_map(|m| m.evaluation.ground_truth)),
        )?;
        d.set_item(
            "descriptor",
            bytes(
                py,
                members.iter().flat_map(|m| m.descriptor.iter().copied()),
            ),
        )?;
        d.set_item("curiosity", bytes(py, members.iter().map(|m| m.curiosity)))?;
        if self.inner.task().fitness_bounds().is_some() {
            let fitness = members
                .iter()
                .map(|m| m.evaluation.fitness.unwrap_or(f64::NAN));
            d.set_item("fitness", bytes(py, fitness))?;
        }
        Ok(d)
    }

    /// The archive as `aurora run` writes `archive.csv`.
    fn archive_csv(&self) -> String {
        aurora::experiment::output::search_archive_csv(&self.inner)
    }

    /// Latent codes of step-major sensory rows with the current encoder.
    fn encode<'py>(
        &self,
        py: Python<'py>,
        sensory: &[u8],
        n: usize,
    ) -> PyResult<Bound<'py, PyBytes>> {
        guarded(|| {
            let model = self.inner.model().ok_or_else(|| {
                value_error("encode needs a learned variant whose encoder has been trained")
            })?;
            let shape = self.inner.task().sensory_shape();
            let rows = finite_rows(&floats(sensory)?, n, shape, " for the genotypes asked")?;
            encode_rows(py, model, &rows)
        })
    }

    /// Writes the search's state (the checkpoint format) to `path`; between generations.
    /// An existing file is replaced only when it is an aurora checkpoint, or `overwrite`.
    #[pyo3(signature = (path, overwrite=false))]
    fn save(&self, path: PathBuf, overwrite: bool) -> PyResult<()> {
        guarded(|| {
            if self.asked.is_some() || !self.inner.is_initialised() {
                return Err(value_error(
                    "save works between generations: tell the genotypes asked, and save after the initial population",
                ));
            }
            if path.is_dir() {
                return Err(PyIsADirectoryError::new_err(format!(
                    "{} is a directory; give a file name",
                    path.display()
                )));
            }
            if path.exists() && !overwrite && !checkpoint::is_checkpoint_file(&path) {
                return Err(PyFileExistsError::new_err(format!(
                    "{} exists and is not an aurora checkpoint; pass overwrite=True to replace it, or choose another path",
                    path.display()
                )));
            }
            let saved = Saved {
                settings_json: self.settings_json.clone(),
                declared: self.declared.clone(),
                reference: self.reference.clone(),
            };
            let bytes = checkpoint::encode(&Checkpoint {
                config_toml: Cow::Owned(serde_json::to_string(&saved).expect("serialises")),
                records: Cow::Borrowed(&self.records),
                log: Cow::Owned(Vec::new()),
                search: self.inner.state(),
            });
            aurora::files::atomic_write(&path, &bytes).map_err(to_py)
        })
    }

    /// A search saved by `save`, continuing bit for bit.
    #[staticmethod]
    #[pyo3(signature = (path, threads=0))]
    fn load(path: PathBuf, threads: usize) -> PyResult<Self> {
        guarded(|| {
            let raw = std::fs::read(&path).map_err(|e| {
                to_py(anyhow::Error::from(e).context(format!("cannot read {}", path.display())))
            })?;
            let c = checkpoint::decode(&raw, &path.display().to_string())
                .map_err(|e| value_error(e.to_string()))?;
            let saved: Saved = serde_json::from_str(&c.config_toml).map_err(|_| {
                value_error(format!(
                    "{} is not a saved aurora_qd search",
                    path.display()
                ))
            })?;
            let mut search = Self::build(
                &saved.settings_json,
                saved.declared,
                saved.reference,
                threads,
                Some(c.search),
            )
            .map_err(to_py)?;
            search.records = c.records.into_owned();
            search.seconds_offset = search.records.last().map_or(0.0, |r| r.seconds);
            Ok(search)
        })
    }
}

fn encode_rows<'py>(
    py: Python<'py>,
    model: &Model,
    rows: &[Vec<f64>],
) -> PyResult<Bound<'py, PyBytes>> {
    let network = model.network();
    let refs: Vec<&[f64]> = rows.iter().map(Vec::as_slice).collect();
    let codes = model
        .encode_finite(network.as_ref(), &refs)
        .map_err(|row| {
            value_error(format!(
                "sensory data row {row}: its latent code is not finite: {TOO_FAR}"
            ))
        })?;
    Ok(bytes(py, codes.into_iter().flat_map(|c| c.latent)))
}

/// A saved encoder (a run's `model-<generation>.json`).
#[pyclass(module = "aurora_qd._core")]
struct Encoder {
    model: Model,
}

impl Encoder {
    /// Rows of step-major values in the model's trajectory layout; non-finite values are
    /// refused with their row.
    fn rows(&self, values: &[f64], n: usize) -> PyResult<Vec<Vec<f64>>> {
        finite_rows(values, n, self.model.scaler.shape(), "")
    }
}

#[pymethods]
impl Encoder {
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        guarded(|| {
            Model::load(&path)
                .map(|model| Self { model })
                .map_err(to_py)
        })
    }

    #[getter]
    fn sensory_shape(&self) -> (usize, usize) {
        let s = self.model.scaler.shape();
        (s.steps, s.channels)
    }

    #[getter]
    fn latent_dim(&self) -> usize {
        self.model.shape.latent
    }

    fn encode<'py>(
        &self,
        py: Python<'py>,
        sensory: &[u8],
        n: usize,
    ) -> PyResult<Bound<'py, PyBytes>> {
        guarded(|| {
            let rows = self.rows(&floats(sensory)?, n)?;
            encode_rows(py, &self.model, &rows)
        })
    }

    /// Reconstructions, step-major, in the trajectories' own units.
    fn reconstruct<'py>(
        &self,
        py: Python<'py>,
        sensory: &[u8],
        n: usize,
    ) -> PyResult<Bound<'py, PyBytes>> {
        guarded(|| {
            let rows = self.rows(&floats(sensory)?, n)?;
            let refs: Vec<&[f64]> = rows.iter().map(Vec::as_slice).collect();
            let shape = self.model.scaler.shape();
            let out = self.model.reconstruct(&refs);
            if let Some(row) = out.iter().position(|r| !r.iter().all(|v| v.is_finite())) {
                return Err(value_error(format!(
                    "sensory data row {row}: its reconstruction is not finite: {TOO_FAR}"
                )));
            }
            Ok(bytes(
                py,
                out.iter().flat_map(|r| {
                    (0..shape.steps)
                        .flat_map(move |t| (0..shape.channels).map(move |c| r[shape.index(t, c)]))
                }),
            ))
        })
    }
}

/// Checks settings as `aurora run` would; returns the resolved `config.toml`.
#[pyfunction]
fn check_settings(settings_json: &str) -> PyResult<String> {
    guarded(|| {
        resolve(settings_json)
            .map(|(c, _)| c.to_toml())
            .map_err(to_py)
    })
}

/// The reference distribution of the settings' built-in task (cached as for `aurora run`).
#[pyfunction]
fn reference<'py>(py: Python<'py>, settings_json: &str) -> PyResult<Bound<'py, PyBytes>> {
    guarded(|| {
        let (config, _) = resolve(settings_json).map_err(to_py)?;
        let points = py
            .detach(|| aurora::experiment::reference_points(&config))
            .map_err(to_py)?;
        Ok(bytes(py, points.into_iter().flatten()))
    })
}

/// Writes the explorer page of the run in `dir` (`aurora explore`) to `out` (`dir/explore.html`
/// when `None`), showing `snapshots` as `--snapshots` does; returns its path and the command's
/// closing line.
#[pyfunction]
#[pyo3(signature = (dir, out, force, snapshots=None))]
fn explore(
    py: Python<'_>,
    dir: PathBuf,
    out: Option<PathBuf>,
    force: bool,
    snapshots: Option<usize>,
) -> PyResult<(PathBuf, String)> {
    use aurora::plot::explore::{progress_bar, write_showing, Snapshots};
    guarded(|| {
        let (path, page) = py
            .detach(|| {
                let snapshots = Snapshots::from_count(snapshots);
                write_showing(&dir, out.as_deref(), force, snapshots, &progress_bar(true))
            })
            .map_err(to_py)?;
        Ok((path, page.summary()))
    })
}

/// Whether `dir` holds a complete run.
#[pyfunction]
fn is_complete(dir: PathBuf) -> bool {
    aurora::experiment::is_complete(Path::new(&dir))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The workspace's one version (Cargo.toml's `[workspace.package]`), which the wheel's
    // metadata also carries.
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Search>()?;
    m.add_class::<Encoder>()?;
    m.add_function(wrap_pyfunction!(run_dir, m)?)?;
    m.add_function(wrap_pyfunction!(check_settings, m)?)?;
    m.add_function(wrap_pyfunction!(reference, m)?)?;
    m.add_function(wrap_pyfunction!(is_complete, m)?)?;
    m.add_function(wrap_pyfunction!(explore, m)?)?;
    Ok(())
}
