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

/// A tumble over the sphere (or, `one_axis`, a turn about body x alone) above a site's tensor,
/// each baseline off by its own scale and `g_zx` leaking `leak . B` of the field: the ground
/// samples with attitude and the frame fit of reference fluxgates that are perfect.
fn tumbled(
    s_true: [f64; 2],
    leak: nalgebra::Vector3<f64>,
    one_axis: bool,
) -> (GroundSamples, FrameFit) {
    use super::super::attitude::FrameSample;
    use nalgebra::{Rotation3, Vector3};
    let g_level = Matrix3::new(120.0, -35.0, 60.0, -35.0, -40.0, 22.0, 60.0, 22.0, -80.0);
    let b_level = Vector3::new(20_000.0, -4_000.0, 52_000.0);
    let (mut g_mid, mut t_s, mut frame) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..6000 {
        let t = k as f64 * 0.05;
        let r = if one_axis {
            Rotation3::from_euler_angles(0.05 * t, 0.0, 0.0)
        } else {
            Rotation3::from_euler_angles(3.0 * (0.031 * t).sin(), 1.3 * (0.017 * t).sin(), 0.05 * t)
        };
        let body = r.matrix().transpose() * g_level * r.matrix();
        let field = r.matrix().transpose() * b_level;
        let mut g = [
            body[(0, 0)],
            body[(1, 0)],
            body[(2, 0)] + leak.dot(&field),
            body[(0, 2)],
            body[(1, 2)],
            body[(2, 2)],
        ];
        for (i, v) in g.iter_mut().enumerate() {
            *v = *v / s_true[i / 3] + 0.5 * ((k * 7 + i * 13) as f64 * 0.37).sin();
        }
        frame.push(FrameSample {
            sample: k,
            t_s: t,
            centred_nt: [field, field],
            rate_nt_s: [Vector3::zeros(); 2],
            nav_from_body: r,
        });
        g_mid.push(g);
        t_s.push(t);
    }
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let fit = FrameFit {
        matrix: [identity; 2],
        sigma: [[[0.0; 3]; 3]; 2],
        offset_nt: [[0.0; 3]; 2],
        ahrs_lag_s: [0.0; 2],
        field_ned_nt: b_level.into(),
        residual_rms_nt: 0.0,
        attitude_noise_deg: 0.0,
        samples_used: frame.len(),
        termination: String::new(),
        cov: DMatrix::zeros(18, 18),
    };
    let samples = GroundSamples {
        index: (0..g_mid.len()).collect(),
        t_s,
        g_mid,
        frame,
        noise_nt_m: 0.5,
        ..GroundSamples::default()
    };
    (samples, fit)
}

#[test]
fn the_baselines_scale_ratio_holds_with_the_field_leaking_into_the_curl() {
    let s_true = [1.004, 0.996];
    let truth = s_true[0] / s_true[1];
    // 5-10 nT/m of the field in g_zx, as static rows a few 1e-5 off leave it.
    let leak = nalgebra::Vector3::new(2e-4, -1e-4, 1.5e-4);
    let (samples, frame) = tumbled(s_true, leak, false);
    let (ratio, sigma) = from_frame(&samples, frame, 0.0)
        .unwrap()
        .baseline_ratio
        .unwrap();
    assert!(
        (ratio - truth).abs() < 3.0 * sigma && (ratio - truth).abs() < 2e-4,
        "{ratio} +- {sigma} against {truth}"
    );
    // Turned about one body axis, g_zx turns as the field does: the leakage cannot be told from
    // the ratio, and the constant alone is fitted (a ratio, the leakage in it, not none).
    let (samples, frame) = tumbled(s_true, nalgebra::Vector3::zeros(), true);
    let (ratio, sigma) = from_frame(&samples, frame, 0.0)
        .unwrap()
        .baseline_ratio
        .unwrap();
    assert!(
        (ratio - truth).abs() < 1e-3 && sigma < 1e-3,
        "{ratio} +- {sigma}"
    );
}
