//! The `seq2seq` encoder ([`Seq2seq`]): an LSTM encoder to a latent vector and an LSTM
//! decoder from it.

use rand::RngCore;

use crate::encoder::isa::Isa;
use crate::encoder::MultiplyAdds;

use super::buffers::{recycle, zeroed};
use super::frontend::{project, project_backward};
use super::products::{add_product, axpy, product_backward};
use super::{
    common_length, initial_parameters, layout, split, split_mut, Cell, Input, Layer, Real, State,
    Tensor, Trace,
};

/// The `seq2seq` encoder (spec section 11, as in AURORA-CSC and QDax): an LSTM(H) encoder
/// over the T dense steps (x_t, y_t); latent = Dense(H→latent) of its final cell state
/// c_T; an LSTM(H) decoder from zero state whose input at every step is the latent vector;
/// Dense(H→2) per step, giving the reconstruction in block layout.
///
/// Parameters, flat in this order: `encoder_kernel` `[2, 4H]`, `encoder_recurrent_kernel`
/// `[H, 4H]`, `encoder_bias` `[4H]`, `latent_kernel` `[H, latent]`, `latent_bias` `[latent]`,
/// `decoder_kernel` `[latent, 4H]`, `decoder_recurrent_kernel` `[H, 4H]`, `decoder_bias` `[4H]`,
/// `output_kernel` `[H, 2]`, `output_bias` `[2]`.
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

    /// Multiply-adds of one sample of `steps` steps: the encoder (no gradient for the
    /// trajectory), the latent Dense of c_T, the decoder fed the latent at every step, and
    /// the Dense(H→C) of every step.
    pub fn multiply_adds(&self, steps: usize) -> MultiplyAdds {
        let (h, c) = (self.hidden, self.channels);
        self.encoder().multiply_adds(steps, c, false)
            + MultiplyAdds::dense(h, self.latent, true)
            + self.decoder().multiply_adds(steps, self.latent, true)
            + MultiplyAdds::dense(steps * h, c, true)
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
        let output = project(&decoder, k, b, self.hidden);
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
        let d_h = project_backward(&tr.decoder, ok, d_outputs, [dok, dob], hn);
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
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::encoder::recurrent::testing::{
        batch_of, check_gradient, dense, part, refs, sample, uniform, weighted, SHAPES,
    };
    use crate::encoder::recurrent::STEPS;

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
}
