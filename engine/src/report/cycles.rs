//! Gait-cycle normalisation and the clinical parameters computed from it.
//!
//! A cycle runs from a heel strike to the next heel strike of the same leg; for the
//! `ankle-foot` protocol, which sees the shank–foot complex during stance only, the phase
//! runs from heel strike to toe off. Each phase is time-normalised to
//! [`NORMALISED_POINTS`] (101) points, 0 … 100 %, by [`time_normalise`] (linear
//! interpolation, gaps never bridged).

use crate::compare::metrics::{time_normalise, NORMALISED_POINTS};
use crate::io::results::FrameAngles;
use crate::io::session::Events;

use super::normative::NormCurve;

/// Which phase a curve is normalised over.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Phase {
    /// Heel strike to the next heel strike (0–100 % of the gait cycle).
    Cycle,
    /// Heel strike to toe off (0–100 % of stance).
    Stance,
}

impl Phase {
    /// The axis label ("% gait cycle" or "% stance").
    pub const fn axis_label(self) -> &'static str {
        match self {
            Self::Cycle => "% gait cycle",
            Self::Stance => "% stance",
        }
    }
}

/// One phase of one angle, time-normalised.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalisedCycle {
    /// Frame of the heel strike that starts the phase.
    pub start_frame: usize,
    /// Frame that ends it (next heel strike, or toe off for [`Phase::Stance`]).
    pub end_frame: usize,
    /// Toe off, percent of the phase (100 for [`Phase::Stance`]); `None` when no toe off
    /// was marked inside the cycle.
    pub toe_off_percent: Option<f64>,
    /// [`NORMALISED_POINTS`] values, degrees; `None` where the curve has a gap.
    pub values_deg: Vec<Option<f64>>,
}

/// The phases the events bound: `(heel strike, end, toe off)` frames; for
/// [`Phase::Stance`] the end is the first toe off after the heel strike and before the next
/// heel strike, for [`Phase::Cycle`] the next heel strike.
pub fn event_phases(events: &Events, phase: Phase) -> Vec<(usize, usize, Option<usize>)> {
    let mut strikes = events.heel_strike.clone();
    strikes.sort_unstable();
    strikes.dedup();
    let mut toe_offs = events.toe_off.clone();
    toe_offs.sort_unstable();
    let mut out = Vec::new();
    for (i, &hs) in strikes.iter().enumerate() {
        let next = strikes.get(i + 1).copied();
        let to = toe_offs
            .iter()
            .copied()
            .find(|&t| t > hs && next.is_none_or(|n| t < n));
        match phase {
            Phase::Cycle => {
                if let Some(next) = next {
                    out.push((hs, next, to));
                }
            }
            Phase::Stance => {
                if let Some(to) = to {
                    out.push((hs, to, Some(to)));
                }
            }
        }
    }
    out
}

/// The column `angle_index` of `rows` as a dense curve indexed by `frame − first_frame`,
/// `None` for frames with no row or no value; returns `(first_frame, curve)`.
pub fn dense_curve(rows: &[FrameAngles], angle_index: usize) -> (usize, Vec<Option<f64>>) {
    let Some(first) = rows.iter().map(|r| r.frame).min() else {
        return (0, Vec::new());
    };
    let last = rows.iter().map(|r| r.frame).max().unwrap_or(first);
    let mut curve = vec![None; last - first + 1];
    for r in rows {
        curve[r.frame - first] = r
            .angles_deg
            .get(angle_index)
            .copied()
            .flatten()
            .filter(|v| v.is_finite());
    }
    (first, curve)
}

/// Every phase of column `angle_index` of `rows` that the events bound, time-normalised to
/// [`NORMALISED_POINTS`] points; phases outside the rows are skipped.
pub fn normalise_cycles(
    rows: &[FrameAngles],
    angle_index: usize,
    events: &Events,
    phase: Phase,
) -> Vec<NormalisedCycle> {
    let (first, curve) = dense_curve(rows, angle_index);
    event_phases(events, phase)
        .into_iter()
        .filter_map(|(start, end, to)| {
            let (s, e) = (start.checked_sub(first)?, end.checked_sub(first)?);
            let values_deg = time_normalise(&curve, s as f64, e as f64).ok()?;
            let toe_off_percent = match phase {
                Phase::Stance => Some(100.0),
                Phase::Cycle => to.map(|t| 100.0 * (t - start) as f64 / (end - start) as f64),
            };
            Some(NormalisedCycle {
                start_frame: start,
                end_frame: end,
                toe_off_percent,
                values_deg,
            })
        })
        .collect()
}

/// The value of a normalised curve at `percent` (0 … 100), interpolated between points.
pub fn value_at_percent(curve: &[Option<f64>], percent: f64) -> Option<f64> {
    let steps = curve.len().checked_sub(1)? as f64;
    let u = percent / 100.0 * steps;
    if !(0.0..=steps + 1e-9).contains(&u) {
        return None;
    }
    crate::compare::metrics::sample_gapped(curve, u)
}

/// The clinical values of one normalised curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleValues {
    /// Value at initial contact (0 %), degrees.
    pub initial_contact_deg: Option<f64>,
    /// Value at toe off, degrees.
    pub toe_off_deg: Option<f64>,
    /// Maximum, degrees.
    pub max_deg: f64,
    /// Where the maximum is, percent of the phase.
    pub max_at_percent: f64,
    /// Minimum, degrees.
    pub min_deg: f64,
    /// Where the minimum is, percent of the phase.
    pub min_at_percent: f64,
    /// Range of motion, max − min, degrees.
    pub rom_deg: f64,
    /// Maximum during stance (0 % to toe off), degrees; `None` without a toe off.
    pub stance_max_deg: Option<f64>,
    /// Minimum during stance, degrees.
    pub stance_min_deg: Option<f64>,
    /// Maximum during swing (toe off to 100 %), degrees; `None` without a toe off or when
    /// the phase is stance only.
    pub swing_max_deg: Option<f64>,
    /// Minimum during swing, degrees.
    pub swing_min_deg: Option<f64>,
}

/// Maximum and minimum of the points of `curve` whose percentage is in `range`.
fn extremes(
    curve: &[Option<f64>],
    range: std::ops::RangeInclusive<f64>,
) -> (Option<f64>, Option<f64>) {
    let steps = curve.len().saturating_sub(1).max(1) as f64;
    let inside = curve
        .iter()
        .enumerate()
        .filter(|(k, _)| range.contains(&(100.0 * *k as f64 / steps)))
        .filter_map(|(_, v)| *v);
    inside.fold((None, None), |(max, min): (Option<f64>, Option<f64>), v| {
        (
            Some(max.map_or(v, |m| m.max(v))),
            Some(min.map_or(v, |m| m.min(v))),
        )
    })
}

/// Peaks, range of motion and the values at initial contact and toe off of a normalised
/// curve; `None` when it has no value at all.
pub fn cycle_values(curve: &[Option<f64>], toe_off_percent: Option<f64>) -> Option<CycleValues> {
    let steps = curve.len().checked_sub(1)?.max(1) as f64;
    let mut max: Option<(f64, usize)> = None;
    let mut min: Option<(f64, usize)> = None;
    for (k, v) in curve.iter().enumerate() {
        let Some(v) = *v else { continue };
        if max.is_none_or(|(m, _)| v > m) {
            max = Some((v, k));
        }
        if min.is_none_or(|(m, _)| v < m) {
            min = Some((v, k));
        }
    }
    let (max_deg, kmax) = max?;
    let (min_deg, kmin) = min?;
    // Toe off is included in both phases: it ends stance and starts swing.
    let to = toe_off_percent.filter(|p| p.is_finite() && (0.0..=100.0).contains(p));
    let (stance_max_deg, stance_min_deg) =
        to.map_or((None, None), |p| extremes(curve, 0.0..=p + 1e-9));
    let (swing_max_deg, swing_min_deg) = to
        .filter(|p| *p < 100.0)
        .map_or((None, None), |p| extremes(curve, p - 1e-9..=100.0));
    Some(CycleValues {
        stance_max_deg,
        stance_min_deg,
        swing_max_deg,
        swing_min_deg,
        initial_contact_deg: curve.first().copied().flatten(),
        toe_off_deg: toe_off_percent.and_then(|p| value_at_percent(curve, p)),
        max_deg,
        max_at_percent: 100.0 * kmax as f64 / steps,
        min_deg,
        min_at_percent: 100.0 * kmin as f64 / steps,
        rom_deg: max_deg - min_deg,
    })
}

/// Mean, sample standard deviation and count of some values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanSd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for a single value.
    pub sd: f64,
    /// Number of values.
    pub n: usize,
}

impl MeanSd {
    /// Of the finite values; `None` when there are none.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return None;
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Self { mean, sd, n })
    }
}

/// Point-by-point mean ± SD of normalised curves (`None` where no curve has a value).
pub fn mean_curve(curves: &[&[Option<f64>]]) -> Vec<Option<MeanSd>> {
    (0..NORMALISED_POINTS)
        .map(|k| MeanSd::of(curves.iter().filter_map(|c| c.get(k).copied().flatten())))
        .collect()
}

/// The Gait Variable Score adapted to one sagittal curve: the RMS difference, degrees,
/// between a normalised curve and the normative mean, over the curve's points that have a
/// value (the normative curve interpolated at each point's percentage). `None` when fewer
/// than half the points have a value.
///
/// Baker et al. 2009 define the GVS over 51 points of nine kinematic variables; this is the
/// same formula on the sagittal angles this program measures only.
pub fn gait_variable_score(curve: &[Option<f64>], norm: &NormCurve) -> Option<f64> {
    let steps = curve.len().checked_sub(1)?.max(1) as f64;
    let diffs: Vec<f64> = curve
        .iter()
        .enumerate()
        .filter_map(|(k, v)| {
            let (m, _) = norm.at(100.0 * k as f64 / steps)?;
            Some((*v)? - m)
        })
        .collect();
    if diffs.len() * 2 < curve.len() {
        return None;
    }
    Some((diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt())
}

/// The Gait Profile Score adapted to the sagittal curves: RMS of the variable scores.
pub fn gait_profile_score(variable_scores: &[f64]) -> Option<f64> {
    (!variable_scores.is_empty()).then(|| {
        (variable_scores.iter().map(|g| g * g).sum::<f64>() / variable_scores.len() as f64).sqrt()
    })
}

/// Time–distance parameters of one stride.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stride {
    /// Heel strike to the next heel strike, seconds.
    pub stride_time_s: f64,
    /// Heel strike to toe off over the stride time, percent; `None` without a toe off.
    pub stance_percent: Option<f64>,
    /// Stride length, metres; `None` without a scale or a tracked point on the leg.
    pub stride_length_m: Option<f64>,
}

impl Stride {
    /// Cadence in steps per minute, assuming equal left and right steps (two steps per
    /// stride; only one leg's events are known).
    pub fn cadence_steps_per_min(&self) -> f64 {
        120.0 / self.stride_time_s
    }

    /// Walking speed, metres per second, when the stride length is known.
    pub fn speed_m_per_s(&self) -> Option<f64> {
        self.stride_length_m.map(|l| l / self.stride_time_s)
    }
}

/// The strides the events bound. `time_s(frame)` gives a frame's time; `x_px(frame)` the
/// forward position, in image pixels, of a point on the leg in focus (distal shank or
/// foot), used with `mm_per_px` for the stride length: at successive heel strikes of the
/// same leg the limb is in the same posture, so the point has moved by one stride.
pub fn strides(
    events: &Events,
    time_s: &dyn Fn(usize) -> Option<f64>,
    x_px: &dyn Fn(usize) -> Option<f64>,
    mm_per_px: Option<f64>,
) -> Vec<Stride> {
    event_phases(events, Phase::Cycle)
        .into_iter()
        .filter_map(|(hs, next, to)| {
            let (t0, t1) = (time_s(hs)?, time_s(next)?);
            let stride_time_s = t1 - t0;
            if !(stride_time_s.is_finite() && stride_time_s > 0.0) {
                return None;
            }
            let stance_percent = to
                .and_then(time_s)
                .map(|tt| 100.0 * (tt - t0) / stride_time_s);
            let stride_length_m = match (mm_per_px, x_px(hs), x_px(next)) {
                (Some(scale), Some(a), Some(b)) if scale > 0.0 => {
                    Some((b - a).abs() * scale / 1000.0)
                }
                _ => None,
            };
            Some(Stride {
                stride_time_s,
                stance_percent,
                stride_length_m,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;
    use crate::report::normative::{Normative, SpeedClass};

    fn rows_from(
        f: impl Fn(usize) -> Option<f64>,
        frames: std::ops::Range<usize>,
    ) -> Vec<FrameAngles> {
        frames
            .map(|frame| FrameAngles {
                frame,
                time_s: frame as f64 / 60.0,
                angles_deg: vec![f(frame)],
                quality: 1.0,
            })
            .collect()
    }

    fn events(hs: &[usize], to: &[usize]) -> Events {
        Events {
            heel_strike: hs.to_vec(),
            toe_off: to.to_vec(),
            extra: Default::default(),
        }
    }

    #[test]
    fn a_sine_cycle_normalises_to_the_sine_over_101_points() {
        // Heel strikes at frames 10 and 70 (60 frames per cycle); the angle is
        // 10 + 20 sin(2π (frame − 10) / 60), so point k must be 10 + 20 sin(2π k / 100),
        // up to linear interpolation between frames: h²/8 · max|f''| = 20 (2π/60)² / 8 ≈ 0.027°.
        let rows = rows_from(
            |f| Some(10.0 + 20.0 * (2.0 * PI * (f as f64 - 10.0) / 60.0).sin()),
            0..100,
        );
        let cycles = normalise_cycles(&rows, 0, &events(&[10, 70], &[46]), Phase::Cycle);
        assert_eq!(cycles.len(), 1);
        let c = &cycles[0];
        assert_eq!((c.start_frame, c.end_frame), (10, 70));
        assert_eq!(c.values_deg.len(), 101);
        assert!((c.toe_off_percent.expect("toe off") - 60.0).abs() < 1e-12);
        for (k, v) in c.values_deg.iter().enumerate() {
            let want = 10.0 + 20.0 * (2.0 * PI * k as f64 / 100.0).sin();
            assert!((v.expect("no gap") - want).abs() < 0.03, "k={k}");
        }
        // Stance: heel strike 10 → toe off 46.
        let stance = normalise_cycles(&rows, 0, &events(&[10, 70], &[46]), Phase::Stance);
        assert_eq!(stance.len(), 1);
        assert_eq!(stance[0].end_frame, 46);
        assert_eq!(stance[0].toe_off_percent, Some(100.0));
    }

    #[test]
    fn phases_outside_the_rows_or_without_toe_off_are_skipped() {
        let rows = rows_from(|f| Some(f as f64), 20..80);
        // The first cycle starts before the rows; the second is inside.
        let cycles = normalise_cycles(&rows, 0, &events(&[10, 30, 70], &[]), Phase::Cycle);
        assert_eq!(cycles.len(), 1);
        assert_eq!(cycles[0].toe_off_percent, None);
        assert!(normalise_cycles(&rows, 0, &events(&[30, 70], &[]), Phase::Stance).is_empty());
    }

    #[test]
    fn peaks_rom_and_event_values_of_a_sine() {
        // 10 + 20 sin(2π k/100): max 30 at 25 %, min −10 at 75 %, ROM 40, IC 10,
        // at toe off (60 %) 10 + 20 sin(1.2π) = −1.7557.
        let curve: Vec<Option<f64>> = (0..101)
            .map(|k| Some(10.0 + 20.0 * (2.0 * PI * k as f64 / 100.0).sin()))
            .collect();
        let v = cycle_values(&curve, Some(60.0)).expect("values");
        assert!((v.max_deg - 30.0).abs() < 1e-9);
        assert_eq!(v.max_at_percent, 25.0);
        assert!((v.min_deg + 10.0).abs() < 1e-9);
        assert_eq!(v.min_at_percent, 75.0);
        assert!((v.rom_deg - 40.0).abs() < 1e-9);
        assert!((v.initial_contact_deg.expect("IC") - 10.0).abs() < 1e-9);
        let to_want = 10.0 + 20.0 * (1.2 * PI).sin();
        assert!((v.toe_off_deg.expect("TO") - to_want).abs() < 1e-9);
        // Stance 0–60 %: max 30 (25 %), min at toe off; swing 60–100 %: min −10 (75 %),
        // max 10 (100 %).
        assert!((v.stance_max_deg.expect("stance") - 30.0).abs() < 1e-9);
        assert!((v.stance_min_deg.expect("stance") - to_want).abs() < 1e-9);
        assert!((v.swing_min_deg.expect("swing") + 10.0).abs() < 1e-9);
        assert!((v.swing_max_deg.expect("swing") - 10.0).abs() < 1e-9);
        let stance_only = cycle_values(&curve, Some(100.0)).expect("values");
        assert_eq!(stance_only.swing_max_deg, None);
        assert_eq!(
            cycle_values(&curve, None).expect("values").stance_max_deg,
            None
        );
        // Between points: 60.5 % is the mean of points 60 and 61.
        let half = value_at_percent(&curve, 60.5).expect("inside");
        let mid = (curve[60].expect("v") + curve[61].expect("v")) / 2.0;
        assert!((half - mid).abs() < 1e-12);
        assert_eq!(cycle_values(&[None, None], None), None);
    }

    #[test]
    fn mean_and_sd_of_known_values() {
        let m = MeanSd::of([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).expect("values");
        assert_eq!(m.mean, 5.0);
        // Sample SD: sqrt(32 / 7).
        assert!((m.sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(m.n, 8);
        let a = vec![Some(1.0); 101];
        let b = vec![Some(3.0); 101];
        let mc = mean_curve(&[&a, &b]);
        let p = mc[50].expect("both");
        assert_eq!(p.mean, 2.0);
        assert!((p.sd - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn profile_score_of_the_normative_mean_is_zero_and_of_an_offset_is_the_offset() {
        let norm = Normative::schwartz_2008().expect("embedded");
        let free = norm.class(SpeedClass::Free).expect("free");
        let mut scores = Vec::new();
        for curve in free.curves.values() {
            let at_101: Vec<Option<f64>> = (0..101)
                .map(|k| curve.at(k as f64).map(|(m, _)| m))
                .collect();
            let gvs = gait_variable_score(&at_101, curve).expect("defined");
            assert!(gvs.abs() < 1e-12, "{gvs}");
            let shifted: Vec<Option<f64>> = at_101.iter().map(|v| v.map(|x| x + 5.0)).collect();
            let g5 = gait_variable_score(&shifted, curve).expect("defined");
            assert!((g5 - 5.0).abs() < 1e-12);
            scores.push(g5);
        }
        assert!(gait_profile_score(&[0.0, 0.0, 0.0]).expect("defined").abs() < 1e-12);
        // RMS of 3, 4 and 12 over 3 variables: sqrt(169 / 3).
        let gps = gait_profile_score(&[3.0, 4.0, 12.0]).expect("defined");
        assert!((gps - (169.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((gait_profile_score(&scores).expect("defined") - 5.0).abs() < 1e-12);
        // Too many gaps: no score.
        let gappy: Vec<Option<f64>> = (0..101).map(|k| (k < 40).then_some(1.0)).collect();
        assert_eq!(
            gait_variable_score(&gappy, &free.curves[&crate::kinematics::Angle::KneeFlexion]),
            None
        );
    }

    #[test]
    fn stride_time_stance_cadence_length_and_speed() {
        // 60 fps; strikes at 10 and 70 (1 s), toe off at 46 (36 frames = 60 %).
        // The foot point moves from x = 100 px to 700 px; at 2 mm/px that is 1.2 m.
        let ev = events(&[10, 70], &[46]);
        let time = |f: usize| Some(f as f64 / 60.0);
        let x = |f: usize| Some(100.0 + 10.0 * (f as f64 - 10.0));
        let s = strides(&ev, &time, &x, Some(2.0));
        assert_eq!(s.len(), 1);
        assert!((s[0].stride_time_s - 1.0).abs() < 1e-12);
        assert!((s[0].stance_percent.expect("toe off") - 60.0).abs() < 1e-9);
        assert!((s[0].cadence_steps_per_min() - 120.0).abs() < 1e-9);
        assert!((s[0].stride_length_m.expect("scale") - 1.2).abs() < 1e-12);
        assert!((s[0].speed_m_per_s().expect("scale") - 1.2).abs() < 1e-12);
        let unscaled = strides(&ev, &time, &x, None);
        assert_eq!(unscaled[0].stride_length_m, None);
    }
}
