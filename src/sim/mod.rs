//! A forward model of the gradiometer, so every part of gradcal can be tested without hardware:
//! the Earth's field and buried dipoles ([`field`]), four fluxgates with their own scale,
//! non-orthogonality, misalignment, offset, delay and noise ([`instrument`]), and the two
//! procedures ([`trajectory`]): a towed-bird rectangle flight at altitude and a ground rotation;
//! `world.rs` samples them into a log. Everything is deterministic for a seed; the [`Truth`] written beside each log holds the
//! parameters the solver is judged against.

pub mod field;
pub mod instrument;
pub mod realism;
pub mod thermal;
pub mod trajectory;
pub mod validate;
mod world;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::{Baselines, Component, Fluxgates};
use crate::log::{InstrumentInfo, Log, find_segments};
use field::{Dipole, EarthField, Layer};
use instrument::FluxgateErrors;
pub use realism::RealWorld;
use world::{Recorded, World};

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
    /// What real instruments add (on by default; [`RealWorld::none`] for the ideal one).
    #[serde(default)]
    pub real: RealWorld,
    /// Ground logs: the site as the survey would see it, for validation: the gradiometer in its
    /// bird (the bird's field present) at the flight's offsets (no ground offset change), at
    /// the survey's temperature.
    #[serde(default)]
    pub survey_conditions: bool,
    /// How the heads' temperature moves over the log; `None`: the usual of its kind
    /// ([`thermal::Profile::usual`]).
    #[serde(default)]
    pub temperature: Option<thermal::Profile>,
}

impl Settings {
    /// The heads' temperature profile of this log.
    pub fn profile(&self) -> thermal::Profile {
        self.temperature
            .unwrap_or_else(|| thermal::Profile::usual(self.kind, self.survey_conditions))
    }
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
            real: RealWorld::default(),
            survey_conditions: false,
            temperature: None,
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

/// The `format` of a truth file.
pub const TRUTH_FORMAT: &str = "gradcal.sim-truth";

/// The largest truth file read ([`Truth::read`]): its per-sample tensor takes up to four
/// times its text in memory, so this keeps a hostile one under 1 GB.
pub const MAX_TRUTH_BYTES: u64 = 96 << 20;

/// The truth file written beside a simulated log.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Truth {
    pub format: String,
    pub settings: Settings,
    pub earth_field: EarthField,
    pub fluxgates: Vec<FluxgateTruth>,
    /// The true stage-2 scale of each component: `1 / C_n[u][u]` of its reference fluxgate,
    /// times the info baseline over the true one.
    pub p: std::collections::BTreeMap<String, f64>,
    /// The true full-tensor mixing per baseline (`x`, `z`): `g[:, v] = M_v g_mid[:, v]`, i.e.
    /// `(info baseline / true baseline) C_n^-1` of the reference fluxgate n.
    #[serde(default)]
    pub mixing: std::collections::BTreeMap<String, [[f64; 3]; 3]>,
    /// True baselines x and z, m (the info message gives the nominal ones).
    #[serde(default)]
    pub baselines_m: [f64; 2],
    /// Each fluxgate's offset as its reading carries it, averaged over the log, nT: its own
    /// offset, plus the ground's change, the drift and (in flight) the bird's field through
    /// the fluxgate's matrix.
    #[serde(default, rename = "mean_offset_nT")]
    pub mean_offset_nt: Vec<[f64; 3]>,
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
    /// The log's first reading, nT: tells this log from another of the same length.
    #[serde(default, rename = "first_reading_nT")]
    pub first_reading_nt: Option<Fluxgates>,
    /// Each head's temperature behaviour (scale and offset per degree, the core's lag).
    #[serde(default)]
    pub thermal: Vec<thermal::HeadThermal>,
    /// The heads' core temperatures once a second (log time, degrees C), what each fluxgate's
    /// reading depended on.
    #[serde(default, rename = "core_C", skip_serializing_if = "Vec::is_empty")]
    pub core_c: Vec<(f64, [f64; 4])>,
}

impl Truth {
    /// True p of one component.
    pub fn p_of(&self, c: Component) -> f64 {
        self.p[c.name()]
    }

    /// Reads a truth file.
    pub fn read(path: &Path) -> Result<Truth, SimError> {
        let shown = || path.display().to_string();
        let bytes = crate::fsutil::read_small_input(path, MAX_TRUTH_BYTES)
            .map_err(|source| SimError::Read {
                path: shown(),
                source,
            })?
            .ok_or_else(|| SimError::TooLarge { path: shown() })?;
        let truth: Truth = serde_json::from_slice(&bytes).map_err(|source| SimError::Parse {
            path: shown(),
            source,
        })?;
        if truth.format != TRUTH_FORMAT {
            return Err(SimError::Content {
                path: shown(),
                what: format!("its format is {:?}, not {TRUTH_FORMAT:?}", truth.format),
            });
        }
        // (0 is a simulation without noise, `--noise-nt 0`: its ratios are not given.)
        if !(truth.noise_floor_nt_m.is_finite() && truth.noise_floor_nt_m >= 0.0) {
            return Err(SimError::Content {
                path: shown(),
                what: format!(
                    "its noise_floor_nt_m is {}: the floor errors are judged against is a number of at least 0",
                    crate::decimal::given(truth.noise_floor_nt_m)
                ),
            });
        }
        Ok(truth)
    }

    fn matrix(&self, i: usize) -> Matrix3<f64> {
        let m = &self.fluxgates[i].matrix;
        Matrix3::from_fn(|r, c| m[r][c])
    }

    /// The true change of the body-fixed gradient offset from the flight `flight` to this
    /// ground log, per component in the corrected frame, nT/m: what the ground's offsets add to
    /// every corrected component if nothing removed it.
    pub fn offset_change_since(&self, flight: &Truth) -> [f64; 6] {
        let delta = |i: usize| {
            Vector3::from(self.mean_offset_nt[i]) - Vector3::from(flight.mean_offset_nt[i])
        };
        // Simulated logs carry the nominal baselines in their info message.
        let info = [Baselines::default().x_m, Baselines::default().z_m];
        let mut out = [0.0; 6];
        for (v, (n, m), key) in [(0, (0, 2), "x"), (1, (1, 3), "z")] {
            let (an, am) = (self.matrix(n), self.matrix(m));
            let am_inv = am.try_inverse().expect("a fluxgate matrix is invertible");
            // Stage 1 maps fluxgate m into n's axes with `C_n C_m^-1`.
            let raw = (delta(n) - an * am_inv * delta(m)) / info[v];
            let mix = Matrix3::from_fn(|r, c| self.mixing[key][r][c]);
            let b = mix * raw;
            for a in 0..3 {
                out[3 * v + a] = b[a];
            }
        }
        out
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
    let mut world = World::new(settings, fluxgates);
    let recording = world.record();
    let (total_field_at_centre_nt, site_total_field_nt) = world.site_reading();
    let nominal = Baselines::default();
    let log = Log {
        source: PathBuf::new(),
        sha256: String::new(),
        t_s: recording.t_s.clone(),
        segments: find_segments(&recording.t_s, None, settings.rate_hz),
        b_nt: recording.b_nt,
        attitude_deg: Some(recording.attitude),
        position: Some(recording.position),
        temperature: (settings.real.thermal.logged && !recording.housekeeping.is_empty())
            .then(|| crate::log::HeadTemperatures::new(recording.housekeeping, &recording.t_s)),
        info: InstrumentInfo {
            serial: serial(settings.seed),
            firmware: concat!("gradcal-sim ", env!("CARGO_PKG_VERSION")).to_string(),
            baseline_x_m: nominal.x_m,
            baseline_z_m: nominal.z_m,
            rate_hz: None,
        },
        info_in_log: true,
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
    let tensor = world.ground().then(|| TensorTruth {
        t_s: recording.t_s,
        centre: by_name(&recording.centre),
        finite_difference: by_name(&recording.fd),
    });
    let n = log.t_s.len();
    let truth = world.truth(Recorded {
        mean_offset_nt: recording
            .offset_sum
            .iter()
            .map(|s| {
                let m = s / n.max(1) as f64;
                [m.x, m.y, m.z]
            })
            .collect(),
        first_reading_nt: log.b_nt.first().copied(),
        tensor,
        total_field_at_centre_nt,
        core_c: recording.core_1hz,
    });
    (log, truth)
}

/// Simulates and writes the log (MCAP) and its truth file beside it; returns the truth path.
pub fn write(settings: &Settings, out: &Path) -> Result<PathBuf, SimError> {
    let (log, truth) = simulate(settings);
    let position_every = (settings.rate_hz / settings.gnss_rate_hz).round().max(1.0) as usize;
    crate::log::mcap::write(out, &log, position_every)?;
    let truth_file = truth_path(out);
    let json = serde_json::to_vec(&truth).map_err(SimError::Serialise)?;
    crate::fsutil::write_atomically(&truth_file, &json).map_err(|source| SimError::Write {
        path: truth_file.display().to_string(),
        source,
    })?;
    Ok(truth_file)
}

/// Why a simulated log or its truth could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("cannot read {path}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a truth file")]
    Parse {
        path: String,
        source: serde_json::Error,
    },
    #[error(
        "{path} is over {} MiB, more than a truth file of the logs validate takes (a simulated log's truth is about 250 bytes a sample: a validation log of up to 400,000 samples)",
        MAX_TRUTH_BYTES >> 20
    )]
    TooLarge { path: String },
    #[error("{path} is not a truth file of gradcal's simulator: {what}")]
    Content { path: String, what: String },
    #[error("cannot write {path}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Log(#[from] crate::log::LogError),
    #[error("the truth cannot be written as JSON")]
    Serialise(#[source] serde_json::Error),
}
