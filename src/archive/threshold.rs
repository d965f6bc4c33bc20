//! How the novelty threshold l is set (spec section 8).

use serde::{Deserialize, Serialize};

use super::index::distance;

/// The rule that sets l.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdRule {
    /// l stays at the configured `threshold`.
    Fixed,
    /// Volume-adaptive threshold (8a), `maxdist / √K`; for the `genotype` variant it is
    /// set once from the initial population.
    Vat,
    /// Container-size control (8b): every T generations l moves to bring the archive size
    /// towards a target.
    Csc,
}

/// 8a: `maxdist / √k` with maxdist the largest pairwise distance between the descriptors.
/// Quadratic in their number; it runs on populations, not every generation.
pub fn volume_adaptive(descriptors: &[&[f64]], k: f64) -> f64 {
    let mut maxdist: f64 = 0.0;
    for (i, a) in descriptors.iter().enumerate() {
        for b in &descriptors[i + 1..] {
            maxdist = maxdist.max(distance(a, b));
        }
    }
    maxdist / k.sqrt()
}

/// 8b: one step of container-size control, `l·(1 − α·(target − size))`.
pub fn container_size_control(l: f64, size: usize, alpha: f64, target: usize) -> f64 {
    l * (1.0 - alpha * (target as f64 - size as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vat_of_a_unit_square() {
        let pts: [&[f64]; 4] = [&[0.0, 0.0], &[1.0, 0.0], &[0.0, 1.0], &[1.0, 1.0]];
        let l = volume_adaptive(&pts, 60000.0);
        assert!((l - 2f64.sqrt() / 60000f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn csc_grows_l_when_too_full_and_shrinks_it_when_too_empty() {
        // 12000 members for a target of 10000: l · (1 + 5e-6·2000) = 1.01 l.
        assert!((container_size_control(0.5, 12000, 5e-6, 10000) - 0.505).abs() < 1e-15);
        assert!((container_size_control(0.5, 8000, 5e-6, 10000) - 0.495).abs() < 1e-15);
    }
}
