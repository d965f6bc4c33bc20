//! How a training went, in the few numbers a log line can carry: whether the loss fell,
//! how well the new encoder reconstructs the data it was trained on (against the data's own
//! spread) and whether its codes spread out or collapsed onto a point. A run on a caller's
//! task shows at once when its encoder learnt little.

use serde::{Deserialize, Serialize};

use super::model::Scaler;
use super::train::TrainingReport;

/// The loss must fall by at least this share of its first value, or the training is
/// reported as having learnt little.
pub const LEAST_IMPROVEMENT: f64 = 0.05;
/// Codes collapse when half of them lie within this share of the codes' extent from their
/// mean.
pub const COLLAPSE: f64 = 0.01;

/// What a training achieved on the samples it was trained on, as the trained encoder
/// describes them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnosis {
    /// Training loss of the first and of the last epoch.
    pub loss_first: f64,
    pub loss_last: f64,
    /// The samples' mean reconstruction RMSE over the RMS spread of their scaled data around
    /// the mean trajectory: 1 is no better than always answering the mean trajectory.
    pub relative_rmse: f64,
    /// RMS distance of the samples' codes from their mean code.
    pub code_spread: f64,
    /// Half the codes lie within [`COLLAPSE`] of the codes' extent (their largest distance
    /// from the mean code) from the mean: nearly every sample gets the same code.
    pub collapsed: bool,
}

/// One sample as the trained encoder saw it: its raw sensory data, its code and its
/// reconstruction RMSE (in the scaler's units).
pub struct Sample<'a> {
    pub sensory: &'a [f64],
    pub code: &'a [f64],
    pub rmse: f64,
}

impl Diagnosis {
    /// The diagnosis of a training from its report and its samples; `None` when it has no
    /// epoch or no sample.
    pub fn of(report: &TrainingReport, scaler: &Scaler, samples: &[Sample]) -> Option<Self> {
        let (first, last) = (report.epochs.first()?, report.epochs.last()?);
        let n = samples.len();
        if n == 0 {
            return None;
        }
        let scaled: Vec<Vec<f64>> = samples.iter().map(|s| scaler.scale(s.sensory)).collect();
        let data_spread = rms_spread(&scaled);
        let rmse = samples.iter().map(|s| s.rmse).sum::<f64>() / n as f64;
        let codes: Vec<Vec<f64>> = samples.iter().map(|s| s.code.to_vec()).collect();
        let radii = radii(&codes);
        let code_spread = (radii.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
        let extent = radii.iter().copied().fold(0.0, f64::max);
        let mut sorted = radii;
        sorted.sort_by(f64::total_cmp);
        let median = sorted[n / 2];
        Some(Self {
            loss_first: first.train_loss,
            loss_last: last.train_loss,
            relative_rmse: rmse / data_spread,
            code_spread,
            collapsed: median <= COLLAPSE * extent,
        })
    }

    /// How much the loss fell, as a share of its first value.
    pub fn improvement(&self) -> f64 {
        (self.loss_first - self.loss_last) / self.loss_first
    }

    /// The training's numbers, for its line in `log.txt`.
    pub fn summary(&self) -> String {
        format!(
            "loss {} → {} ({:+.1} %), RMSE {:.3} of the data's spread, codes' spread {}",
            short(self.loss_first),
            short(self.loss_last),
            -100.0 * self.improvement(),
            self.relative_rmse,
            short(self.code_spread)
        )
    }

    /// One line per thing that went wrong: the loss hardly fell, or the codes collapsed.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        // A loss that is not finite is the abandoned training's own message.
        let improvement = self.improvement();
        if improvement < LEAST_IMPROVEMENT {
            let how = if improvement < 0.0 {
                format!("rose by {:.1} %", -100.0 * improvement)
            } else {
                format!("fell by only {:.1} %", 100.0 * improvement)
            };
            out.push(format!(
                "warning: the loss {how} ({} → {}): the encoder learnt little; try more epochs (training.epochs), another learning rate (training.learning_rate) or a smaller network",
                short(self.loss_first),
                short(self.loss_last)
            ));
        }
        if self.collapsed {
            out.push(format!(
                "warning: the codes collapsed: half of them lie within {:.0} % of the codes' extent from their mean, so few behaviours can be told apart; check that the sensory data varies between controllers",
                100.0 * COLLAPSE
            ));
        }
        out
    }
}

/// Four significant digits: fixed notation from 0.001 to 10 000, scientific outside.
fn short(v: f64) -> String {
    let m = v.abs();
    if m == 0.0 {
        return "0".into();
    }
    if (1e-3..1e4).contains(&m) {
        let decimals = (3 - m.log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.3e}")
    }
}

/// √(mean over the vectors and their entries of (x − the mean vector's entry)²).
fn rms_spread(vectors: &[Vec<f64>]) -> f64 {
    let n = vectors.len() as f64;
    let values = vectors.first().map_or(0, Vec::len).max(1) as f64;
    let radii = radii(vectors);
    (radii.iter().map(|r| r * r).sum::<f64>() / (n * values)).sqrt()
}

/// Each vector's distance from the mean vector.
fn radii(vectors: &[Vec<f64>]) -> Vec<f64> {
    let len = vectors.first().map_or(0, Vec::len);
    let mut mean = vec![0.0; len];
    for v in vectors {
        for (m, x) in mean.iter_mut().zip(v) {
            *m += x;
        }
    }
    for m in &mut mean {
        *m /= vectors.len() as f64;
    }
    vectors
        .iter()
        .map(|v| {
            v.iter()
                .zip(&mean)
                .map(|(x, m)| (x - m).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}
