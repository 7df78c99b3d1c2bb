//! Patches the program places itself when a trial has none (the spec: "without them the
//! program places patches itself and says so").
//!
//! Each segment gets a front and a rear patch beside its axis, aligned with it and sized from
//! its length, so the operator starts from something sensible and adjusts it.
//! A segment that runs up and down (thigh, shank) gets them on its anterior and posterior
//! sides; one that runs along the walk (pelvis, foot) gets them at its anterior and posterior
//! ends.

use std::collections::BTreeMap;

use crate::geometry::{ImagePoint, WalkingDirection};
use crate::kinematics::Protocol;

use super::{PatchRole, PatchSpec};

/// Patch length along the axis, as a fraction of the axis length.
const ALONG_FRACTION: f64 = 0.3;
/// Patch width across the axis, as a fraction of the axis length.
const ACROSS_FRACTION: f64 = 0.12;
/// Offset of the patch centre from the axis, as a fraction of the axis length.
const OFFSET_FRACTION: f64 = 0.06;
/// Smallest and largest patch side, pixels.
const SIDE_RANGE_PX: (f64, f64) = (12.0, 96.0);

/// Front and rear patches for every segment of `protocol` whose landmarks are given.
///
/// Segments with a missing or degenerate axis get none (the tracker then says which).
pub fn suggest_patches(
    protocol: Protocol,
    direction: WalkingDirection,
    landmarks: &BTreeMap<String, ImagePoint>,
) -> Vec<PatchSpec> {
    let forward_x = match direction {
        WalkingDirection::LeftToRight => 1.0,
        WalkingDirection::RightToLeft => -1.0,
    };
    let side = |fraction: f64, length: f64| {
        (fraction * length)
            .clamp(SIDE_RANGE_PX.0, SIDE_RANGE_PX.1)
            .round() as u32
    };
    let mut patches = Vec::new();
    for axis in protocol.axes() {
        let (Some(&p), Some(&q)) = (landmarks.get(axis.from), landmarks.get(axis.to)) else {
            continue;
        };
        let v = p.to(q);
        let length = v.length_px();
        if length < 1.0 {
            continue;
        }
        let (ux, uy) = (v.dx / length, v.dy / length);
        let angle_deg = uy.atan2(ux).to_degrees();
        let mid = ImagePoint::new((p.x + q.x) / 2.0, (p.y + q.y) / 2.0);
        let size = [side(ALONG_FRACTION, length), side(ACROSS_FRACTION, length)];
        // The normal to the axis that points forward, if the axis is more vertical than not.
        let (mut nx, mut ny) = (-uy, ux);
        if nx * forward_x < 0.0 {
            (nx, ny) = (-nx, -ny);
        }
        let vertical = nx.abs() > 0.5;
        for (role, sign) in [(PatchRole::Front, 1.0), (PatchRole::Rear, -1.0)] {
            let center = if vertical {
                let d = sign * OFFSET_FRACTION * length;
                ImagePoint::new(mid.x + d * nx, mid.y + d * ny)
            } else {
                // Along the axis: the anterior end is where the axis points forward.
                let towards_front = if ux * forward_x >= 0.0 { 1.0 } else { -1.0 };
                let d = sign * towards_front * 0.2 * length;
                ImagePoint::new(mid.x + d * ux, mid.y + d * uy)
            };
            patches.push(PatchSpec {
                segment: axis.segment,
                role,
                center,
                size_px: size,
                angle_deg,
            });
        }
    }
    patches
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::Segment;

    fn landmarks(points: &[(&str, f64, f64)]) -> BTreeMap<String, ImagePoint> {
        points
            .iter()
            .map(|&(n, x, y)| (n.to_string(), ImagePoint::new(x, y)))
            .collect()
    }

    #[test]
    fn front_patch_is_on_the_side_of_progression() {
        let lm = landmarks(&[
            ("GT", 100.0, 0.0),
            ("LE", 100.0, 200.0),
            ("HF", 100.0, 210.0),
            ("LM", 100.0, 400.0),
        ]);
        for (direction, sign) in [
            (WalkingDirection::LeftToRight, 1.0),
            (WalkingDirection::RightToLeft, -1.0),
        ] {
            let patches = suggest_patches(Protocol::Knee, direction, &lm);
            assert_eq!(patches.len(), 4);
            for p in &patches {
                let dx = p.center.x - 100.0;
                match p.role {
                    PatchRole::Front => assert!(dx * sign > 0.0, "{p:?}"),
                    PatchRole::Rear => assert!(dx * sign < 0.0, "{p:?}"),
                    PatchRole::Main => unreachable!(),
                }
                // Aligned with a downward axis: x axis of the patch along +y.
                assert!((p.angle_deg - 90.0).abs() < 1e-9);
            }
            let thigh = patches
                .iter()
                .find(|p| p.segment == Segment::Thigh)
                .expect("thigh");
            assert_eq!(thigh.size_px, [60, 24]);
            assert!((thigh.center.y - 100.0).abs() < 1e-9);
        }
    }

    #[test]
    fn horizontal_foot_gets_patches_at_its_ends() {
        let lm = landmarks(&[
            ("PSIS", 0.0, 0.0),
            ("ASIS", 60.0, 0.0),
            ("GT", 20.0, 30.0),
            ("LE", 20.0, 230.0),
            ("HF", 20.0, 240.0),
            ("LM", 20.0, 440.0),
            ("CA", 0.0, 460.0),
            ("TOE", 100.0, 460.0),
        ]);
        let patches = suggest_patches(Protocol::LowerLimb, WalkingDirection::LeftToRight, &lm);
        assert_eq!(patches.len(), 8);
        let foot: Vec<_> = patches
            .iter()
            .filter(|p| p.segment == Segment::Foot)
            .collect();
        let front = foot
            .iter()
            .find(|p| p.role == PatchRole::Front)
            .expect("front");
        let rear = foot
            .iter()
            .find(|p| p.role == PatchRole::Rear)
            .expect("rear");
        assert!(front.center.x > rear.center.x);
        assert!((front.center.y - 460.0).abs() < 1e-9);
        // Missing landmarks: no patch for that segment.
        let partial = landmarks(&[("GT", 0.0, 0.0), ("LE", 0.0, 100.0)]);
        let patches = suggest_patches(Protocol::Knee, WalkingDirection::LeftToRight, &partial);
        assert!(patches.iter().all(|p| p.segment == Segment::Thigh));
    }
}
