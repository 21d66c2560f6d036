//! Small file-system helpers shared by every writer of output files.

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` so that readers see the complete old file or the complete new one,
/// never a part: the bytes go to a temporary file in the same folder, are synced, and the
/// temporary file is renamed over `path`.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    refuse_non_regular(path)?;
    let tmp = temporary_beside(path)?;
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A file written as it goes that readers see only complete: the bytes go to a temporary
/// file in the same folder, which [`AtomicFile::commit`] syncs and renames over the path; one
/// dropped without a commit (an error, an interruption) is removed, and the path is untouched.
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Starts writing what will be `path`.
    pub fn create(path: &Path) -> std::io::Result<AtomicFile> {
        refuse_non_regular(path)?;
        let tmp = temporary_beside(path)?;
        let file = std::fs::File::create(&tmp)?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(std::io::BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// Syncs the bytes and puts the file in place.
    pub fn commit(mut self) -> std::io::Result<()> {
        let file = self.file.take().expect("an uncommitted file is open");
        let result = (|| {
            let file = file.into_inner().map_err(|e| e.into_error())?;
            file.sync_all()?;
            std::fs::rename(&self.tmp, &self.path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("open until committed").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("open until committed").flush()
    }
}

impl std::io::Seek for AtomicFile {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.as_mut().expect("open until committed").seek(to)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// The temporary file beside `path` that an atomic write goes through.
fn temporary_beside(path: &Path) -> std::io::Result<std::path::PathBuf> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{} names no file", path.display())))?;
    Ok(dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// Refuses an output path that exists and is not a regular file (a device, a pipe, a folder):
/// renaming over `/dev/null` would replace the device, and a pipe would never end.
pub fn refuse_non_regular(path: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} exists and is not a regular file (a device, a pipe, a folder or a link): give a file to write",
                path.display()
            ),
        )),
        _ => Ok(()),
    }
}

/// Refuses an input path that is not a regular file (a device such as `/dev/zero`, a pipe, a
/// folder): a device never ends and a pipe without a writer blocks the open itself, so this
/// looks before opening. A path that does not exist is left to the open, which names it.
pub fn require_regular_input(path: &Path) -> std::io::Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a device, a pipe or a folder): give the file itself",
        )),
        _ => Ok(()),
    }
}

/// The bytes of the small input file at `path` (a coefficient file, a head-terms file, a truth
/// file): refused unless it is a regular file ([`require_regular_input`]), and read no further
/// than `max_bytes`; `Ok(None)` when it is longer (it is not such a file, and its contents must
/// not be held or echoed).
pub fn read_small_input(path: &Path, max_bytes: u64) -> std::io::Result<Option<Vec<u8>>> {
    use std::io::Read;
    require_regular_input(path)?;
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(max_bytes + 1)
        .read_to_end(&mut bytes)?;
    Ok((bytes.len() as u64 <= max_bytes).then_some(bytes))
}

/// An error where `path` is a log ([`is_log`]), which gradcal never writes over: `what` is
/// the output that would have gone there ("the report").
pub fn not_a_log(path: &Path, what: &str) -> std::io::Result<()> {
    if is_log(path) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            format!(
                "{} is a log: gradcal never overwrites a log; give {what} another name",
                path.display()
            ),
        ));
    }
    Ok(())
}

/// Whether `path` holds a log: an MCAP file, or a CSV whose header has the SPEC columns
/// `t_s` and `b0x`. Outputs never replace one.
pub fn is_log(path: &Path) -> bool {
    use std::io::Read;
    // As much as the CSV reader takes for its first line.
    let mut head = Vec::new();
    if std::fs::File::open(path)
        .and_then(|f| f.take(64 * 1024).read_to_end(&mut head))
        .is_err()
    {
        return false;
    }
    let head = &head[..];
    if head.starts_with(b"\x89MCAP") {
        return true;
    }
    let first = head.split(|&b| b == b'\n').next().unwrap_or(&[]);
    let first = String::from_utf8_lossy(first);
    let cells: Vec<&str> = first
        .trim_start_matches('\u{feff}')
        .split(',')
        .map(|c| c.trim().trim_matches('"').trim())
        .collect();
    cells.contains(&"t_s") && cells.contains(&"b0x")
}

/// SHA-256 of a file's contents, lower-case hex.
pub fn sha256_hex(path: &Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher)?;
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}
