//! How well a ground rotation has sampled orientations so far, shared by the terminal recorder
//! and the desktop app: the directions of the instrument's x and z axes (from the AHRS attitude,
//! or the Earth field's direction in the instrument when the attitude is invalid) binned on 100
//! equal-area sections of the sphere (a Fibonacci lattice, as MotionCal uses 100 regions), and,
//! when stage-1 coefficients are known, the uncertainty stage 2 would give the p from the
//! samples so far. The verdict says "enough" or what to do next.

use nalgebra::{Matrix6, Vector3};

use crate::geometry::{self, Fluxgates};

/// Sections of the sphere.
pub const SECTIONS: usize = 100;
/// Cells of the coverage maps ([`Coverage::grid`]) the app and the report draw.
pub const MAP_ROWS: usize = 12;
pub const MAP_COLS: usize = 36;
/// Fraction of the sections the x axis and the z axis must visit when only the sections can
/// judge (no stage-1 coefficients). The z axis (down in the instrument) need not point up: an
/// operator turns the instrument on its side, not upside down, and 35 % is the lower
/// hemisphere and a band above it. (Five-minute simulated rotations reach x 47-84 %,
/// z 37-52 %.)
pub const ENOUGH_FRACTION: [f64; 2] = [0.6, 0.35];
/// The same when the predicted uncertainty of the p judges too: the sections only guard
/// against a prediction from too narrow a rotation.
pub const ENOUGH_FRACTION_WITH_SIGMA: [f64; 2] = [0.4, 0.3];
/// The z axis is not asked to point higher than this above the horizon (NED z = -sin).
const Z_HINT_MAX_UP: f64 = -0.2;
/// Largest predicted relative uncertainty of any p counted as enough.
pub const ENOUGH_SIGMA: f64 = 0.0005;
/// Noise assumed on C_T for the prediction, nT/m (about the noise floor of the cross).
const CT_NOISE_NT_M: f64 = 1.0;
/// Samples of a smooth rotation are not independent; the prediction counts one in this many
/// (stage 2's own inflation for correlated residuals is about this on simulated rotations, where
/// the prediction then lands within 0.9-1.6x of the fit's uncertainty).
const CORRELATION_SAMPLES: f64 = 2.0;

/// The instrument axis a map is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    X,
    Z,
}

impl Axis {
    pub const BOTH: [Axis; 2] = [Axis::X, Axis::Z];

    /// Position in [`Axis::BOTH`] (and in [`Coverage::fractions`]).
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        ["x", "z"][self.index()]
    }
}

/// The verdict shown to the operator.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Enough,
    /// Not yet, with the next motion in words.
    NotYet(String),
}

/// The coverage of a rotation so far.
#[derive(Debug, Clone)]
pub struct Coverage {
    centres: Vec<Vector3<f64>>,
    /// Hits per section for the instrument's x axis and z axis (or the field direction).
    hits: [Vec<u32>; 2],
    /// Hits per section of the field's direction in the instrument, from samples without a
    /// valid attitude: the maps when no sample has one (kept apart, never mixed in).
    field_hits: Vec<u32>,
    attitude_samples: usize,
    jtj: Matrix6<f64>,
    jacobian_samples: usize,
    samples: usize,
}

impl Default for Coverage {
    fn default() -> Self {
        Coverage::new()
    }
}

/// Equal-area sections: the Fibonacci lattice on the unit sphere.
fn fibonacci(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// Where a NED direction points, in words.
fn direction_words(d: &Vector3<f64>) -> String {
    let mut parts = Vec::new();
    let horizontal = (d.x * d.x + d.y * d.y).sqrt();
    if horizontal > 0.35 {
        let ns = if d.x > 0.38 * horizontal {
            "north"
        } else if d.x < -0.38 * horizontal {
            "south"
        } else {
            ""
        };
        let ew = if d.y > 0.38 * horizontal {
            "east"
        } else if d.y < -0.38 * horizontal {
            "west"
        } else {
            ""
        };
        parts.push(format!(
            "{ns}{}{ew}",
            if !ns.is_empty() && !ew.is_empty() {
                "-"
            } else {
                ""
            }
        ));
    }
    if d.z < -0.35 {
        parts.push("up".into());
    } else if d.z > 0.35 {
        parts.push("down".into());
    }
    parts.join(" and ")
}

impl Coverage {
    /// Nothing seen yet.
    pub fn new() -> Coverage {
        Coverage {
            centres: fibonacci(SECTIONS),
            hits: [vec![0; SECTIONS], vec![0; SECTIONS]],
            field_hits: vec![0; SECTIONS],
            attitude_samples: 0,
            jtj: Matrix6::zeros(),
            jacobian_samples: 0,
            samples: 0,
        }
    }

    fn section(&self, d: &Vector3<f64>) -> usize {
        let mut best = 0;
        let mut best_dot = f64::MIN;
        for (i, c) in self.centres.iter().enumerate() {
            let dot = c.dot(d);
            if dot > best_dot {
                best_dot = dot;
                best = i;
            }
        }
        best
    }

    /// Takes one sample: its attitude (when valid), raw readings, and stage-1 components when
    /// stage-1 coefficients are known.
    pub fn add(
        &mut self,
        attitude_deg: Option<[f64; 3]>,
        b_nt: &Fluxgates,
        g_mid: Option<[f64; 6]>,
    ) {
        self.samples += 1;
        match attitude_deg {
            Some(att) => {
                let x = self.section(&Coverage::axis_direction(&att, Axis::X));
                let z = self.section(&Coverage::axis_direction(&att, Axis::Z));
                self.hits[0][x] += 1;
                self.hits[1][z] += 1;
                self.attitude_samples += 1;
            }
            None => {
                // Without attitude: where the Earth's field points in the instrument frame.
                let v = (0..4).fold(Vector3::zeros(), |a, f| a + Vector3::from(b_nt[f]));
                if v.norm() > 0.0 {
                    let s = self.section(&v.normalize());
                    self.field_hits[s] += 1;
                }
            }
        }
        if let Some(g) = g_mid {
            let (ct_row, curl_row) = geometry::invariant_rows(&g, &[1.0; 6], 1.0);
            for row in [ct_row, curl_row] {
                let r = nalgebra::Vector6::from(row);
                self.jtj += r * r.transpose();
            }
            self.jacobian_samples += 1;
        }
    }

    /// Drops the predicted uncertainty (made with other stage-1 coefficients); the maps stay.
    pub fn forget_prediction(&mut self) {
        self.jtj = Matrix6::zeros();
        self.jacobian_samples = 0;
    }

    /// Whether the sections are the instrument's axes in the world (from the attitude, when
    /// any sample has one: a burst of invalid attitude does not change the maps), or the field's
    /// direction in the instrument (no sample with attitude).
    pub fn from_attitude(&self) -> bool {
        self.attitude_samples > 0 || self.samples == 0
    }

    /// Hits per section of one axis, as the maps show them.
    fn hits_of(&self, axis: Axis) -> &[u32] {
        if self.from_attitude() {
            &self.hits[axis.index()]
        } else {
            &self.field_hits
        }
    }

    /// Samples taken.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Fraction of the sections visited, per axis (x, z).
    pub fn fractions(&self) -> [f64; 2] {
        Axis::BOTH.map(|axis| {
            self.hits_of(axis).iter().filter(|&&n| n > 0).count() as f64 / SECTIONS as f64
        })
    }

    /// The largest relative uncertainty of a p that stage 2 would give now, when stage-1
    /// coefficients are known.
    pub fn predicted_sigma(&self) -> Option<f64> {
        if self.jacobian_samples < 10 {
            return None;
        }
        let inv = self.jtj.try_inverse()?;
        let scale = CT_NOISE_NT_M * CORRELATION_SAMPLES.sqrt();
        (0..6)
            .map(|i| inv[(i, i)].max(0.0).sqrt() * scale)
            .reduce(f64::max)
            .filter(|v| v.is_finite())
    }

    /// Progress toward "enough", 0..1: 1 only when the sections are covered and (when it can be
    /// predicted) the p would be well determined.
    pub fn progress(&self) -> f64 {
        let [x, z] = self.fractions();
        let need = self.needed_fractions();
        let sections = (x / need[0]).min(z / need[1]).min(1.0);
        match (self.jacobian_samples > 0, self.predicted_sigma()) {
            (false, _) => sections,
            (true, None) => 0.0,
            (true, Some(s)) => sections.min((ENOUGH_SIGMA / s).min(1.0)),
        }
    }

    /// The section fractions "enough" asks for.
    fn needed_fractions(&self) -> [f64; 2] {
        if self.jacobian_samples > 0 {
            ENOUGH_FRACTION_WITH_SIGMA
        } else {
            ENOUGH_FRACTION
        }
    }

    /// Enough, or the next motion in words.
    pub fn verdict(&self) -> Verdict {
        if self.progress() >= 1.0 {
            return Verdict::Enough;
        }
        let [x, z] = self.fractions();
        let need = self.needed_fractions();
        let axis = if x / need[0] <= z / need[1] {
            Axis::X
        } else {
            Axis::Z
        };
        // The empty section farthest from every visited one.
        let visited: Vec<&Vector3<f64>> = self
            .centres
            .iter()
            .zip(self.hits_of(axis))
            .filter(|(_, n)| **n > 0)
            .map(|(c, _)| c)
            .collect();
        let target = self
            .centres
            .iter()
            .zip(self.hits_of(axis))
            .filter(|(c, n)| **n == 0 && is_asked(axis, c))
            .map(|(c, _)| (c, visited.iter().map(|v| v.dot(c)).fold(f64::MIN, f64::max)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(c, _)| *c);
        match target {
            Some(t) if self.from_attitude() => {
                let name = axis.name();
                Verdict::NotYet(format!(
                    "not yet: turn the instrument so its {name} axis points {}",
                    direction_words(&t)
                ))
            }
            Some(_) => Verdict::NotYet(
                "not yet: tilt and turn the instrument through new orientations (no attitude: judged from the field direction)".into(),
            ),
            None => Verdict::NotYet(
                "not yet: keep rotating, in all orientations, to pin down the scales".into(),
            ),
        }
    }

    /// Whether each cell of an equal-area map of one axis's sections was visited, row by row:
    /// rows from up to down (equally spaced in the vertical component), columns from north
    /// through east, south and west. [`map_position`] places a direction on the same map.
    pub fn grid(&self, axis: Axis, rows: usize, cols: usize) -> Vec<bool> {
        (0..rows * cols)
            .map(|i| {
                let d = cell_direction(i / cols, i % cols, rows, cols);
                self.hits_of(axis)[self.section(&d)] > 0
            })
            .collect()
    }

    /// Whether each cell of the map of [`Coverage::grid`] is a direction the guide asks the axis
    /// to point in (the z axis is never asked to point up: an operator turns the instrument on
    /// its side, not upside down).
    pub fn asked(axis: Axis, rows: usize, cols: usize) -> Vec<bool> {
        (0..rows * cols)
            .map(|i| is_asked(axis, &cell_direction(i / cols, i % cols, rows, cols)))
            .collect()
    }

    /// The map of [`Coverage::grid`] as text: `#` visited, `.` not.
    pub fn map(&self, axis: Axis, rows: usize, cols: usize) -> Vec<String> {
        self.grid(axis, rows, cols)
            .chunks(cols)
            .map(|row| row.iter().map(|&v| if v { '#' } else { '.' }).collect())
            .collect()
    }

    /// The direction the instrument's x or z axis points in, north-east-down,
    /// for an attitude in degrees.
    pub fn axis_direction(attitude_deg: &[f64; 3], axis: Axis) -> Vector3<f64> {
        let [r, p, y] = attitude_deg.map(f64::to_radians);
        let body = if axis == Axis::X {
            Vector3::x()
        } else {
            Vector3::z()
        };
        geometry::nav_from_body(r, p, y) * body
    }
}

/// Whether the guide asks `axis` to point along `d` (north-east-down).
fn is_asked(axis: Axis, d: &Vector3<f64>) -> bool {
    axis == Axis::X || d.z > Z_HINT_MAX_UP
}

/// The direction at the centre of a map cell: rows from up to down (equally spaced in the
/// vertical component), columns from north through east, south and west.
fn cell_direction(row: usize, col: usize, rows: usize, cols: usize) -> Vector3<f64> {
    let z = -1.0 + (2.0 * row as f64 + 1.0) / rows as f64;
    let lon = std::f64::consts::TAU * (col as f64 + 0.5) / cols as f64;
    let h = (1.0 - z * z).sqrt();
    Vector3::new(h * lon.cos(), h * lon.sin(), z)
}

/// Where a north-east-down direction lands on the map of [`Coverage::grid`], as fractions of
/// its width (from north through east) and height (from up to down).
pub fn map_position(d: &Vector3<f64>) -> [f64; 2] {
    let n = d.norm().max(1e-12);
    let lon = d.y.atan2(d.x).rem_euclid(std::f64::consts::TAU);
    [
        lon / std::f64::consts::TAU,
        ((d.z / n).clamp(-1.0, 1.0) + 1.0) / 2.0,
    ]
}

#[cfg(test)]
mod tests;
