//! Multi-panel line figures written as both PNG and SVG.
//!
//! The module is a thin, panic-free layer over `plotters`: callers describe a
//! figure as a list of [`Panel`]s, each holding a few [`Series`], and
//! [`save_figure`] lays the panels out in a grid and writes `<stem>.png` and
//! `<stem>.svg`.
//!
//! Text in the PNG is rasterised with an embedded copy of DejaVu Sans
//! (`assets/DejaVuSans.ttf`, licence in `assets/DejaVuSans-LICENSE.txt`),
//! registered once per process with plotters under the `sans-serif` family;
//! no system fonts are needed. [`save_figure`] may be called from several
//! threads at once (e.g. rayon workers).
//!
//! # Data rules
//!
//! * Every series must have `x.len() == y.len()` and at least one point,
//!   otherwise [`PlotError::LengthMismatch`] / [`PlotError::EmptySeries`].
//! * Points where `x` or `y` is NaN, infinite or larger in magnitude than
//!   [`MAX_ABS_VALUE`] are skipped; the line is broken at the gap (it does
//!   not bridge across skipped points). A series left with no such "finite"
//!   point at all is an error,
//!   [`PlotError::NoFiniteData`]. An isolated finite point (between gaps, or
//!   a one-point series) is drawn as a small dot.
//! * Axis ranges cover the finite data of all series in a panel plus a 5 %
//!   margin; a constant axis gets a non-zero range around its value.
//! * All validation happens before any file is touched, so a rejected figure
//!   leaves no partial output behind.

use std::path::{Path, PathBuf};

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::font::FONT_FAMILY;

/// Width in pixels of one panel of the grid (its legend strip included).
pub const PANEL_WIDTH: u32 = 820;
/// Height in pixels of one panel of the grid.
pub const PANEL_HEIGHT: u32 = 420;
/// Narrowest figure in pixels: a figure of few columns has wider panels.
pub const MIN_FIGURE_WIDTH: u32 = 1600;
/// Width in pixels of the legend strip right of a panel's axes (outside the data).
const LEGEND_WIDTH: u32 = 190;
/// Height in pixels of the band above the grid holding the figure title
/// (only present when the title is non-empty).
const TITLE_HEIGHT: u32 = 40;

/// Colour-blind-friendly palette (Okabe & Ito, 2008), as `(r, g, b)`.
///
/// [`Series::color`] indexes into it, wrapping around (`color % 8`). Yellow,
/// hard to see on white, is last.
pub const PALETTE: [(u8, u8, u8); 8] = [
    (0x00, 0x72, 0xB2), // blue
    (0xD5, 0x5E, 0x00), // vermillion
    (0x00, 0x9E, 0x73), // bluish green
    (0xCC, 0x79, 0xA7), // reddish purple
    (0xE6, 0x9F, 0x00), // orange
    (0x56, 0xB4, 0xE9), // sky blue
    (0x00, 0x00, 0x00), // black
    (0xF0, 0xE4, 0x42), // yellow
];

/// Largest magnitude of a coordinate that is plotted; larger values are
/// skipped like NaN (plotters' tick computation cannot handle a range whose
/// width overflows `f64`).
pub const MAX_ABS_VALUE: f64 = 1e300;

/// Largest figure, in pixels (width × height), that [`save_figure`] renders
/// (about 190 panels); larger requests fail with
/// [`PlotError::FigureTooLarge`] instead of exhausting memory.
pub const MAX_FIGURE_PIXELS: u64 = 50_000_000;

/// Relative margin added on each side of the data range.
const RANGE_MARGIN: f64 = 0.05;
/// Dash length and gap of [`LineStyle::Dashed`], in pixels.
const DASH_ON: i32 = 9;
const DASH_OFF: i32 = 6;
/// Opacity of [`LineStyle::Thin`] lines.
const THIN_ALPHA: f64 = 0.35;
/// Length in pixels of the line sample drawn in the legend.
const LEGEND_SAMPLE: i32 = 30;

/// How a [`Series`] is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineStyle {
    /// 2 px solid line.
    #[default]
    Solid,
    /// 2 px dashed line (real dashes in both PNG and SVG).
    Dashed,
    /// 1 px faint (semi-transparent) solid line, for overlays such as dozens
    /// of predicted trajectories. Thin series are drawn before the others so
    /// they stay underneath.
    Thin,
}

/// One polyline of a [`Panel`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text; `None` keeps the series out of the legend.
    pub label: Option<String>,
    /// Abscissae; must have the same length as `y`.
    pub x: Vec<f64>,
    /// Ordinates; must have the same length as `x`.
    pub y: Vec<f64>,
    /// Stroke style.
    pub style: LineStyle,
    /// Index into [`PALETTE`] (taken modulo its length).
    pub color: usize,
}

/// One chart of a figure: title, axis labels and the series drawn on it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Caption drawn above the chart.
    pub title: String,
    /// Label of the horizontal axis.
    pub x_label: String,
    /// Label of the vertical axis.
    pub y_label: String,
    /// Series drawn on the chart; must not be empty.
    pub series: Vec<Series>,
}

/// An event drawn on every panel of a figure at its abscissa: a vertical line at `x`, or a
/// shaded band from `x` to `until`.
#[derive(Debug, Clone, PartialEq)]
pub struct EventMark {
    /// Abscissa (start of a band).
    pub x: f64,
    /// End of a band; `None` for a line.
    pub until: Option<f64>,
    /// Index into [`PALETTE`].
    pub color: usize,
    /// What happened (one legend entry per distinct label).
    pub label: String,
}

/// The width in pixels of a figure of `cols` columns.
pub fn figure_width(cols: usize) -> u32 {
    to_px(cols, PANEL_WIDTH).max(MIN_FIGURE_WIDTH)
}

/// Why a figure could not be written. [`save_figure`] never panics on bad
/// data; it returns one of these instead.
#[derive(thiserror::Error, Debug)]
pub enum PlotError {
    /// Creating or writing an output file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// plotters reported a failure while drawing or encoding.
    #[error("drawing {} failed: {message}", path.display())]
    Draw {
        /// The file being produced.
        path: PathBuf,
        /// plotters' error message.
        message: String,
    },
    /// The embedded font could not be parsed or registered.
    #[error("the embedded font could not be registered with plotters")]
    Font,
    /// `panels` was empty.
    #[error("a figure needs at least one panel")]
    NoPanels,
    /// The grid would exceed [`MAX_FIGURE_PIXELS`].
    #[error("a {width}×{height} px figure exceeds the limit of {MAX_FIGURE_PIXELS} pixels")]
    FigureTooLarge {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
    },
    /// `cols` was zero.
    #[error("a figure needs at least one column")]
    ZeroColumns,
    /// A panel had no series.
    #[error("panel {panel} ({title:?}) has no series")]
    EmptyPanel {
        /// Index of the panel in `panels`.
        panel: usize,
        /// Its title.
        title: String,
    },
    /// A series had no points at all.
    #[error("panel {panel}, series {series}: no data points")]
    EmptySeries {
        /// Index of the panel in `panels`.
        panel: usize,
        /// Index of the series in the panel.
        series: usize,
    },
    /// `x` and `y` of a series differ in length.
    #[error("panel {panel}, series {series}: x has {x_len} values but y has {y_len}")]
    LengthMismatch {
        /// Index of the panel in `panels`.
        panel: usize,
        /// Index of the series in the panel.
        series: usize,
        /// `x.len()`.
        x_len: usize,
        /// `y.len()`.
        y_len: usize,
    },
    /// No point of a series has both coordinates finite (and within
    /// [`MAX_ABS_VALUE`]).
    #[error("panel {panel}, series {series}: no point with finite x and y")]
    NoFiniteData {
        /// Index of the panel in `panels`.
        panel: usize,
        /// Index of the series in the panel.
        series: usize,
    },
}

/// Draws `panels` in a grid of `cols` columns (rows as needed), with a figure
/// title, and writes both `<stem>.png` and `<stem>.svg`. Returns the two
/// paths, PNG first.
///
/// The extensions are appended to `stem` (so `out/run.v2` gives
/// `out/run.v2.png`); the parent directory must exist. Each panel is
/// [`PANEL_WIDTH`] × [`PANEL_HEIGHT`] pixels, wider when the figure would be
/// narrower than [`MIN_FIGURE_WIDTH`]; `cols` larger than the number
/// of panels is reduced to it. An empty `title` omits the title band. A
/// legend is drawn beside every panel where some series has a label, in a
/// strip right of the axes (never over the data). See the
/// [module docs](self) for how non-finite values and constant data are
/// handled.
///
/// # Errors
///
/// [`PlotError::NoPanels`], [`PlotError::ZeroColumns`],
/// [`PlotError::EmptyPanel`], [`PlotError::EmptySeries`],
/// [`PlotError::LengthMismatch`], [`PlotError::NoFiniteData`] or
/// [`PlotError::FigureTooLarge`] for bad input
/// (checked before anything is written); [`PlotError::Io`],
/// [`PlotError::Draw`] or [`PlotError::Font`] if producing the files fails.
pub fn save_figure(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
) -> Result<[PathBuf; 2], PlotError> {
    save_figure_marked(stem, title, panels, cols, &[])
}

/// [`save_figure`] with event marks drawn on every panel (marks outside a panel's range are
/// not drawn and do not widen it).
pub fn save_figure_marked(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
    marks: &[EventMark],
) -> Result<[PathBuf; 2], PlotError> {
    if panels.is_empty() {
        return Err(PlotError::NoPanels);
    }
    if cols == 0 {
        return Err(PlotError::ZeroColumns);
    }
    let prepared = panels
        .iter()
        .enumerate()
        .map(|(i, p)| prepare_panel(i, p))
        .collect::<Result<Vec<_>, _>>()?;
    ensure_font()?;

    let cols = cols.min(panels.len());
    let rows = panels.len().div_ceil(cols);
    let title_h = if title.is_empty() { 0 } else { TITLE_HEIGHT };
    let size = (
        figure_width(cols),
        to_px(rows, PANEL_HEIGHT).saturating_add(title_h),
    );
    if u64::from(size.0) * u64::from(size.1) > MAX_FIGURE_PIXELS {
        return Err(PlotError::FigureTooLarge {
            width: size.0,
            height: size.1,
        });
    }
    let layout = Layout {
        title,
        title_h,
        rows,
        cols,
        marks,
    };

    let svg_path = with_suffix(stem, ".svg");
    let png_path = with_suffix(stem, ".png");

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        render(&root, &layout, &prepared).map_err(|m| draw_error(&svg_path, m))?;
        root.present()
            .map_err(|e| draw_error(&svg_path, e.to_string()))?;
    }
    std::fs::write(&svg_path, svg).map_err(|source| PlotError::Io {
        path: svg_path.clone(),
        source,
    })?;

    // plotters does not expose its bitmap error type, so surface the common
    // failure (file cannot be created) as a typed I/O error up front.
    std::fs::File::create(&png_path).map_err(|source| PlotError::Io {
        path: png_path.clone(),
        source,
    })?;
    {
        let root = BitMapBackend::new(&png_path, size).into_drawing_area();
        render(&root, &layout, &prepared).map_err(|m| draw_error(&png_path, m))?;
        root.present()
            .map_err(|e| draw_error(&png_path, e.to_string()))?;
    }

    Ok([png_path, svg_path])
}

/// Registers the embedded font ([`crate::font`]).
pub(crate) fn ensure_font() -> Result<(), PlotError> {
    if crate::font::ensure_font() {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Grid geometry shared by both backends.
struct Layout<'a> {
    title: &'a str,
    title_h: u32,
    rows: usize,
    cols: usize,
    marks: &'a [EventMark],
}

/// A series reduced to its finite runs.
struct PreparedSeries<'a> {
    series: &'a Series,
    /// Maximal runs of consecutive finite points.
    runs: Vec<Vec<(f64, f64)>>,
}

/// A validated panel with its axis ranges.
struct PreparedPanel<'a> {
    panel: &'a Panel,
    x_range: (f64, f64),
    y_range: (f64, f64),
    /// Thin series first, then the others, each group in input order.
    series: Vec<PreparedSeries<'a>>,
    has_legend: bool,
}

fn prepare_panel(index: usize, panel: &Panel) -> Result<PreparedPanel<'_>, PlotError> {
    if panel.series.is_empty() {
        return Err(PlotError::EmptyPanel {
            panel: index,
            title: panel.title.clone(),
        });
    }
    let mut x_ext = Extent::default();
    let mut y_ext = Extent::default();
    let mut thin = Vec::new();
    let mut rest = Vec::new();
    for (si, s) in panel.series.iter().enumerate() {
        if s.x.len() != s.y.len() {
            return Err(PlotError::LengthMismatch {
                panel: index,
                series: si,
                x_len: s.x.len(),
                y_len: s.y.len(),
            });
        }
        if s.x.is_empty() {
            return Err(PlotError::EmptySeries {
                panel: index,
                series: si,
            });
        }
        let runs = finite_runs(&s.x, &s.y);
        if runs.is_empty() {
            return Err(PlotError::NoFiniteData {
                panel: index,
                series: si,
            });
        }
        for &(x, y) in runs.iter().flatten() {
            x_ext.add(x);
            y_ext.add(y);
        }
        let prepared = PreparedSeries { series: s, runs };
        if s.style == LineStyle::Thin {
            thin.push(prepared);
        } else {
            rest.push(prepared);
        }
    }
    thin.extend(rest);
    Ok(PreparedPanel {
        panel,
        x_range: x_ext.padded(),
        y_range: y_ext.padded(),
        series: thin,
        has_legend: panel.series.iter().any(|s| s.label.is_some()),
    })
}

/// Whether a coordinate is drawn (finite and at most [`MAX_ABS_VALUE`]).
fn plottable(v: f64) -> bool {
    v.abs() <= MAX_ABS_VALUE
}

/// Splits the points into maximal runs where both coordinates are plottable.
fn finite_runs(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for (&xi, &yi) in x.iter().zip(y) {
        if plottable(xi) && plottable(yi) {
            current.push((xi, yi));
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

/// Running min/max of finite values.
#[derive(Clone, Copy)]
struct Extent {
    lo: f64,
    hi: f64,
}

impl Default for Extent {
    fn default() -> Self {
        Self {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
}

impl Extent {
    fn add(&mut self, v: f64) {
        self.lo = self.lo.min(v);
        self.hi = self.hi.max(v);
    }

    /// The range with a margin, never empty and always finite.
    fn padded(self) -> (f64, f64) {
        padded_range(self.lo, self.hi)
    }
}

/// Widens `[lo, hi]` by [`RANGE_MARGIN`] on each side. A (numerically)
/// constant range becomes `value ± 5 %·|value|`, or `±1` around zero.
/// Non-finite input (no data) gives `[0, 1]`.
fn padded_range(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) || lo > hi {
        return (0.0, 1.0);
    }
    let scale = lo.abs().max(hi.abs());
    // Written as a difference of scaled values so it cannot overflow.
    let margin = RANGE_MARGIN * hi - RANGE_MARGIN * lo;
    let (a, b) = if margin <= 1e-12 * scale || margin == 0.0 {
        let half = if scale > 0.0 {
            RANGE_MARGIN * scale
        } else {
            1.0
        };
        (lo - half, hi + half)
    } else {
        (lo - margin, hi + margin)
    };
    (a.max(f64::MIN), b.min(f64::MAX))
}

/// `n * per` pixels, saturating instead of overflowing.
fn to_px(n: usize, per: u32) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX).saturating_mul(per)
}

/// `stem` with `suffix` appended to its last component.
fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

fn draw_error(path: &Path, message: String) -> PlotError {
    PlotError::Draw {
        path: path.to_path_buf(),
        message,
    }
}

/// Converts a plotters error into its message.
fn msg<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

fn palette_color(index: usize) -> RGBColor {
    let (r, g, b) = PALETTE[index % PALETTE.len()];
    RGBColor(r, g, b)
}

fn line_style(s: &Series) -> ShapeStyle {
    let c = palette_color(s.color);
    match s.style {
        LineStyle::Solid | LineStyle::Dashed => c.stroke_width(2),
        LineStyle::Thin => c.mix(THIN_ALPHA).stroke_width(1),
    }
}

/// Draws the whole figure onto `root` (either backend).
fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &Layout<'_>,
    panels: &[PreparedPanel<'_>],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(msg)?;
    let body = if layout.title_h > 0 {
        let (top, body) = root.split_vertically(layout.title_h);
        let (w, h) = top.dim_in_pixel();
        let style = TextStyle::from((FONT_FAMILY, 24).into_font())
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        let centre = (
            i32::try_from(w / 2).unwrap_or(i32::MAX),
            i32::try_from(h / 2).unwrap_or(i32::MAX),
        );
        top.draw(&Text::new(layout.title, centre, style))
            .map_err(msg)?;
        body
    } else {
        root.clone()
    };
    let cells = body.split_evenly((layout.rows, layout.cols));
    for (cell, panel) in cells.iter().zip(panels) {
        draw_panel(cell, panel, layout.marks)?;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    p: &PreparedPanel<'_>,
    marks: &[EventMark],
) -> Result<(), String> {
    let (area, legend) = if p.has_legend {
        let (w, _) = cell.dim_in_pixel();
        let (a, l) = cell.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        (a, Some(l))
    } else {
        (cell.clone(), None)
    };
    let mut chart = ChartBuilder::on(&area)
        .caption(&p.panel.title, (FONT_FAMILY, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(p.x_range.0..p.x_range.1, p.y_range.0..p.y_range.1)
        .map_err(msg)?;

    let fmt_x = tick_formatter(p.x_range);
    let fmt_y = tick_formatter(p.y_range);
    chart
        .configure_mesh()
        .x_label_formatter(&fmt_x)
        .y_label_formatter(&fmt_y)
        .max_light_lines(4)
        .x_desc(p.panel.x_label.as_str())
        .y_desc(p.panel.y_label.as_str())
        .label_style((FONT_FAMILY, 14))
        .axis_desc_style((FONT_FAMILY, 16))
        .bold_line_style(RGBColor(220, 220, 220))
        .light_line_style(RGBColor(242, 242, 242))
        .axis_style(RGBColor(90, 90, 90))
        .draw()
        .map_err(msg)?;

    let (y0, y1) = p.y_range;
    let (x0, x1) = p.x_range;
    for m in marks {
        let colour = palette_color(m.color);
        match m.until {
            Some(until) if until >= x0 && m.x <= x1 => {
                let band = [(m.x.max(x0), y0), (until.min(x1), y1)];
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        band,
                        colour.mix(0.12).filled(),
                    )))
                    .map_err(msg)?;
            }
            None if (x0..=x1).contains(&m.x) => {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(m.x, y0), (m.x, y1)],
                        colour.mix(0.6).stroke_width(1),
                    )))
                    .map_err(msg)?;
            }
            _ => {}
        }
    }

    for ps in &p.series {
        draw_series(&mut chart, ps)?;
    }

    if let Some(legend) = legend {
        draw_legend(&legend, p, marks)?;
    }
    Ok(())
}

/// The legend of a panel in its strip: a line sample and the label of each labelled series,
/// top to bottom from the height of the axes' top.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &PreparedPanel<'_>,
    marks: &[EventMark],
) -> Result<(), String> {
    let font = TextStyle::from((FONT_FAMILY, 14).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let mut y = 48;
    for s in p.panel.series.iter() {
        let Some(label) = s.label.as_deref() else {
            continue;
        };
        let sample = vec![(4, y), (4 + LEGEND_SAMPLE, y)];
        let style = match s.style {
            LineStyle::Thin => palette_color(s.color).mix(0.6).stroke_width(2),
            _ => line_style(s),
        };
        match s.style {
            LineStyle::Dashed => area
                .draw(&DashedPathElement::new(sample, DASH_ON, DASH_OFF, style))
                .map_err(msg)?,
            _ => area.draw(&PathElement::new(sample, style)).map_err(msg)?,
        }
        area.draw(&Text::new(
            label.to_string(),
            (LEGEND_SAMPLE + 10, y),
            font.clone(),
        ))
        .map_err(msg)?;
        y += 20;
    }
    // The marks on this panel's range, one entry per kind: a band or a line sample.
    let (x0, x1) = p.x_range;
    let mut seen: Vec<&str> = Vec::new();
    for m in marks {
        let visible = m
            .until
            .map_or((x0..=x1).contains(&m.x), |u| u >= x0 && m.x <= x1);
        if !visible || seen.contains(&m.label.as_str()) {
            continue;
        }
        seen.push(&m.label);
        let colour = palette_color(m.color);
        if m.until.is_some() {
            area.draw(&Rectangle::new(
                [(4, y - 6), (4 + LEGEND_SAMPLE, y + 6)],
                colour.mix(0.25).filled(),
            ))
            .map_err(msg)?;
        } else {
            area.draw(&PathElement::new(
                vec![
                    (4 + LEGEND_SAMPLE / 2, y - 7),
                    (4 + LEGEND_SAMPLE / 2, y + 7),
                ],
                colour.stroke_width(2),
            ))
            .map_err(msg)?;
        }
        area.draw(&Text::new(
            m.label.clone(),
            (LEGEND_SAMPLE + 10, y),
            font.clone(),
        ))
        .map_err(msg)?;
        y += 20;
    }
    Ok(())
}

/// Tick-label formatter for an axis spanning `range`.
///
/// Ticks are about a tenth of the span apart, so that fixes the precision.
/// Magnitudes below 1e-3 or from 1e5 up use scientific notation (plotters'
/// default would print tiny values as `0.0`), and rounding noise around zero
/// prints as `0` rather than `-0.00`.
fn tick_formatter(range: (f64, f64)) -> impl Fn(&f64) -> String {
    let step = range.1 / 10.0 - range.0 / 10.0;
    let magnitude = range.0.abs().max(range.1.abs());
    move |&v| format_tick(v, step, magnitude)
}

fn format_tick(v: f64, step: f64, magnitude: f64) -> String {
    if !(step.is_finite() && step > 0.0 && v.is_finite()) {
        return format!("{v}");
    }
    let scientific = !(1e-3..1e5).contains(&magnitude);
    // Ticks are multiples of the step, so anything this small is zero.
    let v = if v.abs() < step * 1e-3 { 0.0 } else { v };
    if v == 0.0 && scientific {
        return "0".to_owned();
    }
    // Both casts are of small non-negative integers (clamped to 0..=12).
    if scientific {
        let digits = (magnitude / step).log10().ceil().clamp(0.0, 12.0) as usize;
        format!("{v:.digits$e}")
    } else {
        let decimals = (-step.log10()).ceil().clamp(0.0, 12.0) as usize;
        format!("{v:.decimals$}")
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_series<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    ps: &PreparedSeries<'_>,
) -> Result<(), String> {
    let s = ps.series;
    let style = line_style(s);
    for run in &ps.runs {
        if run.len() == 1 {
            let dot_radius = if s.style == LineStyle::Thin { 1 } else { 3 };
            chart.draw_series(
                run.iter()
                    .map(|&pt| Circle::new(pt, dot_radius, style.filled())),
            )
        } else {
            match s.style {
                LineStyle::Dashed => chart.draw_series(DashedLineSeries::new(
                    run.iter().copied(),
                    DASH_ON,
                    DASH_OFF,
                    style,
                )),
                LineStyle::Solid | LineStyle::Thin => {
                    chart.draw_series(LineSeries::new(run.iter().copied(), style))
                }
            }
        }
        .map_err(msg)?;
    }
    Ok(())
}

/// A time series of one column of the records.
pub fn series(
    records: &[crate::sim::Record],
    label: &str,
    style: LineStyle,
    color: usize,
    f: impl Fn(&crate::sim::Record) -> f64,
) -> Series {
    Series {
        label: Some(label.to_string()),
        x: records.iter().map(|r| r.t).collect(),
        y: records.iter().map(f).collect(),
        style,
        color,
    }
}

/// Labels of the six components of an error vector.
pub const ERROR_COMPONENTS: [&str; 6] = ["p_x", "p_y", "p_z", "e_R,x", "e_R,y", "e_R,z"];

/// [`save_figure`] with the library's error type.
pub fn save_fig(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
) -> Result<[PathBuf; 2], crate::error::Error> {
    save_figure(stem, title, panels, cols).map_err(|e| crate::error::Error::output(stem, e))
}

/// [`save_figure_marked`] with the library's error type.
pub fn save_fig_marked(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
    marks: &[EventMark],
) -> Result<[PathBuf; 2], crate::error::Error> {
    save_figure_marked(stem, title, panels, cols, marks)
        .map_err(|e| crate::error::Error::output(stem, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0);
            let dir = std::env::temp_dir().join(format!(
                "pvfc-plot-{tag}-{}-{nanos}-{}",
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            ));
            std::fs::create_dir_all(&dir).expect("create temp dir");
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn series(
        label: Option<&str>,
        x: Vec<f64>,
        y: Vec<f64>,
        style: LineStyle,
        color: usize,
    ) -> Series {
        Series {
            label: label.map(str::to_owned),
            x,
            y,
            style,
            color,
        }
    }

    /// Two panels: solid + dashed + 24 thin overlays with a legend, and an
    /// error panel with a NaN gap and a constant line.
    fn demo_panels() -> Vec<Panel> {
        let t: Vec<f64> = (0..=200).map(|i| f64::from(i) * 0.05).collect();
        let reference: Vec<f64> = t.iter().map(|&t| (0.6 * t).sin()).collect();
        let estimate: Vec<f64> = t
            .iter()
            .map(|&t| (0.6 * t).sin() * (1.0 - (-t).exp()))
            .collect();
        let mut pos = vec![
            series(Some("reference"), t.clone(), reference, LineStyle::Solid, 0),
            series(Some("estimate"), t.clone(), estimate, LineStyle::Dashed, 1),
        ];
        for k in 0..24 {
            let t0 = f64::from(k) * 0.4;
            let xs: Vec<f64> = (0..=30).map(|i| t0 + f64::from(i) * 0.05).collect();
            let ys: Vec<f64> = xs
                .iter()
                .map(|&t| (0.6 * t).sin() + 0.05 * (t - t0) * f64::from(k % 3))
                .collect();
            let label = (k == 0).then_some("predicted");
            pos.push(series(label, xs, ys, LineStyle::Thin, 2));
        }
        let mut err: Vec<f64> = t.iter().map(|&t| (-0.5 * t).exp()).collect();
        err[80] = f64::NAN;
        err[81] = f64::INFINITY;
        vec![
            Panel {
                title: "Position".into(),
                x_label: "time t [s]".into(),
                y_label: "x [m]".into(),
                series: pos,
            },
            Panel {
                title: "Tracking error".into(),
                x_label: "time t [s]".into(),
                y_label: "|e|".into(),
                series: vec![
                    series(Some("norm of error"), t.clone(), err, LineStyle::Solid, 3),
                    series(
                        Some("bound"),
                        t.clone(),
                        vec![0.25; t.len()],
                        LineStyle::Dashed,
                        6,
                    ),
                ],
            },
        ]
    }

    fn assert_outputs(paths: &[PathBuf; 2], labels: &[&str]) {
        let [png, svg] = paths;
        let bytes = std::fs::read(png).expect("read png");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR");
        assert!(bytes.len() > 10_000, "PNG only {} bytes", bytes.len());
        let text = std::fs::read_to_string(svg).expect("read svg");
        assert!(text.contains("<svg"));
        for l in labels {
            assert!(text.contains(l), "SVG lacks {l:?}");
        }
    }

    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).expect("read png");
        let be =
            |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        (be(16), be(20))
    }

    #[test]
    fn writes_png_and_svg() {
        let dir = TempDir::new("basic");
        let stem = dir.0.join("figure.v1");
        let paths = save_figure(&stem, "Demo figure", &demo_panels(), 2).expect("save");
        assert_eq!(paths[0], dir.0.join("figure.v1.png"));
        assert_eq!(paths[1], dir.0.join("figure.v1.svg"));
        assert!(paths.iter().all(|p| p.is_file()));
        assert_outputs(
            &paths,
            &[
                "Demo figure",
                "Position",
                "Tracking error",
                "reference",
                "estimate",
                "predicted",
                "time t [s]",
            ],
        );
        assert_eq!(
            png_size(&paths[0]),
            (figure_width(2), PANEL_HEIGHT + TITLE_HEIGHT)
        );

        // Dashed series are drawn as many separate strokes in the SVG.
        let svg = std::fs::read_to_string(&paths[1]).expect("read svg");
        let dashed = svg
            .lines()
            .filter(|l| l.contains("<polyline") && l.contains("#D55E00"))
            .count();
        assert!(dashed > 20, "only {dashed} dashed strokes");
    }

    #[test]
    fn marks_in_range_are_drawn_and_named_in_the_legend() {
        let dir = TempDir::new("marks");
        let mark = |x: f64, until: Option<f64>, label: &str| EventMark {
            x,
            until,
            color: 1,
            label: label.into(),
        };
        let marks = [
            mark(2.0, None, "fallback here"),
            mark(3.0, Some(4.0), "target moving"),
            mark(2.5, None, "fallback here"),
            mark(500.0, None, "out of range"),
        ];
        let paths =
            save_figure_marked(&dir.0.join("m"), "marks", &demo_panels(), 2, &marks).expect("save");
        assert_outputs(&paths, &["fallback here", "target moving"]);
        let svg = std::fs::read_to_string(&paths[1]).expect("svg");
        assert!(
            !svg.contains("out of range"),
            "a mark outside the data is not drawn"
        );
        assert_eq!(
            svg.matches("fallback here").count(),
            2,
            "one legend entry per kind and panel"
        );
    }

    #[test]
    fn grid_layout_and_no_title() {
        let dir = TempDir::new("grid");
        let mut panels = demo_panels();
        panels.extend(demo_panels());
        panels.pop();
        let paths = save_figure(&dir.0.join("grid"), "", &panels, 2).expect("save");
        assert_eq!(png_size(&paths[0]), (figure_width(2), 2 * PANEL_HEIGHT));
        // More columns than panels collapses to one row.
        let paths = save_figure(&dir.0.join("wide"), "t", &panels[..1], 5).expect("save");
        assert_eq!(
            png_size(&paths[0]),
            (MIN_FIGURE_WIDTH, PANEL_HEIGHT + TITLE_HEIGHT)
        );
    }

    #[test]
    fn constant_single_point_and_unlabelled_series() {
        let dir = TempDir::new("edge");
        let panels = [Panel {
            title: "edge cases".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                series(None, vec![1.0; 5], vec![2.0; 5], LineStyle::Solid, 0),
                series(None, vec![1.0], vec![2.0], LineStyle::Dashed, 9),
                series(
                    None,
                    vec![f64::NAN, 1.0, f64::NAN],
                    vec![0.0, 2.0, 1.0],
                    LineStyle::Thin,
                    1,
                ),
            ],
        }];
        let paths = save_figure(&dir.0.join("edge"), "edge", &panels, 1).expect("save");
        assert_outputs(&paths, &["edge cases"]);

        // Extreme magnitudes and tiny spans must neither panic nor hang.
        for (x, y) in [
            (vec![0.0, 1.0, 2.0], vec![-1e308, 1.0, 1e308]),
            (vec![0.0, 1.0], vec![-1e300, 1e300]),
            (vec![0.0, 1e-300], vec![1e-310, 2e-310]),
            (vec![1e15, 1e15 + 1.0], vec![1.0, 1.0 + 1e-15]),
        ] {
            let panels = one_series_panel(series(Some("s"), x, y, LineStyle::Dashed, 0));
            save_figure(&dir.0.join("extreme"), "extreme", &panels, 1).expect("save");
        }
    }

    fn assert_rejected(panels: &[Panel], cols: usize, check: impl Fn(&PlotError) -> bool) {
        let dir = TempDir::new("err");
        let stem = dir.0.join("bad");
        let err = save_figure(&stem, "bad", panels, cols).expect_err("must fail");
        assert!(check(&err), "unexpected error {err:?}");
        assert!(!err.to_string().is_empty());
        assert!(!with_suffix(&stem, ".png").exists());
        assert!(!with_suffix(&stem, ".svg").exists());
    }

    fn one_series_panel(s: Series) -> Vec<Panel> {
        vec![Panel {
            title: "p".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![s],
        }]
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert_rejected(
            &one_series_panel(series(None, vec![], vec![], LineStyle::Solid, 0)),
            1,
            |e| {
                matches!(
                    e,
                    PlotError::EmptySeries {
                        panel: 0,
                        series: 0
                    }
                )
            },
        );
        assert_rejected(
            &one_series_panel(series(None, vec![0.0, 1.0], vec![0.0], LineStyle::Solid, 0)),
            1,
            |e| {
                matches!(
                    e,
                    PlotError::LengthMismatch {
                        x_len: 2,
                        y_len: 1,
                        ..
                    }
                )
            },
        );
        assert_rejected(
            &one_series_panel(series(
                None,
                vec![0.0, 1.0, 2.0],
                vec![f64::NAN, f64::INFINITY, f64::NAN],
                LineStyle::Dashed,
                0,
            )),
            1,
            |e| matches!(e, PlotError::NoFiniteData { .. }),
        );
        assert_rejected(&[], 1, |e| matches!(e, PlotError::NoPanels));
        assert_rejected(&demo_panels(), 0, |e| matches!(e, PlotError::ZeroColumns));
        let mut panels = demo_panels();
        panels[1].series.clear();
        let many = vec![demo_panels()[1].clone(); 400];
        assert_rejected(&many, 1, |e| matches!(e, PlotError::FigureTooLarge { .. }));
        assert_rejected(&panels, 2, |e| {
            matches!(e, PlotError::EmptyPanel { panel: 1, .. })
        });
    }

    #[test]
    fn missing_directory_is_an_io_error() {
        let dir = TempDir::new("io");
        let stem = dir.0.join("no-such-dir").join("fig");
        let err = save_figure(&stem, "t", &demo_panels(), 2).expect_err("must fail");
        assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    }

    #[test]
    fn concurrent_figures() {
        let dir = TempDir::new("threads");
        let panels = demo_panels();
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..4)
                .map(|i| {
                    let stem = dir.0.join(format!("thread{i}"));
                    let panels = &panels;
                    scope.spawn(move || save_figure(&stem, &format!("thread {i}"), panels, 1))
                })
                .collect();
            for h in handles {
                let paths = h.join().expect("thread panicked").expect("save");
                assert_outputs(&paths, &["reference", "Position"]);
            }
        });
    }

    #[test]
    fn ranges_runs_and_suffix() {
        let (a, b) = padded_range(3.0, 3.0);
        assert!(a < 3.0 && b > 3.0);
        let (a, b) = padded_range(0.0, 0.0);
        assert_eq!((a, b), (-1.0, 1.0));
        let (a, b) = padded_range(0.0, 10.0);
        assert!((a + 0.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12);
        let (a, b) = padded_range(-f64::MAX, f64::MAX);
        assert!(a.is_finite() && b.is_finite() && a < b);
        assert_eq!(padded_range(f64::INFINITY, f64::NEG_INFINITY), (0.0, 1.0));

        let runs = finite_runs(
            &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            &[0.0, f64::NAN, 2.0, 3.0, f64::NEG_INFINITY, 5.0, -f64::MAX],
        );
        assert_eq!(
            runs,
            vec![
                vec![(0.0, 0.0)],
                vec![(2.0, 2.0), (3.0, 3.0)],
                vec![(5.0, 5.0)]
            ]
        );

        assert_eq!(
            with_suffix(Path::new("a/b.c"), ".png"),
            PathBuf::from("a/b.c.png")
        );
        assert_eq!(palette_color(PALETTE.len() + 1), palette_color(1));

        let f = tick_formatter((-0.05, 1.05));
        assert_eq!(f(&0.5), "0.5");
        assert_eq!(f(&-1e-17), "0.0");
        let f = tick_formatter((2.85, 3.15));
        assert_eq!(f(&2.9), "2.90");
        let f = tick_formatter((-1.1e-4, 1.1e-4));
        assert_eq!(f(&8e-5), "8.0e-5");
        let f = tick_formatter((0.0, 2.0e6));
        assert_eq!(f(&1.5e6), "1.5e6");
        assert_eq!(f(&1e-9), "0");
        assert_eq!(format_tick(f64::NAN, 1.0, 1.0), "NaN");
    }
}
