//! Patches the program places itself when a trial has none (the spec: "without them the
//! program places patches itself and says so").
//!
//! Each segment gets a front and a rear patch beside its axis, aligned with it and sized from
//! its length, so the operator starts from something sensible and adjusts it.
//! A segment that runs up and down (thigh, shank) gets them on its anterior and posterior
//! sides; one that runs along the walk (pelvis, foot) gets them at its anterior and posterior
//! ends.

use std::collections::BTreeMap;

use image::GrayImage;

use crate::geometry::{ImagePoint, WalkingDirection};
use crate::kinematics::{Protocol, Segment};

use super::{PatchRole, PatchSpec};

/// Patch length along the axis, as a fraction of the axis length.
const ALONG_FRACTION: f64 = 0.3;
/// Patch width across the axis, as a fraction of the axis length.
const ACROSS_FRACTION: f64 = 0.12;
/// Offset of the patch centre from the axis, as a fraction of the axis length.
const OFFSET_FRACTION: f64 = 0.06;
/// How far from the pelvis line its fitted patches reach on either side, as a fraction of the
/// line's length: beyond are the trunk and the top of the thigh.
const PELVIS_DEPTH_FRACTION: f64 = 0.4;
/// Length along the axis of a fitted single patch on a segment that runs along the walk (the
/// pelvis, a foot), as a fraction of the axis length: the longer a patch, the finer its angle
/// (a foot's patch at 0.3 of its length read the ankle 1.8 degrees off under drift, noise and
/// compression; at 0.45, 0.9). A limb's keeps [`ALONG_FRACTION`], clear of both joints.
const MAIN_ALONG_FRACTION: f64 = 0.45;
/// Points along the middle of a segment's axis (0.3 to 0.7 of it) where the silhouette's
/// half-width is measured.
const WIDTH_SAMPLES: usize = 9;
/// Of those, how many must be on the silhouette for the patches to be fitted to it; fewer,
/// and the mask is taken to be wrong there (the landmark-only suggestion stands).
const MIN_WIDTH_SAMPLES_ON: usize = 5;
/// A segment whose fitted width on one side of its axis is under 2.5 px gets one patch as
/// wide on both sides as the other, when that is at least this (pixels).
const MIN_MIRRORED_SIDE_PX: f64 = 5.0;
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
                backup: false,
                late: false,
            });
        }
    }
    patches
}

/// Moves and narrows suggested patches onto the subject: for each segment, the silhouette's
/// half-width on either side of the axis is measured in `mask` (the reference frame's
/// foreground) at the points along the patch where the axis is on the foreground, and the
/// patches are fitted inside it with a margin (front and rear each in their half; one main
/// patch when the segment is too narrow for two, or runs along the walk, or one side is
/// missing from the mask ([`MIN_MIRRORED_SIDE_PX`])). The pelvis gets one
/// patch over the middle of its line, above it, only as thick as the pelvis: two on either
/// side of the line's middle had lain one on the trunk and one on the thigh, and the hip of the
/// suggested lower-limb setup was 14° off. A segment whose axis is mostly off the foreground
/// (fewer than [`MIN_WIDTH_SAMPLES_ON`] of [`WIDTH_SAMPLES`] points on it: a wrong mask) keeps
/// the landmark-only suggestion. Returns how many segments were fitted.
pub fn fit_patches_to_mask(
    patches: &mut Vec<PatchSpec>,
    protocol: Protocol,
    landmarks: &BTreeMap<String, ImagePoint>,
    mask: &GrayImage,
) -> usize {
    let (w, h) = (mask.width() as f64, mask.height() as f64);
    let on = |p: ImagePoint| {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x <= w - 1.0
            && p.y <= h - 1.0
            && mask.get_pixel(p.x.round() as u32, p.y.round() as u32).0[0] >= 128
    };
    let mut fitted = 0;
    for axis in protocol.axes() {
        let (Some(&a), Some(&b)) = (landmarks.get(axis.from), landmarks.get(axis.to)) else {
            continue;
        };
        let mine: Vec<usize> = (0..patches.len())
            .filter(|&i| patches[i].segment == axis.segment)
            .collect();
        let Some(&first) = mine.first() else { continue };
        let v = a.to(b);
        let length = v.length_px();
        if length < 8.0 {
            continue;
        }
        let (ux, uy) = (v.dx / length, v.dy / length);
        // The normal the suggestion called "front" for a vertical axis (it points forward).
        let template = patches[first].clone();
        let front = mine
            .iter()
            .find(|&&i| patches[i].role == PatchRole::Front)
            .map(|&i| patches[i].center);
        let mid = ImagePoint::new((a.x + b.x) / 2.0, (a.y + b.y) / 2.0);
        let (mut nx, mut ny) = (-uy, ux);
        if let Some(f) = front {
            if (f.x - mid.x) * nx + (f.y - mid.y) * ny < 0.0 {
                (nx, ny) = (-nx, -ny);
            }
        }
        let pelvis = axis.segment == Segment::Pelvis;
        // No limb is wider than this either side of its axis; beyond it is another segment
        // (for the pelvis, the trunk above and the thigh below).
        let max_px = if pelvis { PELVIS_DEPTH_FRACTION } else { 0.22 } * length;
        let reach = |p: ImagePoint, sx: f64, sy: f64| -> f64 {
            let mut d = 0.0;
            let mut misses = 0;
            let mut last_on = 0.0;
            while d < max_px {
                d += 0.5;
                if on(ImagePoint::new(p.x + sx * d, p.y + sy * d)) {
                    last_on = d;
                    misses = 0;
                } else {
                    misses += 1;
                    if misses >= 3 {
                        break;
                    }
                }
            }
            last_on
        };
        // The half-widths are measured where the axis is on the silhouette: where the limb is
        // as dark as what is behind it the mask has a hole, and a width of 0 measured there
        // left a shank with two of its nine points over a box of its colour on its
        // landmark-only patches (knee 1.7 deg and ankle 2.7 deg off, 4 frames lost).
        let (mut plus, mut minus) = (Vec::new(), Vec::new());
        for k in 0..WIDTH_SAMPLES {
            let t = 0.3 + 0.4 * k as f64 / (WIDTH_SAMPLES - 1) as f64;
            let p = ImagePoint::new(a.x + v.dx * t, a.y + v.dy * t);
            if on(p) {
                plus.push(reach(p, nx, ny));
                minus.push(reach(p, -nx, -ny));
            }
        }
        if plus.len() < MIN_WIDTH_SAMPLES_ON {
            continue;
        }
        let low = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 5]
        };
        let (wp, wm) = (low(&mut plus), low(&mut minus));
        let margin = |w: f64| (0.15 * w).max(2.0);
        // A foot (or the pelvis) runs along the walk, between no joints; a limb's patch stays
        // clear of both.
        let along_the_walk = pelvis || ux.abs() > uy.abs();
        let along = |fraction: f64| {
            (fraction * length)
                .clamp(SIDE_RANGE_PX.0, SIDE_RANGE_PX.1)
                .round() as u32
        };
        let make = |role, offset: f64, across: f64| PatchSpec {
            role,
            center: ImagePoint::new(mid.x + nx * offset, mid.y + ny * offset),
            size_px: [
                along(if role == PatchRole::Main && along_the_walk {
                    MAIN_ALONG_FRACTION
                } else {
                    ALONG_FRACTION
                }),
                across.round().max(5.0) as u32,
            ],
            ..template.clone()
        };
        let mut new = Vec::new();
        if pelvis {
            // The pelvis line (PSIS to ASIS) has the top of the thigh below its middle, where
            // the hip is: the patch lies above the line, from it up to the silhouette's edge
            // (or the trunk, PELVIS_DEPTH_FRACTION of the line up), over the line's middle.
            let (up, up_sign) = if ny < 0.0 { (wp, 1.0) } else { (wm, -1.0) };
            let across = up - margin(up);
            if across < 6.0 {
                continue;
            }
            new.push(make(PatchRole::Main, up_sign * 0.5 * across, across));
        } else {
            let (fp, fm) = (wp - margin(wp), wm - margin(wm));
            // A segment along the walk (a foot) gets one long patch rather than two side by
            // side over its middle: they turned it no better than one and were half as long
            // (zoomed rearfoot under JPEG 40: ankle RMSD 1.15 -> 0.48 deg).
            if !along_the_walk && fp - margin(wp) >= 7.0 && fm - margin(wm) >= 7.0 {
                let (lo_p, lo_m) = (margin(wp).min(0.25 * wp), margin(wm).min(0.25 * wm));
                new.push(make(PatchRole::Front, 0.5 * (lo_p + fp), fp - lo_p));
                new.push(make(PatchRole::Rear, -0.5 * (lo_m + fm), fm - lo_m));
            } else if fp.min(fm) >= 2.5 {
                // One patch, as wide as the narrower side allows on both: the wider side is
                // where another segment touches this one (the far foot resting on the near
                // one in double support), and a patch reaching into it leaves with it.
                new.push(make(PatchRole::Main, 0.0, 2.0 * fp.min(fm)));
            } else if fp.max(fm) >= MIN_MIRRORED_SIDE_PX {
                // No segment is under 2.5 px thick on one side of its axis, which runs down
                // its middle: the mask has a hole there (a shank as dark as the box behind
                // its front), and the other side is taken for both. On the landmarks alone
                // the child's shank had two patches each reaching over its edge: knee 1.82
                // deg off on 84 of 86 frames, now 0.12 deg on 86.
                new.push(make(PatchRole::Main, 0.0, 2.0 * fp.max(fm)));
            } else {
                continue;
            }
        }
        patches.retain(|p| p.segment != axis.segment);
        let at = first.min(patches.len());
        for (j, p) in new.into_iter().enumerate() {
            patches.insert(at + j, p);
        }
        fitted += 1;
    }
    fitted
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

    /// A vertical thigh and shank down x = 100: `GT` (100, 10) to `LE` (100, 200), `HF`
    /// (100, 210) to `LM` (100, 400).
    fn vertical_knee() -> BTreeMap<String, ImagePoint> {
        landmarks(&[
            ("GT", 100.0, 10.0),
            ("LE", 100.0, 200.0),
            ("HF", 100.0, 210.0),
            ("LM", 100.0, 400.0),
        ])
    }

    /// The patches of `segment`, in order.
    fn of(patches: &[PatchSpec], segment: Segment) -> Vec<&PatchSpec> {
        patches.iter().filter(|p| p.segment == segment).collect()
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

    #[test]
    fn fitted_patches_lie_inside_a_known_silhouette() {
        // A vertical bar 40 px wide (x in [80, 120)) around the thigh and shank axes.
        let mask = GrayImage::from_fn(200, 420, |x, _| {
            image::Luma([if (80..120).contains(&x) { 255 } else { 0 }])
        });
        let lm = vertical_knee();
        let mut patches = suggest_patches(Protocol::Knee, WalkingDirection::LeftToRight, &lm);
        let n = fit_patches_to_mask(&mut patches, Protocol::Knee, &lm, &mask);
        assert_eq!(n, 2);
        assert_eq!(patches.len(), 4);
        for p in &patches {
            // Aligned with the axis: the across size is along image x.
            let half = f64::from(p.size_px[1]) / 2.0;
            assert!(
                p.center.x - half >= 80.0 && p.center.x + half <= 120.0,
                "{p:?}"
            );
            assert!(p.size_px[1] >= 7, "{p:?}");
            match p.role {
                PatchRole::Front => assert!(p.center.x > 100.0),
                PatchRole::Rear => assert!(p.center.x < 100.0),
                PatchRole::Main => unreachable!(),
            }
        }
        // A mask that misses the axis changes nothing.
        let empty = GrayImage::new(200, 420);
        let before = suggest_patches(Protocol::Knee, WalkingDirection::LeftToRight, &lm);
        let mut after = before.clone();
        assert_eq!(
            fit_patches_to_mask(&mut after, Protocol::Knee, &lm, &empty),
            0
        );
        assert_eq!(before, after);
    }

    /// A shank as dark as a box behind it: the mask has a hole across the lower third of its
    /// axis's middle. The patches are still fitted inside the silhouette, from the widths
    /// measured where the axis is on it (the landmark-only ones reach 3 px beyond the bar's
    /// edge); with the axis mostly in the hole the landmark-only suggestion stands.
    #[test]
    fn a_hole_in_the_silhouette_does_not_stop_the_patches_being_fitted() {
        let lm = vertical_knee();
        // The shank's width samples are at y 267 to 343, 9.5 px apart.
        let bar_with_hole = |hole: std::ops::Range<u32>| {
            GrayImage::from_fn(200, 420, move |x, y| {
                let on = (80..120).contains(&x) && !hole.contains(&y);
                image::Luma([if on { 255 } else { 0 }])
            })
        };
        let landmark_only = suggest_patches(Protocol::Knee, WalkingDirection::LeftToRight, &lm);
        let mut patches = landmark_only.clone();
        let n = fit_patches_to_mask(&mut patches, Protocol::Knee, &lm, &bar_with_hole(320..350));
        assert_eq!(n, 2);
        let shank = of(&patches, Segment::Shank);
        assert_eq!(shank.len(), 2, "{shank:?}");
        for p in shank {
            let half = f64::from(p.size_px[1]) / 2.0;
            assert!(
                p.center.x - half >= 80.0 && p.center.x + half <= 120.0,
                "{p:?}"
            );
            assert!(p.size_px[1] >= 7, "{p:?}");
        }
        // Five of the nine samples in the hole: the mask is not trusted for the shank.
        let mut patches = landmark_only.clone();
        let n = fit_patches_to_mask(&mut patches, Protocol::Knee, &lm, &bar_with_hole(290..340));
        assert_eq!(n, 1);
        assert_eq!(
            of(&landmark_only, Segment::Shank),
            of(&patches, Segment::Shank)
        );
    }

    /// The shank's front half is missing from the mask (as dark as a box behind it): one
    /// patch on the axis, as wide on the front as the rear measures, inside the real limb.
    #[test]
    fn a_side_missing_from_the_mask_is_taken_as_wide_as_the_other() {
        // The limb is x 80-120 about its axis at x = 100; the mask has only x 80-100 of the
        // shank (rows 210-400) and all of the thigh.
        let mask = GrayImage::from_fn(200, 420, |x, y| {
            let on = (80..120).contains(&x) && (y < 210 || x <= 100);
            image::Luma([if on { 255 } else { 0 }])
        });
        let lm = vertical_knee();
        let mut patches = suggest_patches(Protocol::Knee, WalkingDirection::LeftToRight, &lm);
        assert_eq!(
            fit_patches_to_mask(&mut patches, Protocol::Knee, &lm, &mask),
            2
        );
        let shank = of(&patches, Segment::Shank);
        assert_eq!(shank.len(), 1, "{shank:?}");
        let p = shank[0];
        assert_eq!(p.role, PatchRole::Main);
        assert!((p.center.x - 100.0).abs() < 1e-9, "{p:?}");
        let half = f64::from(p.size_px[1]) / 2.0;
        assert!((12.0..=20.0).contains(&half), "{p:?}");
    }

    /// The pelvis: a trunk above the PSIS-ASIS line and hips below it, all foreground. One
    /// patch over the line's middle, above it (the thigh's top is below, at the hip), no
    /// deeper than PELVIS_DEPTH_FRACTION of the line, and longer than a limb's front patch.
    #[test]
    fn the_pelvis_patch_lies_above_its_line_clear_of_the_hip() {
        // Foreground: a block 100 px wide from y 0 (trunk) down to the thighs.
        let mask = GrayImage::from_fn(300, 300, |x, _| {
            image::Luma([if (100..200).contains(&x) { 255 } else { 0 }])
        });
        let lm = landmarks(&[
            ("PSIS", 110.0, 100.0),
            ("ASIS", 190.0, 100.0),
            ("GT", 150.0, 130.0),
            ("LE", 160.0, 250.0),
            ("HF", 160.0, 258.0),
            ("LM", 165.0, 290.0),
            ("CA", 150.0, 296.0),
            ("TOE", 200.0, 296.0),
        ]);
        let mut patches = suggest_patches(Protocol::LowerLimb, WalkingDirection::LeftToRight, &lm);
        fit_patches_to_mask(&mut patches, Protocol::LowerLimb, &lm, &mask);
        let pelvis = of(&patches, Segment::Pelvis);
        assert_eq!(pelvis.len(), 1, "{pelvis:?}");
        let p = pelvis[0];
        assert_eq!(p.role, PatchRole::Main);
        assert!((p.center.x - 150.0).abs() < 1e-9, "{p:?}");
        assert!(p.angle_deg.abs() < 1e-9, "{p:?}");
        let (along, across) = (f64::from(p.size_px[0]), f64::from(p.size_px[1]));
        assert_eq!(along, (MAIN_ALONG_FRACTION * 80.0).round());
        let (top, bottom) = (p.center.y - across / 2.0, p.center.y + across / 2.0);
        assert!((bottom - 100.0).abs() <= 0.5, "{p:?}");
        assert!(top >= 100.0 - PELVIS_DEPTH_FRACTION * 80.0, "{p:?}");
        assert!(across >= 20.0, "{p:?}");
    }

    /// The near foot with the far foot resting on it (double support): the foreground reaches
    /// three times as far above the foot's axis as below it. The foot's one patch stays on
    /// the axis, as thick as the side below allows, instead of reaching into the far foot.
    #[test]
    fn a_narrow_segment_s_patch_does_not_reach_into_what_touches_it() {
        // Near foot 20 px thick about y = 200 (x 100-200); the far foot on top, y 160-190.
        let mask = GrayImage::from_fn(300, 300, |x, y| {
            let near = (100..200).contains(&x) && (190..=210).contains(&y);
            let far = (110..190).contains(&x) && (160..190).contains(&y);
            image::Luma([if near || far { 255 } else { 0 }])
        });
        let lm = landmarks(&[
            ("PSIS", 60.0, 20.0),
            ("ASIS", 140.0, 20.0),
            ("GT", 100.0, 40.0),
            ("LE", 115.0, 110.0),
            ("HF", 115.0, 115.0),
            ("LM", 120.0, 185.0),
            ("CA", 100.0, 200.0),
            ("TOE", 200.0, 200.0),
        ]);
        let mut patches = suggest_patches(Protocol::LowerLimb, WalkingDirection::LeftToRight, &lm);
        fit_patches_to_mask(&mut patches, Protocol::LowerLimb, &lm, &mask);
        let foot = Segment::Foot;
        let mine: Vec<&PatchSpec> = patches.iter().filter(|p| p.segment == foot).collect();
        assert_eq!(mine.len(), 1, "{mine:?}");
        let p = mine[0];
        assert_eq!(p.role, PatchRole::Main);
        assert!((p.center.y - 200.0).abs() < 1e-9, "{p:?}");
        let half = f64::from(p.size_px[1]) / 2.0;
        assert!((5.0..=10.0).contains(&half), "{p:?}");
    }
}
