//! The bundled demo trial (`assets/demo`) end to end: `sagitta run` tracks it, and its
//! `metrics.json` against the rendered truth meets the tracking targets (RMSD and |Δ| ≤ 1°
//! per angle, every frame measured); `sagitta report` makes a PDF from it.

mod common;

use std::path::Path;

use common::{sagitta, stderr};

#[test]
fn the_demo_trial_runs_compares_and_reports() {
    let session = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo/demo.sagitta.json");
    let out = tempfile::tempdir().expect("temp dir");
    let results = out.path().join("results");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf-8 path"),
        "--out",
        results.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "run failed: {}", stderr(&o));
    let angles = std::fs::read_to_string(results.join("demo_walk/angles.csv")).expect("angles");
    let rows: Vec<&str> = angles.lines().skip(1).collect();
    assert_eq!(rows.len(), 110, "frames 45..=154");
    assert!(
        rows.iter().all(|r| !r.contains(",,")),
        "an angle is missing"
    );
    let metrics: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("demo_walk/metrics.json")).expect("metrics.json"),
    )
    .expect("metrics JSON");
    let text = metrics.to_string();
    for angle in [
        "hip_flexion_deg",
        "knee_flexion_deg",
        "ankle_dorsiflexion_deg",
    ] {
        let m = find(&metrics, angle).unwrap_or_else(|| panic!("{angle} missing in {text}"));
        let rmsd = m["rmsd"].as_f64().expect("rmsd");
        let delta = m["delta"].as_f64().expect("delta");
        eprintln!("demo {angle}: rmsd {rmsd:.3}°, delta {delta:.3}°");
        assert!(
            rmsd <= 1.0 && delta <= 1.0,
            "{angle}: rmsd {rmsd}, delta {delta}"
        );
    }
    let pdf = out.path().join("report.pdf");
    let o = sagitta(&[
        "report",
        session.to_str().expect("utf-8 path"),
        "--results",
        results.to_str().expect("utf-8 path"),
        "--out",
        pdf.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "report failed: {}", stderr(&o));
    let bytes = std::fs::read(&pdf).expect("pdf");
    assert!(bytes.starts_with(b"%PDF"), "not a PDF");
}

/// The object holding `angle`'s statistics, wherever the file nests it.
fn find<'a>(v: &'a serde_json::Value, angle: &str) -> Option<&'a serde_json::Value> {
    match v {
        serde_json::Value::Object(map) => {
            if let Some(m) = map.get(angle) {
                if m.get("rmsd").is_some() {
                    return Some(m);
                }
            }
            map.values().find_map(|x| find(x, angle))
        }
        serde_json::Value::Array(a) => a.iter().find_map(|x| find(x, angle)),
        _ => None,
    }
}
