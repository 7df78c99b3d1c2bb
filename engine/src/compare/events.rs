//! Gait events from a C3D file's `EVENT` group.
//!
//! Two conventions are read (`shared/data/PROVENANCE.md`, "Events"):
//! - Vicon / Qualisys: labels `Foot Strike` / `Foot Off` with contexts `Left` / `Right`
//!   (any case);
//! - Motion Analysis and others: labels `LHS`, `RHS`, `LTO`, `RTO` (context empty or
//!   ignored); the label may also sit in the context field.
//!
//! Events at exactly 0.0 s are deleted-event placeholders and are ignored, and so are events
//! outside the stored frames.
//!
//! [`zeni_events`] finds the events from the markers themselves (Zeni, Richards & Higginson
//! 2008, "Two simple methods for determining gait events during treadmill and overground
//! walking using kinematic data", Gait & Posture 27:710–714): heel strike where the heel is
//! furthest ahead of the pelvis along progression, toe off where the toe is furthest behind.
//! Zeni's heel strike tends to come early; [`HeelStrikeMethod::HeelAcceleration`] moves each
//! one to the peak upward acceleration of the heel in the 0.2 s after it, the impact that
//! stops the falling heel (Hreljac & Marshall 2000, "Algorithms to determine event timing
//! during normal walking using kinematic data", J Biomech 33:783–786).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::filter::{filtfilt_gaps, ButterworthParams};
use super::marker_angles::{detect_sagittal_frame, MarkerMap};
use super::CompareError;
use crate::io::c3d::{C3dEvent, C3dFile};

pub use crate::io::session::Side;

/// Kind of gait event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// Initial contact (foot strike, heel strike).
    HeelStrike,
    /// Foot off (toe off).
    ToeOff,
}

/// One gait event in the stored frames of a C3D file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitEvent {
    /// The leg.
    pub side: Side,
    /// Heel strike or toe off.
    pub kind: EventKind,
    /// Time from the first stored frame, seconds.
    pub time_s: f64,
    /// Stored frame index (`round(time × rate) − first_frame`).
    pub frame: usize,
}

/// Heel strikes and toe offs of one leg, as stored-frame indices, sorted.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LegEvents {
    /// Frames of heel strike.
    pub heel_strike: Vec<usize>,
    /// Frames of toe off.
    pub toe_off: Vec<usize>,
}

/// Side and kind of a C3D event, if it is a gait event.
pub fn classify(event: &C3dEvent) -> Option<(Side, EventKind)> {
    let label = event.label.trim().to_ascii_lowercase();
    let context = event.context.trim().to_ascii_lowercase();
    let kind = match label.as_str() {
        "foot strike" | "heel strike" | "foot contact" | "initial contact" => {
            Some(EventKind::HeelStrike)
        }
        "foot off" | "toe off" => Some(EventKind::ToeOff),
        _ => None,
    };
    if let Some(kind) = kind {
        return Some((Side::parse(&context)?, kind));
    }
    // Compact labels, in the label or (some exports) the context.
    for text in [label.as_str(), context.as_str()] {
        let found = match text {
            "lhs" | "lfs" | "lic" => Some((Side::Left, EventKind::HeelStrike)),
            "rhs" | "rfs" | "ric" => Some((Side::Right, EventKind::HeelStrike)),
            "lto" | "lfo" => Some((Side::Left, EventKind::ToeOff)),
            "rto" | "rfo" => Some((Side::Right, EventKind::ToeOff)),
            _ => None,
        };
        if found.is_some() {
            return found;
        }
    }
    None
}

/// Every gait event of the file inside its stored frames, sorted by time; 0.0 s placeholders
/// are dropped.
pub fn gait_events(c3d: &C3dFile) -> Vec<GaitEvent> {
    let mut out: Vec<GaitEvent> = c3d
        .events
        .iter()
        .filter(|e| e.time_s != 0.0 && e.time_s.is_finite())
        .filter_map(|e| {
            let (side, kind) = classify(e)?;
            let frame = usize::try_from(e.frame_index).ok()?;
            (frame < c3d.frame_count).then_some(GaitEvent {
                side,
                kind,
                time_s: frame as f64 / c3d.point_rate_hz,
                frame,
            })
        })
        .collect();
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    out
}

/// The heel strikes and toe offs of `side`.
pub fn leg_events(c3d: &C3dFile, side: Side) -> LegEvents {
    let mut leg = LegEvents::default();
    for e in gait_events(c3d).into_iter().filter(|e| e.side == side) {
        match e.kind {
            EventKind::HeelStrike => leg.heel_strike.push(e.frame),
            EventKind::ToeOff => leg.toe_off.push(e.frame),
        }
    }
    leg
}

/// Phases for time normalisation: `(start, end)` frames of each complete cycle (heel strike
/// to the next heel strike), or of each stance (heel strike to the first toe off before the
/// next heel strike) when `stance` is true.
pub fn phases(leg: &LegEvents, stance: bool) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for pair in leg.heel_strike.windows(2) {
        let (hs, next) = (pair[0], pair[1]);
        if stance {
            if let Some(&to) = leg.toe_off.iter().find(|&&t| t > hs && t < next) {
                out.push((hs, to));
            }
        } else {
            out.push((hs, next));
        }
    }
    out
}

/// How [`marker_events`] places heel strikes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeelStrikeMethod {
    /// Zeni et al. 2008: heel furthest ahead of the pelvis.
    #[default]
    Zeni,
    /// Zeni's estimate moved to the peak upward acceleration of the heel within
    /// [`ZeniParams::acceleration_search_s`] after it (Hreljac & Marshall 2000).
    HeelAcceleration,
}

/// Settings of [`zeni_events`] and [`marker_events`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ZeniParams {
    /// Shortest time between two events of one kind and leg, seconds. Default 0.5 s (a
    /// stride lasts about 1 s in adults, 0.8 s in children).
    pub min_interval_s: f64,
    /// Heel-strike method of [`marker_events`]. Default [`HeelStrikeMethod::Zeni`].
    pub heel_strike: HeelStrikeMethod,
    /// Window after Zeni's heel strike searched for the acceleration peak, seconds.
    /// Default 0.2 s.
    pub acceleration_search_s: f64,
    /// Low-pass cutoff applied to the heel height before differentiating, Hz. Default 10 Hz.
    pub acceleration_cutoff_hz: f64,
}

impl Default for ZeniParams {
    fn default() -> Self {
        Self {
            min_interval_s: 0.5,
            heel_strike: HeelStrikeMethod::Zeni,
            acceleration_search_s: 0.2,
            acceleration_cutoff_hz: 10.0,
        }
    }
}

/// Moves each heel strike to the frame of largest upward heel acceleration (second
/// difference of `heel_up`) within `search` frames after it; strikes without a full
/// neighbourhood of samples are kept as they are.
pub fn refine_by_heel_acceleration(
    heel_strikes: &[usize],
    heel_up: &[Option<f64>],
    search: usize,
) -> Vec<usize> {
    heel_strikes
        .iter()
        .map(|&p| {
            let end = (p + search).min(heel_up.len().saturating_sub(1));
            let mut best: Option<(usize, f64)> = None;
            for i in p.max(1)..end {
                if let (Some(a), Some(b), Some(c)) = (heel_up[i - 1], heel_up[i], heel_up[i + 1]) {
                    let acceleration = a - 2.0 * b + c;
                    if best.is_none_or(|(_, v)| acceleration > v) {
                        best = Some((i, acceleration));
                    }
                }
            }
            best.map_or(p, |(i, _)| i)
        })
        .collect()
}

/// Indices of local maxima of `x`: the largest value within `half_window` samples each side,
/// with every sample of that window present (no peak next to a gap or an end).
fn local_maxima(x: &[Option<f64>], half_window: usize) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    let n = x.len();
    for i in half_window..n.saturating_sub(half_window) {
        let Some(v) = x[i] else { continue };
        let window = &x[i - half_window..=i + half_window];
        let is_max = window.iter().enumerate().all(|(k, w)| match w {
            // Ties: only the first of equal samples counts.
            Some(w) => *w < v || (*w == v && k >= half_window),
            None => false,
        });
        if is_max && out.last().is_none_or(|&l| i - l > half_window) {
            out.push(i);
        }
    }
    out
}

/// Heel strikes and toe offs from forward positions (along progression) of the heel, the
/// toe and the pelvis centre, one value per frame: heel strike at maxima of
/// `heel − pelvis`, toe off at minima of `toe − pelvis` (Zeni et al. 2008).
pub fn zeni_events(
    heel_forward: &[Option<f64>],
    toe_forward: &[Option<f64>],
    pelvis_forward: &[Option<f64>],
    rate_hz: f64,
    params: ZeniParams,
) -> LegEvents {
    let half_window = ((params.min_interval_s * rate_hz / 2.0).round() as usize).max(1);
    let relative = |a: &[Option<f64>], sign: f64| -> Vec<Option<f64>> {
        a.iter()
            .zip(pelvis_forward)
            .map(|(a, p)| Some(sign * ((*a)? - (*p)?)))
            .collect()
    };
    LegEvents {
        heel_strike: local_maxima(&relative(heel_forward, 1.0), half_window),
        toe_off: local_maxima(&relative(toe_forward, -1.0), half_window),
    }
}

/// [`zeni_events`] on a C3D file's markers for `side`: heel `CA`, toe `TOE`, pelvis centre
/// the mean of the mapped `ASIS` and `PSIS` of that side (either alone when the other is
/// missing), along the progression axis detected from the data; heel strikes then refined
/// as `params.heel_strike` says.
///
/// # Errors
/// [`CompareError::MarkerAngles`] when the heel, toe or pelvis is not mapped, or the
/// progression axis cannot be found; filter errors for a bad acceleration cutoff.
pub fn marker_events(
    c3d: &C3dFile,
    path: &Path,
    map: &MarkerMap,
    params: ZeniParams,
) -> Result<LegEvents, CompareError> {
    let fail = |what: &str| CompareError::MarkerAngles {
        reason: format!("{what} is not mapped to a point of the file"),
        path: path.to_path_buf(),
    };
    let frame = detect_sagittal_frame(c3d, map, path)?;
    let forward = |name: &str| {
        map.resolve(c3d, name).map(|(i, _)| {
            c3d.trajectory(i)
                .into_iter()
                .map(|p| p.map(|p| frame.forward.component(p)))
                .collect::<Vec<_>>()
        })
    };
    let heel = forward("CA").ok_or_else(|| fail("the heel (CA)"))?;
    let toe = forward("TOE").ok_or_else(|| fail("the toe (TOE)"))?;
    let pelvis = match (forward("ASIS"), forward("PSIS")) {
        (Some(a), Some(p)) => a
            .iter()
            .zip(&p)
            .map(|(a, p)| match (a, p) {
                (Some(a), Some(p)) => Some(0.5 * (a + p)),
                _ => None,
            })
            .collect(),
        (Some(one), None) | (None, Some(one)) => one,
        (None, None) => return Err(fail("the pelvis (ASIS or PSIS)")),
    };
    let mut events = zeni_events(&heel, &toe, &pelvis, c3d.point_rate_hz, params);
    if params.heel_strike == HeelStrikeMethod::HeelAcceleration {
        let (i, _) = map
            .resolve(c3d, "CA")
            .ok_or_else(|| fail("the heel (CA)"))?;
        let up: Vec<Option<f64>> = c3d
            .trajectory(i)
            .into_iter()
            .map(|p| p.map(|p| frame.up.component(p)))
            .collect();
        let cutoff = ButterworthParams {
            cutoff_hz: params.acceleration_cutoff_hz,
        };
        let up = filtfilt_gaps(&up, c3d.point_rate_hz, cutoff)?;
        let search = (params.acceleration_search_s * c3d.point_rate_hz).round() as usize;
        events.heel_strike = refine_by_heel_acceleration(&events.heel_strike, &up, search);
    }
    Ok(events)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeni_finds_the_extremes_of_a_synthetic_stride() {
        // 100 Hz, stride 1 s: heel − pelvis = 300 cos(2π(t − 0.1)) peaks at 0.1, 1.1, 2.1 s;
        // toe − pelvis = 300 cos(2π(t − 0.7)) is lowest at 0.2, 1.2, 2.2 s.
        let n = 250;
        let t = |i: usize| i as f64 / 100.0;
        let pelvis: Vec<Option<f64>> = (0..n).map(|i| Some(1400.0 * t(i))).collect();
        let heel: Vec<Option<f64>> = (0..n)
            .map(|i| {
                let w = 2.0 * std::f64::consts::PI * (t(i) - 0.1);
                Some(1400.0 * t(i) + 300.0 * w.cos())
            })
            .collect();
        let toe: Vec<Option<f64>> = (0..n)
            .map(|i| {
                let w = 2.0 * std::f64::consts::PI * (t(i) - 0.7);
                Some(1400.0 * t(i) + 300.0 * w.cos())
            })
            .collect();
        let ev = zeni_events(&heel, &toe, &pelvis, 100.0, ZeniParams::default());
        // 0.1 and 0.2 s lie within the first half window (0.25 s): not detected.
        assert_eq!(ev.heel_strike, [110, 210]);
        assert_eq!(ev.toe_off, [120, 220]);
    }

    #[test]
    fn acceleration_refinement_finds_the_impact() {
        // Heel falls at constant speed, then stops dead at frame 30: the largest upward
        // acceleration (second difference) is at frame 30.
        let up: Vec<Option<f64>> = (0..60)
            .map(|i| Some(if i < 30 { 100.0 - 3.0 * i as f64 } else { 10.0 }))
            .collect();
        assert_eq!(refine_by_heel_acceleration(&[22], &up, 20), [30]);
        // No full neighbourhood: kept.
        assert_eq!(refine_by_heel_acceleration(&[59], &up, 20), [59]);
    }

    #[test]
    fn no_event_next_to_a_gap() {
        let mut x: Vec<Option<f64>> = (0..100)
            .map(|i| Some(-((i as f64 - 50.0).powi(2))))
            .collect();
        assert_eq!(local_maxima(&x, 10), [50]);
        x[45] = None;
        assert!(local_maxima(&x, 10).is_empty());
    }

    fn ev(label: &str, context: &str) -> C3dEvent {
        C3dEvent {
            label: label.into(),
            context: context.into(),
            time_s: 1.0,
            frame_index: 100,
        }
    }

    #[test]
    fn classifies_both_conventions() {
        assert_eq!(
            classify(&ev("Foot Strike", "Left")),
            Some((Side::Left, EventKind::HeelStrike))
        );
        assert_eq!(
            classify(&ev("foot off", "right")),
            Some((Side::Right, EventKind::ToeOff))
        );
        assert_eq!(
            classify(&ev("RHS", "")),
            Some((Side::Right, EventKind::HeelStrike))
        );
        assert_eq!(
            classify(&ev("", "LTO")),
            Some((Side::Left, EventKind::ToeOff))
        );
        assert_eq!(classify(&ev("Left-FP", "General")), None);
        assert_eq!(classify(&ev("Foot Strike", "General")), None);
    }

    #[test]
    fn cycles_and_stances_from_events() {
        let leg = LegEvents {
            heel_strike: vec![10, 110, 212],
            toe_off: vec![70, 171],
        };
        assert_eq!(phases(&leg, false), [(10, 110), (110, 212)]);
        assert_eq!(phases(&leg, true), [(10, 70), (110, 171)]);
    }
}
