//! The learned variants as a [`Describer`]: an encoder model whose latent code is the
//! descriptor, trained once before the run (`pretrained`) or on the archive at the
//! scheduled generations (`incremental`, spec sections 7–9).

use rayon::prelude::*;

use super::{Context, Describer};
use crate::archive::Individual;
use crate::encoder::model::Model;
use crate::encoder::train::{train, TrainingConfig, TrainingReport};
use crate::encoder::{EncoderKind, Network, Shape};
use crate::task::{SensoryShape, Task};

/// Trajectories a thread encodes together.
const DESCRIBE_CHUNK: usize = 25;

/// When a learned encoder trains.
#[derive(Clone, Debug, PartialEq)]
pub enum Schedule {
    /// Once, for E epochs without validation, on the live throws of the task's design of
    /// `design` (in the task's measure) drawn from `seed`.
    Pretrained { design: usize, seed: u64 },
    /// On the initial population (if `train_initial`), then on the archive after each
    /// generation of `retrain_after`.
    Incremental {
        train_initial: bool,
        retrain_after: Vec<u64>,
    },
}

/// A learned describer: the encoder of `kind` with `shape`, trained as `training` says on
/// the schedule.
pub struct Learned {
    pub kind: EncoderKind,
    pub shape: Shape,
    /// The shape of the task's sensory data, which the scaler reorders.
    pub sensory: SensoryShape,
    pub training: TrainingConfig,
    pub schedule: Schedule,
    model: Option<Model>,
    /// The network of `model`, built once for the run: for `lstm-thesis-code` it keeps the
    /// frozen front end and its prefix cache alive from one generation (and training) to
    /// the next.
    network: Option<Box<dyn Network>>,
}

impl Learned {
    /// An encoder that has not seen any data yet.
    pub fn new(
        kind: EncoderKind,
        shape: Shape,
        sensory: SensoryShape,
        training: TrainingConfig,
        schedule: Schedule,
    ) -> Self {
        Self {
            kind,
            shape,
            sensory,
            training,
            schedule,
            model: None,
            network: None,
        }
    }

    /// A freshly initialised encoder with its scaler fitted on `data`, and the run's network
    /// for it.
    fn initialise(&mut self, data: &[&[f64]], ctx: &mut Context) {
        let (model, network) = Model::initial_with_network(
            self.kind,
            &self.shape,
            self.sensory,
            ctx.rng,
            data.iter().copied(),
        );
        self.model = Some(model);
        self.network = Some(network);
    }

    /// Trains the model on `data` (with validation unless it is the pretrained dataset).
    fn train(&mut self, data: &[&[f64]], validate: bool, ctx: Context) -> TrainingReport {
        let model = self.model.as_mut().expect("an initialised encoder");
        let (training, rng) = (&self.training, ctx.rng);
        ctx.pool
            .install(|| train(model, data, training, validate, rng))
    }
}

impl Describer for Learned {
    fn dimension(&self) -> usize {
        self.shape.latent
    }

    /// Encoding runs in parallel over fixed chunks (a network may batch within one); each
    /// encoding depends only on its own trajectory, so neither the chunks nor the threads
    /// change it.
    fn describe(&self, batch: &mut [Individual], pool: &rayon::ThreadPool) -> Option<f64> {
        let model = self
            .model
            .as_ref()
            .expect("a learned describer has its model");
        let network = self.network.as_deref().expect("the network with its model");
        let encodings: Vec<_> = pool.install(|| {
            batch
                .par_chunks(DESCRIBE_CHUNK)
                .flat_map_iter(|chunk| {
                    let t: Vec<&[f64]> = chunk
                        .iter()
                        .map(|i| i.evaluation.sensory.as_slice())
                        .collect();
                    Model::encode_with(network, &model.parameters, &model.scaler, &t)
                })
                .collect()
        });
        for (ind, e) in batch.iter_mut().zip(encodings.iter()) {
            ind.descriptor = e.latent.clone();
            ind.reconstruction_error = Some(e.rmse);
        }
        (!encodings.is_empty())
            .then(|| encodings.iter().map(|e| e.rmse).sum::<f64>() / encodings.len() as f64)
    }

    fn dataset(&self, task: &dyn Task) -> Option<Vec<Vec<f64>>> {
        match self.schedule {
            Schedule::Pretrained { design, seed } => Some(task.design(design, seed)),
            Schedule::Incremental { .. } => None,
        }
    }

    fn learn_dataset(&mut self, data: &[&[f64]], mut ctx: Context) -> Option<TrainingReport> {
        self.initialise(data, &mut ctx);
        Some(self.train(data, false, ctx))
    }

    /// `incremental` starts its encoder here (its scaler fitted on the initial population)
    /// and trains it if `train_initial`; `pretrained` is already trained.
    fn learn_initial(&mut self, data: &[&[f64]], mut ctx: Context) -> Option<TrainingReport> {
        let Schedule::Incremental { train_initial, .. } = self.schedule else {
            return None;
        };
        self.initialise(data, &mut ctx);
        train_initial.then(|| self.train(data, true, ctx))
    }

    /// The incremental variant keeps l = `threshold` until its first retraining.
    fn initial_descriptors_last(&self) -> bool {
        matches!(self.schedule, Schedule::Pretrained { .. })
    }

    fn after_generation(
        &mut self,
        generation: u64,
        members: &[Individual],
        ctx: Context,
    ) -> Option<TrainingReport> {
        let Schedule::Incremental { retrain_after, .. } = &self.schedule else {
            return None;
        };
        retrain_after.binary_search(&generation).ok()?;
        let data: Vec<&[f64]> = members
            .iter()
            .map(|m| m.evaluation.sensory.as_slice())
            .collect();
        Some(self.train(&data, true, ctx))
    }

    fn model(&self) -> Option<&Model> {
        self.model.as_ref()
    }

    fn restore(&mut self, model: Model) {
        self.network = Some(model.network());
        self.model = Some(model);
    }
}
