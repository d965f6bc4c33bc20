//! `scripts/results.py`, the results page's numbers, checked against aurora's own: its
//! medians and quartiles against `aurora compare`'s summary, its dead-throw share against
//! the task's own verdict on each member's genes, its encoder analyses' cells against the
//! medians and quartiles of `aurora analyse`'s own reports; and the hand-made maze tables
//! of the page and the README against the metrics files committed beside them.

mod common;

use std::path::Path;
use std::process::Command;

use aurora::descriptor::Variant;
use aurora::experiment::config::{Config, Preset};
use aurora::task::Task;
use common::{read, run_ok};

/// The cells of the row of `group` in the script's `numbers.md`.
fn row(numbers: &str, group: &str) -> Vec<String> {
    let line = numbers
        .lines()
        .find(|l| l.starts_with(&format!("| {group} |")))
        .unwrap_or_else(|| panic!("no row {group} in:\n{numbers}"));
    line.trim_matches('|')
        .split(" | ")
        .map(|c| c.trim().to_string())
        .collect()
}

/// Members of a run's final archive that are dead throws, by the `thesis` task, which
/// refuses to evaluate them.
fn dead_share(dir: &Path) -> f64 {
    let task = Config::preset(Preset::Thesis, Variant::Handcoded).ballistic;
    let archive = read(dir, "archive.csv");
    let members: Vec<[f64; 2]> = archive
        .lines()
        .skip(1)
        .map(|l| {
            let mut v = l.split(',').map(|x| x.parse::<f64>().unwrap());
            [v.next().unwrap(), v.next().unwrap()]
        })
        .collect();
    let dead = members
        .iter()
        .filter(|g| task.evaluate(&g[..]).is_none())
        .count();
    dead as f64 / members.len() as f64
}

/// Numpy's linear quantile (Hyndman and Fan's type 7) of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// "median [q1, q3]" of `values` with `digits` decimals, as the page writes a cell.
fn cell(mut values: Vec<f64>, digits: usize) -> String {
    values.sort_by(f64::total_cmp);
    let q = |p| quantile(&values, p);
    format!(
        "{:.digits$} [{:.digits$}, {:.digits$}]",
        q(0.5),
        q(0.25),
        q(0.75)
    )
}

/// The number after `before` in `text`, up to the next space, comma or semicolon.
fn after(text: &str, before: &str) -> f64 {
    let at = text
        .find(before)
        .unwrap_or_else(|| panic!("no {before:?} in {text}"));
    let rest = &text[at + before.len()..];
    let end = rest.find([' ', ',', ';']).unwrap_or(rest.len());
    rest[..end].parse().unwrap()
}

/// The number just before `after` in `text`.
fn before(text: &str, after: &str) -> f64 {
    let end = text
        .find(after)
        .unwrap_or_else(|| panic!("no {after:?} in {text}"));
    let start = text[..end].rfind(' ').map_or(0, |i| i + 1);
    text[start..end].parse().unwrap()
}

/// The `k` of "`k` of `n` `what`" in `text`, over `n`.
fn share(text: &str, what: &str) -> f64 {
    let end = text
        .find(what)
        .unwrap_or_else(|| panic!("no {what:?} in {text}"));
    let words: Vec<&str> = text[..end].split_whitespace().rev().take(3).collect();
    let (k, n): (f64, f64) = (words[2].parse().unwrap(), words[0].parse().unwrap());
    k / n
}

/// The line of `report` that starts with `start` (after its indent).
fn line<'r>(report: &'r str, start: &str) -> &'r str {
    report
        .lines()
        .find(|l| l.trim_start().starts_with(start))
        .unwrap_or_else(|| panic!("no line {start:?} in {report}"))
}

/// The encoder analyses' cells of the incremental group: the median and quartiles of what
/// `aurora analyse` itself answers on each run, read and summarised here.
fn analyses_agree_with_aurora(numbers: &str, dirs: &[std::path::PathBuf]) {
    let header = row(numbers, "group");
    let cells = row(numbers, "thesis-code/variant=incremental");
    let at = |name: &str| {
        let i = header.iter().position(|h| h == name);
        &cells[i.unwrap_or_else(|| panic!("no column {name}"))]
    };
    let report = |kind: &str, dir: &Path| {
        let mut args = vec!["analyse", kind, dir.to_str().unwrap()];
        if kind != "density" {
            args.extend(["--samples", "20", "--seed", "0"]);
        }
        String::from_utf8(run_ok(&args).stdout).unwrap()
    };
    let of = |kind: &str, value: &dyn Fn(&str) -> f64| -> Vec<f64> {
        dirs.iter().map(|d| value(&report(kind, d))).collect()
    };
    let density = of("density", &|r| after(r, "Spearman rho "));
    assert_eq!(at("density ρ"), &cell(density, 3), "{numbers}");
    let hole = of("donut", &|r| before(r, " of their extent"));
    assert_eq!(at("hole / extent"), &cell(hole, 3));
    let spacing = of("donut", &|r| before(r, " x the archive's"));
    assert_eq!(at("hole / spacing"), &cell(spacing, 1));
    let in_hole = of("donut", &|r| {
        share(r, "time-shuffled copies land inside it")
    });
    assert_eq!(at("shuffled in hole"), &cell(in_hole, 2));
    let shuffled = |r: &str| line(r, "shuffled:").to_string();
    let to_grid = of("shuffle", &|r| {
        after(&shuffled(r), "latent-fill grid codes ")
    });
    assert_eq!(at("shuffled to grid"), &cell(to_grid, 1));
    let to_archive = of("shuffle", &|r| {
        after(&shuffled(r), "nearest archive member ")
    });
    assert_eq!(at("shuffled to archive"), &cell(to_archive, 1));
    let in_box = of("shuffle", &|r| share(&shuffled(r), "inside the grid's box"));
    assert_eq!(at("shuffled in box"), &cell(in_box, 2));
    let copy = |r: &str, c: &str| after(line(r, c), "to the recorded descriptor ");
    let reversed = of("shuffle", &|r| copy(r, "reversed:"));
    assert_eq!(at("reversed ratio"), &cell(reversed, 1));
    let jittered = of("shuffle", &|r| copy(r, "jittered:"));
    assert_eq!(at("jittered ratio"), &cell(jittered, 2));
}

#[test]
fn the_results_script_agrees_with_compare_and_with_the_task() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("root");
    // Three seeds of `thesis-code` genotype (dead throws kept, so the share is not zero).
    let mut dirs = Vec::new();
    for seed in ["1", "2", "3"] {
        let dir = root.join(format!("thesis-code/runs/variant=genotype_seed={seed}"));
        let d = dir.to_str().unwrap();
        run_ok(&[
            "run",
            "--preset",
            "thesis-code",
            "--variant",
            "genotype",
            "--seed",
            seed,
            "--generations",
            "60",
            "--out",
            d,
            "--quiet",
        ]);
        dirs.push(dir);
    }
    // Three short incremental `ae` runs, for the encoder analyses' columns.
    let mut learned = Vec::new();
    for seed in ["1", "2", "3"] {
        let dir = root.join(format!("thesis-code/runs/variant=incremental_seed={seed}"));
        run_ok(&[
            "run",
            "--preset",
            "thesis-code",
            "--variant",
            "incremental",
            "--epochs",
            "20",
            "--seed",
            seed,
            "--generations",
            "60",
            "--out",
            dir.to_str().unwrap(),
            "--quiet",
        ]);
        learned.push(dir);
    }
    let out = tmp.path().join("page");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/results.py");
    let status = Command::new("python3")
        .arg(&script)
        .arg(&root)
        .args(["--aurora", env!("CARGO_BIN_EXE_aurora"), "--out"])
        .arg(&out)
        .env(
            "AURORA_CACHE_DIR",
            Path::new(env!("CARGO_TARGET_TMPDIR")).join("aurora-cache"),
        )
        .status()
        .expect("python3 runs (the results script needs Python 3)");
    assert!(status.success(), "scripts/results.py failed");
    let numbers = read(&out, "numbers.md");
    let cells = row(&numbers, "thesis-code/variant=genotype");
    assert_eq!(cells[1], "3");

    // Final size: the same median and quartiles as compare's summary, which the plot tests
    // check against hand-computed values.
    let compared = tmp.path().join("compared");
    let mut args = vec!["compare".to_string()];
    args.extend(dirs.iter().map(|d| d.to_str().unwrap().to_string()));
    args.extend(["--out".to_string(), compared.to_str().unwrap().to_string()]);
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let summary = read(&compared, "summary.csv");
    let values: Vec<&str> = summary.lines().nth(1).unwrap().split(',').collect();
    let size = |i: usize| values[i].parse::<f64>().unwrap();
    let expected = format!("{:.0} [{:.0}, {:.0}]", size(3), size(4), size(5));
    assert_eq!(cells[2], expected, "{numbers}");

    // Dead share: the median over the three seeds of the task's own count.
    let mut shares: Vec<f64> = dirs.iter().map(|d| dead_share(d)).collect();
    shares.sort_by(f64::total_cmp);
    assert!(shares[1] > 0.0, "thesis-code keeps dead throws");
    let dead = &cells[14];
    assert!(
        dead.starts_with(&format!("{:.3} [", shares[1])),
        "dead share {dead}, expected median {:.3}",
        shares[1]
    );
    analyses_agree_with_aurora(&numbers, &learned);
    // The figures of the set are copied beside the numbers.
    assert!(out.join("ae500-thesis-code/size.png").is_file());
}

/// A number as the results page writes it: a real minus sign, and thousands set off by a
/// space from 10 000 on.
fn page_number(x: f64, digits: usize) -> String {
    let plain = format!("{:.digits$}", x.abs());
    let (int, frac) = plain.split_once('.').unwrap_or((&plain, ""));
    let int = if int.len() > 4 {
        let cut = int.len() - 3;
        format!("{} {}", &int[..cut], &int[cut..])
    } else {
        int.to_string()
    };
    let sign = if x < 0.0 && plain.bytes().any(|b| b.is_ascii_digit() && b != b'0') {
        "−"
    } else {
        ""
    };
    match frac {
        "" => format!("{sign}{int}"),
        _ => format!("{sign}{int}.{frac}"),
    }
}

/// Columns of a committed maze metrics file, by generation.
fn maze_metrics(file: &str) -> std::collections::BTreeMap<u64, [f64; 3]> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results/maze-csc-10k");
    let text = read(&dir, file);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let cols = [at("grid_coverage"), at("grid_mean_fitness"), at("size")];
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[0].parse().unwrap(), cols.map(|c| v[c].parse().unwrap()))
        })
        .collect()
}

/// The maze tables of `docs/results.md` and the README, against the metrics files they were
/// made from: each group's median [IQR] of coverage, grid mean fitness and archive size at
/// generations 1000, 2000, 5000 and 10 000, its seeds' own values at 10 000, and the
/// README's medians, all worked out here from the files.
#[test]
fn the_maze_tables_are_the_committed_metrics_files() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let page = read(root, "docs/results.md");
    let readme = read(root, "README.md");
    let groups: [(&str, &[u32]); 3] = [
        ("hc", &[1, 2, 3, 4, 5]),
        ("aurora", &[1, 2, 4]),
        ("aurora-container-update", &[1, 2, 3, 4, 5]),
    ];
    let digits = [3, 0, 0];
    for (name, seeds) in groups {
        let runs: Vec<_> = seeds
            .iter()
            .map(|s| maze_metrics(&format!("metrics-{name}-seed{s}.csv")))
            .collect();
        for (generation, label) in [
            (1000, "1000"),
            (2000, "2000"),
            (5000, "5000"),
            (9999, "10 000"),
        ] {
            let values = |c: usize| runs.iter().map(|r| r[&generation][c]).collect::<Vec<f64>>();
            let medians = [0, 1, 2].map(|c| {
                let mut v = values(c);
                v.sort_by(f64::total_cmp);
                let q = |p| page_number(quantile(&v, p), digits[c]);
                [q(0.5), q(0.25), q(0.75)]
            });
            let cells = medians
                .clone()
                .map(|[m, q1, q3]| format!("{m} [{q1}, {q3}]"));
            let expected = format!("| {label} | {} |", cells.join(" | "));
            assert!(
                page.contains(&expected),
                "results.md lacks {name}'s {expected}"
            );
            if generation == 9999 {
                let lists = [0, 1, 2].map(|c| {
                    let v: Vec<String> = values(c)
                        .iter()
                        .map(|x| page_number(*x, digits[c]))
                        .collect();
                    v.join(", ")
                });
                let expected = format!("| {label} | {} |", lists.join(" | "));
                assert!(
                    page.contains(&expected),
                    "results.md lacks {name}'s {expected}"
                );
                let row = format!("| {} | {}", medians[0][0], medians[1][0]);
                assert!(readme.contains(&row), "README lacks {name}'s {row}");
            }
        }
    }
}
