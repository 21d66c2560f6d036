//! Smooth motion of the instrument: the towed bird's rectangle flight (climb, legs joined by
//! banked 90-degree turns, descent, with roll/pitch/yaw swings) and the operator's ground
//! rotation about the instrument centre. Attitude is an analytic function of time with a
//! continuous angular velocity and acceleration, so each fluxgate's delay can be evaluated on the
//! continuous trajectory.

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::field::{Dipole, Layer};
use super::{Kind, Settings};
use crate::geometry::nav_from_body;

/// Site of the simulated airfield.
const SITE_LAT_DEG: f64 = 48.7;
const SITE_LON_DEG: f64 = 126.2;
const SITE_ELEVATION_M: f64 = 250.0;
const EARTH_RADIUS_M: f64 = 6_371_000.0;
const GRAVITY_M_S2: f64 = 9.81;

/// Where the instrument is and how it is turned at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Motion {
    pub nav_from_body: Rotation3<f64>,
    /// Instrument centre, NED from the site origin on the ground, m.
    pub p_ned_m: Vector3<f64>,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

/// A sum of sinusoids, degrees.
#[derive(Debug, Clone)]
struct Swing(Vec<(f64, f64, f64)>); // (amplitude_deg, frequency_hz, phase_rad)

impl Swing {
    fn draw(
        rng: &mut ChaCha8Rng,
        n: usize,
        amp_deg: (f64, f64),
        f_hz: (f64, f64),
        scale: f64,
    ) -> Swing {
        Swing(
            (0..n)
                .map(|_| {
                    (
                        scale * rng.random_range(amp_deg.0..amp_deg.1),
                        rng.random_range(f_hz.0..f_hz.1),
                        rng.random_range(0.0..std::f64::consts::TAU),
                    )
                })
                .collect(),
        )
    }

    fn at(&self, t: f64) -> f64 {
        self.0
            .iter()
            .map(|(a, f, ph)| a * (std::f64::consts::TAU * f * t + ph).sin())
            .sum()
    }
}

/// A smooth step from 0 to 1 over u in [0, 1] whose first three derivatives vanish at both
/// ends, so the bank angle (proportional to the turn rate) starts with continuous rate and
/// acceleration.
fn smooth_step(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * u * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u * u * u)
}

/// How far an aircraft at `speed_m_s` climbs towards `altitude_m` in `climb_s` (the climb's
/// course a [`smooth_step`]): all the way when that is flyable, else as far as a climb of at
/// most 30 m/s whose angle changes by at most a degree a second goes (a 10 s log climbed
/// 1000 m at 88 degrees). Logs of ten minutes or more climb all the way.
fn climb_m(altitude_m: f64, climb_s: f64, speed_m_s: f64) -> f64 {
    // The steepest rate of the course, per metre climbed over its duration.
    let peak = smooth_step_rate(0.5);
    let angle = (1.0 * climb_s / 2.0)
        .to_radians()
        .min(std::f64::consts::FRAC_PI_4);
    let rate = (speed_m_s * angle.tan()).min(30.0);
    altitude_m.min(rate * climb_s / peak)
}

/// Rate of [`smooth_step`] with respect to u.
fn smooth_step_rate(u: f64) -> f64 {
    if !(0.0..=1.0).contains(&u) {
        return 0.0;
    }
    let v = u * (1.0 - u);
    140.0 * v * v * v
}

#[derive(Debug, Clone)]
struct Flight {
    speed_m_s: f64,
    altitude_m: f64,
    /// How far the log climbs to `altitude_m` (and descends from it): all of it in a log of
    /// ten minutes or more, less in a shorter one, which begins part way up ([`climb_m`]).
    climbed_m: f64,
    climb_s: f64,
    descent_start_s: f64,
    leg_s: f64,
    turn_s: f64,
    heading0_rad: f64,
    turns: bool,
    roll: Swing,
    pitch: Swing,
    yaw: Swing,
    /// North, East of the track every `track_dt_s`, integrated from the heading.
    track: Vec<[f64; 2]>,
    track_dt_s: f64,
}

impl Flight {
    /// Heading without swings, and its rate. The rectangle goes on through the descent, so no
    /// turn is cut short.
    fn heading(&self, t: f64) -> (f64, f64) {
        if !self.turns || t < self.climb_s {
            return (self.heading0_rad, 0.0);
        }
        let tc = t - self.climb_s;
        let lap = self.leg_s + self.turn_s;
        let n = (tc / lap).floor();
        let u = (tc - n * lap - self.leg_s) / self.turn_s;
        let quarter = std::f64::consts::FRAC_PI_2;
        (
            self.heading0_rad + quarter * (n + smooth_step(u)),
            quarter * smooth_step_rate(u) / self.turn_s,
        )
    }

    /// Altitude above ground and climb rate.
    fn height(&self, t: f64) -> (f64, f64) {
        let start = self.altitude_m - self.climbed_m;
        if t < self.descent_start_s {
            let u = t / self.climb_s;
            (
                start + self.climbed_m * smooth_step(u),
                self.climbed_m * smooth_step_rate(u) / self.climb_s,
            )
        } else {
            let u = (t - self.descent_start_s) / self.climb_s;
            (
                start + self.climbed_m * (1.0 - smooth_step(u)),
                -self.climbed_m * smooth_step_rate(u) / self.climb_s,
            )
        }
    }

    fn at(&self, t: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let (heading, rate) = self.heading(t);
        let (h, climb) = self.height(t);
        let bank = (self.speed_m_s * rate / GRAVITY_M_S2).atan();
        let climb_angle = (climb / self.speed_m_s).atan();
        let roll = bank + self.roll.at(t).to_radians();
        let pitch = climb_angle + self.pitch.at(t).to_radians();
        let yaw = heading + self.yaw.at(t).to_radians();
        let x = (t / self.track_dt_s).clamp(0.0, (self.track.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.track.len().saturating_sub(2));
        let f = x - i as f64;
        let [n0, e0] = self.track[i];
        let [n1, e1] = self.track[(i + 1).min(self.track.len() - 1)];
        (
            nav_from_body(roll, pitch, yaw),
            Vector3::new(n0 + f * (n1 - n0), e0 + f * (e1 - e0), -h),
        )
    }
}

#[derive(Debug, Clone)]
struct Ground {
    yaw_rate_rad_s: f64,
    yaw0_rad: f64,
    pitch_amp_rad: f64,
    pitch_period_s: f64,
    roll_amp_rad: f64,
    roll_period_s: f64,
    roll_phase_rad: f64,
    wobble: [Swing; 3],
    height_m: f64,
}

impl Ground {
    fn at(&self, t: f64) -> Rotation3<f64> {
        let tau = std::f64::consts::TAU;
        let yaw = self.yaw0_rad + self.yaw_rate_rad_s * t + self.wobble[2].at(t).to_radians();
        let pitch = self.pitch_amp_rad * (tau * t / self.pitch_period_s).sin()
            + self.wobble[1].at(t).to_radians();
        let roll = self.roll_amp_rad * (tau * t / self.roll_period_s + self.roll_phase_rad).sin()
            + self.wobble[0].at(t).to_radians();
        nav_from_body(roll, pitch, yaw)
    }
}

#[derive(Debug, Clone)]
enum Path {
    Flight(Flight),
    Ground(Ground),
}

/// The simulated motion over a whole log.
#[derive(Debug, Clone)]
pub struct Trajectory {
    path: Path,
}

impl Trajectory {
    /// Draws a trajectory of the settings' kind.
    pub fn draw(s: &Settings, rng: &mut ChaCha8Rng) -> Trajectory {
        let scale = s.motion_scale;
        let path = match s.kind {
            Kind::Flight => {
                let climb_s = (s.duration_s / 8.0).min(120.0);
                let mut f = Flight {
                    speed_m_s: 40.0,
                    altitude_m: 1000.0,
                    climbed_m: climb_m(1000.0, climb_s, 40.0),
                    climb_s,
                    descent_start_s: s.duration_s - climb_s,
                    leg_s: rng.random_range(50.0..70.0),
                    turn_s: rng.random_range(14.0..20.0),
                    heading0_rad: rng.random_range(0.0..std::f64::consts::TAU),
                    turns: scale > 0.0,
                    roll: Swing::draw(rng, 3, (0.5, 2.0), (0.05, 0.5), scale),
                    pitch: Swing::draw(rng, 3, (0.5, 1.5), (0.05, 0.5), scale),
                    yaw: Swing::draw(rng, 3, (0.5, 2.0), (0.05, 0.3), scale),
                    track: Vec::new(),
                    track_dt_s: 0.1,
                };
                let steps = (s.duration_s / f.track_dt_s).ceil() as usize + 2;
                let mut p = [0.0, 0.0];
                f.track.push(p);
                for k in 1..steps {
                    let t = (k as f64 - 0.5) * f.track_dt_s;
                    let (heading, _) = f.heading(t);
                    p[0] += f.speed_m_s * heading.cos() * f.track_dt_s;
                    p[1] += f.speed_m_s * heading.sin() * f.track_dt_s;
                    f.track.push(p);
                }
                Path::Flight(f)
            }
            Kind::Ground => Path::Ground(Ground {
                yaw_rate_rad_s: scale * rng.random_range(2.5..4.0) * std::f64::consts::TAU
                    / s.duration_s.max(1.0),
                yaw0_rad: rng.random_range(0.0..std::f64::consts::TAU),
                pitch_amp_rad: scale * rng.random_range(55.0f64..75.0).to_radians(),
                pitch_period_s: rng.random_range(35.0..55.0),
                roll_amp_rad: scale * rng.random_range(45.0f64..70.0).to_radians(),
                roll_period_s: rng.random_range(20.0..33.0),
                roll_phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
                wobble: [0; 3].map(|_| Swing::draw(rng, 2, (0.3, 1.5), (0.2, 0.8), scale.max(0.2))),
                height_m: 1.0,
            }),
        };
        Trajectory { path }
    }

    /// Motion at time `t_s` from the start of the log.
    pub fn at(&self, t_s: f64) -> Motion {
        let (nav_from_body, p_ned_m) = match &self.path {
            Path::Flight(f) => f.at(t_s),
            Path::Ground(g) => (g.at(t_s), Vector3::new(0.0, 0.0, -g.height_m)),
        };
        let lat0 = SITE_LAT_DEG.to_radians();
        Motion {
            nav_from_body,
            p_ned_m,
            lat_deg: SITE_LAT_DEG + (p_ned_m.x / EARTH_RADIUS_M).to_degrees(),
            lon_deg: SITE_LON_DEG + (p_ned_m.y / (EARTH_RADIUS_M * lat0.cos())).to_degrees(),
            alt_m: SITE_ELEVATION_M - p_ned_m.z,
        }
    }
}

/// A deep, strong source under the airfield: gradients of a few nT/m near the ground that fade
/// to pT/m at altitude.
pub fn airfield_anomaly() -> Dipole {
    Dipole {
        position_m: [0.0, 0.0, 300.0],
        moment_am2: [1.0e7, -0.5e7, 4.0e7],
    }
}

/// Near-surface geology along the whole track: tens of nT/m at the ground, fading within a few
/// hundred metres, so climb and descent are unusable for stage 1 and must be left out.
pub fn surface_layers(rng: &mut ChaCha8Rng) -> Vec<Layer> {
    [(150.0, 15.0), (400.0, 10.0)]
        .map(|(wavelength_m, gradient)| Layer {
            wavelength_m,
            strike_deg: rng.random_range(0.0..360.0),
            phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
            depth_m: 5.0,
            gradient_at_ground_nt_m: gradient,
        })
        .to_vec()
}

/// Buried dipoles of a ground site, 0.3-1.5 m deep, scaled so that the gradient at the
/// instrument centre is 150-400 nT/m (C_T).
pub fn ground_dipoles(site_seed: u64, trajectory: &Trajectory) -> Vec<Dipole> {
    let mut rng = ChaCha8Rng::seed_from_u64(site_seed ^ 0xD1_90_1E);
    let mut dipoles: Vec<Dipole> = (0..3)
        .map(|_| {
            let dir = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            let m = dir * rng.random_range(0.5..2.0);
            Dipole {
                position_m: [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.3..1.5),
                ],
                moment_am2: [m.x, m.y, m.z],
            }
        })
        .collect();
    let centre = trajectory.at(0.0).p_ned_m;
    let jac = dipoles
        .iter()
        .fold(nalgebra::Matrix3::zeros(), |j, d| j + d.jacobian(&centre));
    let target = rng.random_range(150.0..400.0);
    let k = target / jac.norm();
    for d in &mut dipoles {
        d.moment_am2 = d.moment_am2.map(|v| v * k);
    }
    dipoles
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flight_attitude_rate_is_continuous_through_a_turn() {
        let s = Settings::new(Kind::Flight, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let tr = Trajectory::draw(&s, &mut rng);
        // Numerical angular rate over the whole flight changes smoothly: no jump between
        // neighbouring 25 ms steps larger than a bound set by the swings and the turns.
        let dt = 0.025;
        let mut last_rate: Option<f64> = None;
        let mut t = 0.0;
        while t < s.duration_s {
            let a = tr.at(t).nav_from_body;
            let b = tr.at(t + dt).nav_from_body;
            let rate = (a.inverse() * b).angle() / dt;
            if let Some(r) = last_rate {
                assert!(
                    (rate - r).abs() < 0.02,
                    "rate jumps at t = {t}: {r} -> {rate}"
                );
            }
            last_rate = Some(rate);
            t += dt;
        }
    }

    /// A short flight is flyable: a log of ten minutes or more climbs all 1000 m, a shorter
    /// one begins part way up, and none pitches beyond what the climb's angle and the swings
    /// give (a 10 s log pitched to 87 degrees in half a second).
    #[test]
    fn a_short_flight_climbs_only_as_steeply_as_an_aircraft_can() {
        for (duration_s, climbed) in [
            (600.0, 1000.0),
            (900.0, 1000.0),
            (120.0, 36.0),
            (10.0, 0.25),
        ] {
            let mut s = Settings::new(Kind::Flight, 3);
            s.duration_s = duration_s;
            let tr = Trajectory::draw(&s, &mut ChaCha8Rng::seed_from_u64(1));
            let Path::Flight(f) = &tr.path else {
                unreachable!("a flight's path")
            };
            assert!(
                (f.climbed_m - climbed).abs() <= 0.05 * climbed,
                "{duration_s} s: {} m",
                f.climbed_m
            );
            let steepest = (0..(duration_s * 40.0) as usize)
                .map(|k| f.height(k as f64 / 40.0).1.abs())
                .fold(0.0, f64::max);
            assert!(steepest <= 30.0 + 1e-9, "{duration_s} s: {steepest} m/s");
        }
    }
}
