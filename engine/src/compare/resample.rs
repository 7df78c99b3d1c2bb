//! Linear resampling of a marker-based curve at the video's frame times.
//!
//! A value is interpolated only between two neighbouring samples that both exist: a time
//! that falls next to a gap, or outside the curve, gives `None`. Gaps are never bridged.

use super::SampledCurve;

/// Tolerance, in samples, for a time that falls on a sample. A reference CSV's `time_s`
/// written to 6 decimals is up to 5e-7 s off the sample's time (3e-5 samples at 60 Hz): with
/// a tolerance of 1e-9 the first and last video frames, 13/60 s against 0.216667, fell
/// outside the curve and were not compared.
const ON_SAMPLE_TOLERANCE: f64 = 1e-3;

/// The curve's value at time `time_s` on its own clock, by linear interpolation between the
/// two neighbouring samples; `None` outside the curve or next to a gap.
pub fn value_at(curve: &SampledCurve, time_s: f64) -> Option<f64> {
    let u = (time_s - curve.start_time_s) * curve.rate_hz;
    if !u.is_finite() || curve.values.is_empty() {
        return None;
    }
    let last = (curve.values.len() - 1) as f64;
    if u < -ON_SAMPLE_TOLERANCE || u > last + ON_SAMPLE_TOLERANCE {
        return None;
    }
    let nearest = u.round();
    if (u - nearest).abs() <= ON_SAMPLE_TOLERANCE {
        return *curve.values.get(nearest as usize)?;
    }
    let i = u.floor() as usize;
    let frac = u - i as f64;
    let a = (*curve.values.get(i)?)?;
    let b = (*curve.values.get(i + 1)?)?;
    Some(a + (b - a) * frac)
}

/// The curve resampled at `times_s`: for each time, `mb_time = time + offset_s` on the
/// curve's clock (`offset_s` is `sync_offset_s`, the marker-based time at video time 0).
pub fn resample_at(curve: &SampledCurve, times_s: &[f64], offset_s: f64) -> Vec<Option<f64>> {
    times_s
        .iter()
        .map(|&t| value_at(curve, t + offset_s))
        .collect()
}

/// Video frame times `frame / fps` for frames `0..frame_count`.
pub fn frame_times_s(frame_count: usize, fps: f64) -> Vec<f64> {
    (0..frame_count).map(|f| f as f64 / fps).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(values: Vec<Option<f64>>) -> SampledCurve {
        SampledCurve {
            rate_hz: 100.0,
            start_time_s: 0.0,
            values,
        }
    }

    #[test]
    fn interpolates_linearly_between_samples() {
        let c = curve(vec![Some(0.0), Some(10.0), Some(30.0)]);
        assert_eq!(value_at(&c, 0.0), Some(0.0));
        assert!((value_at(&c, 0.005).expect("inside") - 5.0).abs() < 1e-9);
        assert!((value_at(&c, 0.0175).expect("inside") - 25.0).abs() < 1e-9);
        assert_eq!(value_at(&c, 0.02), Some(30.0));
        assert_eq!(value_at(&c, 0.0201), None);
        assert_eq!(value_at(&c, -0.001), None);
    }

    #[test]
    fn a_frame_on_a_rounded_first_or_last_time_is_on_the_curve() {
        // 60 Hz from frame 13 to 62, times written to 6 decimals.
        let c = SampledCurve {
            rate_hz: 49.0 / (1.033333 - 0.216667),
            start_time_s: 0.216667,
            values: (13..=62).map(|f| Some(f64::from(f))).collect(),
        };
        assert_eq!(value_at(&c, 13.0 / 60.0), Some(13.0));
        assert_eq!(value_at(&c, 62.0 / 60.0), Some(62.0));
        assert_eq!(value_at(&c, 12.0 / 60.0), None);
        assert_eq!(value_at(&c, 63.0 / 60.0), None);
    }

    #[test]
    fn never_bridges_a_gap() {
        let c = curve(vec![Some(0.0), None, Some(30.0), Some(40.0)]);
        assert_eq!(value_at(&c, 0.005), None);
        assert_eq!(value_at(&c, 0.01), None);
        assert_eq!(value_at(&c, 0.015), None);
        assert!((value_at(&c, 0.025).expect("after the gap") - 35.0).abs() < 1e-9);
    }

    #[test]
    fn resamples_a_100_hz_ramp_at_30_fps_with_an_offset() {
        // value = time in ms on the marker clock.
        let c = curve((0..300).map(|i| Some(i as f64 * 10.0)).collect());
        let times = frame_times_s(10, 30.0);
        let out = resample_at(&c, &times, 0.25);
        for (k, v) in out.iter().enumerate() {
            let want = (k as f64 / 30.0 + 0.25) * 1000.0;
            assert!((v.expect("inside") - want).abs() < 1e-6);
        }
    }
}
