//! The review timeline: one row per segment coloured by its confidence frame by frame, a row
//! of flags, and the current frame. Clicking or dragging picks a frame.

use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use sagitta_engine::kinematics::Segment;

use crate::app::state::{segment_confidence, Flag, TrialResult};

/// Height of one segment row, points.
const ROW_PX: f32 = 10.0;
/// Height of the flag row, points.
const FLAG_ROW_PX: f32 = 10.0;
/// Width of the row labels, points.
const LABEL_PX: f32 = 70.0;

/// Red through yellow to green for scores from 0.5 to 1 (below 0.5 dark red).
pub fn score_color(score: f64) -> Color32 {
    if score <= 0.0 {
        return Color32::from_rgb(90, 0, 0);
    }
    let t = ((score - 0.5) / 0.5).clamp(0.0, 1.0) as f32;
    let (r, g) = if t < 0.5 {
        (1.0, t * 2.0)
    } else {
        (1.0 - (t - 0.5) * 2.0, 1.0)
    };
    Color32::from_rgb((r * 220.0) as u8, (g * 200.0) as u8, 40)
}

/// Draws the timeline; returns the frame clicked or dragged to.
pub fn timeline_ui(
    ui: &mut egui::Ui,
    result: &TrialResult,
    flags: &[(usize, Vec<Flag>)],
    current: usize,
) -> Option<usize> {
    let segments: Vec<Segment> = result.setup.protocol.segments();
    let height = FLAG_ROW_PX + ROW_PX * segments.len() as f32 + 6.0;
    let (rect, response) = ui.allocate_exact_size(
        Vec2::new(ui.available_width(), height),
        Sense::click_and_drag(),
    );
    let painter = ui.painter_at(rect);
    let frames = &result.run.frames;
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
        return None;
    };
    let (first, last) = (first.frame, last.frame);
    let bar = Rect::from_min_max(Pos2::new(rect.min.x + LABEL_PX, rect.min.y), rect.max);
    let span = (last - first + 1) as f32;
    let x_of = |f: usize| bar.min.x + (f - first) as f32 / span * bar.width();
    let w = (bar.width() / span).max(1.0);
    painter.rect_filled(rect, 2.0, Color32::from_gray(30));
    let text = ui.visuals().text_color();
    painter.text(
        Pos2::new(rect.min.x + 4.0, rect.min.y + FLAG_ROW_PX / 2.0),
        egui::Align2::LEFT_CENTER,
        "flags",
        egui::FontId::proportional(10.0),
        text,
    );
    for (i, s) in segments.iter().enumerate() {
        let y = rect.min.y + FLAG_ROW_PX + 3.0 + i as f32 * ROW_PX;
        painter.text(
            Pos2::new(rect.min.x + 4.0, y + ROW_PX / 2.0),
            egui::Align2::LEFT_CENTER,
            s.as_str(),
            egui::FontId::proportional(10.0),
            text,
        );
        for f in frames {
            let score = if f.patches.is_empty() {
                f.quality
            } else {
                segment_confidence(f, *s)
            };
            let cell = Rect::from_min_size(Pos2::new(x_of(f.frame), y), Vec2::new(w, ROW_PX - 1.0));
            painter.rect_filled(cell, 0.0, score_color(score));
        }
    }
    for (frame, fl) in flags {
        if fl.is_empty() {
            continue;
        }
        let color = if fl.contains(&Flag::LowScore) {
            Color32::from_rgb(255, 70, 70)
        } else if fl.contains(&Flag::AngleJump) {
            Color32::from_rgb(255, 200, 0)
        } else {
            Color32::from_rgb(120, 180, 255)
        };
        let cell = Rect::from_min_size(
            Pos2::new(x_of(*frame), rect.min.y + 1.0),
            Vec2::new(w.max(2.0), FLAG_ROW_PX - 2.0),
        );
        painter.rect_filled(cell, 0.0, color);
    }
    if (first..=last).contains(&current) {
        let x = x_of(current) + w / 2.0;
        painter.line_segment(
            [Pos2::new(x, rect.min.y), Pos2::new(x, rect.max.y)],
            Stroke::new(2.0, Color32::WHITE),
        );
    }
    let picked = if response.clicked() || response.dragged() {
        response.interact_pointer_pos().map(|p| {
            let t = ((p.x - bar.min.x) / bar.width()).clamp(0.0, 0.9999);
            first + (t * span) as usize
        })
    } else {
        None
    };
    response.on_hover_text("Each segment's best patch score per frame (green good, red poor); top row: flagged frames. Click to go to a frame.");
    picked
}
