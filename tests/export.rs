//! `sagitta export`, end to end on a rendered, tracked knee trial: every format read back
//! (CSV per frame and per cycle, XLSX through `unzip`, the C3D through our reader, the
//! session copy) and the overlay video decoded with the engine's FFmpeg source.

mod common;

use std::process::Command;

use common::{render_leg, sagitta, stderr, trial_json, write_session};
use sagitta_engine::io::c3d::C3dFile;
use sagitta_engine::video::{FfmpegSource, FrameSource};

/// `sagitta run SESSION --out DIR/results`, then `sagitta export` of those results into
/// `DIR/export` with `extra` arguments; both must succeed. Returns the results and export
/// folders and the export's stderr.
fn run_and_export(
    dir: &std::path::Path,
    session: &std::path::Path,
    extra: &[&str],
) -> (std::path::PathBuf, std::path::PathBuf, String) {
    let results = dir.join("results");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf8"),
        "--out",
        results.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.join("export");
    let mut args = vec![
        "export",
        session.to_str().expect("utf8"),
        "--results",
        results.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
    ];
    args.extend_from_slice(extra);
    let o = sagitta(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    (results, out, stderr(&o))
}

#[test]
fn export_writes_every_format_and_an_overlay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fps = 50.0;
    let frames = 40;
    let knee: Vec<f64> = (0..frames)
        .map(|f| 30.0 + 10.0 * (2.0 * std::f64::consts::PI * f as f64 / 24.0).sin())
        .collect();
    render_leg(&dir.path().join("frames"), &knee);
    let mut trial = trial_json("walk 01", fps, knee[0], serde_json::Value::Null);
    let object = trial.as_object_mut().expect("object");
    object.remove("reference");
    object.insert(
        "events".into(),
        serde_json::json!({ "heel_strike": [3, 15, 27], "toe_off": [10, 22] }),
    );
    let session = write_session(dir.path(), vec![trial]);
    let (results, out, log) = run_and_export(dir.path(), &session, &["--overlay"]);

    // Per frame: angles.csv's table, under a file name made of the trial name.
    let frames_csv = std::fs::read_to_string(out.join("walk_01_frames.csv")).expect("frames");
    let angles_csv =
        std::fs::read_to_string(results.join("walk 01/angles.csv")).expect("angles.csv");
    assert_eq!(frames_csv, angles_csv);
    assert_eq!(frames_csv.lines().count(), frames + 1);
    let knee_col: Vec<f64> = frames_csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).expect("cell").parse().expect("number"))
        .collect();
    for (f, v) in knee_col.iter().enumerate() {
        assert!((v - knee[f]).abs() < 0.5, "frame {f}: {v} vs {}", knee[f]);
    }

    // Per cycle: 101 rows, one column per cycle (heel strikes 3 and 15), mean and SD.
    let cycles = std::fs::read_to_string(out.join("walk_01_cycles.csv")).expect("cycles");
    let mut lines = cycles.lines();
    assert_eq!(
        lines.next(),
        Some("percent,knee_flexion_deg_hs3,knee_flexion_deg_hs15,knee_flexion_deg_mean,knee_flexion_deg_sd")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 101);
    // 0 % is the heel strike itself: frame 3's angle.
    let at0: f64 = rows[0][1].parse().expect("number");
    assert!((at0 - knee_col[3]).abs() < 1e-3, "{at0} vs {}", knee_col[3]);
    // 50 % of the cycle 15 → 27 is frame 21.
    let at50: f64 = rows[50][2].parse().expect("number");
    assert!(
        (at50 - knee_col[21]).abs() < 1e-3,
        "{at50} vs {}",
        knee_col[21]
    );

    // C3D: reads back in our reader with the rate, the frames and the knee in X.
    let c3d = C3dFile::read(&out.join("walk_01_angles.c3d")).expect("our C3D reads back");
    assert_eq!(c3d.frame_count, frames);
    assert!((c3d.point_rate_hz - fps).abs() < 1e-3);
    let index = c3d.point_index("RKneeAngles").expect("RKneeAngles");
    let x: Vec<f64> = c3d
        .trajectory(index)
        .into_iter()
        .map(|p| p.expect("no gap")[0])
        .collect();
    for (a, b) in x.iter().zip(&knee_col) {
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }

    // The session file, byte for byte.
    assert_eq!(
        std::fs::read(out.join("s.sagitta.json")).expect("copy"),
        std::fs::read(&session).expect("session")
    );

    // XLSX: a zip with one sheet named after the trial, headings with units, the values.
    let xlsx = out.join("s.xlsx");
    assert!(xlsx.is_file(), "{log}");
    let unzip = |member: &str| {
        Command::new("unzip")
            .arg("-p")
            .arg(&xlsx)
            .arg(member)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
    };
    match unzip("xl/workbook.xml") {
        None => println!("skipped: no unzip to look inside the XLSX"),
        Some(workbook) => {
            assert!(workbook.contains("name=\"walk 01\""), "{workbook}");
            let strings = unzip("xl/sharedStrings.xml").unwrap_or_default();
            let sheet = unzip("xl/worksheets/sheet1.xml").expect("sheet1");
            let all = format!("{strings}{sheet}");
            for heading in ["time (s)", "knee_flexion (deg)", "quality (0-1)"] {
                assert!(all.contains(heading), "{heading} missing");
            }
            // Frame 10's knee angle, as the CSV has it to 4 decimals.
            let v = format!("{:.4}", knee_col[10]);
            let v = v.trim_end_matches('0');
            assert!(sheet.contains(&format!("<v>{v}")), "{v} not in the sheet");
            // Header + one row per frame in the per-frame block (the cycles block is longer).
            assert!(sheet.contains("<row r=\"102\""));
        }
    }

    // Overlay: as many frames as were tracked; the static thigh patch (active) outlined in
    // green: its top edge runs through (92, 26) (the yellow thigh axis runs along x = 100).
    let mp4 = out.join("walk_01_overlay.mp4");
    let mut video = FfmpegSource::open(&mp4).expect("overlay decodes");
    assert_eq!(video.info().frame_count, frames, "{log}");
    assert!((video.info().fps - fps).abs() < 0.01, "{:?}", video.info());
    let codec = video.info().codec.clone();
    assert!(codec == "h264" || codec == "mpeg4", "{codec}");
    for n in [0, frames - 1] {
        let frame = video.frame(n).expect("frame");
        let [r, g, b] = frame.rgb.get_pixel(92, 26).0;
        assert!(g > 150 && r < 90 && b < 90, "frame {n}: ({r}, {g}, {b})");
        // Inside the patch the picture is left as it was: grey.
        let [r, g, b] = frame.rgb.get_pixel(94, 38).0;
        assert!(
            r.abs_diff(g) < 30 && g.abs_diff(b) < 30,
            "frame {n}: ({r}, {g}, {b})"
        );
    }

    // An unknown format is refused with the list.
    let o = sagitta(&[
        "export",
        session.to_str().expect("utf8"),
        "--results",
        results.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--format",
        "csv,pdf",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("csv, xlsx, c3d, session"),
        "{}",
        stderr(&o)
    );
}

/// A hybrid trial has no patch poses to read back: `--overlay` measures it again and draws
/// its garments (the sock tinted orange), skeleton and axes over every frame.
#[test]
fn a_hybrid_trial_s_overlay_shows_its_sock_and_axes() {
    use sagitta_engine::synth::hybrid::{write_hybrid_trial, HybridTrialParams};
    let dir = tempfile::tempdir().expect("tempdir");
    let params = HybridTrialParams {
        frames: 12,
        frames_per_cycle: 30.0,
        ..HybridTrialParams::default()
    };
    let s = write_hybrid_trial(dir.path(), "hybrid1", &params).expect("rendered");
    let session = dir.path().join("hybrid.sagitta.json");
    s.save(&session).expect("save session");
    let (_, out, log) = run_and_export(dir.path(), &session, &["--format", "csv", "--overlay"]);
    let mut video = FfmpegSource::open(&out.join("hybrid1_overlay.mp4")).expect("decodes");
    assert_eq!(video.info().frame_count, 12, "{log}");
    let count = |img: &image::RgbImage, f: &dyn Fn([u8; 3]) -> bool| {
        img.pixels().filter(|p| f(p.0)).count()
    };
    // The sock, white, tinted towards (255, 170, 40); the thigh axis (80, 170, 255).
    let orange = |[r, g, b]: [u8; 3]| r > 220 && (150..230).contains(&g) && b < 170;
    let blue = |[r, g, b]: [u8; 3]| r < 140 && (130..210).contains(&g) && b > 210;
    for n in [0, 11] {
        let frame = video.frame(n).expect("frame");
        let tinted = count(&frame.rgb, &orange);
        let axis = count(&frame.rgb, &blue);
        assert!(tinted > 40, "frame {n}: {tinted} sock pixels tinted");
        assert!(axis > 30, "frame {n}: {axis} thigh axis pixels");
    }
    // The picture it was drawn on has neither.
    let mut source = sagitta_engine::pipeline::open_trial_video(&s, &s.trials[0]).expect("video");
    let plain = source.frame(0).expect("frame");
    assert!(count(&plain.rgb, &orange) < 5 && count(&plain.rgb, &blue) < 5);
}
