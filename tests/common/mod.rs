//! Helpers shared by the integration tests: the `aurora` binary with one reference cache
//! for the whole test run, away from the user's.

// Each test file uses its own subset of these.
#![allow(dead_code)]

use std::collections::HashSet;
use std::path::Path;
use std::process::{Command, Output};

/// The binary with `args`, not yet started.
pub fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aurora"));
    c.args(args).env(
        "AURORA_CACHE_DIR",
        Path::new(env!("CARGO_TARGET_TMPDIR")).join("aurora-cache"),
    );
    c
}

/// Runs the binary and insists that it succeeds.
pub fn run_ok(args: &[&str]) -> Output {
    let out = command(args).output().expect("the aurora binary runs");
    assert!(
        out.status.success(),
        "aurora {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A file of a run directory.
pub fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A metrics.csv line without column 12, the wall-clock `seconds` (the one column that
/// differs between two runs of one configuration).
pub fn without_seconds(line: &str) -> String {
    let mut cols: Vec<&str> = line.split(',').collect();
    cols.remove(12);
    cols.join(",")
}

/// Decodes an RGB PNG; returns its size and the set of its colours.
pub fn png_colours(path: &Path) -> ((u32, u32), HashSet<[u8; 3]>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{} is not a PNG: {e}", path.display()));
    let mut pixels = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(frame.color_type, png::ColorType::Rgb, "{}", path.display());
    let colours = pixels[..frame.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    ((frame.width, frame.height), colours)
}

/// Runs `aurora run` with `args` and an `--out` in a fresh directory, and insists on a
/// refusal: exit status 2, one line of error containing `needle`, no run directory.
pub fn refused_run(args: &[&str], needle: &str) {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("x");
    let mut all = vec!["run"];
    all.extend(args);
    all.extend(["--out", dir.to_str().unwrap()]);
    let out = command(&all).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!dir.exists());
}
