//! The two encoder analyses (`aurora::plot::analyse`) on a small learned run made with the
//! binary, checked against what the run directory says independently: the grid's live
//! throws, the final model's codes, the archive's descriptors and its nearest-neighbour
//! spacing worked out by brute force.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

mod common;
use common::{png_colours, run_ok};
use std::sync::{Mutex, OnceLock};

use aurora::encoder::model::Model;
use aurora::experiment::config::Config;
use aurora::plot::analyse::{latent_fill, shuffle_test, BoundingBox};
use aurora::task::genotype_grid_2d;
use aurora::UsageError;

fn aurora_run(dir: &Path, args: &[&str]) {
    if dir.exists() {
        std::fs::remove_dir_all(dir).unwrap();
    }
    let mut all = vec!["run"];
    all.extend(args);
    all.extend(["--out", dir.to_str().unwrap(), "-q"]);
    run_ok(&all);
}

/// An incremental run of 12 generations, retrained after generation 6, made once for all
/// tests of this file.
fn learned_run() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("analyse-incremental");
        aurora_run(
            &dir,
            &[
                "--variant",
                "incremental",
                "--generations",
                "12",
                "--epochs",
                "5",
                "--set",
                "retrain_after=[6]",
            ],
        );
        dir
    })
}

/// Held by the tests that write the learned run's shuffle figure and `shuffle.csv`, so one
/// does not overwrite them while another reads them back.
static SHUFFLE_FILES: Mutex<()> = Mutex::new(());

fn config(dir: &Path) -> Config {
    Config::parse(&std::fs::read_to_string(dir.join("config.toml")).unwrap()).unwrap()
}

/// `archive.csv` as (genes, descriptor) per member.
fn archive(dir: &Path) -> Vec<([f64; 2], [f64; 2])> {
    let text = std::fs::read_to_string(dir.join("archive.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "g0,g1,gt0,gt1,bd0,bd1,curiosity",
        "the archive.csv layout this test reads"
    );
    lines
        .map(|line| {
            let v: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
            ([v[0], v[1]], [v[4], v[5]])
        })
        .collect()
}

/// The sensory data of the live throws of the task's `per_gene` × `per_gene` genotype grid.
fn live_grid_throws(dir: &Path, per_gene: usize) -> Vec<Vec<f64>> {
    let config = config(dir);
    let task = config.task();
    genotype_grid_2d(task.gene_bounds(), per_gene)
        .iter()
        .filter_map(|g| task.evaluate(g))
        .map(|e| e.sensory)
        .collect()
}

/// The codes of `trajectories` by the learned run's final model (generation 6).
fn final_codes(dir: &Path, trajectories: &[Vec<f64>]) -> Vec<[f64; 2]> {
    let model = Model::load(&dir.join("model-6.json")).unwrap();
    trajectories
        .iter()
        .map(|t| {
            let c = model.describe(t);
            [c[0], c[1]]
        })
        .collect()
}

/// `figures` is exactly `dir/figures/<stem>.{png,svg}`, a 900 × 800 PNG holding each of
/// `colours` and an SVG document.
fn check_figure(dir: &Path, figures: &[PathBuf], stem: &str, colours: &[[u8; 3]]) {
    let png = dir.join("figures").join(format!("{stem}.png"));
    let svg = dir.join("figures").join(format!("{stem}.svg"));
    assert_eq!(figures, [png.clone(), svg.clone()]);
    let (size, found) = png_colours(&png);
    assert_eq!(size, (900, 800));
    assert!(found.len() > 20, "{stem}.png has {} colours", found.len());
    for c in colours {
        assert!(found.contains(c), "{stem}.png has no pixel of colour {c:?}");
    }
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
}

#[test]
fn latent_fill_covers_part_of_the_grid_codes_box() {
    let dir = learned_run();
    let fill = latent_fill(dir, 30).unwrap();

    // The live throws of the 30 × 30 grid, counted here from the task.
    let live = live_grid_throws(dir, 30);
    assert_eq!(fill.genotypes, 900);
    assert_eq!(
        (fill.grid_points, fill.dead),
        (live.len(), 900 - live.len())
    );
    assert!(live.len() > 100, "only {} live throws", live.len());

    // The final encoder is the one retrained after generation 6, and the box is that of its
    // codes of the grid.
    assert!(dir.join("model-0.json").is_file() && dir.join("model-6.json").is_file());
    assert_eq!(fill.model_generation, 6);
    let codes = final_codes(dir, &live);
    let min = |k: usize| codes.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min);
    let max = |k: usize| codes.iter().map(|c| c[k]).fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(
        fill.grid_cover.bounding_box,
        BoundingBox {
            min: [min(0), min(1)],
            max: [max(0), max(1)]
        }
    );
    assert!(max(0) > min(0) && max(1) > min(1), "the codes span a box");

    let cover = fill.grid_cover;
    assert_eq!(cover.cells_per_axis, 30);
    // At least the cells of the box's extreme points, at most one per live throw.
    assert!((2..=live.len().min(900)).contains(&cover.covered), "{fill}");
    assert_eq!(cover.fraction(), cover.covered as f64 / 900.0);
    assert!(cover.fraction() > 0.0 && cover.fraction() <= 1.0);
    let members = archive(dir);
    assert_eq!(fill.archive_size, members.len());
    assert!(fill.archive_cover.covered <= members.len().min(900));
    assert_eq!(fill.archive_cover.bounding_box, cover.bounding_box);

    assert_eq!(
        fill.to_string(),
        format!(
            "latent fill: {} grid points cover {:.3} of the latent bounding box ({} of 900 cells)",
            live.len(),
            cover.fraction(),
            cover.covered
        )
    );
    // Grid codes in cyan, archive members in near-black.
    check_figure(
        dir,
        &fill.figures,
        "latent-fill",
        &[[23, 190, 207], [40, 40, 40]],
    );
}

#[test]
fn shuffle_test_compares_with_the_archive_spacing() {
    let dir = learned_run();
    let members = archive(dir);
    assert!(members.len() > 20, "archive of {} members", members.len());
    let _files = SHUFFLE_FILES.lock().unwrap();
    let test = shuffle_test(dir, 20, 7, Some(30)).unwrap();
    assert_eq!((test.pairs.len(), test.archive_size), (20, members.len()));
    assert_eq!(test.model_generation, 6);
    let drawn: HashSet<usize> = test.pairs.iter().map(|p| p.member).collect();
    assert_eq!(drawn.len(), 20, "members drawn without replacement");

    // The true trajectory's descriptor is the member's archive descriptor: the final
    // encoder described the archive.
    for pair in &test.pairs {
        let (_, bd) = members[pair.member];
        for (d, b) in pair.true_descriptor.into_iter().zip(bd) {
            assert!(
                (d - b).abs() <= 1e-12 * b.abs().max(1.0),
                "member {}: {d} vs {b}",
                pair.member
            );
        }
        assert!(pair.distance().is_finite());
    }

    // Nearest-neighbour spacing of the archive by brute force, median as numpy's.
    let bd: Vec<[f64; 2]> = members.iter().map(|m| m.1).collect();
    let mut nearest: Vec<f64> = (0..bd.len())
        .map(|i| {
            (0..bd.len())
                .filter(|&j| j != i)
                .map(|j| (bd[i][0] - bd[j][0]).hypot(bd[i][1] - bd[j][1]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    nearest.sort_by(f64::total_cmp);
    let n = nearest.len();
    let median = if n % 2 == 1 {
        nearest[n / 2]
    } else {
        (nearest[n / 2 - 1] + nearest[n / 2]) / 2.0
    };
    assert!((test.neighbour_distance - median).abs() <= 1e-12 * median);
    assert!(test.neighbour_distance > 0.0);

    let mut distances: Vec<f64> = test.pairs.iter().map(|p| p.distance()).collect();
    distances.sort_by(f64::total_cmp);
    assert_eq!(test.median_distance, (distances[9] + distances[10]) / 2.0);
    assert!(test.median_distance > 0.0, "{test}");
    assert_eq!(test.ratio, test.median_distance / test.neighbour_distance);
    assert!(test.ratio.is_finite() && test.ratio > 0.0);
    assert_eq!(test.closest_distance(), distances[0]);
    let line = test.to_string();
    assert!(
        line.starts_with("shuffle test: median distance between true and shuffled descriptors ")
            && line.contains(" (20 controllers; the closest pair "),
        "{line}"
    );

    // Where the copies land: the grid's codes worked out here, distances by brute force.
    let grid = final_codes(dir, &live_grid_throws(dir, 30));
    assert_eq!(test.grid_points, Some(grid.len()));
    let bd: Vec<[f64; 2]> = members.iter().map(|m| m.1).collect();
    let nearest = |points: &[[f64; 2]], p: [f64; 2]| {
        points
            .iter()
            .map(|q| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(f64::INFINITY, f64::min)
    };
    let (lo, hi) = (
        [0, 1].map(|k| grid.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min)),
        [0, 1].map(|k| grid.iter().map(|c| c[k]).fold(f64::NEG_INFINITY, f64::max)),
    );
    assert_eq!(test.landings.len(), 80);
    let spacing = test.neighbour_distance;
    for landing in &test.landings {
        let p = landing.descriptor;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        assert!(
            close(landing.to_archive, nearest(&bd, p) / spacing),
            "{landing:?}"
        );
        assert!(
            close(landing.to_grid.unwrap(), nearest(&grid, p) / spacing),
            "{landing:?}"
        );
        let inside = (0..2).all(|k| lo[k] <= p[k] && p[k] <= hi[k]);
        assert_eq!(landing.in_grid_box, Some(inside), "{landing:?}");
    }
    let csv = std::fs::read_to_string(dir.join("figures").join("shuffle.csv")).unwrap();
    assert_eq!(csv, test.landings_csv());
    assert_eq!(csv.lines().count(), 81);
    let figure = test.figures.split_last().unwrap();
    assert_eq!(figure.0, &dir.join("figures").join("shuffle.csv"));
    check_figure(dir, figure.1, "shuffle", &[[200, 200, 200]]);

    // The seed decides the controllers and the shuffles.
    let other = shuffle_test(dir, 20, 8, None).unwrap();
    assert_ne!(other.pairs, test.pairs);
    // More samples than members: every member once.
    let all = shuffle_test(dir, members.len() + 5, 1, None).unwrap();
    let every: HashSet<usize> = all.pairs.iter().map(|p| p.member).collect();
    assert_eq!(every, (0..members.len()).collect());
    // Last, so the figure left behind is the one checked above.
    let again = shuffle_test(dir, 20, 7, Some(30)).unwrap();
    assert_eq!(again.pairs, test.pairs);
    assert_eq!(again.landings, test.landings);
}

#[test]
fn runs_without_an_encoder_are_refused() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("analyse-handcoded");
    aurora_run(&dir, &["--variant", "handcoded", "--generations", "2"]);
    let e = latent_fill(&dir, 30).unwrap_err();
    assert!(e.downcast_ref::<UsageError>().is_some(), "{e:#}");
    assert_eq!(
        e.to_string(),
        format!(
            "latent-fill needs a learned variant (incremental or pretrained); {} is handcoded",
            dir.display()
        )
    );
    let e = shuffle_test(&dir, 20, 0, None).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "shuffle needs a learned variant (incremental or pretrained); {} is handcoded",
            dir.display()
        )
    );
    assert!(!dir.join("figures").join("latent-fill.png").exists());
    // A grid that cannot fit in memory is refused before it is made.
    let e = latent_fill(learned_run(), 10_000_000).unwrap_err();
    assert!(e.downcast_ref::<UsageError>().is_some(), "{e:#}");
    assert!(e.to_string().contains("set by --per-gene"), "{e:#}");
}

/// The property the thesis looked for in its LSTM (Figures 4.12, 4.15): after a short
/// training, `lstm` moves a time-shuffled trajectory's descriptor farther from the true
/// one than the gap between neighbouring archive members. Two seeds, so one lucky run
/// does not carry it.
#[test]
fn a_trained_lstm_separates_shuffled_trajectories() {
    for seed in ["1", "2"] {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("analyse-lstm-{seed}"));
        aurora_run(
            &dir,
            &[
                "--variant",
                "incremental",
                "--encoder",
                "lstm",
                "--seed",
                seed,
                "--generations",
                "30",
                "--epochs",
                "10",
                "--set",
                "retrain_after=[15]",
                "--set",
                "network.hidden=32",
            ],
        );
        let test = shuffle_test(&dir, 20, 7, None).unwrap();
        assert_eq!(test.model_generation, 15);
        assert!(
            test.neighbour_distance > 0.0 && test.ratio > 1.0,
            "seed {seed}: shuffled descriptors {} apart, archive spacing {} (ratio {})",
            test.median_distance,
            test.neighbour_distance,
            test.ratio
        );
    }
}

/// `analyse density` and `analyse donut` on the learned run, against brute force over its
/// `archive.csv`: the empty disc's radius is the smallest distance from the codes' centroid
/// and its extent the largest, and rho lies in [-1, 1].
#[test]
fn density_and_donut_read_the_archive() {
    use aurora::plot::structure::{density_of_run, donut_of_run};
    let dir = learned_run();
    let members = archive(dir);
    let codes: Vec<[f64; 2]> = members.iter().map(|m| m.1).collect();
    let n = codes.len() as f64;
    let c = [
        codes.iter().map(|p| p[0]).sum::<f64>() / n,
        codes.iter().map(|p| p[1]).sum::<f64>() / n,
    ];
    let d: Vec<f64> = codes
        .iter()
        .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
        .collect();
    // The donut runs the shuffle test, which writes its files.
    let _files = SHUFFLE_FILES.lock().unwrap();
    let donut = donut_of_run(dir, 5, 1).unwrap();
    assert_eq!(
        donut.centre.radius,
        d.iter().cloned().fold(f64::INFINITY, f64::min)
    );
    assert_eq!(donut.centre.extent, d.iter().cloned().fold(0.0, f64::max));
    assert_eq!(donut.shuffled, 5);
    assert!(donut.shuffled_inside <= 5);
    let density = density_of_run(dir).unwrap();
    assert_eq!(density.members, members.len());
    assert!((-1.0..=1.0).contains(&density.rho), "{density}");
    // From the binary: one line each.
    for what in ["density", "donut"] {
        let out = run_ok(&["analyse", what, dir.to_str().unwrap()]);
        let text = String::from_utf8(out.stdout).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
    }
    // The shuffle test's report: its line and one per version (the recorded one only with
    // the grid).
    let dir = dir.to_str().unwrap();
    for (per_gene, lines) in [("20", 5), ("0", 4)] {
        let out = run_ok(&[
            "analyse",
            "shuffle",
            dir,
            "--samples",
            "4",
            "--per-gene",
            per_gene,
        ]);
        let text = String::from_utf8(out.stdout).unwrap();
        assert_eq!(text.lines().count(), lines, "{text}");
        assert!(
            text.contains("\n  jittered: median distance, in spacings, "),
            "{text}"
        );
    }
    let out = common::command(&["analyse", "shuffle", dir, "--per-gene", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8(out.stderr).unwrap();
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(
        e.contains("at least 2 points per gene (got 1); --per-gene 0 leaves the grid out"),
        "{e}"
    );
}
