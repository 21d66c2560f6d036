//! Unit tests of `invariant`.

use super::*;
use levenberg_marquardt::differentiate_numerically;

fn problem<'a>(model: &'a Model, g: &'a [[f64; 6]]) -> Problem<'a> {
    let nq = model.q_len();
    let mut x: Vec<f64> = (0..nq)
        .map(|i| model.start()[i] + 0.003 * ((i * 7 % 5) as f64 - 2.0))
        .collect();
    x.extend([3.0, -2.0, 1.5, 0.7, -4.0, 2.2]);
    x.push(160.0);
    if model.uses_det() {
        x.push(2e5);
    }
    Problem {
        model,
        prior: model.start(),
        g,
        curl_weight: 1.3,
        data_weight: 0.8,
        det_scale: 150.0 * 150.0,
        x: DVector::from_vec(x),
    }
}

#[test]
fn analytic_jacobians_match_numerical() {
    let g = crate::solve::statistics::test_components();
    let tilt = Matrix3::new(
        1.0, 0.004, -0.002, -0.003, 0.998, 0.001, 0.002, -0.001, 1.003,
    );
    for model in [
        Model::Scales,
        Model::Mixing {
            prior: [Matrix3::identity(), tilt],
        },
    ] {
        let mut p = problem(&model, &g);
        let numerical = differentiate_numerically(&mut p).unwrap();
        let analytic = p.jacobian().unwrap();
        let err = (&numerical - &analytic).abs().max();
        assert!(err < 1e-5 * analytic.abs().max(), "{model:?}: {err}");
    }
}
