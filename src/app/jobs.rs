//! Background jobs: named threads that report progress over a channel and can be cancelled.
//!
//! The worker never sees egui: it calls a waker closure (the app passes one that requests a
//! repaint) after each event it sends. Cancel is an atomic flag the engine's progress
//! callback checks; dropping the handle also stops the worker, since its next send fails.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use image::{GrayImage, RgbImage};

use sagitta_engine::edit::retrack_from;
use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::hybrid::HybridFrameResult;
use sagitta_engine::io::session::{Patch, Session, Trial};
use sagitta_engine::job::Progress;
use sagitta_engine::kinematics::Protocol;
use sagitta_engine::pipeline;
use sagitta_engine::segmentation::{background_from_source, MogModel};
use sagitta_engine::tracking::{
    track_trial, AngleValue, FrameTracking, TrackError, TrackerParams, TrackingRun,
};
use sagitta_engine::video;

use super::state::{Correction, SegmentationSettings, TrialResult};

/// Wakes the UI from a worker thread.
pub type Waker = Arc<dyn Fn() + Send + Sync>;

/// What a job sends back.
pub enum JobEvent<T> {
    /// Work done on one item (a trial).
    Progress {
        /// The item, e.g. the trial's name.
        item: String,
        /// Frames done and in all.
        progress: Progress,
    },
    /// One item finished.
    Item {
        /// The item.
        item: String,
        /// Its result or what stopped it.
        result: Result<T, String>,
    },
    /// The job ended (after its last item, or cancelled).
    Finished,
}

/// Progress of the item a job is on, with its rate.
#[derive(Clone, Debug)]
pub struct ItemProgress {
    /// The item.
    pub item: String,
    /// Frames done and in all.
    pub progress: Progress,
    /// When the item started.
    pub started: Instant,
}

impl ItemProgress {
    /// Frames per second so far.
    pub fn frames_per_s(&self) -> f64 {
        let s = self.started.elapsed().as_secs_f64();
        if s > 0.0 {
            self.progress.done as f64 / s
        } else {
            0.0
        }
    }

    /// Estimated time left, when the rate and the total are known.
    pub fn time_left(&self) -> Option<Duration> {
        let total = self.progress.total?;
        let rate = self.frames_per_s();
        (rate > 0.0).then(|| {
            Duration::from_secs_f64(total.saturating_sub(self.progress.done) as f64 / rate)
        })
    }
}

/// A running job.
pub struct JobHandle<T> {
    /// The job's name (also its thread's).
    pub name: String,
    rx: Receiver<JobEvent<T>>,
    cancel: Arc<AtomicBool>,
    /// The item being worked on.
    pub current: Option<ItemProgress>,
    /// Items still to come, in order.
    pub queued: Vec<String>,
}

impl<T: Send + 'static> JobHandle<T> {
    /// Starts `work` on a thread named `name`. `work` gets a sender that wakes the UI.
    ///
    /// # Errors
    /// The thread could not be spawned.
    pub fn spawn(
        name: &str,
        items: Vec<String>,
        waker: Waker,
        work: impl FnOnce(JobSender<T>) + Send + 'static,
    ) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let sender = JobSender {
            tx,
            waker,
            cancel: Arc::clone(&cancel),
        };
        std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || work(sender))?;
        Ok(Self {
            name: name.to_owned(),
            rx,
            cancel,
            current: None,
            queued: items,
        })
    }

    /// Asks the job to stop; it ends at its next progress report.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// True once cancel was asked.
    pub fn is_cancelling(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Events received since the last call, in order. Progress updates `current` here.
    pub fn poll(&mut self) -> Vec<JobEvent<T>> {
        let mut out = Vec::new();
        while let Ok(event) = self.rx.try_recv() {
            if let JobEvent::Progress { item, progress } = &event {
                match &mut self.current {
                    Some(c) if &c.item == item => c.progress = *progress,
                    _ => {
                        self.queued.retain(|q| q != item);
                        self.current = Some(ItemProgress {
                            item: item.clone(),
                            progress: *progress,
                            started: Instant::now(),
                        });
                    }
                }
            }
            out.push(event);
        }
        out
    }
}

/// The worker's end of a job.
pub struct JobSender<T> {
    tx: Sender<JobEvent<T>>,
    waker: Waker,
    cancel: Arc<AtomicBool>,
}

impl<T> JobSender<T> {
    /// Sends an event and wakes the UI; `Break` when the UI is gone or cancel was asked.
    pub fn send(&self, event: JobEvent<T>) -> ControlFlow<()> {
        let sent = self.tx.send(event).is_ok();
        (self.waker)();
        if sent && !self.cancel.load(Ordering::Relaxed) {
            ControlFlow::Continue(())
        } else {
            ControlFlow::Break(())
        }
    }

    /// A progress callback for the engine reporting on `item`.
    pub fn progress_fn<'a>(
        &'a self,
        item: &'a str,
    ) -> impl FnMut(Progress) -> ControlFlow<()> + 'a {
        move |progress| {
            self.send(JobEvent::Progress {
                item: item.to_owned(),
                progress,
            })
        }
    }

    /// True once cancel was asked.
    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// Tracks one trial of `session` as `sagitta run` does, keeping the whole run (segment poses
/// included) for review.
///
/// # Errors
/// What stops the trial, as one line naming it.
pub fn track_one(
    session: &Session,
    trial: &Trial,
    params: &TrackerParams,
    on_progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<TrialResult, String> {
    let mut source = pipeline::open_trial_video(session, trial).map_err(|e| e.to_string())?;
    let frames =
        pipeline::frames_to_process(trial, source.info().frame_count).map_err(|e| e.to_string())?;
    // As `sagitta run` tracks it: suggested patches fitted to the reference frame's
    // silhouette, the trial's segmentation settings.
    let (setup, tracked_params, patches_suggested) = if trial.protocol == Protocol::Hybrid {
        let (setup, _) = pipeline::tracking_setup(trial, &frames);
        (setup, params.clone(), false)
    } else {
        pipeline::prepared_setup(source.as_mut(), trial, &frames, params)
    };
    if trial.protocol == Protocol::Hybrid {
        let run =
            pipeline::measure_trial(source.as_mut(), session, trial, frames, params, on_progress)
                .map_err(|e| e.to_string())?;
        let frames = run
            .angles
            .iter()
            .map(|a| FrameTracking {
                frame: a.frame,
                time_s: a.time_s,
                angles: trial
                    .protocol
                    .angles()
                    .iter()
                    .zip(&a.angles_deg)
                    .map(|(&angle, &value_deg)| AngleValue { angle, value_deg })
                    .collect(),
                quality: a.quality,
                patches: Vec::new(),
                segments: Vec::new(),
            })
            .collect();
        return Ok(TrialResult {
            setup,
            run: TrackingRun {
                protocol: trial.protocol,
                frames,
                report: run.report,
            },
            patches_suggested: false,
            hybrid: run.hybrid,
        });
    }
    let run =
        track_trial(source.as_mut(), &setup, &tracked_params, on_progress).map_err(
            |e| match e {
                TrackError::Cancelled => format!("trial {:?}: cancelled", trial.name),
                e => format!("trial {:?}: {e}", trial.name),
            },
        )?;
    Ok(TrialResult {
        setup,
        run,
        patches_suggested,
        hybrid: Vec::new(),
    })
}

/// Re-tracks a result from `frame` with `corrections`.
///
/// # Errors
/// What stops it, as one line naming the trial.
pub fn retrack_one(
    session: &Session,
    trial: &Trial,
    result: &TrialResult,
    frame: usize,
    corrections: &[Correction],
    params: &TrackerParams,
    on_progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<TrialResult, String> {
    let mut source = pipeline::open_trial_video(session, trial).map_err(|e| e.to_string())?;
    let corrections: Vec<_> = corrections.iter().map(|c| (c.patch, c.pose)).collect();
    let run = retrack_from(
        source.as_mut(),
        &result.setup,
        &result.run,
        frame,
        &corrections,
        params,
        on_progress,
    )
    .map_err(|e| format!("trial {:?}: {e}", trial.name))?;
    Ok(TrialResult {
        run,
        ..result.clone()
    })
}

/// What the tracking job works on: trial name and, for a re-track, the edit.
pub struct TrackingItem {
    /// The trial.
    pub trial: Trial,
    /// Re-track from this result, frame and corrections instead of tracking afresh.
    pub retrack: Option<(Arc<TrialResult>, usize, Vec<Correction>)>,
}

/// Starts the tracking job on `items`, one after the other.
///
/// # Errors
/// The thread could not be spawned.
pub fn spawn_tracking(
    session: Session,
    items: Vec<TrackingItem>,
    waker: Waker,
) -> std::io::Result<JobHandle<TrialResult>> {
    let names = items.iter().map(|i| i.trial.name.clone()).collect();
    JobHandle::spawn("sagitta-tracking", names, waker, move |tx| {
        // The engine's per-patch parallelism runs in a pool one core smaller than the
        // machine, so the window keeps a core to draw on.
        let threads =
            std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1).max(1));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("sagitta-tracking-{i}"))
            .build();
        match pool {
            Ok(pool) => pool.install(|| run_items(&session, items, &tx)),
            Err(_) => run_items(&session, items, &tx),
        }
    })
}

fn run_items(session: &Session, items: Vec<TrackingItem>, tx: &JobSender<TrialResult>) {
    {
        let defaults = TrackerParams::default();
        for item in items {
            if tx.cancelled() {
                break;
            }
            // The trial's segmentation and tracking settings, for a re-track too.
            let params = pipeline::trial_tracker_params(&item.trial, &defaults);
            let name = item.trial.name.clone();
            let result = {
                let mut progress = tx.progress_fn(&name);
                match &item.retrack {
                    None => track_one(session, &item.trial, &params, &mut progress),
                    Some((result, frame, corrections)) => retrack_one(
                        session,
                        &item.trial,
                        result,
                        *frame,
                        corrections,
                        &params,
                        &mut progress,
                    ),
                }
            };
            if tx.send(JobEvent::Item { item: name, result }).is_break() && !tx.cancelled() {
                return;
            }
        }
        let _ = tx.send(JobEvent::Finished);
    }
}

/// What the suggest job sends: the patches it placed on a trial, with the trial as it was
/// asked for (an answer to landmarks since moved is stale), and whether they were checked
/// against the clip.
#[derive(Clone, Debug)]
pub struct SuggestedPatches {
    /// The trial as asked for.
    pub trial: Trial,
    /// The patches, as the session stores them.
    pub patches: Vec<Patch>,
    /// Why they are placed from the landmarks alone (the video could not be read), if so.
    pub unchecked: Option<String>,
}

/// Starts the suggestion of `trial`'s patches as `sagitta run` places them when a trial has
/// none ([`pipeline::prepared_setup`]): beside each axis from the landmarks, fitted to the
/// reference frame's silhouette against the clip's background, then slid along or dropped
/// where they do not move with their segment in the frames either side; not the backups it
/// adds beside them ([`sagitta_engine::tracking::PatchSpec::backup`]), which tracking adds
/// again beside the patches the operator keeps. When the video cannot be read, the
/// landmark-only suggestion comes back with the reason.
///
/// # Errors
/// The thread could not be spawned.
pub fn spawn_suggest(
    session: Session,
    trial: Trial,
    waker: Waker,
) -> std::io::Result<JobHandle<SuggestedPatches>> {
    JobHandle::spawn(
        "sagitta-suggest",
        vec![trial.name.clone()],
        waker,
        move |tx| {
            let item = trial.name.clone();
            let result = suggest(&session, trial);
            let _ = tx.send(JobEvent::Item {
                item,
                result: Ok(result),
            });
            let _ = tx.send(JobEvent::Finished);
        },
    )
}

/// The patches `sagitta run` would place on `trial`.
fn suggest(session: &Session, trial: Trial) -> SuggestedPatches {
    let mut bare = trial.clone();
    bare.patches.clear();
    let defaults = TrackerParams::default();
    let placed = pipeline::open_trial_video(session, &bare)
        .map_err(|e| e.to_string())
        .and_then(|mut source| {
            let frames = pipeline::frames_to_process(&bare, source.info().frame_count)
                .map_err(|e| e.to_string())?;
            Ok(pipeline::prepared_setup(source.as_mut(), &bare, &frames, &defaults).0)
        });
    let (setup, unchecked) = match placed {
        Ok(setup) => (setup, None),
        Err(e) => {
            let frames = bare.reference_frame..=bare.reference_frame;
            (pipeline::tracking_setup(&bare, &frames).0, Some(e))
        }
    };
    SuggestedPatches {
        trial,
        patches: setup
            .patches
            .into_iter()
            // The backups are the tracker's to add again beside whatever the operator keeps.
            .filter(|p| !p.backup)
            .map(|p| Patch {
                segment: p.segment,
                role: p.role,
                center: p.center,
                size: p.size_px,
                angle_deg: p.angle_deg,
                extra: Default::default(),
            })
            .collect(),
        unchecked,
    }
}

/// Frames sampled over the clip for the mask preview's background, as `sagitta run` samples
/// them for the suggested patches.
pub const MASK_BACKGROUND_SAMPLES: usize = 25;
/// Frames the mask preview's model runs over before the frame shown, so that the learning
/// rate acts as it would over a clip.
pub const MASK_WARMUP_FRAMES: usize = 15;

/// What a mask preview is of: the video, the frame and the three settings.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskKey {
    /// The trial's video.
    pub video: PathBuf,
    /// Its frame rate (image folders).
    pub fps: Option<f64>,
    /// The frame segmented.
    pub frame: usize,
    /// K, α and T.
    pub settings: SegmentationSettings,
}

/// What the mask preview job sends: the clip's background first (kept for the next
/// preview of the same video), then the mask.
pub enum MaskOutput {
    /// The temporal median of frames sampled over the clip.
    Background(PathBuf, Arc<RgbImage>),
    /// The foreground mask of the key's frame (255 foreground, 0 background).
    Mask(MaskKey, Arc<GrayImage>),
}

/// Starts the mask preview of `key`: the background (the temporal median of
/// [`MASK_BACKGROUND_SAMPLES`] frames over the clip, or `background` when given), a Mixture
/// of Gaussians seeded with it and run over the [`MASK_WARMUP_FRAMES`] frames before
/// `key.frame`, and that frame's mask with the clean-up, as the tracker segments the
/// reference frame.
///
/// # Errors
/// The thread could not be spawned.
pub fn spawn_mask_preview(
    key: MaskKey,
    background: Option<Arc<RgbImage>>,
    waker: Waker,
) -> std::io::Result<JobHandle<MaskOutput>> {
    JobHandle::spawn("sagitta-mask", vec!["mask".into()], waker, move |tx| {
        let result = mask_preview(&key, background, &tx);
        if let Some(result) = result {
            let _ = tx.send(JobEvent::Item {
                item: "mask".into(),
                result: result.map(|mask| MaskOutput::Mask(key, Arc::new(mask))),
            });
        }
        let _ = tx.send(JobEvent::Finished);
    })
}

/// The mask, or why not; `None` when cancelled.
fn mask_preview(
    key: &MaskKey,
    background: Option<Arc<RgbImage>>,
    tx: &JobSender<MaskOutput>,
) -> Option<Result<GrayImage, String>> {
    let run = || -> Result<Option<GrayImage>, String> {
        let mut source = video::open(&key.video, key.fps).map_err(|e| e.to_string())?;
        let count = source.info().frame_count;
        if key.frame >= count {
            return Err(format!(
                "frame {} is past the video's {count} frames",
                key.frame
            ));
        }
        let background = match background {
            Some(b) => b,
            None => {
                let b =
                    background_from_source(source.as_mut(), 0..=count - 1, MASK_BACKGROUND_SAMPLES)
                        .map_err(|e| e.to_string())?;
                let b = Arc::new(b);
                let sent = tx.send(JobEvent::Item {
                    item: "background".into(),
                    result: Ok(MaskOutput::Background(key.video.clone(), Arc::clone(&b))),
                });
                if sent.is_break() {
                    return Ok(None);
                }
                b
            }
        };
        let mut model = MogModel::from_background_rgb(&background, key.settings.params())
            .map_err(|e| e.to_string())?;
        let first = key.frame.saturating_sub(MASK_WARMUP_FRAMES);
        let mut mask = GrayImage::new(1, 1);
        for f in first..=key.frame {
            if tx.cancelled() {
                return Ok(None);
            }
            let frame = source.frame(f).map_err(|e| e.to_string())?;
            model
                .apply_rgb(&frame.rgb, &mut mask)
                .map_err(|e| e.to_string())?;
        }
        Ok(Some(mask))
    };
    run().transpose()
}

/// What the hybrid background is of: a video and the frames it is sampled over (a trial's
/// processed frames), so that it is the one the run measured against.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridBackgroundKey {
    /// The trial's video.
    pub video: PathBuf,
    /// The frames processed, both ends included.
    pub frames: [usize; 2],
}

/// What a hybrid overlay is of: the trial as measured (the fields the measurement reads),
/// the frame, and the sock the run followed there.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridOverlayKey {
    /// The video and the frames the background is sampled over.
    pub background: HybridBackgroundKey,
    /// The trial (video, fps, direction, frame range).
    pub trial: Trial,
    /// The session's M1 and M2.
    pub anthropometrics: Option<sagitta_engine::io::session::Anthropometrics>,
    /// The session's calibration (millimetres per pixel).
    pub calibration: Option<sagitta_engine::io::session::Calibration>,
    /// The frame measured.
    pub frame: usize,
    /// The centroid of the sock the run used in this frame, if it measured one.
    pub sock_hint: Option<ImagePoint>,
}

/// What the hybrid overlay job sends: the trial's background first (kept for the next frame
/// of the same video), then the frame's overlay.
pub enum HybridOverlayOutput {
    /// The temporal median of frames sampled over the trial.
    Background(HybridBackgroundKey, Arc<RgbImage>),
    /// The frame's measurement and overlay.
    Overlay(Box<HybridOverlayKey>, Arc<HybridFrameResult>),
}

/// Starts the hybrid overlay of `key`: the frame measured again as the run measured it
/// ([`pipeline::hybrid_frame_overlay`]), against `background` when given (else the trial's
/// background is computed and sent first), with the garments, skeleton, circles and
/// intersections kept.
///
/// # Errors
/// The thread could not be spawned.
pub fn spawn_hybrid_overlay(
    session: Session,
    key: HybridOverlayKey,
    background: Option<Arc<RgbImage>>,
    waker: Waker,
) -> std::io::Result<JobHandle<HybridOverlayOutput>> {
    JobHandle::spawn(
        "sagitta-hybrid-overlay",
        vec!["overlay".into()],
        waker,
        move |tx| {
            let result = hybrid_overlay(&session, &key, background, &tx);
            if let Some(result) = result {
                let _ = tx.send(JobEvent::Item {
                    item: "overlay".into(),
                    result: result
                        .map(|r| HybridOverlayOutput::Overlay(Box::new(key), Arc::new(r))),
                });
            }
            let _ = tx.send(JobEvent::Finished);
        },
    )
}

/// The overlay, or why not; `None` when cancelled.
fn hybrid_overlay(
    session: &Session,
    key: &HybridOverlayKey,
    background: Option<Arc<RgbImage>>,
    tx: &JobSender<HybridOverlayOutput>,
) -> Option<Result<HybridFrameResult, String>> {
    let run = || -> Result<Option<HybridFrameResult>, String> {
        let mut source =
            video::open(&key.background.video, key.trial.fps).map_err(|e| e.to_string())?;
        let background = match background {
            Some(b) => b,
            None => {
                let [first, last] = key.background.frames;
                let b = pipeline::hybrid_background(source.as_mut(), &key.trial, first..=last)
                    .map_err(|e| e.to_string())?;
                let b = Arc::new(b);
                let sent = tx.send(JobEvent::Item {
                    item: "background".into(),
                    result: Ok(HybridOverlayOutput::Background(
                        key.background.clone(),
                        Arc::clone(&b),
                    )),
                });
                if sent.is_break() {
                    return Ok(None);
                }
                b
            }
        };
        if tx.cancelled() {
            return Ok(None);
        }
        let overlay = pipeline::hybrid_frame_overlay(
            source.as_mut(),
            session,
            &key.trial,
            key.frame,
            Some(background),
            key.sock_hint,
        )
        .map_err(|e| e.to_string())?;
        Ok(Some(overlay.result))
    };
    run().transpose()
}

/// The share of foreground pixels of a mask, in [0, 1].
pub fn foreground_fraction(mask: &GrayImage) -> f64 {
    let n = mask.as_raw().len();
    if n == 0 {
        return 0.0;
    }
    mask.as_raw().iter().filter(|&&v| v > 127).count() as f64 / n as f64
}

/// The named jobs the application may run; one of each at a time.
#[derive(Default)]
pub struct Jobs {
    /// Tracking or re-tracking.
    pub tracking: Option<JobHandle<TrialResult>>,
    /// The mask preview, with what it computes.
    pub mask: Option<(MaskKey, JobHandle<MaskOutput>)>,
    /// The hybrid overlay of the frame shown, with what it computes.
    pub hybrid_overlay: Option<(HybridOverlayKey, JobHandle<HybridOverlayOutput>)>,
    /// Patches being suggested.
    pub suggest: Option<JobHandle<SuggestedPatches>>,
}
