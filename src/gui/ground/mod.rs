//! Screen 1: connect the instrument (a serial port, a typed device, or the built-in emulator)
//! and record the ground rotation, guided by the coverage module: where the axes have pointed,
//! the next motion in words, a progress figure that reaches 100 % only when stage 2 would be
//! well determined, and the live C_T once stage-1 coefficients are known. Here: the link and
//! the recording's state and actions; [`view`] draws the screen.

mod paint;
mod view;

use eframe::egui;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::files::{Mode, PathField};
use super::settings::{Settings, Source};
use super::{App, Tab};
use crate::coefficients::CoefficientFile;
use crate::link::emulator::{self, Faults, RunOptions, Stream};
use crate::link::live::{LiveLink, Notice};
use crate::link::recorder::RecordingSummary;
use crate::link::serial::{self, PortInfo, Reader};
use crate::link::session::{RecordState, Session};
use crate::sim;

/// Baud rates offered (a typed rate is kept too).
const BAUDS: [u32; 6] = [9_600, 57_600, 115_200, 230_400, 460_800, 921_600];

/// Seed of the emulated instrument: the one the repository's fixtures come from.
pub const EMULATOR_SEED: u64 = 1;

/// Seconds of log the built-in emulator simulates before it plays again from the start (with
/// a jump in the field and the heads' temperatures): an hour, past any rotation at any of its
/// speeds (about 30 MB).
const EMULATED_S: f64 = 3600.0;

/// What a starting emulator reports: its device and site's total field, or why it failed.
type Started = Result<(String, Option<f64>), String>;

/// The built-in instrument on a pseudo-terminal.
struct Emulator {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Emulator {
    /// Starts it; the device path and the emulated site's total-field reading (or why not)
    /// arrive on the receiver.
    fn start(speed: f64) -> (Emulator, Receiver<Started>) {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = sync_channel(4);
        let thread_stop = stop.clone();
        let thread = std::thread::Builder::new()
            .name("emulator".into())
            .spawn(move || {
                let mut stream = Stream::new(
                    sim::Kind::Ground,
                    EMULATOR_SEED,
                    40.0,
                    EMULATED_S,
                    Faults::default(),
                );
                let options = RunOptions {
                    speed: Some(speed),
                    ..RunOptions::default()
                };
                let announce_tx = tx.clone();
                let site_field = stream.site_total_field_nt();
                let mut announce = |path: &str| {
                    let _ = announce_tx.try_send(Ok((path.to_string(), site_field)));
                };
                if let Err(e) = emulator::run(&mut stream, &options, &thread_stop, &mut announce) {
                    let _ = tx.try_send(Err(crate::error::chain(&e)));
                }
            });
        match thread {
            Ok(t) => (
                Emulator {
                    stop,
                    thread: Some(t),
                },
                rx,
            ),
            Err(e) => {
                let (tx, rx) = sync_channel(1);
                let _ = tx.send(Err(format!("cannot start the emulator: {e}")));
                (Emulator { stop, thread: None }, rx)
            }
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A live link: the session on its own thread with the reader (or detached, as in the frame
/// benchmark), and the emulator when it is the source.
pub struct Connection {
    live: LiveLink,
    emulator: Option<Emulator>,
}

/// What the link closing brings: the recording it finished, if one was open.
type Closed = Option<std::io::Result<RecordingSummary>>;

enum Link {
    Idle,
    Starting {
        emulator: Emulator,
        path: Receiver<Started>,
        since: Instant,
    },
    Connected(Box<Connection>),
    /// Being closed on a thread (the reader stops and a recording is synced to disk).
    Closing(Receiver<Closed>),
}

/// State of screen 1.
pub struct GroundPane {
    link: Link,
    ports: Vec<PortInfo>,
    pub recording: PathField,
    /// The last finished recording.
    pub last_recording: Option<RecordingSummary>,
    /// Stage-1 coefficients for the live C_T, and where they came from.
    coefficients: Option<(CoefficientFile, String)>,
    /// The built-in emulator's site: the total field an operator would read there, nT.
    pub emulated_site_field_nt: Option<f64>,
    /// The recording name the app made (renewed at Start while the field still holds it).
    auto_name: String,
    /// The total-field reading as typed for the last recording, and its file: at a new site the
    /// operator is asked to clear it.
    pub total_field_used: Option<(String, std::path::PathBuf)>,
}

fn new_recording_name(folder: &std::path::Path) -> String {
    let stamp: String = crate::coefficients::now_utc()
        .chars()
        .filter(|c| c.is_ascii_digit() || *c == 'T')
        .collect();
    folder
        .join(format!("ground-{stamp}.mcap"))
        .display()
        .to_string()
}

impl GroundPane {
    pub fn new(settings: &Settings) -> GroundPane {
        let mut recording = PathField::new(Mode::Save, "MCAP log", &["mcap"]);
        let auto_name = new_recording_name(&settings.recording_folder);
        recording.text = auto_name.clone();
        GroundPane {
            auto_name,
            total_field_used: None,
            link: Link::Idle,
            ports: serial::list_ports(),
            recording,
            last_recording: None,
            coefficients: None,
            emulated_site_field_nt: None,
        }
    }

    /// Shows `session` as if it were live (no reader behind it): for the frame benchmark.
    pub fn attach_session(&mut self, session: Session) {
        self.link = Link::Connected(Box::new(Connection {
            live: LiveLink::detached(session),
            emulator: None,
        }));
    }

    /// The session, locked for a moment (its thread waits meanwhile).
    pub fn session(&self) -> Option<std::sync::MutexGuard<'_, Session>> {
        match &self.link {
            Link::Connected(c) => Some(c.live.session()),
            _ => None,
        }
    }

    /// Stage-1 coefficients to use for the live C_T from now on.
    pub fn set_coefficients(&mut self, file: CoefficientFile, from: String) -> anyhow::Result<()> {
        if let Some(mut s) = self.session() {
            s.set_coefficients(&file)?;
        }
        self.coefficients = Some((file, from));
        Ok(())
    }

    /// Stops the link and waits for it: a recording in progress is finished (what it had is
    /// kept). For closing the app; the button closes without waiting ([`App::disconnect`]).
    pub fn disconnect(&mut self) -> Closed {
        match std::mem::replace(&mut self.link, Link::Idle) {
            Link::Connected(c) => close(*c),
            Link::Closing(done) => done.recv().ok().flatten(),
            _ => None,
        }
    }
}

/// Closes a connection: the session thread stops (a recording is finished), then the emulator.
fn close(c: Connection) -> Closed {
    let Connection { live, emulator } = c;
    let result = live.stop();
    drop(emulator);
    result
}

impl App {
    /// Takes what the link brought since the last frame.
    pub(super) fn poll_ground(&mut self, ctx: &egui::Context) {
        let mut failure = None;
        let mut finished = Vec::new();
        match &mut self.ground.link {
            Link::Idle => return,
            Link::Starting { path, since, .. } => match path.try_recv() {
                Ok(Ok((device, site_field))) => {
                    self.ground.emulated_site_field_nt = site_field;
                    if let Link::Starting { emulator, .. } =
                        std::mem::replace(&mut self.ground.link, Link::Idle)
                    {
                        let label = format!("built-in emulator ({device})");
                        match self.connect_to(ctx, &device, &label, Some(emulator)) {
                            Ok(()) => self.news(Tab::Ground, format!("connected to the {label}")),
                            Err(e) => self.fail(Tab::Ground, e),
                        }
                    }
                }
                Ok(Err(e)) => failure = Some(format!("the emulator did not start: {e}")),
                Err(_) if since.elapsed() > Duration::from_secs(60) => {
                    failure = Some("the emulator did not start within a minute".into());
                }
                Err(_) => {}
            },
            Link::Connected(c) => {
                // The guide's check and prediction with the settings the solve will use.
                // The solve's order: screen 3's override, else the field the recording
                // carries (the session knows it); screen 1's only until a recording takes it.
                let idle = c.live.session().state() == RecordState::Idle;
                let typed = [&self.solve.total_field, &self.settings.total_field_nt]
                    .into_iter()
                    .take(if idle { 2 } else { 1 })
                    .find_map(|t| crate::log::parse_optional_total_field_nt(t).ok().flatten());
                if let Ok(settings) = self
                    .settings
                    .solver
                    .settings(crate::solve::stage1::Selection::Auto, typed)
                {
                    c.live.session().set_solver(settings.stage2);
                }
                // The session runs on its own thread; here only what it has to say.
                for notice in c.live.notices() {
                    match notice {
                        Notice::Finished(result) => finished.push(*result),
                        Notice::RecordingStopped(e) => {
                            failure =
                                Some(format!("recording stopped: {}", crate::error::chain(&e)));
                        }
                    }
                }
            }
            Link::Closing(done) => {
                if let Ok(result) = done.try_recv() {
                    self.ground.link = Link::Idle;
                    match result {
                        Some(r) => self.recording_finished(r),
                        None => self.news(Tab::Ground, "disconnected"),
                    }
                }
            }
        }
        for result in finished {
            self.recording_finished(result);
        }
        if let Some(msg) = failure {
            if !matches!(self.ground.link, Link::Connected(_)) {
                self.ground.link = Link::Idle;
            }
            self.fail(Tab::Ground, msg);
        }
        ctx.request_repaint_after(Duration::from_millis(100));
    }

    fn connect_to(
        &mut self,
        ctx: &egui::Context,
        device: &str,
        label: &str,
        emulator: Option<Emulator>,
    ) -> Result<(), String> {
        let reader =
            Reader::start(device, self.settings.baud).map_err(|e| crate::error::chain(&e))?;
        let session = Session::new(label, self.ground.coefficients.as_ref().map(|(c, _)| c))
            .map_err(|e| crate::error::chain(&e))?;
        let ctx = ctx.clone();
        let live = LiveLink::start(reader, session, move || ctx.request_repaint())
            .map_err(|e| format!("cannot start the session thread: {e}"))?;
        self.ground.link = Link::Connected(Box::new(Connection { live, emulator }));
        Ok(())
    }

    fn connect(&mut self, ctx: &egui::Context) {
        match self.settings.source {
            Source::Serial => {
                let port = self.settings.port.trim().to_string();
                if port.is_empty() {
                    self.fail(
                        Tab::Ground,
                        "choose a listed port or type the device path first",
                    );
                    return;
                }
                match self.connect_to(ctx, &port, &port, None) {
                    Ok(()) => self.news(Tab::Ground, format!("connected to {port}")),
                    Err(e) => self.fail(Tab::Ground, e),
                }
            }
            Source::Emulator => {
                let (emulator, path) = Emulator::start(self.settings.emulator_speed);
                self.ground.link = Link::Starting {
                    emulator,
                    path,
                    since: Instant::now(),
                };
                self.news(Tab::Ground, "starting the built-in emulator…");
            }
        }
    }

    /// Closes the link on a thread: the window goes on while a recording is synced.
    fn disconnect(&mut self) {
        let Link::Connected(c) = std::mem::replace(&mut self.ground.link, Link::Idle) else {
            return;
        };
        let (tx, rx) = sync_channel(1);
        let spawned = std::thread::Builder::new()
            .name("closing-link".into())
            .spawn(move || {
                let _ = tx.send(close(*c));
            });
        match spawned {
            Ok(_) => {
                self.ground.link = Link::Closing(rx);
                self.news(Tab::Ground, "disconnecting…");
            }
            Err(e) => self.fail(Tab::Ground, format!("cannot close the link: {e}")),
        }
    }

    pub(in crate::gui) fn start_recording(&mut self) {
        // (F5 works on every screen: a recording going on is not started again.)
        if self.recording_now().is_some() {
            return;
        }
        // A name the app made is made again now: the file is named for its start.
        if self.ground.recording.text == self.ground.auto_name {
            self.ground.auto_name = new_recording_name(&self.settings.recording_folder);
            self.ground.recording.text = self.ground.auto_name.clone();
        }
        let Some(path) = self.ground.recording.path() else {
            self.fail(Tab::Ground, "give the recording file a name first");
            return;
        };
        let total_field =
            match crate::log::parse_optional_total_field_nt(&self.settings.total_field_nt) {
                Ok(v) => v,
                Err(e) => {
                    self.fail(Tab::Ground, format!("the total field reading: {e}"));
                    return;
                }
            };
        if path.exists() {
            self.fail(
                Tab::Ground,
                format!(
                    "{} exists already: choose another name (recordings are never overwritten)",
                    path.display()
                ),
            );
            return;
        }
        let Some(mut session) = self.ground.session() else {
            self.fail(Tab::Ground, "connect the instrument first");
            return;
        };
        if let Some(quiet) = session.silent_for() {
            drop(session);
            self.fail(
                Tab::Ground,
                format!(
                    "nothing was started: no frame has come from the instrument for {:.0} s (is it on, the cable in, the baud right?)",
                    quiet.as_secs_f64()
                ),
            );
            return;
        }
        if !session.connected {
            drop(session);
            self.fail(
                Tab::Ground,
                "nothing was started: the link is down; plug the cable back in first",
            );
            return;
        }
        // A reading far from what the fluxgates read now is a slip of the keyboard (a digit
        // dropped): said while the operator is still at the rotation point, not at the solve.
        if let Some(slip) = total_field.and_then(|f| session.total_field_slip(f)) {
            drop(session);
            self.fail(
                Tab::Ground,
                format!("nothing was started: {slip}, or leave the field empty"),
            );
            return;
        }
        let started = session.start_recording(&path, total_field);
        drop(session);
        match started {
            Ok(()) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    self.settings.recording_folder = dir.to_path_buf();
                }
                self.news(Tab::Ground, format!("recording to {}", path.display()));
            }
            Err(e) => self.fail(
                Tab::Ground,
                format!(
                    "cannot create {}: {}",
                    path.display(),
                    crate::error::chain(&e)
                ),
            ),
        }
    }

    pub(in crate::gui) fn toggle_pause(&mut self) {
        let Some(mut session) = self.ground.session() else {
            return;
        };
        let pause = match session.state() {
            RecordState::Recording => true,
            RecordState::Paused => false,
            RecordState::Idle => return,
        };
        let result = session.set_paused(pause);
        drop(session);
        match result {
            Ok(()) => self.news(
                Tab::Ground,
                if pause {
                    "paused: samples are not recorded until you resume (F6)"
                } else {
                    "recording again"
                },
            ),
            Err(e) => self.fail(Tab::Ground, format!("pausing: {}", crate::error::chain(&e))),
        }
    }

    /// The recording's state and its samples so far, when one is going on (the status line
    /// says so on every screen).
    pub(in crate::gui) fn recording_now(&self) -> Option<(RecordState, u64)> {
        let session = self.ground.session()?;
        let state = session.state();
        (state != RecordState::Idle).then(|| (state, session.recorded()))
    }

    /// Asks the session thread to close the recording; the result arrives as a notice.
    pub(in crate::gui) fn finish_recording(&mut self) {
        if let Link::Connected(c) = &self.ground.link
            && c.live.session().state() != RecordState::Idle
        {
            c.live.finish_recording();
            self.news(Tab::Ground, "finishing the recording…");
        }
    }

    fn recording_finished(&mut self, result: std::io::Result<RecordingSummary>) {
        match result {
            Ok(summary) if summary.discarded => {
                // An empty recording never stands in for a log already chosen.
                let why = match (summary.silences, summary.drops.is_empty()) {
                    (0, true) => "",
                    (_, true) => " (the link was silent)",
                    _ => " (the link dropped)",
                };
                self.fail(
                    Tab::Ground,
                    format!(
                        "the recording got no sample from the instrument{why}, so {} was not kept; screen 3's ground log is unchanged",
                        summary.path.display()
                    ),
                );
            }
            Ok(summary) => {
                self.solve.ground.text = summary.path.display().to_string();
                self.news(
                    Tab::Ground,
                    format!(
                        "recorded {} samples ({:.0} s) to {}{}: it is the ground log on screen 3",
                        summary.samples,
                        summary.duration_s,
                        summary.path.display(),
                        summary.clauses()
                    ),
                );
                self.ground.auto_name = new_recording_name(&self.settings.recording_folder);
                self.ground.recording.text = self.ground.auto_name.clone();
                // The reading is in that file; the next recording asks whether it is the same site.
                self.ground.total_field_used = (!self.settings.total_field_nt.trim().is_empty())
                    .then(|| (self.settings.total_field_nt.clone(), summary.path.clone()));
                self.ground.last_recording = Some(summary);
            }
            Err(e) => {
                let why = crate::error::chain(&e);
                ::log::error!("closing the recording: {why}");
                self.fail(
                    Tab::Ground,
                    format!("the recording could not be closed: {why}"),
                );
            }
        }
    }
}
