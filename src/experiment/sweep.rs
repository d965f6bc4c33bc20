//! Sweeps: a grid of settings crossed with seeds, one run directory each, run several at a
//! time here (or one array task each on a cluster, `super::slurm`); a stopped sweep continues
//! where it stopped, and [`RunState`] says where each run stands. `aurora reproduce` is a
//! sweep over the thesis's variants.
//!
//! A sweep file is TOML:
//!
//! ```toml
//! seeds = 3                     # or a list: seeds = [1, 2, 7]
//! [base]                        # settings for every run (any config.toml key)
//! generations = 1000
//! [grid]                        # lists of values, crossed
//! variant = ["handcoded", "genotype"]
//! preset = ["thesis", "cully2019"]
//! ballistic.gene_min = [0.001, 0.05]
//! ```
//!
//! Settings that only make sense together go in `cases`, a list of tables crossed with the
//! grid and the seeds as one more dimension:
//!
//! ```toml
//! cases = [{ variant = "handcoded" }, { variant = "incremental", encoder = "lstm" }]
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use super::config::{read_toml_file, Config};
use super::{checkpoint, is_complete, lock, resume, run, slurm, RunOptions, RunSummary, STOP};
use crate::files::one_line;
use crate::UsageError;

/// One run of a sweep: its directory name and its settings (as flags over `base`).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRun {
    pub name: String,
    pub config: Config,
}

impl SweepRun {
    /// Refuses a run directory that holds a run with other settings than this one's.
    fn check(&self, runs_dir: &Path) -> Result<()> {
        let dir = runs_dir.join(&self.name);
        let config_file = dir.join("config.toml");
        if config_file.exists() {
            let existing = std::fs::read_to_string(&config_file)
                .with_context(|| format!("cannot read {}", config_file.display()))?;
            if Config::parse(&existing).ok().as_ref() != Some(&self.config) {
                return Err(UsageError(format!(
                    "{} holds a run with other settings than this sweep's; choose another sweep folder",
                    dir.display()
                ))
                .into());
            }
        }
        Ok(())
    }

    /// Starts the run in `runs_dir/<name>`, resumes it if it was stopped, or skips it
    /// (`Ok(None)`) if it is complete. `options.out` is ignored.
    fn start_or_resume(&self, runs_dir: &Path, options: &RunOptions) -> Result<Option<RunSummary>> {
        let dir = runs_dir.join(&self.name);
        let options = RunOptions {
            out: Some(dir.clone()),
            ..options.clone()
        };
        if dir.join("config.toml").exists() {
            resume(&dir, &options)
        } else {
            run(&self.config, &options).map(Some)
        }
    }
}

/// A parsed sweep file: every run it stands for.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub runs: Vec<SweepRun>,
}

/// One setting: a (possibly dotted) key and its value.
type Assignment = (Vec<String>, toml::Value);

/// A dimension of the sweep: its alternatives, each a set of settings made together.
type Dimension = Vec<Vec<Assignment>>;

/// A grid dimension: one key, one alternative per value.
fn key_dimension(path: Vec<String>, values: Vec<toml::Value>) -> Dimension {
    values
        .into_iter()
        .map(|v| vec![(path.clone(), v)])
        .collect()
}

fn dimensions(
    prefix: &[String],
    table: &toml::Table,
    out: &mut Vec<Dimension>,
) -> Result<(), UsageError> {
    for (key, value) in table {
        let mut path = prefix.to_vec();
        path.push(key.clone());
        match value {
            toml::Value::Array(values) if !values.is_empty() => {
                out.push(key_dimension(path, values.clone()))
            }
            toml::Value::Table(t) => dimensions(&path, t, out)?,
            _ => {
                return Err(UsageError(format!(
                    "sweep: grid.{} must be a non-empty list of values",
                    path.join(".")
                )))
            }
        }
    }
    Ok(())
}

fn insert_path(table: &mut toml::Table, path: &[String], value: toml::Value) {
    if let [last] = path {
        table.insert(last.clone(), value);
    } else {
        let entry = table
            .entry(path[0].clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = entry {
            insert_path(t, &path[1..], value);
        }
    }
}

/// A value as it appears in a run's directory name.
fn label(v: &toml::Value) -> String {
    let raw = match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    raw.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Refuses a sweep folder that is a file, lies inside a run directory, or holds files but
/// no `sweep.toml` (it is not a sweep folder, so nothing of a sweep goes there).
pub fn check_sweep_folder(out: &Path) -> Result<(), UsageError> {
    super::check_output_folder(out)?;
    let holds_files = std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some());
    if holds_files && !out.join("sweep.toml").is_file() {
        return Err(UsageError(format!(
            "{} is not empty and holds no sweep.toml, so it is not a sweep folder; choose a new or empty folder",
            out.display()
        )));
    }
    Ok(())
}

/// A digest of the settings a sweep file holds (its TOML table in canonical form, so that
/// comments and layout do not count): a job array records the one it was submitted with,
/// and its tasks refuse to run once the file says otherwise ([`check_digest`]).
pub fn file_digest(path: &Path) -> Result<String, UsageError> {
    let table = read_toml_file(path, "sweep file")?;
    let text = toml::to_string(&table).expect("a TOML table serialises");
    Ok(format!("{:08x}", crc32fast::hash(text.as_bytes())))
}

/// Refuses to run a task of the sweep in `out` when its `sweep.toml` no longer has the
/// `expected` digest: the run at an index may then be another run than was submitted.
pub fn check_digest(out: &Path, expected: &str) -> Result<(), UsageError> {
    let file = out.join("sweep.toml");
    if file_digest(&file)? != expected {
        return Err(UsageError(format!(
            "{} has changed since this job array was submitted, so its run indices may name other runs; restore the file, or submit the edited sweep into a new folder",
            file.display()
        )));
    }
    Ok(())
}

/// The most runs a sweep may have. Every command on a sweep (and every array task) expands
/// it, about 40 µs a run (4 s for the largest), its status is one line a run and each run a
/// folder of `runs/`; Slurm's job arrays hold 1001 tasks by default.
pub const MAX_RUNS: u128 = 100_000;

/// Refuses a sweep of more than [`MAX_RUNS`] runs, before any is made.
fn check_size(runs: u128) -> Result<(), UsageError> {
    if runs > MAX_RUNS {
        let shown = if runs == u128::MAX {
            "more than 2^128".to_string()
        } else {
            runs.to_string()
        };
        return Err(UsageError(format!(
            "sweep: {shown} runs (seeds × grid values × cases) is more than the {MAX_RUNS} a sweep may have; split it into several sweeps"
        )));
    }
    Ok(())
}

impl Sweep {
    /// Expands a sweep table into its runs: `base` and `grid` as documented above, crossed
    /// with `seeds`.
    pub fn from_table(mut table: toml::Table) -> Result<Self, UsageError> {
        let base = match table.remove("base") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t,
            Some(_) => {
                return Err(UsageError(
                    "sweep: `base` must be a table of settings".into(),
                ))
            }
        };
        let grid = match table.remove("grid") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(UsageError("sweep: `grid` must be a table of lists".into())),
        };
        let mut dims = Vec::new();
        dimensions(&[], &grid, &mut dims)?;
        match table.remove("seeds") {
            None => {}
            Some(_) if grid.contains_key("seed") => {
                return Err(UsageError(
                    "sweep: give the seeds either as `seeds` or as grid.seed, not both".into(),
                ))
            }
            Some(toml::Value::Integer(n)) if n >= 1 => {
                // Refused before its seeds are made.
                check_size(n as u128)?;
                dims.push(key_dimension(
                    vec!["seed".into()],
                    (1..=n).map(toml::Value::Integer).collect(),
                ))
            }
            Some(toml::Value::Array(seeds)) if !seeds.is_empty() => {
                dims.push(key_dimension(vec!["seed".into()], seeds))
            }
            Some(_) => {
                return Err(UsageError(
                    "sweep: `seeds` must be a count ≥ 1 or a non-empty list of seeds".into(),
                ))
            }
        }
        match table.remove("cases") {
            None => {}
            Some(toml::Value::Array(cases)) if !cases.is_empty() => {
                let mut dim = Dimension::new();
                for case in cases {
                    let toml::Value::Table(case) = case else {
                        return Err(UsageError(
                            "sweep: every entry of `cases` must be a table of settings".into(),
                        ));
                    };
                    dim.push(case.into_iter().map(|(k, v)| (vec![k], v)).collect());
                }
                // Cases come first: a sweep's runs are grouped by case.
                dims.insert(0, dim);
            }
            Some(_) => {
                return Err(UsageError(
                    "sweep: `cases` must be a non-empty list of tables of settings".into(),
                ))
            }
        }
        if let Some(key) = table.keys().next() {
            return Err(UsageError(format!(
                "sweep: unknown key `{key}`; a sweep file has `seeds`, `cases`, [base] and [grid]"
            )));
        }
        let count = dims
            .iter()
            .try_fold(1u128, |n, d| n.checked_mul(d.len() as u128))
            .unwrap_or(u128::MAX);
        check_size(count)?;
        let count = count as usize;
        let mut runs = Vec::with_capacity(count);
        let mut names = std::collections::HashSet::with_capacity(count);
        for r in 0..count {
            let mut flags = toml::Table::new();
            let mut name = Vec::new();
            // Run r's alternative in each dimension, the last dimension varying fastest.
            let mut rest = r;
            let mut combo = vec![0; dims.len()];
            for (k, alternatives) in dims.iter().enumerate().rev() {
                combo[k] = rest % alternatives.len();
                rest /= alternatives.len();
            }
            for (alternatives, &i) in dims.iter().zip(&combo) {
                for (path, value) in &alternatives[i] {
                    insert_path(&mut flags, path, value.clone());
                    name.push(format!("{}={}", path.join("."), label(value)));
                }
            }
            let name = if name.is_empty() {
                "run".into()
            } else {
                name.join("_")
            };
            if !names.insert(name.clone()) {
                return Err(UsageError(format!(
                    "sweep: run {name} appears twice (a seed or a grid value is repeated); list each once"
                )));
            }
            let config = Config::resolve_tables(base.clone(), flags)
                .map_err(|e| UsageError(format!("sweep run {name}: {}", e.0)))?;
            runs.push(SweepRun { name, config });
        }
        Ok(Self { runs })
    }

    /// Reads a sweep file.
    pub fn read(path: &Path) -> Result<Self, UsageError> {
        Self::from_table(read_toml_file(path, "sweep file")?)
    }

    /// Copies the sweep file into `out/sweep.toml` (creating `out`), where the status, the
    /// array tasks and a later call read it. A `sweep.toml` already there is kept when it
    /// stands for the same runs and refused otherwise: it is another sweep's, or the user's.
    pub fn record(&self, sweep_file: &Path, out: &Path) -> Result<()> {
        check_sweep_folder(out)?;
        let target = out.join("sweep.toml");
        if target.exists() {
            let same_file = crate::files::same_file(&target, sweep_file);
            let same_runs = Sweep::read(&target).is_ok_and(|s| s.runs == self.runs);
            if same_file || same_runs {
                return Ok(());
            }
            return Err(UsageError(format!(
                "{} holds another sweep (other runs, or not a sweep file); choose another sweep folder",
                target.display()
            ))
            .into());
        }
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let text = std::fs::read(sweep_file)
            .with_context(|| format!("cannot read {}", sweep_file.display()))?;
        crate::files::atomic_write(&target, &text)
    }

    /// Refuses a sweep folder `out` if any of its run directories holds other settings.
    pub fn check_folder(&self, out: &Path) -> Result<()> {
        let runs_dir = out.join("runs");
        self.runs.iter().try_for_each(|r| r.check(&runs_dir))
    }

    /// Starts, resumes or skips run `index` of the sweep written into `out` (what one array
    /// task of a cluster backend does). `Ok(None)`: it was already complete.
    pub fn execute_one(
        &self,
        out: &Path,
        index: usize,
        options: &RunOptions,
    ) -> Result<Option<RunSummary>> {
        let Some(r) = self.runs.get(index) else {
            return Err(UsageError(format!(
                "run index {index} is out of range: the sweep in {} has {} runs (0 to {})",
                out.display(),
                self.runs.len(),
                self.runs.len() - 1
            ))
            .into());
        };
        check_sweep_folder(out)?;
        let runs_dir = out.join("runs");
        r.check(&runs_dir)?;
        if !options.quiet {
            eprintln!("run {index}: {}", runs_dir.join(&r.name).display());
        }
        r.start_or_resume(&runs_dir, options)
    }

    /// Runs every run not yet complete, `jobs` at a time (0: one per core), each into
    /// `out/runs/<name>`; complete ones are skipped and stopped ones resumed. Returns the
    /// run directories in sweep order. `finished` is called on each run this call completes
    /// (the CLI draws its figures there).
    pub fn execute(
        &self,
        out: &Path,
        jobs: usize,
        options: &RunOptions,
        finished: &(dyn Fn(&Path) -> Result<()> + Sync),
    ) -> Result<Vec<PathBuf>> {
        super::check_output_folder(out)?;
        // Each job is a thread of this process: as many as `--threads` may be.
        crate::search::check_threads(jobs).map_err(|e| UsageError(format!("--jobs: {e}")))?;
        let runs_dir = out.join("runs");
        std::fs::create_dir_all(&runs_dir)
            .with_context(|| format!("cannot create {}", runs_dir.display()))?;
        // One local sweep at a time per folder: a second would find its runs locked.
        let _lock = lock::RunLock::acquire_named(out, "sweep folder")?;
        // Refuse before running anything if a directory holds other settings.
        self.check_folder(out)?;
        let todo: Vec<&SweepRun> = self
            .runs
            .iter()
            .filter(|r| !is_complete(&runs_dir.join(&r.name)))
            .collect();
        let quiet = options.quiet;
        if !quiet {
            eprintln!(
                "{} runs: {} complete, {} to run, into {}",
                self.runs.len(),
                self.runs.len() - todo.len(),
                todo.len(),
                runs_dir.display()
            );
        }
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            let bar = ProgressBar::new(todo.len() as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:30} runs {pos}/{len} | ETA {eta}",
                )
                .expect("valid template"),
            );
            bar
        };
        let failures = Mutex::new(Vec::new());
        let jobs = if jobs == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            jobs
        };
        // Plain threads pulling runs off a shared counter: a rayon pool here would let a
        // worker waiting on its run's evaluation pool steal a whole other run onto its stack.
        let next = AtomicUsize::new(0);
        let work = || loop {
            let i = next.fetch_add(1, Ordering::SeqCst);
            let Some(r) = todo.get(i) else { break };
            if STOP.load(Ordering::SeqCst) {
                break;
            }
            let run_options = RunOptions {
                quiet: true,
                threads: 1,
                ..options.clone()
            };
            let result = r
                .start_or_resume(&runs_dir, &run_options)
                .and_then(|s| match s {
                    Some(s) => finished(&s.dir).map(|()| Some(s)),
                    None => Ok(None),
                });
            match result {
                Ok(Some(s)) => bar.println(format!(
                    "done {}: archive {}, KLC mean {:.4}, {:.1} s",
                    r.name, s.last.size, s.last.klc_mean, s.last.seconds
                )),
                Ok(None) => {}
                Err(e) => failures
                    .lock()
                    .expect("no panics while holding the lock")
                    .push(format!("{}: {}", r.name, one_line(&format!("{e:#}")))),
            }
            bar.inc(1);
        };
        std::thread::scope(|scope| {
            for _ in 0..jobs.min(todo.len()) {
                scope.spawn(work);
            }
        });
        bar.finish_and_clear();
        if STOP.load(Ordering::SeqCst) {
            return Err(UsageError(format!(
                "sweep interrupted; the runs are saved: run the same command again to continue into {}",
                out.display()
            ))
            .into());
        }
        let failures = failures
            .into_inner()
            .expect("no panics while holding the lock");
        if !failures.is_empty() {
            anyhow::bail!(
                "{} of {} runs failed: {}",
                failures.len(),
                todo.len(),
                failures.join("; ")
            );
        }
        Ok(self.runs.iter().map(|r| runs_dir.join(&r.name)).collect())
    }
}

/// Where one run of a sweep stands, as `aurora sweep status` reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Its `archive.csv` is written.
    Complete,
    /// A live process holds its lock.
    Running(lock::Holder),
    /// Started, and stopped (a signal, a kill, a time limit) after its newest checkpoint, if
    /// it has one; `sweep` or a resubmission resumes it from there. `slurm`: Slurm's last
    /// word in the task's log, when it had the last word (it killed the task).
    Stopped {
        generation: Option<u64>,
        slurm: Option<String>,
    },
    /// Stopped with an error: the last line of its array task's log.
    Failed(String),
    NotStarted,
}

impl RunState {
    /// Reads the state of the run in `dir`; `log` is the log of the cluster task that ran it
    /// (a local sweep has none).
    pub fn of(dir: &Path, log: &Path) -> Result<Self> {
        if is_complete(dir) {
            return Ok(Self::Complete);
        }
        if let Some(holder) = lock::holder(dir)? {
            return Ok(Self::Running(holder));
        }
        let last_line = std::fs::read_to_string(log).ok().and_then(|text| {
            text.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        });
        match last_line {
            // Also before its config is written (an unreadable sweep, a full disk).
            Some(line) if line.starts_with("error:") => Ok(Self::Failed(line.trim().to_string())),
            _ if !dir.join("config.toml").exists() => Ok(Self::NotStarted),
            line => Ok(Self::Stopped {
                generation: checkpoint::newest_generation(dir)?,
                // Out of memory, a cancellation, a time limit reached without a checkpoint.
                slurm: line.filter(|l| l.starts_with("slurmstepd")),
            }),
        }
    }

    fn describe(&self) -> String {
        match self {
            Self::Complete => "complete".into(),
            Self::Running(holder) => match holder.describe() {
                Some(who) => format!("running ({who})"),
                None => "running".into(),
            },
            Self::Stopped { generation, slurm } => {
                let mut text = match generation {
                    Some(g) => format!("stopped at generation {g}"),
                    None => "stopped before its first checkpoint".into(),
                };
                if let Some(line) = slurm {
                    text += &format!(" ({})", line.trim());
                }
                text
            }
            Self::Failed(line) => format!("failed: {line}"),
            Self::NotStarted => "not started".into(),
        }
    }
}

/// The state of every run of the sweep in `out`, in sweep order.
pub fn states(sweep: &Sweep, out: &Path) -> Result<Vec<RunState>> {
    let runs_dir = out.join("runs");
    (sweep.runs.iter().enumerate())
        .map(|(i, r)| RunState::of(&runs_dir.join(&r.name), &slurm::task_log(out, i)))
        .collect()
}

/// `aurora sweep status`: one line per run, then the totals.
pub fn status_report(sweep: &Sweep, states: &[RunState]) -> String {
    let width = sweep.runs.iter().map(|r| r.name.len()).max().unwrap_or(0);
    let mut text = String::new();
    for (r, state) in sweep.runs.iter().zip(states) {
        text += &format!("{:width$}  {}\n", r.name, state.describe());
    }
    let count = |f: fn(&RunState) -> bool| states.iter().filter(|s| f(s)).count();
    text += &format!(
        "{} runs: {} complete, {} running, {} stopped, {} failed, {} not started\n",
        states.len(),
        count(|s| matches!(s, RunState::Complete)),
        count(|s| matches!(s, RunState::Running(_))),
        count(|s| matches!(s, RunState::Stopped { .. })),
        count(|s| matches!(s, RunState::Failed(_))),
        count(|s| matches!(s, RunState::NotStarted)),
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_seed_or_value_is_named() {
        for text in [
            "seeds = [1, 1]\n",
            "seeds = 1\n[grid]\nvariant = [\"genotype\", \"genotype\"]\n",
        ] {
            let err = Sweep::from_table(text.parse().unwrap()).unwrap_err().0;
            assert!(err.contains("appears twice"), "{err}");
        }
    }
    use crate::archive::Rule;

    fn sweep(text: &str) -> Result<Sweep, UsageError> {
        Sweep::from_table(text.parse().unwrap())
    }

    #[test]
    fn grid_is_crossed_with_seeds() {
        let s = sweep(
            "seeds = 2\n[base]\ngenerations = 10\n[grid]\nrule = [\"thesis\", \"cully2019\"]\nballistic.gene_min = [0.0, 0.05]\n",
        )
        .unwrap();
        assert_eq!(s.runs.len(), 2 * 2 * 2);
        assert!(s.runs.iter().all(|r| r.config.generations == 10));
        let names: Vec<&str> = s.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names[0], "ballistic.gene_min=0.0_rule=thesis_seed=1");
        assert_eq!(names[7], "ballistic.gene_min=0.05_rule=cully2019_seed=2");
        let last = &s.runs[7].config;
        assert_eq!(
            (last.ballistic.gene_min, last.search.rule, last.search.seed),
            (0.05, Rule::Cully2019, 2)
        );
        // Names are unique.
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
    }

    #[test]
    fn cases_are_crossed_as_one_dimension() {
        let s = sweep(
            "seeds = 2\ncases = [{ variant = \"handcoded\" }, { variant = \"incremental\", encoder = \"gru\" }]\n[grid]\nrule = [\"thesis\", \"cully2019\"]\n",
        )
        .unwrap();
        assert_eq!(s.runs.len(), 2 * 2 * 2);
        let names: Vec<&str> = s.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names[0], "variant=handcoded_rule=thesis_seed=1");
        assert_eq!(
            names[7],
            "encoder=gru_variant=incremental_rule=cully2019_seed=2"
        );
        use crate::descriptor::Variant;
        use crate::encoder::EncoderKind;
        let last = &s.runs[7].config;
        assert_eq!(
            (last.search.variant, last.search.encoder),
            (Variant::Incremental, Some(EncoderKind::Gru))
        );
        // The recurrent encoder's epoch cap came with it.
        assert_eq!(last.search.training.epochs, 100);
        assert_eq!(s.runs[0].config.search.encoder, None);
        assert!(sweep("cases = [1]\n").unwrap_err().0.contains("cases"));
        assert!(sweep("cases = []\n").unwrap_err().0.contains("cases"));
    }

    #[test]
    fn run_states_come_from_the_run_directory_its_lock_and_its_log() {
        let t = tempfile::tempdir().unwrap();
        let (dir, log) = (t.path().join("run"), t.path().join("0.out"));
        let state = || RunState::of(&dir, &log).unwrap();
        assert_eq!(state(), RunState::NotStarted);
        std::fs::write(&log, "run 0: x\nerror: cannot read x.toml\n").unwrap();
        assert_eq!(
            state(),
            RunState::Failed("error: cannot read x.toml".into())
        );
        std::fs::remove_file(&log).unwrap();
        std::fs::create_dir(&dir).unwrap();
        let lock = lock::RunLock::acquire(&dir).unwrap();
        assert!(matches!(state(), RunState::Running(h) if h.pid == Some(std::process::id())));
        // A lock file alone is what a run killed before writing its config leaves.
        drop(lock);
        assert_eq!(state(), RunState::NotStarted);
        std::fs::write(dir.join("config.toml"), "").unwrap();
        assert_eq!(state().describe(), "stopped before its first checkpoint");
        std::fs::create_dir(dir.join("checkpoints")).unwrap();
        std::fs::write(dir.join("checkpoints").join("g00000040.ckpt"), "").unwrap();
        std::fs::write(&log, "run 0: x\ninterrupted after generation 40; …\n").unwrap();
        assert_eq!(state().describe(), "stopped at generation 40");
        let killed = "slurmstepd: error: Detected 1 oom_kill event in StepId=7.batch.";
        std::fs::write(&log, format!("run 0: x\n{killed}\n")).unwrap();
        assert_eq!(
            state(),
            RunState::Stopped {
                generation: Some(40),
                slurm: Some(killed.into())
            }
        );
        assert_eq!(
            state().describe(),
            format!("stopped at generation 40 ({killed})")
        );
        std::fs::write(&log, "run 0: x\nerror: cannot write x: disk full\n\n").unwrap();
        assert_eq!(
            state(),
            RunState::Failed("error: cannot write x: disk full".into())
        );
        std::fs::write(dir.join("archive.csv"), "").unwrap();
        assert_eq!(state(), RunState::Complete);
    }

    #[test]
    fn bad_sweeps_are_named() {
        assert!(sweep("seeds = 0\n").unwrap_err().0.contains("seeds"));
        assert!(sweep("[grid]\nrule = \"thesis\"\n")
            .unwrap_err()
            .0
            .contains("grid.rule"));
        assert!(sweep("[grid]\nrule = [\"nope\"]\n")
            .unwrap_err()
            .0
            .contains("rule"));
        assert!(sweep("other = 1\n").unwrap_err().0.contains("other"));
        assert!(sweep("[base]\ngenerations = 0\n")
            .unwrap_err()
            .0
            .contains("generations"));
    }

    #[test]
    fn sweeps_too_large_are_refused_before_their_runs_are_made() {
        let msg = sweep("seeds = 10000000000\n").unwrap_err().0;
        assert_eq!(
            msg,
            "sweep: 10000000000 runs (seeds × grid values × cases) is more than the 100000 a sweep may have; split it into several sweeps"
        );
        // 400 seeds × 300 values.
        let values: Vec<String> = (0..300).map(|v| v.to_string()).collect();
        let text = format!(
            "seeds = 400\n[grid]\nreference_seed = [{}]\n",
            values.join(", ")
        );
        assert!(sweep(&text).unwrap_err().0.contains("120000 runs"));
        // 40 keys of 10 values: 10⁴⁰ runs, more than a u128 counts.
        let grid: String = (0..40)
            .map(|k| format!("k{k} = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\n"))
            .collect();
        let msg = sweep(&format!("[grid]\n{grid}")).unwrap_err().0;
        assert!(msg.contains("more than 2^128 runs"), "{msg}");
    }
}

/// Sweep files under random input: each expands into at most [`MAX_RUNS`] runs of unique
/// names and valid settings, or is refused in one line; never a panic.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    const KEYS: &[&str] = &[
        "seed",
        "variant",
        "preset",
        "generations",
        "offspring",
        "threshold",
        "rule",
        "encoder",
        "ballistic.gene_min",
        "ballistic.gene_max",
        "network.hidden",
        "nope",
    ];

    fn value() -> impl Strategy<Value = toml::Value> {
        prop_oneof![
            (-3i64..50).prop_map(toml::Value::Integer),
            any::<i64>().prop_map(toml::Value::Integer),
            prop::num::f64::ANY.prop_map(toml::Value::Float),
            prop::sample::select(vec![
                "thesis",
                "cully2019",
                "genotype",
                "incremental",
                "mlp",
                "x",
                ""
            ])
            .prop_map(|s| toml::Value::String(s.into())),
            Just(toml::Value::Table(toml::Table::new())),
        ]
    }

    fn table() -> impl Strategy<Value = toml::Table> {
        prop::collection::vec((prop::sample::select(KEYS), value()), 0..4).prop_map(|pairs| {
            let mut t = toml::Table::new();
            for (key, v) in pairs {
                let path: Vec<String> = key.split('.').map(str::to_string).collect();
                insert_path(&mut t, &path, v);
            }
            t
        })
    }

    fn list() -> impl Strategy<Value = toml::Value> {
        prop_oneof![
            prop::collection::vec(value(), 0..4).prop_map(toml::Value::Array),
            value(),
        ]
    }

    fn sweep_table() -> impl Strategy<Value = toml::Table> {
        let seeds = prop_oneof![
            (-2i64..6).prop_map(toml::Value::Integer),
            Just(toml::Value::Integer(10_000_000_000)),
            list(),
        ];
        let grid = prop::collection::vec((prop::sample::select(KEYS), list()), 0..3);
        let cases = prop::collection::vec(table().prop_map(toml::Value::Table), 0..3);
        (
            prop::option::of(seeds),
            prop::option::of(table()),
            grid,
            prop::option::of(cases),
            any::<bool>(),
        )
            .prop_map(|(seeds, base, grid, cases, stray)| {
                let mut t = toml::Table::new();
                if let Some(s) = seeds {
                    t.insert("seeds".into(), s);
                }
                if let Some(b) = base {
                    t.insert("base".into(), toml::Value::Table(b));
                }
                if !grid.is_empty() {
                    let g: toml::Table =
                        grid.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
                    t.insert("grid".into(), toml::Value::Table(g));
                }
                if let Some(c) = cases {
                    t.insert("cases".into(), toml::Value::Array(c));
                }
                if stray {
                    t.insert("stray".into(), toml::Value::Integer(1));
                }
                t
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn a_sweep_file_expands_or_is_refused_in_one_line(table in sweep_table()) {
            match Sweep::from_table(table) {
                Ok(sweep) => {
                    prop_assert!(!sweep.runs.is_empty() && sweep.runs.len() as u128 <= MAX_RUNS);
                    let mut names: Vec<&str> = sweep.runs.iter().map(|r| r.name.as_str()).collect();
                    names.sort_unstable();
                    names.dedup();
                    prop_assert_eq!(names.len(), sweep.runs.len());
                    for run in &sweep.runs {
                        let again = Config::parse(&run.config.to_toml()).ok();
                        prop_assert_eq!(again.as_ref(), Some(&run.config));
                    }
                }
                Err(UsageError(msg)) => prop_assert!(!msg.is_empty() && !msg.contains('\n'), "{}", msg),
            }
        }
    }
}
