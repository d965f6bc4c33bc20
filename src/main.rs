//! The `aurora` command line: a thin layer over the library's experiment runner.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};

use aurora::archive::threshold::ThresholdRule;
use aurora::archive::{Batch, Rule};
use aurora::descriptor::Variant;
use aurora::encoder::model::Model;
use aurora::encoder::EncoderKind;
use aurora::experiment::bench::{bench, BenchOptions, Suite};
use aurora::experiment::config::{merge, read_table, Config, Preset, TaskName};
use aurora::experiment::slurm;
use aurora::experiment::sweep::{self, RunState, Sweep};
use aurora::experiment::{
    install_interrupt_handler, reference_points, resume, run, Interrupted, RunError, RunOptions,
};
use aurora::files::{atomic_write, check_output, enum_name, one_line};
use aurora::metrics::reference;
use aurora::plot::CompareError;
use aurora::search::curiosity::Weights;
use aurora::search::Selector;
use aurora::UsageError;

#[derive(Parser)]
#[command(
    name = "aurora",
    version,
    about = "AURORA quality-diversity search with hand-coded, genotype and learned behaviour descriptors",
    long_about = "AURORA (Cully 2019) and the MSc thesis that extends it with recurrent encoders.\n\
                  `aurora run` searches the ballistic task and writes a run directory: \
                  config.toml, metrics.csv, archive.csv, reference.csv, figures/ and, for the \
                  learned variants, each training's log and model."
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one search and write its run directory.
    Run(RunArgs),
    /// Continue a stopped or killed run from its last checkpoint.
    Resume(ResumeArgs),
    /// Run a grid of settings crossed with seeds, here or as a Slurm job array; a stopped
    /// sweep continues where it stopped.
    Sweep(SweepArgs),
    /// Reproduce the thesis's experiment: every variant for several seeds.
    Reproduce(ReproduceArgs),
    /// Redraw a run's figures from its files into DIR/figures/.
    Plot(PlotArgs),
    /// Compare runs: one line per setting (median and IQR over seeds), and a summary table.
    Compare(CompareArgs),
    /// The thesis's analyses of a learned run's encoder.
    #[command(subcommand)]
    Analyse(AnalyseCommand),
    /// Write one self-contained HTML page of a run to look at it member by member: linked
    /// ground-truth and latent scatters, a slider over the snapshots, the metric curves, and
    /// a clicked member's trajectory with the encoder's reconstruction.
    Explore(ExploreArgs),
    /// Describe trajectories with a saved model: rows of 100 values in, bd0,bd1 rows out.
    Encode(EncodeArgs),
    /// Write the reference distribution the metrics compare against, and print its size.
    Reference(ReferenceArgs),
    /// Time whole runs, the neighbour index and the autoencoder, and print the figures.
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
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "On Slurm: `aurora sweep --config S --out DIR --backend slurm` submits one array task \
                  per run; `aurora sweep status DIR` shows where each run stands; the same command \
                  again submits only what is missing."
)]
struct SweepArgs {
    #[command(subcommand)]
    action: Option<SweepAction>,
    /// Sweep file: `seeds = N`, a [base] table of settings and a [grid] table of lists.
    #[arg(long, value_name = "FILE", required = true)]
    config: Option<PathBuf>,
    /// Sweep directory; runs go to DIR/runs/<name>.
    #[arg(long, value_name = "DIR", required = true)]
    out: Option<PathBuf>,
    /// Runs at once [default: one per core; slurm: the array's %N limit, none by default].
    #[arg(long, value_name = "N", default_value_t = 0)]
    jobs: usize,
    /// Where the runs go: threads of this process, or a Slurm job array with one task per
    /// run (DIR/slurm/sweep.sbatch, submitted with sbatch; --threads is each task's CPUs,
    /// 1 by default).
    #[arg(long, value_enum, default_value_t = Backend::Local)]
    backend: Backend,
    /// An sbatch option for the job array, as an #SBATCH line (repeatable), e.g.
    /// --sbatch-arg=--partition=short --sbatch-arg=--time=4:00:00 --sbatch-arg=--mem=2G.
    #[arg(long = "sbatch-arg", value_name = "OPTION", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
    /// Write the job script and print the sbatch command without submitting (slurm).
    #[arg(long)]
    dry_run: bool,
    /// Seconds to wait for sbatch to answer before giving up (slurm).
    #[arg(long, value_name = "SECONDS", default_value_t = slurm::SBATCH_TIMEOUT.as_secs())]
    sbatch_timeout: u64,
    #[command(flatten)]
    exec: ExecArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Backend {
    Local,
    Slurm,
}

#[derive(Subcommand)]
enum SweepAction {
    /// One line per run (complete, running, stopped at generation G, failed, not started)
    /// and the totals; exit status 0 only when every run is complete.
    Status {
        /// The sweep directory (--out of `aurora sweep`).
        dir: PathBuf,
    },
    /// Start, resume or skip one run of the sweep in DIR: what each Slurm array task runs.
    Task {
        /// The sweep directory (--out of `aurora sweep`).
        dir: PathBuf,
        /// The run's index in the sweep (0-based; the array task id).
        #[arg(long, value_name = "I")]
        index: usize,
        /// The digest of the sweep.toml the job array was submitted with (the job script
        /// passes it): the task refuses to run once the file has changed.
        #[arg(long, value_name = "HEX")]
        sweep_digest: Option<String>,
        #[command(flatten)]
        exec: ExecArgs,
    },
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct ReproduceArgs {
    /// Seeds per variant (seeds 1..=N).
    #[arg(long, value_name = "N", default_value_t = 5)]
    seeds: u64,
    /// Output directory; runs go to DIR/runs/<variant, encoder and seed>.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Runs at once [default: one per core].
    #[arg(long, value_name = "N", default_value_t = 0)]
    jobs: usize,
    /// Encoders of the learned variants, each run `incremental` and `pretrained`: the
    /// thesis's `ae` and `lstm-thesis-code`, and `lstm` (its question as the text meant it).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "ae,lstm-thesis-code,lstm"
    )]
    encoders: Vec<EncoderKind>,
    #[command(flatten)]
    settings: SettingsArgs,
    #[command(flatten)]
    exec: ExecArgs,
}

/// How runs are carried out; none of it changes their results.
#[derive(Args)]
struct ExecArgs {
    /// No progress bar or summary: a run prints its directory's path alone when it ends.
    #[arg(long, short)]
    quiet: bool,
    /// Evaluation threads per run, at most 64 or 4 per core; results do not depend on it
    /// [default: one per core].
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = thread_count)]
    threads: usize,
    /// Generations between checkpoints (0: none); a killed run resumes from the last one.
    #[arg(long, value_name = "K", default_value_t = 100)]
    checkpoint_every: u64,
    /// Keep the checkpoints of a run once it is complete.
    #[arg(long)]
    keep_checkpoints: bool,
    /// Do not draw figures at the end (`aurora plot DIR` draws them later).
    #[arg(long)]
    no_figures: bool,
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

    /// Draws a completed run's figures unless `--no-figures` was given.
    fn figures(&self, dir: &Path) -> Result<()> {
        if !self.no_figures {
            aurora::plot::draw_run(dir).context(
                "the run is complete, but its figures failed (redraw them with `aurora plot`)",
            )?;
        }
        Ok(())
    }

    /// Under `--quiet`, which silences the summary that names it, prints the finished
    /// run's directory on standard output (for a script to read).
    fn name_the_directory(&self, dir: &Path) {
        if self.quiet {
            println!("{}", dir.display());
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
    /// Task to search [default: ballistic; air-hockey defaults to 1000 generations of 128, maze to
    /// 10 000 of 128].
    #[arg(long)]
    task: Option<TaskName>,
    /// How behaviour descriptors are obtained [default: handcoded].
    #[arg(long)]
    variant: Option<Variant>,
    /// Bundle of defaults: the thesis's system (as the spec corrects it), Cully's original
    /// code, or the thesis code's own numbers (`thesis-code`: dead throws kept, its mutation
    /// and curiosity credit) [default: thesis].
    #[arg(long)]
    preset: Option<Preset>,
    /// Seed of the run, 0 to 2^63 − 1 (TOML's integers) [default: 1].
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=i64::MAX as u64))]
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
    /// How parents are drawn: the curiosity wheel, uniformly, or a roulette on novelty,
    /// on the encoder's reconstruction error (surprise), or on either by a coin each
    /// generation [default: curiosity].
    #[arg(long)]
    selector: Option<Selector>,
    /// Let the archive's rules compare the task's fitness (air-hockey: −energy); it is
    /// recorded either way.
    #[arg(long)]
    use_fitness: bool,
    /// Encoder of the learned variants [default: ae for ballistic, mlp for air-hockey].
    #[arg(long)]
    encoder: Option<EncoderKind>,
    /// Encoder training epoch cap E [default: 500; 100 for the recurrent encoders].
    #[arg(long, value_name = "E")]
    epochs: Option<i64>,
    /// Samples per optimiser step of the thesis training procedure [default: 1; 32 for lstm, gru, seq2seq].
    #[arg(long, value_name = "B")]
    batch_size: Option<i64>,
    /// Any other setting, as KEY=VALUE in TOML syntax (repeatable), e.g.
    /// `--set mutation_rate=0.2 --set ballistic.gene_min=0.0`.
    #[arg(long, value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Args)]
struct PlotArgs {
    /// The run directory.
    dir: PathBuf,
}

#[derive(Args)]
struct CompareArgs {
    /// Run directories (the seeds of one setting are pooled; runs that differ in anything else, a preset or an epoch cap, are separate lines labelled with the difference).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where the figures and summary.csv go (never inside a run directory).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace the comparison an earlier call wrote into DIR.
    #[arg(long)]
    force: bool,
}

#[derive(Subcommand)]
enum AnalyseCommand {
    /// Pass a uniform genotype grid through the final encoder and measure how much of the
    /// latent space it fills (thesis Figures 4.10, 4.14).
    LatentFill {
        /// The run directory (a learned variant).
        dir: PathBuf,
        /// Grid points per gene.
        #[arg(long, default_value_t = aurora::plot::analyse::DEFAULT_GRID_PER_GENE)]
        per_gene: usize,
    },
    /// Encode sample trajectories and time-shuffled, reversed and jittered copies: does
    /// the encoder use temporal order, and do the copies land where the task's behaviours
    /// do? (thesis Figures 4.12, 4.15; claims C18, C19). Writes DIR/figures/shuffle.csv.
    Shuffle {
        /// The run directory (a learned variant).
        dir: PathBuf,
        /// Controllers sampled from the archive.
        #[arg(long, default_value_t = aurora::plot::analyse::DEFAULT_SHUFFLE_SAMPLES)]
        samples: usize,
        /// Seed of the sampling and the shuffles.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Points per gene of the latent-fill grid the copies are measured against (a
        /// recurrent encoder's grid of 150 takes minutes); 0 leaves the grid out.
        #[arg(long, default_value_t = aurora::plot::analyse::DEFAULT_GRID_PER_GENE)]
        per_gene: usize,
    },
    /// Does the latent space keep or invert the ground truth's density? Spearman's rho of
    /// each member's mean distance to its 5 nearest neighbours in the two planes (thesis
    /// claim C3).
    Density {
        /// The run directory (a learned variant, complete).
        dir: PathBuf,
    },
    /// Is the latent archive a "donut"? The largest code-free disc around the codes'
    /// centroid, over their extent, and how many of the shuffle test's time-shuffled
    /// copies land inside it (thesis claims C16, C17, C35; draws the shuffle figure).
    Donut {
        /// The run directory (a learned variant).
        dir: PathBuf,
        /// Controllers sampled from the archive for the shuffled copies.
        #[arg(long, default_value_t = aurora::plot::analyse::DEFAULT_SHUFFLE_SAMPLES)]
        samples: usize,
        /// Seed of the sampling and the shuffles.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Args)]
struct ExploreArgs {
    /// The run directory (complete or in progress).
    dir: PathBuf,
    /// The page to write [default: DIR/explore.html]; open it in any browser, from a copy
    /// anywhere (it needs no network).
    #[arg(long, short, value_name = "FILE.html")]
    out: Option<PathBuf>,
    /// Replace the page if it exists.
    #[arg(long)]
    force: bool,
    /// Show at most K of the run's snapshots, spread evenly with the last among them; 0 shows
    /// every one [default: as many as keep the values the page is built from within 2 GB
    /// of memory: all of a ballistic run's, two of a 10 000-generation maze run's top
    /// views].
    #[arg(long, value_name = "K")]
    snapshots: Option<usize>,
    /// No progress bar or summary: the command prints the page's path alone.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Args)]
struct EncodeArgs {
    /// A model file of a run (`DIR/model-<generation>.json`).
    #[arg(long, value_name = "FILE")]
    model: PathBuf,
    /// CSV of trajectories, one per row, 100 values (x0..x49, y0..y49); a header row is
    /// skipped.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Output CSV [default: standard output]; never the model or the input file.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct ReferenceArgs {
    /// The preset whose gene mapping the reference uses.
    #[arg(long, default_value = "thesis")]
    preset: Preset,
    /// The task.
    #[arg(long, default_value = "ballistic")]
    task: TaskName,
    /// Output CSV (columns gt0,gt1).
    #[arg(long, value_name = "FILE", default_value = "reference.csv")]
    out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct BenchArgs {
    /// Generations of the base runs (the thesis budget by default).
    #[arg(long, default_value_t = 5000)]
    generations: u64,
    /// Repetitions of each run; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Evaluation threads, at most 64 or 4 per core [default: one per core].
    #[arg(long, default_value_t = 0, value_parser = thread_count)]
    threads: usize,
    /// What to measure (repeatable); `learned-run` and `phases` take minutes (size `phases`
    /// with `--generations`: 500 gives every encoder's phases in under an hour).
    #[arg(long, value_delimiter = ',', default_values = ["core", "steps", "encoder"])]
    suite: Vec<Suite>,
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
        put("selector", self.selector.map(|v| name(enum_name(&v))));
        put(
            "use_fitness",
            self.use_fitness.then_some(toml::Value::Boolean(true)),
        );
        put("encoder", self.encoder.map(|v| name(enum_name(&v))));
        let mut training = toml::Table::new();
        for (key, v) in [("epochs", self.epochs), ("batch_size", self.batch_size)] {
            if let Some(v) = v {
                if v < 1 {
                    return Err(UsageError(format!(
                        "--{} must be at least 1 (got {v})",
                        key.replace('_', "-")
                    )));
                }
                training.insert(key.into(), toml::Value::Integer(v));
            }
        }
        if !training.is_empty() {
            merge(
                &mut t,
                toml::Table::from_iter([("training".to_string(), toml::Value::Table(training))]),
            );
        }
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
    // These commands only read what the user names (and write figures or a CSV): an error
    // that is no failure of the machine is a missing or damaged input.
    let reads_inputs = matches!(
        cli.command,
        Command::Plot(_)
            | Command::Compare(_)
            | Command::Analyse(_)
            | Command::Encode(_)
            | Command::Explore(_)
    );
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            if let Some(i) = e.downcast_ref::<Interrupted>() {
                eprintln!("{e}: continue it with `aurora resume {}`", i.dir.display());
                return ExitCode::from(130);
            }
            let hint = hint(&e).map(|h| format!("; {h}")).unwrap_or_default();
            eprintln!("error: {}{hint}", one_line(&format!("{e:#}")));
            if is_usage(&e, reads_inputs) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Exit code 2 (the user must fix something: a flag, a value, a missing or damaged file, a
/// path that cannot be what it is used as) rather than 1 (the machine failed: disk full,
/// permissions).
fn is_usage(e: &anyhow::Error, reads_inputs: bool) -> bool {
    use std::io::ErrorKind;
    if e.downcast_ref::<UsageError>().is_some()
        || e.downcast_ref::<RunError>().is_some_and(RunError::is_usage)
        || e.downcast_ref::<CompareError>().is_some()
    {
        return true;
    }
    let io = e.chain().find_map(|c| c.downcast_ref::<std::io::Error>());
    match io {
        Some(io) => matches!(
            io.kind(),
            ErrorKind::NotFound
                | ErrorKind::NotADirectory
                | ErrorKind::IsADirectory
                | ErrorKind::InvalidFilename
        ),
        None => reads_inputs,
    }
}

/// What the CLI's user can do about a runner's error, in the CLI's own flags and commands.
fn hint(e: &anyhow::Error) -> Option<String> {
    if let Some(c) = e.downcast_ref::<CompareError>() {
        return match c {
            CompareError::Incomplete(dir) => Some(format!(
                "finish it with `aurora resume {}` or leave it out",
                dir.display()
            )),
            CompareError::Exists(_) => {
                Some("pass --force to replace it or choose another --out".into())
            }
            _ => None,
        };
    }
    Some(match e.downcast_ref::<RunError>()? {
        RunError::Exists(_) => "pass --force to overwrite it or choose another --out".into(),
        RunError::NoRun(dir) => format!("start one with `aurora run --out {}`", dir.display()),
        RunError::Stopped { dir, .. } => format!(
            "once that is fixed, continue it with `aurora resume {}`",
            dir.display()
        ),
        RunError::NotADirectory(_) | RunError::NotARunDirectory(_) => return None,
    })
}

/// A `--threads` value: 0 (one per core) up to [`aurora::search::check_threads`]'s limit.
fn thread_count(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|_| format!("`{s}` is not a thread count"))?;
    aurora::search::check_threads(n)?;
    Ok(n)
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

/// The sweep written into a sweep directory.
fn read_sweep_dir(dir: &Path) -> Result<Sweep> {
    let file = dir.join("sweep.toml");
    if !file.is_file() {
        return Err(UsageError(format!(
            "{} holds no sweep (no sweep.toml); start one with `aurora sweep --config FILE --out {}`",
            dir.display(),
            dir.display()
        ))
        .into());
    }
    Ok(Sweep::read(&file)?)
}

fn dispatch(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Run(args) => {
            let s = &args.settings;
            let config = Config::resolve(s.config.as_deref(), s.flag_table()?)?;
            install_interrupt_handler()?;
            let summary = run(
                &config,
                &RunOptions {
                    out: args.out,
                    force: args.force,
                    ..args.exec.options()
                },
            )?;
            args.exec.figures(&summary.dir)?;
            args.exec.name_the_directory(&summary.dir);
        }
        Command::Resume(args) => {
            install_interrupt_handler()?;
            match resume(&args.dir, &args.exec.options())? {
                Some(summary) => {
                    args.exec.figures(&summary.dir)?;
                    args.exec.name_the_directory(&summary.dir);
                }
                // A run killed while its figures were drawn is complete without them.
                None if !args.exec.no_figures && !aurora::plot::figures_complete(&args.dir) => {
                    args.exec.figures(&args.dir)?;
                    println!(
                        "{} is already complete; its figures were missing and are drawn now",
                        args.dir.display()
                    );
                }
                None => println!(
                    "{} is already complete; nothing to resume",
                    args.dir.display()
                ),
            }
        }
        Command::Sweep(SweepArgs {
            action: Some(SweepAction::Status { dir }),
            ..
        }) => {
            let sweep = read_sweep_dir(&dir)?;
            let states = sweep::states(&sweep, &dir)?;
            print!("{}", sweep::status_report(&sweep, &states));
            if states.iter().any(|s| *s != RunState::Complete) {
                return Ok(ExitCode::FAILURE);
            }
        }
        Command::Sweep(SweepArgs {
            action:
                Some(SweepAction::Task {
                    dir,
                    index,
                    sweep_digest,
                    exec,
                }),
            ..
        }) => {
            let sweep = read_sweep_dir(&dir)?;
            if let Some(digest) = &sweep_digest {
                sweep::check_digest(&dir, digest)?;
            }
            install_interrupt_handler()?;
            slurm::watch_time_limit()?;
            match sweep.execute_one(&dir, index, &exec.options()) {
                Ok(Some(s)) => exec.figures(&s.dir)?,
                Ok(None) => println!("run {index} is already complete; nothing to do"),
                Err(e) if e.is::<Interrupted>() && slurm::time_limit_near() => {
                    eprintln!("{e}");
                    slurm::requeue_self()?;
                    return Ok(ExitCode::from(130));
                }
                Err(e) => return Err(e),
            }
        }
        Command::Sweep(args) => {
            let config = args.config.clone().expect("clap requires --config");
            let out = args.out.clone().expect("clap requires --out");
            let sweep = Sweep::read(&config)?;
            if let Backend::Slurm = args.backend {
                let settings = slurm::TaskSettings {
                    jobs: args.jobs,
                    // A local sweep runs each run on one thread too.
                    threads: args.exec.threads.max(1),
                    checkpoint_every: args.exec.checkpoint_every,
                    keep_checkpoints: args.exec.keep_checkpoints,
                    figures: !args.exec.no_figures,
                    sbatch_args: args.sbatch_args,
                    sbatch_timeout: std::time::Duration::from_secs(args.sbatch_timeout),
                };
                print!(
                    "{}",
                    slurm::submit_sweep(&sweep, &config, &out, settings, args.dry_run)?
                );
                return Ok(ExitCode::SUCCESS);
            }
            if args.dry_run || !args.sbatch_args.is_empty() {
                return Err(UsageError(
                    "--dry-run and --sbatch-arg go with --backend slurm".into(),
                )
                .into());
            }
            install_interrupt_handler()?;
            // The runs' own settings first: the more precise refusal.
            sweep.check_folder(&out)?;
            sweep.record(&config, &out)?;
            let dirs = sweep.execute(&out, args.jobs, &args.exec.options(), &|dir| {
                args.exec.figures(dir)
            })?;
            println!(
                "{} runs complete in {}; `aurora compare` draws any set of them",
                dirs.len(),
                out.join("runs").display()
            );
        }
        Command::Reproduce(args) => {
            let s = &args.settings;
            let mut base = match &s.config {
                Some(path) => read_table(path)?,
                None => toml::Table::new(),
            };
            merge(&mut base, s.flag_table()?);
            if ["variant", "seed", "encoder"]
                .iter()
                .any(|k| base.contains_key(*k))
            {
                return Err(UsageError(
                    "reproduce runs every variant over seeds 1..=N: leave out --variant, --seed and --encoder (use --encoders)"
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
            // The thesis's runs: the two fixed variants, then both learned variants of
            // every encoder asked for.
            let case = |variant: Variant, encoder: Option<EncoderKind>| {
                let mut t = toml::Table::new();
                t.insert("variant".into(), toml::Value::String(enum_name(&variant)));
                if let Some(e) = encoder {
                    t.insert("encoder".into(), toml::Value::String(enum_name(&e)));
                }
                toml::Value::Table(t)
            };
            let mut cases = vec![
                case(Variant::Handcoded, None),
                case(Variant::Genotype, None),
            ];
            for e in &args.encoders {
                cases.push(case(Variant::Incremental, Some(*e)));
                cases.push(case(Variant::Pretrained, Some(*e)));
            }
            sweep.insert("cases".into(), toml::Value::Array(cases));
            sweep.insert("seeds".into(), toml::Value::Integer(args.seeds as i64));
            let sweep = Sweep::from_table(sweep)?;
            install_interrupt_handler()?;
            if !args.exec.quiet {
                eprintln!(
                    "reference distribution: {} points",
                    reference_points(&sweep.runs[0].config)?.len()
                );
            }
            let dirs = sweep.execute(&args.out, args.jobs, &args.exec.options(), &|dir| {
                args.exec.figures(dir)
            })?;
            // The sweep's own folder: its comparison is redrawn on every call.
            print!("{}", aurora::plot::compare(&dirs, &args.out, true)?);
            println!(
                "comparison figures and summary.csv written to {}",
                args.out.display()
            );
        }
        Command::Plot(args) => {
            let files = aurora::plot::draw_run(&args.dir)?;
            println!(
                "{} figures written to {}",
                files.len(),
                args.dir.join("figures").display()
            );
        }
        Command::Compare(args) => {
            print!(
                "{}",
                aurora::plot::compare(&args.dirs, &args.out, args.force)?
            );
            println!("figures and summary.csv written to {}", args.out.display());
        }
        Command::Analyse(AnalyseCommand::LatentFill { dir, per_gene }) => {
            println!("{}", aurora::plot::analyse::latent_fill(&dir, per_gene)?);
        }
        Command::Analyse(AnalyseCommand::Shuffle {
            dir,
            samples,
            seed,
            per_gene,
        }) => {
            let grid = (per_gene > 0).then_some(per_gene);
            println!(
                "{}",
                aurora::plot::analyse::shuffle_test(&dir, samples, seed, grid)?
            );
        }
        Command::Analyse(AnalyseCommand::Density { dir }) => {
            println!("{}", aurora::plot::structure::density_of_run(&dir)?);
        }
        Command::Analyse(AnalyseCommand::Donut { dir, samples, seed }) => {
            println!(
                "{}",
                aurora::plot::structure::donut_of_run(&dir, samples, seed)?
            );
        }
        Command::Explore(args) => {
            let bar = aurora::plot::explore::progress_bar(args.quiet);
            let (out, page) = aurora::plot::explore::write_showing(
                &args.dir,
                args.out.as_deref(),
                args.force,
                aurora::plot::explore::Snapshots::from_count(args.snapshots),
                &bar,
            )?;
            match args.quiet {
                true => println!("{}", out.display()),
                false => println!("{} written: {}", out.display(), page.summary()),
            }
        }
        Command::Encode(args) => {
            if let Some(out) = &args.out {
                check_output(out, args.force, &[&args.model, &args.input])?;
            }
            let model = Model::load(&args.model)?;
            let csv = model.encode_csv(&args.input)?;
            match &args.out {
                Some(path) => atomic_write(path, csv.as_bytes())?,
                None => print!("{csv}"),
            }
        }
        Command::Reference(args) => {
            check_output(&args.out, args.force, &[])?;
            let config = Config::defaults(args.preset, args.task, Variant::Handcoded, None);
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
            suites: args.suite,
        })?,
    }
    Ok(ExitCode::SUCCESS)
}
