//! Helpers shared by the end-to-end tests: running the binary, a rendered leg whose knee
//! follows a given curve, and sessions around it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use image::{Rgb, RgbImage};

pub fn sagitta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sagitta"))
        .args(args)
        .output()
        .expect("run sagitta")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A smooth random texture (5×5 box-blurred hashed noise), sampled bilinearly.
pub struct Texture {
    size: usize,
    values: Vec<f64>,
}

impl Texture {
    pub fn new(size: usize, seed: u32) -> Self {
        let noise = |x: usize, y: usize| {
            let mut h = (x as u32).wrapping_mul(0x9E37_79B1)
                ^ (y as u32).wrapping_mul(0x85EB_CA77)
                ^ seed.wrapping_mul(0xC2B2_AE35);
            h ^= h >> 15;
            h = h.wrapping_mul(0x2C1B_3C6D);
            h ^= h >> 12;
            f64::from(h % 256)
        };
        let mut values = vec![0.0; size * size];
        for y in 0..size {
            for x in 0..size {
                let mut sum = 0.0;
                for dy in 0..5 {
                    for dx in 0..5 {
                        sum += noise(x + dx, y + dy);
                    }
                }
                values[y * size + x] = sum / 25.0;
            }
        }
        // Stretch the blurred noise's narrow range over most of the grey levels.
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        for v in &mut values {
            *v = (128.0 + 3.0 * (*v - mean)).clamp(0.0, 255.0);
        }
        Self { size, values }
    }

    pub fn at(&self, x: f64, y: f64) -> f64 {
        let max = (self.size - 2) as f64;
        let (x, y) = (x.clamp(0.0, max), y.clamp(0.0, max));
        let (i, j) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = (x - i as f64, y - j as f64);
        let v = |a: usize, b: usize| self.values[b * self.size + a];
        v(i, j) * (1.0 - fx) * (1.0 - fy)
            + v(i + 1, j) * fx * (1.0 - fy)
            + v(i, j + 1) * (1.0 - fx) * fy
            + v(i + 1, j + 1) * fx * fy
    }
}

pub const KNEE: (f64, f64) = (100.0, 70.0);
pub const SHANK_LENGTH: f64 = 110.0;
pub const SHANK_HALF_WIDTH: f64 = 22.0;

/// Shank direction in the image for knee flexion `knee_deg` walking left to right: the
/// shank turns backwards (towards −x) from vertical.
pub fn shank_dir(knee_deg: f64) -> (f64, f64) {
    let (s, c) = knee_deg.to_radians().sin_cos();
    (-s, c)
}

/// Renders frames `frame_<n>.png`: a static background (the thigh is part of it, vertical
/// from (100, 10) to the knee at (100, 70)) and a textured shank turned by `knee_deg[n]`.
pub fn render_leg(dir: &Path, knee_deg: &[f64]) {
    std::fs::create_dir_all(dir).expect("mkdir");
    let background = Texture::new(240, 1);
    let shank = Texture::new(160, 2);
    for (n, &k) in knee_deg.iter().enumerate() {
        let (dx, dy) = shank_dir(k);
        let (nx, ny) = (dy, -dx);
        RgbImage::from_fn(200, 200, |x, y| {
            let (px, py) = (f64::from(x) - KNEE.0, f64::from(y) - KNEE.1);
            let along = px * dx + py * dy;
            let across = px * nx + py * ny;
            let g = if (0.0..=SHANK_LENGTH).contains(&along) && across.abs() <= SHANK_HALF_WIDTH {
                shank.at(across + SHANK_HALF_WIDTH + 5.0, along + 5.0)
            } else {
                background.at(f64::from(x), f64::from(y))
            };
            let g = g.round() as u8;
            Rgb([g, g, g])
        })
        .save(dir.join(format!("frame_{n}.png")))
        .expect("png");
    }
}

/// A knee trial on the rendered frames, reference frame 0 with knee flexion `knee0_deg`,
/// one patch on the thigh and one on the shank.
pub fn trial_json(
    name: &str,
    fps: f64,
    knee0_deg: f64,
    reference: serde_json::Value,
) -> serde_json::Value {
    let (dx, dy) = shank_dir(knee0_deg);
    let lm = [KNEE.0 + 100.0 * dx, KNEE.1 + 100.0 * dy];
    let shank_patch = [KNEE.0 + 50.0 * dx, KNEE.1 + 50.0 * dy];
    serde_json::json!({
        "name": name,
        "video": "frames",
        "fps": fps,
        "protocol": "knee",
        "side": "right",
        "direction": "left-to-right",
        "reference_frame": 0,
        "landmarks": { "GT": [100.0, 10.0], "LE": [100.0, 70.0], "HF": [100.0, 70.0], "LM": lm },
        "patches": [
            { "segment": "thigh", "role": "main", "center": [100.0, 38.0], "size": [24, 24], "angle_deg": 0 },
            { "segment": "shank", "role": "main", "center": shank_patch, "size": [24, 24], "angle_deg": 0 }
        ],
        "reference": reference
    })
}

pub fn write_session(dir: &Path, trials: Vec<serde_json::Value>) -> PathBuf {
    let path = dir.join("s.sagitta.json");
    let json = serde_json::json!({
        "format": "sagitta-session", "version": 1,
        "subject": { "id": "P01", "age_years": 30 },
        "trials": trials
    });
    std::fs::write(&path, json.to_string()).expect("write session");
    path
}

pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("json")
}
