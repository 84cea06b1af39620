//! A labelled grid of values (mRMR scores per subject and channel, confusion matrices): each
//! cell shaded on one light-to-dark blue scale (monotone in lightness, so it reads in grey and
//! with any colour vision) and its value written in it.

use super::{Area, FigureSummary, PanelSummary, draw_err, draw_lines, font, render, title_lines};
use crate::ReportError;
use crate::layout::{AXIS_PX, MARGIN, Rect, TICK_PX, figure_width, text_width};
use crate::palette;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// What [`heatmap_figure`] draws.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Figure title.
    pub title: String,
    /// Names of the rows, top to bottom.
    pub rows: Vec<String>,
    /// Names of the columns, left to right.
    pub cols: Vec<String>,
    /// What the rows are (left axis name).
    pub row_axis: String,
    /// What the columns are (bottom axis name), with the unit of the values.
    pub col_axis: String,
    /// Shade of each cell in [0, 1] (row-major; `None`: blank).
    pub shade: Vec<Option<f64>>,
    /// Text of each cell (row-major).
    pub text: Vec<String>,
}

/// The shade for `v` in [0, 1]: white to Okabe-Ito blue's dark end.
fn shade(v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * v).round() as u8;
    RGBColor(lerp(255.0, 8.0), lerp(255.0, 69.0), lerp(255.0, 148.0))
}

/// Draws a grid to `path` (SVG or PNG by extension), one column (85 mm) wide when it fits,
/// else page wide.
///
/// Errors: an empty grid, cells that do not match the rows and columns, an extension other
/// than svg or png, or a file that cannot be written.
pub fn heatmap_figure(grid: &Grid, path: &Path) -> Result<FigureSummary, ReportError> {
    let (nr, nc) = (grid.rows.len(), grid.cols.len());
    if nr == 0 || nc == 0 || grid.shade.len() != nr * nc || grid.text.len() != nr * nc {
        return Err(ReportError::Empty {
            what: "grid figure",
            reason: format!(
                "{nr} rows, {nc} columns, {} shades, {} texts",
                grid.shade.len(),
                grid.text.len()
            ),
        });
    }
    let row_w = grid
        .rows
        .iter()
        .map(|r| text_width(r, TICK_PX))
        .fold(0.0, f64::max);
    let cell_text_w = grid
        .text
        .iter()
        .chain(&grid.cols)
        .map(|t| text_width(t, TICK_PX))
        .fold(0.0, f64::max);
    let cell_w = (cell_text_w + 12.0).max(40.0);
    let cell_h = 34.0;
    let row_w = row_w.max(text_width(&grid.row_axis, AXIS_PX));
    let left = MARGIN + row_w + 10.0;
    let need = left + nc as f64 * cell_w + MARGIN;
    let width = if need <= figure_width(1) {
        figure_width(1)
    } else {
        figure_width(2)
    };
    let cell_w = cell_w.max(((width - left - MARGIN) / nc as f64).min(cell_w * 1.6));
    let (title, title_h) = title_lines(&grid.title, width);
    // The row axis's name heads the row names, above the grid.
    let top = MARGIN + title_h + crate::layout::line_height(AXIS_PX) + 6.0;
    let grid_h = nr as f64 * cell_h;
    let height = top + grid_h + TICK_PX * 1.5 + AXIS_PX * 1.6 + MARGIN;
    let size = (width as u32, height.ceil() as u32);
    let draw = |root: &Area<'_>| -> Result<Vec<PanelSummary>, ReportError> {
        let e = draw_err(path);
        let s = |m: &dyn std::fmt::Display| e(m);
        draw_lines(root, &title, width / 2.0, MARGIN, crate::layout::TITLE_PX)
            .map_err(|m| e(&m))?;
        for r in 0..nr {
            let y = top + r as f64 * cell_h;
            root.draw(&Text::new(
                grid.rows[r].clone(),
                ((left - 8.0) as i32, (y + cell_h / 2.0) as i32),
                font(TICK_PX).pos(Pos::new(HPos::Right, VPos::Center)),
            ))
            .map_err(|m| s(&m))?;
            for c in 0..nc {
                let x = left + c as f64 * cell_w;
                let i = r * nc + c;
                let fill = grid.shade[i].map_or(WHITE, shade);
                root.draw(&Rectangle::new(
                    [
                        (x as i32, y as i32),
                        ((x + cell_w) as i32, (y + cell_h) as i32),
                    ],
                    fill.filled(),
                ))
                .map_err(|m| s(&m))?;
                root.draw(&Rectangle::new(
                    [
                        (x as i32, y as i32),
                        ((x + cell_w) as i32, (y + cell_h) as i32),
                    ],
                    palette::GRID.stroke_width(1),
                ))
                .map_err(|m| s(&m))?;
                let dark = grid.shade[i].is_some_and(|v| v > 0.55);
                let ink = if dark { WHITE } else { palette::INK };
                root.draw(&Text::new(
                    grid.text[i].clone(),
                    ((x + cell_w / 2.0) as i32, (y + cell_h / 2.0) as i32),
                    font(TICK_PX)
                        .color(&ink)
                        .pos(Pos::new(HPos::Center, VPos::Center)),
                ))
                .map_err(|m| s(&m))?;
            }
        }
        let below = top + grid_h + 4.0;
        for (c, name) in grid.cols.iter().enumerate() {
            root.draw(&Text::new(
                name.clone(),
                ((left + (c as f64 + 0.5) * cell_w) as i32, below as i32),
                font(TICK_PX).pos(Pos::new(HPos::Center, VPos::Top)),
            ))
            .map_err(|m| s(&m))?;
        }
        root.draw(&Text::new(
            grid.col_axis.clone(),
            (
                (left + nc as f64 * cell_w / 2.0) as i32,
                (below + TICK_PX * 1.4) as i32,
            ),
            font(AXIS_PX).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(|m| s(&m))?;
        root.draw(&Text::new(
            grid.row_axis.clone(),
            ((left - 8.0) as i32, (top - 4.0) as i32),
            font(AXIS_PX).pos(Pos::new(HPos::Right, VPos::Bottom)),
        ))
        .map_err(|m| s(&m))?;
        Ok(vec![PanelSummary {
            title: grid.title.clone(),
            metric: "",
            lines: grid.rows.clone(),
            markers: Vec::new(),
            plot_area: Rect {
                x: left,
                y: top,
                w: nc as f64 * cell_w,
                h: grid_h,
            },
            x_range: (0.0, nc as f64),
            y_range: (nr as f64, 0.0),
        }])
    };
    let (panels, format, _) = render(path, size, draw)?;
    Ok(FigureSummary::laid_out(
        panels, size, width, title, title_h, None, format,
    ))
}
