//! Helpers shared by the unit tests of the recurrent engine's files.

use std::ops::Range;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Tensor, HIDDEN, STEPS};

pub(super) fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// Asserts that `analytic[i]` is the central finite difference of `loss` at `at` in
/// coordinate i, for every i of `indices`.
pub(super) fn check_gradient(
    what: &str,
    loss: impl Fn(&[f64]) -> f64,
    at: &[f64],
    analytic: &[f64],
    indices: impl IntoIterator<Item = usize>,
) {
    let step = 1e-6;
    let mut v = at.to_vec();
    let mut checked = 0;
    for i in indices {
        v[i] = at[i] + step;
        let up = loss(&v);
        v[i] = at[i] - step;
        let down = loss(&v);
        v[i] = at[i];
        let numeric = (up - down) / (2.0 * step);
        // Rounding noise of a loss of order 1 over 2e-6 is ~1e-10.
        let tolerance = 1e-8 + 1e-5 * numeric.abs();
        assert!(
            (numeric - analytic[i]).abs() <= tolerance,
            "{what}[{i}]: analytic {} numeric {numeric}",
            analytic[i]
        );
        checked += 1;
    }
    assert!(checked > 0, "{what}: nothing checked");
}

/// Up to `n` indices spread over a tensor, always including its first and last.
pub(super) fn sample(range: Range<usize>, n: usize) -> Vec<usize> {
    let len = range.len();
    let mut out: Vec<usize> = (0..n.min(len))
        .map(|k| range.start + k * (len - 1) / (n.min(len) - 1).max(1))
        .collect();
    out.dedup();
    out
}

/// Σ of w·v: a loss whose gradient with respect to v is w.
pub(super) fn weighted(w: &[f64], v: &[f64]) -> f64 {
    w.iter().zip(v).map(|(a, b)| a * b).sum()
}

/// `x·K + b` for a kernel [in, out], written plainly.
pub(super) fn dense(x: &[f64], k: &[f64], b: &[f64]) -> Vec<f64> {
    (0..b.len())
        .map(|o| b[o] + (0..x.len()).map(|i| x[i] * k[i * b.len() + o]).sum::<f64>())
        .collect()
}

/// A tensor of a flat parameter vector, by name.
pub(super) fn part<'a>(p: &'a [f64], tensors: &[Tensor], name: &str) -> &'a [f64] {
    let t = tensors.iter().find(|t| t.name == name).expect(name);
    &p[t.range()]
}

/// `count` sequences of `len` values in ±1.
pub(super) fn batch_of(rng: &mut ChaCha8Rng, count: usize, len: usize) -> Vec<Vec<f64>> {
    (0..count).map(|_| uniform(rng, len, 1.0)).collect()
}

pub(super) fn refs(v: &[Vec<f64>]) -> Vec<&[f64]> {
    v.iter().map(Vec::as_slice).collect()
}

/// Shapes that exercise whole and partial product tiles: H = 6 (G·H below one panel,
/// rows in a 4 + 2 tile), H = 40 (whole panels for the LSTM, partial for the GRU), and
/// the thesis's full size.
pub(super) const SHAPES: [(usize, usize); 3] = [(6, 7), (40, 7), (HIDDEN, STEPS)];
