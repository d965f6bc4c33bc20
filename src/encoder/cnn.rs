//! The convolutional image autoencoder of the AURORA paper's maze runs (Grillotti and Cully
//! 2022; the AURORA code's `cnn_ae`, `docs/spec/maze-spec.md` section 6), written out by
//! hand as the section-9 network is ([`super::network`]).
//!
//! It reads a 3 × 32 × 32 image (what the `cnn` scaler makes of a task's image:
//! [`super::model::Standardised`]):
//!
//! - encoder: three 3 × 3 convolutions of 4 feature maps ("same" padding), each with a ReLU
//!   and a 2 × 2 max-pooling (32 → 16 → 8 → 4), then dense 64 → 32 (ReLU) → d (linear);
//! - decoder: dense d → 32 → 64 (ReLU), reshaped to 4 × 4 × 4, three 3 × 3 transposed
//!   convolutions of 4 maps (stride 1, padding 1), each with a ReLU and a nearest-neighbour
//!   ×2 upsampling (4 → 8 → 16 → 32), and a last transposed convolution to the 3 channels,
//!   linear.
//!
//! Choices the spec leaves open, or where this differs from the PyTorch code on purpose:
//! feature maps are NHWC, as in the section-9 network, so the 64 features the dense layer
//! reads are in (row, column, map) order rather than PyTorch's (map, row, column), which
//! permutes that layer's kernel and nothing else (the initial distribution is the same);
//! kernels are in TensorFlow's layouts (`[kh, kw, in, out]`, transposed `[kh, kw, out, in]`,
//! dense `[in, out]`). Initialisation is PyTorch's default, uniform in ±1/√fan_in for kernels
//! and biases alike, fan_in being in·9 for a convolution, out·9 for a transposed one
//! (PyTorch reads it from the weight's second axis) and the input width for a dense layer.
//! A max-pooling passes its gradient to the first largest value of its window (row by row),
//! as PyTorch's does.

use rand::{Rng, RngCore};

use super::isa::Isa;
use super::network::{dense_backward, dense_into, squared_error, Conv};
use super::{MultiplyAdds, Network};

/// Side of the square image the network reads.
pub const SIDE: usize = 32;
/// Channels of the image (RGB).
pub const CHANNELS: usize = 3;
/// Feature maps of every hidden convolution.
const MAPS: usize = 4;
/// Units of the dense layer on each side of the latent code.
const HIDDEN: usize = 32;
/// Features after the third pooling: 4 × 4 × 4.
const FLAT: usize = (SIDE / 8) * (SIDE / 8) * MAPS;
/// Parameter tensors (a kernel and a bias per layer, 11 layers).
const TENSORS: usize = 22;

/// Values of the image (3072).
pub const INPUT: usize = SIDE * SIDE * CHANNELS;

/// The convolutional autoencoder with latent dimension `latent`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cnn {
    pub latent: usize,
}

impl Cnn {
    /// The paper's main network: a 10-dimensional latent code.
    pub const PAPER: Cnn = Cnn { latent: 10 };
}

/// Side of the feature maps at each level: 32, 16, 8, 4.
const fn side(level: usize) -> usize {
    SIDE >> level
}

impl Cnn {
    /// Each tensor's length and fan_in (for its initial bound), in parameter order.
    fn tensors(&self) -> [(usize, usize); TENSORS] {
        let d = self.latent;
        let conv = |ci: usize, co: usize| [(9 * ci * co, 9 * ci), (co, 9 * ci)];
        let transposed = |ci: usize, co: usize| [(9 * ci * co, 9 * co), (co, 9 * co)];
        let dense = |n_in: usize, n_out: usize| [(n_in * n_out, n_in), (n_out, n_in)];
        let layers = [
            conv(CHANNELS, MAPS),
            conv(MAPS, MAPS),
            conv(MAPS, MAPS),
            dense(FLAT, HIDDEN),
            dense(HIDDEN, d),
            dense(d, HIDDEN),
            dense(HIDDEN, FLAT),
            transposed(MAPS, MAPS),
            transposed(MAPS, MAPS),
            transposed(MAPS, MAPS),
            transposed(MAPS, CHANNELS),
        ];
        let mut out = [(0, 0); TENSORS];
        for (l, pair) in layers.iter().enumerate() {
            out[2 * l] = pair[0];
            out[2 * l + 1] = pair[1];
        }
        out
    }

    /// Start of each tensor in the flat parameter vector, and the end.
    fn offsets(&self) -> [usize; TENSORS + 1] {
        let mut at = [0; TENSORS + 1];
        for (t, (len, _)) in self.tensors().into_iter().enumerate() {
            at[t + 1] = at[t] + len;
        }
        at
    }
}

/// The 3 × 3 convolutions: the encoder's at levels 0, 1, 2 and the decoder's transposed
/// ones at levels 3, 2, 1 and (to the image's channels) 0.
type Encoding<const CI: usize> = Conv<CI, MAPS, 3, 3, false>;
type Decoding<const CO: usize> = Conv<MAPS, CO, 3, 3, true>;

const fn encoding<const CI: usize>(level: usize) -> Encoding<CI> {
    Conv {
        h: side(level),
        w: side(level),
    }
}

const fn decoding<const CO: usize>(level: usize) -> Decoding<CO> {
    Conv {
        h: side(level),
        w: side(level),
    }
}

/// One sample's activations and their gradients, a thread's buffers kept from one sample
/// to the next ([`super::with_work`]). Feature maps are NHWC; `conv[l]` is the encoder's
/// convolution at level l after its ReLU, `pooled[l]` its pooling (level l + 1) with the
/// index of each value's maximum in `argmax[l]`; `deconv[l]` is the decoder's transposed
/// convolution at level 3 − l after its ReLU and `up[l]` its upsampling.
#[derive(Clone, Debug)]
struct Work {
    net: Cnn,
    image: Vec<f64>,
    conv: [Vec<f64>; 3],
    pooled: [Vec<f64>; 3],
    argmax: [Vec<usize>; 3],
    hidden: Vec<f64>,
    latent: Vec<f64>,
    dec_hidden: Vec<f64>,
    expanded: Vec<f64>,
    deconv: [Vec<f64>; 3],
    up: [Vec<f64>; 3],
    /// The reconstruction, NHWC, and in the input's planar layout.
    output: Vec<f64>,
    planar: Vec<f64>,
    // Gradients.
    d_output: Vec<f64>,
    d_up: [Vec<f64>; 3],
    d_deconv: [Vec<f64>; 3],
    d_expanded: Vec<f64>,
    d_dec_hidden: Vec<f64>,
    d_latent: Vec<f64>,
    d_hidden: Vec<f64>,
    d_pooled: [Vec<f64>; 3],
    d_conv: [Vec<f64>; 3],
}

impl Work {
    fn new(net: Cnn) -> Self {
        let maps = |level: usize| vec![0.0; side(level) * side(level) * MAPS];
        let levels = |first: usize| std::array::from_fn(|l| maps(first + l));
        let decoder_levels = || std::array::from_fn(|l| maps(3 - l));
        let upsampled = || std::array::from_fn(|l| maps(2 - l));
        Self {
            net,
            image: vec![0.0; INPUT],
            conv: levels(0),
            pooled: levels(1),
            argmax: std::array::from_fn(|l| vec![0; side(l + 1) * side(l + 1) * MAPS]),
            hidden: vec![0.0; HIDDEN],
            latent: vec![0.0; net.latent],
            dec_hidden: vec![0.0; HIDDEN],
            expanded: vec![0.0; FLAT],
            deconv: decoder_levels(),
            up: upsampled(),
            output: vec![0.0; INPUT],
            planar: vec![0.0; INPUT],
            d_output: vec![0.0; INPUT],
            d_up: upsampled(),
            d_deconv: decoder_levels(),
            d_expanded: vec![0.0; FLAT],
            d_dec_hidden: vec![0.0; HIDDEN],
            d_latent: vec![0.0; net.latent],
            d_hidden: vec![0.0; HIDDEN],
            d_pooled: levels(1),
            d_conv: levels(0),
        }
    }
}

/// Runs `pass` on this thread's [`Work`] for `net`.
fn with_work<R>(net: Cnn, pass: impl FnOnce(&mut Work) -> R) -> R {
    super::with_work(|w: &Work| w.net == net, || Work::new(net), pass)
}

/// The parameters split into their tensors.
struct Tensors<'p>([&'p [f64]; TENSORS]);

impl<'p> Tensors<'p> {
    fn new(net: Cnn, p: &'p [f64]) -> Self {
        let at = net.offsets();
        Self(std::array::from_fn(|t| &p[at[t]..at[t + 1]]))
    }

    /// Kernel and bias of layer `l`.
    fn layer(&self, l: usize) -> (&'p [f64], &'p [f64]) {
        (self.0[2 * l], self.0[2 * l + 1])
    }
}

#[inline(always)]
fn relu(v: &mut [f64]) {
    v.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// Zeroes the gradient where the ReLU's output `y` was not positive.
#[inline(always)]
fn relu_backward(dy: &mut [f64], y: &[f64]) {
    for (d, &y) in dy.iter_mut().zip(y) {
        if y <= 0.0 {
            *d = 0.0;
        }
    }
}

/// 2 × 2 max-pooling of stride 2 over an n × n NHWC map: each output is the largest of its
/// window, the first in row order on a tie, whose index goes to `argmax`.
#[inline(always)]
fn max_pool(x: &[f64], n: usize, out: &mut [f64], argmax: &mut [usize]) {
    let m = n / 2;
    for i in 0..m {
        for j in 0..m {
            for c in 0..MAPS {
                let mut best = (f64::NEG_INFINITY, 0);
                for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let at = ((2 * i + a) * n + 2 * j + b) * MAPS + c;
                    if x[at] > best.0 {
                        best = (x[at], at);
                    }
                }
                let o = (i * m + j) * MAPS + c;
                (out[o], argmax[o]) = best;
            }
        }
    }
}

/// Nearest-neighbour ×2 upsampling of an n × n NHWC map.
#[inline(always)]
fn upsample(x: &[f64], n: usize, out: &mut [f64]) {
    let m = 2 * n;
    for i in 0..m {
        for j in 0..m {
            let from = ((i / 2) * n + j / 2) * MAPS;
            let to = (i * m + j) * MAPS;
            out[to..to + MAPS].copy_from_slice(&x[from..from + MAPS]);
        }
    }
}

/// Backward of [`upsample`]: each input's gradient is the sum of its four copies' (added
/// in row order), written into `dx`.
#[inline(always)]
fn upsample_backward(dy: &[f64], n: usize, dx: &mut [f64]) {
    let m = 2 * n;
    for i in 0..n {
        for j in 0..n {
            for c in 0..MAPS {
                let at = |a: usize, b: usize| ((2 * i + a) * m + 2 * j + b) * MAPS + c;
                dx[(i * n + j) * MAPS + c] =
                    ((dy[at(0, 0)] + dy[at(0, 1)]) + dy[at(1, 0)]) + dy[at(1, 1)];
            }
        }
    }
}

/// A planar image (channel after channel, as the scaler writes it) into NHWC, and back.
#[inline(always)]
fn to_nhwc(planar: &[f64], out: &mut [f64]) {
    let pixels = SIDE * SIDE;
    for (px, values) in out.chunks_exact_mut(CHANNELS).enumerate() {
        for (c, v) in values.iter_mut().enumerate() {
            *v = planar[c * pixels + px];
        }
    }
}

#[inline(always)]
fn to_planar(nhwc: &[f64], out: &mut [f64]) {
    let pixels = SIDE * SIDE;
    for (px, values) in nhwc.chunks_exact(CHANNELS).enumerate() {
        for (c, &v) in values.iter().enumerate() {
            out[c * pixels + px] = v;
        }
    }
}

/// The encoder: image → latent code, recording what backward needs.
#[inline(always)]
fn encode_into(_net: Cnn, t: &Tensors, input: &[f64], w: &mut Work) {
    to_nhwc(input, &mut w.image);
    let (k, b) = t.layer(0);
    encoding::<CHANNELS>(0).forward_by_pixel(&w.image, k, b, &mut w.conv[0]);
    for l in 0..3 {
        if l > 0 {
            let (k, b) = t.layer(l);
            encoding::<MAPS>(l).forward_by_pixel(&w.pooled[l - 1], k, b, &mut w.conv[l]);
        }
        relu(&mut w.conv[l]);
        max_pool(&w.conv[l], side(l), &mut w.pooled[l], &mut w.argmax[l]);
    }
    let (k, b) = t.layer(3);
    dense_into(&w.pooled[2], k, b, &mut w.hidden);
    relu(&mut w.hidden);
    let (k, b) = t.layer(4);
    dense_into(&w.hidden, k, b, &mut w.latent);
}

/// The whole autoencoder on one image; the reconstruction ends in `w.planar`.
#[inline(always)]
fn forward_into(net: Cnn, t: &Tensors, input: &[f64], w: &mut Work) {
    encode_into(net, t, input, w);
    let (k, b) = t.layer(5);
    dense_into(&w.latent, k, b, &mut w.dec_hidden);
    relu(&mut w.dec_hidden);
    let (k, b) = t.layer(6);
    dense_into(&w.dec_hidden, k, b, &mut w.expanded);
    relu(&mut w.expanded);
    for l in 0..3 {
        let (k, b) = t.layer(7 + l);
        let x = if l == 0 { &w.expanded } else { &w.up[l - 1] };
        decoding::<MAPS>(3 - l).forward_by_pixel(x, k, b, &mut w.deconv[l]);
        relu(&mut w.deconv[l]);
        upsample(&w.deconv[l], side(3 - l), &mut w.up[l]);
    }
    let (k, b) = t.layer(10);
    decoding::<CHANNELS>(0).forward_by_pixel(&w.up[2], k, b, &mut w.output);
    to_planar(&w.output, &mut w.planar);
}

/// Layer `l`'s gradient tensors (kernel, bias) within `grads`, laid out as `at` says.
#[inline(always)]
fn layer_grads<'g>(
    grads: &'g mut [f64],
    at: &[usize; TENSORS + 1],
    l: usize,
) -> (&'g mut [f64], &'g mut [f64]) {
    let (from, bias, to) = (at[2 * l], at[2 * l + 1], at[2 * l + 2]);
    grads[from..to].split_at_mut(bias - from)
}

/// One sample's squared error against `target` (planar), adding `weight ·` its gradient
/// into `grads`.
#[inline(always)]
fn gradient_pass(
    net: Cnn,
    t: &Tensors,
    [input, target]: [&[f64]; 2],
    weight: f64,
    w: &mut Work,
    grads: &mut [f64],
) -> f64 {
    forward_into(net, t, input, w);
    let pixels = SIDE * SIDE;
    for (px, d) in w.d_output.chunks_exact_mut(CHANNELS).enumerate() {
        for (c, d) in d.iter_mut().enumerate() {
            let i = c * pixels + px;
            *d = 2.0 * weight * (w.planar[i] - target[i]);
        }
    }
    let at = net.offsets();
    // Decoder, last layer first.
    let (k, _) = t.layer(10);
    let (dk, db) = layer_grads(grads, &at, 10);
    w.d_up[2].fill(0.0);
    decoding::<CHANNELS>(0).backward_by_pixel(
        &w.up[2],
        k,
        &w.d_output,
        Some(&mut w.d_up[2]),
        dk,
        db,
    );
    for l in (0..3).rev() {
        upsample_backward(&w.d_up[l], side(3 - l), &mut w.d_deconv[l]);
        relu_backward(&mut w.d_deconv[l], &w.deconv[l]);
        let (k, _) = t.layer(7 + l);
        let (dk, db) = layer_grads(grads, &at, 7 + l);
        let (x, dx) = if l == 0 {
            (&w.expanded, &mut w.d_expanded)
        } else {
            (&w.up[l - 1], &mut w.d_up[l - 1])
        };
        dx.fill(0.0);
        decoding::<MAPS>(3 - l).backward_by_pixel(x, k, &w.d_deconv[l], Some(dx), dk, db);
    }
    relu_backward(&mut w.d_expanded, &w.expanded);
    let dense = |l: usize, x: &[f64], dy: &[f64], dx: &mut [f64], grads: &mut [f64]| {
        let (k, _) = t.layer(l);
        let (dk, db) = layer_grads(grads, &at, l);
        dx.fill(0.0);
        dense_backward(x, k, dy, Some(dx), dk, db);
    };
    dense(6, &w.dec_hidden, &w.d_expanded, &mut w.d_dec_hidden, grads);
    relu_backward(&mut w.d_dec_hidden, &w.dec_hidden);
    dense(5, &w.latent, &w.d_dec_hidden, &mut w.d_latent, grads);
    // Encoder, from the latent code down.
    dense(4, &w.hidden, &w.d_latent, &mut w.d_hidden, grads);
    relu_backward(&mut w.d_hidden, &w.hidden);
    dense(3, &w.pooled[2], &w.d_hidden, &mut w.d_pooled[2], grads);
    for l in (0..3).rev() {
        w.d_conv[l].fill(0.0);
        for (&from, &d) in w.argmax[l].iter().zip(&w.d_pooled[l]) {
            w.d_conv[l][from] += d;
        }
        relu_backward(&mut w.d_conv[l], &w.conv[l]);
        let (k, _) = t.layer(l);
        let (dk, db) = layer_grads(grads, &at, l);
        if l == 0 {
            // The image is data: no gradient for it.
            encoding::<CHANNELS>(0).backward_into(&w.image, k, &w.d_conv[0], None, dk, db);
        } else {
            let dx = &mut w.d_pooled[l - 1];
            dx.fill(0.0);
            encoding::<MAPS>(l).backward_by_pixel(
                &w.pooled[l - 1],
                k,
                &w.d_conv[l],
                Some(dx),
                dk,
                db,
            );
        }
    }
    squared_error(&w.planar, target)
}

/// The passes of one sample, compiled for the paper's network (d = 10) as a constant, with
/// and without AVX2 ([`crate::encoder::isa::shaped`]), and for any latent size.
mod shaped {
    use super::{encode_into, forward_into, gradient_pass, Cnn, Tensors, Work};
    use crate::encoder::isa::shaped;

    shaped! {
        Cnn = Cnn::PAPER;
        /// [`gradient_pass`] of one sample.
        fn gradient(
            t: &Tensors,
            sample: [&[f64]; 2],
            weight: f64,
            w: &mut Work,
            grads: &mut [f64]
        ) -> f64 = gradient_pass
    }
    shaped! {
        Cnn = Cnn::PAPER;
        /// The whole network on one image into `w`.
        fn forward(t: &Tensors, input: &[f64], w: &mut Work) -> () = forward_into
    }
    shaped! {
        Cnn = Cnn::PAPER;
        /// The encoder on one image into `w`.
        fn encode(t: &Tensors, input: &[f64], w: &mut Work) -> () = encode_into
    }
}

impl Network for Cnn {
    fn parameter_count(&self) -> usize {
        self.offsets()[TENSORS]
    }

    fn latent_dim(&self) -> usize {
        self.latent
    }

    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.parameter_count());
        for (len, fan_in) in self.tensors() {
            let bound = 1.0 / (fan_in as f64).sqrt();
            p.extend((0..len).map(|_| rng.random_range(-bound..bound)));
        }
        p
    }

    /// The first convolution computes no input gradient (the image is data).
    fn multiply_adds(&self, _input: usize) -> MultiplyAdds {
        let conv = |taps: usize, input_gradient: bool| MultiplyAdds {
            forward: taps as u64,
            backward: taps as u64 * (1 + u64::from(input_gradient)),
        };
        let d = self.latent;
        let dense = MultiplyAdds::dense;
        conv(encoding::<CHANNELS>(0).multiply_adds(), false)
            + conv(encoding::<MAPS>(1).multiply_adds(), true)
            + conv(encoding::<MAPS>(2).multiply_adds(), true)
            + dense(FLAT, HIDDEN, true)
            + dense(HIDDEN, d, true)
            + dense(d, HIDDEN, true)
            + dense(HIDDEN, FLAT, true)
            + conv(decoding::<MAPS>(3).multiply_adds(), true)
            + conv(decoding::<MAPS>(2).multiply_adds(), true)
            + conv(decoding::<MAPS>(1).multiply_adds(), true)
            + conv(decoding::<CHANNELS>(0).multiply_adds(), true)
    }

    /// A full batch of thousands of images: fewer, larger pieces than the default 8, so
    /// that the per-piece gradient vectors stay few.
    fn chunk(&self) -> usize {
        32
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        let t = Tensors::new(*self, p);
        with_work(*self, |w| {
            inputs
                .iter()
                .map(|x| {
                    shaped::forward(Isa::best(), *self, &t, x, w);
                    (w.latent.clone(), w.planar.clone())
                })
                .collect()
        })
    }

    fn gradient_batch(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        let t = Tensors::new(*self, p);
        with_work(*self, |w| {
            inputs
                .iter()
                .zip(targets)
                .map(|(x, y)| shaped::gradient(Isa::best(), *self, &t, [x, y], weight, w, grads))
                .sum()
        })
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        let t = Tensors::new(*self, p);
        with_work(*self, |w| {
            shaped::encode(Isa::best(), *self, &t, input, w);
            w.latent.clone()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::testing::{check_gradient_against, perturbed};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn image(rng: &mut ChaCha8Rng) -> Vec<f64> {
        (0..INPUT).map(|_| rng.random_range(-1.5..1.5)).collect()
    }

    #[test]
    fn the_papers_network_has_its_parameter_count() {
        // Convolutions 9·3·4 + 4, 2 × (9·4·4 + 4); dense 64·32 + 32, 32·10 + 10,
        // 10·32 + 32, 32·64 + 64; transposed 3 × (9·4·4 + 4), 9·4·3 + 3.
        let expected = 112 + 2 * 148 + 2080 + 330 + 352 + 2112 + 3 * 148 + 111;
        assert_eq!(Cnn { latent: 10 }.parameter_count(), expected);
        assert_eq!(expected, 5837);
        assert_eq!(Cnn { latent: 2 }.parameter_count(), expected - 8 * 65);
    }

    #[test]
    fn initial_values_lie_within_pytorchs_bounds() {
        let net = Cnn { latent: 10 };
        let p = net.initial_parameters(&mut ChaCha8Rng::seed_from_u64(1));
        let at = net.offsets();
        // First convolution: fan_in 27; first transposed: fan_in 4·9 = 36 (its out
        // channels); the last: 3·9 = 27; the latent layer: 32.
        for (tensor, fan_in) in [(0, 27.0), (1, 27.0), (14, 36.0), (20, 27.0), (8, 32.0)] {
            let values = &p[at[tensor]..at[tensor + 1]];
            let bound = 1.0 / f64::sqrt(fan_in);
            assert!(values.iter().all(|v| v.abs() < bound), "tensor {tensor}");
            let largest = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(
                largest > 0.5 * bound,
                "tensor {tensor}: {largest} of {bound}"
            );
        }
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        // Against a target near the reconstruction, so that the loss is small (about 10)
        // and its differences over a step of 1e-6 keep their digits: against the image
        // itself the loss is thousands, and rounding alone moves the quotient by ~1e-6.
        for latent in [2, 10] {
            let net = Cnn { latent };
            let mut rng = ChaCha8Rng::seed_from_u64(latent as u64);
            let p = perturbed(&net, &mut rng);
            let x = image(&mut rng);
            let target: Vec<f64> = net
                .forward(&p, &x)
                .1
                .iter()
                .map(|v| v + rng.random_range(-0.1..0.1))
                .collect();
            check_gradient_against(&net, &p, &x, &target, 400);
        }
    }

    #[test]
    fn every_compiled_path_gives_the_same_bits() {
        // Each instruction set's constant-shape passes against the pass sized at run time.
        let net = Cnn::PAPER;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p = perturbed(&net, &mut rng);
        let x = image(&mut rng);
        let t = Tensors::new(net, &p);
        let run = |isa: Option<Isa>| {
            let mut w = Work::new(net);
            let mut grads = vec![0.0; p.len()];
            let loss = match isa {
                Some(isa) => shaped::gradient(isa, net, &t, [&x, &x], 0.3, &mut w, &mut grads),
                None => gradient_pass(
                    std::hint::black_box(net),
                    &t,
                    [&x, &x],
                    0.3,
                    &mut w,
                    &mut grads,
                ),
            };
            (loss.to_bits(), grads, w.planar.clone(), w.latent.clone())
        };
        let reference = run(None);
        for isa in Isa::available() {
            assert!(run(Some(isa)) == reference, "{isa:?}");
        }
    }

    #[test]
    fn pooling_and_upsampling_by_hand() {
        // One map value per pixel of a 2 × 2 image (every map the same): the largest is the
        // third, at pixel (1, 0).
        let mut x = vec![0.0; 4 * MAPS];
        for (px, v) in [1.0, -2.0, 3.0, 3.0].into_iter().enumerate() {
            x[px * MAPS..(px + 1) * MAPS].fill(v);
        }
        let (mut out, mut argmax) = (vec![0.0; MAPS], vec![0; MAPS]);
        max_pool(&x, 2, &mut out, &mut argmax);
        assert_eq!(out, vec![3.0; MAPS]);
        // The first of the two 3s, in row order.
        assert_eq!(argmax, (0..MAPS).map(|c| 2 * MAPS + c).collect::<Vec<_>>());
        let up_in: Vec<f64> = (0..4 * MAPS).map(|i| i as f64).collect();
        let mut up = vec![0.0; 16 * MAPS];
        upsample(&up_in, 2, &mut up);
        // Pixel (3, 2) of the 4 × 4 map copies pixel (1, 1) of the 2 × 2.
        assert_eq!(up[(3 * 4 + 2) * MAPS + 1], up_in[3 * MAPS + 1]);
        let mut back = vec![0.0; 4 * MAPS];
        upsample_backward(&vec![1.0; 16 * MAPS], 2, &mut back);
        assert_eq!(back, vec![4.0; 4 * MAPS]);
    }

    #[test]
    fn batches_give_each_sample_its_own_result() {
        let net = Cnn { latent: 10 };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = net.initial_parameters(&mut rng);
        let images: Vec<Vec<f64>> = (0..3).map(|_| image(&mut rng)).collect();
        let refs: Vec<&[f64]> = images.iter().map(Vec::as_slice).collect();
        let batch = net.forward_batch(&p, &refs);
        for (x, (latent, output)) in images.iter().zip(&batch) {
            let (one_latent, one_output) = net.forward(&p, x);
            assert_eq!((&one_latent, &one_output), (latent, output));
            assert_eq!(net.encode(&p, x), one_latent);
            assert_eq!((latent.len(), output.len()), (10, INPUT));
        }
        // The batch's gradient is the samples' gradients added in order.
        let mut together = vec![0.0; p.len()];
        let loss = net.gradient_batch(&p, &refs, &refs, 0.5, &mut together);
        let mut one_by_one = vec![0.0; p.len()];
        let mut losses = 0.0;
        for x in &refs {
            losses += net.gradient(&p, x, x, 0.5, &mut one_by_one);
        }
        assert_eq!((loss, &together), (losses, &one_by_one));
        // Taps inside a "same" 3 × 3 window over n × n: (3n − 2)² per channel pair. Forward:
        // 94²·12 + 46²·16 + 22²·16 (encoder), 64·32 + 32·10 + 10·32 + 32·64 (dense),
        // 10²·16 + 22²·16 + 46²·16 + 94²·12 (decoder); backward twice each, but the first
        // convolution's once (no gradient for the image).
        let forward = 106_032 + 33_856 + 7744 + 4736 + 1600 + 7744 + 33_856 + 106_032;
        assert_eq!(
            net.multiply_adds(INPUT),
            MultiplyAdds {
                forward,
                backward: 2 * forward - 106_032
            }
        );
    }
}
