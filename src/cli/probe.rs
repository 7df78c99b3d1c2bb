//! `sagitta probe VIDEO`: what the video reader sees in a file or folder.

use anyhow::Context as _;
use sagitta_engine::job::Progress;
use sagitta_engine::video;

use super::progress::FrameBar;
use super::ProbeArgs;

/// Prints frame count, frame rate, size, codec and whether the rate varies, one per line.
///
/// # Errors
/// The video cannot be opened.
pub fn probe(args: &ProbeArgs) -> anyhow::Result<()> {
    let mut source = video::open(&args.video, args.fps)
        .with_context(|| format!("cannot probe {}", args.video.display()))?;
    let info = source.info();
    let times = source.times_s();
    let duration_s = times.last().copied().unwrap_or(0.0);
    println!("file: {}", args.video.display());
    println!("frames: {}", info.frame_count);
    println!("fps: {:.3}", info.fps);
    println!("size: {}x{}", info.width, info.height);
    println!("codec: {}", info.codec);
    println!("duration_s: {duration_s:.3}");
    println!(
        "variable_frame_rate: {}",
        if info.variable_frame_rate {
            "yes"
        } else {
            "no"
        }
    );
    let info = info.clone();
    if args.decode {
        let bar = FrameBar::new("decode", info.frame_count as u64);
        let started = std::time::Instant::now();
        for n in 0..info.frame_count {
            if let Err(e) = source.frame(n) {
                bar.abandon();
                return Err(e).with_context(|| format!("decoding {}", args.video.display()));
            }
            let _ = bar.update(Progress {
                done: n as u64 + 1,
                total: Some(info.frame_count as u64),
            });
        }
        let elapsed_s = started.elapsed().as_secs_f64();
        bar.abandon();
        println!("decoded: {}", info.frame_count);
        println!("decode_s: {elapsed_s:.3}");
        println!(
            "decode_fps: {:.1}",
            info.frame_count as f64 / elapsed_s.max(1e-9)
        );
    }
    if info.variable_frame_rate {
        eprintln!(
            "warning: the frame rate varies; every frame keeps its own presentation time (fps shown is the mean)"
        );
    }
    Ok(())
}
