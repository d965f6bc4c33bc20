//! A layer's passes through time over a batch: the inputs' part of each step and its
//! gradients, the recurrences forward and backward, and the passes built on them.

use super::buffers::{recycle, scratch, zeroed};
use super::kernels::Kernels;
use super::products::{add_outer, add_product, axpy, Panels, Sequences, Strided};
use super::{split, split_mut, Cell, Input, Layer, Real, State, Trace};

/// The inputs' part of step t of every sample, b + x_t·W, into its gates (before the step's
/// product adds h_{t−1}·U): rows of W for one-hot inputs, a product for dense ones.
#[inline(always)]
pub(super) fn add_inputs<T: Real>(tr: &mut Trace<T>, t: usize, [w, bias]: [&[T]; 2]) {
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
pub(super) fn add_input_gradients<T: Real, const NR: usize>(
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
pub(super) fn forward_pass<T: Real, K: Kernels>(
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
pub(super) fn backward_pass<T: Real, K: Kernels>(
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
