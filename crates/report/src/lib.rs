//! The paper's figures, drawn from wristemg's results, as SVG or PNG.
//!
//! - [`channel_figure`]: a channel study's metric against the number of channels, one line
//!   per subject and their mean (Pitzalis et al., Figure 4 for GR accuracy; the same layout
//!   for FE's MdAPE and RMSE, which the paper reports in its text), one column per
//!   cross-validation scheme.
//! - [`timecourse_figure`]: one or more models' per-sample predictions on one recording
//!   against its ground truth (Figure 5 for GR: a panel per model, the label as a line and the
//!   predicted gesture as dots; Figures 6-7 for FE: the measured force and each model's
//!   estimate on one panel).
//!
//! Every figure is drawn once, as SVG, with `plotters`; a `.png` path rasterises that SVG
//! with `resvg` and the bundled DejaVu Sans ([`output`]), so there is one drawing path and
//! the pixels do not depend on the machine's fonts. Sizes are chosen for print: see
//! [`layout`] for the canvas and DPI assumption (85 mm column, 180 mm page width, tick labels
//! 8.5 pt). Colours come from the Okabe-Ito palette with a marker shape and dash per series
//! ([`palette`]), so subjects stay apart in grey. Legends sit in a band below the panels,
//! never over data.
//!
//! ```no_run
//! # fn results() -> Vec<wristemg_pipeline::StudyResult> { unimplemented!() }
//! let summary = wristemg_report::channel_figure(&results(), "fig4.png".as_ref()).unwrap();
//! assert_eq!(summary.panels.len(), 2); // e.g. shuffled5 and blocked5, GR
//! ```
#![forbid(unsafe_code)]

pub mod figure;
pub mod html;
pub mod layout;
pub mod output;
pub mod palette;

pub use figure::channel::channel_figure;
pub use figure::heatmap::{Grid, heatmap_figure};
pub use figure::recording::recording_figure;
pub use figure::timecourse::{Run, timecourse_figure};
pub use figure::{FigureSummary, PanelSummary, display_name};
pub use html::{ReportInput, ReportSummary, Timecourse, write_report};
pub use layout::Rect;
pub use output::{ImageFormat, svg_to_png, write_figure};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// Nothing to draw.
    #[error("{what}: nothing to draw ({reason})")]
    Empty {
        /// What was asked for.
        what: &'static str,
        /// Why it is empty.
        reason: String,
    },
    /// An output file whose extension names no image format this crate writes.
    #[error(
        "{path}: cannot write a figure as {extension}: expected a file name ending in .svg or .png"
    )]
    Format {
        /// The output file.
        path: String,
        /// Its extension (`.pdf`), or `(none)`.
        extension: String,
    },
    /// Drawing or writing the file failed.
    #[error("{path}: {reason}")]
    Draw {
        /// The output file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}
