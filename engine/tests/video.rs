//! Video input with known answers: generated image folders, videos encoded here with the
//! `ffmpeg` command-line tool, and the real `demo.mp4` from the shared data.

use std::path::{Path, PathBuf};
use std::process::Command;

use image::{Rgb, RgbImage};
use sagitta_engine::video::{self, VideoError};

/// A frame that differs from every other one: a gradient background and a bright square
/// whose position encodes the frame number.
fn synthetic_frame(n: u32, width: u32, height: u32) -> RgbImage {
    RgbImage::from_fn(width, height, |x, y| {
        let in_square = (x + 40 * width - 4 * n) % width < 16 && (y + 3 * n) % height < 16;
        if in_square {
            Rgb([235, 235, 235])
        } else {
            Rgb([
                (x * 255 / width) as u8,
                (y * 255 / height) as u8,
                (40 + (x + y) / 2 + 3 * n).min(255) as u8,
            ])
        }
    })
}

fn write_frames(dir: &Path, count: u32, width: u32, height: u32) {
    for n in 0..count {
        synthetic_frame(n, width, height)
            .save(dir.join(format!("f{}.png", n + 1)))
            .expect("write png");
    }
}

fn mse(a: &RgbImage, b: &RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let sum: f64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&p, &q)| (f64::from(p) - f64::from(q)).powi(2))
        .sum();
    sum / a.as_raw().len() as f64
}

fn have_ffmpeg_cli() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Encodes `dir/f%d.png` at 25 fps with the given codec arguments.
fn encode(dir: &Path, out: &Path, codec_args: &[&str]) {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(dir.join("f%d.png"))
        .args(codec_args)
        .arg(out)
        .status()
        .expect("run ffmpeg");
    assert!(
        status.success(),
        "ffmpeg failed to encode {}",
        out.display()
    );
}

fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    dir.is_dir().then_some(dir)
}

#[test]
fn image_folder_in_numeric_order_with_times() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(dir.path(), 12, 32, 24);
    // A stray file that is not a frame is ignored.
    std::fs::write(dir.path().join("notes.txt"), "not a frame").expect("write");
    let mut source = video::open(dir.path(), Some(50.0)).expect("open folder");
    assert_eq!(source.info().frame_count, 12);
    assert_eq!(source.info().codec, "png");
    for n in 0..12 {
        let frame = source.frame(n).expect("frame");
        assert_eq!(frame.index, n);
        assert!((frame.time_s - n as f64 / 50.0).abs() < 1e-12);
        // f{n+1}.png holds synthetic frame n: PNG is lossless.
        assert_eq!(*frame.rgb, synthetic_frame(n as u32, 32, 24), "frame {n}");
    }
    assert!(matches!(
        source.frame(12),
        Err(VideoError::FrameOutOfRange { index: 12, .. })
    ));
}

#[test]
fn image_folder_bad_inputs() {
    let empty = tempfile::tempdir().expect("tempdir");
    assert!(matches!(
        video::open(empty.path(), Some(25.0)),
        Err(VideoError::EmptyFolder { .. })
    ));
    assert!(matches!(
        video::open(empty.path(), None),
        Err(VideoError::MissingFps { .. })
    ));
    let mixed = tempfile::tempdir().expect("tempdir");
    write_frames(mixed.path(), 3, 32, 24);
    synthetic_frame(3, 40, 24)
        .save(mixed.path().join("f4.png"))
        .expect("write");
    let err = video::open(mixed.path(), Some(25.0))
        .err()
        .expect("sizes differ");
    assert!(matches!(err, VideoError::SizeMismatch { .. }));
    assert!(err.to_string().contains("f4.png"), "{err}");
    // A text file named like a frame.
    let fake = tempfile::tempdir().expect("tempdir");
    write_frames(fake.path(), 2, 32, 24);
    std::fs::write(fake.path().join("f3.png"), "hello").expect("write");
    let err = video::open(fake.path(), Some(25.0))
        .err()
        .expect("bad image");
    assert!(err.to_string().contains("f3.png"), "{err}");
    assert!(matches!(
        video::open(fake.path(), Some(0.0)),
        Err(VideoError::BadFps { .. })
    ));
}

#[test]
fn missing_and_fake_videos_give_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("nope.mp4");
    assert!(matches!(
        video::open(&missing, None),
        Err(VideoError::NotFound { .. })
    ));
    let text = dir.path().join("notes.mp4");
    std::fs::write(&text, "this is a text file, not a video\n".repeat(50)).expect("write");
    let err = video::open(&text, None).err().expect("not a video");
    assert!(matches!(err, VideoError::NotAVideo { .. }), "{err}");
    assert!(err.to_string().contains("notes.mp4"), "{err}");
    let empty = dir.path().join("empty.mkv");
    std::fs::write(&empty, b"").expect("write");
    assert!(video::open(&empty, None).is_err());
}

/// Encodes 40 frames with the codec, checks count, times, content and exact random access.
fn check_encoded(codec_args: &[&str], file_name: &str, max_mse: f64) {
    if !have_ffmpeg_cli() {
        eprintln!("skipped: no ffmpeg command-line tool to encode test videos");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let (count, width, height) = (40u32, 96u32, 64u32);
    write_frames(dir.path(), count, width, height);
    let path = dir.path().join(file_name);
    encode(dir.path(), &path, codec_args);

    let mut source = video::open(&path, None).expect("open video");
    let info = source.info().clone();
    assert_eq!(info.frame_count, count as usize, "{file_name}");
    assert_eq!((info.width, info.height), (width, height));
    assert!((info.fps - 25.0).abs() < 1e-6, "fps {}", info.fps);
    assert!(!info.variable_frame_rate);

    let sequential: Vec<_> = (0..count as usize)
        .map(|n| source.frame(n).expect("sequential frame"))
        .collect();
    for (n, frame) in sequential.iter().enumerate() {
        assert_eq!(frame.index, n);
        assert!(
            (frame.time_s - n as f64 / 25.0).abs() < 1e-3,
            "frame {n} at {} s",
            frame.time_s
        );
        // Lossy codecs blur the square's sharp chroma edges (4:2:0), so the content check is
        // relative too: frame n is much closer to picture n than to its neighbours.
        let err = mse(&frame.rgb, &synthetic_frame(n as u32, width, height));
        assert!(err < max_mse, "{file_name} frame {n}: MSE {err}");
        let neighbour = mse(&frame.rgb, &synthetic_frame(n as u32 + 1, width, height));
        assert!(
            err * 3.0 < neighbour,
            "{file_name} frame {n}: MSE {err} to its picture, {neighbour} to the next"
        );
    }
    // Random access, backwards and forwards, in a fresh source (empty cache) and the same one.
    let mut fresh = video::open(&path, None).expect("reopen");
    for n in [37usize, 3, 22, 21, 0, 39, 11, 12, 30] {
        for src in [&mut fresh, &mut source] {
            let frame = src.frame(n).expect("random frame");
            assert_eq!(frame.index, n);
            assert_eq!(
                *frame.rgb, *sequential[n].rgb,
                "{file_name}: frame({n}) after a seek differs from the sequential read"
            );
        }
    }
}

#[test]
fn h264_mp4_with_b_frames() {
    check_encoded(
        &[
            "-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "10", "-bf", "2", "-crf", "12",
        ],
        "clip.mp4",
        30.0,
    );
}

#[test]
fn vp9_mkv() {
    check_encoded(
        &[
            "-c:v",
            "libvpx-vp9",
            "-pix_fmt",
            "yuv420p",
            "-g",
            "12",
            "-crf",
            "10",
            "-b:v",
            "0",
        ],
        "clip.mkv",
        30.0,
    );
}

#[test]
fn mjpeg_avi() {
    check_encoded(
        &["-c:v", "mjpeg", "-q:v", "2", "-pix_fmt", "yuvj420p"],
        "clip.avi",
        40.0,
    );
}

#[test]
fn truncated_video_fails_cleanly_or_reads_what_is_there() {
    if !have_ffmpeg_cli() {
        eprintln!("skipped: no ffmpeg command-line tool to encode test videos");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(dir.path(), 30, 96, 64);
    for name in ["clip.mkv", "clip.mp4"] {
        let path = dir.path().join(name);
        let args: &[&str] = if name.ends_with("mkv") {
            &["-c:v", "libvpx-vp9", "-g", "10"]
        } else {
            &["-c:v", "libx264", "-pix_fmt", "yuv420p", "-g", "10"]
        };
        encode(dir.path(), &path, args);
        let bytes = std::fs::read(&path).expect("read");
        for keep in [bytes.len() / 3, bytes.len() / 2, bytes.len() * 9 / 10] {
            let cut = dir.path().join(format!("cut_{keep}_{name}"));
            std::fs::write(&cut, &bytes[..keep]).expect("write");
            // Either a clear error at open, or every indexed frame either decodes or errors:
            // no panic, no hang.
            if let Ok(mut source) = video::open(&cut, None) {
                let n = source.info().frame_count;
                for i in (0..n).rev().step_by(3) {
                    let _ = source.frame(i);
                }
                for i in 0..n {
                    let _ = source.frame(i);
                }
            }
        }
    }
}

#[test]
fn real_demo_video() {
    let Some(data) = shared_data() else {
        eprintln!("skipped: no shared data");
        return;
    };
    let path = data.join("videos/sports2d/demo.mp4");
    let mut source = video::open(&path, None).expect("open demo.mp4");
    let info = source.info().clone();
    // `ffprobe -v error -count_frames -select_streams v:0 -show_entries stream=nb_read_frames`
    // prints 230 for this file.
    assert_eq!(info.frame_count, 230);
    assert_eq!(info.codec, "vp9");
    assert_eq!((info.width, info.height), (1768, 994));
    assert!((info.fps - 30.0).abs() < 1e-9);
    assert!(!info.variable_frame_rate);
    if let Ok(out) = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames",
            "-of",
            "csv=p=0",
        ])
        .arg(&path)
        .output()
    {
        let text = String::from_utf8_lossy(&out.stdout);
        if let Ok(n) = text.trim().parse::<usize>() {
            assert_eq!(info.frame_count, n, "ffprobe counts {n}");
        }
    }
    // Mean RGB of frame 100, recorded once with
    // `ffmpeg -i demo.mp4 -vf "select=eq(n\,100)" -vframes 1 -pix_fmt rgb24 -f rawvideo`:
    // (126.358, 125.434, 120.755); pixel (884, 500) = (115, 116, 119).
    let frame = source.frame(100).expect("frame 100");
    assert!((frame.time_s - 100.0 / 30.0).abs() < 1e-9);
    let mut sum = [0f64; 3];
    for p in frame.rgb.pixels() {
        for c in 0..3 {
            sum[c] += f64::from(p[c]);
        }
    }
    let n = f64::from(frame.rgb.width() * frame.rgb.height());
    let expected = [126.358, 125.434, 120.755];
    for c in 0..3 {
        assert!(
            (sum[c] / n - expected[c]).abs() < 1.0,
            "channel {c}: mean {} vs {}",
            sum[c] / n,
            expected[c]
        );
    }
    let p = frame.rgb.get_pixel(884, 500);
    for c in 0..3 {
        assert!((i32::from(p[c]) - [115, 116, 119][c]).abs() <= 3, "{p:?}");
    }
    // Every frame decodes, in order, and the last one too.
    for i in 0..info.frame_count {
        let frame = source.frame(i).expect("every frame decodes");
        assert_eq!(frame.index, i);
    }
}

#[test]
fn variable_frame_rate_is_detected_and_true_times_kept() {
    if !have_ffmpeg_cli() {
        eprintln!("skipped: no ffmpeg command-line tool to encode test videos");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    write_frames(dir.path(), 12, 64, 48);
    // Frame n lasts 40 ms when n is even, 80 ms when odd (25 and 12.5 frames/s).
    let durations_s: Vec<f64> = (0..12)
        .map(|n| if n % 2 == 0 { 0.04 } else { 0.08 })
        .collect();
    let mut list = String::from("ffconcat version 1.0\n");
    for (n, d) in durations_s.iter().enumerate() {
        list.push_str(&format!("file 'f{}.png'\nduration {d}\n", n + 1));
    }
    // The concat demuxer needs the last file twice for its duration to count.
    list.push_str("file 'f12.png'\n");
    let list_path = dir.path().join("list.txt");
    std::fs::write(&list_path, list).expect("write list");
    let path = dir.path().join("vfr.mkv");
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "concat", "-safe", "0", "-i"])
        .arg(&list_path)
        .args(["-vsync", "vfr", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(&path)
        .status()
        .expect("run ffmpeg");
    assert!(status.success());
    let mut source = video::open(&path, None).expect("open");
    let info = source.info().clone();
    assert!(info.variable_frame_rate, "{info:?}");
    assert!(info.frame_count >= 12, "{info:?}");
    let mut expected_s = 0.0;
    for (n, duration_s) in durations_s.iter().enumerate() {
        let frame = source.frame(n).expect("frame");
        assert!(
            (frame.time_s - expected_s).abs() < 2e-3,
            "frame {n}: {} s, expected {expected_s} s",
            frame.time_s
        );
        let own = mse(&frame.rgb, &synthetic_frame(n as u32, 64, 48));
        let next = mse(&frame.rgb, &synthetic_frame(n as u32 + 1, 64, 48));
        assert!(
            own * 3.0 < next,
            "frame {n}: MSE {own} to its picture, {next} to the next"
        );
        expected_s += duration_s;
    }
}
