//! The MLP autoencoder of the air-hockey task (spec section 10): 100-32-8-d encoder and
//! d-8-32-100 decoder, ReLU on the hidden layers, the latent code and the reconstruction
//! linear. Dense kernels are `[in, out]`, initialised uniform in ±√(1/(in + out)), biases 0
//! (the rule of section 9).

use rand::{Rng, RngCore};

use super::network::{dense, dense_backward};
use super::TracedNetwork;

/// Widths of the encoder's layers before the latent; the decoder mirrors them.
const HIDDEN: [usize; 2] = [32, 8];

/// The MLP autoencoder of trajectories of `input` values (100 for the built-in tasks, any
/// size for a caller's task) with latent dimension `latent`.
#[derive(Clone, Copy, Debug)]
pub struct Mlp {
    pub input: usize,
    pub latent: usize,
}

impl Mlp {
    /// (inputs, outputs, ReLU?) of the six dense layers.
    fn layers(&self) -> [(usize, usize, bool); 6] {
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

    /// Every layer's activations, the input first.
    fn activations(&self, p: &[f64], input: &[f64]) -> Vec<Vec<f64>> {
        let mut acts = vec![input.to_vec()];
        let mut at = 0;
        for (n_in, n_out, relu) in self.layers() {
            let (k, rest) = p[at..].split_at(n_in * n_out);
            let mut y = dense(acts.last().expect("the input"), k, &rest[..n_out]);
            if relu {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            acts.push(y);
            at += n_in * n_out + n_out;
        }
        acts
    }
}

impl TracedNetwork for Mlp {
    /// Every layer's activations, the input first.
    type Trace = Vec<Vec<f64>>;

    fn parameter_count(&self) -> usize {
        self.layers().iter().map(|(i, o, _)| i * o + o).sum()
    }

    fn latent_dim(&self) -> usize {
        self.latent
    }

    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        let mut p = Vec::with_capacity(TracedNetwork::parameter_count(self));
        for (n_in, n_out, _) in self.layers() {
            let bound = (1.0 / (n_in + n_out) as f64).sqrt();
            p.extend((0..n_in * n_out).map(|_| rng.random_range(-bound..bound)));
            p.extend(std::iter::repeat_n(0.0, n_out));
        }
        p
    }

    fn trace(&self, p: &[f64], input: &[f64]) -> Vec<Vec<f64>> {
        self.activations(p, input)
    }

    fn latent<'t>(&self, acts: &'t Vec<Vec<f64>>) -> &'t [f64] {
        &acts[3]
    }

    fn output<'t>(&self, acts: &'t Vec<Vec<f64>>) -> &'t [f64] {
        &acts[6]
    }

    fn backward(
        &self,
        p: &[f64],
        acts: &Vec<Vec<f64>>,
        d_output: &[f64],
        grads: &mut [f64],
        d_input: Option<&mut [f64]>,
    ) {
        let mut d = d_output.to_vec();
        let layers = self.layers();
        let mut end = p.len();
        for (l, &(n_in, n_out, relu)) in layers.iter().enumerate().rev() {
            if relu {
                // ReLU passes the gradient where its output was positive.
                for (dv, &y) in d.iter_mut().zip(&acts[l + 1]) {
                    if y <= 0.0 {
                        *dv = 0.0;
                    }
                }
            }
            let start = end - n_in * n_out - n_out;
            let (dk, db) = grads[start..end].split_at_mut(n_in * n_out);
            let mut dx = vec![0.0; n_in];
            let wants_dx = l > 0 || d_input.is_some();
            dense_backward(
                &acts[l],
                &p[start..start + n_in * n_out],
                &d,
                wants_dx.then_some(dx.as_mut_slice()),
                dk,
                db,
            );
            d = dx;
            end = start;
        }
        if let Some(d_input) = d_input {
            d_input.copy_from_slice(&d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Mlp;
    use crate::encoder::Network;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for input in [100, 21] {
            let net = Mlp { input, latent: 3 };
            let p = crate::encoder::testing::perturbed(&net, &mut rng);
            let input: Vec<f64> = (0..input).map(|_| rng.random_range(-1.0..1.0)).collect();
            crate::encoder::testing::check_gradient(&net, &p, &input, 200);
        }
    }
}
