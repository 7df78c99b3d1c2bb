//! One trial from session to result tables: open its video, check its frame range, measure
//! every frame, report progress.
//!
//! PLACEHOLDER MEASUREMENT (issue 2): until patch tracking lands (issue 3), the angles of a
//! frame are known only on the reference frame, where they come straight from the clicked
//! landmarks; every other frame is decoded (so a broken video fails here, not later) and
//! gets empty angle cells and quality 0, never a made-up number. Frame numbering, times
//! (each frame's PTS) and the file layout are final.

use std::ops::{ControlFlow, RangeInclusive};
use std::path::PathBuf;

use crate::io::results::{FrameAngles, PatchPose};
use crate::io::session::{Session, Trial};
use crate::job::{Progress, ProgressFn};
use crate::kinematics::thetas_from_landmarks;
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
    /// One row per patch per frame where the patch's pose is known.
    pub patches: Vec<PatchPose>,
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

/// Measures every frame of `frames` of an opened trial video.
///
/// See the module documentation: the measurement itself is a placeholder until tracking lands.
///
/// # Errors
/// [`PipelineError::Video`] when a frame fails to decode, [`PipelineError::Cancelled`] when
/// `on_progress` breaks.
pub fn measure_trial(
    source: &mut dyn FrameSource,
    trial: &Trial,
    frames: RangeInclusive<usize>,
    on_progress: &mut ProgressFn<'_>,
) -> Result<TrialRun, PipelineError> {
    let protocol = trial.protocol;
    let total = (frames.end() - frames.start() + 1) as u64;
    let reference_thetas = thetas_from_landmarks(protocol, trial.direction, |name| {
        trial.landmarks.get(name).copied()
    });
    let mut run = TrialRun::default();
    for (done, n) in frames.enumerate() {
        let frame = source.frame(n).map_err(|source| PipelineError::Video {
            trial: trial.name.clone(),
            source,
        })?;
        let is_reference = n == trial.reference_frame;
        let angles_deg: Vec<Option<f64>> = protocol
            .angles()
            .iter()
            .map(|&a| {
                if is_reference {
                    reference_thetas.angle_deg(a)
                } else {
                    None
                }
            })
            .collect();
        let measured = angles_deg.iter().filter(|a| a.is_some()).count();
        let quality = if angles_deg.is_empty() {
            0.0
        } else {
            measured as f64 / angles_deg.len() as f64
        };
        run.angles.push(FrameAngles {
            frame: n,
            time_s: frame.time_s,
            angles_deg,
            quality,
        });
        if is_reference {
            for (i, p) in trial.patches.iter().enumerate() {
                run.patches.push(PatchPose {
                    frame: n,
                    patch: i,
                    segment: p.segment,
                    role: p.role,
                    x: p.center.x,
                    y: p.center.y,
                    angle_deg: p.angle_deg,
                    score: 1.0,
                    active: true,
                });
            }
        }
        let progress = Progress {
            done: done as u64 + 1,
            total: Some(total),
        };
        if on_progress(progress) == ControlFlow::Break(()) {
            return Err(PipelineError::Cancelled {
                trial: trial.name.clone(),
            });
        }
    }
    Ok(run)
}
