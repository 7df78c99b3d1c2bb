//! The curves screen: the protocol's angles against time or, when the trial has heel strikes,
//! against % of the gait cycle; hover shows frame and value, a click jumps the video there.

use std::sync::Arc;

use egui_plot::{HoverPosition, Legend, Line, LineStyle, Plot, PlotPoints, VLine};
use sagitta_engine::compare::events::LegEvents;
use sagitta_engine::compare::filter::ButterworthParams;
use sagitta_engine::compare::trial_metrics::{
    compare_trial, load_reference, variability_groups, TrialComparison, TrialCurves,
};
use sagitta_engine::io::session::{Session, Trial};
use sagitta_engine::kinematics::Angle;
use sagitta_engine::pipeline::angle_rows;

use super::frame_view_ui;
use crate::app::commands::AppCommand;
use crate::app::state::TrialResult;
use crate::app::{SagittaApp, TrialComparisonRow};

/// The angle's name with the protocol's Greek letter.
pub fn angle_title(angle: Angle) -> &'static str {
    match angle {
        Angle::HipFlexion => "hip flexion γ",
        Angle::KneeFlexion => "knee flexion β",
        Angle::AnkleDorsiflexion => "ankle dorsiflexion α",
        Angle::ForefootDorsiflexion => "forefoot dorsiflexion β",
    }
}

/// One plotted curve: its name and (x, y, frame) points.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Legend name.
    pub name: String,
    /// x (seconds or % cycle), angle in degrees, frame.
    pub points: Vec<(f64, f64, usize)>,
}

/// The curves of a result: one per angle against time, or one per angle and gait cycle
/// (heel strike to heel strike) against % of the cycle.
pub fn curves(result: &TrialResult, heel_strikes: Option<&[usize]>) -> Vec<Curve> {
    let mut out = Vec::new();
    for &angle in result.setup.protocol.angles() {
        let series = result.angle_series(angle);
        match heel_strikes {
            Some(hs) if hs.len() >= 2 => {
                for (k, w) in hs.windows(2).enumerate() {
                    let (a, b) = (w[0], w[1]);
                    if b <= a {
                        continue;
                    }
                    let points = series
                        .iter()
                        .filter(|(f, _, _)| (a..=b).contains(f))
                        .map(|&(f, _, v)| (100.0 * (f - a) as f64 / (b - a) as f64, v, f))
                        .collect();
                    out.push(Curve {
                        name: format!("{} · cycle {}", angle_title(angle), k + 1),
                        points,
                    });
                }
            }
            _ => out.push(Curve {
                name: angle_title(angle).to_owned(),
                points: series.iter().map(|&(f, t, v)| (t, v, f)).collect(),
            }),
        }
    }
    out
}

/// The point nearest to `x, y` with axes scaled by `sx, sy` (plot units per point).
fn nearest(curves: &[Curve], x: f64, y: f64, sx: f64, sy: f64) -> Option<(usize, f64, f64, &str)> {
    curves
        .iter()
        .flat_map(|c| c.points.iter().map(move |p| (p, c.name.as_str())))
        .map(|(&(px, py, f), name)| {
            let d = ((px - x) / sx).powi(2) + ((py - y) / sy).powi(2);
            (d, f, px, py, name)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, f, px, py, name)| (f, px, py, name))
}

/// Compares a tracked trial with its marker-based reference as `sagitta run` does (the
/// session's sync offset or the automatic alignment, 6 Hz zero-lag filter on both).
///
/// # Errors
/// A message when the reference cannot be read or compared.
pub fn compare_with_reference(
    session: &Session,
    trial: &Trial,
    result: &TrialResult,
) -> Result<Option<TrialComparison>, String> {
    let Some(reference) = load_reference(session, trial).map_err(|e| e.to_string())? else {
        return Ok(None);
    };
    let rows = angle_rows(&result.run.frames);
    let fps = trial.fps.filter(|f| *f > 0.0).unwrap_or_else(|| {
        let (a, b) = (result.run.frames.first(), result.run.frames.last());
        match (a, b) {
            (Some(a), Some(b)) if b.frame > a.frame && b.time_s > a.time_s => {
                (b.frame - a.frame) as f64 / (b.time_s - a.time_s)
            }
            _ => 30.0,
        }
    });
    let sync = trial
        .reference
        .as_ref()
        .and_then(|r| r.sync.as_ref())
        .map(|s| s.mb_time_at_frame0_s);
    compare_trial(
        &trial.name,
        trial.protocol,
        &rows,
        fps,
        &reference,
        sync,
        Some(ButterworthParams { cutoff_hz: 6.0 }),
    )
    .map(Some)
    .map_err(|e| e.to_string())
}

/// Draws the screen.
pub fn ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(trial) = app.state.selected_trial().cloned() else {
        ui.label("Select a trial on the left");
        return;
    };
    let Some(result) = app.state.selected_result().cloned() else {
        ui.label("This trial is not tracked yet: run it on the Tracking screen");
        return;
    };
    let heel_strikes = trial
        .events
        .as_ref()
        .map(|e| e.heel_strike.clone())
        .filter(|h| h.len() >= 2);
    ui.horizontal(|ui| {
        ui.heading(format!("{} · {}", trial.name, trial.protocol.as_str()));
        ui.separator();
        ui.add_enabled_ui(heel_strikes.is_some(), |ui| {
            ui.radio_value(&mut app.view.curves_by_cycle, false, "against time");
            ui.radio_value(&mut app.view.curves_by_cycle, true, "against % gait cycle")
                .on_disabled_hover_text("The trial has fewer than two heel strikes in its events");
        });
    });
    let by_cycle = app.view.curves_by_cycle && heel_strikes.is_some();
    // The marker-based comparison, computed once per result.
    let key = Arc::as_ptr(&result) as usize;
    if trial.reference.is_some() && app.view.comparison.as_ref().map(|c| c.0) != Some(key) {
        let computed = match app.state.session() {
            Some(session) => compare_with_reference(session, &trial, &result)
                .and_then(|c| c.ok_or_else(|| "no reference".to_owned())),
            None => Err("no session".to_owned()),
        };
        app.view.comparison = Some((key, computed));
    }
    let comparison = if trial.reference.is_some() {
        app.view
            .comparison
            .as_ref()
            .filter(|c| c.0 == key)
            .map(|c| c.1.clone())
    } else {
        None
    };
    let data = curves(
        &result,
        if by_cycle {
            heel_strikes.as_deref()
        } else {
            None
        },
    );
    let current = app.state.frame;
    let current_x = if by_cycle {
        data.iter()
            .flat_map(|c| c.points.iter())
            .find(|p| p.2 == current)
            .map(|p| p.0)
    } else {
        result.frame(current).map(|f| f.time_s)
    };
    let plot_height = (ui.available_height() * 0.55).max(200.0);
    let x_label = if by_cycle { "% gait cycle" } else { "time (s)" };
    let label_curves = data.clone();
    let response = Plot::new("angles")
        .legend(Legend::default())
        .height(plot_height)
        .x_axis_label(x_label)
        .y_axis_label("angle (°)")
        .label_formatter(move |pos| match pos {
            HoverPosition::NearDataPoint {
                plot_name, index, ..
            } => {
                let curve = label_curves.iter().find(|c| c.name == *plot_name)?;
                let &(_, v, f) = curve.points.get(*index)?;
                Some(format!("frame {f}\n{plot_name}: {v:.1}°"))
            }
            HoverPosition::Elsewhere { .. } => None,
        })
        .show(ui, |plot_ui| {
            for c in &data {
                let points: PlotPoints = c.points.iter().map(|p| [p.0, p.1]).collect();
                plot_ui.line(Line::new(c.name.clone(), points).width(2.0));
            }
            if let (false, Some(Ok(c))) = (by_cycle, &comparison) {
                for (k, &angle) in result.setup.protocol.angles().iter().enumerate() {
                    let points: PlotPoints = c
                        .reference_rows
                        .iter()
                        .filter_map(|r| Some([r.time_s, r.angles_deg.get(k).copied().flatten()?]))
                        .collect();
                    plot_ui.line(
                        Line::new(format!("{} · marker-based", angle_title(angle)), points)
                            .style(LineStyle::dashed_loose())
                            .width(1.5),
                    );
                }
            }
            if let Some(x) = current_x {
                plot_ui.vline(VLine::new("current frame", x).color(egui::Color32::WHITE));
            }
            let clicked = plot_ui.response().clicked();
            let bounds = plot_ui.plot_bounds();
            let size = plot_ui.response().rect.size();
            let pointer = plot_ui.pointer_coordinate();
            (clicked, pointer, bounds, size)
        });
    let (clicked, pointer, bounds, size) = response.inner;
    if clicked {
        if let Some(p) = pointer {
            let sx = bounds.width() / f64::from(size.x.max(1.0));
            let sy = bounds.height() / f64::from(size.y.max(1.0));
            if let Some((f, _, _, _)) = nearest(&data, p.x, p.y, sx, sy) {
                app.push(AppCommand::SetFrame(f));
            }
        }
    }
    match &comparison {
        Some(Ok(c)) => {
            ui.label(format!(
                "Against the marker-based reference (aligned: marker-based time at frame 0 = {:.3} s; 6 Hz filter on both)",
                c.sync_offset_s
            ));
            egui::Grid::new("comparison_table")
                .num_columns(5)
                .striped(true)
                .show(ui, |ui| {
                    for h in ["angle", "Δ (°)", "RMSD (°)", "r", "n"] {
                        ui.strong(h);
                    }
                    ui.end_row();
                    for &angle in result.setup.protocol.angles() {
                        let Some(m) = c.metrics.angles.get(angle.column()) else {
                            continue;
                        };
                        ui.label(angle_title(angle));
                        ui.label(format!("{:.2}", m.delta_deg));
                        ui.label(format!("{:.2}", m.rmsd_deg));
                        ui.label(m.r.map_or("—".into(), |r| format!("{r:.3}")));
                        ui.label(m.n.to_string());
                        ui.end_row();
                    }
                });
        }
        Some(Err(e)) => {
            ui.colored_label(ui.visuals().error_fg_color, format!("No comparison: {e}"));
        }
        None => {}
    }
    session_table_ui(app, ui);
    ui.label(format!(
        "Frame {current}{}",
        result
            .frame(current)
            .map(|f| {
                let v: Vec<String> = f
                    .angles
                    .iter()
                    .map(|a| {
                        format!(
                            "{} {}",
                            angle_title(a.angle),
                            a.value_deg.map_or("—".into(), |v| format!("{v:.1}°"))
                        )
                    })
                    .collect();
                format!(" · {}", v.join(" · "))
            })
            .unwrap_or_default()
    ));
    let (response, _) = frame_view_ui(app, ui, None);
    if response.dragged() {
        app.frame_view_mut().pan_by(response.drag_delta());
    }
}

/// Every tracked trial with a reference: RMSD and Δ per angle, their mean and maximum over the
/// trials, and the intra-subject variability (RMSD_V, Δ_V max) where the trials have events.
fn session_table_ui(app: &mut SagittaApp, ui: &mut egui::Ui) {
    let Some(session) = app.state.session().cloned() else {
        return;
    };
    let tracked: Vec<(&Trial, Arc<TrialResult>)> = session
        .trials
        .iter()
        .filter(|t| t.reference.is_some())
        .filter_map(|t| Some((t, app.state.results.get(&t.name)?.clone())))
        .collect();
    if tracked.len() < 2 {
        return;
    }
    let keys: Vec<usize> = tracked
        .iter()
        .map(|(_, r)| Arc::as_ptr(r) as usize)
        .collect();
    if app.view.session_comparisons.as_ref().map(|c| &c.0) != Some(&keys) {
        let rows = tracked
            .iter()
            .map(|(t, r)| {
                let comparison = compare_with_reference(&session, t, r)
                    .and_then(|c| c.ok_or_else(|| "no reference".to_owned()));
                let curves = match (&comparison, &t.events) {
                    (Ok(c), Some(e)) if e.heel_strike.len() >= 2 => Some(TrialCurves {
                        name: t.name.clone(),
                        protocol: t.protocol,
                        direction: t.direction,
                        side: t.side,
                        reference_rows: c.reference_rows.clone(),
                        events: LegEvents {
                            heel_strike: e.heel_strike.clone(),
                            toe_off: e.toe_off.clone(),
                        },
                    }),
                    _ => None,
                };
                (t.name.clone(), TrialComparisonRow { comparison, curves })
            })
            .collect();
        app.view.session_comparisons = Some((keys, rows));
    }
    let Some((_, rows)) = &app.view.session_comparisons else {
        return;
    };
    let mut columns: Vec<String> = Vec::new();
    for (_, row) in rows {
        if let Ok(c) = &row.comparison {
            for k in c.metrics.angles.keys() {
                if !columns.contains(k) {
                    columns.push(k.clone());
                }
            }
        }
    }
    let groups = variability_groups(
        &rows
            .iter()
            .filter_map(|(_, r)| r.curves.clone())
            .collect::<Vec<_>>(),
    );
    ui.label("Session: every tracked trial against its reference (RMSD / Δ, degrees)");
    egui::Grid::new("session_comparison")
        .num_columns(columns.len() + 1)
        .striped(true)
        .show(ui, |ui| {
            ui.strong("trial");
            for c in &columns {
                ui.strong(c.trim_end_matches("_deg").replace('_', " "));
            }
            ui.end_row();
            let mut stats: Vec<Vec<(f64, f64)>> = vec![Vec::new(); columns.len()];
            for (name, row) in rows {
                ui.label(name);
                match &row.comparison {
                    Ok(c) => {
                        for (k, col) in columns.iter().enumerate() {
                            match c.metrics.angles.get(col) {
                                Some(m) => {
                                    stats[k].push((m.rmsd_deg, m.delta_deg));
                                    ui.label(format!("{:.2} / {:.2}", m.rmsd_deg, m.delta_deg));
                                }
                                None => {
                                    ui.label("—");
                                }
                            }
                        }
                    }
                    Err(e) => {
                        ui.colored_label(ui.visuals().error_fg_color, e);
                    }
                }
                ui.end_row();
            }
            for (label, pick) in [("mean", false), ("max", true)] {
                ui.strong(label);
                for s in &stats {
                    if s.is_empty() {
                        ui.label("—");
                        continue;
                    }
                    let (r, d) = if pick {
                        s.iter()
                            .fold((0.0f64, 0.0f64), |a, b| (a.0.max(b.0), a.1.max(b.1)))
                    } else {
                        let n = s.len() as f64;
                        (
                            s.iter().map(|v| v.0).sum::<f64>() / n,
                            s.iter().map(|v| v.1).sum::<f64>() / n,
                        )
                    };
                    ui.label(format!("{r:.2} / {d:.2}"));
                }
                ui.end_row();
            }
            ui.strong("RMSD_V / Δ_V max");
            for c in &columns {
                let v = groups.iter().find_map(|g| g.angles.get(c));
                ui.label(v.map_or("— (needs heel strikes)".into(), |v| {
                    format!("{:.2} / {:.2}", v.rmsd_v_max_deg, v.delta_v_max_deg)
                }));
            }
            ui.end_row();
        });
}
