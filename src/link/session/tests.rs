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
    // The pause left a gap, so the log has two segments; it is told as the pause it was,
    // not as samples the instrument lost.
    assert_eq!(log.segments.len(), 2);
    assert_eq!((summary.gaps, summary.missing_samples), (0, 0));
    assert_eq!((summary.pauses, summary.paused_samples), (1, 50));
    assert!(summary.lacks().is_empty(), "{:?}", summary.lacks());
    assert!(
        summary.clauses().contains(
            "paused once (50 of the instrument's samples not recorded meanwhile: a gap in the log, as asked)"
        ),
        "{}",
        summary.clauses()
    );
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
    let (_, s1) = fixture_stage1();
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

/// `n` samples of `stream` with its housekeeping and info frames, decoded as the reader hands
/// them on.
fn feed(session: &mut Session, stream: &mut Stream, n: usize) {
    let mut bytes = Vec::new();
    for _ in 0..n {
        bytes.extend(stream.next_bytes().1);
    }
    let mut frames = Vec::new();
    crate::link::frame::Decoder::new().feed(&bytes, &mut frames);
    let mut batch = Vec::new();
    for f in frames {
        let event = match f {
            crate::link::frame::Frame::Sample(s) => {
                batch.push(s);
                continue;
            }
            crate::link::frame::Frame::Housekeeping(h) => LinkEvent::Housekeeping(h),
            crate::link::frame::Frame::Info(json) => LinkEvent::Info(json),
        };
        let samples = LinkEvent::Samples(std::mem::take(&mut batch), Instant::now());
        session.handle(samples).unwrap();
        session.handle(event).unwrap();
    }
    session
        .handle(LinkEvent::Samples(batch, Instant::now()))
        .unwrap();
}

fn samples(stream: &mut Stream, n: usize) -> LinkEvent {
    LinkEvent::Samples(
        (0..n).map(|_| stream.next_sample()).collect(),
        Instant::now(),
    )
}

/// `session` as if its last frame came `seconds` ago (and its recording, if one is open,
/// began no later).
fn quiet_for(session: &mut Session, seconds: f64) {
    let then = Instant::now()
        .checked_sub(std::time::Duration::from_secs_f64(seconds))
        .unwrap();
    session.last_frame = then;
    if let Some(since) = &mut session.recording_since {
        *since = (*since).min(then);
    }
}

#[test]
fn a_link_without_frames_for_2_s_is_silent_and_a_silence_is_a_gap_in_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 30.0, Faults::default());
    let mut session = Session::new("test", None).unwrap();
    session.handle(samples(&mut stream, 40)).unwrap();
    assert_eq!(session.silent_for(), None);
    quiet_for(&mut session, 3.0);
    assert!(session.silent_for().is_some_and(|q| q.as_secs_f64() >= 3.0));
    match session.verdict() {
        Verdict::NotYet(why) => assert!(
            why.contains("No frame from the instrument for 3 s"),
            "{why}"
        ),
        v => panic!("{v:?}"),
    }
    session
        .start_recording(&dir.path().join("g.mcap"), None)
        .unwrap();
    session.handle(samples(&mut stream, 100)).unwrap();
    // Stalled mid-recording for 5 s, then back.
    quiet_for(&mut session, 5.0);
    session.handle(samples(&mut stream, 100)).unwrap();
    assert_eq!(session.silent_for(), None);
    // Unplugged, and back.
    session
        .handle(LinkEvent::Disconnected {
            reason: "the device went away".into(),
        })
        .unwrap();
    assert!(!session.connected);
    assert_eq!(session.recording_summary().unwrap().drops.len(), 1);
    session
        .handle(LinkEvent::Connected {
            port: "test".into(),
        })
        .unwrap();
    session.handle(samples(&mut stream, 100)).unwrap();
    let summary = session.finish_recording().unwrap().unwrap();
    assert_eq!(summary.samples, 300);
    assert_eq!((summary.silences, summary.reconnections), (1, 1));
    assert!((summary.silent_s - 5.0).abs() < 0.5, "{}", summary.silent_s);
    let words = summary.lacks().join("; ");
    assert!(
        words.contains("the link was silent once (5 s in all"),
        "{words}"
    );
    assert!(words.contains("UTC and came back once"), "{words}");
}

#[test]
fn a_recording_without_a_sample_is_not_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let mut session = Session::new("test", None).unwrap();
    session.start_recording(&path, Some(50_000.0)).unwrap();
    quiet_for(&mut session, 4.0);
    let summary = session.finish_recording().unwrap().unwrap();
    assert!(summary.discarded);
    assert_eq!(summary.silences, 1, "the silence it ended in is said");
    assert!(!path.exists(), "no file of nothing");
}

#[test]
fn another_instrument_on_the_link_and_coefficients_that_do_not_fit_are_said_at_once() {
    let (_, s1) = fixture_stage1();
    // The fixtures' instrument on the link: nothing said, C_T at the site's level.
    let mut same = Stream::new(sim::Kind::Ground, 1, 40.0, 60.0, Faults::default());
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    session.handle(LinkEvent::Info(same.info_json())).unwrap();
    feed(&mut session, &mut same, 800);
    assert_eq!(session.instrument_mismatch(), None);
    assert_eq!(session.coefficients_misfit(), None);
    // Another instrument: its serial is said before anything is recorded, and its C_T
    // against these coefficients is far beyond a site's.
    let mut other = Stream::new(sim::Kind::Ground, 7, 40.0, 60.0, Faults::default());
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    session.handle(LinkEvent::Info(other.info_json())).unwrap();
    let said = session.instrument_mismatch().expect("said at once");
    assert!(said.contains("(SIM-0007, not SIM-0001)"), "{said}");
    feed(&mut session, &mut other, 800);
    let level: Vec<f64> = session
        .ct_trace
        .iter()
        .rev()
        .take(5)
        .map(|p| p[1])
        .collect();
    let misfit = session
        .coefficients_misfit()
        .unwrap_or_else(|| panic!("C_T far off: {level:?}"));
    assert!(
        misfit.contains("These coefficients do not fit this instrument"),
        "{misfit}"
    );
    match session.verdict() {
        Verdict::NotYet(why) => assert_eq!(why, said),
        v => panic!("{v:?}"),
    }
    // Without an info frame (an older instrument), the C_T alone says it.
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    let mut silent_one = Stream::new(sim::Kind::Ground, 7, 40.0, 60.0, Faults::default());
    feed(&mut session, &mut silent_one, 800);
    session.serial.clear();
    session.baselines = None;
    assert_eq!(session.instrument_mismatch(), None);
    assert!(matches!(session.verdict(), Verdict::NotYet(w) if w == misfit_words(&session)));
}

fn misfit_words(session: &Session) -> String {
    session.coefficients_misfit().unwrap_or_default()
}

#[test]
fn the_predicted_uncertainty_is_the_solves_with_and_without_a_total_field() {
    // Without a total field the prediction was the rotation's part alone: 0.028 % at
    // "enough", where the solve then gave 0.161 %.
    let (flight, s1) = fixture_stage1();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let mut stream = Stream::new(sim::Kind::Ground, 1, 40.0, 600.0, Faults::default());
    let site_field = stream.site_total_field_nt().unwrap();
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    session.start_recording(&path, None).unwrap();
    for _ in 0..300 {
        feed(&mut session, &mut stream, 40);
        if session.coverage.verdict() == Verdict::Enough {
            break;
        }
    }
    let predicted = session
        .prediction()
        .expect("a prediction with stage-1 coefficients");
    let with_field = predicted.with_field.expect("what a field would buy");
    assert!(predicted.total > 2.0 * predicted.rotation, "{predicted:?}");
    let ask = predicted.ask_for_the_field("type it").unwrap();
    assert!(
        ask.starts_with("The site's total field makes the scales"),
        "{ask}"
    );
    let (progress, recorded) = (session.coverage.progress(), session.recorded());
    session.finish_recording().unwrap().unwrap();
    // A finished recording's guide stays as it was judged (a solve after Finish brought the
    // full file and the guide went from 98 % to 65 % of the same maps), and its count stays
    // what the live C_T's spread is of.
    assert_eq!(session.recorded_or_finished(), recorded);
    let mut full = s1.coefficients.clone();
    for c in crate::geometry::Component::ALL {
        full.components.get_mut(c).scale = 1.003;
    }
    let predicted_at_finish = session.prediction().unwrap();
    session.set_coefficients(&full).unwrap();
    assert_eq!(session.coverage.progress(), progress);
    // The same prediction, the recording's C_T level kept (the new coefficients' live C_T
    // starts from nothing, and a level of 0 made it optimistic).
    let kept = session.prediction().unwrap();
    assert_eq!(kept.rotation, predicted_at_finish.rotation);
    assert_eq!(kept.common, predicted_at_finish.common);
    assert_eq!(kept.with_field, predicted_at_finish.with_field);
    let ground = crate::log::import(&path).unwrap();
    let solved = |total_field_nt: Option<f64>| {
        let mut settings = crate::solve::Settings::default();
        settings.stage2.total_field_nt = total_field_nt;
        let cal = crate::solve::calibrate(
            &flight,
            &ground,
            &settings,
            &crate::progress::Silent,
            &Default::default(),
        )
        .unwrap();
        cal.quality
            .stage2
            .scales
            .iter()
            .map(|s| s.sigma / s.p)
            .fold(0.0, f64::max)
    };
    for (prediction, actual) in [
        (predicted.total, solved(None)),
        (with_field, solved(Some(site_field))),
    ] {
        let ratio = prediction / actual;
        println!(
            "predicted {:.3} %, solved {:.3} %",
            100.0 * prediction,
            100.0 * actual
        );
        assert!(
            (0.67..1.5).contains(&ratio),
            "predicted {:.3} %, solved {:.3} %",
            100.0 * prediction,
            100.0 * actual
        );
    }
}

/// The fixture flight and its stage 1.
fn fixture_stage1() -> (crate::log::Log, crate::solve::stage1::Stage1) {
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
    (flight, s1)
}

#[test]
fn an_instrument_restarted_mid_recording_leaves_a_log_that_imports_and_a_trace_that_goes_on() {
    let (_, s1) = fixture_stage1();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let mut session = Session::new("test", Some(&s1.coefficients)).unwrap();
    let mut before = Stream::new(sim::Kind::Ground, 1, 40.0, 60.0, Faults::default());
    session.start_recording(&path, None).unwrap();
    feed(&mut session, &mut before, 800);
    // Power cycled: clock and count from 0 again, its first housekeeping frame before its
    // first sample (the app saw "time goes backwards" on the temperature topic).
    let mut after = Stream::new(sim::Kind::Ground, 1, 40.0, 60.0, Faults::default());
    feed(&mut session, &mut after, 400);
    assert!(
        session.ct_trace.windows(2).all(|w| w[1][0] >= w[0][0]),
        "the trace's clock never goes back"
    );
    assert!(session.ct_trace.iter().any(|p| p[1].is_nan()), "a gap");
    let summary = session.finish_recording().unwrap().unwrap();
    assert_eq!(summary.restarts, 1);
    let log = crate::log::import(&path).expect("the recording imports");
    assert_eq!(log.t_s.len(), 1200);
    assert_eq!(log.segments.len(), 2);
}

#[test]
fn a_total_field_reading_with_a_digit_dropped_is_said_before_recording() {
    let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 30.0, Faults::default());
    let mut session = Session::new("test", None).unwrap();
    assert!(session.total_field_slip(5_678.6).is_none(), "no sample yet");
    session
        .handle(LinkEvent::Samples(
            vec![stream.next_sample()],
            Instant::now(),
        ))
        .unwrap();
    let s = session.latest.unwrap();
    let mut heads: Vec<f64> = s
        .b_nt
        .iter()
        .map(|b| b.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>().sqrt())
        .collect();
    heads.sort_by(f64::total_cmp);
    let live = 0.5 * (heads[1] + heads[2]);
    // The site's own reading, and one a per cent off (a scale, a car nearby): taken.
    assert!(session.total_field_slip(live).is_none());
    assert!(session.total_field_slip(live * 1.01).is_none());
    let words = session
        .total_field_slip(live / 10.0)
        .expect("a digit dropped");
    assert!(
        words.contains("is 90.0 % from the") && words.contains("a digit dropped or swapped?"),
        "{words}"
    );
    // A dead head reading zeros does not move the fluxgates' figure; an over-range sample
    // says nothing.
    let mut dead = s;
    dead.b_nt[0] = [0.0; 3];
    session.latest = Some(dead);
    assert!(session.total_field_slip(live * 1.01).is_none());
    dead.status |= crate::link::frame::STATUS_OVER_RANGE;
    session.latest = Some(dead);
    assert!(session.total_field_slip(live / 10.0).is_none());
}
