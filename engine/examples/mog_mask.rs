//! Writes the foreground mask of one frame of a video, by the Mixture of Gaussians with its
//! default parameters, initialised from the temporal median of the whole clip and then run
//! over every frame up to the one asked for: the check that `MogParams::default` works on a
//! real clip.
//!
//! ```text
//! cargo run -p sagitta_engine --example mog_mask -- VIDEO FRAME OUT.png [--gray]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use image::GrayImage;
use sagitta_engine::segmentation::{background_from_source, MogModel, MogParams};
use sagitta_engine::video;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, frame, out, ..] = args.as_slice() else {
        return Err("usage: mog_mask VIDEO FRAME OUT.png [--gray]".into());
    };
    let gray = args.iter().any(|a| a == "--gray");
    let frame: usize = frame.parse().map_err(|e| format!("frame: {e}"))?;
    let mut source = video::open(&PathBuf::from(path), None).map_err(|e| e.to_string())?;
    let count = source.info().frame_count;
    let background =
        background_from_source(source.as_mut(), 0..=count - 1, 25).map_err(|e| e.to_string())?;
    let params = MogParams::default();
    let mut mask = GrayImage::new(1, 1);
    let t0 = std::time::Instant::now();
    if gray {
        let bg = image::DynamicImage::ImageRgb8(background).to_luma8();
        let mut model = MogModel::from_background_gray(&bg, params).map_err(|e| e.to_string())?;
        for f in 0..=frame {
            let g = source.frame(f).map_err(|e| e.to_string())?.gray();
            model.apply_gray(&g, &mut mask).map_err(|e| e.to_string())?;
        }
    } else {
        let mut model =
            MogModel::from_background_rgb(&background, params).map_err(|e| e.to_string())?;
        for f in 0..=frame {
            let rgb = source.frame(f).map_err(|e| e.to_string())?.rgb;
            model
                .apply_rgb(&rgb, &mut mask)
                .map_err(|e| e.to_string())?;
        }
    }
    let fg = mask.as_raw().iter().filter(|&&v| v > 127).count();
    eprintln!(
        "{} frames in {:.2} s; frame {frame}: {fg} foreground pixels ({:.2} %)",
        frame + 1,
        t0.elapsed().as_secs_f64(),
        100.0 * fg as f64 / mask.as_raw().len() as f64
    );
    mask.save(out).map_err(|e| e.to_string())
}
