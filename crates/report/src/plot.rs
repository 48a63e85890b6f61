//! Three chart kinds, drawn with plotters on any backend and written as PNG and SVG: lines with
//! shaded bands (retained vs σ or depth), grouped bars with error bars, and coloured grids (a
//! value over the table). Text uses DejaVu Sans,
//! embedded in the binary (no system font look-up) and, as an `@font-face` data URL, in every SVG,
//! so a viewer draws the same glyphs as the PNG.

use ecnp_core::condition::names::{
    BASELINE, BIGGER_BASELINE, CONSERVATION, CONSERVATION_TOKEN, CONSERVATION_V2, L2FIXED,
    LAYERNORM, LAYERNORM_AFFINE, PENALTY, RMSNORM, RMSNORM_AFFINE,
};
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::ReportError;

/// The embedded font.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family name every text style uses; the SVGs carry the font under this name.
pub const FAMILY: &str = "DejaVu Sans";

static REGISTER: Once = Once::new();

/// Register the embedded font once per process.
pub fn register_font() {
    REGISTER.call_once(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .map_err(|_| "invalid font")
            .expect("the embedded DejaVu Sans is a valid TTF");
    });
}

/// Colours by condition: conservation green and baseline red as in the paper's figures; the
/// penalty purple rather than the paper's orange, which beside red is hard to tell apart.
pub fn condition_colour(name: &str) -> RGBColor {
    match name {
        CONSERVATION | "on" => RGBColor(0x27, 0xAE, 0x60),
        BASELINE | "off" => RGBColor(0xC0, 0x39, 0x2B),
        PENALTY => RGBColor(0x8E, 0x44, 0xAD),
        ecnp_core::results::PENALTY_SUM => RGBColor(0xD3, 0x54, 0x00),
        CONSERVATION_V2 => RGBColor(0x16, 0xA0, 0x85),
        BIGGER_BASELINE => RGBColor(0xE7, 0x4C, 0x3C),
        RMSNORM => RGBColor(0x29, 0x80, 0xB9),
        LAYERNORM => RGBColor(0xD4, 0xAC, 0x0D),
        L2FIXED => RGBColor(0x2C, 0x3E, 0x50),
        // The affine forms a darker shade of their gain-less form.
        RMSNORM_AFFINE => RGBColor(0x1A, 0x52, 0x76),
        LAYERNORM_AFFINE => RGBColor(0x9A, 0x7D, 0x0A),
        // Per-token conservation a dark teal beside conservation over the whole sample's green.
        CONSERVATION_TOKEN => RGBColor(0x0B, 0x53, 0x45),
        // Experiment 6's seams: no seam as the baseline, the training-free seam a darker green
        // than the trained one, the seam BatchNorm orange.
        "none" => RGBColor(0xC0, 0x39, 0x2B),
        "conservation_inference" => RGBColor(0x0E, 0x6B, 0x34),
        "seam_batchnorm" => RGBColor(0xE6, 0x7E, 0x22),
        _ => RGBColor(0x7F, 0x8C, 0x8D),
    }
}

/// A palette for other series (noise types, E0 values).
pub fn palette(i: usize) -> RGBColor {
    const P: [RGBColor; 6] = [
        RGBColor(0x1F, 0x77, 0xB4),
        RGBColor(0xFF, 0x7F, 0x0E),
        RGBColor(0x2C, 0xA0, 0x2C),
        RGBColor(0xD6, 0x27, 0x28),
        RGBColor(0x94, 0x67, 0xBD),
        RGBColor(0x8C, 0x56, 0x4B),
    ];
    P[i % P.len()]
}

/// Colour `i` of `n` ordered values (e.g. increasing E0): evenly spaced along viridis from dark
/// purple to green, stopping short of its yellow end, which is unreadable on white.
pub fn ordered(i: usize, n: usize) -> RGBColor {
    viridis(
        if n < 2 {
            0.0
        } else {
            i.min(n - 1) as f64 / (n - 1) as f64
        } * 0.85,
    )
}

/// Viridis at `t` in [0, 1] (clamped), from dark purple to yellow-green, by linear steps between
/// five of its stops.
pub fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (170.0, 200.0, 40.0),
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let k = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - k as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// One line: (x, value, band low, band high) points.
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend text; empty leaves the line out of the legend (e.g. the dashed partner of a pair
    /// whose style the title explains).
    pub label: String,
    /// Colour.
    pub colour: RGBColor,
    /// Dashed (e.g. the baseline of a pair).
    pub dashed: bool,
    /// Points in x order.
    pub points: Vec<(f64, f64, f64, f64)>,
    /// The paper's values for the same cells, `(x, y)`, drawn as crosses in the line's colour
    /// beside its filled points (empty where the paper has none).
    pub paper: Vec<(f64, f64)>,
}

/// A panel of lines.
#[derive(Clone, Debug)]
pub struct LinePanel {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// y range.
    pub y_range: (f64, f64),
    /// Label only whole-number x values (the x axis counts something, e.g. pipeline depth).
    pub integer_x: bool,
    /// The lines.
    pub lines: Vec<Line>,
}

/// Grouped bars: `values[g][s] = (value, low, high)` for group g and series s.
#[derive(Clone, Debug)]
pub struct BarPanel {
    /// Title.
    pub title: String,
    /// x-axis label (empty: none; the group labels say it all).
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Group labels (x axis).
    pub groups: Vec<String>,
    /// Series labels and colours.
    pub series: Vec<(String, RGBColor)>,
    /// Values with error bars.
    pub values: Vec<Vec<(f64, f64, f64)>>,
    /// The paper's values: `paper[g][s]` for group g and series s, drawn as a black tick across
    /// the bar (empty, or None, where the paper has none).
    pub paper: Vec<Vec<Option<f64>>>,
}

/// A map of values over a square grid (e.g. the camera's clean error over the table): a coloured
/// cell per grid point, its value written in it; `None` (nothing measured there) grey with "–".
#[derive(Clone, Debug)]
pub struct MapPanel {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The grid's x values, ascending.
    pub xs: Vec<f64>,
    /// Its y values, ascending.
    pub ys: Vec<f64>,
    /// `values[j][i]` at `(xs[i], ys[j])`.
    pub values: Vec<Vec<Option<f64>>>,
    /// The value drawn in the scale's last colour (and above it): a bound the map is read against.
    pub limit: f64,
}

/// The legend entry of the paper's values in a line panel.
pub const PAPER_LINES_LABEL: &str = "the paper (crosses)";
/// The legend entry of the paper's values in a bar panel.
pub const PAPER_BARS_LABEL: &str = "the paper (black tick)";

/// A panel of either kind.
#[derive(Clone, Debug)]
pub enum Panel {
    /// Lines with bands.
    Lines(LinePanel),
    /// Grouped bars.
    Bars(BarPanel),
    /// A coloured grid.
    Map(MapPanel),
}

/// What the drawing functions return: plotters' own errors, turned into [`ReportError::Draw`] at
/// [`write_figure_sized`], the one public way in.
type R<T> = std::result::Result<T, Box<dyn std::error::Error>>;

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A panel's titled chart area; both panel kinds share its margins and label room.
fn panel_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> R<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    Ok(ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x, y)?)
}

/// A panel's margin on every side and its axis label areas, in pixels (`panel_chart`).
const MARGIN: u32 = 12;
const X_LABEL_AREA: u32 = 42;
const Y_LABEL_AREA: u32 = 56;
/// The band plotters gives a 20 px caption, near enough for sizing a legend before the chart exists.
const CAPTION_BAND: u32 = 30;

/// The series' legend box at `at`, in the panels' one style.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    at: SeriesLabelPosition,
) -> R<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .position(at)
        .draw()?;
    Ok(())
}

fn draw_lines<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &LinePanel) -> R<()>
where
    DB::ErrorType: 'static,
{
    let xs: Vec<f64> = p
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|q| q.0))
        .collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(*x), b.max(*x))
        });
    let (x0, x1) = if x0.is_finite() && x1 > x0 {
        (x0, x1)
    } else {
        (0.0, 1.0)
    };
    let pad = 0.03 * (x1 - x0);
    let x_range = (x0 - pad, x1 + pad);
    let with_paper = p.lines.iter().any(|l| !l.paper.is_empty());
    let labels: Vec<&str> = p
        .lines
        .iter()
        .map(|l| l.label.as_str())
        .filter(|l| !l.is_empty())
        .chain(with_paper.then_some(PAPER_LINES_LABEL))
        .collect();
    // The legend's size as a share of the plotting area (the panel less its margins, label areas
    // and caption, known before the chart is built, since the legend's room decides the y range):
    // plotters' box is ~8 px a character plus the 18 px sample and its margins wide, and one 14 px
    // line plus spacing per entry high.
    let (w, h) = area.dim_in_pixel();
    let (w, h) = (
        w.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(1),
        h.saturating_sub(2 * MARGIN + X_LABEL_AREA + CAPTION_BAND)
            .max(1),
    );
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0);
    let legend = (!labels.is_empty()).then(|| {
        (
            (longest as f64 * 8.0 + 40.0) / w as f64,
            (labels.len() as f64 * 20.0 + 12.0) / h as f64,
        )
    });
    let (at, y_top) = legend_room(p, x_range, legend);
    let mut chart = panel_chart(area, &p.title, x_range.0..x_range.1, p.y_range.0..y_top)?;
    let mut mesh = chart.configure_mesh();
    let whole = |x: &f64| {
        if (x - x.round()).abs() < 1e-9 {
            format!("{}", x.round())
        } else {
            String::new()
        }
    };
    if p.integer_x {
        mesh.x_labels((x1 - x0).round() as usize + 1)
            .x_label_formatter(&whole);
    }
    mesh.x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for l in &p.lines {
        let c = l.colour;
        let band: Vec<(f64, f64)> = l
            .points
            .iter()
            .map(|q| (q.0, q.3))
            .chain(l.points.iter().rev().map(|q| (q.0, q.2)))
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))?;
        let pts: Vec<(f64, f64)> = l.points.iter().map(|q| (q.0, q.1)).collect();
        let style = c.stroke_width(3);
        let series = if l.dashed {
            chart.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(pts.clone(), style))?
        };
        if !l.label.is_empty() {
            // The legend's sample shows the line's style: three dashes, or one unbroken stroke.
            // Both samples span 18 px, the room plotters leaves before the text.
            let (dash, step) = if l.dashed { (4, 7) } else { (6, 6) };
            series.label(&l.label).legend(move |(x, y)| {
                let seg = |i: i32| {
                    PathElement::new(vec![(i * step, 0), (i * step + dash, 0)], c.stroke_width(3))
                };
                EmptyElement::at((x, y)) + seg(0) + seg(1) + seg(2)
            });
        }
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled())))?;
        chart.draw_series(l.paper.iter().map(|p| Cross::new(*p, 6, c.stroke_width(3))))?;
    }
    if with_paper {
        // One legend entry for every line's crosses, in black: the colours are the lines'.
        chart
            .draw_series(std::iter::empty::<Cross<(f64, f64), i32>>())?
            .label(PAPER_LINES_LABEL)
            .legend(|(x, y)| Cross::new((x + 9, y), 6, BLACK.stroke_width(3)));
    }
    // A panel whose lines another panel's legend names draws no empty box of its own.
    if labels.is_empty() {
        return Ok(());
    }
    draw_legend(&mut chart, at)
}

/// Where a line panel's legend goes and the top of its y axis: the emptiest corner under the
/// panel's own range when one leaves every line free; else the upper left of an axis whose top is
/// raised by the legend's height, so that the box sits above every line. (The theory figure's
/// four budgets cross all four corners of their panel, and any corner covered one of them.)
/// `legend` is the box's (width, height) as fractions of the plotting area, `None` for a panel
/// without a legend, which keeps its range.
fn legend_room(
    p: &LinePanel,
    x_range: (f64, f64),
    legend: Option<(f64, f64)>,
) -> (SeriesLabelPosition, f64) {
    let (lo, hi) = p.y_range;
    let Some(legend) = legend else {
        return (SeriesLabelPosition::LowerLeft, hi);
    };
    let (corner, covered) = emptiest_corner(p, x_range, legend);
    if covered == 0 {
        return (corner, hi);
    }
    // The box's share of the raised axis is its height plus a tenth for air, at most half of it.
    let share = (legend.1 * 1.1).min(0.5);
    (
        SeriesLabelPosition::UpperLeft,
        hi + (hi - lo) * share / (1.0 - share),
    )
}

/// The corner of a line panel whose legend box would cover the fewest drawn points, and how many
/// it covers there, lower left first on a tie (where retention curves that fall with σ leave room). A fixed corner let the
/// theory figure's legend cover the first segment of its rising gain curves.
///
/// `legend` is the box's (width, height) as fractions of the plotting area; each line is sampled
/// at its points and along its segments, since a segment under the box is as hidden as a point.
fn emptiest_corner(
    p: &LinePanel,
    x_range: (f64, f64),
    legend: (f64, f64),
) -> (SeriesLabelPosition, usize) {
    let (xs, ys) = (x_range.1 - x_range.0, p.y_range.1 - p.y_range.0);
    let unit = |x: f64, y: f64| ((x - x_range.0) / xs, (y - p.y_range.0) / ys);
    let mut samples = vec![];
    for l in &p.lines {
        for pair in l.points.windows(2) {
            for i in 0..10 {
                let t = i as f64 / 10.0;
                samples.push(unit(
                    pair[0].0 + t * (pair[1].0 - pair[0].0),
                    pair[0].1 + t * (pair[1].1 - pair[0].1),
                ));
            }
        }
        samples.extend(l.points.last().map(|q| unit(q.0, q.1)));
        // The paper's crosses are as hidden under the box as the line.
        samples.extend(l.paper.iter().map(|q| unit(q.0, q.1)));
    }
    let (bw, bh) = legend;
    // (corner, x span, y span) in the plot's unit square, y up.
    let corners = [
        (SeriesLabelPosition::LowerLeft, (0.0, bw), (0.0, bh)),
        (SeriesLabelPosition::UpperLeft, (0.0, bw), (1.0 - bh, 1.0)),
        (SeriesLabelPosition::LowerRight, (1.0 - bw, 1.0), (0.0, bh)),
        (
            SeriesLabelPosition::UpperRight,
            (1.0 - bw, 1.0),
            (1.0 - bh, 1.0),
        ),
    ];
    let under = |(xa, xb): (f64, f64), (ya, yb): (f64, f64)| {
        samples
            .iter()
            .filter(|(x, y)| (xa..=xb).contains(x) && (ya..=yb).contains(y))
            .count()
    };
    // min_by_key keeps the first of equal counts: the order above is the preference.
    corners
        .into_iter()
        .map(|(c, x, y)| (c, under(x, y)))
        .min_by_key(|(_, n)| *n)
        .unwrap_or((SeriesLabelPosition::LowerLeft, 0))
}

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPanel) -> R<()>
where
    DB::ErrorType: 'static,
{
    let n = p.groups.len().max(1) as f64;
    let k = p.series.len().max(1) as f64;
    let paper = p.paper.iter().flatten().flatten().copied();
    let all: Vec<f64> = p
        .values
        .iter()
        .flatten()
        .flat_map(|v| [v.0, v.1, v.2])
        .chain(paper)
        .collect();
    let with_paper = p.paper.iter().flatten().any(Option::is_some);
    let lo = all.iter().copied().fold(0.0f64, f64::min);
    let hi = all.iter().copied().fold(0.0f64, f64::max);
    let span = (hi - lo).max(1.0);
    // Head-room above the bars for the legend, which grows by one line per series (with Exp 6's
    // seven seams a fixed head-room let the legend cover the tallest bars).
    let entries = k + if with_paper { 1.0 } else { 0.0 };
    let (y0, y1) = (
        if lo < 0.0 { lo - 0.08 * span } else { 0.0 },
        hi + (0.12 + 0.1 * entries) * span,
    );
    let mut chart = panel_chart(area, &p.title, 0.0..n, y0..y1)?;
    let groups = p.groups.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(p.groups.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 0.26 {
                groups.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let width = 0.8 / k;
    for (s, (label, colour)) in p.series.iter().enumerate() {
        let c = *colour;
        let rects = p.values.iter().enumerate().filter_map(|(g, vals)| {
            let v = vals.get(s)?;
            let x = g as f64 + 0.1 + s as f64 * width;
            Some(Rectangle::new(
                [
                    (x, 0.0f64.max(y0).min(v.0)),
                    (x + width * 0.92, v.0.max(0.0f64.max(y0))),
                ],
                c.filled(),
            ))
        });
        chart
            .draw_series(rects)?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.filled()));
        let bars = p.values.iter().enumerate().filter_map(|(g, vals)| {
            // A zero-width interval (one seed) would draw a misleading whisker: leave it out.
            let v = vals.get(s).filter(|v| v.2 - v.1 > 1e-9)?;
            let x = g as f64 + 0.1 + s as f64 * width + width * 0.46;
            Some(ErrorBar::new_vertical(
                x,
                v.1,
                v.0,
                v.2,
                BLACK.stroke_width(2),
                8,
            ))
        });
        chart.draw_series(bars)?;
        let ticks = p.paper.iter().enumerate().filter_map(|(g, vals)| {
            let v = (*vals.get(s)?)?;
            let x = g as f64 + 0.1 + s as f64 * width;
            Some(PathElement::new(
                vec![(x, v), (x + width * 0.92, v)],
                BLACK.stroke_width(4),
            ))
        });
        chart.draw_series(ticks)?;
    }
    if with_paper {
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
            .label(PAPER_BARS_LABEL)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(4)));
    }
    if y0 < 0.0 {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (n, 0.0)],
            BLACK.stroke_width(1),
        )))?;
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// A map's tick label: two decimals, and a tick at zero as "0.00" even when plotters puts it a
/// rounding below zero.
fn tick(v: f64) -> String {
    format!("{:.2}", if v.abs() < 1e-9 { 0.0 } else { v })
}

fn draw_map<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &MapPanel) -> R<()>
where
    DB::ErrorType: 'static,
{
    // Half a grid step around each point (the smallest spacing; 1 for a single point).
    let half = |v: &[f64]| {
        v.windows(2)
            .map(|w| w[1] - w[0])
            .fold(f64::INFINITY, f64::min)
            .min(2.0)
            / 2.0
    };
    let (hx, hy) = (half(&p.xs), half(&p.ys));
    let (hx, hy) = (
        if hx.is_finite() { hx } else { 0.5 },
        if hy.is_finite() { hy } else { 0.5 },
    );
    let span = |v: &[f64], h: f64| {
        v.first().copied().unwrap_or(0.0) - h..v.last().copied().unwrap_or(0.0) + h
    };
    let mut chart = panel_chart(area, &p.title, span(&p.xs, hx), span(&p.ys, hy))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .x_label_formatter(&|x| tick(*x))
        .y_label_formatter(&|y| tick(*y))
        .draw()?;
    let cells =
        p.ys.iter()
            .enumerate()
            .flat_map(|(j, &y)| p.xs.iter().enumerate().map(move |(i, &x)| (i, j, x, y)));
    for (i, j, x, y) in cells {
        let v = p.values.get(j).and_then(|r| r.get(i)).copied().flatten();
        let t = v.map(|v| v / p.limit);
        let fill = t.map_or(RGBColor(200, 200, 200), viridis);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - hx, y - hy), (x + hx, y + hy)],
            fill.filled(),
        )))?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - hx, y - hy), (x + hx, y + hy)],
            WHITE.stroke_width(1),
        )))?;
        // Light text on the scale's dark half.
        let ink = if t.is_some_and(|t| t < 0.5) {
            WHITE
        } else {
            BLACK
        };
        let text = v.map_or("–".to_string(), |v| format!("{v:.2}"));
        let style = TextStyle::from((FAMILY, 13).into_font())
            .color(&ink)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.draw_series(std::iter::once(Text::new(text, (x, y), style)))?;
    }
    Ok(())
}

fn draw_all<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    cols: usize,
    panels: &[Panel],
) -> R<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(title, (FAMILY, 26))?;
    let rows = panels.len().div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    for (a, p) in areas.iter().zip(panels) {
        match p {
            Panel::Lines(l) => draw_lines(a, l)?,
            Panel::Bars(b) => draw_bars(a, b)?,
            Panel::Map(m) => draw_map(a, m)?,
        }
    }
    root.present()?;
    Ok(())
}

/// Put the embedded font into an SVG as an `@font-face` rule right after its opening tag.
fn embed_font(svg: String) -> String {
    use base64::Engine;
    let Some(end) = svg.find('>') else { return svg };
    let b64 = base64::engine::general_purpose::STANDARD.encode(FONT);
    let style = format!(
        "<defs><style>@font-face{{font-family:'{FAMILY}';src:url(data:font/ttf;base64,{b64}) format('truetype');}}</style></defs>"
    );
    format!("{}{style}{}", &svg[..=end], &svg[end + 1..])
}

/// A written figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// The PNG.
    pub png: PathBuf,
    /// The SVG.
    pub svg: PathBuf,
}

/// Draw `panels` in a grid of `cols` columns and write `<dir>/<name>.png` and `.svg` (through
/// temporary files renamed into place).
pub fn write_figure(
    dir: &Path,
    name: &str,
    title: &str,
    cols: usize,
    panels: &[Panel],
) -> crate::error::Result<Figure> {
    write_figure_sized(dir, name, title, cols, 560, panels)
}

/// [`write_figure`] with panels `panel_width` pixels wide.
pub fn write_figure_sized(
    dir: &Path,
    name: &str,
    title: &str,
    cols: usize,
    panel_width: u32,
    panels: &[Panel],
) -> crate::error::Result<Figure> {
    register_font();
    std::fs::create_dir_all(dir).map_err(ReportError::io(dir))?;
    let draw = |e: Box<dyn std::error::Error>| ReportError::Draw {
        figure: name.to_string(),
        why: e.to_string(),
    };
    let rows = panels.len().div_ceil(cols) as u32;
    let size = (panel_width * cols as u32, 420 * rows + 50);
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let tmp_png = dir.join(format!(".{name}.tmp.{}.png", std::process::id()));
    draw_all(
        BitMapBackend::new(&tmp_png, size).into_drawing_area(),
        title,
        cols,
        panels,
    )
    .map_err(draw)?;
    std::fs::rename(&tmp_png, &png).map_err(ReportError::io(&png))?;
    let mut text = String::new();
    draw_all(
        SVGBackend::with_string(&mut text, size).into_drawing_area(),
        title,
        cols,
        panels,
    )
    .map_err(draw)?;
    ecnp_core::io::write_atomic(&svg, embed_font(text).as_bytes())
        .map_err(ReportError::io(&svg))?;
    Ok(Figure { png, svg })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordered_colours_run_from_dark_purple_and_differ() {
        assert_eq!(ordered(0, 4), RGBColor(68, 1, 84));
        let all: Vec<RGBColor> = (0..4).map(|i| ordered(i, 4)).collect();
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a, b);
            }
        }
        // The last stays off viridis' yellow end: its blue channel is not near zero with red high.
        let RGBColor(r, _, b) = ordered(3, 4);
        assert!(!(r > 200 && b < 60), "{:?}", ordered(3, 4));
        assert_eq!(ordered(0, 1), ordered(5, 1));
    }

    fn panel(points: &[(f64, f64)]) -> LinePanel {
        let points = points.iter().map(|&(x, y)| (x, y, y, y)).collect();
        LinePanel {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            y_range: (0.0, 1.0),
            integer_x: false,
            lines: vec![Line {
                label: "a".into(),
                colour: palette(0),
                dashed: false,
                points,
                paper: vec![],
            }],
        }
    }

    #[test]
    fn the_legend_goes_where_no_line_runs() {
        let corner = |pts: &[(f64, f64)]| emptiest_corner(&panel(pts), (0.0, 1.0), (0.4, 0.3)).0;
        use SeriesLabelPosition::*;
        // Retention falling with σ leaves the lower left free: the default corner.
        assert_eq!(corner(&[(0.0, 0.95), (0.5, 0.5), (1.0, 0.4)]), LowerLeft);
        // A gain rising from the origin (the theory figure's right panel) would be covered there.
        assert_eq!(corner(&[(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)]), UpperLeft);
        // Only the segments cross the lower left here (no point lies in it): it is still taken as covered.
        assert_eq!(corner(&[(0.0, 0.5), (0.5, 0.0), (1.0, 0.5)]), UpperLeft);
        // A line across the whole top and the left edge: the lower right is the one free corner.
        assert_eq!(corner(&[(0.0, 0.0), (0.0, 1.0), (1.0, 1.0)]), LowerRight);
    }

    #[test]
    fn a_legend_with_no_free_corner_gets_room_above_the_lines() {
        let legend = (0.4, 0.3);
        // Lines through all four corners: a cross and both horizontal edges.
        let mut p = panel(&[(0.0, 0.0), (1.0, 1.0)]);
        p.lines.push(Line {
            label: "b".into(),
            colour: palette(1),
            dashed: false,
            points: vec![(0.0, 1.0, 1.0, 1.0), (1.0, 0.0, 0.0, 0.0)],
            paper: vec![],
        });
        assert!(emptiest_corner(&p, (0.0, 1.0), legend).1 > 0);
        let (at, top) = legend_room(&p, (0.0, 1.0), Some(legend));
        assert_eq!(at, SeriesLabelPosition::UpperLeft);
        // The box's share of the raised axis is 0.33, so the top goes to 1 / (1 − 0.33).
        assert!((top - 1.0 / (1.0 - 0.33)).abs() < 1e-12, "{top}");
        // Under the raised axis the upper left is free of every line.
        p.y_range.1 = top;
        assert_eq!(
            emptiest_corner(&p, (0.0, 1.0), legend),
            (SeriesLabelPosition::UpperLeft, 0)
        );
        // A panel with a free corner keeps its range; so does one whose lines name no legend.
        assert_eq!(
            legend_room(&panel(&[(0.0, 0.95), (1.0, 0.4)]), (0.0, 1.0), Some(legend)),
            (SeriesLabelPosition::LowerLeft, 1.0)
        );
        p.y_range.1 = 1.0;
        assert_eq!(legend_room(&p, (0.0, 1.0), None).1, 1.0);
    }

    #[test]
    fn writes_png_and_svg_with_text_in_the_embedded_font() {
        let dir = tempfile::tempdir().unwrap();
        let line = |label: &str, dashed| Line {
            label: label.into(),
            colour: palette(0),
            dashed,
            points: vec![(2.0, 90.0, 88.0, 92.0), (5.0, 80.0, 79.0, 81.0)],
            paper: if dashed {
                vec![]
            } else {
                vec![(2.0, 95.0), (5.0, 70.0)]
            },
        };
        let panels = [
            Panel::Lines(LinePanel {
                title: "depth".into(),
                x_label: "K".into(),
                y_label: "retained (%)".into(),
                y_range: (0.0, 105.0),
                integer_x: true,
                lines: vec![line("solid", false), line("", true)],
            }),
            Panel::Bars(BarPanel {
                title: "bars".into(),
                x_label: String::new(),
                y_label: "pp".into(),
                groups: vec!["a".into(), "b".into()],
                series: vec![("s".into(), palette(1))],
                values: vec![vec![(3.0, 2.0, 4.0)], vec![(-1.0, -1.0, -1.0)]],
                paper: vec![vec![Some(5.0)], vec![None]],
            }),
        ];
        let f = write_figure(dir.path(), "t", "Title", 2, &panels).unwrap();
        let png = std::fs::read(&f.png).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // 2 panels × 560 px wide, one row of 420 px plus the title band.
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 1120);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 470);
        let svg = std::fs::read_to_string(&f.svg).unwrap();
        assert!(svg.starts_with("<svg"));
        assert!(
            svg.contains(
                "@font-face{font-family:'DejaVu Sans';src:url(data:font/ttf;base64,AAEAAA"
            ),
            "font embedded"
        );
        assert!(svg.contains("font-family=\"DejaVu Sans\""));
        let texts: Vec<&str> = svg
            .split('>')
            .filter_map(|t| t.split('<').next())
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .collect();
        assert!(
            texts.contains(&"Title") && texts.contains(&"retained (%)"),
            "{texts:?}"
        );
        // Whole-number ticks only on the integer axis: "2" … "5" but never "2.5".
        assert!(texts.contains(&"3") && !texts.contains(&"2.5"), "{texts:?}");
        // The unlabelled dashed line adds no legend entry.
        assert_eq!(texts.iter().filter(|t| **t == "solid").count(), 1);
        // The paper's values get one legend entry per panel that has them, whatever the lines.
        assert_eq!(
            texts.iter().filter(|t| **t == PAPER_LINES_LABEL).count(),
            1,
            "{texts:?}"
        );
        assert_eq!(
            texts.iter().filter(|t| **t == PAPER_BARS_LABEL).count(),
            1,
            "{texts:?}"
        );
        let bare: Vec<Panel> = panels
            .iter()
            .map(|p| match p.clone() {
                Panel::Lines(mut l) => {
                    l.lines.iter_mut().for_each(|l| l.paper.clear());
                    Panel::Lines(l)
                }
                Panel::Bars(b) => Panel::Bars(BarPanel { paper: vec![], ..b }),
                map => map,
            })
            .collect();
        let bare = std::fs::read_to_string(
            write_figure(dir.path(), "u", "Title", 2, &bare)
                .unwrap()
                .svg,
        )
        .unwrap();
        assert!(
            !bare.contains(PAPER_LINES_LABEL) && !bare.contains(PAPER_BARS_LABEL),
            "no paper values, no entry"
        );
        // No temporaries remain.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names.len(), 4, "{names:?}");
    }

    #[test]
    fn a_map_writes_each_cell_s_value_and_a_dash_where_there_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let map = MapPanel {
            title: "yaw +0°".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            xs: vec![0.4, 0.45],
            ys: vec![-0.05, 0.0],
            values: vec![vec![Some(1.234), None], vec![Some(0.5), Some(2.5)]],
            limit: 2.0,
        };
        let svg = std::fs::read_to_string(
            write_figure(dir.path(), "m", "Map", 1, &[Panel::Map(map)])
                .unwrap()
                .svg,
        )
        .unwrap();
        let texts: Vec<&str> = svg
            .split('>')
            .filter_map(|t| t.split('<').next())
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .collect();
        for want in ["1.23", "–", "0.50", "2.50", "yaw +0°"] {
            assert!(texts.contains(&want), "{want} missing from {texts:?}");
        }
        // Beyond the limit a cell takes the scale's last colour; the scale is clamped.
        assert_eq!(viridis(1.25), viridis(1.0));
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
    }
}
