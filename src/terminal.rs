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
use crate::coefficients::apply::Corrector;
use crate::coverage::{Coverage, Verdict};
use crate::geometry::{self, Fluxgates};
use crate::link::emulator::{self, Faults, RunOptions, Stream};
use crate::link::frame::{LinkStats, STATUS_ATTITUDE_VALID, Sample};
use crate::link::recorder::Recorder;
use crate::link::serial::{LinkEvent, Reader};
use crate::sim;

/// A flag set by SIGINT or SIGTERM.
fn stop_on_signals() -> Result<Arc<AtomicBool>> {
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
    let stop = stop_on_signals()?;
    eprintln!("simulating the instrument (seed {}) ...", o.seed);
    let mut stream = Stream::new(o.kind, o.seed, o.rate_hz, 600.0, o.faults.clone());
    let mut announce = |path: &str| {
        println!("{path}");
        let _ = std::io::stdout().flush();
        eprintln!(
            "streaming {} frames/s on {path}{}",
            o.rate_hz,
            match &o.run.link {
                Some(l) => format!(" (also {})", l.display()),
                None => String::new(),
            }
        );
    };
    let stats =
        emulator::run(&mut stream, &o.run, &stop, &mut announce).map_err(anyhow::Error::msg)?;
    eprintln!(
        "sent {} frames, {} corrupted, {} dropped, {} not read, {} hang-ups",
        stats.sent, stats.corrupted, stats.dropped, stats.unread, stats.hangups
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

/// C_T of the samples as they come, when stage-1 coefficients are known.
struct LiveTensor {
    corrector: Corrector,
    window: Vec<(u32, Fluxgates)>,
    /// Running mean and sum of squares (Welford).
    count: u64,
    mean: f64,
    m2: f64,
    now: Option<f64>,
}

impl LiveTensor {
    /// Takes a sample; returns the stage-1 components of the window's centre when the window
    /// holds consecutive samples.
    fn push(&mut self, s: &Sample) -> Option<[f64; 6]> {
        let w = 2 * self.corrector.margin() + 1;
        if self
            .window
            .last()
            .is_some_and(|(seq, _)| s.seq != seq.wrapping_add(1))
        {
            self.window.clear();
        }
        self.window.push((s.seq, s.b_nt.map(|v| v.map(f64::from))));
        if self.window.len() > w {
            self.window.remove(0);
        }
        if self.window.len() < w {
            return None;
        }
        let segment: Vec<Fluxgates> = self.window.iter().map(|(_, b)| *b).collect();
        let k = self.corrector.margin();
        let g_mid = self.corrector.unscaled_components(&segment, k);
        let ct = geometry::ct(&self.corrector.scaled(&g_mid));
        self.count += 1;
        let d = ct - self.mean;
        self.mean += d / self.count as f64;
        self.m2 += d * (ct - self.mean);
        self.now = Some(ct);
        Some(g_mid)
    }

    fn spread(&self) -> f64 {
        if self.count < 2 {
            0.0
        } else {
            (self.m2 / (self.count - 1) as f64).sqrt()
        }
    }
}

/// Everything the live view shows.
struct View {
    port: String,
    connected: bool,
    last_disconnect: Option<String>,
    stats: LinkStats,
    serial: String,
    rate: (Instant, u64, f64),
    coverage: Coverage,
    live: Option<LiveTensor>,
    recorder_samples: u64,
    out: PathBuf,
    started: Instant,
}

impl View {
    fn rate_hz(&mut self, samples: u64) -> f64 {
        let (t, n, _) = self.rate;
        let dt = t.elapsed().as_secs_f64();
        if dt >= 1.0 {
            self.rate = (Instant::now(), samples, (samples - n) as f64 / dt);
        }
        self.rate.2
    }

    fn verdict(&self) -> String {
        match self.coverage.verdict() {
            Verdict::Enough => "ENOUGH: the rotation determines stage 2; finish with Ctrl-C".into(),
            Verdict::NotYet(hint) => hint,
        }
    }

    fn screen(&mut self) -> String {
        let rate = self.rate_hz(self.stats.samples);
        let mut s = String::new();
        let _ = writeln!(
            s,
            "gradcal record - {} ({})",
            self.port,
            if self.connected {
                "connected"
            } else {
                "DISCONNECTED, waiting for it to come back"
            }
        );
        if let Some(why) = &self.last_disconnect {
            let _ = writeln!(s, "last disconnect: {why}");
        }
        let st = &self.stats;
        let _ = writeln!(
            s,
            "instrument {}  rate {rate:.1} Hz  samples {}  recorded {} to {}",
            if self.serial.is_empty() {
                "?"
            } else {
                &self.serial
            },
            st.samples,
            self.recorder_samples,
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
        let [x, z] = self.coverage.fractions();
        let _ = writeln!(
            s,
            "coverage: x axis {:.0} %, z axis {:.0} % of 100 sections; progress {:.0} %",
            100.0 * x,
            100.0 * z,
            100.0 * self.coverage.progress()
        );
        if let Some(sigma) = self.coverage.predicted_sigma() {
            let _ = writeln!(
                s,
                "predicted stage-2 uncertainty of the p: {:.3} %",
                100.0 * sigma
            );
        }
        match &self.live {
            Some(l) => {
                let _ = writeln!(
                    s,
                    "C_T now {}  spread {:.3} nT/m over {} samples",
                    l.now.map(|c| format!("{c:.2} nT/m")).unwrap_or("-".into()),
                    l.spread(),
                    l.count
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
        let (mz, mx) = (self.coverage.map(1, 8, 32), self.coverage.map(0, 8, 32));
        for (a, b) in mz.iter().zip(&mx) {
            let _ = writeln!(s, "  {a}    {b}");
        }
        let _ = writeln!(s, "{}", self.verdict());
        let _ = writeln!(
            s,
            "elapsed {:.0} s  - Ctrl-C finishes the file",
            self.started.elapsed().as_secs_f64()
        );
        s
    }

    fn line(&mut self) -> String {
        let rate = self.rate_hz(self.stats.samples);
        let [x, z] = self.coverage.fractions();
        format!(
            "t={:.0}s rate={rate:.1}Hz recorded={} crc={} gaps={} coverage x={:.0}% z={:.0}% progress={:.0}%{} | {}",
            self.started.elapsed().as_secs_f64(),
            self.recorder_samples,
            self.stats.crc_errors,
            self.stats.seq_gaps,
            100.0 * x,
            100.0 * z,
            100.0 * self.coverage.progress(),
            self.live
                .as_ref()
                .and_then(|l| l.now.map(|c| format!(" ct={c:.2}")))
                .unwrap_or_default(),
            self.verdict()
        )
    }
}

/// Takes one event of the reader: samples to the file and the view, the rest to the view.
fn handle(event: LinkEvent, recorder: &mut Recorder, view: &mut View, tty: bool) -> Result<()> {
    match event {
        LinkEvent::Samples(samples, _) => {
            for s in &samples {
                recorder.sample(s)?;
                let g_mid = view.live.as_mut().and_then(|l| l.push(s));
                let attitude =
                    (s.status & STATUS_ATTITUDE_VALID != 0).then(|| s.attitude_deg.map(f64::from));
                view.coverage
                    .add(attitude, &s.b_nt.map(|v| v.map(f64::from)), g_mid);
            }
            view.recorder_samples = recorder.samples();
        }
        LinkEvent::Info(json) => {
            recorder.info(&json)?;
            if let Some(i) = recorder.instrument() {
                view.serial = i.serial.clone();
            }
        }
        LinkEvent::Stats(st) => view.stats = st,
        LinkEvent::Connected { .. } => view.connected = true,
        LinkEvent::Disconnected { reason } => {
            view.connected = false;
            recorder.flush()?;
            if !tty {
                println!(
                    "disconnected: {reason}; waiting for {} to come back (what was recorded is kept)",
                    view.port
                );
            }
            view.last_disconnect = Some(reason);
        }
    }
    Ok(())
}

/// Records a ground rotation until Ctrl-C / SIGTERM (or the duration), with a live view.
pub fn record(o: &RecordOptions) -> Result<()> {
    let stop = stop_on_signals()?;
    let live = match &o.coeffs {
        Some(path) => {
            let file = CoefficientFile::read(path)?;
            Some(LiveTensor {
                corrector: Corrector::new(&file).with_context(|| path.display().to_string())?,
                window: Vec::new(),
                count: 0,
                mean: 0.0,
                m2: 0.0,
                now: None,
            })
        }
        None => None,
    };
    let reader = Reader::start(&o.port, o.baud)?;
    let mut recorder = Recorder::create(&o.out, o.total_field_nt)
        .with_context(|| format!("creating {}", o.out.display()))?;
    let tty = std::io::stdout().is_terminal();
    let mut view = View {
        port: o.port.clone(),
        connected: true,
        last_disconnect: None,
        stats: LinkStats::default(),
        serial: String::new(),
        rate: (Instant::now(), 0, 0.0),
        coverage: Coverage::new(),
        live,
        recorder_samples: 0,
        out: o.out.clone(),
        started: Instant::now(),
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
            .is_some_and(|d| view.started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        match reader.events.recv_timeout(Duration::from_millis(100)) {
            Ok(event) => handle(event, &mut recorder, &mut view, tty)?,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_draw.elapsed() >= draw_every {
            last_draw = Instant::now();
            if tty {
                let _ = write!(out, "\x1b[H\x1b[2J{}", view.screen());
            } else {
                let _ = writeln!(out, "{}", view.line());
            }
            let _ = out.flush();
        }
    }
    // What the reader still had queued is recorded too.
    for event in reader.stop() {
        handle(event, &mut recorder, &mut view, tty)?;
    }
    let summary = recorder
        .finish()
        .with_context(|| format!("finishing {}", o.out.display()))?;
    let [x, z] = view.coverage.fractions();
    println!(
        "\nrecorded {} samples ({:.1} s) to {}; coverage x {:.0} %, z {:.0} %; {}; link: {} CRC errors, {} gaps ({} samples missing)",
        summary.samples,
        summary.duration_s,
        summary.path.display(),
        100.0 * x,
        100.0 * z,
        view.verdict(),
        view.stats.crc_errors,
        view.stats.seq_gaps,
        view.stats.missing_samples
    );
    Ok(())
}
