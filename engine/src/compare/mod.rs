//! Comparison of markerless curves with a marker-based reference (issue 6).
//!
//! The pipeline, as `shared/spec/session-format.md` ("metrics.json") defines it:
//! 1. optionally filter both curves the same way ([`filter`]: zero-lag Butterworth);
//! 2. align the marker-based curve in time with the video ([`sync`]: the session's offset, or
//!    the lag that maximises the cross-correlation), reported as `sync_offset_s`;
//! 3. resample it at the video's frame times ([`resample`]), gaps left empty;
//! 4. compute `delta`, `rmsd`, `r`, `n` over the frames both cover ([`metrics`]), and across
//!    trials the time-normalised `rmsd_v_max` and `delta_v_max`.
//!
//! [`marker_angles`] computes the marker-based sagittal angles from a C3D file (or reads the
//! file's own model angles); [`events`] takes gait events from the file's `EVENT` group.
//! [`trial_metrics`] puts it together for one trial and across trials (`metrics.json`,
//! `reference_angles.csv`, `metrics_summary.json`).

pub mod events;
pub mod filter;
pub mod foot_events;
pub mod marker_angles;
pub mod metrics;
pub mod resample;
pub mod sync;
pub mod trial_metrics;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use filter::{filtfilt_gaps, ButterworthParams};
use metrics::{compare_curves, AngleMetrics, SyncMethod};
use resample::{frame_times_s, resample_at};
use sync::{auto_sync, SyncParams};

/// Everything that can go wrong comparing curves.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A rate is zero, negative or not a number.
    #[error("invalid sampling rate {rate_hz} Hz")]
    BadRate {
        /// The rate given.
        rate_hz: f64,
    },
    /// The filter cutoff is not below the Nyquist frequency.
    #[error("filter cutoff {cutoff_hz} Hz must be positive and below half the rate {rate_hz} Hz")]
    BadCutoff {
        /// The cutoff asked for.
        cutoff_hz: f64,
        /// The sampling rate.
        rate_hz: f64,
    },
    /// Too few frames are covered by both curves to compute the statistic.
    #[error("only {n} frames are covered by both curves; at least {needed} are needed")]
    TooFewFrames {
        /// Frames both curves cover.
        n: usize,
        /// Frames needed.
        needed: usize,
    },
    /// The two curves to compare have different lengths.
    #[error("curves have different lengths ({a} and {b} frames)")]
    LengthMismatch {
        /// Length of the first curve.
        a: usize,
        /// Length of the second curve.
        b: usize,
    },
    /// Event bounds for time normalisation are unusable.
    #[error("phase bounds {start} to {end} are not an increasing range inside the curve")]
    BadPhase {
        /// Start, in samples.
        start: f64,
        /// End, in samples.
        end: f64,
    },
    /// Marker-based angles could not be computed from a C3D file.
    #[error("{reason}: {path}")]
    MarkerAngles {
        /// What is missing or wrong.
        reason: String,
        /// The C3D file.
        path: PathBuf,
    },
    /// A trial's reference file is missing, malformed or of an unknown kind.
    #[error("reference: {reason}: {path}")]
    Reference {
        /// What is wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// A results file could not be read or written.
    #[error("cannot {action} {path}: {source}")]
    Io {
        /// `read` or `write`.
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The C3D file could not be read.
    #[error(transparent)]
    C3d(#[from] crate::io::c3d::C3dError),
}

/// A curve sampled at a constant rate, `None` where it has no value (a gap).
#[derive(Clone, Debug, PartialEq)]
pub struct SampledCurve {
    /// Samples per second.
    pub rate_hz: f64,
    /// Time of sample 0, seconds, on the curve's own clock.
    pub start_time_s: f64,
    /// The samples (degrees for angle curves).
    pub values: Vec<Option<f64>>,
}

impl SampledCurve {
    /// Time in seconds of sample `index`.
    pub fn time_s(&self, index: usize) -> f64 {
        self.start_time_s + index as f64 / self.rate_hz
    }
}

/// How to align the marker-based curve with the video.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Alignment {
    /// A known offset: the marker-based time at video frame 0 (`mb_time_at_frame0_s`).
    Known {
        /// Offset, seconds.
        mb_time_at_frame0_s: f64,
    },
    /// Found by [`sync::auto_sync`].
    Automatic(SyncParams),
}

/// Options of [`compare_angle`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompareParams {
    /// Alignment in time. Default: automatic with [`SyncParams::default`].
    pub alignment: Alignment,
    /// Zero-lag filter applied the same way to both curves, each at its own rate.
    /// Default: none.
    pub filter: Option<ButterworthParams>,
}

impl Default for CompareParams {
    fn default() -> Self {
        Self {
            alignment: Alignment::Automatic(SyncParams::default()),
            filter: None,
        }
    }
}

/// The result of [`compare_angle`]: the statistics and the curves they were computed on.
#[derive(Clone, Debug, PartialEq)]
pub struct AngleComparison {
    /// `delta`, `rmsd`, `r`, `n`, `sync_offset_s`.
    pub metrics: AngleMetrics,
    /// How the offset was obtained.
    pub sync_method: SyncMethod,
    /// The markerless curve as compared (filtered when asked), one value per video frame.
    pub markerless: Vec<Option<f64>>,
    /// The marker-based curve aligned and resampled at the video frames (for overlays).
    pub marker_based: Vec<Option<f64>>,
}

/// The whole comparison of one angle of one trial: filter both curves (optional), align the
/// marker-based one (known offset or automatic), resample it at the video frame times
/// `frame / fps`, and compute the spec's statistics over the frames both cover.
///
/// # Errors
/// Filter, synchronisation and statistics errors ([`CompareError`]).
pub fn compare_angle(
    markerless: &[Option<f64>],
    fps: f64,
    reference: &SampledCurve,
    params: CompareParams,
) -> Result<AngleComparison, CompareError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(CompareError::BadRate { rate_hz: fps });
    }
    let (markerless, reference) = match params.filter {
        Some(f) => (
            filtfilt_gaps(markerless, fps, f)?,
            SampledCurve {
                values: filtfilt_gaps(&reference.values, reference.rate_hz, f)?,
                ..reference.clone()
            },
        ),
        None => (markerless.to_vec(), reference.clone()),
    };
    let (offset_s, sync_method) = match params.alignment {
        Alignment::Known {
            mb_time_at_frame0_s,
        } => (mb_time_at_frame0_s, SyncMethod::Session),
        Alignment::Automatic(p) => (
            auto_sync(&markerless, fps, &reference, p)?.sync_offset_s,
            SyncMethod::CrossCorrelation,
        ),
    };
    let marker_based = resample_at(&reference, &frame_times_s(markerless.len(), fps), offset_s);
    let metrics = compare_curves(&markerless, &marker_based, offset_s)?;
    Ok(AngleComparison {
        metrics,
        sync_method,
        markerless,
        marker_based,
    })
}

/// Mean of the values, `None` when empty.
pub(crate) fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compare_angle_recovers_offset_and_statistics() {
        // Marker-based knee curve at 100 Hz; the "markerless" one at 30 fps, seen from
        // 0.8 s, 3° higher, plus a ±0.5° alternating error.
        let knee = |t: f64| {
            let w = 2.0 * std::f64::consts::PI / 1.05;
            32.0 + 27.0 * (w * t).sin() + 7.0 * (2.0 * w * t + 0.5).sin() + 4.0 * (0.7 * t).sin()
        };
        let reference = SampledCurve {
            rate_hz: 100.0,
            start_time_s: 0.0,
            values: (0..500).map(|i| Some(knee(i as f64 / 100.0))).collect(),
        };
        let markerless: Vec<Option<f64>> = (0..90)
            .map(|k| {
                let e = if k % 2 == 0 { 0.5 } else { -0.5 };
                Some(knee(k as f64 / 30.0 + 0.8) + 3.0 + e)
            })
            .collect();
        let auto = compare_angle(&markerless, 30.0, &reference, CompareParams::default())
            .expect("compared");
        assert!((auto.metrics.sync_offset_s - 0.8).abs() < 2e-3);
        assert_eq!(auto.sync_method, SyncMethod::CrossCorrelation);
        let known = compare_angle(
            &markerless,
            30.0,
            &reference,
            CompareParams {
                alignment: Alignment::Known {
                    mb_time_at_frame0_s: 0.8,
                },
                filter: None,
            },
        )
        .expect("compared");
        // delta = 3 (the ±0.5 error averages to 0 over 90 frames), rmsd = 0.5, both up to
        // the linear interpolation of the 100 Hz curve (h²/8 · |f''| ≈ 0.02°).
        assert!(
            (known.metrics.delta_deg - 3.0).abs() < 0.02,
            "{}",
            known.metrics.delta_deg
        );
        assert!(
            (known.metrics.rmsd_deg - 0.5).abs() < 0.02,
            "{}",
            known.metrics.rmsd_deg
        );
        assert_eq!(known.metrics.n, 90);
        assert_eq!(known.sync_method, SyncMethod::Session);
    }
}
