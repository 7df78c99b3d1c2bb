//! The Mixture of Gaussians update's cost per pixel, on fresh models (100 to 2000 frames each,
//! the best of 20 rounds), so that a long run does not measure a model that no clip reaches.
//!
//! `cargo run --release -p sagitta_engine --example mog_time -- 640 480` (prefix
//! `RAYON_NUM_THREADS=1` for one core). The frames: a static random texture with noise of 0–4
//! grey levels and a bright band that steps across it over eight frames, as in the
//! `mog_640x480` criterion group. No clean-up.

use image::GrayImage;
use sagitta_engine::segmentation::{MogModel, MogParams};
use std::time::Instant;

fn main() -> Result<(), String> {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|s| s.parse().map_err(|_| format!("not a size: {s}")))
        .collect::<Result<_, _>>()?;
    let [w, h] = args[..] else {
        return Err("usage: mog_time WIDTH HEIGHT".into());
    };
    let mut state = 1u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as u32
    };
    let texture: Vec<u8> = (0..w * h).map(|_| (next() % 200) as u8).collect();
    let frames: Vec<GrayImage> = (0..8)
        .map(|k| {
            GrayImage::from_fn(w, h, |x, y| {
                let band = w * 5 / 16 + w / 32 * k..w * 15 / 32 + w / 32 * k;
                let inside = band.contains(&x) && (h / 5..h * 4 / 5).contains(&y);
                let noise = (next() % 5) as u8;
                image::Luma([if inside {
                    230
                } else {
                    texture[(y * w + x) as usize] + noise
                }])
            })
        })
        .collect();
    let params = MogParams {
        min_blob_area_px: 0,
        max_hole_area_px: 0,
        ..MogParams::default()
    };
    let pixels = f64::from(w) * f64::from(h);
    let repeats = (2e7 / pixels).clamp(20.0, 2000.0) as usize;
    let mut best = f64::MAX;
    let mut mask = GrayImage::new(1, 1);
    for _ in 0..20 {
        let mut model = MogModel::new_gray(w, h, params.clone()).map_err(|e| e.to_string())?;
        model
            .apply_gray(&frames[0], &mut mask)
            .map_err(|e| e.to_string())?;
        let start = Instant::now();
        for i in 0..repeats {
            model
                .apply_gray(&frames[i % frames.len()], &mut mask)
                .map_err(|e| e.to_string())?;
        }
        let ns = start.elapsed().as_secs_f64() * 1e9 / repeats as f64 / pixels;
        best = best.min(ns);
    }
    println!(
        "{w}x{h}: {best:.2} ns per pixel, {:.3} ms per frame ({repeats} frames a round)",
        best * pixels / 1e6
    );
    Ok(())
}
