//! Behaviour-descriptor variants (spec section 3): how an evaluated individual gets the
//! descriptor the archive works on. The fixed ones implement [`Describer`]; the learned
//! variants (`incremental`, `pretrained`) describe through an encoder model
//! ([`crate::encoder`]) that the search trains.

use serde::{Deserialize, Serialize};

use crate::archive::Individual;
pub use crate::encoder::EncoderKind;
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

/// Computes descriptors for a batch of evaluated individuals (all offspring of a generation
/// in one call, so a network can batch them).
pub trait Describer: Sync {
    /// Length of a descriptor.
    fn dimension(&self) -> usize;
    /// Fills `descriptor` of every individual in `batch`.
    fn describe(&self, batch: &mut [Individual]);
}

/// The ground truth as descriptor.
pub struct Handcoded;

impl Describer for Handcoded {
    fn dimension(&self) -> usize {
        2
    }

    fn describe(&self, batch: &mut [Individual]) {
        for ind in batch {
            ind.descriptor = ind.evaluation.ground_truth.to_vec();
        }
    }
}

/// The genotype as descriptor, as the task defines it.
pub struct Genotype<'a> {
    pub task: &'a dyn Task,
}

impl Describer for Genotype<'_> {
    fn dimension(&self) -> usize {
        self.task.genotype_len()
    }

    fn describe(&self, batch: &mut [Individual]) {
        for ind in batch {
            ind.descriptor = self.task.genotype_descriptor(&ind.genes);
        }
    }
}

/// The describer of a fixed variant; `None` for the learned ones.
pub fn describer<'a>(variant: Variant, task: &'a dyn Task) -> Option<Box<dyn Describer + 'a>> {
    match variant {
        Variant::Handcoded => Some(Box::new(Handcoded)),
        Variant::Genotype => Some(Box::new(Genotype { task })),
        Variant::Incremental | Variant::Pretrained => None,
    }
}
