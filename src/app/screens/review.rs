//! The review screen: the tracked frame with its patches (active solid, inactive dashed) and
//! axes, a timeline of each segment's confidence with flagged frames, jumps to the next
//! flagged frame, and corrections: drag a patch, or a segment's axis (its line moves the
//! segment, an end turns it about the other end), then "Re-track from here".

use sagitta_engine::edit;
use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::hybrid::HybridMeasurement;
use sagitta_engine::io::overlay as overlay_rgb;
use sagitta_engine::kinematics::{Protocol, Segment};
use sagitta_engine::tracking::tracker::angles_from_segments;
use sagitta_engine::tracking::{Pose, RigidTransform, SegmentPose};

use super::{frame_nav_ui, frame_view_ui, magnifier_ui};
use crate::app::commands::{AppCommand, TrialEdit};
use crate::app::state::{flags, Correction, Flag, TrialResult};
use crate::app::widgets::frame_view::{AxisHandle, Grab, ViewTransform};
use crate::app::widgets::overlay::{self, PatchHit, PatchLook};
use crate::app::widgets::timeline::timeline_ui;
use crate::app::{HybridOverlayView, SagittaApp};

/// The patches of `frame` as drawn: tracked poses with the pending corrections applied.
pub fn shown_patches(
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
) -> Vec<(usize, Pose, bool, bool)> {
    let Some(f) = result.frame(frame) else {
        return Vec::new();
    };
    f.patches
        .iter()
        .map(|p| match corrections.iter().find(|c| c.patch == p.patch) {
            Some(c) => (p.patch, c.pose, true, true),
            None => (p.patch, p.pose, p.active, false),
        })
        .collect()
}

/// The segment poses of `frame` as drawn: tracked, or carried by the pending corrections
/// (what "Re-track from here" starts from).
pub fn shown_segments(
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
) -> Vec<SegmentPose> {
    let Some(f) = result.frame(frame) else {
        return Vec::new();
    };
    if corrections.is_empty() {
        return f.segments.clone();
    }
    let c: Vec<(usize, Pose)> = corrections.iter().map(|c| (c.patch, c.pose)).collect();
    edit::corrected_segment_poses(&result.setup, f, &c).unwrap_or_else(|_| f.segments.clone())
}

/// A segment axis as drawn on a frame: the segment, its pose, and its ends in the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShownAxis {
    /// The segment.
    pub segment: Segment,
    /// Its pose from the reference frame.
    pub pose: RigidTransform,
    /// Tail (proximal or posterior end), image pixels.
    pub from: ImagePoint,
    /// Head, image pixels.
    pub to: ImagePoint,
}

/// The axes of `frame`: the reference landmarks carried by each segment's shown pose.
pub fn shown_axes(
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
) -> Vec<ShownAxis> {
    let mut out = Vec::new();
    for s in shown_segments(result, frame, corrections) {
        let Some(pose) = s.image_from_reference else {
            continue;
        };
        for a in result
            .setup
            .protocol
            .axes()
            .iter()
            .filter(|a| a.segment == s.segment)
        {
            if let (Some(p), Some(q)) = (
                result.setup.landmarks.get(a.from),
                result.setup.landmarks.get(a.to),
            ) {
                out.push(ShownAxis {
                    segment: s.segment,
                    pose,
                    from: pose.apply(*p),
                    to: pose.apply(*q),
                });
            }
        }
    }
    out
}

/// The segment's pose after dragging `handle` of an axis grabbed at `start_at` (image
/// pixels) with the segment at `start_pose`, to `at`: the body translates it by the
/// pointer's motion; an end turns it about the other end by the angle the pointer turned.
pub fn dragged_axis_pose(
    axis: &ShownAxis,
    handle: AxisHandle,
    start_pose: RigidTransform,
    start_at: ImagePoint,
    at: ImagePoint,
) -> RigidTransform {
    let direction = |pivot: ImagePoint, p: ImagePoint| (p.y - pivot.y).atan2(p.x - pivot.x);
    let turn = |pivot: ImagePoint| {
        let d = (direction(pivot, at) - direction(pivot, start_at)).to_degrees();
        edit::compose(edit::rotation_about(pivot, d), start_pose)
    };
    match handle {
        AxisHandle::Body => RigidTransform {
            tx_px: start_pose.tx_px + at.x - start_at.x,
            ty_px: start_pose.ty_px + at.y - start_at.y,
            ..start_pose
        },
        AxisHandle::To => turn(axis.from),
        AxisHandle::From => turn(axis.to),
    }
}

/// The next (or previous) flagged frame from `frame`.
pub fn next_flagged(flags: &[(usize, Vec<Flag>)], frame: usize, forward: bool) -> Option<usize> {
    let flagged = flags.iter().filter(|(_, f)| !f.is_empty()).map(|(n, _)| *n);
    if forward {
        flagged.filter(|&n| n > frame).min()
    } else {
        flagged.filter(|&n| n < frame).max()
    }
}

/// Draws the screen.
pub fn ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let (Some(index), Some(trial)) = (app.state.trial, app.state.selected_trial().cloned()) else {
        ui.label("Select a trial on the left");
        return;
    };
    let Some(result) = app.state.selected_result().cloned() else {
        ui.label("This trial is not tracked yet: run it on the Tracking screen");
        if ui.button("Go to Tracking").clicked() {
            app.push(AppCommand::SetScreen(crate::app::state::Screen::Tracking));
        }
        return;
    };
    let all_flags = flags(&result);
    let frame = app.state.frame;
    let corrections = app.state.pending_corrections().to_vec();
    let any_corrections = app.state.corrections.get(&trial.name).cloned();
    let running = app.jobs.tracking.is_some();
    let hybrid = result.setup.protocol == Protocol::Hybrid;
    egui::Panel::bottom("review_timeline").show(ui, |ui| {
        ui.add_space(4.0);
        if let Some(f) = timeline_ui(ui, &result, &all_flags, frame) {
            app.push(AppCommand::SetFrame(f));
        }
        ui.add_space(4.0);
    });
    egui::Panel::right("review_tools")
        .resizable(true)
        .default_size(280.0)
        .show(ui, |ui| {
            // Scrolls: a trial with the program's backup patches beside the operator's lists
            // enough of them to push the event buttons below the window.
            egui::ScrollArea::vertical().auto_shrink([false, false]).show(ui, |ui| {
            ui.heading(format!("Frame {frame}"));
            let count = all_flags.iter().filter(|(_, f)| !f.is_empty()).count();
            ui.label(format!("{count} flagged frames of {}", all_flags.len()));
            ui.horizontal(|ui| {
                if ui.button("< Previous flagged").clicked() {
                    if let Some(f) = next_flagged(&all_flags, frame, false) {
                        app.push(AppCommand::SetFrame(f));
                    }
                }
                if ui.button("Next flagged >").clicked() {
                    if let Some(f) = next_flagged(&all_flags, frame, true) {
                        app.push(AppCommand::SetFrame(f));
                    }
                }
            });
            super::mask_toggle_ui(app, ui);
            if hybrid {
                hybrid_overlay_toggle_ui(app, ui);
            }
            if let Some((_, fl)) = all_flags.iter().find(|(n, _)| *n == frame) {
                if fl.is_empty() {
                    ui.label("Not flagged");
                } else {
                    let text: Vec<&str> = fl.iter().map(|f| f.label()).collect();
                    ui.colored_label(ui.visuals().warn_fg_color, format!("Flagged: {}", text.join(", ")));
                }
            }
            if result.frame(frame).is_none() {
                if let (Some(a), Some(b)) = (result.run.frames.first(), result.run.frames.last()) {
                    ui.colored_label(
                        ui.visuals().warn_fg_color,
                        format!("Frame {frame} was not tracked (frames {} to {})", a.frame, b.frame),
                    );
                    if ui.button(format!("Go to frame {}", result.setup.reference_frame)).clicked() {
                        app.push(AppCommand::SetFrame(result.setup.reference_frame));
                    }
                }
            }
            if let Some(f) = result.frame(frame) {
                ui.separator();
                let corrected = (!corrections.is_empty()).then(|| {
                    angles_from_segments(&result.setup, &shown_segments(&result, frame, &corrections))
                });
                let text = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.1}°"));
                egui::Grid::new("angles_here").num_columns(3).show(ui, |ui| {
                    for (i, a) in f.angles.iter().enumerate() {
                        ui.label(crate::app::screens::curves::angle_title(a.angle));
                        ui.label(text(a.value_deg));
                        match corrected.as_ref().and_then(|c| c.get(i)) {
                            Some(c) => ui.strong(format!("corrected {}", text(c.value_deg))),
                            None => ui.label(""),
                        };
                        ui.end_row();
                    }
                    ui.label("quality");
                    ui.label(format!("{:.2}", f.quality));
                    ui.end_row();
                });
                if hybrid {
                    hybrid_frame_ui(ui, &result, frame);
                }
                ui.separator();
                egui::CollapsingHeader::new(format!("{} patches on this frame", f.patches.len()))
                    .id_salt("patches_here_header")
                    .show(ui, |ui| {
                egui::Grid::new("patches_here").num_columns(3).striped(true).show(ui, |ui| {
                    for p in &f.patches {
                        let spec = result.setup.patches.get(p.patch);
                        let backup = spec.is_some_and(|s| s.backup);
                        // A late patch's template is taken while tracking
                        // (`PatchSpec::late`): score 0 until then.
                        let late = spec.is_some_and(|s| s.late);
                        ui.colored_label(
                            overlay::segment_color(p.segment),
                            format!(
                                "{} {}{}",
                                p.segment.as_str(),
                                p.role.as_str(),
                                match (backup, late) {
                                    (_, true) => " (program's, late)",
                                    (true, false) => " (program's)",
                                    _ => "",
                                }
                            ),
                        );
                        ui.label(format!("{:.2}", p.score));
                        ui.label(if p.active { "active" } else { "inactive" });
                        ui.end_row();
                    }
                });
                    });
            }
            ui.separator();
            if !hybrid {
            ui.weak("Drag a patch (or its round handle), or a segment's axis (its line moves the segment, an end turns it), to correct this frame, then re-track");
            match &any_corrections {
                Some((at, c)) if *at != frame => {
                    ui.label(format!("{} correction(s) wait on frame {at}", c.len()));
                    if ui.button(format!("Go to frame {at}")).clicked() {
                        app.push(AppCommand::SetFrame(*at));
                    }
                }
                _ => {}
            }
            ui.horizontal(|ui| {
                let ok = !corrections.is_empty() && !running;
                if ui
                    .add_enabled(ok, egui::Button::new("Re-track from here"))
                    .on_hover_text("Track again from this frame away from the reference frame, keeping the frames before it")
                    .clicked()
                {
                    app.push(AppCommand::RetrackFromHere(index));
                }
                if ui
                    .add_enabled(any_corrections.is_some(), egui::Button::new("Discard corrections"))
                    .clicked()
                {
                    app.push(AppCommand::DiscardCorrections(index));
                }
            });
            ui.separator();
            }
            events_ui(app, ui, index, frame);

            if let Some(job) = &app.jobs.tracking {
                if let Some(c) = &job.current {
                    let total = c.progress.total.unwrap_or(1).max(1);
                    ui.add(egui::ProgressBar::new(c.progress.done as f32 / total as f32).text("re-tracking"));
                }
            }
            });
        });
    egui::CentralPanel::default().show(ui, |ui| {
        frame_nav_ui(app, ui);
        let (response, t) = frame_view_ui(app, ui, None);
        let painter = ui.painter_at(t.clip);
        if hybrid {
            draw_hybrid(&painter, &t, &result, frame, app.shown_hybrid_overlay());
        }
        draw_tracked(&painter, &t, &result, frame, &corrections);
        interact(app, ui, &response, &t, index, &result, frame, &corrections);
        magnifier_ui(app, ui, &response, &t);
    });
}

fn draw_tracked(
    painter: &egui::Painter,
    t: &ViewTransform,
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
) {
    let Some(f) = result.frame(frame) else {
        return;
    };
    let mut labels = overlay::Labels::default();
    let axes = shown_axes(result, frame, corrections);
    // No label under an axis end's handle.
    for a in &axes {
        labels.reserve(t.screen(a.from), 6.0);
        labels.reserve(t.screen(a.to), 6.0);
    }
    for a in axes {
        overlay::axis(painter, &mut labels, t, a.from, a.to, a.segment);
        overlay::axis_handles(painter, t, a.from, a.to, a.segment);
    }
    for (patch, pose, active, corrected) in shown_patches(result, frame, corrections) {
        let Some(spec) = result.setup.patches.get(patch) else {
            continue;
        };
        let score = f
            .patches
            .iter()
            .find(|p| p.patch == patch)
            .map_or(0.0, |p| p.score);
        let look = if corrected {
            PatchLook::Corrected
        } else if active {
            PatchLook::Active
        } else {
            PatchLook::Inactive
        };
        let text = if corrected {
            format!(
                "{} {} (corrected)",
                spec.segment.as_str(),
                spec.role.as_str()
            )
        } else if spec.backup {
            // The program's own patches beside the operator's: outlined, not labelled (the
            // patch list on the right names them).
            String::new()
        } else {
            format!(
                "{} {} {score:.2}",
                spec.segment.as_str(),
                spec.role.as_str()
            )
        };
        overlay::patch(
            painter,
            &mut labels,
            t,
            pose,
            spec.size_px,
            spec.segment,
            &text,
            look,
        );
    }
}

/// What a hybrid frame's stored measurement says beyond its angles: how the hip was found,
/// the underwear's blobs, or that nothing could be measured.
fn hybrid_frame_ui(ui: &mut egui::Ui, result: &TrialResult, frame: usize) {
    let Some(h) = result.hybrid_frame(frame) else {
        return;
    };
    let m = &h.measurement;
    if m.sock_centroid.is_none() {
        ui.colored_label(
            ui.visuals().warn_fg_color,
            "No measurement on this frame: no sock of the leg in focus was found",
        );
        return;
    }
    if m.axes.is_empty() {
        ui.colored_label(
            ui.visuals().warn_fg_color,
            "No measurement on this frame: no segment axis could be found",
        );
    }
    egui::Grid::new("hybrid_here")
        .num_columns(2)
        .show(ui, |ui| {
            ui.label("hip");
            ui.label(match (m.hip, m.hip_estimated_on_hull) {
                (None, _) => "not found",
                (Some(_), true) => "estimated on the underwear hull",
                (Some(_), false) => "on the underwear's lower edge",
            });
            ui.end_row();
            ui.label("underwear blobs");
            ui.label(if m.underwear_blobs >= 2 {
                format!("{} (occluded, merged by their hull)", m.underwear_blobs)
            } else {
                m.underwear_blobs.to_string()
            });
            ui.end_row();
            ui.label("knee");
            ui.label(match (m.knee_from_thigh, m.knee_from_shank) {
                (Some(a), Some(b)) => format!(
                    "from thigh and shank, {:.1} px apart",
                    (a.x - b.x).hypot(a.y - b.y)
                ),
                (Some(_), None) => "from the thigh only".to_owned(),
                (None, Some(_)) => "from the shank only".to_owned(),
                (None, None) => "not found".to_owned(),
            });
            ui.end_row();
        });
}

/// The hybrid overlay's switch and what the job found (or that it is computing).
fn hybrid_overlay_toggle_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    ui.checkbox(&mut app.view.show_hybrid_overlay, "Garments and skeleton")
        .on_hover_text(
            "The frame measured again: garments (underwear, sock of the leg in focus, the others), \
             the silhouette's skeleton, the M1 circle about the hip and the M2 circle about the \
             ankle, and where the garments' cut edges meet the skeleton",
        );
    if !app.view.show_hybrid_overlay {
        return;
    }
    let legend = [
        ("underwear", overlay::segment_color(Segment::Pelvis)),
        ("sock", overlay::segment_color(Segment::Foot)),
        ("skeleton", SKELETON_COLOR),
        ("M1 circle", overlay::segment_color(Segment::Thigh)),
        ("M2 circle", overlay::segment_color(Segment::Shank)),
        ("cut edge", CROSSING_COLOR),
    ];
    egui::Grid::new("hybrid_legend")
        .num_columns(3)
        .spacing([10.0, 2.0])
        .show(ui, |ui| {
            for (k, (name, color)) in legend.into_iter().enumerate() {
                ui.horizontal(|ui| {
                    ui.spacing_mut().item_spacing.x = 4.0;
                    let (swatch, _) =
                        ui.allocate_exact_size(egui::vec2(10.0, 10.0), egui::Sense::hover());
                    ui.painter().rect_filled(swatch, 2.0, color);
                    ui.label(name);
                });
                if k % 3 == 2 {
                    ui.end_row();
                }
            }
        })
        .response
        .on_hover_text(
            "M1 about the hip, M2 about the ankle (the subject's measurements in pixels); \
             red rings: where a garment's cut edge (against the skin) meets the skeleton",
        );
    let wanted = app.wanted_hybrid_overlay();
    let failed = app
        .view
        .hybrid_overlay_error
        .as_ref()
        .filter(|(k, _)| Some(k) == wanted.as_ref())
        .map(|(_, e)| e.clone());
    ui.horizontal_wrapped(|ui| {
        if let Some(e) = failed {
            ui.colored_label(ui.visuals().error_fg_color, format!("No overlay: {e}"));
        } else if let Some(o) = app.shown_hybrid_overlay() {
            let ov = &o.result.overlay;
            ui.label(format!(
                "Garments over white level {}; {} skeleton px, {} cut-edge crossings",
                ov.garment_threshold,
                ov.skeleton_px.len(),
                ov.intersections.len()
            ));
        }
        if app.jobs.hybrid_overlay.is_some() {
            ui.spinner();
            ui.weak("computing…");
        }
    });
}

/// The engine's overlay colours (the exported video's) as egui colours.
const fn rgb([r, g, b]: [u8; 3]) -> egui::Color32 {
    egui::Color32::from_rgb(r, g, b)
}

/// Colour of the joint points (hip, knee, ankle) and of the cut-edge crossings.
const JOINT_COLOR: egui::Color32 = rgb(overlay_rgb::JOINT_RGB);
const CROSSING_COLOR: egui::Color32 = rgb(overlay_rgb::CROSSING_RGB);
/// Colour of the skeleton in the legend (the texture's, `HYBRID_SKELETON_RGBA`).
const SKELETON_COLOR: egui::Color32 = rgb(overlay_rgb::SKELETON_RGB);

/// A hybrid frame: the overlay when shown (garments and skeleton texture, the M1 and M2
/// circles, the cut-edge crossings), then the stored measurement's segment axes and joints.
fn draw_hybrid(
    painter: &egui::Painter,
    t: &ViewTransform,
    result: &TrialResult,
    frame: usize,
    overlay_view: Option<&HybridOverlayView>,
) {
    let mut labels = overlay::Labels::default();
    if let Some(o) = overlay_view {
        let (w, h) = o.result.overlay.garments.dimensions();
        let rect = egui::Rect::from_min_size(t.origin, egui::vec2(w as f32, h as f32) * t.scale);
        // The circles reach past the picture: they are cut at its edges.
        let on_image = painter.with_clip_rect(rect.intersect(t.clip));
        painter.image(
            o.texture.id(),
            rect,
            egui::Rect::from_min_max(egui::Pos2::ZERO, egui::pos2(1.0, 1.0)),
            egui::Color32::WHITE,
        );
        let hip = o.result.measurement.hip;
        for c in &o.result.overlay.circles {
            // The M1 circle is about the hip, the M2 circle about the ankle.
            let about_hip = hip.is_some_and(|h| (h.x - c.center.x).hypot(h.y - c.center.y) < 1e-3);
            let (name, segment) = if about_hip {
                ("M1", Segment::Thigh)
            } else {
                ("M2", Segment::Shank)
            };
            let color = overlay::segment_color(segment);
            let centre = t.screen(c.center);
            let radius = c.radius_px as f32 * t.scale;
            on_image.circle_stroke(
                centre,
                radius,
                egui::Stroke::new(3.0, egui::Color32::from_black_alpha(140)),
            );
            on_image.circle_stroke(centre, radius, egui::Stroke::new(1.5, color));
            let at = centre + egui::vec2(1.0, -1.0) * (radius * std::f32::consts::FRAC_1_SQRT_2);
            if rect.contains(at) {
                labels.add(&on_image, at, name, color);
            }
        }
        // Rings, so that they show around the joint points drawn over them.
        for p in &o.result.overlay.intersections {
            let c = t.screen(*p);
            painter.circle_stroke(c, 7.5, egui::Stroke::new(3.0, egui::Color32::BLACK));
            painter.circle_stroke(c, 7.5, egui::Stroke::new(1.5, CROSSING_COLOR));
        }
    }
    let Some(h) = result.hybrid_frame(frame) else {
        return;
    };
    draw_hybrid_measurement(painter, &mut labels, t, &h.measurement);
}

/// The stored measurement: segment axes, and hip, knee and ankle points.
fn draw_hybrid_measurement(
    painter: &egui::Painter,
    labels: &mut overlay::Labels,
    t: &ViewTransform,
    m: &HybridMeasurement,
) {
    for a in &m.axes {
        overlay::axis(painter, labels, t, a.from, a.to, a.segment);
    }
    let knees_apart = match (m.knee_from_thigh, m.knee_from_shank) {
        (Some(a), Some(b)) => (a.x - b.x).hypot(a.y - b.y) * f64::from(t.scale) > 6.0,
        _ => false,
    };
    let hip_name = if m.hip_estimated_on_hull {
        "hip (estimated)"
    } else {
        "hip"
    };
    let mut joints: Vec<(ImagePoint, &str)> = Vec::new();
    if let Some(p) = m.hip {
        joints.push((p, hip_name));
    }
    if knees_apart {
        joints.extend(m.knee_from_thigh.map(|p| (p, "knee (thigh)")));
        joints.extend(m.knee_from_shank.map(|p| (p, "knee (shank)")));
    } else if let Some(p) = m.knee_from_thigh.or(m.knee_from_shank) {
        joints.push((p, "knee"));
    }
    if let Some(p) = m.ankle {
        joints.push((p, "ankle"));
    }
    for (p, name) in joints {
        let c = t.screen(p);
        painter.circle_filled(c, 5.0, egui::Color32::BLACK);
        painter.circle_filled(c, 3.5, JOINT_COLOR);
        labels.add(painter, c, name, JOINT_COLOR);
    }
}

#[allow(clippy::too_many_arguments)]
fn interact(
    app: &mut SagittaApp,
    ui: &egui::Ui,
    response: &egui::Response,
    t: &ViewTransform,
    index: usize,
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
) {
    let pointer = response.interact_pointer_pos();
    let shown = shown_patches(result, frame, corrections);
    let axes = shown_axes(result, frame, corrections);
    if response.drag_started_by(egui::PointerButton::Primary) {
        let start = ui.input(|i| i.pointer.press_origin()).or(pointer);
        app.view.grab = Some(start.map_or(Grab::Pan, |p| pick(t, result, &shown, &axes, p)));
    }
    if response.dragged_by(egui::PointerButton::Primary) {
        if let Some(p) = pointer {
            let at = t.image(p);
            let current = |patch: usize| shown.iter().find(|s| s.0 == patch).map(|s| s.1);
            match app.view.grab.clone() {
                Some(Grab::Tracked { patch, offset }) => {
                    if let Some(pose) = current(patch) {
                        app.push(AppCommand::CorrectPatch {
                            trial: index,
                            correction: Correction {
                                patch,
                                pose: Pose {
                                    center: ImagePoint::new(at.x - offset[0], at.y - offset[1]),
                                    angle_deg: pose.angle_deg,
                                },
                            },
                        });
                    }
                }
                Some(Grab::TrackedRotate(patch)) => {
                    if let Some(pose) = current(patch) {
                        app.push(AppCommand::CorrectPatch {
                            trial: index,
                            correction: Correction {
                                patch,
                                pose: Pose {
                                    center: pose.center,
                                    angle_deg: overlay::angle_towards(pose.center, at),
                                },
                            },
                        });
                    }
                }
                Some(Grab::TrackedAxis {
                    segment,
                    handle,
                    start_at,
                    start_pose,
                }) => {
                    if let Some(axis) = axes.iter().find(|a| a.segment == segment) {
                        app.push(AppCommand::CorrectSegment {
                            trial: index,
                            segment,
                            image_from_reference: dragged_axis_pose(
                                axis, handle, start_pose, start_at, at,
                            ),
                        });
                    }
                }
                _ => app.frame_view_mut().pan_by(response.drag_delta()),
            }
        }
    }
    if response.drag_stopped() {
        app.view.grab = None;
        app.push(AppCommand::SealUndo);
    }
}

/// What is under screen point `p`, most specific first: an axis end, a patch's rotation
/// handle, an axis line, a patch, else nothing (pan).
fn pick(
    t: &ViewTransform,
    result: &TrialResult,
    shown: &[(usize, Pose, bool, bool)],
    axes: &[ShownAxis],
    p: egui::Pos2,
) -> Grab {
    let at = t.image(p);
    let axis_grab = |a: &ShownAxis, handle| Grab::TrackedAxis {
        segment: a.segment,
        handle,
        start_at: at,
        start_pose: a.pose,
    };
    let nearest_end = axes
        .iter()
        .flat_map(|a| {
            [
                (a, AxisHandle::From, t.screen(a.from).distance(p)),
                (a, AxisHandle::To, t.screen(a.to).distance(p)),
            ]
        })
        .filter(|(_, _, d)| *d <= overlay::PICK_PX)
        .min_by(|x, y| x.2.total_cmp(&y.2));
    if let Some((a, handle, _)) = nearest_end {
        return axis_grab(a, handle);
    }
    let hits: Vec<(usize, Pose, PatchHit)> = shown
        .iter()
        .rev()
        .filter_map(|(patch, pose, _, _)| {
            let spec = result.setup.patches.get(*patch)?;
            overlay::hit_patch(t, *pose, spec.size_px, p, true).map(|h| (*patch, *pose, h))
        })
        .collect();
    if let Some((patch, _, _)) = hits.iter().find(|h| h.2 == PatchHit::Rotate) {
        return Grab::TrackedRotate(*patch);
    }
    let on_line = axes
        .iter()
        .map(|a| {
            (
                a,
                overlay::distance_to_segment(t.screen(a.from), t.screen(a.to), p),
            )
        })
        .filter(|(_, d)| *d <= overlay::AXIS_PICK_PX)
        .min_by(|x, y| x.1.total_cmp(&y.1));
    if let Some((a, _)) = on_line {
        return axis_grab(a, AxisHandle::Body);
    }
    match hits.first() {
        Some((patch, pose, _)) => Grab::Tracked {
            patch: *patch,
            offset: [at.x - pose.center.x, at.y - pose.center.y],
        },
        None => Grab::Pan,
    }
}

/// Gait events marked by hand on the current frame: heel strike, toe off, clear.
fn events_ui(app: &mut SagittaApp, ui: &mut egui::Ui, index: usize, frame: usize) {
    let events = app
        .state
        .session()
        .and_then(|s| s.trials.get(index))
        .and_then(|t| t.events.clone())
        .unwrap_or_default();
    ui.label("Gait events of the leg in focus");
    let list = |v: &[usize]| {
        if v.is_empty() {
            "none".to_owned()
        } else {
            v.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    ui.weak(format!("heel strikes: {}", list(&events.heel_strike)));
    ui.weak(format!("toe offs: {}", list(&events.toe_off)));
    let mut edited = None;
    ui.horizontal(|ui| {
        if ui.button("Heel strike here").clicked() {
            let mut e = events.clone();
            if !e.heel_strike.contains(&frame) {
                e.heel_strike.push(frame);
                e.heel_strike.sort_unstable();
            }
            edited = Some(Some(e));
        }
        if ui.button("Toe off here").clicked() {
            let mut e = events.clone();
            if !e.toe_off.contains(&frame) {
                e.toe_off.push(frame);
                e.toe_off.sort_unstable();
            }
            edited = Some(Some(e));
        }
        let any = !events.heel_strike.is_empty() || !events.toe_off.is_empty();
        if ui
            .add_enabled(any, egui::Button::new("Clear events"))
            .clicked()
        {
            edited = Some(None);
        }
    });
    if let Some(e) = edited {
        app.push(AppCommand::EditTrial {
            trial: index,
            edit: TrialEdit::Events(e),
        });
    }
}
