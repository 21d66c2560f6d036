//! The log file: what went wrong where an operator has no terminal to read (a panic in a
//! background job, a recording that could not be closed), with time and place, in
//! `$XDG_STATE_HOME/gradcal/gradcal.log` (`~/.local/state/gradcal/gradcal.log`). The desktop app
//! starts it; its messages name the file.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static ACTIVE: OnceLock<PathBuf> = OnceLock::new();

/// Where the log file goes by default.
pub fn default_path() -> Option<PathBuf> {
    let state = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| {
            std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local").join("state"))
        })?;
    Some(state.join("gradcal").join("gradcal.log"))
}

/// The log file in use, once [`start`] succeeded.
pub fn active() -> Option<&'static Path> {
    ACTIVE.get().map(PathBuf::as_path)
}

/// Where to look for details, in words for a message: the log file, or that there is none.
pub fn where_to_look() -> String {
    match active() {
        Some(p) => format!("the details are in {}", p.display()),
        None => "no log file could be opened; run gradcal from a terminal to see the details"
            .to_string(),
    }
}

/// Why the log file was not started.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogFileError {
    #[error("cannot open the log file {path}")]
    Open {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot create the log file's folder {path}")]
    Folder {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Logger(#[from] ::log::SetLoggerError),
}

/// Appends the `log` records of this process (info and above) to `path`, and every panic with
/// its thread and place. Once per process; later calls change nothing.
pub fn start(path: &Path) -> Result<(), LogFileError> {
    if ACTIVE.get().is_some() {
        return Ok(());
    }
    let open = |source| LogFileError::Open {
        path: path.display().to_string(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| LogFileError::Folder {
            path: dir.display().to_string(),
            source,
        })?;
    }
    let file = fern::log_file(path).map_err(open)?;
    fern::Dispatch::new()
        .format(|out, message, record| {
            out.finish(format_args!(
                "{} {} {}: {message}",
                humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
                record.level(),
                record.target()
            ))
        })
        .level(::log::LevelFilter::Info)
        .chain(file)
        .apply()?;
    let _ = ACTIVE.set(path.to_path_buf());
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let thread = std::thread::current();
        ::log::error!(
            "panic in thread {}: {info}\n{}",
            thread.name().unwrap_or("unnamed"),
            std::backtrace::Backtrace::force_capture()
        );
        default(info);
    }));
    ::log::info!("gradcal {} started", env!("CARGO_PKG_VERSION"));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_in_a_job_thread_lands_in_the_log_file_with_its_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state").join("gradcal.log");
        start(&path).unwrap();
        assert_eq!(active(), Some(path.as_path()));
        assert!(where_to_look().contains("gradcal.log"));
        let job = std::thread::Builder::new()
            .name("solver".into())
            .spawn(|| panic!("an index out of range, say"))
            .unwrap();
        assert!(job.join().is_err());
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("started"), "{text}");
        assert!(text.contains("panic in thread solver"), "{text}");
        assert!(text.contains("an index out of range, say"), "{text}");
        assert!(text.contains("logfile.rs"), "the place: {text}");
    }
}
