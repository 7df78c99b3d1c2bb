//! Report tests on synthetic trials whose curves are the normative means themselves.

use std::path::Path;

use super::normative::{Normative, SpeedClass};
use super::*;

pub(crate) const FPS: f64 = 60.0;
/// Frames per gait cycle (1 s at 60 fps).
pub(crate) const CYCLE_FRAMES: usize = 60;

/// A session with one right `lower-limb` trial (3 cycles, strikes at 10, 70, 130, 190, toe
/// off at 59 % of each) and one left trial whose knee is 5° more flexed, scaled at 2 mm/px.
pub(crate) fn session_json() -> String {
    let trial = |name: &str, side: &str| {
        format!(
            r#"{{"name": "{name}", "video": "{name}.mp4", "fps": 60, "protocol": "lower-limb",
            "side": "{side}", "direction": "left-to-right", "reference_frame": 10,
            "events": {{"heel_strike": [10, 70, 130, 190], "toe_off": [45, 105, 165]}}}}"#
        )
    };
    format!(
        r#"{{"format": "sagitta-session", "version": 1,
        "subject": {{"id": "P01-SECRET", "age_years": 9, "notes": "lives at 3 Elm Street"}},
        "anthropometrics_mm": {{"m1_hip_to_condyle": 380, "m2_condyle_to_sock": 400}},
        "calibration": {{"kind": "scale", "mm_per_px": 2.0}},
        "session_date": "2026-12-14",
        "trials": [{}, {}]}}"#,
        trial("walk01", "right"),
        trial("walk02", "left")
    )
}

/// Rows following the free-speed normative mean of each angle, cycle after cycle, plus
/// `knee_offset_deg` on the knee; frame 100 has no knee value (a gap).
pub(crate) fn rows(knee_offset_deg: f64) -> Vec<FrameAngles> {
    rows_spread(knee_offset_deg, 0.0)
}

/// As [`rows`], with the knee of the cycles starting at 10, 70 and 130 moved by
/// −`spread_deg`, 0 and +`spread_deg` (so the mean offset stays `knee_offset_deg`).
pub(crate) fn rows_spread(knee_offset_deg: f64, spread_deg: f64) -> Vec<FrameAngles> {
    let norm = Normative::schwartz_2008().expect("embedded");
    let free = norm.class(SpeedClass::Free).expect("free");
    let at = |angle: Angle, frame: usize| {
        let phase = ((frame + CYCLE_FRAMES - 10) % CYCLE_FRAMES) as f64 / CYCLE_FRAMES as f64;
        free.curves[&angle].at(100.0 * phase).map(|(m, _)| m)
    };
    (0..200)
        .map(|frame| FrameAngles {
            frame,
            time_s: frame as f64 / FPS,
            angles_deg: vec![
                at(Angle::HipFlexion, frame),
                (frame != 100)
                    .then(|| {
                        let cycle = (frame as f64 - 10.0).div_euclid(CYCLE_FRAMES as f64);
                        let spread = spread_deg * (cycle - 1.0).clamp(-1.0, 1.0);
                        at(Angle::KneeFlexion, frame).map(|v| v + knee_offset_deg + spread)
                    })
                    .flatten(),
                at(Angle::AnkleDorsiflexion, frame),
            ],
            quality: 0.9,
        })
        .collect()
}

/// A foot that advances 600 px per cycle (1.2 m at 2 mm/px).
pub(crate) fn leg_x() -> Vec<(usize, f64)> {
    (0..200).map(|f| (f, 100.0 + 10.0 * f as f64)).collect()
}

pub(crate) fn input() -> ReportInput {
    let session =
        Session::from_json_str(&session_json(), Path::new("/tmp/s.sagitta.json")).expect("valid");
    let trials = vec![
        TrialResults {
            trial: session.trials[0].clone(),
            rows: rows(0.0),
            metrics: None,
            marker_based: Some(rows(2.0)),
            leg_x_px: leg_x(),
        },
        TrialResults {
            trial: session.trials[1].clone(),
            rows: rows_spread(5.0, 3.0),
            metrics: None,
            marker_based: None,
            leg_x_px: leg_x(),
        },
    ];
    ReportInput::from_session(&session, trials)
}

#[test]
fn analysis_of_normative_curves_scores_zero_and_an_offset_scores_the_offset() {
    let norm = Normative::schwartz_2008().expect("embedded");
    let a = analyse(&input(), &norm, Some(SpeedClass::Free));
    assert_eq!(a.speed_class, SpeedClass::Free);
    assert_eq!(a.panels.len(), 3);
    let knee = a
        .panels
        .iter()
        .find(|p| p.angle == Angle::KneeFlexion)
        .expect("knee panel");
    assert_eq!(knee.sides.len(), 2);
    let right = knee
        .sides
        .iter()
        .find(|s| s.side == Side::Right)
        .expect("right");
    assert_eq!(right.cycles.len(), 3);
    // The mean curve equals the normative mean up to sampling the 2 % table at 60 frames
    // per cycle and back (linear interpolation of a smooth curve: well under 0.5°).
    let gvs = right.variable_score_deg.expect("score").mean;
    assert!(gvs < 0.5, "{gvs}");
    let left = knee
        .sides
        .iter()
        .find(|s| s.side == Side::Left)
        .expect("left");
    // Cycles 2°, 5° and 8° above the norm: variable scores ≈ 2, 5, 8, mean 5, SD 3.
    let gvs_left = left.variable_score_deg.expect("score");
    assert!((gvs_left.mean - 5.0).abs() < 0.5, "{gvs_left:?}");
    assert!((gvs_left.sd - 3.0).abs() < 0.5, "{gvs_left:?}");
    // Point-by-point SD over the three left cycles: exactly 3° (values −3, 0, +3 around
    // the mean), away from the gap.
    let sd = left.mean[20].expect("three cycles").sd;
    assert!((sd - 3.0).abs() < 1e-9, "{sd}");
    // The gap at frame 100 (cycle 2, 50 %) is kept as a gap, never a made-up value.
    let c2 = &right.cycles[1].cycle;
    assert_eq!(c2.start_frame, 70);
    assert!(c2.values_deg[50].is_none());
    // Toe off at frame 45 of the cycle 10 → 70: 35 / 60 = 58.3 %.
    let to = right.toe_off_percent.expect("toe off");
    assert!((to.mean - 100.0 * 35.0 / 60.0).abs() < 1e-9);
    // Peak knee flexion of the normative mean (59.1° at 72 %), found in the right cycles.
    let max = right.values.max_deg.expect("max");
    assert!((max.mean - 59.13).abs() < 0.3, "{}", max.mean);
    // Marker-based curve present for the right trial only: 2° above the markerless one.
    assert!(!right.marker_mean.is_empty());
    assert!(left.marker_mean.is_empty());
    let d = right.marker_mean[20].expect("mb").mean - right.mean[20].expect("ml").mean;
    assert!((d - 2.0).abs() < 1e-9);

    // Time–distance: 3 strides of 1 s, stance 35/60, 1.2 m, 1.2 m/s, cadence 120.
    let td = a
        .time_distance
        .iter()
        .find(|t| t.side == Side::Right)
        .expect("right");
    assert_eq!(td.strides, 3);
    assert!((td.stride_time_s.expect("t").mean - 1.0).abs() < 1e-9);
    assert!((td.stance_percent.expect("st").mean - 100.0 * 35.0 / 60.0).abs() < 1e-9);
    assert!((td.stride_length_m.expect("len").mean - 1.2).abs() < 1e-9);
    assert!((td.speed_m_per_s.expect("v").mean - 1.2).abs() < 1e-9);
    assert!((td.cadence_steps_per_min.expect("c").mean - 120.0).abs() < 1e-9);

    // Profile score: right ≈ 0; left = RMS(≈0, 5, ≈0) = 5/√3.
    let right_ps = a
        .profile_scores
        .iter()
        .find(|p| p.side == Side::Right)
        .expect("r");
    assert!(right_ps.profile_score_deg.expect("gps") < 0.5);
    let left_ps = a
        .profile_scores
        .iter()
        .find(|p| p.side == Side::Left)
        .expect("l");
    let want = 5.0 / 3f64.sqrt();
    assert!((left_ps.profile_score_deg.expect("gps") - want).abs() < 0.3);
}

#[test]
fn speed_class_is_chosen_from_the_dimensionless_speed() {
    // 1.2 m/s, leg 0.78 m: 1.2 / sqrt(9.81 × 0.78) = 0.434 → free.
    let norm = Normative::schwartz_2008().expect("embedded");
    let a = analyse(&input(), &norm, None);
    assert_eq!(a.speed_class, SpeedClass::Free);
    assert!(
        a.speed_class_reason.contains("0.43"),
        "{}",
        a.speed_class_reason
    );
    let mut slow = input();
    for t in &mut slow.trials {
        // The foot advances 300 px per cycle: 0.6 m/s → 0.217 → very slow.
        t.leg_x_px = (0..200).map(|f| (f, 5.0 * f as f64)).collect();
    }
    assert_eq!(
        analyse(&slow, &norm, None).speed_class,
        SpeedClass::VerySlow
    );
}

fn all_text(l: &pdf::Layout) -> String {
    l.pages
        .iter()
        .flatten()
        .filter_map(|op| match op {
            pdf::Op::Text { text, .. } => Some(text.as_str()),
            _ => None,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_layout_names_the_subject_unless_pseudonymised() {
    let input = input();
    let norm = Normative::schwartz_2008().expect("embedded");
    let analysis = analyse(&input, &norm, None);
    let named = all_text(&pdf::layout(&input, &ReportOptions::default(), &analysis));
    assert!(named.contains("P01-SECRET"));
    assert!(named.contains("Schwartz"));
    assert!(named.contains("ADAPTATION"));
    let options = ReportOptions {
        pseudonymise: true,
        pseudonym: Some("Child A".into()),
        ..ReportOptions::default()
    };
    let anon = all_text(&pdf::layout(&input, &options, &analysis));
    assert!(!anon.contains("P01"), "the ID leaked");
    assert!(!anon.contains("Elm Street"), "the notes leaked");
    assert!(anon.contains("Child A"));
    let pdf = report_pdf(&input, &options).expect("pdf");
    // The title in the document metadata carries the pseudonym, not the ID.
    assert!(!String::from_utf8_lossy(&pdf).contains("P01"));
}

/// Every page of the PDF, as `pdftoppm` renders it, when poppler is installed.
#[test]
fn a_valid_a4_pdf_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = std::env::var_os("SAGITTA_REPORT_OUT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| dir.path().join("report.pdf"));
    write_report(&input(), &ReportOptions::default(), &out).expect("report written");
    let bytes = std::fs::read(&out).expect("read back");
    assert!(bytes.starts_with(b"%PDF-1."));
    let tail = String::from_utf8_lossy(&bytes[bytes.len().saturating_sub(64)..]).to_string();
    assert!(tail.trim_end().ends_with("%%EOF"), "{tail}");
    let text = String::from_utf8_lossy(&bytes);
    assert!(
        text.contains("MediaBox[0 0 595.28 841.89]")
            || text.contains("MediaBox [0 0 595.28 841.89]")
    );
    assert!(text.contains("/FontFile2"), "font not embedded");
    assert!(bytes.len() < 400_000, "{} bytes", bytes.len());
    // Cross-check with poppler when it is installed.
    if let Ok(o) = std::process::Command::new("pdfinfo").arg(&out).output() {
        let info = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "pdfinfo failed: {info}");
        assert!(info.contains("595.28 x 841.89"), "{info}");
    }
}

#[test]
fn the_loader_reads_a_results_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let session_path = dir.path().join("s.sagitta.json");
    std::fs::write(&session_path, session_json()).expect("write session");
    let results = dir.path().join("out");
    let trial_dir = results.join("walk01");
    std::fs::create_dir_all(&trial_dir).expect("mkdir");
    let csv = crate::io::results::angles_csv(Protocol::LowerLimb, &rows(0.0));
    std::fs::write(trial_dir.join("angles.csv"), csv).expect("write angles");
    let metrics = r#"{"format": "sagitta-metrics", "version": 1, "trial": "walk01",
        "sync_method": "cross-correlation", "filter": null,
        "angles": {"knee_flexion_deg": {"delta": 1.5, "rmsd": 2.25, "r": 0.97, "n": 180, "sync_offset_s": 0.35}},
        "variability": {"knee_flexion_deg": {"rmsd_v_max": 1.1, "delta_v_max": 0.8, "trials": 2}}}"#;
    std::fs::write(trial_dir.join("metrics.json"), metrics).expect("write metrics");
    let mut tracking = String::from("frame,patch,segment,role,x,y,angle_deg,score,active\n");
    for f in 0..200 {
        tracking.push_str(&format!(
            "{f},0,foot,main,{:.3},400,0,0.95,1\n{f},1,thigh,main,999,300,0,0.9,1\n",
            100.0 + 10.0 * f as f64
        ));
    }
    std::fs::write(trial_dir.join("tracking.csv"), tracking).expect("write tracking");

    let input = load_report_input(&session_path, &results).expect("loaded");
    assert_eq!(input.trials.len(), 1, "walk02 has no results");
    assert!(input.warnings.iter().any(|w| w.contains("walk02")));
    let t = &input.trials[0];
    assert_eq!(t.rows.len(), 200);
    assert_eq!(t.rows[100].angles_deg[1], None);
    let m = t.metrics.as_ref().expect("metrics");
    assert_eq!(m.angles["knee_flexion_deg"].rmsd_deg, 2.25);
    assert_eq!(m.variability["knee_flexion_deg"].rmsd_v_max_deg, 1.1);
    assert_eq!(t.leg_x_px[10], (10, 200.0));
    assert_eq!(input.session_date.as_deref(), Some("2026-12-14"));
    let out = std::env::var_os("SAGITTA_REPORT_OUT_LOADED")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| dir.path().join("report.pdf"));
    let options = ReportOptions {
        pseudonymise: true,
        ..ReportOptions::default()
    };
    write_report(&input, &options, &out).expect("written");
    assert!(std::fs::metadata(&out).expect("exists").len() > 1000);

    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    assert!(matches!(
        load_report_input(&session_path, &empty),
        Err(ReportError::NoResults { .. })
    ));
}

#[test]
fn a_malformed_angles_table_names_the_line() {
    let err = parse_angles_table(
        "frame,time_s,knee_flexion_deg,quality\n0,0,12.5,1\n1,0.1,abc,1\n",
        Protocol::Knee,
        None,
        Path::new("a.csv"),
    )
    .expect_err("bad cell");
    assert!(matches!(err, ReportError::Table { line: 3, .. }), "{err}");
}

#[test]
fn ankle_foot_trials_are_normalised_over_stance_against_the_stance_part_of_the_norm() {
    let json = r#"{"format": "sagitta-session", "version": 1,
        "trials": [{"name": "af01", "video": "af01.mp4", "fps": 60, "protocol": "ankle-foot",
        "side": "left", "direction": "right-to-left", "reference_frame": 10,
        "events": {"heel_strike": [10, 70], "toe_off": [46]}}]}"#;
    let session = Session::from_json_str(json, Path::new("/tmp/af.sagitta.json")).expect("valid");
    // Ankle: a ramp from −5° at heel strike to +10° at toe off; forefoot constant 3°.
    let rows: Vec<FrameAngles> = (0..80)
        .map(|f| FrameAngles {
            frame: f,
            time_s: f as f64 / FPS,
            angles_deg: vec![Some(-5.0 + 15.0 * (f as f64 - 10.0) / 36.0), Some(3.0)],
            quality: 1.0,
        })
        .collect();
    let input = ReportInput::from_session(
        &session,
        vec![TrialResults {
            trial: session.trials[0].clone(),
            rows,
            metrics: None,
            marker_based: None,
            leg_x_px: Vec::new(),
        }],
    );
    let norm = Normative::schwartz_2008().expect("embedded");
    let a = analyse(&input, &norm, Some(SpeedClass::Free));
    assert_eq!(a.panels.len(), 2);
    let ankle = &a.panels[0];
    assert_eq!(
        (ankle.angle, ankle.phase),
        (Angle::AnkleDorsiflexion, Phase::Stance)
    );
    // The norm over stance ends at the free-speed foot off (59 % of the cycle).
    let n = ankle.norm.as_ref().expect("norm");
    let free = norm.class(SpeedClass::Free).expect("free");
    let want = free.curves[&Angle::AnkleDorsiflexion]
        .at(59.0)
        .expect("in")
        .0;
    assert!((n.at(100.0).expect("in").0 - want).abs() < 1e-12);
    assert_eq!(ankle.norm_toe_off_percent, None);
    let side = &ankle.sides[0];
    let v = side.values;
    assert!((v.initial_contact_deg.expect("ic").mean + 5.0).abs() < 1e-9);
    assert!((v.toe_off_deg.expect("to").mean - 10.0).abs() < 1e-9);
    assert!((v.rom_deg.expect("rom").mean - 15.0).abs() < 1e-9);
    assert_eq!(v.swing_max_deg, None);
    // Forefoot: no normative data, no score; no cycle-phase panel, so no profile score.
    assert!(a.panels[1].norm.is_none());
    assert!(a.profile_scores.is_empty());
    let pdf = report_pdf(&input, &ReportOptions::default()).expect("pdf");
    assert!(pdf.starts_with(b"%PDF-"));
    if let Some(out) = std::env::var_os("SAGITTA_REPORT_OUT_AF") {
        std::fs::write(out, &pdf).expect("write");
    }
}
