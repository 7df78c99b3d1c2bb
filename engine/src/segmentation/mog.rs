//! Per-pixel Mixture of Gaussians background model (Stauffer & Grimson 1999).
//!
//! Each pixel keeps `K` Gaussians (weight `w`, mean `mu`, one variance `sigma^2` shared by the
//! channels), sorted by `w / sigma`. For a new value `x`:
//! - the first Gaussian with `|x - mu|^2 < (lambda sigma)^2 * channels` matches
//!   (`lambda` = [`MogParams::match_sigmas`], 2.5 in the paper);
//! - the pixel is background when the matched Gaussian is among the first `B`, the fewest
//!   whose weights add up to more than `T` ([`MogParams::background_ratio`]); foreground when
//!   it is not, or when none matches;
//! - weights become `(1 - alpha) w + alpha M` (`M` = 1 for the match, else 0), then are
//!   normalised; the match's mean and variance move towards `x` with rate `rho = alpha / w`
//!   (the common approximation of the paper's `alpha * eta(x)`, as in KaewTraKulPong &
//!   Bowden 2001 and OpenCV), the variance floored at [`MogParams::min_sigma`];
//! - with no match, the least probable Gaussian is replaced by one at `x` with a large
//!   variance and a small weight.
//!
//! A subject already in view in the first frame would become part of a background learnt from
//! that frame. [`MogModel::from_background_gray`] / [`MogModel::from_background_rgb`] start
//! instead from a background image, typically the temporal median of frames sampled over the
//! whole clip ([`background_from_source`]): a walking subject covers any one pixel in fewer
//! than half of them.

use std::ops::RangeInclusive;

use image::{GrayImage, RgbImage};
use rayon::prelude::*;

use super::{clean_mask, SegmentationError, BACKGROUND, FOREGROUND};
use crate::video::FrameSource;

/// Settings of the Mixture of Gaussians and of the mask clean-up.
#[derive(Clone, Debug, PartialEq)]
pub struct MogParams {
    /// Gaussians per pixel (`K`).
    pub components: usize,
    /// Learning rate `alpha` per frame.
    pub learning_rate: f32,
    /// A value matches a Gaussian within this many standard deviations (`lambda`).
    pub match_sigmas: f32,
    /// Fraction `T` of the weight that the background Gaussians cover.
    pub background_ratio: f32,
    /// Standard deviation of a new Gaussian, grey levels.
    pub initial_sigma: f32,
    /// Floor of every standard deviation, grey levels (keeps a still pixel from matching only
    /// itself).
    pub min_sigma: f32,
    /// Weight of a new Gaussian.
    pub initial_weight: f32,
    /// Foreground blobs smaller than this are removed, pixels (0 or 1: none).
    pub min_blob_area_px: usize,
    /// Background holes inside the foreground up to this size are filled, pixels (0: none).
    pub max_hole_area_px: usize,
}

impl Default for MogParams {
    /// `K` = 3, `alpha` = 0.01 (a still object joins the background after about 1 s at 60 fps),
    /// `lambda` = 2.5, `T` = 0.7 (Stauffer & Grimson's values); new Gaussians at sigma = 15 grey
    /// levels with weight 0.05; sigma floored at 5 (camera noise plus compression);
    /// blobs under 50 px removed and holes up to 400 px filled.
    fn default() -> Self {
        Self {
            components: 3,
            learning_rate: 0.01,
            match_sigmas: 2.5,
            background_ratio: 0.7,
            initial_sigma: 15.0,
            min_sigma: 5.0,
            initial_weight: 0.05,
            min_blob_area_px: 50,
            max_hole_area_px: 400,
        }
    }
}

impl MogParams {
    fn check(&self) -> Result<(), SegmentationError> {
        let bad = |reason: &str| {
            Err(SegmentationError::BadParams {
                reason: reason.into(),
            })
        };
        if self.components == 0 {
            return bad("components must be at least 1");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate <= 1.0) {
            return bad("learning_rate must be in (0, 1]");
        }
        if !(self.background_ratio > 0.0 && self.background_ratio <= 1.0) {
            return bad("background_ratio must be in (0, 1]");
        }
        if !(self.match_sigmas > 0.0 && self.initial_sigma > 0.0 && self.min_sigma > 0.0) {
            return bad("match_sigmas, initial_sigma and min_sigma must be positive");
        }
        if !(self.initial_weight > 0.0 && self.initial_weight < 1.0) {
            return bad("initial_weight must be in (0, 1)");
        }
        Ok(())
    }
}

/// The background model of a whole frame: `K` Gaussians per pixel.
#[derive(Clone, Debug)]
pub struct MogModel {
    params: MogParams,
    width: u32,
    height: u32,
    channels: usize,
    /// `w`, per pixel then component; 0 marks an unused component.
    weights: Vec<f32>,
    /// `sigma^2`, per pixel then component.
    variances: Vec<f32>,
    /// `mu`, per pixel, component, channel.
    means: Vec<f32>,
    initialised: bool,
}

impl MogModel {
    fn empty(
        width: u32,
        height: u32,
        channels: usize,
        params: MogParams,
    ) -> Result<Self, SegmentationError> {
        params.check()?;
        let n = width as usize * height as usize;
        let k = params.components;
        Ok(Self {
            weights: vec![0.0; n * k],
            variances: vec![params.initial_sigma.powi(2); n * k],
            means: vec![0.0; n * k * channels],
            params,
            width,
            height,
            channels,
            initialised: false,
        })
    }

    /// A grey model that learns its background from the first frame it is given.
    ///
    /// # Errors
    /// [`SegmentationError::BadParams`] when a parameter is out of range.
    pub fn new_gray(width: u32, height: u32, params: MogParams) -> Result<Self, SegmentationError> {
        Self::empty(width, height, 1, params)
    }

    /// A colour (RGB) model that learns its background from the first frame it is given.
    ///
    /// # Errors
    /// [`SegmentationError::BadParams`] when a parameter is out of range.
    pub fn new_rgb(width: u32, height: u32, params: MogParams) -> Result<Self, SegmentationError> {
        Self::empty(width, height, 3, params)
    }

    /// A grey model whose first Gaussian at each pixel is `background` (weight 1).
    ///
    /// # Errors
    /// [`SegmentationError::BadParams`] when a parameter is out of range.
    pub fn from_background_gray(
        background: &GrayImage,
        params: MogParams,
    ) -> Result<Self, SegmentationError> {
        let mut model = Self::new_gray(background.width(), background.height(), params)?;
        model.seed(background.as_raw());
        Ok(model)
    }

    /// A colour model whose first Gaussian at each pixel is `background` (weight 1).
    ///
    /// # Errors
    /// [`SegmentationError::BadParams`] when a parameter is out of range.
    pub fn from_background_rgb(
        background: &RgbImage,
        params: MogParams,
    ) -> Result<Self, SegmentationError> {
        let mut model = Self::new_rgb(background.width(), background.height(), params)?;
        model.seed(background.as_raw());
        Ok(model)
    }

    /// The parameters.
    pub fn params(&self) -> &MogParams {
        &self.params
    }

    fn seed(&mut self, pixels: &[u8]) {
        let (k, c) = (self.params.components, self.channels);
        for (p, value) in pixels.chunks_exact(c).enumerate() {
            self.weights[p * k..(p + 1) * k].fill(0.0);
            self.weights[p * k] = 1.0;
            self.variances[p * k..(p + 1) * k].fill(self.params.initial_sigma.powi(2));
            for (ch, &v) in value.iter().enumerate() {
                self.means[(p * k) * c + ch] = f32::from(v);
            }
        }
        self.initialised = true;
    }

    /// The mean of each pixel's most probable Gaussian, as a grey image (first channel).
    pub fn background_gray(&self) -> GrayImage {
        let (k, c) = (self.params.components, self.channels);
        GrayImage::from_fn(self.width, self.height, |x, y| {
            let p = (y * self.width + x) as usize;
            image::Luma([self.means[(p * k) * c].round().clamp(0.0, 255.0) as u8])
        })
    }

    /// Classifies a grey frame into `mask` (reallocated only when its size differs), updates
    /// the model with it, then cleans the mask ([`clean_mask`]).
    ///
    /// # Errors
    /// [`SegmentationError::SizeMismatch`] or [`SegmentationError::ChannelMismatch`] when the
    /// frame does not fit the model.
    pub fn apply_gray(
        &mut self,
        frame: &GrayImage,
        mask: &mut GrayImage,
    ) -> Result<(), SegmentationError> {
        self.apply(frame.width(), frame.height(), 1, frame.as_raw(), mask)
    }

    /// Classifies a colour frame into `mask`, updates the model, cleans the mask; as
    /// [`MogModel::apply_gray`].
    ///
    /// # Errors
    /// As [`MogModel::apply_gray`].
    pub fn apply_rgb(
        &mut self,
        frame: &RgbImage,
        mask: &mut GrayImage,
    ) -> Result<(), SegmentationError> {
        self.apply(frame.width(), frame.height(), 3, frame.as_raw(), mask)
    }

    fn apply(
        &mut self,
        width: u32,
        height: u32,
        channels: usize,
        pixels: &[u8],
        mask: &mut GrayImage,
    ) -> Result<(), SegmentationError> {
        if (width, height) != (self.width, self.height) {
            return Err(SegmentationError::SizeMismatch {
                model_w: self.width,
                model_h: self.height,
                found_w: width,
                found_h: height,
            });
        }
        if channels != self.channels {
            return Err(SegmentationError::ChannelMismatch {
                model: self.channels,
                found: channels,
            });
        }
        if mask.dimensions() != (width, height) {
            *mask = GrayImage::new(width, height);
        }
        if !self.initialised {
            self.seed(pixels);
            mask.as_mut().fill(BACKGROUND);
            return Ok(());
        }
        match channels {
            1 => self.update_all::<1>(pixels, mask),
            _ => self.update_all::<3>(pixels, mask),
        }
        clean_mask(mask, &self.params);
        Ok(())
    }

    fn update_all<const C: usize>(&mut self, pixels: &[u8], mask: &mut GrayImage) {
        let k = self.params.components;
        let p = PixelParams::new(&self.params, C);
        // Bands of rows in parallel: pixels are independent, so the result does not depend
        // on the thread count.
        let band = (self.width as usize * 16).max(1);
        let out: &mut [u8] = mask.as_mut();
        pixels
            .par_chunks(band * C)
            .zip(out.par_chunks_mut(band))
            .zip(self.weights.par_chunks_mut(band * k))
            .zip(self.variances.par_chunks_mut(band * k))
            .zip(self.means.par_chunks_mut(band * k * C))
            .for_each(|((((pixels, out), weights), variances), means)| {
                for (((value, out), (w, var)), mu) in pixels
                    .chunks_exact(C)
                    .zip(out.iter_mut())
                    .zip(
                        weights
                            .chunks_exact_mut(k)
                            .zip(variances.chunks_exact_mut(k)),
                    )
                    .zip(means.chunks_exact_mut(k * C))
                {
                    let mut x = [0.0f32; C];
                    for (xi, &v) in x.iter_mut().zip(value) {
                        *xi = f32::from(v);
                    }
                    let foreground = match k {
                        3 => update_pixel_k::<C, 3>(&p, &x, w, var, mu),
                        5 => update_pixel_k::<C, 5>(&p, &x, w, var, mu),
                        _ => update_pixel::<C>(&p, &x, w, var, mu),
                    };
                    *out = if foreground { FOREGROUND } else { BACKGROUND };
                }
            });
    }
}

/// Per-frame constants of the pixel update.
struct PixelParams {
    alpha: f32,
    match_sq: f32,
    ratio: f32,
    initial_var: f32,
    min_var: f32,
    initial_weight: f32,
}

impl PixelParams {
    fn new(params: &MogParams, channels: usize) -> Self {
        Self {
            alpha: params.learning_rate,
            match_sq: params.match_sigmas.powi(2) * channels as f32,
            ratio: params.background_ratio,
            initial_var: params.initial_sigma.powi(2),
            min_var: params.min_sigma.powi(2),
            initial_weight: params.initial_weight,
        }
    }
}

/// [`update_pixel`] for a fixed number of Gaussians `K` (unrolled by the compiler), the same
/// arithmetic except that the ordering compares `w² / σ²` (no square roots) and the weights
/// are renormalised only when a Gaussian was replaced (after a match they still sum to 1).
fn update_pixel_k<const C: usize, const K: usize>(
    p: &PixelParams,
    x: &[f32; C],
    w: &mut [f32],
    var: &mut [f32],
    mu: &mut [f32],
) -> bool {
    if w.len() != K || var.len() != K {
        return update_pixel::<C>(p, x, w, var, mu);
    }
    let (Some(w), Some(var)) = (w.first_chunk_mut::<K>(), var.first_chunk_mut::<K>()) else {
        return false;
    };
    let mut matched = K;
    let mut cumulative = 0.0;
    let mut foreground = true;
    for i in 0..K {
        if w[i] <= 0.0 {
            break;
        }
        let mut d2 = 0.0;
        for c in 0..C {
            let d = x[c] - mu[i * C + c];
            d2 += d * d;
        }
        if d2 < p.match_sq * var[i] {
            matched = i;
            foreground = cumulative >= p.ratio;
            break;
        }
        cumulative += w[i];
    }
    for wi in w.iter_mut() {
        *wi *= 1.0 - p.alpha;
    }
    if matched < K {
        let i = matched;
        w[i] += p.alpha;
        let rho = (p.alpha / w[i]).min(1.0);
        let mut d2 = 0.0;
        for c in 0..C {
            let m = &mut mu[i * C + c];
            *m += rho * (x[c] - *m);
            let d = x[c] - *m;
            d2 += d * d;
        }
        var[i] = ((1.0 - rho) * var[i] + rho * d2 / C as f32).max(p.min_var);
    } else {
        let last = K - 1;
        w[last] = p.initial_weight;
        var[last] = p.initial_var;
        mu[last * C..(last + 1) * C].copy_from_slice(x);
        let total: f32 = w.iter().sum();
        if total > 0.0 {
            let inv = 1.0 / total;
            for wi in w.iter_mut() {
                *wi *= inv;
            }
        }
    }
    // Insertion sort by w / sigma, descending: w_j / s_j > w_i / s_i  <=>  w_j² v_i > w_i² v_j.
    for i in 1..K {
        let mut j = i;
        while j > 0 && w[j] * w[j] * var[j - 1] > w[j - 1] * w[j - 1] * var[j] {
            w.swap(j, j - 1);
            var.swap(j, j - 1);
            for c in 0..C {
                mu.swap(j * C + c, (j - 1) * C + c);
            }
            j -= 1;
        }
    }
    foreground
}

/// One pixel's classification and update; returns whether it is foreground.
fn update_pixel<const C: usize>(
    p: &PixelParams,
    x: &[f32; C],
    w: &mut [f32],
    var: &mut [f32],
    mu: &mut [f32],
) -> bool {
    let k = w.len();
    let mut matched = None;
    let mut cumulative = 0.0;
    let mut foreground = true;
    for i in 0..k {
        if w[i] <= 0.0 {
            break; // Unused components sort last.
        }
        let mut d2 = 0.0;
        for c in 0..C {
            let d = x[c] - mu[i * C + c];
            d2 += d * d;
        }
        if d2 < p.match_sq * var[i] {
            matched = Some(i);
            // Background when the Gaussians before this one cover less than T.
            foreground = cumulative >= p.ratio;
            break;
        }
        cumulative += w[i];
    }
    for wi in w.iter_mut() {
        *wi *= 1.0 - p.alpha;
    }
    match matched {
        Some(i) => {
            w[i] += p.alpha;
            let rho = (p.alpha / w[i]).min(1.0);
            let mut d2 = 0.0;
            for c in 0..C {
                let m = &mut mu[i * C + c];
                *m += rho * (x[c] - *m);
                let d = x[c] - *m;
                d2 += d * d;
            }
            var[i] = ((1.0 - rho) * var[i] + rho * d2 / C as f32).max(p.min_var);
        }
        None => {
            let last = k - 1;
            w[last] = p.initial_weight;
            var[last] = p.initial_var;
            mu[last * C..(last + 1) * C].copy_from_slice(x);
        }
    }
    let total: f32 = w.iter().sum();
    if total > 0.0 {
        for wi in w.iter_mut() {
            *wi /= total;
        }
    }
    // Insertion sort by w / sigma, descending (unused components, w = 0, last).
    for i in 1..k {
        let mut j = i;
        while j > 0 && w[j] * var[j - 1].sqrt() > w[j - 1] * var[j].sqrt() {
            w.swap(j, j - 1);
            var.swap(j, j - 1);
            for c in 0..C {
                mu.swap(j * C + c, (j - 1) * C + c);
            }
            j -= 1;
        }
    }
    foreground
}

/// Per-pixel median of grey frames (the lower median for an even count).
///
/// # Errors
/// [`SegmentationError::NoFrames`] for an empty list; [`SegmentationError::SizeMismatch`] when
/// the frames differ in size.
pub fn temporal_median_gray(frames: &[&GrayImage]) -> Result<GrayImage, SegmentationError> {
    let first = frames.first().ok_or(SegmentationError::NoFrames)?;
    let raws = check_sizes(
        frames
            .iter()
            .map(|f| (f.dimensions(), f.as_raw().as_slice())),
    )?;
    let data = median_of(&raws, first.as_raw().len());
    Ok(GrayImage::from_raw(first.width(), first.height(), data).expect("size checked"))
}

/// Per-pixel, per-channel median of colour frames (the lower median for an even count).
///
/// # Errors
/// As [`temporal_median_gray`].
pub fn temporal_median_rgb(frames: &[&RgbImage]) -> Result<RgbImage, SegmentationError> {
    let first = frames.first().ok_or(SegmentationError::NoFrames)?;
    let raws = check_sizes(
        frames
            .iter()
            .map(|f| (f.dimensions(), f.as_raw().as_slice())),
    )?;
    let data = median_of(&raws, first.as_raw().len());
    Ok(RgbImage::from_raw(first.width(), first.height(), data).expect("size checked"))
}

fn check_sizes<'a>(
    frames: impl Iterator<Item = ((u32, u32), &'a [u8])>,
) -> Result<Vec<&'a [u8]>, SegmentationError> {
    let mut size = None;
    let mut raws = Vec::new();
    for ((w, h), raw) in frames {
        let (mw, mh) = *size.get_or_insert((w, h));
        if (w, h) != (mw, mh) {
            return Err(SegmentationError::SizeMismatch {
                model_w: mw,
                model_h: mh,
                found_w: w,
                found_h: h,
            });
        }
        raws.push(raw);
    }
    Ok(raws)
}

fn median_of(raws: &[&[u8]], len: usize) -> Vec<u8> {
    const CHUNK: usize = 4096;
    let mid = (raws.len() - 1) / 2;
    let mut out = vec![0u8; len];
    // Rows of pixels on the pool: a 640 x 480 colour median of 25 frames took 0.2 s on one core.
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            let mut values = vec![0u8; raws.len()];
            for (j, o) in chunk.iter_mut().enumerate() {
                let i = c * CHUNK + j;
                for (v, raw) in values.iter_mut().zip(raws) {
                    *v = raw[i];
                }
                *o = *values.select_nth_unstable(mid).1;
            }
        });
    out
}

/// Which frames [`background_from_source`] samples: `samples` spread evenly over `frames`,
/// both ends included (the middle one for a single sample).
pub(crate) fn sampled_frames(frames: &RangeInclusive<usize>, samples: usize) -> Vec<usize> {
    let (first, last) = (*frames.start(), *frames.end());
    let span = last - first;
    let count = samples.min(span + 1);
    (0..count)
        .map(|s| {
            if count == 1 {
                first + span / 2
            } else {
                first + s * span / (count - 1)
            }
        })
        .collect()
}

/// The clip's background: the per-pixel median of `samples` frames spread evenly over
/// `frames` (both ends included), in colour, the frames brought to one exposure first
/// ([`super::exposure_matched_median_rgb`]).
///
/// # Errors
/// [`SegmentationError::NoFrames`] when the range is empty or `samples` is 0;
/// [`SegmentationError::Video`] when a frame cannot be read.
pub fn background_from_source(
    source: &mut dyn FrameSource,
    frames: RangeInclusive<usize>,
    samples: usize,
) -> Result<RgbImage, SegmentationError> {
    if samples == 0 || frames.start() > frames.end() {
        return Err(SegmentationError::NoFrames);
    }
    let mut picked = Vec::new();
    for index in sampled_frames(&frames, samples) {
        picked.push(source.frame(index)?.rgb);
    }
    let refs: Vec<&RgbImage> = picked.iter().map(|f| f.as_ref()).collect();
    super::exposure_matched_median_rgb(&refs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::test_util::{Lcg, VecSource};

    const W: u32 = 64;
    const H: u32 = 48;
    const RECT_W: u32 = 14;
    const RECT_H: u32 = 10;

    /// Top-left corner of the rectangle in frame `k`: it crosses the frame left to right.
    fn rect_at(k: usize) -> (u32, u32) {
        (2 + 3 * k as u32, 18 + (k as u32 % 3))
    }

    fn in_rect(x: u32, y: u32, (rx, ry): (u32, u32)) -> bool {
        (rx..rx + RECT_W).contains(&x) && (ry..ry + RECT_H).contains(&y)
    }

    /// A textured static background with fresh noise each frame and a bright textured
    /// rectangle (absent from frame 0 when `empty_frame0`).
    fn clip(frames: usize, empty_frame0: bool) -> Vec<RgbImage> {
        let mut rng = Lcg::new(21);
        let background: Vec<[f64; 3]> = (0..W * H)
            .map(|_| {
                let g = 30.0 + 110.0 * rng.unit();
                [g, g * 0.9 + 10.0, g * 0.8 + 5.0]
            })
            .collect();
        (0..frames)
            .map(|k| {
                let rect = rect_at(k);
                let visible = k > 0 || !empty_frame0;
                RgbImage::from_fn(W, H, |x, y| {
                    let base = if visible && in_rect(x, y, rect) {
                        let t = 20.0 * (((x - rect.0) * 7 + (y - rect.1) * 3) % 5) as f64 / 4.0;
                        [200.0 + t, 185.0 + t, 210.0 - t]
                    } else {
                        background[(y * W + x) as usize]
                    };
                    let noise = 3.0 * (rng.unit() + rng.unit() + rng.unit() - 1.5);
                    image::Rgb(base.map(|v| (v + noise).round().clamp(0.0, 255.0) as u8))
                })
            })
            .collect()
    }

    fn iou(mask: &GrayImage, rect: (u32, u32)) -> f64 {
        let (mut inter, mut union) = (0, 0);
        for (x, y, p) in mask.enumerate_pixels() {
            let a = p.0[0] == FOREGROUND;
            let b = in_rect(x, y, rect);
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
        inter as f64 / union.max(1) as f64
    }

    fn gray(frame: &RgbImage) -> GrayImage {
        crate::video::gray_from_rgb(frame)
    }

    fn params() -> MogParams {
        MogParams {
            min_blob_area_px: 20,
            ..MogParams::default()
        }
    }

    #[test]
    fn moving_rectangle_entering_the_view_gives_its_mask() {
        // Frame 0 is pure background: the model learns from it, then sees the rectangle.
        let frames = clip(16, true);
        let mut model = MogModel::new_gray(W, H, params()).expect("params");
        let mut mask = GrayImage::new(1, 1);
        let mut worst: f64 = 1.0;
        for (k, f) in frames.iter().enumerate() {
            model.apply_gray(&gray(f), &mut mask).expect("size");
            if k == 0 {
                assert!(mask.as_raw().iter().all(|&v| v == BACKGROUND));
                continue;
            }
            let score = iou(&mask, rect_at(k));
            worst = worst.min(score);
            assert!(score > 0.95, "frame {k}: IoU {score:.3}");
        }
        eprintln!("worst IoU (empty first frame, grey): {worst:.3}");
    }

    #[test]
    fn rectangle_in_view_in_frame_zero_is_foreground_with_median_initialisation() {
        let frames = clip(16, false);
        let mut source = VecSource::from_rgb(frames.clone());
        let background = background_from_source(&mut source, 0..=15, 9).expect("frames");
        for colour in [false, true] {
            let mut model = if colour {
                MogModel::from_background_rgb(&background, params())
            } else {
                MogModel::from_background_gray(&gray(&background), params())
            }
            .expect("params");
            let mut mask = GrayImage::new(1, 1);
            let mut worst: f64 = 1.0;
            for (k, f) in frames.iter().enumerate() {
                if colour {
                    model.apply_rgb(f, &mut mask).expect("size");
                } else {
                    model.apply_gray(&gray(f), &mut mask).expect("size");
                }
                let score = iou(&mask, rect_at(k));
                worst = worst.min(score);
                assert!(score > 0.95, "colour {colour}, frame {k}: IoU {score:.3}");
            }
            eprintln!("worst IoU (subject in frame 0, colour {colour}): {worst:.3}");
        }
        // Learning from frame 0 alone misses the rectangle where it stood in frame 0.
        let mut naive = MogModel::new_gray(W, H, params()).expect("params");
        let mut mask = GrayImage::new(1, 1);
        for f in &frames[..2] {
            naive.apply_gray(&gray(f), &mut mask).expect("size");
        }
        assert!(iou(&mask, rect_at(1)) < 0.9);
    }

    #[test]
    fn median_and_errors() {
        let a = GrayImage::from_raw(2, 1, vec![10, 200]).expect("size");
        let b = GrayImage::from_raw(2, 1, vec![30, 0]).expect("size");
        let c = GrayImage::from_raw(2, 1, vec![20, 100]).expect("size");
        let m = temporal_median_gray(&[&a, &b, &c]).expect("frames");
        assert_eq!(m.as_raw(), &vec![20, 100]);
        assert!(matches!(
            temporal_median_gray(&[]),
            Err(SegmentationError::NoFrames)
        ));
        let d = GrayImage::new(3, 1);
        assert!(matches!(
            temporal_median_gray(&[&a, &d]),
            Err(SegmentationError::SizeMismatch { .. })
        ));
        let mut model = MogModel::new_gray(2, 1, MogParams::default()).expect("params");
        let mut mask = GrayImage::new(1, 1);
        assert!(model.apply_gray(&d, &mut mask).is_err());
        assert!(model.apply_rgb(&RgbImage::new(2, 1), &mut mask).is_err());
        let bad = MogParams {
            components: 0,
            ..MogParams::default()
        };
        assert!(MogModel::new_gray(2, 1, bad).is_err());
    }
}
