//! A ground-rotation session on its own thread: it owns the serial reader and the recording
//! file, so nothing depends on a window being drawn (a desktop does not run a minimized
//! window's drawing code, and a reader whose events are not taken stops reading). The view reads
//! the [`Session`] under a short lock and asks for changes through it; finishing a recording
//! (which waits for the disk) happens on the thread, and its result arrives later.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use super::recorder::RecordingSummary;
use super::serial::{LinkEvent, Reader};
use super::session::Session;

/// Most reader events handled under one lock.
const BATCH: usize = 256;

/// What the session thread tells the view.
#[derive(Debug)]
pub enum Notice {
    /// A recording was closed (finished, or stopped by a write error).
    Finished(Box<std::io::Result<RecordingSummary>>),
    /// Writing failed: the recording was closed with what it had.
    RecordingStopped(std::io::Error),
}

/// A session fed by its own thread.
pub struct LiveLink {
    session: Arc<Mutex<Session>>,
    finish: Sender<()>,
    notices: Receiver<Notice>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl LiveLink {
    /// A session with no reader and no thread, fed by whoever holds it (the frame benchmark).
    pub fn detached(session: Session) -> LiveLink {
        let (finish, _) = channel();
        let (_, notices) = channel();
        LiveLink {
            session: Arc::new(Mutex::new(session)),
            finish,
            notices,
            stop: Arc::new(AtomicBool::new(true)),
            thread: None,
        }
    }

    /// Starts feeding `session` from `reader` on a thread; `wake` is called whenever there is
    /// something new to show (the app asks for a frame).
    pub fn start(
        reader: Reader,
        session: Session,
        wake: impl Fn() + Send + 'static,
    ) -> std::io::Result<LiveLink> {
        let session = Arc::new(Mutex::new(session));
        let (finish, finish_rx) = channel();
        let (notice_tx, notices) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (session, stop) = (session.clone(), stop.clone());
            std::thread::Builder::new()
                .name("session".into())
                .spawn(move || run(reader, &session, &finish_rx, &notice_tx, &stop, &wake))?
        };
        Ok(LiveLink {
            session,
            finish,
            notices,
            stop,
            thread: Some(thread),
        })
    }

    /// The session, to show it or change it (held briefly: the thread waits meanwhile).
    pub fn session(&self) -> MutexGuard<'_, Session> {
        self.session
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Asks the thread to close the recording; the result comes as [`Notice::Finished`].
    pub fn finish_recording(&self) {
        let _ = self.finish.send(());
    }

    /// What happened since the last call.
    pub fn notices(&self) -> Vec<Notice> {
        self.notices.try_iter().collect()
    }

    /// Stops the link: the reader's last events are taken, a recording in progress is closed
    /// with all it had, and its result returned.
    pub fn stop(mut self) -> Option<std::io::Result<RecordingSummary>> {
        self.shutdown();
        let mut last = None;
        for n in self.notices.try_iter() {
            if let Notice::Finished(r) = n {
                last = Some(*r);
            }
        }
        last
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for LiveLink {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn lock(session: &Mutex<Session>) -> MutexGuard<'_, Session> {
    session
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Closes the session's recording outside the lock (the disk may take a while).
fn close(session: &Mutex<Session>, notices: &Sender<Notice>) {
    let recorder = lock(session).detach_recording();
    if let Some(r) = recorder {
        let _ = notices.send(Notice::Finished(Box::new(r.finish())));
    }
}

fn handle(session: &Mutex<Session>, events: Vec<LinkEvent>, notices: &Sender<Notice>) {
    let mut s = lock(session);
    for event in events {
        if let Err(e) = s.handle(event) {
            drop(s);
            let _ = notices.send(Notice::RecordingStopped(e));
            close(session, notices);
            s = lock(session);
        }
    }
}

fn run(
    reader: Reader,
    session: &Mutex<Session>,
    finish: &Receiver<()>,
    notices: &Sender<Notice>,
    stop: &AtomicBool,
    wake: &dyn Fn(),
) {
    while !stop.load(Ordering::Relaxed) {
        let first = match reader.events.recv_timeout(Duration::from_millis(50)) {
            Ok(e) => Some(e),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let mut woke = false;
        if let Some(first) = first {
            let mut events = vec![first];
            events.extend(reader.events.try_iter().take(BATCH));
            handle(session, events, notices);
            woke = true;
        }
        if finish.try_recv().is_ok() {
            close(session, notices);
            woke = true;
        }
        if woke {
            wake();
        }
    }
    let rest = reader.stop();
    handle(session, rest, notices);
    close(session, notices);
    wake();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::emulator::{Faults, Stream};
    use crate::link::serial;
    use crate::sim;

    #[test]
    fn a_recording_keeps_every_sample_while_nobody_looks() {
        // The view takes nothing for the whole recording (a minimized window): every frame the
        // instrument sent is in the file.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.mcap");
        let mut pty = serial::pseudo_terminal().expect("a pseudo-terminal");
        let reader = Reader::start(&pty.slave_path, 115_200).unwrap();
        let live = LiveLink::start(reader, Session::new("pty", None).unwrap(), || {}).unwrap();
        live.session().start_recording(&path, None).unwrap();
        let total = 3000;
        let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 100.0, Faults::default());
        use std::io::Write;
        for _ in 0..total {
            let (_, bytes, _) = stream.next_bytes();
            pty.master.write_all(&bytes).unwrap();
        }
        // Far more than the reader's channel holds (1,024 events) went by unread by the view.
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while live.session().recorded() < total as u64 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
        live.finish_recording();
        let summary = loop {
            if let Some(Notice::Finished(r)) = live.notices().into_iter().next() {
                break (*r).unwrap();
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_eq!(summary.samples, total as u64);
        let log = crate::log::import(&path).unwrap();
        assert_eq!(log.t_s.len(), total);
        assert_eq!(log.segments.len(), 1, "no sample lost");
        assert!(live.stop().is_none(), "nothing left open");
    }
}
