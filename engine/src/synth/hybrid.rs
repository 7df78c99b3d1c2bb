//! A rendered `hybrid` walk ([`crate::hybrid::render`]) written out as a trial: numbered PNG
//! frames, the true angles as a reference CSV, and a session with the subject's M1 and M2
//! and a scale calibration, so `sagitta run` and the GUI can open it.

use std::path::Path;

use crate::compare::events::Side;
use crate::geometry::WalkingDirection;
use crate::hybrid::render::{
    render_poses, walk_poses, walk_poses_from_curves, FigureDims, GaitCurves, RenderedWalk, Scene,
};
use crate::io::session::{
    Anthropometrics, Calibration, Events, Extra, Reference, Session, Subject, Sync, Trial,
};
use crate::kinematics::Protocol;
use crate::video::FrameSource as _;

/// What to render.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridTrialParams {
    /// The scene (size, direction, clutter, noise, far leg, arm …).
    pub scene: Scene,
    /// The figure's sizes, pixels.
    pub dims: FigureDims,
    /// Millimetres per pixel in the walking plane: M1 and M2 are the figure's thigh and
    /// knee-to-cuff lengths at this scale.
    pub mm_per_px: f64,
    /// The leg in focus.
    pub side: Side,
    /// Frames rendered.
    pub frames: usize,
    /// Frames per gait cycle (at 60 frames/s).
    pub frames_per_cycle: f64,
    /// The flexed posture of crouch gait.
    pub crouch: bool,
    /// The Schwartz 2008 free-speed means instead of the made-up smooth curves.
    pub normative: bool,
    /// Each frame compressed as JPEG at this quality (1–100) before it is written, as a
    /// camera or a video codec leaves it (`None`: lossless).
    pub jpeg_quality: Option<u8>,
}

impl Default for HybridTrialParams {
    /// Two gait cycles of a child at 3.5 mm per pixel, 480 × 360, plain wall, right leg.
    fn default() -> Self {
        Self {
            scene: Scene::default(),
            dims: FigureDims::default(),
            mm_per_px: 3.5,
            side: Side::Right,
            frames: 90,
            frames_per_cycle: 66.0,
            crouch: false,
            normative: true,
            jpeg_quality: None,
        }
    }
}

/// Frame rate of the rendered walk.
pub const HYBRID_FPS: f64 = 60.0;

/// Renders the walk of `params` ([`render_poses`]).
///
/// # Errors
/// The embedded normative data do not parse (a build defect).
pub fn render_hybrid_walk(params: &HybridTrialParams) -> Result<RenderedWalk, String> {
    let p = params;
    let poses = if p.normative {
        let curves = GaitCurves::schwartz_free().map_err(|e| e.to_string())?;
        walk_poses_from_curves(&p.scene, p.frames, p.frames_per_cycle, p.crouch, &curves)
    } else {
        walk_poses(&p.scene, p.frames, p.frames_per_cycle, p.crouch)
    };
    Ok(render_poses(&p.scene, &p.dims, poses))
}

/// Writes the walk of `params` into `dir`: `frames/0000.png` …, `truth.csv` (`time_s` and
/// the hybrid protocol's angle columns), and returns the session (not saved: the caller
/// names it) with the subject's M1 and M2, a `scale` calibration and one trial `name` whose
/// reference is the truth and whose events are the heel strikes (phase 0 of each cycle).
///
/// # Errors
/// A file that cannot be written, with its path.
pub fn write_hybrid_trial(
    dir: &Path,
    name: &str,
    params: &HybridTrialParams,
) -> Result<Session, String> {
    let mut walk = render_hybrid_walk(params)?;
    let frames_dir = dir.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| format!("{e}: {}", frames_dir.display()))?;
    for k in 0..walk.poses.len() {
        let frame = walk.source.frame(k).map_err(|e| e.to_string())?;
        let path = frames_dir.join(format!("{k:04}.png"));
        let saved = match params.jpeg_quality {
            Some(q) => super::jpeg_round_trip((*frame.rgb).clone(), q).save(&path),
            None => frame.rgb.save(&path),
        };
        saved.map_err(|e| format!("{e}: {}", path.display()))?;
    }
    let mut csv = String::from("time_s");
    for a in Protocol::Hybrid.angles() {
        csv.push(',');
        csv.push_str(a.column());
    }
    csv.push('\n');
    for (k, pose) in walk.poses.iter().enumerate() {
        let l = pose.near;
        csv.push_str(&format!(
            "{:.6},{:.4},{:.4},{:.4}\n",
            k as f64 / HYBRID_FPS,
            l.hip_flexion_deg,
            l.knee_flexion_deg,
            l.ankle_dorsiflexion_deg
        ));
    }
    let truth = dir.join("truth.csv");
    std::fs::write(&truth, csv).map_err(|e| format!("{e}: {}", truth.display()))?;
    let heel_strikes = (0..)
        .map(|c| (f64::from(c) * params.frames_per_cycle).round() as usize)
        .take_while(|&f| f < params.frames)
        .collect();
    let mut session = Session::new(dir);
    session.subject = Some(Subject {
        id: Some("SYNTH-HYBRID".into()),
        notes: Some(
            "Synthetic walker with known angles, in white high-cut underwear and white ankle socks"
                .into(),
        ),
        ..Subject::default()
    });
    session.anthropometrics_mm = Some(Anthropometrics {
        m1_hip_to_condyle: Some(round_mm(params.dims.thigh_px * params.mm_per_px)),
        m2_condyle_to_sock: Some(round_mm(
            params.dims.sock_cuff_from_knee_px * params.mm_per_px,
        )),
        ..Anthropometrics::default()
    });
    session.calibration = Some(Calibration {
        kind: "scale".into(),
        mm_per_px: Some(params.mm_per_px),
        ..Calibration::default()
    });
    session.trials = vec![Trial {
        name: name.into(),
        video: "frames".into(),
        fps: Some(HYBRID_FPS),
        protocol: Protocol::Hybrid,
        side: params.side,
        direction: params.scene.direction,
        reference_frame: 0,
        frame_range: None,
        landmarks: Default::default(),
        patches: Vec::new(),
        events: Some(Events {
            heel_strike: heel_strikes,
            toe_off: Vec::new(),
            extra: Extra::default(),
        }),
        reference: Some(Reference {
            kind: "csv".into(),
            path: "truth.csv".into(),
            sync: Some(Sync {
                mb_time_at_frame0_s: 0.0,
                extra: Extra::default(),
            }),
            ..Reference::default()
        }),
        extra: Extra::default(),
    }];
    Ok(session)
}

/// Millimetres to 0.1 mm, as a tape measure gives them.
fn round_mm(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

/// The figure's sizes for a frame `width_px` wide (the default figure is for 480 px).
pub fn dims_for_width(width_px: u32) -> FigureDims {
    FigureDims::default().scaled(f64::from(width_px) / 480.0)
}

/// A scene of `width_px` × `height_px` going `direction`, its ground line as far from the
/// bottom as the default scene's, scaled.
pub fn scene_for_size(width_px: u32, height_px: u32, direction: WalkingDirection) -> Scene {
    let base = Scene::default();
    let factor = f64::from(width_px) / f64::from(base.width);
    Scene {
        width: width_px,
        height: height_px,
        direction,
        ground_y_px: f64::from(height_px) - (f64::from(base.height) - base.ground_y_px) * factor,
        ..base
    }
}
