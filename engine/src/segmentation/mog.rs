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
use wide::{f32x8, CmpGt, CmpLe, CmpLt};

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

/// Pixels per block of the model's memory: within a block, each parameter of each Gaussian is
/// a run of `LANES` consecutive pixels, so that [`update_lanes`] loads and stores eight
/// pixels' values at once.
const LANES: usize = 32;

/// Blocks per parallel task (4096 pixels, about six rows at 640x480).
const TASK_BLOCKS: usize = 128;

/// The background model of a whole frame: `K` Gaussians per pixel.
///
/// Memory layout: blocks of [`LANES`] pixels; a block holds the `K` weight runs, then the `K`
/// variance runs, then the `K x C` mean runs (Gaussian-major, then channel). The last block is
/// padded; its padding pixels are updated like the others and never read.
#[derive(Clone, Debug)]
pub struct MogModel {
    params: MogParams,
    width: u32,
    height: u32,
    channels: usize,
    /// The blocks: `w` (0 marks an unused Gaussian), `sigma^2`, `mu`.
    state: Vec<f32>,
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
        let blocks = n.div_ceil(LANES);
        let mut state = vec![0.0; blocks * LANES * k * (2 + channels)];
        let initial_var = params.initial_sigma.powi(2);
        for block in state.chunks_exact_mut(LANES * k * (2 + channels)) {
            block[k * LANES..2 * k * LANES].fill(initial_var);
        }
        Ok(Self {
            state,
            params,
            width,
            height,
            channels,
            initialised: false,
        })
    }

    /// Index in `state` of pixel `p`'s value in run `run` of its block (`0..K`: weights,
    /// `K..2K`: variances, then the means, `2K + i C + c`).
    fn slot(&self, p: usize, run: usize) -> usize {
        let stride = LANES * self.params.components * (2 + self.channels);
        (p / LANES) * stride + run * LANES + p % LANES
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
        let initial_var = self.params.initial_sigma.powi(2);
        for (p, value) in pixels.chunks_exact(c).enumerate() {
            for i in 0..k {
                let (w, var) = (self.slot(p, i), self.slot(p, k + i));
                self.state[w] = if i == 0 { 1.0 } else { 0.0 };
                self.state[var] = initial_var;
            }
            for (ch, &v) in value.iter().enumerate() {
                let mu = self.slot(p, 2 * k + ch);
                self.state[mu] = f32::from(v);
            }
        }
        self.initialised = true;
    }

    /// The mean of each pixel's most probable Gaussian, as a grey image (first channel).
    pub fn background_gray(&self) -> GrayImage {
        let k = self.params.components;
        GrayImage::from_fn(self.width, self.height, |x, y| {
            let p = (y * self.width + x) as usize;
            let mu = self.state[self.slot(p, 2 * k)];
            image::Luma([mu.round().clamp(0.0, 255.0) as u8])
        })
    }

    /// Pixel `p`'s weights, variances and means (Gaussian-major), for tests.
    #[cfg(test)]
    fn pixel(&self, p: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (k, c) = (self.params.components, self.channels);
        let get = |runs: std::ops::Range<usize>| -> Vec<f32> {
            runs.map(|r| self.state[self.slot(p, r)]).collect()
        };
        (get(0..k), get(k..2 * k), get(2 * k..2 * k + k * c))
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
        let stride = LANES * k * (2 + C);
        let task = LANES * TASK_BLOCKS;
        // Tasks of whole blocks in parallel: pixels are independent, so the result does not
        // depend on the thread count.
        let out: &mut [u8] = mask.as_mut();
        pixels
            .par_chunks(task * C)
            .zip(out.par_chunks_mut(task))
            .zip(self.state.par_chunks_mut(stride * TASK_BLOCKS))
            .for_each(|((pixels, out), state)| {
                let mut scratch = Vec::new();
                for ((pixels, out), block) in pixels
                    .chunks(LANES * C)
                    .zip(out.chunks_mut(LANES))
                    .zip(state.chunks_exact_mut(stride))
                {
                    let mut x = [[0.0f32; LANES]; C];
                    for (l, value) in pixels.chunks_exact(C).take(LANES).enumerate() {
                        for (xc, &v) in x.iter_mut().zip(value) {
                            xc[l] = f32::from(v);
                        }
                    }
                    let foreground = match k {
                        3 => update_block::<C, 3>(&p, &x, block),
                        5 => update_block::<C, 5>(&p, &x, block),
                        _ => update_block_any::<C>(&p, k, &x, block, &mut scratch),
                    };
                    for (o, &f) in out.iter_mut().zip(&foreground) {
                        *o = if f { FOREGROUND } else { BACKGROUND };
                    }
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

/// One block of [`LANES`] pixels with a fixed number of Gaussians `K`: [`update_lanes`].
/// Returns which pixels are foreground.
fn update_block<const C: usize, const K: usize>(
    p: &PixelParams,
    x: &[[f32; LANES]; C],
    block: &mut [f32],
) -> [bool; LANES] {
    let mut foreground = [false; LANES];
    let (runs, _) = block.as_chunks_mut::<LANES>();
    let (w, rest) = runs.split_at_mut(K.min(runs.len()));
    let (var, mu) = rest.split_at_mut(K.min(rest.len()));
    let (Ok(w), Ok(var)) = (
        <&mut [[f32; LANES]; K]>::try_from(w),
        <&mut [[f32; LANES]; K]>::try_from(var),
    ) else {
        return foreground;
    };
    let (mu, _) = mu.as_chunks_mut::<C>();
    let Ok(mu) = <&mut [[[f32; LANES]; C]; K]>::try_from(mu) else {
        return foreground;
    };
    update_lanes::<C, K>(p, x, w, var, mu, &mut foreground);
    foreground
}

/// [`update_pixel_k`] on a block of pixels, eight at a time: the common case on vectors, the
/// others one pixel at a time.
///
/// The common case is a pixel that matches its first Gaussian and keeps its order afterwards:
/// then the update is the decay of every weight and the move of the first Gaussian towards
/// the value, the same operations as [`update_pixel_k`]'s in the same order (IEEE add,
/// multiply, divide, no fused multiply-add), lane by lane, so the result is bit for bit the
/// same (a test checks it). The vector's values are kept for the pixels of the common case;
/// the others (no match, a match further down, an order that changes) are then done by
/// [`update_pixel_k`] one at a time.
fn update_lanes<const C: usize, const K: usize>(
    p: &PixelParams,
    x: &[[f32; LANES]; C],
    w: &mut [[f32; LANES]; K],
    var: &mut [[f32; LANES]; K],
    mu: &mut [[[f32; LANES]; C]; K],
    foreground: &mut [bool; LANES],
) {
    const V: usize = 8;
    let load = |run: &[f32; LANES], o: usize| -> f32x8 {
        let mut a = [0.0f32; V];
        a.copy_from_slice(&run[o..o + V]);
        f32x8::new(a)
    };
    let store = |run: &mut [f32; LANES], o: usize, v: f32x8| {
        run[o..o + V].copy_from_slice(&v.to_array());
    };
    let zero = f32x8::splat(0.0);
    let (alpha, one) = (f32x8::splat(p.alpha), f32x8::splat(1.0));
    let decay = f32x8::splat(1.0 - p.alpha);
    let match_sq = f32x8::splat(p.match_sq);
    let min_var = f32x8::splat(p.min_var);
    let channels = f32x8::splat(C as f32);
    for o in (0..LANES).step_by(V) {
        let mut xv = [zero; C];
        for c in 0..C {
            xv[c] = load(&x[c], o);
        }
        let (w0, v0) = (load(&w[0], o), load(&var[0], o));
        let mut m0 = [zero; C];
        let mut d2 = zero;
        for c in 0..C {
            m0[c] = load(&mu[0][c], o);
            let d = xv[c] - m0[c];
            d2 += d * d;
        }
        // Where the first Gaussian is used and matches.
        let hit = !w0.cmp_le(zero) & d2.cmp_lt(match_sq * v0);
        let mut ok = hit;
        if ok.any() {
            let mut wo = [zero; K];
            let mut wv = [zero; K];
            let mut vv = [zero; K];
            for i in 0..K {
                wo[i] = if i > 0 { load(&w[i], o) } else { w0 };
                wv[i] = wo[i] * decay;
                vv[i] = if i > 0 { load(&var[i], o) } else { v0 };
            }
            wv[0] += alpha;
            let rho = (alpha / wv[0]).min(one);
            let mut mean0 = [zero; C];
            let mut d2 = zero;
            for c in 0..C {
                mean0[c] = m0[c] + rho * (xv[c] - m0[c]);
                let d = xv[c] - mean0[c];
                d2 += d * d;
            }
            vv[0] = ((one - rho) * v0 + rho * d2 / channels).max(min_var);
            // The order holds when no adjacent pair would swap.
            for j in 1..K {
                let swap = (wv[j] * wv[j] * vv[j - 1]).cmp_gt(wv[j - 1] * wv[j - 1] * vv[j]);
                ok &= !swap;
            }
            // The pixels of the common case take the vector's values; the others keep theirs
            // for the pixel update below.
            for i in 0..K {
                store(&mut w[i], o, ok.blend(wv[i], wo[i]));
            }
            store(&mut var[0], o, ok.blend(vv[0], v0));
            for c in 0..C {
                store(&mut mu[0][c], o, ok.blend(mean0[c], m0[c]));
            }
        }
        let done = ok.move_mask();
        for l in o..o + V {
            if done & (1 << (l - o)) != 0 {
                foreground[l] = false;
                continue;
            }
            let mut wl = [0.0f32; K];
            let mut vl = [0.0f32; K];
            let mut ml = [[0.0f32; C]; K];
            let mut xl = [0.0f32; C];
            for i in 0..K {
                wl[i] = w[i][l];
                vl[i] = var[i][l];
                for c in 0..C {
                    ml[i][c] = mu[i][c][l];
                }
            }
            for c in 0..C {
                xl[c] = x[c][l];
            }
            foreground[l] = update_pixel_k::<C, K>(p, &xl, &mut wl, &mut vl, ml.as_flattened_mut());
            for i in 0..K {
                w[i][l] = wl[i];
                var[i][l] = vl[i];
                for c in 0..C {
                    mu[i][c][l] = ml[i][c];
                }
            }
        }
    }
}

/// One block with any number of Gaussians: [`update_pixel`] on each pixel in turn.
fn update_block_any<const C: usize>(
    p: &PixelParams,
    k: usize,
    x: &[[f32; LANES]; C],
    block: &mut [f32],
    scratch: &mut Vec<f32>,
) -> [bool; LANES] {
    let mut foreground = [false; LANES];
    scratch.clear();
    scratch.resize(k * (2 + C), 0.0);
    for (l, fg) in foreground.iter_mut().enumerate() {
        for (r, s) in scratch.iter_mut().enumerate() {
            *s = block[r * LANES + l];
        }
        let mut xl = [0.0f32; C];
        for (xc, plane) in xl.iter_mut().zip(x) {
            *xc = plane[l];
        }
        let (w, rest) = scratch.split_at_mut(k);
        let (var, mu) = rest.split_at_mut(k);
        *fg = update_pixel::<C>(p, &xl, w, var, mu);
        for (r, s) in scratch.iter().enumerate() {
            block[r * LANES + l] = *s;
        }
    }
    foreground
}

/// One pixel's update for a fixed number of Gaussians `K` (unrolled by the compiler): [`update_pixel`]'s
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

    /// The old per-pixel dispatch: the branching update for K = 3 and 5, the general one else.
    fn reference_update(
        p: &PixelParams,
        x: &[f32],
        w: &mut [f32],
        var: &mut [f32],
        mu: &mut [f32],
    ) -> bool {
        match (x.len(), w.len()) {
            (1, 3) => update_pixel_k::<1, 3>(p, &[x[0]], w, var, mu),
            (1, 5) => update_pixel_k::<1, 5>(p, &[x[0]], w, var, mu),
            (3, 3) => update_pixel_k::<3, 3>(p, &[x[0], x[1], x[2]], w, var, mu),
            (3, 5) => update_pixel_k::<3, 5>(p, &[x[0], x[1], x[2]], w, var, mu),
            (1, _) => update_pixel::<1>(p, &[x[0]], w, var, mu),
            _ => update_pixel::<3>(p, &[x[0], x[1], x[2]], w, var, mu),
        }
    }

    /// The vectorised block update against the branching pixel update it replaced, bit for
    /// bit: the same mask and the same weights, variances and means at every pixel after every
    /// frame; grey and colour, K = 3 and 5 (the fixed-K kernel) and 2 and 4 (the general one),
    /// on a frame that is not a whole number of blocks. The pixels are steady with noise,
    /// constant (equal values, ties in the ordering), flickering between two values, or jumping
    /// to fresh values (new Gaussians, replacements).
    #[test]
    fn block_update_is_bit_identical_to_the_pixel_update() {
        let (width, height) = (37u32, 11u32);
        let n = (width * height) as usize;
        for (k, c) in [(3, 1), (3, 3), (5, 1), (5, 3), (4, 1), (2, 3)] {
            let params = MogParams {
                components: k,
                min_blob_area_px: 0,
                max_hole_area_px: 0,
                ..MogParams::default()
            };
            let mut model = if c == 1 {
                MogModel::new_gray(width, height, params.clone())
            } else {
                MogModel::new_rgb(width, height, params.clone())
            }
            .expect("params");
            let p = PixelParams::new(&params, c);
            let mut rw = vec![0.0f32; n * k];
            let mut rv = vec![params.initial_sigma.powi(2); n * k];
            let mut rm = vec![0.0f32; n * k * c];
            let mut rng = Lcg::new(7 + k as u64 * 3 + c as u64);
            let base: Vec<f64> = (0..n * c).map(|_| 20.0 + 200.0 * rng.unit()).collect();
            let mut mask = GrayImage::new(1, 1);
            let (mut foreground, mut background) = (0usize, 0usize);
            for frame in 0..80 {
                let pixels: Vec<u8> = (0..n * c)
                    .map(|i| {
                        // Runs of 12 pixels of a kind, so that some groups of eight are all steady.
                        let v = match (i / c / 12) % 4 {
                            0 => base[i] + 4.0 * (rng.unit() - 0.5),
                            1 => base[i],
                            2 => base[i] + if frame % 3 == 0 { 40.0 } else { 0.0 },
                            _ if rng.unit() < 0.3 => 255.0 * rng.unit(),
                            _ => base[i] + 2.0 * (rng.unit() - 0.5),
                        };
                        v.round().clamp(0.0, 255.0) as u8
                    })
                    .collect();
                if c == 1 {
                    let image = GrayImage::from_raw(width, height, pixels.clone()).expect("size");
                    model.apply_gray(&image, &mut mask).expect("size");
                } else {
                    let image = RgbImage::from_raw(width, height, pixels.clone()).expect("size");
                    model.apply_rgb(&image, &mut mask).expect("size");
                }
                for q in 0..n {
                    let x: Vec<f32> = pixels[q * c..(q + 1) * c]
                        .iter()
                        .map(|&v| f32::from(v))
                        .collect();
                    let (w, var, mu) = (
                        &mut rw[q * k..(q + 1) * k],
                        &mut rv[q * k..(q + 1) * k],
                        &mut rm[q * k * c..(q + 1) * k * c],
                    );
                    let expected = if frame == 0 {
                        w.fill(0.0);
                        w[0] = 1.0;
                        mu[..c].copy_from_slice(&x);
                        BACKGROUND
                    } else if reference_update(&p, &x, w, var, mu) {
                        foreground += 1;
                        FOREGROUND
                    } else {
                        background += 1;
                        BACKGROUND
                    };
                    assert_eq!(
                        mask.as_raw()[q],
                        expected,
                        "K {k}, C {c}, frame {frame}, px {q}"
                    );
                    let (bw, bv, bm) = model.pixel(q);
                    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&bw), bits(w), "K {k}, C {c}, frame {frame}, px {q}: w");
                    assert_eq!(
                        bits(&bv),
                        bits(var),
                        "K {k}, C {c}, frame {frame}, px {q}: var"
                    );
                    assert_eq!(
                        bits(&bm),
                        bits(mu),
                        "K {k}, C {c}, frame {frame}, px {q}: mu"
                    );
                }
            }
            // Both classes occur, so the comparison covers both branches.
            assert!(
                foreground > n * 5 && background > n * 20,
                "{foreground} {background}"
            );
        }
    }

    /// Groups of eight pixels that all match their first Gaussian, near a tie with the second
    /// so that the update sometimes reorders them: the vector path must see the reordering
    /// and agree with [`update_pixel_k`] bit for bit.
    #[test]
    fn block_update_sees_a_reordering_after_a_first_gaussian_match() {
        let params = MogParams::default();
        let p = PixelParams::new(&params, 1);
        let mut rng = Lcg::new(99);
        let mut reordered = 0;
        for _ in 0..200 {
            let mut block = vec![0.0f32; LANES * 3 * 3];
            let mut x = [[0.0f32; LANES]; 1];
            let mut reference = Vec::new();
            for l in 0..LANES {
                let w0 = (0.4 + 0.1 * rng.unit()) as f32;
                let w1 = w0 * (0.97 + 0.03 * rng.unit()) as f32;
                let ws = [w0, w1, 1.0 - w0 - w1];
                let var = (25.0 + 75.0 * rng.unit()) as f32;
                let vs = [var, var, 225.0];
                let ms = [100.0f32, 180.0, 30.0];
                for i in 0..3 {
                    block[i * LANES + l] = ws[i];
                    block[(3 + i) * LANES + l] = vs[i];
                    block[(6 + i) * LANES + l] = ms[i];
                }
                x[0][l] =
                    (100.0 + (2.0 + 0.45 * rng.unit()) * f64::from(var).sqrt()).floor() as f32;
                let (mut w, mut v, mut m) = (ws, vs, ms);
                let f = update_pixel_k::<1, 3>(&p, &[x[0][l]], &mut w, &mut v, &mut m);
                reordered += usize::from(m[0] > 150.0);
                reference.push((f, w, v, m));
            }
            let foreground = update_block::<1, 3>(&p, &x, &mut block);
            for (l, (f, w, v, m)) in reference.iter().enumerate() {
                assert_eq!(foreground[l], *f);
                for i in 0..3 {
                    assert_eq!(
                        block[i * LANES + l].to_bits(),
                        w[i].to_bits(),
                        "w{i} lane {l}"
                    );
                    assert_eq!(block[(3 + i) * LANES + l].to_bits(), v[i].to_bits());
                    assert_eq!(block[(6 + i) * LANES + l].to_bits(), m[i].to_bits());
                }
            }
        }
        eprintln!("{reordered} of {} pixels reordered", 200 * LANES);
        assert!(reordered > 100, "{reordered} reorderings");
    }
}
