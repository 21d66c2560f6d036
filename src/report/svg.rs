//! The few SVG primitives the report draws, written by hand (smaller than a plotting crate):
//! a line chart with one or two vertical scales and round ticks, and the coverage map. Every
//! string that reaches the page goes through [`esc`]; no figure refers to anything outside it.

use std::fmt::Write as _;

use crate::series::nice_step;

/// Text made safe for HTML and XML alike (content and attribute values).
pub fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            // Control characters are not allowed in XML 1.0; nothing of ours has them.
            c if c.is_control() && c != '\n' && c != '\t' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// One series of a chart: its runs (each its own polyline, so gaps stay open), in one colour.
pub struct Line<'a> {
    pub name: String,
    pub runs: &'a [Vec<[f64; 2]>],
    pub color: &'static str,
    pub width: f64,
}

/// A dashed horizontal mark across the chart (a noise floor).
pub struct Mark {
    pub value: f64,
    pub color: &'static str,
}

/// A line chart. The scales fit its lines and marks; with `aspect`, one unit of y is drawn
/// `aspect` times as long as one of x (a track: 1 / cos latitude).
pub struct Chart<'a> {
    pub width: f64,
    pub height: f64,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line<'a>>,
    pub marks: Vec<Mark>,
    pub aspect: Option<f64>,
}

/// A range with its ticks.
struct Scale {
    lo: f64,
    hi: f64,
    step: f64,
}

impl Scale {
    /// Fits `[lo, hi]` with a margin and about `ticks` round ticks.
    fn fit(lo: f64, hi: f64, ticks: f64) -> Scale {
        let (lo, hi) = if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        let span = hi - lo;
        let pad = if span > 0.0 {
            0.04 * span
        } else {
            0.5 * lo.abs().max(1.0)
        };
        let (lo, hi) = (lo - pad, hi + pad);
        Scale {
            lo,
            hi,
            step: nice_step((hi - lo) / ticks),
        }
    }

    fn ticks(&self) -> impl Iterator<Item = f64> + '_ {
        let first = (self.lo / self.step).ceil() as i64;
        let last = (self.hi / self.step).floor() as i64;
        (first..=last.min(first + 50)).map(|k| k as f64 * self.step)
    }

    /// A tick's label with as many decimals as the step needs.
    fn label(&self, v: f64) -> String {
        let decimals = (-self.step.log10().floor()).max(0.0) as usize;
        let v = if v.abs() < self.step * 1e-9 { 0.0 } else { v };
        format!("{v:.decimals$}")
    }
}

fn extent<'a>(points: impl Iterator<Item = &'a [f64; 2]>, k: usize) -> (f64, f64) {
    points
        .map(|p| p[k])
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// Room around the plot area for ticks and labels.
const LEFT: f64 = 78.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 46.0;

/// The chart as an `<svg>` element.
pub fn chart(c: &Chart) -> String {
    let (x0, x1) = (LEFT, c.width - RIGHT);
    let (y0, y1) = (TOP, c.height - BOTTOM);
    let points = || c.lines.iter().flat_map(|l| l.runs.iter().flatten());
    let (xl, xh) = extent(points(), 0);
    let (yl, yh) = c.marks.iter().fold(extent(points(), 1), |(lo, hi), m| {
        (lo.min(m.value), hi.max(m.value))
    });
    let mut xs = Scale::fit(xl, xh, 8.0);
    let mut ys = Scale::fit(yl, yh, 6.0);
    if let Some(aspect) = c.aspect {
        // Widen whichever range is short so both keep the aspect on the plot area.
        let (w, h) = (x1 - x0, y1 - y0);
        let per_px = ((xs.hi - xs.lo) / w).max((ys.hi - ys.lo) * aspect / h);
        let (xm, ym) = ((xs.lo + xs.hi) / 2.0, (ys.lo + ys.hi) / 2.0);
        let (half_x, half_y) = (per_px * w / 2.0, per_px * h / aspect / 2.0);
        // `fit` pads by 4 % of the span on each side.
        xs = Scale::fit(xm - half_x / 1.08, xm + half_x / 1.08, 8.0);
        ys = Scale::fit(ym - half_y / 1.08, ym + half_y / 1.08, 6.0);
    }
    let px = |x: f64| x0 + (x - xs.lo) / (xs.hi - xs.lo) * (x1 - x0);
    let py = |y: f64| y1 - (y - ys.lo) / (ys.hi - ys.lo) * (y1 - y0);

    let mut out = String::new();
    let _ = write!(
        out,
        r#"<svg viewBox="0 0 {w} {h}" role="img" font-size="13" font-family="sans-serif"><title>{title}</title>"#,
        w = c.width,
        h = c.height,
        title = esc(&c.y_label),
    );
    let _ = write!(
        out,
        r##"<rect x="{x0}" y="{y0}" width="{:.1}" height="{:.1}" fill="#fff" stroke="#444"/>"##,
        x1 - x0,
        y1 - y0
    );
    // Grid lines with their ticks' numbers: x below, y on the left.
    for x in xs.ticks() {
        let p = px(x);
        let _ = write!(
            out,
            r##"<path d="M{p:.1} {y0}V{y1}" stroke="#ddd"/><text x="{p:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            y1 + 16.0,
            esc(&xs.label(x))
        );
    }
    for y in ys.ticks() {
        let p = py(y);
        let _ = write!(
            out,
            r##"<path d="M{x0} {p:.1}H{x1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            x0 - 5.0,
            p + 4.0,
            esc(&ys.label(y))
        );
    }
    for m in &c.marks {
        let _ = write!(
            out,
            r#"<path d="M{x0} {:.1}H{x1}" stroke="{}" stroke-width="1.5" stroke-dasharray="6 4"/>"#,
            py(m.value),
            m.color
        );
    }
    for l in &c.lines {
        for run in l.runs.iter().filter(|r| !r.is_empty()) {
            let _ = write!(
                out,
                r#"<polyline fill="none" stroke="{}" stroke-width="{}" stroke-linejoin="round" points=""#,
                l.color, l.width
            );
            for (i, p) in run.iter().filter(|p| p[1].is_finite()).enumerate() {
                let sep = if i == 0 { "" } else { " " };
                let _ = write!(out, "{sep}{:.1},{:.1}", px(p[0]), py(p[1]));
            }
            out.push_str(r#""/>"#);
        }
    }
    // Axis labels, and a legend along the top in the lines' colours.
    let _ = write!(
        out,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        (x0 + x1) / 2.0,
        c.height - 8.0,
        esc(&c.x_label)
    );
    let _ = write!(
        out,
        r#"<text transform="translate(16 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
        (y0 + y1) / 2.0,
        esc(&c.y_label)
    );
    let mut x = x0;
    let y = TOP - 9.0;
    for l in c.lines.iter().filter(|l| !l.name.is_empty()) {
        let _ = write!(
            out,
            r#"<path d="M{x:.1} {y}h18" stroke="{}" stroke-width="3"/><text x="{:.1}" y="{:.1}">{}</text>"#,
            l.color,
            x + 22.0,
            y + 4.0,
            esc(&l.name),
        );
        x += 32.0 + 7.0 * l.name.chars().count() as f64;
    }
    out.push_str("</svg>");
    out
}

/// A coverage map (see [`crate::coverage::Coverage::grid`]): `cells` row by row from up to
/// down, columns from north through east, south and west; visited cells filled, cells the
/// guide asks for (`asked`) and not visited outlined, the rest blank.
pub fn coverage_map(
    cells: &[bool],
    asked: &[bool],
    rows: usize,
    cols: usize,
    title: &str,
) -> String {
    // The map is drawn about 400 px wide of its 650 units: its words are 22 units, so they
    // read at the page's 13 px (they were 8).
    let cell = 16.0;
    let (x0, y0) = (78.0, 12.0);
    let (w, h) = (cols as f64 * cell, rows as f64 * cell);
    let mut out = String::new();
    let _ = write!(
        out,
        r##"<svg viewBox="0 0 {:.0} {:.0}" role="img" font-size="22" font-family="sans-serif"><title>{}</title><rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="#e8e8e8" stroke="#222"/>"##,
        x0 + w + 16.0,
        y0 + h + 34.0,
        esc(title)
    );
    for (i, &visited) in cells.iter().enumerate() {
        let (r, c) = (i / cols, i % cols);
        let style = match (visited, asked.get(i).copied().unwrap_or(true)) {
            (true, _) => r##"fill="#1f6fb4""##,
            (false, true) => r##"fill="#e8e8e8" stroke="#be5a00" stroke-width="1.5""##,
            (false, false) => r##"fill="#ffffff""##,
        };
        let _ = write!(
            out,
            r#"<rect x="{:.1}" y="{:.1}" width="{}" height="{}" {style}/>"#,
            x0 + c as f64 * cell + 1.0,
            y0 + r as f64 * cell + 1.0,
            cell - 2.0,
            cell - 2.0
        );
    }
    for (f, name) in [(0.0, "N"), (0.25, "E"), (0.5, "S"), (0.75, "W"), (1.0, "N")] {
        let _ = write!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{name}</text>"#,
            x0 + f * w,
            y0 + h + 26.0
        );
    }
    for (f, name) in [(0.0, "up"), (0.5, "level"), (1.0, "down")] {
        let _ = write!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{name}</text>"#,
            x0 - 6.0,
            y0 + f * h
                + 7.0
                + if f == 0.0 {
                    9.0
                } else if f == 1.0 {
                    -7.0
                } else {
                    0.0
                }
        );
    }
    out.push_str("</svg>");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_for_html_and_xml() {
        assert_eq!(
            esc(r#"<a href="x">&'"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
    }

    #[test]
    fn ticks_are_round_and_inside_the_range() {
        let s = Scale::fit(161.3, 170.2, 5.0);
        let ticks: Vec<f64> = s.ticks().collect();
        assert_eq!(s.step, 2.0);
        assert!(ticks.iter().all(|t| *t >= s.lo && *t <= s.hi));
        assert_eq!(s.label(164.0), "164");
        let s = Scale::fit(-0.003, 0.004, 5.0);
        assert_eq!(s.label(0.002), "0.002");
        // A flat series still gets a range.
        let s = Scale::fit(5.0, 5.0, 5.0);
        assert!(s.hi > s.lo);
    }

    #[test]
    fn a_chart_draws_each_run_as_its_own_line_over_the_plot_area() {
        let runs = vec![vec![[0.0, 1000.0], [1.0, -1000.0]], vec![[3.0, 500.0]]];
        let svg = chart(&Chart {
            width: 600.0,
            height: 200.0,
            x_label: "t, s".into(),
            y_label: "gxx, nT/m".into(),
            lines: vec![Line {
                name: "before".into(),
                runs: &runs,
                color: "#1f77b4",
                width: 1.0,
            }],
            marks: vec![Mark {
                value: 1200.0,
                color: "#555",
            }],
            aspect: None,
        });
        assert_eq!(svg.matches("<polyline").count(), 2);
        let ys: Vec<f64> = svg
            .split("points=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .split(' ')
            .map(|p| p.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        // Inside the plot area, and the scale stretched to the mark above the data.
        assert!(
            ys.iter().all(|y| (TOP..=200.0 - BOTTOM).contains(y)),
            "{ys:?}"
        );
        assert!(ys[0] > TOP + 10.0, "{ys:?}");
        assert!(svg.contains("stroke-dasharray"));
    }
}
