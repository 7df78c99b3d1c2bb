//! One trial against its marker-based reference, and the variability across trials: what
//! `sagitta run` writes as `DIR/<trial>/metrics.json`, `DIR/<trial>/reference_angles.csv`
//! and `DIR/metrics_summary.json`.
//!
//! - [`load_reference`] reads a trial's `reference`: a CSV (`time_s` and the spec's angle
//!   columns) or a C3D file with the session's marker map (the preset that fits the file
//!   fills landmarks the map leaves out), with the file's gait events (or Zeni's events from
//!   its markers).
//! - [`compare_trial`] aligns the reference once per trial (the session's `sync`, or the
//!   cross-correlation of the angle the video moves most, over every offset that leaves 20
//!   frames of overlap), then compares every angle the
//!   reference has ([`super::compare_angle`]), the same filter applied to both systems.
//! - [`variability_groups`] time-normalises each trial's marker-based curve (at the video
//!   frames) to 101 points over the phases its events bound and gives `rmsd_v_max` and
//!   `delta_v_max` per group of trials of one subject, protocol, direction and leg.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::events::{leg_events, marker_events, phases, LegEvents, ZeniParams};
use super::filter::ButterworthParams;
use super::foot_events::EventsFile;
use super::marker_angles::{
    marker_angles, AngleSource, Candidates, MarkerAngleParams, MarkerMap, MarkerPreset,
};
use super::metrics::{
    normalised_phases, range_of, variability, FilterInfo, SyncMethod, TrialMetrics, Variability,
    NORMALISED_POINTS,
};
use super::sync::SyncParams;
use super::{compare_angle, Alignment, CompareError, CompareParams, SampledCurve};
use crate::geometry::WalkingDirection;
use crate::io::c3d::C3dFile;
use crate::io::results::FrameAngles;
use crate::io::session::{write_atomic, Session, Side, Trial};
use crate::kinematics::{Angle, Protocol};

/// A trial's marker-based reference, on its own clock.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceData {
    /// The angle curves the reference has, in the protocol's order.
    pub curves: Vec<(Angle, SampledCurve)>,
    /// Gait events of the leg in focus, as sample indices of the curves, when known.
    pub events: Option<LegEvents>,
    /// Where the events come from (`c3d-events`, `c3d-markers-zeni-2008`), when known.
    pub events_source: Option<&'static str>,
    /// What the reference is, for the outputs (`csv` or `c3d markers GT=RTHI …`).
    pub description: String,
    /// Things worth telling the user.
    pub warnings: Vec<String>,
}

fn reference_error(reason: impl Into<String>, path: &Path) -> CompareError {
    CompareError::Reference {
        reason: reason.into(),
        path: path.to_path_buf(),
    }
}

/// Parses a reference CSV: a `time_s` column, evenly spaced, and any of `protocol`'s angle
/// columns by name; empty cells are gaps.
///
/// # Errors
/// [`CompareError::Reference`] without `time_s`, without any angle column of the protocol,
/// with fewer than two rows, a cell that is not a number, or uneven times.
pub fn parse_reference_csv(
    text: &str,
    protocol: Protocol,
    path: &Path,
) -> Result<Vec<(Angle, SampledCurve)>, CompareError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| reference_error("the reference CSV is empty", path))?;
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let time_col = columns
        .iter()
        .position(|c| *c == "time_s")
        .ok_or_else(|| reference_error("the reference CSV has no `time_s` column", path))?;
    let angle_cols: Vec<(Angle, usize)> = protocol
        .angles()
        .iter()
        .filter_map(|&a| Some((a, columns.iter().position(|c| *c == a.column())?)))
        .collect();
    if angle_cols.is_empty() {
        let names: Vec<&str> = protocol.angles().iter().map(|a| a.column()).collect();
        return Err(reference_error(
            format!(
                "the reference CSV has none of the {} angle columns ({})",
                protocol.as_str(),
                names.join(", ")
            ),
            path,
        ));
    }
    let mut times = Vec::new();
    let mut values: Vec<Vec<Option<f64>>> = vec![Vec::new(); angle_cols.len()];
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let number = |col: usize| -> Result<Option<f64>, CompareError> {
            match cells.get(col).copied().unwrap_or("") {
                "" => Ok(None),
                s => s
                    .parse::<f64>()
                    .map(|v| v.is_finite().then_some(v))
                    .map_err(|_| {
                        reference_error(format!("line {}: {:?} is not a number", i + 1, s), path)
                    }),
            }
        };
        let t = number(time_col)?
            .ok_or_else(|| reference_error(format!("line {}: `time_s` is empty", i + 1), path))?;
        times.push(t);
        for (k, (_, col)) in angle_cols.iter().enumerate() {
            values[k].push(number(*col)?);
        }
    }
    if times.len() < 2 {
        return Err(reference_error(
            "the reference CSV has fewer than two rows",
            path,
        ));
    }
    let span = times[times.len() - 1] - times[0];
    if span.is_nan() || span <= 0.0 {
        return Err(reference_error("`time_s` does not increase", path));
    }
    let rate_hz = (times.len() - 1) as f64 / span;
    let worst = times
        .iter()
        .enumerate()
        .map(|(i, t)| (t - (times[0] + i as f64 / rate_hz)).abs() * rate_hz)
        .fold(0.0f64, f64::max);
    if worst > 0.25 {
        return Err(reference_error(
            format!(
                "`time_s` is not evenly spaced (a row is {worst:.2} samples off a constant {rate_hz:.3} Hz)"
            ),
            path,
        ));
    }
    Ok(angle_cols
        .iter()
        .zip(values)
        .map(|((angle, _), values)| {
            (
                *angle,
                SampledCurve {
                    rate_hz,
                    start_time_s: times[0],
                    values,
                },
            )
        })
        .collect())
}

/// The session's marker map for the trial (landmark → one label), completed by the preset
/// that fits the file for landmarks it leaves out.
fn c3d_marker_map(c3d: &C3dFile, trial: &Trial) -> MarkerMap {
    let mut map = MarkerPreset::detect(c3d, trial.side, trial.protocol)
        .map(|p| p.map(trial.side))
        .unwrap_or_default();
    if let Some(markers) = &trial.reference.as_ref().and_then(|r| r.markers.clone()) {
        for (landmark, label) in markers {
            map.landmarks
                .insert(landmark.clone(), Candidates::One(label.clone()));
        }
    }
    map
}

/// Reads a trial's marker-based reference, `None` when it has none.
///
/// # Errors
/// [`CompareError::Reference`] for an unknown kind, an unreadable or malformed CSV;
/// [`CompareError::C3d`] / [`CompareError::MarkerAngles`] for a C3D file that cannot give
/// the protocol's angles.
pub fn load_reference(
    session: &Session,
    trial: &Trial,
) -> Result<Option<ReferenceData>, CompareError> {
    let Some(reference) = &trial.reference else {
        return Ok(None);
    };
    let path: PathBuf = session.resolve(&reference.path);
    match reference.kind.as_str() {
        "csv" => {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| reference_error(format!("cannot read the reference: {e}"), &path))?;
            Ok(Some(ReferenceData {
                curves: parse_reference_csv(&text, trial.protocol, &path)?,
                events: None,
                events_source: None,
                description: "csv".to_string(),
                warnings: Vec::new(),
            }))
        }
        "c3d" => {
            let c3d = C3dFile::read(&path)?;
            let map = c3d_marker_map(&c3d, trial);
            let params = MarkerAngleParams {
                protocol: trial.protocol,
                side: trial.side,
                source: AngleSource::Markers,
                markers: Some(map.clone()),
                filter: None,
            };
            let angles = marker_angles(&c3d, &path, &params)?;
            let mut warnings = Vec::new();
            if !angles.unmapped_landmarks.is_empty() {
                warnings.push(format!(
                    "the reference's marker map leaves out {:?}; the angles that need them are not compared",
                    angles.unmapped_landmarks
                ));
            }
            let curves = angles
                .columns
                .iter()
                .filter(|c| c.values_deg.iter().any(Option::is_some))
                .filter_map(|c| Some((c.angle, angles.curve(c.angle)?)))
                .collect();
            let mut events_source = None;
            let file_events = leg_events(&c3d, trial.side);
            let events = if file_events.heel_strike.len() >= 2 {
                events_source = Some("c3d-events");
                Some(file_events)
            } else {
                match marker_events(&c3d, &path, &map, ZeniParams::default()) {
                    Ok(e) if e.heel_strike.len() >= 2 => {
                        events_source = Some("c3d-markers-zeni-2008");
                        Some(e)
                    }
                    _ => None,
                }
            };
            let description = format!(
                "c3d markers {}",
                angles
                    .markers_used
                    .iter()
                    .map(|(k, v)| format!("{k}={v}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            Ok(Some(ReferenceData {
                curves,
                events,
                events_source,
                description,
                warnings,
            }))
        }
        other => Err(reference_error(
            format!("unknown reference kind {other:?}; expected c3d or csv"),
            &path,
        )),
    }
}

/// The result of [`compare_trial`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrialComparison {
    /// The content of `metrics.json`.
    pub metrics: TrialMetrics,
    /// The marker-based angles aligned and resampled at the processed frames (filtered as
    /// the statistics were), in the protocol's order; `None` where the reference has no value.
    pub reference_rows: Vec<FrameAngles>,
    /// The offset used, seconds (marker-based time at video frame 0).
    pub sync_offset_s: f64,
    /// Angles that could not be compared, and why.
    pub warnings: Vec<String>,
}

/// One angle of a table's rows as a curve indexed by frame number from 0 (frames before
/// the first row are gaps).
fn curve_by_frame(rows: &[FrameAngles], index: usize) -> Vec<Option<f64>> {
    let len = rows.iter().map(|r| r.frame + 1).max().unwrap_or(0);
    let mut out = vec![None; len];
    for r in rows {
        out[r.frame] = r.angles_deg.get(index).copied().flatten();
    }
    out
}

/// Automatic alignment over every offset that leaves the default minimum overlap (20
/// frames) between the video frames of `rows` and the reference: without a `sync` the
/// program knows nothing of when either recording started.
fn search_every_overlap(rows: &[FrameAngles], fps: f64, reference: &SampledCurve) -> SyncParams {
    let defaults = SyncParams::default();
    let (Some(first), Some(last)) = (
        rows.iter().map(|r| r.frame).min(),
        rows.iter().map(|r| r.frame).max(),
    ) else {
        return defaults;
    };
    let overlap_s = defaults.min_overlap_frames as f64 / fps;
    let reference_end_s = reference.start_time_s
        + reference.values.len().saturating_sub(1) as f64 / reference.rate_hz;
    let lo = reference.start_time_s - last as f64 / fps + overlap_s;
    let hi = reference_end_s - first as f64 / fps - overlap_s;
    if hi.is_finite() && lo.is_finite() && hi > lo {
        SyncParams {
            center_s: 0.5 * (lo + hi),
            max_lag_s: 0.5 * (hi - lo),
            ..defaults
        }
    } else {
        defaults
    }
}

/// Compares a trial's markerless `rows` (sampled at `fps`, frame `k` at video time
/// `k / fps`) with its reference: one offset for the whole trial (`mb_time_at_frame0_s`, or
/// found automatically on the angle whose markerless range is largest, over every offset
/// that leaves 20 frames of overlap), then every angle the reference has, `filter` applied
/// to both systems when given.
///
/// # Errors
/// [`CompareError::TooFewFrames`] when no angle has two frames both systems cover; the
/// filter's and the alignment's errors.
pub fn compare_trial(
    trial_name: &str,
    protocol: Protocol,
    rows: &[FrameAngles],
    fps: f64,
    reference: &ReferenceData,
    mb_time_at_frame0_s: Option<f64>,
    filter: Option<ButterworthParams>,
) -> Result<TrialComparison, CompareError> {
    let angles = protocol.angles();
    let pairs: Vec<(usize, Angle, &SampledCurve)> = angles
        .iter()
        .enumerate()
        .filter_map(|(i, a)| {
            let (_, c) = reference.curves.iter().find(|(ra, _)| ra == a)?;
            Some((i, *a, c))
        })
        .collect();
    let (offset_s, sync_method) = match mb_time_at_frame0_s {
        Some(o) => (o, SyncMethod::Session),
        None => {
            let &(index, _, curve) = pairs
                .iter()
                .max_by(|a, b| {
                    range_of(&curve_by_frame(rows, a.0))
                        .total_cmp(&range_of(&curve_by_frame(rows, b.0)))
                })
                .ok_or(CompareError::TooFewFrames { n: 0, needed: 2 })?;
            let auto = compare_angle(
                &curve_by_frame(rows, index),
                fps,
                curve,
                CompareParams {
                    filter,
                    alignment: Alignment::Automatic(search_every_overlap(rows, fps, curve)),
                },
            )?;
            (auto.metrics.sync_offset_s, SyncMethod::CrossCorrelation)
        }
    };
    let mut metrics = TrialMetrics::new(
        trial_name,
        sync_method,
        filter.map(|f| FilterInfo::butterworth(f.cutoff_hz)),
    );
    let mut warnings = Vec::new();
    let mut reference_rows: Vec<FrameAngles> = rows
        .iter()
        .map(|r| FrameAngles {
            frame: r.frame,
            time_s: r.time_s,
            angles_deg: vec![None; angles.len()],
            quality: 1.0,
        })
        .collect();
    let mut last_error = None;
    for (index, angle, curve) in pairs {
        let params = CompareParams {
            alignment: Alignment::Known {
                mb_time_at_frame0_s: offset_s,
            },
            filter,
        };
        match compare_angle(&curve_by_frame(rows, index), fps, curve, params) {
            Ok(c) => {
                metrics.angles.insert(angle.column().to_string(), c.metrics);
                for r in &mut reference_rows {
                    r.angles_deg[index] = c.marker_based.get(r.frame).copied().flatten();
                }
            }
            Err(e) => {
                warnings.push(format!("{} not compared: {e}", angle.column()));
                last_error = Some(e);
            }
        }
    }
    if metrics.angles.is_empty() {
        return Err(last_error.unwrap_or(CompareError::TooFewFrames { n: 0, needed: 2 }));
    }
    Ok(TrialComparison {
        metrics,
        reference_rows,
        sync_offset_s: offset_s,
        warnings,
    })
}

/// `reference_angles.csv`: `frame,time_s,` then the protocol's angle columns (the
/// marker-based angles at the video frames); empty cells where there is no value.
pub fn reference_angles_csv(protocol: Protocol, rows: &[FrameAngles]) -> String {
    let mut out = String::from("frame,time_s");
    for a in protocol.angles() {
        out.push(',');
        out.push_str(a.column());
    }
    out.push('\n');
    for r in rows {
        let _ = write!(out, "{},{:.6}", r.frame, r.time_s);
        for v in &r.angles_deg {
            out.push(',');
            if let Some(v) = v.filter(|v| v.is_finite()) {
                let _ = write!(out, "{v:.4}");
            }
        }
        out.push('\n');
    }
    out
}

/// Events on the reference's clock (sample indices at `rate_hz`) moved to video frames:
/// frame = round((sample / rate − offset) × fps); events before frame 0 are dropped.
pub fn reference_events_to_frames(
    events: &LegEvents,
    rate_hz: f64,
    sync_offset_s: f64,
    fps: f64,
) -> LegEvents {
    let convert = |samples: &[usize]| -> Vec<usize> {
        samples
            .iter()
            .filter_map(|&s| {
                let f = ((s as f64 / rate_hz - sync_offset_s) * fps).round();
                (f >= 0.0).then_some(f as usize)
            })
            .collect()
    };
    LegEvents {
        heel_strike: convert(&events.heel_strike),
        toe_off: convert(&events.toe_off),
    }
}

/// One trial's input to [`variability_groups`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrialCurves {
    /// Trial name.
    pub name: String,
    /// Protocol.
    pub protocol: Protocol,
    /// Walking direction.
    pub direction: WalkingDirection,
    /// Leg in focus.
    pub side: Side,
    /// The marker-based angles at the video frames (`reference_angles.csv`).
    pub reference_rows: Vec<FrameAngles>,
    /// Gait events, video frames.
    pub events: LegEvents,
}

/// Intra-subject variability of one group of trials.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupVariability {
    /// Protocol of the group.
    pub protocol: &'static str,
    /// Walking direction of the group.
    pub direction: &'static str,
    /// Leg in focus of the group.
    pub side: &'static str,
    /// `cycle` (heel strike to heel strike) or `stance` (heel strike to toe off, `ankle-foot`).
    pub phase: &'static str,
    /// Trials whose curves were compared.
    pub trials: Vec<String>,
    /// Trials of the group left out (no complete phase), with the reason.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub left_out: Vec<String>,
    /// Per angle column, `rmsd_v_max`, `delta_v_max` and the number of trials.
    pub angles: BTreeMap<String, Variability>,
}

/// The mean of a trial's time-normalised phases, point by point (a point with no value in
/// any phase is a gap).
fn mean_of(curves: &[Vec<Option<f64>>]) -> Vec<Option<f64>> {
    (0..NORMALISED_POINTS)
        .map(|k| {
            let v: Vec<f64> = curves.iter().filter_map(|c| c[k]).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        })
        .collect()
}

/// `rmsd_v_max` and `delta_v_max` per group of trials with the same protocol, direction and
/// leg: each trial's marker-based curve is time-normalised to 101 points over every phase its
/// events bound (stance for `ankle-foot`, the whole cycle otherwise), its phases averaged
/// into one curve per trial, and the indexes taken over every pair of trials. Groups with
/// fewer than two usable trials are left out.
pub fn variability_groups(trials: &[TrialCurves]) -> Vec<GroupVariability> {
    let mut groups: Vec<GroupVariability> = Vec::new();
    let mut curves: Vec<BTreeMap<Angle, Vec<Vec<Option<f64>>>>> = Vec::new();
    for t in trials {
        let stance = t.protocol == Protocol::AnkleFoot;
        let gi = match groups.iter().position(|g| {
            g.protocol == t.protocol.as_str()
                && g.direction == t.direction.as_str()
                && g.side == t.side.as_str()
        }) {
            Some(i) => i,
            None => {
                groups.push(GroupVariability {
                    protocol: t.protocol.as_str(),
                    direction: t.direction.as_str(),
                    side: t.side.as_str(),
                    phase: if stance { "stance" } else { "cycle" },
                    trials: Vec::new(),
                    left_out: Vec::new(),
                    angles: BTreeMap::new(),
                });
                curves.push(BTreeMap::new());
                groups.len() - 1
            }
        };
        let bounds = phases(&t.events, stance);
        let mut used = false;
        for (index, &angle) in t.protocol.angles().iter().enumerate() {
            let curve = curve_by_frame(&t.reference_rows, index);
            let normalised = normalised_phases(&curve, &bounds);
            let normalised: Vec<_> = normalised
                .into_iter()
                .filter(|c| c.iter().filter(|v| v.is_some()).count() >= 2)
                .collect();
            if normalised.is_empty() {
                continue;
            }
            used = true;
            curves[gi]
                .entry(angle)
                .or_default()
                .push(mean_of(&normalised));
        }
        if used {
            groups[gi].trials.push(t.name.clone());
        } else {
            groups[gi].left_out.push(format!(
                "{}: no complete {} with marker-based values",
                t.name,
                if stance { "stance" } else { "cycle" }
            ));
        }
    }
    for (g, c) in groups.iter_mut().zip(curves) {
        for (angle, list) in c {
            if let Ok(v) = variability(&list) {
                g.angles.insert(angle.column().to_string(), v);
            }
        }
    }
    groups.retain(|g| !g.angles.is_empty());
    groups
}

/// The content of `DIR/metrics_summary.json` (an extension of the spec's file layout).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricsSummaryFile {
    /// Always `sagitta-metrics-summary`.
    pub format: &'static str,
    /// Format version, 1.
    pub version: u32,
    /// The subject's ID, when the session has one.
    pub subject: Option<String>,
    /// Per trial with a reference: its `metrics.json`.
    pub trials: BTreeMap<String, serde_json::Value>,
    /// Per group of trials, the intra-subject variability.
    pub groups: Vec<GroupVariability>,
}

impl MetricsSummaryFile {
    /// Pretty JSON text.
    pub fn to_json(&self) -> String {
        // Plain structs, maps and finite or `None` numbers: serialising cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

fn read_optional(path: &Path) -> Result<Option<String>, CompareError> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(CompareError::Io {
            action: "read",
            source,
            path: path.to_path_buf(),
        }),
    }
}

/// The events a trial's results are normalised with: the session's (two heel strikes or
/// more), else those `DIR/<trial>/events.json` says it used.
///
/// # Errors
/// [`CompareError::Io`] / [`CompareError::Reference`] for an unreadable or malformed
/// `events.json`.
pub fn results_events(trial: &Trial, trial_dir: &Path) -> Result<Option<LegEvents>, CompareError> {
    if let Some(e) = trial.events.as_ref().filter(|e| e.heel_strike.len() >= 2) {
        return Ok(Some(LegEvents {
            heel_strike: e.heel_strike.clone(),
            toe_off: e.toe_off.clone(),
        }));
    }
    let path = trial_dir.join("events.json");
    let Some(text) = read_optional(&path)? else {
        return Ok(None);
    };
    let file: EventsFile = serde_json::from_str(&text)
        .map_err(|e| reference_error(format!("events.json is not valid: {e}"), &path))?;
    Ok(file.used.is_some().then(|| file.used_events()))
}

/// Reads every trial's `reference_angles.csv`, `metrics.json` and events in `results_dir`,
/// computes [`variability_groups`], writes `results_dir/metrics_summary.json` and adds each
/// group's `variability` to the `metrics.json` of its trials. Returns the summary, `None`
/// (and writes nothing) when no trial has a `metrics.json`.
///
/// # Errors
/// [`CompareError::Io`] for a file that cannot be read or written;
/// [`CompareError::Reference`] for a malformed one.
pub fn write_metrics_summary(
    session: &Session,
    results_dir: &Path,
) -> Result<Option<MetricsSummaryFile>, CompareError> {
    let mut trials = BTreeMap::new();
    let mut curves = Vec::new();
    for trial in &session.trials {
        let dir = results_dir.join(&trial.name);
        let metrics_path = dir.join("metrics.json");
        let Some(text) = read_optional(&metrics_path)? else {
            continue;
        };
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            reference_error(format!("metrics.json is not valid: {e}"), &metrics_path)
        })?;
        trials.insert(trial.name.clone(), value);
        let reference_path = dir.join("reference_angles.csv");
        let Some(text) = read_optional(&reference_path)? else {
            continue;
        };
        let rows =
            crate::report::parse_angles_table(&text, trial.protocol, trial.fps, &reference_path)
                .map_err(|e| reference_error(e.to_string(), &reference_path))?;
        let Some(events) = results_events(trial, &dir)? else {
            continue;
        };
        curves.push(TrialCurves {
            name: trial.name.clone(),
            protocol: trial.protocol,
            direction: trial.direction,
            side: trial.side,
            reference_rows: rows,
            events,
        });
    }
    if trials.is_empty() {
        return Ok(None);
    }
    let groups = variability_groups(&curves);
    let write = |path: &Path, text: String| {
        write_atomic(path, text.as_bytes()).map_err(|source| CompareError::Io {
            action: "write",
            source,
            path: path.to_path_buf(),
        })
    };
    for g in &groups {
        for name in &g.trials {
            let Some(value) = trials.get_mut(name) else {
                continue;
            };
            if let Some(object) = value.as_object_mut() {
                object.insert(
                    "variability".to_string(),
                    serde_json::to_value(&g.angles).unwrap_or_default(),
                );
                let text = serde_json::to_string_pretty(value).unwrap_or_default();
                write(&results_dir.join(name).join("metrics.json"), text)?;
            }
        }
    }
    let summary = MetricsSummaryFile {
        format: "sagitta-metrics-summary",
        version: 1,
        subject: session.subject.as_ref().and_then(|s| s.id.clone()),
        trials,
        groups,
    };
    write(&results_dir.join("metrics_summary.json"), summary.to_json())?;
    Ok(Some(summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} != {b} (±{tol})");
    }

    #[test]
    fn reference_csv_gives_evenly_sampled_curves() {
        let text = "time_s,knee_flexion_deg,other\n0.50,10,1\n0.51,,2\n0.52,12.5,3\n";
        let curves = parse_reference_csv(text, Protocol::Knee, Path::new("r.csv")).expect("parsed");
        assert_eq!(curves.len(), 1);
        let (angle, c) = &curves[0];
        assert_eq!(*angle, Angle::KneeFlexion);
        close(c.rate_hz, 100.0, 1e-9);
        close(c.start_time_s, 0.5, 1e-12);
        assert_eq!(c.values, [Some(10.0), None, Some(12.5)]);
        let uneven = "time_s,knee_flexion_deg\n0,1\n0.01,1\n0.05,1\n";
        assert!(parse_reference_csv(uneven, Protocol::Knee, Path::new("r.csv")).is_err());
        let none = "time_s,hip_flexion_deg\n0,1\n0.01,1\n";
        let e = parse_reference_csv(none, Protocol::Knee, Path::new("r.csv"))
            .expect_err("no knee column");
        assert!(e.to_string().contains("knee_flexion_deg"), "{e}");
    }

    fn rows_of(values: &[f64], first: usize, fps: f64) -> Vec<FrameAngles> {
        values
            .iter()
            .enumerate()
            .map(|(i, v)| FrameAngles {
                frame: first + i,
                time_s: (first + i) as f64 / fps,
                angles_deg: vec![Some(*v)],
                quality: 1.0,
            })
            .collect()
    }

    fn knee(t: f64) -> f64 {
        30.0 + 20.0 * (2.0 * std::f64::consts::PI * (0.6 * t + 0.3 * t * t)).sin()
    }

    #[test]
    fn one_offset_per_trial_known_or_found() {
        // Reference at 100 Hz from 0 s; video frames 5..=64 at 25 fps see the reference's
        // time + 0.3 s, 2° higher.
        let reference = ReferenceData {
            curves: vec![(
                Angle::KneeFlexion,
                SampledCurve {
                    rate_hz: 100.0,
                    start_time_s: 0.0,
                    values: (0..400).map(|i| Some(knee(i as f64 / 100.0))).collect(),
                },
            )],
            events: None,
            events_source: None,
            description: "csv".into(),
            warnings: Vec::new(),
        };
        let values: Vec<f64> = (5..65).map(|f| knee(f as f64 / 25.0 + 0.3) + 2.0).collect();
        let rows = rows_of(&values, 5, 25.0);
        let known = compare_trial(
            "t",
            Protocol::Knee,
            &rows,
            25.0,
            &reference,
            Some(0.3),
            None,
        )
        .expect("compared");
        let m = known.metrics.angles["knee_flexion_deg"];
        close(m.delta_deg, 2.0, 0.02);
        assert!(m.rmsd_deg < 0.05, "{}", m.rmsd_deg);
        assert!(m.r.expect("r") > 0.999);
        assert_eq!(m.n, 60);
        assert_eq!(known.metrics.sync_method, SyncMethod::Session);
        // The resampled reference sits at the video frames: frame 10 ↔ 0.7 s.
        let r10 = known.reference_rows[5].angles_deg[0].expect("value");
        assert_eq!(known.reference_rows[5].frame, 10);
        close(r10, knee(0.7), 0.05);

        let auto = compare_trial(
            "t",
            Protocol::Knee,
            &rows,
            25.0,
            &reference,
            None,
            Some(ButterworthParams { cutoff_hz: 6.0 }),
        )
        .expect("compared");
        close(auto.sync_offset_s, 0.3, 1e-3);
        assert_eq!(auto.metrics.sync_method, SyncMethod::CrossCorrelation);
        assert_eq!(
            auto.metrics.filter.map(|f| f.cutoff_hz),
            Some(6.0),
            "the filter is stated"
        );
        close(auto.metrics.angles["knee_flexion_deg"].delta_deg, 2.0, 0.05);
        let csv = reference_angles_csv(Protocol::Knee, &auto.reference_rows);
        assert!(csv.starts_with("frame,time_s,knee_flexion_deg\n5,0.200000,"));
    }

    #[test]
    fn variability_between_two_trials_with_known_differences() {
        // Two cycles per trial (heel strikes 10, 110, 210 at the video frames: 100 frames a
        // cycle, so the 101 points fall on frames and no interpolation blurs). Trial b is
        // trial a + 1.5° plus a 0.4°-amplitude sine at the cycle frequency, so over every
        // normalised cycle delta = 1.5 and rmsd = 0.4 / sqrt(2) (mean removed, whole period).
        let cycle = |f: usize| 2.0 * std::f64::consts::PI * (f as f64 - 10.0) / 100.0;
        let trial = |name: &str, extra: &dyn Fn(usize) -> f64| TrialCurves {
            name: name.into(),
            protocol: Protocol::Knee,
            direction: WalkingDirection::LeftToRight,
            side: Side::Right,
            reference_rows: (0..220)
                .map(|f| FrameAngles {
                    frame: f,
                    time_s: f as f64 / 50.0,
                    angles_deg: vec![Some(30.0 + 25.0 * cycle(f).cos() + extra(f))],
                    quality: 1.0,
                })
                .collect(),
            events: LegEvents {
                heel_strike: vec![10, 110, 210],
                toe_off: vec![70, 170],
            },
        };
        let a = trial("a", &|_| 0.0);
        let b = trial("b", &|f| 1.5 + 0.4 * cycle(f).sin());
        let mut other_side = trial("c", &|_| 50.0);
        other_side.side = Side::Left;
        let groups = variability_groups(&[a, b, other_side]);
        assert_eq!(groups.len(), 1, "the left trial alone makes no group");
        let g = &groups[0];
        assert_eq!(g.trials, ["a", "b"]);
        assert_eq!(g.phase, "cycle");
        let v = g.angles["knee_flexion_deg"];
        assert_eq!(v.trials, 2);
        close(v.delta_v_max_deg, 1.5, 1e-9);
        // 101 points over a closed period count the end twice: sum of sin² over k = 0..100
        // of sin(2πk/100) is 50, so the RMS is 0.4·sqrt(50/101).
        close(v.rmsd_v_max_deg, 0.4 * (50.0f64 / 101.0).sqrt(), 1e-9);
    }

    #[test]
    fn reference_events_move_to_video_frames() {
        let e = LegEvents {
            heel_strike: vec![10, 130],
            toe_off: vec![85],
        };
        // 100 Hz reference, offset 0.3 s, 25 fps: sample 130 = 1.3 s → video 1.0 s → frame 25.
        let v = reference_events_to_frames(&e, 100.0, 0.3, 25.0);
        assert_eq!(v.heel_strike, [25]);
        assert_eq!(v.toe_off, [14]);
    }
}
