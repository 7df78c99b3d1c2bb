//! The trial tracker: every patch through every frame, segment poses, joint angles.
//!
//! From the reference frame the tracker goes forward to the last frame of the range, then
//! backward from the reference frame to the first, each pass starting afresh from the
//! reference poses. In each frame, for each patch:
//! 1. the pose is predicted by carrying the patch's reference pose with its segment's last
//!    pose, extrapolated at constant velocity from the two frames before;
//! 2. [`search_patch`] finds the patch around the prediction, in a window that doubles (up to
//!    [`TrackerParams::max_search_radius_px`]) for every frame in a row whose score was below
//!    [`TrackerParams::widen_below_score`];
//! 3. the [`TemplatePolicy`] decides what it is matched against and when the template changes;
//! 4. a patch scoring below [`TrackerParams::min_score`] is inactive (occluded, lost), and so
//!    is one that has settled on the static background ([`BackgroundCheck`]), unless its
//!    segment, seen by no other patch, stays hinged at a seen neighbour's joint.
//!
//! A segment's pose is the rigid transform (rotation + translation) from the reference frame
//! that best fits, by score-weighted least squares, the centres and corners of its active
//! patches; a segment with no active patch has no pose, its angles are `None` and the frame's
//! quality is 0. Segment axes are the protocol's landmark pairs in the reference frame carried
//! by the segment's pose; angles follow the spec ([`crate::kinematics`]).

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use image::GrayImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::{theta_deg, walk_from_image, wrap_deg, ImagePoint, WalkingDirection};
use crate::job::{Progress, ProgressFn};
use crate::kinematics::{Angle, Protocol, Segment, SegmentThetas};
use crate::segmentation::mog::sampled_frames;
use crate::segmentation::{background_from_source, temporal_median_gray, MogModel, MogParams};
use crate::video::{luma_bt601, FrameSource};

use super::ncc::Template;
use super::occlusion::{cell_index, cell_scores, CellCheck};
use super::search::{
    lk_refine, sample_patch, search_patch, Match, Pose, SearchParams, SearchScratch,
};
use super::{float_from_gray, float_luma_from_rgb, FloatImage, TrackError};

pub use crate::io::session::PatchRole;

/// A patch placed on the reference frame, as in a session file's `patches`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchSpec {
    /// The segment it moves with.
    pub segment: Segment,
    /// Front, rear or main.
    pub role: PatchRole,
    /// Centre in the reference frame, image pixels.
    pub center: ImagePoint,
    /// Width and height, pixels.
    #[serde(rename = "size")]
    pub size_px: [u32; 2],
    /// Orientation in the reference frame, degrees (sense as in [`Pose`]).
    pub angle_deg: f64,
    /// A patch the program added beside the operator's ([`crate::pipeline::add_backup_patches`]);
    /// tracked as the others are.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub backup: bool,
    /// A backup whose template is not the reference frame's (something covers its place
    /// there, e.g. the arm over the rear of the pelvis) but is taken during tracking, in each
    /// direction of time, once its segment is well seen and its place has moved with the
    /// segment for [`BIRTH_FRAMES`] frames ([`crate::tracking::probe::late_patches`]). Until
    /// then it is not matched: score 0, inactive.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub late: bool,
}

impl PatchSpec {
    /// Its pose in the reference frame.
    pub fn pose(&self) -> Pose {
        Pose {
            center: self.center,
            angle_deg: self.angle_deg,
        }
    }

    /// The centre and the four corners of the patch placed at `pose`, in that order: the
    /// points a segment's rigid fit uses.
    pub fn points_at(&self, pose: Pose) -> [ImagePoint; 5] {
        self.diagonal_points_at(pose, 1.0)
    }

    /// The points a segment's rigid fit uses for this patch placed at `pose`: its centre and
    /// four points on its diagonals whose spread about the centre is the patch's own (the
    /// second moments of a uniform rectangle, `w²/12` and `h²/12`), so that the fit weighs the
    /// patch's orientation as its pixels measure it. A match places a patch with some error
    /// `σ` and turns it with about `σ / √((w² + h²) / 12)` radians (on the zoomed foot: a
    /// 16×10 px forefoot patch, 0.10 px and 1.1°; a 57×14 shank patch, 0.04 px and 0.15°);
    /// the corners, spread 2.4 times wider, had made its turn count 2.4 times too much against
    /// where the patch lies from its neighbours or from a joint.
    pub fn fit_points_at(&self, pose: Pose) -> [ImagePoint; 5] {
        // 4/5 (s w/2)² = w²/12 over the five points: s = √(5/12).
        self.diagonal_points_at(pose, (5.0_f64 / 12.0).sqrt())
    }

    /// The centre and four points on the diagonals, `s` of the way to the corners, placed at
    /// `pose`.
    fn diagonal_points_at(&self, pose: Pose, s: f64) -> [ImagePoint; 5] {
        let (hw, hh) = (
            s * f64::from(self.size_px[0]) / 2.0,
            s * f64::from(self.size_px[1]) / 2.0,
        );
        [(0.0, 0.0), (-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
            .map(|(dx, dy)| pose.point_at(dx, dy))
    }
}

/// What each frame is matched against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TemplatePolicy {
    /// Always the reference-frame patch, compared with the frame sampled at the candidate pose
    /// (the reference template warped by the current pose). Cannot drift; suffers when the
    /// appearance changes a lot.
    Reference,
    /// Matthews, Ishikawa & Baker (2004): match with the current template, then re-match
    /// from that pose with the reference template; when the two agree within the tolerances,
    /// keep the reference's pose and let the frame at that pose become the current template,
    /// otherwise keep the old current template. Follows slow appearance changes without
    /// drifting away from the reference.
    DriftCorrected {
        /// Largest position difference between the two matches for an update, pixels.
        max_correction_px: f64,
        /// Largest angle difference for an update, degrees.
        max_correction_deg: f64,
    },
    /// The thesis: the last match becomes the next template. Drifts; kept for comparison.
    LastMatch,
}

/// Settings of [`track_trial`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerParams {
    /// When above 0: the reference frame is segmented ([`MogModel`] from the temporal median
    /// of this many frames spread over the whole clip) and each patch is matched on its
    /// pixels on the subject only (the mask eroded by one pixel), so that a patch straddling
    /// the silhouette's edge is not held back by the static background behind it.
    /// Only for clips whose median is the background (the subject walks through the view):
    /// with the subject in most frames the mask is wrong and masking hurts. 0 (the default)
    /// matches whole patches.
    pub mask_background_samples: usize,
    /// Segmentation of the reference frame, when `mask_background_samples` is above 0.
    pub mog: MogParams,
    /// Translation and rotation search; `search.radius_px` is the usual window radius.
    pub search: SearchParams,
    /// The search radius never grows past this, pixels.
    pub max_search_radius_px: u32,
    /// A patch scoring below this is inactive (occluded or lost): it moves the segment no more.
    pub min_score: f64,
    /// A patch scoring below this gets a wider window in the next frame.
    pub widen_below_score: f64,
    /// What frames are matched against.
    pub template_policy: TemplatePolicy,
    /// Constant-velocity prediction gain: 0 predicts no motion, 1 the last frame's motion again.
    pub velocity_gain: f64,
    /// A patch whose corners lie farther than this from where the segment's best patch puts
    /// them is inactive (it matched an occluder or the other leg), pixels.
    pub max_residual_px: f64,
    /// Partial occlusion ([`super::occlusion`]): the patch's cells that no longer correlate
    /// with its template are covered (an arm, the other leg, another segment); the patch is
    /// refined again on its other cells, does not update its template, and is inactive when
    /// more than [`TrackerParams::max_covered_fraction`] of its judged cells are covered.
    /// `None` turns the check off.
    pub cell_check: Option<CellCheck>,
    /// See [`TrackerParams::cell_check`].
    pub max_covered_fraction: f64,
    /// The kinematic chain: when two segments carry their shared joint's landmark (`GT`,
    /// `LE`, `LM`, `VM`) farther apart than this fraction of the longer segment's axis
    /// (at least [`MIN_JOINT_GAP_PX`]), the segment that moved farther from its prediction is
    /// searched again hinged at the other's joint; if that does not close the gap and the gap
    /// is over twice the tolerance, the segment is left without a pose. `None` (the default)
    /// turns the check off: it is experimental. On the rendered trials the gaps of a correct
    /// track stay under 1 px, so it never acts there; with the arm over the pelvis and thigh
    /// it closed some gaps but left most frames without a thigh pose (coverage 19 %).
    pub max_joint_gap_fraction: Option<f64>,
    /// A patch whose matched window has more than this many times the contrast of its
    /// reference template, or less than its inverse ([`Template::contrast_ratio`]), is not
    /// seen: the correlation coefficient ignores contrast, so a lost patch of faint texture
    /// scores highly on smooth background or on busy foliage. `None` turns the check off.
    pub max_contrast_ratio: Option<f64>,
    /// A patch that has left the subject for the static background is not seen: see
    /// [`BackgroundCheck`]. `None` turns the check off.
    pub background_check: Option<BackgroundCheck>,
    /// A segment left with no active patch (or carrying a joint too far from its neighbour
    /// for an angle, or an ankle's `LM` or a forefoot's `VM` farther than
    /// [`REACQUIRE_GAP_FRACTION`] of the longer axis, or, seen only by marginal matches, any
    /// joint but the hip farther than [`WEAK_JOINT_GAP_FRACTION`] — its angles then left
    /// unmeasured where it is not found again — the less seen of the two) while its neighbour across a joint of the chain
    /// (`GT`, `LE`, `LM`, `VM`) is seen whole (every patch active, scoring
    /// [`TrackerParams::widen_below_score`] on average) is searched again hinged at that neighbour's joint,
    /// at the joint angle it last had, within ±[`HINGED_ROTATION_DEG`]; it is taken back only where its
    /// patches score at least [`TrackerParams::widen_below_score`] and it carries the joint within [`REACQUIRE_GAP_FRACTION`] of
    /// the longer axis, within [`REACQUIRE_WITHIN_FRAMES`] of the joint last seen closed. A foot that leaves at push-off faster than the search window moves
    /// with its shank, and a segment once lost is found again where the chain says it is.
    pub reacquire_at_joints: bool,
    /// The kinematic chain as a soft constraint when a frame's segment poses are fitted (they
    /// are measured, and predict the next frame): of two segments that carry the ankle's `LM`
    /// or the forefoot's `VM` ([`ANCHORED_JOINTS`]) within [`ANCHOR_GAP_FRACTION`] of the
    /// longer axis, the less seen (the smaller sum of its active patches' scores: a forefoot's
    /// one small patch against the rearfoot's two) is fitted again with the other's joint as
    /// one more point, weighing this times `(1 − s) / s` all its patches' points together (`s`
    /// their mean score; with the default 8, 0.9 gives 0.89, 0.7 gives 3.4, 0.99 gives 0.08).
    /// A small patch of faint texture finds its place better than its orientation; hinged at
    /// the joint, its place gives the orientation. 0 turns it off.
    pub joint_anchor_weight: f64,
}

/// The background check of [`TrackerParams::background_check`]. The clip's background is the
/// temporal median of frames spread over it; a patch's foreground fraction is the share of its
/// pixels that differ from that background by more than
/// [`BackgroundCheck::min_difference`]. A patch mostly on the subject in the reference frame
/// (at least [`BackgroundCheck::min_reference_fraction`]) is not seen in a frame where that
/// fraction falls below [`BackgroundCheck::min_fraction_of_reference`] of its reference value:
/// on the real outdoor clip, patches that had lost a leg of plain trousers latched onto the
/// grass with correlation scores of 0.6 to 0.8 and gave knee angles for 90 frames where the
/// walker was far away. Only patches whose place is empty at the clip's start or end are
/// checked ([`BackgroundCheck::max_empty_fraction`]).
#[derive(Clone, Debug, PartialEq)]
pub struct BackgroundCheck {
    /// Frames sampled over the whole clip for the median background.
    pub samples: usize,
    /// A pixel differs from the background when its grey level is farther than this, levels.
    pub min_difference: f32,
    /// Patches with less of their reference-frame area on the foreground are not checked.
    pub min_reference_fraction: f64,
    /// The least foreground fraction a seen patch keeps, as a fraction of its reference one.
    pub min_fraction_of_reference: f64,
    /// A match scoring above this is the subject whatever the background says: where the
    /// subject spends much of the clip (a slow walker's trunk and thighs) the median holds
    /// some of the subject, and right matches (0.98) there fell below the fraction, while the
    /// real clip's patches on grass scored at most 0.89.
    pub max_score: f64,
    /// A patch is checked only if its reference place is empty (at most this foreground
    /// fraction) in the clip's first or last frame: then the subject walks through the view
    /// and the median there is the background. A subject who stays in view (a treadmill, a
    /// zoomed foot, a limb turning in place) leaves itself in the median, and its patches
    /// would fall below the fraction wherever they look like the median.
    pub max_empty_fraction: f64,
    /// A match scoring this much above the background at its place (the template correlated
    /// with the clip's median there) is the subject, however few of its pixels differ from
    /// the median: a child's pelvis passing before a backdrop of its own grey differed from it
    /// on 12-27 % of its pixels, where it scored 0.94 and the backdrop 0.04-0.52. A patch left
    /// on the background sees the median there and scores about as the median does (on the
    /// real outdoor clip 237 of 281 such matches within 0.1, none 0.5 apart).
    pub min_score_above_background: f64,
}

impl Default for BackgroundCheck {
    /// 25 frames; 15 grey levels (2.5 sigma of the noisiest renders); patches at least 30 %
    /// on the foreground, and at most 10 % in the first or last frame, checked; seen while
    /// they keep a third of it, score above 0.95, or score 0.3 above the background.
    fn default() -> Self {
        Self {
            samples: 25,
            min_difference: 15.0,
            min_reference_fraction: 0.3,
            min_fraction_of_reference: 1.0 / 3.0,
            max_score: 0.95,
            max_empty_fraction: 0.1,
            min_score_above_background: 0.3,
        }
    }
}

/// A joint gap this many times the tolerance that hinged re-matching cannot close leaves
/// the segment without a pose; a smaller one leaves the measured pose.
const GROSS_JOINT_GAP: f64 = 2.0;

/// [`TrackerParams::max_contrast_ratio`]'s default: lighting drift, noise and compression
/// change a patch's contrast by tens of percent; a window of another texture, by a factor.
pub const MAX_CONTRAST_RATIO: f64 = 2.5;

/// A joint whose two segments carry its landmark farther apart than this fraction of the
/// longer segment's axis leaves the angles of both unmeasured. On the real outdoor clip, patches
/// lost in the foliage gave a "knee" from a thigh 1100 px away from its shank; on the renders a
/// tracked joint stays within a pixel.
const MAX_JOINT_GAP_FOR_ANGLES: f64 = 0.5;

/// The least rotation search, either way, of a segment searched again hinged at a joint
/// ([`TrackerParams::reacquire_at_joints`], [`TrackerParams::max_joint_gap_fraction`]),
/// degrees.
pub const HINGED_ROTATION_DEG: f64 = 20.0;

/// The least score at which a patch matched in the tracking pass is active: [`least_score`],
/// but for a late patch that was active in the pass's previous frame (`held`)
/// [`LATE_HOLD_SCORE`].
fn least_score_held(spec: &PatchSpec, held: bool, params: &TrackerParams) -> f64 {
    if spec.late && held {
        params.min_score.max(LATE_HOLD_SCORE)
    } else {
        least_score(spec, params.min_score, params)
    }
}

/// The least score at which a patch's match is active: `min_score`, or for the program's
/// [`PatchSpec::backup`] patches at least [`TrackerParams::widen_below_score`]: a backup shank
/// patch at 0.67, 4° off the operator's at 0.97, had pulled the ankle 2.5° off; for a late
/// one at least [`LATE_MIN_SCORE`].
fn least_score(spec: &PatchSpec, min_score: f64, params: &TrackerParams) -> f64 {
    if spec.late {
        min_score.max(LATE_MIN_SCORE)
    } else if spec.backup {
        min_score.max(params.widen_below_score)
    } else {
        min_score
    }
}

/// A segment is searched again at a joint only within this many frames of the last frame
/// the joint was seen closed (with its angle measured).
/// The pelvis is the exception: it turns by a few degrees over a stride (its tilt), so a
/// pelvis lost for longer is still searched again at the hip, turned as it was when the hip
/// was last seen closed.
pub const REACQUIRE_WITHIN_FRAMES: usize = 5;

/// A joint of the chain when it was last seen closed with its angle measured
/// ([`record_joint_turns`]).
#[derive(Clone, Copy, Debug)]
struct JointSeen {
    /// The distal segment's turn less the proximal's, degrees.
    turn_deg: f64,
    /// The proximal segment's turn from the reference frame, degrees.
    proximal_deg: f64,
    /// The frame.
    frame: usize,
}

/// The joint gap a segment searched again at its joint may leave, as a fraction of the longer
/// axis (at least [`MIN_JOINT_GAP_PX`]).
pub const REACQUIRE_GAP_FRACTION: f64 = 0.15;

/// The smallest joint gap [`TrackerParams::max_joint_gap_fraction`] acts on, pixels.
pub const MIN_JOINT_GAP_PX: f64 = 6.0;

/// [`TrackerParams::joint_anchor_weight`] acts on joints carried within this fraction of the
/// longer axis (at least [`MIN_JOINT_GAP_PX`]): a joint farther open has a segment on the
/// wrong leg or an occluder, which an anchor would pull the other segment towards.
pub const ANCHOR_GAP_FRACTION: f64 = 0.15;

impl Default for TrackerParams {
    /// Search ±16 px and ±10° ([`SearchParams::default`]), widened up to ±128 px when the
    /// score falls below 0.8; patches inactive below 0.6; drift-corrected templates with
    /// 1.5 px / 1.5° tolerances; full constant-velocity prediction; patches inconsistent with
    /// their segment's best patch by more than 3 px inactive; whole patches (no masking), with
    /// the mask's MoG at sigma 6 grey levels (floor 3) for when masking is turned on: a single
    /// frame is classified, so sigma should be near the camera noise.
    fn default() -> Self {
        Self {
            mask_background_samples: 0,
            mog: MogParams {
                initial_sigma: 6.0,
                min_sigma: 3.0,
                ..MogParams::default()
            },
            search: SearchParams::default(),
            max_search_radius_px: 128,
            min_score: 0.6,
            widen_below_score: 0.8,
            template_policy: TemplatePolicy::DriftCorrected {
                max_correction_px: 1.5,
                max_correction_deg: 1.5,
            },
            velocity_gain: 1.0,
            max_residual_px: 3.0,
            cell_check: Some(CellCheck::default()),
            max_covered_fraction: 0.5,
            max_joint_gap_fraction: None,
            max_contrast_ratio: Some(MAX_CONTRAST_RATIO),
            background_check: Some(BackgroundCheck::default()),
            reacquire_at_joints: true,
            joint_anchor_weight: 8.0,
        }
    }
}

/// What to track in one trial: the session's trial, as the engine needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialSetup {
    /// Which segments and angles.
    pub protocol: Protocol,
    /// Direction of progression (for the walking frame of the angles).
    pub direction: WalkingDirection,
    /// The frame the landmarks and patches were placed on.
    pub reference_frame: usize,
    /// First and last frame to process, both included; the last is clamped to the source.
    pub frame_range: (usize, usize),
    /// Landmark positions in the reference frame, by name (`GT`, `LE`, …).
    pub landmarks: BTreeMap<String, ImagePoint>,
    /// Patches placed on the reference frame.
    pub patches: Vec<PatchSpec>,
}

/// A rigid motion of the image plane: `p -> R(angle) p + translation`, with `R` as in [`Pose`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigidTransform {
    /// Rotation, degrees (turning image `x` towards image `y`).
    pub angle_deg: f64,
    /// Translation along image `x`, pixels.
    pub tx_px: f64,
    /// Translation along image `y`, pixels.
    pub ty_px: f64,
}

impl RigidTransform {
    /// Applies the transform to a point.
    pub fn apply(&self, p: ImagePoint) -> ImagePoint {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        ImagePoint::new(
            c * p.x - s * p.y + self.tx_px,
            s * p.x + c * p.y + self.ty_px,
        )
    }

    /// Applies the transform to a patch pose.
    pub fn apply_pose(&self, pose: Pose) -> Pose {
        Pose {
            center: self.apply(pose.center),
            angle_deg: pose.angle_deg + self.angle_deg,
        }
    }
}

/// Score-weighted least-squares rigid fit taking `from[i]` onto `to[i]` (2-D Procrustes).
/// `None` when the weights are all zero.
pub fn fit_rigid(pairs: &[(ImagePoint, ImagePoint, f64)]) -> Option<RigidTransform> {
    let total: f64 = pairs.iter().map(|p| p.2).sum();
    if total <= 0.0 {
        return None;
    }
    let (mut fx, mut fy, mut tx, mut ty) = (0.0, 0.0, 0.0, 0.0);
    for &(a, b, w) in pairs {
        fx += w * a.x;
        fy += w * a.y;
        tx += w * b.x;
        ty += w * b.y;
    }
    let (fx, fy, tx, ty) = (fx / total, fy / total, tx / total, ty / total);
    let (mut cross, mut dot) = (0.0, 0.0);
    for &(a, b, w) in pairs {
        let (ax, ay, bx, by) = (a.x - fx, a.y - fy, b.x - tx, b.y - ty);
        cross += w * (ax * by - ay * bx);
        dot += w * (ax * bx + ay * by);
    }
    let angle = cross.atan2(dot);
    let (s, c) = angle.sin_cos();
    Some(RigidTransform {
        angle_deg: angle.to_degrees(),
        tx_px: tx - (c * fx - s * fy),
        ty_px: ty - (s * fx + c * fy),
    })
}

/// One patch in one frame, a row of `tracking.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchPose {
    /// Index of the patch in [`TrialSetup::patches`].
    pub patch: usize,
    /// Its segment.
    pub segment: Segment,
    /// Its role.
    pub role: PatchRole,
    /// Where it was found (or, when inactive, the best guess the search gave).
    pub pose: Pose,
    /// Correlation coefficient at that pose.
    pub score: f64,
    /// Whether it was used for the segment's pose.
    pub active: bool,
}

/// One segment in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentPose {
    /// The segment.
    pub segment: Segment,
    /// Its motion from the reference frame (`image_from_reference`), or `None` when no patch
    /// of the segment was trustworthy.
    pub image_from_reference: Option<RigidTransform>,
}

/// One output angle in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleValue {
    /// Which angle (its `angles.csv` column).
    pub angle: Angle,
    /// Degrees, or `None` when a segment it needs was not measured (an empty cell).
    pub value_deg: Option<f64>,
}

/// Everything measured in one frame: a row of `angles.csv` and rows of `tracking.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTracking {
    /// Frame number.
    pub frame: usize,
    /// Presentation time relative to frame 0, seconds.
    pub time_s: f64,
    /// The protocol's angles, in `angles.csv` column order.
    pub angles: Vec<AngleValue>,
    /// In [0, 1]: the lowest, over the protocol's segments, of the best active patch score
    /// of the segment; 0 when a segment has no pose.
    pub quality: f64,
    /// Every patch, in [`TrialSetup::patches`] order.
    pub patches: Vec<PatchPose>,
    /// Every segment of the protocol, in the protocol's order.
    pub segments: Vec<SegmentPose>,
}

/// Frames that could not be fully measured, and anything else the user should know.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackingReport {
    /// Frames where at least one angle is `None`.
    pub lost_frames: Vec<usize>,
    /// Human-readable warnings (one line each).
    pub warnings: Vec<String>,
}

/// The result of [`track_trial`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrackingRun {
    /// The protocol tracked.
    pub protocol: Protocol,
    /// One entry per processed frame, in increasing frame order.
    pub frames: Vec<FrameTracking>,
    /// What went wrong, frame by frame.
    pub report: TrackingReport,
}

struct PatchState {
    reference_pose: Pose,
    /// For a [`PatchSpec::late`] patch, the template it was born with in this direction of
    /// time (before that a placeholder, never matched).
    reference_template: Template,
    /// Whether it is matched: always, except a late patch before its birth in this pass.
    born: bool,
    /// A late patch's place sampled in the last consecutive frames where its segment was well
    /// seen, while all of them correlate with one another ([`BIRTH_FRAMES`]).
    streak: Vec<Template>,
    /// A late patch that strayed after its birth (covered by the arm, most often): its birth
    /// template is kept, and it is born again in the first frame where its place, well seen,
    /// correlates with that template at [`BIRTH_MIN_CORRELATION`], not [`BIRTH_FRAMES`] later.
    strayed: bool,
    current_template: Option<Template>,
    /// The patch's pixels on the subject in the reference frame, when masking is on.
    keep: Option<Vec<bool>>,
    /// The patch's foreground fraction in the reference frame, when the background check
    /// applies to it ([`BackgroundCheck`]).
    reference_foreground: Option<f64>,
    misses: u32,
    /// Its search radius before any widening ([`patch_radius_px`]).
    radius_px: u32,
}

#[derive(Clone, Copy)]
struct SegmentHistory {
    last: RigidTransform,
    previous: Option<RigidTransform>,
}

/// Tracks every patch of `setup` through `source`, forward then backward from the reference
/// frame, and measures the protocol's angles in every frame of the range.
///
/// `on_progress` is called after each frame with the frames done and the total; returning
/// `ControlFlow::Break(())` stops the run.
///
/// # Errors
/// [`TrackError::Cancelled`] when `on_progress` breaks; [`TrackError::BadSetup`],
/// [`TrackError::MissingLandmark`], [`TrackError::NoPatchForSegment`],
/// [`TrackError::UnsupportedProtocol`] or [`TrackError::FlatTemplate`] when the setup cannot
/// be tracked; [`TrackError::Video`] when a frame cannot be read.
pub fn track_trial(
    source: &mut dyn FrameSource,
    setup: &TrialSetup,
    params: &TrackerParams,
    on_progress: &mut ProgressFn,
) -> Result<TrackingRun, TrackError> {
    let frame_count = source.info().frame_count;
    let (first, last) = check_setup(setup, frame_count)?;
    let total = (last - first + 1) as u64;
    let mut done = 0u64;
    let mut report = |done: u64| -> Result<(), TrackError> {
        match on_progress(Progress {
            done,
            total: Some(total),
        }) {
            ControlFlow::Continue(()) => Ok(()),
            ControlFlow::Break(()) => Err(TrackError::Cancelled),
        }
    };

    let mut gray = FloatImage::new(1, 1);
    let reference = source.frame(setup.reference_frame)?;
    float_from_gray(&reference.gray(), &mut gray);
    // The clip's median background, for the background check, and the clip's first and
    // last frames, where it asks whether the patches' places are empty at some time (the
    // subject walks through the view).
    let (background_gray, clip_ends) = match &params.background_check {
        Some(check) if check.samples > 0 => {
            let (background, ends) = coarse_background(source, frame_count, check.samples)?;
            (Some(background), ends.to_vec())
        }
        _ => (None, Vec::new()),
    };
    // The reference frame's foreground, from the clip's median background.
    let foreground = if params.mask_background_samples > 0 {
        let background =
            background_from_source(source, 0..=frame_count - 1, params.mask_background_samples)?;
        let mut model = MogModel::from_background_rgb(&background, params.mog.clone())?;
        let mut mask = GrayImage::new(1, 1);
        model.apply_rgb(&reference.rgb, &mut mask)?;
        let mut m = FloatImage::new(1, 1);
        float_from_gray(&mask, &mut m);
        Some(m)
    } else {
        None
    };
    let mut sample = FloatImage::new(1, 1);
    let mut states = Vec::with_capacity(setup.patches.len());
    for spec in &setup.patches {
        sample_patch(
            &gray,
            spec.pose(),
            spec.size_px[0],
            spec.size_px[1],
            &mut sample,
        );
        let keep = foreground
            .as_ref()
            .filter(|_| !spec.late)
            .and_then(|m| patch_keep(m, spec.pose(), spec.size_px[0], spec.size_px[1]));
        let reference_template = if spec.late {
            // Something covers its place here: its template is taken at its birth, and until
            // then it is not matched, so this stand-in is never read.
            Template::new(&ramp(&sample))?
        } else {
            match &keep {
                Some(keep) => {
                    Template::with_mask(&sample, keep).or_else(|_| Template::new(&sample))
                }
                None => Template::new(&sample),
            }?
        };
        let reference_foreground = match (&background_gray, &params.background_check) {
            (Some(bg), Some(check)) if !spec.late => {
                let (w, h) = (spec.size_px[0], spec.size_px[1]);
                let mut behind = FloatImage::new(w, h);
                sample_patch(bg, spec.pose(), w, h, &mut behind);
                let fraction = |image: &FloatImage| {
                    let mut there = FloatImage::new(w, h);
                    sample_patch(image, spec.pose(), w, h, &mut there);
                    foreground_fraction(&there, &behind, check.min_difference)
                };
                let f = foreground_fraction(&sample, &behind, check.min_difference);
                let empty_later = clip_ends
                    .iter()
                    .any(|end| fraction(end) <= check.max_empty_fraction);
                (f >= check.min_reference_fraction && empty_later).then_some(f)
            }
            _ => None,
        };
        states.push(PatchState {
            reference_pose: spec.pose(),
            reference_template,
            born: !spec.late,
            streak: Vec::new(),
            strayed: false,
            current_template: None,
            keep,
            reference_foreground,
            misses: 0,
            radius_px: patch_radius_px(params, setup, spec),
        });
    }
    let segments = setup.protocol.segments();
    let mut results: Vec<Option<FrameTracking>> = vec![None; last - first + 1];

    let reference_patches: Vec<(Match, bool)> = setup
        .patches
        .iter()
        .map(|p| {
            // A late patch's place is covered here: it is not seen.
            (
                Match {
                    pose: p.pose(),
                    score: if p.late { 0.0 } else { 1.0 },
                },
                !p.late,
            )
        })
        .collect();
    results[setup.reference_frame - first] = Some(measure_frame(
        setup,
        &segments,
        setup.reference_frame,
        reference.time_s,
        &reference_patches,
        &TrackerParams {
            joint_anchor_weight: 0.0,
            ..params.clone()
        },
    ));
    done += 1;
    report(done)?;

    let forward: Vec<usize> = (setup.reference_frame + 1..=last).collect();
    let backward: Vec<usize> = (first..setup.reference_frame).rev().collect();
    let mut scratches: Vec<SearchScratch> = setup
        .patches
        .iter()
        .map(|_| SearchScratch::default())
        .collect();
    for pass in [forward, backward] {
        for (state, spec) in states.iter_mut().zip(&setup.patches) {
            state.current_template = None;
            state.misses = 0;
            state.strayed = false;
            state.born = !spec.late;
            state.streak.clear();
        }
        let mut history: BTreeMap<Segment, SegmentHistory> = BTreeMap::new();
        // Which patches were active in the previous frame of this pass.
        let mut was_active = vec![false; setup.patches.len()];
        // Per joint of the chain, its angle (the second segment's turn less the first's) when
        // it was last seen closed, and that frame: where a lost segment is searched again. In
        // the reference frame every pose is the identity.
        let mut joint_turns: BTreeMap<(Segment, Segment), JointSeen> = JOINTS
            .iter()
            .map(|&(a, b, _)| {
                (
                    (a, b),
                    JointSeen {
                        turn_deg: 0.0,
                        proximal_deg: 0.0,
                        frame: setup.reference_frame,
                    },
                )
            })
            .collect();
        for frame_index in pass {
            let frame = source.frame(frame_index)?;
            float_luma_from_rgb(&frame.rgb, &mut gray);
            let predictions: Vec<Pose> = setup
                .patches
                .iter()
                .zip(&states)
                .map(|(spec, state)| {
                    predict(state.reference_pose, history.get(&spec.segment), params)
                })
                .collect();
            // Patches are independent within a frame: one per core, each with its own buffers,
            // results in patch order (the output does not depend on the thread count).
            let outcomes: Vec<Result<Matched, TrackError>> = states
                .par_iter()
                .zip(scratches.par_iter_mut())
                .zip(predictions.par_iter())
                .map(|((state, scratch), &predicted)| {
                    if !state.born {
                        return Ok(unborn(predicted));
                    }
                    match_patch(
                        &gray,
                        background_gray.as_ref(),
                        state,
                        predicted,
                        params,
                        scratch,
                    )
                })
                .collect();
            let mut matches = Vec::with_capacity(states.len());
            let mut next_templates = Vec::with_capacity(states.len());
            let mut on_background = Vec::with_capacity(states.len());
            for ((outcome, spec), &held) in
                outcomes.into_iter().zip(&setup.patches).zip(&was_active)
            {
                let Matched {
                    found: m,
                    next,
                    covered_fraction,
                    on_background: behind,
                } = outcome?;
                let active = m.score >= least_score_held(spec, held, params)
                    && covered_fraction <= params.max_covered_fraction;
                matches.push((m, active));
                next_templates.push(if covered_fraction > 0.0 { None } else { next });
                on_background.push(behind && m.score >= params.min_score);
            }
            late_stand_by(setup, &mut matches, &predictions, params);
            let missed: Vec<bool> = states.iter().map(|s| s.misses > 0).collect();
            reject_inconsistent(setup, &mut matches, &missed, params.max_residual_px);
            seen_again_at_joints(setup, &mut matches, &on_background);
            if let Some(fraction) = params.max_joint_gap_fraction {
                repair_joints(
                    &gray,
                    background_gray.as_ref(),
                    setup,
                    &states,
                    &mut scratches,
                    &history,
                    params,
                    fraction,
                    &mut matches,
                    &mut next_templates,
                )?;
            }
            if params.reacquire_at_joints {
                reacquire_at_joints(
                    &gray,
                    background_gray.as_ref(),
                    setup,
                    &states,
                    &mut scratches,
                    &history,
                    &joint_turns,
                    frame_index,
                    params,
                    &mut matches,
                    &mut next_templates,
                )?;
            }
            for (((state, (m, active)), next), spec) in states
                .iter_mut()
                .zip(&matches)
                .zip(next_templates)
                .zip(&setup.patches)
            {
                if *active {
                    if let Some(t) = next {
                        state.current_template = Some(t);
                    }
                }
                // A late patch standing by where its segment's others are seen keeps its
                // window.
                let standing_by = spec.late && state.born && m.score >= params.widen_below_score;
                state.misses = if m.score < params.widen_below_score || (!*active && !standing_by) {
                    state.misses + 1
                } else {
                    0
                };
            }
            let strayed = late_stand_by(setup, &mut matches, &predictions, params);
            for (state, strayed) in states.iter_mut().zip(strayed) {
                if strayed {
                    state.born = false;
                    state.strayed = true;
                    state.streak.clear();
                }
            }
            let measured = measure_frame(
                setup,
                &segments,
                frame_index,
                frame.time_s,
                &matches,
                params,
            );
            record_joint_turns(setup, &measured, frame_index, &mut joint_turns);
            for (w, p) in was_active.iter_mut().zip(&measured.patches) {
                *w = p.active;
            }
            give_birth(setup, &gray, &measured, &mut states);
            for seg in &measured.segments {
                if let Some(t) = seg.image_from_reference {
                    let previous = history.get(&seg.segment).map(|h| h.last);
                    history.insert(seg.segment, SegmentHistory { last: t, previous });
                } else if let Some(h) = history.get_mut(&seg.segment) {
                    // Lost: hold the last pose, forget the velocity.
                    h.previous = None;
                }
            }
            // Segments outside the protocol still move their patches.
            for segment in setup.patches.iter().map(|p| p.segment) {
                if segments.contains(&segment) {
                    continue;
                }
                if let Some(t) = segment_transform(setup, &matches, segment) {
                    let previous = history.get(&segment).map(|h| h.last);
                    history.insert(segment, SegmentHistory { last: t, previous });
                }
            }
            results[frame_index - first] = Some(measured);
            done += 1;
            report(done)?;
        }
    }

    let frames: Vec<FrameTracking> = results.into_iter().flatten().collect();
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
        protocol: setup.protocol,
        frames,
        report: TrackingReport {
            lost_frames,
            warnings,
        },
    })
}

/// The search radius per pixel of the shank's axis in the reference frame (the tracker
/// grows a patch's window to it, [`TrackerParams::search`]'s radius at least): 16 px for a
/// 182 px shank, an adult's at 2.2 mm/px.
pub const SEARCH_RADIUS_PER_SHANK_PX: f64 = 16.0 / 182.0;

/// A patch's search radius before any widening: the window is set in pixels, and a zoomed
/// view (the ankle-foot protocol at 1.1 mm/px) sees a foot move twice as many pixels a frame.
/// [`SEARCH_RADIUS_PER_SHANK_PX`] times the shank's axis (`HF`–`LM`), but not over half the
/// patch's longer side (a small forefoot patch in a wider window found more wrong places under
/// JPEG 30: forefoot RMSD 0.92° → 1.04°; it follows its rearfoot instead), nor over
/// [`TrackerParams::max_search_radius_px`]; never under [`TrackerParams::search`]'s radius.
fn patch_radius_px(params: &TrackerParams, setup: &TrialSetup, spec: &PatchSpec) -> u32 {
    let base = params.search.radius_px;
    let Some(shank_px) = axis_length_px(setup, Segment::Shank) else {
        return base;
    };
    let longer = f64::from(spec.size_px[0].max(spec.size_px[1]));
    let radius = (SEARCH_RADIUS_PER_SHANK_PX * shank_px)
        .min(longer / 2.0)
        .round();
    if radius.is_finite() && radius > f64::from(base) {
        (radius as u32).min(params.max_search_radius_px).max(base)
    } else {
        base
    }
}

/// Checks the setup against the protocol and the source; returns the frame range to process.
fn check_setup(setup: &TrialSetup, frame_count: usize) -> Result<(usize, usize), TrackError> {
    if setup.protocol.axes().is_empty() {
        return Err(TrackError::UnsupportedProtocol {
            protocol: setup.protocol.as_str(),
        });
    }
    if frame_count == 0 {
        return Err(TrackError::BadSetup {
            reason: "the video has no frames".into(),
        });
    }
    let (first, last) = (
        setup.frame_range.0,
        setup.frame_range.1.min(frame_count - 1),
    );
    if first > last {
        return Err(TrackError::BadSetup {
            reason: format!(
                "frame range [{}, {}] is empty for a video of {frame_count} frames",
                setup.frame_range.0, setup.frame_range.1
            ),
        });
    }
    if !(first..=last).contains(&setup.reference_frame) {
        return Err(TrackError::BadSetup {
            reason: format!(
                "reference frame {} is outside the frame range [{first}, {last}]",
                setup.reference_frame
            ),
        });
    }
    for axis in setup.protocol.axes() {
        for name in [axis.from, axis.to] {
            if !setup.landmarks.contains_key(name) {
                return Err(TrackError::MissingLandmark { name: name.into() });
            }
        }
        if !setup.patches.iter().any(|p| p.segment == axis.segment) {
            return Err(TrackError::NoPatchForSegment {
                segment: axis.segment,
            });
        }
    }
    for (i, p) in setup.patches.iter().enumerate() {
        if p.size_px[0] < 3 || p.size_px[1] < 3 {
            return Err(TrackError::BadSetup {
                reason: format!(
                    "patch {i} is {}x{} px; patches need at least 3x3",
                    p.size_px[0], p.size_px[1]
                ),
            });
        }
    }
    Ok((first, last))
}

/// The patch's predicted pose: its reference pose carried by its segment's last pose,
/// extrapolated at constant velocity; the reference pose before any motion is known.
fn predict(reference: Pose, history: Option<&SegmentHistory>, params: &TrackerParams) -> Pose {
    let Some(h) = history else {
        return reference;
    };
    let last = h.last.apply_pose(reference);
    let Some(previous) = h.previous else {
        return last;
    };
    let previous = previous.apply_pose(reference);
    let g = params.velocity_gain;
    Pose {
        center: ImagePoint::new(
            last.center.x + g * (last.center.x - previous.center.x),
            last.center.y + g * (last.center.y - previous.center.y),
        ),
        angle_deg: last.angle_deg + g * (last.angle_deg - previous.angle_deg),
    }
}

/// A late patch is born ([`PatchSpec::late`]) once its place, carried by its segment, has
/// looked the same (every two samples correlating at [`BIRTH_MIN_CORRELATION`] or more) in
/// this many consecutive frames where the segment was well seen ([`BIRTH_MIN_SCORE`]): it
/// moves with the segment, not with an arm swinging past it. With 4, a pelvis place clear
/// for 3 frames between the arm and the pelvis leaving view was never born: the hip on 33 of
/// 59 frames of one right-to-left render with the program's patches (56 with 3), 84 → 90 and
/// 78 → 84 of 90 on two child renders, 83 → 78 on a third (RMSD 1.16 → 0.65°).
pub const BIRTH_FRAMES: usize = 3;
/// See [`BIRTH_FRAMES`]. At 0.9 a child's rear pelvis, its oldest sample at 0.88 against the
/// newest, was born 12 frames later, after the arm had covered the rest: hip 84 → 90 of 90
/// frames on two child renders and 59 → 90 with the program's patches on a third. At 0.85 a
/// child's rear pelvis uncovered by the arm near the end of the clip, sampled where the one
/// pelvis patch left carried it, correlated 0.79-0.91 frame to frame and was not born before
/// that patch too was covered: with 0.75 (and [`PatchState::strayed`]) the hip on 84 → 90 of
/// 90 frames of two child renders and 68 → 88 of a third (RMSD 0.52 → 0.56°, 0.62 → 0.71°,
/// 0.48 → 0.62°); of the other 44 renders 38 unchanged and six within 0.14° on the hip
/// (at 0.8 the first of the three gained and the second did not; the third was not run).
pub const BIRTH_MIN_CORRELATION: f64 = 0.75;

/// A segment is well seen for a late patch's birth when every angle of the frame is measured
/// and one of its active patches other than late ones scores at least this, or a born late
/// one [`LATE_MIN_SCORE`]. Counting only the others, a child's pelvis carried by its one late
/// patch while the arm lay over the program's pelvis patch for 32 frames gave no birth at the
/// clear rear, and the hip was lost when the arm reached that late patch too: 54 → 89 of 90
/// frames (RMSD 0.87 → 0.73°).
pub const BIRTH_MIN_SCORE: f64 = 0.85;

/// What an unborn late patch gives: the pose its segment predicts, score 0, not seen.
fn unborn(predicted: Pose) -> Matched {
    Matched {
        found: Match {
            pose: predicted,
            score: 0.0,
        },
        next: None,
        covered_fraction: 1.0,
        on_background: false,
    }
}

/// The stand-in template of a late patch before its birth (never matched): a ramp the size
/// of `like`.
fn ramp(like: &FloatImage) -> FloatImage {
    FloatImage::from_fn(like.width(), like.height(), |x, y| {
        image::Luma([(x + y) as f32])
    })
}

/// Samples each unborn late patch's place where its segment carries it in this frame, when
/// the segment is well seen ([`BIRTH_MIN_SCORE`]); a patch whose last [`BIRTH_FRAMES`]
/// samples all correlate ([`BIRTH_MIN_CORRELATION`]) is born with the newest as its template,
/// one that strayed as soon as its place looks like its old template again.
fn give_birth(
    setup: &TrialSetup,
    frame: &FloatImage,
    measured: &FrameTracking,
    states: &mut [PatchState],
) {
    let all_angles = measured.angles.iter().all(|a| a.value_deg.is_some());
    let well_seen = |segment: Segment| -> Option<RigidTransform> {
        if !all_angles {
            return None;
        }
        let carried = setup
            .patches
            .iter()
            .zip(&measured.patches)
            .any(|(spec, p)| {
                spec.segment == segment
                    && p.active
                    && p.score
                        >= if spec.late {
                            LATE_MIN_SCORE
                        } else {
                            BIRTH_MIN_SCORE
                        }
            });
        if !carried {
            return None;
        }
        pose_of(&measured.segments, segment)
    };
    for (spec, state) in setup.patches.iter().zip(states.iter_mut()) {
        if state.born {
            continue;
        }
        let Some(t) = well_seen(spec.segment) else {
            state.streak.clear();
            continue;
        };
        let pose = t.apply_pose(state.reference_pose);
        let inside = inside_frame(frame, pose.center);
        let [w, h] = spec.size_px;
        let mut sample = FloatImage::new(w, h);
        sample_patch(frame, pose, w, h, &mut sample);
        let Some(template) = inside.then(|| Template::new(&sample).ok()).flatten() else {
            state.streak.clear();
            continue;
        };
        if state.strayed && state.reference_template.score(sample.as_raw()) >= BIRTH_MIN_CORRELATION
        {
            be_born(state);
            continue;
        }
        if !state
            .streak
            .iter()
            .all(|t| t.score(sample.as_raw()) >= BIRTH_MIN_CORRELATION)
        {
            state.streak.clear();
        }
        state.streak.push(template);
        if state.streak.len() >= BIRTH_FRAMES {
            state.reference_template = state.streak.pop().expect("a streak of BIRTH_FRAMES");
            be_born(state);
        }
    }
}

/// Makes a late patch matched from the next frame on, with its `reference_template`.
fn be_born(state: &mut PatchState) {
    state.streak.clear();
    state.born = true;
    state.strayed = false;
    state.current_template = None;
    state.misses = 0;
}

/// Whether `c` lies on `frame` (off it, sampling replicates the border).
fn inside_frame(frame: &FloatImage, c: ImagePoint) -> bool {
    c.x >= 0.0
        && c.y >= 0.0
        && c.x <= f64::from(frame.width()) - 1.0
        && c.y <= f64::from(frame.height()) - 1.0
}

/// One patch matched in one frame.
struct Matched {
    /// Where it was found.
    found: Match,
    /// The next template, when the policy wants one (applied only if the patch stays active
    /// and nothing covers it).
    next: Option<Template>,
    /// The fraction of its judged cells that something covers (0 without the cell check).
    covered_fraction: f64,
    /// Whether the [`BackgroundCheck`] found it on the static background (then it is also
    /// wholly covered).
    on_background: bool,
}

/// Matches one patch in the frame with the template policy, then looks for cells of it that
/// something covers ([`TrackerParams::cell_check`]).
fn match_patch(
    frame: &FloatImage,
    background: Option<&FloatImage>,
    state: &PatchState,
    predicted: Pose,
    params: &TrackerParams,
    scratch: &mut SearchScratch,
) -> Result<Matched, TrackError> {
    let (found, next) = match_with_policy(frame, state, predicted, params, scratch)?;
    // Off the frame the sampling replicates the border: whatever it scores, it is not seen.
    if !inside_frame(frame, found.pose.center) {
        return Ok(Matched {
            found,
            next: None,
            covered_fraction: 1.0,
            on_background: false,
        });
    }
    let (w, h) = (
        state.reference_template.width() as u32,
        state.reference_template.height() as u32,
    );
    let mut sample = FloatImage::new(w, h);
    sample_patch(frame, found.pose, w, h, &mut sample);
    if let Some(k) = params.max_contrast_ratio {
        let r = state.reference_template.contrast_ratio(sample.as_raw());
        if !(r <= k && r * k >= 1.0) {
            return Ok(Matched {
                found,
                next: None,
                covered_fraction: 1.0,
                on_background: false,
            });
        }
    }
    if let (Some(bg), Some(reference), Some(check)) = (
        background,
        state.reference_foreground,
        params.background_check.as_ref(),
    ) {
        let mut behind = FloatImage::new(w, h);
        sample_patch(bg, found.pose, w, h, &mut behind);
        let f = foreground_fraction(&sample, &behind, check.min_difference);
        if f < check.min_fraction_of_reference * reference
            && found.score <= check.max_score
            && found.score - state.reference_template.score(behind.as_raw())
                < check.min_score_above_background
        {
            return Ok(Matched {
                found,
                next: None,
                covered_fraction: 1.0,
                on_background: true,
            });
        }
    }
    let Some(check) = params.cell_check.as_ref() else {
        return Ok(Matched {
            found,
            next,
            covered_fraction: 0.0,
            on_background: false,
        });
    };
    let (found, covered_fraction) =
        uncovered_match(frame, state, found, &sample, check, params, scratch);
    Ok(Matched {
        found,
        next,
        covered_fraction,
        on_background: false,
    })
}

/// The cells of the patch at `found` (its pixels there: `sample`) that correlate with neither its reference nor its
/// current template are covered; when some are (and not all), the pose is refined again on
/// the other cells only. Returns the match and the covered fraction of the judged cells.
fn uncovered_match(
    frame: &FloatImage,
    state: &PatchState,
    found: Match,
    sample: &FloatImage,
    check: &CellCheck,
    params: &TrackerParams,
    scratch: &mut SearchScratch,
) -> (Match, f64) {
    let (w, h) = (
        state.reference_template.width(),
        state.reference_template.height(),
    );
    let against_reference = cell_scores(
        state.reference_template.zero_mean(),
        sample.as_raw(),
        w,
        h,
        check,
    );
    let against_current = state
        .current_template
        .as_ref()
        .map(|t| cell_scores(t.zero_mean(), sample.as_raw(), w, h, check));
    let covered: Vec<Option<bool>> = against_reference
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let low = |s: Option<f64>| s.is_some_and(|s| s < check.min_cell_score);
            let c = against_current.as_ref().map(|c| c[i]);
            match (r, c) {
                (None, None | Some(None)) => None,
                (Some(_), Some(Some(_))) => Some(low(*r) && low(c.flatten())),
                (Some(_), _) => Some(low(*r)),
                (None, Some(c)) => Some(low(c)),
            }
        })
        .collect();
    let judged = covered.iter().flatten().count();
    let n_covered = covered.iter().flatten().filter(|&&c| c).count();
    if n_covered == 0 || judged == 0 {
        return (found, 0.0);
    }
    let fraction = n_covered as f64 / judged as f64;
    if n_covered == judged {
        return (found, fraction);
    }
    // Refine on the uncovered cells (and, with masking, the subject's pixels).
    let keep: Vec<bool> = (0..w * h)
        .map(|i| {
            let cell = cell_index(i % w, i / w, w, h, check);
            covered[cell] != Some(true) && state.keep.as_ref().is_none_or(|k| k[i])
        })
        .collect();
    let mut reference = FloatImage::new(w as u32, h as u32);
    for (d, &z) in reference
        .as_mut()
        .iter_mut()
        .zip(state.reference_template.zero_mean())
    {
        *d = z + 128.0;
    }
    let Ok(partial) = Template::with_mask(&reference, &keep) else {
        return (found, fraction);
    };
    let refined = lk_refine(
        frame,
        &partial,
        found.pose,
        params.search.refine_iterations.max(4),
        scratch,
    );
    (refined, fraction)
}

/// Matches one patch in the frame with the template policy. Returns the match and, when
/// the policy wants one, the next template.
fn match_with_policy(
    frame: &FloatImage,
    state: &PatchState,
    predicted: Pose,
    params: &TrackerParams,
    scratch: &mut SearchScratch,
) -> Result<(Match, Option<Template>), TrackError> {
    let radius = state
        .radius_px
        .saturating_mul(1u32 << state.misses.min(16))
        .min(params.max_search_radius_px.max(state.radius_px));
    let search = SearchParams {
        radius_px: radius,
        ..params.search.clone()
    };
    let template = state
        .current_template
        .as_ref()
        .unwrap_or(&state.reference_template);
    let m = search_patch(frame, template, predicted, &search, scratch)?;
    let (w, h) = (
        state.reference_template.width() as u32,
        state.reference_template.height() as u32,
    );
    let good = |m: &Match| m.score >= params.min_score;
    Ok(match params.template_policy {
        TemplatePolicy::Reference => (m, None),
        TemplatePolicy::LastMatch => {
            let next = if good(&m) {
                template_at(frame, m.pose, w, h, state.keep.as_deref())
            } else {
                None
            };
            (m, next)
        }
        TemplatePolicy::DriftCorrected {
            max_correction_px,
            max_correction_deg,
        } => {
            if state.current_template.is_none() {
                // Matched with the reference already: it may become the current template.
                let next = if good(&m) {
                    template_at(frame, m.pose, w, h, state.keep.as_deref())
                } else {
                    None
                };
                (m, next)
            } else {
                // The drift check: refine from the current template's match with the
                // reference template (Gauss–Newton converges within the tolerances).
                let corrected = lk_refine(
                    frame,
                    &state.reference_template,
                    m.pose,
                    params.search.refine_iterations.max(4),
                    scratch,
                );
                let shift = m.pose.center.to(corrected.pose.center).length_px();
                let turn = (m.pose.angle_deg - corrected.pose.angle_deg).abs();
                let agrees =
                    good(&corrected) && shift <= max_correction_px && turn <= max_correction_deg;
                let next = if agrees {
                    template_at(frame, corrected.pose, w, h, state.keep.as_deref())
                } else {
                    None
                };
                (if good(&corrected) { corrected } else { m }, next)
            }
        }
    })
}

/// The score by which the program's [`PatchSpec::backup`] patch must beat the operator's to be
/// the one a segment's other patches are measured against in [`reject_inconsistent`]. With the
/// operator's always first, a child's pelvis patch half under the arm at 0.87 had thrown out
/// a backup at 0.97 (hip 6° off): child crouch hip 1.20° → 0.45°, knee 0.59° → 0.26°. The
/// right-to-left walk where a backup shank patch on the other leg had once thrown out the
/// operator's is unchanged.
pub const OPERATOR_LEAD_SCORE: f64 = 0.05;

/// A patch not active in the previous frame leads its segment's others by this much less in
/// [`reject_inconsistent`]. A child's rear thigh backup that had slid onto a mottled box of
/// the background, where it stayed, was rejected frame after frame until it tied the front
/// backup at 0.94 and threw it out (hip and knee 5° off); a pelvis patch back from under the
/// arm at 0.61 had thrown out the one carrying the pelvis at 0.60. Measured over 47 renders:
/// hip coverage 57 → 60 of 60 on one, hip/knee RMSD 0.79/0.56 → 0.57/0.37° on another,
/// 1.68/1.62 → 1.50/1.42° on that child (one frame fewer), three more within 0.06° better,
/// the other 41 unchanged. At 0.05 a shank patch back at 0.95 after three frames out lost to
/// a backup at 0.92 that was drifting off the shank (knee and ankle 10-19° off for 4 frames).
pub const MISSED_LEAD_SCORE: f64 = 0.02;

/// Marks inactive the active patches of each segment that disagree with the segment's
/// best-scoring patch by more than `max_residual_px` at any corner: a patch that slid onto an
/// occluder or onto the other leg, even with a fair score. The operator's patches lead the
/// program's [`PatchSpec::backup`] ones by [`OPERATOR_LEAD_SCORE`]: a backup adds to them
/// where it agrees, carries the segment where they are lost, and outweighs one that scores
/// clearly worse. A patch `missed` (not active) in the previous frame leads by
/// [`MISSED_LEAD_SCORE`] less.
fn reject_inconsistent(
    setup: &TrialSetup,
    matches: &mut [(Match, bool)],
    missed: &[bool],
    max_residual_px: f64,
) {
    let lead = |i: usize, spec: &PatchSpec, m: &Match| {
        m.score
            + if spec.backup {
                0.0
            } else {
                OPERATOR_LEAD_SCORE
            }
            - if missed[i] { MISSED_LEAD_SCORE } else { 0.0 }
    };
    let mut segments: Vec<Segment> = setup.patches.iter().map(|p| p.segment).collect();
    segments.sort();
    segments.dedup();
    for segment in segments {
        let best = setup
            .patches
            .iter()
            .zip(matches.iter())
            .enumerate()
            .filter(|(_, (spec, (_, active)))| spec.segment == segment && *active)
            .max_by(|a, b| lead(a.0, a.1 .0, &a.1 .1 .0).total_cmp(&lead(b.0, b.1 .0, &b.1 .1 .0)))
            .map(|(i, _)| i);
        let Some(best) = best else { continue };
        let reference = setup.patches[best].pose();
        let found = matches[best].0.pose;
        let hypothesis = RigidTransform {
            angle_deg: found.angle_deg - reference.angle_deg,
            tx_px: 0.0,
            ty_px: 0.0,
        };
        let moved = hypothesis.apply(reference.center);
        let hypothesis = RigidTransform {
            tx_px: found.center.x - moved.x,
            ty_px: found.center.y - moved.y,
            ..hypothesis
        };
        for (spec, (m, active)) in setup.patches.iter().zip(matches.iter_mut()) {
            if spec.segment != segment || !*active {
                continue;
            }
            let (hw, hh) = (
                f64::from(spec.size_px[0]) / 2.0,
                f64::from(spec.size_px[1]) / 2.0,
            );
            let implied = hypothesis.apply_pose(spec.pose());
            let residual = [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
                .iter()
                .map(|&(dx, dy)| {
                    implied
                        .point_at(dx, dy)
                        .to(m.pose.point_at(dx, dy))
                        .length_px()
                })
                .fold(0.0, f64::max);
            if residual > max_residual_px {
                *active = false;
            }
        }
    }
}

/// The least score at which a late patch ([`PatchSpec::late`]) is active: its template is a
/// few frames old, so where it is right it scores high; one that had wandered to 0.80 on the
/// background had thrown out an operator's patch at 0.75 and lost the hip for 4 frames.
pub const LATE_MIN_SCORE: f64 = 0.9;

/// A late patch active in the previous frame of the pass stays active down to this score
/// (from [`LATE_MIN_SCORE`]): a child's late pelvis patch, the only one on the pelvis, scored
/// 0.89 on two frames among 0.90-0.93 and the hip was lost on both (85 → 90 of 90 frames).
pub const LATE_HOLD_SCORE: f64 = 0.85;

/// The largest distance between where `spec` placed at `a` and at `b` puts its centre and
/// corners, pixels.
fn offset_px(spec: &PatchSpec, a: Pose, b: Pose) -> f64 {
    spec.points_at(a)
        .iter()
        .zip(spec.points_at(b))
        .map(|(p, q)| p.to(q).length_px())
        .fold(0.0, f64::max)
}

/// See [`late_stand_by`]: with both near their predictions, the late patch is the one
/// taken as wrong (on an adult's pelvis at 800×600, trusting the nearer one had put the hip
/// 1.1° off on 6 frames).
pub const LATE_JUMP_RESIDUALS: f64 = 2.0;

/// See [`late_stand_by`]: a late patch nearer its prediction than the segment's well-seen
/// others are to theirs, and outscoring them all by this, carries the segment. A pelvis
/// backup being dragged off by the arm (0.87, 1.4 px from where the pelvis's motion put it)
/// had made the late patch beside it (0.97, 1.25 px) stray, and the hip was lost on 16 of 59
/// frames of an adult crouch render (now 1); a child's hip 78 → 88 of 90 frames (RMSD 0.65 →
/// 0.39°). Without the nearer-its-prediction condition, at a margin of 0.065 or less, a
/// child's late patches born on the arm (0.98-0.99, 3-5 px off their predictions, against the
/// pelvis patch's 0.91-0.94 and 0.2-0.4 px) carried the pelvis instead: hip RMSD 0.45 → 1.45°.
pub const LATE_OUTSCORES: f64 = 0.03;

/// A segment's late patches stand in for its others only where none of those scores this
/// ([`late_stand_by`]).
pub const LATE_STANDS_IN_BELOW: f64 = 0.85;

/// Marks inactive the late patches ([`PatchSpec::late`]) of each segment that has another
/// active patch scoring [`LATE_STANDS_IN_BELOW`] or more: they only stand in for the others.
/// Their templates, taken a few frames back, outscore the reference frame's, and they carry
/// the pose of the frame they were born in.
///
/// Where a late patch scoring [`TrackerParams::widen_below_score`] or more lies farther than
/// `max_residual_px` (at a corner) from where the segment's well-seen others put it, one of
/// them moved off the segment: the one farther from where the segment's motion predicted it
/// (`predictions`, per patch). Where the late patch lies within `max_residual_px` of its
/// prediction and every well-seen other farther than [`LATE_JUMP_RESIDUALS`] times that, the
/// others jumped onto a look-alike; where it lies nearer its prediction than they do and
/// outscores them by [`LATE_OUTSCORES`], they are being dragged off by something coming over
/// them. Either way they are marked inactive and the late patch carries the segment.
/// Otherwise the late patch strayed (born on something that had moved with the pelvis for a
/// few frames, likely the arm, one had followed it 30 px away) and its entry in the returned
/// list is true.
fn late_stand_by(
    setup: &TrialSetup,
    matches: &mut [(Match, bool)],
    predictions: &[Pose],
    params: &TrackerParams,
) -> Vec<bool> {
    let mut strayed = vec![false; setup.patches.len()];
    if !setup.patches.iter().any(|p| p.late) {
        return strayed;
    }
    // How far each patch was found from where it was predicted (only which are active changes below).
    let off: Vec<f64> = (0..setup.patches.len())
        .map(|i| offset_px(&setup.patches[i], matches[i].0.pose, predictions[i]))
        .collect();
    let mut segments: Vec<Segment> = setup.patches.iter().map(|p| p.segment).collect();
    segments.sort();
    segments.dedup();
    for segment in segments {
        let seen: Vec<usize> = (0..setup.patches.len())
            .filter(|&i| {
                let spec = &setup.patches[i];
                spec.segment == segment
                    && !spec.late
                    && matches[i].1
                    && matches[i].0.score >= LATE_STANDS_IN_BELOW
            })
            .collect();
        if seen.is_empty() {
            continue;
        }
        let late: Vec<usize> = (0..setup.patches.len())
            .filter(|&i| setup.patches[i].segment == segment && setup.patches[i].late)
            .collect();
        for &i in &late {
            matches[i].1 = false;
        }
        let Some(t) = segment_transform(setup, matches, segment) else {
            continue;
        };
        for &i in &late {
            let (m, _) = matches[i];
            let spec = &setup.patches[i];
            if m.score < params.widen_below_score {
                continue;
            }
            if offset_px(spec, t.apply_pose(spec.pose()), m.pose) <= params.max_residual_px {
                continue;
            }
            let others_off = seen.iter().map(|&j| off[j]).fold(f64::INFINITY, f64::min);
            let others_best = seen
                .iter()
                .map(|&j| matches[j].0.score)
                .fold(f64::NEG_INFINITY, f64::max);
            let jumped = others_off > LATE_JUMP_RESIDUALS * params.max_residual_px;
            let dragged = m.score >= others_best + LATE_OUTSCORES && off[i] < others_off;
            if off[i] <= params.max_residual_px && (jumped || dragged) {
                for &j in &seen {
                    matches[j].1 = false;
                }
                matches[i].1 = true;
            } else {
                strayed[i] = true;
            }
        }
    }
    strayed
}

/// A seen segment's joint closed by a patch found on the static background within this
/// fraction of the longer axis (at least [`MIN_JOINT_GAP_PX`] / 2) makes the patch seen again
/// when its segment has no other; tracked joints stay within a pixel on the renders.
pub const BACKGROUND_JOINT_GAP_FRACTION: f64 = 0.03;

/// Makes active again the patches the [`BackgroundCheck`] found on the static background, of
/// each segment left with no active patch, when the segment fitted on them alone keeps its
/// joint with a neighbour seen by its own active patches closed within
/// [`BACKGROUND_JOINT_GAP_FRACTION`]. A foot resting through stance stands in the clip's
/// median, so the median calls it background as the heel rises; a patch left on the
/// background does not stay hinged at a walking leg's joint.
fn seen_again_at_joints(setup: &TrialSetup, matches: &mut [(Match, bool)], on_background: &[bool]) {
    if !on_background.contains(&true) {
        return;
    }
    let mut segments: Vec<Segment> = setup.patches.iter().map(|p| p.segment).collect();
    segments.sort();
    segments.dedup();
    let seen: BTreeMap<Segment, RigidTransform> = segments
        .iter()
        .filter_map(|&s| Some((s, segment_transform(setup, matches, s)?)))
        .collect();
    for &segment in &segments {
        if seen.contains_key(&segment) {
            continue;
        }
        let candidates: Vec<usize> = (0..setup.patches.len())
            .filter(|&i| setup.patches[i].segment == segment && on_background[i])
            .collect();
        if candidates.is_empty() {
            continue;
        }
        let trial: Vec<(Match, bool)> = matches
            .iter()
            .enumerate()
            .map(|(i, &(m, _))| (m, candidates.contains(&i)))
            .collect();
        let Some(t) = segment_transform(setup, &trial, segment) else {
            continue;
        };
        let hinged = JOINTS.iter().any(|&(a, b, name)| {
            let other = match (a == segment, b == segment) {
                (true, _) => b,
                (_, true) => a,
                _ => return false,
            };
            let (Some(&joint), Some(&to), Some(la), Some(lb)) = (
                setup.landmarks.get(name),
                seen.get(&other),
                axis_length_px(setup, a),
                axis_length_px(setup, b),
            ) else {
                return false;
            };
            let tolerance =
                (BACKGROUND_JOINT_GAP_FRACTION * la.max(lb)).max(MIN_JOINT_GAP_PX / 2.0);
            t.apply(joint).to(to.apply(joint)).length_px() <= tolerance
        });
        if hinged {
            for &i in &candidates {
                matches[i].1 = true;
            }
        }
    }
}

/// The clip's grey background for [`BackgroundCheck`], and its first and last frames: the
/// temporal median of `samples` frames spread over the clip (both ends among them), taken at
/// every other pixel of every other row and spread back over the 2 x 2 blocks. The check counts
/// a patch's pixels that differ from the background, which the coarse grid answers as well, at
/// a quarter of the work: the full median of 25 frames cost a 50-frame 640 x 480 trial 65 ms,
/// a third of its tracking time.
fn coarse_background(
    source: &mut dyn FrameSource,
    frame_count: usize,
    samples: usize,
) -> Result<(FloatImage, [FloatImage; 2]), TrackError> {
    let indices = sampled_frames(&(0..=frame_count - 1), samples.max(2));
    let mut coarse: Vec<GrayImage> = Vec::with_capacity(indices.len());
    let (mut w, mut h) = (0, 0);
    for index in indices {
        let rgb = source.frame(index)?.rgb;
        (w, h) = rgb.dimensions();
        let (cw, ch) = (w.div_ceil(2) as usize, h.div_ceil(2) as usize);
        let (raw, row_len) = (rgb.as_raw(), w as usize * 3);
        let mut luma = Vec::with_capacity(cw * ch);
        for y in 0..ch {
            let row = &raw[2 * y * row_len..(2 * y + 1) * row_len];
            luma.extend((0..cw).map(|x| luma_bt601(&row[6 * x..6 * x + 3])));
        }
        coarse.push(GrayImage::from_raw(cw as u32, ch as u32, luma).expect("sized"));
    }
    let refs: Vec<&GrayImage> = coarse.iter().collect();
    let median = temporal_median_gray(&refs)?;
    let first = expand_2x(&coarse[0], w, h);
    let last = expand_2x(&coarse[coarse.len() - 1], w, h);
    Ok((expand_2x(&median, w, h), [first, last]))
}

/// A half-size image spread back over `w` x `h` pixels, each value over its 2 x 2 block.
fn expand_2x(coarse: &GrayImage, w: u32, h: u32) -> FloatImage {
    let cw = coarse.width() as usize;
    let mut out = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h as usize {
        let row = &coarse.as_raw()[(y / 2) * cw..(y / 2 + 1) * cw];
        out.extend((0..w as usize).map(|x| f32::from(row[x / 2])));
    }
    FloatImage::from_raw(w, h, out).expect("sized")
}

/// The share of a patch's pixels (`sample`) farther than `min_difference` grey levels from
/// the background behind them (`behind`, sampled at the same pose).
fn foreground_fraction(sample: &FloatImage, behind: &FloatImage, min_difference: f32) -> f64 {
    let n = sample.as_raw().len().max(1);
    let differing = sample
        .as_raw()
        .iter()
        .zip(behind.as_raw())
        .filter(|(a, b)| (*a - *b).abs() > min_difference)
        .count();
    differing as f64 / n as f64
}

fn template_at(
    frame: &FloatImage,
    pose: Pose,
    w: u32,
    h: u32,
    keep: Option<&[bool]>,
) -> Option<Template> {
    let mut sample = FloatImage::new(w, h);
    sample_patch(frame, pose, w, h, &mut sample);
    match keep {
        Some(keep) => Template::with_mask(&sample, keep).ok(),
        None => Template::new(&sample).ok(),
    }
}

/// Which pixels of a patch lie on the subject in the reference frame's foreground mask;
/// `None` (use them all) when almost all or too few do.
fn patch_keep(mask: &FloatImage, pose: Pose, w: u32, h: u32) -> Option<Vec<bool>> {
    let mut sample = FloatImage::new(w, h);
    sample_patch(mask, pose, w, h, &mut sample);
    let inside: Vec<bool> = sample.as_raw().iter().map(|&v| v >= 127.5).collect();
    // Erode by one pixel: a pixel on the silhouette's edge is part background.
    let (w, h) = (w as usize, h as usize);
    let at = |x: isize, y: isize| {
        x < 0 || y < 0 || x as usize >= w || y as usize >= h || inside[y as usize * w + x as usize]
    };
    let keep: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            inside[i] && at(x - 1, y) && at(x + 1, y) && at(x, y - 1) && at(x, y + 1)
        })
        .collect();
    let fraction = keep.iter().filter(|&&k| k).count() as f64 / keep.len().max(1) as f64;
    (MIN_KEPT_FRACTION..0.98)
        .contains(&fraction)
        .then_some(keep)
}

/// A patch with less of its area on the foreground than this is matched whole: the mask
/// there is more likely wrong than the patch misplaced.
const MIN_KEPT_FRACTION: f64 = 0.3;

/// Joints of the protocols' chains: two segments and the landmark they share (or that lies
/// on the joint), as `(proximal, distal, landmark)`.
const JOINTS: &[(Segment, Segment, &str)] = &[
    (Segment::Pelvis, Segment::Thigh, "GT"),
    (Segment::Thigh, Segment::Shank, "LE"),
    (Segment::Shank, Segment::Foot, "LM"),
    (Segment::Shank, Segment::Rearfoot, "LM"),
    (Segment::Rearfoot, Segment::Forefoot, "VM"),
];

/// For each joint of the chain whose two segments have a pose: how far apart the two
/// segments carry the joint's landmark, pixels. Rigid segments hinged near the landmark keep
/// this small; a segment whose patches jumped to the other leg or an occluder opens it.
pub fn joint_gaps_px(
    setup: &TrialSetup,
    segment_poses: &[SegmentPose],
) -> Vec<(Segment, Segment, f64)> {
    named_joint_gaps_px(setup, segment_poses)
        .into_iter()
        .map(|(a, b, _, gap_px)| (a, b, gap_px))
        .collect()
}

/// [`joint_gaps_px`] with each joint's landmark name.
fn named_joint_gaps_px(
    setup: &TrialSetup,
    segment_poses: &[SegmentPose],
) -> Vec<(Segment, Segment, &'static str, f64)> {
    let pose = |s: Segment| pose_of(segment_poses, s);
    JOINTS
        .iter()
        .filter_map(|&(a, b, name)| {
            let (ta, tb, &point) = (pose(a)?, pose(b)?, setup.landmarks.get(name)?);
            Some((a, b, name, ta.apply(point).to(tb.apply(point)).length_px()))
        })
        .collect()
}

/// `segment`'s pose in `segment_poses`, if it has one.
fn pose_of(segment_poses: &[SegmentPose], segment: Segment) -> Option<RigidTransform> {
    segment_poses
        .iter()
        .find(|p| p.segment == segment)
        .and_then(|p| p.image_from_reference)
}

/// The segment's transform predicted from its history (constant velocity), as [`predict`]
/// does for one patch; the identity before any motion is known.
fn predict_transform(history: Option<&SegmentHistory>, params: &TrackerParams) -> RigidTransform {
    let Some(h) = history else {
        return RigidTransform::default();
    };
    let Some(previous) = h.previous else {
        return h.last;
    };
    // The last step's motion (last ∘ previous⁻¹) applied once more, scaled by the gain:
    // angle θ_l + δ, translation t_l + g R(δ) (t_l − t_p).
    let g = params.velocity_gain;
    let delta_deg = g * (h.last.angle_deg - previous.angle_deg);
    let step = RigidTransform {
        angle_deg: delta_deg,
        ..RigidTransform::default()
    }
    .apply(ImagePoint::new(
        h.last.tx_px - previous.tx_px,
        h.last.ty_px - previous.ty_px,
    ));
    RigidTransform {
        angle_deg: h.last.angle_deg + delta_deg,
        tx_px: h.last.tx_px + g * step.x,
        ty_px: h.last.ty_px + g * step.y,
    }
}

/// Length of the segment's axis in the reference frame, pixels (`None` without one).
fn axis_length_px(setup: &TrialSetup, segment: Segment) -> Option<f64> {
    let axis = setup
        .protocol
        .axes()
        .iter()
        .find(|a| a.segment == segment)?;
    let (a, b) = (
        setup.landmarks.get(axis.from)?,
        setup.landmarks.get(axis.to)?,
    );
    Some(a.to(*b).length_px())
}

/// The kinematic chain check of [`TrackerParams::max_joint_gap_fraction`], on this frame's
/// matches: the segment of an open joint that moved farther from its prediction is matched
/// again from the pose hinged at the other segment's joint; if its joint still gaps, its
/// patches are made inactive (no pose, empty angles) rather than kept on the wrong leg.
#[allow(clippy::too_many_arguments)]
fn repair_joints(
    frame: &FloatImage,
    background: Option<&FloatImage>,
    setup: &TrialSetup,
    states: &[PatchState],
    scratches: &mut [SearchScratch],
    history: &BTreeMap<Segment, SegmentHistory>,
    params: &TrackerParams,
    fraction: f64,
    matches: &mut [(Match, bool)],
    next_templates: &mut [Option<Template>],
) -> Result<(), TrackError> {
    for &(a, b, name) in JOINTS {
        let Some(&joint) = setup.landmarks.get(name) else {
            continue;
        };
        let (Some(ta), Some(tb)) = (
            segment_transform(setup, matches, a),
            segment_transform(setup, matches, b),
        ) else {
            continue;
        };
        let (Some(la), Some(lb)) = (axis_length_px(setup, a), axis_length_px(setup, b)) else {
            continue;
        };
        let tolerance = (fraction * la.max(lb)).max(MIN_JOINT_GAP_PX);
        let gap = |ta: RigidTransform, tb: RigidTransform| {
            ta.apply(joint).to(tb.apply(joint)).length_px()
        };
        let open_px = gap(ta, tb);
        if open_px <= tolerance {
            continue;
        }
        let moved = |s: Segment, t: RigidTransform| {
            let p = predict_transform(history.get(&s), params);
            p.apply(joint).to(t.apply(joint)).length_px()
        };
        let (wrong, right) = if moved(a, ta) >= moved(b, tb) {
            (a, tb)
        } else {
            (b, ta)
        };
        // Hinged at the other segment's joint, turned as predicted.
        let predicted = predict_transform(history.get(&wrong), params);
        let (again, indices) = rematch_hinged(
            frame,
            background,
            setup,
            states,
            scratches,
            params,
            matches,
            Hinge {
                segment: wrong,
                joint,
                angle_deg: predicted.angle_deg,
                target: right.apply(joint),
            },
            params.min_score,
        )?;
        let fixed = segment_transform(setup, &again, wrong).filter(|&t| {
            gap(
                if wrong == a { t } else { ta },
                if wrong == b { t } else { tb },
            ) <= tolerance
        });
        for &i in &indices {
            if fixed.is_some() {
                matches[i] = again[i];
            } else if open_px > GROSS_JOINT_GAP * tolerance {
                matches[i].1 = false;
            } else {
                // Not repaired, not grossly wrong: the measured pose stands.
                continue;
            }
            next_templates[i] = None;
        }
    }
    Ok(())
}

/// Whether two segments carrying their joint `gap_px` apart, the longer of them
/// `longer_px`, are too far apart for the angles that use either ([`MAX_JOINT_GAP_FOR_ANGLES`]).
fn too_open_for_angles(gap_px: f64, longer_px: f64) -> bool {
    gap_px > MAX_JOINT_GAP_FOR_ANGLES * longer_px.max(MIN_JOINT_GAP_PX)
}

/// Where a segment is searched again: turned by `angle_deg` from its reference pose and
/// moved so that its `joint` landmark lies on `target`.
struct Hinge {
    segment: Segment,
    joint: ImagePoint,
    angle_deg: f64,
    target: ImagePoint,
}

/// A frame's matches with one segment's patches matched again, and those patches' indices.
type Rematched = (Vec<(Match, bool)>, Vec<usize>);

/// `matches` with the hinge's segment's patches matched again from the hinged pose: each from
/// its reference template, in the usual window, with the rotation search at least
/// ±[`HINGED_ROTATION_DEG`]; active when it scores `min_score` or more, is not covered and
/// agrees with the others ([`reject_inconsistent`]). Also returns the indices of those patches.
#[allow(clippy::too_many_arguments)]
fn rematch_hinged(
    frame: &FloatImage,
    background: Option<&FloatImage>,
    setup: &TrialSetup,
    states: &[PatchState],
    scratches: &mut [SearchScratch],
    params: &TrackerParams,
    matches: &[(Match, bool)],
    hinge: Hinge,
    min_score: f64,
) -> Result<Rematched, TrackError> {
    let turned = RigidTransform {
        angle_deg: hinge.angle_deg,
        ..RigidTransform::default()
    }
    .apply(hinge.joint);
    let hinged = RigidTransform {
        angle_deg: hinge.angle_deg,
        tx_px: hinge.target.x - turned.x,
        ty_px: hinge.target.y - turned.y,
    };
    let search = TrackerParams {
        search: SearchParams {
            rotation_range_deg: params.search.rotation_range_deg.max(HINGED_ROTATION_DEG),
            ..params.search.clone()
        },
        ..params.clone()
    };
    let indices: Vec<usize> = (0..setup.patches.len())
        .filter(|&i| setup.patches[i].segment == hinge.segment)
        .collect();
    let mut again = matches.to_vec();
    for &i in &indices {
        // Not a late patch: it stands in where its segment's others are not seen, and is not
        // what finds them again.
        let state = &states[i];
        if setup.patches[i].late {
            again[i].1 = false;
            continue;
        }
        let fresh = PatchState {
            current_template: None,
            misses: 0,
            reference_template: state.reference_template.clone(),
            keep: state.keep.clone(),
            streak: Vec::new(),
            strayed: false,
            ..*state
        };
        let at = hinged.apply_pose(state.reference_pose);
        let m = match_patch(frame, background, &fresh, at, &search, &mut scratches[i])?;
        again[i] = (
            m.found,
            m.found.score >= least_score(&setup.patches[i], min_score, params)
                && m.covered_fraction <= params.max_covered_fraction,
        );
    }
    // Found again, they must agree with one another as on the usual path: a child's thigh
    // backup stuck on a box of the background, matched again with the thigh's others hinged at
    // the knee, had turned the thigh 9° there (hip and knee RMSD 1.50°/1.42° → 0.59°/0.17°).
    let missed = vec![false; again.len()];
    reject_inconsistent(setup, &mut again, &missed, params.max_residual_px);
    Ok((again, indices))
}

/// [`TrackerParams::reacquire_at_joints`] on this frame's matches, along the chain in order
/// (a thigh found again from the pelvis lends its knee to a lost shank).
#[allow(clippy::too_many_arguments)]
fn reacquire_at_joints(
    frame: &FloatImage,
    background: Option<&FloatImage>,
    setup: &TrialSetup,
    states: &[PatchState],
    scratches: &mut [SearchScratch],
    history: &BTreeMap<Segment, SegmentHistory>,
    joint_turns: &BTreeMap<(Segment, Segment), JointSeen>,
    frame_index: usize,
    params: &TrackerParams,
    matches: &mut [(Match, bool)],
    next_templates: &mut [Option<Template>],
) -> Result<(), TrackError> {
    for &(a, b, name) in JOINTS {
        let Some(&joint) = setup.landmarks.get(name) else {
            continue;
        };
        let (Some(la), Some(lb)) = (axis_length_px(setup, a), axis_length_px(setup, b)) else {
            continue;
        };
        let tolerance = (REACQUIRE_GAP_FRACTION * la.max(lb)).max(MIN_JOINT_GAP_PX);
        // Too far apart for an angle; or, at a joint whose landmark lies on the joint's axis
        // ([`ANCHORED_JOINTS`]), farther apart than a tracked joint ever is: a small forefoot
        // patch left behind by a foot that jumped farther than its window while its rearfoot
        // was found.
        let open = |gap_px: f64| {
            too_open_for_angles(gap_px, la.max(lb))
                || (ANCHORED_JOINTS.contains(&name) && gap_px > tolerance)
        };
        // Or seen only by marginal matches (a patch sliding as the arm covers it) and a few
        // pixels open ([`weakly_open`]).
        let (lost, found) = match (
            segment_transform(setup, matches, a),
            segment_transform(setup, matches, b),
        ) {
            (Some(ta), None) => (b, ta),
            (None, Some(tb)) => (a, tb),
            // Both posed, but too far apart: the weaker is lost; seen by as many patches, the
            // one that carries the joint farther from where its motion so far puts it (not at
            // the hip, whose landmark lies centimetres off the joint's centre). A shank patch
            // that slid 21° onto the other leg, scoring 0.94 beside its foot's 0.93, had kept
            // the shank and sent the foot to be searched at its wrong ankle: knee and ankle
            // 18° off.
            (Some(ta), Some(tb)) => {
                let gap_px = ta.apply(joint).to(tb.apply(joint)).length_px();
                let weaker = less_seen(setup, matches, a, b);
                let other = |lost: Segment| if lost == a { tb } else { ta };
                if open(gap_px) {
                    let moved = |s: Segment, t: RigidTransform| {
                        predict_transform(history.get(&s), params)
                            .apply(joint)
                            .to(t.apply(joint))
                            .length_px()
                    };
                    let lost = if name == "GT"
                        || support(setup, matches, a).0 != support(setup, matches, b).0
                    {
                        weaker
                    } else if moved(a, ta) > moved(b, tb) {
                        a
                    } else {
                        b
                    };
                    (lost, other(lost))
                } else if weakly_open(setup, matches, name, weaker, gap_px, la.max(lb), params) {
                    (weaker, other(weaker))
                } else {
                    continue;
                }
            }
            _ => continue,
        };
        // The neighbour lends its joint only when all of it is seen, and well: on the real
        // outdoor clip a thigh half slid onto the other leg had found that leg's shank.
        let anchor = if lost == a { b } else { a };
        let (seen, score_sum) = support(setup, matches, anchor);
        let patches_of = |s: Segment| setup.patches.iter().filter(|p| p.segment == s).count();
        if patches_of(lost) == 0
            || seen < patches_of(anchor)
            || score_sum < params.widen_below_score * seen as f64
        {
            continue;
        }
        // Only a joint seen closed lately: after a long loss its angle is not known. But the
        // pelvis barely turns: a single pelvis patch under a swinging arm that had settled on
        // the background stayed there long after the arm had gone (a child's crouch walk:
        // hip measured on 36 of 90 frames).
        let Some(&seen) = joint_turns.get(&(a, b)) else {
            continue;
        };
        let recent = frame_index.abs_diff(seen.frame) <= REACQUIRE_WITHIN_FRAMES;
        if !recent && lost != Segment::Pelvis {
            continue;
        }
        // Turned with its neighbour, at the joint's angle when it was last seen closed (a joint
        // turns by a few degrees a frame, a segment by the sum of its own and its neighbour's
        // turns; the last poses may be the wrong ones that opened the joint); a pelvis lost
        // for longer, at its own turn then.
        let angle_deg = if !recent {
            seen.proximal_deg
        } else if lost == b {
            found.angle_deg + seen.turn_deg
        } else {
            found.angle_deg - seen.turn_deg
        };
        let target = found.apply(joint);
        // Taken back only on matches as good as ones that keep the usual window.
        let (again, indices) = rematch_hinged(
            frame,
            background,
            setup,
            states,
            scratches,
            params,
            matches,
            Hinge {
                segment: lost,
                joint,
                angle_deg,
                target,
            },
            params.min_score.max(params.widen_below_score),
        )?;
        let closed = segment_transform(setup, &again, lost)
            .is_some_and(|t| t.apply(joint).to(target).length_px() <= tolerance);
        if !closed {
            continue;
        }
        for &i in &indices {
            matches[i] = again[i];
            next_templates[i] = None;
        }
    }
    Ok(())
}

/// A segment seen only by matches scoring under [`TrackerParams::widen_below_score`] that
/// carries a joint this fraction of the longer axis (at least [`MIN_JOINT_GAP_PX`]) from its
/// neighbour is searched again hinged there ([`TrackerParams::reacquire_at_joints`]), and
/// where that fails its angles are not measured (its pose still predicts the next frame).
/// Tracked joints stay within a pixel on the renders; a thigh patch sliding as the arm covered
/// it opened the knee by 9 px and read it 7.5° off.
pub const WEAK_JOINT_GAP_FRACTION: f64 = 0.03;

/// Whether `weaker`, of two segments that carry the joint `joint` `gap_px` apart (the longer
/// axis `longer_px`), is seen only by marginal matches and opens the joint beyond
/// [`WEAK_JOINT_GAP_FRACTION`]. Not at the hip: the greater trochanter lies centimetres from
/// the hip's centre, so its gap is no evidence (and hinged there, a pelvis half under the arm
/// was found on the arm: hip RMSD 1.44° → 19.7° on a lower-limb render).
fn weakly_open(
    setup: &TrialSetup,
    matches: &[(Match, bool)],
    joint: &str,
    weaker: Segment,
    gap_px: f64,
    longer_px: f64,
    params: &TrackerParams,
) -> bool {
    let (n, sum) = support(setup, matches, weaker);
    joint != "GT"
        && n > 0
        && sum < params.widen_below_score * n as f64
        && gap_px > (WEAK_JOINT_GAP_FRACTION * longer_px).max(MIN_JOINT_GAP_PX)
}

/// Stores, for each joint of the chain whose two segments carry it within
/// [`REACQUIRE_GAP_FRACTION`] of the longer axis and whose angle (where the protocol has one)
/// was measured, the second segment's turn less the first's.
fn record_joint_turns(
    setup: &TrialSetup,
    measured: &FrameTracking,
    frame_index: usize,
    joint_turns: &mut BTreeMap<(Segment, Segment), JointSeen>,
) {
    let pose = |s: Segment| pose_of(&measured.segments, s);
    let unmeasured = |angle: Angle| {
        measured
            .angles
            .iter()
            .any(|v| v.angle == angle && v.value_deg.is_none())
    };
    for &(a, b, name) in JOINTS {
        let (Some(ta), Some(tb), Some(&joint)) = (pose(a), pose(b), setup.landmarks.get(name))
        else {
            continue;
        };
        let (Some(la), Some(lb)) = (axis_length_px(setup, a), axis_length_px(setup, b)) else {
            continue;
        };
        let angle = match b {
            Segment::Thigh => Angle::HipFlexion,
            Segment::Shank => Angle::KneeFlexion,
            Segment::Forefoot => Angle::ForefootDorsiflexion,
            _ => Angle::AnkleDorsiflexion,
        };
        let tolerance = (REACQUIRE_GAP_FRACTION * la.max(lb)).max(MIN_JOINT_GAP_PX);
        if !unmeasured(angle) && ta.apply(joint).to(tb.apply(joint)).length_px() <= tolerance {
            joint_turns.insert(
                (a, b),
                JointSeen {
                    turn_deg: tb.angle_deg - ta.angle_deg,
                    proximal_deg: ta.angle_deg,
                    frame: frame_index,
                },
            );
        }
    }
}

/// Of `a` and `b`, the less seen ([`support`]); `b` on a tie.
fn less_seen(setup: &TrialSetup, matches: &[(Match, bool)], a: Segment, b: Segment) -> Segment {
    if support(setup, matches, a) < support(setup, matches, b) {
        a
    } else {
        b
    }
}

/// How well a segment is seen in this frame: its active patches, then their summed score.
fn support(setup: &TrialSetup, matches: &[(Match, bool)], segment: Segment) -> (usize, f64) {
    setup
        .patches
        .iter()
        .zip(matches)
        .filter(|(spec, (_, active))| spec.segment == segment && *active)
        .fold((0, 0.0), |(n, sum), (_, (m, _))| (n + 1, sum + m.score))
}

/// The segment's pose from its active patches (centres and corners, weighted by score²).
fn segment_transform(
    setup: &TrialSetup,
    matches: &[(Match, bool)],
    segment: Segment,
) -> Option<RigidTransform> {
    fit_rigid(&segment_points(setup, matches, segment))
}

/// The points [`segment_transform`] fits: each active patch's centre and corners in the
/// reference frame and where this frame's match puts them, weighted by its score².
fn segment_points(
    setup: &TrialSetup,
    matches: &[(Match, bool)],
    segment: Segment,
) -> Vec<(ImagePoint, ImagePoint, f64)> {
    let mut pairs = Vec::new();
    for (spec, (m, active)) in setup.patches.iter().zip(matches) {
        if spec.segment != segment || !*active {
            continue;
        }
        let weight = m.score.max(0.0).powi(2);
        let from = spec.fit_points_at(spec.pose());
        let to = spec.fit_points_at(m.pose);
        pairs.extend(from.into_iter().zip(to).map(|(a, b)| (a, b, weight)));
    }
    pairs
}

/// The joints [`TrackerParams::joint_anchor_weight`] anchors: those whose landmark lies on
/// the joint's axis, the lateral malleolus (the ankle's) and the fifth metatarsal head (the
/// metatarsophalangeal joints'). The greater trochanter lies centimetres from the hip's
/// centre, and on the real outdoor clip a knee anchored at the lateral epicondyle jumped by
/// 5-10° between neighbouring stance frames that its patches alone read smoothly.
pub const ANCHORED_JOINTS: &[&str] = &["LM", "VM"];

/// The joints that, kept closed, back a segment whose other joint is pulled apart (that one
/// keeps its angles, the other loses them): [`ANCHORED_JOINTS`] and the knee. A child's single
/// pelvis patch gone far off under the arm had taken the thigh's angles with it, though the
/// thigh kept the knee closed with the shank: knee measured on 66 of 90 frames.
pub const BACKING_JOINTS: &[&str] = &["LM", "VM", "LE"];

/// The segments' poses from their active patches, with [`TrackerParams::joint_anchor_weight`]
/// `weight` at the [`ANCHORED_JOINTS`]: along the chain, the less seen segment of each such
/// joint its two segments carry within [`ANCHOR_GAP_FRACTION`] of the longer axis is fitted
/// again with the other's joint as one more point (a segment anchored at two joints keeps
/// both), weighing `weight (1 − s) / s` times all its patches' points together, `s` the mean
/// score of its active patches.
fn anchored_segment_poses(
    setup: &TrialSetup,
    segments: &[Segment],
    matches: &[(Match, bool)],
    weight: f64,
) -> Vec<SegmentPose> {
    let mut points: BTreeMap<Segment, Vec<(ImagePoint, ImagePoint, f64)>> = segments
        .iter()
        .map(|&s| (s, segment_points(setup, matches, s)))
        .collect();
    let mut poses: Vec<SegmentPose> = segments
        .iter()
        .map(|&segment| SegmentPose {
            segment,
            image_from_reference: fit_rigid(&points[&segment]),
        })
        .collect();
    if weight <= 0.0 {
        return poses;
    }
    // Each segment's patches' weight in all, before any anchor.
    let own_weight: BTreeMap<Segment, f64> = points
        .iter()
        .map(|(&s, pairs)| (s, pairs.iter().map(|p| p.2).sum()))
        .collect();
    for &(a, b, name) in JOINTS.iter().filter(|j| ANCHORED_JOINTS.contains(&j.2)) {
        let (Some(&centre), Some(la), Some(lb)) = (
            setup.landmarks.get(name),
            axis_length_px(setup, a),
            axis_length_px(setup, b),
        ) else {
            continue;
        };
        let (Some(ta), Some(tb)) = (pose_of(&poses, a), pose_of(&poses, b)) else {
            continue;
        };
        let tolerance = (ANCHOR_GAP_FRACTION * la.max(lb)).max(MIN_JOINT_GAP_PX);
        if ta.apply(centre).to(tb.apply(centre)).length_px() > tolerance {
            continue;
        }
        // The less seen: the one whose patches tell its turn less well (a forefoot's one small
        // patch against a rearfoot's longer one, or its two).
        let (weak, strong) = if turn_information(&points[&a]) < turn_information(&points[&b]) {
            (a, tb)
        } else {
            (b, ta)
        };
        // A patch's pose scatters about as (1 − s) / s, s its correlation coefficient (the
        // noise-to-signal ratio of the match); the anchor's error, the joint's own slack, does
        // not.
        let (n, score_sum) = support(setup, matches, weak);
        let s = (score_sum / n.max(1) as f64).clamp(0.05, 1.0);
        let Some(pairs) = points.get_mut(&weak) else {
            continue;
        };
        pairs.push((
            centre,
            strong.apply(centre),
            weight * (1.0 - s) / s * own_weight[&weak],
        ));
        let refit = fit_rigid(pairs);
        if let Some(pose) = poses.iter_mut().find(|p| p.segment == weak) {
            pose.image_from_reference = refit;
        }
    }
    poses
}

/// How well fitted points tell a segment's turn: their weighted second moment about their
/// weighted centroid, in the reference frame (px²; 0 for none).
fn turn_information(pairs: &[(ImagePoint, ImagePoint, f64)]) -> f64 {
    let total: f64 = pairs.iter().map(|p| p.2).sum();
    if total <= 0.0 {
        return 0.0;
    }
    let (cx, cy) = pairs.iter().fold((0.0, 0.0), |(x, y), (a, _, w)| {
        (x + w * a.x / total, y + w * a.y / total)
    });
    pairs
        .iter()
        .map(|(a, _, w)| w * ((a.x - cx).powi(2) + (a.y - cy).powi(2)))
        .sum()
}

/// Largest turn of the pelvis from its reference-frame tilt that gives angles, degrees. Its
/// sagittal tilt moves through a few degrees in a gait cycle, seldom over 15 in cerebral
/// palsy: a pelvis patch half under the arm was found 26-30 degrees turned, and read the hip
/// 24-28 degrees off.
pub const MAX_PELVIS_TURN_DEG: f64 = 20.0;

/// The protocol's angles from the segments' poses: each axis's reference-frame landmarks
/// carried by its segment's pose, then the spec's formulas; `None` where a segment has no
/// pose, or for the pelvis, a pose turned by over [`MAX_PELVIS_TURN_DEG`].
pub fn angles_from_segments(setup: &TrialSetup, segment_poses: &[SegmentPose]) -> Vec<AngleValue> {
    let mut thetas = SegmentThetas::default();
    for axis in setup.protocol.axes() {
        let pose = segment_poses
            .iter()
            .find(|s| s.segment == axis.segment)
            .and_then(|s| s.image_from_reference);
        let (Some(t), Some(&from), Some(&to)) = (
            pose,
            setup.landmarks.get(axis.from),
            setup.landmarks.get(axis.to),
        ) else {
            continue;
        };
        // A pelvis turned further from its reference-frame tilt than walking turns one is a
        // patch gone onto something else (an arm across it).
        if axis.segment == Segment::Pelvis && wrap_deg(t.angle_deg).abs() > MAX_PELVIS_TURN_DEG {
            continue;
        }
        let v = t.apply(from).to(t.apply(to));
        if v.length_px() > 0.0 {
            thetas.set(axis.segment, theta_deg(walk_from_image(v, setup.direction)));
        }
    }
    setup
        .protocol
        .angles()
        .iter()
        .map(|&angle| {
            let (lo, hi) = angle.plausible_range_deg();
            AngleValue {
                angle,
                value_deg: thetas.angle_deg(angle).filter(|v| (lo..=hi).contains(v)),
            }
        })
        .collect()
}

/// Segment poses, angles and quality of one frame from its patch matches.
fn measure_frame(
    setup: &TrialSetup,
    segments: &[Segment],
    frame: usize,
    time_s: f64,
    matches: &[(Match, bool)],
    params: &TrackerParams,
) -> FrameTracking {
    let anchor_weight = params.joint_anchor_weight;
    let patches = setup
        .patches
        .iter()
        .zip(matches)
        .enumerate()
        .map(|(i, (spec, (m, active)))| PatchPose {
            patch: i,
            segment: spec.segment,
            role: spec.role,
            pose: m.pose,
            score: m.score,
            active: *active,
        })
        .collect::<Vec<_>>();
    let segment_poses = anchored_segment_poses(setup, segments, matches, anchor_weight);
    // Two segments that carry their shared joint half a segment apart are not both right, and
    // which one is wrong is not known unless one is backed by its other joint: the angles that
    // use either (or the unbacked one) are not measured.
    let mut for_angles = segment_poses.clone();
    let gaps = named_joint_gaps_px(setup, &segment_poses);
    let longer_of = |a: Segment, b: Segment| {
        axis_length_px(setup, a)
            .unwrap_or(0.0)
            .max(axis_length_px(setup, b).unwrap_or(0.0))
    };
    // A joint its two segments carry within REACQUIRE_GAP_FRACTION of the longer axis.
    let kept_closed = |a: Segment, b: Segment, gap_px: f64| {
        gap_px <= (REACQUIRE_GAP_FRACTION * longer_of(a, b)).max(MIN_JOINT_GAP_PX)
    };
    // A segment that keeps its other joint closed with a third segment, at one of the
    // [`BACKING_JOINTS`], is backed by it.
    let backed = |s: Segment, other: Segment| {
        gaps.iter().any(|&(a, b, name, gap_px)| {
            let third = if a == s {
                b
            } else if b == s {
                a
            } else {
                return false;
            };
            third != other && BACKING_JOINTS.contains(&name) && kept_closed(a, b, gap_px)
        })
    };
    // The pelvis has no other joint to back it: where it opens the hip by more than
    // REACQUIRE_GAP_FRACTION of the longer axis while the thigh keeps the knee closed with the
    // shank, the pelvis is the one gone (onto an arm swinging across it).
    let closed = |name: &str| {
        gaps.iter()
            .any(|&(a, b, n, gap_px)| n == name && kept_closed(a, b, gap_px))
    };
    let measured = |name: &str| gaps.iter().any(|&(_, _, n, _)| n == name);
    if measured("GT") && !closed("GT") && closed("LE") {
        for pose in &mut for_angles {
            if pose.segment == Segment::Pelvis {
                pose.image_from_reference = None;
            }
        }
    }
    for &(a, b, name, gap_px) in &gaps {
        let longer_px = longer_of(a, b);
        if too_open_for_angles(gap_px, longer_px) {
            // Which one is wrong is not known, unless only one of them is backed by its other
            // neighbour (a shank that keeps the ankle closed with its foot).
            let (backs_a, backs_b) = (backed(a, b), backed(b, a));
            let (keep_a, keep_b) = (backs_a && !backs_b, backs_b && !backs_a);
            for pose in &mut for_angles {
                if (pose.segment == a && !keep_a) || (pose.segment == b && !keep_b) {
                    pose.image_from_reference = None;
                }
            }
            continue;
        }
        // A few pixels open, one of the two seen only by marginal matches: that one's
        // angles are not measured.
        if params.reacquire_at_joints {
            let weaker = less_seen(setup, matches, a, b);
            if weakly_open(setup, matches, name, weaker, gap_px, longer_px, params) {
                for pose in &mut for_angles {
                    if pose.segment == weaker {
                        pose.image_from_reference = None;
                    }
                }
            }
        }
    }
    let angles = angles_from_segments(setup, &for_angles);
    let quality = segments
        .iter()
        .map(|&segment| {
            patches
                .iter()
                .filter(|p| p.segment == segment && p.active)
                .map(|p| p.score.clamp(0.0, 1.0))
                .fold(0.0, f64::max)
        })
        .fold(1.0, f64::min);
    FrameTracking {
        frame,
        time_s,
        angles,
        quality,
        patches,
        segments: segment_poses,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job::ignore_progress;
    use crate::kinematics::thetas_from_landmarks;
    use crate::tracking::search::bilinear;
    use crate::tracking::test_util::{Lcg, Texture, VecSource};
    use crate::video::gray_from_rgb;

    /// A leg seen from the side: a textured thigh hanging from the hip and a textured shank
    /// from the knee, in front of it, over a textured static background.
    struct Leg {
        background: FloatImage,
        thigh: FloatImage,
        shank: FloatImage,
    }

    const THIGH_LEN: f64 = 70.0;
    const SHANK_LEN: f64 = 66.0;
    const THIGH_HALF_W: f64 = 15.0;
    const SHANK_HALF_W: f64 = 13.0;
    const FRAMES: usize = 13;
    const REF: usize = 6;

    /// Hip position and segment angles (image rotation of the downward axis) at frame `k`.
    fn motion(k: usize) -> (ImagePoint, f64, f64) {
        let k = k as f64;
        let hip = ImagePoint::new(50.0 + 1.6 * k, 22.0 + 0.8 * (0.5 * k).sin());
        (hip, -12.0 + 2.1 * k, -14.0 + 3.6 * k)
    }

    fn knee_ankle(hip: ImagePoint, thigh_deg: f64, shank_deg: f64) -> (ImagePoint, ImagePoint) {
        let thigh = Pose {
            center: hip,
            angle_deg: thigh_deg,
        };
        let knee = thigh.point_at(0.0, THIGH_LEN);
        let shank = Pose {
            center: knee,
            angle_deg: shank_deg,
        };
        (knee, shank.point_at(0.0, SHANK_LEN))
    }

    fn texture_image(seed: u64, w: u32, h: u32, count: usize, base: f64) -> FloatImage {
        let mut rng = Lcg::new(seed);
        let t = Texture::new(&mut rng, f64::from(w.max(h)), count, base);
        FloatImage::from_fn(w, h, |x, y| {
            image::Luma([t.at(f64::from(x), f64::from(y)) as f32])
        })
    }

    impl Leg {
        fn new() -> Self {
            Self {
                background: texture_image(1, 130, 180, 260, 90.0),
                thigh: texture_image(2, 40, 80, 90, 150.0),
                shank: texture_image(3, 40, 80, 90, 130.0),
            }
        }

        /// Body-frame coordinates `(u, v)` of image point `p` for a segment at `origin`, turned
        /// by `angle_deg`.
        fn local(p: ImagePoint, origin: ImagePoint, angle_deg: f64) -> (f64, f64) {
            let (s, c) = angle_deg.to_radians().sin_cos();
            let (dx, dy) = (p.x - origin.x, p.y - origin.y);
            (c * dx + s * dy, -s * dx + c * dy)
        }

        fn render(&self, k: usize, occluder: Option<(ImagePoint, f64)>) -> FloatImage {
            self.render_at(motion(k), occluder.as_slice(), true)
        }

        /// The leg with its hip at `.0` and its thigh and shank turned by `.1` and `.2`; with
        /// `shank` false, the shank is not drawn (hidden behind something like the background).
        fn render_at(
            &self,
            (hip, thigh_deg, shank_deg): (ImagePoint, f64, f64),
            occluders: &[(ImagePoint, f64)],
            shank: bool,
        ) -> FloatImage {
            let (knee, _) = knee_ankle(hip, thigh_deg, shank_deg);
            FloatImage::from_fn(130, 180, |x, y| {
                let p = ImagePoint::new(f64::from(x), f64::from(y));
                if occluders.iter().any(|&(c, r)| p.to(c).length_px() <= r) {
                    return image::Luma([40.0 + 0.3 * f32::from(x as u8 % 7)]);
                }
                let (u, v) = Self::local(p, knee, shank_deg);
                if shank && u.abs() <= SHANK_HALF_W && (0.0..=SHANK_LEN).contains(&v) {
                    return image::Luma([bilinear(&self.shank, u + 20.0, v + 6.0)]);
                }
                let (u, v) = Self::local(p, hip, thigh_deg);
                if u.abs() <= THIGH_HALF_W && (0.0..=THIGH_LEN).contains(&v) {
                    return image::Luma([bilinear(&self.thigh, u + 20.0, v + 6.0)]);
                }
                image::Luma([self.background.get_pixel(x, y).0[0]])
            })
        }
    }

    fn true_landmarks(k: usize) -> BTreeMap<String, ImagePoint> {
        landmarks_at(motion(k))
    }

    fn landmarks_at(
        (hip, thigh_deg, shank_deg): (ImagePoint, f64, f64),
    ) -> BTreeMap<String, ImagePoint> {
        let (knee, ankle) = knee_ankle(hip, thigh_deg, shank_deg);
        let head_of_fibula = Pose {
            center: knee,
            angle_deg: shank_deg,
        }
        .point_at(0.0, 4.0);
        [
            ("GT", hip),
            ("LE", knee),
            ("HF", head_of_fibula),
            ("LM", ankle),
        ]
        .into_iter()
        .map(|(n, p)| (n.to_string(), p))
        .collect()
    }

    fn true_knee_deg(k: usize) -> f64 {
        let lm = true_landmarks(k);
        thetas_from_landmarks(Protocol::Knee, WalkingDirection::LeftToRight, |n| {
            lm.get(n).copied()
        })
        .angle_deg(Angle::KneeFlexion)
        .expect("all landmarks")
    }

    /// Patches in body coordinates `(u, v)` of their segment, placed in the reference frame.
    fn knee_setup() -> TrialSetup {
        knee_setup_at(motion(REF))
    }

    /// [`knee_setup`] for a leg posed as `pose` in the reference frame.
    fn knee_setup_at(pose: (ImagePoint, f64, f64)) -> TrialSetup {
        let (hip, thigh_deg, shank_deg) = pose;
        let (knee, _) = knee_ankle(hip, thigh_deg, shank_deg);
        let at = |origin: ImagePoint, angle_deg: f64, u: f64, v: f64| {
            Pose {
                center: origin,
                angle_deg,
            }
            .point_at(u, v)
        };
        let patch = |segment, role, center| PatchSpec {
            segment,
            role,
            center,
            size_px: [12, 18],
            angle_deg: 0.0,
            backup: false,
            late: false,
        };
        TrialSetup {
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            reference_frame: REF,
            frame_range: (0, FRAMES - 1),
            landmarks: landmarks_at(pose),
            patches: vec![
                patch(
                    Segment::Thigh,
                    PatchRole::Front,
                    at(hip, thigh_deg, 6.0, 24.0),
                ),
                patch(
                    Segment::Thigh,
                    PatchRole::Rear,
                    at(hip, thigh_deg, -6.0, 42.0),
                ),
                patch(
                    Segment::Shank,
                    PatchRole::Front,
                    at(knee, shank_deg, 5.0, 22.0),
                ),
                patch(
                    Segment::Shank,
                    PatchRole::Rear,
                    at(knee, shank_deg, -5.0, 42.0),
                ),
            ],
        }
    }

    fn knee_run(
        source: &mut VecSource,
        setup: &TrialSetup,
        params: &TrackerParams,
    ) -> Result<TrackingRun, TrackError> {
        track_trial(source, setup, params, &mut ignore_progress)
    }

    /// The default parameters with a search window that never widens past its start.
    fn unwidened_params() -> TrackerParams {
        let params = TrackerParams::default();
        TrackerParams {
            max_search_radius_px: params.search.radius_px,
            ..params
        }
    }

    fn assert_knee_within(run: &TrackingRun, tolerance_deg: f64) -> f64 {
        assert_eq!(run.frames.len(), FRAMES);
        let mut worst: f64 = 0.0;
        for (k, f) in run.frames.iter().enumerate() {
            assert_eq!(f.frame, k);
            let got = f.angles[0].value_deg.expect("knee measured");
            let err = (got - true_knee_deg(k)).abs();
            worst = worst.max(err);
            assert!(
                err <= tolerance_deg,
                "frame {k}: knee {got:.3} vs {:.3}",
                true_knee_deg(k)
            );
        }
        worst
    }

    #[test]
    fn two_segments_give_the_drawn_knee_angle_every_frame() {
        let leg = Leg::new();
        let frames = (0..FRAMES).map(|k| leg.render(k, None)).collect();
        let mut source = VecSource::from_float(frames);
        let setup = knee_setup();
        let params = TrackerParams::default();
        let run = knee_run(&mut source, &setup, &params).expect("tracks");
        let worst = assert_knee_within(&run, 0.5);
        eprintln!("worst knee error {worst:.3} deg");
        assert!(run.report.lost_frames.is_empty());
        assert!(run.frames.iter().all(|f| f.quality > 0.9));
        // Same input twice, same output.
        let again = knee_run(&mut source, &setup, &params).expect("tracks");
        assert_eq!(run, again);
    }

    #[test]
    fn every_template_policy_tracks_the_rigid_leg() {
        let leg = Leg::new();
        let frames = (0..FRAMES).map(|k| leg.render(k, None)).collect();
        let mut source = VecSource::from_float(frames);
        let setup = knee_setup();
        for (policy, tolerance_deg) in [
            (TemplatePolicy::Reference, 0.5),
            // The thesis's policy drifts; on this short rigid sequence it stays near.
            (TemplatePolicy::LastMatch, 1.5),
        ] {
            let params = TrackerParams {
                template_policy: policy,
                ..TrackerParams::default()
            };
            let run = knee_run(&mut source, &setup, &params).expect("tracks");
            let worst = assert_knee_within(&run, tolerance_deg);
            eprintln!("{policy:?}: worst knee error {worst:.3} deg");
        }
    }

    #[test]
    fn lighting_drift_and_the_other_walking_direction_give_the_same_angles() {
        // The same leg mirrored (walking right to left), its grey levels squeezed into
        // [20, 237] so that the light below never clips, under a light whose gain grows by
        // 0.5 % and whose offset falls by 1.5 grey levels per frame. (With clipping, the
        // correlation coefficient is no longer invariant: a patch on saturated texture biases.)
        let leg = Leg::new();
        let width = 130.0;
        let mirror = |p: ImagePoint| ImagePoint::new(width - 1.0 - p.x, p.y);
        let frames = (0..FRAMES)
            .map(|k| {
                let f = leg.render(k, None);
                let (gain, offset) = (1.0 + 0.005 * k as f32, -1.5 * k as f32);
                FloatImage::from_fn(f.width(), f.height(), |x, y| {
                    let v = 20.0 + 0.85 * f.get_pixel(f.width() - 1 - x, y).0[0];
                    image::Luma([(v * gain + offset).clamp(0.0, 255.0)])
                })
            })
            .collect();
        let mut source = VecSource::from_float(frames);
        let mut setup = knee_setup();
        setup.direction = WalkingDirection::RightToLeft;
        for p in setup.landmarks.values_mut() {
            *p = mirror(*p);
        }
        for p in &mut setup.patches {
            p.center = mirror(p.center);
        }
        let run = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
        let worst = assert_knee_within(&run, 0.5);
        eprintln!("mirrored, drifting light: worst knee error {worst:.3} deg");
    }

    /// Largest knee error over the tracked frames (infinite where a frame lost the angle).
    fn worst_knee_error(run: &TrackingRun) -> f64 {
        run.frames
            .iter()
            .map(|f| {
                f.angles[0]
                    .value_deg
                    .map_or(f64::INFINITY, |v| (v - true_knee_deg(f.frame)).abs())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn foreground_masks_let_patches_straddling_the_edge_track() {
        // Patches partly on the textured static background; the clip goes on after the
        // tracked range with the leg gone, so its median is the background.
        let leg = Leg::new();
        let mut frames: Vec<FloatImage> = (0..FRAMES).map(|k| leg.render(k, None)).collect();
        frames.extend((0..FRAMES + 2).map(|_| leg.background.clone()));
        let mut source = VecSource::from_float(frames);
        let mut setup = knee_setup();
        let (hip, thigh_deg, shank_deg) = motion(REF);
        let (knee, _) = knee_ankle(hip, thigh_deg, shank_deg);
        let on = |origin, angle_deg, u, v| {
            Pose {
                center: origin,
                angle_deg,
            }
            .point_at(u, v)
        };
        // Edges at |u| = 15 (thigh) and 13 (shank); patches 16 px wide, 4 px over the edge.
        setup.patches[0].center = on(hip, thigh_deg, 11.0, 22.0);
        setup.patches[1].center = on(hip, thigh_deg, -11.0, 38.0);
        setup.patches[2].center = on(knee, shank_deg, 9.0, 36.0);
        setup.patches[3].center = on(knee, shank_deg, -9.0, 50.0);
        for p in &mut setup.patches {
            p.size_px = [16, 24];
        }
        let whole = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
        let masked_params = TrackerParams {
            mask_background_samples: 15,
            ..TrackerParams::default()
        };
        let masked = knee_run(&mut source, &setup, &masked_params).expect("tracks");
        let (whole_err, masked_err) = (worst_knee_error(&whole), worst_knee_error(&masked));
        eprintln!(
            "straddling patches: worst knee error whole {whole_err:.3} deg, masked {masked_err:.3} deg"
        );
        // Masking helps a lot but does not reach the 0.5° of patches placed inside the
        // segments (measured: whole 4.2°, masked 2.6°): the rear thigh patch still slips.
        assert!(
            masked_err < 0.75 * whole_err,
            "masked {masked_err}, whole {whole_err}"
        );
    }

    #[test]
    fn occluded_patch_goes_inactive_and_the_other_carries_the_segment() {
        let leg = Leg::new();
        let setup = knee_setup();
        // Cover the thigh's front patch from frame 9 on.
        let occluded_from = 9;
        let frames = (0..FRAMES)
            .map(|k| {
                let occluder = (k >= occluded_from).then(|| {
                    let (hip, thigh_deg, _) = motion(k);
                    let c = Pose {
                        center: hip,
                        angle_deg: thigh_deg,
                    }
                    .point_at(6.0, 24.0);
                    (c, 10.0)
                });
                leg.render(k, occluder)
            })
            .collect();
        let mut source = VecSource::from_float(frames);
        let run = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
        for f in &run.frames[occluded_from..] {
            assert!(
                !f.patches[0].active,
                "frame {}: front patch active",
                f.frame
            );
            assert!(f.patches[1].active);
        }
        assert_knee_within(&run, 0.5);
    }

    /// A late thigh patch, covered on the reference frame and the two after it, is born once
    /// its place has moved with the thigh for [`BIRTH_FRAMES`] frames, stands by while the
    /// operator's thigh patch is seen, and carries the thigh once that one is covered.
    #[test]
    fn a_late_patch_is_born_where_its_place_is_clear_and_stands_in_for_a_covered_one() {
        const LONG: usize = 20;
        let leg = Leg::new();
        let mut setup = knee_setup();
        setup.frame_range = (0, LONG - 1);
        let (hip, thigh_deg, _) = motion(REF);
        let late_at = Pose {
            center: hip,
            angle_deg: thigh_deg,
        }
        .point_at(-6.0, 52.0);
        // The operator's front thigh patch, the late one, and the shank's two.
        setup.patches.remove(1);
        setup.patches.push(PatchSpec {
            center: late_at,
            backup: true,
            late: true,
            ..setup.patches[0].clone()
        });
        let late = setup.patches.len() - 1;
        let (clear_from, covered_from) = (REF + 3, 14);
        let frames = (0..LONG)
            .map(|k| {
                let (hip, thigh_deg, _) = motion(k);
                let thigh = Pose {
                    center: hip,
                    angle_deg: thigh_deg,
                };
                let occluder = if k < clear_from {
                    Some((thigh.point_at(-6.0, 52.0), 12.0))
                } else if k >= covered_from {
                    Some((thigh.point_at(6.0, 24.0), 16.0))
                } else {
                    None
                };
                leg.render(k, occluder)
            })
            .collect();
        let mut source = VecSource::from_float(frames);
        // The window does not widen: the covered patch is not found on a look-alike far off
        // (where it outscores the late one, and the late one stands by).
        let run = knee_run(&mut source, &setup, &unwidened_params()).expect("tracks");
        let born = clear_from + BIRTH_FRAMES;
        for f in &run.frames {
            let p = &f.patches[late];
            if f.frame < born {
                assert!(
                    !p.active && p.score == 0.0,
                    "frame {}: late patch seen",
                    f.frame
                );
            } else if f.frame < covered_from {
                assert!(!p.active && p.score >= 0.9, "frame {}: {p:?}", f.frame);
            } else {
                assert!(
                    p.active && !f.patches[0].active,
                    "frame {}: {:?}",
                    f.frame,
                    f.patches
                );
            }
            let got = f.angles[0].value_deg.expect("knee measured");
            let err = (got - true_knee_deg(f.frame)).abs();
            assert!(
                err <= 0.5,
                "frame {}: knee {got:.3} off by {err:.3}",
                f.frame
            );
        }
    }

    /// Two late thigh patches beside the operator's one: the first is born while the operator's
    /// patch sees the thigh, and carries it once that patch is covered; the second, covered
    /// until then, is born while only the first sees the thigh (a late patch scoring
    /// [`LATE_MIN_SCORE`] sees its segment well enough for a birth), and carries the thigh
    /// once the first is covered too. Before, only the operator's patches counted, and the
    /// thigh was lost from then on (a child's lower-limb render with the program's patches:
    /// hip on 54 → 89 of 90 frames, the arm over the front of the pelvis for 32 frames). A
    /// single 12×18 late patch carries the thigh here within 4° (2.5° at the end): its
    /// template is sampled where the pose was, with that pose's error.
    #[test]
    fn a_late_patch_is_born_where_only_another_late_patch_sees_its_segment() {
        const LONG: usize = 24;
        let (first_covers_front, both_covered) = (10, 16);
        let leg = Leg::new();
        let mut setup = knee_setup();
        setup.frame_range = (0, LONG - 1);
        let thigh_at = |k: usize| {
            let (hip, thigh_deg, _) = motion(k);
            Pose {
                center: hip,
                angle_deg: thigh_deg,
            }
        };
        let (front, first, second) = ((6.0, 24.0), (-7.0, 24.0), (0.0, 54.0));
        let at = |k: usize, (u, v): (f64, f64)| thigh_at(k).point_at(u, v);
        // The operator's front thigh patch, two late ones, and the shank's two.
        setup.patches.remove(1);
        setup.patches[0].center = at(REF, front);
        for place in [first, second] {
            setup.patches.push(PatchSpec {
                center: at(REF, place),
                backup: true,
                late: true,
                ..setup.patches[0].clone()
            });
        }
        let (first_i, second_i) = (setup.patches.len() - 2, setup.patches.len() - 1);
        let frames = (0..LONG)
            .map(|k| {
                let occluders: Vec<(ImagePoint, f64)> = if k < first_covers_front {
                    vec![(at(k, second), 12.0)]
                } else if k < both_covered {
                    vec![(at(k, (8.0, 24.0)), 9.0)]
                } else {
                    vec![(at(k, (8.0, 24.0)), 9.0), (at(k, (-9.0, 24.0)), 9.0)]
                };
                leg.render_at(motion(k), &occluders, true)
            })
            .collect();
        let mut source = VecSource::from_float(frames);
        let run = knee_run(&mut source, &setup, &unwidened_params()).expect("tracks");
        for f in &run.frames {
            let got = f.angles[0]
                .value_deg
                .unwrap_or_else(|| panic!("frame {}: knee not measured", f.frame));
            let err = (got - true_knee_deg(f.frame)).abs();
            assert!(
                err <= 4.0,
                "frame {}: knee {got:.3} off by {err:.3}",
                f.frame
            );
            if f.frame >= both_covered {
                assert!(
                    f.patches[second_i].active
                        && !f.patches[first_i].active
                        && !f.patches[0].active,
                    "frame {}: {:?}",
                    f.frame,
                    f.patches
                );
            }
        }
    }

    /// A patch whose corner cell is covered (by a flat occluder) is found as 1 of 6 cells
    /// covered and refined on the other five back onto its true pose.
    #[test]
    fn a_partly_covered_patch_is_found_by_its_cells_and_refined_on_the_others() {
        let frame = texture_image(21, 120, 90, 400, 150.0);
        let truth = Pose {
            center: ImagePoint::new(60.0, 45.0),
            angle_deg: 0.0,
        };
        let (w, h) = (30u32, 20u32);
        let mut sample = FloatImage::new(w, h);
        sample_patch(&frame, truth, w, h, &mut sample);
        let state = PatchState {
            reference_pose: truth,
            reference_template: Template::new(&sample).expect("textured"),
            born: true,
            streak: Vec::new(),
            strayed: false,
            current_template: None,
            keep: None,
            reference_foreground: None,
            misses: 0,
            radius_px: 16,
        };
        // Cover the patch's bottom-right cell (x 20..30, y 10..20 of the patch).
        let mut covered = frame.clone();
        for y in 44..58 {
            for x in 65..78 {
                covered.put_pixel(x, y, image::Luma([200.0]));
            }
        }
        let start = Match {
            pose: Pose {
                center: ImagePoint::new(60.4, 44.7),
                angle_deg: 0.0,
            },
            score: 0.5,
        };
        let params = TrackerParams::default();
        let check = params.cell_check.expect("on by default");
        let mut scratch = SearchScratch::default();
        let mut seen = FloatImage::new(w, h);
        sample_patch(&covered, start.pose, w, h, &mut seen);
        let cells = cell_scores(
            state.reference_template.zero_mean(),
            seen.as_raw(),
            w as usize,
            h as usize,
            &check,
        );
        assert!(
            cells[..5].iter().all(|c| c.is_some_and(|s| s > 0.5))
                && cells[5].is_some_and(|s| s < check.min_cell_score),
            "the covered cell is the last: {cells:?}"
        );
        let (found, fraction) = uncovered_match(
            &covered,
            &state,
            start,
            &seen,
            &check,
            &params,
            &mut scratch,
        );
        assert!(
            (fraction - 1.0 / 6.0).abs() < 1e-9,
            "covered fraction {fraction}"
        );
        // Refined on the five clear cells it lands nearer the truth than a refinement of the
        // whole patch, which the covered cell pulls away.
        let err = found.pose.center.to(truth.center).length_px();
        let whole = lk_refine(
            &covered,
            &state.reference_template,
            start.pose,
            8,
            &mut scratch,
        );
        let whole_err = whole.pose.center.to(truth.center).length_px();
        assert!(
            err < 0.25 && err < whole_err,
            "refined {:?}, {err} px off; whole patch {whole_err} px off",
            found.pose
        );
        // Uncovered, nothing is covered and the match is left as it is.
        let mut clear = FloatImage::new(w, h);
        sample_patch(&frame, start.pose, w, h, &mut clear);
        let (same, none) =
            uncovered_match(&frame, &state, start, &clear, &check, &params, &mut scratch);
        assert_eq!(none, 0.0);
        assert_eq!(same, start);
    }

    #[test]
    fn joint_gaps_measure_how_far_apart_two_segments_carry_their_joint() {
        let setup = knee_setup();
        let le = setup.landmarks["LE"];
        // The shank turned by 30° about the knee landmark: the joint stays shut.
        let about = |p: ImagePoint, deg: f64| {
            let r = RigidTransform {
                angle_deg: deg,
                ..RigidTransform::default()
            };
            let q = r.apply(p);
            RigidTransform {
                angle_deg: deg,
                tx_px: p.x - q.x,
                ty_px: p.y - q.y,
            }
        };
        let poses = |shank: RigidTransform| {
            vec![
                SegmentPose {
                    segment: Segment::Thigh,
                    image_from_reference: Some(RigidTransform::default()),
                },
                SegmentPose {
                    segment: Segment::Shank,
                    image_from_reference: Some(shank),
                },
            ]
        };
        let gaps = joint_gaps_px(&setup, &poses(about(le, 30.0)));
        assert_eq!(gaps.len(), 1);
        assert!(gaps[0].2 < 1e-9, "{gaps:?}");
        // Turned about a point 10 px below it: the joint opens by 2·10·sin 15°.
        let below = ImagePoint::new(le.x, le.y + 10.0);
        let gaps = joint_gaps_px(&setup, &poses(about(below, 30.0)));
        let expected = 20.0 * 15f64.to_radians().sin();
        assert!(
            (gaps[0].2 - expected).abs() < 1e-9,
            "{gaps:?} vs {expected}"
        );
        // A segment without a pose has no joint to measure.
        let mut lost = poses(RigidTransform::default());
        lost[1].image_from_reference = None;
        assert!(joint_gaps_px(&setup, &lost).is_empty());
    }

    #[test]
    fn a_faint_copy_of_the_leg_scores_high_but_is_not_seen() {
        let leg = Leg::new();
        let setup = knee_setup();
        let mut frames: Vec<FloatImage> = (0..FRAMES).map(|k| leg.render(k, None)).collect();
        // The last frame at a fifth of the contrast: every patch correlates as well as ever.
        let last_frame = &mut frames[FRAMES - 1];
        let mean = last_frame.as_raw().iter().sum::<f32>() / last_frame.as_raw().len() as f32;
        for v in last_frame.iter_mut() {
            *v = mean + 0.2 * (*v - mean);
        }
        let without = TrackerParams {
            max_contrast_ratio: None,
            ..TrackerParams::default()
        };
        let mut source = VecSource::from_float(frames.clone());
        let run = knee_run(&mut source, &setup, &without).expect("tracks");
        let last = run.frames.last().expect("frames");
        assert!(
            last.angles[0].value_deg.is_some(),
            "the score alone accepts it"
        );
        assert!(last.patches.iter().all(|p| p.score > 0.9));
        let mut source = VecSource::from_float(frames);
        let run = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
        let last = run.frames.last().expect("frames");
        assert_eq!(last.angles[0].value_deg, None);
        assert!(last.patches.iter().all(|p| !p.active));
        assert_eq!(run.report.lost_frames, vec![FRAMES - 1]);
    }

    #[test]
    fn an_angle_no_knee_can_make_is_not_reported() {
        let setup = knee_setup();
        let (hip, thigh_deg, shank_deg) = motion(REF);
        let (knee, _) = knee_ankle(hip, thigh_deg, shank_deg);
        let truth = true_knee_deg(REF);
        let poses = |shank_turn_deg: f64| {
            let (s, c) = shank_turn_deg.to_radians().sin_cos();
            vec![
                SegmentPose {
                    segment: Segment::Thigh,
                    image_from_reference: Some(RigidTransform::default()),
                },
                SegmentPose {
                    segment: Segment::Shank,
                    // Turned about the knee by `shank_turn_deg`.
                    image_from_reference: Some(RigidTransform {
                        angle_deg: shank_turn_deg,
                        tx_px: knee.x - (c * knee.x - s * knee.y),
                        ty_px: knee.y - (s * knee.x + c * knee.y),
                    }),
                },
            ]
        };
        let knee_at = |turn: f64| angles_from_segments(&setup, &poses(turn))[0].value_deg;
        let same = knee_at(0.0).expect("the reference pose");
        assert!((same - truth).abs() < 0.5, "{same} against {truth}");
        // Turned by 30° the other way the knee flexes or extends by 30°: still a knee.
        assert!(knee_at(30.0).is_some_and(|v| (v - same).abs() > 29.0));
        // Turned by 180° the shank points up the thigh: no knee does that.
        assert_eq!(knee_at(180.0), None);
    }

    /// A pelvis turned about the hip by up to [`MAX_PELVIS_TURN_DEG`] from its reference
    /// tilt reads the hip that much off; turned further (a patch gone onto the arm) it reads
    /// none, and the knee, which does not use it, stays.
    #[test]
    fn a_pelvis_turned_further_than_walking_turns_it_gives_no_hip() {
        let p = ImagePoint::new;
        let landmarks = lower_limb_landmarks();
        let setup = TrialSetup {
            protocol: Protocol::LowerLimb,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 0),
            landmarks,
            patches: Vec::new(),
        };
        let gt = p(200.0, 130.0);
        let poses = |pelvis_turn_deg: f64| -> Vec<SegmentPose> {
            let (s, c) = pelvis_turn_deg.to_radians().sin_cos();
            let about_gt = RigidTransform {
                angle_deg: pelvis_turn_deg,
                tx_px: gt.x - (c * gt.x - s * gt.y),
                ty_px: gt.y - (s * gt.x + c * gt.y),
            };
            [
                Segment::Pelvis,
                Segment::Thigh,
                Segment::Shank,
                Segment::Foot,
            ]
            .into_iter()
            .map(|segment| SegmentPose {
                segment,
                image_from_reference: Some(if segment == Segment::Pelvis {
                    about_gt
                } else {
                    RigidTransform::default()
                }),
            })
            .collect()
        };
        let value = |turn: f64, angle: Angle| {
            angles_from_segments(&setup, &poses(turn))
                .into_iter()
                .find(|a| a.angle == angle)
                .and_then(|a| a.value_deg)
        };
        let hip = value(0.0, Angle::HipFlexion).expect("the reference pose");
        for turn in [-18.0, 12.0, 19.5] {
            let got = value(turn, Angle::HipFlexion).expect("a pelvis walking turns");
            assert!(
                ((got - hip).abs() - turn.abs()).abs() < 1e-6,
                "{turn}: {got} / {hip}"
            );
        }
        for turn in [-26.0, 21.0, 30.0, 180.0] {
            assert_eq!(value(turn, Angle::HipFlexion), None, "{turn}");
            assert!(value(turn, Angle::KneeFlexion).is_some(), "{turn}: knee");
        }
    }

    #[test]
    fn a_segment_with_no_trustworthy_patch_gives_no_angle() {
        let leg = Leg::new();
        let setup = knee_setup();
        let mut frames: Vec<FloatImage> = (0..FRAMES).map(|k| leg.render(k, None)).collect();
        frames[FRAMES - 1] = FloatImage::from_pixel(130, 180, image::Luma([100.0]));
        let mut source = VecSource::from_float(frames);
        let run = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
        let last = run.frames.last().expect("frames");
        assert_eq!(last.angles[0].value_deg, None);
        assert_eq!(last.quality, 0.0);
        assert!(last.patches.iter().all(|p| !p.active && p.score < 0.1));
        assert_eq!(run.report.lost_frames, vec![FRAMES - 1]);
    }

    #[test]
    fn cancel_returns_an_error_and_flat_patches_are_refused() {
        let leg = Leg::new();
        let frames = (0..3).map(|k| leg.render(k + 5, None)).collect();
        let mut source = VecSource::from_float(frames);
        let mut setup = knee_setup();
        setup.reference_frame = 1;
        setup.frame_range = (0, 2);
        let mut calls = 0;
        let mut cancel = |_: Progress| {
            calls += 1;
            if calls >= 2 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        };
        let r = track_trial(&mut source, &setup, &TrackerParams::default(), &mut cancel);
        assert!(matches!(r, Err(TrackError::Cancelled)));

        let flat = FloatImage::from_pixel(130, 180, image::Luma([100.0]));
        let mut source = VecSource::from_float(vec![flat.clone(), flat]);
        setup.frame_range = (0, 1);
        setup.reference_frame = 0;
        let r = knee_run(&mut source, &setup, &TrackerParams::default());
        assert!(matches!(r, Err(TrackError::FlatTemplate)));

        setup.landmarks.remove("LM");
        let r = knee_run(&mut source, &setup, &TrackerParams::default());
        assert!(matches!(r, Err(TrackError::MissingLandmark { .. })));
    }

    /// A late patch needs 0.9 to become active, and once active keeps it down to 0.85; the
    /// operator's patches and backups are not held.
    #[test]
    fn an_active_late_patch_is_held_down_to_its_hold_score() {
        let params = TrackerParams::default();
        let setup = knee_setup();
        let operator = setup.patches[0].clone();
        let backup = PatchSpec {
            backup: true,
            ..operator.clone()
        };
        let late = PatchSpec {
            backup: true,
            late: true,
            ..operator.clone()
        };
        let active = |spec: &PatchSpec, held: bool, score: f64| {
            score >= least_score_held(spec, held, &params)
        };
        assert!(!active(&late, false, 0.89) && active(&late, false, 0.9));
        assert!(active(&late, true, 0.89) && active(&late, true, 0.85));
        assert!(!active(&late, true, 0.84));
        for held in [false, true] {
            assert!(active(&operator, held, 0.6) && !active(&operator, held, 0.59));
            assert!(active(&backup, held, 0.8) && !active(&backup, held, 0.79));
        }
    }

    /// A segment's fit from its patches' five fit points each is the fit of every point of the
    /// patches (their pixels, each patch weighing the same in all): a long patch and a small
    /// one, matched with different errors of place and turn. The centre and corners do not
    /// give it: they count each patch's own turn 2.4 times too much.
    #[test]
    fn five_fit_points_weigh_a_patch_as_its_pixels_do() {
        let spec = |x: f64, y: f64, size_px: [u32; 2], angle_deg: f64| PatchSpec {
            segment: Segment::Shank,
            role: PatchRole::Front,
            center: ImagePoint::new(x, y),
            size_px,
            angle_deg,
            backup: false,
            late: false,
        };
        let patches = [
            spec(100.0, 200.0, [40, 12], 10.0),
            spec(130.0, 205.0, [12, 8], -5.0),
        ];
        let found = [
            Pose {
                center: ImagePoint::new(104.0, 198.0),
                angle_deg: 13.0,
            },
            Pose {
                center: ImagePoint::new(133.0, 209.5),
                angle_deg: -11.0,
            },
        ];
        let weights = [0.9, 0.6];
        let (mut five, mut corners, mut pixels) = (Vec::new(), Vec::new(), Vec::new());
        const N: usize = 200;
        for ((p, m), w) in patches.iter().zip(found).zip(weights) {
            let pairs = |f: fn(&PatchSpec, Pose) -> [ImagePoint; 5]| {
                f(p, p.pose())
                    .into_iter()
                    .zip(f(p, m))
                    .map(move |(a, b)| (a, b, w))
            };
            five.extend(pairs(PatchSpec::fit_points_at));
            corners.extend(pairs(PatchSpec::points_at));
            let (pw, ph) = (f64::from(p.size_px[0]), f64::from(p.size_px[1]));
            for i in 0..N {
                for j in 0..N {
                    let dx = ((i as f64 + 0.5) / N as f64 - 0.5) * pw;
                    let dy = ((j as f64 + 0.5) / N as f64 - 0.5) * ph;
                    let wk = 5.0 * w / (N * N) as f64;
                    pixels.push((p.pose().point_at(dx, dy), m.point_at(dx, dy), wk));
                }
            }
        }
        let dense = fit_rigid(&pixels).expect("fit");
        let near = |t: RigidTransform, deg: f64, px: f64| {
            (t.angle_deg - dense.angle_deg).abs() < deg
                && (t.tx_px - dense.tx_px).abs() < px
                && (t.ty_px - dense.ty_px).abs() < px
        };
        let by_five = fit_rigid(&five).expect("fit");
        assert!(near(by_five, 1e-3, 1e-2), "{by_five:?} against {dense:?}");
        let by_corners = fit_rigid(&corners).expect("fit");
        assert!(
            !near(by_corners, 0.1, 1e9),
            "{by_corners:?} against {dense:?}"
        );
    }

    #[test]
    fn rigid_fit_recovers_a_known_motion() {
        let t = RigidTransform {
            angle_deg: 23.0,
            tx_px: 4.0,
            ty_px: -7.5,
        };
        let pts = [(0.0, 0.0), (10.0, 3.0), (-4.0, 8.0)]
            .map(|(x, y)| ImagePoint::new(x, y))
            .map(|p| (p, t.apply(p), 1.0));
        let fit = fit_rigid(&pts).expect("weights");
        assert!((fit.angle_deg - 23.0).abs() < 1e-9);
        assert!((fit.tx_px - 4.0).abs() < 1e-9 && (fit.ty_px + 7.5).abs() < 1e-9);
        assert_eq!(fit_rigid(&[]), None);
    }

    /// Pastes a walker of two 30×44 blocks, `thigh` with its top-left corner at `(x0, y0)` and
    /// `shank` right below it, into `img`.
    fn paste_blocks(
        img: &mut FloatImage,
        thigh: &FloatImage,
        shank: &FloatImage,
        (x0, y0): (u32, u32),
    ) {
        for (tex, dy) in [(thigh, 0u32), (shank, 44)] {
            for y in 0..44 {
                for x in 0..30 {
                    img.put_pixel(x0 + x, y0 + dy + y, *tex.get_pixel(x, y));
                }
            }
        }
    }

    /// The knee trial of [`paste_blocks`]'s walker, its thigh's corner at `(x0, y0)` in the
    /// reference frame: landmarks on the blocks' middle line, a 20×30 patch on each block.
    fn blocks_knee_setup((x0, y0): (u32, u32), reference: usize, frames: usize) -> TrialSetup {
        let (cx, top) = (f64::from(x0) + 14.5, f64::from(y0));
        let landmarks: BTreeMap<String, ImagePoint> = [
            ("GT", top + 2.0),
            ("LE", top + 44.0),
            ("HF", top + 46.0),
            ("LM", top + 86.0),
        ]
        .into_iter()
        .map(|(n, y)| (n.to_string(), ImagePoint::new(cx, y)))
        .collect();
        let patch = |segment, y| PatchSpec {
            segment,
            role: PatchRole::Main,
            center: ImagePoint::new(cx, y),
            size_px: [20, 30],
            angle_deg: 0.0,
            backup: false,
            late: false,
        };
        TrialSetup {
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            reference_frame: reference,
            frame_range: (0, frames - 1),
            landmarks,
            patches: vec![
                patch(Segment::Thigh, top + 22.0),
                patch(Segment::Shank, top + 66.0),
            ],
        }
    }

    /// A walker who leaves the view while the static background holds a copy of her
    /// texture just ahead of where she was last seen (the real clip's grass played that part): the patches
    /// find the copy with a perfect score, and only the background check says they are not
    /// on the subject.
    #[test]
    fn a_patch_left_on_the_static_background_is_not_seen() {
        const N: usize = 16;
        const GONE: usize = 11;
        let (w, h) = (220u32, 140u32);
        let thigh = texture_image(12, 30, 44, 90, 160.0);
        let shank = texture_image(13, 30, 44, 90, 120.0);
        // Thigh block's top-left corner at frame k; the shank block sits right below it.
        let corner = |k: usize| (20 + 5 * k.min(GONE - 1) as u32, 20u32);
        let paste = |img: &mut FloatImage, at| paste_blocks(img, &thigh, &shank, at);
        let mut background = texture_image(11, w, h, 500, 90.0);
        // The copy two frames' walk ahead of where she was last seen, blended with another
        // texture so that it scores as the grass did (0.7 to 0.9), not as a perfect match.
        let (last_x, last_y) = corner(GONE - 1);
        paste(&mut background, (last_x + 10, last_y));
        let other = texture_image(14, 30, 88, 400, 140.0);
        for y in 0..88 {
            for x in 0..30 {
                let at = (last_x + 10 + x, last_y + y);
                let v = 0.5 * background.get_pixel(at.0, at.1)[0] + 0.5 * other.get_pixel(x, y)[0];
                background.put_pixel(at.0, at.1, image::Luma([v]));
            }
        }
        let frames: Vec<FloatImage> = (0..N)
            .map(|k| {
                let mut f = background.clone();
                if k < GONE {
                    paste(&mut f, corner(k));
                }
                f
            })
            .collect();
        let reference = 4;
        let setup = blocks_knee_setup(corner(reference), reference, N);
        let knees = |params: &TrackerParams| -> Vec<Option<f64>> {
            let mut source = VecSource::from_float(frames.clone());
            let run = knee_run(&mut source, &setup, params).expect("tracks");
            run.frames.iter().map(|f| f.angles[0].value_deg).collect()
        };
        let without = knees(&TrackerParams {
            background_check: None,
            ..TrackerParams::default()
        });
        assert!(
            without[GONE..].iter().all(Option::is_some),
            "the copy on the background is matched: {without:?}"
        );
        let scores = {
            let mut source = VecSource::from_float(frames.clone());
            let run = knee_run(&mut source, &setup, &TrackerParams::default()).expect("tracks");
            run.frames[GONE..]
                .iter()
                .flat_map(|f| f.patches.iter().map(|p| p.score))
                .collect::<Vec<_>>()
        };
        assert!(
            scores.iter().all(|&s| (0.6..0.95).contains(&s)),
            "the copy scores as grass did: {scores:?}"
        );
        let with = knees(&TrackerParams::default());
        for (k, knee) in with.iter().enumerate() {
            if k < GONE {
                let knee = knee.unwrap_or_else(|| panic!("frame {k}: the walker is in view"));
                assert!(knee.abs() < 0.5, "frame {k}: knee {knee}");
            } else {
                assert_eq!(*knee, None, "frame {k}: only the background is there");
            }
        }
    }

    /// A walker passing from a dark backdrop before one of her own grey, in faint textures
    /// both: on the grey one few of her pixels differ from the clip's median by 15 levels, as a
    /// child's pelvis did before a backdrop of its shade (12-27 %), yet her patches score far
    /// above what the median there scores, so she is still seen. (The exemption of matches
    /// scoring over 0.95 is lifted here: noise-free patches score 1.)
    #[test]
    fn a_walker_before_a_backdrop_of_her_own_grey_is_still_seen() {
        const N: usize = 16;
        let (w, h) = (260u32, 140u32);
        let faint = |seed: u64, w: u32, h: u32| {
            let t = texture_image(seed, w, h, w as usize * h as usize / 20, 120.0);
            FloatImage::from_fn(w, h, |x, y| {
                image::Luma([120.0 + 0.1 * (t.get_pixel(x, y)[0] - 120.0)])
            })
        };
        let (thigh, shank) = (faint(22, 30, 44), faint(23, 30, 44));
        let grey = faint(21, w, h);
        let dark = texture_image(24, w, h, 400, 60.0);
        const EDGE: u32 = 100;
        let background = FloatImage::from_fn(w, h, |x, y| {
            if x < EDGE {
                *dark.get_pixel(x, y)
            } else {
                *grey.get_pixel(x, y)
            }
        });
        let corner = |k: usize| (20 + 8 * k as u32, 20u32);
        let frames: Vec<FloatImage> = (0..N)
            .map(|k| {
                let mut f = background.clone();
                paste_blocks(&mut f, &thigh, &shank, corner(k));
                f
            })
            .collect();
        let reference = 2;
        let setup = blocks_knee_setup(corner(reference), reference, N);
        let knees = |min_score_above_background: f64| -> Vec<Option<f64>> {
            let params = TrackerParams {
                background_check: Some(BackgroundCheck {
                    max_score: 1.0,
                    min_score_above_background,
                    ..BackgroundCheck::default()
                }),
                ..TrackerParams::default()
            };
            let mut source = VecSource::from_float(frames.clone());
            let run = knee_run(&mut source, &setup, &params).expect("tracks");
            run.frames.iter().map(|f| f.angles[0].value_deg).collect()
        };
        // On the grey backdrop once the whole block is past the edge.
        let on_grey = (0..N).find(|&k| corner(k).0 >= EDGE).expect("crosses");
        let by_pixels_alone = knees(f64::INFINITY);
        assert!(
            by_pixels_alone[on_grey..].iter().all(Option::is_none),
            "the pixel count alone calls her background: {by_pixels_alone:?}"
        );
        for (k, knee) in knees(0.3).iter().enumerate() {
            let knee = knee.unwrap_or_else(|| panic!("frame {k}: she is in view"));
            assert!(knee.abs() < 0.5, "frame {k}: knee {knee}");
        }
    }

    /// A segment whose patches the background check set aside is seen again when, fitted on
    /// them alone, it keeps its joint with a segment seen by its own patches closed; not when
    /// the joint is open, nor when its neighbour is not seen either.
    #[test]
    fn a_resting_segment_found_on_the_background_is_seen_again_at_its_joint() {
        let setup = knee_setup();
        let at_reference = |dx: f64| -> Vec<(Match, bool)> {
            setup
                .patches
                .iter()
                .map(|p| {
                    let shank = p.segment == Segment::Shank;
                    let pose = Pose {
                        center: ImagePoint::new(
                            p.center.x + if shank { dx } else { 0.0 },
                            p.center.y,
                        ),
                        angle_deg: p.angle_deg,
                    };
                    (Match { pose, score: 0.9 }, !shank)
                })
                .collect()
        };
        let behind: Vec<bool> = setup
            .patches
            .iter()
            .map(|p| p.segment == Segment::Shank)
            .collect();
        let active = |m: &[(Match, bool)]| m.iter().map(|x| x.1).collect::<Vec<_>>();

        // Closed within a pixel: both shank patches are seen again.
        let mut closed = at_reference(0.8);
        seen_again_at_joints(&setup, &mut closed, &behind);
        assert_eq!(active(&closed), [true, true, true, true]);

        // The shank 10 px off its knee: left where the background is.
        let mut open = at_reference(10.0);
        seen_again_at_joints(&setup, &mut open, &behind);
        assert_eq!(active(&open), [true, true, false, false]);

        // Neither segment seen: nothing to hinge at.
        let mut alone = at_reference(0.0);
        for m in alone.iter_mut() {
            m.1 = false;
        }
        seen_again_at_joints(&setup, &mut alone, &behind);
        assert_eq!(active(&alone), [false, false, false, false]);

        // A patch the background check did not set aside (low score, covered) stays out.
        let mut covered = at_reference(0.0);
        seen_again_at_joints(&setup, &mut covered, &[false; 4]);
        assert_eq!(active(&covered), [true, true, false, false]);
    }

    /// The search window grows with the shank's length in pixels (a zoomed view), never
    /// shrinks below the given radius, never passes the widest window nor half the patch.
    #[test]
    fn the_search_window_grows_with_a_zoomed_view() {
        let with_shank = |length_px: Option<f64>| {
            let mut setup = knee_setup();
            match length_px {
                Some(l) => {
                    let hf = setup.landmarks["HF"];
                    setup
                        .landmarks
                        .insert("LM".into(), ImagePoint::new(hf.x, hf.y + l));
                }
                None => {
                    setup.landmarks.remove("LM");
                }
            }
            setup
        };
        // A rearfoot-sized patch, 80 px long.
        let spec = PatchSpec {
            size_px: [80, 16],
            ..knee_setup().patches[0].clone()
        };
        let radius =
            |setup: &TrialSetup, params: &TrackerParams| patch_radius_px(params, setup, &spec);
        let params = TrackerParams::default();
        assert_eq!(params.search.radius_px, 16);
        // An adult's shank at 2.2 mm/px, at 1.1 mm/px, a child's at 3 mm/px, none.
        assert_eq!(radius(&with_shank(Some(182.0)), &params), 16);
        assert_eq!(radius(&with_shank(Some(364.0)), &params), 32);
        assert_eq!(radius(&with_shank(Some(90.0)), &params), 16);
        assert_eq!(radius(&with_shank(None), &params), 16);
        let narrow = TrackerParams {
            max_search_radius_px: 24,
            ..TrackerParams::default()
        };
        assert_eq!(radius(&with_shank(Some(364.0)), &narrow), 24);
        // A small patch's window stays within half its longer side.
        let small = PatchSpec {
            size_px: [40, 12],
            ..spec.clone()
        };
        assert_eq!(
            patch_radius_px(&params, &with_shank(Some(364.0)), &small),
            20
        );
        let tiny = PatchSpec {
            size_px: [20, 12],
            ..spec.clone()
        };
        assert_eq!(
            patch_radius_px(&params, &with_shank(Some(364.0)), &tiny),
            16
        );
    }

    /// The coarse background is the full-resolution median at every other pixel of every
    /// other row, spread over its 2 x 2 block; odd sizes keep their last row and column.
    #[test]
    fn coarse_background_is_the_median_on_the_even_grid() {
        let mut rng = Lcg::new(31);
        let (w, h, n) = (37u32, 22u32, 9usize);
        let frames: Vec<image::RgbImage> = (0..n)
            .map(|_| {
                image::RgbImage::from_fn(w, h, |_, _| {
                    image::Rgb([0, 1, 2].map(|_| (rng.unit() * 255.0) as u8))
                })
            })
            .collect();
        let mut source = VecSource::from_rgb(frames.clone());
        // The slow reference: the full-size median of the luma of frames 0, 2, 4, 6 and 8.
        let grays: Vec<GrayImage> = frames.iter().step_by(2).map(gray_from_rgb).collect();
        let full = temporal_median_gray(&grays.iter().collect::<Vec<_>>()).expect("median");
        let (coarse, [first, last]) = coarse_background(&mut source, n, 5).expect("coarse");
        let (f0, fl) = (gray_from_rgb(&frames[0]), gray_from_rgb(&frames[n - 1]));
        for y in 0..h {
            for x in 0..w {
                let (ex, ey) = (x & !1, y & !1);
                assert_eq!(
                    coarse.get_pixel(x, y)[0],
                    f32::from(full.get_pixel(ex, ey)[0])
                );
                assert_eq!(first.get_pixel(x, y)[0], f32::from(f0.get_pixel(ex, ey)[0]));
                assert_eq!(last.get_pixel(x, y)[0], f32::from(fl.get_pixel(ex, ey)[0]));
            }
        }
    }

    /// A shank carried 2 px off its thigh at the knee still gives the knee angle; one carried
    /// half a segment away (its patches lost elsewhere) gives none.
    #[test]
    fn a_joint_pulled_apart_leaves_its_angles_unmeasured() {
        let setup = knee_setup();
        let knee_with_shank_moved = |dx: f64| {
            let matches: Vec<(Match, bool)> = setup
                .patches
                .iter()
                .map(|p| {
                    let mut pose = p.pose();
                    if p.segment == Segment::Shank {
                        pose.center.x += dx;
                    }
                    (Match { pose, score: 0.9 }, true)
                })
                .collect();
            let params = TrackerParams {
                joint_anchor_weight: 0.0,
                ..TrackerParams::default()
            };
            measure_frame(
                &setup,
                &setup.protocol.segments(),
                0,
                0.0,
                &matches,
                &params,
            )
            .angles[0]
                .value_deg
        };
        let reference = knee_with_shank_moved(0.0).expect("measured");
        let same = |k: Option<f64>| k.is_some_and(|k| (k - reference).abs() < 1e-9);
        assert!(same(knee_with_shank_moved(2.0)));
        // The thigh (GT to LE, 70 px) is the longer axis: the limit is 35 px.
        let half_thigh = 0.5 * THIGH_LEN;
        assert!(same(knee_with_shank_moved(half_thigh - 1.0)));
        assert_eq!(knee_with_shank_moved(half_thigh + 1.0), None);
        assert_eq!(knee_with_shank_moved(-300.0), None);
    }

    /// A pelvis patch dragged 3.5 px to the right of where the pelvis's motion put it (an
    /// arm coming over it), and a late patch beside it, found where it was predicted: the late
    /// patch carries the pelvis where it outscores the dragged one by [`LATE_OUTSCORES`]; where
    /// it does not, or lies farther from its prediction than the other does, it strayed.
    #[test]
    fn a_late_patch_nearer_its_prediction_and_scoring_higher_carries_a_dragged_segment() {
        let p = ImagePoint::new;
        let normal = main_patch(Segment::Pelvis, p(100.0, 100.0), [20, 12], 0.0);
        let late = PatchSpec {
            backup: true,
            late: true,
            ..main_patch(Segment::Pelvis, p(140.0, 100.0), [20, 12], 0.0)
        };
        let setup = TrialSetup {
            protocol: Protocol::LowerLimb,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 1),
            landmarks: lower_limb_landmarks(),
            patches: vec![normal, late],
        };
        let at = |x: f64| Pose {
            center: p(x, 100.0),
            angle_deg: 0.0,
        };
        // The pelvis moved 5 px right; the normal patch is found 3.5 px past that.
        let run = |late_score: f64, normal_predicted_x: f64, late_predicted_x: f64| {
            let mut matches = vec![
                (
                    Match {
                        pose: at(108.5),
                        score: 0.87,
                    },
                    true,
                ),
                (
                    Match {
                        pose: at(145.0),
                        score: late_score,
                    },
                    true,
                ),
            ];
            let predictions = [at(normal_predicted_x), at(late_predicted_x)];
            let strayed = late_stand_by(
                &setup,
                &mut matches,
                &predictions,
                &TrackerParams::default(),
            );
            ([matches[0].1, matches[1].1], strayed)
        };
        // Off its prediction by 3.5 px, the late one by 0.3 px, and outscored by 0.1.
        assert_eq!(run(0.97, 105.0, 145.3), ([false, true], vec![false, false]));
        // Outscored by 0.02 only.
        assert_eq!(run(0.89, 105.0, 145.3), ([true, false], vec![false, true]));
        // The normal patch where predicted, the late one 1 px off its prediction.
        assert_eq!(run(0.97, 108.3, 146.0), ([true, false], vec![false, true]));
    }

    /// The ankle-foot landmarks of a stance foot seen close: shank `HF`–`LM` 200 px, rearfoot
    /// `CA`–`VM` 100 px, forefoot `VM`–`TOE` 40 px.
    /// The lower-limb landmarks of a standing leg: thigh `GT`–`LE` 200 px, shank `HF`–`LM`
    /// 180 px, pelvis `PSIS`–`ASIS` 60 px.
    fn lower_limb_landmarks() -> BTreeMap<String, ImagePoint> {
        let p = ImagePoint::new;
        [
            ("PSIS", p(170.0, 95.0)),
            ("ASIS", p(230.0, 105.0)),
            ("GT", p(200.0, 130.0)),
            ("LE", p(205.0, 330.0)),
            ("HF", p(203.0, 340.0)),
            ("LM", p(200.0, 520.0)),
            ("CA", p(180.0, 550.0)),
            ("TOE", p(280.0, 552.0)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// A main patch.
    fn main_patch(
        segment: Segment,
        center: ImagePoint,
        size_px: [u32; 2],
        angle_deg: f64,
    ) -> PatchSpec {
        PatchSpec {
            segment,
            role: PatchRole::Main,
            center,
            size_px,
            angle_deg,
            backup: false,
            late: false,
        }
    }

    /// The angles of a frame where every patch of `setup` is found (score 0.95) at its
    /// reference pose moved right by `dx_px(segment)`.
    fn angles_with_segments_moved(
        setup: &TrialSetup,
        dx_px: impl Fn(Segment) -> f64,
    ) -> Vec<Option<f64>> {
        let matches: Vec<(Match, bool)> = setup
            .patches
            .iter()
            .map(|spec| {
                let mut pose = spec.pose();
                pose.center.x += dx_px(spec.segment);
                (Match { pose, score: 0.95 }, true)
            })
            .collect();
        measure_frame(
            setup,
            &setup.protocol.segments(),
            0,
            0.0,
            &matches,
            &TrackerParams::default(),
        )
        .angles
        .iter()
        .map(|a| a.value_deg)
        .collect()
    }

    fn stance_foot_landmarks() -> BTreeMap<String, ImagePoint> {
        let p = ImagePoint::new;
        [
            ("HF", p(200.0, 100.0)),
            ("LM", p(205.0, 300.0)),
            ("CA", p(180.0, 330.0)),
            ("VM", p(280.0, 335.0)),
            ("TOE", p(320.0, 333.0)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// Of two segments carrying their joint half a segment apart, the one that keeps its other
    /// joint (on the joint's axis) closed is kept: a forefoot lost far away leaves the ankle
    /// measured; with the ankle open as well, nothing backs the rearfoot and both go.
    #[test]
    fn a_segment_backed_by_its_other_joint_keeps_its_angles() {
        let p = ImagePoint::new;
        let landmarks = stance_foot_landmarks();
        let setup = TrialSetup {
            protocol: Protocol::AnkleFoot,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 0),
            landmarks,
            patches: vec![
                main_patch(Segment::Shank, p(205.0, 200.0), [14, 60], 88.0),
                main_patch(Segment::Rearfoot, p(230.0, 330.0), [50, 12], 3.0),
                main_patch(Segment::Forefoot, p(300.0, 334.0), [12, 8], -2.0),
            ],
        };
        let angles = |forefoot_dx: f64, shank_dx: f64| {
            angles_with_segments_moved(&setup, |segment| match segment {
                Segment::Forefoot => forefoot_dx,
                Segment::Shank => shank_dx,
                _ => 0.0,
            })
        };
        let still = angles(0.0, 0.0);
        assert!(still.iter().all(Option::is_some), "{still:?}");
        // The rearfoot (CA to VM, 100 px) is the longer axis: 50 px opens the joint.
        let forefoot_lost = angles(300.0, 0.0);
        assert_eq!(forefoot_lost[0], still[0], "the ankle stays");
        assert_eq!(forefoot_lost[1], None, "no forefoot");
        let both_open = angles(300.0, 150.0);
        assert_eq!(both_open, [None, None]);
    }

    /// A pelvis carrying the hip (`GT`) over 0.15 of the longer axis from where the thigh
    /// carries it, while the thigh keeps the knee closed with the shank, gives no hip, however
    /// far off, and takes nothing else with it; a few pixels off it gives the hip, and with the
    /// knee open too, the pelvis is not singled out.
    #[test]
    fn a_pelvis_gone_from_a_thigh_backed_at_the_knee_gives_no_hip() {
        let p = ImagePoint::new;
        let landmarks = lower_limb_landmarks();
        let setup = TrialSetup {
            protocol: Protocol::LowerLimb,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 0),
            landmarks,
            patches: vec![
                main_patch(Segment::Pelvis, p(200.0, 95.0), [30, 20], 10.0),
                main_patch(Segment::Thigh, p(203.0, 230.0), [60, 20], 88.0),
                main_patch(Segment::Shank, p(202.0, 430.0), [60, 18], 91.0),
                main_patch(Segment::Foot, p(230.0, 550.0), [50, 12], 1.0),
            ],
        };
        let angles = |pelvis_dx: f64, shank_dx: f64| {
            angles_with_segments_moved(&setup, |segment| match segment {
                Segment::Pelvis => pelvis_dx,
                Segment::Shank | Segment::Foot => shank_dx,
                _ => 0.0,
            })
        };
        let still = angles(0.0, 0.0);
        assert!(still.iter().all(Option::is_some), "{still:?}");
        // The thigh (200 px) is the longer axis of the hip: 0.15 of it is 30 px.
        assert_eq!(angles(20.0, 0.0), still, "20 px off: measured");
        let gone = angles(40.0, 0.0);
        assert_eq!(gone[0], None, "40 px off: no hip");
        assert_eq!(&gone[1..], &still[1..], "knee and ankle stay");
        // Lost far off (over half the thigh away, too far for any angle of the two), the
        // pelvis still leaves the thigh, which keeps the knee closed, its knee
        // ([`BACKING_JOINTS`]).
        let far = angles(150.0, 0.0);
        assert_eq!(far[0], None, "150 px off: no hip");
        assert_eq!(&far[1..], &still[1..], "knee and ankle stay");
        // The knee 40 px open too: nothing backs the thigh, the pelvis is not singled out.
        assert!(angles(40.0, 40.0)[0].is_some());
    }

    /// A thigh seen only by marginal matches that carries the knee 8 px from its well-seen
    /// shank gives no knee angle; seen well, or 3 px open, it does.
    #[test]
    fn a_marginal_segment_a_few_pixels_off_its_joint_gives_no_angle() {
        let setup = knee_setup();
        let knee = |thigh_score: f64, dx: f64| {
            let matches: Vec<(Match, bool)> = setup
                .patches
                .iter()
                .map(|p| {
                    let mut pose = p.pose();
                    let score = if p.segment == Segment::Thigh {
                        pose.center.x += dx;
                        thigh_score
                    } else {
                        0.95
                    };
                    (Match { pose, score }, true)
                })
                .collect();
            measure_frame(
                &setup,
                &setup.protocol.segments(),
                0,
                0.0,
                &matches,
                &TrackerParams::default(),
            )
            .angles[0]
                .value_deg
        };
        assert!(knee(0.7, 3.0).is_some());
        assert!(knee(0.9, 8.0).is_some());
        assert_eq!(knee(0.7, 8.0), None);
        // Without the chain's checks the pose stands.
        let off = TrackerParams {
            reacquire_at_joints: false,
            ..TrackerParams::default()
        };
        let matches: Vec<(Match, bool)> = setup
            .patches
            .iter()
            .map(|p| {
                let mut pose = p.pose();
                if p.segment == Segment::Thigh {
                    pose.center.x += 8.0;
                }
                (Match { pose, score: 0.7 }, true)
            })
            .collect();
        let measured = measure_frame(&setup, &setup.protocol.segments(), 0, 0.0, &matches, &off);
        assert!(measured.angles[0].value_deg.is_some());
    }

    /// The stance foot seen close: two long patches on the shank and on the rearfoot, one small
    /// one on the forefoot. The forefoot's patch is found in its right place but turned 3
    /// degrees too far (a small patch of faint texture under compression); anchored at the
    /// rearfoot's VM it is read within a degree, and nothing else moves. A forefoot found
    /// far from the joint (on something else) is left as its patch says.
    #[test]
    fn a_weak_segment_anchored_at_its_neighbour_s_joint_reads_its_turn_from_its_place() {
        // Two rearfoot patches, every patch scoring alike.
        check_anchored_forefoot(2, 0.9, 0.9);
        // One rearfoot patch, scoring less than the forefoot's smaller one: the forefoot is
        // still the one hinged, as its patch tells its turn less well (before, the lower
        // score sum had pulled the rearfoot to the forefoot's joint, and the forefoot kept
        // its 3 degrees).
        check_anchored_forefoot(1, 0.85, 0.95);
    }

    fn check_anchored_forefoot(rearfoot_patches: usize, rearfoot_score: f64, forefoot_score: f64) {
        let p = ImagePoint::new;
        let landmarks = stance_foot_landmarks();
        let patch = |segment, role, center: ImagePoint, size_px, angle_deg| PatchSpec {
            segment,
            role,
            center,
            size_px,
            angle_deg,
            backup: false,
            late: false,
        };
        let setup = TrialSetup {
            protocol: Protocol::AnkleFoot,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 0),
            landmarks,
            patches: vec![
                patch(
                    Segment::Shank,
                    PatchRole::Front,
                    p(210.0, 170.0),
                    [14, 50],
                    88.0,
                ),
                patch(
                    Segment::Shank,
                    PatchRole::Rear,
                    p(203.0, 240.0),
                    [14, 50],
                    88.0,
                ),
                patch(
                    Segment::Rearfoot,
                    PatchRole::Front,
                    p(250.0, 330.0),
                    [40, 12],
                    3.0,
                ),
                patch(
                    Segment::Rearfoot,
                    PatchRole::Rear,
                    p(212.0, 332.0),
                    [40, 12],
                    3.0,
                ),
                patch(
                    Segment::Forefoot,
                    PatchRole::Main,
                    p(300.0, 334.0),
                    [12, 8],
                    -2.0,
                ),
            ],
        };
        let mut setup = setup;
        if rearfoot_patches == 1 {
            setup
                .patches
                .retain(|p| !(p.segment == Segment::Rearfoot && p.role == PatchRole::Rear));
        }
        let score_of = |segment: Segment| match segment {
            Segment::Rearfoot => rearfoot_score,
            Segment::Forefoot => forefoot_score,
            _ => 0.9,
        };
        // Turn by `deg` about `q`, after `then`.
        let about = |q: ImagePoint, deg: f64, then: RigidTransform| {
            let turn = RigidTransform {
                angle_deg: deg,
                ..RigidTransform::default()
            };
            let moved = turn.apply(q);
            let t = RigidTransform {
                angle_deg: deg,
                tx_px: q.x - moved.x,
                ty_px: q.y - moved.y,
            };
            let o = t.apply(then.apply(ImagePoint::new(0.0, 0.0)));
            RigidTransform {
                angle_deg: deg + then.angle_deg,
                tx_px: o.x,
                ty_px: o.y,
            }
        };
        let (lm, vm) = (setup.landmarks["LM"], setup.landmarks["VM"]);
        let shank = about(lm, 5.0, RigidTransform::default());
        let rearfoot = about(lm, -10.0, RigidTransform::default());
        let forefoot = about(rearfoot.apply(vm), 8.0, rearfoot);
        let matches =
            |forefoot_turn_error_deg: f64, forefoot_shift_px: f64| -> Vec<(Match, bool)> {
                setup
                    .patches
                    .iter()
                    .map(|spec| {
                        let t = match spec.segment {
                            Segment::Shank => shank,
                            Segment::Rearfoot => rearfoot,
                            _ => forefoot,
                        };
                        let mut pose = t.apply_pose(spec.pose());
                        if spec.segment == Segment::Forefoot {
                            pose.angle_deg += forefoot_turn_error_deg;
                            pose.center.y += forefoot_shift_px;
                        }
                        (
                            Match {
                                pose,
                                score: score_of(spec.segment),
                            },
                            true,
                        )
                    })
                    .collect()
            };
        // Weight 9: the anchor as heavy as the patches' points, 9 (1 − 0.9) / 0.9 = 1.
        let angles = |m: &[(Match, bool)], weight: f64| -> Vec<f64> {
            let params = TrackerParams {
                joint_anchor_weight: weight,
                ..TrackerParams::default()
            };
            measure_frame(&setup, &setup.protocol.segments(), 0, 0.0, m, &params)
                .angles
                .iter()
                .map(|a| a.value_deg.expect("measured"))
                .collect()
        };
        let still: Vec<(Match, bool)> = setup
            .patches
            .iter()
            .map(|spec| {
                let pose = spec.pose();
                (
                    Match {
                        pose,
                        score: score_of(spec.segment),
                    },
                    true,
                )
            })
            .collect();
        let truth = angles(&matches(0.0, 0.0), 0.0);
        let turn = truth[1] - angles(&still, 0.0)[1];
        assert!((turn.abs() - 8.0).abs() < 1e-9, "forefoot turned {turn}");
        let close =
            |a: &[f64], b: &[f64], tol: f64| a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol);
        let exact_anchored = angles(&matches(0.0, 0.0), 9.0);
        assert!(
            close(&truth, &exact_anchored, 1e-9),
            "exact poses stay: {exact_anchored:?}"
        );
        let turned = matches(3.0, 0.0);
        let free = angles(&turned, 0.0);
        let anchored = angles(&turned, 9.0);
        assert!(
            ((free[1] - truth[1]).abs() - 3.0).abs() < 1e-6,
            "free {free:?}"
        );
        assert!(
            (anchored[1] - truth[1]).abs() < 1.0,
            "anchored {anchored:?}"
        );
        assert!(
            (anchored[0] - truth[0]).abs() < 1e-9,
            "the ankle does not move"
        );
        // 20 px off the joint: beyond 0.15 of the rearfoot's 100 px axis, no anchor.
        let elsewhere = matches(3.0, 20.0);
        let (free, anchored) = (angles(&elsewhere, 0.0), angles(&elsewhere, 9.0));
        assert!(close(&free, &anchored, 1e-9), "{free:?} {anchored:?}");
    }

    /// The whole leg swings fast (thigh and shank 5 degrees a frame, the knee fixed at 2
    /// degrees) and the shank is hidden for two frames after the reference: when it shows
    /// again it has turned 15 degrees from where it was lost, beyond the usual rotation
    /// search, but not from its thigh. Searched again at the knee it is found at once; without
    /// that it stays lost for the rest of the pass.
    #[test]
    fn a_lost_segment_is_found_again_hinged_at_its_neighbour() {
        const LAST: usize = 10;
        let pose = |k: usize| {
            let (hip, _, _) = motion(k);
            let thigh_deg = -20.0 + 5.0 * k as f64;
            (hip, thigh_deg, thigh_deg - 2.0)
        };
        let hidden = |k: usize| (REF + 1..=REF + 2).contains(&k);
        let leg = Leg::new();
        // Hidden: the shank walks behind a low wall of grain whose top is just under the knee.
        let frames = (0..=LAST)
            .map(|k| {
                let mut frame = leg.render_at(pose(k), &[], true);
                if hidden(k) {
                    let (hip, thigh_deg, shank_deg) = pose(k);
                    let (knee, _) = knee_ankle(hip, thigh_deg, shank_deg);
                    let mut rng = Lcg::new(k as u64);
                    for (_, y, p) in frame.enumerate_pixels_mut() {
                        if f64::from(y) > knee.y + 2.0 {
                            p.0[0] = 40.0 + 80.0 * rng.unit() as f32;
                        }
                    }
                }
                frame
            })
            .collect();
        let mut source = VecSource::from_float(frames);
        let setup = TrialSetup {
            frame_range: (0, LAST),
            ..knee_setup_at(pose(REF))
        };
        let truth = |k: usize| {
            let lm = landmarks_at(pose(k));
            thetas_from_landmarks(Protocol::Knee, WalkingDirection::LeftToRight, |n| {
                lm.get(n).copied()
            })
            .angle_deg(Angle::KneeFlexion)
            .expect("all landmarks")
        };
        let mut knees = |params: &TrackerParams| -> Vec<Option<f64>> {
            let run = knee_run(&mut source, &setup, params).expect("tracks");
            run.frames.iter().map(|f| f.angles[0].value_deg).collect()
        };
        let with = knees(&TrackerParams::default());
        let without = knees(&TrackerParams {
            reacquire_at_joints: false,
            ..TrackerParams::default()
        });
        for (k, &knee) in with.iter().enumerate() {
            if hidden(k) {
                assert_eq!(knee, None, "frame {k}: the shank is hidden");
                continue;
            }
            let got = knee.unwrap_or_else(|| panic!("frame {k}: no knee"));
            assert!(
                (got - truth(k)).abs() < 0.5,
                "frame {k}: {got:.2} vs {:.2}",
                truth(k)
            );
        }
        let found_without = (REF + 3..=LAST).filter(|&k| without[k].is_some()).count();
        assert_eq!(found_without, 0, "without: {without:?}");
    }
}
