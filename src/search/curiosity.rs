//! Parent selection by curiosity (spec section 5).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// Curiosity gained by a parent whose offspring entered the archive.
pub const REWARD: f64 = 1.0;
/// Curiosity lost by a parent whose offspring was rejected (or was a dead throw).
pub const PENALTY: f64 = -0.5;

/// How curiosity scores become roulette-wheel weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Weights {
    /// `c + |min c| + 1e-10` (the thesis code adds |min| even when min ≥ 0).
    Thesis,
    /// `c − min(0, min c)`; all-zero weights mean uniform.
    #[value(name = "cully2019")]
    #[serde(rename = "cully2019")]
    Cully2019,
}

impl Weights {
    /// The wheel weight of each score.
    pub fn of(self, curiosity: &[f64]) -> Vec<f64> {
        let min = curiosity.iter().copied().fold(f64::INFINITY, f64::min);
        match self {
            Weights::Thesis => curiosity.iter().map(|c| c + min.abs() + 1e-10).collect(),
            Weights::Cully2019 => {
                let shift = min.min(0.0);
                curiosity.iter().map(|c| c - shift).collect()
            }
        }
    }
}

/// A roulette wheel over the archive's slots, fixed for one generation.
#[derive(Clone, Debug)]
pub struct Wheel {
    /// Running sums of the weights; empty means uniform over `len` slots.
    cumulative: Vec<f64>,
    len: usize,
}

impl Wheel {
    /// The curiosity wheel of these scores.
    pub fn new(curiosity: &[f64], weights: Weights) -> Self {
        Self::from_weights(weights.of(curiosity))
    }

    /// A wheel of these (non-negative) weights; all zero means uniform.
    pub fn from_weights(weights: Vec<f64>) -> Self {
        let len = weights.len();
        let mut total = 0.0;
        let cumulative: Vec<f64> = weights
            .into_iter()
            .map(|w| {
                total += w;
                total
            })
            .collect();
        Self {
            cumulative: if total > 0.0 { cumulative } else { Vec::new() },
            len,
        }
    }

    /// Every one of `len` slots equally likely.
    pub fn uniform(len: usize) -> Self {
        Self {
            cumulative: Vec::new(),
            len,
        }
    }

    /// Draws a slot, each with probability proportional to its weight.
    pub fn spin<R: Rng>(&self, rng: &mut R) -> usize {
        assert!(self.len > 0, "cannot select from an empty archive");
        match self.cumulative.last() {
            None => rng.random_range(0..self.len),
            Some(&total) => {
                let r = rng.random::<f64>() * total;
                self.cumulative
                    .partition_point(|&c| c <= r)
                    .min(self.len - 1)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn thesis_weights_shift_by_the_absolute_minimum() {
        let w = Weights::Thesis.of(&[-1.5, 0.0, 2.0]);
        assert_eq!(w, vec![1e-10, 1.5 + 1e-10, 3.5 + 1e-10]);
        // Even when the minimum is positive it is added.
        let w = Weights::Thesis.of(&[1.0, 3.0]);
        assert_eq!(w, vec![2.0 + 1e-10, 4.0 + 1e-10]);
    }

    #[test]
    fn cully_weights_shift_only_negative_minima() {
        assert_eq!(
            Weights::Cully2019.of(&[-1.5, 0.0, 2.0]),
            vec![0.0, 1.5, 3.5]
        );
        assert_eq!(Weights::Cully2019.of(&[1.0, 3.0]), vec![1.0, 3.0]);
    }

    #[test]
    fn wheel_frequencies_follow_weights() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Weights 0, 1.5, 3.5 (cully2019): expected frequencies 0, 0.3, 0.7.
        let wheel = Wheel::new(&[-1.5, 0.0, 2.0], Weights::Cully2019);
        let mut counts = [0usize; 3];
        let n = 100_000;
        for _ in 0..n {
            counts[wheel.spin(&mut rng)] += 1;
        }
        assert_eq!(counts[0], 0);
        assert!(
            (counts[1] as f64 / n as f64 - 0.3).abs() < 0.01,
            "{counts:?}"
        );
        // All-zero cully2019 weights: uniform.
        let wheel = Wheel::new(&[0.0, 0.0, 0.0, 0.0], Weights::Cully2019);
        let mut counts = [0usize; 4];
        for _ in 0..n {
            counts[wheel.spin(&mut rng)] += 1;
        }
        assert!(counts
            .iter()
            .all(|&c| (c as f64 / n as f64 - 0.25).abs() < 0.01));
    }
}
