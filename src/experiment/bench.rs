//! `aurora bench`: wall-clock figures for whole runs and for the neighbour index, measured
//! in one process so that ratios between them are meaningful on a shared machine.

use std::time::Instant;

use anyhow::Result;
use clap::ValueEnum;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::TaskName;
use super::config::{Config, Preset};
use super::{reference_points, run, RunOptions, RunSummary};
use crate::archive::index::{squared_distance, NeighbourIndex};
use crate::descriptor::Variant;
use crate::encoder::model::Model;
use crate::encoder::train::{train, Procedure, TrainingConfig};
use crate::task::Task;

/// A group of measurements.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Whole hand-coded and genotype runs, and the neighbour index.
    Core,
    /// The machine's peak (multiply-add loops in `f64` and `f32`, and the optimiser's
    /// square root and division per parameter), and every encoder's training step against it:
    /// time per sample, operations per sample, GFLOP/s.
    Steps,
    /// Autoencoder training epochs and descriptor batches.
    Encoder,
    /// One whole incremental run at the configured budget (minutes).
    LearnedRun,
    /// Whole runs of `--generations` of the hand-coded and genotype variants and of the
    /// incremental variant with every encoder (the recurrent ones in `f64` and `f32`),
    /// each broken into its phases: select, evaluate, describe, insert, train, re-encode
    /// and write.
    Phases,
    /// Air-hockey episodes per second, and a whole hand-coded air-hockey run at the
    /// original's budget (1000 generations × 128).
    AirHockey,
    /// Maze robot steps per second, with and without the camera image, and a whole
    /// hand-coded maze run of `--generations` × 128.
    Maze,
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub generations: u64,
    pub repeats: usize,
    pub threads: usize,
    pub suites: Vec<Suite>,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// One run of a configuration into a scratch directory, removed after.
fn run_once(config: &Config, options: &BenchOptions) -> Result<RunSummary> {
    let dir = std::env::temp_dir().join(format!("aurora-bench-{}", std::process::id()));
    let summary = run(
        config,
        &RunOptions {
            out: Some(dir.clone()),
            force: true,
            quiet: true,
            threads: options.threads,
            ..RunOptions::default()
        },
    )?;
    std::fs::remove_dir_all(&dir)?;
    Ok(summary)
}

/// Times `repeats` full runs of a configuration; returns the median seconds and final size.
fn time_run(config: &Config, options: &BenchOptions) -> Result<(f64, usize)> {
    let mut times = Vec::new();
    let mut size = 0;
    for _ in 0..options.repeats {
        let t = Instant::now();
        size = run_once(config, options)?.last.size;
        times.push(t.elapsed().as_secs_f64());
    }
    Ok((median(times), size))
}

/// One timed run of a configuration (the long runs are not repeated).
fn time_once(config: &Config, options: &BenchOptions) -> Result<(f64, usize)> {
    let once = BenchOptions {
        repeats: 1,
        ..options.clone()
    };
    time_run(config, &once)
}

/// Nearest-two queries per second through the index and by brute force, over `n` points.
fn index_throughput(n: usize) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let points: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    let queries: Vec<[f64; 2]> = (0..20_000)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    let mut index = NeighbourIndex::new(2);
    points.iter().for_each(|p| index.push(p));
    let t = Instant::now();
    let mut check = 0.0;
    for q in &queries {
        check += index.nearest(q, 2, None)[1].0;
    }
    let tree = queries.len() as f64 / t.elapsed().as_secs_f64();
    let brute_queries = &queries[..2_000];
    let t = Instant::now();
    for q in brute_queries {
        let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
        for p in &points {
            let d = squared_distance(q, p);
            if d < a {
                (a, b) = (d, a);
            } else if d < b {
                b = d;
            }
        }
        check -= b.sqrt();
    }
    let brute = brute_queries.len() as f64 / t.elapsed().as_secs_f64();
    std::hint::black_box(check);
    (tree, brute)
}

/// Runs the benchmark and prints its figures.
pub fn bench(options: &BenchOptions) -> Result<()> {
    for suite in &options.suites {
        match suite {
            Suite::Core => core(options)?,
            Suite::Steps => steps(options)?,
            Suite::Encoder => encoder(options),
            Suite::LearnedRun => learned_run(options)?,
            Suite::Phases => phases(options)?,
            Suite::AirHockey => air_hockey(options)?,
            Suite::Maze => maze(options)?,
        }
    }
    Ok(())
}

/// The sensory data of `n` live random throws of the thesis's ballistic task.
fn ballistic_trajectories(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let task = Config::preset(Preset::Thesis, Variant::Handcoded).ballistic;
    std::iter::repeat_with(|| {
        let genes = [
            rng.random_range(0.001..0.999),
            rng.random_range(0.001..0.999),
        ];
        task.evaluate(&genes)
    })
    .flatten()
    .take(n)
    .map(|e| e.sensory)
    .collect()
}

/// The best of a few timings of `measure` (which returns its work and takes its time):
/// work per second. The best, not the median: a peak on a shared machine is its least
/// disturbed run.
fn best_rate(mut measure: impl FnMut() -> f64) -> f64 {
    (0..5)
        .map(|_| {
            let t = Instant::now();
            let work = measure();
            work / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

/// The machine's peak and every encoder's training step against it ([`Suite::Steps`]).
fn steps(options: &BenchOptions) -> Result<()> {
    use crate::encoder::isa::{Isa, Width};
    use crate::encoder::train::{Adagrad, STEP_OPERATIONS};
    use crate::encoder::{EncoderKind, Precision, Shape};
    let pool = crate::search::worker_pool(options.threads)?;
    let threads = pool.current_num_threads();
    let isa = Isa::best();
    const ROUNDS: usize = 1 << 21;
    let peak = |width| {
        let one = best_rate(|| isa.multiply_adds(width, ROUNDS) as f64);
        let all = best_rate(|| {
            pool.broadcast(|_| isa.multiply_adds(width, ROUNDS))
                .iter()
                .sum::<usize>() as f64
        });
        (one, all)
    };
    let (peak64, peak32) = (peak(Width::F64), peak(Width::F32));
    // The optimiser alone on one thread, for the section-9 network's parameter count.
    let single = crate::search::worker_pool(1)?;
    let parameters = crate::encoder::network::Dims::POINTS.parameter_count();
    let (mut params, grads) = (vec![0.5; parameters], vec![1e-3; parameters]);
    let mut adagrad = Adagrad::new(0.1, parameters);
    let updates = best_rate(|| {
        single.install(|| {
            for _ in 0..200 {
                adagrad.step(&mut params, &grads, 0.1, 5.0);
            }
        });
        (200 * parameters) as f64
    });
    println!(
        "peak ({isa:?}, multiply-add chains): f64 {:.1} GFLOP/s on one core, {:.1} on {threads} threads; f32 {:.1} and {:.1}. Adagrad (square root and division per parameter): {:.2} ns per parameter on one core",
        peak64.0 * 1e-9,
        peak64.1 * 1e-9,
        peak32.0 * 1e-9,
        peak32.1 * 1e-9,
        1e9 / updates
    );
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let trajectories = ballistic_trajectories(2048, &mut rng);
    let data: Vec<&[f64]> = trajectories.iter().map(|t| t.as_slice()).collect();
    let layout = crate::task::SensoryShape::points(crate::task::Layout::Blocks);
    // `cnn` reads the maze's final top views, of 256 random controllers.
    let maze: std::sync::Arc<dyn crate::task::Task> =
        std::sync::Arc::new(crate::task::maze::Maze::default());
    let views: Vec<Vec<f64>> = pool.install(|| {
        use rayon::prelude::*;
        maze.design(256, 0)
            .into_par_iter()
            .filter_map(|genes| maze.evaluate(&genes))
            .map(|e| e.sensory)
            .collect()
    });
    let view_data: Vec<&[f64]> = views.iter().map(Vec::as_slice).collect();
    println!(
        "training steps at each encoder's default batch ({threads} threads; an epoch: the medians of {} trainings of 3 and of 1 epochs, their difference halved); operations per sample = 2 x multiply-adds forward and backward + {STEP_OPERATIONS} x parameters / batch:",
        options.repeats
    );
    let cases = [
        (EncoderKind::Ae, Precision::F64, 2048),
        (EncoderKind::Mlp, Precision::F64, 2048),
        (EncoderKind::Lstm, Precision::F64, 512),
        (EncoderKind::Lstm, Precision::F32, 512),
        (EncoderKind::Gru, Precision::F64, 512),
        (EncoderKind::Gru, Precision::F32, 512),
        (EncoderKind::Seq2seq, Precision::F64, 512),
        (EncoderKind::Seq2seq, Precision::F32, 512),
        (EncoderKind::Cnn, Precision::F64, 256),
    ];
    for (kind, precision, n) in cases {
        let shape = Shape {
            precision,
            ..Shape::default()
        };
        let batch = kind.default_batch_size();
        // `cnn` as the paper runs it: a 10-dimensional code.
        let (data, layout, shape) = if kind == EncoderKind::Cnn {
            let paper = Shape {
                latent: crate::encoder::cnn::Cnn::PAPER.latent,
                ..shape
            };
            (&view_data, maze.sensory_shape(), paper)
        } else {
            (&data, layout, shape)
        };
        let mut model = Model::initial(kind, &shape, layout, &mut rng, data.iter().copied());
        let network = model.network();
        // A training's fixed costs (scaling, buffers, the optimiser's state) are not a
        // step's: time trainings of one and of three epochs and take the difference.
        let mut time = |epochs| {
            let config = TrainingConfig {
                epochs,
                batch_size: batch,
                ..TrainingConfig::preset(Procedure::Thesis)
            };
            let times = (0..options.repeats)
                .map(|_| {
                    let t = Instant::now();
                    pool.install(|| train(&mut model, &data[..n], &config, false, &mut rng));
                    t.elapsed().as_secs_f64()
                })
                .collect();
            median(times)
        };
        let (one, three) = (time(1), time(3));
        let per_sample = (three - one).max(0.0) / (2 * n) as f64;
        let m = network.multiply_adds(data[0].len());
        let p = network.parameter_count() as u64;
        let operations = 2 * (m.forward + m.backward) + STEP_OPERATIONS * p / batch as u64;
        let gflops = operations as f64 / per_sample * 1e-9;
        let (one, all) = match precision {
            Precision::F64 => peak64,
            Precision::F32 => peak32,
        };
        println!(
            "  {:8} {} batch {batch:>2}: {:8.2} µs per sample, {operations:>9} operations ({} + {} multiply-adds, {p} parameters): {gflops:5.2} GFLOP/s, {:4.1} % of one core's peak, {:4.1} % of {threads}; Adagrad alone {:.2} µs per sample on one core",
            crate::files::enum_name(&kind),
            crate::files::enum_name(&precision),
            per_sample * 1e6,
            m.forward,
            m.backward,
            100.0 * gflops * 1e9 / one,
            100.0 * gflops * 1e9 / all,
            p as f64 / batch as f64 / updates * 1e6,
        );
    }
    Ok(())
}

/// Epoch and inference timings of every encoder on ballistic trajectories.
fn encoder(options: &BenchOptions) {
    use crate::encoder::{EncoderKind, Precision, Shape};
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let trajectories = ballistic_trajectories(5000, &mut rng);
    let data: Vec<&[f64]> = trajectories.iter().map(|t| t.as_slice()).collect();
    let pool = match crate::search::worker_pool(options.threads) {
        Ok(pool) => pool,
        Err(e) => return eprintln!("encoder bench: {e:#}"),
    };
    println!(
        "encoders on ballistic trajectories, one training of one epoch ({} threads: batches above the network's chunk, 8 or 16 in f32, split their gradient; descriptors one thread), median of {}:",
        pool.current_num_threads(),
        options.repeats
    );
    let precisions = [Precision::F64, Precision::F32];
    // Every encoder that reads trajectories (`cnn` reads images).
    let points = crate::task::SensoryShape::points(crate::task::Layout::Blocks);
    let readers = EncoderKind::value_variants()
        .iter()
        .filter(|&&kind| Shape::fits(kind, points).is_ok());
    let cases = readers.flat_map(|&kind| {
        let recurrent = kind.trains_recurrent();
        let n = if recurrent { 2 } else { 1 };
        precisions[..n].iter().map(move |&p| (kind, p, recurrent))
    });
    for (kind, precision, recurrent) in cases {
        let kind = &kind;
        let shape = Shape {
            precision,
            ..Shape::default()
        };
        let name = if recurrent {
            format!(
                "{} {}",
                crate::files::enum_name(kind),
                crate::files::enum_name(&precision)
            )
        } else {
            crate::files::enum_name(kind)
        };
        let initial = Model::initial(*kind, &shape, points, &mut rng, data.iter().copied());
        for batch_size in [1, 32, 256] {
            // Batch 1 of the recurrent encoders, and `lstm-thesis-code` (whose cost is the
            // decode before the first epoch), are timed on 500 samples and scaled to 5000;
            // the rest on all 5000, so that a training's fixed costs are not multiplied.
            let scaled = kind.is_recurrent() && (batch_size == 1 || !kind.trains_recurrent());
            let n = if scaled { 500 } else { 5000 };
            let config = TrainingConfig {
                epochs: 1,
                batch_size,
                ..TrainingConfig::preset(Procedure::Thesis)
            };
            let mut model = initial.clone();
            let times: Vec<f64> = (0..options.repeats)
                .map(|_| {
                    let t = Instant::now();
                    pool.install(|| train(&mut model, &data[..n], &config, false, &mut rng));
                    t.elapsed().as_secs_f64()
                })
                .collect();
            let secs = median(times) * 5000.0 / n as f64;
            println!(
                "  {name:16} one epoch over 5000 samples, batch {batch_size:>3}: {:9.1} ms ({:.1} µs per sample)",
                secs * 1e3,
                secs * 1e6 / 5000.0
            );
        }
        let network = initial.network();
        let times: Vec<f64> = (0..options.repeats.max(5))
            .map(|i| {
                let batch = &data[(i * 200) % 4800..][..200];
                let t = Instant::now();
                let (p, scaler) = (&initial.parameters, &initial.scaler);
                let codes = Model::encode_with(network.as_ref(), p, scaler, batch);
                std::hint::black_box(codes);
                t.elapsed().as_secs_f64()
            })
            .collect();
        println!(
            "  {name:16} descriptors and reconstruction errors of 200 offspring: {:9.1} µs",
            median(times) * 1e6
        );
    }
}

/// Simulated air-hockey episodes per second, single-threaded and on the run's pool, and one
/// whole hand-coded run at the task's default budget.
fn air_hockey(options: &BenchOptions) -> Result<()> {
    let config = Config::defaults(
        Preset::Thesis,
        TaskName::AirHockey,
        Variant::Handcoded,
        None,
    );
    let task = config.task();
    let genotypes = task.design(400, 7);
    let pool = crate::search::worker_pool(options.threads)?;
    let (single, parallel) = throughput(options, &pool, &genotypes, |g| {
        std::hint::black_box(task.evaluate(g));
    });
    println!(
        "air-hockey episodes per second (10 s simulated, {} physics steps each): {single:.0} on one thread, {parallel:.0} on {} threads ({:.2}x)",
        config.air_hockey.phase1_steps().unwrap_or(0) + 50 * config.air_hockey.steps_per_record().unwrap_or(0),
        pool.current_num_threads(),
        parallel / single
    );
    reference_points(&config)?;
    let (secs, size) = time_once(&config, options)?;
    println!(
        "hand-coded air-hockey run, {} generations x {} offspring: {secs:.1} s, final archive {size}",
        config.generations, config.search.offspring
    );
    Ok(())
}

/// Genotypes run per second by `run`, on one thread and on `pool` (median of the repeats).
fn throughput(
    options: &BenchOptions,
    pool: &rayon::ThreadPool,
    genotypes: &[Vec<f64>],
    run: impl Fn(&[f64]) + Sync,
) -> (f64, f64) {
    use rayon::prelude::*;
    let rate = |parallel: bool| {
        let t = Instant::now();
        if parallel {
            pool.install(|| genotypes.par_iter().for_each(|g| run(g)));
        } else {
            genotypes.iter().for_each(|g| run(g));
        }
        genotypes.len() as f64 / t.elapsed().as_secs_f64()
    };
    let single = median((0..options.repeats).map(|_| rate(false)).collect());
    let parallel = median((0..options.repeats).map(|_| rate(true)).collect());
    (single, parallel)
}

/// Maze robot steps per second (2000 a controller): the simulation alone, and the whole
/// evaluation with the camera image rendered and pooled; then one hand-coded run of
/// `--generations` × 128 (the paper's batch) with container-size control.
fn maze(options: &BenchOptions) -> Result<()> {
    use crate::task::maze::{simulate, STEPS};
    let mut config = Config::defaults(Preset::Cully2019, TaskName::Maze, Variant::Handcoded, None);
    let task = config.task();
    let genotypes = task.design(400, 7);
    let pool = crate::search::worker_pool(options.threads)?;
    let threads = pool.current_num_threads();
    let steps = STEPS as f64;
    let (single, parallel) = throughput(options, &pool, &genotypes, |g| {
        std::hint::black_box(simulate(g));
    });
    println!(
        "maze robot steps per second, simulation alone: {:.2e} on one thread ({:.0} ns a step), {:.2e} on {threads} threads ({:.2}x)",
        single * steps,
        1e9 / (single * steps),
        parallel * steps,
        parallel / single
    );
    let (single_image, parallel_image) = throughput(options, &pool, &genotypes, |g| {
        std::hint::black_box(task.evaluate(g));
    });
    println!(
        "maze robot steps per second with the 200 x 200 image rendered and pooled: {:.2e} on one thread, {:.2e} on {threads} threads (the image costs {:.0}% of an evaluation)",
        single_image * steps,
        parallel_image * steps,
        100.0 * (1.0 - single_image / single)
    );
    config.generations = options.generations;
    config.search.threshold_rule = crate::archive::threshold::ThresholdRule::Csc;
    config.search.threshold = 3.0;
    reference_points(&config)?;
    let (secs, size) = time_once(&config, options)?;
    println!(
        "hand-coded maze run (CSC), {} generations x {} offspring: {secs:.1} s, final archive {size}",
        config.generations, config.search.offspring
    );
    Ok(())
}

/// Whole runs broken into their phases (see [`Suite::Phases`]): one line of seconds and
/// shares per configuration.
fn phases(options: &BenchOptions) -> Result<()> {
    use crate::encoder::{EncoderKind, Precision};
    let config = |variant, encoder: Option<EncoderKind>, precision| {
        let mut c = Config::defaults(Preset::Thesis, TaskName::Ballistic, variant, encoder);
        c.generations = options.generations;
        c.search.network.precision = precision;
        c
    };
    let mut cases = vec![
        (
            "handcoded".to_string(),
            config(Variant::Handcoded, None, Precision::F64),
        ),
        (
            "genotype".to_string(),
            config(Variant::Genotype, None, Precision::F64),
        ),
    ];
    let points = crate::task::SensoryShape::points(crate::task::Layout::Blocks);
    for &kind in EncoderKind::value_variants() {
        if crate::encoder::Shape::fits(kind, points).is_err() {
            // `cnn` reads images, not the ballistic task's trajectories.
            continue;
        }
        let recurrent = kind.trains_recurrent();
        for precision in [Precision::F64, Precision::F32] {
            if precision == Precision::F32 && !recurrent {
                continue;
            }
            let suffix = if recurrent {
                format!(" {}", crate::files::enum_name(&precision))
            } else {
                String::new()
            };
            let name = format!("incremental {}{suffix}", crate::files::enum_name(&kind));
            cases.push((name, config(Variant::Incremental, Some(kind), precision)));
        }
    }
    reference_points(&cases[0].1)?;
    println!(
        "whole runs of {} generations x {} offspring, thesis preset, seed 1, {} threads: seconds in each phase (share of the run)",
        options.generations,
        cases[0].1.search.offspring,
        if options.threads == 0 { "all".to_string() } else { options.threads.to_string() }
    );
    for (name, c) in &cases {
        let t = Instant::now();
        let summary = run_once(c, options)?;
        let total = t.elapsed().as_secs_f64();
        println!(
            "  {name:32} {total:8.2} s, final archive {:>6}: {}",
            summary.last.size,
            summary.phase_line(total)
        );
    }
    Ok(())
}

/// One whole incremental run at the thesis budget (or `generations`).
fn learned_run(options: &BenchOptions) -> Result<()> {
    let config = Config {
        generations: options.generations,
        ..Config::preset(Preset::Thesis, Variant::Incremental)
    };
    let (secs, size) = time_once(&config, options)?;
    println!(
        "incremental thesis run, {} generations x {} offspring, default settings: {secs:.1} s, final archive {size}",
        config.generations, config.search.offspring
    );
    Ok(())
}

fn core(options: &BenchOptions) -> Result<()> {
    let g = options.generations;
    let config = |preset, variant, generations| Config {
        generations,
        ..Config::preset(preset, variant)
    };
    // Build (or load) the references first, so no timed run pays for them.
    for preset in [Preset::Thesis, Preset::Cully2019] {
        reference_points(&Config::preset(preset, Variant::Handcoded))?;
    }
    println!(
        "full runs, median of {} (wall-clock seconds, {} threads):",
        options.repeats,
        if options.threads == 0 {
            "all".to_string()
        } else {
            options.threads.to_string()
        }
    );
    let cases = [
        ("handcoded thesis", Preset::Thesis, Variant::Handcoded, g),
        (
            "handcoded thesis, 4x generations",
            Preset::Thesis,
            Variant::Handcoded,
            4 * g,
        ),
        ("genotype thesis", Preset::Thesis, Variant::Genotype, g),
        (
            "handcoded cully2019",
            Preset::Cully2019,
            Variant::Handcoded,
            g,
        ),
    ];
    let mut base = None;
    for (name, preset, variant, generations) in cases {
        let c = config(preset, variant, generations);
        let (secs, size) = time_run(&c, options)?;
        let ratio = base
            .map(|b: f64| format!("  ({:.2}x the first)", secs / b))
            .unwrap_or_default();
        base.get_or_insert(secs);
        println!(
            "  {name:34} {generations:>6} gens x {:>3} offspring: {secs:8.3} s, final archive {size}{ratio}",
            c.search.offspring
        );
    }
    println!("neighbour index, 2-nearest queries per second:");
    for n in [1_000, 10_000, 100_000] {
        let (tree, brute) = index_throughput(n);
        println!(
            "  {n:>7} points: kd-tree {tree:12.0}/s, brute force {brute:10.0}/s ({:.0}x)",
            tree / brute
        );
    }
    Ok(())
}
