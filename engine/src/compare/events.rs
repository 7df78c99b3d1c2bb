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

use serde::{Deserialize, Serialize};

use crate::io::c3d::{C3dEvent, C3dFile};

/// The leg an event belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    /// Left leg.
    Left,
    /// Right leg.
    Right,
}

impl Side {
    /// `L` or `R`, the prefix of Plug-in-Gait labels.
    pub const fn letter(self) -> char {
        match self {
            Self::Left => 'L',
            Self::Right => 'R',
        }
    }

    /// Parses `left` / `right` (any case).
    pub fn parse(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "left" | "l" => Some(Self::Left),
            "right" | "r" => Some(Self::Right),
            _ => None,
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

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
