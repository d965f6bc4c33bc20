//! The search itself: curiosity selection, mutation, and the generation loop that composes
//! them with a task, a describer and an archive (spec section 7).

pub mod curiosity;
pub mod mutation;

use std::borrow::Cow;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::archive::threshold::{container_size_control, volume_adaptive, ThresholdRule};
use crate::archive::{Archive, Batch, Individual, Outcome};
use crate::descriptor::{describer, Describer, Variant};
use crate::encoder::model::Model;
use crate::encoder::train::{train, TrainingReport};
use crate::encoder::Network;
use crate::experiment::config::{Config, Initialisation};
use crate::metrics::{Coverage, GroundTruthHistogram};
use crate::task::Task;
use curiosity::{Wheel, PENALTY, REWARD};

/// What one generation did.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationStats {
    pub generation: u64,
    pub size: usize,
    pub threshold: f64,
    pub coverage: Coverage,
    pub offspring_evaluated: usize,
    pub added: usize,
    pub replaced: usize,
    /// Rejected by the archive rule, plus dead throws.
    pub rejected: usize,
    /// Mean reconstruction RMSE of the generation's live offspring (learned variants).
    pub rmse: Option<f64>,
    /// Members dropped by the re-insertion after a retraining in this generation.
    pub dropped: Option<usize>,
}

/// Trajectories a thread encodes together.
const DESCRIBE_CHUNK: usize = 25;

/// A training of the encoder, for the run directory to record.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingEvent {
    /// The generation it followed (0 also for the trainings before the first generation).
    pub generation: u64,
    pub report: TrainingReport,
    /// Members dropped by the re-insertion that followed (none before generation 0).
    pub dropped: Option<usize>,
    /// The model as it stands after the training.
    pub model: Model,
}

/// A running search: the state of one run between generations.
pub struct Search<'a> {
    config: &'a Config,
    task: &'a dyn Task,
    /// The fixed describer, or `None` for a learned variant (which describes with `model`).
    describer: Option<Box<dyn Describer + 'a>>,
    model: Option<Model>,
    /// The network of `model`, built once for the run: for `lstm-thesis-code` it keeps the
    /// frozen front end and its prefix cache alive from one generation (and training) to
    /// the next.
    network: Option<Box<dyn Network>>,
    /// Trainings not yet handed to the run directory.
    trainings: Vec<TrainingEvent>,
    pool: &'a rayon::ThreadPool,
    reference: &'a GroundTruthHistogram,
    pub archive: Archive,
    /// Ground-truth histogram of the archive, kept in step with it.
    histogram: GroundTruthHistogram,
    rng: ChaCha8Rng,
    next_id: u64,
    /// The next generation to run.
    pub generation: u64,
}

/// Everything a search needs to continue exactly where it stopped; the rest of [`Search`]
/// is rebuilt from the configuration (the neighbour index and the histogram from the
/// members, with results that do not depend on how they were built).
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

impl<'a> Search<'a> {
    /// Draws the initial population and sets the threshold (spec section 7).
    pub fn new(
        config: &'a Config,
        pool: &'a rayon::ThreadPool,
        reference: &'a GroundTruthHistogram,
    ) -> Self {
        let mut search = Self::empty(config, pool, reference);
        search.initialise();
        search
    }

    /// A search continuing from a saved state.
    pub fn restore(
        config: &'a Config,
        pool: &'a rayon::ThreadPool,
        reference: &'a GroundTruthHistogram,
        state: SearchState<'_>,
    ) -> Self {
        let mut search = Self::empty(config, pool, reference);
        search.generation = state.generation;
        search.next_id = state.next_id;
        search.rng = state.rng;
        search.archive.threshold = state.threshold;
        search.model = state.model.map(Cow::into_owned);
        search.network = search.model.as_ref().map(Model::network);
        for member in state.members.into_owned() {
            search.archive.push_unchecked(member);
        }
        search.histogram = GroundTruthHistogram::from_points(
            search
                .archive
                .members()
                .iter()
                .map(|m| &m.evaluation.ground_truth),
        );
        search
    }

    /// The state to save, borrowing the archive.
    pub fn state(&self) -> SearchState<'_> {
        SearchState {
            generation: self.generation,
            next_id: self.next_id,
            rng: self.rng.clone(),
            threshold: self.archive.threshold,
            members: Cow::Borrowed(self.archive.members()),
            model: self.model.as_ref().map(Cow::Borrowed),
        }
    }

    /// Trainings since the last call, oldest first.
    pub fn take_trainings(&mut self) -> Vec<TrainingEvent> {
        std::mem::take(&mut self.trainings)
    }

    /// The encoder of a learned variant.
    pub fn model(&self) -> Option<&Model> {
        self.model.as_ref()
    }

    fn empty(
        config: &'a Config,
        pool: &'a rayon::ThreadPool,
        reference: &'a GroundTruthHistogram,
    ) -> Self {
        let task = config.task();
        let describer = describer(config.variant, task);
        let dimension = describer
            .as_ref()
            .map_or(config.network.latent, |d| d.dimension());
        let archive = Archive::new(dimension, config.rule_params(), config.threshold);
        Self {
            config,
            task,
            describer,
            model: None,
            network: None,
            trainings: Vec::new(),
            pool,
            reference,
            archive,
            histogram: GroundTruthHistogram::default(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            next_id: 0,
            generation: 0,
        }
    }

    fn initialise(&mut self) {
        let config = self.config;
        if config.variant == Variant::Pretrained {
            self.pretrain();
        }
        let mut batches: Vec<Vec<Individual>> = (0..config.initial_batches)
            .map(|_| {
                (0..config.initial_population)
                    .map(|_| self.random_live_individual())
                    .collect()
            })
            .collect();
        if config.variant == Variant::Incremental {
            let data: Vec<&[f64]> = batches
                .iter()
                .flatten()
                .map(|i| i.evaluation.sensory.as_slice())
                .collect();
            let mut model = self.initial_model(&data);
            let report = config.train_initial.then(|| {
                let rng = &mut self.rng;
                self.pool
                    .install(|| train(&mut model, &data, &config.training, true, rng))
            });
            self.model = Some(model);
            if let Some(report) = report {
                self.record_training(report, None);
            }
        }
        for batch in &mut batches {
            self.describe(batch);
        }
        // The incremental variant keeps l = `threshold` until its first retraining.
        if config.threshold_rule == ThresholdRule::Vat && config.variant != Variant::Incremental {
            // Set once from the initial population; with `archive-rule` initialisation, from
            // all drawn candidates, since the rule needs l before they can enter.
            let descriptors: Vec<&[f64]> = batches
                .iter()
                .flatten()
                .map(|i| i.descriptor.as_slice())
                .collect();
            self.archive.threshold = volume_adaptive(&descriptors, config.vat_k);
        }
        for batch in batches {
            match config.initialisation {
                Initialisation::AsIs => batch
                    .into_iter()
                    .for_each(|i| self.archive.push_unchecked(i)),
                Initialisation::ArchiveRule => {
                    self.archive.insert_batch(batch, Batch::Sequential);
                }
            }
        }
        self.rebuild_histogram();
    }

    fn rebuild_histogram(&mut self) {
        self.histogram = GroundTruthHistogram::from_points(
            self.archive
                .members()
                .iter()
                .map(|m| &m.evaluation.ground_truth),
        );
    }

    /// `pretrained`: trains a fresh encoder for E epochs on the live throws of a uniform
    /// genotype grid, without validation (spec section 9).
    fn pretrain(&mut self) {
        let grid = self
            .task
            .design(self.config.pretrain_grid, self.config.seed);
        let task = self.task;
        let evaluations: Vec<_> = self
            .pool
            .install(|| grid.par_iter().filter_map(|g| task.evaluate(g)).collect());
        let data: Vec<&[f64]> = evaluations.iter().map(|e| e.sensory.as_slice()).collect();
        let mut model = self.initial_model(&data);
        let (training, rng) = (&self.config.training, &mut self.rng);
        let report = self
            .pool
            .install(|| train(&mut model, &data, training, false, rng));
        self.model = Some(model);
        self.record_training(report, None);
    }

    /// A freshly initialised encoder with its scaler fitted on `data`; builds the run's
    /// network for it.
    fn initial_model(&mut self, data: &[&[f64]]) -> Model {
        let kind = self
            .config
            .encoder
            .expect("a learned variant has an encoder");
        let layout = self.task.sensory_layout();
        let shape = &self.config.network;
        let (model, network) =
            Model::initial_with_network(kind, shape, layout, &mut self.rng, data.iter().copied());
        self.network = Some(network);
        model
    }

    /// Queues a training (just finished, its model in place) for the run directory.
    fn record_training(&mut self, report: TrainingReport, dropped: Option<usize>) {
        self.trainings.push(TrainingEvent {
            generation: self.generation,
            report,
            dropped,
            model: self.model.clone().expect("a learned variant has its model"),
        });
    }

    /// Fills the descriptors of `batch`; for a learned variant also returns the batch's mean
    /// reconstruction RMSE. Encoding runs in parallel (each sample on its own, so the result
    /// does not depend on the thread count).
    fn describe(&self, batch: &mut [Individual]) -> Option<f64> {
        match (&self.describer, &self.model) {
            (Some(d), _) => {
                d.describe(batch);
                None
            }
            (None, Some(model)) => {
                let network = self
                    .network
                    .as_deref()
                    .expect("a learned variant has its network with its model");
                // Fixed chunks (a network may batch within one); each encoding depends only
                // on its own trajectory, so neither the chunks nor the threads change it.
                let encodings: Vec<_> = self.pool.install(|| {
                    batch
                        .par_chunks(DESCRIBE_CHUNK)
                        .flat_map_iter(|chunk| {
                            let (p, s) = (&model.parameters, &model.scaler);
                            let t: Vec<&[f64]> = chunk
                                .iter()
                                .map(|i| i.evaluation.sensory.as_slice())
                                .collect();
                            Model::encode_with(network, p, s, &t)
                        })
                        .collect()
                });
                for (ind, e) in batch.iter_mut().zip(encodings.iter()) {
                    ind.descriptor = e.latent.clone();
                }
                (!encodings.is_empty())
                    .then(|| encodings.iter().map(|e| e.rmse).sum::<f64>() / encodings.len() as f64)
            }
            (None, None) => unreachable!("a learned variant has its model before describing"),
        }
    }

    /// Retrains the encoder on the archive, re-encodes every member, resets l by VAT and
    /// re-inserts the members one by one (spec section 8). Returns the members dropped.
    fn retrain(&mut self) -> usize {
        let config = self.config;
        let mut model = self.model.take().expect("incremental variant has a model");
        let data: Vec<&[f64]> = self
            .archive
            .members()
            .iter()
            .map(|m| m.evaluation.sensory.as_slice())
            .collect();
        let rng = &mut self.rng;
        let report = self
            .pool
            .install(|| train(&mut model, &data, &config.training, true, rng));
        let abandoned = report.abandoned.is_some();
        self.model = Some(model);
        let before = self.archive.len();
        if !abandoned {
            let mut members = self.archive.take_members();
            self.describe(&mut members);
            if config.threshold_rule == ThresholdRule::Vat {
                let descriptors: Vec<&[f64]> =
                    members.iter().map(|m| m.descriptor.as_slice()).collect();
                self.archive.threshold = volume_adaptive(&descriptors, config.vat_k);
            }
            self.archive.insert_batch(members, Batch::Sequential);
            self.rebuild_histogram();
        }
        let dropped = before - self.archive.len();
        self.record_training(report, Some(dropped));
        dropped
    }

    /// Uniform random genes until the task says the controller is alive.
    fn random_live_individual(&mut self) -> Individual {
        let (lo, hi) = self.task.gene_bounds();
        loop {
            let genes: Vec<f64> = (0..self.task.genotype_len())
                .map(|_| self.rng.random_range(lo..=hi))
                .collect();
            if let Some(evaluation) = self.task.evaluate(&genes) {
                return self.newborn(genes, evaluation);
            }
        }
    }

    fn newborn(&mut self, genes: Vec<f64>, evaluation: crate::task::Evaluation) -> Individual {
        self.next_id += 1;
        Individual {
            id: self.next_id - 1,
            genes,
            evaluation,
            descriptor: Vec::new(),
            curiosity: 0.0,
        }
    }

    /// The archive's metrics against the reference.
    pub fn coverage(&self) -> Coverage {
        self.histogram.compare(self.reference)
    }

    /// One generation: select → mutate → evaluate → describe → insert → update curiosity.
    pub fn step(&mut self) -> GenerationStats {
        let config = self.config;
        let curiosity: Vec<f64> = self.archive.members().iter().map(|m| m.curiosity).collect();
        let wheel = Wheel::new(&curiosity, config.curiosity);
        let mutation = config.mutation();
        let bounds = self.task.gene_bounds();
        let mut children = Vec::with_capacity(config.offspring);
        for _ in 0..config.offspring {
            let parent_slot = wheel.spin(&mut self.rng);
            let parent = &self.archive.members()[parent_slot];
            let (genes, mutated) = mutation.mutate(&parent.genes, bounds, &mut self.rng);
            if mutated || !config.discard_clones {
                children.push(Child {
                    parent_slot,
                    parent_id: parent.id,
                    genes,
                });
            }
        }

        let task = self.task;
        let evaluations: Vec<_> = self.pool.install(|| {
            children
                .par_iter()
                .map(|c| task.evaluate(&c.genes))
                .collect()
        });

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
        let rmse = self.describe(&mut live);
        let grounds: Vec<[f64; 2]> = live.iter().map(|i| i.evaluation.ground_truth).collect();
        let outcomes = self.archive.insert_batch(live, config.batch);

        let (mut added, mut replaced) = (0, 0);
        for ((outcome, ground), (slot, id)) in outcomes.iter().zip(&grounds).zip(live_parents) {
            match outcome {
                Outcome::Added => added += 1,
                Outcome::Replaced(evicted) => {
                    replaced += 1;
                    self.histogram.remove(&evicted.evaluation.ground_truth);
                }
                Outcome::Rejected => {}
            }
            if outcome.accepted() {
                self.histogram.add(ground);
            }
            credits.push((slot, id, if outcome.accepted() { REWARD } else { PENALTY }));
        }
        // A parent replaced earlier in this generation no longer collects.
        for (slot, id, credit) in credits {
            let member = self.archive.member_mut(slot);
            if member.id == id {
                member.curiosity += credit;
            }
        }

        if config.threshold_rule == ThresholdRule::Csc
            && (self.generation + 1).is_multiple_of(config.csc_period)
        {
            self.archive.threshold = container_size_control(
                self.archive.threshold,
                self.archive.len(),
                config.csc_alpha,
                config.csc_target,
            );
        }

        let dropped = (config.variant == Variant::Incremental
            && config.retrain_after.binary_search(&self.generation).is_ok())
        .then(|| self.retrain());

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
        };
        self.generation += 1;
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::descriptor::Variant;
    use crate::experiment::config::Preset;
    use crate::metrics::reference;

    fn pool() -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
    }

    #[test]
    fn generation_counts_add_up_and_dead_throws_stay_out() {
        for preset in [Preset::Thesis, Preset::Cully2019] {
            let config = Config::preset(preset, Variant::Handcoded);
            let refpoints = reference::build(config.task(), &ReferenceSpec::small());
            let reference = GroundTruthHistogram::from_points(&refpoints);
            let pool = pool();
            let mut search = Search::new(&config, &pool, &reference);
            if preset == Preset::Thesis {
                assert_eq!(search.archive.len(), 200);
            }
            for g in 0..30 {
                let before = search.archive.len();
                let s = search.step();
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
            assert_eq!(search.histogram, fresh);
        }
    }

    use crate::metrics::reference::ReferenceSpec;
    impl ReferenceSpec {
        fn small() -> Self {
            ReferenceSpec {
                grid: 50,
                threshold: 0.01,
                seed: 0,
                epsilon: 0.1,
            }
        }
    }

    #[test]
    fn a_restored_search_continues_identically() {
        let config = Config::preset(Preset::Cully2019, Variant::Genotype);
        let reference = GroundTruthHistogram::default();
        let pool = pool();
        let mut a = Search::new(&config, &pool, &reference);
        for _ in 0..5 {
            a.step();
        }
        let saved = postcard::to_allocvec(&a.state()).unwrap();
        let state: SearchState = postcard::from_bytes(&saved).unwrap();
        let mut b = Search::restore(&config, &pool, &reference, state);
        for _ in 0..10 {
            assert_eq!(a.step(), b.step());
        }
        assert_eq!(a.archive.members(), b.archive.members());
        assert_eq!(a.histogram, b.histogram);
    }

    #[test]
    fn genotype_threshold_is_set_by_vat_from_the_initial_population() {
        let config = Config::preset(Preset::Thesis, Variant::Genotype);
        let reference = GroundTruthHistogram::default();
        let pool = pool();
        let search = Search::new(&config, &pool, &reference);
        let descriptors: Vec<&[f64]> = search
            .archive
            .members()
            .iter()
            .map(|m| m.descriptor.as_slice())
            .collect();
        assert_eq!(descriptors[0], search.archive.members()[0].genes.as_slice());
        let expect = volume_adaptive(&descriptors, 60000.0);
        assert_eq!(search.archive.threshold, expect);
        // 200 live points of the unit square span most of its diagonal.
        assert!(expect > 1.0 / 60000f64.sqrt() && expect < 2f64.sqrt() / 60000f64.sqrt());
    }
}
