//! The tracking screen: run one trial or all in the background, with progress, frames/s and
//! time left, cancel, the frame being processed, and what each run reported.

use std::time::{Duration, Instant};

use super::frame_view_ui;
use crate::app::commands::AppCommand;
use crate::app::state::frame_being_tracked;
use crate::app::SagittaApp;

/// How often the view follows the frame being tracked (each follow decodes a frame).
const FOLLOW_EVERY: Duration = Duration::from_millis(250);

fn format_duration(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{:.0} s", d.as_secs_f64().ceil())
    }
}

/// Draws the screen.
pub fn ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(session) = app.state.session() else {
        return;
    };
    let trials: Vec<(usize, String)> = session
        .trials
        .iter()
        .enumerate()
        .map(|(i, t)| (i, t.name.clone()))
        .collect();
    let running = app.jobs.tracking.is_some();
    ui.horizontal(|ui| {
        let selected = app.state.trial;
        let name = app.state.selected_trial().map(|t| t.name.clone());
        if ui
            .add_enabled(
                !running && selected.is_some(),
                egui::Button::new(format!("Track {}", name.as_deref().unwrap_or("the trial"))),
            )
            .on_hover_text("Ctrl+T")
            .clicked()
        {
            if let Some(i) = selected {
                app.pending.push(AppCommand::StartTracking(vec![i]));
            }
        }
        if ui
            .add_enabled(
                !running && !trials.is_empty(),
                egui::Button::new("Track all trials"),
            )
            .on_hover_text("Ctrl+Shift+T")
            .clicked()
        {
            app.pending.push(AppCommand::StartTracking(
                trials.iter().map(|(i, _)| *i).collect(),
            ));
        }
        if ui
            .add_enabled(running, egui::Button::new("Cancel"))
            .clicked()
        {
            app.pending.push(AppCommand::CancelJob);
        }
        ui.separator();
        let any_results = !app.state.results.is_empty();
        if ui
            .add_enabled(any_results && !running, egui::Button::new("Save results…"))
            .on_hover_text("angles.csv and tracking.csv per trial, as `sagitta run` writes them")
            .clicked()
        {
            if let Some(dir) = rfd::FileDialog::new().pick_folder() {
                app.pending.push(AppCommand::SaveResults(dir));
            }
        }
        if ui
            .add_enabled(any_results && !running, egui::Button::new("Export report…"))
            .on_hover_text("The clinical PDF of the tracked trials, as `sagitta report` writes it")
            .clicked()
        {
            if let Some(pdf) = rfd::FileDialog::new()
                .add_filter("PDF", &["pdf"])
                .set_file_name("report.pdf")
                .save_file()
            {
                app.pending.push(AppCommand::ExportReport(pdf));
            }
        }
    });
    if let Some(job) = &app.jobs.tracking {
        ui.weak(format!("Job {} running; the window stays usable", job.name));
    }
    ui.separator();
    let mut follow = None;
    egui::Grid::new("tracking_status")
        .num_columns(3)
        .spacing([12.0, 6.0])
        .striped(true)
        .show(ui, |ui| {
            for (_, name) in &trials {
                ui.label(name);
                let job = app.jobs.tracking.as_ref();
                let current = job
                    .and_then(|j| j.current.as_ref())
                    .filter(|c| &c.item == name);
                let queued = job.is_some_and(|j| j.queued.contains(name));
                if let Some(c) = current {
                    let total = c.progress.total.unwrap_or(0).max(1);
                    let fraction = c.progress.done as f32 / total as f32;
                    ui.add(
                        egui::ProgressBar::new(fraction)
                            .desired_width(320.0)
                            .text(format!("{} / {} frames", c.progress.done, total)),
                    );
                    let left = c
                        .time_left()
                        .map_or("…".to_owned(), |d| format!("{} left", format_duration(d)));
                    let cancelling = job.is_some_and(|j| j.is_cancelling());
                    ui.label(format!(
                        "{:.1} frames/s · {left}{}",
                        c.frames_per_s(),
                        if cancelling { " · cancelling" } else { "" }
                    ));
                    follow = Some((name.clone(), c.progress.done));
                } else if queued {
                    ui.weak("waiting");
                    ui.label("");
                } else if let Some(r) = app.state.results.get(name) {
                    ui.label(format!(
                        "done: {} frames, {} with an angle missing",
                        r.run.frames.len(),
                        r.run.report.lost_frames.len()
                    ));
                    ui.label(r.run.report.warnings.join("; "));
                } else {
                    ui.weak("not tracked");
                    ui.label("");
                }
                ui.end_row();
            }
        });
    // Show the frame being processed (of the selected trial), a few times a second.
    if let (Some((name, done)), Some(trial)) = (follow, app.state.selected_trial()) {
        if trial.name == name {
            let due = app
                .view
                .followed_at
                .is_none_or(|t| t.elapsed() >= FOLLOW_EVERY);
            if due {
                let count = app.frame_count().unwrap_or(1).max(1);
                let range = trial.frame_range.map_or((0, count - 1), |[a, b]| (a, b));
                let frame = frame_being_tracked(trial.reference_frame, range, done);
                app.view.followed_at = Some(Instant::now());
                app.pending.push(AppCommand::SetFrame(frame));
            }
        }
    }
    ui.add_space(6.0);
    ui.label(format!("Frame {}", app.state.frame));
    let (response, _) = frame_view_ui(app, ui, None);
    if response.dragged() {
        app.frame_view_mut().pan_by(response.drag_delta());
    }
}
