//! `sagitta run SESSION --out DIR [--trial NAME]`.

use anyhow::{bail, Context as _};
use sagitta_engine::io::results::{write_angles_csv, write_tracking_csv};
use sagitta_engine::io::session::{Session, Trial};
use sagitta_engine::pipeline;
use sagitta_engine::tracking::TrackerParams;

use super::progress::FrameBar;
use super::RunArgs;

/// Validates the session, then measures each selected trial and writes its tables.
///
/// # Errors
/// The first problem found: an unreadable or invalid session (every problem is listed on
/// stderr, each naming its trial and field), a video that does not open, a frame range that
/// does not fit, a folder that cannot be written.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let session = Session::load(&args.session)?;
    let trials: Vec<&Trial> = match &args.trial {
        Some(name) => match session.trial(name) {
            Some(t) => vec![t],
            None => {
                let names: Vec<&str> = session.trials.iter().map(|t| t.name.as_str()).collect();
                bail!(
                    "no trial named {name:?} in the session (it has: {}): {}",
                    names.join(", "),
                    args.session.display()
                );
            }
        },
        None => session.trials.iter().collect(),
    };
    let problems: Vec<_> = session
        .validate()
        .into_iter()
        .filter(|p| {
            p.trial
                .as_ref()
                .is_none_or(|name| trials.iter().any(|t| &t.name == name))
        })
        .collect();
    if let Some(first) = problems.first() {
        for p in &problems[1..] {
            eprintln!("  also: {p}");
        }
        let more = match problems.len() {
            1 => String::new(),
            n => format!(" ({} more problems listed above)", n - 1),
        };
        bail!("invalid session: {first}{more}: {}", args.session.display());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output folder {}", args.out.display()))?;
    for trial in trials {
        run_trial(&session, trial, args)?;
    }
    Ok(())
}

fn run_trial(session: &Session, trial: &Trial, args: &RunArgs) -> anyhow::Result<()> {
    let mut source = pipeline::open_trial_video(session, trial)?;
    let info = source.info().clone();
    if info.variable_frame_rate {
        eprintln!(
            "warning: trial {:?}: the video's frame rate varies (mean {:.3} frames/s); each frame keeps its own presentation time",
            trial.name, info.fps
        );
    }
    if let Some(fps) = trial.fps {
        if !session.resolve(&trial.video).is_dir() && (fps - info.fps).abs() > 0.01 * info.fps {
            eprintln!(
                "warning: trial {:?}: session says {fps} frames/s but the video's timestamps say {:.3}; using the timestamps",
                trial.name, info.fps
            );
        }
    }
    let frames = pipeline::frames_to_process(trial, info.frame_count)?;
    let frame_total = frames.end() - frames.start() + 1;
    let dir = args.out.join(&trial.name);
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the output folder {}", dir.display()))?;
    let bar = FrameBar::new(&trial.name, frame_total as u64);
    let params = TrackerParams::default();
    let run =
        match pipeline::measure_trial(source.as_mut(), session, trial, frames, &params, &mut |p| {
            bar.update(p)
        }) {
            Ok(run) => run,
            Err(e) => {
                bar.abandon();
                return Err(e.into());
            }
        };
    bar.finish(run.angles.len());
    let angles_path = dir.join("angles.csv");
    write_angles_csv(&angles_path, trial.protocol, &run.angles)
        .with_context(|| format!("cannot write {}", angles_path.display()))?;
    let tracking_path = dir.join("tracking.csv");
    write_tracking_csv(&tracking_path, &run.patches)
        .with_context(|| format!("cannot write {}", tracking_path.display()))?;
    if run.patches_suggested {
        eprintln!(
            "note: trial {:?} has no patches; the program placed {} (front and rear per segment, listed in tracking.csv)",
            trial.name,
            run.patch_specs.len()
        );
    }
    for warning in &run.report.warnings {
        eprintln!("warning: trial {:?}: {warning}", trial.name);
    }
    eprintln!("{}: wrote {}", trial.name, dir.display());
    Ok(())
}
