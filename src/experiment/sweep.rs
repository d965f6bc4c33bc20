//! Sweeps: a grid of settings crossed with seeds, one run directory each, run several at a
//! time; a stopped sweep continues where it stopped. `aurora reproduce` is a sweep over the
//! thesis's variants.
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
use super::{is_complete, resume, run, RunOptions, RunSummary, STOP};
use crate::files::one_line;
use crate::UsageError;

/// One run of a sweep: its directory name and its settings (as flags over `base`).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRun {
    pub name: String,
    pub config: Config,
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
            Some(toml::Value::Integer(n)) if n >= 1 => dims.push(key_dimension(
                vec!["seed".into()],
                (1..=n).map(toml::Value::Integer).collect(),
            )),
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
        let mut combos: Vec<Vec<usize>> = vec![Vec::new()];
        for alternatives in &dims {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    (0..alternatives.len()).map(move |i| {
                        let mut c = c.clone();
                        c.push(i);
                        c
                    })
                })
                .collect();
        }
        let mut runs = Vec::with_capacity(combos.len());
        for combo in combos {
            let mut flags = toml::Table::new();
            let mut name = Vec::new();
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
        let runs_dir = out.join("runs");
        std::fs::create_dir_all(&runs_dir)
            .with_context(|| format!("cannot create {}", runs_dir.display()))?;
        // Refuse before running anything if a directory holds other settings.
        for r in &self.runs {
            let dir = runs_dir.join(&r.name);
            let config_file = dir.join("config.toml");
            if config_file.exists() {
                let existing = std::fs::read_to_string(&config_file)
                    .with_context(|| format!("cannot read {}", config_file.display()))?;
                if Config::parse(&existing).ok().as_ref() != Some(&r.config) {
                    return Err(UsageError(format!(
                        "{} holds a run with other settings than this sweep's; use another --out",
                        dir.display()
                    ))
                    .into());
                }
            }
        }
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
            let dir = runs_dir.join(&r.name);
            let run_options = RunOptions {
                out: Some(dir.clone()),
                quiet: true,
                threads: 1,
                ..options.clone()
            };
            let result: Result<Option<RunSummary>> = if dir.join("config.toml").exists() {
                resume(&dir, &run_options)
            } else {
                run(&r.config, &run_options).map(Some)
            }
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

#[cfg(test)]
mod tests {
    use super::*;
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
}
