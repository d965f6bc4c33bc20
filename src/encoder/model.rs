//! A trained encoder as the search uses it: network parameters plus the input scaler fitted
//! on its training data (spec section 2), saved together as a model file.

use std::path::Path;

use anyhow::{Context, Result};
use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::{cnn, EncoderKind, Network, Shape};
use crate::files::{atomic_write, enum_name, format_f64};
use crate::task::{Layout, SensoryShape, STEPS};
use crate::UsageError;

/// Min-max scaling to [-1, 1] with one range per channel (for the built-in tasks one for
/// all the x's and one for all the y's), fitted once per training and kept until the next
/// (spec section 2). It also reorders a trajectory from the task's layout into the block
/// layout the networks read (channel after channel). The `cnn` encoder's scaler
/// standardises and resizes the image instead ([`Standardised`]); the ranges are fitted
/// all the same.
///
/// A model file (JSON) leaves out what an earlier version did not write (`ScalerFile`);
/// a checkpoint (`postcard`, which reads fields by position) holds every field
/// (`ScalerState`).
#[derive(Clone, Debug, PartialEq)]
pub struct Scaler {
    /// Each channel's minimum.
    pub min: Vec<f64>,
    /// Each channel's maximum.
    pub max: Vec<f64>,
    /// The layout of the raw trajectories (absent in files of earlier versions: blocks).
    pub layout: Layout,
    /// Steps per trajectory (absent in files of earlier versions: 50).
    pub steps: usize,
    /// The `cnn` encoder's standardisation (absent for every other encoder, and in files
    /// of earlier versions).
    pub standardised: Option<Standardised>,
}

fn default_steps() -> usize {
    STEPS
}

/// [`Scaler`] in a model file: fields of earlier versions' files optional, and no
/// standardisation written for the encoders that have none, so their files are as before.
#[derive(Serialize, Deserialize)]
struct ScalerFile {
    min: Vec<f64>,
    max: Vec<f64>,
    #[serde(default)]
    layout: Layout,
    #[serde(default = "default_steps")]
    steps: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    standardised: Option<Standardised>,
}

/// [`Scaler`] in a checkpoint: every field, in order.
#[derive(Serialize, Deserialize)]
struct ScalerState {
    min: Vec<f64>,
    max: Vec<f64>,
    layout: Layout,
    steps: usize,
    standardised: Option<Standardised>,
}

impl Serialize for Scaler {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let Scaler {
            min,
            max,
            layout,
            steps,
            standardised,
        } = self.clone();
        if serializer.is_human_readable() {
            let file = ScalerFile {
                min,
                max,
                layout,
                steps,
                standardised,
            };
            file.serialize(serializer)
        } else {
            let state = ScalerState {
                min,
                max,
                layout,
                steps,
                standardised,
            };
            state.serialize(serializer)
        }
    }
}

impl<'de> Deserialize<'de> for Scaler {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        Ok(if deserializer.is_human_readable() {
            let f = ScalerFile::deserialize(deserializer)?;
            Scaler {
                min: f.min,
                max: f.max,
                layout: f.layout,
                steps: f.steps,
                standardised: f.standardised,
            }
        } else {
            let s = ScalerState::deserialize(deserializer)?;
            Scaler {
                min: s.min,
                max: s.max,
                layout: s.layout,
                steps: s.steps,
                standardised: s.standardised,
            }
        })
    }
}

/// The `cnn` encoder's input (`docs/spec/maze-spec.md` section 4, the AURORA code's
/// preprocessor and loader): each value of the image standardised by its own mean and
/// population standard deviation over the training data, (v − μ)/(σ + 0.001), then each
/// channel resized to [`cnn::SIDE`] × [`cnn::SIDE`] bilinearly as PyTorch's
/// `upsample_bilinear2d` does without aligned corners or antialiasing ([`resize`]).
/// Fitted at each training, with the ranges. (The AURORA code leaves a dataset of one row
/// unscaled; a training here has at least the initial population.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardised {
    /// Each value's mean, in block layout (channel after channel).
    pub mean: Vec<f64>,
    /// Each value's population standard deviation, in the same order.
    pub deviation: Vec<f64>,
}

/// The AURORA code's guard against a constant value: (v − μ)/(σ + 0.001).
const DEVIATION_GUARD: f64 = 0.001;

/// Bilinear resizing of an `h_in` × `w_in` plane (row after row) to `h_out` × `w_out`, as
/// PyTorch's `upsample_bilinear2d` with `align_corners = false` and no antialiasing: output
/// row r reads input row position max((r + ½)·h_in/h_out − ½, 0) between its floor i₀ and
/// min(i₀ + 1, h_in − 1), weighted by the distance, and the columns alike.
pub fn resize(plane: &[f64], [h_in, w_in]: [usize; 2], [h_out, w_out]: [usize; 2]) -> Vec<f64> {
    // (lower index, upper index, weight of the upper) of each output index.
    let taps = |n_in: usize, n_out: usize| -> Vec<(usize, usize, f64)> {
        let scale = n_in as f64 / n_out as f64;
        (0..n_out)
            .map(|d| {
                let src = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (src as usize).min(n_in - 1);
                (i0, (i0 + 1).min(n_in - 1), src - i0 as f64)
            })
            .collect()
    };
    let (rows, cols) = (taps(h_in, h_out), taps(w_in, w_out));
    let at = |i: usize, j: usize| plane[i * w_in + j];
    let mut out = Vec::with_capacity(h_out * w_out);
    for &(r0, r1, lr) in &rows {
        for &(c0, c1, lc) in &cols {
            let top = (1.0 - lc) * at(r0, c0) + lc * at(r0, c1);
            let bottom = (1.0 - lc) * at(r1, c0) + lc * at(r1, c1);
            out.push((1.0 - lr) * top + lr * bottom);
        }
    }
    out
}

impl Scaler {
    /// The scaler `kind` reads its input through, fitted on `data` (trajectories of
    /// `shape`): [`Standardised`] for `cnn`, the ranges alone for every other encoder.
    pub fn fit_for<'a>(
        kind: EncoderKind,
        shape: SensoryShape,
        data: impl IntoIterator<Item = &'a [f64]>,
    ) -> Self {
        Self::fit_standardised(shape, data, kind == EncoderKind::Cnn)
    }

    /// The same kind of scaler fitted again, on `data`.
    pub fn refit<'a>(&self, data: impl IntoIterator<Item = &'a [f64]>) -> Self {
        Self::fit_standardised(self.shape(), data, self.standardised.is_some())
    }

    /// The ranges, and with `standardise` each value's [`Standardised`] statistics.
    fn fit_standardised<'a>(
        shape: SensoryShape,
        data: impl IntoIterator<Item = &'a [f64]>,
        standardise: bool,
    ) -> Self {
        let data: Vec<&[f64]> = data.into_iter().collect();
        let mut s = Self::fit(shape, data.iter().copied());
        if standardise {
            s.standardised = Some(Standardised::fit(shape, &data));
        }
        s
    }

    /// Fits the channels' ranges on a dataset of trajectories of `shape`.
    pub fn fit<'a>(shape: SensoryShape, data: impl IntoIterator<Item = &'a [f64]>) -> Self {
        let mut s = Self {
            min: vec![f64::INFINITY; shape.channels],
            max: vec![f64::NEG_INFINITY; shape.channels],
            layout: shape.layout,
            steps: shape.steps,
            standardised: None,
        };
        for t in data {
            for c in 0..shape.channels {
                for step in 0..shape.steps {
                    let v = t[shape.index(step, c)];
                    s.min[c] = s.min[c].min(v);
                    s.max[c] = s.max[c].max(v);
                }
            }
        }
        s
    }

    /// The shape of the trajectories it scales.
    pub fn shape(&self) -> SensoryShape {
        SensoryShape {
            steps: self.steps,
            channels: self.min.len(),
            layout: self.layout,
        }
    }

    /// `2·(d − min)/(max − min) − 1` in block layout; a channel whose range is empty
    /// scales to 0. With [`Standardised`], the standardised image resized to 32 × 32 (what
    /// the `cnn` network reads and reconstructs).
    pub fn scale(&self, trajectory: &[f64]) -> Vec<f64> {
        let shape = self.shape();
        if let Some(z) = &self.standardised {
            let size = shape
                .image_size()
                .expect("a standardised scaler reads images");
            return (0..shape.channels)
                .flat_map(|c| {
                    let plane: Vec<f64> = (0..shape.steps)
                        .map(|t| {
                            let i = c * shape.steps + t;
                            (trajectory[shape.index(t, c)] - z.mean[i])
                                / (z.deviation[i] + DEVIATION_GUARD)
                        })
                        .collect();
                    resize(&plane, size.into(), [cnn::SIDE; 2])
                })
                .collect();
        }
        (0..shape.channels)
            .flat_map(|c| {
                let span = self.max[c] - self.min[c];
                (0..shape.steps).map(move |step| {
                    let v = trajectory[shape.index(step, c)];
                    if span > 0.0 {
                        2.0 * (v - self.min[c]) / span - 1.0
                    } else {
                        0.0
                    }
                })
            })
            .collect()
    }
}

impl Standardised {
    /// Each value's mean and population standard deviation over `data`, in block layout.
    /// Each sum runs over the samples in their order from −0 (as `Iterator::sum`), value by
    /// value side by side, so that each sample is read once per pass, front to back (a
    /// value at a time across 10 000 images of 7500 values missed the cache at every read).
    fn fit(shape: SensoryShape, data: &[&[f64]]) -> Self {
        let n = data.len() as f64;
        let index: Vec<usize> = (0..shape.len())
            .map(|i| shape.index(i % shape.steps, i / shape.steps))
            .collect();
        fn sums(data: &[&[f64]], index: &[usize], term: impl Fn(usize, f64) -> f64) -> Vec<f64> {
            let mut sums = vec![-0.0; index.len()];
            for t in data {
                for (i, (sum, &at)) in sums.iter_mut().zip(index).enumerate() {
                    *sum += term(i, t[at]);
                }
            }
            sums
        }
        let mean: Vec<f64> = sums(data, &index, |_, v| v)
            .into_iter()
            .map(|s| s / n)
            .collect();
        let deviation = sums(data, &index, |i, v| (v - mean[i]).powi(2))
            .into_iter()
            .map(|squares| (squares / n).sqrt())
            .collect();
        Self { mean, deviation }
    }
}

impl Scaler {
    /// The inverse of [`Scaler::scale`]: a block-layout scaled trajectory back in the raw
    /// units and the task's own layout (a channel whose range was empty comes back at its
    /// one value). A [`Standardised`] 32 × 32 image is resized back to the task's size the
    /// same way before its values are unstandardised: an image like the original, not its
    /// exact inverse (the resizing loses detail).
    pub fn unscale(&self, scaled: &[f64]) -> Vec<f64> {
        let shape = self.shape();
        let mut out = vec![0.0; shape.len()];
        if let Some(z) = &self.standardised {
            let size: [usize; 2] = shape.image_size().expect("an image").into();
            let side = cnn::SIDE * cnn::SIDE;
            for (c, plane) in scaled.chunks_exact(side).enumerate() {
                let back = resize(plane, [cnn::SIDE; 2], size);
                for (t, v) in back.into_iter().enumerate() {
                    let i = c * shape.steps + t;
                    out[shape.index(t, c)] = v * (z.deviation[i] + DEVIATION_GUARD) + z.mean[i];
                }
            }
            return out;
        }
        for c in 0..shape.channels {
            let span = self.max[c] - self.min[c];
            for step in 0..shape.steps {
                let v = scaled[c * shape.steps + step];
                out[shape.index(step, c)] = (v + 1.0) / 2.0 * span + self.min[c];
            }
        }
        out
    }
}

/// √(mean of (target − output)²): a reconstruction's error, in the scaled units.
fn rmse(output: &[f64], target: &[f64]) -> f64 {
    (super::network::squared_error(output, target) / target.len() as f64).sqrt()
}

/// Why a row's code or reconstruction is not finite ([`Model::encode_finite`]).
pub const TOO_FAR: &str = "the values lie too far outside the range the model was trained on for its arithmetic; scale them into that range";

/// An encoder's parameters and its scaler: what a model file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Which network this is; checked when a model file is read.
    pub network: EncoderKind,
    /// Its sizes (absent in files of earlier versions: the defaults).
    #[serde(default)]
    pub shape: Shape,
    pub parameters: Vec<f64>,
    pub scaler: Scaler,
    /// Seed of the frozen weights of `lstm-thesis-code` (0 for the others; absent in
    /// files of earlier versions).
    #[serde(default)]
    pub frozen_seed: u64,
}

/// The descriptor of a trajectory and how well it was reconstructed.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoding {
    pub latent: Vec<f64>,
    /// √(mean over the 100 values of (scaled input − reconstruction)²).
    pub rmse: f64,
}

impl Model {
    /// A freshly initialised `kind` network and a scaler fitted on `data` (trajectories of
    /// `sensory`).
    pub fn initial<'a>(
        kind: EncoderKind,
        shape: &Shape,
        sensory: SensoryShape,
        rng: &mut dyn RngCore,
        data: impl IntoIterator<Item = &'a [f64]>,
    ) -> Self {
        Self::initial_with_network(kind, shape, sensory, rng, data).0
    }

    /// [`Model::initial`] and the network it was drawn for ([`Model::network`]), built once:
    /// for a caller that keeps the network, `lstm-thesis-code`'s front end is not built
    /// twice.
    pub fn initial_with_network<'a>(
        kind: EncoderKind,
        shape: &Shape,
        sensory: SensoryShape,
        rng: &mut dyn RngCore,
        data: impl IntoIterator<Item = &'a [f64]>,
    ) -> (Self, Box<dyn Network>) {
        // Only the thesis-code front end draws a seed, so the other encoders' random
        // streams are what they were before it existed.
        let frozen_seed = if kind == EncoderKind::LstmThesisCode {
            rng.next_u64() | 1
        } else {
            0
        };
        let network = shape.build(kind, frozen_seed, sensory);
        let model = Self {
            network: kind,
            shape: shape.clone(),
            parameters: network.initial_parameters(rng),
            scaler: Scaler::fit_for(kind, sensory, data),
            frozen_seed,
        };
        (model, network)
    }

    /// The network these parameters belong to.
    pub fn network(&self) -> Box<dyn Network> {
        self.shape
            .build(self.network, self.frozen_seed, self.scaler.shape())
    }

    /// The latent code of a raw trajectory.
    pub fn describe(&self, trajectory: &[f64]) -> Vec<f64> {
        self.encode(trajectory).latent
    }

    /// Latent code and reconstruction error of a raw trajectory, in one forward pass. Builds
    /// the network on each call: for many trajectories use [`Model::encoder`].
    pub fn encode(&self, trajectory: &[f64]) -> Encoding {
        self.encoder()(trajectory)
    }

    /// [`Model::encode`] with the network built once, for many trajectories (in parallel if
    /// wanted). For `lstm-thesis-code` the network holds the frozen front end and its
    /// prefix cache, which live as long as some network uses them.
    pub fn encoder(&self) -> impl Fn(&[f64]) -> Encoding + Sync + '_ {
        let network = self.network();
        move |trajectory| {
            let mut codes = Self::encode_with(
                network.as_ref(),
                &self.parameters,
                &self.scaler,
                &[trajectory],
            );
            codes.pop().expect("one encoding per trajectory")
        }
    }

    /// [`Model::encode`] of many trajectories with the network already built; each result
    /// depends only on its own trajectory, however they are grouped.
    pub fn encode_with(
        network: &dyn Network,
        parameters: &[f64],
        scaler: &Scaler,
        trajectories: &[&[f64]],
    ) -> Vec<Encoding> {
        let scaled: Vec<Vec<f64>> = trajectories.iter().map(|t| scaler.scale(t)).collect();
        let refs: Vec<&[f64]> = scaled.iter().map(Vec::as_slice).collect();
        let inputs = network.prepare(parameters, &refs);
        let inputs: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
        network
            .forward_batch(parameters, &inputs)
            .into_iter()
            .zip(&scaled)
            .map(|((latent, output), target)| Encoding {
                latent,
                rmse: rmse(&output, target),
            })
            .collect()
    }

    /// The reconstructions of raw trajectories, in their raw units and layout.
    pub fn reconstruct(&self, trajectories: &[&[f64]]) -> Vec<Vec<f64>> {
        self.reconstruct_with_error(trajectories)
            .into_iter()
            .map(|(reconstruction, _)| reconstruction)
            .collect()
    }

    /// [`Model::reconstruct`] with each reconstruction's error, [`Encoding::rmse`], from
    /// the same forward pass.
    pub fn reconstruct_with_error(&self, trajectories: &[&[f64]]) -> Vec<(Vec<f64>, f64)> {
        let network = self.network();
        let scaled: Vec<Vec<f64>> = trajectories.iter().map(|t| self.scaler.scale(t)).collect();
        let refs: Vec<&[f64]> = scaled.iter().map(Vec::as_slice).collect();
        let inputs = network.prepare(&self.parameters, &refs);
        let inputs: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
        network
            .forward_batch(&self.parameters, &inputs)
            .into_iter()
            .zip(&scaled)
            .map(|((_, output), target)| {
                let error = rmse(&output, target);
                (self.scaler.unscale(&output), error)
            })
            .collect()
    }

    /// `aurora encode`: the descriptors (`bd0,bd1`) of the trajectories in a CSV file, one
    /// per row of a trajectory's values (100 for the built-in tasks); a header row is
    /// skipped.
    pub fn encode_csv(&self, input: &Path) -> Result<String> {
        let text = std::fs::read_to_string(input)
            .map_err(|e| UsageError(format!("cannot read {}: {e}", input.display())))?;
        let network = self.network();
        let header: Vec<String> = (0..network.latent_dim())
            .map(|i| format!("bd{i}"))
            .collect();
        let mut out = header.join(",") + "\n";
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let values: Result<Vec<f64>, _> =
                line.split(',').map(|v| v.trim().parse::<f64>()).collect();
            let values = match values {
                Ok(v) => v,
                Err(_) if i == 0 => continue, // a header
                Err(_) => {
                    return Err(UsageError(format!(
                        "{} line {}: not a row of numbers",
                        input.display(),
                        i + 1
                    ))
                    .into())
                }
            };
            if let Some(c) = values.iter().position(|v| !v.is_finite()) {
                return Err(UsageError(format!(
                    "{} line {}, column {}: {} is not a finite number; a trajectory holds finite values only",
                    input.display(),
                    i + 1,
                    c + 1,
                    values[c]
                ))
                .into());
            }
            let expected = self.scaler.shape().len();
            if values.len() != expected {
                return Err(UsageError(format!(
                    "{} line {}: {} values, a trajectory has {}",
                    input.display(),
                    i + 1,
                    values.len(),
                    expected
                ))
                .into());
            }
            let code = self
                .encode_finite(network.as_ref(), &[&values])
                .map_err(|_| {
                    UsageError(format!(
                        "{} line {}: its latent code is not finite: {TOO_FAR}",
                        input.display(),
                        i + 1
                    ))
                })?;
            let row: Vec<String> = code[0].latent.iter().copied().map(format_f64).collect();
            out.push_str(&row.join(","));
            out.push('\n');
        }
        Ok(out)
    }

    /// Writes the model as JSON (numbers round-trip exactly).
    pub fn save(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_vec(self).expect("a model serialises");
        atomic_write(path, &json)
    }

    /// Refuses a model whose parts do not go together: a network shape its kind does not
    /// take, a scaler that is not one finite range per channel over at least one step, or
    /// another number of parameters than its network has.
    pub fn validate(&self) -> Result<(), String> {
        self.shape.validate(self.network)?;
        let s = &self.scaler;
        if s.min.len() != s.max.len() {
            return Err(format!(
                "its scaler has {} minima and {} maxima",
                s.min.len(),
                s.max.len()
            ));
        }
        let ranges = s.min.iter().zip(&s.max);
        if ranges
            .clone()
            .any(|(lo, hi)| !(lo.is_finite() && hi.is_finite() && lo <= hi))
        {
            return Err("its scaler holds a range that is not finite or is reversed".into());
        }
        let values = s.steps as u128 * s.min.len() as u128;
        if values == 0 || values > u32::MAX as u128 {
            return Err(format!(
                "its scaler reads trajectories of {} steps × {} channels",
                s.steps,
                s.min.len()
            ));
        }
        Shape::fits(self.network, s.shape())?;
        match (&s.standardised, self.network) {
            (None, EncoderKind::Cnn) => {
                return Err("its `cnn` network has no standardisation in its scaler".into())
            }
            (Some(_), kind) if kind != EncoderKind::Cnn => {
                return Err(format!(
                    "its scaler standardises images, which only the `cnn` network reads, not `{}`",
                    enum_name(&kind)
                ))
            }
            (Some(z), _) => {
                let n = s.shape().len();
                if z.mean.len() != n || z.deviation.len() != n {
                    return Err(format!(
                        "its standardisation holds {} means and {} deviations for images of {n} values",
                        z.mean.len(),
                        z.deviation.len()
                    ));
                }
                let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
                if !finite(&z.mean) || !finite(&z.deviation) || z.deviation.iter().any(|d| *d < 0.0)
                {
                    return Err("its standardisation holds a mean or deviation that is not finite, or a negative deviation".into());
                }
            }
            (None, _) => {}
        }
        // Built only now that its shape is known to be sound.
        let expected = self.network().parameter_count();
        if self.parameters.len() != expected {
            return Err(format!(
                "it holds {} parameters, but a `{}` network of this shape has {expected}",
                self.parameters.len(),
                enum_name(&self.network),
            ));
        }
        Ok(())
    }

    /// Latent codes of raw trajectories (each of the scaler's shape), refusing a row whose
    /// code is not finite: its values lie too far outside the range the model was trained
    /// on for its arithmetic (e.g. 1e308). The error gives the row's index.
    pub fn encode_finite(
        &self,
        network: &dyn Network,
        rows: &[&[f64]],
    ) -> Result<Vec<Encoding>, usize> {
        let codes = Self::encode_with(network, &self.parameters, &self.scaler, rows);
        match codes
            .iter()
            .position(|c| !c.latent.iter().all(|v| v.is_finite()))
        {
            Some(row) => Err(row),
            None => Ok(codes),
        }
    }

    /// Reads a model file written by [`Model::save`].
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("cannot read model file {}", path.display()))?;
        let model: Self = serde_json::from_slice(&bytes).map_err(|e| {
            UsageError(format!(
                "{} is not an aurora model file: {e}",
                path.display()
            ))
        })?;
        model.validate().map_err(|e| {
            UsageError(format!(
                "{}: {e}; the file is damaged or was edited",
                path.display()
            ))
        })?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn bilinear_resizing_is_pytorchs() {
        // torch.nn.functional.interpolate([[1, 2], [3, 4]], size=(4, 4), mode="bilinear",
        // align_corners=False): source positions max((d + ½)/2 − ½, 0) = 0, 0.25, 0.75, 1.25
        // (clamped to the last row and column).
        let up = resize(&[1.0, 2.0, 3.0, 4.0], [2, 2], [4, 4]);
        #[rustfmt::skip]
        let expected = [
            1.0, 1.25, 1.75, 2.0,
            1.5, 1.75, 2.25, 2.5,
            2.5, 2.75, 3.25, 3.5,
            3.0, 3.25, 3.75, 4.0,
        ];
        assert_eq!(up, expected);
        // Halving reads each output at (d + ½)·2 − ½ = 2d + ½: the mean of each pair.
        let row: Vec<f64> = (0..8).map(f64::from).collect();
        assert_eq!(resize(&row, [1, 8], [1, 4]), [0.5, 2.5, 4.5, 6.5]);
        // The maze's 50 → 32: a constant stays itself, a ramp along the columns stays a
        // ramp, sampled at 1.5625·(d + ½) − ½.
        let ramp: Vec<f64> = (0..50 * 50).map(|i| (i % 50) as f64).collect();
        let small = resize(&ramp, [50, 50], [32, 32]);
        for (d, v) in small[..32].iter().enumerate() {
            let expected = (1.5625 * (d as f64 + 0.5) - 0.5).max(0.0);
            assert!((v - expected).abs() < 1e-12, "column {d}: {v}");
        }
        assert!(resize(&[7.0; 2500], [50, 50], [32, 32])
            .iter()
            .all(|&v| v == 7.0));
    }

    #[test]
    fn standardising_statistics_are_each_values_sums_in_sample_order() {
        // Against the definition read value by value (Iterator::sum over the samples), bit
        // for bit, on images whose values include signed zeros and mixed magnitudes.
        let shape = SensoryShape::image(5, 4, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let images: Vec<Vec<f64>> = (0..37)
            .map(|_| {
                (0..shape.len())
                    .map(|i| match i % 5 {
                        0 => -0.0,
                        1 => rng.random_range(-1e9..1e9),
                        _ => rng.random_range(0.0..1.0),
                    })
                    .collect()
            })
            .collect();
        let data: Vec<&[f64]> = images.iter().map(Vec::as_slice).collect();
        let z = Standardised::fit(shape, &data);
        let n = data.len() as f64;
        let value = |t: &[f64], i: usize| t[shape.index(i % shape.steps, i / shape.steps)];
        for i in 0..shape.len() {
            let mean = data.iter().map(|t| value(t, i)).sum::<f64>() / n;
            let squares = data
                .iter()
                .map(|t| (value(t, i) - mean).powi(2))
                .sum::<f64>();
            assert_eq!(z.mean[i].to_bits(), mean.to_bits(), "mean {i}");
            assert_eq!(
                z.deviation[i].to_bits(),
                (squares / n).sqrt().to_bits(),
                "sd {i}"
            );
        }
    }

    #[test]
    fn the_cnn_scaler_standardises_each_value_then_resizes() {
        // Two 2 × 2 RGB images, planar: value i of the first is i, of the second 3i.
        let shape = SensoryShape::image(2, 2, 3);
        let a: Vec<f64> = (0..12).map(f64::from).collect();
        let b: Vec<f64> = a.iter().map(|v| 3.0 * v).collect();
        let s = Scaler::fit_for(EncoderKind::Cnn, shape, [a.as_slice(), b.as_slice()]);
        let z = s.standardised.as_ref().unwrap();
        // Mean 2i, population deviation |i|.
        assert_eq!(z.mean, (0..12).map(|i| 2.0 * i as f64).collect::<Vec<_>>());
        assert_eq!(z.deviation, (0..12).map(f64::from).collect::<Vec<_>>());
        let scaled = s.scale(&a);
        assert_eq!(scaled.len(), 3 * 32 * 32);
        // Value i of a standardises to (i − 2i)/(i + 0.001); channel 0 of the 32 × 32 image
        // is that 2 × 2 plane resized.
        let plane: Vec<f64> = (0..4).map(|i| -(i as f64) / (i as f64 + 0.001)).collect();
        assert_eq!(&scaled[..1024], resize(&plane, [2, 2], [32, 32]).as_slice());
        // Back to 2 × 2: close to the image (resizing down again averages neighbours).
        let back = s.unscale(&scaled);
        assert_eq!(back.len(), 12);
        // The same kind of scaler when refitted; the other encoders' have none.
        assert!(s.refit([b.as_slice()]).standardised.is_some());
        let plain = Scaler::fit_for(EncoderKind::Mlp, shape, [a.as_slice()]);
        assert!(plain.standardised.is_none() && plain.refit([a.as_slice()]).standardised.is_none());
        assert_eq!(plain.scale(&a).len(), 12);
    }

    #[test]
    fn scalers_round_trip_through_model_files_and_checkpoints() {
        let shape = SensoryShape::image(2, 2, 3);
        let a: Vec<f64> = (0..12).map(f64::from).collect();
        let b: Vec<f64> = a.iter().map(|v| v * v).collect();
        for kind in [EncoderKind::Cnn, EncoderKind::Mlp] {
            let s = Scaler::fit_for(kind, shape, [a.as_slice(), b.as_slice()]);
            let json = serde_json::to_string(&s).unwrap();
            // A model file without a standardisation is as earlier versions wrote it.
            assert_eq!(
                json.contains("standardised"),
                kind == EncoderKind::Cnn,
                "{json}"
            );
            assert_eq!(serde_json::from_str::<Scaler>(&json).unwrap(), s);
            let bytes = postcard::to_allocvec(&s).unwrap();
            assert_eq!(postcard::from_bytes::<Scaler>(&bytes).unwrap(), s);
        }
        // A file of an earlier version: no layout, steps or standardisation.
        let old: Scaler = serde_json::from_str(r#"{"min":[0,1],"max":[2,3]}"#).unwrap();
        assert_eq!(
            (old.steps, old.layout, old.standardised),
            (50, Layout::Blocks, None)
        );
    }

    #[test]
    fn scaler_maps_each_block_to_its_range() {
        let a: Vec<f64> = (0..100)
            .map(|i| if i < 50 { i as f64 } else { 7.0 })
            .collect();
        let b: Vec<f64> = (0..100)
            .map(|i| if i < 50 { 2.0 * i as f64 } else { 7.0 })
            .collect();
        let s = Scaler::fit(
            SensoryShape::points(Layout::Blocks),
            [a.as_slice(), b.as_slice()],
        );
        assert_eq!(
            (&s.min[..], &s.max[..]),
            (&[0.0, 7.0][..], &[98.0, 7.0][..])
        );
        let scaled = s.scale(&b);
        assert_eq!(scaled[0], -1.0);
        assert_eq!(scaled[49], 1.0);
        assert_eq!(scaled[10], 2.0 * 20.0 / 98.0 - 1.0);
        // The constant y block scales to 0, not NaN.
        assert!(scaled[50..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn unscale_inverts_scale_in_the_tasks_layout() {
        let t: Vec<f64> = (0..75).map(|i| (i * 7 % 11) as f64 - 3.0).collect();
        let shape = SensoryShape {
            steps: 25,
            channels: 3,
            layout: Layout::Interleaved,
        };
        let s = Scaler::fit(shape, [t.as_slice()]);
        let back = s.unscale(&s.scale(&t));
        for (a, b) in back.iter().zip(&t) {
            assert!((a - b).abs() < 1e-12, "{a} {b}");
        }
    }

    #[test]
    fn an_interleaved_trajectory_is_scaled_into_block_layout() {
        // x_t = t, y_t = 10 + 2t, interleaved x0, y0, x1, y1, …
        let t: Vec<f64> = (0..50)
            .flat_map(|i| [i as f64, 10.0 + 2.0 * i as f64])
            .collect();
        let s = Scaler::fit(SensoryShape::points(Layout::Interleaved), [t.as_slice()]);
        assert_eq!(
            (&s.min[..], &s.max[..]),
            (&[0.0, 10.0][..], &[49.0, 108.0][..])
        );
        let v = s.scale(&t);
        assert_eq!((v[0], v[49], v[50], v[99]), (-1.0, 1.0, -1.0, 1.0));
        assert_eq!(v[1], 2.0 / 49.0 - 1.0);
        assert_eq!(v[51], 2.0 * 2.0 / 98.0 - 1.0);
    }

    /// An untrained `ae` model and the 20 random trajectories its scaler was fitted on.
    fn sample_model() -> (Model, Vec<Vec<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data: Vec<Vec<f64>> = (0..20)
            .map(|_| (0..100).map(|_| rng.random_range(0.0..300.0)).collect())
            .collect();
        let model = Model::initial(
            EncoderKind::Ae,
            &Shape::default(),
            SensoryShape::points(Layout::Blocks),
            &mut rng,
            data.iter().map(|d| d.as_slice()),
        );
        (model, data)
    }

    #[test]
    fn save_and_load_give_bit_identical_descriptors() {
        let (model, data) = sample_model();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        assert_eq!(back, model);
        for d in &data {
            let (a, b) = (model.describe(d), back.describe(d));
            let bits = |v: Vec<f64>| v.into_iter().map(f64::to_bits).collect::<Vec<_>>();
            assert_eq!(bits(a), bits(b));
        }
        std::fs::write(&path, b"{}").unwrap();
        assert!(
            format!("{:#}", Model::load(&path).unwrap_err()).contains("not an aurora model file")
        );
        // Edits that break the model are refused on loading, naming what is wrong.
        let refused = |edit: &dyn Fn(&mut Model), says: &str| {
            let mut edited = model.clone();
            edit(&mut edited);
            edited.save(&path).unwrap();
            let msg = format!("{:#}", Model::load(&path).unwrap_err());
            assert!(
                msg.contains(says) && msg.contains("damaged or was edited"),
                "{msg}"
            );
        };
        refused(&|m| m.shape.latent = 3, "has a 2-D latent");
        refused(
            &|m| {
                m.scaler.max.pop();
            },
            "2 minima and 1 maxima",
        );
        refused(&|m| m.scaler.min[0] = m.scaler.max[0] + 1.0, "reversed");
        refused(&|m| m.scaler.steps = 0, "0 steps");
        refused(&|m| m.parameters.push(0.0), "parameters, but");
    }

    #[test]
    fn rows_too_far_outside_the_scalers_range_have_no_code() {
        let (model, data) = sample_model();
        let network = model.network();
        let far = vec![1e308; 100];
        let near = data[0].clone();
        assert_eq!(
            model
                .encode_finite(network.as_ref(), &[&near, &far])
                .unwrap_err(),
            1
        );
        assert!(model.encode_finite(network.as_ref(), &[&near]).is_ok());
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("rows.csv");
        let row = |v: &[f64]| {
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        std::fs::write(&input, format!("{}\n{}\n", row(&near), row(&far))).unwrap();
        let msg = format!("{:#}", model.encode_csv(&input).unwrap_err());
        assert!(
            msg.contains("line 2: its latent code is not finite"),
            "{msg}"
        );
    }
}

/// Model files under edits and damage: each loads and encodes with finite codes, or is
/// refused in one line; never a panic.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;

    /// A small trained-shape model of `kind` as its file's JSON.
    fn model_json(kind: EncoderKind) -> serde_json::Value {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let data: Vec<Vec<f64>> = (0..4)
            .map(|i| (0..100).map(|j| (i * j) as f64).collect())
            .collect();
        let shape = Shape {
            hidden: 3,
            ..Shape::default()
        };
        let model = Model::initial(
            kind,
            &shape,
            SensoryShape::points(Layout::Blocks),
            &mut rng,
            data.iter().map(Vec::as_slice),
        );
        serde_json::to_value(&model).unwrap()
    }

    /// One edit of a model file: a value put at a path.
    fn edit() -> impl Strategy<Value = (Vec<&'static str>, serde_json::Value)> {
        let paths = prop::sample::select(vec![
            vec!["network"],
            vec!["shape", "latent"],
            vec!["shape", "hidden"],
            vec!["shape", "quantisation"],
            vec!["shape", "token_grid"],
            vec!["shape", "precision"],
            vec!["scaler", "min"],
            vec!["scaler", "max"],
            vec!["scaler", "steps"],
            vec!["scaler", "layout"],
            vec!["parameters"],
            vec!["frozen_seed"],
        ]);
        let value = prop_oneof![
            (0u64..5).prop_map(serde_json::Value::from),
            any::<u64>().prop_map(serde_json::Value::from),
            (-1e308f64..1e308).prop_map(serde_json::Value::from),
            (0.0f64..0.1).prop_map(serde_json::Value::from),
            prop::sample::select(vec![
                "ae", "mlp", "lstm", "gru", "seq2seq", "f32", "blocks", "x"
            ])
            .prop_map(serde_json::Value::from),
            prop::collection::vec(-1e3f64..1e3, 0..4).prop_map(serde_json::Value::from),
        ];
        (paths, value)
    }

    fn put(json: &mut serde_json::Value, path: &[&str], value: serde_json::Value) {
        let mut at = json;
        for key in &path[..path.len() - 1] {
            at = &mut at[*key];
        }
        at[path[path.len() - 1]] = value;
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn an_edited_model_file_loads_and_encodes_or_is_refused_in_one_line(
            kind in prop::sample::select(vec![EncoderKind::Mlp, EncoderKind::Ae, EncoderKind::Lstm, EncoderKind::Seq2seq]),
            edits in prop::collection::vec(edit(), 1..3),
            row in prop::collection::vec(prop_oneof![-1e3f64..1e3, Just(1e308), Just(-1e308)], 100),
        ) {
            let mut json = model_json(kind);
            for (path, value) in edits {
                put(&mut json, &path, value);
            }
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("model.json");
            std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
            match Model::load(&path) {
                Ok(model) => {
                    let network = model.network();
                    let n = model.scaler.shape().len();
                    let row: Vec<f64> = row.iter().copied().cycle().take(n).collect();
                    if let Ok(codes) = model.encode_finite(network.as_ref(), &[&row]) {
                        prop_assert_eq!(codes[0].latent.len(), network.latent_dim());
                        prop_assert!(codes[0].latent.iter().all(|v| v.is_finite()));
                    }
                }
                Err(e) => {
                    let msg = format!("{e:#}");
                    prop_assert!(!msg.contains('\n'), "{}", msg);
                }
            }
        }
    }
}
