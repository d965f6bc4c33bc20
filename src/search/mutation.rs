//! Polynomial mutation (spec section 6), no crossover.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// How a mutated gene is kept inside its bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Bounding {
    /// Deb's bounded form: δ scales the distance to the bound it moves towards.
    Bounded,
    /// `clip(g + δ)` to the bounds.
    Clip,
}

/// Polynomial mutation operator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mutation {
    /// Distribution index η_m.
    pub eta: f64,
    /// Probability that each gene mutates.
    pub rate: f64,
    pub bounding: Bounding,
}

/// The polynomial perturbation for a uniform draw `u` in [0, 1): δ ∈ [−1, 1], negative for
/// u ≤ 0.5.
pub fn polynomial_delta(u: f64, eta: f64) -> f64 {
    let power = 1.0 / (1.0 + eta);
    if u <= 0.5 {
        (2.0 * u).powf(power) - 1.0
    } else {
        1.0 - (2.0 * (1.0 - u)).powf(power)
    }
}

impl Mutation {
    /// A mutated copy of `genes`, and whether any gene changed (a clone when not).
    pub fn mutate<R: Rng>(
        &self,
        genes: &[f64],
        bounds: (f64, f64),
        rng: &mut R,
    ) -> (Vec<f64>, bool) {
        let (lo, hi) = bounds;
        let mut mutated = false;
        let child = genes
            .iter()
            .map(|&g| {
                if rng.random::<f64>() >= self.rate {
                    return g;
                }
                mutated = true;
                let u = rng.random::<f64>();
                let delta = polynomial_delta(u, self.eta);
                match self.bounding {
                    Bounding::Bounded if u <= 0.5 => g + delta * (g - lo),
                    Bounding::Bounded => g + delta * (hi - g),
                    Bounding::Clip => (g + delta).clamp(lo, hi),
                }
            })
            .collect();
        (child, mutated)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn delta_ends_and_middle() {
        assert_eq!(polynomial_delta(0.0, 10.0), -1.0);
        assert_eq!(polynomial_delta(0.5, 10.0), 0.0);
        assert!(polynomial_delta(1.0 - 1e-16, 10.0) > 0.9);
        // u = 0.25: (0.5)^(1/11) − 1.
        assert!((polynomial_delta(0.25, 10.0) - (0.5f64.powf(1.0 / 11.0) - 1.0)).abs() < 1e-15);
    }

    #[test]
    fn mean_absolute_delta_is_one_twelfth_for_eta_10() {
        // With w = 2u ~ U(0, 1) on each half, E|δ| = 1 − E[w^(1/11)] = 1 − 11/12 = 1/12.
        // Its standard deviation is 0.0767, so 10⁶ draws give a standard error of 8e-5.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 1_000_000;
        let mean = (0..n)
            .map(|_| polynomial_delta(rng.random::<f64>(), 10.0).abs())
            .sum::<f64>()
            / n as f64;
        assert!((mean - 1.0 / 12.0).abs() < 5e-4, "mean |δ| = {mean}");
    }

    #[test]
    fn children_stay_in_bounds_and_clones_are_flagged() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for bounding in [Bounding::Bounded, Bounding::Clip] {
            let m = Mutation {
                eta: 10.0,
                rate: 0.1,
                bounding,
            };
            let bounds = (0.001, 0.999);
            let mut clones = 0;
            let n = 100_000;
            for i in 0..n {
                let parent = [bounds.0 + (i % 7) as f64 * 0.166, 0.999];
                let (child, mutated) = m.mutate(&parent, bounds, &mut rng);
                assert!(
                    child.iter().all(|g| (bounds.0..=bounds.1).contains(g)),
                    "{child:?}"
                );
                if !mutated {
                    assert_eq!(child, parent);
                    clones += 1;
                }
            }
            // 0.9² = 81% of two-gene children are clones.
            assert!((clones as f64 / n as f64 - 0.81).abs() < 0.005);
        }
    }
}
