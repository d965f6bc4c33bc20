//! Golden runs: short runs of every variant and encoder whose `archive.csv` (less the
//! `fitness` column that air-hockey's gained later) and `metrics.csv` (less the wall-clock
//! `seconds` column and the columns appended later) must stay byte-identical to the files in
//! `tests/golden/`, which the binary of commit 66c449f wrote, before the search became an
//! ask/tell library core. A change that alters any result fails here.
//!
//! `AURORA_BLESS=1 cargo test --release --test golden` rewrites the files from the current
//! binary; do that only for a change of results an issue asks for, and say so in its note.

use std::path::{Path, PathBuf};

mod common;
use common::{read, run_ok, without_seconds};

/// A short incremental run of a recurrent encoder with 6 hidden units.
const RECURRENT: &[&str] = &[
    "--variant",
    "incremental",
    "--generations",
    "12",
    "--epochs",
    "3",
    "--set",
    "retrain_after=[6]",
    "--set",
    "network.hidden=6",
];

/// The recurrent encoders run as [`RECURRENT`]: folder, encoder and any more flags. The
/// `f64` runs are the files of 66c449f (`f64` was the only precision, then the default);
/// the others pin the default since `f32` became it.
const RECURRENT_CASES: &[(&str, &str, &[&str])] = &[
    ("incremental-lstm", "lstm", DOUBLE),
    ("incremental-gru", "gru", DOUBLE),
    ("incremental-lstm-f32", "lstm", &[]),
    ("incremental-gru-f32", "gru", &[]),
];

/// `network.precision = "f64"`.
const DOUBLE: &[&str] = &["--set", "network.precision=f64"];

/// Each case: its folder under `tests/golden/` and the flags of `aurora run`.
const CASES: &[(&str, &[&str])] = &[
    ("handcoded-thesis", &["--generations", "60"]),
    (
        "genotype-cully2019",
        &[
            "--variant",
            "genotype",
            "--preset",
            "cully2019",
            "--generations",
            "40",
        ],
    ),
    (
        "csc-handcoded",
        &[
            "--generations",
            "40",
            "--threshold-rule",
            "csc",
            "--set",
            "csc_target=150",
        ],
    ),
    (
        "incremental-ae-thesis",
        &[
            "--variant",
            "incremental",
            "--generations",
            "30",
            "--epochs",
            "20",
            "--set",
            "retrain_after=[10, 20]",
        ],
    ),
    (
        "incremental-ae-cully2019",
        &[
            "--variant",
            "incremental",
            "--preset",
            "cully2019",
            "--generations",
            "12",
            "--set",
            "retrain_after=[1, 6]",
            "--set",
            "training.max_epochs=30",
        ],
    ),
    (
        "pretrained-mlp",
        &[
            "--variant",
            "pretrained",
            "--encoder",
            "mlp",
            "--generations",
            "20",
            "--epochs",
            "10",
            "--set",
            "pretrain_grid=20",
        ],
    ),
    (
        "pretrained-seq2seq",
        &[
            "--variant",
            "pretrained",
            "--encoder",
            "seq2seq",
            "--generations",
            "10",
            "--epochs",
            "3",
            "--set",
            "pretrain_grid=12",
            "--set",
            "network.hidden=6",
            "--set",
            "network.latent=3",
            "--set",
            "network.precision=f64",
        ],
    ),
    (
        "pretrained-seq2seq-f32",
        &[
            "--variant",
            "pretrained",
            "--encoder",
            "seq2seq",
            "--generations",
            "10",
            "--epochs",
            "3",
            "--set",
            "pretrain_grid=12",
            "--set",
            "network.hidden=6",
            "--set",
            "network.latent=3",
        ],
    ),
    (
        "incremental-lstm-thesis-code",
        &[
            "--variant",
            "incremental",
            "--encoder",
            "lstm-thesis-code",
            "--generations",
            "8",
            "--epochs",
            "3",
            "--set",
            "retrain_after=[4]",
            "--set",
            "network.hidden=6",
        ],
    ),
    (
        "air-hockey-handcoded",
        &[
            "--task",
            "air-hockey",
            "--generations",
            "15",
            "--set",
            "reference_grid=400",
        ],
    ),
    (
        "air-hockey-incremental-mlp",
        &[
            "--task",
            "air-hockey",
            "--variant",
            "incremental",
            "--generations",
            "8",
            "--epochs",
            "10",
            "--set",
            "retrain_after=[4]",
            "--set",
            "reference_grid=400",
        ],
    ),
];

fn golden_dir(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(case)
}

/// The columns of 66c449f's `metrics.csv` but `seconds`: later versions append columns
/// (`min_curiosity`), which the golden files predate.
fn metrics_without_seconds(dir: &Path) -> String {
    read(dir, "metrics.csv")
        .lines()
        .map(|l| {
            let cols: Vec<&str> = l.split(',').take(15).collect();
            without_seconds(&cols.join(",")) + "\n"
        })
        .collect()
}

/// `archive.csv` less a last `fitness` column (air-hockey's, which the golden files
/// predate); the column must hold a value on every row.
fn archive_without_fitness(dir: &Path) -> String {
    let text = read(dir, "archive.csv");
    if !text.lines().next().is_some_and(|h| h.ends_with(",fitness")) {
        return text;
    }
    text.lines()
        .map(|l| {
            let (rest, fitness) = l.rsplit_once(',').unwrap();
            assert!(!fitness.is_empty(), "a member without fitness: {l}");
            format!("{rest}\n")
        })
        .collect()
}

#[test]
fn every_variant_and_encoder_matches_its_golden_run() {
    let bless = std::env::var_os("AURORA_BLESS").is_some();
    let t = tempfile::tempdir().unwrap();
    let recurrent = RECURRENT_CASES.iter().map(|(case, encoder, more)| {
        let mut flags = RECURRENT.to_vec();
        flags.extend(["--encoder", encoder]);
        flags.extend_from_slice(more);
        (*case, flags)
    });
    let cases = CASES.iter().map(|(c, f)| (*c, f.to_vec())).chain(recurrent);
    for (case, flags) in cases {
        let out = t.path().join(case);
        let mut args = vec![
            "run",
            "-q",
            "--threads",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(&flags);
        run_ok(&args);
        let got = [
            ("archive.csv", archive_without_fitness(&out)),
            ("metrics.csv", metrics_without_seconds(&out)),
        ];
        let golden = golden_dir(case);
        for (name, text) in got {
            if bless {
                std::fs::create_dir_all(&golden).unwrap();
                std::fs::write(golden.join(name), &text).unwrap();
            } else {
                assert!(
                    read(&golden, name) == text,
                    "{case}: {name} differs from tests/golden/{case}/{name}"
                );
            }
        }
    }
}
