//! The MoG mask clean-up's cost (small-blob removal under 50 px, then hole filling up to
//! 400 px, as `MogParams::default`) on one 640×480 mask: a silhouette (trunk and leg, with a
//! 10×5 hole) and 1 % of single-pixel specks. Best of 30 rounds of 50.
//!
//! `cargo run --release -p sagitta_engine --example clean_time`

use image::GrayImage;
use sagitta_engine::segmentation::{fill_holes, remove_small_blobs};
use std::time::Instant;

fn main() {
    let (w, h) = (640u32, 480u32);
    let mut state = 5u64;
    let mut unit = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as f64 / (1u64 << 31) as f64
    };
    let mask = GrayImage::from_fn(w, h, |x, y| {
        let hole = (290..300).contains(&x) && (200..205).contains(&y);
        let trunk = (250..350).contains(&x) && (80..420).contains(&y) && !hole;
        let leg = (300..330).contains(&x) && (300..470).contains(&y);
        let speck = unit() < 0.01;
        image::Luma([if trunk || leg || speck { 255 } else { 0 }])
    });
    let mut best = f64::MAX;
    for _ in 0..30 {
        let start = Instant::now();
        for _ in 0..50 {
            let mut m = mask.clone();
            remove_small_blobs(&mut m, 50);
            fill_holes(&mut m, 400);
            std::hint::black_box(&m);
        }
        best = best.min(start.elapsed().as_secs_f64() * 1e3 / 50.0);
    }
    println!("clean-up: {best:.3} ms per 640x480 mask");
}
