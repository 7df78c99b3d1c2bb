//! The clinical gait report (issue 7): gait-cycle normalisation, clinical parameters,
//! normative comparison and the PDF.
//!
//! Entry points:
//! - [`load_report_input`] reads a session file and a results folder (`<trial>/angles.csv`,
//!   `metrics.json`, `tracking.csv` …) into a [`ReportInput`]; `sagitta report` calls it.
//! - [`analyse`] turns a [`ReportInput`] into the report's numbers ([`Analysis`]).
//! - [`write_report`] writes the A4 PDF.
//!
//! [`normative`] holds the embedded Schwartz 2008 curves, [`cycles`] the normalisation and
//! the per-cycle parameters.

pub mod cycles;
pub mod normative;
mod pdf;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::compare::metrics::{AngleMetrics, Variability, NORMALISED_POINTS};
use crate::compare::trial_metrics::results_events;
use crate::io::results::FrameAngles;
use crate::io::session::{
    Anthropometrics, Calibration, Session, SessionError, Side, Subject, Trial,
};
use crate::kinematics::{Angle, Protocol, Segment};

use cycles::{
    cycle_values, gait_profile_score, gait_variable_score, mean_curve, normalise_cycles, strides,
    MeanSd, NormalisedCycle, Phase, Stride,
};
use normative::{dimensionless_speed, NormCurve, Normative, SpeedClass};

/// What can go wrong making a report. Paths come last in the messages.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A file could not be read or written.
    #[error("cannot {action} {what}: {source}: {path}")]
    Io {
        /// `read` or `write`.
        action: &'static str,
        /// What the file is (`angles.csv`, `the report` …).
        what: &'static str,
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The session file is unusable.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A results table is malformed.
    #[error("line {line}: {reason}: {path}")]
    Table {
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// `metrics.json` is malformed.
    #[error("metrics file is not valid: {reason}: {path}")]
    Metrics {
        /// What the parser said.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// No trial of the session has results in the folder.
    #[error("no trial of the session has an angles.csv in the results folder (run `sagitta run` first): {results_dir}")]
    NoResults {
        /// The results folder.
        results_dir: PathBuf,
    },
    /// The embedded normative data are malformed (a build defect).
    #[error("normative data: {reason}")]
    Normative {
        /// What is wrong.
        reason: String,
    },
    /// The PDF could not be produced.
    #[error("PDF: {reason}")]
    Pdf {
        /// What the PDF library said.
        reason: String,
    },
}

/// Comparison statistics read back from `metrics.json`.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct MetricsSummary {
    /// How the marker-based curve was aligned (`session`, `cross-correlation`, `events`).
    #[serde(default)]
    pub sync_method: Option<String>,
    /// Per angle column, `delta`, `rmsd`, `r`, `n`, `sync_offset_s`.
    #[serde(default)]
    pub angles: BTreeMap<String, AngleMetrics>,
    /// Per angle column, `rmsd_v_max` and `delta_v_max` across trials.
    #[serde(default)]
    pub variability: BTreeMap<String, Variability>,
}

/// The results of one trial, as the report needs them.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialResults {
    /// The trial as the session describes it (name, protocol, side, fps, events).
    pub trial: Trial,
    /// The markerless angles, one row per processed frame, in [`Protocol::angles`] order.
    pub rows: Vec<FrameAngles>,
    /// The comparison statistics when a marker-based reference was compared.
    pub metrics: Option<MetricsSummary>,
    /// The marker-based angles resampled at the video frames (same columns as `rows`).
    pub marker_based: Option<Vec<FrameAngles>>,
    /// Forward position, image pixels, of a tracked point on the distal leg per frame
    /// (`(frame, x_px)`), for the stride length; empty when unknown.
    pub leg_x_px: Vec<(usize, f64)>,
}

/// Everything the report is made from.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportInput {
    /// The subject (ID, age, notes).
    pub subject: Option<Subject>,
    /// The session's calibration.
    pub calibration: Option<Calibration>,
    /// The session's body measurements.
    pub anthropometrics_mm: Option<Anthropometrics>,
    /// Session date as recorded in the session file (`session_date` or `date`), if any.
    pub session_date: Option<String>,
    /// The trials that have results.
    pub trials: Vec<TrialResults>,
    /// Things the loader left out or worked around, printed in the report.
    pub warnings: Vec<String>,
}

impl ReportInput {
    /// The session-wide parts of `session` with the given trial results.
    pub fn from_session(session: &Session, trials: Vec<TrialResults>) -> Self {
        let session_date = ["session_date", "date"]
            .iter()
            .find_map(|k| session.extra.get(*k)?.as_str().map(str::to_string));
        Self {
            subject: session.subject.clone(),
            calibration: session.calibration.clone(),
            anthropometrics_mm: session.anthropometrics_mm.clone(),
            session_date,
            trials,
            warnings: Vec::new(),
        }
    }

    /// Image scale, millimetres per pixel, when the calibration gives one.
    pub fn mm_per_px(&self) -> Option<f64> {
        self.calibration
            .as_ref()?
            .mm_per_px
            .filter(|s| s.is_finite() && *s > 0.0)
    }
}

/// Options of [`write_report`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReportOptions {
    /// Printed at the top of every page. Default: `Gait laboratory`.
    pub lab_name: String,
    /// Leave the subject's name and ID out of the file. Default: false.
    pub pseudonymise: bool,
    /// Printed instead of the ID when pseudonymising. Default: none (`pseudonymised`).
    pub pseudonym: Option<String>,
    /// Normative speed class; `None` chooses it from the walking speed (or `Free`).
    pub speed_class: Option<SpeedClass>,
    /// Session date, overriding the session file's. Default: none.
    pub session_date: Option<String>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            lab_name: "Gait laboratory".to_string(),
            pseudonymise: false,
            pseudonym: None,
            speed_class: None,
            session_date: None,
        }
    }
}

/// Parses a table laid out like `angles.csv` (`frame`, optional `time_s`, angle columns by
/// name, optional `quality`), keeping `protocol`'s angle columns in [`Protocol::angles`]
/// order; a missing angle column or an empty cell is `None`.
///
/// # Errors
/// [`ReportError::Table`] when the header has no `frame` column or a cell is not a number.
pub fn parse_angles_table(
    text: &str,
    protocol: Protocol,
    fps: Option<f64>,
    path: &Path,
) -> Result<Vec<FrameAngles>, ReportError> {
    let bad = |line: usize, reason: String| ReportError::Table {
        line,
        reason,
        path: path.to_path_buf(),
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Ok(Vec::new());
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| columns.iter().position(|c| *c == name);
    let frame_col = find("frame").ok_or_else(|| bad(1, "no `frame` column".to_string()))?;
    let time_col = find("time_s");
    let quality_col = find("quality");
    let angle_cols: Vec<Option<usize>> =
        protocol.angles().iter().map(|a| find(a.column())).collect();
    let mut rows = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let number = |col: usize, name: &str| -> Result<Option<f64>, ReportError> {
            match cells.get(col).copied().unwrap_or("") {
                "" => Ok(None),
                s => s
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|_| bad(i + 1, format!("`{name}` is not a number: {s:?}"))),
            }
        };
        let frame = cells
            .get(frame_col)
            .and_then(|s| s.parse::<usize>().ok())
            .ok_or_else(|| bad(i + 1, "`frame` is not a frame number".to_string()))?;
        let time_s = match time_col {
            Some(c) => number(c, "time_s")?,
            None => None,
        }
        .or_else(|| fps.map(|f| frame as f64 / f))
        .unwrap_or(f64::NAN);
        let mut angles_deg = Vec::with_capacity(angle_cols.len());
        for (col, angle) in angle_cols.iter().zip(protocol.angles()) {
            angles_deg.push(match col {
                Some(c) => number(*c, angle.column())?,
                None => None,
            });
        }
        let quality = match quality_col {
            Some(c) => number(c, "quality")?.unwrap_or(1.0),
            None => 1.0,
        };
        rows.push(FrameAngles {
            frame,
            time_s,
            angles_deg,
            quality,
        });
    }
    Ok(rows)
}

/// Per frame, the mean forward position of the active patches of the most distal tracked
/// leg segment (foot or rearfoot, else shank) in `tracking.csv` text.
fn leg_x_from_tracking(text: &str) -> Vec<(usize, f64)> {
    let mut lines = text.lines();
    let Some(header) = lines.next() else {
        return Vec::new();
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |n: &str| cols.iter().position(|c| *c == n);
    let (Some(fc), Some(sc), Some(xc)) = (find("frame"), find("segment"), find("x")) else {
        return Vec::new();
    };
    let ac = find("active");
    let mut by_segment: BTreeMap<&str, BTreeMap<usize, (f64, usize)>> = BTreeMap::new();
    for line in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let (Some(frame), Some(segment), Some(x)) = (
            cells.get(fc).and_then(|s| s.parse::<usize>().ok()),
            cells.get(sc).copied(),
            cells.get(xc).and_then(|s| s.parse::<f64>().ok()),
        ) else {
            continue;
        };
        if ac.and_then(|c| cells.get(c)).is_some_and(|a| *a == "0") || !x.is_finite() {
            continue;
        }
        let e = by_segment
            .entry(segment)
            .or_default()
            .entry(frame)
            .or_insert((0.0, 0));
        e.0 += x;
        e.1 += 1;
    }
    let preferred = [
        Segment::Foot,
        Segment::Rearfoot,
        Segment::Shank,
        Segment::Forefoot,
    ];
    preferred
        .iter()
        .find_map(|s| by_segment.get(s.as_str()))
        .map(|frames| {
            frames
                .iter()
                .map(|(&f, &(sum, n))| (f, sum / n as f64))
                .collect()
        })
        .unwrap_or_default()
}

fn read_text(path: &Path, what: &'static str) -> Result<Option<String>, ReportError> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(ReportError::Io {
            action: "read",
            what,
            source,
            path: path.to_path_buf(),
        }),
    }
}

/// Reads the session file and, per trial, `results_dir/<trial>/angles.csv` (required;
/// trials without it are left out with a warning), `metrics.json`, `tracking.csv` (for the
/// stride length), `reference_angles.csv` (the marker-based angles at the video frames,
/// laid out like `angles.csv`) and, for a trial whose session has no events, the events
/// `events.json` says were used, when present.
///
/// # Errors
/// [`ReportError::Session`] for the session file; [`ReportError::Table`] or
/// [`ReportError::Metrics`] for a malformed results file; [`ReportError::NoResults`] when no
/// trial has an `angles.csv`.
pub fn load_report_input(
    session_path: &Path,
    results_dir: &Path,
) -> Result<ReportInput, ReportError> {
    let session = Session::load(session_path)?;
    let mut trials = Vec::new();
    let mut warnings = Vec::new();
    for trial in &session.trials {
        let dir = results_dir.join(&trial.name);
        let angles_path = dir.join("angles.csv");
        let Some(text) = read_text(&angles_path, "angles.csv")? else {
            warnings.push(format!(
                "trial {}: no angles.csv in the results folder; left out",
                trial.name
            ));
            continue;
        };
        let rows = parse_angles_table(&text, trial.protocol, trial.fps, &angles_path)?;
        let metrics_path = dir.join("metrics.json");
        let metrics = read_text(&metrics_path, "metrics.json")?
            .map(|t| {
                serde_json::from_str::<MetricsSummary>(&t).map_err(|e| ReportError::Metrics {
                    reason: e.to_string(),
                    path: metrics_path.clone(),
                })
            })
            .transpose()?;
        let reference_path = dir.join("reference_angles.csv");
        let marker_based = read_text(&reference_path, "reference_angles.csv")?
            .map(|t| parse_angles_table(&t, trial.protocol, trial.fps, &reference_path))
            .transpose()?;
        let leg_x_px = read_text(&dir.join("tracking.csv"), "tracking.csv")?
            .map(|t| leg_x_from_tracking(&t))
            .unwrap_or_default();
        let mut trial = trial.clone();
        if trial
            .events
            .as_ref()
            .is_none_or(|e| e.heel_strike.len() < 2)
        {
            // `sagitta run` writes the events it found (reference or tracked foot).
            if let Some(found) = results_events(&trial, &dir).map_err(|e| ReportError::Metrics {
                reason: e.to_string(),
                path: dir.join("events.json"),
            })? {
                trial.events = Some(crate::io::session::Events {
                    heel_strike: found.heel_strike,
                    toe_off: found.toe_off,
                    ..Default::default()
                });
            }
        }
        if trial
            .events
            .as_ref()
            .is_none_or(|e| e.heel_strike.len() < 2)
        {
            warnings.push(format!(
                "trial {}: fewer than two heel strikes; no gait cycle to normalise",
                trial.name
            ));
        }
        trials.push(TrialResults {
            trial,
            rows,
            metrics,
            marker_based,
            leg_x_px,
        });
    }
    if trials.is_empty() {
        return Err(ReportError::NoResults {
            results_dir: results_dir.to_path_buf(),
        });
    }
    let mut input = ReportInput::from_session(&session, trials);
    input.warnings = warnings;
    Ok(input)
}

/// The phase an angle of a protocol is normalised over: stance for `ankle-foot` (the camera
/// sees the shank–foot complex during stance only), the whole cycle otherwise.
pub const fn phase_of(protocol: Protocol) -> Phase {
    match protocol {
        Protocol::AnkleFoot => Phase::Stance,
        _ => Phase::Cycle,
    }
}

/// A human name for an angle ("Hip flexion" …).
pub const fn angle_title(angle: Angle) -> &'static str {
    match angle {
        Angle::HipFlexion => "Hip flexion/extension",
        Angle::KneeFlexion => "Knee flexion/extension",
        Angle::AnkleDorsiflexion => "Ankle dorsi/plantarflexion",
        Angle::ForefootDorsiflexion => "Forefoot dorsiflexion (rel. rearfoot)",
    }
}

/// One cycle of one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialCycle {
    /// The trial's name.
    pub trial: String,
    /// The normalised markerless curve.
    pub cycle: NormalisedCycle,
    /// The marker-based curve over the same phase, when present.
    pub marker_based_deg: Option<Vec<Option<f64>>>,
}

/// Mean ± SD over cycles of each clinical value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ValueSummary {
    /// At initial contact, degrees.
    pub initial_contact_deg: Option<MeanSd>,
    /// At toe off, degrees.
    pub toe_off_deg: Option<MeanSd>,
    /// Maximum, degrees.
    pub max_deg: Option<MeanSd>,
    /// Where the maximum is, percent.
    pub max_at_percent: Option<MeanSd>,
    /// Minimum, degrees.
    pub min_deg: Option<MeanSd>,
    /// Where the minimum is, percent.
    pub min_at_percent: Option<MeanSd>,
    /// Range of motion, degrees.
    pub rom_deg: Option<MeanSd>,
    /// Maximum during stance, degrees.
    pub stance_max_deg: Option<MeanSd>,
    /// Minimum during stance, degrees.
    pub stance_min_deg: Option<MeanSd>,
    /// Maximum during swing, degrees.
    pub swing_max_deg: Option<MeanSd>,
    /// Minimum during swing, degrees.
    pub swing_min_deg: Option<MeanSd>,
}

impl ValueSummary {
    /// Of curves with their toe-off percentages.
    pub fn of(curves: &[(&[Option<f64>], Option<f64>)]) -> Self {
        let values: Vec<_> = curves
            .iter()
            .filter_map(|(c, to)| cycle_values(c, *to))
            .collect();
        let f = |get: &dyn Fn(&cycles::CycleValues) -> Option<f64>| {
            MeanSd::of(values.iter().filter_map(get))
        };
        Self {
            initial_contact_deg: f(&|v: &cycles::CycleValues| v.initial_contact_deg),
            toe_off_deg: f(&|v: &cycles::CycleValues| v.toe_off_deg),
            max_deg: f(&|v: &cycles::CycleValues| Some(v.max_deg)),
            max_at_percent: f(&|v: &cycles::CycleValues| Some(v.max_at_percent)),
            min_deg: f(&|v: &cycles::CycleValues| Some(v.min_deg)),
            min_at_percent: f(&|v: &cycles::CycleValues| Some(v.min_at_percent)),
            rom_deg: f(&|v: &cycles::CycleValues| Some(v.rom_deg)),
            stance_max_deg: f(&|v: &cycles::CycleValues| v.stance_max_deg),
            stance_min_deg: f(&|v: &cycles::CycleValues| v.stance_min_deg),
            swing_max_deg: f(&|v: &cycles::CycleValues| v.swing_max_deg),
            swing_min_deg: f(&|v: &cycles::CycleValues| v.swing_min_deg),
        }
    }
}

/// The cycles of one side in one panel.
#[derive(Clone, Debug, PartialEq)]
pub struct SideCurves {
    /// Left or right.
    pub side: Side,
    /// Every cycle of every trial of this side.
    pub cycles: Vec<TrialCycle>,
    /// Point-by-point mean ± SD of the markerless cycles.
    pub mean: Vec<Option<MeanSd>>,
    /// Point-by-point mean ± SD of the marker-based cycles (empty without any).
    pub marker_mean: Vec<Option<MeanSd>>,
    /// Toe off, percent of the phase, over cycles.
    pub toe_off_percent: Option<MeanSd>,
    /// Peaks, ROM, values at IC and TO over cycles.
    pub values: ValueSummary,
    /// The adapted Gait Variable Score over cycles, degrees (`None` without normative data).
    pub variable_score_deg: Option<MeanSd>,
}

/// One joint's plot and table: an angle over one phase.
#[derive(Clone, Debug, PartialEq)]
pub struct JointPanel {
    /// The angle.
    pub angle: Angle,
    /// Cycle or stance.
    pub phase: Phase,
    /// Normative mean ± SD over the same phase, when the normative data have this angle.
    pub norm: Option<NormCurve>,
    /// Normative values (peaks, ROM, IC, TO) of the normative mean curve.
    pub norm_values: Option<ValueSummary>,
    /// Normative foot off, percent of the phase (cycle phase only).
    pub norm_toe_off_percent: Option<f64>,
    /// Left first, then right; sides without cycles are left out.
    pub sides: Vec<SideCurves>,
}

/// Time–distance parameters of one side, mean ± SD over strides.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeDistance {
    /// Left or right.
    pub side: Side,
    /// Strides measured.
    pub strides: usize,
    /// Stride time, seconds.
    pub stride_time_s: Option<MeanSd>,
    /// Cadence, steps per minute (two steps per stride assumed).
    pub cadence_steps_per_min: Option<MeanSd>,
    /// Stance, percent of the cycle.
    pub stance_percent: Option<MeanSd>,
    /// Stride length, metres (calibrated sessions).
    pub stride_length_m: Option<MeanSd>,
    /// Walking speed, metres per second (calibrated sessions).
    pub speed_m_per_s: Option<MeanSd>,
}

/// The sagittal profile score (adapted GPS) of one side.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileScore {
    /// Left or right.
    pub side: Side,
    /// Per angle (cycle-normalised angles with normative data), the mean variable score.
    pub variable_scores_deg: Vec<(Angle, f64)>,
    /// RMS of the variable scores, degrees.
    pub profile_score_deg: Option<f64>,
}

/// The numbers of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct Analysis {
    /// The normative speed class used.
    pub speed_class: SpeedClass,
    /// How it was chosen, for the report.
    pub speed_class_reason: String,
    /// One panel per (angle, phase) measured.
    pub panels: Vec<JointPanel>,
    /// Per side.
    pub time_distance: Vec<TimeDistance>,
    /// Per side.
    pub profile_scores: Vec<ProfileScore>,
}

/// All strides of one side.
fn side_strides(input: &ReportInput, side: Side) -> Vec<Stride> {
    let mm_per_px = input.mm_per_px();
    let mut out = Vec::new();
    for t in input.trials.iter().filter(|t| t.trial.side == side) {
        let Some(events) = &t.trial.events else {
            continue;
        };
        let times: BTreeMap<usize, f64> = t
            .rows
            .iter()
            .filter(|r| r.time_s.is_finite())
            .map(|r| (r.frame, r.time_s))
            .collect();
        let fps = t.trial.fps;
        let time = |f: usize| times.get(&f).copied().or_else(|| fps.map(|r| f as f64 / r));
        let xs: BTreeMap<usize, f64> = t.leg_x_px.iter().copied().collect();
        let x = |f: usize| xs.get(&f).copied();
        out.extend(strides(events, &time, &x, mm_per_px));
    }
    out
}

fn time_distance(input: &ReportInput, side: Side) -> Option<TimeDistance> {
    let s = side_strides(input, side);
    if s.is_empty() {
        return None;
    }
    Some(TimeDistance {
        side,
        strides: s.len(),
        stride_time_s: MeanSd::of(s.iter().map(|x| x.stride_time_s)),
        cadence_steps_per_min: MeanSd::of(s.iter().map(Stride::cadence_steps_per_min)),
        stance_percent: MeanSd::of(s.iter().filter_map(|x| x.stance_percent)),
        stride_length_m: MeanSd::of(s.iter().filter_map(|x| x.stride_length_m)),
        speed_m_per_s: MeanSd::of(s.iter().filter_map(Stride::speed_m_per_s)),
    })
}

fn choose_speed_class(
    input: &ReportInput,
    normative: &Normative,
    time_distance: &[TimeDistance],
    asked: Option<SpeedClass>,
) -> (SpeedClass, String) {
    if let Some(c) = asked {
        return (c, "chosen by the user".to_string());
    }
    let speed = MeanSd::of(
        time_distance
            .iter()
            .filter_map(|t| t.speed_m_per_s.map(|s| s.mean)),
    );
    let leg_m = input.anthropometrics_mm.as_ref().and_then(|a| {
        Some((a.m1_hip_to_condyle? + a.m2_condyle_to_sock?) / 1000.0).filter(|l| *l > 0.0)
    });
    match (speed, leg_m) {
        (Some(v), Some(l)) => {
            if let Some((vhat, class)) = dimensionless_speed(v.mean, l)
                .and_then(|vh| Some((vh, normative.nearest_class(vh)?)))
            {
                return (
                    class,
                    format!(
                        "nearest to the dimensionless speed {vhat:.2} ({:.2} m/s, leg length M1 + M2 = {l:.2} m)",
                        v.mean
                    ),
                );
            }
            (SpeedClass::Free, "free (default)".to_string())
        }
        (Some(_), None) => (
            SpeedClass::Free,
            "free (default: no leg length M1 + M2 to scale the speed)".to_string(),
        ),
        _ => (
            SpeedClass::Free,
            "free (default: walking speed unknown without a scale)".to_string(),
        ),
    }
}

/// The report's numbers: cycles per joint and side, their mean ± SD and clinical values,
/// the normative curves of the speed class (`speed_class`, or chosen from the walking
/// speed), time–distance parameters and the adapted profile score.
pub fn analyse(
    input: &ReportInput,
    normative: &Normative,
    speed_class: Option<SpeedClass>,
) -> Analysis {
    let time_distance: Vec<TimeDistance> = [Side::Left, Side::Right]
        .into_iter()
        .filter_map(|s| time_distance(input, s))
        .collect();
    let (class, speed_class_reason) =
        choose_speed_class(input, normative, &time_distance, speed_class);
    let norm_class = normative.class(class);

    // Panels in a fixed clinical order.
    let mut keys: Vec<(Angle, Phase)> = Vec::new();
    for t in &input.trials {
        let phase = phase_of(t.trial.protocol);
        for &a in t.trial.protocol.angles() {
            if !keys.contains(&(a, phase)) {
                keys.push((a, phase));
            }
        }
    }
    keys.sort();

    let mut panels = Vec::new();
    for (angle, phase) in keys {
        let norm = norm_class.and_then(|c| {
            let curve = c.curves.get(&angle)?;
            Some(match phase {
                Phase::Cycle => curve.clone(),
                Phase::Stance => curve.stance(c.foot_off_percent),
            })
        });
        let norm_toe_off_percent = match phase {
            Phase::Cycle => norm_class.map(|c| c.foot_off_percent),
            Phase::Stance => None,
        };
        let norm_values = norm.as_ref().map(|n| {
            let curve: Vec<Option<f64>> = (0..NORMALISED_POINTS)
                .map(|k| n.at(k as f64).map(|(m, _)| m))
                .collect();
            let to = norm_toe_off_percent.or(Some(100.0));
            ValueSummary::of(&[(curve.as_slice(), to)])
        });
        let mut sides = Vec::new();
        for side in [Side::Left, Side::Right] {
            let mut cycles = Vec::new();
            for t in input.trials.iter().filter(|t| t.trial.side == side) {
                if phase_of(t.trial.protocol) != phase {
                    continue;
                }
                let Some(index) = t.trial.protocol.angles().iter().position(|&a| a == angle) else {
                    continue;
                };
                let events = t.trial.events.clone().unwrap_or_default();
                let mb = t
                    .marker_based
                    .as_ref()
                    .map(|rows| normalise_cycles(rows, index, &events, phase));
                for c in normalise_cycles(&t.rows, index, &events, phase) {
                    let marker_based_deg = mb.as_ref().and_then(|m| {
                        m.iter()
                            .find(|x| x.start_frame == c.start_frame)
                            .map(|x| x.values_deg.clone())
                    });
                    cycles.push(TrialCycle {
                        trial: t.trial.name.clone(),
                        cycle: c,
                        marker_based_deg,
                    });
                }
            }
            if cycles.is_empty() {
                continue;
            }
            let curves: Vec<&[Option<f64>]> = cycles
                .iter()
                .map(|c| c.cycle.values_deg.as_slice())
                .collect();
            let marker: Vec<&[Option<f64>]> = cycles
                .iter()
                .filter_map(|c| c.marker_based_deg.as_deref())
                .collect();
            let with_to: Vec<(&[Option<f64>], Option<f64>)> = cycles
                .iter()
                .map(|c| (c.cycle.values_deg.as_slice(), c.cycle.toe_off_percent))
                .collect();
            let variable_score_deg = norm
                .as_ref()
                .and_then(|n| MeanSd::of(curves.iter().filter_map(|c| gait_variable_score(c, n))));
            sides.push(SideCurves {
                side,
                mean: mean_curve(&curves),
                marker_mean: if marker.is_empty() {
                    Vec::new()
                } else {
                    mean_curve(&marker)
                },
                toe_off_percent: MeanSd::of(
                    cycles
                        .iter()
                        .filter_map(|c| c.cycle.toe_off_percent.filter(|_| phase == Phase::Cycle)),
                ),
                values: ValueSummary::of(&with_to),
                variable_score_deg,
                cycles,
            });
        }
        panels.push(JointPanel {
            angle,
            phase,
            norm,
            norm_values,
            norm_toe_off_percent,
            sides,
        });
    }

    let profile_scores = [Side::Left, Side::Right]
        .into_iter()
        .filter_map(|side| {
            let scores: Vec<(Angle, f64)> = panels
                .iter()
                .filter(|p| p.phase == Phase::Cycle)
                .filter_map(|p| {
                    let s = p.sides.iter().find(|s| s.side == side)?;
                    Some((p.angle, s.variable_score_deg?.mean))
                })
                .collect();
            if scores.is_empty() {
                return None;
            }
            let gps = gait_profile_score(&scores.iter().map(|s| s.1).collect::<Vec<_>>());
            Some(ProfileScore {
                side,
                variable_scores_deg: scores,
                profile_score_deg: gps,
            })
        })
        .collect();

    Analysis {
        speed_class: class,
        speed_class_reason,
        panels,
        time_distance,
        profile_scores,
    }
}

/// Writes the clinical report of `input` as an A4 PDF at `out`.
///
/// # Errors
/// [`ReportError::Normative`] (build defect), [`ReportError::Pdf`] when the PDF library
/// fails, [`ReportError::Io`] when the file cannot be written (an existing file is then left
/// as it was).
pub fn write_report(
    input: &ReportInput,
    options: &ReportOptions,
    out: &Path,
) -> Result<(), ReportError> {
    let bytes = report_pdf(input, options)?;
    crate::io::session::write_atomic(out, &bytes).map_err(|source| ReportError::Io {
        action: "write",
        what: "the report",
        source,
        path: out.to_path_buf(),
    })
}

/// The clinical report of `input` as PDF bytes.
///
/// # Errors
/// As [`write_report`], without the I/O.
pub fn report_pdf(input: &ReportInput, options: &ReportOptions) -> Result<Vec<u8>, ReportError> {
    let normative = Normative::schwartz_2008()?;
    let analysis = analyse(input, &normative, options.speed_class);
    pdf::render(input, options, &analysis)
}

#[cfg(test)]
pub(crate) mod tests;
