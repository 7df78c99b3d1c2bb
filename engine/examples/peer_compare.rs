//! Times the engine on a folder of frames for the side-by-side comparison with the peer
//! pipeline of `../shared/peer/` (OpenCV MoG + matchTemplate): the frames are decoded into
//! memory first (as the peer does) and then, per frame, the tracker of a session's trial and,
//! separately, the Stauffer–Grimson MoG with its clean-up are timed. Prints one JSON object.
//!
//! ```text
//! cargo run --release -p sagitta_engine --example peer_compare -- SESSION [--repeats 3]
//! ```
//! The peer's `--patches` argument for the same patches (axis-aligned boxes of the same
//! centres and sizes) is printed too. With `--as-run`, the patches are the ones `sagitta run`
//! tracks (`pipeline::prepared_setup`: the operator's and the program's backups beside them,
//! or the program's suggestion), and the time that placing them took is printed as
//! `setup_ms` (once, before the repeats).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use image::GrayImage;
use sagitta_engine::io::session::Session;
use sagitta_engine::job::ignore_progress;
use sagitta_engine::pipeline::{
    frames_to_process, open_trial_video, prepared_setup, tracking_setup, trial_tracker_params,
};
use sagitta_engine::segmentation::{MogModel, MogParams};
use sagitta_engine::tracking::{track_trial, TrackerParams};
use sagitta_engine::video::MemorySource;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(
        args.next()
            .ok_or("usage: peer_compare SESSION [--repeats N] [--as-run]")?,
    );
    let mut repeats = 3usize;
    let mut as_run = false;
    while let Some(a) = args.next() {
        if a == "--as-run" {
            as_run = true;
        } else if a == "--repeats" {
            repeats = args
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or("--repeats N")?;
        }
    }
    let session = Session::load(&path).map_err(|e| e.to_string())?;
    let trial = session.trials.first().ok_or("the session has no trial")?;
    let mut source = open_trial_video(&session, trial).map_err(|e| e.to_string())?;
    let frames = frames_to_process(trial, source.info().frame_count).map_err(|e| e.to_string())?;
    // Decode once, into memory: decoding is not part of either pipeline.
    let mut decoded = Vec::new();
    for f in 0..source.info().frame_count {
        decoded.push(source.frame(f).map_err(|e| e.to_string())?.rgb.clone());
    }
    let fps = source.info().fps;
    // As `sagitta run` tracks it: the defaults with the trial's own tracking settings.
    let (setup, params, setup_ms) = if as_run {
        let mut memory = MemorySource::from_shared(decoded.clone(), fps);
        let t0 = Instant::now();
        let (setup, params, _) =
            prepared_setup(&mut memory, trial, &frames, &TrackerParams::default());
        (setup, params, t0.elapsed().as_secs_f64() * 1000.0)
    } else {
        let (setup, _) = tracking_setup(trial, &frames);
        (
            setup,
            trial_tracker_params(trial, &TrackerParams::default()),
            0.0,
        )
    };
    let n = frames.end() - frames.start() + 1;
    let mut track_ms = Vec::new();
    for _ in 0..repeats {
        let mut memory = MemorySource::from_shared(decoded.clone(), fps);
        let t0 = Instant::now();
        track_trial(&mut memory, &setup, &params, &mut ignore_progress)
            .map_err(|e| e.to_string())?;
        track_ms.push(t0.elapsed().as_secs_f64() * 1000.0 / n as f64);
    }
    // MoG: grey model (as the peer's), update + clean-up, per frame.
    let grays: Vec<GrayImage> = decoded
        .iter()
        .map(|f| image::DynamicImage::ImageRgb8((**f).clone()).to_luma8())
        .collect();
    let (w, h) = grays[0].dimensions();
    let mut mog_ms = Vec::new();
    for _ in 0..repeats {
        let mut model =
            MogModel::new_gray(w, h, MogParams::default()).map_err(|e| e.to_string())?;
        let mut mask = GrayImage::new(w, h);
        model
            .apply_gray(&grays[*frames.start()], &mut mask)
            .map_err(|e| e.to_string())?;
        let mut per = Vec::new();
        for g in &grays[frames.start() + 1..=*frames.end()] {
            let t0 = Instant::now();
            model.apply_gray(g, &mut mask).map_err(|e| e.to_string())?;
            per.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
        mog_ms.push(median(&mut per));
    }
    let peer_patches: Vec<String> = setup
        .patches
        .iter()
        .map(|p| {
            // Axis-aligned box of the rotated patch's size (vertical segments: swapped).
            let vertical = (p.angle_deg.rem_euclid(180.0) - 90.0).abs() < 45.0;
            let (bw, bh) = if vertical {
                (p.size_px[1], p.size_px[0])
            } else {
                (p.size_px[0], p.size_px[1])
            };
            format!(
                "{},{},{},{}",
                (p.center.x - f64::from(bw) / 2.0).round(),
                (p.center.y - f64::from(bh) / 2.0).round(),
                bw,
                bh
            )
        })
        .collect();
    let (t, m) = (median(&mut track_ms), median(&mut mog_ms));
    println!(
        "{{\"frames\": {n}, \"size\": \"{w}x{h}\", \"patches\": {}, \"threads\": {}, \"track_ms_per_frame\": {t:.3}, \"mog_ms_per_frame\": {m:.3}, \"track_fps\": {:.1}, \"track_plus_mog_fps\": {:.1}, \"setup_ms\": {setup_ms:.0}, \"first_frame\": {}, \"peer_patches\": \"{}\"}}",
        setup.patches.len(),
        rayon::current_num_threads(),
        1000.0 / t,
        1000.0 / (t + m),
        frames.start(),
        peer_patches.join(";")
    );
    Ok(())
}
