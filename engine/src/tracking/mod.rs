//! Patch tracking: normalised cross-correlation, translation and rotation search, and the
//! trial tracker that turns patch poses into segment poses and joint angles.
//!
//! - [`ncc`]: the correlation coefficient at every position (Lewis 1995), direct or by FFT.
//! - [`search`]: one patch in one frame: translation search, rotation search around the
//!   predicted orientation, then sub-pixel and sub-degree refinement.
//! - [`occlusion`]: which cells of a matched patch something covers.
//! - [`tracker`]: [`track_trial`] runs every patch of a trial through a
//!   [`FrameSource`](crate::video::FrameSource), forward and backward from the reference
//!   frame, with drift control, occlusion handling and the spec's angles.
//!
//! How this improves on the thesis (whole-pixel, whole-degree search with the last match as
//! the next template, which drifts): the template is the reference-frame patch compared with
//! the frame sampled on the patch's current rotated grid, refreshed only when a drift check
//! against the reference agrees (Matthews, Ishikawa & Baker 2004); the pose is refined below
//! a pixel and a degree by Gauss–Newton (Lucas–Kanade) steps; a segment's pose is a score-weighted
//! rigid fit of all its trustworthy patches rather than one active patch, and a patch that
//! disagrees with its segment's best patch is dropped as occluded; so is one whose cells
//! ([`occlusion`]) show that something covers more than half of it, and a partly covered one
//! is refined again on its clear cells. Optionally
//! ([`TrackerParams::mask_background_samples`]) a patch straddling the silhouette's edge is
//! matched on its subject pixels only, from the reference frame's MoG mask.

pub mod ncc;
pub mod occlusion;
pub mod probe;
pub mod search;
pub mod suggest;
pub mod tracker;

pub use search::{lk_refine, search_patch, Pose, Refinement, SearchParams, SearchScratch};
pub use suggest::suggest_patches;
pub use tracker::{
    track_trial, AngleValue, BackgroundCheck, FrameTracking, PatchPose, PatchRole, PatchSpec,
    RigidTransform, SegmentPose, TemplatePolicy, TrackerParams, TrackingReport, TrackingRun,
    TrialSetup,
};

use image::{GrayImage, ImageBuffer, Luma, RgbImage};

use crate::kinematics::Segment;
use crate::segmentation::SegmentationError;
use crate::video::VideoError;

/// A single-channel `f32` image: grey levels (0–255) or correlation scores.
pub type FloatImage = ImageBuffer<Luma<f32>, Vec<f32>>;

/// The BT.601 luma of `rgb` as floats, exactly `float_from_gray(&gray_from_rgb(rgb))`, in
/// one pass and in bands of rows on the rayon pool: the tracker's one whole-frame step per
/// frame, which otherwise ran on one core while the patches used both.
pub fn float_luma_from_rgb(rgb: &RgbImage, dst: &mut FloatImage) {
    use rayon::prelude::*;
    if dst.dimensions() != rgb.dimensions() {
        *dst = FloatImage::new(rgb.width(), rgb.height());
    }
    let band = (rgb.width() as usize * 32).max(1);
    dst.as_mut()
        .par_chunks_mut(band)
        .zip(rgb.as_raw().par_chunks(band * 3))
        .for_each(|(out, src)| {
            for (d, px) in out.iter_mut().zip(src.chunks_exact(3)) {
                *d = f32::from(crate::video::luma_bt601(px));
            }
        });
}

/// Grey levels as `f32`, into a caller-owned buffer (reallocated only when its size differs).
pub fn float_from_gray(gray: &GrayImage, dst: &mut FloatImage) {
    if dst.dimensions() != gray.dimensions() {
        *dst = FloatImage::new(gray.width(), gray.height());
    }
    for (d, &s) in dst.as_mut().iter_mut().zip(gray.as_raw()) {
        *d = f32::from(s);
    }
}

/// What can go wrong while tracking.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// The caller asked to stop.
    #[error("tracking was cancelled")]
    Cancelled,
    /// A template has no contrast: nothing can be matched with it.
    #[error("the patch has no contrast (flat template); place it on textured skin or cloth")]
    FlatTemplate,
    /// A template is larger than the image it is searched in.
    #[error("template {template_w}x{template_h} is larger than the image {image_w}x{image_h}")]
    TemplateLargerThanImage {
        /// Template width, pixels.
        template_w: usize,
        /// Template height, pixels.
        template_h: usize,
        /// Image width, pixels.
        image_w: usize,
        /// Image height, pixels.
        image_h: usize,
    },
    /// The trial setup is unusable as given (the reason says what to fix).
    #[error("bad trial setup: {reason}")]
    BadSetup {
        /// What is wrong.
        reason: String,
    },
    /// A landmark the protocol needs was not given.
    #[error("landmark {name} is missing from the trial (the protocol needs it)")]
    MissingLandmark {
        /// The landmark's name (`GT`, `LE`, …).
        name: String,
    },
    /// A segment the protocol measures has no patch.
    #[error("segment {} has no patch to track", segment.as_str())]
    NoPatchForSegment {
        /// The segment.
        segment: Segment,
    },
    /// The protocol is not tracked by patches (`hybrid` uses the garments).
    #[error("protocol {protocol} is not tracked with patches")]
    UnsupportedProtocol {
        /// The protocol's name.
        protocol: &'static str,
    },
    /// Segmenting the reference frame failed.
    #[error(transparent)]
    Segmentation(#[from] SegmentationError),
    /// Reading a frame failed.
    #[error(transparent)]
    Video(#[from] VideoError),
}

#[cfg(test)]
pub(crate) mod test_util {
    //! Seeded random numbers and smooth synthetic textures for known-answer tests.

    use std::sync::Arc;

    use image::RgbImage;

    use super::FloatImage;
    use crate::video::{Frame, FrameSource, VideoError, VideoInfo};

    /// Frames held in memory, as a [`FrameSource`].
    pub struct VecSource {
        info: VideoInfo,
        times_s: Vec<f64>,
        frames: Vec<Arc<RgbImage>>,
    }

    impl VecSource {
        /// Colour frames at 50 fps.
        pub fn from_rgb(frames: Vec<RgbImage>) -> Self {
            let (w, h) = frames.first().map_or((0, 0), |f| f.dimensions());
            Self {
                info: VideoInfo {
                    frame_count: frames.len(),
                    fps: 50.0,
                    width: w,
                    height: h,
                    codec: "memory".into(),
                    variable_frame_rate: false,
                },
                times_s: (0..frames.len()).map(|i| i as f64 / 50.0).collect(),
                frames: frames.into_iter().map(Arc::new).collect(),
            }
        }

        /// Grey `f32` frames, rounded to 8 bits, as grey RGB.
        pub fn from_float(frames: Vec<FloatImage>) -> Self {
            Self::from_rgb(
                frames
                    .iter()
                    .map(|f| {
                        RgbImage::from_fn(f.width(), f.height(), |x, y| {
                            let v = f.get_pixel(x, y).0[0].round().clamp(0.0, 255.0) as u8;
                            image::Rgb([v, v, v])
                        })
                    })
                    .collect(),
            )
        }
    }

    impl FrameSource for VecSource {
        fn info(&self) -> &VideoInfo {
            &self.info
        }

        fn times_s(&self) -> &[f64] {
            &self.times_s
        }

        fn frame(&mut self, index: usize) -> Result<Frame, VideoError> {
            let rgb = self.frames.get(index).ok_or(VideoError::FrameOutOfRange {
                index,
                frame_count: self.frames.len(),
            })?;
            Ok(Frame {
                index,
                time_s: self.times_s[index],
                rgb: Arc::clone(rgb),
            })
        }
    }

    /// A small linear congruential generator: deterministic test data, no dependency.
    pub struct Lcg(u64);

    impl Lcg {
        pub fn new(seed: u64) -> Self {
            Self(
                seed.wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407),
            )
        }

        pub fn next_u64(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 11
        }

        /// Uniform in [0, 1).
        pub fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 42) as f64
        }

        /// Uniform integer in [0, n).
        pub fn below(&mut self, n: u64) -> u64 {
            self.next_u64() % n.max(1)
        }
    }

    /// Uniform random grey levels in [0, 255).
    pub fn random_image(rng: &mut Lcg, w: u32, h: u32) -> FloatImage {
        FloatImage::from_fn(w, h, |_, _| image::Luma([(rng.unit() * 255.0) as f32]))
    }

    /// A smooth random texture: a sum of Gaussian blobs, defined at any real point.
    pub struct Texture {
        blobs: Vec<(f64, f64, f64, f64)>,
        base: f64,
    }

    impl Texture {
        /// `count` blobs of radius 2.5–6 px over `[0, extent)^2`.
        pub fn new(rng: &mut Lcg, extent: f64, count: usize, base: f64) -> Self {
            let blobs = (0..count)
                .map(|_| {
                    (
                        rng.unit() * extent,
                        rng.unit() * extent,
                        2.5 + rng.unit() * 3.5,
                        (rng.unit() - 0.5) * 160.0,
                    )
                })
                .collect();
            Self { blobs, base }
        }

        /// Grey level at `(x, y)`.
        pub fn at(&self, x: f64, y: f64) -> f64 {
            let mut v = self.base;
            for &(bx, by, r, a) in &self.blobs {
                let d2 = (x - bx).powi(2) + (y - by).powi(2);
                if d2 < 16.0 * r * r {
                    v += a * (-d2 / (2.0 * r * r)).exp();
                }
            }
            v.clamp(0.0, 255.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::video::gray_from_rgb;

    #[test]
    fn float_luma_equals_the_two_step_conversion() {
        // An odd width and more rows than one band, so the bands end mid-image.
        let mut rng = test_util::Lcg::new(17);
        let rgb = RgbImage::from_fn(37, 75, |_, _| {
            image::Rgb([
                rng.below(256) as u8,
                rng.below(256) as u8,
                rng.below(256) as u8,
            ])
        });
        let mut want = FloatImage::new(1, 1);
        float_from_gray(&gray_from_rgb(&rgb), &mut want);
        let mut got = FloatImage::new(3, 3);
        float_luma_from_rgb(&rgb, &mut got);
        assert_eq!(got.dimensions(), (37, 75));
        assert_eq!(got.as_raw(), want.as_raw());
    }
}
