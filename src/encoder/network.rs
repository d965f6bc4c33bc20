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

use super::isa::Isa;
use super::recurrent::add_row_dots;
use super::MultiplyAdds;

/// Latent (descriptor) dimension.
pub const LATENT: usize = 2;
const HIDDEN: usize = 5;
/// Kernel of every convolution: 2 rows × 6 columns.
const KERNEL_H: usize = 2;
const KERNEL_W: usize = 6;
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
            ("conv_kernel", [KERNEL_H, KERNEL_W, 1, CHANNELS]),
            ("conv_bias", [CHANNELS, 0, 0, 0]),
            ("enc_dense_kernel", [pooled, HIDDEN, 0, 0]),
            ("enc_dense_bias", [HIDDEN, 0, 0, 0]),
            ("latent_kernel", [HIDDEN, LATENT, 0, 0]),
            ("latent_bias", [LATENT, 0, 0, 0]),
            ("dec_dense_kernel", [LATENT, HIDDEN, 0, 0]),
            ("dec_dense_bias", [HIDDEN, 0, 0, 0]),
            ("dec_expand_kernel", [HIDDEN, input, 0, 0]),
            ("dec_expand_bias", [input, 0, 0, 0]),
            ("deconv1_kernel", [KERNEL_H, KERNEL_W, CHANNELS, 1]),
            ("deconv1_bias", [CHANNELS, 0, 0, 0]),
            ("deconv2_kernel", [KERNEL_H, KERNEL_W, 1, CHANNELS]),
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

    fn encoder_conv(&self) -> Conv9<1, CHANNELS, false> {
        Conv {
            h: self.rows,
            w: self.cols,
        }
    }

    fn deconv1(&self) -> Conv9<1, CHANNELS, true> {
        Conv {
            h: self.cols,
            w: self.rows,
        }
    }

    fn deconv2(&self) -> Conv9<CHANNELS, 1, true> {
        Conv {
            h: self.cols,
            w: self.rows,
        }
    }

    /// Multiply-adds of one sample ([`MultiplyAdds`]); `input_gradient`: whether the
    /// trajectory's gradient is computed (under `lstm` and `gru`, whose front end feeds it).
    pub fn multiply_adds(&self, input_gradient: bool) -> MultiplyAdds {
        let conv = |taps: usize, input_gradient: bool| MultiplyAdds {
            forward: taps as u64,
            backward: taps as u64 * (1 + u64::from(input_gradient)),
        };
        let (input, pooled) = (self.input(), self.pooled());
        let dense = MultiplyAdds::dense;
        conv(self.encoder_conv().multiply_adds(), input_gradient)
            + dense(pooled, HIDDEN, true)
            + dense(HIDDEN, LATENT, true)
            + dense(LATENT, HIDDEN, true)
            + dense(HIDDEN, input, true)
            + conv(self.deconv1().multiply_adds(), true)
            + conv(self.deconv2().multiply_adds(), true)
            + dense(input, input, true)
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

/// A stride-1 "same" convolution layer over an h×w image (NHWC) with `CI` input and `CO`
/// output channels: a correlation with a [KH, KW, CI, CO] kernel, or (`TRANSPOSED`) its
/// adjoint with a [KH, KW, CO, CI] kernel, as TensorFlow's `conv2d_transpose` defines it
/// (for a 3 × 3 kernel, PyTorch's `ConvTranspose2d` of stride 1 and padding 1 with its
/// weight's spatial axes in the same order). The kernel size, the channel counts and the
/// direction are type parameters, so the per-tap loops unroll.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Conv<
    const CI: usize,
    const CO: usize,
    const KH: usize,
    const KW: usize,
    const TRANSPOSED: bool,
> {
    pub(crate) h: usize,
    pub(crate) w: usize,
}

/// The section-9 network's 2 × 6 convolutions.
type Conv9<const CI: usize, const CO: usize, const TRANSPOSED: bool> =
    Conv<CI, CO, KERNEL_H, KERNEL_W, TRANSPOSED>;

/// Output pixels one call of the pixel-major passes works on at once: independent sums, so
/// that their additions overlap.
const GROUP: usize = 4;

impl<
        const CI: usize,
        const CO: usize,
        const KH: usize,
        const KW: usize,
        const TRANSPOSED: bool,
    > Conv<CI, CO, KH, KW, TRANSPOSED>
{
    /// Along one axis of `n` pixels with a kernel of `k` and "same" padding `(k − 1)/2`
    /// before: the shift from an output index to the input index that kernel offset `d`
    /// reads (d − pad, or for the transpose pad − d), and the output indices for which
    /// that lands inside the image.
    #[inline(always)]
    fn axis(d: usize, k: usize, n: usize) -> (isize, std::ops::Range<usize>) {
        let pad = ((k - 1) / 2) as isize;
        let shift = if TRANSPOSED {
            pad - d as isize
        } else {
            d as isize - pad
        };
        let n = n as isize;
        let (lo, hi) = ((-shift).max(0), (n - shift).min(n));
        (shift, lo as usize..hi.max(lo) as usize)
    }

    /// The output pixels one tap reaches, as runs of consecutive pixels in raster order:
    /// [first output pixel, the input pixel it reads, length]. A tap that reaches every
    /// column reaches one run of whole rows (on the 50×2 transpose, that keeps the inner
    /// loops long); otherwise each row is a run.
    #[inline(always)]
    fn runs(
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
        row_shift: isize,
        shift: isize,
        w: usize,
    ) -> impl Iterator<Item = [usize; 3]> {
        let whole = cols.len() == w;
        let (count, len) = if whole {
            (usize::from(!rows.is_empty()), rows.len() * w)
        } else {
            (rows.len(), cols.len())
        };
        (0..count).map(move |r| {
            let i = rows.start + r;
            let at = i * w + cols.start;
            let from = (at as isize + row_shift * w as isize + shift) as usize;
            [at, from, len]
        })
    }

    /// The kernel offset a backward pass takes at its `step`-th of `k` along an axis, so that
    /// one input's terms come in the order of the outputs that read it: backwards for a
    /// correlation (the later outputs read it through the earlier taps), forwards for its
    /// transpose.
    #[inline(always)]
    fn tap_order(step: usize, k: usize) -> usize {
        if TRANSPOSED {
            step
        } else {
            k - 1 - step
        }
    }

    /// Multiply-adds of one pass: the taps that land inside the image, over every output
    /// pixel, times the channels (rows and columns are independent, so the count factors).
    pub(crate) fn multiply_adds(&self) -> usize {
        let rows: usize = (0..KH).map(|d| Self::axis(d, KH, self.h).1.len()).sum();
        let cols: usize = (0..KW).map(|d| Self::axis(d, KW, self.w).1.len()).sum();
        rows * cols * CI * CO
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

    /// One tap's kernel values, `[input channel][output channel]`.
    #[inline(always)]
    fn tap(&self, k: &[f64], tap: usize) -> [[f64; CO]; CI] {
        let (sm, sc) = self.strides();
        let kb = tap * CI * CO;
        std::array::from_fn(|m| std::array::from_fn(|c| k[kb + m * sm + c * sc]))
    }

    /// The layer's output (h×w×co) for an input `x` (h×w×ci), into `out`. Each output
    /// starts at its bias and adds its taps in kernel order (row, column, input channel),
    /// as TensorFlow's definition reads. The loops take one tap at a time over the whole
    /// image, which leaves every output's order of additions as it is and keeps the inner
    /// loops long on a 2×50 image and on its 50×2 transpose alike.
    #[inline(always)]
    pub(crate) fn forward_into(&self, x: &[f64], k: &[f64], b: &[f64], out: &mut [f64]) {
        let w = self.w;
        let x = &x[..self.h * w * CI];
        let out = &mut out[..self.h * w * CO];
        for px in out.chunks_exact_mut(CO) {
            px.copy_from_slice(&b[..CO]);
        }
        for di in 0..KH {
            let (row_shift, rows) = Self::axis(di, KH, self.h);
            for dj in 0..KW {
                let (shift, cols) = Self::axis(dj, KW, w);
                if rows.is_empty() || cols.is_empty() {
                    continue;
                }
                let kt = self.tap(k, di * KW + dj);
                for [at, from, len] in Self::runs(rows.clone(), cols, row_shift, shift, w) {
                    let o = &mut out[at * CO..][..len * CO];
                    let s = &x[from * CI..][..len * CI];
                    for t in 0..len {
                        for m in 0..CI {
                            for c in 0..CO {
                                o[t * CO + c] += s[t * CI + m] * kt[m][c];
                            }
                        }
                    }
                }
            }
        }
    }

    /// The layer's output as a new vector.
    #[cfg(test)]
    fn forward(&self, x: &[f64], k: &[f64], b: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.h * self.w * CO];
        self.forward_into(x, k, b, &mut out);
        out
    }

    /// Backward pass: accumulates into `dx` (if given), `dk` and `db`. Every sum adds its
    /// terms in the order of the output pixels, row by row: a kernel value's gradient over
    /// the pixels, and an input's over the outputs that read it. One tap at a time, as the
    /// forward pass; the taps go backwards for a correlation (output (i, j) reads input
    /// (i + di − pt, j + dj − pl), so for one input the later outputs are the earlier
    /// taps) and forwards for its transpose, which puts each input's terms in that order.
    #[inline(always)]
    pub(crate) fn backward_into(
        &self,
        x: &[f64],
        k: &[f64],
        dout: &[f64],
        mut dx: Option<&mut [f64]>,
        dk: &mut [f64],
        db: &mut [f64],
    ) {
        let w = self.w;
        let (x, dout) = (&x[..self.h * w * CI], &dout[..self.h * w * CO]);
        for d in dout.chunks_exact(CO) {
            for (dbv, dv) in db[..CO].iter_mut().zip(d) {
                *dbv += dv;
            }
        }
        let (sm, sc) = self.strides();
        let dk = &mut dk[..KH * KW * CI * CO];
        for row_step in 0..KH {
            let di = Self::tap_order(row_step, KH);
            let (row_shift, rows) = Self::axis(di, KH, self.h);
            for col_step in 0..KW {
                let dj = Self::tap_order(col_step, KW);
                let (shift, cols) = Self::axis(dj, KW, w);
                if rows.is_empty() || cols.is_empty() {
                    continue;
                }
                let tap = di * KW + dj;
                let kt = self.tap(k, tap);
                let mut dkt = [[0.0; CO]; CI];
                for m in 0..CI {
                    for c in 0..CO {
                        dkt[m][c] = dk[tap * CI * CO + m * sm + c * sc];
                    }
                }
                for [at, from, len] in Self::runs(rows.clone(), cols, row_shift, shift, w) {
                    let d = &dout[at * CO..][..len * CO];
                    let s = &x[from * CI..][..len * CI];
                    match dx.as_deref_mut() {
                        Some(dx) => {
                            let dxs = &mut dx[from * CI..][..len * CI];
                            for t in 0..len {
                                for m in 0..CI {
                                    let mut acc = 0.0;
                                    for c in 0..CO {
                                        let dv = d[t * CO + c];
                                        dkt[m][c] += s[t * CI + m] * dv;
                                        acc += kt[m][c] * dv;
                                    }
                                    dxs[t * CI + m] += acc;
                                }
                            }
                        }
                        None => {
                            for t in 0..len {
                                for m in 0..CI {
                                    for c in 0..CO {
                                        dkt[m][c] += s[t * CI + m] * d[t * CO + c];
                                    }
                                }
                            }
                        }
                    }
                }
                for m in 0..CI {
                    for c in 0..CO {
                        dk[tap * CI * CO + m * sm + c * sc] = dkt[m][c];
                    }
                }
            }
        }
    }

    /// Every tap's kernel values, `[row][column][input channel][output channel]`.
    #[inline(always)]
    fn taps(&self, k: &[f64]) -> [[[[f64; CO]; CI]; KW]; KH] {
        std::array::from_fn(|di| std::array::from_fn(|dj| self.tap(k, di * KW + dj)))
    }

    /// The columns j for which j + shift lies inside the image for every column shift of
    /// the kernel (`sign` 1: the output columns whose taps all read inside; −1: the input
    /// columns that every tap's output reads).
    #[inline(always)]
    fn inner_columns(&self, sign: isize) -> std::ops::Range<usize> {
        let w = self.w as isize;
        let (mut lo, mut hi) = (0, w);
        for dj in 0..KW {
            let shift = sign * Self::axis(dj, KW, self.w).0;
            (lo, hi) = (lo.max(-shift), hi.min(w - shift));
        }
        lo as usize..hi.max(lo) as usize
    }

    /// The first columns of what a pixel-major pass takes at once along a row, and whether
    /// it is [`GROUP`] of them (inside `inner`) or one (outside).
    #[inline(always)]
    fn groups(&self, inner: std::ops::Range<usize>) -> impl Iterator<Item = (usize, bool)> {
        let w = self.w;
        let grouped = move |j: usize| inner.start <= j && j + GROUP <= inner.end;
        std::iter::successors(Some(0), move |&j| {
            Some(j + if grouped(j) { GROUP } else { 1 })
        })
        .take_while(move |&j| j < w)
        .map(move |j| (j, grouped(j)))
    }

    /// [`Conv::forward_into`] computed pixel by pixel: each output's sum stays in registers
    /// over all its taps instead of going back to memory after each, and adds the same terms
    /// in the same order (bias, then the taps in kernel order, each over its input
    /// channels), so the result is the same to the bit. Faster on square feature maps (the
    /// `cnn` encoder's); the tap-by-tap pass suits the section-9 network's 2 × 50 images.
    #[inline(always)]
    pub(crate) fn forward_by_pixel(&self, x: &[f64], k: &[f64], b: &[f64], out: &mut [f64]) {
        let (h, w) = (self.h, self.w);
        let (x, out) = (&x[..h * w * CI], &mut out[..h * w * CO]);
        let kt = self.taps(k);
        let bias: [f64; CO] = std::array::from_fn(|c| b[c]);
        let inner = self.inner_columns(1);
        for i in 0..h {
            for (j, grouped) in self.groups(inner.clone()) {
                match grouped {
                    true => self.outputs::<GROUP>(x, &kt, bias, out, i, j),
                    false => self.outputs::<1>(x, &kt, bias, out, i, j),
                }
            }
        }
    }

    /// Outputs (i, j) to (i, j + Q − 1) of [`Conv::forward_by_pixel`], whose taps skip the
    /// same kernel rows and columns.
    #[inline(always)]
    fn outputs<const Q: usize>(
        &self,
        x: &[f64],
        kt: &[[[[f64; CO]; CI]; KW]; KH],
        bias: [f64; CO],
        out: &mut [f64],
        i: usize,
        j: usize,
    ) {
        let w = self.w;
        let mut acc = [bias; Q];
        for (di, kr) in kt.iter().enumerate() {
            let (row_shift, rows) = Self::axis(di, KH, self.h);
            if !rows.contains(&i) {
                continue;
            }
            let r = (i as isize + row_shift) as usize;
            for (dj, kv) in kr.iter().enumerate() {
                let (shift, cols) = Self::axis(dj, KW, w);
                if !cols.contains(&j) {
                    continue;
                }
                let from = ((r * w + j) as isize + shift) as usize;
                let s = &x[from * CI..][..Q * CI];
                for (q, a) in acc.iter_mut().enumerate() {
                    for m in 0..CI {
                        for c in 0..CO {
                            a[c] += s[q * CI + m] * kv[m][c];
                        }
                    }
                }
            }
        }
        for (q, a) in acc.iter().enumerate() {
            out[(i * w + j + q) * CO..][..CO].copy_from_slice(a);
        }
    }

    /// [`Conv::backward_into`] with the input's gradient computed pixel by pixel, as
    /// [`Conv::forward_by_pixel`] computes the output: each input's gradient adds, in
    /// registers, one term per output that reads it, in the order of those outputs (each
    /// term the sum over the output channels from 0), exactly as the tap-by-tap pass does;
    /// the kernel's and the bias's gradients are that pass's.
    #[inline(always)]
    pub(crate) fn backward_by_pixel(
        &self,
        x: &[f64],
        k: &[f64],
        dout: &[f64],
        dx: Option<&mut [f64]>,
        dk: &mut [f64],
        db: &mut [f64],
    ) {
        self.backward_into(x, k, dout, None, dk, db);
        let Some(dx) = dx else { return };
        let (h, w) = (self.h, self.w);
        let (dx, dout) = (&mut dx[..h * w * CI], &dout[..h * w * CO]);
        let kt = self.taps(k);
        let inner = self.inner_columns(-1);
        for r in 0..h {
            for (j, grouped) in self.groups(inner.clone()) {
                match grouped {
                    true => self.input_gradients::<GROUP>(dout, &kt, dx, r, j),
                    false => self.input_gradients::<1>(dout, &kt, dx, r, j),
                }
            }
        }
    }

    /// Inputs (r, j) to (r, j + Q − 1) of [`Conv::backward_by_pixel`], which the same taps'
    /// outputs read. Output (i, j) reads input (i + row shift, j + shift), so input (r, c) is
    /// read by output (r − row shift, c − shift), and those outputs come in raster order
    /// when the taps go backwards for a correlation and forwards for its transpose.
    #[inline(always)]
    fn input_gradients<const Q: usize>(
        &self,
        dout: &[f64],
        kt: &[[[[f64; CO]; CI]; KW]; KH],
        dx: &mut [f64],
        r: usize,
        j: usize,
    ) {
        let (h, w) = (self.h as isize, self.w);
        let mut acc: [[f64; CI]; Q] =
            std::array::from_fn(|q| std::array::from_fn(|m| dx[(r * w + j + q) * CI + m]));
        for row_step in 0..KH {
            let di = Self::tap_order(row_step, KH);
            let i = r as isize - Self::axis(di, KH, self.h).0;
            if !(0..h).contains(&i) {
                continue;
            }
            for col_step in 0..KW {
                let dj = Self::tap_order(col_step, KW);
                let o = j as isize - Self::axis(dj, KW, w).0;
                if !(0..w as isize).contains(&o) {
                    continue;
                }
                let kv = &kt[di][dj];
                let d = &dout[(i as usize * w + o as usize) * CO..][..Q * CO];
                for (q, a) in acc.iter_mut().enumerate() {
                    let mut term = [0.0; CI];
                    for c in 0..CO {
                        for m in 0..CI {
                            term[m] += kv[m][c] * d[q * CO + c];
                        }
                    }
                    for m in 0..CI {
                        a[m] += term[m];
                    }
                }
            }
        }
        for (q, a) in acc.iter().enumerate() {
            dx[(r * w + j + q) * CI..][..CI].copy_from_slice(a);
        }
    }
}

/// Dot product with four running sums, so the additions pipeline (a single running sum is
/// one long dependency chain); the order is fixed, so the result is reproducible: lane l
/// sums the products at 4c + l from 0, the values past the last whole four are summed
/// from −0 (as `Iterator::sum`), and the result is (lane 0 + lane 1) + (lane 2 + lane 3)
/// + that tail.
#[inline(always)]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let mut tail = -0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    let mut acc = [0.0; 4];
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    // Without the hint the compiler pairs the sums as the last line adds them, (0, 2) and
    // (1, 3), and pays two shuffles per four products; through it, they stay in the lanes
    // they are loaded in. The value is the same either way.
    let acc = std::hint::black_box(acc);
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Outputs a dense layer sums at once, in registers.
const BLOCK: usize = 16;

/// `out = x · W + b` for a kernel [n_in, n_out]: each output starts at its bias and adds
/// x_i·W_ij in the order of i. [`BLOCK`] outputs are summed together, so that their sums
/// stay in registers while the rows stream past; that leaves each output's order as it is.
#[inline(always)]
pub(crate) fn dense_into(x: &[f64], k: &[f64], b: &[f64], out: &mut [f64]) {
    let n = b.len();
    let (k, out) = (&k[..x.len() * n], &mut out[..n]);
    let mut j = 0;
    while j + BLOCK <= n {
        let mut acc: [f64; BLOCK] = b[j..j + BLOCK].try_into().expect("a block");
        for (row, &xv) in k.chunks_exact(n).zip(x) {
            let row = &row[j..j + BLOCK];
            for t in 0..BLOCK {
                acc[t] += xv * row[t];
            }
        }
        out[j..j + BLOCK].copy_from_slice(&acc);
        j += BLOCK;
    }
    if j < n {
        let out = &mut out[j..];
        out.copy_from_slice(&b[j..]);
        for (row, &xv) in k.chunks_exact(n).zip(x) {
            for (o, kv) in out.iter_mut().zip(&row[j..]) {
                *o += xv * kv;
            }
        }
    }
}

/// Backward of [`dense_into`]: accumulates `dk`, `db` and (if given) `dx`, row by row of the
/// kernel (each gradient's order of additions is the same whatever the loop order).
#[inline(always)]
pub(crate) fn dense_backward(
    x: &[f64],
    k: &[f64],
    dout: &[f64],
    dx: Option<&mut [f64]>,
    dk: &mut [f64],
    db: &mut [f64],
) {
    let n = dout.len();
    for (dbv, dv) in db[..n].iter_mut().zip(dout) {
        *dbv += dv;
    }
    for (dk, &xv) in dk[..x.len() * n].chunks_exact_mut(n).zip(x) {
        for (dkv, dv) in dk.iter_mut().zip(dout) {
            *dkv += xv * dv;
        }
    }
    if let Some(dx) = dx {
        // dx_i += W_i · dout, each in `dot`'s order, four rows at a time.
        add_row_dots(&mut dx[..x.len()], k, n, dout);
    }
}

/// One sample's activations and gradients: a thread's buffers, kept from one sample to
/// the next so that no pass allocates (a forward and backward pass of the section-9
/// network is a few tens of microseconds; a dozen allocations were a tenth of that).
#[derive(Clone, Debug)]
struct Work {
    dims: Dims,
    conv: Vec<f64>,
    activated: Vec<f64>,
    /// Index (into `activated`) of each pooled value's maximum.
    argmax: Vec<usize>,
    pooled: Vec<f64>,
    hidden: [f64; HIDDEN],
    latent: [f64; LATENT],
    dec_hidden: [f64; HIDDEN],
    expanded: Vec<f64>,
    deconv1: Vec<f64>,
    deconv2: Vec<f64>,
    output: Vec<f64>,
    d_output: Vec<f64>,
    d_deconv2: Vec<f64>,
    d_deconv1: Vec<f64>,
    d_expanded: Vec<f64>,
    d_pooled: Vec<f64>,
    d_conv: Vec<f64>,
}

impl Work {
    fn new(dims: Dims) -> Self {
        let (input, pooled) = (dims.input(), dims.pooled());
        Self {
            dims,
            conv: vec![0.0; pooled],
            activated: vec![0.0; pooled],
            argmax: vec![0; pooled],
            pooled: vec![0.0; pooled],
            hidden: [0.0; HIDDEN],
            latent: [0.0; LATENT],
            dec_hidden: [0.0; HIDDEN],
            expanded: vec![0.0; input],
            deconv1: vec![0.0; pooled],
            deconv2: vec![0.0; input],
            output: vec![0.0; input],
            d_output: vec![0.0; input],
            d_deconv2: vec![0.0; input],
            d_deconv1: vec![0.0; pooled],
            d_expanded: vec![0.0; input],
            d_pooled: vec![0.0; pooled],
            d_conv: vec![0.0; pooled],
        }
    }
}

/// The passes of one sample, each compiled for the built-in tasks' 2×50 as a constant
/// (with and without AVX2) and for any shape ([`crate::encoder::isa::shaped`]).
mod shaped {
    use super::{backward, encode_into, forward_into, squared_error, Dims, Tensors, Work};
    use crate::encoder::isa::shaped;

    shaped! {
        Dims = Dims::POINTS;
        /// The squared error of one sample (input and target) with its weight, `weight ·`
        /// its gradient added into `grads` (and its input's into `d_input`, if given).
        fn gradient(
            t: &Tensors,
            sample: ([&[f64]; 2], f64),
            w: &mut Work,
            grads: &mut [f64],
            d_input: Option<&mut [f64]>
        ) -> f64 = gradient_pass
    }
    shaped! {
        Dims = Dims::POINTS;
        /// The forward pass of one sample into `w`.
        fn forward(t: &Tensors, input: &[f64], w: &mut Work) -> () = forward_into
    }
    shaped! {
        Dims = Dims::POINTS;
        /// The encoder half of one sample into `w`.
        fn encode(t: &Tensors, input: &[f64], w: &mut Work) -> () = encode_into
    }

    #[inline(always)]
    pub(super) fn gradient_pass(
        d: Dims,
        t: &Tensors,
        ([input, target], weight): ([&[f64]; 2], f64),
        w: &mut Work,
        grads: &mut [f64],
        d_input: Option<&mut [f64]>,
    ) -> f64 {
        forward_into(d, t, input, w);
        for ((g, o), t) in w.d_output.iter_mut().zip(&w.output).zip(target) {
            *g = 2.0 * weight * (o - t);
        }
        backward(d, t, input, w, grads, d_input);
        squared_error(&w.output, target)
    }
}

/// Runs `pass` on this thread's [`Work`] for `dims`.
fn with_work<R>(dims: Dims, pass: impl FnOnce(&mut Work) -> R) -> R {
    super::with_work(|w: &Work| w.dims == dims, || Work::new(dims), pass)
}

/// `tanh` of each value in place.
#[inline(always)]
fn tanh_all(v: &mut [f64]) {
    v.iter_mut().for_each(|v| *v = v.tanh());
}

/// The parameters split into their tensors.
struct Tensors<'p>([&'p [f64]; TENSORS]);

impl<'p> Tensors<'p> {
    fn new(d: Dims, p: &'p [f64]) -> Self {
        let (o, _) = d.offsets();
        Self(std::array::from_fn(|t| &p[o[t]..o[t + 1]]))
    }
}

/// The encoder half: scaled trajectory → latent code, recording what backward needs.
#[inline(always)]
fn encode_into(d: Dims, t: &Tensors, input: &[f64], w: &mut Work) {
    let (eh, ew) = (d.rows, d.cols);
    d.encoder_conv()
        .forward_into(input, t.0[0], t.0[1], &mut w.conv);
    for (a, &v) in w.activated.iter_mut().zip(&w.conv) {
        *a = if v > 0.0 { v } else { LEAK * v };
    }
    // Max-pool 2×2, stride 1, "same": the window at (i, j) covers rows i..=i+1 and columns
    // j..=j+1 where they exist (TensorFlow pads after with -∞).
    for i in 0..eh {
        for j in 0..ew {
            for c in 0..CHANNELS {
                let mut best = (f64::NEG_INFINITY, 0);
                for si in i..(i + 2).min(eh) {
                    for sj in j..(j + 2).min(ew) {
                        let at = (si * ew + sj) * CHANNELS + c;
                        if w.activated[at] > best.0 {
                            best = (w.activated[at], at);
                        }
                    }
                }
                let o = (i * ew + j) * CHANNELS + c;
                (w.pooled[o], w.argmax[o]) = best;
            }
        }
    }
    dense_into(&w.pooled, t.0[2], t.0[3], &mut w.hidden);
    tanh_all(&mut w.hidden);
    dense_into(&w.hidden, t.0[4], t.0[5], &mut w.latent);
}

/// The whole autoencoder on one scaled trajectory.
#[inline(always)]
fn forward_into(d: Dims, t: &Tensors, input: &[f64], w: &mut Work) {
    encode_into(d, t, input, w);
    dense_into(&w.latent, t.0[6], t.0[7], &mut w.dec_hidden);
    tanh_all(&mut w.dec_hidden);
    dense_into(&w.dec_hidden, t.0[8], t.0[9], &mut w.expanded);
    tanh_all(&mut w.expanded);
    // Reshaped to a 1-channel cols×rows image (50×2): element (i, j) is
    // expanded[i·rows + j].
    d.deconv1()
        .forward_into(&w.expanded, t.0[10], t.0[11], &mut w.deconv1);
    d.deconv2()
        .forward_into(&w.deconv1, t.0[12], t.0[13], &mut w.deconv2);
    dense_into(&w.deconv2, t.0[14], t.0[15], &mut w.output);
}

/// The section-9 autoencoder as a [`super::Network`], over trajectories of `dims`.
#[derive(Clone, Copy, Debug)]
pub struct Autoencoder {
    pub dims: Dims,
}

impl Autoencoder {
    /// One sample's squared error against `target`: the forward pass, then the backward
    /// pass, which adds `weight ·` the parameter gradient into `grads` and, when given,
    /// dL/d(input) into `d_input` (for a network that feeds this one).
    pub fn sample_gradient(
        &self,
        p: &[f64],
        [input, target]: [&[f64]; 2],
        weight: f64,
        grads: &mut [f64],
        d_input: Option<&mut [f64]>,
    ) -> f64 {
        let t = Tensors::new(self.dims, p);
        with_work(self.dims, |w| {
            shaped::gradient(
                Isa::best(),
                self.dims,
                &t,
                ([input, target], weight),
                w,
                grads,
                d_input,
            )
        })
    }
}

impl super::Network for Autoencoder {
    fn parameter_count(&self) -> usize {
        self.dims.parameter_count()
    }

    fn multiply_adds(&self, _input: usize) -> MultiplyAdds {
        self.dims.multiply_adds(false)
    }

    fn latent_dim(&self) -> usize {
        LATENT
    }

    fn initial_parameters(&self, mut rng: &mut dyn rand::RngCore) -> Vec<f64> {
        self.dims.initial_parameters(&mut rng)
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        let t = Tensors::new(self.dims, p);
        with_work(self.dims, |w| {
            inputs
                .iter()
                .map(|x| {
                    shaped::forward(Isa::best(), self.dims, &t, x, w);
                    (w.latent.to_vec(), w.output.clone())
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
        inputs
            .iter()
            .zip(targets)
            .map(|(x, t)| self.sample_gradient(p, [x, t], weight, grads, None))
            .sum()
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        encode(self.dims, p, input).to_vec()
    }
}

/// The latent code of one scaled trajectory.
pub fn encode(d: Dims, p: &[f64], input: &[f64]) -> [f64; LATENT] {
    let t = Tensors::new(d, p);
    with_work(d, |w| {
        shaped::encode(Isa::best(), d, &t, input, w);
        w.latent
    })
}

/// Squared error summed over the outputs.
#[inline(always)]
pub fn squared_error(output: &[f64], target: &[f64]) -> f64 {
    output
        .iter()
        .zip(target)
        .map(|(o, t)| (o - t) * (o - t))
        .sum()
}

/// `dy ← dy ⊙ (1 − y²)`: back through a tanh whose output was `y`.
#[inline(always)]
fn tanh_backward(dy: &mut [f64], y: &[f64]) {
    for (d, y) in dy.iter_mut().zip(y) {
        *d *= 1.0 - y * y;
    }
}

/// `weight · ∂/∂output` of the squared error summed over the outputs.
pub fn squared_error_gradient(output: &[f64], target: &[f64], weight: f64) -> Vec<f64> {
    output
        .iter()
        .zip(target)
        .map(|(o, t)| 2.0 * weight * (o - t))
        .collect()
}

/// Back-propagates `w.d_output` (∂loss/∂output) of the sample whose forward pass `w`
/// holds: adds the parameters' gradient to `grads` and, if given, the input's to
/// `d_input`.
#[inline(always)]
fn backward(
    dims: Dims,
    t: &Tensors,
    input: &[f64],
    w: &mut Work,
    grads: &mut [f64],
    d_input: Option<&mut [f64]>,
) {
    let mut g = Gradients::new(dims, grads);
    w.d_deconv2.fill(0.0);
    let (dk, db) = g.layer(14);
    dense_backward(
        &w.deconv2,
        t.0[14],
        &w.d_output,
        Some(&mut w.d_deconv2),
        dk,
        db,
    );
    w.d_deconv1.fill(0.0);
    let (dk, db) = g.layer(12);
    dims.deconv2().backward_into(
        &w.deconv1,
        t.0[12],
        &w.d_deconv2,
        Some(&mut w.d_deconv1),
        dk,
        db,
    );
    w.d_expanded.fill(0.0);
    let (dk, db) = g.layer(10);
    dims.deconv1().backward_into(
        &w.expanded,
        t.0[10],
        &w.d_deconv1,
        Some(&mut w.d_expanded),
        dk,
        db,
    );
    tanh_backward(&mut w.d_expanded, &w.expanded);
    let mut d_dec_hidden = [0.0; HIDDEN];
    let (dk, db) = g.layer(8);
    dense_backward(
        &w.dec_hidden,
        t.0[8],
        &w.d_expanded,
        Some(&mut d_dec_hidden),
        dk,
        db,
    );
    tanh_backward(&mut d_dec_hidden, &w.dec_hidden);
    let mut d_latent = [0.0; LATENT];
    let (dk, db) = g.layer(6);
    dense_backward(
        &w.latent,
        t.0[6],
        &d_dec_hidden,
        Some(&mut d_latent),
        dk,
        db,
    );
    let mut d_hidden = [0.0; HIDDEN];
    let (dk, db) = g.layer(4);
    dense_backward(&w.hidden, t.0[4], &d_latent, Some(&mut d_hidden), dk, db);
    tanh_backward(&mut d_hidden, &w.hidden);
    w.d_pooled.fill(0.0);
    let (dk, db) = g.layer(2);
    dense_backward(&w.pooled, t.0[2], &d_hidden, Some(&mut w.d_pooled), dk, db);
    // Max-pool routes each gradient to its window's maximum; leaky ReLU scales negatives.
    w.d_conv.fill(0.0);
    for (&at, &dp) in w.argmax.iter().zip(&w.d_pooled) {
        w.d_conv[at] += dp;
    }
    for (d, &z) in w.d_conv.iter_mut().zip(&w.conv) {
        if z <= 0.0 {
            *d *= LEAK;
        }
    }
    let (dk, db) = g.layer(0);
    dims.encoder_conv()
        .backward_into(input, t.0[0], &w.d_conv, d_input, dk, db);
}

/// The gradient vector split into its tensors.
struct Gradients<'g> {
    grads: &'g mut [f64],
    offsets: [usize; TENSORS + 1],
}

impl<'g> Gradients<'g> {
    fn new(d: Dims, grads: &'g mut [f64]) -> Self {
        Self {
            grads,
            offsets: d.offsets().0,
        }
    }

    /// The gradient slices of a layer's kernel `t` and its bias `t + 1` (stored next to it).
    fn layer(&mut self, t: usize) -> (&mut [f64], &mut [f64]) {
        let o = &self.offsets;
        self.grads[o[t]..o[t + 2]].split_at_mut(o[t + 1] - o[t])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::Network;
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
        let w = Work::new(d);
        assert_eq!(
            (w.conv.len(), w.pooled.len(), w.hidden.len(), w.latent.len()),
            (200, 200, 5, 2)
        );
        assert_eq!(
            (
                w.dec_hidden.len(),
                w.expanded.len(),
                w.deconv1.len(),
                w.deconv2.len(),
                w.output.len()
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

    /// Both passes pixel by pixel against tap by tap, bit for bit, on one layer shape.
    fn pixel_major_matches<
        const CI: usize,
        const CO: usize,
        const KH: usize,
        const KW: usize,
        const T: bool,
    >(
        h: usize,
        w: usize,
        rng: &mut ChaCha8Rng,
    ) {
        let conv: Conv<CI, CO, KH, KW, T> = Conv { h, w };
        let mut draw = |n: usize| -> Vec<f64> {
            // Mixed magnitudes and signed zeros, so that any change of order shows.
            (0..n)
                .map(|i| match i % 7 {
                    0 => -0.0,
                    1 => rng.random_range(-1e8..1e8),
                    _ => rng.random_range(-1.0..1.0),
                })
                .collect()
        };
        let (x, k, b, dout) = (
            draw(h * w * CI),
            draw(KH * KW * CI * CO),
            draw(CO),
            draw(h * w * CO),
        );
        let (mut a, mut by_pixel) = (vec![0.0; h * w * CO], vec![0.0; h * w * CO]);
        conv.forward_into(&x, &k, &b, &mut a);
        conv.forward_by_pixel(&x, &k, &b, &mut by_pixel);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&a),
            bits(&by_pixel),
            "forward {h}x{w}, {CI}->{CO}, {KH}x{KW}, {T}"
        );
        let start = (draw(h * w * CI), draw(k.len()), draw(CO));
        let (mut dx, mut dk, mut db) = start.clone();
        conv.backward_into(&x, &k, &dout, Some(&mut dx), &mut dk, &mut db);
        let (mut dx2, mut dk2, mut db2) = start;
        conv.backward_by_pixel(&x, &k, &dout, Some(&mut dx2), &mut dk2, &mut db2);
        assert_eq!(
            bits(&dx),
            bits(&dx2),
            "dx {h}x{w}, {CI}->{CO}, {KH}x{KW}, {T}"
        );
        assert_eq!((bits(&dk), bits(&db)), (bits(&dk2), bits(&db2)));
    }

    #[test]
    fn pixel_by_pixel_passes_give_the_tap_by_tap_bits() {
        // The cnn's layer shapes (3 × 3, 3 or 4 channels, both directions) on maps of 1 to
        // 32 pixels a side and on odd ones (groups of four and their remainders), and the
        // section-9 network's 2 × 6 kernels.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for (h, w) in [(1, 1), (2, 2), (4, 4), (5, 7), (8, 8), (3, 13), (32, 32)] {
            pixel_major_matches::<3, 4, 3, 3, false>(h, w, &mut rng);
            pixel_major_matches::<4, 4, 3, 3, false>(h, w, &mut rng);
            pixel_major_matches::<4, 4, 3, 3, true>(h, w, &mut rng);
            pixel_major_matches::<4, 3, 3, 3, true>(h, w, &mut rng);
        }
        for (h, w) in [(2, 50), (50, 2), (3, 9)] {
            pixel_major_matches::<1, 5, 2, 6, false>(h, w, &mut rng);
            pixel_major_matches::<5, 1, 2, 6, true>(h, w, &mut rng);
        }
    }

    #[test]
    fn same_padding_is_tensorflows() {
        // A kernel with a single 1 at (di, dj) shifts the image by (di − 0, dj − 2): output
        // (i, j) reads input (i + di, j + dj − 2).
        let Dims { rows: eh, cols: ew } = Dims::POINTS;
        let (dh, dw) = (ew, eh);
        let x: Vec<f64> = (0..eh * ew).map(|v| v as f64).collect();
        let mut k = vec![0.0; KERNEL_H * KERNEL_W];
        k[KERNEL_W + 5] = 1.0; // di = 1, dj = 5
        let single: Conv9<1, 1, false> = Conv { h: eh, w: ew };
        let y = single.forward(&x, &k, &[0.0]);
        assert_eq!(y[3], x[ew + 6]); // (0, 3) reads (1, 6)
        assert_eq!(y[ew + 3], 0.0); // row 2 is the bottom padding
        assert_eq!(y[47], 0.0); // (0, 47) reads column 50: right padding
        let mut k = vec![0.0; KERNEL_H * KERNEL_W];
        k[0] = 1.0; // di = 0, dj = 0: reads (i, j − 2)
        let y = single.forward(&x, &k, &[0.0]);
        assert_eq!((y[0], y[1], y[2]), (0.0, 0.0, x[0]));
        // The transposed convolution is the adjoint: <conv(x), z> = <x, deconv(z)>.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let k: Vec<f64> = (0..KERNEL_H * KERNEL_W * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let x: Vec<f64> = (0..dh * dw * 2)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let z: Vec<f64> = (0..dh * dw).map(|_| rng.random_range(-1.0..1.0)).collect();
        let conv: Conv9<2, 1, false> = Conv { h: dh, w: dw };
        let cx = conv.forward(&x, &k, &[0.0]);
        let dz = Dims::POINTS.deconv1().forward(&z, &k, &[0.0, 0.0]);
        let lhs: f64 = cx.iter().zip(&z).map(|(a, b)| a * b).sum();
        let rhs: f64 = x.iter().zip(&dz).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
    }

    /// Bits of a result, so that −0 and +0 differ.
    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn every_compiled_path_gives_the_same_bits() {
        // The 2×50 passes compiled for each instruction set the CPU has, against the same
        // passes sized at run time (`black_box` hides the shape from the compiler).
        let d = Dims::POINTS;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let p = crate::encoder::testing::perturbed(&Autoencoder { dims: d }, &mut rng);
        let x: Vec<f64> = (0..100).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f64> = (0..100).map(|_| rng.random_range(-1.0..1.0)).collect();
        let t = Tensors::new(d, &p);
        let run = |isa: Option<Isa>| {
            let mut w = Work::new(d);
            let (mut grads, mut d_input) = (vec![0.0; p.len()], vec![0.0; 100]);
            let sample = [x.as_slice(), y.as_slice()];
            let loss = match isa {
                Some(isa) => shaped::gradient(
                    isa,
                    d,
                    &t,
                    (sample, 0.7),
                    &mut w,
                    &mut grads,
                    Some(&mut d_input),
                ),
                None => shaped::gradient_pass(
                    std::hint::black_box(d),
                    &t,
                    (sample, 0.7),
                    &mut w,
                    &mut grads,
                    Some(&mut d_input),
                ),
            };
            let mut e = Work::new(d);
            match isa {
                Some(isa) => shaped::encode(isa, d, &t, &y, &mut e),
                None => encode_into(std::hint::black_box(d), &t, &y, &mut e),
            }
            let outputs = [&grads, &d_input, &w.output, &e.latent[..]];
            (loss.to_bits(), outputs.map(bits))
        };
        let sized = run(None);
        assert!(sized.1[0].iter().filter(|&&g| g != 0).count() > 11_000);
        for isa in Isa::available() {
            assert_eq!(run(Some(isa)), sized, "{isa:?}");
        }
    }

    #[test]
    fn multiply_adds_by_hand() {
        // The encoder's convolution: rows 0 and 1 reach 2 and 1 kernel rows, the 50 columns
        // 48 + 49 + 50 + 49 + 48 + 47 taps; each transposed one, rows 1 + 49·2 and columns
        // 1 + 2 + 1 (the 2-wide image), times the two channels.
        let (conv, deconv) = (3 * 291 * 2, 99 * 4 * 2);
        let dense = 200 * 5 + 5 * 2 + 2 * 5 + 5 * 100 + 100 * 100;
        let m = Dims::POINTS.multiply_adds(false);
        assert_eq!(m.forward, (conv + 2 * deconv + dense) as u64);
        // Backward: every kernel's gradient, and every input's but the trajectory's.
        assert_eq!(m.backward, (conv + 2 * (2 * deconv + dense)) as u64);
        let fed = Dims::POINTS.multiply_adds(true);
        assert_eq!(fed.backward, m.backward + conv as u64);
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
