//! The terminal commands of the instrument link: `gradcal emulate` (a simulated instrument on a
//! pseudo-terminal) and `gradcal record` (capture a ground rotation with a live text view, for a
//! laptop without a working display). Both stop cleanly on Ctrl-C or SIGTERM.

use std::fmt::Write as _;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use crate::coefficients::CoefficientFile;
use crate::coverage::{Axis, Verdict};
use crate::link::emulator::{self, Faults, RunOptions, Stream};
use crate::link::serial::{LinkEvent, Reader};
use crate::link::session::Session;
use crate::sim;

/// A flag set by SIGINT or SIGTERM.
pub(crate) fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone()).context("installing a signal handler")?;
    }
    Ok(stop)
}

/// Options of `gradcal emulate`.
#[derive(Debug, Clone)]
pub struct EmulateOptions {
    pub seed: u64,
    pub rate_hz: f64,
    pub kind: sim::Kind,
    pub faults: Faults,
    pub run: RunOptions,
}

/// Runs the emulator until stopped; prints the device path (and each new one after a hang-up).
pub fn emulate(o: &EmulateOptions) -> Result<()> {
    if let Some(link) = &o.run.link {
        emulator::check_link(link)?;
    }
    let stop = stop_on_signals()?;
    let _ = writeln!(
        std::io::stderr(),
        "simulating the instrument (seed {}) ...",
        o.seed
    );
    let played_s = o.run.played_s(o.rate_hz);
    if o.run.loops(o.rate_hz) {
        let _ = writeln!(
            std::io::stderr(),
            "the simulated {played_s:.0} s play again from their start after that (one sequence number skipped; the field, the attitude and the heads' temperatures jump back){}",
            if o.run.duration_s.is_some() {
                format!(
                    ": at most {} samples are simulated",
                    emulator::MAX_PLAYED_SAMPLES
                )
            } else {
                ": give --duration-s to simulate the whole run".to_string()
            }
        );
    }
    let mut stream = Stream::new(o.kind, o.seed, o.rate_hz, played_s, o.faults.clone());
    let mut announce = |path: &str| {
        let _ = writeln!(std::io::stdout(), "{path}");
        let _ = std::io::stdout().flush();
        let _ = writeln!(
            std::io::stderr(),
            "streaming {} frames/s on {path}{}",
            o.rate_hz,
            match &o.run.link {
                Some(l) => format!(" (also {})", l.display()),
                None => String::new(),
            }
        );
    };
    let stats = emulator::run(&mut stream, &o.run, &stop, &mut announce)?;
    let _ = writeln!(
        std::io::stderr(),
        "sent {} frames, {} corrupted, {} dropped, {} not read, {} hang-ups",
        stats.sent,
        stats.corrupted,
        stats.dropped,
        stats.unread,
        stats.hangups
    );
    Ok(())
}

/// Options of `gradcal record`.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub port: String,
    pub baud: u32,
    pub out: PathBuf,
    pub coeffs: Option<PathBuf>,
    pub total_field_nt: Option<f64>,
    pub duration_s: Option<f64>,
}

/// The live view of a session.
struct View {
    session: Session,
    out: PathBuf,
    /// The site's total field given (`--total-field-nt`), and whether its slip was said.
    total_field_nt: Option<f64>,
    slip_said: bool,
    last_slip: Option<String>,
}

impl View {
    /// Where the total field given is far from what the fluxgates read (a digit dropped), in
    /// words with what to do: `record` starts before any sample, so it is judged as they come.
    /// `finished`: said after the recording, when stopping is no longer the remedy (and of
    /// the last sample that could judge it: the last one may be over range).
    fn slip(&mut self, finished: bool) -> Option<String> {
        let now = self.session.total_field_slip(self.total_field_nt?);
        if now.is_some() {
            self.last_slip.clone_from(&now);
        }
        let slip = if finished {
            now.or(self.last_slip.clone())?
        } else {
            now?
        };
        let (goes, again) = if finished {
            ("went", "record again")
        } else {
            ("goes", "stop (Ctrl-C) and record again")
        };
        Some(format!(
            "{slip}; it {goes} into the file as the site's reading: give the right one to --batch as --total-field-nt (it takes the file's place; or --no-total-field), or {again}"
        ))
    }

    fn verdict(&self) -> String {
        match self.session.verdict() {
            Verdict::Enough => "ENOUGH: the rotation determines stage 2; finish with Ctrl-C".into(),
            Verdict::NotYet(hint) => hint,
        }
    }

    fn screen(&mut self) -> String {
        let rate = self.session.instrument_rate_hz().unwrap_or(0.0);
        let verdict = self.verdict();
        let slip = self.slip(false);
        let v = &self.session;
        let mut s = String::new();
        let link = match (v.connected, v.silent_for()) {
            (true, Some(quiet)) => format!("SILENT: no frame for {:.0} s", quiet.as_secs_f64()),
            (true, None) => "connected".to_string(),
            (false, _) => "DISCONNECTED, waiting for it to come back".to_string(),
        };
        let _ = writeln!(s, "gradcal record - {} ({link})", v.port);
        if let Some(why) = &v.last_disconnect {
            let _ = writeln!(s, "last disconnect: {}", crate::error::printable(why));
        }
        let st = &v.stats;
        let _ = writeln!(
            s,
            "instrument {}  rate {rate:.1} Hz  samples {}  recorded {} to {}",
            if v.serial.is_empty() {
                "?".into()
            } else {
                crate::error::printable(&v.serial)
            },
            st.samples,
            v.recorded(),
            self.out.display()
        );
        let _ = writeln!(
            s,
            "CRC errors {}  bad lengths {}  gaps {} ({} samples missing)  junk bytes {}  unknown frames {}",
            st.crc_errors,
            st.bad_lengths,
            st.seq_gaps,
            st.missing_samples,
            st.junk_bytes,
            st.unknown_types
        );
        if let Some(t) = v.temperature_words() {
            let _ = writeln!(s, "{t}");
        }
        if let Some(slip) = slip {
            let _ = writeln!(s, "TOTAL FIELD: {slip}");
        }
        let [x, z] = v.coverage.fractions();
        let _ = writeln!(
            s,
            "coverage: x axis {:.0} %, z axis {:.0} % of 100 sections; progress {:.0} %",
            100.0 * x,
            100.0 * z,
            100.0 * v.coverage.progress()
        );
        if let Some(p) = v.prediction() {
            let _ = writeln!(s, "{}", p.words());
            if let Some(ask) = p.ask_for_the_field("give it to --batch as --total-field-nt") {
                let _ = writeln!(s, "{ask}");
            }
        }
        match v.ct_spread() {
            Some((spread, count)) => {
                let _ = writeln!(
                    s,
                    "C_T now {}  spread {spread:.3} nT/m over {count} samples",
                    v.ct_now()
                        .map(|c| format!("{c:.2} nT/m"))
                        .unwrap_or("-".into()),
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "C_T: give --coeffs (stage-1 coefficients) to see it live"
                );
            }
        }
        let _ = writeln!(
            s,
            "z axis directions (up at the top, N E S W across):          x axis:"
        );
        let (mz, mx) = (
            v.coverage.map(Axis::Z, 8, 32),
            v.coverage.map(Axis::X, 8, 32),
        );
        for (a, b) in mz.iter().zip(&mx) {
            let _ = writeln!(s, "  {a}    {b}");
        }
        let _ = writeln!(s, "{verdict}");
        let _ = writeln!(
            s,
            "elapsed {:.0} s  - Ctrl-C finishes the file",
            v.started.elapsed().as_secs_f64()
        );
        s
    }

    fn line(&mut self) -> String {
        let rate = self.session.instrument_rate_hz().unwrap_or(0.0);
        let verdict = self.verdict();
        let v = &self.session;
        let [x, z] = v.coverage.fractions();
        format!(
            "t={:.0}s rate={rate:.1}Hz recorded={} crc={} gaps={} coverage x={:.0}% z={:.0}% progress={:.0}%{} | {verdict}",
            v.started.elapsed().as_secs_f64(),
            v.recorded(),
            v.stats.crc_errors,
            v.stats.seq_gaps,
            100.0 * x,
            100.0 * z,
            100.0 * v.coverage.progress(),
            v.ct_now()
                .map(|c| format!(" ct={c:.2}"))
                .unwrap_or_default(),
        ) + &v
            .temperature_words()
            .map(|t| format!(" | {t}"))
            .unwrap_or_default()
    }

    /// Takes one event of the reader; says so on a plain line when the link drops.
    fn handle(&mut self, event: LinkEvent, tty: bool) -> Result<()> {
        if let (LinkEvent::Disconnected { reason }, false) = (&event, tty) {
            // A standard output that cannot take it must not end the recording.
            let _ = writeln!(
                std::io::stdout(),
                "disconnected: {}; waiting for {} to come back (what was recorded is kept)",
                crate::error::printable(reason),
                self.session.port
            );
        }
        self.session
            .handle(event)
            .with_context(|| format!("recording to {}", self.out.display()))
    }
}

/// Records a ground rotation until Ctrl-C / SIGTERM (or the duration), with a live view.
pub fn record(o: &RecordOptions) -> Result<()> {
    let stop = stop_on_signals()?;
    let coefficients = match &o.coeffs {
        Some(path) => Some((CoefficientFile::read(path)?, path)),
        None => None,
    };
    let mut session =
        Session::new(&o.port, coefficients.as_ref().map(|(c, _)| c)).with_context(|| {
            match &coefficients {
                Some((_, path)) => format!("using {}", path.display()),
                None => String::new(),
            }
        })?;
    let reader = Reader::start(&o.port, o.baud)?;
    session
        .start_recording(&o.out, o.total_field_nt)
        .with_context(|| format!("creating {}", o.out.display()))?;
    let tty = std::io::stdout().is_terminal();
    let mut view = View {
        session,
        out: o.out.clone(),
        total_field_nt: o.total_field_nt,
        slip_said: false,
        last_slip: None,
    };
    let mut last_draw = Instant::now() - Duration::from_secs(10);
    let draw_every = if tty {
        Duration::from_millis(250)
    } else {
        Duration::from_secs(1)
    };
    let mut out = std::io::stdout();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        if o.duration_s
            .is_some_and(|d| view.session.started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        match reader.events.recv_timeout(Duration::from_millis(100)) {
            Ok(event) => view.handle(event, tty)?,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_draw.elapsed() >= draw_every {
            last_draw = Instant::now();
            if tty {
                let _ = write!(out, "\x1b[H\x1b[2J{}", view.screen());
            } else {
                let _ = writeln!(out, "{}", view.line());
                // Once, as a warning of its own (the screen shows it while it holds).
                if let Some(slip) = view.slip(false).filter(|_| !view.slip_said) {
                    view.slip_said = true;
                    crate::error::warn(&slip);
                }
            }
            let _ = out.flush();
        }
    }
    // What the reader still had queued is recorded too.
    for event in reader.stop() {
        view.handle(event, tty)?;
    }
    let summary = view
        .session
        .finish_recording()
        .expect("the recording was started above")
        .with_context(|| format!("finishing {}", o.out.display()))?;
    if summary.samples == 0 {
        // Nothing to keep: the empty file goes, and the operator hears why.
        let waited_s = view.session.started.elapsed().as_secs_f64();
        let _ = std::fs::remove_file(&summary.path);
        anyhow::bail!(
            "no sample arrived from {} in {:.0} s (is the instrument on, the port and baud right?); nothing was recorded",
            o.port,
            waited_s
        );
    }
    // Said again after the screen is gone (at the last sample).
    if let Some(slip) = view.slip(true) {
        crate::error::warn(&slip);
    }
    let [x, z] = view.session.coverage.fractions();
    let _ = writeln!(
        std::io::stdout(),
        "\nrecorded {} samples ({:.1} s) to {}{}; coverage x {:.0} %, z {:.0} %; {}; link: {} CRC errors, {} frames of a wrong length, {} gaps ({} samples missing)",
        summary.samples,
        summary.duration_s,
        summary.path.display(),
        summary.clauses(),
        100.0 * x,
        100.0 * z,
        view.verdict(),
        view.session.stats.crc_errors,
        view.session.stats.bad_lengths,
        view.session.stats.seq_gaps,
        view.session.stats.missing_samples
    );
    Ok(())
}
