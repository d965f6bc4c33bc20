//! Parent selection (spec sections 5 and 16): which member each child of a generation comes
//! from. `curiosity` is the thesis's and Cully's wheel; the others are the original AURORA
//! code's selectors.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::curiosity::{Weights, Wheel};
use crate::archive::Archive;

/// How parents are drawn (the `selector` setting).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Selector {
    /// The curiosity wheel (spec section 5), weighted as the `curiosity` setting says.
    #[default]
    Curiosity,
    /// Every member equally likely (the AURORA paper's main runs, QDax's only selector).
    Uniform,
    /// A roulette on each member's novelty, its mean distance to its k nearest other
    /// members in descriptor space (k = `novelty_neighbours`).
    Novelty,
    /// A roulette on each member's reconstruction error under the current encoder (learned
    /// variants only).
    Surprise,
    /// One fair coin per generation picks the novelty or the surprise roulette for all of
    /// its children.
    NoveltySurprise,
}

impl Selector {
    /// Whether it reads the encoder's reconstruction errors.
    pub fn needs_encoder(self) -> bool {
        matches!(self, Selector::Surprise | Selector::NoveltySurprise)
    }

    /// The wheel of one generation over `archive`'s slots, with `curiosity` the curiosity
    /// wheel's weighting and `k` the novelty's neighbours. Only `novelty-surprise` draws
    /// from `rng` here (its coin).
    pub fn wheel<R: Rng>(
        self,
        archive: &Archive,
        curiosity: Weights,
        k: usize,
        rng: &mut R,
    ) -> Wheel {
        let members = archive.members();
        let novelty = || (0..members.len()).map(|s| archive.novelty(s, k)).collect();
        let surprise = || {
            members
                .iter()
                .map(|m| {
                    m.reconstruction_error
                        .expect("a learned variant's member has its error")
                })
                .collect()
        };
        let roulette = |scores: Vec<f64>| Wheel::from_weights(Weights::Cully2019.of(&scores));
        match self {
            Selector::Curiosity => {
                let scores: Vec<f64> = members.iter().map(|m| m.curiosity).collect();
                Wheel::new(&scores, curiosity)
            }
            Selector::Uniform => Wheel::uniform(members.len()),
            Selector::Novelty => roulette(novelty()),
            Selector::Surprise => roulette(surprise()),
            Selector::NoveltySurprise => {
                if rng.random_bool(0.5) {
                    roulette(novelty())
                } else {
                    roulette(surprise())
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::archive::{Individual, Rule, RuleParams};
    use crate::task::Evaluation;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Members on the x axis at `xs`, with curiosity 0 and reconstruction errors `errors`.
    fn archive(xs: &[f64], errors: &[f64]) -> Archive {
        let params = RuleParams {
            rule: Rule::Thesis,
            epsilon: 0.1,
            novelty_neighbours: 2,
            use_fitness: false,
        };
        let mut a = Archive::new(2, params, 0.01);
        for (i, (&x, &e)) in xs.iter().zip(errors).enumerate() {
            a.push_unchecked(Individual {
                id: i as u64,
                genes: vec![],
                evaluation: Evaluation::new(vec![], [0.0; 2]),
                descriptor: vec![x, 0.0],
                curiosity: 0.0,
                reconstruction_error: Some(e),
            });
        }
        a
    }

    /// Frequencies of each slot over `n` draws from one generation's wheel.
    fn frequencies(selector: Selector, a: &Archive, n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut counts = vec![0usize; a.len()];
        for _ in 0..n {
            let wheel = selector.wheel(a, Weights::Cully2019, 2, rng);
            counts[wheel.spin(rng)] += 1;
        }
        counts.iter().map(|&c| c as f64 / n as f64).collect()
    }

    #[test]
    fn uniform_draws_every_member_equally_often() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let a = archive(&[0.0, 1.0, 5.0, 6.0], &[0.0; 4]);
        let f = frequencies(Selector::Uniform, &a, 40_000, &mut rng);
        // 4σ of a binomial share at p = 1/4, n = 40 000 is 0.0087.
        assert!(f.iter().all(|p| (p - 0.25).abs() < 0.0087), "{f:?}");
    }

    #[test]
    fn novelty_roulette_weighs_the_mean_distance_to_the_two_nearest() {
        // Members at 0, 1, 3 and 7 (k = 2): novelties (1 + 3)/2 = 2, (1 + 2)/2 = 1.5,
        // (2 + 3)/2 = 2.5, (4 + 6)/2 = 5; shares over 11.
        let a = archive(&[0.0, 1.0, 3.0, 7.0], &[0.0; 4]);
        let novelty: Vec<f64> = (0..4).map(|s| a.novelty(s, 2)).collect();
        assert_eq!(novelty, vec![2.0, 1.5, 2.5, 5.0]);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let f = frequencies(Selector::Novelty, &a, 40_000, &mut rng);
        for (p, w) in f.iter().zip([2.0, 1.5, 2.5, 5.0]) {
            assert!((p - w / 11.0).abs() < 0.01, "{f:?}");
        }
    }

    #[test]
    fn surprise_roulette_weighs_the_reconstruction_errors() {
        // Errors 0, 1 and 3: shares 0, 1/4 and 3/4; all zero: uniform.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = archive(&[0.0, 1.0, 2.0], &[0.0, 1.0, 3.0]);
        let f = frequencies(Selector::Surprise, &a, 40_000, &mut rng);
        assert_eq!(f[0], 0.0);
        assert!(
            (f[1] - 0.25).abs() < 0.01 && (f[2] - 0.75).abs() < 0.01,
            "{f:?}"
        );
        let flat = archive(&[0.0, 1.0], &[0.0, 0.0]);
        let f = frequencies(Selector::Surprise, &flat, 40_000, &mut rng);
        assert!((f[0] - 0.5).abs() < 0.01, "{f:?}");
    }

    #[test]
    fn novelty_surprise_tosses_one_coin_per_generation() {
        // Novelty weighs the slots 5.5, 5 and 9.5 (k = 2), surprise draws only slot 0: each
        // generation's whole batch comes from one roulette.
        let a = archive(&[0.0, 1.0, 10.0], &[1.0, 0.0, 0.0]);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut surprise, generations) = (0, 2000);
        for _ in 0..generations {
            let wheel = Selector::NoveltySurprise.wheel(&a, Weights::Cully2019, 2, &mut rng);
            let batch: Vec<usize> = (0..50).map(|_| wheel.spin(&mut rng)).collect();
            if batch.iter().all(|&s| s == 0) {
                surprise += 1;
            } else {
                // A novelty batch of 50 draws holds slot 2 (missed with p = 0.525^50).
                assert!(batch.contains(&2));
            }
        }
        let share = surprise as f64 / generations as f64;
        assert!((share - 0.5).abs() < 0.045, "{share}");
    }

    #[test]
    fn the_curiosity_selector_is_the_curiosity_wheel() {
        // No draw from the stream to build it, and the wheel of the scores.
        let mut a = archive(&[0.0, 1.0, 2.0], &[0.0; 3]);
        for (slot, c) in [(0, -1.5), (1, 0.0), (2, 2.0)] {
            a.member_mut(slot).curiosity = c;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let before = rng.clone();
        let wheel = Selector::Curiosity.wheel(&a, Weights::Cully2019, 2, &mut rng);
        assert_eq!(rng, before);
        let expected = Wheel::new(&[-1.5, 0.0, 2.0], Weights::Cully2019);
        let (mut r1, mut r2) = (rng.clone(), rng.clone());
        for _ in 0..100 {
            assert_eq!(wheel.spin(&mut r1), expected.spin(&mut r2));
        }
    }
}
