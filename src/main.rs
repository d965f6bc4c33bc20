//! The `aurora` command line: a thin layer over the library's experiment runner.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};

use aurora::archive::threshold::ThresholdRule;
use aurora::archive::{Batch, Rule};
use aurora::descriptor::Variant;
use aurora::experiment::bench::{bench, BenchOptions};
use aurora::experiment::config::{merge, one_line, read_table, Config, Preset, TaskName};
use aurora::experiment::output::atomic_write;
use aurora::experiment::sweep::Sweep;
use aurora::experiment::{
    enum_name, install_interrupt_handler, reference_points, resume, run, Interrupted, RunOptions,
};
use aurora::metrics::reference;
use aurora::search::curiosity::Weights;
use aurora::UsageError;

#[derive(Parser)]
#[command(
    name = "aurora",
    version,
    about = "AURORA quality-diversity search with hand-coded, genotype and learned behaviour descriptors",
    long_about = "AURORA (Cully 2019) and the MSc thesis that extends it with recurrent encoders.\n\
                  `aurora run` searches the ballistic task and writes a run directory with \
                  config.toml, metrics.csv, archive.csv and reference.csv."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one search and write its run directory.
    Run(RunArgs),
    /// Continue a stopped or killed run from its last checkpoint.
    Resume(ResumeArgs),
    /// Run a grid of settings crossed with seeds; a stopped sweep continues where it stopped.
    Sweep(SweepArgs),
    /// Reproduce the thesis's experiment: every variant for several seeds.
    Reproduce(ReproduceArgs),
    /// Write the reference distribution the metrics compare against, and print its size.
    Reference(ReferenceArgs),
    /// Time whole runs and the neighbour index, and print the figures.
    Bench(BenchArgs),
}

/// Settings of a run. Precedence: these flags, then `--config FILE`, then the preset.
#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct RunArgs {
    #[command(flatten)]
    settings: SettingsArgs,
    /// Run directory [default: runs/<variant>-<preset>-s<seed>-<time>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite the run directory if it already holds a run.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    exec: ExecArgs,
}

#[derive(Args)]
struct ResumeArgs {
    /// The run directory to continue.
    dir: PathBuf,
    #[command(flatten)]
    exec: ExecArgs,
}

#[derive(Args)]
struct SweepArgs {
    /// Sweep file: `seeds = N`, a [base] table of settings and a [grid] table of lists.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Sweep directory; runs go to DIR/runs/<name>.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs at once [default: one per core].
    #[arg(long, value_name = "N", default_value_t = 0)]
    jobs: usize,
    #[command(flatten)]
    exec: ExecArgs,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct ReproduceArgs {
    /// Seeds per variant (seeds 1..=N).
    #[arg(long, value_name = "N", default_value_t = 5)]
    seeds: u64,
    /// Output directory; runs go to DIR/runs/<variant>-s<seed>.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs at once [default: one per core].
    #[arg(long, value_name = "N", default_value_t = 0)]
    jobs: usize,
    #[command(flatten)]
    settings: SettingsArgs,
    #[command(flatten)]
    exec: ExecArgs,
}

/// How runs are carried out; none of it changes their results.
#[derive(Args)]
struct ExecArgs {
    /// No progress bar or summary.
    #[arg(long, short)]
    quiet: bool,
    /// Evaluation threads per run; results do not depend on it [default: one per core].
    #[arg(long, value_name = "N", default_value_t = 0)]
    threads: usize,
    /// Generations between checkpoints (0: none); a killed run resumes from the last one.
    #[arg(long, value_name = "K", default_value_t = 100)]
    checkpoint_every: u64,
    /// Keep the checkpoints of a run once it is complete.
    #[arg(long)]
    keep_checkpoints: bool,
}

impl ExecArgs {
    fn options(&self) -> RunOptions {
        RunOptions {
            quiet: self.quiet,
            threads: self.threads,
            checkpoint_every: self.checkpoint_every,
            keep_checkpoints: self.keep_checkpoints,
            ..RunOptions::default()
        }
    }
}

/// The settings flags shared by `run` and `reproduce`.
#[derive(Args)]
struct SettingsArgs {
    /// TOML file of settings (any key of a run's config.toml; missing keys come from the
    /// preset).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Task to search.
    #[arg(long)]
    task: Option<TaskName>,
    /// How behaviour descriptors are obtained [default: handcoded].
    #[arg(long)]
    variant: Option<Variant>,
    /// Bundle of defaults: the thesis's system or Cully's original code [default: thesis].
    #[arg(long)]
    preset: Option<Preset>,
    /// Seed of the run [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Number of generations [default: 5000].
    #[arg(long, value_name = "N")]
    generations: Option<i64>,
    /// Offspring per generation [default: 200].
    #[arg(long, value_name = "N")]
    offspring: Option<i64>,
    /// Archive insertion rule [default: the preset's].
    #[arg(long)]
    rule: Option<Rule>,
    /// Compare a generation's offspring with the archive at its start or one after another
    /// [default: the preset's].
    #[arg(long)]
    batch: Option<Batch>,
    /// Novelty threshold l (fixed, or the start of an adaptive rule) [default: 0.01].
    #[arg(long, value_name = "L")]
    threshold: Option<f64>,
    /// How l is set [default: fixed for handcoded, vat for genotype].
    #[arg(long)]
    threshold_rule: Option<ThresholdRule>,
    /// ε of the archive's replacement tests, in [0, 1) [default: 0.1].
    #[arg(long, value_name = "E")]
    epsilon: Option<f64>,
    /// Curiosity wheel weights [default: the preset's].
    #[arg(long)]
    curiosity: Option<Weights>,
    /// Any other setting, as KEY=VALUE in TOML syntax (repeatable), e.g.
    /// `--set mutation_rate=0.2 --set ballistic.gene_min=0.0`.
    #[arg(long, value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Args)]
struct ReferenceArgs {
    /// The preset whose gene mapping the reference uses.
    #[arg(long, default_value = "thesis")]
    preset: Preset,
    /// Output CSV (columns gt0,gt1).
    #[arg(long, value_name = "FILE", default_value = "reference.csv")]
    out: PathBuf,
}

#[derive(Args)]
struct BenchArgs {
    /// Generations of the base runs (the thesis budget by default).
    #[arg(long, default_value_t = 5000)]
    generations: u64,
    /// Repetitions of each run; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Evaluation threads [default: one per core].
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

impl SettingsArgs {
    /// The flags given, as a table of config keys.
    fn flag_table(&self) -> Result<toml::Table, UsageError> {
        let mut t = toml::Table::new();
        for item in &self.set {
            let parsed = item
                .split_once('=')
                .and_then(|(k, v)| {
                    let k = k.trim();
                    format!("{k} = {v}")
                        .parse::<toml::Table>()
                        .or_else(|_| format!("{k} = {:?}", v.trim()).parse::<toml::Table>())
                        .ok()
                })
                .ok_or_else(|| {
                    UsageError(format!(
                        "--set {item}: expected KEY=VALUE, e.g. --set mutation_rate=0.2"
                    ))
                })?;
            merge(&mut t, parsed);
        }
        let mut put = |key: &str, v: Option<toml::Value>| {
            if let Some(v) = v {
                t.insert(key.to_string(), v);
            }
        };
        let name = |v: String| toml::Value::String(v);
        put("task", self.task.map(|v| name(enum_name(&v))));
        put("variant", self.variant.map(|v| name(enum_name(&v))));
        put("preset", self.preset.map(|v| name(enum_name(&v))));
        put("seed", self.seed.map(|v| toml::Value::Integer(v as i64)));
        put("generations", self.generations.map(toml::Value::Integer));
        put("offspring", self.offspring.map(toml::Value::Integer));
        put("rule", self.rule.map(|v| name(enum_name(&v))));
        put("batch", self.batch.map(|v| name(enum_name(&v))));
        put("threshold", self.threshold.map(toml::Value::Float));
        put(
            "threshold_rule",
            self.threshold_rule.map(|v| name(enum_name(&v))),
        );
        put("epsilon", self.epsilon.map(toml::Value::Float));
        put("curiosity", self.curiosity.map(|v| name(enum_name(&v))));
        Ok(t)
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", clap_one_line(&e.render().to_string()));
            return ExitCode::from(2);
        }
    };
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is::<Interrupted>() => {
            eprintln!("{e}");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("error: {}", one_line(&format!("{e:#}")));
            if e.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Clap's error without the usage block and the pointer to --help, on one line.
fn clap_one_line(rendered: &str) -> String {
    let kept: Vec<&str> = rendered
        .lines()
        .map(str::trim)
        .filter(|l| {
            !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information")
        })
        .collect();
    format!("{} (see --help)", kept.join(" "))
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(args) => {
            let s = &args.settings;
            let config = Config::resolve(s.config.as_deref(), s.flag_table()?)?;
            install_interrupt_handler()?;
            run(
                &config,
                &RunOptions {
                    out: args.out,
                    force: args.force,
                    ..args.exec.options()
                },
            )?;
        }
        Command::Resume(args) => {
            install_interrupt_handler()?;
            if resume(&args.dir, &args.exec.options())?.is_none() {
                println!(
                    "{} is already complete; nothing to resume",
                    args.dir.display()
                );
            }
        }
        Command::Sweep(args) => {
            let sweep = Sweep::read(&args.config)?;
            install_interrupt_handler()?;
            std::fs::create_dir_all(&args.out)?;
            atomic_write(&args.out.join("sweep.toml"), &std::fs::read(&args.config)?)?;
            sweep.execute(&args.out, args.jobs, &args.exec.options())?;
        }
        Command::Reproduce(args) => {
            let s = &args.settings;
            let mut base = match &s.config {
                Some(path) => read_table(path)?,
                None => toml::Table::new(),
            };
            merge(&mut base, s.flag_table()?);
            if base.contains_key("variant") || base.contains_key("seed") {
                return Err(UsageError(
                    "reproduce runs every variant over seeds 1..=N: leave out --variant and --seed"
                        .into(),
                )
                .into());
            }
            anyhow::ensure!(
                args.seeds >= 1,
                UsageError("--seeds must be at least 1".into())
            );
            let mut sweep = toml::Table::new();
            sweep.insert("base".into(), toml::Value::Table(base));
            let variants = Variant::value_variants()
                .iter()
                .map(|v| toml::Value::String(enum_name(v)))
                .collect();
            let mut grid = toml::Table::new();
            grid.insert("variant".into(), toml::Value::Array(variants));
            sweep.insert("grid".into(), toml::Value::Table(grid));
            sweep.insert("seeds".into(), toml::Value::Integer(args.seeds as i64));
            let sweep = Sweep::from_table(sweep)?;
            install_interrupt_handler()?;
            if !args.exec.quiet {
                eprintln!(
                    "reference distribution: {} points",
                    reference_points(&sweep.runs[0].config)?.len()
                );
            }
            sweep.execute(&args.out, args.jobs, &args.exec.options())?;
        }
        Command::Reference(args) => {
            let config = Config::preset(args.preset, Variant::Handcoded);
            let points = reference_points(&config)?;
            atomic_write(&args.out, reference::to_csv(&points).as_bytes())?;
            println!(
                "reference distribution ({} preset): {} points written to {}",
                enum_name(&args.preset),
                points.len(),
                args.out.display()
            );
        }
        Command::Bench(args) => bench(&BenchOptions {
            generations: args.generations,
            repeats: args.repeats.max(1),
            threads: args.threads,
        })?,
    }
    Ok(())
}
