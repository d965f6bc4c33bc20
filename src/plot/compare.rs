//! Several runs on one plot, grouped by their settings but the seed — the thesis's comparison
//! figures 4.5–4.7 and 4.16–4.19 — and the summary table of their final values.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::figure::{decimal, line_colour, save, Curves, Line};
use super::run::xy;
use super::run_dir::{Metric, Metrics, RunIdentity};
use super::stats::{trailing_mean, Quartiles, MOVING_AVERAGE_GENERATIONS};
use crate::files::{atomic_write, format_f64, resolved};

/// Header of `summary.csv`, less the quality-diversity columns appended after `settings`
/// (`<metric>_median,<metric>_q1,<metric>_q3` for each of [`Metric::QUALITY_DIVERSITY`]).
pub(crate) const SUMMARY_HEADER: &str = "variant,encoder,seeds,final_size_median,final_size_q1,final_size_q3,klc_mean_median,klc_mean_q1,klc_mean_q3,coverage_median,coverage_q1,coverage_q3,rmse_median,rmse_q1,rmse_q3,wall_seconds_median,settings";

/// The whole header of `summary.csv`.
fn summary_header() -> String {
    let mut header = SUMMARY_HEADER.to_string();
    for m in Metric::QUALITY_DIVERSITY {
        let c = m.column();
        header.push_str(&format!(",{c}_median,{c}_q1,{c}_q3"));
    }
    header
}

/// The runs of one setting: the same `config.toml` but for the seed.
struct Group {
    variant: String,
    encoder: Option<String>,
    /// The run's settings but the seed, as dotted keys and values.
    settings: BTreeMap<String, String>,
    /// What sets this group apart from the first group of its variant and encoder: `key =
    /// value` of the settings in which it differs from that one (empty for the first).
    differs: String,
    label: String,
    runs: Vec<Metrics>,
}

impl Group {
    /// The curve of `metric` after `transform` (identity or a moving average) is applied to
    /// each run: one run's own curve, or for several runs the median at each generation with
    /// the inter-quartile band. At each generation the statistics are over the runs that
    /// recorded a value there, so runs of different lengths and empty cells are allowed.
    fn line(
        &self,
        metric: Metric,
        transform: impl Fn(&[(u64, f64)]) -> Vec<(u64, f64)>,
        colour_index: usize,
    ) -> Option<Line> {
        let curves: Vec<Vec<(u64, f64)>> = self
            .runs
            .iter()
            .map(|run| transform(&run.series(metric)))
            .filter(|curve| !curve.is_empty())
            .collect();
        let colour = line_colour(colour_index);
        match curves.as_slice() {
            [] => None,
            [curve] if self.runs.len() == 1 => Some(Line {
                label: self.label.clone(),
                colour,
                points: xy(curve),
                band: Vec::new(),
            }),
            _ => {
                let mut by_generation: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
                for &(g, v) in curves.iter().flatten() {
                    by_generation.entry(g).or_default().push(v);
                }
                let stats: Vec<(f64, Quartiles)> = by_generation
                    .iter()
                    .filter_map(|(&g, values)| Some((g as f64, Quartiles::of(values)?)))
                    .collect();
                Some(Line {
                    label: format!("{} (median, IQR of {} runs)", self.label, self.runs.len()),
                    colour,
                    points: stats.iter().map(|(g, q)| (*g, q.median)).collect(),
                    band: stats.iter().map(|(g, q)| (*g, q.q1, q.q3)).collect(),
                })
            }
        }
    }

    /// Quartiles over the runs of their final-row value of `metric` (runs without one there
    /// are left out).
    fn final_values(&self, metric: Metric) -> Option<Quartiles> {
        let values: Vec<f64> = self.runs.iter().filter_map(|r| r.last(metric)).collect();
        Quartiles::of(&values)
    }

    fn wall_seconds(&self) -> Option<Quartiles> {
        let values: Vec<f64> = self.runs.iter().map(Metrics::wall_seconds).collect();
        Quartiles::of(&values)
    }
}

/// Why runs cannot be compared, or not into that folder.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{} is given twice; each run counts once", .0.display())]
    Duplicate(PathBuf),
    #[error("the runs are of different tasks ({0}); compare runs of one task")]
    MixedTasks(String),
    #[error("{} is not complete (it has no archive.csv), so it has no final values", .0.display())]
    Incomplete(PathBuf),
    #[error("{} is inside the run directory {}; a comparison goes outside the runs", out.display(), run.display())]
    InsideRun { out: PathBuf, run: PathBuf },
    #[error("{} already holds a comparison (summary.csv)", .0.display())]
    Exists(PathBuf),
    #[error("--out {} is a file, not a folder; choose another --out", .0.display())]
    NotAFolder(PathBuf),
    #[error("{} holds {files}, which no comparison wrote (it has no summary.csv of aurora's); choose another --out", out.display())]
    NotAComparison { out: PathBuf, files: String },
}

/// Refuses what cannot be compared (a run given twice, runs of different tasks, an
/// incomplete run) and a folder the comparison must not write (inside a run, or holding a
/// comparison already unless `replace`).
fn check(dirs: &[PathBuf], ids: &[RunIdentity], out: &Path, replace: bool) -> Result<()> {
    let runs: Vec<PathBuf> = dirs.iter().map(|d| resolved(d)).collect();
    for (i, run) in runs.iter().enumerate() {
        if runs[..i].contains(run) {
            return Err(CompareError::Duplicate(dirs[i].clone()).into());
        }
    }
    let mut tasks: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for (dir, id) in dirs.iter().zip(ids) {
        tasks
            .entry(&id.task)
            .or_default()
            .push(dir.display().to_string());
    }
    if tasks.len() > 1 {
        let list: Vec<String> = tasks
            .iter()
            .map(|(task, dirs)| format!("{task}: {}", dirs.join(", ")))
            .collect();
        return Err(CompareError::MixedTasks(list.join("; ")).into());
    }
    if let Some(dir) = dirs.iter().find(|d| !d.join("archive.csv").is_file()) {
        return Err(CompareError::Incomplete(dir.clone()).into());
    }
    let target = resolved(out);
    let inside = runs
        .iter()
        .zip(dirs)
        .find(|(run, _)| target.starts_with(run))
        .map(|(_, dir)| dir.clone())
        // Nor into a run directory that is not among the compared ones.
        .or_else(|| crate::experiment::enclosing_run(&target));
    if let Some(run) = inside {
        return Err(CompareError::InsideRun {
            out: out.to_path_buf(),
            run,
        }
        .into());
    }
    if out.exists() && !out.is_dir() {
        return Err(CompareError::NotAFolder(out.to_path_buf()).into());
    }
    // An earlier comparison is known by its summary.csv, not by the names of its files:
    // no file a comparison did not write is replaced, even with `replace`.
    let present: Vec<String> = written_files()
        .into_iter()
        .filter(|name| out.join(name).exists())
        .collect();
    if !present.is_empty() && !is_comparison(out) {
        return Err(CompareError::NotAComparison {
            out: out.to_path_buf(),
            files: present.join(", "),
        }
        .into());
    }
    if !replace && !present.is_empty() {
        return Err(CompareError::Exists(out.to_path_buf()).into());
    }
    Ok(())
}

/// The start of `summary.csv`'s header that every version writes.
const SUMMARY_MARK: &str = "variant,encoder,seeds,final_size_median,";

/// Whether `out` holds a comparison's `summary.csv` (its header is the mark of the folder
/// a comparison wrote).
fn is_comparison(out: &Path) -> bool {
    std::fs::read_to_string(out.join("summary.csv")).is_ok_and(|t| t.starts_with(SUMMARY_MARK))
}

/// The figures a comparison draws, as (metric, averaged): every metric, then the moving
/// averages the thesis reads its noisy curves with (Figures 4.16, 4.19).
fn figures() -> Vec<(Metric, bool)> {
    let averaged = [Metric::KlcMean, Metric::Rmse].map(|m| (m, true));
    Metric::ALL
        .map(|m| (m, false))
        .into_iter()
        .chain(averaged)
        .collect()
}

/// A figure's file stem: `<metric>`, or `<metric>-ma50` for its moving average.
fn stem(metric: Metric, averaged: bool) -> String {
    if averaged {
        format!("{}-ma{MOVING_AVERAGE_GENERATIONS}", metric.column())
    } else {
        metric.column().to_string()
    }
}

/// Every file a comparison may write into its folder.
fn written_files() -> Vec<String> {
    let figures = figures().into_iter().flat_map(|(m, averaged)| {
        let stem = stem(m, averaged);
        [format!("{stem}.png"), format!("{stem}.svg")]
    });
    std::iter::once("summary.csv".to_string())
        .chain(figures)
        .collect()
}

/// A run's resolved settings but its seed, as dotted keys and their values. Read through
/// the configuration, so that a file an older build wrote (without a key added since)
/// compares equal to one that spells the key's default.
fn settings(dir: &Path) -> Result<BTreeMap<String, String>> {
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let config = crate::experiment::config::Config::parse(&text)
        .with_context(|| format!("{}", path.display()))?;
    let table = toml::Table::try_from(&config).context("a configuration serialises")?;
    let mut out: BTreeMap<String, String> = crate::experiment::config::leaves(&table)
        .into_iter()
        .map(|(path, value)| (path.join("."), value.to_string()))
        .collect();
    out.remove("seed");
    Ok(out)
}

/// Reads the runs and groups them by their settings but the seed (so runs of one variant
/// under two presets, or with another epoch cap, are two groups, never pooled), groups in
/// order of first appearance; a group that shares its variant and encoder with an earlier
/// one is labelled with the settings in which it differs from the first of them.
fn groups(dirs: &[PathBuf], ids: Vec<RunIdentity>) -> Result<Vec<Group>> {
    let mut groups: Vec<Group> = Vec::new();
    for (dir, id) in dirs.iter().zip(ids) {
        let metrics = Metrics::read(dir)?;
        let settings = settings(dir)?;
        match groups.iter_mut().find(|g| g.settings == settings) {
            Some(group) => group.runs.push(metrics),
            None => groups.push(Group {
                label: id.group_label(),
                variant: id.variant,
                encoder: id.encoder,
                settings,
                differs: String::new(),
                runs: vec![metrics],
            }),
        }
    }
    for i in 0..groups.len() {
        let first = groups
            .iter()
            .position(|g| g.variant == groups[i].variant && g.encoder == groups[i].encoder)
            .expect("a group is its own kin");
        if first == i {
            continue;
        }
        let differs: Vec<String> = groups[i]
            .settings
            .iter()
            .filter(|(key, value)| groups[first].settings.get(*key) != Some(value))
            .map(|(key, value)| format!("{key} = {value}"))
            .collect();
        groups[i].differs = differs.join("; ");
        groups[i].label = format!("{} [{}]", groups[i].label, groups[i].differs);
    }
    Ok(groups)
}

pub(crate) fn compare(dirs: &[PathBuf], out: &Path, replace: bool) -> Result<String> {
    anyhow::ensure!(!dirs.is_empty(), "no run directories to compare");
    let ids = dirs
        .iter()
        .map(|d| RunIdentity::read(d))
        .collect::<Result<Vec<_>>>()?;
    check(dirs, &ids, out, replace)?;
    let groups = groups(dirs, ids)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let rows: Vec<SummaryRow> = groups.iter().map(SummaryRow::of).collect();
    let mut csv = summary_header();
    csv.push('\n');
    for row in &rows {
        csv.push_str(&row.csv());
        csv.push('\n');
    }
    // Written first: it marks the folder as a comparison's before any figure is in it.
    atomic_write(&out.join("summary.csv"), csv.as_bytes())?;
    let identity = |series: &[(u64, f64)]| series.to_vec();
    let average = |series: &[(u64, f64)]| trailing_mean(series, MOVING_AVERAGE_GENERATIONS);
    for (metric, averaged) in figures() {
        if averaged {
            let what = format!(", mean of the last {MOVING_AVERAGE_GENERATIONS} generations");
            comparison_figure(&groups, metric, average, &what, out)?;
        } else {
            comparison_figure(&groups, metric, identity, "", out)?;
        }
    }
    Ok(table_text(&rows))
}

/// `<metric>.png/svg` (or `<metric>-ma50` for the moving average), one line per group; no
/// figure when no run recorded the metric (RMSE of variants without an encoder).
fn comparison_figure(
    groups: &[Group],
    metric: Metric,
    transform: impl Fn(&[(u64, f64)]) -> Vec<(u64, f64)> + Copy,
    what: &str,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let lines: Vec<Line> = groups
        .iter()
        .enumerate()
        .filter_map(|(i, g)| g.line(metric, transform, i))
        .collect();
    if lines.is_empty() {
        return Ok(Vec::new());
    }
    let stem = stem(metric, !what.is_empty());
    let figure = Curves {
        title: format!("{}{what}", metric.label()),
        x_label: "Generation".into(),
        y_label: metric.label().into(),
        log_y: false,
        lines,
    };
    save(&figure, out, &stem)
}

/// One group's line of the summary.
struct SummaryRow {
    variant: String,
    encoder: Option<String>,
    /// [`Group::differs`].
    settings: String,
    seeds: usize,
    size: Option<Quartiles>,
    klc_mean: Option<Quartiles>,
    coverage: Option<Quartiles>,
    rmse: Option<Quartiles>,
    wall_seconds: Option<Quartiles>,
    /// Each of [`Metric::QUALITY_DIVERSITY`], in order.
    quality_diversity: Vec<Option<Quartiles>>,
}

impl SummaryRow {
    fn of(group: &Group) -> Self {
        Self {
            variant: group.variant.clone(),
            encoder: group.encoder.clone(),
            settings: group.differs.clone(),
            seeds: group.runs.len(),
            size: group.final_values(Metric::Size),
            klc_mean: group.final_values(Metric::KlcMean),
            coverage: group.final_values(Metric::Coverage),
            rmse: group.final_values(Metric::Rmse),
            wall_seconds: group.wall_seconds(),
            quality_diversity: Metric::QUALITY_DIVERSITY
                .iter()
                .map(|&m| group.final_values(m))
                .collect(),
        }
    }

    /// The final values of a quality-diversity metric.
    fn of_metric(&self, metric: Metric) -> Option<Quartiles> {
        let i = Metric::QUALITY_DIVERSITY
            .iter()
            .position(|&m| m == metric)?;
        self.quality_diversity[i]
    }

    fn csv(&self) -> String {
        let quartiles = |q: Option<Quartiles>| match q {
            Some(q) => [q.median, q.q1, q.q3].map(format_f64).join(","),
            None => ",,".into(),
        };
        [
            self.variant.clone(),
            self.encoder.clone().unwrap_or_default(),
            self.seeds.to_string(),
            quartiles(self.size),
            quartiles(self.klc_mean),
            quartiles(self.coverage),
            quartiles(self.rmse),
            self.wall_seconds
                .map(|q| format_f64(q.median))
                .unwrap_or_default(),
            csv_field(&self.settings),
        ]
        .into_iter()
        .chain(self.quality_diversity.iter().map(|&q| quartiles(q)))
        .collect::<Vec<_>>()
        .join(",")
    }
}

/// A CSV field: quoted (with its quotes doubled) when it holds a comma or a quote.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// `median [q1, q3]` with `decimals` digits, trailing zeros dropped; `-` for none.
fn spread(q: Option<Quartiles>, decimals: usize) -> String {
    let f = |v: f64| decimal(v, decimals);
    match q {
        Some(q) => format!("{} [{}, {}]", f(q.median), f(q.q1), f(q.q3)),
        None => "-".into(),
    }
}

/// The summary as an aligned text table for the terminal; the fitness columns only where
/// some run has a fitness.
fn table_text(rows: &[SummaryRow]) -> String {
    let fitness = [
        (Metric::GridMeanFitness, "grid mean fitness"),
        (Metric::QdScore, "QD-score"),
    ];
    let fitness: Vec<_> = fitness
        .into_iter()
        .filter(|&(m, _)| rows.iter().any(|r| r.of_metric(m).is_some()))
        .collect();
    let mut header: Vec<String> = [
        "variant",
        "encoder",
        "seeds",
        "final size",
        "KLC mean",
        "coverage",
        "RMSE",
    ]
    .map(String::from)
    .to_vec();
    header.extend(fitness.iter().map(|(_, name)| name.to_string()));
    header.extend(["wall time", "settings"].map(String::from));
    let mut cells = vec![header.clone()];
    for row in rows {
        let mut line = vec![
            row.variant.clone(),
            row.encoder.clone().unwrap_or_else(|| "-".into()),
            row.seeds.to_string(),
            spread(row.size, 1),
            spread(row.klc_mean, 4),
            spread(row.coverage, 3),
            spread(row.rmse, 4),
        ];
        line.extend(fitness.iter().map(|&(m, _)| spread(row.of_metric(m), 2)));
        line.push(
            row.wall_seconds
                .map_or("-".into(), |q| format!("{:.1} s", q.median)),
        );
        line.push(row.settings.clone());
        cells.push(line);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| {
            cells
                .iter()
                .map(|r| r[c].chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut text = String::new();
    for row in &cells {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(cell, &w)| format!("{cell:<w$}"))
            .collect();
        text.push_str(line.join("  ").trim_end());
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_drop_trailing_zeros() {
        let q = Quartiles {
            q1: 15.0,
            median: 20.0,
            q3: 30.26,
        };
        assert_eq!(spread(Some(q), 1), "20 [15, 30.3]");
        assert_eq!(spread(Some(q), 4), "20 [15, 30.26]");
        assert_eq!(spread(None, 4), "-");
    }
}
