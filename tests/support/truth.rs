//! The exported coefficients against the simulator's truth.
#![allow(dead_code)]

use gradcal::sim::Truth;
use gradcal::solve::Calibration;

/// (error, sigma) of every exported coefficient with a sigma: the 18 mixing terms and the six
/// offset changes.
pub fn errors(cal: &Calibration, flight: &Truth, ground: &Truth) -> Vec<(f64, f64)> {
    let f = cal
        .quality
        .full_tensor
        .as_ref()
        .expect("the full-tensor model");
    let mut out = Vec::new();
    for (key, m, sd) in [
        ("x", &f.mixing.x, &f.sigma.x),
        ("z", &f.mixing.z, &f.sigma.z),
    ] {
        for r in 0..3 {
            for c in 0..3 {
                out.push((m[r][c] - ground.mixing[key][r][c], sd[r][c]));
            }
        }
    }
    let truth = ground.offset_change_since(flight);
    for (o, t) in cal.quality.offset_change.iter().zip(truth) {
        out.push((o.nt_m - t, o.sigma));
    }
    out
}
