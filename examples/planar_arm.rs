//! A task of your own, outside the crate: a planar two-link arm whose sensory data is its
//! fingertip's path (x, y and the gripper's angle, 25 steps of 3 channels), searched by
//! AURORA with the `incremental` variant through the ask/tell interface. The encoder sizes
//! itself from the task's declared shape: by default `ae`, the section-9 autoencoder over
//! the path as a 3×25 image; `--encoder lstm` (3 one-hot tokens per step into an LSTM of
//! 32, 3 values out per step into that network) learns little on this task: its trainings'
//! lines in `log.txt` say so, and `--compare` measures it.
//!
//! `cargo run --release --example planar_arm` runs 100 generations and prints the archive's
//! growth (`-- --out DIR` also writes its run directory, for `aurora plot DIR`); `-- --compare`
//! compares the learned descriptors' ground-truth grid coverage with the hand-coded ones'
//! over 3 seeds (`--encoder E`, `--generations G` for either); `tests/example.rs` runs it on
//! a shorter budget.

use std::error::Error;
use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use clap::ValueEnum;

use aurora::descriptor::Variant;
use aurora::encoder::EncoderKind;
use aurora::experiment::RunDirectory;
use aurora::search::settings::Preset;
use aurora::search::{worker_pool, GenerationStats, Search, Settings};
use aurora::task::{Evaluation, GroundTruth, Layout, SensoryShape, Task};

/// Links of length 1: the fingertip reaches anywhere within 2 of the shoulder.
const LINK: f64 = 1.0;
/// Recorded steps of a reach.
const STEPS: usize = 25;

/// The arm: genes are the two joint angles at the start and at the end of a reach, in
/// [-π, π]; the joints move from one to the other along a smooth-step profile. A reach
/// whose fingertip dips below the table (y < -1) is dead.
pub struct PlanarArm;

impl PlanarArm {
    fn fingertip(shoulder: f64, elbow: f64) -> [f64; 3] {
        let gripper = shoulder + elbow;
        [
            LINK * shoulder.cos() + LINK * gripper.cos(),
            LINK * shoulder.sin() + LINK * gripper.sin(),
            gripper,
        ]
    }
}

impl Task for PlanarArm {
    fn genotype_len(&self) -> usize {
        4
    }

    fn gene_bounds(&self) -> (f64, f64) {
        (-PI, PI)
    }

    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let path: Vec<[f64; 3]> = (0..STEPS)
            .map(|t| {
                let s = t as f64 / (STEPS - 1) as f64;
                let w = s * s * (3.0 - 2.0 * s);
                let joint = |i: usize| genes[i] + w * (genes[i + 2] - genes[i]);
                Self::fingertip(joint(0), joint(1))
            })
            .collect();
        if path.iter().any(|p| p[1] < -1.0) {
            return None;
        }
        let last = path[STEPS - 1];
        // Step after step: x0, y0, angle0, x1, …
        let sensory = path.iter().flatten().copied().collect();
        Some(Evaluation::new(sensory, [last[0], last[1]]))
    }

    fn sensory_shape(&self) -> SensoryShape {
        SensoryShape {
            steps: STEPS,
            channels: 3,
            layout: Layout::Interleaved,
        }
    }

    /// Where the reach ends, within the arm's span.
    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["Fingertip final x".into(), "Fingertip final y".into()],
            bounds: [(-2.0, 2.0), (-2.0, 2.0)],
            view: [(-2.1, 2.1), (-2.1, 2.1)],
        })
    }

    fn key(&self) -> String {
        format!("planar-arm-{STEPS}")
    }
}

/// What a search of the arm is to do: its variant, generations and seed, and the run
/// directory it writes, if any.
pub struct ArmRun<'a> {
    pub variant: Variant,
    /// The learned variants' encoder.
    pub encoder: EncoderKind,
    pub generations: u64,
    pub seed: u64,
    pub out: Option<&'a Path>,
}

/// Runs AURORA on the arm with the defaults of a task of one's own
/// ([`Settings::for_task`]: l from the initial population's descriptors, the thesis's
/// retraining schedule scaled to the generations), the learned variants with the run's
/// encoder (`lstm` with 32 hidden units and 30 epochs a training), evaluating every asked genotype
/// here; writes the run directory when asked (so `aurora plot`, `compare` and `analyse
/// shuffle` read it). Returns each generation's statistics.
pub fn search_arm(run: &ArmRun) -> Result<Vec<GenerationStats>, Box<dyn Error>> {
    let task: Arc<dyn Task> = Arc::new(PlanarArm);
    let encoder = run.variant.is_learned().then_some(run.encoder);
    let mut settings = Settings::for_task(
        Preset::Thesis,
        run.variant,
        encoder,
        task.as_ref(),
        run.generations,
    );
    settings.seed = run.seed;
    if run.encoder == EncoderKind::Lstm {
        settings.training.epochs = 30;
        settings.network.hidden = 32;
    }
    let mut search = Search::new(settings, task.clone(), worker_pool(0)?)?;
    let mut directory = match run.out {
        Some(dir) => Some(RunDirectory::create(dir, &search, run.generations, true)?),
        None => None,
    };
    let mut stats = Vec::new();
    while search.generation < run.generations {
        let genotypes = search.ask()?;
        let evaluations = genotypes.iter().map(|g| task.evaluate(g)).collect();
        let told = search.tell(evaluations)?;
        if let Some(directory) = &mut directory {
            for training in directory.record(&mut search, told.as_ref())? {
                training.lines().iter().for_each(|l| println!("{l}"));
            }
        }
        stats.extend(told);
    }
    if let Some(directory) = directory {
        println!("run directory: {}", directory.finish(&search)?.display());
    }
    Ok(stats)
}

#[allow(dead_code)] // `tests/example.rs` includes this file for `search_arm` alone.
fn main() -> Result<(), Box<dyn Error>> {
    // `--compare`: the learned run's ground-truth coverage against the hand-coded one's
    // over 3 seeds; otherwise one incremental run (`--out DIR` writes its run directory).
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
    };
    let generations = match value("--generations") {
        Some(g) => g.parse()?,
        None => 100,
    };
    let encoder = match value("--encoder") {
        Some(e) => EncoderKind::from_str(e, true)?,
        None => EncoderKind::Ae,
    };
    if args.iter().any(|a| a == "--compare") {
        let name = encoder.to_possible_value().map(|v| v.get_name().to_owned());
        println!(
            "seed | handcoded grid coverage | incremental ({}) grid coverage | ratio",
            name.unwrap_or_default()
        );
        for seed in 1..=3 {
            let coverage = |variant| -> Result<f64, Box<dyn Error>> {
                let run = ArmRun {
                    variant,
                    encoder,
                    generations,
                    seed,
                    out: None,
                };
                let last = search_arm(&run)?.pop().ok_or("no generation")?;
                Ok(last.diversity.ok_or("no ground truth")?.grid_coverage)
            };
            let (hand, learned) = (
                coverage(Variant::Handcoded)?,
                coverage(Variant::Incremental)?,
            );
            println!("{seed} | {hand:.3} | {learned:.3} | {:.2}", learned / hand);
        }
        return Ok(());
    }
    let out = value("--out").map(Path::new);
    let run = ArmRun {
        variant: Variant::Incremental,
        encoder,
        generations,
        seed: 1,
        out,
    };
    for s in search_arm(&run)? {
        if s.generation % 10 == 9 || s.dropped.is_some() {
            let coverage = s.diversity.map_or(f64::NAN, |d| d.grid_coverage);
            println!(
                "generation {:>3}: archive {:>4}, l = {:.3e}, grid coverage {coverage:.3}{}",
                s.generation,
                s.size,
                s.threshold,
                s.dropped
                    .map(|d| format!(", retrained (dropped {d})"))
                    .unwrap_or_default()
            );
        }
    }
    Ok(())
}
