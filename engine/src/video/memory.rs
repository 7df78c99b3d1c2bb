//! Frames held in memory as a [`FrameSource`]: rendered sequences, tests, benchmarks.

use std::sync::Arc;

use image::RgbImage;

use super::{Frame, FrameSource, VideoError, VideoInfo};

/// Frames held in memory as a [`FrameSource`] (rendered sequences, tests).
pub struct MemorySource {
    info: VideoInfo,
    times_s: Vec<f64>,
    frames: Vec<Arc<RgbImage>>,
}

impl MemorySource {
    /// A source of `frames` at a constant `fps`.
    ///
    /// # Panics
    /// If `frames` is empty or the frames differ in size.
    pub fn new(frames: Vec<RgbImage>, fps: f64) -> Self {
        Self::from_shared(frames.into_iter().map(Arc::new).collect(), fps)
    }

    /// A source of shared `frames` at a constant `fps`.
    ///
    /// # Panics
    /// If `frames` is empty or the frames differ in size.
    pub fn from_shared(frames: Vec<Arc<RgbImage>>, fps: f64) -> Self {
        let (width, height) = frames[0].dimensions();
        assert!(frames.iter().all(|f| f.dimensions() == (width, height)));
        Self {
            info: VideoInfo {
                frame_count: frames.len(),
                fps,
                width,
                height,
                codec: "synthetic".to_owned(),
                variable_frame_rate: false,
            },
            times_s: (0..frames.len()).map(|i| i as f64 / fps).collect(),
            frames,
        }
    }
}

impl FrameSource for MemorySource {
    fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    fn frame(&mut self, index: usize) -> Result<Frame, VideoError> {
        let rgb = self
            .frames
            .get(index)
            .ok_or(VideoError::FrameOutOfRange {
                index,
                frame_count: self.frames.len(),
            })?
            .clone();
        Ok(Frame {
            index,
            time_s: self.times_s[index],
            rgb,
        })
    }
}
