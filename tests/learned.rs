//! The learned variants through the binary: files of a training, determinism across thread
//! counts, `aurora encode` against the run's own descriptors, pretraining, NaN handling and
//! resume with a model in the checkpoint.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{command, read, run_ok};

/// A short incremental run's arguments: two retrainings, 20-epoch cap.
fn incremental_args<'a>(dir: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        "--variant",
        "incremental",
        "--generations",
        "30",
        "--epochs",
        "20",
        "--set",
        "retrain_after=[10, 20]",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ];
    args.extend(extra);
    args
}

/// Training settings whose loss overflows at the first step.
const DIVERGING: &[&str] = &[
    "--set",
    "training.learning_rate=1e300",
    "--set",
    "training.clip_norm=1e308",
    "--set",
    "training.adagrad_initial=1e-300",
];

fn incremental(dir: &Path, extra: &[&str]) -> Output {
    run_ok(&incremental_args(dir, extra))
}

fn csv_rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// The spec's ballistic simulation (section 1), written again here to check the binary.
fn trajectory(g0: f64, g1: f64) -> Vec<f64> {
    let (theta, force) = (g0 * std::f64::consts::FRAC_PI_2, g1 * 200.0);
    let mut a = (force * theta.cos(), force * theta.sin() - 9.81);
    let (mut v, mut p) = ((0.0, 0.0), (0.0, 0.0));
    let mut points = vec![p];
    for _ in 0..49 {
        v = (v.0 + a.0, v.1 + a.1);
        p = (p.0 + v.0, p.1 + v.1);
        a = (0.0, -9.81);
        if p.1 <= 0.0 {
            p.1 = 0.0;
            a.1 = -0.6 * v.1;
            v.1 = 0.0;
        }
        points.push(p);
    }
    points
        .iter()
        .map(|q| q.0)
        .chain(points.iter().map(|q| q.1))
        .collect()
}

#[test]
fn incremental_runs_write_their_trainings_and_repeat_exactly() {
    let t = tempfile::tempdir().unwrap();
    let one = t.path().join("one");
    let two = t.path().join("two");
    incremental(&one, &["--threads", "1"]);
    incremental(&two, &["--threads", "2"]);
    for g in [0, 10, 20] {
        let training = read(&one, &format!("training-{g}.csv"));
        assert!(training.starts_with("epoch,split,train_loss,validation_loss,learning_rate,note\n"));
        // E = 20 per split; a split starts only while at most 2E epochs have run.
        let epochs = training.lines().count() - 1;
        assert!((20..=60).contains(&epochs), "training {g}: {epochs} epochs");
        assert_eq!(training, read(&two, &format!("training-{g}.csv")));
        assert_eq!(
            read(&one, &format!("model-{g}.json")),
            read(&two, &format!("model-{g}.json"))
        );
        assert!(one.join(format!("archives/g{g}.csv")).exists());
    }
    assert_eq!(read(&one, "archive.csv"), read(&two, "archive.csv"));
    let strip = |text: String| -> Vec<Vec<String>> {
        csv_rows(&text)
            .into_iter()
            .map(|mut r| {
                r.remove(12); // wall-clock seconds
                r
            })
            .collect()
    };
    let metrics = strip(read(&one, "metrics.csv"));
    assert_eq!(metrics, strip(read(&two, "metrics.csv")));
    // rmse every generation; dropped exactly at the retraining generations.
    for row in &metrics {
        let rmse: f64 = row[12].parse().unwrap();
        assert!(rmse.is_finite() && rmse > 0.0);
        let retrained = row[0] == "10" || row[0] == "20";
        assert_eq!(!row[13].is_empty(), retrained, "{row:?}");
    }
    let log = read(&one, "log.txt");
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(log.contains("generation 10: trained for") && log.contains("re-insertion dropped"));
}

/// `aurora encode` with `model` on every final member's trajectory, recomputed with the
/// test's own physics, gives the archive's descriptor columns bit for bit.
fn check_encode(dir: &Path, model: &str, scratch: &Path) {
    let members = csv_rows(&read(dir, "archive.csv"));
    let input: String = std::iter::once(
        (0..100)
            .map(|i| format!("v{i}"))
            .collect::<Vec<_>>()
            .join(",")
            + "\n",
    )
    .chain(members.iter().map(|m| {
        let traj = trajectory(m[0].parse().unwrap(), m[1].parse().unwrap());
        traj.iter()
            .map(|v| format!("{v:?}"))
            .collect::<Vec<_>>()
            .join(",")
            + "\n"
    }))
    .collect();
    let input_path = scratch.join("trajectories.csv");
    std::fs::write(&input_path, input).unwrap();
    let out_path = scratch.join("bd.csv");
    let model = dir.join(model);
    run_ok(&[
        "encode",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input_path.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
        // The scratch folder's own file of an earlier call.
        "--force",
    ]);
    let encoded = csv_rows(&std::fs::read_to_string(&out_path).unwrap());
    assert_eq!(encoded.len(), members.len());
    for (e, m) in encoded.iter().zip(&members) {
        // archive.csv: g0,g1,gt0,gt1,bd0,bd1,curiosity.
        assert_eq!((&e[0], &e[1]), (&m[4], &m[5]));
    }
}

#[test]
fn encode_reproduces_the_archive_descriptors() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    incremental(&dir, &[]);
    check_encode(&dir, "model-20.json", t.path());
    // A row of the wrong length is refused in one line.
    let input_path = t.path().join("short.csv");
    std::fs::write(&input_path, "1,2,3\n4,5,6\n").unwrap();
    let model = dir.join("model-20.json");
    let out = command(&[
        "encode",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input_path.to_str().unwrap(),
    ])
    .output()
    .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("a trajectory has 100"));
    // Non-finite cells are refused with their line and column.
    let row = |bad: &str| {
        let mut v: Vec<String> = (0..100).map(|i| format!("{}", i as f64 / 10.0)).collect();
        v[6] = bad.into();
        v.join(",")
    };
    for bad in ["NaN", "inf", "-inf"] {
        std::fs::write(&input_path, format!("{}\n{}\n", row("0.5"), row(bad))).unwrap();
        let out = encode(&model, &input_path, &[]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("line 2, column 7") && err.contains("not a finite number"),
            "{err}"
        );
    }
    // --out never overwrites the model, the input, or (without --force) any existing file.
    std::fs::write(&input_path, format!("{}\n", row("0.5"))).unwrap();
    let model_bytes = std::fs::read(&model).unwrap();
    for victim in [&model, &input_path] {
        let out = encode(
            &model,
            &input_path,
            &["--out", victim.to_str().unwrap(), "--force"],
        );
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("is the same file as the input"));
    }
    assert_eq!(std::fs::read(&model).unwrap(), model_bytes);
    let existing = t.path().join("mine.csv");
    std::fs::write(&existing, "my notes").unwrap();
    let out = encode(&model, &input_path, &["--out", existing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("pass --force"));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "my notes");
    let out = encode(
        &model,
        &input_path,
        &["--out", existing.to_str().unwrap(), "--force"],
    );
    assert_eq!(out.status.code(), Some(0));
    assert!(std::fs::read_to_string(&existing)
        .unwrap()
        .starts_with("bd0,bd1\n"));
}

/// `aurora encode` of a model and an input, with more flags.
fn encode(model: &Path, input: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "encode",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    command(&args).output().unwrap()
}

/// A short incremental run of a recurrent encoder with 6 hidden units.
fn recurrent(dir: &Path, encoder: &str, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--variant",
        "incremental",
        "--encoder",
        encoder,
        "--generations",
        "12",
        "--epochs",
        "3",
        "--set",
        "retrain_after=[6]",
        "--set",
        "network.hidden=6",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ];
    args.extend(extra);
    run_ok(&args);
}

/// `network.precision = "f64"` (`lstm`, `gru` and `seq2seq` compute in `f32` unless told).
const DOUBLE: &[&str] = &["--set", "network.precision=f64"];

#[test]
fn recurrent_encoders_repeat_exactly_and_encode_their_archives() {
    let t = tempfile::tempdir().unwrap();
    let cases = [
        ("lstm", DOUBLE),
        ("gru", DOUBLE),
        ("seq2seq", DOUBLE),
        ("lstm-thesis-code", &[]),
        ("lstm", &[]),
        ("gru", &[]),
        ("seq2seq", &[]),
    ];
    for (encoder, precision) in cases {
        let name = format!("{encoder}-{}", precision.len());
        let one = t.path().join(format!("{name}-1"));
        let two = t.path().join(format!("{name}-2"));
        recurrent(&one, encoder, &[&["--threads", "1"], precision].concat());
        recurrent(&two, encoder, &[&["--threads", "2"], precision].concat());
        for name in [
            "model-0.json",
            "model-6.json",
            "training-6.csv",
            "archive.csv",
        ] {
            assert_eq!(read(&one, name), read(&two, name), "{encoder}: {name}");
        }
        let model = read(&one, "model-6.json");
        assert!(
            model.contains(&format!("\"network\":\"{encoder}\"")),
            "{encoder}"
        );
        // The epoch cap of the recurrent encoders is 100 unless set (here 3).
        assert!(read(&one, "config.toml").contains("epochs = 3"));
        check_encode(&one, "model-6.json", t.path());
        if precision.is_empty() && encoder != "lstm-thesis-code" {
            // Single precision, the default, is another computation: another model from
            // the same seed.
            let wide = t.path().join(format!("{encoder}-2-1"));
            assert!(read(&one, "config.toml").contains("precision = \"f32\""));
            assert!(read(&wide, "config.toml").contains("precision = \"f64\""));
            assert_ne!(read(&one, "model-6.json"), read(&wide, "model-6.json"));
        }
    }
}

#[test]
fn a_diverging_recurrent_training_is_abandoned() {
    let t = tempfile::tempdir().unwrap();
    for precision in [DOUBLE, &[]] {
        let dir = t.path().join(format!("lstm-nan-{}", precision.len()));
        recurrent(&dir, "lstm", &[DIVERGING, precision].concat());
        let log = read(&dir, "log.txt");
        assert!(log.contains("previous weights kept"), "{log}");
        assert_eq!(read(&dir, "model-6.json"), read(&dir, "model-0.json"));
    }
}

#[test]
fn pretrained_trains_once_on_the_grid() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("pre");
    run_ok(&[
        "run",
        "--variant",
        "pretrained",
        "--generations",
        "15",
        "--epochs",
        "3",
        "--set",
        "pretrain_grid=20",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ]);
    let rows = csv_rows(&read(&dir, "training-0.csv"));
    assert_eq!(rows.len(), 3); // E epochs, no early stopping
    assert!(rows.iter().all(|r| r[3] == "NaN")); // no validation split
    let trainings: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("training-")
        })
        .collect();
    assert_eq!(trainings.len(), 1);
    // l was set by VAT from the initial latent codes, and never changes.
    let metrics = csv_rows(&read(&dir, "metrics.csv"));
    assert!(metrics
        .iter()
        .all(|r| r[2] == metrics[0][2] && r[2] != "0.01"));
}

#[test]
fn a_diverging_training_is_abandoned_and_the_run_goes_on() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("nan");
    incremental(&dir, DIVERGING);
    let log = read(&dir, "log.txt");
    assert!(
        log.contains("training failed") && log.contains("previous weights kept"),
        "{log}"
    );
    let training = read(&dir, "training-10.csv");
    assert!(
        training.lines().last().unwrap().contains("abandoned"),
        "{training}"
    );
    // The model after a failed training is the one before it.
    assert_eq!(read(&dir, "model-10.json"), read(&dir, "model-0.json"));
    assert_eq!(csv_rows(&read(&dir, "metrics.csv")).len(), 30);
}

#[test]
fn a_killed_learned_run_resumes_to_identical_files() {
    let lstm: &[&str] = &["--encoder", "lstm", "--set", "network.hidden=6"];
    let cases = [
        ("ae", &[][..]),
        ("lstm-f64", &[lstm, DOUBLE].concat()),
        ("lstm-f32", lstm),
    ];
    for (name, encoder) in cases {
        killed_and_resumed(name, encoder);
    }
}

/// A run killed after its first retraining resumes to the files of the whole run.
fn killed_and_resumed(name: &str, encoder: &[&str]) {
    let t = tempfile::tempdir().unwrap();
    let whole = t.path().join("whole");
    incremental(&whole, encoder);
    let dir = t.path().join("killed");
    let args = [encoder, &["--checkpoint-every", "5"]].concat();
    let mut child = command(&incremental_args(&dir, &args)).spawn().unwrap();
    // Kill it once the first retraining is on disk.
    let start = std::time::Instant::now();
    while !dir.join("training-10.csv").exists() && child.try_wait().unwrap().is_none() {
        assert!(start.elapsed().as_secs() < 300);
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = child.kill();
    child.wait().unwrap();
    let resumed = run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
    // It continued from a checkpoint (with the model in it), not from scratch.
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        !stderr.contains("no usable checkpoint") && !stderr.contains("warning"),
        "{stderr}"
    );
    for file in [
        "archive.csv",
        "model-20.json",
        "training-20.csv",
        "log.txt",
        "archives/g20.csv",
    ] {
        assert_eq!(read(&dir, file), read(&whole, file), "{name}: {file}");
    }
}

#[test]
fn cully2019_starts_untrained_and_trains_full_batch_after_generation_1() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("cully");
    run_ok(&[
        "run",
        "--preset",
        "cully2019",
        "--variant",
        "incremental",
        "--generations",
        "4",
        "--set",
        "training.max_epochs=150",
        "--set",
        "training.splits=2",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ]);
    // No training before generation 0; the first one follows generation 1.
    assert!(!dir.join("training-0.csv").exists());
    let rows = csv_rows(&read(&dir, "training-1.csv"));
    // Full batch over ≤ 500 samples: each split runs until its trend check stops it or
    // max_epochs; the 2 splits together never exceed 2 × 150 epochs.
    assert!(
        !rows.is_empty() && rows.len() <= 300,
        "{} epochs",
        rows.len()
    );
    assert!(rows.iter().all(|r| r[1] == "0" || r[1] == "1"));
    // The initial archive was built with l = 0.01 (no VAT before the first retraining).
    let metrics = csv_rows(&read(&dir, "metrics.csv"));
    assert_eq!(metrics[0][2], "0.01");
    assert_ne!(metrics[1][2], "0.01");
}
