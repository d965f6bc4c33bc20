//! Behaviour-descriptor variants (spec section 3): how an evaluated individual gets the
//! descriptor the archive works on. Every variant is a [`Describer`]: the fixed ones
//! ([`Handcoded`], [`Genotype`]) only describe; the learned ones ([`learned::Learned`])
//! also train their encoder, through the hooks the search calls at its fixed moments
//! (before the initial population, on it, and after every generation).

pub mod learned;

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::archive::Individual;
use crate::encoder::model::Model;
use crate::encoder::train::TrainingReport;
use crate::task::Task;

/// How descriptors are obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The hand-coded ground truth (gt0, gt1).
    Handcoded,
    /// The genes themselves (or their phenotype, per the task's setting).
    Genotype,
    /// The latent code of an encoder retrained on the archive during the run.
    Incremental,
    /// The latent code of an encoder trained once, on a genotype grid, before the run.
    Pretrained,
}

impl Variant {
    /// Whether descriptors come from a trained encoder.
    pub fn is_learned(self) -> bool {
        matches!(self, Variant::Incremental | Variant::Pretrained)
    }
}

/// What a describer's training hooks may use: the search's random stream (so that a run
/// is one stream whatever trains in it) and its worker pool.
pub struct Context<'a> {
    pub rng: &'a mut ChaCha8Rng,
    pub pool: &'a rayon::ThreadPool,
}

/// Computes descriptors for a batch of evaluated individuals (all offspring of a generation
/// in one call, so a network can batch them), and, for the learned variants, trains the
/// encoder at the moments the search gives it.
pub trait Describer: Send + Sync {
    /// Length of a descriptor.
    fn dimension(&self) -> usize;
    /// Fills `descriptor` of every individual in `batch`; returns the batch's mean
    /// reconstruction RMSE when an encoder described it (`None` for an empty batch).
    fn describe(&self, batch: &mut [Individual], pool: &rayon::ThreadPool) -> Option<f64>;
    /// Genotypes to evaluate before the initial population is drawn (the `pretrained`
    /// encoder's dataset); `None` when there are none.
    fn dataset(&self, _task: &dyn Task) -> Option<Vec<Vec<f64>>> {
        None
    }
    /// Learns from the live throws of [`Describer::dataset`] (their sensory data).
    fn learn_dataset(&mut self, _data: &[&[f64]], _ctx: Context) -> Option<TrainingReport> {
        None
    }
    /// Sees the initial population's sensory data before describing it.
    fn learn_initial(&mut self, _data: &[&[f64]], _ctx: Context) -> Option<TrainingReport> {
        None
    }
    /// Whether the initial descriptors are the ones the run keeps (so an adaptive
    /// threshold may be set from them); `false` when the first retraining replaces them.
    fn initial_descriptors_last(&self) -> bool {
        true
    }
    /// After generation `generation`: retrains on the members' sensory data when it is
    /// due. `Some(report)`: a training ran; unless it was abandoned, every member must be
    /// described again and re-inserted.
    fn after_generation(
        &mut self,
        _generation: u64,
        _members: &[Individual],
        _ctx: Context,
    ) -> Option<TrainingReport> {
        None
    }
    /// The encoder's weights and scaler (learned variants).
    fn model(&self) -> Option<&Model> {
        None
    }
    /// Continues with a saved model (a restored search).
    fn restore(&mut self, _model: Model) {}
}

/// The ground truth as descriptor.
pub struct Handcoded;

impl Describer for Handcoded {
    fn dimension(&self) -> usize {
        2
    }

    fn describe(&self, batch: &mut [Individual], _pool: &rayon::ThreadPool) -> Option<f64> {
        for ind in batch {
            ind.descriptor = ind.evaluation.ground_truth.to_vec();
        }
        None
    }
}

/// The genotype as descriptor, as the task defines it.
pub struct Genotype {
    pub task: Arc<dyn Task>,
}

impl Describer for Genotype {
    fn dimension(&self) -> usize {
        self.task.genotype_len()
    }

    fn describe(&self, batch: &mut [Individual], _pool: &rayon::ThreadPool) -> Option<f64> {
        for ind in batch {
            ind.descriptor = self.task.genotype_descriptor(&ind.genes);
        }
        None
    }
}
