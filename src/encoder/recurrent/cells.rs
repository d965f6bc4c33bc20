//! The cells' element-wise arithmetic: σ and tanh, the LSTM cell and the GRU's gates and
//! output, and their backwards, for one sample and for step t of a whole batch.

use super::products::axpy;
use super::{Real, Trace};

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
pub(super) fn lstm_cells<T: Real>(tr: &mut Trace<T>, t: usize) {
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
pub(super) fn lstm_cells_backward<T: Real>(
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
pub(super) fn gru_gates<T: Real>(tr: &mut Trace<T>, t: usize) {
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
pub(super) fn gru_outputs<T: Real>(tr: &mut Trace<T>, t: usize) {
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
pub(super) fn gru_outputs_backward<T: Real>(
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
pub(super) fn gru_gates_backward<T: Real>(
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

#[cfg(test)]
mod tests {
    use super::*;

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
