//! The desktop application (eframe).
//!
//! This first window opens a session (drop a `*.sagitta.json` on it, or give its path) and
//! shows its subject, its trials and what validation says about them. The full clinician's
//! workflow (reference frame, tracking, review, curves) is the subject of issue 4.

use std::path::PathBuf;

use sagitta_engine::io::session::Session;

/// Opens the main window and runs until it is closed.
///
/// # Errors
/// The window or its graphics context cannot be created (no display, no OpenGL).
pub fn run() -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("Sagitta")
            .with_inner_size([960.0, 640.0])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    eframe::run_native(
        "Sagitta",
        options,
        Box::new(|_cc| Ok(Box::new(SagittaApp::default()))),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))
}

/// The application state.
#[derive(Default)]
pub struct SagittaApp {
    path_text: String,
    session: Option<(PathBuf, Session)>,
    error: Option<String>,
}

impl SagittaApp {
    fn open(&mut self, path: PathBuf) {
        match Session::load(&path) {
            Ok(session) => {
                self.path_text = path.display().to_string();
                self.session = Some((path, session));
                self.error = None;
            }
            Err(e) => self.error = Some(e.to_string()),
        }
    }

    fn session_ui(ui: &mut egui::Ui, path: &std::path::Path, session: &Session) {
        ui.heading(path.display().to_string());
        if let Some(subject) = &session.subject {
            ui.label(format!(
                "Subject {}{}",
                subject.id.as_deref().unwrap_or("(no ID)"),
                subject
                    .age_years
                    .map(|a| format!(", {a} years"))
                    .unwrap_or_default()
            ));
        }
        ui.separator();
        egui::Grid::new("trials").striped(true).show(ui, |ui| {
            for header in [
                "Trial",
                "Protocol",
                "Side",
                "Direction",
                "Reference frame",
                "Video",
            ] {
                ui.strong(header);
            }
            ui.end_row();
            for t in &session.trials {
                ui.label(&t.name);
                ui.label(t.protocol.as_str());
                ui.label(t.side.as_str());
                ui.label(t.direction.as_str());
                ui.label(t.reference_frame.to_string());
                ui.label(t.video.display().to_string());
                ui.end_row();
            }
        });
        ui.separator();
        let problems = session.validate();
        if problems.is_empty() {
            ui.label("The session is valid");
        } else {
            for p in problems {
                ui.colored_label(ui.visuals().error_fg_color, p.to_string());
            }
        }
    }
}

impl eframe::App for SagittaApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let dropped: Vec<PathBuf> = ui.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        if let Some(path) = dropped.into_iter().next() {
            self.open(path);
        }
        egui::Panel::top("open").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.label("Session file");
                let edit = ui.add(
                    egui::TextEdit::singleline(&mut self.path_text)
                        .hint_text("path to a .sagitta.json, or drop one here")
                        .desired_width(500.0),
                );
                let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
                if ui.button("Open").clicked() || enter {
                    self.open(PathBuf::from(self.path_text.trim()));
                }
            });
        });
        egui::CentralPanel::default().show(ui, |ui| {
            if let Some(error) = &self.error {
                ui.colored_label(ui.visuals().error_fg_color, error);
                ui.separator();
            }
            match &self.session {
                Some((path, session)) => Self::session_ui(ui, path, session),
                None => {
                    ui.heading("Sagitta");
                    ui.label("Open a session to see its trials. Tracking runs from the command line for now: sagitta run SESSION --out DIR");
                }
            }
        });
    }
}
