//! A forward model of the gradiometer, so every part of gradcal can be tested without hardware:
//! the Earth's field and buried dipoles ([`field`]), four fluxgates with their own scale,
//! non-orthogonality, misalignment, offset, delay and noise ([`instrument`]), and the two
//! procedures ([`trajectory`]): a towed-bird rectangle flight at altitude and a ground rotation.
//! Everything is deterministic for a seed; the [`Truth`] written beside each log holds the
//! parameters the solver is judged against.

pub mod field;
pub mod instrument;
pub mod trajectory;
pub mod validate;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::geometry::{self, Baselines, Component, Fluxgates};
use crate::log::{InstrumentInfo, Log, find_segments};
use field::{Dipole, EarthField, Layer};
use instrument::FluxgateErrors;
use trajectory::{Motion, Trajectory};

/// Which procedure to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// High-altitude rectangle flight (stage 1 data).
    Flight,
    /// Ground rotation above buried dipoles (stage 2 data).
    Ground,
}

/// Everything that shapes a simulated log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Settings {
    pub kind: Kind,
    /// Seed of the instrument (its errors): the same seed gives the same instrument in a flight
    /// and a ground log.
    pub seed: u64,
    /// Seed of the trajectory, the noise and the ground site; defaults to `seed`.
    pub trajectory_seed: u64,
    pub duration_s: f64,
    pub rate_hz: f64,
    /// White noise per fluxgate axis, nT rms.
    pub noise_nt: f64,
    /// Largest fluxgate delay, s; each fluxgate's delay is uniform in [0, max].
    pub max_delay_s: f64,
    /// Scales the bird's swings (flight) or the operator's rotation (ground); 0 gives a
    /// straight-and-level flight with no excitation, or a ground log with no rotation.
    pub motion_scale: f64,
    /// Which ground site (its buried sources); defaults to `seed`.
    pub site: u64,
    /// Rate of the position topic, Hz (a GNSS receiver is slower than the fluxgates).
    pub gnss_rate_hz: f64,
    /// Ground logs: write the total field at the rotation point as the operator would measure
    /// it with a proton magnetometer (with this error, nT rms); `None` leaves it out.
    pub site_field_error_nt: Option<f64>,
}

impl Settings {
    /// Defaults of a kind: 50 pT noise, 0-3 ms delays, 40 Hz, 15 min flight / 5 min ground.
    pub fn new(kind: Kind, seed: u64) -> Settings {
        Settings {
            kind,
            seed,
            trajectory_seed: seed,
            duration_s: match kind {
                Kind::Flight => 900.0,
                Kind::Ground => 300.0,
            },
            rate_hz: 40.0,
            noise_nt: 0.05,
            max_delay_s: 0.003,
            motion_scale: 1.0,
            site: seed,
            gnss_rate_hz: 10.0,
            site_field_error_nt: Some(0.2),
        }
    }
}

/// Truth of one fluxgate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FluxgateTruth {
    #[serde(flatten)]
    pub errors: FluxgateErrors,
    /// The full error matrix `T = C B + offset`: rows are the scaled sensing axes.
    pub matrix: [[f64; 3]; 3],
}

/// The true tensor of a ground log, per sample, nT/m.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TensorTruth {
    pub t_s: Vec<f64>,
    /// Analytic gradient at the instrument centre, by component name.
    pub centre: std::collections::BTreeMap<String, Vec<f64>>,
    /// What a perfect cross would measure: finite differences of the true field at the four
    /// fluxgate positions (differs from `centre` by the second-order finite-difference error).
    pub finite_difference: std::collections::BTreeMap<String, Vec<f64>>,
}

/// The truth file written beside a simulated log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Truth {
    pub format: String,
    pub settings: Settings,
    pub earth_field: EarthField,
    pub fluxgates: Vec<FluxgateTruth>,
    /// The true stage-2 scale of each component: `1 / C_n[u][u]` of its reference fluxgate.
    pub p: std::collections::BTreeMap<String, f64>,
    /// `sqrt(2) * noise / baseline`, nT/m.
    pub noise_floor_nt_m: f64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dipoles: Vec<Dipole>,
    /// Flight logs: the near-surface layers that spoil climb and descent.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub layers: Vec<Layer>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensor: Option<TensorTruth>,
    /// Ground logs: the mean total field at the rotation point, nT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_field_at_centre_nt: Option<f64>,
}

impl Truth {
    /// True p of one component.
    pub fn p_of(&self, c: Component) -> f64 {
        self.p[c.name()]
    }

    /// Reads a truth file.
    pub fn read(path: &Path) -> anyhow::Result<Truth> {
        use anyhow::Context;
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))
    }
}

/// Where the truth of `log_path` goes: `x.mcap` -> `x.truth.json`.
pub fn truth_path(log_path: &Path) -> PathBuf {
    log_path.with_extension("truth.json")
}

/// Serial number of a simulated instrument.
pub fn serial(seed: u64) -> String {
    format!("SIM-{seed:04}")
}

/// Rounds to `decimals` places so that the value prints as a short decimal in JSON (dividing
/// by an exact power of ten gives the double nearest that decimal).
fn round_to(v: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (v * scale).round() / scale
}

/// Runs the simulation with the instrument of `settings.seed`.
pub fn simulate(settings: &Settings) -> (Log, Truth) {
    simulate_with(
        settings,
        instrument::draw(settings.seed, settings.max_delay_s),
    )
}

/// Runs the simulation with the given fluxgates.
pub fn simulate_with(settings: &Settings, fluxgates: Vec<FluxgateErrors>) -> (Log, Truth) {
    let baselines = Baselines::default();
    let matrices: Vec<Matrix3<f64>> = fluxgates.iter().map(FluxgateErrors::matrix).collect();
    let mut rng =
        ChaCha8Rng::seed_from_u64(settings.trajectory_seed.wrapping_mul(0x9E37_79B9) ^ 0x5EED);
    let earth = instrument::site_field(&mut rng);
    let trajectory = Trajectory::draw(settings, &mut rng);
    let (dipoles, layers) = match settings.kind {
        Kind::Flight => (
            vec![trajectory::airfield_anomaly()],
            trajectory::surface_layers(&mut rng),
        ),
        Kind::Ground => (
            trajectory::ground_dipoles(settings.site, &trajectory),
            Vec::new(),
        ),
    };
    let field_at = |p: &Vector3<f64>, t: f64| -> Vector3<f64> {
        let b = dipoles.iter().fold(earth.at(p, t), |b, d| b + d.field(p));
        layers.iter().fold(b, |b, l| b + l.field(p))
    };
    let offsets: Vec<Vector3<f64>> = (0..4)
        .map(|i| geometry::fluxgate_position_m(i, &baselines))
        .collect();

    let n = (settings.duration_s * settings.rate_hz).round() as usize;
    let mut t_s = Vec::with_capacity(n);
    let mut b_nt: Vec<Fluxgates> = Vec::with_capacity(n);
    let mut attitude = Vec::with_capacity(n);
    let mut position = Vec::with_capacity(n);
    let mut centre: Vec<[f64; 6]> = Vec::new();
    let mut fd: Vec<[f64; 6]> = Vec::new();
    let t0 = 1000.0; // instrument clock at the first sample
    for k in 0..n {
        let t = k as f64 / settings.rate_hz;
        let mut b = [[0.0; 3]; 4];
        for (i, reading) in b.iter_mut().enumerate() {
            // Each fluxgate sees the field of its own position, `delay` earlier.
            let te = t - fluxgates[i].delay_s;
            let Motion {
                nav_from_body,
                p_ned_m,
                ..
            } = trajectory.at(te);
            let p = p_ned_m + nav_from_body * offsets[i];
            let body = nav_from_body.inverse() * field_at(&p, te);
            let noise = Vector3::from_fn(|_, _| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z * settings.noise_nt
            });
            let r = matrices[i] * body + Vector3::from(fluxgates[i].offset_nt) + noise;
            *reading = [0, 1, 2].map(|a| round_to(r[a], 4));
        }
        let m = trajectory.at(t);
        let (roll, pitch, yaw) = m.nav_from_body.euler_angles();
        attitude.push([roll, pitch, yaw].map(|a| round_to(a.to_degrees(), 5)));
        position.push([
            round_to(m.lat_deg, 8),
            round_to(m.lon_deg, 8),
            round_to(m.alt_m, 3),
        ]);
        if settings.kind == Kind::Ground {
            let body_from_nav = m.nav_from_body.inverse();
            let jac = dipoles
                .iter()
                .fold(Matrix3::zeros(), |j, d| j + d.jacobian(&m.p_ned_m));
            let jac_body = body_from_nav.matrix() * jac * m.nav_from_body.matrix();
            centre.push(geometry::components_of_jacobian(&jac_body));
            let true_b: Vec<Vector3<f64>> = offsets
                .iter()
                .map(|r| body_from_nav * field_at(&(m.p_ned_m + m.nav_from_body * r), t))
                .collect();
            let perfect: Fluxgates = [0, 1, 2, 3].map(|i| [true_b[i].x, true_b[i].y, true_b[i].z]);
            fd.push(geometry::raw_components(&perfect, &baselines));
        }
        t_s.push(t0 + t);
        b_nt.push(b);
    }
    let segments = find_segments(&t_s, None, settings.rate_hz);
    let total_field_at_centre_nt = (settings.kind == Kind::Ground).then(|| {
        let centre = trajectory.at(0.0).p_ned_m;
        let mean_t = settings.duration_s / 2.0;
        field_at(&centre, mean_t).norm()
    });
    let site_total_field_nt = match (total_field_at_centre_nt, settings.site_field_error_nt) {
        (Some(f), Some(sigma)) => {
            let z: f64 = StandardNormal.sample(&mut rng);
            Some(round_to(f + sigma * z, 1))
        }
        _ => None,
    };
    let log = Log {
        source: PathBuf::new(),
        t_s: t_s.clone(),
        b_nt,
        attitude_deg: Some(attitude),
        position: Some(position),
        info: InstrumentInfo {
            serial: serial(settings.seed),
            firmware: concat!("gradcal-sim ", env!("CARGO_PKG_VERSION")).to_string(),
            baseline_x_m: baselines.x_m,
            baseline_z_m: baselines.z_m,
            rate_hz: None,
        },
        info_in_log: true,
        segments,
        sample_rate_hz: settings.rate_hz,
        site_total_field_nt,
        warnings: Vec::new(),
    };
    let by_name = |rows: &[[f64; 6]]| {
        Component::ALL
            .iter()
            .map(|c| {
                (
                    c.name().to_string(),
                    rows.iter().map(|r| r[c.index()]).collect(),
                )
            })
            .collect()
    };
    let tensor = (settings.kind == Kind::Ground).then(|| TensorTruth {
        t_s,
        centre: by_name(&centre),
        finite_difference: by_name(&fd),
    });
    let p = Component::ALL
        .iter()
        .map(|c| {
            let (n, _) = c.pair();
            let u = c.field_axis();
            (c.name().to_string(), 1.0 / matrices[n][(u, u)])
        })
        .collect();
    let truth = Truth {
        format: "gradcal.sim-truth".to_string(),
        settings: settings.clone(),
        earth_field: earth,
        fluxgates: fluxgates
            .iter()
            .zip(&matrices)
            .map(|(e, m)| FluxgateTruth {
                errors: e.clone(),
                matrix: [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]),
            })
            .collect(),
        p,
        noise_floor_nt_m: std::f64::consts::SQRT_2 * settings.noise_nt / baselines.x_m,
        dipoles,
        layers,
        tensor,
        total_field_at_centre_nt,
    };
    (log, truth)
}

/// Simulates and writes the log (MCAP) and its truth file beside it; returns the truth path.
pub fn write(settings: &Settings, out: &Path) -> anyhow::Result<PathBuf> {
    use anyhow::Context;
    let (log, truth) = simulate(settings);
    let position_every = (settings.rate_hz / settings.gnss_rate_hz).round().max(1.0) as usize;
    crate::log::mcap::write(out, &log, position_every)?;
    let truth_file = truth_path(out);
    let json = serde_json::to_vec(&truth).context("serialising the truth")?;
    crate::fsutil::write_atomically(&truth_file, &json)
        .with_context(|| format!("writing {}", truth_file.display()))?;
    Ok(truth_file)
}
