//! The frame view: a video frame fitted to the space given, zoomed with the wheel about the
//! pointer, panned by dragging empty space (or with the middle button), with a magnifier
//! under the pointer for precise clicks.

use egui::{Color32, Pos2, Rect, Response, Sense, Stroke, Vec2};
use sagitta_engine::geometry::ImagePoint;

/// What the pointer holds on a frame view.
#[derive(Clone, Debug, PartialEq)]
pub enum Grab {
    /// The view itself (panning).
    Pan,
    /// A landmark, by name.
    Landmark(String),
    /// A patch of the trial (reference frame), moved by its centre.
    PatchMove {
        /// Patch index.
        patch: usize,
        /// Pointer minus centre when grabbed, image pixels.
        offset: [f64; 2],
    },
    /// A patch's corner handle: resizes it.
    PatchResize(usize),
    /// A patch's rotation handle.
    PatchRotate(usize),
    /// A tracked patch on the review screen (a correction).
    Tracked {
        /// Patch index.
        patch: usize,
        /// Pointer minus centre when grabbed, image pixels.
        offset: [f64; 2],
    },
    /// A tracked patch's rotation handle on the review screen.
    TrackedRotate(usize),
    /// A tracked segment's axis on the review screen: its body translates the segment, an
    /// end turns it about the other end.
    TrackedAxis {
        /// The segment.
        segment: sagitta_engine::kinematics::Segment,
        /// The part grabbed.
        handle: AxisHandle,
        /// Where the pointer was when grabbed, image pixels.
        start_at: ImagePoint,
        /// The segment's pose (from the reference frame) when grabbed.
        start_pose: sagitta_engine::tracking::RigidTransform,
    },
}

/// The part of a segment axis the pointer holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisHandle {
    /// The line: moving it translates the segment.
    Body,
    /// The tail (proximal or posterior end): turns the segment about the head.
    From,
    /// The head (distal or anterior end): turns the segment about the tail.
    To,
}

/// Zoom and pan of a frame view; zoom 1 fits the frame in the space given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameView {
    /// Magnification over the fitted size.
    pub zoom: f32,
    /// Offset of the image from its fitted place, screen points.
    pub pan: Vec2,
}

impl Default for FrameView {
    fn default() -> Self {
        Self {
            zoom: 1.0,
            pan: Vec2::ZERO,
        }
    }
}

/// Where the image is on screen: image pixel centres are at integer coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewTransform {
    /// Screen position of the image's top-left corner (pixel (0, 0)'s corner).
    pub origin: Pos2,
    /// Screen points per image pixel.
    pub scale: f32,
    /// The area the view occupies on screen.
    pub clip: Rect,
}

impl ViewTransform {
    /// Screen position of an image point.
    pub fn screen(&self, p: ImagePoint) -> Pos2 {
        Pos2::new(
            self.origin.x + (p.x as f32 + 0.5) * self.scale,
            self.origin.y + (p.y as f32 + 0.5) * self.scale,
        )
    }

    /// Image point under a screen position.
    pub fn image(&self, p: Pos2) -> ImagePoint {
        ImagePoint::new(
            f64::from((p.x - self.origin.x) / self.scale - 0.5),
            f64::from((p.y - self.origin.y) / self.scale - 0.5),
        )
    }
}

/// Most zoom over the fitted size.
const MAX_ZOOM: f32 = 40.0;

impl FrameView {
    /// Draws the frame (or a placeholder with `message`) in all the space left and returns the
    /// view's response and where the image lies. Wheel zoom is handled here; panning is the
    /// caller's choice (see [`Self::pan_by`]) because a drag may belong to an overlay.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        texture: Option<(&egui::TextureHandle, [usize; 2])>,
        message: Option<&str>,
        height: Option<f32>,
    ) -> (Response, ViewTransform) {
        let size = match height {
            Some(h) => Vec2::new(ui.available_width(), h.min(ui.available_height())),
            None => ui.available_size(),
        };
        let size = size.max(Vec2::splat(50.0));
        let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(24));
        let image_size = texture.map_or([640, 480], |(_, s)| s);
        let (w, h) = (image_size[0] as f32, image_size[1] as f32);
        let fit = (rect.width() / w).min(rect.height() / h);
        let scale = fit * self.zoom;
        let centre = rect.center() + self.pan;
        let origin = centre - Vec2::new(w, h) * scale / 2.0;
        let transform = ViewTransform {
            origin,
            scale,
            clip: rect,
        };
        if let Some((tex, _)) = texture {
            let image_rect = Rect::from_min_size(origin, Vec2::new(w, h) * scale);
            painter.image(
                tex.id(),
                image_rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        if let Some(text) = message {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                text,
                egui::FontId::proportional(16.0),
                Color32::from_gray(220),
            );
        }
        // Wheel zoom about the pointer.
        if response.hovered() {
            let (scroll, pointer) = ui.input(|i| (i.smooth_scroll_delta.y, i.pointer.hover_pos()));
            let zoom_delta = ui.input(|i| i.zoom_delta());
            let factor = if (zoom_delta - 1.0).abs() > f32::EPSILON {
                zoom_delta
            } else {
                (scroll / 200.0).exp()
            };
            if (factor - 1.0).abs() > 1e-4 {
                if let Some(p) = pointer {
                    self.zoom_about(rect, p, factor);
                }
            }
        }
        if response.dragged_by(egui::PointerButton::Middle) {
            self.pan_by(response.drag_delta());
        }
        if response.double_clicked_by(egui::PointerButton::Secondary) {
            *self = Self::default();
        }
        (response, transform)
    }

    /// Zooms by `factor` keeping the image point under `pointer` where it is.
    pub fn zoom_about(&mut self, rect: Rect, pointer: Pos2, factor: f32) {
        let new_zoom = (self.zoom * factor).clamp(1.0, MAX_ZOOM);
        let f = new_zoom / self.zoom;
        let centre = rect.center() + self.pan;
        let new_centre = pointer + (centre - pointer) * f;
        self.pan = new_centre - rect.center();
        self.zoom = new_zoom;
        if self.zoom <= 1.0 {
            self.pan = Vec2::ZERO;
        }
    }

    /// Moves the image by `delta` screen points.
    pub fn pan_by(&mut self, delta: Vec2) {
        if self.zoom > 1.0 {
            self.pan += delta;
        }
    }
}

/// A magnifier: the area around `at` drawn enlarged in a corner of the view, with a cross.
pub fn magnifier(
    ui: &egui::Ui,
    transform: &ViewTransform,
    texture: (&egui::TextureHandle, [usize; 2]),
    at: Pos2,
) {
    const SIDE: f32 = 150.0;
    const PIXELS: f32 = 30.0;
    let (tex, size) = texture;
    let p = transform.image(at);
    let (w, h) = (size[0] as f32, size[1] as f32);
    let (cx, cy) = (p.x as f32 + 0.5, p.y as f32 + 0.5);
    if cx < 0.0 || cy < 0.0 || cx > w || cy > h {
        return;
    }
    let uv = Rect::from_min_max(
        Pos2::new((cx - PIXELS / 2.0) / w, (cy - PIXELS / 2.0) / h),
        Pos2::new((cx + PIXELS / 2.0) / w, (cy + PIXELS / 2.0) / h),
    );
    let clip = transform.clip;
    // Top-right corner, or top-left when the pointer is there.
    let right = Rect::from_min_size(
        Pos2::new(clip.max.x - SIDE - 8.0, clip.min.y + 8.0),
        Vec2::splat(SIDE),
    );
    let left = Rect::from_min_size(clip.min + Vec2::splat(8.0), Vec2::splat(SIDE));
    let rect = if right.expand(20.0).contains(at) {
        left
    } else {
        right
    };
    let painter = ui.painter_at(clip);
    painter.rect_filled(rect, 2.0, Color32::BLACK);
    painter.image(tex.id(), rect, uv, Color32::WHITE);
    let c = rect.center();
    let stroke = Stroke::new(1.0, Color32::from_rgb(255, 230, 0));
    painter.line_segment([c - Vec2::new(10.0, 0.0), c + Vec2::new(10.0, 0.0)], stroke);
    painter.line_segment([c - Vec2::new(0.0, 10.0), c + Vec2::new(0.0, 10.0)], stroke);
    painter.rect_stroke(
        rect,
        2.0,
        Stroke::new(1.0, Color32::WHITE),
        egui::StrokeKind::Outside,
    );
    painter.text(
        rect.left_bottom() + Vec2::new(4.0, -4.0),
        egui::Align2::LEFT_BOTTOM,
        format!("x {:.1}  y {:.1}", p.x, p.y),
        egui::FontId::monospace(11.0),
        Color32::WHITE,
    );
}
