//! A survey-day log of any length, written sample by sample (never held whole): fluxgates,
//! attitude at every sample, position at a quarter of them, the heads' temperatures once a
//! second, warming slowly. For the tests and the benchmark of `apply` in bounded memory.
#![allow(dead_code)]

use std::path::Path;

use gradcal::log::InstrumentInfo;
use gradcal::log::mcap::{McapLogWriter, SampleRecord};

/// Writes `samples` samples at `rate_hz` to `path`, the instrument of the fixtures (serial
/// SIM-0001, 10 cm baselines).
pub fn write_survey(path: &Path, samples: usize, rate_hz: f64) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let info = InstrumentInfo {
        serial: "SIM-0001".into(),
        ..InstrumentInfo::default()
    };
    let t0 = 1_000_000_000u64;
    let mut w = McapLogWriter::new(file, Some(&info), t0).unwrap();
    // A small, fixed noise (an LCG: no dependency, the same file every time).
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut noise = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1
    };
    let per_second = rate_hz.round().max(1.0) as usize;
    for k in 0..samples {
        let t = k as f64 / rate_hz;
        let t_ns = t0 + (t * 1e9).round() as u64;
        if k % per_second == 0 {
            let warm = 10.5 + 1.0 * (1.0 - (-t / 3600.0).exp());
            let temp = [warm, warm + 0.2, warm - 0.1, warm + 0.1];
            w.write_temperature(temp, t_ns).unwrap();
        }
        // The Earth's field turned by a slowly swinging heading, the heads a little apart.
        let yaw = 0.3 * (t / 40.0).sin();
        let (s, c) = yaw.sin_cos();
        let field = [18000.0 * c - 1000.0 * s, 18000.0 * s + 1000.0 * c, 50000.0];
        let mut b = [[0.0; 3]; 4];
        for (i, head) in b.iter_mut().enumerate() {
            for (a, v) in head.iter_mut().enumerate() {
                *v = field[a] + 3.0 * i as f64 + noise();
            }
        }
        w.write_sample(&SampleRecord {
            t_ns,
            seq: k as u64 % (1 << 32),
            b_nt: b,
            status: None,
            attitude_deg: Some([1.0, -0.5, yaw.to_degrees()]),
            position: (k % 4 == 0).then_some([60.1, 24.9, 150.0]),
        })
        .unwrap();
    }
    let mut inner = w.finish().unwrap();
    std::io::Write::flush(&mut inner).unwrap();
}
