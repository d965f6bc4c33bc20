//! Checkpoints, resume, interruption, sweeps and reproduction through the `aurora` binary.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

mod common;
use common::{command, run_ok, without_seconds};
use std::time::{Duration, Instant};

fn spawn(args: &[&str]) -> Child {
    command(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The files that must match between an interrupted and an uninterrupted run; metrics.csv
/// without its wall-clock `seconds` column.
fn fingerprint(dir: &Path) -> Vec<(String, String)> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let metrics: String = read("metrics.csv")
        .lines()
        .map(|l| without_seconds(l) + "\n")
        .collect();
    [
        "config.toml",
        "archive.csv",
        "reference.csv",
        "archives/g0.csv",
    ]
    .iter()
    .map(|n| (n.to_string(), read(n)))
    .chain([("metrics.csv".to_string(), metrics)])
    .collect()
}

fn checkpoints(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("checkpoints"))
        .map(|d| {
            d.map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "ckpt"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Waits until `dir` has at least `n` checkpoints (or the child exits).
fn wait_for_checkpoints(child: &mut Child, dir: &Path, n: usize) {
    let start = Instant::now();
    while checkpoints(dir).len() < n && child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

const RUN: &[&str] = &[
    "run",
    "--generations",
    "3000",
    "--checkpoint-every",
    "40",
    "-q",
];

fn reference_run(t: &Path) -> PathBuf {
    let dir = t.join("uninterrupted");
    let mut args = RUN.to_vec();
    args.extend(["--out", dir.to_str().unwrap()]);
    run_ok(&args);
    dir
}

#[test]
fn killed_runs_resume_to_identical_files() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    // Killed before any checkpoint (once the run directory exists), after the first few, and
    // further on.
    for (i, (checkpoints_first, extra_ms)) in
        [(0, 0), (1, 0), (2, 150), (2, 700)].into_iter().enumerate()
    {
        let dir = t.path().join(format!("killed-{i}"));
        let mut args = RUN.to_vec();
        args.extend(["--out", dir.to_str().unwrap()]);
        let mut child = spawn(&args);
        let start = Instant::now();
        while !dir.join("config.toml").exists() && child.try_wait().unwrap().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the run never started"
            );
        }
        wait_for_checkpoints(&mut child, &dir, checkpoints_first);
        std::thread::sleep(Duration::from_millis(extra_ms));
        let _ = child.kill(); // SIGKILL
        child.wait().unwrap();
        run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
        assert_eq!(
            fingerprint(&dir),
            expected,
            "killed run {i} differs after resume"
        );
        assert!(
            checkpoints(&dir).is_empty(),
            "a complete run keeps no checkpoints"
        );
        let again = run_ok(&["resume", dir.to_str().unwrap()]);
        assert!(String::from_utf8_lossy(&again.stdout).contains("already complete"));
    }
}

/// Starts the 3000-generation run of RUN with another checkpoint interval and returns once
/// its generation-0 checkpoint shows that the search has started.
fn start_run(dir: &Path, checkpoint_every: &str) -> Child {
    let args = [
        "run",
        "--generations",
        "3000",
        "-q",
        "--checkpoint-every",
        checkpoint_every,
        "--out",
        dir.to_str().unwrap(),
    ];
    let mut child = spawn(&args);
    wait_for_checkpoints(&mut child, dir, 1);
    child
}

#[test]
fn sigint_saves_and_says_how_to_resume() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    let dir = t.path().join("interrupted");
    // Only the generation-0 checkpoint, then the one the signal writes.
    let mut child = start_run(&dir, "100000");
    std::thread::sleep(Duration::from_millis(200));
    if child.try_wait().unwrap().is_none() {
        let status = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }
    let out = child.wait_with_output().unwrap();
    if out.status.code() == Some(130) {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("aurora resume {}", dir.display())),
            "{err}"
        );
        // The checkpoint written on the signal is the newest.
        assert!(checkpoints(&dir).len() == 2, "{:?}", checkpoints(&dir));
        run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
    } else {
        // It finished before the signal arrived.
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(fingerprint(&dir), expected);
}

#[test]
fn a_live_run_directory_is_refused_to_a_second_process() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("live");
    let d = dir.to_str().unwrap();
    // Far more generations than the test lasts: the run is live until it is killed.
    let mut child = spawn(&[
        "run",
        "--generations",
        "10000000",
        "--checkpoint-every",
        "10000000",
        "-q",
        "--out",
        d,
    ]);
    wait_for_checkpoints(&mut child, &dir, 1);
    assert!(child.try_wait().unwrap().is_none(), "the run ended early");
    let before = checkpoints(&dir);
    let expected = format!(
        "error: run directory {d} is in use by another aurora process (pid {}); wait for it to finish or stop it, then try again",
        child.id()
    );
    for args in [
        vec!["resume", d, "-q"],
        vec!["run", "--force", "-q", "--out", d],
    ] {
        let out = command(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "aurora {args:?}");
        assert_eq!(String::from_utf8_lossy(&out.stderr).trim(), expected);
    }
    // Nothing of the live run was touched.
    assert_eq!(checkpoints(&dir), before);
    assert!(common::read(&dir, "config.toml").contains("generations = 10000000"));
    let _ = child.kill(); // SIGKILL: the lock goes with the process.
    child.wait().unwrap();
    run_ok(&["run", "--force", "-q", "--generations", "20", "--out", d]);
    assert!(common::read(&dir, "config.toml").contains("generations = 20"));
    assert!(dir.join("archive.csv").exists());
}

/// RUN into `t/name`, SIGKILLed once it has written `checkpoints` checkpoints; `None` when
/// it completed before the kill.
fn killed_run(t: &Path, name: &str, checkpoints: usize) -> Option<PathBuf> {
    let dir = t.join(name);
    let mut args = RUN.to_vec();
    args.extend(["--out", dir.to_str().unwrap()]);
    let mut child = spawn(&args);
    wait_for_checkpoints(&mut child, &dir, checkpoints);
    let _ = child.kill();
    child.wait().unwrap();
    (!dir.join("archive.csv").exists()).then_some(dir)
}

#[test]
fn corrupt_checkpoints_fall_back_and_foreign_versions_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    let Some(dir) = killed_run(t.path(), "corrupt", 2) else {
        return; // finished before the kill: nothing to corrupt on this machine
    };
    let cps = checkpoints(&dir);
    let newest = cps.last().unwrap().clone();
    let bytes = std::fs::read(&newest).unwrap();
    // A future format version is refused in one line, exit code 2, nothing touched.
    let mut future = bytes.clone();
    future[8] = future[8].wrapping_add(1);
    std::fs::write(&newest, &future).unwrap();
    let out = command(&["resume", dir.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("format version") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    assert_eq!(std::fs::read(&newest).unwrap(), future);
    // A truncated newest checkpoint is reported and the one before it is used.
    std::fs::write(&newest, &bytes[..bytes.len() / 3]).unwrap();
    let out = run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("truncated or corrupt"), "{err}");
    assert_eq!(fingerprint(&dir), expected);
}

#[test]
fn with_every_checkpoint_damaged_or_none_a_resume_runs_again_from_config_toml() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    let Some(dir) = killed_run(t.path(), "damaged", 2) else {
        return; // finished before the kill: nothing to damage on this machine
    };
    let cps = checkpoints(&dir);
    assert_eq!(cps.len(), 2);
    for cp in &cps {
        // A flipped payload byte: the checksum no longer matches.
        let mut bytes = std::fs::read(cp).unwrap();
        *bytes.last_mut().unwrap() ^= 0xff;
        std::fs::write(cp, bytes).unwrap();
    }
    // The second warning does not promise a checkpoint before it.
    let out = run_ok(&["resume", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert_eq!(warnings.len(), 2, "{err}");
    assert!(
        warnings[0].ends_with("trying the checkpoint before it"),
        "{err}"
    );
    assert!(warnings[1].ends_with("it was the last checkpoint"), "{err}");
    assert!(err.contains("running it again from generation 0"), "{err}");
    assert_eq!(fingerprint(&dir), expected);

    // `checkpoints` as a file (not the run's folder) is removed and the run runs again.
    let Some(dir) = killed_run(t.path(), "file", 1) else {
        return;
    };
    std::fs::remove_dir_all(dir.join("checkpoints")).unwrap();
    std::fs::write(dir.join("checkpoints"), "not a folder").unwrap();
    let out = run_ok(&["resume", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not a folder"), "{err}");
    assert_eq!(fingerprint(&dir), expected);
}

#[test]
fn sweeps_skip_complete_runs_and_continue_stopped_ones() {
    let t = tempfile::tempdir().unwrap();
    let sweep = t.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        "seeds = [3, 4]\n[base]\ngenerations = 25\n[grid]\nvariant = [\"handcoded\", \"genotype\"]\n",
    )
    .unwrap();
    let out = t.path().join("sweep");
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    run_ok(&["sweep", "--config", s, "--out", o, "--jobs", "2"]);
    let runs = out.join("runs");
    let names = [
        "variant=genotype_seed=3",
        "variant=genotype_seed=4",
        "variant=handcoded_seed=3",
        "variant=handcoded_seed=4",
    ];
    let mut found: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    found.sort();
    assert_eq!(found, names);
    // Each equals the same settings run on their own.
    let single = t.path().join("single");
    run_ok(&[
        "run",
        "--variant",
        "genotype",
        "--seed",
        "4",
        "--generations",
        "25",
        "--out",
        single.to_str().unwrap(),
        "-q",
    ]);
    let archive = |d: &Path| std::fs::read_to_string(d.join("archive.csv")).unwrap();
    assert_eq!(archive(&runs.join(names[1])), archive(&single));
    // Again: everything is complete, nothing runs.
    let again = run_ok(&["sweep", "--config", s, "--out", o]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("4 complete, 0 to run"));
    // A run that lost its final files is run again, alone, to the same result.
    std::fs::remove_file(runs.join(names[1]).join("archive.csv")).unwrap();
    let again = run_ok(&["sweep", "--config", s, "--out", o]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("3 complete, 1 to run"));
    assert_eq!(archive(&runs.join(names[1])), archive(&single));
    // A changed sweep over the same folder is refused rather than mixed in.
    std::fs::write(&sweep, "seeds = [3, 4]\n[base]\ngenerations = 26\n[grid]\nvariant = [\"handcoded\", \"genotype\"]\n").unwrap();
    let out = command(&["sweep", "--config", s, "--out", o])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("other settings"));
}

#[test]
fn reproduce_runs_every_variant_for_each_seed() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("repro");
    // A tiny budget: 15 generations, 3-epoch trainings, a 10×10 pretraining grid.
    let o = out.to_str().unwrap();
    let args = [
        "reproduce",
        "--seeds",
        "2",
        "--generations",
        "15",
        "--epochs",
        "3",
        "--set",
        "pretrain_grid=10",
        "--encoders",
        "ae,lstm-thesis-code",
        "--set",
        "network.hidden=4",
        "--out",
        o,
        "-q",
    ];
    let printed = run_ok(&args);
    let names = [
        "variant=handcoded",
        "variant=genotype",
        "encoder=ae_variant=incremental",
        "encoder=ae_variant=pretrained",
        "encoder=lstm-thesis-code_variant=incremental",
        "encoder=lstm-thesis-code_variant=pretrained",
    ];
    for name in names {
        for seed in [1, 2] {
            let dir = out.join("runs").join(format!("{name}_seed={seed}"));
            let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
            assert!(
                config.contains("generations = 15") && config.contains(&format!("seed = {seed}"))
            );
            assert_eq!(
                std::fs::read_to_string(dir.join("metrics.csv"))
                    .unwrap()
                    .lines()
                    .count(),
                16
            );
        }
    }
    // The comparison of the figures issue: one summary row per (variant, encoder), each
    // over 2 seeds.
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 1 + names.len(), "{summary}");
    assert!(
        summary.contains("\npretrained,lstm-thesis-code,2,"),
        "{summary}"
    );
    assert!(
        summary
            .lines()
            .skip(1)
            .all(|l| l.split(',').nth(2) == Some("2")),
        "{summary}"
    );
    assert!(out.join("klc_mean.png").exists() && out.join("size.svg").exists());
    let table = String::from_utf8_lossy(&printed.stdout);
    assert!(
        table.contains("incremental") && table.contains("["),
        "{table}"
    );
    // Run again: everything is complete, only the comparison is redone.
    run_ok(&args);
    let bad = command(&["reproduce", "--variant", "genotype", "--out", o])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn a_write_failure_stops_the_run_resumably() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    let dir = t.path().join("blocked");
    let child = start_run(&dir, "1000");
    // Put a file where the checkpoints folder was: the next checkpoint cannot be written,
    // as on a full or read-only disk.
    let folder = dir.join("checkpoints");
    let aside = dir.join("checkpoints-aside");
    std::fs::rename(&folder, &aside).unwrap();
    std::fs::write(&folder, "in the way").unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        return; // it checkpointed before the swap and finished: nothing was blocked
    }
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("run stopped at generation") && err.contains("aurora resume"),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!dir.join("archive.csv").exists());
    // Once the obstacle is gone, the run resumes from its last checkpoint to the same end.
    std::fs::remove_file(&folder).unwrap();
    std::fs::rename(&aside, &folder).unwrap();
    run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
    assert_eq!(fingerprint(&dir), expected);
}

#[test]
fn a_resume_whose_config_toml_was_edited_is_refused_naming_the_keys() {
    let t = tempfile::tempdir().unwrap();
    let expected = fingerprint(&reference_run(t.path()));
    let dir = t.path().join("edited");
    let mut child = start_run(&dir, "100000");
    let _ = child.kill();
    child.wait().unwrap();
    if dir.join("archive.csv").exists() {
        return; // It finished before the kill: nothing to resume.
    }
    let original = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let edited = original
        .replace("seed = 1\n", "seed = 7\n")
        .replace("gene_min = 0.001\n", "gene_min = 0.01\n");
    assert_ne!(edited, original);
    std::fs::write(dir.join("config.toml"), &edited).unwrap();
    let saved = checkpoints(&dir);
    let out = command(&["resume", dir.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("(ballistic.gene_min, seed)"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert_eq!(checkpoints(&dir), saved);
    // Undone, the edit resumes to the uninterrupted run's files.
    std::fs::write(dir.join("config.toml"), &original).unwrap();
    run_ok(&["resume", dir.to_str().unwrap(), "-q"]);
    assert_eq!(fingerprint(&dir), expected);
}

#[test]
fn a_sweep_never_replaces_a_sweep_toml_that_is_not_its_own() {
    let t = tempfile::tempdir().unwrap();
    let sweep = t.path().join("s.toml");
    std::fs::write(&sweep, "seeds = 2\n[base]\ngenerations = 5\n").unwrap();
    let out = t.path().join("folder");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("sweep.toml"), "my notes\n").unwrap();
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    let res = command(&["sweep", "--config", s, "--out", o, "-q"])
        .output()
        .unwrap();
    assert_eq!(res.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&res.stderr).contains("holds another sweep"));
    assert_eq!(
        std::fs::read_to_string(out.join("sweep.toml")).unwrap(),
        "my notes\n"
    );
    assert!(!out.join("runs").exists());
    // Its own sweep.toml is kept and the sweep continues.
    let fresh = t.path().join("fresh");
    let f = fresh.to_str().unwrap();
    run_ok(&["sweep", "--config", s, "--out", f, "-q"]);
    run_ok(&["sweep", "--config", s, "--out", f, "-q"]);
    assert_eq!(
        std::fs::read_to_string(fresh.join("sweep.toml")).unwrap(),
        std::fs::read_to_string(&sweep).unwrap()
    );
}

#[test]
fn a_second_sweep_into_a_live_sweep_folder_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let sweep = t.path().join("s.toml");
    // Far more generations than the test lasts.
    std::fs::write(&sweep, "seeds = 2\n[base]\ngenerations = 10000000\n").unwrap();
    let out = t.path().join("live");
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    let mut first = spawn(&[
        "sweep",
        "--config",
        s,
        "--out",
        o,
        "-q",
        "--checkpoint-every",
        "10000000",
    ]);
    let start = Instant::now();
    while !out.join("runs/seed=1/config.toml").exists() {
        assert!(first.try_wait().unwrap().is_none(), "the first sweep ended");
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the first sweep never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = command(&["sweep", "--config", s, "--out", o, "-q"])
        .output()
        .unwrap();
    let _ = first.kill();
    first.wait().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "sweep folder {o} is in use by another aurora process (pid {})",
            first.id()
        )),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}
