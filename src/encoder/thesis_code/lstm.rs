//! Step 2 of the pipeline: the frozen LSTM, its additions in one fixed order whatever the
//! instruction set, so that a hidden state is the same on every CPU.

use super::Frozen;
#[cfg(target_arch = "x86_64")]
use crate::encoder::isa::Avx512;

/// z += Σ_k state_k·u_k (u_k the rows of `u`, z.len() wide), adding the terms to each z_j
/// one at a time in the order k = 0, 1, …; four rows per pass over z, which leaves that
/// order, and so the result, unchanged.
fn accumulate(z: &mut [f64], state: &[f64], u: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    if let Some(proof) = Avx512::detect() {
        // SAFETY: `proof` is the run-time detection's: the CPU has AVX-512F.
        return unsafe { accumulate_avx512(proof, z, state, u) };
    }
    accumulate_portable(z, state, u)
}

/// [`accumulate`] compiled for AVX-512: the same additions in the same order, eight lanes at
/// a time (Rust never fuses a multiply and an add), so the same result.
///
/// # Safety
/// Only where the CPU has AVX-512F, which the `Avx512` proof it takes stands for.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn accumulate_avx512(_: Avx512, z: &mut [f64], state: &[f64], u: &[f64]) {
    accumulate_portable(z, state, u)
}

#[inline(always)]
fn accumulate_portable(z: &mut [f64], state: &[f64], u: &[f64]) {
    let g = z.len();
    let mut rows = u.chunks_exact(g);
    let mut hs = state.chunks_exact(4);
    for hk in &mut hs {
        let (u0, u1, u2, u3) = (
            rows.next().unwrap(),
            rows.next().unwrap(),
            rows.next().unwrap(),
            rows.next().unwrap(),
        );
        for j in 0..g {
            z[j] = z[j] + hk[0] * u0[j] + hk[1] * u1[j] + hk[2] * u2[j] + hk[3] * u3[j];
        }
    }
    for (hk, uk) in hs.remainder().iter().zip(rows) {
        for (zj, w) in z.iter_mut().zip(uk) {
            *zj += hk * w;
        }
    }
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

impl Frozen {
    /// Runs the LSTM over `tokens` from the zero state, handing each step's h_t to `visit`.
    /// Fixed order: z = x·Wx, then + h_k·U_k for k = 0..H, then + b.
    pub(super) fn run_lstm(&self, tokens: &[u32], mut visit: impl FnMut(usize, &[f64])) {
        let h = self.spec.hidden;
        let g = 4 * h;
        let lstm = &self.weights.lstm;
        let (wx, rest) = lstm.split_at(g);
        let (u, b) = rest.split_at(g * h);
        let mut state = vec![0.0; h];
        let mut cell = vec![0.0; h];
        let mut z = vec![0.0; g];
        for (t, &token) in tokens.iter().enumerate() {
            let x = token as f64;
            for (zj, w) in z.iter_mut().zip(wx) {
                *zj = x * w;
            }
            accumulate(&mut z, &state, u);
            for (zj, bj) in z.iter_mut().zip(b) {
                *zj += bj;
            }
            for k in 0..h {
                let i = sigmoid(z[k]);
                let f = sigmoid(z[h + k]);
                let gg = z[2 * h + k].tanh();
                let o = sigmoid(z[3 * h + k]);
                cell[k] = f * cell[k] + i * gg;
                state[k] = o * cell[k].tanh();
            }
            visit(t, &state);
        }
    }
}
