//! The per-trial result tables `angles.csv` and `tracking.csv`
//! (`shared/spec/session-format.md`, "Command line").
//!
//! `angles.csv`: `frame,time_s,` then the protocol's angle columns in the spec's order, then
//! `quality`. An angle that could not be measured is an empty cell, never a number.
//! `tracking.csv`: `frame,patch,segment,role,x,y,angle_deg,score,active`, one row per patch
//! per frame; `patch` is the patch's index in the trial's `patches` list.

use std::fmt::Write as _;
use std::path::Path;

use crate::io::session::{write_atomic, PatchRole};
use crate::kinematics::{Protocol, Segment};

/// The angles of one processed frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameAngles {
    /// Frame number, from 0 in presentation order.
    pub frame: usize,
    /// Presentation time relative to frame 0, seconds.
    pub time_s: f64,
    /// One value per angle of the protocol, in [`Protocol::angles`] order; `None` = not measured.
    pub angles_deg: Vec<Option<f64>>,
    /// Confidence in [0, 1].
    pub quality: f64,
}

/// The pose of one patch in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchPose {
    /// Frame number.
    pub frame: usize,
    /// Index of the patch in the trial's `patches`.
    pub patch: usize,
    /// The segment it moves with.
    pub segment: Segment,
    /// Front, rear or main.
    pub role: PatchRole,
    /// Centre column, image pixels.
    pub x: f64,
    /// Centre row, image pixels.
    pub y: f64,
    /// Orientation, degrees.
    pub angle_deg: f64,
    /// Correlation score of the match, in [-1, 1].
    pub score: f64,
    /// Whether this patch was used for its segment's pose in this frame.
    pub active: bool,
}

/// The header line of `angles.csv` for a protocol (without the newline).
pub fn angles_header(protocol: Protocol) -> String {
    let mut header = String::from("frame,time_s");
    for angle in protocol.angles() {
        header.push(',');
        header.push_str(angle.column());
    }
    header.push_str(",quality");
    header
}

/// The header line of `tracking.csv` (without the newline).
pub const TRACKING_HEADER: &str = "frame,patch,segment,role,x,y,angle_deg,score,active";

/// `angles.csv` as text.
pub fn angles_csv(protocol: Protocol, rows: &[FrameAngles]) -> String {
    let mut out = angles_header(protocol);
    out.push('\n');
    for row in rows {
        // Writing to a String cannot fail.
        let _ = write!(out, "{},{:.6}", row.frame, row.time_s);
        for value in &row.angles_deg {
            out.push(',');
            if let Some(v) = value.filter(|v| v.is_finite()) {
                let _ = write!(out, "{v:.4}");
            }
        }
        let _ = writeln!(out, ",{:.4}", row.quality.clamp(0.0, 1.0));
    }
    out
}

/// `tracking.csv` as text.
pub fn tracking_csv(rows: &[PatchPose]) -> String {
    let mut out = String::from(TRACKING_HEADER);
    out.push('\n');
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{}",
            r.frame,
            r.patch,
            r.segment.as_str(),
            r.role.as_str(),
            r.x,
            r.y,
            r.angle_deg,
            r.score,
            u8::from(r.active)
        );
    }
    out
}

/// Writes `angles.csv` atomically.
///
/// # Errors
/// Any I/O error; an existing file is then left as it was.
pub fn write_angles_csv(
    path: &Path,
    protocol: Protocol,
    rows: &[FrameAngles],
) -> std::io::Result<()> {
    write_atomic(path, angles_csv(protocol, rows).as_bytes())
}

/// Writes `tracking.csv` atomically.
///
/// # Errors
/// Any I/O error; an existing file is then left as it was.
pub fn write_tracking_csv(path: &Path, rows: &[PatchPose]) -> std::io::Result<()> {
    write_atomic(path, tracking_csv(rows).as_bytes())
}

/// A malformed `tracking.csv` line.
#[derive(Debug, thiserror::Error)]
#[error("tracking.csv line {line}: {reason}")]
pub struct TrackingCsvError {
    /// Line number, from 1.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

fn segment_named(name: &str) -> Option<Segment> {
    [
        Segment::Pelvis,
        Segment::Thigh,
        Segment::Shank,
        Segment::Foot,
        Segment::Rearfoot,
        Segment::Forefoot,
    ]
    .into_iter()
    .find(|s| s.as_str() == name)
}

fn role_named(name: &str) -> Option<PatchRole> {
    [PatchRole::Front, PatchRole::Rear, PatchRole::Main]
        .into_iter()
        .find(|r| r.as_str() == name)
}

/// Parses `tracking.csv` text (the columns of [`TRACKING_HEADER`], by name).
///
/// # Errors
/// [`TrackingCsvError`] for a missing column or a cell that does not parse.
pub fn parse_tracking_csv(text: &str) -> Result<Vec<PatchPose>, TrackingCsvError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Ok(Vec::new());
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; 9];
    for (slot, name) in index.iter_mut().zip(TRACKING_HEADER.split(',')) {
        *slot = columns
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| TrackingCsvError {
                line: 1,
                reason: format!("no `{name}` column"),
            })?;
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |name: &str| TrackingCsvError {
            line: i + 1,
            reason: format!("`{name}` does not parse"),
        };
        let cell = |k: usize| cells.get(index[k]).copied().unwrap_or("");
        let number = |k: usize, name: &str| cell(k).parse::<f64>().map_err(|_| bad(name));
        out.push(PatchPose {
            frame: cell(0).parse().map_err(|_| bad("frame"))?,
            patch: cell(1).parse().map_err(|_| bad("patch"))?,
            segment: segment_named(cell(2)).ok_or_else(|| bad("segment"))?,
            role: role_named(cell(3)).ok_or_else(|| bad("role"))?,
            x: number(4, "x")?,
            y: number(5, "y")?,
            angle_deg: number(6, "angle_deg")?,
            score: number(7, "score")?,
            active: match cell(8) {
                "1" | "true" => true,
                "0" | "false" => false,
                _ => return Err(bad("active")),
            },
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_follow_the_spec_order() {
        assert_eq!(
            angles_header(Protocol::Knee),
            "frame,time_s,knee_flexion_deg,quality"
        );
        assert_eq!(
            angles_header(Protocol::LowerLimb),
            "frame,time_s,hip_flexion_deg,knee_flexion_deg,ankle_dorsiflexion_deg,quality"
        );
        assert_eq!(
            angles_header(Protocol::AnkleFoot),
            "frame,time_s,ankle_dorsiflexion_deg,forefoot_dorsiflexion_deg,quality"
        );
    }

    #[test]
    fn tracking_csv_reads_back() {
        let rows = vec![PatchPose {
            frame: 7,
            patch: 1,
            segment: Segment::Rearfoot,
            role: PatchRole::Rear,
            x: 12.5,
            y: -3.25,
            angle_deg: 4.125,
            score: 0.875,
            active: false,
        }];
        assert_eq!(
            parse_tracking_csv(&tracking_csv(&rows)).expect("parsed"),
            rows
        );
        assert!(parse_tracking_csv("frame,patch\n1,2\n").is_err());
    }

    #[test]
    fn unmeasured_angles_are_empty_cells() {
        let rows = [FrameAngles {
            frame: 3,
            time_s: 0.05,
            angles_deg: vec![Some(12.5), None, Some(f64::NAN)],
            quality: 0.25,
        }];
        let text = angles_csv(Protocol::LowerLimb, &rows);
        assert_eq!(text.lines().nth(1), Some("3,0.050000,12.5000,,,0.2500"));
    }
}
