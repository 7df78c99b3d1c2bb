//! Synthetic side-view walking trials with exactly known angles, for tests, benchmarks and
//! the bundled demo.
//!
//! A subject is a rigid-segment chain in the walking plane (pelvis and trunk, thigh, shank,
//! rearfoot, forefoot of both legs, optionally the near arm) driven by real kinematics
//! ([`gait::c3d_gait`], from a shared C3D trial) or by the normative means
//! ([`gait::normative_gait`]). Each segment is a tapered capsule with its own cloth or skin
//! texture fixed in the segment's frame, so it moves rigidly; the leg in focus is drawn over
//! the trunk, the other leg behind it, darker; the background is a static cluttered scene.
//! Optional degradations: lighting drift, sensor noise, JPEG compression.
//!
//! The truth is what was drawn: each segment's axis runs through the landmarks the spec
//! names (GT→LE on the thigh, HF→LM on the shank, CA→VM on the rearfoot, VM→TOE on the
//! forefoot, PSIS→ASIS on the pelvis), and the true angles are the spec's formulas on those
//! landmarks, per frame. The operator's landmarks and patches (two per segment, inside its
//! silhouette, aligned with its axis, front and rear) are given on a mid-stance reference
//! frame, as a careful operator would place them.

pub mod gait;
pub mod hybrid;

use std::collections::BTreeMap;
use std::sync::Arc;

use image::{Rgb, RgbImage};
use rayon::prelude::*;

use crate::compare::events::Side;
use crate::geometry::{ImagePoint, WalkingDirection};
use crate::io::session::{Extra, Patch, PatchRole, Trial};
use crate::kinematics::{thetas_from_landmarks, Angle, Protocol, Segment};
use crate::tracking::Pose;
use crate::video::MemorySource;

pub use gait::{BodyDims, Crouch, GaitFrame, LegThetas};

/// How the trial is filmed and degraded.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneParams {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Scale in the walking plane, millimetres per pixel (about 2.2 for a whole adult leg in
    /// 480 rows; below 1 for the zoomed ankle-foot view).
    pub mm_per_px: f64,
    /// Direction of progression in the image.
    pub direction: WalkingDirection,
    /// The protocol the trial is set up for (which landmarks and patches are given).
    pub protocol: Protocol,
    /// The leg in focus (nearest the camera).
    pub side: Side,
    /// Segment sizes.
    pub dims: BodyDims,
    /// Seed of the textures, the background and the noise.
    pub seed: u64,
    /// Standard deviation of the sensor noise, grey levels (0 = none).
    pub noise_sigma: f64,
    /// Relative amplitude of a slow change of the illumination over the clip (0.2 = ±20 %).
    pub lighting_drift: f64,
    /// JPEG-compress every frame at this quality (1–100), or not at all.
    pub jpeg_quality: Option<u8>,
    /// A cluttered background (shapes and edges) instead of a plain wall and floor.
    pub clutter: bool,
    /// Draw the near arm, swinging in front of the hip and thigh.
    pub arm: bool,
    /// Relative contrast of the cloth and skin textures (0.35 is plain trousers with a print).
    pub texture_contrast: f64,
}

impl Default for SceneParams {
    /// 640×480 at 2.2 mm/px, left to right, knee protocol, right leg, adult, no degradation,
    /// plain background, no arm.
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            mm_per_px: 2.2,
            direction: WalkingDirection::LeftToRight,
            protocol: Protocol::Knee,
            side: Side::Right,
            dims: BodyDims::default(),
            seed: 1,
            noise_sigma: 0.0,
            lighting_drift: 0.0,
            jpeg_quality: None,
            clutter: false,
            arm: false,
            texture_contrast: 0.35,
        }
    }
}

/// A rendered trial with its truth.
#[derive(Clone, Debug)]
pub struct SynthTrial {
    /// The frames, all of the clip.
    pub frames: Vec<Arc<RgbImage>>,
    /// Frame rate.
    pub fps: f64,
    /// How it was rendered.
    pub scene: SceneParams,
    /// The mid-stance frame the landmarks and patches are given on.
    pub reference_frame: usize,
    /// First and last frame (both included) where every landmark of the protocol is in view.
    pub frame_range: (usize, usize),
    /// Every landmark of the protocol in every frame, image pixels.
    pub landmarks: Vec<BTreeMap<String, ImagePoint>>,
    /// The true angles of every frame, in the protocol's column order.
    pub truth_deg: Vec<Vec<f64>>,
    /// The operator's patches on the reference frame.
    pub patches: Vec<Patch>,
}

impl SynthTrial {
    /// The frames as a frame source.
    pub fn source(&self) -> MemorySource {
        MemorySource::from_shared(self.frames.clone(), self.fps)
    }

    /// The session trial an operator would have set up (`video` is where the frames are).
    pub fn trial(&self, name: &str, video: &str, with_patches: bool) -> Trial {
        Trial {
            name: name.to_string(),
            video: video.into(),
            fps: Some(self.fps),
            protocol: self.scene.protocol,
            side: self.scene.side,
            direction: self.scene.direction,
            reference_frame: self.reference_frame,
            frame_range: Some([self.frame_range.0, self.frame_range.1]),
            landmarks: self.landmarks[self.reference_frame]
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            patches: if with_patches {
                self.patches.clone()
            } else {
                Vec::new()
            },
            events: None,
            reference: None,
            extra: Extra::default(),
        }
    }

    /// The truth as a reference CSV (`time_s` then the protocol's angle columns), over the
    /// frame range.
    pub fn truth_csv(&self) -> String {
        let mut out = String::from("time_s");
        for a in self.scene.protocol.angles() {
            out.push(',');
            out.push_str(a.column());
        }
        out.push('\n');
        for f in self.frame_range.0..=self.frame_range.1 {
            out.push_str(&format!("{:.6}", f as f64 / self.fps));
            for v in &self.truth_deg[f] {
                out.push_str(&format!(",{v:.4}"));
            }
            out.push('\n');
        }
        out
    }
}

/// How well measured angles follow the truth, over the frame range, per angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleScore {
    /// The angle.
    pub angle: Angle,
    /// RMS difference after each curve's own mean is removed, degrees.
    pub rmsd_deg: f64,
    /// |mean(measured) − mean(truth)|, degrees.
    pub delta_deg: f64,
    /// Largest absolute difference in one frame, degrees.
    pub max_error_deg: f64,
    /// Fraction of the frames with a measured value.
    pub coverage: f64,
}

/// Scores `measured[frame - first][angle]` (the frames of the range, in order) against the
/// truth.
pub fn score_angles(trial: &SynthTrial, measured: &[Vec<Option<f64>>]) -> Vec<AngleScore> {
    let (first, last) = trial.frame_range;
    let angles = trial.scene.protocol.angles();
    angles
        .iter()
        .enumerate()
        .map(|(k, &angle)| {
            let pairs: Vec<(f64, f64)> = (first..=last)
                .filter_map(|f| {
                    let m = measured.get(f - first)?.get(k).copied().flatten()?;
                    Some((m, trial.truth_deg[f][k]))
                })
                .collect();
            let n = pairs.len().max(1) as f64;
            let mean_m = pairs.iter().map(|p| p.0).sum::<f64>() / n;
            let mean_t = pairs.iter().map(|p| p.1).sum::<f64>() / n;
            let rmsd = (pairs
                .iter()
                .map(|p| ((p.0 - mean_m) - (p.1 - mean_t)).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            AngleScore {
                angle,
                rmsd_deg: rmsd,
                delta_deg: (mean_m - mean_t).abs(),
                max_error_deg: pairs.iter().map(|p| (p.0 - p.1).abs()).fold(0.0, f64::max),
                coverage: pairs.len() as f64 / (last - first + 1) as f64,
            }
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// The body in the walking plane (millimetres, x forward, y up).

type Mm = [f64; 2];

fn add(a: Mm, b: Mm) -> Mm {
    [a[0] + b[0], a[1] + b[1]]
}

fn scale(a: Mm, s: f64) -> Mm {
    [a[0] * s, a[1] * s]
}

fn unit_deg(theta_deg: f64) -> Mm {
    let (s, c) = theta_deg.to_radians().sin_cos();
    [c, s]
}

/// Rotates the forward/up local offset `(along, up)` by `theta`.
fn local(origin: Mm, theta_deg: f64, along: f64, normal: f64) -> Mm {
    let u = unit_deg(theta_deg);
    let n = [-u[1], u[0]];
    add(origin, add(scale(u, along), scale(n, normal)))
}

/// Which surface a shape wears.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Cloth {
    Trousers,
    Shirt,
    Skin,
    Shoe,
}

/// A tapered capsule from `a` (radius `ra`) to `b` (radius `rb`), textured in the frame at
/// `origin` turned by `theta_deg`.
#[derive(Clone, Copy, Debug)]
struct Capsule {
    a: Mm,
    b: Mm,
    ra: f64,
    rb: f64,
    origin: Mm,
    theta_deg: f64,
    cloth: Cloth,
    seed: u64,
    shade: f64,
}

impl Capsule {
    /// Signed distance (approximate for unequal radii), millimetres; negative inside.
    fn distance_mm(&self, p: Mm) -> f64 {
        let ab = [self.b[0] - self.a[0], self.b[1] - self.a[1]];
        let ap = [p[0] - self.a[0], p[1] - self.a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if len2 > 0.0 {
            ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
        (q[0] * q[0] + q[1] * q[1]).sqrt() - (self.ra + (self.rb - self.ra) * t)
    }

    /// Texture coordinates of `p` in the shape's own frame, millimetres.
    fn local_mm(&self, p: Mm) -> (f64, f64) {
        let u = unit_deg(self.theta_deg);
        let d = [p[0] - self.origin[0], p[1] - self.origin[1]];
        (d[0] * u[0] + d[1] * u[1], -d[0] * u[1] + d[1] * u[0])
    }
}

/// Every landmark, and the shapes of one frame, back to front.
struct Body {
    landmarks: BTreeMap<&'static str, Mm>,
    shapes: Vec<Capsule>,
    /// Radius of each protocol segment at its axis's middle, mm (for patch sizes).
    radius_mm: BTreeMap<Segment, f64>,
}

struct LegPoints {
    hip: Mm,
    knee: Mm,
    hf: Mm,
    ankle: Mm,
    ca: Mm,
    vm: Mm,
    toe: Mm,
}

fn leg_points(d: &BodyDims, hip: Mm, t: &LegThetas) -> LegPoints {
    let knee = add(hip, scale(unit_deg(t.thigh_deg), d.thigh_mm));
    let ankle = add(knee, scale(unit_deg(t.shank_deg), d.shank_mm));
    let hf = add(knee, scale(unit_deg(t.shank_deg), 0.07 * d.shank_mm));
    let heel_r = 0.38 * d.ankle_height_mm;
    let ca = local(
        ankle,
        t.foot_deg,
        -0.28 * d.rearfoot_mm,
        -(d.ankle_height_mm - heel_r),
    );
    let vm = add(ca, scale(unit_deg(t.foot_deg), d.rearfoot_mm));
    let toe = add(vm, scale(unit_deg(t.forefoot_deg), d.forefoot_mm));
    LegPoints {
        hip,
        knee,
        hf,
        ankle,
        ca,
        vm,
        toe,
    }
}

fn leg_shapes(d: &BodyDims, p: &LegPoints, t: &LegThetas, seed: u64, shade: f64) -> Vec<Capsule> {
    let heel_r = 0.38 * d.ankle_height_mm;
    let cap = |a: Mm, b: Mm, ra: f64, rb: f64, origin: Mm, theta: f64, cloth, k: u64| Capsule {
        a,
        b,
        ra,
        rb,
        origin,
        theta_deg: theta,
        cloth,
        seed: seed.wrapping_mul(31).wrapping_add(k),
        shade,
    };
    vec![
        cap(
            p.hip,
            p.knee,
            d.thigh_radius_mm,
            0.68 * d.thigh_radius_mm,
            p.hip,
            t.thigh_deg,
            Cloth::Trousers,
            1,
        ),
        cap(
            p.knee,
            p.ankle,
            d.shank_radius_mm,
            0.62 * d.shank_radius_mm,
            p.knee,
            t.shank_deg,
            Cloth::Trousers,
            2,
        ),
        cap(
            p.ca,
            p.vm,
            heel_r * 1.05,
            0.8 * heel_r,
            p.ca,
            t.foot_deg,
            Cloth::Shoe,
            3,
        ),
        cap(
            p.vm,
            p.toe,
            0.75 * heel_r,
            0.5 * heel_r,
            p.vm,
            t.forefoot_deg,
            Cloth::Shoe,
            4,
        ),
    ]
}

fn body(g: &GaitFrame, scene: &SceneParams) -> Body {
    let d = &scene.dims;
    let s = d.thigh_mm / 420.0;
    let pelvis = g.pelvis_deg;
    let hip = g.hip_mm;
    let psis = local(hip, pelvis, -95.0 * s, 70.0 * s);
    let asis = local(hip, pelvis, 85.0 * s, 70.0 * s);
    // The toe joint bends only where the protocol measures it; elsewhere the foot is one
    // rigid segment (CA → TOE), as the tracker assumes.
    let rigid_foot = |t: &LegThetas| {
        if scene.protocol == Protocol::AnkleFoot {
            *t
        } else {
            LegThetas {
                forefoot_deg: t.foot_deg,
                ..*t
            }
        }
    };
    let (near_t, far_t) = (rigid_foot(&g.near), rigid_foot(&g.far));
    let near = leg_points(d, hip, &near_t);
    let far = leg_points(d, add(hip, [8.0 * s, 4.0 * s]), &far_t);
    let mut shapes = leg_shapes(d, &far, &far_t, scene.seed.wrapping_add(100), 0.62);
    // Trunk and pelvis, rigid with the pelvis.
    shapes.push(Capsule {
        a: local(hip, pelvis, -20.0 * s, 140.0 * s),
        b: local(hip, pelvis, -40.0 * s, 560.0 * s),
        ra: 120.0 * s,
        rb: 125.0 * s,
        origin: hip,
        theta_deg: pelvis,
        cloth: Cloth::Shirt,
        seed: scene.seed.wrapping_add(7),
        shade: 1.0,
    });
    shapes.push(Capsule {
        a: psis,
        b: asis,
        ra: 85.0 * s,
        rb: 80.0 * s,
        origin: hip,
        theta_deg: pelvis,
        cloth: Cloth::Trousers,
        seed: scene.seed.wrapping_add(8),
        shade: 1.0,
    });
    shapes.extend(leg_shapes(d, &near, &near_t, scene.seed, 1.0));
    if scene.arm {
        let shoulder = local(hip, pelvis, -25.0 * s, 500.0 * s);
        let arm_deg = -90.0 - 0.8 * (g.near.thigh_deg + 90.0);
        let hand = add(shoulder, scale(unit_deg(arm_deg), 690.0 * s));
        shapes.push(Capsule {
            a: shoulder,
            b: hand,
            ra: 45.0 * s,
            rb: 32.0 * s,
            origin: shoulder,
            theta_deg: arm_deg,
            cloth: Cloth::Skin,
            seed: scene.seed.wrapping_add(9),
            shade: 1.0,
        });
    }
    let mut landmarks = BTreeMap::new();
    landmarks.insert("GT", near.hip);
    landmarks.insert("LE", near.knee);
    landmarks.insert("HF", near.hf);
    landmarks.insert("LM", near.ankle);
    landmarks.insert("CA", near.ca);
    landmarks.insert("VM", near.vm);
    landmarks.insert("TOE", near.toe);
    landmarks.insert("ASIS", asis);
    landmarks.insert("PSIS", psis);
    let heel_r = 0.38 * d.ankle_height_mm;
    let radius_mm = BTreeMap::from([
        (Segment::Pelvis, 80.0 * s),
        (Segment::Thigh, 0.84 * d.thigh_radius_mm),
        (Segment::Shank, 0.81 * d.shank_radius_mm),
        (Segment::Foot, 0.9 * heel_r),
        (Segment::Rearfoot, 0.9 * heel_r),
        (Segment::Forefoot, 0.62 * heel_r),
    ]);
    Body {
        landmarks,
        shapes,
        radius_mm,
    }
}

// ---------------------------------------------------------------------------------------
// Camera and raster.

/// Maps walking-plane millimetres to image pixels and back.
#[derive(Clone, Copy, Debug)]
struct Camera {
    /// World point at the image centre.
    center_mm: Mm,
    center_px: [f64; 2],
    mm_per_px: f64,
    sign: f64,
}

impl Camera {
    fn px_from_mm(self, p: Mm) -> ImagePoint {
        ImagePoint::new(
            self.center_px[0] + self.sign * (p[0] - self.center_mm[0]) / self.mm_per_px,
            self.center_px[1] - (p[1] - self.center_mm[1]) / self.mm_per_px,
        )
    }

    fn mm_from_px(self, x: f64, y: f64) -> Mm {
        [
            self.center_mm[0] + self.sign * (x - self.center_px[0]) * self.mm_per_px,
            self.center_mm[1] - (y - self.center_px[1]) * self.mm_per_px,
        ]
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn lattice(seed: u64, i: i64, j: i64) -> f64 {
    let h = splitmix(seed ^ (i as u64).wrapping_mul(0x1000_0000_01B3) ^ (j as u64).rotate_left(32));
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Smooth value noise in [−1, 1] with unit feature size.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (i, j) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = lattice(seed, i, j);
    let b = lattice(seed, i + 1, j);
    let c = lattice(seed, i, j + 1);
    let d = lattice(seed, i + 1, j + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

fn cloth_colour(cloth: Cloth, seed: u64) -> [f64; 3] {
    let jitter = |k: u64| 0.85 + 0.3 * ((splitmix(seed ^ k) >> 11) as f64 / (1u64 << 53) as f64);
    let base = match cloth {
        Cloth::Trousers => [70.0, 82.0, 120.0],
        Cloth::Shirt => [150.0, 60.0, 55.0],
        Cloth::Skin => [196.0, 150.0, 122.0],
        Cloth::Shoe => [58.0, 52.0, 50.0],
    };
    [
        base[0] * jitter(1),
        base[1] * jitter(2),
        base[2] * jitter(3),
    ]
}

/// Texture brightness factor at local `(u, v)` millimetres.
fn texture(seed: u64, u: f64, v: f64, contrast: f64) -> f64 {
    let coarse = value_noise(seed, u / 16.0, v / 16.0);
    let fine = value_noise(seed ^ 0x55, u / 6.5, v / 6.5);
    1.0 + contrast * (0.65 * coarse + 0.55 * fine)
}

fn background(scene: &SceneParams, camera: &Camera) -> Vec<[f32; 3]> {
    let (w, h) = (scene.width_px as usize, scene.height_px as usize);
    let seed = scene.seed.wrapping_add(0xB6);
    // Clutter: axis-aligned boxes of random colour in world millimetres.
    let boxes: Vec<([f64; 4], [f64; 3])> = if scene.clutter {
        (0..40u64)
            .map(|k| {
                let r = |m: u64| (splitmix(seed ^ (k * 16 + m)) >> 11) as f64 / (1u64 << 53) as f64;
                let c = camera.mm_from_px(r(0) * w as f64, r(1) * h as f64);
                let (bw, bh) = (40.0 + 300.0 * r(2), 40.0 + 400.0 * r(3));
                (
                    [
                        c[0] - bw / 2.0,
                        c[1] - bh / 2.0,
                        c[0] + bw / 2.0,
                        c[1] + bh / 2.0,
                    ],
                    [
                        40.0 + 200.0 * r(4),
                        40.0 + 200.0 * r(5),
                        40.0 + 200.0 * r(6),
                    ],
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut out = vec![[0.0f32; 3]; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let p = camera.mm_from_px(x as f64, y as f64);
            let mut c = if p[1] < 0.0 {
                // Floor.
                let n = value_noise(seed ^ 3, p[0] / 40.0, p[1] / 15.0);
                [120.0 + 18.0 * n, 112.0 + 18.0 * n, 100.0 + 18.0 * n]
            } else {
                let n = value_noise(seed ^ 4, p[0] / 120.0, p[1] / 120.0);
                [188.0 + 14.0 * n, 186.0 + 14.0 * n, 178.0 + 14.0 * n]
            };
            for (b, col) in &boxes {
                if p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3] && p[1] >= 0.0 {
                    let n = value_noise(seed ^ 9, p[0] / 25.0, p[1] / 25.0);
                    c = [col[0] + 25.0 * n, col[1] + 25.0 * n, col[2] + 25.0 * n];
                }
            }
            *px = [c[0] as f32, c[1] as f32, c[2] as f32];
        }
    });
    out
}

fn rasterise(
    scene: &SceneParams,
    camera: &Camera,
    backdrop: &[[f32; 3]],
    body: &Body,
    frame: usize,
    frames: usize,
) -> RgbImage {
    let (w, h) = (scene.width_px as usize, scene.height_px as usize);
    let mut img = backdrop.to_vec();
    let mpp = camera.mm_per_px;
    for shape in &body.shapes {
        let pa = camera.px_from_mm(shape.a);
        let pb = camera.px_from_mm(shape.b);
        let r = shape.ra.max(shape.rb) / mpp + 2.0;
        let x0 = (pa.x.min(pb.x) - r).floor().max(0.0) as usize;
        let x1 = ((pa.x.max(pb.x) + r).ceil().max(0.0) as usize).min(w);
        let y0 = (pa.y.min(pb.y) - r).floor().max(0.0) as usize;
        let y1 = ((pa.y.max(pb.y) + r).ceil().max(0.0) as usize).min(h);
        if x0 >= x1 || y0 >= y1 {
            continue;
        }
        let colour = cloth_colour(shape.cloth, shape.seed);
        let radius_mid = 0.5 * (shape.ra + shape.rb);
        for y in y0..y1 {
            for x in x0..x1 {
                let p = camera.mm_from_px(x as f64, y as f64);
                let d_px = shape.distance_mm(p) / mpp;
                let coverage = (0.5 - d_px).clamp(0.0, 1.0);
                if coverage <= 0.0 {
                    continue;
                }
                let (u, v) = shape.local_mm(p);
                let t = texture(shape.seed, u, v, scene.texture_contrast);
                // Round-limb shading across the segment, attached to it.
                let across = (shape.distance_mm(p) + radius_mid) / radius_mid;
                let shading = 1.0 - 0.18 * (1.0 - across.clamp(0.0, 1.0)).powi(2);
                let k = t * shading * shape.shade;
                let px = &mut img[y * w + x];
                for c in 0..3 {
                    let value = (colour[c] * k) as f32;
                    px[c] += (value - px[c]) * coverage as f32;
                }
            }
        }
    }
    // Illumination drift (slow, global, with a gentle horizontal gradient) and noise.
    let phase = 2.0 * std::f64::consts::PI * frame as f64 / frames.max(1) as f64;
    let gain = 1.0 + scene.lighting_drift * phase.sin();
    let tilt = 0.5 * scene.lighting_drift * phase.cos();
    let mut rng = splitmix(scene.seed ^ 0xA11CE ^ (frame as u64).wrapping_mul(0x9E37));
    let mut gauss = move || {
        // Box–Muller from two uniform draws.
        rng = splitmix(rng);
        let u1 = ((rng >> 11) as f64 + 1.0) / ((1u64 << 53) as f64 + 1.0);
        rng = splitmix(rng);
        let u2 = (rng >> 11) as f64 / (1u64 << 53) as f64;
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    };
    let mut out = RgbImage::new(scene.width_px, scene.height_px);
    for (i, px) in out.pixels_mut().enumerate() {
        let x = (i % w) as f64 / w as f64 - 0.5;
        let g = gain * (1.0 + tilt * x);
        let src = img[i];
        let mut v = [0u8; 3];
        for c in 0..3 {
            let n = if scene.noise_sigma > 0.0 {
                scene.noise_sigma * gauss()
            } else {
                0.0
            };
            v[c] = (f64::from(src[c]) * g + n).round().clamp(0.0, 255.0) as u8;
        }
        *px = Rgb(v);
    }
    match scene.jpeg_quality {
        Some(q) => jpeg_round_trip(out, q),
        None => out,
    }
}

/// `img` as a camera's JPEG compression at `quality` (1–100) leaves it: encoded and decoded
/// again (unchanged if the encoder fails).
pub(crate) fn jpeg_round_trip(img: RgbImage, quality: u8) -> RgbImage {
    let mut bytes = Vec::new();
    let encoder =
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100));
    if img.write_with_encoder(encoder).is_ok() {
        if let Ok(decoded) = image::load_from_memory(&bytes) {
            return decoded.to_rgb8();
        }
    }
    img
}

/// The operator's patches on the reference frame: two per protocol segment (front and
/// rear, each in one half of the segment's width), or one main patch on a narrow foot
/// segment, aligned with the segment's axis and well inside its silhouette. A patch that
/// `covered` says lies on something in front of the segment (the arm) is slid along the
/// axis to the nearest place clear of it, as an operator would.
fn operator_patches(
    protocol: Protocol,
    landmarks: &BTreeMap<String, ImagePoint>,
    radius_px: &BTreeMap<Segment, f64>,
    direction: WalkingDirection,
    covered: &dyn Fn(ImagePoint) -> bool,
) -> Vec<Patch> {
    let mut out = Vec::new();
    for axis in protocol.axes() {
        let (Some(&a), Some(&b)) = (landmarks.get(axis.from), landmarks.get(axis.to)) else {
            continue;
        };
        let r = radius_px.get(&axis.segment).copied().unwrap_or(10.0);
        let v = a.to(b);
        let len = v.length_px();
        let (ux, uy) = (v.dx / len, v.dy / len);
        // Image normal pointing forward (anterior) for a downward limb axis.
        let forward = if direction == WalkingDirection::LeftToRight {
            1.0
        } else {
            -1.0
        };
        let (mut nx, mut ny) = (-uy, ux);
        if nx * forward < 0.0 {
            nx = -nx;
            ny = -ny;
        }
        let angle_deg = uy.atan2(ux).to_degrees();
        let (along_frac, centre_frac) = match axis.segment {
            Segment::Thigh => (0.34, 0.52),
            Segment::Shank => (0.34, 0.42),
            Segment::Pelvis => (0.45, 0.5),
            _ => (0.5, 0.5),
        };
        let along = (len * along_frac).max(9.0);
        let centre_at = |frac: f64| {
            let centre = ImagePoint::new(a.x + v.dx * frac, a.y + v.dy * frac);
            // The pelvis patch sits above the axis, clear of the thigh's top.
            if axis.segment == Segment::Pelvis {
                let up = if ny < 0.0 { (nx, ny) } else { (-nx, -ny) };
                let up = if nx.abs() > ny.abs() {
                    // Normal of a vertical axis: "up" is image −y.
                    (0.0, -1.0)
                } else {
                    up
                };
                ImagePoint::new(centre.x + up.0 * 0.45 * r, centre.y + up.1 * 0.45 * r)
            } else {
                centre
            }
        };
        let narrow = r < 16.0 || matches!(axis.segment, Segment::Foot | Segment::Pelvis);
        let patch_at = |frac: f64, offset: f64, across: f64, role| {
            let centre = centre_at(frac);
            Patch {
                segment: axis.segment,
                role,
                center: ImagePoint::new(centre.x + nx * offset, centre.y + ny * offset),
                size: [along.round() as u32, across.round().max(7.0) as u32],
                angle_deg,
                extra: Extra::default(),
            }
        };
        let clear = |p: &Patch| {
            let pose = Pose {
                center: p.center,
                angle_deg: p.angle_deg,
            };
            let (hw, hh) = (f64::from(p.size[0]) / 2.0, f64::from(p.size[1]) / 2.0);
            (-2..=2).all(|i| {
                (-2..=2).all(|j| {
                    !covered(pose.point_at(hw * f64::from(i) / 2.0, hh * f64::from(j) / 2.0))
                })
            })
        };
        // The first place clear of it among these fractions of the axis (the pelvis's patch
        // out to its ends, beyond the spines).
        let reach = if axis.segment == Segment::Pelvis {
            -0.1..=1.1
        } else {
            0.2..=0.85
        };
        let first_clear = |fractions: &mut dyn Iterator<Item = f64>, offset, across, role| {
            fractions
                .filter(|f| reach.contains(f))
                .map(|f| patch_at(f, offset, across, role))
                .find(|p| clear(p))
        };
        // The planned place first, then farther and farther along the axis either way.
        let patch = |offset: f64, across: f64, role| {
            let planned = patch_at(centre_frac, offset, across, role);
            if clear(&planned) {
                return planned;
            }
            let mut either_way = (1..=12)
                .flat_map(|k| [f64::from(k), -f64::from(k)])
                .map(|k| centre_frac + 0.05 * k);
            first_clear(&mut either_way, offset, across, role).unwrap_or(planned)
        };
        if axis.segment == Segment::Pelvis {
            let main = patch_at(centre_frac, 0.0, 0.9 * r, PatchRole::Main);
            if clear(&main) {
                out.push(main);
            } else {
                // Something hangs over the pelvis's middle: a patch on either side of it,
                // behind (towards the PSIS) and in front (towards the ASIS), so that one stays
                // seen as the arm swings over the other.
                for (role, sign) in [(PatchRole::Rear, -1.0), (PatchRole::Front, 1.0)] {
                    let mut one_way = (1..=12).map(|k| centre_frac + sign * 0.05 * f64::from(k));
                    out.extend(first_clear(&mut one_way, 0.0, 0.9 * r, role));
                }
            }
        } else if narrow {
            out.push(patch(0.0, 1.3 * r, PatchRole::Main));
        } else {
            out.push(patch(0.45 * r, 0.75 * r, PatchRole::Front));
            out.push(patch(-0.45 * r, 0.75 * r, PatchRole::Rear));
        }
    }
    out
}

/// Renders `gait` under `scene`: every frame, the truth, and the operator's setup.
///
/// The camera is fixed: for the leg protocols its centre follows the hip's mean position and
/// the floor sits near the bottom of the image; for `ankle-foot` it frames the near shank
/// and foot at mid-stance (from the fibula's head to the floor: about 1.1 mm/px in 480
/// rows for an adult). The reference frame is the mid-stance frame (foot flattest, shank most
/// upright) in the middle of the frames where every landmark of the protocol is in view, and
/// the frame range is that stretch.
///
/// # Errors
/// A message when no frame has every landmark in view.
pub fn render_trial(
    gait: &[GaitFrame],
    fps: f64,
    scene: &SceneParams,
) -> Result<SynthTrial, String> {
    if gait.is_empty() {
        return Err("no gait frames".into());
    }
    let bodies: Vec<Body> = gait.iter().map(|g| body(g, scene)).collect();
    let (w, h) = (f64::from(scene.width_px), f64::from(scene.height_px));
    let sign = if scene.direction == WalkingDirection::LeftToRight {
        1.0
    } else {
        -1.0
    };
    let protocol_landmarks = scene.protocol.landmarks();
    let center_mm = if scene.protocol == Protocol::AnkleFoot {
        // The near foot at its flattest, lowest moment in the middle of the clip.
        let mid = bodies.len() / 2;
        let span = bodies.len() / 3;
        let best = (mid.saturating_sub(span)..(mid + span).min(bodies.len()))
            .min_by(|&i, &j| {
                let key = |k: usize| gait[k].near.foot_deg.abs();
                key(i).total_cmp(&key(j))
            })
            .unwrap_or(mid);
        let hf = bodies[best].landmarks["HF"];
        let ca = bodies[best].landmarks["CA"];
        let toe = bodies[best].landmarks["TOE"];
        // From just above the fibula's head to the floor, the foot in the middle.
        [
            0.5 * (hf[0] + 0.5 * (ca[0] + toe[0])),
            0.5 * (hf[1] + 0.04 * h * scene.mm_per_px) - 0.02 * h * scene.mm_per_px,
        ]
    } else {
        let mean_x = gait.iter().map(|g| g.hip_mm[0]).sum::<f64>() / gait.len() as f64;
        // Floor at 94 % of the height.
        let floor_px = 0.94 * h;
        [mean_x, (floor_px - 0.5 * (h - 1.0)) * scene.mm_per_px]
    };
    let camera = Camera {
        center_mm,
        center_px: [0.5 * (w - 1.0), 0.5 * (h - 1.0)],
        mm_per_px: scene.mm_per_px,
        sign,
    };
    let landmarks: Vec<BTreeMap<String, ImagePoint>> = bodies
        .iter()
        .map(|b| {
            b.landmarks
                .iter()
                .filter(|(k, _)| protocol_landmarks.contains(k))
                .map(|(k, &p)| ((*k).to_string(), camera.px_from_mm(p)))
                .collect()
        })
        .collect();
    let margin = 12.0;
    let in_view: Vec<bool> = landmarks
        .iter()
        .map(|l| {
            l.values().all(|p| {
                p.x >= margin && p.x <= w - 1.0 - margin && p.y >= margin && p.y <= h - 1.0 - margin
            })
        })
        .collect();
    let mut best = (0usize, 0usize);
    let mut start = None;
    for (f, &ok) in in_view.iter().chain(std::iter::once(&false)).enumerate() {
        match (ok, start) {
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
    if best.1 <= best.0 {
        return Err("no frame has every landmark of the protocol in view".into());
    }
    let frame_range = (best.0, best.1 - 1);
    let n = best.1 - best.0;
    let lo = best.0 + n / 5;
    let hi = (best.1 - n / 5).max(lo + 1);
    let reference_frame = (lo..hi)
        .min_by(|&i, &j| {
            let key = |k: usize| {
                gait[k].near.foot_deg.abs() + 0.5 * (gait[k].near.shank_deg + 90.0).abs()
            };
            key(i).total_cmp(&key(j))
        })
        .unwrap_or(lo);
    let truth_deg: Vec<Vec<f64>> = landmarks
        .iter()
        .map(|l| {
            let t = thetas_from_landmarks(scene.protocol, scene.direction, |n| l.get(n).copied());
            scene
                .protocol
                .angles()
                .iter()
                .map(|&a| t.angle_deg(a).unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let radius_px: BTreeMap<Segment, f64> = bodies[reference_frame]
        .radius_mm
        .iter()
        .map(|(&s, &r)| (s, r / scene.mm_per_px))
        .collect();
    // The arm, where it hangs in front of the segments in the reference frame, with a margin
    // of 3 px.
    let arm = bodies[reference_frame]
        .shapes
        .iter()
        .find(|s| s.cloth == Cloth::Skin)
        .copied();
    let covered = |p: ImagePoint| {
        arm.is_some_and(|c| c.distance_mm(camera.mm_from_px(p.x, p.y)) < 3.0 * scene.mm_per_px)
    };
    let patches = operator_patches(
        scene.protocol,
        &landmarks[reference_frame],
        &radius_px,
        scene.direction,
        &covered,
    );
    let backdrop = background(scene, &camera);
    let total = bodies.len();
    let frames: Vec<Arc<RgbImage>> = bodies
        .par_iter()
        .enumerate()
        .map(|(k, b)| Arc::new(rasterise(scene, &camera, &backdrop, b, k, total)))
        .collect();
    Ok(SynthTrial {
        frames,
        fps,
        scene: scene.clone(),
        reference_frame,
        frame_range,
        landmarks,
        truth_deg,
        patches,
    })
}

#[cfg(test)]
mod tests;
