//! The recurrent networks of spec section 11, written out by hand in `f64` with forward and
//! backward-through-time passes, for the reasons `network.rs` gives for the autoencoder: at
//! these sizes a framework's per-operation overhead would dominate, and hand-written loops
//! are bit-reproducible.
//!
//! - [`Layer`]: one LSTM or GRU layer over a batch of sequences whose steps are dense
//!   vectors or one-hot tokens ([`Input`]), with its [`Trace`] and backward pass.
//! - [`Frontend`]: the front end of the `lstm` and `gru` encoders: each step's (x, y) as two
//!   tokens → cell → Dense(H→2), giving the 100 values the autoencoder of section 9 reads.
//! - [`Seq2seq`]: the LSTM autoencoder of the `seq2seq` encoder (AURORA-CSC, QDax).
//!
//! Conventions are Keras's, so that the layers mean what the thesis code meant:
//! - A trajectory of T steps (T = [`STEPS`] in the ballistic task) is 2T values in block
//!   layout: x_t = `v[t]`, y_t = `v[T + t]`; so is every network's output.
//! - A layer's parameters are its input kernel [I, G·H], recurrent kernel [H, G·H] and
//!   bias [G·H], in that order, row-major, G gates of H columns each: for the LSTM i, f, g, o
//!   (`c_t = f⊙c_{t−1} + i⊙g`, `h_t = o⊙tanh(c_t)`, σ for i, f, o and tanh for g); for the
//!   GRU z, r, n in Cho et al.'s original form, Keras's `reset_after=False`:
//!   `n = tanh(x·Wn + (r⊙h_{t−1})·Un + bn)`, `h_t = z⊙h_{t−1} + (1 − z)⊙n`.
//!   The initial state is zero unless given.
//! - Dense kernels are [in, out]. Every kernel starts uniform in ±√(1/Σshape), every bias at
//!   0: section 9's rule, kept for all encoders (Keras itself would use Glorot, orthogonal
//!   recurrent kernels and a forget-gate bias of 1).
//!
//! With H = 128 and q = 0.0075 the `lstm` front end has 339 714 parameters, the `gru` one
//! 254 850, and `seq2seq` with a 2-d latent 134 660 (see the tests for the sums).
//!
//! Batches: every pass takes B sequences of equal length at once, so that each step's
//! recurrent product is one [B, H]×[H, G·H] matrix product (`gemm`) rather than B
//! vector-matrix products that each stream the whole kernel from L2; a backward pass adds
//! the sum of the B per-sample gradients. The single-sequence methods are the batch of one.
//! Results do not depend on the batch: a sample's outputs are the same bits alone or in any
//! batch, and a batch's gradients are the same bits as its samples' added one after another
//! in batch order, because every element of every product is one chain of fused
//! multiply-adds in a fixed order and each gradient gathers its terms sample by sample.
//!
//! Speed: the products and the cells' element-wise arithmetic, with σ and tanh through
//! `exp` (a polynomial rather than the C library's, so that it vectorises), are compiled
//! for AVX-512, for AVX2 + FMA and for the build's target (`Kernels`), and the best the
//! CPU has runs (`super::isa::Isa`, whose vector kinds carry the proof their kernels need).
//! All three give the same bits, a fused multiply-add being one rounding everywhere; the
//! last is slow on an x86-64 without FMA, where `mul_add` is the C library's software
//! `fma`. Big buffers are reused per thread (`recycle`). Batching lets every recurrent
//! kernel streamed from cache serve many samples at once; the README's speed section has
//! the figures.

use std::ops::Range;

use rand::{Rng, RngCore};

#[cfg(target_arch = "x86_64")]
use super::isa::{Avx2, Avx512};
use super::isa::{Isa, Kind};

mod real;
pub use real::Real;

/// Steps of a ballistic trajectory (its 100 values are 50 (x, y) pairs).
pub const STEPS: usize = 50;
/// Hidden units of every recurrent layer in spec section 11.
pub const HIDDEN: usize = 128;
/// Token grid step of the `lstm` and `gru` encoders (spec sections 11 and 14).
pub const QUANTISATION: f64 = 0.0075;
/// The finest and coarsest grid steps [`Frontend::validate`] accepts: a step of 1e-4 already
/// means 40 002 one-hot inputs per step, and 20 million parameters with H = 128.
const QUANTISATION_RANGE: (f64, f64) = (1e-4, 2.0);

/// The recurrent cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    /// Long short-term memory: gates i, f, g, o and a cell state.
    Lstm,
    /// Gated recurrent unit (`reset_after=False`): gates z, r, n, no cell state.
    Gru,
}

impl Cell {
    /// Number of gates, each a block of H columns of the fused kernels.
    pub const fn gates(self) -> usize {
        match self {
            Cell::Lstm => 4,
            Cell::Gru => 3,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Cell::Lstm => "lstm",
            Cell::Gru => "gru",
        }
    }
}

/// One named weight tensor of a flat parameter vector.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    /// Index of its first value in the flat vector.
    pub start: usize,
}

impl Tensor {
    /// Number of values.
    pub fn size(&self) -> usize {
        self.shape.iter().product()
    }

    /// Where it lies in the flat vector.
    pub fn range(&self) -> Range<usize> {
        self.start..self.start + self.size()
    }

    /// Kernels are initialised at random, biases at 0.
    pub fn is_kernel(&self) -> bool {
        self.name.ends_with("kernel")
    }
}

/// Lays named shapes out one after another.
fn layout(shapes: Vec<(String, Vec<usize>)>) -> Vec<Tensor> {
    let mut start = 0;
    shapes
        .into_iter()
        .map(|(name, shape)| {
            let tensor = Tensor { name, shape, start };
            start += tensor.size();
            tensor
        })
        .collect()
}

/// Kernels uniform in ±√(1/Σshape), biases 0 (spec section 9).
fn initial_parameters(tensors: &[Tensor], rng: &mut dyn RngCore) -> Vec<f64> {
    let mut p = vec![0.0; tensors.last().map_or(0, |t| t.range().end)];
    for t in tensors.iter().filter(|t| t.is_kernel()) {
        let bound = (1.0 / t.shape.iter().sum::<usize>() as f64).sqrt();
        for v in &mut p[t.range()] {
            *v = rng.random_range(-bound..bound);
        }
    }
    p
}

/// Consecutive pieces of the given sizes.
fn split<T: Real, const N: usize>(mut p: &[T], sizes: [usize; N]) -> [&[T]; N] {
    sizes.map(|n| {
        let (head, tail) = p.split_at(n);
        p = tail;
        head
    })
}

/// Consecutive mutable pieces of the given sizes.
fn split_mut<T: Real, const N: usize>(mut p: &mut [T], sizes: [usize; N]) -> [&mut [T]; N] {
    sizes.map(|n| {
        let (head, tail) = std::mem::take(&mut p).split_at_mut(n);
        p = tail;
        head
    })
}

/// The equal length of a batch's sequences; 0 for an empty batch. Panics when they differ.
fn common_length(inputs: &[&[f64]]) -> usize {
    let len = inputs.first().map_or(0, |x| x.len());
    assert!(
        inputs.iter().all(|x| x.len() == len),
        "the sequences of a batch must have one length"
    );
    len
}

/// Spares kept per thread, and the smallest buffer worth keeping. A `seq2seq` forward and
/// backward pass holds at most 11 big buffers at once (two traces of 4, then 3 more), so
/// in a steady state the spares are about one pass's own memory.
const SPARES: usize = 16;
const SPARE_MIN: usize = 1 << 10;

/// The thread's smallest spare with room for `len` values, its old contents kept, or a new
/// empty buffer.
fn spare<T: Real>(len: usize) -> Vec<T> {
    let fit = |spare: &mut Vec<Vec<T>>| {
        let best = (0..spare.len())
            .filter(|&i| spare[i].capacity() >= len)
            .min_by_key(|&i| spare[i].capacity());
        best.map(|i| spare.swap_remove(i))
    };
    let reused = if len < SPARE_MIN {
        None
    } else {
        T::spares()
            .try_with(|s| fit(&mut s.borrow_mut()))
            .ok()
            .flatten()
    };
    reused.unwrap_or_else(|| Vec::with_capacity(len))
}

/// An empty buffer with room for `len` values.
fn buffer<T: Real>(len: usize) -> Vec<T> {
    let mut v = spare(len);
    v.clear();
    v
}

/// `len` zeros.
fn zeroed<T: Real>(len: usize) -> Vec<T> {
    let mut v = buffer(len);
    v.resize(len, T::ZERO);
    v
}

/// `len` values that the caller overwrites before it reads them: a spare's old contents, so
/// that reusing it costs no pass over memory.
fn scratch<T: Real>(len: usize) -> Vec<T> {
    let mut v = spare(len);
    v.resize(len, T::ZERO);
    v
}

/// Keeps a buffer as one of the thread's spares (in place of a smaller one when there are
/// [`SPARES`] already).
fn recycle<T: Real>(v: Vec<T>) {
    if v.capacity() < SPARE_MIN {
        return;
    }
    let _ = T::spares().try_with(|s| {
        let mut spare = s.borrow_mut();
        if spare.len() < SPARES {
            spare.push(v);
        } else if let Some(small) = spare.iter_mut().min_by_key(|s| s.capacity()) {
            if small.capacity() < v.capacity() {
                *small = v;
            }
        }
    });
}

/// `y += a·x`.
#[inline(always)]
fn axpy<T: Real>(a: T, x: &[T], y: &mut [T]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * *x;
    }
}

/// The dot product of two vectors of equal length, summed in four interleaved partial
/// sums (the same order as [`super::network::dot`], so `f64` gives the same bits).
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
fn add_product<T: Real>(acc: &mut [T], x: &[T], m: &[T], stride: usize) {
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
fn product_backward<T: Real>(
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
/// x in `acc += x·M` for a gradient `d` of `acc`. Four rows at a time through [`dot4`].
fn add_row_dots<T: Real>(dx: &mut [T], m: &[T], stride: usize, d: &[T]) {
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

// The heavy loops: the products and the element-wise cell arithmetic of one step of a whole
// batch. Each is compiled once per instruction set from an `#[inline(always)]` body
// ([`Kernels`]), so the vector width is the CPU's while the default target stays the
// build's; the passes that call them are plain code.

/// The heavy loops compiled for one instruction set ([`Avx512`], [`Avx2`], [`Portable`]);
/// each method is the body of the same name. The implementing types are the proofs of
/// [`super::isa`]: a kernel runs on a value of its type, which only run-time detection
/// makes, so a vector kernel cannot run on a CPU without its instructions.
trait Kernels: Copy {
    /// Columns NR of an `f64` product tile.
    const NR: usize;
    /// Columns of a product tile of `T`s: NR for `f64`, 2·NR for `f32` (the same registers).
    fn nr<T: Real>() -> usize {
        if T::SINGLE {
            2 * Self::NR
        } else {
            Self::NR
        }
    }
    fn gemm<T: Real>(self, c: &mut [T], at: [usize; 2], a: Strided<T>, rows: usize, p: &Panels<T>);
    fn add_outer<T: Real>(
        self,
        dm: &mut [T],
        at: [usize; 3],
        x: Sequences<T>,
        d: Sequences<T>,
        rows: [usize; 2],
    );
    fn add_inputs<T: Real>(self, tr: &mut Trace<T>, t: usize, wb: [&[T]; 2]);
    fn add_input_gradients<T: Real>(self, tr: &Trace<T>, das: &[T], grads: [&mut [T]; 2]);
    fn lstm_cells<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn lstm_cells_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_h: &[T],
        state: [&mut [T]; 2],
        da: &mut [T],
    );
    fn gru_gates<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn gru_outputs<T: Real>(self, tr: &mut Trace<T>, t: usize);
    fn gru_outputs_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_h: &[T],
        dh: [&mut [T]; 2],
        da: &mut [T],
    );
    fn gru_gates_backward<T: Real>(
        self,
        tr: &Trace<T>,
        t: usize,
        d_reset: &[T],
        d_prev: &mut [T],
        da: &mut [T],
    );
}

/// Implements [`Kernels`] for `$isa` with `f64` tiles `$nr` wide (`f32` tiles twice as
/// wide: the same registers): each method runs its body for the element type `T`,
/// compiled with the target features `$features` when given (then `$isa` must be a proof
/// of [`super::isa`] that the CPU has them). A `tiled` body takes the tile width as its
/// second generic argument.
macro_rules! kernels {
    ($isa:ty, $nr:literal $(, $features:literal)?) => {
        impl Kernels for $isa {
            const NR: usize = $nr;
            kernels! {
                @methods [$($features)?] [$nr];
                tiled fn gemm(c: &mut [T], at: [usize; 2], a: Strided<T>, rows: usize, p: &Panels<T>)
                    => gemm;
                tiled fn add_outer(
                    dm: &mut [T], at: [usize; 3], x: Sequences<T>, d: Sequences<T>, rows: [usize; 2]
                ) => add_outer;
                plain fn add_inputs(tr: &mut Trace<T>, t: usize, wb: [&[T]; 2]) => add_inputs;
                tiled fn add_input_gradients(tr: &Trace<T>, das: &[T], grads: [&mut [T]; 2])
                    => add_input_gradients;
                plain fn lstm_cells(tr: &mut Trace<T>, t: usize) => lstm_cells;
                plain fn lstm_cells_backward(
                    tr: &Trace<T>, t: usize, d_h: &[T], state: [&mut [T]; 2], da: &mut [T]
                ) => lstm_cells_backward;
                plain fn gru_gates(tr: &mut Trace<T>, t: usize) => gru_gates;
                plain fn gru_outputs(tr: &mut Trace<T>, t: usize) => gru_outputs;
                plain fn gru_outputs_backward(
                    tr: &Trace<T>, t: usize, d_h: &[T], dh: [&mut [T]; 2], da: &mut [T]
                ) => gru_outputs_backward;
                plain fn gru_gates_backward(
                    tr: &Trace<T>, t: usize, d_reset: &[T], d_prev: &mut [T], da: &mut [T]
                ) => gru_gates_backward;
            }
        }
    };
    (@methods [$features:literal] [$nr:literal];
        $($kind:ident fn $f:ident($($arg:ident: $ty:ty),*) => $body:ident;)*) => {
        $(
            fn $f<T: Real>(self, $($arg: $ty),*) {
                #[target_feature(enable = $features)]
                fn compiled<T: Real>($($arg: $ty),*) {
                    kernels!(@call $kind $body [$nr] ($($arg),*))
                }
                // SAFETY: `self` is a proof of `super::isa` (`Avx512` or `Avx2`), which only
                // run-time detection of these features makes.
                unsafe { compiled($($arg),*) }
            }
        )*
    };
    (@methods [] [$nr:literal];
        $($kind:ident fn $f:ident($($arg:ident: $ty:ty),*) => $body:ident;)*) => {
        $(
            fn $f<T: Real>(self, $($arg: $ty),*) {
                kernels!(@call $kind $body [$nr] ($($arg),*))
            }
        )*
    };
    (@call tiled $body:ident [$nr:literal] ($($arg:ident),*)) => {
        if T::SINGLE {
            $body::<T, { 2 * $nr }>($($arg),*)
        } else {
            $body::<T, $nr>($($arg),*)
        }
    };
    (@call plain $body:ident [$nr:literal] ($($arg:ident),*)) => {
        $body::<T>($($arg),*)
    };
}

// The AVX-512 kernels, run on the proof `isa::Avx512`.
#[cfg(target_arch = "x86_64")]
kernels!(Avx512, 32, "avx512f,fma");

// The AVX2 kernels, run on the proof `isa::Avx2`.
#[cfg(target_arch = "x86_64")]
kernels!(Avx2, 8, "avx2,fma");

/// The build target's kernels, for any CPU.
#[derive(Clone, Copy, Debug)]
struct Portable;
kernels!(Portable, 8);

/// Rows of a tile of a product: every product runs on tiles of MR rows × NR columns, held
/// in registers while the whole inner dimension streams past.
const MR: usize = 4;

/// Rows of a matrix at a fixed stride: row r is `data[at + r·stride..]`.
#[derive(Clone, Copy)]
struct Strided<'a, T> {
    data: &'a [T],
    at: usize,
    stride: usize,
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
struct Sequences<'a, T> {
    data: &'a [T],
    at: usize,
    sample: usize,
    step: usize,
}

impl<'a, T: Real> Sequences<'a, T> {
    /// The same rows from column `columns` on.
    fn shifted(self, columns: usize) -> Self {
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
/// panel instead of rows G·H apart (which would all fall in the same L1 set).
struct Panels<T> {
    depth: usize,
    width: usize,
    nr: usize,
    data: Vec<T>,
}

impl<T: Real> Panels<T> {
    /// Columns `cols` of the matrix whose row k is `m[k·stride..]`, for k < `depth`.
    fn columns(m: &[T], stride: usize, depth: usize, cols: Range<usize>, nr: usize) -> Self {
        let width = cols.len();
        let mut data = vec![T::ZERO; width.div_ceil(nr) * depth * nr];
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
    fn transposed(m: &[T], stride: usize, width: usize, cols: Range<usize>, nr: usize) -> Self {
        let depth = cols.len();
        let mut data = vec![T::ZERO; width.div_ceil(nr) * depth * nr];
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
fn gemm<T: Real, const NR: usize>(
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
fn add_outer<T: Real, const NR: usize>(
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

/// The inputs' part of step t of every sample, b + x_t·W, into its gates (before the step's
/// product adds h_{t−1}·U): rows of W for one-hot inputs, a product for dense ones.
#[inline(always)]
fn add_inputs<T: Real>(tr: &mut Trace<T>, t: usize, [w, bias]: [&[T]; 2]) {
    let gw = tr.width();
    let [_, gs, _] = tr.strides();
    let row = |k: usize| &w[k * gw..(k + 1) * gw];
    for b in 0..tr.batch {
        let r = b * tr.steps + t;
        let a = &mut tr.gates[b * gs + t * gw..][..gw];
        match &tr.input {
            Input::Dense(x) => {
                let ni = w.len() / gw;
                a.copy_from_slice(bias);
                add_product(a, &x[r * ni..][..ni], w, gw);
            }
            Input::OneHot { active, per_step } => {
                let (first, more) = active[r * per_step..][..*per_step].split_at(1);
                for (a, (&b, &w)) in a.iter_mut().zip(bias.iter().zip(row(first[0]))) {
                    *a = b + w;
                }
                for &k in more {
                    axpy(T::ONE, row(k), a);
                }
            }
        }
    }
}

/// The gradients of the input kernel and the bias (`grads` = [dW, db]) from every step's
/// dL/d(pre-activations) (`das`, [B, T, G·H]): sums over the samples' steps in order.
#[inline(always)]
fn add_input_gradients<T: Real, const NR: usize>(
    tr: &Trace<T>,
    das: &[T],
    [dw, db]: [&mut [T]; 2],
) {
    let (gw, batch, steps) = (tr.width(), tr.batch, tr.steps);
    for da in das.chunks_exact(gw) {
        axpy(T::ONE, da, db);
    }
    match &tr.input {
        Input::Dense(x) => {
            let ni = dw.len() / gw;
            let x = Sequences {
                data: x,
                at: 0,
                sample: steps * ni,
                step: ni,
            };
            let da = Sequences {
                data: das,
                at: 0,
                sample: steps * gw,
                step: gw,
            };
            add_outer::<T, NR>(dw, [gw, ni, gw], x, da, [batch, steps]);
        }
        Input::OneHot { active, per_step } => {
            // Row k of dW gathers the da of every step whose input has token k. By token, so
            // that each row is loaded once; the stable sort keeps each row's terms in
            // (sample, step) order.
            let mut uses: Vec<(usize, usize)> = (0..active.len())
                .map(|i| (active[i], i / per_step))
                .collect();
            uses.sort_by_key(|&(k, _)| k);
            for (k, r) in uses {
                axpy(
                    T::ONE,
                    &das[r * gw..(r + 1) * gw],
                    &mut dw[k * gw..(k + 1) * gw],
                );
            }
        }
    }
}

#[inline(always)]
fn sigmoid<T: Real>(v: T) -> T {
    T::ONE / (T::ONE + (-v).exp())
}

/// tanh v = 1 − 2/(e^{2v} + 1): within about 2e−16 of the true value (absolute, so with a
/// larger relative error for |v| ≪ 1, which is harmless here).
#[inline(always)]
fn tanh<T: Real>(v: T) -> T {
    T::ONE - T::of(2.0) / ((T::of(2.0) * v).exp() + T::ONE)
}

/// Row t and row t + 1 of a matrix of rows of n values.
#[inline(always)]
fn adjacent_rows<T: Real>(m: &mut [T], t: usize, n: usize) -> (&[T], &mut [T]) {
    let (past, next) = m.split_at_mut((t + 1) * n);
    (&past[t * n..], &mut next[..n])
}

/// σ of every value, in place.
#[inline(always)]
fn sigmoid_all<T: Real>(v: &mut [T]) {
    for v in v {
        *v = sigmoid(*v);
    }
}

/// tanh of every value, in place.
#[inline(always)]
fn tanh_all<T: Real>(v: &mut [T]) {
    for v in v {
        *v = tanh(*v);
    }
}

/// One LSTM step of one sample: `a` holds b + x_t·W + h_{t−1}·U on entry and the gate
/// activations i, f, g, o on exit. (One simple loop per quantity: LLVM vectorises these,
/// not one loop doing it all.)
#[inline(always)]
fn lstm_cell<T: Real>(a: &mut [T], c_prev: &[T], h: &mut [T], c: &mut [T], tanh_c: &mut [T]) {
    let n = h.len();
    let (ifg, ao) = a.split_at_mut(3 * n);
    let (aif, ag) = ifg.split_at_mut(2 * n);
    sigmoid_all(aif);
    tanh_all(ag);
    sigmoid_all(ao);
    let (ai, af) = aif.split_at(n);
    let gates = ai.iter().zip(af).zip(ag.iter());
    for ((c, &c_prev), ((&i, &f), &g)) in c.iter_mut().zip(c_prev).zip(gates) {
        *c = f * c_prev + i * g;
    }
    for (t, &c) in tanh_c.iter_mut().zip(&*c) {
        *t = tanh(c);
    }
    for (h, (&o, &t)) in h.iter_mut().zip(ao.iter().zip(&*tanh_c)) {
        *h = o * t;
    }
}

/// [`lstm_cell`] for step t of every sample of a forward pass, after the step's product.
#[inline(always)]
fn lstm_cells<T: Real>(tr: &mut Trace<T>, t: usize) {
    let (hn, gw) = (tr.hidden, tr.width());
    let [hs, gs, xs] = tr.strides();
    for b in 0..tr.batch {
        let a = &mut tr.gates[b * gs + t * gw..][..gw];
        let (_, h) = adjacent_rows(&mut tr.h[b * hs..], t, hn);
        let (c_prev, c) = adjacent_rows(&mut tr.c[b * hs..], t, hn);
        lstm_cell(a, c_prev, h, c, &mut tr.aux[b * xs + t * hn..][..hn]);
    }
}

/// Backward of [`lstm_cell`] up to the gates' pre-activations `da`; `dh` is dL/dh_t in
/// total, `dc` dL/dc_t from the later steps on entry and dL/dc_{t−1} on exit. Slices as
/// arguments and one simple loop per quantity, so that LLVM knows they do not overlap and
/// vectorises.
#[inline(always)]
fn lstm_cell_backward<T: Real>(
    gates: &[T],
    [c_prev, tanh_c, dh]: [&[T]; 3],
    dc: &mut [T],
    da: &mut [T],
) {
    let n = dh.len();
    let (gi, rest) = gates.split_at(n);
    let (gf, rest) = rest.split_at(n);
    let (gg, go) = rest.split_at(n);
    let (dai, rest) = da.split_at_mut(n);
    let (daf, rest) = rest.split_at_mut(n);
    let (dag, dao) = rest.split_at_mut(n);
    // dc becomes dL/dc_t in total.
    for ((dc, &dh), (&o, &tc)) in dc.iter_mut().zip(dh).zip(go.iter().zip(tanh_c)) {
        *dc += dh * o * (T::ONE - tc * tc);
    }
    for ((d, &dc), (&i, &g)) in dai.iter_mut().zip(&*dc).zip(gi.iter().zip(gg)) {
        *d = dc * g * i * (T::ONE - i);
    }
    for ((d, &dc), (&f, &c)) in daf.iter_mut().zip(&*dc).zip(gf.iter().zip(c_prev)) {
        *d = dc * c * f * (T::ONE - f);
    }
    for ((d, &dc), (&i, &g)) in dag.iter_mut().zip(&*dc).zip(gi.iter().zip(gg)) {
        *d = dc * i * (T::ONE - g * g);
    }
    for ((d, &dh), (&o, &tc)) in dao.iter_mut().zip(dh).zip(go.iter().zip(tanh_c)) {
        *d = dh * tc * o * (T::ONE - o);
    }
    for (dc, &f) in dc.iter_mut().zip(gf) {
        *dc *= f;
    }
}

/// Backward of [`lstm_cells`] up to the gates' pre-activations (`da`, [B, T, 4H]): on
/// entry `dh` ([B, H]) holds dL/dh_t from the later steps, to which `d_h`'s step t is
/// added, and `dc` dL/dc_t; on exit `dc` holds dL/dc_{t−1}.
#[inline(always)]
fn lstm_cells_backward<T: Real>(
    tr: &Trace<T>,
    t: usize,
    d_h: &[T],
    [dh, dc]: [&mut [T]; 2],
    da: &mut [T],
) {
    let (hn, gw, steps) = (tr.hidden, tr.width(), tr.steps);
    let [hs, gs, xs] = tr.strides();
    for b in 0..tr.batch {
        let (dh, dc) = (&mut dh[b * hn..][..hn], &mut dc[b * hn..][..hn]);
        axpy(T::ONE, &d_h[(b * steps + t) * hn..][..hn], dh);
        let c_prev = &tr.c[b * hs + t * hn..][..hn];
        let tanh_c = &tr.aux[b * xs + t * hn..][..hn];
        let gates = &tr.gates[b * gs + t * gw..][..gw];
        let da = &mut da[b * gs + t * gw..][..gw];
        lstm_cell_backward(gates, [c_prev, tanh_c, dh], dc, da);
    }
}

/// The GRU's z and r at step t of every sample, after their product: σ of the
/// pre-activations, and r⊙h_{t−1} into `aux`.
#[inline(always)]
fn gru_gates<T: Real>(tr: &mut Trace<T>, t: usize) {
    let (hn, gw) = (tr.hidden, tr.width());
    let [hs, gs, xs] = tr.strides();
    for b in 0..tr.batch {
        let zr = &mut tr.gates[b * gs + t * gw..][..2 * hn];
        sigmoid_all(zr);
        let (r, h_prev) = (&zr[hn..], &tr.h[b * hs + t * hn..][..hn]);
        let reset_h = &mut tr.aux[b * xs + t * hn..][..hn];
        for (x, (&r, &h)) in reset_h.iter_mut().zip(r.iter().zip(h_prev)) {
            *x = r * h;
        }
    }
}

/// The GRU's n and h_t at step t of every sample, after n's product.
#[inline(always)]
fn gru_outputs<T: Real>(tr: &mut Trace<T>, t: usize) {
    let (hn, gw) = (tr.hidden, tr.width());
    let [hs, gs, _] = tr.strides();
    for b in 0..tr.batch {
        let (zr, a_n) = tr.gates[b * gs + t * gw..][..gw].split_at_mut(2 * hn);
        tanh_all(a_n);
        let (h_prev, h) = adjacent_rows(&mut tr.h[b * hs..], t, hn);
        for (h, ((&z, &n), &h_prev)) in h.iter_mut().zip(zr.iter().zip(&*a_n).zip(h_prev)) {
            *h = z * h_prev + (T::ONE - z) * n;
        }
    }
}

/// Backward of h_t = z⊙h_{t−1} + (1 − z)⊙n for one sample: z's and n's parts of `da`
/// (`da_z` of H values, `da_n`), and the direct path z⊙dh into `d_prev`.
#[inline(always)]
fn gru_output_backward<T: Real>(
    [gates, h_prev, dh]: [&[T]; 3],
    d_prev: &mut [T],
    da_z: &mut [T],
    da_n: &mut [T],
) {
    let n = dh.len();
    let (z, n_) = (&gates[..n], &gates[2 * n..]);
    let zn = z.iter().zip(n_);
    for ((d, (&dh, &h)), (&z, &n)) in da_z.iter_mut().zip(dh.iter().zip(h_prev)).zip(zn) {
        *d = dh * (h - n) * z * (T::ONE - z);
    }
    for ((d, &dh), (&z, &n)) in da_n.iter_mut().zip(dh).zip(z.iter().zip(n_)) {
        *d = dh * (T::ONE - z) * (T::ONE - n * n);
    }
    for ((d, &dh), &z) in d_prev.iter_mut().zip(dh).zip(z) {
        *d = dh * z;
    }
}

/// Backward of [`gru_outputs`] at step t: adds `d_h`'s step t into `dh` (dL/dh_t from the
/// later steps, [B, H]), writes z's and n's parts of `da` and starts `d_prev` (dL/dh_{t−1})
/// with the direct path z⊙dh.
#[inline(always)]
fn gru_outputs_backward<T: Real>(
    tr: &Trace<T>,
    t: usize,
    d_h: &[T],
    [dh, d_prev]: [&mut [T]; 2],
    da: &mut [T],
) {
    let (hn, gw, steps) = (tr.hidden, tr.width(), tr.steps);
    let [hs, gs, _] = tr.strides();
    for b in 0..tr.batch {
        let (dh, d_prev) = (&mut dh[b * hn..][..hn], &mut d_prev[b * hn..][..hn]);
        axpy(T::ONE, &d_h[(b * steps + t) * hn..][..hn], dh);
        let gates = &tr.gates[b * gs + t * gw..][..gw];
        let h_prev = &tr.h[b * hs + t * hn..][..hn];
        let (da_zr, da_n) = da[b * gs + t * gw..][..gw].split_at_mut(2 * hn);
        gru_output_backward([gates, h_prev, dh], d_prev, &mut da_zr[..hn], da_n);
    }
}

/// Backward of r⊙h_{t−1} for one sample, given its gradient `d_reset`: r's part of `da`,
/// and the reset path into `d_prev`.
#[inline(always)]
fn gru_reset_backward<T: Real>([r, h_prev, d_reset]: [&[T]; 3], d_prev: &mut [T], da_r: &mut [T]) {
    let rh = r.iter().zip(h_prev);
    for ((d, &dr), (&r, &h)) in da_r.iter_mut().zip(d_reset).zip(rh) {
        *d = dr * h * r * (T::ONE - r);
    }
    for ((d, &dr), &r) in d_prev.iter_mut().zip(d_reset).zip(r) {
        *d += dr * r;
    }
}

/// Backward of [`gru_gates`] at step t, given dL/d(r⊙h_{t−1}) (`d_reset`, [B, H], from n's
/// product): writes r's part of `da` and adds the reset path into `d_prev`.
#[inline(always)]
fn gru_gates_backward<T: Real>(
    tr: &Trace<T>,
    t: usize,
    d_reset: &[T],
    d_prev: &mut [T],
    da: &mut [T],
) {
    let (hn, gw) = (tr.hidden, tr.width());
    let [hs, gs, _] = tr.strides();
    for b in 0..tr.batch {
        let r = &tr.gates[b * gs + t * gw + hn..][..hn];
        let h_prev = &tr.h[b * hs + t * hn..][..hn];
        let da_r = &mut da[b * gs + t * gw + hn..][..hn];
        let (d_reset, d_prev) = (&d_reset[b * hn..][..hn], &mut d_prev[b * hn..][..hn]);
        gru_reset_backward([r, h_prev, d_reset], d_prev, da_r);
    }
}

/// The recurrence of a forward pass over a whole batch, with the layer's parameters
/// [W, U, b]: on entry `tr.h` (`tr.c`) holds every sample's initial state.
fn forward_recurrence<T: Real, K: Kernels>(k: K, [w, u, bias]: [&[T]; 3], tr: &mut Trace<T>) {
    let (batch, steps, hn, gw) = (tr.batch, tr.steps, tr.hidden, tr.width());
    let [hs, gs, xs] = tr.strides();
    match tr.cell {
        Cell::Lstm => {
            let kernel = Panels::columns(u, gw, hn, 0..gw, K::nr::<T>());
            for t in 0..steps {
                k.add_inputs(tr, t, [w, bias]);
                let h = Strided {
                    data: &tr.h,
                    at: t * hn,
                    stride: hs,
                };
                k.gemm(&mut tr.gates, [t * gw, gs], h, batch, &kernel);
                k.lstm_cells(tr, t);
            }
        }
        Cell::Gru => {
            // z and r read h_{t−1}, n reads r⊙h_{t−1}: two products per step.
            let zr = Panels::columns(u, gw, hn, 0..2 * hn, K::nr::<T>());
            let n = Panels::columns(u, gw, hn, 2 * hn..gw, K::nr::<T>());
            for t in 0..steps {
                k.add_inputs(tr, t, [w, bias]);
                let h = Strided {
                    data: &tr.h,
                    at: t * hn,
                    stride: hs,
                };
                k.gemm(&mut tr.gates, [t * gw, gs], h, batch, &zr);
                k.gru_gates(tr, t);
                let reset_h = Strided {
                    data: &tr.aux,
                    at: t * hn,
                    stride: xs,
                };
                k.gemm(&mut tr.gates, [t * gw + 2 * hn, gs], reset_h, batch, &n);
                k.gru_outputs(tr, t);
            }
        }
    }
}

/// The recurrence of a backward pass over a whole batch: given dL/dh_t of every sample and
/// step (`d_h`, [B, T, H]) and, in `dh` and `dc` ([B, H]), dL/d(final state), leaves in
/// them dL/d(initial state), writes every step's dL/d(pre-activations) into `das`
/// ([B, T, G·H]) and adds the recurrent kernel's gradient into `du`.
fn backward_recurrence<T: Real, K: Kernels>(
    k: K,
    u: &[T],
    tr: &Trace<T>,
    d_h: &[T],
    [dh, dc]: [&mut Vec<T>; 2],
    das: &mut [T],
    du: &mut [T],
) {
    let (batch, steps, hn, gw) = (tr.batch, tr.steps, tr.hidden, tr.width());
    let [hs, gs, xs] = tr.strides();
    // dh: dL/dh_t, first from the later steps and then in total; d_prev: dL/dh_{t−1}.
    let mut d_prev = zeroed(batch * hn);
    let h_prev = Sequences {
        data: &tr.h,
        at: 0,
        sample: hs,
        step: hn,
    };
    let rows = [batch, steps];
    match tr.cell {
        Cell::Lstm => {
            let transposed = Panels::transposed(u, gw, hn, 0..gw, K::nr::<T>());
            for t in (0..steps).rev() {
                k.lstm_cells_backward(tr, t, d_h, [dh, dc], das);
                d_prev.fill(T::ZERO);
                let da = Strided {
                    data: das,
                    at: t * gw,
                    stride: gs,
                };
                k.gemm(&mut d_prev, [0, hn], da, batch, &transposed);
                std::mem::swap(dh, &mut d_prev);
            }
            let da = Sequences {
                data: das,
                at: 0,
                sample: gs,
                step: gw,
            };
            k.add_outer(du, [gw, hn, gw], h_prev, da, rows);
        }
        Cell::Gru => {
            // Through h_t = z⊙h_{t−1} + (1 − z)⊙n, then n's recurrent product, which gives
            // dL/d(r⊙h_{t−1}) and so r's gradient, then z's and r's products.
            let zr = Panels::transposed(u, gw, hn, 0..2 * hn, K::nr::<T>());
            let n = Panels::transposed(u, gw, hn, 2 * hn..gw, K::nr::<T>());
            let mut d_reset = zeroed(batch * hn);
            for t in (0..steps).rev() {
                k.gru_outputs_backward(tr, t, d_h, [dh, &mut d_prev], das);
                d_reset.fill(T::ZERO);
                let da_n = Strided {
                    data: das,
                    at: t * gw + 2 * hn,
                    stride: gs,
                };
                k.gemm(&mut d_reset, [0, hn], da_n, batch, &n);
                k.gru_gates_backward(tr, t, &d_reset, &mut d_prev, das);
                let da_zr = Strided {
                    data: das,
                    at: t * gw,
                    stride: gs,
                };
                k.gemm(&mut d_prev, [0, hn], da_zr, batch, &zr);
                std::mem::swap(dh, &mut d_prev);
            }
            recycle(d_reset);
            let da = Sequences {
                data: das,
                at: 0,
                sample: gs,
                step: gw,
            };
            k.add_outer(du, [gw, hn, 2 * hn], h_prev, da, rows);
            // n's recurrent product reads r⊙h_{t−1}.
            let reset_h = Sequences {
                data: &tr.aux,
                at: 0,
                sample: xs,
                step: hn,
            };
            let (du_n, da_n) = (&mut du[2 * hn..], da.shifted(2 * hn));
            k.add_outer(du_n, [gw, hn, hn], reset_h, da_n, rows);
        }
    }
    recycle(d_prev);
}

/// The forward pass of a layer (the body of [`Layer::forward_batch`]).
fn forward_pass<T: Real, K: Kernels>(
    k: K,
    layer: &Layer,
    p: &[T],
    input: Input<T>,
    batch: usize,
    initial: Option<&State<T>>,
) -> Trace<T> {
    assert_eq!(p.len(), layer.parameter_count(), "wrong parameter count");
    let (hn, gw, rows) = (layer.hidden, layer.width(), layer.rows(&input));
    assert!(
        (batch > 0 && rows % batch == 0) || (batch == 0 && rows == 0),
        "the input is not {batch} sequences of one length"
    );
    let steps = rows.checked_div(batch).unwrap_or(0);
    assert!(hn > 0, "a layer needs hidden units");
    let lstm = layer.cell == Cell::Lstm;
    if let Some(s) = initial {
        assert_eq!(s.h.len(), batch * hn, "wrong initial state size");
        if lstm {
            assert_eq!(s.c.len(), batch * hn, "wrong initial cell state size");
        }
    }
    // Every value is written before it is read: the gates and aux at their step, h and c
    // from row 0 (the initial state) on.
    let hs = (steps + 1) * hn;
    let mut h = scratch(batch * hs);
    let mut c = scratch(if lstm { batch * hs } else { 0 });
    for (b, h) in h.chunks_exact_mut(hs).enumerate() {
        match initial {
            Some(s) => h[..hn].copy_from_slice(&s.h[b * hn..][..hn]),
            None => h[..hn].fill(T::ZERO),
        }
    }
    for (b, c) in c.chunks_exact_mut(hs).enumerate() {
        match initial {
            Some(s) => c[..hn].copy_from_slice(&s.c[b * hn..][..hn]),
            None => c[..hn].fill(T::ZERO),
        }
    }
    let mut tr = Trace {
        input,
        cell: layer.cell,
        batch,
        steps,
        hidden: hn,
        h,
        c,
        gates: scratch(rows * gw),
        aux: scratch(rows * hn),
    };
    forward_recurrence(k, split(p, layer.sizes()), &mut tr);
    tr
}

/// The parameter gradients of a layer's backward pass (the body of [`Layer::backward`]
/// but the dense inputs' gradients): returns dL/d(initial states) and every step's
/// dL/d(pre-activations), [B, T, G·H].
fn backward_pass<T: Real, K: Kernels>(
    k: K,
    layer: &Layer,
    p: &[T],
    tr: &Trace<T>,
    d_h: &[T],
    d_final: Option<&State<T>>,
    grads: &mut [T],
) -> (State<T>, Vec<T>) {
    assert_eq!(p.len(), layer.parameter_count(), "wrong parameter count");
    assert_eq!(grads.len(), p.len(), "wrong gradient length");
    let (hn, gw) = (layer.hidden, layer.width());
    let (batch, steps) = (tr.batch, tr.steps);
    assert!(
        tr.hidden == hn && tr.cell == layer.cell,
        "a trace of another layer"
    );
    assert_eq!(
        d_h.len(),
        batch * steps * hn,
        "wrong upstream gradient length"
    );
    let lstm = layer.cell == Cell::Lstm;
    let [_, u, _] = split(p, layer.sizes());
    let [dw, du, db] = split_mut(grads, layer.sizes());
    let mut dh = zeroed(batch * hn);
    let mut dc = zeroed(if lstm { batch * hn } else { 0 });
    if let Some(s) = d_final {
        dh.copy_from_slice(&s.h);
        if lstm {
            dc.copy_from_slice(&s.c);
        }
    }
    // The recurrence needs only the products with U; the kernels' gradients are formed
    // from every step's dL/d(pre-activations) after it. It writes all of `das`.
    let mut das = scratch(batch * steps * gw);
    backward_recurrence(k, u, tr, d_h, [&mut dh, &mut dc], &mut das, du);
    k.add_input_gradients(tr, &das, [dw, db]);
    (State { h: dh, c: dc }, das)
}

/// The inputs of a whole sequence, or of a batch of B sequences of T steps one after
/// another (sample b's step t is row b·T + t).
#[derive(Clone, Debug, PartialEq)]
pub enum Input<T> {
    /// Row r's input is `values[r·I..(r + 1)·I]`.
    Dense(Vec<T>),
    /// Row r's input is one-hot (a sum of one-hots) at the indices
    /// `active[r·per_step..(r + 1)·per_step]`: its product with the input kernel is the sum
    /// of those rows, an embedding lookup.
    OneHot { active: Vec<usize>, per_step: usize },
}

/// A recurrent state: h, and the LSTM's cell state c (empty for a GRU); for a batch, the B
/// samples' states one after another ([B, H] each).
#[derive(Clone, Debug, PartialEq)]
pub struct State<T> {
    pub h: Vec<T>,
    pub c: Vec<T>,
}

/// What a layer's backward pass returns besides its parameter gradients.
#[derive(Clone, Debug, PartialEq)]
pub struct InputGradients<T> {
    /// dL/d(input), laid out like [`Input::Dense`]; empty for one-hot inputs.
    pub inputs: Vec<T>,
    /// dL/d(initial state) (`c` empty for a GRU), laid out like [`State`].
    pub initial: State<T>,
}

/// One recurrent layer: its cell, input width I and hidden size H. Its parameters are the
/// input kernel [I, G·H], the recurrent kernel [H, G·H] and the bias [G·H] (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layer {
    pub cell: Cell,
    pub input: usize,
    pub hidden: usize,
}

/// Everything a layer's backward pass needs from its forward pass over a batch, allocated
/// once for the whole batch, sample by sample.
#[derive(Clone, Debug)]
pub struct Trace<T: Real> {
    input: Input<T>,
    cell: Cell,
    batch: usize,
    steps: usize,
    hidden: usize,
    /// h_0 (the initial state), h_1, …, h_T of every sample: [B, T + 1, H].
    h: Vec<T>,
    /// The LSTM's c_0, …, c_T: [B, T + 1, H]; empty for a GRU.
    c: Vec<T>,
    /// Every step's gate activations (after σ or tanh): [B, T, G·H].
    gates: Vec<T>,
    /// LSTM: tanh(c_t); GRU: r_t⊙h_{t−1}. [B, T, H].
    aux: Vec<T>,
}

impl<T: Real> Trace<T> {
    /// G·H.
    fn width(&self) -> usize {
        self.cell.gates() * self.hidden
    }

    /// The sample strides of `h` and `c`, `gates` and `aux`.
    fn strides(&self) -> [usize; 3] {
        let n = self.steps * self.hidden;
        [n + self.hidden, self.steps * self.width(), n]
    }

    /// Number of sequences B.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Number of steps T of each.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Sample b's state sequence h_0, …, h_T.
    fn states(&self, b: usize) -> &[T] {
        &self.h[b * (self.steps + 1) * self.hidden..][..(self.steps + 1) * self.hidden]
    }

    /// Sample b's outputs h_1, …, h_T: [T, H].
    pub fn hidden_states(&self, b: usize) -> &[T] {
        &self.states(b)[self.hidden..]
    }

    /// Sample b's final h_T (its initial state when there are no steps).
    pub fn final_h(&self, b: usize) -> &[T] {
        &self.states(b)[self.steps * self.hidden..]
    }

    /// Sample b's final cell state c_T (LSTM); empty for a GRU.
    pub fn final_c(&self, b: usize) -> &[T] {
        if self.c.is_empty() {
            return &[];
        }
        let (n, hn) = (self.steps + 1, self.hidden);
        &self.c[(b * n + self.steps) * hn..][..hn]
    }
}

impl<T: Real> Drop for Trace<T> {
    fn drop(&mut self) {
        for v in [&mut self.h, &mut self.c, &mut self.gates, &mut self.aux] {
            recycle(std::mem::take(v));
        }
    }
}

impl Layer {
    /// G·H: the width of the fused kernels.
    fn width(&self) -> usize {
        self.cell.gates() * self.hidden
    }

    /// (I + H + 1)·G·H.
    pub fn parameter_count(&self) -> usize {
        (self.input + self.hidden + 1) * self.width()
    }

    /// The layer's tensors, named `{prefix}_kernel`, `{prefix}_recurrent_kernel` and
    /// `{prefix}_bias`.
    fn shapes(&self, prefix: &str) -> Vec<(String, Vec<usize>)> {
        let (i, h, w) = (self.input, self.hidden, self.width());
        vec![
            (format!("{prefix}_kernel"), vec![i, w]),
            (format!("{prefix}_recurrent_kernel"), vec![h, w]),
            (format!("{prefix}_bias"), vec![w]),
        ]
    }

    fn sizes(&self) -> [usize; 3] {
        let w = self.width();
        [self.input * w, self.hidden * w, w]
    }

    /// Rows (steps of all sequences) of an input.
    fn rows<T: Real>(&self, input: &Input<T>) -> usize {
        match input {
            Input::Dense(x) => {
                assert_eq!(x.len() % self.input, 0, "dense input of a ragged length");
                x.len() / self.input
            }
            Input::OneHot { active, per_step } => {
                assert!(
                    *per_step > 0 && active.len() % per_step == 0,
                    "one-hot input of a ragged length"
                );
                active.len() / per_step
            }
        }
    }

    /// Runs the layer over one sequence from `initial` (zero when `None`): the batch of one.
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        input: Input<T>,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        self.forward_batch(p, input, 1, initial)
    }

    /// Runs the layer over `batch` sequences of equal length (`input` holds them one after
    /// another), each from its initial state in `initial` (zero when `None`). Panics when
    /// `p`, the input or the states do not fit the layer's shape and the batch, or a
    /// one-hot index is ≥ I.
    pub fn forward_batch<T: Real>(
        &self,
        p: &[T],
        input: Input<T>,
        batch: usize,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        self.forward_on(Isa::best(), p, input, batch, initial)
    }

    fn forward_on<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        input: Input<T>,
        batch: usize,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        match isa.kind() {
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512(proof) => forward_pass(proof, self, p, input, batch, initial),
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2(proof) => forward_pass(proof, self, p, input, batch, initial),
            #[cfg(not(target_arch = "x86_64"))]
            Kind::Avx512(_) | Kind::Avx2(_) => unreachable!("detected only on x86-64"),
            Kind::Portable => forward_pass(Portable, self, p, input, batch, initial),
        }
    }

    /// Backward through time over a batch: given dL/dh_t for every sample and step (`d_h`,
    /// [B, T, H]) and optionally dL/d(final states) (laid out like [`State`]; `c` unused by
    /// a GRU), ADDS the parameter gradients, summed over the batch, into `grads` (laid out
    /// like `p`) and returns the gradients of the dense inputs and of the initial states.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> InputGradients<T> {
        self.backward_on(Isa::best(), p, tr, d_h, d_final, grads)
    }

    fn backward_on<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> InputGradients<T> {
        let (initial, das) = self.parameter_gradients(isa, p, tr, d_h, d_final, grads);
        let mut inputs = Vec::new();
        if let Input::Dense(x) = &tr.input {
            let (w, gw) = (split(p, self.sizes())[0], self.width());
            inputs = vec![T::ZERO; x.len()];
            for (dx, da) in inputs
                .chunks_exact_mut(self.input)
                .zip(das.chunks_exact(gw))
            {
                add_row_dots(dx, w, gw, da);
            }
        }
        recycle(das);
        InputGradients { inputs, initial }
    }

    /// [`Layer::backward`] without the dense inputs' gradients; also returns every step's
    /// dL/d(pre-activations), [B, T, G·H].
    fn parameter_gradients<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> (State<T>, Vec<T>) {
        match isa.kind() {
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512(proof) => backward_pass(proof, self, p, tr, d_h, d_final, grads),
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2(proof) => backward_pass(proof, self, p, tr, d_h, d_final, grads),
            #[cfg(not(target_arch = "x86_64"))]
            Kind::Avx512(_) | Kind::Avx2(_) => unreachable!("detected only on x86-64"),
            Kind::Portable => backward_pass(Portable, self, p, tr, d_h, d_final, grads),
        }
    }
}

/// Dense(H→C) on every step's h_t (`hs`, [T, H]), in block layout: channel c of step t at
/// c·T + t (x̂_t at t, ŷ_t at T + t for the built-in tasks' C = 2); appended to `out`. The
/// channels C are the bias's length.
fn project<T: Real>(hs: &[T], k: &[T], b: &[T], hidden: usize, out: &mut Vec<T>) {
    let (steps, channels) = (hs.len() / hidden, b.len());
    let at = out.len();
    out.resize(at + channels * steps, T::ZERO);
    let out = &mut out[at..];
    let mut v = vec![T::ZERO; channels];
    for (t, h) in hs.chunks_exact(hidden).enumerate() {
        v.copy_from_slice(b);
        add_product(&mut v, h, k, channels);
        for (c, &vc) in v.iter().enumerate() {
            out[c * steps + t] = vc;
        }
    }
}

/// Backward of [`project`]: adds into `dk` and `db` and appends dL/dh_t, [T, H], to `d_h`.
fn project_backward<T: Real>(
    hs: &[T],
    k: &[T],
    d_out: &[T],
    [dk, db]: [&mut [T]; 2],
    hidden: usize,
    d_h: &mut Vec<T>,
) {
    let (steps, channels) = (hs.len() / hidden, db.len());
    let at = d_h.len();
    d_h.resize(at + hs.len(), T::ZERO);
    let mut d = vec![T::ZERO; channels];
    for (t, (h, dh)) in hs
        .chunks_exact(hidden)
        .zip(d_h[at..].chunks_exact_mut(hidden))
        .enumerate()
    {
        for (c, dc) in d.iter_mut().enumerate() {
            *dc = d_out[c * steps + t];
        }
        for (dbc, dc) in db.iter_mut().zip(&d) {
            *dbc += *dc;
        }
        let rows = k.chunks_exact(channels).zip(dk.chunks_exact_mut(channels));
        for ((dh, &h), (k, dk)) in dh.iter_mut().zip(h).zip(rows) {
            // Term by term in channel order: k₀d₀ + k₁d₁ for the built-in tasks.
            *dh = k[0] * d[0];
            for c in 1..channels {
                *dh += k[c] * d[c];
            }
            for (dkc, dc) in dk.iter_mut().zip(&d) {
                *dkc += h * *dc;
            }
        }
    }
}

/// Token index of a scaled coordinate on a grid of step `q` over [−1, 1], clamped to the
/// grid: values beyond ±1 take the end tokens, NaN token 0.
fn token(v: f64, q: f64, levels: usize) -> usize {
    // `as` saturates: negative values and NaN give 0.
    ((((v + 1.0) / q).round()) as usize).min(levels - 1)
}

/// The front end of the `lstm` and `gru` encoders (spec section 11): per step, x_t and y_t
/// become tokens on a grid of step `quantisation` over [−1, 1], the input is one-hot(x) ⊕
/// one-hot(y) (I = 2·levels, applied as an embedding lookup), and the cell's h_t goes
/// through Dense(H→2) to (x̂_t, ŷ_t). The output, in block layout, feeds the autoencoder.
///
/// Parameters, flat in this order: `{cell}_kernel` [2·levels, G·H] (rows 0..levels for the
/// x token, then the y token's), `{cell}_recurrent_kernel` [H, G·H], `{cell}_bias` [G·H],
/// `output_kernel` [H, 2], `output_bias` [2].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frontend {
    pub cell: Cell,
    /// H.
    pub hidden: usize,
    /// Grid step q of the tokens, in scaled units.
    pub quantisation: f64,
    /// Channels C of a step (2, x and y, for the built-in tasks): C one-hot tokens in, C
    /// values out.
    pub channels: usize,
}

/// A [`Frontend`]'s forward pass over a batch of B trajectories (one for
/// [`Frontend::forward`]).
#[derive(Clone, Debug)]
pub struct FrontendTrace<T: Real> {
    recurrent: Trace<T>,
    /// (x̂_t, ŷ_t) for every step, in block layout, one sample after another: [B, 2T].
    pub output: Vec<T>,
}

impl<T: Real> FrontendTrace<T> {
    /// Number of trajectories B.
    pub fn batch(&self) -> usize {
        self.recurrent.batch()
    }
}

impl Frontend {
    /// The thesis's front end with the given cell: H = 128, q = 0.0075.
    pub fn new(cell: Cell) -> Self {
        Self {
            cell,
            hidden: HIDDEN,
            quantisation: QUANTISATION,
            channels: 2,
        }
    }

    /// Checks the settings (every other method assumes they are valid): H ≥ 1 and
    /// q in [1e-4, 2].
    pub fn validate(&self) -> Result<(), String> {
        let (finest, coarsest) = QUANTISATION_RANGE;
        if self.hidden == 0 {
            return Err("the recurrent layer needs at least one hidden unit".into());
        }
        if !(finest..=coarsest).contains(&self.quantisation) {
            return Err(format!(
                "quantisation must lie in [{finest}, {coarsest}], not {}",
                self.quantisation
            ));
        }
        Ok(())
    }

    /// Grid points per coordinate, ⌊2/q⌋ + 1 (267 for q = 0.0075). The 1e-9 allowance makes
    /// a q that divides 2 give 2/q + 1 even when the division rounds down.
    pub fn levels(&self) -> usize {
        (2.0 / self.quantisation + 1e-9).floor() as usize + 1
    }

    /// Token index of a scaled coordinate, `round((v + 1)/q)` clamped to `0..levels`.
    pub fn token(&self, v: f64) -> usize {
        token(v, self.quantisation, self.levels())
    }

    fn layer(&self) -> Layer {
        Layer {
            cell: self.cell,
            input: self.channels * self.levels(),
            hidden: self.hidden,
        }
    }

    fn sizes(&self) -> [usize; 3] {
        let c = self.channels;
        [self.layer().parameter_count(), c * self.hidden, c]
    }

    /// The flat parameter layout.
    pub fn tensors(&self) -> Vec<Tensor> {
        let mut shapes = self.layer().shapes(self.cell.name());
        shapes.push(("output_kernel".into(), vec![self.hidden, self.channels]));
        shapes.push(("output_bias".into(), vec![self.channels]));
        layout(shapes)
    }

    /// (C·levels + H + 1)·G·H + C·H + C (C = 2 channels for the built-in tasks).
    pub fn parameter_count(&self) -> usize {
        self.sizes().iter().sum()
    }

    /// Kernels uniform in ±√(1/Σshape), biases 0.
    pub fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        initial_parameters(&self.tensors(), rng)
    }

    /// The front end on one scaled trajectory of T steps (2T values, block layout; T = 50
    /// in the ballistic task): the batch of one.
    pub fn forward<T: Real>(&self, p: &[T], input: &[f64]) -> FrontendTrace<T> {
        self.forward_batch(p, &[input])
    }

    /// The front end on a batch of scaled trajectories of one length 2T. Sample b's output
    /// is the same bits as [`Frontend::forward`] on it alone. Panics on an odd or unequal
    /// length or a wrong parameter count.
    pub fn forward_batch<T: Real>(&self, p: &[T], inputs: &[&[f64]]) -> FrontendTrace<T> {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        let (len, channels) = (common_length(inputs), self.channels);
        assert_eq!(len % channels, 0, "a trajectory holds whole steps");
        let (q, levels, steps) = (self.quantisation, self.levels(), len / channels);
        // Step t's tokens, channel after channel: row c·levels + token of its value.
        let active = inputs
            .iter()
            .flat_map(|input| {
                (0..steps).flat_map(move |t| {
                    (0..channels).map(move |c| c * levels + token(input[c * steps + t], q, levels))
                })
            })
            .collect();
        let [lp, k, b] = split(p, self.sizes());
        let one_hot = Input::OneHot {
            active,
            per_step: channels,
        };
        let recurrent = self.layer().forward_batch(lp, one_hot, inputs.len(), None);
        let mut output = Vec::with_capacity(inputs.len() * len);
        for s in 0..inputs.len() {
            project(recurrent.hidden_states(s), k, b, self.hidden, &mut output);
        }
        FrontendTrace { recurrent, output }
    }

    /// Adds dL/d(parameters) into `grads`, given `d_output` = dL/d(output) (block layout).
    /// The tokens are not differentiable, so nothing flows back to the input.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        tr: &FrontendTrace<T>,
        d_output: &[T],
        grads: &mut [T],
    ) {
        self.backward_batch(p, tr, d_output, grads);
    }

    /// Adds the sum over the batch of dL/d(parameters) into `grads`, given `d_outputs` =
    /// dL/d(output) laid out like `tr.output` ([B, 2T]). The same bits as
    /// [`Frontend::backward`] on each sample in turn.
    pub fn backward_batch<T: Real>(
        &self,
        p: &[T],
        tr: &FrontendTrace<T>,
        d_outputs: &[T],
        grads: &mut [T],
    ) {
        assert_eq!(grads.len(), p.len(), "wrong gradient length");
        assert_eq!(
            d_outputs.len(),
            tr.output.len(),
            "wrong output gradient length"
        );
        let [lp, k, _] = split(p, self.sizes());
        let [lg, dk, db] = split_mut(grads, self.sizes());
        let per_sample = self.channels * tr.recurrent.steps();
        let mut d_h = buffer(tr.batch() * tr.recurrent.steps() * self.hidden);
        for s in 0..tr.batch() {
            let d = &d_outputs[s * per_sample..][..per_sample];
            let hs = tr.recurrent.hidden_states(s);
            project_backward(hs, k, d, [&mut *dk, &mut *db], self.hidden, &mut d_h);
        }
        self.layer().backward(lp, &tr.recurrent, &d_h, None, lg);
        recycle(d_h);
    }
}

/// The `seq2seq` encoder (spec section 11, as in AURORA-CSC and QDax): an LSTM(H) encoder
/// over the T dense steps (x_t, y_t); latent = Dense(H→latent) of its final cell state
/// c_T; an LSTM(H) decoder from zero state whose input at every step is the latent vector;
/// Dense(H→2) per step, giving the reconstruction in block layout.
///
/// Parameters, flat in this order: `encoder_kernel` [2, 4H], `encoder_recurrent_kernel`
/// [H, 4H], `encoder_bias` [4H], `latent_kernel` [H, latent], `latent_bias` [latent],
/// `decoder_kernel` [latent, 4H], `decoder_recurrent_kernel` [H, 4H], `decoder_bias` [4H],
/// `output_kernel` [H, 2], `output_bias` [2].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Seq2seq {
    /// H, of both LSTMs.
    pub hidden: usize,
    /// The descriptor's dimension.
    pub latent: usize,
    /// Channels C of a step (2, x and y, for the built-in tasks): the encoder's input and
    /// the reconstruction's per step.
    pub channels: usize,
}

/// A [`Seq2seq`]'s forward pass over a batch of B trajectories (one for
/// [`Seq2seq::forward`]).
#[derive(Clone, Debug)]
pub struct Seq2seqTrace<T: Real> {
    encoder: Trace<T>,
    decoder: Trace<T>,
    /// The descriptors, one sample after another: [B, latent].
    pub latent: Vec<T>,
    /// The reconstructions, in block layout, one sample after another: [B, 2T].
    pub output: Vec<T>,
}

impl<T: Real> Seq2seqTrace<T> {
    /// Number of trajectories B.
    pub fn batch(&self) -> usize {
        self.encoder.batch()
    }
}

impl Seq2seq {
    /// Checks the settings (every other method assumes they are valid): H ≥ 1, latent ≥ 1.
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden == 0 || self.latent == 0 {
            return Err("seq2seq needs at least one hidden unit and one latent dimension".into());
        }
        Ok(())
    }

    fn encoder(&self) -> Layer {
        Layer {
            cell: Cell::Lstm,
            input: self.channels,
            hidden: self.hidden,
        }
    }

    fn decoder(&self) -> Layer {
        Layer {
            cell: Cell::Lstm,
            input: self.latent,
            hidden: self.hidden,
        }
    }

    fn sizes(&self) -> [usize; 6] {
        let (h, l) = (self.hidden, self.latent);
        [
            self.encoder().parameter_count(),
            h * l,
            l,
            self.decoder().parameter_count(),
            self.channels * h,
            self.channels,
        ]
    }

    /// The flat parameter layout.
    pub fn tensors(&self) -> Vec<Tensor> {
        let (h, l) = (self.hidden, self.latent);
        let mut shapes = self.encoder().shapes("encoder");
        shapes.push(("latent_kernel".into(), vec![h, l]));
        shapes.push(("latent_bias".into(), vec![l]));
        shapes.extend(self.decoder().shapes("decoder"));
        shapes.push(("output_kernel".into(), vec![h, self.channels]));
        shapes.push(("output_bias".into(), vec![self.channels]));
        layout(shapes)
    }

    /// (C + H + 1)·4H + (H + 1)·latent + (latent + H + 1)·4H + C·H + C (C = 2 for the
    /// built-in tasks).
    pub fn parameter_count(&self) -> usize {
        self.sizes().iter().sum()
    }

    /// Kernels uniform in ±√(1/Σshape), biases 0.
    pub fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        initial_parameters(&self.tensors(), rng)
    }

    /// The encoder half on a batch of scaled trajectories (2T values each, block layout):
    /// its trace and the latent vectors, [B, latent].
    fn encoder_pass<T: Real>(&self, p: &[T], inputs: &[&[f64]]) -> (Trace<T>, Vec<T>) {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        let (len, channels) = (common_length(inputs), self.channels);
        assert_eq!(len % channels, 0, "a trajectory holds whole steps");
        let [ep, k, b, ..] = split(p, self.sizes());
        let t_max = len / channels;
        // Block layout to one dense step after another: (x_t, y_t, …).
        let steps = inputs
            .iter()
            .flat_map(|input| {
                (0..t_max)
                    .flat_map(move |t| (0..channels).map(move |c| T::of(input[c * t_max + t])))
            })
            .collect();
        let encoder = self
            .encoder()
            .forward_batch(ep, Input::Dense(steps), inputs.len(), None);
        let mut latent = Vec::with_capacity(inputs.len() * self.latent);
        for s in 0..inputs.len() {
            let mut code = b.to_vec();
            add_product(&mut code, encoder.final_c(s), k, self.latent);
            latent.extend(code);
        }
        (encoder, latent)
    }

    /// The descriptor of one scaled trajectory (the encoder only).
    pub fn encode<T: Real>(&self, p: &[T], input: &[f64]) -> Vec<T> {
        self.encode_batch(p, &[input])
    }

    /// The descriptors of a batch of scaled trajectories of one length (the encoder only),
    /// one sample after another: [B, latent].
    pub fn encode_batch<T: Real>(&self, p: &[T], inputs: &[&[f64]]) -> Vec<T> {
        self.encoder_pass(p, inputs).1
    }

    /// The whole autoencoder on one scaled trajectory of T steps (2T values, block layout):
    /// the batch of one.
    pub fn forward<T: Real>(&self, p: &[T], input: &[f64]) -> Seq2seqTrace<T> {
        self.forward_batch(p, &[input])
    }

    /// The whole autoencoder on a batch of scaled trajectories of one length 2T. Sample b's
    /// latent and output are the same bits as [`Seq2seq::forward`] on it alone. Panics on
    /// an odd or unequal length or a wrong parameter count.
    pub fn forward_batch<T: Real>(&self, p: &[T], inputs: &[&[f64]]) -> Seq2seqTrace<T> {
        let (encoder, latent) = self.encoder_pass(p, inputs);
        let [.., dp, k, b] = split(p, self.sizes());
        let steps = encoder.steps();
        let repeated = latent
            .chunks_exact(self.latent)
            .flat_map(|code| code.repeat(steps))
            .collect();
        let decoder = self
            .decoder()
            .forward_batch(dp, Input::Dense(repeated), inputs.len(), None);
        let mut output = Vec::with_capacity(inputs.len() * self.channels * steps);
        for s in 0..inputs.len() {
            project(decoder.hidden_states(s), k, b, self.hidden, &mut output);
        }
        Seq2seqTrace {
            encoder,
            decoder,
            latent,
            output,
        }
    }

    /// Adds dL/d(parameters) into `grads`, given `d_output` = dL/d(output) (block layout).
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        tr: &Seq2seqTrace<T>,
        d_output: &[T],
        grads: &mut [T],
    ) {
        self.backward_batch(p, tr, d_output, grads);
    }

    /// Adds the sum over the batch of dL/d(parameters) into `grads`, given `d_outputs` =
    /// dL/d(output) laid out like `tr.output` ([B, 2T]). The same bits as
    /// [`Seq2seq::backward`] on each sample in turn.
    pub fn backward_batch<T: Real>(
        &self,
        p: &[T],
        tr: &Seq2seqTrace<T>,
        d_outputs: &[T],
        grads: &mut [T],
    ) {
        assert_eq!(grads.len(), p.len(), "wrong gradient length");
        assert_eq!(
            d_outputs.len(),
            tr.output.len(),
            "wrong output gradient length"
        );
        let (hn, nl, batch, steps) = (self.hidden, self.latent, tr.batch(), tr.encoder.steps());
        let [ep, lk, _, dp, ok, _] = split(p, self.sizes());
        let [eg, dlk, dlb, dg, dok, dob] = split_mut(grads, self.sizes());
        let mut d_h = buffer(batch * steps * hn);
        for s in 0..batch {
            let per_sample = self.channels * steps;
            let d = &d_outputs[s * per_sample..][..per_sample];
            let hs = tr.decoder.hidden_states(s);
            project_backward(hs, ok, d, [&mut *dok, &mut *dob], hn, &mut d_h);
        }
        let from_decoder = self.decoder().backward(dp, &tr.decoder, &d_h, None, dg);
        recycle(d_h);
        // The latent vector is every decoder step's input: its gradient is their sum.
        let mut d_c = vec![T::ZERO; batch * hn];
        let per_sample = from_decoder.inputs.chunks_exact((steps * nl).max(1));
        for (s, (d_steps, d_c)) in per_sample.zip(d_c.chunks_exact_mut(hn)).enumerate() {
            let mut d_latent = vec![T::ZERO; nl];
            for d in d_steps.chunks_exact(nl) {
                axpy(T::ONE, d, &mut d_latent);
            }
            axpy(T::ONE, &d_latent, dlb);
            product_backward(&d_latent, tr.encoder.final_c(s), lk, nl, d_c, dlk);
        }
        // Only c_T reaches the latent code; h_T and the per-step outputs are unused.
        let d_final = State {
            h: vec![T::ZERO; batch * hn],
            c: d_c,
        };
        let no_outputs = zeroed(batch * steps * hn);
        // The trajectories are data: no input gradients.
        let encoder = self.encoder();
        let (_, das) = encoder.parameter_gradients(
            Isa::best(),
            ep,
            &tr.encoder,
            &no_outputs,
            Some(&d_final),
            eg,
        );
        recycle(das);
        recycle(no_outputs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f64) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-bound..bound)).collect()
    }

    /// Asserts that `analytic[i]` is the central finite difference of `loss` at `at` in
    /// coordinate i, for every i of `indices`.
    fn check_gradient(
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
    fn sample(range: Range<usize>, n: usize) -> Vec<usize> {
        let len = range.len();
        let mut out: Vec<usize> = (0..n.min(len))
            .map(|k| range.start + k * (len - 1) / (n.min(len) - 1).max(1))
            .collect();
        out.dedup();
        out
    }

    /// Σ of w·v: a loss whose gradient with respect to v is w.
    fn weighted(w: &[f64], v: &[f64]) -> f64 {
        w.iter().zip(v).map(|(a, b)| a * b).sum()
    }

    #[test]
    fn lstm_step_by_hand() {
        // H = I = 1, x = 1, h_0 = 0.5, c_0 = 4·(ln 2 − 0.45). Gate order i, f, g, o:
        // a_i = W_i·x = ln 3 → i = 0.75; a_f = U_f·h_0 = −2 ln 3 · 0.5 → f = 0.25;
        // a_g = b_g = ln 2 → g = tanh(ln 2) = (2 − 1/2)/(2 + 1/2) = 0.6; a_o = 0 → o = 0.5.
        // c_1 = 0.25·4·(ln 2 − 0.45) + 0.75·0.6 = ln 2, h_1 = 0.5·tanh(ln 2) = 0.3.
        let (ln2, ln3) = (2f64.ln(), 3f64.ln());
        let layer = Layer {
            cell: Cell::Lstm,
            input: 1,
            hidden: 1,
        };
        let p = [
            ln3,
            0.0,
            0.0,
            0.0,
            0.0,
            -2.0 * ln3,
            0.0,
            0.0,
            0.0,
            0.0,
            ln2,
            0.0,
        ];
        let initial = State {
            h: vec![0.5],
            c: vec![4.0 * (ln2 - 0.45)],
        };
        let tr = layer.forward(&p, Input::Dense(vec![1.0]), Some(&initial));
        assert!(
            (tr.final_c(0)[0] - ln2).abs() < 1e-14,
            "{:?}",
            tr.final_c(0)
        );
        assert!(
            (tr.final_h(0)[0] - 0.3).abs() < 1e-14,
            "{:?}",
            tr.final_h(0)
        );
        assert_eq!(tr.hidden_states(0), tr.final_h(0));
    }

    #[test]
    fn gru_step_by_hand() {
        // H = I = 1, x = 1, h_0 = 0.5. Gate order z, r, n:
        // a_z = W_z·x = ln 3 → z = 0.75; a_r = U_r·h_0 = −2 ln 3 · 0.5 → r = 0.25;
        // a_n = W_n·x + U_n·(r·h_0) = 0.5 ln 3 + 4 ln 3 · 0.125 = ln 3
        //   → n = tanh(ln 3) = (3 − 1/3)/(3 + 1/3) = 0.8;
        // h_1 = z·h_0 + (1 − z)·n = 0.375 + 0.2 = 0.575.
        let ln3 = 3f64.ln();
        let layer = Layer {
            cell: Cell::Gru,
            input: 1,
            hidden: 1,
        };
        let p = [
            ln3,
            0.0,
            0.5 * ln3,
            0.0,
            -2.0 * ln3,
            4.0 * ln3,
            0.0,
            0.0,
            0.0,
        ];
        let initial = State {
            h: vec![0.5],
            c: Vec::new(),
        };
        let tr = layer.forward(&p, Input::Dense(vec![1.0]), Some(&initial));
        assert!(
            (tr.final_h(0)[0] - 0.575).abs() < 1e-14,
            "{:?}",
            tr.final_h(0)
        );
        assert!(tr.final_c(0).is_empty());
    }

    /// Checks every parameter, every dense input and the initial state of a layer on a
    /// 5-step sequence, with loss Σ_t w_t·h_t + w_h·h_T + w_c·c_T.
    fn check_layer(cell: Cell, hidden: usize, input: usize, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layer = Layer {
            cell,
            input,
            hidden,
        };
        let steps = 5;
        let lstm = cell == Cell::Lstm;
        let p = uniform(&mut rng, layer.parameter_count(), 1.0);
        let x = uniform(&mut rng, steps * input, 1.0);
        let state = |v: &[f64]| State {
            h: v[..hidden].to_vec(),
            c: if lstm {
                v[hidden..].to_vec()
            } else {
                Vec::new()
            },
        };
        let initial = uniform(&mut rng, if lstm { 2 * hidden } else { hidden }, 0.5);
        let w = uniform(&mut rng, steps * hidden, 1.0);
        let w_final = uniform(&mut rng, initial.len(), 1.0);
        let loss = |p: &[f64], x: &[f64], initial: &[f64]| {
            let tr = layer.forward(p, Input::Dense(x.to_vec()), Some(&state(initial)));
            let last = [tr.final_h(0), tr.final_c(0)].concat();
            weighted(&w, tr.hidden_states(0)) + weighted(&w_final, &last)
        };
        let tr = layer.forward(&p, Input::Dense(x.clone()), Some(&state(&initial)));
        let mut grads = vec![0.0; p.len()];
        let d = layer.backward(&p, &tr, &w, Some(&state(&w_final)), &mut grads);
        check_gradient(
            "parameters",
            |v| loss(v, &x, &initial),
            &p,
            &grads,
            0..p.len(),
        );
        check_gradient(
            "inputs",
            |v| loss(&p, v, &initial),
            &x,
            &d.inputs,
            0..x.len(),
        );
        let d_initial = [d.initial.h, d.initial.c].concat();
        check_gradient(
            "initial state",
            |v| loss(&p, &x, v),
            &initial,
            &d_initial,
            0..initial.len(),
        );
    }

    #[test]
    fn lstm_gradients_match_finite_differences() {
        check_layer(Cell::Lstm, 3, 2, 1);
        // H and I not multiples of 4 and above 4: the blocked products and their tails.
        check_layer(Cell::Lstm, 6, 5, 2);
    }

    #[test]
    fn gru_gradients_match_finite_differences() {
        check_layer(Cell::Gru, 3, 2, 3);
        check_layer(Cell::Gru, 6, 5, 4);
    }

    #[test]
    fn one_hot_input_is_a_sum_of_kernel_rows_with_true_gradients() {
        for (cell, seed) in [(Cell::Lstm, 5), (Cell::Gru, 6)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let layer = Layer {
                cell,
                input: 7,
                hidden: 3,
            };
            let p = uniform(&mut rng, layer.parameter_count(), 1.0);
            let active: Vec<usize> = (0..10).map(|_| rng.random_range(0..7)).collect();
            let mut dense = vec![0.0; 5 * 7];
            for (t, pair) in active.chunks(2).enumerate() {
                for &k in pair {
                    dense[t * 7 + k] += 1.0;
                }
            }
            let one_hot = |active: &[usize]| Input::OneHot {
                active: active.to_vec(),
                per_step: 2,
            };
            let sparse = layer.forward(&p, one_hot(&active), None);
            let full = layer.forward(&p, Input::Dense(dense), None);
            for (a, b) in sparse.hidden_states(0).iter().zip(full.hidden_states(0)) {
                assert!((a - b).abs() < 1e-14, "{cell:?}: {a} vs {b}");
            }
            let w = uniform(&mut rng, 5 * 3, 1.0);
            let mut grads = vec![0.0; p.len()];
            let d = layer.backward(&p, &sparse, &w, None, &mut grads);
            assert!(d.inputs.is_empty());
            let loss = |p: &[f64]| {
                weighted(
                    &w,
                    layer.forward(p, one_hot(&active), None).hidden_states(0),
                )
            };
            check_gradient(&format!("{cell:?} one-hot"), loss, &p, &grads, 0..p.len());
        }
    }

    #[test]
    fn frontend_gradients_match_finite_differences() {
        for (cell, seed) in [(Cell::Lstm, 7), (Cell::Gru, 8)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // A coarse grid (9 levels, 18 inputs), H = 4 and 6 steps: every parameter.
            let frontend = Frontend {
                cell,
                hidden: 4,
                quantisation: 0.25,
                channels: 2,
            };
            frontend.validate().expect("valid settings");
            let p = uniform(&mut rng, frontend.parameter_count(), 1.0);
            let input = uniform(&mut rng, 12, 1.0);
            let w = uniform(&mut rng, 12, 1.0);
            let loss = |p: &[f64]| weighted(&w, &frontend.forward(p, &input).output);
            let tr = frontend.forward(&p, &input);
            let mut grads = vec![0.0; p.len()];
            frontend.backward(&p, &tr, &w, &mut grads);
            check_gradient(&format!("{cell:?} frontend"), loss, &p, &grads, 0..p.len());
        }
    }

    #[test]
    fn frontend_gradients_at_full_length() {
        for (cell, seed) in [(Cell::Lstm, 9), (Cell::Gru, 10)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let frontend = Frontend {
                cell,
                hidden: 9,
                quantisation: QUANTISATION,
                channels: 2,
            };
            let p = frontend.initial_parameters(&mut rng);
            let input = uniform(&mut rng, 2 * STEPS, 1.0);
            let w = uniform(&mut rng, 2 * STEPS, 1.0);
            let loss = |p: &[f64]| weighted(&w, &frontend.forward(p, &input).output);
            let tr = frontend.forward(&p, &input);
            assert_eq!(tr.output.len(), 2 * STEPS);
            let mut grads = vec![0.0; p.len()];
            frontend.backward(&p, &tr, &w, &mut grads);
            let tensors = frontend.tensors();
            for t in &tensors {
                check_gradient(&t.name, loss, &p, &grads, sample(t.range(), 12));
            }
            // The kernel rows the first and last steps' tokens select.
            let width = frontend.cell.gates() * 9;
            let levels = frontend.levels();
            for token in [
                frontend.token(input[0]),
                levels + frontend.token(input[2 * STEPS - 1]),
            ] {
                check_gradient(
                    "used kernel row",
                    loss,
                    &p,
                    &grads,
                    token * width..(token + 1) * width,
                );
            }
        }
    }

    #[test]
    fn seq2seq_gradients_match_finite_differences() {
        // Small (every parameter, 6 steps), then full length with a sample of each tensor.
        for (hidden, latent, steps, per_tensor) in [(3, 2, 6, usize::MAX), (6, 3, STEPS, 12)] {
            let mut rng = ChaCha8Rng::seed_from_u64(11 + hidden as u64);
            let model = Seq2seq {
                hidden,
                latent,
                channels: 2,
            };
            model.validate().expect("valid settings");
            let mut p = model.initial_parameters(&mut rng);
            // Non-zero biases, so their gradients are not a special case.
            for t in model.tensors().iter().filter(|t| !t.is_kernel()) {
                p[t.range()].copy_from_slice(&uniform(&mut rng, t.size(), 0.3));
            }
            let input = uniform(&mut rng, 2 * steps, 1.0);
            let w = uniform(&mut rng, 2 * steps, 1.0);
            let loss = |p: &[f64]| weighted(&w, &model.forward(p, &input).output);
            let tr = model.forward(&p, &input);
            assert_eq!(tr.latent, model.encode(&p, &input));
            assert_eq!(tr.latent.len(), latent);
            let mut grads = vec![0.0; p.len()];
            model.backward(&p, &tr, &w, &mut grads);
            for t in model.tensors() {
                check_gradient(&t.name, loss, &p, &grads, sample(t.range(), per_tensor));
            }
        }
    }

    /// `x·K + b` for a kernel [in, out], written plainly.
    fn dense(x: &[f64], k: &[f64], b: &[f64]) -> Vec<f64> {
        (0..b.len())
            .map(|o| b[o] + (0..x.len()).map(|i| x[i] * k[i * b.len() + o]).sum::<f64>())
            .collect()
    }

    /// A tensor of a flat parameter vector, by name.
    fn part<'a>(p: &'a [f64], tensors: &[Tensor], name: &str) -> &'a [f64] {
        let t = tensors.iter().find(|t| t.name == name).expect(name);
        &p[t.range()]
    }

    #[test]
    fn frontend_is_one_hot_tokens_into_the_cell_then_dense() {
        // q = 0.5: 5 levels. x = −1, −0.5, 0.3, 1.2 → tokens 0, 1, round(2.6) = 3, 4 (4.4
        // clamped); y = 1, 0, −0.26, −3 → 4, 2, round(1.48) = 1, 0 (clamped).
        let input = [-1.0, -0.5, 0.3, 1.2, 1.0, 0.0, -0.26, -3.0];
        let tokens = [(0, 4), (1, 2), (3, 1), (4, 0)];
        for (cell, seed) in [(Cell::Lstm, 14), (Cell::Gru, 15)] {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let frontend = Frontend {
                cell,
                hidden: 5,
                quantisation: 0.5,
                channels: 2,
            };
            let p = uniform(&mut rng, frontend.parameter_count(), 0.8);
            let mut one_hot = vec![0.0; 4 * 10];
            for (t, (x, y)) in tokens.into_iter().enumerate() {
                one_hot[t * 10 + x] = 1.0;
                one_hot[t * 10 + 5 + y] = 1.0;
            }
            let layer = Layer {
                cell,
                input: 10,
                hidden: 5,
            };
            let cell_parameters = &p[..layer.parameter_count()];
            let tr = layer.forward(cell_parameters, Input::Dense(one_hot), None);
            let tensors = frontend.tensors();
            let (k, b) = (
                part(&p, &tensors, "output_kernel"),
                part(&p, &tensors, "output_bias"),
            );
            let got = frontend.forward(&p, &input).output;
            for (t, h) in tr.hidden_states(0).chunks(5).enumerate() {
                let xy = dense(h, k, b);
                assert!((got[t] - xy[0]).abs() < 1e-14, "{cell:?} x̂_{t}");
                assert!((got[4 + t] - xy[1]).abs() < 1e-14, "{cell:?} ŷ_{t}");
            }
        }
    }

    #[test]
    fn seq2seq_encodes_the_final_cell_state_and_decodes_from_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let (hidden, latent, steps) = (4, 3, 7);
        let model = Seq2seq {
            hidden,
            latent,
            channels: 2,
        };
        let p = uniform(&mut rng, model.parameter_count(), 0.8);
        let tensors = model.tensors();
        let input = uniform(&mut rng, 2 * steps, 1.0);
        let encoder = Layer {
            cell: Cell::Lstm,
            input: 2,
            hidden,
        };
        let decoder = Layer {
            cell: Cell::Lstm,
            input: latent,
            hidden,
        };
        let pairs: Vec<f64> = (0..steps)
            .flat_map(|t| [input[t], input[steps + t]])
            .collect();
        let start = tensors[0].start;
        let encoder_p = &p[start..start + encoder.parameter_count()];
        let encoded = encoder.forward(encoder_p, Input::Dense(pairs), None);
        let code = dense(
            encoded.final_c(0),
            part(&p, &tensors, "latent_kernel"),
            part(&p, &tensors, "latent_bias"),
        );
        let start = tensors[5].start;
        let decoder_p = &p[start..start + decoder.parameter_count()];
        let repeated: Vec<f64> = (0..steps).flat_map(|_| code.clone()).collect();
        let decoded = decoder.forward(decoder_p, Input::Dense(repeated), None);
        let tr = model.forward(&p, &input);
        for (a, b) in tr.latent.iter().zip(&code) {
            assert!((a - b).abs() < 1e-14, "latent {a} vs {b}");
        }
        let (k, b) = (
            part(&p, &tensors, "output_kernel"),
            part(&p, &tensors, "output_bias"),
        );
        for (t, h) in decoded.hidden_states(0).chunks(hidden).enumerate() {
            let xy = dense(h, k, b);
            assert!((tr.output[t] - xy[0]).abs() < 1e-14, "x̂_{t}");
            assert!((tr.output[steps + t] - xy[1]).abs() < 1e-14, "ŷ_{t}");
        }
    }

    #[test]
    fn backward_adds_into_the_gradients() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let model = Seq2seq {
            hidden: 3,
            latent: 2,
            channels: 2,
        };
        let p = model.initial_parameters(&mut rng);
        let input = uniform(&mut rng, 8, 1.0);
        let d = uniform(&mut rng, 8, 1.0);
        let tr = model.forward(&p, &input);
        let mut once = vec![0.0; p.len()];
        model.backward(&p, &tr, &d, &mut once);
        let mut twice = once.clone();
        model.backward(&p, &tr, &d, &mut twice);
        for (a, b) in once.iter().zip(&twice) {
            assert!((2.0 * a - b).abs() <= 1e-15 * a.abs().max(1.0));
        }
    }

    #[test]
    fn parameter_counts_by_hand() {
        // q = 0.0075: ⌊2/0.0075⌋ + 1 = ⌊266.67⌋ + 1 = 267 levels, I = 534.
        let lstm = Frontend::new(Cell::Lstm);
        assert_eq!(lstm.levels(), 267);
        // LSTM: (534 + 128 + 1)·512 = 339 456, Dense(128→2): 256 + 2.
        assert_eq!(lstm.parameter_count(), 339_456 + 258);
        assert_eq!(lstm.parameter_count(), 339_714);
        // GRU: (534 + 128 + 1)·384 = 254 592, + 258.
        assert_eq!(Frontend::new(Cell::Gru).parameter_count(), 254_850);
        // Seq2seq, latent 2: encoder (2 + 128 + 1)·512 = 67 072, latent 128·2 + 2 = 258,
        // decoder (2 + 128 + 1)·512 = 67 072, output 258.
        let model = Seq2seq {
            hidden: HIDDEN,
            latent: 2,
            channels: 2,
        };
        assert_eq!(model.parameter_count(), 67_072 + 258 + 67_072 + 258);
        for tensors in [lstm.tensors(), model.tensors()] {
            let last = tensors.last().expect("tensors");
            assert_eq!(
                last.range().end,
                tensors.iter().map(Tensor::size).sum::<usize>()
            );
        }
        assert_eq!(model.tensors().last().map(|t| t.range().end), Some(134_660));
    }

    #[test]
    fn initial_parameters_follow_the_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let frontend = Frontend::new(Cell::Lstm);
        let p = frontend.initial_parameters(&mut rng);
        assert_eq!(p.len(), frontend.parameter_count());
        let tensors = frontend.tensors();
        let names: Vec<&str> = tensors.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "lstm_kernel",
                "lstm_recurrent_kernel",
                "lstm_bias",
                "output_kernel",
                "output_bias"
            ]
        );
        // ±√(1/(534 + 512)), ±√(1/(128 + 512)), 0, ±√(1/(128 + 2)), 0.
        let bounds = [
            (1.0f64 / 1046.0).sqrt(),
            (1.0f64 / 640.0).sqrt(),
            0.0,
            (1.0f64 / 130.0).sqrt(),
            0.0,
        ];
        for (t, bound) in tensors.iter().zip(bounds) {
            let v = &p[t.range()];
            assert!(v.iter().all(|x| x.abs() <= bound), "{}", t.name);
            let widest = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(
                widest >= 0.9 * bound,
                "{}: spread {widest} of {bound}",
                t.name
            );
        }
    }

    #[test]
    fn quantisation_clamps_to_the_grid() {
        let frontend = Frontend::new(Cell::Lstm);
        assert_eq!(frontend.token(-1.0), 0);
        // (1 + 1)/0.0075 = 266.67 rounds to 267, clamped to the last level.
        assert_eq!(frontend.token(1.0), 266);
        assert_eq!(frontend.token(1.3), 266);
        assert_eq!(frontend.token(-1.2), 0);
        assert_eq!(frontend.token(f64::NAN), 0);
        // 1/0.0075 = 133.33 → 133; −1 + 10·0.0075 → 10; −1 + 0.0037 → 0.49 → 0.
        assert_eq!(frontend.token(0.0), 133);
        assert_eq!(frontend.token(-1.0 + 10.0 * 0.0075), 10);
        assert_eq!(frontend.token(-1.0 + 0.0037), 0);
        assert_eq!(frontend.token(-1.0 + 0.0038), 1);
        // A step that divides 2: 0.25 gives 9 levels, 1 → 8.
        let coarse = Frontend {
            quantisation: 0.25,
            ..frontend
        };
        assert_eq!((coarse.levels(), coarse.token(1.0)), (9, 8));
        // Out-of-grid trajectories still run, on the grid's end tokens.
        let p: Vec<f64> = vec![0.01; frontend.parameter_count()];
        let wild: Vec<f64> = (0..2 * STEPS).map(|i| i as f64 - 50.0).collect();
        assert!(frontend
            .forward(&p, &wild)
            .output
            .iter()
            .all(|v| v.is_finite()));
        assert!(Frontend {
            quantisation: 0.0,
            ..frontend
        }
        .validate()
        .is_err());
        assert!(Frontend {
            quantisation: f64::NAN,
            ..frontend
        }
        .validate()
        .is_err());
        assert!(Frontend {
            hidden: 0,
            ..frontend
        }
        .validate()
        .is_err());
        assert!(frontend.validate().is_ok());
    }

    /// `count` sequences of `len` values in ±1.
    fn batch_of(rng: &mut ChaCha8Rng, count: usize, len: usize) -> Vec<Vec<f64>> {
        (0..count).map(|_| uniform(rng, len, 1.0)).collect()
    }

    fn refs(v: &[Vec<f64>]) -> Vec<&[f64]> {
        v.iter().map(Vec::as_slice).collect()
    }

    /// Shapes that exercise whole and partial product tiles: H = 6 (G·H below one panel,
    /// rows in a 4 + 2 tile), H = 40 (whole panels for the LSTM, partial for the GRU), and
    /// the thesis's full size.
    const SHAPES: [(usize, usize); 3] = [(6, 7), (40, 7), (HIDDEN, STEPS)];

    #[test]
    fn frontend_batches_equal_single_samples_bit_for_bit() {
        for cell in [Cell::Lstm, Cell::Gru] {
            for (hidden, steps) in SHAPES {
                let mut rng = ChaCha8Rng::seed_from_u64(20 + hidden as u64);
                let frontend = Frontend {
                    cell,
                    hidden,
                    quantisation: 0.05,
                    channels: 2,
                };
                let p = uniform(&mut rng, frontend.parameter_count(), 0.3);
                for batch in [1, 3, 17] {
                    let what = format!("{cell:?} H={hidden} B={batch}");
                    let inputs = batch_of(&mut rng, batch, 2 * steps);
                    let d = uniform(&mut rng, batch * 2 * steps, 1.0);
                    let tr = frontend.forward_batch(&p, &refs(&inputs));
                    assert_eq!(tr.batch(), batch);
                    let mut grads = vec![0.0; p.len()];
                    frontend.backward_batch(&p, &tr, &d, &mut grads);
                    let mut one_by_one = vec![0.0; p.len()];
                    for (s, input) in inputs.iter().enumerate() {
                        let single = frontend.forward(&p, input);
                        let out = &tr.output[s * 2 * steps..][..2 * steps];
                        assert_eq!(out, single.output, "{what}: output of sample {s}");
                        let d = &d[s * 2 * steps..][..2 * steps];
                        frontend.backward(&p, &single, d, &mut one_by_one);
                    }
                    assert_eq!(grads, one_by_one, "{what}: gradients");
                    assert!(grads.iter().any(|g| *g != 0.0), "{what}: no gradient");
                }
            }
        }
    }

    #[test]
    fn seq2seq_batches_equal_single_samples_bit_for_bit() {
        for (hidden, steps) in SHAPES {
            let mut rng = ChaCha8Rng::seed_from_u64(30 + hidden as u64);
            let model = Seq2seq {
                hidden,
                latent: 3,
                channels: 2,
            };
            let p = uniform(&mut rng, model.parameter_count(), 0.3);
            for batch in [1, 3, 17] {
                let what = format!("H={hidden} B={batch}");
                let inputs = batch_of(&mut rng, batch, 2 * steps);
                let d = uniform(&mut rng, batch * 2 * steps, 1.0);
                let tr = model.forward_batch(&p, &refs(&inputs));
                assert_eq!(tr.latent, model.encode_batch(&p, &refs(&inputs)), "{what}");
                let mut grads = vec![0.0; p.len()];
                model.backward_batch(&p, &tr, &d, &mut grads);
                let mut one_by_one = vec![0.0; p.len()];
                for (s, input) in inputs.iter().enumerate() {
                    let single = model.forward(&p, input);
                    assert_eq!(tr.latent[s * 3..][..3], single.latent, "{what}: latent {s}");
                    let out = &tr.output[s * 2 * steps..][..2 * steps];
                    assert_eq!(out, single.output, "{what}: output of sample {s}");
                    let d = &d[s * 2 * steps..][..2 * steps];
                    model.backward(&p, &single, d, &mut one_by_one);
                }
                assert_eq!(grads, one_by_one, "{what}: gradients");
            }
        }
    }

    /// A layer over a batch of dense sequences from given initial states, and the same
    /// samples one by one: states, parameter, input and initial-state gradients.
    #[test]
    fn layer_batches_with_initial_states_equal_single_samples() {
        for cell in [Cell::Lstm, Cell::Gru] {
            let mut rng = ChaCha8Rng::seed_from_u64(40);
            let (input, hidden, steps, batch) = (5, 6, 4, 3);
            let layer = Layer {
                cell,
                input,
                hidden,
            };
            let lstm = cell == Cell::Lstm;
            let p = uniform(&mut rng, layer.parameter_count(), 0.5);
            let x = uniform(&mut rng, batch * steps * input, 1.0);
            let state = |rng: &mut ChaCha8Rng, n: usize| State {
                h: uniform(rng, n * hidden, 0.5),
                c: if lstm {
                    uniform(rng, n * hidden, 0.5)
                } else {
                    Vec::new()
                },
            };
            let initial = state(&mut rng, batch);
            let d_final = state(&mut rng, batch);
            let d_h = uniform(&mut rng, batch * steps * hidden, 1.0);
            let tr = layer.forward_batch(&p, Input::Dense(x.clone()), batch, Some(&initial));
            let mut grads = vec![0.0; p.len()];
            let d = layer.backward(&p, &tr, &d_h, Some(&d_final), &mut grads);
            let mut one_by_one = vec![0.0; p.len()];
            let part =
                |v: &[f64], s: usize, n: usize| v.get(s * n..(s + 1) * n).unwrap_or(&[]).to_vec();
            for s in 0..batch {
                let pick = |st: &State<f64>| State {
                    h: part(&st.h, s, hidden),
                    c: part(&st.c, s, hidden),
                };
                let xs = Input::Dense(part(&x, s, steps * input));
                let single = layer.forward(&p, xs, Some(&pick(&initial)));
                assert_eq!(tr.hidden_states(s), single.hidden_states(0), "{cell:?} {s}");
                assert_eq!(tr.final_h(s), single.final_h(0));
                assert_eq!(tr.final_c(s), single.final_c(0));
                let d_h = part(&d_h, s, steps * hidden);
                let ds = layer.backward(&p, &single, &d_h, Some(&pick(&d_final)), &mut one_by_one);
                assert_eq!(part(&d.inputs, s, steps * input), ds.inputs, "{cell:?} {s}");
                assert_eq!(pick(&d.initial), ds.initial, "{cell:?} {s}");
            }
            assert_eq!(grads, one_by_one, "{cell:?}: gradients");
        }
    }

    /// Every compiled version of the heavy loops gives the same bits as the build target's.
    #[test]
    fn instruction_sets_agree_bit_for_bit() {
        for (cell, dense) in [(Cell::Lstm, false), (Cell::Gru, false), (Cell::Lstm, true)] {
            let mut rng = ChaCha8Rng::seed_from_u64(50);
            let (hidden, steps, batch) = (40, 6, 5);
            let layer = Layer {
                cell,
                input: 9,
                hidden,
            };
            let p = uniform(&mut rng, layer.parameter_count(), 0.3);
            let input = if dense {
                Input::Dense(uniform(&mut rng, batch * steps * 9, 1.0))
            } else {
                let active = (0..batch * steps * 2)
                    .map(|_| rng.random_range(0..9))
                    .collect();
                Input::OneHot {
                    active,
                    per_step: 2,
                }
            };
            let d_h = uniform(&mut rng, batch * steps * hidden, 1.0);
            let run = |isa: Isa| {
                let tr = layer.forward_on(isa, &p, input.clone(), batch, None);
                let mut grads = vec![0.0; p.len()];
                let d = layer.backward_on(isa, &p, &tr, &d_h, None, &mut grads);
                (tr.h.clone(), grads, d)
            };
            let portable = run(Isa::portable());
            for isa in Isa::available() {
                assert!(run(isa) == portable, "{cell:?}, dense {dense}: {isa:?}");
            }
        }
    }

    /// Spare buffers come back with old contents: a pass must write every value it reads.
    #[test]
    fn stale_spare_buffers_do_not_leak_into_results() {
        let mut rng = ChaCha8Rng::seed_from_u64(60);
        for cell in [Cell::Lstm, Cell::Gru] {
            // Big enough that every buffer of the pass is a spare (≥ SPARE_MIN values).
            let frontend = Frontend {
                cell,
                hidden: HIDDEN,
                quantisation: 0.05,
                channels: 2,
            };
            let p = uniform(&mut rng, frontend.parameter_count(), 0.3);
            let inputs = batch_of(&mut rng, 9, 2 * STEPS);
            let d = uniform(&mut rng, 9 * 2 * STEPS, 1.0);
            let run = || {
                let tr = frontend.forward_batch(&p, &refs(&inputs));
                let mut grads = vec![0.0; p.len()];
                frontend.backward_batch(&p, &tr, &d, &mut grads);
                (tr.output.clone(), grads)
            };
            let clean = run();
            for _ in 0..SPARES {
                recycle(vec![f64::NAN; 1 << 19]);
            }
            assert_eq!(run(), clean, "{cell:?}");
            assert!(clean.1.iter().all(|g| g.is_finite()));
        }
    }

    #[test]
    fn an_empty_batch_gives_nothing() {
        let frontend = Frontend {
            cell: Cell::Gru,
            hidden: 5,
            quantisation: 0.5,
            channels: 2,
        };
        let p = vec![0.1; frontend.parameter_count()];
        let tr = frontend.forward_batch(&p, &[]);
        assert_eq!((tr.batch(), tr.output.len()), (0, 0));
        let mut grads = vec![0.0; p.len()];
        frontend.backward_batch(&p, &tr, &[], &mut grads);
        assert!(grads.iter().all(|g| *g == 0.0));
        let model = Seq2seq {
            hidden: 4,
            latent: 2,
            channels: 2,
        };
        let p = vec![0.1; model.parameter_count()];
        assert!(model.encode_batch(&p, &[]).is_empty());
    }

    fn exp(x: f64) -> f64 {
        Real::exp(x)
    }

    #[test]
    fn exp_sigmoid_and_tanh_are_accurate() {
        let mut worst = [0.0f64; 3];
        for i in -40_000..=40_000 {
            let x = i as f64 * 1.7e-3;
            worst[0] = worst[0].max((exp(x) / x.exp() - 1.0).abs());
            worst[1] = worst[1].max((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs());
            worst[2] = worst[2].max((tanh(x) - x.tanh()).abs());
        }
        // 2 ulp relative for exp; absolute for σ and tanh, whose values are at most 1.
        assert!(worst[0] <= 4.5e-16, "exp: {:e}", worst[0]);
        assert!(worst[1] <= 3e-16 && worst[2] <= 5e-16, "σ, tanh: {worst:?}");
        assert_eq!((exp(0.0), tanh(0.0), sigmoid(0.0)), (1.0, 0.0, 0.5));
        assert_eq!((tanh(800.0), tanh(-800.0)), (1.0, -1.0));
        assert_eq!(
            (sigmoid(800.0), sigmoid(-800.0)),
            (1.0, 1.0 / (1.0 + 709f64.exp()))
        );
        assert!(exp(1e4).is_finite() && exp(-1e4) > 0.0);
        assert!(exp(f64::NAN).is_nan() && tanh(f64::NAN).is_nan());
    }
}
