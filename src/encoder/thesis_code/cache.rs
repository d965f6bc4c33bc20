//! The prefix cache: a trie of token prefixes that remembers each step's argmax, so that a
//! step whose prefix was seen before (in an earlier batch, or in another trajectory of the
//! same batch) costs no logits; and the decoding of a batch through it.

use std::collections::HashMap;

use super::Frozen;

/// The prefix trie: node 0 is the empty prefix; `children[(node, token)]` is the node of the
/// prefix extended by `token`, `argmax[node]` the logit id decoded at that prefix's last step.
pub(super) struct Cache {
    limit: usize,
    children: HashMap<(u32, u32), u32>,
    pub(super) argmax: Vec<u32>,
    /// Incremented whenever the cache is emptied, so that a batch that looked nodes up
    /// before does not attach to stale ones.
    epoch: u64,
    pub(super) stats: CacheStats,
}

impl Cache {
    pub(super) fn new(limit: usize) -> Self {
        Self {
            limit,
            children: HashMap::new(),
            argmax: vec![u32::MAX],
            epoch: 0,
            stats: CacheStats::default(),
        }
    }

    pub(super) fn clear(&mut self) {
        self.children = HashMap::new();
        self.argmax.truncate(1);
        self.epoch += 1;
    }
}

/// What the prefix cache did since the [`Frozen`] was made (or its cache last cleared).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Distinct token prefixes held.
    pub nodes: usize,
    /// Steps whose output came from the cache (their prefix was decoded by an earlier batch).
    pub cached: u64,
    /// Steps whose output came from another trajectory of the same batch with that prefix.
    pub shared: u64,
    /// Steps whose logits were computed.
    pub computed: u64,
}

impl CacheStats {
    /// Fraction of the steps decoded without computing their logits.
    pub fn hit_rate(&self) -> f64 {
        let all = self.cached + self.shared + self.computed;
        if all == 0 {
            0.0
        } else {
            (self.cached + self.shared) as f64 / all as f64
        }
    }
}

/// Where a step's output comes from while a batch is decoded.
#[derive(Clone, Copy)]
enum Slot {
    Known(u32),
    Row(usize),
}

/// The parent of a new prefix: a cache node, or another new prefix of the batch (a row).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Parent {
    Node(u32),
    Row(usize),
}

impl Frozen {
    pub(super) fn decode_pass(&self, inputs: &[&[f64]]) -> Vec<Vec<f64>> {
        let tokens: Vec<Vec<u32>> = inputs.iter().map(|v| self.spec.tokens(v)).collect();
        let mut slots: Vec<Vec<Slot>> = tokens
            .iter()
            .map(|t| vec![Slot::Row(usize::MAX); t.len()])
            .collect();

        // Look the prefixes up in the cache: how deep each trajectory is known.
        let (caching, epoch, reached) = {
            let mut cache = self.lock_cache();
            let caching = cache.limit > 0;
            let mut reached = vec![(0usize, 0u32); tokens.len()];
            if caching {
                for (i, seq) in tokens.iter().enumerate() {
                    let mut node = 0;
                    let mut depth = 0;
                    while depth < seq.len() {
                        match cache.children.get(&(node, seq[depth])) {
                            Some(&child) => {
                                slots[i][depth] = Slot::Known(cache.argmax[child as usize]);
                                node = child;
                                depth += 1;
                            }
                            None => break,
                        }
                    }
                    reached[i] = (depth, node);
                    cache.stats.cached += depth as u64;
                }
            }
            (caching, cache.epoch, reached)
        };

        // The new prefixes, each once (a row): its parent, last token, and the trajectory
        // and step whose LSTM run provides its hidden state.
        let mut rows: Vec<(Parent, u32, usize, usize)> = Vec::new();
        let mut index: HashMap<(Parent, u32), usize> = HashMap::new();
        let mut shared = 0u64;
        for (i, seq) in tokens.iter().enumerate() {
            let (depth, node) = reached[i];
            let mut parent = Parent::Node(node);
            for t in depth..seq.len() {
                let key = (parent, seq[t]);
                let r = match caching.then(|| index.get(&key)).flatten() {
                    Some(&r) => {
                        shared += 1;
                        r
                    }
                    None => {
                        rows.push((parent, seq[t], i, t));
                        if caching {
                            index.insert(key, rows.len() - 1);
                        }
                        rows.len() - 1
                    }
                };
                slots[i][t] = Slot::Row(r);
                parent = Parent::Row(r);
            }
        }

        // Hidden states of the rows: one LSTM run per trajectory that owns a row, as far as
        // its last owned step.
        let h = self.spec.hidden;
        let mut states = vec![0.0; rows.len() * h];
        let mut owned: Vec<Vec<(usize, usize)>> = vec![Vec::new(); tokens.len()];
        for (r, &(_, _, i, t)) in rows.iter().enumerate() {
            owned[i].push((t, r));
        }
        for (i, steps) in owned.iter().enumerate() {
            if let Some(&(last, _)) = steps.last() {
                let mut next = steps.iter().peekable();
                self.run_lstm(&tokens[i][..=last], |t, state| {
                    if let Some(&(_, r)) = next.next_if(|&&(s, _)| s == t) {
                        states[r * h..(r + 1) * h].copy_from_slice(state);
                    }
                });
            }
        }
        let argmax = self.argmax_rows(&states);

        if caching {
            self.remember(&rows, &argmax, epoch, shared);
        }

        slots
            .iter()
            .map(|steps| {
                let mut out = vec![0.0; 2 * steps.len()];
                for (t, slot) in steps.iter().enumerate() {
                    let id = match *slot {
                        Slot::Known(id) => id,
                        Slot::Row(r) => argmax[r],
                    };
                    (out[t], out[steps.len() + t]) = self.spec.decode_id(id);
                }
                out
            })
            .collect()
    }

    /// Adds a batch's new prefixes to the cache, parents first (rows are made in that
    /// order). Another thread may have added some meanwhile: same prefix, same value.
    fn remember(
        &self,
        rows: &[(Parent, u32, usize, usize)],
        argmax: &[u32],
        epoch: u64,
        shared: u64,
    ) {
        let mut cache = self.lock_cache();
        cache.stats.shared += shared;
        cache.stats.computed += rows.len() as u64;
        if cache.argmax.len() + rows.len() > cache.limit {
            cache.clear();
        }
        let stale = cache.epoch != epoch;
        let mut node_of: Vec<Option<u32>> = vec![None; rows.len()];
        for (r, &(parent, token, _, _)) in rows.iter().enumerate() {
            let parent = match parent {
                Parent::Node(0) => Some(0),
                Parent::Node(n) => (!stale).then_some(n),
                Parent::Row(p) => node_of[p],
            };
            let Some(parent) = parent else { continue };
            let node = match cache.children.get(&(parent, token)) {
                Some(&node) => node,
                None if cache.argmax.len() < cache.limit => {
                    let node = cache.argmax.len() as u32;
                    cache.argmax.push(argmax[r]);
                    cache.children.insert((parent, token), node);
                    node
                }
                None => continue,
            };
            debug_assert_eq!(cache.argmax[node as usize], argmax[r]);
            node_of[r] = Some(node);
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::encoder::thesis_code::testing::{decoded, naive_ids, refs, tiny, walks};
    use crate::encoder::thesis_code::ThesisCode;

    /// Trajectories sharing prefixes, duplicates, different lengths.
    fn overlapping(seed: u64) -> Vec<Vec<f64>> {
        let base = walks(6, 50, seed);
        let mut out = base.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        for k in 0..30 {
            let mut v = base[k % 6].clone();
            let from = rng.random_range(0..50);
            for x in &mut v[from..50] {
                *x = rng.random_range(-1.0..1.0);
            }
            out.push(v);
        }
        out.push(
            base[0][..20]
                .iter()
                .chain(&base[0][50..70])
                .copied()
                .collect(),
        );
        out
    }

    #[test]
    fn the_cache_never_changes_a_result() {
        let spec = ThesisCode {
            hidden: 8,
            logits: 500,
            ..ThesisCode::default()
        };
        let trajectories = overlapping(2);
        let inputs = refs(&trajectories);
        let plain = Frozen::new(&spec, 9).with_cache_limit(0);
        let expected = plain.decode_batch(&inputs);
        assert_eq!(plain.cache_stats().nodes, 0);
        for (t, o) in trajectories.iter().zip(&expected) {
            assert_eq!(o, &decoded(&spec, &naive_ids(&plain, t)));
        }

        let cached = Frozen::new(&spec, 9);
        assert_eq!(cached.decode_batch(&inputs), expected);
        let first = cached.cache_stats();
        assert!(first.shared > 0 && first.cached == 0);
        assert_eq!(first.nodes as u64, first.computed);
        // Again, all from the cache; then one at a time; then in reverse order.
        assert_eq!(cached.decode_batch(&inputs), expected);
        assert_eq!(cached.cache_stats().computed, first.computed);
        for (v, e) in inputs.iter().zip(&expected) {
            assert_eq!(&cached.decode(v), e);
        }
        let mut reversed = inputs.clone();
        reversed.reverse();
        let mut back = cached.decode_batch(&reversed);
        back.reverse();
        assert_eq!(back, expected);

        // A cache too small for one batch keeps being emptied.
        let small = Frozen::new(&spec, 9).with_cache_limit(40);
        for _ in 0..3 {
            assert_eq!(small.decode_batch(&inputs), expected);
            assert!(small.cache_stats().nodes <= 40);
        }
        for (v, e) in inputs.iter().zip(&expected) {
            assert_eq!(&small.decode(v), e);
        }

        // Threads sharing one cache, each in its own order.
        let shared = Frozen::new(&spec, 9).with_cache_limit(300);
        std::thread::scope(|s| {
            for k in 0..4 {
                let shared = shared.clone();
                let (inputs, expected) = (&inputs, &expected);
                s.spawn(move || {
                    for round in 0..5 {
                        let order: Vec<usize> = (0..inputs.len())
                            .map(|i| (i * (2 * k + 1) + round) % inputs.len())
                            .collect();
                        let batch: Vec<&[f64]> = order.iter().map(|&i| inputs[i]).collect();
                        for (o, &i) in shared.decode_batch(&batch).iter().zip(&order) {
                            assert_eq!(o, &expected[i]);
                        }
                    }
                });
            }
        });
    }

    #[test]
    fn cache_statistics_count_steps() {
        let frozen = Frozen::new(&tiny(), 1);
        let v = walks(1, 50, 3).pop().unwrap();
        frozen.decode_batch(&[&v, &v]);
        let s = frozen.cache_stats();
        assert_eq!((s.cached, s.shared, s.computed, s.nodes), (0, 50, 50, 50));
        frozen.decode_batch(&[&v, &v]);
        assert_eq!(frozen.cache_stats().cached, 100);
        assert!((frozen.cache_stats().hit_rate() - 150.0 / 200.0).abs() < 1e-12);
        frozen.clear_cache();
        assert_eq!(frozen.cache_stats(), CacheStats::default());
    }
}
