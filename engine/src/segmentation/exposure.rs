//! Exposure: how much brighter or darker a frame is than the background, and a background
//! made of frames taken at different exposures.
//!
//! A camera's automatic exposure (or a cloud, or a door opening) scales the whole picture.
//! Against a fixed background every pixel then differs, and a per-pixel temporal median of
//! frames at different exposures is not the scene at any one of them: where the subject
//! covers a pixel in a good share of the sampled frames, the median falls among the darker or
//! the brighter of the remaining ones. [`gain_across`] measures the scaling;
//! [`exposure_matched_median_rgb`] brings the frames to one exposure before the median.

use image::RgbImage;
use rayon::prelude::*;

use super::mog::temporal_median_rgb;
use super::SegmentationError;

/// Grid step, pixels, of the samples [`gain_across`] fits.
const GAIN_SAMPLE_STEP_PX: usize = 8;

/// The gain of `frame` against `background` as a line across the picture, `a + b x` (`x` in
/// pixels): least squares on the ratio of their (R + G + B) on a grid of pixels, twice more
/// without the samples over three median absolute deviations off (the subject, whose ratio
/// is anything). `(1, 0)` where too few samples are bright enough to tell.
pub fn gain_across(frame: &RgbImage, background: &RgbImage) -> (f64, f64) {
    let (w, h) = frame.dimensions();
    if background.dimensions() != (w, h) {
        return (1.0, 0.0);
    }
    let (f, g) = (frame.as_raw(), background.as_raw());
    let mut samples: Vec<(f64, f64)> = Vec::new();
    for y in (GAIN_SAMPLE_STEP_PX / 2..h as usize).step_by(GAIN_SAMPLE_STEP_PX) {
        for x in (GAIN_SAMPLE_STEP_PX / 2..w as usize).step_by(GAIN_SAMPLE_STEP_PX) {
            let i = 3 * (y * w as usize + x);
            let sum = |v: &[u8]| f64::from(v[i]) + f64::from(v[i + 1]) + f64::from(v[i + 2]);
            let (sf, sb) = (sum(f), sum(g));
            if sb >= 60.0 {
                samples.push((x as f64, sf / sb));
            }
        }
    }
    if samples.len() < 20 {
        return (1.0, 0.0);
    }
    let median = |mut v: Vec<f64>| {
        let k = v.len() / 2;
        *v.select_nth_unstable_by(k, f64::total_cmp).1
    };
    let (mut a, mut b) = (median(samples.iter().map(|s| s.1).collect()), 0.0);
    for _ in 0..2 {
        let residual = |s: &(f64, f64)| s.1 - (a + b * s.0);
        let mad = median(samples.iter().map(|s| residual(s).abs()).collect());
        let limit = 3.0 * mad.max(0.005);
        let kept: Vec<&(f64, f64)> = samples
            .iter()
            .filter(|s| residual(s).abs() <= limit)
            .collect();
        if kept.len() < 20 {
            break;
        }
        let n = kept.len() as f64;
        let mx = kept.iter().map(|s| s.0).sum::<f64>() / n;
        let my = kept.iter().map(|s| s.1).sum::<f64>() / n;
        let sxx: f64 = kept.iter().map(|s| (s.0 - mx).powi(2)).sum();
        let sxy: f64 = kept.iter().map(|s| (s.0 - mx) * (s.1 - my)).sum();
        b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        a = my - b * mx;
    }
    (a, b)
}

/// Whether a gain line `(a, b)` over a picture `width_px` wide is within 1 % of 1 at both
/// ends: no exposure change worth correcting.
pub(crate) fn is_unit_gain((a, b): (f64, f64), width_px: u32) -> bool {
    (a - 1.0).abs() <= 0.01 && (a + b * f64::from(width_px) - 1.0).abs() <= 0.01
}

/// Grey level from which a channel counts as saturated: brighter still, it reads the same.
const SATURATED_LEVEL: u8 = 254;

/// Per-pixel, per-channel median of colour frames brought to one exposure: the plain median
/// ([`temporal_median_rgb`]) first, then each frame divided by its gain against it
/// ([`gain_across`]), then the median again. A saturated channel is left as it is (how much
/// brighter it was is lost). Frames within 1 % of that first median's exposure are used as
/// they are, so a clip with a steady exposure gives the plain median.
///
/// # Errors
/// As [`temporal_median_rgb`].
pub fn exposure_matched_median_rgb(frames: &[&RgbImage]) -> Result<RgbImage, SegmentationError> {
    let first = temporal_median_rgb(frames)?;
    let gains: Vec<(f64, f64)> = frames.par_iter().map(|f| gain_across(f, &first)).collect();
    if gains.iter().all(|&g| is_unit_gain(g, first.width())) {
        return Ok(first);
    }
    let matched: Vec<RgbImage> = frames
        .par_iter()
        .zip(&gains)
        .map(|(frame, &(a, b))| {
            let mut out = (*frame).clone();
            let w = out.width() as usize;
            if w == 0 {
                return out;
            }
            for row in out.as_mut().chunks_exact_mut(3 * w) {
                for (x, pixel) in row.chunks_exact_mut(3).enumerate() {
                    let gain = (a + b * x as f64).max(1e-3);
                    for v in pixel.iter_mut().filter(|v| **v < SATURATED_LEVEL) {
                        *v = (f64::from(*v) / gain).round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
            out
        })
        .collect();
    let refs: Vec<&RgbImage> = matched.iter().collect();
    temporal_median_rgb(&refs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    const W: u32 = 64;
    const H: u32 = 48;

    /// The scene at unit exposure: a smooth pattern between 60 and 190 grey levels.
    fn scene(x: u32, y: u32) -> [f64; 3] {
        let v = 60.0 + 130.0 * f64::from((x * 7 + y * 13) % 32) / 31.0;
        [v, 0.9 * v + 10.0, 0.8 * v + 20.0]
    }

    /// 21 frames at gains 0.75..1.25; in the 9 brightest a dark subject covers columns
    /// 20..40.
    fn frames() -> Vec<RgbImage> {
        let gains: Vec<f64> = (0..21).map(|k| 0.75 + 0.5 * f64::from(k) / 20.0).collect();
        gains
            .iter()
            .enumerate()
            .map(|(k, &g)| {
                RgbImage::from_fn(W, H, |x, y| {
                    let covered = k >= 12 && (20..40).contains(&x);
                    let v = if covered { [40.0; 3] } else { scene(x, y) };
                    Rgb(v.map(|c| (c * g).round().min(255.0) as u8))
                })
            })
            .collect()
    }

    /// Largest difference from the scene over the covered columns, grey levels.
    fn worst_under_the_subject(image: &RgbImage, exposure: f64) -> f64 {
        let mut worst: f64 = 0.0;
        for (x, y, p) in image.enumerate_pixels() {
            if (20..40).contains(&x) {
                let s = scene(x, y);
                for c in 0..3 {
                    worst = worst.max((f64::from(p[c]) - s[c] * exposure).abs());
                }
            }
        }
        worst
    }

    #[test]
    fn frames_at_different_exposures_give_the_scene_at_one() {
        let frames = frames();
        let refs: Vec<&RgbImage> = frames.iter().collect();
        // The plain median under the subject falls among the darker frames' values.
        let plain = temporal_median_rgb(&refs).expect("median");
        assert!(
            worst_under_the_subject(&plain, 1.0) > 20.0,
            "{}",
            worst_under_the_subject(&plain, 1.0)
        );
        // Brought to one exposure first (the plain median's, gain 1 where nothing covers
        // the scene), the median is the scene.
        let matched = exposure_matched_median_rgb(&refs).expect("median");
        let worst = worst_under_the_subject(&matched, 1.0);
        assert!(worst <= 2.0, "{worst}");
    }

    #[test]
    fn a_steady_exposure_gives_the_plain_median() {
        // Five frames at gain 1, the subject in two of them.
        let steady: Vec<RgbImage> = (0..5)
            .map(|k| {
                RgbImage::from_fn(W, H, |x, y| {
                    let covered = k < 2 && (20..40).contains(&x);
                    let v = if covered { [40.0; 3] } else { scene(x, y) };
                    Rgb(v.map(|c| c.round() as u8))
                })
            })
            .collect();
        let refs: Vec<&RgbImage> = steady.iter().collect();
        assert_eq!(
            exposure_matched_median_rgb(&refs).expect("median"),
            temporal_median_rgb(&refs).expect("median")
        );
    }

    #[test]
    fn the_gain_line_is_measured_under_a_subject() {
        let frames = frames();
        let (a, b) = gain_across(&frames[18], &frames[10]);
        // Frame 18 at 1.2 against frame 10 at 1.0, the subject in frame 18 only.
        assert!(
            (a - 1.2).abs() < 0.01 && (b * f64::from(W)).abs() < 0.01,
            "{a} {b}"
        );
        assert!(is_unit_gain(gain_across(&frames[10], &frames[10]), W));
    }
}
