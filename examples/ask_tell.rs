//! A task of your own, searched by ask and tell: a point steered by 5 velocities held
//! 5 steps each, whose sensory data is its path (25 steps of x, y). `cargo run --release
//! --example ask_tell`; the crate's first documentation page and `docs/library.md` show
//! this file, and `tests/example.rs` runs it.

use std::error::Error;
use std::sync::Arc;

use aurora::descriptor::Variant;
use aurora::encoder::EncoderKind;
use aurora::search::settings::Preset;
use aurora::search::{worker_pool, Search, Settings};
use aurora::task::{Evaluation, GroundTruth, Layout, SensoryShape, Task};

pub struct Point;

impl Task for Point {
    fn genotype_len(&self) -> usize {
        10 // five (vx, vy) pairs
    }

    fn gene_bounds(&self) -> (f64, f64) {
        (-1.0, 1.0)
    }

    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let (mut x, mut y, mut path) = (0.0, 0.0, Vec::with_capacity(50));
        for step in 0..25 {
            x += genes[2 * (step / 5)] / 25.0;
            y += genes[2 * (step / 5) + 1] / 25.0;
            path.extend([x, y]);
        }
        Some(Evaluation::new(path, [x, y])) // sensory data, ground truth
    }

    fn sensory_shape(&self) -> SensoryShape {
        SensoryShape {
            steps: 25,
            channels: 2,
            layout: Layout::Interleaved,
        }
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["final x".into(), "final y".into()],
            bounds: [(-1.0, 1.0), (-1.0, 1.0)],
            view: [(-1.1, 1.1), (-1.1, 1.1)],
        })
    }

    fn key(&self) -> String {
        "point-5x5".into()
    }
}

/// Runs `generations` of incremental AURORA with the `ae` encoder.
pub fn search(generations: u64) -> Result<Search, Box<dyn Error>> {
    let task: Arc<dyn Task> = Arc::new(Point);
    let variant = Variant::Incremental;
    let settings = Settings::for_task(
        Preset::Thesis,
        variant,
        Some(EncoderKind::Ae),
        task.as_ref(),
        generations,
    );
    let mut search = Search::new(settings, task.clone(), worker_pool(0)?)?;
    while search.generation < generations {
        let genotypes = search.ask()?; // Vec<Vec<f64>>
        let evaluations = genotypes.iter().map(|g| task.evaluate(g)).collect();
        if let Some(stats) = search.tell(evaluations)? {
            println!(
                "generation {}: archive {}, l = {:.4}",
                stats.generation, stats.size, stats.threshold
            );
        }
    }
    Ok(search)
}

#[allow(dead_code)] // `tests/example.rs` includes this file for `search` alone.
fn main() -> Result<(), Box<dyn Error>> {
    let search = search(50)?;
    println!("{} controllers", search.archive.len());
    Ok(())
}
