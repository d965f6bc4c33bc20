//! The convolutional autoencoder of the ballistic task (spec section 9), written out by hand:
//! forward pass, backward pass and parameter layout, in `f64`.
//!
//! Why not burn: this network has 11 809 parameters and the thesis trains it one sample at
//! a time. At that size a training step is a few tens of microseconds of arithmetic, and a
//! framework's per-operation overhead (tensor allocation, the autodiff graph, dispatch) would
//! dominate it; the benchmark in `aurora bench-encoder` and the closing notes give the
//! measurement. Hand-written loops also make every step bit-reproducible and keep the clean
//! build in seconds.
//!
//! Tensors follow TensorFlow's conventions, so that the layers mean what the thesis code
//! meant: images are NHWC (`(i·W + j)·C + c`), convolution kernels `[kh, kw, in, out]`,
//! transposed-convolution kernels `[kh, kw, out, in]`, dense kernels `[in, out]`. "Same"
//! padding with an even kernel pads `(k − 1) / 2` before and the rest after (top 0 /
//! bottom 1, left 2 / right 3 for a 2×6 kernel), exactly as TensorFlow does.

use rand::Rng;

/// Length of a trajectory (the network's input and output).
pub const INPUT: usize = 100;
/// Latent (descriptor) dimension.
pub const LATENT: usize = 2;
const HIDDEN: usize = 5;
/// Kernel of every convolution: 2 rows × 6 columns.
const KH: usize = 2;
const KW: usize = 6;
/// The encoder's image: 2 rows (x's, y's) × 50 columns, 1 channel in, 2 out.
const EH: usize = 2;
const EW: usize = 50;
/// The decoder's image: 50 rows × 2 columns.
const DH: usize = 50;
const DW: usize = 2;
const CHANNELS: usize = 2;
const POOLED: usize = EH * EW * CHANNELS;
const LEAK: f64 = 0.2;

/// A parameter tensor: name, shape, and whether it is a bias (initialised to 0).
const TENSORS: [(&str, &[usize]); 16] = [
    ("conv_kernel", &[KH, KW, 1, CHANNELS]),
    ("conv_bias", &[CHANNELS]),
    ("enc_dense_kernel", &[POOLED, HIDDEN]),
    ("enc_dense_bias", &[HIDDEN]),
    ("latent_kernel", &[HIDDEN, LATENT]),
    ("latent_bias", &[LATENT]),
    ("dec_dense_kernel", &[LATENT, HIDDEN]),
    ("dec_dense_bias", &[HIDDEN]),
    ("dec_expand_kernel", &[HIDDEN, INPUT]),
    ("dec_expand_bias", &[INPUT]),
    ("deconv1_kernel", &[KH, KW, CHANNELS, 1]),
    ("deconv1_bias", &[CHANNELS]),
    ("deconv2_kernel", &[KH, KW, 1, CHANNELS]),
    ("deconv2_bias", &[1]),
    ("output_kernel", &[INPUT, INPUT]),
    ("output_bias", &[INPUT]),
];

/// Start of each tensor in the flat parameter vector, and the total.
const fn offsets() -> ([usize; 16], usize) {
    let mut out = [0; 16];
    let mut at = 0;
    let mut i = 0;
    while i < 16 {
        out[i] = at;
        let shape = TENSORS[i].1;
        let mut size = 1;
        let mut d = 0;
        while d < shape.len() {
            size *= shape[d];
            d += 1;
        }
        at += size;
        i += 1;
    }
    (out, at)
}

const OFFSETS: [usize; 16] = offsets().0;
/// Number of parameters.
pub const PARAMETERS: usize = offsets().1;

fn range(t: usize) -> std::ops::Range<usize> {
    OFFSETS[t]..if t + 1 < 16 {
        OFFSETS[t + 1]
    } else {
        PARAMETERS
    }
}

/// Initial parameters: kernels uniform in ±√(1/Σshape), biases 0 (spec section 9).
pub fn initial_parameters<R: Rng>(rng: &mut R) -> Vec<f64> {
    let mut p = vec![0.0; PARAMETERS];
    for (t, (name, shape)) in TENSORS.iter().enumerate() {
        if name.ends_with("kernel") {
            let bound = (1.0 / shape.iter().sum::<usize>() as f64).sqrt();
            for v in &mut p[range(t)] {
                *v = rng.random_range(-bound..bound);
            }
        }
    }
    p
}

/// A stride-1 "same" convolution layer over an h×w image with `CI` input and `CO` output
/// channels: a correlation with a [KH, KW, CI, CO] kernel, or (`TRANSPOSED`) its adjoint
/// with a [KH, KW, CO, CI] kernel, as TensorFlow's `conv2d_transpose` defines it.
/// The channel counts and the direction are type parameters, so the per-tap loops unroll.
#[derive(Clone, Copy, Debug)]
struct Conv<const CI: usize, const CO: usize, const TRANSPOSED: bool> {
    h: usize,
    w: usize,
}

const ENCODER_CONV: Conv<1, CHANNELS, false> = Conv { h: EH, w: EW };
const DECONV1: Conv<1, CHANNELS, true> = Conv { h: DH, w: DW };
const DECONV2: Conv<CHANNELS, 1, true> = Conv { h: DH, w: DW };

impl<const CI: usize, const CO: usize, const TRANSPOSED: bool> Conv<CI, CO, TRANSPOSED> {
    /// Calls `f(output pixel, input pixel, kernel tap)` for every tap that lands inside the
    /// image: output (i, j) reads input (i + di − pt, j + dj − pl), or for the transpose
    /// (i − di + pt, j − dj + pl), with pt = (KH − 1)/2 and pl = (KW − 1)/2. The valid taps
    /// of a row or column form one range, so the loops carry no bounds tests.
    #[inline(always)]
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (pt, pl) = ((KH - 1) / 2, (KW - 1) / 2);
        let (h, w) = (self.h, self.w);
        for i in 0..h {
            for di in self.taps(i, KH, pt, h) {
                let si = self.source(i, di, pt);
                for j in 0..w {
                    for dj in self.taps(j, KW, pl, w) {
                        let sj = self.source(j, dj, pl);
                        f(i * w + j, si * w + sj, di * KW + dj);
                    }
                }
            }
        }
    }

    /// The kernel offsets along one axis whose source index lies in `0..n`.
    #[inline(always)]
    fn taps(&self, at: usize, k: usize, pad: usize, n: usize) -> std::ops::Range<usize> {
        if TRANSPOSED {
            // source = at + pad − d ∈ [0, n)
            (at + pad + 1).saturating_sub(n)..(at + pad + 1).min(k)
        } else {
            // source = at + d − pad ∈ [0, n)
            pad.saturating_sub(at)..(n + pad - at).min(k)
        }
    }

    #[inline(always)]
    fn source(&self, at: usize, d: usize, pad: usize) -> usize {
        if TRANSPOSED {
            at + pad - d
        } else {
            at + d - pad
        }
    }

    /// Kernel strides of an input channel and of an output channel within one tap: the
    /// kernel is [KH, KW, ci, co], or [KH, KW, co, ci] when transposed.
    #[inline(always)]
    fn strides(&self) -> (usize, usize) {
        if TRANSPOSED {
            (1, CI)
        } else {
            (CO, 1)
        }
    }

    /// The layer's output (h×w×co) for an input `x` (h×w×ci).
    fn forward(&self, x: &[f64], k: &[f64], b: &[f64]) -> Vec<f64> {
        let (ci, co) = (CI, CO);
        let mut out: Vec<f64> = b
            .iter()
            .copied()
            .cycle()
            .take(self.h * self.w * co)
            .collect();
        let (sm, sc) = self.strides();
        self.for_each_tap(|o, s, tap| {
            let kb = tap * ci * co;
            for m in 0..ci {
                let xv = x[s * ci + m];
                for c in 0..co {
                    out[o * co + c] += xv * k[kb + m * sm + c * sc];
                }
            }
        });
        out
    }

    /// Backward pass: accumulates into `dx` (if given), `dk` and `db`.
    fn backward(
        &self,
        x: &[f64],
        k: &[f64],
        dout: &[f64],
        mut dx: Option<&mut [f64]>,
        dk: &mut [f64],
        db: &mut [f64],
    ) {
        let (ci, co) = (CI, CO);
        for d in dout.chunks_exact(co) {
            for (dbv, dv) in db.iter_mut().zip(d) {
                *dbv += dv;
            }
        }
        let (sm, sc) = self.strides();
        self.for_each_tap(|o, s, tap| {
            let kb = tap * ci * co;
            for m in 0..ci {
                let xi = s * ci + m;
                let mut acc = 0.0;
                for c in 0..co {
                    let ki = kb + m * sm + c * sc;
                    let d = dout[o * co + c];
                    dk[ki] += x[xi] * d;
                    acc += k[ki] * d;
                }
                if let Some(dx) = dx.as_deref_mut() {
                    dx[xi] += acc;
                }
            }
        });
    }
}

/// Dot product with four running sums, so the additions pipeline (a single running sum is
/// one long dependency chain); the order is fixed, so the result is reproducible.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `x · W + b` for a kernel [n_in, n_out].
pub(crate) fn dense(x: &[f64], k: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = b.to_vec();
    for (i, &xv) in x.iter().enumerate() {
        let row = &k[i * b.len()..(i + 1) * b.len()];
        for (o, kv) in out.iter_mut().zip(row) {
            *o += xv * kv;
        }
    }
    out
}

/// Backward of [`dense`]: accumulates `dk`, `db` and (if given) `dx`.
pub(crate) fn dense_backward(
    x: &[f64],
    k: &[f64],
    dout: &[f64],
    dx: Option<&mut [f64]>,
    dk: &mut [f64],
    db: &mut [f64],
) {
    let n = dout.len();
    for (dbv, dv) in db.iter_mut().zip(dout) {
        *dbv += dv;
    }
    for (i, &xv) in x.iter().enumerate() {
        for (dkv, dv) in dk[i * n..(i + 1) * n].iter_mut().zip(dout) {
            *dkv += xv * dv;
        }
    }
    if let Some(dx) = dx {
        for (i, dxv) in dx.iter_mut().enumerate() {
            *dxv += dot(&k[i * n..(i + 1) * n], dout);
        }
    }
}

/// Everything the backward pass needs from a forward pass.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    input: Vec<f64>,
    conv: Vec<f64>,
    activated: Vec<f64>,
    /// Index (into `activated`) of each pooled value's maximum.
    argmax: Vec<usize>,
    pooled: Vec<f64>,
    hidden: Vec<f64>,
    pub latent: Vec<f64>,
    dec_hidden: Vec<f64>,
    expanded: Vec<f64>,
    deconv1: Vec<f64>,
    deconv2: Vec<f64>,
    pub output: Vec<f64>,
}

/// View of one parameter tensor.
fn tensor(p: &[f64], t: usize) -> &[f64] {
    &p[range(t)]
}

/// The encoder half: scaled trajectory → latent code, recording what backward needs.
fn encode_into(p: &[f64], input: &[f64], tr: &mut Trace) {
    tr.input = input.to_vec();
    tr.conv = ENCODER_CONV.forward(input, tensor(p, 0), tensor(p, 1));
    tr.activated = tr
        .conv
        .iter()
        .map(|&v| if v > 0.0 { v } else { LEAK * v })
        .collect();
    // Max-pool 2×2, stride 1, "same": the window at (i, j) covers rows i..=i+1 and columns
    // j..=j+1 where they exist (TensorFlow pads after with -∞).
    tr.pooled = vec![0.0; POOLED];
    tr.argmax = vec![0; POOLED];
    for i in 0..EH {
        for j in 0..EW {
            for c in 0..CHANNELS {
                let mut best = (f64::NEG_INFINITY, 0);
                for si in i..(i + 2).min(EH) {
                    for sj in j..(j + 2).min(EW) {
                        let at = (si * EW + sj) * CHANNELS + c;
                        if tr.activated[at] > best.0 {
                            best = (tr.activated[at], at);
                        }
                    }
                }
                let o = (i * EW + j) * CHANNELS + c;
                (tr.pooled[o], tr.argmax[o]) = best;
            }
        }
    }
    tr.hidden = dense(&tr.pooled, tensor(p, 2), tensor(p, 3))
        .into_iter()
        .map(f64::tanh)
        .collect();
    tr.latent = dense(&tr.hidden, tensor(p, 4), tensor(p, 5));
}

/// The whole autoencoder on one scaled trajectory.
pub fn forward(p: &[f64], input: &[f64], tr: &mut Trace) {
    encode_into(p, input, tr);
    tr.dec_hidden = dense(&tr.latent, tensor(p, 6), tensor(p, 7))
        .into_iter()
        .map(f64::tanh)
        .collect();
    tr.expanded = dense(&tr.dec_hidden, tensor(p, 8), tensor(p, 9))
        .into_iter()
        .map(f64::tanh)
        .collect();
    // Reshaped to a 1-channel 50×2 image: element (i, j) is expanded[i·2 + j].
    tr.deconv1 = DECONV1.forward(&tr.expanded, tensor(p, 10), tensor(p, 11));
    tr.deconv2 = DECONV2.forward(&tr.deconv1, tensor(p, 12), tensor(p, 13));
    tr.output = dense(&tr.deconv2, tensor(p, 14), tensor(p, 15));
}

/// The section-9 autoencoder as a [`super::Network`].
#[derive(Clone, Copy, Debug)]
pub struct Autoencoder;

impl super::Network for Autoencoder {
    fn parameter_count(&self) -> usize {
        PARAMETERS
    }

    fn latent_dim(&self) -> usize {
        LATENT
    }

    fn initial_parameters(&self, mut rng: &mut dyn rand::RngCore) -> Vec<f64> {
        initial_parameters(&mut rng)
    }

    fn forward(&self, p: &[f64], input: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut tr = Trace::default();
        forward(p, input, &mut tr);
        (tr.latent, tr.output)
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        encode(p, input).to_vec()
    }

    fn gradient(
        &self,
        p: &[f64],
        input: &[f64],
        target: &[f64],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        let mut tr = Trace::default();
        forward(p, input, &mut tr);
        backward(p, &tr, target, weight, grads);
        squared_error(&tr.output, target)
    }
}

/// The latent code of one scaled trajectory.
pub fn encode(p: &[f64], input: &[f64]) -> [f64; LATENT] {
    let mut tr = Trace::default();
    encode_into(p, input, &mut tr);
    [tr.latent[0], tr.latent[1]]
}

/// Squared error summed over the outputs.
pub fn squared_error(output: &[f64], target: &[f64]) -> f64 {
    output
        .iter()
        .zip(target)
        .map(|(o, t)| (o - t) * (o - t))
        .sum()
}

/// The gradient slices of a layer's kernel `t` and its bias `t + 1` (stored next to it).
fn layer_grads(g: &mut [f64], t: usize) -> (&mut [f64], &mut [f64]) {
    g[OFFSETS[t]..range(t + 1).end].split_at_mut(range(t).len())
}

/// `dy ⊙ (1 − y²)`: back through a tanh whose output was `y`.
fn tanh_backward(dy: &[f64], y: &[f64]) -> Vec<f64> {
    dy.iter().zip(y).map(|(d, y)| d * (1.0 - y * y)).collect()
}

/// Adds `weight · ∂(squared error)/∂parameters` of the traced sample to `grads`.
pub fn backward(p: &[f64], tr: &Trace, target: &[f64], weight: f64, grads: &mut [f64]) {
    let d_out = squared_error_gradient(&tr.output, target, weight);
    backward_output(p, tr, &d_out, grads, None);
}

/// `weight · ∂/∂output` of the squared error summed over the outputs.
pub fn squared_error_gradient(output: &[f64], target: &[f64], weight: f64) -> Vec<f64> {
    output
        .iter()
        .zip(target)
        .map(|(o, t)| 2.0 * weight * (o - t))
        .collect()
}

/// Back-propagates `d_out` (∂loss/∂output) of the traced sample: adds the parameters'
/// gradient to `grads` and, if given, the input's to `d_input` (for a network that feeds
/// this autoencoder).
pub fn backward_output(
    p: &[f64],
    tr: &Trace,
    d_out: &[f64],
    grads: &mut [f64],
    d_input: Option<&mut [f64]>,
) {
    let mut d_deconv2 = vec![0.0; INPUT];
    let (dk, db) = layer_grads(grads, 14);
    dense_backward(
        &tr.deconv2,
        tensor(p, 14),
        d_out,
        Some(&mut d_deconv2),
        dk,
        db,
    );
    let mut d_deconv1 = vec![0.0; DH * DW * CHANNELS];
    let (dk, db) = layer_grads(grads, 12);
    DECONV2.backward(
        &tr.deconv1,
        tensor(p, 12),
        &d_deconv2,
        Some(&mut d_deconv1),
        dk,
        db,
    );
    let mut d_expanded = vec![0.0; INPUT];
    let (dk, db) = layer_grads(grads, 10);
    DECONV1.backward(
        &tr.expanded,
        tensor(p, 10),
        &d_deconv1,
        Some(&mut d_expanded),
        dk,
        db,
    );
    let mut d_dec_hidden = vec![0.0; HIDDEN];
    let (dk, db) = layer_grads(grads, 8);
    dense_backward(
        &tr.dec_hidden,
        tensor(p, 8),
        &tanh_backward(&d_expanded, &tr.expanded),
        Some(&mut d_dec_hidden),
        dk,
        db,
    );
    let mut d_latent = vec![0.0; LATENT];
    let (dk, db) = layer_grads(grads, 6);
    dense_backward(
        &tr.latent,
        tensor(p, 6),
        &tanh_backward(&d_dec_hidden, &tr.dec_hidden),
        Some(&mut d_latent),
        dk,
        db,
    );
    let mut d_hidden = vec![0.0; HIDDEN];
    let (dk, db) = layer_grads(grads, 4);
    dense_backward(
        &tr.hidden,
        tensor(p, 4),
        &d_latent,
        Some(&mut d_hidden),
        dk,
        db,
    );
    let mut d_pooled = vec![0.0; POOLED];
    let (dk, db) = layer_grads(grads, 2);
    dense_backward(
        &tr.pooled,
        tensor(p, 2),
        &tanh_backward(&d_hidden, &tr.hidden),
        Some(&mut d_pooled),
        dk,
        db,
    );
    // Max-pool routes each gradient to its window's maximum; leaky ReLU scales negatives.
    let mut d_conv = vec![0.0; POOLED];
    for (o, &at) in tr.argmax.iter().enumerate() {
        d_conv[at] += d_pooled[o];
    }
    for (d, &z) in d_conv.iter_mut().zip(&tr.conv) {
        if z <= 0.0 {
            *d *= LEAK;
        }
    }
    let (dk, db) = layer_grads(grads, 0);
    ENCODER_CONV.backward(&tr.input, tensor(p, 0), &d_conv, d_input, dk, db);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn parameter_count_matches_section_9_by_hand() {
        // conv 2·6·1·2 + 2, dense 200·5 + 5, 5·2 + 2, 2·5 + 5, 5·100 + 100,
        // deconv 2·6·2·1 + 2, 2·6·1·2 + 1, dense 100·100 + 100.
        let by_hand = (24 + 2)
            + (1000 + 5)
            + (10 + 2)
            + (10 + 5)
            + (500 + 100)
            + (24 + 2)
            + (24 + 1)
            + (10_000 + 100);
        assert_eq!(PARAMETERS, by_hand);
        assert_eq!(PARAMETERS, 11_809);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = initial_parameters(&mut rng);
        let mut tr = Trace::default();
        forward(&p, &vec![0.1; INPUT], &mut tr);
        assert_eq!(
            (
                tr.conv.len(),
                tr.pooled.len(),
                tr.hidden.len(),
                tr.latent.len()
            ),
            (200, 200, 5, 2)
        );
        assert_eq!(
            (
                tr.dec_hidden.len(),
                tr.expanded.len(),
                tr.deconv1.len(),
                tr.deconv2.len(),
                tr.output.len()
            ),
            (5, 100, 200, 100, 100)
        );
        // Kernels within ±√(1/Σshape), biases zero.
        let conv = &p[range(0)];
        assert!(
            conv.iter().all(|v| v.abs() <= (1.0f64 / 11.0).sqrt())
                && conv.iter().any(|v| *v != 0.0)
        );
        assert!(p[range(15)].iter().all(|v| *v == 0.0));
        let out = &p[range(14)];
        assert!(out.iter().all(|v| v.abs() <= (1.0f64 / 200.0).sqrt()));
    }

    #[test]
    fn same_padding_is_tensorflows() {
        // A kernel with a single 1 at (di, dj) shifts the image by (di − 0, dj − 2): output
        // (i, j) reads input (i + di, j + dj − 2).
        let x: Vec<f64> = (0..EH * EW).map(|v| v as f64).collect();
        let mut k = vec![0.0; KH * KW];
        k[KW + 5] = 1.0; // di = 1, dj = 5
        let single: Conv<1, 1, false> = Conv { h: EH, w: EW };
        let y = single.forward(&x, &k, &[0.0]);
        assert_eq!(y[3], x[EW + 6]); // (0, 3) reads (1, 6)
        assert_eq!(y[EW + 3], 0.0); // row 2 is the bottom padding
        assert_eq!(y[47], 0.0); // (0, 47) reads column 50: right padding
        let mut k = vec![0.0; KH * KW];
        k[0] = 1.0; // di = 0, dj = 0: reads (i, j − 2)
        let y = single.forward(&x, &k, &[0.0]);
        assert_eq!((y[0], y[1], y[2]), (0.0, 0.0, x[0]));
        // The transposed convolution is the adjoint: <conv(x), z> = <x, deconv(z)>.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let k: Vec<f64> = (0..KH * KW * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let x: Vec<f64> = (0..DH * DW * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let z: Vec<f64> = (0..DH * DW).map(|_| rng.random_range(-1.0..1.0)).collect();
        let conv: Conv<2, 1, false> = Conv { h: DH, w: DW };
        let cx = conv.forward(&x, &k, &[0.0]);
        let dz = DECONV1.forward(&z, &k, &[0.0, 0.0]);
        let lhs: f64 = cx.iter().zip(&z).map(|(a, b)| a * b).sum();
        let rhs: f64 = x.iter().zip(&dz).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
    }

    #[test]
    fn gradients_match_finite_differences_in_every_layer() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let p = initial_parameters(&mut rng);
        // Give the biases values too, so their gradients are not a special case.
        let mut p = p;
        for v in p.iter_mut() {
            if *v == 0.0 {
                *v = rng.random_range(-0.1..0.1);
            }
        }
        let input: Vec<f64> = (0..INPUT).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f64> = (0..INPUT).map(|_| rng.random_range(-1.0..1.0)).collect();
        let loss = |p: &[f64]| {
            let mut tr = Trace::default();
            forward(p, &input, &mut tr);
            squared_error(&tr.output, &target)
        };
        let mut tr = Trace::default();
        forward(&p, &input, &mut tr);
        let mut grads = vec![0.0; PARAMETERS];
        backward(&p, &tr, &target, 1.0, &mut grads);
        for (t, (name, _)) in TENSORS.iter().enumerate() {
            // Up to 6 parameters of each tensor, spread over it.
            let r = range(t);
            let step = (r.len() / 6).max(1);
            for i in r.clone().step_by(step).take(6) {
                let h = 1e-5;
                let mut up = p.clone();
                up[i] += h;
                let mut down = p.clone();
                down[i] -= h;
                let numeric = (loss(&up) - loss(&down)) / (2.0 * h);
                // Central differences of a loss of order 10 carry ~1e-10 of rounding noise.
                let tolerance = 1e-8 + 1e-5 * numeric.abs();
                assert!(
                    (numeric - grads[i]).abs() < tolerance,
                    "{} [{}]: analytic {} numeric {}",
                    name,
                    i - r.start,
                    grads[i],
                    numeric
                );
            }
        }
    }
}
