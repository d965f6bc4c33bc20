//! Checkpoints: the whole state of a run, saved atomically so that a run killed at any point
//! continues from the last one and ends with the same files as an uninterrupted run.
//!
//! File format (`DIR/checkpoints/g<generation>.ckpt`, little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `AURORACK` |
//! | 4 | format version ([`FORMAT_VERSION`]) |
//! | 8 | payload length |
//! | 4 | CRC-32 of the payload |
//! | rest | payload: [`Checkpoint`] in `postcard` encoding |
//!
//! The payload holds the resolved configuration (as `config.toml` text), the metrics rows and
//! log lines so far, and the search state (generation, id counter, RNG state, threshold,
//! every member with its genes, sensory data, ground truth, descriptor and curiosity, and
//! the encoder's weights and scaler). Adagrad's accumulators are reset at every training,
//! so no optimiser state outlives one and none is saved. The two newest
//! checkpoints are kept, so a damaged newest one falls back to the one before.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::output::GenerationRecord;
use crate::files::atomic_write;
use crate::search::SearchState;
use crate::UsageError;

/// Version of the checkpoint layout; bumped whenever the payload changes shape.
pub const FORMAT_VERSION: u32 = 6;
const MAGIC: &[u8; 8] = b"AURORACK";
const HEADER: usize = 8 + 4 + 8 + 4;
/// Checkpoints kept on disk.
const KEEP: usize = 2;

/// The saved state of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint<'a> {
    /// The resolved configuration, as written to `config.toml`.
    pub config_toml: Cow<'a, str>,
    /// `metrics.csv` rows of the generations run so far.
    pub records: Cow<'a, [GenerationRecord]>,
    /// Lines of `log.txt` so far.
    pub log: Cow<'a, [String]>,
    pub search: SearchState<'a>,
}

/// Why a checkpoint file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{0} is not an aurora checkpoint")]
    NotACheckpoint(String),
    #[error("{path} has checkpoint format version {found}; this aurora reads version {FORMAT_VERSION}: continue it with the aurora that wrote it, or start the run again")]
    Version { path: String, found: u32 },
    #[error("{0} is truncated or corrupt (checksum mismatch)")]
    Corrupt(String),
}

pub fn checkpoint_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

/// Encodes a checkpoint with its header.
pub fn encode(checkpoint: &Checkpoint) -> Vec<u8> {
    let payload = postcard::to_allocvec(checkpoint).expect("a checkpoint serialises");
    let mut bytes = Vec::with_capacity(HEADER + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);
    bytes
}

/// Decodes and verifies a checkpoint; `name` is used in errors.
pub fn decode(bytes: &[u8], name: &str) -> Result<Checkpoint<'static>, CheckpointError> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(CheckpointError::NotACheckpoint(name.into()));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version {
            path: name.into(),
            found: version,
        });
    }
    let corrupt = || CheckpointError::Corrupt(name.into());
    if bytes.len() < HEADER {
        return Err(corrupt());
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes")) as usize;
    let crc = u32::from_le_bytes(bytes[20..24].try_into().expect("4 bytes"));
    let payload = &bytes[HEADER..];
    if payload.len() != len || crc32fast::hash(payload) != crc {
        return Err(corrupt());
    }
    // serde always deserialises a Cow as owned, so nothing borrows from `bytes`.
    postcard::from_bytes::<Checkpoint<'static>>(payload).map_err(|_| corrupt())
}

/// Whether the file at `path` starts as an aurora checkpoint does (whatever its version or
/// damage): one that may be replaced by another checkpoint.
pub fn is_checkpoint_file(path: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0; 8];
    std::fs::File::open(path).is_ok_and(|mut f| f.read_exact(&mut magic).is_ok()) && &magic == MAGIC
}

/// Saved checkpoints of a run, newest first.
fn list(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let dir = checkpoint_dir(run_dir);
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut found = Vec::new();
    for entry in
        std::fs::read_dir(&dir).with_context(|| format!("cannot read {}", dir.display()))?
    {
        let path = entry?.path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        if let Some(g) = name
            .strip_prefix('g')
            .and_then(|n| n.strip_suffix(".ckpt"))
            .and_then(|n| n.parse::<u64>().ok())
        {
            found.push((g, path));
        }
    }
    found.sort_by_key(|f| std::cmp::Reverse(f.0));
    Ok(found)
}

/// Saves a checkpoint atomically and removes all but the newest `KEEP`.
pub fn save(run_dir: &Path, checkpoint: &Checkpoint) -> Result<PathBuf> {
    write_encoded(run_dir, checkpoint.search.generation, &encode(checkpoint))
}

fn write_encoded(run_dir: &Path, generation: u64, bytes: &[u8]) -> Result<PathBuf> {
    let dir = checkpoint_dir(run_dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(format!("g{generation:08}.ckpt"));
    atomic_write(&path, bytes)?;
    for (_, old) in list(run_dir)?.into_iter().skip(KEEP) {
        std::fs::remove_file(&old).with_context(|| format!("cannot remove {}", old.display()))?;
    }
    Ok(path)
}

/// Writes checkpoints on a background thread, so the search runs on while the disk works.
/// The state is encoded on the caller's thread (it borrows the archive); one write is in
/// flight at a time, and a failed write is reported by the next call.
#[derive(Default)]
pub struct Writer {
    in_flight: Option<std::thread::JoinHandle<Result<PathBuf>>>,
}

impl Writer {
    /// Encodes `checkpoint` and starts writing it, after the previous write has finished.
    pub fn submit(&mut self, run_dir: &Path, checkpoint: &Checkpoint) -> Result<()> {
        let bytes = encode(checkpoint);
        self.finish()?;
        let (dir, generation) = (run_dir.to_path_buf(), checkpoint.search.generation);
        self.in_flight = Some(std::thread::spawn(move || {
            write_encoded(&dir, generation, &bytes)
        }));
        Ok(())
    }

    /// Waits for the write in flight, if any.
    pub fn finish(&mut self) -> Result<()> {
        match self.in_flight.take() {
            Some(handle) => handle
                .join()
                .map_err(|_| anyhow::anyhow!("the checkpoint writer panicked"))?
                .map(|_| ()),
            None => Ok(()),
        }
    }
}

/// The generation of a run's newest checkpoint, by its file name (not read: for reports).
pub fn newest_generation(run_dir: &Path) -> Result<Option<u64>> {
    Ok(list(run_dir)?.first().map(|(g, _)| *g))
}

/// The newest checkpoint that reads back intact; damaged ones are reported on stderr and
/// skipped. A checkpoint of another format version stops the search with an error.
pub fn latest_good(run_dir: &Path) -> Result<Option<Checkpoint<'static>>> {
    let dir = checkpoint_dir(run_dir);
    if dir.exists() && !dir.is_dir() {
        // The run's own name for its checkpoint folder: not something of the user's.
        eprintln!(
            "warning: {} is not a folder; removing it (the run has no usable checkpoint)",
            dir.display()
        );
        std::fs::remove_file(&dir).with_context(|| format!("cannot remove {}", dir.display()))?;
        return Ok(None);
    }
    let found = list(run_dir)?;
    for (i, (_, path)) in found.iter().enumerate() {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {name}"))?;
        match decode(&bytes, &name) {
            Ok(c) => return Ok(Some(c)),
            Err(e @ CheckpointError::Version { .. }) => {
                return Err(UsageError(e.to_string()).into())
            }
            Err(e) if i + 1 < found.len() => {
                eprintln!("warning: {e}; trying the checkpoint before it")
            }
            Err(e) => eprintln!("warning: {e}; it was the last checkpoint"),
        }
    }
    Ok(None)
}

/// Whether `name` is the name of a checkpoint file (`g<generation>.ckpt`).
pub fn is_checkpoint_name(name: &str) -> bool {
    crate::files::is_numbered(name, "g", ".ckpt")
}

/// Removes a run's checkpoints (once it is complete): the checkpoint files only, and their
/// folder once nothing else is in it.
pub fn remove_all(run_dir: &Path) -> Result<()> {
    crate::files::remove_ours(&checkpoint_dir(run_dir), &is_checkpoint_name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sample(generation: u64) -> Checkpoint<'static> {
        Checkpoint {
            config_toml: Cow::Owned("seed = 1\n".into()),
            records: Cow::Owned(Vec::new()),
            log: Cow::Owned(vec!["a line".into()]),
            search: SearchState {
                generation,
                next_id: 7,
                rng: rand_chacha::ChaCha8Rng::seed_from_u64(3),
                threshold: 0.01,
                members: Cow::Owned(Vec::new()),
                model: None,
            },
        }
    }

    #[test]
    fn round_trip_and_damage_detection() {
        let bytes = encode(&sample(4));
        let back = decode(&bytes, "x").unwrap();
        assert_eq!((back.search.generation, back.search.next_id), (4, 7));
        assert_eq!(back.search.rng, sample(4).search.rng);
        // Truncated, bit-flipped, foreign and future files are each told apart.
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1], "x"),
            Err(CheckpointError::Corrupt(_))
        ));
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert!(matches!(
            decode(&flipped, "x"),
            Err(CheckpointError::Corrupt(_))
        ));
        assert!(matches!(
            decode(b"hello world, longer than a header", "x"),
            Err(CheckpointError::NotACheckpoint(_))
        ));
        let mut future = bytes.clone();
        future[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
        let err = decode(&future, "x").unwrap_err().to_string();
        assert!(
            err.contains("format version") && !err.contains('\n'),
            "{err}"
        );
    }

    #[test]
    fn newest_good_checkpoint_wins_and_only_two_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        for g in [100, 200, 300] {
            save(dir.path(), &sample(g)).unwrap();
        }
        let kept: Vec<u64> = list(dir.path())
            .unwrap()
            .into_iter()
            .map(|(g, _)| g)
            .collect();
        assert_eq!(kept, vec![300, 200]);
        assert_eq!(newest_generation(dir.path()).unwrap(), Some(300));
        assert_eq!(
            latest_good(dir.path()).unwrap().unwrap().search.generation,
            300
        );
        // Damage the newest: the one before it is used.
        let newest = checkpoint_dir(dir.path()).join("g00000300.ckpt");
        let bytes = std::fs::read(&newest).unwrap();
        std::fs::write(&newest, &bytes[..bytes.len() / 2]).unwrap();
        assert_eq!(
            latest_good(dir.path()).unwrap().unwrap().search.generation,
            200
        );
        remove_all(dir.path()).unwrap();
        assert!(latest_good(dir.path()).unwrap().is_none());
        assert_eq!(newest_generation(dir.path()).unwrap(), None);
        assert!(!checkpoint_dir(dir.path()).exists());
    }

    #[test]
    fn removing_the_checkpoints_keeps_every_other_file() {
        let dir = tempfile::tempdir().unwrap();
        save(dir.path(), &sample(100)).unwrap();
        let folder = checkpoint_dir(dir.path());
        std::fs::write(folder.join("notes.txt"), "mine").unwrap();
        std::fs::write(folder.join("g12.ckpt.bak"), "mine too").unwrap();
        std::fs::write(folder.join(".g00000200.ckpt.tmp-7"), "a killed write").unwrap();
        remove_all(dir.path()).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&folder)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["g12.ckpt.bak", "notes.txt"]);
    }
}

/// Checkpoint bytes under damage: random bytes, and a real run's checkpoint with bytes of
/// its payload changed under a valid checksum (what a checksum cannot catch). Each decodes
/// and continues for a generation, or is refused in one line; never a panic.
#[cfg(test)]
mod properties {
    use std::sync::OnceLock;

    use super::*;
    use crate::descriptor::Variant;
    use crate::experiment::config::{Config, Preset};
    use crate::search::{worker_pool, Search};
    use proptest::prelude::*;

    /// Payloads of checkpoints of two short runs: a handcoded one and an incremental MLP.
    fn payloads() -> &'static [Vec<u8>] {
        static PAYLOADS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
        PAYLOADS.get_or_init(|| {
            [Variant::Handcoded, Variant::Incremental]
                .into_iter()
                .map(|variant| {
                    let mut config = Config::preset(Preset::Thesis, variant);
                    config.search.encoder = variant
                        .is_learned()
                        .then_some(crate::encoder::EncoderKind::Mlp);
                    config.search.offspring = 20;
                    config.search.initial_population = 30;
                    config.search.training.epochs = 2;
                    config.search.retrain_after = vec![1];
                    let pool = worker_pool(1).unwrap();
                    let mut search =
                        Search::new(config.search.clone(), config.task(), pool).unwrap();
                    search.initialise();
                    for _ in 0..3 {
                        search.step();
                    }
                    let bytes = encode(&Checkpoint {
                        config_toml: Cow::Owned(config.to_toml()),
                        records: Cow::Owned(Vec::new()),
                        log: Cow::Owned(Vec::new()),
                        search: search.state(),
                    });
                    bytes[HEADER..].to_vec()
                })
                .collect()
        })
    }

    /// A payload with a header of the right length and checksum.
    fn framed(payload: &[u8]) -> Vec<u8> {
        let mut bytes = Vec::from(&MAGIC[..]);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        bytes.extend_from_slice(payload);
        bytes
    }

    /// Decodes `bytes` and continues the search they hold for a generation.
    fn continue_from(bytes: &[u8]) -> Result<(), String> {
        let c = decode(bytes, "c").map_err(|e| e.to_string())?;
        let config = Config::parse(&c.config_toml).map_err(|e| e.0)?;
        let pool = worker_pool(1).unwrap();
        let mut search = Search::restore(config.search.clone(), config.task(), pool, c.search)
            .map_err(|e| e.to_string())?;
        search.step();
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_bytes_are_refused(bytes in prop::collection::vec(any::<u8>(), 0..200), magic in any::<bool>()) {
            let bytes = if magic { [&MAGIC[..], &bytes].concat() } else { bytes };
            if let Err(msg) = continue_from(&bytes) {
                prop_assert!(!msg.contains('\n'), "{}", msg);
            }
        }

        #[test]
        fn a_checkpoint_damaged_under_a_valid_checksum_continues_or_is_refused(
            which in 0usize..2,
            edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..4),
        ) {
            let mut payload = payloads()[which].clone();
            for (at, byte, how) in edits {
                let i = at.index(payload.len());
                match how {
                    0 => payload[i] = byte,
                    1 => payload[i] ^= 1 << (byte % 8),
                    _ => payload.truncate(i),
                }
            }
            if let Err(msg) = continue_from(&framed(&payload)) {
                prop_assert!(!msg.is_empty() && !msg.contains('\n'), "{}", msg);
            }
        }
    }
}
