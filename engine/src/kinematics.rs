//! Protocols, their landmarks and segments, and the spec's sagittal angle formulas.
//!
//! Everything here follows `shared/spec/session-format.md`, "Protocols, landmarks and angles".
//! Segment axes run proximal to distal (foot and pelvis: posterior to anterior), and every
//! angle is computed in the walking frame so that both walking directions give the same sign.

use serde::{Deserialize, Serialize};

use crate::geometry::{theta_deg, walk_from_image, wrap_deg, ImagePoint, WalkingDirection};

/// A measurement protocol: which segments are tracked and which angles come out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// Stance of the shank–foot complex: shank, rearfoot, forefoot.
    AnkleFoot,
    /// Thigh and shank.
    Knee,
    /// Pelvis, thigh, shank and foot, markerless.
    LowerLimb,
    /// Garments (white underwear and socks) as segmental markers.
    Hybrid,
}

/// Every protocol, in the spec's order.
pub const ALL_PROTOCOLS: [Protocol; 4] = [
    Protocol::AnkleFoot,
    Protocol::Knee,
    Protocol::LowerLimb,
    Protocol::Hybrid,
];

/// A body segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Segment {
    /// Pelvis, posterior to anterior.
    Pelvis,
    /// Thigh, proximal to distal.
    Thigh,
    /// Shank, proximal to distal.
    Shank,
    /// Whole foot, posterior to anterior (`lower-limb`, `hybrid`).
    Foot,
    /// Rearfoot, posterior to anterior (`ankle-foot`).
    Rearfoot,
    /// Forefoot, posterior to anterior (`ankle-foot`).
    Forefoot,
}

impl Segment {
    /// The name used in session files and `tracking.csv`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Pelvis => "pelvis",
            Self::Thigh => "thigh",
            Self::Shank => "shank",
            Self::Foot => "foot",
            Self::Rearfoot => "rearfoot",
            Self::Forefoot => "forefoot",
        }
    }
}

/// An output angle column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Angle {
    /// `hip_flexion_deg` (γ) = theta(thigh) − theta(pelvis) + 90.
    HipFlexion,
    /// `knee_flexion_deg` (β) = theta(thigh) − theta(shank).
    KneeFlexion,
    /// `ankle_dorsiflexion_deg` (α) = theta(foot) − theta(shank) − 90.
    AnkleDorsiflexion,
    /// `forefoot_dorsiflexion_deg` (β of `ankle-foot`) = theta(forefoot) − theta(rearfoot).
    ForefootDorsiflexion,
}

impl Angle {
    /// The column name of `angles.csv`.
    pub const fn column(self) -> &'static str {
        match self {
            Self::HipFlexion => "hip_flexion_deg",
            Self::KneeFlexion => "knee_flexion_deg",
            Self::AnkleDorsiflexion => "ankle_dorsiflexion_deg",
            Self::ForefootDorsiflexion => "forefoot_dorsiflexion_deg",
        }
    }

    /// The values a human joint can reach, degrees, with a wide margin (crouch gait,
    /// hyperextension, deformity). A tracked angle outside them comes from a lost segment,
    /// not from the subject, so the tracker reports it as not measured.
    pub const fn plausible_range_deg(self) -> (f64, f64) {
        match self {
            Self::HipFlexion => (-60.0, 150.0),
            Self::KneeFlexion => (-45.0, 165.0),
            Self::AnkleDorsiflexion => (-90.0, 90.0),
            Self::ForefootDorsiflexion => (-90.0, 90.0),
        }
    }
}

/// A segment axis defined by two landmarks, from `from` to `to`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxisDef {
    /// The segment.
    pub segment: Segment,
    /// Landmark at the tail of the axis (proximal or posterior).
    pub from: &'static str,
    /// Landmark at the head of the axis (distal or anterior).
    pub to: &'static str,
}

const fn axis(segment: Segment, from: &'static str, to: &'static str) -> AxisDef {
    AxisDef { segment, from, to }
}

const ANKLE_FOOT_AXES: &[AxisDef] = &[
    axis(Segment::Shank, "HF", "LM"),
    axis(Segment::Rearfoot, "CA", "VM"),
    axis(Segment::Forefoot, "VM", "TOE"),
];
const KNEE_AXES: &[AxisDef] = &[
    axis(Segment::Thigh, "GT", "LE"),
    axis(Segment::Shank, "HF", "LM"),
];
const LOWER_LIMB_AXES: &[AxisDef] = &[
    axis(Segment::Pelvis, "PSIS", "ASIS"),
    axis(Segment::Thigh, "GT", "LE"),
    axis(Segment::Shank, "HF", "LM"),
    axis(Segment::Foot, "CA", "TOE"),
];

impl Protocol {
    /// The spec's spelling (`ankle-foot`, `knee`, `lower-limb`, `hybrid`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::AnkleFoot => "ankle-foot",
            Self::Knee => "knee",
            Self::LowerLimb => "lower-limb",
            Self::Hybrid => "hybrid",
        }
    }

    /// Segment axes from landmarks; empty for `hybrid`, whose axes come from the garments.
    pub const fn axes(self) -> &'static [AxisDef] {
        match self {
            Self::AnkleFoot => ANKLE_FOOT_AXES,
            Self::Knee => KNEE_AXES,
            Self::LowerLimb => LOWER_LIMB_AXES,
            Self::Hybrid => &[],
        }
    }

    /// The segments this protocol measures, in the order of its axes.
    pub fn segments(self) -> Vec<Segment> {
        match self {
            Self::Hybrid => vec![
                Segment::Pelvis,
                Segment::Thigh,
                Segment::Shank,
                Segment::Foot,
            ],
            _ => self.axes().iter().map(|a| a.segment).collect(),
        }
    }

    /// Landmarks the operator clicks, in the guided order; empty for `hybrid`.
    pub fn landmarks(self) -> Vec<&'static str> {
        let mut names = Vec::new();
        for a in self.axes() {
            for name in [a.from, a.to] {
                if !names.contains(&name) {
                    names.push(name);
                }
            }
        }
        names
    }

    /// The output angles, in the column order of `angles.csv`.
    pub const fn angles(self) -> &'static [Angle] {
        match self {
            Self::AnkleFoot => &[Angle::AnkleDorsiflexion, Angle::ForefootDorsiflexion],
            Self::Knee => &[Angle::KneeFlexion],
            Self::LowerLimb | Self::Hybrid => &[
                Angle::HipFlexion,
                Angle::KneeFlexion,
                Angle::AnkleDorsiflexion,
            ],
        }
    }

    /// Parses the spec's spelling.
    pub fn parse(name: &str) -> Option<Self> {
        ALL_PROTOCOLS.into_iter().find(|p| p.as_str() == name)
    }
}

/// Segment orientations of one frame, `theta` in degrees in the walking frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentThetas {
    /// theta(pelvis).
    pub pelvis_deg: Option<f64>,
    /// theta(thigh).
    pub thigh_deg: Option<f64>,
    /// theta(shank).
    pub shank_deg: Option<f64>,
    /// theta(foot); in `ankle-foot` the rearfoot.
    pub foot_deg: Option<f64>,
    /// theta(forefoot).
    pub forefoot_deg: Option<f64>,
}

impl SegmentThetas {
    /// Sets the orientation of `segment` (rearfoot and foot share one slot).
    pub fn set(&mut self, segment: Segment, theta_deg: f64) {
        let slot = match segment {
            Segment::Pelvis => &mut self.pelvis_deg,
            Segment::Thigh => &mut self.thigh_deg,
            Segment::Shank => &mut self.shank_deg,
            Segment::Foot | Segment::Rearfoot => &mut self.foot_deg,
            Segment::Forefoot => &mut self.forefoot_deg,
        };
        *slot = Some(theta_deg);
    }

    /// The angle, or `None` when a segment it needs is missing. Wrapped to (-180, 180].
    pub fn angle_deg(&self, angle: Angle) -> Option<f64> {
        let value = match angle {
            // hip_flexion_deg = theta(thigh) - theta(pelvis) + 90
            Angle::HipFlexion => self.thigh_deg? - self.pelvis_deg? + 90.0,
            // knee_flexion_deg = theta(thigh) - theta(shank)
            Angle::KneeFlexion => self.thigh_deg? - self.shank_deg?,
            // ankle_dorsiflexion_deg = theta(foot) - theta(shank) - 90
            Angle::AnkleDorsiflexion => self.foot_deg? - self.shank_deg? - 90.0,
            // forefoot_dorsiflexion_deg = theta(forefoot) - theta(rearfoot)
            Angle::ForefootDorsiflexion => self.forefoot_deg? - self.foot_deg?,
        };
        Some(wrap_deg(value))
    }
}

/// Segment orientations from landmark positions, for the axes of `protocol`.
///
/// A segment whose landmarks are missing, or coincide, is left `None`.
pub fn thetas_from_landmarks(
    protocol: Protocol,
    direction: WalkingDirection,
    landmark: impl Fn(&str) -> Option<ImagePoint>,
) -> SegmentThetas {
    let mut thetas = SegmentThetas::default();
    for a in protocol.axes() {
        let (Some(p), Some(q)) = (landmark(a.from), landmark(a.to)) else {
            continue;
        };
        let v = p.to(q);
        if v.length_px() > 0.0 {
            thetas.set(a.segment, theta_deg(walk_from_image(v, direction)));
        }
    }
    thetas
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(a: Option<f64>, b: f64) {
        let a = a.expect("angle should be defined");
        assert!((a - b).abs() < 1e-9, "{a} != {b}");
    }

    #[test]
    fn straight_leg_is_zero_knee_flexion_both_ways() {
        for dir in [WalkingDirection::LeftToRight, WalkingDirection::RightToLeft] {
            let lm = |n: &str| match n {
                "GT" => Some(ImagePoint::new(100.0, 100.0)),
                "LE" => Some(ImagePoint::new(100.0, 200.0)),
                "HF" => Some(ImagePoint::new(100.0, 210.0)),
                "LM" => Some(ImagePoint::new(100.0, 300.0)),
                _ => None,
            };
            let t = thetas_from_landmarks(Protocol::Knee, dir, lm);
            assert_close(t.angle_deg(Angle::KneeFlexion), 0.0);
        }
    }

    #[test]
    fn knee_flexed_30_degrees_is_positive_in_both_directions() {
        // Vertical thigh, shank rotated backwards (knee flexed) by 30 degrees.
        let (s, c) = 30f64.to_radians().sin_cos();
        for (dir, sign) in [
            (WalkingDirection::LeftToRight, 1.0),
            (WalkingDirection::RightToLeft, -1.0),
        ] {
            let lm = |n: &str| match n {
                "GT" => Some(ImagePoint::new(0.0, 0.0)),
                "LE" => Some(ImagePoint::new(0.0, 100.0)),
                "HF" => Some(ImagePoint::new(0.0, 100.0)),
                // Backwards = against progression.
                "LM" => Some(ImagePoint::new(-sign * 100.0 * s, 100.0 + 100.0 * c)),
                _ => None,
            };
            let t = thetas_from_landmarks(Protocol::Knee, dir, lm);
            assert_close(t.angle_deg(Angle::KneeFlexion), 30.0);
        }
    }

    #[test]
    fn neutral_ankle_and_level_pelvis() {
        let lm = |n: &str| match n {
            "PSIS" => Some(ImagePoint::new(0.0, 0.0)),
            "ASIS" => Some(ImagePoint::new(50.0, 0.0)),
            "GT" => Some(ImagePoint::new(10.0, 20.0)),
            "LE" => Some(ImagePoint::new(10.0, 200.0)),
            "HF" => Some(ImagePoint::new(10.0, 210.0)),
            "LM" => Some(ImagePoint::new(10.0, 400.0)),
            "CA" => Some(ImagePoint::new(0.0, 420.0)),
            "TOE" => Some(ImagePoint::new(80.0, 420.0)),
            _ => None,
        };
        let t = thetas_from_landmarks(Protocol::LowerLimb, WalkingDirection::LeftToRight, lm);
        // Vertical thigh under a level pelvis: theta(thigh) = -90, theta(pelvis) = 0 -> 0.
        assert_close(t.angle_deg(Angle::HipFlexion), 0.0);
        assert_close(t.angle_deg(Angle::KneeFlexion), 0.0);
        // Level foot under a vertical shank: 0 - (-90) - 90 = 0.
        assert_close(t.angle_deg(Angle::AnkleDorsiflexion), 0.0);
    }

    #[test]
    fn missing_landmark_gives_no_angle() {
        let lm = |n: &str| (n == "GT").then(|| ImagePoint::new(0.0, 0.0));
        let t = thetas_from_landmarks(Protocol::Knee, WalkingDirection::LeftToRight, lm);
        assert_eq!(t.angle_deg(Angle::KneeFlexion), None);
    }

    #[test]
    fn landmarks_in_guided_order() {
        assert_eq!(Protocol::Knee.landmarks(), ["GT", "LE", "HF", "LM"]);
        assert_eq!(
            Protocol::AnkleFoot.landmarks(),
            ["HF", "LM", "CA", "VM", "TOE"]
        );
        assert!(Protocol::Hybrid.landmarks().is_empty());
        assert_eq!(Protocol::parse("lower-limb"), Some(Protocol::LowerLimb));
    }
}
