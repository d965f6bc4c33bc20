//! The two kinds of figure (a scatter of points, curves against an x axis), each a plain
//! description drawn by the same code onto a PNG and an SVG backend.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, Result};
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::glyphs::GlyphText;
use crate::files::atomic_write;

/// Pixel size of a scatter figure (square-ish, like the thesis's archive plots).
pub(crate) const SCATTER_SIZE: (u32, u32) = (900, 800);
/// Pixel size of a curve figure.
pub(crate) const CURVES_SIZE: (u32, u32) = (1000, 650);

/// DejaVu Sans (see `assets/fonts/DejaVuSans-LICENSE.txt`), embedded so text renders the
/// same everywhere without system font libraries.
pub(crate) const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font under plotters' default family name, once per process.
pub(crate) fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_ok()
    });
    anyhow::ensure!(ok, "the embedded font DejaVuSans.ttf cannot be loaded");
    Ok(())
}

const TITLE_FONT: u32 = 26;
const AXIS_FONT: u32 = 22;
const TICK_FONT: u32 = 17;
const LEGEND_FONT: u32 = 18;

/// Something drawable on any plotters backend.
pub(crate) trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Draws `figure` as `dir/<stem>.png` and `dir/<stem>.svg`. Both are rendered in memory and
/// written by [`atomic_write`], so a reader (or an interrupted run) never leaves a
/// half-written image.
pub(crate) fn save(figure: &impl Figure, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    register_font()?;
    let (w, h) = figure.size();
    let png_path = dir.join(format!("{stem}.png"));
    let svg_path = dir.join(format!("{stem}.svg"));

    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    {
        let backend = GlyphText {
            inner: BitMapBackend::with_buffer(&mut pixels, (w, h)),
            font: FONT,
        };
        let root = backend.into_drawing_area();
        figure
            .draw(&root)
            .and_then(|()| Ok(root.present()?))
            .with_context(|| format!("cannot draw {}", png_path.display()))?;
    }
    let png = encode_png(&pixels, w, h)
        .with_context(|| format!("cannot encode {}", png_path.display()))?;
    atomic_write(&png_path, &png)?;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        figure
            .draw(&root)
            .and_then(|()| Ok(root.present()?))
            .with_context(|| format!("cannot draw {}", svg_path.display()))?;
    }
    atomic_write(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // Figures are mostly flat colour: the best deflate level makes them several times
    // smaller for a few milliseconds more.
    encoder.set_compression(png::Compression::Best);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(bytes)
}

/// Colour of each point by the rank of its ground-truth distance from the origin, on the
/// Turbo rainbow map (spec section 13). Ranks rather than distances spread the colours evenly
/// over the archive, and computing them once per archive lets the ground-truth and latent
/// scatters give an individual the same colour.
pub(crate) fn rank_colours(ground_truth: &[[f64; 2]]) -> Vec<RGBColor> {
    let mut order: Vec<usize> = (0..ground_truth.len()).collect();
    let distance = |i: usize| ground_truth[i][0].hypot(ground_truth[i][1]);
    order.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)));
    let top = ground_truth.len().saturating_sub(1).max(1) as f64;
    let mut colours = vec![BLACK; ground_truth.len()];
    for (rank, &i) in order.iter().enumerate() {
        let c = colorous::TURBO.eval_continuous(rank as f64 / top);
        colours[i] = RGBColor(c.r, c.g, c.b);
    }
    colours
}

/// The legend entries that key [`rank_colours`]: the Turbo map at five shares of the ranks,
/// from the point nearest the origin to the farthest.
pub(crate) fn rank_key() -> Vec<(String, Swatch)> {
    (0..5)
        .map(|i| {
            let t = i as f64 / 4.0;
            let c = colorous::TURBO.eval_continuous(t);
            let label = match i {
                0 => "nearest the origin".to_string(),
                4 => "farthest".to_string(),
                _ => format!("{} % by distance", 25 * i),
            };
            (
                label,
                Swatch::Marker(Marker::Dot(5), RGBColor(c.r, c.g, c.b)),
            )
        })
        .collect()
}

/// Colour of each point by its value on the Viridis map, lowest to highest, and the legend
/// entries that key it (five values from the lowest to the highest). Non-finite values are
/// grey.
pub(crate) fn value_colours(values: &[f64], name: &str) -> (Vec<RGBColor>, Vec<(String, Swatch)>) {
    let range = extent(values.iter().copied()).unwrap_or(0.0..0.0);
    let span = range.end - range.start;
    let at = |t: f64| {
        let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
        RGBColor(c.r, c.g, c.b)
    };
    let colours = values
        .iter()
        .map(|&v| match v.is_finite() {
            true if span > 0.0 => at((v - range.start) / span),
            true => at(1.0),
            false => RGBColor(160, 160, 160),
        })
        .collect();
    let decimals = decimals_for(span.max(range.start.abs()).max(range.end.abs()) / 100.0);
    let key = (0..5)
        .map(|i| {
            let t = i as f64 / 4.0;
            let v = range.start + t * span;
            let label = format!("{name} {}", decimal(v, decimals));
            (label, Swatch::Marker(Marker::Dot(5), at(t)))
        })
        .collect();
    (colours, key)
}

/// Colour of the `i`-th line of a figure: the Tableau 10 palette (matplotlib's default
/// cycle), so groups stay distinguishable and the same group keeps its colour across
/// figures.
pub(crate) fn line_colour(i: usize) -> RGBColor {
    let c = colorous::TABLEAU10[i % colorous::TABLEAU10.len()];
    RGBColor(c.r, c.g, c.b)
}

/// How a scatter marks a point; sizes in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Marker {
    /// A filled disc of this radius.
    Dot(u32),
    /// A diagonal cross (×) this many pixels from the centre to each tip.
    Cross(u32),
}

impl Marker {
    /// The dot of an archive scatter: smaller for big samples, so dense regions stay readable.
    pub(crate) fn dot_for(points: usize) -> Self {
        Marker::Dot(if points > 2000 { 2 } else { 3 })
    }
}

/// Points drawn with one marker, one colour each.
pub(crate) struct Layer {
    pub marker: Marker,
    pub points: Vec<[f64; 2]>,
    pub colours: Vec<RGBColor>,
}

impl Layer {
    /// Dots sized by [`Marker::dot_for`].
    pub(crate) fn dots(points: &[[f64; 2]], colours: Vec<RGBColor>) -> Self {
        Self {
            marker: Marker::dot_for(points.len()),
            points: points.to_vec(),
            colours,
        }
    }
}

/// What a legend entry shows next to its label.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Swatch {
    /// A short line, as a curve is drawn.
    Line(RGBColor),
    /// A marker, as a scatter layer is drawn.
    Marker(Marker, RGBColor),
}

/// Points in a plane, in layers drawn in order (later layers on top), with optional line
/// segments under them and a legend above the chart.
pub(crate) struct Scatter {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_range: Range<f64>,
    pub y_range: Range<f64>,
    pub layers: Vec<Layer>,
    /// (from, to, colour) of thin lines drawn before the points, e.g. joining pairs.
    pub segments: Vec<([f64; 2], [f64; 2], RGBColor)>,
    /// (label, swatch) of each legend entry; no legend when empty.
    pub legend: Vec<(String, Swatch)>,
}

/// Labels and limits of a task's ground-truth scatter.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct GroundTruthAxes {
    pub x_label: String,
    pub y_label: String,
    pub x_range: Range<f64>,
    pub y_range: Range<f64>,
}

impl GroundTruthAxes {
    /// The axes a task declares ([`crate::task::GroundTruth`]); without a declaration, its
    /// values on [-1, 1]².
    pub(crate) fn of(task: &dyn crate::task::Task) -> Self {
        let truth = task.ground_truth().unwrap_or(crate::task::GroundTruth {
            labels: ["Ground truth 1".into(), "Ground truth 2".into()],
            bounds: [(-1.0, 1.0); 2],
            view: [(-1.0, 1.0); 2],
        });
        let [x, y] = truth.view;
        let [x_label, y_label] = truth.labels;
        Self {
            x_label,
            y_label,
            x_range: x.0..x.1,
            y_range: y.0..y.1,
        }
    }

    /// The axes of a built-in task named as in `config.toml` (the ballistic task's for an
    /// unknown name, as for runs older than the `task` key).
    pub(crate) fn of_named(task: &str) -> Self {
        let name = crate::task::TaskName::parse(task).unwrap_or(crate::task::TaskName::Ballistic);
        Self::of(name.with_defaults().as_ref())
    }
}

impl Scatter {
    /// A ground-truth scatter with the task's axes.
    pub(crate) fn ground_truth(
        title: String,
        axes: &GroundTruthAxes,
        points: &[[f64; 2]],
        colours: Vec<RGBColor>,
    ) -> Self {
        let (x, y) = data_ranges(points);
        let widen = |fixed: Range<f64>, data: Option<Range<f64>>| match data {
            Some(d) => fixed.start.min(d.start)..fixed.end.max(d.end),
            None => fixed,
        };
        Self {
            title,
            x_label: axes.x_label.clone(),
            y_label: axes.y_label.clone(),
            x_range: widen(axes.x_range.clone(), x),
            y_range: widen(axes.y_range.clone(), y),
            layers: vec![Layer::dots(points, colours)],
            segments: Vec::new(),
            legend: Vec::new(),
        }
    }

    /// A latent (descriptor-space) scatter, limits from the data with a 5 % margin.
    pub(crate) fn latent(title: String, points: &[[f64; 2]], colours: Vec<RGBColor>) -> Self {
        Self::latent_layers(title, vec![Layer::dots(points, colours)])
    }

    /// A latent scatter of several layers, limits from all their points with a 5 % margin.
    pub(crate) fn latent_layers(title: String, layers: Vec<Layer>) -> Self {
        let all: Vec<[f64; 2]> = layers
            .iter()
            .flat_map(|l| l.points.iter().copied())
            .collect();
        let (x, y) = data_ranges(&all);
        Self {
            title,
            x_label: "Encoded dimension 1".into(),
            y_label: "Encoded dimension 2".into(),
            x_range: with_margin(x),
            y_range: with_margin(y),
            layers,
            segments: Vec::new(),
            legend: Vec::new(),
        }
    }
}

/// The finite extent of the points along each axis.
fn data_ranges(points: &[[f64; 2]]) -> (Option<Range<f64>>, Option<Range<f64>>) {
    let axis = |k: usize| extent(points.iter().map(|p| p[k]));
    (axis(0), axis(1))
}

fn extent(values: impl Iterator<Item = f64>) -> Option<Range<f64>> {
    values.filter(|v| v.is_finite()).fold(None, |r, v| match r {
        None => Some(v..v),
        Some(r) => Some(r.start.min(v)..r.end.max(v)),
    })
}

/// `range` grown by 5 % of its span on each side; a single value gets ±0.5 so it sits mid
/// axis, and no data gets 0..1.
fn with_margin(range: Option<Range<f64>>) -> Range<f64> {
    match range {
        None => 0.0..1.0,
        Some(r) if r.end - r.start <= f64::EPSILON * r.start.abs().max(1.0) => {
            r.start - 0.5..r.end + 0.5
        }
        Some(r) => {
            let m = 0.05 * (r.end - r.start);
            r.start - m..r.end + m
        }
    }
}

/// `v` with `decimals` digits after the point, trailing zeros dropped and no "-0".
pub(crate) fn decimal(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s.as_str()
    };
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// Decimals that show about three significant digits of `magnitude`.
pub(crate) fn decimals_for(magnitude: f64) -> usize {
    let exponent = magnitude.abs().max(f64::MIN_POSITIVE).log10().floor();
    (2.0 - exponent).clamp(0.0, 12.0) as usize
}

/// Tick labels of a linear axis spanning `span`: as many decimals as the span needs, so
/// steps of 0.25 read "0.25" and generation 10 reads "10".
fn tick_label(span: f64) -> impl Fn(&f64) -> String {
    let decimals = decimals_for(span);
    move |v: &f64| decimal(*v, decimals)
}

/// Tick labels of a log axis, where each label needs its own precision.
fn log_tick_label(v: &f64) -> String {
    decimal(*v, decimals_for(*v))
}

impl Figure for Scatter {
    fn size(&self) -> (u32, u32) {
        SCATTER_SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let area = if self.legend.is_empty() {
            root.clone()
        } else {
            // Title, then the legend, laid out as a curve figure's.
            let titled = root
                .margin(10, 0, 0, 0)
                .titled(&self.title, (FONT_FAMILY, TITLE_FONT))?;
            let entries: Vec<(&str, Swatch)> = self
                .legend
                .iter()
                .map(|(label, swatch)| (label.as_str(), *swatch))
                .collect();
            legend(&titled, &entries)?
        };
        let mut builder = ChartBuilder::on(&area);
        builder
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80);
        if self.legend.is_empty() {
            builder.caption(&self.title, (FONT_FAMILY, TITLE_FONT));
        } else {
            builder.margin_top(10);
        }
        let mut chart = builder.build_cartesian_2d(self.x_range.clone(), self.y_range.clone())?;
        let x_ticks = tick_label(self.x_range.end - self.x_range.start);
        let y_ticks = tick_label(self.y_range.end - self.y_range.start);
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .x_label_formatter(&x_ticks)
            .y_label_formatter(&y_ticks)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .axis_desc_style((FONT_FAMILY, AXIS_FONT))
            .label_style((FONT_FAMILY, TICK_FONT))
            .draw()?;
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        chart.draw_series(
            self.segments
                .iter()
                .filter(|(a, b, _)| finite(a) && finite(b))
                .map(|(a, b, c)| {
                    PathElement::new(vec![(a[0], a[1]), (b[0], b[1])], c.stroke_width(1))
                }),
        )?;
        for layer in &self.layers {
            let points = layer
                .points
                .iter()
                .zip(&layer.colours)
                .filter(|(p, _)| finite(p))
                .map(|(p, c)| ((p[0], p[1]), *c));
            match layer.marker {
                Marker::Dot(r) => {
                    chart.draw_series(points.map(|(p, c)| Circle::new(p, r, c.filled())))?;
                }
                Marker::Cross(r) => {
                    chart.draw_series(points.map(|(p, c)| Cross::new(p, r, c.stroke_width(2))))?;
                }
            }
        }
        Ok(())
    }
}

/// One line of a curve figure, with an optional shaded band around it.
pub(crate) struct Line {
    pub label: String,
    pub colour: RGBColor,
    pub points: Vec<(f64, f64)>,
    /// (x, low, high) of the band, in x order; empty for none.
    pub band: Vec<(f64, f64, f64)>,
}

/// Lines against a shared x axis.
pub(crate) struct Curves {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// A logarithmic y axis (loss curves span orders of magnitude); values ≤ 0 are left out.
    pub log_y: bool,
    pub lines: Vec<Line>,
}

impl Curves {
    /// The values drawn on the y axis, bands included.
    fn y_values(&self) -> impl Iterator<Item = f64> + '_ {
        self.lines.iter().flat_map(|line| {
            let points = line.points.iter().map(|p| p.1);
            let band = line.band.iter().flat_map(|b| [b.1, b.2]);
            points.chain(band)
        })
    }

    fn drawable(&self, y: f64) -> bool {
        y.is_finite() && (!self.log_y || y > 0.0)
    }
}

impl Figure for Curves {
    fn size(&self) -> (u32, u32) {
        CURVES_SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        // The caption of a chart sits a little below the top edge; so does this title.
        let area = root
            .margin(10, 0, 0, 0)
            .titled(&self.title, (FONT_FAMILY, TITLE_FONT))?;
        let entries: Vec<(&str, Swatch)> = self
            .lines
            .iter()
            .filter(|line| !line.label.is_empty())
            .map(|line| (line.label.as_str(), Swatch::Line(line.colour)))
            .collect();
        let area = legend(&area, &entries)?;
        let x_values = self.lines.iter().flat_map(|l| l.points.iter().map(|p| p.0));
        let x_range = match extent(x_values) {
            Some(r) if r.end > r.start => r,
            other => with_margin(other),
        };
        let mut builder = ChartBuilder::on(&area);
        builder
            .margin(20)
            .margin_top(10)
            .x_label_area_size(60)
            .y_label_area_size(90);
        let y_data = extent(self.y_values().filter(|&y| self.drawable(y)));
        if self.log_y {
            // A factor of 1.25 either side is the log-axis analogue of the linear margin.
            let y_range = match y_data {
                Some(r) if r.end > r.start => r.start / 1.25..r.end * 1.25,
                Some(r) => r.start / 2.0..r.end * 2.0,
                None => 0.1..1.0,
            };
            let chart = builder.build_cartesian_2d(x_range, y_range.log_scale())?;
            self.draw_lines(chart, &log_tick_label)
        } else {
            let y_range = with_margin(y_data);
            let y_ticks = tick_label(y_range.end - y_range.start);
            let chart = builder.build_cartesian_2d(x_range, y_range)?;
            self.draw_lines(chart, &y_ticks)
        }
    }
}

impl Curves {
    /// Draws onto a chart with a linear or a logarithmic y axis, labelled by `y_ticks`.
    fn draw_lines<'a, DB, Y>(
        &self,
        mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
        y_ticks: &dyn Fn(&f64) -> String,
    ) -> Result<()>
    where
        DB: DrawingBackend + 'a,
        DB::ErrorType: 'static,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let x_range = chart.x_range();
        let x_ticks = tick_label(x_range.end - x_range.start);
        let mut mesh = chart.configure_mesh();
        mesh.light_line_style(RGBColor(240, 240, 240))
            .x_label_formatter(&x_ticks)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .axis_desc_style((FONT_FAMILY, AXIS_FONT))
            .label_style((FONT_FAMILY, TICK_FONT));
        mesh.y_label_formatter(y_ticks);
        if self.log_y {
            // plotters labels every 1-2-…-9 step of a log axis; a few labels stay legible.
            mesh.y_labels(8);
        }
        mesh.draw()?;
        // Bands first, so no line is hidden under another group's band.
        for line in &self.lines {
            let band: Vec<&(f64, f64, f64)> = line
                .band
                .iter()
                .filter(|b| self.drawable(b.1) && self.drawable(b.2))
                .collect();
            if band.len() < 2 {
                continue;
            }
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|b| (b.0, b.2))
                .chain(band.iter().rev().map(|b| (b.0, b.1)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                outline,
                line.colour.mix(0.2).filled(),
            )))?;
        }
        for line in &self.lines {
            let style = line.colour.stroke_width(2);
            let points: Vec<(f64, f64)> = line
                .points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && self.drawable(p.1))
                .collect();
            // A one-point line draws nothing; mark the point instead.
            let marker = (points.len() == 1).then(|| Circle::new(points[0], 4, style.filled()));
            chart.draw_series(marker)?;
            chart.draw_series(LineSeries::new(points, style))?;
        }
        Ok(())
    }
}

/// Draws a legend of `entries` (label, swatch) across the top of `area`, in as many centred
/// rows as their widths need, and returns the part of `area` below it. Above the chart
/// rather than inside it, the legend can never hide a curve or a point.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(&str, Swatch)],
) -> Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    const SWATCH: i32 = 28;
    const GAP: i32 = 8;
    const SPACING: i32 = 30;
    const ROW: i32 = 28;
    if entries.is_empty() {
        return Ok(area.clone());
    }
    let font = TextStyle::from((FONT_FAMILY, LEGEND_FONT).into_font())
        .pos(Pos::new(HPos::Left, VPos::Center));
    let available = area.dim_in_pixel().0 as i32 - 2 * SPACING;
    // Rows of (entry, width), filled greedily; `used` is the width of the last row.
    let mut rows: Vec<Vec<(&(&str, Swatch), i32)>> = vec![Vec::new()];
    let mut used = 0;
    for entry in entries {
        let width = SWATCH + GAP + area.estimate_text_size(entry.0, &font)?.0 as i32;
        let row = rows.last_mut().expect("rows start with one");
        if row.is_empty() {
            row.push((entry, width));
            used = width;
        } else if used + SPACING + width <= available {
            row.push((entry, width));
            used += SPACING + width;
        } else {
            rows.push(vec![(entry, width)]);
            used = width;
        }
    }
    let height = ROW * rows.len() as i32 + 6;
    let (top, rest) = area.split_vertically(height);
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, w)| w).sum::<i32>() + SPACING * (row.len() as i32 - 1);
        let mut x = (top.dim_in_pixel().0 as i32 - total) / 2;
        let y = ROW * r as i32 + ROW / 2;
        for ((label, swatch), width) in row {
            match *swatch {
                Swatch::Line(colour) => {
                    let style = colour.stroke_width(3);
                    top.draw(&PathElement::new(vec![(x, y), (x + SWATCH, y)], style))?;
                }
                // Legend markers are drawn a little larger than small dots, to be legible.
                Swatch::Marker(Marker::Dot(r), colour) => {
                    top.draw(&Circle::new((x + SWATCH / 2, y), r.max(4), colour.filled()))?;
                }
                Swatch::Marker(Marker::Cross(r), colour) => {
                    top.draw(&Cross::new(
                        (x + SWATCH / 2, y),
                        r.max(4),
                        colour.stroke_width(2),
                    ))?;
                }
            }
            top.draw(&Text::new(
                label.to_string(),
                (x + SWATCH + GAP, y),
                font.clone(),
            ))?;
            x += width + SPACING;
        }
    }
    Ok(rest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_follow_distance_rank_on_turbo() {
        let points = [[0.0, 2.0], [0.0, 0.5], [3.0, 4.0]];
        let colours = rank_colours(&points);
        let turbo = |t: f64| {
            let c = colorous::TURBO.eval_continuous(t);
            RGBColor(c.r, c.g, c.b)
        };
        // distances 2, 0.5, 5: ranks 1, 0, 2
        assert_eq!(colours, vec![turbo(0.5), turbo(0.0), turbo(1.0)]);
        assert_eq!(rank_colours(&[[1.0, 1.0]]), vec![turbo(0.0)]);
        assert!(rank_colours(&[]).is_empty());
    }

    #[test]
    fn tick_labels_show_the_digits_the_axis_needs() {
        let generations = tick_label(300.0);
        assert_eq!(
            (generations(&50.0), generations(&0.0)),
            ("50".into(), "0".into())
        );
        let klc = tick_label(0.6);
        assert_eq!((klc(&0.25), klc(&0.3)), ("0.25".into(), "0.3".into()));
        let unit = tick_label(2.4);
        assert_eq!(
            (unit(&-0.0), unit(&-0.001), unit(&-1.0)),
            ("0".into(), "0".into(), "-1".into())
        );
        assert_eq!(log_tick_label(&0.001), "0.001");
        assert_eq!(log_tick_label(&0.30000000000000004), "0.3");
        assert_eq!(log_tick_label(&20.0), "20");
        assert_eq!(decimal(2.50, 3), "2.5");
    }

    #[test]
    fn latent_limits_come_from_the_data() {
        let s = Scatter::latent("t".into(), &[[0.0, 5.0], [10.0, 5.0]], vec![BLACK; 2]);
        assert_eq!(s.x_range, -0.5..10.5);
        assert_eq!(s.y_range, 4.5..5.5);
        // The thesis's limits for the ballistic task (and an unknown name), widened to 1.5.
        let axes = GroundTruthAxes::of_named("no-such-task");
        let g = Scatter::ground_truth("t".into(), &axes, &[[0.0, 1.5]], vec![BLACK]);
        assert_eq!((g.x_range, g.y_range), (-1.25..1.15, -1.15..1.5));
        let hockey = GroundTruthAxes::of(crate::task::TaskName::AirHockey.with_defaults().as_ref());
        let h = Scatter::ground_truth("t".into(), &hockey, &[[0.2, 0.3]], vec![BLACK]);
        assert_eq!(
            (h.x_label.as_str(), h.x_range),
            ("Puck final x", -1.05..1.05)
        );
    }
}
