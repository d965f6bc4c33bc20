//! aurora: AURORA quality-diversity search (Cully 2019) and its recurrent-encoder extension.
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
