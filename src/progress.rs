//! Progress and cancellation of long jobs, as domain types: the batch mode shows a terminal bar,
//! a GUI would forward to a channel. Solvers check [`Cancel`] between steps.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Receives progress of a long job.
pub trait Progress: Sync {
    /// A new phase starts, with `total` steps (0 when unknown).
    fn phase(&self, name: &str, total: u64);
    /// `done` of the current phase's steps are complete.
    fn advance(&self, done: u64);
    /// A phase named `name` of `total` steps, `done` of them complete already (a later step
    /// of the same job under its own words). One report, so a bar never shows it at 0.
    fn step(&self, name: &str, total: u64, done: u64) {
        self.phase(name, total);
        self.advance(done);
    }
}

/// Progress that goes nowhere.
#[derive(Debug, Default, Clone, Copy)]
pub struct Silent;

impl Progress for Silent {
    fn phase(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
}

/// A shared flag a caller sets to ask a job to stop.
#[derive(Debug, Default, Clone)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// Asks the job to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether stopping was asked for.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}
