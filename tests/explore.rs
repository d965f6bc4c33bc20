//! `aurora explore`: the page's embedded data against the run's own files, a run in progress,
//! and bad input. (What the page does with the data is tested in a real browser:
//! tests/browser/test_explore.py.)

mod common;

use std::io::Read;
use std::path::Path;

use aurora::encoder::model::Model;
use base64::Engine;
use common::{command, run_ok};

/// A short incremental ballistic run (snapshots at 0, 3 and 6, then archive.csv at 9).
fn learned_run(dir: &Path) {
    run_ok(&[
        "run",
        "--variant",
        "incremental",
        "--generations",
        "10",
        "--offspring",
        "30",
        "--epochs",
        "20",
        "--set",
        "retrain_after=[3, 6]",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
        "--no-figures",
    ]);
}

/// A handcoded ballistic run of 3 generations.
fn handcoded_run(dir: &Path) {
    run_ok(&[
        "run",
        "--generations",
        "3",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
        "--no-figures",
    ]);
}

/// The JSON of the page's element `id`.
fn element(html: &str, id: &str) -> serde_json::Value {
    let tag = format!("<script type=\"application/json\" id=\"{id}\">");
    let start = html.find(&tag).expect("the data element") + tag.len();
    let end = start + html[start..].find("</script>").unwrap();
    serde_json::from_str(&html[start..end]).expect("the data is JSON")
}

/// The data the page embeds, its bulk (which follows the program) put back in place as the
/// page's `explorer.receive()` does.
fn page_data(html: &str) -> serde_json::Value {
    let mut data = element(html, "aurora-data");
    let bulk = element(html, "aurora-bulk");
    data["trajectories"] = bulk["trajectories"].clone();
    for (s, r) in data["snapshots"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(bulk["reconstructions"].as_array().unwrap())
    {
        s["reconstruction"] = r.clone();
    }
    data
}

fn b64(v: &serde_json::Value) -> Vec<u8> {
    base64::engine::general_purpose::STANDARD
        .decode(v.as_str().expect("a base64 string"))
        .unwrap()
}

fn f32s(v: &serde_json::Value) -> Vec<f64> {
    b64(v)
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
        .collect()
}

fn u32s(v: &serde_json::Value) -> Vec<u32> {
    b64(v)
        .chunks(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// Unpacks the page's quantised trajectories as its script does (the format documented on
/// `Quantised` in src/plot/explore/mod.rs): rows of 100 values in block layout.
fn trajectories(q: &serde_json::Value) -> Vec<Vec<f64>> {
    let mut planes = Vec::new();
    flate2::read::ZlibDecoder::new(&b64(&q["deltas"])[..])
        .read_to_end(&mut planes)
        .unwrap();
    let n = q["count"].as_u64().unwrap() as usize;
    assert_eq!(planes.len(), 2 * n);
    let lo: Vec<f64> = serde_json::from_value(q["lo"].clone()).unwrap();
    let hi: Vec<f64> = serde_json::from_value(q["hi"].clone()).unwrap();
    let mut rows = Vec::new();
    let mut at = 0;
    while at < n {
        let mut row = Vec::new();
        for c in 0..2 {
            let mut v = 0u16;
            for _ in 0..50 {
                v = v.wrapping_add(u16::from(planes[at]) | u16::from(planes[n + at]) << 8);
                row.push(lo[c] + f64::from(v) / 65535.0 * (hi[c] - lo[c]));
                at += 1;
            }
        }
        rows.push(row);
    }
    rows
}

/// The numeric rows of a CSV file under its header.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

fn close(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance * (1.0 + b.abs())
}

#[test]
fn the_page_holds_every_snapshot_and_each_members_trajectory_and_reconstruction() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    learned_run(&dir);
    let out = run_ok(&["explore", dir.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("4 snapshots (complete at generation 9)"),
        "{said}"
    );
    let html = std::fs::read_to_string(dir.join("explore.html")).unwrap();
    // Offline: no module, no request, no address to fetch.
    for banned in [
        "type=\"module\"",
        "fetch(",
        "http://",
        "https://",
        "import ",
    ] {
        assert!(!html.contains(banned), "the page holds {banned}");
    }
    let data = page_data(&html);
    assert_eq!(data["run"]["variant"], "incremental");
    assert_eq!(data["run"]["in_progress"], false);
    let snapshots = data["snapshots"].as_array().unwrap();
    let files = [
        "archives/g0.csv",
        "archives/g3.csv",
        "archives/g6.csv",
        "archive.csv",
    ];
    assert_eq!(snapshots.len(), files.len());
    let genes_all = f32s(&data["genes"]);
    let all_trajectories = trajectories(&data["trajectories"]);
    for ((s, file), generation) in snapshots.iter().zip(files).zip([0, 3, 6, 9]) {
        let (header, rows) = csv(&dir.join(file));
        assert_eq!(s["generation"], generation);
        assert_eq!(s["size"].as_u64().unwrap() as usize, rows.len(), "{file}");
        // The model in force: the latest training at or before the snapshot.
        let model_generation = generation.min(6) / 3 * 3;
        assert_eq!(s["model_generation"], model_generation, "{file}");
        let model = Model::load(&dir.join(format!("model-{model_generation}.json"))).unwrap();
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let (gt, bd, curiosity) = (
            f32s(&s["ground_truth"]),
            f32s(&s["descriptor"]),
            f32s(&s["curiosity"]),
        );
        let genotype = u32s(&s["genotype"]);
        let rebuilt = trajectories(&s["reconstruction"]);
        for (r, row) in rows.iter().enumerate() {
            let g = genotype[r] as usize;
            assert_eq!(genes_all[2 * g] as f32, row[col("g0")] as f32);
            assert_eq!(genes_all[2 * g + 1] as f32, row[col("g1")] as f32);
            assert_eq!(gt[2 * r] as f32, row[col("gt0")] as f32);
            assert_eq!(bd[2 * r + 1] as f32, row[col("bd1")] as f32);
            assert_eq!(curiosity[r] as f32, row[col("curiosity")] as f32);
        }
        // A sample of rows: the trajectory is the encoder's input for the member (its
        // descriptor comes back; the model in force is the one that described it), and the
        // reconstruction is the model's.
        for r in (0..rows.len()).step_by(rows.len() / 7 + 1) {
            let trajectory = &all_trajectories[genotype[r] as usize];
            let latent = model.describe(trajectory);
            for (d, name) in ["bd0", "bd1"].iter().enumerate() {
                assert!(
                    close(latent[d], rows[r][col(name)], 1e-3),
                    "{file} row {r}: {name} {} from the page's trajectory, {} in the file",
                    latent[d],
                    rows[r][col(name)]
                );
            }
            let expected = &model.reconstruct(&[trajectory])[0];
            let span = |c: usize| {
                let q = &s["reconstruction"];
                q["hi"][c].as_f64().unwrap() - q["lo"][c].as_f64().unwrap()
            };
            for (i, (a, b)) in rebuilt[r].iter().zip(expected).enumerate() {
                assert!(
                    (a - b).abs() <= span(i / 50) * 1e-4 + 1e-9,
                    "{file} row {r} value {i}"
                );
            }
        }
    }
}

#[test]
fn snapshots_keeps_that_many_spread_evenly_with_the_last() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    learned_run(&dir);
    // Of the four snapshots (generations 0, 3, 6, 9): positions 0, round(1.5) = 2 and 3
    // for three; the first and the last for two; the last alone for one; all for 0 or 9.
    for (k, generations, said) in [
        ("3", vec![0, 6, 9], "3 of the run's 4 snapshots"),
        ("2", vec![0, 9], "2 of the run's 4 snapshots"),
        ("1", vec![9], "1 of the run's 4 snapshots"),
        ("0", vec![0, 3, 6, 9], "4 snapshots (complete"),
        ("9", vec![0, 3, 6, 9], "4 snapshots (complete"),
    ] {
        let page = t.path().join(format!("page-{k}.html"));
        let out = run_ok(&[
            "explore",
            dir.to_str().unwrap(),
            "-o",
            page.to_str().unwrap(),
            "--snapshots",
            k,
        ]);
        let line = String::from_utf8_lossy(&out.stdout);
        assert!(line.contains(said), "--snapshots {k}: {line}");
        let data = page_data(&std::fs::read_to_string(&page).unwrap());
        let shown: Vec<u64> = data["snapshots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["generation"].as_u64().unwrap())
            .collect();
        assert_eq!(shown, generations, "--snapshots {k}");
    }
}

#[test]
fn a_run_in_progress_shows_its_latest_snapshot_and_says_so() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    learned_run(&dir);
    std::fs::remove_file(dir.join("archive.csv")).unwrap();
    let page = t.path().join("page.html");
    let out = run_ok(&[
        "explore",
        dir.to_str().unwrap(),
        "--out",
        page.to_str().unwrap(),
    ]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("a run in progress, latest snapshot generation 6"),
        "{said}"
    );
    let data = page_data(&std::fs::read_to_string(&page).unwrap());
    assert_eq!(data["run"]["in_progress"], true);
    let snapshots = data["snapshots"].as_array().unwrap();
    assert_eq!(snapshots.len(), 3);
    assert_eq!(snapshots[2]["generation"], 6);
}

#[test]
fn a_variant_without_an_encoder_has_no_reconstruction() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    handcoded_run(&dir);
    run_ok(&["explore", dir.to_str().unwrap()]);
    let html = std::fs::read_to_string(dir.join("explore.html")).unwrap();
    let data = page_data(&html);
    assert_eq!(data["run"]["variant"], "handcoded");
    for s in data["snapshots"].as_array().unwrap() {
        assert!(s["model_generation"].is_null() && s["reconstruction"].is_null());
    }
    // Quiet: the page's path alone, and the same page.
    let page = t.path().join("quiet.html");
    let out = run_ok(&[
        "explore",
        dir.to_str().unwrap(),
        "-o",
        page.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        format!("{}\n", page.display())
    );
    assert_eq!(std::fs::read_to_string(&page).unwrap(), html);
}

#[test]
fn bad_input_gets_one_line_and_exit_2_and_a_page_is_replaced_only_when_forced() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    handcoded_run(&dir);
    let foreign = t.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "not a run").unwrap();
    let damaged = t.path().join("damaged");
    std::fs::create_dir(&damaged).unwrap();
    for name in ["config.toml", "metrics.csv"] {
        std::fs::copy(dir.join(name), damaged.join(name)).unwrap();
    }
    std::fs::write(damaged.join("archive.csv"), "g0,g1,gt0\n0.5,x\n").unwrap();
    let file = t.path().join("afile");
    std::fs::write(&file, "x").unwrap();
    let page = t.path().join("page.html");
    std::fs::write(&page, "mine").unwrap();
    let p = |d: &Path| d.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![p(&t.path().join("missing"))], "does not exist"),
        (vec![p(&file)], "is a file"),
        (vec![p(&foreign)], "is not a run directory (no config.toml)"),
        (vec![p(&damaged)], "archive.csv: line 2 has 2 fields"),
        (
            vec![p(&dir), "--out".into(), p(&page)],
            "already exists; pass --force",
        ),
    ];
    for (args, needle) in cases {
        let mut all = vec!["explore"];
        all.extend(args.iter().map(String::as_str));
        let out = command(&all).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{all:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{all:?}: {err}");
        assert!(err.contains(needle), "{all:?}: {err}");
    }
    assert_eq!(std::fs::read_to_string(&page).unwrap(), "mine");
    assert!(!foreign.join("explore.html").exists() && !damaged.join("explore.html").exists());
    run_ok(&["explore", &p(&dir), "--out", &p(&page), "--force"]);
    assert!(std::fs::read_to_string(&page)
        .unwrap()
        .starts_with("<!DOCTYPE html>"));
}
