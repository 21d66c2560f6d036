//! CSV logs (SPEC.md section 2.2): one header line, one row per fluxgate sample, required columns
//! in any order, optional attitude and position, unknown columns ignored.

use std::path::Path;

use super::cutter::Cutter;
use super::{Log, LogError, RawStreams};

const FLUX_COLUMNS: [&str; 12] = [
    "b0x", "b0y", "b0z", "b1x", "b1y", "b1z", "b2x", "b2y", "b2z", "b3x", "b3y", "b3z",
];
const ATTITUDE_COLUMNS: [&str; 3] = ["roll_deg", "pitch_deg", "yaw_deg"];
const POSITION_COLUMNS: [&str; 3] = ["lat_deg", "lon_deg", "alt_m"];
const TEMPERATURE_COLUMNS: [&str; 4] = ["temp0_C", "temp1_C", "temp2_C", "temp3_C"];

/// An empty or `nan` cell: no value (SPEC.md section 2.2: in a `b..` column, a gap).
fn is_missing(text: &str) -> bool {
    text.is_empty() || text.eq_ignore_ascii_case("nan")
}

/// The longest header line read, bytes: a real one is a few hundred.
const MAX_HEADER_BYTES: usize = 64 * 1024;

/// Refuses a file whose first line is not a plausible header before the CSV reader takes it
/// whole (a 100 MB line of commas would be 100 million columns).
fn check_header_line(file: &mut std::fs::File, path: &Path) -> Result<(), LogError> {
    use std::io::Read;
    let mut head = Vec::with_capacity(4096);
    file.by_ref()
        .take(MAX_HEADER_BYTES as u64 + 1)
        .read_to_end(&mut head)
        .map_err(|source| LogError::Io {
            path: path.display().to_string(),
            source,
        })?;
    // A line ends at LF, CRLF or a CR alone (old Mac files), as the CSV parser reads them.
    if !head.iter().any(|&b| b == b'\n' || b == b'\r') && head.len() > MAX_HEADER_BYTES {
        return Err(LogError::invalid(
            path,
            format!(
                "not a log: its first line is longer than {} KiB, no CSV header is",
                MAX_HEADER_BYTES / 1024
            ),
        ));
    }
    Ok(())
}

/// Where each column the reader uses is, from the header line.
struct Columns {
    /// The header's names (a byte-order mark removed).
    names: Vec<String>,
    t: usize,
    /// b0x..b3z.
    flux: Vec<usize>,
    attitude: Option<[usize; 3]>,
    position: Option<[usize; 3]>,
    /// Each head's temperature column, when the header has it.
    temperature: [Option<usize>; 4],
    status: Option<usize>,
}

impl Columns {
    /// Finds the columns; refuses a name given twice or a required column missing.
    fn find(header: &csv::StringRecord, path: &Path) -> Result<Columns, LogError> {
        let names: Vec<String> = header
            .iter()
            .map(|h| h.trim_start_matches('\u{feff}').to_string())
            .collect();
        // A column named twice is ambiguous: which one is b0x?
        for (i, h) in names.iter().enumerate() {
            if !h.is_empty() && names[..i].contains(h) {
                return Err(LogError::invalid(
                    path,
                    format!("the header names column {h:?} twice"),
                ));
            }
        }
        let find = |name: &str| names.iter().position(|h| h == name);
        let required: Vec<(&str, Option<usize>)> = std::iter::once("t_s")
            .chain(FLUX_COLUMNS)
            .map(|n| (n, find(n)))
            .collect();
        let missing: Vec<&str> = required
            .iter()
            .filter(|(_, c)| c.is_none())
            .map(|(n, _)| *n)
            .collect();
        if !missing.is_empty() {
            return Err(LogError::invalid(
                path,
                format!(
                    "not a gradcal log: neither MCAP nor a CSV with the required columns (missing: {})",
                    missing.join(", ")
                ),
            ));
        }
        let found: Vec<usize> = required
            .iter()
            .map(|(_, c)| c.expect("checked above"))
            .collect();
        let optional = |group: [&str; 3]| -> Option<[usize; 3]> {
            let cols = group.map(find);
            cols.iter()
                .all(Option::is_some)
                .then(|| cols.map(|c| c.expect("all present")))
        };
        Ok(Columns {
            t: found[0],
            flux: found[1..].to_vec(),
            attitude: optional(ATTITUDE_COLUMNS),
            position: optional(POSITION_COLUMNS),
            temperature: TEMPERATURE_COLUMNS.map(find),
            status: find("status"),
            names,
        })
    }

    /// Adds one row to `raw`; `line` names it in errors.
    fn push_row(
        &self,
        record: &csv::StringRecord,
        line: u64,
        raw: &mut RawStreams,
        path: &Path,
    ) -> Result<(), LogError> {
        let cell = |col: usize| -> Result<f64, LogError> {
            let text = record.get(col).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| {
                LogError::invalid(
                    path,
                    format!(
                        "line {line}, column {}: {text:?} is not a number",
                        self.names[col]
                    ),
                )
            })?;
            if !v.is_finite() {
                return Err(LogError::invalid(
                    path,
                    format!(
                        "line {line}, column {}: non-finite value {text:?}",
                        self.names[col]
                    ),
                ));
            }
            Ok(v)
        };
        // A cell that may be empty or `nan`: `None` then.
        let maybe = |col: usize| -> Result<Option<f64>, LogError> {
            if is_missing(record.get(col).unwrap_or("")) {
                Ok(None)
            } else {
                cell(col).map(Some)
            }
        };
        let t = cell(self.t)?;
        if let Some(&last) = raw.t_s.last()
            && t < last
        {
            return Err(LogError::invalid(
                path,
                format!("line {line}: time goes backwards (t_s {t} after {last})"),
            ));
        }
        let mut b = [[0.0; 3]; 4];
        for (i, &col) in self.flux.iter().enumerate() {
            b[i / 3][i % 3] = maybe(col)?.unwrap_or(f64::NAN);
        }
        let status = match self.status {
            Some(col) if !is_missing(record.get(col).unwrap_or("")) => {
                let text = record.get(col).unwrap_or("");
                Some(text.parse::<u16>().map_err(|_| {
                    LogError::invalid(
                        path,
                        format!("line {line}, column status: {text:?} is not a status (0-65535)"),
                    )
                })?)
            }
            _ => None,
        };
        raw.push_fluxgates(t, b, status);
        // Attitude and position with an empty cell: none at this sample.
        let triple = |cols: [usize; 3]| -> Result<Option<[f64; 3]>, LogError> {
            let v = [maybe(cols[0])?, maybe(cols[1])?, maybe(cols[2])?];
            Ok(match v {
                [Some(a), Some(b), Some(c)] => Some([a, b, c]),
                _ => None,
            })
        };
        if let Some(cols) = self.attitude {
            match triple(cols)? {
                Some(v) => raw.attitude.push((t, v)),
                None => raw.skipped_attitude += 1,
            }
        }
        if let Some(cols) = self.position
            && let Some(v) = triple(cols)?
        {
            raw.position.push((t, v));
        }
        // Housekeeping arrives about once a second: most rows have no temperature.
        if self.temperature.iter().any(Option::is_some) {
            let mut temp = [f64::NAN; 4];
            for (v, col) in temp.iter_mut().zip(self.temperature) {
                if let Some(col) = col {
                    *v = maybe(col)?.unwrap_or(f64::NAN);
                }
            }
            if temp.iter().any(|v| v.is_finite()) {
                raw.push_temperature(t, temp);
            }
        }
        Ok(())
    }
}

/// No line of a log is longer than this (a row of the SPEC columns is a few hundred bytes); a
/// longer one is not read into memory.
const MAX_LINE_BYTES: usize = 1 << 20;

/// A reader that fails, instead of handing on, a line longer than [`MAX_LINE_BYTES`]: the CSV
/// parser would hold the whole line (a 1.5 GB line took 3.5 GB).
struct LineLimit<R> {
    inner: R,
    since_newline: usize,
    lines: usize,
    previous: u8,
}

impl<R: std::io::Read> std::io::Read for LineLimit<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            // LF, CRLF and a CR alone each end a line.
            if b == b'\r' || b == b'\n' {
                if !(b == b'\n' && self.previous == b'\r') {
                    self.lines += 1;
                }
                self.since_newline = 0;
                self.previous = b;
            } else {
                self.previous = b;
                self.since_newline += 1;
                if self.since_newline > MAX_LINE_BYTES {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!(
                            "line {} is longer than {} MiB, which no line of a log is",
                            self.lines + 1,
                            MAX_LINE_BYTES >> 20
                        ),
                    ));
                }
            }
        }
        Ok(n)
    }
}

/// Reads a CSV log.
pub fn read(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    read_rows(path, progress, None)?.into_log(path)
}

/// How many rows the CSV log at `path` has at most: its line ends (LF, CR alone, CRLF once)
/// but the header's, and one more when the last line has none. An upper bound (a blank line
/// counts, a quoted cell across lines counts twice), counted at the speed of the disk: the
/// hint a thinning takes its one run in `k` from, as an MCAP summary's count
/// ([`super::bounded`]), which the reading then checks. `None` when the file cannot be read,
/// or its first line names no `t_s` column (not a log: the reading says so, without a pass
/// over the whole file first).
pub(crate) fn counted_rows(path: &Path) -> Option<u64> {
    use std::io::Read;
    let mut file = std::fs::File::open(path).ok()?;
    let mut buf = vec![0u8; 1 << 16];
    let (mut lf, mut cr, mut crlf, mut last) = (0u64, 0u64, 0u64, None);
    loop {
        let n = match file.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) => return None,
        };
        let b = &buf[..n];
        if last.is_none() {
            let header = b.split(|c| *c == b'\n' || *c == b'\r').next()?;
            if !header.windows(3).any(|w| w == b"t_s") {
                return None;
            }
        }
        // Plain counts the compiler vectorises.
        lf += b.iter().filter(|&&c| c == b'\n').count() as u64;
        cr += b.iter().filter(|&&c| c == b'\r').count() as u64;
        crlf += b.windows(2).filter(|w| w == b"\r\n").count() as u64;
        crlf += u64::from(last == Some(b'\r') && b[0] == b'\n');
        last = Some(b[n - 1]);
    }
    let ends = lf + cr - crlf;
    let unended = last.is_some_and(|c| c != b'\n' && c != b'\r');
    Some((ends + u64::from(unended)).saturating_sub(1))
}

/// Reads a CSV log piece by piece into `cutter`.
pub(crate) fn read_streaming(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    cutter: &mut Cutter,
) -> Result<(), LogError> {
    let raw = read_rows(path, progress, Some(&mut *cutter))?;
    cutter.finish(raw)
}

/// The rows of a CSV log as raw streams, offered to `cutter` as they come when there is one.
fn read_rows(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    mut cutter: Option<&mut Cutter>,
) -> Result<RawStreams, LogError> {
    let io = |source| LogError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    check_header_line(&mut file, path)?;
    use std::io::Seek;
    file.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(std::io::BufReader::with_capacity(
            1 << 20,
            LineLimit {
                inner: file,
                since_newline: 0,
                lines: 0,
                previous: 0,
            },
        ));
    let header = reader.headers().map_err(|e| {
        let named_mcap = path
            .extension()
            .is_some_and(|x| x.eq_ignore_ascii_case("mcap"));
        let what = if named_mcap {
            "is named .mcap but does not begin as an MCAP file does (damaged at its start, or another kind of file)"
        } else {
            "is neither an MCAP log nor a CSV log (its first line is not text): another kind of file, or damaged"
        };
        LogError::Unreadable {
            path: path.display().to_string(),
            reason: what.to_string(),
            details: crate::error::Details(format!("cannot read a CSV header line: {e}")),
        }
    })?;
    let columns = Columns::find(header, path)?;
    let mut raw = RawStreams::default();
    progress.phase(&format!("reading {}", path.display()), 0);
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map(|p| p.line()).unwrap_or(0);
                // A recording cut off mid-line leaves a short last line: keep the rest.
                if let csv::ErrorKind::UnequalLengths {
                    len, expected_len, ..
                } = e.kind()
                    && len < expected_len
                    && matches!(reader.read_record(&mut record), Ok(false))
                {
                    raw.warnings.push(format!(
                        "{}: the last line ({line}) is incomplete, as if the recording was cut off; it is ignored",
                        path.display()
                    ));
                    break;
                }
                let reason = match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        len, expected_len, ..
                    } => {
                        format!("line {line} has {len} cells, the header {expected_len}")
                    }
                    csv::ErrorKind::Utf8 { .. } => format!("line {line} is not UTF-8"),
                    csv::ErrorKind::Io(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                        e.to_string()
                    }
                    _ => format!("line {line}: {e}"),
                };
                return Err(LogError::invalid(path, reason));
            }
        }
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        columns.push_row(&record, line, &mut raw, path)?;
        if let Some(c) = cutter.as_deref_mut() {
            c.offer(&mut raw)?;
        }
    }
    Ok(raw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_counted_by_line_ends_of_any_kind() {
        let dir = tempfile::tempdir().unwrap();
        let count = |text: &str| {
            let path = dir.path().join("rows.csv");
            std::fs::write(&path, text).unwrap();
            counted_rows(&path)
        };
        assert_eq!(count("t_s,b0x\n1,2\n3,4\n"), Some(2));
        assert_eq!(count("t_s,b0x\r\n1,2\r\n3,4\r\n"), Some(2));
        assert_eq!(count("t_s,b0x\r1,2\r3,4"), Some(2));
        // The last row without its line end; a blank line counts (an upper bound).
        assert_eq!(count("t_s,b0x\n1,2\n3,4"), Some(2));
        assert_eq!(count("t_s,b0x\n1,2\n\n3,4\n"), Some(3));
        assert_eq!(count("t_s,b0x"), Some(0));
        assert_eq!(count(""), Some(0));
        // A CR alone in a file of LFs ends a line too (as the reading takes it); a CRLF cut
        // between two reads of the file is one line end.
        assert_eq!(count("t_s,b0x\n1,2\r3,4\n"), Some(2));
        let long_header = format!("t_s{}\r\n1,2\n", "x".repeat((1 << 16) - 4));
        assert_eq!(long_header.as_bytes()[(1 << 16) - 1], b'\r');
        assert_eq!(count(&long_header), Some(1));
        // No t_s in the first line: not a log, and not counted through.
        assert_eq!(count("hello\n1,2\n"), None);
        assert_eq!(counted_rows(&dir.path().join("missing.csv")), None);
    }

    #[test]
    fn columns_in_any_order_with_attitude_position_and_empty_cells() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let flux: Vec<String> = FLUX_COLUMNS.iter().map(|c| c.to_string()).collect();
        let header = format!(
            "\u{feff}note,yaw_deg,{},t_s,lat_deg,lon_deg,alt_m,roll_deg,pitch_deg,status",
            flux.join(",")
        );
        let mut text = header + "\n";
        for k in 0..4 {
            let b: Vec<String> = (0..12).map(|i| format!("{}", 1000 * i + k)).collect();
            // Row 2 has no roll (no attitude there); row 3 no altitude (no position).
            let roll = if k == 2 { String::new() } else { "1.5".into() };
            let alt = if k == 3 {
                "nan".to_string()
            } else {
                "120.5".into()
            };
            text += &format!(
                "x,{},{},{},-33.9,151.2,{alt},{roll},-2.25,0\n",
                10.0 + k as f64,
                b.join(","),
                5.0 + k as f64 / 40.0
            );
        }
        std::fs::write(&path, text).unwrap();
        let log = read(&path, &crate::progress::Silent).unwrap();
        assert_eq!(log.t_s, vec![5.0, 5.025, 5.05, 5.075]);
        assert_eq!(log.b_nt[1][0], [1.0, 1001.0, 2001.0]);
        assert_eq!(log.b_nt[3][3], [9003.0, 10003.0, 11003.0]);
        let att = log.attitude_deg.as_ref().unwrap();
        assert_eq!(att[0], Some([1.5, -2.25, 10.0]));
        let pos = log.position.as_ref().unwrap();
        assert_eq!(pos[0], [-33.9, 151.2, 120.5]);
        assert!(log.temperature.is_none(), "no temperature columns");
        assert!(
            log.warnings.iter().any(|w| w.contains("attitude")),
            "the row without roll is said: {:?}",
            log.warnings
        );
    }

    #[test]
    fn head_temperatures_in_a_few_rows_are_read_as_housekeeping() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let mut text = format!("t_s,{},temp0_C,temp2_C\n", FLUX_COLUMNS.join(","));
        for k in 0..80 {
            let b = ["50000"; 12].join(",");
            // Head temperatures once a second (every 40th row); head 2 without a reading once.
            let temp = match k {
                0 => "20.0,18.5",
                40 => "21.0,",
                _ => ",",
            };
            text += &format!("{},{b},{temp}\n", k as f64 / 40.0);
        }
        std::fs::write(&path, text).unwrap();
        let log = read(&path, &crate::progress::Silent).unwrap();
        let t = log.temperature.as_ref().expect("temperature columns");
        assert_eq!(t.records.len(), 2);
        assert!((t.at_sample[20][0] - 20.5).abs() < 1e-12);
        assert_eq!(t.at_sample[60][0], 21.0);
        assert_eq!(t.at_sample[60][2], 18.5, "head 2's one reading, 1.5 s away");
        assert!(t.at_sample[60][1].is_nan(), "head 1 has no column");
    }
}
