//! Gait events from the tracked foot (issue 6): heel strikes and toe offs of the leg in
//! focus from the landmarks the tracked segments carry, for trials whose session has no
//! events.
//!
//! [`landmark_tracks`] carries each landmark clicked on the reference frame with its
//! segment, frame by frame: the score-weighted rigid fit of the segment's active patches
//! (their centres and corners, as the tracker fits them) applied to the landmark.
//!
//! [`tracked_foot_events`] then uses, in order of preference:
//! - **Zeni et al. 2008** ([`super::events::zeni_events`]) when a proximal point is tracked
//!   (pelvis: the mean of `ASIS` and `PSIS`; else the thigh's `GT`, which travels with the
//!   hip): heel strike where the heel (`CA`, else the ankle `LM`) is furthest ahead of it,
//!   toe off where the toe (`TOE`, else `LM`) is furthest behind it;
//! - **foot velocity** otherwise (the `ankle-foot` protocol, which sees no hip): after
//!   Ghoussayni et al. 2004 ("Assessment and validation of a simple automated method for
//!   the detection of gait events and intervals", Gait & Posture 20:266–272), heel strike
//!   where the heel's speed falls below a threshold after a swing, toe off where the toe's
//!   speed rises above it after a stance. Image pixels have no millimetre scale here, so
//!   the threshold is relative: [`VelocityParams::threshold_fraction`] of the point's
//!   95th-percentile speed. The crossing comes a little before the true contact (for a
//!   (1 − cos) swing of duration T, asin(f)/π · T early: 1.3 frames at 50 fps for T = 0.4 s).
//!
//! Both run on trajectories low-pass filtered at 6 Hz (zero lag) when the frame rate allows.

use std::collections::BTreeMap;
use std::ops::RangeInclusive;

use serde::{Deserialize, Serialize};

use super::events::{zeni_events, LegEvents, ZeniParams};
use super::filter::{filtfilt_gaps, ButterworthParams};
use super::metrics::range_of;
use crate::geometry::{ImagePoint, WalkingDirection};
use crate::io::results::PatchPose;
use crate::kinematics::{Protocol, Segment};
use crate::tracking::tracker::fit_rigid;
use crate::tracking::{PatchSpec, Pose};

/// Each landmark's image position per frame of `frames` (index 0 = first frame), carried by
/// the rigid motion of its segment (the first axis of `protocol` that names it); `None` in
/// frames where the segment has no active patch.
pub fn landmark_tracks(
    protocol: Protocol,
    landmarks: &BTreeMap<String, ImagePoint>,
    specs: &[PatchSpec],
    poses: &[PatchPose],
    frames: RangeInclusive<usize>,
) -> BTreeMap<&'static str, Vec<Option<ImagePoint>>> {
    let first = *frames.start();
    let count = frames.end().saturating_sub(first) + 1;
    let mut by_frame: Vec<Vec<&PatchPose>> = vec![Vec::new(); count];
    for p in poses {
        if p.active && frames.contains(&p.frame) {
            by_frame[p.frame - first].push(p);
        }
    }
    let mut owner: Vec<(&'static str, Segment)> = Vec::new();
    for axis in protocol.axes() {
        for name in [axis.from, axis.to] {
            if !owner.iter().any(|(n, _)| *n == name) {
                owner.push((name, axis.segment));
            }
        }
    }
    let mut out = BTreeMap::new();
    for (name, segment) in owner {
        let Some(&at_reference) = landmarks.get(name) else {
            continue;
        };
        let track = by_frame
            .iter()
            .map(|matches| {
                let mut pairs = Vec::new();
                for m in matches.iter().filter(|m| m.segment == segment) {
                    let Some(spec) = specs.get(m.patch) else {
                        continue;
                    };
                    let from = Pose {
                        center: spec.center,
                        angle_deg: spec.angle_deg,
                    };
                    let to = Pose {
                        center: ImagePoint::new(m.x, m.y),
                        angle_deg: m.angle_deg,
                    };
                    let weight = m.score.max(0.0).powi(2);
                    let (hw, hh) = (
                        f64::from(spec.size_px[0]) / 2.0,
                        f64::from(spec.size_px[1]) / 2.0,
                    );
                    for (dx, dy) in [(0.0, 0.0), (-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)] {
                        pairs.push((from.point_at(dx, dy), to.point_at(dx, dy), weight));
                    }
                }
                fit_rigid(&pairs).map(|t| t.apply(at_reference))
            })
            .collect();
        out.insert(name, track);
    }
    out
}

/// How the events were found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FootEventMethod {
    /// Zeni, Richards & Higginson 2008: heel and toe relative to a proximal point.
    #[serde(rename = "zeni-2008")]
    Zeni2008,
    /// Heel and toe speed thresholds (after Ghoussayni et al. 2004).
    FootVelocity,
}

/// Settings of the foot-velocity method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityParams {
    /// Threshold as a fraction of the point's 95th-percentile speed. Default 0.2.
    pub threshold_fraction: f64,
    /// Shortest swing (or stance) before a heel strike (toe off) counts, seconds. Default 0.1.
    pub min_phase_s: f64,
    /// Shortest time between two events of one kind, seconds. Default 0.5.
    pub min_interval_s: f64,
}

impl Default for VelocityParams {
    fn default() -> Self {
        Self {
            threshold_fraction: 0.2,
            min_phase_s: 0.1,
            min_interval_s: 0.5,
        }
    }
}

/// Events found from the tracked foot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FootEvents {
    /// The method used.
    pub method: FootEventMethod,
    /// Landmark used as the heel (`CA`, or `LM` without a foot).
    pub heel: &'static str,
    /// Landmark used as the toe (`TOE`, or `LM` without a foot).
    pub toe: &'static str,
    /// Proximal reference of Zeni's method (`pelvis` or `GT`), `None` for foot velocity.
    pub proximal: Option<&'static str>,
    /// Whether the trajectories were low-pass filtered (6 Hz) first.
    pub filtered: bool,
    /// Heel strikes and toe offs, frame numbers.
    #[serde(flatten)]
    pub events: LegEvents,
}

/// Low-pass cutoff for the trajectories, Hz.
const TRAJECTORY_CUTOFF_HZ: f64 = 6.0;

fn smooth(values: Vec<Option<f64>>, fps: f64) -> (Vec<Option<f64>>, bool) {
    if fps > 2.5 * TRAJECTORY_CUTOFF_HZ {
        if let Ok(v) = filtfilt_gaps(
            &values,
            fps,
            ButterworthParams {
                cutoff_hz: TRAJECTORY_CUTOFF_HZ,
            },
        ) {
            return (v, true);
        }
    }
    (values, false)
}

/// Speed per frame (central differences, units per second); `None` at the ends and next to
/// gaps.
fn speeds(x: &[Option<f64>], y: &[Option<f64>], fps: f64) -> Vec<Option<f64>> {
    (0..x.len())
        .map(|i| {
            if i == 0 || i + 1 >= x.len() {
                return None;
            }
            let dx = x[i + 1]? - x[i - 1]?;
            let dy = y[i + 1]? - y[i - 1]?;
            Some((dx * dx + dy * dy).sqrt() * fps / 2.0)
        })
        .collect()
}

/// The 95th percentile of the present values.
fn percentile_95(values: &[Option<f64>]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().flatten().copied().collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * 0.95).round() as usize])
}

/// Frames where `speed` crosses `threshold` downwards (`falling`) or upwards, after at
/// least `min_before` frames on the other side, at least `min_interval` frames apart.
fn crossings(
    speed: &[Option<f64>],
    threshold: f64,
    falling: bool,
    min_before: usize,
    min_interval: usize,
) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    let mut run = 0usize;
    for (i, s) in speed.iter().enumerate() {
        let Some(s) = *s else {
            run = 0;
            continue;
        };
        let before_side = if falling {
            s >= threshold
        } else {
            s < threshold
        };
        if before_side {
            run += 1;
            continue;
        }
        if run >= min_before && out.last().is_none_or(|&l| i - l >= min_interval) {
            out.push(i);
        }
        run = 0;
    }
    out
}

/// Heel strikes and toe offs by heel and toe speed thresholds, one position per frame.
pub fn velocity_events(
    heel: &[Option<ImagePoint>],
    toe: &[Option<ImagePoint>],
    fps: f64,
    params: VelocityParams,
) -> LegEvents {
    let xy = |p: &[Option<ImagePoint>]| -> (Vec<Option<f64>>, Vec<Option<f64>>) {
        (
            p.iter().map(|q| q.map(|q| q.x)).collect(),
            p.iter().map(|q| q.map(|q| q.y)).collect(),
        )
    };
    let min_before = ((params.min_phase_s * fps).round() as usize).max(1);
    let min_interval = ((params.min_interval_s * fps).round() as usize).max(1);
    let events_of = |p: &[Option<ImagePoint>], falling: bool| {
        let (x, y) = xy(p);
        let s = speeds(&x, &y, fps);
        match percentile_95(&s) {
            Some(top) if top > 0.0 => crossings(
                &s,
                params.threshold_fraction * top,
                falling,
                min_before,
                min_interval,
            ),
            _ => Vec::new(),
        }
    };
    LegEvents {
        heel_strike: events_of(heel, true),
        toe_off: events_of(toe, false),
    }
}

/// Gait events from the landmark tracks of [`landmark_tracks`] (index 0 = `first_frame`),
/// by Zeni's method when a proximal point is tracked, else by foot velocity; `None` when
/// neither a heel nor an ankle is tracked.
pub fn tracked_foot_events(
    tracks: &BTreeMap<&'static str, Vec<Option<ImagePoint>>>,
    direction: WalkingDirection,
    fps: f64,
    first_frame: usize,
) -> Option<FootEvents> {
    let pick = |names: &[&'static str]| {
        names
            .iter()
            .find(|n| {
                tracks
                    .get(**n)
                    .is_some_and(|t| t.iter().any(Option::is_some))
            })
            .copied()
    };
    let heel = pick(&["CA", "LM"])?;
    let toe = pick(&["TOE", "LM"])?;
    let sign = match direction {
        WalkingDirection::LeftToRight => 1.0,
        WalkingDirection::RightToLeft => -1.0,
    };
    let forward = |name: &str| -> Vec<Option<f64>> {
        tracks
            .get(name)
            .map(|t| t.iter().map(|p| p.map(|p| sign * p.x)).collect())
            .unwrap_or_default()
    };
    let smoothed_points = |name: &str| -> (Vec<Option<ImagePoint>>, bool) {
        let t = tracks.get(name).cloned().unwrap_or_default();
        let (x, fx) = smooth(t.iter().map(|p| p.map(|p| p.x)).collect(), fps);
        let (y, _) = smooth(t.iter().map(|p| p.map(|p| p.y)).collect(), fps);
        let points = x
            .iter()
            .zip(&y)
            .map(|(x, y)| Some(ImagePoint::new((*x)?, (*y)?)))
            .collect();
        (points, fx)
    };
    let pelvis = match (pick(&["ASIS"]), pick(&["PSIS"])) {
        (Some(a), Some(p)) => Some(
            forward(a)
                .iter()
                .zip(forward(p))
                .map(|(a, p)| Some(0.5 * ((*a)? + p?)))
                .collect::<Vec<_>>(),
        ),
        (Some(one), None) | (None, Some(one)) => Some(forward(one)),
        (None, None) => None,
    };
    let (proximal, proximal_forward) = match (pelvis, pick(&["GT"])) {
        (Some(p), _) => (Some("pelvis"), Some(p)),
        (None, Some(gt)) => (Some("GT"), Some(forward(gt))),
        (None, None) => (None, None),
    };
    let shift = |e: LegEvents| LegEvents {
        heel_strike: e.heel_strike.iter().map(|f| f + first_frame).collect(),
        toe_off: e.toe_off.iter().map(|f| f + first_frame).collect(),
    };
    let scale = landmark_scale_px(tracks);
    match proximal_forward {
        Some(prox) => {
            let (heel_f, filtered) = smooth(forward(heel), fps);
            let (toe_f, _) = smooth(forward(toe), fps);
            let (prox, _) = smooth(prox, fps);
            // A leg that does not walk (a static scene, a lost track) has no events: the
            // heel must move at least a tenth of the landmarks' spread about the proximal
            // point, or every jitter would be an extreme.
            let relative: Vec<Option<f64>> = heel_f
                .iter()
                .zip(&prox)
                .map(|(h, p)| Some((*h)? - (*p)?))
                .collect();
            let walks = range_of(&relative) >= MIN_EXCURSION_FRACTION * scale;
            Some(FootEvents {
                method: FootEventMethod::Zeni2008,
                heel,
                toe,
                proximal,
                filtered,
                events: if walks {
                    shift(zeni_events(
                        &heel_f,
                        &toe_f,
                        &prox,
                        fps,
                        ZeniParams::default(),
                    ))
                } else {
                    LegEvents::default()
                },
            })
        }
        None => {
            let (heel_p, filtered) = smoothed_points(heel);
            let (toe_p, _) = smoothed_points(toe);
            let (x, y): (Vec<_>, Vec<_>) = heel_p
                .iter()
                .map(|p| (p.map(|p| p.x), p.map(|p| p.y)))
                .unzip();
            let top = percentile_95(&speeds(&x, &y, fps)).unwrap_or(0.0);
            let walks = top >= MIN_SWING_SPEED_FRACTION * scale;
            Some(FootEvents {
                method: FootEventMethod::FootVelocity,
                heel,
                toe,
                proximal: None,
                filtered,
                events: if walks {
                    shift(velocity_events(
                        &heel_p,
                        &toe_p,
                        fps,
                        VelocityParams::default(),
                    ))
                } else {
                    LegEvents::default()
                },
            })
        }
    }
}

/// Zeni's method needs the heel to move about the proximal point by at least this fraction
/// of [`landmark_scale_px`] (walking: about 0.5 of the hip-to-ankle distance).
const MIN_EXCURSION_FRACTION: f64 = 0.1;
/// The velocity method needs the heel's 95th-percentile speed to reach this fraction of
/// [`landmark_scale_px`] per second (a swinging foot: several shank lengths per second).
const MIN_SWING_SPEED_FRACTION: f64 = 0.5;

/// The largest distance between two tracked landmarks in the first frame where both are
/// present: the size of the leg in the image, pixels.
fn landmark_scale_px(tracks: &BTreeMap<&'static str, Vec<Option<ImagePoint>>>) -> f64 {
    let mut best = 0.0f64;
    let list: Vec<&Vec<Option<ImagePoint>>> = tracks.values().collect();
    for (i, a) in list.iter().enumerate() {
        for b in &list[i + 1..] {
            if let Some((p, q)) = a
                .iter()
                .zip(b.iter())
                .find_map(|(p, q)| Some(((*p)?, (*q)?)))
            {
                best = best.max(p.to(q).length_px());
            }
        }
    }
    best
}

/// Which events a trial's time normalisation uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventSource {
    /// The session's `events`.
    Session,
    /// The reference's events (its C3D `EVENT` group, or Zeni's events from its markers),
    /// moved to video frames through the sync offset.
    Reference,
    /// [`tracked_foot_events`].
    TrackedFoot,
}

/// The reference's events at the video frames, as written to `events.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceEvents {
    /// `c3d-events` or `c3d-markers-zeni-2008`.
    pub source: String,
    /// The offset they were moved by, seconds.
    pub sync_offset_s: f64,
    /// Heel strikes and toe offs, video frame numbers.
    #[serde(flatten)]
    pub events: LegEvents,
}

/// `DIR/<trial>/events.json`, written by `sagitta run` (an extension of the spec's layout):
/// the events used for time normalisation (`used`, `heel_strike`, `toe_off`) and every set
/// that was found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventsFile {
    /// Always `sagitta-events`.
    pub format: String,
    /// Format version, 1.
    pub version: u32,
    /// Trial name.
    pub trial: String,
    /// Which set the heel strikes and toe offs below are: the session's when it has events,
    /// else the reference's, else the tracked foot's.
    pub used: Option<EventSource>,
    /// Heel strikes used, frame numbers.
    #[serde(default)]
    pub heel_strike: Vec<usize>,
    /// Toe offs used, frame numbers.
    #[serde(default)]
    pub toe_off: Vec<usize>,
    /// The events found from the tracked foot, with the method, when the trial was tracked.
    #[serde(default, skip_deserializing)]
    pub tracked_foot: Option<FootEvents>,
    /// The reference's events at the video frames, when it has some.
    #[serde(default)]
    pub reference: Option<ReferenceEvents>,
}

impl EventsFile {
    /// Chooses the set to use: the session's events when given, else the reference's, else
    /// the tracked foot's (sets without two heel strikes are passed over).
    pub fn choose(
        trial: &str,
        session: Option<&LegEvents>,
        reference: Option<ReferenceEvents>,
        tracked_foot: Option<FootEvents>,
    ) -> Self {
        let usable = |e: &LegEvents| e.heel_strike.len() >= 2;
        let (used, events) = if let Some(e) = session.filter(|e| usable(e)) {
            (Some(EventSource::Session), e.clone())
        } else if let Some(r) = reference.as_ref().filter(|r| usable(&r.events)) {
            (Some(EventSource::Reference), r.events.clone())
        } else if let Some(t) = tracked_foot.as_ref().filter(|t| usable(&t.events)) {
            (Some(EventSource::TrackedFoot), t.events.clone())
        } else {
            (None, LegEvents::default())
        };
        Self {
            format: "sagitta-events".to_string(),
            version: 1,
            trial: trial.to_string(),
            used,
            heel_strike: events.heel_strike,
            toe_off: events.toe_off,
            tracked_foot,
            reference,
        }
    }

    /// The events used.
    pub fn used_events(&self) -> LegEvents {
        LegEvents {
            heel_strike: self.heel_strike.clone(),
            toe_off: self.toe_off.clone(),
        }
    }

    /// Pretty JSON text.
    pub fn to_json(&self) -> String {
        // Plain structs and integers: serialising cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::session::PatchRole;

    #[test]
    fn landmarks_follow_their_segment_rigidly() {
        // One shank patch at (100, 100); LM clicked at (100, 160). In frame 1 the patch has
        // turned 10° about its centre and moved by (5, −2): LM must be at
        // (100, 100) + (5, −2) + R(10°)(0, 60).
        let specs = [PatchSpec {
            segment: Segment::Shank,
            role: PatchRole::Main,
            center: ImagePoint::new(100.0, 100.0),
            size_px: [20, 30],
            angle_deg: 0.0,
            backup: false,
            late: false,
        }];
        let pose = |frame, x, y, angle_deg, active| PatchPose {
            frame,
            patch: 0,
            segment: Segment::Shank,
            role: PatchRole::Main,
            x,
            y,
            angle_deg,
            score: 0.9,
            active,
        };
        let poses = [
            pose(0, 100.0, 100.0, 0.0, true),
            pose(1, 105.0, 98.0, 10.0, true),
            pose(2, 0.0, 0.0, 0.0, false),
        ];
        let landmarks: BTreeMap<String, ImagePoint> = [
            ("LM".to_string(), ImagePoint::new(100.0, 160.0)),
            ("GT".to_string(), ImagePoint::new(100.0, 0.0)),
        ]
        .into_iter()
        .collect();
        let tracks = landmark_tracks(Protocol::Knee, &landmarks, &specs, &poses, 0..=2);
        let lm = &tracks["LM"];
        let p0 = lm[0].expect("frame 0");
        assert!((p0.x - 100.0).abs() < 1e-9 && (p0.y - 160.0).abs() < 1e-9);
        let (s, c) = 10f64.to_radians().sin_cos();
        let p1 = lm[1].expect("frame 1");
        assert!((p1.x - (105.0 - s * 60.0)).abs() < 1e-9, "{p1:?}");
        assert!((p1.y - (98.0 + c * 60.0)).abs() < 1e-9, "{p1:?}");
        assert_eq!(lm[2], None, "no active patch");
        // GT's segment (thigh) has no patch at all.
        assert!(tracks["GT"].iter().all(Option::is_none));
    }

    /// Forward position of a foot point walking at `stride_px` per `period` frames: still
    /// during stance, a (1 − cos) swing over `swing` frames starting at `swing_start` (mod
    /// `period`).
    fn foot_x(f: usize, period: usize, swing_start: usize, swing: usize, stride_px: f64) -> f64 {
        let cycles = ((f + period - swing_start) / period) as f64;
        let phase = (f + period - swing_start) % period;
        let done = if phase < swing {
            0.5 * (1.0 - (std::f64::consts::PI * phase as f64 / swing as f64).cos())
        } else {
            1.0
        };
        stride_px * (cycles - 1.0 + done)
    }

    #[test]
    fn foot_velocity_events_on_a_synthetic_walk() {
        // 50 fps, stride 50 frames (1 s); the toe lifts at frames 30, 80, 130; the heel lands
        // 20 frames later (50, 100, 150). Heel and toe share the motion, the heel a few
        // frames behind.
        let fps = 50.0;
        let n = 170;
        let toe: Vec<Option<ImagePoint>> = (0..n)
            .map(|f| Some(ImagePoint::new(400.0 + foot_x(f, 50, 30, 20, 300.0), 300.0)))
            .collect();
        let heel: Vec<Option<ImagePoint>> = (0..n)
            .map(|f| Some(ImagePoint::new(300.0 + foot_x(f, 50, 31, 19, 300.0), 300.0)))
            .collect();
        let e = velocity_events(&heel, &toe, fps, VelocityParams::default());
        // Unfiltered central differences: k frames into the heel's swing its speed is
        // ∝ sin(πk/19), the 95th percentile of all speeds ≈ sin(8π/19) = 0.97 of the peak, so
        // the threshold is sin(πk/19) < 0.2 · 0.97: first at k = 18 (0.16; k = 17 gives
        // 0.32), frame 31 + 18 = 49, one frame before the contact at 50.
        assert_eq!(e.heel_strike, [49, 99, 149]);
        // The toe's speed ∝ sin(πk/20) first exceeds the threshold at k = 2 (0.31; k = 1
        // gives 0.16): frames 32, 82, 132, two frames after the lift.
        assert_eq!(e.toe_off, [32, 82, 132]);

        // Through tracked_foot_events (no proximal point: foot velocity), filtered at 6 Hz,
        // frames counted from 1000: the same events within a frame.
        let tracks: BTreeMap<&'static str, Vec<Option<ImagePoint>>> =
            [("CA", heel), ("TOE", toe)].into_iter().collect();
        let e =
            tracked_foot_events(&tracks, WalkingDirection::LeftToRight, fps, 1000).expect("events");
        assert_eq!(e.method, FootEventMethod::FootVelocity);
        assert_eq!((e.heel, e.toe, e.proximal), ("CA", "TOE", None));
        let near = |got: &[usize], want: &[usize]| {
            got.len() == want.len() && got.iter().zip(want).all(|(g, w)| g.abs_diff(1000 + w) <= 1)
        };
        assert!(
            near(&e.events.heel_strike, &[49, 99, 149]),
            "{:?}",
            e.events
        );
        assert!(near(&e.events.toe_off, &[32, 82, 132]), "{:?}", e.events);
    }

    #[test]
    fn zeni_with_the_thigh_as_proximal_point_and_no_foot() {
        // Knee protocol: GT travels at 2 px per frame, LM swings ±60 px about it with a
        // 50-frame period, furthest ahead at frames 10, 60, 110, behind at 35, 85, 135.
        let n = 150;
        let gt: Vec<Option<ImagePoint>> = (0..n)
            .map(|f| Some(ImagePoint::new(1000.0 - 2.0 * f as f64, 100.0)))
            .collect();
        let lm: Vec<Option<ImagePoint>> = (0..n)
            .map(|f| {
                let w = 2.0 * std::f64::consts::PI * (f as f64 - 10.0) / 50.0;
                Some(ImagePoint::new(
                    1000.0 - 2.0 * f as f64 - 60.0 * w.cos(),
                    500.0,
                ))
            })
            .collect();
        let tracks: BTreeMap<&'static str, Vec<Option<ImagePoint>>> =
            [("GT", gt), ("LM", lm)].into_iter().collect();
        // Walking right to left: forward is −x. Frames counted from 200.
        let e =
            tracked_foot_events(&tracks, WalkingDirection::RightToLeft, 50.0, 200).expect("events");
        assert_eq!(e.method, FootEventMethod::Zeni2008);
        assert_eq!((e.heel, e.toe, e.proximal), ("LM", "LM", Some("GT")));
        assert!(e.filtered);
        // The first extreme of each kind lies within the first half window (12.5 frames)
        // or near the filtered ends, so only interior ones count.
        assert_eq!(e.events.heel_strike, [260, 310]);
        assert_eq!(e.events.toe_off, [235, 285, 335]);

        // A leg standing still with 0.05 px of jitter: no events (the landmarks are 400 px
        // apart; the heel moves far less than a tenth of that about the thigh).
        let jitter = |f: usize| 0.05 * ((f * 7919) % 13) as f64 / 13.0;
        let still: BTreeMap<&'static str, Vec<Option<ImagePoint>>> = [
            (
                "GT",
                (0..n)
                    .map(|_| Some(ImagePoint::new(500.0, 100.0)))
                    .collect(),
            ),
            (
                "LM",
                (0..n)
                    .map(|f| Some(ImagePoint::new(500.0 + jitter(f), 500.0)))
                    .collect(),
            ),
        ]
        .into_iter()
        .collect();
        let e =
            tracked_foot_events(&still, WalkingDirection::LeftToRight, 50.0, 0).expect("method");
        assert_eq!(e.events, LegEvents::default());
    }
}
