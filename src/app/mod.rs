//! The desktop application (eframe): the clinician's whole job, from session to curves.
//!
//! - [`state`]: what the application holds (session, results, undo history, view state).
//! - [`commands`]: [`commands::AppCommand`] and [`commands::apply`], the one path by which
//!   state changes; undo and redo restore snapshots of the edited state.
//! - [`jobs`]: tracking runs on a named thread with progress and cancel; the worker wakes the
//!   UI through a closure, so the engine never sees egui.
//! - [`frames`]: the frames shown are read on their own thread.
//! - `screens`: session, reference frame, tracking, review, curves; `widgets`: the frame
//!   view (zoom, pan, magnifier), overlays and the review timeline.

pub mod commands;
pub mod frames;
pub mod jobs;
pub mod prefs;
pub mod screens;
pub mod state;
pub mod widgets;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use sagitta_engine::io::overlay as overlay_rgb;

use commands::{apply, poll_jobs, AppCommand, AUTOSAVE_S};
use frames::FrameReader;
use jobs::{
    spawn_hybrid_overlay, spawn_mask_preview, HybridBackgroundKey, HybridOverlayKey,
    HybridOverlayOutput, JobEvent, Jobs, MaskKey, MaskOutput, Waker,
};
use prefs::{Prefs, PREFS_KEY};
use state::{AppState, Screen, SegmentationSettings};
use widgets::frame_view::{FrameView, Grab, ViewTransform};

/// Opens the main window and runs until it is closed.
///
/// # Errors
/// The window or its graphics context cannot be created (no display, no OpenGL).
pub fn run() -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("Sagitta")
            .with_inner_size([1280.0, 800.0])
            .with_min_inner_size([900.0, 600.0])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    eframe::run_native(
        "Sagitta",
        options,
        Box::new(|cc| {
            let prefs: Prefs = cc
                .storage
                .and_then(|s| eframe::get_value(s, PREFS_KEY))
                .unwrap_or_default();
            let ctx = cc.egui_ctx.clone();
            let waker: Waker = Arc::new(move || ctx.request_repaint());
            let mut app = SagittaApp::new(prefs, waker);
            app.frame_log = std::env::var_os("SAGITTA_FRAME_TIMES").map(PathBuf::from);
            // Scripted runs (screenshots, frame-time measurements) open a session at start.
            if let Some(path) = std::env::var_os("SAGITTA_SESSION") {
                app.push(AppCommand::OpenSession(PathBuf::from(path)));
            } else if app.state.recent.is_empty() && commands::demo_path().is_some() {
                // The very first start: the bundled demo, so there is something to look at.
                app.push(AppCommand::OpenDemo);
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))
}

/// One trial's line of the session's comparison table.
#[derive(Clone, Debug)]
pub struct TrialComparisonRow {
    /// The comparison, or why there is none.
    pub comparison: Result<sagitta_engine::compare::trial_metrics::TrialComparison, String>,
    /// The trial's protocol, direction and leg, and its heel strikes (from the session).
    pub curves: Option<sagitta_engine::compare::trial_metrics::TrialCurves>,
}

/// The session table's rows (trial name, comparison), keyed by the results' addresses.
pub type SessionComparisons = (Vec<usize>, Vec<(String, TrialComparisonRow)>);

/// What the frame views show and how: not part of the edited state.
#[derive(Default)]
pub struct ViewState {
    /// The selected trial's video.
    pub reader: Option<FrameReader>,
    /// The frame on screen: its index, pixel size and texture.
    pub texture: Option<(usize, [usize; 2], egui::TextureHandle)>,
    /// Zoom and pan of the frame view, one per screen.
    pub frame_views: [FrameView; 5],
    /// What the pointer holds on the frame view.
    pub grab: Option<Grab>,
    /// Where the last frame view drew the image (tests click through it).
    pub last_transform: Option<ViewTransform>,
    /// Curves against the gait cycle instead of time.
    pub curves_by_cycle: bool,
    /// The comparison of the shown result with its trial's marker-based reference, keyed by
    /// the result's address (recomputed when the result changes).
    pub comparison: Option<(
        usize,
        Result<sagitta_engine::compare::trial_metrics::TrialComparison, String>,
    )>,
    /// The comparisons of every tracked trial with a reference, keyed by the results'
    /// addresses: the session table of the curves screen.
    pub session_comparisons: Option<SessionComparisons>,
    /// When the tracking screen last followed the job's frame.
    pub followed_at: Option<Instant>,
    /// Error of the last video open, shown on the frame views.
    pub video_error: Option<String>,
    /// The segmentation mask is drawn over the frame (reference and review screens).
    pub show_mask: bool,
    /// The newest mask preview received.
    pub mask: Option<MaskView>,
    /// The background of the last video segmented, kept for the next preview.
    pub mask_background: Option<(PathBuf, Arc<image::RgbImage>)>,
    /// Why the preview of this key failed (it is not retried until the key changes).
    pub mask_error: Option<(MaskKey, String)>,
    /// A hybrid trial's garments, skeleton, circles and intersections are drawn over the
    /// frame (review screen).
    pub show_hybrid_overlay: bool,
    /// The newest hybrid overlay received.
    pub hybrid_overlay: Option<HybridOverlayView>,
    /// The background of the last hybrid trial measured, kept for its next frame.
    pub hybrid_background: Option<(HybridBackgroundKey, Arc<image::RgbImage>)>,
    /// Why the overlay of this key failed (it is not retried until the key changes).
    pub hybrid_overlay_error: Option<(HybridOverlayKey, String)>,
}

/// A hybrid overlay ready to draw.
pub struct HybridOverlayView {
    /// What it is of.
    pub key: HybridOverlayKey,
    /// The frame measured again, with its overlay.
    pub result: Arc<sagitta_engine::hybrid::HybridFrameResult>,
    /// The garments (underwear, sock, the others) and the skeleton as a translucent texture.
    pub texture: egui::TextureHandle,
}

/// A mask preview ready to draw.
pub struct MaskView {
    /// What it is of.
    pub key: MaskKey,
    /// The mask (255 foreground).
    pub mask: Arc<image::GrayImage>,
    /// Its share of foreground pixels, in [0, 1].
    pub foreground_fraction: f64,
    /// The mask as a translucent overlay texture.
    pub texture: egui::TextureHandle,
}

/// Colour of the foreground in the mask overlay (drawn at [`MASK_ALPHA`]): a yellow that
/// none of the segment or landmark colours is.
const MASK_RGB: [u8; 3] = [255, 225, 0];
/// Opacity of the mask overlay's foreground, 0 to 255: the frame stays visible under it.
const MASK_ALPHA: u8 = 90;

/// The application: state, jobs, view and preferences.
pub struct SagittaApp {
    /// The edited state.
    pub state: AppState,
    /// Background jobs.
    pub jobs: Jobs,
    /// Frame view, textures, video reader.
    pub view: ViewState,
    /// Preferences (persisted by eframe).
    pub prefs: Prefs,
    /// Wakes the UI from worker threads.
    pub waker: Waker,
    /// Commands pushed while drawing, applied after the frame.
    pub pending: Vec<AppCommand>,
    /// Intervals between frames while a tracking job runs, seconds.
    pub frame_times: Vec<f32>,
    /// Time spent building each frame's UI while a job runs, seconds.
    pub ui_times: Vec<f32>,
    last_frame_at: Option<Instant>,
    /// Where to append frame-time summaries (`SAGITTA_FRAME_TIMES`); also repaints
    /// continuously while a job runs so the frame rate, not the job, sets the interval.
    pub frame_log: Option<PathBuf>,
}

impl SagittaApp {
    /// The application with these preferences; offers the autosave of a recent session
    /// when it is newer than the session (a crash or an unsaved exit).
    pub fn new(prefs: Prefs, waker: Waker) -> Self {
        let mut state = AppState {
            recent: prefs.recent.clone(),
            screen: Screen::Session,
            ..AppState::default()
        };
        state.recovery = state
            .recent
            .iter()
            .find_map(|p| commands::newer_autosave(p));
        Self {
            state,
            jobs: Jobs::default(),
            view: ViewState::default(),
            prefs,
            waker,
            pending: Vec::new(),
            frame_times: Vec::new(),
            ui_times: Vec::new(),
            last_frame_at: None,
            frame_log: None,
        }
    }

    /// Queues a command, applied at the end of the frame.
    pub fn push(&mut self, command: AppCommand) {
        self.pending.push(command);
    }

    /// Applies the queued commands now.
    pub fn apply_pending(&mut self) {
        for command in std::mem::take(&mut self.pending) {
            apply(self, command);
        }
        self.prefs.recent = self.state.recent.clone();
        self.prefs.screen = self.state.screen;
    }

    /// Work that is not drawing: jobs, frames, autosave. Called before each [`Self::ui`].
    pub fn logic(&mut self, ctx: &egui::Context) {
        self.apply_pending();
        let was_running = self.jobs.tracking.is_some();
        poll_jobs(self);
        commands::poll_suggest(self);
        if was_running && self.jobs.tracking.is_none() {
            self.log_frame_times();
        }
        self.sync_reader(ctx);
        self.sync_mask(ctx);
        self.sync_hybrid_overlay(ctx);
        if self.state.last_autosave.elapsed() >= Duration::from_secs(AUTOSAVE_S) {
            apply(self, AppCommand::Autosave);
        }
        ctx.request_repaint_after(Duration::from_secs(AUTOSAVE_S));
        // Frame intervals: while a job runs, and (when logging) also idle, as a baseline.
        if self.jobs.tracking.is_some() || self.frame_log.is_some() {
            let now = Instant::now();
            if let Some(last) = self.last_frame_at {
                self.frame_times.push((now - last).as_secs_f32());
            }
            self.last_frame_at = Some(now);
            if self.frame_log.is_some() {
                ctx.request_repaint();
            }
        } else {
            self.last_frame_at = None;
        }
    }

    /// Opens the selected trial's video when it changed, asks for the current frame, uploads
    /// frames that arrived.
    fn sync_reader(&mut self, ctx: &egui::Context) {
        let wanted = self
            .state
            .session()
            .zip(self.state.selected_trial())
            .map(|(s, t)| (s.resolve(&t.video), t.fps));
        let Some((path, fps)) = wanted else {
            self.view.reader = None;
            self.view.texture = None;
            return;
        };
        let fps_key = |f: Option<f64>| f.map(f64::to_bits);
        let reopen = self
            .view
            .reader
            .as_ref()
            .is_none_or(|r| r.path != path || fps_key(r.fps) != fps_key(fps));
        if reopen {
            self.view.texture = None;
            self.view.reader = match FrameReader::open(path, fps, self.waker.clone()) {
                Ok(r) => Some(r),
                Err(e) => {
                    self.view.video_error = Some(e.to_string());
                    None
                }
            };
        }
        let Some(reader) = &mut self.view.reader else {
            return;
        };
        let new_frame = reader.poll();
        self.view.video_error = match &reader.info {
            Some(Err(e)) => Some(e.clone()),
            _ => reader.frame_error.clone(),
        };
        if let Some(count) = reader.frame_count() {
            if count > 0 && self.state.frame >= count {
                self.state.frame = count - 1;
            }
            reader.request(self.state.frame);
        }
        if new_frame {
            if let Some((index, rgb)) = &reader.frame {
                let size = [rgb.width() as usize, rgb.height() as usize];
                let image = egui::ColorImage::from_rgb(size, rgb.as_raw());
                let options = egui::TextureOptions {
                    magnification: egui::TextureFilter::Nearest,
                    minification: egui::TextureFilter::Linear,
                    ..Default::default()
                };
                match &mut self.view.texture {
                    Some((i, s, handle)) => {
                        handle.set(image, options);
                        *i = *index;
                        *s = size;
                    }
                    None => {
                        let handle = ctx.load_texture("sagitta-frame", image, options);
                        self.view.texture = Some((*index, size, handle));
                    }
                }
            }
        }
    }

    /// The mask preview the window should show now: the selected trial's current frame with
    /// its settings, when the overlay is on and the screen has one.
    pub fn wanted_mask(&self) -> Option<MaskKey> {
        if !self.view.show_mask || !matches!(self.state.screen, Screen::Reference | Screen::Review)
        {
            return None;
        }
        let session = self.state.session()?;
        let trial = self.state.selected_trial()?;
        Some(MaskKey {
            video: session.resolve(&trial.video),
            fps: trial.fps,
            frame: self.state.frame,
            settings: SegmentationSettings::of_trial(trial),
        })
    }

    /// The mask preview to draw over the current frame: the newest one of this video and
    /// frame (its settings may be a step behind while the next one is computed).
    pub fn shown_mask(&self) -> Option<&MaskView> {
        let wanted = self.wanted_mask()?;
        self.view
            .mask
            .as_ref()
            .filter(|m| m.key.video == wanted.video && m.key.frame == wanted.frame)
    }

    /// Takes what the mask job sent, and starts the preview wanted when it is neither shown
    /// nor being computed (a preview of something else is cancelled).
    fn sync_mask(&mut self, ctx: &egui::Context) {
        if let Some((key, job)) = &mut self.jobs.mask {
            let key = key.clone();
            let mut finished = false;
            for event in job.poll() {
                match event {
                    JobEvent::Item { result, .. } => match result {
                        Ok(MaskOutput::Background(path, background)) => {
                            self.view.mask_background = Some((path, background));
                        }
                        Ok(MaskOutput::Mask(key, mask)) => {
                            self.view.mask = Some(mask_view(ctx, key, mask));
                            self.view.mask_error = None;
                        }
                        Err(e) => self.view.mask_error = Some((key.clone(), e)),
                    },
                    JobEvent::Finished => finished = true,
                    JobEvent::Progress { .. } => {}
                }
            }
            if finished {
                self.jobs.mask = None;
            }
        }
        let Some(wanted) = self.wanted_mask() else {
            return;
        };
        let shown = self.view.mask.as_ref().is_some_and(|m| m.key == wanted);
        let running = self.jobs.mask.as_ref().is_some_and(|(k, _)| *k == wanted);
        let failed = self
            .view
            .mask_error
            .as_ref()
            .is_some_and(|(k, _)| *k == wanted);
        if shown || running || failed {
            return;
        }
        if let Some((_, job)) = self.jobs.mask.take() {
            job.cancel();
        }
        let background = self
            .view
            .mask_background
            .as_ref()
            .filter(|(p, _)| *p == wanted.video)
            .map(|(_, b)| Arc::clone(b));
        match spawn_mask_preview(wanted.clone(), background, self.waker.clone()) {
            Ok(job) => self.jobs.mask = Some((wanted, job)),
            Err(e) => {
                self.view.mask_error = Some((wanted, format!("Cannot start the mask job: {e}")));
            }
        }
    }

    /// The hybrid overlay the window should show now: the selected hybrid trial's current
    /// frame, with the sock its run followed there, when the overlay is on and the review
    /// screen is shown.
    pub fn wanted_hybrid_overlay(&self) -> Option<HybridOverlayKey> {
        if !self.view.show_hybrid_overlay || self.state.screen != Screen::Review {
            return None;
        }
        let session = self.state.session()?;
        let trial = self.state.selected_trial()?;
        if trial.protocol != sagitta_engine::kinematics::Protocol::Hybrid {
            return None;
        }
        let result = self.state.selected_result()?;
        let frame = self.state.frame;
        let (first, last) = result.setup.frame_range;
        Some(HybridOverlayKey {
            background: HybridBackgroundKey {
                video: session.resolve(&trial.video),
                frames: [first, last],
            },
            trial: trial.clone(),
            anthropometrics: session.anthropometrics_mm.clone(),
            calibration: session.calibration.clone(),
            frame,
            sock_hint: result
                .hybrid_frame(frame)
                .and_then(|f| f.measurement.sock_centroid),
        })
    }

    /// The hybrid overlay to draw over the current frame: the one of this trial and frame.
    pub fn shown_hybrid_overlay(&self) -> Option<&HybridOverlayView> {
        let wanted = self.wanted_hybrid_overlay()?;
        self.view
            .hybrid_overlay
            .as_ref()
            .filter(|o| o.key == wanted)
    }

    /// Takes what the hybrid overlay job sent, and starts the overlay wanted when it is
    /// neither shown nor being computed (an overlay of something else is cancelled).
    fn sync_hybrid_overlay(&mut self, ctx: &egui::Context) {
        if let Some((key, job)) = &mut self.jobs.hybrid_overlay {
            let key = key.clone();
            let mut finished = false;
            for event in job.poll() {
                match event {
                    JobEvent::Item { result, .. } => match result {
                        Ok(HybridOverlayOutput::Background(k, background)) => {
                            self.view.hybrid_background = Some((k, background));
                        }
                        Ok(HybridOverlayOutput::Overlay(key, result)) => {
                            self.view.hybrid_overlay = Some(hybrid_overlay_view(ctx, *key, result));
                            self.view.hybrid_overlay_error = None;
                        }
                        Err(e) => self.view.hybrid_overlay_error = Some((key.clone(), e)),
                    },
                    JobEvent::Finished => finished = true,
                    JobEvent::Progress { .. } => {}
                }
            }
            if finished {
                self.jobs.hybrid_overlay = None;
            }
        }
        let Some(wanted) = self.wanted_hybrid_overlay() else {
            return;
        };
        let shown = self
            .view
            .hybrid_overlay
            .as_ref()
            .is_some_and(|o| o.key == wanted);
        let running = self
            .jobs
            .hybrid_overlay
            .as_ref()
            .is_some_and(|(k, _)| *k == wanted);
        let failed = self
            .view
            .hybrid_overlay_error
            .as_ref()
            .is_some_and(|(k, _)| *k == wanted);
        if shown || running || failed {
            return;
        }
        let Some(session) = self.state.session().cloned() else {
            return;
        };
        if let Some((_, job)) = self.jobs.hybrid_overlay.take() {
            job.cancel();
        }
        let background = self
            .view
            .hybrid_background
            .as_ref()
            .filter(|(k, _)| *k == wanted.background)
            .map(|(_, b)| Arc::clone(b));
        match spawn_hybrid_overlay(session, wanted.clone(), background, self.waker.clone()) {
            Ok(job) => self.jobs.hybrid_overlay = Some((wanted, job)),
            Err(e) => {
                self.view.hybrid_overlay_error =
                    Some((wanted, format!("Cannot start the overlay job: {e}")));
            }
        }
    }

    /// Zoom and pan of the current screen's frame view.
    pub fn frame_view_mut(&mut self) -> &mut FrameView {
        &mut self.view.frame_views[self.state.screen as usize]
    }

    /// Frame count of the selected trial's video, once open.
    pub fn frame_count(&self) -> Option<usize> {
        self.view.reader.as_ref().and_then(FrameReader::frame_count)
    }

    /// Logs the idle frame intervals so far (before a job starts), when logging.
    pub fn log_idle_frame_times(&mut self) {
        self.log_times("idle (no job)");
    }

    fn log_frame_times(&mut self) {
        self.log_times("while tracking");
    }

    fn log_times(&mut self, what: &str) {
        if self.frame_times.is_empty() {
            return;
        }
        let summary = |v: &mut Vec<f32>| {
            v.sort_by(f32::total_cmp);
            let median = v[v.len() / 2] * 1000.0;
            let worst = v.last().copied().unwrap_or(0.0) * 1000.0;
            (median, worst, v.len())
        };
        let (median, worst, n) = summary(&mut self.frame_times);
        let (ui_median, ui_worst, _) = if self.ui_times.is_empty() {
            (0.0, 0.0, 0)
        } else {
            summary(&mut self.ui_times)
        };
        let line = format!(
            "frame interval {what}: median {median:.1} ms, worst {worst:.1} ms over {n} frames; UI build median {ui_median:.2} ms, worst {ui_worst:.2} ms"
        );
        if let Some(path) = &self.frame_log {
            use std::io::Write as _;
            if let Ok(mut f) = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
            {
                let _ = writeln!(f, "{line}");
            }
        }
        self.frame_times.clear();
        self.ui_times.clear();
    }

    /// Draws the whole window and applies what the user did.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let started = Instant::now();
        self.handle_dropped_files(ui);
        screens::top_bar_ui(self, ui);
        screens::messages_ui(self, ui);
        if self.state.doc.is_some() {
            screens::trials_panel_ui(self, ui);
        }
        egui::CentralPanel::default().show(ui, |ui| match self.state.screen {
            Screen::Session => screens::session::ui(self, ui),
            Screen::Reference => screens::reference::ui(self, ui),
            Screen::Tracking => screens::tracking::ui(self, ui),
            Screen::Review => screens::review::ui(self, ui),
            Screen::Curves => screens::curves::ui(self, ui),
        });
        screens::recovery_ui(self, ui);
        self.shortcuts(ui);
        self.apply_pending();
        if self.jobs.tracking.is_some() || self.frame_log.is_some() {
            self.ui_times.push(started.elapsed().as_secs_f32());
        }
    }

    fn handle_dropped_files(&mut self, ui: &egui::Ui) {
        let dropped: Vec<PathBuf> = ui.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        for path in dropped {
            let is_session = path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with(".json"));
            if is_session {
                self.push(AppCommand::OpenSession(path));
            } else {
                if self.state.doc.is_none() {
                    self.push(AppCommand::NewSession);
                }
                self.push(AppCommand::AddTrial(path));
            }
        }
    }

    fn shortcuts(&mut self, ui: &mut egui::Ui) {
        use egui::{Key, Modifiers};
        let typing = ui.ctx().egui_wants_keyboard_input();
        let trial = self.state.trial;
        let trial_count = self.state.session().map_or(0, |s| s.trials.len());
        let mut commands = Vec::new();
        ui.input_mut(|i| {
            if i.consume_key(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z) {
                commands.push(AppCommand::Redo);
            }
            if i.consume_key(Modifiers::COMMAND, Key::Z) {
                commands.push(AppCommand::Undo);
            }
            if i.consume_key(Modifiers::COMMAND, Key::S) {
                commands.push(AppCommand::SaveSession);
            }
            if i.consume_key(Modifiers::COMMAND | Modifiers::SHIFT, Key::T) {
                commands.push(AppCommand::StartTracking((0..trial_count).collect()));
            }
            if i.consume_key(Modifiers::COMMAND, Key::T) {
                if let Some(t) = trial {
                    commands.push(AppCommand::StartTracking(vec![t]));
                }
            }
            let tabs = [Key::Num1, Key::Num2, Key::Num3, Key::Num4, Key::Num5];
            for (key, screen) in tabs.into_iter().zip(Screen::ALL) {
                if i.consume_key(Modifiers::COMMAND, key)
                    && (screen == Screen::Session || trial.is_some())
                {
                    commands.push(AppCommand::SetScreen(screen));
                }
            }
        });
        if typing {
            self.pending.extend(commands);
            return;
        }
        let count = self.frame_count().unwrap_or(0);
        if count > 0 && self.state.screen != Screen::Session {
            let frame = self.state.frame;
            let target = ui.input(|i| {
                let step = if i.modifiers.shift { 10 } else { 1 };
                if i.key_pressed(Key::ArrowRight) {
                    Some((frame + step).min(count - 1))
                } else if i.key_pressed(Key::ArrowLeft) {
                    Some(frame.saturating_sub(step))
                } else if i.key_pressed(Key::Home) {
                    Some(0)
                } else if i.key_pressed(Key::End) {
                    Some(count - 1)
                } else {
                    None
                }
            });
            if let Some(t) = target {
                commands.push(AppCommand::SetFrame(t));
            }
        }
        self.pending.extend(commands);
    }
}

/// The mask as a texture: foreground in [`MASK_RGB`] at [`MASK_ALPHA`], background clear.
fn mask_view(ctx: &egui::Context, key: MaskKey, mask: Arc<image::GrayImage>) -> MaskView {
    let size = [mask.width() as usize, mask.height() as usize];
    let clear = egui::Color32::TRANSPARENT;
    let [r, g, b] = MASK_RGB;
    let fg = egui::Color32::from_rgba_unmultiplied(r, g, b, MASK_ALPHA);
    let pixels = mask
        .as_raw()
        .iter()
        .map(|&v| if v > 127 { fg } else { clear })
        .collect();
    let image = egui::ColorImage::new(size, pixels);
    let options = egui::TextureOptions {
        magnification: egui::TextureFilter::Nearest,
        minification: egui::TextureFilter::Linear,
        ..Default::default()
    };
    MaskView {
        foreground_fraction: jobs::foreground_fraction(&mask),
        texture: ctx.load_texture("sagitta-mask", image, options),
        key,
        mask,
    }
}

/// Colours of the hybrid overlay's texture, drawn translucent over the frame: the
/// underwear in the pelvis's colour, the sock in the foot's, other garments (the far sock)
/// white; the skeleton opaque yellow on top.
const HYBRID_UNDERWEAR_RGBA: [u8; 4] = with_alpha(overlay_rgb::PELVIS_RGB, 150);
const HYBRID_SOCK_RGBA: [u8; 4] = with_alpha(overlay_rgb::FOOT_RGB, 160);
const HYBRID_GARMENT_RGBA: [u8; 4] = with_alpha(overlay_rgb::JOINT_RGB, 70);
const HYBRID_SKELETON_RGBA: [u8; 4] = with_alpha(overlay_rgb::SKELETON_RGB, 255);

/// One of the engine's overlay colours (the exported video's) with an alpha.
const fn with_alpha([r, g, b]: [u8; 3], a: u8) -> [u8; 4] {
    [r, g, b, a]
}

/// The overlay's garments and skeleton as one texture (colours above).
fn hybrid_overlay_view(
    ctx: &egui::Context,
    key: HybridOverlayKey,
    result: Arc<sagitta_engine::hybrid::HybridFrameResult>,
) -> HybridOverlayView {
    let o = &result.overlay;
    let (w, h) = o.garments.dimensions();
    let size = [w as usize, h as usize];
    let rgba = |[r, g, b, a]: [u8; 4]| egui::Color32::from_rgba_unmultiplied(r, g, b, a);
    let on = |m: &Option<image::GrayImage>, i: usize| {
        m.as_ref()
            .is_some_and(|m| m.as_raw().get(i).is_some_and(|&v| v > 127))
    };
    let mut pixels: Vec<egui::Color32> = o
        .garments
        .as_raw()
        .iter()
        .enumerate()
        .map(|(i, &g)| {
            if on(&o.sock, i) {
                rgba(HYBRID_SOCK_RGBA)
            } else if on(&o.underwear, i) {
                rgba(HYBRID_UNDERWEAR_RGBA)
            } else if g > 127 {
                rgba(HYBRID_GARMENT_RGBA)
            } else {
                egui::Color32::TRANSPARENT
            }
        })
        .collect();
    for &[x, y] in &o.skeleton_px {
        if x < w && y < h {
            pixels[(y * w + x) as usize] = rgba(HYBRID_SKELETON_RGBA);
        }
    }
    let image = egui::ColorImage::new(size, pixels);
    let options = egui::TextureOptions {
        magnification: egui::TextureFilter::Nearest,
        minification: egui::TextureFilter::Linear,
        ..Default::default()
    };
    HybridOverlayView {
        texture: ctx.load_texture("sagitta-hybrid-overlay", image, options),
        key,
        result,
    }
}

impl eframe::App for SagittaApp {
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        SagittaApp::logic(self, ctx);
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        SagittaApp::ui(self, ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, PREFS_KEY, &self.prefs);
    }

    fn on_exit(&mut self, _gl: Option<&eframe::glow::Context>) {
        // Unsaved changes go to the side file, offered again at the next start.
        apply(self, AppCommand::Autosave);
    }
}
