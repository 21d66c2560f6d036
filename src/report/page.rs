//! The report page: HTML written by hand (well-formed as XML too), one section per part of the
//! calibration, every number read from the coefficient file (its `quality` section read back
//! as [`Quality`]) and every text escaped. Over 500 lines because the page is: one function per
//! section, in the page's order, sharing the small formatters at the top; split, a reader would
//! lose the page's order.

use std::fmt::Write as _;

use serde_json::Value;

use super::figures::Figures;
use super::svg::{self, Chart, Line, Mark, esc};
use crate::coefficients::CoefficientFile;
use crate::coefficients::validation::Validation;
use crate::coverage::{self, Axis, Coverage};
use crate::geometry::Component;
use crate::solve::ExportedModel;
use crate::solve::Warning;
use crate::solve::ground::CommonScaleSource;
use crate::solve::ground::mixing::{FrameSource, OffsetChange};
use crate::solve::joint::Source;
use crate::solve::quality::{Quality, Validations};
use crate::solve::stage1::{ComponentFit, CtFit};

const BEFORE: &str = "#1f77b4";
const AFTER: &str = "#d45f00";
const ALL_SAMPLES: &str = "#9a9a9a";
const USED: &str = "#1d8a3a";
const FLOOR: &str = "#555555";

/// The value at a JSON pointer, or null (for `inputs`, which stays JSON).
fn at<'a>(v: &'a Value, pointer: &str) -> &'a Value {
    v.pointer(pointer).unwrap_or(&Value::Null)
}

/// A number with `decimals` decimals; a dash for a figure that could not be computed (NaN, or
/// null in the file).
fn num(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        "–".into()
    }
}

/// A count.
fn count(n: usize) -> String {
    num(n as f64, 0)
}

/// An optional number, as [`num`].
fn opt(x: Option<f64>, decimals: usize) -> String {
    num(x.unwrap_or(f64::NAN), decimals)
}

/// A number of `inputs`, as [`num`].
fn json_num(v: &Value, decimals: usize) -> String {
    num(v.as_f64().unwrap_or(f64::NAN), decimals)
}

/// A JSON value as a settings cell: strings bare, the rest as JSON.
fn setting(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => "none".into(),
        other => other.to_string(),
    }
}

fn text<'a>(v: &'a Value, or: &'a str) -> &'a str {
    v.as_str().unwrap_or(or)
}

/// A table column: the figure of a row, and its decimals.
type Column<T> = (fn(&T) -> f64, usize);

/// Table rows of per-component figures: the component's name, then each number with its
/// decimals.
fn component_rows<T>(
    out: &mut String,
    rows: &[T],
    component: impl Fn(&T) -> Component,
    columns: &[Column<T>],
) {
    for r in rows {
        let _ = write!(out, "<tr><td>{}</td>", component(r));
        for (column, decimals) in columns {
            let _ = write!(out, r#"<td class="num">{}</td>"#, num(column(r), *decimals));
        }
        out.push_str("</tr>\n");
    }
}

const STYLE: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,'DejaVu Sans',sans-serif;max-width:62rem;margin:0 auto;padding:0 1rem 2rem;color:#111;background:#fff;line-height:1.45}
h1{font-size:1.6rem;margin:1rem 0 .3rem}
h2{font-size:1.25rem;border-bottom:2px solid #333;padding-bottom:.2rem;margin-top:2.2rem}
h3{font-size:1.05rem;margin:1.2rem 0 .3rem}
table{border-collapse:collapse;margin:.4rem 0 .8rem}
th,td{padding:.2rem .55rem;border-bottom:1px solid #bbb;text-align:right;vertical-align:top}
th{background:#eee}
th:first-child,td:first-child{text-align:left}
td.t{text-align:left}
.wrap{overflow-x:auto;max-width:100%}
.num,code{font-family:ui-monospace,Menlo,Consolas,'DejaVu Sans Mono',monospace}
.sha{word-break:break-all;font-size:.85rem}
.summary td{text-align:left}
.warn{background:#fff3d1;border-left:5px solid #a85d00;padding:.4rem .7rem;margin:.4rem 0}
.good{background:#e5f5e5;border-left:5px solid #1d7a33;padding:.4rem .7rem}
.note{color:#333;font-size:.92rem}
figure{margin:.6rem 0 1.2rem}
figcaption{font-size:.92rem;color:#222}
svg{width:100%;height:auto;display:block}
.maps{display:flex;flex-wrap:wrap;gap:1rem}
.maps figure{flex:1 1 24rem;margin:0}
@media print{
 body{max-width:none;padding:0}
 section{break-before:page;page-break-before:always}
 section.first{break-before:auto;page-break-before:auto}
 figure,table{break-inside:avoid;page-break-inside:avoid}
 .wrap{overflow:visible}
}
";

/// The report page of a coefficient file written by a calibration, with its figures.
pub fn html(file: &CoefficientFile, figures: &Figures) -> String {
    let null = Value::Null;
    let inputs = file.inputs.as_ref().unwrap_or(&null);
    let quality = match &file.quality {
        Some(v) => Quality::from_value(v).map_err(|e| e.to_string()),
        None => Err("the file has none".into()),
    };
    let serial = if file.instrument.serial.is_empty() {
        "(no serial in the logs)"
    } else {
        &file.instrument.serial
    };
    let mut out = String::with_capacity(600_000);
    let _ = write!(
        out,
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"/><meta name="viewport" content="width=device-width, initial-scale=1"/><title>Calibration report: instrument {s}, {d}</title><style>{STYLE}</style></head><body>
"#,
        s = esc(serial),
        d = esc(&file.created_utc)
    );
    summary(
        &mut out,
        file,
        quality.as_ref().ok(),
        inputs,
        serial,
        figures,
    );
    match &quality {
        Ok(q) => {
            stage1_section(&mut out, q, inputs, figures);
            flight_section(&mut out, q, figures);
            temperature_section(&mut out, q, inputs);
            stage2_section(&mut out, q);
            ground_section(&mut out, q, figures);
            if let Some(v) = &q.validation {
                validation_section(&mut out, v);
            }
        }
        Err(e) => {
            let _ = writeln!(
                out,
                r#"<section id="quality"><p class="warn">The file's quality figures cannot be read ({}): this page shows its identity and inputs only.</p></section>"#,
                esc(e)
            );
        }
    }
    inputs_section(&mut out, inputs);
    out.push_str("</body></html>\n");
    out
}

/// The solve's warnings, and the flight at the sensors' readings where it is far above the
/// floor ([`at_sensors_headline`]).
fn warnings_list(out: &mut String, warnings: &[Warning], at_sensors: Option<&str>) {
    if warnings.is_empty() {
        out.push_str(match at_sensors {
            None => r#"<p class="good">No warnings: every check of the solve passed.</p>"#,
            Some(_) => r#"<p>No warnings: every check of the solve passed; but note:</p>"#,
        });
    }
    for w in warnings {
        let _ = write!(
            out,
            r#"<p class="warn">Warning: {}</p>"#,
            esc(&w.to_string())
        );
    }
    if let Some(note) = at_sensors {
        let _ = write!(out, r#"<p class="warn" id="at-sensors">{}</p>"#, esc(note));
    }
}

fn summary(
    out: &mut String,
    file: &CoefficientFile,
    q: Option<&Quality>,
    inputs: &Value,
    serial: &str,
    figures: &Figures,
) {
    let software = format!(
        "{} {}",
        text(at(inputs, "/software/name"), "?"),
        text(at(inputs, "/software/version"), "?")
    );
    let frame = match q.map(|q| q.frame_source) {
        Some(FrameSource::Ahrs) => "the AHRS (the reference fluxgates fitted against the attitude)",
        Some(FrameSource::ReferenceFluxgates) => {
            "the reference fluxgates' own axes (no usable attitude: may be turned a few tenths of a degree)"
        }
        None => "not in the file",
    };
    let _ = write!(
        out,
        r#"<section class="first" id="summary"><h1>Calibration report: instrument {}</h1>
<div class="wrap"><table class="summary"><tbody>
<tr><th>Instrument</th><td>{}</td></tr>
<tr><th>Calibrated</th><td>{} (UTC)</td></tr>
<tr><th>Software</th><td>{}</td></tr>
<tr><th>Baselines</th><td>x {:.4} m, z {:.4} m</td></tr>
<tr><th>Sample rate</th><td>{:.3} Hz; derivatives: {} window {}, polynomial order {}</td></tr>
<tr><th>Ground model</th><td>{}</td></tr>
<tr><th>Frame of the corrected tensor</th><td>{}</td></tr>
<tr><th>Flight log</th><td>{}</td></tr>
<tr><th>Ground log</th><td>{}</td></tr>
</tbody></table></div>
<h3>Warnings</h3>
"#,
        esc(serial),
        esc(serial),
        esc(&file.created_utc),
        esc(&software),
        file.instrument.baseline_x_m,
        file.instrument.baseline_z_m,
        file.sample_rate_hz,
        esc(&file.derivative.method),
        file.derivative.window,
        file.derivative.polyorder,
        esc(match q.map(|q| q.ground_model) {
            Some(ExportedModel::FullTensor) => "full tensor (a 3x3 mixing per baseline)",
            Some(ExportedModel::ScaleOnly) => {
                "scale only (one factor per component, as in the paper)"
            }
            None => "not in the file",
        }),
        esc(frame),
        esc(text(at(inputs, "/flight/file"), "?")),
        esc(text(at(inputs, "/ground/file"), "?")),
    );
    if let Some(q) = q {
        let at_sensors = at_sensors_headline(
            &q.stage1.components,
            figures.fig3_at_sensors_rms_nt_m,
            figures.fig3_sensors_c,
        );
        warnings_list(out, &q.warnings, at_sensors.as_deref());
    }
    out.push_str("</section>\n");
}

fn stage1_section(out: &mut String, q: &Quality, inputs: &Value, figures: &Figures) {
    let s1 = &q.stage1;
    let components = &s1.components;
    let _ = write!(
        out,
        r#"<section id="stage1"><h2>Stage 1: the high-altitude flight</h2>
<p>{} samples used: {}{}.</p>
"#,
        count(s1.samples_used),
        esc(&s1.selection),
        if s1.excluded_s > 0.0 {
            format!(", {:.1} s left out as outliers", s1.excluded_s)
        } else {
            String::new()
        }
    );
    table_1(out, &s1.ct, components);
    let order_gain = at(inputs, "/settings/stage1/order_gain").as_f64();
    heldout_table(out, components, order_gain.unwrap_or(f64::NAN));
    fig_3(out, components, figures);
    out.push_str("</section>\n");
}

/// The paper's Table I: each component's residual before and after stage 1, and C_T's.
fn table_1(out: &mut String, ct: &CtFit, components: &[ComponentFit]) {
    out.push_str(
        r#"<h3>Table I: residual before and after stage 1</h3>
<div class="wrap"><table id="table-1"><thead><tr><th>Component</th><th>RMS before (nT/m)</th><th>RMS after (nT/m)</th><th>Improvement ratio</th><th>Noise floor (nT/m)</th><th>Derivative order</th><th>Condition number</th></tr></thead><tbody>
"#,
    );
    component_rows(
        out,
        components,
        |c| c.component,
        &[
            (|c| c.rms_before_nt_m, 3),
            (|c| c.rms_after_nt_m, 3),
            (|c| c.improvement_ratio, 1),
            (|c| c.noise_nt_m, 3),
            (|c| c.order as f64, 0),
            (|c| c.condition_number, 2),
        ],
    );
    let _ = write!(
        out,
        r#"<tr><td>C_T</td><td class="num">{}</td><td class="num">{}</td><td class="num">{}</td><td></td><td></td><td></td></tr>
</tbody></table></div>
<p class="note">The noise floor is each component's own sample-to-sample noise: an after-residual at the floor leaves nothing the model could remove. C_T (the rotation invariant: the tensor's Frobenius norm) combines all six.</p>
"#,
        num(ct.rms_before_nt_m, 3),
        num(ct.rms_after_nt_m, 3),
        num(ct.improvement_ratio, 1),
    );
}

/// Each component's held-out residual at each derivative order, the chosen order in bold;
/// `order_gain` is the share a higher order must gain.
fn heldout_table(out: &mut String, components: &[ComponentFit], order_gain: f64) {
    out.push_str(
        r#"<h3>Held-out residual per derivative order</h3>
<div class="wrap"><table id="heldout"><thead><tr><th>Component</th>"#,
    );
    let orders = components
        .iter()
        .map(|c| c.heldout_rms_nt_m.len())
        .max()
        .unwrap_or(0);
    for k in 0..orders {
        let _ = write!(out, "<th>order {k} (nT/m)</th>");
    }
    out.push_str("</tr></thead><tbody>\n");
    for c in components {
        let _ = write!(out, "<tr><td>{}</td>", c.component);
        for (k, &v) in c.heldout_rms_nt_m.iter().enumerate() {
            if k == c.order {
                let _ = write!(
                    out,
                    r#"<td class="num"><strong>{}</strong></td>"#,
                    num(v, 3)
                );
            } else {
                let _ = write!(out, r#"<td class="num">{}</td>"#, num(v, 3));
            }
        }
        out.push_str("</tr>\n");
    }
    let _ = write!(
        out,
        r#"</tbody></table></div>
<p class="note">Fitted on interleaved blocks of the flight and measured on the others; a higher derivative order is used (bold) only where it lowers this residual by more than {} %.</p>
"#,
        num(100.0 * order_gain, 0)
    );
}

/// A component left over this many times its noise floor at the flight's sensor readings is
/// said beside the warnings, not only under Fig. 3 ([`at_sensors_headline`]).
pub const AT_SENSORS_NOTABLE: f64 = 2.0;

/// The flight's worst component at the heads' sensor readings ([`at_sensors_words`]) in a
/// sentence, where it is over [`AT_SENSORS_NOTABLE`] times its floor and as many times what
/// the same file leaves at the cores' temperatures (Table I's after-residual: so the sensors'
/// readings are the cause, not the fit): no check of the solve fails there, but a green "no
/// warnings" beside a file that leaves 20 times the floor on its own flight as the survey
/// logger applies it would mislead. Said in the app, the report and `--batch`.
pub fn at_sensors_headline(
    components: &[ComponentFit],
    rms: Option<[f64; 6]>,
    sensors_c: Option<[f64; 2]>,
) -> Option<String> {
    let (c, r, ratio, _) = at_sensors_rows(components, &rms?)
        .into_iter()
        .filter(|row| row.2 > AT_SENSORS_NOTABLE && row.3 > AT_SENSORS_NOTABLE)
        .max_by(|a, b| a.2.total_cmp(&b.2))?;
    let heads = sensors_c
        .map(|[a, b]| format!("; its heads' sensors read {a:.1} to {b:.1} degrees C"))
        .unwrap_or_default();
    Some(format!(
        "Applied as the survey logger applies it, at the heads' sensor readings (SPEC 4), the file leaves up to {ratio:.1}x the noise floor on this flight ({} {r:.2} nT/m rms{heads}): each core lags its sensor by minutes, and while the heads cool or warm fast the formula cannot follow. A survey whose heads change as fast sees the same: let them settle before the survey.",
        c.name()
    ))
}

/// Per component, the flight at the heads' sensor readings: its RMS `rms`, nT/m, that over the
/// component's noise floor, and over its RMS at the cores' temperatures (Table I's after);
/// NaN where the stage-1 figures lack the component.
fn at_sensors_rows(components: &[ComponentFit], rms: &[f64; 6]) -> Vec<(Component, f64, f64, f64)> {
    Component::ALL
        .iter()
        .map(|c| {
            let r = rms[c.index()];
            let fit = components.iter().find(|x| x.component == *c);
            (
                *c,
                r,
                fit.map_or(f64::NAN, |f| r / f.noise_nt_m),
                fit.map_or(f64::NAN, |f| r / f.rms_after_nt_m),
            )
        })
        .collect()
}

/// What the file's formula leaves at the flight's sensor readings, beside the after-plot at the
/// cores' temperatures ([`Figures::fig3_at_sensors_rms_nt_m`]), in words; the app says it too.
pub fn at_sensors_words(components: &[ComponentFit], figures: &Figures) -> Option<String> {
    let rms = figures.fig3_at_sensors_rms_nt_m?;
    let list: Vec<String> = at_sensors_rows(components, &rms)
        .iter()
        .map(|(c, r, floors, _)| format!("{} {r:.2} ({floors:.1}x)", c.name()))
        .collect();
    let heads = figures
        .fig3_sensors_c
        .map(|[a, b]| format!(", whose heads' sensors read {a:.1} to {b:.1} degrees C,"))
        .unwrap_or_default();
    Some(format!(
        "After: at the heads' cores' temperatures as the fit found them, as Table I's after-residual is (a core lags its sensor by minutes). The survey logger applies the file at the sensors' readings (SPEC 4): on this flight{heads} that leaves, nT/m rms (x the floor), {}. Where the heads cool or warm fast the cores lag the sensors and the formula cannot follow; a survey whose heads change slowly sees little of it.",
        list.join(", ")
    ))
}

/// The paper's Fig. 3: each component before and after calibration over the flight, each on
/// its own scale, the after-plot with the component's noise floor marked.
fn fig_3(out: &mut String, components: &[ComponentFit], figures: &Figures) {
    out.push_str(
        r#"<h3>Before and after calibration over the flight (as the paper's Fig. 3)</h3>
<p class="note">Each component before calibration (the raw fluxgate difference over the baseline, thousands of nT/m) and after (about the noise floor), on two vertical scales so both can be seen.</p>
"#,
    );
    if let Some(note) = at_sensors_words(components, figures) {
        let _ = writeln!(out, "<p class=\"note\">{}</p>", esc(&note));
    }
    for (k, c) in Component::ALL.iter().enumerate() {
        let Some(f) = figures.fig3.get(k) else {
            continue;
        };
        let floor = components
            .iter()
            .find(|x| x.component == *c)
            .map(|x| x.noise_nt_m)
            .filter(|n| n.is_finite());
        let marks = floor
            .map(|n| {
                [n, -n].map(|value| Mark {
                    value,
                    color: FLOOR,
                })
            })
            .into_iter()
            .flatten()
            .collect();
        let name = c.name();
        let before = svg::chart(&Chart {
            width: 960.0,
            height: 190.0,
            x_label: String::new(),
            y_label: format!("{name} before, nT/m"),
            lines: vec![Line {
                name: "before calibration (raw)".into(),
                runs: &f.before,
                color: BEFORE,
                width: 1.0,
            }],
            marks: Vec::new(),
            aspect: None,
        });
        let after = svg::chart(&Chart {
            width: 960.0,
            height: 210.0,
            x_label: "time since the flight's start, s".into(),
            y_label: format!("{name} after, nT/m"),
            lines: vec![Line {
                name: "after calibration".into(),
                runs: &f.after,
                color: AFTER,
                width: 0.8,
            }],
            marks,
            aspect: None,
        });
        let _ = writeln!(
            out,
            "<figure>{before}{after}<figcaption>{name} before calibration (top) and after (bottom), each on its own scale; dashed: plus and minus the noise floor.</figcaption></figure>"
        );
    }
}

fn flight_section(out: &mut String, q: &Quality, figures: &Figures) {
    let _ = write!(
        out,
        r#"<section id="flight"><h2>The flight: altitude and track</h2>
<p>Green: the samples stage 1 used ({}).</p>
"#,
        esc(&q.stage1.selection)
    );
    if figures.altitude.is_empty() {
        out.push_str(
            "<p>The flight log has no position: no altitude or track to show.</p></section>\n",
        );
        return;
    }
    let latitude = figures.track.iter().flatten().next().map_or(0.0, |p| p[1]);
    for (chart, caption) in [
        (
            Chart {
                width: 960.0,
                height: 260.0,
                x_label: "time since the flight's start, s".into(),
                y_label: "altitude, m".into(),
                lines: vec![
                    Line {
                        name: "all samples".into(),
                        runs: &figures.altitude,
                        color: ALL_SAMPLES,
                        width: 1.5,
                    },
                    Line {
                        name: "used by stage 1".into(),
                        runs: &figures.altitude_used,
                        color: USED,
                        width: 2.5,
                    },
                ],
                marks: Vec::new(),
                aspect: None,
            },
            "Altitude over the flight.",
        ),
        (
            Chart {
                width: 960.0,
                height: 520.0,
                x_label: "longitude, degrees".into(),
                y_label: "latitude, degrees".into(),
                lines: vec![
                    Line {
                        name: "all samples".into(),
                        runs: &figures.track,
                        color: ALL_SAMPLES,
                        width: 1.5,
                    },
                    Line {
                        name: "used by stage 1".into(),
                        runs: &figures.track_used,
                        color: USED,
                        width: 2.5,
                    },
                ],
                marks: Vec::new(),
                aspect: Some(crate::geometry::longitude_per_latitude_degree(latitude)),
            },
            "The track, north up, to scale.",
        ),
    ] {
        let _ = writeln!(
            out,
            "<figure>{}<figcaption>{caption}</figcaption></figure>",
            svg::chart(&chart)
        );
    }
    out.push_str("</section>\n");
}

/// A 3x3 matrix with its uncertainties as a table.
fn matrix_table(out: &mut String, name: &str, m: &[[f64; 3]; 3], sd: &[[f64; 3]; 3]) {
    let _ = write!(
        out,
        r#"<table class="matrix"><thead><tr><th>{}</th><th>x</th><th>y</th><th>z</th></tr></thead><tbody>"#,
        esc(name)
    );
    for r in 0..3 {
        let _ = write!(out, "<tr><td>{}</td>", ["x", "y", "z"][r]);
        for c in 0..3 {
            let _ = write!(
                out,
                r#"<td class="num">{} ± {}</td>"#,
                num(m[r][c], 5),
                num(sd[r][c], 5)
            );
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>\n");
}

/// The static coefficients from both logs and the heads' temperature terms.
fn temperature_section(out: &mut String, q: &Quality, inputs: &Value) {
    let j = &q.joint;
    let source = match j.source {
        Source::FlightAndGround => "the flight and the ground rotation together",
        Source::Flight => "the flight alone (the ground log has no usable attitude)",
    };
    let _ = write!(
        out,
        r#"<section id="temperature"><h2>Static coefficients and temperature</h2>
<p>The static coefficients come from {} ({} flight and {} ground samples); each component's derivative order is chosen on both logs' held-out residual.</p>
<div class="wrap"><table id="joint"><thead><tr><th>Component</th><th>Order</th><th>Flight residual, nT/m</th><th>Ground residual, nT/m</th><th>Ground alone vs flight, nT/m (sigma)</th></tr></thead><tbody>
"#,
        esc(source),
        count(j.flight_rows),
        count(j.ground_rows)
    );
    for c in &j.components {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} ({})</td></tr>",
            c.component,
            count(c.order),
            num(c.flight_rms_nt_m, 3),
            opt(c.ground_rms_nt_m, 3),
            opt(c.change_nt_m, 2),
            opt(c.change_sigma, 1)
        );
    }
    out.push_str("</tbody></table></div>\n");
    let Some(t) = &j.temperature else {
        out.push_str("<p>No temperature terms: the logs carry no head temperatures, so the coefficients hold at the calibration's temperature only (a version 1 file).</p></section>\n");
        return;
    };
    let survey = match (
        at(inputs, "/settings/joint/survey_c/0").as_f64(),
        at(inputs, "/settings/joint/survey_c/1").as_f64(),
    ) {
        (Some(a), Some(b)) => Some([a, b]),
        _ => None,
    };
    let ground_c = t.ground_c.unwrap_or([f64::NAN; 2]);
    let _ = writeln!(
        out,
        "<p>Terms at {} degrees C; {}. Flight {} to {} degrees C, ground {} to {} degrees C; the heads' {}.</p>",
        num(t.reference_c, 1),
        esc(&crate::solve::joint::coverage_words(t.calibrated_c, survey)),
        num(t.flight_c[0], 1),
        num(t.flight_c[1], 1),
        num(ground_c[0], 1),
        num(ground_c[1], 1),
        esc(&t.lag_words()),
    );
    if let Some(words) = t.priors_words() {
        let _ = writeln!(out, "<p>{}.</p>", esc(words));
    }
    for (fitted, name) in t.terms_fitted.iter().zip(["x", "z"]) {
        if !fitted {
            let _ = writeln!(
                out,
                "<p>The {name} baseline's heads showed no temperature effect that both logs' held-out residual could see: their terms are zero, within their priors.</p>"
            );
        }
    }
    out.push_str(r#"<div class="wrap"><table id="heads"><thead><tr><th>Head</th><th>Scale x, y, z, ppm/°C</th><th>Offset x, y, z, nT/°C</th></tr></thead><tbody>
"#);
    let cell = |value: &[f64; 3], sigma: &[f64; 3], factor: f64, decimals: usize| {
        (0..3)
            .map(|a| {
                format!(
                    "{} ± {}",
                    num(factor * value[a], decimals),
                    num(factor * sigma[a], decimals)
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    // One row of a head's terms, as fitted or as a head-terms file gives them.
    let row = |out: &mut String, label: &str, h: &crate::solve::joint::HeadTerms| {
        let _ = writeln!(
            out,
            "<tr><td>{label}</td><td>{}</td><td>{}</td></tr>",
            esc(&cell(&h.scale_per_c, &h.scale_per_c_sigma, 1e6, 1)),
            esc(&cell(&h.offset_nt_per_c, &h.offset_nt_per_c_sigma, 1.0, 3))
        );
    };
    for h in &t.heads {
        row(out, &count(h.head), h);
        // Beside each head's fitted terms, the head-terms file's it had as priors.
        let sheet = at(inputs, "/settings/joint/measured_heads")
            .as_array()
            .and_then(|heads| {
                heads.iter().find_map(|m| {
                    serde_json::from_value::<crate::solve::joint::measured::MeasuredHead>(m.clone())
                        .ok()
                        .filter(|m| m.terms.head == h.head)
                })
            });
        if let Some(m) = sheet {
            row(
                out,
                &format!("{} (head-terms file)", count(h.head)),
                &m.terms,
            );
        }
    }
    out.push_str("</tbody></table></div>\n");
    if let Some(words) = crate::solve::joint::survey_words(j, survey) {
        let _ = writeln!(out, "<p id=\"survey-sigma\">{}</p>", esc(&words));
    }
    if let Some(words) = crate::solve::joint::warming_words(j) {
        let _ = writeln!(out, "<p id=\"survey-warming\">{}</p>", esc(&words));
    }
    out.push_str("</section>\n");
}

fn stage2_section(out: &mut String, q: &Quality) {
    let s2 = &q.stage2;
    let cs = &s2.common_scale;
    let common = match (cs.source, s2.total_field_nt) {
        (CommonScaleSource::TotalField, Some(f)) => format!(
            "from the total field {f:.1} nT at the rotation point (the fluxgates imply {} ± {} nT)",
            opt(cs.implied_total_field_nt, 0),
            opt(cs.implied_total_field_sigma_nt, 0)
        ),
        (_, Some(_)) => format!(
            "from the fluxgates' tolerance (± {} %): the total field given could not be used, see the warnings",
            num(100.0 * cs.sigma, 3)
        ),
        _ => format!(
            "from the fluxgates' tolerance (± {} %): no total field given",
            num(100.0 * cs.sigma, 3)
        ),
    };
    let _ = write!(
        out,
        r#"<section id="stage2"><h2>Stage 2: the ground rotation</h2>
<p>{} samples ({} with attitude), turned up to {} degrees. Common scale {}.</p>
<h3>Scale factors p with their uncertainty</h3>
<div class="wrap"><table id="scales"><thead><tr><th>Scale</th><th>p</th><th>± (1 sigma)</th><th>± %</th><th>Invariant cross-check</th></tr></thead><tbody>
"#,
        count(s2.samples_used),
        count(s2.attitude_samples),
        num(s2.rotation_deg, 0),
        esc(&common)
    );
    for (k, s) in s2.scales.iter().enumerate() {
        let name = s.component.name();
        let (p, sd) = (s.p, s.sigma);
        let pct = if p.is_finite() && sd.is_finite() {
            format!("{:.3}", 100.0 * sd / p)
        } else {
            "–".into()
        };
        let check = s2
            .invariant_scales
            .get(k)
            .map(|i| format!("{} ± {}", num(i.p, 5), num(i.sigma, 5)))
            .unwrap_or_else(|| "–".into());
        let _ = writeln!(
            out,
            r#"<tr><td>p_{}</td><td class="num">{}</td><td class="num">{}</td><td class="num">{pct}</td><td class="num">{check}</td></tr>"#,
            esc(name.get(1..).unwrap_or(name)),
            num(p, 5),
            num(sd, 5),
        );
    }
    let _ = write!(
        out,
        r#"</tbody></table></div>
<p>C_T on the ground: mean {} nT/m; its standard deviation over the rotation {} nT/m before stage 2, {} nT/m after. Curl (g_zx − g_xz) rms {} → {} nT/m. Noise {} nT/m.</p>
"#,
        num(s2.ct_mean_nt_m, 2),
        num(s2.ct_spread_before_nt_m, 3),
        num(s2.ct_spread_after_nt_m, 3),
        num(s2.curl_rms_before_nt_m, 3),
        num(s2.curl_rms_after_nt_m, 3),
        num(s2.noise_nt_m, 3),
    );
    if let Some(full) = &q.full_tensor {
        out.push_str("<h3>Full-tensor mixing per baseline</h3>\n<div class=\"wrap\">");
        matrix_table(out, "M_x", &full.mixing.x, &full.sigma.x);
        matrix_table(out, "M_z", &full.mixing.z, &full.sigma.z);
        out.push_str("</div>");
        if let Some(frame) = &full.frame {
            let lag = frame
                .ahrs_lag_s
                .iter()
                .map(|l| num(1e3 * l, 1))
                .collect::<Vec<_>>()
                .join(" / ");
            let (ratio, ratio_sd) = full.baseline_ratio.unwrap_or((f64::NAN, f64::NAN));
            let _ = writeln!(
                out,
                "<p>Frame from the AHRS: {} samples with a valid attitude, attitude noise {} degrees rms, AHRS {lag} ms later than the reference fluxgates. Baselines' scale ratio {} ± {}.</p>",
                count(frame.samples_used),
                num(frame.attitude_noise_deg, 2),
                num(ratio, 5),
                num(ratio_sd, 5),
            );
        }
        if let Some(w) = full.worst_prior_ratio.filter(|w| w.is_finite()) {
            let _ = writeln!(
                out,
                "<p>Worst cross-axis term's uncertainty: {:.0} % of its prior.</p>",
                100.0 * w
            );
        }
    }
    out.push_str(
        r#"<h3>Offset change since the flight</h3>
<p class="note">Fitted on the ground beside the scales and left out of the coefficients, which keep the flight's offsets. Tens of nT/m are usual; above 100 the solve warns.</p>
<div class="wrap"><table id="offset-change"><thead><tr><th>Component</th><th>nT/m</th><th>± (1 sigma)</th></tr></thead><tbody>
"#,
    );
    component_rows(
        out,
        &q.offset_change,
        |c: &OffsetChange| c.component,
        &[(|c| c.nt_m, 2), (|c| c.sigma, 2)],
    );
    out.push_str("</tbody></table></div></section>\n");
}

fn ground_section(out: &mut String, q: &Quality, figures: &Figures) {
    let source = if figures.coverage_from_attitude {
        "from the attitude: where each axis pointed in the world"
    } else {
        "from the field's direction in the instrument (the rotation has samples without attitude)"
    };
    let _ = write!(
        out,
        r#"<section id="ground"><h2>The ground rotation: coverage and C_T</h2>
<p>Where the instrument's axes pointed during the rotation ({source}): up at the top, down at the bottom, north, east, south and west across, on an equal-area map. Filled: visited; orange edge: not visited, and the guide asks for it; blank: not needed (the z axis need not point up).</p>
<div class="maps">"#
    );
    for axis in Axis::BOTH {
        let title = format!(
            "{} axis: {:.0} % of the sections visited",
            axis.name(),
            100.0 * figures.coverage_fractions[axis.index()]
        );
        let _ = write!(
            out,
            "<figure>{}<figcaption>{}</figcaption></figure>",
            svg::coverage_map(
                &figures.coverage[axis.index()],
                &Coverage::asked(axis, coverage::MAP_ROWS, coverage::MAP_COLS),
                coverage::MAP_ROWS,
                coverage::MAP_COLS,
                &title
            ),
            esc(&title)
        );
    }
    let _ = write!(
        out,
        r#"</div>
<figure>{}<figcaption>C_T over the rotation with the stage-1 coefficients alone (before stage 2, sd {} nT/m) and with the exported ones, the offset change since the flight taken out (after, sd {} nT/m). C_T does not change as the instrument turns: what varies is calibration error, the rest is the site's field and noise.</figcaption></figure>
</section>
"#,
        svg::chart(&Chart {
            width: 960.0,
            height: 280.0,
            x_label: "time since the rotation's start, s".into(),
            y_label: "C_T, nT/m".into(),
            lines: vec![
                Line {
                    name: "before stage 2".into(),
                    runs: &figures.ground_ct.before,
                    color: BEFORE,
                    width: 1.0,
                },
                Line {
                    name: "after".into(),
                    runs: &figures.ground_ct.after,
                    color: AFTER,
                    width: 1.0,
                },
            ],
            marks: Vec::new(),
            aspect: None,
        }),
        num(q.stage2.ct_spread_before_nt_m, 3),
        num(q.stage2.ct_spread_after_nt_m, 3),
    );
}

fn validation_section(out: &mut String, v: &Validations) {
    let _ = write!(
        out,
        r#"<section id="validation"><h2>Validation against the true tensor</h2>
<p>The coefficients applied to {} and compared with its true tensor (a simulated validation site).</p>
"#,
        esc(v.log.as_deref().unwrap_or("the validation log"))
    );
    let models = [
        (ExportedModel::FullTensor, v.full_tensor.as_ref()),
        (ExportedModel::ScaleOnly, Some(&v.scale_only)),
    ];
    for (model, val) in models {
        let Some(val) = val else { continue };
        let _ = write!(
            out,
            r#"<h3>{} model: {} samples, noise floor {} nT/m</h3><div class="wrap"><table><thead><tr><th>Component</th><th>RMS error (nT/m)</th><th>Ratio to the floor</th></tr></thead><tbody>"#,
            model,
            count(val.samples),
            num(val.noise_floor_nt_m, 3)
        );
        validation_rows(out, val);
        out.push_str("</tbody></table></div>\n");
    }
    out.push_str("</section>\n");
}

fn validation_rows(out: &mut String, val: &Validation) {
    component_rows(
        out,
        &val.components,
        |c| c.component,
        &[(|c| c.rms_nt_m, 3), (|c| c.ratio_to_floor, 2)],
    );
}

fn inputs_section(out: &mut String, inputs: &Value) {
    out.push_str(
        r#"<section id="inputs"><h2>Inputs and settings</h2>
<div class="wrap"><table id="input-files"><thead><tr><th>Log</th><th>File</th><th>Samples</th><th>SHA-256</th></tr></thead><tbody>
"#,
    );
    for (role, key) in [("flight", "/flight"), ("ground rotation", "/ground")] {
        let f = at(inputs, key);
        let _ = writeln!(
            out,
            r#"<tr><td>{role}</td><td class="t">{}</td><td class="num">{}</td><td class="t num sha">{}</td></tr>"#,
            esc(text(at(f, "/file"), "?")),
            json_num(at(f, "/samples"), 0),
            esc(text(at(f, "/sha256"), "?"))
        );
    }
    out.push_str(
        r#"</tbody></table></div>
<h3>Solver settings</h3>
<div class="wrap"><table id="settings"><thead><tr><th>Stage</th><th>Setting</th><th>Value</th></tr></thead><tbody>
"#,
    );
    if let Some(stages) = at(inputs, "/settings").as_object() {
        for (stage, values) in stages {
            if let Some(values) = values.as_object() {
                for (name, value) in values {
                    // (The sheet's own values are in the temperature section, beside the
                    // terms fitted with them.)
                    let cell = match value.as_array() {
                        Some(heads) if name == "measured_heads" => {
                            format!("{} heads' measured terms (--head-terms)", heads.len())
                        }
                        _ => setting(value),
                    };
                    let _ = writeln!(
                        out,
                        r#"<tr><td>{}</td><td class="t"><code>{}</code></td><td class="num">{}</td></tr>"#,
                        esc(stage),
                        esc(name),
                        esc(&cell)
                    );
                }
            }
        }
    }
    out.push_str("</tbody></table></div></section>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A real calibration's `quality` (the fixtures with `--validate` on a simulated site).
    /// When a quality type changes: `gradcal simulate ground --seed 1 --site 101
    /// --trajectory-seed 201 --survey-conditions --out val.mcap`, `gradcal --batch --validate
    /// val.mcap --out c.json`, and `c.json`'s `quality` here.
    fn example_quality() -> Quality {
        let text = include_str!("../solve/quality/example.json");
        Quality::from_value(&serde_json::from_str(text).unwrap()).unwrap()
    }

    fn fit(component: Component, order: usize, heldout: &[f64]) -> ComponentFit {
        ComponentFit {
            component,
            rms_before_nt_m: 1234.5,
            rms_after_nt_m: 0.72,
            improvement_ratio: 1714.6,
            order,
            noise_nt_m: 0.705,
            heldout_rms_nt_m: heldout.to_vec(),
            condition_number: 12.345,
        }
    }

    #[test]
    fn the_heldout_table_bolds_the_chosen_order_and_says_the_gain_asked() {
        let components = [
            fit(Component::Gxx, 1, &[2.0, 0.71, 0.7]),
            fit(Component::Gzz, 0, &[0.7]),
        ];
        let mut out = String::new();
        heldout_table(&mut out, &components, 0.02);
        // As many order columns as the longest row, each row as long as its own.
        assert_eq!(out.matches("<th>order ").count(), 3);
        assert!(out.contains(
            r#"<tr><td>gxx</td><td class="num">2.000</td><td class="num"><strong>0.710</strong></td><td class="num">0.700</td></tr>"#
        ));
        assert!(
            out.contains(r#"<tr><td>gzz</td><td class="num"><strong>0.700</strong></td></tr>"#)
        );
        assert!(out.contains("by more than 2 %"));
    }

    #[test]
    fn table_1_has_a_row_per_component_and_c_t_with_dashes_for_what_is_missing() {
        let components = [fit(Component::Gyz, 2, &[1.0, 0.8, 0.72])];
        let ct = CtFit {
            rms_before_nt_m: 2000.0,
            rms_after_nt_m: f64::NAN,
            improvement_ratio: f64::NAN,
        };
        let mut out = String::new();
        table_1(&mut out, &ct, &components);
        assert!(out.contains(
            r#"<td>gyz</td><td class="num">1234.500</td><td class="num">0.720</td><td class="num">1714.6</td><td class="num">0.705</td><td class="num">2</td><td class="num">12.35</td>"#
        ), "{out}");
        assert!(out.contains(
            r#"<tr><td>C_T</td><td class="num">2000.000</td><td class="num">–</td><td class="num">–</td>"#
        ), "{out}");
    }

    #[test]
    fn every_section_is_read_from_the_typed_quality() {
        let mut file = crate::coefficients::tests::example_file();
        let q = example_quality();
        file.quality = Some(q.to_value());
        let page = html(&file, &Figures::default());
        for id in [
            "stage1",
            "temperature",
            "stage2",
            "ground",
            "validation",
            "inputs",
        ] {
            assert!(page.contains(&format!(r#"<section id="{id}">"#)), "{id}");
        }
        // The figures are the file's.
        let s2 = &q.stage2;
        assert!(page.contains(&format!("mean {:.2} nT/m", s2.ct_mean_nt_m)));
        assert!(page.contains("<h3>full-tensor model:") && page.contains("<h3>scale-only model:"));
        assert!(!page.contains("cannot be read"));
    }

    #[test]
    fn what_a_warming_survey_costs_is_a_paragraph_of_its_own_after_the_survey_sigma() {
        let mut file = crate::coefficients::tests::example_file();
        let mut q = example_quality().to_value();
        file.quality = Some(q.clone());
        let page = html(&file, &Figures::default());
        // A file from before the figure: the survey sigma only.
        assert!(page.contains(r#"<p id="survey-sigma">"#));
        assert!(!page.contains("survey-warming"));
        for c in q["joint"]["components"].as_array_mut().unwrap() {
            c["survey_warming_nt_m_per_c_per_h"] = serde_json::json!(0.25);
        }
        file.quality = Some(q);
        let page = html(&file, &Figures::default());
        let (sigma, warming) = (
            page.find(r#"<p id="survey-sigma">"#).unwrap(),
            page.find(r#"<p id="survey-warming">A survey whose heads warm or cool"#)
                .unwrap(),
        );
        assert!(sigma < warming);
        assert!(!page[sigma..warming].contains("A survey whose heads"));
        assert!(page[warming..].contains("gxx 0.25, gyx 0.25"));
    }

    #[test]
    fn a_flight_far_above_the_floor_at_the_sensors_readings_is_said_beside_the_warnings() {
        let mut file = crate::coefficients::tests::example_file();
        let q = example_quality();
        file.quality = Some(q.to_value());
        let floors: Vec<f64> = q.stage1.components.iter().map(|c| c.noise_nt_m).collect();
        let at = |ratios: [f64; 6]| Figures {
            fig3_at_sensors_rms_nt_m: Some(std::array::from_fn(|i| ratios[i] * floors[i])),
            fig3_sensors_c: Some([1.5, 9.0]),
            ..Figures::default()
        };
        // Near the floor (or without the heads' temperatures): the caption under Fig. 3 only.
        for figures in [Figures::default(), at([1.1, 1.3, 1.9, 1.2, 1.0, 1.5])] {
            let page = html(&file, &figures);
            assert!(!page.contains(r#"id="at-sensors""#));
        }
        let page = html(&file, &at([1.1, 1.3, 1.9, 1.2, 1.0, 24.3]));
        let note = &page[page.find(r#"<p class="warn" id="at-sensors">"#).unwrap()..];
        assert!(
            note.contains("leaves up to 24.3x the noise floor on this flight (gzz")
                && note.contains("its heads&#39; sensors read 1.5 to 9.0 degrees C")
                && note.contains("let them settle before the survey"),
            "{}",
            &note[..400]
        );
        // Beside the warnings, in the summary, and no green "every check passed" alone.
        assert!(page.find(r#"id="at-sensors""#) < page.find(r#"<section id="stage1">"#));
        assert!(
            q.warnings.is_empty(),
            "the example's solve warns of nothing"
        );
        assert!(!page.contains(r#"<p class="good">No warnings"#));
        // As far above the floor at the cores' temperatures (a poor fit, not the sensors):
        // not said as the cores' lag.
        let mut poor = q.clone();
        for c in &mut poor.stage1.components {
            c.rms_after_nt_m = 20.0 * c.noise_nt_m;
        }
        file.quality = Some(poor.to_value());
        let page = html(&file, &at([1.1, 1.3, 1.9, 1.2, 1.0, 24.3]));
        assert!(!page.contains(r#"id="at-sensors""#));
    }

    #[test]
    fn a_quality_section_of_another_shape_is_said_and_the_rest_shown() {
        let mut file = crate::coefficients::tests::example_file();
        let mut q = example_quality().to_value();
        q["stage2"].as_object_mut().unwrap().remove("ct_mean_nt_m");
        file.quality = Some(q);
        let page = html(&file, &Figures::default());
        assert!(
            page.contains("cannot be read (missing field `ct_mean_nt_m`"),
            "{}",
            &page[page.find("<section id=\"quality\"").unwrap_or(0)..][..300]
        );
        assert!(page.contains(r#"<section id="inputs">"#));
        assert!(!page.contains(r#"<section id="stage1">"#));
    }

    #[test]
    fn words_from_the_logs_cannot_break_the_page() {
        let mut file = crate::coefficients::tests::example_file();
        file.instrument.serial = "<b>GT&42</b>".into();
        let mut q = example_quality();
        q.stage1.selection = "t < 5 & \"x\"".into();
        q.stage1.components[0].rms_after_nt_m = f64::NAN;
        q.warnings = vec![Warning::Read("<script>alert(1)</script> ]]> &amp;".into())];
        q.validation = None;
        file.quality = Some(q.to_value());
        file.inputs = Some(serde_json::json!({
            "flight": {"file": "a<b>.mcap", "sha256": "00", "samples": 3},
            "settings": {"stage1": {"selection": "<x>"}},
        }));
        let page = html(&file, &Figures::default());
        let doc = roxmltree::Document::parse_with_options(
            &page,
            roxmltree::ParsingOptions {
                allow_dtd: true,
                ..Default::default()
            },
        )
        .expect("well-formed");
        assert!(!doc.descendants().any(|n| n.has_tag_name("script")));
        let text: String = doc
            .descendants()
            .filter(|n| n.is_text())
            .filter_map(|n| n.text())
            .collect();
        for shown in [
            "<b>GT&42</b>",
            "<script>alert(1)</script> ]]> &amp;",
            "a<b>.mcap",
            "t < 5 & \"x\"",
        ] {
            assert!(text.contains(shown), "{shown} not shown as text");
        }
        // A missing number is a dash, not a zero; no figures, no position: said in words.
        assert!(text.contains("–"));
        assert!(text.contains("no position"));
    }
}
