//! A trained encoder as the search uses it: network parameters plus the input scaler fitted
//! on its training data (spec section 2), saved together as a model file.

use std::path::Path;

use anyhow::{Context, Result};
use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::{EncoderKind, Network, Shape};
use crate::files::{atomic_write, enum_name, format_f64};
use crate::task::{Layout, SensoryShape, STEPS};
use crate::UsageError;

/// Min-max scaling to [-1, 1] with one range per channel (for the built-in tasks one for
/// all the x's and one for all the y's), fitted once per training and kept until the next
/// (spec section 2). It also reorders a trajectory from the task's layout into the block
/// layout the networks read (channel after channel).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    /// Each channel's minimum.
    pub min: Vec<f64>,
    /// Each channel's maximum.
    pub max: Vec<f64>,
    /// The layout of the raw trajectories (absent in files of earlier versions: blocks).
    #[serde(default)]
    pub layout: Layout,
    /// Steps per trajectory (absent in files of earlier versions: 50).
    #[serde(default = "default_steps")]
    pub steps: usize,
}

fn default_steps() -> usize {
    STEPS
}

impl Scaler {
    /// Fits the channels' ranges on a dataset of trajectories of `shape`.
    pub fn fit<'a>(shape: SensoryShape, data: impl IntoIterator<Item = &'a [f64]>) -> Self {
        let mut s = Self {
            min: vec![f64::INFINITY; shape.channels],
            max: vec![f64::NEG_INFINITY; shape.channels],
            layout: shape.layout,
            steps: shape.steps,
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
    /// scales to 0.
    pub fn scale(&self, trajectory: &[f64]) -> Vec<f64> {
        let shape = self.shape();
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

impl Scaler {
    /// The inverse of [`Scaler::scale`]: a block-layout scaled trajectory back in the raw
    /// units and the task's own layout (a channel whose range was empty comes back at its
    /// one value).
    pub fn unscale(&self, scaled: &[f64]) -> Vec<f64> {
        let shape = self.shape();
        let mut out = vec![0.0; shape.len()];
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
            scaler: Scaler::fit(sensory, data),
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
            .map(|((latent, output), target)| {
                let mse = super::network::squared_error(&output, target) / target.len() as f64;
                Encoding {
                    latent,
                    rmse: mse.sqrt(),
                }
            })
            .collect()
    }

    /// The reconstructions of raw trajectories, in their raw units and layout.
    pub fn reconstruct(&self, trajectories: &[&[f64]]) -> Vec<Vec<f64>> {
        let network = self.network();
        let scaled: Vec<Vec<f64>> = trajectories.iter().map(|t| self.scaler.scale(t)).collect();
        let refs: Vec<&[f64]> = scaled.iter().map(Vec::as_slice).collect();
        let inputs = network.prepare(&self.parameters, &refs);
        let inputs: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
        network
            .forward_batch(&self.parameters, &inputs)
            .into_iter()
            .map(|(_, output)| self.scaler.unscale(&output))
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
            let code =
                Self::encode_with(network.as_ref(), &self.parameters, &self.scaler, &[&values]);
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
        let expected = model.network().parameter_count();
        if model.parameters.len() != expected {
            return Err(UsageError(format!(
                "{} holds {} parameters, but a `{}` network of this shape has {expected}; the file is damaged",
                path.display(),
                model.parameters.len(),
                enum_name(&model.network),
            ))
            .into());
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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

    #[test]
    fn save_and_load_give_bit_identical_descriptors() {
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
    }
}
