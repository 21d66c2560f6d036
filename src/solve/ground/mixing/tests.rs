//! Unit tests of `mixing`.

use super::*;

#[test]
fn a_rotation_that_shows_one_tensor_only_leaves_the_cross_terms_to_the_prior() {
    // One tensor seen from one orientation, with noise of 0.7 nT/m.
    let g: Vec<[f64; 6]> = (0..400)
        .map(|k| {
            let wiggle = |i: usize| 0.7 * ((k * 7 + i * 13) as f64 * 0.37).sin();
            let base = [120.0, -35.0, 60.0, 60.0, 22.0, -80.0];
            std::array::from_fn(|i| base[i] + wiggle(i))
        })
        .collect();
    let samples = GroundSamples {
        t_s: (0..g.len()).map(|k| k as f64 * 0.025).collect(),
        g_mid: g,
        noise_nt_m: 0.7,
        ..GroundSamples::default()
    };
    let f = from_invariants(&samples, &[1.0; 6], 1.0, 0.0).unwrap();
    let worst = f.worst_prior_ratio.unwrap();
    assert!(worst > crate::solve::ground::MAX_PRIOR_RATIO, "{worst}");
}

#[test]
fn folding_reproduces_the_mixing_through_the_formula() {
    use crate::coefficients::apply::Corrector;
    let (log, _) = crate::sim::simulate(&crate::sim::Settings {
        duration_s: 20.0,
        ..crate::sim::Settings::new(crate::sim::Kind::Ground, 5)
    });
    let stage1 = crate::solve::stage1::solve(
        &crate::sim::simulate(&crate::sim::Settings::new(crate::sim::Kind::Flight, 5)).0,
        &Default::default(),
        &crate::progress::Silent,
        &Default::default(),
    )
    .unwrap()
    .coefficients;
    let mut mixing = Mixing::from_scales(&[1.01, 0.99, 1.002, 0.998, 1.004, 0.996]);
    mixing.x[0][2] = 0.003;
    mixing.z[1][0] = -0.002;
    mixing.z[2][1] = 0.001;
    let folded = with_mixing(&stage1, &mixing);
    folded.validate().unwrap();
    let mid = Corrector::new(&stage1).unwrap();
    let out = Corrector::new(&folded).unwrap();
    let seg = &log.b_nt[..];
    for k in [10, 200, 700] {
        let temp = log.temperature.as_ref().map(|t| &t.at_sample[k]);
        let want = mixing.apply(&mid.unscaled_components(seg, k, temp));
        let got = out.components(seg, k, temp);
        for c in 0..6 {
            assert!((want[c] - got[c]).abs() < 1e-6, "{k} {c}: {want:?} {got:?}");
        }
    }
}
