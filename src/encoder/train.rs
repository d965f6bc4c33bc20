//! Training the autoencoder (spec section 9): Adagrad with its accumulators reset at each
//! training, learning rate `lr·decay^(epoch/E)`, global-norm clipping, warm start, and the
//! two procedures of the `thesis` and `cully2019` presets; and the AURORA code's PyTorch
//! training of the `aurora-csc` preset (Adam, full-batch steps on fresh splits,
//! `docs/spec/maze-spec.md` section 6).

use rand::seq::SliceRandom;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::model::Model;
use super::network::dot;
use super::Network;

/// Which training procedure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Procedure {
    /// 5 random 75/25 splits, per-epoch early stopping on a 50-epoch mean (the thesis).
    Thesis,
    /// Full batch, up to 25 000 epochs per split, trend check every 100 epochs (Cully).
    #[value(name = "cully2019")]
    #[serde(rename = "cully2019")]
    Cully2019,
    /// The AURORA code's (`aurora-csc`): a new Adam at each training, up to E full-batch
    /// steps, each on a fresh random split of at most 10 000 samples, stopped on a ring of
    /// 5 validation losses (`Run::aurora_csc`).
    AuroraCsc,
}

/// Hyper-parameters of a training; the `[training]` table of a run's config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    pub procedure: Procedure,
    /// Epoch cap E: per split for `thesis`, and the length of a training without
    /// validation (the pretrained dataset) for both procedures. The learning rate decays
    /// over E (over `max_epochs`, the cap per split, for `cully2019` with validation).
    pub epochs: u64,
    /// Samples per optimiser step (`thesis`; the thesis used 1). `cully2019` is full batch.
    pub batch_size: usize,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// The learning rate is `learning_rate · lr_decay^(epoch / epochs)`.
    pub lr_decay: f64,
    /// Gradients are scaled down to this global norm when above it.
    pub clip_norm: f64,
    /// Starting value of Adagrad's accumulators (`aurora-csc` uses Adam, with PyTorch's
    /// defaults).
    pub adagrad_initial: f64,
    /// Random train/validation splits per training.
    pub splits: usize,
    /// Fraction of a split held out for validation.
    pub validation_fraction: f64,
    /// `thesis` early stopping: the window of validation losses whose mean must not rise.
    pub early_stop_window: usize,
    /// `cully2019`: epoch cap of each split.
    pub max_epochs: u64,
    /// `cully2019`: epochs between early-stopping checks.
    pub check_every: u64,
    /// `cully2019`: validation losses (one per check) in the trend window; `aurora-csc`:
    /// the ring of validation losses (one per step).
    pub trend_window: usize,
    /// `cully2019` and `aurora-csc`: datasets up to this size train and validate on all of
    /// it.
    pub small_dataset: usize,
}

impl TrainingConfig {
    pub fn preset(procedure: Procedure) -> Self {
        Self {
            procedure,
            epochs: 500,
            batch_size: 1,
            learning_rate: 0.1,
            lr_decay: 0.9,
            clip_norm: 5.0,
            adagrad_initial: 0.1,
            splits: 5,
            validation_fraction: 0.25,
            early_stop_window: 50,
            max_epochs: 25_000,
            check_every: 100,
            trend_window: 5,
            small_dataset: 500,
        }
    }
}

/// One line of `training-<generation>.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch within this training, from 0.
    pub epoch: u64,
    pub split: usize,
    /// Mean over the epoch's training samples of their summed squared error.
    pub train_loss: f64,
    /// Sum over validation samples of their mean squared error (NaN without validation).
    pub validation_loss: f64,
    pub learning_rate: f64,
}

/// What a training did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingReport {
    pub epochs: Vec<EpochRecord>,
    /// Set when the loss became NaN or infinite: the training was abandoned and the weights
    /// from before it kept.
    pub abandoned: Option<String>,
}

/// Adagrad state for one training.
pub(crate) struct Adagrad {
    accumulators: Vec<f64>,
}

/// Operations per parameter of an optimiser step: the gradient's squared norm (a
/// multiply-add), then Adagrad's scaling, square, accumulation, product with the learning
/// rate, square root, division and subtraction. What `aurora bench` counts besides the
/// networks' [`super::MultiplyAdds`].
pub(crate) const STEP_OPERATIONS: u64 = 9;

/// The smallest piece of the parameter vector a thread updates on its own: below it, handing
/// a piece to another thread costs more than the piece.
const STEP_PIECE: usize = 2048;

impl Adagrad {
    pub(crate) fn new(initial: f64, parameters: usize) -> Self {
        Self {
            accumulators: vec![initial; parameters],
        }
    }

    /// Clips `grads` to the global norm `clip` and takes one step (TensorFlow's Adagrad: no
    /// ε), on the caller's rayon pool. Returns false, changing nothing, when the gradient is
    /// not finite. The update is element by element, so its pieces (one per thread, even
    /// for the section-9 network's 11 809 parameters: each parameter costs a square root
    /// and a division, the slowest of the step's arithmetic) change no bit.
    pub(crate) fn step(&mut self, params: &mut [f64], grads: &[f64], lr: f64, clip: f64) -> bool {
        let norm = dot(grads, grads).sqrt();
        if !norm.is_finite() {
            return false;
        }
        let scale = if norm > clip { clip / norm } else { 1.0 };
        let piece = step_piece(params.len());
        params
            .par_chunks_mut(piece)
            .zip(self.accumulators.par_chunks_mut(piece))
            .zip(grads.par_chunks(piece))
            .for_each(|((params, accumulators), grads)| {
                for ((p, a), &g) in params.iter_mut().zip(accumulators).zip(grads) {
                    let g = g * scale;
                    *a += g * g;
                    *p -= lr * g / a.sqrt();
                }
            });
        true
    }
}

/// How many parameters each thread updates at a time in an optimiser step: an equal share,
/// within [`STEP_PIECE`] and [`PARAMETER_CHUNK`].
fn step_piece(parameters: usize) -> usize {
    parameters
        .div_ceil(rayon::current_num_threads())
        .clamp(STEP_PIECE, PARAMETER_CHUNK)
}

/// PyTorch's Adam (β₁ = 0.9, β₂ = 0.999, ε = 10⁻⁸, no weight decay), new at each training
/// as the AURORA code makes it. Its update is PyTorch's order of operations:
/// p ← p − (lr / (1 − β₁ᵗ))·m / (√v / √(1 − β₂ᵗ) + ε).
pub(crate) struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    const BETA1: f64 = 0.9;
    const BETA2: f64 = 0.999;
    const EPSILON: f64 = 1e-8;

    pub(crate) fn new(parameters: usize) -> Self {
        Self {
            m: vec![0.0; parameters],
            v: vec![0.0; parameters],
            t: 0,
        }
    }

    /// One step; false, changing nothing, when the gradient is not finite. Element by
    /// element, in pieces on the caller's pool (no bit depends on the split).
    pub(crate) fn step(&mut self, params: &mut [f64], grads: &[f64], lr: f64) -> bool {
        if !grads.iter().all(|g| g.is_finite()) {
            return false;
        }
        self.t += 1;
        let step_size = lr / (1.0 - Self::BETA1.powi(self.t));
        let correction = (1.0 - Self::BETA2.powi(self.t)).sqrt();
        let piece = step_piece(params.len());
        params
            .par_chunks_mut(piece)
            .zip(self.m.par_chunks_mut(piece))
            .zip(self.v.par_chunks_mut(piece))
            .zip(grads.par_chunks(piece))
            .for_each(|(((params, m), v), grads)| {
                for (((p, m), v), &g) in params.iter_mut().zip(m).zip(v).zip(grads) {
                    *m = Self::BETA1 * *m + (1.0 - Self::BETA1) * g;
                    *v = Self::BETA2 * *v + (1.0 - Self::BETA2) * g * g;
                    *p -= step_size * *m / (v.sqrt() / correction + Self::EPSILON);
                }
            });
        true
    }
}

/// `aurora-csc`: the samples a step draws from (the AURORA code's 10 000 rows), and the
/// value its ring of validation losses starts at.
const AURORA_ROWS: usize = 10_000;
const AURORA_RING_START: f64 = 100.0;

/// A training's samples: what the network reads ([`Network::prepare`]) and the scaled
/// trajectories its reconstructions are compared with.
struct Samples {
    inputs: Vec<Vec<f64>>,
    targets: Vec<Vec<f64>>,
}

impl Samples {
    fn len(&self) -> usize {
        self.targets.len()
    }
}

/// Parameters one thread adds up or updates at a time in the element-wise passes over the
/// whole parameter vector (each element's arithmetic is the same whatever the split).
const PARAMETER_CHUNK: usize = 1 << 14;

/// Mean over `batch` of the summed squared error, and its gradient into `grads`. A batch
/// larger than the network's [`Network::chunk`] is split into chunks of that size whose
/// gradients are computed in parallel (on the caller's rayon pool) into `parts` (kept from
/// step to step, all zeros between steps, so that no step pays for fresh pages or a pass to
/// clear them) and added in chunk order, so the result does not depend on the thread count.
fn batch_gradient(
    network: &dyn Network,
    params: &[f64],
    data: &Samples,
    batch: &[usize],
    grads: &mut [f64],
    parts: &mut Vec<Vec<f64>>,
) -> f64 {
    let w = 1.0 / batch.len() as f64;
    let chunk_gradient = |chunk: &[usize], grads: &mut [f64]| -> f64 {
        let inputs: Vec<&[f64]> = chunk.iter().map(|&i| data.inputs[i].as_slice()).collect();
        let targets: Vec<&[f64]> = chunk.iter().map(|&i| data.targets[i].as_slice()).collect();
        network.gradient_batch(params, &inputs, &targets, w, grads)
    };
    let chunk = network.chunk();
    if let [i] = *batch {
        // The thesis's batch of one, every step of its trainings: nothing to collect.
        grads.fill(0.0);
        let one = [data.inputs[i].as_slice(), data.targets[i].as_slice()];
        return network.gradient_batch(params, &one[..1], &one[1..], w, grads) * w;
    }
    if batch.len() <= chunk {
        grads.fill(0.0);
        return chunk_gradient(batch, grads) * w;
    }
    let n = batch.len().div_ceil(chunk);
    // The parts are all zeros between steps: made so, and zeroed again as they are added up.
    parts.resize_with(n.max(parts.len()), || vec![0.0; grads.len()]);
    let parts = &mut parts[..n];
    let losses: Vec<f64> = batch
        .par_chunks(chunk)
        .zip(parts.par_iter_mut())
        .map(|(chunk, g)| chunk_gradient(chunk, g))
        .collect();
    // Element by element: 0 + part 0 + part 1 + …, in chunk order; each part's elements are
    // zeroed once read.
    let mut columns: Vec<Vec<&mut [f64]>> = Vec::new();
    for part in parts.iter_mut() {
        for (i, piece) in part.chunks_mut(PARAMETER_CHUNK).enumerate() {
            if columns.len() <= i {
                columns.push(Vec::with_capacity(n));
            }
            columns[i].push(piece);
        }
    }
    grads
        .par_chunks_mut(PARAMETER_CHUNK)
        .zip(columns.into_par_iter())
        .for_each(|(sums, pieces)| {
            sums.iter_mut().for_each(|g| *g = 0.0);
            for piece in pieces {
                for (a, b) in sums.iter_mut().zip(piece.iter_mut()) {
                    *a += *b;
                    *b = 0.0;
                }
            }
        });
    losses.iter().sum::<f64>() * w
}

/// Sum over `set` of each sample's mean squared error, in parallel chunks added in order.
fn validation_loss(network: &dyn Network, params: &[f64], data: &Samples, set: &[usize]) -> f64 {
    let parts: Vec<f64> = set
        .par_chunks(network.chunk())
        .map(|chunk| {
            chunk_errors(network, params, data, chunk)
                .map(|(error, values)| error / values as f64)
                .sum::<f64>()
        })
        .collect();
    parts.iter().sum()
}

/// The summed squared reconstruction error of each sample of `chunk` (one batch through the
/// network), with its number of values.
fn chunk_errors<'a>(
    network: &dyn Network,
    params: &[f64],
    data: &'a Samples,
    chunk: &'a [usize],
) -> impl Iterator<Item = (f64, usize)> + 'a {
    let inputs: Vec<&[f64]> = chunk.iter().map(|&i| data.inputs[i].as_slice()).collect();
    network
        .forward_batch(params, &inputs)
        .into_iter()
        .zip(chunk)
        .map(|((_, output), &i)| {
            let error = super::network::squared_error(&output, &data.targets[i]);
            (error, output.len())
        })
}

/// Trains `model` on raw trajectories, warm-starting from its weights and refitting its
/// scaler. Runs on the caller's rayon pool; the result does not depend on its size. Without
/// `validate` (the pretrained dataset) it runs E epochs on all the data.
pub fn train<R: Rng>(
    model: &mut Model,
    trajectories: &[&[f64]],
    config: &TrainingConfig,
    validate: bool,
    rng: &mut R,
) -> TrainingReport {
    let before = model.clone();
    let network = model.network();
    model.scaler = model.scaler.refit(trajectories.iter().copied());
    let targets: Vec<Vec<f64>> = trajectories.iter().map(|t| model.scaler.scale(t)).collect();
    let scaled: Vec<&[f64]> = targets.iter().map(Vec::as_slice).collect();
    let data = {
        let p = &model.parameters;
        let inputs = scaled
            .par_chunks(network.chunk())
            .flat_map_iter(|chunk| network.prepare(p, chunk))
            .collect();
        Samples { inputs, targets }
    };
    let mut report = TrainingReport {
        epochs: Vec::new(),
        abandoned: None,
    };
    let cully_with_validation = config.procedure == Procedure::Cully2019 && validate;
    let parameters = model.parameters.len();
    let mut run = Run {
        network: network.as_ref(),
        model,
        data: &data,
        config,
        cap: if cully_with_validation {
            config.max_epochs
        } else {
            config.epochs
        },
        optimiser: Adagrad::new(config.adagrad_initial, parameters),
        grads: vec![0.0; parameters],
        parts: Vec::new(),
        report: &mut report,
    };
    // Without validation (the pretrained dataset) both procedures train E epochs on all the
    // data, `cully2019` in one full batch.
    let finished = match (config.procedure, validate) {
        (Procedure::Thesis, true) => run.thesis(rng),
        (Procedure::Cully2019, true) => run.cully(rng),
        (Procedure::AuroraCsc, _) => run.aurora_csc(validate, rng),
        (Procedure::Thesis, false) => run.all_data(config.batch_size, rng),
        (Procedure::Cully2019, false) => run.all_data(data.len(), rng),
    };
    if let Err(reason) = finished {
        *model = before;
        report.abandoned = Some(reason);
    }
    report
}

/// The state of one training in progress.
struct Run<'a> {
    network: &'a dyn Network,
    model: &'a mut Model,
    data: &'a Samples,
    config: &'a TrainingConfig,
    /// The epoch cap E of the learning-rate decay: `epochs`, or `max_epochs` for the
    /// `cully2019` procedure with validation (its cap per split).
    cap: u64,
    optimiser: Adagrad,
    grads: Vec<f64>,
    /// The chunks' gradients of a step ([`batch_gradient`]).
    parts: Vec<Vec<f64>>,
    report: &'a mut TrainingReport,
}

impl Run<'_> {
    fn learning_rate(&self) -> f64 {
        let epoch = self.report.epochs.len() as f64;
        self.config.learning_rate * self.config.lr_decay.powf(epoch / self.cap as f64)
    }

    /// One epoch over `train` in shuffled order, `batch` samples per step; then the
    /// validation loss. Err when a loss is not finite.
    fn epoch<R: Rng>(
        &mut self,
        split: usize,
        train: &mut [usize],
        validation: &[usize],
        batch: usize,
        rng: &mut R,
    ) -> Result<f64, String> {
        let lr = self.learning_rate();
        train.shuffle(rng);
        let mut total = 0.0;
        for chunk in train.chunks(batch) {
            let loss = batch_gradient(
                self.network,
                &self.model.parameters,
                self.data,
                chunk,
                &mut self.grads,
                &mut self.parts,
            );
            if !loss.is_finite()
                || !self.optimiser.step(
                    &mut self.model.parameters,
                    &self.grads,
                    lr,
                    self.config.clip_norm,
                )
            {
                return Err(self.abandon(split, loss, lr));
            }
            total += loss * chunk.len() as f64;
        }
        let train_loss = total / train.len() as f64;
        let validation_loss = if validation.is_empty() {
            f64::NAN
        } else {
            validation_loss(self.network, &self.model.parameters, self.data, validation)
        };
        if !validation.is_empty() && !validation_loss.is_finite() {
            return Err(self.abandon(split, validation_loss, lr));
        }
        self.report.epochs.push(EpochRecord {
            epoch: self.report.epochs.len() as u64,
            split,
            train_loss,
            validation_loss,
            learning_rate: lr,
        });
        Ok(validation_loss)
    }

    fn abandon(&mut self, split: usize, loss: f64, lr: f64) -> String {
        self.report.epochs.push(EpochRecord {
            epoch: self.report.epochs.len() as u64,
            split,
            train_loss: loss,
            validation_loss: f64::NAN,
            learning_rate: lr,
        });
        format!(
            "the loss became {loss} at epoch {}; training abandoned, previous weights kept",
            self.report.epochs.len() - 1
        )
    }

    /// A random split of the dataset: (training indices, validation indices).
    fn split<R: Rng>(&self, rng: &mut R) -> (Vec<usize>, Vec<usize>) {
        let mut all: Vec<usize> = (0..self.data.len()).collect();
        all.shuffle(rng);
        let n_val = (self.data.len() as f64 * self.config.validation_fraction).round() as usize;
        let n_val = n_val.min(self.data.len().saturating_sub(1));
        let train = all.split_off(n_val);
        (train, all)
    }

    /// E epochs over all the data, `batch` samples per step, no validation.
    fn all_data<R: Rng>(&mut self, batch: usize, rng: &mut R) -> Result<(), String> {
        let mut all: Vec<usize> = (0..self.data.len()).collect();
        for _ in 0..self.config.epochs {
            self.epoch(0, &mut all, &[], batch, rng)?;
        }
        Ok(())
    }

    /// The thesis procedure (spec section 9).
    fn thesis<R: Rng>(&mut self, rng: &mut R) -> Result<(), String> {
        let e = self.config.epochs;
        let batch = self.config.batch_size;
        let window = self.config.early_stop_window;
        let mut record: Vec<f64> = Vec::new();
        for split in 0..self.config.splits {
            if self.report.epochs.len() as u64 > 2 * e {
                break;
            }
            let (mut train, validation) = self.split(rng);
            let mut previous = f64::INFINITY;
            for _ in 0..e {
                record.push(self.epoch(split, &mut train, &validation, batch, rng)?);
                if record.len() >= window {
                    let mean = record[record.len() - window..].iter().sum::<f64>() / window as f64;
                    if mean > previous {
                        break;
                    }
                    previous = mean;
                }
            }
        }
        Ok(())
    }

    /// Cully's procedure: full batch; every `check_every` epochs a validation loss joins a
    /// window of `trend_window`; a split stops when the window's least-squares slope is
    /// positive and the training loss is below its value at the split's first epoch.
    fn cully<R: Rng>(&mut self, rng: &mut R) -> Result<(), String> {
        let c = self.config;
        let everything: Vec<usize> = (0..self.data.len()).collect();
        for split in 0..c.splits {
            let (mut train, validation) = if self.data.len() <= c.small_dataset {
                (everything.clone(), everything.clone())
            } else {
                self.split(rng)
            };
            let batch = train.len();
            let mut window: Vec<f64> = Vec::new();
            let mut first_train_loss = None;
            for epoch in 0..c.max_epochs {
                let v = self.epoch(split, &mut train, &validation, batch, rng)?;
                let t = self
                    .report
                    .epochs
                    .last()
                    .expect("an epoch was recorded")
                    .train_loss;
                let start = *first_train_loss.get_or_insert(t);
                if (epoch + 1) % c.check_every != 0 {
                    continue;
                }
                window.push(v);
                if window.len() > c.trend_window {
                    window.remove(0);
                }
                if window.len() == c.trend_window && slope(&window) > 0.0 && t < start {
                    break;
                }
            }
        }
        Ok(())
    }
}

impl Run<'_> {
    /// The AURORA code's training (`docs/spec/maze-spec.md` section 6): a new [`Adam`] at
    /// the configured learning rate (PyTorch's 10⁻³ in the preset), up to E steps. Before
    /// each step the dataset is shuffled and at most 10 000 samples are taken, split
    /// 75/25 into training and validation (all of them in both up to `small_dataset`);
    /// the step is one full-batch gradient of the mean squared error over the training
    /// part (PyTorch's `mse_loss`: over the samples and their values). After the step the
    /// validation samples' mean error norm (√ of each one's summed squared error) goes
    /// into a ring of `trend_window` slots, all 100 at first, at slot step mod 5; the
    /// training stops when the ring's mean exceeds its oldest entry, the next slot, and the
    /// step's training loss is below the first step's. Each step is its own split in
    /// `training-<generation>.csv`, whose losses are the other procedures' measures.
    /// Without `validate` (the pretrained dataset) every step trains on its samples and
    /// none stops early.
    fn aurora_csc<R: Rng>(&mut self, validate: bool, rng: &mut R) -> Result<(), String> {
        let c = self.config;
        let values = self.data.targets.first().map_or(1, Vec::len) as f64;
        let mut adam = Adam::new(self.model.parameters.len());
        let mut ring = vec![AURORA_RING_START; c.trend_window.max(1)];
        let mut first_train_loss = None;
        for step in 0..c.epochs {
            let split = step as usize;
            let lr = c.learning_rate;
            let mut rows: Vec<usize> = (0..self.data.len()).collect();
            rows.shuffle(rng);
            rows.truncate(AURORA_ROWS);
            let (train, validation) = if !validate {
                (rows, Vec::new())
            } else if rows.len() <= c.small_dataset {
                (rows.clone(), rows)
            } else {
                let n_val = (rows.len() as f64 * c.validation_fraction).round() as usize;
                let train = rows.split_off(n_val.min(rows.len() - 1));
                (train, rows)
            };
            let loss = batch_gradient(
                self.network,
                &self.model.parameters,
                self.data,
                &train,
                &mut self.grads,
                &mut self.parts,
            );
            // Mean over the values as well as the samples: PyTorch's `mse_loss`.
            self.grads.iter_mut().for_each(|g| *g /= values);
            if !loss.is_finite() || !adam.step(&mut self.model.parameters, &self.grads, lr) {
                return Err(self.abandon(split, loss, lr));
            }
            let errors =
                sample_errors(self.network, &self.model.parameters, self.data, &validation);
            let norm = errors.iter().map(|e| e.sqrt()).sum::<f64>() / errors.len() as f64;
            if validate && !norm.is_finite() {
                return Err(self.abandon(split, norm, lr));
            }
            self.report.epochs.push(EpochRecord {
                epoch: step,
                split,
                train_loss: loss,
                validation_loss: if validate {
                    errors.iter().map(|e| e / values).sum::<f64>()
                } else {
                    f64::NAN
                },
                learning_rate: lr,
            });
            if !validate {
                continue;
            }
            let first = *first_train_loss.get_or_insert(loss);
            if ring_stops(&mut ring, split, norm, loss < first) {
                break;
            }
        }
        Ok(())
    }
}

/// The `aurora-csc` early stop: writes step `step`'s validation loss into its slot of the
/// ring (step mod its length), and stops when the ring's mean exceeds its oldest entry (the
/// next slot) and the training loss has fallen below the first step's (`below_first`).
fn ring_stops(ring: &mut [f64], step: usize, validation: f64, below_first: bool) -> bool {
    let slots = ring.len();
    ring[step % slots] = validation;
    let mean = ring.iter().sum::<f64>() / slots as f64;
    mean > ring[(step + 1) % slots] && below_first
}

/// Each sample of `set`'s summed squared reconstruction error, in order (computed in
/// parallel chunks).
fn sample_errors(network: &dyn Network, params: &[f64], data: &Samples, set: &[usize]) -> Vec<f64> {
    set.par_chunks(network.chunk())
        .flat_map_iter(|chunk| chunk_errors(network, params, data, chunk).map(|(error, _)| error))
        .collect()
}

/// Least-squares slope of equally spaced values.
fn slope(ys: &[f64]) -> f64 {
    let n = ys.len() as f64;
    let mx = (n - 1.0) / 2.0;
    let my = ys.iter().sum::<f64>() / n;
    let (num, den) = ys.iter().enumerate().fold((0.0, 0.0), |(a, b), (i, y)| {
        let dx = i as f64 - mx;
        (a + dx * (y - my), b + dx * dx)
    });
    num / den
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn dataset(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
        // Smooth trajectories of two parameters, like throws.
        (0..n)
            .map(|_| {
                let (a, b) = (rng.random_range(0.5..2.0), rng.random_range(0.5..2.0));
                (0..100)
                    .map(|i| {
                        if i < 50 {
                            a * i as f64
                        } else {
                            b * (i - 50) as f64 * (50.0 - (i - 50) as f64)
                        }
                    })
                    .collect()
            })
            .collect()
    }

    fn initial_model(rng: &mut ChaCha8Rng, data: &[&[f64]]) -> Model {
        use crate::encoder::{EncoderKind, Shape};
        let layout = crate::task::SensoryShape::points(crate::task::Layout::Blocks);
        Model::initial(
            EncoderKind::Ae,
            &Shape::default(),
            layout,
            rng,
            data.iter().copied(),
        )
    }

    #[test]
    fn adagrad_step_and_clipping_by_hand() {
        let mut opt = Adagrad {
            accumulators: vec![0.1, 0.1],
        };
        let mut p = vec![1.0, 1.0];
        // g = (3, 4): norm 5, clip at 2.5 halves it to (1.5, 2); accumulators 2.35, 4.1.
        let g = vec![3.0, 4.0];
        assert!(opt.step(&mut p, &g, 0.1, 2.5));
        assert!((p[0] - (1.0 - 0.1 * 1.5 / 2.35f64.sqrt())).abs() < 1e-15);
        assert!((p[1] - (1.0 - 0.1 * 2.0 / 4.1f64.sqrt())).abs() < 1e-15);
        // A non-finite gradient changes nothing.
        let before = (p.clone(), opt.accumulators.clone());
        assert!(!opt.step(&mut p, &[f64::NAN, 1.0], 0.1, 2.5));
        assert_eq!((p, opt.accumulators), before);
    }

    #[test]
    fn adams_first_step_by_hand() {
        // From m = v = 0: m = 0.1·g, v = 0.001·g², so the step is lr·g/(|g| + ε).
        let mut adam = Adam::new(2);
        let mut p = vec![1.0, 1.0];
        assert!(adam.step(&mut p, &[3.0, -4.0], 0.01));
        assert!(
            (p[0] - (1.0 - 0.01 * 3.0 / (3.0 + 1e-8))).abs() < 1e-15,
            "{p:?}"
        );
        assert!(
            (p[1] - (1.0 + 0.01 * 4.0 / (4.0 + 1e-8))).abs() < 1e-15,
            "{p:?}"
        );
        // Second step with g = (3, 0): m = 0.09·3 + 0.1·3 = 0.57, v = 0.999·0.009 + 0.009;
        // corrections 1 − 0.81 and √(1 − 0.998001).
        let (m, v) = (0.57, 0.999 * 0.009 + 0.001 * 9.0);
        let expected = p[0] - 0.01 / 0.19 * m / (f64::sqrt(v) / f64::sqrt(0.001999) + 1e-8);
        assert!(adam.step(&mut p, &[3.0, 0.0], 0.01));
        assert!((p[0] - expected).abs() < 1e-14, "{} vs {expected}", p[0]);
        let before = p.clone();
        assert!(!adam.step(&mut p, &[f64::INFINITY, 0.0], 0.01));
        assert_eq!(p, before);
    }

    #[test]
    fn the_aurora_ring_stops_when_its_mean_passes_its_oldest_loss() {
        // Five slots at 100: the first losses cannot stop it (the oldest is 100).
        let mut ring = vec![100.0; 5];
        for (step, v) in [50.0, 40.0, 30.0, 20.0].into_iter().enumerate() {
            assert!(!ring_stops(&mut ring, step, v, true));
        }
        // Step 4 fills the ring: [50, 40, 30, 20, 10], mean 30, oldest (slot 0) 50.
        assert!(!ring_stops(&mut ring, 4, 10.0, true));
        // Step 5 writes 45 into slot 0: mean 29, oldest (slot 1) 40.
        assert!(!ring_stops(&mut ring, 5, 45.0, true));
        // Step 6 writes 60 into slot 1: [45, 60, 30, 20, 10], mean 33 > oldest 30 ...
        let mut again = ring.clone();
        assert!(ring_stops(&mut ring, 6, 60.0, true));
        // ... but only once the training loss is below the first step's.
        assert!(!ring_stops(&mut again, 6, 60.0, false));
    }

    #[test]
    fn the_aurora_procedure_takes_adam_steps_on_fresh_splits() {
        use crate::encoder::{EncoderKind, Shape};
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // More than 500 samples: each step draws its own 75/25 split.
        let data = dataset(600, &mut rng);
        let refs: Vec<&[f64]> = data.iter().map(|d| d.as_slice()).collect();
        let layout = crate::task::SensoryShape::points(crate::task::Layout::Blocks);
        let model = Model::initial(
            EncoderKind::Mlp,
            &Shape::default(),
            layout,
            &mut rng,
            refs.iter().copied(),
        );
        let config = TrainingConfig {
            epochs: 40,
            learning_rate: 1e-3,
            ..TrainingConfig::preset(Procedure::AuroraCsc)
        };
        let run = |threads: usize| {
            let mut m = model.clone();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let report = pool.install(|| {
                train(
                    &mut m,
                    &refs,
                    &config,
                    true,
                    &mut ChaCha8Rng::seed_from_u64(9),
                )
            });
            (m, report)
        };
        let (trained, report) = run(1);
        assert!(report.abandoned.is_none());
        let epochs = &report.epochs;
        assert!((5..=40).contains(&epochs.len()), "{} steps", epochs.len());
        for (i, e) in epochs.iter().enumerate() {
            assert_eq!((e.epoch, e.split, e.learning_rate), (i as u64, i, 1e-3));
            assert!(e.validation_loss.is_finite());
        }
        assert!(epochs.last().unwrap().train_loss < epochs[0].train_loss);
        // The thread count changes nothing.
        assert_eq!(run(2), (trained.clone(), report));
        // Without validation (the pretrained dataset): all E steps, no validation loss.
        let mut m = model.clone();
        let report = train(
            &mut m,
            &refs,
            &config,
            false,
            &mut ChaCha8Rng::seed_from_u64(9),
        );
        assert_eq!(report.epochs.len(), 40);
        assert!(report.epochs.iter().all(|e| e.validation_loss.is_nan()));
    }

    #[test]
    fn training_lowers_the_loss_and_is_deterministic() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let data = dataset(60, &mut rng);
        let refs: Vec<&[f64]> = data.iter().map(|d| d.as_slice()).collect();
        let config = TrainingConfig {
            epochs: 40,
            early_stop_window: 10,
            ..TrainingConfig::preset(Procedure::Thesis)
        };
        let initial = initial_model(&mut rng, &refs);
        let mut a = initial.clone();
        let ra = train(
            &mut a,
            &refs,
            &config,
            true,
            &mut ChaCha8Rng::seed_from_u64(2),
        );
        let mut b = initial.clone();
        let rb = train(
            &mut b,
            &refs,
            &config,
            true,
            &mut ChaCha8Rng::seed_from_u64(2),
        );
        assert_eq!(ra, rb);
        assert_eq!(a, b);
        assert!(ra.abandoned.is_none());
        let first = ra.epochs.first().unwrap().train_loss;
        let last = ra.epochs.last().unwrap().train_loss;
        assert!(last < 0.5 * first, "{first} → {last}");
        // Learning rate decays as 0.1·0.9^(epoch/E).
        let r = &ra.epochs[20];
        assert!((r.learning_rate - 0.1 * 0.9f64.powf(20.0 / 40.0)).abs() < 1e-15);
        // Never more than 2E epochs before a split starts, E per split.
        assert!(ra.epochs.len() as u64 <= 3 * 40);
    }

    #[test]
    fn a_diverging_training_is_abandoned_and_the_weights_kept() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let data = dataset(20, &mut rng);
        let refs: Vec<&[f64]> = data.iter().map(|d| d.as_slice()).collect();
        let config = TrainingConfig {
            learning_rate: 1e300,
            clip_norm: f64::INFINITY,
            adagrad_initial: 1e-300,
            epochs: 5,
            ..TrainingConfig::preset(Procedure::Thesis)
        };
        let mut model = initial_model(&mut rng, &refs);
        let before = model.clone();
        let report = train(&mut model, &refs, &config, true, &mut rng);
        assert!(
            report.abandoned.as_deref().unwrap().contains("abandoned"),
            "{report:?}"
        );
        assert!(!report.epochs.last().unwrap().train_loss.is_finite());
        assert_eq!(model, before);
    }

    #[test]
    fn cully_trains_e_full_batch_epochs_without_validation_and_decays_over_its_cap() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let data = dataset(30, &mut rng);
        let refs: Vec<&[f64]> = data.iter().map(|d| d.as_slice()).collect();
        let config = TrainingConfig {
            epochs: 7,
            max_epochs: 40,
            check_every: 10,
            splits: 2,
            ..TrainingConfig::preset(Procedure::Cully2019)
        };
        let mut model = initial_model(&mut rng, &refs);
        let pretrain = train(&mut model, &refs, &config, false, &mut rng);
        assert_eq!(pretrain.epochs.len(), 7);
        assert!(pretrain.epochs.iter().all(|e| e.validation_loss.is_nan()));
        let last = pretrain.epochs.last().unwrap().learning_rate;
        assert!((last - 0.1 * 0.9f64.powf(6.0 / 7.0)).abs() < 1e-15);
        // With validation: 2 splits of at most 40 epochs, the rate decaying over 40.
        let retrain = train(&mut model, &refs, &config, true, &mut rng);
        assert!(
            retrain.epochs.len() <= 80 && retrain.epochs.len() > 40,
            "{}",
            retrain.epochs.len()
        );
        let r = &retrain.epochs[20];
        assert!((r.learning_rate - 0.1 * 0.9f64.powf(20.0 / 40.0)).abs() < 1e-15);
    }

    #[test]
    fn slope_of_a_line() {
        assert!((slope(&[1.0, 3.0, 5.0, 7.0]) - 2.0).abs() < 1e-15);
        assert!(slope(&[5.0, 4.0, 3.0]) < 0.0);
    }
}
