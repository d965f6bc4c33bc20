//! The recurrent encoders of spec section 11 as [`Network`]s:
//!
//! - `lstm` / `gru` ([`RecurrentAe`]): the thesis text's design made differentiable. Each
//!   step's (x, y) is tokenised on a grid of step q (one-hot per coordinate, read as an
//!   embedding), run through an LSTM or GRU of H units and a Dense(H→2) per step; the 100
//!   values it gives are the input of the section-9 autoencoder, whose reconstruction is
//!   compared with the true scaled trajectory. The whole stack trains end to end.
//! - `seq2seq` ([`Seq2seqAe`]): an LSTM encoder whose final cell state is projected to the
//!   latent, and an LSTM decoder fed the latent at every step.
//! - `lstm-thesis-code` ([`ThesisCodeAe`]): the thesis code's pipeline, defect included: a
//!   frozen random LSTM over scalar token ids and an argmax decode ([`Frozen`]) in front of
//!   the section-9 autoencoder, which alone trains.
//!
//! Parameters are the front end's (see [`super::recurrent::Frontend::tensors`]) followed by
//! the autoencoder's for `lstm` / `gru`, and [`super::recurrent::Seq2seq`]'s for `seq2seq`.

use std::sync::{Arc, Mutex, Weak};

use rand::RngCore;

use super::network::{self, squared_error, squared_error_gradient, Dims, LATENT};
use super::recurrent::{Frontend, Real, Seq2seq};
use super::thesis_code::{Frozen, ThesisCode};
use super::{MultiplyAdds, Network, Precision};

/// A recurrent front end under the section-9 autoencoder (`lstm`, `gru`), for trajectories
/// of `dims` (channels × steps; the front end's channels are `dims.rows`). The front end
/// computes in `precision`, the autoencoder in `f64`.
#[derive(Clone, Debug)]
pub struct RecurrentAe {
    pub frontend: Frontend,
    pub dims: Dims,
    pub precision: Precision,
}

/// Samples per training chunk ([`Network::chunk`]): 8 in `f64` (where the numbers are the
/// earlier builds'), 16 in `f32`, whose per-chunk work over the whole parameter vector
/// (rounding it, widening its gradient) is then shared by twice the samples, and whose
/// products stream each recurrent kernel once for 16 rows; a batch of 32 is then one chunk
/// per core of the machine we measure on.
fn chunk(precision: Precision) -> usize {
    match precision {
        Precision::F64 => 8,
        Precision::F32 => 16,
    }
}

/// `$net.$pass::<T>(…)` with `T` the element type of `$net.precision`: the one place a
/// precision becomes a type.
macro_rules! in_precision {
    ($net:expr, $pass:ident($($arg:expr),*)) => {
        match $net.precision {
            Precision::F64 => $net.$pass::<f64>($($arg),*),
            Precision::F32 => $net.$pass::<f32>($($arg),*),
        }
    };
}

/// Widened to `f64`.
fn wide<T: Real>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.wide()).collect()
}

impl RecurrentAe {
    /// The front end's and the autoencoder's parameters.
    fn split<'p>(&self, p: &'p [f64]) -> (&'p [f64], &'p [f64]) {
        p.split_at(self.frontend.parameter_count())
    }

    /// The section-9 autoencoder over the front end's output.
    fn autoencoder(&self) -> network::Autoencoder {
        network::Autoencoder { dims: self.dims }
    }

    fn forward_in<T: Real>(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        let (pf, pa) = self.split(p);
        let front = T::with_params(pf, |pf| self.frontend.forward_batch(pf, inputs));
        front
            .output
            .chunks_exact(self.dims.input())
            .map(|values| self.autoencoder().forward(pa, &wide(values)))
            .collect()
    }

    fn encode_in<T: Real>(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        let (pf, pa) = self.split(p);
        let front = T::with_params(pf, |pf| self.frontend.forward(pf, input));
        network::encode(self.dims, pa, &wide(&front.output)).to_vec()
    }

    /// The front end over the whole batch at once, the autoencoder sample by sample.
    fn gradient_in<T: Real>(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        let (pf, pa) = self.split(p);
        let (gf, ga) = grads.split_at_mut(pf.len());
        let ae = self.autoencoder();
        T::with_params(pf, |pf| {
            let front = self.frontend.forward_batch(pf, inputs);
            let n = self.dims.input();
            let mut d_front = Vec::with_capacity(front.output.len());
            let mut loss = 0.0;
            for (values, target) in front.output.chunks_exact(n).zip(targets) {
                let (values, mut d) = (wide(values), vec![0.0; n]);
                let pair = [values.as_slice(), target];
                loss += ae.sample_gradient(pa, pair, weight, ga, Some(&mut d));
                d_front.extend(d.iter().map(|&v| T::of(v)));
            }
            T::add_gradients(gf, |gf| {
                self.frontend.backward_batch(pf, &front, &d_front, gf)
            });
            loss
        })
    }
}

impl Network for RecurrentAe {
    fn parameter_count(&self) -> usize {
        self.frontend.parameter_count() + self.dims.parameter_count()
    }

    fn multiply_adds(&self, _input: usize) -> MultiplyAdds {
        self.frontend.multiply_adds(self.dims.cols) + self.dims.multiply_adds(true)
    }

    fn latent_dim(&self) -> usize {
        LATENT
    }

    fn initial_parameters(&self, mut rng: &mut dyn RngCore) -> Vec<f64> {
        let mut p = self.frontend.initial_parameters(rng);
        p.extend(self.dims.initial_parameters(&mut rng));
        p
    }

    fn chunk(&self) -> usize {
        chunk(self.precision)
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        in_precision!(self, encode_in(p, input))
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        in_precision!(self, forward_in(p, inputs))
    }

    fn gradient_batch(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        in_precision!(self, gradient_in(p, inputs, targets, weight, grads))
    }
}

/// The length of the batch's trajectories (a reconstruction is as long as its input); 1 for
/// an empty batch, whose outputs are empty.
fn common_len(inputs: &[&[f64]]) -> usize {
    inputs.first().map_or(1, |i| i.len().max(1))
}

/// The LSTM sequence-to-sequence autoencoder (`seq2seq`), computing in `precision`.
#[derive(Clone, Copy, Debug)]
pub struct Seq2seqAe {
    pub net: Seq2seq,
    pub precision: Precision,
}

impl Seq2seqAe {
    fn forward_in<T: Real>(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        let tr = T::with_params(p, |p| self.net.forward_batch(p, inputs));
        tr.latent
            .chunks_exact(self.net.latent)
            .zip(tr.output.chunks_exact(common_len(inputs)))
            .map(|(z, y)| (wide(z), wide(y)))
            .collect()
    }

    fn encode_in<T: Real>(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        T::with_params(p, |p| wide(&self.net.encode(p, input)))
    }

    fn gradient_in<T: Real>(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        T::with_params(p, |p| {
            let tr = self.net.forward_batch(p, inputs);
            let mut d_out = Vec::with_capacity(tr.output.len());
            let mut loss = 0.0;
            for (y, t) in tr.output.chunks_exact(common_len(inputs)).zip(targets) {
                let y = wide(y);
                d_out.extend(
                    squared_error_gradient(&y, t, weight)
                        .iter()
                        .map(|&v| T::of(v)),
                );
                loss += squared_error(&y, t);
            }
            T::add_gradients(grads, |g| self.net.backward_batch(p, &tr, &d_out, g));
            loss
        })
    }
}

impl Network for Seq2seqAe {
    fn parameter_count(&self) -> usize {
        self.net.parameter_count()
    }

    fn multiply_adds(&self, input: usize) -> MultiplyAdds {
        self.net.multiply_adds(input / self.net.channels.max(1))
    }

    fn latent_dim(&self) -> usize {
        self.net.latent
    }

    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        self.net.initial_parameters(rng)
    }

    fn chunk(&self) -> usize {
        chunk(self.precision)
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        in_precision!(self, encode_in(p, input))
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        in_precision!(self, forward_in(p, inputs))
    }

    fn gradient_batch(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        in_precision!(self, gradient_in(p, inputs, targets, weight, grads))
    }
}

/// `lstm-thesis-code`: the frozen front end of the thesis code under the section-9
/// autoencoder. The parameters are the autoencoder's; the front end's weights are
/// regenerated from the model's seed, since no gradient ever reaches them.
#[derive(Clone)]
pub struct ThesisCodeAe {
    pub frozen: Arc<Frozen>,
}

impl ThesisCodeAe {
    /// The front end of `spec` drawn from `seed`, shared by every network of this process
    /// with the same two that is still alive: it is 9.1 million weights and the cache of
    /// decoded prefixes, so a run builds it once and keeps a network for as long as it
    /// lasts. The registry holds only weak references, so a front end is freed with the last
    /// network that uses it (a sweep of many seeds holds one per live run, not one per
    /// seed).
    pub fn shared(spec: &ThesisCode, seed: u64) -> Self {
        static BUILT: Mutex<Vec<(ThesisCode, u64, Weak<Frozen>)>> = Mutex::new(Vec::new());
        let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
        built.retain(|(_, _, f)| f.strong_count() > 0);
        let live = built
            .iter()
            .find(|(s, k, _)| s == spec && *k == seed)
            .and_then(|(_, _, f)| f.upgrade());
        let frozen = live.unwrap_or_else(|| {
            let f = Arc::new(Frozen::new(spec, seed));
            built.push((spec.clone(), seed, Arc::downgrade(&f)));
            f
        });
        Self { frozen }
    }
}

/// The thesis code's autoencoder: the section-9 network on the built-in tasks' 2×50.
const THESIS_CODE_AE: network::Autoencoder = network::Autoencoder { dims: Dims::POINTS };

impl Network for ThesisCodeAe {
    fn parameter_count(&self) -> usize {
        THESIS_CODE_AE.dims.parameter_count()
    }

    /// The autoencoder's: the frozen front end runs once per training ([`Network::prepare`]).
    fn multiply_adds(&self, input: usize) -> MultiplyAdds {
        Network::multiply_adds(&THESIS_CODE_AE, input)
    }

    fn latent_dim(&self) -> usize {
        LATENT
    }

    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        Network::initial_parameters(&THESIS_CODE_AE, rng)
    }

    /// The argmax-decoded trajectories: the autoencoder's input.
    fn prepare(&self, _p: &[f64], trajectories: &[&[f64]]) -> Vec<Vec<f64>> {
        self.frozen.decode_batch(trajectories)
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        THESIS_CODE_AE.forward_batch(p, inputs)
    }

    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        Network::encode(&THESIS_CODE_AE, p, input)
    }

    fn gradient_batch(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        THESIS_CODE_AE.gradient_batch(p, inputs, targets, weight, grads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::recurrent::Cell;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A smooth scaled trajectory in block layout.
    fn trajectory(a: f64, b: f64) -> Vec<f64> {
        let t = |i: usize| i as f64 / 49.0;
        (0..50)
            .map(|i| 2.0 * a * t(i) - 1.0)
            .chain((0..50).map(|i| (4.0 * b * t(i) * (1.0 - t(i))) * 2.0 - 1.0))
            .collect()
    }

    use crate::encoder::testing::{check_gradient, perturbed};

    /// A small `lstm` or `gru` encoder in `f64`.
    fn small_recurrent(cell: Cell) -> RecurrentAe {
        RecurrentAe {
            frontend: Frontend {
                cell,
                hidden: 6,
                quantisation: 0.05,
                channels: 2,
            },
            dims: Dims::POINTS,
            precision: Precision::F64,
        }
    }

    /// A small `seq2seq` encoder in `f64`.
    fn small_seq2seq() -> Seq2seqAe {
        Seq2seqAe {
            net: Seq2seq {
                hidden: 5,
                latent: 3,
                channels: 2,
            },
            precision: Precision::F64,
        }
    }

    #[test]
    fn the_whole_lstm_and_gru_encoders_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for cell in [Cell::Lstm, Cell::Gru] {
            let net = small_recurrent(cell);
            let p = perturbed(&net, &mut rng);
            check_gradient(&net, &p, &trajectory(0.7, 0.9), 400);
            // The front end's own tensors get gradient through the autoencoder.
            let mut grads = vec![0.0; p.len()];
            let t = trajectory(0.7, 0.9);
            net.gradient(&p, &t, &t, 1.0, &mut grads);
            let front = net.frontend.parameter_count();
            assert!(grads[..front].iter().any(|g| *g != 0.0));
        }
    }

    #[test]
    fn the_seq2seq_encoder_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let net = small_seq2seq();
        let p = perturbed(&net, &mut rng);
        check_gradient(&net, &p, &trajectory(0.4, 0.6), 300);
        assert_eq!(net.encode(&p, &trajectory(0.4, 0.6)).len(), 3);
        assert_eq!(
            net.forward(&p, &trajectory(0.4, 0.6)).0,
            net.encode(&p, &trajectory(0.4, 0.6))
        );
    }

    /// The `f32` path against the `f64` one, whose gradient the tests above check by finite
    /// differences. Each value of either is a chain of at most n roundings, n the steps
    /// times the longest per-step chain (a product over H + 1 terms and the cell's few
    /// operations; 16 here), and the samples; the classic bound on such a chain is
    /// γ_n = n·u/(1 − n·u) relative to the sum of the absolute terms, u = 2⁻²⁴ the unit
    /// roundoff of `f32`. So the gradients must agree to γ_n of the largest gradient, and
    /// they must not agree to f64 precision (the path is really `f32`). `narrowed`: how many
    /// leading parameters the `f32` layers own (the autoencoder under them stays `f64`).
    fn check_single_precision(
        wide: &dyn Network,
        narrow: &dyn Network,
        p: &[f64],
        [batch, narrowed]: [usize; 2],
    ) {
        let data: Vec<Vec<f64>> = (0..batch)
            .map(|i| trajectory(0.3 + 0.1 * i as f64, 0.9 - 0.1 * i as f64))
            .collect();
        let inputs: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let gradient = |net: &dyn Network| {
            let mut g = vec![0.0; p.len()];
            let loss = net.gradient_batch(p, &inputs, &inputs, 1.0, &mut g);
            (loss, g)
        };
        let ((loss64, g64), (loss32, g32)) = (gradient(wide), gradient(narrow));
        let (g64, g32) = (&g64[..narrowed], &g32[..narrowed]);
        let n = (50 * 16 * batch) as f64;
        let u = f64::from(f32::EPSILON) / 2.0;
        let gamma = n * u / (1.0 - n * u);
        let largest = g64.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        let worst = g64
            .iter()
            .zip(g32)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= gamma * largest,
            "worst {worst:e} > {:e}",
            gamma * largest
        );
        assert!(worst > 1e-12 * largest, "the f32 path computed in f64");
        assert!(
            (loss32 - loss64).abs() <= gamma * loss64,
            "{loss32} vs {loss64}"
        );
        let (z64, z32) = (wide.encode(p, inputs[0]), narrow.encode(p, inputs[0]));
        for (a, b) in z64.iter().zip(&z32) {
            assert!(
                (a - b).abs() <= gamma * a.abs().max(1.0),
                "latent {b} vs {a}"
            );
        }
    }

    #[test]
    fn the_f32_path_agrees_with_the_f64_one_to_its_precision() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for cell in [Cell::Lstm, Cell::Gru] {
            let wide = small_recurrent(cell);
            let narrow = RecurrentAe {
                precision: Precision::F32,
                ..wide.clone()
            };
            let p = perturbed(&wide, &mut rng);
            let front = wide.frontend.parameter_count();
            check_single_precision(&wide, &narrow, &p, [3, front]);
        }
        let wide = small_seq2seq();
        let narrow = Seq2seqAe {
            precision: Precision::F32,
            ..wide
        };
        let p = perturbed(&wide, &mut rng);
        check_single_precision(&wide, &narrow, &p, [3, p.len()]);
    }

    #[test]
    fn a_front_end_is_shared_while_in_use_and_freed_after() {
        let spec = crate::encoder::Shape {
            hidden: 8,
            ..Default::default()
        }
        .thesis_code();
        // Seeds no other test draws (frozen seeds are odd).
        let seed = 0x5eed_0001;
        let a = ThesisCodeAe::shared(&spec, seed);
        let b = ThesisCodeAe::shared(&spec, seed);
        assert!(Arc::ptr_eq(&a.frozen, &b.frozen));
        let other = ThesisCodeAe::shared(&spec, seed + 2);
        assert!(!Arc::ptr_eq(&a.frozen, &other.frozen));
        let weak = Arc::downgrade(&a.frozen);
        drop(b);
        assert!(
            weak.upgrade().is_some(),
            "freed while a network still uses it"
        );
        drop(a);
        assert!(weak.upgrade().is_none(), "kept after its last network went");
        // Built again on demand: the same weights, from the seed.
        let again = ThesisCodeAe::shared(&spec, seed);
        assert_eq!(
            again.frozen.lstm_parameters(),
            Frozen::new(&spec, seed).lstm_parameters()
        );
    }

    #[test]
    fn training_changes_the_lstm_front_end_but_never_the_thesis_codes() {
        use crate::encoder::model::Model;
        use crate::encoder::train::{train, Procedure, TrainingConfig};
        use crate::encoder::{EncoderKind, Shape};
        use crate::task::{Layout, SensoryShape};
        let raw: Vec<Vec<f64>> = (0..40)
            .map(|i| trajectory(0.2 + 0.02 * i as f64, 0.9 - 0.015 * i as f64))
            .collect();
        let data: Vec<&[f64]> = raw.iter().map(Vec::as_slice).collect();
        let shape = Shape {
            hidden: 8,
            ..Shape::default()
        };
        let config = TrainingConfig {
            epochs: 3,
            batch_size: 4,
            ..TrainingConfig::preset(Procedure::Thesis)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let model = |kind, rng: &mut ChaCha8Rng| {
            Model::initial(
                kind,
                &shape,
                SensoryShape::points(Layout::Blocks),
                rng,
                data.iter().copied(),
            )
        };

        // `lstm`: the gradient reaches the LSTM, whose weights move.
        let mut lstm = model(EncoderKind::Lstm, &mut rng);
        let before = lstm.parameters.clone();
        let report = train(&mut lstm, &data, &config, false, &mut rng);
        assert!(report.abandoned.is_none());
        let front = shape.frontend(EncoderKind::Lstm, 2).parameter_count();
        let moved = (0..front)
            .filter(|&i| lstm.parameters[i] != before[i])
            .count();
        assert!(moved > front / 2, "{moved} of {front} LSTM weights moved");

        // `lstm-thesis-code`: the autoencoder learns, the LSTM behind the argmax does not.
        let mut thesis = model(EncoderKind::LstmThesisCode, &mut rng);
        let net = ThesisCodeAe::shared(&shape.thesis_code(), thesis.frozen_seed);
        let lstm_before = net.frozen.lstm_parameters().to_vec();
        let scaled: Vec<Vec<f64>> = data.iter().map(|t| thesis.scaler.scale(t)).collect();
        let refs: Vec<&[f64]> = scaled.iter().map(Vec::as_slice).collect();
        let decoded_before = net.prepare(&thesis.parameters, &refs);
        let ae_before = thesis.parameters.clone();
        train(&mut thesis, &data, &config, false, &mut rng);
        assert_eq!(thesis.parameters.len(), Dims::POINTS.parameter_count());
        assert_ne!(thesis.parameters, ae_before);
        let after = ThesisCodeAe::shared(&shape.thesis_code(), thesis.frozen_seed);
        assert_eq!(after.frozen.lstm_parameters(), lstm_before.as_slice());
        // The front end still computes the same function: same decoded inputs.
        assert_eq!(after.prepare(&thesis.parameters, &refs), decoded_before);
        // A training of the thesis code cannot move its LSTM, whatever the data: the
        // decoded values are piecewise constant in the trajectory (tokens, argmax).
        let nudged: Vec<f64> = refs[0].iter().map(|v| v + 1e-9).collect();
        assert_eq!(
            after.prepare(&thesis.parameters, &[&nudged]),
            vec![decoded_before[0].clone()]
        );
    }
}
