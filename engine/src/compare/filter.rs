//! Zero-lag Butterworth low-pass filter: 2nd order, run forwards then backwards.
//!
//! Each pass is the bilinear-transform (pre-warped) 2nd-order Butterworth low-pass
//! `H(z) = b0 (1 + 2 z⁻¹ + z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`; the two passes cancel the phase,
//! so the combined gain is `|H(f)|² = 1 / (1 + (tan(π f / fs) / tan(π fc / fs))⁴)`, which is
//! 0.5 (−6 dB) at the cutoff `fc`. The cutoff is the one of each pass, as in most gait
//! software; no cutoff correction for the second pass is applied.
//!
//! The ends are padded with an odd reflection (`2 x₀ − x[k]`) and each pass starts from the
//! filter's steady state for the first padded sample, so a constant passes unchanged and
//! the ends do not ring. Gaps (`None`) are never filtered across: each run of samples
//! between gaps is filtered on its own, and gaps stay gaps.

use serde::{Deserialize, Serialize};

use super::CompareError;

/// Settings of the zero-lag Butterworth filter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ButterworthParams {
    /// Cutoff of each pass, Hz. Default 6 Hz (issue 6), common for gait kinematics.
    pub cutoff_hz: f64,
}

impl Default for ButterworthParams {
    fn default() -> Self {
        Self { cutoff_hz: 6.0 }
    }
}

/// Coefficients of one 2nd-order section, normalised so `a0 = 1`.
#[derive(Clone, Copy, Debug)]
struct Biquad {
    b: [f64; 3],
    a1: f64,
    a2: f64,
}

impl Biquad {
    fn lowpass(cutoff_hz: f64, rate_hz: f64) -> Self {
        let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
        let k2 = k * k;
        let sqrt2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + sqrt2 * k + k2);
        let b0 = k2 * norm;
        Self {
            b: [b0, 2.0 * b0, b0],
            a1: 2.0 * (k2 - 1.0) * norm,
            a2: (1.0 - sqrt2 * k + k2) * norm,
        }
    }

    /// One causal pass (direct form II transposed), starting in the steady state for `x[0]`.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else {
            return;
        };
        let [b0, b1, b2] = self.b;
        // Steady state for a constant input x0 (DC gain 1).
        let mut z2 = (b2 - self.a2) * x0;
        let mut z1 = (b1 - self.a1) * x0 + z2;
        for v in x.iter_mut() {
            let input = *v;
            let y = b0 * input + z1;
            z1 = b1 * input - self.a1 * y + z2;
            z2 = b2 * input - self.a2 * y;
            *v = y;
        }
    }
}

/// Checks a cutoff against a rate.
fn check(params: ButterworthParams, rate_hz: f64) -> Result<(), CompareError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(CompareError::BadRate { rate_hz });
    }
    let c = params.cutoff_hz;
    if !(c.is_finite() && c > 0.0 && c < rate_hz / 2.0) {
        return Err(CompareError::BadCutoff {
            cutoff_hz: c,
            rate_hz,
        });
    }
    Ok(())
}

/// Filters a gap-free signal forwards and backwards (zero phase lag).
///
/// # Errors
/// [`CompareError::BadRate`] or [`CompareError::BadCutoff`] when the cutoff is not in
/// (0, rate / 2).
pub fn filtfilt(
    samples: &[f64],
    rate_hz: f64,
    params: ButterworthParams,
) -> Result<Vec<f64>, CompareError> {
    check(params, rate_hz)?;
    Ok(filtfilt_checked(
        samples,
        Biquad::lowpass(params.cutoff_hz, rate_hz),
        rate_hz / params.cutoff_hz,
    ))
}

fn filtfilt_checked(samples: &[f64], section: Biquad, samples_per_cycle: f64) -> Vec<f64> {
    let n = samples.len();
    if n < 2 {
        return samples.to_vec();
    }
    // Pad with about one cutoff period (at least 6 samples, at most n − 1).
    let pad = (samples_per_cycle.ceil() as usize).max(6).min(n - 1);
    let (first, last) = (samples[0], samples[n - 1]);
    let mut x = Vec::with_capacity(n + 2 * pad);
    x.extend((1..=pad).rev().map(|k| 2.0 * first - samples[k]));
    x.extend_from_slice(samples);
    x.extend((1..=pad).map(|k| 2.0 * last - samples[n - 1 - k]));
    section.run(&mut x);
    x.reverse();
    section.run(&mut x);
    x.reverse();
    x[pad..pad + n].to_vec()
}

/// Filters a signal with gaps: each run between gaps is filtered on its own; gaps stay `None`.
///
/// # Errors
/// As [`filtfilt`].
pub fn filtfilt_gaps(
    samples: &[Option<f64>],
    rate_hz: f64,
    params: ButterworthParams,
) -> Result<Vec<Option<f64>>, CompareError> {
    check(params, rate_hz)?;
    let section = Biquad::lowpass(params.cutoff_hz, rate_hz);
    let mut out = vec![None; samples.len()];
    let mut i = 0;
    while i < samples.len() {
        if samples[i].is_none() {
            i += 1;
            continue;
        }
        let start = i;
        let mut run = Vec::new();
        while let Some(Some(v)) = samples.get(i) {
            run.push(*v);
            i += 1;
        }
        let filtered = filtfilt_checked(&run, section, rate_hz / params.cutoff_hz);
        for (k, v) in filtered.into_iter().enumerate() {
            out[start + k] = Some(v);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(freq_hz: f64, rate_hz: f64, n: usize, amplitude: f64) -> Vec<f64> {
        (0..n)
            .map(|i| amplitude * (2.0 * std::f64::consts::PI * freq_hz * i as f64 / rate_hz).sin())
            .collect()
    }

    /// Peak amplitude over the middle half (away from the ends).
    fn middle_peak(x: &[f64]) -> f64 {
        let n = x.len();
        x[n / 4..3 * n / 4]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
    }

    #[test]
    fn passes_a_constant_unchanged() {
        let x = vec![12.5; 50];
        let y = filtfilt(&x, 100.0, ButterworthParams::default()).expect("valid");
        for v in y {
            assert!((v - 12.5).abs() < 1e-9, "{v}");
        }
    }

    #[test]
    fn attenuates_20_hz_by_the_squared_butterworth_gain() {
        // fs = 200 Hz, fc = 6 Hz, f = 20 Hz:
        // tan(π·0.1) / tan(π·0.03) = 0.3249197 / 0.0945278 = 3.437306;
        // gain = 1 / (1 + 3.437306⁴) = 1 / 140.594 = 0.0071127.
        let x = sine(20.0, 200.0, 2000, 10.0);
        let y = filtfilt(&x, 200.0, ButterworthParams::default()).expect("valid");
        // Peak ratio: both peaks are sampled at the same phases (sin 72°, 10 samples a cycle).
        let gain = middle_peak(&y) / middle_peak(&x);
        assert!((gain - 0.0071127).abs() < 5e-5, "gain {gain}");
    }

    #[test]
    fn gain_at_the_cutoff_is_one_half() {
        let x = sine(6.0, 100.0, 3000, 1.0);
        let y = filtfilt(&x, 100.0, ButterworthParams::default()).expect("valid");
        assert!((middle_peak(&y) / middle_peak(&x) - 0.5).abs() < 2e-3);
    }

    #[test]
    fn has_zero_phase_lag() {
        // A 1 Hz sine at 100 Hz: the output must peak where the input does.
        let x = sine(1.0, 100.0, 1000, 1.0);
        let y = filtfilt(&x, 100.0, ButterworthParams::default()).expect("valid");
        let argmax = |v: &[f64]| {
            (300..400)
                .max_by(|&a, &b| v[a].total_cmp(&v[b]))
                .expect("non-empty")
        };
        assert_eq!(argmax(&x), argmax(&y));
        // And the low-frequency amplitude is kept (gain at 1 Hz ≈ 1 − 1e-3).
        assert!((y[325] - x[325]).abs() < 2e-3);
    }

    #[test]
    fn gaps_stay_gaps_and_runs_are_filtered_alone() {
        let mut x: Vec<Option<f64>> = (0..40).map(|_| Some(3.0)).collect();
        x[10] = None;
        x[20] = None;
        for v in x.iter_mut().skip(21) {
            *v = Some(-1.0);
        }
        let y = filtfilt_gaps(&x, 100.0, ButterworthParams::default()).expect("valid");
        assert_eq!(y[10], None);
        assert_eq!(y[20], None);
        // The constant runs each side of the gap at 20 do not bleed into each other.
        assert!((y[19].expect("kept") - 3.0).abs() < 1e-9);
        assert!((y[21].expect("kept") + 1.0).abs() < 1e-9);
    }

    #[test]
    fn refuses_a_cutoff_above_nyquist() {
        let err = filtfilt(&[1.0, 2.0], 10.0, ButterworthParams { cutoff_hz: 6.0 });
        assert!(matches!(err, Err(CompareError::BadCutoff { .. })));
    }
}
