//! `examples/planar_arm.rs`: a task defined outside the crate, with its own sensory shape
//! (25 steps of 3 channels), runs `incremental` AURORA with the `lstm` encoder through the
//! public ask/tell API.

#[path = "../examples/planar_arm.rs"]
mod planar_arm;

use aurora::task::Task;

#[test]
fn a_task_of_its_own_runs_incremental_aurora_through_ask_and_tell() {
    let stats = planar_arm::search_arm(15).unwrap();
    assert_eq!(stats.len(), 15);
    let generations: Vec<u64> = stats.iter().map(|s| s.generation).collect();
    assert_eq!(generations, (0..15).collect::<Vec<_>>());
    // The encoder retrained after generation 10 (and only then), re-inserting the archive.
    let retrained: Vec<u64> = stats
        .iter()
        .filter(|s| s.dropped.is_some())
        .map(|s| s.generation)
        .collect();
    assert_eq!(retrained, vec![10]);
    for s in &stats {
        assert_eq!(s.added + s.replaced + s.rejected, s.offspring_evaluated);
        // Without a reference the search tracks no metrics.
        assert_eq!(s.coverage, None);
        let rmse = s.rmse.expect("the lstm reconstructs the arm's paths");
        assert!(rmse.is_finite() && rmse >= 0.0);
    }
    assert!(stats.last().unwrap().size > 200, "the archive grew");
    // The arm's own facts, as the search read them.
    let arm = planar_arm::PlanarArm;
    assert_eq!(arm.sensory_shape().len(), 75);
    let reach = arm.evaluate(&[0.5, 0.2, 1.0, -0.3]).unwrap();
    let (s, g) = (1.0f64, 0.7f64);
    assert!((reach.ground_truth[0] - (s.cos() + g.cos())).abs() < 1e-12);
    assert!((reach.ground_truth[1] - (s.sin() + g.sin())).abs() < 1e-12);
    assert_eq!(reach.sensory[74], 0.7);
}

mod refusals {
    use std::sync::Arc;

    use aurora::descriptor::Variant;
    use aurora::encoder::EncoderKind;
    use aurora::search::settings::Preset;
    use aurora::search::{worker_pool, Error, Search, Settings};
    use aurora::task::{Evaluation, Layout, SensoryShape, Task};

    use super::planar_arm::PlanarArm;

    /// A task with sensory data but no ground truth.
    struct Blind;

    impl Task for Blind {
        fn genotype_len(&self) -> usize {
            1
        }
        fn gene_bounds(&self) -> (f64, f64) {
            (0.0, 1.0)
        }
        fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
            Some(Evaluation::new(vec![genes[0]; 4], [0.0; 2]))
        }
        fn sensory_shape(&self) -> SensoryShape {
            SensoryShape {
                steps: 4,
                channels: 1,
                layout: Layout::Blocks,
            }
        }
        fn key(&self) -> String {
            "blind".into()
        }
    }

    fn search(
        task: Arc<dyn Task>,
        variant: Variant,
        encoder: Option<EncoderKind>,
    ) -> Result<Search, Error> {
        let settings = Settings::defaults(Preset::Thesis, variant, encoder, &task.budget());
        Search::new(settings, task, worker_pool(1).unwrap())
    }

    #[test]
    fn what_a_task_cannot_do_is_refused_in_one_line() {
        let arm: Arc<dyn Task> = Arc::new(PlanarArm);
        let err = search(
            arm.clone(),
            Variant::Incremental,
            Some(EncoderKind::LstmThesisCode),
        )
        .err()
        .expect("refused")
        .to_string();
        assert!(
            err.contains("`lstm-thesis-code`") && err.contains("25 steps of 3 channels"),
            "{err}"
        );
        assert!(!err.contains('\n'));
        // Every other encoder takes the arm's shape.
        for kind in [
            EncoderKind::Ae,
            EncoderKind::Mlp,
            EncoderKind::Lstm,
            EncoderKind::Gru,
            EncoderKind::Seq2seq,
        ] {
            assert!(
                search(arm.clone(), Variant::Incremental, Some(kind)).is_ok(),
                "{kind:?}"
            );
        }
        let blind: Arc<dyn Task> = Arc::new(Blind);
        assert_eq!(
            search(blind.clone(), Variant::Handcoded, None).err(),
            Some(Error::NoGroundTruth)
        );
        let genotype = search(blind, Variant::Genotype, None).unwrap();
        assert_eq!(
            genotype.with_reference(&[[0.0, 0.0]]).err(),
            Some(Error::NoReferenceSpace)
        );
    }
}
