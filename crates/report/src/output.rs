//! Writing a figure: SVG as drawn, or PNG rasterised from that same SVG by `resvg`, with
//! the bundled font as the only font (no system fonts), so the pixels are the same on every
//! machine.

use crate::ReportError;
use crate::layout::{FONT, FONT_FAMILY};
use std::path::Path;
use std::sync::{Arc, OnceLock};

/// PNG pixels per SVG pixel: 2, i.e. 304.8 DPI at the design width (see [`crate::layout`]).
pub const PNG_SCALE: f32 = 2.0;

/// The image formats a figure can be written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// Scalable vector graphics, as drawn.
    Svg,
    /// Portable network graphics, rasterised at [`PNG_SCALE`].
    Png,
}

impl ImageFormat {
    /// The extensions accepted, for messages.
    pub const ACCEPTED: &'static str = "svg, png";

    /// The format named by a file's extension (case-insensitive).
    ///
    /// Errors: no extension, or one other than `svg` and `png`; the message names the file
    /// and the extension and lists the accepted ones.
    pub fn from_path(path: &Path) -> Result<Self, ReportError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("svg") => Ok(Self::Svg),
            Some("png") => Ok(Self::Png),
            other => Err(ReportError::Format {
                path: path.display().to_string(),
                extension: other.map_or_else(|| "(none)".to_string(), |e| format!(".{e}")),
            }),
        }
    }
}

/// The font database: the bundled font only, standing in for every generic family.
fn fonts() -> Arc<resvg::usvg::fontdb::Database> {
    static DB: OnceLock<Arc<resvg::usvg::fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = resvg::usvg::fontdb::Database::new();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family(FONT_FAMILY);
        db.set_serif_family(FONT_FAMILY);
        db.set_monospace_family(FONT_FAMILY);
        Arc::new(db)
    })
    .clone()
}

/// Parses an SVG document with the bundled font (text becomes outlines).
pub fn parse_svg(svg: &str) -> Result<resvg::usvg::Tree, String> {
    let opt = resvg::usvg::Options {
        font_family: FONT_FAMILY.to_string(),
        fontdb: fonts(),
        ..Default::default()
    };
    resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| format!("the figure's SVG: {e}"))
}

/// Rasterises an SVG document at `scale` PNG pixels per SVG pixel, on white.
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, String> {
    let tree = parse_svg(svg)?;
    let size = tree
        .size()
        .to_int_size()
        .scale_by(scale)
        .ok_or("empty figure")?;
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| format!("a {}x{} image is too large", size.width(), size.height()))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| format!("encoding the PNG: {e}"))
}

/// Writes a drawn figure to `path`, as SVG or PNG by its extension.
pub fn write_figure(svg: &str, path: &Path) -> Result<ImageFormat, ReportError> {
    let format = ImageFormat::from_path(path)?;
    let err = |reason: String| ReportError::Draw {
        path: path.display().to_string(),
        reason,
    };
    let bytes = match format {
        ImageFormat::Svg => svg.as_bytes().to_vec(),
        ImageFormat::Png => svg_to_png(svg, PNG_SCALE).map_err(err)?,
    };
    std::fs::write(path, bytes).map_err(|e| err(e.to_string()))?;
    Ok(format)
}
