//! `--batch`: both stages on two logs, the coefficient file, the report page, and the tables
//! printed like the paper's Table I.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::output::{Output, check_output, resolved};
use super::{Bar, BatchArgs, ModelArg, fixture, import};
use crate::geometry::Component;
use crate::log::{self, Log};
use crate::progress::Cancel;
use crate::sim;
use crate::solve::ground::GroundModel;
use crate::solve::{self, Calibration, stage1};

/// The solve's settings from the batch's options.
fn batch_settings(args: &BatchArgs) -> Result<solve::Settings> {
    let selection = match (args.flight_time, args.min_alt_m) {
        (Some((a, b)), _) => stage1::Selection::TimeRange(a, b),
        (None, Some(h)) => stage1::Selection::MinAltitude(h),
        (None, None) => stage1::Selection::Auto,
    };
    let survey_temp_c = args.survey_temp_c.map(|(a, b)| [a, b]);
    let options = solve::options::Options {
        max_order: usize::from(args.max_order),
        sg_window: usize::from(args.sg_window),
        sg_polyorder: usize::from(args.sg_polyorder),
        max_p_uncertainty: args.max_p_uncertainty,
        fluxgate_scale_sd: args.fluxgate_scale_sd,
        baseline_sd_mm: args.baseline_sd_mm,
        ground_model: match args.ground_model {
            ModelArg::Auto => GroundModel::Auto,
            ModelArg::FullTensor => GroundModel::FullTensor,
            ModelArg::ScaleOnly => GroundModel::ScaleOnly,
        },
        use_temperature: !args.no_temperature,
        temp_scale_sd_ppm: args.temp_scale_sd_ppm,
        temp_offset_sd_nt: args.temp_offset_sd_nt,
        head_terms: args
            .head_terms
            .as_deref()
            .map(solve::joint::measured::read)
            .transpose()?,
        core_lag_s: args.core_lag_s,
        survey_temp_c,
        head_difference_sd_c: args.head_difference_sd_c,
        temp_curvature_sd_nt: args.temp_curvature_sd_nt,
    };
    options
        .settings(selection, args.total_field_nt)
        .map_err(anyhow::Error::from)
}

pub(super) fn batch(args: &BatchArgs) -> Result<()> {
    let settings = batch_settings(args)?;
    // The fixtures are the default only when neither log is given.
    let (flight_path, ground_path) = match (&args.flight, &args.ground) {
        (None, None) if args.stage1_only => (fixture("flight.mcap")?, PathBuf::new()),
        (None, None) => (fixture("flight.mcap")?, fixture("ground.mcap")?),
        (Some(f), Some(g)) => (f.clone(), g.clone()),
        // Stage 1 alone reads no ground log.
        (Some(f), None) if args.stage1_only => (f.clone(), PathBuf::new()),
        (Some(_), None) => bail!("--flight needs --ground (or --stage1-only)"),
        (None, Some(_)) => bail!("--ground needs --flight"),
    };
    let mut inputs: Vec<&Path> = vec![&flight_path];
    if !args.stage1_only {
        inputs.push(&ground_path);
    }
    let validate_truth = args.validate.as_deref().map(sim::truth_path);
    if let Some(v) = &args.validate {
        inputs.push(v);
    }
    if let Some(t) = &validate_truth {
        inputs.push(t);
    }
    if let Some(h) = &args.head_terms {
        inputs.push(h);
    }
    check_output(
        &args.out,
        "--out",
        &inputs,
        Output::Coefficients,
        args.overwrite,
    )?;
    if let Some(report) = &args.report {
        // Two names for one file (`c.json`, `./c.json`, `sub/../c.json`, the absolute path).
        let same = resolved(report);
        if same.is_some() && same == resolved(&args.out) {
            bail!("--report and --out name the same file: give the report another name");
        }
        check_output(report, "--report", &inputs, Output::Report, args.overwrite)?;
    }
    // A wrong validation log is said before the solve.
    let validating = match &args.validate {
        Some(v) => Some((v, validation_truth(v, None)?)),
        None => None,
    };
    let bar = Bar::new();
    let no_info_baselines = (args.baseline_x_m, args.baseline_z_m);
    let mut flight = import(&flight_path, "flight", args.max_log_samples, &bar)?;
    flight.baselines_when_missing(no_info_baselines);
    if args.stage1_only {
        let result = stage1::solve(&flight, &settings.stage1, &bar, &Cancel::default());
        bar.0.finish_and_clear();
        let mut s1 = result.context("no coefficient file written")?;
        // (The log's own warnings were printed on import.)
        for w in &s1.report.warnings {
            super::warn(&w.to_string());
        }
        s1.coefficients.quality = Some(
            solve::quality::Stage1Quality {
                stage1: s1.report.clone(),
            }
            .to_value(),
        );
        s1.coefficients
            .write(&args.out)
            .with_context(|| format!("writing {}", args.out.display()))?;
        let text = format!(
            "{}wrote {} (stage 1 only: every scale is 1)\n",
            stage1_table(&s1.report, &flight_path),
            args.out.display()
        );
        super::say_after_writing(&text, &[&args.out]);
        return Ok(());
    }
    let mut ground = import(&ground_path, "ground", args.max_log_samples, &bar)?;
    ground.baselines_when_missing(no_info_baselines);
    if args.no_total_field {
        ground.site_total_field_nt = None;
    }
    let result = solve::calibrate(&flight, &ground, &settings, &bar, &Cancel::default());
    bar.0.finish_and_clear();
    let mut cal = result.context("no coefficient file written")?;
    // The exported file and the scale-only one on the validation log (one file, validated
    // once, when the scale-only model is the exported one).
    if let Some((path, truth)) = validating {
        let log = validation_log(path)?;
        let validate = |file| {
            sim::validate::validate(file, &log, &truth, None)
                .with_context(|| format!("validating on {}", path.display()))
        };
        let full_tensor = match cal.quality.ground_model {
            solve::ExportedModel::FullTensor => Some(validate(&cal.coefficients)?),
            solve::ExportedModel::ScaleOnly => None,
        };
        let scale_only = validate(&cal.scale_only)?;
        // (The two files share their temperature terms: the exported one's are said.)
        for w in &full_tensor.as_ref().unwrap_or(&scale_only).warnings {
            super::warn(w);
        }
        cal.quality.validation = Some(solve::quality::Validations {
            log: path.file_name().map(|n| n.to_string_lossy().into_owned()),
            full_tensor,
            scale_only,
        });
        cal.coefficients.quality = Some(cal.quality.to_value());
    }
    // Every warning of the calibration once (the logs' own were printed on import).
    for w in cal.quality.warnings.iter().filter(|w| !w.is_from_a_log()) {
        super::warn(&w.to_string());
    }
    cal.coefficients
        .write(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let was_written = || format!("the coefficient file {} was written", args.out.display());
    // What the file leaves on the flight as the survey logger applies it, from the report's
    // figures when there is one.
    let at_sensors = match &args.report {
        Some(path) => {
            let figures =
                crate::report::Figures::new(&flight, &ground, &cal, &settings.stage1.selection)
                    .with_context(|| format!("the report's figures ({})", was_written()))?;
            crate::report::write(path, &crate::report::html(&cal.coefficients, &figures))
                .with_context(|| {
                    format!("writing the report {} ({})", path.display(), was_written())
                })?;
            figures
                .fig3_at_sensors_rms_nt_m
                .map(|rms| (rms, figures.fig3_sensors_c))
        }
        None => crate::report::flight_at_sensors(&flight, &cal, &settings.stage1.selection)
            .with_context(|| {
                format!(
                    "the flight at the heads' sensor readings ({})",
                    was_written()
                )
            })?,
    };
    let mut text = summary_table(&cal, &flight_path, &ground_path);
    // Where that is far above the floor: the app and the report say it beside their warnings.
    if let Some(words) = at_sensors.and_then(|(rms, sensors_c)| {
        crate::report::page::at_sensors_headline(
            &cal.quality.stage1.components,
            Some(rms),
            sensors_c,
        )
    }) {
        let _ = writeln!(text, "Note: {words}");
    }
    if let (Some(path), Some(v)) = (&args.validate, &cal.quality.validation) {
        let _ = writeln!(
            text,
            "\nValidation against the true tensor of {}:",
            path.display()
        );
        let mut rows = vec![(cal.quality.ground_model.to_string(), v.exported())];
        if v.full_tensor.is_some() {
            rows.push(("scale-only".to_string(), &v.scale_only));
        }
        text.push_str(&validation_table(&rows));
    }
    let mut written: Vec<&Path> = vec![&args.out];
    let _ = writeln!(text, "wrote {}", args.out.display());
    if let Some(path) = &args.report {
        let _ = writeln!(text, "wrote {}", path.display());
        written.push(path);
    }
    super::say_after_writing(&text, &written);
    Ok(())
}

/// What `--batch` prints (not the HTML report, [`crate::report`]): a table laid out like
/// Table I of the paper, the static coefficients and temperature terms from both logs, then
/// the scale factors.
fn summary_table(cal: &Calibration, flight: &Path, ground: &Path) -> String {
    let mut out = stage1_table(&cal.quality.stage1, flight);
    out += &joint_report(&cal.quality.joint, cal.survey_c);
    stage2_report(cal, ground, out)
}

/// The joint fit's part: where the static coefficients come from, the orders both logs chose,
/// the logs' agreement, and the heads' temperature terms.
fn joint_report(j: &solve::joint::Report, survey_c: Option<[f64; 2]>) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\nStatic coefficients from {} ({} flight and {} ground samples): order, residual flight / ground (nT/m), ground alone vs flight (nT/m, sigma)",
        match j.source {
            solve::joint::Source::FlightAndGround => "the flight and the ground rotation",
            solve::joint::Source::Flight => "the flight alone (no usable attitude on the ground)",
        },
        j.flight_rows,
        j.ground_rows
    );
    for c in &j.components {
        let _ = writeln!(
            out,
            "  {:<4} {}  {:.3} / {}  {}",
            c.component.name(),
            c.order,
            c.flight_rms_nt_m,
            c.ground_rms_nt_m
                .map_or("-".to_string(), |v| format!("{v:.3}")),
            match (c.change_nt_m, c.change_sigma) {
                (Some(m), Some(s)) => format!("{m:.2} ({s:.1} sigma)"),
                _ => "-".to_string(),
            }
        );
    }
    if let Some(t) = &j.temperature {
        let [lo, hi] = t.calibrated_c;
        let _ = writeln!(
            out,
            "Temperature coverage: {}",
            solve::joint::coverage_words(t.calibrated_c, survey_c)
        );
        let _ = writeln!(
            out,
            "Temperature: terms at {:.1} degrees C, calibrated {lo:.1} to {hi:.1} (flight {:.1} to {:.1}{}), {}",
            t.reference_c,
            t.flight_c[0],
            t.flight_c[1],
            t.ground_c
                .map(|[a, b]| format!(", ground {a:.1} to {b:.1}"))
                .unwrap_or_default(),
            t.lag_words()
        );
        if let Some(words) = t.priors_words() {
            let _ = writeln!(out, "  {words}");
        }
        for (b, fitted) in t.terms_fitted.iter().enumerate() {
            if !fitted {
                let _ = writeln!(
                    out,
                    "  the {} baseline's heads: no temperature effect that both logs' held-out residual could see; terms zero, within their priors",
                    ["x", "z"][b]
                );
            }
        }
        for h in &t.heads {
            let scale: Vec<String> = (0..3)
                .map(|a| {
                    format!(
                        "{:+.1} +- {:.1}",
                        1e6 * h.scale_per_c[a],
                        1e6 * h.scale_per_c_sigma[a]
                    )
                })
                .collect();
            let offset: Vec<String> = (0..3)
                .map(|a| {
                    format!(
                        "{:+.3} +- {:.3}",
                        h.offset_nt_per_c[a], h.offset_nt_per_c_sigma[a]
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "  head {}: scale {} ppm/C, offset {} nT/C (x, y, z)",
                h.head,
                scale.join(", "),
                offset.join(", ")
            );
        }
        if let Some(words) = solve::joint::survey_words(j, survey_c) {
            let _ = writeln!(out, "  {words}");
        }
        if let Some(words) = solve::joint::warming_words(j) {
            let _ = writeln!(out, "  {words}");
        }
    }
    out
}

/// Stage 1's part of the report: Table I of the paper.
fn stage1_table(s1: &stage1::Report, flight: &Path) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Stage 1, high-altitude flight: {} ({} samples, {})",
        flight.display(),
        s1.samples_used,
        s1.selection
    );
    let _ = writeln!(
        out,
        "{:<9} {:>17} {:>16} {:>17} {:>12} {:>5} {:>10}",
        "component",
        "RMS before (nT/m)",
        "RMS after (nT/m)",
        "improvement ratio",
        "noise (nT/m)",
        "order",
        "condition"
    );
    for f in &s1.components {
        let _ = writeln!(
            out,
            "{:<9} {:>17.3} {:>16.3} {:>17.1} {:>12.3} {:>5} {:>10.3e}",
            f.component,
            f.rms_before_nt_m,
            f.rms_after_nt_m,
            f.improvement_ratio,
            f.noise_nt_m,
            f.order,
            f.condition_number
        );
    }
    let _ = writeln!(
        out,
        "{:<9} {:>17.3} {:>16.3} {:>17.1}",
        "C_T", s1.ct.rms_before_nt_m, s1.ct.rms_after_nt_m, s1.ct.improvement_ratio
    );
    out
}

/// The rest of the batch report: stage 2 and the ground model.
fn stage2_report(cal: &Calibration, ground: &Path, mut out: String) -> String {
    let s2 = &cal.quality.stage2;
    let _ = writeln!(
        out,
        "\nStage 2, ground rotation: {} ({} samples, {} with attitude, turned up to {:.0} deg)",
        ground.display(),
        s2.samples_used,
        s2.attitude_samples,
        s2.rotation_deg,
    );
    let common = &s2.common_scale;
    let source = match (s2.total_field_nt, common.implied_total_field_nt) {
        (Some(f), Some(implied)) => format!(
            "common scale from the total field {f:.1} nT at the rotation point (the fluxgates imply {implied:.0} +- {:.0} nT)",
            common.implied_total_field_sigma_nt.unwrap_or(0.0)
        ),
        (given, _) => format!(
            "common scale from the fluxgates' tolerance (+- {:.2} %): {}",
            100.0 * common.sigma,
            if given.is_some() {
                "the total field given could not be used (see the warnings)"
            } else {
                "no total field given"
            }
        ),
    };
    let _ = writeln!(out, "  {source}");
    let _ = writeln!(
        out,
        "  scale-only model (one p per component), the invariant fit alongside as the cross-check:"
    );
    for (s, inv) in s2.scales.iter().zip(&s2.invariant_scales) {
        let _ = writeln!(
            out,
            "  {} = {:.5} +- {:.5}  ({:.3} %)   invariant {:.5} +- {:.5}",
            s.component.scale_name(),
            s.p,
            s.sigma,
            100.0 * s.sigma / s.p,
            inv.p,
            inv.sigma
        );
    }
    let _ = writeln!(
        out,
        "  C_T mean {:.2} nT/m, its sd over the rotation {:.3} -> {:.3} nT/m; curl g_zx - g_xz rms {:.3} -> {:.3} nT/m; noise {:.3} nT/m",
        s2.ct_mean_nt_m,
        s2.ct_spread_before_nt_m,
        s2.ct_spread_after_nt_m,
        s2.curl_rms_before_nt_m,
        s2.curl_rms_after_nt_m,
        s2.noise_nt_m
    );
    match &cal.quality.full_tensor {
        Some(f) => {
            let how = match (&f.frame, f.worst_prior_ratio) {
                (Some(frame), _) => format!(
                    "frame from the AHRS: attitude noise {:.2} deg rms, AHRS {:.1} / {:.1} ms later than fluxgates 0 / 1{}",
                    frame.attitude_noise_deg,
                    1e3 * frame.ahrs_lag_s[0],
                    1e3 * frame.ahrs_lag_s[1],
                    f.baseline_ratio
                        .map(|(r, sd)| format!("; baselines' scale ratio {r:.5} +- {sd:.5}"))
                        .unwrap_or_default()
                ),
                (None, Some(worst)) => format!(
                    "frame of the reference fluxgates (no usable attitude); worst cross-term uncertainty {:.0} % of its prior",
                    100.0 * worst
                ),
                (None, None) => "frame of the reference fluxgates".to_string(),
            };
            let _ = writeln!(
                out,
                "Ground model: full-tensor (3x3 mixing per baseline; {how}; C_T spread {:.3} nT/m)",
                f.ct_spread_nt_m
            );
            for (name, m, sd) in [
                ("x", &f.mixing.x, &f.sigma.x),
                ("z", &f.mixing.z, &f.sigma.z),
            ] {
                for r in 0..3 {
                    let cells: Vec<String> = (0..3)
                        .map(|c| format!("{:+.5} +- {:.5}", m[r][c], sd[r][c]))
                        .collect();
                    let label = if r == 0 {
                        format!("  M_{name} =")
                    } else {
                        "       ".to_string()
                    };
                    let _ = writeln!(out, "{label} [{}]", cells.join(", "));
                }
            }
        }
        None => {
            let _ = writeln!(
                out,
                "Ground model: scale-only (one p per component; frame of the reference fluxgates)"
            );
        }
    }
    let _ = writeln!(
        out,
        "Offset change since the flight (body-fixed, fitted on the ground, not exported), nT/m:"
    );
    let cells: Vec<String> = cal
        .quality
        .offset_change
        .iter()
        .map(|o| format!("{} {:+.2} +- {:.2}", o.component, o.nt_m, o.sigma))
        .collect();
    let _ = writeln!(out, "  {}", cells.join(", "));
    out
}

/// The truth file of a validation log (`truth`, or the one beside it), read and checked
/// before the log, which may be long, is read (and before `--batch` solves).
pub(super) fn validation_truth(log: &Path, truth: Option<&Path>) -> Result<sim::Truth> {
    let truth_path = truth
        .map(Path::to_path_buf)
        .unwrap_or_else(|| sim::truth_path(log));
    let truth =
        sim::Truth::read(&truth_path).context("validation needs the simulator's truth file")?;
    sim::validate::true_tensor(&truth)
        .with_context(|| format!("validating on {}", log.display()))?;
    Ok(truth)
}

/// The validation log, imported.
pub(super) fn validation_log(log: &Path) -> Result<Log> {
    log::import(log).context("importing the validation log")
}

/// Per-component error against the truth, one row per coefficient set.
pub(super) fn validation_table(rows: &[(String, &sim::validate::Validation)]) -> String {
    let mut out = String::new();
    let Some((_, first)) = rows.first() else {
        return out;
    };
    let _ = writeln!(
        out,
        "  error against the true tensor, nT/m rms (x noise floor {:.3} nT/m), {} samples",
        first.noise_floor_nt_m, first.samples
    );
    let _ = write!(out, "  {:<12}", "model");
    for c in Component::ALL {
        let _ = write!(out, " {:>13}", c.name());
    }
    out.push('\n');
    for (name, v) in rows {
        let _ = write!(out, "  {name:<12}");
        for e in &v.components {
            // (A simulation without noise has no floor to be a multiple of.)
            let ratio = if e.ratio_to_floor.is_finite() {
                format!("{:>4.2}x", e.ratio_to_floor)
            } else {
                "   -".to_string()
            };
            let _ = write!(out, " {:>6.3} ({ratio})", e.rms_nt_m);
        }
        out.push('\n');
    }
    out
}
