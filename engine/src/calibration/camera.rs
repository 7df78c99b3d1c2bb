//! Camera intrinsics and lens distortion from several views of a planar board (Zhang's
//! method), refined by Levenberg–Marquardt; undistortion of points and images.
//!
//! The camera model is OpenCV's: a point `(X, Y, Z)` in camera coordinates has normalised
//! coordinates `x = X/Z`, `y = Y/Z`, `r² = x² + y²`, and is seen at
//! `u = fx·x_d + cx`, `v = fy·y_d + cy` with
//! `x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)` and
//! `y_d = y·(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y`.

use image::GrayImage;
use serde::{Deserialize, Serialize};

use super::homography::{fit_homography, Homography};
use super::linalg::{
    cross3, inverse3, levenberg_marquardt, mul3, mul3_vec, nearest_rotation, norm3, null_vector,
    rotation_from_vector, solve_spd, vector_from_rotation, LeastSquares, Mat3,
};
use super::CalibError;
use crate::geometry::ImagePoint;

/// Pinhole intrinsics with OpenCV's radial–tangential distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along `x`, pixels.
    pub fx_px: f64,
    /// Focal length along `y`, pixels.
    pub fy_px: f64,
    /// Principal point, column, pixels.
    pub cx_px: f64,
    /// Principal point, row, pixels.
    pub cy_px: f64,
    /// `[k1, k2, p1, p2, k3]`, OpenCV's order.
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// Distorted normalised coordinates of the ideal normalised point `(x, y)`.
    pub fn distort_normalized(&self, x: f64, y: f64) -> [f64; 2] {
        distort(&self.distortion, x, y)
    }

    /// Where the point `p_camera` (camera coordinates, `z` forward, any length unit) is seen,
    /// or `None` for a point at or behind the camera.
    pub fn project(&self, p_camera: [f64; 3]) -> Option<ImagePoint> {
        if p_camera[2].is_nan() || p_camera[2] <= 0.0 {
            return None;
        }
        let [xd, yd] =
            self.distort_normalized(p_camera[0] / p_camera[2], p_camera[1] / p_camera[2]);
        Some(ImagePoint::new(
            self.fx_px * xd + self.cx_px,
            self.fy_px * yd + self.cy_px,
        ))
    }

    /// Where `p` (a pixel of the distorted image) would be seen by the same camera without
    /// distortion: the inverse of the distortion, by Newton's method, mapped back to pixels
    /// with the same focal lengths and principal point.
    ///
    /// `None` where the model cannot be inverted: far outside the region the calibration
    /// views covered, a fitted distortion polynomial may fold back on itself.
    pub fn undistort_point(&self, p: ImagePoint) -> Option<ImagePoint> {
        let xd = (p.x - self.cx_px) / self.fx_px;
        let yd = (p.y - self.cy_px) / self.fy_px;
        let [x, y] = undistort_normalized(&self.distortion, xd, yd)?;
        Some(ImagePoint::new(
            self.fx_px * x + self.cx_px,
            self.fy_px * y + self.cy_px,
        ))
    }

    /// [`Intrinsics::undistort_point`] of each point; `None` when any cannot be undistorted.
    pub fn undistort_points(&self, points: &[ImagePoint]) -> Option<Vec<ImagePoint>> {
        points.iter().map(|&p| self.undistort_point(p)).collect()
    }

    fn camera_matrix(&self) -> Mat3 {
        [
            [self.fx_px, 0.0, self.cx_px],
            [0.0, self.fy_px, self.cy_px],
            [0.0, 0.0, 1.0],
        ]
    }
}

fn distort(d: &[f64; 5], x: f64, y: f64) -> [f64; 2] {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    [
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    ]
}

/// The Jacobian `∂(x_d, y_d)/∂(x, y)` of the distortion at `(x, y)`, by central differences.
fn distortion_jacobian(d: &[f64; 5], x: f64, y: f64) -> [[f64; 2]; 2] {
    const H: f64 = 1e-7;
    let [ux1, vx1] = distort(d, x + H, y);
    let [ux0, vx0] = distort(d, x - H, y);
    let [uy1, vy1] = distort(d, x, y + H);
    let [uy0, vy0] = distort(d, x, y - H);
    [
        [(ux1 - ux0) / (2.0 * H), (uy1 - uy0) / (2.0 * H)],
        [(vx1 - vx0) / (2.0 * H), (vy1 - vy0) / (2.0 * H)],
    ]
}

/// Whether the radial part of the distortion, `r ↦ r (1 + k1 r² + k2 r⁴ + k3 r⁶)`, increases
/// all the way from 0 to `r` (checked at 64 steps).
fn radial_increasing(d: &[f64; 5], r: f64) -> bool {
    const STEPS: u32 = 64;
    let g = |t: f64| {
        let t2 = t * t;
        t * (1.0 + t2 * (d[0] + t2 * (d[1] + t2 * d[4])))
    };
    if r < 1e-9 {
        return true;
    }
    let mut previous = 0.0;
    for i in 1..=STEPS {
        let value = g(r * f64::from(i) / f64::from(STEPS));
        if value <= previous {
            return false;
        }
        previous = value;
    }
    true
}

/// Solves `distort(x, y) = (xd, yd)` by Newton's method from `(xd, yd)`; `None` unless it
/// converges to a point on the physical branch of the polynomial (radial part increasing up
/// to it, orientation kept).
fn undistort_normalized(d: &[f64; 5], xd: f64, yd: f64) -> Option<[f64; 2]> {
    const TOLERANCE: f64 = 1e-12;
    let (mut x, mut y) = (xd, yd);
    for _ in 0..50 {
        let [u, v] = distort(d, x, y);
        let (ex, ey) = (u - xd, v - yd);
        if ex.abs() < TOLERANCE && ey.abs() < TOLERANCE {
            let j = distortion_jacobian(d, x, y);
            let keeps_orientation = j[0][0] * j[1][1] - j[0][1] * j[1][0] > 0.0;
            return (keeps_orientation && radial_increasing(d, x.hypot(y))).then_some([x, y]);
        }
        let j = distortion_jacobian(d, x, y);
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.is_nan() || det.abs() <= 1e-12 {
            return None;
        }
        x -= (j[1][1] * ex - j[0][1] * ey) / det;
        y -= (j[0][0] * ey - j[1][0] * ex) / det;
    }
    None
}

/// The image as the same camera would see it without lens distortion (same size, same
/// focal lengths and principal point; bilinear sampling, black where nothing was seen).
pub fn undistort_image(image: &GrayImage, intrinsics: &Intrinsics) -> GrayImage {
    let (w, h) = image.dimensions();
    let mut out = GrayImage::new(w, h);
    let src = image.as_raw();
    let wi = w as usize;
    for (v, row) in out.as_mut().chunks_exact_mut(wi).enumerate() {
        let y = (v as f64 - intrinsics.cy_px) / intrinsics.fy_px;
        for (u, px) in row.iter_mut().enumerate() {
            let x = (u as f64 - intrinsics.cx_px) / intrinsics.fx_px;
            let [xd, yd] = intrinsics.distort_normalized(x, y);
            let (sx, sy) = (
                intrinsics.fx_px * xd + intrinsics.cx_px,
                intrinsics.fy_px * yd + intrinsics.cy_px,
            );
            // A pixel covers ±0.5 px around its centre; sample points on the border pixels'
            // outer halves are clamped onto their centres.
            if w >= 2
                && h >= 2
                && sx >= -0.5
                && sy >= -0.5
                && sx <= f64::from(w) - 0.5
                && sy <= f64::from(h) - 0.5
            {
                let (sx, sy) = (
                    sx.clamp(0.0, f64::from(w - 1)),
                    sy.clamp(0.0, f64::from(h - 1)),
                );
                let (x0, y0) = ((sx as usize).min(wi - 2), (sy as usize).min(h as usize - 2));
                let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
                let i = y0 * wi + x0;
                let at = |k: usize| f64::from(src[k]);
                let top = at(i) + fx * (at(i + 1) - at(i));
                let bottom = at(i + wi) + fx * (at(i + wi + 1) - at(i + wi));
                *px = (top + fy * (bottom - top)).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// Settings of [`calibrate_camera`] and [`calibrate_camera_robust`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraParams {
    /// Levenberg–Marquardt iterations at most. Default 100.
    pub max_iterations: u32,
    /// Force `fy_px = fx_px` (square pixels, OpenCV's `CALIB_FIX_ASPECT_RATIO` with ratio 1).
    /// Default `false`.
    pub fix_aspect_ratio: bool,
    /// Keep `k3` at 0 (for lenses with little distortion or few views). Default `false`.
    pub fix_k3: bool,
    /// [`calibrate_camera_robust`] leaves out a view whose RMS reprojection error exceeds both
    /// this, in pixels, and `outlier_ratio` times the median view's. Default 1.0.
    pub outlier_min_rms_px: f64,
    /// See `outlier_min_rms_px`. Default 3.0.
    pub outlier_ratio: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            fix_aspect_ratio: false,
            fix_k3: false,
            outlier_min_rms_px: 1.0,
            outlier_ratio: 3.0,
        }
    }
}

/// Where one board view was, relative to the camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoardPose {
    /// Rotation board → camera as a rotation vector (axis × angle), radians.
    pub rotation_rad: [f64; 3],
    /// Translation board → camera (the board's corner 0 in camera coordinates), mm.
    pub translation_mm: [f64; 3],
    /// RMS reprojection error of this view's corners, pixels.
    pub rms_px: f64,
}

/// The result of [`calibrate_camera`].
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFit {
    /// The camera.
    pub intrinsics: Intrinsics,
    /// RMS reprojection error over all corners of all views, pixels.
    pub rms_px: f64,
    /// One pose per view, in the order given.
    pub poses: Vec<BoardPose>,
}

/// Number of intrinsic parameters: fx, fy, cx, cy, k1, k2, p1, p2, k3.
const N_INTRINSIC: usize = 9;

/// Reprojection error of all views; parameters `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`
/// followed by `[r (3), t (3)]` per view.
struct CameraProblem<'a> {
    views: &'a [Vec<ImagePoint>],
    board_mm: &'a [[f64; 2]],
    params: CameraParams,
}

impl CameraProblem<'_> {
    fn intrinsics(&self, p: &[f64]) -> Intrinsics {
        Intrinsics {
            fx_px: p[0],
            fy_px: if self.params.fix_aspect_ratio {
                p[0]
            } else {
                p[1]
            },
            cx_px: p[2],
            cy_px: p[3],
            distortion: [
                p[4],
                p[5],
                p[6],
                p[7],
                if self.params.fix_k3 { 0.0 } else { p[8] },
            ],
        }
    }

    /// Residuals (projected − observed, x then y per corner) of one view.
    fn view_residuals(
        &self,
        intrinsics: &Intrinsics,
        pose: &[f64],
        observed: &[ImagePoint],
        out: &mut Vec<f64>,
    ) -> Option<()> {
        let rot = rotation_from_vector([pose[0], pose[1], pose[2]]);
        out.clear();
        for (b, o) in self.board_mm.iter().zip(observed) {
            let pc = [
                rot[0][0] * b[0] + rot[0][1] * b[1] + pose[3],
                rot[1][0] * b[0] + rot[1][1] * b[1] + pose[4],
                rot[2][0] * b[0] + rot[2][1] * b[1] + pose[5],
            ];
            let p = intrinsics.project(pc)?;
            out.push(p.x - o.x);
            out.push(p.y - o.y);
        }
        Some(())
    }

    fn fixed(&self, k: usize) -> bool {
        (k == 1 && self.params.fix_aspect_ratio) || (k == 8 && self.params.fix_k3)
    }
}

impl LeastSquares for CameraProblem<'_> {
    fn cost(&self, p: &[f64]) -> Option<f64> {
        let intrinsics = self.intrinsics(p);
        let mut r = Vec::new();
        let mut cost = 0.0;
        for (v, observed) in self.views.iter().enumerate() {
            let pose = &p[N_INTRINSIC + 6 * v..N_INTRINSIC + 6 * v + 6];
            self.view_residuals(&intrinsics, pose, observed, &mut r)?;
            cost += 0.5 * r.iter().map(|e| e * e).sum::<f64>();
        }
        Some(cost)
    }

    fn normal_equations(&self, p: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        let n = p.len();
        let mut jtj = vec![0.0; n * n];
        let mut jtr = vec![0.0; n];
        let mut r = Vec::new();
        let mut plus = Vec::new();
        let mut minus = Vec::new();
        const LOCAL: usize = N_INTRINSIC + 6;
        for (v, observed) in self.views.iter().enumerate() {
            let base = N_INTRINSIC + 6 * v;
            let index = |k: usize| {
                if k < N_INTRINSIC {
                    k
                } else {
                    base + k - N_INTRINSIC
                }
            };
            let mut local: [f64; LOCAL] = [0.0; LOCAL];
            for (k, l) in local.iter_mut().enumerate() {
                *l = p[index(k)];
            }
            let eval = |q: &[f64; LOCAL], out: &mut Vec<f64>| {
                self.view_residuals(&self.intrinsics(q), &q[N_INTRINSIC..], observed, out)
            };
            eval(&local, &mut r)?;
            let m = r.len();
            // Jacobian columns, column-major: jac[k * m + i] = ∂r_i/∂local_k.
            let mut jac = vec![0.0; LOCAL * m];
            for k in 0..LOCAL {
                if self.fixed(k) {
                    continue;
                }
                let h = 1e-6 * local[k].abs().max(1e-2);
                let mut q = local;
                q[k] = local[k] + h;
                eval(&q, &mut plus)?;
                q[k] = local[k] - h;
                eval(&q, &mut minus)?;
                for i in 0..m {
                    jac[k * m + i] = (plus[i] - minus[i]) / (2.0 * h);
                }
            }
            for a in 0..LOCAL {
                let ca = &jac[a * m..(a + 1) * m];
                jtr[index(a)] += ca.iter().zip(&r).map(|(j, e)| j * e).sum::<f64>();
                for b in a..LOCAL {
                    let cb = &jac[b * m..(b + 1) * m];
                    let s: f64 = ca.iter().zip(cb).map(|(x, y)| x * y).sum();
                    jtj[index(a) * n + index(b)] += s;
                    if a != b {
                        jtj[index(b) * n + index(a)] += s;
                    }
                }
            }
        }
        for k in 0..N_INTRINSIC {
            if self.fixed(k) {
                jtj[k * n + k] = 1.0;
            }
        }
        Some((jtj, jtr))
    }
}

/// Zhang's `v_ij` row of a homography (columns `i`, `j`).
fn zhang_row(h: &Mat3, i: usize, j: usize) -> [f64; 6] {
    let (hi, hj) = ([h[0][i], h[1][i], h[2][i]], [h[0][j], h[1][j], h[2][j]]);
    [
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    ]
}

/// Closed-form intrinsics (Zhang 2000, appendix B) from image_from_board homographies, in
/// coordinates normalised by `n` (pixels → roughly unit range). `None` when they are not
/// physically valid (too few or degenerate views).
fn zhang_closed_form(homographies: &[Mat3]) -> Option<(f64, f64, f64, f64)> {
    let mut rows: Vec<[f64; 6]> = Vec::new();
    for h in homographies {
        let norm = h.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        let hn: Mat3 = h.map(|r| r.map(|v| v / norm));
        let v12 = zhang_row(&hn, 0, 1);
        let v11 = zhang_row(&hn, 0, 0);
        let v22 = zhang_row(&hn, 1, 1);
        rows.push(v12);
        rows.push(std::array::from_fn(|k| v11[k] - v22[k]));
    }
    // Zero skew, weighted like an average constraint.
    let mean_norm = rows
        .iter()
        .map(|r| r.iter().map(|v| v * v).sum::<f64>().sqrt())
        .sum::<f64>()
        / rows.len() as f64;
    rows.push([0.0, mean_norm, 0.0, 0.0, 0.0, 0.0]);
    let mut vtv = vec![0.0; 36];
    for r in &rows {
        for a in 0..6 {
            for b in 0..6 {
                vtv[a * 6 + b] += r[a] * r[b];
            }
        }
    }
    let b = null_vector(&vtv, 6);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    if den.abs() < 1e-300 || b11.abs() < 1e-300 {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha2 = lambda / b11;
    let beta2 = lambda * b11 / den;
    if !(alpha2 > 0.0 && beta2 > 0.0) {
        return None;
    }
    let (alpha, beta) = (alpha2.sqrt(), beta2.sqrt());
    let gamma = -b12 * alpha2 * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha2 / lambda;
    Some((alpha, beta, u0, v0))
}

/// Focal lengths with the principal point fixed at `(cx, cy)` (OpenCV's initialisation), from
/// image_from_board homographies in pixels.
fn focal_with_centre(homographies: &[Mat3], cx: f64, cy: f64) -> Option<(f64, f64)> {
    let shift = [[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]];
    let (mut a, mut rhs) = (vec![0.0; 4], vec![0.0; 2]);
    for h in homographies {
        let hs = mul3(&shift, h);
        for (i, j) in [(0, 1), (0, 0)] {
            // Rows of v_ij · [1/fx², 1/fy², 1]: for (0, 0) the difference v11 − v22.
            let (row, c) = if i == j {
                let v11 = zhang_row(&hs, 0, 0);
                let v22 = zhang_row(&hs, 1, 1);
                ([v11[0] - v22[0], v11[2] - v22[2]], v11[5] - v22[5])
            } else {
                let v = zhang_row(&hs, i, j);
                ([v[0], v[2]], v[5])
            };
            for p in 0..2 {
                for q in 0..2 {
                    a[p * 2 + q] += row[p] * row[q];
                }
                rhs[p] -= row[p] * c;
            }
        }
    }
    let inv = solve_spd(&a, &rhs, 2)?;
    (inv[0] > 0.0 && inv[1] > 0.0).then(|| (1.0 / inv[0].sqrt(), 1.0 / inv[1].sqrt()))
}

/// The board's pose from its image_from_board homography and the camera matrix.
fn pose_from_homography(k_inv: &Mat3, h: &Mat3) -> Option<[f64; 6]> {
    let m = mul3(k_inv, h);
    let c1 = [m[0][0], m[1][0], m[2][0]];
    let c2 = [m[0][1], m[1][1], m[2][1]];
    let c3 = [m[0][2], m[1][2], m[2][2]];
    let mut scale = 2.0 / (norm3(c1) + norm3(c2));
    if c3[2] * scale < 0.0 {
        scale = -scale;
    }
    let r1 = c1.map(|v| v * scale);
    let r2 = c2.map(|v| v * scale);
    let r3 = cross3(r1, r2);
    let rot = [
        [r1[0], r2[0], r3[0]],
        [r1[1], r2[1], r3[1]],
        [r1[2], r2[2], r3[2]],
    ];
    let rot = nearest_rotation(&rot)?;
    let r = vector_from_rotation(&rot);
    let t = c3.map(|v| v * scale);
    Some([r[0], r[1], r[2], t[0], t[1], t[2]])
}

/// Calibrates a camera from several views of one planar board: `views[v]` holds the corners
/// seen in view `v`, matching `board_mm` (the board's corners in its plane, mm; see
/// [`board_points_mm`](super::board_points_mm)); `image_size` is `(width, height)` in pixels.
///
/// Zhang's closed form gives the initial intrinsics (falling back to OpenCV's, with the
/// principal point at the image centre, when it is not valid), the homographies give each
/// view's pose, and Levenberg–Marquardt then refines all parameters, distortion included,
/// minimising the reprojection error.
///
/// # Errors
/// [`CalibError::TooFewViews`] with fewer than three views; [`CalibError::Degenerate`] when
/// the views do not determine the camera (all parallel, or a view's corners collinear).
pub fn calibrate_camera(
    views: &[Vec<ImagePoint>],
    board_mm: &[[f64; 2]],
    image_size: (u32, u32),
    params: &CameraParams,
) -> Result<CameraFit, CalibError> {
    if views.len() < 3 {
        return Err(CalibError::TooFewViews {
            usable: views.len(),
            needed: 3,
            skipped: Vec::new(),
        });
    }
    let degenerate = |what| CalibError::Degenerate { what };
    let mut homographies = Vec::with_capacity(views.len());
    for view in views {
        if view.len() != board_mm.len() {
            return Err(degenerate("view (corner count differs from the board's)"));
        }
        let image: Vec<[f64; 2]> = view.iter().map(|p| [p.x, p.y]).collect();
        homographies.push(fit_homography(board_mm, &image)?);
    }

    let (w, h) = (f64::from(image_size.0), f64::from(image_size.1));
    let (cx0, cy0) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
    let s = 2.0 / (w + h);
    let norm: Mat3 = [[s, 0.0, -s * cx0], [0.0, s, -s * cy0], [0.0, 0.0, 1.0]];
    let normalised: Vec<Mat3> = homographies
        .iter()
        .map(|hm: &Homography| mul3(&norm, &hm.matrix))
        .collect();
    let plausible = |fx: f64, fy: f64, cx: f64, cy: f64| {
        fx > 0.05 * w
            && fy > 0.05 * w
            && fx < 50.0 * w
            && fy < 50.0 * w
            && (cx - cx0).abs() < 0.4 * w
            && (cy - cy0).abs() < 0.4 * h
    };
    let closed = zhang_closed_form(&normalised)
        .map(|(a, b, u0, v0)| (a / s, b / s, u0 / s + cx0, v0 / s + cy0))
        .filter(|&(fx, fy, cx, cy)| plausible(fx, fy, cx, cy));
    let raw: Vec<Mat3> = homographies.iter().map(|hm| hm.matrix).collect();
    let (fx, fy, cx, cy) = match closed {
        Some(k) => k,
        None => {
            let (fx, fy) = focal_with_centre(&raw, cx0, cy0).ok_or(degenerate(
                "camera (views do not determine the focal length)",
            ))?;
            (fx, fy, cx0, cy0)
        }
    };
    let (fx, fy) = if params.fix_aspect_ratio {
        ((fx + fy) / 2.0, (fx + fy) / 2.0)
    } else {
        (fx, fy)
    };
    let initial = Intrinsics {
        fx_px: fx,
        fy_px: fy,
        cx_px: cx,
        cy_px: cy,
        distortion: [0.0; 5],
    };
    let k_inv = inverse3(&initial.camera_matrix()).ok_or(degenerate("camera matrix"))?;
    let mut p = vec![fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, 0.0];
    for hm in &raw {
        p.extend(pose_from_homography(&k_inv, hm).ok_or(degenerate("board pose"))?);
    }

    let problem = CameraProblem {
        views,
        board_mm,
        params: *params,
    };
    levenberg_marquardt(&problem, &mut p, params.max_iterations)
        .ok_or(degenerate("camera (reprojection undefined)"))?;

    let intrinsics = problem.intrinsics(&p);
    if !(intrinsics.fx_px > 0.0 && intrinsics.fy_px > 0.0) {
        return Err(degenerate("camera (focal length not positive)"));
    }
    let mut poses = Vec::with_capacity(views.len());
    let (mut total_sq, mut total_n) = (0.0, 0usize);
    let mut r = Vec::new();
    for (v, observed) in views.iter().enumerate() {
        let pose = &p[N_INTRINSIC + 6 * v..N_INTRINSIC + 6 * v + 6];
        problem
            .view_residuals(&intrinsics, pose, observed, &mut r)
            .ok_or(degenerate("camera (board behind the camera)"))?;
        let sq: f64 = r.iter().map(|e| e * e).sum();
        total_sq += sq;
        total_n += observed.len();
        poses.push(BoardPose {
            rotation_rad: [pose[0], pose[1], pose[2]],
            translation_mm: [pose[3], pose[4], pose[5]],
            rms_px: (sq / observed.len() as f64).sqrt(),
        });
    }
    Ok(CameraFit {
        intrinsics,
        rms_px: (total_sq / total_n as f64).sqrt(),
        poses,
    })
}

/// A view [`calibrate_camera_robust`] left out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RejectedView {
    /// Its index in the views given.
    pub index: usize,
    /// Its RMS reprojection error in the fit with all views, pixels.
    pub rms_px: f64,
    /// The median view's RMS reprojection error in that fit, pixels.
    pub median_rms_px: f64,
}

/// The result of [`calibrate_camera_robust`].
#[derive(Clone, Debug, PartialEq)]
pub struct RobustCameraFit {
    /// The fit from the views kept.
    pub fit: CameraFit,
    /// Indices of the views kept, in the order given; `fit.poses[k]` is view `used[k]`'s.
    pub used: Vec<usize>,
    /// The views left out.
    pub rejected: Vec<RejectedView>,
}

/// [`calibrate_camera`], then once more without the views whose corners disagree with the
/// others (see [`CameraParams::outlier_min_rms_px`]), as long as [`MIN_VIEWS`](super::MIN_VIEWS)
/// remain.
///
/// # Errors
/// As [`calibrate_camera`].
pub fn calibrate_camera_robust(
    views: &[Vec<ImagePoint>],
    board_mm: &[[f64; 2]],
    image_size: (u32, u32),
    params: &CameraParams,
) -> Result<RobustCameraFit, CalibError> {
    let first = calibrate_camera(views, board_mm, image_size, params)?;
    let mut sorted: Vec<f64> = first.poses.iter().map(|p| p.rms_px).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let limit = params.outlier_min_rms_px.max(params.outlier_ratio * median);
    let rejected: Vec<RejectedView> = first
        .poses
        .iter()
        .enumerate()
        .filter(|(_, p)| p.rms_px > limit)
        .map(|(index, p)| RejectedView {
            index,
            rms_px: p.rms_px,
            median_rms_px: median,
        })
        .collect();
    if rejected.is_empty() || views.len() - rejected.len() < super::MIN_VIEWS {
        return Ok(RobustCameraFit {
            fit: first,
            used: (0..views.len()).collect(),
            rejected: Vec::new(),
        });
    }
    let used: Vec<usize> = (0..views.len())
        .filter(|i| rejected.iter().all(|r| r.index != *i))
        .collect();
    let kept: Vec<Vec<ImagePoint>> = used.iter().map(|&i| views[i].clone()).collect();
    let fit = calibrate_camera(&kept, board_mm, image_size, params)?;
    Ok(RobustCameraFit {
        fit,
        used,
        rejected,
    })
}

/// The board's corners in camera coordinates for a pose (used by tests and by callers who
/// want to reproject).
pub fn board_in_camera(pose: &BoardPose, board_mm: &[[f64; 2]]) -> Vec<[f64; 3]> {
    let rot = rotation_from_vector(pose.rotation_rad);
    board_mm
        .iter()
        .map(|b| {
            let p = mul3_vec(&rot, [b[0], b[1], 0.0]);
            [
                p[0] + pose.translation_mm[0],
                p[1] + pose.translation_mm[1],
                p[2] + pose.translation_mm[2],
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::board_points_mm;

    fn truth() -> Intrinsics {
        Intrinsics {
            fx_px: 820.0,
            fy_px: 790.0,
            cx_px: 330.0,
            cy_px: 250.0,
            distortion: [-0.25, 0.08, 0.001, -0.0015, -0.01],
        }
    }

    /// Board poses seen from varied angles, 600–900 mm away.
    fn poses() -> Vec<BoardPose> {
        let rotations = [
            [0.3, 0.2, 0.05],
            [-0.35, 0.1, -0.1],
            [0.1, -0.4, 0.2],
            [-0.2, -0.3, -0.15],
            [0.45, -0.1, 0.3],
            [0.0, 0.5, -0.05],
            [-0.5, 0.35, 0.1],
        ];
        rotations
            .iter()
            .enumerate()
            .map(|(i, &r)| BoardPose {
                rotation_rad: r,
                translation_mm: [
                    -100.0 + 10.0 * i as f64,
                    -70.0 + 5.0 * i as f64,
                    600.0 + 40.0 * i as f64,
                ],
                rms_px: 0.0,
            })
            .collect()
    }

    /// A deterministic pseudo-random number in `[-1, 1)`.
    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn synthetic_views(noise_px: f64) -> (Vec<Vec<ImagePoint>>, Vec<[f64; 2]>) {
        let board = board_points_mm(9, 6, 25.0);
        let camera = truth();
        let mut seed = 7;
        let views = poses()
            .iter()
            .map(|pose| {
                board_in_camera(pose, &board)
                    .into_iter()
                    .map(|pc| {
                        let p = camera.project(pc).expect("in front");
                        ImagePoint::new(
                            p.x + noise_px * noise(&mut seed),
                            p.y + noise_px * noise(&mut seed),
                        )
                    })
                    .collect()
            })
            .collect();
        (views, board)
    }

    #[test]
    fn recovers_known_intrinsics_and_distortion() {
        let (views, board) = synthetic_views(0.0);
        let fit = calibrate_camera(&views, &board, (640, 480), &CameraParams::default())
            .expect("calibrates");
        let (k, t) = (fit.intrinsics, truth());
        println!("synthetic Zhang: {k:?}, rms {:.2e} px", fit.rms_px);
        assert!(fit.rms_px < 1e-6, "rms {}", fit.rms_px);
        assert!((k.fx_px - t.fx_px).abs() < 1e-3 && (k.fy_px - t.fy_px).abs() < 1e-3);
        assert!((k.cx_px - t.cx_px).abs() < 1e-3 && (k.cy_px - t.cy_px).abs() < 1e-3);
        for (a, b) in k.distortion.iter().zip(&t.distortion) {
            assert!(
                (a - b).abs() < 1e-5,
                "{:?} vs {:?}",
                k.distortion,
                t.distortion
            );
        }
        for (p, q) in fit.poses.iter().zip(poses()) {
            for i in 0..3 {
                assert!((p.translation_mm[i] - q.translation_mm[i]).abs() < 1e-3);
                assert!((p.rotation_rad[i] - q.rotation_rad[i]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn noisy_corners_give_close_intrinsics() {
        let (views, board) = synthetic_views(0.2);
        let fit = calibrate_camera(&views, &board, (640, 480), &CameraParams::default())
            .expect("calibrates");
        let (k, t) = (fit.intrinsics, truth());
        println!(
            "synthetic Zhang, 0.2 px noise: {k:?}, rms {:.3} px",
            fit.rms_px
        );
        assert!(fit.rms_px < 0.2);
        assert!((k.fx_px / t.fx_px - 1.0).abs() < 0.01 && (k.fy_px / t.fy_px - 1.0).abs() < 0.01);
        // The tolerance for real photos: 1 % on focal lengths, 5 px on the centre.
        assert!((k.cx_px - t.cx_px).abs() < 5.0 && (k.cy_px - t.cy_px).abs() < 5.0);
    }

    #[test]
    fn two_views_are_too_few() {
        let (views, board) = synthetic_views(0.0);
        assert!(matches!(
            calibrate_camera(&views[..2], &board, (640, 480), &CameraParams::default()),
            Err(CalibError::TooFewViews {
                usable: 2,
                needed: 3,
                ..
            })
        ));
    }

    #[test]
    fn undistortion_inverts_distortion() {
        let camera = truth();
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.35, 0.25), (0.1, 0.3)] {
            let [xd, yd] = camera.distort_normalized(x, y);
            let distorted = ImagePoint::new(
                camera.fx_px * xd + camera.cx_px,
                camera.fy_px * yd + camera.cy_px,
            );
            let ideal = camera.undistort_point(distorted).expect("invertible");
            assert!((ideal.x - (camera.fx_px * x + camera.cx_px)).abs() < 1e-8);
            assert!((ideal.y - (camera.fy_px * y + camera.cy_px)).abs() < 1e-8);
        }
    }

    #[test]
    fn undistorting_without_distortion_changes_nothing() {
        let mut camera = truth();
        camera.distortion = [0.0; 5];
        let img = GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 3 + y * 5) % 256) as u8]));
        let out = undistort_image(&img, &camera);
        assert_eq!(img, out);
    }

    #[test]
    fn a_view_with_bad_corners_is_left_out() {
        let (mut views, board) = synthetic_views(0.05);
        // Corners of view 2 scrambled by ±3 px.
        let mut seed = 99;
        for p in &mut views[2] {
            p.x += 3.0 * noise(&mut seed);
            p.y += 3.0 * noise(&mut seed);
        }
        let robust = calibrate_camera_robust(&views, &board, (640, 480), &CameraParams::default())
            .expect("calibrates");
        assert_eq!(robust.rejected.len(), 1);
        assert_eq!(robust.rejected[0].index, 2);
        assert_eq!(robust.used, vec![0, 1, 3, 4, 5, 6]);
        let (k, t) = (robust.fit.intrinsics, truth());
        assert!((k.fx_px / t.fx_px - 1.0).abs() < 0.002, "{k:?}");
        assert!(robust.fit.rms_px < 0.06, "rms {}", robust.fit.rms_px);
    }

    #[test]
    fn square_pixels_can_be_imposed() {
        let board = board_points_mm(9, 6, 25.0);
        let mut camera = truth();
        camera.fy_px = camera.fx_px;
        let views: Vec<Vec<ImagePoint>> = poses()
            .iter()
            .map(|pose| {
                board_in_camera(pose, &board)
                    .into_iter()
                    .map(|pc| camera.project(pc).expect("in front"))
                    .collect()
            })
            .collect();
        let params = CameraParams {
            fix_aspect_ratio: true,
            ..CameraParams::default()
        };
        let fit = calibrate_camera(&views, &board, (640, 480), &params).expect("calibrates");
        assert_eq!(fit.intrinsics.fx_px, fit.intrinsics.fy_px);
        assert!((fit.intrinsics.fx_px - camera.fx_px).abs() < 1e-3);
        assert!(fit.rms_px < 1e-6);
    }

    #[test]
    fn focal_lengths_with_a_known_centre() {
        // OpenCV's fallback initialisation, on exact homographies of the true camera.
        let camera = truth();
        let k = camera.camera_matrix();
        let homographies: Vec<Mat3> = poses()
            .iter()
            .map(|pose| {
                let r = rotation_from_vector(pose.rotation_rad);
                let t = pose.translation_mm;
                mul3(
                    &k,
                    &[
                        [r[0][0], r[0][1], t[0]],
                        [r[1][0], r[1][1], t[1]],
                        [r[2][0], r[2][1], t[2]],
                    ],
                )
            })
            .collect();
        let (fx, fy) =
            focal_with_centre(&homographies, camera.cx_px, camera.cy_px).expect("solves");
        assert!(
            (fx - camera.fx_px).abs() < 1e-6 && (fy - camera.fy_px).abs() < 1e-6,
            "{fx} {fy}"
        );
    }

    #[test]
    fn undistortion_refuses_where_the_model_folds_back() {
        // Strong barrel distortion: r (1 + k1 r²) peaks at r = 1/√3 (x_d ≈ 0.385) and
        // nothing undistorts beyond it.
        let camera = Intrinsics {
            fx_px: 500.0,
            fy_px: 500.0,
            cx_px: 320.0,
            cy_px: 240.0,
            distortion: [-1.0, 0.0, 0.0, 0.0, 0.0],
        };
        assert!(camera
            .undistort_point(ImagePoint::new(320.0 + 500.0 * 0.3, 240.0))
            .is_some());
        assert!(camera
            .undistort_point(ImagePoint::new(320.0 + 500.0 * 0.45, 240.0))
            .is_none());
    }
}
