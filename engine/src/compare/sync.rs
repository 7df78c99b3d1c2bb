//! Automatic time alignment of a marker-based curve with a markerless one.
//!
//! The offset `sync_offset_s` is the marker-based time at video time 0 (the session's
//! `mb_time_at_frame0_s`): the markerless value of video frame `k` is compared with the
//! marker-based curve at `k / fps + sync_offset_s`.
//!
//! The offset maximises the Pearson correlation of the two curves over the frames both
//! cover (correlation rather than a raw product, so that the systems' different offsets and
//! gains do not matter), searched over a bounded lag:
//! 1. a grid with the finer of the two sampling periods over `[center − max, center + max]`;
//! 2. a parabola through the best grid point and its neighbours (sub-frame resolution);
//! 3. a golden-section search within one grid step of that, to about 10 µs.

use serde::{Deserialize, Serialize};

use super::metrics::pearson_r;
use super::resample::resample_at;
use super::{CompareError, SampledCurve};

/// Settings of the automatic alignment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SyncParams {
    /// Centre of the searched offsets, seconds. Default 0.
    pub center_s: f64,
    /// Largest distance from the centre searched, seconds. Default 2 s (about two strides).
    pub max_lag_s: f64,
    /// Fewest frames both curves must cover for an offset to count. Default 20.
    pub min_overlap_frames: usize,
}

impl Default for SyncParams {
    fn default() -> Self {
        Self {
            center_s: 0.0,
            max_lag_s: 2.0,
            min_overlap_frames: 20,
        }
    }
}

/// The alignment found.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SyncResult {
    /// Marker-based time at video time 0, seconds.
    pub sync_offset_s: f64,
    /// Pearson correlation at that offset.
    pub r: f64,
    /// Frames both curves cover at that offset.
    pub overlap_frames: usize,
}

/// Correlation at one offset, `None` when the overlap is too small or a curve is flat.
fn score(
    markerless: &[Option<f64>],
    frame_times_s: &[f64],
    reference: &SampledCurve,
    offset_s: f64,
    min_overlap: usize,
) -> Option<(f64, usize)> {
    let resampled = resample_at(reference, frame_times_s, offset_s);
    let overlap = markerless
        .iter()
        .zip(&resampled)
        .filter(|(a, b)| a.is_some() && b.is_some())
        .count();
    if overlap < min_overlap.max(3) {
        return None;
    }
    Some((pearson_r(markerless, &resampled)?, overlap))
}

/// Finds `sync_offset_s` maximising the correlation of `markerless` (sampled at `fps`, frame
/// 0 at video time 0) with `reference`.
///
/// # Errors
/// [`CompareError::BadRate`] for a bad `fps`; [`CompareError::TooFewFrames`] when no offset
/// in range has the minimum overlap.
pub fn auto_sync(
    markerless: &[Option<f64>],
    fps: f64,
    reference: &SampledCurve,
    params: SyncParams,
) -> Result<SyncResult, CompareError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(CompareError::BadRate { rate_hz: fps });
    }
    if !(reference.rate_hz.is_finite() && reference.rate_hz > 0.0) {
        return Err(CompareError::BadRate {
            rate_hz: reference.rate_hz,
        });
    }
    let times: Vec<f64> = (0..markerless.len()).map(|k| k as f64 / fps).collect();
    let min_overlap = params.min_overlap_frames;
    let step = (1.0 / fps).min(1.0 / reference.rate_hz);
    let max_lag = params.max_lag_s.abs();
    let steps = (max_lag / step).ceil() as i64;
    let eval = |offset: f64| score(markerless, &times, reference, offset, min_overlap);

    let mut best: Option<(i64, f64)> = None;
    let mut grid = Vec::with_capacity((2 * steps + 1).max(0) as usize);
    for k in -steps..=steps {
        let r = eval(params.center_s + k as f64 * step).map(|(r, _)| r);
        grid.push(r);
        if let Some(r) = r {
            if best.is_none_or(|(_, b)| r > b) {
                best = Some((k, r));
            }
        }
    }
    let Some((k_best, _)) = best else {
        return Err(CompareError::TooFewFrames {
            n: 0,
            needed: min_overlap,
        });
    };
    let at = |k: i64| grid.get((k + steps) as usize).copied().flatten();
    let mut offset = params.center_s + k_best as f64 * step;
    // Parabolic refinement through the neighbours.
    if let (Some(rm), Some(r0), Some(rp)) = (at(k_best - 1), at(k_best), at(k_best + 1)) {
        let denom = rm - 2.0 * r0 + rp;
        if denom < 0.0 {
            let delta = (0.5 * (rm - rp) / denom).clamp(-1.0, 1.0);
            offset += delta * step;
        }
    }
    // Golden-section polish within one step of the parabola's vertex.
    let (mut lo, mut hi) = (offset - step, offset + step);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let value = |o: f64| eval(o).map_or(f64::NEG_INFINITY, |(r, _)| r);
    let (mut c, mut d) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fc, mut fd) = (value(c), value(d));
    while hi - lo > 1e-5 {
        if fc > fd {
            hi = d;
            d = c;
            fd = fc;
            c = hi - g * (hi - lo);
            fc = value(c);
        } else {
            lo = c;
            c = d;
            fc = fd;
            d = lo + g * (hi - lo);
            fd = value(d);
        }
    }
    let polished = 0.5 * (lo + hi);
    let candidates = [polished, offset, params.center_s + k_best as f64 * step];
    let mut best_result: Option<SyncResult> = None;
    for o in candidates {
        if let Some((r, overlap)) = eval(o) {
            if best_result.is_none_or(|b| r > b.r) {
                best_result = Some(SyncResult {
                    sync_offset_s: o,
                    r,
                    overlap_frames: overlap,
                });
            }
        }
    }
    best_result.ok_or(CompareError::TooFewFrames {
        n: 0,
        needed: min_overlap,
    })
}

/// The offset from matched events: the mean of `mb_time − video_time` over pairs of events
/// of the same kind, each video event paired with the nearest marker-based one within
/// `max_lag_s` of `center_s` (the thesis's event-matching alignment).
///
/// Returns `None` when no pair matches.
pub fn sync_from_events(
    video_event_times_s: &[f64],
    mb_event_times_s: &[f64],
    center_s: f64,
    max_lag_s: f64,
) -> Option<f64> {
    let mut diffs = Vec::new();
    for &v in video_event_times_s {
        let nearest = mb_event_times_s
            .iter()
            .map(|&m| m - v)
            .filter(|d| (d - center_s).abs() <= max_lag_s)
            .min_by(|a, b| (a - center_s).abs().total_cmp(&(b - center_s).abs()));
        if let Some(d) = nearest {
            diffs.push(d);
        }
    }
    super::mean(&diffs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gait-like knee curve: two harmonics of a 1.1 s stride plus a slow drift, so that
    /// no two stretches are identical.
    fn knee(t: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI / 1.1;
        30.0 + 25.0 * (w * t).sin() + 8.0 * (2.0 * w * t + 0.7).sin() + 6.0 * (0.9 * t).sin()
    }

    #[test]
    fn realigns_a_known_offset_within_a_millisecond() {
        // Marker-based at 100 Hz for 6 s; video at 30 fps for 3 s starting 1.2345 s into the
        // marker-based recording, with an offset and gain difference.
        let reference = SampledCurve {
            rate_hz: 100.0,
            start_time_s: 0.0,
            values: (0..600).map(|i| Some(knee(i as f64 / 100.0))).collect(),
        };
        let true_offset = 1.2345;
        let markerless: Vec<Option<f64>> = (0..90)
            .map(|k| Some(0.9 * knee(k as f64 / 30.0 + true_offset) - 4.0))
            .collect();
        let params = SyncParams {
            center_s: 1.0,
            max_lag_s: 1.0,
            ..SyncParams::default()
        };
        let found = auto_sync(&markerless, 30.0, &reference, params).expect("aligned");
        assert!(
            (found.sync_offset_s - true_offset).abs() < 1e-3,
            "{} vs {true_offset}",
            found.sync_offset_s
        );
        assert!(found.r > 0.9999);
    }

    #[test]
    fn copes_with_gaps_in_both_curves() {
        let reference = SampledCurve {
            rate_hz: 200.0,
            start_time_s: 0.0,
            values: (0..1200)
                .map(|i| (!(300..340).contains(&i)).then(|| knee(i as f64 / 200.0)))
                .collect(),
        };
        let true_offset = 0.4567;
        let markerless: Vec<Option<f64>> = (0..150)
            .map(|k| (k % 17 != 0).then(|| knee(k as f64 / 50.0 + true_offset)))
            .collect();
        let found =
            auto_sync(&markerless, 50.0, &reference, SyncParams::default()).expect("aligned");
        assert!((found.sync_offset_s - true_offset).abs() < 1e-3);
    }

    #[test]
    fn no_overlap_is_an_error() {
        let reference = SampledCurve {
            rate_hz: 100.0,
            start_time_s: 100.0,
            values: vec![Some(1.0); 10],
        };
        let markerless = vec![Some(1.0); 10];
        assert!(auto_sync(&markerless, 30.0, &reference, SyncParams::default()).is_err());
    }

    #[test]
    fn event_matching_offset() {
        let video = [0.5, 1.6, 2.7];
        let mb = [0.1, 2.85, 3.95, 5.05];
        let o = sync_from_events(&video, &mb, 2.3, 0.5).expect("matched");
        assert!((o - 2.35).abs() < 1e-12);
    }
}
