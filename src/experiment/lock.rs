//! One live process per run directory.
//!
//! A run or resume holds an exclusive OS lock (`flock` on Unix) on `DIR/.aurora.lock` for as
//! long as it writes the directory, so a second `aurora run --force`, `aurora resume` or sweep
//! on the same directory is refused instead of clearing or interleaving a live run's files.
//! The OS releases the lock when the process ends, however it ends (a SIGKILL included), so a
//! lock file left behind by a killed run never blocks its resume. The file holds the holder's
//! process id and, on a second line, its host name (a sweep's runs may live on a cluster's
//! shared disk), for messages and `aurora sweep status` only.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};

use crate::UsageError;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".aurora.lock";

/// Tries at taking the lock before a holder is reported: `aurora sweep status` holds a
/// shared lock for an instant to see whether a run is live, and must not make a starting
/// run fail.
const ATTEMPTS: u32 = 25;
const RETRY_AFTER: Duration = Duration::from_millis(10);

/// The lock on a run directory; released when dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

/// The process that holds a run directory's lock, as its lock file records it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub host: Option<String>,
}

impl Holder {
    /// Reads a lock file's text: the pid, then (since the host joined it) the host name.
    fn parse(text: &str) -> Self {
        let mut lines = text.lines().map(str::trim);
        let pid = lines.next().and_then(|l| l.parse().ok());
        let host = lines.next().filter(|h| !h.is_empty()).map(str::to_string);
        Self { pid, host }
    }

    /// "pid 123", "pid 123 on node7" (another host), or nothing when the file was unreadable.
    pub fn describe(&self) -> Option<String> {
        let pid = self.pid?;
        Some(match &self.host {
            Some(host) if Some(host) != this_host().as_ref() => format!("pid {pid} on {host}"),
            _ => format!("pid {pid}"),
        })
    }
}

/// This machine's host name (Linux), when it can be read.
pub fn this_host() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
}

impl RunLock {
    /// Takes the lock on the existing run directory `dir`, or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<Self> {
        Self::acquire_named(dir, "run directory")
    }

    /// [`RunLock::acquire`] for a directory that errors call `what` (a sweep folder, whose
    /// local sweep is one process too).
    pub fn acquire_named(dir: &Path, what: &str) -> Result<Self> {
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        let mut attempt = 1;
        loop {
            match file.try_lock() {
                Ok(()) => break,
                Err(TryLockError::WouldBlock) if attempt < ATTEMPTS => {
                    attempt += 1;
                    std::thread::sleep(RETRY_AFTER);
                }
                Err(TryLockError::WouldBlock) => {
                    let mut text = String::new();
                    // Best effort: the holder may be between truncating and writing its pid.
                    let _ = file.read_to_string(&mut text);
                    let holder = match Holder::parse(&text).describe() {
                        Some(who) => format!("another aurora process ({who})"),
                        None => "another aurora process".to_string(),
                    };
                    return Err(UsageError(format!(
                        "{what} {} is in use by {holder}; wait for it to finish or stop it, then try again",
                        dir.display()
                    ))
                    .into());
                }
                Err(TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("cannot lock {}", path.display()))
                }
            }
        }
        let mut record = std::process::id().to_string();
        if let Some(host) = this_host() {
            record = format!("{record}\n{host}");
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(record.as_bytes()))
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self { _file: file })
    }
}

/// The live process that holds the lock on `dir`, or `None` when none does. Writes nothing:
/// it takes a shared lock for an instant, which a run starting at that moment waits out.
pub fn holder(dir: &Path) -> Result<Option<Holder>> {
    let path = dir.join(LOCK_FILE);
    let mut file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot open {}", path.display())),
    };
    match file.try_lock_shared() {
        Ok(()) => Ok(None),
        Err(TryLockError::WouldBlock) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            Ok(Some(Holder::parse(&text)))
        }
        Err(TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(holder(dir.path()).unwrap(), None);
        let first = RunLock::acquire(dir.path()).unwrap();
        // flock locks belong to an open file, so a second open in this process conflicts
        // exactly as another process's would.
        let err = RunLock::acquire(dir.path()).unwrap_err();
        assert_eq!(
            err.downcast_ref::<UsageError>().map(|e| e.0.clone()),
            Some(format!(
                "run directory {} is in use by another aurora process (pid {}); wait for it to finish or stop it, then try again",
                dir.path().display(),
                std::process::id()
            ))
        );
        let pid = Some(std::process::id());
        assert_eq!(
            holder(dir.path()).unwrap(),
            Some(Holder {
                pid,
                host: this_host()
            })
        );
        drop(first);
        assert_eq!(holder(dir.path()).unwrap(), None);
        let again = RunLock::acquire(dir.path()).unwrap();
        drop(again);
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(Holder::parse(&text).pid, pid);
    }

    #[test]
    fn lock_files_with_and_without_a_host_are_read() {
        // Lock files written before the host joined hold the pid alone.
        let old = Holder::parse("4242");
        assert_eq!((old.pid, old.host.as_deref()), (Some(4242), None));
        assert_eq!(old.describe().as_deref(), Some("pid 4242"));
        let remote = Holder::parse("17\nnode-that-is-not-this-one\n");
        assert_eq!(
            remote.describe().as_deref(),
            Some("pid 17 on node-that-is-not-this-one")
        );
        assert_eq!(Holder::parse("").describe(), None);
    }
}
