//! Figures from run directories (spec section 13), as PNG and SVG.
//!
//! [`draw_run`] reads one run directory and draws, into `DIR/figures/`:
//! - `reference`: the reference distribution in ground-truth space;
//! - `ground-truth-g<G>` and `latent-g<G>` for each snapshot `archives/g<G>.csv`, and
//!   `ground-truth-final` and `latent-final` for `archive.csv`: the archive in ground-truth
//!   space and in the space the search worked in (latent only for variants whose descriptor
//!   is not the ground truth, i.e. all but `handcoded`), each point coloured by the rank of
//!   its ground-truth distance from the origin, the same colour in both;
//! - `size`, `klc` (x, y and mean), `coverage`, and `rmse` with its 50-generation moving
//!   average when `metrics.csv` has RMSE values;
//! - `loss-g<G>` for each `training-<G>.csv`: training and validation loss per epoch;
//! - last, `index.txt`: the names of the files drawn, one per line. A folder without it was
//!   not drawn to the end ([`figures_complete`]).
//!
//! [`compare()`] groups several runs by their settings but the seed (a group that shares its
//! variant and encoder with an earlier one is labelled with the keys in which it differs
//! from the first) and draws one figure per metric
//! (`size`, `klc_x`, `klc_y`, `klc_mean`, `coverage`, `rmse`, and the moving averages
//! `klc_mean-ma50`, `rmse-ma50`) with a line per group: a single run's curve, or the median
//! over seeds with the inter-quartile band. It writes `summary.csv` with the groups' final
//! values. Quartiles everywhere interpolate linearly between order statistics, as numpy's
//! default does, so they can be checked against the CSV files with numpy.
//!
//! Scatters are 900 × 800 pixels, curves 1000 × 650. Text uses an embedded DejaVu Sans, so
//! drawing needs no system font libraries. Every file is written atomically (in memory, then
//! a temporary file renamed over the target).

pub mod analyse;
mod compare;
pub mod explore;
pub use compare::CompareError;
mod figure;
mod glyphs;
mod run;
mod run_dir;
mod stats;
pub mod structure;
mod table;

use std::path::{Path, PathBuf};

use anyhow::Result;

/// Draws every figure of the run in `dir` into `dir/figures/` (created if absent) and
/// returns the files written. Reads `config.toml`, `metrics.csv`, `reference.csv`,
/// `archive.csv`, and `archives/g*.csv` and `training-*.csv` where present; an error names
/// the file and what is wrong with it.
pub fn draw_run(dir: &Path) -> Result<Vec<PathBuf>> {
    run::draw_run(dir)
}

/// The file `draw_run` writes into `figures/` after every figure.
pub(crate) const FIGURE_INDEX: &str = "index.txt";

/// Whether the run in `dir` has all its figures: `draw_run` ran to its end.
pub fn figures_complete(dir: &Path) -> bool {
    dir.join("figures").join(FIGURE_INDEX).is_file()
}

/// Draws the comparison figures of the runs in `dirs` and writes `summary.csv` into `out`
/// (created if absent); returns the summary as a text table for the terminal. Reads each
/// run's `config.toml` and `metrics.csv`. Refuses ([`CompareError`]) a run given twice, runs
/// of different tasks, an incomplete run, an `out` inside a run directory, and an `out`
/// that already holds a comparison unless `replace`.
pub fn compare(dirs: &[PathBuf], out: &Path, replace: bool) -> Result<String> {
    compare::compare(dirs, out, replace)
}
