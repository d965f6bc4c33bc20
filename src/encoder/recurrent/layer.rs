//! One recurrent layer: [`Layer`], its inputs ([`Input`]), states ([`State`]), the gradients
//! it returns ([`InputGradients`]) and its forward pass's [`Trace`]; the passes run on the
//! best instruction set the CPU has.

use crate::encoder::isa::{Isa, Kind};
use crate::encoder::MultiplyAdds;

use super::buffers::recycle;
use super::kernels::Portable;
use super::products::add_row_dots;
use super::recurrence::{backward_pass, forward_pass};
use super::{split, Cell, Real};

/// The inputs of a whole sequence, or of a batch of B sequences of T steps one after
/// another (sample b's step t is row b·T + t).
#[derive(Clone, Debug, PartialEq)]
pub enum Input<T> {
    /// Row r's input is `values[r·I..(r + 1)·I]`.
    Dense(Vec<T>),
    /// Row r's input is one-hot (a sum of one-hots) at the indices
    /// `active[r·per_step..(r + 1)·per_step]`: its product with the input kernel is the sum
    /// of those rows, an embedding lookup.
    OneHot { active: Vec<usize>, per_step: usize },
}

/// A recurrent state: h, and the LSTM's cell state c (empty for a GRU); for a batch, the B
/// samples' states one after another ([B, H] each).
#[derive(Clone, Debug, PartialEq)]
pub struct State<T> {
    pub h: Vec<T>,
    pub c: Vec<T>,
}

/// What a layer's backward pass returns besides its parameter gradients.
#[derive(Clone, Debug, PartialEq)]
pub struct InputGradients<T> {
    /// dL/d(input), laid out like [`Input::Dense`]; empty for one-hot inputs.
    pub inputs: Vec<T>,
    /// dL/d(initial state) (`c` empty for a GRU), laid out like [`State`].
    pub initial: State<T>,
}

/// One recurrent layer: its cell, input width I and hidden size H. Its parameters are the
/// input kernel [I, G·H], the recurrent kernel [H, G·H] and the bias [G·H] (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layer {
    pub cell: Cell,
    pub input: usize,
    pub hidden: usize,
}

/// Everything a layer's backward pass needs from its forward pass over a batch, allocated
/// once for the whole batch, sample by sample.
#[derive(Clone, Debug)]
pub struct Trace<T: Real> {
    pub(super) input: Input<T>,
    pub(super) cell: Cell,
    pub(super) batch: usize,
    pub(super) steps: usize,
    pub(super) hidden: usize,
    /// h_0 (the initial state), h_1, …, h_T of every sample: [B, T + 1, H].
    pub(super) h: Vec<T>,
    /// The LSTM's c_0, …, c_T: [B, T + 1, H]; empty for a GRU.
    pub(super) c: Vec<T>,
    /// Every step's gate activations (after σ or tanh): [B, T, G·H].
    pub(super) gates: Vec<T>,
    /// LSTM: tanh(c_t); GRU: r_t⊙h_{t−1}. [B, T, H].
    pub(super) aux: Vec<T>,
}

impl<T: Real> Trace<T> {
    /// G·H.
    pub(super) fn width(&self) -> usize {
        self.cell.gates() * self.hidden
    }

    /// The sample strides of `h` and `c`, `gates` and `aux`.
    pub(super) fn strides(&self) -> [usize; 3] {
        let n = self.steps * self.hidden;
        [n + self.hidden, self.steps * self.width(), n]
    }

    /// Number of sequences B.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Number of steps T of each.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Sample b's state sequence h_0, …, h_T.
    fn states(&self, b: usize) -> &[T] {
        &self.h[b * (self.steps + 1) * self.hidden..][..(self.steps + 1) * self.hidden]
    }

    /// Sample b's outputs h_1, …, h_T: [T, H].
    pub fn hidden_states(&self, b: usize) -> &[T] {
        &self.states(b)[self.hidden..]
    }

    /// Sample b's final h_T (its initial state when there are no steps).
    pub fn final_h(&self, b: usize) -> &[T] {
        &self.states(b)[self.steps * self.hidden..]
    }

    /// Sample b's final cell state c_T (LSTM); empty for a GRU.
    pub fn final_c(&self, b: usize) -> &[T] {
        if self.c.is_empty() {
            return &[];
        }
        let (n, hn) = (self.steps + 1, self.hidden);
        &self.c[(b * n + self.steps) * hn..][..hn]
    }
}

impl<T: Real> Drop for Trace<T> {
    fn drop(&mut self) {
        for v in [&mut self.h, &mut self.c, &mut self.gates, &mut self.aux] {
            recycle(std::mem::take(v));
        }
    }
}

impl Layer {
    /// Multiply-adds of one sample of `steps` steps ([`MultiplyAdds`]): per step the input
    /// product (`inputs` values, or one-hot tokens, each one kernel row of G·H) and the
    /// recurrent one (H·G·H); backward the kernels' gradients as many again, the state's
    /// another H·G·H, and the inputs' another input product if `input_gradient`.
    pub fn multiply_adds(&self, steps: usize, inputs: usize, input_gradient: bool) -> MultiplyAdds {
        let per_step = |n: usize| (steps * n * self.width()) as u64;
        let (input, recurrent) = (per_step(inputs), per_step(self.hidden));
        MultiplyAdds {
            forward: input + recurrent,
            backward: input * (1 + u64::from(input_gradient)) + 2 * recurrent,
        }
    }

    /// G·H: the width of the fused kernels.
    pub(super) fn width(&self) -> usize {
        self.cell.gates() * self.hidden
    }

    /// (I + H + 1)·G·H.
    pub fn parameter_count(&self) -> usize {
        (self.input + self.hidden + 1) * self.width()
    }

    /// The layer's tensors, named `{prefix}_kernel`, `{prefix}_recurrent_kernel` and
    /// `{prefix}_bias`.
    pub(super) fn shapes(&self, prefix: &str) -> Vec<(String, Vec<usize>)> {
        let (i, h, w) = (self.input, self.hidden, self.width());
        vec![
            (format!("{prefix}_kernel"), vec![i, w]),
            (format!("{prefix}_recurrent_kernel"), vec![h, w]),
            (format!("{prefix}_bias"), vec![w]),
        ]
    }

    pub(super) fn sizes(&self) -> [usize; 3] {
        let w = self.width();
        [self.input * w, self.hidden * w, w]
    }

    /// Rows (steps of all sequences) of an input.
    pub(super) fn rows<T: Real>(&self, input: &Input<T>) -> usize {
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

    /// Runs the layer over one sequence from `initial` (zero when `None`): the batch of one.
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        input: Input<T>,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        self.forward_batch(p, input, 1, initial)
    }

    /// Runs the layer over `batch` sequences of equal length (`input` holds them one after
    /// another), each from its initial state in `initial` (zero when `None`). Panics when
    /// `p`, the input or the states do not fit the layer's shape and the batch, or a
    /// one-hot index is ≥ I.
    pub fn forward_batch<T: Real>(
        &self,
        p: &[T],
        input: Input<T>,
        batch: usize,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        self.forward_on(Isa::best(), p, input, batch, initial)
    }

    fn forward_on<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        input: Input<T>,
        batch: usize,
        initial: Option<&State<T>>,
    ) -> Trace<T> {
        match isa.kind() {
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512(proof) => forward_pass(proof, self, p, input, batch, initial),
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2(proof) => forward_pass(proof, self, p, input, batch, initial),
            #[cfg(not(target_arch = "x86_64"))]
            Kind::Avx512(_) | Kind::Avx2(_) => unreachable!("detected only on x86-64"),
            Kind::Portable => forward_pass(Portable, self, p, input, batch, initial),
        }
    }

    /// Backward through time over a batch: given dL/dh_t for every sample and step (`d_h`,
    /// [B, T, H]) and optionally dL/d(final states) (laid out like [`State`]; `c` unused by
    /// a GRU), ADDS the parameter gradients, summed over the batch, into `grads` (laid out
    /// like `p`) and returns the gradients of the dense inputs and of the initial states.
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> InputGradients<T> {
        self.backward_on(Isa::best(), p, tr, d_h, d_final, grads)
    }

    fn backward_on<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> InputGradients<T> {
        let (initial, das) = self.parameter_gradients(isa, p, tr, d_h, d_final, grads);
        let mut inputs = Vec::new();
        if let Input::Dense(x) = &tr.input {
            let (w, gw) = (split(p, self.sizes())[0], self.width());
            inputs = vec![T::ZERO; x.len()];
            for (dx, da) in inputs
                .chunks_exact_mut(self.input)
                .zip(das.chunks_exact(gw))
            {
                add_row_dots(dx, w, gw, da);
            }
        }
        recycle(das);
        InputGradients { inputs, initial }
    }

    /// [`Layer::backward`] without the dense inputs' gradients; also returns every step's
    /// dL/d(pre-activations), [B, T, G·H].
    pub(super) fn parameter_gradients<T: Real>(
        &self,
        isa: Isa,
        p: &[T],
        tr: &Trace<T>,
        d_h: &[T],
        d_final: Option<&State<T>>,
        grads: &mut [T],
    ) -> (State<T>, Vec<T>) {
        match isa.kind() {
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512(proof) => backward_pass(proof, self, p, tr, d_h, d_final, grads),
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2(proof) => backward_pass(proof, self, p, tr, d_h, d_final, grads),
            #[cfg(not(target_arch = "x86_64"))]
            Kind::Avx512(_) | Kind::Avx2(_) => unreachable!("detected only on x86-64"),
            Kind::Portable => backward_pass(Portable, self, p, tr, d_h, d_final, grads),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::encoder::recurrent::testing::{check_gradient, uniform, weighted};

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
        assert!(
            (tr.final_c(0)[0] - ln2).abs() < 1e-14,
            "{:?}",
            tr.final_c(0)
        );
        assert!(
            (tr.final_h(0)[0] - 0.3).abs() < 1e-14,
            "{:?}",
            tr.final_h(0)
        );
        assert_eq!(tr.hidden_states(0), tr.final_h(0));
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
            (tr.final_h(0)[0] - 0.575).abs() < 1e-14,
            "{:?}",
            tr.final_h(0)
        );
        assert!(tr.final_c(0).is_empty());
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
            let last = [tr.final_h(0), tr.final_c(0)].concat();
            weighted(&w, tr.hidden_states(0)) + weighted(&w_final, &last)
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
            for (a, b) in sparse.hidden_states(0).iter().zip(full.hidden_states(0)) {
                assert!((a - b).abs() < 1e-14, "{cell:?}: {a} vs {b}");
            }
            let w = uniform(&mut rng, 5 * 3, 1.0);
            let mut grads = vec![0.0; p.len()];
            let d = layer.backward(&p, &sparse, &w, None, &mut grads);
            assert!(d.inputs.is_empty());
            let loss = |p: &[f64]| {
                weighted(
                    &w,
                    layer.forward(p, one_hot(&active), None).hidden_states(0),
                )
            };
            check_gradient(&format!("{cell:?} one-hot"), loss, &p, &grads, 0..p.len());
        }
    }

    /// A layer over a batch of dense sequences from given initial states, and the same
    /// samples one by one: states, parameter, input and initial-state gradients.
    #[test]
    fn layer_batches_with_initial_states_equal_single_samples() {
        for cell in [Cell::Lstm, Cell::Gru] {
            let mut rng = ChaCha8Rng::seed_from_u64(40);
            let (input, hidden, steps, batch) = (5, 6, 4, 3);
            let layer = Layer {
                cell,
                input,
                hidden,
            };
            let lstm = cell == Cell::Lstm;
            let p = uniform(&mut rng, layer.parameter_count(), 0.5);
            let x = uniform(&mut rng, batch * steps * input, 1.0);
            let state = |rng: &mut ChaCha8Rng, n: usize| State {
                h: uniform(rng, n * hidden, 0.5),
                c: if lstm {
                    uniform(rng, n * hidden, 0.5)
                } else {
                    Vec::new()
                },
            };
            let initial = state(&mut rng, batch);
            let d_final = state(&mut rng, batch);
            let d_h = uniform(&mut rng, batch * steps * hidden, 1.0);
            let tr = layer.forward_batch(&p, Input::Dense(x.clone()), batch, Some(&initial));
            let mut grads = vec![0.0; p.len()];
            let d = layer.backward(&p, &tr, &d_h, Some(&d_final), &mut grads);
            let mut one_by_one = vec![0.0; p.len()];
            let part =
                |v: &[f64], s: usize, n: usize| v.get(s * n..(s + 1) * n).unwrap_or(&[]).to_vec();
            for s in 0..batch {
                let pick = |st: &State<f64>| State {
                    h: part(&st.h, s, hidden),
                    c: part(&st.c, s, hidden),
                };
                let xs = Input::Dense(part(&x, s, steps * input));
                let single = layer.forward(&p, xs, Some(&pick(&initial)));
                assert_eq!(tr.hidden_states(s), single.hidden_states(0), "{cell:?} {s}");
                assert_eq!(tr.final_h(s), single.final_h(0));
                assert_eq!(tr.final_c(s), single.final_c(0));
                let d_h = part(&d_h, s, steps * hidden);
                let ds = layer.backward(&p, &single, &d_h, Some(&pick(&d_final)), &mut one_by_one);
                assert_eq!(part(&d.inputs, s, steps * input), ds.inputs, "{cell:?} {s}");
                assert_eq!(pick(&d.initial), ds.initial, "{cell:?} {s}");
            }
            assert_eq!(grads, one_by_one, "{cell:?}: gradients");
        }
    }

    /// Every compiled version of the heavy loops gives the same bits as the build target's.
    #[test]
    fn instruction_sets_agree_bit_for_bit() {
        for (cell, dense) in [(Cell::Lstm, false), (Cell::Gru, false), (Cell::Lstm, true)] {
            let mut rng = ChaCha8Rng::seed_from_u64(50);
            let (hidden, steps, batch) = (40, 6, 5);
            let layer = Layer {
                cell,
                input: 9,
                hidden,
            };
            let p = uniform(&mut rng, layer.parameter_count(), 0.3);
            let input = if dense {
                Input::Dense(uniform(&mut rng, batch * steps * 9, 1.0))
            } else {
                let active = (0..batch * steps * 2)
                    .map(|_| rng.random_range(0..9))
                    .collect();
                Input::OneHot {
                    active,
                    per_step: 2,
                }
            };
            let d_h = uniform(&mut rng, batch * steps * hidden, 1.0);
            let run = |isa: Isa| {
                let tr = layer.forward_on(isa, &p, input.clone(), batch, None);
                let mut grads = vec![0.0; p.len()];
                let d = layer.backward_on(isa, &p, &tr, &d_h, None, &mut grads);
                (tr.h.clone(), grads, d)
            };
            let portable = run(Isa::portable());
            for isa in Isa::available() {
                assert!(run(isa) == portable, "{cell:?}, dense {dense}: {isa:?}");
            }
        }
    }
}
