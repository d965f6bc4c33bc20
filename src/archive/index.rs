//! A nearest-neighbour index over the archive's slots: a balanced kd-tree rebuilt now and then,
//! plus a short list of recent changes that queries scan directly.
//!
//! Why not a kd-tree crate: the archive needs k-nearest queries that can exclude one slot, a
//! run-time dimension (2 for the ballistic descriptors, 8 for air-hockey genotypes, any latent
//! size), in-place replacement of a slot's point, and no failure mode on many identical points
//! (learned descriptors can coincide; `kiddo`'s mutable tree panics when more than a bucket's
//! worth of items share one position). A static tree over a snapshot plus a pending list gives
//! all of that: each generation changes a few hundred slots at most, so the list stays short,
//! and the tree is rebuilt (O(n log n)) only when it grows past ~2√n.
//!
//! Results are exact and deterministic: neighbours are ordered by (distance, slot), and a
//! subtree is skipped only when it cannot hold a point at or below the current k-th distance,
//! so ties resolve to the smaller slot whatever the tree's shape.

/// Ranges at most this long are scanned instead of split.
const LEAF: usize = 8;

#[derive(Clone, Debug, Default)]
pub struct NeighbourIndex {
    dim: usize,
    /// Current coordinates, slot-major.
    points: Vec<f64>,
    /// Slots in tree order.
    tree_slots: Vec<u32>,
    /// Coordinates of `tree_slots`, in tree order.
    tree_points: Vec<f64>,
    /// Split dimension of the node stored at each tree position.
    split_dims: Vec<u16>,
    /// Per slot: its tree entry still holds its current point.
    fresh: Vec<bool>,
    /// Slots whose current point is not in the tree.
    pending: Vec<u32>,
}

/// The k best (squared distance, slot) pairs seen so far, sorted.
struct Best {
    k: usize,
    items: Vec<(f64, u32)>,
}

impl Best {
    fn worst(&self) -> f64 {
        if self.items.len() < self.k {
            f64::INFINITY
        } else {
            self.items[self.k - 1].0
        }
    }

    fn offer(&mut self, d2: f64, slot: u32) {
        let key = (d2, slot);
        if self.items.len() == self.k && key >= self.items[self.k - 1] {
            return;
        }
        let at = self.items.partition_point(|&item| item < key);
        self.items.insert(at, key);
        self.items.truncate(self.k);
    }
}

impl NeighbourIndex {
    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            ..Self::default()
        }
    }

    /// Dimension of the points.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of slots indexed.
    pub fn len(&self) -> usize {
        self.fresh.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fresh.is_empty()
    }

    /// The current point of a slot.
    pub fn point(&self, slot: usize) -> &[f64] {
        &self.points[slot * self.dim..(slot + 1) * self.dim]
    }

    /// Adds a point as the next slot.
    pub fn push(&mut self, point: &[f64]) {
        assert_eq!(point.len(), self.dim, "descriptor dimension mismatch");
        let slot = self.fresh.len() as u32;
        self.points.extend_from_slice(point);
        self.fresh.push(false);
        self.pending.push(slot);
        self.maybe_rebuild();
    }

    /// Moves a slot to a new point.
    pub fn replace(&mut self, slot: usize, point: &[f64]) {
        assert_eq!(point.len(), self.dim, "descriptor dimension mismatch");
        self.points[slot * self.dim..(slot + 1) * self.dim].copy_from_slice(point);
        if self.fresh[slot] {
            self.fresh[slot] = false;
            self.pending.push(slot as u32);
        }
        self.maybe_rebuild();
    }

    pub fn clear(&mut self) {
        *self = Self::new(self.dim);
    }

    /// The `k` nearest slots to `query` (Euclidean distance, slot), nearest first, ties by
    /// slot; `exclude` is never returned.
    pub fn nearest(&self, query: &[f64], k: usize, exclude: Option<usize>) -> Vec<(f64, usize)> {
        if k == 0 {
            return Vec::new();
        }
        let mut best = Best {
            k,
            items: Vec::with_capacity(k + 1),
        };
        let exclude = exclude.map(|s| s as u32);
        if !self.tree_slots.is_empty() {
            self.search(0, self.tree_slots.len(), query, exclude, &mut best);
        }
        for &slot in &self.pending {
            if Some(slot) != exclude {
                best.offer(squared_distance(query, self.point(slot as usize)), slot);
            }
        }
        best.items
            .into_iter()
            .map(|(d2, s)| (d2.sqrt(), s as usize))
            .collect()
    }

    fn visit(&self, pos: usize, query: &[f64], exclude: Option<u32>, best: &mut Best) {
        let slot = self.tree_slots[pos];
        if self.fresh[slot as usize] && Some(slot) != exclude {
            let p = &self.tree_points[pos * self.dim..(pos + 1) * self.dim];
            best.offer(squared_distance(query, p), slot);
        }
    }

    fn search(&self, lo: usize, hi: usize, query: &[f64], exclude: Option<u32>, best: &mut Best) {
        if hi - lo <= LEAF {
            for pos in lo..hi {
                self.visit(pos, query, exclude, best);
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let d = self.split_dims[mid] as usize;
        let diff = query[d] - self.tree_points[mid * self.dim + d];
        self.visit(mid, query, exclude, best);
        let (near, far) = if diff <= 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, query, exclude, best);
        // Points across the split are at least |diff| away; keep ties (strict test).
        if diff * diff <= best.worst() {
            self.search(far.0, far.1, query, exclude, best);
        }
    }

    fn maybe_rebuild(&mut self) {
        let limit = 32.max(2 * (self.len() as f64).sqrt() as usize);
        if self.pending.len() > limit {
            self.rebuild();
        }
    }

    /// Rebuilds the tree over every slot's current point.
    fn rebuild(&mut self) {
        let n = self.len();
        let mut order: Vec<u32> = (0..n as u32).collect();
        self.split_dims = vec![0; n];
        self.build(&mut order, 0);
        self.tree_points = Vec::with_capacity(n * self.dim);
        for &slot in &order {
            let p = &self.points[slot as usize * self.dim..(slot as usize + 1) * self.dim];
            self.tree_points.extend_from_slice(p);
        }
        self.tree_slots = order;
        self.fresh.iter_mut().for_each(|f| *f = true);
        self.pending.clear();
    }

    /// Arranges `order` (a range starting at tree position `offset`) into kd-tree order,
    /// splitting each range at its median along its widest dimension.
    fn build(&mut self, order: &mut [u32], offset: usize) {
        if order.len() <= LEAF {
            return;
        }
        let dim = self.dim;
        let points = &self.points;
        let coord = |slot: u32, d: usize| points[slot as usize * dim + d];
        let widest = (0..dim)
            .map(|d| {
                let (lo, hi) = order
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |acc, &s| {
                        (acc.0.min(coord(s, d)), acc.1.max(coord(s, d)))
                    });
                hi - lo
            })
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (d, spread)| {
                if spread > best.1 {
                    (d, spread)
                } else {
                    best
                }
            })
            .0;
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| {
            coord(a, widest)
                .total_cmp(&coord(b, widest))
                .then(a.cmp(&b))
        });
        self.split_dims[offset + mid] = widest as u16;
        let (left, rest) = order.split_at_mut(mid);
        self.build(left, offset);
        self.build(&mut rest[1..], offset + mid + 1);
    }
}

pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    squared_distance(a, b).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The k nearest by brute force, ordered by (distance, slot).
    fn brute(
        points: &[Vec<f64>],
        q: &[f64],
        k: usize,
        exclude: Option<usize>,
    ) -> Vec<(f64, usize)> {
        let mut all: Vec<(f64, usize)> = points
            .iter()
            .enumerate()
            .filter(|(s, _)| Some(*s) != exclude)
            .map(|(s, p)| (squared_distance(q, p), s))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(k);
        all.into_iter().map(|(d, s)| (d.sqrt(), s)).collect()
    }

    #[test]
    fn many_identical_points_are_fine() {
        let mut index = NeighbourIndex::new(2);
        for _ in 0..500 {
            index.push(&[0.5, 0.5]);
        }
        index.push(&[0.6, 0.5]);
        let got = index.nearest(&[0.5, 0.5], 3, Some(0));
        assert_eq!(got, vec![(0.0, 1), (0.0, 2), (0.0, 3)]);
        let far = index.nearest(&[0.7, 0.5], 1, None);
        assert_eq!(far[0].1, 500);
    }

    proptest! {
        #[test]
        fn matches_brute_force(
            coords in prop::collection::vec((0u8..20, 0u8..20, 0u8..20), 1..400),
            edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..20, 0u8..20, 0u8..20), 0..100),
            queries in prop::collection::vec((0u8..20, 0u8..20, 0u8..20), 1..20),
            k in 1usize..20,
            dim in 1usize..4,
        ) {
            // Coarse integer coordinates make ties and duplicates common.
            let cut = |t: (u8, u8, u8)| [t.0 as f64 / 4.0, t.1 as f64 / 4.0, t.2 as f64 / 4.0][..dim].to_vec();
            let mut points: Vec<Vec<f64>> = Vec::new();
            let mut index = NeighbourIndex::new(dim);
            for &c in &coords {
                points.push(cut(c));
                index.push(points.last().unwrap());
            }
            for &(slot, a, b, c) in &edits {
                let s = slot.index(points.len());
                points[s] = cut((a, b, c));
                index.replace(s, &points[s]);
            }
            for (qi, &q) in queries.iter().enumerate() {
                let q = cut(q);
                let exclude = (qi % 2 == 0).then_some(qi % points.len());
                prop_assert_eq!(index.nearest(&q, k, exclude), brute(&points, &q, k, exclude));
            }
        }
    }
}
