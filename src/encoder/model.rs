//! A trained encoder as the search uses it: network parameters plus the input scaler fitted
//! on its training data (spec section 2), saved together as a model file.

use std::path::Path;

use anyhow::{Context, Result};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::network::{self, Trace, INPUT, LATENT, PARAMETERS};
use crate::experiment::output::{atomic_write, format_f64};
use crate::UsageError;

/// Min-max scaling to [-1, 1] with one range for the x block (first 50 values) and one for
/// the y block (last 50), fitted once per training and kept until the next.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Scaler {
    /// Fits the two block ranges on a dataset of trajectories.
    pub fn fit<'a>(data: impl IntoIterator<Item = &'a [f64]>) -> Self {
        let mut s = Self {
            min: [f64::INFINITY; 2],
            max: [f64::NEG_INFINITY; 2],
        };
        for t in data {
            for (i, &v) in t.iter().enumerate() {
                let b = i / (INPUT / 2);
                s.min[b] = s.min[b].min(v);
                s.max[b] = s.max[b].max(v);
            }
        }
        s
    }

    /// `2·(d − min)/(max − min) − 1`; a block with max = min scales to 0.
    pub fn scale(&self, trajectory: &[f64]) -> Vec<f64> {
        trajectory
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let b = i / (INPUT / 2);
                let span = self.max[b] - self.min[b];
                if span > 0.0 {
                    2.0 * (v - self.min[b]) / span - 1.0
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// The autoencoder's parameters and its scaler.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Which network this is (only `ae` so far); checked when a model file is read.
    pub network: String,
    pub parameters: Vec<f64>,
    pub scaler: Scaler,
}

/// The descriptor of a trajectory and how well it was reconstructed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encoding {
    pub latent: [f64; LATENT],
    /// √(mean over the 100 values of (scaled input − reconstruction)²).
    pub rmse: f64,
}

impl Model {
    /// Freshly initialised weights and a scaler fitted on `data`.
    pub fn initial<'a, R: Rng>(rng: &mut R, data: impl IntoIterator<Item = &'a [f64]>) -> Self {
        Self {
            network: "ae".into(),
            parameters: network::initial_parameters(rng),
            scaler: Scaler::fit(data),
        }
    }

    /// The latent code of a raw trajectory.
    pub fn describe(&self, trajectory: &[f64]) -> [f64; LATENT] {
        network::encode(&self.parameters, &self.scaler.scale(trajectory))
    }

    /// Latent code and reconstruction error of a raw trajectory, in one forward pass.
    pub fn encode(&self, trajectory: &[f64]) -> Encoding {
        let input = self.scaler.scale(trajectory);
        let mut tr = Trace::default();
        network::forward(&self.parameters, &input, &mut tr);
        let mse = network::squared_error(&tr.output, &input) / INPUT as f64;
        Encoding {
            latent: [tr.latent[0], tr.latent[1]],
            rmse: mse.sqrt(),
        }
    }

    /// `aurora encode`: the descriptors (`bd0,bd1`) of the trajectories in a CSV file, one
    /// per row of 100 values; a header row is skipped.
    pub fn encode_csv(&self, input: &Path) -> Result<String> {
        let text = std::fs::read_to_string(input)
            .map_err(|e| UsageError(format!("cannot read {}: {e}", input.display())))?;
        let mut out = String::from("bd0,bd1\n");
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
            if values.len() != INPUT {
                return Err(UsageError(format!(
                    "{} line {}: {} values, a trajectory has {}",
                    input.display(),
                    i + 1,
                    values.len(),
                    INPUT
                ))
                .into());
            }
            let [a, b] = self.describe(&values);
            out.push_str(&format!("{},{}\n", format_f64(a), format_f64(b)));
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
        if model.network != "ae" || model.parameters.len() != PARAMETERS {
            return Err(UsageError(format!(
                "{} holds a `{}` network with {} parameters; this aurora reads `ae` models with {PARAMETERS}",
                path.display(),
                model.network,
                model.parameters.len()
            ))
            .into());
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn scaler_maps_each_block_to_its_range() {
        let a: Vec<f64> = (0..100)
            .map(|i| if i < 50 { i as f64 } else { 7.0 })
            .collect();
        let b: Vec<f64> = (0..100)
            .map(|i| if i < 50 { 2.0 * i as f64 } else { 7.0 })
            .collect();
        let s = Scaler::fit([a.as_slice(), b.as_slice()]);
        assert_eq!((s.min, s.max), ([0.0, 7.0], [98.0, 7.0]));
        let scaled = s.scale(&b);
        assert_eq!(scaled[0], -1.0);
        assert_eq!(scaled[49], 1.0);
        assert_eq!(scaled[10], 2.0 * 20.0 / 98.0 - 1.0);
        // The constant y block scales to 0, not NaN.
        assert!(scaled[50..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn save_and_load_give_bit_identical_descriptors() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data: Vec<Vec<f64>> = (0..20)
            .map(|_| (0..100).map(|_| rng.random_range(0.0..300.0)).collect())
            .collect();
        let model = Model::initial(&mut rng, data.iter().map(|d| d.as_slice()));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        assert_eq!(back, model);
        for d in &data {
            let (a, b) = (model.describe(d), back.describe(d));
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
        }
        std::fs::write(&path, b"{}").unwrap();
        assert!(
            format!("{:#}", Model::load(&path).unwrap_err()).contains("not an aurora model file")
        );
    }
}
