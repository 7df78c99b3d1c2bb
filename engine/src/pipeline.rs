//! One trial from session to result tables: open its video, check its frame range, track its
//! patches ([`crate::tracking::track_trial`]), report progress, and turn the run into the rows
//! of `angles.csv` and `tracking.csv`.
//!
//! A trial without patches gets the ones [`suggest_patches`] places, and the run says so.
//! A `hybrid` trial is measured from its garments instead ([`crate::hybrid`]): the subject's
//! M1 and M2 and the session's calibration (for millimetres per pixel) are required, and the
//! background is the temporal median of frames sampled over the trial.

use std::ops::RangeInclusive;
use std::path::PathBuf;

use std::sync::Arc;

use image::{GrayImage, RgbImage};

use crate::calibration::calibrate_plane_from_image;
use crate::geometry::ImagePoint;
use crate::hybrid::{
    foreground_from_background, gain_across, gray_at_unit_gain, measure_hybrid_frame_in_colour,
    measure_hybrid_trial, HybridError, HybridFrameResult, HybridMeasurement, HybridParams,
    HybridSetup, HybridTrialFrame, StaticBackground,
};
use crate::io::overlay::{draw_hybrid_frame, write_frames, OverlayError, OverlayInfo};
use crate::io::results::{FrameAngles, PatchPose};
use crate::io::session::{Session, Trial};
use crate::job::ProgressFn;
use crate::kinematics::Protocol;
use crate::segmentation::{background_from_source, MogModel, MogParams};
use crate::tracking::probe::{
    backup_patches, keep_patches_moving_with_their_segment, late_patches, PROBE_FRAMES,
};
use crate::tracking::suggest::fit_patches_to_mask;
use crate::tracking::{float_from_gray, FloatImage};
use crate::tracking::{
    suggest_patches, track_trial, FrameTracking, PatchSpec, TrackError, TrackerParams,
    TrackingReport, TrialSetup,
};
use crate::video::{self, FrameSource, VideoError};

/// What can stop a trial. Each names the trial and, where it is the cause, the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The trial's video could not be opened or decoded.
    #[error("trial {trial:?}, field `video`: {source}")]
    Video {
        /// The trial.
        trial: String,
        /// What the video reader said.
        source: VideoError,
    },
    /// `frame_range` or `reference_frame` does not fit the video.
    #[error("trial {trial:?}, field `{field}`: {message}")]
    Frames {
        /// The trial.
        trial: String,
        /// `frame_range` or `reference_frame`.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The trial could not be tracked (a missing landmark, a flat patch, a broken frame…).
    #[error("trial {trial:?}: {source}")]
    Tracking {
        /// The trial.
        trial: String,
        /// What the tracker said.
        source: TrackError,
    },
    /// A hybrid trial could not be measured.
    #[error("trial {trial:?}: {source}")]
    Hybrid {
        /// The trial.
        trial: String,
        /// What the hybrid measurement said.
        source: HybridError,
    },
    /// A field the measurement needs is missing or unusable.
    #[error("trial {trial:?}, field `{field}`: {message}")]
    Needs {
        /// The trial.
        trial: String,
        /// The session field, e.g. `anthropometrics_mm` or `calibration`.
        field: &'static str,
        /// What is wrong and what to do.
        message: String,
    },
    /// The overlay video could not be written.
    #[error("trial {trial:?}: {source}")]
    Overlay {
        /// The trial.
        trial: String,
        /// What the overlay writer said.
        source: OverlayError,
    },
    /// The caller asked the job to stop.
    #[error("trial {trial:?}: cancelled")]
    Cancelled {
        /// The trial.
        trial: String,
    },
}

/// The result of measuring one trial.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrialRun {
    /// One row per processed frame, in frame order.
    pub angles: Vec<FrameAngles>,
    /// One row per patch per frame.
    pub patches: Vec<PatchPose>,
    /// The patches tracked, in `patch` index order (the trial's, or the suggested ones).
    pub patch_specs: Vec<PatchSpec>,
    /// True when the trial had no patches and the program placed them.
    pub patches_suggested: bool,
    /// Frames lost and warnings.
    pub report: TrackingReport,
    /// A `hybrid` trial's measurement of every processed frame (points, axes, how the hip
    /// was found), in frame order; empty for the other protocols.
    pub hybrid: Vec<HybridTrialFrame>,
}

/// Opens a trial's video, resolving its path against the session file's folder.
///
/// # Errors
/// [`PipelineError::Video`] naming the trial.
pub fn open_trial_video(
    session: &Session,
    trial: &Trial,
) -> Result<Box<dyn FrameSource>, PipelineError> {
    let path: PathBuf = session.resolve(&trial.video);
    video::open(&path, trial.fps).map_err(|source| PipelineError::Video {
        trial: trial.name.clone(),
        source,
    })
}

/// The frames to process: `frame_range` (both ends included) or the whole video, checked
/// against the video's frame count together with the reference frame.
///
/// # Errors
/// [`PipelineError::Frames`] naming the field.
pub fn frames_to_process(
    trial: &Trial,
    frame_count: usize,
) -> Result<RangeInclusive<usize>, PipelineError> {
    let frames_error = |field, message| PipelineError::Frames {
        trial: trial.name.clone(),
        field,
        message,
    };
    let last_frame = frame_count.saturating_sub(1);
    let range = match trial.frame_range {
        Some([first, last]) => {
            if first > last || last > last_frame {
                return Err(frames_error(
                    "frame_range",
                    format!("[{first}, {last}] does not fit the video's frames 0 to {last_frame}"),
                ));
            }
            first..=last
        }
        None => 0..=last_frame,
    };
    if !range.contains(&trial.reference_frame) {
        return Err(frames_error(
            "reference_frame",
            format!(
                "frame {} is outside the frames processed ({} to {})",
                trial.reference_frame,
                range.start(),
                range.end()
            ),
        ));
    }
    Ok(range)
}

/// The tracker's view of a trial: its protocol, direction, frames, landmarks and patches
/// (suggested ones when it has none; the flag says which).
pub fn tracking_setup(trial: &Trial, frames: &RangeInclusive<usize>) -> (TrialSetup, bool) {
    let landmarks = trial
        .landmarks
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let mut setup = TrialSetup {
        protocol: trial.protocol,
        direction: trial.direction,
        reference_frame: trial.reference_frame,
        frame_range: (*frames.start(), *frames.end()),
        landmarks,
        patches: trial
            .patches
            .iter()
            .map(|p| PatchSpec {
                segment: p.segment,
                role: p.role,
                center: p.center,
                size_px: p.size,
                angle_deg: p.angle_deg,
                backup: false,
                late: false,
            })
            .collect(),
    };
    let suggested = setup.patches.is_empty();
    if suggested {
        setup.patches = suggest_patches(setup.protocol, setup.direction, &setup.landmarks);
    }
    (setup, suggested)
}

/// Tracks every frame of `frames` of an opened trial video and measures its angles.
///
/// # Errors
/// [`PipelineError::Tracking`] when the setup cannot be tracked or a frame cannot be read,
/// [`PipelineError::Cancelled`] when `on_progress` breaks.
pub fn measure_trial(
    source: &mut dyn FrameSource,
    session: &Session,
    trial: &Trial,
    frames: RangeInclusive<usize>,
    params: &TrackerParams,
    on_progress: &mut ProgressFn<'_>,
) -> Result<TrialRun, PipelineError> {
    if trial.protocol == Protocol::Hybrid {
        return measure_hybrid(source, session, trial, frames, on_progress);
    }
    let (setup, params, patches_suggested) = prepared_setup(source, trial, &frames, params);
    let params = &params;
    let run = track_trial(source, &setup, params, on_progress).map_err(|e| match e {
        TrackError::Cancelled => PipelineError::Cancelled {
            trial: trial.name.clone(),
        },
        source => PipelineError::Tracking {
            trial: trial.name.clone(),
            source,
        },
    })?;
    Ok(TrialRun {
        angles: angle_rows(&run.frames),
        patches: patch_rows(&run.frames),
        patch_specs: setup.patches,
        patches_suggested,
        report: run.report,
        hybrid: Vec::new(),
    })
}

/// The rows of `angles.csv` for tracked frames.
pub fn angle_rows(frames: &[FrameTracking]) -> Vec<FrameAngles> {
    frames
        .iter()
        .map(|f| FrameAngles {
            frame: f.frame,
            time_s: f.time_s,
            angles_deg: f.angles.iter().map(|a| a.value_deg).collect(),
            quality: f.quality,
        })
        .collect()
}

/// The rows of `tracking.csv` for tracked frames: every patch of every frame.
pub fn patch_rows(frames: &[FrameTracking]) -> Vec<PatchPose> {
    frames
        .iter()
        .flat_map(|f| {
            f.patches.iter().map(move |p| PatchPose {
                frame: f.frame,
                patch: p.patch,
                segment: p.segment,
                role: p.role,
                x: p.pose.center.x,
                y: p.pose.center.y,
                angle_deg: p.pose.angle_deg,
                score: p.score,
                active: p.active,
            })
        })
        .collect()
}

/// The trial field, an extension of the session format (version 1 has no place for it), that
/// holds the trial's segmentation settings as the GUI's mask preview sets them:
/// `"segmentation": {"components": K, "learning_rate": alpha, "background_ratio": T}`, each
/// optional. Readers that do not know it keep it untouched (`extra`).
pub const SEGMENTATION_FIELD: &str = "segmentation";

/// `base` with the trial's segmentation settings ([`SEGMENTATION_FIELD`]) applied. A value
/// missing, of the wrong type or out of range (K in 1 to 8, alpha and T in (0, 1]) keeps
/// `base`'s.
pub fn trial_mog_params(trial: &Trial, base: &MogParams) -> MogParams {
    let mut params = base.clone();
    let Some(fields) = trial
        .extra
        .get(SEGMENTATION_FIELD)
        .and_then(|v| v.as_object())
    else {
        return params;
    };
    if let Some(k) = fields.get("components").and_then(serde_json::Value::as_u64) {
        if (1..=8).contains(&k) {
            params.components = k as usize;
        }
    }
    let unit = |name: &str| {
        fields
            .get(name)
            .and_then(serde_json::Value::as_f64)
            .filter(|v| *v > 0.0 && *v <= 1.0)
            .map(|v| v as f32)
    };
    if let Some(a) = unit("learning_rate") {
        params.learning_rate = a;
    }
    if let Some(t) = unit("background_ratio") {
        params.background_ratio = t;
    }
    params
}

/// The trial field, an extension of the session format like [`SEGMENTATION_FIELD`], that
/// holds tracker settings an operator may tune for one trial:
/// `"tracking": {"mask_background_samples": N, "min_score": s, "search_radius_px": r,
/// "rotation_range_deg": d, "background_check": b, "reacquire_at_joints": b,
/// "joint_anchor_weight": w}`, each optional;
/// `background_check: false` turns off [`crate::tracking::BackgroundCheck`] and
/// `reacquire_at_joints: false` [`TrackerParams::reacquire_at_joints`] (both on by default);
/// `joint_anchor_weight` (0 to 100, 0 off, 8 by default) is
/// [`TrackerParams::joint_anchor_weight`]. `mask_background_samples` above 0 matches each
/// patch on its pixels on the subject only ([`TrackerParams::mask_background_samples`]):
/// for a subject who walks through the view, so that the median of the clip is the
/// background.
pub const TRACKING_FIELD: &str = "tracking";

/// `base` with the trial's segmentation ([`SEGMENTATION_FIELD`]) and tracking
/// ([`TRACKING_FIELD`]) settings applied. A value missing, of the wrong type or out of range
/// (samples 0 to 200, score in [0, 1), radius 1 to 512 px, rotation 0 to 45 degrees) keeps
/// `base`'s.
pub fn trial_tracker_params(trial: &Trial, base: &TrackerParams) -> TrackerParams {
    let mut params = TrackerParams {
        mog: trial_mog_params(trial, &base.mog),
        ..base.clone()
    };
    let Some(fields) = trial.extra.get(TRACKING_FIELD).and_then(|v| v.as_object()) else {
        return params;
    };
    let number = |name: &str, lo: f64, hi: f64| {
        fields
            .get(name)
            .and_then(serde_json::Value::as_f64)
            .filter(|v| (lo..=hi).contains(v))
    };
    if let Some(n) = number("mask_background_samples", 0.0, 200.0) {
        params.mask_background_samples = n.round() as usize;
    }
    if let Some(s) = number("min_score", 0.0, 0.999) {
        params.min_score = s;
    }
    if let Some(r) = number("search_radius_px", 1.0, 512.0) {
        params.search.radius_px = r.round() as u32;
        params.max_search_radius_px = params.max_search_radius_px.max(params.search.radius_px);
    }
    if let Some(d) = number("rotation_range_deg", 0.0, 45.0) {
        params.search.rotation_range_deg = d;
    }
    if let Some(on) = fields
        .get("background_check")
        .and_then(serde_json::Value::as_bool)
    {
        params.background_check = on.then(|| base.background_check.clone().unwrap_or_default());
    }
    if let Some(on) = fields
        .get("reacquire_at_joints")
        .and_then(serde_json::Value::as_bool)
    {
        params.reacquire_at_joints = on;
    }
    if let Some(w) = number("joint_anchor_weight", 0.0, 100.0) {
        params.joint_anchor_weight = w;
    }
    params
}

/// What [`measure_trial`] tracks: the trial's setup ([`tracking_setup`]) with, when the
/// program placed the patches, the patches fitted to the silhouette
/// ([`fit_suggested_patches`]), and the tracker settings with the trial's segmentation
/// and tracking settings ([`trial_tracker_params`]). Deterministic, so an overlay or an edit drawn later sees the patches that
/// were tracked. The flag says whether the patches were suggested.
pub fn prepared_setup(
    source: &mut dyn FrameSource,
    trial: &Trial,
    frames: &RangeInclusive<usize>,
    params: &TrackerParams,
) -> (TrialSetup, TrackerParams, bool) {
    let (mut setup, patches_suggested) = tracking_setup(trial, frames);
    let params = trial_tracker_params(trial, params);
    if patches_suggested {
        fit_suggested_patches(source, &mut setup, &params);
    } else {
        add_backup_patches(source, &mut setup, &params);
    }
    (setup, params, patches_suggested)
}

/// Adds to the operator's patches those of the program's own suggestion (placed as for a trial
/// without patches, [`fit_suggested_patches`]) that move as the operator's patches of the same
/// segment move in the frames beside the reference frame and lie clear of every patch
/// ([`crate::tracking::probe::backup_patches`]): a thigh whose two patches the swinging arm
/// covers is still carried by one nearer the knee. The operator's patches keep their indices;
/// the backups follow them. Nothing is added when the frames cannot be read.
pub fn add_backup_patches(
    source: &mut dyn FrameSource,
    setup: &mut TrialSetup,
    params: &TrackerParams,
) {
    let Some(view) = ReferenceView::read(source, setup, params) else {
        return;
    };
    if view.frames.is_none() {
        return;
    }
    let mut suggestion = setup.clone();
    suggestion.patches = suggest_patches(setup.protocol, setup.direction, &setup.landmarks);
    view.fit_and_probe(&mut suggestion, params);
    view.add_backups(setup, &suggestion.patches, params);
}

/// Frames sampled over the clip for the background that suggested patches are fitted to.
const SUGGEST_BACKGROUND_SAMPLES: usize = 25;

/// Fits the landmark-only suggested patches to the subject's silhouette on the reference
/// frame ([`fit_patches_to_mask`]), then moves or drops the ones that do not move with their
/// segment in the frames beside it
/// ([`crate::tracking::probe::keep_patches_moving_with_their_segment`]): the background is the
/// temporal median of frames sampled over the whole clip and the reference frame is segmented
/// against it. When the frames
/// cannot be read or the mask misses the segment axes (e.g. a subject who never moves), the
/// landmark-only suggestion stands.
pub fn fit_suggested_patches(
    source: &mut dyn FrameSource,
    setup: &mut TrialSetup,
    params: &TrackerParams,
) {
    if let Some(view) = ReferenceView::read(source, setup, params) {
        view.fit_and_probe(setup, params);
        // Then backups beside them, as beside an operator's patches.
        let candidates = setup.patches.clone();
        view.add_backups(setup, &candidates, params);
    }
}

/// The reference frame (grey) and the [`PROBE_FRAMES`] frames before it (nearest first) and
/// after it, within the trial's frames.
type ProbeFrames = (FloatImage, Vec<FloatImage>, Vec<FloatImage>);

/// What the suggested and the backup patches are placed and checked on, read once.
struct ReferenceView {
    /// The reference frame's silhouette (0/255) against the temporal median of frames sampled
    /// over the whole clip, at the reference frame's exposure.
    mask: GrayImage,
    /// The same as a float image, as the probe matches on it.
    mask_f: FloatImage,
    /// The probed frames; `None` when the reference frame cannot be read as grey.
    frames: Option<ProbeFrames>,
}

impl ReferenceView {
    /// `None` when the clip has fewer than three frames or they cannot be read.
    fn read(
        source: &mut dyn FrameSource,
        setup: &TrialSetup,
        params: &TrackerParams,
    ) -> Option<Self> {
        let count = source.info().frame_count;
        if count < 3 {
            return None;
        }
        let background =
            background_from_source(source, 0..=count - 1, SUGGEST_BACKGROUND_SAMPLES).ok()?;
        let reference = source.frame(setup.reference_frame).ok()?;
        let background = at_exposure_of(&background, &reference.rgb);
        let mut model = MogModel::from_background_rgb(&background, params.mog.clone()).ok()?;
        let mut mask = GrayImage::new(1, 1);
        model.apply_rgb(&reference.rgb, &mut mask).ok()?;
        let mut mask_f = FloatImage::new(1, 1);
        float_from_gray(&mask, &mut mask_f);
        Some(Self {
            mask,
            mask_f,
            frames: probe_frames(source, setup),
        })
    }

    /// `setup`'s patches fitted to the silhouette, then slid or dropped by the probe.
    fn fit_and_probe(&self, setup: &mut TrialSetup, params: &TrackerParams) {
        fit_patches_to_mask(
            &mut setup.patches,
            setup.protocol,
            &setup.landmarks,
            &self.mask,
        );
        if let Some((reference, before, after)) = &self.frames {
            keep_patches_moving_with_their_segment(
                setup,
                reference,
                Some(&self.mask_f),
                before,
                after,
                &params.search,
            );
        }
    }

    /// Adds to `setup`'s patches the backups found among `candidates`
    /// ([`backup_patches`]); none when the probed frames could not be read.
    fn add_backups(
        &self,
        setup: &mut TrialSetup,
        candidates: &[PatchSpec],
        params: &TrackerParams,
    ) {
        if let Some((reference, before, after)) = &self.frames {
            let backups = backup_patches(
                setup,
                candidates,
                reference,
                Some(&self.mask_f),
                before,
                after,
                &params.search,
            );
            setup.patches.extend(backups);
            let late = late_patches(setup, candidates);
            setup.patches.extend(late);
        }
    }
}

fn probe_frames(source: &mut dyn FrameSource, setup: &TrialSetup) -> Option<ProbeFrames> {
    let r = setup.reference_frame;
    let (first, last) = setup.frame_range;
    let read = |source: &mut dyn FrameSource, k: usize| -> Option<FloatImage> {
        let frame = source.frame(k).ok()?;
        let mut f = FloatImage::new(1, 1);
        float_from_gray(&frame.gray(), &mut f);
        Some(f)
    };
    let reference = read(source, r)?;
    let before: Vec<FloatImage> = (r.saturating_sub(PROBE_FRAMES).max(first)..r)
        .rev()
        .map_while(|k| read(source, k))
        .collect();
    let after: Vec<FloatImage> = (r + 1..=(r + PROBE_FRAMES).min(last))
        .map_while(|k| read(source, k))
        .collect();
    Some((reference, before, after))
}

/// `background` brightened or darkened to the exposure of `frame`: scaled by the frame's
/// gain against it, a line across the picture ([`crate::segmentation::gain_across`]). With
/// the camera's exposure drifting by ±20 % over a clip, the whole reference frame differed
/// from the clip's median, the silhouette was the picture, and the suggested patches stayed
/// where the landmarks alone put them, straddling the leg's edges: knee RMSD 15.8° instead
/// of 0.1°.
fn at_exposure_of(background: &RgbImage, frame: &RgbImage) -> RgbImage {
    let (a, b) = crate::segmentation::gain_across(frame, background);
    let mut scaled = background.clone();
    let w = scaled.width() as usize;
    if w == 0 || crate::segmentation::exposure::is_unit_gain((a, b), scaled.width()) {
        return scaled;
    }
    for row in scaled.as_mut().chunks_exact_mut(3 * w) {
        for (x, pixel) in row.chunks_exact_mut(3).enumerate() {
            let gain = a + b * x as f64;
            for v in pixel {
                *v = (f64::from(*v) * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    scaled
}

/// Millimetres per pixel in the walking plane from the session's calibration, if it has one.
///
/// # Errors
/// A checkerboard image whose board cannot be found or read.
pub fn session_mm_per_px(session: &Session) -> Result<Option<f64>, String> {
    let Some(c) = &session.calibration else {
        return Ok(None);
    };
    match c.kind.as_str() {
        "scale" => Ok(c.mm_per_px),
        "checkerboard" => {
            let (Some(image), Some([cols, rows]), Some(square_mm)) =
                (&c.image, c.inner_corners, c.square_mm)
            else {
                return Ok(None);
            };
            let plane =
                calibrate_plane_from_image(&session.resolve(image), (cols, rows), square_mm, None)
                    .map_err(|e| e.to_string())?;
            Ok(Some(plane.mm_per_px))
        }
        _ => Ok(None),
    }
}

/// Temporal-median frames sampled for the hybrid protocol's background.
pub const BACKGROUND_SAMPLES: usize = 25;
/// A channel differing from the background by more than this is foreground (grey levels).
const FOREGROUND_THRESHOLD: u8 = 30;

/// The hybrid protocol's setup of a trial: the subject's M1 and M2 (`anthropometrics_mm`),
/// millimetres per pixel from the session's calibration, the trial's direction.
///
/// # Errors
/// [`PipelineError::Needs`] naming the missing field, [`PipelineError::Hybrid`] for
/// unusable values.
pub fn hybrid_setup(session: &Session, trial: &Trial) -> Result<HybridSetup, PipelineError> {
    let needs = |field, message: String| PipelineError::Needs {
        trial: trial.name.clone(),
        field,
        message,
    };
    let anthropometrics = session.anthropometrics_mm.as_ref().ok_or_else(|| {
        needs(
            "anthropometrics_mm",
            "the hybrid protocol needs the subject's m1_hip_to_condyle and m2_condyle_to_sock"
                .into(),
        )
    })?;
    let mm_per_px = session_mm_per_px(session)
        .map_err(|e| needs("calibration", e))?
        .ok_or_else(|| {
            needs(
                "calibration",
                "the hybrid protocol needs a calibration (checkerboard or scale) to turn M1 and M2 into pixels".into(),
            )
        })?;
    HybridSetup::from_anthropometrics(anthropometrics, mm_per_px, trial.direction).map_err(
        |source| PipelineError::Hybrid {
            trial: trial.name.clone(),
            source,
        },
    )
}

/// The hybrid protocol's picture of the empty scene for a trial: the temporal median of
/// [`BACKGROUND_SAMPLES`] frames sampled over `frames`, as [`measure_trial`] computes it.
///
/// # Errors
/// [`PipelineError::Needs`] (field `video`) when the frames cannot be read.
pub fn hybrid_background(
    source: &mut dyn FrameSource,
    trial: &Trial,
    frames: RangeInclusive<usize>,
) -> Result<RgbImage, PipelineError> {
    background_from_source(source, frames, BACKGROUND_SAMPLES).map_err(|e| PipelineError::Needs {
        trial: trial.name.clone(),
        field: "video",
        message: format!("cannot estimate the background: {e}"),
    })
}

/// One frame of a hybrid trial measured again with everything a review overlay draws.
#[derive(Clone, Debug)]
pub struct HybridFrameOverlay {
    /// The frame's measurement and overlay (garments, skeleton, circles, intersections).
    pub result: HybridFrameResult,
    /// The background used: the one given, or the one computed (keep it for the next frame
    /// of the same trial).
    pub background: Arc<RgbImage>,
}

/// Measures `frame` of a hybrid trial as [`measure_trial`] does, keeping the overlay: the
/// same setup ([`hybrid_setup`]), background ([`hybrid_background`], or `background` when
/// given) and foreground threshold. `sock_hint` picks the sock whose centroid is nearest
/// to it (pass the run's [`crate::hybrid::HybridMeasurement::sock_centroid`] of the frame,
/// so the overlay shows the leg the run followed); without it the largest sock is used.
///
/// The trial run may also have used the previous frame's ankle and foot, and it leaves
/// empty the segment angles that jump away from their neighbours in time, so in frames
/// where the socks touch its axes can differ from this frame-alone measurement; on the
/// darkest skins it may also have taken the far leg out at the shade its other frames
/// showed, where this frame's own histogram shows none.
///
/// # Errors
/// [`PipelineError::Needs`] / [`PipelineError::Hybrid`] for a trial the protocol cannot
/// measure, [`PipelineError::Frames`] for a frame outside the video, [`PipelineError::Video`]
/// when it cannot be read.
pub fn hybrid_frame_overlay(
    source: &mut dyn FrameSource,
    session: &Session,
    trial: &Trial,
    frame: usize,
    background: Option<Arc<RgbImage>>,
    sock_hint: Option<ImagePoint>,
) -> Result<HybridFrameOverlay, PipelineError> {
    let setup = hybrid_setup(session, trial)?;
    let frames = frames_to_process(trial, source.info().frame_count)?;
    if frame >= source.info().frame_count {
        return Err(PipelineError::Frames {
            trial: trial.name.clone(),
            field: "frame",
            message: format!(
                "frame {frame} is past the video's {} frames",
                source.info().frame_count
            ),
        });
    }
    let background = match background {
        Some(b) => b,
        None => Arc::new(hybrid_background(source, trial, frames)?),
    };
    let picture = source.frame(frame).map_err(|source| PipelineError::Video {
        trial: trial.name.clone(),
        source,
    })?;
    let result =
        measure_frame_alone(&picture.rgb, &background, &setup, sock_hint).map_err(|source| {
            PipelineError::Hybrid {
                trial: trial.name.clone(),
                source,
            }
        })?;
    Ok(HybridFrameOverlay { result, background })
}

/// One hybrid frame measured on its own against `background` (the foreground at the
/// pipeline's threshold, default parameters), keeping the overlay.
fn measure_frame_alone(
    rgb: &RgbImage,
    background: &RgbImage,
    setup: &HybridSetup,
    sock_hint: Option<ImagePoint>,
) -> Result<HybridFrameResult, HybridError> {
    if rgb.dimensions() != background.dimensions() {
        return Err(HybridError::MaskSize {
            mask_width: background.width(),
            mask_height: background.height(),
            frame_width: rgb.width(),
            frame_height: rgb.height(),
        });
    }
    let foreground = foreground_from_background(rgb, background, FOREGROUND_THRESHOLD);
    let gain = gain_across(rgb, background);
    let gray = gray_at_unit_gain(video::gray_from_rgb(rgb), gain);
    measure_hybrid_frame_in_colour(
        &gray,
        rgb,
        gain,
        &foreground,
        setup,
        &HybridParams::default(),
        sock_hint,
    )
}

/// Writes the overlay video of a measured hybrid trial to `path` (MP4 at the video's
/// rate): every frame of `run` (a [`measure_trial`] result of `trial`) with the garments,
/// skeleton, circles and cut-edge crossings of [`hybrid_frame_overlay`] (the sock the run
/// followed, found by its centroid) under the axes and joints the run measured, drawn by
/// [`crate::io::overlay::draw_hybrid_frame`]. A frame the protocol cannot measure alone is
/// written with the run's axes only.
///
/// # Errors
/// [`PipelineError::Needs`] / [`PipelineError::Hybrid`] for a trial the protocol cannot
/// measure or a `run` with no hybrid frames, [`PipelineError::Video`] for a frame that
/// cannot be read, [`PipelineError::Overlay`] when encoding fails or is cancelled.
pub fn write_hybrid_overlay(
    source: &mut dyn FrameSource,
    session: &Session,
    trial: &Trial,
    run: &TrialRun,
    path: &std::path::Path,
    on_progress: &mut ProgressFn<'_>,
) -> Result<OverlayInfo, PipelineError> {
    let setup = hybrid_setup(session, trial)?;
    let (Some(first), Some(last)) = (run.hybrid.first(), run.hybrid.last()) else {
        return Err(PipelineError::Needs {
            trial: trial.name.clone(),
            field: "protocol",
            message: "the run has no hybrid frames to draw".into(),
        });
    };
    let frames = first.frame..=last.frame;
    let background = hybrid_background(source, trial, frames.clone())?;
    let measured: std::collections::BTreeMap<usize, &HybridMeasurement> = run
        .hybrid
        .iter()
        .map(|f| (f.frame, &f.measurement))
        .collect();
    let none = HybridMeasurement::default();
    let mut draw = |_: usize, frame: usize, img: &mut RgbImage| {
        let m = measured.get(&frame).copied().unwrap_or(&none);
        let alone = measure_frame_alone(img, &background, &setup, m.sock_centroid).ok();
        draw_hybrid_frame(img, alone.as_ref().map(|r| &r.overlay), m);
    };
    let fps = source.info().fps;
    write_frames(source, frames, fps, path, on_progress, &mut draw).map_err(|e| match e {
        OverlayError::Video(source) => PipelineError::Video {
            trial: trial.name.clone(),
            source,
        },
        OverlayError::Cancelled => PipelineError::Cancelled {
            trial: trial.name.clone(),
        },
        source => PipelineError::Overlay {
            trial: trial.name.clone(),
            source,
        },
    })
}

fn measure_hybrid(
    source: &mut dyn FrameSource,
    session: &Session,
    trial: &Trial,
    frames: RangeInclusive<usize>,
    on_progress: &mut ProgressFn<'_>,
) -> Result<TrialRun, PipelineError> {
    let setup = hybrid_setup(session, trial)?;
    let hybrid_error = |source| PipelineError::Hybrid {
        trial: trial.name.clone(),
        source,
    };
    let background = hybrid_background(source, trial, frames.clone())?;
    let mut foreground = StaticBackground {
        background: Arc::new(background),
        threshold: FOREGROUND_THRESHOLD,
    };
    let run = measure_hybrid_trial(
        source,
        &mut foreground,
        &setup,
        &HybridParams::default(),
        Some([*frames.start(), frames.end() + 1]),
        on_progress,
    )
    .map_err(|e| match e {
        HybridError::Cancelled => PipelineError::Cancelled {
            trial: trial.name.clone(),
        },
        e => hybrid_error(e),
    })?;
    let mut out = TrialRun::default();
    for f in &run.frames {
        let m = &f.measurement;
        let angles_deg = vec![
            m.hip_flexion_deg,
            m.knee_flexion_deg,
            m.ankle_dorsiflexion_deg,
        ];
        if angles_deg.iter().any(Option::is_none) {
            out.report.lost_frames.push(f.frame);
        }
        out.angles.push(FrameAngles {
            frame: f.frame,
            time_s: f.time_s,
            angles_deg,
            quality: m.quality,
        });
    }
    if !out.report.lost_frames.is_empty() {
        out.report.warnings.push(format!(
            "{} of {} frames have an angle the garments could not give (empty cells)",
            out.report.lost_frames.len(),
            out.angles.len()
        ));
    }
    out.hybrid = run.frames;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(segmentation: &str) -> Trial {
        let json = format!(
            r#"{{"name": "t", "video": "v.mp4", "protocol": "knee", "side": "right",
                "direction": "left-to-right", "reference_frame": 0{segmentation}}}"#
        );
        serde_json::from_str(&json).expect("trial")
    }

    #[test]
    fn a_trial_s_segmentation_settings_override_the_defaults_in_range_only() {
        let base = MogParams::default();
        assert_eq!(trial_mog_params(&trial(""), &base), base);
        let set = trial(
            r#", "segmentation": {"components": 5, "learning_rate": 0.05, "background_ratio": 0.9}"#,
        );
        let p = trial_mog_params(&set, &base);
        assert_eq!(p.components, 5);
        assert!((p.learning_rate - 0.05).abs() < 1e-7);
        assert!((p.background_ratio - 0.9).abs() < 1e-7);
        assert_eq!(p.min_sigma, base.min_sigma, "the rest stays");
        let bad = trial(
            r#", "segmentation": {"components": 0, "learning_rate": 2.0, "background_ratio": "x"}"#,
        );
        assert_eq!(trial_mog_params(&bad, &base), base);
    }

    #[test]
    fn a_trial_s_tracking_settings_override_the_defaults_in_range_only() {
        let base = TrackerParams::default();
        let plain = trial_tracker_params(&trial(""), &base);
        assert_eq!(plain.mask_background_samples, base.mask_background_samples);
        assert_eq!(plain.min_score, base.min_score);
        let set = trial(
            r#", "tracking": {"mask_background_samples": 25, "min_score": 0.5, "search_radius_px": 300, "rotation_range_deg": 15}, "segmentation": {"components": 4}"#,
        );
        let p = trial_tracker_params(&set, &base);
        assert_eq!(p.mask_background_samples, 25);
        assert_eq!(p.min_score, 0.5);
        assert_eq!(p.search.radius_px, 300);
        assert_eq!(
            p.max_search_radius_px, 300,
            "the widest window is at least the usual one"
        );
        assert_eq!(p.search.rotation_range_deg, 15.0);
        assert_eq!(p.mog.components, 4, "segmentation settings apply too");
        assert_eq!(p.velocity_gain, base.velocity_gain, "the rest stays");
        let bad = trial(
            r#", "tracking": {"mask_background_samples": -1, "min_score": 1.5, "search_radius_px": 0, "rotation_range_deg": "x"}"#,
        );
        let p = trial_tracker_params(&bad, &base);
        assert_eq!(p.mask_background_samples, base.mask_background_samples);
        assert_eq!(p.min_score, base.min_score);
        assert_eq!(p.search.radius_px, base.search.radius_px);
        assert_eq!(p.search.rotation_range_deg, base.search.rotation_range_deg);
        assert!(base.background_check.is_some(), "on by default");
        let off = trial(r#", "tracking": {"background_check": false}"#);
        assert_eq!(trial_tracker_params(&off, &base).background_check, None);
        let on = trial(r#", "tracking": {"background_check": true}"#);
        let without = TrackerParams {
            background_check: None,
            ..base.clone()
        };
        assert_eq!(
            trial_tracker_params(&on, &without).background_check,
            Some(crate::tracking::BackgroundCheck::default())
        );
        let not_a_flag = trial(r#", "tracking": {"background_check": 0}"#);
        assert_eq!(trial_tracker_params(&not_a_flag, &base), base);
        assert!(base.reacquire_at_joints, "on by default");
        let off = trial(r#", "tracking": {"reacquire_at_joints": false}"#);
        assert!(!trial_tracker_params(&off, &base).reacquire_at_joints);
        let not_a_flag = trial(r#", "tracking": {"reacquire_at_joints": "no"}"#);
        assert_eq!(trial_tracker_params(&not_a_flag, &base), base);
        assert_eq!(base.joint_anchor_weight, 8.0, "anchored by default");
        let off = trial(r#", "tracking": {"joint_anchor_weight": 0}"#);
        assert_eq!(trial_tracker_params(&off, &base).joint_anchor_weight, 0.0);
        let out_of_range = trial(r#", "tracking": {"joint_anchor_weight": -1}"#);
        assert_eq!(trial_tracker_params(&out_of_range, &base), base);
    }
}

#[cfg(test)]
mod hybrid_tests {
    use std::path::Path;

    use super::*;
    use crate::hybrid::render::{render_walk, FigureDims, RenderedWalk, Scene};
    use crate::io::session::{Anthropometrics, Calibration};
    use crate::job::ignore_progress;

    const MM_PER_PX: f64 = 3.5;
    const FRAMES: usize = 30;

    /// A rendered walk (one gait cycle, plain wall, both legs) and a session whose M1 and M2
    /// are the figure's thigh and knee-to-cuff lengths at 3.5 mm per pixel.
    fn rendered() -> (RenderedWalk, Session, Trial) {
        let dims = FigureDims::default();
        let walk = render_walk(&Scene::default(), &dims, FRAMES, FRAMES as f64, false);
        let mut session = Session::new(Path::new("."));
        session.anthropometrics_mm = Some(Anthropometrics {
            m1_hip_to_condyle: Some(dims.thigh_px * MM_PER_PX),
            m2_condyle_to_sock: Some(dims.sock_cuff_from_knee_px * MM_PER_PX),
            ..Anthropometrics::default()
        });
        session.calibration = Some(Calibration {
            kind: "scale".into(),
            mm_per_px: Some(MM_PER_PX),
            ..Calibration::default()
        });
        let trial: Trial = serde_json::from_str(
            r#"{"name": "h", "video": "frames", "fps": 60, "protocol": "hybrid",
                "side": "right", "direction": "left-to-right", "reference_frame": 0}"#,
        )
        .expect("trial");
        (walk, session, trial)
    }

    /// The rendered near sock: the pure white of the garments, below the underwear.
    fn rendered_near_sock(frame: &RgbImage) -> GrayImage {
        GrayImage::from_fn(frame.width(), frame.height(), |x, y| {
            let white = frame.get_pixel(x, y).0 == [240, 240, 238];
            image::Luma([if white && y >= 200 { 255 } else { 0 }])
        })
    }

    #[test]
    fn a_hybrid_run_keeps_every_frame_and_the_overlay_of_a_frame_shows_what_it_measured() {
        let (mut walk, session, trial) = rendered();
        let frames = frames_to_process(&trial, FRAMES).expect("frames");
        let run = measure_trial(
            &mut walk.source,
            &session,
            &trial,
            frames,
            &TrackerParams::default(),
            &mut ignore_progress,
        )
        .expect("run");
        assert_eq!(run.hybrid.len(), FRAMES);
        assert!(run
            .hybrid
            .iter()
            .zip(&run.angles)
            .all(|(h, a)| h.frame == a.frame && a.angles_deg[1] == h.measurement.knee_flexion_deg));
        let setup = hybrid_setup(&session, &trial).expect("setup");
        let mut background: Option<Arc<RgbImage>> = None;
        let mut same_axes = 0;
        let mut measured = 0;
        for f in run.hybrid.iter().filter(|f| f.measurement.axes.len() == 4) {
            measured += 1;
            let o = hybrid_frame_overlay(
                &mut walk.source,
                &session,
                &trial,
                f.frame,
                background.clone(),
                f.measurement.sock_centroid,
            )
            .expect("overlay");
            background = Some(Arc::clone(&o.background));
            let m = &o.result.measurement;
            let close = |a: ImagePoint, b: ImagePoint| (a.x - b.x).hypot(a.y - b.y) < 1e-6;
            let same = m.axes.len() == f.measurement.axes.len()
                && m.axes.iter().zip(&f.measurement.axes).all(|(a, b)| {
                    a.segment == b.segment && close(a.from, b.from) && close(a.to, b.to)
                });
            same_axes += usize::from(same);
            let radii: Vec<f64> = o
                .result
                .overlay
                .circles
                .iter()
                .map(|c| c.radius_px)
                .collect();
            assert_eq!(
                radii,
                vec![setup.m1_px(), setup.m2_px()],
                "frame {}",
                f.frame
            );
            let truth = rendered_near_sock(&walk.source.frame(f.frame).expect("frame").rgb);
            let sock = o.result.overlay.sock.as_ref().expect("a sock");
            let (mut both, mut rendered_px, mut shown_px) = (0usize, 0usize, 0usize);
            for (t, s) in truth.as_raw().iter().zip(sock.as_raw()) {
                rendered_px += usize::from(*t > 0);
                shown_px += usize::from(*s > 0);
                both += usize::from(*t > 0 && *s > 0);
            }
            assert!(
                rendered_px > 500 && both as f64 >= 0.99 * rendered_px as f64,
                "frame {}: the sock mask covers the rendered sock ({both} of {rendered_px} px)",
                f.frame
            );
            // Where the socks touch, the far sock's pixels joined to the near one's blob are
            // in it too (frame 7: 5 %).
            assert!(
                both as f64 >= 0.9 * shown_px as f64,
                "frame {}: and little else ({both} of {shown_px} px)",
                f.frame
            );
        }
        assert!(
            measured >= 25,
            "{measured} of {FRAMES} frames fully measured"
        );
        assert_eq!(same_axes, measured, "the overlay's axes are the run's");
    }

    #[test]
    fn a_hybrid_overlay_names_what_the_session_lacks() {
        let (mut walk, mut session, trial) = rendered();
        session.anthropometrics_mm = None;
        let err = hybrid_frame_overlay(&mut walk.source, &session, &trial, 3, None, None)
            .expect_err("no M1, M2");
        assert!(matches!(
            err,
            PipelineError::Needs {
                field: "anthropometrics_mm",
                ..
            }
        ));
        let (mut walk, session, trial) = rendered();
        let err = hybrid_frame_overlay(&mut walk.source, &session, &trial, FRAMES, None, None)
            .expect_err("past the end");
        assert!(matches!(err, PipelineError::Frames { field: "frame", .. }));
    }

    /// A clinic-like walk (clutter, the arm, noise) under strong lighting drift (gain
    /// through 1 ± 0.3) with every frame JPEG-compressed at quality 60, written as PNG frames
    /// and run as `sagitta run` runs it. The near sock shares its blob with a second track
    /// after the socks part; that track's foot, kept from before it lost the sock, was more
    /// than 14 degrees from every later one and left the ankle unmeasured from frame 54 on:
    /// 51 of 90 frames, RMSD 8.2 degrees by `sagitta run` (now 78 frames, 0.98 there and 1.34
    /// against the rendered poses here).
    #[test]
    fn a_jpeg_walk_under_drifting_light_keeps_its_ankle_after_the_socks_part() {
        use crate::synth::hybrid::{
            dims_for_width, render_hybrid_walk, scene_for_size, write_hybrid_trial,
            HybridTrialParams,
        };
        let dir = tempfile::tempdir().expect("tempdir");
        let direction = crate::geometry::WalkingDirection::LeftToRight;
        let params = HybridTrialParams {
            scene: Scene {
                ground_y_px: scene_for_size(480, 360, direction).ground_y_px,
                lighting_drift: 0.3,
                seed: 43,
                ..Scene::realistic(direction)
            },
            dims: dims_for_width(480),
            jpeg_quality: Some(60),
            ..HybridTrialParams::default()
        };
        let session = write_hybrid_trial(dir.path(), "drift", &params).expect("written");
        let trial = &session.trials[0];
        let mut source = open_trial_video(&session, trial).expect("frames");
        let frames = frames_to_process(trial, params.frames).expect("frames");
        let run = measure_trial(
            source.as_mut(),
            &session,
            trial,
            frames,
            &TrackerParams::default(),
            &mut ignore_progress,
        )
        .expect("run");
        let truth: Vec<f64> = render_hybrid_walk(&params)
            .expect("renders")
            .poses
            .iter()
            .map(|p| p.near.ankle_dorsiflexion_deg)
            .collect();
        let column = Protocol::Hybrid
            .angles()
            .iter()
            .position(|&a| a == crate::kinematics::Angle::AnkleDorsiflexion)
            .expect("ankle column");
        let pairs: Vec<(f64, f64)> = run
            .angles
            .iter()
            .filter_map(|a| a.angles_deg[column].map(|v| (v, truth[a.frame])))
            .collect();
        let n = pairs.len() as f64;
        let bias = pairs.iter().map(|(m, t)| m - t).sum::<f64>() / n;
        let rmsd = (pairs
            .iter()
            .map(|(m, t)| (m - t - bias).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        eprintln!(
            "drift 0.3 + JPEG 60: ankle on {} of {} frames, RMSD {rmsd:.2} deg, delta {bias:.2}",
            pairs.len(),
            truth.len()
        );
        assert!(pairs.len() >= 75, "ankle on {} frames", pairs.len());
        assert!(
            rmsd <= 1.5 && bias.abs() <= 1.0,
            "rmsd {rmsd}, delta {bias}"
        );
    }
}
