//! What every figure shares: the page layout (title block, panels, legend band), text in
//! the bundled font's metrics, markers, and the summary handed back to callers and tests.

pub mod channel;
pub mod heatmap;
pub mod recording;
pub mod timecourse;

use crate::ReportError;
use crate::layout::{self, MARGIN, Rect, TICK_PX, line_height, print_width_mm, text_width, wrap};
use crate::output::{ImageFormat, write_figure};
use crate::palette::{self, Marker};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// What a figure holds and where its parts are, for callers and tests. Coordinates are SVG
/// pixels (PNG pixels are [`crate::output::PNG_SCALE`] times these).
#[derive(Debug, Clone, PartialEq)]
pub struct FigureSummary {
    /// One entry per panel, row by row.
    pub panels: Vec<PanelSummary>,
    /// Canvas width and height, SVG px.
    pub size: (f64, f64),
    /// The width the figure is laid out to print at, mm (see [`crate::layout`]).
    pub print_width_mm: f64,
    /// The title, as wrapped onto lines.
    pub title: Vec<String>,
    /// Where the title block is.
    pub title_box: Rect,
    /// Where the legend band is (outside every plot area), if there is a legend.
    pub legend_box: Option<Rect>,
    /// The format written.
    pub format: ImageFormat,
}

impl FigureSummary {
    /// The summary of a figure laid out as every figure of this crate is: the title block at
    /// the top margin and the legend band (its top and height, when there is a legend) both
    /// spanning the canvas inside the side margins.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn laid_out(
        panels: Vec<PanelSummary>,
        size: (u32, u32),
        width: f64,
        title: Vec<String>,
        title_h: f64,
        legend: Option<(f64, f64)>,
        format: ImageFormat,
    ) -> Self {
        let inner_w = width - 2.0 * MARGIN;
        FigureSummary {
            panels,
            size: (f64::from(size.0), f64::from(size.1)),
            print_width_mm: print_width_mm(width),
            title_box: Rect {
                x: MARGIN,
                y: MARGIN,
                w: inner_w,
                h: title_h,
            },
            title,
            legend_box: legend.map(|(y, h)| Rect {
                x: MARGIN,
                y,
                w: inner_w,
                h,
            }),
            format,
        }
    }
}

/// One panel of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelSummary {
    /// Panel title.
    pub title: String,
    /// The quantity on the y axis, with its unit.
    pub metric: &'static str,
    /// The lines drawn, in drawing order (e.g. the subjects, then `mean`).
    pub lines: Vec<String>,
    /// Fixed channel sets drawn as single markers (their mean), e.g. `{2,5,8}`.
    pub markers: Vec<String>,
    /// The plot area (inside the axes), SVG px.
    pub plot_area: Rect,
    /// The x axis range, data units (left to right edge of the plot area).
    pub x_range: (f64, f64),
    /// The y axis range, data units (bottom to top edge of the plot area).
    pub y_range: (f64, f64),
}

impl PanelSummary {
    /// Where a data point is drawn, SVG px.
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let a = &self.plot_area;
        let fx = (x - self.x_range.0) / (self.x_range.1 - self.x_range.0);
        let fy = (y - self.y_range.0) / (self.y_range.1 - self.y_range.0);
        (a.x + fx * a.w, a.bottom() - fy * a.h)
    }
}

/// The file name of `path` for a title, percent-decoded (the pilot logger writes
/// `22%3A48%3A42` for `22:48:42`); a name that does not decode to UTF-8 is kept as it is.
pub fn display_name(path: &Path) -> String {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    percent_encoding::percent_decode_str(&name)
        .decode_utf8()
        .map_or(name.clone(), |s| s.into_owned())
}

/// A text style of `px` SVG pixels in the ink colour. (plotters writes `font-size` as the
/// given size divided by 1.24, hence the factor.)
pub(crate) fn font(px: f64) -> TextStyle<'static> {
    ("sans-serif", px * 1.24).into_font().color(&palette::INK)
}

/// The error for a failed drawing step on `path`.
pub(crate) fn draw_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> ReportError + '_ {
    move |e| ReportError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// The drawing area type of every figure.
pub(crate) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Draws centred lines of text from `top`, returns the height used.
pub(crate) fn draw_lines(
    area: &Area<'_>,
    lines: &[String],
    centre_x: f64,
    top: f64,
    px: f64,
) -> Result<f64, String> {
    let lh = line_height(px);
    for (i, l) in lines.iter().enumerate() {
        let style = font(px).pos(Pos::new(HPos::Center, VPos::Top));
        area.draw(&Text::new(
            l.clone(),
            (centre_x as i32, (top + i as f64 * lh) as i32),
            style,
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(lines.len() as f64 * lh)
}

/// The title block of a figure `width` wide: wrapped lines and their height.
pub(crate) fn title_lines(title: &str, width: f64) -> (Vec<String>, f64) {
    let lines = wrap(title, layout::TITLE_PX, width - 2.0 * MARGIN);
    let h = lines.len() as f64 * line_height(layout::TITLE_PX) + 6.0;
    (lines, h)
}

/// How a legend entry is drawn.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Swatch {
    /// Line or marker colour.
    pub colour: RGBColor,
    /// Line width (0: no line).
    pub line: u32,
    /// Dash pattern of the line.
    pub dash: Option<(u32, u32)>,
    /// Marker, if any.
    pub marker: Option<Marker>,
}

/// One legend entry.
#[derive(Debug, Clone)]
pub(crate) struct LegendEntry {
    /// Text.
    pub label: String,
    /// Its sample.
    pub swatch: Swatch,
}

const SWATCH_W: f64 = 34.0;
const ENTRY_GAP: f64 = 22.0;

/// Lays the entries out in rows that fit `width`: positions (x offset, row) and height.
pub(crate) fn legend_layout(entries: &[LegendEntry], width: f64) -> (Vec<(f64, usize)>, f64) {
    let lh = line_height(TICK_PX) + 4.0;
    let (mut x, mut row) = (0.0, 0);
    let mut pos = Vec::new();
    for e in entries {
        let w = SWATCH_W + 6.0 + text_width(&e.label, TICK_PX);
        if x > 0.0 && x + w > width {
            x = 0.0;
            row += 1;
        }
        pos.push((x, row));
        x += w + ENTRY_GAP;
    }
    let rows = if entries.is_empty() { 0 } else { row + 1 };
    (pos, rows as f64 * lh + if rows > 0 { 8.0 } else { 0.0 })
}

/// Draws a legend band laid out by [`legend_layout`] with its top left at `(x0, y0)`.
pub(crate) fn draw_legend(
    area: &Area<'_>,
    entries: &[LegendEntry],
    layout: &[(f64, usize)],
    x0: f64,
    y0: f64,
) -> Result<(), String> {
    let lh = line_height(TICK_PX) + 4.0;
    for (e, &(dx, row)) in entries.iter().zip(layout) {
        let x = x0 + dx;
        let cy = y0 + 4.0 + row as f64 * lh + lh / 2.0;
        let s = e.swatch;
        if s.line > 0 {
            let style = s.colour.stroke_width(s.line);
            match s.dash {
                None => area
                    .draw(&PathElement::new(
                        vec![(x as i32, cy as i32), ((x + SWATCH_W) as i32, cy as i32)],
                        style,
                    ))
                    .map_err(|e| e.to_string())?,
                Some((on, off)) => {
                    let mut t = 0.0;
                    while t < SWATCH_W {
                        let end = (t + f64::from(on)).min(SWATCH_W);
                        area.draw(&PathElement::new(
                            vec![((x + t) as i32, cy as i32), ((x + end) as i32, cy as i32)],
                            style,
                        ))
                        .map_err(|e| e.to_string())?;
                        t = end + f64::from(off);
                    }
                }
            }
        }
        if let Some(m) = s.marker {
            draw_marker(area, (x + SWATCH_W / 2.0, cy), m, s.colour, 5.0)?;
        }
        area.draw(&Text::new(
            e.label.clone(),
            ((x + SWATCH_W + 6.0) as i32, cy as i32),
            font(TICK_PX).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Draws a marker of radius `r` centred on a canvas point.
pub(crate) fn draw_marker(
    area: &Area<'_>,
    (x, y): (f64, f64),
    marker: Marker,
    colour: RGBColor,
    r: f64,
) -> Result<(), String> {
    let p = |dx: f64, dy: f64| ((x + dx).round() as i32, (y + dy).round() as i32);
    let res = match marker {
        Marker::Circle => area.draw(&Circle::new(p(0.0, 0.0), r as i32, colour.filled())),
        Marker::Ring => area.draw(&Circle::new(p(0.0, 0.0), r as i32, colour.stroke_width(2))),
        Marker::Square => {
            let s = r * 0.85;
            area.draw(&Polygon::new(
                vec![p(-s, -s), p(s, -s), p(s, s), p(-s, s)],
                colour.filled(),
            ))
        }
        Marker::Triangle => area.draw(&Polygon::new(
            vec![p(0.0, -r * 1.1), p(r, r * 0.8), p(-r, r * 0.8)],
            colour.filled(),
        )),
        Marker::Diamond => area.draw(&Polygon::new(
            vec![p(0.0, -r * 1.2), p(r, 0.0), p(0.0, r * 1.2), p(-r, 0.0)],
            colour.filled(),
        )),
        Marker::Cross => area
            .draw(&PathElement::new(
                vec![p(-r, 0.0), p(r, 0.0)],
                colour.stroke_width(3),
            ))
            .and_then(|_| {
                area.draw(&PathElement::new(
                    vec![p(0.0, -r), p(0.0, r)],
                    colour.stroke_width(3),
                ))
            }),
    };
    res.map_err(|e| e.to_string())
}

/// The plot area of a chart as a [`Rect`].
pub(crate) fn plot_rect<DB: DrawingBackend, CT: plotters::coord::CoordTranslate>(
    chart: &ChartContext<'_, DB, CT>,
) -> Rect {
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    Rect {
        x: f64::from(xr.start),
        y: f64::from(yr.start),
        w: f64::from(xr.end - xr.start),
        h: f64::from(yr.end - yr.start),
    }
}

/// Draws into an SVG string of `size`, then writes it to `path` (SVG or PNG by extension).
/// The format is checked before anything is drawn.
pub(crate) fn render<T>(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> Result<T, ReportError>,
) -> Result<(T, ImageFormat, String), ReportError> {
    ImageFormat::from_path(path)?;
    let mut svg = String::new();
    let out = {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(path)(&e))?;
        let out = draw(&root)?;
        root.present().map_err(|e| draw_err(path)(&e))?;
        out
    };
    let format = write_figure(&svg, path)?;
    Ok((out, format, svg))
}
