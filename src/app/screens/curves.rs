//! The curves screen: the protocol's angles against time or, when the trial has heel strikes,
//! against % of the gait cycle; hover shows frame and value, a click jumps the video there.

use egui_plot::{HoverPosition, Legend, Line, Plot, PlotPoints, VLine};
use sagitta_engine::kinematics::Angle;

use super::frame_view_ui;
use crate::app::commands::AppCommand;
use crate::app::state::TrialResult;
use crate::app::SagittaApp;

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
