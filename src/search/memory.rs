//! What a search holds in memory at once, estimated from its settings and its task before
//! anything is drawn, so that sizes that cannot fit are refused in one line rather than
//! aborting the process when the allocation fails. [`super::Search::new`] checks it, so the
//! CLI, the library and the Python package refuse the same sizes; the runner adds its
//! reference design ([`check`] with an extra part).
//!
//! Sizes are counted in `u128`, so no product of user-set sizes can overflow on the way.

use super::Settings;
use crate::descriptor::Variant;
use crate::encoder::EncoderKind;
use crate::task::Task;

/// Bytes of bookkeeping per individual besides its values (the headers of its vectors and
/// its id, curiosity and slot).
const PER_INDIVIDUAL: u128 = 160;
/// Copies of the encoder's parameters a training holds at once: the parameters, their
/// gradients, Adagrad's accumulators and the model kept for the caller.
const PARAMETER_COPIES: u128 = 4;
/// The limit where the machine's memory cannot be read (not Linux): 1 TiB.
const UNKNOWN_MEMORY: u128 = 1 << 40;

/// One allocation whose size a setting sets.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Part {
    /// The setting to lower.
    pub key: &'static str,
    /// What is held, for the message ("90000 genotypes with their evaluations, …").
    pub what: String,
    pub bytes: u128,
}

/// Bytes of one genotype with its evaluation and descriptor.
pub fn per_genotype(settings: &Settings, task: &dyn Task) -> u128 {
    let shape = task.sensory_shape();
    let values = task.genotype_len() as u128
        + shape.steps as u128 * shape.channels as u128
        + settings.network.latent.max(2) as u128;
    8 * values + PER_INDIVIDUAL
}

/// `count` genotypes with their evaluations, set by `key`.
pub fn genotypes(key: &'static str, count: u128, settings: &Settings, task: &dyn Task) -> Part {
    let each = per_genotype(settings, task);
    Part {
        key,
        what: format!("{count} genotypes with their evaluations, {each} bytes each"),
        bytes: count * each,
    }
}

/// The allocations a search of `settings` on `task` makes at once before its archive grows:
/// a generation's offspring (each child and its evaluated individual), the initial
/// population, the `pretrained` encoder's dataset, and the encoder's parameters.
pub fn parts(settings: &Settings, task: &dyn Task) -> Vec<Part> {
    let s = settings;
    let pretrain = if s.variant == Variant::Pretrained {
        task.design_len(s.pretrain_grid) as u128
    } else {
        0
    };
    let mut parts = vec![
        genotypes("offspring", 2 * s.offspring as u128, s, task),
        genotypes(
            "initial_population",
            s.initial_population as u128 * s.initial_batches as u128,
            s,
            task,
        ),
        genotypes("pretrain_grid", pretrain, s, task),
    ];
    parts.extend(network(s, task));
    parts
}

/// The encoder's parameters (learned variants with a valid shape).
fn network(settings: &Settings, task: &dyn Task) -> Option<Part> {
    let kind = settings.encoder.filter(|_| settings.variant.is_learned())?;
    settings.network.validate(kind).ok()?;
    let sensory = task.sensory_shape();
    // A larger trajectory is refused by the genotypes' part already; below this bound (and
    // the shape's own, `MAX_UNITS`) no parameter count overflows.
    let values = sensory.steps as u128 * sensory.channels as u128;
    if values == 0 || values > u32::MAX as u128 {
        return None;
    }
    // `lstm-thesis-code` trains the section-9 network; its frozen front end is bounded by
    // its own validation (and building it here would draw its weights).
    let trained = match kind {
        EncoderKind::LstmThesisCode => EncoderKind::Ae,
        other => other,
    };
    let count = settings
        .network
        .build(trained, 0, sensory)
        .parameter_count() as u128;
    let key = if kind.trains_recurrent() {
        "network.hidden"
    } else {
        "network.latent"
    };
    Some(Part {
        key,
        what: format!("the encoder's {count} parameters"),
        bytes: PARAMETER_COPIES * 8 * count,
    })
}

/// This machine's memory in bytes (Linux's `MemTotal`), when it can be read.
fn total_memory() -> Option<u128> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses the largest of `parts` if it exceeds this machine's memory, naming the setting to
/// lower and the estimate.
pub fn check(parts: impl IntoIterator<Item = Part>) -> Result<(), String> {
    let Some(largest) = parts.into_iter().max_by_key(|p| p.bytes) else {
        return Ok(());
    };
    let total = total_memory().unwrap_or(UNKNOWN_MEMORY);
    if largest.bytes <= total {
        return Ok(());
    }
    let gib = |b: u128| b as f64 / (1u128 << 30) as f64;
    let Part { key, what, bytes } = largest;
    Err(format!(
        "these settings need at least {:.1} GiB of memory at once ({what}, set by {key}), more than this machine's {:.1} GiB; lower {key}",
        gib(bytes),
        gib(total)
    ))
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::search::settings::Preset;
    use crate::search::{worker_pool, Error, Search};
    use crate::task::ballistic::Ballistic;
    use crate::task::{Evaluation, GroundTruth, Layout, SensoryShape};

    /// A task of the caller's with any genotype length, gene bounds and sensory shape.
    struct Declared {
        genes: usize,
        bounds: (f64, f64),
        shape: SensoryShape,
    }

    impl Task for Declared {
        fn genotype_len(&self) -> usize {
            self.genes
        }
        fn gene_bounds(&self) -> (f64, f64) {
            self.bounds
        }
        fn evaluate(&self, _genes: &[f64]) -> Option<Evaluation> {
            None
        }
        fn sensory_shape(&self) -> SensoryShape {
            self.shape
        }
        fn ground_truth(&self) -> Option<GroundTruth> {
            Some(GroundTruth {
                labels: ["a".into(), "b".into()],
                bounds: [(-1.0, 1.0); 2],
                view: [(-1.0, 1.0); 2],
            })
        }
        fn key(&self) -> String {
            "declared".into()
        }
    }

    fn declared(genes: usize, bounds: (f64, f64), steps: usize, channels: usize) -> Arc<dyn Task> {
        Arc::new(Declared {
            genes,
            bounds,
            shape: SensoryShape {
                steps,
                channels,
                layout: Layout::Interleaved,
            },
        })
    }

    fn settings(variant: Variant) -> Settings {
        let encoder = variant.is_learned().then_some(EncoderKind::Mlp);
        let budget = Ballistic::thesis().budget();
        Settings::defaults(Preset::Thesis, variant, encoder, &budget)
    }

    fn new(settings: Settings, task: Arc<dyn Task>) -> Result<Search, Error> {
        Search::new(settings, task, worker_pool(1).unwrap())
    }

    fn too_big(result: Result<Search, Error>) -> String {
        match result {
            Err(Error::TooBig(msg)) => msg,
            Err(e) => panic!("refused for another reason: {e}"),
            Ok(_) => panic!("accepted"),
        }
    }

    #[test]
    fn a_search_refuses_sizes_that_cannot_fit_before_drawing_anything() {
        let ballistic: Arc<dyn Task> = Arc::new(Ballistic::thesis());
        let mut s = settings(Variant::Handcoded);
        s.offspring = 100_000_000_000;
        let msg = too_big(new(s, ballistic.clone()));
        // 2·10¹¹ genotypes of (2 + 100 + 2)·8 + 160 bytes.
        assert!(msg.contains("200000000000 genotypes"), "{msg}");
        assert!(
            msg.contains("set by offspring") && !msg.contains('\n'),
            "{msg}"
        );
        // A genotype of 10¹¹ genes: 800 GB each.
        let msg = too_big(new(
            settings(Variant::Handcoded),
            declared(100_000_000_000, (0.0, 1.0), 50, 2),
        ));
        assert!(msg.contains(", 800000000976 bytes each"), "{msg}");
        // Shapes whose product overflows usize are counted without overflowing.
        let msg = too_big(new(
            settings(Variant::Incremental),
            declared(2, (0.0, 1.0), usize::MAX, usize::MAX),
        ));
        assert!(msg.contains("GiB"), "{msg}");
        // Trajectories of 10⁹ values: 8 GB each.
        let msg = too_big(new(
            settings(Variant::Incremental),
            declared(2, (0.0, 1.0), 1_000_000, 1000),
        ));
        assert!(msg.contains(", 8000000192 bytes each"), "{msg}");
        // The defaults fit.
        assert!(new(settings(Variant::Incremental), ballistic).is_ok());
    }

    #[test]
    fn the_network_part_counts_the_encoders_parameters() {
        let ballistic = Ballistic::thesis();
        let mut s = settings(Variant::Incremental);
        s.encoder = Some(EncoderKind::Seq2seq);
        s.network.hidden = 100_000;
        // Two LSTM(H) layers of 4·H·(in + H + 1) weights each dominate.
        let part = network(&s, &ballistic).unwrap();
        assert_eq!(part.key, "network.hidden");
        let layers = 2 * 4 * 100_000u128 * (100_000 + 1);
        assert!(part.bytes > 32 * layers && part.bytes < 32 * (layers + 3_000_000));
        // Variants without an encoder have no network part.
        assert_eq!(network(&settings(Variant::Genotype), &ballistic), None);
    }

    #[test]
    fn gene_bounds_and_references_the_search_cannot_use_are_refused() {
        let s = || settings(Variant::Handcoded);
        for bounds in [
            (-1e308, 1e308),
            (0.0, f64::INFINITY),
            (1.0, 1.0),
            (f64::NAN, 1.0),
        ] {
            let err = new(s(), declared(2, bounds, 50, 2)).err().unwrap();
            assert!(matches!(err, Error::GeneBounds(..)), "{bounds:?}: {err}");
        }
        let ballistic: Arc<dyn Task> = Arc::new(Ballistic::thesis());
        for (reference, says) in [
            (vec![], "empty"),
            (vec![[0.0, 0.0], [f64::NAN, 0.5]], "reference point 1"),
        ] {
            let err = new(s(), ballistic.clone())
                .unwrap()
                .with_reference(&reference)
                .err()
                .unwrap()
                .to_string();
            assert!(err.contains(says), "{err}");
        }
    }
}
