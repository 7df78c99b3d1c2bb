//! What the application holds: the open session, the tracking results, the view state,
//! and the undo history. Everything here changes only through [`super::commands::apply`].

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::hybrid::HybridTrialFrame;
use sagitta_engine::io::session::{Session, Trial};
use sagitta_engine::kinematics::{Angle, Protocol, Segment};
use sagitta_engine::pipeline;
use sagitta_engine::segmentation::MogParams;
use sagitta_engine::tracking::{FrameTracking, Pose, TrackerParams, TrackingRun, TrialSetup};

/// The screens, in the order of the clinician's work.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Screen {
    /// Subject, anthropometrics, trials.
    Session,
    /// Landmarks and patches on the reference frame.
    Reference,
    /// Running the tracker.
    Tracking,
    /// Per-frame quality, flags and corrections.
    Review,
    /// Angle curves.
    Curves,
}

impl Screen {
    /// Every screen, in tab order.
    pub const ALL: [Screen; 5] = [
        Screen::Session,
        Screen::Reference,
        Screen::Tracking,
        Screen::Review,
        Screen::Curves,
    ];

    /// The tab's label.
    pub const fn label(self) -> &'static str {
        match self {
            Screen::Session => "Session",
            Screen::Reference => "Reference frame",
            Screen::Tracking => "Tracking",
            Screen::Review => "Review",
            Screen::Curves => "Curves",
        }
    }
}

/// The session being edited and where it lives on disk.
#[derive(Clone, Debug)]
pub struct Doc {
    /// The session file; `None` until saved for the first time.
    pub path: Option<PathBuf>,
    /// The session.
    pub session: Session,
    /// Changed since the last save.
    pub dirty: bool,
}

/// One trial's tracking result, as the GUI keeps it.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialResult {
    /// What was tracked (patches as tracked: the trial's, or the suggested ones).
    pub setup: TrialSetup,
    /// Every frame's patches, segment poses and angles.
    pub run: TrackingRun,
    /// True when the trial had no patches and the engine placed them.
    pub patches_suggested: bool,
    /// A `hybrid` trial's measurement of every processed frame (hip, knee and ankle points,
    /// segment axes), in frame order; empty for the other protocols.
    pub hybrid: Vec<HybridTrialFrame>,
}

impl TrialResult {
    /// The tracked frame `frame`, if it was processed.
    pub fn frame(&self, frame: usize) -> Option<&FrameTracking> {
        let first = self.run.frames.first()?.frame;
        let f = self.run.frames.get(frame.checked_sub(first)?)?;
        (f.frame == frame).then_some(f)
    }

    /// The hybrid measurement of frame `frame`, if it was processed (hybrid trials only).
    pub fn hybrid_frame(&self, frame: usize) -> Option<&HybridTrialFrame> {
        let first = self.hybrid.first()?.frame;
        let f = self.hybrid.get(frame.checked_sub(first)?)?;
        (f.frame == frame).then_some(f)
    }

    /// The angle series `angle`: (frame, time, value) for every frame where it was measured.
    pub fn angle_series(&self, angle: Angle) -> Vec<(usize, f64, f64)> {
        self.run
            .frames
            .iter()
            .filter_map(|f| {
                let v = f.angles.iter().find(|a| a.angle == angle)?.value_deg?;
                Some((f.frame, f.time_s, v))
            })
            .collect()
    }
}

/// Why a frame is flagged for review.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flag {
    /// A segment's best active patch scores low, or a segment has no active patch.
    LowScore,
    /// The set of active patches changed from the previous frame (a front/rear switch).
    PatchSwitch,
    /// An angle changed by more than [`ANGLE_JUMP_DEG`] from the previous frame.
    AngleJump,
}

impl Flag {
    /// Short text for lists and tooltips.
    pub const fn label(self) -> &'static str {
        match self {
            Flag::LowScore => "low score",
            Flag::PatchSwitch => "patch switch",
            Flag::AngleJump => "angle jump",
        }
    }
}

/// A frame whose best patch of a segment scores below this is flagged.
pub const LOW_SCORE: f64 = 0.75;
/// An angle that changes by more than this between neighbouring frames is flagged, degrees.
pub const ANGLE_JUMP_DEG: f64 = 8.0;

/// The confidence of `segment` on a frame: its best active patch's score, 0 when none.
pub fn segment_confidence(frame: &FrameTracking, segment: Segment) -> f64 {
    frame
        .patches
        .iter()
        .filter(|p| p.segment == segment && p.active)
        .map(|p| p.score)
        .fold(0.0, f64::max)
}

/// The flags of every frame of a run, in frame order.
pub fn flags(result: &TrialResult) -> Vec<(usize, Vec<Flag>)> {
    let segments = result.setup.protocol.segments();
    let frames = &result.run.frames;
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let mut out = Vec::new();
            if result.setup.protocol != Protocol::Hybrid
                && segments
                    .iter()
                    .any(|&s| segment_confidence(f, s) < LOW_SCORE)
            {
                out.push(Flag::LowScore);
            }
            if result.setup.protocol == Protocol::Hybrid && f.quality < LOW_SCORE {
                out.push(Flag::LowScore);
            }
            if let Some(prev) = i.checked_sub(1).map(|j| &frames[j]) {
                let active =
                    |f: &FrameTracking| f.patches.iter().map(|p| p.active).collect::<Vec<bool>>();
                if !f.patches.is_empty() && active(prev) != active(f) {
                    out.push(Flag::PatchSwitch);
                }
                let jump = f.angles.iter().zip(&prev.angles).any(|(a, b)| {
                    match (a.value_deg, b.value_deg) {
                        (Some(a), Some(b)) => (a - b).abs() > ANGLE_JUMP_DEG,
                        (None, None) => false,
                        _ => true,
                    }
                });
                if jump {
                    out.push(Flag::AngleJump);
                }
            }
            (f.frame, out)
        })
        .collect()
}

/// A corrected patch pose on one frame, waiting for "Re-track from here".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    /// Patch index in the result's setup.
    pub patch: usize,
    /// Where the operator put it.
    pub pose: Pose,
}

/// The edited state that undo and redo restore: the session and the results.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// The session as it was.
    pub session: Session,
    /// Dirty flag as it was.
    pub dirty: bool,
    /// Results by trial name.
    pub results: BTreeMap<String, Arc<TrialResult>>,
    /// Pending corrections by trial name, with their frame.
    pub corrections: BTreeMap<String, (usize, Vec<Correction>)>,
}

/// A message shown in the window until dismissed.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    /// The text.
    pub text: String,
    /// Errors are drawn in the error colour.
    pub is_error: bool,
}

/// An autosave found newer than its session, offered for recovery.
#[derive(Clone, Debug, PartialEq)]
pub struct Recovery {
    /// The session file.
    pub session_path: PathBuf,
    /// Its side file.
    pub autosave_path: PathBuf,
}

/// Everything the application holds apart from jobs, textures and preferences.
pub struct AppState {
    /// The open session.
    pub doc: Option<Doc>,
    /// Tracking results by trial name.
    pub results: BTreeMap<String, Arc<TrialResult>>,
    /// Patch corrections not yet re-tracked, by trial name: (frame, corrections).
    pub corrections: BTreeMap<String, (usize, Vec<Correction>)>,
    /// The screen shown.
    pub screen: Screen,
    /// The selected trial (index into the session's trials).
    pub trial: Option<usize>,
    /// The frame shown.
    pub frame: usize,
    /// Messages to the user, oldest first.
    pub messages: Vec<Message>,
    /// An autosave waiting for the user's answer.
    pub recovery: Option<Recovery>,
    /// Undo history, oldest first, with the coalescing key and time of each entry.
    pub undo: Vec<(Snapshot, Option<String>, Instant)>,
    /// Redo history.
    pub redo: Vec<Snapshot>,
    /// Recent session files, newest first (mirrored into the preferences).
    pub recent: Vec<PathBuf>,
    /// When the session was last autosaved (or opened).
    pub last_autosave: Instant,
}

impl Default for AppState {
    fn default() -> Self {
        Self {
            doc: None,
            results: BTreeMap::new(),
            corrections: BTreeMap::new(),
            screen: Screen::Session,
            trial: None,
            frame: 0,
            messages: Vec::new(),
            recovery: None,
            undo: Vec::new(),
            redo: Vec::new(),
            recent: Vec::new(),
            last_autosave: Instant::now(),
        }
    }
}

impl AppState {
    /// The session, if one is open.
    pub fn session(&self) -> Option<&Session> {
        self.doc.as_ref().map(|d| &d.session)
    }

    /// The name of trial `index` of the open session.
    pub fn trial_name(&self, index: usize) -> Option<String> {
        self.session()
            .and_then(|x| x.trials.get(index))
            .map(|t| t.name.clone())
    }

    /// The selected trial.
    pub fn selected_trial(&self) -> Option<&sagitta_engine::io::session::Trial> {
        self.session()?.trials.get(self.trial?)
    }

    /// The selected trial's result.
    pub fn selected_result(&self) -> Option<&Arc<TrialResult>> {
        self.results.get(&self.selected_trial()?.name)
    }

    /// Pending corrections of the selected trial on the current frame.
    pub fn pending_corrections(&self) -> &[Correction] {
        match self
            .selected_trial()
            .and_then(|t| self.corrections.get(&t.name))
        {
            Some((frame, c)) if *frame == self.frame => c,
            _ => &[],
        }
    }

    /// Adds an informational message.
    pub fn info(&mut self, text: impl Into<String>) {
        self.messages.push(Message {
            text: text.into(),
            is_error: false,
        });
    }

    /// Adds an error message.
    pub fn error(&mut self, text: impl Into<String>) {
        self.messages.push(Message {
            text: text.into(),
            is_error: true,
        });
    }

    /// The snapshot undo would restore to now.
    pub fn snapshot(&self) -> Option<Snapshot> {
        let doc = self.doc.as_ref()?;
        Some(Snapshot {
            session: doc.session.clone(),
            dirty: doc.dirty,
            results: self.results.clone(),
            corrections: self.corrections.clone(),
        })
    }
}

/// The side file an autosave of `session_path` goes to: `<session>.autosave.json`.
pub fn autosave_path(session_path: &std::path::Path) -> PathBuf {
    let mut name = session_path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".autosave.json");
    session_path.with_file_name(name)
}

/// The landmark's full name, for the guided clicks.
pub fn landmark_name(abbreviation: &str) -> &'static str {
    match abbreviation {
        "HF" => "head of the fibula",
        "LM" => "lateral malleolus",
        "CA" => "calcaneus",
        "VM" => "fifth metatarsal head",
        "TOE" => "big toe",
        "GT" => "greater trochanter",
        "LE" => "lateral femoral epicondyle",
        "ASIS" => "anterior superior iliac spine",
        "PSIS" => "posterior superior iliac spine",
        _ => "landmark",
    }
}

/// The landmarks of `protocol` not yet placed on the trial, in guided order.
pub fn missing_landmarks(trial: &sagitta_engine::io::session::Trial) -> Vec<&'static str> {
    trial
        .protocol
        .landmarks()
        .into_iter()
        .filter(|n| !trial.landmarks.contains_key(*n))
        .collect()
}

/// The frame being processed by a tracking job after `done` frames: forward from the
/// reference frame to the last, then backward from the reference frame to the first.
pub fn frame_being_tracked(reference: usize, range: (usize, usize), done: u64) -> usize {
    let done = done as usize;
    let forward = range.1 - reference + 1;
    if done == 0 {
        reference
    } else if done <= forward {
        reference + done - 1
    } else {
        reference.saturating_sub(done - forward).max(range.0)
    }
}

/// A patch's pose from its centre and angle.
pub fn pose(center: ImagePoint, angle_deg: f64) -> Pose {
    Pose { center, angle_deg }
}

/// A trial's segmentation settings as the mask preview edits them: the Mixture of Gaussians'
/// `K`, learning rate `α` and background fraction `T`. Saved in the trial's extension field
/// [`pipeline::SEGMENTATION_FIELD`], which `sagitta run` reads; the other MoG settings stay the
/// tracker's defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentationSettings {
    /// Gaussians per pixel (`K`).
    pub components: usize,
    /// Learning rate `α` per frame.
    pub learning_rate: f32,
    /// Fraction `T` of the weight the background Gaussians cover.
    pub background_ratio: f32,
}

impl SegmentationSettings {
    /// The MoG settings the tracker (and `sagitta run`) start from.
    pub fn base_params() -> MogParams {
        TrackerParams::default().mog
    }

    /// The trial's settings: its extension field over the tracker's defaults.
    pub fn of_trial(trial: &Trial) -> Self {
        Self::from_params(&pipeline::trial_mog_params(trial, &Self::base_params()))
    }

    /// The three settings of `params`.
    pub fn from_params(params: &MogParams) -> Self {
        Self {
            components: params.components,
            learning_rate: params.learning_rate,
            background_ratio: params.background_ratio,
        }
    }

    /// The full MoG settings: the tracker's defaults with these three.
    pub fn params(&self) -> MogParams {
        MogParams {
            components: self.components,
            learning_rate: self.learning_rate,
            background_ratio: self.background_ratio,
            ..Self::base_params()
        }
    }

    /// Writes these settings into the trial's extension field; the defaults remove it.
    pub fn write_to(settings: Option<Self>, trial: &mut Trial) {
        match settings.filter(|s| *s != Self::from_params(&Self::base_params())) {
            Some(s) => {
                let value = serde_json::json!({
                    "components": s.components,
                    "learning_rate": s.learning_rate,
                    "background_ratio": s.background_ratio,
                });
                trial
                    .extra
                    .insert(pipeline::SEGMENTATION_FIELD.to_owned(), value);
            }
            None => {
                trial.extra.shift_remove(pipeline::SEGMENTATION_FIELD);
            }
        }
    }
}
