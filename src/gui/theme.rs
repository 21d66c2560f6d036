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
        Color32::from_rgb(0, 110, 20)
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
    v.warn_fg_color = Color32::from_rgb(150, 70, 0);
    v.error_fg_color = Color32::from_rgb(180, 0, 0);
    v.hyperlink_color = Color32::from_rgb(0, 60, 170);
    v.selection.bg_fill = Color32::from_rgb(0, 80, 200);
    v.selection.stroke = Stroke::new(2.0, Color32::WHITE);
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
    v.widgets.noninteractive.fg_stroke = Stroke::new(1.0, Color32::from_gray(235));
    v.widgets.inactive.fg_stroke = Stroke::new(1.5, Color32::from_gray(245));
    v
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
