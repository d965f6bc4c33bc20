//! What every output folder may touch: no command writes inside a run directory but the
//! run's own, into a folder of the user's that is not its kind, or over a file it did not
//! write, `--force` or not; and each such refusal is one line with exit status 2.

use std::path::Path;

mod common;
use common::{command, read, run_ok};

/// Runs aurora in `cwd` and insists on one line of error and exit status 2.
fn refused(args: &[&str], cwd: &Path) -> String {
    let out = command(args).current_dir(cwd).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "aurora {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    err
}

/// A short complete run in `dir`.
fn short_run(dir: &Path, extra: &[&str]) {
    let mut args = vec![
        "run",
        "-q",
        "--generations",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run_ok(&args);
}

/// The names in a folder, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

#[test]
fn sweeps_go_only_into_new_empty_or_sweep_folders_outside_runs() {
    let t = tempfile::tempdir().unwrap();
    let cwd = t.path();
    std::fs::write(cwd.join("s.toml"), "[base]\ngenerations = 2\n").unwrap();
    let run = cwd.join("run");
    short_run(&run, &[]);
    let mine = cwd.join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep me").unwrap();
    // A user's folder holding a job script of its own.
    let slurmdir = cwd.join("slurmdir");
    std::fs::create_dir_all(slurmdir.join("slurm")).unwrap();
    std::fs::write(
        slurmdir.join("slurm").join("sweep.sbatch"),
        "#!/bin/sh\nmine\n",
    )
    .unwrap();
    let before = names(&run);
    for out in ["run", "run/sub", "mine", "slurmdir", "run/../run/x"] {
        for backend in [&["-q"][..], &["--backend", "slurm", "--dry-run"]] {
            let mut args = vec!["sweep", "--config", "s.toml", "--out", out];
            args.extend_from_slice(backend);
            let err = refused(&args, cwd);
            assert!(
                err.contains("inside the run directory") || err.contains("not a sweep folder"),
                "{out}: {err}"
            );
        }
    }
    assert_eq!(names(&run), before);
    assert_eq!(read(&mine, "notes.txt"), "keep me");
    assert_eq!(
        read(&slurmdir.join("slurm"), "sweep.sbatch"),
        "#!/bin/sh\nmine\n"
    );
    assert!(!mine.join("sweep.toml").exists() && !slurmdir.join("sweep.toml").exists());
    // A sweep folder whose job script was replaced by the user's keeps it.
    let sweep = cwd.join("sweep");
    let dry = [
        "sweep",
        "--config",
        "s.toml",
        "--out",
        "sweep",
        "--backend",
        "slurm",
        "--dry-run",
    ];
    run_ok_in(&dry, cwd);
    let script = sweep.join("slurm").join("sweep.sbatch");
    run_ok_in(&dry, cwd);
    std::fs::write(&script, "#!/bin/sh\nmy own\n").unwrap();
    let err = refused(&dry, cwd);
    assert!(err.contains("was not written by aurora"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&script).unwrap(),
        "#!/bin/sh\nmy own\n"
    );
    // A sweep.toml put into a run directory by hand runs no sweep there.
    std::fs::copy(cwd.join("s.toml"), run.join("sweep.toml")).unwrap();
    let err = refused(&["sweep", "task", "run", "--index", "0"], cwd);
    assert!(err.contains("inside the run directory"), "{err}");
    assert!(!run.join("runs").exists());
    // Nor does a run go inside another, or a comparison into a file.
    let err = refused(
        &["run", "-q", "--generations", "2", "--out", "run/inner"],
        cwd,
    );
    assert!(err.contains("inside the run directory"), "{err}");
    assert!(!run.join("inner").exists());
    std::fs::write(cwd.join("afile.txt"), "x").unwrap();
    let err = refused(&["compare", "run", "--out", "afile.txt"], cwd);
    assert!(err.contains("is a file, not a folder"), "{err}");
    // As many sweep jobs as threads, at most.
    let err = refused(
        &[
            "sweep", "--config", "s.toml", "--out", "many", "-q", "--jobs", "100000",
        ],
        cwd,
    );
    assert!(err.contains("--jobs: 100000 threads is more than"), "{err}");
    assert!(!cwd.join("many").join("runs").exists());
    // An output name too long for the file system is the user's to fix.
    let long = "x".repeat(300);
    refused(&["run", "-q", "--generations", "2", "--out", &long], cwd);
    refused(&["compare", "run", "--out", &long], cwd);
    refused(&["sweep", "--config", "s.toml", "--out", &long, "-q"], cwd);
}

fn run_ok_in(args: &[&str], cwd: &Path) {
    let out = command(args).current_dir(cwd).output().unwrap();
    assert!(
        out.status.success(),
        "aurora {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn runs_remove_only_the_files_they_wrote_from_their_own_folders() {
    let t = tempfile::tempdir().unwrap();
    let run = t.path().join("run");
    short_run(&run, &["--checkpoint-every", "1", "--keep-checkpoints"]);
    // The user's files in the run's own folders.
    for folder in ["checkpoints", "figures", "archives"] {
        std::fs::write(run.join(folder).join("notes.txt"), folder).unwrap();
    }
    // A resume that completes the run removes its checkpoints and nothing else.
    std::fs::remove_file(run.join("archive.csv")).unwrap();
    run_ok(&["resume", "-q", run.to_str().unwrap()]);
    assert!(run.join("archive.csv").exists());
    assert_eq!(names(&run.join("checkpoints")), ["notes.txt"]);
    // --force replaces the run, and keeps the user's files in its folders.
    short_run(&run, &["--force", "--seed", "2", "--checkpoint-every", "1"]);
    for folder in ["checkpoints", "figures", "archives"] {
        assert_eq!(read(&run.join(folder), "notes.txt"), folder, "{folder}");
    }
    assert!(read(&run, "config.toml").contains("seed = 2"));
    assert_eq!(names(&run.join("checkpoints")), ["notes.txt"]);
    // The figures of the new run are drawn beside the user's file.
    assert!(run.join("figures").join("index.txt").exists());
    // Without user files, the folders go with the run's own.
    std::fs::remove_file(run.join("checkpoints").join("notes.txt")).unwrap();
    short_run(
        &run,
        &["--force", "--checkpoint-every", "1", "--keep-checkpoints"],
    );
    short_run(&run, &["--force"]);
    assert!(!run.join("checkpoints").exists());
}
