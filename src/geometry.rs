//! The cross of four fluxgates and the six tensor components it measures (SPEC.md section 1):
//! which fluxgates and axis make each component, how the full tensor and its invariant `C_T` are
//! assembled, and the attitude rotation `nav_from_body`.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// Raw readings of the four fluxgates at one sample, `b_nt[i][axis]` in nT.
pub type Fluxgates = [[f64; 3]; 4];

/// Baseline direction of a component.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// Fluxgates 0 and 2, along x.
    X,
    /// Fluxgates 1 and 3, along z.
    Z,
}

/// One of the six measured tensor components `g_uv = dB_u / dv`; written by its name.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Component {
    Gxx,
    Gyx,
    Gzx,
    Gxz,
    Gyz,
    Gzz,
}

impl std::fmt::Display for Component {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Component {
    /// All six, in the order of SPEC.md's table (and of every array indexed by component).
    pub const ALL: [Component; 6] = [
        Component::Gxx,
        Component::Gyx,
        Component::Gzx,
        Component::Gxz,
        Component::Gyz,
        Component::Gzz,
    ];

    /// Position in [`Component::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The name used in files and reports (`gxx`, ...).
    pub fn name(self) -> &'static str {
        ["gxx", "gyx", "gzx", "gxz", "gyz", "gzz"][self.index()]
    }

    /// The name of its scale factor (`p_xx`, ...).
    pub fn scale_name(self) -> &'static str {
        ["p_xx", "p_yx", "p_zx", "p_xz", "p_yz", "p_zz"][self.index()]
    }

    /// Looks a component up by its file name.
    pub fn from_name(name: &str) -> Option<Component> {
        Component::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The fluxgate pair `(n, m)`: `g = (T_n[u] - T_m[u]) / baseline` uncorrected.
    pub fn pair(self) -> (usize, usize) {
        match self.baseline() {
            Baseline::X => (0, 2),
            Baseline::Z => (1, 3),
        }
    }

    /// The field axis `u` (0 = x, 1 = y, 2 = z).
    pub fn field_axis(self) -> usize {
        match self {
            Component::Gxx | Component::Gxz => 0,
            Component::Gyx | Component::Gyz => 1,
            Component::Gzx | Component::Gzz => 2,
        }
    }

    /// Which baseline the component is differenced over.
    pub fn baseline(self) -> Baseline {
        match self {
            Component::Gxx | Component::Gyx | Component::Gzx => Baseline::X,
            Component::Gxz | Component::Gyz | Component::Gzz => Baseline::Z,
        }
    }

    /// The axis letter used in the coefficient file's `field_axis`.
    pub fn field_axis_name(self) -> &'static str {
        ["x", "y", "z"][self.field_axis()]
    }
}

/// The two baselines of an instrument, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Baselines {
    pub x_m: f64,
    pub z_m: f64,
}

impl Default for Baselines {
    fn default() -> Self {
        Baselines { x_m: 0.1, z_m: 0.1 }
    }
}

impl Baselines {
    /// The baseline length of one component.
    pub fn of(&self, c: Component) -> f64 {
        match c.baseline() {
            Baseline::X => self.x_m,
            Baseline::Z => self.z_m,
        }
    }
}

/// The range a baseline must lie in, m: a cross of 1 mm to 10 m (SPEC's is 0.1 m).
pub const BASELINE_RANGE_M: std::ops::RangeInclusive<f64> = 0.001..=10.0;

/// The one rule for a baseline, wherever it comes from (an info message, a coefficient file,
/// the app's settings).
pub fn check_baseline_m(value: f64) -> Result<f64, crate::error::Invalid> {
    if value.is_finite() && BASELINE_RANGE_M.contains(&value) {
        Ok(value)
    } else {
        Err(crate::error::Invalid(format!(
            "a baseline must be between {} and {} m, got {value:e}",
            BASELINE_RANGE_M.start(),
            BASELINE_RANGE_M.end()
        )))
    }
}

/// The six components with no correction at all: `(T_n[u] - T_m[u]) / baseline`.
pub fn raw_components(b_nt: &Fluxgates, baselines: &Baselines) -> [f64; 6] {
    Component::ALL.map(|c| {
        let (n, m) = c.pair();
        let u = c.field_axis();
        (b_nt[n][u] - b_nt[m][u]) / baselines.of(c)
    })
}

/// The full 3x3 tensor assembled from the six components as SPEC.md section 1 lays it out.
pub fn tensor(g: &[f64; 6]) -> Matrix3<f64> {
    let [gxx, gyx, gzx, gxz, gyz, gzz] = *g;
    Matrix3::new(gxx, gyx, gzx, gyx, -(gxx + gzz), gyz, gxz, gyz, gzz)
}

/// The six measured components of a field Jacobian `j[(u, v)] = dB_u / dv`.
pub fn components_of_jacobian(j: &Matrix3<f64>) -> [f64; 6] {
    [
        j[(0, 0)],
        j[(1, 0)],
        j[(2, 0)],
        j[(0, 2)],
        j[(1, 2)],
        j[(2, 2)],
    ]
}

/// The rotation invariant `C_T`: Frobenius norm of [`tensor`], in nT/m.
pub fn ct(g: &[f64; 6]) -> f64 {
    let [gxx, gyx, gzx, gxz, gyz, gzz] = *g;
    let gyy = -(gxx + gzz);
    (gxx * gxx + gyy * gyy + gzz * gzz + 2.0 * gyx * gyx + 2.0 * gyz * gyz + gzx * gzx + gxz * gxz)
        .sqrt()
}

/// How the invariants of one sample move with the six scale factors: `d C_T / d p` and
/// `d curl / d p` at `p`, for stage-1 components `g` (`curl = g_zx - g_xz`, weighted by
/// `curl_weight`). The information model stage 2 fits with and the coverage predicts from.
pub fn invariant_rows(g: &[f64; 6], p: &[f64; 6], curl_weight: f64) -> ([f64; 6], [f64; 6]) {
    let s: [f64; 6] = std::array::from_fn(|i| g[i] * p[i]);
    let ct = ct(&s).max(1e-12);
    let yy = s[0] + s[5]; // -g_yy
    let ct_row = [
        (s[0] + yy) * g[0] / ct,
        2.0 * p[1] * g[1] * g[1] / ct,
        p[2] * g[2] * g[2] / ct,
        p[3] * g[3] * g[3] / ct,
        2.0 * p[4] * g[4] * g[4] / ct,
        (s[5] + yy) * g[5] / ct,
    ];
    let (zx, xz) = (Component::Gzx.index(), Component::Gxz.index());
    let mut curl_row = [0.0; 6];
    curl_row[zx] = curl_weight * g[zx];
    curl_row[xz] = -curl_weight * g[xz];
    (ct_row, curl_row)
}

/// Body-to-North-East-Down rotation `R = Rz(yaw) Ry(pitch) Rx(roll)`, angles in radians.
pub fn nav_from_body(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll)
}

/// Position of fluxgate `i` in the instrument frame (SPEC.md section 1), metres.
pub fn fluxgate_position_m(i: usize, baselines: &Baselines) -> Vector3<f64> {
    match i {
        0 => Vector3::new(baselines.x_m / 2.0, 0.0, 0.0),
        1 => Vector3::new(0.0, 0.0, baselines.z_m / 2.0),
        2 => Vector3::new(-baselines.x_m / 2.0, 0.0, 0.0),
        3 => Vector3::new(0.0, 0.0, -baselines.z_m / 2.0),
        _ => panic!("fluxgate index {i} out of 0..4"),
    }
}

/// How many degrees of longitude make the distance of one degree of latitude at `latitude_deg`
/// (1 / cos latitude, held finite near the poles): the x:y data aspect that draws a
/// longitude/latitude track to scale.
pub fn longitude_per_latitude_degree(latitude_deg: f64) -> f64 {
    1.0 / latitude_deg.to_radians().cos().max(0.05)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensor_layout_round_trips_and_ct_is_frobenius() {
        let g = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let t = tensor(&g);
        // SPEC's layout has the baseline direction v as the row: it is the Jacobian transposed.
        assert_eq!(components_of_jacobian(&t.transpose()), g);
        assert!((ct(&g) - t.norm()).abs() < 1e-12);
    }

    #[test]
    fn nav_from_body_is_aerospace_zyx() {
        // Yaw 90 degrees: body x points East.
        let r = nav_from_body(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let x_nav = r * Vector3::x();
        assert!((x_nav - Vector3::y()).norm() < 1e-12);
        // Pitch up 90 degrees: body x points Up (= -Down).
        let r = nav_from_body(0.0, std::f64::consts::FRAC_PI_2, 0.0);
        assert!((r * Vector3::x() + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn a_square_on_the_ground_is_square_in_a_track_drawn_at_that_aspect() {
        // 1 km east and 1 km north at 60 degrees: twice as many degrees east as north.
        let km_per_degree = 111.32;
        let north = 1.0 / km_per_degree;
        let east = 1.0 / (km_per_degree * 60f64.to_radians().cos());
        assert!((east / north - longitude_per_latitude_degree(60.0)).abs() < 1e-9);
        assert_eq!(longitude_per_latitude_degree(0.0), 1.0);
        assert!(longitude_per_latitude_degree(90.0).is_finite());
    }

    #[test]
    fn component_table_matches_spec() {
        let names: Vec<_> = Component::ALL
            .iter()
            .map(|c| (c.name(), c.pair(), c.field_axis_name()))
            .collect();
        assert_eq!(
            names,
            vec![
                ("gxx", (0, 2), "x"),
                ("gyx", (0, 2), "y"),
                ("gzx", (0, 2), "z"),
                ("gxz", (1, 3), "x"),
                ("gyz", (1, 3), "y"),
                ("gzz", (1, 3), "z"),
            ]
        );
    }
}
