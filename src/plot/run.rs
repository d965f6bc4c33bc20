//! The figures of one run (spec section 13): archive scatters at every snapshot and at the
//! end, curves per generation, and the loss curves of each training.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::figure::{
    line_colour, rank_colours, rank_key, save, value_colours, Curves, Line, Scatter,
};
use super::run_dir::{numbered_files, Archive, Metric, Metrics, RunIdentity, TrainingLog};
use super::stats::{trailing_mean, MOVING_AVERAGE_GENERATIONS};
use crate::metrics::reference;

pub(crate) fn draw_run(dir: &Path) -> Result<Vec<PathBuf>> {
    let id = RunIdentity::read(dir)?;
    let metrics = Metrics::read(dir)?;
    let out = dir.join("figures");
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = Vec::new();

    // A caller's task's run has a reference distribution only when it was given one.
    let reference_path = dir.join("reference.csv");
    if id.own_task.is_none() || reference_path.exists() {
        let text = std::fs::read_to_string(&reference_path)
            .with_context(|| format!("cannot read {}", reference_path.display()))?;
        let points =
            reference::from_csv(&text).with_context(|| format!("{}", reference_path.display()))?;
        let title = format!("Reference distribution ({} points)", points.len());
        let axes = id.ground_truth_axes();
        let scatter = Scatter::ground_truth(title, &axes, &points, rank_colours(&points));
        written.extend(save(&scatter, &out, "reference")?);
    }

    for (generation, path) in numbered_files(&dir.join("archives"), "g")? {
        let when = format!("generation {generation}");
        written.extend(archive_figures(
            &id,
            &path,
            &when,
            &format!("g{generation}"),
            &out,
        )?);
    }
    let when = format!("generation {} (final)", metrics.last_generation());
    written.extend(archive_figures(
        &id,
        &dir.join("archive.csv"),
        &when,
        "final",
        &out,
    )?);

    if let Some(task) = crate::task::TaskName::parse(&id.task) {
        let archive = Archive::read(&dir.join("archive.csv"), false)?;
        written.extend(member_views(task.with_defaults().as_ref(), &archive, &out)?);
    }
    written.extend(generation_curves(&id, &metrics, &out)?);
    for (generation, path) in numbered_files(dir, "training-")? {
        let log = TrainingLog::read(&path)?;
        let title = format!("{}: training at generation {generation}", run_name(&id));
        let stem = format!("loss-g{generation}");
        written.extend(save(&loss_curves(title, &log), &out, &stem)?);
    }
    // Written last: its presence says every figure is drawn.
    let names: String = written
        .iter()
        .filter_map(|p| p.file_name()?.to_str())
        .map(|n| format!("{n}\n"))
        .collect();
    let index = out.join(super::FIGURE_INDEX);
    crate::files::atomic_write(&index, names.as_bytes())?;
    Ok(written)
}

/// The run as titles name it.
pub(crate) fn run_name(id: &RunIdentity) -> String {
    format!("{}, seed {}", id.group_label(), id.seed)
}

/// `ground-truth-<suffix>` and, where the descriptor is not the ground truth, `latent-<suffix>`
/// of the archive at `path`.
fn archive_figures(
    id: &RunIdentity,
    path: &Path,
    when: &str,
    suffix: &str,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let latent = !id.searches_ground_truth();
    let archive = Archive::read(path, latent)?;
    let name = run_name(id);
    let axes = id.ground_truth_axes();
    let shown = if archive.descriptor_dim > 2 {
        format!(" (dimensions 1-2 of {})", archive.descriptor_dim)
    } else {
        String::new()
    };
    // Coloured by ground-truth rank, and by fitness where the archive has one (with its key).
    let mut colourings = vec![("", rank_colours(&archive.ground_truth), rank_key())];
    if let Some(fitness) = &archive.fitness {
        let (colours, key) = value_colours(fitness, "fitness");
        colourings.push(("-fitness", colours, key));
    }
    let mut written = Vec::new();
    for (by, colours, key) in colourings {
        let title = format!("Ground truth: {name}, {when}");
        let mut scatter =
            Scatter::ground_truth(title, &axes, &archive.ground_truth, colours.clone());
        scatter.legend = key.clone();
        written.extend(save(&scatter, out, &format!("ground-truth{by}-{suffix}"))?);
        if latent {
            let title = format!("Latent space{shown}: {name}, {when}");
            let mut scatter = Scatter::latent(title, &archive.descriptor, colours);
            scatter.legend = key;
            written.extend(save(&scatter, out, &format!("latent{by}-{suffix}"))?);
        }
    }
    Ok(written)
}

/// Cells per side of the ground-truth grid [`member_views`] samples.
pub(crate) const VIEW_GRID: usize = 5;
/// Pixels between two tiles of [`member_views`].
const VIEW_GAP: usize = 4;

/// `members-final.png`, for a task with views ([`crate::task::Task::view`]): the view of one
/// member per occupied cell of a 5 × 5 grid over the ground-truth bounds (the fittest when
/// the archive has a fitness, else the first in the file), tiled in the grid's layout (x to
/// the right, y down, as the maze's camera sees it) with empty cells left blank.
fn member_views(
    task: &dyn crate::task::Task,
    archive: &Archive,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let (Some(gt), Some(first)) = (task.ground_truth(), archive.genes.first()) else {
        return Ok(Vec::new());
    };
    let Some(probe) = task.view(first) else {
        return Ok(Vec::new());
    };
    let grid = crate::metrics::quality::Grid {
        bounds: gt.bounds,
        cells: VIEW_GRID,
    };
    let mut chosen: Vec<Option<usize>> = vec![None; VIEW_GRID * VIEW_GRID];
    for (m, point) in archive.ground_truth.iter().enumerate() {
        let Some(cell) = grid.index(point) else {
            continue;
        };
        let fitness = |i: usize| archive.fitness.as_ref().map_or(0.0, |f| f[i]);
        if chosen[cell].is_none_or(|c| fitness(m) > fitness(c)) {
            chosen[cell] = Some(m);
        }
    }
    let (w, h) = (probe.width, probe.height);
    let width = VIEW_GRID * w + (VIEW_GRID - 1) * VIEW_GAP;
    let height = VIEW_GRID * h + (VIEW_GRID - 1) * VIEW_GAP;
    let mut rgb = vec![255u8; width * height * 3];
    for (cell, member) in chosen.iter().enumerate() {
        let Some(view) = member.and_then(|m| task.view(&archive.genes[m])) else {
            continue;
        };
        // Grid cells are x-major (`Grid::index`): cell = ix·G + iy.
        let (ix, iy) = (cell / VIEW_GRID, cell % VIEW_GRID);
        let (left, top) = (ix * (w + VIEW_GAP), iy * (h + VIEW_GAP));
        for y in 0..h.min(view.height) {
            for x in 0..w.min(view.width) {
                let at = ((top + y) * width + left + x) * 3;
                rgb[at..at + 3].copy_from_slice(&view.rgb[y * view.width + x]);
            }
        }
    }
    let mut png = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut png, width as u32, height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .context("cannot encode members-final.png")?;
        writer
            .write_image_data(&rgb)
            .context("cannot encode members-final.png")?;
    }
    let path = out.join("members-final.png");
    crate::files::atomic_write(&path, &png)?;
    Ok(vec![path])
}

/// Series as plot coordinates.
pub(crate) fn xy(series: &[(u64, f64)]) -> Vec<(f64, f64)> {
    series.iter().map(|&(g, v)| (g as f64, v)).collect()
}

/// Repertoire size, KLC (x, y, mean), coverage and, when recorded, RMSE with its moving
/// average.
fn generation_curves(id: &RunIdentity, metrics: &Metrics, out: &Path) -> Result<Vec<PathBuf>> {
    let name = run_name(id);
    let line = |i: usize, label: &str, series: &[(u64, f64)]| Line {
        label: label.into(),
        colour: line_colour(i),
        points: xy(series),
        band: Vec::new(),
    };
    let curves = |what: &str, y_label: &str, lines: Vec<Line>| Curves {
        title: format!("{name}: {what}"),
        x_label: "Generation".into(),
        y_label: y_label.into(),
        log_y: false,
        lines,
    };
    let single = |metric: Metric| {
        let label = metric.label();
        curves(
            &label.to_lowercase(),
            label,
            vec![line(0, "", &metrics.series(metric))],
        )
    };
    let mut written = save(&single(Metric::Size), out, "size")?;
    let klc = [
        (Metric::KlcX, "KLC x"),
        (Metric::KlcY, "KLC y"),
        (Metric::KlcMean, "KLC mean"),
    ];
    let lines = klc
        .iter()
        .enumerate()
        .map(|(i, &(m, label))| line(i, label, &metrics.series(m)))
        .collect();
    let figure = curves("KLC to the reference distribution", "KLC", lines);
    written.extend(save(&figure, out, "klc")?);
    written.extend(save(&single(Metric::Coverage), out, "coverage")?);
    let rmse = metrics.series(Metric::Rmse);
    if !rmse.is_empty() {
        let average = trailing_mean(&rmse, MOVING_AVERAGE_GENERATIONS);
        let lines = vec![
            line(0, "RMSE", &rmse),
            line(
                1,
                &format!("mean of the last {MOVING_AVERAGE_GENERATIONS} generations"),
                &average,
            ),
        ];
        let figure = curves("reconstruction error", Metric::Rmse.label(), lines);
        written.extend(save(&figure, out, "rmse")?);
    }
    // The quality-diversity metrics (spec section 16), where recorded.
    let recorded = |metrics_shown: &[(Metric, &str)]| -> Vec<Line> {
        metrics_shown
            .iter()
            .enumerate()
            .map(|(i, &(m, label))| line(i, label, &metrics.series(m)))
            .filter(|l| !l.points.is_empty())
            .collect()
    };
    let figures = [
        (
            "fitness",
            "Fitness",
            vec![
                (Metric::MaxFitness, "maximum"),
                (Metric::MeanFitness, "mean"),
                (Metric::GridMeanFitness, "grid mean (best per cell)"),
            ],
        ),
        ("qd-score", "QD-score", vec![(Metric::QdScore, "")]),
        (
            "grid-qd-score",
            "QD-score on the ground-truth grid",
            vec![(Metric::GridQdScore, "")],
        ),
        (
            "diversity",
            "Share",
            vec![
                (Metric::GridCoverage, "grid coverage"),
                (Metric::Entropy, "normalised entropy"),
                (Metric::Uniformity, "uniformity"),
            ],
        ),
    ];
    for (stem, y_label, shown) in figures {
        let lines = recorded(&shown);
        if !lines.is_empty() {
            let what = stem.replace('-', " ");
            written.extend(save(&curves(&what, y_label, lines), out, stem)?);
        }
    }
    Ok(written)
}

/// Training and validation loss per epoch, on a log axis.
fn loss_curves(title: String, log: &TrainingLog) -> Curves {
    let points = |losses: &[Option<f64>]| -> Vec<(f64, f64)> {
        log.epoch
            .iter()
            .zip(losses)
            .filter_map(|(&e, l)| l.map(|l| (e as f64, l)))
            .collect()
    };
    let lines = [
        ("train", &log.train_loss),
        ("validation", &log.validation_loss),
    ]
    .into_iter()
    .enumerate()
    .map(|(i, (label, losses))| Line {
        label: label.into(),
        colour: line_colour(i),
        points: points(losses),
        band: Vec::new(),
    })
    .filter(|line| !line.points.is_empty())
    .collect();
    Curves {
        title,
        x_label: "Epoch".into(),
        y_label: "Loss".into(),
        log_y: true,
        lines,
    }
}
