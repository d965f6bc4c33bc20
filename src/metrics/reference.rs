//! The reference distribution of ground truths that KLC and coverage compare against
//! (spec section 12), and its on-disk cache.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::archive::{Archive, Individual, Rule, RuleParams};
use crate::files::{atomic_write, format_f64};
use crate::task::Task;

/// How the reference is built: the task's genotype design of size `grid` (a `grid`×`grid`
/// grid for the ballistic task, `grid` uniform random genotypes from `seed` for
/// air-hockey; dead throws excluded), shuffled with `seed`, inserted sequentially in
/// ground-truth space with rule `thesis` at l = `threshold`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSpec {
    pub grid: usize,
    pub threshold: f64,
    pub seed: u64,
    pub epsilon: f64,
}

/// Builds the reference distribution from scratch, evaluating the design in parallel (the
/// result does not depend on the thread count).
pub fn build(task: &dyn Task, spec: &ReferenceSpec) -> Vec<[f64; 2]> {
    use rayon::prelude::*;
    let mut grounds: Vec<[f64; 2]> = task
        .design(spec.grid, spec.seed)
        .par_iter()
        .filter_map(|g| task.evaluate(g))
        .map(|e| e.ground_truth)
        .collect();
    grounds.shuffle(&mut ChaCha8Rng::seed_from_u64(spec.seed));
    let params = RuleParams {
        rule: Rule::Thesis,
        epsilon: spec.epsilon,
        novelty_neighbours: 2,
        use_fitness: false,
    };
    let mut archive = Archive::new(2, params, spec.threshold);
    for (id, gt) in grounds.into_iter().enumerate() {
        archive.insert(Individual {
            id: id as u64,
            genes: Vec::new(),
            evaluation: crate::task::Evaluation::new(Vec::new(), gt),
            descriptor: gt.to_vec(),
            curiosity: 0.0,
            reconstruction_error: None,
        });
    }
    archive
        .members()
        .iter()
        .map(|m| m.evaluation.ground_truth)
        .collect()
}

/// The reference as CSV, columns `gt0,gt1`.
pub fn to_csv(points: &[[f64; 2]]) -> String {
    let mut out = String::from("gt0,gt1\n");
    for p in points {
        out.push_str(&format!("{},{}\n", format_f64(p[0]), format_f64(p[1])));
    }
    out
}

/// Parses a reference CSV written by [`to_csv`].
pub fn from_csv(text: &str) -> Result<Vec<[f64; 2]>> {
    let mut lines = text.lines();
    anyhow::ensure!(lines.next() == Some("gt0,gt1"), "header is not `gt0,gt1`");
    lines
        .enumerate()
        .map(|(i, line)| {
            let mut cols = line.split(',');
            let mut next = || -> Result<f64> {
                cols.next()
                    .context("missing column")?
                    .parse::<f64>()
                    .with_context(|| format!("line {}: not a number", i + 2))
            };
            let p = [next()?, next()?];
            anyhow::ensure!(cols.next().is_none(), "line {}: more than 2 columns", i + 2);
            Ok(p)
        })
        .collect()
}

/// Where the cache lives: `$AURORA_CACHE_DIR`, else `$XDG_CACHE_HOME/aurora`, else
/// `~/.cache/aurora`, else `.aurora-cache` in the working directory.
pub fn cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("AURORA_CACHE_DIR") {
        return dir.into();
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME") {
        return Path::new(&dir).join("aurora");
    }
    if let Some(home) = std::env::var_os("HOME") {
        return Path::new(&home).join(".cache").join("aurora");
    }
    PathBuf::from(".aurora-cache")
}

/// The reference for `task`, read from the cache when an intact copy is there, else built
/// and cached. `key` names the task and every parameter the reference depends on.
pub fn cached(task: &dyn Task, key: &str, spec: &ReferenceSpec) -> Result<Vec<[f64; 2]>> {
    let path = cache_dir().join(format!("reference-{key}.csv"));
    if let Ok(text) = std::fs::read_to_string(&path) {
        match from_csv(&text) {
            Ok(points) if !points.is_empty() => return Ok(points),
            _ => eprintln!(
                "warning: cached reference {} is unreadable; rebuilding it",
                path.display()
            ),
        }
    }
    let points = build(task, spec);
    // An empty reference (settings under which nothing lives) is not cached: a cached
    // file without points reads as damaged.
    if points.is_empty() {
        return Ok(points);
    }
    // The cache is an optimisation: failing to write it must not stop a run.
    if let Err(e) = std::fs::create_dir_all(cache_dir())
        .map_err(anyhow::Error::from)
        .and_then(|_| atomic_write(&path, to_csv(&points).as_bytes()))
    {
        eprintln!(
            "warning: cannot cache the reference at {}: {e:#}",
            path.display()
        );
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::ballistic::Ballistic;
    use crate::task::genotype_grid_2d;

    #[test]
    fn reference_is_thinned_deterministic_and_round_trips() {
        let task = Ballistic::thesis();
        let spec = ReferenceSpec {
            grid: 60,
            threshold: 0.01,
            seed: 3,
            epsilon: 0.1,
        };
        let live = genotype_grid_2d(task.gene_bounds(), 60)
            .iter()
            .filter(|g| task.evaluate(g).is_some())
            .count();
        let a = build(&task, &spec);
        // Grid points closer than l in ground-truth space are thinned out.
        assert!(!a.is_empty() && a.len() < live, "{} of {live}", a.len());
        assert_eq!(a, build(&task, &spec));
        assert_eq!(from_csv(&to_csv(&a)).unwrap(), a);
        assert!(from_csv("gt0,gt1\n0.5,x\n").is_err());
        assert!(from_csv("a,b\n").is_err());
    }
}
