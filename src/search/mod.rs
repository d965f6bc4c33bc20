//! The search itself: curiosity selection, mutation, and the generation loop that composes
//! them with a task, a describer and an archive (spec section 7), driven by ask/tell.
//!
//! A [`Search`] owns its whole state. [`Search::ask`] gives the next genotypes to evaluate
//! and [`Search::tell`] takes one `Option<Evaluation>` per genotype (`None`: dead), so any
//! caller can evaluate with its own simulator; [`Search::step`] does both with the search's
//! task on its worker pool. The batches come in a fixed order: the `pretrained` encoder's
//! dataset (if any), the initial population (then replacements for its dead draws, until it
//! has every live individual it needs), then one batch of offspring per generation.
//! Training, re-encoding and the threshold rule all happen inside `tell`.

pub mod curiosity;
pub mod memory;
pub mod mutation;
pub mod selector;
pub mod settings;

use std::borrow::Cow;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::archive::threshold::{volume_adaptive, Moment, Schedule};
use crate::archive::{Archive, Batch, Individual, Outcome};
use crate::descriptor::learned::{self, Learned};
use crate::descriptor::{Context, Describer, Genotype, Handcoded, Variant};
use crate::encoder::diagnosis::{Diagnosis, Sample};
use crate::encoder::model::Model;
use crate::encoder::train::TrainingReport;
use crate::encoder::Shape;
use crate::metrics::quality::{self, Diversity, Grid, Occupancy, Quality};
use crate::metrics::{Coverage, Tracker};
use crate::task::{Evaluation, FitnessBounds, Task};
use curiosity::{PENALTY, REWARD};
pub use selector::Selector;
pub use settings::{
    CuriosityCredit, InitialThreshold, Initialisation, Reinsertion, ReinsertionOrder, Settings,
};

/// The share of l a container rebuild re-inserts at (`rebuild_period`; the AURORA code's
/// `dimensionality_reduction.hpp:339-362`).
pub const REBUILD_FACTOR: f64 = 0.9;

/// What one generation did.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationStats {
    pub generation: u64,
    pub size: usize,
    pub threshold: f64,
    /// The archive's metrics against the reference (when the search has one).
    pub coverage: Option<Coverage>,
    pub offspring_evaluated: usize,
    pub added: usize,
    pub replaced: usize,
    /// Rejected by the archive rule, plus dead throws.
    pub rejected: usize,
    /// Mean reconstruction RMSE of the generation's live offspring (learned variants).
    pub rmse: Option<f64>,
    /// Members dropped by the re-insertion after a retraining in this generation.
    pub dropped: Option<usize>,
    /// The lowest curiosity of a member after the generation's credits (its first negative
    /// value ends the `thesis` wheel's stall, spec section 15).
    pub min_curiosity: f64,
    /// Grid coverage, entropy and uniformity (a task with a ground truth; spec section 16).
    pub diversity: Option<Diversity>,
    /// The fitness metrics (a task with a fitness; spec section 16).
    pub quality: Option<Quality>,
}

/// Samples of a pretraining dataset that its training's diagnosis describes.
const DIAGNOSIS_SAMPLES: usize = 2000;

/// A training of the encoder, for the run directory to record.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingEvent {
    /// The generation it followed (0 also for the trainings before the first generation).
    pub generation: u64,
    pub report: TrainingReport,
    /// Members dropped by the re-insertion that followed (none before generation 0), and
    /// the archive's size before it.
    pub dropped: Option<usize>,
    pub size_before: usize,
    /// l before the training and after what followed it (the re-insertion's VAT).
    pub threshold: (f64, f64),
    /// How it went, on the samples it was trained on (none for an abandoned training).
    pub diagnosis: Option<Diagnosis>,
    /// The model as it stands after the training.
    pub model: Model,
}

impl TrainingEvent {
    /// Whether the re-insertion that followed dropped more than half of the archive.
    pub fn collapsed_the_archive(&self) -> bool {
        self.dropped.is_some_and(|d| 2 * d > self.size_before)
    }

    /// The training in one line (`log.txt`'s), then one line per warning.
    pub fn lines(&self) -> Vec<String> {
        let g = self.generation;
        let mut what = match &self.report.abandoned {
            Some(reason) => format!("training failed: {reason}"),
            None => format!("trained for {} epochs", self.report.epochs.len()),
        };
        if let Some(d) = &self.diagnosis {
            what.push_str(&format!(", {}", d.summary()));
        }
        if let Some(dropped) = self.dropped {
            what.push_str(&format!("; re-insertion dropped {dropped} members"));
        }
        let mut lines = vec![format!("generation {g}: {what}")];
        if self.collapsed_the_archive() {
            let (old, new) = self.threshold;
            lines.push(format!(
                "warning: the re-insertion after this training dropped {} of {} members (l {old} → {new}): the new codes put most of the archive within l of each other",
                self.dropped.unwrap_or_default(),
                self.size_before
            ));
        }
        if let Some(d) = &self.diagnosis {
            lines.extend(d.warnings());
        }
        lines
    }
}

/// A mistake in driving a search, or in what it was given.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Error {
    #[error("ask was called twice without a tell in between; tell the evaluations of the {0} genotypes asked first")]
    AskedTwice(usize),
    #[error("tell was called without an ask; ask for the genotypes to evaluate first")]
    NotAsked,
    #[error("{got} evaluations were told for the {expected} genotypes asked")]
    WrongCount { expected: usize, got: usize },
    #[error("evaluation {index}: its sensory data holds {got} values, the task's shape has {expected} (steps × channels)")]
    WrongShape {
        index: usize,
        expected: usize,
        got: usize,
    },
    #[error(
        "evaluation {index}: its sensory data holds a value that is not finite (NaN or infinite)"
    )]
    NotFinite { index: usize },
    #[error("evaluation {index}: its ground truth is not finite (NaN or infinite)")]
    GroundTruthNotFinite { index: usize },
    #[error("evaluation {index}: it has no fitness, but the task declares fitness bounds, so every live evaluation needs one")]
    NoFitness { index: usize },
    #[error("evaluation {index}: it has a fitness, but the task declares no fitness bounds; declare them (Task::fitness_bounds) or leave the fitness out")]
    UndeclaredFitness { index: usize },
    #[error("evaluation {index}: its fitness is not finite (NaN or infinite)")]
    FitnessNotFinite { index: usize },
    #[error("evaluation {index}: its fitness {fitness} lies outside the task's declared bounds [{min}, {max}]")]
    FitnessOutOfBounds {
        index: usize,
        fitness: f64,
        min: f64,
        max: f64,
    },
    #[error(
        "no genotype of the pretraining dataset was told alive, so the encoder has nothing to learn from"
    )]
    EmptyDataset,
    #[error(
        "the `handcoded` variant needs a task with a ground truth, and this one declares none"
    )]
    NoGroundTruth,
    #[error("a learned variant needs an encoder")]
    NoEncoder,
    #[error("{0}")]
    Encoder(String),
    #[error("worker threads: {0}")]
    Threads(String),
    /// Settings the task cannot serve ([`Settings::check`]).
    #[error("{0}")]
    Settings(String),
    #[error(
        "the reference distribution needs a task with a ground truth, and this one declares none"
    )]
    NoReferenceSpace,
    /// The settings' data cannot fit in this machine's memory ([`memory::check`]).
    #[error("{0}")]
    TooBig(String),
    #[error("{0}")]
    Reference(String),
    /// A saved state that does not fit its settings and task ([`Search::restore`]).
    #[error("the saved search does not fit its settings: {0}")]
    State(String),
    #[error(
        "the gene bounds [{0}, {1}] must be finite numbers with lo < hi and a finite width hi − lo"
    )]
    GeneBounds(String, String),
}

/// Refuses a reference the metrics cannot be computed against: empty, holding a value
/// that is not finite, or binned over bounds that are not a finite interval.
fn check_reference(bounds: &[(f64, f64); 2], reference: &[[f64; 2]]) -> Result<(), Error> {
    if let Some(Err(Error::GeneBounds(lo, hi))) = bounds
        .iter()
        .map(|&b| check_gene_bounds(b))
        .find(Result::is_err)
    {
        return Err(Error::Reference(format!(
            "the ground truth's bounds [{lo}, {hi}] must be finite numbers with lo < hi and a finite width"
        )));
    }
    if reference.is_empty() {
        return Err(Error::Reference(
            "the reference distribution is empty; give at least one ground truth".into(),
        ));
    }
    if let Some(i) = reference
        .iter()
        .position(|p| !p.iter().all(|v| v.is_finite()))
    {
        return Err(Error::Reference(format!(
            "reference point {i} is not finite (NaN or infinite); the reference holds finite ground truths only"
        )));
    }
    Ok(())
}

/// Refuses gene bounds that cannot be sampled or mutated: not finite, empty, or wider than
/// the largest `f64`.
pub fn check_gene_bounds((lo, hi): (f64, f64)) -> Result<(), Error> {
    if lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite() {
        Ok(())
    } else {
        let show = crate::files::format_f64;
        Err(Error::GeneBounds(show(lo), show(hi)))
    }
}

/// Refuses a thread count above 64 or 4 per core, whichever is more. More threads than that
/// only cost their start-up (10 000 threads make a 50-generation run take minutes instead of
/// a fraction of a second), and results do not depend on the count.
pub fn check_threads(threads: usize) -> Result<(), String> {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let limit = (4 * cores).max(64);
    if threads > limit {
        return Err(format!(
            "{threads} threads is more than this machine can use (at most {limit}: 64 or 4 per core, {cores} cores here); results do not depend on the thread count"
        ));
    }
    Ok(())
}

/// A worker pool of `threads` threads (0: one per core) to evaluate, describe and train on;
/// [`check_threads`] bounds the count.
pub fn worker_pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, Error> {
    check_threads(threads).map_err(Error::Threads)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map(Arc::new)
        .map_err(|e| Error::Threads(e.to_string()))
}

/// The describer of `settings`' variant for `task`.
pub fn describer(settings: &Settings, task: &Arc<dyn Task>) -> Result<Box<dyn Describer>, Error> {
    Ok(match settings.variant {
        Variant::Handcoded => {
            task.ground_truth().ok_or(Error::NoGroundTruth)?;
            Box::new(Handcoded)
        }
        Variant::Genotype => Box::new(Genotype { task: task.clone() }),
        Variant::Incremental | Variant::Pretrained => {
            let schedule = if settings.variant == Variant::Pretrained {
                learned::Schedule::Pretrained {
                    design: settings.pretrain_grid,
                    seed: settings.seed,
                }
            } else {
                learned::Schedule::Incremental {
                    train_initial: settings.train_initial,
                    retrain_after: settings.retrain_after.clone(),
                }
            };
            let kind = settings.encoder.ok_or(Error::NoEncoder)?;
            Shape::fits(kind, task.sensory_shape()).map_err(Error::Encoder)?;
            Box::new(Learned::new(
                kind,
                settings.network.clone(),
                task.sensory_shape(),
                settings.training.clone(),
                schedule,
            ))
        }
    })
}

/// Wall-clock time a search has spent in each phase of its run since it was built or
/// restored (for `aurora bench`; timing changes no result). The initial population's
/// describing, insertion and training count under the same names as a generation's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Phases {
    /// Drawing parents by curiosity and mutating them.
    pub select: Duration,
    /// Evaluating genotypes in [`Search::step`] (zero when the caller evaluates).
    pub evaluate: Duration,
    /// Describing the new individuals (the encoder's forward pass for learned variants).
    pub describe: Duration,
    /// Inserting into the archive, crediting curiosity and the threshold rule.
    pub insert: Duration,
    /// Training the encoder (pretraining, the initial training and every retraining; the
    /// describer's hooks count only when they trained).
    pub train: Duration,
    /// Re-describing and re-inserting the whole archive after a retraining.
    pub reencode: Duration,
}

impl Phases {
    /// Each phase with its name, in the order of a generation.
    pub fn named(&self) -> [(&'static str, Duration); 6] {
        [
            ("select", self.select),
            ("evaluate", self.evaluate),
            ("describe", self.describe),
            ("insert", self.insert),
            ("train", self.train),
            ("re-encode", self.reencode),
        ]
    }
}

/// A running search: the state of one run between two calls.
pub struct Search {
    settings: Settings,
    task: Arc<dyn Task>,
    describer: Box<dyn Describer>,
    schedule: Schedule,
    pool: Arc<rayon::ThreadPool>,
    /// The task's fitness bounds and ground-truth box, read once.
    fitness: Option<FitnessBounds>,
    truth_bounds: Option<[(f64, f64); 2]>,
    /// The metrics observer, when a reference distribution was given.
    tracker: Option<Tracker>,
    /// The members' cells of the quality-diversity grids, when the task has a ground truth.
    occupancy: Option<Occupancy>,
    /// Trainings not yet handed to the caller.
    trainings: Vec<TrainingEvent>,
    pub archive: Archive,
    rng: ChaCha8Rng,
    next_id: u64,
    /// The next generation to run.
    pub generation: u64,
    stage: Stage,
    /// What the last `ask` handed out, until its `tell`.
    asked: Option<Asked>,
    phases: Phases,
}

/// Where a search is in its fixed order of batches.
enum Stage {
    /// The describer's dataset is still to be evaluated.
    Dataset,
    /// Drawing the initial population: the live draws so far, in draw order.
    Initial(Vec<(Vec<f64>, Evaluation)>),
    Generations,
}

/// An asked batch waiting for its evaluations.
enum Asked {
    Dataset(usize),
    Initial(Vec<Vec<f64>>),
    Offspring(Vec<Child>),
}

impl Asked {
    fn len(&self) -> usize {
        match self {
            Asked::Dataset(n) => *n,
            Asked::Initial(g) => g.len(),
            Asked::Offspring(c) => c.len(),
        }
    }
}

/// Everything a search needs to continue exactly where it stopped (between generations);
/// the rest of [`Search`] is rebuilt from the settings (the neighbour index and the
/// histogram from the members, with results that do not depend on how they were built).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SearchState<'a> {
    /// The next generation to run.
    pub generation: u64,
    pub next_id: u64,
    pub rng: ChaCha8Rng,
    pub threshold: f64,
    /// The archive's members in slot order, sensory data included.
    pub members: Cow<'a, [Individual]>,
    /// The encoder's weights and scaler (learned variants).
    pub model: Option<Cow<'a, Model>>,
}

/// A child waiting for evaluation, with the parent it came from.
struct Child {
    parent_slot: usize,
    parent_id: u64,
    genes: Vec<f64>,
}

impl Search {
    /// A search of `task` with `settings`, evaluating on `pool` (the results do not depend
    /// on its size). Nothing is drawn yet: the first [`Search::ask`] starts it.
    pub fn new(
        settings: Settings,
        task: Arc<dyn Task>,
        pool: Arc<rayon::ThreadPool>,
    ) -> Result<Self, Error> {
        settings.check(task.as_ref())?;
        check_gene_bounds(task.gene_bounds())?;
        memory::check(memory::parts(&settings, task.as_ref())).map_err(Error::TooBig)?;
        let describer = describer(&settings, &task)?;
        let archive = Archive::new(
            describer.dimension(),
            settings.rule_params(),
            settings.threshold,
        );
        Ok(Self {
            schedule: settings.threshold_schedule(),
            rng: ChaCha8Rng::seed_from_u64(settings.seed),
            fitness: task.fitness_bounds(),
            truth_bounds: task.ground_truth().map(|g| g.bounds),
            settings,
            task,
            describer,
            pool,
            tracker: None,
            occupancy: None,
            trainings: Vec::new(),
            archive,
            next_id: 0,
            generation: 0,
            stage: Stage::Dataset,
            asked: None,
            phases: Phases::default(),
        })
    }

    /// Tracks KLC and coverage against the `reference` ground truths (spec section 12),
    /// binned over the task's declared ground-truth bounds.
    pub fn with_reference(mut self, reference: &[[f64; 2]]) -> Result<Self, Error> {
        let bounds = self
            .task
            .ground_truth()
            .ok_or(Error::NoReferenceSpace)?
            .bounds;
        check_reference(&bounds, reference)?;
        self.tracker = Some(Tracker::new(bounds, reference));
        self.reset_observers();
        Ok(self)
    }

    /// A search continuing from a saved state, between two generations.
    pub fn restore(
        settings: Settings,
        task: Arc<dyn Task>,
        pool: Arc<rayon::ThreadPool>,
        state: SearchState<'_>,
    ) -> Result<Self, Error> {
        let mut search = Self::new(settings, task, pool)?;
        search.check_state(&state).map_err(Error::State)?;
        search.stage = Stage::Generations;
        search.generation = state.generation;
        search.next_id = state.next_id;
        search.rng = state.rng;
        search.archive.threshold = state.threshold;
        if let Some(model) = state.model {
            search.describer.restore(model.into_owned());
        }
        for member in state.members.into_owned() {
            search.archive.push_unchecked(member);
        }
        search.reset_observers();
        Ok(search)
    }

    /// Refuses a saved state this search cannot continue from (a damaged or edited file
    /// whose checksum still holds): no member, a threshold that is not positive and finite,
    /// a member whose genes, sensory data, ground truth or descriptor do not have the
    /// task's and describer's sizes or are not finite, or a model missing, unneeded or of
    /// another encoder, shape or sensory shape than the settings.
    fn check_state(&self, state: &SearchState<'_>) -> Result<(), String> {
        if state.members.is_empty() {
            return Err("it holds no member".into());
        }
        if !(state.threshold > 0.0 && state.threshold.is_finite()) {
            return Err(format!("its threshold is {}", state.threshold));
        }
        let genes = self.task.genotype_len();
        let sensory = self.task.sensory_shape().len();
        let dim = self.archive.descriptor_dim();
        let (lo, hi) = self.task.gene_bounds();
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (slot, m) in state.members.iter().enumerate() {
            let e = &m.evaluation;
            let fits = m.genes.len() == genes
                && m.genes.iter().all(|g| (lo..=hi).contains(g))
                && e.sensory.len() == sensory
                && m.descriptor.len() == dim
                && finite(&m.genes)
                && finite(&e.sensory)
                && finite(&e.ground_truth)
                && finite(&m.descriptor)
                && m.curiosity.is_finite();
            if !fits {
                return Err(format!(
                    "member {slot} does not have {genes} genes within the gene bounds, {sensory} sensory values and a {dim}-D descriptor, all finite"
                ));
            }
        }
        let wanted = self
            .settings
            .encoder
            .filter(|_| self.settings.variant.is_learned());
        match (wanted, state.model.as_deref()) {
            (None, None) => Ok(()),
            (None, Some(_)) => Err("it holds a model, and these settings have no encoder".into()),
            (Some(_), None) => Err("it holds no model, and these settings train one".into()),
            (Some(kind), Some(model)) => {
                model.validate()?;
                let sensory = self.task.sensory_shape();
                if model.network != kind
                    || model.shape != self.settings.network
                    || model.scaler.shape() != sensory
                {
                    return Err(
                        "its model is of another encoder, network shape or sensory shape than these settings".into(),
                    );
                }
                Ok(())
            }
        }
    }

    /// The state to save, borrowing the archive. Only meaningful between generations
    /// ([`Search::is_initialised`]).
    pub fn state(&self) -> SearchState<'_> {
        SearchState {
            generation: self.generation,
            next_id: self.next_id,
            rng: self.rng.clone(),
            threshold: self.archive.threshold,
            members: Cow::Borrowed(self.archive.members()),
            model: self.describer.model().map(Cow::Borrowed),
        }
    }

    /// The settings it runs with.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The task it searches.
    pub fn task(&self) -> &Arc<dyn Task> {
        &self.task
    }

    /// Whether the initial population is in the archive (the next batch is a generation's
    /// offspring).
    pub fn is_initialised(&self) -> bool {
        matches!(self.stage, Stage::Generations)
    }

    /// Trainings since the last call, oldest first.
    pub fn take_trainings(&mut self) -> Vec<TrainingEvent> {
        std::mem::take(&mut self.trainings)
    }

    /// The encoder of a learned variant.
    pub fn model(&self) -> Option<&Model> {
        self.describer.model()
    }

    /// The archive's metrics against the reference, if one was given.
    pub fn coverage(&self) -> Option<Coverage> {
        self.tracker.as_ref().map(Tracker::coverage)
    }

    /// The grid of the quality-diversity metrics, when the task has a ground truth.
    fn metrics_grid(&self) -> Option<Grid> {
        self.truth_bounds.map(|bounds| Grid {
            bounds,
            cells: self.settings.metrics.grid,
        })
    }

    /// The archive's grid coverage, entropy and uniformity, when the task has a ground truth.
    pub fn diversity(&self) -> Option<Diversity> {
        self.occupancy.as_ref()?.diversity()
    }

    /// The archive's fitness metrics, when the task has a fitness.
    pub fn quality(&self) -> Option<Quality> {
        let bounds = self.fitness?;
        let members = self.archive.members().iter().filter_map(|m| {
            let e = &m.evaluation;
            e.fitness.map(|f| (&e.ground_truth, f))
        });
        quality::quality(members, bounds, self.metrics_grid().as_ref())
    }

    /// The metrics observer, if a reference was given.
    pub fn tracker(&self) -> Option<&Tracker> {
        self.tracker.as_ref()
    }

    /// Where the time has gone since the search was built or restored.
    pub fn phases(&self) -> Phases {
        self.phases
    }

    /// The next genotypes to evaluate (see the module docs for their order). Each must be
    /// told back, in order, by the next [`Search::tell`].
    pub fn ask(&mut self) -> Result<Vec<Vec<f64>>, Error> {
        if let Some(asked) = &self.asked {
            return Err(Error::AskedTwice(asked.len()));
        }
        if matches!(self.stage, Stage::Dataset) {
            match self.describer.dataset(self.task.as_ref()) {
                Some(design) => {
                    self.asked = Some(Asked::Dataset(design.len()));
                    return Ok(design);
                }
                None => self.stage = Stage::Initial(Vec::new()),
            }
        }
        let (genotypes, asked) = match &self.stage {
            Stage::Dataset => unreachable!("the dataset stage ends above"),
            Stage::Initial(live) => {
                // Exactly as many draws as live individuals are missing, so the population
                // is the first live draws of the stream, whatever dies.
                let needed = self.initial_size() - live.len();
                let draws: Vec<Vec<f64>> = (0..needed).map(|_| self.random_genes()).collect();
                (draws.clone(), Asked::Initial(draws))
            }
            Stage::Generations => {
                let start = Instant::now();
                let children = self.offspring();
                self.phases.select += start.elapsed();
                let genes = children.iter().map(|c| c.genes.clone()).collect();
                (genes, Asked::Offspring(children))
            }
        };
        self.asked = Some(asked);
        Ok(genotypes)
    }

    /// The evaluations of the genotypes of the last [`Search::ask`], one per genotype in
    /// its order (`None`: dead). Returns the generation's statistics when the batch was a
    /// generation's offspring, `None` for the batches before the first generation.
    pub fn tell(
        &mut self,
        evaluations: Vec<Option<Evaluation>>,
    ) -> Result<Option<GenerationStats>, Error> {
        let asked = self.asked.as_ref().ok_or(Error::NotAsked)?;
        if evaluations.len() != asked.len() {
            return Err(Error::WrongCount {
                expected: asked.len(),
                got: evaluations.len(),
            });
        }
        let expected = self.task.sensory_shape().len();
        for (index, e) in evaluations.iter().enumerate() {
            let Some(e) = e else { continue };
            if e.sensory.len() != expected {
                return Err(Error::WrongShape {
                    index,
                    expected,
                    got: e.sensory.len(),
                });
            }
            if !e.sensory.iter().all(|v| v.is_finite()) {
                return Err(Error::NotFinite { index });
            }
            if !e.ground_truth.iter().all(|v| v.is_finite()) {
                return Err(Error::GroundTruthNotFinite { index });
            }
            match (e.fitness, self.fitness) {
                (None, None) => {}
                (None, Some(_)) => return Err(Error::NoFitness { index }),
                (Some(_), None) => return Err(Error::UndeclaredFitness { index }),
                (Some(f), Some(_)) if !f.is_finite() => {
                    return Err(Error::FitnessNotFinite { index })
                }
                (Some(fitness), Some(b)) if !b.contains(fitness) => {
                    return Err(Error::FitnessOutOfBounds {
                        index,
                        fitness,
                        min: b.min,
                        max: b.max,
                    })
                }
                (Some(_), Some(_)) => {}
            }
        }
        if matches!(asked, Asked::Dataset(_)) && evaluations.iter().all(Option::is_none) {
            return Err(Error::EmptyDataset);
        }
        Ok(match self.asked.take().expect("checked above") {
            Asked::Dataset(_) => {
                self.learn_dataset(evaluations);
                None
            }
            Asked::Initial(draws) => {
                self.collect_initial(draws, evaluations);
                None
            }
            Asked::Offspring(children) => Some(self.generation_done(children, evaluations)),
        })
    }

    /// Evaluates genotypes with the search's task, in parallel on its pool.
    pub fn evaluate(&self, genotypes: &[Vec<f64>]) -> Vec<Option<Evaluation>> {
        let task = self.task.as_ref();
        self.pool
            .install(|| genotypes.par_iter().map(|g| task.evaluate(g)).collect())
    }

    /// One round of ask, evaluation with the search's task, and tell: a generation's
    /// statistics, or `None` for a batch before the first generation.
    pub fn step(&mut self) -> Option<GenerationStats> {
        let genotypes = self.ask().expect("step asks after its own tell");
        let start = Instant::now();
        let evaluations = self.evaluate(&genotypes);
        self.phases.evaluate += start.elapsed();
        self.tell(evaluations)
            .expect("the search's own task evaluates what it asks")
    }

    /// Steps until the initial population is in the archive (the pretrained encoder
    /// trained, the initial one too where the settings say so).
    pub fn initialise(&mut self) {
        while !self.is_initialised() {
            self.step();
        }
    }

    fn initial_size(&self) -> usize {
        self.settings.initial_batches * self.settings.initial_population
    }

    /// `pretrained`: trains the encoder on the dataset's live throws.
    fn learn_dataset(&mut self, evaluations: Vec<Option<Evaluation>>) {
        let data: Vec<&[f64]> = evaluations
            .iter()
            .flatten()
            .map(|e| e.sensory.as_slice())
            .collect();
        let ctx = Context {
            rng: &mut self.rng,
            pool: &self.pool,
        };
        let start = Instant::now();
        if let Some(report) = self.describer.learn_dataset(&data, ctx) {
            self.phases.train += start.elapsed();
            // The dataset as the trained encoder describes it, for the diagnosis (its first
            // DIAGNOSIS_SAMPLES samples: an estimate, at a bounded cost).
            let mut trained: Vec<Individual> = evaluations
                .into_iter()
                .flatten()
                .take(DIAGNOSIS_SAMPLES)
                .map(|e| Individual {
                    id: 0,
                    genes: Vec::new(),
                    evaluation: e,
                    descriptor: Vec::new(),
                    curiosity: 0.0,
                    reconstruction_error: None,
                })
                .collect();
            if report.abandoned.is_none() {
                self.describer.describe(&mut trained, &self.pool);
            }
            let diagnosis = self.diagnose(&report, &trained);
            let l = self.archive.threshold;
            self.record_training(report, diagnosis, None, 0, l);
        }
        self.stage = Stage::Initial(Vec::new());
    }

    /// Keeps the live draws; once the initial population is complete, describes it, sets
    /// l and fills the archive (spec section 7).
    fn collect_initial(&mut self, draws: Vec<Vec<f64>>, evaluations: Vec<Option<Evaluation>>) {
        let size = self.initial_size();
        let Stage::Initial(live) = &mut self.stage else {
            unreachable!("initial draws are asked only while drawing the initial population")
        };
        live.extend(
            draws
                .into_iter()
                .zip(evaluations)
                .filter_map(|(g, e)| e.map(|e| (g, e))),
        );
        if live.len() < size {
            return;
        }
        let live = std::mem::take(live);
        let population: Vec<Individual> = live
            .into_iter()
            .map(|(genes, evaluation)| self.newborn(genes, evaluation))
            .collect();
        let data: Vec<&[f64]> = population
            .iter()
            .map(|i| i.evaluation.sensory.as_slice())
            .collect();
        let ctx = Context {
            rng: &mut self.rng,
            pool: &self.pool,
        };
        let start = Instant::now();
        let trained = self.describer.learn_initial(&data, ctx);
        if trained.is_some() {
            self.phases.train += start.elapsed();
        }
        let threshold_before = self.archive.threshold;
        let start = Instant::now();
        let mut batches: Vec<Vec<Individual>> = Vec::new();
        let mut population = population.into_iter();
        for _ in 0..self.settings.initial_batches {
            let mut batch: Vec<Individual> = population
                .by_ref()
                .take(self.settings.initial_population)
                .collect();
            self.describer.describe(&mut batch, &self.pool);
            batches.push(batch);
        }
        self.phases.describe += start.elapsed();
        let start = Instant::now();
        let from_data = self.settings.initial_threshold == InitialThreshold::Vat;
        if from_data || self.describer.initial_descriptors_last() {
            let descriptors: Vec<&[f64]> = batches
                .iter()
                .flatten()
                .map(|i| i.descriptor.as_slice())
                .collect();
            self.archive.threshold = if from_data {
                volume_adaptive(&descriptors, self.settings.vat_k)
            } else {
                self.schedule
                    .next(self.archive.threshold, Moment::Initial(&descriptors))
            };
        }
        self.phases.insert += start.elapsed();
        if let Some(report) = trained {
            let diagnosis = self.diagnose(&report, batches.iter().flatten());
            self.record_training(report, diagnosis, None, 0, threshold_before);
        }
        for batch in batches {
            match self.settings.initialisation {
                Initialisation::AsIs => batch
                    .into_iter()
                    .for_each(|i| self.archive.push_unchecked(i)),
                Initialisation::ArchiveRule => {
                    self.archive.insert_batch(batch, Batch::Sequential);
                }
            }
        }
        self.reset_observers();
        self.stage = Stage::Generations;
    }

    /// The tracker and the occupancy start again from the archive as it stands.
    fn reset_observers(&mut self) {
        let members = self.archive.members();
        let truths = || members.iter().map(|m| &m.evaluation.ground_truth);
        if let Some(tracker) = &mut self.tracker {
            tracker.reset(truths());
        }
        self.occupancy = self
            .metrics_grid()
            .map(|grid| Occupancy::of(grid, truths()));
    }

    /// How a training went on `trained`, its samples as the new model describes them (none
    /// for an abandoned training).
    fn diagnose<'a>(
        &self,
        report: &TrainingReport,
        trained: impl IntoIterator<Item = &'a Individual>,
    ) -> Option<Diagnosis> {
        if report.abandoned.is_some() {
            return None;
        }
        let samples: Vec<Sample> = trained
            .into_iter()
            .filter_map(|m| {
                Some(Sample {
                    sensory: &m.evaluation.sensory,
                    code: &m.descriptor,
                    rmse: m.reconstruction_error?,
                })
            })
            .collect();
        Diagnosis::of(report, &self.model()?.scaler, &samples)
    }

    /// Queues a training (just finished, its model in place) for the caller, with its
    /// diagnosis, what the re-insertion that followed dropped of the archive's
    /// `size_before`, and l before it.
    fn record_training(
        &mut self,
        report: TrainingReport,
        diagnosis: Option<Diagnosis>,
        dropped: Option<usize>,
        size_before: usize,
        threshold_before: f64,
    ) {
        let model = self
            .model()
            .cloned()
            .expect("a trained describer has its model");
        self.trainings.push(TrainingEvent {
            generation: self.generation,
            report,
            dropped,
            size_before,
            threshold: (threshold_before, self.archive.threshold),
            diagnosis,
            model,
        });
    }

    /// Uniform random genes over the task's bounds.
    fn random_genes(&mut self) -> Vec<f64> {
        let (lo, hi) = self.task.gene_bounds();
        (0..self.task.genotype_len())
            .map(|_| self.rng.random_range(lo..=hi))
            .collect()
    }

    fn newborn(&mut self, genes: Vec<f64>, evaluation: Evaluation) -> Individual {
        self.next_id += 1;
        Individual {
            id: self.next_id - 1,
            genes,
            evaluation,
            descriptor: Vec::new(),
            curiosity: 0.0,
            reconstruction_error: None,
        }
    }

    /// A generation's children: parents drawn by the selector and mutated; clones are
    /// dropped before evaluation where the settings say so.
    fn offspring(&mut self) -> Vec<Child> {
        let settings = &self.settings;
        let wheel = settings.selector.wheel(
            &self.archive,
            settings.curiosity,
            settings.novelty_neighbours,
            &mut self.rng,
        );
        let mutation = settings.mutation();
        let bounds = self.task.gene_bounds();
        let mut children = Vec::with_capacity(settings.offspring);
        for _ in 0..settings.offspring {
            let parent_slot = wheel.spin(&mut self.rng);
            let parent = &self.archive.members()[parent_slot];
            let child = mutation.mutate(&parent.genes, bounds, &mut self.rng);
            // Illegal children (the thesis code's mutation only) vanish unevaluated.
            if child.legal && (child.mutated || !settings.discard_clones) {
                children.push(Child {
                    parent_slot,
                    parent_id: parent.id,
                    genes: child.genes,
                });
            }
        }
        children
    }

    /// The rest of a generation once its offspring are evaluated: describe → insert →
    /// update curiosity → threshold rule → the describer's hook (spec section 7).
    fn generation_done(
        &mut self,
        children: Vec<Child>,
        evaluations: Vec<Option<Evaluation>>,
    ) -> GenerationStats {
        // Dead throws are rejections; live children go on to the archive.
        let mut credits = Vec::with_capacity(children.len());
        let mut live = Vec::new();
        let mut live_parents = Vec::new();
        let offspring_evaluated = children.len();
        for (child, evaluation) in children.into_iter().zip(evaluations) {
            match evaluation {
                None => credits.push((child.parent_slot, child.parent_id, PENALTY)),
                Some(e) => {
                    live_parents.push((child.parent_slot, child.parent_id));
                    live.push(self.newborn(child.genes, e));
                }
            }
        }
        let start = Instant::now();
        let rmse = self.describer.describe(&mut live, &self.pool);
        self.phases.describe += start.elapsed();
        let start = Instant::now();
        let grounds: Vec<[f64; 2]> = live.iter().map(|i| i.evaluation.ground_truth).collect();
        let outcomes = self.archive.insert_batch(live, self.settings.batch);

        let (mut added, mut replaced) = (0, 0);
        for ((outcome, ground), (slot, id)) in outcomes.iter().zip(&grounds).zip(live_parents) {
            match outcome {
                Outcome::Added => added += 1,
                Outcome::Replaced(evicted) => {
                    replaced += 1;
                    let gone = &evicted.evaluation.ground_truth;
                    if let Some(t) = &mut self.tracker {
                        t.left(gone);
                    }
                    if let Some(o) = &mut self.occupancy {
                        o.remove(gone);
                    }
                }
                Outcome::Rejected => {}
            }
            if outcome.accepted() {
                if let Some(t) = &mut self.tracker {
                    t.entered(ground);
                }
                if let Some(o) = &mut self.occupancy {
                    o.add(ground);
                }
            }
            credits.push((slot, id, if outcome.accepted() { REWARD } else { PENALTY }));
        }
        // A parent replaced earlier in this generation no longer collects, unless the
        // thesis code's slot credit gives it to whoever holds the slot now.
        let to_slot = self.settings.curiosity_credit == CuriosityCredit::Slot;
        for (slot, id, credit) in credits {
            let member = self.archive.member_mut(slot);
            if member.id == id || to_slot {
                member.curiosity += credit;
            }
        }
        let min_curiosity = self
            .archive
            .members()
            .iter()
            .map(|m| m.curiosity)
            .fold(f64::INFINITY, f64::min);

        // The AURORA code's container updates come before its size-control step.
        let update_first = self.settings.reinsertion == Reinsertion::ContainerUpdate;
        if !update_first {
            self.step_threshold();
        }
        self.phases.insert += start.elapsed();
        let dropped = self.after_generation();
        let period = self.settings.rebuild_period;
        let start = Instant::now();
        if dropped.is_none() && period > 0 && (self.generation + 1).is_multiple_of(period) {
            let members = self.archive.take_members();
            self.reinsert(members, true);
        }
        if update_first {
            self.step_threshold();
        }
        self.phases.insert += start.elapsed();

        let stats = GenerationStats {
            generation: self.generation,
            size: self.archive.len(),
            threshold: self.archive.threshold,
            coverage: self.coverage(),
            offspring_evaluated,
            added,
            replaced,
            rejected: offspring_evaluated - added - replaced,
            rmse,
            dropped,
            min_curiosity,
            diversity: self.diversity(),
            quality: self.quality(),
        };
        self.generation += 1;
        stats
    }

    /// The generation's own threshold-rule step (container-size control).
    fn step_threshold(&mut self) {
        self.archive.threshold = self.schedule.next(
            self.archive.threshold,
            Moment::Generation {
                generation: self.generation,
                size: self.archive.len(),
            },
        );
    }

    /// Re-inserts `members`, one after another in the order `reinsertion_order` says, as
    /// `reinsertion` says: a rebuild (`rebuild_period`) or any container update at
    /// [`REBUILD_FACTOR`]·l with l restored after, a container update of a learned
    /// descriptor after one size-control step, and a plain re-insertion after a retraining
    /// at l.
    fn reinsert(&mut self, mut members: Vec<Individual>, rebuild: bool) {
        if self.settings.reinsertion_order == ReinsertionOrder::Birth {
            members.sort_unstable_by_key(|m| m.id);
        }
        let update = self.settings.reinsertion == Reinsertion::ContainerUpdate;
        if update && self.settings.variant.is_learned() && self.generation > 1 {
            let size = members.len();
            self.archive.threshold = self
                .schedule
                .next(self.archive.threshold, Moment::ContainerUpdate { size });
        }
        let l = self.archive.threshold;
        if rebuild || update {
            self.archive.threshold = REBUILD_FACTOR * l;
        }
        self.archive.insert_batch(members, Batch::Sequential);
        self.archive.threshold = l;
        self.reset_observers();
    }

    /// The describer's hook; after a retraining, re-encodes every member, lets the
    /// threshold rule see the new descriptors and re-inserts the members one by one (spec
    /// section 8). Returns the members dropped when a training ran.
    fn after_generation(&mut self) -> Option<usize> {
        let ctx = Context {
            rng: &mut self.rng,
            pool: &self.pool,
        };
        let start = Instant::now();
        let report = self
            .describer
            .after_generation(self.generation, self.archive.members(), ctx);
        // Only a hook that trained counts (the others merely check the schedule).
        let report = report?;
        self.phases.train += start.elapsed();
        let (before, threshold_before) = (self.archive.len(), self.archive.threshold);
        let start = Instant::now();
        let mut diagnosis = None;
        if report.abandoned.is_none() {
            let mut members = self.archive.take_members();
            self.describer.describe(&mut members, &self.pool);
            diagnosis = self.diagnose(&report, &members);
            let descriptors: Vec<&[f64]> =
                members.iter().map(|m| m.descriptor.as_slice()).collect();
            self.archive.threshold = self
                .schedule
                .next(self.archive.threshold, Moment::Redescribed(&descriptors));
            self.reinsert(members, false);
        }
        self.phases.reencode += start.elapsed();
        let dropped = before - self.archive.len();
        self.record_training(report, diagnosis, Some(dropped), before, threshold_before);
        Some(dropped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::EncoderKind;
    use crate::task::ballistic::Ballistic;
    use settings::Preset;

    /// A preset's settings for a variant, with the preset's ballistic task.
    struct Config {
        search: Settings,
        task: Arc<dyn Task>,
    }

    impl Config {
        fn preset(preset: Preset, variant: Variant) -> Self {
            let task: Arc<dyn Task> = match preset {
                Preset::Thesis => Arc::new(Ballistic::thesis()),
                Preset::Cully2019 | Preset::AuroraCsc => Arc::new(Ballistic::cully2019()),
                Preset::ThesisCode => Arc::new(Ballistic {
                    dead_throws: crate::task::ballistic::DeadThrows::Kept,
                    ..Ballistic::thesis()
                }),
            };
            let encoder = variant.is_learned().then_some(EncoderKind::Ae);
            Self {
                search: Settings::defaults(preset, variant, encoder, &task.budget()),
                task,
            }
        }

        fn task(&self) -> Arc<dyn Task> {
            self.task.clone()
        }
    }
    use crate::metrics::reference::{self, ReferenceSpec};
    use crate::metrics::GroundTruthHistogram;

    fn pool() -> Arc<rayon::ThreadPool> {
        worker_pool(1).unwrap()
    }

    fn search(config: &Config) -> Search {
        let mut s = Search::new(config.search.clone(), config.task(), pool()).unwrap();
        s.initialise();
        s
    }

    fn small_reference() -> ReferenceSpec {
        ReferenceSpec {
            grid: 50,
            threshold: 0.01,
            seed: 0,
            epsilon: 0.1,
        }
    }

    #[test]
    fn the_phases_account_for_the_time_where_the_work_is() {
        let timed = |variant| {
            let mut config = Config::preset(Preset::Thesis, variant);
            config.search.training.epochs = 2;
            let start = Instant::now();
            let mut s = search(&config);
            for _ in 0..3 {
                s.step();
            }
            (s.phases(), start.elapsed())
        };
        let (fixed, wall) = timed(Variant::Handcoded);
        let sum = |p: Phases| p.named().iter().map(|(_, d)| *d).sum::<Duration>();
        assert!(sum(fixed) <= wall);
        assert_eq!(
            (fixed.train, fixed.reencode),
            (Duration::ZERO, Duration::ZERO)
        );
        assert!(fixed.evaluate > Duration::ZERO && fixed.insert > Duration::ZERO);
        // The incremental variant trains on its initial population (spec section 3).
        let (learned, wall) = timed(Variant::Incremental);
        assert!(sum(learned) <= wall);
        assert!(learned.train > Duration::ZERO && learned.describe > Duration::ZERO);
    }

    #[test]
    fn a_search_can_move_to_another_thread() {
        fn send<T: Send + 'static>() {}
        send::<Search>();
    }

    #[test]
    fn generation_counts_add_up_and_dead_throws_stay_out() {
        for preset in [Preset::Thesis, Preset::Cully2019] {
            let config = Config::preset(preset, Variant::Handcoded);
            let refpoints = reference::build(config.task().as_ref(), &small_reference());
            let mut search = Search::new(config.search.clone(), config.task(), pool())
                .unwrap()
                .with_reference(&refpoints)
                .unwrap();
            search.initialise();
            if preset == Preset::Thesis {
                assert_eq!(search.archive.len(), 200);
            }
            for g in 0..30 {
                let before = search.archive.len();
                let s = search.step().expect("a generation");
                assert_eq!(s.generation, g);
                assert_eq!(s.added + s.replaced + s.rejected, s.offspring_evaluated);
                assert_eq!(s.size, before + s.added);
                if preset == Preset::Cully2019 {
                    assert_eq!(s.offspring_evaluated, 200); // clones are evaluated
                } else {
                    assert!(s.offspring_evaluated < 100); // ~19% of 200 mutate
                }
            }
            let task = config.task();
            assert!(search
                .archive
                .members()
                .iter()
                .all(|m| task.evaluate(&m.genes).is_some()));
            // The incrementally kept histogram equals one built from scratch.
            let fresh = GroundTruthHistogram::from_points(
                search
                    .archive
                    .members()
                    .iter()
                    .map(|m| &m.evaluation.ground_truth),
            );
            assert_eq!(search.tracker().unwrap().archive(), &fresh);
            // So does the occupancy of the quality-diversity grids.
            let grid = search.metrics_grid().unwrap();
            let members = search.archive.members();
            let fresh = Occupancy::of(grid, members.iter().map(|m| &m.evaluation.ground_truth));
            assert_eq!(search.occupancy.as_ref(), Some(&fresh));
        }
    }

    /// The ballistic task with a constant fitness in `[c − 1, c + 1]`.
    struct ConstantFitness(Ballistic, f64);

    impl Task for ConstantFitness {
        fn genotype_len(&self) -> usize {
            self.0.genotype_len()
        }
        fn gene_bounds(&self) -> (f64, f64) {
            self.0.gene_bounds()
        }
        fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
            Some(self.0.evaluate(genes)?.with_fitness(self.1))
        }
        fn sensory_shape(&self) -> crate::task::SensoryShape {
            self.0.sensory_shape()
        }
        fn ground_truth(&self) -> Option<crate::task::GroundTruth> {
            self.0.ground_truth()
        }
        fn fitness_bounds(&self) -> Option<FitnessBounds> {
            Some(FitnessBounds::new(self.1 - 1.0, self.1 + 1.0).unwrap())
        }
        fn genotype_descriptor(&self, genes: &[f64]) -> Vec<f64> {
            self.0.genotype_descriptor(genes)
        }
        fn key(&self) -> String {
            self.0.key()
        }
    }

    #[test]
    fn a_constant_fitness_read_by_the_archive_gives_the_same_search() {
        // Every insertion, the initial archive rule and the re-insertion after retraining
        // see Q tie: the archive is the one of a search without fitness. (For cully2019 the
        // constant must not be 0, under which it never replaces: spec section 16.)
        for (preset, variant) in [
            (Preset::Thesis, Variant::Genotype),
            (Preset::Cully2019, Variant::Genotype),
            (Preset::Thesis, Variant::Incremental),
            (Preset::Cully2019, Variant::Incremental),
        ] {
            let mut config = Config::preset(preset, variant);
            config.search.training.epochs = 2;
            config.search.training.max_epochs = 4;
            config.search.retrain_after = vec![2, 4];
            let run = |task: Arc<dyn Task>, use_fitness: bool| {
                let mut settings = config.search.clone();
                settings.use_fitness = use_fitness;
                let mut s = Search::new(settings, task, pool()).unwrap();
                s.initialise();
                let stats: Vec<_> = (0..6).map(|_| s.step().unwrap()).collect();
                let members: Vec<_> = s
                    .archive
                    .members()
                    .iter()
                    .map(|m| (m.id, m.descriptor.clone(), m.curiosity))
                    .collect();
                (members, stats.iter().map(|s| s.size).collect::<Vec<_>>())
            };
            let ballistic = match preset {
                Preset::Cully2019 => Ballistic::cully2019(),
                _ => Ballistic::thesis(),
            };
            let plain = run(config.task(), false);
            for constant in [-1.0, 2.5] {
                let task = Arc::new(ConstantFitness(ballistic.clone(), constant));
                assert_eq!(plain, run(task, true), "{preset:?} {variant:?} {constant}");
            }
        }
    }

    #[test]
    fn a_restored_search_continues_identically() {
        let config = Config::preset(Preset::Cully2019, Variant::Genotype);
        let mut a = search(&config);
        for _ in 0..5 {
            a.step();
        }
        let saved = postcard::to_allocvec(&a.state()).unwrap();
        let state: SearchState = postcard::from_bytes(&saved).unwrap();
        let mut b = Search::restore(config.search.clone(), config.task(), pool(), state).unwrap();
        for _ in 0..10 {
            assert_eq!(a.step(), b.step());
        }
        assert_eq!(a.archive.members(), b.archive.members());
    }

    #[test]
    fn a_rebuild_reinserts_every_member_at_nine_tenths_of_l() {
        let mut config = Config::preset(Preset::Cully2019, Variant::Handcoded);
        config.search.threshold = 0.02;
        let mut plain = search(&config);
        config.search.rebuild_period = 4;
        let mut rebuilt = search(&config);
        for _ in 0..3 {
            assert_eq!(plain.step(), rebuilt.step());
        }
        // l triples (as container-size control would raise it over many generations): the
        // rebuild at the end of generation 3 then thins the archive out.
        plain.archive.threshold *= 3.0;
        rebuilt.archive.threshold *= 3.0;
        plain.step();
        rebuilt.step();
        let l = plain.archive.threshold;
        let mut by_hand = crate::archive::Archive::new(2, plain.settings.rule_params(), 0.9 * l);
        by_hand.insert_batch(plain.archive.members().to_vec(), Batch::Sequential);
        assert_eq!(rebuilt.archive.members(), by_hand.members());
        assert_eq!(rebuilt.archive.threshold, l);
        assert!(rebuilt.archive.len() < plain.archive.len());
        // No rebuild in the generations between.
        let size = rebuilt.archive.len();
        let stats = rebuilt.step().unwrap();
        assert_eq!(stats.size, size + stats.added);
    }

    #[test]
    fn a_container_update_rebuilds_before_the_generations_size_control_step() {
        use crate::archive::threshold::container_size_control;
        let mut config = Config::preset(Preset::AuroraCsc, Variant::Handcoded);
        config.search.threshold = 0.02;
        let mut update = search(&config);
        config.search.reinsertion = Reinsertion::Plain;
        let mut plain = search(&config);
        // Generations 0-8 have no rebuild, and the two orders agree.
        for _ in 0..9 {
            assert_eq!(plain.step(), update.step());
        }
        // l triples, so that the rebuild thins the archive out.
        plain.archive.threshold *= 3.0;
        update.archive.threshold *= 3.0;
        let (l, size) = (plain.archive.threshold, plain.archive.len());
        let (p, u) = (plain.step().unwrap(), update.step().unwrap());
        assert_eq!(p.added, u.added);
        let step = |n| container_size_control(l, n, 5e-6, 10_000);
        // Plain steps l from the size the offspring left, then rebuilds at 0.9 of it; the
        // container update rebuilds at 0.9·l first (a hand-coded descriptor's update steps
        // nothing) and steps from the size the rebuild left.
        assert_eq!(plain.archive.threshold, step(size + p.added));
        assert_eq!(update.archive.threshold, step(update.archive.len()));
        assert!(update.archive.len() < size + u.added);
        assert_ne!(plain.archive.threshold, update.archive.threshold);
    }

    #[test]
    fn a_learned_descriptors_container_update_steps_l_then_reinserts_at_nine_tenths() {
        use crate::archive::threshold::container_size_control;
        let mut config = Config::preset(Preset::AuroraCsc, Variant::Incremental);
        config.search.training.epochs = 2;
        let mut s = search(&config);
        for _ in 0..3 {
            s.step();
        }
        s.archive.threshold *= 4.0;
        let l = s.archive.threshold;
        let members = s.archive.members().to_vec();
        let stepped = container_size_control(l, members.len(), 5e-6, 10_000);
        let mut by_hand =
            crate::archive::Archive::new(2, s.settings.rule_params(), REBUILD_FACTOR * stepped);
        by_hand.insert_batch(members.clone(), Batch::Sequential);
        let taken = s.archive.take_members();
        s.reinsert(taken, false);
        assert_eq!(s.archive.members(), by_hand.members());
        assert_eq!(s.archive.threshold, stepped);
        assert!(s.archive.len() < members.len());
        // Plainly, a retraining's re-insertion is at l itself, which stays.
        s.settings.reinsertion = Reinsertion::Plain;
        s.archive.threshold = l;
        let mut at_l = crate::archive::Archive::new(2, s.settings.rule_params(), l);
        at_l.insert_batch(members.clone(), Batch::Sequential);
        s.archive.take_members();
        s.reinsert(members, false);
        assert_eq!(s.archive.members(), at_l.members());
        assert_eq!(s.archive.threshold, l);
    }

    #[test]
    fn a_birth_order_rebuild_keeps_the_older_of_two_crowded_members() {
        let config = Config::preset(Preset::AuroraCsc, Variant::Handcoded);
        let mut s = search(&config);
        s.step();
        // Two members 0.5·l apart, the younger (id 7) in the first slot, as after a
        // replacement. At 0.9·l the second to go back has the first within the threshold
        // and no other member to be compared with, so it is rejected.
        let l = s.archive.threshold;
        let mut members = s.archive.take_members();
        members.truncate(2);
        for (m, (id, x)) in members.iter_mut().zip([(7, 0.0), (3, 0.5 * l)]) {
            m.id = id;
            m.descriptor = vec![x, 0.0];
        }
        let ids = |s: &Search| s.archive.members().iter().map(|m| m.id).collect::<Vec<_>>();
        s.reinsert(members.clone(), true);
        assert_eq!(ids(&s), [7]);
        s.settings.reinsertion_order = ReinsertionOrder::Birth;
        s.archive.take_members();
        s.reinsert(members, true);
        assert_eq!(ids(&s), [3]);
        assert_eq!(s.archive.threshold, l);
    }

    #[test]
    fn genotype_threshold_is_set_by_vat_from_the_initial_population() {
        let config = Config::preset(Preset::Thesis, Variant::Genotype);
        let search = search(&config);
        let descriptors: Vec<&[f64]> = search
            .archive
            .members()
            .iter()
            .map(|m| m.descriptor.as_slice())
            .collect();
        assert_eq!(descriptors[0], search.archive.members()[0].genes.as_slice());
        let expect = crate::archive::threshold::volume_adaptive(&descriptors, 60000.0);
        assert_eq!(search.archive.threshold, expect);
        // 200 live points of the unit square span most of its diagonal.
        assert!(expect > 1.0 / 60000f64.sqrt() && expect < 2f64.sqrt() / 60000f64.sqrt());
    }

    #[test]
    fn ask_and_tell_are_checked() {
        let config = Config::preset(Preset::Thesis, Variant::Handcoded);
        let task = config.task();
        let mut s = Search::new(config.search.clone(), task.clone(), pool()).unwrap();
        assert_eq!(s.tell(Vec::new()), Err(Error::NotAsked));
        let asked = s.ask().unwrap();
        assert_eq!(asked.len(), 200);
        assert_eq!(s.ask(), Err(Error::AskedTwice(200)));
        assert_eq!(
            s.tell(vec![None; 3]),
            Err(Error::WrongCount {
                expected: 200,
                got: 3
            })
        );
        let mut evaluations = s.evaluate(&asked);
        let live = evaluations.iter().position(Option::is_some).unwrap();
        let good = evaluations[live].clone();
        evaluations[live].as_mut().unwrap().sensory.pop();
        assert_eq!(
            s.tell(evaluations.clone()),
            Err(Error::WrongShape {
                index: live,
                expected: 100,
                got: 99
            })
        );
        evaluations[live] = good.clone();
        evaluations[live].as_mut().unwrap().sensory[7] = f64::NAN;
        assert_eq!(
            s.tell(evaluations.clone()),
            Err(Error::NotFinite { index: live })
        );
        evaluations[live] = good.clone();
        evaluations[live].as_mut().unwrap().ground_truth[1] = f64::INFINITY;
        assert_eq!(
            s.tell(evaluations.clone()),
            Err(Error::GroundTruthNotFinite { index: live })
        );
        // A refused tell leaves the batch asked; the right one goes through.
        evaluations[live] = good;
        assert_eq!(s.tell(evaluations), Ok(None));
    }

    #[test]
    fn a_pretraining_dataset_without_a_live_throw_is_refused() {
        let mut config = Config::preset(Preset::Thesis, Variant::Pretrained);
        config.search.pretrain_grid = 3;
        let mut s = Search::new(config.search.clone(), config.task(), pool()).unwrap();
        let asked = s.ask().unwrap();
        assert_eq!(asked.len(), 9);
        assert_eq!(s.tell(vec![None; 9]), Err(Error::EmptyDataset));
        // Told again with its evaluations, it trains and moves on to the population.
        let evaluations = s.evaluate(&asked);
        assert_eq!(s.tell(evaluations), Ok(None));
        assert_eq!(s.take_trainings().len(), 1);
    }

    #[test]
    fn dead_initial_draws_are_replaced_by_the_next_draws() {
        // Everything below a force of 0.3 dies: a fifth of the draws or so.
        let mut config = Config::preset(Preset::Thesis, Variant::Handcoded);
        config.search.initial_population = 50;
        let task = config.task();
        let mut s = Search::new(config.search.clone(), task.clone(), pool()).unwrap();
        let mut all_draws = Vec::new();
        let mut rounds = 0;
        while !s.is_initialised() {
            let asked = s.ask().unwrap();
            let dead = |g: &Vec<f64>| g[1] < 0.3;
            all_draws.extend(asked.iter().cloned());
            let evaluations = asked
                .iter()
                .map(|g| if dead(g) { None } else { task.evaluate(g) })
                .collect();
            s.tell(evaluations).unwrap();
            rounds += 1;
        }
        assert!(rounds > 1);
        // The population is the first 50 live draws, in draw order, and exactly as many
        // were drawn as that takes.
        let live: Vec<&Vec<f64>> = all_draws
            .iter()
            .filter(|g| g[1] >= 0.3 && task.evaluate(g).is_some())
            .collect();
        assert_eq!(live.len(), 50);
        let genes: Vec<&Vec<f64>> = s.archive.members().iter().map(|m| &m.genes).collect();
        assert_eq!(genes, live);
    }
}

#[cfg(test)]
mod thesis_code {
    use super::*;
    use crate::task::ballistic::{Ballistic, DeadThrows};
    use settings::Preset;

    /// `variant` under `preset` on its ballistic task, stepped for `generations`.
    fn run(preset: Preset, generations: u64) -> (Search, Vec<GenerationStats>) {
        let task = Ballistic {
            dead_throws: if preset == Preset::ThesisCode {
                DeadThrows::Kept
            } else {
                DeadThrows::Excluded
            },
            ..Ballistic::thesis()
        };
        let task: Arc<dyn Task> = Arc::new(task);
        let settings = Settings::defaults(preset, Variant::Genotype, None, &task.budget());
        let mut s = Search::new(settings, task, worker_pool(1).unwrap()).unwrap();
        s.initialise();
        let stats = (0..generations).map(|_| s.step().unwrap()).collect();
        (s, stats)
    }

    #[test]
    fn kept_dead_throws_and_the_thesis_wheel_stall_growth_until_a_curiosity_goes_negative() {
        // The thesis code's mechanism (spec section 15): dead offspring are accepted, so no
        // parent is penalised and no curiosity goes negative; the wheel's c + |min c| then
        // weighs every member with c = 0 at 1e-10, and only a few past parents breed.
        let (code, stats) = run(Preset::ThesisCode, 60);
        assert!(stats.iter().all(|s| s.min_curiosity >= 0.0));
        let dead = |m: &&Individual| m.evaluation.sensory.iter().all(|v| *v == 0.0);
        let dead_members = code.archive.members().iter().filter(dead).count();
        assert!(
            dead_members * 10 > code.archive.len(),
            "{dead_members} dead members"
        );
        // Without the dead throws a rejection soon drives a curiosity below 0 and every
        // member breeds: the archive grows faster.
        let (spec, stats) = run(Preset::Thesis, 60);
        assert!(stats.iter().any(|s| s.min_curiosity < 0.0));
        assert!(spec.archive.members().iter().filter(dead).count() == 0);
        assert!(
            (code.archive.len() as f64) < 0.8 * spec.archive.len() as f64,
            "{} vs {}",
            code.archive.len(),
            spec.archive.len()
        );
        // The wheel itself: zero curiosity weighs 1e-10 beside a positive one.
        let w = curiosity::Weights::Thesis.of(&[0.0, 0.0, 2.0]);
        assert_eq!(w, vec![1e-10, 1e-10, 2.0 + 1e-10]);
    }

    #[test]
    fn the_thesis_code_preset_is_thesis_with_the_thesis_codes_switches() {
        let budget = Ballistic::thesis().budget();
        let settings = |p| Settings::defaults(p, Variant::Incremental, None, &budget);
        let (code, mut thesis) = (settings(Preset::ThesisCode), settings(Preset::Thesis));
        assert_eq!(code.curiosity_credit, CuriosityCredit::Slot);
        assert_eq!(code.mutation, mutation::Bounding::ThesisCode);
        thesis.curiosity_credit = CuriosityCredit::Slot;
        thesis.mutation = mutation::Bounding::ThesisCode;
        assert_eq!(code, thesis);
    }
}
