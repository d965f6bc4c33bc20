//! `aurora sweep --backend slurm` against a real Slurm (`.ci/slurm.sh start` sets up a
//! single-node cluster on this machine; CI does), and its refusals, which need none.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

mod common;
use common::{command, run_ok};

/// Whether `sbatch` is on PATH; when it is not, says on the terminal why a test is skipped.
fn slurm_available(test: &str) -> bool {
    let found = std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .any(|d| d.join("sbatch").is_file());
    if !found {
        // Straight to stderr: libtest captures only the print macros.
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED {test}: sbatch is not on PATH (`.ci/slurm.sh start` installs and starts Slurm)"
        );
    }
    found
}

/// Polls `done` every 200 ms until it holds, failing after `limit`.
fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out after {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// A Slurm command's standard output.
fn slurm(program: &str, args: &[&str]) -> String {
    let out = Command::new(program).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{program} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The states of the tasks of `job` (a job, an array or one of its tasks) that Slurm has
/// pending or running, one a line.
fn task_states(job: &str) -> String {
    let out = Command::new("squeue")
        .args(["-h", "-j", job, "-o", "%T"])
        .output()
        .unwrap();
    // Once Slurm forgets a finished job, squeue refuses its id.
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// Whether Slurm has no task of `job` left pending or running.
fn job_done(job: &str) -> bool {
    task_states(job).is_empty()
}

/// The job id from `aurora sweep --backend slurm`'s first line, `submitted job N: …`.
fn job_id(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout);
    stdout
        .strip_prefix("submitted job ")
        .and_then(|rest| rest.split(':').next())
        .unwrap_or_else(|| panic!("no job id in {stdout:?}"))
        .to_string()
}

fn write_sweep(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("sweep.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn archive(sweep: &Path, name: &str) -> String {
    common::read(&sweep.join("runs").join(name), "archive.csv")
}

/// `aurora sweep status DIR`: its exit code and its lines.
fn status(dir: &Path) -> (Option<i32>, Vec<String>) {
    let out = command(&["sweep", "status", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    (
        out.status.code(),
        text.lines().map(str::to_string).collect(),
    )
}

/// The generation of a run's newest checkpoint.
fn newest_checkpoint(run: &Path) -> Option<u64> {
    std::fs::read_dir(run.join("checkpoints"))
        .ok()?
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_prefix('g')?.strip_suffix(".ckpt")?.parse().ok()
        })
        .max()
}

fn last_line(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines().last().unwrap_or_default().to_string()
}

/// Held by a test while it uses the cluster: one test at a time, so that each test's tasks
/// start when it expects them to (the single node has few cores).
static CLUSTER: Mutex<()> = Mutex::new(());

/// A test's hold on the cluster, a folder T holding the sweep `text` run on local threads
/// into `T/local`, and the arguments that submit it to Slurm into `T/cluster` with the
/// options `extra`.
struct ClusterTest {
    _turn: MutexGuard<'static, ()>,
    dir: tempfile::TempDir,
    submit: Vec<String>,
}

/// The set-up of `test`, or `None` when Slurm is missing.
fn local_sweep_and_submission(test: &str, text: &str, extra: &[&str]) -> Option<ClusterTest> {
    if !slurm_available(test) {
        return None;
    }
    // A test that failed while holding it leaves the cluster as usable as before.
    let turn = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    let sweep = write_sweep(t, text);
    let s = sweep.to_str().unwrap();
    run_ok(&[
        "sweep",
        "--config",
        s,
        "--out",
        t.join("local").to_str().unwrap(),
        "-q",
    ]);
    let cluster = t.join("cluster");
    let mut args = vec!["sweep", "--config", s, "--out", cluster.to_str().unwrap()];
    args.extend(["--backend", "slurm"]);
    args.extend(extra);
    Some(ClusterTest {
        _turn: turn,
        dir,
        submit: args.into_iter().map(str::to_string).collect(),
    })
}

/// Runs aurora with `args` and insists that it succeeds.
fn run_args(args: &[String]) -> Output {
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

const NAMES: [&str; 4] = [
    "variant=handcoded_seed=1",
    "variant=handcoded_seed=2",
    "variant=genotype_seed=1",
    "variant=genotype_seed=2",
];

#[test]
fn a_slurm_sweep_writes_the_local_backends_archives() {
    let Some(ClusterTest {
        _turn,
        dir: t,
        submit,
    }) = local_sweep_and_submission(
        "a_slurm_sweep_writes_the_local_backends_archives",
        "seeds = 2\n[base]\ngenerations = 40\n[grid]\nvariant = [\"handcoded\", \"genotype\"]\n",
        &["--jobs", "2"],
    )
    else {
        return;
    };
    let (local, cluster) = (t.path().join("local"), t.path().join("cluster"));
    let job = job_id(&run_args(&submit));
    let script = common::read(&cluster.join("slurm"), "sweep.sbatch");
    assert!(script.contains("\n#SBATCH --array=0-3%2\n"), "{script}");
    wait_until("the array job finishes", Duration::from_secs(180), || {
        job_done(&job)
    });
    let (code, lines) = status(&cluster);
    assert_eq!(code, Some(0), "{lines:?}");
    assert_eq!(
        lines.last().unwrap(),
        "4 runs: 4 complete, 0 running, 0 stopped, 0 failed, 0 not started"
    );
    for name in NAMES {
        assert_eq!(archive(&cluster, name), archive(&local, name), "{name}");
    }
    // `aurora compare` takes the sweep's runs as it takes a local sweep's: one summary row
    // per variant (variant, encoder, seeds, …), each over its two seeds.
    let compare = t.path().join("compare");
    let mut args = vec!["compare", "--out", compare.to_str().unwrap()];
    let dirs: Vec<PathBuf> = NAMES.iter().map(|n| cluster.join("runs").join(n)).collect();
    args.extend(dirs.iter().map(|d| d.to_str().unwrap()));
    run_ok(&args);
    let summary = common::read(&compare, "summary.csv");
    let groups: Vec<(&str, &str)> = summary
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut cols = l.split(',');
            Some((cols.next()?, cols.nth(1)?))
        })
        .collect();
    assert_eq!(groups, [("handcoded", "2"), ("genotype", "2")], "{summary}");
    // Everything is complete: submitting again submits nothing.
    let again = run_args(&submit);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("nothing to submit"),
        "{again:?}"
    );
}

#[test]
fn tasks_stopped_by_a_signal_resume_to_the_uninterrupted_archives() {
    // Long enough to be caught mid-run: several seconds a run.
    let Some(ClusterTest {
        _turn,
        dir: t,
        submit,
    }) = local_sweep_and_submission(
        "tasks_stopped_by_a_signal_resume_to_the_uninterrupted_archives",
        "seeds = 2\n[base]\ngenerations = 8000\n",
        &["--checkpoint-every", "50"],
    )
    else {
        return;
    };
    let names = ["seed=1", "seed=2"];
    let (local, cluster) = (t.path().join("local"), t.path().join("cluster"));
    let job = job_id(&run_args(&submit));
    let runs = cluster.join("runs");
    wait_until(
        "both runs write a checkpoint after generation 100",
        Duration::from_secs(120),
        || {
            names
                .iter()
                .all(|n| newest_checkpoint(&runs.join(n)).is_some_and(|g| g >= 100))
        },
    );
    let (code, lines) = status(&cluster);
    assert_eq!(code, Some(1));
    assert!(
        lines[..2].iter().all(|l| l.contains("  running (pid ")),
        "{lines:?}"
    );
    // Signals go to the batch step, which is the aurora process itself. Task 0 gets the
    // warning Slurm sends before a time limit (SIGUSR1): it stops and requeues itself. Task 1
    // gets SIGTERM, a preemption's or a user's: it stops, and stays stopped.
    let (task0, task1) = (format!("{job}_0"), format!("{job}_1"));
    slurm("scancel", &["--signal=USR1", "--batch", &task0]);
    slurm("scancel", &["--signal=TERM", "--batch", &task1]);
    wait_until(
        "task 1 ends and task 0 waits in the queue again",
        Duration::from_secs(60),
        || job_done(&task1) && task_states(&task0) == "PENDING",
    );
    let logs = cluster.join("slurm").join("logs");
    let log0 = common::read(&logs, "0.out");
    assert!(
        log0.contains("\ninterrupted after generation")
            && log0.contains(&format!("\ntime limit near: requeueing job {task0}, ")),
        "{log0}"
    );
    let log1 = last_line(&logs.join("1.out"));
    assert!(
        log1.starts_with("interrupted after generation"),
        "task 1 was not stopped mid-run: {log1}"
    );
    let (code, lines) = status(&cluster);
    assert_eq!(code, Some(1), "{lines:?}");
    for (i, name) in names.iter().enumerate() {
        let g = newest_checkpoint(&runs.join(name)).unwrap();
        assert!(
            lines[i].contains(&format!("  stopped at generation {g}")),
            "{lines:?}"
        );
        assert!(!runs.join(name).join("archive.csv").exists());
    }
    // Slurm holds a requeued task back for two minutes: it is made eligible now.
    slurm(
        "scontrol",
        &["update", &format!("JobId={task0}"), "StartTime=now"],
    );
    wait_until(
        "the requeued task completes",
        Duration::from_secs(120),
        || status(&cluster).1[0].ends_with("  complete"),
    );
    // Submitting the sweep again runs only the run still missing.
    let again = run_args(&submit);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains(": 1 of 2 runs as array tasks 1\n"),
        "{again:?}"
    );
    let second = job_id(&again);
    wait_until(
        "the resubmitted task finishes",
        Duration::from_secs(120),
        || job_done(&second),
    );
    let (code, lines) = status(&cluster);
    assert_eq!(code, Some(0), "{lines:?}");
    for name in names {
        assert_eq!(archive(&cluster, name), archive(&local, name), "{name}");
    }
}

/// A folder holding `sbatch`, a shell script that appends its arguments to `calls` and
/// prints `printed` and exits with `status`: a program standing for Slurm's, to see what
/// aurora does with its answer.
fn sbatch_script(dir: &Path, printed: &str, status: i32) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let path = bin.join("sbatch");
    std::fs::write(
        &path,
        format!(
            "#!/bin/sh\necho \"$@\" >> {}\necho '{printed}' >&2\nexit {status}\n",
            dir.join("calls").display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    bin
}

/// Runs aurora with PATH set to `path`, and insists on one line of error and exit code 2.
fn refused<S: AsRef<str>>(args: &[S], path: &Path) -> String {
    let args: Vec<&str> = args.iter().map(AsRef::as_ref).collect();
    let out = command(&args).env("PATH", path).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "aurora {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    err
}

#[test]
fn bad_slurm_submissions_are_refused_in_one_line_and_submit_nothing() {
    let t = tempfile::tempdir().unwrap();
    let sweep = write_sweep(t.path(), "[base]\ngenerations = 5\n");
    let s = sweep.to_str().unwrap();
    let out = t.path().join("s1");
    let o = out.to_str().unwrap();
    let submit = |extra: &[&'static str]| -> Vec<String> {
        ["sweep", "--config", s, "--out", o, "--backend", "slurm"]
            .iter()
            .chain(extra)
            .map(|a| a.to_string())
            .collect()
    };
    let empty = t.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    // No sbatch on PATH: nothing is written.
    let err = refused(&submit(&[]), &empty);
    assert!(err.contains("sbatch is not on PATH"), "{err}");
    assert!(!out.exists());
    // An unknown backend, and Slurm options without the Slurm backend.
    let err = refused(
        &["sweep", "--config", s, "--out", o, "--backend", "pbs"],
        &empty,
    );
    assert!(err.contains("pbs") && err.contains("local, slurm"), "{err}");
    let err = refused(&["sweep", "--config", s, "--out", o, "--dry-run"], &empty);
    assert!(err.contains("--backend slurm"), "{err}");
    let err = refused(&submit(&["--sbatch-arg", "partition=short"]), &empty);
    assert!(err.contains("expected one sbatch option"), "{err}");
    // A failing sbatch: its message, exit code 2.
    let failing = t.path().join("failing");
    let bin = sbatch_script(
        &failing,
        "sbatch: error: invalid partition specified: nope",
        1,
    );
    let err = refused(&submit(&["--sbatch-arg=--partition=nope"]), &bin);
    assert!(
        err.contains("sbatch failed") && err.contains("invalid partition specified: nope"),
        "{err}"
    );
    let script = common::read(&out.join("slurm"), "sweep.sbatch");
    assert!(script.contains("\n#SBATCH --partition=nope\n"), "{script}");
    // An sbatch that never answers (a controller that is down) is waited on for
    // --sbatch-timeout only, and one that prints no job id is no success: either may have
    // submitted, so a rerun submits nothing until the user has looked.
    let hung = t.path().join("hung");
    std::fs::create_dir(&hung).unwrap();
    let hung_bin = sbatch_script(&hung, "", 0);
    let hung_script = hung_bin.join("sbatch");
    let text = std::fs::read_to_string(&hung_script).unwrap();
    std::fs::write(&hung_script, text.replace("exit 0", "exec /bin/sleep 60")).unwrap();
    let silent = t.path().join("silent");
    let silent_bin = sbatch_script(&silent, "", 0);
    // What Debian's sbatch 22.05 says when slurmctld is stopped (SIGSTOP) mid-submission.
    let timed_out = t.path().join("timed-out");
    let timed_out_bin = sbatch_script(
        &timed_out,
        "sbatch: error: Batch job submission failed: Socket timed out on send/recv operation",
        1,
    );
    for (folder, bin, says) in [
        (&hung, &hung_bin, "sbatch did not answer within 1 s"),
        (&silent, &silent_bin, "sbatch printed no job id"),
        (
            &timed_out,
            &timed_out_bin,
            "without an answer from the controller",
        ),
    ] {
        let out = folder.join("sweep");
        let args = [
            "sweep",
            "--config",
            s,
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "slurm",
            "--sbatch-timeout",
            "1",
        ];
        let start = Instant::now();
        let err = refused(&args, bin);
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{:?}",
            start.elapsed()
        );
        assert!(
            err.contains(says) && err.contains("may have submitted"),
            "{err}"
        );
        let calls = || common::read(folder, "calls").lines().count();
        assert_eq!(calls(), 1);
        let err = refused(&args, bin);
        assert!(
            err.contains("may have gone through") && err.contains("squeue"),
            "{err}"
        );
        assert_eq!(calls(), 1, "submitted again");
    }
    // A sweep folder whose run has other settings: refused before sbatch is called.
    run_ok(&["sweep", "--config", s, "--out", o, "-q"]);
    write_sweep(t.path(), "[base]\ngenerations = 6\n");
    let recording = t.path().join("recording");
    let bin = sbatch_script(&recording, "42", 0);
    let err = refused(&submit(&[]), &bin);
    assert!(err.contains("other settings"), "{err}");
    assert!(!recording.join("calls").exists(), "sbatch was called");
    // The dry run writes the script and submits nothing.
    let dry = t.path().join("dry");
    let printed = command(&[
        "sweep",
        "--config",
        s,
        "--out",
        dry.to_str().unwrap(),
        "--backend",
        "slurm",
        "--dry-run",
    ])
    .env("PATH", &bin)
    .output()
    .unwrap();
    assert!(printed.status.success());
    let script = dry.join("slurm").join("sweep.sbatch");
    assert!(
        String::from_utf8_lossy(&printed.stdout)
            .contains(&format!("sbatch --parsable {}", script.display())),
        "{printed:?}"
    );
    assert!(script.exists() && !recording.join("calls").exists());
    // The script runs its task where PBS Pro would (`qsub -J`: the index in PBS_ARRAY_INDEX,
    // the #SBATCH lines comments).
    let cache = Path::new(env!("CARGO_TARGET_TMPDIR")).join("aurora-cache");
    let pbs = Command::new("bash")
        .arg(&script)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env("PBS_ARRAY_INDEX", "0")
        .env("AURORA_CACHE_DIR", cache)
        .output()
        .unwrap();
    assert!(pbs.status.success(), "{pbs:?}");
    assert!(dry.join("runs").join("run").join("archive.csv").exists());
    // Status and task on a folder without a sweep, and a task index beyond the sweep.
    let err = refused(&["sweep", "status", empty.to_str().unwrap()], &empty);
    assert!(err.contains("holds no sweep"), "{err}");
    let err = refused(
        &["sweep", "task", dry.to_str().unwrap(), "--index", "1"],
        &empty,
    );
    assert!(err.contains("run index 1 is out of range"), "{err}");
    // Once its sweep.toml is edited, a task of the submitted array runs nothing in place of
    // the run it was submitted for.
    std::fs::write(
        dry.join("sweep.toml"),
        "seeds = 2\n[base]\ngenerations = 5\n",
    )
    .unwrap();
    let edited = Command::new("bash")
        .arg(&script)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env("PBS_ARRAY_INDEX", "1")
        .env(
            "AURORA_CACHE_DIR",
            Path::new(env!("CARGO_TARGET_TMPDIR")).join("aurora-cache"),
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&edited.stderr);
    assert_eq!(edited.status.code(), Some(2), "{err}");
    assert!(
        err.contains("has changed since this job array was submitted"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(dry.join("runs")).unwrap().count(),
        1,
        "a run was started"
    );
}
