//! `sagitta probe VIDEO`: what the video reader sees in a file or folder.

use anyhow::Context as _;
use sagitta_engine::video;

use super::ProbeArgs;

/// Prints frame count, frame rate, size, codec and whether the rate varies, one per line.
///
/// # Errors
/// The video cannot be opened.
pub fn probe(args: &ProbeArgs) -> anyhow::Result<()> {
    let source = video::open(&args.video, args.fps)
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
    if info.variable_frame_rate {
        eprintln!(
            "warning: the frame rate varies; every frame keeps its own presentation time (fps shown is the mean)"
        );
    }
    Ok(())
}
