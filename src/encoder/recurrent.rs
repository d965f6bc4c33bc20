//! The recurrent networks of spec section 11, written out by hand in `f64` with forward and
//! backward-through-time passes, for the reasons `network.rs` gives for the autoencoder: at
//! these sizes a framework's per-operation overhead would dominate, and hand-written loops
//! are bit-reproducible.
//!
//! - [`Layer`]: one LSTM or GRU layer over a sequence whose steps are dense vectors or
//!   one-hot tokens ([`Input`]), with its [`Trace`] and backward pass.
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

use std::ops::Range;

use rand::{Rng, RngCore};

use super::dot;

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
fn split<const N: usize>(mut p: &[f64], sizes: [usize; N]) -> [&[f64]; N] {
    sizes.map(|n| {
        let (head, tail) = p.split_at(n);
        p = tail;
        head
    })
}

/// Consecutive mutable pieces of the given sizes.
fn split_mut<const N: usize>(mut p: &mut [f64], sizes: [usize; N]) -> [&mut [f64]; N] {
    sizes.map(|n| {
        let (head, tail) = std::mem::take(&mut p).split_at_mut(n);
        p = tail;
        head
    })
}

/// `y += a·x`.
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `acc += x·M`, where row k of M is `m[k·stride..k·stride + acc.len()]`: the rows are
/// added into the accumulator four at a time, so each pass over it does four multiply-adds
/// per element and vectorises (no reduction, no allocation).
fn add_product(acc: &mut [f64], x: &[f64], m: &[f64], stride: usize) {
    let n = acc.len();
    let row = |k: usize| &m[k * stride..k * stride + n];
    for (k, xs) in (0..x.len()).step_by(4).zip(x.chunks_exact(4)) {
        let rows = row(k)
            .iter()
            .zip(row(k + 1))
            .zip(row(k + 2))
            .zip(row(k + 3));
        for (a, (((u0, u1), u2), u3)) in acc.iter_mut().zip(rows) {
            *a += xs[0] * u0 + xs[1] * u1 + xs[2] * u2 + xs[3] * u3;
        }
    }
    for (k, &xk) in x.iter().enumerate().skip(x.len() / 4 * 4) {
        axpy(xk, row(k), acc);
    }
}

/// Backward of [`add_product`] for a gradient `d_acc` of the accumulator: adds
/// `M_k · d_acc` to `dx[k]` and `x[k]·d_acc` to row k of `dm` (laid out like `m`).
fn product_backward(
    d_acc: &[f64],
    x: &[f64],
    m: &[f64],
    stride: usize,
    dx: &mut [f64],
    dm: &mut [f64],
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
fn add_row_dots(dx: &mut [f64], m: &[f64], stride: usize, d: &[f64]) {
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
fn dot4(rows: [&[f64]; 4], d: &[f64]) -> [f64; 4] {
    let mut acc = [[0.0; 4]; 4];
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
    let mut out = [0.0; 4];
    for ((o, acc), (_, row_tail)) in out.iter_mut().zip(acc).zip(split) {
        let t: f64 = row_tail.iter().zip(tail).map(|(x, y)| x * y).sum();
        *o = (acc[0] + acc[1]) + (acc[2] + acc[3]) + t;
    }
    out
}

/// `dM += Σ_t a_tᵀ·d_t`, the gradient of M in `acc_t += a_t·M` over a whole sequence:
/// `a` is [T, rows], d_t is `d[t·stride..][..n]`, row k of `dm` is `dm[k·stride..][..n]`.
/// Each row of `dm` gathers its T terms through [`add_product`], so `dm` is swept once for
/// the sequence rather than once per step.
fn add_outer_products(dm: &mut [f64], stride: usize, n: usize, a: &[f64], rows: usize, d: &[f64]) {
    let mut column = vec![0.0; a.len() / rows];
    for k in 0..rows {
        for (c, a_t) in column.iter_mut().zip(a.chunks_exact(rows)) {
            *c = a_t[k];
        }
        add_product(&mut dm[k * stride..k * stride + n], &column, d, stride);
    }
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

/// The inputs of a whole sequence.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// Step t's input is `values[t·I..(t + 1)·I]`.
    Dense(Vec<f64>),
    /// Step t's input is one-hot (a sum of one-hots) at the indices
    /// `active[t·per_step..(t + 1)·per_step]`: its product with the input kernel is the sum
    /// of those rows, an embedding lookup.
    OneHot { active: Vec<usize>, per_step: usize },
}

/// A recurrent state: h, and the LSTM's cell state c (empty for a GRU).
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub h: Vec<f64>,
    pub c: Vec<f64>,
}

/// What a layer's backward pass returns besides its parameter gradients.
#[derive(Clone, Debug, PartialEq)]
pub struct InputGradients {
    /// dL/d(input), laid out like [`Input::Dense`]; empty for one-hot inputs.
    pub inputs: Vec<f64>,
    /// dL/d(initial state) (`c` empty for a GRU).
    pub initial: State,
}

/// One recurrent layer: its cell, input width I and hidden size H. Its parameters are the
/// input kernel [I, G·H], the recurrent kernel [H, G·H] and the bias [G·H] (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layer {
    pub cell: Cell,
    pub input: usize,
    pub hidden: usize,
}

/// Everything a layer's backward pass needs from its forward pass, allocated once for the
/// whole sequence.
#[derive(Clone, Debug)]
pub struct Trace {
    input: Input,
    steps: usize,
    hidden: usize,
    /// h_0 (the initial state), h_1, …, h_T: [T + 1, H].
    h: Vec<f64>,
    /// The LSTM's c_0, …, c_T: [T + 1, H]; empty for a GRU.
    c: Vec<f64>,
    /// Every step's gate activations (after σ or tanh): [T, G·H].
    gates: Vec<f64>,
    /// LSTM: tanh(c_t); GRU: r_t⊙h_{t−1}. [T, H].
    aux: Vec<f64>,
}

impl Trace {
    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The layer's outputs h_1, …, h_T: [T, H].
    pub fn hidden_states(&self) -> &[f64] {
        &self.h[self.hidden..]
    }

    /// The final h_T (the initial state when there are no steps).
    pub fn final_h(&self) -> &[f64] {
        &self.h[self.steps * self.hidden..]
    }

    /// The LSTM's final cell state c_T; empty for a GRU.
    pub fn final_c(&self) -> &[f64] {
        self.c.get(self.steps * self.hidden..).unwrap_or(&[])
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

    fn steps(&self, input: &Input) -> usize {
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

    /// Runs the layer over a sequence from `initial` (zero when `None`). Panics when `p`,
    /// the input or the state do not fit the layer's shape, or a one-hot index is ≥ I.
    pub fn forward(&self, p: &[f64], input: Input, initial: Option<&State>) -> Trace {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        let (hn, gw, steps) = (self.hidden, self.width(), self.steps(&input));
        let [w, u, b] = split(p, self.sizes());
        let lstm = self.cell == Cell::Lstm;
        // The inputs' part of every step first, b + x_t·W; the recurrence adds h_{t−1}·U.
        let mut gates = vec![0.0; steps * gw];
        for (t, a) in gates.chunks_exact_mut(gw).enumerate() {
            a.copy_from_slice(b);
            match &input {
                Input::Dense(x) => add_product(a, &x[t * self.input..][..self.input], w, gw),
                Input::OneHot { active, per_step } => {
                    for &k in &active[t * per_step..][..*per_step] {
                        axpy(1.0, &w[k * gw..(k + 1) * gw], a);
                    }
                }
            }
        }
        let mut h = vec![0.0; (steps + 1) * hn];
        let mut c = vec![0.0; if lstm { (steps + 1) * hn } else { 0 }];
        if let Some(s) = initial {
            h[..hn].copy_from_slice(&s.h);
            if lstm {
                c[..hn].copy_from_slice(&s.c);
            }
        }
        let mut aux = vec![0.0; steps * hn];
        for t in 0..steps {
            let a = &mut gates[t * gw..(t + 1) * gw];
            let (past, next) = h.split_at_mut((t + 1) * hn);
            let (h_prev, h_t) = (&past[t * hn..], &mut next[..hn]);
            let aux = &mut aux[t * hn..(t + 1) * hn];
            if lstm {
                let (past, next) = c.split_at_mut((t + 1) * hn);
                lstm_step(a, u, h_prev, &past[t * hn..], h_t, &mut next[..hn], aux);
            } else {
                gru_step(a, u, h_prev, h_t, aux);
            }
        }
        Trace {
            input,
            steps,
            hidden: hn,
            h,
            c,
            gates,
            aux,
        }
    }

    /// Backward through time: given dL/dh_t for every step (`d_h`, [T, H]) and optionally
    /// dL/d(final state) (its `c` unused by a GRU), ADDS the parameter gradients into `grads`
    /// (laid out like `p`) and returns the gradients of the dense inputs and of the initial
    /// state.
    pub fn backward(
        &self,
        p: &[f64],
        tr: &Trace,
        d_h: &[f64],
        d_final: Option<&State>,
        grads: &mut [f64],
    ) -> InputGradients {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        assert_eq!(grads.len(), p.len(), "wrong gradient length");
        let (hn, gw, ni) = (self.hidden, self.width(), self.input);
        assert_eq!(d_h.len(), tr.steps * hn, "wrong upstream gradient length");
        let lstm = self.cell == Cell::Lstm;
        let [w, u, _] = split(p, self.sizes());
        let [dw, du, db] = split_mut(grads, self.sizes());
        // dh: dL/dh_t, first from the later steps and then in total; dc likewise for c_t.
        let mut dh = vec![0.0; hn];
        let mut dc = vec![0.0; if lstm { hn } else { 0 }];
        if let Some(s) = d_final {
            dh.copy_from_slice(&s.h);
            if lstm {
                dc.copy_from_slice(&s.c);
            }
        }
        let mut d_prev = vec![0.0; hn];
        let mut d_reset = vec![0.0; hn];
        // Every step's dL/d(pre-activations), [T, G·H]: the recurrence needs only the
        // products with U; the kernels' gradients are formed from these after the loop.
        let mut das = vec![0.0; tr.steps * gw];
        for t in (0..tr.steps).rev() {
            axpy(1.0, &d_h[t * hn..(t + 1) * hn], &mut dh);
            let gates = &tr.gates[t * gw..(t + 1) * gw];
            let h_prev = &tr.h[t * hn..(t + 1) * hn];
            let da = &mut das[t * gw..(t + 1) * gw];
            if lstm {
                let c_prev = &tr.c[t * hn..(t + 1) * hn];
                let tanh_c = &tr.aux[t * hn..(t + 1) * hn];
                lstm_step_backward(gates, c_prev, tanh_c, &dh, &mut dc, da);
                d_prev.fill(0.0);
                add_row_dots(&mut d_prev, u, gw, da);
            } else {
                // Through h_t = z⊙h_{t−1} + (1 − z)⊙n, then n's recurrent product, which
                // gives dL/d(r⊙h_{t−1}) and so r's gradient, then z's and r's products.
                let (z, rest) = gates.split_at(hn);
                let (r, n) = rest.split_at(hn);
                let (da_zr, da_n) = da.split_at_mut(2 * hn);
                for j in 0..hn {
                    da_zr[j] = dh[j] * (h_prev[j] - n[j]) * z[j] * (1.0 - z[j]);
                    da_n[j] = dh[j] * (1.0 - z[j]) * (1.0 - n[j] * n[j]);
                    d_prev[j] = dh[j] * z[j];
                }
                d_reset.fill(0.0);
                add_row_dots(&mut d_reset, &u[2 * hn..], gw, da_n);
                for j in 0..hn {
                    da_zr[hn + j] = d_reset[j] * h_prev[j] * r[j] * (1.0 - r[j]);
                    d_prev[j] += d_reset[j] * r[j];
                }
                add_row_dots(&mut d_prev, u, gw, da_zr);
            }
            std::mem::swap(&mut dh, &mut d_prev);
        }
        // The parameter gradients are sums over the steps: one sweep over each tensor.
        let mut d_inputs = Vec::new();
        if tr.steps > 0 {
            let h_prev = &tr.h[..tr.steps * hn];
            if lstm {
                add_outer_products(du, gw, gw, h_prev, hn, &das);
            } else {
                add_outer_products(du, gw, 2 * hn, h_prev, hn, &das);
                // n's recurrent product reads r⊙h_{t−1}.
                add_outer_products(&mut du[2 * hn..], gw, hn, &tr.aux, hn, &das[2 * hn..]);
            }
            for da in das.chunks_exact(gw) {
                axpy(1.0, da, db);
            }
            match &tr.input {
                Input::Dense(x) => {
                    add_outer_products(dw, gw, gw, x, ni, &das);
                    d_inputs = vec![0.0; x.len()];
                    for (dx, da) in d_inputs.chunks_exact_mut(ni).zip(das.chunks_exact(gw)) {
                        add_row_dots(dx, w, gw, da);
                    }
                }
                Input::OneHot { active, per_step } => {
                    for (tokens, da) in active.chunks_exact(*per_step).zip(das.chunks_exact(gw)) {
                        for &k in tokens {
                            axpy(1.0, da, &mut dw[k * gw..(k + 1) * gw]);
                        }
                    }
                }
            }
        }
        InputGradients {
            inputs: d_inputs,
            initial: State { h: dh, c: dc },
        }
    }
}

/// One LSTM step: `a` holds b + x_t·W on entry and the gate activations i, f, g, o on exit.
fn lstm_step(
    a: &mut [f64],
    u: &[f64],
    h_prev: &[f64],
    c_prev: &[f64],
    h: &mut [f64],
    c: &mut [f64],
    tanh_c: &mut [f64],
) {
    let n = h.len();
    add_product(a, h_prev, u, 4 * n);
    for j in 0..n {
        let i = sigmoid(a[j]);
        let f = sigmoid(a[n + j]);
        let g = a[2 * n + j].tanh();
        let o = sigmoid(a[3 * n + j]);
        (a[j], a[n + j], a[2 * n + j], a[3 * n + j]) = (i, f, g, o);
        c[j] = f * c_prev[j] + i * g;
        tanh_c[j] = c[j].tanh();
        h[j] = o * tanh_c[j];
    }
}

/// Backward of [`lstm_step`] up to the gates' pre-activations `da`; `dh` is dL/dh_t in
/// total, `dc` dL/dc_t from the later steps on entry and dL/dc_{t−1} on exit.
fn lstm_step_backward(
    gates: &[f64],
    c_prev: &[f64],
    tanh_c: &[f64],
    dh: &[f64],
    dc: &mut [f64],
    da: &mut [f64],
) {
    let n = dh.len();
    for j in 0..n {
        let (i, f, g, o) = (gates[j], gates[n + j], gates[2 * n + j], gates[3 * n + j]);
        let tc = tanh_c[j];
        let dc_t = dc[j] + dh[j] * o * (1.0 - tc * tc);
        da[j] = dc_t * g * i * (1.0 - i);
        da[n + j] = dc_t * c_prev[j] * f * (1.0 - f);
        da[2 * n + j] = dc_t * i * (1.0 - g * g);
        da[3 * n + j] = dh[j] * tc * o * (1.0 - o);
        dc[j] = dc_t * f;
    }
}

/// One GRU step: `a` holds b + x_t·W on entry and the activations z, r, n on exit;
/// `reset_h` receives r⊙h_{t−1}.
fn gru_step(a: &mut [f64], u: &[f64], h_prev: &[f64], h: &mut [f64], reset_h: &mut [f64]) {
    let n = h.len();
    let (zr, a_n) = a.split_at_mut(2 * n);
    add_product(zr, h_prev, u, 3 * n);
    for v in zr.iter_mut() {
        *v = sigmoid(*v);
    }
    for j in 0..n {
        reset_h[j] = zr[n + j] * h_prev[j];
    }
    add_product(a_n, reset_h, &u[2 * n..], 3 * n);
    for j in 0..n {
        a_n[j] = a_n[j].tanh();
        h[j] = zr[j] * h_prev[j] + (1.0 - zr[j]) * a_n[j];
    }
}

/// Dense(H→2) on every step's h_t (`hs`, [T, H]), in block layout: x̂_t at t, ŷ_t at T + t.
fn project(hs: &[f64], k: &[f64], b: &[f64], hidden: usize) -> Vec<f64> {
    let steps = hs.len() / hidden;
    let mut out = vec![0.0; 2 * steps];
    for (t, h) in hs.chunks_exact(hidden).enumerate() {
        let mut xy = [b[0], b[1]];
        add_product(&mut xy, h, k, 2);
        (out[t], out[steps + t]) = (xy[0], xy[1]);
    }
    out
}

/// Backward of [`project`]: adds into `dk` and `db` and returns dL/dh_t, [T, H].
fn project_backward(
    hs: &[f64],
    k: &[f64],
    d_out: &[f64],
    dk: &mut [f64],
    db: &mut [f64],
    hidden: usize,
) -> Vec<f64> {
    let steps = hs.len() / hidden;
    let mut d_h = vec![0.0; hs.len()];
    for (t, (h, dh)) in hs
        .chunks_exact(hidden)
        .zip(d_h.chunks_exact_mut(hidden))
        .enumerate()
    {
        let d = [d_out[t], d_out[steps + t]];
        axpy(1.0, &d, db);
        product_backward(&d, h, k, 2, dh, dk);
    }
    d_h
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
}

/// A [`Frontend`]'s forward pass.
#[derive(Clone, Debug)]
pub struct FrontendTrace {
    recurrent: Trace,
    /// (x̂_t, ŷ_t) for every step, in block layout.
    pub output: Vec<f64>,
}

impl Frontend {
    /// The thesis's front end with the given cell: H = 128, q = 0.0075.
    pub fn new(cell: Cell) -> Self {
        Self {
            cell,
            hidden: HIDDEN,
            quantisation: QUANTISATION,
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
            input: 2 * self.levels(),
            hidden: self.hidden,
        }
    }

    fn sizes(&self) -> [usize; 3] {
        [self.layer().parameter_count(), 2 * self.hidden, 2]
    }

    /// The flat parameter layout.
    pub fn tensors(&self) -> Vec<Tensor> {
        let mut shapes = self.layer().shapes(self.cell.name());
        shapes.push(("output_kernel".into(), vec![self.hidden, 2]));
        shapes.push(("output_bias".into(), vec![2]));
        layout(shapes)
    }

    /// (2·levels + H + 1)·G·H + 2H + 2.
    pub fn parameter_count(&self) -> usize {
        self.sizes().iter().sum()
    }

    /// Kernels uniform in ±√(1/Σshape), biases 0.
    pub fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        initial_parameters(&self.tensors(), rng)
    }

    /// The front end on one scaled trajectory of T steps (2T values, block layout; T = 50
    /// in the ballistic task). Panics on an odd length or a wrong parameter count.
    pub fn forward(&self, p: &[f64], input: &[f64]) -> FrontendTrace {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        assert_eq!(input.len() % 2, 0, "a trajectory has an even length");
        let (q, levels) = (self.quantisation, self.levels());
        let (xs, ys) = input.split_at(input.len() / 2);
        let active = xs
            .iter()
            .zip(ys)
            .flat_map(|(&x, &y)| [token(x, q, levels), levels + token(y, q, levels)])
            .collect();
        let [lp, k, b] = split(p, self.sizes());
        let recurrent = self.layer().forward(
            lp,
            Input::OneHot {
                active,
                per_step: 2,
            },
            None,
        );
        let output = project(recurrent.hidden_states(), k, b, self.hidden);
        FrontendTrace { recurrent, output }
    }

    /// Adds dL/d(parameters) into `grads`, given `d_output` = dL/d(output) (block layout).
    /// The tokens are not differentiable, so nothing flows back to the input.
    pub fn backward(&self, p: &[f64], tr: &FrontendTrace, d_output: &[f64], grads: &mut [f64]) {
        assert_eq!(grads.len(), p.len(), "wrong gradient length");
        assert_eq!(
            d_output.len(),
            tr.output.len(),
            "wrong output gradient length"
        );
        let [lp, k, _] = split(p, self.sizes());
        let [lg, dk, db] = split_mut(grads, self.sizes());
        let d_h = project_backward(
            tr.recurrent.hidden_states(),
            k,
            d_output,
            dk,
            db,
            self.hidden,
        );
        self.layer().backward(lp, &tr.recurrent, &d_h, None, lg);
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
}

/// A [`Seq2seq`]'s forward pass.
#[derive(Clone, Debug)]
pub struct Seq2seqTrace {
    encoder: Trace,
    decoder: Trace,
    /// The descriptor.
    pub latent: Vec<f64>,
    /// The reconstruction, in block layout.
    pub output: Vec<f64>,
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
            input: 2,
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
            2 * h,
            2,
        ]
    }

    /// The flat parameter layout.
    pub fn tensors(&self) -> Vec<Tensor> {
        let (h, l) = (self.hidden, self.latent);
        let mut shapes = self.encoder().shapes("encoder");
        shapes.push(("latent_kernel".into(), vec![h, l]));
        shapes.push(("latent_bias".into(), vec![l]));
        shapes.extend(self.decoder().shapes("decoder"));
        shapes.push(("output_kernel".into(), vec![h, 2]));
        shapes.push(("output_bias".into(), vec![2]));
        layout(shapes)
    }

    /// (2 + H + 1)·4H + (H + 1)·latent + (latent + H + 1)·4H + 2H + 2.
    pub fn parameter_count(&self) -> usize {
        self.sizes().iter().sum()
    }

    /// Kernels uniform in ±√(1/Σshape), biases 0.
    pub fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        initial_parameters(&self.tensors(), rng)
    }

    /// The encoder half on one scaled trajectory (2T values, block layout).
    fn encoder_pass(&self, p: &[f64], input: &[f64]) -> (Trace, Vec<f64>) {
        assert_eq!(p.len(), self.parameter_count(), "wrong parameter count");
        assert_eq!(input.len() % 2, 0, "a trajectory has an even length");
        let [ep, k, b, ..] = split(p, self.sizes());
        let (xs, ys) = input.split_at(input.len() / 2);
        let steps = xs.iter().zip(ys).flat_map(|(&x, &y)| [x, y]).collect();
        let encoder = self.encoder().forward(ep, Input::Dense(steps), None);
        let mut latent = b.to_vec();
        add_product(&mut latent, encoder.final_c(), k, self.latent);
        (encoder, latent)
    }

    /// The descriptor of one scaled trajectory (the encoder only).
    pub fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        self.encoder_pass(p, input).1
    }

    /// The whole autoencoder on one scaled trajectory of T steps (2T values, block layout).
    /// Panics on an odd length or a wrong parameter count.
    pub fn forward(&self, p: &[f64], input: &[f64]) -> Seq2seqTrace {
        let (encoder, latent) = self.encoder_pass(p, input);
        let [.., dp, k, b] = split(p, self.sizes());
        let repeated = latent.repeat(encoder.steps());
        let decoder = self.decoder().forward(dp, Input::Dense(repeated), None);
        let output = project(decoder.hidden_states(), k, b, self.hidden);
        Seq2seqTrace {
            encoder,
            decoder,
            latent,
            output,
        }
    }

    /// Adds dL/d(parameters) into `grads`, given `d_output` = dL/d(output) (block layout).
    pub fn backward(&self, p: &[f64], tr: &Seq2seqTrace, d_output: &[f64], grads: &mut [f64]) {
        assert_eq!(grads.len(), p.len(), "wrong gradient length");
        assert_eq!(
            d_output.len(),
            tr.output.len(),
            "wrong output gradient length"
        );
        let hn = self.hidden;
        let [ep, lk, _, dp, ok, _] = split(p, self.sizes());
        let [eg, dlk, dlb, dg, dok, dob] = split_mut(grads, self.sizes());
        let d_h = project_backward(tr.decoder.hidden_states(), ok, d_output, dok, dob, hn);
        let from_decoder = self.decoder().backward(dp, &tr.decoder, &d_h, None, dg);
        // The latent vector is every decoder step's input: its gradient is their sum.
        let mut d_latent = vec![0.0; self.latent];
        for d in from_decoder.inputs.chunks_exact(self.latent) {
            axpy(1.0, d, &mut d_latent);
        }
        axpy(1.0, &d_latent, dlb);
        let mut d_c = vec![0.0; hn];
        product_backward(
            &d_latent,
            tr.encoder.final_c(),
            lk,
            self.latent,
            &mut d_c,
            dlk,
        );
        // Only c_T reaches the latent code; h_T and the per-step outputs are unused.
        let d_final = State {
            h: vec![0.0; hn],
            c: d_c,
        };
        let no_outputs = vec![0.0; tr.encoder.steps() * hn];
        self.encoder()
            .backward(ep, &tr.encoder, &no_outputs, Some(&d_final), eg);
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
        assert!((tr.final_c()[0] - ln2).abs() < 1e-14, "{:?}", tr.final_c());
        assert!((tr.final_h()[0] - 0.3).abs() < 1e-14, "{:?}", tr.final_h());
        assert_eq!(tr.hidden_states(), tr.final_h());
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
            (tr.final_h()[0] - 0.575).abs() < 1e-14,
            "{:?}",
            tr.final_h()
        );
        assert!(tr.final_c().is_empty());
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
            let last = [tr.final_h(), tr.final_c()].concat();
            weighted(&w, tr.hidden_states()) + weighted(&w_final, &last)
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
            for (a, b) in sparse.hidden_states().iter().zip(full.hidden_states()) {
                assert!((a - b).abs() < 1e-14, "{cell:?}: {a} vs {b}");
            }
            let w = uniform(&mut rng, 5 * 3, 1.0);
            let mut grads = vec![0.0; p.len()];
            let d = layer.backward(&p, &sparse, &w, None, &mut grads);
            assert!(d.inputs.is_empty());
            let loss =
                |p: &[f64]| weighted(&w, layer.forward(p, one_hot(&active), None).hidden_states());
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
            let model = Seq2seq { hidden, latent };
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
            for (t, h) in tr.hidden_states().chunks(5).enumerate() {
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
        let model = Seq2seq { hidden, latent };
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
            encoded.final_c(),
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
        for (t, h) in decoded.hidden_states().chunks(hidden).enumerate() {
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
        let p = vec![0.01; frontend.parameter_count()];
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
}
