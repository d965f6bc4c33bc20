//! Fitness through the binary (spec section 16): air-hockey records −energy in `archive.csv`
//! and the quality-diversity metrics in `metrics.csv`, each checked here against a
//! computation of our own from `archive.csv`; `use_fitness` changes the search; a task
//! without fitness gains only the diversity columns.

use std::path::Path;

mod common;
use common::{read, run_ok};

/// A short air-hockey run with a small reference, plus `extra` arguments.
fn hockey(dir: &Path, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--task",
        "air-hockey",
        "--generations",
        "6",
        "--offspring",
        "64",
        "--set",
        "reference_grid=400",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ];
    args.extend(extra);
    run_ok(&args);
}

/// A CSV file as its header and rows of numbers (an empty cell is NaN).
fn table(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|c| {
                    if c.is_empty() {
                        f64::NAN
                    } else {
                        c.parse().unwrap()
                    }
                })
                .collect()
        })
        .collect();
    (header, rows)
}

/// A CSV file as its header and rows of cells.
fn table_text(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let split = |l: &str| l.split(',').map(String::from).collect::<Vec<_>>();
    let header = split(lines.next().unwrap());
    (header, lines.map(split).collect())
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

/// The cell of `v` in `[lo, hi]` cut into `n`: ⌊(v − lo)/(hi − lo)·n⌋, the top edge in the
/// last cell.
fn cell(v: f64, lo: f64, hi: f64, n: usize) -> Option<usize> {
    (lo..=hi)
        .contains(&v)
        .then(|| (((v - lo) / (hi - lo) * n as f64).floor() as usize).min(n - 1))
}

/// Counts and best fitness per cell of an n × n grid over [-1, 1]².
fn grid(points: &[([f64; 2], f64)], n: usize) -> Vec<(u64, f64)> {
    let mut cells = vec![(0u64, f64::NEG_INFINITY); n * n];
    for (p, f) in points {
        if let (Some(i), Some(j)) = (cell(p[0], -1.0, 1.0, n), cell(p[1], -1.0, 1.0, n)) {
            let c = &mut cells[i * n + j];
            c.0 += 1;
            c.1 = c.1.max(*f);
        }
    }
    cells
}

/// Entropy over ln 100 and 1 − Jensen–Shannon distance to uniform-over-occupied, 10 × 10.
fn entropy_and_uniformity(points: &[([f64; 2], f64)]) -> (f64, f64) {
    let cells = grid(points, 10);
    let total: u64 = cells.iter().map(|c| c.0).sum();
    let p: Vec<f64> = cells
        .iter()
        .filter(|c| c.0 > 0)
        .map(|c| c.0 as f64 / total as f64)
        .collect();
    let entropy = -p.iter().map(|p| p * p.ln()).sum::<f64>() / 100f64.ln();
    let u = 1.0 / p.len() as f64;
    let (mut kl_p, mut kl_u) = (0.0, 0.0);
    for &q in &p {
        let m = (q + u) / 2.0;
        kl_p += q * (q / m).ln();
        kl_u += u * (u / m).ln();
    }
    (entropy, 1.0 - ((kl_p + kl_u) / 2.0).sqrt())
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: {a} (metrics.csv) vs {b} (computed)"
    );
}

#[test]
fn air_hockey_records_its_fitness_and_the_qd_metrics() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    hockey(&dir, &["--set", "metrics.grid=12"]);
    let (header, members) = table(&read(&dir, "archive.csv"));
    assert_eq!(header.last().unwrap(), "fitness");
    let (gx, fit) = (column(&header, "gt0"), column(&header, "fitness"));
    let points: Vec<([f64; 2], f64)> = members
        .iter()
        .map(|m| ([m[gx], m[gx + 1]], m[fit]))
        .collect();
    // f_min from the motor gains k = 20, c = 9: −2·4 joints·2 phases·k/(2c)·π².
    let f_min = -16.0 * 20.0 / 18.0 * std::f64::consts::PI.powi(2);
    assert!(points.iter().all(|(_, f)| (f_min..=0.0).contains(f)));
    let (mh, rows) = table(&read(&dir, "metrics.csv"));
    let tail = [
        "grid_coverage",
        "entropy",
        "uniformity",
        "max_fitness",
        "mean_fitness",
        "qd_score",
        "grid_mean_fitness",
        "grid_qd_score",
        "grid_qd_score_norm",
    ];
    assert_eq!(mh[16..], tail.map(String::from));
    let last = rows.last().unwrap();
    let at = |name: &str| last[column(&mh, name)];
    assert_eq!(at("size") as usize, points.len());
    let fs: Vec<f64> = points.iter().map(|(_, f)| *f).collect();
    let max = fs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    close(at("max_fitness"), max, "max_fitness");
    close(
        at("mean_fitness"),
        fs.iter().sum::<f64>() / fs.len() as f64,
        "mean_fitness",
    );
    close(
        at("qd_score"),
        fs.iter().map(|f| f - f_min).sum(),
        "qd_score",
    );
    let cells = grid(&points, 12);
    let occupied: Vec<f64> = cells.iter().filter(|c| c.0 > 0).map(|c| c.1).collect();
    close(
        at("grid_coverage"),
        occupied.len() as f64 / 144.0,
        "grid_coverage",
    );
    let mean = occupied.iter().sum::<f64>() / occupied.len() as f64;
    close(at("grid_mean_fitness"), mean, "grid_mean_fitness");
    let qd: f64 = occupied.iter().map(|f| f - f_min).sum();
    close(at("grid_qd_score"), qd, "grid_qd_score");
    close(
        at("grid_qd_score_norm"),
        qd / (144.0 * -f_min),
        "grid_qd_score_norm",
    );
    let (entropy, uniformity) = entropy_and_uniformity(&points);
    close(at("entropy"), entropy, "entropy");
    close(at("uniformity"), uniformity, "uniformity");
    // Snapshots carry the fitness too.
    let snapshot = read(&dir.join("archives"), "g0.csv");
    assert!(snapshot.lines().next().unwrap().ends_with(",fitness"));
}

#[test]
fn use_fitness_changes_the_search_and_a_task_without_fitness_gains_only_diversity() {
    let t = tempfile::tempdir().unwrap();
    let (off, on) = (t.path().join("off"), t.path().join("on"));
    hockey(&off, &[]);
    hockey(&on, &["--use-fitness"]);
    assert!(read(&on, "config.toml").contains("use_fitness = true"));
    assert!(read(&off, "config.toml").contains("use_fitness = false"));
    let members = |d: &Path| read(d, "archive.csv");
    assert_ne!(members(&off), members(&on));
    // Keeping the fitter of two close members raises the archive's mean fitness.
    let mean = |d: &Path| {
        let (h, rows) = table(&read(d, "metrics.csv"));
        rows.last().unwrap()[column(&h, "mean_fitness")]
    };
    assert!(mean(&on) > mean(&off), "{} vs {}", mean(&on), mean(&off));
    // compare gives the fitness metrics: one run a line, its final values as the median.
    let cmp = t.path().join("cmp");
    let args = [
        "compare",
        off.to_str().unwrap(),
        on.to_str().unwrap(),
        "--out",
    ];
    let out = run_ok(&[&args[..], &[cmp.to_str().unwrap()]].concat());
    assert!(String::from_utf8_lossy(&out.stdout).contains("grid mean fitness"));
    let (sh, lines) = table_text(&read(&cmp, "summary.csv"));
    for (line, dir) in lines.iter().zip([&off, &on]) {
        let (mh, rows) = table(&read(dir, "metrics.csv"));
        for name in ["qd_score", "grid_mean_fitness", "max_fitness", "uniformity"] {
            let cell = &line[column(&sh, &format!("{name}_median"))];
            let expected = rows.last().unwrap()[column(&mh, name)];
            assert_eq!(cell.parse::<f64>().unwrap(), expected, "{name}");
        }
    }

    // The ballistic task: no fitness column, diversity columns against our computation.
    let ball = t.path().join("ball");
    run_ok(&[
        "run",
        "--generations",
        "20",
        "-q",
        "--out",
        ball.to_str().unwrap(),
    ]);
    let (header, members) = table(&read(&ball, "archive.csv"));
    assert_eq!(header.join(","), "g0,g1,gt0,gt1,bd0,bd1,curiosity");
    let (mh, rows) = table(&read(&ball, "metrics.csv"));
    assert_eq!(mh.last().unwrap(), "uniformity");
    let points: Vec<([f64; 2], f64)> = members.iter().map(|m| ([m[2], m[3]], 0.0)).collect();
    let last = rows.last().unwrap();
    let cells = grid(&points, 30);
    let occupied = cells.iter().filter(|c| c.0 > 0).count();
    close(
        last[column(&mh, "grid_coverage")],
        occupied as f64 / 900.0,
        "grid_coverage",
    );
    let (entropy, uniformity) = entropy_and_uniformity(&points);
    close(last[column(&mh, "entropy")], entropy, "entropy");
    close(last[column(&mh, "uniformity")], uniformity, "uniformity");
}

#[test]
fn fitness_settings_the_task_cannot_serve_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("x");
    let refused = |args: &[&str], says: &str| {
        let mut all = vec!["run", "-q", "--out", out.to_str().unwrap()];
        all.extend(args);
        let o = common::command(&all).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(says) && err.lines().count() == 1, "{err}");
        assert!(!out.exists());
    };
    refused(
        &["--use-fitness"],
        "use_fitness needs a task with a fitness",
    );
    refused(&["--selector", "surprise"], "needs a learned variant");
    refused(
        &["--set", "metrics.grid=0"],
        "metrics.grid must be between 1 and 1000",
    );
    refused(
        &["--set", "metrics.cells=3"],
        "unknown setting `metrics.cells`",
    );
}
