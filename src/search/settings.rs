//! The settings a search reads: everything that determines its results but the task, the
//! budget and the reference distribution. A run's `config.toml` holds them at its top level
//! (the experiment's `Config` flattens them in), so the file's keys are those of earlier
//! versions.

use serde::{Deserialize, Serialize};

use crate::archive::threshold::{Schedule, ThresholdRule};
use crate::archive::{Batch, Rule, RuleParams};
use crate::descriptor::Variant;
use crate::encoder::train::{Procedure, TrainingConfig};
use crate::encoder::{EncoderKind, Shape};
use crate::metrics::quality::MetricSettings;
use crate::search::curiosity::Weights;
use crate::search::mutation::{Bounding, Mutation};
use crate::search::selector::Selector;
use crate::search::Error;
use crate::task::{Budget, FitnessBounds, Task};

/// A named bundle of defaults (spec: `thesis` reproduces the thesis's system, `cully2019`
/// Cully's original ballistic code).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    Thesis,
    #[value(name = "cully2019")]
    #[serde(rename = "cully2019")]
    Cully2019,
    /// `thesis` with the thesis code's own behaviour where the spec corrects it (spec
    /// section 15): dead throws kept, its mutation, its curiosity credit.
    ThesisCode,
    /// The AURORA-CSC paper's maze and hexapod configuration (Grillotti & Cully 2022):
    /// `cully2019` with 2 × batch random genotypes first, mutation p = 0.05 with η = 10,
    /// uniform selection, container-size control every generation with a container rebuild
    /// every 10, its retraining schedule 1, 21, 51, 91, …, a 10-D latent where the encoder
    /// takes one, and (on a task with a fitness) fitness used.
    AuroraCsc,
}

/// The AURORA code's retraining generations up to `last`: 1, then each the one before plus
/// 10·(k + 1) for the k-th (`dimensionality_reduction.hpp:61-69`): 1, 21, 51, 91, 141, ….
pub fn aurora_retraining(last: u64) -> Vec<u64> {
    let mut out = vec![1];
    for k in 1.. {
        let next = out[out.len() - 1] + 10 * (k + 1);
        if next > last {
            break;
        }
        out.push(next);
    }
    out
}

/// Who collects a parent's curiosity credit when its slot changed hands during the
/// generation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum CuriosityCredit {
    /// The parent only, while it is still a member (the spec; the credit is dropped).
    #[default]
    Parent,
    /// Whoever holds the parent's slot now (the thesis code, spec section 14).
    Slot,
}

/// How the whole archive goes back in after a retraining and at a container rebuild
/// (`rebuild_period`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Reinsertion {
    /// After a retraining, every member is re-inserted at the threshold rule's l (spec
    /// section 8); a rebuild re-inserts at 0.9·l and leaves l as it was (earlier versions).
    #[default]
    Plain,
    /// Both are the AURORA code's container update (`dimensionality_reduction.hpp`,
    /// `update_container`, which follows every training there): every member is
    /// re-inserted at 0.9·l and l is restored. For a learned descriptor under the `csc` rule,
    /// l first takes one size-control step from the archive's size (after generation 1,
    /// as the original steps l only from its generation 2); the AURORA code's hand-coded
    /// container update steps nothing, its step reading the emptied container. A
    /// generation that updates the container does so before the generation's own
    /// size-control step, as the original's modifier runs before it steps l for the
    /// offspring.
    ContainerUpdate,
}

/// The order in which the whole archive goes back in (after a retraining and at a
/// rebuild). Under the `cully2019` rule the first of two members too close together is the
/// one kept, so the order decides which survive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ReinsertionOrder {
    /// The archive's own order, in which a member that replaces another takes the evicted
    /// member's slot (earlier versions; every preset).
    #[default]
    Slot,
    /// Birth order (by `id`), oldest first: the order the AURORA code's learned containers
    /// keep (`general_sort_based_storage.hpp`, where a replacement removes the evicted
    /// member and appends the newcomer), so a member that has just won a replacement goes
    /// back last, not in an old member's place. (Its hand-coded container keeps a kd-tree
    /// and re-inserts in spatial order, which neither order is.)
    Birth,
}

/// How the initial population enters the archive (spec section 7).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Initialisation {
    /// Taken as drawn, without the novelty test (the thesis).
    AsIs,
    /// Inserted through the archive rule, batch after batch (sferes2).
    ArchiveRule,
}

/// How the novelty threshold l starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum InitialThreshold {
    /// The `threshold` setting, until the threshold rule first moves it (the presets, whose
    /// 0.01 fits their tasks' descriptors).
    #[default]
    Fixed,
    /// The volume-adaptive rule (spec section 8a) on the initial population's descriptors,
    /// as soon as they are final (after the initial training, for `incremental`): a
    /// threshold that fits the descriptors' scale, whatever the task and the latent size.
    Vat,
}

/// The generations the presets' retraining schedules were made for (spec section 7).
pub const SCHEDULE_GENERATIONS: u64 = 5000;

/// A retraining schedule made for [`SCHEDULE_GENERATIONS`] scaled to `generations`: each
/// generation g becomes round(g·generations/5000); those below 1, at or past the last
/// generation, or equal to the one before are dropped. The thesis's 50, 150, 350, …
/// (intervals doubling, dense early) becomes 1, 3, 7, 15, 31, 63 for 100 generations.
pub fn scaled_schedule(schedule: &[u64], generations: u64) -> Vec<u64> {
    let mut out: Vec<u64> = Vec::new();
    for &g in schedule {
        let scaled = (g as f64 * generations as f64 / SCHEDULE_GENERATIONS as f64).round() as u64;
        if scaled >= 1 && scaled < generations && out.last().is_none_or(|&p| p < scaled) {
            out.push(scaled);
        }
    }
    out
}

/// Everything a [`super::Search`] reads. Field docs give units and meaning; the presets
/// (`experiment::config`) give the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// How behaviour descriptors are obtained (spec section 3).
    pub variant: Variant,
    /// Seed of the search's random number generator.
    pub seed: u64,
    /// Offspring drawn per generation ("QD iterations").
    pub offspring: usize,
    /// Live individuals per initial batch.
    pub initial_population: usize,
    /// Number of initial batches.
    pub initial_batches: usize,
    pub initialisation: Initialisation,
    /// Archive insertion rule (spec section 4).
    pub rule: Rule,
    /// What the offspring of one generation are compared against.
    pub batch: Batch,
    /// ε of the replacement tests.
    pub epsilon: f64,
    /// k nearest neighbours that define novelty in the `cully2019` rule.
    pub novelty_neighbours: usize,
    /// Novelty threshold l: fixed value, or the starting value of an adaptive rule.
    pub threshold: f64,
    /// Whether l starts at `threshold` or from the initial population's descriptors
    /// (absent in earlier files: `threshold`).
    #[serde(default)]
    pub initial_threshold: InitialThreshold,
    pub threshold_rule: ThresholdRule,
    /// K of the volume-adaptive threshold maxdist/√K.
    pub vat_k: f64,
    /// α of container-size control.
    pub csc_alpha: f64,
    /// Generations between container-size control steps.
    pub csc_period: u64,
    /// Target archive size of container-size control.
    pub csc_target: usize,
    /// Generations between container rebuilds (0: never; absent in earlier files: never):
    /// every member is taken out and re-inserted, one after another, at 0.9·l, and l is
    /// restored (the AURORA code's `T_UPDATE`, which lets container-size control shrink
    /// the archive, not only slow its growth). A generation that retrained re-inserts
    /// anyway ([`Reinsertion`]) and does not rebuild again.
    #[serde(default)]
    pub rebuild_period: u64,
    /// How the archive is re-inserted after a retraining and at a rebuild (absent in
    /// earlier files: `plain`).
    #[serde(default)]
    pub reinsertion: Reinsertion,
    /// The order of those re-insertions (absent in earlier files: `slot`).
    #[serde(default)]
    pub reinsertion_order: ReinsertionOrder,
    /// Curiosity wheel weights (spec section 5).
    pub curiosity: Weights,
    /// Mutation bounding (spec section 6).
    pub mutation: Bounding,
    /// Distribution index η_m of polynomial mutation.
    pub mutation_eta: f64,
    /// Probability that each gene mutates.
    pub mutation_rate: f64,
    /// Drop children identical to their parent before evaluation (the thesis).
    pub discard_clones: bool,
    /// Who collects a replaced parent's curiosity credit (absent in earlier files: the
    /// parent).
    #[serde(default)]
    pub curiosity_credit: CuriosityCredit,
    /// How parents are drawn (spec sections 5 and 16; absent in earlier files: the
    /// curiosity wheel).
    #[serde(default)]
    pub selector: Selector,
    /// Whether the archive's rules read the task's fitness (spec section 16; absent in
    /// earlier files: no). The fitness is recorded either way.
    #[serde(default)]
    pub use_fitness: bool,
    /// The encoder of a learned variant (absent for the others).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder: Option<EncoderKind>,
    /// `incremental`: train the encoder on the initial population before generation 0
    /// (the thesis; Cully's code starts with the untrained encoder).
    pub train_initial: bool,
    /// `incremental`: generations after which the encoder is retrained and the archive
    /// re-inserted (spec section 7).
    pub retrain_after: Vec<u64>,
    /// `pretrained`: size of its training set's genotype design, in the task's measure
    /// ([`crate::task::Task::design`]: grid points per gene for the ballistic task, uniform
    /// random genotypes for air-hockey, whose 8 genes allow no grid).
    pub pretrain_grid: usize,
    /// The encoder's sizes that are options.
    #[serde(default)]
    pub network: Shape,
    /// How the encoder is trained (spec section 9).
    pub training: TrainingConfig,
    /// The grid of the quality-diversity metrics (absent in earlier files: 30 × 30).
    #[serde(default)]
    pub metrics: MetricSettings,
}

impl Settings {
    /// The defaults of `preset` for `variant` with `encoder` (a learned variant needs one)
    /// on a task of `budget` (its offspring per generation and pretraining design).
    pub fn defaults(
        preset: Preset,
        variant: Variant,
        encoder: Option<EncoderKind>,
        budget: &Budget,
    ) -> Self {
        let thesis = !matches!(preset, Preset::Cully2019 | Preset::AuroraCsc);
        let paper = preset == Preset::AuroraCsc;
        let code = preset == Preset::ThesisCode;
        let encoder = encoder.filter(|_| variant.is_learned());
        let mut training = TrainingConfig::preset(match preset {
            Preset::Thesis | Preset::ThesisCode => Procedure::Thesis,
            Preset::Cully2019 => Procedure::Cully2019,
            Preset::AuroraCsc => Procedure::AuroraCsc,
        });
        if let Some(kind) = encoder {
            training.epochs = kind.default_epochs();
            training.batch_size = kind.default_batch_size();
        }
        if paper {
            // The AURORA code's PyTorch training: 100 steps of Adam at PyTorch's 10⁻³.
            training.epochs = 100;
            training.learning_rate = 1e-3;
        }
        Self {
            variant,
            seed: 1,
            offspring: budget.offspring,
            initial_population: if paper { budget.offspring } else { 200 },
            initial_batches: if thesis { 1 } else { 2 },
            initialisation: if thesis {
                Initialisation::AsIs
            } else {
                Initialisation::ArchiveRule
            },
            rule: if thesis {
                Rule::Thesis
            } else {
                Rule::Cully2019
            },
            batch: if thesis {
                Batch::Snapshot
            } else {
                Batch::Sequential
            },
            epsilon: 0.1,
            novelty_neighbours: 15,
            threshold: 0.01,
            initial_threshold: InitialThreshold::Fixed,
            threshold_rule: match variant {
                _ if paper => ThresholdRule::Csc,
                Variant::Handcoded => ThresholdRule::Fixed,
                Variant::Genotype | Variant::Incremental | Variant::Pretrained => {
                    ThresholdRule::Vat
                }
            },
            vat_k: 60000.0,
            csc_alpha: 5e-6,
            csc_period: if paper { 1 } else { 10 },
            csc_target: 10000,
            rebuild_period: if paper { 10 } else { 0 },
            reinsertion: if paper {
                Reinsertion::ContainerUpdate
            } else {
                Reinsertion::Plain
            },
            reinsertion_order: ReinsertionOrder::Slot,
            curiosity: if thesis {
                Weights::Thesis
            } else {
                Weights::Cully2019
            },
            mutation: match preset {
                Preset::Thesis => Bounding::Bounded,
                Preset::Cully2019 | Preset::AuroraCsc => Bounding::Clip,
                Preset::ThesisCode => Bounding::ThesisCode,
            },
            mutation_eta: 10.0,
            mutation_rate: if paper { 0.05 } else { 0.1 },
            discard_clones: thesis,
            curiosity_credit: if code {
                CuriosityCredit::Slot
            } else {
                CuriosityCredit::Parent
            },
            selector: if paper {
                Selector::Uniform
            } else {
                Selector::Curiosity
            },
            use_fitness: false,
            encoder,
            train_initial: thesis,
            retrain_after: if paper {
                aurora_retraining(budget.generations)
            } else if thesis {
                vec![50, 150, 350, 750, 1550, 3150]
            } else {
                vec![1, 51, 151, 351, 751, 1551, 3151]
            },
            pretrain_grid: budget.pretrain_design,
            network: Shape {
                latent: match encoder {
                    Some(EncoderKind::Mlp | EncoderKind::Seq2seq | EncoderKind::Cnn) if paper => 10,
                    _ => Shape::default().latent,
                },
                ..Shape::for_encoder(encoder)
            },
            training,
            metrics: if paper {
                MetricSettings { grid: 40 }
            } else {
                MetricSettings::default()
            },
        }
    }

    /// The defaults of `preset` for a task of the caller's own, run for `generations`: the
    /// preset's ([`Settings::defaults`] with the task's budget) but where the presets are
    /// tuned to the thesis's ballistic task: l starts from the data
    /// ([`InitialThreshold::Vat`]), since a caller's descriptors have their own scale, and
    /// retraining follows the preset's schedule [scaled](scaled_schedule) to
    /// `generations`.
    pub fn for_task(
        preset: Preset,
        variant: Variant,
        encoder: Option<EncoderKind>,
        task: &dyn Task,
        generations: u64,
    ) -> Self {
        let mut settings = Self::defaults(preset, variant, encoder, &task.budget());
        settings.initial_threshold = InitialThreshold::Vat;
        settings.retrain_after = scaled_schedule(&settings.retrain_after, generations);
        settings
    }

    /// Refuses settings that `task` cannot serve: fitness used where the task has none, a
    /// surprise selector without an encoder, a metrics grid out of range.
    pub fn check(&self, task: &dyn Task) -> Result<(), Error> {
        if let Some(b) = task.fitness_bounds() {
            FitnessBounds::new(b.min, b.max).map_err(Error::Settings)?;
        }
        if self.use_fitness && task.fitness_bounds().is_none() {
            return Err(Error::Settings(
                "use_fitness needs a task with a fitness (air-hockey, or a task that declares fitness bounds); this one has none".into(),
            ));
        }
        if let Some(kind) = self.encoder.filter(|_| self.variant.is_learned()) {
            Shape::fits(kind, task.sensory_shape()).map_err(Error::Encoder)?;
        }
        if self.selector.needs_encoder() && !self.variant.is_learned() {
            return Err(Error::Settings(format!(
                "selector `{}` reads the encoder's reconstruction errors, so it needs a learned variant (incremental or pretrained)",
                crate::files::enum_name(&self.selector)
            )));
        }
        self.metrics.validate().map_err(Error::Settings)
    }

    pub fn rule_params(&self) -> RuleParams {
        RuleParams {
            rule: self.rule,
            epsilon: self.epsilon,
            novelty_neighbours: self.novelty_neighbours,
            use_fitness: self.use_fitness,
        }
    }

    pub fn mutation(&self) -> Mutation {
        Mutation {
            eta: self.mutation_eta,
            rate: self.mutation_rate,
            bounding: self.mutation,
        }
    }

    /// When and how l changes.
    pub fn threshold_schedule(&self) -> Schedule {
        Schedule {
            rule: self.threshold_rule,
            vat_k: self.vat_k,
            csc_alpha: self.csc_alpha,
            csc_period: self.csc_period,
            csc_target: self.csc_target,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_scale_to_the_budget() {
        let thesis = [50, 150, 350, 750, 1550, 3150];
        assert_eq!(scaled_schedule(&thesis, 5000), thesis);
        assert_eq!(scaled_schedule(&thesis, 100), [1, 3, 7, 15, 31, 63]);
        // 0.15 and 0.45 round to 0, 1.05 to 1, 2.25 to 2, 4.65 to 5, 9.45 to 9.
        assert_eq!(scaled_schedule(&thesis, 15), [1, 2, 5, 9]);
        // cully2019's 1, 51, 151, …: 0.01 and 0.51 → 0 and 1, then 2 (1.51), 4, 8, 16, 32.
        let cully = [1, 51, 151, 351, 751, 1551, 3151];
        assert_eq!(scaled_schedule(&cully, 50), [1, 2, 4, 8, 16, 32]);
        // Nothing falls at or past the last generation.
        assert_eq!(scaled_schedule(&thesis, 2), [1]);
        assert!(scaled_schedule(&thesis, 1).is_empty());
    }
}
