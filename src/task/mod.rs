//! Tasks: what a genotype does when it is run, and what a run of it records.
//!
//! A task turns a genotype into an [`Evaluation`]: the robot's raw sensory data (what the
//! autoencoder of the learned variants sees) and the hand-coded ground truth (used by the
//! `handcoded` variant and by every metric). Dead controllers evaluate to `None` and never
//! enter an archive (spec section 1).

pub mod air_hockey;
pub mod ballistic;

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// How a task lays out its 100 sensory values: 50 recorded (x, y) points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// All x's, then all y's (the ballistic task).
    #[default]
    Blocks,
    /// x0, y0, x1, y1, … (the air-hockey task).
    Interleaved,
}

/// Number of recorded (x, y) points of a trajectory.
pub const STEPS: usize = 50;

impl Layout {
    /// Index, within a trajectory in this layout, of coordinate `c` (0 = x, 1 = y) of
    /// point `t`.
    pub fn index(self, t: usize, c: usize) -> usize {
        match self {
            Layout::Blocks => c * STEPS + t,
            Layout::Interleaved => 2 * t + c,
        }
    }
}

/// What one evaluation of a genotype produces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The recorded sensory data, flattened (100 values for the ballistic task).
    pub sensory: Vec<f64>,
    /// The hand-coded behaviour descriptor, in the metric space [-1, 1]².
    pub ground_truth: [f64; 2],
}

/// A task: a simulator plus the facts about its genotype that search and metrics need.
///
/// Implementations must be pure functions of the genes, so that evaluation can run in
/// parallel and stay deterministic.
pub trait Task: Sync {
    /// Number of genes in a genotype.
    fn genotype_len(&self) -> usize;
    /// The closed interval every gene lives in.
    fn gene_bounds(&self) -> (f64, f64);
    /// Runs the controller; `None` when it is dead (no meaningful behaviour).
    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation>;
    /// The descriptor of the `genotype` variant (spec section 3).
    fn genotype_descriptor(&self, genes: &[f64]) -> Vec<f64>;
    /// The layout of [`Evaluation::sensory`].
    fn sensory_layout(&self) -> Layout {
        Layout::Blocks
    }
    /// Genotypes covering the gene space, for the reference distribution, the pretrained
    /// encoder's dataset and the latent-fill analysis: a grid of `size` points per gene
    /// where the genotype is small enough, otherwise `size` uniform random genotypes drawn
    /// from `seed`.
    fn design(&self, size: usize, seed: u64) -> Vec<Vec<f64>>;
}

/// `size` genotypes drawn uniformly over the task's gene bounds from `seed`.
pub fn uniform_design(task: &dyn Task, size: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = task.gene_bounds();
    (0..size)
        .map(|_| {
            (0..task.genotype_len())
                .map(|_| rng.random_range(lo..=hi))
                .collect()
        })
        .collect()
}

/// `n` values evenly spaced over `[lo, hi]`, both ends included (like `numpy.linspace`).
pub fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![lo],
        _ => (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
            .collect(),
    }
}

/// A uniform grid of two-gene genotypes, `per_gene` values of each gene over its bounds,
/// in row-major order (first gene outer).
pub fn genotype_grid_2d(bounds: (f64, f64), per_gene: usize) -> Vec<Vec<f64>> {
    let axis = linspace(bounds.0, bounds.1, per_gene);
    axis.iter()
        .flat_map(|&a| axis.iter().map(move |&b| vec![a, b]))
        .collect()
}
