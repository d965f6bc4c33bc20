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
use crate::descriptor::{describer, Describer};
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
}

/// A running search: the state of one run between generations.
pub struct Search<'a> {
    config: &'a Config,
    task: &'a dyn Task,
    describer: Box<dyn Describer + 'a>,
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
        }
    }

    fn empty(
        config: &'a Config,
        pool: &'a rayon::ThreadPool,
        reference: &'a GroundTruthHistogram,
    ) -> Self {
        let task = config.task();
        let describer = describer(config.variant, task);
        let archive = Archive::new(
            describer.dimension(),
            config.rule_params(),
            config.threshold,
        );
        Self {
            config,
            task,
            describer,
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
        let batches: Vec<Vec<Individual>> = (0..self.config.initial_batches)
            .map(|_| {
                let mut batch: Vec<Individual> = (0..self.config.initial_population)
                    .map(|_| self.random_live_individual())
                    .collect();
                self.describer.describe(&mut batch);
                batch
            })
            .collect();
        if self.config.threshold_rule == ThresholdRule::Vat {
            // Set once from the initial population; with `archive-rule` initialisation, from
            // all drawn candidates, since the rule needs l before they can enter.
            let descriptors: Vec<&[f64]> = batches
                .iter()
                .flatten()
                .map(|i| i.descriptor.as_slice())
                .collect();
            self.archive.threshold = volume_adaptive(&descriptors, self.config.vat_k);
        }
        for batch in batches {
            match self.config.initialisation {
                Initialisation::AsIs => batch
                    .into_iter()
                    .for_each(|i| self.archive.push_unchecked(i)),
                Initialisation::ArchiveRule => {
                    self.archive.insert_batch(batch, Batch::Sequential);
                }
            }
        }
        self.histogram = GroundTruthHistogram::from_points(
            self.archive
                .members()
                .iter()
                .map(|m| &m.evaluation.ground_truth),
        );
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
        self.describer.describe(&mut live);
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

        let stats = GenerationStats {
            generation: self.generation,
            size: self.archive.len(),
            threshold: self.archive.threshold,
            coverage: self.coverage(),
            offspring_evaluated,
            added,
            replaced,
            rejected: offspring_evaluated - added - replaced,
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
