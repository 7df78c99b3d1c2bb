//! `sagitta run SESSION --out DIR [--trial NAME]`.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;
use std::path::Path;

use anyhow::{bail, Context as _};
use sagitta_engine::compare::events::LegEvents;
use sagitta_engine::compare::filter::ButterworthParams;
use sagitta_engine::compare::foot_events::{
    landmark_tracks, tracked_foot_events, EventsFile, FootEventMethod, ReferenceEvents,
};
use sagitta_engine::compare::metrics::SyncMethod;
use sagitta_engine::compare::trial_metrics::{
    compare_trial, load_reference, reference_angles_csv, reference_events_to_frames,
    write_metrics_summary,
};
use sagitta_engine::geometry::ImagePoint;
use sagitta_engine::io::results::{write_angles_csv, write_tracking_csv};
use sagitta_engine::io::session::{write_atomic, Session, Trial};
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
    if let Some(summary) = write_metrics_summary(&session, &args.out)
        .with_context(|| format!("cannot summarise the comparisons in {}", args.out.display()))?
    {
        for g in &summary.groups {
            for (angle, v) in &g.angles {
                eprintln!(
                    "{} {} {} ({} trials): {angle} rmsd_v_max {:.2} deg, delta_v_max {:.2} deg",
                    g.protocol, g.direction, g.side, v.trials, v.rmsd_v_max_deg, v.delta_v_max_deg
                );
            }
        }
        eprintln!("wrote {}", args.out.join("metrics_summary.json").display());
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
    let run = match pipeline::measure_trial(
        source.as_mut(),
        session,
        trial,
        frames.clone(),
        &params,
        &mut |p| bar.update(p),
    ) {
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
    let backups: Vec<String> = run
        .patch_specs
        .iter()
        .filter(|p| p.backup)
        .map(|p| {
            // A late patch's template is taken during tracking, not on the reference frame.
            if p.late {
                format!("{} taken while tracking", p.segment.as_str())
            } else {
                p.segment.as_str().to_string()
            }
        })
        .collect();
    if run.patches_suggested {
        let beside = if backups.is_empty() {
            String::new()
        } else {
            format!(
                ", and {} backups beside them ({})",
                backups.len(),
                backups.join(", ")
            )
        };
        eprintln!(
            "note: trial {:?} has no patches; the program placed {} (front and rear per segment{beside}, listed in tracking.csv)",
            trial.name,
            run.patch_specs.len() - backups.len()
        );
    } else if !backups.is_empty() {
        eprintln!(
            "note: trial {:?}: the program added {} patches of its own beside the operator's ({}), listed in tracking.csv after them",
            trial.name,
            backups.len(),
            backups.join(", ")
        );
    }
    for warning in &run.report.warnings {
        eprintln!("warning: trial {:?}: {warning}", trial.name);
    }
    compare_and_events(session, trial, &run, &frames, info.fps, args, &dir)?;
    eprintln!("{}: wrote {}", trial.name, dir.display());
    Ok(())
}

/// After tracking: the events from the tracked foot, the comparison with the reference
/// (`metrics.json`, `reference_angles.csv`) and `events.json`.
fn compare_and_events(
    session: &Session,
    trial: &Trial,
    run: &pipeline::TrialRun,
    frames: &RangeInclusive<usize>,
    fps: f64,
    args: &RunArgs,
    dir: &Path,
) -> anyhow::Result<()> {
    let landmarks: BTreeMap<String, ImagePoint> = trial
        .landmarks
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let tracked_foot = (!run.patch_specs.is_empty())
        .then(|| {
            let tracks = landmark_tracks(
                trial.protocol,
                &landmarks,
                &run.patch_specs,
                &run.patches,
                frames.clone(),
            );
            tracked_foot_events(&tracks, trial.direction, fps, *frames.start())
        })
        .flatten();
    let mut reference_events = None;
    let reference = load_reference(session, trial)
        .with_context(|| format!("trial {:?}, field `reference`", trial.name))?;
    if let Some(reference) = reference {
        for w in &reference.warnings {
            eprintln!("warning: trial {:?}: reference: {w}", trial.name);
        }
        let filter = (!args.no_filter).then_some(ButterworthParams {
            cutoff_hz: args.filter_hz,
        });
        let sync = trial
            .reference
            .as_ref()
            .and_then(|r| r.sync.as_ref())
            .map(|s| s.mb_time_at_frame0_s);
        let comparison = compare_trial(
            &trial.name,
            trial.protocol,
            &run.angles,
            fps,
            &reference,
            sync,
            filter,
        )
        .with_context(|| {
            format!(
                "trial {:?}: cannot compare with the reference ({})",
                trial.name, reference.description
            )
        })?;
        for w in &comparison.warnings {
            eprintln!("warning: trial {:?}: {w}", trial.name);
        }
        let metrics_path = dir.join("metrics.json");
        write_atomic(&metrics_path, comparison.metrics.to_json().as_bytes())
            .with_context(|| format!("cannot write {}", metrics_path.display()))?;
        let reference_path = dir.join("reference_angles.csv");
        write_atomic(
            &reference_path,
            reference_angles_csv(trial.protocol, &comparison.reference_rows).as_bytes(),
        )
        .with_context(|| format!("cannot write {}", reference_path.display()))?;
        for (angle, m) in &comparison.metrics.angles {
            eprintln!(
                "{}: {angle}: delta {:.2} deg, rmsd {:.2} deg, r {}, n {}, sync_offset_s {:.4} ({})",
                trial.name,
                m.delta_deg,
                m.rmsd_deg,
                m.r.map_or("-".to_string(), |r| format!("{r:.3}")),
                m.n,
                m.sync_offset_s,
                match comparison.metrics.sync_method {
                    SyncMethod::Session => "session",
                    SyncMethod::CrossCorrelation => "cross-correlation",
                    SyncMethod::Events => "events",
                }
            );
        }
        if let (Some(events), Some(source)) = (&reference.events, reference.events_source) {
            if let Some((_, curve)) = reference.curves.first() {
                reference_events = Some(ReferenceEvents {
                    source: source.to_string(),
                    sync_offset_s: comparison.sync_offset_s,
                    events: reference_events_to_frames(
                        events,
                        curve.rate_hz,
                        comparison.sync_offset_s,
                        fps,
                    ),
                });
            }
        }
    }
    let session_events = trial.events.as_ref().map(|e| LegEvents {
        heel_strike: e.heel_strike.clone(),
        toe_off: e.toe_off.clone(),
    });
    let events = EventsFile::choose(
        &trial.name,
        session_events.as_ref(),
        reference_events,
        tracked_foot,
    );
    if let Some(t) = &events.tracked_foot {
        eprintln!(
            "{}: events from the tracked foot ({}): heel strikes {:?}, toe offs {:?}",
            trial.name,
            match t.method {
                FootEventMethod::Zeni2008 => "Zeni et al. 2008",
                FootEventMethod::FootVelocity => "foot velocity",
            },
            t.events.heel_strike,
            t.events.toe_off
        );
    }
    let events_path = dir.join("events.json");
    write_atomic(&events_path, events.to_json().as_bytes())
        .with_context(|| format!("cannot write {}", events_path.display()))?;
    Ok(())
}
