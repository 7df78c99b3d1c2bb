//! Known-answer tests of the hybrid pipeline on rendered walkers.

use super::render::{render_walk, FigureDims, Scene};
use super::*;
use crate::job::ignore_progress;

fn setup_for(dims: &FigureDims, direction: WalkingDirection) -> HybridSetup {
    let mm_per_px = 3.5;
    HybridSetup {
        direction,
        mm_per_px,
        m1_hip_to_condyle_mm: dims.thigh_px * mm_per_px,
        m2_condyle_to_sock_mm: dims.sock_cuff_from_knee_px * mm_per_px,
    }
}

/// RMSD after removing each curve's mean, |difference of means|, and coverage.
#[derive(Debug)]
struct Score {
    rmsd_deg: f64,
    delta_deg: f64,
    max_abs_deg: f64,
    coverage: f64,
}

fn score(measured: &[Option<f64>], truth: &[f64]) -> Score {
    let pairs: Vec<(f64, f64)> = measured
        .iter()
        .zip(truth)
        .filter_map(|(m, t)| m.map(|m| (m, *t)))
        .collect();
    let n = pairs.len() as f64;
    let mm = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mt = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let rmsd = (pairs
        .iter()
        .map(|p| ((p.0 - mm) - (p.1 - mt)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let max_abs = pairs.iter().map(|p| (p.0 - p.1).abs()).fold(0.0, f64::max);
    Score {
        rmsd_deg: rmsd,
        delta_deg: (mm - mt).abs(),
        max_abs_deg: max_abs,
        coverage: n / truth.len() as f64,
    }
}

/// Runs a case and checks coverage and each angle's RMSD against `max_rmsd_deg`
/// (hip, knee, ankle). The bounds are regression limits at what the pipeline achieves now,
/// not the 2-degree target, which only the single-leg case meets.
fn check_case(name: &str, scene: &Scene, crouch: bool, max_rmsd_deg: [f64; 3]) {
    let scores = run_case(name, scene, 40, crouch);
    for (s, max) in scores.iter().zip(max_rmsd_deg) {
        assert!(
            s.coverage >= 0.95 && s.rmsd_deg <= max,
            "{name}: {s:?} (max {max})"
        );
    }
}

fn run_case(name: &str, scene: &Scene, frames: usize, crouch: bool) -> [Score; 3] {
    let dims = FigureDims::default();
    let mut walk = render_walk(scene, &dims, frames, 40.0, crouch);
    let setup = setup_for(&dims, scene.direction);
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    let started = std::time::Instant::now();
    let run = measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        &setup,
        &HybridParams::default(),
        None,
        &mut ignore_progress,
    )
    .expect("trial runs");
    let fps = frames as f64 / started.elapsed().as_secs_f64();
    eprintln!(
        "{name:28} {fps:.0} frames/s at {}x{} (background subtraction included)",
        scene.width, scene.height
    );
    let truths: Vec<SegmentThetas> = walk.poses.iter().map(render::truth_thetas).collect();
    let mut out = Vec::new();
    for angle in [
        Angle::HipFlexion,
        Angle::KneeFlexion,
        Angle::AnkleDorsiflexion,
    ] {
        let measured: Vec<Option<f64>> = run
            .frames
            .iter()
            .map(|f| f.measurement.thetas.angle_deg(angle))
            .collect();
        let truth: Vec<f64> = truths
            .iter()
            .map(|t| t.angle_deg(angle).expect("truth"))
            .collect();
        let s = score(&measured, &truth);
        eprintln!(
            "{name:28} {:26} rmsd {:5.2} deg  delta {:5.2} deg  max|err| {:5.2} deg  coverage {:5.1} %",
            angle.column(),
            s.rmsd_deg,
            s.delta_deg,
            s.max_abs_deg,
            100.0 * s.coverage
        );
        out.push(s);
    }
    let split = run
        .frames
        .iter()
        .filter(|f| f.measurement.underwear_blobs >= 2)
        .count();
    let on_hull = run
        .frames
        .iter()
        .filter(|f| f.measurement.hip_estimated_on_hull)
        .count();
    eprintln!(
        "{name:28} sock visibility {:.2}, sock tracks {}, underwear split in {split} frames, hip on hull in {on_hull}",
        run.sock_visibility, run.sock_tracks
    );
    out.try_into().expect("three scores")
}

#[test]
fn single_leg_plain_background() {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    check_case("single leg, plain", &scene, false, [2.0, 2.0, 2.0]);
}

#[test]
fn other_leg_overlapping() {
    check_case(
        "both legs, plain",
        &Scene::default(),
        false,
        [2.0, 4.0, 6.5],
    );
}

#[test]
fn arm_occluding_the_underwear() {
    let scene = Scene {
        arm: true,
        ..Scene::default()
    };
    check_case("both legs + arm, plain", &scene, false, [2.5, 4.0, 6.5]);
}

#[test]
fn arm_occluding_the_underwear_single_leg() {
    let scene = Scene {
        arm: true,
        far_leg: false,
        ..Scene::default()
    };
    check_case("single leg + arm, plain", &scene, false, [2.5, 2.5, 2.0]);
}

#[test]
fn cluttered_noisy_right_to_left() {
    let scene = Scene {
        arm: true,
        cluttered: true,
        noise_sigma: 4.0,
        direction: WalkingDirection::RightToLeft,
        ..Scene::default()
    };
    check_case("arm, clutter, noise, RTL", &scene, false, [2.5, 4.0, 6.5]);
}

#[test]
fn crouch_gait() {
    let scene = Scene {
        arm: true,
        ..Scene::default()
    };
    check_case("crouch, both legs + arm", &scene, true, [4.0, 5.5, 4.5]);
}

#[test]
fn one_frame_gives_the_rendered_angles() {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    let dims = FigureDims::default();
    let pose = render::FigurePose {
        pelvis_theta_deg: 5.0,
        near: render::LegPose {
            hip_flexion_deg: 20.0,
            knee_flexion_deg: 35.0,
            ankle_dorsiflexion_deg: 5.0,
        },
        far: render::LegPose::default(),
        arm_swing_deg: 0.0,
        hip_x_px: 240.0,
    };
    let background = render::render_background(&scene);
    let rgb = render::render_frame(&scene, &dims, &pose, &background, 0);
    let fg = foreground_from_background(&rgb, &background, 30);
    let gray = crate::video::gray_from_rgb(&rgb);
    let setup = setup_for(&dims, scene.direction);
    let result =
        measure_hybrid_frame(&gray, &fg, &setup, &HybridParams::default(), None).expect("frame");
    let m = &result.measurement;
    // Within 3 degrees: the hip point sits a pixel or two off the joint (see the deltas).
    let close = |a: Option<f64>, b: f64| (a.expect("measured") - b).abs() <= 3.0;
    assert!(close(m.hip_flexion_deg, 20.0), "{m:?}");
    assert!(close(m.knee_flexion_deg, 35.0), "{m:?}");
    assert!(close(m.ankle_dorsiflexion_deg, 5.0), "{m:?}");
    assert!(close(m.thetas.pelvis_deg, 5.0), "{m:?}");
    assert!(m.quality > 0.5 && m.quality <= 1.0, "{}", m.quality);
    assert_eq!(m.axes.len(), 4);
    assert_eq!(result.overlay.circles.len(), 2);
    assert!(!result.overlay.skeleton_px.is_empty());
    assert!(result.overlay.underwear.is_some() && result.overlay.sock.is_some());
    // The garment threshold lies between skin and white.
    assert!((90..230).contains(&result.overlay.garment_threshold));
}

#[test]
fn nothing_in_the_frame_measures_nothing() {
    let gray = GrayImage::new(64, 48);
    let fg = GrayImage::new(64, 48);
    let setup = setup_for(&FigureDims::default(), WalkingDirection::LeftToRight);
    let r = measure_hybrid_frame(&gray, &fg, &setup, &HybridParams::default(), None)
        .expect("empty frame is not an error");
    assert_eq!(r.measurement.hip_flexion_deg, None);
    assert_eq!(r.measurement.knee_flexion_deg, None);
    assert_eq!(r.measurement.ankle_dorsiflexion_deg, None);
    assert_eq!(r.measurement.quality, 0.0);
}

#[test]
fn bad_inputs_are_errors() {
    let setup = setup_for(&FigureDims::default(), WalkingDirection::LeftToRight);
    let err = measure_hybrid_frame(
        &GrayImage::new(64, 48),
        &GrayImage::new(32, 48),
        &setup,
        &HybridParams::default(),
        None,
    );
    assert!(matches!(
        err,
        Err(HybridError::MaskSize { mask_width: 32, .. })
    ));
    let anthro = Anthropometrics {
        m1_hip_to_condyle: Some(380.0),
        m2_condyle_to_sock: None,
        m3_foot_length: None,
        extra: Default::default(),
    };
    let err = HybridSetup::from_anthropometrics(&anthro, 2.0, WalkingDirection::LeftToRight);
    assert!(matches!(
        err,
        Err(HybridError::MissingMeasurement {
            name: "m2_condyle_to_sock",
            ..
        })
    ));
    let anthro = Anthropometrics {
        m2_condyle_to_sock: Some(320.0),
        ..anthro
    };
    let ok = HybridSetup::from_anthropometrics(&anthro, 2.0, WalkingDirection::LeftToRight)
        .expect("setup");
    assert_eq!(ok.m1_px(), 190.0);
    assert!(matches!(
        HybridSetup::from_anthropometrics(&anthro, 0.0, WalkingDirection::LeftToRight),
        Err(HybridError::InvalidScale { .. })
    ));
}

#[test]
fn a_trial_can_be_cancelled() {
    let scene = Scene::default();
    let dims = FigureDims::default();
    let mut walk = render_walk(&scene, &dims, 4, 40.0, false);
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    let mut calls = 0;
    let result = measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        &setup_for(&dims, scene.direction),
        &HybridParams::default(),
        Some([0, 4]),
        &mut |_| {
            calls += 1;
            if calls == 2 {
                std::ops::ControlFlow::Break(())
            } else {
                std::ops::ControlFlow::Continue(())
            }
        },
    );
    assert!(matches!(result, Err(HybridError::Cancelled)));
    assert_eq!(calls, 2);
    let mut fg2 = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    let empty = measure_hybrid_trial(
        &mut walk.source,
        &mut fg2,
        &setup_for(&dims, scene.direction),
        &HybridParams::default(),
        Some([3, 3]),
        &mut ignore_progress,
    );
    assert!(matches!(empty, Err(HybridError::FrameRange { .. })));
}

/// Per-frame diagnostics of a case (run by hand with `--ignored --nocapture`).
#[test]
#[ignore = "diagnostics, prints per-frame values"]
fn diagnose_both_legs() {
    let scene = Scene::default();
    let dims = FigureDims::default();
    let mut walk = render_walk(
        &scene,
        &dims,
        40,
        40.0,
        std::env::var_os("HYBRID_CROUCH").is_some(),
    );
    let setup = setup_for(&dims, scene.direction);
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    let run = measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        &setup,
        &HybridParams::default(),
        None,
        &mut ignore_progress,
    )
    .expect("trial runs");
    for (f, pose) in run.frames.iter().zip(&walk.poses) {
        let t = render::truth_thetas(pose);
        let m = &f.measurement;
        let e = |a: Angle| {
            m.thetas
                .angle_deg(a)
                .zip(t.angle_deg(a))
                .map(|(x, y)| (x - y).round())
        };
        let foot = m.axes.iter().find(|a| a.segment == Segment::Foot);
        eprintln!(
            "{:2} err hip {:?} knee {:?} ankle {:?} | thigh {:?} shank {:?} foot {:?} vs {:.0} {:.0} {:.0} | ankle {:?} foot {:?}",
            f.frame,
            e(Angle::HipFlexion),
            e(Angle::KneeFlexion),
            e(Angle::AnkleDorsiflexion),
            m.thetas.thigh_deg.map(f64::round),
            m.thetas.shank_deg.map(f64::round),
            m.thetas.foot_deg.map(f64::round),
            t.thigh_deg.unwrap_or(0.0),
            t.shank_deg.unwrap_or(0.0),
            t.foot_deg.unwrap_or(0.0),
            m.ankle.map(|p| (p.x.round(), p.y.round())),
            foot.map(|a| ((a.from.x.round(), a.from.y.round()), (a.to.x.round(), a.to.y.round()))),
        );
    }
    let mut source = walk.source;
    let frame = source.frame(7).expect("frame");
    frame.rgb.save("/tmp/hyb_frame7.png").expect("save");
}
