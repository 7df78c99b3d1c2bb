//! The screens, and the parts of the window around them (top bar, trials, messages).

pub mod curves;
pub mod reference;
pub mod review;
pub mod session;
pub mod tracking;

use std::path::PathBuf;

use super::commands::AppCommand;
use super::state::Screen;
use super::widgets::frame_view::ViewTransform;
use super::SagittaApp;

/// A file dialog for session files.
fn session_dialog() -> rfd::FileDialog {
    rfd::FileDialog::new().add_filter("Sagitta session", &["json"])
}

/// The top bar: file commands, undo and redo, the screen tabs.
pub fn top_bar_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    egui::Panel::top("top_bar").show(ui, |ui| {
        ui.add_space(2.0);
        ui.horizontal_wrapped(|ui| {
            if ui.button("New").clicked() {
                app.push(AppCommand::NewSession);
            }
            if ui.button("Open…").clicked() {
                if let Some(p) = session_dialog().pick_file() {
                    app.push(AppCommand::OpenSession(p));
                }
            }
            if ui.button("Open demo").clicked() {
                app.push(AppCommand::OpenDemo);
            }
            let has_doc = app.state.doc.is_some();
            let has_path = app.state.doc.as_ref().is_some_and(|d| d.path.is_some());
            if ui
                .add_enabled(has_doc, egui::Button::new("Save"))
                .on_hover_text("Ctrl+S")
                .clicked()
            {
                if has_path {
                    app.push(AppCommand::SaveSession);
                } else if let Some(p) = save_as_dialog() {
                    app.push(AppCommand::SaveSessionAs(p));
                }
            }
            if ui
                .add_enabled(has_doc, egui::Button::new("Save as…"))
                .clicked()
            {
                if let Some(p) = save_as_dialog() {
                    app.push(AppCommand::SaveSessionAs(p));
                }
            }
            ui.separator();
            if ui
                .add_enabled(!app.state.undo.is_empty(), egui::Button::new("Undo"))
                .on_hover_text("Ctrl+Z")
                .clicked()
            {
                app.push(AppCommand::Undo);
            }
            if ui
                .add_enabled(!app.state.redo.is_empty(), egui::Button::new("Redo"))
                .on_hover_text("Ctrl+Shift+Z")
                .clicked()
            {
                app.push(AppCommand::Redo);
            }
            ui.separator();
            for (k, screen) in Screen::ALL.into_iter().enumerate() {
                let enabled = screen == Screen::Session || app.state.selected_trial().is_some();
                let selected = app.state.screen == screen;
                if ui
                    .add_enabled(enabled, egui::Button::selectable(selected, screen.label()))
                    .on_hover_text(format!("Ctrl+{}", k + 1))
                    .clicked()
                {
                    app.push(AppCommand::SetScreen(screen));
                }
            }
            ui.separator();
            let title = match &app.state.doc {
                Some(d) => format!(
                    "{}{}",
                    d.path
                        .as_ref()
                        .and_then(|p| p.file_name())
                        .map_or("untitled session".into(), |n| n
                            .to_string_lossy()
                            .into_owned()),
                    if d.dirty { " (unsaved changes)" } else { "" }
                ),
                None => "no session".into(),
            };
            ui.weak(title);
        });
        ui.add_space(2.0);
    });
}

fn save_as_dialog() -> Option<PathBuf> {
    session_dialog()
        .set_file_name("session.sagitta.json")
        .save_file()
}

/// The newest messages, each with a close button.
pub fn messages_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    if app.state.messages.is_empty() {
        return;
    }
    egui::Panel::bottom("messages").show(ui, |ui| {
        let n = app.state.messages.len();
        let start = n.saturating_sub(3);
        for i in start..n {
            let m = &app.state.messages[i];
            ui.horizontal(|ui| {
                if ui.small_button("×").on_hover_text("Dismiss").clicked() {
                    app.pending.push(AppCommand::DismissMessage(i));
                }
                let color = if m.is_error {
                    ui.visuals().error_fg_color
                } else {
                    ui.visuals().text_color()
                };
                ui.add(egui::Label::new(egui::RichText::new(&m.text).color(color)).wrap());
            });
        }
        if start > 0 {
            ui.weak(format!("{start} older message(s)"));
        }
    });
}

/// The trials list on the left.
pub fn trials_panel_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    egui::Panel::left("trials")
        .resizable(true)
        .default_size(190.0)
        .show(ui, |ui| {
            ui.heading("Trials");
            let Some(session) = app.state.session() else {
                return;
            };
            let mut clicked = None;
            for (i, t) in session.trials.iter().enumerate() {
                let tracked = app.state.results.contains_key(&t.name);
                let text = format!("{}{}", if tracked { "[tracked] " } else { "" }, t.name);
                if ui
                    .selectable_label(app.state.trial == Some(i), text)
                    .on_hover_text(format!(
                        "{} · {} · {}",
                        t.protocol.as_str(),
                        t.side.as_str(),
                        t.video.display()
                    ))
                    .clicked()
                {
                    clicked = Some(i);
                }
            }
            if session.trials.is_empty() {
                ui.weak("No trials yet");
            }
            if let Some(i) = clicked {
                app.push(AppCommand::SelectTrial(i));
            }
            ui.separator();
            if ui.button("Add video…").clicked() {
                if let Some(p) = rfd::FileDialog::new()
                    .add_filter("Video", &["mp4", "mov", "avi", "mkv", "webm"])
                    .pick_file()
                {
                    app.push(AppCommand::AddTrial(p));
                }
            }
            if ui.button("Add image folder…").clicked() {
                if let Some(p) = rfd::FileDialog::new().pick_folder() {
                    app.push(AppCommand::AddTrial(p));
                }
            }
            ui.weak("or drop videos here");
        });
}

/// The autosave recovery question, when there is one.
pub fn recovery_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(r) = app.state.recovery.clone() else {
        return;
    };
    egui::Modal::new(egui::Id::unique("sagitta-recovery")).show(ui.ctx(), |ui| {
        ui.set_max_width(460.0);
        ui.heading("Recover unsaved changes?");
        ui.label(format!(
            "An autosave of {} is newer than the session file: Sagitta was closed without saving.",
            r.session_path.display()
        ));
        ui.horizontal(|ui| {
            if ui.button("Recover").clicked() {
                if app.state.doc.as_ref().and_then(|d| d.path.as_ref()) != Some(&r.session_path) {
                    app.pending
                        .push(AppCommand::OpenSession(r.session_path.clone()));
                }
                app.pending.push(AppCommand::RecoverAutosave);
            }
            if ui.button("Discard the autosave").clicked() {
                app.pending.push(AppCommand::DiscardAutosave);
            }
        });
    });
}

/// Frame slider with step buttons; pushes `SetFrame`.
pub fn frame_nav_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(count) = app.frame_count() else {
        ui.weak("Opening the video…");
        return;
    };
    if count == 0 {
        return;
    }
    let mut frame = app.state.frame.min(count - 1);
    ui.horizontal(|ui| {
        let buttons: [(&str, &str, i64); 4] = [
            ("|<", "First frame (Home)", i64::MIN),
            ("<<", "10 back (Shift+Left)", -10),
            ("<", "Previous (Left)", -1),
            (">", "Next (Right)", 1),
        ];
        for (text, hint, step) in buttons {
            if ui.button(text).on_hover_text(hint).clicked() {
                frame = if step == i64::MIN {
                    0
                } else {
                    (frame as i64 + step).clamp(0, count as i64 - 1) as usize
                };
            }
        }
        if ui
            .button(">>")
            .on_hover_text("10 on (Shift+Right)")
            .clicked()
        {
            frame = (frame + 10).min(count - 1);
        }
        if ui.button(">|").on_hover_text("Last frame (End)").clicked() {
            frame = count - 1;
        }
        ui.spacing_mut().slider_width = (ui.available_width() - 140.0).max(100.0);
        ui.add(egui::Slider::new(&mut frame, 0..=count - 1).text(format!("of {}", count - 1)));
    });
    if frame != app.state.frame {
        app.push(AppCommand::SetFrame(frame));
    }
}

/// The frame view with the current texture (or why there is none); returns its response.
pub fn frame_view_ui(
    app: &mut SagittaApp,
    ui: &mut egui::Ui,
    height: Option<f32>,
) -> (egui::Response, ViewTransform) {
    let texture = app.view.texture.as_ref().map(|(_, s, t)| (t.clone(), *s));
    let message = match (&app.view.video_error, &texture) {
        (Some(e), _) => Some(format!("Cannot show the video: {e}")),
        (None, None) => Some("Loading the frame…".to_owned()),
        _ => None,
    };
    let screen = app.state.screen as usize;
    let (response, transform) = app.view.frame_views[screen].show(
        ui,
        texture.as_ref().map(|(t, s)| (t, *s)),
        message.as_deref(),
        height,
    );
    app.view.last_transform = Some(transform);
    if let Some(m) = app.shown_mask() {
        let size = egui::vec2(m.mask.width() as f32, m.mask.height() as f32);
        let rect = egui::Rect::from_min_size(transform.origin, size * transform.scale);
        ui.painter_at(transform.clip).image(
            m.texture.id(),
            rect,
            egui::Rect::from_min_max(egui::Pos2::ZERO, egui::pos2(1.0, 1.0)),
            egui::Color32::WHITE,
        );
    }
    (response, transform)
}

/// The mask overlay's switch and what the preview found (or that it is being computed).
pub fn mask_toggle_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    ui.checkbox(&mut app.view.show_mask, "Show the segmentation mask")
        .on_hover_text(
            "The subject's silhouette found by the Mixture of Gaussians against the clip's median background",
        );
    if !app.view.show_mask {
        return;
    }
    let failed = app
        .view
        .mask_error
        .as_ref()
        .filter(|(k, _)| Some(k) == app.wanted_mask().as_ref())
        .map(|(_, e)| e.clone());
    ui.horizontal_wrapped(|ui| {
        if let Some(e) = failed {
            ui.colored_label(ui.visuals().error_fg_color, format!("No mask: {e}"));
        } else if let Some(m) = app.shown_mask() {
            ui.label(format!(
                "Foreground: {:.1} % of frame {}",
                100.0 * m.foreground_fraction,
                m.key.frame
            ));
        }
        if app.jobs.mask.is_some() {
            ui.spinner();
            ui.weak("computing…");
        }
    });
}

/// The segmentation settings K, α and T, through the one command path (saved with the
/// trial, so `sagitta run` uses them too).
pub fn segmentation_settings_ui(app: &mut SagittaApp, ui: &mut egui::Ui, index: usize) {
    use super::state::SegmentationSettings;
    let Some(trial) = app.state.selected_trial() else {
        return;
    };
    let current = SegmentationSettings::of_trial(trial);
    let mut s = current;
    egui::Grid::new("segmentation_settings")
        .num_columns(2)
        .show(ui, |ui| {
            ui.label("K (Gaussians per pixel)");
            ui.add(egui::Slider::new(&mut s.components, 1..=5));
            ui.end_row();
            ui.label("α (learning rate)");
            ui.add(
                egui::Slider::new(&mut s.learning_rate, 0.001..=0.2)
                    .logarithmic(true)
                    .max_decimals(3),
            );
            ui.end_row();
            ui.label("T (background fraction)");
            ui.add(egui::Slider::new(&mut s.background_ratio, 0.3..=0.99).max_decimals(2));
            ui.end_row();
        });
    let defaults = SegmentationSettings::from_params(&SegmentationSettings::base_params());
    if ui
        .add_enabled(current != defaults, egui::Button::new("Default settings"))
        .clicked()
    {
        s = defaults;
    }
    if s != current {
        app.push(AppCommand::EditTrial {
            trial: index,
            edit: super::commands::TrialEdit::Segmentation(Some(s)),
        });
    }
    ui.weak("Saved with the trial; `sagitta run` fits the patches it places to this mask")
        .on_hover_text(format!(
            "The session's `segmentation` field (an extension of the format). The background \
             is the median of {} frames over the clip; the model then runs over the {} frames \
             before the one shown, so that α acts as it does over a clip.",
            crate::app::jobs::MASK_BACKGROUND_SAMPLES,
            crate::app::jobs::MASK_WARMUP_FRAMES
        ));
}

/// The magnifier over the frame view when the pointer is on it.
pub fn magnifier_ui(app: &SagittaApp, ui: &egui::Ui, response: &egui::Response, t: &ViewTransform) {
    if !app.prefs.magnifier {
        return;
    }
    let (Some(p), Some((_, size, tex))) = (response.hover_pos(), &app.view.texture) else {
        return;
    };
    super::widgets::frame_view::magnifier(ui, t, (tex, *size), p);
}
