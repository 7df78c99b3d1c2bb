//! The overlay video of a tracked trial (issue 7): every processed frame with the tracked
//! patches drawn as rotated rectangles (active green, inactive red) and the segment axes
//! (yellow, landmarks as dots) carried by the segments' motion, encoded as MP4 through the
//! FFmpeg libraries: H.264 with libx264 when the system's libavcodec has it, otherwise
//! MPEG-4 part 2.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use ffmpeg_next as ffmpeg;
use image::{Rgb, RgbImage};

use crate::compare::foot_events::landmark_tracks;
use crate::geometry::ImagePoint;
use crate::io::results::PatchPose;
use crate::job::{Progress, ProgressFn};
use crate::kinematics::Protocol;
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
            LINE_WIDTH_PX / 2.0,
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
    let info = source.info().clone();
    let mut writer = Mp4Writer::create(path, info.width, info.height, fps)?;
    for (k, frame) in frames.clone().enumerate() {
        let mut img = (*source.frame(frame)?.rgb).clone();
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
        draw_overlay(&mut img, specs, &by_frame[k], &axes);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::session::PatchRole;
    use crate::kinematics::Segment;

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
}
