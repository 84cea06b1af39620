//! Print geometry and text measurement shared by every figure.
//!
//! # The print assumption
//!
//! Figures are laid out in SVG pixels at [`PX_PER_MM`] = 6 px per millimetre of print
//! (152.4 DPI). A figure of one panel column is [`COLUMN_MM`] = 85 mm wide (a journal
//! column); a figure of several columns is [`PAGE_MM`] = 180 mm wide (A4, 210 mm, less 15 mm
//! margins each side). At that size the tick labels ([`TICK_PX`] = 18 px = 3 mm) print at
//! 8.5 pt, above the 8 pt minimum; titles and axis names are larger. A figure printed
//! smaller than its design width shrinks its text in proportion, so the design width is also
//! the smallest width at which it stays readable. PNG files are rasterised at
//! [`crate::output::PNG_SCALE`] pixels per SVG pixel (304.8 DPI at the design width).
//!
//! Text is measured with the bundled font's advance widths (no kerning: a few per cent
//! wider than drawn, which errs on the safe side), so the layout does not guess.

use std::sync::OnceLock;

/// SVG pixels per millimetre of print.
pub const PX_PER_MM: f64 = 6.0;
/// Width of a one-column figure, mm.
pub const COLUMN_MM: f64 = 85.0;
/// Width of a page-wide figure (A4 less margins), mm.
pub const PAGE_MM: f64 = 180.0;
/// Tick labels and legend text, SVG px (8.5 pt at the design width).
pub const TICK_PX: f64 = 18.0;
/// Axis names, SVG px.
pub const AXIS_PX: f64 = 19.0;
/// Panel captions, SVG px.
pub const CAPTION_PX: f64 = 20.0;
/// Figure titles, SVG px.
pub const TITLE_PX: f64 = 22.0;
/// Margin around the figure, SVG px.
pub const MARGIN: f64 = 12.0;
/// One typographic point in millimetres.
pub const PT_MM: f64 = 25.4 / 72.0;

/// The bundled font (DejaVu Sans, Bitstream Vera licence; see `fonts/`).
pub static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
/// Its family name, as the rasteriser's font database knows it.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// The width of a figure of `columns` panel columns, SVG px.
pub fn figure_width(columns: usize) -> f64 {
    (if columns <= 1 { COLUMN_MM } else { PAGE_MM }) * PX_PER_MM
}

/// The print width of a figure `width_px` wide, mm.
pub fn print_width_mm(width_px: f64) -> f64 {
    width_px / PX_PER_MM
}

/// Advance widths of the bundled font, per character, in em (parsed once).
fn advances() -> &'static ttf_parser::Face<'static> {
    static FACE: OnceLock<ttf_parser::Face<'static>> = OnceLock::new();
    FACE.get_or_init(|| ttf_parser::Face::parse(FONT, 0).expect("the bundled font parses"))
}

/// The width of `text` set in the bundled font at `size_px`, SVG px.
pub fn text_width(text: &str, size_px: f64) -> f64 {
    let face = advances();
    let em = f64::from(face.units_per_em());
    let units: f64 = text
        .chars()
        .map(|c| {
            let g = face.glyph_index(c).or_else(|| face.glyph_index('?'));
            g.and_then(|g| face.glyph_hor_advance(g))
                .map_or(em * 0.6, f64::from)
        })
        .sum();
    units / em * size_px
}

/// Breaks `text` into lines no wider than `max_px` at `size_px`, at spaces; a word wider
/// than the line is broken inside.
pub fn wrap(text: &str, size_px: f64, max_px: f64) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    // Only plain spaces break: a no-break space (U+00A0) keeps "Fig. 4" together.
    for word in text.split(' ').filter(|w| !w.is_empty()) {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate, size_px) <= max_px {
            line = candidate;
            continue;
        }
        if !line.is_empty() {
            lines.push(std::mem::take(&mut line));
        }
        // The word alone: split it where it overflows.
        let mut piece = String::new();
        for c in word.chars() {
            piece.push(c);
            if text_width(&piece, size_px) > max_px && piece.chars().count() > 1 {
                let last = piece.pop().expect("two chars at least");
                lines.push(std::mem::take(&mut piece));
                piece.push(last);
            }
        }
        line = piece;
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// The line height for text of `size_px`.
pub fn line_height(size_px: f64) -> f64 {
    (size_px * 1.25).ceil()
}

/// An axis-aligned rectangle in SVG px (`x`, `y` top left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width.
    pub w: f64,
    /// Height.
    pub h: f64,
}

impl Rect {
    /// Right edge.
    pub fn right(&self) -> f64 {
        self.x + self.w
    }

    /// Bottom edge.
    pub fn bottom(&self) -> f64 {
        self.y + self.h
    }

    /// True when the two rectangles share no interior point.
    pub fn disjoint(&self, other: &Rect) -> bool {
        self.right() <= other.x
            || other.right() <= self.x
            || self.bottom() <= other.y
            || other.bottom() <= self.y
    }

    /// True when `other` lies inside `self` (edges included).
    pub fn contains(&self, other: &Rect) -> bool {
        other.x >= self.x
            && other.y >= self.y
            && other.right() <= self.right() + 1e-9
            && other.bottom() <= self.bottom() + 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_measured_with_the_font_and_wrapped_to_the_width() {
        // DejaVu Sans: "i" is much narrower than "W"; widths scale with the size.
        assert!(text_width("iiii", 18.0) < text_width("WWWW", 18.0) / 2.0);
        let w = text_width("channels", 18.0);
        assert!((text_width("channels", 36.0) - 2.0 * w).abs() < 1e-9);
        let long = "Gesture recognition (KNN) against the number of channels (mRMR top k)";
        let lines = wrap(long, 22.0, 300.0);
        assert!(lines.len() >= 3, "{lines:?}");
        assert!(
            lines.iter().all(|l| text_width(l, 22.0) <= 300.0),
            "{lines:?}"
        );
        assert_eq!(lines.join(" "), long);
        // A word longer than the line is broken, not left overflowing.
        let lines = wrap("dm_log_2022-11-07_22:48:42_p1_dynamic.dat.csv", 22.0, 150.0);
        assert!(lines.len() > 1 && lines.iter().all(|l| text_width(l, 22.0) <= 150.0));
    }
}
