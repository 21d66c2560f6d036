//! The solver on instruments that do what real ones do and the solver does not model (the
//! simulator's real-world effects, all on: offsets that move between flight and ground and
//! drift, a noisy and late AHRS with invalid samples, a wandering rotation centre, baselines off
//! the info message's, the bird's own field in flight). Judged against the simulator's truth:
//! every exported sigma must cover its coefficient's error, and the corrected tensor at a
//! held-out site (as the survey sees it: in the bird, at the flight's offsets) must stay near
//! the noise floor. docs/ACCURACY.md's accuracy table (`tools/accuracy.py`) runs the same through the
//! binary, effect by effect.

use gradcal::progress::{Cancel, Silent};
use gradcal::sim::{self, Kind, Truth, validate};
use gradcal::solve::{self, Calibration};

#[path = "support/truth.rs"]
mod support_truth;
use support_truth::errors;

/// The simulator's instrument with every effect but temperature's (tests/temperature.rs has
/// those): what this file checks does not depend on it.
fn settings(kind: Kind, seed: u64) -> sim::Settings {
    sim::Settings {
        real: sim::RealWorld::without_temperature(),
        ..sim::Settings::new(kind, seed)
    }
}

/// Flight, ground rotation and their truths for instrument `seed`, with `tweak` applied to both.
fn calibrate(seed: u64, tweak: impl Fn(&mut sim::Settings)) -> (Calibration, Truth, Truth) {
    calibrate_with(seed, &tweak, &tweak)
}

/// The same with the flight's and the ground's settings tweaked apart.
fn calibrate_with(
    seed: u64,
    flight: impl Fn(&mut sim::Settings),
    ground: impl Fn(&mut sim::Settings),
) -> (Calibration, Truth, Truth) {
    let mut f = settings(Kind::Flight, seed);
    f.duration_s = 600.0;
    flight(&mut f);
    let mut g = settings(Kind::Ground, seed);
    ground(&mut g);
    let (flight, flight_truth) = sim::simulate(&f);
    let (ground, ground_truth) = sim::simulate(&g);
    let cal = solve::calibrate(
        &flight,
        &ground,
        &solve::Settings::default(),
        &Silent,
        &Cancel::default(),
    )
    .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
    (cal, flight_truth, ground_truth)
}

#[test]
fn exported_sigmas_cover_the_truth_on_thirty_instruments() {
    let seeds: Vec<u64> = (1..=30).collect();
    let results: Vec<Vec<(f64, f64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .chunks(15)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&seed| {
                            let (cal, ft, gt) = calibrate(seed, |_| {});
                            assert_eq!(cal.quality.frame_source.name(), "AHRS", "seed {seed}");
                            errors(&cal, &ft, &gt)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a worker does not panic"))
            .collect()
    });
    let all: Vec<(f64, f64)> = results.into_iter().flatten().collect();
    let inside = all.iter().filter(|(e, s)| e.abs() <= 3.0 * s).count();
    let share = inside as f64 / all.len() as f64;
    let rms_z = (all.iter().map(|(e, s)| (e / s).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
    println!(
        "{inside} of {} coefficients within 3 sigma ({:.1} %), rms error / sigma {rms_z:.2}",
        all.len(),
        100.0 * share
    );
    assert!(share >= 0.95, "{:.1} % within 3 sigma", 100.0 * share);
    // Honest, not hugely pessimistic either: the gate on p must mean something.
    assert!(
        rms_z > 0.4,
        "sigmas are too large: rms error / sigma {rms_z:.2}"
    );
}

/// Each component of instrument `seed`'s held-out site (other buried sources, another
/// rotation, as the survey sees it) corrected by `cal`, its error over the floor.
fn site_ratios(cal: &Calibration, seed: u64) -> Vec<f64> {
    let mut site = settings(Kind::Ground, seed);
    site.site = 100 + seed;
    site.trajectory_seed = 200 + seed;
    site.survey_conditions = true;
    let (held_out, truth) = sim::simulate(&site);
    let v = validate::validate(&cal.coefficients, &held_out, &truth, None).unwrap();
    v.components.iter().map(|c| c.ratio_to_floor).collect()
}

#[test]
fn a_held_out_site_is_near_the_floor_with_and_without_the_total_field() {
    for seed in [2u64, 5] {
        for with_field in [true, false] {
            let (cal, _, _) = calibrate(seed, |s| {
                if !with_field {
                    s.site_field_error_nt = None;
                }
            });
            let ratios = site_ratios(&cal, seed);
            println!("seed {seed}, total field {with_field}: {ratios:.2?}");
            let limit = if with_field { 1.25 } else { 1.5 };
            assert!(
                ratios.iter().all(|&r| r <= limit),
                "seed {seed}, total field {with_field}: {ratios:?}"
            );
        }
    }
}

#[test]
fn offsets_that_moved_since_the_flight_are_fitted_and_reported() {
    // 2 nT per axis is what a real instrument's offsets move between 1,000 m and the ground.
    let (cal, ft, gt) = calibrate(7, |s| s.real.ground_offset_change_nt = 2.0);
    let truth = gt.offset_change_since(&ft);
    for (o, t) in cal.quality.offset_change.iter().zip(truth) {
        println!(
            "{}: {:+.2} +- {:.2} nT/m, truth {t:+.2}",
            o.component, o.nt_m, o.sigma
        );
        assert!((o.nt_m - t).abs() <= 3.0 * o.sigma + 0.2, "{o:?} vs {t}");
    }
    assert!(
        truth.iter().any(|t| t.abs() > 10.0),
        "the change is large: {truth:?}"
    );
    let q = cal.coefficients.quality.as_ref().unwrap();
    assert_eq!(q["offset_change"].as_array().unwrap().len(), 6);
    assert_eq!(q["frame_source"], "AHRS");
}

#[test]
fn a_calibration_flight_of_small_swings_leaves_the_directions_it_misses_to_the_ground() {
    // Swings of a third of the usual: what little the flight turns the field through, the
    // joint fit takes from the ground rotation, which sees every direction (issue 18: a flight
    // alone traded the body z field's leakage against the offset, 2.1-2.2x the floor at a
    // held-out site). docs/ACCURACY.md's row "... with the flight's swings a third" has 30.
    for seed in [2u64, 7] {
        let (cal, ft, gt) = calibrate_with(seed, |f| f.motion_scale = 0.3, |_| {});
        let ratios = site_ratios(&cal, seed);
        println!("seed {seed}: site {ratios:.2?} of the floor");
        assert!(ratios.iter().all(|&r| r <= 1.2), "seed {seed}: {ratios:?}");
        let all = errors(&cal, &ft, &gt);
        let inside = all.iter().filter(|(e, s)| e.abs() <= 3.0 * s).count();
        assert!(
            inside + 1 >= all.len(),
            "seed {seed}: {inside} of {} within 3 sigma",
            all.len()
        );
    }
}
