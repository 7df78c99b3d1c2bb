//! Marker-based sagittal angles from a C3D file.
//!
//! Two sources:
//! - [`AngleSource::Markers`]: the spec's own formulas ([`crate::kinematics`]) on the
//!   protocol's landmarks, mapped to C3D point labels by a [`MarkerMap`] (presets for
//!   Plug-in-Gait / CGM, Helen Hayes and Davis / BTS, or the user's own map). The lab's
//!   vertical and progression axes are detected from the data ([`detect_sagittal_frame`]),
//!   and the markers are projected onto the sagittal plane they span, so the same formulas as
//!   for video apply: `forward` along progression, `up` vertical;
//! - [`AngleSource::Model`]: the file's own model angles (`RKneeAngles`, `Matt:LHipAnglesV`
//!   …), whose X component is the sagittal angle with the spec's signs (flexion and
//!   dorsiflexion positive, `shared/data/PROVENANCE.md`).
//!
//! A frame where a needed marker is missing gives `None`: gaps are never filled.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::events::Side;
use super::filter::{filtfilt_gaps, ButterworthParams};
use super::{CompareError, SampledCurve};
use crate::geometry::{ImagePoint, WalkingDirection};
use crate::io::c3d::C3dFile;
use crate::kinematics::{thetas_from_landmarks, Angle, Protocol};

/// Every landmark name of the spec's protocols.
pub const LANDMARKS: [&str; 9] = ["GT", "LE", "HF", "LM", "CA", "VM", "TOE", "ASIS", "PSIS"];

/// Landmark names → candidate C3D labels, the first present in the file winning.
///
/// In JSON a landmark maps to one label or a list: `{"GT": "RTHI", "PSIS": ["RPSI", "SACR"]}`.
/// Labels match with or without a subject prefix, case-insensitively.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerMap {
    /// Candidates per landmark.
    #[serde(flatten)]
    pub landmarks: BTreeMap<String, Candidates>,
}

/// One label or an ordered list of labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Candidates {
    /// A single label.
    One(String),
    /// Labels in order of preference.
    Many(Vec<String>),
}

impl Candidates {
    /// The labels in order of preference.
    pub fn labels(&self) -> Vec<&str> {
        match self {
            Self::One(l) => vec![l.as_str()],
            Self::Many(v) => v.iter().map(String::as_str).collect(),
        }
    }
}

impl MarkerMap {
    /// Parses a map from JSON text.
    ///
    /// # Errors
    /// The JSON error when the text is not such a map.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The index of the point `landmark` maps to in `c3d`, if any candidate is present.
    pub fn resolve(&self, c3d: &C3dFile, landmark: &str) -> Option<(usize, String)> {
        self.landmarks
            .get(landmark)?
            .labels()
            .into_iter()
            .find_map(|label| Some((c3d.point_index(label)?, label.to_string())))
    }
}

/// Marker sets with a preset map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MarkerPreset {
    /// Vicon Plug-in-Gait and the CGM family (`RASI`, `RTHI`, `RKNE`, `RANK`, `RHEE`, `RTOE`).
    PlugInGait,
    /// Helen Hayes (Kadaba), as exported by Motion Analysis (`VSAC`, `R.TO` …).
    HelenHayes,
    /// Davis protocol as BTS writes it (`r asis`, `r bar 1`, `r knee 1`, `r mall`, `r met`).
    Davis,
}

/// Every preset, in the order [`MarkerPreset::detect`] tries them.
pub const ALL_PRESETS: [MarkerPreset; 3] = [
    MarkerPreset::PlugInGait,
    MarkerPreset::HelenHayes,
    MarkerPreset::Davis,
];

impl MarkerPreset {
    /// The preset's map for `side`.
    ///
    /// None of these marker sets has a marker on the greater trochanter or the fibular head:
    /// `GT` maps to the thigh marker, which these protocols place in the plane of the hip and
    /// knee joint centres, hence on the femur's axis in a sagittal projection; `HF` maps to
    /// the knee marker (lateral epicondyle), so the shank axis runs knee → ankle marker.
    pub fn map(self, side: Side) -> MarkerMap {
        let s = side.letter();
        let lower = s.to_ascii_lowercase();
        let entries: Vec<(&str, Vec<String>)> = match self {
            Self::PlugInGait => vec![
                ("GT", vec![format!("{s}THI")]),
                ("LE", vec![format!("{s}KNE")]),
                ("HF", vec![format!("{s}KNE")]),
                ("LM", vec![format!("{s}ANK")]),
                ("CA", vec![format!("{s}HEE")]),
                ("VM", vec![format!("{s}VMH"), format!("{s}TOE")]),
                ("TOE", vec![format!("{s}TOE")]),
                ("ASIS", vec![format!("{s}ASI")]),
                ("PSIS", vec![format!("{s}PSI"), "SACR".into()]),
            ],
            Self::HelenHayes => vec![
                ("GT", vec![format!("{s}THI")]),
                ("LE", vec![format!("{s}KNE")]),
                ("HF", vec![format!("{s}KNE")]),
                ("LM", vec![format!("{s}ANK")]),
                ("CA", vec![format!("{s}HEE")]),
                ("VM", vec![format!("{s}.TO"), format!("{s}TOE")]),
                ("TOE", vec![format!("{s}.TO"), format!("{s}TOE")]),
                ("ASIS", vec![format!("{s}ASI")]),
                ("PSIS", vec!["VSAC".into(), "SACR".into()]),
            ],
            Self::Davis => vec![
                ("GT", vec![format!("{lower} bar 1"), format!("{s}BAR1")]),
                ("LE", vec![format!("{lower} knee 1"), format!("{s}KNE1")]),
                ("HF", vec![format!("{lower} knee 1"), format!("{s}KNE1")]),
                ("LM", vec![format!("{lower} mall"), format!("{s}MALL")]),
                ("CA", vec![format!("{lower} heel"), format!("{s}HEEL")]),
                ("VM", vec![format!("{lower} met"), format!("{s}MET")]),
                ("TOE", vec![format!("{lower} met"), format!("{s}MET")]),
                ("ASIS", vec![format!("{lower} asis"), format!("{s}ASI")]),
                ("PSIS", vec!["sacrum".into(), "SACR".into()]),
            ],
        };
        MarkerMap {
            landmarks: entries
                .into_iter()
                .map(|(k, v)| (k.to_string(), Candidates::Many(v)))
                .collect(),
        }
    }

    /// The preset that resolves the most landmarks of `protocol` in `c3d` (the first such, in
    /// [`ALL_PRESETS`] order), if any resolves one.
    pub fn detect(c3d: &C3dFile, side: Side, protocol: Protocol) -> Option<Self> {
        let mut best: Option<(usize, Self)> = None;
        for preset in ALL_PRESETS {
            let map = preset.map(side);
            let count = protocol
                .landmarks()
                .iter()
                .filter(|l| map.resolve(c3d, l).is_some())
                .count();
            if count > 0 && best.is_none_or(|(b, _)| count > b) {
                best = Some((count, preset));
            }
        }
        best.map(|(_, p)| p)
    }
}

/// Where the angles come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AngleSource {
    /// The spec's formulas on projected markers.
    #[default]
    Markers,
    /// The file's own model angles (sagittal component).
    Model,
}

/// A signed lab axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabAxis {
    /// 0 = X, 1 = Y, 2 = Z.
    pub index: usize,
    /// +1 or −1.
    pub sign: i8,
}

impl LabAxis {
    /// The component of `p` along this axis.
    pub fn component(self, p: [f64; 3]) -> f64 {
        f64::from(self.sign) * p[self.index]
    }

    /// `X+`, `Y-` …, as `PROVENANCE.md` writes them.
    pub fn name(self) -> String {
        let axis = ['X', 'Y', 'Z'][self.index.min(2)];
        format!("{axis}{}", if self.sign >= 0 { '+' } else { '-' })
    }
}

/// The sagittal plane found in the data: progression (`forward`) and vertical (`up`) axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SagittalFrame {
    /// Direction of progression.
    pub forward: LabAxis,
    /// Upwards.
    pub up: LabAxis,
    /// Whether progression came from the trunk's travel (true) or, for a static or
    /// treadmill trial, from the direction the foot points (false).
    pub forward_from_travel: bool,
}

impl SagittalFrame {
    /// `p` projected onto the sagittal plane as a point the kinematics accept: `x` forward,
    /// `y` down (the image convention), walking left to right.
    pub fn project(self, p: [f64; 3]) -> ImagePoint {
        ImagePoint::new(self.forward.component(p), -self.up.component(p))
    }
}

/// Mean of `a − b` over the frames where both exist.
fn mean_difference(a: &[Option<[f64; 3]>], b: &[Option<[f64; 3]>]) -> Option<[f64; 3]> {
    let mut sum = [0.0; 3];
    let mut n = 0usize;
    for (p, q) in a.iter().zip(b) {
        if let (Some(p), Some(q)) = (p, q) {
            for k in 0..3 {
                sum[k] += p[k] - q[k];
            }
            n += 1;
        }
    }
    (n > 0).then(|| sum.map(|s| s / n as f64))
}

fn largest_axis(v: [f64; 3], exclude: Option<usize>) -> LabAxis {
    let index = (0..3)
        .filter(|&k| Some(k) != exclude)
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap_or(0);
    LabAxis {
        index,
        sign: if v[index] >= 0.0 { 1 } else { -1 },
    }
}

/// Detects the vertical and progression axes from the mapped landmarks of one leg.
///
/// Vertical: the lab axis closest to the mean vector from the most distal mapped landmark
/// (`LM`, else `CA`, `TOE`) to the most proximal one (`ASIS`, else `GT`, `LE`), pointing up.
/// Progression: the horizontal axis along which the proximal landmark travels furthest
/// between its first and last valid frames, when that travel exceeds half the leg's length;
/// otherwise (static, treadmill) the horizontal axis the foot points along (`CA` → `TOE`).
///
/// # Errors
/// [`CompareError::MarkerAngles`] when too few landmarks are mapped to decide.
pub fn detect_sagittal_frame(
    c3d: &C3dFile,
    map: &MarkerMap,
    path: &Path,
) -> Result<SagittalFrame, CompareError> {
    let fail = |reason: &str| CompareError::MarkerAngles {
        reason: reason.to_string(),
        path: path.to_path_buf(),
    };
    let trajectory = |names: &[&str]| {
        names
            .iter()
            .find_map(|n| map.resolve(c3d, n))
            .map(|(i, _)| c3d.trajectory(i))
    };
    let proximal = trajectory(&["ASIS", "GT", "LE"])
        .ok_or_else(|| fail("no proximal landmark (ASIS, GT, LE) is mapped"))?;
    let distal = trajectory(&["LM", "CA", "TOE"])
        .ok_or_else(|| fail("no distal landmark (LM, CA, TOE) is mapped"))?;
    let leg = mean_difference(&proximal, &distal)
        .ok_or_else(|| fail("the proximal and distal landmarks are never seen together"))?;
    let up = largest_axis(leg, None);
    let leg_length = leg.iter().map(|v| v * v).sum::<f64>().sqrt();

    let first = proximal.iter().flatten().next();
    let last = proximal.iter().flatten().next_back();
    if let (Some(a), Some(b)) = (first, last) {
        let travel = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let forward = largest_axis(travel, Some(up.index));
        if travel[forward.index].abs() > 0.5 * leg_length {
            return Ok(SagittalFrame {
                forward,
                up,
                forward_from_travel: true,
            });
        }
    }
    let heel = trajectory(&["CA", "LM"]);
    let toe = trajectory(&["TOE", "VM"]);
    if let (Some(heel), Some(toe)) = (heel, toe) {
        if let Some(foot) = mean_difference(&toe, &heel) {
            return Ok(SagittalFrame {
                forward: largest_axis(foot, Some(up.index)),
                up,
                forward_from_travel: false,
            });
        }
    }
    Err(fail(
        "the subject does not travel and no foot landmarks (CA, TOE) give the direction",
    ))
}

/// One output column.
#[derive(Clone, Debug, PartialEq)]
pub struct AngleColumn {
    /// The angle.
    pub angle: Angle,
    /// One value per stored frame, degrees; `None` where it cannot be measured.
    pub values_deg: Vec<Option<f64>>,
}

/// Marker-based angles of one leg over the stored frames of a C3D file.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerAngles {
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// The columns, in the protocol's order.
    pub columns: Vec<AngleColumn>,
    /// Where the values come from.
    pub source: AngleSource,
    /// The sagittal frame used (`None` for model angles).
    pub frame: Option<SagittalFrame>,
    /// Landmark → C3D label actually used (empty for model angles).
    pub markers_used: BTreeMap<String, String>,
    /// Landmarks of the protocol the map does not resolve; angles needing them are empty.
    pub unmapped_landmarks: Vec<String>,
    /// The filter applied, if any.
    pub filter: Option<ButterworthParams>,
}

impl MarkerAngles {
    /// The column of `angle` as a curve on the C3D clock (time 0 = first stored frame).
    pub fn curve(&self, angle: Angle) -> Option<SampledCurve> {
        let column = self.columns.iter().find(|c| c.angle == angle)?;
        Some(SampledCurve {
            rate_hz: self.rate_hz,
            start_time_s: 0.0,
            values: column.values_deg.clone(),
        })
    }

    /// The spec's reference CSV: `time_s` then the angle columns; empty cells where a value
    /// is missing.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("time_s");
        for c in &self.columns {
            out.push(',');
            out.push_str(c.angle.column());
        }
        out.push('\n');
        let frames = self.columns.first().map_or(0, |c| c.values_deg.len());
        for f in 0..frames {
            let _ = write!(out, "{:.6}", f as f64 / self.rate_hz);
            for c in &self.columns {
                out.push(',');
                if let Some(v) = c.values_deg.get(f).copied().flatten() {
                    let _ = write!(out, "{v:.4}");
                }
            }
            out.push('\n');
        }
        out
    }
}

/// Options of [`marker_angles`].
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerAngleParams {
    /// Protocol whose angles are computed.
    pub protocol: Protocol,
    /// Leg in focus.
    pub side: Side,
    /// Markers or model angles.
    pub source: AngleSource,
    /// Landmark map; `None` picks the preset that fits the file ([`MarkerPreset::detect`]).
    pub markers: Option<MarkerMap>,
    /// Zero-lag filter applied to the angle curves, if any.
    pub filter: Option<ButterworthParams>,
}

impl Default for MarkerAngleParams {
    /// Knee protocol, right leg, markers, preset detected, no filter.
    fn default() -> Self {
        Self {
            protocol: Protocol::Knee,
            side: Side::Right,
            source: AngleSource::Markers,
            markers: None,
            filter: None,
        }
    }
}

/// The file's own model angle (`{S}HipAngles`, `{S}KneeAngles`, `{S}AnkleAngles`, with or
/// without subject prefix and `V` suffix), X component, per stored frame.
pub fn model_angle(c3d: &C3dFile, side: Side, angle: Angle) -> Option<Vec<Option<f64>>> {
    let joint = match angle {
        Angle::HipFlexion => "Hip",
        Angle::KneeFlexion => "Knee",
        Angle::AnkleDorsiflexion => "Ankle",
        Angle::ForefootDorsiflexion => return None,
    };
    let base = format!("{}{joint}Angles", side.letter());
    let index = [base.clone(), format!("{base}V")]
        .iter()
        .find_map(|label| c3d.point_index(label))?;
    Some(
        c3d.trajectory(index)
            .into_iter()
            .map(|p| p.map(|p| p[0]))
            .collect(),
    )
}

/// Marker-based angles of one leg from a decoded C3D file; `path` names it in errors.
///
/// Landmarks the map does not resolve are listed in [`MarkerAngles::unmapped_landmarks`] and
/// the angles that need them stay empty (e.g. ankle angles without heel markers).
///
/// # Errors
/// [`CompareError::MarkerAngles`] when the protocol has no landmark axes (`hybrid`), no
/// preset fits, the axes cannot be detected, no frame gives any angle, or the file has no
/// model angle asked for; filter errors as [`filtfilt_gaps`].
pub fn marker_angles(
    c3d: &C3dFile,
    path: &Path,
    params: &MarkerAngleParams,
) -> Result<MarkerAngles, CompareError> {
    let fail = |reason: String| CompareError::MarkerAngles {
        reason,
        path: path.to_path_buf(),
    };
    let protocol = params.protocol;
    let mut unmapped = Vec::new();
    let (mut columns, frame, markers_used) = match params.source {
        AngleSource::Model => {
            let mut columns = Vec::new();
            for &angle in protocol.angles() {
                let values = model_angle(c3d, params.side, angle).ok_or_else(|| {
                    fail(format!(
                        "the file has no model angle for {} ({}{}Angles)",
                        angle.column(),
                        params.side.letter(),
                        match angle {
                            Angle::HipFlexion => "Hip",
                            Angle::KneeFlexion => "Knee",
                            _ => "Ankle",
                        }
                    ))
                })?;
                columns.push(AngleColumn {
                    angle,
                    values_deg: values,
                });
            }
            (columns, None, BTreeMap::new())
        }
        AngleSource::Markers => {
            if protocol.axes().is_empty() {
                return Err(fail(format!(
                    "protocol {} has no landmark axes; use lower-limb for marker data",
                    protocol.as_str()
                )));
            }
            let map = match &params.markers {
                Some(m) => m.clone(),
                None => MarkerPreset::detect(c3d, params.side, protocol)
                    .ok_or_else(|| {
                        fail(format!(
                            "no marker preset (Plug-in-Gait, Helen Hayes, Davis) has any of {:?} for the {:?} leg; give a marker map",
                            protocol.landmarks(),
                            params.side
                        ))
                    })?
                    .map(params.side),
            };
            let mut indices = BTreeMap::new();
            let mut used = BTreeMap::new();
            for name in protocol.landmarks() {
                match map.resolve(c3d, name) {
                    Some((i, label)) => {
                        indices.insert(name, i);
                        used.insert(name.to_string(), label);
                    }
                    None => unmapped.push(name.to_string()),
                }
            }
            let frame = detect_sagittal_frame(c3d, &map, path)?;
            let mut columns: Vec<AngleColumn> = protocol
                .angles()
                .iter()
                .map(|&angle| AngleColumn {
                    angle,
                    values_deg: Vec::with_capacity(c3d.frame_count),
                })
                .collect();
            for f in 0..c3d.frame_count {
                let landmark = |name: &str| {
                    let i = *indices.get(name)?;
                    Some(frame.project(c3d.point(f, i)?.position))
                };
                let thetas =
                    thetas_from_landmarks(protocol, WalkingDirection::LeftToRight, landmark);
                for c in &mut columns {
                    c.values_deg.push(thetas.angle_deg(c.angle));
                }
            }
            if columns
                .iter()
                .all(|c| c.values_deg.iter().all(Option::is_none))
            {
                return Err(fail(format!(
                    "no frame has the markers for {} (unmapped landmarks: {unmapped:?})",
                    protocol.as_str()
                )));
            }
            (columns, Some(frame), used)
        }
    };
    if let Some(filter) = params.filter {
        for c in &mut columns {
            c.values_deg = filtfilt_gaps(&c.values_deg, c3d.point_rate_hz, filter)?;
        }
    }
    Ok(MarkerAngles {
        rate_hz: c3d.point_rate_hz,
        columns,
        source: params.source,
        frame,
        markers_used,
        unmapped_landmarks: unmapped,
        filter: params.filter,
    })
}

/// Reads `c3d_path` and returns the reference CSV of [`MarkerAngles::to_csv`]: what
/// `sagitta mb-angles FILE.c3d --protocol P --side S [--markers MAP.json] --out mb.csv`
/// writes.
///
/// # Errors
/// [`CompareError::C3d`] when the file cannot be read; otherwise as [`marker_angles`].
pub fn marker_angles_csv(
    c3d_path: &Path,
    params: &MarkerAngleParams,
) -> Result<String, CompareError> {
    let c3d = C3dFile::read(c3d_path)?;
    Ok(marker_angles(&c3d, c3d_path, params)?.to_csv())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marker_map_json_accepts_one_or_many() {
        let map =
            MarkerMap::from_json(r#"{"GT": "RTHI", "PSIS": ["RPSI", "SACR"]}"#).expect("valid map");
        assert_eq!(map.landmarks["GT"].labels(), ["RTHI"]);
        assert_eq!(map.landmarks["PSIS"].labels(), ["RPSI", "SACR"]);
    }

    #[test]
    fn projection_uses_the_detected_axes() {
        // Progression −Y, Z up: a point at (5, −100, 900) is 100 forward, 900 up.
        let frame = SagittalFrame {
            forward: LabAxis { index: 1, sign: -1 },
            up: LabAxis { index: 2, sign: 1 },
            forward_from_travel: true,
        };
        let p = frame.project([5.0, -100.0, 900.0]);
        assert_eq!((p.x, p.y), (100.0, -900.0));
        assert_eq!(frame.forward.name(), "Y-");
    }

    /// A C3D file of a right leg walking along −X (Z up): thigh vertical, shank flexed by
    /// `knee_deg(f)` degrees in frame `f`, hip travelling 10 mm per frame.
    fn walking_leg(frames: usize, knee_deg: impl Fn(usize) -> f64) -> C3dFile {
        use crate::io::c3d::{Header, Parameters, PointSample, ProcessorType};
        let labels: Vec<String> = ["RTHI", "RKNE", "RANK", "RHEE", "RTOE", "RASI"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut points = Vec::new();
        for f in 0..frames {
            let x0 = -10.0 * f as f64;
            let (s, c) = knee_deg(f).to_radians().sin_cos();
            // Forward is −X, so "backwards" (shank behind the knee) is +X.
            let knee = [x0, 0.0, 500.0];
            let ankle = [x0 + 400.0 * s, 0.0, 500.0 - 400.0 * c];
            for p in [
                [x0, 0.0, 800.0],
                knee,
                ankle,
                [ankle[0] + 50.0, 0.0, 50.0],
                [ankle[0] - 150.0, 0.0, 50.0],
                [x0 - 50.0, 0.0, 1000.0],
            ] {
                points.push(Some(PointSample {
                    position: p,
                    residual: 0.0,
                }));
            }
        }
        C3dFile {
            processor: ProcessorType::Intel,
            header: Header {
                parameter_block: 2,
                point_count: labels.len() as u16,
                analog_values_per_frame: 0,
                first_frame_raw: 1,
                last_frame_raw: frames as u16,
                max_interpolation_gap: 0,
                scale: -1.0,
                data_block: 3,
                analog_samples_per_frame: 0,
                frame_rate_hz: 100.0,
                events: Vec::new(),
            },
            parameters: Parameters::default(),
            point_rate_hz: 100.0,
            first_frame: 0,
            frame_count: frames,
            labels,
            point_units: Some("mm".into()),
            points,
            analog_rate_hz: 0.0,
            analog_labels: Vec::new(),
            analog_units: Vec::new(),
            analog_samples_per_frame: 0,
            analog: Vec::new(),
            events: Vec::new(),
            data_section: 0..0,
            warnings: Vec::new(),
        }
    }

    #[test]
    fn known_knee_flexion_from_markers_walking_minus_x() {
        let c3d = walking_leg(50, |f| f as f64);
        let params = MarkerAngleParams::default();
        let out = marker_angles(&c3d, Path::new("synthetic.c3d"), &params).expect("computed");
        let frame = out.frame.expect("marker source");
        assert_eq!(frame.forward.name(), "X-");
        assert_eq!(frame.up.name(), "Z+");
        assert!(frame.forward_from_travel);
        assert_eq!(out.markers_used["GT"], "RTHI");
        for (f, v) in out.columns[0].values_deg.iter().enumerate() {
            let v = v.expect("all markers present");
            assert!((v - f as f64).abs() < 1e-9, "frame {f}: {v}");
        }
        let csv = out.to_csv();
        assert!(csv.starts_with("time_s,knee_flexion_deg\n0.000000,0.0000\n0.010000,1.0000\n"));
    }

    #[test]
    fn missing_marker_gives_an_empty_cell() {
        let mut c3d = walking_leg(5, |_| 20.0);
        c3d.points[2 * 6 + 2] = None; // RANK in frame 2
        let out = marker_angles(&c3d, Path::new("x.c3d"), &MarkerAngleParams::default())
            .expect("computed");
        assert_eq!(out.columns[0].values_deg[2], None);
        assert!(out.columns[0].values_deg[3].is_some());
        assert!(out.to_csv().contains("\n0.020000,\n"));
    }

    #[test]
    fn presets_differ_by_side() {
        let r = MarkerPreset::PlugInGait.map(Side::Right);
        let l = MarkerPreset::PlugInGait.map(Side::Left);
        assert_eq!(r.landmarks["LM"].labels(), ["RANK"]);
        assert_eq!(l.landmarks["LM"].labels(), ["LANK"]);
        let d = MarkerPreset::Davis.map(Side::Right);
        assert_eq!(d.landmarks["LM"].labels()[0], "r mall");
    }
}
