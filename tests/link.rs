//! The instrument link through real pseudo-terminals: emulator -> serial reader -> recorder.

use std::collections::BTreeMap;
use std::io::Write;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use gradcal::link::emulator::{self, Fate, Faults, RunOptions, Stream};
use gradcal::link::frame::Sample;
use gradcal::link::serial::{self, LinkEvent, Reader};
use gradcal::sim::Kind;

#[path = "support/run.rs"]
mod support_run;
use support_run::{emulator, record_from_emulator, stderr};

/// Writes all of `bytes`, waiting while the terminal's buffer is full.
fn write_fully(port: &mut dyn Write, mut bytes: &[u8]) {
    while !bytes.is_empty() {
        match port.write(bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("writing to the pseudo-terminal: {e}"),
        }
    }
}

/// Reads events until `done` says so or the time is up.
fn collect(
    reader: &Reader,
    timeout: Duration,
    mut done: impl FnMut(&[Sample]) -> bool,
) -> (Vec<Sample>, Vec<LinkEvent>) {
    let end = Instant::now() + timeout;
    let (mut samples, mut others) = (Vec::new(), Vec::new());
    while Instant::now() < end && !done(&samples) {
        match reader.events.recv_timeout(Duration::from_millis(50)) {
            Ok(LinkEvent::Samples(s, _)) => samples.extend(s),
            Ok(e) => others.push(e),
            Err(_) => {}
        }
    }
    (samples, others)
}

#[test]
fn every_frame_is_recorded_equal_or_counted_as_lost() {
    let mut pty = serial::pseudo_terminal().expect("a pseudo-terminal");
    let reader = Reader::start(&pty.slave_path, 115_200).expect("the reader opens the slave");
    let faults = Faults {
        corrupt_bytes: 0.01 / 10.0,
        drop_frames: 0.01,
        junk: 0.05,
        over_range: 0.0,
    };
    let mut stream = Stream::new(Kind::Ground, 4, 40.0, 60.0, faults);
    let total = 2000;
    let mut fates = BTreeMap::new();
    let writer = std::thread::spawn(move || {
        write_fully(&mut pty.master, &stream.info_bytes());
        for _ in 0..total {
            let (s, bytes, fate) = stream.next_bytes();
            write_fully(&mut pty.master, &bytes);
            fates.insert(s.seq, (s, fate));
            std::thread::sleep(Duration::from_micros(300));
        }
        // One clean frame at the end so a last corrupted one cannot hide it.
        let (s, mut bytes, _) = stream.next_bytes();
        bytes.clear();
        gradcal::link::frame::encode(&gradcal::link::frame::Frame::Sample(s), &mut bytes).unwrap();
        write_fully(&mut pty.master, &bytes);
        std::thread::sleep(Duration::from_millis(300));
        (fates, s.seq, pty)
    });
    let (samples, events) = collect(&reader, Duration::from_secs(30), |s| {
        s.last().is_some_and(|l| l.seq as usize >= total)
    });
    let (fates, last_seq, _pty) = writer.join().unwrap();
    assert_eq!(samples.last().map(|s| s.seq), Some(last_seq));
    let rest = reader.stop();
    let stats = events.iter().chain(&rest).rev().find_map(|e| match e {
        LinkEvent::Stats(s) => Some(*s),
        _ => None,
    });
    let mut seen = std::collections::BTreeSet::new();
    let (mut sent, mut corrupted, mut dropped) = (0, 0, 0);
    for (_, fate) in fates.values() {
        match fate {
            Fate::Sent => sent += 1,
            Fate::Corrupted => corrupted += 1,
            Fate::Dropped => dropped += 1,
        }
    }
    for s in samples.iter().filter(|s| (s.seq as usize) < total) {
        assert!(seen.insert(s.seq), "sample {} appears twice", s.seq);
        let (original, fate) = fates[&s.seq];
        assert_eq!(fate, Fate::Sent, "a {fate:?} frame came through: {}", s.seq);
        assert_eq!(*s, original, "values of {} changed", s.seq);
    }
    // Every cleanly sent frame arrived; the rest are counted.
    assert_eq!(
        seen.len(),
        sent,
        "received {} of {sent} clean frames",
        seen.len()
    );
    assert_eq!(sent + corrupted + dropped, total);
    assert!(
        corrupted > 50 && dropped > 5,
        "the faults happened: {corrupted} corrupted, {dropped} dropped"
    );
    println!("{sent} sent, {corrupted} corrupted, {dropped} dropped; decoder: {stats:?}");
    if let Some(st) = stats {
        assert!(
            st.crc_errors + st.bad_lengths <= corrupted as u64 + 5,
            "{st:?}"
        );
        assert!(
            st.crc_errors + st.bad_lengths >= corrupted as u64 / 2,
            "{st:?}"
        );
        assert!(
            st.missing_samples >= (corrupted + dropped) as u64 - 2,
            "{st:?}"
        );
        assert!(st.junk_bytes > 0);
        assert_eq!(st.samples as usize, sent + 1);
    }
}

#[test]
fn the_reader_reconnects_after_a_hang_up_and_keeps_counting() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("instrument");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let thread_stop = stop.clone();
    let thread_link = link.clone();
    let emulator = std::thread::spawn(move || {
        let mut stream = Stream::new(Kind::Ground, 2, 40.0, 30.0, Faults::default());
        let options = RunOptions {
            duration_s: Some(6.0),
            hangup_every_s: Some(2.0),
            hangup_s: 1.0,
            link: Some(thread_link),
            ..RunOptions::default()
        };
        let mut announce = |_: &str| {
            let _ = ready_tx.send(());
        };
        emulator::run(&mut stream, &options, &thread_stop, &mut announce).unwrap()
    });
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("the emulator starts");
    let reader = Reader::start(link.to_str().unwrap(), 115_200).unwrap();
    let (samples, events) = collect(&reader, Duration::from_secs(7), |_| false);
    stop.store(true, Ordering::Relaxed);
    let stats = emulator.join().unwrap();
    assert!(stats.hangups >= 1);
    let disconnects = events
        .iter()
        .filter(|e| matches!(e, LinkEvent::Disconnected { .. }))
        .count();
    let connects = events
        .iter()
        .filter(|e| matches!(e, LinkEvent::Connected { .. }))
        .count();
    assert!(disconnects >= 1 && connects >= 2, "{events:?}");
    // Samples from before and after the hang-up, none twice, with the gap counted.
    let seqs: Vec<u32> = samples.iter().map(|s| s.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "samples out of order or repeated"
    );
    let jumps = seqs.windows(2).filter(|w| w[1] != w[0] + 1).count();
    assert!(jumps >= 1, "the hang-up leaves a gap");
    assert!(seqs.len() > 120, "{} samples", seqs.len());
}

#[test]
fn a_recording_killed_with_sigkill_keeps_all_but_the_last_second() {
    let dir = tempfile::tempdir().unwrap();
    let exe = env!("CARGO_BIN_EXE_gradcal");
    let (mut emulate, port) = emulator(&["--seed", "3", "--duration-s", "30"]);
    assert!(port.starts_with("/dev/"), "{port}");
    let out = dir.path().join("killed.mcap");
    let started = Instant::now();
    let mut record = Command::new(exe)
        .args(["record", "--port", &port, "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    record.kill().unwrap(); // SIGKILL
    let ran = started.elapsed().as_secs_f64();
    record.wait().unwrap();
    let _ = emulate.kill();
    let _ = emulate.wait();
    let log = gradcal::log::import(&out).expect("a killed recording imports");
    assert!(
        log.warnings.iter().any(|w| w.contains("truncated")),
        "{:?}",
        log.warnings
    );
    // 40 Hz for the time it ran, less at most one second lost and half a second of start-up.
    let expected = 40.0 * (ran - 1.0 - 0.5);
    println!(
        "{} samples after {ran:.2} s (at least {expected:.0} expected)",
        log.t_s.len()
    );
    assert!(
        log.t_s.len() as f64 >= expected,
        "{} samples, expected at least {expected}",
        log.t_s.len()
    );
    assert_eq!(log.segments.len(), 1);
}

#[test]
fn opening_a_missing_port_is_a_clear_error() {
    match Reader::start("/dev/does-not-exist-gradcal", 115_200) {
        Err(e) => assert!(
            e.to_string()
                .contains("no serial port at /dev/does-not-exist-gradcal"),
            "{e}"
        ),
        Ok(_) => panic!("a missing port opened"),
    }
    let o = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args([
            "record",
            "--port",
            "/dev/does-not-exist-gradcal",
            "--out",
            "/tmp/never-gradcal.mcap",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no serial port at"));
}

#[test]
fn a_port_another_reader_holds_is_busy() {
    let pty = serial::pseudo_terminal().unwrap();
    let first = Reader::start(&pty.slave_path, 115_200).unwrap();
    match Reader::start(&pty.slave_path, 115_200) {
        Err(e) => assert!(e.to_string().contains("busy"), "{e}"),
        Ok(_) => panic!("a port opened twice"),
    }
    first.stop();
}

#[test]
fn dropping_a_reader_whose_channel_is_full_does_not_hang() {
    // Nobody takes the reader's events; its thread blocks on the full channel. Dropping the
    // reader must still end it.
    let mut pty = serial::pseudo_terminal().expect("a pseudo-terminal");
    let reader = Reader::start(&pty.slave_path, 115_200).expect("the reader opens the slave");
    let mut stream = Stream::new(Kind::Ground, 2, 40.0, 200.0, Faults::default());
    // One frame at a time, so each becomes its own event: more than the channel holds. The
    // writer stops at the first error (the port closes when the reader goes).
    std::thread::spawn(move || {
        for _ in 0..3000 {
            let (_, bytes, _) = stream.next_bytes();
            if pty.master.write_all(&bytes).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    });
    std::thread::sleep(Duration::from_secs(2));
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        drop(reader);
        let _ = done_tx.send(());
    });
    assert!(
        done_rx.recv_timeout(Duration::from_secs(10)).is_ok(),
        "dropping the reader hung"
    );
}

#[test]
fn what_the_port_held_before_it_was_opened_is_not_read_as_a_gap() {
    // The instrument streams before anyone connects: the terminal's buffer fills with frames
    // and the rest are lost. Connecting then reads from what comes now, not from the stale
    // backlog (which made "1 gap (561 missing)" at every connection).
    let mut pty = serial::pseudo_terminal().expect("a pseudo-terminal");
    let mut stream = Stream::new(Kind::Ground, 4, 40.0, 600.0, Faults::default());
    let mut stale = 0;
    loop {
        let (s, bytes, _) = stream.next_bytes();
        if pty.master.write_all(&bytes).is_err() {
            break;
        }
        stale = s.seq;
        assert!(stale < 100_000, "the terminal's buffer never filled");
    }
    assert!(stale > 10, "{stale} frames filled the buffer");
    // Frames the instrument sent while nobody read are lost.
    for _ in 0..500 {
        stream.next_bytes();
    }
    let reader = Reader::start(&pty.slave_path, 115_200).expect("the reader opens the slave");
    let writer = std::thread::spawn(move || {
        for _ in 0..200 {
            let (_, bytes, _) = stream.next_bytes();
            write_fully(&mut pty.master, &bytes);
            std::thread::sleep(Duration::from_micros(300));
        }
        std::thread::sleep(Duration::from_millis(300));
        pty
    });
    let (samples, events) = collect(&reader, Duration::from_secs(20), |s| s.len() >= 150);
    let _pty = writer.join().unwrap();
    let rest = reader.stop();
    assert!(samples.len() >= 150, "{} samples read", samples.len());
    assert!(
        samples[0].seq > stale + 500,
        "the first sample read is {} of the backlog up to {stale}",
        samples[0].seq
    );
    let stats = events
        .iter()
        .chain(&rest)
        .rev()
        .find_map(|e| match e {
            LinkEvent::Stats(s) => Some(*s),
            _ => None,
        })
        .expect("the reader's stats");
    assert_eq!(stats.seq_gaps, 0, "{stats:?}");
    assert_eq!(stats.missing_samples, 0, "{stats:?}");
}

#[test]
fn record_says_a_total_field_far_from_what_the_fluxgates_read() {
    // `record` starts before any sample comes, so a digit dropped from --total-field-nt went
    // into the file without a word, to be refused at the solve (the app says it at Start).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.mcap");
    let record = record_from_emulator(
        &["--seed", "3", "--speed", "4", "--duration-s", "30"],
        &out,
        &["--total-field-nt", "5678.6", "--duration-s", "3"],
    );
    let err = stderr(&record);
    assert!(record.status.success(), "{err}");
    let said: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("warning: the total field reading, 5678.6 nT, is"))
        .collect();
    // Once as it came, once at the end (after the live lines), each with what to do then.
    assert_eq!(said.len(), 2, "{err}");
    assert!(
        said[0].contains("give the right one to --batch as --total-field-nt")
            && said[0].ends_with("or stop (Ctrl-C) and record again"),
        "{}",
        said[0]
    );
    assert!(said[1].ends_with("went into the file as the site's reading: give the right one to --batch as --total-field-nt (it takes the file's place; or --no-total-field), or record again"), "{}", said[1]);
    // Recorded all the same: the operator decides.
    let log = gradcal::log::import(&out).unwrap();
    assert_eq!(log.site_total_field_nt, Some(5678.6));
}
