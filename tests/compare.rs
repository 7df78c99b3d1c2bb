//! `sagitta run` against a marker-based reference, end to end: a rendered leg whose knee
//! follows a known curve (a chirp, or a real C3D trial's knee), tracked, compared, and the
//! results read back (`metrics.json`, `reference_angles.csv`, `events.json`,
//! `metrics_summary.json`), then `sagitta report` made from them.

mod common;

use std::path::Path;

use common::{read_json, render_leg, sagitta, stderr, trial_json, write_session};

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Knee flexion of the test, degrees: a chirp (no period, so the alignment is unambiguous).
fn chirp_knee(t: f64) -> f64 {
    30.0 + 12.0 * (2.0 * std::f64::consts::PI * (0.4 * t + 0.25 * t * t)).sin()
}

#[test]
fn run_writes_metrics_reference_events_and_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fps = 50.0;
    let frames = 80;
    let knee: Vec<f64> = (0..frames).map(|f| chirp_knee(f as f64 / fps)).collect();
    render_leg(&dir.path().join("frames"), &knee);
    // Marker-based clock: video time + 0.3 s. Trial 1's reference is the knee + 2°, trial
    // 2's the knee + 3° (1° more than trial 1's, so delta_v_max = 1).
    for (file, extra) in [("mb1.csv", 2.0), ("mb2.csv", 3.0)] {
        let mut csv = String::from("time_s,knee_flexion_deg,quality_note\n");
        for i in 0..250 {
            let t = i as f64 / 100.0;
            csv.push_str(&format!("{t:.2},{:.6},x\n", chirp_knee(t - 0.3) + extra));
        }
        std::fs::write(dir.path().join(file), csv).expect("write csv");
    }
    let mut t1 = trial_json(
        "walk01",
        fps,
        knee[0],
        serde_json::json!({ "kind": "csv", "path": "mb1.csv" }),
    );
    t1["events"] = serde_json::json!({ "heel_strike": [5, 40, 75], "toe_off": [27, 62] });
    let mut t2 = trial_json(
        "walk02",
        fps,
        knee[0],
        serde_json::json!({ "kind": "csv", "path": "mb2.csv", "sync": { "mb_time_at_frame0_s": 0.3 } }),
    );
    t2["events"] = t1["events"].clone();
    let mut t3 = trial_json("walk03", fps, knee[0], serde_json::Value::Null);
    t3.as_object_mut().expect("object").remove("reference");
    let session = write_session(dir.path(), vec![t1, t2, t3]);
    let out = dir.path().join("out");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = stderr(&o);
    println!("{log}");

    // Trial 1: aligned automatically.
    let m1 = read_json(&out.join("walk01/metrics.json"));
    assert_eq!(m1["sync_method"], "cross-correlation", "{m1}");
    assert_eq!(m1["filter"]["kind"], "butterworth-zero-lag");
    assert_eq!(num(&m1["filter"]["cutoff_hz"]), 6.0);
    let k1 = &m1["angles"]["knee_flexion_deg"];
    assert!(
        (num(&k1["sync_offset_s"]) - 0.3).abs() < 0.005,
        "{k1}\n{log}"
    );
    assert!((num(&k1["delta"]) - 2.0).abs() < 0.3, "{k1}");
    assert!(num(&k1["rmsd"]) < 0.6, "{k1}");
    assert!(num(&k1["r"]) > 0.995, "{k1}");
    assert!(k1["n"].as_u64().expect("n") >= 75, "{k1}");

    // Trial 2: the session's offset.
    let m2 = read_json(&out.join("walk02/metrics.json"));
    assert_eq!(m2["sync_method"], "session");
    let k2 = &m2["angles"]["knee_flexion_deg"];
    assert_eq!(num(&k2["sync_offset_s"]), 0.3);
    assert!((num(&k2["delta"]) - 3.0).abs() < 0.3, "{k2}");

    // The resampled reference at the video frames: frame 20 (0.4 s) ↔ mb 0.7 s = knee(0.4) + 3.
    let text = std::fs::read_to_string(out.join("walk02/reference_angles.csv")).expect("csv");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,time_s,knee_flexion_deg"));
    let row20: Vec<&str> = lines.nth(20).expect("row 20").split(',').collect();
    assert_eq!(row20[0], "20");
    let v: f64 = row20[2].parse().expect("value");
    // Filtered at 6 Hz: the chirp (≤ 1 Hz here) keeps > 99 % of its amplitude.
    assert!((v - (chirp_knee(0.4) + 3.0)).abs() < 0.15, "{v}");

    // Across trials 1 and 2 (same protocol, direction, leg, events): their marker-based
    // curves differ by 1° plus trial 1's alignment error.
    let summary = read_json(&out.join("metrics_summary.json"));
    assert_eq!(summary["subject"], "P01");
    let g = &summary["groups"][0];
    assert_eq!(g["trials"], serde_json::json!(["walk01", "walk02"]));
    assert_eq!(g["phase"], "cycle");
    let v = &g["angles"]["knee_flexion_deg"];
    assert!((num(&v["delta_v_max"]) - 1.0).abs() < 0.05, "{v}");
    assert!(num(&v["rmsd_v_max"]) < 0.2, "{v}");
    assert_eq!(
        read_json(&out.join("walk01/metrics.json"))["variability"]["knee_flexion_deg"],
        *v,
        "metrics.json carries its group's variability"
    );

    // Trial 3 has no reference: no metrics.json, but events from the tracked foot. The
    // ankle (LM) is furthest ahead of the thigh (GT) where the knee is least flexed (chirp
    // phase 0.75: t = 1.108 s, frame 55.4) and furthest behind where it is most flexed
    // (phase 0.25: t = 0.481 s, frame 24.0).
    assert!(!out.join("walk03/metrics.json").exists());
    let e3 = read_json(&out.join("walk03/events.json"));
    let tracked = &e3["tracked_foot"];
    assert_eq!(tracked["method"], "zeni-2008", "{e3}");
    assert_eq!(tracked["proximal"], "GT");
    let hs: Vec<u64> = tracked["heel_strike"]
        .as_array()
        .expect("array")
        .iter()
        .filter_map(serde_json::Value::as_u64)
        .collect();
    let to: Vec<u64> = tracked["toe_off"]
        .as_array()
        .expect("array")
        .iter()
        .filter_map(serde_json::Value::as_u64)
        .collect();
    assert!(hs.len() == 1 && hs[0].abs_diff(55) <= 1, "{e3}");
    assert!(to.len() == 1 && to[0].abs_diff(24) <= 1, "{e3}");
    assert!(e3["used"].is_null(), "one heel strike makes no cycle: {e3}");
    // Trial 1's session events are the ones used.
    let e1 = read_json(&out.join("walk01/events.json"));
    assert_eq!(e1["used"], "session");
    assert_eq!(e1["heel_strike"], serde_json::json!([5, 40, 75]));

    // The report is made from these results (marker-based curve overlaid, statistics).
    let pdf = dir.path().join("report.pdf");
    let o = sagitta(&[
        "report",
        session.to_str().expect("utf8"),
        "--results",
        out.to_str().expect("utf8"),
        "--out",
        pdf.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&pdf).expect("pdf");
    assert!(bytes.starts_with(b"%PDF"));
    // SAGITTA_TEST_KEEP=DIR keeps the report for a look (pdftoppm).
    if let Ok(keep) = std::env::var("SAGITTA_TEST_KEEP") {
        std::fs::create_dir_all(&keep).expect("mkdir");
        std::fs::copy(&pdf, Path::new(&keep).join("compare_report.pdf")).expect("keep");
    }
}

#[test]
fn run_against_a_shared_c3d_trial() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let c3d_path = data.join("qualisys_cgm2_uploader/WithForceData/processed/Gait_CGM2_1.c3d");
    if !c3d_path.is_file() {
        println!("skipped: no shared data");
        return;
    }
    use sagitta_engine::compare::marker_angles::{marker_angles, MarkerAngleParams};
    use sagitta_engine::compare::resample::value_at;
    use sagitta_engine::io::c3d::C3dFile;
    use sagitta_engine::kinematics::Angle;
    let c3d = C3dFile::read(&c3d_path).expect("shared file loads");
    let mb = marker_angles(&c3d, &c3d_path, &MarkerAngleParams::default()).expect("angles");
    let curve = mb.curve(Angle::KneeFlexion).expect("knee");
    // One second of video at 100 fps from where every marker-based value is present,
    // the knee rendered as the markers say; the session gives the offset.
    let fps = 100.0;
    let frames = 100;
    // Start at 1.5 s or later, so that the offset is not zero.
    let offset_s = (150..curve.values.len())
        .map(|i| i as f64 / curve.rate_hz)
        .find(|&t0| (0..frames).all(|f| value_at(&curve, t0 + f as f64 / fps).is_some()))
        .expect("a covered second");
    let knee: Vec<f64> = (0..frames)
        .map(|f| value_at(&curve, offset_s + f as f64 / fps).expect("covered"))
        .collect();
    let dir = tempfile::tempdir().expect("tempdir");
    render_leg(&dir.path().join("frames"), &knee);
    std::fs::copy(&c3d_path, dir.path().join("trial.c3d")).expect("copy c3d");
    let trial = trial_json(
        "gait1",
        fps,
        knee[0],
        serde_json::json!({
            "kind": "c3d", "path": "trial.c3d",
            "markers": { "GT": "RTHI", "LE": "RKNE", "HF": "RKNE", "LM": "RANK" },
            "sync": { "mb_time_at_frame0_s": offset_s }
        }),
    );
    let session = write_session(dir.path(), vec![trial]);
    let out = dir.path().join("out");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = read_json(&out.join("gait1/metrics.json"));
    let k = &m["angles"]["knee_flexion_deg"];
    println!("shared C3D knee, rendered and tracked: {k}");
    assert!(num(&k["delta"]) < 0.5, "{k}");
    assert!(num(&k["rmsd"]) < 1.0, "{k}");
    assert!(num(&k["r"]) > 0.995, "{k}");
    // The file's own events, moved to the video frames, are recorded.
    let e = read_json(&out.join("gait1/events.json"));
    assert_eq!(e["reference"]["source"], "c3d-events", "{e}");
}
