//! The front end of the `lstm` and `gru` encoders ([`Frontend`]): tokens, the cell, and the
//! Dense(H→C) projection of every step of a batch ([`project`]), which [`super::Seq2seq`] shares.

use rand::RngCore;

use crate::encoder::MultiplyAdds;

use super::buffers::{buffer, recycle};
use super::products::add_product;
use super::{
    common_length, initial_parameters, layout, split, split_mut, Cell, Input, Layer, Real, Tensor,
    Trace, HIDDEN, QUANTISATION,
};

/// The finest and coarsest grid steps [`Frontend::validate`] accepts: a step of 1e-4 already
/// means 40 002 one-hot inputs per step, and 20 million parameters with H = 128.
const QUANTISATION_RANGE: (f64, f64) = (1e-4, 2.0);

/// Dense(H→C) on every step's h_t of every sample of `tr`, in block layout: channel c of
/// step t at c·T + t (x̂_t at t, ŷ_t at T + t for the built-in tasks' C = 2), one sample
/// after another, [B, C·T]. The channels C are the bias's length.
pub(super) fn project<T: Real>(tr: &Trace<T>, k: &[T], b: &[T], hidden: usize) -> Vec<T> {
    let (steps, channels) = (tr.steps(), b.len());
    let mut out = vec![T::ZERO; tr.batch() * channels * steps];
    let mut v = vec![T::ZERO; channels];
    for (s, out) in out.chunks_exact_mut((channels * steps).max(1)).enumerate() {
        for (t, h) in tr.hidden_states(s).chunks_exact(hidden).enumerate() {
            v.copy_from_slice(b);
            add_product(&mut v, h, k, channels);
            for (c, &vc) in v.iter().enumerate() {
                out[c * steps + t] = vc;
            }
        }
    }
    out
}

/// Backward of [`project`] for `d_outputs` = dL/d(output) laid out like its output: adds
/// into `dk` and `db` and returns dL/dh_t of every sample and step, [B, T, H] (a spare
/// buffer). The kernel and its gradient are worked on transposed, [C, H], once for the
/// batch, so that every loop runs over the hidden units and vectorises; each value gets the
/// same terms in the same order as term by term on [H, C] (dL/dh_t = k₀d₀ + k₁d₁ for the
/// built-in tasks' C = 2, and every step's h·d added into dk in sample and step order).
pub(super) fn project_backward<T: Real>(
    tr: &Trace<T>,
    k: &[T],
    d_outputs: &[T],
    [dk, db]: [&mut [T]; 2],
    hidden: usize,
) -> Vec<T> {
    let (steps, channels) = (tr.steps(), db.len());
    let transposed = |m: &[T]| -> Vec<T> {
        (0..channels)
            .flat_map(|c| m.iter().skip(c).step_by(channels).copied())
            .collect()
    };
    let (kt, mut dkt) = (transposed(k), transposed(dk));
    let mut d_h = buffer(tr.batch() * steps * hidden);
    d_h.resize(tr.batch() * steps * hidden, T::ZERO);
    let per_sample = channels * steps;
    for (s, d_hs) in d_h.chunks_exact_mut((steps * hidden).max(1)).enumerate() {
        let d_out = &d_outputs[s * per_sample..][..per_sample];
        let rows = tr.hidden_states(s).chunks_exact(hidden);
        for (t, (h, dh)) in rows.zip(d_hs.chunks_exact_mut(hidden)).enumerate() {
            let d = |c: usize| d_out[c * steps + t];
            for (c, dbc) in db.iter_mut().enumerate() {
                *dbc += d(c);
            }
            let (d0, k0) = (d(0), &kt[..hidden]);
            for (dh, &k) in dh.iter_mut().zip(k0) {
                *dh = k * d0;
            }
            for (c, kc) in kt.chunks_exact(hidden).enumerate().skip(1) {
                let dc = d(c);
                for (dh, &k) in dh.iter_mut().zip(kc) {
                    *dh += k * dc;
                }
            }
            for (c, dkc) in dkt.chunks_exact_mut(hidden).enumerate() {
                let dc = d(c);
                for (g, &h) in dkc.iter_mut().zip(h) {
                    *g += h * dc;
                }
            }
        }
    }
    for (j, row) in dk.chunks_exact_mut(channels).enumerate() {
        for (c, g) in row.iter_mut().enumerate() {
            *g = dkt[c * hidden + j];
        }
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
/// `output_kernel` `[H, 2]`, `output_bias` `[2]`.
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

    /// Multiply-adds of one sample of `steps` steps: the cell over C one-hot tokens per
    /// step and the Dense(H→C) of every step (no gradient for the tokens).
    pub fn multiply_adds(&self, steps: usize) -> MultiplyAdds {
        let c = self.channels;
        self.layer().multiply_adds(steps, c, false)
            + MultiplyAdds::dense(steps * self.hidden, c, true)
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
        let output = project(&recurrent, k, b, self.hidden);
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
        let d_h = project_backward(&tr.recurrent, k, d_outputs, [dk, db], self.hidden);
        self.layer().backward(lp, &tr.recurrent, &d_h, None, lg);
        recycle(d_h);
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::encoder::recurrent::testing::{
        batch_of, check_gradient, dense, part, refs, sample, uniform, weighted, SHAPES,
    };
    use crate::encoder::recurrent::STEPS;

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
}
