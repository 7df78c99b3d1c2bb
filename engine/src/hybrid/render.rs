//! Synthetic side-view walkers for the hybrid protocol, with known segment angles.
//!
//! A figure of dark skin-coloured limbs (thigh and shank capsules, a polygonal foot, a torso
//! and optionally the near arm) wears white high-cut underwear and white ankle socks, on a
//! plain or cluttered background. The near leg's pelvis, thigh, shank and foot orientations
//! are known exactly: [`truth_thetas`]. [`gait_leg_pose`] gives gait-like hip, knee and ankle
//! curves over a cycle; [`render_walk`] renders a whole sequence as a [`MemorySource`].
//!
//! Garment geometry follows the thesis's measurements: the underwear's lower edge passes
//! through the hip joint (the "high cut"), so M1 is the thigh length; the sock's cuff is
//! perpendicular to the shank at M2 below the knee.

use std::sync::Arc;

use image::{Rgb, RgbImage};

use crate::geometry::{ImagePoint, ImageVector, WalkingDirection};
use crate::kinematics::SegmentThetas;

/// The default skin: a medium-dark tone.
pub const DEFAULT_SKIN_RGB: [u8; 3] = [122, 82, 60];

/// The far leg's skin with the default: [96, 64, 48], about 0.79 of it.
const DEFAULT_FAR_SKIN_RGB: [u8; 3] = [96, 64, 48];

/// The far leg's skin, in the near one's shade: the default's own, or `skin` at 96/122.
fn far_skin(skin: [u8; 3]) -> [u8; 3] {
    if skin == DEFAULT_SKIN_RGB {
        return DEFAULT_FAR_SKIN_RGB;
    }
    skin.map(|c| (f64::from(c) * 96.0 / 122.0).round() as u8)
}
const WHITE: [u8; 3] = [240, 240, 238];
const FAR_WHITE: [u8; 3] = [208, 208, 204];

/// Sizes of the figure, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FigureDims {
    /// Hip joint to knee joint (= M1).
    pub thigh_px: f64,
    /// Knee joint to ankle joint.
    pub shank_px: f64,
    /// Knee joint to the sock's cuff along the shank (= M2).
    pub sock_cuff_from_knee_px: f64,
    /// Thigh half-width.
    pub thigh_radius_px: f64,
    /// Shank half-width.
    pub shank_radius_px: f64,
    /// Ankle joint above the sole.
    pub ankle_height_px: f64,
    /// Sole behind the ankle joint.
    pub heel_px: f64,
    /// Sole ahead of the ankle joint.
    pub toe_px: f64,
    /// Antero-posterior depth of the pelvis (underwear band length).
    pub pelvis_depth_px: f64,
    /// Height of the underwear band.
    pub underwear_height_px: f64,
    /// Torso height above the underwear.
    pub torso_height_px: f64,
    /// Shoulder to fingertips.
    pub arm_length_px: f64,
    /// Arm half-width.
    pub arm_radius_px: f64,
}

impl Default for FigureDims {
    /// A child of about 1.3 m seen at 3.5 mm per pixel.
    fn default() -> Self {
        Self {
            thigh_px: 100.0,
            shank_px: 92.0,
            sock_cuff_from_knee_px: 76.0,
            thigh_radius_px: 12.0,
            shank_radius_px: 9.0,
            ankle_height_px: 12.0,
            heel_px: 14.0,
            toe_px: 42.0,
            pelvis_depth_px: 66.0,
            underwear_height_px: 28.0,
            torso_height_px: 90.0,
            arm_length_px: 120.0,
            arm_radius_px: 7.0,
        }
    }
}

impl FigureDims {
    /// Every size multiplied by `factor` (e.g. 4/3 for a 640 × 480 frame).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            thigh_px: self.thigh_px * factor,
            shank_px: self.shank_px * factor,
            sock_cuff_from_knee_px: self.sock_cuff_from_knee_px * factor,
            thigh_radius_px: self.thigh_radius_px * factor,
            shank_radius_px: self.shank_radius_px * factor,
            ankle_height_px: self.ankle_height_px * factor,
            heel_px: self.heel_px * factor,
            toe_px: self.toe_px * factor,
            pelvis_depth_px: self.pelvis_depth_px * factor,
            underwear_height_px: self.underwear_height_px * factor,
            torso_height_px: self.torso_height_px * factor,
            arm_length_px: self.arm_length_px * factor,
            arm_radius_px: self.arm_radius_px * factor,
        }
    }
}

/// Joint angles of one leg, degrees, as the spec defines them (flexion positive).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LegPose {
    /// Hip flexion.
    pub hip_flexion_deg: f64,
    /// Knee flexion.
    pub knee_flexion_deg: f64,
    /// Ankle dorsiflexion.
    pub ankle_dorsiflexion_deg: f64,
}

/// The whole figure's pose in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FigurePose {
    /// theta of the underwear's upper edge (the pelvis axis), degrees, walking frame.
    pub pelvis_theta_deg: f64,
    /// The leg in focus (near the camera).
    pub near: LegPose,
    /// The contralateral leg.
    pub far: LegPose,
    /// The near arm's angle from hanging straight down, forward positive, degrees.
    pub arm_swing_deg: f64,
    /// Image column of the hip joint, pixels.
    pub hip_x_px: f64,
}

/// What goes into a scene besides the figure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scene {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Direction of progression.
    pub direction: WalkingDirection,
    /// Random rectangles of many colours behind the figure instead of a plain wall.
    pub cluttered: bool,
    /// Standard deviation of the per-channel noise added to each frame, grey levels.
    pub noise_sigma: f64,
    /// Draw the contralateral leg (it overlaps the near one around mid-stance and swing).
    pub far_leg: bool,
    /// Draw the near arm over the underwear.
    pub arm: bool,
    /// Row of the ground line, pixels.
    pub ground_y_px: f64,
    /// A [1 2 1] / 4 blur across rows and columns, as a slightly soft lens gives.
    pub blur: bool,
    /// JPEG-like quantisation: per 8 × 8 block and channel, the block mean rounded to steps
    /// of 8 and the pixels' deviations from it to this step, grey levels (0: none).
    pub block_quantisation_step: u8,
    /// Lighting drift: the whole picture's gain goes through `1 ± lighting_drift` over the
    /// sequence, with a left-to-right gradient of half that (0: constant light).
    pub lighting_drift: f64,
    /// Seed of the clutter and the noise.
    pub seed: u64,
    /// The near side's skin colour, RGB; the far leg's is in its shade ([`far_skin`]).
    pub skin_rgb: [u8; 3],
}

impl Default for Scene {
    /// 480 × 360, left to right, plain background, no noise, both legs, no arm.
    fn default() -> Self {
        Self {
            width: 480,
            height: 360,
            direction: WalkingDirection::LeftToRight,
            cluttered: false,
            noise_sigma: 0.0,
            far_leg: true,
            arm: false,
            ground_y_px: 345.0,
            blur: false,
            block_quantisation_step: 0,
            lighting_drift: 0.0,
            seed: 1,
            skin_rgb: DEFAULT_SKIN_RGB,
        }
    }
}

impl Scene {
    /// A scene as a real clinic gives it: both legs, the arm over the underwear, a
    /// cluttered wall, sensor noise (σ 4), a soft lens, JPEG-like blocks and drifting light.
    pub fn realistic(direction: WalkingDirection) -> Self {
        Self {
            direction,
            cluttered: true,
            noise_sigma: 4.0,
            far_leg: true,
            arm: true,
            blur: true,
            block_quantisation_step: 6,
            lighting_drift: 0.06,
            ..Self::default()
        }
    }
}

/// A small deterministic random generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Approximately normal, unit variance (sum of four uniforms).
    fn next_normal(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.next_f64()).sum();
        (s - 2.0) * 3f64.sqrt()
    }
}

/// Gait-like joint angles at `phase` of the cycle (0 = heel strike, 1 = next heel strike).
///
/// Hip about 30° at heel strike, −9° at 40 %, 33° at 90 %; knee 5° with a 18° loading bump
/// and a 60° swing peak; ankle with plantarflexion after heel strike and at push-off.
/// `crouch` adds the flexed posture of crouch gait (hip +15°, knee +25°, ankle +10°).
pub fn gait_leg_pose(phase: f64, crouch: bool) -> LegPose {
    let tau = std::f64::consts::TAU;
    let bump = |centre: f64, width: f64| {
        let d = (phase - centre + 0.5).rem_euclid(1.0) - 0.5;
        (-(d / width).powi(2)).exp()
    };
    let c = if crouch { 1.0 } else { 0.0 };
    LegPose {
        hip_flexion_deg: 12.0 + 21.0 * (tau * (phase - 0.9)).cos() + 15.0 * c,
        knee_flexion_deg: 5.0 + 13.0 * bump(0.15, 0.07) + 55.0 * bump(0.72, 0.11) + 25.0 * c,
        ankle_dorsiflexion_deg: -5.0 * bump(0.05, 0.05) + 10.0 * bump(0.42, 0.12)
            - 18.0 * bump(0.62, 0.06)
            + 10.0 * c,
    }
}

/// The near leg's segment orientations (what the hybrid protocol should measure).
///
/// `theta(thigh) = hip − 90 + theta(pelvis)`, `theta(shank) = theta(thigh) − knee`,
/// `theta(foot) = ankle + theta(shank) + 90`: the spec's formulas inverted.
pub fn truth_thetas(pose: &FigurePose) -> SegmentThetas {
    let (t, s, f) = leg_thetas(pose.pelvis_theta_deg, &pose.near);
    SegmentThetas {
        pelvis_deg: Some(pose.pelvis_theta_deg),
        thigh_deg: Some(t),
        shank_deg: Some(s),
        foot_deg: Some(f),
        forefoot_deg: None,
    }
}

fn leg_thetas(pelvis: f64, leg: &LegPose) -> (f64, f64, f64) {
    let thigh = leg.hip_flexion_deg - 90.0 + pelvis;
    let shank = thigh - leg.knee_flexion_deg;
    let foot = leg.ankle_dorsiflexion_deg + shank + 90.0;
    (thigh, shank, foot)
}

/// The empty scene: a plain wall, or clutter of random coloured rectangles (none close to
/// the skin's colour, as a working segmentation needs).
pub fn render_background(scene: &Scene) -> RgbImage {
    let mut img = RgbImage::from_fn(scene.width, scene.height, |_, y| {
        let g = (60.0 + 40.0 * f64::from(y) / f64::from(scene.height.max(1))) as u8;
        Rgb([g / 2 + 20, g + 30, g + 10])
    });
    if scene.cluttered {
        let mut rng = Rng::new(scene.seed ^ 0xC1u64);
        let mut placed = 0;
        while placed < 40 {
            let colour = [
                (rng.next_f64() * 255.0) as u8,
                (rng.next_f64() * 255.0) as u8,
                (rng.next_f64() * 255.0) as u8,
            ];
            let near_skin = [scene.skin_rgb, far_skin(scene.skin_rgb)]
                .iter()
                .any(|s| s.iter().zip(&colour).all(|(a, b)| a.abs_diff(*b) < 70));
            if near_skin {
                continue;
            }
            let w = 10.0 + rng.next_f64() * 90.0;
            let h = 10.0 + rng.next_f64() * 90.0;
            let x0 = rng.next_f64() * f64::from(scene.width) - w / 2.0;
            let y0 = rng.next_f64() * f64::from(scene.height) - h / 2.0;
            for y in y0.max(0.0) as u32..((y0 + h) as u32).min(scene.height) {
                for x in x0.max(0.0) as u32..((x0 + w) as u32).min(scene.width) {
                    img.put_pixel(x, y, Rgb(colour));
                }
            }
            placed += 1;
        }
    }
    img
}

/// Image vector of unit length at walking-frame angle `theta_deg`.
fn unit(theta_deg: f64, direction: WalkingDirection) -> ImageVector {
    let (s, c) = theta_deg.to_radians().sin_cos();
    let dx = match direction {
        WalkingDirection::LeftToRight => c,
        WalkingDirection::RightToLeft => -c,
    };
    ImageVector { dx, dy: -s }
}

fn at(p: ImagePoint, v: ImageVector, k: f64) -> ImagePoint {
    ImagePoint::new(p.x + k * v.dx, p.y + k * v.dy)
}

/// The drawn parts of one leg, image pixels.
struct LegShape {
    hip: ImagePoint,
    knee: ImagePoint,
    ankle: ImagePoint,
    cuff: ImagePoint,
    shank_dir: ImageVector,
    foot: [ImagePoint; 5],
}

fn leg_shape(
    hip: ImagePoint,
    pelvis: f64,
    leg: &LegPose,
    dims: &FigureDims,
    dir: WalkingDirection,
) -> LegShape {
    let (t, s, f) = leg_thetas(pelvis, leg);
    let knee = at(hip, unit(t, dir), dims.thigh_px);
    let shank_dir = unit(s, dir);
    let ankle = at(knee, shank_dir, dims.shank_px);
    let cuff = at(knee, shank_dir, dims.sock_cuff_from_knee_px);
    let (u, n) = (unit(f, dir), unit(f + 90.0, dir));
    let foot_at = |along: f64, up: f64| at(at(ankle, u, along), n, up);
    let h = dims.ankle_height_px;
    let foot = [
        foot_at(-dims.heel_px, -h),
        foot_at(dims.toe_px, -h),
        foot_at(dims.toe_px, -h + 0.75 * h),
        foot_at(0.35 * dims.toe_px, 0.2 * h),
        foot_at(-dims.heel_px, 0.2 * h),
    ];
    LegShape {
        hip,
        knee,
        ankle,
        cuff,
        shank_dir,
        foot,
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(colour));
    }
}

fn fill_capsule(img: &mut RgbImage, a: ImagePoint, b: ImagePoint, r: f64, colour: [u8; 3]) {
    let (x0, x1) = ((a.x.min(b.x) - r).floor(), (a.x.max(b.x) + r).ceil());
    let (y0, y1) = ((a.y.min(b.y) - r).floor(), (a.y.max(b.y) + r).ceil());
    let ab = a.to(b);
    let len2 = ab.dx * ab.dx + ab.dy * ab.dy;
    for y in y0 as i64..=y1 as i64 {
        for x in x0 as i64..=x1 as i64 {
            let ap = a.to(ImagePoint::new(x as f64, y as f64));
            let t = if len2 > 0.0 {
                ((ap.dx * ab.dx + ap.dy * ab.dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (ap.dx - t * ab.dx).hypot(ap.dy - t * ab.dy);
            if d <= r {
                put(img, x, y, colour);
            }
        }
    }
}

/// Fills a convex polygon given in either winding.
fn fill_polygon(img: &mut RgbImage, pts: &[ImagePoint], colour: [u8; 3]) {
    let x0 = pts
        .iter()
        .map(|p| p.x)
        .fold(f64::INFINITY, f64::min)
        .floor() as i64;
    let x1 = pts
        .iter()
        .map(|p| p.x)
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i64;
    let y0 = pts
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min)
        .floor() as i64;
    let y1 = pts
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i64;
    let n = pts.len();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (mut pos, mut neg) = (false, false);
            for i in 0..n {
                let (a, b) = (pts[i], pts[(i + 1) % n]);
                let c = (b.x - a.x) * (y as f64 - a.y) - (b.y - a.y) * (x as f64 - a.x);
                pos |= c > 0.0;
                neg |= c < 0.0;
            }
            if !(pos && neg) {
                put(img, x, y, colour);
            }
        }
    }
}

fn quad(
    a: ImagePoint,
    u: ImageVector,
    n: ImageVector,
    u_range: [f64; 2],
    n_range: [f64; 2],
) -> [ImagePoint; 4] {
    [
        at(at(a, u, u_range[0]), n, n_range[0]),
        at(at(a, u, u_range[1]), n, n_range[0]),
        at(at(a, u, u_range[1]), n, n_range[1]),
        at(at(a, u, u_range[0]), n, n_range[1]),
    ]
}

fn draw_leg(img: &mut RgbImage, leg: &LegShape, dims: &FigureDims, skin: [u8; 3], sock: [u8; 3]) {
    fill_capsule(img, leg.hip, leg.knee, dims.thigh_radius_px, skin);
    fill_capsule(img, leg.knee, leg.ankle, dims.shank_radius_px, skin);
    let across = ImageVector {
        dx: -leg.shank_dir.dy,
        dy: leg.shank_dir.dx,
    };
    let r = dims.shank_radius_px;
    let length = leg.cuff.to(leg.ankle).length_px();
    fill_polygon(
        img,
        &quad(
            leg.cuff,
            leg.shank_dir,
            across,
            [0.0, length],
            [-r - 0.5, r + 0.5],
        ),
        sock,
    );
    fill_capsule(img, leg.ankle, leg.ankle, r + 0.5, sock);
    fill_polygon(img, &leg.foot, sock);
}

/// Renders the figure in `pose` over `background` (from [`render_background`]), adding the
/// scene's noise. The figure is lowered or raised so that its lowest foot point touches the
/// ground line.
pub fn render_frame(
    scene: &Scene,
    dims: &FigureDims,
    pose: &FigurePose,
    background: &RgbImage,
    frame_index: u64,
) -> RgbImage {
    let dir = scene.direction;
    let p = pose.pelvis_theta_deg;
    let place = |hip_y: f64| {
        let hip = ImagePoint::new(pose.hip_x_px, hip_y);
        (
            leg_shape(hip, p, &pose.near, dims, dir),
            leg_shape(hip, p, &pose.far, dims, dir),
        )
    };
    let (near0, far0) = place(0.0);
    let mut lowest = near0
        .foot
        .iter()
        .map(|q| q.y)
        .fold(f64::NEG_INFINITY, f64::max);
    if scene.far_leg {
        lowest = far0.foot.iter().map(|q| q.y).fold(lowest, f64::max);
    }
    let hip_y = scene.ground_y_px - lowest;
    let (near, far) = place(hip_y);
    let hip = near.hip;
    let mut img = background.clone();
    if scene.far_leg {
        draw_leg(&mut img, &far, dims, far_skin(scene.skin_rgb), FAR_WHITE);
    }
    let (u, n) = (unit(p, dir), unit(p + 90.0, dir));
    let d = dims.pelvis_depth_px;
    // Torso: upright, over the band's middle.
    let band_top = at(at(hip, n, dims.underwear_height_px), u, 0.05 * d);
    let up = ImageVector { dx: 0.0, dy: -1.0 };
    let side = ImageVector { dx: 1.0, dy: 0.0 };
    let torso = quad(
        band_top,
        side,
        up,
        [-0.4 * d, 0.4 * d],
        [-6.0, dims.torso_height_px],
    );
    fill_polygon(&mut img, &torso, scene.skin_rgb);
    draw_leg(&mut img, &near, dims, scene.skin_rgb, WHITE);
    let band = quad(
        hip,
        u,
        n,
        [-0.45 * d, 0.55 * d],
        [0.0, dims.underwear_height_px],
    );
    fill_polygon(&mut img, &band, WHITE);
    if scene.arm {
        let shoulder = at(band_top, up, dims.torso_height_px - 12.0);
        let hand = at(
            shoulder,
            unit(-90.0 + pose.arm_swing_deg, dir),
            dims.arm_length_px,
        );
        fill_capsule(&mut img, shoulder, hand, dims.arm_radius_px, scene.skin_rgb);
    }
    camera_effects(scene, &mut img, frame_index);
    img
}

/// What the camera does to the scene: lighting drift, lens blur, sensor noise, JPEG-like
/// block quantisation, in that order.
fn camera_effects(scene: &Scene, img: &mut RgbImage, frame_index: u64) {
    if scene.lighting_drift != 0.0 {
        let t = std::f64::consts::TAU * frame_index as f64 / 50.0;
        let gain = 1.0 + scene.lighting_drift * t.sin();
        let w = f64::from(img.width().max(1));
        for (x, _, p) in img.enumerate_pixels_mut() {
            let g = gain * (1.0 + 0.5 * scene.lighting_drift * (f64::from(x) / w - 0.5));
            for c in p.0.iter_mut() {
                *c = (f64::from(*c) * g).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    if scene.blur {
        blur_121(img);
    }
    if scene.noise_sigma > 0.0 {
        let mut rng = Rng::new(scene.seed.wrapping_add(frame_index.wrapping_mul(7919)));
        for v in img.iter_mut() {
            let noisy = f64::from(*v) + scene.noise_sigma * rng.next_normal();
            *v = noisy.round().clamp(0.0, 255.0) as u8;
        }
    }
    if scene.block_quantisation_step > 0 {
        quantise_blocks(img, f64::from(scene.block_quantisation_step));
    }
}

/// Separable [1 2 1] / 4 blur, edges replicated.
fn blur_121(img: &mut RgbImage) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return;
    }
    let src = img.as_raw().clone();
    let mut tmp = vec![0u8; src.len()];
    let idx = |x: usize, y: usize, c: usize| (y * w + x) * 3 + c;
    for y in 0..h {
        for x in 0..w {
            let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
            for c in 0..3 {
                let v = u32::from(src[idx(xl, y, c)])
                    + 2 * u32::from(src[idx(x, y, c)])
                    + u32::from(src[idx(xr, y, c)]);
                tmp[idx(x, y, c)] = ((v + 2) / 4) as u8;
            }
        }
    }
    let out: &mut [u8] = img;
    for y in 0..h {
        let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            for c in 0..3 {
                let v = u32::from(tmp[idx(x, yu, c)])
                    + 2 * u32::from(tmp[idx(x, y, c)])
                    + u32::from(tmp[idx(x, yd, c)]);
                out[idx(x, y, c)] = ((v + 2) / 4) as u8;
            }
        }
    }
}

/// Per 8 × 8 block and channel: the mean rounded to a step of 8, each pixel's deviation from
/// the true mean rounded to `step`: the blocking and banding of a strongly compressed video.
fn quantise_blocks(img: &mut RgbImage, step: f64) {
    let (w, h) = (img.width(), img.height());
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            let (x1, y1) = ((bx + 8).min(w), (by + 8).min(h));
            for c in 0..3 {
                let mut sum = 0.0;
                for y in by..y1 {
                    for x in bx..x1 {
                        sum += f64::from(img.get_pixel(x, y).0[c]);
                    }
                }
                let mean = sum / f64::from((x1 - bx) * (y1 - by));
                let dc = (mean / 8.0).round() * 8.0;
                for y in by..y1 {
                    for x in bx..x1 {
                        let p = img.get_pixel_mut(x, y);
                        let dev = ((f64::from(p.0[c]) - mean) / step).round() * step;
                        p.0[c] = (dc + dev).round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
}

/// One gait cycle's sagittal hip, knee and ankle curves, heel strike to heel strike, evenly
/// sampled (the last sample is just before the next heel strike), degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct GaitCurves {
    /// Hip flexion.
    pub hip_flexion_deg: Vec<f64>,
    /// Knee flexion.
    pub knee_flexion_deg: Vec<f64>,
    /// Ankle dorsiflexion.
    pub ankle_dorsiflexion_deg: Vec<f64>,
}

impl GaitCurves {
    /// The mean curves of Schwartz et al. 2008's typically developing children at free
    /// speed (the embedded normative data), 0 … 98 % of the cycle.
    ///
    /// # Errors
    /// When the embedded normative data do not parse (a build defect).
    pub fn schwartz_free() -> Result<Self, crate::report::ReportError> {
        use crate::kinematics::Angle;
        let norm = crate::report::normative::Normative::schwartz_2008()?;
        let class = norm
            .class(crate::report::normative::SpeedClass::Free)
            .ok_or_else(|| crate::report::ReportError::Normative {
                reason: "no free-speed class".into(),
            })?;
        let curve = |angle: Angle| -> Vec<f64> {
            class.curves.get(&angle).map_or_else(Vec::new, |c| {
                // Drop the 100 % row: the cycle is periodic.
                let n = c.mean_deg.len().saturating_sub(1);
                c.mean_deg[..n].to_vec()
            })
        };
        Ok(Self {
            hip_flexion_deg: curve(Angle::HipFlexion),
            knee_flexion_deg: curve(Angle::KneeFlexion),
            ankle_dorsiflexion_deg: curve(Angle::AnkleDorsiflexion),
        })
    }

    /// The pose at `phase` (0 … 1, wrapped) by linear interpolation, periodic; `crouch` adds
    /// the flexed posture of crouch gait (hip +15°, knee +25°, ankle +10°).
    pub fn pose_at(&self, phase: f64, crouch: bool) -> LegPose {
        let sample = |v: &[f64]| -> f64 {
            if v.is_empty() {
                return 0.0;
            }
            let n = v.len();
            let x = phase.rem_euclid(1.0) * n as f64;
            let i = (x.floor() as usize).min(n - 1);
            let t = x - i as f64;
            v[i] * (1.0 - t) + v[(i + 1) % n] * t
        };
        let c = if crouch { 1.0 } else { 0.0 };
        LegPose {
            hip_flexion_deg: sample(&self.hip_flexion_deg) + 15.0 * c,
            knee_flexion_deg: sample(&self.knee_flexion_deg) + 25.0 * c,
            ankle_dorsiflexion_deg: sample(&self.ankle_dorsiflexion_deg) + 10.0 * c,
        }
    }
}

/// A walking sequence: poses for `frames` frames at `frames_per_cycle`, the far leg half a
/// cycle out of phase, the arm swinging against the near leg, the hip moving across the
/// middle half of the frame. Joint angles from [`gait_leg_pose`].
pub fn walk_poses(
    scene: &Scene,
    frames: usize,
    frames_per_cycle: f64,
    crouch: bool,
) -> Vec<FigurePose> {
    walk_poses_with(scene, frames, frames_per_cycle, crouch, &|phase, crouch| {
        gait_leg_pose(phase, crouch)
    })
}

/// [`walk_poses`] with the joint angles of `curves` (e.g. real ones, [`GaitCurves`]).
pub fn walk_poses_from_curves(
    scene: &Scene,
    frames: usize,
    frames_per_cycle: f64,
    crouch: bool,
    curves: &GaitCurves,
) -> Vec<FigurePose> {
    walk_poses_with(scene, frames, frames_per_cycle, crouch, &|phase, crouch| {
        curves.pose_at(phase, crouch)
    })
}

fn walk_poses_with(
    scene: &Scene,
    frames: usize,
    frames_per_cycle: f64,
    crouch: bool,
    leg: &dyn Fn(f64, bool) -> LegPose,
) -> Vec<FigurePose> {
    let w = f64::from(scene.width);
    let mean_hip = (0..40)
        .map(|k| leg(f64::from(k) / 40.0, crouch).hip_flexion_deg)
        .sum::<f64>()
        / 40.0;
    (0..frames)
        .map(|i| {
            let phase = i as f64 / frames_per_cycle;
            let near = leg(phase.rem_euclid(1.0), crouch);
            let far = leg((phase + 0.5).rem_euclid(1.0), crouch);
            let progress = if frames > 1 {
                i as f64 / (frames - 1) as f64
            } else {
                0.0
            };
            let forward_px = 0.3 * w + 0.35 * w * progress;
            let hip_x_px = match scene.direction {
                WalkingDirection::LeftToRight => forward_px,
                WalkingDirection::RightToLeft => w - forward_px,
            };
            FigurePose {
                pelvis_theta_deg: 4.0 + 2.0 * (2.0 * std::f64::consts::TAU * phase).sin(),
                arm_swing_deg: -0.9 * (near.hip_flexion_deg - mean_hip),
                near,
                far,
                hip_x_px,
            }
        })
        .collect()
}

pub use crate::video::MemorySource;

/// A rendered walk: the frames as a source, the empty scene, the poses.
pub struct RenderedWalk {
    /// The frames.
    pub source: MemorySource,
    /// The empty scene (for background subtraction).
    pub background: Arc<RgbImage>,
    /// The pose of every frame.
    pub poses: Vec<FigurePose>,
}

/// Renders `frames` frames of a walk ([`walk_poses`]) at 60 frames/s.
pub fn render_walk(
    scene: &Scene,
    dims: &FigureDims,
    frames: usize,
    frames_per_cycle: f64,
    crouch: bool,
) -> RenderedWalk {
    render_poses(
        scene,
        dims,
        walk_poses(scene, frames, frames_per_cycle, crouch),
    )
}

/// Renders one frame per pose at 60 frames/s.
///
/// The empty scene returned is what a background model learns: the wall seen through the
/// same lens (blurred and block-quantised like the frames), without their noise and drift.
pub fn render_poses(scene: &Scene, dims: &FigureDims, poses: Vec<FigurePose>) -> RenderedWalk {
    let background = render_background(scene);
    let images = poses
        .iter()
        .enumerate()
        .map(|(i, pose)| render_frame(scene, dims, pose, &background, i as u64))
        .collect();
    let mut seen = background;
    camera_effects(
        &Scene {
            noise_sigma: 0.0,
            lighting_drift: 0.0,
            ..*scene
        },
        &mut seen,
        0,
    );
    RenderedWalk {
        source: MemorySource::new(images, 60.0),
        background: Arc::new(seen),
        poses,
    }
}
