//! Screen 1's two painters: the equal-area coverage map of an axis, and the attitude dial.

use eframe::egui;

use egui::{Align2, Color32, FontId, RichText, Sense, Stroke, Vec2, vec2};
use nalgebra::Vector3;

use super::super::theme;
use crate::coverage::{self, Axis, Coverage};

/// An equal-area map of one axis's coverage: up at the top, down at the bottom, N E S W
/// across; visited cells filled, the axis's direction now ringed.
pub(super) fn coverage_map(
    ui: &mut egui::Ui,
    coverage: &Coverage,
    axis: Axis,
    now: Option<Vector3<f64>>,
    size: Vec2,
) {
    // Room on the left for "up"/"down", below for the compass points, and at the sides for
    // the ring around a direction on the edge.
    let margin = vec2(52.0, 10.0);
    let (response, painter) = ui.allocate_painter(
        size + vec2(margin.x + margin.y, 24.0 + margin.y),
        Sense::hover(),
    );
    let rect = egui::Rect::from_min_size(response.rect.min + margin, size);
    let visuals = ui.visuals();
    let (full, empty, ink) = (
        theme::filled(visuals),
        theme::empty(visuals),
        visuals.text_color(),
    );
    let (rows, cols) = (coverage::MAP_ROWS, coverage::MAP_COLS);
    let cell = vec2(size.x / cols as f32, size.y / rows as f32);
    let asked = Coverage::asked(axis, rows, cols);
    let needed = theme::needed(visuals);
    for (i, visited) in coverage.grid(axis, rows, cols).into_iter().enumerate() {
        let (r, c) = (i / cols, i % cols);
        let min = rect.min + vec2(c as f32 * cell.x, r as f32 * cell.y);
        let cell_rect = egui::Rect::from_min_size(min, cell).shrink(0.5);
        match (visited, asked[i]) {
            (true, _) => {
                painter.rect_filled(cell_rect, 0.0, full);
            }
            // Still needed: the empty colour with a strong edge.
            (false, true) => {
                painter.rect_filled(cell_rect, 0.0, empty);
                painter.rect_stroke(
                    cell_rect.shrink(1.0),
                    0.0,
                    Stroke::new(1.5, needed),
                    egui::StrokeKind::Inside,
                );
            }
            // Not asked for (the z axis pointing up): blank, the panel's own colour.
            (false, false) => {}
        }
    }
    painter.rect_stroke(rect, 0.0, Stroke::new(1.0, ink), egui::StrokeKind::Outside);
    let font = FontId::proportional(16.0);
    for (f, name) in [(0.0, "N"), (0.25, "E"), (0.5, "S"), (0.75, "W"), (1.0, "N")] {
        let x = rect.left() + f * rect.width();
        painter.text(
            egui::pos2(x, rect.bottom() + 2.0),
            Align2::CENTER_TOP,
            name,
            font.clone(),
            ink,
        );
    }
    for (anchor, align, name) in [
        (rect.left_top(), Align2::RIGHT_TOP, "up"),
        (rect.left_center(), Align2::RIGHT_CENTER, "level"),
        (rect.left_bottom(), Align2::RIGHT_BOTTOM, "down"),
    ] {
        painter.text(anchor - vec2(4.0, 0.0), align, name, font.clone(), ink);
    }
    if let Some(d) = now {
        let [u, v] = coverage::map_position(&d);
        let p = rect.min + vec2(u as f32 * rect.width(), v as f32 * rect.height());
        let ring = if visuals.dark_mode {
            Color32::WHITE
        } else {
            Color32::BLACK
        };
        painter.circle_stroke(p, 7.0, Stroke::new(3.0, ring));
        painter.circle_stroke(p, 9.5, Stroke::new(1.5, Color32::from_rgb(230, 120, 0)));
    }
    response.on_hover_text(format!(
        "{:.0} % of the sections visited",
        100.0 * coverage.fractions()[axis.index()]
    ));
}

/// The instrument's axes in the world, seen from the south-west and a little above.
pub(super) fn attitude_view(ui: &mut egui::Ui, attitude_deg: Option<[f64; 3]>, size: f32) {
    let (response, painter) = ui.allocate_painter(vec2(size, size), Sense::hover());
    let centre = response.rect.min + vec2(size / 2.0, size / 2.0);
    let radius = size * 0.38;
    let visuals = ui.visuals();
    let ink = visuals.text_color();
    painter.circle_stroke(centre, radius, Stroke::new(1.0, visuals.weak_text_color()));
    let (az, el) = (45f64.to_radians(), 25f64.to_radians());
    let right = Vector3::new(-az.sin(), az.cos(), 0.0);
    let up = Vector3::new(el.sin() * az.cos(), el.sin() * az.sin(), -el.cos());
    let project = |v: Vector3<f64>| vec2((v.dot(&right)) as f32, -(v.dot(&up)) as f32) * radius;
    let font = FontId::proportional(13.0);
    let weak = visuals.weak_text_color();
    for (v, name) in [(Vector3::x(), "N"), (-Vector3::z(), "up")] {
        let end = project(v);
        painter.line_segment([centre, centre + end], Stroke::new(1.0, weak));
        // The name beyond the circle, where neither the circle nor its line crosses it.
        let at = centre + end.normalized() * (radius + 10.0);
        painter.text(at, Align2::CENTER_CENTER, name, font.clone(), weak);
    }
    let Some(att) = attitude_deg else {
        painter.text(centre, Align2::CENTER_CENTER, "no attitude", font, ink);
        return;
    };
    let [r, p, y] = att.map(f64::to_radians);
    let rot = crate::geometry::nav_from_body(r, p, y);
    let colors = if visuals.dark_mode {
        [
            Color32::from_rgb(255, 90, 90),
            Color32::from_rgb(80, 220, 100),
            Color32::from_rgb(110, 160, 255),
        ]
    } else {
        [
            Color32::from_rgb(210, 30, 30),
            Color32::from_rgb(20, 150, 40),
            Color32::from_rgb(30, 80, 230),
        ]
    };
    for (i, name) in ["x", "y", "z"].into_iter().enumerate() {
        let mut body = Vector3::zeros();
        body[i] = 1.0;
        let v = project(rot * body);
        painter.arrow(centre, v, Stroke::new(3.0, colors[i]));
        painter.text(
            centre + v * 1.12,
            Align2::CENTER_CENTER,
            name,
            font.clone(),
            colors[i],
        );
    }
    ui.label(
        RichText::new(format!(
            "roll {}°  pitch {}°\nheading {}°",
            whole_degrees(att[0]),
            whole_degrees(att[1]),
            whole_degrees(att[2].round().rem_euclid(360.0))
        ))
        .size(13.0),
    );
}

/// An angle to the nearest degree as shown: "-0" reads as 0 (a level instrument wobbling
/// by a tenth of a degree would show "pitch -0°").
fn whole_degrees(deg: f64) -> String {
    format!("{:.0}", deg.round() + 0.0)
}

#[cfg(test)]
mod tests {
    use super::whole_degrees;

    #[test]
    fn a_level_instrument_reads_zero_not_minus_zero() {
        assert_eq!(whole_degrees(-0.3), "0");
        assert_eq!(whole_degrees(-0.6), "-1");
        assert_eq!(whole_degrees(12.4), "12");
        assert_eq!(whole_degrees(359.6_f64.round().rem_euclid(360.0)), "0");
    }
}
