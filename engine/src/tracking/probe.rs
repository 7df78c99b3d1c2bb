//! Suggested patches checked against the frames beside the reference frame: a patch the
//! program placed on something in front of its segment (the arm swinging past the thigh or the
//! pelvis) moves with that thing, not with the segment.
//!
//! Each suggested patch, and copies of it slid along its segment's axis, is followed through a
//! few frames either side of the reference frame on its own. From the shank (which nothing
//! crosses in a side view) outwards along the chain, a segment's candidates are kept where
//! they carry the joint with the segment already settled (`LE` for the thigh, `GT` for the
//! pelvis, `LM` for a foot, `VM` for a forefoot) where that segment carries it. A patch whose
//! own place fails and a slid copy passes moves there; one with no copy that passes is dropped
//! while the segment keeps another. Candidates followed through every frame are tried first;
//! where none of a segment's passes, those lost on the way (covered from some frame on, in one
//! direction of time) are judged on the frames they were followed in, and where those kept
//! are all lost in the same frames, one more patch goes where a passing candidate is seen in
//! them. No two of a segment's patches are moved onto overlapping places. A segment none of
//! whose candidates passes keeps its patches as they were (the check cannot tell).

use rayon::prelude::*;

use crate::geometry::ImagePoint;
use crate::kinematics::Segment;

use super::ncc::Template;
use super::search::{sample_patch, search_patch, Pose, SearchParams, SearchScratch};
use super::tracker::{fit_rigid, PatchSpec, RigidTransform, TrialSetup};
use super::FloatImage;

/// Frames followed on either side of the reference frame.
pub const PROBE_FRAMES: usize = 6;

/// Slides of a patch's copies along its segment's axis, as fractions of the axis length.
const SLIDE_FRACTIONS: [f64; 7] = [0.0, -0.15, 0.15, -0.3, 0.3, -0.45, 0.45];

/// A copy's centre stays within this span of its axis, as fractions of its length from the
/// proximal (or posterior) landmark.
const ALONG_SPAN: (f64, f64) = (0.15, 0.85);

/// The pelvis's joint (`GT`) lies below its line, not at either end: its copies may go to
/// the ends of the line and a little past them (where the iliac crests are, clear of an arm
/// hanging across the middle).
const PELVIS_ALONG_SPAN: (f64, f64) = (-0.1, 1.1);

/// A segment whose patches were each lost on the way gets one more where a candidate is seen
/// in at least this many of the probed frames they are all lost in: a suggested pelvis patch
/// at the rear end, the only place seen after the reference frame (the arm over the rest),
/// was covered two frames before it, and the hip was lost on 30 of 60 frames; with a second
/// at the front end, seen before, on none (`--side left` render, hip 0.46 -> 0.20 deg |Δ|;
/// of the 47 lower-limb/knee/ankle renders one other changed, its hip |Δ| 0.09 -> 0.16 deg).
const MIN_FILLED_FRAMES: usize = 2;

/// A patch with fewer of its pixels on the reference frame's silhouette is matched whole.
const MIN_KEPT_FRACTION: f64 = 0.3;

/// A candidate that scores under this in any probed frame is not followed (at 0.6 the ends
/// of a pelvis under JPEG 70, noise and drifting light, at 0.56-0.58, were not).
const MIN_PROBE_SCORE: f64 = 0.5;

/// A candidate carries the joint with its settled neighbour within this many pixels of where
/// the neighbour carries it, plus [`JOINT_TOLERANCE_FRACTION`] of its axis length.
const JOINT_TOLERANCE_PX: f64 = 3.0;
const JOINT_TOLERANCE_FRACTION: f64 = 0.03;

/// Chain joints walked outwards from the shank: `(settled, next, landmark)`.
const OUTWARDS: &[(Segment, Segment, &str)] = &[
    (Segment::Shank, Segment::Thigh, "LE"),
    (Segment::Thigh, Segment::Pelvis, "GT"),
    (Segment::Shank, Segment::Foot, "LM"),
    (Segment::Shank, Segment::Rearfoot, "LM"),
    (Segment::Rearfoot, Segment::Forefoot, "VM"),
];

/// A candidate patch followed through the probed frames.
struct Followed {
    /// Index of the suggested patch it is a copy of.
    of: usize,
    spec: PatchSpec,
    /// Per probed frame (in the order given), the motion from the reference frame; `None`
    /// from where it was lost in its direction of time.
    motions: Vec<Option<RigidTransform>>,
}

/// `spec` followed from `reference` through `frames` (each sequence starting next to the
/// reference frame and moving away from it), each sequence up to the first frame where it
/// scores under [`MIN_PROBE_SCORE`] (something covers it there, or it was never on anything
/// that moves as one); `None` where it cannot be sampled or is followed through under half
/// of the frames.
fn follow(
    reference: &FloatImage,
    mask: Option<&FloatImage>,
    sequences: &[&[FloatImage]],
    spec: &PatchSpec,
    params: &SearchParams,
    scratch: &mut SearchScratch,
) -> Option<Vec<Option<RigidTransform>>> {
    follow_scoring(
        reference,
        mask,
        sequences,
        spec,
        params,
        MIN_PROBE_SCORE,
        scratch,
    )
}

/// [`follow`], lost where it scores under `min_score`.
fn follow_scoring(
    reference: &FloatImage,
    mask: Option<&FloatImage>,
    sequences: &[&[FloatImage]],
    spec: &PatchSpec,
    params: &SearchParams,
    min_score: f64,
    scratch: &mut SearchScratch,
) -> Option<Vec<Option<RigidTransform>>> {
    let [w, h] = spec.size_px;
    let start = Pose {
        center: spec.center,
        angle_deg: spec.angle_deg,
    };
    let mut sample = FloatImage::new(w, h);
    sample_patch(reference, start, w, h, &mut sample);
    // As the tracker matches it: on the subject's pixels where the patch straddles its edge.
    let keep = mask.and_then(|mask| {
        let mut m = FloatImage::new(w, h);
        sample_patch(mask, start, w, h, &mut m);
        let keep: Vec<bool> = m.as_raw().iter().map(|&v| v >= 128.0).collect();
        let kept = keep.iter().filter(|&&k| k).count() as f64 / keep.len().max(1) as f64;
        (MIN_KEPT_FRACTION..0.98).contains(&kept).then_some(keep)
    });
    let template = match keep {
        Some(keep) => Template::with_mask(&sample, &keep).ok()?,
        None => Template::new(&sample).ok()?,
    };
    let mut motions = Vec::new();
    for frames in sequences {
        let mut pose = Some(start);
        for frame in frames.iter() {
            pose = pose.and_then(|p| {
                let m = search_patch(frame, &template, p, params, scratch).ok()?;
                (m.score >= min_score).then_some(m.pose)
            });
            motions.push(pose.map(|p| motion_between(start, p)));
        }
    }
    let followed = motions.iter().flatten().count();
    (2 * followed >= motions.len()).then_some(motions)
}

/// The rigid motion taking pose `from` onto pose `to`.
fn motion_between(from: Pose, to: Pose) -> RigidTransform {
    let angle_deg = to.angle_deg - from.angle_deg;
    let (s, c) = angle_deg.to_radians().sin_cos();
    RigidTransform {
        angle_deg,
        tx_px: to.center.x - (c * from.center.x - s * from.center.y),
        ty_px: to.center.y - (s * from.center.x + c * from.center.y),
    }
}

/// The segment's axis in the reference frame: its two landmarks and its length, when at
/// least 8 px.
fn axis_of(setup: &TrialSetup, segment: Segment) -> Option<(ImagePoint, ImagePoint, f64)> {
    let axis = setup
        .protocol
        .axes()
        .iter()
        .find(|a| a.segment == segment)?;
    let a = *setup.landmarks.get(axis.from)?;
    let b = *setup.landmarks.get(axis.to)?;
    let length = a.to(b).length_px();
    (length >= 8.0).then_some((a, b, length))
}

/// `p` and its copies slid along its segment's axis by [`SLIDE_FRACTIONS`], those that stay
/// within [`ALONG_SPAN`] ([`PELVIS_ALONG_SPAN`] for the pelvis); `p` first.
fn slid_copies(setup: &TrialSetup, p: &PatchSpec) -> Vec<PatchSpec> {
    let Some((a, b, length)) = axis_of(setup, p.segment) else {
        return vec![p.clone()];
    };
    let (ux, uy) = ((b.x - a.x) / length, (b.y - a.y) / length);
    let along = (p.center.x - a.x) * ux + (p.center.y - a.y) * uy;
    let span = if p.segment == Segment::Pelvis {
        PELVIS_ALONG_SPAN
    } else {
        ALONG_SPAN
    };
    SLIDE_FRACTIONS
        .iter()
        .filter(|&&f| f == 0.0 || (span.0..=span.1).contains(&(along / length + f)))
        .map(|&f| {
            let d = f * length;
            let mut c = p.clone();
            c.center = ImagePoint::new(p.center.x + d * ux, p.center.y + d * uy);
            c
        })
        .collect()
}

/// Where backup patches on the pelvis may be centred, as fractions of its axis length: from
/// [`PELVIS_BACKUP_ALONG`]`.0` to `.1` along it from its first landmark, and from 0 to
/// [`PELVIS_BACKUP_ACROSS`] across it, away from the hip joint (where the thigh overlaps the
/// pelvis), in steps of 0.1. Wider (to 1.2 and 0.2) put a child's pelvis backup on its edge:
/// child crouch hip 0.45° → 0.97°.
const PELVIS_BACKUP_ALONG: (f64, f64) = (-0.2, 1.1);
const PELVIS_BACKUP_ACROSS: f64 = 0.1;

/// Where a backup patch for candidate `p` may go, nearest first: its slid copies
/// ([`slid_copies`]) and, on the pelvis, copies over the whole of it
/// ([`PELVIS_BACKUP_ALONG`], [`PELVIS_BACKUP_ACROSS`]).
fn candidate_places(setup: &TrialSetup, p: &PatchSpec) -> Vec<PatchSpec> {
    let mut places = slid_copies(setup, p);
    if p.segment != Segment::Pelvis {
        return places;
    }
    let (Some((a, b, length)), Some(&gt)) = (axis_of(setup, p.segment), setup.landmarks.get("GT"))
    else {
        return places;
    };
    let (amin, amax) = PELVIS_BACKUP_ALONG;
    let (ux, uy) = ((b.x - a.x) / length, (b.y - a.y) / length);
    // The normal to the pelvis line pointing away from the hip joint.
    let side = if (gt.x - a.x) * -uy + (gt.y - a.y) * ux > 0.0 {
        -1.0
    } else {
        1.0
    };
    let (nx, ny) = (-uy * side, ux * side);
    let mut grid: Vec<(f64, PatchSpec)> = Vec::new();
    let steps_along = ((amax - amin) / 0.1).round() as i32;
    let steps_across = (PELVIS_BACKUP_ACROSS / 0.1).round() as i32;
    for i in 0..=steps_along {
        for j in 0..=steps_across {
            let (f, g) = (amin + f64::from(i) * 0.1, f64::from(j) * 0.1);
            let centre = ImagePoint::new(
                a.x + f * length * ux + g * length * nx,
                a.y + f * length * uy + g * length * ny,
            );
            let mut c = p.clone();
            c.center = centre;
            grid.push((p.center.to(centre).length_px(), c));
        }
    }
    grid.sort_by(|x, y| x.0.total_cmp(&y.0));
    places.extend(grid.into_iter().map(|(_, c)| c));
    places
}

/// A backup patch, and the operator's patches it is compared with, score at least this in
/// every probed frame they are compared in (an operator's patch is followed up to the frame
/// something covers it).
const MIN_BACKUP_SCORE: f64 = 0.8;

/// A backup patch's centre and corners stay within this many pixels of where its segment's
/// operator patches carry them, in every probed frame both are followed in.
const BACKUP_TOLERANCE_PX: f64 = 1.5;

/// The least number of probed frames a backup patch is compared in, and of those, the least
/// number it is compared in with its own segment's operator patches (the others by a joint).
const MIN_BACKUP_FRAMES: usize = 4;
const MIN_BACKUP_RIGID_FRAMES: usize = 2;

/// Per segment the arm swings over, this many backup patches more, each the passing place
/// farthest from the segment's patches already placed (beside the nearest passing copy of
/// each candidate). Two on the thigh: a child's knee 82–83 → 90 of 90 frames on three renders
/// (crouch RMSD 0.26 → 0.21°, R→L 0.90 → 0.56°), the hip 62 → 67 of 90 on two; one gave the
/// same coverage, on the shank and foot none passed.
const FARTHEST_BACKUPS: &[(Segment, usize)] = &[(Segment::Pelvis, 2), (Segment::Thigh, 2)];

/// A backup patch covers at most this fraction of its area with any other patch.
pub const MAX_BACKUP_OVERLAP_FRACTION: f64 = 0.2;

/// Backup patches for the operator's `setup.patches`, marked [`PatchSpec::backup`]: copies of
/// the program's `candidates` (its own suggestion) on a segment the operator placed patches
/// on ([`candidate_places`]) that move as the operator's patches of that segment move through the
/// probed frames (centre and corners within [`BACKUP_TOLERANCE_PX`] of where the operator's
/// patches carry them, both scoring [`MIN_BACKUP_SCORE`] or more), where those are covered
/// carry the joint shared with a neighbour the operator placed patches on where the neighbour's
/// patches carry it (within [`JOINT_TOLERANCE_PX`] + [`JOINT_TOLERANCE_FRACTION`] of the axis),
/// are compared in at least [`MIN_BACKUP_FRAMES`] frames ([`MIN_BACKUP_RIGID_FRAMES`] with
/// their own segment), and lie clear of every other patch (at most
/// [`MAX_BACKUP_OVERLAP_FRACTION`] of their area on one). Per candidate, the nearest such copy;
/// then on the segments of [`FARTHEST_BACKUPS`], the farthest from the segment's patches. The
/// operator's patches are the truth here: a candidate on an arm hanging in front of the pelvis
/// moves with the arm and is left out. `reference`, `mask`, `before` and `after` as for
/// [`keep_patches_moving_with_their_segment`].
pub fn backup_patches(
    setup: &TrialSetup,
    candidates: &[PatchSpec],
    reference: &FloatImage,
    mask: Option<&FloatImage>,
    before: &[FloatImage],
    after: &[FloatImage],
    params: &SearchParams,
) -> Vec<PatchSpec> {
    let sequences: Vec<&[FloatImage]> = [before, after]
        .into_iter()
        .filter(|s| !s.is_empty())
        .collect();
    if sequences.is_empty() {
        return Vec::new();
    }
    let frames = before.len() + after.len();
    let follow_all = |specs: Vec<(usize, PatchSpec)>| -> Vec<Followed> {
        specs
            .into_par_iter()
            .map_init(SearchScratch::default, |scratch, (of, spec)| {
                follow_scoring(
                    reference,
                    mask,
                    &sequences,
                    &spec,
                    params,
                    MIN_BACKUP_SCORE,
                    scratch,
                )
                .map(|motions| Followed { of, spec, motions })
            })
            .flatten()
            .collect()
    };
    let operators = follow_all(setup.patches.iter().cloned().enumerate().collect());
    // Covers at most MAX_BACKUP_OVERLAP_FRACTION of its area with an operator's patch or one
    // already chosen.
    let clear = |spec: &PatchSpec, chosen: &[PatchSpec]| clear_of(spec, setup, chosen);
    // Each candidate and its copies slid along the axis, nearest first, those clear of the
    // operator's patches (no other could be chosen).
    let followed = follow_all(
        candidates
            .iter()
            .filter(|c| setup.patches.iter().any(|p| p.segment == c.segment))
            .enumerate()
            .flat_map(|(i, c)| {
                candidate_places(setup, c)
                    .into_iter()
                    .filter(|copy| clear(copy, &[]))
                    .map(move |copy| (i, copy))
                    .collect::<Vec<_>>()
            })
            .collect(),
    );
    // Per probed frame, the motion of the segment's operator patches (fitted to their centres
    // and corners) where one of them was followed.
    let motion_of = |segment: Segment| -> Vec<Option<RigidTransform>> {
        (0..frames)
            .map(|k| {
                let pairs: Vec<(ImagePoint, ImagePoint, f64)> = operators
                    .iter()
                    .filter(|f| f.spec.segment == segment)
                    .filter_map(|f| Some((f, f.motions.get(k).copied().flatten()?)))
                    .flat_map(|(f, m)| {
                        f.spec
                            .points_at(f.spec.pose())
                            .map(|c| (c, m.apply(c), 1.0))
                    })
                    .collect();
                fit_rigid(&pairs)
            })
            .collect()
    };
    let truths: Vec<(Segment, Vec<Option<RigidTransform>>)> = {
        let mut segments: Vec<Segment> = setup.patches.iter().map(|p| p.segment).collect();
        segments.sort();
        segments.dedup();
        segments.into_iter().map(|s| (s, motion_of(s))).collect()
    };
    let truth_of = |segment: Segment| truths.iter().find(|(s, _)| *s == segment).map(|(_, t)| t);
    // The joints a segment shares with a neighbour the operator placed patches on.
    let joints_of = |segment: Segment| -> Vec<(ImagePoint, &Vec<Option<RigidTransform>>, f64)> {
        OUTWARDS
            .iter()
            .filter_map(|&(a, b, landmark)| {
                let other = if a == segment {
                    b
                } else if b == segment {
                    a
                } else {
                    return None;
                };
                let joint = *setup.landmarks.get(landmark)?;
                let length = axis_of(setup, segment).map_or(0.0, |(_, _, l)| l);
                let tolerance = JOINT_TOLERANCE_PX + JOINT_TOLERANCE_FRACTION * length;
                Some((joint, truth_of(other)?, tolerance))
            })
            .collect()
    };
    // A candidate is compared with its segment's operator patches where they are followed and,
    // where they are lost (e.g. under an arm), by the joint it shares with a neighbour whose
    // operator patches are followed.
    let moves_with_its_segment = |f: &Followed| {
        let Some(truth) = truth_of(f.spec.segment) else {
            return false;
        };
        let joints = joints_of(f.spec.segment);
        let (mut rigid, mut jointed) = (0, 0);
        for (k, m) in f.motions.iter().enumerate() {
            let Some(m) = m else { continue };
            if let Some(t) = &truth[k] {
                let off = f
                    .spec
                    .points_at(f.spec.pose())
                    .into_iter()
                    .map(|c| m.apply(c).to(t.apply(c)).length_px())
                    .fold(0.0f64, f64::max);
                if off > BACKUP_TOLERANCE_PX {
                    return false;
                }
                rigid += 1;
                continue;
            }
            for (joint, other, tolerance) in &joints {
                if let Some(o) = &other[k] {
                    if m.apply(*joint).to(o.apply(*joint)).length_px() > *tolerance {
                        return false;
                    }
                    jointed += 1;
                    break;
                }
            }
        }
        rigid >= MIN_BACKUP_RIGID_FRAMES && rigid + jointed >= MIN_BACKUP_FRAMES
    };
    let passing: Vec<&Followed> = followed
        .iter()
        .filter(|f| moves_with_its_segment(f))
        .collect();
    let mut chosen: Vec<PatchSpec> = Vec::new();
    // Per candidate on a limb, the first of its copies that passes and lies clear.
    let mut done: Vec<usize> = Vec::new();
    for f in passing.iter().filter(|f| f.spec.segment != Segment::Pelvis) {
        if !done.contains(&f.of) && clear(&f.spec, &chosen) {
            done.push(f.of);
            chosen.push(PatchSpec {
                backup: true,
                ..f.spec.clone()
            });
        }
    }
    // On the pelvis and the thigh, which the swinging arm covers, the passing places farthest
    // from the patches of the segment already placed, one after the other.
    let rounds = FARTHEST_BACKUPS
        .iter()
        .flat_map(|&(segment, n)| std::iter::repeat_n(segment, n));
    for segment in rounds {
        let places = passing
            .iter()
            .map(|f| &f.spec)
            .filter(|spec| spec.segment == segment && clear(spec, &chosen));
        let Some(spec) = farthest_from_placed(setup, &chosen, segment, places) else {
            continue;
        };
        chosen.push(PatchSpec {
            backup: true,
            ..spec.clone()
        });
    }
    chosen
}

/// Whether neither of `a` and `b` covers more than [`MAX_BACKUP_OVERLAP_FRACTION`] of its
/// area with the other.
fn apart(a: &PatchSpec, b: &PatchSpec) -> bool {
    overlap_fraction(a, b) <= MAX_BACKUP_OVERLAP_FRACTION
        && overlap_fraction(b, a) <= MAX_BACKUP_OVERLAP_FRACTION
}

/// Whether `spec` covers at most [`MAX_BACKUP_OVERLAP_FRACTION`] of its area with each of
/// `setup`'s patches and those `chosen` beside them.
fn clear_of(spec: &PatchSpec, setup: &TrialSetup, chosen: &[PatchSpec]) -> bool {
    setup
        .patches
        .iter()
        .chain(chosen)
        .all(|p| overlap_fraction(spec, p) <= MAX_BACKUP_OVERLAP_FRACTION)
}

/// Of `places`, the one whose centre lies farthest from the nearest centre of `segment`'s
/// patches in `setup` and `chosen` (the last of equals); `None` when there is none.
fn farthest_from_placed<'a>(
    setup: &TrialSetup,
    chosen: &[PatchSpec],
    segment: Segment,
    places: impl Iterator<Item = &'a PatchSpec>,
) -> Option<&'a PatchSpec> {
    let placed: Vec<ImagePoint> = setup
        .patches
        .iter()
        .chain(chosen)
        .filter(|p| p.segment == segment)
        .map(|p| p.center)
        .collect();
    places
        .map(|spec| {
            let d = placed
                .iter()
                .map(|c| c.to(spec.center).length_px())
                .fold(f64::INFINITY, f64::min);
            (d, spec)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, spec)| spec)
}

/// Per segment the arm swings over, this many late patches ([`PatchSpec::late`]). One on the
/// thigh as well lost the hip on 30 more frames of one child's crouch render and 16 of one
/// suggested right-to-left render (it gained on another: hip 1.30 → 1.03°).
const LATE_PATCHES: &[(Segment, usize)] = &[(Segment::Pelvis, 2)];

/// Late patches beside `setup.patches` (the operator's and the backups): on the segments of
/// [`LATE_PATCHES`] the operator placed patches on, copies of the program's `candidates` of
/// that segment ([`candidate_places`]) clear of every patch (at most
/// [`MAX_BACKUP_OVERLAP_FRACTION`] of their area on one), each the farthest from the
/// segment's patches already placed, marked [`PatchSpec::backup`] and [`PatchSpec::late`].
/// Their templates are taken while tracking, where their segment is well seen and they move
/// with it: a child's small pelvis whose rear the arm covers on the reference frame, and
/// whose front it covers half a stride later.
pub fn late_patches(setup: &TrialSetup, candidates: &[PatchSpec]) -> Vec<PatchSpec> {
    let mut chosen: Vec<PatchSpec> = Vec::new();
    let rounds = LATE_PATCHES
        .iter()
        .flat_map(|&(segment, n)| std::iter::repeat_n(segment, n));
    for segment in rounds {
        if !setup.patches.iter().any(|p| p.segment == segment) {
            continue;
        }
        let places: Vec<PatchSpec> = candidates
            .iter()
            .filter(|c| c.segment == segment)
            .flat_map(|c| candidate_places(setup, c))
            .filter(|c| clear_of(c, setup, &chosen))
            .collect();
        let Some(spec) = farthest_from_placed(setup, &chosen, segment, places.iter()) else {
            continue;
        };
        chosen.push(PatchSpec {
            backup: true,
            late: true,
            ..spec.clone()
        });
    }
    chosen
}

/// The fraction of `a`'s area that lies inside `b` (both rotated rectangles), sampled on an
/// 8×8 grid over `a`.
pub fn overlap_fraction(a: &PatchSpec, b: &PatchSpec) -> f64 {
    const N: usize = 8;
    let (s, c) = b.angle_deg.to_radians().sin_cos();
    let inside_b = |p: ImagePoint| {
        let (dx, dy) = (p.x - b.center.x, p.y - b.center.y);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        u.abs() <= f64::from(b.size_px[0]) / 2.0 && v.abs() <= f64::from(b.size_px[1]) / 2.0
    };
    let pose = a.pose();
    let (w, h) = (f64::from(a.size_px[0]), f64::from(a.size_px[1]));
    let hits = (0..N * N)
        .filter(|k| {
            let dx = ((k % N) as f64 + 0.5) / N as f64 - 0.5;
            let dy = ((k / N) as f64 + 0.5) / N as f64 - 0.5;
            inside_b(pose.point_at(dx * w, dy * h))
        })
        .count();
    hits as f64 / (N * N) as f64
}

/// Checks the trial's suggested patches against the frames beside the reference frame (see
/// the module docs) and moves or drops the ones that do not move with their segment.
/// `reference` is the reference frame, `mask` its foreground (0/255: patches are matched on
/// the subject's pixels, as the tracker matches them); `before` and `after` the frames before
/// it (nearest first) and after it. Returns how many patches were moved, dropped or added.
pub fn keep_patches_moving_with_their_segment(
    setup: &mut TrialSetup,
    reference: &FloatImage,
    mask: Option<&FloatImage>,
    before: &[FloatImage],
    after: &[FloatImage],
    params: &SearchParams,
) -> usize {
    let sequences: Vec<&[FloatImage]> = [before, after]
        .into_iter()
        .filter(|s| !s.is_empty())
        .collect();
    if sequences.is_empty() {
        return 0;
    }
    let axis_of = |segment: Segment| axis_of(setup, segment);
    // Every candidate of every patch, followed (on both cores).
    let jobs: Vec<(usize, PatchSpec)> = setup
        .patches
        .iter()
        .enumerate()
        .flat_map(|(i, p)| {
            candidate_places(setup, p)
                .into_iter()
                .map(move |c| (i, c))
                .collect::<Vec<_>>()
        })
        .collect();
    let followed: Vec<Followed> =
        jobs.into_par_iter()
            .map_init(SearchScratch::default, |scratch, (of, spec)| {
                follow(reference, mask, &sequences, &spec, params, scratch)
                    .map(|motions| Followed { of, spec, motions })
            })
            .flatten()
            .collect();
    let original = setup.patches.clone();
    let originals = |i: usize| followed.iter().find(|f| f.of == i && f.spec == original[i]);
    // What becomes of each patch: itself, a slid copy, or nothing.
    let mut outcome: Vec<Option<PatchSpec>> = original.iter().cloned().map(Some).collect();
    // Patches added to a segment after the one of its patches they are listed behind.
    let mut extra: Vec<(usize, PatchSpec)> = Vec::new();
    // Settled segments: the motions of their kept patches.
    let mut settled: Vec<(Segment, Vec<&[Option<RigidTransform>]>)> = Vec::new();
    let shank: Vec<&[Option<RigidTransform>]> = (0..original.len())
        .filter(|&i| original[i].segment == Segment::Shank)
        .filter_map(|i| originals(i).map(|f| f.motions.as_slice()))
        .collect();
    if shank.is_empty() {
        return 0;
    }
    settled.push((Segment::Shank, shank));
    for &(from, next, landmark) in OUTWARDS {
        let Some(joint) = setup.landmarks.get(landmark).copied() else {
            continue;
        };
        let Some(neighbour) = settled.iter().find(|s| s.0 == from).map(|s| s.1.clone()) else {
            continue;
        };
        let Some((_, _, length)) = axis_of(next) else {
            continue;
        };
        let mine: Vec<usize> = (0..original.len())
            .filter(|&i| original[i].segment == next)
            .collect();
        if mine.is_empty() {
            continue;
        }
        // Where the settled segment carries the joint in each probed frame it was followed.
        let frames = neighbour[0].len();
        let carried: Vec<Option<ImagePoint>> = (0..frames)
            .map(|k| {
                let at: Vec<ImagePoint> = neighbour
                    .iter()
                    .filter_map(|m| m[k].map(|m| m.apply(joint)))
                    .collect();
                let n = at.len() as f64;
                (n > 0.0).then(|| {
                    ImagePoint::new(
                        at.iter().map(|p| p.x).sum::<f64>() / n,
                        at.iter().map(|p| p.y).sum::<f64>() / n,
                    )
                })
            })
            .collect();
        let tolerance = JOINT_TOLERANCE_PX + JOINT_TOLERANCE_FRACTION * length;
        // The largest distance over the frames both were followed in; none unless they share
        // half of the frames.
        let gap = |f: &Followed| {
            let d: Vec<f64> = f
                .motions
                .iter()
                .zip(&carried)
                .filter_map(|(m, c)| Some(m.as_ref()?.apply(joint).to((*c)?).length_px()))
                .collect();
            if 2 * d.len() < frames {
                f64::INFINITY
            } else {
                d.into_iter().fold(0.0f64, f64::max)
            }
        };
        // Per patch of the segment: its own place if that passes, else the passing copy
        // followed in the most frames and, of those, the nearest the joint's track, clear of
        // the places the segment's patches before it took (three suggested pelvis patches,
        // tried, had all gone to the one copy at its rear end). Those followed through every
        // frame first; only where none of the segment's passes, those lost on the way (an arm
        // coming over the pelvis's end in one direction of time). Among those, the copy
        // nearest the joint's track had been one seen in 7 of the 12 frames where another
        // passing one was seen in 11: the hip of an adult's suggested setup was measured only
        // from 1 frame before the reference frame to 29 after, on 31 of 60 frames (RMSD
        // 1.35°; now on 60, 0.81°).
        let seen_in = |f: &Followed| f.motions.iter().filter(|m| m.is_some()).count();
        let choose = |whole: bool| -> Vec<Option<&Followed>> {
            let mut taken: Vec<&PatchSpec> = Vec::new();
            mine.iter()
                .map(|&i| {
                    let c = followed
                        .iter()
                        .filter(|f| f.of == i && f.motions.len() == frames)
                        .filter(|f| !whole || f.motions.iter().all(Option::is_some))
                        .filter(|f| taken.iter().all(|t| apart(&f.spec, t)))
                        .map(|f| (f, gap(f), f.spec == original[i]))
                        .filter(|&(_, g, _)| g <= tolerance)
                        .min_by(|a, b| {
                            b.2.cmp(&a.2)
                                .then(seen_in(b.0).cmp(&seen_in(a.0)))
                                .then(a.1.total_cmp(&b.1))
                        })
                        .map(|(f, _, _)| f);
                    if let Some(f) = c {
                        taken.push(&f.spec);
                    }
                    c
                })
                .collect()
        };
        let mut choice = choose(true);
        let mut partial = false;
        if choice.iter().all(Option::is_none) {
            choice = choose(false);
            partial = true;
        }
        if choice.iter().all(Option::is_none) {
            // Nothing passes: the check cannot tell; they stay as they were.
            let kept: Vec<&[Option<RigidTransform>]> = mine
                .iter()
                .filter_map(|&i| originals(i).map(|f| f.motions.as_slice()))
                .collect();
            if !kept.is_empty() {
                settled.push((next, kept));
            }
            continue;
        }
        let mut kept = Vec::new();
        for (&i, c) in mine.iter().zip(&choice) {
            outcome[i] = c.map(|f| f.spec.clone());
            if let Some(f) = c {
                kept.push(f.motions.as_slice());
            }
        }
        // Chosen among those lost on the way, the segment's patches may all be lost in the
        // same frames (the arm over the pelvis's rear before the reference frame): one more
        // patch, where a passing candidate clear of them is seen in most of those frames.
        if partial {
            let chosen: Vec<&Followed> = choice.iter().flatten().copied().collect();
            let unseen = |k: usize| chosen.iter().all(|f| f.motions[k].is_none());
            let best = followed
                .iter()
                .filter(|f| mine.contains(&f.of) && f.motions.len() == frames)
                .filter(|f| chosen.iter().all(|c| apart(&f.spec, &c.spec)))
                .map(|f| {
                    let fills = (0..frames)
                        .filter(|&k| unseen(k) && f.motions[k].is_some())
                        .count();
                    (f, fills, gap(f))
                })
                .filter(|&(_, fills, g)| fills >= MIN_FILLED_FRAMES && g <= tolerance)
                .max_by(|a, b| a.1.cmp(&b.1).then(b.2.total_cmp(&a.2)));
            if let Some((f, _, _)) = best {
                let last = *mine.last().expect("mine is not empty");
                extra.push((last, f.spec.clone()));
                kept.push(f.motions.as_slice());
            }
        }
        settled.push((next, kept));
    }
    let changed = outcome
        .iter()
        .zip(&original)
        .filter(|(o, p)| o.as_ref() != Some(p))
        .count()
        + extra.len();
    let mut patches = Vec::new();
    for (i, o) in outcome.into_iter().enumerate() {
        patches.extend(o);
        patches.extend(extra.iter().filter(|e| e.0 == i).map(|e| e.1.clone()));
    }
    setup.patches = patches;
    changed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::WalkingDirection;
    use crate::kinematics::Protocol;
    use crate::tracking::test_util::{Lcg, Texture};
    use crate::tracking::PatchRole;
    use std::collections::BTreeMap;

    const GT: (f64, f64) = (100.0, 40.0);
    const LE: (f64, f64) = (100.0, 160.0);

    /// A textured thigh hanging from GT and a shank from the knee, turning and walking
    /// forward, frame `k` from the reference; with `arm`, a textured bar over the upper thigh
    /// moving the other way.
    fn frame(k: f64, arm: bool) -> FloatImage {
        frame_covered(k, arm, &|_, _| false)
    }

    /// [`frame`], with a plain board (grey 200) over the pixels where `board(px, py)`.
    fn frame_covered(k: f64, arm: bool, board: &dyn Fn(f64, f64) -> bool) -> FloatImage {
        let mut rng = Lcg::new(7);
        let thigh = Texture::new(&mut rng, 200.0, 400, 120.0);
        let shank = Texture::new(&mut rng, 300.0, 600, 110.0);
        let arm_texture = Texture::new(&mut rng, 200.0, 400, 140.0);
        let wall = Texture::new(&mut rng, 300.0, 900, 90.0);
        let walk = 3.0 * k;
        let (thigh_deg, knee_deg) = (0.8 * k, -1.2 * k);
        // Body coordinates of a scene point: the turn by `deg` about `pivot` undone.
        let body = |x: f64, y: f64, pivot: (f64, f64), deg: f64| {
            let (s, c) = (-deg).to_radians().sin_cos();
            let (dx, dy) = (x - pivot.0, y - pivot.1);
            (pivot.0 + c * dx - s * dy, pivot.1 + s * dx + c * dy)
        };
        // The knee, carried by the thigh.
        let knee = {
            let (s, c) = thigh_deg.to_radians().sin_cos();
            let (dx, dy) = (LE.0 - GT.0, LE.1 - GT.1);
            (GT.0 + c * dx - s * dy, GT.1 + s * dx + c * dy)
        };
        FloatImage::from_fn(200, 300, |px, py| {
            let (px, py) = (f64::from(px), f64::from(py));
            // The leg walks forward by 3 px a frame; the arm swings back by 4.
            let (x, y) = (px - walk, py);
            let arm_x = 100.0 - 4.0 * k;
            let (tx, ty) = body(x, y, GT, thigh_deg);
            let (sx, sy) = body(x, y, knee, thigh_deg + knee_deg);
            let (sx, sy) = (sx - knee.0 + LE.0, sy - knee.1 + LE.1);
            let v = if board(px, py) {
                200.0
            } else if arm && (px - arm_x).abs() <= 12.0 && (45.0..100.0).contains(&py) {
                arm_texture.at(px - arm_x + 100.0, py)
            } else if (sx - 100.0).abs() <= 13.0 && (165.0..=290.0).contains(&sy) {
                shank.at(sx, sy)
            } else if (tx - 100.0).abs() <= 15.0 && (40.0..=165.0).contains(&ty) {
                thigh.at(tx, ty)
            } else {
                wall.at(px, py)
            };
            image::Luma([v as f32])
        })
    }

    fn setup() -> TrialSetup {
        let p = ImagePoint::new;
        let landmarks: BTreeMap<String, ImagePoint> = [
            ("GT", p(GT.0, GT.1)),
            ("LE", p(LE.0, LE.1)),
            ("HF", p(100.0, 165.0)),
            ("LM", p(100.0, 285.0)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let patch = |segment, role, x, y, size_px: [u32; 2]| PatchSpec {
            segment,
            role,
            center: p(x, y),
            size_px,
            angle_deg: 90.0,
            backup: false,
            late: false,
        };
        TrialSetup {
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 6,
            frame_range: (0, 12),
            landmarks,
            patches: vec![
                patch(Segment::Thigh, PatchRole::Front, 108.0, 70.0, [30, 12]),
                patch(Segment::Thigh, PatchRole::Rear, 92.0, 70.0, [30, 12]),
                patch(Segment::Shank, PatchRole::Main, 100.0, 225.0, [40, 16]),
            ],
        }
    }

    fn probe(arm: bool) -> (TrialSetup, usize) {
        let mut setup = setup();
        let reference = frame(0.0, arm);
        let before: Vec<FloatImage> = (1..=PROBE_FRAMES)
            .map(|k| frame(-(k as f64), arm))
            .collect();
        let after: Vec<FloatImage> = (1..=PROBE_FRAMES).map(|k| frame(k as f64, arm)).collect();
        let changed = keep_patches_moving_with_their_segment(
            &mut setup,
            &reference,
            None,
            &before,
            &after,
            &SearchParams::default(),
        );
        (setup, changed)
    }

    /// A patch followed until something covers it: its motions up to that frame in that
    /// direction of time, none after; the other direction whole. Covered in over half the
    /// frames, it is not followed at all.
    #[test]
    fn a_patch_is_followed_until_something_covers_it() {
        let mut rng = Lcg::new(3);
        let wall = Texture::new(&mut rng, 200.0, 900, 100.0);
        // The plane moves right by 2 px a frame; from `covered_from` on, frame k's patch
        // region (around (100, 100)) is hidden by a plain board.
        let frame = |k: f64, covered: bool| {
            FloatImage::from_fn(200, 200, |x, y| {
                let (x, y) = (f64::from(x), f64::from(y));
                let v = if covered && (x - 100.0 - 2.0 * k).abs() < 20.0 && (y - 100.0).abs() < 20.0
                {
                    200.0
                } else {
                    wall.at(x - 2.0 * k, y)
                };
                image::Luma([v as f32])
            })
        };
        let spec = PatchSpec {
            segment: Segment::Thigh,
            role: PatchRole::Main,
            center: ImagePoint::new(100.0, 100.0),
            size_px: [24, 16],
            angle_deg: 0.0,
            backup: false,
            late: false,
        };
        let reference = frame(0.0, false);
        let before: Vec<FloatImage> = (1..=6).map(|k| frame(-f64::from(k), false)).collect();
        let after: Vec<FloatImage> = (1..=6).map(|k| frame(f64::from(k), k >= 4)).collect();
        let mut scratch = SearchScratch::default();
        let params = SearchParams::default();
        let motions = follow(
            &reference,
            None,
            &[&before, &after],
            &spec,
            &params,
            &mut scratch,
        )
        .expect("followed through 9 of 12 frames");
        for (i, m) in motions.iter().enumerate() {
            let k = if i < 6 {
                -(i as f64 + 1.0)
            } else {
                i as f64 - 5.0
            };
            if i >= 9 {
                assert!(m.is_none(), "frame {k}: covered");
            } else {
                let m = m.expect("seen");
                let p = m.apply(spec.center);
                assert!((p.x - 100.0 - 2.0 * k).abs() < 0.2, "frame {k}: {p:?}");
                assert!((p.y - 100.0).abs() < 0.2, "frame {k}: {p:?}");
            }
        }
        let after: Vec<FloatImage> = (1..=6).map(|k| frame(f64::from(k), true)).collect();
        let before: Vec<FloatImage> = (1..=6).map(|k| frame(-f64::from(k), k >= 2)).collect();
        assert!(follow(
            &reference,
            None,
            &[&before, &after],
            &spec,
            &params,
            &mut scratch
        )
        .is_none());
    }

    /// With nothing in front of the leg the suggested patches stay as they are; with an arm
    /// over the upper thigh moving the other way, the thigh's patches slide down the thigh
    /// clear of it (or go), and the shank's stays.
    #[test]
    fn thigh_patches_under_a_moving_arm_slide_clear_of_it() {
        let (clear, changed) = probe(false);
        assert_eq!(changed, 0, "{:?}", clear.patches);
        assert_eq!(clear.patches, setup().patches);
        let (covered, changed) = probe(true);
        assert!(changed >= 1, "{:?}", covered.patches);
        let thigh: Vec<&PatchSpec> = covered
            .patches
            .iter()
            .filter(|p| p.segment == Segment::Thigh)
            .collect();
        assert!(!thigh.is_empty());
        for p in &thigh {
            // Clear of the arm (rows 45-100), half the patch's 30 px length below it.
            assert!(p.center.y >= 100.0 + 15.0 - 3.0, "{p:?}");
            assert!((p.center.x - 100.0).abs() < 12.0, "{p:?}");
        }
        let shank = covered
            .patches
            .iter()
            .find(|p| p.segment == Segment::Shank)
            .expect("shank");
        assert_eq!(shank, &setup().patches[2]);
    }

    /// Something comes over the lower thigh after the reference frame and over the upper
    /// thigh before it, so that no place on the thigh is seen in every probed frame: the
    /// thigh's one patch goes to the place seen after (or before) the reference frame, and a
    /// second patch goes to the place seen on the other side, where the first is covered.
    #[test]
    fn a_segment_seen_only_in_parts_gets_a_patch_for_each_direction_of_time() {
        // Forward from frame 2, rows 85-165 covered; backward from frame -2, rows 40-115.
        let at = |k: i32| {
            let k = f64::from(k);
            frame_covered(k, false, &move |_, py| {
                (k >= 2.0 && (85.0..165.0).contains(&py))
                    || (k <= -2.0 && (40.0..115.0).contains(&py))
            })
        };
        let n = PROBE_FRAMES as i32;
        let before: Vec<FloatImage> = (1..=n).map(|k| at(-k)).collect();
        let after: Vec<FloatImage> = (1..=n).map(at).collect();
        // The thigh's patches centred on these rows, 30 px along it.
        let probed = |rows: &[f64]| {
            let mut s = setup();
            let thigh = s.patches[0].clone();
            s.patches.retain(|p| p.segment != Segment::Thigh);
            for &y in rows {
                let mut p = thigh.clone();
                p.center = ImagePoint::new(100.0, y);
                s.patches.insert(0, p);
            }
            let changed = keep_patches_moving_with_their_segment(
                &mut s,
                &at(0),
                None,
                &before,
                &after,
                &SearchParams::default(),
            );
            assert!(s.patches.iter().any(|p| p.segment == Segment::Shank));
            let mut thigh: Vec<f64> = s
                .patches
                .iter()
                .filter(|p| p.segment == Segment::Thigh)
                .map(|p| {
                    assert!((p.center.x - 100.0).abs() < 1e-9, "{p:?}");
                    p.center.y
                })
                .collect();
            thigh.sort_by(f64::total_cmp);
            (thigh, changed)
        };
        // Slid by 0.3 of the 120 px thigh: rows 49-79 (clear after) and 121-151 (before).
        let (thigh, changed) = probed(&[100.0]);
        assert_eq!(thigh, vec![64.0, 136.0]);
        assert_eq!(changed, 2);
        // Two patches whose nearest passing copy is the same place (64) do not both go there:
        // the second takes the place seen before, and no third is needed.
        let (thigh, _) = probed(&[100.0, 118.0]);
        assert_eq!(thigh, vec![64.0, 136.0]);
    }

    /// Beside the operator's patch low on the thigh, the program's candidates are added where
    /// they, or their copies slid along the thigh, move as the operator's patch does and lie
    /// clear of it and of each other: with the arm swinging over the upper thigh, the candidate
    /// on the arm is added slid down clear of it (and the one half on the operator's patch, slid
    /// up, would then overlap it); the shank's is not compared with anything (the operator
    /// placed none there). Without the arm the upper-thigh candidate is added where it is, and
    /// the other slid up by 0.15 of the thigh, clear of the operator's patch.
    #[test]
    fn pelvis_backups_may_go_anywhere_on_the_pelvis_away_from_the_hip() {
        let p = ImagePoint::new;
        let mut lower = setup();
        lower.protocol = Protocol::LowerLimb;
        // PSIS → ASIS 60 px along +x, the hip below the line (+y in the image).
        for (k, v) in [("PSIS", p(40.0, 30.0)), ("ASIS", p(100.0, 30.0))] {
            lower.landmarks.insert(k.to_string(), v);
        }
        let pelvis = PatchSpec {
            segment: Segment::Pelvis,
            role: PatchRole::Main,
            center: p(75.0, 24.0),
            size_px: [20, 12],
            angle_deg: 0.0,
            backup: false,
            late: false,
        };
        let places = candidate_places(&lower, &pelvis);
        // Its slid copies first, then the grid nearest first.
        assert_eq!(places[0].center, pelvis.center);
        let grid = &places[slid_copies(&lower, &pelvis).len()..];
        assert_eq!(grid.len(), 14 * 2);
        for w in grid.windows(2) {
            assert!(
                pelvis.center.to(w[0].center).length_px()
                    <= pelvis.center.to(w[1].center).length_px() + 1e-9
            );
        }
        let (xs, ys): (Vec<f64>, Vec<f64>) = grid.iter().map(|c| (c.center.x, c.center.y)).unzip();
        let range = |v: &[f64]| {
            (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let (x0, x1) = range(&xs);
        let (y0, y1) = range(&ys);
        // Along: PSIS − 0.2 × 60 to PSIS + 1.1 × 60; across: on the line or 6 px above it.
        assert!(
            (x0 - 28.0).abs() < 1e-9 && (x1 - 106.0).abs() < 1e-9,
            "{x0} {x1}"
        );
        assert!(
            (y0 - 24.0).abs() < 1e-9 && (y1 - 30.0).abs() < 1e-9,
            "{y0} {y1}"
        );
        // A thigh patch gets only its slid copies.
        let thigh = &lower.patches[0];
        assert_eq!(
            candidate_places(&lower, thigh).len(),
            slid_copies(&lower, thigh).len()
        );
    }

    #[test]
    fn backup_patches_are_the_candidates_moving_with_the_operator_s_patches() {
        let p = ImagePoint::new;
        let patch = |segment, x, y| PatchSpec {
            segment,
            role: PatchRole::Main,
            center: p(x, y),
            size_px: [24, 12],
            angle_deg: 90.0,
            backup: false,
            late: false,
        };
        let mut operator = setup();
        operator.patches = vec![patch(Segment::Thigh, 100.0, 145.0)];
        let candidates = vec![
            patch(Segment::Thigh, 100.0, 70.0),
            patch(Segment::Thigh, 100.0, 141.0),
            patch(Segment::Shank, 100.0, 225.0),
        ];
        let reference = frame(0.0, true);
        let before: Vec<FloatImage> = (1..=PROBE_FRAMES)
            .map(|k| frame(-(k as f64), true))
            .collect();
        let after: Vec<FloatImage> = (1..=PROBE_FRAMES).map(|k| frame(k as f64, true)).collect();
        let backups = backup_patches(
            &operator,
            &candidates,
            &reference,
            None,
            &before,
            &after,
            &SearchParams::default(),
        );
        assert_eq!(backups.len(), 1, "{backups:?}");
        let b = &backups[0];
        assert!(b.backup && b.segment == Segment::Thigh);
        // The arm covers rows 45-100; the operator's patch rows 139-151.
        assert!(b.center.x == 100.0 && b.center.y - 6.0 >= 100.0 && b.center.y + 6.0 < 139.0);
        // Without the arm the upper-thigh candidate moves with the thigh and is added too.
        let plain = |k: f64| frame(k, false);
        let before: Vec<FloatImage> = (1..=PROBE_FRAMES).map(|k| plain(-(k as f64))).collect();
        let after: Vec<FloatImage> = (1..=PROBE_FRAMES).map(|k| plain(k as f64)).collect();
        let backups = backup_patches(
            &operator,
            &candidates,
            &plain(0.0),
            None,
            &before,
            &after,
            &SearchParams::default(),
        );
        let centres: Vec<ImagePoint> = backups.iter().map(|b| b.center).collect();
        assert_eq!(centres, vec![p(100.0, 70.0), p(100.0, 123.0)]);
    }
}
