//! Unit tests of `log`.

use super::*;

#[test]
fn baselines_are_given_only_to_a_log_without_instrument_info() {
    let mut csv = Log::default();
    assert!(csv.baselines_when_missing((0.125, 0.15)));
    assert_eq!(
        (csv.info.baseline_x_m, csv.info.baseline_z_m),
        (0.125, 0.15)
    );
    let mut mcap = Log {
        info_in_log: true,
        ..Log::default()
    };
    let own = (mcap.info.baseline_x_m, mcap.info.baseline_z_m);
    assert!(!mcap.baselines_when_missing((0.125, 0.15)));
    assert_eq!((mcap.info.baseline_x_m, mcap.info.baseline_z_m), own);
}

#[test]
fn segments_break_at_time_and_seq_gaps() {
    let t: Vec<f64> = [0, 1, 2, 3, 6, 7, 8, 9]
        .iter()
        .map(|&k| k as f64 * 0.025)
        .collect();
    let seq = [10, 11, 12, 13, 14, 15, 17, 18];
    let s = find_segments(&t, Some(&seq), 40.0);
    assert_eq!(s, vec![0..4, 4..6, 6..8]);
    // seq wraps at 2^32 without a gap.
    let seq = [u32::MAX as u64 - 1, u32::MAX as u64, 0, 1];
    let t = [0.0, 0.025, 0.05, 0.075];
    assert_eq!(find_segments(&t, Some(&seq), 40.0), vec![0..4]);
}

#[test]
fn yaw_interpolates_across_north() {
    let s = [(0.0, [0.0, 0.0, 350.0]), (1.0, [10.0, 0.0, 10.0])];
    let v = interpolate(&s, &[0.5, 2.0], &[false, false, true]);
    assert!(
        (v[0][2] - 360.0).abs() < 1e-9 && (v[0][0] - 5.0).abs() < 1e-9,
        "{v:?}"
    );
    assert_eq!(v[1], [10.0, 0.0, 10.0]);
}

#[test]
fn attitude_holes_are_not_bridged() {
    let s: Vec<(f64, [f64; 3])> = [0.0, 0.1, 0.2, 0.9, 1.0]
        .iter()
        .map(|&t| (t, [t, 0.0, 0.0]))
        .collect();
    let v = interpolate_where_sampled(&s, &[0.05, 0.15, 0.5, 0.95, 1.02, 1.2], &[false; 3]);
    let valid: Vec<bool> = v.iter().map(Option::is_some).collect();
    assert_eq!(valid, [true, true, false, true, true, false]);
    assert!((v[0].unwrap()[0] - 0.05).abs() < 1e-12);
}

#[test]
fn the_rate_of_a_log_at_a_real_epoch_is_its_rate_not_its_timestamps_resolution() {
    // 40 Hz from 2025-12-06, timestamps of whole nanoseconds, two samples dropped: each
    // interval in seconds is 0.025 to about 2.4e-7.
    let t: Vec<f64> = (0..60_000u64)
        .filter(|k| !(30_000..30_002).contains(k))
        .map(|k| (1_765_000_000_000_000_000 + k * 25_000_000) as f64 * 1e-9)
        .collect();
    assert!(
        (sample_rate_hz(&t).unwrap() - 40.0).abs() < 1e-7,
        "{:?}",
        sample_rate_hz(&t)
    );
    assert!(
        (median_rate_hz(&t).unwrap() - 40.0).abs() > 1e-5,
        "{:?}",
        median_rate_hz(&t)
    );
    // One sample in a hundred stamped 15 ms late (more than half a period): the long interval
    // and the short one after it are both left out, not the long one alone.
    let late: Vec<f64> = (0..60_000u64)
        .map(|k| k as f64 * 0.025 + if k % 100 == 50 { 0.015 } else { 0.0 })
        .collect();
    assert!(
        (sample_rate_hz(&late).unwrap() - 40.0).abs() < 1e-9,
        "{:?}",
        sample_rate_hz(&late)
    );
}

#[test]
fn median_rate_ignores_a_gap() {
    let t = [0.0, 0.025, 0.05, 3.0, 3.025];
    assert!((median_rate_hz(&t).unwrap() - 40.0).abs() < 1e-9);
}

#[test]
fn housekeeping_records_are_merged_to_a_few_a_second_and_contradictions_are_none() {
    let nan = f64::NAN;
    let mut raw = RawStreams::default();
    // A thousand records a second for two seconds, heads at 20-23 degrees and noisy.
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let noise = 0.01 * ((k % 7) as f64 - 3.0);
        raw.push_temperature(t, [20.0 + noise, 21.0, 22.0, 23.0]);
    }
    // Every 0.25 s one record: 8, the rest merged.
    assert_eq!(raw.temperature.len(), 8);
    assert_eq!(raw.housekeeping.merged, 1992);
    assert_eq!(raw.housekeeping.contradicted, 0);
    assert!(
        raw.temperature
            .iter()
            .all(|(_, r)| r.iter().all(|v| v.is_finite()))
    );
    // The same time twice, head 1 50 degrees apart and head 3 only in the second: head 1 has
    // none there, head 3 the second's reading.
    raw.push_temperature(10.0, [20.0, 21.0, 22.0, nan]);
    raw.push_temperature(10.0, [20.0, 71.0, 22.0, 23.0]);
    raw.push_temperature(10.1, [20.0, 21.0, 22.0, 23.0]);
    let (t, last) = *raw.temperature.last().unwrap();
    assert_eq!(t, 10.0);
    assert!(last[1].is_nan());
    assert_eq!([last[0], last[2], last[3]], [20.0, 22.0, 23.0]);
    assert_eq!(
        raw.housekeeping.contradicted, 1,
        "one head in one quarter second"
    );
    assert_eq!(raw.housekeeping.contradiction_c, 50.0);
    // A value no sensor gives is none, and counted; null is none, and not.
    raw.push_temperature(20.0, [1e308, -300.0, nan, 22.0]);
    assert_eq!(raw.housekeeping.out_of_range, 2);
    let words = raw.housekeeping.words(Path::new("h.mcap")).join("\n");
    assert!(
        words.contains("2 head temperature readings outside -80 to 150"),
        "{words}"
    );
    assert!(
        words.contains("1994 housekeeping records came in the same 0.25 s"),
        "{words}"
    );
    assert!(
        words.contains(
            "1 times a head's temperature readings in the same 0.25 s contradict each other"
        ),
        "{words}"
    );
}

#[test]
fn housekeeping_read_on_two_threads_is_merged_as_read_on_one() {
    let nan = f64::NAN;
    // Records every 0.1 s: some quarter seconds hold three, head 2 contradicting itself in
    // some, head 3 without a reading in others.
    let records: Vec<(f64, [f64; 4])> = (0..60)
        .map(|k| {
            let t = 100.0 + 0.1 * k as f64;
            let h2 = if k % 7 == 3 { 40.0 } else { 22.0 };
            let h3 = if k % 5 == 0 {
                nan
            } else {
                23.0 + 0.001 * k as f64
            };
            (t, [20.0, 21.0, h2, h3])
        })
        .collect();
    let read = |records: &[(f64, [f64; 4])]| {
        let mut raw = RawStreams::default();
        for &(t, r) in records {
            raw.push_temperature(t, r);
        }
        raw
    };
    let one = read(&records);
    assert!(one.housekeeping.contradicted > 0 && one.housekeeping.merged > 0);
    let same = |a: &RawStreams, b: &RawStreams, what: &str| {
        assert_eq!(a.housekeeping, b.housekeeping, "{what}");
        assert_eq!(a.temperature.len(), b.temperature.len(), "{what}");
        for (x, y) in a.temperature.iter().zip(&b.temperature) {
            assert_eq!(x.0, y.0, "{what}");
            for h in 0..4 {
                assert!(
                    x.1[h] == y.1[h] || (x.1[h].is_nan() && y.1[h].is_nan()),
                    "{what}: {x:?} {y:?}"
                );
            }
        }
    };
    // Split anywhere (inside a quarter second or between two), each part read alone, joined,
    // and one more record after.
    let more = (106.05, [20.0, 21.0, 60.0, 23.0]);
    let mut after = read(&records);
    after.push_temperature(more.0, more.1);
    for at in 1..records.len() {
        let (mut a, mut b) = (read(&records[..at]), read(&records[at..]));
        a.append_temperature(&mut b);
        same(&a, &one, &format!("split at {at}"));
        a.push_temperature(more.0, more.1);
        same(&a, &after, &format!("split at {at}, then one more"));
    }
}

#[test]
fn a_horizontal_distance_goes_the_short_way_across_the_antimeridian() {
    // A degree of latitude, and of longitude at 60 degrees: half as far.
    let d = horizontal_distance_m([0.0, 10.0, 0.0], [1.0, 10.0, 500.0]);
    assert!((d - 111_320.0).abs() < 1e-6, "{d}");
    let d = horizontal_distance_m([60.0, 10.0, 0.0], [60.0, 11.0, 0.0]);
    assert!((d - 55_660.0).abs() < 1.0, "{d}");
    // 179.9999 E to 179.9999 W: 22 m at the equator, not the world round.
    let d = horizontal_distance_m([0.0, 179.9999, 0.0], [0.0, -179.9999, 0.0]);
    assert!((d - 22.264).abs() < 0.01, "{d}");
}
