//! Helpers shared by the unit tests of the front end's layers.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::argmax::Kernel;
use super::{Frozen, ThesisCode};
use crate::encoder::network::dot;

/// The `f32` kernels this CPU can run.
pub(super) fn kernels() -> Vec<Kernel> {
    let mut all = vec![Kernel::Gemm];
    if Kernel::detect() != Kernel::Gemm {
        all.push(Kernel::detect());
    }
    all
}

pub(super) fn tiny() -> ThesisCode {
    ThesisCode {
        hidden: 2,
        logits: 10,
        ..ThesisCode::default()
    }
}

/// Random scaled trajectories of `steps` steps, a random walk so that the tokens vary.
pub(super) fn walks(count: usize, steps: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut v = vec![0.0; 2 * steps];
            let (mut x, mut y) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            for t in 0..steps {
                x = f64::clamp(x + rng.random_range(-0.2..0.2), -1.0, 1.0);
                y = f64::clamp(y + rng.random_range(-0.2..0.2), -1.0, 1.0);
                (v[t], v[steps + t]) = (x, y);
            }
            v
        })
        .collect()
}

pub(super) fn refs(v: &[Vec<f64>]) -> Vec<&[f64]> {
    v.iter().map(|t| t.as_slice()).collect()
}

/// The pipeline written out naively: the LSTM gate by gate, every logit in `f64`, a
/// linear argmax.
pub(super) fn naive_ids(frozen: &Frozen, scaled: &[f64]) -> Vec<u32> {
    let spec = frozen.spec();
    let (h, n) = (spec.hidden, spec.logits);
    let p = frozen.lstm_parameters();
    let wx = |col: usize| p[col];
    let u = |row: usize, col: usize| p[4 * h + row * 4 * h + col];
    let b = |col: usize| p[4 * h + 4 * h * h + col];
    let w = &frozen.weights;
    let (mut hs, mut cs) = (vec![0.0; h], vec![0.0; h]);
    let mut ids = Vec::new();
    for token in spec.tokens(scaled) {
        let x = token as f64;
        let pre = |gate: usize, k: usize, hs: &[f64]| {
            let col = gate * h + k;
            let mut z = x * wx(col);
            for (m, hm) in hs.iter().enumerate() {
                z += hm * u(m, col);
            }
            z + b(col)
        };
        let mut next = vec![0.0; h];
        for k in 0..h {
            let i = 1.0 / (1.0 + (-pre(0, k, &hs)).exp());
            let f = 1.0 / (1.0 + (-pre(1, k, &hs)).exp());
            let g = pre(2, k, &hs).tanh();
            let o = 1.0 / (1.0 + (-pre(3, k, &hs)).exp());
            cs[k] = f * cs[k] + i * g;
            next[k] = o * cs[k].tanh();
        }
        hs = next;
        let logits: Vec<f64> = (0..n)
            .map(|j| dot(&hs, &w.kernel_t[j * h..(j + 1) * h]) + w.bias[j])
            .collect();
        let mut best = 0;
        for j in 1..n {
            if logits[j] > logits[best] {
                best = j;
            }
        }
        ids.push(best as u32);
    }
    ids
}

pub(super) fn decoded(spec: &ThesisCode, ids: &[u32]) -> Vec<f64> {
    let mut out = vec![0.0; 2 * ids.len()];
    for (t, &id) in ids.iter().enumerate() {
        (out[t], out[ids.len() + t]) = spec.decode_id(id);
    }
    out
}
