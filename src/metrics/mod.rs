//! Metrics recorded every generation (spec section 12): KLC in its thesis and joint forms and
//! coverage, all on ground-truth histograms, plus the reference distribution they compare to;
//! and the quality-diversity metrics of spec section 16 on a ground-truth grid ([`quality`]).

pub mod quality;
pub mod reference;

/// Bins per ground-truth dimension, on [-1, 1].
pub const BINS: usize = 30;
/// What an empty bin's probability is set to, so the logarithms stay finite.
pub const EMPTY_BIN: f64 = 1e-8;

/// Counts of ground-truth points in 30 bins per dimension and in the 30×30 joint grid, kept
/// up to date point by point so that a generation's metrics cost O(bins), not O(archive).
///
/// The bins span the task's declared ground-truth bounds ([-1, 1]² for both built-in
/// tasks), which is the metrics' [-1, 1]² grid mapped onto the task's units. A value outside
/// the bounds falls in no bin of its dimension (as `numpy.histogram` with a range drops it);
/// the top edge belongs to the last bin. Normalising divides by the points that fell in
/// range.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruthHistogram {
    bounds: [(f64, f64); 2],
    x: [u64; BINS],
    y: [u64; BINS],
    joint: Vec<u64>,
}

/// The bounds of the built-in tasks' ground truth.
pub const UNIT_BOUNDS: [(f64, f64); 2] = [(-1.0, 1.0); 2];

impl Default for GroundTruthHistogram {
    fn default() -> Self {
        Self::new(UNIT_BOUNDS)
    }
}

/// The bin of a value on `[lo, hi]`, if it lies there. With the bounds (-1, 1) this is
/// `(v + 1)/2·30` to the bit.
fn bin(v: f64, bounds: (f64, f64)) -> Option<usize> {
    quality::cell(v, bounds, BINS)
}

/// The metrics of one archive against the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coverage {
    pub klc_x: f64,
    pub klc_y: f64,
    pub klc_mean: f64,
    pub klc_joint: f64,
    pub coverage: f64,
}

impl GroundTruthHistogram {
    /// An empty histogram over `bounds`.
    pub fn new(bounds: [(f64, f64); 2]) -> Self {
        Self {
            bounds,
            x: [0; BINS],
            y: [0; BINS],
            joint: vec![0; BINS * BINS],
        }
    }

    /// The histogram of `points` on [-1, 1]².
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a [f64; 2]>) -> Self {
        Self::of(UNIT_BOUNDS, points)
    }

    /// The histogram of `points` over `bounds`.
    pub fn of<'a>(bounds: [(f64, f64); 2], points: impl IntoIterator<Item = &'a [f64; 2]>) -> Self {
        let mut h = Self::new(bounds);
        for p in points {
            h.add(p);
        }
        h
    }

    pub fn add(&mut self, p: &[f64; 2]) {
        self.shift(p, 1);
    }

    pub fn remove(&mut self, p: &[f64; 2]) {
        self.shift(p, -1);
    }

    fn shift(&mut self, p: &[f64; 2], by: i64) {
        let (bx, by_) = (bin(p[0], self.bounds[0]), bin(p[1], self.bounds[1]));
        let bump = |c: &mut u64| *c = c.checked_add_signed(by).expect("histogram count");
        if let Some(i) = bx {
            bump(&mut self.x[i]);
        }
        if let Some(j) = by_ {
            bump(&mut self.y[j]);
        }
        if let (Some(i), Some(j)) = (bx, by_) {
            bump(&mut self.joint[i * BINS + j]);
        }
    }

    /// KLC and coverage of `self` (the archive, A) against `reference` (E).
    pub fn compare(&self, reference: &Self) -> Coverage {
        let klc_x = kl_divergence(&reference.x, &self.x);
        let klc_y = kl_divergence(&reference.y, &self.y);
        let occupied = reference.joint.iter().filter(|&&c| c > 0).count();
        let covered = reference
            .joint
            .iter()
            .zip(&self.joint)
            .filter(|(&e, &a)| e > 0 && a > 0)
            .count();
        Coverage {
            klc_x,
            klc_y,
            klc_mean: (klc_x + klc_y) / 2.0,
            klc_joint: kl_divergence(&reference.joint, &self.joint),
            coverage: if occupied == 0 {
                0.0
            } else {
                covered as f64 / occupied as f64
            },
        }
    }
}

/// The metrics as an observer of an archive (QDax's metrics function): the archive's
/// ground-truth histogram, kept in step with the members that enter and leave it, against a
/// reference distribution's.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracker {
    reference: GroundTruthHistogram,
    archive: GroundTruthHistogram,
}

impl Tracker {
    /// Tracks archives against the `reference` points, both binned over `bounds`.
    pub fn new(bounds: [(f64, f64); 2], reference: &[[f64; 2]]) -> Self {
        Self {
            reference: GroundTruthHistogram::of(bounds, reference),
            archive: GroundTruthHistogram::new(bounds),
        }
    }

    /// Starts again from these members' ground truths.
    pub fn reset<'a>(&mut self, members: impl IntoIterator<Item = &'a [f64; 2]>) {
        self.archive = GroundTruthHistogram::of(self.archive.bounds, members);
    }

    /// A member entered the archive.
    pub fn entered(&mut self, ground_truth: &[f64; 2]) {
        self.archive.add(ground_truth);
    }

    /// A member left it (replaced).
    pub fn left(&mut self, ground_truth: &[f64; 2]) {
        self.archive.remove(ground_truth);
    }

    /// The archive's histogram as tracked.
    pub fn archive(&self) -> &GroundTruthHistogram {
        &self.archive
    }

    /// KLC and coverage of the archive as it stands.
    pub fn coverage(&self) -> Coverage {
        self.archive.compare(&self.reference)
    }
}

/// `Σ E(i)·log(E(i)/A(i))` over normalised histograms, empty bins at 1e-8 (spec section 12).
pub fn kl_divergence(expected: &[u64], actual: &[u64]) -> f64 {
    let probabilities = |counts: &[u64]| -> Vec<f64> {
        let total: u64 = counts.iter().sum();
        counts
            .iter()
            .map(|&c| {
                if c == 0 {
                    EMPTY_BIN
                } else {
                    c as f64 / total as f64
                }
            })
            .collect()
    };
    let (e, a) = (probabilities(expected), probabilities(actual));
    e.iter().zip(&a).map(|(e, a)| e * (e / a).ln()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_histograms_have_zero_klc_and_full_coverage() {
        let pts = [[-0.9, 0.3], [0.1, 0.1], [0.5, -0.99], [1.0, 1.0]];
        let h = GroundTruthHistogram::from_points(&pts);
        let c = h.compare(&h);
        assert_eq!(
            (c.klc_x, c.klc_y, c.klc_joint, c.klc_mean),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(c.coverage, 1.0);
    }

    #[test]
    fn hand_computed_toy_case() {
        // E = (0.5, 0.5) in bins 0 and 1, A = (0.75, 0.25): the 28 empty bins are 1e-8 in
        // both and contribute 1e-8·ln 1 = 0, so KLC = 0.5 ln(2/3) + 0.5 ln 2 = 0.5 ln(4/3).
        let mut e = [0u64; BINS];
        let mut a = [0u64; BINS];
        (e[0], e[1], a[0], a[1]) = (2, 2, 3, 1);
        assert!((kl_divergence(&e, &a) - 0.5 * (4.0f64 / 3.0).ln()).abs() < 1e-15);
    }

    #[test]
    fn empty_archive_bins_use_1e8() {
        // E = (0.5, 0.5), A = (1, 0 → 1e-8): 0.5 ln 0.5 + 0.5 ln(0.5/1e-8) = ln 0.5 + 4 ln 10.
        let mut e = [0u64; BINS];
        let mut a = [0u64; BINS];
        (e[0], e[1], a[0]) = (1, 1, 5);
        let expect = 0.5f64.ln() + 4.0 * 10f64.ln();
        assert!((kl_divergence(&e, &a) - expect).abs() < 1e-12);
        assert!((expect - 8.517_193).abs() < 1e-6);
        // Reference-empty bins where the archive has mass: E = 1e-8 there, a tiny negative
        // term 1e-8·ln(1e-8/0.5) each.
        let (mut e, mut a) = ([0u64; BINS], [0u64; BINS]);
        (e[0], a[0], a[1]) = (1, 1, 1);
        let expect = (1.0f64 / 0.5).ln() + EMPTY_BIN * (EMPTY_BIN / 0.5).ln();
        assert!((kl_divergence(&e, &a) - expect).abs() < 1e-15);
    }

    #[test]
    fn bins_edges_and_out_of_range() {
        let unit = |v| bin(v, (-1.0, 1.0));
        assert_eq!(unit(-1.0), Some(0));
        assert_eq!(unit(1.0), Some(BINS - 1));
        assert_eq!(unit(-1.0 + 3.0 / 30.0), Some(1));
        assert_eq!(unit(0.99), Some(BINS - 1));
        assert_eq!(unit(1.0000001), None);
        assert_eq!(unit(f64::NAN), None);
        // Other bounds map onto the same 30 bins: [0, 3] has bins of 0.1.
        assert_eq!(bin(0.25, (0.0, 3.0)), Some(2));
        assert_eq!(bin(3.0, (0.0, 3.0)), Some(BINS - 1));
        assert_eq!(bin(-0.01, (0.0, 3.0)), None);
        // Identical bins for the unit bounds, bit for bit, on a fine sweep.
        for i in 0..=20_000 {
            let v = -1.0 + i as f64 / 10_000.0;
            let old = (((v + 1.0) / 2.0 * BINS as f64) as usize).min(BINS - 1);
            assert_eq!(unit(v), Some(old), "{v}");
        }
    }

    #[test]
    fn coverage_counts_reference_cells_reached() {
        // Reference occupies 4 cells, the archive 2 of them plus one the reference lacks.
        let reference = GroundTruthHistogram::from_points(&[
            [-0.95, -0.95],
            [0.95, 0.95],
            [0.0, 0.0],
            [0.5, 0.0],
        ]);
        let mut archive = GroundTruthHistogram::from_points(&[[-0.95, -0.96], [0.01, 0.01]]);
        archive.add(&[-0.5, 0.5]);
        assert_eq!(archive.compare(&reference).coverage, 0.5);
        // Removing a point undoes its add.
        archive.remove(&[-0.5, 0.5]);
        assert_eq!(
            archive,
            GroundTruthHistogram::from_points(&[[-0.95, -0.96], [0.01, 0.01]])
        );
    }
}
