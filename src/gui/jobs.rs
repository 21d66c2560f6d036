//! Long work off the UI thread: a named thread reports its progress through shared state and
//! its result over a channel, and wakes the window; the app polls at the start of each frame.

use eframe::egui;
use std::sync::mpsc::{Receiver, sync_channel};
use std::sync::{Arc, Mutex};

use crate::error::Message;
use crate::progress::{Cancel, Progress};

#[derive(Debug, Clone, Default)]
struct State {
    phase: String,
    total: u64,
    done: u64,
}

/// [`Progress`] that the UI reads.
struct Shared {
    state: Mutex<State>,
    ctx: egui::Context,
}

impl Progress for Shared {
    fn phase(&self, name: &str, total: u64) {
        if let Ok(mut s) = self.state.lock() {
            *s = State {
                phase: name.to_string(),
                total,
                done: 0,
            };
        }
        self.ctx.request_repaint();
    }

    fn advance(&self, done: u64) {
        if let Ok(mut s) = self.state.lock() {
            s.done = done;
        }
        self.ctx.request_repaint();
    }

    fn step(&self, name: &str, total: u64, done: u64) {
        if let Ok(mut s) = self.state.lock() {
            *s = State {
                phase: name.to_string(),
                total,
                done,
            };
        }
        self.ctx.request_repaint();
    }
}

/// A running job that ends with a `T` or an error (its words and details).
pub struct Job<T> {
    shared: Arc<Shared>,
    result: Receiver<Result<T, Message>>,
    cancel: Cancel,
}

impl<T: Send + 'static> Job<T> {
    /// Starts `work` on a thread called `name`.
    pub fn spawn(
        name: &str,
        ctx: &egui::Context,
        work: impl FnOnce(&dyn Progress, &Cancel) -> Result<T, Message> + Send + 'static,
    ) -> Job<T> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            ctx: ctx.clone(),
        });
        let (tx, result) = sync_channel(1);
        let cancel = Cancel::default();
        let (thread_shared, thread_cancel) = (shared.clone(), cancel.clone());
        let spawned = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    work(thread_shared.as_ref(), &thread_cancel)
                }))
                .unwrap_or_else(|_| {
                    Err(format!(
                        "the job failed unexpectedly (a bug): {}",
                        crate::logfile::where_to_look()
                    )
                    .into())
                });
                let _ = tx.send(outcome);
                thread_shared.ctx.request_repaint();
            });
        if let Err(e) = spawned {
            let (tx, rx) = sync_channel(1);
            let _ = tx.send(Err(format!("cannot start a thread: {e}").into()));
            return Job {
                shared,
                result: rx,
                cancel,
            };
        }
        Job {
            shared,
            result,
            cancel,
        }
    }

    /// The result, once the job is over.
    pub fn poll(&self) -> Option<Result<T, Message>> {
        match self.result.try_recv() {
            Ok(r) => Some(r),
            Err(std::sync::mpsc::TryRecvError::Empty) => None,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                Some(Err("the job stopped without a result".into()))
            }
        }
    }

    /// Asks the job to stop at its next check.
    pub fn cancel(&self) {
        self.cancel.cancel();
    }

    pub fn is_cancelling(&self) -> bool {
        self.cancel.is_cancelled()
    }

    /// A spinner with `what` and the phase (or that it is cancelling), and a bar when the
    /// phase's size is known.
    pub fn show(&self, ui: &mut egui::Ui, what: &str) {
        let (phase, fraction) = self.progress();
        ui.horizontal(|ui| {
            ui.spinner();
            // One line, cut to the column: a long phase never widens or lengthens it.
            ui.add(
                egui::Label::new(if self.is_cancelling() {
                    format!("{what}: cancelling…")
                } else {
                    format!("{what}: {phase}")
                })
                .truncate(),
            );
        });
        match fraction {
            Some(f) => {
                super::theme::progress_bar(ui, f, 20.0);
            }
            None => {
                ui.weak("(how far it is cannot be measured in this step)");
            }
        }
    }

    /// (phase, fraction done when known).
    pub fn progress(&self) -> (String, Option<f32>) {
        let s = self
            .shared
            .state
            .lock()
            .map(|s| s.clone())
            .unwrap_or_default();
        let fraction = (s.total > 0).then(|| (s.done as f32 / s.total as f32).clamp(0.0, 1.0));
        (s.phase, fraction)
    }
}
