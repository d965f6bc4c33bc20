//! The products: vector ones (`axpy`, `dot`, and the small matrix-vector products of the
//! Dense layers and dense inputs) and the tiled matrix products of the recurrences, [`gemm`]
//! and [`add_outer`], on their operand layouts ([`Strided`], [`Sequences`], [`Panels`]).

use std::ops::Range;

use super::buffers::{recycle, zeroed};
use super::Real;

/// `y += a·x`.
#[inline(always)]
pub(super) fn axpy<T: Real>(a: T, x: &[T], y: &mut [T]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * *x;
    }
}

/// The dot product of two vectors of equal length, summed in four interleaved partial
/// sums (the same order as [`crate::encoder::network::dot`], so `f64` gives the same bits).
#[inline(always)]
fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::ZERO; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: T = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(&x, &y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `acc += x·M`, where row k of M is `m[k·stride..k·stride + acc.len()]`: the rows are
/// added into the accumulator four at a time, so each pass over it does four multiply-adds
/// per element and vectorises (no reduction, no allocation). For the small products (the
/// Dense layers, dense inputs); the recurrent ones go through [`gemm`].
#[inline(always)]
pub(super) fn add_product<T: Real>(acc: &mut [T], x: &[T], m: &[T], stride: usize) {
    let n = acc.len();
    let row = |k: usize| &m[k * stride..k * stride + n];
    for (k, xs) in (0..x.len()).step_by(4).zip(x.chunks_exact(4)) {
        let rows = row(k)
            .iter()
            .zip(row(k + 1))
            .zip(row(k + 2))
            .zip(row(k + 3));
        for (a, (((u0, u1), u2), u3)) in acc.iter_mut().zip(rows) {
            *a += xs[0] * *u0 + xs[1] * *u1 + xs[2] * *u2 + xs[3] * *u3;
        }
    }
    for (k, &xk) in x.iter().enumerate().skip(x.len() / 4 * 4) {
        axpy(xk, row(k), acc);
    }
}

/// Backward of [`add_product`] for a gradient `d_acc` of the accumulator: adds
/// `M_k · d_acc` to `dx[k]` and `x[k]·d_acc` to row k of `dm` (laid out like `m`).
pub(super) fn product_backward<T: Real>(
    d_acc: &[T],
    x: &[T],
    m: &[T],
    stride: usize,
    dx: &mut [T],
    dm: &mut [T],
) {
    let n = d_acc.len();
    for (k, (&xk, dxk)) in x.iter().zip(dx.iter_mut()).enumerate() {
        let row = k * stride..k * stride + n;
        *dxk += dot(&m[row.clone()], d_acc);
        axpy(xk, d_acc, &mut dm[row]);
    }
}

/// `dx[k] += M_k · d` for every row k of M (`m[k·stride..][..d.len()]`): the gradient of
/// x in `acc += x·M` for a gradient `d` of `acc`. Four rows at a time through [`dot4`]
/// (also the input gradient of the autoencoders' dense layers, `crate::encoder::network`).
#[inline(always)]
pub(crate) fn add_row_dots<T: Real>(dx: &mut [T], m: &[T], stride: usize, d: &[T]) {
    let n = d.len();
    let row = |k: usize| &m[k * stride..k * stride + n];
    let (blocks, tail) = dx.as_chunks_mut::<4>();
    for (b, dxs) in blocks.iter_mut().enumerate() {
        let k = 4 * b;
        let sums = dot4([row(k), row(k + 1), row(k + 2), row(k + 3)], d);
        for (dxk, s) in dxs.iter_mut().zip(sums) {
            *dxk += s;
        }
    }
    let done = 4 * blocks.len();
    for (k, dxk) in (done..).zip(tail) {
        *dxk += dot(row(k), d);
    }
}

/// Four dot products with one vector, each summed in [`dot`]'s order (so the results are
/// the same), sharing the loads of `d` and running 16 independent sums instead of 4: a
/// single dot product waits on its own additions.
#[inline(always)]
fn dot4<T: Real>(rows: [&[T]; 4], d: &[T]) -> [T; 4] {
    let mut acc = [[T::ZERO; 4]; 4];
    let (chunks, tail) = d.as_chunks::<4>();
    let split = rows.map(|r| r.as_chunks::<4>());
    let columns = chunks
        .iter()
        .zip(split[0].0)
        .zip(split[1].0)
        .zip(split[2].0)
        .zip(split[3].0);
    for ((((dc, u0), u1), u2), u3) in columns {
        for (acc, u) in acc.iter_mut().zip([u0, u1, u2, u3]) {
            for l in 0..4 {
                acc[l] += u[l] * dc[l];
            }
        }
    }
    let mut out = [T::ZERO; 4];
    for ((o, acc), (_, row_tail)) in out.iter_mut().zip(acc).zip(split) {
        let t: T = row_tail.iter().zip(tail).map(|(&x, &y)| x * y).sum();
        *o = (acc[0] + acc[1]) + (acc[2] + acc[3]) + t;
    }
    out
}

/// Rows of a tile of a product: every product runs on tiles of MR rows × NR columns, held
/// in registers while the whole inner dimension streams past.
const MR: usize = 4;

/// Rows of a matrix at a fixed stride: row r is `data[at + r·stride..]`.
#[derive(Clone, Copy)]
pub(super) struct Strided<'a, T> {
    pub(super) data: &'a [T],
    pub(super) at: usize,
    pub(super) stride: usize,
}

impl<T> Strided<'_, T> {
    fn skip(self, rows: usize) -> Self {
        Self {
            at: self.at + rows * self.stride,
            ..self
        }
    }
}

/// The rows of a batch of sequences: sample b's step t is `data[at + b·sample + t·step..]`.
#[derive(Clone, Copy)]
pub(super) struct Sequences<'a, T> {
    pub(super) data: &'a [T],
    pub(super) at: usize,
    pub(super) sample: usize,
    pub(super) step: usize,
}

impl<'a, T: Real> Sequences<'a, T> {
    /// The same rows from column `columns` on.
    pub(super) fn shifted(self, columns: usize) -> Self {
        Self {
            at: self.at + columns,
            ..self
        }
    }

    #[inline(always)]
    fn row(&self, b: usize, t: usize, len: usize) -> &'a [T] {
        &self.data[self.at + b * self.sample + t * self.step..][..len]
    }
}

/// A matrix [depth, width] laid out for [`gemm`]: its columns in panels of `nr`, each panel
/// its `depth` rows one after another, zero past `width`. A tile then reads one contiguous
/// panel instead of rows G·H apart (which would all fall in the same L1 set). The data is
/// one of the thread's spare buffers, given back on drop: a fresh one per pass would be
/// mapped and unmapped by the allocator each time, and every unmap interrupts the other
/// cores to flush their address caches.
pub(super) struct Panels<T: Real> {
    depth: usize,
    width: usize,
    nr: usize,
    data: Vec<T>,
}

impl<T: Real> Drop for Panels<T> {
    fn drop(&mut self) {
        recycle(std::mem::take(&mut self.data));
    }
}

impl<T: Real> Panels<T> {
    /// Columns `cols` of the matrix whose row k is `m[k·stride..]`, for k < `depth`.
    pub(super) fn columns(
        m: &[T],
        stride: usize,
        depth: usize,
        cols: Range<usize>,
        nr: usize,
    ) -> Self {
        let width = cols.len();
        let mut data = zeroed(width.div_ceil(nr) * depth * nr);
        for (q, panel) in data.chunks_exact_mut(depth * nr).enumerate() {
            let (from, n) = (cols.start + q * nr, nr.min(width - q * nr));
            for (k, row) in panel.chunks_exact_mut(nr).enumerate() {
                row[..n].copy_from_slice(&m[k * stride + from..][..n]);
            }
        }
        Self {
            depth,
            width,
            nr,
            data,
        }
    }

    /// The transpose of the same block: element (j, k) is `m[k·stride + cols.start + j]`,
    /// for k < `width`.
    pub(super) fn transposed(
        m: &[T],
        stride: usize,
        width: usize,
        cols: Range<usize>,
        nr: usize,
    ) -> Self {
        let depth = cols.len();
        let mut data = zeroed(width.div_ceil(nr) * depth * nr);
        for (q, panel) in data.chunks_exact_mut(depth * nr).enumerate() {
            for i in 0..nr.min(width - q * nr) {
                let row = &m[(q * nr + i) * stride + cols.start..][..depth];
                for (v, &x) in panel.iter_mut().skip(i).step_by(nr).zip(row) {
                    *v = x;
                }
            }
        }
        Self {
            depth,
            width,
            nr,
            data,
        }
    }
}

/// A tile's starting values: R rows of `cols` ≤ NR values at `stride`, zero past `cols`.
#[inline(always)]
fn load_tile<T: Real, const R: usize, const NR: usize>(
    c: &[T],
    stride: usize,
    cols: usize,
) -> [[T; NR]; R] {
    std::array::from_fn(|i| {
        let row = &c[i * stride..][..cols];
        if cols == NR {
            row.try_into().expect("NR values")
        } else {
            let mut v = [T::ZERO; NR];
            v[..cols].copy_from_slice(row);
            v
        }
    })
}

/// Writes a tile's first `cols` columns back (the partial path copies first, so that the
/// accumulators never have their address taken and stay in registers).
#[inline(always)]
fn store_tile<T: Real, const R: usize, const NR: usize>(
    c: &mut [T],
    stride: usize,
    cols: usize,
    acc: &[[T; NR]; R],
) {
    for (i, &v) in acc.iter().enumerate() {
        let row = &mut c[i * stride..][..cols];
        if cols == NR {
            row.copy_from_slice(&v);
        } else {
            row.copy_from_slice(&v[..cols]);
        }
    }
}

/// One R × NR tile of [`gemm`]: `c` starts at the tile's first element.
#[inline(always)]
fn tile<T: Real, const R: usize, const NR: usize>(
    c: &mut [T],
    stride: usize,
    a: Strided<T>,
    panel: &[[T; NR]],
    cols: usize,
) {
    let depth = panel.len();
    let rows: [&[T]; R] = std::array::from_fn(|i| &a.data[a.at + i * a.stride..][..depth]);
    let mut acc = load_tile::<T, R, NR>(c, stride, cols);
    for (k, p) in panel.iter().enumerate() {
        for (acc, row) in acc.iter_mut().zip(rows) {
            let x = row[k];
            for (s, &v) in acc.iter_mut().zip(p) {
                *s = x.mul_add(v, *s);
            }
        }
    }
    store_tile(c, stride, cols, &acc);
}

/// `C += A·P` for `rows` rows: row r of C is `c[c_at + r·c_stride..][..P.width]`, row r of
/// A has P.depth values. Each element of C is one fused multiply-add chain over k = 0, 1, …
/// from its old value, whatever the tile it falls in.
#[inline(always)]
pub(super) fn gemm<T: Real, const NR: usize>(
    c: &mut [T],
    [c_at, c_stride]: [usize; 2],
    a: Strided<T>,
    rows: usize,
    p: &Panels<T>,
) {
    assert_eq!(p.nr, NR, "panels of another width");
    if p.depth == 0 {
        return;
    }
    let (panels, _) = p.data.as_chunks::<NR>();
    for (q, panel) in panels.chunks_exact(p.depth).enumerate() {
        let col = q * NR;
        let cols = NR.min(p.width - col);
        let mut r = 0;
        while r + MR <= rows {
            let at = c_at + r * c_stride + col;
            tile::<T, MR, NR>(&mut c[at..], c_stride, a.skip(r), panel, cols);
            r += MR;
        }
        if r < rows {
            let (c, a) = (&mut c[c_at + r * c_stride + col..], a.skip(r));
            match rows - r {
                1 => tile::<T, 1, NR>(c, c_stride, a, panel, cols),
                2 => tile::<T, 2, NR>(c, c_stride, a, panel, cols),
                _ => tile::<T, 3, NR>(c, c_stride, a, panel, cols),
            }
        }
    }
}

/// One R × NR tile of [`add_outer`] over a chunk of rows: `dm` starts at the tile's first
/// element; `x` holds each row's values for the tile's R rows of M (the first R of MR), `d`
/// its values for the tile's columns.
#[inline(always)]
fn outer_tile<T: Real, const R: usize, const NR: usize>(
    dm: &mut [T],
    stride: usize,
    x: &[[T; MR]],
    d: &[[T; NR]],
    cols: usize,
) {
    let mut acc = load_tile::<T, R, NR>(dm, stride, cols);
    for (x, d) in x.iter().zip(d) {
        for (acc, &x) in acc.iter_mut().zip(x) {
            for (s, &v) in acc.iter_mut().zip(d) {
                *s = x.mul_add(v, *s);
            }
        }
    }
    store_tile(dm, stride, cols, &acc);
}

/// Rows (sample steps) [`add_outer`] gathers at a time. They are copied into contiguous
/// panels first: a column strip read straight from rows G·H values apart (a multiple of
/// 4 KiB) falls in a few L1 sets and would be fetched from L2 again for every tile.
const OUTER_CHUNK: usize = 96;

/// `dM += Σ_b Σ_t x_{b,t}ᵀ·d_{b,t}` for a [rows, cols] block of M whose row k is
/// `dm[k·stride..][..cols]` (`at` = [stride, rows, cols]; x has `rows` values a row, d
/// `cols`), over `[batch, steps]` sequences: the gradient of M in `acc += x·M`. Each
/// element is one fused multiply-add chain over (b, t) in order from its old value, so a
/// batch adds the same bits as its samples one after another.
#[inline(always)]
pub(super) fn add_outer<T: Real, const NR: usize>(
    dm: &mut [T],
    [stride, rows, cols]: [usize; 3],
    x: Sequences<T>,
    d: Sequences<T>,
    [batch, steps]: [usize; 2],
) {
    let total = batch * steps;
    // The chunk's x, tile by tile (tile k's rows from k·n on), and one column panel of d.
    // Values past `rows` or `cols` are left over from earlier chunks and never stored.
    let mut xp = vec![[T::ZERO; MR]; rows.div_ceil(MR) * OUTER_CHUNK];
    let mut dp = [[T::ZERO; NR]; OUTER_CHUNK];
    for first in (0..total).step_by(OUTER_CHUNK) {
        let n = OUTER_CHUNK.min(total - first);
        let sample_step = |i: usize| ((first + i) / steps, (first + i) % steps);
        for i in 0..n {
            let (b, t) = sample_step(i);
            for (k, values) in x.row(b, t, rows).chunks(MR).enumerate() {
                xp[k * n + i][..values.len()].copy_from_slice(values);
            }
        }
        for col in (0..cols).step_by(NR) {
            let width = NR.min(cols - col);
            for (i, panel) in dp[..n].iter_mut().enumerate() {
                let (b, t) = sample_step(i);
                panel[..width].copy_from_slice(&d.row(b, t, cols)[col..col + width]);
            }
            let d = &dp[..n];
            let mut k = 0;
            while k + MR <= rows {
                let (dm, x) = (&mut dm[k * stride + col..], &xp[k / MR * n..][..n]);
                outer_tile::<T, MR, NR>(dm, stride, x, d, width);
                k += MR;
            }
            if k < rows {
                let (dm, x) = (&mut dm[k * stride + col..], &xp[k / MR * n..][..n]);
                match rows - k {
                    1 => outer_tile::<T, 1, NR>(dm, stride, x, d, width),
                    2 => outer_tile::<T, 2, NR>(dm, stride, x, d, width),
                    _ => outer_tile::<T, 3, NR>(dm, stride, x, d, width),
                }
            }
        }
    }
}
