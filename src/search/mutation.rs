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
    /// The thesis code's operator (spec section 14): Deb's left-hand step, but the
    /// right-hand δ is `1 − 2(1−u)^(1/(1+η))` (an operator-precedence slip: almost every
    /// "right" move jumps left), and a child outside the bounds is illegal (the search
    /// discards it unevaluated, as the code's `is_indiv_legal` does).
    ThesisCode,
}

/// A mutated genotype.
#[derive(Clone, Debug, PartialEq)]
pub struct Mutant {
    pub genes: Vec<f64>,
    /// Whether any gene changed (a clone when not).
    pub mutated: bool,
    /// Whether every gene is within the bounds (always so but for [`Bounding::ThesisCode`]).
    pub legal: bool,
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

/// The thesis code's right-hand step, `1 - (2 * ((1-u))**(1/(1+ETA)))`: 1 − 2(1−u)^(1/(1+η)).
pub fn thesis_code_right_delta(u: f64, eta: f64) -> f64 {
    1.0 - 2.0 * (1.0 - u).powf(1.0 / (1.0 + eta))
}

impl Mutation {
    /// A mutated copy of `genes`.
    pub fn mutate<R: Rng>(&self, genes: &[f64], bounds: (f64, f64), rng: &mut R) -> Mutant {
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
                    Bounding::Bounded | Bounding::ThesisCode if u <= 0.5 => g + delta * (g - lo),
                    Bounding::Bounded => g + delta * (hi - g),
                    Bounding::ThesisCode => g + thesis_code_right_delta(u, self.eta) * (hi - g),
                    Bounding::Clip => (g + delta).clamp(lo, hi),
                }
            })
            .collect::<Vec<f64>>();
        let legal =
            self.bounding != Bounding::ThesisCode || child.iter().all(|g| (lo..=hi).contains(g));
        Mutant {
            genes: child,
            mutated,
            legal,
        }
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
                let Mutant {
                    genes: child,
                    mutated,
                    legal,
                } = m.mutate(&parent, bounds, &mut rng);
                assert!(
                    legal && child.iter().all(|g| (bounds.0..=bounds.1).contains(g)),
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

    #[test]
    fn the_thesis_codes_right_step_jumps_left_and_its_strays_are_illegal() {
        // u = 0.75: 1 − 2·0.25^(1/11) (Deb's would be 1 − 0.5^(1/11) > 0).
        let d = thesis_code_right_delta(0.75, 10.0);
        assert_eq!(d, 1.0 - 2.0 * 0.25f64.powf(1.0 / 11.0));
        assert!(d < -0.7 && polynomial_delta(0.75, 10.0) > 0.0);
        // Every right-hand draw but those with (1 − u) below 2^-11 moves left.
        assert!(thesis_code_right_delta(0.5 + 1e-9, 10.0) < -0.87);
        let m = Mutation {
            eta: 10.0,
            rate: 1.0,
            bounding: Bounding::ThesisCode,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let bounds = (0.001, 0.999);
        let (mut illegal, n) = (0, 100_000);
        for _ in 0..n {
            let child = m.mutate(&[0.3, 0.3], bounds, &mut rng);
            let inside = child
                .genes
                .iter()
                .all(|g| (bounds.0..=bounds.1).contains(g));
            assert_eq!(child.legal, inside);
            illegal += usize::from(!child.legal);
        }
        // A right move from 0.3 lands at 0.3 + δ·0.699 below 0.001 when δ < d0 = −0.299/0.699,
        // i.e. 1 − u > ((1 − d0)/2)^11: a gene is illegal with p = 0.5 − ((1 − d0)/2)^11
        // (0.4755), a two-gene child with 1 − (1 − p)² (72.5%).
        let d0 = (bounds.0 - 0.3) / (bounds.1 - 0.3);
        let p = 0.5 - ((1.0 - d0) / 2.0).powi(11);
        let expected = 1.0 - (1.0 - p) * (1.0 - p);
        assert!(
            (illegal as f64 / n as f64 - expected).abs() < 0.005,
            "{illegal} vs {expected}"
        );
    }
}
