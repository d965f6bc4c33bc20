//! aurora: AURORA quality-diversity search (Cully 2019) and its recurrent-encoder extension.
//!
//! AURORA keeps an archive of controllers whose behaviours differ, where a behaviour's
//! descriptor is the latent code an autoencoder gives its sensory data, and the
//! autoencoder is trained again and again during the run on the archive's own data. The
//! specification this crate implements is `docs/spec/ALGORITHM.md`; the `aurora` binary,
//! the Python package `aurora_qd` and this library share one core.
//!
//! # From a task to a run
//!
//! 1. **A task** implements [`task::Task`]: how many genes a controller has and their
//!    bounds, [`Task::evaluate`](task::Task::evaluate) (genes to an
//!    [`Evaluation`](task::Evaluation): the sensory data, a ground truth the metrics read,
//!    and optionally a fitness, or `None` for a dead controller), the sensory data's
//!    [`SensoryShape`](task::SensoryShape) and a [`key`](task::Task::key). The built-in
//!    tasks are [`task::ballistic`], [`task::air_hockey`] and [`task::maze`].
//! 2. **Settings** come from a preset: [`Settings::for_task`](search::Settings::for_task)
//!    adapts them to a task of your own (the novelty threshold from the data, the
//!    retraining schedule scaled to the generations); [`Settings::defaults`](search::Settings::defaults)
//!    are the thesis's.
//! 3. **The search**, [`search::Search`], is an ask/tell loop:
//!    [`ask`](search::Search::ask) gives genotypes, [`tell`](search::Search::tell) takes one
//!    `Option<Evaluation>` each and returns the generation's
//!    [`GenerationStats`](search::GenerationStats); training, re-encoding and the
//!    threshold rules happen inside `tell`. [`step`](search::Search::step) does all three
//!    with the search's own task, in parallel.
//! 4. **A run directory**: [`experiment::RunDirectory`] records a search of your own as
//!    `aurora run` records its runs (metrics, archive, snapshots, models, figures), which
//!    `aurora plot`, `compare` and `analyse shuffle` read; [`experiment::run`] is
//!    `aurora run` itself, from an [`experiment::config::Config`].
//!
//! `examples/ask_tell.rs`, compiled by `cargo test` and run by `tests/example.rs`:
//!
//! ```no_run
#![doc = include_str!("../examples/ask_tell.rs")]
//! ```
//!
//! The layout follows the algorithm: [`task`] evaluates genotypes, [`descriptor`] turns
//! evaluations into behaviour descriptors, [`archive`] keeps the novel ones, [`search`]
//! selects and mutates parents and runs generations, [`metrics`] scores an archive against a
//! reference distribution, and [`experiment`] holds the configuration, the run directory and
//! the benchmark. The `aurora` binary is a thin CLI over [`experiment`].

// Every unsafe operation sits in its own block with the reason it is sound.
#![deny(unsafe_op_in_unsafe_fn)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod archive;
pub mod descriptor;
pub mod encoder;
pub mod experiment;
pub mod files;
pub mod metrics;
pub mod plot;
pub mod search;
pub mod task;

/// An error in what the user asked for (a flag, a config value, a file, an output
/// directory): the binary prints it on one line and exits with status 2.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);
