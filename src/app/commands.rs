//! Every change of the application's state goes through [`apply`] with an [`AppCommand`].
//!
//! Screens push commands; the app applies them after the frame is drawn. Commands that edit
//! the session or the results record a [`Snapshot`] first, so undo and redo restore whole
//! states; consecutive edits with the same coalescing key (one drag, one text field) within
//! [`COALESCE_S`] share one undo step.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Instant, SystemTime};

use sagitta_engine::edit;
use sagitta_engine::geometry::{ImagePoint, WalkingDirection};
use sagitta_engine::io::results::{write_angles_csv, write_tracking_csv};
use sagitta_engine::io::session::{
    write_atomic, Anthropometrics, Events, Patch, Session, Side, Subject, Trial,
};
use sagitta_engine::kinematics::{Protocol, Segment};
use sagitta_engine::pipeline;
use sagitta_engine::tracking::{suggest_patches, RigidTransform};
use sagitta_engine::video;

use super::jobs::{spawn_suggest, spawn_tracking, JobEvent, SuggestedPatches, TrackingItem};
use super::state::{
    autosave_path, AppState, Correction, Doc, Recovery, Screen, SegmentationSettings, Snapshot,
};
use super::SagittaApp;

/// Edits within this many seconds with the same key are one undo step.
pub const COALESCE_S: f64 = 1.5;
/// Autosave interval, seconds.
pub const AUTOSAVE_S: u64 = 30;
/// Most undo steps kept.
const UNDO_LIMIT: usize = 200;

/// One field of a trial.
#[derive(Clone, Debug, PartialEq)]
pub enum TrialEdit {
    /// Its name (unique in the session).
    Name(String),
    /// Its protocol; landmarks and patches of another protocol are dropped.
    Protocol(Protocol),
    /// The leg in focus.
    Side(Side),
    /// The walking direction.
    Direction(WalkingDirection),
    /// The frame rate (required for image folders).
    Fps(Option<f64>),
    /// The reference frame.
    ReferenceFrame(usize),
    /// Frames to process, both ends included; `None` for the whole video.
    FrameRange(Option<[usize; 2]>),
    /// Gait events marked by hand (heel strikes and toe offs, frame numbers).
    Events(Option<Events>),
    /// The segmentation settings (K, α, T) of the mask; `None` for the defaults.
    Segmentation(Option<SegmentationSettings>),
}

/// Everything the user (or a job) can do to the state.
#[derive(Clone, Debug, PartialEq)]
pub enum AppCommand {
    /// A new empty session (unsaved).
    NewSession,
    /// Open a session file; the current one stays if it cannot be read.
    OpenSession(PathBuf),
    /// Open the shipped demo session as an unsaved copy.
    OpenDemo,
    /// Save to the session's file (it must have one).
    SaveSession,
    /// Save to another file, which becomes the session's.
    SaveSessionAs(PathBuf),
    /// Write the autosave side file now.
    Autosave,
    /// Replace the session with the autosave offered.
    RecoverAutosave,
    /// Delete the autosave offered and keep the session.
    DiscardAutosave,
    /// Show a screen.
    SetScreen(Screen),
    /// Select a trial.
    SelectTrial(usize),
    /// Show a frame.
    SetFrame(usize),
    /// Replace the subject.
    SetSubject(Subject),
    /// Replace the anthropometrics.
    SetAnthropometrics(Option<Anthropometrics>),
    /// Add a trial from a video file or image folder.
    AddTrial(PathBuf),
    /// Remove a trial.
    RemoveTrial(usize),
    /// Change a trial's field.
    EditTrial {
        /// Trial index.
        trial: usize,
        /// The change.
        edit: TrialEdit,
    },
    /// Place, move (`Some`) or remove (`None`) a landmark on the reference frame.
    SetLandmark {
        /// Trial index.
        trial: usize,
        /// The spec's name.
        name: String,
        /// Where, image pixels.
        at: Option<ImagePoint>,
    },
    /// Replace the trial's patches (move, resize, rotate, add, remove).
    SetPatches {
        /// Trial index.
        trial: usize,
        /// All its patches.
        patches: Vec<Patch>,
        /// Coalescing key (e.g. the patch being dragged).
        key: Option<String>,
    },
    /// Replace the trial's patches by the engine's suggestion.
    SuggestPatches(usize),
    /// Track these trials in the background, one after the other.
    StartTracking(Vec<usize>),
    /// Stop the running job.
    CancelJob,
    /// Move a tracked patch on the current frame (a correction for re-tracking).
    CorrectPatch {
        /// Trial index.
        trial: usize,
        /// The correction.
        correction: Correction,
    },
    /// Move a tracked segment as a whole on the current frame (its axis dragged): every patch
    /// of the segment is corrected to where this pose puts it.
    CorrectSegment {
        /// Trial index.
        trial: usize,
        /// The segment.
        segment: Segment,
        /// Its corrected pose, as a motion from the reference frame.
        image_from_reference: RigidTransform,
    },
    /// Drop the pending corrections of a trial.
    DiscardCorrections(usize),
    /// Re-track the trial from the corrected frame.
    RetrackFromHere(usize),
    /// Write every tracked trial's `angles.csv` and `tracking.csv` under this folder.
    SaveResults(PathBuf),
    /// Write the clinical report (PDF) of the tracked trials to this file.
    ExportReport(PathBuf),
    /// Ends the current run of coalesced edits (a drag was released).
    SealUndo,
    /// Undo the last edit.
    Undo,
    /// Redo the last undone edit.
    Redo,
    /// Hide a message.
    DismissMessage(usize),
}

/// Applies one command.
pub fn apply(app: &mut SagittaApp, command: AppCommand) {
    let s = &mut app.state;
    match command {
        AppCommand::NewSession => {
            let base = std::env::current_dir().unwrap_or_default();
            replace_doc(app, None, Session::new(base), false);
            app.state.info("New session: add trials, then save it");
        }
        AppCommand::OpenSession(path) => open_session(app, &path),
        AppCommand::OpenDemo => match demo_path() {
            Some(path) => match Session::load(&path) {
                Ok(session) => {
                    replace_doc(app, None, session, false);
                    app.state.info(format!(
                        "Opened the demo as an unsaved copy ({}); Save as… keeps your changes elsewhere",
                        path.display()
                    ));
                }
                Err(e) => app
                    .state
                    .error(format!("The demo session cannot be read: {e}")),
            },
            None => app
                .state
                .error("No demo in this installation: assets/demo/demo.sagitta.json was not found"),
        },
        AppCommand::SaveSession => {
            let Some(doc) = &s.doc else { return };
            match doc.path.clone() {
                Some(path) => save_to(app, &path),
                None => s.error("This session has no file yet: use Save as…"),
            }
        }
        AppCommand::SaveSessionAs(path) => {
            if let Some(doc) = &mut s.doc {
                let new_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
                rebase(&mut doc.session, &new_dir);
            }
            save_to(app, &path);
        }
        AppCommand::Autosave => {
            s.last_autosave = Instant::now();
            let Some(doc) = &s.doc else { return };
            let (Some(path), true) = (&doc.path, doc.dirty) else {
                return;
            };
            let side = autosave_path(path);
            if let Err(e) = write_atomic(&side, doc.session.to_json_string().as_bytes()) {
                let text = format!("Autosave failed: {e}: {}", side.display());
                s.error(text);
            }
        }
        AppCommand::RecoverAutosave => {
            let Some(r) = s.recovery.take() else { return };
            match Session::load(&r.autosave_path) {
                Ok(session) => {
                    replace_doc(app, Some(r.session_path.clone()), session, true);
                    app.state.info(format!(
                        "Recovered the autosave of {}; save to keep it",
                        r.session_path.display()
                    ));
                }
                Err(e) => {
                    app.state.error(format!(
                        "The autosave cannot be read ({e}); nothing changed"
                    ));
                }
            }
        }
        AppCommand::DiscardAutosave => {
            if let Some(r) = s.recovery.take() {
                if let Err(e) = std::fs::remove_file(&r.autosave_path) {
                    s.error(format!(
                        "Cannot delete the autosave: {e}: {}",
                        r.autosave_path.display()
                    ));
                }
            }
        }
        AppCommand::SetScreen(screen) => s.screen = screen,
        AppCommand::SelectTrial(i) => {
            if s.session().is_some_and(|x| i < x.trials.len()) && s.trial != Some(i) {
                s.trial = Some(i);
                s.frame = s.selected_trial().map_or(0, |t| t.reference_frame);
            }
        }
        AppCommand::SetFrame(f) => s.frame = f,
        AppCommand::SetSubject(subject) => {
            edit(app, Some("subject".into()), |session| {
                session.subject = Some(subject);
            });
        }
        AppCommand::SetAnthropometrics(a) => {
            edit(app, Some("anthropometrics".into()), |session| {
                session.anthropometrics_mm = a;
            });
        }
        AppCommand::AddTrial(path) => add_trial(app, &path),
        AppCommand::RemoveTrial(i) => {
            let Some(name) = s.trial_name(i) else {
                return;
            };
            edit(app, None, |session| {
                session.trials.remove(i);
            });
            let s = &mut app.state;
            s.results.remove(&name);
            s.corrections.remove(&name);
            let n = s.session().map_or(0, |x| x.trials.len());
            s.trial = match s.trial {
                Some(t) if t >= n => n.checked_sub(1),
                t => t,
            };
        }
        AppCommand::EditTrial { trial, edit: e } => edit_trial(app, trial, e),
        AppCommand::SetLandmark { trial, name, at } => {
            // Placing a landmark is a step of its own; moving one coalesces while dragging.
            let exists = s
                .session()
                .and_then(|x| x.trials.get(trial))
                .is_some_and(|t| t.landmarks.contains_key(&name));
            let key = (exists && at.is_some()).then(|| format!("landmark {trial} {name}"));
            edit(app, key, |session| {
                if let Some(t) = session.trials.get_mut(trial) {
                    match at {
                        Some(p) => {
                            t.landmarks.insert(name, p);
                        }
                        None => {
                            t.landmarks.shift_remove(&name);
                        }
                    }
                }
            });
        }
        AppCommand::SetPatches {
            trial,
            patches,
            key,
        } => {
            edit(app, key, |session| {
                if let Some(t) = session.trials.get_mut(trial) {
                    t.patches = patches;
                }
            });
        }
        AppCommand::SuggestPatches(trial) => {
            let Some((session, t)) = s
                .session()
                .and_then(|x| x.trials.get(trial).map(|t| (x.clone(), t.clone())))
            else {
                return;
            };
            let landmarks = t.landmarks.iter().map(|(k, v)| (k.clone(), *v)).collect();
            if suggest_patches(t.protocol, t.direction, &landmarks).is_empty() {
                s.error("No patches suggested: place the landmarks of the protocol first");
                return;
            }
            // In the background, as `sagitta run` places them: fitted to the silhouette and
            // checked against the frames beside the reference frame.
            if let Some(job) = app.jobs.suggest.take() {
                job.cancel();
            }
            match spawn_suggest(session, t, app.waker.clone()) {
                Ok(job) => app.jobs.suggest = Some(job),
                Err(e) => app
                    .state
                    .error(format!("Cannot start the patch suggestion: {e}")),
            }
        }
        AppCommand::StartTracking(trials) => start_tracking(app, &trials, false),
        AppCommand::CancelJob => {
            if let Some(job) = &app.jobs.tracking {
                job.cancel();
                s.info("Cancelling…");
            }
        }
        AppCommand::CorrectPatch { trial, correction } => {
            let frame = s.frame;
            let key = format!("correct {trial} {frame} {}", correction.patch);
            add_corrections(app, trial, key, vec![correction]);
        }
        AppCommand::CorrectSegment {
            trial,
            segment,
            image_from_reference,
        } => {
            let Some(result) = s
                .session()
                .and_then(|x| x.trials.get(trial))
                .and_then(|t| s.results.get(&t.name))
                .cloned()
            else {
                return;
            };
            if result.frame(s.frame).is_none() {
                return;
            }
            let corrections: Vec<Correction> =
                edit::segment_corrections(&result.setup, segment, image_from_reference)
                    .into_iter()
                    .map(|(patch, pose)| Correction { patch, pose })
                    .collect();
            if corrections.is_empty() {
                s.error(format!(
                    "The {} has no patch to carry the correction",
                    segment.as_str()
                ));
                return;
            }
            let key = format!("correct {trial} {} {}", s.frame, segment.as_str());
            add_corrections(app, trial, key, corrections);
        }
        AppCommand::DiscardCorrections(trial) => {
            let Some(name) = s.trial_name(trial) else {
                return;
            };
            if s.corrections.contains_key(&name) {
                record(app, None);
                app.state.corrections.remove(&name);
            }
        }
        AppCommand::RetrackFromHere(trial) => start_tracking(app, &[trial], true),
        AppCommand::SaveResults(dir) => save_results(app, &dir),
        AppCommand::ExportReport(pdf) => export_report(app, &pdf),
        AppCommand::SealUndo => {
            if let Some(last) = s.undo.last_mut() {
                last.1 = None;
            }
        }
        AppCommand::Undo => {
            let Some((snapshot, _, _)) = s.undo.pop() else {
                return;
            };
            if let Some(now) = s.snapshot() {
                s.redo.push(now);
            }
            restore(app, snapshot);
        }
        AppCommand::Redo => {
            let Some(snapshot) = s.redo.pop() else { return };
            if let Some(now) = s.snapshot() {
                s.undo.push((now, None, Instant::now()));
            }
            restore(app, snapshot);
        }
        AppCommand::DismissMessage(i) => {
            if i < s.messages.len() {
                s.messages.remove(i);
            }
        }
    }
}

/// Takes the suggested patches when they come: they replace the trial's patches (one undo
/// step) unless its landmarks or protocol changed meanwhile.
pub fn poll_suggest(app: &mut SagittaApp) {
    let Some(job) = &mut app.jobs.suggest else {
        return;
    };
    let mut finished = false;
    for event in job.poll() {
        match event {
            JobEvent::Item {
                result: Ok(out), ..
            } => take_suggestion(app, out),
            JobEvent::Item { result: Err(e), .. } => app.state.error(e),
            JobEvent::Finished => finished = true,
            JobEvent::Progress { .. } => {}
        }
    }
    if finished {
        app.jobs.suggest = None;
    }
}

fn take_suggestion(app: &mut SagittaApp, out: SuggestedPatches) {
    let s = &mut app.state;
    let asked = &out.trial;
    let Some((index, t)) = s.session().and_then(|x| {
        x.trials
            .iter()
            .enumerate()
            .find(|(_, t)| t.name == asked.name)
    }) else {
        return;
    };
    if t.protocol != asked.protocol || t.landmarks != asked.landmarks {
        s.info(format!(
            "{}: the suggested patches were dropped, the landmarks changed meanwhile",
            asked.name
        ));
        return;
    }
    match &out.unchecked {
        None => s.info(format!(
            "{}: {} patches suggested, fitted to the silhouette and checked against the \
             frames beside the reference frame",
            asked.name,
            out.patches.len()
        )),
        Some(why) => s.error(format!(
            "{}: patches placed from the landmarks alone ({why})",
            asked.name
        )),
    }
    let patches = out.patches;
    edit(app, None, |session| {
        if let Some(t) = session.trials.get_mut(index) {
            t.patches = patches;
        }
    });
}

/// Takes what the running job sent; results go in through the undo history.
pub fn poll_jobs(app: &mut SagittaApp) {
    let Some(job) = &mut app.jobs.tracking else {
        return;
    };
    let events = job.poll();
    let mut finished = false;
    for event in events {
        match event {
            JobEvent::Progress { .. } => {}
            JobEvent::Item { item, result } => match result {
                Ok(result) => {
                    let lost = result.run.report.lost_frames.len();
                    let total = result.run.frames.len();
                    let suggested = result.patches_suggested;
                    record(app, None);
                    let s = &mut app.state;
                    s.corrections.remove(&item);
                    s.results.insert(item.clone(), Arc::new(result));
                    s.info(format!(
                        "{item}: {total} frames tracked, {lost} with an angle missing{}",
                        if suggested {
                            " (patches placed by the program)"
                        } else {
                            ""
                        }
                    ));
                }
                Err(e) => app.state.error(e),
            },
            JobEvent::Finished => finished = true,
        }
    }
    if finished {
        app.jobs.tracking = None;
    }
}

/// Adds corrections of the current frame to a trial's pending ones (replacing those of the
/// same patches; corrections of another frame are dropped), as one undo step per `key`.
fn add_corrections(app: &mut SagittaApp, trial: usize, key: String, corrections: Vec<Correction>) {
    let s = &mut app.state;
    let Some(name) = s.trial_name(trial) else {
        return;
    };
    let frame = s.frame;
    record(app, Some(key));
    let entry = app
        .state
        .corrections
        .entry(name)
        .or_insert((frame, Vec::new()));
    if entry.0 != frame {
        *entry = (frame, Vec::new());
    }
    for c in corrections {
        entry.1.retain(|x| x.patch != c.patch);
        entry.1.push(c);
    }
}

/// Records the current state for undo before an edit.
fn record(app: &mut SagittaApp, key: Option<String>) {
    let s = &mut app.state;
    let Some(snapshot) = s.snapshot() else { return };
    s.redo.clear();
    if let (Some(k), Some((_, last_key, at))) = (&key, s.undo.last_mut()) {
        if last_key.as_ref() == Some(k) && at.elapsed().as_secs_f64() < COALESCE_S {
            *at = Instant::now();
            return;
        }
    }
    s.undo.push((snapshot, key, Instant::now()));
    if s.undo.len() > UNDO_LIMIT {
        s.undo.remove(0);
    }
}

/// Records, then edits the session and marks it dirty.
fn edit(app: &mut SagittaApp, key: Option<String>, f: impl FnOnce(&mut Session)) {
    if app.state.doc.is_none() {
        return;
    }
    record(app, key);
    if let Some(doc) = &mut app.state.doc {
        f(&mut doc.session);
        doc.dirty = true;
    }
}

fn restore(app: &mut SagittaApp, snapshot: Snapshot) {
    let s = &mut app.state;
    if let Some(doc) = &mut s.doc {
        doc.session = snapshot.session;
        doc.dirty = snapshot.dirty;
    }
    s.results = snapshot.results;
    s.corrections = snapshot.corrections;
    let n = s.session().map_or(0, |x| x.trials.len());
    if s.trial.is_some_and(|t| t >= n) {
        s.trial = n.checked_sub(1);
    }
}

fn replace_doc(app: &mut SagittaApp, path: Option<PathBuf>, session: Session, dirty: bool) {
    if let Some(job) = &app.jobs.tracking {
        job.cancel();
    }
    app.jobs.tracking = None;
    let s = &mut app.state;
    s.trial = (!session.trials.is_empty()).then_some(0);
    s.frame = session.trials.first().map_or(0, |t| t.reference_frame);
    s.doc = Some(Doc {
        path: path.clone(),
        session,
        dirty,
    });
    s.results.clear();
    s.corrections.clear();
    s.undo.clear();
    s.redo.clear();
    s.last_autosave = Instant::now();
    if let Some(p) = path {
        remember(app, p);
    }
}

fn remember(app: &mut SagittaApp, path: PathBuf) {
    let path = path.canonicalize().unwrap_or(path);
    let recent = &mut app.state.recent;
    recent.retain(|p| p != &path);
    recent.insert(0, path);
    recent.truncate(10);
}

fn open_session(app: &mut SagittaApp, path: &Path) {
    match Session::load(path) {
        Ok(session) => {
            let problems = session.validate();
            replace_doc(app, Some(path.to_path_buf()), session, false);
            let s = &mut app.state;
            s.info(format!("Opened {}", path.display()));
            if !problems.is_empty() {
                s.error(format!(
                    "The session has {} problem(s) to fix before tracking; see the Session screen",
                    problems.len()
                ));
            }
            s.recovery = newer_autosave(path);
        }
        Err(e) => app.state.error(format!(
            "Cannot open the session (the current one is unchanged): {e}"
        )),
    }
}

/// The autosave of `session_path`, when it exists and is newer than the session.
pub fn newer_autosave(session_path: &Path) -> Option<Recovery> {
    let side = autosave_path(session_path);
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let side_time = modified(&side)?;
    let session_time = modified(session_path).unwrap_or(SystemTime::UNIX_EPOCH);
    (side_time > session_time).then(|| Recovery {
        session_path: session_path.to_path_buf(),
        autosave_path: side,
    })
}

fn save_to(app: &mut SagittaApp, path: &Path) {
    let s = &mut app.state;
    let Some(doc) = &mut s.doc else { return };
    match doc.session.save(path) {
        Ok(()) => {
            doc.dirty = false;
            doc.path = Some(path.to_path_buf());
            let _ = std::fs::remove_file(autosave_path(path));
            s.info(format!("Saved {}", path.display()));
            remember(app, path.to_path_buf());
        }
        Err(e) => s.error(format!("Not saved (the file on disk is unchanged): {e}")),
    }
}

/// Before saving into another folder: relative paths become absolute so they still resolve.
fn rebase(session: &mut Session, new_dir: &Path) {
    let new_dir = new_dir
        .canonicalize()
        .unwrap_or_else(|_| new_dir.to_path_buf());
    let old_dir = session
        .base_dir
        .canonicalize()
        .unwrap_or_else(|_| session.base_dir.clone());
    if new_dir == old_dir {
        return;
    }
    let fix = |p: &PathBuf, base: &Path| -> PathBuf {
        if p.is_absolute() {
            p.clone()
        } else {
            base.join(p)
        }
    };
    for t in &mut session.trials {
        t.video = fix(&t.video, &old_dir);
        if let Some(r) = &mut t.reference {
            r.path = fix(&r.path, &old_dir);
        }
    }
    if let Some(c) = &mut session.calibration {
        if let Some(image) = &c.image {
            c.image = Some(fix(image, &old_dir));
        }
    }
    session.base_dir = new_dir;
}

fn add_trial(app: &mut SagittaApp, path: &Path) {
    let s = &mut app.state;
    let Some(doc) = &s.doc else {
        s.error("Open or create a session before adding trials");
        return;
    };
    let is_folder = path.is_dir();
    let opened = video::open(path, is_folder.then_some(25.0));
    let info = match opened {
        Ok(source) => source.info().clone(),
        Err(e) => {
            s.error(format!("Cannot add the trial: {e}"));
            return;
        }
    };
    let stem = path
        .file_stem()
        .map_or("trial".into(), |n| n.to_string_lossy().into_owned());
    let mut name = stem.clone();
    let mut k = 2;
    while doc.session.trials.iter().any(|t| t.name == name) {
        name = format!("{stem}-{k}");
        k += 1;
    }
    let base = doc
        .session
        .base_dir
        .canonicalize()
        .unwrap_or_else(|_| doc.session.base_dir.clone());
    let absolute = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    let video = absolute
        .strip_prefix(&base)
        .map_or(absolute.clone(), Path::to_path_buf);
    let trial = Trial {
        name: name.clone(),
        video,
        fps: Some(info.fps),
        protocol: Protocol::Knee,
        side: Side::Right,
        direction: WalkingDirection::LeftToRight,
        reference_frame: 0,
        frame_range: None,
        landmarks: Default::default(),
        patches: Vec::new(),
        events: None,
        reference: None,
        extra: Default::default(),
    };
    edit(app, None, |session| session.trials.push(trial));
    let s = &mut app.state;
    s.trial = s.session().map(|x| x.trials.len() - 1);
    s.frame = 0;
    s.info(if is_folder {
        format!(
            "Added {name}: {} images; set the folder's frame rate (25 frames/s assumed)",
            info.frame_count
        )
    } else {
        format!(
            "Added {name}: {} frames at {:.3} frames/s",
            info.frame_count, info.fps
        )
    });
}

fn edit_trial(app: &mut SagittaApp, trial: usize, e: TrialEdit) {
    let Some(old) = app
        .state
        .session()
        .and_then(|x| x.trials.get(trial))
        .cloned()
    else {
        return;
    };
    if let TrialEdit::Name(n) = &e {
        let taken = app.state.session().is_some_and(|x| {
            x.trials
                .iter()
                .enumerate()
                .any(|(i, t)| i != trial && &t.name == n)
        });
        if taken || n.trim().is_empty() {
            return;
        }
    }
    // Typing coalesces into one undo step; each event marked by hand is a step of its own.
    let key = (!matches!(e, TrialEdit::Events(_)))
        .then(|| format!("trial {trial} {:?}", std::mem::discriminant(&e)));
    let mut drop_results = false;
    edit(app, key, |session| {
        let Some(t) = session.trials.get_mut(trial) else {
            return;
        };
        match e {
            TrialEdit::Name(n) => t.name = n,
            TrialEdit::Protocol(p) => {
                if p != t.protocol {
                    let keep = p.landmarks();
                    t.landmarks.retain(|k, _| keep.contains(&k.as_str()));
                    let segments = p.segments();
                    t.patches.retain(|x| segments.contains(&x.segment));
                    t.protocol = p;
                    drop_results = true;
                }
            }
            TrialEdit::Side(x) => t.side = x,
            TrialEdit::Direction(d) => t.direction = d,
            TrialEdit::Fps(f) => t.fps = f,
            TrialEdit::ReferenceFrame(f) => t.reference_frame = f,
            TrialEdit::FrameRange(r) => t.frame_range = r,
            TrialEdit::Events(e) => t.events = e,
            TrialEdit::Segmentation(x) => SegmentationSettings::write_to(x, t),
        }
    });
    let s = &mut app.state;
    let new_name = s.trial_name(trial);
    if let Some(new_name) = new_name {
        if new_name != old.name {
            if let Some(r) = s.results.remove(&old.name) {
                s.results.insert(new_name.clone(), r);
            }
            if let Some(c) = s.corrections.remove(&old.name) {
                s.corrections.insert(new_name, c);
            }
        } else if drop_results {
            s.results.remove(&old.name);
            s.corrections.remove(&old.name);
        }
    }
}

fn start_tracking(app: &mut SagittaApp, trials: &[usize], retrack: bool) {
    let s = &mut app.state;
    if app.jobs.tracking.is_some() {
        s.error("A tracking job is already running: wait for it or cancel it");
        return;
    }
    let Some(doc) = &s.doc else { return };
    let problems: Vec<String> = doc
        .session
        .validate()
        .into_iter()
        .filter(|p| {
            p.trial.as_ref().is_none_or(|name| {
                trials
                    .iter()
                    .any(|&i| doc.session.trials.get(i).is_some_and(|t| &t.name == name))
            })
        })
        .map(|p| p.to_string())
        .collect();
    if let Some(first) = problems.first() {
        s.error(format!("Cannot track: {first}"));
        return;
    }
    let mut items = Vec::new();
    for &i in trials {
        let Some(t) = doc.session.trials.get(i) else {
            continue;
        };
        let retrack_item = if retrack {
            let (Some(result), Some((frame, corrections))) =
                (s.results.get(&t.name), s.corrections.get(&t.name))
            else {
                s.error("Nothing to re-track: drag a patch on a tracked frame first");
                return;
            };
            Some((Arc::clone(result), *frame, corrections.clone()))
        } else {
            None
        };
        items.push(TrackingItem {
            trial: t.clone(),
            retrack: retrack_item,
        });
    }
    if items.is_empty() {
        s.error("No trial to track: add one on the Session screen");
        return;
    }
    match spawn_tracking(doc.session.clone(), items, app.waker.clone()) {
        Ok(job) => {
            app.log_idle_frame_times();
            app.jobs.tracking = Some(job);
        }
        Err(e) => s.error(format!("Cannot start the tracking thread: {e}")),
    }
}

/// Writes each tracked trial's `angles.csv` and `tracking.csv` under `dir`: the trials
/// written, and the first failure.
fn write_results(s: &AppState, session: &Session, dir: &Path) -> (Vec<String>, Option<String>) {
    let mut written = Vec::new();
    let mut failed = None;
    for t in &session.trials {
        let Some(result) = s.results.get(&t.name) else {
            continue;
        };
        let trial_dir = dir.join(&t.name);
        let angles = pipeline::angle_rows(&result.run.frames);
        let patches = pipeline::patch_rows(&result.run.frames);
        let outcome = std::fs::create_dir_all(&trial_dir)
            .and_then(|()| write_angles_csv(&trial_dir.join("angles.csv"), t.protocol, &angles))
            .and_then(|()| write_tracking_csv(&trial_dir.join("tracking.csv"), &patches));
        match outcome {
            Ok(()) => written.push(t.name.clone()),
            Err(e) => {
                failed = Some(format!(
                    "Cannot write the results of {}: {e}: {}",
                    t.name,
                    trial_dir.display()
                ));
                break;
            }
        }
    }
    (written, failed)
}

fn save_results(app: &mut SagittaApp, dir: &Path) {
    let s = &mut app.state;
    let Some(session) = s.session().cloned() else {
        return;
    };
    let (written, failed) = write_results(s, &session, dir);
    if let Some(e) = failed {
        s.error(e);
    } else if written.is_empty() {
        s.error("No results to save: track a trial first");
    } else {
        s.info(format!(
            "Wrote the results of {} under {}",
            written.join(", "),
            dir.display()
        ));
    }
}

/// The report of the tracked trials: their results and the session are written to a
/// scratch folder, read back as `sagitta report` reads them, and laid out into `pdf`.
fn export_report(app: &mut SagittaApp, pdf: &Path) {
    let s = &mut app.state;
    let Some(session) = s.session().cloned() else {
        return;
    };
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let scratch =
        std::env::temp_dir().join(format!("sagitta-report-{}-{stamp}", std::process::id()));
    let outcome = (|| -> Result<(), String> {
        std::fs::create_dir_all(&scratch).map_err(|e| format!("{e}: {}", scratch.display()))?;
        let (written, failed) = write_results(s, &session, &scratch);
        if let Some(e) = failed {
            return Err(e);
        }
        if written.is_empty() {
            return Err("No results to report: track a trial first".into());
        }
        let session_path = scratch.join("session.sagitta.json");
        session.save(&session_path).map_err(|e| e.to_string())?;
        let input = sagitta_engine::report::load_report_input(&session_path, &scratch)
            .map_err(|e| e.to_string())?;
        sagitta_engine::report::write_report(
            &input,
            &sagitta_engine::report::ReportOptions::default(),
            pdf,
        )
        .map_err(|e| format!("{e}: {}", pdf.display()))
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    match outcome {
        Ok(()) => s.info(format!("Wrote the report {}", pdf.display())),
        Err(e) => s.error(format!("Cannot write the report: {e}")),
    }
}

/// The shipped demo session, looked for beside the working folder, the executable and the
/// source tree.
pub fn demo_path() -> Option<PathBuf> {
    let rel = Path::new("assets/demo/demo.sagitta.json");
    let mut candidates = vec![rel.to_path_buf()];
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(4) {
            candidates.push(dir.join(rel));
        }
    }
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(rel));
    candidates.into_iter().find(|p| p.is_file())
}
