//! Step 3 of the pipeline: the exact argmax of the Dense layer's logits, by a search in
//! `f32` (blocked `matrixmultiply::sgemm`, or a fused AVX-512 kernel) and an `f64` re-check
//! of the few logits the search's error bound cannot rule out.

use super::Frozen;
#[cfg(target_arch = "x86_64")]
use crate::encoder::isa::Avx512;
use crate::encoder::network::dot;

/// Rows (hidden states) per GEMM call.
const ROW_BLOCK: usize = 256;
/// Logit columns per GEMM call: the `f32` output block stays in cache while it is scanned.
const COLUMN_BLOCK: usize = 2048;

/// Adds `bias` to `logits` and returns their maximum, in 16 independent lanes so that it
/// vectorises (`f32::max` in one chain does not).
fn add_and_max(logits: &mut [f32], bias: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut top = [f32::NEG_INFINITY; LANES];
    let mut chunks = logits.chunks_exact_mut(LANES);
    let mut bias_chunks = bias.chunks_exact(LANES);
    for (l, b) in (&mut chunks).zip(&mut bias_chunks) {
        for k in 0..LANES {
            l[k] += b[k];
            top[k] = if l[k] > top[k] { l[k] } else { top[k] };
        }
    }
    let mut max = top
        .iter()
        .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
    for (l, b) in chunks
        .into_remainder()
        .iter_mut()
        .zip(bias_chunks.remainder())
    {
        *l += b;
        max = if *l > max { *l } else { max };
    }
    max
}

/// γ_n = n·u/(1 − n·u): the relative error bound of an n-term floating-point dot product
/// with unit roundoff u, in any summation order, with or without fused multiply-adds.
fn gamma(n: usize, u: f64) -> f64 {
    let nu = n as f64 * u;
    nu / (1.0 - nu)
}

/// The kernel that computes the `f32` logits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kernel {
    /// `matrixmultiply::sgemm` on blocks, then a scan: any CPU.
    Gemm,
    /// A fused AVX-512 kernel that keeps its tile of logits in registers and scans it
    /// there; it holds the detection's proof that the CPU can run it.
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
}

impl Kernel {
    pub(super) fn detect() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if let Some(proof) = Avx512::detect() {
            return Kernel::Avx512(proof);
        }
        Kernel::Gemm
    }
}

/// The `f32` Dense layer in the layout of its [`Kernel`].
pub(super) enum Scan {
    /// The kernel `[H][logits]` (Keras's `[in, out]`) and the bias.
    Gemm { kernel: Vec<f32>, bias: Vec<f32> },
    /// Panels of [`avx512::NR`] logits, `[panel][H][NR]`, and the bias in panels, −∞ in the
    /// last panel's padding.
    #[cfg(target_arch = "x86_64")]
    Avx512 {
        panels: Vec<f32>,
        bias: Vec<f32>,
        proof: Avx512,
    },
}

impl Scan {
    pub(super) fn new(search: Kernel, kernel: &[f64], bias: &[f64], h: usize) -> Scan {
        match search {
            Kernel::Gemm => Scan::Gemm {
                kernel: kernel.iter().map(|&w| w as f32).collect(),
                bias: bias.iter().map(|&b| b as f32).collect(),
            },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512(proof) => {
                let (n, nr) = (bias.len(), avx512::NR);
                let count = n.div_ceil(nr);
                let mut panels = vec![0.0f32; count * h * nr];
                for (k, row) in kernel.chunks_exact(n).enumerate() {
                    for (j, &w) in row.iter().enumerate() {
                        panels[(j / nr) * h * nr + k * nr + j % nr] = w as f32;
                    }
                }
                let mut padded = vec![f32::NEG_INFINITY; count * nr];
                for (p, &b) in padded.iter_mut().zip(bias) {
                    *p = b as f32;
                }
                Scan::Avx512 {
                    panels,
                    bias: padded,
                    proof,
                }
            }
        }
    }
}

/// Per hidden state, the running `f32` maximum and the logits that may still be the `f64`
/// argmax: those within `margin` of the maximum (see [`Frozen::search`]).
struct Tracker {
    margin: Vec<f64>,
    best: Vec<f32>,
    candidates: Vec<Vec<(u32, f32)>>,
}

impl Tracker {
    fn floor(&self, r: usize) -> f64 {
        self.best[r] as f64 - self.margin[r]
    }

    /// The largest `f32` at most [`Tracker::floor`].
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn floor32(&self, r: usize) -> f32 {
        let floor = self.floor(r);
        let f = floor as f32;
        if f as f64 > floor {
            f.next_down()
        } else {
            f
        }
    }

    /// Takes row r's logits of columns j0.., whose maximum is `top`.
    fn offer(&mut self, r: usize, j0: usize, logits: &[f32], top: f32) {
        if top > self.best[r] {
            self.best[r] = top;
        }
        let floor = self.floor(r);
        if (top as f64) < floor {
            return;
        }
        self.candidates[r].retain(|&(_, l)| l as f64 >= floor);
        self.candidates[r].extend(
            (j0 as u32..)
                .zip(logits)
                .filter(|&(_, &l)| l as f64 >= floor)
                .map(|(j, &l)| (j, l)),
        );
    }
}

impl Frozen {
    /// The exact argmax (lowest index on ties) of the `f64` logits b_j + [`dot`](h, w_j) of
    /// each hidden state (`states` holds them, H values each).
    pub(super) fn argmax_rows(&self, states: &[f64]) -> Vec<u32> {
        let h = self.spec.hidden;
        let w = &*self.weights;
        // A zero state gives λ_j = ±0 + b_j: the bias decides, and the f32 search would
        // see every logit tie.
        let (zero, live): (Vec<usize>, Vec<usize>) = (0..states.len() / h)
            .partition(|&r| states[r * h..(r + 1) * h].iter().all(|&v| v == 0.0));
        let mut out = vec![w.bias_argmax; states.len() / h];
        if zero.len() < out.len() {
            let compact: Vec<f64> = live
                .iter()
                .flat_map(|&r| &states[r * h..(r + 1) * h])
                .copied()
                .collect();
            for (&r, id) in live.iter().zip(self.search(&compact)) {
                out[r] = id;
            }
        }
        out
    }

    /// [`Frozen::argmax_rows`] by an `f32` search and an `f64` re-check.
    ///
    /// The logits are first computed in `f32`: ℓ_j = fl32(h·w_j + b_j). If e bounds
    /// |ℓ_j − L_j| and d bounds |λ_j − L_j| for every j (L exact, λ the `f64` value), the
    /// `f64` argmax j* satisfies ℓ_j* ≥ ℓ_max − 2(e + d), so only the logits that pass that
    /// test are recomputed in `f64`. With rounding of h and w to `f32` (2 roundings per
    /// product), H + 1 terms and any summation order, with or without fused multiply-adds,
    /// e ≤ γ_{H+3}(2⁻²⁴)·S with S = max|w|·Σ|h_k| + max|b| ≥ Σ|w_kj·h_k| + |b_j|;
    /// d ≤ γ_{H+2}(2⁻⁵³)·S; plus (H + 1)·2⁻¹⁴⁷ for underflow. The margin used is twice
    /// 2(e + d). On the thesis's hidden states it leaves about 1.002 candidates per state.
    fn search(&self, states: &[f64]) -> Vec<u32> {
        let h = self.spec.hidden;
        let w = &*self.weights;
        let rows = states.len() / h;
        let relative = gamma(h + 3, f32::EPSILON as f64 / 2.0) + gamma(h + 2, f64::EPSILON / 2.0);
        let underflow = (h + 1) as f64 * 2f64.powi(-147);
        let mut tracker = Tracker {
            margin: states
                .chunks_exact(h)
                .map(|s| {
                    let sum: f64 = s.iter().map(|v| v.abs()).sum();
                    4.0 * (relative * (w.max_kernel * sum + w.max_bias) + underflow)
                })
                .collect(),
            best: vec![f32::NEG_INFINITY; rows],
            candidates: vec![Vec::new(); rows],
        };
        let states32: Vec<f32> = states.iter().map(|&v| v as f32).collect();
        match &w.scan {
            Scan::Gemm { kernel, bias } => self.scan_gemm(&states32, kernel, bias, &mut tracker),
            #[cfg(target_arch = "x86_64")]
            Scan::Avx512 {
                panels,
                bias,
                proof,
            } => {
                // SAFETY: `Scan::Avx512` holds the detection's proof that the CPU has
                // AVX-512F; `panels` and `bias` are laid out as `Scan::new` built them.
                unsafe {
                    avx512::scan(
                        *proof,
                        &states32,
                        h,
                        self.spec.logits,
                        panels,
                        bias,
                        &mut tracker,
                    )
                }
            }
        }

        states
            .chunks_exact(h)
            .zip(&tracker.candidates)
            .enumerate()
            .map(|(r, (state, candidates))| {
                let floor = tracker.floor(r);
                let mut pick = (u32::MAX, f64::NEG_INFINITY);
                for &(j, l) in candidates {
                    if (l as f64) < floor {
                        continue;
                    }
                    let ju = j as usize;
                    let exact = dot(state, &w.kernel_t[ju * h..(ju + 1) * h]) + w.bias[ju];
                    if exact > pick.1 || pick.0 == u32::MAX {
                        pick = (j, exact);
                    }
                }
                pick.0
            })
            .collect()
    }

    /// The `f32` logits by `matrixmultiply::sgemm` on blocks of [`ROW_BLOCK`] states ×
    /// [`COLUMN_BLOCK`] logits, each block scanned while it is in cache.
    fn scan_gemm(&self, states32: &[f32], kernel: &[f32], bias: &[f32], tracker: &mut Tracker) {
        let (h, n) = (self.spec.hidden, self.spec.logits);
        let rows = states32.len() / h;
        let mut block = vec![0.0f32; ROW_BLOCK * COLUMN_BLOCK];
        // Column blocks outermost: a block of the kernel is read from memory once, then
        // re-packed from cache for the following row blocks.
        for j0 in (0..n).step_by(COLUMN_BLOCK) {
            let nb = COLUMN_BLOCK.min(n - j0);
            let bias = &bias[j0..j0 + nb];
            for r0 in (0..rows).step_by(ROW_BLOCK) {
                let m = ROW_BLOCK.min(rows - r0);
                // SAFETY: A is rows r0..r0+m of `states32` ([m, h], row stride h), B columns
                // j0..j0+nb of `kernel` ([h, nb] inside [h, n], row stride n), C the first
                // m·nb values of `block` ([m, nb], row stride nb); all in bounds, C disjoint.
                unsafe {
                    matrixmultiply::sgemm(
                        m,
                        h,
                        nb,
                        1.0,
                        states32[r0 * h..].as_ptr(),
                        h as isize,
                        1,
                        kernel[j0..].as_ptr(),
                        n as isize,
                        1,
                        0.0,
                        block.as_mut_ptr(),
                        nb as isize,
                        1,
                    );
                }
                for (rr, logits) in block[..m * nb].chunks_exact_mut(nb).enumerate() {
                    let top = add_and_max(logits, bias);
                    if top as f64 >= tracker.floor(r0 + rr) {
                        tracker.offer(r0 + rr, j0, logits, top);
                    }
                }
            }
        }
    }
}

/// The fused AVX-512 kernel of [`Kernel::Avx512`].
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::Tracker;

    /// Hidden states per tile.
    pub const MR: usize = 8;
    /// Vectors of 16 logits per tile row (written out in [`tile`]).
    const NV: usize = 3;
    /// Logits per tile (and per panel of the packed kernel).
    pub const NR: usize = 16 * NV;
    /// Panels per column group: 32 × 24 KB of kernel, re-read from L2 for every tile.
    const GROUP: usize = 32;

    /// Offers every tile row with a logit at or above its floor to `tracker`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F (what the `Avx512` proof it takes stands for); `panels`
    /// and `bias` as [`super::Scan::Avx512`] holds them for `n` logits and `h` hidden units.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn scan(
        _: super::Avx512,
        states32: &[f32],
        h: usize,
        n: usize,
        panels: &[f32],
        bias: &[f32],
        tracker: &mut Tracker,
    ) {
        let rows = states32.len() / h;
        let count = n.div_ceil(NR);
        assert!(panels.len() == count * h * NR && bias.len() == count * NR);
        // The states in tiles [tile][H][MR], zero rows as padding.
        let tiles = rows.div_ceil(MR);
        let mut packed = vec![0.0f32; tiles * h * MR];
        for (r, state) in states32.chunks_exact(h).enumerate() {
            for (k, &v) in state.iter().enumerate() {
                packed[(r / MR) * h * MR + k * MR + r % MR] = v;
            }
        }
        let mut out = [[0.0f32; NR]; MR];
        for g0 in (0..count).step_by(GROUP) {
            for t in 0..tiles {
                let a = &packed[t * h * MR..(t + 1) * h * MR];
                let live = MR.min(rows - t * MR);
                let mut floors = [f32::INFINITY; MR];
                for (r, f) in floors.iter_mut().enumerate().take(live) {
                    *f = tracker.floor32(t * MR + r);
                }
                for p in g0..(g0 + GROUP).min(count) {
                    let b = &panels[p * h * NR..(p + 1) * h * NR];
                    // SAFETY: this function's caller has AVX-512F (its # Safety); `b` is a
                    // whole panel and the bias slice NR wide, as `tile` reads them.
                    let flagged =
                        unsafe { tile(a, b, &bias[p * NR..(p + 1) * NR], &floors, &mut out) };
                    if flagged == 0 {
                        continue;
                    }
                    let width = NR.min(n - p * NR);
                    for (r, logits) in out.iter().enumerate().take(live) {
                        if flagged & (1 << r) != 0 {
                            let logits = &logits[..width];
                            let top = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                            tracker.offer(t * MR + r, p * NR, logits, top);
                            floors[r] = tracker.floor32(t * MR + r);
                        }
                    }
                }
            }
        }
    }

    /// The MR × NR logits of a tile, `a` the states [H][MR] and `b` the panel [H][NR]; rows
    /// with a logit ≥ their floor are flagged (bit r) and written to `out`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; `b` holds a whole panel and `bias` NR values.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile(
        a: &[f32],
        b: &[f32],
        bias: &[f32],
        floors: &[f32; MR],
        out: &mut [[f32; NR]; MR],
    ) -> u8 {
        // SAFETY: the caller has AVX-512F (# Safety). Each chunk `bk` holds NR = 16·NV
        // values, read 16 at a time at offsets 0, 16 and 32; `bias` holds NR values, read
        // at 16·v for v < NV; each `out[r]` holds NR, written at 16·v for v < NV.
        unsafe {
            debug_assert!(b.len() / NR == a.len() / MR && bias.len() == NR);
            let mut acc = [[_mm512_setzero_ps(); NV]; MR];
            for (ak, bk) in a.as_chunks::<MR>().0.iter().zip(b.as_chunks::<NR>().0) {
                let p = bk.as_ptr();
                let bv = [
                    _mm512_loadu_ps(p),
                    _mm512_loadu_ps(p.add(16)),
                    _mm512_loadu_ps(p.add(32)),
                ];
                for (&ar, acc) in ak.iter().zip(&mut acc) {
                    let av = _mm512_set1_ps(ar);
                    acc[0] = _mm512_fmadd_ps(av, bv[0], acc[0]);
                    acc[1] = _mm512_fmadd_ps(av, bv[1], acc[1]);
                    acc[2] = _mm512_fmadd_ps(av, bv[2], acc[2]);
                }
            }
            let mut flagged = 0u8;
            for (r, acc) in acc.iter_mut().enumerate() {
                let floor = _mm512_set1_ps(floors[r]);
                let mut hit = 0u16;
                for (v, acc) in acc.iter_mut().enumerate() {
                    *acc = _mm512_add_ps(*acc, _mm512_loadu_ps(bias[16 * v..].as_ptr()));
                    hit |= _mm512_cmp_ps_mask::<_CMP_GE_OQ>(*acc, floor);
                }
                if hit != 0 {
                    flagged |= 1 << r;
                    for (v, acc) in acc.iter().enumerate() {
                        _mm512_storeu_ps(out[r][16 * v..].as_mut_ptr(), *acc);
                    }
                }
            }
            flagged
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::thesis_code::testing::{decoded, kernels, naive_ids, refs, tiny, walks};
    use crate::encoder::thesis_code::ThesisCode;

    /// More rows than a row block and more logits than a column block: the blocked `f32`
    /// search with its `f64` re-check finds the `f64` argmax.
    #[test]
    fn blocked_search_finds_the_f64_argmax() {
        let spec = ThesisCode {
            hidden: 16,
            logits: 2 * COLUMN_BLOCK + 123,
            ..ThesisCode::default()
        };
        let trajectories = walks(12, 50, 4);
        const { assert!(12 * 50 > 2 * ROW_BLOCK) };
        for kernel in kernels() {
            let frozen = Frozen::generate(&spec, 3, kernel).with_cache_limit(0);
            let out = frozen.decode_batch(&refs(&trajectories));
            for (t, o) in trajectories.iter().zip(&out) {
                assert_eq!(o, &decoded(&spec, &naive_ids(&frozen, t)));
            }
        }
    }

    /// A front end whose logits are its bias alone: the Dense kernel is 0.
    fn bias_only(bias: Vec<f64>, kernel: Kernel) -> Frozen {
        let spec = tiny();
        let lstm = Frozen::new(&spec, 0).lstm_parameters().to_vec();
        Frozen::from_parts(&spec, 0, lstm, &[0.0; 20], bias, kernel).with_cache_limit(0)
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        let v = walks(1, 50, 0).pop().unwrap();
        let id_of = |frozen: &Frozen| {
            let out = frozen.decode(&v);
            assert!(out[..50].iter().all(|&x| x == out[0]));
            assert!(out[50..].iter().all(|&y| y == out[50]));
            (out[0], out[50])
        };
        let spec = tiny();
        for kernel in kernels() {
            let mut bias = vec![0.0; 10];
            (bias[3], bias[7]) = (1.0, 1.0);
            assert_eq!(id_of(&bias_only(bias, kernel)), spec.decode_id(3));
            // All logits 0: id 0.
            assert_eq!(id_of(&bias_only(vec![0.0; 10], kernel)), spec.decode_id(0));
        }
    }

    #[test]
    fn differences_below_f32_resolution_are_resolved_in_f64() {
        let spec = tiny();
        for kernel in kernels() {
            // f32 sees ids 3 and 7 equal (1 + 1e-12 rounds to 1); f64 does not.
            let mut bias = vec![0.0; 10];
            (bias[3], bias[7]) = (1.0, 1.0 + 1e-12);
            let out = bias_only(bias, kernel).decode(&walks(1, 50, 0)[0]);
            assert_eq!((out[0], out[50]), spec.decode_id(7));
            let mut bias = vec![0.5; 10];
            (bias[2], bias[3]) = (1.0 + 1e-12, 1.0);
            let out = bias_only(bias, kernel).decode(&walks(1, 50, 0)[0]);
            assert_eq!((out[0], out[50]), spec.decode_id(2));
        }
    }
}
