//! The `hybrid` protocol (thesis, chapter 7): white high-cut underwear and white ankle socks
//! worn as "segmental markers", combined with the silhouette's skeleton and the subject's
//! measurements M1 (hip to femoral condyle) and M2 (condyle to the sock's edge).
//!
//! Per frame ([`measure_hybrid_frame`]), from the grey picture and a foreground mask (its
//! one-pixel seams bridged):
//! 1. garments: foreground pixels whose white level (twice the darkest channel less the
//!    brightest, [`white_level_at_unit_gain`]: skin, however pale, is dark in blue) is over
//!    Otsu's threshold of the foreground's histogram of it (or
//!    [`HybridParams::garment_threshold`]), opened by the 3 x 3 square (no
//!    one- or two-pixel lines of lit edges), labelled into 8-connected blobs;
//!    then, where the skin (or the white) holds a second, clearly darker population (the
//!    far leg in the near one's shade, [`ops::darker_mode_valley`]), its thick blobs are
//!    taken out of the silhouette and the far sock out of the garments;
//! 2. socks: the blobs near the lowest garment pixel; the sock of the leg in focus is picked
//!    over the trial by its visibility ([`measure_hybrid_trial`]), or by a hint;
//! 3. underwear: the blobs around the height the sock and M1 + M2 predict, merged by their
//!    convex hull when the arm splits them;
//! 4. the Zhang–Suen skeleton of the silhouette; Roberts edges of the garments, of which the
//!    "cut" edges (those against skin) are kept; their intersections with the skeleton give
//!    the hip (underwear's lower edge) and the ankle (sock's top), a hidden hip being estimated
//!    on the hull's edge;
//! 5. thigh: hip to where a circle of radius M1 about the hip meets the skeleton (a segment
//!    the skeleton runs along, not an arm's branch); shank: where a circle of radius M2 about
//!    the ankle meets the skeleton, to the ankle; each one's direction is then a consensus
//!    line through the skeleton's straight middle part, away from the knee's bend; pelvis:
//!    a consensus line through the underwear's own upper edge; foot: a line fitted to the
//!    rear part of the sock's lower edge;
//! 6. the spec's angles from [`SegmentThetas::angle_deg`]; over a trial, a segment angle
//!    that jumps away from its neighbours in time ([`OUTLIER_MAX_DEVIATION_DEG`]) is left
//!    empty, like anything that could not be measured: no number is ever filled in.
//!
//! All of it works on the foreground's bounding box. [`measure_hybrid_trial`] reads and
//! segments frames in order, one batch ahead, on the calling thread while rayon's pool
//! analyses the batch before; only the following of the socks is sequential.
//!
//! [`render`] draws synthetic side-view walkers with known angles, for tests and demos.

pub mod ops;
pub mod render;

use std::sync::Arc;

use rayon::prelude::*;

use image::{GrayImage, Luma, RgbImage};

use crate::geometry::{
    theta_deg, walk_from_image, ImagePoint, ImageVector, WalkVector, WalkingDirection,
};
use crate::io::session::Anthropometrics;
use crate::job::{Progress, ProgressFn};
use crate::kinematics::{Angle, Segment, SegmentThetas};
use crate::segmentation::exposure::is_unit_gain;
use crate::segmentation::runs::label_runs;
use crate::video::{Frame, FrameSource, VideoError};

/// The exposure gain of a frame against a background; it moved to [`crate::segmentation`],
/// where the background is made, and stays reachable here.
pub use crate::segmentation::gain_across;

use self::ops::{
    circle_curve_intersections, convex_hull, fill_convex_polygon, fit_line_robust, inner_boundary,
    label_components, otsu_threshold_masked, touching_points, zhang_suen_thin, Labels, ON,
};

/// What can go wrong measuring with the hybrid protocol.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HybridError {
    /// An anthropometric measurement the protocol needs is missing or not positive.
    #[error("the hybrid protocol needs {name} (mm, positive); got {value:?}")]
    MissingMeasurement {
        /// `m1_hip_to_condyle` or `m2_condyle_to_sock`.
        name: &'static str,
        /// What the session held.
        value: Option<f64>,
    },
    /// The image scale is missing, zero, negative or not finite.
    #[error("the hybrid protocol needs a calibration scale in mm per pixel; got {mm_per_px}")]
    InvalidScale {
        /// The scale given.
        mm_per_px: f64,
    },
    /// The foreground mask does not have the frame's size.
    #[error("foreground mask is {mask_width}x{mask_height} px but the frame is {frame_width}x{frame_height} px")]
    MaskSize {
        /// Mask width, pixels.
        mask_width: u32,
        /// Mask height, pixels.
        mask_height: u32,
        /// Frame width, pixels.
        frame_width: u32,
        /// Frame height, pixels.
        frame_height: u32,
    },
    /// The requested frame range is empty or past the end of the video.
    #[error("frame range {first}..{end} is empty or past the video's {frame_count} frames")]
    FrameRange {
        /// First frame asked for.
        first: usize,
        /// One past the last frame asked for.
        end: usize,
        /// Frames in the video.
        frame_count: usize,
    },
    /// Reading a frame failed.
    #[error("reading frame {frame}: {source}")]
    Video {
        /// The frame.
        frame: usize,
        /// What the video reader said.
        source: VideoError,
    },
    /// The progress callback asked to stop.
    #[error("cancelled")]
    Cancelled,
}

/// The subject and camera facts the protocol needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HybridSetup {
    /// Direction of progression in the image.
    pub direction: WalkingDirection,
    /// Image scale in the walking plane, millimetres per pixel (from calibration).
    pub mm_per_px: f64,
    /// M1: the underwear's high cut (hip) to the femoral condyle, millimetres.
    pub m1_hip_to_condyle_mm: f64,
    /// M2: the femoral condyle to the edge of the ankle sock, millimetres.
    pub m2_condyle_to_sock_mm: f64,
}

impl HybridSetup {
    /// A setup from the session's `anthropometrics_mm` and a calibration scale.
    ///
    /// # Errors
    /// [`HybridError::MissingMeasurement`] without a positive M1 or M2,
    /// [`HybridError::InvalidScale`] for a scale that is not a positive finite number.
    pub fn from_anthropometrics(
        anthropometrics: &Anthropometrics,
        mm_per_px: f64,
        direction: WalkingDirection,
    ) -> Result<Self, HybridError> {
        let need = |name, value: Option<f64>| match value {
            Some(v) if v.is_finite() && v > 0.0 => Ok(v),
            _ => Err(HybridError::MissingMeasurement { name, value }),
        };
        let setup = Self {
            direction,
            mm_per_px,
            m1_hip_to_condyle_mm: need("m1_hip_to_condyle", anthropometrics.m1_hip_to_condyle)?,
            m2_condyle_to_sock_mm: need("m2_condyle_to_sock", anthropometrics.m2_condyle_to_sock)?,
        };
        setup.validate()?;
        Ok(setup)
    }

    /// M1 in pixels.
    pub fn m1_px(&self) -> f64 {
        self.m1_hip_to_condyle_mm / self.mm_per_px
    }

    /// M2 in pixels.
    pub fn m2_px(&self) -> f64 {
        self.m2_condyle_to_sock_mm / self.mm_per_px
    }

    fn validate(&self) -> Result<(), HybridError> {
        if !(self.mm_per_px.is_finite() && self.mm_per_px > 0.0) {
            return Err(HybridError::InvalidScale {
                mm_per_px: self.mm_per_px,
            });
        }
        for (name, v) in [
            ("m1_hip_to_condyle", self.m1_hip_to_condyle_mm),
            ("m2_condyle_to_sock", self.m2_condyle_to_sock_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(HybridError::MissingMeasurement {
                    name,
                    value: Some(v),
                });
            }
        }
        Ok(())
    }
}

/// Settings of the hybrid measurement. Fractions of the "leg length" are of M1 + M2 in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HybridParams {
    /// Garments are foreground pixels whose white level is over this one (for a neutral
    /// pixel, its grey level; see [`white_level_at_unit_gain`]; the grey level itself where
    /// the colour is not given); `None` (default): Otsu's threshold of the foreground
    /// pixels' histogram, frame by frame.
    pub garment_threshold: Option<u8>,
    /// Garment blobs smaller than this are noise, pixels (default 30).
    pub min_garment_area_px: usize,
    /// A blob is a sock when its centroid is within this fraction of the leg length above the
    /// lowest garment pixel (default 0.4).
    pub sock_band_fraction: f64,
    /// Underwear blobs have their centroid this far above the ankle, as fractions of the leg
    /// length, `[nearest, farthest]` (default `[0.5, 1.35]`): the expected height from the sock
    /// and the known segment lengths.
    pub underwear_height_fraction: [f64; 2],
    /// … and within this fraction of the leg length of the ankle horizontally (default 0.9).
    pub underwear_reach_fraction: f64,
    /// A garment edge pixel is a cut edge (against skin, not background) when a skin pixel
    /// is within this many pixels (default 2).
    pub cut_edge_reach_px: u32,
    /// Intersection points closer than this are merged, pixels (default 3).
    pub link_px: f64,
    /// The foot line is fitted to the sock's lower edge from the heel up to this fraction of
    /// the sock's length (default 0.6).
    pub rear_sole_fraction: f64,
    /// … skipping this fraction at the heel, where the sock rounds up (default 0.08).
    pub heel_skip_fraction: f64,
    /// A knee point from the thigh (or shank) is rejected when its distance to the ankle
    /// (or hip) differs from M2 (or M1) by more than this fraction of it (default 0.3).
    pub knee_tolerance_fraction: f64,
    /// Frame-to-frame motion of a sock's centroid that still counts as the same sock, as a
    /// fraction of the leg length per frame (default 0.25).
    pub max_sock_step_fraction: f64,
    /// Most sock candidates measured in a frame (default 3).
    pub max_sock_candidates: usize,
    /// Take the far leg out of the silhouette and the far sock out of the garments where
    /// they are clearly darker than the near ones (default true): see the module docs.
    pub separate_far_leg: bool,
}

impl Default for HybridParams {
    fn default() -> Self {
        Self {
            garment_threshold: None,
            min_garment_area_px: 30,
            sock_band_fraction: 0.4,
            underwear_height_fraction: [0.5, 1.35],
            underwear_reach_fraction: 0.9,
            cut_edge_reach_px: 2,
            link_px: 3.0,
            rear_sole_fraction: 0.6,
            heel_skip_fraction: 0.08,
            knee_tolerance_fraction: 0.3,
            max_sock_step_fraction: 0.25,
            max_sock_candidates: 3,
            separate_far_leg: true,
        }
    }
}

/// A segment axis for display and for its angle, proximal to distal (pelvis and foot:
/// posterior to anterior), image pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentAxis {
    /// Which segment.
    pub segment: Segment,
    /// Start of the axis.
    pub from: ImagePoint,
    /// End of the axis.
    pub to: ImagePoint,
}

/// A circle drawn in the overlay (the M1 circle about the hip, the M2 circle about the ankle).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayCircle {
    /// Centre, image pixels.
    pub center: ImagePoint,
    /// Radius, pixels.
    pub radius_px: f64,
}

/// What one frame measured: segment orientations, angles, the points they come from.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridMeasurement {
    /// theta of pelvis, thigh, shank and foot, degrees, walking frame (`None`: not measured).
    pub thetas: SegmentThetas,
    /// `hip_flexion_deg = theta(thigh) - theta(pelvis) + 90`.
    pub hip_flexion_deg: Option<f64>,
    /// `knee_flexion_deg = theta(thigh) - theta(shank)`.
    pub knee_flexion_deg: Option<f64>,
    /// `ankle_dorsiflexion_deg = theta(foot) - theta(shank) - 90`.
    pub ankle_dorsiflexion_deg: Option<f64>,
    /// Confidence in [0, 1]: the share of the three angles measured, lowered when the two
    /// knee points disagree and when the hip had to be estimated on the hull.
    pub quality: f64,
    /// Hip: the underwear's lower edge on the skeleton.
    pub hip: Option<ImagePoint>,
    /// Knee from the thigh: the M1 circle about the hip on the skeleton.
    pub knee_from_thigh: Option<ImagePoint>,
    /// Knee from the shank: the M2 circle about the ankle on the skeleton.
    pub knee_from_shank: Option<ImagePoint>,
    /// Knee where the M1 circle about the hip meets the M2 circle about the ankle, when the
    /// knee is flexed by at least [`KNEE_FROM_CIRCLES_MIN_DEG`]: shown, not used for the
    /// angles (it is ill-conditioned near extension).
    pub knee_from_circles: Option<ImagePoint>,
    /// Ankle: the sock's top edge on the skeleton.
    pub ankle: Option<ImagePoint>,
    /// True when the hip was hidden and estimated on the underwear hull's edge.
    pub hip_estimated_on_hull: bool,
    /// Number of blobs the underwear came in (2 or more: occluded, merged by convex hull).
    pub underwear_blobs: usize,
    /// Centroid of the sock used.
    pub sock_centroid: Option<ImagePoint>,
    /// Area of the sock used, pixels.
    pub sock_area_px: Option<usize>,
    /// The four axes, as far as measured.
    pub axes: Vec<SegmentAxis>,
}

/// Everything a GUI draws over a frame, besides the axes in [`HybridMeasurement::axes`].
#[derive(Clone, Debug, PartialEq)]
pub struct HybridOverlay {
    /// The garment threshold used (white level; garments are brighter).
    pub garment_threshold: u8,
    /// All garment pixels (0/255).
    pub garments: GrayImage,
    /// The underwear, merged by convex hull (0/255), when found.
    pub underwear: Option<GrayImage>,
    /// The sock used (0/255), when found.
    pub sock: Option<GrayImage>,
    /// Skeleton pixels `[x, y]`.
    pub skeleton_px: Vec<[u32; 2]>,
    /// Intersections of the garments' cut edges with the skeleton.
    pub intersections: Vec<ImagePoint>,
    /// The M1 and M2 circles.
    pub circles: Vec<OverlayCircle>,
}

/// One frame's result from [`measure_hybrid_frame`].
#[derive(Clone, Debug, PartialEq)]
pub struct HybridFrameResult {
    /// Angles and points.
    pub measurement: HybridMeasurement,
    /// Overlay geometry.
    pub overlay: HybridOverlay,
}

/// The per-frame analysis shared by every sock candidate, in the coordinates of the
/// foreground's bounding box (plus a margin): `origin` is that box's top-left pixel in the
/// frame.
struct FrameAnalysis {
    origin: (u32, u32),
    frame_size: (u32, u32),
    width: u32,
    height: u32,
    threshold: u8,
    gray: GrayImage,
    /// The white level the garments were told by ([`white_level_at_unit_gain`]; the grey
    /// where the colour was not given), same crop.
    white: GrayImage,
    foreground: GrayImage,
    garments: GrayImage,
    labels: Labels,
    /// Labels of the sock candidates, largest first.
    socks: Vec<u32>,
    skeleton: GrayImage,
    skeleton_list: Vec<(u32, u32)>,
    /// Chamfer distance of every pixel to the nearest skeleton pixel, pixels (row-major).
    skeleton_distance: Vec<f32>,
    /// Per label (index `label - 1`): the blob is thick, i.e. has at least
    /// [`HybridParams::min_garment_area_px`] pixels whose four neighbours are in it; the
    /// blurred fringe a bright wall leaves along the skin is not.
    thick: Vec<bool>,
    /// The skin's valley over its main mode where [`near_silhouette`] found one in this
    /// frame: where the far leg's shade lies, as a fraction of the near leg's light.
    shade_ratio: Option<f64>,
}

/// Where [`analyse_frame`] takes the garments' white level from.
#[derive(Clone, Copy)]
enum WhiteSource<'a> {
    /// The grey picture itself.
    Gray,
    /// The colour frame and its exposure gain: the white level is made for the foreground's
    /// bounding box only ([`white_level_in`]).
    Colour(&'a RgbImage, (f64, f64)),
}

fn analyse_frame(
    gray: &GrayImage,
    white: WhiteSource<'_>,
    foreground: &GrayImage,
    setup: &HybridSetup,
    params: &HybridParams,
    shade_fallback: Option<f64>,
) -> Result<FrameAnalysis, HybridError> {
    setup.validate()?;
    let (fw, fh) = gray.dimensions();
    let white_size = match white {
        WhiteSource::Gray => None,
        WhiteSource::Colour(rgb, _) => Some(rgb.dimensions()),
    };
    for (mw, mh) in std::iter::once(foreground.dimensions()).chain(white_size) {
        if (mw, mh) != (fw, fh) {
            return Err(HybridError::MaskSize {
                mask_width: mw,
                mask_height: mh,
                frame_width: fw,
                frame_height: fh,
            });
        }
    }
    let (origin, cropped, foreground) = crop_to_foreground(gray, foreground, ROI_MARGIN_PX);
    let foreground = bridge_one_pixel_gaps(&foreground);
    let (w, h) = cropped.dimensions();

    // The garments are told by their white level (twice the darkest channel less the
    // brightest where the colour is known: white is bright in all three, skin, however pale,
    // is dark in blue), else by the grey.
    let white = match white {
        WhiteSource::Gray => cropped.clone(),
        WhiteSource::Colour(rgb, gain) => white_level_in(rgb, origin, (w, h), gain),
    };
    let gray = cropped;
    let threshold = params
        .garment_threshold
        .or_else(|| otsu_threshold_masked(&white, &foreground))
        .unwrap_or(u8::MAX);
    let mut bright = GrayImage::new(w, h);
    for ((dst, &g), &f) in bright
        .iter_mut()
        .zip(white.as_raw())
        .zip(foreground.as_raw())
    {
        if f != 0 && g > threshold {
            *dst = ON;
        }
    }
    // Opened by the 3 x 3 square: a line of bright pixels one or two wide (a lit edge of the
    // torso against a light background) is not garment, and joined to the underwear it would
    // pull the upper edge, hence the pelvis, towards its end.
    let mut garments = dilate3(&erode3(&bright));
    let (foreground, shade_ratio) = if params.separate_far_leg {
        near_silhouette(
            &gray,
            &foreground,
            &mut garments,
            params.min_garment_area_px,
            shade_fallback,
        )
    } else {
        (foreground, None)
    };
    let labels = label_components(&garments);
    let leg_px = setup.m1_px() + setup.m2_px();
    let thick = thick_blobs(&labels, params.min_garment_area_px);
    let big: Vec<&ops::Blob> = labels
        .blobs
        .iter()
        .filter(|b| thick[b.label as usize - 1])
        .collect();
    let lowest = big.iter().map(|b| b.bbox_px[3]).max();
    let mut socks: Vec<&ops::Blob> = match lowest {
        Some(low) => big
            .iter()
            .copied()
            .filter(|b| b.centroid.y >= f64::from(low) - params.sock_band_fraction * leg_px)
            .collect(),
        None => Vec::new(),
    };
    socks.sort_by_key(|b| std::cmp::Reverse(b.area_px));
    socks.truncate(params.max_sock_candidates.max(1));
    let skeleton = zhang_suen_thin(&foreground);
    let skeleton_list = skeleton
        .enumerate_pixels()
        .filter(|p| p.2[0] != 0)
        .map(|p| (p.0, p.1))
        .collect();
    let skeleton_distance = chamfer_distance(&skeleton);
    Ok(FrameAnalysis {
        origin,
        frame_size: (fw, fh),
        width: w,
        height: h,
        threshold,
        gray,
        white,
        foreground,
        garments,
        socks: socks.iter().map(|b| b.label).collect(),
        labels,
        skeleton,
        skeleton_list,
        skeleton_distance,
        thick,
        shade_ratio,
    })
}

/// Per label (index `label - 1`): at least `min_interior_px` of the blob's pixels have
/// their four neighbours in the blob.
fn thick_blobs(labels: &Labels, min_interior_px: usize) -> Vec<bool> {
    let (w, h) = (labels.width as usize, labels.height as usize);
    let mut interior = vec![0usize; labels.blobs.len()];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let l = labels.labels[i];
            if l != 0
                && labels.labels[i - 1] == l
                && labels.labels[i + 1] == l
                && labels.labels[i - w] == l
                && labels.labels[i + w] == l
            {
                interior[l as usize - 1] += 1;
            }
        }
    }
    interior.iter().map(|&n| n >= min_interior_px).collect()
}

/// Two-pass 3-4 chamfer distance to the nearest "on" pixel of `mask`, pixels, row-major
/// (a large value where the mask is empty).
fn chamfer_distance(mask: &GrayImage) -> Vec<f32> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    const FAR: u32 = u32::MAX / 4;
    let mut d: Vec<u32> = mask
        .as_raw()
        .iter()
        .map(|&v| if v != 0 { 0 } else { FAR })
        .collect();
    if w == 0 {
        return Vec::new();
    }
    // Each pass takes a row's neighbours in the row before (already final, and the same for
    // every pixel of the row, so branch-free and vectorised) and then its own neighbour
    // along the row (a running minimum, in scan order): the raster scan's result.
    let from_row = |cur: &mut [u32], prev: &[u32]| {
        for (c, &p) in cur.iter_mut().zip(prev) {
            *c = (*c).min(p + 3);
        }
        for (c, &p) in cur[1..].iter_mut().zip(prev) {
            *c = (*c).min(p + 4);
        }
        for (c, &p) in cur.iter_mut().zip(&prev[1..]) {
            *c = (*c).min(p + 4);
        }
    };
    for y in 0..h {
        let (before, rest) = d.split_at_mut(y * w);
        let cur = &mut rest[..w];
        if y > 0 {
            from_row(cur, &before[(y - 1) * w..]);
        }
        for x in 1..w {
            cur[x] = cur[x].min(cur[x - 1] + 3);
        }
    }
    for y in (0..h).rev() {
        let (head, after) = d.split_at_mut((y + 1) * w);
        let cur = &mut head[y * w..];
        if y + 1 < h {
            from_row(cur, &after[..w]);
        }
        for x in (0..w - 1).rev() {
            cur[x] = cur[x].min(cur[x + 1] + 3);
        }
    }
    d.into_iter().map(|v| v as f32 / 3.0).collect()
}

/// The two raster scans of the 3-4 chamfer distance, pixel by pixel, for checking
/// [`chamfer_distance`].
#[cfg(test)]
fn chamfer_distance_reference(mask: &GrayImage) -> Vec<f32> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    const FAR: u32 = u32::MAX / 4;
    let mut d: Vec<u32> = mask
        .as_raw()
        .iter()
        .map(|&v| if v != 0 { 0 } else { FAR })
        .collect();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut v = d[i];
            if x > 0 {
                v = v.min(d[i - 1] + 3);
            }
            if y > 0 {
                v = v.min(d[i - w] + 3);
                if x > 0 {
                    v = v.min(d[i - w - 1] + 4);
                }
                if x + 1 < w {
                    v = v.min(d[i - w + 1] + 4);
                }
            }
            d[i] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            let mut v = d[i];
            if x + 1 < w {
                v = v.min(d[i + 1] + 3);
            }
            if y + 1 < h {
                v = v.min(d[i + w] + 3);
                if x + 1 < w {
                    v = v.min(d[i + w + 1] + 4);
                }
                if x > 0 {
                    v = v.min(d[i + w - 1] + 4);
                }
            }
            d[i] = v;
        }
    }
    d.into_iter().map(|v| v as f32 / 3.0).collect()
}

/// The near side of the subject: `foreground` without the far leg, which the near leg's
/// light leaves in shade.
///
/// The skin (foreground, not garment) and the garments are each tested for two clear
/// populations of grey ([`ops::darker_mode_valley`]), the skin's on the 3 x 3 mean
/// ([`mean3`]: a dark frame brought back to the background's exposure carries the sensor's
/// noise multiplied, and the far thigh's shade ran into the near one's) and on a scale in
/// proportion to its main mode where that is darker than [`SKIN_REFERENCE_GREY`], the
/// white's on `gray` itself (on the mean the near sock's rim joined the dim class); where
/// found, the darker population's thick parts (blobs with at least `min_area_px` pixels whose four neighbours are all in
/// the blob: the far thigh and shank, the far sock, not the one-pixel fringes that blur
/// leaves along edges) are taken out of the silhouette, and the far sock out of `garments`.
/// The largest 8-connected component that remains is the near silhouette. Without two
/// populations the foreground is returned as it is, except on the darkest skins, where
/// `shade_fallback` (the skin's valley over its main mode in the trial's other frames) puts
/// the valley in their place. Also returned: that ratio in this frame, where found.
fn near_silhouette(
    gray: &GrayImage,
    foreground: &GrayImage,
    garments: &mut GrayImage,
    min_area_px: usize,
    shade_fallback: Option<f64>,
) -> (GrayImage, Option<f64>) {
    let smooth = mean3(gray);
    let mut skin_hist = [0u64; 256];
    let mut white_hist = [0u64; 256];
    for (((&g, &m), &f), &w) in gray
        .as_raw()
        .iter()
        .zip(smooth.as_raw())
        .zip(foreground.as_raw())
        .zip(garments.as_raw())
    {
        if f != 0 {
            if w != 0 {
                white_hist[usize::from(g)] += 1;
            } else {
                skin_hist[usize::from(m)] += 1;
            }
        }
    }
    let mut near = foreground.clone();
    let mut changed = false;
    let (w, h) = gray.dimensions();
    // The far leg's shade is a fraction of the near leg's light, so on dark skin the two
    // classes lie fewer levels apart: the smoothing and the separation asked for shrink
    // with the skin's main mode below that of the medium skin they were set on.
    let main_skin = (0..256).max_by_key(|&v| skin_hist[v]).unwrap_or(0) as f64;
    let scale = (main_skin / SKIN_REFERENCE_GREY).clamp(0.25, 1.0);
    let min_separation = (10.0 * scale).ceil() as usize;
    // On the darkest skins (main mode under 46) the sensor's noise is large beside the
    // 8 levels between the legs and the valley shallower: 0.7 of the far leg's mode, not
    // 0.6. On eight renders of skins 40-55 red, hip RMSD fell by 0.02-0.49 deg (1.8-5.2 deg
    // left, over the target on seven) and knee by 0.01-0.60, with 0-7 frames more; no render
    // of a paler skin changed.
    let darkest = scale < 0.5;
    let max_ratio = if darkest { 0.7 } else { 0.6 };
    // On dark skins (main mode under 64) the histogram is not smoothed: the far leg's shade
    // lies about a fifth of the main mode under it, and the valley between the two, narrowed
    // by the modes' widths (3 levels each side under 46), is a few levels wide, so smoothing
    // over 5-7 levels filled it with the mode's shoulder (0.75 of the far mode on a frame
    // whose raw valley is 0.36) and no far leg was found where the legs cross. The 3 x 3
    // mean has already taken the noise down. Paler, the smoothing helps.
    let smooth_bins = if scale < UNSMOOTHED_SCALE {
        0
    } else {
        (4.0 * scale).round() as usize
    };
    let found = ops::darker_mode_valley(&skin_hist, smooth_bins, min_separation, max_ratio, 0.02);
    let shade_ratio = found
        .filter(|_| main_skin > 0.0)
        .map(|v| f64::from(v) / main_skin);
    // On the darkest skins, where the legs cross, the far leg's shade runs into the near
    // leg's with no valley between them (a third shade fills it): the valley is then put
    // where the trial's other frames found it, at the same fraction of the main mode. Of 14
    // renders of skins 40-58 red, the 8 with such frames went from hip/knee RMSD 0.90-5.41
    // to 0.67-2.87 deg, 16 of their angle cells gained 1-8 frames and one lost one; nothing
    // else changed by over 0.01 deg.
    let fallback = shade_fallback
        .filter(|_| darkest)
        .map(|r| (r * main_skin).round().clamp(0.0, 255.0) as u8);
    if let Some(v) = found.or(fallback) {
        let dark = GrayImage::from_fn(w, h, |x, y| {
            let i = (y * w + x) as usize;
            let is =
                foreground.as_raw()[i] != 0 && garments.as_raw()[i] == 0 && smooth.as_raw()[i] <= v;
            Luma([if is { ON } else { 0 }])
        });
        changed |= take_out_thick(&dark, min_area_px, &mut [&mut near]);
    }
    if let Some(v) = ops::darker_mode_valley(&white_hist, 4, 12, 0.6, 0.02) {
        let dim = GrayImage::from_fn(w, h, |x, y| {
            let i = (y * w + x) as usize;
            Luma([if garments.as_raw()[i] != 0 && gray.as_raw()[i] <= v {
                ON
            } else {
                0
            }])
        });
        changed |= take_out_thick(&dim, min_area_px, &mut [&mut near, garments]);
    }
    if !changed {
        return (near, shade_ratio);
    }
    // The far leg's blurred fringe along the near leg: slivers an opening removes.
    let near = dilate3(&erode3(&near));
    let labels = label_components(&near);
    let near = match labels.blobs.iter().max_by_key(|b| b.area_px) {
        Some(b) => labels.mask_of(&[b.label]),
        None => near,
    };
    (near, shade_ratio)
}

/// The median of `ratios` once there are [`MIN_SHADE_FRAMES`] of them.
fn shade_fallback_of(ratios: &[f64]) -> Option<f64> {
    if ratios.len() < MIN_SHADE_FRAMES {
        return None;
    }
    let mut r = ratios.to_vec();
    let k = r.len() / 2;
    Some(*r.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// Below this fraction of [`SKIN_REFERENCE_GREY`] (a main skin mode under 64) the skin's
/// histogram is searched unsmoothed ([`near_silhouette`]). Unsmoothed under 46 only, the
/// 5 levels of smoothing on skin 63, 44, 33 (modes 47-50) hid the far leg where the legs
/// cross: the knee 18-27 deg off and 3 frames lost, knee RMSD 3.70 deg, now 1.11. Over 117
/// renders only 20, all of skins 90 red or darker, changed: RMSDs fell by up to 2.6 deg (hip
/// by up to 1.07) and rose by at most 0.08. At 0.8 nothing more improved and one render
/// lost 0.09 deg; unsmoothed everywhere, 44 of 105 renders lost 0.05-0.42 deg and one its
/// ankle (RMSD 0.5 -> 11 deg).
const UNSMOOTHED_SCALE: f64 = 0.7;

/// The grey of the medium skin (122, 82, 60: 91-93 on the renders' near leg) on which the
/// skin's valley search ([`near_silhouette`]) was set: 4 levels of smoothing, 10 of
/// separation. Dark skin (70, 45, 35) is at 49-55, its far leg's shade 11 levels under it:
/// with the medium skin's settings no valley was found, the far thigh stayed in the near
/// silhouette, and the thigh's axis swung with it (hip RMSD 5.0 deg on 82 of 90 frames).
const SKIN_REFERENCE_GREY: f64 = 92.0;

/// The mean of every pixel's 3 x 3 neighbourhood (the border replicated), rounded.
fn mean3(gray: &GrayImage) -> GrayImage {
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    if w == 0 || h == 0 {
        return gray.clone();
    }
    let src = gray.as_raw();
    // Rows first: each pixel's sum with its left and right neighbours.
    let mut rows = vec![0u16; w * h];
    for (row, out) in src.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            out[x] = u16::from(row[l]) + u16::from(row[x]) + u16::from(row[r]);
        }
    }
    let mut out = GrayImage::new(w as u32, h as u32);
    for (y, dst) in out.as_mut().chunks_exact_mut(w).enumerate() {
        let (a, b) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            let sum = rows[a * w + x] + rows[y * w + x] + rows[b * w + x];
            dst[x] = ((sum + 4) / 9) as u8;
        }
    }
    out
}

/// `mask` with every off pixel between two on pixels (left and right, or above and below)
/// turned on: a one-pixel seam where the background happens to match the subject's colour
/// no longer cuts a limb in two. Wider gaps, corners and the space between the legs stay.
fn bridge_one_pixel_gaps(mask: &GrayImage) -> GrayImage {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let src = mask.as_raw();
    let mut out = src.clone();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if src[i] != 0 {
                continue;
            }
            let across = x > 0 && x + 1 < w && src[i - 1] != 0 && src[i + 1] != 0;
            let down = y > 0 && y + 1 < h && src[i - w] != 0 && src[i + w] != 0;
            if across || down {
                out[i] = ON;
            }
        }
    }
    GrayImage::from_raw(w as u32, h as u32, out).unwrap_or_else(|| mask.clone())
}

/// Erosion of a mask by the 3 × 3 square (outside the image counts as off).
fn erode3(mask: &GrayImage) -> GrayImage {
    morph3(mask, true)
}

/// Dilation of a mask by the 3 × 3 square.
fn dilate3(mask: &GrayImage) -> GrayImage {
    morph3(mask, false)
}

/// Separable 3 × 3 erosion (`erode`) or dilation of a mask (any non-zero value is "on";
/// the result is 0/255; outside the image counts as off).
fn morph3(mask: &GrayImage, erode: bool) -> GrayImage {
    if erode {
        morph3_with::<true>(mask)
    } else {
        morph3_with::<false>(mask)
    }
}

fn morph3_with<const ERODE: bool>(mask: &GrayImage) -> GrayImage {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    if w == 0 || h == 0 {
        return mask.clone();
    }
    // On 0/255 bytes AND is the minimum and OR the maximum; branch-free, so it vectorises.
    let op = |a: u8, b: u8| if ERODE { a & b } else { a | b };
    let src: Vec<u8> = mask
        .as_raw()
        .iter()
        .map(|&v| if v != 0 { ON } else { 0 })
        .collect();
    let mut rows = vec![0u8; w * h];
    for (dst, s) in rows.chunks_exact_mut(w).zip(src.chunks_exact(w)) {
        if w == 1 {
            dst[0] = if ERODE { 0 } else { s[0] };
            continue;
        }
        dst[0] = if ERODE { 0 } else { s[0] | s[1] };
        dst[w - 1] = if ERODE { 0 } else { s[w - 2] | s[w - 1] };
        for (((d, &a), &b), &c) in dst[1..w - 1]
            .iter_mut()
            .zip(&s[..w - 2])
            .zip(&s[1..w - 1])
            .zip(&s[2..])
        {
            *d = op(op(a, b), c);
        }
    }
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        let dst = &mut out[y * w..(y + 1) * w];
        let mid = &rows[y * w..(y + 1) * w];
        let up = (y > 0).then(|| &rows[(y - 1) * w..y * w]);
        let down = (y + 1 < h).then(|| &rows[(y + 1) * w..(y + 2) * w]);
        match (up, down) {
            (Some(u), Some(d)) => {
                for (((o, &a), &b), &c) in dst.iter_mut().zip(u).zip(mid).zip(d) {
                    *o = op(op(a, b), c);
                }
            }
            // A missing row is off: erosion gives nothing, dilation the rows there are.
            _ if ERODE => {}
            (Some(n), None) | (None, Some(n)) => {
                for ((o, &a), &b) in dst.iter_mut().zip(n).zip(mid) {
                    *o = a | b;
                }
            }
            (None, None) => dst.copy_from_slice(mid),
        }
    }
    GrayImage::from_raw(w as u32, h as u32, out).unwrap_or_else(|| mask.clone())
}

/// The obvious 3 × 3 erosion or dilation, pixel by pixel, for checking [`morph3`].
#[cfg(test)]
fn morph3_reference(mask: &GrayImage, erode: bool) -> GrayImage {
    let (w, h) = mask.dimensions();
    GrayImage::from_fn(w, h, |x, y| {
        let mut all = true;
        let mut any = false;
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
                let on = nx >= 0
                    && ny >= 0
                    && nx < i64::from(w)
                    && ny < i64::from(h)
                    && mask.get_pixel(nx as u32, ny as u32)[0] != 0;
                all &= on;
                any |= on;
            }
        }
        Luma([if (erode && all) || (!erode && any) {
            ON
        } else {
            0
        }])
    })
}

/// Clears in every mask of `targets` the blobs of `dim` with at least `min_area_px` pixels
/// whose four neighbours are all in the blob; true when any was.
fn take_out_thick(dim: &GrayImage, min_area_px: usize, targets: &mut [&mut GrayImage]) -> bool {
    let (w, h) = dim.dimensions();
    let labels = label_components(dim);
    let mut interior = vec![0usize; labels.blobs.len() + 1];
    // The interior pixels themselves (all four neighbours in the blob): its core.
    let mut core = vec![false; labels.labels.len()];
    let (wu, hu) = (w as usize, h as usize);
    for y in 1..hu.saturating_sub(1) {
        for x in 1..wu.saturating_sub(1) {
            let i = y * wu + x;
            let l = labels.labels[i];
            if l != 0
                && [i - 1, i + 1, i - wu, i + wu]
                    .iter()
                    .all(|&j| labels.labels[j] == l)
            {
                interior[l as usize] += 1;
                core[i] = true;
            }
        }
    }
    if !interior.iter().any(|&n| n >= min_area_px) {
        return false;
    }
    // A thick blob's core and the pixels next to it go; a one-pixel line it reaches further
    // along does not: that is the blurred rim of a brighter neighbour (the near sock's edge,
    // dimmed by its surroundings), and taking it out with the far sock cut the near sock off
    // from its shank. (Blobs are 8-connected, so a core pixel next to one is its own blob's.)
    for (i, &l) in labels.labels.iter().enumerate() {
        if l == 0 || interior[l as usize] < min_area_px {
            continue;
        }
        let (x, y) = (i % wu, i / wu);
        let near_core = (y.saturating_sub(1)..=(y + 1).min(hu - 1))
            .any(|ny| (x.saturating_sub(1)..=(x + 1).min(wu - 1)).any(|nx| core[ny * wu + nx]));
        if near_core {
            for t in targets.iter_mut() {
                t.as_mut()[i] = 0;
            }
        }
    }
    true
}

/// Margin kept around the foreground's bounding box, pixels.
const ROI_MARGIN_PX: u32 = 4;

/// The foreground's bounding box plus `margin` (clipped to the frame): its top-left pixel
/// and the grey picture and mask cropped to it. An empty mask gives a 1 × 1 crop.
fn crop_to_foreground(
    gray: &GrayImage,
    foreground: &GrayImage,
    margin: u32,
) -> ((u32, u32), GrayImage, GrayImage) {
    let (w, h) = foreground.dimensions();
    let mut bbox = [u32::MAX, u32::MAX, 0u32, 0u32];
    for (y, row) in foreground
        .as_raw()
        .chunks_exact(w.max(1) as usize)
        .enumerate()
    {
        let first = row.iter().position(|&v| v != 0);
        if let Some(first) = first {
            let last = row.iter().rposition(|&v| v != 0).unwrap_or(first);
            bbox = [
                bbox[0].min(first as u32),
                bbox[1].min(y as u32),
                bbox[2].max(last as u32),
                bbox[3].max(y as u32),
            ];
        }
    }
    if bbox[0] == u32::MAX {
        return ((0, 0), GrayImage::new(1, 1), GrayImage::new(1, 1));
    }
    let (x0, y0) = (
        bbox[0].saturating_sub(margin),
        bbox[1].saturating_sub(margin),
    );
    let (x1, y1) = ((bbox[2] + margin).min(w - 1), (bbox[3] + margin).min(h - 1));
    let (cw, ch) = (x1 - x0 + 1, y1 - y0 + 1);
    let crop = |img: &GrayImage| image::imageops::crop_imm(img, x0, y0, cw, ch).to_image();
    ((x0, y0), crop(gray), crop(foreground))
}

/// Moves every point of a measurement by `(dx, dy)` pixels.
fn shift_measurement(m: &mut HybridMeasurement, dx: f64, dy: f64) {
    let mv = |p: &mut ImagePoint| {
        p.x += dx;
        p.y += dy;
    };
    for p in [
        &mut m.hip,
        &mut m.knee_from_thigh,
        &mut m.knee_from_shank,
        &mut m.knee_from_circles,
        &mut m.ankle,
        &mut m.sock_centroid,
    ]
    .into_iter()
    .flatten()
    {
        mv(p);
    }
    for a in &mut m.axes {
        mv(&mut a.from);
        mv(&mut a.to);
    }
}

/// A crop-sized mask placed back into a frame-sized one.
fn uncrop(mask: &GrayImage, origin: (u32, u32), frame_size: (u32, u32)) -> GrayImage {
    let mut out = GrayImage::new(frame_size.0, frame_size.1);
    image::imageops::replace(&mut out, mask, i64::from(origin.0), i64::from(origin.1));
    out
}

impl FrameAnalysis {
    /// The direction, `from` towards `to`, of a line fitted ([`ops::fit_line_consensus`]) to
    /// the skeleton pixels within `corridor_px` of the segment and between the fractions
    /// [`SEGMENT_MIDDLE_FRACTIONS`] of its length; `None` with too few of them.
    fn skeleton_direction(
        &self,
        from: ImagePoint,
        to: ImagePoint,
        corridor_px: f64,
    ) -> Option<ImageVector> {
        let v = from.to(to);
        let len = v.length_px();
        if len < 4.0 {
            return None;
        }
        let u = ImageVector {
            dx: v.dx / len,
            dy: v.dy / len,
        };
        let [t0, t1] = SEGMENT_MIDDLE_FRACTIONS;
        let pts: Vec<ImagePoint> = self
            .skeleton_list
            .iter()
            .map(|&(x, y)| ImagePoint::new(f64::from(x), f64::from(y)))
            .filter(|&p| {
                let w = from.to(p);
                let along = dot(w, u) / len;
                let across = (w.dx * -u.dy + w.dy * u.dx).abs();
                along >= t0 && along <= t1 && across <= corridor_px
            })
            .collect();
        if (pts.len() as f64) < SEGMENT_MIN_COVER * (t1 - t0) * len {
            return None;
        }
        let line = ops::fit_line_consensus(&pts, SEGMENT_INLIER_PX)?;
        if (line.points_used as f64) < SEGMENT_MIN_COVER * (t1 - t0) * len {
            return None;
        }
        let mut d = line.direction;
        if dot(d, u) < 0.0 {
            d = ImageVector {
                dx: -d.dx,
                dy: -d.dy,
            };
        }
        Some(d)
    }

    /// Mean distance to the skeleton of the points of the segment `a`–`b` between the
    /// fractions `SEGMENT_CHECK_FRACTIONS` of its length, pixels: small where the skeleton
    /// runs along the segment (a limb), large where the segment cuts across (hand to knee).
    fn skeleton_distance_along(&self, a: ImagePoint, b: ImagePoint) -> f64 {
        let [t0, t1] = SEGMENT_CHECK_FRACTIONS;
        let n = ((dist(a, b) * (t1 - t0) / 2.0).ceil() as usize).max(2);
        let (w, h) = (self.width as i64, self.height as i64);
        let mut sum = 0.0;
        for k in 0..=n {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            let x = (a.x + t * (b.x - a.x)).round() as i64;
            let y = (a.y + t * (b.y - a.y)).round() as i64;
            sum += if x >= 0 && y >= 0 && x < w && y < h {
                f64::from(self.skeleton_distance[(y * w + x) as usize]).min(SEGMENT_FAR_PX)
            } else {
                SEGMENT_FAR_PX
            };
        }
        sum / (n + 1) as f64
    }

    fn to_crop(&self, p: ImagePoint) -> ImagePoint {
        ImagePoint::new(
            p.x - f64::from(self.origin.0),
            p.y - f64::from(self.origin.1),
        )
    }

    fn shift_out(&self, m: &mut HybridMeasurement) {
        shift_measurement(m, f64::from(self.origin.0), f64::from(self.origin.1));
    }
}

fn image_from_walk(v: WalkVector, direction: WalkingDirection) -> ImageVector {
    let dx = match direction {
        WalkingDirection::LeftToRight => v.forward,
        WalkingDirection::RightToLeft => -v.forward,
    };
    ImageVector { dx, dy: -v.up }
}

fn theta_of(v: ImageVector, direction: WalkingDirection) -> f64 {
    theta_deg(walk_from_image(v, direction))
}

fn unit_from_theta(theta: f64, direction: WalkingDirection) -> ImageVector {
    let (s, c) = theta.to_radians().sin_cos();
    image_from_walk(WalkVector { forward: c, up: s }, direction)
}

fn dot(a: ImageVector, b: ImageVector) -> f64 {
    a.dx * b.dx + a.dy * b.dy
}

fn offset(p: ImagePoint, v: ImageVector, k: f64) -> ImagePoint {
    ImagePoint::new(p.x + k * v.dx, p.y + k * v.dy)
}

fn dist(a: ImagePoint, b: ImagePoint) -> f64 {
    a.to(b).length_px()
}

/// Garment boundary pixels with skin (foreground, not garment) within `reach` pixels.
fn cut_edge(analysis: &FrameAnalysis, region: &GrayImage, reach: u32) -> Vec<(u32, u32)> {
    let r = reach as i64;
    let (w, h) = (analysis.width as i64, analysis.height as i64);
    inner_boundary(region)
        .into_iter()
        .filter(|&(x, y)| {
            (-r..=r).any(|dy| {
                (-r..=r).any(|dx| {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    nx >= 0
                        && ny >= 0
                        && nx < w
                        && ny < h
                        && analysis.foreground.get_pixel(nx as u32, ny as u32)[0] != 0
                        && analysis.garments.get_pixel(nx as u32, ny as u32)[0] == 0
                        && region.get_pixel(nx as u32, ny as u32)[0] == 0
                })
            })
        })
        .collect()
}

fn to_points(pixels: &[(u32, u32)]) -> Vec<ImagePoint> {
    pixels
        .iter()
        .map(|&(x, y)| ImagePoint::new(f64::from(x), f64::from(y)))
        .collect()
}

/// The blobs of `labels` among `candidates` that share rows with the largest of them. An
/// arm splits the underwear into pieces side by side, each spanning some of the garment's
/// rows; a pale box of the background that the drifting light made foreground, below the
/// underwear and beside the far thigh, shares none, and merged by the hull it would stretch
/// the garment down over the thigh.
fn same_band_as_largest(labels: &Labels, candidates: Vec<u32>) -> Vec<u32> {
    let blob = |l: u32| &labels.blobs[l as usize - 1];
    let Some(&largest) = candidates.iter().max_by_key(|&&l| blob(l).area_px) else {
        return candidates;
    };
    let [_, top, _, bottom] = blob(largest).bbox_px;
    candidates
        .into_iter()
        .filter(|&l| {
            let [_, t, _, b] = blob(l).bbox_px;
            t <= bottom && b >= top
        })
        .collect()
}

/// The per-leg measurement for one sock candidate.
fn measure_leg(
    analysis: &FrameAnalysis,
    sock_label: u32,
    ankle_hint: Option<ImagePoint>,
    foot_prior: Option<FootPrior>,
    setup: &HybridSetup,
    params: &HybridParams,
) -> (HybridMeasurement, LegOverlay) {
    let dir = setup.direction;
    let (r1, r2) = (setup.m1_px(), setup.m2_px());
    let leg_px = r1 + r2;
    let mut m = HybridMeasurement::default();
    let mut overlay = LegOverlay::default();
    let sock = analysis.labels.mask_of(&[sock_label]);
    let sock_blob = &analysis.labels.blobs[sock_label as usize - 1];
    m.sock_centroid = Some(sock_blob.centroid);
    m.sock_area_px = Some(sock_blob.area_px);

    // Ankle: the sock's cut edge (against the shank's skin) on the skeleton; the highest one.
    let sock_cut = cut_edge(analysis, &sock, params.cut_edge_reach_px);
    let mut ankle_hits = touching_points(&sock_cut, &analysis.skeleton, params.link_px);
    overlay.intersections.extend(ankle_hits.iter().copied());
    overlay.ankle_hits = ankle_hits.len();
    // Without a hint the highest: the cuff is the top of the sock.
    match ankle_hint {
        Some(h) => ankle_hits.sort_by(|a, b| dist(*a, h).total_cmp(&dist(*b, h))),
        None => ankle_hits.sort_by(|a, b| a.y.total_cmp(&b.y)),
    }
    let ankle = ankle_hits
        .first()
        .copied()
        .or_else(|| nearest_to_skeleton(&sock_cut, &analysis.skeleton_list, 0.05 * leg_px));
    m.ankle = ankle;

    // Underwear: blobs at the height the ankle and M1 + M2 predict, merged by convex hull.
    let anchor = ankle.unwrap_or(sock_blob.centroid);
    let [near, far] = params.underwear_height_fraction;
    let underwear_labels: Vec<u32> = analysis
        .labels
        .blobs
        .iter()
        .filter(|b| {
            analysis.thick[b.label as usize - 1]
                && !analysis.socks.contains(&b.label)
                && b.centroid.y <= anchor.y - near * leg_px
                && b.centroid.y >= anchor.y - far * leg_px
                && (b.centroid.x - anchor.x).abs() <= params.underwear_reach_fraction * leg_px
        })
        .map(|b| b.label)
        .collect();
    let underwear_labels = same_band_as_largest(&analysis.labels, underwear_labels);
    m.underwear_blobs = underwear_labels.len();
    let mut pelvis_theta = None;
    let mut hip_candidates: Vec<(ImagePoint, bool)> = Vec::new();
    if !underwear_labels.is_empty() {
        let pts: Vec<(i64, i64)> = underwear_labels
            .iter()
            .flat_map(|&l| analysis.labels.pixels(l))
            .map(|(x, y)| (i64::from(x), i64::from(y)))
            .collect();
        let hull = convex_hull(&pts);
        let hull_mask = fill_convex_polygon(analysis.width, analysis.height, &hull);
        let hull_pixels: Vec<ImagePoint> = hull_mask
            .enumerate_pixels()
            .filter(|p| p.2[0] != 0)
            .map(|p| ImagePoint::new(f64::from(p.0), f64::from(p.1)))
            .collect();
        if let Some(axis) = ops::fit_line(&hull_pixels) {
            // Normal pointing up in the image.
            let mut n = ImageVector {
                dx: -axis.direction.dy,
                dy: axis.direction.dx,
            };
            if n.dy > 0.0 {
                n = ImageVector {
                    dx: -n.dx,
                    dy: -n.dy,
                };
            }
            let boundary = inner_boundary(&hull_mask);
            let cut = cut_edge(analysis, &hull_mask, params.cut_edge_reach_px);
            let side =
                |&(x, y): &(u32, u32)| dot(axis.point.to(ImagePoint::new(x.into(), y.into())), n);
            let lower_cut: Vec<(u32, u32)> =
                cut.iter().copied().filter(|p| side(p) < 0.0).collect();
            // Pelvis: the consensus line through the garment's own upper edge (the top of
            // each of its columns), posterior to anterior. Under an arm a column's top is the
            // arm's lower edge, and a bright blob joined above the edge rises above it: both
            // are outliers to the line. The hull's top had bridged the arm's gaps, but it also
            // ran from the edge's back end to the top of such a blob (a pale clutter box made
            // foreground by the drifting light), and the whole edge tilted with it.
            let upper = top_edge(
                &analysis.labels.mask_of(&underwear_labels),
                PELVIS_END_TRIM_FRACTION,
            );
            // Only the columns whose top is a seen edge, each placed on the picture's edge to
            // a fraction of a pixel.
            let up = ImageVector { dx: 0.0, dy: -1.0 };
            let seen = seen_edge(&analysis.gray, &analysis.white, to_points(&upper), up);
            let upper_points: Vec<ImagePoint> = seen
                .into_iter()
                .map(|p| offset(p, up, edge_offset_px(&analysis.gray, p, up)))
                .collect();
            if upper_points.len() >= 6 {
                if let Some(line) = ops::fit_line_consensus(&upper_points, PELVIS_INLIER_PX) {
                    let mut d = line.direction;
                    if walk_from_image(d, dir).forward < 0.0 {
                        d = ImageVector {
                            dx: -d.dx,
                            dy: -d.dy,
                        };
                    }
                    let t = theta_of(d, dir);
                    // A pelvis tilted further than any gait tilts it is not the underwear's
                    // edge: not measured.
                    if t.abs() <= MAX_PELVIS_TILT_DEG {
                        pelvis_theta = Some(t);
                    }
                    let half = 0.5
                        * upper
                            .iter()
                            .map(|&(x, y)| {
                                dot(line.point.to(ImagePoint::new(x.into(), y.into())), d)
                            })
                            .fold(0.0f64, |a, b| a.max(b.abs()));
                    m.axes.push(SegmentAxis {
                        segment: Segment::Pelvis,
                        from: offset(line.point, d, -half),
                        to: offset(line.point, d, half),
                    });
                }
            }
            // Hip: the lower cut edge on the skeleton; hidden, the hull's lower edge nearest it.
            let hits = touching_points(&lower_cut, &analysis.skeleton, params.link_px);
            overlay.intersections.extend(hits.iter().copied());
            hip_candidates.extend(hits.into_iter().map(|p| (p, false)));
            if hip_candidates.is_empty() {
                let lower_all: Vec<(u32, u32)> =
                    boundary.iter().copied().filter(|p| side(p) < 0.0).collect();
                if let Some(p) =
                    nearest_to_skeleton(&lower_all, &analysis.skeleton_list, 0.05 * leg_px)
                {
                    hip_candidates.push((p, true));
                }
            }
        }
        overlay.underwear = Some(hull_mask);
    }
    if let Some(t) = pelvis_theta {
        m.thetas.set(Segment::Pelvis, t);
    }

    // Thigh: hip to the M1 circle on the skeleton, the pair whose knee is M2 from the ankle.
    let tol1 = params.knee_tolerance_fraction;
    let mut best: Option<(f64, ImagePoint, ImagePoint, bool)> = None;
    for &(hip, on_hull) in &hip_candidates {
        for k in circle_curve_intersections(&analysis.skeleton, hip, r1, params.link_px) {
            if k.y < hip.y {
                continue;
            }
            // The thigh's skeleton runs along the segment; an arm's or the other leg's
            // branch leaves it.
            let off_px = analysis.skeleton_distance_along(hip, k);
            if off_px > SEGMENT_MAX_OFF_FRACTION * leg_px {
                continue;
            }
            let score = SEGMENT_OFF_WEIGHT * off_px
                + match ankle {
                    Some(a) => (dist(k, a) - r2).abs(),
                    None => 0.0,
                };
            if best.is_none_or(|b| score < b.0) {
                best = Some((score, hip, k, on_hull));
            }
        }
    }
    let thigh = best.filter(|b| ankle.is_none() || b.0 <= tol1 * r2);
    if let Some((_, hip, knee, on_hull)) = thigh {
        m.hip = Some(hip);
        m.knee_from_thigh = Some(knee);
        m.hip_estimated_on_hull = on_hull;
        m.thetas.set(Segment::Thigh, theta_of(hip.to(knee), dir));
        m.axes.push(SegmentAxis {
            segment: Segment::Thigh,
            from: hip,
            to: knee,
        });
        overlay.circles.push(OverlayCircle {
            center: hip,
            radius_px: r1,
        });
    } else if let Some(&(hip, on_hull)) = hip_candidates.first() {
        m.hip = Some(hip);
        m.hip_estimated_on_hull = on_hull;
    }

    // Shank: the M2 circle about the ankle on the skeleton, to the ankle.
    let mut shank_dir = None;
    if let Some(a) = ankle {
        overlay.circles.push(OverlayCircle {
            center: a,
            radius_px: r2,
        });
        let candidates: Vec<ImagePoint> =
            circle_curve_intersections(&analysis.skeleton, a, r2, params.link_px)
                .into_iter()
                .filter(|k| k.y < a.y)
                .collect();
        let score = |k: &ImagePoint| match (m.knee_from_thigh, m.hip) {
            (Some(kt), _) => dist(*k, kt),
            (None, Some(h)) => (dist(*k, h) - r1).abs(),
            (None, None) => k.y,
        };
        let chosen = candidates
            .iter()
            .copied()
            .min_by(|p, q| score(p).total_cmp(&score(q)));
        let acceptable = |k: ImagePoint| match (m.knee_from_thigh, m.hip) {
            (Some(kt), _) => dist(k, kt) <= tol1 * r2,
            (None, Some(h)) => (dist(k, h) - r1).abs() <= tol1 * r1,
            (None, None) => true,
        };
        if let Some(k) = chosen.filter(|&k| acceptable(k)) {
            m.knee_from_shank = Some(k);
            let v = k.to(a);
            m.thetas.set(Segment::Shank, theta_of(v, dir));
            shank_dir = Some(v);
            m.axes.push(SegmentAxis {
                segment: Segment::Shank,
                from: k,
                to: a,
            });
        }
    }

    // No thigh pair passed (the thighs overlap in swing and the skeleton between the hip and
    // the M1 circle runs down their merged band), but the shank found its knee on the
    // skeleton M2 from the ankle and M1 from the hip: the thigh runs from the hip to it.
    if m.knee_from_thigh.is_none() {
        if let (Some(h), Some(k)) = (m.hip, m.knee_from_shank) {
            m.thetas.set(Segment::Thigh, theta_of(h.to(k), dir));
            m.axes.push(SegmentAxis {
                segment: Segment::Thigh,
                from: h,
                to: k,
            });
            overlay.circles.push(OverlayCircle {
                center: h,
                radius_px: r1,
            });
        }
    }

    // Where the two circles (M1 about the hip, M2 about the ankle) cross: reported for the
    // overlay, not used for the angles. Knee flexion changes the hip-ankle distance by
    // under 1 px per degree below 60 degrees, so a pixel's error in either point moves this
    // knee by degrees; the skeleton's straight middle parts (below) are steadier.
    if let (Some(h), Some(a), Some(kt), Some(ks)) =
        (m.hip, ankle, m.knee_from_thigh, m.knee_from_shank)
    {
        let mid = ImagePoint::new(0.5 * (kt.x + ks.x), 0.5 * (kt.y + ks.y));
        // Of the two crossings, the anterior one (positive flexion); the other would be a
        // hyperextension no knee reaches.
        let knee = ops::circle_circle_intersections(h, r1, a, r2)
            .into_iter()
            .map(|k| {
                let thigh = theta_of(h.to(k), dir);
                let shank = theta_of(k.to(a), dir);
                (k, crate::geometry::wrap_deg(thigh - shank))
            })
            .max_by(|p, q| p.1.total_cmp(&q.1));
        if let Some((k, flexion)) = knee {
            if flexion >= KNEE_FROM_CIRCLES_MIN_DEG && dist(k, mid) <= 2.0 * tol1 * r2 {
                m.knee_from_circles = Some(k);
            }
        }
    }

    // The segment directions from the skeleton's straight middle part of each segment,
    // away from the joints, where the medial axis cuts the inside of a bent knee and the
    // underwear's and sock's edges bend it: the points above only choose the segments.
    {
        let corridor = SEGMENT_CORRIDOR_FRACTION * leg_px;
        let axis = |seg: Segment| m.axes.iter().find(|a| a.segment == seg).copied();
        if let Some(a) = axis(Segment::Thigh) {
            if let Some(d) = analysis.skeleton_direction(a.from, a.to, corridor) {
                m.thetas.set(Segment::Thigh, theta_of(d, dir));
            }
        }
        if let Some(a) = axis(Segment::Shank) {
            if let Some(d) = analysis.skeleton_direction(a.from, a.to, corridor) {
                m.thetas.set(Segment::Shank, theta_of(d, dir));
                shank_dir = Some(d);
            }
        }
    }

    // Foot: line through the rear part of the sock's lower edge.
    if let Some((foot, prior)) = foot_axis(
        &sock,
        Some((&analysis.gray, &analysis.white)),
        ankle,
        shank_dir,
        dir,
        foot_prior,
        params,
    ) {
        overlay.foot_prior = Some(prior);
        m.thetas
            .set(Segment::Foot, theta_of(foot.from.to(foot.to), dir));
        m.axes.push(foot);
    }
    overlay.sock = Some(sock);

    m.hip_flexion_deg = m.thetas.angle_deg(Angle::HipFlexion);
    m.knee_flexion_deg = m.thetas.angle_deg(Angle::KneeFlexion);
    m.ankle_dorsiflexion_deg = m.thetas.angle_deg(Angle::AnkleDorsiflexion);
    let measured = [
        m.hip_flexion_deg,
        m.knee_flexion_deg,
        m.ankle_dorsiflexion_deg,
    ]
    .iter()
    .filter(|a| a.is_some())
    .count();
    let mut quality = measured as f64 / 3.0;
    if let (Some(kt), Some(ks)) = (m.knee_from_thigh, m.knee_from_shank) {
        quality *= (1.0 - dist(kt, ks) / (tol1 * r2)).clamp(0.0, 1.0).sqrt();
    }
    if m.hip_estimated_on_hull {
        quality *= 0.8;
    }
    m.quality = quality;
    (m, overlay)
}

/// The straight middle part of a thigh or shank whose skeleton gives its direction,
/// fractions of the segment from its proximal end.
const SEGMENT_MIDDLE_FRACTIONS: [f64; 2] = [0.2, 0.8];

/// Skeleton pixels this far from a segment (fraction of the leg length) may be its axis.
const SEGMENT_CORRIDOR_FRACTION: f64 = 0.05;

/// Skeleton pixels within this distance of the consensus line are the segment's axis, px.
const SEGMENT_INLIER_PX: f64 = 1.5;

/// The axis must cover at least this share of the middle part's length (in pixels).
const SEGMENT_MIN_COVER: f64 = 0.5;

/// The part of a thigh segment checked against the skeleton, fractions of its length.
const SEGMENT_CHECK_FRACTIONS: [f64; 2] = [0.15, 0.85];

/// Distances to the skeleton are capped here, pixels.
const SEGMENT_FAR_PX: f64 = 30.0;

/// Largest mean distance of a thigh segment from the skeleton, fraction of the leg length.
const SEGMENT_MAX_OFF_FRACTION: f64 = 0.04;

/// Weight of that distance against the knee's misfit to M2 in choosing the thigh.
const SEGMENT_OFF_WEIGHT: f64 = 3.0;

/// Largest |theta(pelvis)| accepted, degrees: more is a wrong edge, reported as not measured.
pub const MAX_PELVIS_TILT_DEG: f64 = 35.0;

/// Pixels of the underwear's upper edge within this distance of the consensus line are its
/// edge; the rest is an arm crossing it, pixels.
const PELVIS_INLIER_PX: f64 = 1.5;

/// Share of the underwear's width left out at each end of its top edge (the corners).
const PELVIS_END_TRIM_FRACTION: f64 = 0.1;

/// The points of a garment's edge (`out` pointing away from the garment) that the picture
/// shows: those whose step to what lies beyond, on the grey or on the white level, is at
/// least [`SEEN_EDGE_FRACTION`] of the edge's strongest (its 90th percentile). Where white
/// underwear passes in front of a white box of the background the box hides its edge, and
/// the mask's top there is the box's lower side: on a render where that side lay level
/// beside an edge tilted 5 deg, the pelvis was read 5-8 deg off for 5 frames.
fn seen_edge(
    gray: &GrayImage,
    white: &GrayImage,
    points: Vec<ImagePoint>,
    out: ImageVector,
) -> Vec<ImagePoint> {
    let step = |p: ImagePoint| edge_contrast(gray, p, out).max(edge_contrast(white, p, out));
    let steps: Vec<f64> = points.iter().map(|&p| step(p)).collect();
    let mut sorted = steps.clone();
    sorted.sort_by(f64::total_cmp);
    let Some(&strong) = sorted.get(sorted.len() * 9 / 10) else {
        return points;
    };
    points
        .into_iter()
        .zip(steps)
        .filter(|&(_, s)| s >= SEEN_EDGE_FRACTION * strong)
        .map(|(p, _)| p)
        .collect()
}

/// Share of an edge's strongest step (grey or white level) that a point of it must reach to
/// be seen ([`seen_edge`]). On 117 renders, at 0.5 only the render with the hidden edge
/// changed much (hip RMSD 2.01 -> 1.02 deg); at 0.8 the columns at the edge's blurred
/// corners go too (2.01 -> 0.91), and hip RMSD fell on 104 renders, by 0.045 deg in the mean
/// (|delta| by 0.034), and rose on 7 by at most 0.04; at 0.9 six frames were lost.
const SEEN_EDGE_FRACTION: f64 = 0.8;

/// The topmost pixel of every column of a mask that has one, without `trim` of those columns at
/// each end.
fn top_edge(mask: &GrayImage, trim: f64) -> Vec<(u32, u32)> {
    let (w, h) = mask.dimensions();
    let raw = mask.as_raw();
    let tops: Vec<(u32, u32)> = (0..w)
        .filter_map(|x| {
            (0..h)
                .find(|&y| raw[(y * w + x) as usize] != 0)
                .map(|y| (x, y))
        })
        .collect();
    let cut = (trim * tops.len() as f64).round() as usize;
    if tops.len() <= 2 * cut {
        return Vec::new();
    }
    tops[cut..tops.len() - cut].to_vec()
}

#[derive(Default)]
struct LegOverlay {
    foot_prior: Option<FootPrior>,
    /// Number of places where the sock's cut edge meets the skeleton.
    ankle_hits: usize,
    underwear: Option<GrayImage>,
    sock: Option<GrayImage>,
    intersections: Vec<ImagePoint>,
    circles: Vec<OverlayCircle>,
}

/// The edge pixel nearest to any skeleton pixel, if within `max_px`.
fn nearest_to_skeleton(
    edge: &[(u32, u32)],
    skeleton: &[(u32, u32)],
    max_px: f64,
) -> Option<ImagePoint> {
    let mut best: Option<(f64, (u32, u32))> = None;
    for &(x, y) in edge {
        for &(sx, sy) in skeleton {
            let d = (f64::from(x) - f64::from(sx)).hypot(f64::from(y) - f64::from(sy));
            if d <= max_px && best.is_none_or(|b| d < b.0) {
                best = Some((d, (x, y)));
            }
        }
    }
    best.map(|(_, (x, y))| ImagePoint::new(f64::from(x), f64::from(y)))
}

/// Knee flexion from which the knee is taken where the M1 and M2 circles cross, degrees.
pub const KNEE_FROM_CIRCLES_MIN_DEG: f64 = 20.0;

/// How far around the previous frame's foot the sock pixels of a merged blob are kept, px.
const PRIOR_MARGIN_PX: f64 = 3.0;

/// … and how far above the previous sole line, pixels (the band the sole can move in).
const PRIOR_BAND_PX: f64 = 12.0;

/// Largest change of the foot's angle from the previous frame's foot accepted when the
/// socks are merged, degrees; a larger one is reported as not measured.
const PRIOR_MAX_TURN_DEG: f64 = 14.0;

/// Where the foot was, relative to the ankle, in the foot's own frame (`u` forward along the
/// sole, `w` down from the ankle), pixels: for the next frame when the socks merge.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FootPrior {
    theta_deg: f64,
    heel_u_px: f64,
    toe_u_px: f64,
    sole_w_px: f64,
}

/// The foot axis: a line fitted to the rear part of the sock's lower envelope, seen along a
/// direction first guessed perpendicular to the shank, then refined twice.
fn foot_axis(
    sock: &GrayImage,
    pictures: Option<(&GrayImage, &GrayImage)>,
    ankle: Option<ImagePoint>,
    shank: Option<ImageVector>,
    dir: WalkingDirection,
    prior: Option<FootPrior>,
    params: &HybridParams,
) -> Option<(SegmentAxis, FootPrior)> {
    let pixels: Vec<ImagePoint> = sock
        .enumerate_pixels()
        .filter(|p| p.2[0] != 0)
        .map(|p| ImagePoint::new(f64::from(p.0), f64::from(p.1)))
        .collect();
    if pixels.len() < 10 {
        return None;
    }
    let origin = ankle.unwrap_or(pixels[0]);
    let mut theta = match shank {
        Some(v) => theta_of(v, dir) + 90.0,
        None => 0.0,
    };
    // With the previous frame's foot (socks merged into one blob), keep only the pixels
    // around where that foot was, relative to the ankle.
    let pixels = match (prior, ankle) {
        (Some(pr), Some(_)) => {
            theta = pr.theta_deg;
            let u = unit_from_theta(theta, dir);
            let down = unit_from_theta(theta - 90.0, dir);
            let kept: Vec<ImagePoint> = pixels
                .iter()
                .copied()
                .filter(|&p| {
                    let v = origin.to(p);
                    let (cu, cw) = (dot(v, u), dot(v, down));
                    cu >= pr.heel_u_px - PRIOR_MARGIN_PX
                        && cu <= pr.toe_u_px + PRIOR_MARGIN_PX
                        && cw <= pr.sole_w_px + PRIOR_MARGIN_PX
                        && cw >= pr.sole_w_px - PRIOR_BAND_PX
                })
                .collect();
            if kept.len() < 10 {
                return None;
            }
            kept
        }
        _ => pixels,
    };
    let mut result = None;
    for _ in 0..3 {
        let u = unit_from_theta(theta, dir);
        let down = unit_from_theta(theta - 90.0, dir);
        let coords: Vec<(f64, f64)> = pixels
            .iter()
            .map(|&p| {
                let v = origin.to(p);
                (dot(v, u), dot(v, down))
            })
            .collect();
        let u_min = coords.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
        let u_max = coords.iter().map(|c| c.0).fold(f64::NEG_INFINITY, f64::max);
        let length = u_max - u_min;
        if length < 4.0 {
            return result;
        }
        // Per 1-px bin along the foot, the lowest sock pixel: the lower edge.
        let bins = length.ceil() as usize + 1;
        let mut envelope: Vec<Option<(f64, f64)>> = vec![None; bins];
        for &(cu, cw) in &coords {
            let b = (cu - u_min).round() as usize;
            if envelope[b].is_none_or(|e| cw > e.1) {
                envelope[b] = Some((cu, cw));
            }
        }
        let from = params.heel_skip_fraction * length;
        let to = params.rear_sole_fraction * length;
        let along_sole: Vec<ImagePoint> = envelope
            .iter()
            .flatten()
            .filter(|e| e.0 - u_min >= from && e.0 - u_min <= to)
            .map(|&(cu, cw)| {
                ImagePoint::new(
                    origin.x + cu * u.dx + cw * down.dx,
                    origin.y + cu * u.dy + cw * down.dy,
                )
            })
            .collect();
        // The sole's edge on the grey, or on the white level where only that shows it: a
        // pale green box under the sock (218, 234, 226) is 12 grey levels under the white,
        // 34 white levels. Not the white level everywhere: made of the colours, which the
        // sensor's noise and the codec's blur spoil more than the grey, it placed the soles
        // less well (ankle RMSD up on 60 of 65 renders, by up to 0.38 deg).
        let sole: Vec<ImagePoint> = match pictures {
            Some((gray, white)) => along_sole
                .iter()
                .filter_map(|&p| {
                    let seen = |g: &GrayImage| edge_contrast(g, p, down) >= SOLE_MIN_CONTRAST;
                    let g = [gray, white].into_iter().find(|&g| seen(g))?;
                    Some(offset(p, down, edge_offset_px(g, p, down)))
                })
                .collect(),
            None => along_sole.clone(),
        };
        // Where the sock stands over something as pale as itself, the mask's lower edge is
        // where that thing begins, not the sole: such a foot is not seen.
        if 2 * sole.len() < along_sole.len() {
            return None;
        }
        let line = fit_line_robust(&sole, 1.0)?;
        // The foot points forward: theta(foot) in (-90, 90).
        let mut d = line.direction;
        if walk_from_image(d, dir).forward < 0.0 {
            d = ImageVector {
                dx: -d.dx,
                dy: -d.dy,
            };
        }
        theta = theta_of(d, dir);
        let rear = offset(origin, u, u_min);
        let heel = offset(line.point, d, dot(line.point.to(rear), d));
        let sole_w_px = dot(origin.to(line.point), unit_from_theta(theta - 90.0, dir));
        result = Some((
            SegmentAxis {
                segment: Segment::Foot,
                from: heel,
                to: offset(heel, d, length),
            },
            FootPrior {
                theta_deg: theta,
                heel_u_px: u_min,
                toe_u_px: u_max,
                sole_w_px,
            },
        ));
    }
    if let (Some(pr), Some((_, now))) = (prior, result) {
        if (now.theta_deg - pr.theta_deg).abs() > PRIOR_MAX_TURN_DEG {
            return None;
        }
    }
    result
}

/// How far, pixels, beyond the last garment pixel `p` along the unit `out` the picture's
/// edge lies: where the grey level, sampled bilinearly every quarter pixel, falls through
/// the middle between the garment's (1-2 px inside) and what is beyond (2-3 px out). Half a
/// pixel, the edge of a mask, where the two differ by under [`EDGE_MIN_CONTRAST`] or the
/// profile does not cross within a pixel of it. A small sock's sole read on whole pixels
/// tilted the foot by up to 3.5 degrees, on the profile by 0.85.
fn edge_offset_px(gray: &GrayImage, p: ImagePoint, out: ImageVector) -> f64 {
    let at = |t: f64| gray_bilinear(gray, p.x + t * out.dx, p.y + t * out.dy);
    let (inside, beyond) = edge_sides(gray, p, out);
    if (inside - beyond).abs() < EDGE_MIN_CONTRAST {
        return 0.5;
    }
    let mid = 0.5 * (inside + beyond);
    let above = |v: f64| (v - mid) * (inside - beyond) > 0.0;
    let mut t = -0.5;
    let mut prev = at(t);
    while t < 1.5 {
        let next = at(t + 0.25);
        if above(prev) && !above(next) {
            return t + 0.25 * (prev - mid) / (prev - next);
        }
        prev = next;
        t += 0.25;
    }
    0.5
}

/// Least grey-level step across a garment's edge that [`edge_offset_px`] places to a
/// fraction of a pixel.
const EDGE_MIN_CONTRAST: f64 = 30.0;

/// The mean grey level 1-2 px inside a garment's last pixel `p` and 2-3 px beyond it, along
/// the unit `out`.
fn edge_sides(gray: &GrayImage, p: ImagePoint, out: ImageVector) -> (f64, f64) {
    let at = |t: f64| gray_bilinear(gray, p.x + t * out.dx, p.y + t * out.dy);
    (0.5 * (at(-2.0) + at(-1.0)), 0.5 * (at(2.0) + at(3.0)))
}

/// How much brighter a garment is than what lies beyond its edge at `p` along `out`, grey
/// levels ([`edge_sides`]).
fn edge_contrast(gray: &GrayImage, p: ImagePoint, out: ImageVector) -> f64 {
    let (inside, beyond) = edge_sides(gray, p, out);
    inside - beyond
}

/// Least step, grey levels, from a sock to what is under its sole for the sole's edge to be
/// seen: the lower edge of a sock over a box as pale as itself is the box's.
const SOLE_MIN_CONTRAST: f64 = 15.0;

/// `gray` at `(x, y)`, bilinear, the border replicated.
fn gray_bilinear(gray: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = gray.dimensions();
    if w == 0 || h == 0 {
        return 0.0;
    }
    let x = x.clamp(0.0, f64::from(w - 1));
    let y = y.clamp(0.0, f64::from(h - 1));
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - f64::from(x0), y - f64::from(y0));
    let g = |x: u32, y: u32| f64::from(gray.get_pixel(x, y)[0]);
    let top = g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx;
    let bottom = g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Measures one frame: `gray` the picture, `foreground` the subject's mask (0/255, same size).
/// The garments are told by their grey level; with the colour frame, use
/// [`measure_hybrid_frame_in_colour`], as the trial does.
///
/// `sock_hint`: where the sock of the leg in focus is expected (e.g. from the previous
/// frame); the sock candidate nearest to it is used. Without a hint the largest sock is used.
/// Angles that cannot be measured are `None` in the result, never guessed.
///
/// # Errors
/// [`HybridError::MaskSize`] when the mask's size differs from the frame's;
/// [`HybridError::InvalidScale`] / [`HybridError::MissingMeasurement`] for a bad setup.
pub fn measure_hybrid_frame(
    gray: &GrayImage,
    foreground: &GrayImage,
    setup: &HybridSetup,
    params: &HybridParams,
    sock_hint: Option<ImagePoint>,
) -> Result<HybridFrameResult, HybridError> {
    measure_frame_with(
        gray,
        WhiteSource::Gray,
        foreground,
        setup,
        params,
        sock_hint,
    )
}

/// [`measure_hybrid_frame`] with the colour frame `rgb` and the exposure gain `gray` was
/// divided by: the garments are the foreground pixels whose white level
/// ([`white_level_at_unit_gain`]), not whose grey, is over the threshold, as in
/// [`measure_hybrid_trial`]. Pale skin is as bright in grey as a shaded sock, not in white
/// level.
///
/// # Errors
/// As [`measure_hybrid_frame`]; [`HybridError::MaskSize`] for a colour frame of another size.
pub fn measure_hybrid_frame_in_colour(
    gray: &GrayImage,
    rgb: &RgbImage,
    gain: (f64, f64),
    foreground: &GrayImage,
    setup: &HybridSetup,
    params: &HybridParams,
    sock_hint: Option<ImagePoint>,
) -> Result<HybridFrameResult, HybridError> {
    let white = WhiteSource::Colour(rgb, gain);
    measure_frame_with(gray, white, foreground, setup, params, sock_hint)
}

fn measure_frame_with(
    gray: &GrayImage,
    white: WhiteSource<'_>,
    foreground: &GrayImage,
    setup: &HybridSetup,
    params: &HybridParams,
    sock_hint: Option<ImagePoint>,
) -> Result<HybridFrameResult, HybridError> {
    let analysis = analyse_frame(gray, white, foreground, setup, params, None)?;
    let sock_hint = sock_hint.map(|h| analysis.to_crop(h));
    let sock = match sock_hint {
        Some(hint) => analysis.socks.iter().copied().min_by(|&a, &b| {
            let da = dist(analysis.labels.blobs[a as usize - 1].centroid, hint);
            let db = dist(analysis.labels.blobs[b as usize - 1].centroid, hint);
            da.total_cmp(&db)
        }),
        None => analysis.socks.first().copied(),
    };
    let (mut measurement, leg) = match sock {
        Some(label) => measure_leg(&analysis, label, None, None, setup, params),
        None => (HybridMeasurement::default(), LegOverlay::default()),
    };
    analysis.shift_out(&mut measurement);
    let (ox, oy) = analysis.origin;
    let shift = |p: ImagePoint| ImagePoint::new(p.x + f64::from(ox), p.y + f64::from(oy));
    let full = |m: &GrayImage| uncrop(m, analysis.origin, analysis.frame_size);
    Ok(HybridFrameResult {
        measurement,
        overlay: HybridOverlay {
            garment_threshold: analysis.threshold,
            garments: full(&analysis.garments),
            underwear: leg.underwear.as_ref().map(full),
            sock: leg.sock.as_ref().map(full),
            skeleton_px: analysis
                .skeleton_list
                .iter()
                .map(|&(x, y)| [x + ox, y + oy])
                .collect(),
            intersections: leg.intersections.into_iter().map(shift).collect(),
            circles: leg
                .circles
                .into_iter()
                .map(|c| OverlayCircle {
                    center: shift(c.center),
                    radius_px: c.radius_px,
                })
                .collect(),
        },
    })
}

/// Gives the subject's foreground mask (0/255, the frame's size) for each frame in turn.
///
/// The MoG segmentation implements this; [`StaticBackground`] is the simplest model.
pub trait ForegroundModel {
    /// The foreground of `frame`; called once per frame, in order.
    ///
    /// # Errors
    /// Whatever the model cannot do with this frame.
    fn foreground(&mut self, frame: &Frame) -> Result<GrayImage, HybridError>;

    /// The foregrounds of consecutive `frames`, in order. A model without state between
    /// frames computes them at once on the rayon pool; the default calls
    /// [`ForegroundModel::foreground`] for each in turn.
    fn foregrounds(&mut self, frames: &[Frame]) -> Vec<Result<GrayImage, HybridError>> {
        frames.iter().map(|f| self.foreground(f)).collect()
    }

    /// The exposure gain of `frame` against the model's picture of the scene, a line across
    /// the picture `a + b x` ([`gain_across`]); the default `(1, 0)` (no exposure change).
    /// The frame is measured brought back to that exposure ([`gray_at_unit_gain`]), so
    /// the grey levels the measurement compares (the far leg in the shade, the garments'
    /// threshold, edges) do not shrink and grow with the light.
    fn exposure_gain(&self, frame: &Frame) -> (f64, f64) {
        let _ = frame;
        (1.0, 0.0)
    }

    /// [`ForegroundModel::exposure_gain`] of each of `frames`, in order; the default calls
    /// it for each in turn.
    fn exposure_gains(&self, frames: &[Frame]) -> Vec<(f64, f64)> {
        frames.iter().map(|f| self.exposure_gain(f)).collect()
    }
}

/// The white level of `rgb`: twice each pixel's darkest channel less its brightest (0 at
/// the least), divided by the exposure gain like the grey picture ([`gray_at_unit_gain`]).
/// For a neutral pixel it is its grey level; a white garment is bright in every channel,
/// while skin, the palest too, is darker in blue than in red: 224, 172, 140 (grey 183, as
/// bright as a sock in the far leg's shade) is at 56, 240, 200, 180 at 120. On the darkest
/// channel alone that skin, at 180, was still over Otsu's threshold between its shade and
/// the white.
pub fn white_level_at_unit_gain(rgb: &RgbImage, gain: (f64, f64)) -> GrayImage {
    white_level_in(rgb, (0, 0), rgb.dimensions(), gain)
}

/// [`white_level_at_unit_gain`] of the `size` pixels of `rgb` from `origin` (inside it), its
/// rows read in place; `gain` is the whole frame's line `a + b x`.
fn white_level_in(
    rgb: &RgbImage,
    origin: (u32, u32),
    (w, h): (u32, u32),
    (a, b): (f64, f64),
) -> GrayImage {
    let (x0, y0) = (origin.0 as usize, origin.1 as usize);
    let stride = 3 * rgb.width() as usize;
    let mut level = GrayImage::new(w, h);
    if w > 0 {
        for (y, dst) in level.as_mut().chunks_exact_mut(w as usize).enumerate() {
            let start = (y0 + y) * stride + 3 * x0;
            let row = &rgb.as_raw()[start..start + 3 * w as usize];
            for (d, p) in dst.iter_mut().zip(row.chunks_exact(3)) {
                *d = white_level_of(p);
            }
        }
    }
    // The gain line in the region's own columns.
    gray_at_unit_gain(level, (a + b * f64::from(origin.0), b))
}

/// Twice the darkest channel of `p` (RGB) less its brightest, at 0 at the least.
fn white_level_of(p: &[u8]) -> u8 {
    let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
    (2 * i16::from(lo) - i16::from(hi)).max(0) as u8
}

/// `gray` divided by the exposure gain `a + b x` ([`gain_across`]) it was taken at: the
/// frame as it would look at the exposure of the background it was compared with. Every
/// pixel is divided, the saturated ones too: they pile up at `255 / gain` as they piled up at
/// 255 (left at 255 above their divided neighbours, they made a white garment in a bright
/// frame look like two, one darker). Within 1 % of a unit gain, `gray` as it is.
pub fn gray_at_unit_gain(mut gray: GrayImage, (a, b): (f64, f64)) -> GrayImage {
    let w = gray.width() as usize;
    if w == 0 || is_unit_gain((a, b), gray.width()) {
        return gray;
    }
    let divided = |v: u8, gain: f64| (f64::from(v) / gain.max(1e-3)).round().min(255.0) as u8;
    if (b * w as f64).abs() < 1e-3 {
        // One gain over the picture (to 0.1 %): a table of the 256 grey levels.
        let gain = a + b * w as f64 / 2.0;
        let table: [u8; 256] = std::array::from_fn(|v| divided(v as u8, gain));
        gray.iter_mut().for_each(|v| *v = table[usize::from(*v)]);
        return gray;
    }
    let scale: Vec<f32> = (0..w)
        .map(|x| 1.0 / (a + b * x as f64).max(1e-3) as f32)
        .collect();
    for row in gray.as_mut().chunks_exact_mut(w) {
        for (v, &k) in row.iter_mut().zip(&scale) {
            *v = (f32::from(*v) * k).round().min(255.0) as u8;
        }
    }
    gray
}

/// Foreground by difference from a picture of the empty scene ("clean plate").
#[derive(Clone, Debug)]
pub struct StaticBackground {
    /// The empty scene, same size as the frames.
    pub background: Arc<RgbImage>,
    /// A pixel is foreground when a channel differs from the background by more than this.
    pub threshold: u8,
}

impl ForegroundModel for StaticBackground {
    fn foreground(&mut self, frame: &Frame) -> Result<GrayImage, HybridError> {
        self.of(frame)
    }

    fn exposure_gain(&self, frame: &Frame) -> (f64, f64) {
        gain_across(&frame.rgb, &self.background)
    }

    fn exposure_gains(&self, frames: &[Frame]) -> Vec<(f64, f64)> {
        frames.par_iter().map(|f| self.exposure_gain(f)).collect()
    }

    fn foregrounds(&mut self, frames: &[Frame]) -> Vec<Result<GrayImage, HybridError>> {
        let this = &*self;
        frames.par_iter().map(|f| this.of(f)).collect()
    }
}

impl StaticBackground {
    fn of(&self, frame: &Frame) -> Result<GrayImage, HybridError> {
        if frame.rgb.dimensions() != self.background.dimensions() {
            return Err(HybridError::MaskSize {
                mask_width: self.background.width(),
                mask_height: self.background.height(),
                frame_width: frame.rgb.width(),
                frame_height: frame.rgb.height(),
            });
        }
        Ok(foreground_from_background(
            &frame.rgb,
            &self.background,
            self.threshold,
        ))
    }
}

/// Foreground (0/255) where a channel of `frame` differs from `background` by more than
/// `threshold`, its one-pixel seams bridged, keeping only the largest 8-connected component
/// (the subject).
///
/// A white pixel (luma at least 150, its channels within 40 grey levels) off the background
/// by more than half the threshold, and [whiter than it](whiter_than_behind), is foreground
/// too where it joins, through such pixels, one over the threshold: a white sock over a pale
/// box of the background is lost otherwise, cut across, and its foot line tilts with the
/// cut; white underwear over a cream box leaves a hole across the hips, and the near leg
/// hangs from the torso by a thread.
///
/// The camera's exposure may drift from the background's: the background is first scaled by
/// the frame's gain, a line across the picture ([`gain_across`]), wherever that gain is more
/// than 1 % away from 1.
///
/// # Panics
/// If the two images differ in size.
pub fn foreground_from_background(
    frame: &RgbImage,
    background: &RgbImage,
    threshold: u8,
) -> GrayImage {
    assert_eq!(frame.dimensions(), background.dimensions(), "image sizes");
    let (w, _) = frame.dimensions();
    // Per pixel: over the threshold, white and over half of it, or neither.
    let mut class = GrayImage::new(frame.width(), frame.height());
    let (t, low) = (f32::from(threshold), f32::from(threshold / 2));
    let classify = |p: &[u8], q: [f32; 3]| -> u8 {
        let d = [
            f32::from(p[0]) - q[0],
            f32::from(p[1]) - q[1],
            f32::from(p[2]) - q[2],
        ];
        let off = d[0].abs().max(d[1].abs()).max(d[2].abs());
        if off > t {
            OVER_THRESHOLD
        } else if off > low && is_white(p) && whiter_than_behind(p, d, low) {
            WHITE_OVER_HALF
        } else {
            0
        }
    };
    let (a, b) = gain_across(frame, background);
    if !is_unit_gain((a, b), w) && w > 0 {
        let gains: Vec<f32> = (0..w).map(|x| (a + b * f64::from(x)) as f32).collect();
        for ((crow, frow), brow) in class
            .as_mut()
            .chunks_exact_mut(w as usize)
            .zip(frame.as_raw().chunks_exact(3 * w as usize))
            .zip(background.as_raw().chunks_exact(3 * w as usize))
        {
            for (((dst, p), q), &g) in crow
                .iter_mut()
                .zip(frow.chunks_exact(3))
                .zip(brow.chunks_exact(3))
                .zip(&gains)
            {
                // A camera saturates: the background brightened past white is white.
                let q = [0, 1, 2].map(|c| (g * f32::from(q[c])).min(255.0));
                *dst = classify(p, q);
            }
        }
    } else {
        for (dst, (p, q)) in class.iter_mut().zip(
            frame
                .as_raw()
                .chunks_exact(3)
                .zip(background.as_raw().chunks_exact(3)),
        ) {
            *dst = classify(p, [0, 1, 2].map(|c| f32::from(q[c])));
        }
    }
    let mask = hysteresis(&class);
    // A one-pixel seam where the background matches the subject must not cut a limb off
    // before the largest component is taken.
    let mask = bridge_one_pixel_gaps(&mask);
    let labels = label_components(&mask);
    match labels.blobs.iter().max_by_key(|b| b.area_px) {
        Some(b) => labels.mask_of(&[b.label]),
        None => mask,
    }
}

/// Grey level from which a channel counts as saturated: brighter still, it reads the same.
const SATURATED_LEVEL: u8 = 254;

/// Whether a white pixel `p`, `d` brighter than the background behind it per channel, is
/// whiter than that background: either brighter than it by more than `low` in every channel
/// the camera did not saturate (in a saturated one how much brighter is lost: a white sock
/// in a brightening light over a pale box reads 255 where the box does too), or darker in
/// none by more than the camera's noise ([`NOT_DARKER_FRACTION`] of `low`), or more neutral
/// than it by more than `low` (its channels' spread that much under the background's). White
/// reflects every channel at least as well as any surface behind it; a tinted one (a cream
/// box) differs from it in the channel it absorbs only, and the box itself differs from its
/// picture by the camera's noise, under half the threshold. But a sock is not quite white:
/// at 232 over a pale pink box (248, 220, 249) it is darker by 16 in red and blue and
/// brighter by 12 in green, and only its neutrality tells it. A shadow keeps the tint of
/// what it falls on, scaled with it: one off the background by less than the threshold
/// (stronger ones are foreground anyway) dims it by under 30 / 255 and takes under 12 % of
/// the tint off, at most 8 levels of the strongest tint a pale surface has.
fn whiter_than_behind(p: &[u8], d: [f32; 3], low: f32) -> bool {
    let more_neutral = || {
        let spread = |v: [f32; 3]| v[0].max(v[1]).max(v[2]) - v[0].min(v[1]).min(v[2]);
        let pixel = [0, 1, 2].map(|c| f32::from(p[c]));
        spread([0, 1, 2].map(|c| pixel[c] - d[c])) - spread(pixel) > low
    };
    (0..3).all(|c| p[c] >= SATURATED_LEVEL || d[c] > low)
        || (0..3).all(|c| d[c] >= -NOT_DARKER_FRACTION * low)
        || more_neutral()
}

/// How much darker than the background, as a fraction of half the threshold, a white
/// pixel may be in a channel and still count as no darker: the camera's noise.
const NOT_DARKER_FRACTION: f32 = 0.25;

/// Luma at or above which a neutral pixel may be a white garment.
const WHITE_MIN_LUMA: u8 = 150;
/// Largest spread between a white garment's channels, grey levels.
const WHITE_MAX_SPREAD: u8 = 40;
/// [`foreground_from_background`]'s classes: off by more than the threshold; white and
/// brighter than the background by more than half of it in every channel.
const OVER_THRESHOLD: u8 = 2;
const WHITE_OVER_HALF: u8 = 1;

/// A bright neutral pixel: luma at least [`WHITE_MIN_LUMA`], channels within
/// [`WHITE_MAX_SPREAD`].
fn is_white(p: &[u8]) -> bool {
    let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
    hi - lo <= WHITE_MAX_SPREAD && crate::video::luma_bt601(p) >= WHITE_MIN_LUMA
}

/// The pixels of `class` [`OVER_THRESHOLD`], with those [`WHITE_OVER_HALF`] that are
/// 8-connected to them through such pixels (0/255).
fn hysteresis(class: &GrayImage) -> GrayImage {
    let (w, h) = class.dimensions();
    let components = label_runs(class, |v| v != 0, true);
    let wu = w as usize;
    let mut strong = vec![false; components.count];
    for (run, &c) in components.runs.iter().zip(&components.component) {
        let row = &class.as_raw()[run.y as usize * wu..][run.x0 as usize..run.x1 as usize];
        if row.contains(&OVER_THRESHOLD) {
            strong[c as usize] = true;
        }
    }
    let mut mask = GrayImage::new(w, h);
    for (run, &c) in components.runs.iter().zip(&components.component) {
        if strong[c as usize] {
            mask.as_mut()[run.y as usize * wu..][run.x0 as usize..run.x1 as usize].fill(ON);
        }
    }
    mask
}

/// One frame of a [`HybridRun`].
#[derive(Clone, Debug, PartialEq)]
pub struct HybridTrialFrame {
    /// Frame number in the video.
    pub frame: usize,
    /// Presentation time, seconds.
    pub time_s: f64,
    /// What was measured with the sock of the leg in focus (all `None` where no sock was).
    pub measurement: HybridMeasurement,
}

/// The result of [`measure_hybrid_trial`].
#[derive(Clone, Debug, PartialEq)]
pub struct HybridRun {
    /// One entry per processed frame, in order.
    pub frames: Vec<HybridTrialFrame>,
    /// Share of the frames in which the sock of the leg in focus was seen, [0, 1].
    pub sock_visibility: f64,
    /// Number of sock tracks found (2 when the contralateral sock was seen and eliminated).
    pub sock_tracks: usize,
}

/// A sock followed from frame to frame by its ankle point.
struct SockTrack {
    last_pos: usize,
    last_ankle: ImagePoint,
    /// Per frame position: the measurement with this sock, if it was seen.
    frames: Vec<Option<HybridMeasurement>>,
    /// Sum and count of the sock's mean grey level over the frames it had a blob to itself.
    grey_sum: f64,
    own_frames: usize,
    /// The last foot seen, for frames where the socks merge.
    foot_prior: Option<FootPrior>,
    /// The frame position it was seen at.
    foot_prior_pos: usize,
}

impl SockTrack {
    fn seen(&self) -> usize {
        self.frames.iter().filter(|f| f.is_some()).count()
    }

    fn mean_grey(&self) -> f64 {
        if self.own_frames == 0 {
            0.0
        } else {
            self.grey_sum / self.own_frames as f64
        }
    }
}

/// Frames a sock track may go unseen and still be continued.
const MAX_SOCK_GAP_FRAMES: usize = 5;

/// A track of the leg in focus that broke ([`join_fragments`]) is at least this bright,
/// relative to the chosen track, grey levels: the far leg's sock, in the shade, was 11 to 52
/// levels darker on the renders.
const FRAGMENT_MAX_DARKER: f64 = 5.0;

/// The chosen track's frames, with those of the other tracks that are the same sock's before
/// or after a break: seen only where the chosen one is not, starting or ending within
/// `2 MAX_SOCK_GAP_FRAMES` of it, and not darker by more than [`FRAGMENT_MAX_DARKER`]. On a
/// 320 × 240 render the near sock's ankle went unfound for five frames, one more than a
/// track may miss, and the 23 frames before the break were dropped as another track's.
/// Joined, a track never overlaps the chosen one, so no frame is measured twice; the far
/// sock's track is darker, or seen at the same time as the near one.
fn join_fragments(chosen: SockTrack, others: Vec<SockTrack>) -> Vec<Option<HybridMeasurement>> {
    let seen_frames = |frames: &[Option<HybridMeasurement>]| -> Vec<usize> {
        frames
            .iter()
            .enumerate()
            .filter(|(_, m)| m.is_some())
            .map(|(i, _)| i)
            .collect()
    };
    let grey = chosen.mean_grey();
    let mut frames = chosen.frames;
    let mut by_seen = others;
    by_seen.sort_by_key(|t| std::cmp::Reverse(t.seen()));
    for mut other in by_seen {
        let mine = seen_frames(&frames);
        let theirs = seen_frames(&other.frames);
        let (Some(&first), Some(&last)) = (theirs.first(), theirs.last()) else {
            continue;
        };
        let overlaps = theirs.iter().any(|&i| frames[i].is_some());
        let near = mine.iter().any(|&i| {
            i.abs_diff(first) <= 2 * MAX_SOCK_GAP_FRAMES
                || i.abs_diff(last) <= 2 * MAX_SOCK_GAP_FRAMES
        });
        if overlaps || !near || other.mean_grey() < grey - FRAGMENT_MAX_DARKER {
            continue;
        }
        for &i in &theirs {
            frames[i] = other.frames[i].take();
        }
    }
    frames
}

/// Measures every frame of `source` (or of `frame_range`, `[first, end)`), and reports the
/// leg whose sock is seen in the most frames: the contralateral sock is hidden behind the
/// near leg for part of each stride. Socks are followed frame to frame by their ankle point
/// (so two socks merged into one blob are still told apart by their cuffs); when two tracks
/// are seen about equally often (within 10 % of the frames), the brighter sock, the one
/// nearer the camera and the light, is taken.
///
/// `foreground` gives each frame's subject mask. Progress is reported once per frame;
/// `Break` stops with [`HybridError::Cancelled`].
///
/// # Errors
/// [`HybridError::FrameRange`], [`HybridError::Video`], the setup's and the foreground
/// model's errors, [`HybridError::Cancelled`].
pub fn measure_hybrid_trial(
    source: &mut dyn FrameSource,
    foreground: &mut dyn ForegroundModel,
    setup: &HybridSetup,
    params: &HybridParams,
    frame_range: Option<[usize; 2]>,
    on_progress: &mut ProgressFn,
) -> Result<HybridRun, HybridError> {
    setup.validate()?;
    let frame_count = source.info().frame_count;
    let [first, end] = frame_range.unwrap_or([0, frame_count]);
    if first >= end || end > frame_count {
        return Err(HybridError::FrameRange {
            first,
            end,
            frame_count,
        });
    }
    let n = end - first;
    let step_px = params.max_sock_step_fraction * (setup.m1_px() + setup.m2_px());
    let mut tracks: Vec<SockTrack> = Vec::new();
    let mut times = Vec::with_capacity(n);
    // Frames are read and segmented here, in order, one batch ahead, while the pool
    // analyses the batch before (garments, far leg, skeleton, and each sock measured as if
    // it were the only one); then the socks are followed in order, and a sock is measured
    // again only where the track's hint or foot could change its result.
    let mut next = read_batch(
        source,
        foreground,
        first..end.min(first + TRIAL_BATCH_FRAMES),
    )?;
    let mut pos = 0usize;
    // The skin's valley over its main mode in every frame so far where it was found.
    let mut shade_ratios: Vec<f64> = Vec::new();
    while !next.is_empty() {
        let batch = std::mem::take(&mut next);
        let shade_fallback = shade_fallback_of(&shade_ratios);
        let batch_end = first + pos + batch.len();
        let mut prepared: Vec<Result<PreparedFrame, HybridError>> = Vec::new();
        let mut read: Result<Vec<ReadFrame>, HybridError> = Ok(Vec::new());
        rayon::in_place_scope(|scope| {
            let prepared = &mut prepared;
            scope.spawn(move |_| {
                *prepared = batch
                    .into_par_iter()
                    .map(|f| prepare_frame(f, setup, params, shade_fallback))
                    .collect();
            });
            read = read_batch(
                source,
                foreground,
                batch_end..end.min(batch_end + TRIAL_BATCH_FRAMES),
            );
        });
        next = read?;
        for frame in prepared {
            let frame = frame?;
            shade_ratios.extend(frame.analysis.shade_ratio);
            times.push((frame.index, frame.time_s));
            track_frame(&frame, pos, n, step_px, &mut tracks, setup, params);
            pos += 1;
            if on_progress(Progress {
                done: pos as u64,
                total: Some(n as u64),
            })
            .is_break()
            {
                return Err(HybridError::Cancelled);
            }
        }
    }
    let tie = n / 10;
    let best = tracks.iter().enumerate().max_by(|(_, a), (_, b)| {
        let (sa, sb) = (a.seen(), b.seen());
        if sa.abs_diff(sb) > tie {
            sa.cmp(&sb)
        } else {
            a.mean_grey().total_cmp(&b.mean_grey())
        }
    });
    let chosen = best.map(|(i, _)| i);
    let track_count = tracks.len();
    let mut chosen_frames = match chosen {
        Some(i) => {
            let track = tracks.swap_remove(i);
            join_fragments(track, tracks)
        }
        None => vec![None; n],
    };
    let visible = chosen_frames.iter().filter(|m| m.is_some()).count();
    drop_feet_of_misshapen_socks(&mut chosen_frames);
    reject_outliers(&mut chosen_frames);
    let frames = times
        .into_iter()
        .zip(chosen_frames)
        .map(|((frame, time_s), m)| HybridTrialFrame {
            frame,
            time_s,
            measurement: m.unwrap_or_default(),
        })
        .collect();
    Ok(HybridRun {
        frames,
        sock_visibility: visible as f64 / n as f64,
        sock_tracks: track_count,
    })
}

/// Frames of a trial with the far leg's shade found by the skin's histogram before its
/// median place (the valley over the main mode) stands in where none is found
/// ([`near_silhouette`]).
pub const MIN_SHADE_FRAMES: usize = 5;

/// Frames read ahead and analysed together in [`measure_hybrid_trial`].
pub const TRIAL_BATCH_FRAMES: usize = 16;

/// A frame as read, its foreground mask and its exposure gain
/// ([`ForegroundModel::exposure_gain`]).
type ReadFrame = (Frame, GrayImage, (f64, f64));

fn read_batch(
    source: &mut dyn FrameSource,
    foreground: &mut dyn ForegroundModel,
    indices: std::ops::Range<usize>,
) -> Result<Vec<ReadFrame>, HybridError> {
    let first = indices.start;
    let frames = source
        .frames(indices)
        .into_iter()
        .enumerate()
        .map(|(k, frame)| {
            frame.map_err(|source| HybridError::Video {
                frame: first + k,
                source,
            })
        })
        .collect::<Result<Vec<Frame>, HybridError>>()?;
    let masks = foreground.foregrounds(&frames);
    let gains = foreground.exposure_gains(&frames);
    frames
        .into_iter()
        .zip(masks)
        .zip(gains)
        .map(|((frame, mask), gain)| Ok((frame, mask?, gain)))
        .collect()
}

/// One sock measured as if it were the only one (no hint, no foot prior).
struct SockResult {
    label: u32,
    measurement: HybridMeasurement,
    foot_prior: Option<FootPrior>,
    ankle_hits: usize,
    grey: f64,
}

/// A frame analysed, with every sock candidate measured alone.
struct PreparedFrame {
    index: usize,
    time_s: f64,
    analysis: FrameAnalysis,
    socks: Vec<SockResult>,
}

fn prepare_frame(
    (frame, mask, gain): ReadFrame,
    setup: &HybridSetup,
    params: &HybridParams,
    shade_fallback: Option<f64>,
) -> Result<PreparedFrame, HybridError> {
    let (index, time_s) = (frame.index, frame.time_s);
    let gray = gray_at_unit_gain(frame.gray(), gain);
    let white = WhiteSource::Colour(&frame.rgb, gain);
    let analysis = analyse_frame(&gray, white, &mask, setup, params, shade_fallback)?;
    drop(frame);
    let socks = analysis
        .socks
        .iter()
        .map(|&label| {
            let (mut m, leg) = measure_leg(&analysis, label, None, None, setup, params);
            analysis.shift_out(&mut m);
            SockResult {
                label,
                measurement: m,
                foot_prior: leg.foot_prior,
                ankle_hits: leg.ankle_hits,
                grey: sock_grey(&analysis, label),
            }
        })
        .collect();
    Ok(PreparedFrame {
        index,
        time_s,
        analysis,
        socks,
    })
}

/// Pairs a frame's socks with the live tracks and records their measurements at `pos`.
fn track_frame(
    frame: &PreparedFrame,
    pos: usize,
    n: usize,
    step_px: f64,
    tracks: &mut Vec<SockTrack>,
    setup: &HybridSetup,
    params: &HybridParams,
) {
    let analysis = &frame.analysis;
    // Live tracks and sock blobs are paired nearest first, one to one; a track left
    // over (two socks merged into one blob) shares the nearest blob.
    let mut pairs: Vec<(f64, usize, u32)> = Vec::new();
    for (ti, t) in tracks.iter().enumerate() {
        let gap = pos - t.last_pos;
        if gap > MAX_SOCK_GAP_FRAMES {
            continue;
        }
        for &l in &analysis.socks {
            let d = bbox_distance(
                &analysis.labels.blobs[l as usize - 1],
                analysis.to_crop(t.last_ankle),
            );
            if d <= step_px * gap as f64 {
                pairs.push((d, ti, l));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut claims: Vec<(usize, u32)> = Vec::new();
    for &(_, ti, l) in &pairs {
        if !claims.iter().any(|c| c.0 == ti || c.1 == l) {
            claims.push((ti, l));
        }
    }
    for &(_, ti, l) in &pairs {
        if !claims.iter().any(|c| c.0 == ti) {
            claims.push((ti, l));
        }
    }
    let unclaimed: Vec<u32> = analysis
        .socks
        .iter()
        .copied()
        .filter(|l| !claims.iter().any(|c| c.1 == *l))
        .collect();
    for (ti, label) in claims.clone() {
        let own = claims.iter().filter(|c| c.1 == label).count() == 1;
        let Some(spec) = frame.socks.iter().find(|s| s.label == label) else {
            continue;
        };
        let (m, foot_prior) = if own && spec.ankle_hits <= 1 {
            // Alone in its blob, with at most one ankle: the hint cannot change it.
            (spec.measurement.clone(), spec.foot_prior)
        } else {
            let hint = Some(analysis.to_crop(tracks[ti].last_ankle));
            // The previous frames' foot, not one from before the sock was lost.
            let t = &tracks[ti];
            let fresh = pos - t.foot_prior_pos <= MAX_FOOT_PRIOR_AGE_FRAMES;
            let prior = if own {
                None
            } else {
                t.foot_prior.filter(|_| fresh)
            };
            let (mut m, leg) = measure_leg(analysis, label, hint, prior, setup, params);
            analysis.shift_out(&mut m);
            (m, leg.foot_prior)
        };
        let grey = spec.grey;
        let t = &mut tracks[ti];
        if let Some(a) = m.ankle {
            t.last_ankle = a;
            t.last_pos = pos;
        }
        if foot_prior.is_some() {
            t.foot_prior = foot_prior;
            t.foot_prior_pos = pos;
        }
        if own {
            t.grey_sum += grey;
            t.own_frames += 1;
        }
        t.frames[pos] = Some(m);
    }
    for label in unclaimed {
        let Some(spec) = frame.socks.iter().find(|s| s.label == label) else {
            continue;
        };
        let m = spec.measurement.clone();
        let Some(a) = m.ankle else { continue };
        let mut frames = vec![None; n];
        frames[pos] = Some(m);
        tracks.push(SockTrack {
            last_pos: pos,
            last_ankle: a,
            frames,
            grey_sum: spec.grey,
            own_frames: 1,
            foot_prior: spec.foot_prior,
            foot_prior_pos: pos,
        });
    }
}

/// Frames after the last one a track's foot was seen in that its foot still guides the
/// next (a sock sharing its blob with another track). Older, the sock is measured whole:
/// a foot kept from before a track lost its sock turned more than [`PRIOR_MAX_TURN_DEG`]
/// from every later one, and under lighting drift with JPEG compression the near foot went
/// unmeasured for the last 34 of 90 frames.
pub const MAX_FOOT_PRIOR_AGE_FRAMES: usize = 2;

/// Frames on either side of a frame that its segment angles are checked against.
pub const OUTLIER_WINDOW_FRAMES: usize = 3;

/// Largest difference of a segment's angle from the median of its neighbours within
/// [`OUTLIER_WINDOW_FRAMES`] still accepted, degrees: pelvis, thigh, shank, foot. A larger
/// one (a wrong skeleton branch, the other sock) is reported as not measured.
pub const OUTLIER_MAX_DEVIATION_DEG: [f64; 4] = [6.0, 10.0, 10.0, 12.0];

/// A sock seen with under this share of its median area is cut short (part of it as white
/// as the background behind it): its lower edge is not the sole. At 0.5, a sock over a pale
/// box with 50-70 % of it left (its toe or its heel gone) read the foot 5-25 degrees off.
pub const MIN_SOCK_AREA_FRACTION: f64 = 0.7;

/// A sock seen with over this share of its median area is both socks merged in one blob,
/// the far one not set off by its shade: the lower edge runs along either.
pub const MAX_SOCK_AREA_FRACTION: f64 = 1.5;

/// Leaves the foot unmeasured in the frames where the sock's blob has under
/// [`MIN_SOCK_AREA_FRACTION`] of its median area over the trial, or over
/// [`MAX_SOCK_AREA_FRACTION`]. The sock is a rigid shape beside the camera: its area holds
/// within a few per cent through the cycle, so a blob a fraction of that is what the
/// background left of it, and the line along its lower edge was 9-14 degrees off in such
/// frames; a blob of both socks put the foot 45-80 degrees off (and, left in, made the
/// outlier test throw out the good frames beside them). The ankle point, hence the shank,
/// stays.
fn drop_feet_of_misshapen_socks(frames: &mut [Option<HybridMeasurement>]) {
    let mut areas: Vec<usize> = frames
        .iter()
        .flatten()
        .filter_map(|m| m.sock_area_px)
        .collect();
    if areas.len() < 3 {
        return;
    }
    let mid = areas.len() / 2;
    let median = *areas.select_nth_unstable(mid).1 as f64;
    for m in frames.iter_mut().flatten() {
        if m.sock_area_px.is_some_and(|a| {
            let a = a as f64;
            a < MIN_SOCK_AREA_FRACTION * median || a > MAX_SOCK_AREA_FRACTION * median
        }) {
            m.thetas.foot_deg = None;
            m.axes.retain(|a| a.segment != Segment::Foot);
        }
    }
}

/// Clears segment angles that jump away from their neighbours in time (see
/// [`OUTLIER_MAX_DEVIATION_DEG`]), then recomputes the joint angles and their axes.
fn reject_outliers(frames: &mut [Option<HybridMeasurement>]) {
    let segments = [
        Segment::Pelvis,
        Segment::Thigh,
        Segment::Shank,
        Segment::Foot,
    ];
    let series: Vec<Vec<Option<f64>>> = segments
        .iter()
        .map(|&seg| {
            frames
                .iter()
                .map(|f| {
                    f.as_ref()
                        .and_then(|m| *segment_slot(&mut m.thetas.clone(), seg))
                })
                .collect()
        })
        .collect();
    for (k, &seg) in segments.iter().enumerate() {
        let v = &series[k];
        for i in 0..frames.len() {
            let Some(x) = v[i] else { continue };
            let lo = i.saturating_sub(OUTLIER_WINDOW_FRAMES);
            let hi = (i + OUTLIER_WINDOW_FRAMES).min(frames.len() - 1);
            let around: Vec<(f64, f64)> = (lo..=hi)
                .filter(|&j| j != i)
                .filter_map(|j| v[j].map(|y| (j as f64 - i as f64, y)))
                .collect();
            let Some(expected) = theil_sen_at_zero(&around) else {
                continue;
            };
            if crate::geometry::wrap_deg(x - expected).abs() > OUTLIER_MAX_DEVIATION_DEG[k] {
                if let Some(m) = frames[i].as_mut() {
                    *segment_slot(&mut m.thetas, seg) = None;
                    m.axes.retain(|a| a.segment != seg);
                }
            }
        }
    }
    for m in frames.iter_mut().flatten() {
        m.hip_flexion_deg = m.thetas.angle_deg(Angle::HipFlexion);
        m.knee_flexion_deg = m.thetas.angle_deg(Angle::KneeFlexion);
        m.ankle_dorsiflexion_deg = m.thetas.angle_deg(Angle::AnkleDorsiflexion);
    }
}

/// The Theil–Sen line through `(t, y)` points (median of the pairwise slopes, median
/// intercept) at `t = 0`; `None` for fewer than three points.
fn theil_sen_at_zero(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 3 {
        return None;
    }
    let mut slopes = Vec::with_capacity(points.len() * points.len() / 2);
    for (a, p) in points.iter().enumerate() {
        for q in &points[a + 1..] {
            if q.0 != p.0 {
                slopes.push(crate::geometry::wrap_deg(q.1 - p.1) / (q.0 - p.0));
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let slope = median(&mut slopes);
    let mut intercepts: Vec<f64> = points.iter().map(|p| p.1 - slope * p.0).collect();
    Some(median(&mut intercepts))
}

/// The slot of a segment's theta (pelvis, thigh, shank, foot; anything else: the forefoot).
fn segment_slot(thetas: &mut SegmentThetas, segment: Segment) -> &mut Option<f64> {
    match segment {
        Segment::Pelvis => &mut thetas.pelvis_deg,
        Segment::Thigh => &mut thetas.thigh_deg,
        Segment::Shank => &mut thetas.shank_deg,
        Segment::Foot | Segment::Rearfoot => &mut thetas.foot_deg,
        Segment::Forefoot => &mut thetas.forefoot_deg,
    }
}

/// Distance from a point to a blob's bounding box (0 inside), pixels.
fn bbox_distance(blob: &ops::Blob, p: ImagePoint) -> f64 {
    let [x0, y0, x1, y1] = blob.bbox_px.map(f64::from);
    let dx = (x0 - p.x).max(p.x - x1).max(0.0);
    let dy = (y0 - p.y).max(p.y - y1).max(0.0);
    dx.hypot(dy)
}

/// Mean grey level of a garment blob.
fn sock_grey(analysis: &FrameAnalysis, label: u32) -> f64 {
    let (mut sum, mut count) = (0u64, 0u64);
    for (&l, &g) in analysis.labels.labels.iter().zip(analysis.gray.as_raw()) {
        if l == label {
            sum += u64::from(g);
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        sum as f64 / count as f64
    }
}

#[cfg(test)]
mod tests;
