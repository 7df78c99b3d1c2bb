//! Finding one patch in one frame: translation search, rotation search, refinement.
//!
//! A patch pose is a centre and an angle. The patch's pixels at a pose are the frame sampled
//! bilinearly on the patch's grid rotated by the angle about the centre ([`sample_patch`]),
//! so a template is always compared with an upright, same-size image and no masked
//! correlation is needed for the corners of a rotated rectangle.
//!
//! [`search_patch`] works coarse to fine:
//! 1. translation search: the frame is sampled on a window `radius_px` larger than the patch
//!    on every side, at the predicted angle, and [`ncc_map`] scores every whole-pixel shift;
//! 2. rotation search: every `rotation_step_deg` over `±rotation_range_deg` around the
//!    predicted angle, a small translation search (`±rotation_radius_px`) at the best position;
//! 3. refinement below a pixel and a degree: quadratic fits of the score around the current
//!    pose (a parabola in angle, a 2-D quadratic over a 3x3 grid in position), with steps
//!    halved every iteration and a move kept only when it raises the score.

use crate::geometry::ImagePoint;

use super::ncc::{ncc_map, IntegralImages, NccScratch, NumeratorMethod, Template};
use super::{FloatImage, TrackError};

/// A patch's pose in image pixels.
///
/// `angle_deg` turns the patch's `x` axis towards image `+y` (clockwise on screen, since `y`
/// points down): a patch pixel at offset `(dx, dy)` from the centre lies at
/// `center + R(angle) (dx, dy)` with `R = [[cos, -sin], [sin, cos]]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Centre of the patch, image pixels.
    pub center: ImagePoint,
    /// Orientation of the patch, degrees (see the type's doc for the sense).
    pub angle_deg: f64,
}

impl Pose {
    /// The image point at offset `(dx, dy)` pixels in the patch's own axes.
    pub fn point_at(&self, dx: f64, dy: f64) -> ImagePoint {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        ImagePoint::new(
            self.center.x + c * dx - s * dy,
            self.center.y + s * dx + c * dy,
        )
    }
}

/// Settings of [`search_patch`].
#[derive(Clone, Debug, PartialEq)]
pub struct SearchParams {
    /// Translation search: whole-pixel shifts up to this far from the prediction, pixels.
    pub radius_px: u32,
    /// Rotation search: angles up to this far either side of the predicted angle, degrees.
    pub rotation_range_deg: f64,
    /// Rotation search: step between the angles tried, degrees.
    pub rotation_step_deg: f64,
    /// Rotation search: translation slack at each angle, pixels.
    pub rotation_radius_px: u32,
    /// Refinement iterations (Gauss–Newton steps, or quadratic fits with halving steps); 0
    /// gives whole-pixel, whole-step results.
    pub refine_iterations: u32,
    /// How the pose is refined below a pixel and a step of angle.
    pub refinement: Refinement,
    /// How the correlation numerator is computed.
    pub method: NumeratorMethod,
}

impl Default for SearchParams {
    /// 16 px translation search; rotation ±10° (the thesis's range) in 2° steps with ±2 px
    /// slack (the refinement resolves the rest: 2° steps measured as accurate as 1° on the
    /// tests, at half the cost); 4 refinement iterations (steps from 1/2 px and 1° down to
    /// 1/16 px and 1/8°);
    /// numerator by
    /// [`NumeratorMethod::Auto`].
    fn default() -> Self {
        Self {
            radius_px: 16,
            rotation_range_deg: 10.0,
            rotation_step_deg: 2.0,
            rotation_radius_px: 0,
            refine_iterations: 8,
            refinement: Refinement::GaussNewton,
            method: NumeratorMethod::Auto,
        }
    }
}

/// The sub-pixel, sub-degree refinement of [`search_patch`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refinement {
    /// Gauss–Newton on the normalised patch ([`lk_refine`]): fast and precise.
    GaussNewton,
    /// Quadratic fits of the score on 3×3×3 grids of halving steps ([`refine_pose`]).
    QuadraticFit,
}

/// The best pose found and its correlation coefficient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Where the patch is.
    pub pose: Pose,
    /// Correlation coefficient at that pose, in [-1, 1]; 0 on a flat image.
    pub score: f64,
}

/// Reusable buffers of [`search_patch`] (one per thread).
#[derive(Debug, Default)]
pub struct SearchScratch {
    window: FloatImage,
    integral: IntegralImages,
    map: FloatImage,
    ncc: NccScratch,
    patch: FloatImage,
}

/// Bilinear sample of `image` at `(x, y)`, clamping to the border.
pub fn bilinear(image: &FloatImage, x: f64, y: f64) -> f32 {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let xc = x.clamp(0.0, (w - 1) as f64);
    let yc = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (xc.floor() as usize, yc.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((xc - x0 as f64) as f32, (yc - y0 as f64) as f32);
    let p = image.as_raw();
    let top = p[y0 * w + x0] * (1.0 - fx) + p[y0 * w + x1] * fx;
    let bottom = p[y1 * w + x0] * (1.0 - fx) + p[y1 * w + x1] * fx;
    top * (1.0 - fy) + bottom * fy
}

/// One in the 32.32 fixed point of [`sample_patch`]'s inner loop.
const FIXED_ONE: f64 = 4_294_967_296.0;
/// The value of the fraction's least bit.
const FIXED_FRACTION: f32 = 1.0 / 4_294_967_296.0;

/// Samples `image` on a `width x height` grid centred on `pose.center`, rotated by
/// `pose.angle_deg` ([`Pose`]), bilinearly, into `dst` (reallocated only if its size differs).
/// Grid pixel `(a, b)` is at offset `(a - (width - 1) / 2, b - (height - 1) / 2)`.
///
/// # Panics
/// When `image` is empty.
pub fn sample_patch(image: &FloatImage, pose: Pose, width: u32, height: u32, dst: &mut FloatImage) {
    assert!(image.width() > 0 && image.height() > 0, "empty image");
    if dst.dimensions() != (width, height) {
        *dst = FloatImage::new(width, height);
    }
    let (s, c) = pose.angle_deg.to_radians().sin_cos();
    let (hx, hy) = (
        (f64::from(width) - 1.0) / 2.0,
        (f64::from(height) - 1.0) / 2.0,
    );
    let w = width as usize;
    // When every sample point lies strictly inside, the clamps can go.
    let (iw, ih) = (image.width() as usize, image.height() as usize);
    let corners = [(-hx, -hy), (hx, -hy), (-hx, hy), (hx, hy)];
    let inside = corners.iter().all(|&(dx, dy)| {
        let x = pose.center.x + c * dx - s * dy;
        let y = pose.center.y + s * dx + c * dy;
        x >= 0.0 && y >= 0.0 && x < (iw - 1) as f64 && y < (ih - 1) as f64
    });
    let pixels = image.as_raw();
    for (b, row) in dst.as_mut().chunks_exact_mut(w.max(1)).enumerate() {
        let dy = b as f64 - hy;
        let (row_x, row_y) = (pose.center.x - s * dy, pose.center.y + c * dy);
        if inside {
            // Incremental coordinates along the row in 32.32 fixed point: the whole part is a
            // shift, the fraction a mask, and the drift over a row stays under 1e-7 px.
            // (Inside, so the coordinates are non-negative.)
            let fixed = |v: f64| (v * FIXED_ONE).round() as i64;
            let (mut x, mut y) = (fixed(row_x - c * hx), fixed(row_y - s * hx));
            let (step_x, step_y) = (fixed(c), fixed(s));
            for (a, out) in row.iter_mut().enumerate() {
                let (x0, y0) = ((x >> 32) as usize, (y >> 32) as usize);
                let fx = (x as u32) as f32 * FIXED_FRACTION;
                let fy = (y as u32) as f32 * FIXED_FRACTION;
                let i = y0 * iw + x0;
                // One bounds check for the four neighbours; a point the round-off put on the
                // last column or row takes the clamped path.
                *out = match pixels.get(i..i + iw + 2) {
                    Some(q) => {
                        let top = q[0] + (q[1] - q[0]) * fx;
                        let bottom = q[iw] + (q[iw + 1] - q[iw]) * fx;
                        top + (bottom - top) * fy
                    }
                    None => {
                        let dx = a as f64 - hx;
                        bilinear(image, row_x + c * dx, row_y + s * dx)
                    }
                };
                x += step_x;
                y += step_y;
            }
        } else {
            for (a, out) in row.iter_mut().enumerate() {
                let dx = a as f64 - hx;
                *out = bilinear(image, row_x + c * dx, row_y + s * dx);
            }
        }
    }
}

/// The correlation coefficient of `template` with the frame at exactly `pose`.
pub fn score_at(
    frame: &FloatImage,
    template: &Template,
    pose: Pose,
    scratch: &mut SearchScratch,
) -> f64 {
    sample_patch(
        frame,
        pose,
        template.width() as u32,
        template.height() as u32,
        &mut scratch.patch,
    );
    template.score(scratch.patch.as_raw())
}

/// Vertex of the parabola through `(-1, fm), (0, f0), (1, fp)`, clamped to [-1, 1];
/// towards the larger side when the three points are not concave.
fn parabola_vertex(fm: f64, f0: f64, fp: f64) -> f64 {
    let curvature = fm - 2.0 * f0 + fp;
    if curvature < 0.0 {
        ((fm - fp) / (2.0 * curvature)).clamp(-1.0, 1.0)
    } else if fp > fm {
        1.0
    } else if fm > fp {
        -1.0
    } else {
        0.0
    }
}

/// Peak of the least-squares quadratic through a 3x3 grid of samples `f[j][i]` at offsets
/// `(i - 1, j - 1)`, clamped to [-1, 1] on each axis; separable parabolas when the fit is not a
/// maximum.
fn quadratic_peak_3x3(f: &[[f64; 3]; 3]) -> (f64, f64) {
    let mut b = 0.0;
    let mut c = 0.0;
    let mut e = 0.0;
    let mut sum_i2 = 0.0;
    let mut sum_j2 = 0.0;
    let mut sum = 0.0;
    for (j, row) in f.iter().enumerate() {
        for (i, &v) in row.iter().enumerate() {
            let (x, y) = (i as f64 - 1.0, j as f64 - 1.0);
            b += x * v;
            c += y * v;
            e += x * y * v;
            sum_i2 += x * x * v;
            sum_j2 += y * y * v;
            sum += v;
        }
    }
    // f = a + b x + c y + d x^2 + e x y + g y^2 (orthogonal design on the 3x3 grid).
    let (b, c, e) = (b / 6.0, c / 6.0, e / 4.0);
    let d = sum_i2 / 2.0 - sum / 3.0;
    let g = sum_j2 / 2.0 - sum / 3.0;
    let det = 4.0 * d * g - e * e;
    if d < 0.0 && det > 0.0 {
        let x = (-2.0 * g * b + e * c) / det;
        let y = (-2.0 * d * c + e * b) / det;
        if x.abs() <= 1.0 && y.abs() <= 1.0 {
            return (x, y);
        }
    }
    (
        parabola_vertex(f[1][0], f[1][1], f[1][2]),
        parabola_vertex(f[0][1], f[1][1], f[2][1]),
    )
}

/// Whole-pixel translation search around `around` at its angle, with a quadratic sub-pixel
/// estimate of the peak. Shifts are along the patch's rotated axes.
fn translation_search(
    frame: &FloatImage,
    template: &Template,
    around: Pose,
    radius_px: u32,
    method: NumeratorMethod,
    scratch: &mut SearchScratch,
) -> Result<Match, TrackError> {
    let (tw, th) = (template.width() as u32, template.height() as u32);
    let r = radius_px;
    sample_patch(frame, around, tw + 2 * r, th + 2 * r, &mut scratch.window);
    scratch.integral.compute(&scratch.window);
    ncc_map(
        &scratch.window,
        &scratch.integral,
        template,
        method,
        &mut scratch.ncc,
        &mut scratch.map,
    )?;
    let side = (2 * r + 1) as usize;
    let map = scratch.map.as_raw();
    let mut best = (0usize, f32::MIN);
    for (k, &s) in map.iter().enumerate() {
        if s > best.1 {
            best = (k, s);
        }
    }
    let (bu, bv) = (best.0 % side, best.0 / side);
    let (mut du, mut dv) = (0.0, 0.0);
    if bu > 0 && bv > 0 && bu + 1 < side && bv + 1 < side {
        let mut f = [[0.0; 3]; 3];
        for (j, row) in f.iter_mut().enumerate() {
            for (i, v) in row.iter_mut().enumerate() {
                *v = f64::from(map[(bv + j - 1) * side + bu + i - 1]);
            }
        }
        (du, dv) = quadratic_peak_3x3(&f);
        du *= 0.5;
        dv *= 0.5;
    }
    let shift_x = bu as f64 - f64::from(r) + du;
    let shift_y = bv as f64 - f64::from(r) + dv;
    Ok(Match {
        pose: Pose {
            center: around.point_at(shift_x, shift_y),
            angle_deg: around.angle_deg,
        },
        score: f64::from(best.1),
    })
}

/// Peak of the least-squares quadratic in `(x, y, t)` through a 3x3x3 grid of samples
/// `f[t][y][x]` at offsets `-1, 0, 1` on each axis, clamped to [-1, 1]; `None` when the fit is
/// not a maximum.
fn quadratic_peak_3x3x3(f: &[[[f64; 3]; 3]; 3]) -> Option<[f64; 3]> {
    let mut g = [0.0; 3];
    let mut cross = [0.0; 3]; // xy, xt, yt
    let mut pure = [0.0; 3];
    for (k, plane) in f.iter().enumerate() {
        for (j, row) in plane.iter().enumerate() {
            for (i, &v) in row.iter().enumerate() {
                let c = [i as f64 - 1.0, j as f64 - 1.0, k as f64 - 1.0];
                for a in 0..3 {
                    g[a] += c[a] * v;
                    pure[a] += (c[a] * c[a] - 2.0 / 3.0) * v;
                }
                cross[0] += c[0] * c[1] * v;
                cross[1] += c[0] * c[2] * v;
                cross[2] += c[1] * c[2] * v;
            }
        }
    }
    // Orthogonal design: linear / 18, cross / 12, pure quadratic / 6.
    let g = g.map(|v| v / 18.0);
    let d = pure.map(|v| v / 6.0);
    let e = cross.map(|v| v / 12.0);
    let h = [
        [2.0 * d[0], e[0], e[1]],
        [e[0], 2.0 * d[1], e[2]],
        [e[1], e[2], 2.0 * d[2]],
    ];
    // Negative definite: leading minors alternate in sign.
    let m1 = h[0][0];
    let m2 = h[0][0] * h[1][1] - h[0][1] * h[1][0];
    let det = h[0][0] * (h[1][1] * h[2][2] - h[1][2] * h[2][1])
        - h[0][1] * (h[1][0] * h[2][2] - h[1][2] * h[2][0])
        + h[0][2] * (h[1][0] * h[2][1] - h[1][1] * h[2][0]);
    if !(m1 < 0.0 && m2 > 0.0 && det < 0.0) {
        return None;
    }
    // Solve H p = -g by Cramer's rule.
    let rhs = g.map(|v| -v);
    let mut p = [0.0; 3];
    for (col, out) in p.iter_mut().enumerate() {
        let mut m = h;
        for row in 0..3 {
            m[row][col] = rhs[row];
        }
        let dm = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        *out = (dm / det).clamp(-1.0, 1.0);
    }
    Some(p)
}

/// Refines `start` below a pixel and a step of angle: a joint quadratic fit of the score over
/// a 3x3x3 grid in position and angle around the current pose, steps halved every iteration,
/// a move kept only when it raises the score (coordinate-wise parabolas when the fit is not a
/// maximum).
pub fn refine_pose(
    frame: &FloatImage,
    template: &Template,
    start: Pose,
    first_step_deg: f64,
    iterations: u32,
    scratch: &mut SearchScratch,
) -> Match {
    let mut best = Match {
        pose: start,
        score: score_at(frame, template, start, scratch),
    };
    let mut step_px = 0.5;
    let mut step_deg = first_step_deg;
    for _ in 0..iterations {
        let p = best.pose;
        let offset = |dx: f64, dy: f64, dt: f64| Pose {
            center: ImagePoint::new(p.center.x + dx * step_px, p.center.y + dy * step_px),
            angle_deg: p.angle_deg + dt * step_deg,
        };
        let mut f = [[[0.0; 3]; 3]; 3];
        for (k, plane) in f.iter_mut().enumerate() {
            for (j, row) in plane.iter_mut().enumerate() {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = if (i, j, k) == (1, 1, 1) {
                        best.score
                    } else {
                        let pose = offset(i as f64 - 1.0, j as f64 - 1.0, k as f64 - 1.0);
                        score_at(frame, template, pose, scratch)
                    };
                }
            }
        }
        let [dx, dy, dt] = quadratic_peak_3x3x3(&f).unwrap_or_else(|| {
            [
                parabola_vertex(f[1][1][0], f[1][1][1], f[1][1][2]),
                parabola_vertex(f[1][0][1], f[1][1][1], f[1][2][1]),
                parabola_vertex(f[0][1][1], f[1][1][1], f[2][1][1]),
            ]
        });
        let candidate = offset(dx, dy, dt);
        let s = score_at(frame, template, candidate, scratch);
        if s > best.score {
            best = Match {
                pose: candidate,
                score: s,
            };
        }
        step_px *= 0.5;
        step_deg *= 0.5;
    }
    best
}

/// Gauss–Newton refinement of a pose that maximises the correlation coefficient
/// (Lucas–Kanade, forward additive, on the brightness-normalised patch).
///
/// Each iteration samples the frame on the patch's rotated grid with a one-pixel border,
/// takes the gradients along the patch's own axes by central differences, and solves the
/// 3×3 normal equations of `min Σ ((I − μ_I)/σ_I − (T − μ_T)/σ_T)²` in (shift along the
/// patch's x, shift along its y, rotation), the Jacobian's columns made zero-mean so that
/// brightness and contrast changes do not move the pose. A step is kept only when it raises
/// the score (otherwise it is halved once, then the refinement stops); it stops early when
/// the step is below 0.002 px and 0.002°. About 1.5 bilinear samplings of the patch per
/// iteration, against 27 for a quadratic fit of a 3×3×3 score grid.
pub fn lk_refine(
    frame: &FloatImage,
    template: &Template,
    start: Pose,
    iterations: u32,
    scratch: &mut SearchScratch,
) -> Match {
    let (w, h) = (template.width(), template.height());
    let mut best = Match {
        pose: start,
        score: score_at(frame, template, start, scratch),
    };
    let (indices, t_zero_mean, t_energy) = template.used_pixels();
    let n = t_zero_mean.len();
    if n < 6 || t_energy <= 0.0 {
        return best;
    }
    let t_rms = (t_energy / n as f64).sqrt();
    let (hx, hy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let bw = w + 2;
    let mut values = vec![0.0f64; n];
    let mut jac = vec![[0.0f64; 3]; n];
    for _ in 0..iterations {
        sample_patch(
            frame,
            best.pose,
            bw as u32,
            h as u32 + 2,
            &mut scratch.window,
        );
        let big = scratch.window.as_raw();
        let pixel = |k: usize| match indices {
            Some(ix) => ix[k] as usize,
            None => k,
        };
        let (mut mean_i, mut mean_j) = (0.0f64, [0.0f64; 3]);
        for k in 0..n {
            let i = pixel(k);
            let (x, y) = (i % w, i / w);
            let c = (y + 1) * bw + x + 1;
            let v = f64::from(big[c]);
            let gu = 0.5 * (f64::from(big[c + 1]) - f64::from(big[c - 1]));
            let gv = 0.5 * (f64::from(big[c + bw]) - f64::from(big[c - bw]));
            let (a, b) = (x as f64 - hx, y as f64 - hy);
            let j = [gu, gv, a * gv - b * gu];
            values[k] = v;
            jac[k] = j;
            mean_i += v;
            for q in 0..3 {
                mean_j[q] += j[q];
            }
        }
        mean_i /= n as f64;
        for m in &mut mean_j {
            *m /= n as f64;
        }
        let var_i = values.iter().map(|v| (v - mean_i).powi(2)).sum::<f64>() / n as f64;
        if var_i <= 1e-6 {
            break;
        }
        let sigma = var_i.sqrt();
        let mut jtj = [[0.0f64; 3]; 3];
        let mut jtr = [0.0f64; 3];
        for k in 0..n {
            let r = (values[k] - mean_i) / sigma - f64::from(t_zero_mean[k]) / t_rms;
            let j = [
                (jac[k][0] - mean_j[0]) / sigma,
                (jac[k][1] - mean_j[1]) / sigma,
                (jac[k][2] - mean_j[2]) / sigma,
            ];
            for p in 0..3 {
                jtr[p] += j[p] * r;
                for q in p..3 {
                    jtj[p][q] += j[p] * j[q];
                }
            }
        }
        (jtj[1][0], jtj[2][0], jtj[2][1]) = (jtj[0][1], jtj[0][2], jtj[1][2]);
        let Some(delta) = solve3(jtj, jtr.map(|v| -v)) else {
            break;
        };
        // delta: shift along the patch's x and y (pixels), rotation (radians).
        let mut step = 1.0;
        let mut moved = false;
        for _ in 0..2 {
            let (du, dv, dt) = (delta[0] * step, delta[1] * step, delta[2] * step);
            let candidate = Pose {
                center: best.pose.point_at(du, dv),
                angle_deg: best.pose.angle_deg + dt.to_degrees(),
            };
            let score = score_at(frame, template, candidate, scratch);
            if score > best.score {
                best = Match {
                    pose: candidate,
                    score,
                };
                moved = du.abs().max(dv.abs()) > 0.002 || dt.to_degrees().abs() > 0.002;
                break;
            }
            step *= 0.5;
        }
        if !moved {
            break;
        }
    }
    best
}

/// Solves the symmetric 3×3 system `a x = b` by Cramer's rule; `None` when singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det3 = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3(&a);
    let scale = a[0][0].abs() * a[1][1].abs() * a[2][2].abs();
    if !det.is_finite() || det.abs() <= 1e-12 * scale.max(1e-300) {
        return None;
    }
    let mut x = [0.0; 3];
    for (col, out) in x.iter_mut().enumerate() {
        let mut m = a;
        for row in 0..3 {
            m[row][col] = b[row];
        }
        *out = det3(&m) / det;
    }
    Some(x)
}

/// Finds `template` in `frame` near `predicted`: translation search, rotation search around
/// the predicted angle, then refinement (see the module doc).
///
/// # Errors
/// [`TrackError::TemplateLargerThanImage`] cannot happen for a non-empty frame (the search
/// window is sampled, with the border replicated, whatever the frame size); it is passed on
/// from [`ncc_map`] for completeness.
pub fn search_patch(
    frame: &FloatImage,
    template: &Template,
    predicted: Pose,
    params: &SearchParams,
    scratch: &mut SearchScratch,
) -> Result<Match, TrackError> {
    let coarse = translation_search(
        frame,
        template,
        predicted,
        params.radius_px,
        params.method,
        scratch,
    )?;
    let step = params.rotation_step_deg.max(1e-3);
    let n = (params.rotation_range_deg.max(0.0) / step).ceil() as i64;
    let mut per_angle = Vec::with_capacity((2 * n + 1) as usize);
    for k in -n..=n {
        let pose = Pose {
            center: coarse.pose.center,
            angle_deg: predicted.angle_deg + k as f64 * step,
        };
        let m = if params.rotation_radius_px == 0 {
            // The score at the translation's best position: rotation is about the patch's
            // centre, so the best position hardly moves with the angle and the refinement
            // takes up what it does.
            Match {
                pose,
                score: score_at(frame, template, pose, scratch),
            }
        } else {
            translation_search(
                frame,
                template,
                pose,
                params.rotation_radius_px,
                params.method,
                scratch,
            )?
        };
        per_angle.push(m);
    }
    let (k_best, mut best) =
        per_angle
            .iter()
            .copied()
            .enumerate()
            .fold((0, coarse), |acc, (k, m)| {
                if m.score > acc.1.score {
                    (k, m)
                } else {
                    acc
                }
            });
    if best.score > coarse.score || n == 0 {
        if k_best > 0 && k_best + 1 < per_angle.len() {
            let t = parabola_vertex(
                per_angle[k_best - 1].score,
                best.score,
                per_angle[k_best + 1].score,
            );
            best.pose.angle_deg += t * step;
        }
    } else {
        best = coarse;
    }
    Ok(match params.refinement {
        Refinement::GaussNewton => lk_refine(
            frame,
            template,
            best.pose,
            params.refine_iterations,
            scratch,
        ),
        Refinement::QuadraticFit => refine_pose(
            frame,
            template,
            best.pose,
            step / 2.0,
            params.refine_iterations,
            scratch,
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::test_util::{Lcg, Texture};

    #[test]
    fn sampled_patch_equals_bilinear_at_every_grid_point() {
        // Inside the image (the fixed-point path), across its border (the clamped path) and
        // touching its last column and row.
        let mut rng = Lcg::new(21);
        let image = crate::tracking::test_util::random_image(&mut rng, 61, 47);
        let poses = [
            (30.3, 22.7, 0.0),
            (30.0, 23.0, 37.0),
            (25.6, 20.1, -81.5),
            (31.2, 24.4, 93.0),
            (28.0, 21.0, 171.0),
            (2.0, 3.0, 12.0),
            (55.0, 40.0, -5.0),
            (49.9, 35.4, 0.0),
        ];
        let mut dst = FloatImage::new(1, 1);
        for (x, y, angle_deg) in poses {
            let pose = Pose {
                center: ImagePoint::new(x, y),
                angle_deg,
            };
            let (w, h) = (21u32, 22u32);
            sample_patch(&image, pose, w, h, &mut dst);
            let (sn, cs) = angle_deg.to_radians().sin_cos();
            let (hx, hy) = ((f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0);
            for b in 0..h {
                for a in 0..w {
                    let (dx, dy) = (f64::from(a) - hx, f64::from(b) - hy);
                    let want = bilinear(&image, x + cs * dx - sn * dy, y + sn * dx + cs * dy);
                    let got = dst.get_pixel(a, b).0[0];
                    assert!(
                        (got - want).abs() < 1e-3,
                        "pose ({x}, {y}, {angle_deg}) at ({a}, {b}): {got} vs {want}"
                    );
                }
            }
        }
    }

    /// A frame showing `texture` moved by `(tx, ty)` and turned by `angle_deg` about `pivot`.
    fn render(texture: &Texture, w: u32, h: u32, tx: f64, ty: f64, angle_deg: f64) -> FloatImage {
        let pivot = (f64::from(w) / 2.0, f64::from(h) / 2.0);
        let (s, c) = angle_deg.to_radians().sin_cos();
        FloatImage::from_fn(w, h, |x, y| {
            // Inverse map: image point -> texture point.
            let (dx, dy) = (f64::from(x) - pivot.0 - tx, f64::from(y) - pivot.1 - ty);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            image::Luma([texture.at(u + pivot.0, v + pivot.1) as f32])
        })
    }

    fn setup(seed: u64) -> (Texture, FloatImage, Template, Pose) {
        let mut rng = Lcg::new(seed);
        let texture = Texture::new(&mut rng, 64.0, 60, 120.0);
        let reference = render(&texture, 64, 64, 0.0, 0.0, 0.0);
        let pose = Pose {
            center: ImagePoint::new(31.5, 31.5),
            angle_deg: 0.0,
        };
        let mut t = FloatImage::new(1, 1);
        sample_patch(&reference, pose, 20, 24, &mut t);
        (
            texture,
            reference,
            Template::new(&t).expect("textured"),
            pose,
        )
    }

    fn params() -> SearchParams {
        SearchParams {
            radius_px: 7,
            ..SearchParams::default()
        }
    }

    #[test]
    fn recovers_whole_pixel_shift() {
        let (texture, _, template, pose) = setup(11);
        let frame = render(&texture, 64, 64, 5.0, -3.0, 0.0);
        let m = search_patch(
            &frame,
            &template,
            pose,
            &params(),
            &mut SearchScratch::default(),
        )
        .expect("search");
        let (ex, ey) = (m.pose.center.x - 36.5, m.pose.center.y - 28.5);
        eprintln!("shift (5, -3): error ({ex:.4}, {ey:.4}) px");
        assert!(ex.abs() < 0.05 && ey.abs() < 0.05, "error ({ex}, {ey})");
        assert!(m.pose.angle_deg.abs() < 0.1, "angle {}", m.pose.angle_deg);
        assert!(m.score > 0.999, "score {}", m.score);
    }

    #[test]
    fn recovers_sub_pixel_shift() {
        let (texture, _, template, pose) = setup(12);
        let frame = render(&texture, 64, 64, 0.4, -0.7, 0.0);
        let m = search_patch(
            &frame,
            &template,
            pose,
            &params(),
            &mut SearchScratch::default(),
        )
        .expect("search");
        let (ex, ey) = (m.pose.center.x - 31.9, m.pose.center.y - 30.8);
        eprintln!("shift (0.4, -0.7): error ({ex:.4}, {ey:.4}) px");
        assert!(ex.abs() < 0.1 && ey.abs() < 0.1, "error ({ex}, {ey})");
    }

    #[test]
    fn recovers_rotation() {
        let (texture, _, template, pose) = setup(13);
        let frame = render(&texture, 64, 64, 0.0, 0.0, 7.3);
        let m = search_patch(
            &frame,
            &template,
            pose,
            &params(),
            &mut SearchScratch::default(),
        )
        .expect("search");
        let angle_error = m.pose.angle_deg - 7.3;
        // The frame turned about its centre (32, 32): the patch centre moved with it.
        let want = Pose {
            center: ImagePoint::new(32.0, 32.0),
            angle_deg: 7.3,
        }
        .point_at(-0.5, -0.5);
        let (ex, ey) = (m.pose.center.x - want.x, m.pose.center.y - want.y);
        eprintln!("rotation 7.3 deg: error {angle_error:.4} deg, ({ex:.4}, {ey:.4}) px");
        assert!(angle_error.abs() < 0.1, "angle {}", m.pose.angle_deg);
        assert!(ex.abs() < 0.05 && ey.abs() < 0.05, "error ({ex}, {ey})");
    }

    #[test]
    fn zero_motion_gives_zero() {
        let (_, reference, template, pose) = setup(14);
        let m = search_patch(
            &reference,
            &template,
            pose,
            &params(),
            &mut SearchScratch::default(),
        )
        .expect("search");
        assert!((m.pose.center.x - 31.5).abs() < 0.01 && (m.pose.center.y - 31.5).abs() < 0.01);
        assert!(m.pose.angle_deg.abs() < 0.02);
    }

    #[test]
    fn flat_image_scores_low() {
        let (_, _, template, pose) = setup(15);
        let flat = FloatImage::from_pixel(64, 64, image::Luma([90.0]));
        let m = search_patch(
            &flat,
            &template,
            pose,
            &params(),
            &mut SearchScratch::default(),
        )
        .expect("search");
        assert!(m.score.abs() < 1e-6, "score {}", m.score);
    }

    #[test]
    fn quadratic_peak_of_known_surface() {
        // f = -(x - 0.3)^2 - 2 (y + 0.2)^2 + 0.5 (x - 0.3)(y + 0.2)
        let mut f = [[0.0; 3]; 3];
        for (j, row) in f.iter_mut().enumerate() {
            for (i, v) in row.iter_mut().enumerate() {
                let (x, y) = (i as f64 - 1.0 - 0.3, j as f64 - 1.0 + 0.2);
                *v = -x * x - 2.0 * y * y + 0.5 * x * y;
            }
        }
        let (x, y) = quadratic_peak_3x3(&f);
        assert!(
            (x - 0.3).abs() < 1e-12 && (y + 0.2).abs() < 1e-12,
            "({x}, {y})"
        );
        assert!((parabola_vertex(-1.21, -0.01, -0.81) - 0.1).abs() < 1e-12);
        // A coupled 3-D quadratic with its peak at (0.2, -0.4, 0.3).
        let peak = [0.2, -0.4, 0.3];
        let mut g = [[[0.0; 3]; 3]; 3];
        for (k, plane) in g.iter_mut().enumerate() {
            for (j, row) in plane.iter_mut().enumerate() {
                for (i, v) in row.iter_mut().enumerate() {
                    let d = [
                        i as f64 - 1.0 - peak[0],
                        j as f64 - 1.0 - peak[1],
                        k as f64 - 1.0 - peak[2],
                    ];
                    *v = -d[0] * d[0] - 1.5 * d[1] * d[1] - 0.7 * d[2] * d[2]
                        + 0.4 * d[0] * d[2]
                        + 0.3 * d[1] * d[2];
                }
            }
        }
        let got = quadratic_peak_3x3x3(&g).expect("a maximum");
        for a in 0..3 {
            assert!((got[a] - peak[a]).abs() < 1e-12, "{got:?}");
        }
    }
}
