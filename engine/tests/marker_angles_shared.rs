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
                    let m = compare_curves(ours, &model, 0.0).expect("overlap");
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
