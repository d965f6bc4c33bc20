//! The statistics behind the figures and the summary: quartiles across runs and the trailing
//! moving average the thesis uses to read noisy per-generation curves (Figures 4.16, 4.19).

/// Quantile `q` (in [0, 1]) of an ascending sample, by linear interpolation between order
/// statistics: position h = (n − 1)·q, value x⌊h⌋ + (h − ⌊h⌋)·(x⌊h⌋+1 − x⌊h⌋). This is numpy's
/// default (`method="linear"`, Hyndman and Fan's type 7), so the numbers match what a reader
/// computes from the CSV files with numpy or pandas.
pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    debug_assert!(!sorted.is_empty() && (0.0..=1.0).contains(&q));
    let h = (sorted.len() - 1) as f64 * q;
    let below = h.floor() as usize;
    let above = (below + 1).min(sorted.len() - 1);
    sorted[below] + (h - below as f64) * (sorted[above] - sorted[below])
}

/// First quartile, median and third quartile of a sample, by [`quantile`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Quartiles {
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
}

impl Quartiles {
    /// `None` for an empty sample. Values are ordered by `f64::total_cmp`, so a NaN sorts
    /// last instead of making the order undefined.
    pub(crate) fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Some(Self {
            q1: quantile(&sorted, 0.25),
            median: quantile(&sorted, 0.5),
            q3: quantile(&sorted, 0.75),
        })
    }
}

/// Generations the thesis averages RMSE and KLC over ("the last 50 generations").
pub(crate) const MOVING_AVERAGE_GENERATIONS: u64 = 50;

/// Trailing moving average of a per-generation series: at generation g, the mean of the
/// values recorded at generations g − window + 1 ..= g. The window counts generations, not
/// rows, so generations without a value (an empty `rmse` cell) shorten it rather than
/// reaching further back. `series` must be in increasing generation order.
pub(crate) fn trailing_mean(series: &[(u64, f64)], window: u64) -> Vec<(u64, f64)> {
    let mut start = 0;
    series
        .iter()
        .enumerate()
        .map(|(end, &(generation, _))| {
            while series[start].0 + window <= generation {
                start += 1;
            }
            let values = &series[start..=end];
            let mean = values.iter().map(|&(_, v)| v).sum::<f64>() / values.len() as f64;
            (generation, mean)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_interpolate_like_numpy() {
        // numpy.percentile([10, 20, 40], [25, 50, 75]) = [15, 20, 30]
        let q = Quartiles::of(&[40.0, 10.0, 20.0]).unwrap();
        assert_eq!((q.q1, q.median, q.q3), (15.0, 20.0, 30.0));
        // numpy.percentile([1, 2, 3, 4], [25, 50, 75]) = [1.75, 2.5, 3.25]
        let q = Quartiles::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((q.q1, q.median, q.q3), (1.75, 2.5, 3.25));
        let q = Quartiles::of(&[7.0]).unwrap();
        assert_eq!((q.q1, q.median, q.q3), (7.0, 7.0, 7.0));
        assert_eq!(Quartiles::of(&[]), None);
        assert_eq!(quantile(&[0.0, 10.0], 0.0), 0.0);
        assert_eq!(quantile(&[0.0, 10.0], 1.0), 10.0);
    }

    #[test]
    fn moving_average_spans_the_last_generations() {
        let series: Vec<(u64, f64)> = (0..5).map(|g| (g, g as f64)).collect();
        let ma = trailing_mean(&series, 3);
        // windows {0}, {0,1}, {0,1,2}, {1,2,3}, {2,3,4}
        assert_eq!(ma, vec![(0, 0.0), (1, 0.5), (2, 1.0), (3, 2.0), (4, 3.0)]);
        // A gap in the generations is not filled from further back: at 10 only 8 and 10 are
        // within the last 3 generations.
        let gappy = [(0, 4.0), (8, 2.0), (10, 6.0)];
        assert_eq!(
            trailing_mean(&gappy, 3),
            vec![(0, 4.0), (8, 2.0), (10, 4.0)]
        );
        assert!(trailing_mean(&[], 50).is_empty());
    }
}
