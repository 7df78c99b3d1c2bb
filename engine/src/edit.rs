//! Corrections of a tracked trial: move patches on one frame, then re-track from there.
//!
//! [`retrack_from`] takes a finished [`TrackingRun`], the patch poses the operator corrected
//! on one frame N, and tracks again from N away from the reference frame (forward when N is
//! after it, backward when before), keeping every frame between the reference frame and N as
//! it was.
//! Frame N becomes the new template frame: every patch is sampled there at its corrected pose
//! (a patch left uncorrected and inactive at N is placed where its segment's pose at N puts
//! it).
//! Segment poses stay relative to the original reference frame, so the landmarks and axes of
//! the trial keep their meaning and angles are comparable before and after N.

use crate::geometry::ImagePoint;
use crate::job::{Progress, ProgressFn};
use crate::kinematics::Segment;
use crate::tracking::tracker::{angles_from_segments, fit_rigid};
use crate::tracking::{
    track_trial, FrameTracking, Pose, RigidTransform, SegmentPose, TrackError, TrackerParams,
    TrackingReport, TrackingRun, TrialSetup,
};
use crate::video::FrameSource;

/// What can stop a re-track.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EditError {
    /// The frame is not part of the run.
    #[error("frame {frame} was not tracked (the run covers frames {first} to {last})")]
    FrameNotTracked {
        /// The frame asked for.
        frame: usize,
        /// First frame of the run.
        first: usize,
        /// Last frame of the run.
        last: usize,
    },
    /// A correction names a patch the setup does not have.
    #[error("patch {patch} does not exist (the trial has {count} patches)")]
    NoSuchPatch {
        /// The index given.
        patch: usize,
        /// Patches in the setup.
        count: usize,
    },
    /// A segment has no trustworthy patch on the corrected frame, so its pose is unknown.
    #[error("the {} has no active patch on frame {frame}: drag one of its patches onto it first", segment.as_str())]
    SegmentLost {
        /// The segment.
        segment: Segment,
        /// The corrected frame.
        frame: usize,
    },
    /// The tracker failed (flat patch at the corrected pose, unreadable frame, cancelled…).
    #[error(transparent)]
    Tracking(#[from] TrackError),
}

/// `a ∘ b`: first `b`, then `a`.
pub fn compose(a: RigidTransform, b: RigidTransform) -> RigidTransform {
    let moved = a.apply(ImagePoint::new(b.tx_px, b.ty_px));
    RigidTransform {
        angle_deg: a.angle_deg + b.angle_deg,
        tx_px: moved.x,
        ty_px: moved.y,
    }
}

/// The pose of each segment of `setup` when its patches are at `poses` (only those flagged
/// active count), as a rigid transform from the reference frame.
fn segment_from_reference(
    setup: &TrialSetup,
    poses: &[(Pose, bool)],
    segment: Segment,
) -> Option<RigidTransform> {
    let mut pairs = Vec::new();
    for (spec, (pose, active)) in setup.patches.iter().zip(poses) {
        if spec.segment != segment || !*active {
            continue;
        }
        let from = spec.fit_points_at(spec.pose());
        let to = spec.fit_points_at(*pose);
        pairs.extend(from.into_iter().zip(to).map(|(a, b)| (a, b, 1.0)));
    }
    fit_rigid(&pairs)
}

/// Re-tracks `run` from `frame` with the patch poses in `corrections` (patch index, pose on
/// `frame`), away from the reference frame, keeping the other frames as they were.
///
/// Returns the whole run: frames before the corrected one (in tracking order) unchanged, the
/// corrected frame and those after it tracked anew. `on_progress` counts the re-tracked
/// frames; `Break` cancels and leaves `run` as it was (the caller still holds it).
///
/// # Errors
/// [`EditError::FrameNotTracked`], [`EditError::NoSuchPatch`], [`EditError::SegmentLost`]
/// for a correction that cannot be applied; [`EditError::Tracking`] from the tracker
/// (including [`TrackError::Cancelled`]).
pub fn retrack_from(
    source: &mut dyn FrameSource,
    setup: &TrialSetup,
    run: &TrackingRun,
    frame: usize,
    corrections: &[(usize, Pose)],
    params: &TrackerParams,
    on_progress: &mut ProgressFn,
) -> Result<TrackingRun, EditError> {
    let (first, last) = match (run.frames.first(), run.frames.last()) {
        (Some(a), Some(b)) => (a.frame, b.frame),
        _ => {
            return Err(EditError::FrameNotTracked {
                frame,
                first: 0,
                last: 0,
            })
        }
    };
    let Some(at) = run.frames.iter().find(|f| f.frame == frame) else {
        return Err(EditError::FrameNotTracked { frame, first, last });
    };
    let mut poses = corrected_poses(setup, at, corrections)?;
    // Each segment's pose on the corrected frame: refitted to its patches where one was
    // corrected, as tracked elsewhere.
    let shown = corrected_segment_poses(setup, at, corrections)?;
    let mut segment_at_frame: Vec<(Segment, RigidTransform)> = Vec::new();
    for segment in patched_segments(setup) {
        let pose = shown
            .iter()
            .find(|s| s.segment == segment)
            .and_then(|s| s.image_from_reference)
            .or_else(|| segment_from_reference(setup, &poses, segment));
        match pose {
            Some(t) => segment_at_frame.push((segment, t)),
            None => return Err(EditError::SegmentLost { segment, frame }),
        }
    }
    let transform_of = |segment: Segment| {
        segment_at_frame
            .iter()
            .find(|(s, _)| *s == segment)
            .map(|(_, t)| *t)
    };
    // Inactive patches follow their segment.
    for (spec, slot) in setup.patches.iter().zip(poses.iter_mut()) {
        if !slot.1 {
            if let Some(t) = transform_of(spec.segment) {
                slot.0 = t.apply_pose(Pose {
                    center: spec.center,
                    angle_deg: spec.angle_deg,
                });
            }
        }
    }
    // The new setup: frame N is the template frame; landmarks carried there (only used by
    // the tracker to check names: the angles are measured below from the original ones).
    let mut landmarks = setup.landmarks.clone();
    for axis in setup.protocol.axes() {
        if let Some(t) = transform_of(axis.segment) {
            for name in [axis.from, axis.to] {
                if let Some(p) = setup.landmarks.get(name) {
                    landmarks.insert(name.to_owned(), t.apply(*p));
                }
            }
        }
    }
    let forward = frame >= setup.reference_frame;
    let retracked = TrialSetup {
        reference_frame: frame,
        frame_range: if forward {
            (frame, last)
        } else {
            (first, frame)
        },
        landmarks,
        patches: setup
            .patches
            .iter()
            .zip(&poses)
            .map(|(spec, (pose, _))| crate::tracking::PatchSpec {
                center: pose.center,
                angle_deg: pose.angle_deg,
                ..spec.clone()
            })
            .collect(),
        ..setup.clone()
    };
    let total = (retracked.frame_range.1 - retracked.frame_range.0 + 1) as u64;
    let new_run = track_trial(source, &retracked, params, &mut |p: Progress| {
        on_progress(Progress {
            done: p.done,
            total: Some(total),
        })
    })?;

    // Back to the original reference: segment poses composed with their pose at N, angles
    // from the original landmarks.
    let segments_of_protocol = setup.protocol.segments();
    let mut frames: Vec<FrameTracking> = run
        .frames
        .iter()
        .filter(|f| {
            if forward {
                f.frame < frame
            } else {
                f.frame > frame
            }
        })
        .cloned()
        .collect();
    for f in new_run.frames {
        let segment_poses: Vec<SegmentPose> = segments_of_protocol
            .iter()
            .map(|&segment| {
                let from_n = f
                    .segments
                    .iter()
                    .find(|s| s.segment == segment)
                    .and_then(|s| s.image_from_reference);
                SegmentPose {
                    segment,
                    image_from_reference: from_n
                        .zip(transform_of(segment))
                        .map(|(a, b)| compose(a, b)),
                }
            })
            .collect();
        let angles = angles_from_segments(setup, &segment_poses);
        frames.push(FrameTracking {
            angles,
            segments: segment_poses,
            ..f
        });
    }
    frames.sort_by_key(|f| f.frame);
    let lost_frames: Vec<usize> = frames
        .iter()
        .filter(|f| f.angles.iter().any(|a| a.value_deg.is_none()))
        .map(|f| f.frame)
        .collect();
    let mut warnings = Vec::new();
    if !lost_frames.is_empty() {
        warnings.push(format!(
            "{} of {} frames have an angle that could not be measured (no trustworthy patch)",
            lost_frames.len(),
            frames.len()
        ));
    }
    Ok(TrackingRun {
        protocol: run.protocol,
        frames,
        report: TrackingReport {
            lost_frames,
            warnings,
        },
    })
}

/// The segments that have patches in `setup`, each once, in order.
fn patched_segments(setup: &TrialSetup) -> Vec<Segment> {
    let mut segments: Vec<Segment> = setup.patches.iter().map(|p| p.segment).collect();
    segments.sort();
    segments.dedup();
    segments
}

/// Every patch's pose on the tracked frame `at` with `corrections` applied, and whether it
/// counts for its segment's pose (active when tracked, or corrected).
fn corrected_poses(
    setup: &TrialSetup,
    at: &FrameTracking,
    corrections: &[(usize, Pose)],
) -> Result<Vec<(Pose, bool)>, EditError> {
    let count = setup.patches.len();
    let mut poses: Vec<(Pose, bool)> = (0..count)
        .map(|i| {
            at.patches
                .iter()
                .find(|p| p.patch == i)
                .map_or((reference_pose(setup, i), false), |p| (p.pose, p.active))
        })
        .collect();
    for &(patch, pose) in corrections {
        let slot = poses
            .get_mut(patch)
            .ok_or(EditError::NoSuchPatch { patch, count })?;
        *slot = (pose, true);
    }
    Ok(poses)
}

/// The pose of every segment of the protocol on the tracked frame `at` once `corrections`
/// (patch index, pose) are applied: what [`retrack_from`] starts from, and what a review
/// screen draws and measures before re-tracking. A segment with a corrected patch is fitted
/// to its active and corrected patches; the others keep their tracked pose (`None` where
/// they had none).
///
/// # Errors
/// [`EditError::NoSuchPatch`] for a correction naming a patch the setup does not have.
pub fn corrected_segment_poses(
    setup: &TrialSetup,
    at: &FrameTracking,
    corrections: &[(usize, Pose)],
) -> Result<Vec<SegmentPose>, EditError> {
    let poses = corrected_poses(setup, at, corrections)?;
    Ok(setup
        .protocol
        .segments()
        .iter()
        .map(|&segment| {
            let corrected = corrections
                .iter()
                .any(|(i, _)| setup.patches.get(*i).is_some_and(|p| p.segment == segment));
            let image_from_reference = if corrected {
                segment_from_reference(setup, &poses, segment)
            } else {
                at.segments
                    .iter()
                    .find(|s| s.segment == segment)
                    .and_then(|s| s.image_from_reference)
            };
            SegmentPose {
                segment,
                image_from_reference,
            }
        })
        .collect())
}

/// The patch poses that put `segment` at `image_from_reference` (a rigid motion from the
/// reference frame): every patch of the segment carried from its reference pose. These are
/// the corrections of a segment moved as a whole (its axis dragged), so that
/// [`corrected_segment_poses`] and [`retrack_from`] give back exactly this pose.
pub fn segment_corrections(
    setup: &TrialSetup,
    segment: Segment,
    image_from_reference: RigidTransform,
) -> Vec<(usize, Pose)> {
    setup
        .patches
        .iter()
        .enumerate()
        .filter(|(_, p)| p.segment == segment)
        .map(|(i, p)| {
            (
                i,
                image_from_reference.apply_pose(Pose {
                    center: p.center,
                    angle_deg: p.angle_deg,
                }),
            )
        })
        .collect()
}

/// The rotation by `angle_deg` about `pivot` (image pixels), as a rigid transform.
pub fn rotation_about(pivot: ImagePoint, angle_deg: f64) -> RigidTransform {
    let (s, c) = angle_deg.to_radians().sin_cos();
    RigidTransform {
        angle_deg,
        tx_px: pivot.x - (c * pivot.x - s * pivot.y),
        ty_px: pivot.y - (s * pivot.x + c * pivot.y),
    }
}

/// The patch's reference pose (for a frame that holds no row for it).
fn reference_pose(setup: &TrialSetup, patch: usize) -> Pose {
    setup.patches.get(patch).map_or(
        Pose {
            center: ImagePoint::new(0.0, 0.0),
            angle_deg: 0.0,
        },
        |p| Pose {
            center: p.center,
            angle_deg: p.angle_deg,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::WalkingDirection;
    use std::ops::ControlFlow;

    use crate::job::ignore_progress;
    use crate::kinematics::{Angle, Protocol};
    use crate::tracking::test_util::{Lcg, Texture};
    use crate::tracking::{PatchRole, PatchSpec};
    use crate::video::MemorySource;
    use image::{Rgb, RgbImage};

    /// A knee: a textured thigh fixed, a textured shank hinged at (80, 70) turning by
    /// `knee_deg(f)` each frame. Texture moves rigidly with each segment.
    fn knee_clip(frames: usize, knee_deg: impl Fn(usize) -> f64) -> MemorySource {
        let mut rng = Lcg::new(7);
        let thigh = Texture::new(&mut rng, 160.0, 220, 120.0);
        let shank = Texture::new(&mut rng, 160.0, 220, 120.0);
        let hinge = (80.0, 70.0);
        let images = (0..frames)
            .map(|f| {
                let (s, c) = knee_deg(f).to_radians().sin_cos();
                RgbImage::from_fn(160, 150, |x, y| {
                    let (x, y) = (f64::from(x), f64::from(y));
                    let v = if y < hinge.1 {
                        thigh.at(x, y)
                    } else {
                        // Rotate back into the shank's reference texture.
                        let (dx, dy) = (x - hinge.0, y - hinge.1);
                        shank.at(hinge.0 + c * dx + s * dy, hinge.1 - s * dx + c * dy)
                    };
                    let v = v as u8;
                    Rgb([v, v, v])
                })
            })
            .collect();
        MemorySource::new(images, 25.0)
    }

    fn knee_setup() -> TrialSetup {
        let lm = |x, y| ImagePoint::new(x, y);
        let patch = |segment, center: ImagePoint| PatchSpec {
            segment,
            role: PatchRole::Main,
            center,
            size_px: [30, 30],
            angle_deg: 0.0,
            backup: false,
            late: false,
        };
        TrialSetup {
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 9),
            landmarks: [
                ("GT".to_owned(), lm(80.0, 5.0)),
                ("LE".to_owned(), lm(80.0, 65.0)),
                ("HF".to_owned(), lm(80.0, 75.0)),
                ("LM".to_owned(), lm(80.0, 140.0)),
            ]
            .into_iter()
            .collect(),
            patches: vec![
                patch(Segment::Thigh, lm(80.0, 35.0)),
                patch(Segment::Shank, lm(80.0, 105.0)),
            ],
        }
    }

    fn knee(run: &TrackingRun, frame: usize) -> f64 {
        run.frames
            .iter()
            .find(|f| f.frame == frame)
            .and_then(|f| {
                f.angles
                    .iter()
                    .find(|a| a.angle == Angle::KneeFlexion)
                    .and_then(|a| a.value_deg)
            })
            .expect("knee angle measured")
    }

    #[test]
    fn compose_applies_right_then_left() {
        let a = RigidTransform {
            angle_deg: 90.0,
            tx_px: 1.0,
            ty_px: 0.0,
        };
        let b = RigidTransform {
            angle_deg: 0.0,
            tx_px: 0.0,
            ty_px: 2.0,
        };
        let p = ImagePoint::new(3.0, 0.0);
        let direct = a.apply(b.apply(p));
        let composed = compose(a, b).apply(p);
        assert!((direct.x - composed.x).abs() < 1e-12 && (direct.y - composed.y).abs() < 1e-12);
    }

    #[test]
    fn retrack_with_the_true_pose_keeps_earlier_frames_and_the_known_angles() {
        // The shank turns 2 degrees per frame about the knee: the knee angle changes by 2 degrees
        // per frame (its sign follows the walking frame, taken from the first run).
        let mut source = knee_clip(10, |f| 2.0 * f as f64);
        let setup = knee_setup();
        let params = TrackerParams::default();
        let run = track_trial(&mut source, &setup, &params, &mut ignore_progress).expect("tracks");
        let k0 = knee(&run, 0);
        let k9 = knee(&run, 9);
        assert!(
            (k9 - k0).abs() > 15.0,
            "the clip flexes the knee: {k0} -> {k9}"
        );

        // Correct frame 5 with the true shank pose (hinge rotation of 10 degrees).
        let hinge = ImagePoint::new(80.0, 70.0);
        let angle = 10.0f64;
        let (s, c) = angle.to_radians().sin_cos();
        let rot = RigidTransform {
            angle_deg: angle,
            tx_px: hinge.x - (c * hinge.x - s * hinge.y),
            ty_px: hinge.y - (s * hinge.x + c * hinge.y),
        };
        let shank_pose = rot.apply_pose(Pose {
            center: setup.patches[1].center,
            angle_deg: 0.0,
        });
        let mut calls = 0;
        let edited = retrack_from(
            &mut source,
            &setup,
            &run,
            5,
            &[(1, shank_pose)],
            &params,
            &mut |_| {
                calls += 1;
                ControlFlow::Continue(())
            },
        )
        .expect("re-tracks");
        assert_eq!(calls, 5, "frames 5 to 9 re-tracked");
        assert_eq!(edited.frames.len(), 10);
        for f in 0..5 {
            assert_eq!(edited.frames[f], run.frames[f], "frame {f} kept");
        }
        let sign = (k9 - k0).signum();
        for f in 5..10 {
            let expected = k0 + sign * 2.0 * f as f64;
            let got = knee(&edited, f);
            assert!(
                (got - expected).abs() < 0.5,
                "frame {f}: knee {got}, expected {expected}"
            );
        }
    }

    #[test]
    fn a_wrong_correction_changes_the_angles_after_it_only() {
        let mut source = knee_clip(8, |f| 1.5 * f as f64);
        let setup = knee_setup();
        let params = TrackerParams::default();
        let run = track_trial(&mut source, &setup, &params, &mut ignore_progress).expect("tracks");
        // Frame 3's shank said to be turned 20 degrees more than it is: the re-tracked
        // frames must read about 20 degrees more knee flexion (same sign as the motion).
        let at3 = run.frames[3].patches[1].pose;
        let hinge = ImagePoint::new(80.0, 70.0);
        let extra = 20.0f64;
        let (s, c) = extra.to_radians().sin_cos();
        let rot = RigidTransform {
            angle_deg: extra,
            tx_px: hinge.x - (c * hinge.x - s * hinge.y),
            ty_px: hinge.y - (s * hinge.x + c * hinge.y),
        };
        let wrong = rot.apply_pose(at3);
        let edited = retrack_from(
            &mut source,
            &setup,
            &run,
            3,
            &[(1, wrong)],
            &params,
            &mut ignore_progress,
        )
        .expect("re-tracks");
        let d3 = knee(&edited, 3) - knee(&run, 3);
        assert!(
            (d3.abs() - 20.0).abs() < 0.5,
            "frame 3 moved by {d3} degrees"
        );
        for f in 0..3 {
            assert_eq!(knee(&edited, f), knee(&run, f));
        }
        for f in 4..8 {
            let d = knee(&edited, f) - knee(&run, f);
            assert!(
                (d - d3).abs() < 0.5,
                "frame {f} moved by {d}, frame 3 by {d3}"
            );
        }
    }

    #[test]
    fn a_segment_moved_as_a_whole_gives_its_pose_back_and_re_tracks_from_it() {
        let mut source = knee_clip(8, |f| 1.5 * f as f64);
        let setup = knee_setup();
        let params = TrackerParams::default();
        let run = track_trial(&mut source, &setup, &params, &mut ignore_progress).expect("tracks");
        let at3 = &run.frames[3];
        let tracked = corrected_segment_poses(&setup, at3, &[]).expect("poses");
        assert_eq!(tracked, at3.segments, "no correction: the tracked poses");
        // The shank's axis turned 12 degrees about its proximal end (HF) on frame 3.
        let shank = tracked[1].image_from_reference.expect("shank tracked");
        let hf = shank.apply(setup.landmarks["HF"]);
        let moved = compose(rotation_about(hf, 12.0), shank);
        let corrections = segment_corrections(&setup, Segment::Shank, moved);
        assert_eq!(corrections.len(), 1, "the shank's one patch");
        let poses = corrected_segment_poses(&setup, at3, &corrections).expect("poses");
        let got = poses[1].image_from_reference.expect("shank pose");
        assert!((got.angle_deg - moved.angle_deg).abs() < 1e-9);
        assert!((got.tx_px - moved.tx_px).abs() < 1e-6 && (got.ty_px - moved.ty_px).abs() < 1e-6);
        let hf_after = got.apply(setup.landmarks["HF"]);
        assert!(hf_after.to(hf).length_px() < 1e-6, "the pivot stays");
        assert_eq!(poses[0], tracked[0], "the thigh is untouched");
        let knee_at = |poses: &[SegmentPose]| {
            angles_from_segments(&setup, poses)[0]
                .value_deg
                .expect("knee")
        };
        let d = knee_at(&poses) - knee_at(&tracked);
        assert!(
            (d.abs() - 12.0).abs() < 1e-6,
            "the knee moved by {d} degrees"
        );
        // Re-tracked from there: frame 3 reads exactly the corrected angle, later frames the
        // same offset.
        let edited = retrack_from(
            &mut source,
            &setup,
            &run,
            3,
            &corrections,
            &params,
            &mut ignore_progress,
        )
        .expect("re-tracks");
        assert!((knee(&edited, 3) - knee_at(&poses)).abs() < 0.05);
        for f in 4..8 {
            let df = knee(&edited, f) - knee(&run, f);
            assert!(
                (df - d).abs() < 0.5,
                "frame {f} moved by {df}, frame 3 by {d}"
            );
        }
    }

    #[test]
    fn bad_corrections_are_refused() {
        let mut source = knee_clip(4, |_| 0.0);
        let setup = knee_setup();
        let params = TrackerParams::default();
        let run = track_trial(&mut source, &setup, &params, &mut ignore_progress).expect("tracks");
        let pose = run.frames[1].patches[0].pose;
        assert!(matches!(
            retrack_from(
                &mut source,
                &setup,
                &run,
                7,
                &[],
                &params,
                &mut ignore_progress
            ),
            Err(EditError::FrameNotTracked { frame: 7, .. })
        ));
        assert!(matches!(
            retrack_from(
                &mut source,
                &setup,
                &run,
                1,
                &[(5, pose)],
                &params,
                &mut ignore_progress
            ),
            Err(EditError::NoSuchPatch { patch: 5, .. })
        ));
        assert!(matches!(
            retrack_from(&mut source, &setup, &run, 1, &[], &params, &mut |_| {
                ControlFlow::Break(())
            }),
            Err(EditError::Tracking(TrackError::Cancelled))
        ));
    }
}
