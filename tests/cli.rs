//! The `sagitta` binary end to end, in temporary folders: generated image-folder and MP4
//! sessions, and the bad inputs a user can give it.

use std::path::Path;
use std::process::{Command, Output};

use image::{Rgb, RgbImage};

fn sagitta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sagitta"))
        .args(args)
        .output()
        .expect("run sagitta")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A static scene of blurred white noise (texture at every scale a patch can see, so
/// tracking is well posed) with a frame-dependent corner mark (so frames differ).
fn write_frames(dir: &Path, count: u32) {
    std::fs::create_dir_all(dir).expect("mkdir");
    let noise = |x: u32, y: u32| {
        let mut h = x.wrapping_mul(0x9E37_79B1) ^ y.wrapping_mul(0x85EB_CA77);
        h ^= h >> 15;
        h = h.wrapping_mul(0x2C1B_3C6D);
        h ^= h >> 12;
        f64::from(h % 256)
    };
    let texture = |x: u32, y: u32| {
        let mut sum = 0.0;
        for dy in 0..3 {
            for dx in 0..3 {
                sum += noise(x + dx, y + dy);
            }
        }
        (sum / 9.0) as u8
    };
    for n in 0..count {
        RgbImage::from_fn(160, 120, |x, y| {
            if x < 6 && y < 6 {
                Rgb([(n * 20) as u8, 0, 0])
            } else {
                let t = texture(x, y);
                Rgb([t, t, t])
            }
        })
        .save(dir.join(format!("frame_{n}.png")))
        .expect("png");
    }
}

fn session_json(
    video: &str,
    fps: Option<f64>,
    frame_range: Option<[usize; 2]>,
    reference: usize,
) -> String {
    let mut trial = serde_json::json!({
        "name": "walk01",
        "video": video,
        "protocol": "knee",
        "side": "right",
        "direction": "left-to-right",
        "reference_frame": reference,
        // Thigh vertical, shank turned 30 degrees backwards: knee flexion 30.
        "landmarks": {
            "GT": [80.0, 10.0], "LE": [80.0, 60.0],
            "HF": [80.0, 60.0], "LM": [55.0, 103.301_270_189_221_94]
        },
        "operator_note": "kept on save"
    });
    if let Some(fps) = fps {
        trial["fps"] = fps.into();
    }
    if let Some(range) = frame_range {
        trial["frame_range"] = serde_json::json!(range);
    }
    serde_json::json!({ "format": "sagitta-session", "version": 1, "trials": [trial] }).to_string()
}

/// Parses `angles.csv` into (header, rows of cells).
fn read_csv(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("read csv");
    let mut lines = text.lines();
    let header = lines.next().expect("header").to_string();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

#[test]
fn run_on_an_image_folder_session() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(&dir.path().join("frames"), 12);
    let session = dir.path().join("s.sagitta.json");
    std::fs::write(
        &session,
        session_json("frames", Some(50.0), Some([2, 9]), 5),
    )
    .expect("write");
    let out = dir.path().join("out");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let (header, rows) = read_csv(&out.join("walk01/angles.csv"));
    assert_eq!(header, "frame,time_s,knee_flexion_deg,quality");
    assert_eq!(rows.len(), 8, "one row per frame of frame_range [2, 9]");
    for (i, row) in rows.iter().enumerate() {
        let frame: usize = row[0].parse().expect("frame");
        assert_eq!(frame, i + 2);
        let time_s: f64 = row[1].parse().expect("time");
        assert!((time_s - frame as f64 / 50.0).abs() < 1e-6);
        // The scene does not move: every frame keeps the reference frame's 30 degrees.
        let knee: f64 = row[2].parse().expect("knee angle");
        assert!(
            (knee - 30.0).abs() < 0.5,
            "frame {frame}: knee {knee}\n{}",
            std::fs::read_to_string(out.join("walk01/tracking.csv")).unwrap_or_default()
        );
        let quality: f64 = row[3].parse().expect("quality");
        assert!(quality > 0.9, "frame {frame}: quality {quality}");
    }
    // No patches in the session: the program placed front and rear patches on both segments
    // and said so.
    assert!(stderr(&o).contains("no patches"), "{}", stderr(&o));
    let (header, rows) = read_csv(&out.join("walk01/tracking.csv"));
    assert_eq!(
        header,
        "frame,patch,segment,role,x,y,angle_deg,score,active"
    );
    // Four placed (front and rear per segment), then any backups beside them, named on stderr.
    let patches = rows
        .iter()
        .map(|r| r[1].parse::<usize>().expect("patch"))
        .max()
        .expect("rows")
        + 1;
    assert!(patches >= 4, "{patches} patches");
    assert_eq!(rows.len(), 8 * patches, "every patch in every frame");
    assert_eq!(rows[0][..4], ["2", "0", "thigh", "front"]);
    assert!(
        stderr(&o).contains("the program placed 4 (front and rear per segment"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        stderr(&o).contains(&format!("and {} backups beside them", patches - 4)),
        patches > 4,
        "{}",
        stderr(&o)
    );
}

#[test]
fn run_on_an_mp4_session_uses_presentation_times() {
    let have_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_ffmpeg {
        eprintln!("skipped: no ffmpeg command-line tool to encode the test video");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(&dir.path().join("frames"), 20);
    let video = dir.path().join("walk.mp4");
    let status = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-framerate",
            "30",
            "-start_number",
            "0",
            "-i",
        ])
        .arg(dir.path().join("frames/frame_%d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-bf", "2"])
        .arg(&video)
        .status()
        .expect("ffmpeg");
    assert!(status.success());
    let session = dir.path().join("s.sagitta.json");
    std::fs::write(&session, session_json("walk.mp4", None, None, 10)).expect("write");
    let out = dir.path().join("out");
    let o = sagitta(&[
        "run",
        session.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--trial",
        "walk01",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (_, rows) = read_csv(&out.join("walk01/angles.csv"));
    assert_eq!(rows.len(), 20, "the whole video without frame_range");
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row[0], i.to_string());
        let time_s: f64 = row[1].parse().expect("time");
        assert!(
            (time_s - i as f64 / 30.0).abs() < 1e-4,
            "frame {i} at {time_s}"
        );
    }

    let o = sagitta(&["probe", video.to_str().expect("utf8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("frames: 20"), "{text}");
    assert!(text.contains("codec: h264"), "{text}");
    assert!(text.contains("size: 160x120"), "{text}");
    assert!(text.contains("variable_frame_rate: no"), "{text}");
}

#[test]
fn bad_inputs_fail_with_one_clear_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let out = out.to_str().expect("utf8");
    let run = |session_text: &str| {
        let path = dir.path().join("bad.sagitta.json");
        std::fs::write(&path, session_text).expect("write");
        sagitta(&["run", path.to_str().expect("utf8"), "--out", out])
    };
    let last_line = |o: &Output| stderr(o).lines().last().unwrap_or_default().to_string();

    // Malformed JSON.
    let o = run("{ \"format\": \"sagitta-session\", ");
    assert!(!o.status.success());
    assert!(
        last_line(&o).starts_with("Error: ") && last_line(&o).contains("line"),
        "{}",
        stderr(&o)
    );

    // A missing video names the trial and the field.
    let o = run(&session_json("nowhere.mp4", None, None, 0));
    assert!(!o.status.success());
    let line = last_line(&o);
    assert!(
        line.contains("walk01") && line.contains("video") && line.contains("nowhere.mp4"),
        "{line}"
    );

    // A text file renamed .mp4.
    std::fs::write(
        dir.path().join("fake.mp4"),
        "not a video at all\n".repeat(100),
    )
    .expect("write");
    let o = run(&session_json("fake.mp4", None, None, 0));
    assert!(!o.status.success());
    assert!(
        last_line(&o).contains("not a readable video"),
        "{}",
        stderr(&o)
    );

    // An empty folder, and a folder without fps.
    std::fs::create_dir_all(dir.path().join("empty")).expect("mkdir");
    let o = run(&session_json("empty", Some(25.0), None, 0));
    assert!(
        last_line(&o).contains("no numbered image files"),
        "{}",
        stderr(&o)
    );
    write_frames(&dir.path().join("frames"), 5);
    let o = run(&session_json("frames", None, None, 0));
    assert!(last_line(&o).contains("fps"), "{}", stderr(&o));

    // A frame range past the end of the video.
    let o = run(&session_json("frames", Some(25.0), Some([0, 10]), 0));
    assert!(last_line(&o).contains("frame_range"), "{}", stderr(&o));

    // A landmark that is not in the protocol.
    let text = session_json("frames", Some(25.0), None, 0).replace("\"GT\"", "\"ASIS\"");
    let o = run(&text);
    let line = last_line(&o);
    assert!(
        line.contains("walk01") && line.contains("landmarks.ASIS"),
        "{line}"
    );

    // Wrong types and a newer version.
    let o = run(&session_json("frames", Some(25.0), None, 0)
        .replace("\"reference_frame\":0", "\"reference_frame\":\"zero\""));
    assert!(
        last_line(&o).contains("trials[0].reference_frame"),
        "{}",
        stderr(&o)
    );
    let o =
        run(&session_json("frames", Some(25.0), None, 0).replace("\"version\":1", "\"version\":7"));
    assert!(last_line(&o).contains("newer"), "{}", stderr(&o));

    // An unknown trial.
    let path = dir.path().join("ok.sagitta.json");
    std::fs::write(&path, session_json("frames", Some(25.0), None, 0)).expect("write");
    let o = sagitta(&[
        "run",
        path.to_str().expect("utf8"),
        "--out",
        out,
        "--trial",
        "walk99",
    ]);
    assert!(
        last_line(&o).contains("walk99") && last_line(&o).contains("walk01"),
        "{}",
        stderr(&o)
    );

    // Probe on a missing file.
    let o = sagitta(&["probe", "/no/such/video.mp4"]);
    assert!(!o.status.success());
    assert!(last_line(&o).contains("no such file"), "{}", stderr(&o));
}

#[test]
fn calibrate_from_the_shared_checkerboard_photos() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/calibration/opencv_samples_left");
    if !dir.is_dir() {
        eprintln!("skipped: no shared data");
        return;
    }
    let mut images: Vec<String> = std::fs::read_dir(&dir)
        .expect("list")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    images.sort();
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("calib.json");
    let mut args = vec!["calibrate"];
    args.extend(images.iter().map(String::as_str));
    args.extend([
        "--inner-corners",
        "9x6",
        "--square-mm",
        "25",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    let o = sagitta(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let calib: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read")).expect("json");
    // OpenCV's reference (left_intrinsics.yml): fx = fy = 535.92, cx = 342.28, cy = 235.57.
    let fx = calib["fx_px"].as_f64().expect("fx");
    assert!((fx / 535.92 - 1.0).abs() < 0.01, "fx {fx}");
    assert!((calib["cx_px"].as_f64().expect("cx") - 342.28).abs() < 5.0);
    assert_eq!(calib["views_used"].as_u64(), Some(images.len() as u64));
    assert_eq!(calib["distortion"].as_array().map(Vec::len), Some(5));

    // Two views are too few: a clear error, no file.
    let out2 = tmp.path().join("two.json");
    let o = sagitta(&[
        "calibrate",
        &images[0],
        &images[1],
        "--inner-corners",
        "9x6",
        "--square-mm",
        "25",
        "--out",
        out2.to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o)
            .lines()
            .last()
            .unwrap_or_default()
            .starts_with("Error: calibration failed"),
        "{}",
        stderr(&o)
    );
    assert!(!out2.exists());
}

#[test]
fn mb_angles_from_a_shared_plug_in_gait_trial() {
    let c3d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/c3d_org_samples/sample00_vicon_nexus_cgm24/pyCGM2_lower_limb_CGM24_Walking01.c3d");
    if !c3d.is_file() {
        eprintln!("skipped: no shared data");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("mb.csv");
    let o = sagitta(&[
        "mb-angles",
        c3d.to_str().expect("utf8"),
        "--protocol",
        "knee",
        "--side",
        "right",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (header, rows) = read_csv(&out);
    assert_eq!(header, "time_s,knee_flexion_deg");
    // 493 frames at 100 Hz (PROVENANCE.md).
    assert_eq!(rows.len(), 493);
    let knee: Vec<f64> = rows.iter().filter_map(|r| r[1].parse().ok()).collect();
    let max = knee.iter().copied().fold(f64::MIN, f64::max);
    // A normal adult knee flexes to about 60 degrees in swing.
    assert!((50.0..75.0).contains(&max), "peak knee flexion {max}");

    let o = sagitta(&[
        "mb-angles",
        "/no/such.c3d",
        "--protocol",
        "knee",
        "--side",
        "right",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
    let o = sagitta(&[
        "mb-angles",
        c3d.to_str().expect("utf8"),
        "--protocol",
        "elbow",
        "--side",
        "right",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
}

#[test]
fn report_from_run_results() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(&dir.path().join("frames"), 30);
    let mut session: serde_json::Value =
        serde_json::from_str(&session_json("frames", Some(30.0), None, 10)).expect("json");
    session["subject"] = serde_json::json!({ "id": "P01-secret", "age_years": 9 });
    session["trials"][0]["events"] =
        serde_json::json!({ "heel_strike": [2, 14, 26], "toe_off": [9, 21] });
    let path = dir.path().join("s.sagitta.json");
    std::fs::write(&path, session.to_string()).expect("write");
    let out = dir.path().join("out");
    let o = sagitta(&[
        "run",
        path.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pdf = dir.path().join("report.pdf");
    let o = sagitta(&[
        "report",
        path.to_str().expect("utf8"),
        "--results",
        out.to_str().expect("utf8"),
        "--out",
        pdf.to_str().expect("utf8"),
        "--pseudonymise",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&pdf).expect("read pdf");
    assert!(bytes.starts_with(b"%PDF-"));
    assert!(bytes.windows(5).any(|w| w == b"%%EOF"));
    // Pseudonymised: the ID appears nowhere in the file (text is stored as glyphs, so check
    // the raw bytes and the metadata both).
    assert!(!bytes.windows(9).any(|w| w == b"P01-secre"));

    let o = sagitta(&[
        "report",
        path.to_str().expect("utf8"),
        "--results",
        out.to_str().expect("utf8"),
        "--out",
        pdf.to_str().expect("utf8"),
        "--speed-class",
        "warp",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("speed class"), "{}", stderr(&o));
}
