//! `examples/planar_arm.rs`: a task defined outside the crate, with its own sensory shape
//! (25 steps of 3 channels), runs `incremental` AURORA with the `lstm` encoder (the
//! example's recurrent option, whose own-task path this exercises) through the public
//! ask/tell API.

#[path = "../examples/planar_arm.rs"]
mod planar_arm;

#[path = "../examples/ask_tell.rs"]
mod ask_tell;

mod common;

use aurora::descriptor::Variant;
use aurora::encoder::EncoderKind;
use aurora::task::Task;
use planar_arm::ArmRun;

/// `examples/ask_tell.rs`, the crate page's and `docs/library.md`'s example, as it stands.
#[test]
fn the_documented_example_runs() {
    let search = ask_tell::search(5).unwrap();
    assert_eq!(search.generation, 5);
    assert!(search.archive.len() > 1);
    let task = ask_tell::Point;
    for m in search.archive.members() {
        assert_eq!(m.descriptor.len(), 2, "the ae's latent is 2-D");
        // The point's end, summed by hand: five velocities held 5 steps, over 25.
        let end = |axis: usize| (0..5).map(|k| m.genes[2 * k + axis] * 5.0).sum::<f64>() / 25.0;
        for axis in 0..2 {
            assert!((m.evaluation.ground_truth[axis] - end(axis)).abs() < 1e-12);
        }
        assert_eq!(
            task.evaluate(&m.genes).unwrap().ground_truth,
            m.evaluation.ground_truth
        );
    }
}

#[test]
fn a_task_of_its_own_runs_incremental_aurora_through_ask_and_tell() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("arm");
    let run = ArmRun {
        variant: Variant::Incremental,
        encoder: EncoderKind::Lstm,
        generations: 15,
        seed: 1,
        out: Some(&dir),
    };
    let stats = planar_arm::search_arm(&run).unwrap();
    assert_eq!(stats.len(), 15);
    let generations: Vec<u64> = stats.iter().map(|s| s.generation).collect();
    assert_eq!(generations, (0..15).collect::<Vec<_>>());
    // The thesis's schedule scaled to 15 generations: 50·15/5000 and 150·15/5000 round to
    // 0, then 1.05, 2.25, 4.65 and 9.45 round to 1, 2, 5 and 9.
    let retrained: Vec<u64> = stats
        .iter()
        .filter(|s| s.dropped.is_some())
        .map(|s| s.generation)
        .collect();
    assert_eq!(retrained, vec![1, 2, 5, 9]);
    for s in &stats {
        assert_eq!(s.added + s.replaced + s.rejected, s.offspring_evaluated);
        // Without a reference the search tracks no metrics.
        assert_eq!(s.coverage, None);
        let rmse = s.rmse.expect("the lstm reconstructs the arm's paths");
        assert!(rmse.is_finite() && rmse >= 0.0);
    }
    assert!(stats.last().unwrap().size > 200, "the archive grew");
    // l started from the data: not the preset's 0.01 before the first retraining.
    assert_ne!(stats[0].threshold, 0.01);
    run_directory_reads_as_a_run(&dir, &stats);
    // The arm's own facts, as the search read them.
    let arm = planar_arm::PlanarArm;
    assert_eq!(arm.sensory_shape().len(), 75);
    let reach = arm.evaluate(&[0.5, 0.2, 1.0, -0.3]).unwrap();
    let (s, g) = (1.0f64, 0.7f64);
    assert!((reach.ground_truth[0] - (s.cos() + g.cos())).abs() < 1e-12);
    assert!((reach.ground_truth[1] - (s.sin() + g.sin())).abs() < 1e-12);
    assert_eq!(reach.sensory[74], 0.7);
}

/// The run directory of the arm's search: `aurora run`'s files with the task described,
/// read by `aurora plot`, `compare` and `analyse shuffle`; `latent-fill`, which needs the
/// simulator, is refused in one line.
fn run_directory_reads_as_a_run(dir: &std::path::Path, stats: &[aurora::search::GenerationStats]) {
    use common::{command, read, run_ok};
    let config = read(dir, "config.toml");
    assert!(config.contains("task = \"planar-arm-25\""), "{config}");
    assert!(
        config.contains("[own_task]") && config.contains("steps = 25"),
        "{config}"
    );
    assert!(config.contains("initial_threshold = \"vat\""), "{config}");
    let metrics = read(dir, "metrics.csv");
    assert_eq!(metrics.lines().count(), 1 + stats.len());
    let last = metrics.lines().last().unwrap();
    let cols: Vec<&str> = last.split(',').collect();
    assert_eq!(cols[1], stats.last().unwrap().size.to_string());
    // No reference distribution: its KLC and coverage cells are empty.
    assert_eq!(cols[3..8], ["", "", "", "", ""]);
    let members = read(dir, "archive.csv").lines().count() - 1;
    let sensory = read(dir, "sensory.csv");
    assert_eq!(sensory.lines().count() - 1, members);
    assert_eq!(sensory.lines().next().unwrap().split(',').count(), 75);
    // Every training's files and its line in log.txt, with the loss and the spreads.
    let log = read(dir, "log.txt");
    assert_eq!(
        log.lines().filter(|l| l.starts_with("generation ")).count(),
        5
    );
    assert!(
        log.contains("loss ") && log.contains("of the data's spread"),
        "{log}"
    );
    for g in [0, 1, 2, 5, 9] {
        assert!(
            dir.join(format!("model-{g}.json")).exists(),
            "model-{g}.json"
        );
        assert!(dir.join(format!("archives/g{g}.csv")).exists(), "g{g}.csv");
        assert!(dir.join(format!("archives/g{g}-sensory.csv")).exists());
    }
    assert!(dir.join("figures/ground-truth-final.png").exists());
    assert!(dir.join("figures/latent-final.png").exists());
    let d = dir.to_str().unwrap();
    run_ok(&["plot", d]);
    let cmp = dir.with_file_name("cmp");
    run_ok(&["compare", d, "--out", cmp.to_str().unwrap()]);
    assert!(read(&cmp, "summary.csv")
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("incremental,lstm,1,"));
    run_ok(&["analyse", "shuffle", d, "--samples", "5"]);
    assert!(dir.join("figures/shuffle.png").exists());
    let fill = command(&["analyse", "latent-fill", d]).output().unwrap();
    let err = String::from_utf8_lossy(&fill.stderr);
    assert_eq!(fill.status.code(), Some(2), "{err}");
    assert!(
        err.contains("a task of the caller's own") && err.lines().count() == 1,
        "{err}"
    );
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
