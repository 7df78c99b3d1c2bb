//! Video input: one [`FrameSource`] over video files (FFmpeg) and folders of numbered images.
//!
//! Frames are numbered from 0 in presentation order; a frame's `time_s` is its presentation
//! time relative to frame 0 (`shared/spec/session-format.md`, "Coordinates").
//! [`FrameSource::frame`] is exact random access; reading frames in increasing order streams
//! with bounded memory, and recently decoded frames are kept in a small cache so stepping
//! backwards (backward tracking, scrubbing) does not decode a whole group of pictures per step.

mod cache;
mod ffmpeg;
mod folder;
mod memory;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::{GrayImage, RgbImage};

pub use self::ffmpeg::FfmpegSource;
pub use self::folder::{natural_cmp, ImageFolderSource, IMAGE_EXTENSIONS};
pub use self::memory::MemorySource;

/// Opens a video file or a folder of numbered images.
///
/// `fps` is required for folders (their frames carry no times); for video files it is
/// ignored, since every frame's time is its presentation timestamp.
///
/// # Errors
/// See [`VideoError`]: a missing path, a file that is not a video, an empty folder, images of
/// different sizes, a folder without `fps`.
pub fn open(path: &Path, fps: Option<f64>) -> Result<Box<dyn FrameSource>, VideoError> {
    if path.is_dir() {
        let fps = fps.ok_or_else(|| VideoError::MissingFps {
            path: path.to_path_buf(),
        })?;
        Ok(Box::new(ImageFolderSource::open(path, fps)?))
    } else {
        Ok(Box::new(FfmpegSource::open(path)?))
    }
}

/// One decoded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Frame number, from 0 in presentation order.
    pub index: usize,
    /// Presentation time relative to frame 0, seconds.
    pub time_s: f64,
    /// The picture in 8-bit RGB, full resolution (kept for display).
    pub rgb: Arc<RgbImage>,
}

impl Frame {
    /// The picture as 8-bit luma (ITU-R BT.601 weights), for processing.
    pub fn gray(&self) -> GrayImage {
        gray_from_rgb(&self.rgb)
    }
}

/// Luma from RGB with BT.601 weights, rounded.
pub fn gray_from_rgb(rgb: &RgbImage) -> GrayImage {
    let mut gray = GrayImage::new(rgb.width(), rgb.height());
    for (dst, src) in gray.as_mut().iter_mut().zip(rgb.as_raw().chunks_exact(3)) {
        *dst = luma_bt601(src);
    }
    gray
}

/// The luma of one RGB pixel (its first three bytes), BT.601 weights, rounded.
pub fn luma_bt601(rgb: &[u8]) -> u8 {
    let y = 299 * u32::from(rgb[0]) + 587 * u32::from(rgb[1]) + 114 * u32::from(rgb[2]);
    ((y + 500) / 1000) as u8
}

/// What is known about a source before decoding it.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoInfo {
    /// Number of frames.
    pub frame_count: usize,
    /// Nominal frame rate, frames per second (the container's, or the session's for folders).
    pub fps: f64,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Codec name (`vp9`, `h264`, …), or the image format for folders (`png`, …).
    pub codec: String,
    /// True when the frame intervals are not all equal to `1 / fps` (within half a tick).
    pub variable_frame_rate: bool,
}

/// Anything frames can be read from: a video file or a folder of numbered images.
pub trait FrameSource: Send {
    /// Frame count, rate, size, codec.
    fn info(&self) -> &VideoInfo;

    /// Presentation time of every frame relative to frame 0, seconds (`times_s()[n]` is frame n's).
    fn times_s(&self) -> &[f64];

    /// Frame `index`, exactly (not the nearest key frame).
    ///
    /// # Errors
    /// [`VideoError::FrameOutOfRange`] past the end; decoding errors as they come.
    fn frame(&mut self, index: usize) -> Result<Frame, VideoError>;

    /// Frames `indices`, in order, each as [`FrameSource::frame`] gives it. A source whose
    /// frames decode independently (a folder of images) decodes them at once on the rayon
    /// pool; the default reads them one by one.
    fn frames(&mut self, indices: std::ops::Range<usize>) -> Vec<Result<Frame, VideoError>> {
        indices.map(|i| self.frame(i)).collect()
    }
}

/// What can go wrong reading frames. The path, where there is one, is given last.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VideoError {
    /// The file or folder does not exist.
    #[error("no such file or folder: {path}")]
    NotFound {
        /// The path asked for.
        path: PathBuf,
    },
    /// The file is not a video FFmpeg can read (not a video, truncated, unknown container).
    #[error("not a readable video ({reason}): {path}")]
    NotAVideo {
        /// What FFmpeg or the probe said.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// The file holds no video stream.
    #[error("the file has no video stream: {path}")]
    NoVideoStream {
        /// The file.
        path: PathBuf,
    },
    /// A folder holds no image files with a number in their name.
    #[error("the folder holds no numbered image files (PNG, JPEG, TIFF, BMP): {path}")]
    EmptyFolder {
        /// The folder.
        path: PathBuf,
    },
    /// An image folder needs the frame rate from the session.
    #[error("an image folder needs a frame rate (`fps` in the session): {path}")]
    MissingFps {
        /// The folder.
        path: PathBuf,
    },
    /// The frame rate given is not a positive finite number.
    #[error("frame rate must be positive, got {fps}")]
    BadFps {
        /// The rate given.
        fps: f64,
    },
    /// Images of one folder differ in size.
    #[error(
        "image {found_w}x{found_h} differs from the first image's {first_w}x{first_h}: {path}"
    )]
    SizeMismatch {
        /// Width of the first image.
        first_w: u32,
        /// Height of the first image.
        first_h: u32,
        /// Width of this image.
        found_w: u32,
        /// Height of this image.
        found_h: u32,
        /// The odd image.
        path: PathBuf,
    },
    /// An image file could not be decoded.
    #[error("cannot decode image ({reason}): {path}")]
    BadImage {
        /// What the decoder said.
        reason: String,
        /// The image.
        path: PathBuf,
    },
    /// The frame asked for does not exist.
    #[error("frame {index} does not exist (the source has {frame_count} frames)")]
    FrameOutOfRange {
        /// The frame asked for.
        index: usize,
        /// Frames in the source.
        frame_count: usize,
    },
    /// FFmpeg failed while decoding.
    #[error("decoding failed at frame {index} ({reason}): {path}")]
    Decode {
        /// The frame being decoded.
        index: usize,
        /// What FFmpeg said.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// Reading the disk failed.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The underlying error.
        source: std::io::Error,
        /// The path.
        path: PathBuf,
    },
}
