//! Two analyses of a learned run's final encoder (spec section 13, thesis Figures 4.10–4.15),
//! each a figure in `DIR/figures/` and a one-line summary.
//!
//! - [`latent_fill`] (Figures 4.10, 4.14): a uniform grid of genotypes through the encoder,
//!   to see how much of the latent space behaviours the task can produce reach, drawn over
//!   the archive.
//! - [`shuffle_test`] (Figures 4.12, 4.15): a few archive members' trajectories encoded as
//!   recorded and with their time steps shuffled. An encoder that reads temporal order puts
//!   the two far apart; one that only sees the set of points puts them together. Reversed
//!   and locally jittered copies ([`Alteration`]) and where each copy lands against the
//!   archive and the latent-fill grid ([`Landing`]) tell an encoder that reads temporal
//!   order (a jittered copy lands near its trajectory, a shuffled one farther) from one
//!   that hashes the sequence (every altered copy lands anywhere).
//!
//! The final encoder of a run is its `model-<generation>.json` with the largest generation:
//! the one that described `archive.csv`.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::style::RGBColor;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::figure::{decimal, decimals_for, save, Layer, Marker, Scatter, Swatch};
use super::run::run_name;
use super::run_dir::{numbered, Archive, RunIdentity};
use super::stats::Quartiles;
use crate::archive::index::NeighbourIndex;
use crate::encoder::model::Model;
use crate::experiment::config::Config;
use crate::files::{atomic_write, format_f64};
use crate::task::SensoryShape;
use crate::UsageError;

/// Genotype-grid points per gene of the latent-fill analysis (the thesis's 150).
pub const DEFAULT_GRID_PER_GENE: usize = 150;
/// The latent-fill bounding box is divided into this many cells along each axis.
pub const FILL_CELLS_PER_AXIS: usize = 30;
/// Controllers of the shuffled-trajectory test.
pub const DEFAULT_SHUFFLE_SAMPLES: usize = 20;

/// The thesis draws the mapped latent space in cyan (Figures 4.12, 4.15).
const GRID_COLOUR: RGBColor = RGBColor(23, 190, 207);
const ARCHIVE_COLOUR: RGBColor = RGBColor(40, 40, 40);
const BACKGROUND_COLOUR: RGBColor = RGBColor(200, 200, 200);
const BOX_COLOUR: RGBColor = RGBColor(120, 120, 120);

/// The smallest axis-aligned box holding a set of latent codes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundingBox {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl BoundingBox {
    /// The box of the finite points; `None` when there are none.
    pub fn of(points: &[[f64; 2]]) -> Option<Self> {
        let mut finite = points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite());
        let first = *finite.next()?;
        Some(finite.fold(
            Self {
                min: first,
                max: first,
            },
            |b, p| Self {
                min: [b.min[0].min(p[0]), b.min[1].min(p[1])],
                max: [b.max[0].max(p[0]), b.max[1].max(p[1])],
            },
        ))
    }

    /// The (column, row) of the cell holding `p` when the box is divided into `n` × `n`
    /// equal cells; `None` outside the box. Cells are closed below and open above, except
    /// the last, which holds the box's upper edge. An axis of zero width is one cell.
    pub fn cell(&self, p: [f64; 2], n: usize) -> Option<(usize, usize)> {
        let axis = |k: usize| -> Option<usize> {
            let (lo, hi, v) = (self.min[k], self.max[k], p[k]);
            if !(lo <= v && v <= hi) {
                return None;
            }
            let span = hi - lo;
            if span <= 0.0 {
                return Some(0);
            }
            // Multiplying before dividing keeps boundaries exact: with lo = 0, hi = 30 and
            // n = 30, v = 3 gives 3·30/30 = 3, not floor(0.1·30) = 2.
            Some((((v - lo) * n as f64 / span).floor() as usize).min(n - 1))
        };
        Some((axis(0)?, axis(1)?))
    }
}

/// How much of a bounding box a set of points fills.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cover {
    pub bounding_box: BoundingBox,
    pub cells_per_axis: usize,
    /// Cells holding at least one point.
    pub covered: usize,
}

impl Cover {
    /// The points of `points` in `bounding_box`, counted in its `n` × `n` cells; points
    /// outside the box, or not finite, are left out.
    pub fn of(points: &[[f64; 2]], bounding_box: BoundingBox, n: usize) -> Self {
        assert!(n > 0, "a box needs at least one cell per axis");
        let mut hit = vec![false; n * n];
        for &p in points {
            if let Some((column, row)) = bounding_box.cell(p, n) {
                hit[row * n + column] = true;
            }
        }
        Self {
            bounding_box,
            cells_per_axis: n,
            covered: hit.iter().filter(|&&h| h).count(),
        }
    }

    pub fn cells(&self) -> usize {
        self.cells_per_axis * self.cells_per_axis
    }

    /// Covered cells over all cells.
    pub fn fraction(&self) -> f64 {
        self.covered as f64 / self.cells() as f64
    }
}

/// The result of [`latent_fill`].
#[derive(Clone, Debug, PartialEq)]
pub struct LatentFill {
    /// Genotypes of the grid (per_gene²).
    pub genotypes: usize,
    /// Live grid genotypes, each encoded to one latent point.
    pub grid_points: usize,
    /// Grid genotypes that are dead throws, skipped.
    pub dead: usize,
    /// Generation of the model file used (the run's final encoder).
    pub model_generation: u64,
    /// How the grid's codes fill their own bounding box, in
    /// [`FILL_CELLS_PER_AXIS`]² cells: the fraction of latent area they cover.
    pub grid_cover: Cover,
    /// Members of `archive.csv`.
    pub archive_size: usize,
    /// The cells of the same box (the grid's) holding an archive member's descriptor, for
    /// comparison: how much of what the task can reach the search found.
    pub archive_cover: Cover,
    /// The figure files written.
    pub figures: Vec<PathBuf>,
}

impl fmt::Display for LatentFill {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "latent fill: {} grid points cover {:.3} of the latent bounding box ({} of {} cells)",
            self.grid_points,
            self.grid_cover.fraction(),
            self.grid_cover.covered,
            self.grid_cover.cells()
        )
    }
}

/// Latent-space filling (thesis Figures 4.10, 4.14): passes a uniform grid of `per_gene` ×
/// `per_gene` genotypes over the gene bounds ([`DEFAULT_GRID_PER_GENE`] in the thesis)
/// through the run's final encoder, skipping dead throws, and draws
/// `DIR/figures/latent-fill.{png,svg}`: the grid's latent codes with the archive's
/// descriptors (`bd0`, `bd1`) over them. The covered fraction is measured in the bounding
/// box of the grid's own codes, divided into 30 × 30 cells: the share of cells that hold at
/// least one grid code. Needs a learned variant; a task with more than two genes gets
/// `per_gene²` uniform random genotypes instead of the grid.
pub fn latent_fill(dir: &Path, per_gene: usize) -> Result<LatentFill> {
    if per_gene < 2 {
        return Err(UsageError(format!(
            "latent-fill needs at least 2 grid points per gene (got {per_gene})"
        ))
        .into());
    }
    let run = LearnedRun::open(dir, "latent-fill")?;
    let config = run.config.as_ref().ok_or_else(|| {
        UsageError(format!(
            "latent-fill passes a genotype design through the task's simulator, and {} is a run of a task of the caller's own, which aurora cannot simulate; encode your own design's trajectories with the run's model (aurora encode, or Encoder.encode in Python)",
            dir.display()
        ))
    })?;
    let (genotypes, codes) = design_codes(&run, config, per_gene)?;
    let bounding_box = BoundingBox::of(&codes).with_context(|| {
        format!(
            "latent-fill: no grid genotype of {} gives a live throw with a finite latent code",
            dir.display()
        )
    })?;
    let grid_cover = Cover::of(&codes, bounding_box, FILL_CELLS_PER_AXIS);
    let archive_cover = Cover::of(&run.archive.descriptor, bounding_box, FILL_CELLS_PER_AXIS);

    let mut scatter = Scatter::latent_layers(
        format!(
            "Latent filling: {}, model of generation {}",
            run_name(&run.id),
            run.model_generation
        ),
        vec![
            Layer {
                marker: Marker::dot_for(codes.len()),
                colours: vec![GRID_COLOUR; codes.len()],
                points: codes.clone(),
            },
            Layer {
                marker: Marker::Dot(2),
                colours: vec![ARCHIVE_COLOUR; run.archive.descriptor.len()],
                points: run.archive.descriptor.clone(),
            },
        ],
    );
    let (lo, hi) = (bounding_box.min, bounding_box.max);
    let corners = [
        [lo[0], lo[1]],
        [hi[0], lo[1]],
        [hi[0], hi[1]],
        [lo[0], hi[1]],
    ];
    scatter.segments = (0..4)
        .map(|i| (corners[i], corners[(i + 1) % 4], BOX_COLOUR))
        .collect();
    scatter.legend = vec![
        (
            format!(
                "{per_gene} × {per_gene} genotype grid ({} live)",
                codes.len()
            ),
            Swatch::Marker(Marker::Dot(4), GRID_COLOUR),
        ),
        (
            format!("archive ({} members)", run.archive.descriptor.len()),
            Swatch::Marker(Marker::Dot(4), ARCHIVE_COLOUR),
        ),
        (
            format!(
                "grid's box: {} of {} cells filled",
                grid_cover.covered,
                grid_cover.cells()
            ),
            Swatch::Line(BOX_COLOUR),
        ),
    ];
    let figures = save(&scatter, &run.figures_dir()?, "latent-fill")?;
    Ok(LatentFill {
        genotypes,
        grid_points: codes.len(),
        dead: genotypes - codes.len(),
        model_generation: run.model_generation,
        grid_cover,
        archive_size: run.archive.descriptor.len(),
        archive_cover,
        figures,
    })
}

/// The latent-fill design of a run of a built-in task: `per_gene` × `per_gene` genotypes
/// (two genes) or as many uniform random ones, through the task and the run's final
/// encoder, dead throws skipped. The number of genotypes, and the live ones' codes.
fn design_codes(
    run: &LearnedRun,
    config: &Config,
    per_gene: usize,
) -> Result<(usize, Vec<[f64; 2]>)> {
    let task = config.task();
    // A task with more genes than two has no full grid: as many uniform random genotypes
    // as the two-gene grid would have.
    let size = if task.genotype_len() == 2 {
        per_gene
    } else {
        per_gene.saturating_mul(per_gene)
    };
    let count = task.design_len(size) as u128;
    let need = crate::search::memory::genotypes("--per-gene", count, &config.search, &*task);
    crate::search::memory::check([need]).map_err(UsageError)?;
    let grid = task.design(size, config.search.seed);
    let encode = run.model.encoder();
    let codes = grid
        .par_iter()
        .filter_map(|genes| task.evaluate(genes))
        .map(|evaluation| plane(&encode(&evaluation.sensory).latent))
        .collect();
    Ok((grid.len(), codes))
}

/// One controller of the shuffled-trajectory test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShuffledPair {
    /// Which sample it is: the archive member (row of `archive.csv`, from 0) in
    /// [`shuffle_test`].
    pub member: usize,
    /// Descriptor of the trajectory as recorded.
    pub true_descriptor: [f64; 2],
    /// Descriptor of the same trajectory with its time steps shuffled.
    pub shuffled_descriptor: [f64; 2],
    /// Descriptor of the trajectory with its time steps last to first.
    pub reversed_descriptor: [f64; 2],
    /// Descriptor of the trajectory with its neighbouring time steps swapped
    /// ([`jittered_order`]).
    pub jittered_descriptor: [f64; 2],
}

impl ShuffledPair {
    /// Euclidean distance between the true and the shuffled descriptors.
    pub fn distance(&self) -> f64 {
        distance(self.true_descriptor, self.shuffled_descriptor)
    }

    /// The descriptor of one version of the trajectory.
    pub fn descriptor(&self, alteration: Alteration) -> [f64; 2] {
        match alteration {
            Alteration::Recorded => self.true_descriptor,
            Alteration::Shuffled => self.shuffled_descriptor,
            Alteration::Reversed => self.reversed_descriptor,
            Alteration::Jittered => self.jittered_descriptor,
        }
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The versions of a trajectory the shuffle test encodes. An encoder that reads temporal
/// order moves a jittered copy little (each point moves by one step; the path at any larger
/// scale stays) and a shuffled or reversed one far; one blind to order moves none; a frozen
/// encoder that hashes the sequence (`lstm-thesis-code`'s random LSTM) sends every altered
/// copy, jittered included, somewhere unrelated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alteration {
    /// As recorded.
    Recorded,
    /// Time steps in a random order other than the recorded one ([`shuffled_order`]).
    Shuffled,
    /// Time steps last to first.
    Reversed,
    /// Neighbouring time steps swapped ([`jittered_order`]).
    Jittered,
}

impl Alteration {
    /// Every version, in the order of [`ShuffleTest::landings`] and the report.
    pub const ALL: [Self; 4] = [
        Self::Recorded,
        Self::Shuffled,
        Self::Reversed,
        Self::Jittered,
    ];

    /// The name in `shuffle.csv` and the report.
    pub fn name(self) -> &'static str {
        match self {
            Self::Recorded => "recorded",
            Self::Shuffled => "shuffled",
            Self::Reversed => "reversed",
            Self::Jittered => "jittered",
        }
    }
}

/// Where one version of one sample's trajectory lands in the latent plane. Distances are
/// over the archive's median nearest-neighbour spacing ([`ShuffleTest::neighbour_distance`]),
/// so 1 is the gap between neighbouring archive members.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landing {
    /// The sample ([`ShuffledPair::member`]).
    pub member: usize,
    pub alteration: Alteration,
    pub descriptor: [f64; 2],
    /// To the descriptor of the trajectory as recorded (0 for that one).
    pub to_recorded: f64,
    /// To the nearest archive member's descriptor (the sample's own member included: a copy
    /// that lands on its trajectory is on mapped ground).
    pub to_archive: f64,
    /// To the nearest code of the latent-fill grid, what the task can produce; `None`
    /// without a grid.
    pub to_grid: Option<f64>,
    /// Inside the bounding box of the grid's codes; `None` without a grid.
    pub in_grid_box: Option<bool>,
}

/// The result of [`shuffle_test`].
#[derive(Clone, Debug, PartialEq)]
pub struct ShuffleTest {
    /// One per controller, in the order drawn.
    pub pairs: Vec<ShuffledPair>,
    /// Median over the controllers of [`ShuffledPair::distance`].
    pub median_distance: f64,
    /// Mean over the controllers of [`ShuffledPair::distance`].
    pub mean_distance: f64,
    /// Members of the archive.
    pub archive_size: usize,
    /// The archive's typical spacing: the median over its members of the distance to the
    /// nearest other member, in descriptor space.
    pub neighbour_distance: f64,
    /// `median_distance / neighbour_distance`: above 1, shuffling moves a descriptor
    /// farther than the gap between neighbouring archive members. Infinite (or NaN) when
    /// most members share a descriptor with another.
    pub ratio: f64,
    /// Every version of every pair's trajectory ([`Alteration::ALL`] for each pair, in pair
    /// order).
    pub landings: Vec<Landing>,
    /// Codes of the latent-fill grid the landings were compared with (`None` without one).
    pub grid_points: Option<usize>,
    /// Generation of the model file used (0 for [`shuffle_with`]).
    pub model_generation: u64,
    /// The files written: the figure and `shuffle.csv` (none from [`shuffle_with`]).
    pub figures: Vec<PathBuf>,
}

impl ShuffleTest {
    /// The smallest of the pairs' distances (infinite without pairs): 0 when some
    /// trajectory's shuffled copy has its descriptor (thesis Fig 4.15's overlapping point).
    pub fn closest_distance(&self) -> f64 {
        self.pairs
            .iter()
            .map(ShuffledPair::distance)
            .fold(f64::INFINITY, f64::min)
    }

    /// The landings of one version, in pair order.
    pub fn landings_of(&self, alteration: Alteration) -> impl Iterator<Item = &Landing> {
        self.landings
            .iter()
            .filter(move |l| l.alteration == alteration)
    }

    /// `shuffle.csv`: one row per landing, distances over the archive's spacing; `to_grid`
    /// and `in_grid_box` (1 or 0) empty without a grid.
    pub fn landings_csv(&self) -> String {
        let mut out =
            String::from("member,version,bd0,bd1,to_recorded,to_archive,to_grid,in_grid_box\n");
        for l in &self.landings {
            out.push_str(&format!(
                "{},{},{},{},{},{},{},{}\n",
                l.member,
                l.alteration.name(),
                format_f64(l.descriptor[0]),
                format_f64(l.descriptor[1]),
                format_f64(l.to_recorded),
                format_f64(l.to_archive),
                l.to_grid.map(format_f64).unwrap_or_default(),
                l.in_grid_box
                    .map(|b| u8::from(b).to_string())
                    .unwrap_or_default()
            ));
        }
        out
    }
}

impl fmt::Display for ShuffleTest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "shuffle test: median distance between true and shuffled descriptors {} = {} x the archive's median nearest-neighbour distance {} ({} controllers; the closest pair {} apart)",
            significant(self.median_distance),
            significant(self.ratio),
            significant(self.neighbour_distance),
            self.pairs.len(),
            significant(self.closest_distance())
        )?;
        // One line per version: medians over the pairs, in units of the archive's spacing.
        for alteration in Alteration::ALL {
            let landings: Vec<&Landing> = self.landings_of(alteration).collect();
            if landings.is_empty() {
                continue;
            }
            let median =
                |v: Vec<f64>| significant(Quartiles::of(&v).map_or(f64::NAN, |q| q.median));
            let mut parts = Vec::new();
            if alteration != Alteration::Recorded {
                parts.push(format!(
                    "to the recorded descriptor {}",
                    median(landings.iter().map(|l| l.to_recorded).collect())
                ));
                parts.push(format!(
                    "to the nearest archive member {}",
                    median(landings.iter().map(|l| l.to_archive).collect())
                ));
            }
            if let Some(points) = self.grid_points {
                let inside = landings
                    .iter()
                    .filter(|l| l.in_grid_box == Some(true))
                    .count();
                parts.push(format!(
                    "to the nearest of the {points} latent-fill grid codes {}; {inside} of {} inside the grid's box",
                    median(landings.iter().filter_map(|l| l.to_grid).collect()),
                    landings.len()
                ));
            }
            if !parts.is_empty() {
                write!(
                    f,
                    "\n  {}: median distance, in spacings, {}",
                    alteration.name(),
                    parts.join(", ")
                )?;
            }
        }
        Ok(())
    }
}

/// About three significant digits, as the figures' tick labels.
fn significant(v: f64) -> String {
    if v.is_finite() {
        decimal(v, decimals_for(v))
    } else {
        v.to_string()
    }
}

/// The first two latent dimensions, the plane the figures show (a 1-D latent on the x
/// axis).
fn plane(latent: &[f64]) -> [f64; 2] {
    [latent[0], latent.get(1).copied().unwrap_or(0.0)]
}

/// The shuffled-trajectory test (thesis Figures 4.12, 4.15): draws `samples`
/// ([`DEFAULT_SHUFFLE_SAMPLES`] by default) distinct archive members with a ChaCha8 random
/// number generator seeded by `seed` (all of them when the archive is smaller),
/// re-evaluates their genes for their trajectories, and runs [`shuffle_with`] with the
/// run's final encoder and the archive's descriptors. With `grid_per_gene`, the landings
/// are also measured against the codes of [`latent_fill`]'s design of that size (a run of a
/// built-in task; a run of a caller's own task has none, and gets no grid columns). Draws
/// `DIR/figures/shuffle.{png,svg}`: the archive in grey, and for each controller, in its own
/// colour, a dot at the true trajectory's descriptor, a cross at the shuffled one's and a
/// line between them; and writes every landing to `DIR/figures/shuffle.csv`
/// ([`ShuffleTest::landings_csv`]).
pub fn shuffle_test(
    dir: &Path,
    samples: usize,
    seed: u64,
    grid_per_gene: Option<usize>,
) -> Result<ShuffleTest> {
    if samples == 0 {
        return Err(UsageError("the shuffle test needs at least 1 sample".into()).into());
    }
    if let Some(per_gene @ 0..2) = grid_per_gene {
        return Err(UsageError(format!(
            "the shuffle test's latent-fill grid needs at least 2 points per gene (got {per_gene}); --per-gene 0 leaves the grid out"
        ))
        .into());
    }
    let run = LearnedRun::open(dir, "shuffle")?;
    let archive = &run.archive;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let drawn = rand::seq::index::sample(
        &mut rng,
        archive.genes.len(),
        samples.min(archive.genes.len()),
    );
    // A built-in task is simulated again; a caller's task's run saved its sensory data.
    let trajectories = match &run.config {
        Some(config) => {
            let task = config.task();
            drawn
                .iter()
                .map(|member| {
                    let evaluation = task.evaluate(&archive.genes[member]).with_context(|| {
                        format!(
                            "{}: member {member} (line {}) is a dead throw when re-evaluated; was the archive written with this config.toml?",
                            dir.join("archive.csv").display(),
                            member + 2
                        )
                    })?;
                    Ok((member, evaluation.sensory))
                })
                .collect::<Result<Vec<_>>>()?
        }
        None => {
            let saved = saved_sensory(&dir.join("sensory.csv"), archive.genes.len())?;
            drawn.iter().map(|m| (m, saved[m].clone())).collect()
        }
    };
    let grid = match (&run.config, grid_per_gene) {
        (Some(config), Some(per_gene)) => Some(design_codes(&run, config, per_gene)?.1),
        _ => None,
    };
    let encode = run.model.encoder();
    let mut test = shuffle_with(
        &trajectories,
        run.model.scaler.shape(),
        &archive.descriptor,
        grid.as_deref(),
        |t| plane(&encode(t).latent),
        &mut rng,
    )
    .with_context(|| format!("shuffle test of {}", dir.display()))?;
    test.model_generation = run.model_generation;

    let n = test.pairs.len();
    let colours: Vec<RGBColor> = (0..n)
        .map(|i| {
            let c = colorous::TURBO.eval_continuous((i as f64 + 0.5) / n as f64);
            RGBColor(c.r, c.g, c.b)
        })
        .collect();
    let mut scatter = Scatter::latent_layers(
        format!(
            "Shuffled trajectories: {}, model of generation {}",
            run_name(&run.id),
            run.model_generation
        ),
        vec![
            Layer {
                marker: Marker::dot_for(archive.descriptor.len()),
                colours: vec![BACKGROUND_COLOUR; archive.descriptor.len()],
                points: archive.descriptor.clone(),
            },
            Layer {
                marker: Marker::Dot(5),
                colours: colours.clone(),
                points: test.pairs.iter().map(|p| p.true_descriptor).collect(),
            },
            Layer {
                marker: Marker::Cross(6),
                colours: colours.clone(),
                points: test.pairs.iter().map(|p| p.shuffled_descriptor).collect(),
            },
        ],
    );
    scatter.segments = test
        .pairs
        .iter()
        .zip(&colours)
        .map(|(p, &c)| (p.true_descriptor, p.shuffled_descriptor, c))
        .collect();
    scatter.legend = vec![
        (
            format!("archive ({} members)", archive.descriptor.len()),
            Swatch::Marker(Marker::Dot(4), BACKGROUND_COLOUR),
        ),
        (
            "true trajectory".into(),
            Swatch::Marker(Marker::Dot(5), ARCHIVE_COLOUR),
        ),
        (
            "time-shuffled trajectory".into(),
            Swatch::Marker(Marker::Cross(6), ARCHIVE_COLOUR),
        ),
    ];
    let out = run.figures_dir()?;
    test.figures = save(&scatter, &out, "shuffle")?;
    let csv = out.join("shuffle.csv");
    atomic_write(&csv, test.landings_csv().as_bytes())?;
    test.figures.push(csv);
    Ok(test)
}

/// The computation of [`shuffle_test`] without a run directory. Each sample is (a label
/// kept as [`ShuffledPair::member`], a trajectory of `shape`); each trajectory gets its own
/// random non-identity order of its time steps ([`time_shuffle`]), drawn from `rng` in
/// sample order, and it, its shuffled, reversed and jittered copies are passed through
/// `encode`. `archive` holds the descriptors whose nearest-neighbour spacing the distances
/// are compared with (at least 2); `grid`, when given (not empty), the latent-fill codes
/// the landings are also measured against.
pub fn shuffle_with<E, R>(
    samples: &[(usize, Vec<f64>)],
    shape: SensoryShape,
    archive: &[[f64; 2]],
    grid: Option<&[[f64; 2]]>,
    encode: E,
    rng: &mut R,
) -> Result<ShuffleTest>
where
    E: Fn(&[f64]) -> [f64; 2],
    R: Rng,
{
    anyhow::ensure!(!samples.is_empty(), "no trajectories to shuffle");
    let neighbour_distance = median_nearest_neighbour_distance(archive)?;
    let grid = match grid {
        Some(codes) => {
            let bounding_box = BoundingBox::of(codes)
                .context("the latent-fill grid has no finite code to compare with")?;
            Some((nearest_index(codes), bounding_box, codes.len()))
        }
        None => None,
    };
    let archive_index = nearest_index(archive);
    let reversed: Vec<usize> = (0..shape.steps).rev().collect();
    let jittered = jittered_order(shape.steps);
    let pairs = samples
        .iter()
        .map(|(member, trajectory)| {
            anyhow::ensure!(
                trajectory.len() == shape.len() && shape.steps >= 2,
                "sample {member}: a trajectory of {} values is not {} steps of {} channels, at least 2 steps",
                trajectory.len(),
                shape.steps,
                shape.channels
            );
            let order = shuffled_order(shape.steps, rng);
            let code = |order: &[usize]| encode(&time_shuffle(trajectory, shape, order));
            Ok(ShuffledPair {
                member: *member,
                true_descriptor: encode(trajectory),
                shuffled_descriptor: code(&order),
                reversed_descriptor: code(&reversed),
                jittered_descriptor: code(&jittered),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let nearest = |index: &NeighbourIndex, p: [f64; 2]| {
        index.nearest(&p, 1, None).first().map_or(f64::NAN, |n| n.0) / neighbour_distance
    };
    let landings = pairs
        .iter()
        .flat_map(|pair| {
            Alteration::ALL.map(|alteration| {
                let descriptor = pair.descriptor(alteration);
                Landing {
                    member: pair.member,
                    alteration,
                    descriptor,
                    to_recorded: distance(descriptor, pair.true_descriptor) / neighbour_distance,
                    to_archive: nearest(&archive_index, descriptor),
                    to_grid: grid
                        .as_ref()
                        .map(|(index, _, _)| nearest(index, descriptor)),
                    in_grid_box: grid
                        .as_ref()
                        .map(|(_, b, _)| b.cell(descriptor, 1).is_some()),
                }
            })
        })
        .collect();
    let distances: Vec<f64> = pairs.iter().map(ShuffledPair::distance).collect();
    let median_distance = Quartiles::of(&distances)
        .expect("at least one sample")
        .median;
    let mean_distance = distances.iter().sum::<f64>() / distances.len() as f64;
    Ok(ShuffleTest {
        pairs,
        median_distance,
        mean_distance,
        archive_size: archive.len(),
        neighbour_distance,
        ratio: median_distance / neighbour_distance,
        landings,
        grid_points: grid.map(|(_, _, points)| points),
        model_generation: 0,
        figures: Vec::new(),
    })
}

fn nearest_index(points: &[[f64; 2]]) -> NeighbourIndex {
    let mut index = NeighbourIndex::new(2);
    for p in points {
        index.push(p);
    }
    index
}

/// Neighbouring time steps swapped, 1, 0, 3, 2, … (the last stays where `steps` is odd):
/// every point moves by one step and the path keeps its shape at any larger scale.
pub fn jittered_order(steps: usize) -> Vec<usize> {
    (0..steps)
        .map(|t| {
            if t % 2 == 0 {
                (t + 1).min(steps - 1)
            } else {
                t - 1
            }
        })
        .collect()
}

/// A uniformly random order of `steps` time steps other than the recorded one (which would
/// test nothing); `steps` ≥ 2.
pub fn shuffled_order<R: Rng>(steps: usize, rng: &mut R) -> Vec<usize> {
    assert!(steps >= 2, "one time step has no other order");
    let identity: Vec<usize> = (0..steps).collect();
    let mut order = identity.clone();
    while order == identity {
        order.shuffle(rng);
    }
    order
}

/// `trajectory` (of `shape`) with its time steps in `order`: step t of the result is step
/// `order[t]` of the input, in every channel, so every recorded point is kept and only their
/// sequence changes.
pub fn time_shuffle(trajectory: &[f64], shape: SensoryShape, order: &[usize]) -> Vec<f64> {
    assert_eq!(order.len(), shape.steps, "one index per time step");
    let mut out = vec![0.0; trajectory.len()];
    for (t, &from) in order.iter().enumerate() {
        for c in 0..shape.channels {
            out[shape.index(t, c)] = trajectory[shape.index(from, c)];
        }
    }
    out
}

/// A caller's task's run's saved sensory data in `path` (`sensory.csv`, or a snapshot's
/// `archives/g<G>-sensory.csv`), one row per member of the `members` rows of its archive.
pub(crate) fn saved_sensory(path: &Path, members: usize) -> Result<Vec<Vec<f64>>> {
    let table = super::table::Table::read(path)?;
    let columns = (0..)
        .map(|i| format!("s{i}"))
        .take_while(|name| table.has(name))
        .map(|name| table.numbers(&name))
        .collect::<Result<Vec<_>>>()?;
    anyhow::ensure!(
        table.len() == members,
        "{} has {} rows for the {members} members of its archive",
        path.display(),
        table.len()
    );
    Ok((0..members)
        .map(|row| columns.iter().map(|c| c[row]).collect())
        .collect())
}

/// The median over `points` of the distance from each to the nearest other point; needs at
/// least 2 points.
pub fn median_nearest_neighbour_distance(points: &[[f64; 2]]) -> Result<f64> {
    anyhow::ensure!(
        points.len() >= 2,
        "the archive has {} member(s); a nearest-neighbour distance needs at least 2",
        points.len()
    );
    let distances = neighbour_spacings(points, 1);
    Ok(Quartiles::of(&distances).expect("at least 2 points").median)
}

/// Each point's mean Euclidean distance to its `k` nearest other points (at least one other
/// point; fewer than `k` are averaged when there are fewer).
pub(crate) fn neighbour_spacings(points: &[[f64; 2]], k: usize) -> Vec<f64> {
    let index = nearest_index(points);
    points
        .iter()
        .enumerate()
        .map(|(slot, p)| {
            let near = index.nearest(p, k, Some(slot));
            near.iter().map(|(d, _)| d).sum::<f64>() / near.len() as f64
        })
        .collect()
}

/// What both analyses read from a learned run's directory.
struct LearnedRun {
    dir: PathBuf,
    id: RunIdentity,
    /// The configuration (`None` for a run of a caller's own task).
    config: Option<Config>,
    model: Model,
    model_generation: u64,
    /// `archive.csv`, with descriptors.
    archive: Archive,
}

impl LearnedRun {
    /// Reads `config.toml`, the final model and `archive.csv`; `analysis` names the command
    /// in the error for a run without an encoder.
    fn open(dir: &Path, analysis: &str) -> Result<Self> {
        let id = RunIdentity::read(dir)?;
        if !matches!(id.variant.as_str(), "incremental" | "pretrained") {
            return Err(UsageError(format!(
                "{analysis} needs a learned variant (incremental or pretrained); {} is {}",
                dir.display(),
                id.variant
            ))
            .into());
        }
        let path = dir.join("config.toml");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        // A caller's task's run has no configuration aurora can run (its [own_task] table).
        let config = match id.own_task {
            Some(_) => None,
            None => Some(
                Config::parse(&text).map_err(|e| UsageError(format!("{}: {e}", path.display())))?,
            ),
        };
        let (model_generation, model_path) = final_model(dir)?;
        let model = Model::load(&model_path)?;
        let archive = Archive::read(&dir.join("archive.csv"), true)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            id,
            config,
            model,
            model_generation,
            archive,
        })
    }

    fn figures_dir(&self) -> Result<PathBuf> {
        let out = self.dir.join("figures");
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create {}", out.display()))?;
        Ok(out)
    }
}

/// The run's `model-<generation>.json` with the largest generation, and that generation.
fn final_model(dir: &Path) -> Result<(u64, PathBuf)> {
    numbered(dir, "model-", ".json")?.pop().ok_or_else(|| {
        UsageError(format!(
            "{} has no model-<generation>.json file, so no encoder to analyse (an incremental run without train_initial saves its first at its first retraining)",
            dir.display()
        ))
        .into()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Layout;

    /// A trajectory of `steps` time steps with distinct values: x_t = a + t, y_t = b − t².
    fn trajectory(steps: usize, a: f64, b: f64) -> Vec<f64> {
        let xs = (0..steps).map(|t| a + t as f64);
        let ys = (0..steps).map(|t| b - (t * t) as f64);
        xs.chain(ys).collect()
    }

    #[test]
    fn cover_counts_the_cells_of_a_known_sub_grid() {
        // Box [0, 30]² (from the corners), so the 30 × 30 cells are unit squares.
        let mut points = vec![[0.0, 0.0], [30.0, 30.0]];
        // Cell centres of columns 0, 2, …, 18 and rows 0, 3, …, 18: 10 × 7 = 70 cells, the
        // first of them also holding the corner (0, 0), each point given twice.
        for i in 0..10 {
            for j in 0..7 {
                let p = [2.0 * i as f64 + 0.5, 3.0 * j as f64 + 0.5];
                points.push(p);
                points.push(p);
            }
        }
        // On a cell boundary: belongs to the cell above it, (10, 29), not yet covered.
        points.push([10.0, 29.0]);
        points.push([f64::NAN, 1.0]);
        let bounding_box = BoundingBox::of(&points).unwrap();
        assert_eq!(
            bounding_box,
            BoundingBox {
                min: [0.0, 0.0],
                max: [30.0, 30.0]
            }
        );
        // 70 + the corner (29, 29) + the boundary point (10, 29).
        let cover = Cover::of(&points, bounding_box, 30);
        assert_eq!((cover.covered, cover.cells()), (72, 900));
        assert_eq!(cover.fraction(), 72.0 / 900.0);
        assert_eq!(bounding_box.cell([3.0, 30.0], 30), Some((3, 29)));
        assert_eq!(bounding_box.cell([30.5, 3.0], 30), None);
        // Outside the box counts nothing; the grid's box is given, not the archive's.
        let other = Cover::of(&[[31.0, 0.0], [-1.0, 5.0]], bounding_box, 30);
        assert_eq!(other.covered, 0);
    }

    #[test]
    fn cover_of_a_point_or_a_line() {
        let same = [[2.0, -1.0]; 5];
        let b = BoundingBox::of(&same).unwrap();
        assert_eq!(Cover::of(&same, b, 30).covered, 1);
        // A vertical line through 4 of 10 rows: a zero-width x axis is one column.
        let line = [[1.0, 0.0], [1.0, 0.35], [1.0, 0.7], [1.0, 1.0]];
        let b = BoundingBox::of(&line).unwrap();
        assert_eq!(b.cell([1.0, 0.35], 10), Some((0, 3)));
        assert_eq!(Cover::of(&line, b, 10).covered, 4);
        assert_eq!(BoundingBox::of(&[]), None);
        assert_eq!(BoundingBox::of(&[[f64::INFINITY, 0.0]]), None);
    }

    /// The ballistic task's layout, 50 points as x and y blocks.
    const BLOCKS: SensoryShape = SensoryShape::points(Layout::Blocks);

    #[test]
    fn time_shuffle_moves_whole_points() {
        let t = trajectory(50, 0.0, 100.0);
        let reversed: Vec<usize> = (0..50).rev().collect();
        let s = time_shuffle(&t, BLOCKS, &reversed);
        for step in 0..50 {
            assert_eq!((s[step], s[50 + step]), (t[49 - step], t[50 + 49 - step]));
        }
        let blocks = SensoryShape { steps: 3, ..BLOCKS };
        let small = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0];
        assert_eq!(
            time_shuffle(&small, blocks, &[2, 0, 1]),
            vec![3.0, 1.0, 2.0, 30.0, 10.0, 20.0]
        );
        // Interleaved (x0, y0, x1, y1, …), as air-hockey records: whole points move too.
        let interleaved = SensoryShape {
            layout: Layout::Interleaved,
            ..blocks
        };
        let small = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0];
        assert_eq!(
            time_shuffle(&small, interleaved, &[2, 0, 1]),
            vec![3.0, 30.0, 1.0, 10.0, 2.0, 20.0]
        );
    }

    #[test]
    fn shuffled_orders_are_permutations_other_than_the_identity() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // Two steps have one other order, so it must be drawn every time.
        for _ in 0..20 {
            assert_eq!(shuffled_order(2, &mut rng), vec![1, 0]);
        }
        let order = shuffled_order(50, &mut rng);
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_ne!(order, sorted);
    }

    #[test]
    fn nearest_neighbour_median_is_known() {
        // Nearest-neighbour distances 1, 1, 2, 2: median 1.5.
        let points = [[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [3.0, 2.0]];
        assert_eq!(median_nearest_neighbour_distance(&points).unwrap(), 1.5);
        // Coinciding members are each other's nearest, at distance 0.
        let twins = [[1.0, 1.0], [1.0, 1.0], [5.0, 1.0]];
        assert_eq!(median_nearest_neighbour_distance(&twins).unwrap(), 0.0);
        let e = median_nearest_neighbour_distance(&[[0.0, 0.0]]).unwrap_err();
        assert!(e.to_string().contains("needs at least 2"), "{e}");
    }

    fn samples() -> Vec<(usize, Vec<f64>)> {
        (0..7)
            .map(|i| (10 * i, trajectory(50, i as f64, 3.0 * i as f64)))
            .collect()
    }

    const ARCHIVE: [[f64; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [3.0, 2.0]];

    #[test]
    fn an_order_blind_encoder_puts_shuffled_trajectories_on_the_true_ones() {
        // Sums of the sorted blocks: the same values in any order give the same bits.
        let blind = |t: &[f64]| -> [f64; 2] {
            let sorted_sum = |block: &[f64]| {
                let mut b = block.to_vec();
                b.sort_by(f64::total_cmp);
                b.iter().sum::<f64>() / b.len() as f64
            };
            [sorted_sum(&t[..50]), sorted_sum(&t[50..])]
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let test = shuffle_with(&samples(), BLOCKS, &ARCHIVE, None, blind, &mut rng).unwrap();
        assert_eq!(test.pairs.len(), 7);
        let members: Vec<usize> = test.pairs.iter().map(|p| p.member).collect();
        assert_eq!(members, vec![0, 10, 20, 30, 40, 50, 60]);
        // Sample i: x mean i + 24.5, y mean 3i − (0² + … + 49²)/50 = 3i − 808.5.
        assert_eq!(test.pairs[2].true_descriptor, [26.5, 6.0 - 808.5]);
        assert!(test.pairs.iter().all(|p| p.distance() == 0.0));
        // Blind to order: every version of a trajectory has its code.
        assert!(test.landings.iter().all(|l| l.to_recorded == 0.0));
        assert_eq!(
            (test.median_distance, test.mean_distance, test.ratio),
            (0.0, 0.0, 0.0)
        );
        assert_eq!((test.neighbour_distance, test.archive_size), (1.5, 4));
    }

    #[test]
    fn an_order_sensitive_encoder_separates_them() {
        // x₀ and y₁ of the trajectory: any order that moves step 0 or 1 moves the code.
        let sensitive = |t: &[f64]| [t[0], t[51]];
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let test = shuffle_with(&samples(), BLOCKS, &ARCHIVE, None, sensitive, &mut rng).unwrap();
        for (pair, (_, t)) in test.pairs.iter().zip(samples()) {
            assert_eq!(pair.true_descriptor, [t[0], t[51]]);
        }
        assert!(test.median_distance > 0.0, "{test}");
        assert_eq!(test.ratio, test.median_distance / 1.5);
        // The same seed gives the same test.
        let again = shuffle_with(
            &samples(),
            BLOCKS,
            &ARCHIVE,
            None,
            sensitive,
            &mut ChaCha8Rng::seed_from_u64(3),
        )
        .unwrap();
        assert_eq!(again, test);
    }

    #[test]
    fn jittered_orders_swap_neighbouring_steps() {
        assert_eq!(jittered_order(2), vec![1, 0]);
        assert_eq!(jittered_order(4), vec![1, 0, 3, 2]);
        assert_eq!(jittered_order(5), vec![1, 0, 3, 2, 4]);
    }

    #[test]
    fn copies_land_where_worked_out_by_hand() {
        // The code is the first two x values. Sample 0's trajectory has x_t = t: recorded
        // (0, 1), reversed (49, 48), jittered (1, 0). The archive's spacing is 1.5; the grid
        // is (0, 0) and (2, 2), its box [0, 2]².
        let first_two = |t: &[f64]| [t[0], t[1]];
        let grid = [[0.0, 0.0], [2.0, 2.0]];
        let sample = [(0, trajectory(50, 0.0, 0.0))];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let test =
            shuffle_with(&sample, BLOCKS, &ARCHIVE, Some(&grid), first_two, &mut rng).unwrap();
        assert_eq!(test.grid_points, Some(2));
        let pair = test.pairs[0];
        assert_eq!(
            (pair.reversed_descriptor, pair.jittered_descriptor),
            ([49.0, 48.0], [1.0, 0.0])
        );
        let found: Vec<Alteration> = test.landings.iter().map(|l| l.alteration).collect();
        assert_eq!(found, Alteration::ALL);
        let at = |a: Alteration| *test.landings_of(a).next().unwrap();
        let recorded = at(Alteration::Recorded);
        // Nearest archive member (0, 0), 1 away; nearest grid code the same.
        assert_eq!(recorded.descriptor, [0.0, 1.0]);
        assert_eq!(
            (recorded.to_recorded, recorded.to_archive, recorded.to_grid),
            (0.0, 1.0 / 1.5, Some(1.0 / 1.5))
        );
        assert_eq!(recorded.in_grid_box, Some(true));
        let jittered = at(Alteration::Jittered);
        // (1, 0) is an archive member; √2 from the recorded code, 1 from grid code (0, 0).
        assert_eq!(jittered.to_recorded, 2f64.sqrt() / 1.5);
        assert_eq!(jittered.to_archive, 0.0);
        assert_eq!(jittered.to_grid, Some(1.0 / 1.5));
        assert_eq!(jittered.in_grid_box, Some(true));
        let reversed = at(Alteration::Reversed);
        // (49, 48): nearest member (3, 2), 46√2 away; nearest grid code (2, 2); outside.
        assert_eq!(
            reversed.to_recorded,
            (49f64 * 49.0 + 47.0 * 47.0).sqrt() / 1.5
        );
        assert_eq!(reversed.to_archive, (2.0 * 46f64 * 46.0).sqrt() / 1.5);
        assert_eq!(
            reversed.to_grid,
            Some((47f64 * 47.0 + 46.0 * 46.0).sqrt() / 1.5)
        );
        assert_eq!(reversed.in_grid_box, Some(false));
        // The shuffled copy against brute force.
        let shuffled = at(Alteration::Shuffled);
        let d = shuffled.descriptor;
        let brute = |points: &[[f64; 2]]| {
            points
                .iter()
                .map(|&p| distance(p, d))
                .fold(f64::INFINITY, f64::min)
                / 1.5
        };
        assert_eq!(shuffled.to_archive, brute(&ARCHIVE));
        assert_eq!(shuffled.to_grid, Some(brute(&grid)));
        assert_eq!(shuffled.to_recorded, pair.distance() / 1.5);

        // The report: the one-line summary first, then a line per version.
        let report = test.to_string();
        let lines: Vec<&str> = report.lines().collect();
        assert_eq!(lines.len(), 5, "{report}");
        assert!(lines[0].starts_with("shuffle test: "), "{report}");
        assert_eq!(
            lines[1],
            "  recorded: median distance, in spacings, to the nearest of the 2 latent-fill grid codes 0.667; 1 of 1 inside the grid's box"
        );
        assert_eq!(
            lines[4],
            "  jittered: median distance, in spacings, to the recorded descriptor 0.943, to the nearest archive member 0, to the nearest of the 2 latent-fill grid codes 0.667; 1 of 1 inside the grid's box"
        );
        let csv = test.landings_csv();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(
            rows[0],
            "member,version,bd0,bd1,to_recorded,to_archive,to_grid,in_grid_box"
        );
        assert_eq!(rows.len(), 5);
        assert!(rows[3].starts_with("0,reversed,49.0,48.0,"), "{}", rows[3]);
        assert!(rows[3].ends_with(",0"), "{}", rows[3]);
        assert!(rows[4].starts_with("0,jittered,1.0,0.0,"), "{}", rows[4]);

        // Without a grid the grid columns are empty and the recorded line is left out.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let bare = shuffle_with(&sample, BLOCKS, &ARCHIVE, None, first_two, &mut rng).unwrap();
        assert_eq!(bare.pairs, test.pairs, "the grid changes no code");
        assert_eq!(bare.to_string().lines().count(), 4);
        assert!(bare.landings_csv().lines().nth(1).unwrap().ends_with(",,"));
        assert!(shuffle_with(&sample, BLOCKS, &ARCHIVE, Some(&[]), first_two, &mut rng).is_err());
    }

    #[test]
    fn bad_samples_are_errors() {
        let encode = |t: &[f64]| [t[0], 0.0];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let odd = [(4, vec![0.0; 99])];
        let e = shuffle_with(&odd, BLOCKS, &ARCHIVE, None, encode, &mut rng).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("sample 4: a trajectory of 99 values is not 50 steps of 2"),
            "{e}"
        );
        assert!(shuffle_with(&[], BLOCKS, &ARCHIVE, None, encode, &mut rng).is_err());
        assert!(shuffle_with(&samples(), BLOCKS, &ARCHIVE[..1], None, encode, &mut rng).is_err());
    }

    #[test]
    fn summaries_read_as_one_line() {
        let b = BoundingBox {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        let fill = LatentFill {
            genotypes: 22500,
            grid_points: 12345,
            dead: 10155,
            model_generation: 50,
            grid_cover: Cover {
                bounding_box: b,
                cells_per_axis: 30,
                covered: 371,
            },
            archive_size: 10,
            archive_cover: Cover {
                bounding_box: b,
                cells_per_axis: 30,
                covered: 5,
            },
            figures: Vec::new(),
        };
        assert_eq!(
            fill.to_string(),
            "latent fill: 12345 grid points cover 0.412 of the latent bounding box (371 of 900 cells)"
        );
        let pair = ShuffledPair {
            member: 0,
            true_descriptor: [0.0, 0.0],
            shuffled_descriptor: [0.0123, 0.0],
            reversed_descriptor: [0.0, 0.0],
            jittered_descriptor: [0.0, 0.0],
        };
        let near = ShuffledPair {
            shuffled_descriptor: [0.0, 0.0004],
            ..pair
        };
        let mut pairs = vec![pair; 19];
        pairs.insert(7, near);
        let test = ShuffleTest {
            pairs,
            median_distance: 0.0123,
            mean_distance: 0.0123,
            archive_size: 100,
            neighbour_distance: 0.0081,
            ratio: 0.0123 / 0.0081,
            landings: Vec::new(),
            grid_points: None,
            model_generation: 50,
            figures: Vec::new(),
        };
        assert_eq!(
            test.to_string(),
            "shuffle test: median distance between true and shuffled descriptors 0.0123 = 1.52 x the archive's median nearest-neighbour distance 0.0081 (20 controllers; the closest pair 0.0004 apart)"
        );
    }

    #[test]
    fn runs_without_an_encoder_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("config.toml"),
            "variant = \"handcoded\"\nseed = 1\n",
        )
        .unwrap();
        let e = latent_fill(dir.path(), 30).unwrap_err();
        assert!(e.downcast_ref::<UsageError>().is_some());
        assert_eq!(
            e.to_string(),
            format!(
                "latent-fill needs a learned variant (incremental or pretrained); {} is handcoded",
                dir.path().display()
            )
        );
        let e = shuffle_test(dir.path(), 20, 0, None)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("shuffle needs a learned variant"), "{e}");
    }

    #[test]
    fn the_final_model_has_the_largest_generation() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "model-0.json",
            "model-50.json",
            "model-7.json",
            ".model-60.json.tmp-1",
            "model-x.json",
            "training-90.csv",
        ] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        let (generation, path) = final_model(dir.path()).unwrap();
        assert_eq!((generation, path), (50, dir.path().join("model-50.json")));
        let empty = tempfile::tempdir().unwrap();
        let e = final_model(empty.path()).unwrap_err().to_string();
        assert!(e.contains("has no model-<generation>.json file"), "{e}");
    }
}
