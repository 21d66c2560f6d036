//! Unit tests of `coverage`.

use super::*;

#[test]
fn a_burst_without_attitude_does_not_change_the_maps() {
    let mut c = Coverage::new();
    let b = [[20_000.0, 3_000.0, 45_000.0]; 4];
    for yaw in (0..360).step_by(30) {
        c.add(Some([0.0, 0.0, yaw as f64]), &b, None);
    }
    let (before, maps) = (c.fractions(), c.grid(Axis::Z, MAP_ROWS, MAP_COLS));
    for _ in 0..50 {
        c.add(None, &b, None);
    }
    assert!(c.from_attitude());
    assert_eq!(c.fractions(), before);
    assert_eq!(c.grid(Axis::Z, MAP_ROWS, MAP_COLS), maps);
    // Without any attitude the field's direction is the map.
    let mut f = Coverage::new();
    f.add(None, &b, None);
    assert!(!f.from_attitude());
    assert!(f.fractions()[0] > 0.0);
}

#[test]
fn the_maps_mark_what_the_guide_asks_for() {
    let (rows, cols) = (MAP_ROWS, MAP_COLS);
    // Every direction of the x axis counts; the z axis is not asked to point up.
    assert!(Coverage::asked(Axis::X, rows, cols).iter().all(|&a| a));
    let z = Coverage::asked(Axis::Z, rows, cols);
    let row = |r: usize| &z[r * cols..(r + 1) * cols];
    assert!(row(0).iter().all(|&a| !a), "straight up is not needed");
    assert!(row(rows - 1).iter().all(|&a| a), "straight down is");
    assert!(row(rows / 2).iter().all(|&a| a), "level is");
    // The hint never names a direction the map leaves blank.
    let mut c = Coverage::new();
    let b = [[20_000.0, 0.0, 45_000.0]; 4];
    for yaw in (0..360).step_by(10) {
        c.add(Some([90.0, 0.0, yaw as f64]), &b, None);
    }
    if let Verdict::NotYet(hint) = c.verdict() {
        assert!(!hint.contains("z axis points up"), "{hint}");
    }
}

#[test]
fn a_still_instrument_is_not_enough_and_is_told_where_to_turn() {
    let mut c = Coverage::new();
    for _ in 0..100 {
        c.add(Some([0.0, 0.0, 0.0]), &[[1.0; 3]; 4], None);
    }
    assert!(c.fractions()[0] <= 0.02);
    match c.verdict() {
        Verdict::NotYet(hint) => assert!(hint.contains("axis points"), "{hint}"),
        Verdict::Enough => panic!("a still instrument is not enough"),
    }
}

#[test]
fn the_simulated_ground_rotation_becomes_enough() {
    let (log, _) = crate::sim::simulate(&crate::sim::Settings::new(crate::sim::Kind::Ground, 2));
    let att = log.attitude_deg.as_ref().unwrap();
    let mut c = Coverage::new();
    let mut enough_at = None;
    for (k, b) in log.b_nt.iter().enumerate() {
        c.add(att[k], b, None);
        if enough_at.is_none() && c.verdict() == Verdict::Enough {
            enough_at = Some(k);
        }
    }
    let k = enough_at.expect("the full rotation covers the sphere");
    assert!(k > 400 && k < log.b_nt.len(), "enough after {k} samples");
    let map = c.map(Axis::Z, 8, 32);
    assert_eq!(map.len(), 8);
    assert!(map.iter().all(|row| row.len() == 32));
}

#[test]
fn the_prediction_matches_stage_2_and_reaches_enough_with_coefficients() {
    use crate::progress::{Cancel, Silent};
    use crate::sim::{Kind, Settings, simulate};
    // An ideal instrument turned about its centre: what the orientations alone allow (one
    // without head temperature sensors: stage 1 then fits no temperature terms).
    let ideal = |kind| {
        let mut real = crate::sim::RealWorld::none();
        real.thermal.logged = false;
        Settings {
            real,
            ..Settings::new(kind, 1)
        }
    };
    let (flight, _) = simulate(&ideal(Kind::Flight));
    let (ground, _) = simulate(&ideal(Kind::Ground));
    let s1 = crate::solve::stage1::solve(&flight, &Default::default(), &Silent, &Cancel::default())
        .unwrap();
    let settings = crate::solve::ground::Settings::default();
    let s2 = crate::solve::ground::measure(
        &ground,
        &s1.coefficients,
        crate::coefficients::apply::Temperatures::OfLog,
        &settings,
        &Silent,
        &Cancel::default(),
    )
    .unwrap();
    let fit = s2.invariant.as_ref().expect("the invariant fit");
    let actual = (0..6).map(|i| fit.sigma(i) / fit.q[i]).fold(0.0, f64::max);
    let corrector = crate::coefficients::apply::Corrector::new(&s1.coefficients).unwrap();
    let att = ground.attitude_deg.as_ref().unwrap();
    let mut c = Coverage::new();
    let n = ground.b_nt.len();
    for (k, (a, b)) in att.iter().zip(&ground.b_nt).enumerate().take(n - 3).skip(3) {
        c.add(
            *a,
            b,
            Some(corrector.unscaled_components(
                &ground.b_nt,
                k,
                ground.temperature.as_ref().map(|t| &t.at_sample[k]),
            )),
        );
    }
    let predicted = c.predicted_sigma().unwrap();
    assert!(
        predicted / actual > 0.5 && predicted / actual < 2.0,
        "{predicted} vs {actual}"
    );
    assert_eq!(c.verdict(), Verdict::Enough, "progress {}", c.progress());
}

#[test]
fn direction_words_read_naturally() {
    assert_eq!(direction_words(&Vector3::new(1.0, 0.0, 0.0)), "north");
    assert_eq!(
        direction_words(&Vector3::new(0.6, -0.6, -0.5)),
        "north-west and up"
    );
    assert_eq!(direction_words(&Vector3::new(0.0, 0.0, 1.0)), "down");
}
