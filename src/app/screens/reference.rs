//! The reference frame screen: pick the frame, click the protocol's landmarks in guided
//! order (drag to adjust), see the segment axes, place patches (move, resize, rotate) or
//! accept the engine's suggestion.

use sagitta_engine::io::session::{Patch, PatchRole, Trial};
use sagitta_engine::kinematics::Segment;

use super::{frame_nav_ui, frame_view_ui, magnifier_ui};
use crate::app::commands::{AppCommand, TrialEdit};
use crate::app::state::{landmark_name, missing_landmarks, pose};
use crate::app::widgets::frame_view::Grab;
use crate::app::widgets::overlay::{self, PatchHit, PatchLook, PICK_PX};
use crate::app::SagittaApp;

/// Draws the screen.
pub fn ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let (Some(index), Some(trial)) = (app.state.trial, app.state.selected_trial().cloned()) else {
        ui.label("Select a trial on the left");
        return;
    };
    egui::Panel::right("reference_tools")
        .resizable(true)
        .default_size(300.0)
        .show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| tools_ui(app, ui, index, &trial));
        });
    egui::CentralPanel::default().show(ui, |ui| {
        frame_nav_ui(app, ui);
        let on_reference = app.state.frame == trial.reference_frame;
        if !on_reference {
            ui.horizontal(|ui| {
                ui.colored_label(
                    ui.visuals().warn_fg_color,
                    format!(
                        "Landmarks and patches belong to the reference frame {}.",
                        trial.reference_frame
                    ),
                );
                if ui
                    .button(format!("Go to frame {}", trial.reference_frame))
                    .clicked()
                {
                    app.push(AppCommand::SetFrame(trial.reference_frame));
                }
                if ui
                    .button(format!("Make frame {} the reference", app.state.frame))
                    .clicked()
                {
                    app.push(AppCommand::EditTrial {
                        trial: index,
                        edit: TrialEdit::ReferenceFrame(app.state.frame),
                    });
                }
            });
        }
        let (response, t) = frame_view_ui(app, ui, None);
        let painter = ui.painter_at(t.clip);
        let mut labels = overlay::Labels::default();
        // Axes, then patches, then landmarks on top; no label under a landmark's ring.
        for p in trial.landmarks.values() {
            labels.reserve(t.screen(*p), overlay::LANDMARK_RADIUS + 1.0);
        }
        for a in trial.protocol.axes() {
            if let (Some(p), Some(q)) = (trial.landmarks.get(a.from), trial.landmarks.get(a.to)) {
                overlay::axis(&painter, &mut labels, &t, *p, *q, a.segment);
            }
        }
        for p in &trial.patches {
            overlay::patch(
                &painter,
                &mut labels,
                &t,
                pose(p.center, p.angle_deg),
                p.size,
                p.segment,
                &format!("{} {}", p.segment.as_str(), p.role.as_str()),
                if on_reference {
                    PatchLook::Editable
                } else {
                    PatchLook::Inactive
                },
            );
        }
        let hot = match &app.view.grab {
            Some(Grab::Landmark(n)) => Some(n.clone()),
            _ => None,
        };
        for (name, p) in &trial.landmarks {
            overlay::landmark(
                &painter,
                &mut labels,
                &t,
                *p,
                name,
                hot.as_deref() == Some(name),
            );
        }
        if on_reference {
            interact(app, ui, &response, &t, index, &trial);
        } else if response.dragged_by(egui::PointerButton::Primary) {
            app.frame_view_mut().pan_by(response.drag_delta());
        }
        magnifier_ui(app, ui, &response, &t);
    });
}

fn interact(
    app: &mut SagittaApp,
    ui: &egui::Ui,
    response: &egui::Response,
    t: &crate::app::widgets::frame_view::ViewTransform,
    index: usize,
    trial: &Trial,
) {
    let pointer = response.interact_pointer_pos();
    if response.drag_started_by(egui::PointerButton::Primary) {
        let start = ui.input(|i| i.pointer.press_origin()).or(pointer);
        if let Some(p) = start {
            app.view.grab = Some(pick(t, trial, p));
        }
    }
    if response.dragged_by(egui::PointerButton::Primary) {
        if let Some(p) = pointer {
            let at = t.image(p);
            match app.view.grab.clone() {
                Some(Grab::Pan) | None => app.frame_view_mut().pan_by(response.drag_delta()),
                Some(Grab::Landmark(name)) => app.push(AppCommand::SetLandmark {
                    trial: index,
                    name,
                    at: Some(at),
                }),
                Some(Grab::PatchMove { patch, offset }) => {
                    let mut patches = trial.patches.clone();
                    if let Some(x) = patches.get_mut(patch) {
                        x.center = sagitta_engine::geometry::ImagePoint::new(
                            at.x - offset[0],
                            at.y - offset[1],
                        );
                    }
                    set_patches(app, index, patches, patch);
                }
                Some(Grab::PatchResize(patch)) => {
                    let mut patches = trial.patches.clone();
                    if let Some(x) = patches.get_mut(patch) {
                        x.size = overlay::size_towards(pose(x.center, x.angle_deg), at);
                    }
                    set_patches(app, index, patches, patch);
                }
                Some(Grab::PatchRotate(patch)) => {
                    let mut patches = trial.patches.clone();
                    if let Some(x) = patches.get_mut(patch) {
                        x.angle_deg = overlay::angle_towards(x.center, at);
                    }
                    set_patches(app, index, patches, patch);
                }
                Some(_) => {}
            }
        }
    }
    if response.drag_stopped() {
        app.view.grab = None;
        app.push(AppCommand::SealUndo);
    }
    if response.clicked() {
        if let (Some(p), Some(next)) = (pointer, missing_landmarks(trial).first()) {
            let at = t.image(p);
            if inside_image(app, at) && matches!(pick(t, trial, p), Grab::Pan) {
                app.push(AppCommand::SetLandmark {
                    trial: index,
                    name: (*next).to_owned(),
                    at: Some(at),
                });
            }
        }
    }
}

fn inside_image(app: &SagittaApp, p: sagitta_engine::geometry::ImagePoint) -> bool {
    app.view.texture.as_ref().is_some_and(|(_, s, _)| {
        p.x >= -0.5 && p.y >= -0.5 && p.x < s[0] as f64 - 0.5 && p.y < s[1] as f64 - 0.5
    })
}

fn set_patches(app: &mut SagittaApp, index: usize, patches: Vec<Patch>, patch: usize) {
    app.push(AppCommand::SetPatches {
        trial: index,
        patches,
        key: Some(format!("patch {index} {patch}")),
    });
}

/// What is under screen point `p`: a landmark, a patch handle or body, or nothing (pan).
fn pick(t: &crate::app::widgets::frame_view::ViewTransform, trial: &Trial, p: egui::Pos2) -> Grab {
    let nearest = trial
        .landmarks
        .iter()
        .map(|(n, q)| (n, t.screen(*q).distance(p)))
        .filter(|(_, d)| *d <= PICK_PX)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((name, _)) = nearest {
        return Grab::Landmark(name.clone());
    }
    for (i, x) in trial.patches.iter().enumerate().rev() {
        let ps = pose(x.center, x.angle_deg);
        match overlay::hit_patch(t, ps, x.size, p, true) {
            Some(PatchHit::Rotate) => return Grab::PatchRotate(i),
            Some(PatchHit::Corner) => return Grab::PatchResize(i),
            Some(PatchHit::Body) => {
                let q = t.image(p);
                return Grab::PatchMove {
                    patch: i,
                    offset: [q.x - x.center.x, q.y - x.center.y],
                };
            }
            None => {}
        }
    }
    Grab::Pan
}

fn tools_ui(app: &mut SagittaApp, ui: &mut egui::Ui, index: usize, trial: &Trial) {
    ui.heading(&trial.name);
    ui.label(format!(
        "{} protocol · {} leg · reference frame {}",
        trial.protocol.as_str(),
        trial.side.as_str(),
        trial.reference_frame
    ));
    ui.separator();
    let names = trial.protocol.landmarks();
    if names.is_empty() {
        ui.label("The hybrid protocol finds the joints from the garments: no landmarks to click.");
        return;
    }
    match missing_landmarks(trial).first() {
        Some(next) => {
            ui.label(
                egui::RichText::new(format!("Click the {} ({next})", landmark_name(next)))
                    .strong()
                    .size(16.0)
                    .color(ui.visuals().warn_fg_color),
            );
        }
        None => {
            ui.label(egui::RichText::new("All landmarks placed; drag one to adjust").strong());
        }
    }
    ui.weak("Wheel: zoom · drag empty space: pan · right double-click: fit");
    ui.checkbox(&mut app.prefs.magnifier, "Magnifier under the pointer");
    super::mask_toggle_ui(app, ui);
    if app.view.show_mask {
        ui.group(|ui| super::segmentation_settings_ui(app, ui, index));
    }
    ui.add_space(4.0);
    egui::Grid::new("landmarks")
        .num_columns(3)
        .striped(true)
        .show(ui, |ui| {
            for name in &names {
                let placed = trial.landmarks.get(*name);
                ui.label(if placed.is_some() {
                    "placed"
                } else {
                    "to place"
                });
                ui.label(format!("{name}  {}", landmark_name(name)));
                if placed.is_some() && ui.small_button("Clear").clicked() {
                    app.pending.push(AppCommand::SetLandmark {
                        trial: index,
                        name: (*name).to_owned(),
                        at: None,
                    });
                }
                ui.end_row();
            }
        });
    ui.separator();
    ui.heading("Patches");
    let suggesting = app.jobs.suggest.is_some();
    ui.horizontal(|ui| {
        if ui
            .add_enabled(!suggesting, egui::Button::new("Suggest patches"))
            .on_hover_text(
                "Front and rear patches beside each axis, placed by the engine as tracking \
                 places them: fitted to the silhouette and checked against the frames beside \
                 this one",
            )
            .clicked()
        {
            app.pending.push(AppCommand::SuggestPatches(index));
        }
        if ui.button("Clear").clicked() {
            app.pending.push(AppCommand::SetPatches {
                trial: index,
                patches: Vec::new(),
                key: None,
            });
        }
    });
    if suggesting {
        ui.horizontal(|ui| {
            ui.spinner();
            ui.weak("Suggesting patches from the clip…");
        });
    }
    if trial.patches.is_empty() {
        ui.weak("No patches: tracking will place front and rear patches itself");
    }
    ui.weak("Drag a patch to move it, its square corner to resize, its round handle to rotate");
    let mut patches = trial.patches.clone();
    let mut changed = None;
    let mut remove = None;
    for (i, p) in patches.iter_mut().enumerate() {
        ui.push_id(i, |ui| {
            ui.horizontal_wrapped(|ui| {
                let (swatch, _) =
                    ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
                ui.painter()
                    .rect_filled(swatch, 2.0, overlay::segment_color(p.segment));
                egui::ComboBox::from_id_salt("segment")
                    .selected_text(p.segment.as_str())
                    .width(80.0)
                    .show_ui(ui, |ui| {
                        for s in trial.protocol.segments() {
                            if ui.selectable_value(&mut p.segment, s, s.as_str()).changed() {
                                changed = Some(i);
                            }
                        }
                    });
                egui::ComboBox::from_id_salt("role")
                    .selected_text(p.role.as_str())
                    .width(60.0)
                    .show_ui(ui, |ui| {
                        for r in [PatchRole::Front, PatchRole::Rear, PatchRole::Main] {
                            if ui.selectable_value(&mut p.role, r, r.as_str()).changed() {
                                changed = Some(i);
                            }
                        }
                    });
                if ui
                    .small_button("×")
                    .on_hover_text("Remove the patch")
                    .clicked()
                {
                    remove = Some(i);
                }
            });
            ui.horizontal(|ui| {
                let mut r = false;
                r |= ui
                    .add(
                        egui::DragValue::new(&mut p.size[0])
                            .range(6..=400)
                            .prefix("w "),
                    )
                    .changed();
                r |= ui
                    .add(
                        egui::DragValue::new(&mut p.size[1])
                            .range(6..=400)
                            .prefix("h "),
                    )
                    .changed();
                r |= ui
                    .add(
                        egui::DragValue::new(&mut p.angle_deg)
                            .range(-180.0..=180.0)
                            .speed(0.5)
                            .max_decimals(1)
                            .suffix("°"),
                    )
                    .changed();
                if r {
                    changed = Some(i);
                }
            });
        });
    }
    if let Some(i) = remove {
        patches.remove(i);
        app.pending.push(AppCommand::SetPatches {
            trial: index,
            patches,
            key: None,
        });
    } else if let Some(i) = changed {
        app.pending.push(AppCommand::SetPatches {
            trial: index,
            patches,
            key: Some(format!("patch {index} {i}")),
        });
    }
    ui.menu_button("Add a patch", |ui| {
        for s in trial.protocol.segments() {
            if ui.button(s.as_str()).clicked() {
                let mut patches = trial.patches.clone();
                patches.push(new_patch(trial, s));
                app.pending.push(AppCommand::SetPatches {
                    trial: index,
                    patches,
                    key: None,
                });
                ui.close();
            }
        }
    });
}

/// A 40×24 main patch on the middle of the segment's axis (or near the image origin).
fn new_patch(trial: &Trial, segment: Segment) -> Patch {
    let axis = trial.protocol.axes().iter().find(|a| a.segment == segment);
    let (center, angle_deg) = axis
        .and_then(|a| Some((trial.landmarks.get(a.from)?, trial.landmarks.get(a.to)?)))
        .map_or(
            (sagitta_engine::geometry::ImagePoint::new(60.0, 60.0), 0.0),
            |(p, q)| {
                (
                    sagitta_engine::geometry::ImagePoint::new((p.x + q.x) / 2.0, (p.y + q.y) / 2.0),
                    (q.y - p.y).atan2(q.x - p.x).to_degrees(),
                )
            },
        );
    Patch {
        segment,
        role: PatchRole::Main,
        center,
        size: [40, 24],
        angle_deg,
        extra: Default::default(),
    }
}
