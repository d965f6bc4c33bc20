//! Tasks: what a genotype does when it is run, and what a run of it records.
//!
//! A task turns a genotype into an [`Evaluation`]: the robot's raw sensory data (what the
//! autoencoder of the learned variants sees) and the hand-coded ground truth (used by the
//! `handcoded` variant and by every metric). Dead controllers evaluate to `None` and never
//! enter an archive (spec section 1).
//!
//! A task declares the shape of its sensory data ([`SensoryShape`]: steps × channels) and,
//! optionally, its ground truth ([`GroundTruth`]); encoders, metrics and figures read those
//! declarations, so a caller's own task plugs in without touching this crate. A task may
//! also score each behaviour with a fitness ([`Evaluation::fitness`], higher is better)
//! in declared [`FitnessBounds`] (spec section 16). [`TaskName`] names the built-in ones.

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

/// Number of recorded (x, y) points of a built-in task's trajectory.
pub const STEPS: usize = 50;

/// The built-in tasks, as `config.toml` names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TaskName {
    /// The ballistic task of spec section 1 (the thesis's).
    Ballistic,
    /// The air-hockey task of spec section 10 (the original AURORA's second).
    AirHockey,
}

impl TaskName {
    /// The task with its default settings (the `thesis` preset's genes for the ballistic
    /// task).
    pub fn with_defaults(self) -> std::sync::Arc<dyn Task> {
        match self {
            TaskName::Ballistic => std::sync::Arc::new(ballistic::Ballistic::thesis()),
            TaskName::AirHockey => std::sync::Arc::new(air_hockey::AirHockey::default()),
        }
    }

    /// The built-in task named `name` as in `config.toml`, if there is one.
    pub fn parse(name: &str) -> Option<Self> {
        toml::Value::String(name.into()).try_into().ok()
    }
}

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

/// The shape of a task's sensory data: `steps` recorded points of `channels` values each,
/// flattened in `layout` order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensoryShape {
    pub steps: usize,
    pub channels: usize,
    pub layout: Layout,
}

impl SensoryShape {
    /// The shape of both built-in tasks: 50 (x, y) points.
    pub const fn points(layout: Layout) -> Self {
        Self {
            steps: STEPS,
            channels: 2,
            layout,
        }
    }

    /// Number of values of one trajectory.
    pub fn len(&self) -> usize {
        self.steps * self.channels
    }

    /// Whether a trajectory holds no value at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index, within a flattened trajectory, of channel `c` of step `t`.
    pub fn index(&self, t: usize, c: usize) -> usize {
        match self.layout {
            Layout::Blocks => c * self.steps + t,
            Layout::Interleaved => self.channels * t + c,
        }
    }
}

/// A task's hand-coded ground truth (spec section 12): two values per evaluation, their
/// names, the box the metrics' 30×30 histograms span (mapped onto [-1, 1]²) and the
/// limits of the ground-truth scatters.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    pub labels: [String; 2],
    /// Lower and upper bound of each value; values outside fall in no bin.
    pub bounds: [(f64, f64); 2],
    /// Axis limits of a scatter of it (widened to any point outside).
    pub view: [(f64, f64); 2],
}

/// A task's default budget and design sizes (the presets' values for it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budget {
    pub generations: u64,
    pub offspring: usize,
    /// Size of the `pretrained` encoder's training design ([`Task::design`]).
    pub pretrain_design: usize,
    /// Size of the reference distribution's design.
    pub reference_design: usize,
}

/// What one evaluation of a genotype produces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The recorded sensory data, flattened as the task's [`SensoryShape`] says.
    pub sensory: Vec<f64>,
    /// The hand-coded behaviour descriptor (zeros for a task that declares no
    /// [`GroundTruth`]).
    pub ground_truth: [f64; 2],
    /// The quality of the behaviour, higher is better (spec section 16): `Some` for every
    /// live evaluation of a task that declares [`Task::fitness_bounds`], `None` otherwise.
    pub fitness: Option<f64>,
}

impl Evaluation {
    /// An evaluation without fitness.
    pub fn new(sensory: Vec<f64>, ground_truth: [f64; 2]) -> Self {
        Self {
            sensory,
            ground_truth,
            fitness: None,
        }
    }

    /// The same evaluation with a fitness.
    pub fn with_fitness(self, fitness: f64) -> Self {
        Self {
            fitness: Some(fitness),
            ..self
        }
    }
}

/// The interval a task's fitness lives in (spec section 16): `min` is the offset of the
/// QD-scores (every member counts `f − min ≥ 0`), `max − min` normalises the grid's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitnessBounds {
    pub min: f64,
    pub max: f64,
}

impl FitnessBounds {
    /// Bounds `[min, max]`, refused unless both are finite and `min < max`.
    pub fn new(min: f64, max: f64) -> Result<Self, String> {
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(format!(
                "fitness bounds must be finite numbers (min, max) with min < max (got ({min}, {max}))"
            ));
        }
        Ok(Self { min, max })
    }

    /// Whether `f` lies in the bounds.
    pub fn contains(&self, f: f64) -> bool {
        (self.min..=self.max).contains(&f)
    }
}

/// A task: a simulator plus the facts about its genotype and its sensory data that search,
/// metrics and figures need. Any caller may implement it; the built-in ones are
/// [`ballistic::Ballistic`] and [`air_hockey::AirHockey`].
///
/// Implementations must be pure functions of the genes, so that evaluation can run in
/// parallel and stay deterministic.
pub trait Task: Send + Sync {
    /// Number of genes in a genotype.
    fn genotype_len(&self) -> usize;
    /// The closed interval every gene lives in.
    fn gene_bounds(&self) -> (f64, f64);
    /// Runs the controller; `None` when it is dead (no meaningful behaviour).
    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation>;
    /// The shape of [`Evaluation::sensory`].
    fn sensory_shape(&self) -> SensoryShape;
    /// The ground truth's declaration; `None` when the task has none (then the `handcoded`
    /// variant and the KLC and coverage metrics are unavailable).
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }
    /// The bounds of the task's fitness, when it has one (spec section 16): then every live
    /// evaluation carries a fitness in them, which the metrics always record and the
    /// archive reads when `use_fitness` is set. `None` (the default): no fitness.
    fn fitness_bounds(&self) -> Option<FitnessBounds> {
        None
    }
    /// The descriptor of the `genotype` variant (spec section 3): the genes themselves
    /// unless the task says otherwise.
    fn genotype_descriptor(&self, genes: &[f64]) -> Vec<f64> {
        genes.to_vec()
    }
    /// Genotypes covering the gene space, for the reference distribution, the pretrained
    /// encoder's dataset and the latent-fill analysis; `size` is the task's own measure
    /// (points per gene for a grid, a count for random designs). The default is `size`
    /// uniform random genotypes drawn from `seed`.
    fn design(&self, size: usize, seed: u64) -> Vec<Vec<f64>> {
        uniform_design(self.genotype_len(), self.gene_bounds(), size, seed)
    }
    /// How many genotypes [`Task::design`] gives for `size` (without making them).
    fn design_len(&self, size: usize) -> usize {
        size
    }
    /// The default budget and design sizes.
    fn budget(&self) -> Budget {
        Budget {
            generations: 1000,
            offspring: 200,
            pretrain_design: 10_000,
            reference_design: 10_000,
        }
    }
    /// A file-name-safe name of the task and every setting its behaviour depends on (the
    /// start of its reference distribution's cache key).
    fn key(&self) -> String;
}

/// `size` genotypes of `len` genes drawn uniformly over `[lo, hi]` from `seed`.
pub fn uniform_design(len: usize, (lo, hi): (f64, f64), size: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..size)
        .map(|_| (0..len).map(|_| rng.random_range(lo..=hi)).collect())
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
