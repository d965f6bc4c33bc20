//! One live process per run directory.
//!
//! A run or resume holds an exclusive OS lock (`flock` on Unix) on `DIR/.aurora.lock` for as
//! long as it writes the directory, so a second `aurora run --force`, `aurora resume` or sweep
//! on the same directory is refused instead of clearing or interleaving a live run's files.
//! The OS releases the lock when the process ends, however it ends (a SIGKILL included), so a
//! lock file left behind by a killed run never blocks its resume. The file holds the holder's
//! process id, for the error message only.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::Path;

use anyhow::{Context, Result};

use crate::UsageError;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".aurora.lock";

/// The lock on a run directory; released when dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Takes the lock on the existing directory `dir`, or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<Self> {
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                // Best effort: the holder may be between truncating and writing its pid.
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim().parse::<u32>() {
                    Ok(pid) => format!("another aurora process (pid {pid})"),
                    Err(_) => "another aurora process".to_string(),
                };
                return Err(UsageError(format!(
                    "run directory {} is in use by {holder}; wait for it to finish or stop it, then try again",
                    dir.display()
                ))
                .into());
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", path.display()))
            }
        }
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| write!(file, "{}", std::process::id()))
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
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
        drop(first);
        let again = RunLock::acquire(dir.path()).unwrap();
        drop(again);
        assert_eq!(
            std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap(),
            std::process::id().to_string()
        );
    }
}
