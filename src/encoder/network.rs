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

/// Latent (descriptor) dimension.
pub const LATENT: usize = 2;
const HIDDEN: usize = 5;
/// Kernel of every convolution: 2 rows × 6 columns.
const KH: usize = 2;
const KW: usize = 6;
/// Channels of the convolutions' feature maps.
const CHANNELS: usize = 2;
const LEAK: f64 = 0.2;
/// Parameter tensors.
const TENSORS: usize = 16;

/// The trajectory image the network reads: `rows` channels (the ballistic task's x's and
/// y's) of `cols` steps (its 50 points). The encoder convolves the `rows`×`cols` image, the
/// decoder the transposed `cols`×`rows` one; the dense layers' sizes follow. Spec section 9
/// defines it for 2×50 ([`Dims::POINTS`]); another task's shape generalises it by these
/// sizes alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    pub rows: usize,
    pub cols: usize,
}

impl Dims {
    /// The built-in tasks' 50 (x, y) points.
    pub const POINTS: Dims = Dims { rows: 2, cols: 50 };

    /// Values of a trajectory (the network's input and output).
    pub const fn input(&self) -> usize {
        self.rows * self.cols
    }

    const fn pooled(&self) -> usize {
        self.input() * CHANNELS
    }

    /// Each parameter tensor's name and shape (a bias is initialised to 0).
    fn tensors(&self) -> [(&'static str, [usize; 4]); TENSORS] {
        let (input, pooled) = (self.input(), self.pooled());
        [
            ("conv_kernel", [KH, KW, 1, CHANNELS]),
            ("conv_bias", [CHANNELS, 0, 0, 0]),
            ("enc_dense_kernel", [pooled, HIDDEN, 0, 0]),
            ("enc_dense_bias", [HIDDEN, 0, 0, 0]),
            ("latent_kernel", [HIDDEN, LATENT, 0, 0]),
            ("latent_bias", [LATENT, 0, 0, 0]),
            ("dec_dense_kernel", [LATENT, HIDDEN, 0, 0]),
            ("dec_dense_bias", [HIDDEN, 0, 0, 0]),
            ("dec_expand_kernel", [HIDDEN, input, 0, 0]),
            ("dec_expand_bias", [input, 0, 0, 0]),
            ("deconv1_kernel", [KH, KW, CHANNELS, 1]),
            ("deconv1_bias", [CHANNELS, 0, 0, 0]),
            ("deconv2_kernel", [KH, KW, 1, CHANNELS]),
            ("deconv2_bias", [1, 0, 0, 0]),
            ("output_kernel", [input, input, 0, 0]),
            ("output_bias", [input, 0, 0, 0]),
        ]
    }

    /// Start of each tensor in the flat parameter vector, and the total.
    fn offsets(&self) -> ([usize; TENSORS + 1], usize) {
        let mut out = [0; TENSORS + 1];
        for (t, (_, shape)) in self.tensors().iter().enumerate() {
            out[t + 1] = out[t] + shape.iter().filter(|&&d| d > 0).product::<usize>();
        }
        (out, out[TENSORS])
    }

    /// Number of parameters (11 809 for 2×50).
    pub fn parameter_count(&self) -> usize {
        self.offsets().1
    }

    fn range(&self, t: usize) -> std::ops::Range<usize> {
        let (o, _) = self.offsets();
        o[t]..o[t + 1]
    }

    /// View of one parameter tensor.
    fn tensor<'p>(&self, p: &'p [f64], t: usize) -> &'p [f64] {
        &p[self.range(t)]
    }

    /// The gradient slices of a layer's kernel `t` and its bias `t + 1` (stored next to it).
    fn layer_grads<'g>(&self, g: &'g mut [f64], t: usize) -> (&'g mut [f64], &'g mut [f64]) {
        let (o, _) = self.offsets();
        g[o[t]..o[t + 2]].split_at_mut(o[t + 1] - o[t])
    }

    fn encoder_conv(&self) -> Conv<1, CHANNELS, false> {
        Conv {
            h: self.rows,
            w: self.cols,
        }
    }

    fn deconv1(&self) -> Conv<1, CHANNELS, true> {
        Conv {
            h: self.cols,
            w: self.rows,
        }
    }

    fn deconv2(&self) -> Conv<CHANNELS, 1, true> {
        Conv {
            h: self.cols,
            w: self.rows,
        }
    }

    /// Initial parameters: kernels uniform in ±√(1/Σshape), biases 0 (spec section 9).
    pub fn initial_parameters<R: Rng>(&self, rng: &mut R) -> Vec<f64> {
        let mut p = vec![0.0; self.parameter_count()];
        for (t, (name, shape)) in self.tensors().iter().enumerate() {
            if name.ends_with("kernel") {
                let bound = (1.0 / shape.iter().sum::<usize>() as f64).sqrt();
                for v in &mut p[self.range(t)] {
                    *v = rng.random_range(-bound..bound);
                }
            }
        }
        p
    }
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

/// The encoder half: scaled trajectory → latent code, recording what backward needs.
fn encode_into(d: Dims, p: &[f64], input: &[f64], tr: &mut Trace) {
    let tensor = |t| d.tensor(p, t);
    let (eh, ew, pooled) = (d.rows, d.cols, d.pooled());
    tr.input = input.to_vec();
    tr.conv = d.encoder_conv().forward(input, tensor(0), tensor(1));
    tr.activated = tr
        .conv
        .iter()
        .map(|&v| if v > 0.0 { v } else { LEAK * v })
        .collect();
    // Max-pool 2×2, stride 1, "same": the window at (i, j) covers rows i..=i+1 and columns
    // j..=j+1 where they exist (TensorFlow pads after with -∞).
    tr.pooled = vec![0.0; pooled];
    tr.argmax = vec![0; pooled];
    for i in 0..eh {
        for j in 0..ew {
            for c in 0..CHANNELS {
                let mut best = (f64::NEG_INFINITY, 0);
                for si in i..(i + 2).min(eh) {
                    for sj in j..(j + 2).min(ew) {
                        let at = (si * ew + sj) * CHANNELS + c;
                        if tr.activated[at] > best.0 {
                            best = (tr.activated[at], at);
                        }
                    }
                }
                let o = (i * ew + j) * CHANNELS + c;
                (tr.pooled[o], tr.argmax[o]) = best;
            }
        }
    }
    tr.hidden = dense(&tr.pooled, tensor(2), tensor(3))
        .into_iter()
        .map(f64::tanh)
        .collect();
    tr.latent = dense(&tr.hidden, tensor(4), tensor(5));
}

/// The whole autoencoder on one scaled trajectory.
pub fn forward(d: Dims, p: &[f64], input: &[f64], tr: &mut Trace) {
    let tensor = |t| d.tensor(p, t);
    encode_into(d, p, input, tr);
    tr.dec_hidden = dense(&tr.latent, tensor(6), tensor(7))
        .into_iter()
        .map(f64::tanh)
        .collect();
    tr.expanded = dense(&tr.dec_hidden, tensor(8), tensor(9))
        .into_iter()
        .map(f64::tanh)
        .collect();
    // Reshaped to a 1-channel cols×rows image (50×2): element (i, j) is
    // expanded[i·rows + j].
    tr.deconv1 = d.deconv1().forward(&tr.expanded, tensor(10), tensor(11));
    tr.deconv2 = d.deconv2().forward(&tr.deconv1, tensor(12), tensor(13));
    tr.output = dense(&tr.deconv2, tensor(14), tensor(15));
}

/// The section-9 autoencoder as a [`super::Network`], over trajectories of `dims`.
#[derive(Clone, Copy, Debug)]
pub struct Autoencoder {
    pub dims: Dims,
}

impl super::TracedNetwork for Autoencoder {
    type Trace = Trace;

    fn parameter_count(&self) -> usize {
        self.dims.parameter_count()
    }

    fn latent_dim(&self) -> usize {
        LATENT
    }

    fn initial_parameters(&self, mut rng: &mut dyn rand::RngCore) -> Vec<f64> {
        self.dims.initial_parameters(&mut rng)
    }

    fn trace(&self, p: &[f64], input: &[f64]) -> Trace {
        let mut tr = Trace::default();
        forward(self.dims, p, input, &mut tr);
        tr
    }

    fn latent<'t>(&self, trace: &'t Trace) -> &'t [f64] {
        &trace.latent
    }

    fn output<'t>(&self, trace: &'t Trace) -> &'t [f64] {
        &trace.output
    }

    fn backward(
        &self,
        p: &[f64],
        trace: &Trace,
        d_output: &[f64],
        grads: &mut [f64],
        d_input: Option<&mut [f64]>,
    ) {
        backward_output(self.dims, p, trace, d_output, grads, d_input);
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        encode(self.dims, p, input).to_vec()
    }
}

/// The latent code of one scaled trajectory.
pub fn encode(d: Dims, p: &[f64], input: &[f64]) -> [f64; LATENT] {
    let mut tr = Trace::default();
    encode_into(d, p, input, &mut tr);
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

/// `dy ⊙ (1 − y²)`: back through a tanh whose output was `y`.
fn tanh_backward(dy: &[f64], y: &[f64]) -> Vec<f64> {
    dy.iter().zip(y).map(|(d, y)| d * (1.0 - y * y)).collect()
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
    dims: Dims,
    p: &[f64],
    tr: &Trace,
    d_out: &[f64],
    grads: &mut [f64],
    d_input: Option<&mut [f64]>,
) {
    let tensor = |t| dims.tensor(p, t);
    let (input, pooled) = (dims.input(), dims.pooled());
    let mut d_deconv2 = vec![0.0; input];
    let (dk, db) = dims.layer_grads(grads, 14);
    dense_backward(&tr.deconv2, tensor(14), d_out, Some(&mut d_deconv2), dk, db);
    let mut d_deconv1 = vec![0.0; pooled];
    let (dk, db) = dims.layer_grads(grads, 12);
    dims.deconv2().backward(
        &tr.deconv1,
        tensor(12),
        &d_deconv2,
        Some(&mut d_deconv1),
        dk,
        db,
    );
    let mut d_expanded = vec![0.0; input];
    let (dk, db) = dims.layer_grads(grads, 10);
    dims.deconv1().backward(
        &tr.expanded,
        tensor(10),
        &d_deconv1,
        Some(&mut d_expanded),
        dk,
        db,
    );
    let mut d_dec_hidden = vec![0.0; HIDDEN];
    let (dk, db) = dims.layer_grads(grads, 8);
    dense_backward(
        &tr.dec_hidden,
        tensor(8),
        &tanh_backward(&d_expanded, &tr.expanded),
        Some(&mut d_dec_hidden),
        dk,
        db,
    );
    let mut d_latent = vec![0.0; LATENT];
    let (dk, db) = dims.layer_grads(grads, 6);
    dense_backward(
        &tr.latent,
        tensor(6),
        &tanh_backward(&d_dec_hidden, &tr.dec_hidden),
        Some(&mut d_latent),
        dk,
        db,
    );
    let mut d_hidden = vec![0.0; HIDDEN];
    let (dk, db) = dims.layer_grads(grads, 4);
    dense_backward(
        &tr.hidden,
        tensor(4),
        &d_latent,
        Some(&mut d_hidden),
        dk,
        db,
    );
    let mut d_pooled = vec![0.0; pooled];
    let (dk, db) = dims.layer_grads(grads, 2);
    dense_backward(
        &tr.pooled,
        tensor(2),
        &tanh_backward(&d_hidden, &tr.hidden),
        Some(&mut d_pooled),
        dk,
        db,
    );
    // Max-pool routes each gradient to its window's maximum; leaky ReLU scales negatives.
    let mut d_conv = vec![0.0; pooled];
    for (o, &at) in tr.argmax.iter().enumerate() {
        d_conv[at] += d_pooled[o];
    }
    for (d, &z) in d_conv.iter_mut().zip(&tr.conv) {
        if z <= 0.0 {
            *d *= LEAK;
        }
    }
    let (dk, db) = dims.layer_grads(grads, 0);
    dims.encoder_conv()
        .backward(&tr.input, tensor(0), &d_conv, d_input, dk, db);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::{Network, TracedNetwork};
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
        let d = Dims::POINTS;
        assert_eq!(d.parameter_count(), by_hand);
        assert_eq!(d.parameter_count(), 11_809);
        // 3 channels of 25 steps: the dense layers follow the 75 values.
        let three = Dims { rows: 3, cols: 25 };
        let by_hand = (24 + 2)
            + (150 * 5 + 5)
            + (10 + 2)
            + (10 + 5)
            + (5 * 75 + 75)
            + (24 + 2)
            + (24 + 1)
            + (75 * 75 + 75);
        assert_eq!(three.parameter_count(), by_hand);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = d.initial_parameters(&mut rng);
        let mut tr = Trace::default();
        forward(d, &p, &vec![0.1; 100], &mut tr);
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
        let conv = &p[d.range(0)];
        assert!(
            conv.iter().all(|v| v.abs() <= (1.0f64 / 11.0).sqrt())
                && conv.iter().any(|v| *v != 0.0)
        );
        assert!(p[d.range(15)].iter().all(|v| *v == 0.0));
        let out = &p[d.range(14)];
        assert!(out.iter().all(|v| v.abs() <= (1.0f64 / 200.0).sqrt()));
    }

    #[test]
    fn same_padding_is_tensorflows() {
        // A kernel with a single 1 at (di, dj) shifts the image by (di − 0, dj − 2): output
        // (i, j) reads input (i + di, j + dj − 2).
        let Dims { rows: eh, cols: ew } = Dims::POINTS;
        let (dh, dw) = (ew, eh);
        let x: Vec<f64> = (0..eh * ew).map(|v| v as f64).collect();
        let mut k = vec![0.0; KH * KW];
        k[KW + 5] = 1.0; // di = 1, dj = 5
        let single: Conv<1, 1, false> = Conv { h: eh, w: ew };
        let y = single.forward(&x, &k, &[0.0]);
        assert_eq!(y[3], x[ew + 6]); // (0, 3) reads (1, 6)
        assert_eq!(y[ew + 3], 0.0); // row 2 is the bottom padding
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
        let x: Vec<f64> = (0..dh * dw * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let z: Vec<f64> = (0..dh * dw).map(|_| rng.random_range(-1.0..1.0)).collect();
        let conv: Conv<2, 1, false> = Conv { h: dh, w: dw };
        let cx = conv.forward(&x, &k, &[0.0]);
        let dz = Dims::POINTS.deconv1().forward(&z, &k, &[0.0, 0.0]);
        let lhs: f64 = cx.iter().zip(&z).map(|(a, b)| a * b).sum();
        let rhs: f64 = x.iter().zip(&dz).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
    }

    #[test]
    fn gradients_match_finite_differences_in_every_layer() {
        for d in [Dims::POINTS, Dims { rows: 3, cols: 7 }] {
            gradients_match_finite_differences(d);
        }
    }

    fn gradients_match_finite_differences(d: Dims) {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let p = d.initial_parameters(&mut rng);
        // Give the biases values too, so their gradients are not a special case.
        let mut p = p;
        for v in p.iter_mut() {
            if *v == 0.0 {
                *v = rng.random_range(-0.1..0.1);
            }
        }
        let n = d.input();
        let input: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let target: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let ae = Autoencoder { dims: d };
        let loss = |p: &[f64]| squared_error(&ae.forward(p, &input).1, &target);
        let mut grads = vec![0.0; d.parameter_count()];
        ae.sample_gradient(&p, [&input, &target], 1.0, &mut grads, None);
        for (t, (name, _)) in d.tensors().iter().enumerate() {
            // Up to 6 parameters of each tensor, spread over it.
            let r = d.range(t);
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
                    "{d:?} {} [{}]: analytic {} numeric {}",
                    name,
                    i - r.start,
                    grads[i],
                    numeric
                );
            }
        }
    }
}
