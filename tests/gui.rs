//! The desktop application driven through egui_kittest, without a renderer: a session built
//! here from a synthetic image folder (a textured thigh, fixed, over a textured shank turning
//! 2° per frame about the knee, so the knee angle of frame n is 2n degrees), landmarks
//! clicked on the frame view, tracking in the background job, curves, a patch corrected and
//! re-tracked, undo and redo, save, reload, autosave recovery and bad input.
#![cfg(feature = "gui")]

#[allow(dead_code, unused_imports)]
#[path = "../src/app/mod.rs"]
mod app;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egui::accesskit::Role;
use egui::{Event, Key, Modifiers, PointerButton, Pos2, Vec2};
use egui_kittest::kittest::Queryable as _;
use egui_kittest::Harness;
use image::{Rgb, RgbImage};
use sagitta_engine::geometry::{ImagePoint, WalkingDirection};
use sagitta_engine::io::session::{Session, Side, Trial};
use sagitta_engine::kinematics::{Angle, Protocol};

use app::commands::AppCommand;
use app::prefs::Prefs;
use app::state::{autosave_path, Screen};
use app::SagittaApp;

const FRAMES: usize = 12;
const KNEE_DEG_PER_FRAME: f64 = 2.0;
const HINGE: (f64, f64) = (100.0, 80.0);
const LANDMARKS: [(&str, f64, f64); 4] = [
    ("GT", 100.0, 12.0),
    ("LE", 100.0, 72.0),
    ("HF", 100.0, 88.0),
    ("LM", 100.0, 150.0),
];

/// A smooth random texture: Gaussian blobs from a fixed seed.
struct Texture(Vec<(f64, f64, f64, f64)>);

impl Texture {
    fn new(seed: u64, count: usize) -> Self {
        let mut s = seed;
        let mut unit = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        Self(
            (0..count)
                .map(|_| {
                    (
                        unit() * 220.0 - 10.0,
                        unit() * 190.0 - 10.0,
                        2.5 + unit() * 3.5,
                        (unit() - 0.5) * 180.0,
                    )
                })
                .collect(),
        )
    }

    fn at(&self, x: f64, y: f64) -> u8 {
        let mut v = 120.0;
        for &(bx, by, r, a) in &self.0 {
            let d2 = (x - bx).powi(2) + (y - by).powi(2);
            if d2 < 16.0 * r * r {
                v += a * (-d2 / (2.0 * r * r)).exp();
            }
        }
        v.clamp(0.0, 255.0) as u8
    }
}

/// Writes the clip: frame n has the shank turned by 2n degrees (clockwise on screen, the
/// ankle moving backwards for a walker going left to right: knee flexion).
fn write_clip(dir: &Path) {
    std::fs::create_dir_all(dir).expect("mkdir");
    let thigh = Texture::new(11, 900);
    let shank = Texture::new(23, 900);
    for n in 0..FRAMES {
        let (s, c) = (KNEE_DEG_PER_FRAME * n as f64).to_radians().sin_cos();
        RgbImage::from_fn(200, 170, |x, y| {
            let (x, y) = (f64::from(x), f64::from(y));
            let v = if y < HINGE.1 {
                thigh.at(x, y)
            } else {
                let (dx, dy) = (x - HINGE.0, y - HINGE.1);
                shank.at(HINGE.0 + c * dx + s * dy, HINGE.1 - s * dx + c * dy)
            };
            Rgb([v, v, v])
        })
        .save(dir.join(format!("f{n}.png")))
        .expect("png");
    }
}

/// A session with one knee trial on the clip, no landmarks yet.
fn write_session(dir: &Path) -> PathBuf {
    write_clip(&dir.join("clip"));
    let mut session = Session::new(dir);
    session.trials.push(Trial {
        name: "walk1".into(),
        video: "clip".into(),
        fps: Some(25.0),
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
    });
    let path = dir.join("test.sagitta.json");
    session.save(&path).expect("save session");
    path
}

fn new_app(prefs: Prefs) -> SagittaApp {
    SagittaApp::new(prefs, Arc::new(|| {}))
}

fn harness(app: SagittaApp) -> Harness<'static, SagittaApp> {
    Harness::builder()
        .with_size(Vec2::new(1280.0, 800.0))
        .with_max_steps(1000)
        .build_ui_state(
            |ui, app: &mut SagittaApp| {
                app.logic(ui.ctx());
                app.ui(ui);
            },
            app,
        )
}

/// Steps until `done` holds (background threads work meanwhile).
fn wait_for(h: &mut Harness<'_, SagittaApp>, what: &str, done: impl Fn(&SagittaApp) -> bool) {
    let start = Instant::now();
    while !done(h.state()) {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    h.step();
}

/// A file dropped on the window, as the windowing layer hands it over.
#[derive(Debug)]
struct DroppedPath(PathBuf);

impl egui::DroppedFile for DroppedPath {
    fn path(&self) -> &Path {
        &self.0
    }

    fn bytes(&self) -> Result<Vec<u8>, String> {
        std::fs::read(&self.0).map_err(|e| e.to_string())
    }
}

fn drop_file(h: &mut Harness<'_, SagittaApp>, path: &Path) {
    h.input_mut()
        .dropped_files
        .push(Arc::new(DroppedPath(path.to_path_buf())));
    h.step();
    h.step();
}

fn screen_of(h: &Harness<'_, SagittaApp>, p: ImagePoint) -> Pos2 {
    h.state()
        .view
        .last_transform
        .expect("a frame view was drawn")
        .screen(p)
}

fn click_at(h: &mut Harness<'_, SagittaApp>, pos: Pos2) {
    h.hover_at(pos);
    h.step();
    h.drag_at(pos);
    h.step();
    h.event(Event::PointerButton {
        pos,
        button: PointerButton::Primary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    h.step();
    h.step();
}

fn drag(h: &mut Harness<'_, SagittaApp>, from: Pos2, to: Pos2) {
    h.hover_at(from);
    h.step();
    h.drag_at(from);
    h.step();
    for k in 1..=6 {
        h.hover_at(from + (to - from) * (k as f32 / 6.0));
        h.step();
    }
    h.drop_at(to);
    h.step();
    h.step();
}

fn tab(h: &mut Harness<'_, SagittaApp>, label: &str) {
    h.get_by_label(label).click();
    h.step();
    h.step();
}

fn knee_deg(app: &SagittaApp, frame: usize) -> f64 {
    let r = app.state.selected_result().expect("tracked");
    r.frame(frame)
        .and_then(|f| {
            f.angles
                .iter()
                .find(|a| a.angle == Angle::KneeFlexion)?
                .value_deg
        })
        .expect("knee angle measured")
}

/// Opens the session by dropping it on the window, places the landmarks by clicking, and
/// accepts the suggested patches.
fn open_and_place(h: &mut Harness<'_, SagittaApp>, session: &Path) {
    drop_file(h, session);
    assert!(
        h.state().state.doc.is_some(),
        "{:?}",
        h.state().state.messages
    );
    tab(h, "Reference frame");
    assert_eq!(h.state().state.screen, Screen::Reference);
    wait_for(h, "the reference frame", |a| a.view.texture.is_some());
    // Guided order: each click places the next missing landmark.
    assert!(h
        .query_by_label("Click the greater trochanter (GT)")
        .is_some());
    for (_, x, y) in LANDMARKS {
        let pos = screen_of(h, ImagePoint::new(x, y));
        click_at(h, pos);
    }
    let trial = h.state().state.selected_trial().expect("trial").clone();
    for (name, x, y) in LANDMARKS {
        let p = trial
            .landmarks
            .get(name)
            .unwrap_or_else(|| panic!("{name} placed"));
        assert!(
            (p.x - x).abs() < 0.05 && (p.y - y).abs() < 0.05,
            "{name} at {p:?}, clicked at ({x}, {y})"
        );
    }
    h.get_by_label("Suggest patches").click();
    wait_for(h, "the suggested patches", |a| {
        a.jobs.suggest.is_none()
            && a.state
                .selected_trial()
                .is_some_and(|t| !t.patches.is_empty())
    });
    let trial = h.state().state.selected_trial().expect("trial");
    assert!(
        trial.patches.len() >= 2,
        "front and rear patches per segment: {:?}",
        trial.patches
    );
}

fn track(h: &mut Harness<'_, SagittaApp>) {
    tab(h, "Tracking");
    h.get_by_label("Track walk1").click();
    h.step();
    assert!(
        h.state().jobs.tracking.is_some(),
        "{:?}",
        h.state().state.messages
    );
    // A second start while the job runs is refused, not run twice.
    h.state_mut().push(AppCommand::StartTracking(vec![0]));
    h.step();
    let last = h.state().state.messages.last().expect("a message");
    assert!(last.text.contains("already running"), "{last:?}");
    wait_for(h, "the tracking job", |a| a.jobs.tracking.is_none());
    assert!(
        h.state().state.selected_result().is_some(),
        "{:?}",
        h.state().state.messages
    );
}

#[test]
fn landmarks_tracking_curves_correction_undo_save_reload() {
    let dir = tempfile::tempdir().expect("tempdir");
    let session_path = write_session(dir.path());
    let mut h = harness(new_app(Prefs::default()));
    h.step();
    open_and_place(&mut h, &session_path);

    // Dragging a landmark moves it; undo puts it back in one step.
    let le = ImagePoint::new(100.0, 72.0);
    let from = screen_of(&h, le);
    let scale = h.state().view.last_transform.expect("view").scale;
    drag(&mut h, from, from + Vec2::new(8.0 * scale, 0.0));
    let moved = h.state().state.selected_trial().expect("trial").landmarks["LE"];
    assert!((moved.x - 108.0).abs() < 0.3, "LE dragged to {moved:?}");
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    h.step();
    let back = h.state().state.selected_trial().expect("trial").landmarks["LE"];
    assert!((back.x - 100.0).abs() < 0.05, "undo put LE back: {back:?}");

    track(&mut h);
    for f in 0..FRAMES {
        let k = knee_deg(h.state(), f);
        let expected = KNEE_DEG_PER_FRAME * f as f64;
        assert!(
            (k - expected).abs() < 0.5,
            "frame {f}: knee {k}, expected {expected}"
        );
    }

    // Curves: the plotted data is the knee angle against time.
    tab(&mut h, "Curves");
    let result = h.state().state.selected_result().expect("result").clone();
    let curves = app::screens::curves::curves(&result, None);
    assert_eq!(curves.len(), 1);
    assert_eq!(curves[0].points.len(), FRAMES);
    let (t, v, f) = curves[0].points[10];
    assert_eq!(f, 10);
    assert!(
        (t - 0.4).abs() < 1e-9 && (v - 20.0).abs() < 0.5,
        "({t}, {v})"
    );

    // Review: step to frame 5 with the keyboard, drag the shank patch 6 px to the right.
    tab(&mut h, "Review");
    h.key_press(Key::End);
    h.step();
    assert_eq!(h.state().state.frame, FRAMES - 1);
    h.key_press(Key::Home);
    h.step();
    assert_eq!(h.state().state.frame, 0);
    for _ in 0..5 {
        h.key_press(Key::ArrowRight);
        h.step();
    }
    assert_eq!(h.state().state.frame, 5);
    wait_for(&mut h, "frame 5", |a| {
        a.view.texture.as_ref().is_some_and(|t| t.0 == 5)
    });
    let before = h.state().state.selected_result().expect("result").clone();
    let shank = before
        .frame(5)
        .expect("frame 5")
        .patches
        .iter()
        .rev()
        .find(|p| p.segment == sagitta_engine::kinematics::Segment::Shank)
        .copied()
        .expect("a shank patch");
    // Grabbed beside its centre, across it: a patch centred on the segment's axis is
    // otherwise grabbed by the axis line, which moves the whole segment.
    let across_px = f64::from(before.setup.patches[shank.patch].size_px[1]) / 2.0 - 1.5;
    let from = screen_of(&h, shank.pose.point_at(0.0, -across_px));
    let scale = h.state().view.last_transform.expect("view").scale;
    drag(&mut h, from, from + Vec2::new(6.0 * scale, 0.0));
    let pending = h.state().state.pending_corrections().to_vec();
    assert_eq!(pending.len(), 1, "one correction pending: {pending:?}");
    assert_eq!(pending[0].patch, shank.patch, "the patch dragged");
    assert!((pending[0].pose.center.x - (shank.pose.center.x + 6.0)).abs() < 0.3);
    h.get_by_label("Re-track from here").click();
    h.step();
    wait_for(&mut h, "the re-track", |a| a.jobs.tracking.is_none());
    let after = h.state().state.selected_result().expect("result").clone();
    assert_ne!(*after, *before, "the run changed");
    for f in 0..5 {
        assert_eq!(after.frame(f), before.frame(f), "frame {f} kept");
    }
    let moved = after.frame(5).expect("frame 5").patches[shank.patch]
        .pose
        .center;
    assert!(
        (moved.x - pending[0].pose.center.x).abs() < 1e-6,
        "frame 5 starts at the correction"
    );
    // The shank is rigid: the shifted patch still follows it, so the motion after the
    // corrected frame is measured right (2 degrees a frame), whatever offset the shift gave.
    let (k5, k11) = (knee_deg(h.state(), 5), knee_deg(h.state(), 11));
    assert!(
        (k11 - k5 - 12.0).abs() < 0.5,
        "frames 5 to 11 after the re-track: {k5} -> {k11}"
    );

    // Undo: the run before the re-track; redo: the re-tracked run.
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(
        **h.state().state.selected_result().expect("result"),
        *before
    );
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.step();
    assert_eq!(**h.state().state.selected_result().expect("result"), *after);

    // The clinical report of what was tracked (the "Export report…" button's command).
    let pdf = session_path.with_file_name("report.pdf");
    h.state_mut().push(AppCommand::ExportReport(pdf.clone()));
    h.step();
    let bytes = std::fs::read(&pdf).expect("the report was written");
    assert!(bytes.starts_with(b"%PDF"), "not a PDF");

    // Save (Ctrl+S) and reload in a fresh application.
    h.key_press_modifiers(Modifiers::COMMAND, Key::S);
    h.step();
    assert!(!h.state().state.doc.as_ref().expect("doc").dirty);
    let saved = Session::load(&session_path).expect("saved session loads");
    assert_eq!(saved.trials[0].landmarks.len(), 4);
    assert!(!saved.trials[0].patches.is_empty());
    assert!(!autosave_path(&session_path).exists());
    drop(h);
    let mut h = harness(new_app(Prefs::default()));
    h.step();
    drop_file(&mut h, &session_path);
    let reloaded = h.state().state.session().expect("session").clone();
    assert_eq!(reloaded.trials, saved.trials);
}

#[test]
fn autosave_is_offered_after_a_crash_and_recovered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let session_path = write_session(dir.path());
    let mut h = harness(new_app(Prefs::default()));
    h.step();
    drop_file(&mut h, &session_path);
    // Type a pseudonym into the subject's ID field.
    h.get_by_role_and_label(Role::TextInput, "ID or pseudonym")
        .click();
    h.step();
    h.get_by_role_and_label(Role::TextInput, "ID or pseudonym")
        .type_text("P-017");
    h.step();
    h.step();
    let id = h
        .state()
        .state
        .session()
        .and_then(|s| s.subject.clone())
        .and_then(|s| s.id);
    assert_eq!(id.as_deref(), Some("P-017"));
    // The 30 s timer, run now; then the application "crashes" (is dropped unsaved).
    h.state_mut().push(AppCommand::Autosave);
    h.step();
    let side = autosave_path(&session_path);
    assert!(side.exists(), "autosave written to {}", side.display());
    let recent = h.state().state.recent.clone();
    drop(h);
    assert_eq!(
        Session::load(&session_path).expect("session").subject,
        None,
        "the session file itself is untouched"
    );

    // Next start: the recovery question, from the recent sessions in the preferences.
    let mut h = harness(new_app(Prefs {
        recent,
        ..Prefs::default()
    }));
    h.step();
    assert!(h.state().state.recovery.is_some(), "recovery offered");
    h.get_by_label("Recover").click();
    h.step();
    h.step();
    let doc = h.state().state.doc.as_ref().expect("doc");
    assert!(doc.dirty, "recovered changes are unsaved");
    assert_eq!(
        doc.session.subject.as_ref().and_then(|s| s.id.as_deref()),
        Some("P-017")
    );
    let canonical = session_path.canonicalize().expect("canonical");
    assert_eq!(doc.path.as_deref(), Some(canonical.as_path()));
}

#[test]
fn a_broken_session_or_video_leaves_the_open_session_untouched() {
    let dir = tempfile::tempdir().expect("tempdir");
    let session_path = write_session(dir.path());
    let mut h = harness(new_app(Prefs::default()));
    h.step();
    drop_file(&mut h, &session_path);
    let before = h.state().state.session().expect("session").clone();
    let broken = dir.path().join("broken.sagitta.json");
    std::fs::write(
        &broken,
        "{ \"format\": \"sagitta-session\", \"version\": 1, \"trials\": [ {",
    )
    .expect("write");
    drop_file(&mut h, &broken);
    assert_eq!(h.state().state.session(), Some(&before));
    let last = h.state().state.messages.last().expect("a message");
    assert!(
        last.is_error && last.text.contains("Cannot open the session"),
        "{last:?}"
    );
    // A file that is not a video: refused with a message, no trial added.
    let not_video = dir.path().join("notes.mp4");
    std::fs::write(&not_video, "not a video").expect("write");
    drop_file(&mut h, &not_video);
    assert_eq!(h.state().state.session(), Some(&before));
    let last = h.state().state.messages.last().expect("a message");
    assert!(
        last.is_error && last.text.contains("Cannot add the trial"),
        "{last:?}"
    );
    // Tracking a trial without its landmarks is refused with the validation's reason.
    tab(&mut h, "Tracking");
    h.state_mut().push(AppCommand::StartTracking(vec![0]));
    h.step();
    let last = h.state().state.messages.last().expect("a message");
    assert!(
        last.is_error && last.text.contains("Cannot track"),
        "no landmarks yet: {last:?}"
    );
}

#[test]
fn curves_against_the_gait_cycle_run_from_heel_strike_to_heel_strike() {
    use sagitta_engine::tracking::{
        AngleValue, FrameTracking, TrackingReport, TrackingRun, TrialSetup,
    };
    // Knee angle = frame number; heel strikes at 10 and 30: cycle 1 spans frames 10..=30.
    let frames = (0..40)
        .map(|f| FrameTracking {
            frame: f,
            time_s: f as f64 / 25.0,
            angles: vec![AngleValue {
                angle: Angle::KneeFlexion,
                value_deg: Some(f as f64),
            }],
            quality: 1.0,
            patches: Vec::new(),
            segments: Vec::new(),
        })
        .collect();
    let result = app::state::TrialResult {
        setup: TrialSetup {
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            reference_frame: 0,
            frame_range: (0, 39),
            landmarks: Default::default(),
            patches: Vec::new(),
        },
        run: TrackingRun {
            protocol: Protocol::Knee,
            frames,
            report: TrackingReport::default(),
        },
        patches_suggested: false,
        hybrid: Vec::new(),
    };
    let curves = app::screens::curves::curves(&result, Some(&[10, 30]));
    assert_eq!(curves.len(), 1);
    let points = &curves[0].points;
    assert_eq!(points.len(), 21);
    assert_eq!(points[0], (0.0, 10.0, 10));
    assert_eq!(points[10], (50.0, 20.0, 20));
    assert_eq!(points[20], (100.0, 30.0, 30));
    // Against time: every frame, x in seconds.
    let by_time = app::screens::curves::curves(&result, None);
    assert_eq!(by_time[0].points.len(), 40);
    assert_eq!(by_time[0].points[25], (1.0, 25.0, 25));
}

#[test]
fn the_demo_is_tracked_and_compared_with_its_reference_on_the_curves_screen() {
    let mut h = harness(new_app(Prefs::default()));
    h.state_mut().push(AppCommand::OpenDemo);
    h.step();
    assert!(
        h.state().state.session().is_some(),
        "{:?}",
        h.state().state.messages
    );
    tab(&mut h, "Tracking");
    h.get_by_label("Track demo_walk").click();
    h.step();
    wait_for(&mut h, "the demo's tracking job", |a| {
        a.jobs.tracking.is_none()
    });
    tab(&mut h, "Curves");
    h.step();
    let (_, comparison) = h.state().view.comparison.clone().expect("a comparison");
    let comparison = comparison.expect("the reference compares");
    assert_eq!(comparison.metrics.angles.len(), 3);
    for (angle, m) in &comparison.metrics.angles {
        eprintln!(
            "demo in the GUI, {angle}: delta {:.3}°, rmsd {:.3}°, n {}",
            m.delta_deg, m.rmsd_deg, m.n
        );
        assert!(
            m.rmsd_deg <= 1.0 && m.delta_deg <= 1.0 && m.n >= 55,
            "{angle}: {m:?}"
        );
    }
    assert!(h.get_by_label("RMSD (°)").rect().width() > 0.0);

    // Events marked by hand on the review screen, and undone.
    tab(&mut h, "Review");
    for f in [65, 131] {
        h.state_mut().push(AppCommand::SetFrame(f));
        h.step();
        h.get_by_label("Heel strike here").click();
        h.step();
        h.step();
    }
    h.state_mut().push(AppCommand::SetFrame(108));
    h.step();
    h.get_by_label("Toe off here").click();
    h.step();
    h.step();
    let events = |h: &Harness<'_, SagittaApp>| {
        h.state().state.session().expect("session").trials[0]
            .events
            .clone()
            .expect("events")
    };
    assert_eq!(events(&h).heel_strike, vec![65, 131]);
    assert_eq!(events(&h).toe_off, vec![108]);
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    h.step();
    assert!(events(&h).toe_off.is_empty(), "undo takes the toe off back");
    assert_eq!(events(&h).heel_strike, vec![65, 131]);
}

#[test]
fn two_trials_give_the_session_table_with_their_variability() {
    // The demo's trial twice, with the same heel strikes: a known answer of zero variability.
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo/demo.sagitta.json");
    let mut session = Session::load(&demo).expect("demo session");
    let base = demo.parent().expect("demo folder").to_path_buf();
    let mut trial = session.trials[0].clone();
    trial.video = base.join(&trial.video);
    if let Some(r) = trial.reference.as_mut() {
        r.path = base.join(&r.path);
    }
    trial.events = Some(sagitta_engine::io::session::Events {
        heel_strike: vec![65, 131],
        toe_off: vec![108],
        ..Default::default()
    });
    let mut second = trial.clone();
    second.name = "demo_walk_again".into();
    session.trials = vec![trial, second];
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("two.sagitta.json");
    session.save(&path).expect("save");

    let mut h = harness(new_app(Prefs::default()));
    h.state_mut().push(AppCommand::OpenSession(path));
    h.step();
    h.state_mut().push(AppCommand::StartTracking(vec![0, 1]));
    h.step();
    wait_for(&mut h, "both tracking jobs", |a| {
        a.jobs.tracking.is_none() && a.state.results.len() == 2
    });
    tab(&mut h, "Curves");
    h.step();
    let (_, rows) = h
        .state()
        .view
        .session_comparisons
        .clone()
        .expect("the session table");
    assert_eq!(rows.len(), 2);
    for (name, row) in &rows {
        let c = row.comparison.as_ref().expect("compared");
        let knee = &c.metrics.angles["knee_flexion_deg"];
        assert!(knee.rmsd_deg < 1.0, "{name}: {knee:?}");
        assert!(row.curves.is_some(), "{name}: events given");
    }
    // Identical trials: no intra-subject variability.
    assert!(h.get_by_label("RMSD_V / Δ_V max").rect().width() > 0.0);
    assert!(h.get_all_by_label("0.00 / 0.00").count() >= 3);
}

/// The shank's axis ends on `frame`, image pixels: HF and LM carried by its pose there.
fn shank_axis(app: &SagittaApp, frame: usize) -> app::screens::review::ShownAxis {
    let result = app.state.selected_result().expect("tracked");
    let corrections = app.state.pending_corrections().to_vec();
    app::screens::review::shown_axes(result, frame, &corrections)
        .into_iter()
        .find(|a| a.segment == sagitta_engine::kinematics::Segment::Shank)
        .expect("the shank's axis")
}

/// The knee angle the review screen shows on `frame`: corrected when corrections wait.
fn shown_knee_deg(app: &SagittaApp, frame: usize) -> f64 {
    let result = app.state.selected_result().expect("tracked");
    let corrections = app.state.pending_corrections().to_vec();
    let segments = app::screens::review::shown_segments(result, frame, &corrections);
    sagitta_engine::tracking::tracker::angles_from_segments(&result.setup, &segments)[0]
        .value_deg
        .expect("knee measured")
}

#[test]
fn dragging_a_segment_axis_corrects_its_pose_re_tracks_from_it_and_undoes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let session_path = write_session(dir.path());
    let mut h = harness(new_app(Prefs::default()));
    h.step();
    open_and_place(&mut h, &session_path);
    track(&mut h);
    tab(&mut h, "Review");
    h.state_mut().push(AppCommand::SetFrame(5));
    h.step();
    wait_for(&mut h, "frame 5", |a| {
        a.view.texture.as_ref().is_some_and(|t| t.0 == 5)
    });
    let before = h.state().state.selected_result().expect("result").clone();
    let knee5 = knee_deg(h.state(), 5);
    assert!((shown_knee_deg(h.state(), 5) - knee5).abs() < 1e-9);
    let scale = h.state().view.last_transform.expect("view").scale;

    // The thigh's axis line, a quarter of the way down (clear of its patches), dragged 5 px
    // to the right: the thigh moves without turning, so the knee angle stays.
    let thigh = {
        let result = h.state().state.selected_result().expect("tracked");
        app::screens::review::shown_axes(result, 5, &[])
            .into_iter()
            .find(|a| a.segment == sagitta_engine::kinematics::Segment::Thigh)
            .expect("the thigh's axis")
    };
    let quarter = ImagePoint::new(
        thigh.from.x + 0.25 * (thigh.to.x - thigh.from.x),
        thigh.from.y + 0.25 * (thigh.to.y - thigh.from.y),
    );
    let from = screen_of(&h, quarter);
    drag(&mut h, from, from + Vec2::new(5.0 * scale, 0.0));
    let pending = h.state().state.pending_corrections().to_vec();
    assert!(!pending.is_empty(), "the thigh's patches corrected");
    let moved = {
        let result = h.state().state.selected_result().expect("tracked");
        app::screens::review::shown_axes(result, 5, &pending)
            .into_iter()
            .find(|a| a.segment == sagitta_engine::kinematics::Segment::Thigh)
            .expect("the thigh's axis")
    };
    assert!(
        (moved.from.x - thigh.from.x - 5.0).abs() < 0.05
            && (moved.from.y - thigh.from.y).abs() < 0.05,
        "translated by (5, 0): {:?} -> {:?}",
        thigh.from,
        moved.from
    );
    assert!((shown_knee_deg(h.state(), 5) - knee5).abs() < 1e-6);
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert!(h.state().state.pending_corrections().is_empty(), "undone");

    // The shank's distal end (LM) dragged 10 px backwards, square to the axis: the shank turns
    // about HF by atan(10 / length), which is that much more knee flexion.
    let axis = shank_axis(h.state(), 5);
    let (dx, dy) = (axis.to.x - axis.from.x, axis.to.y - axis.from.y);
    let length = dx.hypot(dy);
    let mut normal = (-dy / length, dx / length);
    if normal.0 > 0.0 {
        normal = (-normal.0, -normal.1);
    }
    let target = ImagePoint::new(axis.to.x + 10.0 * normal.0, axis.to.y + 10.0 * normal.1);
    let (from, to) = (screen_of(&h, axis.to), screen_of(&h, target));
    drag(&mut h, from, to);
    let expected_deg = (10.0 / length).atan().to_degrees();
    let corrected = shown_knee_deg(h.state(), 5);
    assert!(
        (corrected - knee5 - expected_deg).abs() < 0.1,
        "knee {knee5:.2}° -> {corrected:.2}°, expected +{expected_deg:.2}°"
    );
    let turned = shank_axis(h.state(), 5);
    assert!(
        ((turned.from.x - axis.from.x).hypot(turned.from.y - axis.from.y)) < 0.05,
        "the other end (HF) stays"
    );
    // LM turns towards the pointer (the axis keeps its length).
    let towards = |p: ImagePoint| (p.y - axis.from.y).atan2(p.x - axis.from.x).to_degrees();
    assert!(
        (towards(turned.to) - towards(target)).abs() < 0.05,
        "LM follows the pointer: {:?}, dragged to {target:?}",
        turned.to
    );
    assert!(h
        .query_by_label(&format!("corrected {corrected:.1}°"))
        .is_some());

    // Re-track from the corrected pose: frame 5 reads the corrected angle, earlier frames
    // are kept, and later frames follow the shank's motion (2° a frame) from there.
    h.get_by_label("Re-track from here").click();
    h.step();
    wait_for(&mut h, "the re-track", |a| a.jobs.tracking.is_none());
    assert!(
        (knee_deg(h.state(), 5) - corrected).abs() < 0.05,
        "frame 5 after the re-track: {}",
        knee_deg(h.state(), 5)
    );
    let after = h.state().state.selected_result().expect("result").clone();
    for f in 0..5 {
        assert_eq!(after.frame(f), before.frame(f), "frame {f} kept");
    }
    let k11 = knee_deg(h.state(), 11);
    assert!(
        (k11 - corrected - 12.0).abs() < 0.5,
        "frames 5 to 11: {corrected} -> {k11}"
    );

    // Undo twice: the re-track, then the drag.
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(
        **h.state().state.selected_result().expect("result"),
        *before
    );
    assert!(!h.state().state.pending_corrections().is_empty());
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert!(h.state().state.pending_corrections().is_empty());
    assert!((shown_knee_deg(h.state(), 5) - knee5).abs() < 1e-9);
    let back = shank_axis(h.state(), 5);
    assert!((back.to.x - axis.to.x).abs() < 1e-9 && (back.to.y - axis.to.y).abs() < 1e-9);
}

#[test]
fn the_segmentation_mask_of_the_demo_covers_the_walker_and_follows_its_settings() {
    use app::commands::TrialEdit;
    use app::state::SegmentationSettings;
    let mut h = harness(new_app(Prefs::default()));
    h.state_mut().push(AppCommand::OpenDemo);
    h.step();
    tab(&mut h, "Reference frame");
    wait_for(&mut h, "the reference frame", |a| a.view.texture.is_some());
    h.get_by_label("Show the segmentation mask").click();
    h.step();
    assert!(h.state().view.show_mask);
    wait_for(&mut h, "the mask preview", |a| {
        a.view.mask.is_some() && a.jobs.mask.is_none()
    });
    let trial = h.state().state.selected_trial().expect("trial").clone();
    // The walker's region from the landmarks: from the top of the frame (the trunk) to a
    // little below the lowest landmark, and sideways by 0.75 of the leg's length (pelvis to
    // toe) either side, for the far leg's step.
    let xs = trial.landmarks.values().map(|p| p.x);
    let ys = trial.landmarks.values().map(|p| p.y);
    let (x0, x1) = (
        xs.clone().fold(f64::MAX, f64::min),
        xs.fold(f64::MIN, f64::max),
    );
    let (y0, y1) = (
        ys.clone().fold(f64::MAX, f64::min),
        ys.fold(f64::MIN, f64::max),
    );
    let leg = y1 - y0;
    let in_region =
        |x: f64, y: f64| x >= x0 - 0.75 * leg && x <= x1 + 0.75 * leg && y <= y1 + 0.1 * leg;
    // Points along every segment axis of the protocol (the near leg and pelvis): on the
    // subject, so on the foreground.
    let on_axes: Vec<(u32, u32)> = trial
        .protocol
        .axes()
        .iter()
        .filter_map(|a| Some((trial.landmarks.get(a.from)?, trial.landmarks.get(a.to)?)))
        .flat_map(|(p, q)| {
            (1..20).map(move |k| {
                let s = f64::from(k) / 20.0;
                (
                    (p.x + s * (q.x - p.x)).round() as u32,
                    (p.y + s * (q.y - p.y)).round() as u32,
                )
            })
        })
        .collect();
    let check = |h: &Harness<'_, SagittaApp>, what: &str| {
        let m = h.state().view.mask.as_ref().expect("a mask");
        assert_eq!(
            m.key.frame, trial.reference_frame,
            "{what}: the frame shown"
        );
        if let Some(p) = std::env::var_os("TMP_MASK_DIR") {
            m.mask
                .save(Path::new(&p).join(format!("{what}.png")))
                .expect("save");
        }
        let (mut inside, mut all) = (0usize, 0usize);
        for (x, y, v) in m.mask.enumerate_pixels() {
            let fg = v.0[0] > 127;
            all += usize::from(fg);
            inside += usize::from(fg && in_region(f64::from(x), f64::from(y)));
        }
        let inside_share = inside as f64 / all.max(1) as f64;
        let axes_share = on_axes
            .iter()
            .filter(|&&(x, y)| m.mask.get_pixel(x, y).0[0] > 127)
            .count() as f64
            / on_axes.len() as f64;
        eprintln!(
            "{what}: foreground {:.2} % of the frame, {:.1} % of it in the walker's region; \
             {:.1} % of the points on the axes are foreground",
            100.0 * m.foreground_fraction,
            100.0 * inside_share,
            100.0 * axes_share
        );
        assert!(
            m.foreground_fraction > 0.01 && m.foreground_fraction < 0.3,
            "{what}: a plausible foreground share, {}",
            m.foreground_fraction
        );
        assert!(inside_share > 0.95, "{what}: the mask is on the walker");
        (m.foreground_fraction, axes_share)
    };
    let (_, on_axes_share) = check(&h, "defaults");
    assert!(on_axes_share > 0.9, "the walker's axes are on the mask");
    // K, then T changed (the sliders push this command): the preview is computed again with
    // them, and the trial keeps them for `sagitta run`.
    let set = |h: &mut Harness<'_, SagittaApp>, settings: SegmentationSettings| {
        h.state_mut().push(AppCommand::EditTrial {
            trial: 0,
            edit: TrialEdit::Segmentation(Some(settings)),
        });
        h.step();
        wait_for(h, "the new mask", |a| {
            a.jobs.mask.is_none()
                && a.view
                    .mask
                    .as_ref()
                    .is_some_and(|m| m.key.settings == settings)
        });
        // The slider let go: the next change is an undo step of its own.
        h.state_mut().push(AppCommand::SealUndo);
        h.step();
    };
    let k5 = SegmentationSettings {
        components: 5,
        ..SegmentationSettings::of_trial(&trial)
    };
    set(&mut h, k5);
    let (k5_fraction, on_axes_share) = check(&h, "K 5");
    assert!(
        on_axes_share > 0.9,
        "K 5: the walker's axes are on the mask"
    );
    // A larger T counts more of each pixel's Gaussians as background, so the walker's pixels
    // learnt over the warm-up frames drop out of the foreground: the mask can only shrink.
    set(
        &mut h,
        SegmentationSettings {
            background_ratio: 0.9,
            ..k5
        },
    );
    let (t9_fraction, _) = check(&h, "K 5, T 0.9");
    assert!(
        t9_fraction < k5_fraction,
        "T 0.9 gives {t9_fraction}, T 0.7 {k5_fraction}"
    );
    let saved = &h.state().state.session().expect("session").trials[0];
    let params =
        sagitta_engine::pipeline::trial_mog_params(saved, &SegmentationSettings::base_params());
    assert_eq!(params.components, 5);
    assert!((params.background_ratio - 0.9).abs() < 1e-6);
    assert!(h.query_by_label_contains("Foreground:").is_some());
    // Undo: T back, then K; no extension field is left in the trial.
    let settings = |h: &Harness<'_, SagittaApp>| {
        SegmentationSettings::of_trial(&h.state().state.session().expect("session").trials[0])
    };
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(settings(&h), k5);
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    assert_eq!(settings(&h), SegmentationSettings::of_trial(&trial));
    let trial = &h.state().state.session().expect("session").trials[0];
    assert!(!trial
        .extra
        .contains_key(sagitta_engine::pipeline::SEGMENTATION_FIELD));
}

/// A hybrid session rendered by the engine: a walker in white underwear and ankle socks
/// over one gait cycle, with the subject's M1 and M2 and a scale calibration.
fn write_hybrid_session(dir: &Path) -> (PathBuf, Session) {
    use sagitta_engine::synth::hybrid::{write_hybrid_trial, HybridTrialParams};
    let params = HybridTrialParams {
        frames: 30,
        frames_per_cycle: 30.0,
        ..HybridTrialParams::default()
    };
    let session = write_hybrid_trial(dir, "hybrid1", &params).expect("rendered");
    let path = dir.join("hybrid.sagitta.json");
    session.save(&path).expect("save session");
    (path, session)
}

#[test]
fn a_hybrid_trial_is_reviewed_with_its_axes_and_the_garments_and_skeleton_overlay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (path, session) = write_hybrid_session(dir.path());
    let mut h = harness(new_app(Prefs::default()));
    h.state_mut().push(AppCommand::OpenSession(path));
    h.step();
    assert!(
        h.state().state.doc.is_some(),
        "{:?}",
        h.state().state.messages
    );
    tab(&mut h, "Tracking");
    h.get_by_label("Track hybrid1").click();
    h.step();
    wait_for(&mut h, "the hybrid run", |a| a.jobs.tracking.is_none());
    let result = h
        .state()
        .state
        .selected_result()
        .unwrap_or_else(|| panic!("tracked: {:?}", h.state().state.messages))
        .clone();
    assert_eq!(result.hybrid.len(), 30, "every frame's measurement is kept");
    // A frame the run measured fully: its four axes are stored, drawn without any job.
    let frame = result
        .hybrid
        .iter()
        .find(|f| f.frame >= 5 && f.measurement.axes.len() == 4)
        .expect("a fully measured frame")
        .frame;
    tab(&mut h, "Review");
    h.state_mut().push(AppCommand::SetFrame(frame));
    h.step();
    wait_for(&mut h, "the frame", |a| {
        a.view.texture.as_ref().is_some_and(|t| t.0 == frame)
    });
    let stored = result
        .hybrid_frame(frame)
        .expect("stored")
        .measurement
        .clone();
    assert!(stored.hip.is_some() && stored.ankle.is_some());
    assert!(h.query_by_label("underwear blobs").is_some());
    assert!(
        h.state().jobs.hybrid_overlay.is_none(),
        "no job until asked"
    );
    // The overlay on: the frame is measured again in the background.
    h.get_by_label("Garments and skeleton").click();
    h.step();
    assert!(h.state().view.show_hybrid_overlay);
    wait_for(&mut h, "the hybrid overlay", |a| {
        a.shown_hybrid_overlay().is_some() && a.jobs.hybrid_overlay.is_none()
    });
    let shown = h.state().shown_hybrid_overlay().expect("overlay");
    assert_eq!(shown.key.frame, frame);
    assert_eq!(shown.key.sock_hint, stored.sock_centroid, "the run's sock");
    let overlay = shown.result.overlay.clone();
    let measured = shown.result.measurement.clone();
    let a = session.anthropometrics_mm.as_ref().expect("M1, M2");
    let mm_per_px = session
        .calibration
        .as_ref()
        .and_then(|c| c.mm_per_px)
        .expect("scale");
    let m1_px = a.m1_hip_to_condyle.expect("M1") / mm_per_px;
    let m2_px = a.m2_condyle_to_sock.expect("M2") / mm_per_px;
    assert_eq!(
        overlay.circles.len(),
        2,
        "M1 about the hip, M2 about the ankle"
    );
    let hip = measured.hip.expect("hip");
    let ankle = measured.ankle.expect("ankle");
    for c in &overlay.circles {
        let (expected, centre) =
            if (c.center.x - hip.x).abs() < 1e-3 && (c.center.y - hip.y).abs() < 1e-3 {
                (m1_px, hip)
            } else {
                (m2_px, ankle)
            };
        assert!(
            (c.radius_px - expected).abs() < 1e-9,
            "{c:?}: radius {expected}"
        );
        assert!((c.center.x - centre.x).abs() < 1e-3 && (c.center.y - centre.y).abs() < 1e-3);
    }
    assert!(!overlay.skeleton_px.is_empty() && !overlay.intersections.is_empty());
    assert!(overlay.sock.is_some() && overlay.underwear.is_some());
    assert_eq!(
        measured.axes, stored.axes,
        "the overlay shows what the run measured"
    );
    assert!(h.query_by_label_contains("skeleton px").is_some());
    // The next frame: its overlay follows, on the background kept from the first.
    let background = h
        .state()
        .view
        .hybrid_background
        .as_ref()
        .map(|(k, b)| (k.clone(), Arc::clone(b)))
        .expect("background kept");
    h.state_mut().push(AppCommand::SetFrame(frame + 1));
    h.step();
    wait_for(&mut h, "the next overlay", |a| {
        a.shown_hybrid_overlay()
            .is_some_and(|o| o.key.frame == frame + 1)
    });
    let kept = h.state().view.hybrid_background.as_ref().expect("kept");
    assert!(kept.0 == background.0 && Arc::ptr_eq(&kept.1, &background.1));
    // Off: nothing is drawn or computed.
    h.get_by_label("Garments and skeleton").click();
    h.step();
    h.state_mut().push(AppCommand::SetFrame(frame + 2));
    h.step();
    h.step();
    assert!(h.state().shown_hybrid_overlay().is_none());
    assert!(h.state().jobs.hybrid_overlay.is_none());
    // A frame the run could not measure (no sock found there) says so.
    let blank = frame + 3;
    let mut edited = (*result).clone();
    let k = edited
        .hybrid
        .iter()
        .position(|f| f.frame == blank)
        .expect("processed");
    edited.hybrid[k].measurement = Default::default();
    h.state_mut()
        .state
        .results
        .insert("hybrid1".into(), Arc::new(edited));
    h.state_mut().push(AppCommand::SetFrame(blank));
    h.step();
    h.step();
    assert!(h
        .query_by_label_contains("No measurement on this frame")
        .is_some());
    assert!(h.query_by_label("underwear blobs").is_none());
}

#[test]
fn suggested_patches_are_the_ones_tracking_places_and_come_back_in_one_undo_step() {
    use sagitta_engine::tracking::suggest_patches;
    let mut h = harness(new_app(Prefs::default()));
    h.state_mut().push(AppCommand::OpenDemo);
    h.step();
    tab(&mut h, "Reference frame");
    let operators = h.state().state.session().expect("demo").trials[0]
        .patches
        .clone();
    assert!(
        !operators.is_empty(),
        "the demo ships the operator's patches"
    );
    h.get_by_label("Suggest patches").scroll_to_me();
    h.step();
    h.get_by_label("Suggest patches").click();
    wait_for(&mut h, "the suggestion job", |a| a.jobs.suggest.is_some());
    wait_for(&mut h, "the suggested patches", |a| {
        a.jobs.suggest.is_none()
    });
    let session = h.state().state.session().expect("demo").clone();
    let trial = session.trials[0].clone();

    // What `sagitta run` tracks when the trial has no patches.
    let mut bare = trial.clone();
    bare.patches.clear();
    let mut source = sagitta_engine::pipeline::open_trial_video(&session, &bare).expect("video");
    let frames = sagitta_engine::pipeline::frames_to_process(&bare, source.info().frame_count)
        .expect("frames");
    let (setup, _, suggested) = sagitta_engine::pipeline::prepared_setup(
        source.as_mut(),
        &bare,
        &frames,
        &sagitta_engine::tracking::TrackerParams::default(),
    );
    assert!(suggested);
    // All but the backups the tracker adds beside them.
    let placed: Vec<_> = setup.patches.iter().filter(|p| !p.backup).collect();
    assert_eq!(trial.patches.len(), placed.len());
    for (shown, run) in trial.patches.iter().zip(placed) {
        assert_eq!((shown.segment, shown.role), (run.segment, run.role));
        assert_eq!(shown.center, run.center);
        assert_eq!(shown.size, run.size_px);
        assert_eq!(shown.angle_deg, run.angle_deg);
    }
    // Fitted to the silhouette: not where the landmarks alone put them.
    let landmark_only = suggest_patches(trial.protocol, trial.direction, &bare_landmarks(&trial));
    let moved = trial
        .patches
        .iter()
        .zip(&landmark_only)
        .filter(|(a, b)| a.center.to(b.center).length_px() > 0.5 || a.size != b.size_px)
        .count();
    eprintln!(
        "demo: {} patches suggested, {moved} moved from the landmark-only placement",
        trial.patches.len()
    );
    assert!(moved > 0, "the clip was read");
    assert!(h
        .state()
        .state
        .messages
        .iter()
        .any(|m| m.text.contains("checked against the frames")));

    // One undo step gives the operator's patches back.
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.step();
    h.step();
    assert_eq!(
        h.state().state.session().expect("demo").trials[0].patches,
        operators
    );

    // A landmark moved while the job runs: its answer is stale and dropped.
    h.get_by_label("Suggest patches").click();
    wait_for(&mut h, "the second suggestion job", |a| {
        a.jobs.suggest.is_some()
    });
    let (name, p) = {
        let t = &h.state().state.session().expect("demo").trials[0];
        let (k, v) = t.landmarks.first().expect("landmark");
        (k.clone(), *v)
    };
    h.state_mut().push(AppCommand::SetLandmark {
        trial: 0,
        name,
        at: Some(ImagePoint::new(p.x + 3.0, p.y)),
    });
    h.step();
    wait_for(&mut h, "the stale suggestion", |a| a.jobs.suggest.is_none());
    assert_eq!(
        h.state().state.session().expect("demo").trials[0].patches,
        operators
    );
}

fn bare_landmarks(trial: &Trial) -> std::collections::BTreeMap<String, ImagePoint> {
    trial
        .landmarks
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect()
}
