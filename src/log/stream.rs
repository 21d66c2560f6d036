//! A log read piece by piece, in bounded memory: a survey day (hours at 100-200 Hz) never
//! held whole. The readers hand their raw streams to a cutter as they go; it cuts them
//! into [`Piece`]s of about [`PIECE_SAMPLES`] samples, each with `context` samples of the
//! pieces before and after it, so that whatever a sample's value needs of its neighbours (the
//! derivative filter, the glitch check, the temperature records around it) is in its piece.
//!
//! A piece is imported as a log of its own (`RawStreams::into_log_within`): a log shorter
//! than one piece comes out exactly as [`super::import`] gives it. A longer one differs only
//! where the glitch check's statistics (taken per piece) would judge a reading differently, or
//! where a head silent for over a minute speaks again. Pieces carry the fluxgates and the
//! heads' temperatures; attitude and position when asked for (an MCAP log's messages of other
//! topics go with the pieces untouched when asked for, to be copied).

use std::path::Path;

use super::cutter::Cutter;
pub use super::cutter::{Failed, PIECE_SAMPLES, Piece, Stop, StreamError, Streamed};

/// How a log is read in pieces.
#[derive(Debug, Clone)]
pub struct Reading {
    /// Samples on each side of a piece's own (at least what one sample's value needs of its
    /// neighbours).
    pub context: usize,
    /// Samples a piece owns ([`PIECE_SAMPLES`]; tests cut small logs into many).
    pub piece: usize,
    /// Whether each piece carries the MCAP log's messages of other topics read since the piece
    /// before ([`Piece::passed`]: all but the fluxgates'), for a consumer that copies them.
    pub pass_on: bool,
    /// Whether each piece keeps the log's attitude and position, interpolated to its samples
    /// as in the whole log (a consumer that solves rather than corrects).
    pub navigation: bool,
    /// The pieces a thinning consumer keeps (`bounded.rs`), chosen by the reader's own copy:
    /// the others are handed on [`Piece::skimmed`], without their samples' values worked out,
    /// and the glitches are counted in those kept in the end only. `None`: every piece whole.
    pub thinning: Option<super::bounded::KeptRuns>,
}

impl Reading {
    /// Pieces of [`PIECE_SAMPLES`] with `context` around them, no other topics.
    pub fn new(context: usize) -> Reading {
        Reading {
            context,
            piece: PIECE_SAMPLES,
            pass_on: false,
            navigation: false,
            thinning: None,
        }
    }
}

/// Reads the log at `path` (MCAP or CSV) piece by piece as `reading` says, handing each to
/// `each` in order. The file's hash is not taken. The file is read and cut on a thread of its
/// own while `each` takes the piece before: reading (inflating and parsing) and what the
/// consumer does (correcting, writing) take both cores.
pub fn stream(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    reading: Reading,
    each: &mut dyn FnMut(Piece) -> Result<(), Stop>,
) -> Result<Streamed, Failed> {
    let is_mcap = super::starts_as_mcap(path)?;
    // One piece waiting beside the one being read and the one being consumed.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Piece>(1);
    std::thread::scope(|scope| {
        let reader = std::thread::Builder::new()
            .name("log-reader".into())
            .spawn_scoped(scope, move || {
                let mut send = |p: Piece| tx.send(p).map_err(|_| Stop::from("stopped"));
                let mut cutter = Cutter::new(path, reading.context.max(1), &mut send);
                cutter.piece = reading.piece.max(1);
                cutter.pass_on = reading.pass_on && is_mcap;
                cutter.navigation = reading.navigation;
                cutter.thinning = reading.thinning;
                let read = if is_mcap {
                    super::mcap::read_streaming(path, progress, &mut cutter)
                } else {
                    super::csv::read_streaming(path, progress, &mut cutter)
                };
                cutter.end(read)
            })
            .expect("spawning a worker thread");
        let mut failed = None;
        for p in rx.iter() {
            if let Err(e) = each(p) {
                failed = Some(e);
                break;
            }
        }
        // The reader's next piece finds nobody to take it, and it stops.
        drop(rx);
        let read = reader.join().expect("the log reader does not panic");
        match (failed, read) {
            // What the reader had said: of the pieces up to the one that failed, and the one or
            // two it had read ahead.
            (Some(e), Err(Failed { warnings, .. })) => Err(Failed {
                error: StreamError::Stopped(e),
                warnings,
            }),
            (Some(e), Ok(s)) => Err(Failed {
                error: StreamError::Stopped(e),
                warnings: s.warnings,
            }),
            (None, read) => read,
        }
    })
}
