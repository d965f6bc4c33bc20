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
