//! Renders a synthetic walking trial with known angles: a folder of PNG frames, a session
//! file with the operator's landmarks and patches, and the true angles as the session's
//! reference CSV.
//!
//! ```text
//! cargo run -p sagitta_engine --example synth_trial -- OUT_DIR [--protocol knee]
//!     [--c3d FILE] [--side right] [--direction left-to-right] [--mm-per-px 2.2, lower-limb 3.0]
//!     [--size 640x480] [--noise 3] [--drift 0.15] [--jpeg 80] [--clutter] [--arm]
//!     [--crouch 25] [--child] [--frames 90] [--seed 1] [--jpeg-files] [--skin 224,172,140]
//! ```
//! Then `sagitta run OUT_DIR/synth.sagitta.json --out RESULTS` tracks it and
//! `OUT_DIR/truth.csv` holds the true angles, and `OUT_DIR/landmarks_truth.csv` where every
//! landmark truly is in every frame (`frame,landmark,x,y`, image pixels; markerless protocols),
//! to read one segment's error apart from the angles'.
//!
//! `--protocol hybrid` renders a walker in white underwear and ankle socks instead
//! (`sagitta_engine::synth::hybrid`), with the subject's M1 and M2 and a scale calibration
//! (default 3.5 mm per pixel, 480x360) in the session; it takes `--direction`, `--side`,
//! `--mm-per-px`, `--size`, `--noise`, `--drift`, `--jpeg`, `--clutter`, `--arm`, `--crouch`,
//! `--frames`, `--seed`, `--skin` (the skin's RGB, default a medium-dark 122,82,60) and
//! `--realistic` (the clinic-like scene: clutter, arm, noise, blur, JPEG-like blocks, drifting
//! light).
//!
//! For the other protocols `--realistic` is `--clutter --arm` with at least `--noise 3`,
//! `--drift 0.15` and `--jpeg 70`. With the arm in front of the segments in the reference
//! frame, the operator's patches are slid along the axes clear of it, and the pelvis gets a
//! patch on either side of it.

use std::path::PathBuf;
use std::process::ExitCode;

use sagitta_engine::compare::events::Side;
use sagitta_engine::geometry::WalkingDirection;
use sagitta_engine::io::session::{Calibration, Extra, Reference, Session, Subject, Sync};
use sagitta_engine::kinematics::Protocol;
use sagitta_engine::synth::hybrid::{
    dims_for_width, scene_for_size, write_hybrid_trial, HybridTrialParams,
};
use sagitta_engine::synth::{gait, render_trial, BodyDims, Crouch, SceneParams};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    const USAGE: &str = "usage: synth_trial OUT_DIR [--protocol P] [--c3d FILE] [--side S] \
        [--direction D] [--mm-per-px X] [--size WxH] [--realistic] [--noise SIGMA] [--drift F] \
        [--jpeg Q] [--clutter] [--arm] [--child] [--jpeg-files] [--crouch DEG] [--frames N] \
        [--seed N] [--skin R,G,B]";
    let mut args = std::env::args().skip(1);
    let out = args.next().ok_or(USAGE)?;
    // `synth_trial --help` once rendered a trial into a folder named `--help`.
    if out.starts_with('-') {
        return Err(USAGE.into());
    }
    let out = PathBuf::from(out);
    let mut scene = SceneParams::default();
    let mut c3d: Option<PathBuf> = None;
    let mut crouch = 0.0;
    let mut frames = 90usize;
    let mut child = false;
    let mut jpeg_files = false;
    let mut skin: Option<[u8; 3]> = None;
    let mut mm_per_px: Option<f64> = None;
    let mut size: Option<(u32, u32)> = None;
    let mut realistic = false;
    let fps = 60.0;
    let rest: Vec<String> = args.collect();
    let mut i = 0;
    let value = |i: &mut usize| -> Result<String, String> {
        *i += 1;
        rest.get(*i)
            .cloned()
            .ok_or_else(|| format!("{} needs a value", rest[*i - 1]))
    };
    while i < rest.len() {
        match rest[i].as_str() {
            "--protocol" => {
                let v = value(&mut i)?;
                scene.protocol = Protocol::parse(&v).ok_or(format!("unknown protocol {v}"))?;
            }
            "--c3d" => c3d = Some(PathBuf::from(value(&mut i)?)),
            "--side" => {
                scene.side = match value(&mut i)?.as_str() {
                    "left" => Side::Left,
                    _ => Side::Right,
                }
            }
            "--direction" => {
                scene.direction = match value(&mut i)?.as_str() {
                    "right-to-left" => WalkingDirection::RightToLeft,
                    _ => WalkingDirection::LeftToRight,
                }
            }
            "--mm-per-px" => {
                let v = value(&mut i)?.parse().map_err(|e| format!("{e}"))?;
                scene.mm_per_px = v;
                mm_per_px = Some(v);
            }
            "--size" => {
                let v = value(&mut i)?;
                let (w, h) = v.split_once('x').ok_or("--size WxH")?;
                scene.width_px = w.parse().map_err(|e| format!("{e}"))?;
                scene.height_px = h.parse().map_err(|e| format!("{e}"))?;
                size = Some((scene.width_px, scene.height_px));
            }
            "--realistic" => realistic = true,
            "--noise" => scene.noise_sigma = value(&mut i)?.parse().map_err(|e| format!("{e}"))?,
            "--drift" => {
                scene.lighting_drift = value(&mut i)?.parse().map_err(|e| format!("{e}"))?
            }
            "--jpeg" => {
                scene.jpeg_quality = Some(value(&mut i)?.parse().map_err(|e| format!("{e}"))?)
            }
            "--clutter" => scene.clutter = true,
            "--arm" => scene.arm = true,
            "--child" => child = true,
            "--jpeg-files" => jpeg_files = true,
            "--crouch" => crouch = value(&mut i)?.parse().map_err(|e| format!("{e}"))?,
            "--frames" => frames = value(&mut i)?.parse().map_err(|e| format!("{e}"))?,
            "--seed" => scene.seed = value(&mut i)?.parse().map_err(|e| format!("{e}"))?,
            "--skin" => {
                let v = value(&mut i)?;
                let c: Vec<u8> = v
                    .split(',')
                    .map(|x| x.trim().parse().map_err(|e| format!("--skin R,G,B: {e}")))
                    .collect::<Result<_, _>>()?;
                skin = Some(<[u8; 3]>::try_from(c).map_err(|_| "--skin R,G,B")?);
            }
            other => return Err(format!("unknown option {other}")),
        }
        i += 1;
    }
    if realistic && scene.protocol != Protocol::Hybrid {
        // The clinic-like scene: clutter, the near arm, sensor noise, drifting light and
        // compression (each raised to at least these levels).
        scene.clutter = true;
        scene.arm = true;
        scene.noise_sigma = scene.noise_sigma.max(3.0);
        if scene.lighting_drift == 0.0 {
            scene.lighting_drift = 0.15;
        }
        scene.jpeg_quality.get_or_insert(70);
    }
    if scene.protocol == Protocol::LowerLimb && mm_per_px.is_none() {
        // The whole leg and the pelvis in view: at the knee's 2.2 mm/px in 480 rows the top
        // of the pelvis is cut off.
        scene.mm_per_px = 3.0 * 480.0 / f64::from(scene.height_px);
    }
    if scene.protocol == Protocol::Hybrid {
        if c3d.is_some() || child || jpeg_files {
            return Err(
                "--c3d, --child and --jpeg-files are not for --protocol hybrid (its \
                 walker is a child of about 1.3 m already)"
                    .into(),
            );
        }
        let (w, h) = size.unwrap_or((480, 360));
        let mut hybrid_scene = scene_for_size(w, h, scene.direction);
        if realistic {
            hybrid_scene = sagitta_engine::hybrid::render::Scene {
                width: w,
                height: h,
                ground_y_px: hybrid_scene.ground_y_px,
                ..sagitta_engine::hybrid::render::Scene::realistic(scene.direction)
            };
        }
        hybrid_scene.cluttered |= scene.clutter;
        hybrid_scene.arm |= scene.arm;
        if scene.noise_sigma > 0.0 {
            hybrid_scene.noise_sigma = scene.noise_sigma;
        }
        if scene.lighting_drift > 0.0 {
            hybrid_scene.lighting_drift = scene.lighting_drift;
        }
        hybrid_scene.seed = scene.seed;
        if let Some(rgb) = skin {
            hybrid_scene.skin_rgb = rgb;
        }
        let params = HybridTrialParams {
            scene: hybrid_scene,
            dims: dims_for_width(w),
            mm_per_px: mm_per_px.unwrap_or(3.5 * 480.0 / f64::from(w)),
            side: scene.side,
            frames,
            crouch: crouch > 0.0,
            jpeg_quality: scene.jpeg_quality,
            ..HybridTrialParams::default()
        };
        let session = write_hybrid_trial(&out, "synth", &params)?;
        session
            .save(&out.join("synth.sagitta.json"))
            .map_err(|e| e.to_string())?;
        eprintln!(
            "{frames} hybrid frames of {w}x{h}, M1 {:?} mm, M2 {:?} mm at {:.3} mm/px -> {}",
            session
                .anthropometrics_mm
                .as_ref()
                .and_then(|a| a.m1_hip_to_condyle),
            session
                .anthropometrics_mm
                .as_ref()
                .and_then(|a| a.m2_condyle_to_sock),
            params.mm_per_px,
            out.display()
        );
        return Ok(());
    }
    if child {
        scene.dims = BodyDims::default().scaled(0.75);
    }
    let crouch = Crouch { knee_deg: crouch };
    let walk = match &c3d {
        Some(path) => gait::c3d_gait(path, scene.side, fps, 20, &scene.dims, crouch)?,
        None => gait::normative_gait(
            &scene.dims,
            fps,
            frames,
            1.1,
            1250.0 * scene.dims.thigh_mm / 420.0,
            crouch,
        )?,
    };
    let trial = render_trial(&walk, fps, &scene)?;
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| format!("{}: {e}", frames_dir.display()))?;
    for (k, f) in trial.frames.iter().enumerate() {
        let path = frames_dir.join(format!("{k:04}.{}", if jpeg_files { "jpg" } else { "png" }));
        f.save(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    std::fs::write(out.join("truth.csv"), trial.truth_csv()).map_err(|e| e.to_string())?;
    // Where every landmark truly is in every frame, for reading a segment's error on its own.
    let mut lm_csv = String::from("frame,landmark,x,y\n");
    for (k, frame) in trial.landmarks.iter().enumerate() {
        for (name, q) in frame {
            lm_csv.push_str(&format!("{k},{name},{:.4},{:.4}\n", q.x, q.y));
        }
    }
    std::fs::write(out.join("landmarks_truth.csv"), lm_csv).map_err(|e| e.to_string())?;
    let mut t = trial.trial("synth", "frames", true);
    t.reference = Some(Reference {
        kind: "csv".into(),
        path: "truth.csv".into(),
        sync: Some(Sync {
            mb_time_at_frame0_s: 0.0,
            extra: Extra::default(),
        }),
        ..Reference::default()
    });
    let mut session = Session::new(&out);
    session.subject = Some(Subject {
        id: Some("SYNTH01".into()),
        notes: Some("synthetic trial rendered by sagitta_engine::synth".into()),
        ..Subject::default()
    });
    session.calibration = Some(Calibration {
        kind: "scale".into(),
        mm_per_px: Some(scene.mm_per_px),
        ..Calibration::default()
    });
    session.trials = vec![t];
    session
        .save(&out.join("synth.sagitta.json"))
        .map_err(|e| e.to_string())?;
    eprintln!(
        "{} frames, range {:?}, reference frame {}, {} patches -> {}",
        trial.frames.len(),
        trial.frame_range,
        trial.reference_frame,
        trial.patches.len(),
        out.display()
    );
    Ok(())
}
