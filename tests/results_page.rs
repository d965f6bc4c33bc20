//! `scripts/results.py`, the results page's numbers, checked against aurora's own: its
//! medians and quartiles against `aurora compare`'s summary, its dead-throw share against
//! the task's own verdict on each member's genes.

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
    // The figures of the set are copied beside the numbers.
    assert!(out.join("ae500-thesis-code/size.png").is_file());
}
