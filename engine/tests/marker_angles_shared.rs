//! Projected 2-D knee (and hip) flexion against the files' own Plug-in-Gait / CGM model
//! angles, on the shared files that store them (`shared/data`). Prints RMSD, r and the mean
//! offset per file; skips when the folder is absent.

use std::path::Path;

use sagitta_engine::compare::events::{leg_events, Side};
use sagitta_engine::compare::marker_angles::{
    marker_angles, model_angle, AngleSource, MarkerAngleParams,
};
use sagitta_engine::compare::metrics::compare_curves;
use sagitta_engine::io::c3d::C3dFile;
use sagitta_engine::kinematics::{Angle, Protocol};

/// Normal-gait files with markers and model angles: PROVENANCE.md's end-to-end references
/// (b) 1–5 and 7, plus the other clean normal trials it describes.
const NORMAL_GAIT: &[&str] = &[
    "c3d_org_samples/sample00_vicon_nexus_cgm24/pyCGM2_lower_limb_CGM24_Walking01.c3d",
    "qualisys_cgm2_uploader/ForMeasurementSectionTest/processed/Gait_CGM2_1.c3d",
    "btkdata/PiG/PiG_Motion3_FF.c3d",
    "c3d_org_samples/sample03/gait-pig.c3d",
    "c3d_org_samples/sample03/gait-pig-nz.c3d",
    "qualisys_cgm2_uploader/WithForceData/processed/Gait_CGM2_1.c3d",
    "btkdata/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "c3d_org_samples/sample23/Vicon_analysis.c3d",
    "btkdata/others/FunctionalWalk.c3d",
];

/// Child, atypical or mis-calibrated files (PROVENANCE.md (b) 7–8): reported, not held to
/// r ≥ 0.95.
const OTHERS: &[&str] = &[
    "c3d_org_samples/sample11/2198928.c3d",
    "c3d_org_samples/sample04/sub_labels.c3d",
    "c3d_org_samples/sample09/PlugInC3D.c3d",
    "qualisys_cgm2_uploader/ClinicalGaitExample/processed/Gait_CGM2_1.c3d",
];

#[test]
fn projected_knee_flexion_tracks_the_model_angles() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    if !dir.is_dir() {
        println!("skipped: no shared data");
        return;
    }
    let mut failures = Vec::new();
    for (files, strict) in [(NORMAL_GAIT, true), (OTHERS, false)] {
        for rel in files {
            let path = dir.join(rel);
            let c3d = C3dFile::read(&path).expect("shared file loads");
            for side in [Side::Right, Side::Left] {
                for (protocol, angle) in [
                    (Protocol::Knee, Angle::KneeFlexion),
                    (Protocol::LowerLimb, Angle::HipFlexion),
                    (Protocol::LowerLimb, Angle::AnkleDorsiflexion),
                ] {
                    let params = MarkerAngleParams {
                        protocol,
                        side,
                        ..MarkerAngleParams::default()
                    };
                    let ours = match marker_angles(&c3d, &path, &params) {
                        Ok(a) => a,
                        Err(e) => {
                            println!("{rel} {side:?} {}: {e}", angle.column());
                            if strict && angle == Angle::KneeFlexion {
                                failures.push(format!("{rel}: {e}"));
                            }
                            continue;
                        }
                    };
                    let ours = &ours
                        .columns
                        .iter()
                        .find(|c| c.angle == angle)
                        .expect("column")
                        .values_deg;
                    let model = model_angle(&c3d, side, angle).expect("model angle present");
                    let Ok(m) = compare_curves(ours, &model, 0.0) else {
                        println!("{rel} {side:?} {}: no common frames", angle.column());
                        continue;
                    };
                    let signed_offset = {
                        let pairs: Vec<f64> = ours
                            .iter()
                            .zip(&model)
                            .filter_map(|(a, b)| Some((*a)? - (*b)?))
                            .collect();
                        pairs.iter().sum::<f64>() / pairs.len().max(1) as f64
                    };
                    println!(
                        "{rel} {side:?} {}: n {} rmsd {:.2} r {:.3} offset(ours-model) {:+.2} deg",
                        angle.column(),
                        m.n,
                        m.rmsd_deg,
                        m.r.unwrap_or(f64::NAN),
                        signed_offset
                    );
                    if strict && angle == Angle::KneeFlexion && m.r.unwrap_or(0.0) < 0.95 {
                        failures.push(format!("{rel} {side:?} knee r {:?}", m.r));
                    }
                }
            }
            // The file's own model angles are readable directly too.
            let model = MarkerAngleParams {
                source: AngleSource::Model,
                ..MarkerAngleParams::default()
            };
            assert!(marker_angles(&c3d, &path, &model).is_ok(), "{rel}");
            let _ = leg_events(&c3d, Side::Right);
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Files with C3D events and heel and toe markers.
const WITH_EVENTS: &[&str] = &[
    "c3d_org_samples/sample00_vicon_nexus_cgm24/pyCGM2_lower_limb_CGM24_Walking01.c3d",
    "qualisys_cgm2_uploader/ForMeasurementSectionTest/processed/Gait_CGM2_1.c3d",
    "qualisys_cgm2_uploader/ClinicalGaitExample/with_events/Gait_CGM2_1.c3d",
    "qualisys_cgm2_uploader/ClinicalGaitExample/with_events/Gait_CGM2_2.c3d",
    "qualisys_cgm2_uploader/WithForceData/processed/Gait_CGM2_1.c3d",
    "btkdata/PiG/PiG_Motion3_FF.c3d",
    "btkdata/PiG/PiG_Motion-FlatFoot-Full.c3d",
    "btkdata/others/FunctionalWalk.c3d",
    "c3d_org_samples/sample32/vicon_zerowire.c3d",
    "c3d_org_samples/sample00_motion_analysis/Walk1.c3d",
];

#[test]
fn marker_events_land_near_the_files_events() {
    use sagitta_engine::compare::events::{marker_events, HeelStrikeMethod, ZeniParams};
    use sagitta_engine::compare::marker_angles::MarkerPreset;

    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    if !dir.is_dir() {
        println!("skipped: no shared data");
        return;
    }
    let (mut hs_diffs, mut to_diffs, mut acc_diffs) = (Vec::new(), Vec::new(), Vec::new());
    for rel in WITH_EVENTS {
        let path = dir.join(rel);
        let c3d = C3dFile::read(&path).expect("shared file loads");
        for side in [Side::Right, Side::Left] {
            let preset =
                MarkerPreset::detect(&c3d, side, Protocol::LowerLimb).expect("a preset fits");
            let ours = marker_events(&c3d, &path, &preset.map(side), ZeniParams::default())
                .expect("events from markers");
            let acc_params = ZeniParams {
                heel_strike: HeelStrikeMethod::HeelAcceleration,
                ..ZeniParams::default()
            };
            let acc = marker_events(&c3d, &path, &preset.map(side), acc_params)
                .expect("events from markers");
            let file = leg_events(&c3d, side);
            for (theirs, mine, diffs) in [
                (&file.heel_strike, &ours.heel_strike, &mut hs_diffs),
                (&file.toe_off, &ours.toe_off, &mut to_diffs),
                (&file.heel_strike, &acc.heel_strike, &mut acc_diffs),
            ] {
                for &t in theirs {
                    // Events the markers cannot show (next to a gap or an end) are skipped:
                    // only the nearest detection within a quarter stride is paired.
                    let nearest = mine
                        .iter()
                        .map(|&m| m as i64 - t as i64)
                        .min_by_key(|d| d.abs())
                        .filter(|d| (d.abs() as f64) < 0.25 * c3d.point_rate_hz);
                    if let Some(d) = nearest {
                        diffs.push(d);
                    }
                }
            }
            println!(
                "{rel} {side:?}: file HS {:?} TO {:?}; markers HS {:?} TO {:?}",
                file.heel_strike, file.toe_off, ours.heel_strike, ours.toe_off
            );
        }
    }
    println!("heel strike diffs {hs_diffs:?}");
    println!("heel strike (acceleration) diffs {acc_diffs:?}");
    println!("toe off diffs {to_diffs:?}");
    let within = |d: &[i64], k: i64| d.iter().filter(|x| x.abs() <= k).count();
    let mean = |d: &[i64]| d.iter().sum::<i64>() as f64 / d.len().max(1) as f64;
    println!(
        "heel strike: {} paired, {} within 2 frames, mean (markers − file) {:+.2} frames",
        hs_diffs.len(),
        within(&hs_diffs, 2),
        mean(&hs_diffs)
    );
    println!(
        "heel strike (acceleration): {} paired, {} within 2 frames, mean (markers − file) {:+.2} frames",
        acc_diffs.len(),
        within(&acc_diffs, 2),
        mean(&acc_diffs)
    );
    println!(
        "toe off: {} paired, {} within 2 frames, mean (markers − file) {:+.2} frames",
        to_diffs.len(),
        within(&to_diffs, 2),
        mean(&to_diffs)
    );
    assert!(hs_diffs.len() >= 20 && to_diffs.len() >= 20);
    // Measured: toe off 47 of 53 within 2 frames; heel strike exact on the Qualisys files
    // (whose events come from the same kinematic method) but 3–11 frames early on the Vicon
    // ones (force-plate or hand-marked events): Zeni's known early heel strike.
    assert!(within(&to_diffs, 2) * 10 >= to_diffs.len() * 8);
    assert!(hs_diffs.iter().all(|d| d.abs() <= 12));
}

#[test]
fn detected_axes_match_the_inventory_on_walking_trials() {
    use sagitta_engine::compare::marker_angles::{detect_sagittal_frame, MarkerPreset};
    use serde_json::Value;

    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    let Ok(text) = std::fs::read_to_string(dir.join("_derived/c3d_inventory.json")) else {
        println!("skipped: no shared data");
        return;
    };
    let inventory: Vec<Value> = serde_json::from_str(&text).expect("inventory is JSON");
    let (mut checked, mut mismatches) = (0, Vec::new());
    for entry in &inventory {
        let rel = entry["file"]
            .as_str()
            .unwrap_or("")
            .trim_start_matches("./");
        let progression = entry["progression_axis"].as_str().unwrap_or("-");
        let speed = entry["mean_speed_m_s"].as_f64().unwrap_or(0.0);
        // Walking trials only: static trials have no progression.
        if progression == "-" || !(0.3..3.0).contains(&speed) {
            continue;
        }
        // sample28's inventory entries come from ezc3d's misaligned read of the data (see
        // tests/c3d_shared.rs, EZC3D_LAYOUT_MISREADS): its axes there are not evidence.
        if rel.starts_with("c3d_org_samples/sample28/") {
            continue;
        }
        let path = dir.join(rel);
        let c3d = C3dFile::read(&path).expect("loads");
        let Some(preset) = MarkerPreset::detect(&c3d, Side::Right, Protocol::LowerLimb) else {
            println!("{rel}: no preset");
            continue;
        };
        let Ok(frame) = detect_sagittal_frame(&c3d, &preset.map(Side::Right), &path) else {
            println!("{rel}: axes not detected with {preset:?}");
            continue;
        };
        checked += 1;
        let vertical = entry["vertical_axis_guess"].as_str().unwrap_or("");
        let up = frame.up.name();
        println!(
            "{rel}: {preset:?} forward {} (inventory {progression}), up {up} (inventory {vertical})",
            frame.forward.name()
        );
        if frame.forward.name() != progression || !up.starts_with(vertical) {
            mismatches.push(format!("{rel}: {} / {up}", frame.forward.name()));
        }
    }
    println!("{checked} walking trials checked");
    assert!(checked >= 20, "only {checked} trials had mappable markers");
    assert!(mismatches.is_empty(), "{mismatches:#?}");
}
