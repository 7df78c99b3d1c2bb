//! The spec's comparison statistics and `metrics.json`.
//!
//! Per trial and angle, over the frames both curves cover (`shared/spec/session-format.md`):
//! - `delta` = |mean(markerless) − mean(marker-based)|;
//! - `rmsd` = RMSD of the two curves after each has its own mean removed;
//! - `r` = Pearson correlation;
//! - `n` = frames compared;
//! - `sync_offset_s` = the alignment used.
//!
//! Across the trials of one subject, protocol and direction, each marker-based curve is
//! time-normalised to 101 points over the phase its events bound, and `rmsd_v_max` /
//! `delta_v_max` are the largest `rmsd` / `delta` between any two trials.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{mean, CompareError};

/// Points of a time-normalised curve (0 to 100 % in 1 % steps).
pub const NORMALISED_POINTS: usize = 101;

/// The statistics of one angle of one trial, as written to `metrics.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AngleMetrics {
    /// |mean(markerless) − mean(marker-based)|, degrees.
    #[serde(rename = "delta")]
    pub delta_deg: f64,
    /// RMSD after each curve's own mean is removed, degrees.
    #[serde(rename = "rmsd")]
    pub rmsd_deg: f64,
    /// Pearson correlation; `None` when a curve is constant.
    pub r: Option<f64>,
    /// Frames compared (both curves have a value).
    pub n: usize,
    /// Marker-based time at video time 0, seconds.
    pub sync_offset_s: f64,
}

/// The paired values of the frames both curves cover.
fn paired(a: &[Option<f64>], b: &[Option<f64>]) -> Result<(Vec<f64>, Vec<f64>), CompareError> {
    if a.len() != b.len() {
        return Err(CompareError::LengthMismatch {
            a: a.len(),
            b: b.len(),
        });
    }
    Ok(a.iter()
        .zip(b)
        .filter_map(|(x, y)| Some(((*x)?, (*y)?)))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .unzip())
}

/// `delta`, `rmsd` (means removed), `r` and `n` of two curves sampled at the same frames.
///
/// # Errors
/// [`CompareError::LengthMismatch`]; [`CompareError::TooFewFrames`] below 2 common frames.
pub fn compare_curves(
    markerless: &[Option<f64>],
    marker_based: &[Option<f64>],
    sync_offset_s: f64,
) -> Result<AngleMetrics, CompareError> {
    let (x, y) = paired(markerless, marker_based)?;
    let n = x.len();
    if n < 2 {
        return Err(CompareError::TooFewFrames { n, needed: 2 });
    }
    let (mx, my) = (mean(&x).unwrap_or(0.0), mean(&y).unwrap_or(0.0));
    let (mut sxx, mut syy, mut sxy, mut sdd) = (0.0, 0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(&y) {
        let (da, db) = (a - mx, b - my);
        sxx += da * da;
        syy += db * db;
        sxy += da * db;
        sdd += (da - db) * (da - db);
    }
    let r = (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt());
    Ok(AngleMetrics {
        delta_deg: (mx - my).abs(),
        rmsd_deg: (sdd / n as f64).sqrt(),
        r,
        n,
        sync_offset_s,
    })
}

/// Pearson correlation of the frames both curves cover, `None` with fewer than 2 or when a
/// curve is constant there.
pub fn pearson_r(a: &[Option<f64>], b: &[Option<f64>]) -> Option<f64> {
    compare_curves(a, b, 0.0).ok()?.r
}

/// The curve time-normalised to [`NORMALISED_POINTS`] points between sample positions
/// `start` and `end` (events, possibly fractional), by linear interpolation without
/// bridging gaps.
///
/// # Errors
/// [`CompareError::BadPhase`] unless `0 ≤ start < end ≤ len − 1`.
pub fn time_normalise(
    curve: &[Option<f64>],
    start: f64,
    end: f64,
) -> Result<Vec<Option<f64>>, CompareError> {
    let last = curve.len().saturating_sub(1) as f64;
    if !(start.is_finite() && end.is_finite() && 0.0 <= start && start < end && end <= last) {
        return Err(CompareError::BadPhase { start, end });
    }
    let steps = (NORMALISED_POINTS - 1) as f64;
    Ok((0..NORMALISED_POINTS)
        .map(|k| sample_gapped(curve, start + (end - start) * k as f64 / steps))
        .collect())
}

/// The curve's value at the fractional sample index `u`, linearly interpolated between its
/// two neighbours; `None` when either neighbour is a gap or `u` is past the end.
/// `u` must not be negative.
pub fn sample_gapped(curve: &[Option<f64>], u: f64) -> Option<f64> {
    let i = (u.floor() as usize).min(curve.len().checked_sub(1)?);
    let frac = u - i as f64;
    let a = curve[i]?;
    if frac <= 1e-9 {
        return Some(a);
    }
    let b = (*curve.get(i + 1)?)?;
    Some(a + (b - a) * frac)
}

/// Each phase (`(start, end)` frames, e.g. from [`super::events::phases`]) of `curve`
/// time-normalised to [`NORMALISED_POINTS`] points; phases outside the curve are skipped.
pub fn normalised_phases(
    curve: &[Option<f64>],
    phases: &[(usize, usize)],
) -> Vec<Vec<Option<f64>>> {
    phases
        .iter()
        .filter_map(|&(start, end)| time_normalise(curve, start as f64, end as f64).ok())
        .collect()
}

/// Intra-subject variability of time-normalised curves (`rmsd_v_max`, `delta_v_max`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variability {
    /// Largest `rmsd` (means removed) between any two trials, degrees.
    #[serde(rename = "rmsd_v_max")]
    pub rmsd_v_max_deg: f64,
    /// Largest `delta` between any two trials, degrees.
    #[serde(rename = "delta_v_max")]
    pub delta_v_max_deg: f64,
    /// Number of trials compared.
    pub trials: usize,
}

/// `rmsd_v_max` and `delta_v_max` over every pair of time-normalised curves.
///
/// # Errors
/// [`CompareError::TooFewFrames`] with fewer than 2 curves or a pair sharing < 2 points.
pub fn variability(curves: &[Vec<Option<f64>>]) -> Result<Variability, CompareError> {
    if curves.len() < 2 {
        return Err(CompareError::TooFewFrames {
            n: curves.len(),
            needed: 2,
        });
    }
    let (mut rmsd_max, mut delta_max) = (0.0f64, 0.0f64);
    for (i, a) in curves.iter().enumerate() {
        for b in &curves[i + 1..] {
            let m = compare_curves(a, b, 0.0)?;
            rmsd_max = rmsd_max.max(m.rmsd_deg);
            delta_max = delta_max.max(m.delta_deg);
        }
    }
    Ok(Variability {
        rmsd_v_max_deg: rmsd_max,
        delta_v_max_deg: delta_max,
        trials: curves.len(),
    })
}

/// How the two systems were aligned in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SyncMethod {
    /// The session's `reference.sync.mb_time_at_frame0_s`.
    Session,
    /// Maximum cross-correlation of the two curves ([`super::sync`]).
    CrossCorrelation,
    /// Matching gait events of the two systems.
    Events,
}

/// The filter applied to both systems, stated in the outputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FilterInfo {
    /// Always `butterworth-zero-lag`.
    pub kind: &'static str,
    /// Order of each pass.
    pub order: u8,
    /// Passes (forwards and backwards).
    pub passes: u8,
    /// Cutoff of each pass, Hz.
    pub cutoff_hz: f64,
}

impl FilterInfo {
    /// The description of [`super::filter`] with this cutoff.
    pub fn butterworth(cutoff_hz: f64) -> Self {
        Self {
            kind: "butterworth-zero-lag",
            order: 2,
            passes: 2,
            cutoff_hz,
        }
    }
}

/// The content of `DIR/<trial>/metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrialMetrics {
    /// Always `sagitta-metrics`.
    pub format: &'static str,
    /// Format version, 1.
    pub version: u32,
    /// Trial name.
    pub trial: String,
    /// How the marker-based curve was aligned.
    pub sync_method: SyncMethod,
    /// The filter, when one was applied to both systems.
    pub filter: Option<FilterInfo>,
    /// Per angle column (`knee_flexion_deg` …), the statistics.
    pub angles: BTreeMap<String, AngleMetrics>,
    /// Per angle column, the intra-subject variability when several trials were compared.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub variability: BTreeMap<String, Variability>,
}

impl TrialMetrics {
    /// An empty record for `trial`.
    pub fn new(trial: &str, sync_method: SyncMethod, filter: Option<FilterInfo>) -> Self {
        Self {
            format: "sagitta-metrics",
            version: 1,
            trial: trial.to_string(),
            sync_method,
            filter,
            angles: BTreeMap::new(),
            variability: BTreeMap::new(),
        }
    }

    /// Pretty JSON text.
    pub fn to_json(&self) -> String {
        // Serialising plain structs, maps and finite or `None` numbers cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

/// Range (max − min) of the present values, 0 when none.
pub(crate) fn range_of(values: &[Option<f64>]) -> f64 {
    let (lo, hi) = values
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} != {b} (±{tol})");
    }

    #[test]
    fn hand_computed_small_example() {
        // x = [1, 2, 3, 4], y = [2, 2, 5, 5]: means 2.5 and 3.5 → delta 1.
        // Centred: x' = [−1.5, −0.5, 0.5, 1.5], y' = [−1.5, −1.5, 1.5, 1.5];
        // x' − y' = [0, 1, −1, 0] → rmsd = sqrt(2 / 4) = 0.7071068.
        // Sxy = 2.25 + 0.75 + 0.75 + 2.25 = 6, Sxx = 5, Syy = 9 → r = 6 / sqrt(45) = 0.8944272.
        let x = [Some(1.0), Some(2.0), Some(3.0), Some(4.0), None];
        let y = [Some(2.0), Some(2.0), Some(5.0), Some(5.0), Some(9.0)];
        let m = compare_curves(&x, &y, 0.1).expect("enough frames");
        assert_eq!(m.n, 4);
        close(m.delta_deg, 1.0, 1e-12);
        close(m.rmsd_deg, 0.5f64.sqrt(), 1e-12);
        close(m.r.expect("defined"), 6.0 / 45f64.sqrt(), 1e-12);
        assert_eq!(m.sync_offset_s, 0.1);
    }

    #[test]
    fn sine_against_shifted_offset_noisy_sine() {
        // a(t) = 20 sin(ωt); b(t) = 20 sin(ωt − φ) + 5 + e(t), over whole periods.
        // Means: 0 and 5 (+ mean(e) ≈ 0) → delta ≈ 5.
        // After mean removal, a − b = 20 (sin ωt − sin(ωt − φ)) − e, whose RMS is
        // sqrt(2·20²·(1 − cos φ)/2 + σ²) = sqrt(400 (1 − cos φ) + σ²).
        // r = 200 cos φ / sqrt(200 · (200 + σ²)).
        let phi = 10f64.to_radians();
        let n = 1000;
        let sigma = 1.0;
        // Deterministic noise: a sum of incommensurate sines with RMS 1.
        let noise = |i: usize| {
            let t = i as f64;
            (t * 1.618).sin() + (t * 2.9).sin()
        };
        let a: Vec<Option<f64>> = (0..n)
            .map(|i| Some(20.0 * (2.0 * std::f64::consts::PI * i as f64 / 100.0).sin()))
            .collect();
        let b: Vec<Option<f64>> = (0..n)
            .map(|i| {
                let w = 2.0 * std::f64::consts::PI * i as f64 / 100.0;
                Some(20.0 * (w - phi).sin() + 5.0 + noise(i))
            })
            .collect();
        let m = compare_curves(&a, &b, 0.0).expect("enough frames");
        let rmsd_want = (400.0 * (1.0 - phi.cos()) + sigma * sigma).sqrt();
        let r_want = 200.0 * phi.cos() / (200.0 * (200.0 + sigma * sigma)).sqrt();
        close(m.delta_deg, 5.0, 0.01);
        close(m.rmsd_deg, rmsd_want, 0.03);
        close(m.r.expect("defined"), r_want, 0.002);
        assert_eq!(m.n, n);
    }

    #[test]
    fn constant_curve_has_no_r() {
        let a = [Some(1.0), Some(1.0), Some(1.0)];
        let b = [Some(1.0), Some(2.0), Some(3.0)];
        let m = compare_curves(&a, &b, 0.0).expect("enough frames");
        assert_eq!(m.r, None);
        close(m.delta_deg, 1.0, 1e-12);
    }

    #[test]
    fn time_normalisation_of_a_ramp() {
        // value = index; normalising 10..60 gives 10 + 0.5 k.
        let curve: Vec<Option<f64>> = (0..100).map(|i| Some(i as f64)).collect();
        let norm = time_normalise(&curve, 10.0, 60.0).expect("valid phase");
        assert_eq!(norm.len(), 101);
        for (k, v) in norm.iter().enumerate() {
            close(v.expect("inside"), 10.0 + 0.5 * k as f64, 1e-9);
        }
        assert!(time_normalise(&curve, 60.0, 10.0).is_err());
        assert!(time_normalise(&curve, 0.0, 100.0).is_err());
    }

    #[test]
    fn phases_are_normalised_and_bad_ones_skipped() {
        let curve: Vec<Option<f64>> = (0..300).map(|i| Some(i as f64)).collect();
        let cycles = normalised_phases(&curve, &[(0, 100), (100, 200), (250, 400)]);
        assert_eq!(cycles.len(), 2);
        close(cycles[1][50].expect("inside"), 150.0, 1e-9);
    }

    #[test]
    fn variability_is_the_largest_pairwise_index() {
        let base: Vec<Option<f64>> = (0..101).map(|k| Some((k as f64 / 10.0).sin())).collect();
        let plus2: Vec<Option<f64>> = base.iter().map(|v| v.map(|x| x + 2.0)).collect();
        let scaled: Vec<Option<f64>> = base.iter().map(|v| v.map(|x| 2.0 * x)).collect();
        let v = variability(&[base.clone(), plus2, scaled.clone()]).expect("3 trials");
        // delta: base↔plus2 = 2 and scaled↔plus2 ≈ 2 + mean(base) …; rmsd: base↔scaled.
        let m = compare_curves(&base, &scaled, 0.0).expect("ok");
        close(v.rmsd_v_max_deg, m.rmsd_deg, 1e-12);
        assert!(v.delta_v_max_deg >= 2.0 - 1e-12);
        assert_eq!(v.trials, 3);
    }

    #[test]
    fn metrics_json_uses_the_spec_names() {
        let mut t = TrialMetrics::new(
            "walk01",
            SyncMethod::CrossCorrelation,
            Some(FilterInfo::butterworth(6.0)),
        );
        t.angles.insert(
            "knee_flexion_deg".into(),
            AngleMetrics {
                delta_deg: 1.0,
                rmsd_deg: 2.0,
                r: Some(0.9),
                n: 10,
                sync_offset_s: 0.35,
            },
        );
        let v: serde_json::Value = serde_json::from_str(&t.to_json()).expect("valid JSON");
        let k = &v["angles"]["knee_flexion_deg"];
        assert_eq!(k["delta"], 1.0);
        assert_eq!(k["rmsd"], 2.0);
        assert_eq!(k["r"], 0.9);
        assert_eq!(k["n"], 10);
        assert_eq!(k["sync_offset_s"], 0.35);
        assert_eq!(v["sync_method"], "cross-correlation");
        assert_eq!(v["filter"]["cutoff_hz"], 6.0);
    }
}
