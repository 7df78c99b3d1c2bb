//! The session screen: start page (new, open, demo, recent), then subject, anthropometrics,
//! calibration, trials and what validation says.

use sagitta_engine::geometry::WalkingDirection;
use sagitta_engine::io::session::{Anthropometrics, Side};
use sagitta_engine::kinematics::ALL_PROTOCOLS;

use crate::app::commands::{AppCommand, TrialEdit};
use crate::app::SagittaApp;

/// Draws the screen.
pub fn ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    if app.state.doc.is_none() {
        start_ui(app, ui);
        return;
    }
    egui::ScrollArea::both().show(ui, |ui| {
        subject_ui(app, ui);
        ui.add_space(8.0);
        trials_ui(app, ui);
        ui.add_space(8.0);
        validation_ui(app, ui);
    });
}

fn start_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    ui.add_space(24.0);
    ui.vertical_centered(|ui| {
        ui.heading("Sagitta");
        ui.label("Sagittal joint angles of walking from one side-view camera, without markers");
        ui.add_space(16.0);
        ui.horizontal(|ui| {
            ui.add_space((ui.available_width() - 330.0).max(0.0) / 2.0);
            if ui.button("New session").clicked() {
                app.push(AppCommand::NewSession);
            }
            if ui.button("Open session…").clicked() {
                if let Some(p) = rfd::FileDialog::new()
                    .add_filter("Sagitta session", &["json"])
                    .pick_file()
                {
                    app.push(AppCommand::OpenSession(p));
                }
            }
            if ui.button("Open demo").clicked() {
                app.push(AppCommand::OpenDemo);
            }
        });
        ui.add_space(8.0);
        ui.weak("or drop a .sagitta.json file, a video or an image folder on the window");
        ui.add_space(24.0);
        if !app.state.recent.is_empty() {
            ui.strong("Recent sessions");
            let mut open = None;
            for p in &app.state.recent {
                if ui.link(p.display().to_string()).clicked() {
                    open = Some(p.clone());
                }
            }
            if let Some(p) = open {
                app.push(AppCommand::OpenSession(p));
            }
        }
    });
}

fn optional_mm(ui: &mut egui::Ui, value: &mut Option<f64>) -> bool {
    let mut changed = false;
    ui.horizontal(|ui| {
        let mut v = value.unwrap_or(0.0);
        if ui
            .add(
                egui::DragValue::new(&mut v)
                    .range(0.0..=3000.0)
                    .speed(1.0)
                    .suffix(" mm"),
            )
            .changed()
        {
            *value = (v > 0.0).then_some(v);
            changed = true;
        }
        if value.is_none() {
            ui.weak("not measured");
        }
    });
    changed
}

fn subject_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(session) = app.state.session() else {
        return;
    };
    let mut subject = session.subject.clone().unwrap_or_default();
    let mut anthropometrics = session.anthropometrics_mm.clone().unwrap_or_default();
    let calibration = session.calibration.clone();
    let mut subject_changed = false;
    let mut anthro_changed = false;
    ui.columns(2, |cols| {
        let ui = &mut cols[0];
        ui.heading("Subject");
        egui::Grid::new("subject")
            .num_columns(2)
            .spacing([12.0, 6.0])
            .show(ui, |ui| {
                let label = ui.label("ID or pseudonym");
                let mut id = subject.id.clone().unwrap_or_default();
                if ui
                    .add(
                        egui::TextEdit::singleline(&mut id)
                            .hint_text("e.g. P-017")
                            .desired_width(200.0),
                    )
                    .labelled_by(label.id)
                    .changed()
                {
                    subject.id = (!id.is_empty()).then_some(id);
                    subject_changed = true;
                }
                ui.end_row();
                ui.label("Age");
                ui.horizontal(|ui| {
                    let mut age = subject.age_years.unwrap_or(0.0);
                    if ui
                        .add(
                            egui::DragValue::new(&mut age)
                                .range(0.0..=120.0)
                                .speed(0.2)
                                .suffix(" years"),
                        )
                        .changed()
                    {
                        subject.age_years = (age > 0.0).then_some(age);
                        subject_changed = true;
                    }
                    if subject.age_years.is_none() {
                        ui.weak("not given");
                    }
                });
                ui.end_row();
                ui.label("Notes");
                let mut notes = subject.notes.clone().unwrap_or_default();
                if ui
                    .add(
                        egui::TextEdit::multiline(&mut notes)
                            .desired_rows(3)
                            .desired_width(260.0),
                    )
                    .changed()
                {
                    subject.notes = (!notes.is_empty()).then_some(notes);
                    subject_changed = true;
                }
                ui.end_row();
            });
        let ui = &mut cols[1];
        ui.heading("Anthropometrics");
        egui::Grid::new("anthro")
            .num_columns(2)
            .spacing([12.0, 6.0])
            .show(ui, |ui| {
                ui.label("M1 hip to femoral condyle");
                anthro_changed |= optional_mm(ui, &mut anthropometrics.m1_hip_to_condyle);
                ui.end_row();
                ui.label("M2 condyle to sock edge");
                anthro_changed |= optional_mm(ui, &mut anthropometrics.m2_condyle_to_sock);
                ui.end_row();
                ui.label("M3 foot length");
                anthro_changed |= optional_mm(ui, &mut anthropometrics.m3_foot_length);
                ui.end_row();
            });
        ui.weak("M1 and M2 are needed by the hybrid protocol");
        ui.add_space(6.0);
        ui.strong("Calibration");
        match &calibration {
            None => ui.weak("none (angles need none; the hybrid protocol does)"),
            Some(c) => ui.label(match (c.kind.as_str(), c.mm_per_px) {
                ("scale", Some(s)) => format!("scale, {s:.3} mm per pixel"),
                (kind, _) => format!(
                    "{kind}{}",
                    c.image
                        .as_ref()
                        .map(|p| format!(", {}", p.display()))
                        .unwrap_or_default()
                ),
            }),
        };
    });
    if subject_changed {
        app.push(AppCommand::SetSubject(subject));
    }
    if anthro_changed {
        let empty = Anthropometrics::default();
        let value = (anthropometrics.m1_hip_to_condyle.is_some()
            || anthropometrics.m2_condyle_to_sock.is_some()
            || anthropometrics.m3_foot_length.is_some()
            || anthropometrics.extra != empty.extra)
            .then_some(anthropometrics);
        app.push(AppCommand::SetAnthropometrics(value));
    }
}

fn trials_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(session) = app.state.session() else {
        return;
    };
    let trials = session.trials.clone();
    let selected = app.state.trial;
    let selected_count = app.frame_count();
    let mut commands = Vec::new();
    ui.horizontal(|ui| {
        ui.heading("Trials");
        if ui.button("Add video…").clicked() {
            if let Some(p) = rfd::FileDialog::new().pick_file() {
                commands.push(AppCommand::AddTrial(p));
            }
        }
        if ui.button("Add image folder…").clicked() {
            if let Some(p) = rfd::FileDialog::new().pick_folder() {
                commands.push(AppCommand::AddTrial(p));
            }
        }
    });
    if trials.is_empty() {
        ui.weak("No trials: add a side-view video of a walk, or a folder of numbered images");
    }
    egui::Grid::new("trials_grid")
        .striped(true)
        .spacing([10.0, 6.0])
        .show(ui, |ui| {
            for h in [
                "Name",
                "Protocol",
                "Side",
                "Walking",
                "Frames/s",
                "Ref. frame",
                "Frames processed",
                "Video",
                "",
            ] {
                ui.strong(h);
            }
            ui.end_row();
            for (i, t) in trials.iter().enumerate() {
                let mut edit = |e| commands.push(AppCommand::EditTrial { trial: i, edit: e });
                let mut name = t.name.clone();
                if ui
                    .add_sized([130.0, 20.0], egui::TextEdit::singleline(&mut name))
                    .changed()
                {
                    edit(TrialEdit::Name(name));
                }
                let mut protocol = t.protocol;
                egui::ComboBox::from_id_salt(("protocol", i))
                    .selected_text(protocol.as_str())
                    .show_ui(ui, |ui| {
                        for p in ALL_PROTOCOLS {
                            ui.selectable_value(&mut protocol, p, p.as_str());
                        }
                    });
                if protocol != t.protocol {
                    edit(TrialEdit::Protocol(protocol));
                }
                let mut side = t.side;
                egui::ComboBox::from_id_salt(("side", i))
                    .selected_text(side.as_str())
                    .width(60.0)
                    .show_ui(ui, |ui| {
                        ui.selectable_value(&mut side, Side::Left, "left");
                        ui.selectable_value(&mut side, Side::Right, "right");
                    });
                if side != t.side {
                    edit(TrialEdit::Side(side));
                }
                let mut direction = t.direction;
                let dir_text = |d: WalkingDirection| match d {
                    WalkingDirection::LeftToRight => "left to right",
                    WalkingDirection::RightToLeft => "right to left",
                };
                egui::ComboBox::from_id_salt(("direction", i))
                    .selected_text(dir_text(direction))
                    .show_ui(ui, |ui| {
                        for d in [WalkingDirection::LeftToRight, WalkingDirection::RightToLeft] {
                            ui.selectable_value(&mut direction, d, dir_text(d));
                        }
                    });
                if direction != t.direction {
                    edit(TrialEdit::Direction(direction));
                }
                let mut fps = t.fps.unwrap_or(0.0);
                if t.fps.is_none() {
                    if ui
                        .small_button("from the video")
                        .on_hover_text(
                            "The video's own timestamps give the frame times; click to set a rate",
                        )
                        .clicked()
                    {
                        edit(TrialEdit::Fps(Some(25.0)));
                    }
                } else if ui
                    .add(
                        egui::DragValue::new(&mut fps)
                            .range(0.0..=1000.0)
                            .speed(0.1)
                            .max_decimals(3),
                    )
                    .changed()
                {
                    edit(TrialEdit::Fps((fps > 0.0).then_some(fps)));
                }
                let mut reference = t.reference_frame;
                if ui.add(egui::DragValue::new(&mut reference)).changed() {
                    edit(TrialEdit::ReferenceFrame(reference));
                }
                ui.horizontal(|ui| {
                    let mut whole = t.frame_range.is_none();
                    if ui.checkbox(&mut whole, "all").changed() {
                        // The whole video when it is open, else up to the reference frame.
                        let last = match (selected == Some(i), selected_count) {
                            (true, Some(n)) if n > 0 => n - 1,
                            _ => t.reference_frame,
                        };
                        edit(TrialEdit::FrameRange((!whole).then_some([0, last])));
                    }
                    if let Some([mut a, mut b]) = t.frame_range {
                        let ca = ui.add(egui::DragValue::new(&mut a)).changed();
                        ui.label("to");
                        let cb = ui.add(egui::DragValue::new(&mut b)).changed();
                        if ca || cb {
                            edit(TrialEdit::FrameRange(Some([a, b.max(a)])));
                        }
                    }
                });
                let file = t.video.file_name().map_or_else(
                    || t.video.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                );
                ui.label(file).on_hover_text(t.video.display().to_string());
                if ui.small_button("Remove").clicked() {
                    commands.push(AppCommand::RemoveTrial(i));
                }
                ui.end_row();
            }
        });
    app.pending.extend(commands);
}

fn validation_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(session) = app.state.session() else {
        return;
    };
    let problems = session.validate();
    ui.heading("Checks");
    if problems.is_empty() {
        ui.label("The session is valid");
    } else {
        for p in problems {
            ui.colored_label(ui.visuals().error_fg_color, p.to_string());
        }
    }
}
