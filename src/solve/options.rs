//! What an operator or a script chooses about a solve, in their own units: every setting
//! `--batch` has, and the app's Settings window shows. One type for both: the command line
//! fills it from its flags, the app keeps it in its settings file, and [`Options::settings`]
//! makes the solver's [`Settings`] from it. The coefficient file's `inputs.settings` (and so the
//! report) holds the values a solve used.
//!
//! Which flight samples are used and the site's total field are not here: they belong to a
//! flight log and a site, and are chosen with them (screen 2, screen 1 and 3; `--min-alt-m`,
//! `--flight-time`, `--total-field-nt`).

use serde::{Deserialize, Serialize};

use super::ground::GroundModel;
use super::joint::measured::MeasuredHead;
use super::settings::Settings;
use super::stage1::Selection;
use crate::error::Invalid;

/// The range a number may take, and what it is, for the words when it is outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub what: &'static str,
    pub min: f64,
    /// Whether `min` itself is outside.
    pub open: bool,
    pub max: f64,
}

impl Bounds {
    pub const fn new(what: &'static str, min: f64, open: bool, max: f64) -> Bounds {
        Bounds {
            what,
            min,
            open,
            max,
        }
    }

    /// `v` when it is inside, else the words that say the range.
    pub fn check(&self, v: f64) -> Result<f64, Invalid> {
        let above = if self.open {
            v > self.min
        } else {
            v >= self.min
        };
        if v.is_finite() && above && v <= self.max {
            Ok(v)
        } else {
            let low = if self.open { "above" } else { "at least" };
            Err(Invalid(format!(
                "{} must be {low} {} and at most {}, got {}",
                self.what,
                self.min,
                self.max,
                crate::decimal::given(v)
            )))
        }
    }

    /// [`Bounds::check`] of a number as typed.
    pub fn parse(&self, text: &str) -> Result<f64, Invalid> {
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| Invalid(format!("{text:?} is not a number")))?;
        self.check(v).map_err(|e| {
            let got = format!("got {}", crate::decimal::given(v));
            Invalid(e.0.replace(&got, &format!("got {text}")))
        })
    }

    /// The range for a slider or a drag value.
    pub fn range(&self) -> std::ops::RangeInclusive<f64> {
        self.min..=self.max
    }
}

pub const P_UNCERTAINTY: Bounds = Bounds::new("a relative uncertainty", 0.0, true, 1.0);
pub const FLUXGATE_SCALE_SD: Bounds = Bounds::new("a scale tolerance", 0.0, true, 0.1);
pub const BASELINE_SD_MM: Bounds = Bounds::new("a baseline uncertainty in mm", 0.0, false, 10.0);
pub const TEMP_SCALE_SD_PPM: Bounds = Bounds::new(
    "a scale temperature coefficient in ppm per degree",
    0.0,
    true,
    1000.0,
);
pub const TEMP_OFFSET_SD_NT: Bounds = Bounds::new(
    "an offset temperature coefficient in nT per degree",
    0.0,
    true,
    100.0,
);
pub const CORE_LAG_S: Bounds = Bounds::new("a lag in seconds", 0.0, false, 3600.0);
pub const HEAD_DIFFERENCE_SD_C: Bounds = Bounds::new(
    "a change of the heads' difference in degrees",
    0.0,
    false,
    10.0,
);
pub const TEMP_CURVATURE_SD_NT: Bounds =
    Bounds::new("a curvature in nT per degree squared", 0.0, false, 1.0);
pub const SURVEY_TEMP_C: Bounds =
    Bounds::new("a head temperature in degrees C", -80.0, false, 150.0);
/// The derivative filter's window (odd), its polynomial order, and the highest derivative
/// order tried: the ranges the command line takes.
pub const SG_WINDOW: std::ops::RangeInclusive<usize> = 3..=1001;
pub const SG_POLYORDER: std::ops::RangeInclusive<usize> = 0..=10;
pub const MAX_ORDER: std::ops::RangeInclusive<usize> = 0..=10;

/// The solve's choices (the command line's flags of the same names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Options {
    /// Highest derivative order tried (`--max-order`).
    pub max_order: usize,
    /// Savitzky-Golay window and polynomial order (`--sg-window`, `--sg-polyorder`).
    pub sg_window: usize,
    pub sg_polyorder: usize,
    /// Largest relative uncertainty of a p accepted for export (`--max-p-uncertainty`).
    pub max_p_uncertainty: f64,
    /// One fluxgate axis's scale tolerance (`--fluxgate-scale-sd`).
    pub fluxgate_scale_sd: f64,
    /// How well the info message's baselines are known, mm (`--baseline-sd-mm`).
    pub baseline_sd_mm: f64,
    pub ground_model: GroundModel,
    /// Whether the heads' temperatures are used when the logs have them (`--no-temperature`).
    pub use_temperature: bool,
    /// The datasheet's range of an axis's scale and offset change per degree, as priors
    /// (`--temp-scale-sd-ppm`, `--temp-offset-sd-nt`).
    pub temp_scale_sd_ppm: f64,
    pub temp_offset_sd_nt: f64,
    /// Each head's temperature terms as measured elsewhere, the priors in place of the
    /// datasheet's range (`--head-terms FILE`, read by [`crate::solve::joint::measured`]).
    pub head_terms: Option<Vec<MeasuredHead>>,
    /// How long the cores lag their sensors, s; `None`: chosen from the logs (`--core-lag-s`).
    pub core_lag_s: Option<f64>,
    /// The survey's expected head temperatures, degrees C (`--survey-temp-c`).
    pub survey_temp_c: Option<[f64; 2]>,
    /// How far each head may stand otherwise to the others in the survey than in the
    /// calibration, degrees (sd), for the survey's sigmas (`--head-difference-sd-c`).
    pub head_difference_sd_c: f64,
    /// How far each axis may curve with temperature beyond the linear terms, nT per degree
    /// squared (sd), for the survey's, the static rows' and the offset change's sigmas
    /// (`--temp-curvature-sd-nt`).
    pub temp_curvature_sd_nt: f64,
}

/// The defaults, the command line's and the app's.
pub const DEFAULTS: Options = Options {
    max_order: 2,
    sg_window: 7,
    sg_polyorder: 3,
    max_p_uncertainty: 0.005,
    fluxgate_scale_sd: 0.005,
    baseline_sd_mm: 0.1,
    ground_model: GroundModel::Auto,
    use_temperature: true,
    temp_scale_sd_ppm: 15.0,
    temp_offset_sd_nt: 0.15,
    head_terms: None,
    core_lag_s: None,
    survey_temp_c: None,
    head_difference_sd_c: 0.2,
    temp_curvature_sd_nt: 0.0007,
};

impl Default for Options {
    fn default() -> Self {
        DEFAULTS
    }
}

impl Options {
    /// Whether every value is in its range (a settings file from outside may say anything).
    pub fn check(&self) -> Result<(), Invalid> {
        P_UNCERTAINTY.check(self.max_p_uncertainty)?;
        FLUXGATE_SCALE_SD.check(self.fluxgate_scale_sd)?;
        BASELINE_SD_MM.check(self.baseline_sd_mm)?;
        TEMP_SCALE_SD_PPM.check(self.temp_scale_sd_ppm)?;
        TEMP_OFFSET_SD_NT.check(self.temp_offset_sd_nt)?;
        if let Some(heads) = &self.head_terms {
            super::joint::measured::check(heads)?;
        }
        if let Some(lag) = self.core_lag_s {
            CORE_LAG_S.check(lag)?;
        }
        HEAD_DIFFERENCE_SD_C.check(self.head_difference_sd_c)?;
        TEMP_CURVATURE_SD_NT.check(self.temp_curvature_sd_nt)?;
        if let Some([a, b]) = self.survey_temp_c {
            SURVEY_TEMP_C.check(a)?;
            SURVEY_TEMP_C.check(b)?;
            if b <= a {
                return Err(Invalid(format!(
                    "the survey's head temperatures {a} to {b} degrees C: the second must be above the first"
                )));
            }
        }
        if self.sg_window.is_multiple_of(2) || self.sg_polyorder >= self.sg_window {
            return Err(Invalid(format!(
                "the derivative filter's window must be odd and above its polynomial order, got a window of {} and order {}",
                self.sg_window, self.sg_polyorder
            )));
        }
        if self.max_order > self.sg_polyorder {
            return Err(Invalid(format!(
                "the highest derivative order ({}) needs a filter polynomial order of at least that, got {}",
                self.max_order, self.sg_polyorder
            )));
        }
        for (what, v, range) in [
            ("the derivative filter's window", self.sg_window, SG_WINDOW),
            ("its polynomial order", self.sg_polyorder, SG_POLYORDER),
            ("the highest derivative order", self.max_order, MAX_ORDER),
        ] {
            if !range.contains(&v) {
                return Err(Invalid(format!(
                    "{what} must be {} to {}, got {v}",
                    range.start(),
                    range.end()
                )));
            }
        }
        Ok(())
    }

    /// The solver's settings for these choices, the flight samples `selection` and the site's
    /// total field.
    pub fn settings(
        &self,
        selection: Selection,
        total_field_nt: Option<f64>,
    ) -> Result<Settings, Invalid> {
        self.check()?;
        let mut settings = Settings::default();
        let s1 = &mut settings.stage1;
        s1.window = self.sg_window;
        s1.polyorder = self.sg_polyorder;
        s1.max_order = self.max_order;
        s1.selection = selection;
        s1.use_temperature = self.use_temperature;
        if let Some(lag) = self.core_lag_s {
            s1.core_lag_s = lag;
        }
        let j = &mut settings.joint;
        j.scale_per_c_sd = self.temp_scale_sd_ppm / 1e6;
        j.offset_nt_per_c_sd = self.temp_offset_sd_nt;
        j.measured_heads = self.head_terms.clone();
        j.core_lag_s = self.core_lag_s;
        j.use_temperature = self.use_temperature;
        j.survey_c = self.survey_temp_c;
        j.head_difference_sd_c = self.head_difference_sd_c;
        j.curvature_nt_per_c2_sd = self.temp_curvature_sd_nt;
        let s2 = &mut settings.stage2;
        s2.max_p_uncertainty = self.max_p_uncertainty;
        s2.fluxgate_scale_sd = self.fluxgate_scale_sd;
        s2.baseline_sd_m = self.baseline_sd_mm * 1e-3;
        s2.total_field_nt = total_field_nt;
        s2.ground_model = self.ground_model;
        Ok(settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_make_the_solvers_defaults() {
        let from_options = DEFAULTS.settings(Selection::Auto, None).unwrap();
        let plain = Settings::default();
        assert_eq!(
            serde_json::to_value(&from_options).unwrap(),
            serde_json::to_value(&plain).unwrap()
        );
    }

    #[test]
    fn values_outside_their_range_are_refused_with_the_range() {
        let bad = Options {
            max_p_uncertainty: 0.0,
            ..DEFAULTS
        };
        let e = bad.check().unwrap_err().0;
        assert_eq!(
            e,
            "a relative uncertainty must be above 0 and at most 1, got 0"
        );
        let bad = Options {
            survey_temp_c: Some([20.0, 10.0]),
            ..DEFAULTS
        };
        assert!(bad.check().unwrap_err().0.contains("second must be above"));
        let bad = Options {
            sg_window: 2,
            ..DEFAULTS
        };
        assert!(bad.check().unwrap_err().0.contains("window must be odd"));
        assert_eq!(P_UNCERTAINTY.parse(" 0.01 "), Ok(0.01));
        assert!(
            P_UNCERTAINTY
                .parse("2e0")
                .unwrap_err()
                .0
                .ends_with("got 2e0")
        );
    }

    #[test]
    fn options_survive_a_settings_file() {
        let o = Options {
            core_lag_s: Some(120.0),
            survey_temp_c: Some([5.0, 25.0]),
            ground_model: GroundModel::ScaleOnly,
            ..DEFAULTS
        };
        let text = serde_json::to_string(&o).unwrap();
        assert_eq!(serde_json::from_str::<Options>(&text).unwrap(), o);
        // A file from before a field existed takes its default.
        assert_eq!(serde_json::from_str::<Options>("{}").unwrap(), DEFAULTS);
    }
}
