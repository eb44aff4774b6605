//! PNG plots (plotters' bitmap backend): the font, and drawing into a temp file renamed onto the
//! target so that a crash never leaves half a PNG. Text uses DejaVu Sans from the system's fonts.

use plotters::prelude::*;
use std::path::{Path, PathBuf};

const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];
static FONT: std::sync::Once = std::sync::Once::new();

/// Registers DejaVu Sans as plotters' "sans-serif" once (the bitmap backend has no built-in font);
/// without it labels may not render (a warning is logged).
pub fn ensure_plot_font() {
    FONT.call_once(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return;
                }
            }
        }
        tracing::warn!("no DejaVu Sans font found; plot labels may not render");
    });
}

/// A plot that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The backend failed to draw.
    #[error("plot {}: {msg}", path.display())]
    Draw { path: PathBuf, msg: String },
    /// File-system error on a path.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The drawing area of [`draw_png`].
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Draws into a temp PNG next to `path` (it keeps the `.png` extension: the backend picks the
/// format by it) and renames it onto `path`; creates the folder.
pub fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), String>,
) -> Result<(), PlotError> {
    ensure_plot_font();
    let io = |p: &Path| {
        let path = p.to_path_buf();
        move |source| PlotError::Io { path, source }
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
    let tmp = path.with_file_name(format!(".{stem}.tmp.png"));
    let draw_err = |msg: String| PlotError::Draw {
        path: path.to_path_buf(),
        msg,
    };
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
        draw(&root).map_err(draw_err)?;
        root.present().map_err(|e| draw_err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}
