//! The full-tensor ground stage against the true tensor at held-out ground sites (other buried
//! sources, another rotation, as the survey sees them: in the bird, at the flight's offsets),
//! side by side with the scale-only stage: with the AHRS (the default instruments, every
//! real-world effect on) and without it (the invariants alone, on a jig).

use gradcal::log::Log;
use gradcal::progress::{Cancel, Silent};
use gradcal::sim::{self, Kind, Truth, validate};
use gradcal::solve::{self, Calibration, Warning, ground};

/// The simulator's instrument with every effect but temperature's (tests/temperature.rs has
/// those): what this file checks does not depend on it.
fn settings(kind: Kind, seed: u64) -> sim::Settings {
    sim::Settings {
        real: sim::RealWorld::without_temperature(),
        ..sim::Settings::new(kind, seed)
    }
}

/// The default calibration of `flight` and `ground`.
fn calibrated(flight: &Log, ground: &Log) -> Calibration {
    solve::calibrate(
        flight,
        ground,
        &solve::Settings::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("calibrates")
}

/// A held-out site of instrument `base.seed` as the survey sees it.
fn held_out_site(base: &sim::Settings) -> (Log, Truth) {
    let mut other = base.clone();
    other.site = 100 + base.seed;
    other.trajectory_seed = 200 + base.seed;
    other.survey_conditions = true;
    sim::simulate(&other)
}

#[test]
fn full_tensor_stage_reaches_1_3x_the_floor_at_held_out_sites() {
    let mut table = String::new();
    for seed in 1..=4u64 {
        let (flight, _) = sim::simulate(&settings(Kind::Flight, seed));
        let (ground, _) = sim::simulate(&settings(Kind::Ground, seed));
        let (held_out, truth) = held_out_site(&settings(Kind::Ground, seed));
        let cal = calibrated(&flight, &ground);
        assert_eq!(
            cal.quality.ground_model,
            solve::ExportedModel::FullTensor,
            "{:?}",
            cal.quality.warnings
        );
        let full = validate::validate(&cal.coefficients, &held_out, &truth, None).unwrap();
        let scale = validate::validate(&cal.scale_only, &held_out, &truth, None).unwrap();
        let ratios = |v: &validate::Validation| {
            v.components
                .iter()
                .map(|c| c.ratio_to_floor)
                .collect::<Vec<_>>()
        };
        let (f, s) = (ratios(&full), ratios(&scale));
        table += &format!("seed {seed}: full-tensor {f:.2?}\n        scale-only  {s:.2?}\n");
        assert!(
            f.iter().all(|&r| r <= 1.3),
            "seed {seed}: full-tensor {f:?}"
        );
        assert_eq!(cal.quality.frame_source.name(), "AHRS");
        let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        assert!(
            worst(&s) > 1.3,
            "seed {seed}: the scale-only stage misses 1.3x somewhere: {s:?}"
        );
        assert!(worst(&f) < worst(&s), "seed {seed}: {f:?} vs {s:?}");
    }
    println!("{table}");
}

#[test]
fn without_attitude_the_invariants_give_the_mixing_in_the_reference_fluxgates_frame() {
    // Rotated on a jig (the centre stays put: the invariants cannot tell a wandering centre
    // from scale errors), offsets moved since the flight, no attitude recorded.
    for seed in [1u64, 3] {
        let jig = |kind| {
            let mut s = settings(kind, seed);
            s.real.centre_motion_m = 0.0;
            s
        };
        let (flight, _) = sim::simulate(&jig(Kind::Flight));
        let (mut ground, _) = sim::simulate(&jig(Kind::Ground));
        ground.attitude_deg = None;
        let (held_out, truth) = held_out_site(&jig(Kind::Ground));
        let cal = calibrated(&flight, &ground);
        assert_eq!(cal.quality.frame_source.name(), "reference fluxgates");
        assert!(
            cal.quality
                .warnings
                .iter()
                .any(|w| matches!(w, Warning::NoAttitude)),
            "{:?}",
            cal.quality.warnings
        );
        let v = validate::validate(&cal.coefficients, &held_out, &truth, None).unwrap();
        let r: Vec<f64> = v.components.iter().map(|c| c.ratio_to_floor).collect();
        println!(
            "seed {seed}, no attitude ({}): {r:.2?}",
            cal.quality.ground_model
        );
        // The frame of the reference fluxgates is a few tenths of a degree off the AHRS's.
        assert!(r.iter().all(|&x| x <= 2.5), "seed {seed}: {r:?}");
    }
}

#[test]
fn an_ahrs_mounted_turned_against_the_gradiometer_is_not_used() {
    // The attitude of a body turned 90 degrees about its z axis: the fit against it finds the
    // reference fluxgates far off the identity, so the frame falls back to theirs, with words.
    let (flight, _) = sim::simulate(&settings(Kind::Flight, 2));
    let mut g = settings(Kind::Ground, 2);
    g.real.centre_motion_m = 0.0;
    let (mut ground, _) = sim::simulate(&g);
    let mount =
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 90f64.to_radians());
    for a in ground.attitude_deg.as_mut().unwrap().iter_mut().flatten() {
        let [r, p, y] = a.map(f64::to_radians);
        let (r, p, y) = (gradcal::geometry::nav_from_body(r, p, y) * mount).euler_angles();
        *a = [r, p, y].map(f64::to_degrees);
    }
    let cal = calibrated(&flight, &ground);
    assert_eq!(cal.quality.frame_source.name(), "reference fluxgates");
    assert!(
        cal.quality
            .warnings
            .iter()
            .any(|w| matches!(w, Warning::AttitudeUnusable { why }
                if why.contains("AHRS's axes are not the gradiometer's"))),
        "{:?}",
        cal.quality.warnings
    );
}

#[test]
fn the_scale_only_model_can_still_be_chosen() {
    let (flight, _) = sim::simulate(&settings(Kind::Flight, 2));
    let (ground, _) = sim::simulate(&settings(Kind::Ground, 2));
    let mut settings = solve::Settings::default();
    settings.stage2.ground_model = ground::GroundModel::ScaleOnly;
    let cal = solve::calibrate(&flight, &ground, &settings, &Silent, &Cancel::default()).unwrap();
    assert_eq!(cal.quality.ground_model, solve::ExportedModel::ScaleOnly);
    assert!(cal.quality.full_tensor.is_none());
    assert_eq!(cal.coefficients.components, cal.scale_only.components);
    let q = cal.coefficients.quality.as_ref().unwrap();
    assert_eq!(q["ground_model"], "scale-only");
}
