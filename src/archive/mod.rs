//! The unstructured archive (spec section 4): a growing set of individuals kept apart by the
//! novelty threshold `l` in descriptor space, with the two insertion rules of the presets.
//! With `use_fitness` both rules also compare the quality Q of a candidate and its nearest
//! member, the task's fitness (spec section 16); without it Q is sferes2's constant −1, under
//! which each rule is section 4's exactly.

pub mod index;
pub mod threshold;

use serde::{Deserialize, Serialize};

use crate::task::Evaluation;
use index::{distance, NeighbourIndex};

/// An archive member, or a candidate for membership.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Individual {
    /// Unique within a run; lets a parent's curiosity be updated only while it is still a
    /// member.
    pub id: u64,
    pub genes: Vec<f64>,
    pub evaluation: Evaluation,
    /// The behaviour descriptor the archive rule works on.
    pub descriptor: Vec<f64>,
    /// Curiosity score (spec section 5); 0 at birth.
    pub curiosity: f64,
    /// Its surprise: the RMSE of its sensory data's reconstruction by the encoder that gave
    /// its descriptor (learned variants; the `surprise` selector reads it).
    pub reconstruction_error: Option<f64>,
}

/// Which insertion rule decides a candidate's fate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// The thesis code: 2 nearest neighbours, with its add-anyway branch.
    Thesis,
    /// sferes2's archive: replace by novelty over k nearest neighbours.
    #[value(name = "cully2019")]
    #[serde(rename = "cully2019")]
    Cully2019,
}

/// What a batch of offspring is compared against (spec section 4, batch semantics).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Batch {
    /// Against the archive as it stood at the generation's start (the thesis code).
    Snapshot,
    /// Each candidate sees the insertions before it (sferes2).
    Sequential,
}

/// The parameters of an insertion rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RuleParams {
    pub rule: Rule,
    /// ε, the tolerance of the replacement tests.
    pub epsilon: f64,
    /// k, the neighbours that define novelty in the `cully2019` rule.
    pub novelty_neighbours: usize,
    /// Whether the rules read the candidates' fitness (spec section 16).
    pub use_fitness: bool,
}

/// The quality every individual has when the rules do not read fitness: sferes2's constant
/// (`this->_value = -1`). It must not be 0, under which `cully2019` never replaces.
const CONSTANT_QUALITY: f64 = -1.0;

/// sferes2's sign, with sgn(0) = +1 (`container/tools.hpp`).
fn sgn(x: f64) -> f64 {
    if x >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// sferes2's exclusive ε-dominance (spec section 16): the candidate (novelty `nc`, quality
/// `qc`) replaces the member (`nn`, `qn`) iff neither score drops by more than ε relative
/// to the member's and the candidate is better on the sum of relative gains. With a
/// constant nonzero Q this is `nc > nn`; never shift Q inside it (it is not
/// shift-invariant).
fn epsilon_dominates(nc: f64, nn: f64, qc: f64, qn: f64, epsilon: f64) -> bool {
    nc >= (1.0 - sgn(nn) * epsilon) * nn
        && qc >= (1.0 - sgn(qn) * epsilon) * qn
        && (nc - nn) * qn.abs() > -(qc - qn) * nn.abs()
}

/// What the rule decided for a candidate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    Add,
    /// Replace the member in this slot.
    Replace(usize),
    Reject,
}

/// What happened to a candidate.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    Added,
    /// The candidate took the slot of this (evicted) member.
    Replaced(Box<Individual>),
    Rejected,
}

impl Outcome {
    /// Added or replaced: the candidate is now a member.
    pub fn accepted(&self) -> bool {
        !matches!(self, Outcome::Rejected)
    }
}

#[derive(Clone, Debug)]
pub struct Archive {
    /// Members by slot; a slot changes hands only by replacement.
    members: Vec<Individual>,
    index: NeighbourIndex,
    params: RuleParams,
    /// The novelty threshold l.
    pub threshold: f64,
}

impl Archive {
    pub fn new(descriptor_dim: usize, params: RuleParams, threshold: f64) -> Self {
        Self {
            members: Vec::new(),
            index: NeighbourIndex::new(descriptor_dim),
            params,
            threshold,
        }
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Length of the descriptors the archive holds.
    pub fn descriptor_dim(&self) -> usize {
        self.index.dim()
    }

    pub fn members(&self) -> &[Individual] {
        &self.members
    }

    pub fn member_mut(&mut self, slot: usize) -> &mut Individual {
        &mut self.members[slot]
    }

    /// Adds a member without the novelty test (the thesis's initial population).
    pub fn push_unchecked(&mut self, individual: Individual) {
        self.index.push(&individual.descriptor);
        self.members.push(individual);
    }

    /// Empties the archive and hands its members back, in slot order.
    pub fn take_members(&mut self) -> Vec<Individual> {
        self.index.clear();
        std::mem::take(&mut self.members)
    }

    /// The quality Q the rules compare: the fitness when they read it, else the constant.
    fn quality(&self, individual: &Individual) -> f64 {
        match individual.evaluation.fitness {
            Some(f) if self.params.use_fitness => f,
            _ => CONSTANT_QUALITY,
        }
    }

    /// The rule's verdict on a candidate against the archive as it stands.
    pub fn decide(&self, candidate: &Individual) -> Decision {
        let (descriptor, quality) = (&candidate.descriptor, self.quality(candidate));
        match self.params.rule {
            Rule::Thesis => self.decide_thesis(descriptor, quality),
            Rule::Cully2019 => self.decide_cully(descriptor, quality),
        }
    }

    /// Rule `thesis` (spec section 4); in the band d1 < l < d2 the better quality wins
    /// first, a tie falling to section 4's test (spec section 16).
    fn decide_thesis(&self, descriptor: &[f64], quality: f64) -> Decision {
        let l = self.threshold;
        if self.len() < 2 {
            return Decision::Add;
        }
        let nn = self.index.nearest(descriptor, 2, None);
        let ((d1, n), (d2, _)) = (nn[0], nn[1]);
        if d1 >= l {
            return Decision::Add;
        }
        if d2 > l {
            let nearest = self.quality(&self.members[n]);
            if quality > nearest {
                return Decision::Replace(n);
            }
            if quality < nearest {
                return Decision::Reject;
            }
            let dn = self.index.nearest(self.index.point(n), 1, Some(n))[0].0;
            // The code adds when the replacement test fails, reporting novelty d2 > l.
            return if d2 >= (1.0 - self.params.epsilon) * dn {
                Decision::Replace(n)
            } else {
                Decision::Add
            };
        }
        Decision::Reject
    }

    /// Rule `cully2019` (spec sections 4 and 16): replacement by ε-dominance on novelty
    /// and quality; with the constant quality it reduces to N(c) > N(n).
    fn decide_cully(&self, descriptor: &[f64], quality: f64) -> Decision {
        let l = self.threshold;
        if self.is_empty() {
            return Decision::Add;
        }
        // One query serves d1, d2 and the candidate's novelty (its k nearest other than n).
        let k = self.params.novelty_neighbours;
        let nn = self.index.nearest(descriptor, k + 1, None);
        let (d1, n) = nn[0];
        if d1 > l {
            return Decision::Add;
        }
        if self.len() == 1 || nn[1].0 < (1.0 - self.params.epsilon) * l {
            return Decision::Reject;
        }
        let novelty_candidate = mean(nn[1..].iter().map(|(d, _)| *d));
        let novelty_nearest = self.novelty(n, k);
        let nearest = self.quality(&self.members[n]);
        let (epsilon, nc, nn) = (self.params.epsilon, novelty_candidate, novelty_nearest);
        if epsilon_dominates(nc, nn, quality, nearest, epsilon) {
            Decision::Replace(n)
        } else {
            Decision::Reject
        }
    }

    /// The novelty of the member in `slot`: its mean distance to its `k` nearest other
    /// members (all of them when fewer; 0 when it is alone).
    pub fn novelty(&self, slot: usize, k: usize) -> f64 {
        let others = self.index.nearest(self.index.point(slot), k, Some(slot));
        if others.is_empty() {
            return 0.0;
        }
        mean(others.iter().map(|(d, _)| *d))
    }

    /// Carries out a decision.
    pub fn apply(&mut self, decision: Decision, candidate: Individual) -> Outcome {
        match decision {
            Decision::Add => {
                self.push_unchecked(candidate);
                Outcome::Added
            }
            Decision::Replace(slot) => {
                self.index.replace(slot, &candidate.descriptor);
                let evicted = std::mem::replace(&mut self.members[slot], candidate);
                Outcome::Replaced(Box::new(evicted))
            }
            Decision::Reject => Outcome::Rejected,
        }
    }

    /// Tries one candidate against the archive as it stands.
    pub fn insert(&mut self, candidate: Individual) -> Outcome {
        let decision = self.decide(&candidate);
        self.apply(decision, candidate)
    }

    /// Inserts candidates one by one in order; with [`Batch::Snapshot`] every verdict is
    /// reached against the archive as it was before the first one (replacements then hit the
    /// slot the snapshot named, as in the thesis code).
    pub fn insert_batch(&mut self, candidates: Vec<Individual>, batch: Batch) -> Vec<Outcome> {
        match batch {
            Batch::Sequential => candidates.into_iter().map(|c| self.insert(c)).collect(),
            Batch::Snapshot => {
                let decisions: Vec<Decision> = candidates.iter().map(|c| self.decide(c)).collect();
                decisions
                    .into_iter()
                    .zip(candidates)
                    .map(|(d, c)| self.apply(d, c))
                    .collect()
            }
        }
    }

    /// The smallest distance between two members (O(n log n) through the index).
    pub fn min_pairwise_distance(&self) -> Option<f64> {
        (0..self.len())
            .filter_map(|s| {
                self.index
                    .nearest(self.index.point(s), 1, Some(s))
                    .first()
                    .copied()
            })
            .map(|(d, _)| d)
            .min_by(f64::total_cmp)
    }

    /// Distance between two members' descriptors.
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        distance(self.index.point(a), self.index.point(b))
    }
}

fn mean(values: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = values.len() as f64;
    values.sum::<f64>() / n
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ind(id: u64, d: &[f64]) -> Individual {
        Individual {
            id,
            genes: vec![],
            evaluation: Evaluation::new(vec![], [0.0, 0.0]),
            descriptor: d.to_vec(),
            curiosity: 0.0,
            reconstruction_error: None,
        }
    }

    fn archive(rule: Rule, l: f64, points: &[[f64; 2]]) -> Archive {
        let mut a = Archive::new(
            2,
            RuleParams {
                rule,
                epsilon: 0.1,
                novelty_neighbours: 15,
                use_fitness: false,
            },
            l,
        );
        for (i, p) in points.iter().enumerate() {
            a.push_unchecked(ind(i as u64, p));
        }
        a
    }

    #[test]
    fn thesis_rule_branches() {
        // Members at x = 0, 1, 3 (l = 1.5 unless stated).
        let a = archive(Rule::Thesis, 1.5, &[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]);
        // Fewer than 2 members: add even on top of the only one.
        let one = archive(Rule::Thesis, 1.5, &[[0.0, 0.0]]);
        assert_eq!(one.decide(&ind(99, &[0.0, 0.0])), Decision::Add);
        // d1 = 1.5 ≥ l: add.
        assert_eq!(a.decide(&ind(99, &[4.5, 0.0])), Decision::Add);
        // At 3.9: d1 = 0.9 (n = slot 2), d2 = 2.9 > l; dn = 2 (slot 2 to slot 1);
        // d2 ≥ 0.9·2: replace slot 2.
        assert_eq!(a.decide(&ind(99, &[3.9, 0.0])), Decision::Replace(2));
        // d1 < l and d2 ≤ l: reject. At 0.5: d1 = d2 = 0.5.
        assert_eq!(a.decide(&ind(99, &[0.5, 0.0])), Decision::Reject);
        // d2 == l exactly is not > l: reject. At -0.5: d1 = 0.5, d2 = 1.5.
        assert_eq!(a.decide(&ind(99, &[-0.5, 0.0])), Decision::Reject);
        // Add-anyway: d1 < l < d2 but d2 < (1 − ε)·dn. Members 0 and 10, l = 4: at 7,
        // d1 = 3 (n = slot 1), d2 = 7, dn = 10, 7 < 9: added although within l of n.
        let b = archive(Rule::Thesis, 4.0, &[[0.0, 0.0], [10.0, 0.0]]);
        assert_eq!(b.decide(&ind(99, &[7.0, 0.0])), Decision::Add);
        // And at 8: d2 = 8 < 9, still add; at 9.5: d2 = 9.5 ≥ 9, replace.
        assert_eq!(b.decide(&ind(99, &[8.0, 0.0])), Decision::Add);
        assert_eq!(b.decide(&ind(99, &[9.5, 0.0])), Decision::Replace(1));
    }

    #[test]
    fn cully_rule_branches() {
        let l = 1.0;
        // Empty: add.
        assert_eq!(
            archive(Rule::Cully2019, l, &[]).decide(&ind(99, &[0.0, 0.0])),
            Decision::Add
        );
        // d1 > l: add; d1 == l is not enough.
        let one = archive(Rule::Cully2019, l, &[[0.0, 0.0]]);
        assert_eq!(one.decide(&ind(99, &[1.01, 0.0])), Decision::Add);
        // Only one member and d1 ≤ l: reject.
        assert_eq!(one.decide(&ind(99, &[1.0, 0.0])), Decision::Reject);
        // Members at 0 and 2: at 1.05, d1 = 0.95 (n = slot 1), d2 = 1.05 ≥ 0.9, so the
        // novelty test runs: N(c) excluding n = 1.05 vs N(n) excluding itself = 2: reject.
        let two = archive(Rule::Cully2019, l, &[[0.0, 0.0], [2.0, 0.0]]);
        assert_eq!(two.decide(&ind(99, &[1.05, 0.0])), Decision::Reject);
        // At 2.5: d1 = 0.5, d2 = 2.5; N(c) = 2.5 > N(n) = 2: replace slot 1.
        assert_eq!(two.decide(&ind(99, &[2.5, 0.0])), Decision::Replace(1));
        // d2 < (1 − ε)·l: reject before any novelty test. Members 0 and 0.5: at 0.3,
        // d2 = 0.3 < 0.9.
        let close = archive(Rule::Cully2019, l, &[[0.0, 0.0], [0.5, 0.0]]);
        assert_eq!(close.decide(&ind(99, &[0.3, 0.0])), Decision::Reject);
        // k = 15 with three members: novelty averages over the 2 available.
        let three = archive(Rule::Cully2019, l, &[[0.0, 0.0], [2.0, 0.0], [5.0, 0.0]]);
        // At 5.6: n = slot 2, N(c) = (3.6 + 5.6)/2 = 4.6 > N(n) = (3 + 5)/2 = 4: replace.
        assert_eq!(three.decide(&ind(99, &[5.6, 0.0])), Decision::Replace(2));
        // At 4.6: N(c) = (2.6 + 4.6)/2 = 3.6 < 4: reject.
        assert_eq!(three.decide(&ind(99, &[4.6, 0.0])), Decision::Reject);
    }

    /// An archive whose rules read fitness, members at `points` with fitness `fitness`.
    fn fit_archive(rule: Rule, l: f64, points: &[([f64; 2], f64)]) -> Archive {
        let mut a = archive(rule, l, &[]);
        a.params.use_fitness = true;
        for (i, (p, f)) in points.iter().enumerate() {
            a.push_unchecked(fit(i as u64, p, *f));
        }
        a
    }

    fn fit(id: u64, d: &[f64], f: f64) -> Individual {
        let mut i = ind(id, d);
        i.evaluation.fitness = Some(f);
        i
    }

    #[test]
    fn thesis_rule_with_fitness_branches() {
        // Members at x = 0, 1, 3 with fitness −4, −2, −5 (l = 1.5).
        let a = fit_archive(
            Rule::Thesis,
            1.5,
            &[([0.0, 0.0], -4.0), ([1.0, 0.0], -2.0), ([3.0, 0.0], -5.0)],
        );
        // d1 ≥ l adds and d2 ≤ l rejects whatever the fitness.
        assert_eq!(a.decide(&fit(9, &[4.5, 0.0], -100.0)), Decision::Add);
        assert_eq!(a.decide(&fit(9, &[0.5, 0.0], 0.0)), Decision::Reject);
        // At 3.9 (band: d1 = 0.9 to slot 2, d2 = 2.9): fitter replaces, less fit is
        // rejected, a tie falls to section 4's test (d2 ≥ 0.9·dn: replace).
        assert_eq!(a.decide(&fit(9, &[3.9, 0.0], -3.0)), Decision::Replace(2));
        assert_eq!(a.decide(&fit(9, &[3.9, 0.0], -5.5)), Decision::Reject);
        assert_eq!(a.decide(&fit(9, &[3.9, 0.0], -5.0)), Decision::Replace(2));
        // Members 0 and 10 (l = 4), candidate at 7: section 4 adds it anyway (d2 = 7 <
        // 0.9·10); with fitness, fitter replaces slot 1, less fit is rejected, a tie adds.
        let b = fit_archive(Rule::Thesis, 4.0, &[([0.0, 0.0], 1.0), ([10.0, 0.0], 2.0)]);
        assert_eq!(b.decide(&fit(9, &[7.0, 0.0], 2.5)), Decision::Replace(1));
        assert_eq!(b.decide(&fit(9, &[7.0, 0.0], 1.5)), Decision::Reject);
        assert_eq!(b.decide(&fit(9, &[7.0, 0.0], 2.0)), Decision::Add);
        // Without use_fitness the same candidates meet section 4's rule.
        let mut off = b.clone();
        off.params.use_fitness = false;
        assert_eq!(off.decide(&fit(9, &[7.0, 0.0], 1.5)), Decision::Add);
    }

    #[test]
    fn cully_rule_with_fitness_branches() {
        let l = 1.0;
        // Members at 0 and 2; a candidate at 2.5 has N(c) = 2.5 > N(n) = 2 (n = slot 1).
        let two = |qn: f64| fit_archive(Rule::Cully2019, l, &[([0.0, 0.0], 0.0), ([2.0, 0.0], qn)]);
        let at = |qc: f64| fit(9, &[2.5, 0.0], qc);
        // Negative Q(n) = −1: sgn = −1, so Q(c) may fall to 1.1·Q(n) = −1.1.
        assert_eq!(two(-1.0).decide(&at(-1.0)), Decision::Replace(1));
        assert_eq!(two(-1.0).decide(&at(-1.09)), Decision::Replace(1));
        assert_eq!(two(-1.0).decide(&at(-1.2)), Decision::Reject);
        // Positive Q(n) = 2: sgn = +1, so Q(c) may fall to 0.9·2 = 1.8.
        assert_eq!(two(2.0).decide(&at(1.85)), Decision::Replace(1));
        assert_eq!(two(2.0).decide(&at(1.75)), Decision::Reject);
        // Q(n) = 0 (sgn(0) = +1): an equal candidate never replaces (0 > 0 fails), a
        // better one does, any worse one is refused.
        assert_eq!(two(0.0).decide(&at(0.0)), Decision::Reject);
        assert_eq!(two(0.0).decide(&at(0.5)), Decision::Replace(1));
        assert_eq!(two(0.0).decide(&at(-0.001)), Decision::Reject);
        // Members at 0, 2, 5: at 4.7, N(c) = (2.7 + 4.7)/2 = 3.7 ≥ 0.9·N(n) = 3.6 but below
        // N(n) = 4 (relative loss 0.075): a relative fitness gain above that replaces.
        let three = fit_archive(
            Rule::Cully2019,
            l,
            &[([0.0, 0.0], -1.0), ([2.0, 0.0], -1.0), ([5.0, 0.0], -1.0)],
        );
        assert_eq!(
            three.decide(&fit(9, &[4.7, 0.0], -0.5)),
            Decision::Replace(2)
        );
        assert_eq!(three.decide(&fit(9, &[4.7, 0.0], -0.95)), Decision::Reject);
        assert_eq!(three.decide(&fit(9, &[4.7, 0.0], -1.0)), Decision::Reject);
        // d1 > l adds, d2 < (1 − ε)·l rejects, whatever the fitness.
        assert_eq!(three.decide(&fit(9, &[7.0, 0.0], -9.0)), Decision::Add);
        let close = fit_archive(
            Rule::Cully2019,
            l,
            &[([0.0, 0.0], -9.0), ([0.5, 0.0], -9.0)],
        );
        assert_eq!(close.decide(&fit(9, &[0.3, 0.0], 0.0)), Decision::Reject);
    }

    #[test]
    fn snapshot_and_sequential_batches_differ() {
        // l = 1, thesis rule, members 0 and 10. Two candidates at 5 and 5.4: in a snapshot
        // both are ≥ l from every member and both are added; sequentially the second is
        // 0.4 from the first (d2 = 4.6 > l, dn of the first = 5, 4.6 ≥ 4.5: replace).
        let cands = || vec![ind(10, &[5.0, 0.0]), ind(11, &[5.4, 0.0])];
        let mut snap = archive(Rule::Thesis, 1.0, &[[0.0, 0.0], [10.0, 0.0]]);
        let out = snap.insert_batch(cands(), Batch::Snapshot);
        assert_eq!(out, vec![Outcome::Added, Outcome::Added]);
        assert_eq!(snap.len(), 4);
        let mut seq = archive(Rule::Thesis, 1.0, &[[0.0, 0.0], [10.0, 0.0]]);
        let out = seq.insert_batch(cands(), Batch::Sequential);
        assert_eq!(out[0], Outcome::Added);
        assert!(matches!(&out[1], Outcome::Replaced(e) if e.id == 10));
        assert_eq!(seq.len(), 3);
        assert_eq!(seq.members()[2].id, 11);
        // Snapshot replacements hit the slot the snapshot named, even when two candidates
        // name the same one: the last one stays.
        let mut snap = archive(Rule::Thesis, 1.0, &[[0.0, 0.0], [10.0, 0.0]]);
        let out = snap.insert_batch(
            vec![ind(20, &[10.2, 0.0]), ind(21, &[10.3, 0.0])],
            Batch::Snapshot,
        );
        assert!(matches!(&out[0], Outcome::Replaced(e) if e.id == 1));
        assert!(matches!(&out[1], Outcome::Replaced(e) if e.id == 20));
        assert_eq!(snap.members()[1].id, 21);
        assert_eq!(snap.len(), 2);
    }

    proptest! {
        #[test]
        fn a_constant_fitness_read_by_the_rules_changes_nothing(
            points in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 1..200),
            l in 0.02f64..0.5,
            constant in prop_oneof![Just(-1.0), Just(3.5), Just(-0.2)],
        ) {
            for rule in [Rule::Thesis, Rule::Cully2019] {
                let mut off = archive(rule, l, &[]);
                let mut on = archive(rule, l, &[]);
                on.params.use_fitness = true;
                for (i, &(x, y)) in points.iter().enumerate() {
                    let a = off.insert(ind(i as u64, &[x, y]));
                    let b = on.insert(fit(i as u64, &[x, y], constant));
                    prop_assert_eq!(a.accepted(), b.accepted());
                }
                let ids = |a: &Archive| a.members().iter().map(|m| m.id).collect::<Vec<_>>();
                prop_assert_eq!(ids(&off), ids(&on));
            }
        }

        #[test]
        fn cully_rule_keeps_members_apart(
            points in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 1..300),
            l in 0.02f64..0.5,
        ) {
            let mut a = archive(Rule::Cully2019, l, &[]);
            for (i, &(x, y)) in points.iter().enumerate() {
                a.insert(ind(i as u64, &[x, y]));
            }
            if let Some(min) = a.min_pairwise_distance() {
                prop_assert!(min >= (1.0 - 0.1) * l - 1e-12, "min {} l {}", min, l);
            }
        }

        #[test]
        fn thesis_rule_never_shrinks_and_keeps_members_off_each_other(
            points in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 1..300),
            l in 0.02f64..0.5,
        ) {
            let mut a = archive(Rule::Thesis, l, &[]);
            let mut before = 0;
            for (i, &(x, y)) in points.iter().enumerate() {
                let outcome = a.insert(ind(i as u64, &[x, y]));
                let grew = usize::from(outcome == Outcome::Added);
                prop_assert_eq!(a.len(), before + grew);
                before = a.len();
            }
            // Every member is a distinct candidate, and ids are unique.
            let mut ids: Vec<u64> = a.members().iter().map(|m| m.id).collect();
            ids.sort_unstable();
            ids.dedup();
            prop_assert_eq!(ids.len(), a.len());
        }
    }
}
