//! The serial port, the only module that touches the `serialport` crate: port listing, opening
//! with clear errors, pseudo-terminals for the emulator, and the reader thread that decodes
//! frames, reports link statistics and reconnects when the adapter comes back.

use std::io::Read;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::SerialPort;

use super::frame::{Decoder, Frame, LinkStats, Sample};

/// Default baud rate of the instrument.
pub const DEFAULT_BAUD: u32 = 115_200;

/// A serial port the system lists (pseudo-terminals are never listed: type their path).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    pub name: String,
    pub description: String,
}

/// Why a port could not be used.
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum LinkError {
    #[error("no serial port at {0}")]
    NotFound(String),
    #[error("serial port {0} is busy (another program has it open)")]
    Busy(String),
    #[error("no permission to open serial port {0} (add the user to the dialout group)")]
    PermissionDenied(String),
    #[error("cannot open serial port {path}: {reason}")]
    Other { path: String, reason: String },
    #[error("cannot open a pseudo-terminal: {0}")]
    PseudoTerminal(String),
}

/// The ports the system lists.
pub fn list_ports() -> Vec<PortInfo> {
    serialport::available_ports()
        .unwrap_or_default()
        .into_iter()
        .map(|p| {
            let description = match &p.port_type {
                serialport::SerialPortType::UsbPort(u) => format!(
                    "USB {:04x}:{:04x} {}",
                    u.vid,
                    u.pid,
                    u.product.clone().unwrap_or_default()
                ),
                serialport::SerialPortType::PciPort => "PCI".into(),
                serialport::SerialPortType::BluetoothPort => "Bluetooth".into(),
                serialport::SerialPortType::Unknown => String::new(),
            };
            PortInfo {
                name: p.port_name,
                description,
            }
        })
        .collect()
}

/// Opens `path` at `baud`, 8N1, no flow control, for reading.
pub fn open(path: &str, baud: u32) -> Result<Box<dyn SerialPort>, LinkError> {
    if !Path::new(path).exists() {
        return Err(LinkError::NotFound(path.to_string()));
    }
    let port = serialport::new(path, baud)
        .timeout(Duration::from_millis(100))
        .open()
        .map_err(|e| {
            let reason = e.description.clone();
            match e.kind {
                serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => {
                    LinkError::NotFound(path.into())
                }
                serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
                    LinkError::PermissionDenied(path.into())
                }
                _ if reason.to_lowercase().contains("busy")
                    || reason.to_lowercase().contains("would block") =>
                {
                    LinkError::Busy(path.into())
                }
                serialport::ErrorKind::NoDevice => LinkError::Busy(path.into()),
                _ => LinkError::Other {
                    path: path.into(),
                    reason,
                },
            }
        })?;
    // What the port's buffer held before it was opened is stale, and the instrument went on
    // while it was full: read, it is a gap at every connection (a pseudo-terminal's backlog
    // said "1 gap (561 missing)" before anything was recorded). (Not every port can clear:
    // then the backlog is read as before.)
    let _ = port.clear(serialport::ClearBuffer::Input);
    Ok(port)
}

/// A pseudo-terminal: write frames to `master`, connect to `slave_path`. `slave` keeps the
/// terminal alive while no reader has it open.
pub struct PseudoTerminal {
    pub master: Box<dyn SerialPort>,
    pub slave_path: String,
    pub slave: Box<dyn SerialPort>,
}

/// Opens a new pseudo-terminal pair.
pub fn pseudo_terminal() -> Result<PseudoTerminal, LinkError> {
    let fail = |reason: String| LinkError::PseudoTerminal(reason);
    let (mut master, slave) = serialport::TTYPort::pair().map_err(|e| fail(e.description))?;
    let slave_path = slave
        .name()
        .ok_or_else(|| fail("it has no name".to_string()))?;
    master
        .set_timeout(Duration::from_millis(20))
        .map_err(|e| fail(e.description))?;
    Ok(PseudoTerminal {
        master: Box::new(master),
        slave_path,
        slave: Box::new(slave),
    })
}

/// What the reader thread reports.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// The port is open (again).
    Connected { port: String },
    /// Decoded samples, in order, with the time they were decoded.
    Samples(Vec<Sample>, Instant),
    /// An info frame's JSON.
    Info(String),
    /// A housekeeping frame: the heads' temperatures.
    Housekeeping(super::frame::Housekeeping),
    /// Counts so far (sent a few times a second).
    Stats(LinkStats),
    /// The port went away (adapter pulled); the reader keeps trying to reopen it.
    Disconnected { reason: String },
}

/// The running reader thread.
pub struct Reader {
    pub events: Receiver<LinkEvent>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Reader {
    /// Opens the port (an error now if it cannot be opened) and starts reading it.
    pub fn start(path: &str, baud: u32) -> Result<Reader, LinkError> {
        let port = open(path, baud)?;
        let (tx, events) = sync_channel(1024);
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = stop.clone();
        let path = path.to_string();
        let handle = std::thread::Builder::new()
            .name("serial-reader".into())
            .spawn(move || read_loop(port, &path, baud, &tx, &thread_stop))
            .map_err(|e| LinkError::Other {
                path: "reader thread".into(),
                reason: e.to_string(),
            })?;
        Ok(Reader {
            events,
            stop,
            handle: Some(handle),
        })
    }

    /// Stops the thread, waits for it, and returns the events it had still queued (the last
    /// is the final [`LinkEvent::Stats`]).
    pub fn stop(mut self) -> Vec<LinkEvent> {
        self.stop.store(true, Ordering::Relaxed);
        let mut rest = Vec::new();
        if let Some(h) = self.handle.take() {
            // Drain while waiting, so a thread blocked on a full channel can finish.
            while !h.is_finished() {
                rest.extend(self.events.try_iter());
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = h.join();
        }
        rest.extend(self.events.try_iter());
        rest
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            // A thread blocked on a full channel finishes only once the channel has room.
            while !h.is_finished() {
                let _ = self.events.try_iter().count();
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = h.join();
        }
    }
}

impl Drop for Reader {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn read_loop(
    mut port: Box<dyn SerialPort>,
    path: &str,
    baud: u32,
    tx: &SyncSender<LinkEvent>,
    stop: &AtomicBool,
) {
    let mut decoder = Decoder::new();
    let mut buf = vec![0u8; 8192];
    let mut frames = Vec::new();
    let mut last_stats = Instant::now();
    if tx
        .send(LinkEvent::Connected {
            port: path.to_string(),
        })
        .is_err()
    {
        return;
    }
    while !stop.load(Ordering::Relaxed) {
        let lost = match port.read(&mut buf) {
            Ok(0) => Some("the port closed".to_string()),
            Ok(n) => {
                decoder.feed(&buf[..n], &mut frames);
                let now = Instant::now();
                let mut samples = Vec::new();
                for f in frames.drain(..) {
                    match f {
                        Frame::Sample(s) => samples.push(s),
                        Frame::Info(text) => {
                            if !samples.is_empty() {
                                let _ =
                                    tx.send(LinkEvent::Samples(std::mem::take(&mut samples), now));
                            }
                            let _ = tx.send(LinkEvent::Info(text));
                        }
                        Frame::Housekeeping(h) => {
                            if !samples.is_empty() {
                                let _ =
                                    tx.send(LinkEvent::Samples(std::mem::take(&mut samples), now));
                            }
                            let _ = tx.send(LinkEvent::Housekeeping(h));
                        }
                    }
                }
                if !samples.is_empty() && tx.send(LinkEvent::Samples(samples, now)).is_err() {
                    return;
                }
                None
            }
            Err(e)
                if e.kind() == std::io::ErrorKind::TimedOut
                    || e.kind() == std::io::ErrorKind::Interrupted =>
            {
                None
            }
            Err(e) => Some(lost_words(&e)),
        };
        if last_stats.elapsed() >= Duration::from_millis(200) {
            last_stats = Instant::now();
            if tx.send(LinkEvent::Stats(decoder.stats())).is_err() {
                return;
            }
        }
        if let Some(reason) = lost {
            let _ = tx.send(LinkEvent::Stats(decoder.stats()));
            if tx.send(LinkEvent::Disconnected { reason }).is_err() {
                return;
            }
            // Wait for the port to come back; whatever was decoded stays with the consumer.
            loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(200));
                if let Ok(p) = open(path, baud) {
                    port = p;
                    decoder.discard_partial();
                    if tx
                        .send(LinkEvent::Connected {
                            port: path.to_string(),
                        })
                        .is_err()
                    {
                        return;
                    }
                    break;
                }
            }
        }
    }
    let _ = tx.send(LinkEvent::Stats(decoder.stats()));
}

/// Why a port stopped reading, in an operator's words, the system's after them.
fn lost_words(e: &std::io::Error) -> String {
    use std::io::ErrorKind::*;
    let what = match e.kind() {
        BrokenPipe | UnexpectedEof | NotConnected | ConnectionReset | ConnectionAborted => {
            "the instrument or its cable went away"
        }
        PermissionDenied => "the port is no longer ours to read",
        _ => "the port stopped reading",
    };
    format!("{what} ({e})")
}
