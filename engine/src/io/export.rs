//! Exports of a trial's results for spreadsheets and other gait software (issue 7):
//!
//! - [`cycles_csv`]: the 101-point curves of every gait cycle (per-frame angles are
//!   [`crate::io::results::angles_csv`]);
//! - [`write_xlsx`]: one sheet per trial, per-frame angles and normalised cycles, with units;
//! - [`c3d_bytes`] / [`write_c3d`]: the angles as a C3D file, each angle a 3-D point
//!   (`RKneeAngles` …, sagittal value in X as Plug-in-Gait does, Y = Z = 0) listed in the
//!   `POINT:ANGLES` type group, with the gait events in the `EVENT` group, so Mokka,
//!   Visual3D or Polygon can open them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rust_xlsxwriter::{Format, Workbook, XlsxError};

use crate::compare::metrics::NORMALISED_POINTS;
use crate::io::session::{write_atomic, Side};
use crate::kinematics::Angle;
use crate::report::cycles::{mean_curve, normalise_cycles, NormalisedCycle};
use crate::report::{phase_of, ReportInput, TrialResults};

/// What can go wrong exporting.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The file could not be written.
    #[error("cannot write {what}: {source}: {path}")]
    Io {
        /// What the file is.
        what: &'static str,
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The trial's frame rate is unknown (no `fps` and no usable `time_s`).
    #[error("trial {trial:?} has no known frame rate; set `fps` in the session")]
    NoRate {
        /// The trial.
        trial: String,
    },
    /// The trial spans more frames than a C3D header holds.
    #[error("trial {trial:?} spans {frames} frames; a C3D file holds at most {max}")]
    TooManyFrames {
        /// The trial.
        trial: String,
        /// Frames from the first to the last row.
        frames: usize,
        /// The limit.
        max: usize,
    },
    /// The spreadsheet library failed.
    #[error("XLSX: {reason}: {path}")]
    Xlsx {
        /// What it said.
        reason: String,
        /// The file.
        path: PathBuf,
    },
}

/// The cycles of every angle of a trial, normalised over the protocol's phase.
pub fn trial_cycles(trial: &TrialResults) -> Vec<(Angle, Vec<NormalisedCycle>)> {
    let events = trial.trial.events.clone().unwrap_or_default();
    let phase = phase_of(trial.trial.protocol);
    trial
        .trial
        .protocol
        .angles()
        .iter()
        .enumerate()
        .map(|(i, &a)| (a, normalise_cycles(&trial.rows, i, &events, phase)))
        .collect()
}

/// The per-cycle table: `percent` (0 … 100), then per angle one column per cycle, named
/// `<angle column>_hs<frame of its heel strike>`, then `<angle column>_mean` and `_sd`.
/// Empty cells where a cycle has a gap.
pub fn cycles_csv(trial: &TrialResults) -> String {
    let cycles = trial_cycles(trial);
    let mut header = String::from("percent");
    let mut columns: Vec<Vec<Option<f64>>> = Vec::new();
    for (angle, cs) in &cycles {
        for c in cs {
            let _ = write!(header, ",{}_hs{}", angle.column(), c.start_frame);
            columns.push(c.values_deg.clone());
        }
        let curves: Vec<&[Option<f64>]> = cs.iter().map(|c| c.values_deg.as_slice()).collect();
        let mean = mean_curve(&curves);
        let _ = write!(header, ",{0}_mean,{0}_sd", angle.column());
        columns.push(mean.iter().map(|m| m.map(|m| m.mean)).collect());
        columns.push(
            mean.iter()
                .map(|m| m.filter(|m| m.n > 1).map(|m| m.sd))
                .collect(),
        );
    }
    let mut out = header;
    out.push('\n');
    for k in 0..NORMALISED_POINTS {
        let _ = write!(out, "{k}");
        for col in &columns {
            out.push(',');
            if let Some(v) = col.get(k).copied().flatten() {
                let _ = write!(out, "{v:.4}");
            }
        }
        out.push('\n');
    }
    out
}

/// Writes [`cycles_csv`] atomically.
///
/// # Errors
/// [`ExportError::Io`]; an existing file is then left as it was.
pub fn write_cycles_csv(trial: &TrialResults, path: &Path) -> Result<(), ExportError> {
    write_atomic(path, cycles_csv(trial).as_bytes()).map_err(|source| ExportError::Io {
        what: "the cycles table",
        source,
        path: path.to_path_buf(),
    })
}

/// A column heading with its unit, e.g. `knee_flexion (deg)`.
fn with_unit(angle: Angle) -> String {
    format!("{} (deg)", angle.column().trim_end_matches("_deg"))
}

/// A worksheet name Excel accepts: at most 31 characters, none of `[]:*?/\`, unique.
fn sheet_name(name: &str, taken: &[String]) -> String {
    let clean: String = name
        .chars()
        .map(|c| if "[]:*?/\\".contains(c) { '_' } else { c })
        .take(28)
        .collect();
    let clean = if clean.trim().is_empty() {
        "trial".to_string()
    } else {
        clean
    };
    let mut candidate = clean.clone();
    let mut n = 2;
    while taken.iter().any(|t| t.eq_ignore_ascii_case(&candidate)) {
        candidate = format!("{clean}~{n}");
        n += 1;
    }
    candidate
}

/// Writes an XLSX workbook with one sheet per trial: per-frame `frame`, `time (s)`, the
/// angles in degrees and `quality (0-1)` from column A; from two columns after, the
/// normalised cycles (`percent` and one column per cycle, `<angle> hs<frame> (deg)`).
///
/// # Errors
/// [`ExportError::Xlsx`] when the workbook cannot be built or saved.
pub fn write_xlsx(input: &ReportInput, path: &Path) -> Result<(), ExportError> {
    let err = |e: XlsxError| ExportError::Xlsx {
        reason: e.to_string(),
        path: path.to_path_buf(),
    };
    let mut workbook = Workbook::new();
    let bold = Format::new().set_bold();
    let mut names: Vec<String> = Vec::new();
    for t in &input.trials {
        let name = sheet_name(&t.trial.name, &names);
        names.push(name.clone());
        let sheet = workbook.add_worksheet();
        sheet.set_name(&name).map_err(err)?;
        let angles = t.trial.protocol.angles();
        let mut col: u16 = 0;
        let head = |sheet: &mut rust_xlsxwriter::Worksheet, c: u16, text: &str| {
            sheet
                .write_string_with_format(0, c, text, &bold)
                .map(|_| ())
        };
        head(sheet, 0, "frame").map_err(err)?;
        head(sheet, 1, "time (s)").map_err(err)?;
        for (i, a) in angles.iter().enumerate() {
            head(sheet, 2 + i as u16, &with_unit(*a)).map_err(err)?;
        }
        let quality_col = 2 + angles.len() as u16;
        head(sheet, quality_col, "quality (0-1)").map_err(err)?;
        for (r, row) in t.rows.iter().enumerate() {
            let r = r as u32 + 1;
            sheet.write_number(r, 0, row.frame as f64).map_err(err)?;
            if row.time_s.is_finite() {
                sheet.write_number(r, 1, row.time_s).map_err(err)?;
            }
            for (i, v) in row.angles_deg.iter().enumerate() {
                if let Some(v) = v.filter(|v| v.is_finite()) {
                    sheet.write_number(r, 2 + i as u16, v).map_err(err)?;
                }
            }
            sheet
                .write_number(r, quality_col, row.quality)
                .map_err(err)?;
        }
        col += quality_col + 2;
        let phase = phase_of(t.trial.protocol);
        head(sheet, col, phase.axis_label()).map_err(err)?;
        for k in 0..NORMALISED_POINTS {
            sheet
                .write_number(k as u32 + 1, col, k as f64)
                .map_err(err)?;
        }
        for (angle, cycles) in trial_cycles(t) {
            for c in cycles {
                col += 1;
                let title = format!(
                    "{} hs{} (deg)",
                    angle.column().trim_end_matches("_deg"),
                    c.start_frame
                );
                head(sheet, col, &title).map_err(err)?;
                for (k, v) in c.values_deg.iter().enumerate() {
                    if let Some(v) = v {
                        sheet.write_number(k as u32 + 1, col, *v).map_err(err)?;
                    }
                }
            }
        }
        sheet.set_freeze_panes(1, 0).map_err(err)?;
    }
    if input.trials.is_empty() {
        workbook.add_worksheet();
    }
    workbook.save(path).map_err(err)
}

const C3D_BLOCK: usize = 512;
const C3D_KEY: u8 = 0x50;
const PROCESSOR_INTEL: u8 = 84;

/// The Plug-in-Gait point label of an angle of one side (`RKneeAngles` …).
pub fn c3d_angle_label(angle: Angle, side: Side) -> String {
    let prefix = match side {
        Side::Left => "L",
        Side::Right => "R",
    };
    let name = match angle {
        Angle::HipFlexion => "HipAngles",
        Angle::KneeFlexion => "KneeAngles",
        Angle::AnkleDorsiflexion => "AnkleAngles",
        Angle::ForefootDorsiflexion => "ForeFootAngles",
    };
    format!("{prefix}{name}")
}

/// Parameter data as C3D stores it.
enum Data {
    /// Text rows padded to the same width (`dims = [width, rows]`, or `[width]` for one).
    Chars(Vec<String>),
    Int16(Vec<i16>),
    Float(Vec<f32>, Vec<u8>),
}

struct ParamWriter {
    bytes: Vec<u8>,
    /// Where the last record's "offset to next" field is, to zero it at the end.
    last_offset_at: Option<usize>,
}

impl ParamWriter {
    fn record_end(&mut self, offset_at: usize) {
        let next = (self.bytes.len() - offset_at) as u16;
        self.bytes[offset_at..offset_at + 2].copy_from_slice(&next.to_le_bytes());
        self.last_offset_at = Some(offset_at);
    }

    fn group(&mut self, id: i8, name: &str, description: &str) {
        self.bytes.push(name.len() as u8);
        self.bytes.push((-id) as u8);
        self.bytes.extend_from_slice(name.as_bytes());
        let offset_at = self.bytes.len();
        self.bytes.extend_from_slice(&[0, 0]);
        self.bytes.push(description.len() as u8);
        self.bytes.extend_from_slice(description.as_bytes());
        self.record_end(offset_at);
    }

    fn param(&mut self, group: i8, name: &str, data: Data) {
        self.bytes.push(name.len() as u8);
        self.bytes.push(group as u8);
        self.bytes.extend_from_slice(name.as_bytes());
        let offset_at = self.bytes.len();
        self.bytes.extend_from_slice(&[0, 0]);
        match data {
            Data::Chars(rows) => {
                let width = rows.iter().map(String::len).max().unwrap_or(0).max(1);
                self.bytes.push((-1i8) as u8);
                if rows.len() == 1 {
                    self.bytes.push(1);
                    self.bytes.push(width as u8);
                } else {
                    self.bytes.push(2);
                    self.bytes.push(width as u8);
                    self.bytes.push(rows.len() as u8);
                }
                for r in &rows {
                    self.bytes.extend_from_slice(r.as_bytes());
                    self.bytes
                        .extend(std::iter::repeat_n(b' ', width - r.len()));
                }
            }
            Data::Int16(v) => {
                self.bytes.push(2);
                self.bytes.push(1);
                self.bytes.push(v.len() as u8);
                for x in v {
                    self.bytes.extend_from_slice(&x.to_le_bytes());
                }
            }
            Data::Float(v, dims) => {
                self.bytes.push(4);
                self.bytes.push(dims.len() as u8);
                self.bytes.extend_from_slice(&dims);
                for x in v {
                    self.bytes.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
        self.bytes.push(0); // No description.
        self.record_end(offset_at);
    }
}

/// Labels and texts are plain ASCII in C3D; anything else becomes `_`, at most 255 bytes.
fn ascii(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii() && !c.is_ascii_control() {
                c
            } else {
                '_'
            }
        })
        .take(255)
        .collect()
}

/// The trial's angles as an Intel, float-format C3D file (see the module doc).
///
/// Frames are numbered as in the video (C3D being 1-based, the header's first frame is the
/// first row's frame plus one); frames without a row, and angles not measured, are stored as
/// missing (residual −1). Event times are `frame / fps`. An angle of exactly 0° is stored as
/// is, but readers that treat a point at (0, 0, 0) as a gap (this program's reader among
/// them) will read it as missing.
///
/// # Errors
/// [`ExportError::NoRate`] without a frame rate; [`ExportError::TooManyFrames`] beyond
/// 65,534 frames.
pub fn c3d_bytes(trial: &TrialResults) -> Result<Vec<u8>, ExportError> {
    let name = &trial.trial.name;
    let rate_hz = trial
        .trial
        .fps
        .or_else(|| {
            let (a, b) = (trial.rows.first()?, trial.rows.last()?);
            (b.time_s > a.time_s && b.frame > a.frame)
                .then(|| (b.frame - a.frame) as f64 / (b.time_s - a.time_s))
        })
        .filter(|r| r.is_finite() && *r > 0.0)
        .ok_or_else(|| ExportError::NoRate {
            trial: name.clone(),
        })?;
    let first = trial.rows.iter().map(|r| r.frame).min().unwrap_or(0);
    let last = trial.rows.iter().map(|r| r.frame).max().unwrap_or(0);
    let frames = if trial.rows.is_empty() {
        0
    } else {
        last - first + 1
    };
    const MAX_FRAMES: usize = u16::MAX as usize - 1;
    if last + 1 > MAX_FRAMES {
        return Err(ExportError::TooManyFrames {
            trial: name.clone(),
            frames: last + 1,
            max: MAX_FRAMES,
        });
    }
    let angles = trial.trial.protocol.angles();
    let labels: Vec<String> = angles
        .iter()
        .map(|a| c3d_angle_label(*a, trial.trial.side))
        .collect();
    let descriptions: Vec<String> = angles
        .iter()
        .map(|a| format!("{} (X = sagittal, deg)", a.column()))
        .collect();

    // Parameter section.
    const POINT: i8 = 1;
    const ANALOG: i8 = 2;
    const EVENT: i8 = 3;
    const TRIAL: i8 = 4;
    let mut p = ParamWriter {
        bytes: vec![0x01, C3D_KEY, 0, PROCESSOR_INTEL],
        last_offset_at: None,
    };
    p.group(POINT, "POINT", "3-D point parameters");
    p.param(POINT, "USED", Data::Int16(vec![labels.len() as i16]));
    p.param(POINT, "FRAMES", Data::Int16(vec![frames as u16 as i16]));
    p.param(POINT, "SCALE", Data::Float(vec![-1.0], vec![]));
    p.param(POINT, "RATE", Data::Float(vec![rate_hz as f32], vec![]));
    // DATA_START is patched once the section size is known.
    p.param(POINT, "DATA_START", Data::Int16(vec![0]));
    let data_start_at = p.bytes.len() - 3;
    p.param(POINT, "UNITS", Data::Chars(vec!["mm".into()]));
    p.param(POINT, "ANGLE_UNITS", Data::Chars(vec!["deg".into()]));
    p.param(POINT, "LABELS", Data::Chars(labels.clone()));
    p.param(POINT, "DESCRIPTIONS", Data::Chars(descriptions));
    p.param(POINT, "ANGLES", Data::Chars(labels.clone()));
    p.param(POINT, "TYPE_GROUPS", Data::Chars(vec!["ANGLES".into()]));
    p.group(ANALOG, "ANALOG", "analog data parameters");
    p.param(ANALOG, "USED", Data::Int16(vec![0]));
    p.param(ANALOG, "RATE", Data::Float(vec![rate_hz as f32], vec![]));

    let (context, mut events) = (
        match trial.trial.side {
            Side::Left => "Left",
            Side::Right => "Right",
        },
        Vec::new(),
    );
    if let Some(e) = &trial.trial.events {
        events.extend(e.heel_strike.iter().map(|&f| ("Foot Strike", f)));
        events.extend(e.toe_off.iter().map(|&f| ("Foot Off", f)));
    }
    events.sort_by_key(|e| e.1);
    events.truncate(255);
    p.group(EVENT, "EVENT", "gait events");
    p.param(EVENT, "USED", Data::Int16(vec![events.len() as i16]));
    if !events.is_empty() {
        p.param(
            EVENT,
            "CONTEXTS",
            Data::Chars(events.iter().map(|_| context.to_string()).collect()),
        );
        p.param(
            EVENT,
            "LABELS",
            Data::Chars(events.iter().map(|e| e.0.to_string()).collect()),
        );
        let mut times = Vec::with_capacity(2 * events.len());
        for &(_, frame) in &events {
            let t = frame as f64 / rate_hz;
            let minutes = (t / 60.0).floor();
            times.push(minutes as f32);
            times.push((t - 60.0 * minutes) as f32);
        }
        p.param(
            EVENT,
            "TIMES",
            Data::Float(times, vec![2, events.len() as u8]),
        );
    }
    p.group(TRIAL, "TRIAL", "trial parameters");
    p.param(
        TRIAL,
        "ACTUAL_START_FIELD",
        Data::Int16(vec![(first + 1) as u16 as i16, 0]),
    );
    p.param(
        TRIAL,
        "ACTUAL_END_FIELD",
        Data::Int16(vec![(last + 1) as u16 as i16, 0]),
    );
    p.param(
        TRIAL,
        "CAMERA_RATE",
        Data::Float(vec![rate_hz as f32], vec![]),
    );
    p.group(5, "MANUFACTURER", "who wrote the file");
    p.param(5, "COMPANY", Data::Chars(vec!["Sagitta".into()]));
    p.param(
        5,
        "SOFTWARE",
        Data::Chars(vec![ascii(concat!("sagitta ", env!("CARGO_PKG_VERSION")))]),
    );
    if let Some(at) = p.last_offset_at {
        p.bytes[at..at + 2].copy_from_slice(&[0, 0]);
    }
    let param_blocks = p.bytes.len().div_ceil(C3D_BLOCK);
    let data_block = 2 + param_blocks;
    p.bytes[2] = param_blocks as u8;
    p.bytes[data_start_at..data_start_at + 2].copy_from_slice(&(data_block as u16).to_le_bytes());
    p.bytes.resize(param_blocks * C3D_BLOCK, 0);

    // Header.
    let mut header = vec![0u8; C3D_BLOCK];
    let put16 = |h: &mut Vec<u8>, word: usize, v: u16| {
        h[2 * (word - 1)..2 * word].copy_from_slice(&v.to_le_bytes());
    };
    let put_f32 = |h: &mut Vec<u8>, word: usize, v: f32| {
        h[2 * (word - 1)..2 * (word - 1) + 4].copy_from_slice(&v.to_le_bytes());
    };
    header[0] = 2;
    header[1] = C3D_KEY;
    put16(&mut header, 2, labels.len() as u16);
    put16(&mut header, 3, 0);
    put16(&mut header, 4, (first + 1) as u16);
    put16(&mut header, 5, (last + 1) as u16);
    put16(&mut header, 6, 0);
    put_f32(&mut header, 7, -1.0);
    put16(&mut header, 9, data_block as u16);
    put16(&mut header, 10, 0);
    put_f32(&mut header, 11, rate_hz as f32);

    // Data: per frame, per point x, y, z, residual word (0.0 = valid, −1.0 = missing).
    let mut by_frame: Vec<Option<&crate::io::results::FrameAngles>> = vec![None; frames];
    for r in &trial.rows {
        by_frame[r.frame - first] = Some(r);
    }
    let mut data = Vec::with_capacity(frames * labels.len() * 16);
    for row in by_frame {
        for i in 0..labels.len() {
            let v = row
                .and_then(|r| r.angles_deg.get(i).copied().flatten())
                .filter(|v| v.is_finite());
            let (x, w) = match v {
                Some(v) => (v as f32, 0.0f32),
                None => (0.0, -1.0),
            };
            for f in [x, 0.0, 0.0, w] {
                data.extend_from_slice(&f.to_le_bytes());
            }
        }
    }
    let padded = data.len().div_ceil(C3D_BLOCK) * C3D_BLOCK;
    data.resize(padded, 0);

    let mut out = header;
    out.extend_from_slice(&p.bytes);
    out.extend_from_slice(&data);
    Ok(out)
}

/// Writes [`c3d_bytes`] atomically.
///
/// # Errors
/// As [`c3d_bytes`], and [`ExportError::Io`].
pub fn write_c3d(trial: &TrialResults, path: &Path) -> Result<(), ExportError> {
    let bytes = c3d_bytes(trial)?;
    write_atomic(path, &bytes).map_err(|source| ExportError::Io {
        what: "the C3D file",
        source,
        path: path.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::c3d::C3dFile;
    use crate::report::tests::input;

    #[test]
    fn cycles_table_has_101_rows_and_a_column_per_cycle() {
        let input = input();
        let text = cycles_csv(&input.trials[0]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + 101);
        let header: Vec<&str> = lines[0].split(',').collect();
        // percent + 3 angles × (3 cycles + mean + sd).
        assert_eq!(header.len(), 1 + 3 * 5);
        assert_eq!(header[1], "hip_flexion_deg_hs10");
        assert_eq!(header[4], "hip_flexion_deg_mean");
        assert_eq!(header[6], "knee_flexion_deg_hs10");
        // The knee gap at frame 100 is 50 % of the cycle starting at 70: an empty cell.
        let row50: Vec<&str> = lines[51].split(',').collect();
        assert_eq!(row50[0], "50");
        assert_eq!(row50[7], "");
        assert!(!row50[6].is_empty());
    }

    #[test]
    fn exported_c3d_reads_back_with_the_same_angles_and_events() {
        let input = input();
        let trial = &input.trials[0];
        let bytes = c3d_bytes(trial).expect("exported");
        if let Some(out) = std::env::var_os("SAGITTA_C3D_OUT") {
            std::fs::write(out, &bytes).expect("write");
        }
        let c3d = C3dFile::from_bytes(&bytes).expect("reads back");
        assert!(c3d.warnings.is_empty(), "{:?}", c3d.warnings);
        assert_eq!(c3d.labels, ["RHipAngles", "RKneeAngles", "RAnkleAngles"]);
        assert_eq!(c3d.point_rate_hz, 60.0);
        assert_eq!(c3d.frame_count, 200);
        assert_eq!(c3d.first_frame, 0);
        assert_eq!(c3d.parameters.strings("POINT", "ANGLES"), c3d.labels);
        assert_eq!(
            c3d.parameters.string("POINT", "ANGLE_UNITS").as_deref(),
            Some("deg")
        );
        for row in &trial.rows {
            for (i, v) in row.angles_deg.iter().enumerate() {
                let back = c3d.point(row.frame, i).map(|s| s.position);
                match v {
                    Some(v) => {
                        let p = back.expect("present");
                        assert!((p[0] - v).abs() < 1e-4, "frame {} {i}", row.frame);
                        assert_eq!((p[1], p[2]), (0.0, 0.0));
                    }
                    None => assert_eq!(back, None, "frame {} {i}", row.frame),
                }
            }
        }
        // Events: strikes 10, 70, 130, 190 and toe offs 45, 105, 165, right side.
        let strikes: Vec<i64> = c3d
            .events
            .iter()
            .filter(|e| e.label == "Foot Strike")
            .map(|e| e.frame_index)
            .collect();
        assert_eq!(strikes, [10, 70, 130, 190]);
        assert!(c3d.events.iter().all(|e| e.context == "Right"));
        assert_eq!(
            c3d.events.iter().filter(|e| e.label == "Foot Off").count(),
            3
        );
    }

    #[test]
    fn c3d_frames_keep_the_video_numbering() {
        let mut input = input();
        let trial = &mut input.trials[1];
        trial.rows.retain(|r| r.frame >= 30);
        let c3d = C3dFile::from_bytes(&c3d_bytes(trial).expect("exported")).expect("reads");
        assert_eq!(c3d.first_frame, 30);
        assert_eq!(c3d.frame_count, 170);
        assert_eq!(c3d.labels[1], "LKneeAngles");
        let want = trial.rows[0].angles_deg[1].expect("value");
        let got = c3d.point(0, 1).expect("present").position[0];
        assert!((got - want).abs() < 1e-4);
        // The strike at video frame 70 is stored frame 40.
        assert!(c3d.events.iter().any(|e| e.frame_index == 40));
    }

    #[test]
    fn xlsx_is_a_zip_with_one_sheet_per_trial() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("angles.xlsx");
        write_xlsx(&input(), &path).expect("written");
        let bytes = std::fs::read(&path).expect("read");
        assert!(bytes.starts_with(b"PK\x03\x04"), "not a zip");
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("xl/worksheets/sheet1.xml"));
        assert!(text.contains("xl/worksheets/sheet2.xml"));
        assert!(!text.contains("xl/worksheets/sheet3.xml"));
        // LibreOffice round trip when it is installed: the first sheet back as CSV.
        let Ok(status) = std::process::Command::new("libreoffice")
            .args(["--headless", "--convert-to", "csv", "--outdir"])
            .arg(dir.path())
            .arg(&path)
            .output()
        else {
            return;
        };
        assert!(status.status.success(), "{status:?}");
        let csv = std::fs::read_to_string(dir.path().join("angles.csv")).expect("converted");
        let mut lines = csv.lines();
        assert_eq!(
            lines.next().map(|l| l.split(',').take(6).collect::<Vec<_>>().join(",")),
            Some("frame,time (s),hip_flexion (deg),knee_flexion (deg),ankle_dorsiflexion (deg),quality (0-1)".to_string())
        );
        let row10: Vec<String> = lines
            .nth(10)
            .expect("row")
            .split(',')
            .map(String::from)
            .collect();
        assert_eq!(row10[0], "10");
        let knee: f64 = row10[3].parse().expect("number");
        let want = input().trials[0].rows[10].angles_deg[1].expect("value");
        assert!((knee - want).abs() < 1e-3, "{knee} vs {want}");
    }

    #[test]
    fn sheet_names_are_valid_and_unique() {
        let taken = vec!["walk".to_string()];
        assert_eq!(sheet_name("walk", &taken), "walk~2");
        assert_eq!(sheet_name("a/b:c", &[]), "a_b_c");
        assert!(sheet_name(&"x".repeat(40), &[]).len() <= 31);
    }
}
