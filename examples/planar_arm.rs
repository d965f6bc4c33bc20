//! A task of your own, outside the crate: a planar two-link arm whose sensory data is its
//! fingertip's path (x, y and the gripper's angle, 25 steps of 3 channels), searched by
//! AURORA with the `incremental` variant and the `lstm` encoder through the ask/tell
//! interface. The encoder sizes itself from the task's declared shape: 3 one-hot tokens per
//! step into the LSTM, 3 values out per step into the section-9 network's 3×25 image.
//!
//! `cargo run --release --example planar_arm` runs 40 generations and prints the archive's
//! growth; `tests/example.rs` runs it on a shorter budget.

use std::error::Error;
use std::f64::consts::PI;
use std::sync::Arc;

use aurora::descriptor::Variant;
use aurora::encoder::EncoderKind;
use aurora::search::settings::Preset;
use aurora::search::{worker_pool, GenerationStats, Search, Settings};
use aurora::task::{Evaluation, GroundTruth, Layout, SensoryShape, Task};

/// Links of length 1: the fingertip reaches anywhere within 2 of the shoulder.
const LINK: f64 = 1.0;
/// Recorded steps of a reach.
const STEPS: usize = 25;

/// The arm: genes are the two joint angles at the start and at the end of a reach, in
/// [-π, π]; the joints move from one to the other along a smooth-step profile. A reach
/// whose fingertip dips below the table (y < -1) is dead.
pub struct PlanarArm;

impl PlanarArm {
    fn fingertip(shoulder: f64, elbow: f64) -> [f64; 3] {
        let gripper = shoulder + elbow;
        [
            LINK * shoulder.cos() + LINK * gripper.cos(),
            LINK * shoulder.sin() + LINK * gripper.sin(),
            gripper,
        ]
    }
}

impl Task for PlanarArm {
    fn genotype_len(&self) -> usize {
        4
    }

    fn gene_bounds(&self) -> (f64, f64) {
        (-PI, PI)
    }

    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let path: Vec<[f64; 3]> = (0..STEPS)
            .map(|t| {
                let s = t as f64 / (STEPS - 1) as f64;
                let w = s * s * (3.0 - 2.0 * s);
                let joint = |i: usize| genes[i] + w * (genes[i + 2] - genes[i]);
                Self::fingertip(joint(0), joint(1))
            })
            .collect();
        if path.iter().any(|p| p[1] < -1.0) {
            return None;
        }
        let last = path[STEPS - 1];
        // Step after step: x0, y0, angle0, x1, …
        let sensory = path.iter().flatten().copied().collect();
        Some(Evaluation::new(sensory, [last[0], last[1]]))
    }

    fn sensory_shape(&self) -> SensoryShape {
        SensoryShape {
            steps: STEPS,
            channels: 3,
            layout: Layout::Interleaved,
        }
    }

    /// Where the reach ends, within the arm's span.
    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["Fingertip final x".into(), "Fingertip final y".into()],
            bounds: [(-2.0, 2.0), (-2.0, 2.0)],
            view: [(-2.1, 2.1), (-2.1, 2.1)],
        })
    }

    fn key(&self) -> String {
        format!("planar-arm-{STEPS}")
    }
}

/// Runs `generations` generations of `incremental` AURORA with a small `lstm` encoder (32
/// hidden units, 10-epoch cap) on the arm, evaluating every asked genotype here, and returns
/// each generation's statistics.
pub fn search_arm(generations: u64) -> Result<Vec<GenerationStats>, Box<dyn Error>> {
    let task: Arc<dyn Task> = Arc::new(PlanarArm);
    let mut settings = Settings::defaults(
        Preset::Thesis,
        Variant::Incremental,
        Some(EncoderKind::Lstm),
        &task.budget(),
    );
    settings.retrain_after = vec![10, 30];
    settings.training.epochs = 10;
    settings.network.hidden = 32;
    let mut search = Search::new(settings, task.clone(), worker_pool(0)?)?;
    let mut stats = Vec::new();
    while search.generation < generations {
        let genotypes = search.ask()?;
        let evaluations = genotypes.iter().map(|g| task.evaluate(g)).collect();
        if let Some(generation) = search.tell(evaluations)? {
            stats.push(generation);
        }
    }
    Ok(stats)
}

#[allow(dead_code)] // `tests/example.rs` includes this file for `search_arm` alone.
fn main() -> Result<(), Box<dyn Error>> {
    for s in search_arm(40)? {
        if s.generation % 5 == 4 || s.dropped.is_some() {
            println!(
                "generation {:>3}: archive {:>4}, l = {:.3e}, rmse {:.4}{}",
                s.generation,
                s.size,
                s.threshold,
                s.rmse.unwrap_or(f64::NAN),
                s.dropped
                    .map(|d| format!(", retrained (dropped {d})"))
                    .unwrap_or_default()
            );
        }
    }
    Ok(())
}
