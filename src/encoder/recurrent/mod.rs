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
//!
//! Files, one concern each:
//! - `real.rs`: the element type [`Real`] (`f64` or `f32`) and its `exp`;
//! - `buffers.rs`: the thread's spare buffers (`recycle`);
//! - `products.rs`: the vector and matrix products, the tiled `gemm` and `add_outer`;
//! - `cells.rs`: σ, tanh and the LSTM and GRU cells, forward and backward;
//! - `kernels.rs`: `Kernels`, the heavy loops compiled per instruction set (the only
//!   `unsafe` here);
//! - `recurrence.rs`: the inputs' part of each step and a layer's passes through time;
//! - `layer.rs`: [`Layer`], its [`Input`], [`State`], [`InputGradients`] and [`Trace`];
//! - `frontend.rs`: [`Frontend`], and the Dense(H→C) projection it shares with seq2seq;
//! - `seq2seq.rs`: [`Seq2seq`];
//! - `testing.rs`: the helpers the unit tests share.

use std::ops::Range;

use rand::{Rng, RngCore};

mod buffers;
mod cells;
mod frontend;
mod kernels;
mod layer;
mod products;
mod real;
mod recurrence;
mod seq2seq;
#[cfg(test)]
mod testing;

pub use frontend::{Frontend, FrontendTrace};
pub use layer::{Input, InputGradients, Layer, State, Trace};
pub(crate) use products::add_row_dots;
pub use real::Real;
pub use seq2seq::{Seq2seq, Seq2seqTrace};

/// Steps of a ballistic trajectory (its 100 values are 50 (x, y) pairs).
pub const STEPS: usize = 50;
/// Hidden units of every recurrent layer in spec section 11.
pub const HIDDEN: usize = 128;
/// Token grid step of the `lstm` and `gru` encoders (spec sections 11 and 14).
pub const QUANTISATION: f64 = 0.0075;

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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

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
}
