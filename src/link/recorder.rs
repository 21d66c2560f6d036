//! The crash-safe recorder: samples go to an MCAP file (SPEC.md section 2.1, with attitude,
//! position and instrument info) as they arrive, in chunks closed and flushed at least once a
//! second, so killing the process or pulling the plug loses at most the last second; the
//! importer reads such a file (it warns that it was cut off and keeps every complete chunk).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::frame::{STATUS_ATTITUDE_VALID, STATUS_POSITION_VALID, Sample};
use crate::log::InstrumentInfo;
use crate::log::mcap::{McapLogWriter, SampleRecord};

/// Longest time between flushes.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// What a finished recording holds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordingSummary {
    pub path: PathBuf,
    pub samples: u64,
    /// Samples left out because the instrument clock went backwards.
    pub time_reversals: u64,
    pub duration_s: f64,
}

/// An MCAP recording in progress.
pub struct Recorder {
    writer: McapLogWriter<BufWriter<File>>,
    summary: RecordingSummary,
    info: Option<InstrumentInfo>,
    first_t_us: Option<u64>,
    last_t_us: Option<u64>,
    last_flush: Instant,
}

impl Recorder {
    /// Creates the file; `site_total_field_nt` is the operator's total-field reading at the
    /// rotation point, when known (gradcal's `/site/total_field` topic).
    pub fn create(path: &Path, site_total_field_nt: Option<f64>) -> std::io::Result<Recorder> {
        let file = File::create(path)?;
        let mut writer =
            McapLogWriter::new(BufWriter::new(file), None, 0).map_err(std::io::Error::other)?;
        if let Some(f) = site_total_field_nt {
            writer
                .write_site_field(f, 0)
                .map_err(std::io::Error::other)?;
        }
        writer.flush().map_err(std::io::Error::other)?;
        Ok(Recorder {
            writer,
            summary: RecordingSummary {
                path: path.to_path_buf(),
                ..RecordingSummary::default()
            },
            info: None,
            first_t_us: None,
            last_t_us: None,
            last_flush: Instant::now(),
        })
    }

    /// Records an info frame's JSON (written when it differs from the last one).
    pub fn info(&mut self, json: &str) -> std::io::Result<()> {
        let Ok(info) = serde_json::from_str::<InstrumentInfo>(json) else {
            return Ok(());
        };
        if self.info.as_ref() != Some(&info) {
            let t_ns = self.last_t_us.unwrap_or(0) * 1000;
            self.writer
                .write_info(&info, t_ns)
                .map_err(std::io::Error::other)?;
            self.info = Some(info);
        }
        Ok(())
    }

    /// The instrument info seen so far.
    pub fn instrument(&self) -> Option<&InstrumentInfo> {
        self.info.as_ref()
    }

    /// Records a sample; flushes when the last flush is older than [`FLUSH_EVERY`].
    pub fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        if self.last_t_us.is_some_and(|last| s.t_us < last) {
            self.summary.time_reversals += 1;
            return Ok(());
        }
        self.first_t_us.get_or_insert(s.t_us);
        self.last_t_us = Some(s.t_us);
        let record = SampleRecord {
            t_ns: s.t_us.saturating_mul(1000),
            seq: u64::from(s.seq),
            b_nt: s.b_nt.map(|v| v.map(f64::from)),
            status: Some(s.status),
            // An attitude marked valid but not finite is no attitude.
            attitude_deg: (s.status & STATUS_ATTITUDE_VALID != 0
                && s.attitude_deg.iter().all(|a| a.is_finite()))
            .then(|| s.attitude_deg.map(f64::from)),
            position: (s.status & STATUS_POSITION_VALID != 0).then_some([
                s.lat_deg,
                s.lon_deg,
                f64::from(s.alt_m),
            ]),
        };
        self.writer
            .write_sample(&record)
            .map_err(std::io::Error::other)?;
        self.summary.samples += 1;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current chunk and hands it to the operating system.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = Instant::now();
        self.writer.flush().map_err(std::io::Error::other)
    }

    /// Samples so far.
    pub fn samples(&self) -> u64 {
        self.summary.samples
    }

    /// Writes the summary section and closes the file.
    pub fn finish(mut self) -> std::io::Result<RecordingSummary> {
        use std::io::Write;
        let mut inner = self.writer.finish().map_err(std::io::Error::other)?;
        inner.flush()?;
        inner.get_ref().sync_all()?;
        if let (Some(a), Some(b)) = (self.first_t_us, self.last_t_us) {
            self.summary.duration_s = (b - a) as f64 * 1e-6;
        }
        Ok(self.summary)
    }
}
