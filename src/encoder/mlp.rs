//! The MLP autoencoder of the air-hockey task (spec section 10): 100-32-8-d encoder and
//! d-8-32-100 decoder, ReLU on the hidden layers, the latent code and the reconstruction
//! linear. Dense kernels are `[in, out]`, initialised uniform in ±√(1/(in + out)), biases 0
//! (the rule of section 9).

use rand::{Rng, RngCore};

use super::isa::Isa;
use super::network::{dense_backward, dense_into, squared_error};
use super::{MultiplyAdds, Network};

/// Widths of the encoder's layers before the latent; the decoder mirrors them.
const HIDDEN: [usize; 2] = [32, 8];
/// Dense layers.
const LAYERS: usize = 6;

/// The MLP autoencoder of trajectories of `input` values (100 for the built-in tasks, any
/// size for a caller's task) with latent dimension `latent`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mlp {
    pub input: usize,
    pub latent: usize,
}

impl Mlp {
    /// The built-in tasks' network: 100 values, a 2-d latent.
    const POINTS: Mlp = Mlp {
        input: 100,
        latent: 2,
    };

    /// (inputs, outputs, ReLU?) of the six dense layers.
    fn layers(&self) -> [(usize, usize, bool); LAYERS] {
        let [a, b] = HIDDEN;
        let d = self.latent;
        [
            (self.input, a, true),
            (a, b, true),
            (b, d, false),
            (d, b, true),
            (b, a, true),
            (a, self.input, false),
        ]
    }

    /// Where each layer's kernel starts in the flat parameter vector, and the end.
    fn offsets(&self) -> [usize; LAYERS + 1] {
        let mut at = [0; LAYERS + 1];
        for (l, (n_in, n_out, _)) in self.layers().into_iter().enumerate() {
            at[l + 1] = at[l] + n_in * n_out + n_out;
        }
        at
    }
}

/// One sample's activations and gradients: a thread's buffers, kept from one sample to
/// the next so that no pass allocates.
#[derive(Clone, Debug)]
struct Work {
    net: Mlp,
    /// Each layer's output.
    acts: [Vec<f64>; LAYERS],
    /// The gradients of a layer's output and of its input.
    d: [Vec<f64>; 2],
}

impl Work {
    fn new(net: Mlp) -> Self {
        let widest = net.layers().iter().map(|l| l.0.max(l.1)).max().unwrap_or(0);
        Self {
            net,
            acts: net.layers().map(|(_, n_out, _)| vec![0.0; n_out]),
            d: [vec![0.0; widest], vec![0.0; widest]],
        }
    }
}

/// Runs `pass` on this thread's [`Work`] for `net`.
fn with_work<R>(net: Mlp, pass: impl FnOnce(&mut Work) -> R) -> R {
    super::with_work(|w: &Work| w.net == net, || Work::new(net), pass)
}

/// The forward pass of one input into `w.acts`; `layers` of them (all six, or the
/// encoder's three).
#[inline(always)]
fn forward_into(net: Mlp, p: &[f64], input: &[f64], w: &mut Work, layers: usize) {
    let at = net.offsets();
    for (l, (n_in, n_out, relu)) in net.layers().into_iter().enumerate().take(layers) {
        let (k, b) = p[at[l]..at[l + 1]].split_at(n_in * n_out);
        let (done, rest) = w.acts.split_at_mut(l);
        let x = if l == 0 { input } else { &done[l - 1] };
        let y = &mut rest[0];
        dense_into(x, k, b, y);
        if relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
}

/// The squared error of one sample against `target`: the forward pass, then the backward
/// pass, which adds `weight ·` the parameter gradient into `grads`.
#[inline(always)]
fn gradient_pass(
    net: Mlp,
    p: &[f64],
    [input, target]: [&[f64]; 2],
    weight: f64,
    w: &mut Work,
    grads: &mut [f64],
) -> f64 {
    forward_into(net, p, input, w, LAYERS);
    let at = net.offsets();
    let layers = net.layers();
    let [d, dx] = &mut w.d;
    let n = net.input;
    for ((g, o), t) in d[..n].iter_mut().zip(&w.acts[LAYERS - 1]).zip(target) {
        *g = 2.0 * weight * (o - t);
    }
    for (l, &(n_in, n_out, relu)) in layers.iter().enumerate().rev() {
        let d_out = &mut d[..n_out];
        if relu {
            // ReLU passes the gradient where its output was positive.
            for (dv, &y) in d_out.iter_mut().zip(&w.acts[l]) {
                if y <= 0.0 {
                    *dv = 0.0;
                }
            }
        }
        let (dk, db) = grads[at[l]..at[l + 1]].split_at_mut(n_in * n_out);
        let k = &p[at[l]..at[l] + n_in * n_out];
        if l == 0 {
            // The trajectory is data: no gradient for it.
            dense_backward(input, k, d_out, None, dk, db);
        } else {
            let d_in = &mut dx[..n_in];
            d_in.fill(0.0);
            dense_backward(&w.acts[l - 1], k, d_out, Some(d_in), dk, db);
            std::mem::swap(d, dx);
        }
    }
    squared_error(&w.acts[LAYERS - 1], target)
}

/// The passes of one sample, compiled for the built-in tasks' network (100 values, a 2-d
/// latent) as constants, with and without AVX2, and for any size
/// ([`crate::encoder::isa::shaped`]).
mod shaped {
    use super::{forward_into, gradient_pass, Mlp, Work};
    use crate::encoder::isa::shaped;

    shaped! {
        Mlp = Mlp::POINTS;
        /// [`gradient_pass`] of one sample.
        fn gradient(
            p: &[f64],
            sample: [&[f64]; 2],
            weight: f64,
            w: &mut Work,
            grads: &mut [f64]
        ) -> f64 = gradient_pass
    }
    shaped! {
        Mlp = Mlp::POINTS;
        /// The first `layers` layers of one input into `w`.
        fn forward(p: &[f64], input: &[f64], w: &mut Work, layers: usize) -> () = forward_into
    }
}

impl Network for Mlp {
    fn parameter_count(&self) -> usize {
        self.offsets()[LAYERS]
    }

    fn latent_dim(&self) -> usize {
        self.latent
    }

    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.parameter_count());
        for (n_in, n_out, _) in self.layers() {
            let bound = (1.0 / (n_in + n_out) as f64).sqrt();
            p.extend((0..n_in * n_out).map(|_| rng.random_range(-bound..bound)));
            p.extend(std::iter::repeat_n(0.0, n_out));
        }
        p
    }

    /// Every layer's input gradient is computed but the first's.
    fn multiply_adds(&self, _input: usize) -> MultiplyAdds {
        self.layers()
            .iter()
            .enumerate()
            .map(|(l, &(n_in, n_out, _))| MultiplyAdds::dense(n_in, n_out, l > 0))
            .fold(MultiplyAdds::default(), |a, b| a + b)
    }

    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)> {
        with_work(*self, |w| {
            inputs
                .iter()
                .map(|x| {
                    shaped::forward(Isa::best(), *self, p, x, w, LAYERS);
                    (w.acts[2].clone(), w.acts[LAYERS - 1].clone())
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
        with_work(*self, |w| {
            inputs
                .iter()
                .zip(targets)
                .map(|(x, t)| shaped::gradient(Isa::best(), *self, p, [x, t], weight, w, grads))
                .sum()
        })
    }

    /// The encoder's three layers.
    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        with_work(*self, |w| {
            shaped::forward(Isa::best(), *self, p, input, w, 3);
            w.acts[2].clone()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::Mlp;
    use crate::encoder::Network;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_compiled_path_gives_the_same_bits() {
        // As the section-9 network's test: each instruction set's constant-shape passes
        // against the passes sized at run time.
        use super::{gradient_pass, shaped, Work, LAYERS};
        use crate::encoder::isa::Isa;
        let net = Mlp::POINTS;
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let p = crate::encoder::testing::perturbed(&net, &mut rng);
        let x: Vec<f64> = (0..100).map(|_| rng.random_range(-1.0..1.0)).collect();
        let run = |isa: Option<Isa>| {
            let mut w = Work::new(net);
            let mut grads = vec![0.0; p.len()];
            let loss = match isa {
                Some(isa) => shaped::gradient(isa, net, &p, [&x, &x], 0.3, &mut w, &mut grads),
                None => gradient_pass(
                    std::hint::black_box(net),
                    &p,
                    [&x, &x],
                    0.3,
                    &mut w,
                    &mut grads,
                ),
            };
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            (loss.to_bits(), bits(&grads), bits(&w.acts[LAYERS - 1]))
        };
        let sized = run(None);
        for isa in Isa::available() {
            assert_eq!(run(Some(isa)), sized, "{isa:?}");
        }
    }

    #[test]
    fn parameter_count_by_hand() {
        // 100·32+32, 32·8+8, 8·3+3, 3·8+8, 8·32+32, 32·100+100.
        let by_hand = 3232 + 264 + 27 + 32 + 288 + 3300;
        assert_eq!(
            Mlp {
                input: 100,
                latent: 3
            }
            .parameter_count(),
            by_hand
        );
        // 75 inputs (25 steps of 3 channels): 75·32+32 and 32·75+75 at the ends.
        let other = 2432 + 264 + 27 + 32 + 288 + 2475;
        let net = Mlp {
            input: 75,
            latent: 3,
        };
        assert_eq!(net.parameter_count(), other);
    }

    #[test]
    fn a_hand_set_network_computes_relu_layers() {
        // Every kernel 0 except identity-like paths: then the output is the output bias
        // and the latent is the latent bias.
        let net = Mlp {
            input: 100,
            latent: 2,
        };
        let mut p = vec![0.0; net.parameter_count()];
        let latent_bias = 3232 + 264 + 16;
        p[latent_bias] = 0.7;
        p[latent_bias + 1] = -0.4;
        let out_bias = net.parameter_count() - 100;
        p[out_bias + 5] = 2.0;
        let (z, y) = net.forward(&p, &[1.0; 100]);
        assert_eq!(z, vec![0.7, -0.4]);
        assert_eq!(y[5], 2.0);
        assert_eq!(y.iter().filter(|v| **v != 0.0).count(), 1);
    }

    #[test]
    fn gradients_match_finite_differences() {
        // The built-in tasks' network (its own compiled passes) and two others.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for (input, latent) in [(100, 2), (100, 3), (21, 3)] {
            let net = Mlp { input, latent };
            let p = crate::encoder::testing::perturbed(&net, &mut rng);
            let input: Vec<f64> = (0..input).map(|_| rng.random_range(-1.0..1.0)).collect();
            crate::encoder::testing::check_gradient(&net, &p, &input, 200);
        }
    }
}
