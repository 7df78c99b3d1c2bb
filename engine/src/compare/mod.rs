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

pub mod events;
pub mod filter;
pub mod marker_angles;
pub mod metrics;
pub mod resample;
pub mod sync;

use std::path::PathBuf;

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

/// Mean of the values, `None` when empty.
pub(crate) fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}
