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

/// Measures a rendered walk of a figure of `dims` with the static background it was drawn on.
fn measure_walk(
    walk: &mut render::RenderedWalk,
    dims: &FigureDims,
    direction: WalkingDirection,
) -> HybridRun {
    let setup = setup_for(dims, direction);
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        &setup,
        &HybridParams::default(),
        None,
        &mut ignore_progress,
    )
    .expect("trial runs")
}

/// RMSD after removing each curve's mean, |difference of means|, and coverage.
#[derive(Debug)]
struct Score {
    rmsd_deg: f64,
    delta_deg: f64,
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
    Score {
        rmsd_deg: rmsd,
        delta_deg: (mm - mt).abs(),
        coverage: n / truth.len() as f64,
    }
}

/// The targets, per angle: RMSD, |delta|, coverage.
const TARGET_RMSD_DEG: f64 = 2.0;
const TARGET_DELTA_DEG: f64 = 2.0;
const TARGET_COVERAGE: f64 = 0.95;

/// Which joint-angle curves drive a rendered walk.
#[derive(Clone, Copy)]
enum Kinematics {
    /// [`render::gait_leg_pose`] (smooth, made up).
    Synthetic,
    /// Schwartz 2008 free-speed means (real children, averaged).
    Schwartz,
}

/// Renders `frames` frames at 40 frames per cycle and scores them.
fn run_scenario(
    name: &str,
    scene: &Scene,
    kinematics: Kinematics,
    crouch: bool,
    frames: usize,
) -> [Score; 3] {
    let dims = FigureDims::default();
    let poses = match kinematics {
        Kinematics::Synthetic => render::walk_poses(scene, frames, 40.0, crouch),
        Kinematics::Schwartz => {
            let curves = render::GaitCurves::schwartz_free().expect("embedded normative data");
            render::walk_poses_from_curves(scene, frames, 40.0, crouch, &curves)
        }
    };
    let walk = render::render_poses(scene, &dims, poses);
    run_walk(name, scene, walk)
}

/// Where a case does not meet the targets yet: per angle (hip, knee, ankle) the
/// RMSD and |delta| it must stay under and the coverage it must reach — regression limits at
/// what the pipeline achieves now. `None`: the targets.
type Limits = Option<[(f64, f64, f64); 3]>;

/// Asserts each angle's score against the targets, or against `limits`.
fn check(name: &str, scores: &[Score; 3], limits: Limits) {
    for (i, s) in scores.iter().enumerate() {
        let (rmsd, delta, coverage) = match limits {
            Some(l) => l[i],
            None => (TARGET_RMSD_DEG, TARGET_DELTA_DEG, TARGET_COVERAGE),
        };
        assert!(
            s.coverage >= coverage && s.rmsd_deg <= rmsd && s.delta_deg <= delta,
            "{name} angle {i}: {s:?} (max rmsd {rmsd}, max delta {delta}, min coverage {coverage})"
        );
    }
}

/// Runs a case (Schwartz curves, 60 frames) and checks it.
fn check_case(name: &str, scene: &Scene, crouch: bool, limits: Limits) {
    let scores = run_scenario(name, scene, Kinematics::Schwartz, crouch, 60);
    check(name, &scores, limits);
}

fn run_walk(name: &str, scene: &Scene, mut walk: render::RenderedWalk) -> [Score; 3] {
    let dims = FigureDims::default();
    let frames = walk.poses.len();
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
    let truths: Vec<SegmentThetas> = walk.poses.iter().map(render::truth_thetas).collect();
    let mut out = Vec::new();
    let mut line = format!("| {name:34} |");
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
        line.push_str(&format!(
            " {:4.2} / {:4.2} / {:3.0} % |",
            s.rmsd_deg,
            s.delta_deg,
            100.0 * s.coverage
        ));
        out.push(s);
    }
    eprintln!(
        "{line} {fps:.0} fps | sock tracks {} visibility {:.2}",
        run.sock_tracks, run.sock_visibility
    );
    out.try_into().expect("three scores")
}

#[test]
fn single_leg_plain_background() {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    check_case("single leg, plain", &scene, false, None);
}

#[test]
fn single_leg_synthetic_curves() {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    let name = "single leg, synthetic curves";
    let scores = run_scenario(name, &scene, Kinematics::Synthetic, false, 40);
    check(name, &scores, None);
}

#[test]
fn other_leg_overlapping() {
    check_case("both legs, plain", &Scene::default(), false, None);
}

#[test]
fn arm_occluding_the_underwear() {
    let scene = Scene {
        arm: true,
        ..Scene::default()
    };
    check_case("both legs + arm, plain", &scene, false, None);
}

#[test]
fn arm_occluding_the_underwear_single_leg() {
    let scene = Scene {
        arm: true,
        far_leg: false,
        ..Scene::default()
    };
    check_case("single leg + arm, plain", &scene, false, None);
}

#[test]
fn realistic_left_to_right() {
    check_case(
        "realistic, left to right",
        &Scene::realistic(WalkingDirection::LeftToRight),
        false,
        None,
    );
}

#[test]
fn realistic_right_to_left() {
    let scene = Scene {
        seed: 7,
        ..Scene::realistic(WalkingDirection::RightToLeft)
    };
    check_case("realistic, right to left", &scene, false, None);
}

#[test]
fn crouch_gait_realistic() {
    check_case(
        "crouch, realistic, left to right",
        &Scene::realistic(WalkingDirection::LeftToRight),
        true,
        None,
    );
}

#[test]
fn crouch_gait_realistic_right_to_left() {
    let scene = Scene {
        seed: 3,
        ..Scene::realistic(WalkingDirection::RightToLeft)
    };
    check_case("crouch, realistic, right to left", &scene, true, None);
}

/// The light swings the picture's gain through 0.8–1.2 (the realistic scene's drift raised
/// from 0.06 to 0.2). Measured on the frames as they came, the far leg in the shade of a
/// dark frame was too close in grey to the near one to be taken out: hip and knee RMSD 1.46
/// and 2.28 degrees. On the frames brought back to the background's exposure
/// ([`gray_at_unit_gain`]): 0.79 and 0.89; with the skin's shades told apart on the 3 x 3
/// mean (the next test), 0.47 and 0.70. The ankle misses 3 of 60 frames, where the
/// brightened sock stands over a cream box; hence its coverage limit.
#[test]
fn a_drifting_light_is_taken_out_of_the_grey_levels_measured() {
    let scene = Scene {
        seed: 40,
        lighting_drift: 0.2,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    let limits = [(1.2, 1.0, 0.95), (1.2, 1.0, 0.95), (1.2, 1.0, 0.9)];
    check_case("realistic, lighting drift 0.2", &scene, false, Some(limits));
}

/// The light swings the gain through 0.7–1.3. In the darkest frames, brought back to the
/// background's exposure, the sensor's noise is multiplied by up to 1 / 0.7 and the far
/// thigh's skin mode, some 14 grey levels under the near one's, runs into it: no valley
/// between them, the far leg stays in the silhouette and the thigh is read between the two.
/// Hip, knee and ankle RMSD were 1.58, 3.80 and 2.52 degrees. The skin's shades are now told
/// apart on the 3 x 3 mean, which takes the noise down by three: 0.76, 0.73 and 0.76, on 55
/// of the 60 frames (hence the coverage limits).
#[test]
fn the_far_leg_is_told_by_its_shade_in_the_darkest_frames_of_a_drifting_light() {
    let scene = Scene {
        seed: 34,
        lighting_drift: 0.3,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    let limits = [(1.0, 1.0, 0.9), (1.0, 1.0, 0.9), (1.0, 1.0, 0.9)];
    check_case("realistic, lighting drift 0.3", &scene, false, Some(limits));
}

/// Pale skin (224, 172, 140: grey 183) is brighter in grey than the far leg's shaded sock
/// (grey 207 at most, often less in the shade and the blur): Otsu on the grey foreground
/// put the garments' threshold under the near skin, the whole near side became "garment":
/// here the angles were found on 13-22 % of the frames, RMSD 23-80 degrees. On the white
/// level (twice the darkest channel less the brightest) the skin, dark in blue, sits far
/// under the white, for the palest skin too.
#[test]
fn pale_skin_is_not_taken_for_the_white_garments() {
    for (skin, seed) in [([224, 172, 140], 41), ([240, 200, 180], 45)] {
        check_skin(skin, seed, None);
    }
}

/// The realistic left-to-right walk of `seed` with the skin `skin`, checked.
fn check_skin(skin: [u8; 3], seed: u64, limits: Limits) {
    let scene = Scene {
        seed,
        skin_rgb: skin,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    check_case(&format!("realistic, skin {skin:?}"), &scene, false, limits);
}

/// Dark skin (70, 45, 35 and darker): the far leg's shade lies 8-11 grey levels under the
/// near leg, too close for the valley search set on the medium skin, and the far thigh
/// stayed in the near silhouette (hip and knee off by up to 10 degrees where the thighs
/// cross). The search's smoothing and separation now shrink with the skin's main mode.
#[test]
fn dark_skin_far_leg_is_told_by_its_shade() {
    // The darker skin lost the ankle on 5 of 60 frames until its histogram was searched
    // unsmoothed too (main mode under 64): now 60 of 60, within 0.84 deg.
    check_skin([70, 45, 35], 41, None);
    check_skin([60, 40, 30], 43, None);
}

/// The darkest skins (main grey mode under 46): the near leg's mode is 3 levels wide and
/// the valley between it and the far leg's shade 3-4, so the histogram is searched
/// unsmoothed. With 5 levels of smoothing the mode's shoulder filled the valley and the far
/// leg stayed in the near silhouette on a frame in six.
#[test]
fn darkest_skin_far_leg_is_told_by_its_unsmoothed_shade() {
    for (skin, seed) in DARKEST_SKINS {
        check_skin(skin, seed, None);
    }
}
const DARKEST_SKINS: [([u8; 3], u64); 2] = [([48, 32, 24], 41), ([45, 30, 22], 43)];

/// Dark skins with main modes 46-63 are searched unsmoothed too: in crouch, where the legs
/// cross longest, 5 levels of smoothing filled the valley under skin 63, 44, 33 (hip/knee
/// RMSD 1.91/2.47 deg, now 0.68/0.91), and skin 58, 40, 30 had its knee measured on 93 %
/// of the frames (now 100 %).
#[test]
fn dark_skin_in_crouch_is_told_by_its_unsmoothed_shade() {
    for (skin, seed) in [([63, 44, 33], 43), ([58, 40, 30], 43)] {
        let scene = Scene {
            seed,
            skin_rgb: skin,
            ..Scene::realistic(WalkingDirection::LeftToRight)
        };
        check_case(
            &format!("realistic crouch, skin {skin:?}"),
            &scene,
            true,
            None,
        );
    }
}

/// Skin 40, 27, 20, the darkest rendered: where the legs cross a third shade fills the
/// valley between the near leg's light and the far leg's shade, none is found, and the far
/// thigh stayed in the near silhouette (knee RMSD 4.70 deg on 88 % of the frames). The valley
/// is then put where the trial's other frames found it (1.87 deg on 98 %, close to the
/// target: a regression limit).
#[test]
fn where_the_legs_cross_on_the_darkest_skin_the_trials_shade_stands_in() {
    check_skin([40, 27, 20], 43, None);
}

/// The white level of white, of skins pale to dark and of a grey: twice the darkest channel
/// less the brightest, at 0 for strong colours, divided by the exposure gain.
#[test]
fn the_white_level_is_high_for_white_only() {
    let rgb = RgbImage::from_fn(6, 1, |x, _| {
        image::Rgb(
            [
                [240, 240, 238],
                [224, 172, 140],
                [240, 200, 180],
                [122, 82, 60],
                [208, 208, 204],
                [30, 200, 40],
            ][x as usize],
        )
    });
    let white = white_level_at_unit_gain(&rgb, (1.0, 0.0));
    assert_eq!(white.as_raw(), &vec![236, 56, 120, 0, 200, 0]);
    let half = white_level_at_unit_gain(&rgb, (2.0, 0.0));
    assert_eq!(half.as_raw()[0], 118);
}

/// The right leg's model angles over the first full cycle of
/// `btkdata/PiG/PiG_Motion3_FF.c3d`; `None` without the shared data.
fn pig_curves() -> Option<render::GaitCurves> {
    use crate::compare::marker_angles::model_angle;
    use crate::io::session::Side;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/btkdata/PiG/PiG_Motion3_FF.c3d");
    if !path.exists() {
        return None;
    }
    let c3d = crate::io::c3d::C3dFile::read(&path).expect("reads");
    let strikes: Vec<usize> = c3d
        .events
        .iter()
        .filter(|e| e.label.eq_ignore_ascii_case("Foot Strike") && e.context == "Right")
        .filter_map(|e| usize::try_from(e.frame_index).ok())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    assert!(strikes.len() >= 2, "two right foot strikes: {strikes:?}");
    let (a, b) = (strikes[0], strikes[1]);
    let cycle = |angle: Angle| -> Vec<f64> {
        let v = model_angle(&c3d, Side::Right, angle).expect("model angle");
        v[a..b]
            .iter()
            .map(|x| x.expect("no gap in the cycle"))
            .collect()
    };
    Some(render::GaitCurves {
        hip_flexion_deg: cycle(Angle::HipFlexion),
        knee_flexion_deg: cycle(Angle::KneeFlexion),
        ankle_dorsiflexion_deg: cycle(Angle::AnkleDorsiflexion),
    })
}

/// A real trial's own model angles (Plug-in Gait, right leg, first full cycle of
/// `btkdata/PiG/PiG_Motion3_FF.c3d`) drive the walker.
#[test]
fn realistic_c3d_trial() {
    let Some(curves) = pig_curves() else {
        println!("skipped: no shared data");
        return;
    };
    let scene = Scene {
        seed: 11,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    let dims = FigureDims::default();
    let poses = render::walk_poses_from_curves(&scene, 60, 40.0, false, &curves);
    let name = "realistic, PiG_Motion3_FF right";
    let scores = run_walk(name, &scene, render::render_poses(&scene, &dims, poses));
    check(name, &scores, None);
}

/// The pelvis tilt of a single leg walker drawn with the pelvis at [`PAINTED_PELVIS_DEG`], as
/// measured on the clean frame and after `paint` has drawn on it (given the clean frame's
/// underwear hull).
fn pelvis_before_and_after(paint: impl FnOnce(&mut image::RgbImage, &GrayImage)) -> (f64, f64) {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    let dims = FigureDims::default();
    let pose = render::FigurePose {
        pelvis_theta_deg: PAINTED_PELVIS_DEG,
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
    let setup = setup_for(&dims, scene.direction);
    let measure = |rgb: &image::RgbImage| {
        let fg = foreground_from_background(rgb, &background, 30);
        let gray = crate::video::gray_from_rgb(rgb);
        measure_hybrid_frame(&gray, &fg, &setup, &HybridParams::default(), None).expect("frame")
    };
    let mut rgb = render::render_frame(&scene, &dims, &pose, &background, 0);
    let clean = measure(&rgb);
    paint(
        &mut rgb,
        clean.overlay.underwear.as_ref().expect("underwear found"),
    );
    let painted = measure(&rgb);
    (
        clean.measurement.thetas.pelvis_deg.expect("pelvis"),
        painted.measurement.thetas.pelvis_deg.expect("pelvis"),
    )
}

/// The pelvis tilt [`pelvis_before_and_after`] draws, degrees.
const PAINTED_PELVIS_DEG: f64 = 5.0;

/// A one-pixel line of garment-bright pixels touching the underwear's corner (the lit edge of
/// the torso against a light background did this in a realistic render) is not garment: the
/// pelvis stays on the underwear's upper edge instead of the hull's chord to the line's end.
#[test]
fn a_thin_bright_line_at_the_underwear_does_not_tilt_the_pelvis() {
    let (clean_deg, lined_deg) = pelvis_before_and_after(|rgb, hull| {
        // The hull's leftmost column's top pixel: the upper edge's end.
        let (x0, y0) = hull
            .enumerate_pixels()
            .filter(|p| p.2[0] != 0)
            .map(|p| (p.0, p.1))
            .min_by_key(|&(x, y)| (x, y))
            .expect("hull pixels");
        for y in y0.saturating_sub(14)..=y0 {
            rgb.put_pixel(x0, y, image::Rgb([255, 255, 255]));
        }
    });
    let truth = PAINTED_PELVIS_DEG;
    assert!((clean_deg - truth).abs() <= 1.0, "clean {clean_deg}");
    assert!(
        (lined_deg - truth).abs() <= 1.0,
        "with the line {lined_deg}"
    );
}

/// A bright blob joined to the underwear above the front of its upper edge (on the synthetic
/// trials: a pale clutter box the drifting light had made foreground, next to the hip): the
/// pelvis follows the garment's own edge, where the convex hull's top had run from the back
/// of the edge to the blob's top (pelvis 21-31° instead of 5°, hip left empty on 11 frames).
#[test]
fn a_bright_blob_above_the_underwear_does_not_tilt_the_pelvis() {
    let (clean_deg, blob_deg) = pelvis_before_and_after(|rgb, hull| {
        let on: Vec<(u32, u32)> = hull
            .enumerate_pixels()
            .filter(|p| p.2[0] != 0)
            .map(|p| (p.0, p.1))
            .collect();
        let (x0, x1) = (
            on.iter().map(|p| p.0).min().expect("pixels"),
            on.iter().map(|p| p.0).max().expect("pixels"),
        );
        // A fifth of the width at the front (walking left to right: the right end), 10 px
        // tall, standing on the edge.
        let bx = x1 - (x1 - x0) / 5;
        for x in bx..=x1 {
            let top = on
                .iter()
                .filter(|p| p.0 == x)
                .map(|p| p.1)
                .min()
                .expect("column");
            for y in top.saturating_sub(10)..=top + 1 {
                rgb.put_pixel(x, y, image::Rgb([250, 250, 250]));
            }
        }
    });
    let truth = PAINTED_PELVIS_DEG;
    assert!((clean_deg - truth).abs() <= 1.0, "clean {clean_deg}");
    assert!((blob_deg - truth).abs() <= 1.0, "with the blob {blob_deg}");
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

/// Per-frame diagnostics of a case (run by hand with `--ignored --nocapture`):
/// `HYBRID_CROUCH`, `HYBRID_REALISTIC`, `HYBRID_RTL` choose the scene, `HYBRID_PNG=3,17`
/// saves those frames with the overlay to `/tmp/hyb_<n>.png`.
#[test]
#[ignore = "diagnostics, prints per-frame values"]
fn diagnose_both_legs() {
    let dir = if std::env::var_os("HYBRID_RTL").is_some() {
        WalkingDirection::RightToLeft
    } else {
        WalkingDirection::LeftToRight
    };
    let seed = std::env::var("HYBRID_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let scene = if std::env::var_os("HYBRID_REALISTIC").is_some() {
        Scene {
            seed,
            ..Scene::realistic(dir)
        }
    } else {
        Scene {
            direction: dir,
            arm: std::env::var_os("HYBRID_ARM").is_some(),
            ..Scene::default()
        }
    };
    let dims = FigureDims::default();
    let curves = match pig_curves() {
        Some(c) if std::env::var_os("HYBRID_C3D").is_some() => c,
        _ => render::GaitCurves::schwartz_free().expect("normative"),
    };
    let crouch = std::env::var_os("HYBRID_CROUCH").is_some();
    let poses = render::walk_poses_from_curves(&scene, 60, 40.0, crouch, &curves);
    let mut walk = render::render_poses(&scene, &dims, poses);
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
        let r = |v: Option<f64>| v.map(f64::round);
        eprintln!(
            "{:2} err hip {:?} knee {:?} ankle {:?} | pelvis {:?} thigh {:?} shank {:?} foot {:?} vs {:.0} {:.0} {:.0} {:.0} | hip {:?} knee {:?}/{:?}/{:?} ankle {:?}",
            f.frame,
            e(Angle::HipFlexion),
            e(Angle::KneeFlexion),
            e(Angle::AnkleDorsiflexion),
            r(m.thetas.pelvis_deg),
            r(m.thetas.thigh_deg),
            r(m.thetas.shank_deg),
            r(m.thetas.foot_deg),
            t.pelvis_deg.unwrap_or(0.0),
            t.thigh_deg.unwrap_or(0.0),
            t.shank_deg.unwrap_or(0.0),
            t.foot_deg.unwrap_or(0.0),
            m.hip.map(|p| (p.x.round(), p.y.round())),
            m.knee_from_thigh.map(|p| (p.x.round(), p.y.round())),
            m.knee_from_shank.map(|p| (p.x.round(), p.y.round())),
            m.knee_from_circles.map(|p| (p.x.round(), p.y.round())),
            m.ankle.map(|p| (p.x.round(), p.y.round())),
        );
    }
    let wanted: Vec<usize> = std::env::var("HYBRID_PNG")
        .unwrap_or_default()
        .split(',')
        .filter_map(|v| v.trim().parse().ok())
        .collect();
    let mut source = walk.source;
    for n in wanted {
        let frame = source.frame(n).expect("frame");
        let mask = foreground_from_background(&frame.rgb, &walk.background, 30);
        mask.save(format!("/tmp/hyb_fg_{n}.png")).expect("save");
        let gray0 = frame.gray();
        let thr = ops::otsu_threshold_masked(&gray0, &mask).unwrap_or(255);
        let mut garm = GrayImage::from_fn(gray0.width(), gray0.height(), |x, y| {
            image::Luma([
                if mask.get_pixel(x, y)[0] != 0 && gray0.get_pixel(x, y)[0] > thr {
                    255
                } else {
                    0
                },
            ])
        });
        let near = near_silhouette(&gray0, &mask, &mut garm, 30, None).0;
        near.save(format!("/tmp/hyb_near_{n}.png")).expect("save");
        let mut hist = [0u64; 256];
        for ((g, m), w) in gray0.as_raw().iter().zip(mask.as_raw()).zip(garm.as_raw()) {
            if *m != 0 && *w == 0 {
                hist[usize::from(*g)] += 1;
            }
        }
        eprintln!("frame {n} skin hist 50..130: {:?}", &hist[50..130]);
        let mut whist = [0u64; 256];
        for (g, w) in gray0.as_raw().iter().zip(garm.as_raw()) {
            if *w != 0 {
                whist[usize::from(*g)] += 1;
            }
        }
        eprintln!(
            "frame {n} threshold {thr} white hist 150..256: {:?}",
            &whist[150..256]
        );
        let gray = frame.gray();
        let one = measure_hybrid_frame(&gray, &mask, &setup, &HybridParams::default(), None)
            .expect("frame");
        let mut img: RgbImage = (*frame.rgb).clone();
        for (p, g) in img.pixels_mut().zip(one.overlay.garments.as_raw()) {
            if *g != 0 {
                p.0 = [p.0[0] / 2 + 60, p.0[1] / 2 + 60, 255];
            }
        }
        if let Some(u) = &one.overlay.underwear {
            for (p, g) in img.pixels_mut().zip(u.as_raw()) {
                if *g != 0 {
                    p.0 = [p.0[0] / 2, 255, p.0[2] / 2];
                }
            }
        }
        eprintln!("frame {n} single-frame: {:?}", one.measurement);
        for [x, y] in &one.overlay.skeleton_px {
            img.put_pixel(*x, *y, image::Rgb([255, 0, 0]));
        }
        let m = &run.frames[n].measurement;
        for axis in &m.axes {
            for k in 0..=100 {
                let t = f64::from(k) / 100.0;
                let x = axis.from.x + t * (axis.to.x - axis.from.x);
                let y = axis.from.y + t * (axis.to.y - axis.from.y);
                if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
                    img.put_pixel(x as u32, y as u32, image::Rgb([0, 255, 0]));
                }
            }
        }
        for p in [
            m.hip,
            m.knee_from_thigh,
            m.knee_from_shank,
            m.knee_from_circles,
            m.ankle,
        ]
        .into_iter()
        .flatten()
        {
            for d in -2i64..=2 {
                for (x, y) in [(p.x as i64 + d, p.y as i64), (p.x as i64, p.y as i64 + d)] {
                    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
                        img.put_pixel(x as u32, y as u32, image::Rgb([255, 255, 0]));
                    }
                }
            }
        }
        let big = image::imageops::resize(
            &img,
            img.width() * 2,
            img.height() * 2,
            image::imageops::FilterType::Nearest,
        );
        big.save(format!("/tmp/hyb_{n}.png")).expect("save");
    }
}

/// Time per stage at 640x480 (run by hand with `--ignored --nocapture`).
#[test]
#[ignore = "timing, prints ms per stage"]
fn time_stages_640x480() {
    let scene = Scene {
        width: 640,
        height: 480,
        ground_y_px: 460.0,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    let dims = FigureDims::default().scaled(4.0 / 3.0);
    let curves = render::GaitCurves::schwartz_free().expect("normative");
    let poses = render::walk_poses_from_curves(&scene, 20, 40.0, false, &curves);
    let mut walk = render::render_poses(&scene, &dims, poses);
    let mut setup = setup_for(&dims, scene.direction);
    setup.mm_per_px = 3.5 * 0.75;
    setup.m1_hip_to_condyle_mm = dims.thigh_px * setup.mm_per_px;
    setup.m2_condyle_to_sock_mm = dims.sock_cuff_from_knee_px * setup.mm_per_px;
    let params = HybridParams::default();
    let mut t = [0.0f64; 6];
    for i in 0..20 {
        let s0 = std::time::Instant::now();
        let frame = walk.source.frame(i).expect("frame");
        let mask = foreground_from_background(&frame.rgb, &walk.background, 30);
        let gray = frame.gray();
        let s1 = std::time::Instant::now();
        let (_, g, f) = crop_to_foreground(&gray, &mask, ROI_MARGIN_PX);
        let thr = ops::otsu_threshold_masked(&g, &f).unwrap_or(255);
        let mut garm = GrayImage::from_fn(g.width(), g.height(), |x, y| {
            image::Luma(
                [if f.get_pixel(x, y)[0] != 0 && g.get_pixel(x, y)[0] > thr {
                    255
                } else {
                    0
                }],
            )
        });
        let s2 = std::time::Instant::now();
        let near = near_silhouette(&g, &f, &mut garm, 30, None).0;
        let s3 = std::time::Instant::now();
        let _ = zhang_suen_thin(&near);
        let s4 = std::time::Instant::now();
        let a = analyse_frame(&gray, WhiteSource::Gray, &mask, &setup, &params, None)
            .expect("analysis");
        let s5 = std::time::Instant::now();
        for &l in &a.socks {
            let _ = measure_leg(&a, l, None, None, &setup, &params);
        }
        let s6 = std::time::Instant::now();
        for (k, (x, y)) in [(s0, s1), (s1, s2), (s2, s3), (s3, s4), (s4, s5), (s5, s6)]
            .iter()
            .enumerate()
        {
            t[k] += (*y - *x).as_secs_f64() * 1000.0 / 20.0;
        }
    }
    eprintln!(
        "ms/frame: read+fg+gray {:.2}, crop+otsu+garments {:.2}, near silhouette {:.2}, thinning {:.2}, whole analyse_frame {:.2}, measure_leg (all socks) {:.2}",
        t[0], t[1], t[2], t[3], t[4], t[5]
    );
}

/// Crouched swing at 640 × 480 (as `synth_trial --protocol hybrid --crouch 25` renders it):
/// the thighs overlap in swing and the skeleton between the hip and the M1 circle runs down
/// their merged band, so no thigh pair passes; the thigh then runs from the hip to the knee
/// the shank found. Without that, 13 of the 120 frames (left to right) had no hip angle.
#[test]
fn crouched_swing_with_the_thighs_overlapping_still_gives_hip_and_knee() {
    use crate::synth::hybrid::HybridTrialParams;
    use crate::synth::hybrid::{dims_for_width, render_hybrid_walk, scene_for_size};
    for direction in [WalkingDirection::LeftToRight, WalkingDirection::RightToLeft] {
        let params = HybridTrialParams {
            scene: scene_for_size(640, 480, direction),
            dims: dims_for_width(640),
            frames: 120,
            crouch: true,
            ..HybridTrialParams::default()
        };
        let mut walk = render_hybrid_walk(&params).expect("renders");
        let run = measure_walk(&mut walk, &params.dims, direction);
        let truths: Vec<SegmentThetas> = walk.poses.iter().map(render::truth_thetas).collect();
        for angle in [Angle::HipFlexion, Angle::KneeFlexion] {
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
            println!("crouch {direction:?} {angle:?}: {s:?}");
            assert!(
                s.coverage >= 0.99 && s.rmsd_deg < 0.5 && s.delta_deg < 0.5,
                "{direction:?} {angle:?}: {s:?}"
            );
        }
    }
}

/// A one-pixel seam of background colour through a limb is closed; a two-pixel gap and the
/// inner corner of an L are not touched.
#[test]
fn one_pixel_seams_are_bridged_and_nothing_else() {
    let mut mask = GrayImage::new(20, 12);
    let mut set = |x0: u32, x1: u32, y0: u32, y1: u32| {
        for y in y0..y1 {
            for x in x0..x1 {
                mask.put_pixel(x, y, Luma([ON]));
            }
        }
    };
    // A bar cut by a one-pixel column at x = 4 (rows 0..4).
    set(0, 4, 0, 4);
    set(5, 9, 0, 4);
    // A bar cut by a two-pixel gap at x = 4, 5 (rows 6..10).
    set(0, 4, 6, 10);
    set(6, 10, 6, 10);
    // An L: the pixel in its inner corner has on-neighbours to the left and below only.
    set(12, 14, 0, 8);
    set(12, 20, 6, 8);
    let out = bridge_one_pixel_gaps(&mask);
    let on = |x: u32, y: u32| out.get_pixel(x, y)[0] != 0;
    for y in 0..4 {
        assert!(on(4, y), "seam row {y}");
    }
    for y in 6..10 {
        assert!(!on(4, y) && !on(5, y), "two-pixel gap row {y}");
    }
    assert!(!on(14, 5), "corner notch");
    // Nothing else changed.
    let changed = out
        .as_raw()
        .iter()
        .zip(mask.as_raw())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(changed, 4);
}

/// Random masks from 1 x 1 up: the separable, vectorised 3 x 3 erosion and dilation equal
/// the pixel-by-pixel definition.
#[test]
fn fast_morphology_equals_the_definition() {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for case in 0..300 {
        let w = 1 + (next() % 24) as u32;
        let h = 1 + (next() % 24) as u32;
        let density = next() % 100;
        let mask = GrayImage::from_fn(w, h, |_, _| {
            Luma([if next() % 100 < density { ON } else { 0 }])
        });
        for erode in [true, false] {
            assert_eq!(
                morph3(&mask, erode),
                morph3_reference(&mask, erode),
                "case {case}: {w}x{h}, erode {erode}"
            );
        }
    }
}

/// Random grey images, 1 x 1 to 24 x 24: the separable 3 x 3 mean equals the nine-pixel
/// sum over the clamped neighbourhood, rounded half up; a flat image stays as it is.
#[test]
fn the_3x3_mean_is_the_mean_of_the_clamped_neighbourhood() {
    let mut rng = crate::tracking::test_util::Lcg::new(33);
    for case in 0..200 {
        let w = 1 + rng.below(24) as u32;
        let h = 1 + rng.below(24) as u32;
        let gray = GrayImage::from_fn(w, h, |_, _| Luma([rng.below(256) as u8]));
        let fast = mean3(&gray);
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0u32;
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let xx = (i64::from(x) + dx).clamp(0, i64::from(w) - 1) as u32;
                        let yy = (i64::from(y) + dy).clamp(0, i64::from(h) - 1) as u32;
                        sum += u32::from(gray.get_pixel(xx, yy)[0]);
                    }
                }
                assert_eq!(
                    u32::from(fast.get_pixel(x, y)[0]),
                    (sum + 4) / 9,
                    "case {case}: {w}x{h} at ({x}, {y})"
                );
            }
        }
    }
    let flat = GrayImage::from_pixel(7, 5, Luma([200]));
    assert_eq!(mean3(&flat), flat);
}

/// Random masks, sparse to dense: the row-vectorised chamfer distance equals the two
/// pixel-by-pixel raster scans.
#[test]
fn fast_chamfer_equals_the_raster_scans() {
    let mut state = 0x0dd_c0ff_ee12_3457u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for case in 0..200 {
        let w = 1 + (next() % 30) as u32;
        let h = 1 + (next() % 30) as u32;
        let density = next() % 20;
        let mask = GrayImage::from_fn(w, h, |_, _| {
            Luma([if next() % 100 < density { ON } else { 0 }])
        });
        assert_eq!(
            chamfer_distance(&mask),
            chamfer_distance_reference(&mask),
            "case {case}: {w}x{h}"
        );
    }
}

/// The exposure drifts (gain 1.15 on the left to 1.25 on the right): the gain line is
/// recovered under the subject, and the foreground is the subject, not the brightened scene.
#[test]
fn a_drifting_exposure_is_taken_out_of_the_background() {
    let scene = Scene {
        far_leg: false,
        cluttered: true,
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
    let still = render::render_frame(&scene, &dims, &pose, &background, 0);
    let w = f64::from(still.width());
    let gain = |x: u32| 1.15 + 0.10 * f64::from(x) / w;
    let mut bright = still.clone();
    for (x, _, p) in bright.enumerate_pixels_mut() {
        for c in p.0.iter_mut() {
            *c = (f64::from(*c) * gain(x)).round().min(255.0) as u8;
        }
    }
    let (a, b) = gain_across(&bright, &background);
    assert!((a - 1.15).abs() < 0.01, "{a}");
    assert!((b * w - 0.10).abs() < 0.01, "{b}");
    let reference = foreground_from_background(&still, &background, 30);
    let drifted = foreground_from_background(&bright, &background, 30);
    let count = |m: &GrayImage| m.as_raw().iter().filter(|&&v| v != 0).count();
    let differ = reference
        .as_raw()
        .iter()
        .zip(drifted.as_raw())
        .filter(|(a, b)| a != b)
        .count();
    // The subject's brightened edge pixels may flip; the scene does not come in.
    assert!(
        differ * 20 < count(&reference),
        "{differ} of {} pixels differ",
        count(&reference)
    );
    // No drift: the gain is 1 and the plain difference is used.
    let (a, b) = gain_across(&still, &background);
    assert!((a - 1.0).abs() < 0.005 && (b * w).abs() < 0.005, "{a} {b}");
}

/// A sock track seen on `frames` of 40, with mean grey `grey`.
fn sock_track(frames: std::ops::Range<usize>, grey: f64) -> SockTrack {
    let mut seen = vec![None; 40];
    for i in frames.clone() {
        seen[i] = Some(HybridMeasurement {
            quality: grey,
            ..HybridMeasurement::default()
        });
    }
    SockTrack {
        last_pos: frames.end - 1,
        last_ankle: ImagePoint::new(0.0, 0.0),
        frames: seen,
        grey_sum: grey * frames.len() as f64,
        own_frames: frames.len(),
        foot_prior: None,
        foot_prior_pos: 0,
    }
}

/// The near sock's track broke at frame 12 (its ankle unfound for longer than a track may
/// miss): the piece before the break is joined back. The far sock's tracks are not: one is
/// seen while the near one is, the other is in the shade, darker.
#[test]
fn a_broken_track_of_the_sock_in_focus_is_joined_and_the_far_sock_is_not() {
    let chosen = sock_track(18..40, 228.0);
    let before = sock_track(0..12, 239.0);
    let far_at_the_same_time = sock_track(20..30, 240.0);
    let far_in_the_shade = sock_track(12..17, 212.0);
    let joined = join_fragments(chosen, vec![before, far_at_the_same_time, far_in_the_shade]);
    let source = |i: usize| joined[i].as_ref().map(|m| m.quality);
    for i in 0..12 {
        assert_eq!(source(i), Some(239.0), "frame {i} from the piece before");
    }
    for i in 12..18 {
        assert_eq!(source(i), None, "frame {i}: no sock of this leg");
    }
    for i in 18..40 {
        assert_eq!(source(i), Some(228.0), "frame {i} from the chosen track");
    }
    // Too far from the chosen track in time: not the same sock's.
    let late = join_fragments(sock_track(30..40, 228.0), vec![sock_track(0..12, 239.0)]);
    assert!(late[..12].iter().all(Option::is_none));
}

/// The far sock's thick part goes, with the pixels next to it; the one-pixel rim it touches
/// (a brighter sock's blurred edge, dim like the far sock) stays beyond that, so the near
/// sock it rings is not cut off from its shank.
#[test]
fn taking_out_a_thick_dim_blob_leaves_the_thin_rim_it_touches() {
    let (w, h) = (40, 30);
    let mut dim = GrayImage::new(w, h);
    let set = |m: &mut GrayImage, x0: u32, x1: u32, y0: u32, y1: u32| {
        for y in y0..y1 {
            for x in x0..x1 {
                m.put_pixel(x, y, Luma([ON]));
            }
        }
    };
    // The far sock: a 10 x 10 block at x 2..12, y 2..12.
    set(&mut dim, 2, 12, 2, 12);
    // A one-pixel ring around the near sock (x 12..30, y 8..20), its left side on the
    // block's right edge.
    set(&mut dim, 12, 30, 8, 9);
    set(&mut dim, 12, 30, 19, 20);
    set(&mut dim, 12, 13, 8, 20);
    set(&mut dim, 29, 30, 8, 20);
    // A thin line on its own, far from any block.
    set(&mut dim, 2, 20, 26, 27);
    let mut target = GrayImage::from_pixel(w, h, Luma([ON]));
    assert!(take_out_thick(&dim, 20, &mut [&mut target]));
    let on = |x: u32, y: u32| target.get_pixel(x, y)[0] != 0;
    for y in 2..12 {
        for x in 2..12 {
            assert!(!on(x, y), "far sock ({x}, {y}) taken out");
        }
    }
    // The ring pixels next to the block's core go; the rest of the ring stays.
    assert!(!on(12, 9) && !on(12, 10), "ring next to the block");
    for x in 14..30 {
        assert!(on(x, 8) && on(x, 19), "ring ({x}, 8) / ({x}, 19) stays");
    }
    for y in 13..20 {
        assert!(on(12, y) && on(29, y), "ring side at y {y} stays");
    }
    for x in 2..20 {
        assert!(on(x, 26), "lone thin line stays");
    }
    // No thick blob: nothing changes.
    let mut untouched = GrayImage::from_pixel(w, h, Luma([ON]));
    let thin = GrayImage::from_fn(w, h, |x, y| Luma([if y == 5 && x > 3 { ON } else { 0 }]));
    assert!(!take_out_thick(&thin, 20, &mut [&mut untouched]));
    assert!(untouched.as_raw().iter().all(|&v| v == ON));
}

/// The camera's noise: up to 4 grey levels either way in every channel, from `seed`.
fn add_camera_noise(frame: &mut RgbImage, seed: u64) {
    let mut state = seed;
    for p in frame.pixels_mut() {
        for c in p.0.iter_mut() {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let n = (state >> 33) % 9;
            *c = (i32::from(*c) + n as i32 - 4).clamp(0, 255) as u8;
        }
    }
}

/// Paints columns `x0..x1` of rows `y0..y1` of `img` in `rgb`.
fn fill_rect(img: &mut RgbImage, x0: u32, x1: u32, y0: u32, y1: u32, rgb: [u8; 3]) {
    for y in y0..y1 {
        for x in x0..x1 {
            img.put_pixel(x, y, image::Rgb(rgb));
        }
    }
}

/// A white sock over a pale box of the background differs from it by less than the
/// threshold: it is foreground where it joins the leg (brighter in every channel by over
/// half the threshold), and such a white patch on its own, or a grey one by the leg, is not.
#[test]
fn a_white_sock_over_a_pale_box_is_foreground_where_it_joins_the_leg() {
    let (w, h) = (60, 60);
    let mut background = RgbImage::from_pixel(w, h, image::Rgb([100, 100, 100]));
    let mut frame = background.clone();
    // The pale box behind the foot.
    fill_rect(&mut background, 15, 50, 30, 55, [214, 205, 208]);
    fill_rect(&mut frame, 15, 50, 30, 55, [214, 205, 208]);
    // The leg, brown, down to the box; the sock, white, on the box below it.
    fill_rect(&mut frame, 25, 31, 0, 36, [110, 70, 50]);
    fill_rect(&mut frame, 22, 40, 36, 46, [230, 230, 228]);
    // A white patch on the box, apart from the leg; a grey one by the leg, on the wall.
    fill_rect(&mut frame, 44, 48, 48, 52, [230, 230, 228]);
    fill_rect(&mut frame, 31, 36, 5, 15, [122, 122, 122]);
    let mask = foreground_from_background(&frame, &background, 30);
    let on = |x: u32, y: u32| mask.get_pixel(x, y)[0] != 0;
    for y in 36..46 {
        for x in 22..40 {
            assert!(on(x, y), "sock ({x}, {y})");
        }
    }
    assert!(on(27, 10), "leg");
    assert!(!on(46, 50), "white patch apart from the leg");
    assert!(!on(34, 10), "grey patch by the leg");
    assert!(!on(20, 50), "the box itself");
}

/// White underwear over a cream box differs from it by less than half the threshold in red
/// and green, by more in blue: white is no darker than any surface behind it in any channel,
/// so brighter in one by over half the threshold and darker in none, it is foreground where
/// it joins the body. The box itself, in the camera's noise, and white over a box as white
/// as itself are not.
#[test]
fn white_underwear_over_a_cream_box_is_foreground_where_it_joins_the_body() {
    let (w, h) = (60, 60);
    let mut background = RgbImage::from_pixel(w, h, image::Rgb([60, 105, 86]));
    // A cream box behind the hips, a white one lower down behind the leg.
    fill_rect(&mut background, 8, 52, 28, 44, [232, 234, 214]);
    fill_rect(&mut background, 8, 52, 50, 58, [238, 238, 238]);
    let mut frame = background.clone();
    // The torso, brown, down to the underwear; the underwear on the box; the leg below.
    fill_rect(&mut frame, 20, 40, 0, 30, [120, 80, 60]);
    fill_rect(&mut frame, 18, 42, 30, 40, [240, 240, 238]);
    fill_rect(&mut frame, 25, 31, 40, 50, [120, 80, 60]);
    // A white patch as white as the lower box, below the leg.
    fill_rect(&mut frame, 24, 32, 50, 56, [244, 244, 244]);
    add_camera_noise(&mut frame, 0x2545_f491_4f6c_dd1d);
    let mask = foreground_from_background(&frame, &background, 30);
    let on = |x: u32, y: u32| mask.get_pixel(x, y)[0] != 0;
    for y in 30..40 {
        for x in 18..42 {
            assert!(on(x, y), "underwear ({x}, {y})");
        }
    }
    assert!(on(30, 10) && on(28, 45), "torso and leg");
    for (x, y) in [(10, 35), (48, 30), (50, 43), (14, 41)] {
        assert!(!on(x, y), "the cream box ({x}, {y})");
    }
    assert!(!on(28, 54), "white over a box as white");
}

/// A sock is not quite white: at 232 over a pale pink box (248, 220, 249) it is darker than
/// the box by 16 in red and blue, brighter by 12 in green. Its neutrality tells it: it is
/// foreground where it joins the leg. A shadow on the box within the threshold (0.9 of its
/// light) keeps the box's tint and is not.
#[test]
fn a_sock_greyer_than_a_pink_box_behind_it_is_foreground() {
    let (w, h) = (60, 60);
    let mut background = RgbImage::from_pixel(w, h, image::Rgb([72, 130, 110]));
    fill_rect(&mut background, 10, 50, 40, 58, [248, 220, 249]);
    let mut frame = background.clone();
    // The shank down onto the box, the sock on it, and the leg's shadow beside the sock.
    fill_rect(&mut frame, 26, 32, 0, 46, [120, 80, 60]);
    fill_rect(&mut frame, 22, 40, 46, 54, [232, 232, 232]);
    fill_rect(&mut frame, 40, 48, 46, 54, [223, 198, 224]);
    add_camera_noise(&mut frame, 0x9e37_79b9_7f4a_7c15);
    let mask = foreground_from_background(&frame, &background, 30);
    let on = |x: u32, y: u32| mask.get_pixel(x, y)[0] != 0;
    let sock = (46..54)
        .flat_map(|y| (22..40).map(move |x| (x, y)))
        .filter(|&(x, y)| on(x, y))
        .count();
    assert!(sock >= 8 * 18 - 4, "sock pixels found: {sock} of 144");
    let shadow = (46..54)
        .flat_map(|y| (41..48).map(move |x| (x, y)))
        .filter(|&(x, y)| on(x, y))
        .count();
    assert_eq!(shadow, 0, "shadow pixels taken");
    assert!(!on(15, 50) && on(29, 20), "the box and the shank");
}

/// In a frame brighter than the background the white sock reads 255 in every channel, and
/// so does the pale box behind it in its blue one: the sock is still foreground where it joins
/// the leg (no channel the camera saturated counts against it), and the box is not.
#[test]
fn a_sock_over_a_pale_box_in_a_brightened_frame_is_foreground() {
    let (w, h) = (60, 60);
    let mut background = RgbImage::from_pixel(w, h, image::Rgb([80, 100, 90]));
    // A lavender box behind the foot.
    fill_rect(&mut background, 10, 55, 30, 58, [196, 200, 237]);
    // The frame 20 % brighter, the box's blue clipped at 255.
    let mut frame = RgbImage::from_fn(w, h, |x, y| {
        let p = background.get_pixel(x, y).0;
        image::Rgb(p.map(|c| (f64::from(c) * 1.2).round().min(255.0) as u8))
    });
    // The leg, brown, down to the box; the sock, white and clipped, on the box below it.
    fill_rect(&mut frame, 25, 31, 0, 36, [120, 80, 60]);
    fill_rect(&mut frame, 22, 40, 36, 46, [255, 255, 255]);
    let mask = foreground_from_background(&frame, &background, 30);
    let on = |x: u32, y: u32| mask.get_pixel(x, y)[0] != 0;
    for y in 36..46 {
        for x in 22..40 {
            assert!(on(x, y), "sock ({x}, {y})");
        }
    }
    assert!(on(27, 10), "leg");
    assert!(!on(15, 50), "the box itself");
    assert!(!on(50, 10), "the wall");
}

/// A sock blob with a fraction of its median area, or both socks' worth, leaves its frame's
/// foot unmeasured; the rest of that frame, and the other frames, keep theirs.
#[test]
fn a_sock_cut_short_by_the_background_gives_no_foot() {
    let frame = |area: usize| {
        let mut m = HybridMeasurement {
            sock_area_px: Some(area),
            ..HybridMeasurement::default()
        };
        m.thetas.foot_deg = Some(-80.0);
        m.thetas.shank_deg = Some(-95.0);
        m.axes.push(SegmentAxis {
            segment: Segment::Foot,
            from: ImagePoint::new(0.0, 0.0),
            to: ImagePoint::new(10.0, 0.0),
        });
        Some(m)
    };
    let mut frames: Vec<Option<HybridMeasurement>> = [1000, 980, 1010, 650, 990, 1005, 1800]
        .map(frame)
        .into_iter()
        .collect();
    frames.push(None);
    drop_feet_of_misshapen_socks(&mut frames);
    for (i, f) in frames.iter().enumerate().take(7) {
        let m = f.as_ref().expect("measured");
        assert_eq!(m.thetas.shank_deg, Some(-95.0), "frame {i}: shank stays");
        if i == 3 || i == 6 {
            assert_eq!(
                m.thetas.foot_deg, None,
                "frame {i}: 65 % or 180 % of the sock"
            );
            assert!(m.axes.iter().all(|a| a.segment != Segment::Foot));
        } else {
            assert_eq!(m.thetas.foot_deg, Some(-80.0), "frame {i}");
            assert_eq!(m.axes.len(), 1);
        }
    }
}

/// Underwear pieces side by side (an arm between them) share rows and are merged; a bright
/// blob below the garment, in the band the ankle allows, shares none and is left out.
#[test]
fn underwear_pieces_share_rows_and_a_blob_below_them_is_left_out() {
    let mut mask = GrayImage::new(60, 50);
    let mut set = |x0: u32, x1: u32, y0: u32, y1: u32| {
        for y in y0..y1 {
            for x in x0..x1 {
                mask.put_pixel(x, y, Luma([ON]));
            }
        }
    };
    set(5, 25, 10, 20); // the larger piece
    set(30, 40, 13, 23); // the piece beyond the arm, a little lower
    set(42, 55, 30, 40); // a pale box below
    let labels = label_components(&mask);
    let at = |x: usize, y: usize| labels.labels[y * 60 + x];
    let (big, beyond, below) = (at(10, 15), at(35, 18), at(50, 35));
    let kept = same_band_as_largest(&labels, vec![below, beyond, big]);
    assert_eq!(kept, vec![beyond, big]);
    assert_eq!(same_band_as_largest(&labels, vec![below]), vec![below]);
    assert!(same_band_as_largest(&labels, Vec::new()).is_empty());
}

/// An edge drawn as a camera draws it (each pixel the share of it on either side) at a
/// fraction of a pixel: the grey profile places it within 0.1 px wherever it falls, where the
/// mask alone (half a pixel beyond its last pixel) is up to half a pixel off.
#[test]
fn a_blurred_edge_is_placed_to_a_tenth_of_a_pixel() {
    for k in 0..=10 {
        let edge_y = 10.0 + 0.1 * f64::from(k);
        let gray = GrayImage::from_fn(12, 24, |_, y| {
            let inside = (edge_y - (f64::from(y) - 0.5)).clamp(0.0, 1.0);
            Luma([(50.0 + 150.0 * inside).round() as u8])
        });
        // The last pixel a threshold at mid-grey keeps.
        let last = (0..24u32)
            .filter(|&y| gray.get_pixel(5, y)[0] > 125)
            .max()
            .expect("garment pixels");
        let p = ImagePoint::new(5.0, f64::from(last));
        let down = ImageVector { dx: 0.0, dy: 1.0 };
        let found = p.y + edge_offset_px(&gray, p, down);
        assert!(
            (found - edge_y).abs() <= 0.1,
            "edge at {edge_y}: found {found}"
        );
    }
    // Too faint a step: the mask's edge.
    let flat = GrayImage::from_fn(12, 24, |_, y| Luma([if y <= 10 { 120 } else { 100 }]));
    let p = ImagePoint::new(5.0, 10.0);
    assert_eq!(
        edge_offset_px(&flat, p, ImageVector { dx: 0.0, dy: 1.0 }),
        0.5
    );
}

/// A small sock (26 x 8 px) drawn with its edges blurred as a camera blurs them, tilted by
/// a few degrees: read on the grey profile its sole gives the foot within 1 degree (0.85 at
/// worst), where the whole pixels of its mask gave up to 3.5.
#[test]
fn a_small_sock_s_sole_is_read_to_a_fraction_of_a_pixel() {
    let params = HybridParams::default();
    let mut worst = [0.0f64; 2];
    for tilt_deg in [-7.0, -4.5, -2.0, 1.5, 3.5, 6.0] {
        let (c, s) = (
            f64::to_radians(tilt_deg).cos(),
            f64::to_radians(tilt_deg).sin(),
        );
        // Heel at (10, 20); the sole along (c, s) image-down-positive, 8 px of sock above it.
        let inside = |x: f64, y: f64| {
            let (dx, dy) = (x - 10.0, y - 20.0);
            let along = dx * c + dy * s;
            let up = dx * s - dy * c;
            (0.0..26.0).contains(&along) && (0.0..8.0).contains(&up)
        };
        // Each pixel the share of a 4 x 4 grid of it inside the sock.
        let share = |x: u32, y: u32| {
            let mut n = 0;
            for i in 0..4 {
                for j in 0..4 {
                    let sx = f64::from(x) - 0.375 + 0.25 * f64::from(i);
                    let sy = f64::from(y) - 0.375 + 0.25 * f64::from(j);
                    n += usize::from(inside(sx, sy));
                }
            }
            n as f64 / 16.0
        };
        let gray = GrayImage::from_fn(48, 36, |x, y| {
            Luma([(60.0 + 180.0 * share(x, y)).round() as u8])
        });
        let sock = GrayImage::from_fn(48, 36, |x, y| {
            Luma([if gray.get_pixel(x, y)[0] > 150 { ON } else { 0 }])
        });
        let ankle = Some(ImagePoint::new(12.0, 12.0));
        let shank = Some(ImageVector { dx: 0.0, dy: -1.0 });
        for (k, g) in [None, Some((&gray, &gray))].into_iter().enumerate() {
            let (axis, _) = foot_axis(
                &sock,
                g,
                ankle,
                shank,
                WalkingDirection::LeftToRight,
                None,
                &params,
            )
            .expect("a foot");
            let d = axis.from.to(axis.to);
            let found = d.dy.atan2(d.dx).to_degrees();
            worst[k] = worst[k].max((found - tilt_deg).abs());
        }
    }
    assert!(worst[1] <= 1.0, "on the grey profile: {worst:?}");
    assert!(worst[0] > 3.0 * worst[1], "the mask alone: {worst:?}");
}

/// A sock standing over a box as pale as itself: its mask ends where the box begins, and the
/// "sole" there is the box's top edge. A box under the heel only is left out of the sole's
/// line (taken in, it tilted the foot); a box under the whole sole leaves the foot unmeasured.
#[test]
fn a_sock_over_a_box_as_pale_as_itself_gives_no_false_sole() {
    let params = HybridParams::default();
    // Sock rows 12..20, columns 10..36, over a dark floor; a pale box (222, the sock 230)
    // from row 17 down under columns 10..box_end, where the mask stops at row 17.
    for (box_end, seen) in [(10u32, true), (17, true), (36, false)] {
        let boxed = |x: u32| (10..box_end).contains(&x);
        let gray = GrayImage::from_fn(48, 36, |x, y| {
            let sock = (10..36).contains(&x) && (12..20).contains(&y);
            Luma([if boxed(x) && y >= 17 {
                222
            } else if sock {
                230
            } else if y >= 20 {
                70
            } else {
                60
            }])
        });
        let sock = GrayImage::from_fn(48, 36, |x, y| {
            let bottom = if boxed(x) { 17 } else { 20 };
            let on = (10..36).contains(&x) && (12..bottom).contains(&y);
            Luma([if on { ON } else { 0 }])
        });
        let found = foot_axis(
            &sock,
            Some((&gray, &gray)),
            Some(ImagePoint::new(12.0, 12.0)),
            Some(ImageVector { dx: 0.0, dy: -1.0 }),
            WalkingDirection::LeftToRight,
            None,
            &params,
        );
        assert_eq!(found.is_some(), seen, "box under columns 10..{box_end}");
        if let Some((axis, _)) = found {
            let d = axis.from.to(axis.to);
            let tilt_deg = d.dy.atan2(d.dx).to_degrees();
            assert!(
                tilt_deg.abs() < 1.0,
                "box to {box_end}: {tilt_deg:.2} degrees"
            );
        }
    }
}

/// A sock over a pale green box (218, 234, 226: grey 228, white level 202) under its whole
/// sole, its mask whole: 12 grey levels under the sock's 240, too few to tell the sole's
/// edge from a mask that stops where a box as pale as the sock begins, but 34 in white
/// level. With the white level the foot is found, level, its sole on the edge; on the grey
/// alone it is not measured.
#[test]
fn a_sock_over_a_pale_coloured_box_is_seen_by_its_white_level() {
    let params = HybridParams::default();
    let in_sock = |x: u32, y: u32| (10..36).contains(&x) && (12..20).contains(&y);
    let picture = |sock: u8, under: u8, floor: u8| {
        GrayImage::from_fn(48, 36, move |x, y| {
            Luma([if in_sock(x, y) {
                sock
            } else if (6..40).contains(&x) && y >= 20 {
                under
            } else {
                floor
            }])
        })
    };
    let gray = picture(240, 228, 60);
    let white = picture(236, 202, 0);
    let sock = GrayImage::from_fn(48, 36, |x, y| Luma([if in_sock(x, y) { ON } else { 0 }]));
    let find = |white: &GrayImage| {
        foot_axis(
            &sock,
            Some((&gray, white)),
            Some(ImagePoint::new(12.0, 12.0)),
            Some(ImageVector { dx: 0.0, dy: -1.0 }),
            WalkingDirection::LeftToRight,
            None,
            &params,
        )
    };
    assert!(
        find(&gray).is_none(),
        "on the grey alone the sole is not seen"
    );
    let (axis, _) = find(&white).expect("the sole seen on the white level");
    let d = axis.from.to(axis.to);
    let tilt_deg = d.dy.atan2(d.dx).to_degrees();
    assert!(tilt_deg.abs() < 1.0, "{tilt_deg:.2} degrees");
    // The sole between rows 19 and 20, where the white level crosses its middle.
    assert!(
        (axis.from.y - 19.5).abs() < 0.6,
        "sole at y = {:.2}",
        axis.from.y
    );
}

/// A frame taken at gain `1.25` (or along a line across it) is divided back; saturated pixels
/// are divided too; within 1 % of a unit gain nothing changes.
#[test]
fn a_frame_is_brought_back_to_the_background_s_exposure() {
    let gray = GrayImage::from_fn(100, 4, |x, _| Luma([if x < 50 { 200 } else { 255 }]));
    let back = gray_at_unit_gain(gray.clone(), (1.25, 0.0));
    assert_eq!(back.get_pixel(10, 1)[0], 160);
    assert_eq!(back.get_pixel(60, 1)[0], 204);
    // Gain 1.0 at x = 0 up to 1.5 at x = 100.
    let line = gray_at_unit_gain(gray.clone(), (1.0, 0.005));
    assert_eq!(line.get_pixel(0, 0)[0], 200);
    assert_eq!(line.get_pixel(40, 0)[0], 167);
    assert_eq!(line.get_pixel(99, 0)[0], 171);
    assert_eq!(gray_at_unit_gain(gray.clone(), (1.005, 0.0)), gray);
}

/// White underwear whose top edge, tilted 5.7 deg, passes in front of a white box for 35 of
/// its 60 columns: there the mask's top is the box's level lower side. Only the 25 columns
/// where the edge is seen (dark skin above, 190 levels of step) are the pelvis's; fitted on
/// all, the consensus line is the box's side, 0 deg.
#[test]
fn an_underwear_edge_hidden_by_a_white_box_is_left_out() {
    let (w, h) = (70u32, 50u32);
    let edge_y = |x: u32| 15.0 + 0.1 * f64::from(x);
    let box_bottom = 28u32;
    let gray = GrayImage::from_fn(w, h, |x, y| {
        let under = f64::from(y) >= edge_y(x);
        let in_box = x < 35 && y < box_bottom;
        Luma([if under || in_box { 240 } else { 50 }])
    });
    let white = gray.clone();
    let points: Vec<ImagePoint> = (0..60u32)
        .map(|x| {
            let top = if x < 35 {
                box_bottom
            } else {
                edge_y(x).ceil() as u32
            };
            ImagePoint::new(f64::from(x), f64::from(top))
        })
        .collect();
    let up = ImageVector { dx: 0.0, dy: -1.0 };
    let all = ops::fit_line_consensus(&points, PELVIS_INLIER_PX).expect("line");
    assert!(
        all.direction.dy.abs() < 0.01,
        "the box's side wins on all points"
    );
    let seen = seen_edge(&gray, &white, points, up);
    assert_eq!(seen.len(), 25);
    assert!(seen.iter().all(|p| p.x >= 35.0));
    let line = ops::fit_line_consensus(&seen, PELVIS_INLIER_PX).expect("line");
    let tilt_deg = (line.direction.dy / line.direction.dx).atan().to_degrees();
    assert!(
        (tilt_deg - 0.1f64.atan().to_degrees()).abs() < 0.6,
        "tilt {tilt_deg}"
    );
}
