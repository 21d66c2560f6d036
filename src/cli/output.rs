//! What the command line may write where: an output is never an input, never a log, never a
//! device, and replaces an existing file only when gradcal wrote one like it (or with
//! `--overwrite`). `--batch` and `apply` both check their outputs here.

use std::path::Path;

use anyhow::{Result, bail};

/// The header of `apply`'s output (docs/OPERATOR.md, "Command reference").
pub(super) const CORRECTED_HEADER: &str = "t_s,gxx,gyx,gzx,gxz,gyz,gzz,ct";

/// The file a path names, whether or not it exists yet: its folder resolved (`.`, `..`,
/// links) and its name; `None` where the folder does not exist.
pub(super) fn resolved(path: &Path) -> Option<std::path::PathBuf> {
    if let Ok(p) = std::fs::canonicalize(path) {
        return Some(p);
    }
    let name = path.file_name()?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    let dir = std::fs::canonicalize(dir.unwrap_or(Path::new("."))).ok()?;
    Some(dir.join(name))
}

/// Refuses an output path (given as `option`) that is one of the inputs, an existing log (MCAP
/// or CSV), not a regular file (gradcal never overwrites a log, nor a device) or in a folder
/// that does not exist.
pub(super) fn check_output(
    out: &Path,
    option: &str,
    inputs: &[&Path],
    kind: Output,
    overwrite: bool,
) -> Result<()> {
    crate::fsutil::refuse_non_regular(out)?;
    // Found out before the solve, not after it.
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        bail!(
            "the folder of {option} {} does not exist: give a file in an existing folder",
            out.display()
        );
    }
    if let Some(o) = resolved(out) {
        for i in inputs {
            if resolved(i).as_ref() == Some(&o) {
                bail!(
                    "the output {} is also an input: give another {option}",
                    out.display()
                );
            }
        }
    }
    // `apply`'s MCAP holds the log's topics beside the corrected ones, but is its own output.
    let own_corrected_mcap = matches!(kind, Output::Corrected) && kind.written_by_gradcal(out);
    if out.exists() && crate::fsutil::is_log(out) && !own_corrected_mcap {
        bail!(
            "{} is a log: gradcal never overwrites a log; give another {option}",
            out.display()
        );
    }
    if out.exists() && !overwrite && !kind.written_by_gradcal(out) {
        bail!(
            "{} exists and is not {} gradcal wrote: give another {option}, or add --overwrite to replace it",
            out.display(),
            kind.words()
        );
    }
    // A folder that exists but takes no file (read-only, `/proc`) is found now too: a file
    // beside the output is made and removed at once, as the write will make one.
    if let Err(e) = crate::fsutil::AtomicFile::create(out) {
        bail!("cannot write {option} {}: {e}", out.display());
    }
    Ok(())
}

/// What an output holds: an existing file is replaced only when gradcal wrote one like it
/// (or with `--overwrite`; a log never).
#[derive(Debug, Clone, Copy)]
pub(super) enum Output {
    Coefficients,
    Report,
    Corrected,
}

impl Output {
    fn words(self) -> &'static str {
        match self {
            Output::Coefficients => "a coefficient file",
            Output::Report => "a calibration report",
            Output::Corrected => "a file of corrected samples",
        }
    }

    /// Whether the file at `path` starts as gradcal's outputs of this kind do.
    fn written_by_gradcal(self, path: &Path) -> bool {
        use std::io::Read;
        let mut head = Vec::new();
        if std::fs::File::open(path)
            .and_then(|f| f.take(4096).read_to_end(&mut head))
            .is_err()
        {
            return false;
        }
        let head = String::from_utf8_lossy(&head);
        match self {
            Output::Coefficients => head.contains("\"gradcal.coefficients\""),
            Output::Report => {
                head.starts_with("<!DOCTYPE html>") && head.contains("<title>Calibration report:")
            }
            Output::Corrected => {
                head.lines().next() == Some(CORRECTED_HEADER)
                    || (head.starts_with("\u{fffd}MCAP")
                        && head.contains(crate::log::mcap::CORRECTED_LIBRARY))
            }
        }
    }
}
