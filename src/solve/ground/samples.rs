//! The ground samples every ground model uses ([`GroundSamples`]): the stage-1 components of
//! every sample that has them and, where the attitude is valid, the reference fluxgates moved
//! to the rotation centre; and the gate that refuses a flight given as the ground log, and a
//! rotation too short, too uniform or too small, before any fit.

use nalgebra::{Matrix3, Vector3};

use super::attitude::FrameSample;
use super::settings::Settings;
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::{Corrector, Temperatures};
use crate::geometry::{self, Component};
use crate::log::Log;
use crate::solve::error::{FitError, SolveError};
use crate::solve::statistics::{WhiteNoise, mean_and_std};
use crate::solve::warning::Warning;

/// Fewest samples with a valid attitude for the frame fit.
pub const MIN_ATTITUDE_SAMPLES: usize = 400;

/// The ground samples the ground models use.
#[derive(Debug, Clone, Default)]
pub struct GroundSamples {
    /// Index of each sample in the log.
    pub index: Vec<usize>,
    pub t_s: Vec<f64>,
    /// Stage-1 components.
    pub g_mid: Vec<[f64; 6]>,
    /// The samples with a valid attitude, as the frame fit needs them.
    pub frame: Vec<FrameSample>,
    /// The inverses of stage 1's maps `C_v` of fluxgate m into n's axes (rows of `C_v` = the
    /// m.static of the three components of baseline v): `A_m = C_v^-1 A_n`.
    pub stage1_inverse: [Matrix3<f64>; 2],
    /// White noise of one component, nT/m.
    pub noise_nt_m: f64,
    /// When the log had more samples than the fits take ([`MAX_SAMPLES`]): one usable sample
    /// in how many was kept, of how many usable.
    pub thinned: Option<(usize, usize)>,
    /// Samples within the segments left out for want of a head's temperature.
    pub without_temperature: usize,
}

/// The most ground samples the fits take: a rotation is minutes (a 10-minute one at 40 Hz is
/// 24,000 samples); a longer log is thinned evenly to about this, so that its fits (whose
/// Jacobians hold a row per sample and residual: about 0.5 kB a sample in each of the mixing fit's
/// three copies) stay within memory: a 5-minute rotation at 200 Hz takes one sample in two,
/// and `--batch` stays under 200 MB beside a flight at the solver's budget.
pub const MAX_SAMPLES: usize = 30_000;

/// One sample in how many of `log` a ground fit takes: 1 up to [`MAX_SAMPLES`] samples, more
/// beyond (the ground stage's fits and the joint fit's ground rows thin alike).
pub fn stride(log: &Log) -> usize {
    log.t_s.len().div_ceil(MAX_SAMPLES).max(1)
}

impl GroundSamples {
    /// The warning of a thinned log, if it was.
    pub fn thinned_warning(&self) -> Option<Warning> {
        let (stride, usable) = self.thinned?;
        Some(Warning::Thinned {
            usable,
            stride,
            kept: self.g_mid.len(),
        })
    }
}

fn rotation(att: &[f64; 3]) -> nalgebra::Rotation3<f64> {
    let [roll, pitch, yaw] = att.map(f64::to_radians);
    geometry::nav_from_body(roll, pitch, yaw)
}

/// Largest angle the instrument turned from its first orientation, degrees: from the attitude
/// when the log has enough of it, otherwise from the direction of the Earth's field in the
/// instrument frame (blind to turns about the field itself).
fn rotation_range_deg(log: &Log, index: &[usize], attitude_samples: usize) -> f64 {
    if let Some(att) = &log.attitude_deg
        && attitude_samples >= MIN_ATTITUDE_SAMPLES
    {
        let valid: Vec<nalgebra::Rotation3<f64>> = index
            .iter()
            .filter_map(|&i| att[i].as_ref().map(rotation))
            .collect();
        if let Some(first) = valid.first() {
            let r0 = first.inverse();
            return valid
                .iter()
                .map(|r| (r0 * r).angle().to_degrees())
                .fold(0.0, f64::max);
        }
    }
    let Some(&first) = index.first() else {
        return 0.0;
    };
    let dir = |i: usize| {
        let b = &log.b_nt[i];
        let v = (0..4).fold(Vector3::zeros(), |a, f| a + Vector3::from(b[f]));
        v.normalize()
    };
    let d0 = dir(first);
    index
        .iter()
        .map(|&i| d0.dot(&dir(i)).clamp(-1.0, 1.0).acos().to_degrees())
        .fold(0.0, f64::max)
}

/// The inverses of stage 1's maps `C_v` (rows: the m.static rows of baseline v's components);
/// `None` when one is singular (no real stage 1 gives that).
fn stage1_inverse(stage1: &CoefficientFile) -> Option<[Matrix3<f64>; 2]> {
    let [x, z] = [0, 1].map(|v| {
        let rows: Vec<[f64; 3]> = Component::ALL[3 * v..3 * v + 3]
            .iter()
            .map(|c| stage1.components.get(*c).m.static_row)
            .collect();
        Matrix3::from_fn(|r, c| rows[r][c]).try_inverse()
    });
    Some([x?, z?])
}

/// Gathers the usable ground samples: stage-1 components of every sample that has them and,
/// where the attitude is valid, the reference fluxgates moved to the centre.
pub fn collect_samples(
    log: &Log,
    stage1: &CoefficientFile,
    corrector: &Corrector,
    temperatures: Temperatures,
) -> Result<GroundSamples, FitError> {
    let half = corrector.margin().max(1);
    let baselines = stage1.baselines();
    let mut out = GroundSamples {
        stage1_inverse: stage1_inverse(stage1).ok_or(
            "the stage-1 coefficients map one fluxgate onto the other with a singular matrix",
        )?,
        ..GroundSamples::default()
    };
    let dt = 1.0 / log.sample_rate_hz;
    // A log far longer than a rotation keeps one usable sample in `stride` (all of them go
    // into the noise).
    let stride = stride(log);
    let mut usable = 0usize;
    let mut noise = WhiteNoise::default();
    for seg in &log.segments {
        if seg.len() <= 2 * half {
            continue;
        }
        let samples = &log.b_nt[seg.clone()];
        for k in half..seg.len() - half {
            let i = seg.start + k;
            let g = corrector.unscaled_components(samples, k, temperatures.at(log, i).as_ref());
            if g.iter().any(|v| v.is_nan()) {
                // A head without a temperature: no stage-1 components here.
                out.without_temperature += 1;
                continue;
            }
            noise.push(i, g);
            usable += 1;
            if !(usable - 1).is_multiple_of(stride) {
                continue;
            }
            out.index.push(i);
            out.t_s.push(log.t_s[i]);
            out.g_mid.push(g);
            let Some(Some(att)) = log.attitude_deg.as_ref().map(|a| a[i]) else {
                continue;
            };
            let b = &samples[k];
            let centred = [(0, 0, baselines.x_m), (1, 3, baselines.z_m)].map(|(n, base, d)| {
                Vector3::new(b[n][0], b[n][1], b[n][2])
                    - Vector3::new(g[base], g[base + 1], g[base + 2]) * (d / 2.0)
            });
            let rate = [0, 1].map(|n| {
                let (a, c) = (samples[k - 1][n], samples[k + 1][n]);
                Vector3::new(c[0] - a[0], c[1] - a[1], c[2] - a[2]) / (2.0 * dt)
            });
            out.frame.push(FrameSample {
                sample: out.g_mid.len() - 1,
                t_s: log.t_s[i],
                centred_nt: centred,
                rate_nt_s: rate,
                nav_from_body: rotation(&att),
            });
        }
    }
    // White noise of one component (the mean over the six).
    out.noise_nt_m = noise
        .per_component()
        .map_or(1.0, |n| n.iter().sum::<f64>() / 6.0);
    if stride > 1 {
        out.thinned = Some((stride, usable));
    }
    Ok(out)
}

/// What the ground samples measured before any fit: the mean `C_T` and its spread, and how far
/// the instrument turned.
pub(super) struct Gate {
    pub(super) c_bar: f64,
    pub(super) spread_before: f64,
    pub(super) rotation_deg: f64,
}

/// A ground log whose positions lie this far apart, m, and that moves at a flight's speed, is
/// refused as a flight: the spread keeps a standing instrument with a jittery GNSS receiver (a
/// few metres from one fix to the next, a fast "speed") from being taken for one.
const MAX_GROUND_SPREAD_M: f64 = 200.0;

/// How far apart a log's positions lie, m: the median of their horizontal distances from the
/// median position, one position a second (`None` without positions, or without a finite
/// distance). The median: a rotation whose first minutes were driven to the site, or whose
/// receiver wrote "no fix" as (0, 0) for a while, still stands at one point for most of it.
fn position_spread_m(log: &Log) -> Option<f64> {
    let step = (log.sample_rate_hz.round() as usize).max(1);
    let p: Vec<_> = log.position.as_ref()?.iter().step_by(step).collect();
    if p.is_empty() {
        return None;
    }
    let mid = p.len() / 2;
    let mut lat: Vec<f64> = p.iter().map(|q| q[0]).collect();
    let mut lon: Vec<f64> = p.iter().map(|q| q[1]).collect();
    let lat0 = *lat.select_nth_unstable_by(mid, f64::total_cmp).1;
    let lon0 = *lon.select_nth_unstable_by(mid, f64::total_cmp).1;
    let mut d: Vec<f64> = p
        .iter()
        .map(|&&q| crate::log::horizontal_distance_m([lat0, lon0, 0.0], q))
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return None;
    }
    let k = d.len() / 2;
    Some(*d.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The ground samples, refused when the log moves like a flight, is sampled at another rate
/// than the flight, has too few samples, a field too uniform, or the instrument hardly turned.
pub(super) fn gated_samples(
    log: &Log,
    stage1: &CoefficientFile,
    corrector: &Corrector,
    temperatures: Temperatures,
    settings: &Settings,
) -> Result<(GroundSamples, Gate), SolveError> {
    let where_ = log.source.display();
    if let Some(speed) = crate::solve::stage1::ground_speed_m_s(log)
        && speed >= crate::solve::stage1::MIN_FLIGHT_SPEED_M_S
        && let Some(spread) = position_spread_m(log)
        && spread >= MAX_GROUND_SPREAD_M
    {
        // Said first: a flight's field is uniform at altitude and its rotation small, and the
        // gates below would advise a magnet or more turning.
        return Err(SolveError::Unsolvable(format!(
            "{where_} moves (at {speed:.0} m/s or faster in one second of ten, half its positions over {spread:.0} m from their middle, where a ground rotation stands at one point): it looks like a flight log, not the ground rotation; give the log recorded on the ground"
        )));
    }
    if (log.sample_rate_hz / stage1.sample_rate_hz - 1.0).abs() > 0.01 {
        return Err(SolveError::Unsolvable(format!(
            "{where_} is sampled at {:.3} Hz but the flight at {:.3} Hz; the derivative terms need the same rate",
            log.sample_rate_hz, stage1.sample_rate_hz
        )));
    }
    let samples = collect_samples(log, stage1, corrector, temperatures)
        .map_err(|e| SolveError::failed_fit(&where_, e))?;
    let n = samples.g_mid.len();
    if n < settings.min_samples {
        let why = match samples.without_temperature {
            0 => String::new(),
            k => format!(
                "; {k} more have no temperature for some head (none within {} s of a reading: a head without readings there, or readings taken as none, as the warnings say), which the temperature terms need (--no-temperature fits none)",
                crate::log::temperature::MAX_GAP_S
            ),
        };
        return Err(SolveError::Unsolvable(format!(
            "too few ground samples in {where_}: {n} usable, at least {} needed{why}",
            settings.min_samples
        )));
    }
    let ct_before: Vec<f64> = samples.g_mid.iter().map(geometry::ct).collect();
    let (c_bar, spread_before) = mean_and_std(&ct_before);
    if c_bar < settings.min_ct_nt_m {
        return Err(SolveError::Unsolvable(format!(
            "the ground field in {where_} is too uniform: mean C_T is {c_bar:.1} nT/m, at least {:.0} nT/m is needed; rotate the instrument closer to a magnetic source",
            settings.min_ct_nt_m
        )));
    }
    let rotation_deg = rotation_range_deg(log, &samples.index, samples.frame.len());
    if rotation_deg < settings.min_rotation_deg {
        return Err(SolveError::Unsolvable(format!(
            "too little rotation in {where_}: the instrument turned by at most {rotation_deg:.1} degrees (at least {:.0} needed); turn it through all orientations about its centre",
            settings.min_rotation_deg
        )));
    }
    let gate = Gate {
        c_bar,
        spread_before,
        rotation_deg,
    };
    Ok((samples, gate))
}
