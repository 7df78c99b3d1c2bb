//! The overlay video of a tracked trial (issue 7): every processed frame with the tracked
//! patches drawn as rotated rectangles (active green, inactive red) and the segment axes
//! (yellow, landmarks as dots) carried by the segments' motion, encoded as MP4 through the
//! FFmpeg libraries: H.264 with libx264 when the system's libavcodec has it, otherwise
//! MPEG-4 part 2.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use ffmpeg_next as ffmpeg;
use image::{GrayImage, Rgb, RgbImage};

use crate::compare::foot_events::landmark_tracks;
use crate::geometry::ImagePoint;
use crate::hybrid::{HybridMeasurement, HybridOverlay};
use crate::io::results::PatchPose;
use crate::job::{Progress, ProgressFn};
use crate::kinematics::{Protocol, Segment};
use crate::tracking::{PatchSpec, Pose};
use crate::video::{FrameSource, VideoError};

/// Colour of an active patch.
pub const ACTIVE_RGB: [u8; 3] = [0, 230, 0];
/// Colour of an inactive patch.
pub const INACTIVE_RGB: [u8; 3] = [240, 30, 30];
/// Colour of a segment axis and its landmarks.
pub const AXIS_RGB: [u8; 3] = [255, 220, 0];
/// Line width of the drawing, pixels.
pub const LINE_WIDTH_PX: f64 = 3.0;

/// What can go wrong writing an overlay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OverlayError {
    /// A frame could not be read.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// The encoder or the muxer failed.
    #[error("cannot encode the overlay ({what}): {reason}: {path}")]
    Encode {
        /// The step that failed.
        what: &'static str,
        /// What FFmpeg said.
        reason: String,
        /// The output file.
        path: PathBuf,
    },
    /// No encoder for H.264 or MPEG-4 part 2 in the system's libavcodec.
    #[error("the FFmpeg libraries have neither libx264 nor an MPEG-4 part 2 encoder")]
    NoEncoder,
    /// The caller cancelled.
    #[error("cancelled")]
    Cancelled,
}

/// Draws a filled disc of `radius` at `(x, y)`.
fn disc(img: &mut RgbImage, x: f64, y: f64, radius: f64, rgb: [u8; 3]) {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let r = radius.ceil() as i64;
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    for py in (cy - r).max(0)..=(cy + r).min(h - 1) {
        for px in (cx - r).max(0)..=(cx + r).min(w - 1) {
            let (dx, dy) = (px as f64 - x, py as f64 - y);
            if dx * dx + dy * dy <= radius * radius {
                img.put_pixel(px as u32, py as u32, Rgb(rgb));
            }
        }
    }
}

/// Draws a line of width [`LINE_WIDTH_PX`] from `a` to `b` (discs along it, every half pixel).
pub fn draw_line(img: &mut RgbImage, a: ImagePoint, b: ImagePoint, rgb: [u8; 3]) {
    draw_line_width(img, a, b, rgb, LINE_WIDTH_PX);
}

/// Draws a line of `width_px` from `a` to `b` (discs along it, every half pixel).
fn draw_line_width(img: &mut RgbImage, a: ImagePoint, b: ImagePoint, rgb: [u8; 3], width_px: f64) {
    let length = a.to(b).length_px();
    if !length.is_finite() || length > 1e5 {
        return;
    }
    let steps = (length * 2.0).ceil().max(1.0) as usize;
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        disc(
            img,
            a.x + (b.x - a.x) * t,
            a.y + (b.y - a.y) * t,
            width_px / 2.0,
            rgb,
        );
    }
}

/// Draws the outline of a patch of `size_px` at `pose` (a rotated rectangle).
pub fn draw_patch(img: &mut RgbImage, pose: Pose, size_px: [u32; 2], rgb: [u8; 3]) {
    let (hw, hh) = (f64::from(size_px[0]) / 2.0, f64::from(size_px[1]) / 2.0);
    let corners =
        [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)].map(|(dx, dy)| pose.point_at(dx, dy));
    for k in 0..4 {
        draw_line(img, corners[k], corners[(k + 1) % 4], rgb);
    }
}

/// Draws one frame's overlay: the patches of `poses` (this frame's rows) with the sizes in
/// `specs`, then the axes between consecutive `axis_points` pairs.
pub fn draw_overlay(
    img: &mut RgbImage,
    specs: &[PatchSpec],
    poses: &[&PatchPose],
    axes: &[(ImagePoint, ImagePoint)],
) {
    for p in poses {
        let Some(spec) = specs.get(p.patch) else {
            continue;
        };
        let pose = Pose {
            center: ImagePoint::new(p.x, p.y),
            angle_deg: p.angle_deg,
        };
        let rgb = if p.active { ACTIVE_RGB } else { INACTIVE_RGB };
        draw_patch(img, pose, spec.size_px, rgb);
    }
    for &(a, b) in axes {
        draw_line(img, a, b, AXIS_RGB);
        disc(img, a.x, a.y, 4.0, AXIS_RGB);
        disc(img, b.x, b.y, 4.0, AXIS_RGB);
    }
}

/// An MP4 writer for RGB frames of one size.
struct Mp4Writer {
    path: PathBuf,
    output: ffmpeg::format::context::Output,
    encoder: ffmpeg::encoder::Video,
    scaler: ffmpeg::software::scaling::Context,
    time_base: ffmpeg::Rational,
    stream_time_base: ffmpeg::Rational,
    width: u32,
    height: u32,
    next_pts: i64,
    codec_name: String,
}

impl Mp4Writer {
    fn fail<'a>(path: &'a Path, what: &'static str) -> impl Fn(ffmpeg::Error) -> OverlayError + 'a {
        move |e| OverlayError::Encode {
            what,
            reason: e.to_string(),
            path: path.to_path_buf(),
        }
    }

    /// Opens `path`; the size is made even (4:2:0 chroma), cutting the last column or row.
    fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, OverlayError> {
        let _ = ffmpeg::init();
        let (width, height) = (width & !1, height & !1);
        let mut output = ffmpeg::format::output(&path).map_err(Self::fail(path, "open"))?;
        let codec = ffmpeg::encoder::find_by_name("libx264")
            .or_else(|| ffmpeg::encoder::find(ffmpeg::codec::Id::MPEG4))
            .ok_or(OverlayError::NoEncoder)?;
        let codec_name = codec.name().to_string();
        let global_header = output
            .format()
            .flags()
            .contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let fps_milli = (fps * 1000.0).round().clamp(1.0, 1e9) as i32;
        let time_base = ffmpeg::Rational(1000, fps_milli);
        let mut stream = output
            .add_stream(codec)
            .map_err(Self::fail(path, "stream"))?;
        let stream_index = stream.index();
        let mut encoder = ffmpeg::codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(Self::fail(path, "encoder"))?;
        encoder.set_width(width);
        encoder.set_height(height);
        encoder.set_format(ffmpeg::format::Pixel::YUV420P);
        encoder.set_time_base(time_base);
        encoder.set_frame_rate(Some(ffmpeg::Rational(fps_milli, 1000)));
        encoder.set_colorspace(ffmpeg::color::Space::BT470BG);
        encoder.set_color_range(ffmpeg::color::Range::MPEG);
        if global_header {
            encoder.set_flags(ffmpeg::codec::Flags::GLOBAL_HEADER);
        }
        let mut options = ffmpeg::Dictionary::new();
        if codec_name == "libx264" {
            options.set("preset", "veryfast");
            options.set("crf", "18");
        } else {
            encoder.set_bit_rate(8_000_000);
            encoder.set_gop(12);
        }
        let encoder = encoder
            .open_with(options)
            .map_err(Self::fail(path, "open encoder"))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(time_base);
        stream.set_avg_frame_rate(ffmpeg::Rational(fps_milli, 1000));
        stream.set_rate(ffmpeg::Rational(fps_milli, 1000));
        output
            .write_header()
            .map_err(Self::fail(path, "write header"))?;
        let stream_time_base = output
            .stream(stream_index)
            .map_or(time_base, |s| s.time_base());
        let scaler = ffmpeg::software::scaling::Context::get(
            ffmpeg::format::Pixel::RGB24,
            width,
            height,
            ffmpeg::format::Pixel::YUV420P,
            width,
            height,
            ffmpeg::software::scaling::Flags::BILINEAR,
        )
        .map_err(Self::fail(path, "scaler"))?;
        Ok(Self {
            path: path.to_path_buf(),
            output,
            encoder,
            scaler,
            time_base,
            stream_time_base,
            width,
            height,
            next_pts: 0,
            codec_name,
        })
    }

    fn drain(&mut self) -> Result<(), OverlayError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            packet.rescale_ts(self.time_base, self.stream_time_base);
            packet
                .write_interleaved(&mut self.output)
                .map_err(Self::fail(&self.path, "write"))?;
        }
        Ok(())
    }

    fn push(&mut self, img: &RgbImage) -> Result<(), OverlayError> {
        let mut rgb =
            ffmpeg::frame::Video::new(ffmpeg::format::Pixel::RGB24, self.width, self.height);
        let stride = rgb.stride(0);
        let row_bytes = self.width as usize * 3;
        let src_stride = img.width() as usize * 3;
        let data = rgb.data_mut(0);
        for y in 0..self.height as usize {
            let src = &img.as_raw()[y * src_stride..y * src_stride + row_bytes];
            data[y * stride..y * stride + row_bytes].copy_from_slice(src);
        }
        let mut yuv = ffmpeg::frame::Video::empty();
        self.scaler
            .run(&rgb, &mut yuv)
            .map_err(Self::fail(&self.path, "convert"))?;
        yuv.set_pts(Some(self.next_pts));
        self.next_pts += 1;
        self.encoder
            .send_frame(&yuv)
            .map_err(Self::fail(&self.path, "encode"))?;
        self.drain()
    }

    fn finish(mut self) -> Result<String, OverlayError> {
        self.encoder
            .send_eof()
            .map_err(Self::fail(&self.path, "flush"))?;
        self.drain()?;
        self.output
            .write_trailer()
            .map_err(Self::fail(&self.path, "write trailer"))?;
        Ok(self.codec_name)
    }
}

/// What [`write_overlay`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct OverlayInfo {
    /// Frames written.
    pub frames: usize,
    /// Encoder used (`libx264` or `mpeg4`).
    pub codec: String,
}

/// Writes the overlay video of `frames` of a tracked trial to `path` (MP4) at `fps`: each
/// frame of `source` with the patches of `poses` (rows of `tracking.csv`) and the axes of
/// `protocol` between the `landmarks` (reference-frame positions) carried by their segments.
///
/// # Errors
/// [`OverlayError`]: a frame that cannot be read, an encoder that fails, cancellation.
#[allow(clippy::too_many_arguments)]
pub fn write_overlay(
    source: &mut dyn FrameSource,
    frames: RangeInclusive<usize>,
    fps: f64,
    protocol: Protocol,
    landmarks: &BTreeMap<String, ImagePoint>,
    specs: &[PatchSpec],
    poses: &[PatchPose],
    path: &Path,
    on_progress: &mut ProgressFn<'_>,
) -> Result<OverlayInfo, OverlayError> {
    let first = *frames.start();
    let total = frames.end().saturating_sub(first) + 1;
    let tracks = landmark_tracks(protocol, landmarks, specs, poses, frames.clone());
    let mut by_frame: Vec<Vec<&PatchPose>> = vec![Vec::new(); total];
    for p in poses {
        if frames.contains(&p.frame) {
            by_frame[p.frame - first].push(p);
        }
    }
    write_frames(source, frames, fps, path, on_progress, &mut |k, _, img| {
        let axes: Vec<(ImagePoint, ImagePoint)> = protocol
            .axes()
            .iter()
            .filter_map(|a| {
                Some((
                    tracks.get(a.from)?.get(k).copied().flatten()?,
                    tracks.get(a.to)?.get(k).copied().flatten()?,
                ))
            })
            .collect();
        draw_overlay(img, specs, &by_frame[k], &axes);
    })
}

/// Writes `frames` of `source` to `path` (MP4) at `fps`, each drawn over by `draw` first:
/// `draw(k, frame, picture)` gets the frame's index in the range, its number and its RGB
/// picture to paint on.
///
/// # Errors
/// [`OverlayError`]: a frame that cannot be read, an encoder that fails, cancellation.
pub fn write_frames(
    source: &mut dyn FrameSource,
    frames: RangeInclusive<usize>,
    fps: f64,
    path: &Path,
    on_progress: &mut ProgressFn<'_>,
    draw: &mut dyn FnMut(usize, usize, &mut RgbImage),
) -> Result<OverlayInfo, OverlayError> {
    let total = frames.end().saturating_sub(*frames.start()) + 1;
    let info = source.info().clone();
    let mut writer = Mp4Writer::create(path, info.width, info.height, fps)?;
    for (k, frame) in frames.enumerate() {
        let mut img = (*source.frame(frame)?.rgb).clone();
        draw(k, frame, &mut img);
        writer.push(&img)?;
        let progress = Progress {
            done: k as u64 + 1,
            total: Some(total as u64),
        };
        if on_progress(progress).is_break() {
            return Err(OverlayError::Cancelled);
        }
    }
    Ok(OverlayInfo {
        frames: total,
        codec: writer.finish()?,
    })
}

/// Colours of a hybrid frame, shared with the GUI's review screen: each segment's axis in its
/// colour (the underwear in the pelvis's, the sock in the foot's), the skeleton yellow, the
/// cut-edge crossings red, the joints white.
pub const PELVIS_RGB: [u8; 3] = [200, 120, 255];
/// Thigh axis and the M1 circle.
pub const THIGH_RGB: [u8; 3] = [80, 170, 255];
/// Shank axis and the M2 circle.
pub const SHANK_RGB: [u8; 3] = [60, 220, 120];
/// Foot axis and the sock.
pub const FOOT_RGB: [u8; 3] = [255, 170, 40];
/// Skeleton pixels.
pub const SKELETON_RGB: [u8; 3] = [255, 235, 0];
/// Where a garment's cut edge meets the skeleton.
pub const CROSSING_RGB: [u8; 3] = [255, 60, 60];
/// Hip, knee and ankle points.
pub const JOINT_RGB: [u8; 3] = [255, 255, 255];

/// Forefoot axis.
pub const FOREFOOT_RGB: [u8; 3] = [255, 90, 90];

/// The colour of a segment's axis (the GUI's too).
pub fn segment_rgb(segment: Segment) -> [u8; 3] {
    match segment {
        Segment::Pelvis => PELVIS_RGB,
        Segment::Thigh => THIGH_RGB,
        Segment::Shank => SHANK_RGB,
        Segment::Foot | Segment::Rearfoot => FOOT_RGB,
        Segment::Forefoot => FOREFOOT_RGB,
    }
}

/// Mixes `rgb` into the pixel at `(x, y)` with weight `alpha` in [0, 1].
fn blend(img: &mut RgbImage, x: u32, y: u32, rgb: [u8; 3], alpha: f64) {
    let p = img.get_pixel_mut(x, y);
    for (c, &t) in p.0.iter_mut().zip(&rgb) {
        *c = (f64::from(*c) * (1.0 - alpha) + f64::from(t) * alpha).round() as u8;
    }
}

/// Draws a circle's outline, one pixel wide (points every half pixel of arc), cut at the
/// picture's edges.
fn draw_circle(img: &mut RgbImage, center: ImagePoint, radius_px: f64, rgb: [u8; 3]) {
    if !(radius_px.is_finite() && radius_px > 0.0 && radius_px < 1e5) {
        return;
    }
    let steps = (radius_px * std::f64::consts::TAU * 2.0).ceil() as usize;
    let (w, h) = (f64::from(img.width()), f64::from(img.height()));
    for k in 0..steps {
        let t = k as f64 / steps as f64 * std::f64::consts::TAU;
        let (x, y) = (
            center.x + radius_px * t.cos(),
            center.y + radius_px * t.sin(),
        );
        if x >= 0.0 && y >= 0.0 && x < w && y < h {
            img.put_pixel(x as u32, y as u32, Rgb(rgb));
        }
    }
}

/// Draws one hybrid frame: `overlay` when given (the garments tinted — underwear, sock, the
/// other garments faintly white —, the skeleton, the M1 and M2 circles, the cut-edge
/// crossings as rings), then the measurement's segment axes and its hip, knee and ankle.
pub fn draw_hybrid_frame(
    img: &mut RgbImage,
    overlay: Option<&HybridOverlay>,
    measurement: &HybridMeasurement,
) {
    if let Some(o) = overlay {
        let (w, h) = img.dimensions();
        let on = |m: &Option<GrayImage>, x: u32, y: u32| {
            m.as_ref()
                .is_some_and(|m| x < m.width() && y < m.height() && m.get_pixel(x, y).0[0] > 127)
        };
        let (gw, gh) = o.garments.dimensions();
        for y in 0..h.min(gh) {
            for x in 0..w.min(gw) {
                if on(&o.sock, x, y) {
                    blend(img, x, y, FOOT_RGB, 0.6);
                } else if on(&o.underwear, x, y) {
                    blend(img, x, y, PELVIS_RGB, 0.6);
                } else if o.garments.get_pixel(x, y).0[0] > 127 {
                    blend(img, x, y, JOINT_RGB, 0.3);
                }
            }
        }
        for &[x, y] in &o.skeleton_px {
            if x < w && y < h {
                img.put_pixel(x, y, Rgb(SKELETON_RGB));
            }
        }
        let about_hip = |c: ImagePoint| {
            measurement
                .hip
                .is_some_and(|p| (p.x - c.x).hypot(p.y - c.y) < 1e-3)
        };
        for c in &o.circles {
            let rgb = if about_hip(c.center) {
                THIGH_RGB
            } else {
                SHANK_RGB
            };
            draw_circle(img, c.center, c.radius_px, rgb);
        }
        for p in &o.intersections {
            draw_circle(img, *p, 6.0, CROSSING_RGB);
            draw_circle(img, *p, 6.5, CROSSING_RGB);
        }
    }
    // Each axis edged in black, so that the foot's shows over the sock tinted its colour.
    for a in &measurement.axes {
        draw_line_width(img, a.from, a.to, [0, 0, 0], LINE_WIDTH_PX + 2.0);
    }
    for a in &measurement.axes {
        draw_line(img, a.from, a.to, segment_rgb(a.segment));
    }
    let joints = [
        measurement.hip,
        measurement.knee_from_thigh.or(measurement.knee_from_shank),
        measurement.ankle,
    ];
    for p in joints.into_iter().flatten() {
        disc(img, p.x, p.y, 4.5, [0, 0, 0]);
        disc(img, p.x, p.y, 3.0, JOINT_RGB);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::session::PatchRole;

    #[test]
    fn patch_outline_is_drawn_where_the_pose_says() {
        let mut img = RgbImage::new(100, 100);
        // A 40×20 patch at (50, 50) turned 90°: its long sides are vertical, at x = 40 and
        // x = 60 from y = 30 to 70.
        let pose = Pose {
            center: ImagePoint::new(50.0, 50.0),
            angle_deg: 90.0,
        };
        draw_patch(&mut img, pose, [40, 20], ACTIVE_RGB);
        assert_eq!(img.get_pixel(40, 50).0, ACTIVE_RGB);
        assert_eq!(img.get_pixel(60, 35).0, ACTIVE_RGB);
        assert_eq!(img.get_pixel(50, 30).0, ACTIVE_RGB);
        assert_eq!(img.get_pixel(50, 50).0, [0, 0, 0], "inside stays");
        assert_eq!(
            img.get_pixel(30, 50).0,
            [0, 0, 0],
            "unturned end is not drawn"
        );
        let specs = [PatchSpec {
            segment: Segment::Shank,
            role: PatchRole::Main,
            center: ImagePoint::new(0.0, 0.0),
            size_px: [10, 10],
            angle_deg: 0.0,
            backup: false,
            late: false,
        }];
        let p = PatchPose {
            frame: 0,
            patch: 0,
            segment: Segment::Shank,
            role: PatchRole::Main,
            x: 20.0,
            y: 20.0,
            angle_deg: 0.0,
            score: 0.3,
            active: false,
        };
        draw_overlay(&mut img, &specs, &[&p], &[]);
        assert_eq!(img.get_pixel(15, 20).0, INACTIVE_RGB);
    }
    #[test]
    fn a_hybrid_frame_shows_its_garments_skeleton_circles_and_axes() {
        use crate::hybrid::{OverlayCircle, SegmentAxis};
        let (w, h) = (60, 60);
        let mut img = RgbImage::from_pixel(w, h, Rgb([100, 100, 100]));
        let mut garments = GrayImage::new(w, h);
        let mut sock = GrayImage::new(w, h);
        for y in 40..50 {
            for x in 10..30 {
                garments.put_pixel(x, y, image::Luma([255]));
                sock.put_pixel(x, y, image::Luma([255]));
            }
            // The far sock: a garment, not the sock used.
            for x in 40..50 {
                garments.put_pixel(x, y, image::Luma([255]));
            }
        }
        let overlay = HybridOverlay {
            garment_threshold: 180,
            garments,
            underwear: None,
            sock: Some(sock),
            skeleton_px: vec![[5, 5], [5, 6]],
            intersections: Vec::new(),
            circles: vec![OverlayCircle {
                center: ImagePoint::new(30.0, 20.0),
                radius_px: 10.0,
            }],
        };
        let mut m = HybridMeasurement::default();
        m.axes.push(SegmentAxis {
            segment: Segment::Thigh,
            from: ImagePoint::new(50.0, 2.0),
            to: ImagePoint::new(50.0, 30.0),
        });
        draw_hybrid_frame(&mut img, Some(&overlay), &m);
        // The sock tinted orange, the far sock faintly white, the rest as it was.
        let [r, g, b] = img.get_pixel(20, 45).0;
        assert!(r > 180 && g > 130 && b < 80, "sock ({r}, {g}, {b})");
        let [r, g, b] = img.get_pixel(45, 45).0;
        assert!(r == g && g == b && r > 120, "far sock ({r}, {g}, {b})");
        assert_eq!(img.get_pixel(35, 55).0, [100, 100, 100]);
        assert_eq!(img.get_pixel(5, 6).0, SKELETON_RGB);
        // The M2 circle (not about a hip) in the shank's colour, through (40, 20).
        assert_eq!(img.get_pixel(39, 20).0, SHANK_RGB);
        assert_eq!(img.get_pixel(50, 15).0, THIGH_RGB);
        // Without the overlay only the axes are drawn.
        let mut plain = RgbImage::from_pixel(w, h, Rgb([100, 100, 100]));
        draw_hybrid_frame(&mut plain, None, &m);
        assert_eq!(plain.get_pixel(20, 45).0, [100, 100, 100]);
        assert_eq!(plain.get_pixel(50, 15).0, THIGH_RGB);
    }
}
