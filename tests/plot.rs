//! The figures library: every figure of a run (from a real run through the binary and from a
//! synthetic directory with RMSE and a training log), the comparison summary against values
//! worked out by hand, and errors on bad input.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

mod common;
use common::{png_colours, run_ok};

use aurora::plot::{compare, draw_run};

/// Pixel sizes documented in `aurora::plot`.
const SCATTER: (u32, u32) = (900, 800);
const CURVES: (u32, u32) = (1000, 650);

/// The first 13 columns of `metrics.csv` (its original header; later columns are optional).
const METRICS_HEADER: &str = "generation,size,threshold,klc_x,klc_y,klc_mean,klc_joint,coverage,offspring_evaluated,added,replaced,rejected,seconds";

fn aurora_run(dir: &Path, variant: &str) {
    let d = dir.to_str().unwrap();
    run_ok(&[
        "run",
        "--generations",
        "30",
        "--variant",
        variant,
        "--quiet",
        "--out",
        d,
    ]);
}

/// A PNG's size and the number of distinct colours in it.
fn png_info(path: &Path) -> ((u32, u32), usize) {
    let (size, colours) = png_colours(path);
    (size, colours.len())
}

/// Checks that `written` is exactly `dir/figures/<stem>.{png,svg}` for `stems` (nothing else
/// in the folder but `index.txt`, which lists them, so no temporary file is left behind),
/// that each PNG has the size of its kind of figure and is not blank, and that each SVG is
/// an SVG document.
fn check_figures(dir: &Path, written: &[PathBuf], stems: &[String]) {
    let figures = dir.join("figures");
    let expected: BTreeSet<PathBuf> = stems
        .iter()
        .flat_map(|s| ["png", "svg"].map(|ext| figures.join(format!("{s}.{ext}"))))
        .collect();
    let returned: BTreeSet<PathBuf> = written.iter().cloned().collect();
    assert_eq!(returned, expected);
    assert_eq!(returned.len(), written.len(), "a file reported twice");
    let on_disk: BTreeSet<PathBuf> = std::fs::read_dir(&figures)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let mut with_index = expected.clone();
    with_index.insert(figures.join("index.txt"));
    assert_eq!(on_disk, with_index);
    let index: BTreeSet<PathBuf> = std::fs::read_to_string(figures.join("index.txt"))
        .unwrap()
        .lines()
        .map(|name| figures.join(name))
        .collect();
    assert_eq!(index, expected);
    for stem in stems {
        let scatter =
            stem == "reference" || stem.starts_with("ground-truth-") || stem.starts_with("latent-");
        let (size, colours) = png_info(&figures.join(format!("{stem}.png")));
        assert_eq!(size, if scatter { SCATTER } else { CURVES }, "{stem}.png");
        assert!(colours > 1, "{stem}.png is blank");
        if scatter {
            // A rainbow over the archive's ranks, not a two-colour gradient.
            assert!(colours > 50, "{stem}.png has only {colours} colours");
        }
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}.svg");
        assert!(svg.trim_end().ends_with("</svg>"), "{stem}.svg");
    }
}

fn strings(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

/// The stems of the per-snapshot scatters of a run directory, coloured as `by` says (`""`:
/// by rank; `"-fitness"`): one per `archives/g<G>.csv`.
fn snapshot_stems(dir: &Path, latent: bool, by: &str) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir.join("archives")) else {
        return Vec::new();
    };
    let mut stems = Vec::new();
    for entry in entries {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if let Some(g) = name.strip_prefix('g').and_then(|n| n.strip_suffix(".csv")) {
            stems.push(format!("ground-truth{by}-g{g}"));
            if latent {
                stems.push(format!("latent{by}-g{g}"));
            }
        }
    }
    stems
}

#[test]
fn a_real_run_gets_every_figure() {
    let tmp = tempfile::tempdir().unwrap();
    for (variant, latent) in [("genotype", true), ("handcoded", false)] {
        let dir = tmp.path().join(variant);
        aurora_run(&dir, variant);
        let written = draw_run(&dir).unwrap();
        let mut stems = strings(&[
            "reference",
            "ground-truth-final",
            "size",
            "klc",
            "coverage",
            "diversity",
        ]);
        if latent {
            stems.push("latent-final".into());
        }
        stems.extend(snapshot_stems(&dir, latent, ""));
        check_figures(&dir, &written, &stems);
        // Drawing again replaces the figures.
        let again = draw_run(&dir).unwrap();
        check_figures(&dir, &again, &stems);
    }
}

#[test]
fn a_run_with_fitness_gets_its_fitness_figures() {
    let tmp = tempfile::tempdir().unwrap();
    for (variant, latent) in [("genotype", true), ("handcoded", false)] {
        let dir = tmp.path().join(variant);
        let d = dir.to_str().unwrap();
        run_ok(&[
            "run",
            "--task",
            "air-hockey",
            "--variant",
            variant,
            "--generations",
            "4",
            "--offspring",
            "64",
            "--set",
            "reference_grid=400",
            "--quiet",
            "--out",
            d,
        ]);
        let written = draw_run(&dir).unwrap();
        let mut stems = strings(&[
            "reference",
            "ground-truth-final",
            "ground-truth-fitness-final",
            "size",
            "klc",
            "coverage",
            "diversity",
            "fitness",
            "qd-score",
            "grid-qd-score",
        ]);
        if latent {
            stems.extend(strings(&["latent-final", "latent-fitness-final"]));
        }
        stems.extend(snapshot_stems(&dir, latent, ""));
        stems.extend(snapshot_stems(&dir, latent, "-fitness"));
        check_figures(&dir, &written, &stems);
    }
}

#[test]
fn resuming_a_complete_run_whose_figures_were_cut_short_draws_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cut");
    aurora_run(&dir, "genotype");
    let figures = dir.join("figures");
    let all: BTreeSet<PathBuf> = std::fs::read_dir(&figures)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    // As a SIGKILL while drawing leaves it: some figures, no index.
    std::fs::remove_file(figures.join("index.txt")).unwrap();
    std::fs::remove_file(figures.join("size.png")).unwrap();
    let out = run_ok(&["resume", dir.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("figures were missing and are drawn now"));
    let now: BTreeSet<PathBuf> = std::fs::read_dir(&figures)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(now, all);
    // With every figure in place, nothing more happens.
    let out = run_ok(&["resume", dir.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("nothing to resume"));
}

/// A metrics row: generation, size, klc_x, klc_y, klc_mean, coverage, seconds, rmse.
type Row = (u64, usize, f64, f64, f64, f64, f64, Option<f64>);

/// Writes `config.toml` and `metrics.csv` of a run; `rmse` appends that column (and a
/// column a later version might add) after the current header.
fn write_run(dir: &Path, config: &str, rows: &[Row], rmse: bool) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("config.toml"), config).unwrap();
    let mut csv = METRICS_HEADER.to_string();
    if rmse {
        csv.push_str(",rmse,later");
    }
    csv.push('\n');
    for &(g, size, kx, ky, km, cov, secs, r) in rows {
        csv.push_str(&format!(
            "{g},{size},0.01,{kx},{ky},{km},5,{cov},200,3,1,196,{secs}"
        ));
        if rmse {
            let r = r.map(|r| r.to_string()).unwrap_or_default();
            csv.push_str(&format!(",{r},x"));
        }
        csv.push('\n');
    }
    std::fs::write(dir.join("metrics.csv"), csv).unwrap();
}

/// An archive of `n` members spread over the ground-truth plane, with a 3-D descriptor.
fn archive_csv(n: usize) -> String {
    let mut csv = String::from("g0,g1,gt0,gt1,bd0,bd1,bd2,curiosity\n");
    for i in 0..n {
        let t = i as f64 / n as f64;
        let (gt0, gt1) = (t * 2.0 - 1.0, (t * 40.0).sin() * 0.9);
        csv.push_str(&format!(
            "{t},{t},{gt0},{gt1},{},{},0.5,0\n",
            t * 3.0,
            t * t
        ));
    }
    csv
}

#[test]
fn a_synthetic_encoder_run_gets_rmse_snapshot_and_loss_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let rows: Vec<Row> = (0..120)
        .map(|g| {
            let rmse = (g >= 2).then(|| 0.1 / (1.0 + g as f64));
            (g, 100 + 3 * g as usize, 0.5, 0.7, 0.6, 0.3, g as f64, rmse)
        })
        .collect();
    let config = "variant = \"incremental\"\nencoder = \"ae\"\nseed = 3\npreset = \"thesis\"\ngenerations = 120\n";
    write_run(dir, config, &rows, true);
    std::fs::write(dir.join("archive.csv"), archive_csv(400)).unwrap();
    std::fs::create_dir_all(dir.join("archives")).unwrap();
    std::fs::write(dir.join("archives/g0.csv"), archive_csv(100)).unwrap();
    std::fs::write(dir.join("archives/g50.csv"), archive_csv(250)).unwrap();
    // An interrupted atomic write is not a snapshot.
    std::fs::write(dir.join("archives/.g60.csv.tmp-1"), "partial").unwrap();
    let mut reference = String::from("gt0,gt1\n");
    for i in 0..30 {
        for j in 0..30 {
            reference.push_str(&format!(
                "{},{}\n",
                i as f64 / 15.0 - 1.0,
                j as f64 / 15.0 - 1.0
            ));
        }
    }
    std::fs::write(dir.join("reference.csv"), reference).unwrap();
    let mut log = String::from("epoch,split,train_loss,validation_loss,learning_rate\n");
    for e in 0..60 {
        let validation = if e % 2 == 0 {
            format!("{}", 0.6 / (1.0 + e as f64))
        } else {
            String::new()
        };
        log.push_str(&format!(
            "{e},0.2,{},{validation},0.001\n",
            0.5 / (1.0 + e as f64)
        ));
    }
    std::fs::write(dir.join("training-0.csv"), &log).unwrap();
    std::fs::write(dir.join("training-50.csv"), &log).unwrap();

    let written = draw_run(dir).unwrap();
    let stems = strings(&[
        "reference",
        "ground-truth-g0",
        "latent-g0",
        "ground-truth-g50",
        "latent-g50",
        "ground-truth-final",
        "latent-final",
        "size",
        "klc",
        "coverage",
        "rmse",
        "loss-g0",
        "loss-g50",
    ]);
    check_figures(dir, &written, &stems);
    let latent = std::fs::read_to_string(dir.join("figures/latent-final.svg")).unwrap();
    assert!(latent.contains("Encoded dimension 1") && latent.contains("Encoded dimension 2"));
    assert!(latent.contains("incremental (ae), seed 3, generation 119 (final)"));
    assert!(latent.contains("dimensions 1-2 of 3"));
    let truth = std::fs::read_to_string(dir.join("figures/ground-truth-g50.svg")).unwrap();
    assert!(truth.contains("X position at max height") && truth.contains("Max height achieved"));
    assert!(truth.contains("(normalised, [-1, 1])"));
    assert!(truth.contains("generation 50"));
    // Both scatters key their rank colouring, nearest the origin to farthest.
    for svg in [&truth, &latent] {
        assert!(
            svg.contains("nearest the origin")
                && svg.contains("50 % by distance")
                && svg.contains("farthest"),
            "the rank colours' key"
        );
    }
    let rmse = std::fs::read_to_string(dir.join("figures/rmse.svg")).unwrap();
    assert!(rmse.contains("mean of the last 50 generations"));
}

/// A run for the summary test: constant metrics except the final row's.
fn summary_run(
    dir: &Path,
    variant: &str,
    seed: u64,
    last: (usize, f64, f64, f64),
    rmse: Option<f64>,
) {
    let (size, klc, coverage, seconds) = last;
    let rows = [
        (0, 5, 1.0, 1.0, 1.0, 0.1, 0.5, Some(1.0)),
        (1, size, 0.0, 2.0 * klc, klc, coverage, seconds, rmse),
    ];
    let config = format!("variant = \"{variant}\"\nseed = {seed}\n");
    write_run(dir, &config, &rows, variant == "genotype");
    // A complete run: its archive is written.
    std::fs::write(dir.join("archive.csv"), archive_csv(3)).unwrap();
}

#[test]
fn runs_of_other_settings_are_never_pooled() {
    let tmp = tempfile::tempdir().unwrap();
    let rows = [
        (0, 5, 1.0, 1.0, 1.0, 0.1, 0.5, None),
        (1, 9, 0.0, 2.0, 1.0, 0.2, 1.0, None),
    ];
    let mut dirs = Vec::new();
    for (name, extra) in [
        ("a", ""),
        ("b", "preset = \"thesis-code\"\n"),
        ("c", "seed = 2\n"),
        ("d", "[training]\nepochs = 100\n"),
    ] {
        let dir = tmp.path().join(name);
        let seed = if extra.starts_with("seed") {
            ""
        } else {
            "seed = 1\n"
        };
        let config = format!("variant = \"handcoded\"\n{seed}{extra}");
        write_run(&dir, &config, &rows, false);
        std::fs::write(dir.join("archive.csv"), archive_csv(3)).unwrap();
        dirs.push(dir);
    }
    let out = tmp.path().join("comparison");
    let table = compare(&dirs, &out, false).unwrap();
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let rows: Vec<&str> = summary.lines().skip(1).collect();
    // a and c differ by their seed only: one group of two, the first, unlabelled. b's preset
    // (and the keys it sets) make a group, d's epoch cap another, each labelled with what
    // differs from the first; a setting without a comma needs no quotes.
    assert_eq!(rows.len(), 3, "{summary}");
    assert!(rows[0].starts_with("handcoded,,2,"), "{}", rows[0]);
    assert!(
        rows[1].starts_with("handcoded,,1,") && rows[1].contains("preset = \"\"thesis-code\"\""),
        "{}",
        rows[1]
    );
    // The quality-diversity columns after it are empty: these runs recorded none.
    let empty = ",".repeat(24);
    assert!(
        rows[2].ends_with(&format!(",training.epochs = 100{empty}")),
        "{}",
        rows[2]
    );
    assert!(table.contains("training.epochs = 100"), "{table}");
}

fn parse_summary(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

#[test]
fn summary_medians_and_quartiles_match_hand_computed_values() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    // Final sizes 10, 20, 40 → median 20, q1 15, q3 30 (linear interpolation: position
    // (n − 1)·q = 0.5 and 1.5). KLC 0.3, 0.1, 0.2 → 0.2 [0.15, 0.25]; coverage 0.5, 0.7, 0.6
    // → 0.6 [0.55, 0.65]; RMSE recorded in two runs, 0.4 and 0.2 → 0.3 [0.25, 0.35]; wall
    // times 3, 1, 2 → 2.
    let genotype = [
        ((10, 0.3, 0.5, 3.0), Some(0.4)),
        ((40, 0.1, 0.7, 1.0), None),
        ((20, 0.2, 0.6, 2.0), Some(0.2)),
    ];
    let mut dirs = Vec::new();
    for (seed, (last, rmse)) in genotype.into_iter().enumerate() {
        let dir = runs.join(format!("genotype-{seed}"));
        summary_run(&dir, "genotype", seed as u64, last, rmse);
        dirs.push(dir);
    }
    let handcoded = runs.join("handcoded");
    summary_run(&handcoded, "handcoded", 7, (8, 0.05, 0.9, 4.0), None);
    dirs.insert(1, handcoded);

    let out = tmp.path().join("comparison");
    let table = compare(&dirs, &out, false).unwrap();
    let summary = parse_summary(&std::fs::read_to_string(out.join("summary.csv")).unwrap());
    assert_eq!(
        summary[0].join(","),
        "variant,encoder,seeds,final_size_median,final_size_q1,final_size_q3,klc_mean_median,klc_mean_q1,klc_mean_q3,coverage_median,coverage_q1,coverage_q3,rmse_median,rmse_q1,rmse_q3,wall_seconds_median,settings,grid_coverage_median,grid_coverage_q1,grid_coverage_q3,entropy_median,entropy_q1,entropy_q3,uniformity_median,uniformity_q1,uniformity_q3,max_fitness_median,max_fitness_q1,max_fitness_q3,mean_fitness_median,mean_fitness_q1,mean_fitness_q3,qd_score_median,qd_score_q1,qd_score_q3,grid_mean_fitness_median,grid_mean_fitness_q1,grid_mean_fitness_q3,grid_qd_score_median,grid_qd_score_q1,grid_qd_score_q3"
    );
    assert_eq!(
        summary.len(),
        3,
        "one row per group, in order of first appearance"
    );
    let number = |row: &[String], i: usize| -> f64 { row[i].parse().unwrap() };
    let g = &summary[1];
    assert_eq!(&g[..3], ["genotype", "", "3"]);
    let expected = [
        20.0, 15.0, 30.0, 0.2, 0.15, 0.25, 0.6, 0.55, 0.65, 0.3, 0.25, 0.35, 2.0,
    ];
    for (i, want) in expected.into_iter().enumerate() {
        let got = number(g, i + 3);
        assert!(
            (got - want).abs() < 1e-12,
            "{}: {got} != {want}",
            summary[0][i + 3]
        );
    }
    let h = &summary[2];
    assert_eq!(&h[..3], ["handcoded", "", "1"]);
    assert_eq!((number(h, 3), number(h, 4), number(h, 5)), (8.0, 8.0, 8.0));
    assert_eq!(&h[12..15], ["", "", ""], "no RMSE recorded");
    assert_eq!(number(h, 15), 4.0);

    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3);
    for column in [
        "variant",
        "encoder",
        "seeds",
        "final size",
        "KLC mean",
        "coverage",
        "RMSE",
        "wall time",
    ] {
        assert!(
            lines[0].contains(column),
            "{column} missing from {}",
            lines[0]
        );
    }
    for cell in [
        "genotype",
        "20 [15, 30]",
        "0.2 [0.15, 0.25]",
        "0.6 [0.55, 0.65]",
        "0.3 [0.25, 0.35]",
        "2.0 s",
    ] {
        assert!(lines[1].contains(cell), "{cell} missing from {}", lines[1]);
    }
    assert!(lines[2].starts_with("handcoded") && lines[2].contains("8 [8, 8]"));

    let stems = [
        "size",
        "klc_x",
        "klc_y",
        "klc_mean",
        "coverage",
        "rmse",
        "klc_mean-ma50",
        "rmse-ma50",
    ];
    let mut expected: BTreeSet<String> = stems
        .iter()
        .flat_map(|s| [format!("{s}.png"), format!("{s}.svg")])
        .collect();
    expected.insert("summary.csv".into());
    let found: BTreeSet<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(found, expected);
    for stem in stems {
        let (size, colours) = png_info(&out.join(format!("{stem}.png")));
        assert_eq!(size, CURVES);
        assert!(colours > 1, "{stem}.png is blank");
    }
    let size = std::fs::read_to_string(out.join("size.svg")).unwrap();
    assert!(size.contains("genotype (median, IQR of 3 runs)") && size.contains("handcoded"));

    // Without any RMSE there is no RMSE figure, and its summary cells stay empty.
    let only = tmp.path().join("only-handcoded");
    compare(&dirs[1..2], &only, false).unwrap();
    assert!(!only.join("rmse.png").exists() && !only.join("rmse-ma50.png").exists());
    assert!(only.join("klc_mean-ma50.png").exists());
}

#[test]
fn bad_input_is_an_error_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let rows = [(0, 5, 1.0, 1.0, 1.0, 0.1, 0.5, None)];
    write_run(&dir, "variant = \"genotype\"\nseed = 1\n", &rows, false);
    std::fs::write(dir.join("archive.csv"), archive_csv(2)).unwrap();
    let metrics = dir.join("metrics.csv");
    let message = |e: anyhow::Error| format!("{e:#}");

    std::fs::remove_file(&metrics).unwrap();
    let e = message(draw_run(&dir).unwrap_err());
    assert!(
        e.contains(&format!("cannot read {}", metrics.display())),
        "{e}"
    );
    let e =
        message(compare(std::slice::from_ref(&dir), &tmp.path().join("out"), false).unwrap_err());
    assert!(e.contains(&metrics.display().to_string()), "{e}");

    let without_klc_mean = METRICS_HEADER.replace(",klc_mean", "");
    std::fs::write(
        &metrics,
        format!("{without_klc_mean}\n0,5,0.01,1,1,5,0.1,200,3,1,196,0.5\n"),
    )
    .unwrap();
    let e = draw_run(&dir).unwrap_err().to_string();
    assert_eq!(e, format!("{}: missing column klc_mean", metrics.display()));

    std::fs::write(
        &metrics,
        format!("{METRICS_HEADER}\n0,five,0.01,1,1,1,5,0.1,200,3,1,196,0.5\n"),
    )
    .unwrap();
    let e = draw_run(&dir).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}: line 2, column size: `five` is not a number",
            metrics.display()
        )
    );

    std::fs::write(&metrics, format!("{METRICS_HEADER}\n")).unwrap();
    let e = draw_run(&dir).unwrap_err().to_string();
    assert_eq!(e, format!("{}: no rows", metrics.display()));

    // Good metrics, but no reference or archive yet.
    write_run(&dir, "variant = \"genotype\"\nseed = 1\n", &rows, false);
    std::fs::remove_file(dir.join("archive.csv")).unwrap();
    let e = message(draw_run(&dir).unwrap_err());
    assert!(e.contains("reference.csv"), "{e}");
    std::fs::write(dir.join("reference.csv"), "gt0,gt1\n0,0\n").unwrap();
    std::fs::write(
        dir.join("archive.csv"),
        "g0,g1,gt0,gt1,curiosity\n0,0,0,0,0\n",
    )
    .unwrap();
    let e = message(draw_run(&dir).unwrap_err());
    assert_eq!(
        e,
        format!("{}: missing column bd0", dir.join("archive.csv").display())
    );

    std::fs::write(dir.join("config.toml"), "seed = 1\n").unwrap();
    let e = message(draw_run(&dir).unwrap_err());
    assert_eq!(
        e,
        format!("{}: missing key variant", dir.join("config.toml").display())
    );
    std::fs::remove_file(dir.join("config.toml")).unwrap();
    let e =
        message(compare(std::slice::from_ref(&dir), &tmp.path().join("out"), false).unwrap_err());
    assert!(
        e.contains(&format!(
            "cannot read {}",
            dir.join("config.toml").display()
        )),
        "{e}"
    );

    let e = compare(&[], &tmp.path().join("out"), false)
        .unwrap_err()
        .to_string();
    assert_eq!(e, "no run directories to compare");
}

#[test]
fn compare_refuses_duplicates_mixed_tasks_incomplete_runs_and_foreign_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let (a, b) = (runs.join("a"), runs.join("b"));
    summary_run(&a, "genotype", 1, (10, 0.3, 0.5, 3.0), None);
    summary_run(&b, "genotype", 2, (20, 0.2, 0.6, 2.0), None);
    let out = tmp.path().join("cmp");
    let refused = |dirs: &[PathBuf], out: &Path| {
        let e = compare(dirs, out, false).unwrap_err();
        assert!(
            e.downcast_ref::<aurora::plot::CompareError>().is_some(),
            "{e:#}"
        );
        format!("{e:#}")
    };
    // The same run twice, even spelled differently.
    let again = runs.join("b/../a");
    let e = refused(&[a.clone(), b.clone(), again], &out);
    assert!(e.contains("is given twice"), "{e}");
    // Runs of two tasks.
    let hockey = runs.join("hockey");
    summary_run(&hockey, "genotype", 3, (20, 0.2, 0.6, 2.0), None);
    let config = std::fs::read_to_string(hockey.join("config.toml")).unwrap();
    std::fs::write(
        hockey.join("config.toml"),
        format!("task = \"air-hockey\"\n{config}"),
    )
    .unwrap();
    let e = refused(&[a.clone(), hockey], &out);
    assert!(
        e.contains("different tasks") && e.contains("air-hockey"),
        "{e}"
    );
    // An incomplete run.
    let unfinished = runs.join("unfinished");
    summary_run(&unfinished, "genotype", 4, (20, 0.2, 0.6, 2.0), None);
    std::fs::remove_file(unfinished.join("archive.csv")).unwrap();
    let e = refused(&[a.clone(), unfinished], &out);
    assert!(e.contains("is not complete"), "{e}");
    // Never into a run directory.
    let e = refused(&[a.clone(), b.clone()], &a.join("cmp"));
    assert!(e.contains("inside the run directory"), "{e}");
    assert!(!a.join("cmp").exists());
    // An earlier comparison is replaced only when asked.
    compare(&[a.clone(), b.clone()], &out, false).unwrap();
    let e = refused(&[a.clone(), b.clone()], &out);
    assert!(e.contains("already holds a comparison"), "{e}");
    compare(&[a.clone(), b.clone()], &out, true).unwrap();
    assert!(std::fs::read_to_string(out.join("summary.csv"))
        .unwrap()
        .starts_with("variant,"));
    // Files no comparison wrote are never replaced, even when asked: a summary.csv of the
    // user's, or a figure's name in a folder without a comparison's summary.
    std::fs::write(out.join("summary.csv"), "mine").unwrap();
    let mine = tmp.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("size.png"), "my figure").unwrap();
    for (folder, file, text) in [
        (&out, "summary.csv", "mine"),
        (&mine, "size.png", "my figure"),
    ] {
        for replace in [false, true] {
            let e = compare(&[a.clone(), b.clone()], folder, replace).unwrap_err();
            assert!(
                format!("{e:#}").contains("which no comparison wrote"),
                "{e:#}"
            );
            assert_eq!(std::fs::read_to_string(folder.join(file)).unwrap(), text);
        }
    }
    // Nor is a file taken for a folder.
    let e = refused(&[a, b], &mine.join("size.png"));
    assert!(e.contains("is a file, not a folder"), "{e}");
}
