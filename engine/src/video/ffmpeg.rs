//! Video files through the FFmpeg libraries (`ffmpeg-next` over the system's libav*).
//!
//! On open, the demuxer is read once without decoding to build an index of every video
//! packet's presentation timestamp (PTS) and key-frame flag.
//! Sorting the PTS gives presentation order, so frame `n` is the `n`-th smallest PTS, also
//! for H.264 with B-frames where decode order differs from display order.
//! [`FfmpegSource::frame`] then either continues decoding forward, or seeks to the last key
//! frame at or before the target, flushes the decoder and decodes forward to the exact PTS.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use ffmpeg_next as ffmpeg;
use ffmpeg_next::Rescale as _;
use image::RgbImage;

use super::cache::FrameCache;
use super::{Frame, FrameSource, VideoError, VideoInfo};

/// Memory the cache of decoded frames may use, bytes.
const CACHE_BUDGET_BYTES: usize = 256 * 1024 * 1024;

/// A video file decoded with FFmpeg.
pub struct FfmpegSource {
    path: PathBuf,
    input: ffmpeg::format::context::Input,
    stream_index: usize,
    time_base: ffmpeg::Rational,
    decoder: ffmpeg::decoder::Video,
    converter: Option<Converter>,
    /// Presentation timestamps in stream time-base ticks, sorted: frame `n` has `pts[n]`.
    pts: Vec<i64>,
    /// Frame indices of the key frames, sorted.
    key_frames: Vec<usize>,
    times_s: Vec<f64>,
    info: VideoInfo,
    cache: FrameCache,
    /// The frame the decoder will give next if we keep feeding it, when known.
    next_index: Option<usize>,
    eof_sent: bool,
    decoded: ffmpeg::frame::Video,
}

/// Conversion of decoded frames to RGB24 through an FFmpeg filter graph.
///
/// The graph's `scale` filter reads each frame's colour matrix and range (BT.709 vs BT.601,
/// limited vs full), exactly as the `ffmpeg` command line does; a bare swscale context would
/// assume BT.601 and shift the colours of HD video.
struct Converter {
    graph: ffmpeg::filter::Graph,
    src: (ffmpeg::format::Pixel, u32, u32),
}

impl Converter {
    fn new(src: (ffmpeg::format::Pixel, u32, u32)) -> Result<Self, ffmpeg::Error> {
        let pix_fmt = src
            .0
            .descriptor()
            .map(|d| d.name())
            .ok_or(ffmpeg::Error::InvalidData)?;
        let args = format!(
            "video_size={}x{}:pix_fmt={pix_fmt}:time_base=1/1:pixel_aspect=1/1",
            src.1, src.2
        );
        let mut graph = ffmpeg::filter::Graph::new();
        let buffer = ffmpeg::filter::find("buffer").ok_or(ffmpeg::Error::FilterNotFound)?;
        let sink = ffmpeg::filter::find("buffersink").ok_or(ffmpeg::Error::FilterNotFound)?;
        graph.add(&buffer, "in", &args)?;
        graph.add(&sink, "out", "")?;
        graph
            .get("out")
            .ok_or(ffmpeg::Error::FilterNotFound)?
            .set_pixel_format(ffmpeg::format::Pixel::RGB24);
        graph
            .output("in", 0)?
            .input("out", 0)?
            .parse("scale=flags=bicubic,format=rgb24")?;
        graph.validate()?;
        Ok(Self { graph, src })
    }

    fn run(
        &mut self,
        frame: &ffmpeg::frame::Video,
        rgb: &mut ffmpeg::frame::Video,
    ) -> Result<(), ffmpeg::Error> {
        self.graph
            .get("in")
            .ok_or(ffmpeg::Error::FilterNotFound)?
            .source()
            .add(frame)?;
        self.graph
            .get("out")
            .ok_or(ffmpeg::Error::FilterNotFound)?
            .sink()
            .frame(rgb)
    }
}

fn init_ffmpeg() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // Registration is a no-op on FFmpeg >= 4 and cannot fail there.
        let _ = ffmpeg::init();
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
    });
}

/// Index of a file's video stream, built by demuxing without decoding.
struct PacketIndex {
    pts: Vec<i64>,
    key_frames: Vec<usize>,
}

fn not_a_video(path: &Path, e: impl std::fmt::Display) -> VideoError {
    VideoError::NotAVideo {
        reason: e.to_string(),
        path: path.to_path_buf(),
    }
}

fn open_input(path: &Path) -> Result<ffmpeg::format::context::Input, VideoError> {
    init_ffmpeg();
    if !path.exists() {
        return Err(VideoError::NotFound {
            path: path.to_path_buf(),
        });
    }
    ffmpeg::format::input(&path).map_err(|e| not_a_video(path, e))
}

fn build_index(path: &Path, stream_index: usize) -> Result<PacketIndex, VideoError> {
    let mut input = open_input(path)?;
    let mut entries: Vec<(i64, bool)> = Vec::new();
    let mut packet = ffmpeg::Packet::empty();
    loop {
        match packet.read(&mut input) {
            Ok(()) => {}
            Err(ffmpeg::Error::Eof) => break,
            // A demuxer can resync past one corrupt packet.
            Err(ffmpeg::Error::InvalidData) => continue,
            // Anything else (a truncated file, an I/O error) ends the stream here.
            Err(_) => break,
        }
        if packet.stream() != stream_index {
            continue;
        }
        if let Some(ts) = packet.pts().or(packet.dts()) {
            entries.push((ts, packet.is_key()));
        }
    }
    entries.sort_by_key(|&(ts, _)| ts);
    entries.dedup_by_key(|e| e.0);
    let key_frames = entries
        .iter()
        .enumerate()
        .filter_map(|(i, &(_, key))| key.then_some(i))
        .collect();
    Ok(PacketIndex {
        pts: entries.into_iter().map(|(ts, _)| ts).collect(),
        key_frames,
    })
}

fn rational_f64(r: ffmpeg::Rational) -> Option<f64> {
    (r.numerator() > 0 && r.denominator() > 0)
        .then(|| f64::from(r.numerator()) / f64::from(r.denominator()))
}

/// True when frame intervals differ from their median by more than 5 % (or 2 time-base
/// ticks, whichever is larger, so millisecond-rounded timestamps do not count).
pub(crate) fn is_variable_rate(times_s: &[f64], tick_s: f64) -> bool {
    let mut intervals: Vec<f64> = times_s.windows(2).map(|w| w[1] - w[0]).collect();
    if intervals.len() < 2 {
        return false;
    }
    intervals.sort_by(f64::total_cmp);
    let median = intervals[intervals.len() / 2];
    let tolerance = (0.05 * median).max(2.0 * tick_s);
    intervals.iter().any(|&d| (d - median).abs() > tolerance)
}

impl FfmpegSource {
    /// Opens a video file and indexes its frames.
    ///
    /// # Errors
    /// [`VideoError::NotFound`], [`VideoError::NotAVideo`] (not a video, truncated beyond use,
    /// no decodable frame), [`VideoError::NoVideoStream`].
    pub fn open(path: &Path) -> Result<Self, VideoError> {
        let input = open_input(path)?;
        let stream = input
            .streams()
            .best(ffmpeg::media::Type::Video)
            .ok_or_else(|| VideoError::NoVideoStream {
                path: path.to_path_buf(),
            })?;
        let stream_index = stream.index();
        let time_base = stream.time_base();
        let nominal_fps = rational_f64(stream.avg_frame_rate()).or(rational_f64(stream.rate()));
        let mut context = ffmpeg::codec::context::Context::from_parameters(stream.parameters())
            .map_err(|e| not_a_video(path, e))?;
        context.set_threading(ffmpeg::codec::threading::Config {
            kind: ffmpeg::codec::threading::Type::Frame,
            count: 0,
            ..Default::default()
        });
        let codec = context.id().name().to_string();
        let decoder = context
            .decoder()
            .video()
            .map_err(|e| not_a_video(path, format!("no decoder for codec {codec:?}: {e}")))?;
        let (width, height) = (decoder.width(), decoder.height());
        if width == 0 || height == 0 {
            return Err(not_a_video(path, "video stream has no frame size"));
        }

        let index = build_index(path, stream_index)?;
        if index.pts.is_empty() {
            return Err(not_a_video(path, "no video frames in the file"));
        }
        let tick_s = rational_f64(time_base).unwrap_or(0.0);
        let first = index.pts[0];
        let times_s: Vec<f64> = index
            .pts
            .iter()
            .map(|&ts| (ts - first) as f64 * tick_s)
            .collect();
        let variable_frame_rate = is_variable_rate(&times_s, tick_s);
        let measured_fps = match times_s.last() {
            Some(&last) if last > 0.0 => Some((times_s.len() - 1) as f64 / last),
            _ => None,
        };
        let fps = if variable_frame_rate {
            measured_fps.or(nominal_fps)
        } else {
            nominal_fps.or(measured_fps)
        }
        .unwrap_or(0.0);
        let frame_bytes = width as usize * height as usize * 3;
        let info = VideoInfo {
            frame_count: index.pts.len(),
            fps,
            width,
            height,
            codec,
            variable_frame_rate,
        };
        Ok(Self {
            path: path.to_path_buf(),
            input,
            stream_index,
            time_base,
            decoder,
            converter: None,
            pts: index.pts,
            key_frames: index.key_frames,
            times_s,
            info,
            cache: FrameCache::with_budget(CACHE_BUDGET_BYTES, frame_bytes),
            next_index: Some(0),
            eof_sent: false,
            decoded: ffmpeg::frame::Video::empty(),
        })
    }

    /// The frame index of a decoded frame's timestamp.
    fn index_of(&self, ts: i64) -> Option<usize> {
        self.pts.binary_search(&ts).ok()
    }

    fn decode_error(&self, index: usize, reason: impl std::fmt::Display) -> VideoError {
        VideoError::Decode {
            index,
            reason: reason.to_string(),
            path: self.path.clone(),
        }
    }

    /// The last key frame at or before frame `index` (frame 0 when the index has none).
    fn key_frame_before(&self, index: usize) -> usize {
        match self.key_frames.binary_search(&index) {
            Ok(i) => self.key_frames[i],
            Err(0) => 0,
            Err(i) => self.key_frames[i - 1],
        }
    }

    /// Seeks the demuxer so that decoding resumes at key frame `key` (or earlier).
    fn seek_to(&mut self, key: usize) -> Result<(), VideoError> {
        if key == 0 {
            // Reopening is the one seek every demuxer gets right.
            self.input = open_input(&self.path)?;
        } else {
            let pts = self.pts[key];
            let ts_us = pts.rescale(self.time_base, ffmpeg::rescale::TIME_BASE);
            // Half a frame of slack so rounding never sends us to the key frame before.
            let slack_us = ((self.pts[key] - self.pts[key - 1]) / 2)
                .rescale(self.time_base, ffmpeg::rescale::TIME_BASE)
                .max(0);
            self.input
                .seek(ts_us, ..ts_us + slack_us)
                .map_err(|e| self.decode_error(key, format!("seek failed: {e}")))?;
        }
        self.decoder.flush();
        self.eof_sent = false;
        self.next_index = None;
        Ok(())
    }

    fn rgb_from_decoded(&mut self) -> Result<RgbImage, ffmpeg::Error> {
        let src = (
            self.decoded.format(),
            self.decoded.width(),
            self.decoded.height(),
        );
        if self.converter.as_ref().map(|c| c.src) != Some(src) {
            self.converter = Some(Converter::new(src)?);
        }
        let mut rgb = ffmpeg::frame::Video::empty();
        if let Some(converter) = self.converter.as_mut() {
            converter.run(&self.decoded, &mut rgb)?;
        }
        let (width, height) = (rgb.width(), rgb.height());
        if (width, height) != (self.info.width, self.info.height) {
            return Err(ffmpeg::Error::InvalidData);
        }
        let stride = rgb.stride(0);
        let data = rgb.data(0);
        let row_bytes = width as usize * 3;
        let mut buf = Vec::with_capacity(row_bytes * height as usize);
        for row in 0..height as usize {
            buf.extend_from_slice(&data[row * stride..row * stride + row_bytes]);
        }
        RgbImage::from_raw(width, height, buf).ok_or(ffmpeg::Error::InvalidData)
    }

    /// Feeds the decoder until it outputs frame `target`, caching what it outputs on the way.
    ///
    /// Returns `Ok(None)` when the decoder went past `target` without producing it (the
    /// seek landed too late) so the caller can seek earlier.
    fn decode_until(&mut self, target: usize) -> Result<Option<Frame>, VideoError> {
        let mut packet = ffmpeg::Packet::empty();
        loop {
            // Drain what the decoder has ready.
            loop {
                match self.decoder.receive_frame(&mut self.decoded) {
                    Ok(()) => {}
                    Err(ffmpeg::Error::Eof) => {
                        self.next_index = Some(self.pts.len());
                        return Err(self.decode_error(
                            target,
                            "the stream ended before this frame (truncated or corrupt file?)",
                        ));
                    }
                    Err(_) => break, // EAGAIN: needs more input.
                }
                let Some(ts) = self.decoded.timestamp().or(self.decoded.pts()) else {
                    continue;
                };
                let Some(index) = self.index_of(ts) else {
                    continue;
                };
                let rgb = self
                    .rgb_from_decoded()
                    .map_err(|e| self.decode_error(index, e))?;
                let frame = Frame {
                    index,
                    time_s: self.times_s[index],
                    rgb: Arc::new(rgb),
                };
                self.cache.insert(frame.clone());
                self.next_index = Some(index + 1);
                match index.cmp(&target) {
                    std::cmp::Ordering::Equal => return Ok(Some(frame)),
                    std::cmp::Ordering::Greater => return Ok(None),
                    std::cmp::Ordering::Less => {}
                }
            }
            if self.eof_sent {
                return Err(self.decode_error(target, "decoder stalled after end of stream"));
            }
            // Feed one more packet of our stream.
            match packet.read(&mut self.input) {
                Ok(()) => {
                    if packet.stream() == self.stream_index {
                        // A corrupt packet loses its frame; the frame asked for may still come.
                        let _ = self.decoder.send_packet(&packet);
                    }
                }
                Err(ffmpeg::Error::InvalidData) => {}
                Err(_) => {
                    // End of file (or a truncated one): drain the decoder.
                    let _ = self.decoder.send_eof();
                    self.eof_sent = true;
                }
            }
        }
    }
}

impl FrameSource for FfmpegSource {
    fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    fn frame(&mut self, index: usize) -> Result<Frame, VideoError> {
        if index >= self.pts.len() {
            return Err(VideoError::FrameOutOfRange {
                index,
                frame_count: self.pts.len(),
            });
        }
        if let Some(frame) = self.cache.get(index) {
            return Ok(frame);
        }
        let key = self.key_frame_before(index);
        let keep_going = matches!(self.next_index, Some(next) if next <= index && key <= next);
        if !keep_going {
            self.seek_to(key)?;
        }
        if let Some(frame) = self.decode_until(index)? {
            return Ok(frame);
        }
        // The seek landed after the frame: walk back one key frame at a time, then from 0.
        let mut key = key;
        loop {
            key = if key == 0 {
                return Err(self.decode_error(index, "frame not found after seeking"));
            } else {
                self.key_frame_before(key - 1)
            };
            self.seek_to(key)?;
            if let Some(frame) = self.decode_until(index)? {
                return Ok(frame);
            }
        }
    }
}
