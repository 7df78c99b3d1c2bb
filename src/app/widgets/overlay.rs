//! Drawing landmarks, segment axes and patches over a frame, and finding what the pointer is
//! on. Colours are per segment, so a patch and its axis read together.

use egui::{Color32, Painter, Pos2, Shape, Stroke, Vec2};
use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::kinematics::Segment;
use sagitta_engine::tracking::Pose;

use super::frame_view::ViewTransform;

/// Pick distance on screen, points.
pub const PICK_PX: f32 = 9.0;
/// Distance of the rotation handle beyond the patch's +x edge, screen points.
const ROTATE_HANDLE_PX: f32 = 16.0;

/// The colour of a segment.
pub fn segment_color(segment: Segment) -> Color32 {
    let [r, g, b] = sagitta_engine::io::overlay::segment_rgb(segment);
    Color32::from_rgb(r, g, b)
}

/// Places overlay labels so they do not cover each other: each label takes the first free
/// spot among a few around its anchor.
#[derive(Default)]
pub struct Labels {
    taken: Vec<egui::Rect>,
}

impl Labels {
    /// Keeps labels placed later off a marker of `radius` around `center` (a landmark's ring
    /// drawn after them would hide their text).
    pub fn reserve(&mut self, center: Pos2, radius: f32) {
        self.taken.push(egui::Rect::from_center_size(
            center,
            Vec2::splat(2.0 * radius),
        ));
    }

    /// Text on a dark background near `anchor`, readable on any frame, not over another label.
    pub fn add(&mut self, painter: &Painter, anchor: Pos2, text: &str, color: Color32) {
        let font = egui::FontId::proportional(13.0);
        let galley = painter.layout_no_wrap(text.to_owned(), font, color);
        let size = galley.size();
        let candidates = [
            Vec2::new(10.0, -size.y - 4.0),
            Vec2::new(10.0, 4.0),
            Vec2::new(-size.x - 10.0, -size.y - 4.0),
            Vec2::new(-size.x - 10.0, 4.0),
            Vec2::new(10.0, -2.0 * size.y - 8.0),
            Vec2::new(-size.x - 10.0, 2.0 * size.y + 8.0),
        ];
        let rect_at = |d: Vec2| egui::Rect::from_min_size(anchor + d, size).expand(2.0);
        let rect = candidates
            .iter()
            .map(|&d| rect_at(d))
            .find(|r| !self.taken.iter().any(|t| t.intersects(*r)))
            .unwrap_or_else(|| rect_at(candidates[0]));
        self.taken.push(rect);
        painter.rect_filled(rect, 3.0, Color32::from_black_alpha(170));
        painter.galley(rect.min + Vec2::splat(2.0), galley, color);
    }
}

/// Radius of a landmark's ring on screen, points.
pub const LANDMARK_RADIUS: f32 = 6.0;

/// A landmark: a ring with a cross and its name.
pub fn landmark(
    painter: &Painter,
    labels: &mut Labels,
    t: &ViewTransform,
    p: ImagePoint,
    name: &str,
    hot: bool,
) {
    let c = t.screen(p);
    let color = if hot {
        Color32::from_rgb(255, 255, 0)
    } else {
        Color32::from_rgb(255, 80, 200)
    };
    painter.circle_stroke(c, LANDMARK_RADIUS, Stroke::new(2.0, Color32::BLACK));
    painter.circle_stroke(c, LANDMARK_RADIUS, Stroke::new(1.5, color));
    painter.line_segment(
        [c - Vec2::X * 3.0, c + Vec2::X * 3.0],
        Stroke::new(1.0, color),
    );
    painter.line_segment(
        [c - Vec2::Y * 3.0, c + Vec2::Y * 3.0],
        Stroke::new(1.0, color),
    );
    labels.add(painter, c, name, color);
}

/// A segment axis from `from` to `to` with an arrow head and the segment's name.
pub fn axis(
    painter: &Painter,
    labels: &mut Labels,
    t: &ViewTransform,
    from: ImagePoint,
    to: ImagePoint,
    segment: Segment,
) {
    let (a, b) = (t.screen(from), t.screen(to));
    let color = segment_color(segment);
    painter.line_segment([a, b], Stroke::new(4.0, Color32::from_black_alpha(160)));
    painter.line_segment([a, b], Stroke::new(2.0, color));
    let d = b - a;
    if d.length() > 1.0 {
        let u = d.normalized();
        let n = Vec2::new(-u.y, u.x);
        let head = vec![b, b - u * 10.0 + n * 5.0, b - u * 10.0 - n * 5.0];
        painter.add(Shape::convex_polygon(head, color, Stroke::NONE));
    }
    labels.add(painter, a + d / 2.0, segment.as_str(), color);
}

/// The four corners of a patch on screen, in order.
pub fn patch_corners(t: &ViewTransform, pose: Pose, size: [u32; 2]) -> [Pos2; 4] {
    let (hw, hh) = (f64::from(size[0]) / 2.0, f64::from(size[1]) / 2.0);
    [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)].map(|(dx, dy)| t.screen(pose.point_at(dx, dy)))
}

/// Where a patch's rotation handle is on screen.
pub fn rotate_handle(t: &ViewTransform, pose: Pose, size: [u32; 2]) -> Pos2 {
    let edge = t.screen(pose.point_at(f64::from(size[0]) / 2.0, 0.0));
    let centre = t.screen(pose.center);
    let d = edge - centre;
    edge + d.normalized() * ROTATE_HANDLE_PX
}

/// How a patch is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PatchLook {
    /// Placed on the reference frame, editable (with handles).
    Editable,
    /// Tracked and active.
    Active,
    /// Tracked but inactive (occluded, lost): dashed.
    Inactive,
    /// Corrected by the operator, waiting for a re-track.
    Corrected,
}

/// A patch as a rotated rectangle with its role (no label when `text` is empty), and handles
/// when editable.
#[allow(clippy::too_many_arguments)]
pub fn patch(
    painter: &Painter,
    labels: &mut Labels,
    t: &ViewTransform,
    pose: Pose,
    size: [u32; 2],
    segment: Segment,
    text: &str,
    look: PatchLook,
) {
    let corners = patch_corners(t, pose, size);
    let color = match look {
        PatchLook::Corrected => Color32::from_rgb(255, 255, 255),
        PatchLook::Inactive => Color32::from_rgb(230, 60, 60),
        _ => segment_color(segment),
    };
    let closed = [corners[0], corners[1], corners[2], corners[3], corners[0]];
    if look == PatchLook::Inactive {
        for w in closed.windows(2) {
            painter.extend(Shape::dashed_line(
                &[w[0], w[1]],
                Stroke::new(2.0, color),
                5.0,
                4.0,
            ));
        }
    } else {
        painter.add(Shape::line(
            closed.to_vec(),
            Stroke::new(3.5, Color32::from_black_alpha(150)),
        ));
        painter.add(Shape::line(closed.to_vec(), Stroke::new(2.0, color)));
    }
    if matches!(
        look,
        PatchLook::Editable | PatchLook::Corrected | PatchLook::Active
    ) {
        let h = rotate_handle(t, pose, size);
        let edge = t.screen(pose.point_at(f64::from(size[0]) / 2.0, 0.0));
        painter.line_segment([edge, h], Stroke::new(1.0, color));
        painter.circle_filled(h, 4.5, color);
    }
    if look == PatchLook::Editable {
        painter.rect_filled(
            egui::Rect::from_center_size(corners[2], Vec2::splat(8.0)),
            1.0,
            color,
        );
    }
    if !text.is_empty() {
        labels.add(painter, corners[0], text, color);
    }
}

/// What part of a patch a screen point is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PatchHit {
    /// Inside.
    Body,
    /// The corner handle (resize).
    Corner,
    /// The rotation handle.
    Rotate,
}

/// Hit test of a patch at screen point `p`.
pub fn hit_patch(
    t: &ViewTransform,
    pose: Pose,
    size: [u32; 2],
    p: Pos2,
    handles: bool,
) -> Option<PatchHit> {
    if handles {
        if rotate_handle(t, pose, size).distance(p) <= PICK_PX {
            return Some(PatchHit::Rotate);
        }
        if patch_corners(t, pose, size)[2].distance(p) <= PICK_PX {
            return Some(PatchHit::Corner);
        }
    }
    let q = t.image(p);
    let (s, c) = pose.angle_deg.to_radians().sin_cos();
    let (dx, dy) = (q.x - pose.center.x, q.y - pose.center.y);
    // Into the patch's own axes (inverse rotation).
    let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
    (u.abs() <= f64::from(size[0]) / 2.0 && v.abs() <= f64::from(size[1]) / 2.0)
        .then_some(PatchHit::Body)
}

/// The angle, degrees, of the direction from `centre` to `p` (image pixels).
pub fn angle_towards(centre: ImagePoint, p: ImagePoint) -> f64 {
    (p.y - centre.y).atan2(p.x - centre.x).to_degrees()
}

/// The patch size whose corner (+x, +y) lies at `p`, at least 6 px a side.
pub fn size_towards(pose: Pose, p: ImagePoint) -> [u32; 2] {
    let (s, c) = pose.angle_deg.to_radians().sin_cos();
    let (dx, dy) = (p.x - pose.center.x, p.y - pose.center.y);
    let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
    [
        (2.0 * u.abs()).round().max(6.0) as u32,
        (2.0 * v.abs()).round().max(6.0) as u32,
    ]
}

/// Pick distance of an axis line, screen points: less than a handle's, so that a patch the
/// line crosses stays easy to grab.
pub const AXIS_PICK_PX: f32 = 4.0;

/// Rings at both ends of an axis, showing they can be dragged (review screen).
pub fn axis_handles(
    painter: &Painter,
    t: &ViewTransform,
    from: ImagePoint,
    to: ImagePoint,
    segment: Segment,
) {
    let color = segment_color(segment);
    for p in [from, to] {
        let c = t.screen(p);
        painter.circle_filled(c, 5.0, Color32::from_black_alpha(150));
        painter.circle_stroke(c, 5.0, Stroke::new(2.0, color));
    }
}

/// Screen distance from `p` to the line segment from `a` to `b`.
pub fn distance_to_segment(a: Pos2, b: Pos2, p: Pos2) -> f32 {
    let d = b - a;
    let len2 = d.length_sq();
    if len2 <= f32::EPSILON {
        return a.distance(p);
    }
    let s = ((p - a).dot(d) / len2).clamp(0.0, 1.0);
    (a + d * s).distance(p)
}
