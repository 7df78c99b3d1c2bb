//! `sagitta export … --overlay`: one `<trial>_overlay.mp4` per tracked trial: its patches
//! and axes, or for a hybrid trial its garments, skeleton, circles and axes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::io::overlay::write_overlay;
use sagitta_engine::io::results::parse_tracking_csv;
use sagitta_engine::io::session::{Session, Trial};
use sagitta_engine::kinematics::Protocol;
use sagitta_engine::pipeline;
use sagitta_engine::tracking::TrackerParams;

use super::export::file_stem;
use super::progress::FrameBar;

/// Writes the overlay of every trial that has a `tracking.csv` in `results`; returns the
/// files written. A hybrid trial (no patches to read back) is measured again, as
/// `sagitta run` measures it, to draw its garments, skeleton and axes.
///
/// # Errors
/// An unreadable session, video or `tracking.csv`; an encoder failure.
pub fn write_overlays(
    session_path: &Path,
    results: &Path,
    out: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let session = Session::load(session_path)?;
    let mut written = Vec::new();
    for trial in &session.trials {
        let tracking_path = results.join(&trial.name).join("tracking.csv");
        let text = match std::fs::read_to_string(&tracking_path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => {
                return Err(e).with_context(|| format!("cannot read {}", tracking_path.display()))
            }
        };
        if trial.protocol == Protocol::Hybrid {
            written.push(write_hybrid(&session, trial, out)?);
            continue;
        }
        let poses = parse_tracking_csv(&text)
            .with_context(|| format!("invalid {}", tracking_path.display()))?;
        let (Some(first), Some(last)) = (
            poses.iter().map(|p| p.frame).min(),
            poses.iter().map(|p| p.frame).max(),
        ) else {
            continue;
        };
        let mut source = pipeline::open_trial_video(&session, trial)?;
        let fps = source.info().fps;
        // The patches tracked: the session's, or the ones the program placed and fitted to
        // the silhouette (the same as `sagitta run`).
        let (setup, _, _) = pipeline::prepared_setup(
            source.as_mut(),
            trial,
            &(first..=last),
            &TrackerParams::default(),
        );
        let landmarks: BTreeMap<String, ImagePoint> = trial
            .landmarks
            .iter()
            .map(|(k, v)| (k.clone(), *v))
            .collect();
        let path = out.join(format!("{}_overlay.mp4", file_stem(&trial.name)));
        let bar = FrameBar::new(
            &format!("{} overlay", trial.name),
            (last - first + 1) as u64,
        );
        let info = match write_overlay(
            source.as_mut(),
            first..=last,
            fps,
            trial.protocol,
            &landmarks,
            &setup.patches,
            &poses,
            &path,
            &mut |p| bar.update(p),
        ) {
            Ok(info) => info,
            Err(e) => {
                bar.abandon();
                return Err(e).with_context(|| format!("trial {:?}: overlay", trial.name));
            }
        };
        bar.finish(info.frames);
        eprintln!("{}: overlay encoded with {}", trial.name, info.codec);
        written.push(path);
    }
    Ok(written)
}

/// A hybrid trial's overlay: the trial measured again over its frames (the garments give
/// no patch poses to read back from `tracking.csv`), then drawn.
fn write_hybrid(session: &Session, trial: &Trial, out: &Path) -> anyhow::Result<PathBuf> {
    let mut source = pipeline::open_trial_video(session, trial)?;
    let frames = pipeline::frames_to_process(trial, source.info().frame_count)?;
    let count = (frames.end() - frames.start() + 1) as u64;
    let bar = FrameBar::new(&format!("{} measure", trial.name), count);
    let run = pipeline::measure_trial(
        source.as_mut(),
        session,
        trial,
        frames,
        &TrackerParams::default(),
        &mut |p| bar.update(p),
    );
    let run = match run {
        Ok(r) => {
            bar.finish(r.angles.len());
            r
        }
        Err(e) => {
            bar.abandon();
            return Err(e.into());
        }
    };
    let path = out.join(format!("{}_overlay.mp4", file_stem(&trial.name)));
    let bar = FrameBar::new(&format!("{} overlay", trial.name), count);
    match pipeline::write_hybrid_overlay(source.as_mut(), session, trial, &run, &path, &mut |p| {
        bar.update(p)
    }) {
        Ok(info) => {
            bar.finish(info.frames);
            eprintln!("{}: overlay encoded with {}", trial.name, info.codec);
            Ok(path)
        }
        Err(e) => {
            bar.abandon();
            Err(e.into())
        }
    }
}
