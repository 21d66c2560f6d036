//! Benchmark of the serial reader: 1,000 frames/s through a real pseudo-terminal for 10 s,
//! decoded by the reader thread. Reports frames/s received, losses, and the latency from the
//! write of a frame to its decoded sample (median, 99th percentile, worst).
//!
//! `cargo bench --bench link`

use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gradcal::link::emulator::{Faults, Stream};
use gradcal::link::serial::{self, LinkEvent, Reader};
use gradcal::sim::Kind;

const RATE_HZ: f64 = 1000.0;
const SECONDS: f64 = 10.0;

fn main() {
    let mut pty = serial::pseudo_terminal().expect("a pseudo-terminal");
    let reader = Reader::start(&pty.slave_path, 115_200).expect("the reader opens it");
    let total = (RATE_HZ * SECONDS) as usize;
    let written: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; total]));
    let log = written.clone();
    let writer = std::thread::spawn(move || {
        let mut stream = Stream::new(Kind::Ground, 1, RATE_HZ, 20.0, Faults::default());
        pty.master.write_all(&stream.info_bytes()).unwrap();
        let start = Instant::now();
        let mut unwritten = 0;
        for k in 0..total {
            let due = start + Duration::from_secs_f64(k as f64 / RATE_HZ);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let (s, bytes, _) = stream.next_bytes();
            log.lock().unwrap()[s.seq as usize] = Some(Instant::now());
            if pty.master.write_all(&bytes).is_err() {
                unwritten += 1;
            }
        }
        (start.elapsed(), unwritten, pty)
    });
    let mut latencies = Vec::with_capacity(total);
    let mut received = 0usize;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    let deadline = Instant::now() + Duration::from_secs_f64(SECONDS + 5.0);
    while received < total && Instant::now() < deadline {
        if let Ok(LinkEvent::Samples(samples, at)) =
            reader.events.recv_timeout(Duration::from_millis(100))
        {
            first.get_or_insert(at);
            last = at;
            let w = written.lock().unwrap();
            for s in samples {
                if let Some(t) = w.get(s.seq as usize).copied().flatten() {
                    latencies.push(at.duration_since(t).as_secs_f64() * 1e3);
                }
                received += 1;
            }
        }
    }
    let (write_time, unwritten, _pty) = writer.join().unwrap();
    let rest = reader.stop();
    let stats = rest.iter().rev().find_map(|e| match e {
        LinkEvent::Stats(s) => Some(*s),
        _ => None,
    });
    latencies.sort_by(f64::total_cmp);
    let pct = |p: f64| latencies[((latencies.len() - 1) as f64 * p) as usize];
    let span = first
        .map(|f| last.duration_since(f).as_secs_f64())
        .unwrap_or(1.0);
    println!(
        "link: {total} frames written at {RATE_HZ} Hz in {:.2} s ({unwritten} refused); received {received} ({} lost), {:.0} frames/s; latency write -> decoded sample: median {:.3} ms, p99 {:.3} ms, max {:.3} ms; decoder {stats:?}",
        write_time.as_secs_f64(),
        total - received,
        received as f64 / span.max(1e-9),
        pct(0.5),
        pct(0.99),
        pct(1.0),
    );
}
