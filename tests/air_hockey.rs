//! The air-hockey task through the binary: every variant and encoder runs, runs repeat
//! exactly across thread counts, and the figures and the comparison use the task's axes.

use std::path::Path;

mod common;
use common::{read, refused_run, run_ok};

/// A short air-hockey run with a small reference, plus `extra` arguments.
fn hockey(dir: &Path, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--task",
        "air-hockey",
        "--generations",
        "8",
        "--offspring",
        "32",
        "--set",
        "reference_grid=400",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ];
    args.extend(extra);
    run_ok(&args);
}

/// Columns of `archive.csv`'s header.
fn header(dir: &Path) -> Vec<String> {
    read(dir, "archive.csv")
        .lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect()
}

#[test]
fn hand_coded_runs_repeat_exactly_on_any_thread_count() {
    let t = tempfile::tempdir().unwrap();
    let (one, two) = (t.path().join("one"), t.path().join("two"));
    hockey(&one, &["--variant", "handcoded", "--threads", "1"]);
    hockey(&two, &["--variant", "handcoded", "--threads", "2"]);
    assert_eq!(read(&one, "archive.csv"), read(&two, "archive.csv"));
    assert_eq!(read(&one, "reference.csv"), read(&two, "reference.csv"));
    let config = read(&one, "config.toml");
    assert!(config.contains("task = \"air-hockey\""), "{config}");
    assert!(config.contains("offspring = 32") && config.contains("[air_hockey]"));
    // Eight genes; the ground truth is the puck's final position, inside the room.
    let cols = header(&one);
    assert_eq!(cols[..9].join(","), "g0,g1,g2,g3,g4,g5,g6,g7,gt0");
    for line in read(&one, "archive.csv").lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        assert!(v[..8].iter().all(|g| g.abs() <= std::f64::consts::PI));
        assert!(
            v[8].abs() <= 0.95 + 1e-3 && v[9].abs() <= 0.95 + 1e-3,
            "{line}"
        );
    }
    // The figures name the task's ground-truth axes.
    let svg = read(&one.join("figures"), "ground-truth-final.svg");
    assert!(svg.contains("Puck final x") && svg.contains("Puck final y"));
    assert!(!svg.contains("Max height"));
}

#[test]
fn every_variant_and_encoder_runs_on_air_hockey() {
    let t = tempfile::tempdir().unwrap();
    let learned = [
        "--epochs",
        "5",
        "--set",
        "retrain_after=[4]",
        "--set",
        "pretrain_grid=100",
    ];
    let cases: Vec<(&str, Vec<&str>, usize)> = vec![
        ("genotype", vec!["--variant", "genotype"], 8),
        // `mlp` is the task's default encoder.
        ("mlp", vec!["--variant", "incremental"], 2),
        (
            "mlp3",
            vec!["--variant", "pretrained", "--set", "network.latent=3"],
            3,
        ),
        ("ae", vec!["--variant", "incremental", "--encoder", "ae"], 2),
        (
            "gru",
            vec![
                "--variant",
                "incremental",
                "--encoder",
                "gru",
                "--set",
                "network.hidden=4",
            ],
            2,
        ),
    ];
    let mut dirs = Vec::new();
    for (name, mut args, dim) in cases {
        let dir = t.path().join(name);
        if args[1] != "genotype" {
            args.extend(learned);
        }
        hockey(&dir, &args);
        let cols = header(&dir);
        let bds = cols.iter().filter(|c| c.starts_with("bd")).count();
        assert_eq!(bds, dim, "{name}: {cols:?}");
        if name == "mlp" {
            let config = read(&dir, "config.toml");
            assert!(config.contains("encoder = \"mlp\""), "{config}");
            // Training on interleaved trajectories: a loss was recorded every epoch.
            let training = read(&dir, "training-0.csv");
            assert!(training.lines().count() > 5, "{training}");
        }
        dirs.push(dir);
    }
    // The comparison tools take air-hockey runs.
    let out = t.path().join("compare");
    let args: Vec<&str> = std::iter::once("compare")
        .chain(dirs[1..3].iter().map(|d| d.to_str().unwrap()))
        .chain(["--out", out.to_str().unwrap()])
        .collect();
    run_ok(&args);
    let summary = read(&out, "summary.csv");
    assert!(summary.contains("\nincremental,mlp,1,"), "{summary}");
    assert!(summary.contains("\npretrained,mlp,1,"), "{summary}");
}

#[test]
fn bad_air_hockey_settings_are_named() {
    refused_run(
        &["--task", "air-hockey", "--set", "air_hockey.time_step=0.03"],
        "air_hockey.time_step must divide",
    );
}
