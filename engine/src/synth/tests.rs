use super::*;
use crate::report::normative::{Normative, SpeedClass};

fn normal_gait(frames: usize, crouch: f64) -> Vec<GaitFrame> {
    gait::normative_gait(
        &BodyDims::default(),
        60.0,
        frames,
        1.1,
        1200.0,
        Crouch { knee_deg: crouch },
    )
    .expect("embedded normative data")
}

#[test]
fn the_truth_is_the_normative_knee_curve_plus_the_crouch() {
    let norm = Normative::schwartz_2008().expect("normative");
    let knee = &norm.class(SpeedClass::Free).expect("free").curves[&Angle::KneeFlexion];
    for crouch in [0.0, 20.0] {
        let gait = normal_gait(70, crouch);
        let trial = render_trial(&gait, 60.0, &SceneParams::default()).expect("render");
        for f in trial.frame_range.0..=trial.frame_range.1 {
            let pct = 100.0 * (f as f64 / 60.0) / 1.1;
            let want = knee.at(pct % 100.0).expect("in range").0 + crouch;
            let got = trial.truth_deg[f][0];
            assert!((got - want).abs() < 1e-6, "frame {f}: {got} vs {want}");
        }
    }
}

#[test]
fn both_directions_give_the_same_truth_and_mirrored_pictures() {
    let gait = normal_gait(70, 0.0);
    let right = render_trial(&gait, 60.0, &SceneParams::default()).expect("render");
    let left = render_trial(
        &gait,
        60.0,
        &SceneParams {
            direction: WalkingDirection::RightToLeft,
            ..SceneParams::default()
        },
    )
    .expect("render");
    assert_eq!(right.frame_range, left.frame_range);
    for f in right.frame_range.0..=right.frame_range.1 {
        assert!((right.truth_deg[f][0] - left.truth_deg[f][0]).abs() < 1e-9);
    }
    let f = right.reference_frame;
    let (a, b) = (&right.frames[f], &left.frames[f]);
    let w = a.width();
    let mut diff = 0u64;
    for y in 0..a.height() {
        for x in 0..w {
            let p = a.get_pixel(x, y).0;
            let q = b.get_pixel(w - 1 - x, y).0;
            diff += (0..3).map(|c| u64::from(p[c].abs_diff(q[c]))).sum::<u64>();
        }
    }
    let mean = diff as f64 / f64::from(w * a.height() * 3);
    assert!(
        mean < 2.0,
        "mirror images differ by {mean} grey levels on average"
    );
}

#[test]
fn the_leg_is_drawn_where_its_landmarks_are_and_patches_sit_on_it() {
    let gait = normal_gait(70, 0.0);
    let scene = SceneParams {
        protocol: Protocol::LowerLimb,
        mm_per_px: 2.5,
        ..SceneParams::default()
    };
    let trial = render_trial(&gait, 60.0, &scene).expect("render");
    let f = trial.reference_frame;
    let img = &trial.frames[f];
    let l = &trial.landmarks[f];
    let bg = trial.frames[f].get_pixel(2, 2).0;
    // The middle of the thigh is trousers, not wall.
    let (gt, le) = (l["GT"], l["LE"]);
    let mid = img
        .get_pixel(((gt.x + le.x) / 2.0) as u32, ((gt.y + le.y) / 2.0) as u32)
        .0;
    assert!(
        (0..3)
            .map(|c| i32::from(mid[c]) - i32::from(bg[c]))
            .map(i32::abs)
            .sum::<i32>()
            > 60,
        "thigh {mid:?} vs wall {bg:?}"
    );
    // Every segment of the protocol has a patch, and its centre is on the subject.
    for axis in Protocol::LowerLimb.axes() {
        let p: Vec<_> = trial
            .patches
            .iter()
            .filter(|p| p.segment == axis.segment)
            .collect();
        assert!(!p.is_empty(), "no patch on {:?}", axis.segment);
        for patch in p {
            let c = img
                .get_pixel(patch.center.x as u32, patch.center.y as u32)
                .0;
            assert!(
                (0..3)
                    .map(|k| i32::from(c[k]) - i32::from(bg[k]))
                    .map(i32::abs)
                    .sum::<i32>()
                    > 30,
                "{:?} patch centre on the wall",
                axis.segment
            );
        }
    }
    assert!(trial.frame_range.0 <= f && f <= trial.frame_range.1);
}

#[test]
fn scores_are_zero_for_the_truth_and_see_an_offset() {
    let gait = normal_gait(70, 0.0);
    let trial = render_trial(&gait, 60.0, &SceneParams::default()).expect("render");
    let (a, b) = trial.frame_range;
    let exact: Vec<Vec<Option<f64>>> = (a..=b).map(|f| vec![Some(trial.truth_deg[f][0])]).collect();
    let s = score_angles(&trial, &exact)[0];
    assert!(s.rmsd_deg < 1e-9 && s.delta_deg < 1e-9 && (s.coverage - 1.0).abs() < 1e-12);
    let mut shifted: Vec<Vec<Option<f64>>> = (a..=b)
        .map(|f| vec![Some(trial.truth_deg[f][0] + 2.0)])
        .collect();
    shifted[0][0] = None;
    let s = score_angles(&trial, &shifted)[0];
    assert!(s.rmsd_deg < 1e-9 && (s.delta_deg - 2.0).abs() < 1e-9);
    assert!((s.coverage - (b - a) as f64 / (b - a + 1) as f64).abs() < 1e-12);
}

/// With the arm hanging over the hip and thigh in the reference frame, the operator's patches
/// lie clear of it: no skin under any of them, and the pelvis, whose middle the arm covers,
/// gets its patches on the sides that are clear (here only in front).
#[test]
fn the_operator_s_patches_keep_clear_of_the_arm() {
    let gait = normal_gait(70, 0.0);
    let scene = SceneParams {
        protocol: Protocol::LowerLimb,
        mm_per_px: 3.0,
        arm: true,
        ..SceneParams::default()
    };
    let trial = render_trial(&gait, 60.0, &scene).expect("render");
    let frame = &trial.frames[trial.reference_frame];
    let roles: Vec<PatchRole> = trial
        .patches
        .iter()
        .filter(|p| p.segment == Segment::Pelvis)
        .map(|p| p.role)
        .collect();
    assert!(
        !roles.is_empty() && !roles.contains(&PatchRole::Main),
        "the arm covers the pelvis's middle: {roles:?}"
    );
    for p in &trial.patches {
        let pose = Pose {
            center: p.center,
            angle_deg: p.angle_deg,
        };
        let (hw, hh) = (f64::from(p.size[0]) / 2.0, f64::from(p.size[1]) / 2.0);
        for i in -2..=2 {
            for j in -2..=2 {
                let q = pose.point_at(hw * f64::from(i) / 2.0, hh * f64::from(j) / 2.0);
                let [r, _, b] = frame.get_pixel(q.x.round() as u32, q.y.round() as u32).0;
                assert!(
                    f64::from(r) - f64::from(b) < 40.0,
                    "{:?} {:?} at ({:.0}, {:.0}): skin {:?}",
                    p.segment,
                    p.role,
                    q.x,
                    q.y,
                    [r, b]
                );
            }
        }
    }
}
