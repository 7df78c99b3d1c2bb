//! The correlation coefficient of a template at every position of an image (Lewis 1995).
//!
//! `gamma(u, v) = sum (f - mean_f(u, v)) (t - mean_t) / sqrt(sum (f - mean_f(u, v))^2 * sum (t - mean_t)^2)`,
//! in [-1, 1], for the window of `f` whose top-left pixel is `(u, v)`.
//! With a zero-mean template the numerator is the plain correlation `sum f * (t - mean_t)`;
//! the window sums and sums of squares of the denominator come from integral images, so
//! they cost four look-ups per position whatever the template size.
//! The numerator is computed either directly (an axpy per template pixel over a row of
//! positions, which the compiler vectorises) or through the FFT of real data (`realfft` over
//! `rustfft`); see [`NumeratorMethod`] and `engine/benches/README.md` for which is faster when.

use std::sync::Arc;

use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use super::{FloatImage, TrackError};

/// Windows whose variance per pixel is below this (grey levels squared) count as flat:
/// their score is 0, not an arbitrary ratio of two tiny numbers.
pub const FLAT_VARIANCE_PER_PX: f64 = 1e-4;

/// Summed-area tables of an image and of its square, in `f64`.
#[derive(Clone, Debug, Default)]
pub struct IntegralImages {
    width: usize,
    height: usize,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
}

impl IntegralImages {
    /// The tables of `image`.
    pub fn new(image: &FloatImage) -> Self {
        let mut tables = Self::default();
        tables.compute(image);
        tables
    }

    /// Recomputes the tables for `image`, reusing the buffers.
    pub fn compute(&mut self, image: &FloatImage) {
        let (w, h) = (image.width() as usize, image.height() as usize);
        self.width = w;
        self.height = h;
        let stride = w + 1;
        self.sum.clear();
        self.sum.resize(stride * (h + 1), 0.0);
        self.sum_sq.clear();
        self.sum_sq.resize(stride * (h + 1), 0.0);
        let pixels = image.as_raw();
        for y in 0..h {
            let row = &pixels[y * w..(y + 1) * w];
            let (above, below) = self.sum.split_at_mut((y + 1) * stride);
            let (above_sq, below_sq) = self.sum_sq.split_at_mut((y + 1) * stride);
            let prev = &above[y * stride + 1..(y + 1) * stride];
            let prev_sq = &above_sq[y * stride + 1..(y + 1) * stride];
            let cur = &mut below[1..stride];
            let cur_sq = &mut below_sq[1..stride];
            let (mut row_sum, mut row_sq) = (0.0f64, 0.0f64);
            for ((((&v, c), cs), &p), &ps) in row
                .iter()
                .zip(cur.iter_mut())
                .zip(cur_sq.iter_mut())
                .zip(prev)
                .zip(prev_sq)
            {
                let v = f64::from(v);
                row_sum += v;
                row_sq += v * v;
                *c = p + row_sum;
                *cs = ps + row_sq;
            }
        }
    }

    /// Sums and sums of squares of the `w` x `h` windows with top-left pixels `(u, y)` for
    /// `u` in `0..count`, written into `sums` and `sums_sq`.
    fn window_row_sums(
        &self,
        y: usize,
        w: usize,
        h: usize,
        count: usize,
        sums: &mut [f64],
        sums_sq: &mut [f64],
    ) {
        let stride = self.width + 1;
        let (top, bottom) = (y * stride, (y + h) * stride);
        for (table, out) in [(&self.sum, sums), (&self.sum_sq, sums_sq)] {
            let (t0, t1) = (&table[top..top + count], &table[top + w..top + w + count]);
            let (b0, b1) = (
                &table[bottom..bottom + count],
                &table[bottom + w..bottom + w + count],
            );
            for ((((o, &a), &b), &c), &d) in out.iter_mut().zip(t0).zip(t1).zip(b0).zip(b1) {
                *o = d - c - b + a;
            }
        }
    }

    /// Sum and sum of squares of the `w` x `h` window with top-left pixel `(x, y)`.
    ///
    /// # Panics
    /// When the window does not lie inside the image.
    pub fn window_sums(&self, x: usize, y: usize, w: usize, h: usize) -> (f64, f64) {
        assert!(
            x + w <= self.width && y + h <= self.height,
            "window outside the image"
        );
        let stride = self.width + 1;
        let (a, b) = (y * stride + x, y * stride + x + w);
        let (c, d) = ((y + h) * stride + x, (y + h) * stride + x + w);
        (
            self.sum[d] - self.sum[b] - self.sum[c] + self.sum[a],
            self.sum_sq[d] - self.sum_sq[b] - self.sum_sq[c] + self.sum_sq[a],
        )
    }
}

/// A template prepared for correlation: its pixels less their mean, and their energy.
#[derive(Clone, Debug)]
pub struct Template {
    id: u64,
    width: usize,
    height: usize,
    zero_mean: Vec<f32>,
    energy: f64,
    masked: Option<MaskedPixels>,
}

/// The pixels of a masked template that [`Template::score`] uses.
#[derive(Clone, Debug)]
struct MaskedPixels {
    indices: Vec<u32>,
    zero_mean: Vec<f32>,
    energy: f64,
}

impl Template {
    /// Prepares `image` as a template.
    ///
    /// # Errors
    /// [`TrackError::FlatTemplate`] when the image is empty or has (almost) no contrast:
    /// nothing can be matched with it.
    pub fn new(image: &FloatImage) -> Result<Self, TrackError> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let n = width * height;
        if n == 0 {
            return Err(TrackError::FlatTemplate);
        }
        let mean = mean_f64(image.as_raw());
        let zero_mean: Vec<f32> = image
            .as_raw()
            .iter()
            .map(|&v| (f64::from(v) - mean) as f32)
            .collect();
        let energy: f64 = zero_mean.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        if energy <= FLAT_VARIANCE_PER_PX * n as f64 {
            return Err(TrackError::FlatTemplate);
        }
        static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        Ok(Self {
            id: NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            width,
            height,
            zero_mean,
            energy,
            masked: None,
        })
    }

    /// Prepares `image` as a template that scores only the pixels where `keep` is true (the
    /// subject's pixels of a patch straddling its edge), in [`Template::score`] and in
    /// [`ncc_map`] (there always by direct correlation, three times the cost).
    ///
    /// # Errors
    /// [`TrackError::FlatTemplate`] when the image, or its kept pixels, have no contrast.
    ///
    /// # Panics
    /// When `keep` does not have one value per pixel.
    pub fn with_mask(image: &FloatImage, keep: &[bool]) -> Result<Self, TrackError> {
        let mut template = Self::new(image)?;
        assert_eq!(keep.len(), image.as_raw().len(), "one mask value per pixel");
        let indices: Vec<u32> = (0..keep.len() as u32)
            .filter(|&i| keep[i as usize])
            .collect();
        let values: Vec<f64> = indices
            .iter()
            .map(|&i| f64::from(image.as_raw()[i as usize]))
            .collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n.max(1.0);
        let zero_mean: Vec<f32> = values.iter().map(|&v| (v - mean) as f32).collect();
        let energy: f64 = zero_mean.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        if values.is_empty() || energy <= FLAT_VARIANCE_PER_PX * n {
            return Err(TrackError::FlatTemplate);
        }
        template.masked = Some(MaskedPixels {
            indices,
            zero_mean,
            energy,
        });
        Ok(template)
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Pixels less their mean, row-major.
    pub fn zero_mean(&self) -> &[f32] {
        &self.zero_mean
    }

    /// `sum (t - mean_t)^2`.
    pub fn energy(&self) -> f64 {
        self.energy
    }

    /// The pixels [`Template::score`] compares: their row-major indices (`None`: all of
    /// them), their values less their mean, and the sum of those squared.
    pub fn used_pixels(&self) -> (Option<&[u32]>, &[f32], f64) {
        match &self.masked {
            Some(m) => (Some(&m.indices), &m.zero_mean, m.energy),
            None => (None, &self.zero_mean, self.energy),
        }
    }

    /// The contrast of an image of the template's size relative to the template's: the
    /// standard deviation of its pixels over that of the template's, both over the pixels
    /// [`Template::score`] compares. The correlation coefficient ignores contrast, so a
    /// faint, smooth window can score as well as the textured patch it resembles; this says
    /// when it does.
    ///
    /// # Panics
    /// When `pixels` does not have `width * height` values.
    pub fn contrast_ratio(&self, pixels: &[f32]) -> f64 {
        assert_eq!(pixels.len(), self.zero_mean.len(), "size mismatch");
        let (indices, _, energy) = self.used_pixels();
        let (mut s1, mut s2, mut n) = (0.0f64, 0.0f64, 0.0f64);
        let mut add = |v: f32| {
            let v = f64::from(v);
            s1 += v;
            s2 += v * v;
            n += 1.0;
        };
        match indices {
            Some(ix) => ix.iter().for_each(|&i| add(pixels[i as usize])),
            None => pixels.iter().for_each(|&v| add(v)),
        }
        let window_energy = (s2 - s1 * s1 / n.max(1.0)).max(0.0);
        (window_energy / energy).sqrt()
    }

    /// The correlation coefficient of the template with an image of the same size, row-major.
    ///
    /// # Panics
    /// When `pixels` does not have `width * height` values.
    pub fn score(&self, pixels: &[f32]) -> f64 {
        assert_eq!(pixels.len(), self.zero_mean.len(), "size mismatch");
        if let Some(m) = &self.masked {
            let (mut s1, mut s2, mut num) = (0.0f64, 0.0f64, 0.0f64);
            for (&i, &t) in m.indices.iter().zip(&m.zero_mean) {
                let f = f64::from(pixels[i as usize]);
                s1 += f;
                s2 += f * f;
                num += f * f64::from(t);
            }
            return coefficient(num, s1, s2, m.indices.len() as f64, m.energy);
        }
        let n = pixels.len() as f64;
        // Four independent lanes per sum: no serial dependency chain, and vectorisable.
        let (mut s1, mut s2, mut num) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
        let mut f_chunks = pixels.chunks_exact(4);
        let mut t_chunks = self.zero_mean.chunks_exact(4);
        for (f4, t4) in (&mut f_chunks).zip(&mut t_chunks) {
            for l in 0..4 {
                let f = f64::from(f4[l]);
                s1[l] += f;
                s2[l] += f * f;
                num[l] += f * f64::from(t4[l]);
            }
        }
        for (&f, &t) in f_chunks.remainder().iter().zip(t_chunks.remainder()) {
            let f = f64::from(f);
            s1[0] += f;
            s2[0] += f * f;
            num[0] += f * f64::from(t);
        }
        let total = |a: [f64; 4]| (a[0] + a[1]) + (a[2] + a[3]);
        coefficient(total(num), total(s1), total(s2), n, self.energy)
    }
}

/// The correlation coefficient from the numerator and the window's sums; 0 on a flat window.
fn coefficient(numerator: f64, sum: f64, sum_sq: f64, n: f64, template_energy: f64) -> f64 {
    let var = sum_sq - sum * sum / n;
    if var <= FLAT_VARIANCE_PER_PX * n {
        return 0.0;
    }
    (numerator / (var * template_energy).sqrt()).clamp(-1.0, 1.0)
}

/// [`coefficient`] over a row of positions, in place on their numerators: the variance in
/// `f64` (a difference of large sums), the square root and the division in `f32`, with no
/// early return so the loop vectorises (two positions per instruction in the baseline x86-64
/// build, by the profile; the scalar `f64` ones were half of a 120x120 map).
fn coefficient_row(numerators: &mut [f32], sums: &[f64], sums_sq: &[f64], n: f64, energy: f64) {
    let flat_var = FLAT_VARIANCE_PER_PX * n;
    for ((o, &s1), &s2) in numerators.iter_mut().zip(sums).zip(sums_sq) {
        let var = s2 - s1 * s1 / n;
        // Negative or zero on a flat window: the NaN it gives is not selected.
        let denominator = (var * energy) as f32;
        let r = (*o / denominator.sqrt()).clamp(-1.0, 1.0);
        *o = if var > flat_var { r } else { 0.0 };
    }
}

/// The mean of `values`, summed in `f64` over eight independent lanes (a single running sum
/// waits on every addition: a fifth of a 120x120 map went there).
fn mean_f64(values: &[f32]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut lanes = [0.0f64; 8];
    let chunks = values.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().map(|&v| f64::from(v)).sum();
    for chunk in chunks {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane += f64::from(v);
        }
    }
    (lanes.iter().sum::<f64>() + rest) / values.len() as f64
}

/// How the numerator of the correlation coefficient is computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NumeratorMethod {
    /// Sum of products at every position; cost `positions * template pixels`.
    Direct,
    /// Through the 2-D FFT of the image and of the template; cost about `3 N log N`
    /// for an image of `N` pixels, whatever the template size.
    Fft,
    /// Direct when its multiply-adds (`positions * template pixels`) are fewer than
    /// [`FFT_MACS_PER_POINT_LOG`]` * N log2 N` for the FFT of `N` points, FFT otherwise.
    #[default]
    Auto,
}

/// Cost ratio used by [`NumeratorMethod::Auto`]: direct multiply-adds that take as long as one
/// `N log2 N` unit of the FFT path, measured on this project's 2-core machine where the two
/// are closest (`engine/benches/README.md`, 2026-12-25: a 40x48 template over a 44x52 window,
/// 48 k multiply-adds in 11.0 µs direct, 2430 FFT points in 7.3 µs). It was 7 while the FFT
/// was complex and the coefficients scalar.
pub const FFT_MACS_PER_POINT_LOG: f64 = 1.2;

/// The correlation coefficient of `template` at every position of `image`.
///
/// `dst` becomes `(W - w + 1) x (H - h + 1)` (reallocated only when its size differs);
/// `dst[(u, v)]` is the score of the window with top-left pixel `(u, v)`.
/// Flat windows score 0.
///
/// # Errors
/// [`TrackError::TemplateLargerThanImage`] when the template does not fit in the image.
///
/// # Panics
/// When `integral` was not computed from `image` (its size differs).
pub fn ncc_map(
    image: &FloatImage,
    integral: &IntegralImages,
    template: &Template,
    method: NumeratorMethod,
    scratch: &mut NccScratch,
    dst: &mut FloatImage,
) -> Result<(), TrackError> {
    let (iw, ih) = (image.width() as usize, image.height() as usize);
    let (tw, th) = (template.width, template.height);
    if tw > iw || th > ih {
        return Err(TrackError::TemplateLargerThanImage {
            template_w: tw,
            template_h: th,
            image_w: iw,
            image_h: ih,
        });
    }
    let (ow, oh) = (iw - tw + 1, ih - th + 1);
    if dst.dimensions() != (ow as u32, oh as u32) {
        *dst = FloatImage::new(ow as u32, oh as u32);
    }
    let method = match method {
        NumeratorMethod::Auto => {
            let macs = (ow * oh * tw * th) as f64;
            let fft_len = (fast_fft_len(iw) * fast_fft_len(ih)) as f64;
            if macs > FFT_MACS_PER_POINT_LOG * fft_len * fft_len.log2() {
                NumeratorMethod::Fft
            } else {
                NumeratorMethod::Direct
            }
        }
        m => m,
    };
    if let Some(masked) = &template.masked {
        masked_direct(image, template, masked, scratch, dst);
        return Ok(());
    }
    match method {
        NumeratorMethod::Fft => numerator_fft(image, template, scratch, dst),
        _ => numerator_direct(image, template, dst),
    }
    assert!(
        integral.width == iw && integral.height == ih,
        "integral images of another image"
    );
    let n = (tw * th) as f64;
    scratch.row_sums.resize(ow, 0.0);
    scratch.row_sums_sq.resize(ow, 0.0);
    for (v, out) in dst.as_mut().chunks_exact_mut(ow).enumerate() {
        integral.window_row_sums(
            v,
            tw,
            th,
            ow,
            &mut scratch.row_sums,
            &mut scratch.row_sums_sq,
        );
        coefficient_row(
            out,
            &scratch.row_sums,
            &scratch.row_sums_sq,
            n,
            template.energy,
        );
    }
    Ok(())
}

/// The correlation coefficient of a masked template: numerator and the window's masked sums
/// all by direct correlation (kernels: the masked zero-mean template, and the mask itself
/// on the image and on its square), on the image less its mean to keep `f32` round-off small.
fn masked_direct(
    image: &FloatImage,
    template: &Template,
    masked: &MaskedPixels,
    scratch: &mut NccScratch,
    dst: &mut FloatImage,
) {
    let (tw, th) = (template.width, template.height);
    let n = masked.indices.len() as f64;
    let mut zm = vec![0.0f32; tw * th];
    let mut ones = vec![0.0f32; tw * th];
    for (&i, &t) in masked.indices.iter().zip(&masked.zero_mean) {
        zm[i as usize] = t;
        ones[i as usize] = 1.0;
    }
    let mean = mean_f64(image.as_raw()) as f32;
    let centred = FloatImage::from_raw(
        image.width(),
        image.height(),
        image.as_raw().iter().map(|&v| v - mean).collect(),
    )
    .expect("same size");
    let squared = FloatImage::from_raw(
        image.width(),
        image.height(),
        centred.as_raw().iter().map(|&v| v * v).collect(),
    )
    .expect("same size");
    let (ow, oh) = dst.dimensions();
    let mut s1 = std::mem::take(&mut scratch.masked_s1);
    let mut s2 = std::mem::take(&mut scratch.masked_s2);
    if s1.dimensions() != (ow, oh) {
        s1 = FloatImage::new(ow, oh);
        s2 = FloatImage::new(ow, oh);
    }
    correlate_direct(&centred, &zm, tw, th, dst);
    correlate_direct(&centred, &ones, tw, th, &mut s1);
    correlate_direct(&squared, &ones, tw, th, &mut s2);
    for ((o, &a), &b) in dst.as_mut().iter_mut().zip(s1.as_raw()).zip(s2.as_raw()) {
        *o = coefficient(f64::from(*o), f64::from(a), f64::from(b), n, masked.energy) as f32;
    }
    scratch.masked_s1 = s1;
    scratch.masked_s2 = s2;
}

/// `dst[(u, v)] = sum_ij image[(u + i, v + j)] * t0[(i, j)]`, row by row of positions.
fn numerator_direct(image: &FloatImage, template: &Template, dst: &mut FloatImage) {
    correlate_direct(
        image,
        &template.zero_mean,
        template.width,
        template.height,
        dst,
    );
}

/// `dst[(u, v)] = sum_ij image[(u + i, v + j)] * kernel[(i, j)]` for a `tw x th` kernel.
fn correlate_direct(
    image: &FloatImage,
    kernel: &[f32],
    tw: usize,
    th: usize,
    dst: &mut FloatImage,
) {
    let iw = image.width() as usize;
    let ow = dst.width() as usize;
    let pixels = image.as_raw();
    if ow < DOT_ORDER_BELOW_POSITIONS {
        // Few positions per row: a dot product per position over each template row.
        for (v, out) in dst.as_mut().chunks_exact_mut(ow).enumerate() {
            for (u, o) in out.iter_mut().enumerate() {
                let mut sum = 0.0;
                for j in 0..th {
                    let row = &pixels[(v + j) * iw + u..(v + j) * iw + u + tw];
                    sum += dot(row, &kernel[j * tw..(j + 1) * tw]);
                }
                *o = sum;
            }
        }
        return;
    }
    for (v, acc) in dst.as_mut().chunks_exact_mut(ow).enumerate() {
        acc.fill(0.0);
        for j in 0..th {
            let row = &pixels[(v + j) * iw..(v + j + 1) * iw];
            let trow = &kernel[j * tw..(j + 1) * tw];
            for (i, &t) in trow.iter().enumerate() {
                // An axpy over the positions of this row: vectorises.
                for (a, &f) in acc.iter_mut().zip(&row[i..i + ow]) {
                    *a += t * f;
                }
            }
        }
    }
}

/// Below this many positions per row, the direct numerator loops over positions outside and
/// template pixels inside (dot products); above, the other way (axpys over a row of positions).
const DOT_ORDER_BELOW_POSITIONS: usize = 16;

/// `sum a[i] b[i]` in eight independent lanes (vectorisable).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (a8, b8) in ac.zip(bc) {
        for l in 0..8 {
            lanes[l] += a8[l] * b8[l];
        }
    }
    let mut sum = ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3]))
        + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]));
    for (x, y) in ar.iter().zip(br) {
        sum += x * y;
    }
    sum
}

/// Reusable buffers and FFT plans for [`ncc_map`] with [`NumeratorMethod::Fft`].
#[derive(Default)]
pub struct NccScratch {
    real_planner: Option<RealFftPlanner<f32>>,
    planner: Option<FftPlanner<f32>>,
    plans: Option<FftPlans>,
    /// One padded row, real (the input of a row transform, the output of an inverse one).
    real_row: Vec<f32>,
    /// One row's half spectrum.
    row_spectrum: Vec<Complex<f32>>,
    /// The image's half spectrum, column-major: `width / 2 + 1` columns of `height` values.
    image_spectrum: Vec<Complex<f32>>,
    /// The template's, conjugated, in the same layout.
    template_spectrum: Vec<Complex<f32>>,
    fft_scratch: Vec<Complex<f32>>,
    /// Which template and FFT size `template_spectrum` holds.
    cached_template: Option<(u64, usize, usize)>,
    row_sums: Vec<f64>,
    row_sums_sq: Vec<f64>,
    masked_s1: FloatImage,
    masked_s2: FloatImage,
}

impl std::fmt::Debug for NccScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NccScratch").finish_non_exhaustive()
    }
}

/// The plans of a `width x height` 2-D transform of real data: real-to-complex along the rows,
/// complex along the `width / 2 + 1` columns of the half spectrum.
struct FftPlans {
    width: usize,
    height: usize,
    row_forward: Arc<dyn RealToComplex<f32>>,
    row_inverse: Arc<dyn ComplexToReal<f32>>,
    col_forward: Arc<dyn Fft<f32>>,
    col_inverse: Arc<dyn Fft<f32>>,
}

impl FftPlans {
    /// Complex values per row of the half spectrum.
    fn half_width(&self) -> usize {
        self.width / 2 + 1
    }

    /// The scratch length every transform of these plans fits in.
    fn scratch_len(&self) -> usize {
        self.row_forward
            .get_scratch_len()
            .max(self.row_inverse.get_scratch_len())
            .max(self.col_forward.get_inplace_scratch_len())
            .max(self.col_inverse.get_inplace_scratch_len())
    }
}

/// The smallest size `>= n` whose only prime factors are 2, 3 and 5 (fast FFT lengths).
fn fast_fft_len(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3, 5] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

impl NccScratch {
    fn plans(&mut self, width: usize, height: usize) -> &FftPlans {
        let stale = self
            .plans
            .as_ref()
            .is_none_or(|p| p.width != width || p.height != height);
        if stale {
            let real = self.real_planner.get_or_insert_with(RealFftPlanner::new);
            let (row_forward, row_inverse) =
                (real.plan_fft_forward(width), real.plan_fft_inverse(width));
            let planner = self.planner.get_or_insert_with(FftPlanner::new);
            self.plans = Some(FftPlans {
                width,
                height,
                row_forward,
                row_inverse,
                col_forward: planner.plan_fft_forward(height),
                col_inverse: planner.plan_fft_inverse(height),
            });
        }
        self.plans.as_ref().expect("plans were just set")
    }
}

/// The half spectrum of a real `pw x ph` image whose first `h` rows are `row(y)` written into
/// the first `w` values of a zeroed row (the rest is zero padding), into `out` in
/// [`NccScratch::image_spectrum`]'s column-major layout.
#[allow(clippy::too_many_arguments)]
fn half_spectrum(
    plans: &FftPlans,
    h: usize,
    mut row: impl FnMut(usize, &mut [f32]),
    real_row: &mut Vec<f32>,
    row_spectrum: &mut Vec<Complex<f32>>,
    scratch: &mut [Complex<f32>],
    out: &mut Vec<Complex<f32>>,
) {
    let (pw, ph, cw) = (plans.width, plans.height, plans.half_width());
    out.clear();
    out.resize(cw * ph, Complex::default());
    real_row.resize(pw, 0.0);
    row_spectrum.resize(cw, Complex::default());
    for y in 0..h.min(ph) {
        real_row.fill(0.0);
        row(y, real_row);
        plans
            .row_forward
            .process_with_scratch(
                real_row,
                row_spectrum,
                &mut scratch[..plans.row_forward.get_scratch_len()],
            )
            .expect("buffers sized from the plan");
        for (x, &v) in row_spectrum.iter().enumerate() {
            out[x * ph + y] = v;
        }
    }
    // The rows past `h` are zero, and so is their spectrum. Columns next, in place.
    let n = plans.col_forward.get_inplace_scratch_len();
    plans
        .col_forward
        .process_with_scratch(out, &mut scratch[..n]);
}

/// The numerator by correlation in the frequency domain: `IFFT(F * conj(T))`, with transforms
/// of real data (half spectra: about half the work of complex ones), and the inverse row
/// transforms only for the rows of valid positions.
/// The image is centred on its mean first, which keeps `f32` round-off small.
fn numerator_fft(
    image: &FloatImage,
    template: &Template,
    scratch: &mut NccScratch,
    dst: &mut FloatImage,
) {
    let (iw, ih) = (image.width() as usize, image.height() as usize);
    let (tw, th) = (template.width, template.height);
    let (ow, oh) = (dst.width() as usize, dst.height() as usize);
    // Circular correlation is exact at the valid positions when the size covers the image.
    let (pw, ph) = (fast_fft_len(iw), fast_fft_len(ih));
    scratch.plans(pw, ph);
    let NccScratch {
        plans,
        real_row,
        row_spectrum,
        image_spectrum,
        template_spectrum,
        fft_scratch,
        cached_template,
        ..
    } = scratch;
    let plans = plans.as_ref().expect("plans were just set");
    let cw = plans.half_width();
    fft_scratch.resize(plans.scratch_len(), Complex::default());
    let pixels = image.as_raw();
    let mean = mean_f64(pixels) as f32;
    // The template's spectrum (conjugated) is kept for the next call.
    let key = (template.id, pw, ph);
    if *cached_template != Some(key) {
        let zero_mean = &template.zero_mean;
        half_spectrum(
            plans,
            th,
            |y, row| row[..tw].copy_from_slice(&zero_mean[y * tw..(y + 1) * tw]),
            real_row,
            row_spectrum,
            fft_scratch,
            template_spectrum,
        );
        for v in template_spectrum.iter_mut() {
            *v = v.conj();
        }
        *cached_template = Some(key);
    }
    half_spectrum(
        plans,
        ih,
        |y, row| {
            for (o, &p) in row[..iw].iter_mut().zip(&pixels[y * iw..(y + 1) * iw]) {
                *o = p - mean;
            }
        },
        real_row,
        row_spectrum,
        fft_scratch,
        image_spectrum,
    );
    for (a, b) in image_spectrum.iter_mut().zip(template_spectrum.iter()) {
        *a *= b;
    }
    // Inverse: the columns, then the rows of valid positions only.
    let n = plans.col_inverse.get_inplace_scratch_len();
    plans
        .col_inverse
        .process_with_scratch(image_spectrum, &mut fft_scratch[..n]);
    let n = plans.row_inverse.get_scratch_len();
    let scale = 1.0 / (pw * ph) as f32;
    let out = dst.as_mut();
    for v in 0..oh {
        for (x, s) in row_spectrum.iter_mut().enumerate() {
            *s = image_spectrum[x * ph + v];
        }
        // The spectrum of a real row is real at 0 and at the Nyquist frequency; round-off
        // leaves a trace there that the inverse would report as invalid input.
        row_spectrum[0].im = 0.0;
        if pw.is_multiple_of(2) {
            row_spectrum[cw - 1].im = 0.0;
        }
        plans
            .row_inverse
            .process_with_scratch(row_spectrum, real_row, &mut fft_scratch[..n])
            .expect("buffers sized from the plan");
        // The template is zero-mean, so removing the image mean changed nothing in the
        // numerator.
        for (o, &r) in out[v * ow..(v + 1) * ow].iter_mut().zip(real_row.iter()) {
            *o = r * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::test_util::{random_image, Lcg};

    #[test]
    fn contrast_ratio_is_the_ratio_of_standard_deviations_where_the_score_cannot_tell() {
        let mut rng = Lcg::new(11);
        let image = random_image(&mut rng, 10, 8);
        let template = Template::new(&image).expect("textured");
        let faint: Vec<f32> = image.as_raw().iter().map(|&v| 0.3 * v + 40.0).collect();
        assert!(
            (template.score(&faint) - 1.0).abs() < 1e-6,
            "NCC ignores contrast"
        );
        assert!((template.contrast_ratio(&faint) - 0.3).abs() < 1e-5);
        assert!((template.contrast_ratio(image.as_raw()) - 1.0).abs() < 1e-6);
        // Masked: only the kept pixels count, whatever the others hold.
        let keep: Vec<bool> = (0..80).map(|i| i % 10 < 5).collect();
        let masked = Template::with_mask(&image, &keep).expect("textured");
        let mut strong: Vec<f32> = image.as_raw().iter().map(|&v| 2.0 * v).collect();
        for (i, v) in strong.iter_mut().enumerate() {
            if !keep[i] {
                *v = if i % 2 == 0 { 0.0 } else { 255.0 };
            }
        }
        assert!((masked.contrast_ratio(&strong) - 2.0).abs() < 1e-5);
    }

    /// The formula, term by term, in `f64`: the slow obvious reference.
    fn ncc_reference(image: &FloatImage, template: &FloatImage) -> Vec<f64> {
        let (iw, ih) = (image.width(), image.height());
        let (tw, th) = (template.width(), template.height());
        let n = f64::from(tw * th);
        let t_mean = template.pixels().map(|p| f64::from(p.0[0])).sum::<f64>() / n;
        let mut out = Vec::new();
        for v in 0..=ih - th {
            for u in 0..=iw - tw {
                let mut f_mean = 0.0;
                for j in 0..th {
                    for i in 0..tw {
                        f_mean += f64::from(image.get_pixel(u + i, v + j).0[0]);
                    }
                }
                f_mean /= n;
                let (mut num, mut df, mut dt) = (0.0, 0.0, 0.0);
                for j in 0..th {
                    for i in 0..tw {
                        let f = f64::from(image.get_pixel(u + i, v + j).0[0]) - f_mean;
                        let t = f64::from(template.get_pixel(i, j).0[0]) - t_mean;
                        num += f * t;
                        df += f * f;
                        dt += t * t;
                    }
                }
                out.push(if df * dt > 0.0 {
                    num / (df * dt).sqrt()
                } else {
                    0.0
                });
            }
        }
        out
    }

    #[test]
    fn fast_ncc_equals_reference_on_random_images() {
        let mut rng = Lcg::new(7);
        for case in 0..20 {
            let iw = 8 + rng.below(32) as u32;
            let ih = 8 + rng.below(20) as u32;
            let tw = 2 + rng.below(iw as u64 - 2) as u32;
            let th = 2 + rng.below(ih as u64 - 2) as u32;
            let image = random_image(&mut rng, iw, ih);
            let timg = random_image(&mut rng, tw, th);
            let template = Template::new(&timg).expect("random template has contrast");
            let want = ncc_reference(&image, &timg);
            let integral = IntegralImages::new(&image);
            let mut scratch = NccScratch::default();
            for method in [NumeratorMethod::Direct, NumeratorMethod::Fft] {
                let mut dst = FloatImage::new(1, 1);
                ncc_map(&image, &integral, &template, method, &mut scratch, &mut dst)
                    .expect("template fits");
                assert_eq!(dst.width(), iw - tw + 1);
                assert_eq!(dst.height(), ih - th + 1);
                for (k, (&got, &want)) in dst.as_raw().iter().zip(&want).enumerate() {
                    assert!(
                        (f64::from(got) - want).abs() < 1e-4,
                        "case {case} {method:?} at {k}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn masked_ncc_equals_reference_on_random_images() {
        let mut rng = Lcg::new(9);
        for case in 0..10 {
            let (iw, ih) = (10 + rng.below(16) as u32, 10 + rng.below(16) as u32);
            let (tw, th) = (3 + rng.below(6) as u32, 3 + rng.below(6) as u32);
            let image = random_image(&mut rng, iw, ih);
            let timg = random_image(&mut rng, tw, th);
            let keep: Vec<bool> = (0..tw * th).map(|_| rng.unit() < 0.7).collect();
            let Ok(template) = Template::with_mask(&timg, &keep) else {
                continue;
            };
            let mut dst = FloatImage::new(1, 1);
            ncc_map(
                &image,
                &IntegralImages::new(&image),
                &template,
                NumeratorMethod::Auto,
                &mut NccScratch::default(),
                &mut dst,
            )
            .expect("fits");
            for v in 0..=ih - th {
                for u in 0..=iw - tw {
                    // The formula over the kept pixels only.
                    let pairs: Vec<(f64, f64)> = (0..th)
                        .flat_map(|j| (0..tw).map(move |i| (i, j)))
                        .filter(|&(i, j)| keep[(j * tw + i) as usize])
                        .map(|(i, j)| {
                            (
                                f64::from(image.get_pixel(u + i, v + j).0[0]),
                                f64::from(timg.get_pixel(i, j).0[0]),
                            )
                        })
                        .collect();
                    let n = pairs.len() as f64;
                    let (mf, mt) = (
                        pairs.iter().map(|p| p.0).sum::<f64>() / n,
                        pairs.iter().map(|p| p.1).sum::<f64>() / n,
                    );
                    let num: f64 = pairs.iter().map(|p| (p.0 - mf) * (p.1 - mt)).sum();
                    let df: f64 = pairs.iter().map(|p| (p.0 - mf).powi(2)).sum();
                    let dt: f64 = pairs.iter().map(|p| (p.1 - mt).powi(2)).sum();
                    let want = num / (df * dt).sqrt();
                    let got = f64::from(dst.get_pixel(u, v).0[0]);
                    assert!(
                        (got - want).abs() < 1e-3,
                        "case {case} ({u}, {v}): {got} vs {want}"
                    );
                    let mut window = FloatImage::new(tw, th);
                    for j in 0..th {
                        for i in 0..tw {
                            window.put_pixel(i, j, *image.get_pixel(u + i, v + j));
                        }
                    }
                    assert!((template.score(window.as_raw()) - want).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn exact_copy_scores_one_and_peaks_at_its_place() {
        let mut rng = Lcg::new(3);
        let image = random_image(&mut rng, 30, 25);
        let timg = image::imageops::crop_imm(&image, 9, 6, 10, 8).to_image();
        let template = Template::new(&timg).expect("contrast");
        let mut dst = FloatImage::new(1, 1);
        ncc_map(
            &image,
            &IntegralImages::new(&image),
            &template,
            NumeratorMethod::Auto,
            &mut NccScratch::default(),
            &mut dst,
        )
        .expect("fits");
        let (best, score) = dst
            .enumerate_pixels()
            .map(|(x, y, p)| ((x, y), p.0[0]))
            .fold(((0, 0), f32::MIN), |a, b| if b.1 > a.1 { b } else { a });
        assert_eq!(best, (9, 6));
        assert!((score - 1.0).abs() < 1e-5);
    }

    #[test]
    fn flat_template_and_flat_window() {
        let flat = FloatImage::from_pixel(6, 6, image::Luma([80.0]));
        assert!(matches!(
            Template::new(&flat),
            Err(TrackError::FlatTemplate)
        ));
        let mut rng = Lcg::new(5);
        let template = Template::new(&random_image(&mut rng, 4, 4)).expect("contrast");
        let big_flat = FloatImage::from_pixel(12, 12, image::Luma([80.0]));
        let mut dst = FloatImage::new(1, 1);
        for method in [NumeratorMethod::Direct, NumeratorMethod::Fft] {
            ncc_map(
                &big_flat,
                &IntegralImages::new(&big_flat),
                &template,
                method,
                &mut NccScratch::default(),
                &mut dst,
            )
            .expect("fits");
            assert!(dst.as_raw().iter().all(|&s| s == 0.0), "{method:?}");
        }
        let too_big = Template::new(&random_image(&mut rng, 13, 4)).expect("contrast");
        assert!(ncc_map(
            &big_flat,
            &IntegralImages::new(&big_flat),
            &too_big,
            NumeratorMethod::Direct,
            &mut NccScratch::default(),
            &mut dst,
        )
        .is_err());
    }

    #[test]
    fn fast_ncc_equals_reference_at_the_size_of_a_search_window() {
        // Odd width, even height, a patch of 40x48 as the tracker's; a scratch reused for a
        // second image, as in tracking (cached template spectrum, same plans).
        let mut rng = Lcg::new(11);
        let timg = random_image(&mut rng, 40, 48);
        let template = Template::new(&timg).expect("contrast");
        let mut scratch = NccScratch::default();
        for _ in 0..2 {
            let image = random_image(&mut rng, 73, 82);
            let want = ncc_reference(&image, &timg);
            let mut dst = FloatImage::new(1, 1);
            ncc_map(
                &image,
                &IntegralImages::new(&image),
                &template,
                NumeratorMethod::Fft,
                &mut scratch,
                &mut dst,
            )
            .expect("fits");
            let worst = dst
                .as_raw()
                .iter()
                .zip(&want)
                .map(|(&g, &w)| (f64::from(g) - w).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-4, "largest difference {worst}");
        }
    }

    #[test]
    fn lane_mean_equals_the_plain_mean() {
        assert_eq!(mean_f64(&[]), 0.0);
        let mut rng = Lcg::new(3);
        for len in 1..40 {
            let values: Vec<f32> = (0..len).map(|_| rng.below(256) as f32).collect();
            let plain = values.iter().map(|&v| f64::from(v)).sum::<f64>() / len as f64;
            assert!((mean_f64(&values) - plain).abs() < 1e-12, "length {len}");
        }
    }

    #[test]
    fn coefficient_row_equals_the_scalar_coefficient() {
        // Windows of 4 pixels: a textured one, a flat one, one just above the flat limit.
        let n = 4.0;
        let energy = 20.0;
        let sums = [10.0, 8.0, 2.0];
        let sums_sq = [40.0, 16.0, 1.0 + FLAT_VARIANCE_PER_PX * n * 1.5];
        let mut numerators = [3.0f32, 1.0, -0.05];
        let want: Vec<f64> = (0..3)
            .map(|k| coefficient(f64::from(numerators[k]), sums[k], sums_sq[k], n, energy))
            .collect();
        coefficient_row(&mut numerators, &sums, &sums_sq, n, energy);
        assert_eq!(numerators[1], 0.0, "flat window");
        for (k, (&got, &want)) in numerators.iter().zip(&want).enumerate() {
            assert!((f64::from(got) - want).abs() < 1e-6, "{k}: {got} vs {want}");
        }
    }

    #[test]
    fn fast_fft_lengths() {
        assert_eq!(fast_fft_len(1), 1);
        assert_eq!(fast_fft_len(7), 8);
        assert_eq!(fast_fft_len(121), 125);
        assert_eq!(fast_fft_len(720), 720);
        assert_eq!(fast_fft_len(1281), 1296);
    }
}
