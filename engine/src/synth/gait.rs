//! Sagittal gait kinematics to drive the renderer: from a real C3D trial or from the
//! normative mean curves.

use std::path::Path;

use crate::compare::events::Side;
use crate::compare::marker_angles::{detect_sagittal_frame, MarkerPreset};
use crate::geometry::{ImagePoint, WalkingDirection};
use crate::io::c3d::C3dFile;
use crate::kinematics::{thetas_from_landmarks, Angle, Protocol};
use crate::report::normative::{Normative, SpeedClass};

/// Segment orientations of one leg, `theta` in degrees in the walking frame (forward, up),
/// as [`crate::kinematics::SegmentThetas`] defines them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LegThetas {
    /// Thigh (hip → knee); about −90° standing.
    pub thigh_deg: f64,
    /// Shank (knee → ankle).
    pub shank_deg: f64,
    /// Rearfoot / foot (heel → forefoot); about 0° standing.
    pub foot_deg: f64,
    /// Forefoot (metatarsal heads → toe), relative orientation in the world like the others.
    pub forefoot_deg: f64,
}

/// One instant of gait: where the hip is and how every segment is turned.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GaitFrame {
    /// Time from the first frame, seconds.
    pub time_s: f64,
    /// Hip joint in the walking plane, millimetres: forward, up (floor at 0).
    pub hip_mm: [f64; 2],
    /// theta(pelvis) (PSIS → ASIS); negative is anterior tilt.
    pub pelvis_deg: f64,
    /// The leg in focus (near the camera).
    pub near: LegThetas,
    /// The other leg (behind it).
    pub far: LegThetas,
}

/// Segment lengths of the rendered subject, millimetres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyDims {
    /// Hip joint to knee joint.
    pub thigh_mm: f64,
    /// Knee joint to ankle joint.
    pub shank_mm: f64,
    /// Ankle joint above the sole.
    pub ankle_height_mm: f64,
    /// Heel to the fifth metatarsal head.
    pub rearfoot_mm: f64,
    /// Metatarsal heads to the tip of the big toe.
    pub forefoot_mm: f64,
    /// Half-width of the thigh at the hip.
    pub thigh_radius_mm: f64,
    /// Half-width of the shank at the knee.
    pub shank_radius_mm: f64,
}

impl Default for BodyDims {
    /// An adult of about 1.7 m.
    fn default() -> Self {
        Self {
            thigh_mm: 420.0,
            shank_mm: 400.0,
            ankle_height_mm: 75.0,
            rearfoot_mm: 170.0,
            forefoot_mm: 70.0,
            thigh_radius_mm: 75.0,
            shank_radius_mm: 50.0,
        }
    }
}

impl BodyDims {
    /// All lengths times `factor` (a child is about 0.75).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            thigh_mm: self.thigh_mm * factor,
            shank_mm: self.shank_mm * factor,
            ankle_height_mm: self.ankle_height_mm * factor,
            rearfoot_mm: self.rearfoot_mm * factor,
            forefoot_mm: self.forefoot_mm * factor,
            thigh_radius_mm: self.thigh_radius_mm * factor,
            shank_radius_mm: self.shank_radius_mm * factor,
        }
    }
}

/// Joint angles of one leg (spec conventions, degrees) with the pelvis's theta.
fn leg_from_joints(pelvis_deg: f64, hip: f64, knee: f64, ankle: f64, toe: f64) -> LegThetas {
    // hip = theta(thigh) − theta(pelvis) + 90; knee = theta(thigh) − theta(shank);
    // ankle = theta(foot) − theta(shank) − 90; forefoot = theta(forefoot) − theta(foot).
    let thigh = hip + pelvis_deg - 90.0;
    let shank = thigh - knee;
    let foot = ankle + shank + 90.0;
    LegThetas {
        thigh_deg: thigh,
        shank_deg: shank,
        foot_deg: foot,
        forefoot_deg: foot + toe,
    }
}

/// Toe-joint dorsiflexion that follows the heel's rise: when the rearfoot points down
/// (heel off, toes on the floor) the forefoot stays nearer the floor.
fn toe_flexion_deg(foot_deg: f64) -> f64 {
    if foot_deg < 0.0 {
        -0.6 * foot_deg
    } else {
        0.0
    }
}

/// Changes a gait towards crouch: `crouch_deg` more knee flexion, half as much more hip
/// flexion and dorsiflexion, and a lower hip.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Crouch {
    /// Extra knee flexion, degrees (0 = the gait as recorded).
    pub knee_deg: f64,
}

/// Normal gait from the Schwartz 2008 mean curves (hip, knee, ankle over the cycle), repeated
/// for `cycles`, the far leg half a cycle later. The hip travels at `speed_mm_per_s` with a
/// small vertical bob; the pelvis tilts 10° anteriorly with a 2° oscillation.
///
/// # Errors
/// A message when the embedded normative data cannot be read (a build defect).
pub fn normative_gait(
    dims: &BodyDims,
    fps: f64,
    frames: usize,
    cycle_s: f64,
    speed_mm_per_s: f64,
    crouch: Crouch,
) -> Result<Vec<GaitFrame>, String> {
    let norm = Normative::schwartz_2008().map_err(|e| e.to_string())?;
    let class = norm
        .class(SpeedClass::Free)
        .ok_or("the normative data have no free-speed class")?;
    let curve = |angle: Angle, pct: f64| -> f64 {
        class
            .curves
            .get(&angle)
            .and_then(|c| c.at(pct.rem_euclid(100.0)))
            .map_or(0.0, |v| v.0)
    };
    let leg_len = dims.thigh_mm + dims.shank_mm + dims.ankle_height_mm;
    let mut out = Vec::with_capacity(frames);
    for k in 0..frames {
        let t = k as f64 / fps;
        let pct = 100.0 * t / cycle_s;
        let phase = 2.0 * std::f64::consts::PI * t / cycle_s;
        let pelvis = -10.0 + 2.0 * (2.0 * phase).sin();
        let joints = |p: f64| {
            let hip = curve(Angle::HipFlexion, p) + 0.6 * crouch.knee_deg;
            let knee = curve(Angle::KneeFlexion, p) + crouch.knee_deg;
            let ankle = curve(Angle::AnkleDorsiflexion, p) + 0.4 * crouch.knee_deg;
            (hip, knee, ankle)
        };
        let leg = |p: f64| {
            let (hip, knee, ankle) = joints(p);
            let base = leg_from_joints(pelvis, hip, knee, ankle, 0.0);
            leg_from_joints(pelvis, hip, knee, ankle, toe_flexion_deg(base.foot_deg))
        };
        let crouch_drop = leg_len * (1.0 - (0.5 * crouch.knee_deg.to_radians()).cos()) * 1.6;
        out.push(GaitFrame {
            time_s: t,
            hip_mm: [
                speed_mm_per_s * t,
                leg_len * 0.97 - crouch_drop + 15.0 * (2.0 * phase).cos(),
            ],
            pelvis_deg: pelvis,
            near: leg(pct),
            far: leg(pct + 50.0),
        });
    }
    Ok(out)
}

/// Per stored C3D frame: pelvis, thigh, shank, foot thetas of one leg, and its hip point.
struct C3dLeg {
    thetas: Vec<Option<[f64; 4]>>,
    hip_mm: Vec<Option<[f64; 2]>>,
}

fn c3d_leg(c3d: &C3dFile, path: &Path, side: Side) -> Result<C3dLeg, String> {
    let protocol = Protocol::LowerLimb;
    let preset = MarkerPreset::detect(c3d, side, protocol)
        .ok_or_else(|| format!("no marker preset fits {}", path.display()))?;
    let map = preset.map(side);
    let frame = detect_sagittal_frame(c3d, &map, path).map_err(|e| e.to_string())?;
    let mut indices = Vec::new();
    for name in protocol.landmarks() {
        let (i, _) = map
            .resolve(c3d, name)
            .ok_or_else(|| format!("{}: landmark {name} is not mapped", path.display()))?;
        indices.push((name, i));
    }
    let mut thetas = Vec::with_capacity(c3d.frame_count);
    let mut hip = Vec::with_capacity(c3d.frame_count);
    for f in 0..c3d.frame_count {
        let landmark = |name: &str| -> Option<ImagePoint> {
            let &(_, i) = indices.iter().find(|(n, _)| *n == name)?;
            Some(frame.project(c3d.point(f, i)?.position))
        };
        let t = thetas_from_landmarks(protocol, WalkingDirection::LeftToRight, landmark);
        thetas.push(match (t.pelvis_deg, t.thigh_deg, t.shank_deg, t.foot_deg) {
            (Some(a), Some(b), Some(c), Some(d)) => Some([a, b, c, d]),
            _ => None,
        });
        hip.push(landmark("GT").map(|p| [p.x, -p.y]));
    }
    Ok(C3dLeg {
        thetas,
        hip_mm: hip,
    })
}

/// Real gait from a C3D trial with a lower-limb marker set (Plug-in-Gait, Helen Hayes,
/// Davis): both legs' segment orientations projected on the sagittal plane, resampled at
/// `fps` over the longest stretch where every landmark of both legs is present, and
/// `crouch` added to the joint angles. The hip point is the near leg's trochanter marker
/// (its height shifted so the lowest frame stands on the floor).
///
/// # Errors
/// A message when the file cannot be read, no preset fits, or fewer than `min_frames`
/// frames have every marker.
pub fn c3d_gait(
    path: &Path,
    near: Side,
    fps: f64,
    min_frames: usize,
    dims: &BodyDims,
    crouch: Crouch,
) -> Result<Vec<GaitFrame>, String> {
    let c3d = C3dFile::read(path).map_err(|e| e.to_string())?;
    let far_side = match near {
        Side::Left => Side::Right,
        Side::Right => Side::Left,
    };
    let a = c3d_leg(&c3d, path, near)?;
    let b = c3d_leg(&c3d, path, far_side)?;
    let ok: Vec<bool> = (0..c3d.frame_count)
        .map(|f| a.thetas[f].is_some() && b.thetas[f].is_some() && a.hip_mm[f].is_some())
        .collect();
    // Longest run of complete frames.
    let (mut best, mut start) = ((0, 0), None);
    for (f, &good) in ok.iter().chain(std::iter::once(&false)).enumerate() {
        match (good, start) {
            (true, None) => start = Some(f),
            (false, Some(s)) => {
                if f - s > best.1 - best.0 {
                    best = (s, f);
                }
                start = None;
            }
            _ => {}
        }
    }
    let rate = c3d.point_rate_hz;
    let duration_s = (best.1 - best.0).saturating_sub(1) as f64 / rate;
    let frames = (duration_s * fps).floor() as usize + 1;
    if best.1 - best.0 < 2 || frames < min_frames {
        return Err(format!(
            "{}: only {} consecutive frames have every marker of both legs",
            path.display(),
            best.1 - best.0
        ));
    }
    let lerp = |v: &[Option<[f64; 4]>], x: f64| -> [f64; 4] {
        let i = (x.floor() as usize).min(best.1 - 2);
        let t = x - i as f64;
        let (p, q) = (v[i].unwrap_or_default(), v[i + 1].unwrap_or_default());
        std::array::from_fn(|k| p[k] + (q[k] - p[k]) * t)
    };
    let hip_at = |x: f64| -> [f64; 2] {
        let i = (x.floor() as usize).min(best.1 - 2);
        let t = x - i as f64;
        let (p, q) = (
            a.hip_mm[i].unwrap_or_default(),
            a.hip_mm[i + 1].unwrap_or_default(),
        );
        [p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t]
    };
    let leg_len = dims.thigh_mm + dims.shank_mm + dims.ankle_height_mm;
    let mut out = Vec::with_capacity(frames);
    let hip0 = hip_at(best.0 as f64);
    let mut hips = Vec::with_capacity(frames);
    for k in 0..frames {
        let x = best.0 as f64 + k as f64 * rate / fps;
        let (ta, tb) = (lerp(&a.thetas, x), lerp(&b.thetas, x));
        let pelvis = ta[0];
        let leg = |t: [f64; 4]| {
            // Joint angles of the record, then crouch, then back to thetas on this pelvis.
            let hip = t[1] - pelvis + 90.0 + 0.6 * crouch.knee_deg;
            let knee = t[1] - t[2] + crouch.knee_deg;
            let ankle = t[3] - t[2] - 90.0 + 0.4 * crouch.knee_deg;
            let base = leg_from_joints(pelvis, hip, knee, ankle, 0.0);
            leg_from_joints(pelvis, hip, knee, ankle, toe_flexion_deg(base.foot_deg))
        };
        let h = hip_at(x);
        hips.push([h[0] - hip0[0], h[1] - hip0[1]]);
        out.push(GaitFrame {
            time_s: k as f64 / fps,
            hip_mm: [0.0, 0.0],
            pelvis_deg: pelvis,
            near: leg(ta),
            far: leg(tb),
        });
    }
    // The record's own vertical motion, scaled to this body, on a standing height.
    let crouch_drop = leg_len * (1.0 - (0.5 * crouch.knee_deg.to_radians()).cos()) * 1.6;
    let mean_up = hips.iter().map(|h| h[1]).sum::<f64>() / hips.len() as f64;
    for (g, h) in out.iter_mut().zip(&hips) {
        g.hip_mm = [h[0], leg_len * 0.97 - crouch_drop + (h[1] - mean_up)];
    }
    Ok(out)
}
