//! Quality and diversity of an archive on a grid over the ground-truth space (spec section
//! 16): the field's QD metrics, computed from the members' ground truths and fitnesses.
//!
//! - Over the archive itself: `max_fitness`, `mean_fitness` and `qd_score` = Σ (f − f_min),
//!   every stored solution a "cell" as in QDax and pyribs. (pyribs subtracts its
//!   `qd_score_offset`: pass f_min; QDax adds its `qd_offset`: pass −f_min.)
//! - On the G × G grid over the task's ground-truth bounds (G = `metrics.grid`, 30 by
//!   default; the AURORA paper's figures use 40): `grid_mean_fitness`, the mean over occupied
//!   cells of each cell's best fitness (AURORA's "Grid Mean Fitness", no offset),
//!   `grid_qd_score` = Σ over occupied cells of (best f − f_min), and `grid_qd_score_norm`,
//!   that divided by G²·(f_max − f_min), in [0, 1]; also `grid_coverage`, the share of the
//!   G² cells occupied (AURORA's `coverage_pos_G`), for any task with a ground truth.
//! - On a 10 × 10 grid, as the AURORA analysis does both: the normalised entropy
//!   −Σ p_c ln p_c / ln 100 of the archive's cell distribution p, and the uniformity
//!   1 − JSD(p, u), the Jensen–Shannon distance (natural logarithms, so in [0, √ln 2]) to
//!   the uniform distribution u over the cells p occupies.
//!
//! A cell is found as the metrics' histograms find their bins: a value outside the bounds
//! falls in no cell, the top edge belongs to the last cell.

use serde::{Deserialize, Serialize};

use crate::task::FitnessBounds;

/// Cells per dimension of the entropy and uniformity grid (the AURORA analysis's).
pub const DIVERSITY_GRID: usize = 10;

/// The metrics' settings (the `[metrics]` table of `config.toml`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricSettings {
    /// Cells per ground-truth dimension of the grid the grid metrics use.
    pub grid: usize,
}

impl Default for MetricSettings {
    fn default() -> Self {
        Self { grid: 30 }
    }
}

/// The largest `metrics.grid` accepted: a 1000 × 1000 grid already has more cells than any
/// archive has members.
pub const MAX_GRID: usize = 1000;

impl MetricSettings {
    /// Checks the grid's size, naming the setting.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_GRID).contains(&self.grid) {
            return Err(format!(
                "metrics.grid must be between 1 and {MAX_GRID} cells per dimension (got {})",
                self.grid
            ));
        }
        Ok(())
    }
}

/// The cell of a value on `[lo, hi]` cut into `cells`, if it lies there. With 30 cells this
/// is the metrics' histogram bin to the bit.
pub(crate) fn cell(v: f64, (lo, hi): (f64, f64), cells: usize) -> Option<usize> {
    if !(lo..=hi).contains(&v) {
        return None;
    }
    Some((((v - lo) / (hi - lo) * cells as f64) as usize).min(cells - 1))
}

/// A square grid over a ground-truth box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub bounds: [(f64, f64); 2],
    /// Cells per dimension.
    pub cells: usize,
}

impl Grid {
    /// The index of the cell holding `p`, row-major, if `p` lies in the box.
    pub fn index(&self, p: &[f64; 2]) -> Option<usize> {
        let x = cell(p[0], self.bounds[0], self.cells)?;
        let y = cell(p[1], self.bounds[1], self.cells)?;
        Some(x * self.cells + y)
    }
}

/// How many members lie in each cell of the G × G grid and of the 10 × 10 one over the same
/// box, kept up to date member by member (as the metrics' histograms are), so that a
/// generation's [`Diversity`] costs O(cells), not O(archive).
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    grid: Grid,
    fine: Vec<u64>,
    coarse: Vec<u64>,
}

impl Occupancy {
    /// No member yet.
    pub fn new(grid: Grid) -> Self {
        Self {
            grid,
            fine: vec![0; grid.cells * grid.cells],
            coarse: vec![0; DIVERSITY_GRID * DIVERSITY_GRID],
        }
    }

    /// The occupancy of these ground truths.
    pub fn of<'a>(grid: Grid, points: impl IntoIterator<Item = &'a [f64; 2]>) -> Self {
        let mut o = Self::new(grid);
        for p in points {
            o.add(p);
        }
        o
    }

    fn coarse_grid(&self) -> Grid {
        Grid {
            cells: DIVERSITY_GRID,
            ..self.grid
        }
    }

    pub fn add(&mut self, p: &[f64; 2]) {
        self.shift(p, 1);
    }

    pub fn remove(&mut self, p: &[f64; 2]) {
        self.shift(p, -1);
    }

    fn shift(&mut self, p: &[f64; 2], by: i64) {
        let bump = |c: &mut u64| *c = c.checked_add_signed(by).expect("occupancy count");
        if let Some(i) = self.grid.index(p) {
            bump(&mut self.fine[i]);
        }
        if let Some(i) = self.coarse_grid().index(p) {
            bump(&mut self.coarse[i]);
        }
    }

    /// Grid coverage, entropy and uniformity; `None` when no member lies in the box.
    pub fn diversity(&self) -> Option<Diversity> {
        let total: u64 = self.coarse.iter().sum();
        if total == 0 {
            return None;
        }
        let occupied = self.fine.iter().filter(|&&c| c > 0).count();
        let p: Vec<f64> = self
            .coarse
            .iter()
            .filter(|&&c| c > 0)
            .map(|&c| c as f64 / total as f64)
            .collect();
        let entropy = -p.iter().map(|p| p * p.ln()).sum::<f64>() / (self.coarse.len() as f64).ln();
        // u is uniform over the occupied cells, so both distributions live on p's support.
        let u = 1.0 / p.len() as f64;
        let kl_to_mean = |a: f64, b: f64| a * (a / ((a + b) / 2.0)).ln();
        let js = p
            .iter()
            .map(|&p| kl_to_mean(p, u) + kl_to_mean(u, p))
            .sum::<f64>()
            / 2.0;
        Some(Diversity {
            grid_coverage: occupied as f64 / self.fine.len() as f64,
            entropy,
            uniformity: 1.0 - js.max(0.0).sqrt(),
        })
    }
}

/// How the archive spreads over the ground-truth space (any task with a ground truth).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diversity {
    /// Share of the G × G grid's cells that hold a member.
    pub grid_coverage: f64,
    /// Normalised entropy of the members' 10 × 10 cell distribution, in [0, 1].
    pub entropy: f64,
    /// 1 − the Jensen–Shannon distance of that distribution to the uniform one over the cells
    /// it occupies.
    pub uniformity: f64,
}

/// The field's fitness metrics of an archive (a task with a fitness).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    pub max_fitness: f64,
    pub mean_fitness: f64,
    /// Σ over members of (f − f_min).
    pub qd_score: f64,
    /// The grid metrics, when the task has a ground truth.
    pub grid: Option<GridQuality>,
}

/// Fitness on the G × G ground-truth grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridQuality {
    /// Mean over occupied cells of the cell's best fitness.
    pub mean_fitness: f64,
    /// Σ over occupied cells of (best f − f_min).
    pub qd_score: f64,
    /// `qd_score` / (G²·(f_max − f_min)).
    pub qd_score_norm: f64,
}

/// The fitness metrics of members given as (ground truth, fitness); the grid ones when a
/// `grid` is given. `None` for an empty archive.
pub fn quality<'a>(
    members: impl Iterator<Item = (&'a [f64; 2], f64)> + Clone,
    bounds: FitnessBounds,
    grid: Option<&Grid>,
) -> Option<Quality> {
    let mut n = 0usize;
    let (mut max, mut sum, mut qd) = (f64::NEG_INFINITY, 0.0, 0.0);
    for (_, f) in members.clone() {
        n += 1;
        max = max.max(f);
        sum += f;
        qd += f - bounds.min;
    }
    if n == 0 {
        return None;
    }
    let grid = grid.map(|grid| {
        let mut best = vec![f64::NEG_INFINITY; grid.cells * grid.cells];
        for (p, f) in members {
            if let Some(i) = grid.index(p) {
                best[i] = best[i].max(f);
            }
        }
        let occupied: Vec<f64> = best.into_iter().filter(|b| b.is_finite()).collect();
        let qd_score: f64 = occupied.iter().map(|b| b - bounds.min).sum();
        let cells = (grid.cells * grid.cells) as f64;
        GridQuality {
            mean_fitness: if occupied.is_empty() {
                f64::NAN
            } else {
                occupied.iter().sum::<f64>() / occupied.len() as f64
            },
            qd_score,
            qd_score_norm: qd_score / (cells * (bounds.max - bounds.min)),
        }
    });
    Some(Quality {
        max_fitness: max,
        mean_fitness: sum / n as f64,
        qd_score: qd,
        grid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const UNIT: [(f64, f64); 2] = [(-1.0, 1.0); 2];

    #[test]
    fn cells_match_the_histogram_bins() {
        for i in 0..=2000 {
            let v = -1.0 + i as f64 / 1000.0;
            let old = (((v + 1.0) / 2.0 * 30.0) as usize).min(29);
            assert_eq!(cell(v, (-1.0, 1.0), 30), Some(old));
        }
        assert_eq!(cell(1.0, (0.0, 1.0), 4), Some(3));
        assert_eq!(cell(0.25, (0.0, 1.0), 4), Some(1));
        assert_eq!(cell(-1e-9, (0.0, 1.0), 4), None);
        assert_eq!(cell(f64::NAN, (0.0, 1.0), 4), None);
    }

    #[test]
    fn diversity_of_hand_made_archives() {
        let grid = Grid {
            bounds: [(0.0, 10.0); 2],
            cells: 5,
        };
        // One point per 10 × 10 cell: entropy 1, uniformity 1, and every 2 × 2 block of
        // the 10 × 10 grid is one cell of the 5 × 5 one.
        let all: Vec<[f64; 2]> = (0..10)
            .flat_map(|i| (0..10).map(move |j| [i as f64 + 0.5, j as f64 + 0.5]))
            .collect();
        let d = Occupancy::of(grid, &all).diversity().unwrap();
        assert_eq!(d.grid_coverage, 1.0);
        assert!((d.entropy - 1.0).abs() < 1e-12, "{d:?}");
        assert!((d.uniformity - 1.0).abs() < 1e-12, "{d:?}");
        // Everything in one cell: entropy 0; p = u on that cell, so uniformity 1.
        let one = [[0.1, 0.1], [0.2, 0.3], [0.9, 0.9]];
        let d = Occupancy::of(grid, &one).diversity().unwrap();
        assert_eq!(
            (d.grid_coverage, d.entropy, d.uniformity),
            (1.0 / 25.0, 0.0, 1.0)
        );
        // Three points in cell A, one in cell B: p = (3/4, 1/4), u = (1/2, 1/2),
        // m = (5/8, 3/8). KL(p‖m) = 3/4 ln(6/5) + 1/4 ln(2/3), KL(u‖m) = 1/2 ln(4/5) +
        // 1/2 ln(4/3); JSD = √((KL(p‖m) + KL(u‖m))/2); entropy = H(3/4, 1/4)/ln 100.
        let two = [[0.5, 0.5], [0.6, 0.5], [0.7, 0.5], [5.5, 5.5]];
        let d = Occupancy::of(grid, &two).diversity().unwrap();
        let kl_p = 0.75 * (1.2f64).ln() + 0.25 * (2.0f64 / 3.0).ln();
        let kl_u = 0.5 * (0.8f64).ln() + 0.5 * (4.0f64 / 3.0).ln();
        let jsd = ((kl_p + kl_u) / 2.0).sqrt();
        assert!((d.uniformity - (1.0 - jsd)).abs() < 1e-12, "{d:?} {jsd}");
        let h = -(0.75 * 0.75f64.ln() + 0.25 * 0.25f64.ln());
        assert!((d.entropy - h / 100f64.ln()).abs() < 1e-12);
        assert_eq!(d.grid_coverage, 2.0 / 25.0);
        // Outside the box: in no cell.
        assert_eq!(Occupancy::of(grid, &[[11.0, 1.0]]).diversity(), None);
        // Removing undoes adding.
        let mut o = Occupancy::of(grid, &two);
        o.add(&[9.0, 9.0]);
        o.remove(&[9.0, 9.0]);
        assert_eq!(o, Occupancy::of(grid, &two));
    }

    #[test]
    fn quality_of_a_hand_made_archive() {
        let bounds = FitnessBounds::new(-10.0, 0.0).unwrap();
        let grid = Grid {
            bounds: UNIT,
            cells: 2,
        };
        // Two members share the lower-left cell (best −1), one is alone in the upper
        // right (−4), one lies outside the box (−2: counted by the archive metrics only).
        let members = [
            ([-0.5, -0.5], -3.0),
            ([-0.6, -0.4], -1.0),
            ([0.5, 0.5], -4.0),
            ([2.0, 0.0], -2.0),
        ];
        let q = quality(members.iter().map(|(p, f)| (p, *f)), bounds, Some(&grid)).unwrap();
        assert_eq!(q.max_fitness, -1.0);
        assert_eq!(q.mean_fitness, -2.5);
        assert_eq!(q.qd_score, 7.0 + 9.0 + 6.0 + 8.0);
        let g = q.grid.unwrap();
        assert_eq!(g.mean_fitness, -2.5);
        assert_eq!(g.qd_score, 9.0 + 6.0);
        assert_eq!(g.qd_score_norm, 15.0 / (4.0 * 10.0));
        // Without a grid only the archive metrics; an empty archive has none.
        let q = quality(members.iter().map(|(p, f)| (p, *f)), bounds, None).unwrap();
        assert_eq!(q.grid, None);
        assert_eq!(quality(std::iter::empty(), bounds, None), None);
    }
}
