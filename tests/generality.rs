//! The whole pipeline on instruments and logs unlike the fixtures: no attitude on the ground (on
//! a jig), 20 Hz sampling, 5 ms delays with livelier swings, four times the noise, a noisier
//! AHRS, no total field. Each is judged at a held-out ground site (as the survey sees it)
//! against the true tensor.

use gradcal::progress::{Cancel, Silent};
use gradcal::sim::{self, Kind, validate};
use gradcal::solve;

/// The simulator's instrument with every effect but temperature's (tests/temperature.rs has
/// those): what this file checks does not depend on it.
fn settings(kind: Kind, seed: u64) -> sim::Settings {
    sim::Settings {
        real: sim::RealWorld::without_temperature(),
        ..sim::Settings::new(kind, seed)
    }
}

fn held_out_ratios(flight: sim::Settings, ground: sim::Settings, strip_attitude: bool) -> Vec<f64> {
    let (flight_log, _) = sim::simulate(&flight);
    let (mut ground_log, _) = sim::simulate(&ground);
    if strip_attitude {
        ground_log.attitude_deg = None;
    }
    let mut other = ground.clone();
    other.site = 500;
    other.trajectory_seed = 501;
    other.survey_conditions = true;
    let (held, truth) = sim::simulate(&other);
    let cal = solve::calibrate(
        &flight_log,
        &ground_log,
        &Default::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("calibrates");
    validate::validate(&cal.coefficients, &held, &truth, None)
        .unwrap()
        .components
        .iter()
        .map(|c| c.ratio_to_floor)
        .collect()
}

#[test]
fn the_pipeline_reaches_the_floor_on_unlike_instruments() {
    let flight = settings(Kind::Flight, 6);
    let ground = settings(Kind::Ground, 6);
    let mut cases: Vec<(&str, sim::Settings, sim::Settings, bool)> = vec![
        ("default", flight.clone(), ground.clone(), false),
        (
            "ground without attitude, on a jig",
            flight.clone(),
            sim::Settings {
                real: sim::RealWorld {
                    centre_motion_m: 0.0,
                    ..sim::RealWorld::without_temperature()
                },
                ..ground.clone()
            },
            true,
        ),
    ];
    let (mut f, mut g) = (flight.clone(), ground.clone());
    f.rate_hz = 20.0;
    g.rate_hz = 20.0;
    cases.push(("20 Hz", f, g, false));
    let (mut f, mut g) = (flight.clone(), ground.clone());
    f.max_delay_s = 0.005;
    g.max_delay_s = 0.005;
    f.motion_scale = 1.6;
    cases.push(("5 ms delays, livelier swings", f, g, false));
    let (mut f, mut g) = (flight.clone(), ground.clone());
    f.noise_nt = 0.2;
    g.noise_nt = 0.2;
    cases.push(("200 pT noise", f, g, false));
    let mut g = ground.clone();
    g.real.ahrs_noise_deg = 0.5;
    cases.push(("AHRS 0.5 deg", flight.clone(), g, false));
    let mut g = ground.clone();
    g.site_field_error_nt = None;
    cases.push(("no total field", flight.clone(), g, false));
    for (name, f, g, strip) in cases {
        let r = held_out_ratios(f, g, strip);
        println!("{name}: error / floor {r:.2?}");
        // Without the attitude the frame is the reference fluxgates' own.
        let limit = if strip { 2.5 } else { 1.3 };
        assert!(r.iter().all(|&x| x <= limit), "{name}: {r:?}");
    }
}
