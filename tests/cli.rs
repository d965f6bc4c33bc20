//! Whole runs through the `aurora` binary: the files a run writes, determinism across thread
//! counts, exact repetition from a run's config.toml, and how bad input is refused.

use std::path::{Path, PathBuf};

mod common;
use common::{command, read, run_ok, without_seconds};

const METRICS_HEADER: &str = "generation,size,threshold,klc_x,klc_y,klc_mean,klc_joint,coverage,offspring_evaluated,added,replaced,rejected,seconds,rmse,dropped,min_curiosity,grid_coverage,entropy,uniformity";

/// metrics.csv without its wall-clock `seconds` column, the one that varies between runs.
fn metrics_without_seconds(dir: &Path) -> String {
    read(dir, "metrics.csv")
        .lines()
        .map(|l| without_seconds(l) + "\n")
        .collect()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn path(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

#[test]
fn a_run_writes_its_directory() {
    let t = tmp();
    let dir = path(t.path(), "run");
    let d = dir.to_str().unwrap();
    run_ok(&[
        "run",
        "--generations",
        "40",
        "--seed",
        "5",
        "--out",
        d,
        "--quiet",
    ]);
    let metrics = read(&dir, "metrics.csv");
    let mut lines = metrics.lines();
    assert_eq!(lines.next(), Some(METRICS_HEADER));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 40);
    for (g, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), 19);
        assert_eq!(row[0], g.to_string());
        let n = |i: usize| row[i].parse::<f64>().unwrap();
        // evaluated = added + replaced + rejected
        assert_eq!(n(8), n(9) + n(10) + n(11));
        assert_eq!(n(2), 0.01); // handcoded: l fixed
        assert!((0.0..=1.0).contains(&n(7)));
        assert!((n(5) - (n(3) + n(4)) / 2.0).abs() < 1e-12);
        // Grid coverage, entropy and uniformity are shares (uniformity ≥ 1 − √ln 2).
        assert!((0.0..=1.0).contains(&n(16)) && (0.0..=1.0).contains(&n(17)));
        assert!((1.0 - 2f64.ln().sqrt()..=1.0).contains(&n(18)));
    }
    let archive = read(&dir, "archive.csv");
    let mut lines = archive.lines();
    assert_eq!(lines.next(), Some("g0,g1,gt0,gt1,bd0,bd1,curiosity"));
    let members: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(members.len().to_string(), rows.last().unwrap()[1]);
    // The last row's min_curiosity is the archive's lowest curiosity.
    let lowest = members.iter().map(|m| m[6]).fold(f64::INFINITY, f64::min);
    assert_eq!(rows.last().unwrap()[15].parse::<f64>().unwrap(), lowest);
    for m in &members {
        // Thesis genes live in [0.001, 0.999]; no dead throw (F·sinθ ≤ 3g) is a member.
        assert!(m[..2].iter().all(|g| (0.001..=0.999).contains(g)));
        let vertical = m[1] * 200.0 * (m[0] * std::f64::consts::FRAC_PI_2).sin();
        assert!(vertical > 3.0 * 9.81, "dead throw in the archive: {m:?}");
        // Handcoded: the descriptor is the ground truth.
        assert_eq!((m[2], m[3]), (m[4], m[5]));
    }
    let reference = read(&dir, "reference.csv");
    assert!(reference.starts_with("gt0,gt1\n"));
    assert!(reference.lines().count() > 10_000);
    let config = read(&dir, "config.toml");
    for key in [
        "variant = \"handcoded\"",
        "preset = \"thesis\"",
        "rule = \"thesis\"",
        "seed = 5",
    ] {
        assert!(config.contains(key), "config.toml lacks {key}");
    }
}

#[test]
fn same_seed_same_results_with_one_thread_or_two() {
    let t = tmp();
    for preset in ["thesis", "cully2019"] {
        for variant in ["handcoded", "genotype"] {
            let dirs: Vec<PathBuf> = ["1", "2"]
                .iter()
                .map(|threads| {
                    let dir = path(t.path(), &format!("{preset}-{variant}-{threads}"));
                    run_ok(&[
                        "run",
                        "--preset",
                        preset,
                        "--variant",
                        variant,
                        "--generations",
                        "60",
                        "--threads",
                        threads,
                        "--out",
                        dir.to_str().unwrap(),
                        "--quiet",
                    ]);
                    dir
                })
                .collect();
            assert_eq!(read(&dirs[0], "archive.csv"), read(&dirs[1], "archive.csv"));
            assert_eq!(
                metrics_without_seconds(&dirs[0]),
                metrics_without_seconds(&dirs[1])
            );
            assert_eq!(read(&dirs[0], "config.toml"), read(&dirs[1], "config.toml"));
        }
    }
}

#[test]
fn config_toml_repeats_the_run_and_flags_beat_it() {
    let t = tmp();
    let first = path(t.path(), "first");
    run_ok(&[
        "run",
        "--preset",
        "cully2019",
        "--variant",
        "genotype",
        "--generations",
        "30",
        "--seed",
        "11",
        "--set",
        "mutation_rate=0.3",
        "--out",
        first.to_str().unwrap(),
        "-q",
    ]);
    let again = path(t.path(), "again");
    let config = first.join("config.toml");
    run_ok(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(read(&first, "archive.csv"), read(&again, "archive.csv"));
    assert_eq!(
        metrics_without_seconds(&first),
        metrics_without_seconds(&again)
    );
    assert!(read(&again, "config.toml").contains("mutation_rate = 0.3"));
    // A flag over the file changes the run.
    let other = path(t.path(), "other");
    run_ok(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--seed",
        "12",
        "--out",
        other.to_str().unwrap(),
        "-q",
    ]);
    assert!(read(&other, "config.toml").contains("seed = 12"));
    assert_ne!(read(&first, "archive.csv"), read(&other, "archive.csv"));
}

#[test]
fn bad_input_gets_one_line_and_exit_code_2() {
    let t = tmp();
    let bad_toml = path(t.path(), "bad.toml");
    std::fs::write(&bad_toml, "generations = [\n").unwrap();
    let unknown_key = path(t.path(), "unknown.toml");
    std::fs::write(&unknown_key, "generationz = 3\n").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "--variant", "nope"], "handcoded"),
        (vec!["run", "--preset", "nope"], "cully2019"),
        (vec!["run", "--rule", "nope"], "cully2019"),
        (vec!["run", "--bogus-flag"], "--bogus-flag"),
        (
            vec!["run", "--generations", "0"],
            "generations must be at least 1",
        ),
        (
            vec!["run", "--generations", "-3"],
            "generations must be at least 1",
        ),
        (
            vec!["run", "--offspring", "0"],
            "offspring must be at least 1",
        ),
        (
            vec!["run", "--threshold", "0"],
            "threshold must be a number > 0",
        ),
        (
            vec!["run", "--threshold", "-1"],
            "threshold must be a number > 0",
        ),
        (vec!["run", "--epsilon", "1"], "epsilon must be in [0, 1)"),
        (
            vec!["run", "--epsilon", "-0.1"],
            "epsilon must be in [0, 1)",
        ),
        (
            vec!["run", "--config", "/no/such/file.toml"],
            "cannot read config file",
        ),
        (
            vec!["run", "--config", bad_toml.to_str().unwrap()],
            "not valid TOML at line 1",
        ),
        (
            vec!["run", "--config", unknown_key.to_str().unwrap()],
            "generationz",
        ),
        (vec!["run", "--set", "x"], "KEY=VALUE"),
        (vec!["reference", "--preset", "nope"], "cully2019"),
        (vec!["run", "--threads", "10000"], "at most"),
        (
            vec!["run", "--seed", "18446744073709551615"],
            "0..=9223372036854775807",
        ),
        (
            vec!["run", "--set", "ballistic.gene_scale=nan"],
            "ballistic.gene_scale must be a finite number (got NaN)",
        ),
        (vec!["bench", "--threads", "10000"], "at most"),
        (
            vec![
                "run",
                "--task",
                "air-hockey",
                "--set",
                "air_hockey.time_step=1e-9",
            ],
            "air_hockey.time_step must be at least 0.001",
        ),
        (
            vec!["run", "--set", "ballistic.gene_mn=0.05"],
            "unknown setting `ballistic.gene_mn`",
        ),
        // Gene ranges whose width or throws overflow.
        (
            vec![
                "run",
                "--set",
                "ballistic.gene_min=-1e308",
                "--set",
                "ballistic.gene_max=1e308",
            ],
            "ballistic.gene_max − ballistic.gene_min is not a finite number (got [-1e308, 1e308])",
        ),
        (
            vec!["run", "--set", "ballistic.gene_scale=1e308"],
            "N beyond the 1e100 N any throw can be computed with",
        ),
        (
            vec!["run", "--threshold-rule", "csc", "--set", "csc_alpha=1e308"],
            "csc_alpha × csc_target must be below 1",
        ),
        (
            vec![
                "run",
                "--variant",
                "incremental",
                "--set",
                "network.hidden=2000000",
            ],
            "network.hidden must be at most 1048576 (got 2000000)",
        ),
    ];
    for (args, expect) in cases {
        let out = command(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(err.contains(expect), "{args:?}: {err} lacks {expect}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn an_existing_run_is_kept_unless_forced() {
    let t = tmp();
    let dir = path(t.path(), "run");
    let d = dir.to_str().unwrap();
    run_ok(&["run", "--generations", "5", "--seed", "1", "--out", d, "-q"]);
    let before = read(&dir, "archive.csv");
    let out = command(&["run", "--generations", "5", "--seed", "2", "--out", d, "-q"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(read(&dir, "archive.csv"), before);
    run_ok(&[
        "run",
        "--generations",
        "5",
        "--seed",
        "2",
        "--out",
        d,
        "-q",
        "--force",
    ]);
    assert_ne!(read(&dir, "archive.csv"), before);
    // --force never clears a folder that does not hold a run.
    let other = path(t.path(), "precious");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep me").unwrap();
    let forced = || {
        let o = other.to_str().unwrap();
        command(&["run", "--generations", "5", "--out", o, "-q", "--force"])
            .output()
            .unwrap()
    };
    assert_eq!(forced().status.code(), Some(2));
    assert_eq!(
        std::fs::read_to_string(other.join("notes.txt")).unwrap(),
        "keep me"
    );
    // Nor one whose config.toml is not an aurora configuration.
    std::fs::write(other.join("config.toml"), "title = \"x\"\n").unwrap();
    let out = forced();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a run directory"));
    assert_eq!(read(&other, "config.toml"), "title = \"x\"\n");
    assert_eq!(read(&other, "notes.txt"), "keep me");
    // In a run directory, --force replaces the run's files and keeps the user's own.
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    std::fs::create_dir(dir.join("plots")).unwrap();
    std::fs::write(dir.join("model-3.json.bak"), "mine too").unwrap();
    run_ok(&[
        "run",
        "--generations",
        "5",
        "--seed",
        "3",
        "--out",
        d,
        "-q",
        "--force",
    ]);
    assert_eq!(read(&dir, "notes.txt"), "mine");
    assert_eq!(read(&dir, "model-3.json.bak"), "mine too");
    assert!(dir.join("plots").is_dir());
    assert!(read(&dir, "config.toml").contains("seed = 3"));
}

#[test]
fn reference_command_writes_and_counts() {
    let t = tmp();
    let mut sizes = Vec::new();
    for preset in ["thesis", "cully2019"] {
        let file = path(t.path(), &format!("{preset}.csv"));
        let out = run_ok(&[
            "reference",
            "--preset",
            preset,
            "--out",
            file.to_str().unwrap(),
        ]);
        let rows = std::fs::read_to_string(&file).unwrap().lines().count() - 1;
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(said.contains(&format!("{rows} points")), "{said}");
        sizes.push(rows);
    }
    // The thesis code's reference (dead throws kept) had about 17.4 thousand points.
    assert!((12_000..25_000).contains(&sizes[0]), "thesis: {}", sizes[0]);
    // cully2019 maps the genes to [0.1, 0.9]: a smaller part of the space, fewer points.
    assert!(sizes[1] < sizes[0], "{sizes:?}");
}

#[test]
fn settings_under_which_no_controller_lives_are_refused_before_anything_is_written() {
    let t = tmp();
    for setting in ["ballistic.gene_max=0.1", "ballistic.gene_scale=0"] {
        let dir = path(t.path(), "dead");
        let start = std::time::Instant::now();
        let out = command(&[
            "run",
            "-q",
            "--set",
            setting,
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
        assert_eq!(out.status.code(), Some(2), "{setting}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("no initial population exists") && err.contains("[ballistic]"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!dir.exists(), "{setting}: a run directory was made");
        assert!(start.elapsed() < std::time::Duration::from_secs(60));
    }
}

#[test]
fn a_missing_or_damaged_input_exits_2_like_every_other_mistake() {
    let t = tmp();
    let empty = path(t.path(), "empty");
    std::fs::create_dir(&empty).unwrap();
    let damaged = path(t.path(), "damaged");
    std::fs::create_dir(&damaged).unwrap();
    std::fs::write(damaged.join("config.toml"), "variant = 3\n").unwrap();
    std::fs::write(damaged.join("metrics.csv"), "not,a,header\n").unwrap();
    let file = path(t.path(), "afile.txt");
    std::fs::write(&file, "x").unwrap();
    let (e, d, f) = (
        empty.to_str().unwrap(),
        damaged.to_str().unwrap(),
        file.to_str().unwrap(),
    );
    let under_file = format!("{f}/sub");
    let cases: Vec<Vec<&str>> = vec![
        vec!["plot", e],
        vec!["plot", d],
        vec!["compare", e, "--out", "cmp-out"],
        vec!["compare", d, "--out", "cmp-out"],
        vec!["analyse", "latent-fill", e],
        vec!["analyse", "shuffle", d],
        vec!["encode", "--model", "missing.json", "--input", f],
        vec!["run", "-q", "--generations", "3", "--out", &under_file],
    ];
    for args in cases {
        let out = command(&args).current_dir(t.path()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn settings_that_cannot_fit_in_memory_are_refused_with_the_estimate() {
    let t = tmp();
    let cases: [&[&str]; 5] = [
        &["--offspring", "100000000000"],
        &["--variant", "pretrained", "--set", "pretrain_grid=100000"],
        &["--set", "reference_grid=100000"],
        // The encoder's sizes: an LSTM of 10⁶ units has 4·10¹² weights.
        &[
            "--variant",
            "incremental",
            "--encoder",
            "lstm",
            "--generations",
            "2",
            "--epochs",
            "2",
            "--set",
            "network.hidden=1000000",
        ],
        &[
            "--variant",
            "incremental",
            "--encoder",
            "seq2seq",
            "--set",
            "network.hidden=300000",
        ],
    ];
    for flags in cases {
        let dir = path(t.path(), "big");
        let mut args = vec!["run", "-q", "--out", dir.to_str().unwrap()];
        args.extend_from_slice(flags);
        let start = std::time::Instant::now();
        let out = command(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        assert!(
            err.contains("GiB of memory") && err.contains("lower"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!dir.exists(), "{flags:?}: a run directory was made");
        assert!(start.elapsed() < std::time::Duration::from_secs(30));
    }
}
