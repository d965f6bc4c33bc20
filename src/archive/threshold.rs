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

/// 8b: one step of container-size control, `l·(1 − α·(target − size))`, kept within the
/// positive finite numbers (ours: the spec's formula leaves them when α·target ≥ 1 or
/// after enough growth; inside them it is the formula exactly).
pub fn container_size_control(l: f64, size: usize, alpha: f64, target: usize) -> f64 {
    let next = l * (1.0 - alpha * (target as f64 - size as f64));
    if next.is_nan() {
        f64::MIN_POSITIVE
    } else {
        next.clamp(f64::MIN_POSITIVE, f64::MAX)
    }
}

/// When the threshold rule moves l: the one place a search changes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    pub rule: ThresholdRule,
    pub vat_k: f64,
    pub csc_alpha: f64,
    pub csc_period: u64,
    pub csc_target: usize,
}

/// A moment at which l may change.
#[derive(Clone, Copy, Debug)]
pub enum Moment<'a> {
    /// The initial population has its descriptors (all drawn candidates, with
    /// `archive-rule` initialisation, since the rule needs l before they can enter).
    Initial(&'a [&'a [f64]]),
    /// Every member was described anew after a retraining.
    Redescribed(&'a [&'a [f64]]),
    /// Generation `generation` is complete and the archive holds `size` members.
    Generation { generation: u64, size: usize },
    /// The AURORA code's container update is about to re-insert `size` members of a learned
    /// descriptor (`reinsertion = "container-update"`).
    ContainerUpdate { size: usize },
}

impl Schedule {
    /// l after `moment`, from l before it: VAT sets it from descriptors, container-size
    /// control steps it every `csc_period` generations and at each container update;
    /// otherwise it stays.
    pub fn next(&self, l: f64, moment: Moment) -> f64 {
        match (self.rule, moment) {
            (ThresholdRule::Vat, Moment::Initial(d) | Moment::Redescribed(d)) => {
                volume_adaptive(d, self.vat_k)
            }
            (ThresholdRule::Csc, Moment::Generation { generation, size })
                if (generation + 1).is_multiple_of(self.csc_period) =>
            {
                container_size_control(l, size, self.csc_alpha, self.csc_target)
            }
            (ThresholdRule::Csc, Moment::ContainerUpdate { size }) => {
                container_size_control(l, size, self.csc_alpha, self.csc_target)
            }
            _ => l,
        }
    }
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
        // Steps that would leave the positive finite numbers stop at their edge.
        assert_eq!(
            container_size_control(0.5, 200, 1e308, 10000),
            f64::MIN_POSITIVE
        );
        assert_eq!(container_size_control(0.5, 20000, 1e308, 10000), f64::MAX);
        assert_eq!(
            container_size_control(f64::MAX, 20000, 1.0, 10000),
            f64::MAX
        );
    }

    #[test]
    fn the_schedule_moves_l_only_at_its_moments() {
        let pts: [&[f64]; 2] = [&[0.0, 0.0], &[3.0, 4.0]];
        let schedule = |rule| Schedule {
            rule,
            vat_k: 25.0,
            csc_alpha: 0.01,
            csc_period: 10,
            csc_target: 100,
        };
        let vat = schedule(ThresholdRule::Vat);
        // maxdist 5 over √25.
        assert_eq!(vat.next(0.3, Moment::Initial(&pts)), 1.0);
        assert_eq!(vat.next(0.3, Moment::Redescribed(&pts)), 1.0);
        let done = |generation| Moment::Generation {
            generation,
            size: 50,
        };
        assert_eq!(vat.next(0.3, done(9)), 0.3);
        let csc = schedule(ThresholdRule::Csc);
        assert_eq!(csc.next(0.3, Moment::Initial(&pts)), 0.3);
        assert_eq!(csc.next(0.3, done(8)), 0.3);
        // After the 10th generation (index 9): 0.3·(1 − 0.01·(100 − 50)).
        assert_eq!(csc.next(0.3, done(9)), 0.3 * (1.0 - 0.01 * 50.0));
        let fixed = schedule(ThresholdRule::Fixed);
        assert_eq!(fixed.next(0.3, Moment::Redescribed(&pts)), 0.3);
    }
}
