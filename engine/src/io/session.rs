//! Session files (`*.sagitta.json`), exactly as `shared/spec/session-format.md` defines them.
//!
//! Every object keeps the fields this version does not know in an `extra` map, so a session
//! written by a newer minor version survives a load/save round trip untouched.
//! A newer major `version` is refused. Paths in the file are relative to the file's folder
//! ([`Session::resolve`]). [`Session::save`] writes atomically: a temporary file in the same
//! folder, flushed to disk, then renamed over the old one, so a crash never leaves half a file.
//!
//! Extensions of the spec made here (none contradicts it):
//! - `frame_range` is `[first, last]`, both included; `last` must be a frame of the video.

use std::collections::HashSet;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::geometry::{ImagePoint, WalkingDirection};
use crate::kinematics::{Protocol, Segment};

/// The value of the `format` field.
pub const FORMAT: &str = "sagitta-session";
/// The newest major version this program reads and the one it writes.
pub const VERSION: u32 = 1;

/// Fields of an object that this version does not know; kept as they were.
pub type Extra = Map<String, Value>;

/// A whole session: one subject, their measurements, calibration and trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// Always [`FORMAT`].
    pub format: String,
    /// Major version of the format; see [`VERSION`].
    pub version: u32,
    /// Who was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<Subject>,
    /// Segment lengths for the hybrid protocol, millimetres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anthropometrics_mm: Option<Anthropometrics>,
    /// How pixels map to millimetres in the walking plane.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// The recorded trials.
    #[serde(default)]
    pub trials: Vec<Trial>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
    /// The folder relative paths resolve against (the session file's folder); not saved.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// The subject: an ID or pseudonym, age, notes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Subject {
    /// ID or pseudonym.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Age, years.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub age_years: Option<f64>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// The subject's segment measurements used by the hybrid protocol, millimetres.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Anthropometrics {
    /// M1: hip to femoral condyle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m1_hip_to_condyle: Option<f64>,
    /// M2: femoral condyle to the sock's upper edge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m2_condyle_to_sock: Option<f64>,
    /// M3: foot length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m3_foot_length: Option<f64>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// Camera calibration: `{"kind": "checkerboard", …}` or `{"kind": "scale", "mm_per_px": …}`.
///
/// Kept as one struct with a `kind` string (not an enum) so that a kind this version does not
/// know still loads, is reported by [`Session::validate`], and is saved back unchanged.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// `checkerboard` or `scale`.
    pub kind: String,
    /// Checkerboard photo (or folder of photos), relative to the session file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<PathBuf>,
    /// Inner corners of the board, `[columns, rows]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_corners: Option<[u32; 2]>,
    /// Side of one board square, millimetres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub square_mm: Option<f64>,
    /// Scale in the walking plane, millimetres per pixel (`scale` kind).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mm_per_px: Option<f64>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// Which leg is in focus.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Left leg.
    Left,
    /// Right leg.
    Right,
}

impl Side {
    /// The spec's spelling.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Left => "left",
            Self::Right => "right",
        }
    }

    /// `L` or `R`, the prefix of Plug-in-Gait labels.
    pub const fn letter(self) -> char {
        match self {
            Self::Left => 'L',
            Self::Right => 'R',
        }
    }

    /// Parses `left` / `right` / `l` / `r`, in any case.
    pub fn parse(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "left" | "l" => Some(Self::Left),
            "right" | "r" => Some(Self::Right),
            _ => None,
        }
    }
}

/// One recorded walk.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Unique within the session; names the output folder.
    pub name: String,
    /// Video file or folder of numbered images, relative to the session file.
    pub video: PathBuf,
    /// Frame rate; required for image folders, optional for video files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    /// Measurement protocol.
    pub protocol: Protocol,
    /// Leg in focus.
    pub side: Side,
    /// Direction of progression in the image.
    pub direction: WalkingDirection,
    /// Frame on which landmarks and patches were placed.
    pub reference_frame: usize,
    /// Frames to process, `[first, last]` both included; the whole video when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_range: Option<[usize; 2]>,
    /// Landmarks on the reference frame, by the spec's names, in image pixels.
    #[serde(default)]
    pub landmarks: IndexMap<String, ImagePoint>,
    /// Patches on the reference frame; placed by the program when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub patches: Vec<Patch>,
    /// Gait events of the leg in focus, frame numbers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub events: Option<Events>,
    /// Marker-based reference for the comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Reference>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// Role of a patch within its segment (the thesis's front/rear switch against occlusion).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PatchRole {
    /// The anterior patch.
    Front,
    /// The posterior patch.
    Rear,
    /// The only or principal patch.
    Main,
}

impl PatchRole {
    /// The spec's spelling.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Front => "front",
            Self::Rear => "rear",
            Self::Main => "main",
        }
    }
}

/// A rectangular texture patch on a segment, on the reference frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Patch {
    /// The segment it moves with.
    pub segment: Segment,
    /// Front, rear or main.
    pub role: PatchRole,
    /// Centre, image pixels.
    pub center: ImagePoint,
    /// Width and height, pixels.
    pub size: [u32; 2],
    /// Orientation, degrees: turning the patch's x axis towards image +y is positive
    /// (clockwise on screen).
    #[serde(default)]
    pub angle_deg: f64,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// Gait events of the leg in focus, frame numbers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Events {
    /// Heel strikes.
    #[serde(default)]
    pub heel_strike: Vec<usize>,
    /// Toe offs.
    #[serde(default)]
    pub toe_off: Vec<usize>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// A marker-based reference: `{"kind": "c3d", "path", "markers"}` or `{"kind": "csv", "path"}`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// `c3d` or `csv`.
    pub kind: String,
    /// The file, relative to the session file.
    pub path: PathBuf,
    /// Landmark name → C3D point label (`c3d` kind).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub markers: Option<IndexMap<String, String>>,
    /// The time offset between the systems; aligned automatically when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sync: Option<Sync>,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// Time alignment of the marker-based recording with the video.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sync {
    /// Marker-based time at video frame 0, seconds.
    pub mb_time_at_frame0_s: f64,
    /// Fields this version does not know.
    #[serde(flatten)]
    pub extra: Extra,
}

/// What can go wrong with a session file. Paths come last in the messages.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// The file could not be read or written.
    #[error("cannot {action} session file: {source}: {path}")]
    Io {
        /// `read` or `write`.
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The file is not valid JSON.
    #[error("not valid JSON at line {line}, column {column}: {message}: {path}")]
    Json {
        /// What the parser said.
        message: String,
        /// Line, from 1.
        line: usize,
        /// Column, from 1.
        column: usize,
        /// The file.
        path: PathBuf,
    },
    /// Valid JSON, but a field has the wrong type or value.
    #[error("field `{field}`: {message}: {path}")]
    Field {
        /// Where in the document, e.g. `trials[0].fps`.
        field: String,
        /// What is wrong.
        message: String,
        /// The file.
        path: PathBuf,
    },
    /// Not a Sagitta session (`format` missing or different).
    #[error("not a Sagitta session file (`format` is {found}, expected \"{FORMAT}\"): {path}")]
    NotASession {
        /// What `format` holds, as JSON.
        found: String,
        /// The file.
        path: PathBuf,
    },
    /// Written by a newer Sagitta.
    #[error("session format version {found} is newer than this program reads (up to {VERSION}); update Sagitta to open it: {path}")]
    NewerVersion {
        /// The file's version.
        found: String,
        /// The file.
        path: PathBuf,
    },
}

/// One problem found by [`Session::validate`], naming the trial and field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Invalid {
    /// The trial's name (or `#index` when it has none); `None` for session-wide fields.
    pub trial: Option<String>,
    /// The field, e.g. `landmarks.XYZ` or `frame_range`.
    pub field: String,
    /// What is wrong and what to do.
    pub message: String,
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.trial {
            Some(trial) => write!(
                f,
                "trial {trial:?}, field `{}`: {}",
                self.field, self.message
            ),
            None => write!(f, "field `{}`: {}", self.field, self.message),
        }
    }
}

fn field_error(path: &Path, field: impl Into<String>, message: impl Into<String>) -> SessionError {
    SessionError::Field {
        field: field.into(),
        message: message.into(),
        path: path.to_path_buf(),
    }
}

/// Parses the major version from a `version` value: `1`, `1.2` or `"1.2"`.
fn major_version(value: &Value) -> Option<u64> {
    match value {
        Value::Number(n) => n
            .as_u64()
            .or_else(|| n.as_f64().filter(|v| *v >= 0.0).map(|v| v.trunc() as u64)),
        Value::String(s) => s.split('.').next()?.trim().parse().ok(),
        _ => None,
    }
}

impl Session {
    /// An empty session of the current version, resolving paths against `base_dir`.
    pub fn new(base_dir: impl Into<PathBuf>) -> Self {
        Self {
            format: FORMAT.to_string(),
            version: VERSION,
            subject: None,
            anthropometrics_mm: None,
            calibration: None,
            trials: Vec::new(),
            extra: Extra::new(),
            base_dir: base_dir.into(),
        }
    }

    /// Reads and parses a session file; relative paths will resolve against its folder.
    ///
    /// # Errors
    /// [`SessionError`]: unreadable file, malformed JSON, not a session, newer major version,
    /// a field of the wrong type (named by its place, e.g. `trials[0].fps`).
    pub fn load(path: &Path) -> Result<Self, SessionError> {
        let text = std::fs::read_to_string(path).map_err(|source| SessionError::Io {
            action: "read",
            source,
            path: path.to_path_buf(),
        })?;
        let mut session = Self::from_json_str(&text, path)?;
        session.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(session)
    }

    /// Parses a session from JSON text; `path` only names the source in errors.
    ///
    /// # Errors
    /// As [`Session::load`], without the I/O.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self, SessionError> {
        let value: Value = serde_json::from_str(text).map_err(|e| SessionError::Json {
            message: e.to_string(),
            line: e.line(),
            column: e.column(),
            path: path.to_path_buf(),
        })?;
        // Check what the document is before its fields, so that a newer file gets the
        // "update Sagitta" message rather than a complaint about a field it added.
        let Value::Object(object) = &value else {
            return Err(SessionError::NotASession {
                found: "absent (the document is not a JSON object)".to_string(),
                path: path.to_path_buf(),
            });
        };
        match object.get("format") {
            Some(Value::String(f)) if f == FORMAT => {}
            other => {
                return Err(SessionError::NotASession {
                    found: other.map_or_else(|| "absent".to_string(), Value::to_string),
                    path: path.to_path_buf(),
                });
            }
        }
        let version = object
            .get("version")
            .ok_or_else(|| field_error(path, "version", "missing"))?;
        match major_version(version) {
            Some(v) if v <= u64::from(VERSION) => {}
            Some(_) => {
                return Err(SessionError::NewerVersion {
                    found: version.to_string(),
                    path: path.to_path_buf(),
                });
            }
            None => {
                return Err(field_error(
                    path,
                    "version",
                    format!("expected a version number, found {version}"),
                ));
            }
        }
        let mut value = value;
        // Version "1.2" or 1.2 reads as major version 1; saved back as 1.
        if let Some(v) = value.get_mut("version") {
            *v = Value::from(major_version(v).unwrap_or(u64::from(VERSION)));
        }
        let session: Session = serde_path_to_error::deserialize(value).map_err(|e| {
            let field = e.path().to_string();
            field_error(path, field, e.into_inner().to_string())
        })?;
        Ok(session)
    }

    /// The session as pretty JSON text, with a final newline.
    pub fn to_json_string(&self) -> String {
        // Serialising these types cannot fail: every map key is a string.
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Writes the session atomically to `path` (temporary file, flush, rename).
    ///
    /// # Errors
    /// [`SessionError::Io`] when the folder is not writable or the disk is full; the old file,
    /// if any, is then left as it was.
    pub fn save(&self, path: &Path) -> Result<(), SessionError> {
        write_atomic(path, self.to_json_string().as_bytes()).map_err(|source| SessionError::Io {
            action: "write",
            source,
            path: path.to_path_buf(),
        })
    }

    /// `path` resolved against the session file's folder (absolute paths pass unchanged).
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        }
    }

    /// The trial named `name`.
    pub fn trial(&self, name: &str) -> Option<&Trial> {
        self.trials.iter().find(|t| t.name == name)
    }

    /// Checks what the types alone cannot: names, protocols' landmarks and segments, frame
    /// numbers, calibration and reference fields. Files on disk are not opened here.
    ///
    /// Returns every problem found, each naming its trial and field; empty when valid.
    pub fn validate(&self) -> Vec<Invalid> {
        let mut problems = Vec::new();
        let mut session_problem = |field: &str, message: String| {
            problems.push(Invalid {
                trial: None,
                field: field.to_string(),
                message,
            });
        };
        if let Some(c) = &self.calibration {
            validate_calibration(c, &mut session_problem);
        }
        if let Some(a) = &self.anthropometrics_mm {
            for (field, value) in [
                ("anthropometrics_mm.m1_hip_to_condyle", a.m1_hip_to_condyle),
                (
                    "anthropometrics_mm.m2_condyle_to_sock",
                    a.m2_condyle_to_sock,
                ),
                ("anthropometrics_mm.m3_foot_length", a.m3_foot_length),
            ] {
                if value.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                    session_problem(field, "must be a positive length in millimetres".into());
                }
            }
        }
        if self.trials.is_empty() {
            session_problem("trials", "the session has no trials".into());
        }
        let mut names = HashSet::new();
        for (i, trial) in self.trials.iter().enumerate() {
            let label = if trial.name.is_empty() {
                format!("#{i}")
            } else {
                trial.name.clone()
            };
            let mut problem = |field: &str, message: String| {
                problems.push(Invalid {
                    trial: Some(label.clone()),
                    field: field.to_string(),
                    message,
                });
            };
            if trial.name.trim().is_empty() {
                problem("name", "must not be empty".into());
            } else if trial.name.contains(['/', '\\']) || trial.name == "." || trial.name == ".." {
                problem(
                    "name",
                    "names the output folder, so it must not contain '/' or '\\' or be '.' or '..'"
                        .into(),
                );
            } else if !names.insert(trial.name.as_str()) {
                problem("name", "another trial has the same name".into());
            }
            validate_trial(trial, &mut problem);
        }
        problems
    }
}

fn validate_calibration(c: &Calibration, problem: &mut impl FnMut(&str, String)) {
    match c.kind.as_str() {
        "scale" => {
            if !c.mm_per_px.is_some_and(|v| v.is_finite() && v > 0.0) {
                problem(
                    "calibration.mm_per_px",
                    "a `scale` calibration needs a positive mm_per_px".into(),
                );
            }
        }
        "checkerboard" => {
            if c.image.is_none() {
                problem(
                    "calibration.image",
                    "a `checkerboard` calibration needs the board's image".into(),
                );
            }
            if !c.inner_corners.is_some_and(|[w, h]| w >= 2 && h >= 2) {
                problem(
                    "calibration.inner_corners",
                    "needs [columns, rows] of inner corners, each at least 2".into(),
                );
            }
            if !c.square_mm.is_some_and(|v| v.is_finite() && v > 0.0) {
                problem(
                    "calibration.square_mm",
                    "needs the side of a square in millimetres".into(),
                );
            }
        }
        other => problem(
            "calibration.kind",
            format!("unknown kind {other:?}; expected \"checkerboard\" or \"scale\""),
        ),
    }
}

fn validate_trial(trial: &Trial, problem: &mut impl FnMut(&str, String)) {
    if trial.video.as_os_str().is_empty() {
        problem(
            "video",
            "must name a video file or a folder of images".into(),
        );
    }
    if let Some(fps) = trial.fps {
        if !(fps.is_finite() && fps > 0.0) {
            problem("fps", format!("must be a positive number, got {fps}"));
        }
    }
    if let Some([first, last]) = trial.frame_range {
        if first > last {
            problem(
                "frame_range",
                format!("[{first}, {last}]: the first frame comes after the last"),
            );
        } else if !(first..=last).contains(&trial.reference_frame) {
            problem(
                "reference_frame",
                format!(
                    "frame {} is outside frame_range [{first}, {last}]",
                    trial.reference_frame
                ),
            );
        }
    }
    let protocol = trial.protocol;
    let allowed = protocol.landmarks();
    for (name, point) in &trial.landmarks {
        if !allowed.contains(&name.as_str()) {
            let expected = if allowed.is_empty() {
                "the hybrid protocol takes no landmarks".to_string()
            } else {
                format!("expected one of {}", allowed.join(", "))
            };
            problem(
                &format!("landmarks.{name}"),
                format!(
                    "{name:?} is not a landmark of the {} protocol; {expected}",
                    protocol.as_str()
                ),
            );
        } else if !(point.x.is_finite() && point.y.is_finite()) {
            problem(
                &format!("landmarks.{name}"),
                "coordinates must be finite".into(),
            );
        }
    }
    let missing: Vec<&str> = allowed
        .iter()
        .copied()
        .filter(|n| !trial.landmarks.contains_key(*n))
        .collect();
    if !missing.is_empty() {
        problem(
            "landmarks",
            format!(
                "the {} protocol needs {}; missing {}",
                protocol.as_str(),
                allowed.join(", "),
                missing.join(", ")
            ),
        );
    }
    let segments = protocol.segments();
    for (i, patch) in trial.patches.iter().enumerate() {
        if !segments.contains(&patch.segment) {
            let names: Vec<&str> = segments.iter().map(|s| s.as_str()).collect();
            problem(
                &format!("patches[{i}].segment"),
                format!(
                    "{:?} is not a segment of the {} protocol; expected one of {}",
                    patch.segment.as_str(),
                    protocol.as_str(),
                    names.join(", ")
                ),
            );
        }
        if patch.size[0] < 3 || patch.size[1] < 3 {
            problem(
                &format!("patches[{i}].size"),
                format!("{:?} is too small; at least 3x3 pixels", patch.size),
            );
        }
        if !(patch.center.x.is_finite()
            && patch.center.y.is_finite()
            && patch.angle_deg.is_finite())
        {
            problem(
                &format!("patches[{i}]"),
                "center and angle must be finite".into(),
            );
        }
    }
    if let Some(events) = &trial.events {
        if let Some([first, last]) = trial.frame_range {
            for (field, frames) in [
                ("events.heel_strike", &events.heel_strike),
                ("events.toe_off", &events.toe_off),
            ] {
                if let Some(f) = frames.iter().find(|&&f| f < first || f > last) {
                    problem(
                        field,
                        format!("frame {f} is outside frame_range [{first}, {last}]"),
                    );
                }
            }
        }
    }
    if let Some(reference) = &trial.reference {
        match reference.kind.as_str() {
            "c3d" => {
                if let Some(markers) = &reference.markers {
                    for name in markers.keys() {
                        if !allowed.contains(&name.as_str()) {
                            problem(
                                &format!("reference.markers.{name}"),
                                format!(
                                    "{name:?} is not a landmark of the {} protocol",
                                    protocol.as_str()
                                ),
                            );
                        }
                    }
                }
            }
            "csv" => {}
            other => problem(
                "reference.kind",
                format!("unknown kind {other:?}; expected \"c3d\" or \"csv\""),
            ),
        }
        if reference.path.as_os_str().is_empty() {
            problem("reference.path", "must name the reference file".into());
        }
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
///
/// # Errors
/// Any I/O error; `path` is untouched then.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".sagitta-")
        .suffix(".tmp")
        .tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    // The temporary file is private (0600); give the result the old file's permissions, or
    // the usual 0644 for a new one, so others in the lab can read a report or a session.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        let permissions = std::fs::metadata(path)
            .map(|m| m.permissions())
            .unwrap_or_else(|_| std::fs::Permissions::from_mode(0o644));
        tmp.as_file().set_permissions(permissions)?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC_EXAMPLE: &str = r#"{
  "format": "sagitta-session",
  "version": 1,
  "subject": { "id": "P01", "age_years": 9, "notes": "" },
  "anthropometrics_mm": { "m1_hip_to_condyle": 380, "m2_condyle_to_sock": 320, "m3_foot_length": 210 },
  "calibration": { "kind": "checkerboard", "image": "calib.png", "inner_corners": [9, 6], "square_mm": 25 },
  "trials": [
    {
      "name": "walk01",
      "video": "walk01.mp4",
      "fps": 60,
      "protocol": "knee",
      "side": "right",
      "direction": "left-to-right",
      "reference_frame": 42,
      "frame_range": [0, 180],
      "landmarks": { "GT": [412.5, 201.0], "LE": [430.0, 330.2], "HF": [428.1, 345.0], "LM": [440.9, 455.7] },
      "patches": [
        { "segment": "shank", "role": "front", "center": [452.0, 380.0], "size": [40, 48], "angle_deg": 0 },
        { "segment": "shank", "role": "rear",  "center": [418.0, 385.0], "size": [40, 48], "angle_deg": 0 }
      ],
      "events": { "heel_strike": [12, 78], "toe_off": [52] },
      "reference": { "kind": "c3d", "path": "walk01.c3d", "markers": { "GT": "RTRO", "LE": "RKNE", "HF": "RFIB", "LM": "RANK" } }
    }
  ]
}"#;

    fn parse(text: &str) -> Result<Session, SessionError> {
        Session::from_json_str(text, Path::new("test.sagitta.json"))
    }

    #[test]
    fn spec_example_parses_and_validates() {
        let s = parse(SPEC_EXAMPLE).expect("spec example");
        assert_eq!(s.trials.len(), 1);
        let t = &s.trials[0];
        assert_eq!(t.protocol, Protocol::Knee);
        assert_eq!(t.side, Side::Right);
        assert_eq!(t.direction, WalkingDirection::LeftToRight);
        assert_eq!(t.landmarks["LE"], ImagePoint::new(430.0, 330.2));
        assert_eq!(t.patches[1].role, PatchRole::Rear);
        assert_eq!(t.patches[0].size, [40, 48]);
        assert_eq!(t.events.as_ref().map(|e| e.toe_off.clone()), Some(vec![52]));
        assert_eq!(
            s.calibration.as_ref().map(|c| c.inner_corners),
            Some(Some([9, 6]))
        );
        assert_eq!(s.validate(), vec![]);
    }

    #[test]
    fn round_trip_is_lossless_including_unknown_fields() {
        let mut value: Value = serde_json::from_str(SPEC_EXAMPLE).expect("json");
        value["lab"] = serde_json::json!({ "name": "Gait lab", "rooms": [1, 2] });
        value["trials"][0]["operator_note"] = Value::from("re-check frame 90");
        value["trials"][0]["patches"][0]["colour"] = Value::from("red");
        value["subject"]["weight_kg"] = Value::from(31.5);
        value["calibration"]["rms_px"] = Value::from(0.21);
        let text = serde_json::to_string(&value).expect("json");
        let session = parse(&text).expect("parse");
        let saved: Value = serde_json::from_str(&session.to_json_string()).expect("json");
        // Numbers written as integers come back as floats where the type is f64; compare
        // values numerically by re-parsing both through the session types.
        let again = parse(&session.to_json_string()).expect("re-parse");
        assert_eq!(again, session);
        assert_eq!(saved["lab"], value["lab"]);
        assert_eq!(saved["trials"][0]["operator_note"], "re-check frame 90");
        assert_eq!(saved["trials"][0]["patches"][0]["colour"], "red");
        assert_eq!(saved["subject"]["weight_kg"], 31.5);
        assert_eq!(saved["calibration"]["rms_px"], 0.21);
    }

    #[test]
    fn newer_major_version_is_refused_clearly() {
        let text = SPEC_EXAMPLE.replace("\"version\": 1", "\"version\": 2");
        let err = parse(&text).expect_err("newer");
        assert!(matches!(err, SessionError::NewerVersion { .. }));
        assert!(err.to_string().contains("update Sagitta"), "{err}");
        // A newer minor version of the same major reads.
        let text = SPEC_EXAMPLE.replace("\"version\": 1", "\"version\": \"1.3\"");
        assert_eq!(parse(&text).expect("minor").version, 1);
    }

    #[test]
    fn malformed_json_names_line_and_column() {
        let err = parse("{\n  \"format\": \"sagitta-session\",\n  \"version\": 1,\n  oops\n}")
            .expect_err("malformed");
        match err {
            SessionError::Json { line, .. } => assert_eq!(line, 4),
            other => panic!("expected a JSON error, got {other}"),
        }
        assert!(matches!(
            parse("[1, 2]"),
            Err(SessionError::NotASession { .. })
        ));
        assert!(matches!(
            parse(r#"{"format": "something-else", "version": 1}"#),
            Err(SessionError::NotASession { .. })
        ));
    }

    #[test]
    fn wrong_types_name_the_field() {
        let text = SPEC_EXAMPLE.replace("\"fps\": 60", "\"fps\": \"sixty\"");
        let err = parse(&text).expect_err("wrong type");
        assert!(err.to_string().contains("trials[0].fps"), "{err}");
        let text = SPEC_EXAMPLE.replace("\"protocol\": \"knee\"", "\"protocol\": \"elbow\"");
        let err = parse(&text).expect_err("unknown protocol");
        assert!(err.to_string().contains("trials[0].protocol"), "{err}");
        let text = SPEC_EXAMPLE.replace("[412.5, 201.0]", "[412.5]");
        let err = parse(&text).expect_err("short point");
        assert!(err.to_string().contains("trials[0].landmarks.GT"), "{err}");
    }

    #[test]
    fn validation_names_trial_and_field() {
        let text = SPEC_EXAMPLE.replace("\"GT\": [412.5", "\"XYZ\": [1, 2], \"GT\": [412.5");
        let s = parse(&text).expect("parse");
        let problems = s.validate();
        assert_eq!(problems.len(), 1, "{problems:?}");
        let msg = problems[0].to_string();
        assert!(
            msg.contains("walk01") && msg.contains("landmarks.XYZ"),
            "{msg}"
        );

        let text = SPEC_EXAMPLE
            .replace("\"reference_frame\": 42", "\"reference_frame\": 400")
            .replace(
                "\"segment\": \"shank\", \"role\": \"front\"",
                "\"segment\": \"foot\", \"role\": \"front\"",
            );
        let problems = parse(&text).expect("parse").validate();
        let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
        assert_eq!(
            fields,
            ["reference_frame", "patches[0].segment"],
            "{problems:?}"
        );
    }

    #[test]
    fn relative_paths_resolve_against_the_session_folder() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("s.sagitta.json");
        std::fs::write(&path, SPEC_EXAMPLE).expect("write");
        let s = Session::load(&path).expect("load");
        assert_eq!(s.resolve(&s.trials[0].video), dir.path().join("walk01.mp4"));
        let abs = Path::new("/data/walk.mp4");
        assert_eq!(s.resolve(abs), abs);
    }

    #[test]
    fn save_is_atomic_and_reloads() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("s.sagitta.json");
        let s = parse(SPEC_EXAMPLE).expect("parse");
        s.save(&path).expect("save");
        s.save(&path).expect("save over");
        let back = Session::load(&path).expect("load");
        assert_eq!(back.trials, s.trials);
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .expect("list")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // Saving into a folder that does not exist fails and creates nothing.
        assert!(s.save(&dir.path().join("missing/s.sagitta.json")).is_err());
    }
}
