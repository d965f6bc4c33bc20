//! Learned behaviour descriptors: the encoder networks, their input scaling and their
//! training.
//!
//! Every network implements [`Network`] over a flat `f64` parameter vector; a model file
//! names the network ([`EncoderKind`]) and its [`Shape`], so it can be rebuilt. The
//! networks see a scaled trajectory in block layout (the 50 x's, then the 50 y's) whatever
//! the task's own layout: the [`model::Scaler`] reorders.

pub mod cnn;
pub mod diagnosis;
pub mod isa;
pub mod mlp;
pub mod model;
pub mod network;
pub mod recurrent;
pub mod sequence;
pub mod thesis_code;
pub mod train;

use std::any::Any;
use std::cell::RefCell;

use rand::RngCore;
use recurrent::{Cell, Frontend, Seq2seq};
use serde::{Deserialize, Serialize};

use crate::task::SensoryShape;

/// The encoder network of a learned variant (spec section 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderKind {
    /// The convolutional autoencoder of spec section 9 (AURORA-AE).
    Ae,
    /// The MLP autoencoder 100-32-8-d / d-8-32-100 of spec section 10 (air-hockey).
    Mlp,
    /// Tokens → LSTM(H) → Dense(H→2) per step → the section-9 autoencoder, trained end to
    /// end (spec section 11; the thesis text's design, made differentiable).
    Lstm,
    /// As `lstm` with a GRU cell.
    Gru,
    /// An LSTM encoder whose final cell state is projected to the latent, and an LSTM
    /// decoder (as in AURORA-CSC and QDax).
    Seq2seq,
    /// The thesis code's pipeline, defect included: scalar token ids on a 0.075 grid →
    /// a random LSTM(128) → Dense(128→71288) → argmax decoded on the 0.0075 grid → the
    /// section-9 autoencoder. No gradient reaches the LSTM, which never learns.
    LstmThesisCode,
    /// The convolutional image autoencoder of the AURORA paper's maze (three 3 × 3
    /// convolutions of 4 maps with max-pooling, dense 64 → 32 → d, a mirrored decoder), on
    /// the task's image standardised and resized to 32 × 32 × 3 ([`cnn`]).
    Cnn,
}

impl EncoderKind {
    /// The default epoch cap E of this encoder's training (spec section 3).
    pub fn default_epochs(self) -> u64 {
        match self {
            EncoderKind::Ae | EncoderKind::Mlp => 500,
            EncoderKind::Lstm
            | EncoderKind::Gru
            | EncoderKind::Seq2seq
            | EncoderKind::LstmThesisCode
            | EncoderKind::Cnn => 100,
        }
    }

    /// The default samples per optimiser step: the thesis's 1, but 32 for the recurrent
    /// encoders, whose per-sample cost (50 steps of a 128-unit cell, forward and back)
    /// would otherwise put a thesis-budget run far beyond an hour on two cores; a batch
    /// is also what lets the cores share a step. See the README for the effect.
    /// (`lstm-thesis-code` trains only its autoencoder and keeps the thesis's 1.) `cnn`'s
    /// images cost about as much per sample as a recurrent trajectory, and it takes 32 too.
    pub fn default_batch_size(self) -> usize {
        match self {
            EncoderKind::Lstm | EncoderKind::Gru | EncoderKind::Seq2seq | EncoderKind::Cnn => 32,
            EncoderKind::Ae | EncoderKind::Mlp | EncoderKind::LstmThesisCode => 1,
        }
    }

    /// Whether the network trains recurrent layers (`lstm`, `gru`, `seq2seq`): those that
    /// `network.precision` applies to.
    pub fn trains_recurrent(self) -> bool {
        matches!(
            self,
            EncoderKind::Lstm | EncoderKind::Gru | EncoderKind::Seq2seq
        )
    }

    /// Whether the network is recurrent (spec section 11).
    pub fn is_recurrent(self) -> bool {
        !matches!(self, EncoderKind::Ae | EncoderKind::Mlp | EncoderKind::Cnn)
    }
}

/// The floating-point type the recurrent layers compute in (`network.precision`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// Double precision: bit-reproducible against every earlier build. What a model file
    /// or a configuration without the key means (see [`Shape::for_encoder`]).
    #[default]
    F64,
    /// Single precision, as TensorFlow (the thesis's) trains: the recurrent products run
    /// twice the lanes and move half the bytes. Parameters are still stored and optimised in
    /// `f64`; the autoencoder under `lstm` and `gru` stays `f64`. Deterministic like `f64`,
    /// but not the same numbers (the README's speed section has the effect on whole runs).
    /// The default of `lstm`, `gru` and `seq2seq`.
    F32,
}

/// The sizes of an encoder that are options (the `[network]` table of a run's config).
/// A network reads the ones it has.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Shape {
    /// Latent (descriptor) dimension d. The `ae` network of section 9, and the `lstm` and
    /// `gru` encoders built on it, have d = 2.
    pub latent: usize,
    /// Hidden units H of the recurrent layers.
    pub hidden: usize,
    /// Token grid step q of the `lstm` and `gru` inputs, in scaled units (0.0075: 267
    /// tokens per coordinate); also the grid `lstm-thesis-code` decodes its argmax on.
    pub quantisation: f64,
    /// Grid step of `lstm-thesis-code`'s input tokens (the thesis code's 0.075: 27 levels
    /// per coordinate, token id = x-index·27 + y-index).
    pub token_grid: f64,
    /// What the recurrent layers of `lstm`, `gru` and `seq2seq` compute in.
    pub precision: Precision,
}

impl Default for Shape {
    fn default() -> Self {
        Self {
            latent: 2,
            hidden: recurrent::HIDDEN,
            quantisation: recurrent::QUANTISATION,
            token_grid: thesis_code::TOKEN_GRID,
            precision: Precision::F64,
        }
    }
}

/// The most units [`Shape::validate`] accepts in a latent code or a recurrent layer: far
/// beyond what trains in memory, and small enough that no parameter count overflows (the
/// memory estimate, `search::memory`, refuses what does not fit).
pub const MAX_UNITS: usize = 1 << 20;

impl Shape {
    /// The default sizes for a learned variant's encoder (`None`: no encoder): `lstm`,
    /// `gru` and `seq2seq` compute in `f32`, as TensorFlow trains (about twice as fast;
    /// another run than `f64`'s, not a rounding of it), every other encoder in `f64`. A
    /// configuration written before `f32` was the default names its precision, or (written
    /// before the key existed) is read as `f64` (`Config::resolve_tables`).
    pub fn for_encoder(kind: Option<EncoderKind>) -> Self {
        let recurrent = kind.is_some_and(EncoderKind::trains_recurrent);
        Self {
            precision: if recurrent {
                Precision::F32
            } else {
                Precision::F64
            },
            ..Self::default()
        }
    }

    /// Checks the shape for `kind`, naming what to change.
    pub fn validate(&self, kind: EncoderKind) -> Result<(), String> {
        if self.latent < 1 {
            return Err("network.latent must be at least 1".into());
        }
        for (key, v) in [("latent", self.latent), ("hidden", self.hidden)] {
            if v > MAX_UNITS {
                return Err(format!(
                    "network.{key} must be at most {MAX_UNITS} (got {v})"
                ));
            }
        }
        self.check_precision(kind)?;
        let on_ae = matches!(
            kind,
            EncoderKind::Ae | EncoderKind::Lstm | EncoderKind::Gru | EncoderKind::LstmThesisCode
        );
        if on_ae && self.latent != network::LATENT {
            return Err(format!(
                "the `ae` network of spec section 9 (under `ae`, `lstm` and `gru`) has a 2-D latent (network.latent = {}); the `mlp` and `seq2seq` encoders take other dimensions",
                self.latent
            ));
        }
        match kind {
            EncoderKind::Lstm | EncoderKind::Gru => self
                .frontend(kind, 2)
                .validate()
                .map_err(|e| format!("network: {e} (network.hidden, network.quantisation)")),
            EncoderKind::Seq2seq => self
                .seq2seq(2)
                .validate()
                .map_err(|e| format!("network: {e} (network.hidden, network.latent)")),
            EncoderKind::LstmThesisCode => self.thesis_code().validate().map_err(|e| {
                format!("network: {e} (network.hidden, network.token_grid, network.quantisation)")
            }),
            EncoderKind::Ae | EncoderKind::Mlp | EncoderKind::Cnn => Ok(()),
        }
    }

    /// Refuses `f32` for an encoder without recurrent layers of its own, where it would
    /// silently do nothing.
    fn check_precision(&self, kind: EncoderKind) -> Result<(), String> {
        if self.precision == Precision::F32 && !kind.trains_recurrent() {
            return Err(format!(
                "network.precision = \"f32\" applies to the lstm, gru and seq2seq encoders, not `{}`; remove it or choose one of those",
                crate::files::enum_name(&kind)
            ));
        }
        Ok(())
    }

    /// `lstm-thesis-code`'s front end: its logits are every (x, y) pair of the decode grid
    /// but the last, as the thesis code's 71 288 = 267² − 1.
    pub(crate) fn thesis_code(&self) -> thesis_code::ThesisCode {
        let decode_levels = (2.0 / self.quantisation + 1e-9).floor() as usize + 1;
        thesis_code::ThesisCode {
            hidden: self.hidden,
            token_grid: self.token_grid,
            decode_grid: self.quantisation,
            logits: (decode_levels * decode_levels).saturating_sub(1).max(1),
        }
    }

    /// The front end of `lstm` or `gru` over steps of `channels` values.
    pub(crate) fn frontend(&self, kind: EncoderKind, channels: usize) -> Frontend {
        Frontend {
            cell: if kind == EncoderKind::Gru {
                Cell::Gru
            } else {
                Cell::Lstm
            },
            hidden: self.hidden,
            quantisation: self.quantisation,
            channels,
        }
    }

    fn seq2seq(&self, channels: usize) -> Seq2seq {
        Seq2seq {
            hidden: self.hidden,
            latent: self.latent,
            channels,
        }
    }

    /// Whether `kind` can read trajectories of `sensory`'s shape, naming what fits when it
    /// cannot. Every encoder sizes itself from the steps and channels (the section-9 network
    /// of `ae`, `lstm` and `gru` convolves a channels × steps image; see
    /// [`network::Dims`]) except `lstm-thesis-code`, whose token ids and decode grid are the
    /// thesis code's for 50 (x, y) points.
    pub fn fits(kind: EncoderKind, sensory: SensoryShape) -> Result<(), String> {
        if sensory.is_empty() {
            return Err("the task's sensory data is empty (0 steps or 0 channels)".into());
        }
        if kind == EncoderKind::Cnn
            && (sensory.image_size().is_none() || sensory.channels != cnn::CHANNELS)
        {
            return Err(format!(
                "the `cnn` encoder reads RGB images (3 channels; the maze's with observation = \"image\"); this task's sensory data is {}",
                match sensory.image_size() {
                    Some((h, w)) => format!("an image of {h} × {w} × {} channels", sensory.channels),
                    None => format!("{} steps of {} channels", sensory.steps, sensory.channels),
                }
            ));
        }
        if kind == EncoderKind::LstmThesisCode && sensory != SensoryShape::points(sensory.layout) {
            return Err(format!(
                "the `lstm-thesis-code` encoder reads the thesis code's 50 steps of (x, y); this task's sensory data has {} steps of {} channels",
                sensory.steps, sensory.channels
            ));
        }
        Ok(())
    }

    /// The network of `kind` with this shape for trajectories of `sensory`'s shape;
    /// `frozen_seed` draws `lstm-thesis-code`'s front end. [`Shape::fits`] says which shapes
    /// a kind can read.
    pub fn build(
        &self,
        kind: EncoderKind,
        frozen_seed: u64,
        sensory: SensoryShape,
    ) -> Box<dyn Network> {
        let dims = network::Dims {
            rows: sensory.channels,
            cols: sensory.steps,
        };
        match kind {
            EncoderKind::Ae => Box::new(network::Autoencoder { dims }),
            EncoderKind::Mlp => Box::new(mlp::Mlp {
                input: sensory.len(),
                latent: self.latent,
            }),
            EncoderKind::Lstm | EncoderKind::Gru => Box::new(sequence::RecurrentAe {
                frontend: self.frontend(kind, sensory.channels),
                dims,
                precision: self.precision,
            }),
            EncoderKind::Seq2seq => Box::new(sequence::Seq2seqAe {
                net: self.seq2seq(sensory.channels),
                precision: self.precision,
            }),
            EncoderKind::LstmThesisCode => Box::new(sequence::ThesisCodeAe::shared(
                &self.thesis_code(),
                frozen_seed,
            )),
            EncoderKind::Cnn => Box::new(cnn::Cnn {
                latent: self.latent,
            }),
        }
    }
}

/// Multiply-adds of one sample's passes through a network, counted from its layer sizes:
/// a dense layer [n_in, n_out] is n_in·n_out in the forward pass, as many for its kernel's
/// gradient and as many again for its input's (unless nothing needs that, as for the
/// trajectory); a convolution counts its taps that land inside the image times its input
/// and output channels; a recurrent step its input product (one addition of a kernel row
/// per one-hot token, counted as a multiply-add) and its recurrent product H·GH, and twice
/// that backward. Element-wise work (activations, cells, pooling) is not counted. What
/// `aurora bench` turns its step times into GFLOP/s with (README, speed section).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MultiplyAdds {
    pub forward: u64,
    pub backward: u64,
}

impl std::ops::Add for MultiplyAdds {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            forward: self.forward + o.forward,
            backward: self.backward + o.backward,
        }
    }
}

impl MultiplyAdds {
    /// A dense layer [n_in, n_out]; `input_gradient`: whether its input's gradient is
    /// computed.
    pub fn dense(n_in: usize, n_out: usize, input_gradient: bool) -> Self {
        let m = (n_in * n_out) as u64;
        Self {
            forward: m,
            backward: m * (1 + u64::from(input_gradient)),
        }
    }
}

/// An autoencoder over a flat parameter vector. Trajectories are scaled, in block layout
/// (channel after channel: the 50 x's, then the 50 y's, for the built-in tasks).
///
/// A network may start with a part that never trains (`lstm-thesis-code`'s frozen front
/// end): [`Network::prepare`] computes that part once per trajectory and training, and the
/// other methods take its result as `input`; for every other network `input` is the
/// trajectory itself. The reconstruction is always compared with the scaled trajectory,
/// `target`.
///
/// A network implements the two batch methods, which a batch engine (the recurrent layers)
/// computes together; the single-sample methods are the batch of one.
pub trait Network: Send + Sync {
    /// Length of the parameter vector.
    fn parameter_count(&self) -> usize;
    /// Latent dimension.
    fn latent_dim(&self) -> usize;
    /// Freshly initialised parameters.
    fn initial_parameters(&self, rng: &mut dyn RngCore) -> Vec<f64>;
    /// What the trainable part reads for each scaled trajectory (the trajectories
    /// themselves unless the network has a frozen front end).
    fn prepare(&self, _p: &[f64], trajectories: &[&[f64]]) -> Vec<Vec<f64>> {
        trajectories.iter().map(|t| t.to_vec()).collect()
    }
    /// The latent code and the reconstruction of each prepared input (each result must not
    /// depend on the others).
    fn forward_batch(&self, p: &[f64], inputs: &[&[f64]]) -> Vec<(Vec<f64>, Vec<f64>)>;
    /// The squared error of the reconstruction of each input against its target, summed
    /// over the values and the samples (in their order); adds `weight ·` its gradient with
    /// respect to the parameters to `grads`.
    fn gradient_batch(
        &self,
        p: &[f64],
        inputs: &[&[f64]],
        targets: &[&[f64]],
        weight: f64,
        grads: &mut [f64],
    ) -> f64;
    /// Multiply-adds of one sample's forward and backward passes ([`MultiplyAdds`]) for a
    /// trajectory of `input` values.
    fn multiply_adds(&self, input: usize) -> MultiplyAdds;
    /// Samples one thread takes at a time in training ([`train::train`]): each part of a
    /// batch, and its gradient, is computed on its own and the parts are added in order, so
    /// this, not the thread count, fixes the numbers. 8 unless a network says otherwise.
    fn chunk(&self) -> usize {
        8
    }
    /// [`Network::forward_batch`] of one input.
    fn forward(&self, p: &[f64], input: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut one = self.forward_batch(p, &[input]);
        one.pop().expect("one result per input")
    }
    /// The latent code alone.
    fn encode(&self, p: &[f64], input: &[f64]) -> Vec<f64> {
        self.forward(p, input).0
    }
    /// [`Network::gradient_batch`] of one sample.
    fn gradient(
        &self,
        p: &[f64],
        input: &[f64],
        target: &[f64],
        weight: f64,
        grads: &mut [f64],
    ) -> f64 {
        self.gradient_batch(p, &[input], &[target], weight, grads)
    }
}

thread_local! {
    /// This thread's spare pass buffers, at most one of each type ([`with_work`]).
    static SPARE_WORK: RefCell<Vec<Box<dyn Any>>> = const { RefCell::new(Vec::new()) };
}

/// Runs `pass` on this thread's buffers of type `W` when they `fit` (were made for the same
/// network), or on new ones from `make`, kept for the next pass: one sample's forward and
/// backward passes are tens of microseconds, and a dozen allocations were a tenth of that.
/// The buffers are taken out while `pass` runs, so a pass may use another network's (the
/// section-9 network under `lstm`), or fresh ones of its own type.
pub(crate) fn with_work<W: Any, R>(
    fit: impl Fn(&W) -> bool,
    make: impl FnOnce() -> W,
    pass: impl FnOnce(&mut W) -> R,
) -> R {
    let kept = SPARE_WORK.with(|spare| {
        let mut spare = spare.borrow_mut();
        let at = spare.iter().position(|w| w.is::<W>())?;
        Some(spare.swap_remove(at))
    });
    let mut work = match kept.map(|w| w.downcast::<W>().expect("found by its type")) {
        Some(w) if fit(&w) => w,
        _ => Box::new(make()),
    };
    let result = pass(&mut work);
    SPARE_WORK.with(|spare| spare.borrow_mut().push(work));
    result
}

/// Checks shared by the networks' tests.
#[cfg(test)]
pub(crate) mod testing {
    use super::Network;
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

    /// Initial parameters with every zero (the biases) replaced by a small random value, so
    /// that no gradient is a special case.
    pub fn perturbed(net: &dyn Network, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut p = net.initial_parameters(rng);
        for v in p.iter_mut() {
            if *v == 0.0 {
                *v = rng.random_range(-0.1..0.1);
            }
        }
        p
    }

    /// Central differences of the loss against the analytic gradient for about `sample`
    /// parameters spread over the whole vector; at least a quarter of them must have a
    /// non-zero gradient.
    pub fn check_gradient(net: &dyn Network, p: &[f64], input: &[f64], sample: usize) {
        check_gradient_against(net, p, input, input, sample);
    }

    /// [`check_gradient`] of the reconstruction's error against `target`.
    pub fn check_gradient_against(
        net: &dyn Network,
        p: &[f64],
        input: &[f64],
        target: &[f64],
        sample: usize,
    ) {
        let mut grads = vec![0.0; p.len()];
        net.gradient(p, input, target, 1.0, &mut grads);
        let loss = |p: &[f64]| super::network::squared_error(&net.forward(p, input).1, target);
        let step = (p.len() / sample).max(1);
        let mut non_zero = 0;
        for i in (0..p.len()).step_by(step) {
            let h = 1e-6;
            let (mut up, mut down) = (p.to_vec(), p.to_vec());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss(&up) - loss(&down)) / (2.0 * h);
            let tolerance = 1e-7 + 1e-5 * numeric.abs();
            assert!(
                (numeric - grads[i]).abs() < tolerance,
                "parameter {i}: analytic {} numeric {numeric}",
                grads[i]
            );
            non_zero += usize::from(grads[i] != 0.0);
        }
        assert!(non_zero > sample / 4, "only {non_zero} non-zero gradients");
    }
}
