//! The calibration report a survey can file: one self-contained HTML page (inline SVG figures,
//! no script, nothing fetched from anywhere), readable on a phone and printable to PDF.
//! `--batch --report` and the app's "Save report" both call [`Figures::new`] ([`figures`]: what
//! is drawn, from the logs) and [`html`] ([`page`]: the page, every number from the
//! coefficient file's `quality` and `inputs`, so it says what the file says); [`svg`] draws.

pub mod figures;
pub mod page;
pub mod svg;

use std::path::Path;

pub use figures::{BeforeAfter, Figures, POINTS, ReportError, Runs, flight_at_sensors};
pub use page::html;

/// Writes the page to `path` whole or not at all; never over a log, a device or a folder.
pub fn write(path: &Path, page: &str) -> std::io::Result<()> {
    crate::fsutil::not_a_log(path, "the report")?;
    crate::fsutil::write_atomically(path, page.as_bytes())
}
