//! The solver judged against the simulator's truth: stage 1 on a held-out flight, stage 2's
//! scale factors, the corrected tensor against the true one, and the refusals.

use gradcal::coefficients::CoefficientFile;
use gradcal::coefficients::apply::Corrector;
use gradcal::coefficients::apply::Temperatures;
use gradcal::geometry::Component;
use gradcal::log::Log;
use gradcal::progress::{Cancel, Silent};
use gradcal::sim::{self, Kind, Truth};
use gradcal::solve::ground::ScaleSource;
use gradcal::solve::{self, SolveError, Warning, ground, stage1};

fn simulated(
    kind: Kind,
    seed: u64,
    trajectory_seed: u64,
    tweak: impl FnOnce(&mut sim::Settings),
) -> (Log, Truth) {
    let mut s = sim::Settings::new(kind, seed);
    s.trajectory_seed = trajectory_seed;
    // What these tests check does not depend on temperature (tests/temperature.rs).
    s.real = sim::RealWorld::without_temperature();
    tweak(&mut s);
    sim::simulate(&s)
}

fn stage1_of(flight: &Log, settings: &stage1::Settings) -> stage1::Stage1 {
    stage1::solve(flight, settings, &Silent, &Cancel::default()).expect("stage 1 solves")
}

/// RMS per component of the corrected flight at altitude (the true gradient there is ~0).
fn flight_residual_rms(coefficients: &CoefficientFile, flight: &Log) -> [f64; 6] {
    let corrector = Corrector::new(coefficients).unwrap();
    let alt = flight
        .position
        .as_ref()
        .expect("simulated flights have position");
    let top = alt.iter().map(|p| p[2]).fold(f64::MIN, f64::max);
    let keep = |i: usize| alt[i][2] > top - 50.0;
    let c = corrector.correct(flight, Temperatures::OfLog, Some(&keep));
    assert!(
        c.g.len() > 10_000,
        "held-out flight has {} samples at altitude",
        c.g.len()
    );
    let mut s = [0.0; 6];
    for g in &c.g {
        for i in 0..6 {
            s[i] += g[i] * g[i];
        }
    }
    s.map(|v| (v / c.g.len() as f64).sqrt())
}

/// RMS error per component of `coefficients` applied to a ground log, against the tensor a
/// perfect cross would measure there.
fn ground_error_rms(coefficients: &CoefficientFile, ground: &Log, truth: &Truth) -> [f64; 6] {
    let v = gradcal::sim::validate::validate(coefficients, ground, truth, None).expect("validates");
    std::array::from_fn(|i| v.components[i].rms_nt_m)
}

fn with_scales(mut c: CoefficientFile, p: &[f64; 6]) -> CoefficientFile {
    for comp in Component::ALL {
        c.components.get_mut(comp).scale = p[comp.index()];
    }
    c
}

/// An instrument without the real-world effects, rotated on a jig with its attitude left out:
/// the invariant fit alone, as the paper has it.
fn invariant_only(s: &mut sim::Settings) {
    s.real = sim::RealWorld::none();
    s.real.thermal.logged = false;
}

fn without_attitude(mut log: Log) -> Log {
    log.attitude_deg = None;
    log
}

fn p_errors_percent(p: &[f64; 6], truth: &Truth) -> [f64; 6] {
    Component::ALL.map(|c| 100.0 * (p[c.index()] / truth.p_of(c) - 1.0))
}

#[test]
fn stage1_reaches_the_noise_floor_on_a_held_out_flight() {
    let (flight, truth) = simulated(Kind::Flight, 1, 1, |_| {});
    let (held_out, _) = simulated(Kind::Flight, 1, 1001, |_| {});
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    let rms = flight_residual_rms(&s1.coefficients, &held_out);
    let floor = truth.noise_floor_nt_m;
    for c in Component::ALL {
        let r = rms[c.index()];
        println!(
            "{}: held-out {r:.3} nT/m = {:.3} x floor",
            c.name(),
            r / floor
        );
        assert!(r <= 1.1 * floor, "{}: {r} nT/m > 1.1 x {floor}", c.name());
    }
    // The report's own figures agree with the formula on the fitted flight.
    for f in &s1.report.components {
        assert!(f.rms_after_nt_m <= 1.05 * floor, "{f:?}");
        assert!(f.improvement_ratio > 1000.0, "{f:?}");
        assert!(f.condition_number < 1e3, "{f:?}");
    }
}

#[test]
fn without_position_the_climb_and_descent_are_found_and_left_out() {
    let (mut flight, truth) = simulated(Kind::Flight, 1, 1, |_| {});
    let (held_out, _) = simulated(Kind::Flight, 1, 1001, |_| {});
    flight.position = None;
    let plain = stage1::Settings {
        outlier_factor: 0.0,
        ..stage1::Settings::default()
    };
    let polluted = flight_residual_rms(&stage1_of(&flight, &plain).coefficients, &held_out);
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    let cleaned = flight_residual_rms(&s1.coefficients, &held_out);
    println!(
        "all samples {polluted:?}\nwith outlier blocks left out {cleaned:?} ({} s)",
        s1.report.excluded_s
    );
    assert!(s1.report.excluded_s > 0.0);
    assert!(
        s1.report
            .warnings
            .iter()
            .any(|w| matches!(w, Warning::LeftOut { .. })),
        "{:?}",
        s1.report.warnings
    );
    let floor = truth.noise_floor_nt_m;
    assert!(cleaned.iter().all(|&r| r <= 1.1 * floor), "{cleaned:?}");
}

#[test]
fn dynamics_matter_the_fit_without_derivative_terms_is_clearly_worse() {
    let (flight, truth) = simulated(Kind::Flight, 1, 1, |_| {});
    let (held_out, _) = simulated(Kind::Flight, 1, 1001, |_| {});
    let static_only = stage1::Settings {
        max_order: 0,
        // Refused by default: the residual stays far above the noise.
        max_residual_over_noise: f64::INFINITY,
        ..stage1::Settings::default()
    };
    let rms = flight_residual_rms(&stage1_of(&flight, &static_only).coefficients, &held_out);
    let floor = truth.noise_floor_nt_m;
    for c in Component::ALL {
        println!("{}: static only {:.2} nT/m", c.name(), rms[c.index()]);
    }
    // Every fluxgate pair has a delay mismatch, so every component suffers without derivatives.
    assert!(rms.iter().all(|&r| r > 3.0 * floor), "{rms:?}");
    assert!(rms.iter().any(|&r| r > 10.0 * floor), "{rms:?}");
}

#[test]
fn the_derivative_order_is_chosen_from_the_data() {
    // No delays: derivative terms explain nothing, the held-out choice stays at order 0.
    let (flight, _) = simulated(Kind::Flight, 2, 2, |s| s.max_delay_s = 0.0);
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    assert!(
        s1.report.components.iter().all(|f| f.order == 0),
        "{:#?}",
        s1.report.components
    );
    // With delays every component takes at least first order.
    let (flight, _) = simulated(Kind::Flight, 2, 2, |_| {});
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    assert!(
        s1.report.components.iter().all(|f| f.order >= 1),
        "{:#?}",
        s1.report.components
    );
}

fn stage2_of(seed: u64, tweak_ground: impl FnOnce(&mut sim::Settings)) -> (ground::Fitted, Truth) {
    let (flight, _) = simulated(Kind::Flight, seed, seed, |_| {});
    let (ground, truth) = simulated(Kind::Ground, seed, seed, tweak_ground);
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    let s2 = ground::measure(
        &ground,
        &s1.coefficients,
        Temperatures::OfLog,
        &ground::Settings::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("stage 2 solves");
    (s2, truth)
}

#[test]
fn stage2_recovers_every_scale_within_0_3_percent() {
    // Ground logs carry the operator's total-field reading at the rotation point (0.2 nT error)
    // and the AHRS: the scales are absolute, from the reference fluxgates fitted against it.
    for seed in 1..=5 {
        let (s2, truth) = stage2_of(seed, |_| {});
        assert_eq!(s2.report.scale_source, ScaleSource::Ahrs);
        let err = p_errors_percent(&s2.p, &truth);
        println!("seed {seed}: p errors % {err:?}");
        assert!(err.iter().all(|e| e.abs() <= 0.3), "seed {seed}: {err:?}");
        // The stated uncertainty covers the error.
        for (s, e) in s2.report.scales.iter().zip(err) {
            assert!(
                e.abs() / 100.0 <= 3.0 * s.sigma / s.p,
                "seed {seed}: {s:?} error {e} %"
            );
        }
        // The invariant cross-check may be impossible with the operator's hands moving the
        // centre (it says so); nothing else is worth a warning here.
        let other: Vec<&Warning> = s2
            .report
            .warnings
            .iter()
            .filter(|w| !matches!(w, Warning::NoInvariantCheck { .. }))
            .collect();
        assert!(other.is_empty(), "{other:?}");
    }
}

#[test]
fn a_ground_log_far_longer_than_a_rotation_is_thinned_said_and_still_right() {
    // 27 minutes at 40 Hz: just over the samples the ground fits take, so one in two.
    let max = ground::samples::MAX_SAMPLES as f64;
    let (s2, truth) = stage2_of(2, |s| s.duration_s = (max + 4_000.0) / s.rate_hz);
    let said: Vec<&Warning> = s2
        .report
        .warnings
        .iter()
        .filter(|w| matches!(w, Warning::Thinned { stride: 2, .. }))
        .collect();
    assert_eq!(said.len(), 1, "{:?}", s2.report.warnings);
    assert!(s2.samples.g_mid.len() <= ground::samples::MAX_SAMPLES);
    assert!(s2.samples.g_mid.len() > ground::samples::MAX_SAMPLES / 2);
    let err = p_errors_percent(&s2.p, &truth);
    for (s, e) in s2.report.scales.iter().zip(err) {
        assert!(e.abs() / 100.0 <= 3.0 * s.sigma / s.p, "{s:?} error {e} %");
    }
}

#[test]
fn invariant_only_scales_are_right_up_to_a_common_factor() {
    // Without a total field or attitude, stage 2 is the paper's (plus the curl-free residual):
    // C_T cannot see a common scale, and the finite-difference error of the 10 cm cross near
    // strong sources makes C_T of even a perfect instrument vary with orientation (docs/ACCURACY.md,
    // "Measured figures").
    for seed in 1..=5 {
        let (flight, _) = simulated(Kind::Flight, seed, seed, invariant_only);
        let (ground, truth) = simulated(Kind::Ground, seed, seed, |s| {
            invariant_only(s);
            s.site_field_error_nt = None;
        });
        let s1 = stage1_of(&flight, &stage1::Settings::default());
        let s2 = ground::measure(
            &without_attitude(ground),
            &s1.coefficients,
            Temperatures::OfLog,
            &ground::Settings::default(),
            &Silent,
            &Cancel::default(),
        )
        .expect("stage 2 solves");
        assert_eq!(s2.report.scale_source, ScaleSource::Invariant);
        assert!(
            s2.report
                .warnings
                .iter()
                .any(|w| matches!(w, Warning::NoTotalField { .. }))
        );
        let err = p_errors_percent(&s2.p, &truth);
        let common = err.iter().sum::<f64>() / 6.0;
        let relative = err.map(|e| e - common);
        println!("seed {seed}: p errors % {err:.3?}, common {common:+.3} %");
        assert!(err.iter().all(|e| e.abs() <= 0.6), "seed {seed}: {err:?}");
        // Six offsets fitted beside the six scales leave the relative part within 0.5 %.
        assert!(
            relative.iter().all(|e| e.abs() <= 0.5),
            "seed {seed}: {relative:?}"
        );
        for (s, e) in s2.report.scales.iter().zip(err) {
            assert!(
                e.abs() / 100.0 <= 3.0 * s.sigma / s.p,
                "seed {seed}: {s:?} {e} %"
            );
        }
        assert!(s2.report.ct_spread_after_nt_m < s2.report.ct_spread_before_nt_m);
    }
}

#[test]
fn without_the_curl_free_residual_p_zx_and_p_xz_drift_apart() {
    let (flight, _) = simulated(Kind::Flight, 3, 3, invariant_only);
    let (ground, truth) = simulated(Kind::Ground, 3, 3, |s| {
        invariant_only(s);
        s.site_field_error_nt = None;
    });
    let ground = without_attitude(ground);
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    let literal = ground::Settings {
        curl_weight: 0.0,
        max_p_uncertainty: 1.0,
        ..ground::Settings::default()
    };
    let fit = |settings: &ground::Settings| {
        ground::measure(
            &ground,
            &s1.coefficients,
            Temperatures::OfLog,
            settings,
            &Silent,
            &Cancel::default(),
        )
        .map(|s2| p_errors_percent(&s2.p, &truth))
    };
    let (zx, xz) = (Component::Gzx.index(), Component::Gxz.index());
    // The literal fit: C_T sees only p_zx^2 + p_xz^2, so with the offsets free beside them the
    // two drift apart or away altogether (the fit then refuses).
    match fit(&literal) {
        Ok(literal_err) => {
            println!("literal {literal_err:?}");
            assert!(
                literal_err[zx].abs().max(literal_err[xz].abs()) > 1.0,
                "{literal_err:?}"
            );
        }
        Err(e) => {
            let e = gradcal::error::chain(&e);
            println!("literal: {e}");
            assert!(e.contains("sensible scales"), "{e}");
        }
    }
    let fixed_err = fit(&ground::Settings::default()).expect("with the curl-free residual");
    println!("with curl {fixed_err:?}");
    assert!(
        fixed_err[zx].abs().max(fixed_err[xz].abs()) < 0.3,
        "{fixed_err:?}"
    );
}

#[test]
fn corrected_ground_tensor_matches_the_truth_on_a_held_out_rotation() {
    let (flight, truth) = simulated(Kind::Flight, 1, 1, |_| {});
    let (ground, _) = simulated(Kind::Ground, 1, 1, |_| {});
    // Same site, another rotation by the operator, as the survey would see it.
    let (held_out, held_truth) = simulated(Kind::Ground, 1, 77, |s| s.survey_conditions = true);
    let cal = solve::calibrate(
        &flight,
        &ground,
        &solve::Settings::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("calibrates");
    let floor = truth.noise_floor_nt_m;
    let raw = ground_error_rms(
        &with_scales(cal.coefficients.clone(), &[1.0; 6]),
        &held_out,
        &held_truth,
    );
    let err = ground_error_rms(&cal.coefficients, &held_out, &held_truth);
    for c in Component::ALL {
        println!(
            "{}: stage 1 only {:.3}, both stages {:.3} nT/m ({:.2} x floor)",
            c.name(),
            raw[c.index()],
            err[c.index()],
            err[c.index()] / floor
        );
    }
    assert!(err.iter().all(|&e| e < 2.5 * floor), "{err:?}");
    assert!(
        err.iter().sum::<f64>() < raw.iter().sum::<f64>(),
        "stage 2 must help: {err:?} vs {raw:?}"
    );
}

fn unsolvable(r: Result<impl std::fmt::Debug, SolveError>) -> String {
    match r {
        Err(SolveError::Unsolvable(why)) => why,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn a_straight_and_level_flight_is_refused_with_a_reason() {
    let (flight, _) = simulated(Kind::Flight, 1, 1, |s| s.motion_scale = 0.0);
    let why = unsolvable(
        stage1::solve(
            &flight,
            &stage1::Settings::default(),
            &Silent,
            &Cancel::default(),
        )
        .map(|_| ()),
    );
    assert!(why.contains("does not excite"), "{why}");
}

#[test]
fn ground_data_that_cannot_fix_the_scales_is_refused_with_a_reason() {
    let (flight, _) = simulated(Kind::Flight, 1, 1, |_| {});
    let s1 = stage1_of(&flight, &stage1::Settings::default());
    let measure = |ground: &Log| {
        ground::measure(
            ground,
            &s1.coefficients,
            Temperatures::OfLog,
            &ground::Settings::default(),
            &Silent,
            &Cancel::default(),
        )
        .map(|_| ())
    };
    let try2 = |ground: &Log| unsolvable(measure(ground));
    let (still, _) = simulated(Kind::Ground, 1, 1, |s| s.motion_scale = 0.0);
    let why = try2(&still);
    assert!(why.contains("too little rotation"), "{why}");
    let (short, _) = simulated(Kind::Ground, 1, 1, |s| s.duration_s = 5.0);
    let why = try2(&short);
    assert!(why.contains("too few ground samples"), "{why}");
    // The flight given as the ground log is said for what it is, before the gates below would
    // advise a magnet.
    let why = try2(&flight);
    assert!(why.contains("looks like a flight log"), "{why}");
    // Without positions, a flight at altitude rotated all round is a near-uniform field.
    let mut unplaced = flight.clone();
    unplaced.position = None;
    let why = try2(&unplaced);
    assert!(why.contains("too uniform"), "{why}");
    // A rotation whose GNSS fixes jitter by metres (a "speed" past a flight's threshold) still
    // stands at one point: it is measured, not refused as a flight.
    let (mut jittery, _) = simulated(Kind::Ground, 1, 1, |_| {});
    let metres = 1.0 / 111_320.0;
    for (i, p) in jittery.position.as_mut().unwrap().iter_mut().enumerate() {
        let k = i as f64;
        p[0] += 8.0 * metres * (k * 12.9898).sin();
        p[1] += 8.0 * metres * (k * 78.233).cos();
    }
    assert!(stage1::ground_speed_m_s(&jittery).unwrap() > stage1::MIN_FLIGHT_SPEED_M_S);
    measure(&jittery).expect("a jittery GNSS on the ground is no flight");
    // The same standing on the antimeridian, its fixes either side of it.
    let positions = jittery.position.as_ref().unwrap();
    let lon0 = positions.iter().map(|p| p[1]).sum::<f64>() / positions.len() as f64;
    let mut sides = [0, 0];
    for p in jittery.position.as_mut().unwrap() {
        let lon = 180.0 + (p[1] - lon0);
        p[1] = if lon > 180.0 { lon - 360.0 } else { lon };
        sides[usize::from(p[1] < 0.0)] += 1;
    }
    assert!(sides[0] > 100 && sides[1] > 100, "{sides:?}");
    assert!(stage1::ground_speed_m_s(&jittery).unwrap() > stage1::MIN_FLIGHT_SPEED_M_S);
    measure(&jittery).expect("standing across the antimeridian is no flight");
}

/// Progress as the app's bar sees it: (phase, total, done) after every report.
#[derive(Default)]
struct Recorded(std::sync::Mutex<Vec<(String, u64, u64)>>);

impl gradcal::progress::Progress for Recorded {
    fn phase(&self, name: &str, total: u64) {
        self.0.lock().unwrap().push((name.to_string(), total, 0));
    }
    fn advance(&self, done: u64) {
        let mut v = self.0.lock().unwrap();
        let (name, total) = v.last().map(|l| (l.0.clone(), l.1)).unwrap_or_default();
        v.push((name, total, done));
    }
    fn step(&self, name: &str, total: u64, done: u64) {
        self.0.lock().unwrap().push((name.to_string(), total, done));
    }
}

#[test]
fn stage_2_progress_moves_with_the_work_and_ends_full_only_when_it_is_done() {
    let (flight, _) = simulated(Kind::Flight, 1, 1, |_| {});
    let (ground, _) = simulated(Kind::Ground, 1, 1, |_| {});
    let progress = Recorded::default();
    solve::calibrate(
        &flight,
        &ground,
        &Default::default(),
        &progress,
        &Cancel::default(),
    )
    .expect("calibrates");
    let events = progress.0.into_inner().unwrap();
    let stage2: Vec<_> = events
        .iter()
        .filter(|(name, _, _)| name.starts_with("stage 2"))
        .collect();
    // Every step has its words and the bar never goes back within stage 2; it is full once,
    // at the end (after the ground model), and each step's name says what is being done.
    let fractions: Vec<f64> = stage2
        .iter()
        .map(|(_, t, d)| *d as f64 / *t as f64)
        .collect();
    assert!(fractions.windows(2).all(|w| w[1] >= w[0]), "{stage2:?}");
    assert_eq!(
        fractions.iter().filter(|f| **f >= 1.0).count(),
        1,
        "{stage2:?}"
    );
    assert_eq!(*fractions.last().unwrap(), 1.0);
    let steps: std::collections::BTreeSet<&str> =
        stage2.iter().map(|(name, _, _)| name.as_str()).collect();
    assert_eq!(steps.len(), ground::STEPS as usize, "{steps:?}");
    assert!(steps.iter().any(|s| s.contains("cannot be measured")));
}

#[test]
fn a_ground_log_is_one_that_stands_still_not_one_at_a_constant_altitude() {
    // A flight held level at 1,200 m was asked "is it a ground log?".
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let said = |log: &Log| {
        stage1::select(log, &stage1::Selection::Auto)
            .unwrap()
            .warnings
            .iter()
            .any(|w| matches!(w, Warning::NotAFlight { .. }))
    };
    let ground = gradcal::log::import(&root.join("fixtures/ground.mcap")).unwrap();
    assert!(ground.position.is_some());
    assert!(said(&ground));
    assert!(stage1::ground_speed_m_s(&ground).unwrap() < 1.0);
    let mut level = gradcal::log::import(&root.join("fixtures/flight.mcap")).unwrap();
    assert!(!said(&level));
    for p in level.position.as_mut().unwrap() {
        p[2] = 1200.0;
    }
    assert!(!said(&level), "a level flight is a flight");
    assert!(stage1::ground_speed_m_s(&level).unwrap() > 20.0);
}

#[test]
fn a_flight_logged_at_altitude_only_is_taken_whole_not_its_top_tenth() {
    // 1185-1215 m all through (an independent simulator's flight): the top tenth was its top 3
    // m, a fifth of the samples.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut level = gradcal::log::import(&root.join("fixtures/flight.mcap")).unwrap();
    let n = level.position.as_ref().unwrap().len();
    for (i, p) in level.position.as_mut().unwrap().iter_mut().enumerate() {
        p[2] = 1185.0 + 30.0 * i as f64 / (n - 1) as f64;
    }
    let s = stage1::select(&level, &stage1::Selection::Auto).unwrap();
    assert!(s.mask.iter().all(|&u| u), "{}", s.description);
    assert_eq!(
        s.description,
        "altitude >= 1165 m (automatic: within 50 m of the top of 1185-1215 m)"
    );
    // A climb to altitude keeps the top tenth (the fixture: 250-1250 m).
    let climb = gradcal::log::import(&root.join("fixtures/flight.mcap")).unwrap();
    let s = stage1::select(&climb, &stage1::Selection::Auto).unwrap();
    assert!(
        s.description.contains("the top tenth of 250-1250 m"),
        "{}",
        s.description
    );
}

#[test]
fn a_time_range_is_said_to_the_millisecond_and_one_that_ends_before_it_begins_is_refused() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let flight = gradcal::log::import(&root.join("fixtures/flight.mcap")).unwrap();
    let t0 = flight.t_s[0];
    // An offset from the log's start is a sum: said as typed, not as 1001.0000000000001.
    let picked = stage1::select(
        &flight,
        &stage1::Selection::TimeRange(t0 + 0.1 + 0.2, t0 + 60.0),
    )
    .unwrap();
    let said = |t: f64| {
        let s = format!("{t:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    };
    assert_eq!(
        picked.description,
        format!("log time {} s to {} s", said(t0 + 0.3), said(t0 + 60.0))
    );
    assert!(
        !picked.description.contains("0000"),
        "{}",
        picked.description
    );
    assert!(picked.mask.iter().any(|&u| u));
    let refused = stage1::select(&flight, &stage1::Selection::TimeRange(t0 + 60.0, t0 + 10.0))
        .expect_err("a range that ends before it begins selects nothing: refused");
    assert!(
        refused.to_string().contains("ends (log time")
            && refused.to_string().contains("before it begins"),
        "{refused}"
    );
}
