//! The Slurm backend of `aurora sweep`: one task of a job array per run directory.
//!
//! Each array task runs `aurora sweep task DIR --index I`, which starts, resumes or skips run
//! I of the sweep written into DIR, so the run directory's checkpoints, resume and lock make
//! the cluster's failures harmless: a preempted, killed or requeued task resumes from its
//! last checkpoint, and submitting the sweep again runs only what is missing.
//!
//! Two signals stop a run after its current generation, with a checkpoint. SIGTERM is a
//! preemption (Slurm requeues the task itself, `--requeue`) or a user's `scancel`, which must
//! stick. SIGUSR1 is the warning the script asks for [`WARNING_SECONDS`] before the time
//! limit (`--signal=B:USR1@…`): the task then requeues itself, and resumes when Slurm starts
//! it again.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};

use super::sweep::{states, RunState, Sweep};
use super::STOP;
use crate::files::atomic_write;
use crate::files::one_line;
use crate::UsageError;

/// Seconds before its time limit at which a task is warned (SIGUSR1): enough for the
/// generation under way, a training included, and its checkpoint. Slurm sends it up to a
/// minute early.
pub const WARNING_SECONDS: u64 = 300;

/// Set by the time-limit warning.
static TIME_LIMIT_NEAR: AtomicBool = AtomicBool::new(false);

/// Routes the time-limit warning (SIGUSR1) to [`STOP`], and remembers it for
/// [`requeue_self`].
pub fn watch_time_limit() -> Result<()> {
    for flag in [&STOP, &TIME_LIMIT_NEAR] {
        signal_hook::flag::register(signal_hook::consts::SIGUSR1, flag)
            .context("cannot install the SIGUSR1 handler")?;
    }
    Ok(())
}

/// Whether the time-limit warning has come.
pub fn time_limit_near() -> bool {
    TIME_LIMIT_NEAR.load(Ordering::SeqCst)
}

/// Puts this array task back in Slurm's queue (`scontrol requeue JOB_TASK`) once its
/// run has stopped for the time limit, saying so on stderr (the task's log).
pub fn requeue_self() -> Result<()> {
    let var = |name| std::env::var(name).ok();
    // An array task by its array's id and its index (`12_3`), as squeue shows it.
    let job = match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(array), Some(task)) => format!("{array}_{task}"),
        _ => match var("SLURM_JOB_ID") {
            Some(job) => job,
            None => {
                eprintln!("not a Slurm job, so not requeued: submit the sweep again to continue");
                return Ok(());
            }
        },
    };
    // Printed first: the requeue ends this process.
    eprintln!("time limit near: requeueing job {job}, which resumes the run when it starts again");
    let out = Command::new("scontrol")
        .args(["requeue", &job])
        .output()
        .context("cannot run scontrol to requeue the task; submit the sweep again to continue")?;
    anyhow::ensure!(
        out.status.success(),
        "scontrol requeue {job} failed ({}): {}; submit the sweep again to continue",
        out.status,
        one_line(String::from_utf8_lossy(&out.stderr).trim())
    );
    Ok(())
}

/// The line by which a job script is known to be aurora's (and so may be replaced).
const SCRIPT_MARK: &str =
    "# Written by `aurora sweep --backend slurm`; each task starts, resumes or skips its run,";

/// The job script of the sweep in `out`.
fn script_path(out: &Path) -> PathBuf {
    out.join("slurm").join("sweep.sbatch")
}

/// The log of run `index`'s array task (its output and errors; a requeued task appends).
pub fn task_log(out: &Path, index: usize) -> PathBuf {
    out.join("slurm").join("logs").join(format!("{index}.out"))
}

/// How the tasks of a sweep's job array run: what `aurora sweep --backend slurm` was given.
#[derive(Clone, Debug)]
pub struct TaskSettings {
    /// Tasks running at once; 0: as many as Slurm allows.
    pub jobs: usize,
    /// Evaluation threads per run, and the CPUs each task asks for.
    pub threads: usize,
    pub checkpoint_every: u64,
    pub keep_checkpoints: bool,
    pub figures: bool,
    /// sbatch options passed through (partition, account, time, memory …).
    pub sbatch_args: Vec<String>,
    /// How long sbatch may take to answer ([`SBATCH_TIMEOUT`] by default).
    pub sbatch_timeout: std::time::Duration,
}

/// A job array over some runs of a sweep.
#[derive(Clone, Debug)]
struct JobArray {
    /// The sweep folder, absolute (the tasks may start anywhere).
    out: PathBuf,
    /// The `aurora` binary the tasks run, absolute.
    exe: PathBuf,
    /// The runs to submit (their indices in the sweep), ascending.
    indices: Vec<usize>,
    settings: TaskSettings,
    /// [`super::sweep::file_digest`] of the sweep folder's `sweep.toml`, which each task
    /// checks before it runs.
    digest: String,
}

/// Slurm's array syntax for ascending indices, runs of consecutive ones as ranges, with
/// `%jobs` when the concurrency is limited: `0-3%2`, `1,4-6`.
fn array_spec(indices: &[usize], jobs: usize) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            indices[i].to_string()
        } else {
            format!("{}-{}", indices[i], indices[j])
        });
        i = j + 1;
    }
    let mut spec = parts.join(",");
    if jobs > 0 {
        spec += &format!("%{jobs}");
    }
    spec
}

/// A word quoted for the shell.
fn quoted(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

impl JobArray {
    /// The job script: `#SBATCH` lines, then the one command each task runs. The index
    /// falls back on PBS Pro's and Torque's array variables, so that the same script runs
    /// under `qsub -J` (or `-t`), which reads `#SBATCH` lines as comments.
    fn script(&self) -> String {
        let slurm_dir = self.out.join("slurm");
        let name = self
            .out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut lines = vec![
            "#!/bin/bash".to_string(),
            format!(
                "# aurora sweep {}: one array task per run of its sweep.toml.",
                self.out.display()
            ),
            SCRIPT_MARK.into(),
            "# so submitting this again (or requeueing a task) finishes only what is missing."
                .into(),
            format!("#SBATCH --job-name=aurora-{name}"),
            format!(
                "#SBATCH --array={}",
                array_spec(&self.indices, self.settings.jobs)
            ),
            "#SBATCH --ntasks=1".into(),
            format!("#SBATCH --cpus-per-task={}", self.settings.threads),
            format!("#SBATCH --chdir={}", self.out.display()),
            format!(
                "#SBATCH --output={}",
                slurm_dir.join("logs").join("%a.out").display()
            ),
            "#SBATCH --open-mode=append".into(),
            "#SBATCH --requeue".into(),
            format!("#SBATCH --signal=B:USR1@{WARNING_SECONDS}"),
        ];
        let settings = &self.settings;
        lines.extend(settings.sbatch_args.iter().map(|a| format!("#SBATCH {a}")));
        let mut command = format!(
            "exec {} sweep task {} --index \"${{SLURM_ARRAY_TASK_ID:-${{PBS_ARRAY_INDEX:-$PBS_ARRAYID}}}}\" --sweep-digest {} --threads {} --checkpoint-every {}",
            quoted(&self.exe),
            quoted(&self.out),
            self.digest,
            settings.threads,
            settings.checkpoint_every
        );
        if settings.keep_checkpoints {
            command += " --keep-checkpoints";
        }
        if !settings.figures {
            command += " --no-figures";
        }
        lines.push(command);
        lines.join("\n") + "\n"
    }

    /// Writes the script (and the logs' folder) and returns its path.
    fn write(&self) -> Result<PathBuf> {
        let logs = self.out.join("slurm").join("logs");
        std::fs::create_dir_all(&logs)
            .with_context(|| format!("cannot create {}", logs.display()))?;
        let path = script_path(&self.out);
        let ours = |text: String| text.lines().any(|l| l == SCRIPT_MARK);
        if path.exists() && !std::fs::read_to_string(&path).is_ok_and(ours) {
            return Err(UsageError(format!(
                "{} was not written by aurora; move it away or choose another --out",
                path.display()
            ))
            .into());
        }
        atomic_write(&path, self.script().as_bytes())?;
        Ok(path)
    }
}

/// Refuses what cannot go into an `#SBATCH` line: a sweep folder whose path holds
/// whitespace, quotes or `%` (Slurm's file-name patterns), and pass-through arguments that
/// are not options.
fn check_inputs(out: &Path, sbatch_args: &[String]) -> Result<(), UsageError> {
    let text = out.display().to_string();
    if text
        .chars()
        .any(|c| c.is_whitespace() || "'\"\\%".contains(c))
    {
        return Err(UsageError(format!(
            "--out {text}: the Slurm backend needs a path without whitespace, quotes, backslashes or %"
        )));
    }
    for a in sbatch_args {
        if !a.starts_with('-') || a.contains('\n') {
            return Err(UsageError(format!(
                "--sbatch-arg {a:?}: expected one sbatch option, e.g. --sbatch-arg=--partition=short"
            )));
        }
    }
    Ok(())
}

/// `sbatch` on PATH, or the one-line error that says it is missing.
fn find_sbatch() -> Result<PathBuf, UsageError> {
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .map(|dir| dir.join("sbatch"))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            UsageError(
                "sbatch is not on PATH: run this on a Slurm login node, or use --dry-run to only write the job script"
                    .into(),
            )
        })
}

/// How long `sbatch` may take to answer: it normally takes well under a second, and a
/// busy controller a few (Slurm's `MessageTimeout` is 10 s by default).
pub const SBATCH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(120);

/// The file a submission whose outcome is unknown leaves in the sweep folder: it may have
/// submitted the job array, so no later call submits again until the user has looked.
fn unconfirmed_path(out: &Path) -> PathBuf {
    out.join("slurm").join("unconfirmed-submission.txt")
}

/// Refuses to submit while an earlier submission's outcome is unknown.
fn check_unconfirmed(out: &Path) -> Result<(), UsageError> {
    let path = unconfirmed_path(out);
    match std::fs::read_to_string(&path) {
        Ok(what) => Err(UsageError(format!(
            "an earlier submission of this sweep may have gone through ({}): check `squeue --me`; if its job array is queued or running, wait for it (`aurora sweep status {}`), and if not, remove {} and submit again",
            one_line(what.trim()),
            out.display(),
            path.display()
        ))),
        Err(_) => Ok(()),
    }
}

/// Submits the script with `sbatch --parsable` and returns the job id, waiting at most
/// `timeout` for it. A failing sbatch is reported with its own message; one that gives no
/// job id (it hung, or printed something else) may have submitted the array, which is
/// recorded so that no rerun submits it twice.
fn submit(
    sbatch: &Path,
    script: &Path,
    out: &Path,
    timeout: std::time::Duration,
) -> Result<String> {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(sbatch)
        .arg("--parsable")
        .arg(script)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", sbatch.display()))?;
    // Read on threads, so that a chatty sbatch never blocks on a full pipe.
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut text = String::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_string(&mut text);
            }
            text
        })
    };
    let stdout = drain(child.stdout.take().map(|p| Box::new(p) as _));
    let stderr = drain(child.stderr.take().map(|p| Box::new(p) as _));
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().context("cannot wait for sbatch")? {
            break Some(status);
        }
        if started.elapsed() >= timeout {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let unconfirmed = |what: String| -> anyhow::Error {
        let note = format!(
            "{what}, at {}",
            chrono::Local::now().format("%Y-%m-%d %H:%M:%S")
        );
        let _ = atomic_write(&unconfirmed_path(out), format!("{note}\n").as_bytes());
        UsageError(format!(
            "{what}; it may have submitted the job array: check `squeue --me` before submitting again (a rerun refuses until {} is removed)",
            unconfirmed_path(out).display()
        ))
        .into()
    };
    let Some(status) = status else {
        return Err(unconfirmed(format!(
            "sbatch did not answer within {} s (is slurmctld up? `scontrol ping` says)",
            timeout.as_secs()
        )));
    };
    let (stdout, stderr) = (
        stdout.join().unwrap_or_default(),
        stderr.join().unwrap_or_default(),
    );
    if !status.success() {
        let message = if stderr.trim().is_empty() {
            stdout
        } else {
            stderr
        };
        // Slurm's own word that the controller may have taken the job without answering.
        if message.contains("timed out") {
            return Err(unconfirmed(format!(
                "sbatch failed ({status}) without an answer from the controller: {}",
                one_line(message.trim())
            )));
        }
        return Err(UsageError(format!(
            "sbatch failed ({status}), nothing submitted: {}",
            one_line(message.trim())
        ))
        .into());
    }
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let id = stdout.trim().split(';').next().unwrap_or_default();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(unconfirmed(format!(
            "sbatch printed no job id: {:?}",
            one_line(stdout.trim())
        )));
    }
    Ok(id.to_string())
}

/// `aurora sweep --backend slurm`: writes the sweep file into `out` (as the local backend
/// does) and the job script of the runs neither complete nor running, and submits it
/// unless `dry_run`. Refuses, before writing anything, a folder with other settings and a
/// missing sbatch. Returns what to tell the user.
pub fn submit_sweep(
    sweep: &Sweep,
    sweep_file: &Path,
    out: &Path,
    settings: TaskSettings,
    dry_run: bool,
) -> Result<String> {
    let out = std::path::absolute(out)
        .map_err(|e| UsageError(format!("--out {}: {e}", out.display())))?;
    check_inputs(&out, &settings.sbatch_args)?;
    let sbatch = if dry_run { None } else { Some(find_sbatch()?) };
    if !dry_run {
        check_unconfirmed(&out)?;
    }
    sweep.check_folder(&out)?;
    sweep.record(sweep_file, &out)?;
    let digest = super::sweep::file_digest(&out.join("sweep.toml"))?;
    let sbatch_timeout = settings.sbatch_timeout;
    let runs = states(sweep, &out)?;
    let indices: Vec<usize> = (0..runs.len())
        .filter(|&i| !matches!(runs[i], RunState::Complete | RunState::Running(_)))
        .collect();
    if indices.is_empty() {
        return Ok(format!(
            "all {} runs are complete or running; nothing to submit (`aurora sweep status {}`)\n",
            runs.len(),
            out.display()
        ));
    }
    let array = JobArray {
        out: out.clone(),
        exe: std::env::current_exe().context("cannot locate the aurora binary")?,
        indices,
        settings,
        digest,
    };
    let script = array.write()?;
    let tasks = format!(
        "{} of {} runs as array tasks {}",
        array.indices.len(),
        runs.len(),
        array_spec(&array.indices, array.settings.jobs)
    );
    let Some(sbatch) = sbatch else {
        return Ok(format!(
            "{tasks} written to {}; submit them with: sbatch --parsable {}\n",
            script.display(),
            script.display()
        ));
    };
    let job = submit(&sbatch, &script, &out, sbatch_timeout)?;
    Ok(format!(
        "submitted job {job}: {tasks}\nwatch it with `squeue -j {job}` and `aurora sweep status {}`; \
         logs in {}; the same command again submits only what is missing\n",
        out.display(),
        out.join("slurm").join("logs").display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn array(indices: Vec<usize>, jobs: usize) -> JobArray {
        JobArray {
            out: PathBuf::from("/shared/sweeps/s1"),
            exe: PathBuf::from("/home/me/bin/aurora"),
            indices,
            settings: TaskSettings {
                jobs,
                threads: 4,
                checkpoint_every: 50,
                keep_checkpoints: false,
                figures: true,
                sbatch_args: vec!["--partition=short".into(), "--time=2:00:00".into()],
                sbatch_timeout: SBATCH_TIMEOUT,
            },
            digest: "0123abcd".into(),
        }
    }

    #[test]
    fn array_specs_list_ranges_and_the_concurrency() {
        assert_eq!(array_spec(&[0, 1, 2, 3], 2), "0-3%2");
        assert_eq!(array_spec(&[0, 1, 2, 3], 0), "0-3");
        assert_eq!(array_spec(&[1, 3, 4, 5, 9], 0), "1,3-5,9");
        assert_eq!(array_spec(&[7], 3), "7%3");
    }

    #[test]
    fn the_script_holds_the_array_the_resources_and_the_task_command() {
        let script = array(vec![0, 1, 2, 3], 2).script();
        let lines: Vec<&str> = script.lines().collect();
        assert_eq!(lines[0], "#!/bin/bash");
        let directives: Vec<&str> = lines
            .iter()
            .filter_map(|l| l.strip_prefix("#SBATCH "))
            .collect();
        assert_eq!(
            directives,
            [
                "--job-name=aurora-s1",
                "--array=0-3%2",
                "--ntasks=1",
                "--cpus-per-task=4",
                "--chdir=/shared/sweeps/s1",
                "--output=/shared/sweeps/s1/slurm/logs/%a.out",
                "--open-mode=append",
                "--requeue",
                "--signal=B:USR1@300",
                // Passed through last, so that they can override the ones above.
                "--partition=short",
                "--time=2:00:00",
            ]
        );
        assert_eq!(
            *lines.last().unwrap(),
            "exec '/home/me/bin/aurora' sweep task '/shared/sweeps/s1' --index \"${SLURM_ARRAY_TASK_ID:-${PBS_ARRAY_INDEX:-$PBS_ARRAYID}}\" --sweep-digest 0123abcd --threads 4 --checkpoint-every 50"
        );
        let mut other = array(vec![2, 5], 0);
        other.settings.keep_checkpoints = true;
        other.settings.figures = false;
        other.exe = PathBuf::from("/opt/it's/aurora");
        let script = other.script();
        assert!(script.contains("#SBATCH --array=2,5\n"), "{script}");
        assert!(
            script.ends_with(" --checkpoint-every 50 --keep-checkpoints --no-figures\n"),
            "{script}"
        );
        assert!(script.contains("exec '/opt/it'\\''s/aurora' "), "{script}");
    }

    #[test]
    fn paths_and_arguments_that_cannot_be_directives_are_refused() {
        let ok = Path::new("/shared/s1");
        assert!(check_inputs(ok, &["--mem=4G".into()]).is_ok());
        for bad in ["/shared/my sweep", "/shared/s%1", "/shared/it's"] {
            let err = check_inputs(Path::new(bad), &[]).unwrap_err();
            assert!(err.0.starts_with(&format!("--out {bad}:")), "{}", err.0);
        }
        let err = check_inputs(ok, &["partition=short".into()]).unwrap_err();
        assert!(err.0.contains("expected one sbatch option"), "{}", err.0);
        assert!(check_inputs(ok, &["--time=1\n#SBATCH --x".into()]).is_err());
    }
}
