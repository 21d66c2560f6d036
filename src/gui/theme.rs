//! Looks for the field: a high-contrast light theme that reads in sunlight (black on white,
//! strong outlines), a dark one, larger text than egui's default, and controls big enough for
//! gloved hands. The UI scale is egui's zoom factor.

use eframe::egui;
use egui::{Color32, FontFamily, FontId, Stroke, TextStyle, Theme, Visuals};

use super::settings::ThemeChoice;

/// Colour of "done / good" marks.
pub fn good(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_rgb(90, 220, 110)
    } else {
        Color32::from_rgb(0, 95, 20)
    }
}

/// Background of a screen's failure box.
pub fn problem_fill(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_rgb(60, 20, 20)
    } else {
        Color32::from_rgb(255, 236, 236)
    }
}

/// Colour of visited coverage sections.
pub fn filled(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_rgb(40, 170, 90)
    } else {
        Color32::from_rgb(0, 120, 40)
    }
}

/// Edge of map cells still needed.
pub fn needed(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_rgb(255, 170, 60)
    } else {
        Color32::from_rgb(190, 90, 0)
    }
}

/// Colour of sections still to visit.
pub fn empty(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_gray(55)
    } else {
        Color32::from_gray(222)
    }
}

fn sunlight() -> Visuals {
    let mut v = Visuals::light();
    let ink = Color32::BLACK;
    v.override_text_color = Some(ink);
    v.panel_fill = Color32::WHITE;
    v.window_fill = Color32::WHITE;
    v.extreme_bg_color = Color32::WHITE;
    v.faint_bg_color = Color32::from_gray(236);
    v.weak_text_color = Some(Color32::from_gray(70));
    v.warn_fg_color = Color32::from_rgb(130, 60, 0);
    v.error_fg_color = Color32::from_rgb(160, 0, 0);
    v.hyperlink_color = Color32::from_rgb(0, 60, 170);
    // Every text is black (override_text_color), so the selection is a light blue under it;
    // its stroke, which egui also draws around a focused text field, is black.
    v.selection.bg_fill = Color32::from_rgb(140, 190, 255);
    v.selection.stroke = Stroke::new(2.0, ink);
    let w = &mut v.widgets;
    w.noninteractive.bg_stroke = Stroke::new(1.0, Color32::from_gray(120));
    w.noninteractive.fg_stroke = Stroke::new(1.0, ink);
    for s in [&mut w.inactive, &mut w.hovered, &mut w.active, &mut w.open] {
        s.bg_stroke = Stroke::new(1.5, Color32::from_gray(40));
        s.fg_stroke = Stroke::new(1.5, ink);
    }
    w.inactive.weak_bg_fill = Color32::from_gray(225);
    w.inactive.bg_fill = Color32::from_gray(225);
    w.hovered.weak_bg_fill = Color32::from_gray(200);
    w.active.weak_bg_fill = Color32::from_gray(175);
    v
}

fn dark() -> Visuals {
    let mut v = Visuals::dark();
    v.override_text_color = Some(Color32::from_gray(240));
    v.weak_text_color = Some(Color32::from_gray(165));
    v.error_fg_color = Color32::from_rgb(255, 110, 110);
    v.widgets.noninteractive.fg_stroke = Stroke::new(1.0, Color32::from_gray(235));
    v.widgets.inactive.fg_stroke = Stroke::new(1.5, Color32::from_gray(245));
    // Edges on every control, not only a fill a shade off the panel's.
    for w in [
        &mut v.widgets.inactive,
        &mut v.widgets.hovered,
        &mut v.widgets.active,
        &mut v.widgets.open,
    ] {
        w.bg_stroke = Stroke::new(1.0, Color32::from_gray(150));
    }
    v
}

/// Colour of a progress bar's done part (its empty part is [`empty`], with an edge).
pub fn progress_fill(visuals: &Visuals) -> Color32 {
    if visuals.dark_mode {
        Color32::from_rgb(60, 150, 255)
    } else {
        Color32::from_rgb(0, 80, 200)
    }
}

/// A progress bar that can be read in sunlight: the done part dark blue (light in the dark
/// theme), the part to go grey, an edge around both, the percentage beside it.
pub fn progress_bar(ui: &mut egui::Ui, fraction: f32, height: f32) -> egui::Response {
    let visuals = ui.visuals().clone();
    ui.horizontal(|ui| {
        let width = (ui.available_width() - 60.0).max(60.0);
        let (rect, response) =
            ui.allocate_exact_size(egui::vec2(width, height), egui::Sense::hover());
        let painter = ui.painter();
        painter.rect_filled(rect, 2.0, empty(&visuals));
        let mut done = rect;
        done.set_width(rect.width() * fraction.clamp(0.0, 1.0));
        painter.rect_filled(done, 2.0, progress_fill(&visuals));
        painter.rect_stroke(
            rect,
            2.0,
            visuals.widgets.inactive.bg_stroke,
            egui::StrokeKind::Inside,
        );
        ui.label(format!("{:.0} %", 100.0 * fraction));
        response
    })
    .inner
}

/// Sets the theme and scale.
pub fn apply(ctx: &egui::Context, choice: ThemeChoice, scale: f32) {
    ctx.set_visuals_of(Theme::Light, sunlight());
    ctx.set_visuals_of(Theme::Dark, dark());
    ctx.set_theme(match choice {
        ThemeChoice::Sunlight => Theme::Light,
        ThemeChoice::Dark => Theme::Dark,
    });
    ctx.all_styles_mut(|style| {
        use FontFamily::{Monospace, Proportional};
        style.text_styles = [
            (TextStyle::Heading, FontId::new(24.0, Proportional)),
            (TextStyle::Body, FontId::new(16.0, Proportional)),
            (TextStyle::Monospace, FontId::new(15.0, Monospace)),
            (TextStyle::Button, FontId::new(16.0, Proportional)),
            (TextStyle::Small, FontId::new(13.0, Proportional)),
        ]
        .into();
        style.spacing.interact_size.y = 30.0;
        style.spacing.button_padding = egui::vec2(10.0, 5.0);
        style.spacing.item_spacing = egui::vec2(8.0, 6.0);
    });
    ctx.set_zoom_factor(scale);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// WCAG 2 relative luminance of an opaque colour.
    fn luminance(c: Color32) -> f64 {
        let lin = |v: u8| {
            let v = v as f64 / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c.r()) + 0.7152 * lin(c.g()) + 0.0722 * lin(c.b())
    }

    /// `fg` (premultiplied, maybe translucent) drawn over the opaque `bg`.
    fn over(fg: Color32, bg: Color32) -> Color32 {
        let a = fg.a() as f64 / 255.0;
        let mix = |f: u8, b: u8| (f as f64 + b as f64 * (1.0 - a)).round().min(255.0) as u8;
        Color32::from_rgb(
            mix(fg.r(), bg.r()),
            mix(fg.g(), bg.g()),
            mix(fg.b(), bg.b()),
        )
    }

    fn contrast(fg: Color32, bg: Color32) -> f64 {
        let (a, b) = (luminance(over(fg, bg)), luminance(bg));
        (a.max(b) + 0.05) / (a.min(b) + 0.05)
    }

    /// A named foreground on a background.
    type Pair = (&'static str, Color32, Color32);

    /// Every text colour of the app on every background it is drawn on, and every control's
    /// edge and the progress bar's parts on theirs.
    fn pairs(v: &Visuals) -> (Vec<Pair>, Vec<Pair>) {
        let w = &v.widgets;
        let text = v.text_color();
        let mut texts = Vec::new();
        for (name, bg) in [
            ("panel", v.panel_fill),
            ("window", v.window_fill),
            ("text field", v.extreme_bg_color),
            ("stripe", v.faint_bg_color),
            ("button", w.inactive.weak_bg_fill),
            ("button fill", w.inactive.bg_fill),
            ("hovered button", w.hovered.weak_bg_fill),
            ("pressed button", w.active.weak_bg_fill),
            ("selection", v.selection.bg_fill),
        ] {
            texts.push((name, text, bg));
        }
        for (name, fg) in [
            ("weak text", v.weak_text_color()),
            ("warning", v.warn_fg_color),
            ("error", v.error_fg_color),
            ("good", good(v)),
            ("link", v.hyperlink_color),
        ] {
            texts.push((name, fg, v.panel_fill));
        }
        texts.push(("error in its box", v.error_fg_color, problem_fill(v)));
        let edges = vec![
            ("button edge", w.inactive.bg_stroke.color, v.panel_fill),
            (
                "focused field edge",
                v.selection.stroke.color,
                v.extreme_bg_color,
            ),
            ("progress done", progress_fill(v), empty(v)),
            ("progress edge", w.inactive.bg_stroke.color, v.panel_fill),
            ("visited cell", filled(v), empty(v)),
            ("needed cell edge", needed(v), empty(v)),
        ];
        (texts, edges)
    }

    #[test]
    fn every_text_reads_in_sunlight_and_every_control_has_an_edge() {
        for (theme, v, least) in [("Sunlight", sunlight(), 7.0), ("dark", dark(), 4.5)] {
            let (texts, edges) = pairs(&v);
            let mut report = Vec::new();
            for (name, fg, bg) in texts {
                let c = contrast(fg, bg);
                report.push(format!("{theme} {name}: {c:.1}"));
                assert!(
                    c >= least,
                    "{theme}: text on {name} is {c:.2}:1 (at least {least})"
                );
            }
            // WCAG's 3:1 for the parts of a control.
            for (name, fg, bg) in edges {
                let c = contrast(fg, bg);
                report.push(format!("{theme} {name}: {c:.1}"));
                assert!(c >= 3.0, "{theme}: {name} is {c:.2}:1 (at least 3)");
            }
            eprintln!("{}", report.join("\n"));
        }
    }
}
