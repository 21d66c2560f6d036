//! Temperature, as real fluxgates feel it and the solver does not model (docs/METHOD.md,
//! "Temperature, and the directions the flight never saw"): every axis of every fluxgate has
//! its own scale and offset temperature coefficient and a small quadratic term (datasheet
//! magnitudes); each head's temperature sensor reads its housing, whose temperature differs
//! from head to head and moves between and within logs (the flight cold, the ground warming
//! in the sun, the survey in between), while the core that the fluxgate's reading depends on
//! lags the housing by minutes and starts each log off its equilibrium.
//!
//! Draws come from their own streams (the instrument's from its seed, the log's from the
//! trajectory seed), so the rest of the simulation is the same with and without them.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::Kind;
use crate::log::temperature::HEADS;

/// The temperature the drawn scales and offsets hold at (the datasheet's), degrees C.
pub const DATASHEET_C: f64 = 20.0;

/// The magnitudes of the temperature effects (sd per axis unless said).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Thermal {
    /// Scale temperature coefficient, ppm per degree.
    pub scale_ppm_per_c: f64,
    /// Offset temperature coefficient, nT per degree.
    pub offset_nt_per_c: f64,
    /// Quadratic scale term, ppm per degree squared.
    pub scale_ppm_per_c2: f64,
    /// Quadratic offset term, nT per degree squared.
    pub offset_nt_per_c2: f64,
    /// How long the core lags its head's sensor (first order), s.
    pub core_lag_s: f64,
    /// How much each head's lag differs from it (relative sd: heads of one make, mounted alike).
    pub core_lag_spread: f64,
    /// Each head's own departure from the instrument's temperature where it is mounted (the
    /// same in every log), degrees sd.
    pub head_spread_c: f64,
    /// ... and how much it changes from log to log, degrees sd.
    pub log_spread_c: f64,
    /// ... and in the sun on the ground (one side of the cross warmer), degrees sd.
    pub sun_spread_c: f64,
    /// How much each head's warming or cooling differs from the others' (relative sd: heads of
    /// one make, mounted alike).
    pub rate_spread: f64,
    /// The sensor's white noise, degrees.
    pub sensor_noise_c: f64,
    /// What the sensor's readings are rounded to, degrees (0.01; a DS18B20-like sensor 0.0625,
    /// many 0.1).
    #[serde(skip_serializing_if = "is_usual_resolution")]
    pub sensor_resolution_c: f64,
    /// Through how many equal first-order stages the core follows its housing (1: a
    /// first-order lag, as the solver models it; more: the same mean delay with a later, steeper
    /// start, as a core inside layers of potting and housing follows).
    #[serde(skip_serializing_if = "is_first_order")]
    pub core_stages: u32,
    /// Whether the instrument sends its heads' temperatures (an older one does not).
    pub logged: bool,
    /// Whether each head's sensor reads its core's temperature instead of its housing's (no
    /// real sensor does: a diagnostic of what SPEC 4's formula, which takes the sensor's
    /// temperature, cannot follow while the heads warm or cool).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub sensors_read_cores: bool,
}

impl Default for Thermal {
    /// A good commercial fluxgate (docs/METHOD.md: 5-20 ppm and 0.05-0.2 nT per degree).
    fn default() -> Self {
        Thermal {
            scale_ppm_per_c: 10.0,
            offset_nt_per_c: 0.1,
            scale_ppm_per_c2: 0.01,
            offset_nt_per_c2: 0.0005,
            core_lag_s: 150.0,
            core_lag_spread: 0.05,
            head_spread_c: 0.2,
            log_spread_c: 0.1,
            sun_spread_c: 0.4,
            rate_spread: 0.05,
            sensor_noise_c: 0.02,
            sensor_resolution_c: USUAL_RESOLUTION_C,
            core_stages: 1,
            logged: true,
            sensors_read_cores: false,
        }
    }
}

/// The sensors' usual resolution, degrees (a truth file without one had it).
const USUAL_RESOLUTION_C: f64 = 0.01;

fn is_usual_resolution(c: &f64) -> bool {
    *c == USUAL_RESOLUTION_C
}

fn is_first_order(n: &u32) -> bool {
    *n == 1
}

impl Thermal {
    /// No temperature effect (the sensors still report).
    pub fn none() -> Self {
        Thermal {
            scale_ppm_per_c: 0.0,
            offset_nt_per_c: 0.0,
            scale_ppm_per_c2: 0.0,
            offset_nt_per_c2: 0.0,
            core_lag_s: 0.0,
            ..Thermal::default().alike()
        }
    }
}

impl Thermal {
    /// The same with every head at the instrument's one temperature, warming alike, its core
    /// at one lag: no difference between heads of any kind but each sensor's own noise (a
    /// diagnostic: what is left when the split of a pair's terms between its heads does not
    /// matter).
    pub fn alike(self) -> Self {
        Thermal {
            core_lag_spread: 0.0,
            head_spread_c: 0.0,
            log_spread_c: 0.0,
            sun_spread_c: 0.0,
            rate_spread: 0.0,
            ..self
        }
    }
}

/// One head's temperature behaviour (the truth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeadThermal {
    /// Each axis's scale change per degree from [`DATASHEET_C`] (relative).
    pub scale_per_c: [f64; 3],
    /// ... per degree squared.
    pub scale_per_c2: [f64; 3],
    /// Each axis's offset change per degree, nT.
    #[serde(rename = "offset_nT_per_C")]
    pub offset_nt_per_c: [f64; 3],
    /// ... per degree squared, nT.
    #[serde(rename = "offset_nT_per_C2")]
    pub offset_nt_per_c2: [f64; 3],
    /// How long the core lags the sensor, s.
    pub core_lag_s: f64,
    /// Where it is mounted: its own departure from the instrument's temperature, degrees.
    #[serde(default, rename = "mounted_C")]
    pub mounted_c: f64,
}

impl HeadThermal {
    /// Each axis's relative scale change at core temperature `c` (0 at the datasheet's).
    pub fn scale_change(&self, c: f64) -> [f64; 3] {
        let d = c - DATASHEET_C;
        std::array::from_fn(|a| self.scale_per_c[a] * d + self.scale_per_c2[a] * d * d)
    }

    /// Each axis's offset change at core temperature `c`, nT.
    pub fn offset_change_nt(&self, c: f64) -> [f64; 3] {
        let d = c - DATASHEET_C;
        std::array::from_fn(|a| self.offset_nt_per_c[a] * d + self.offset_nt_per_c2[a] * d * d)
    }

    /// What a linear model of the reading at `reference_c` sees, per axis: the reading made
    /// at core temperature `c` and brought back to `reference_c` is `T - a (c - ref) T - b (c -
    /// ref)` to first order; returns `(a, b)` with `offset_nt` the axis's own offset.
    pub fn linear_at(&self, reference_c: f64, offset_nt: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
        let h = 0.01;
        let s = |c: f64| self.scale_change(c);
        let o = |c: f64| self.offset_change_nt(c);
        let (s0, sp, sm) = (s(reference_c), s(reference_c + h), s(reference_c - h));
        let (o0, op, om) = (o(reference_c), o(reference_c + h), o(reference_c - h));
        let a: [f64; 3] = std::array::from_fn(|i| (sp[i] - sm[i]) / (2.0 * h) / (1.0 + s0[i]));
        let b =
            std::array::from_fn(|i| (op[i] - om[i]) / (2.0 * h) - a[i] * (offset_nt[i] + o0[i]));
        (a, b)
    }
}

fn stream(seed: u64, salt: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E6C_63D0_676A_9A99) ^ salt)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// The four heads of the instrument `seed`.
pub fn draw(seed: u64, t: &Thermal) -> [HeadThermal; HEADS] {
    let mut rng = stream(seed, 0x7E4D);
    let lag = t.core_lag_s.max(0.0);
    [0; HEADS].map(|_| HeadThermal {
        scale_per_c: [0; 3].map(|_| 1e-6 * t.scale_ppm_per_c * normal(&mut rng)),
        scale_per_c2: [0; 3].map(|_| 1e-6 * t.scale_ppm_per_c2 * normal(&mut rng)),
        offset_nt_per_c: [0; 3].map(|_| t.offset_nt_per_c * normal(&mut rng)),
        offset_nt_per_c2: [0; 3].map(|_| t.offset_nt_per_c2 * normal(&mut rng)),
        core_lag_s: lag * (1.0 + t.core_lag_spread * normal(&mut rng)).max(0.5),
        mounted_c: t.head_spread_c * normal(&mut rng),
    })
}

/// How the instrument's temperature moves over one log: from `start_c` towards `environment_c`
/// with the time constant `time_constant_s`, the change having begun some time before the log
/// started (the instrument carried into the sun, the climb).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    #[serde(rename = "start_C")]
    pub start_c: f64,
    #[serde(rename = "environment_C")]
    pub environment_c: f64,
    pub time_constant_s: f64,
}

impl Profile {
    /// The usual conditions of a log: the calibration flight cold (at 1,000 m and more), the
    /// ground rotation warming in the sun, the survey (low level, or a site for validation) in
    /// between.
    pub fn usual(kind: Kind, survey: bool) -> Profile {
        match (kind, survey) {
            (Kind::Flight, false) => Profile {
                start_c: 10.0,
                environment_c: -2.0,
                time_constant_s: 900.0,
            },
            (Kind::Ground, false) => Profile {
                start_c: 16.0,
                environment_c: 26.0,
                time_constant_s: 600.0,
            },
            (_, true) => Profile {
                start_c: 10.5,
                environment_c: 11.5,
                time_constant_s: 1800.0,
            },
        }
    }
}

/// One head's temperatures through a log.
#[derive(Debug, Clone)]
struct HeadProcess {
    /// The head's own departure from the instrument's temperature, degrees.
    own_c: f64,
    /// Its rate relative to the instrument's.
    rate: f64,
    /// A slow wobble: amplitude, period, phase.
    wobble: (f64, f64, f64),
    /// How long before the log's start the change began, s.
    began_s: f64,
    lag_s: f64,
}

/// The heads' temperatures over a log: housing (what each sensor reads) and core (what each
/// fluxgate's reading depends on), evaluated in time order.
pub struct Heads {
    profile: Profile,
    heads: [HeadProcess; HEADS],
    /// Each core's temperature at `t_s`.
    core: [f64; HEADS],
    /// The stages between housing and core at `t_s`, housing side first (none for a
    /// first-order lag).
    between: Vec<[f64; HEADS]>,
    t_s: f64,
    rng: ChaCha8Rng,
    noise_c: f64,
    /// Readings are whole multiples of this, degrees.
    resolution_c: f64,
    /// The sensors read the cores ([`Thermal::sensors_read_cores`]).
    reads_core: bool,
}

/// A housekeeping record every this many seconds.
pub const RECORD_EVERY_S: f64 = 1.0;

impl Heads {
    /// The heads of instrument `heads` in a log (`seed`: the log's), with `t` the magnitudes;
    /// `sun`: on the ground in the sun, out of the bird.
    pub fn new(
        heads: &[HeadThermal; HEADS],
        profile: Profile,
        t: &Thermal,
        seed: u64,
        sun: bool,
    ) -> Heads {
        let mut rng = stream(seed, 0x4EA7);
        let began_s = rng.random_range(0.0..240.0);
        let procs = std::array::from_fn(|i| {
            let own_c = heads[i].mounted_c
                + t.log_spread_c * normal(&mut rng)
                + if sun {
                    t.sun_spread_c * normal(&mut rng)
                } else {
                    0.0
                };
            let rate = (1.0 + t.rate_spread * normal(&mut rng)).max(0.2);
            let amp = if t.log_spread_c > 0.0 { 0.03 } else { 0.0 };
            HeadProcess {
                own_c,
                rate,
                wobble: (
                    amp,
                    rng.random_range(150.0..500.0),
                    rng.random_range(0.0..std::f64::consts::TAU),
                ),
                began_s,
                lag_s: heads[i].core_lag_s,
            }
        });
        let mut this = Heads {
            profile,
            heads: procs,
            core: [0.0; HEADS],
            between: Vec::new(),
            t_s: 0.0,
            rng: stream(seed, 0x5E45),
            noise_c: t.sensor_noise_c,
            resolution_c: t.sensor_resolution_c,
            reads_core: t.sensors_read_cores,
        };
        // Before the change began the head sat at its start temperature, core and housing
        // alike; run the cores through the time since.
        let start = -began_s;
        this.core = std::array::from_fn(|i| this.housing(i, start));
        this.between = vec![this.core; t.core_stages.max(1) as usize - 1];
        this.t_s = start;
        this.advance(0.0);
        this
    }

    /// Head `i`'s housing temperature at `t_s` (log time from its first sample).
    pub fn housing(&self, i: usize, t_s: f64) -> f64 {
        let p = &self.profile;
        let h = &self.heads[i];
        let since = (t_s + h.began_s).max(0.0);
        let approach = (-(since * h.rate) / p.time_constant_s.max(1.0)).exp();
        let (amp, period, phase) = h.wobble;
        let wobble = amp * ((std::f64::consts::TAU * t_s / period + phase).sin() - phase.sin());
        p.environment_c + (p.start_c - p.environment_c) * approach + h.own_c + wobble
    }

    /// Moves the cores on to `t_s` (not before the last time) and returns their temperatures.
    pub fn advance(&mut self, t_s: f64) -> [f64; HEADS] {
        const STEP_S: f64 = 0.5;
        while self.t_s < t_s {
            let dt = (t_s - self.t_s).min(STEP_S);
            let mid = self.t_s + 0.5 * dt;
            let stages = self.between.len() + 1;
            for i in 0..HEADS {
                let lag = self.heads[i].lag_s;
                if lag <= 0.0 {
                    self.core[i] = self.housing(i, self.t_s + dt);
                    continue;
                }
                // Each stage follows the one before it (at the middle of the step), with
                // an equal share of the lag.
                let decay = (-dt * stages as f64 / lag).exp();
                let mut input = self.housing(i, mid);
                for stage in &mut self.between {
                    let before = stage[i];
                    stage[i] = input + (before - input) * decay;
                    input = 0.5 * (before + stage[i]);
                }
                self.core[i] = input + (self.core[i] - input) * decay;
            }
            self.t_s += dt;
        }
        self.core
    }

    /// What the sensors report at `t_s`: each housing (or core, [`Thermal::sensors_read_cores`])
    /// with the sensor's noise, rounded to the sensor's resolution.
    pub fn reading(&mut self, t_s: f64) -> [f64; HEADS] {
        let core = if self.reads_core {
            Some(self.advance(t_s))
        } else {
            None
        };
        // A resolution of 1/n degrees as a division by n, so that 0.01 gives exactly the
        // readings it always gave (and 0.0625 sixteenths).
        let per_degree = 1.0 / self.resolution_c;
        let whole = per_degree.round();
        std::array::from_fn(|i| {
            let v = core.map_or_else(|| self.housing(i, t_s), |c| c[i])
                + self.noise_c * normal(&mut self.rng);
            if (per_degree - whole).abs() < 1e-9 * whole {
                (v * whole).round() / whole
            } else {
                (v / self.resolution_c).round() * self.resolution_c
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_core_lags_the_housing_and_the_heads_differ() {
        let t = Thermal::default();
        let heads = draw(3, &t);
        let mut h = Heads::new(&heads, Profile::usual(Kind::Ground, false), &t, 9, true);
        let start: Vec<f64> = (0..HEADS).map(|i| h.housing(i, 0.0)).collect();
        let core0 = h.advance(0.0);
        let core = h.advance(300.0);
        for i in 0..HEADS {
            let housing = h.housing(i, 300.0);
            // Warming in the sun: by several degrees over five minutes, the core behind.
            assert!(housing - start[i] > 2.0, "{i}: {start:?} -> {housing}");
            assert!(
                core[i] < housing - 0.5,
                "{i}: core {} housing {housing}",
                core[i]
            );
            assert!(core0[i] <= start[i] + 1e-9);
        }
        let spread = start.iter().cloned().fold(f64::MIN, f64::max)
            - start.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 0.1, "{start:?}");
        // Heads alike: one temperature and one core for all, in the sun as in the bird.
        let t = Thermal::default().alike();
        let heads = draw(3, &t);
        let mut h = Heads::new(&heads, Profile::usual(Kind::Ground, false), &t, 9, true);
        let core = h.advance(300.0);
        for i in 1..HEADS {
            assert_eq!(h.housing(i, 300.0), h.housing(0, 300.0));
            assert_eq!(core[i], core[0]);
        }
        // The linear model at a reference brings a reading back to it.
        let (a, _) = heads[0].linear_at(20.0, &[0.0; 3]);
        assert!((a[0] - heads[0].scale_per_c[0]).abs() < 1e-12);
    }

    #[test]
    fn a_core_of_several_stages_starts_later_and_sensors_read_to_their_resolution() {
        let one = Thermal::default().alike();
        let three = Thermal {
            core_stages: 3,
            ..one.clone()
        };
        let heads = draw(3, &one);
        let profile = Profile::usual(Kind::Ground, false);
        let mut a = Heads::new(&heads, profile, &one, 9, true);
        let mut b = Heads::new(&heads, profile, &three, 9, true);
        // The same housing; the three-stage core behind the first-order one early on (its
        // start is later), both behind the housing.
        let (ca, cb) = (a.advance(60.0)[0], b.advance(60.0)[0]);
        let housing = a.housing(0, 60.0);
        assert_eq!(housing, b.housing(0, 60.0));
        assert!(cb < ca && ca < housing, "{cb} {ca} {housing}");
        // Long after a change, the same mean delay: both within a tenth of a degree.
        let (ca, cb) = (a.advance(3000.0)[0], b.advance(3000.0)[0]);
        assert!((ca - cb).abs() < 0.1, "{ca} {cb}");
        // Readings: whole hundredths as always, or whole tenths.
        let tenths = Thermal {
            sensor_resolution_c: 0.1,
            ..one.clone()
        };
        let mut h = Heads::new(
            &heads,
            Profile::usual(Kind::Ground, false),
            &tenths,
            9,
            true,
        );
        for t in [0.0, 100.0, 200.0] {
            for r in h.reading(t) {
                assert!(((r * 10.0).round() - r * 10.0).abs() < 1e-9, "{r}");
            }
        }
        let mut h = Heads::new(&heads, Profile::usual(Kind::Ground, false), &one, 9, true);
        let r = h.reading(100.0)[0];
        assert_eq!(r, (r * 100.0).round() / 100.0);
    }

    #[test]
    fn sensors_that_read_the_cores_report_them_and_leave_the_housings_alone() {
        let usual = Thermal::default();
        let cores = Thermal {
            sensors_read_cores: true,
            ..usual.clone()
        };
        let heads = draw(5, &usual);
        let profile = Profile::usual(Kind::Ground, false);
        let mut a = Heads::new(&heads, profile, &usual, 9, true);
        let mut b = Heads::new(&heads, profile, &cores, 9, true);
        for t in [0.0, 100.0, 300.0] {
            let (ra, rb) = (a.reading(t), b.reading(t));
            let core = b.advance(t);
            for i in 0..HEADS {
                // The same housing and core whatever the sensors read; warming in the sun, the
                // core is tenths of a degree behind, and each sensor reads its own to its
                // noise (0.02 degrees) and resolution.
                assert_eq!(a.housing(i, t), b.housing(i, t));
                assert_eq!(a.advance(t)[i], core[i]);
                assert!(
                    (rb[i] - core[i]).abs() < 0.1,
                    "{t} {i}: {} {}",
                    rb[i],
                    core[i]
                );
                assert!((ra[i] - a.housing(i, t)).abs() < 0.1);
                if t >= 100.0 {
                    assert!(ra[i] - rb[i] > 0.3, "{t} {i}: {} {}", ra[i], rb[i]);
                }
            }
        }
    }
}
