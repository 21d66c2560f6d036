//! The simulated world of one log: the instrument as built (its fluxgates, its true baselines,
//! the bird's field), the sources around it, its motion, and the sampling that turns them into
//! fluxgate readings, attitude and position with the true tensor beside them.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::field::{Dipole, EarthField, Layer};
use super::instrument::{self, FluxgateErrors};
use super::thermal::{self, HeadThermal, Heads};
use super::trajectory::{self, Motion, Trajectory};
use super::{FluxgateTruth, Kind, Settings, TensorTruth, Truth, realism, round_to};
use crate::geometry::{self, Baselines, Component, Fluxgates};

/// The sources of a log: the Earth, dipoles, layers.
struct Sources {
    earth: EarthField,
    dipoles: Vec<Dipole>,
    layers: Vec<Layer>,
}

impl Sources {
    fn at(&self, p: &Vector3<f64>, t: f64) -> Vector3<f64> {
        let b = self
            .dipoles
            .iter()
            .fold(self.earth.at(p, t), |b, d| b + d.field(p));
        self.layers.iter().fold(b, |b, l| b + l.field(p))
    }
}

/// Everything a log is simulated from. The random draws happen in a fixed order (the Earth,
/// the trajectory, the flight's layers, the noise of each sample, the operator's reading), so
/// a seed gives the same log whatever else changes.
pub(super) struct World<'a> {
    settings: &'a Settings,
    fluxgates: Vec<FluxgateErrors>,
    matrices: Vec<Matrix3<f64>>,
    true_baselines: Baselines,
    rng: ChaCha8Rng,
    sources: Sources,
    trajectory: Trajectory,
    /// The operator's hands moving the rotation centre (ground logs).
    hands: Option<realism::Hands>,
    /// Fluxgate positions in the body frame on the true cross, and on the nominal one.
    positions: Vec<Vector3<f64>>,
    nominal_positions: Vec<Vector3<f64>>,
    /// The bird's own field at each fluxgate, body frame (constant).
    bird: Vec<Vector3<f64>>,
    /// Each fluxgate's offset change since the flight (ground logs).
    offset_change: [[f64; 3]; 4],
    /// Each head's temperature behaviour, and their temperatures through the log.
    thermal: [HeadThermal; 4],
    heads: Heads,
}

/// What the instrument recorded, with the truths gathered on the way.
pub(super) struct Recording {
    pub(super) t_s: Vec<f64>,
    pub(super) b_nt: Vec<Fluxgates>,
    pub(super) attitude: Vec<Option<[f64; 3]>>,
    pub(super) position: Vec<[f64; 3]>,
    /// Ground logs: the true tensor at the rotation centre, and its finite difference over a
    /// perfect cross, per sample.
    pub(super) centre: Vec<[f64; 6]>,
    pub(super) fd: Vec<[f64; 6]>,
    /// Per fluxgate, the sum over samples of its offset and the bird's field through it.
    pub(super) offset_sum: [Vector3<f64>; 4],
    /// The heads' sensors' housekeeping records (log time, degrees C).
    pub(super) housekeeping: Vec<(f64, [f64; 4])>,
    /// The cores' temperatures once a second (log time, degrees C).
    pub(super) core_1hz: Vec<(f64, [f64; 4])>,
}

/// What the truth file takes from the recording.
pub(super) struct Recorded {
    pub(super) mean_offset_nt: Vec<[f64; 3]>,
    pub(super) first_reading_nt: Option<Fluxgates>,
    pub(super) tensor: Option<TensorTruth>,
    pub(super) total_field_at_centre_nt: Option<f64>,
    pub(super) core_c: Vec<(f64, [f64; 4])>,
}

impl World<'_> {
    pub(super) fn new(settings: &Settings, fluxgates: Vec<FluxgateErrors>) -> World<'_> {
        let real = &settings.real;
        let nominal = Baselines::default();
        let [x_m, z_m] = realism::true_baselines(
            settings.seed,
            [nominal.x_m, nominal.z_m],
            real.baseline_error_m,
        );
        let true_baselines = Baselines { x_m, z_m };
        let matrices: Vec<Matrix3<f64>> = fluxgates.iter().map(FluxgateErrors::matrix).collect();
        let mut rng =
            ChaCha8Rng::seed_from_u64(settings.trajectory_seed.wrapping_mul(0x9E37_79B9) ^ 0x5EED);
        let earth = instrument::site_field(&mut rng);
        let trajectory = Trajectory::draw(settings, &mut rng);
        let ground = settings.kind == Kind::Ground;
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
        let positions: Vec<Vector3<f64>> = (0..4)
            .map(|i| geometry::fluxgate_position_m(i, &true_baselines))
            .collect();
        let nominal_positions: Vec<Vector3<f64>> = (0..4)
            .map(|i| geometry::fluxgate_position_m(i, &nominal))
            .collect();
        // The bird's field is fixed in the body frame: a constant at each fluxgate.
        let in_bird = !ground || settings.survey_conditions;
        let bird: Vec<Vector3<f64>> = match realism::bird_dipole(settings.seed, real.bird_field_nt)
        {
            Some(d) if in_bird => positions.iter().map(|p| d.field(p)).collect(),
            _ => vec![Vector3::zeros(); 4],
        };
        let offset_change = if ground && !settings.survey_conditions {
            realism::ground_offset_change(settings.trajectory_seed, real.ground_offset_change_nt)
        } else {
            [[0.0; 3]; 4]
        };
        let hands = (ground && real.centre_motion_m > 0.0)
            .then(|| realism::Hands::draw(settings.trajectory_seed, real.centre_motion_m));
        let thermal = thermal::draw(settings.seed, &real.thermal);
        let heads = Heads::new(
            &thermal,
            settings.profile(),
            &real.thermal,
            settings.trajectory_seed,
            ground && !settings.survey_conditions,
        );
        World {
            settings,
            fluxgates,
            matrices,
            true_baselines,
            rng,
            sources: Sources {
                earth,
                dipoles,
                layers,
            },
            trajectory,
            hands,
            positions,
            nominal_positions,
            bird,
            offset_change,
            thermal,
            heads,
        }
    }

    pub(super) fn ground(&self) -> bool {
        self.settings.kind == Kind::Ground
    }

    /// Where the cross centre is at `t`: the trajectory, moved by the operator's hands.
    fn centre_at(&self, t: f64) -> Motion {
        let mut m = self.trajectory.at(t);
        if let Some(h) = &self.hands {
            m.p_ned_m += h.at(t);
        }
        m
    }

    /// One fluxgate's reading at `t`: the field at its own position `delay` earlier, through
    /// its matrix, with its offset (drift and change since the flight included) and noise, and
    /// its head's core at `core_c` moving its scales and offsets. Also returns the offset with
    /// the bird's field through the fluxgate (without the temperature's part).
    fn reading(
        &mut self,
        i: usize,
        t: f64,
        drift: &[f64; 3],
        core_c: f64,
    ) -> ([f64; 3], Vector3<f64>) {
        let te = t - self.fluxgates[i].delay_s;
        let Motion {
            nav_from_body,
            p_ned_m,
            ..
        } = self.centre_at(te);
        let p = p_ned_m + nav_from_body * self.positions[i];
        let body = nav_from_body.inverse() * self.sources.at(&p, te) + self.bird[i];
        let noise_nt = self.settings.noise_nt;
        let noise = Vector3::from_fn(|_, _| {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            z * noise_nt
        });
        let offset = Vector3::from(self.fluxgates[i].offset_nt)
            + Vector3::from(self.offset_change[i])
            + Vector3::from(*drift);
        let scale = Vector3::from(self.thermal[i].scale_change(core_c)).add_scalar(1.0);
        let thermal_offset = Vector3::from(self.thermal[i].offset_change_nt(core_c));
        let r = (self.matrices[i] * body).component_mul(&scale) + offset + thermal_offset + noise;
        (
            [0, 1, 2].map(|a| round_to(r[a], 4)),
            offset + self.matrices[i] * self.bird[i],
        )
    }

    /// The true tensor at the centre and its finite difference over a perfect cross (the info
    /// message's baselines, aligned with the AHRS frame), body frame, for motion `m` at `t`.
    fn true_tensor(&self, m: &Motion, t: f64) -> ([f64; 6], [f64; 6]) {
        let body_from_nav = m.nav_from_body.inverse();
        let jac = self
            .sources
            .dipoles
            .iter()
            .fold(Matrix3::zeros(), |j, d| j + d.jacobian(&m.p_ned_m));
        let jac_body = body_from_nav.matrix() * jac * m.nav_from_body.matrix();
        let true_b: Vec<Vector3<f64>> = self
            .nominal_positions
            .iter()
            .map(|r| body_from_nav * self.sources.at(&(m.p_ned_m + m.nav_from_body * r), t))
            .collect();
        let perfect: Fluxgates = [0, 1, 2, 3].map(|i| [true_b[i].x, true_b[i].y, true_b[i].z]);
        (
            geometry::components_of_jacobian(&jac_body),
            geometry::raw_components(&perfect, &Baselines::default()),
        )
    }

    /// Samples the whole log.
    pub(super) fn record(&mut self) -> Recording {
        let settings = self.settings;
        let real = &settings.real;
        let mut drift = realism::Drift::new(
            settings.trajectory_seed,
            real.offset_drift_nt,
            1.0 / settings.rate_hz,
        );
        let mut ahrs = realism::Ahrs::new(settings.trajectory_seed, real, settings.rate_hz);
        let n = (settings.duration_s * settings.rate_hz).round() as usize;
        let mut out = Recording {
            t_s: Vec::with_capacity(n),
            b_nt: Vec::with_capacity(n),
            attitude: Vec::with_capacity(n),
            position: Vec::with_capacity(n),
            centre: Vec::new(),
            fd: Vec::new(),
            offset_sum: [Vector3::zeros(); 4],
            housekeeping: Vec::new(),
            core_1hz: Vec::new(),
        };
        let t0 = 1000.0; // instrument clock at the first sample
        // Housekeeping once a second, off the samples' ticks.
        let mut next_record = 0.37;
        for k in 0..n {
            let t = k as f64 / settings.rate_hz;
            let drift_now = drift.step();
            while next_record <= t {
                self.heads.advance(next_record);
                out.housekeeping
                    .push((t0 + next_record, self.heads.reading(next_record)));
                out.core_1hz
                    .push((t0 + next_record, self.heads.advance(next_record)));
                next_record += thermal::RECORD_EVERY_S;
            }
            let core = self.heads.advance(t);
            let mut b = [[0.0; 3]; 4];
            for (i, reading) in b.iter_mut().enumerate() {
                let (r, offset) = self.reading(i, t, &drift_now[i], core[i]);
                *reading = r;
                out.offset_sum[i] += offset;
            }
            let m = self.centre_at(t);
            let reported = ahrs.measure(self.trajectory.at(t - ahrs.lag_s).nav_from_body);
            out.attitude.push(reported.map(|r| {
                let (roll, pitch, yaw) = r.euler_angles();
                [roll, pitch, yaw].map(|a| round_to(a.to_degrees(), 5))
            }));
            out.position.push([
                round_to(m.lat_deg, 8),
                round_to(m.lon_deg, 8),
                round_to(m.alt_m, 3),
            ]);
            if self.ground() {
                let (centre, fd) = self.true_tensor(&m, t);
                out.centre.push(centre);
                out.fd.push(fd);
            }
            out.t_s.push(t0 + t);
            out.b_nt.push(b);
        }
        out
    }

    /// Ground logs: the true total field at the rotation centre (mid-log), and the operator's
    /// reading of it when the settings give one (with its error).
    pub(super) fn site_reading(&mut self) -> (Option<f64>, Option<f64>) {
        let settings = self.settings;
        let total_field_at_centre_nt = self.ground().then(|| {
            let centre = self.trajectory.at(0.0).p_ned_m;
            let mean_t = settings.duration_s / 2.0;
            self.sources.at(&centre, mean_t).norm()
        });
        let site_total_field_nt = match (total_field_at_centre_nt, settings.site_field_error_nt) {
            (Some(f), Some(sigma)) => {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                Some(round_to(f + sigma * z, 1))
            }
            _ => None,
        };
        (total_field_at_centre_nt, site_total_field_nt)
    }

    /// The truth file of the log.
    pub(super) fn truth(self, recorded: Recorded) -> Truth {
        let nominal = Baselines::default();
        let true_b = self.true_baselines;
        let length_ratio = [nominal.x_m / true_b.x_m, nominal.z_m / true_b.z_m];
        let mixing_of = |v: usize| -> [[f64; 3]; 3] {
            let inv = self.matrices[v]
                .try_inverse()
                .expect("a fluxgate matrix is invertible");
            [0, 1, 2].map(|r| [0, 1, 2].map(|c| length_ratio[v] * inv[(r, c)]))
        };
        let p = Component::ALL
            .iter()
            .map(|c| {
                let (n, _) = c.pair();
                let u = c.field_axis();
                (
                    c.name().to_string(),
                    length_ratio[n] / self.matrices[n][(u, u)],
                )
            })
            .collect();
        Truth {
            format: super::TRUTH_FORMAT.to_string(),
            settings: self.settings.clone(),
            earth_field: self.sources.earth,
            fluxgates: self
                .fluxgates
                .iter()
                .zip(&self.matrices)
                .map(|(e, m)| FluxgateTruth {
                    errors: e.clone(),
                    matrix: [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]),
                })
                .collect(),
            p,
            mixing: [
                ("x".to_string(), mixing_of(0)),
                ("z".to_string(), mixing_of(1)),
            ]
            .into_iter()
            .collect(),
            baselines_m: [true_b.x_m, true_b.z_m],
            mean_offset_nt: recorded.mean_offset_nt,
            noise_floor_nt_m: std::f64::consts::SQRT_2 * self.settings.noise_nt / nominal.x_m,
            dipoles: self.sources.dipoles,
            layers: self.sources.layers,
            first_reading_nt: recorded.first_reading_nt,
            tensor: recorded.tensor,
            total_field_at_centre_nt: recorded.total_field_at_centre_nt,
            thermal: self.thermal.to_vec(),
            core_c: recorded.core_c,
        }
    }
}
