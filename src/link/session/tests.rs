//! Unit tests of `session`.

use super::*;
use crate::link::emulator::{Faults, Stream};
use crate::sim;

#[test]
fn samples_reach_the_file_and_the_coverage_only_while_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 30.0, Faults::default());
    let mut session = Session::new("test", None).unwrap();
    let batch = |stream: &mut Stream, n: usize| {
        LinkEvent::Samples(
            (0..n).map(|_| stream.next_sample()).collect(),
            Instant::now(),
        )
    };
    session.handle(batch(&mut stream, 100)).unwrap();
    assert_eq!(session.coverage.samples(), 0);
    assert_eq!(session.state(), RecordState::Idle);
    session.start_recording(&path, Some(50_000.0)).unwrap();
    session.handle(batch(&mut stream, 200)).unwrap();
    session.set_paused(true).unwrap();
    session.handle(batch(&mut stream, 50)).unwrap();
    assert_eq!(session.state(), RecordState::Paused);
    session.set_paused(false).unwrap();
    session.handle(batch(&mut stream, 100)).unwrap();
    assert_eq!(session.recorded(), 300);
    assert_eq!(session.coverage.samples(), 300);
    assert!(session.latest.is_some());
    let summary = session.finish_recording().unwrap().unwrap();
    assert_eq!(summary.samples, 300);
    let log = crate::log::import(&path).unwrap();
    assert_eq!(log.t_s.len(), 300);
    assert_eq!(log.site_total_field_nt, Some(50_000.0));
    // The pause left a gap, so the log has two segments.
    assert_eq!(log.segments.len(), 2);
}

#[test]
fn over_range_samples_are_recorded_as_gaps_and_do_not_count_for_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let faults = Faults {
        over_range: 0.05,
        ..Faults::default()
    };
    let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 30.0, faults);
    let mut session = Session::new("test", None).unwrap();
    session.start_recording(&path, None).unwrap();
    let samples: Vec<Sample> = (0..400).map(|_| stream.next_bytes().0).collect();
    let over = samples
        .iter()
        .filter(|s| s.status & STATUS_OVER_RANGE != 0)
        .count();
    assert!(over > 5, "{over} over-range samples");
    session
        .handle(LinkEvent::Samples(samples, Instant::now()))
        .unwrap();
    assert_eq!(session.recorded(), 400, "every frame is in the file");
    assert_eq!(session.coverage.samples(), 400 - over);
    session.finish_recording().unwrap().unwrap();
    let log = crate::log::import(&path).expect("a recording with over-range samples imports");
    assert_eq!(log.t_s.len(), 400);
    let gaps = log.b_nt.iter().filter(|b| b[0][0].is_nan()).count();
    assert_eq!(gaps, over);
    let in_segments: usize = log.segments.iter().map(|s| s.len()).sum();
    assert_eq!(in_segments, 400 - over);
}

#[test]
fn enough_is_what_the_solve_says_of_the_recording() {
    // With stage-1 coefficients the guide's "enough" waits for the solve's own check of the
    // recording so far; once it says enough, the recording is accepted.
    let flight = crate::log::import(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/flight.mcap"),
    )
    .unwrap();
    let s1 = crate::solve::stage1::solve(
        &flight,
        &Default::default(),
        &crate::progress::Silent,
        &Default::default(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let mut stream = Stream::new(sim::Kind::Ground, 1, 40.0, 600.0, Faults::default());
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    session
        .start_recording(&path, stream.site_total_field_nt())
        .unwrap();
    let mut checking_seen = false;
    let mut decoder = crate::link::frame::Decoder::new();
    for _ in 0..24_000 / 40 {
        // The samples and the heads' temperatures, as the reader hands them on.
        let mut bytes = Vec::new();
        for _ in 0..40 {
            bytes.extend(stream.next_bytes().1);
        }
        let mut frames = Vec::new();
        decoder.feed(&bytes, &mut frames);
        let mut samples = Vec::new();
        for f in frames {
            match f {
                crate::link::frame::Frame::Sample(s) => samples.push(s),
                crate::link::frame::Frame::Housekeeping(h) => {
                    session
                        .handle(LinkEvent::Samples(
                            std::mem::take(&mut samples),
                            Instant::now(),
                        ))
                        .unwrap();
                    session.handle(LinkEvent::Housekeeping(h)).unwrap();
                }
                crate::link::frame::Frame::Info(_) => {}
            }
        }
        session
            .handle(LinkEvent::Samples(samples, Instant::now()))
            .unwrap();
        match session.verdict() {
            Verdict::Enough => break,
            Verdict::NotYet(why) if why.contains("checking") => {
                checking_seen = true;
                // The check runs on its own thread: give it time.
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            Verdict::NotYet(_) => {}
        }
    }
    assert_eq!(
        session.verdict(),
        Verdict::Enough,
        "after {} samples",
        session.recorded()
    );
    assert!(checking_seen, "the coverage asked the solve first");
    let summary = session.finish_recording().unwrap().unwrap();
    let log = crate::log::import(&summary.path).unwrap();
    crate::solve::check_ground(&log, &s1.coefficients, &Default::default())
        .expect("the solve accepts what the guide called enough");
}
