//! What real instruments do that the solver does not model, so that the tests meet it
//! (docs/METHOD.md, "Simulating it faithfully"): offsets that move between the flight and the ground
//! and drift slowly, a noisy, late AHRS that marks some samples invalid, a rotation centre that
//! wanders with the operator's hands, baselines that differ from the info message's, the
//! bird's own field in flight, and (in `thermal.rs`) the heads' temperatures.
//!
//! Each effect draws from its own random stream, so switching one off leaves the others (and the
//! instrument, trajectory and noise of the ideal simulator) exactly as they were.

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::field::Dipole;

/// The magnitudes of the effects; [`RealWorld::none`] is the ideal instrument.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RealWorld {
    /// Ground logs: change of every fluxgate offset since the flight (temperature, the bird
    /// taken off, another jig), nT sd per axis.
    pub ground_offset_change_nt: f64,
    /// AHRS white noise per sample, degrees sd about each axis.
    pub ahrs_noise_deg: f64,
    /// How late the AHRS attitude is against the fluxgates, s.
    pub ahrs_lag_s: f64,
    /// Fraction of samples whose attitude is marked invalid (status bit 0), in bursts of
    /// 0.5-2 s.
    pub ahrs_invalid_fraction: f64,
    /// Ground logs: the rotation centre wanders with the operator's hands, m rms per axis.
    pub centre_motion_m: f64,
    /// Random-walk drift of every fluxgate offset: its sd after 15 minutes, nT.
    pub offset_drift_nt: f64,
    /// Largest difference of each true baseline from the info message's, m (uniform).
    pub baseline_error_m: f64,
    /// Flight logs: the bird's remanent field at the cross centre, nT (a dipole in the bird
    /// 0.6-1 m away; gone on the ground, where the gradiometer is out of the bird).
    pub bird_field_nt: f64,
    /// The heads' temperatures and what they do to each fluxgate.
    pub thermal: super::thermal::Thermal,
}

impl Default for RealWorld {
    /// Magnitudes a real instrument shows (docs/METHOD.md).
    fn default() -> Self {
        RealWorld {
            ground_offset_change_nt: 2.0,
            ahrs_noise_deg: 0.3,
            ahrs_lag_s: 0.02,
            ahrs_invalid_fraction: 0.02,
            centre_motion_m: 0.02,
            offset_drift_nt: 0.01,
            baseline_error_m: 0.0001,
            bird_field_nt: 5.0,
            thermal: super::thermal::Thermal::default(),
        }
    }
}

impl RealWorld {
    /// Every effect but temperature's, on an instrument without head sensors: for checks of
    /// what does not depend on temperature.
    pub fn without_temperature() -> Self {
        let mut thermal = super::thermal::Thermal::none();
        thermal.logged = false;
        RealWorld {
            thermal,
            ..RealWorld::default()
        }
    }

    /// The ideal instrument: none of the effects.
    pub fn none() -> Self {
        RealWorld {
            ground_offset_change_nt: 0.0,
            ahrs_noise_deg: 0.0,
            ahrs_lag_s: 0.0,
            ahrs_invalid_fraction: 0.0,
            centre_motion_m: 0.0,
            offset_drift_nt: 0.0,
            baseline_error_m: 0.0,
            bird_field_nt: 0.0,
            thermal: super::thermal::Thermal::none(),
        }
    }
}

fn stream(seed: u64, salt: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ salt)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The true baselines of the instrument `seed`, m: the nominal ones plus errors up to
/// `max_error_m`.
pub fn true_baselines(seed: u64, nominal: [f64; 2], max_error_m: f64) -> [f64; 2] {
    let mut rng = stream(seed, 0xBA5E);
    nominal.map(|d| d + max_error_m * rng.random_range(-1.0..=1.0))
}

/// The bird's remanent dipole of instrument `seed`, in the body frame, scaled to give
/// `field_nt` at the cross centre.
pub fn bird_dipole(seed: u64, field_nt: f64) -> Option<Dipole> {
    if field_nt <= 0.0 {
        return None;
    }
    let mut rng = stream(seed, 0xB1AD);
    let unit = |rng: &mut ChaCha8Rng| Vector3::from_fn(|_, _| normal(rng)).normalize();
    let position = unit(&mut rng) * rng.random_range(0.6..1.0);
    let moment = unit(&mut rng);
    let mut d = Dipole {
        position_m: [position.x, position.y, position.z],
        moment_am2: [moment.x, moment.y, moment.z],
    };
    let k = field_nt / d.field(&Vector3::zeros()).norm();
    d.moment_am2 = d.moment_am2.map(|m| m * k);
    Some(d)
}

/// Change of the four fluxgates' offsets on the ground (session `seed`), nT.
pub fn ground_offset_change(seed: u64, sd_nt: f64) -> [[f64; 3]; 4] {
    let mut rng = stream(seed, 0x0FF5);
    [0; 4].map(|_| [0; 3].map(|_| sd_nt * normal(&mut rng)))
}

/// Random-walk offset drift of the four fluxgates at `n` samples `dt_s` apart, nT.
pub struct Drift {
    rng: ChaCha8Rng,
    step_nt: f64,
    now: [[f64; 3]; 4],
}

impl Drift {
    /// A drift whose sd after 15 minutes is `sd_15min_nt`.
    pub fn new(seed: u64, sd_15min_nt: f64, dt_s: f64) -> Drift {
        Drift {
            rng: stream(seed, 0xD21F),
            step_nt: sd_15min_nt * (dt_s / 900.0).sqrt(),
            now: [[0.0; 3]; 4],
        }
    }

    /// The drift at the next sample.
    pub fn step(&mut self) -> [[f64; 3]; 4] {
        if self.step_nt > 0.0 {
            for v in self.now.iter_mut().flatten() {
                *v += self.step_nt * normal(&mut self.rng);
            }
        }
        self.now
    }
}

/// The AHRS: noise, lag and invalid bursts.
pub struct Ahrs {
    rng: ChaCha8Rng,
    /// The invalid bursts draw from their own stream, so the noise is the same with and
    /// without them.
    bursts: ChaCha8Rng,
    noise_rad: f64,
    pub lag_s: f64,
    /// Probability per sample that an invalid burst starts.
    start_p: f64,
    burst_left: usize,
    rate_hz: f64,
}

impl Ahrs {
    pub fn new(seed: u64, real: &RealWorld, rate_hz: f64) -> Ahrs {
        let f = real.ahrs_invalid_fraction.clamp(0.0, 0.9);
        let mean_burst = 1.25 * rate_hz;
        Ahrs {
            rng: stream(seed, 0xA4C5),
            bursts: stream(seed, 0xB425),
            noise_rad: real.ahrs_noise_deg.to_radians(),
            lag_s: real.ahrs_lag_s,
            start_p: f / (mean_burst * (1.0 - f)),
            burst_left: 0,
            rate_hz,
        }
    }

    /// What the AHRS reports for the true attitude `nav_from_body` (taken `lag_s` earlier by
    /// the caller): `None` while it marks its samples invalid.
    pub fn measure(&mut self, nav_from_body: Rotation3<f64>) -> Option<Rotation3<f64>> {
        if self.burst_left == 0 && self.start_p > 0.0 && self.bursts.random::<f64>() < self.start_p
        {
            self.burst_left = (self.bursts.random_range(0.5..2.0) * self.rate_hz).round() as usize;
        }
        let noise = Vector3::from_fn(|_, _| self.noise_rad * normal(&mut self.rng));
        if self.burst_left > 0 {
            self.burst_left -= 1;
            return None;
        }
        Some(nav_from_body * Rotation3::new(noise))
    }
}

/// The operator's hands: the rotation centre's wander, m, a sum of slow sinusoids per axis
/// with `rms_m` rms.
#[derive(Debug, Clone)]
pub struct Hands(Vec<[(f64, f64, f64); 3]>);

impl Hands {
    pub fn draw(seed: u64, rms_m: f64) -> Hands {
        let mut rng = stream(seed, 0x4A4D);
        const TERMS: usize = 4;
        // Each term's amplitude a gives a^2 / 2 of variance.
        let amp = rms_m * (2.0 / TERMS as f64).sqrt();
        Hands(
            (0..TERMS)
                .map(|_| {
                    [0; 3].map(|_| {
                        (
                            amp,
                            rng.random_range(0.03..0.4),
                            rng.random_range(0.0..std::f64::consts::TAU),
                        )
                    })
                })
                .collect(),
        )
    }

    /// Offset of the centre at `t_s`, NED, m.
    pub fn at(&self, t_s: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for term in &self.0 {
            for (a, (amp, f, ph)) in term.iter().enumerate() {
                v[a] += amp * (std::f64::consts::TAU * f * t_s + ph).sin();
            }
        }
        v
    }
}
