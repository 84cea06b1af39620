//! Colours and marks: the Okabe-Ito palette (safe for the common colour-vision
//! deficiencies; Okabe and Ito, "Color Universal Design", 2008) and, since colour is lost in
//! grey print, a marker shape and dash pattern per series as well.

use plotters::style::RGBColor;

/// Black: the mean line (nothing else in a figure is pure black, so tests can find it).
pub const BLACK: RGBColor = RGBColor(0, 0, 0);
/// Text, axes and tick marks.
pub const INK: RGBColor = RGBColor(51, 51, 51);
/// Light grid lines.
pub const GRID: RGBColor = RGBColor(225, 225, 225);
/// Okabe-Ito orange.
pub const ORANGE: RGBColor = RGBColor(230, 159, 0);
/// Okabe-Ito sky blue.
pub const SKY_BLUE: RGBColor = RGBColor(86, 180, 233);
/// Okabe-Ito bluish green.
pub const BLUISH_GREEN: RGBColor = RGBColor(0, 158, 115);
/// Okabe-Ito yellow (too light for thin lines on white; used only for fills).
pub const YELLOW: RGBColor = RGBColor(240, 228, 66);
/// Okabe-Ito blue.
pub const BLUE: RGBColor = RGBColor(0, 114, 178);
/// Okabe-Ito vermilion: fixed channel sets and quirk marks, never a subject.
pub const VERMILION: RGBColor = RGBColor(213, 94, 0);
/// Okabe-Ito reddish purple.
pub const PURPLE: RGBColor = RGBColor(204, 121, 167);
/// Subjects beyond the named ones: one light grey.
pub const CROWD: RGBColor = RGBColor(170, 170, 170);

/// Series colours in order (subjects, channels, models): the palette less black (the
/// mean), yellow (too light) and vermilion (reserved).
pub const SERIES: [RGBColor; 5] = [BLUE, ORANGE, BLUISH_GREEN, PURPLE, SKY_BLUE];

/// A marker shape, so series stay apart without colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// Filled circle.
    Circle,
    /// Filled square.
    Square,
    /// Filled triangle pointing up.
    Triangle,
    /// Filled diamond.
    Diamond,
    /// Upright cross.
    Cross,
    /// Hollow circle.
    Ring,
}

/// Marker shapes in order. Six shapes and five colours: series i and j share both only when
/// they are 30 apart.
pub const MARKERS: [Marker; 6] = [
    Marker::Circle,
    Marker::Square,
    Marker::Triangle,
    Marker::Diamond,
    Marker::Cross,
    Marker::Ring,
];

/// Dash patterns (dash, gap in px; `None` solid) in order, one more cue in grey.
pub const DASHES: [Option<(u32, u32)>; 3] = [None, Some((10, 5)), Some((3, 4))];

/// The style of series `i`: colour, marker and dash pattern.
pub fn series(i: usize) -> (RGBColor, Marker, Option<(u32, u32)>) {
    (
        SERIES[i % SERIES.len()],
        MARKERS[i % MARKERS.len()],
        DASHES[(i / SERIES.len()) % DASHES.len()],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_thirty_series_differ_in_colour_or_marker_and_avoid_reserved_colours() {
        let styles: Vec<_> = (0..30).map(series).collect();
        for i in 0..30 {
            for j in 0..i {
                assert!(
                    (styles[i].0, styles[i].1) != (styles[j].0, styles[j].1),
                    "{i} and {j}"
                );
            }
            assert!(styles[i].0 != BLACK && styles[i].0 != VERMILION && styles[i].0 != YELLOW);
        }
    }
}
