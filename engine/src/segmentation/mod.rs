//! Foreground segmentation: which pixels belong to the moving subject.
//!
//! - [`mog`]: the per-pixel Mixture of Gaussians of Stauffer & Grimson (1999), grey or colour,
//!   initialised from a temporal median of the clip so that a subject already in view in the
//!   first frame is foreground from the start.
//! - [`cleanup`]: small-blob removal and hole filling of the masks.
//! - [`exposure`]: a frame's exposure gain against the background, and the background's
//!   median taken over frames brought to one exposure.
//!
//! Masks are [`GrayImage`](image::GrayImage)s with [`FOREGROUND`] (255) on the subject and
//! [`BACKGROUND`] (0) elsewhere.

pub mod cleanup;
pub mod exposure;
pub mod mog;
pub(crate) mod runs;

pub use cleanup::{clean_mask, fill_holes, remove_small_blobs};
pub use exposure::{exposure_matched_median_rgb, gain_across};
pub use mog::{
    background_from_source, temporal_median_gray, temporal_median_rgb, MogModel, MogParams,
};

use crate::video::VideoError;

/// Mask value of a foreground pixel.
pub const FOREGROUND: u8 = 255;

/// Mask value of a background pixel.
pub const BACKGROUND: u8 = 0;

/// What can go wrong while segmenting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentationError {
    /// A frame's size differs from the model's.
    #[error("frame {found_w}x{found_h} differs from the model's {model_w}x{model_h}")]
    SizeMismatch {
        /// Model width, pixels.
        model_w: u32,
        /// Model height, pixels.
        model_h: u32,
        /// Frame width, pixels.
        found_w: u32,
        /// Frame height, pixels.
        found_h: u32,
    },
    /// A grey frame was given to a colour model or the other way round.
    #[error("the model has {model} channel(s), the frame {found}")]
    ChannelMismatch {
        /// Channels of the model.
        model: usize,
        /// Channels of the frame.
        found: usize,
    },
    /// No frames were given to build a background from.
    #[error("no frames to build the background from")]
    NoFrames,
    /// A parameter is out of its range (the message says which and why).
    #[error("bad segmentation parameter: {reason}")]
    BadParams {
        /// What is wrong.
        reason: String,
    },
    /// Reading a frame failed.
    #[error(transparent)]
    Video(#[from] VideoError),
}
