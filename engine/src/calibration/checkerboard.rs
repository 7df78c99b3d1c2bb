//! Automatic detection of a checkerboard's inner corners, with sub-pixel refinement.
//!
//! The method:
//! 1. Saddle points: the response `Ixy² − Ixx·Iyy` of the Hessian of the Gaussian-smoothed
//!    image is positive at an X-junction and zero along straight edges; its local maxima are
//!    the candidates.
//! 2. Each candidate is refined to sub-pixel (see [`refine_corner`]) and kept only if a circle
//!    around it crosses exactly four dark/bright boundaries lying on two straight lines through
//!    it, with enough contrast. The two lines give the board's local axes there.
//! 3. Grid topology: from a seed corner and its nearest neighbours along both axes, a grid is
//!    grown row by row and column by column. Every new corner is predicted from the two or
//!    three corners before it in its line, refined from the prediction and checked again; a
//!    side stops growing when one of its corners fails (past the board's edge only L-shaped
//!    corners remain, which the check rejects).
//! 4. A grid of exactly the pattern's size is ordered row-major (see [`BoardCorners`]).

use image::GrayImage;

use super::CalibError;
use crate::geometry::ImagePoint;

/// Settings of [`find_checkerboard`].
#[derive(Clone, Debug, PartialEq)]
pub struct DetectParams {
    /// Gaussian scales, in pixels, at which saddle points are looked for, tried in order until
    /// the board is found. Default `[2.0, 1.2, 3.5]`: squares from about 8 px to 200 px wide.
    pub response_sigmas_px: Vec<f64>,
    /// Smallest difference, in grey levels, between the dark and bright squares around a
    /// corner. Default 20.
    pub min_contrast: f32,
    /// How many of the strongest saddle points are examined at each scale. Default 600.
    pub max_candidates: usize,
    /// How many corners are tried as the seed of a grid at each scale. Default 60.
    pub max_seeds: usize,
    /// Iterations of the sub-pixel refinement at most. Default 40.
    pub subpix_max_iterations: u32,
    /// The sub-pixel refinement stops when a step is shorter than this, pixels. Default 0.001.
    pub subpix_epsilon_px: f64,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            response_sigmas_px: vec![2.0, 1.2, 3.5],
            min_contrast: 20.0,
            max_candidates: 600,
            max_seeds: 60,
            subpix_max_iterations: 40,
            subpix_epsilon_px: 0.001,
        }
    }
}

/// The inner corners of a checkerboard found in an image.
///
/// `corners` holds `cols × rows` points, row-major: `corners[i * cols + j]` is the corner in
/// row `i`, column `j`. The order is fixed by the board, not by the view:
/// - each of the `rows` rows holds `cols` corners (`cols` is the first number of a pattern
///   such as 9×6);
/// - the grid is never mirrored: turning from the direction along a row (corner 0 → 1) to
///   the direction down a column (corner 0 → `cols`) goes the way `x` turns to `y` in the
///   image (clockwise on screen);
/// - where `cols + rows` is odd (9×6), the square inside the grid next to corner 0 is a dark
///   one, which fixes the one remaining ambiguity (a half turn); otherwise corner 0 is the
///   one of the allowed orders nearest to the image's top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardCorners {
    /// Inner corners per row.
    pub cols: u32,
    /// Rows of inner corners.
    pub rows: u32,
    /// The corners, row-major, in image pixels.
    pub corners: Vec<ImagePoint>,
}

/// A float image, row-major.
#[derive(Clone)]
struct Plane {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Plane {
    fn from_gray(image: &GrayImage) -> Self {
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            data: image.as_raw().iter().map(|&v| f32::from(v)).collect(),
        }
    }

    /// Bilinear interpolation at `(x, y)`, `None` outside the image.
    fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let d = &self.data;
        let top = d[i] + fx * (d[i + 1] - d[i]);
        let bottom = d[i + self.width] + fx * (d[i + self.width + 1] - d[i + self.width]);
        Some(top + fy * (bottom - top))
    }
}

/// Separable Gaussian blur with clamped borders.
fn gaussian_blur(src: &Plane, sigma: f64) -> Plane {
    let radius = (3.0 * sigma).ceil().max(1.0) as usize;
    let taps = 2 * radius + 1;
    let mut kernel: Vec<f32> = (0..taps)
        .map(|i| {
            let d = i as f64 - radius as f64;
            (-d * d / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let (w, h) = (src.width, src.height);
    // Horizontal pass through a row padded by clamping, then a vertical pass adding whole
    // shifted rows: plain index loops, which stay fast in unoptimised builds too.
    let mut tmp = vec![0.0f32; w * h];
    let mut padded = vec![0.0f32; w + 2 * radius];
    for y in 0..h {
        let row = &src.data[y * w..(y + 1) * w];
        for (i, p) in padded.iter_mut().enumerate() {
            *p = row[i.saturating_sub(radius).min(w - 1)];
        }
        let out = &mut tmp[y * w..(y + 1) * w];
        for x in 0..w {
            let window = &padded[x..x + taps];
            let mut acc = 0.0;
            for k in 0..taps {
                acc += kernel[k] * window[k];
            }
            out[x] = acc;
        }
    }
    let mut data = vec![0.0f32; w * h];
    for y in 0..h {
        let out = &mut data[y * w..(y + 1) * w];
        for (k, &kv) in kernel.iter().enumerate() {
            let yi = (y + k).saturating_sub(radius).min(h - 1);
            let src_row = &tmp[yi * w..(yi + 1) * w];
            for x in 0..w {
                out[x] += kv * src_row[x];
            }
        }
    }
    Plane {
        width: w,
        height: h,
        data,
    }
}

/// The image prepared once for corner refinement and checks.
struct Prepared {
    /// Lightly smoothed image, for the circle checks and square colours.
    smooth: Plane,
    /// Horizontal gradient of `smooth` (central differences).
    gx: Plane,
    /// Vertical gradient of `smooth`.
    gy: Plane,
}

/// Gaussian scale of the light smoothing behind the gradients, pixels.
const SMOOTH_SIGMA_PX: f64 = 0.8;

impl Prepared {
    fn new(image: &GrayImage) -> Self {
        let smooth = gaussian_blur(&Plane::from_gray(image), SMOOTH_SIGMA_PX);
        let (w, h) = (smooth.width, smooth.height);
        let mut gx = vec![0.0f32; w * h];
        let mut gy = vec![0.0f32; w * h];
        for y in 1..h.saturating_sub(1) {
            for x in 1..w - 1 {
                let i = y * w + x;
                gx[i] = 0.5 * (smooth.data[i + 1] - smooth.data[i - 1]);
                gy[i] = 0.5 * (smooth.data[i + w] - smooth.data[i - w]);
            }
        }
        Self {
            gx: Plane {
                width: w,
                height: h,
                data: gx,
            },
            gy: Plane {
                width: w,
                height: h,
                data: gy,
            },
            smooth,
        }
    }
}

/// Refines a corner estimate by the gradient-orthogonality iteration of OpenCV's
/// `cornerSubPix`: at the true corner `q`, every image gradient `g` at a point `p` nearby is
/// orthogonal to `p − q`, so `q` solves `Σ w g gᵀ q = Σ w g gᵀ p` (Gaussian weights `w` in a
/// square window of half-size `half_window_px` centred on the current estimate).
///
/// Returns `None` when the window leaves the image or holds no corner (the system is singular
/// along a straight edge or in a flat area).
fn refine_corner(
    prep: &Prepared,
    start: [f64; 2],
    half_window_px: i64,
    max_iterations: u32,
    epsilon_px: f64,
) -> Option<[f64; 2]> {
    let (w, h) = (prep.gx.width as i64, prep.gx.height as i64);
    let sigma = 0.6 * half_window_px as f64;
    let inv_two_sigma2 = 1.0 / (2.0 * sigma * sigma);
    let mut q = start;
    for _ in 0..max_iterations.max(1) {
        if !(q[0].is_finite() && q[1].is_finite()) {
            return None;
        }
        let (cx, cy) = (q[0].round() as i64, q[1].round() as i64);
        if cx - half_window_px < 1
            || cy - half_window_px < 1
            || cx + half_window_px >= w - 1
            || cy + half_window_px >= h - 1
        {
            return None;
        }
        // The Gaussian weight is separable: one exponential per column and per row.
        let span = (2 * half_window_px + 1) as usize;
        let x0 = cx - half_window_px;
        let y0 = cy - half_window_px;
        let wx: Vec<f64> = (0..span)
            .map(|k| {
                let d = (x0 + k as i64) as f64 - q[0];
                (-d * d * inv_two_sigma2).exp()
            })
            .collect();
        let wy: Vec<f64> = (0..span)
            .map(|k| {
                let d = (y0 + k as i64) as f64 - q[1];
                (-d * d * inv_two_sigma2).exp()
            })
            .collect();
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let width = prep.gx.width;
        for (ky, &wgt_y) in wy.iter().enumerate() {
            let y = (y0 as usize + ky) as f64;
            let start = (y0 as usize + ky) * width + x0 as usize;
            let gx_row = &prep.gx.data[start..start + span];
            let gy_row = &prep.gy.data[start..start + span];
            for kx in 0..span {
                let x = (x0 as usize + kx) as f64;
                let wgt = wgt_y * wx[kx];
                let gx = f64::from(gx_row[kx]);
                let gy = f64::from(gy_row[kx]);
                let (gxx, gxy, gyy) = (wgt * gx * gx, wgt * gx * gy, wgt * gy * gy);
                a11 += gxx;
                a12 += gxy;
                a22 += gyy;
                b1 += gxx * x + gxy * y;
                b2 += gxy * x + gyy * y;
            }
        }
        let det = a11 * a22 - a12 * a12;
        let trace = a11 + a22;
        // Both eigenvalues of the structure tensor must be well away from zero.
        if trace.is_nan() || trace <= 0.0 || det < 0.01 * trace * trace {
            return None;
        }
        let next = [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det];
        let step = (next[0] - q[0]).hypot(next[1] - q[1]);
        q = next;
        if step < epsilon_px {
            break;
        }
    }
    Some(q)
}

/// Shape of a checked X-junction.
#[derive(Clone, Copy, Debug)]
struct CornerShape {
    /// Directions of the two edge lines through the corner, radians in `[0, π)`.
    edge_angles: [f64; 2],
}

/// Samples on the check circle.
const CIRCLE_SAMPLES: usize = 64;
/// Largest deviation of two opposite boundary crossings from a straight line, radians.
const MAX_BEND_RAD: f64 = 0.35;
/// Narrowest sector between two boundaries, radians.
const MIN_SECTOR_RAD: f64 = 0.3;

/// Angle difference wrapped to `(-π, π]`.
fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut d = a.rem_euclid(two_pi);
    if d > std::f64::consts::PI {
        d -= two_pi;
    }
    d
}

/// Distance between two line directions (angles modulo π), radians in `[0, π/2]`.
fn line_angle_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

/// Checks that the circle of `radius_px` around `q` crosses exactly four dark/bright
/// boundaries, in opposite pairs (two straight edges through `q`), with `min_contrast`.
fn corner_shape(
    smooth: &Plane,
    q: [f64; 2],
    radius_px: f64,
    min_contrast: f32,
) -> Option<CornerShape> {
    let mut samples = [0.0f32; CIRCLE_SAMPLES];
    let step = std::f64::consts::TAU / CIRCLE_SAMPLES as f64;
    for (k, s) in samples.iter_mut().enumerate() {
        let (sin, cos) = (k as f64 * step).sin_cos();
        *s = smooth.bilinear(q[0] + radius_px * cos, q[1] + radius_px * sin)?;
    }
    let max = samples.iter().copied().fold(f32::MIN, f32::max);
    let min = samples.iter().copied().fold(f32::MAX, f32::min);
    if max - min < min_contrast {
        return None;
    }
    let threshold = 0.5 * (max + min);
    let mut crossings = [0.0f64; 4];
    let mut count = 0;
    for k in 0..CIRCLE_SAMPLES {
        let (a, b) = (samples[k], samples[(k + 1) % CIRCLE_SAMPLES]);
        if (a > threshold) != (b > threshold) {
            if count == 4 {
                return None;
            }
            let frac = f64::from((threshold - a) / (b - a));
            crossings[count] = (k as f64 + frac) * step;
            count += 1;
        }
    }
    if count != 4 {
        return None;
    }
    for i in 0..4 {
        let arc = (crossings[(i + 1) % 4] - crossings[i]).rem_euclid(std::f64::consts::TAU);
        if arc < MIN_SECTOR_RAD {
            return None;
        }
    }
    // Mean brightness of the bright and the dark sectors.
    let (mut bright, mut n_bright, mut dark, mut n_dark) = (0.0f32, 0, 0.0f32, 0);
    for &s in &samples {
        if s > threshold {
            bright += s;
            n_bright += 1;
        } else {
            dark += s;
            n_dark += 1;
        }
    }
    if n_bright == 0
        || n_dark == 0
        || bright / (n_bright as f32) - dark / (n_dark as f32) < min_contrast
    {
        return None;
    }
    let pi = std::f64::consts::PI;
    let mut edge_angles = [0.0; 2];
    for (i, angle) in edge_angles.iter_mut().enumerate() {
        let (a, b) = (crossings[i], crossings[i + 2]);
        let bend = wrap_pi(b - a - pi);
        if bend.abs() > MAX_BEND_RAD {
            return None;
        }
        *angle = (a + 0.5 * bend).rem_euclid(pi);
    }
    Some(CornerShape { edge_angles })
}

/// A corner candidate that passed the checks.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    p: [f64; 2],
    shape: CornerShape,
}

/// Saddle-point candidates at scale `sigma`, strongest first.
fn saddle_candidates(
    image: &GrayImage,
    prep: &Prepared,
    sigma: f64,
    params: &DetectParams,
) -> Vec<Candidate> {
    let blurred = gaussian_blur(&Plane::from_gray(image), sigma);
    let (w, h) = (blurred.width, blurred.height);
    let mut response = vec![0.0f32; w * h];
    let mut max_response = 0.0f32;
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let d = &blurred.data;
            let ixx = d[i + 1] - 2.0 * d[i] + d[i - 1];
            let iyy = d[i + w] - 2.0 * d[i] + d[i - w];
            let ixy = 0.25 * (d[i + w + 1] - d[i + w - 1] - d[i - w + 1] + d[i - w - 1]);
            let r = ixy * ixy - ixx * iyy;
            if r > 0.0 {
                response[i] = r;
                max_response = max_response.max(r);
            }
        }
    }
    if max_response <= 0.0 {
        return Vec::new();
    }
    // Contrast 20 grey levels against 255 gives a response (20/255)² of the strongest.
    let floor = 1e-3 * max_response;
    let nms = (sigma.round() as usize).max(2);
    let mut peaks: Vec<(f32, usize, usize)> = Vec::new();
    for y in nms..h.saturating_sub(nms) {
        for x in nms..w.saturating_sub(nms) {
            let r = response[y * w + x];
            if r < floor {
                continue;
            }
            let mut is_peak = true;
            'window: for yy in (y - nms)..=(y + nms) {
                for xx in (x - nms)..=(x + nms) {
                    let other = response[yy * w + xx];
                    let earlier = (yy, xx) < (y, x);
                    if other > r || (earlier && other == r) {
                        is_peak = false;
                        break 'window;
                    }
                }
            }
            if is_peak {
                peaks.push((r, x, y));
            }
        }
    }
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
    peaks.truncate(params.max_candidates);

    let half = (2.0 * sigma).round().max(3.0) as i64;
    let radius = (2.5 * sigma).max(3.0);
    let mut found: Vec<Candidate> = Vec::new();
    for &(_, x, y) in &peaks {
        let start = [x as f64, y as f64];
        let Some(p) = refine_corner(
            prep,
            start,
            half,
            params.subpix_max_iterations,
            params.subpix_epsilon_px,
        ) else {
            continue;
        };
        if (p[0] - start[0]).hypot(p[1] - start[1]) > 2.0 * sigma + 1.0 {
            continue;
        }
        if found
            .iter()
            .any(|c| (c.p[0] - p[0]).hypot(c.p[1] - p[1]) < 2.0)
        {
            continue;
        }
        if let Some(shape) = corner_shape(&prep.smooth, p, radius, params.min_contrast) {
            found.push(Candidate { p, shape });
        }
    }
    found
}

/// A rectangular grid of corners being grown, row-major.
#[derive(Clone, Debug)]
struct Grid {
    rows: usize,
    cols: usize,
    pts: Vec<[f64; 2]>,
}

#[derive(Clone, Copy, Debug)]
enum Side {
    Right,
    Left,
    Down,
    Up,
}

impl Grid {
    fn at(&self, i: usize, j: usize) -> [f64; 2] {
        self.pts[i * self.cols + j]
    }

    /// How many lines end on `side`, and how long each is.
    fn lines(&self, side: Side) -> (usize, usize) {
        match side {
            Side::Right | Side::Left => (self.rows, self.cols),
            Side::Down | Side::Up => (self.cols, self.rows),
        }
    }

    /// Point `depth` steps in from `side` on line `k`.
    fn line_point(&self, side: Side, k: usize, depth: usize) -> [f64; 2] {
        match side {
            Side::Right => self.at(k, self.cols - 1 - depth),
            Side::Left => self.at(k, depth),
            Side::Down => self.at(self.rows - 1 - depth, k),
            Side::Up => self.at(depth, k),
        }
    }

    /// The grid with `new` (one point per line) added on `side`.
    fn extended(&self, side: Side, new: &[[f64; 2]]) -> Grid {
        let mut pts = Vec::with_capacity(self.pts.len() + new.len());
        match side {
            Side::Right | Side::Left => {
                for (row, &extra) in self.pts.chunks_exact(self.cols).zip(new) {
                    if let Side::Left = side {
                        pts.push(extra);
                        pts.extend_from_slice(row);
                    } else {
                        pts.extend_from_slice(row);
                        pts.push(extra);
                    }
                }
                Grid {
                    rows: self.rows,
                    cols: self.cols + 1,
                    pts,
                }
            }
            Side::Down => {
                pts.extend_from_slice(&self.pts);
                pts.extend_from_slice(new);
                Grid {
                    rows: self.rows + 1,
                    cols: self.cols,
                    pts,
                }
            }
            Side::Up => {
                pts.extend_from_slice(new);
                pts.extend_from_slice(&self.pts);
                Grid {
                    rows: self.rows + 1,
                    cols: self.cols,
                    pts,
                }
            }
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Refinement window for corners `spacing_px` apart: large enough to be accurate, small
/// enough to hold no other corner.
fn half_window_for(spacing_px: f64) -> i64 {
    (0.3 * spacing_px).round().clamp(2.0, 12.0) as i64
}

/// Looks for a checked corner near `predicted`, where corners are about `spacing_px` apart.
fn corner_near(
    prep: &Prepared,
    predicted: [f64; 2],
    spacing_px: f64,
    params: &DetectParams,
) -> Option<[f64; 2]> {
    let p = refine_corner(
        prep,
        predicted,
        half_window_for(spacing_px),
        params.subpix_max_iterations,
        params.subpix_epsilon_px,
    )?;
    if dist(p, predicted) > 0.35 * spacing_px {
        return None;
    }
    corner_shape(
        &prep.smooth,
        p,
        (0.3 * spacing_px).max(2.5),
        params.min_contrast,
    )?;
    Some(p)
}

/// Tries to add one line of corners on `side`; `None` when any corner of it is missing.
fn try_extend(grid: &Grid, side: Side, prep: &Prepared, params: &DetectParams) -> Option<Grid> {
    let (count, length) = grid.lines(side);
    let mut new = Vec::with_capacity(count);
    for k in 0..count {
        let p1 = grid.line_point(side, k, 0);
        let p2 = grid.line_point(side, k, 1);
        let predicted = if length >= 3 {
            let p3 = grid.line_point(side, k, 2);
            [
                3.0 * p1[0] - 3.0 * p2[0] + p3[0],
                3.0 * p1[1] - 3.0 * p2[1] + p3[1],
            ]
        } else {
            [2.0 * p1[0] - p2[0], 2.0 * p1[1] - p2[1]]
        };
        let along = dist(p1, p2);
        let across = [k.checked_sub(1), Some(k + 1).filter(|&n| n < count)]
            .into_iter()
            .flatten()
            .map(|n| dist(p1, grid.line_point(side, n, 0)))
            .fold(f64::INFINITY, f64::min);
        let spacing = along.min(across).min(dist(p1, predicted));
        if spacing.is_nan() || spacing <= 3.0 {
            return None;
        }
        let p = corner_near(prep, predicted, spacing, params)?;
        if new.iter().any(|&q| dist(p, q) < 0.5 * spacing) {
            return None;
        }
        new.push(p);
    }
    Some(grid.extended(side, &new))
}

/// The nearest candidate to `seed` along the line direction `angle` (either way) that shares
/// that edge line, if any.
fn neighbour_along(
    seed: &Candidate,
    angle: f64,
    candidates: &[Candidate],
    min_dist_px: f64,
) -> Option<[f64; 2]> {
    const MAX_OFF_LINE_RAD: f64 = 0.3;
    let mut best: Option<([f64; 2], f64)> = None;
    for c in candidates {
        let d = dist(seed.p, c.p);
        if d < min_dist_px {
            continue;
        }
        let dir = (c.p[1] - seed.p[1]).atan2(c.p[0] - seed.p[0]);
        if line_angle_distance(dir, angle) > MAX_OFF_LINE_RAD {
            continue;
        }
        if !c
            .shape
            .edge_angles
            .iter()
            .any(|&a| line_angle_distance(a, angle) < MAX_OFF_LINE_RAD)
        {
            continue;
        }
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((c.p, d));
        }
    }
    best.map(|(p, _)| p)
}

/// What growing a grid from a seed gave.
enum Growth {
    /// No grid could start at the seed.
    NoStart,
    /// A grid that is not the pattern's size (too small or too large).
    Misfit(Grid),
    /// A grid of the pattern's size (either way round).
    Fit(Grid),
}

/// Grows a grid from `seed` until no side can grow, or until it is larger than the pattern.
fn grow_from(
    seed: &Candidate,
    candidates: &[Candidate],
    cols: usize,
    rows: usize,
    min_dist_px: f64,
    prep: &Prepared,
    params: &DetectParams,
) -> Growth {
    let [a, b] = seed.shape.edge_angles;
    let (Some(pu), Some(pv)) = (
        neighbour_along(seed, a, candidates, min_dist_px),
        neighbour_along(seed, b, candidates, min_dist_px),
    ) else {
        return Growth::NoStart;
    };
    let (du, dv) = (dist(seed.p, pu), dist(seed.p, pv));
    if du > 3.0 * dv || dv > 3.0 * du {
        return Growth::NoStart;
    }
    let predicted = [pu[0] + pv[0] - seed.p[0], pu[1] + pv[1] - seed.p[1]];
    let Some(diagonal) = corner_near(prep, predicted, du.min(dv), params) else {
        return Growth::NoStart;
    };
    let mut grid = Grid {
        rows: 2,
        cols: 2,
        pts: vec![seed.p, pu, pv, diagonal],
    };
    let (long, short) = (cols.max(rows), cols.min(rows));
    loop {
        let mut grew = false;
        for side in [Side::Right, Side::Left, Side::Down, Side::Up] {
            if let Some(bigger) = try_extend(&grid, side, prep, params) {
                grid = bigger;
                grew = true;
                if grid.rows.max(grid.cols) > long || grid.rows.min(grid.cols) > short {
                    return Growth::Misfit(grid);
                }
            }
        }
        if !grew {
            break;
        }
    }
    let fits = (grid.rows == rows && grid.cols == cols) || (grid.rows == cols && grid.cols == rows);
    if fits {
        Growth::Fit(grid)
    } else {
        Growth::Misfit(grid)
    }
}

/// Refines every corner again, with a window sized by its distance to its neighbours.
fn final_refinement(grid: &mut Grid, prep: &Prepared, params: &DetectParams) {
    let original = grid.clone();
    for i in 0..grid.rows {
        for j in 0..grid.cols {
            let p = original.at(i, j);
            let neighbours = [
                (i.checked_sub(1), Some(j)),
                (Some(i + 1).filter(|&n| n < grid.rows), Some(j)),
                (Some(i), j.checked_sub(1)),
                (Some(i), Some(j + 1).filter(|&n| n < grid.cols)),
            ];
            let spacing = neighbours
                .iter()
                .filter_map(|&(a, b)| Some(dist(p, original.at(a?, b?))))
                .fold(f64::INFINITY, f64::min);
            if let Some(q) = refine_corner(
                prep,
                p,
                half_window_for(spacing),
                params.subpix_max_iterations,
                params.subpix_epsilon_px,
            ) {
                if dist(p, q) < 0.25 * spacing {
                    grid.pts[i * grid.cols + j] = q;
                }
            }
        }
    }
}

/// Puts the grid in the board's canonical order (see [`BoardCorners`]).
fn canonical_order(grid: &Grid, cols: usize, rows: usize, prep: &Prepared) -> Vec<[f64; 2]> {
    let mut best: Option<(Vec<[f64; 2]>, f64)> = None;
    for transpose in [false, true] {
        for flip_rows in [false, true] {
            for flip_cols in [false, true] {
                let (r, c) = if transpose {
                    (grid.cols, grid.rows)
                } else {
                    (grid.rows, grid.cols)
                };
                if r != rows || c != cols {
                    continue;
                }
                let pts: Vec<[f64; 2]> = (0..r)
                    .flat_map(|i| (0..c).map(move |j| (i, j)))
                    .map(|(i, j)| {
                        let i = if flip_rows { r - 1 - i } else { i };
                        let j = if flip_cols { c - 1 - j } else { j };
                        if transpose {
                            grid.at(j, i)
                        } else {
                            grid.at(i, j)
                        }
                    })
                    .collect();
                let at = |i: usize, j: usize| pts[i * c + j];
                let along_row = [at(0, c - 1)[0] - at(0, 0)[0], at(0, c - 1)[1] - at(0, 0)[1]];
                let down_col = [at(r - 1, 0)[0] - at(0, 0)[0], at(r - 1, 0)[1] - at(0, 0)[1]];
                if along_row[0] * down_col[1] - along_row[1] * down_col[0] <= 0.0 {
                    continue;
                }
                if (cols + rows) % 2 == 1 {
                    let cell = |i: usize, j: usize| {
                        let ps = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
                        let x = ps.iter().map(|p| p[0]).sum::<f64>() / 4.0;
                        let y = ps.iter().map(|p| p[1]).sum::<f64>() / 4.0;
                        prep.smooth.bilinear(x, y).unwrap_or(0.0)
                    };
                    // How much darker a cell is than the cells beside it (always of the other
                    // colour): local, so an illumination gradient across the board does not
                    // matter.
                    let darkness = |i: usize, j: usize| {
                        let beside = [
                            (i.checked_sub(1), Some(j)),
                            (Some(i + 1).filter(|&n| n + 1 < r), Some(j)),
                            (Some(i), j.checked_sub(1)),
                            (Some(i), Some(j + 1).filter(|&n| n + 1 < c)),
                        ];
                        let (sum, n) = beside
                            .iter()
                            .filter_map(|&(a, b)| Some(cell(a?, b?)))
                            .fold((0.0, 0), |(s, n), v| (s + v, n + 1));
                        if n == 0 {
                            0.0
                        } else {
                            sum / n as f32 - cell(i, j)
                        }
                    };
                    if darkness(0, 0) < darkness(r - 2, c - 2) {
                        continue;
                    }
                }
                let key = at(0, 0)[0] + at(0, 0)[1];
                if best.as_ref().is_none_or(|(_, k)| key < *k) {
                    best = Some((pts, key));
                }
            }
        }
    }
    best.map(|(p, _)| p).unwrap_or_else(|| grid.pts.clone())
}

/// Finds the inner corners of a checkerboard with `inner_corners = (cols, rows)` inner
/// corners (9×6 for OpenCV's sample board) in `image`, refined to sub-pixel and ordered as
/// [`BoardCorners`] says.
///
/// # Errors
/// [`CalibError::InvalidPattern`] for fewer than 2 corners either way;
/// [`CalibError::BoardNotFound`] when no grid of that size is found.
///
/// # Example
/// ```
/// use image::{GrayImage, Luma};
/// use sagitta_engine::calibration::{find_checkerboard, DetectParams};
///
/// // 5×4 squares of 20 px from (40, 40), so 4×3 inner corners; a white margin, grey beyond.
/// let image = GrayImage::from_fn(200, 160, |x, y| {
///     let (a, b) = ((x as i32 - 40).div_euclid(20), (y as i32 - 40).div_euclid(20));
///     let shade = if (0..5).contains(&a) && (0..4).contains(&b) {
///         if (a + b) % 2 == 0 { 30 } else { 220 }
///     } else if (-1..6).contains(&a) && (-1..5).contains(&b) {
///         220
///     } else {
///         120
///     };
///     Luma([shade])
/// });
/// let board = find_checkerboard(&image, (4, 3), &DetectParams::default())?;
/// // Pixel centres are integers, so the first corner is between pixels 59 and 60.
/// let first = board.corners[0];
/// assert!((first.x - 59.5).abs() < 0.05 && (first.y - 59.5).abs() < 0.05);
/// assert_eq!(board.corners.len(), 12);
/// # Ok::<(), sagitta_engine::calibration::CalibError>(())
/// ```
pub fn find_checkerboard(
    image: &GrayImage,
    inner_corners: (u32, u32),
    params: &DetectParams,
) -> Result<BoardCorners, CalibError> {
    let (cols, rows) = inner_corners;
    if cols < 2 || rows < 2 {
        return Err(CalibError::InvalidPattern { cols, rows });
    }
    let not_found = CalibError::BoardNotFound { cols, rows };
    if image.width() < 16 || image.height() < 16 {
        return Err(not_found);
    }
    let prep = Prepared::new(image);
    for &sigma in &params.response_sigmas_px {
        let candidates = saddle_candidates(image, &prep, sigma, params);
        let min_dist = (2.5 * sigma).max(4.0);
        // A misfit grid would grow again from any of its corners: those are not tried as seeds.
        let mut spent = vec![false; candidates.len()];
        let mut tried = 0;
        for (index, seed) in candidates.iter().enumerate() {
            if tried >= params.max_seeds {
                break;
            }
            if spent[index] {
                continue;
            }
            tried += 1;
            match grow_from(
                seed,
                &candidates,
                cols as usize,
                rows as usize,
                min_dist,
                &prep,
                params,
            ) {
                Growth::NoStart => {}
                Growth::Misfit(grid) => {
                    for (c, used) in candidates.iter().zip(spent.iter_mut()) {
                        if grid.pts.iter().any(|&p| dist(p, c.p) < 1.5) {
                            *used = true;
                        }
                    }
                }
                Growth::Fit(mut grid) => {
                    final_refinement(&mut grid, &prep, params);
                    let corners = canonical_order(&grid, cols as usize, rows as usize, &prep)
                        .into_iter()
                        .map(|p| ImagePoint::new(p[0], p[1]))
                        .collect();
                    return Ok(BoardCorners {
                        cols,
                        rows,
                        corners,
                    });
                }
            }
        }
    }
    Err(not_found)
}

/// Refines corner estimates in place by the gradient-orthogonality iteration (as OpenCV's
/// `cornerSubPix`), in a square window of half-size `half_window_px`; a corner that cannot be
/// refined (flat area, straight edge, too near the border) is left as it was. Returns how many
/// were refined.
pub fn refine_corners_subpix(
    image: &GrayImage,
    corners: &mut [ImagePoint],
    half_window_px: u32,
    params: &DetectParams,
) -> usize {
    if image.width() < 3 || image.height() < 3 {
        return 0;
    }
    let prep = Prepared::new(image);
    let mut refined = 0;
    for c in corners.iter_mut() {
        if let Some(q) = refine_corner(
            &prep,
            [c.x, c.y],
            i64::from(half_window_px.max(1)),
            params.subpix_max_iterations,
            params.subpix_epsilon_px,
        ) {
            *c = ImagePoint::new(q[0], q[1]);
            refined += 1;
        }
    }
    refined
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::calibration::homography::Homography;

    /// Renders a `cols`×`rows`-inner-corner board (squares `square` units, a white margin of
    /// one square, grey background) under `image_from_plane`, anti-aliased by `ss`×`ss`
    /// supersampling. The square inside the grid next to corner 0 is dark.
    /// The grey level of a board with `cols`×`rows` inner corners and squares `square` units
    /// wide at the point `p` of its plane: dark 30, bright 225, a bright margin one square
    /// wide, grey 110 beyond. The square inside the grid next to corner 0 is dark.
    pub(crate) fn board_shade(p: [f64; 2], cols: u32, rows: u32, square: f64) -> f64 {
        let (c, r) = (f64::from(cols), f64::from(rows));
        let (a, b) = ((p[0] / square).floor(), (p[1] / square).floor());
        let on_squares = a >= -1.0 && a <= c - 1.0 && b >= -1.0 && b <= r - 1.0;
        let on_margin = a >= -2.0 && a <= c && b >= -2.0 && b <= r;
        if on_squares {
            if (a + b).rem_euclid(2.0) == 0.0 {
                30.0
            } else {
                225.0
            }
        } else if on_margin {
            225.0
        } else {
            110.0
        }
    }

    /// Renders a board (see [`board_shade`]) under `image_from_plane`, anti-aliased by
    /// `ss`×`ss` supersampling of each pixel.
    pub(crate) fn render_board(
        width: u32,
        height: u32,
        cols: u32,
        rows: u32,
        square: f64,
        image_from_plane: &Homography,
        ss: u32,
    ) -> GrayImage {
        let plane_from_image = image_from_plane.inverse().expect("invertible");
        let mut img = GrayImage::new(width, height);
        let step = 1.0 / f64::from(ss);
        for y in 0..height {
            for x in 0..width {
                let mut acc = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let px = f64::from(x) - 0.5 + (f64::from(sx) + 0.5) * step;
                        let py = f64::from(y) - 0.5 + (f64::from(sy) + 0.5) * step;
                        acc += plane_from_image
                            .apply([px, py])
                            .map_or(110.0, |p| board_shade(p, cols, rows, square));
                    }
                }
                img.put_pixel(
                    x,
                    y,
                    image::Luma([(acc / f64::from(ss * ss)).round() as u8]),
                );
            }
        }
        img
    }

    fn tilted_view() -> Homography {
        // A 9×6 board of 30 mm squares, seen obliquely and rotated a little.
        let (s, c) = 0.2f64.sin_cos();
        Homography::new([
            [1.1 * c, -1.1 * s, 180.0],
            [0.9 * s, 1.0 * c, 120.0],
            [4e-4, -2e-4, 1.0],
        ])
    }

    #[test]
    fn finds_a_rendered_board_to_a_tenth_of_a_pixel() {
        let h = tilted_view();
        let img = render_board(640, 480, 9, 6, 30.0, &h, 4);
        let found = find_checkerboard(&img, (9, 6), &DetectParams::default()).expect("board found");
        let truth = crate::calibration::board_points_mm(9, 6, 30.0);
        let mut sum_sq = 0.0;
        for (p, t) in found.corners.iter().zip(&truth) {
            let q = h.apply(*t).expect("finite");
            sum_sq += (p.x - q[0]).powi(2) + (p.y - q[1]).powi(2);
        }
        let rms = (sum_sq / truth.len() as f64).sqrt();
        println!("rendered board: corner RMS error {rms:.4} px");
        assert!(rms < 0.1, "RMS {rms} px");
    }

    #[test]
    fn order_follows_the_board_not_the_view() {
        // The same board turned upside down in the image: corner 0 is still the corner next to
        // the board's dark corner square, so the order is the board's.
        let base = tilted_view();
        let (w, h) = (8.0 * 30.0, 5.0 * 30.0);
        // Plane half-turn about the board centre: (x, y) -> (w - x, h - y).
        let half_turn = [[-1.0, 0.0, w], [0.0, -1.0, h], [0.0, 0.0, 1.0]];
        let turned = Homography::new(crate::calibration::linalg::mul3(&base.matrix, &half_turn));
        let img = render_board(640, 480, 9, 6, 30.0, &turned, 2);
        let found = find_checkerboard(&img, (9, 6), &DetectParams::default()).expect("board found");
        let truth = crate::calibration::board_points_mm(9, 6, 30.0);
        for (p, t) in found.corners.iter().zip(&truth) {
            let q = turned.apply(*t).expect("finite");
            assert!((p.x - q[0]).hypot(p.y - q[1]) < 0.5, "corner order differs");
        }
    }

    #[test]
    fn a_flat_image_has_no_board() {
        let img = GrayImage::from_pixel(320, 240, image::Luma([128]));
        assert!(matches!(
            find_checkerboard(&img, (9, 6), &DetectParams::default()),
            Err(CalibError::BoardNotFound { cols: 9, rows: 6 })
        ));
    }

    #[test]
    fn the_wrong_pattern_size_is_not_found() {
        let img = render_board(640, 480, 9, 6, 30.0, &tilted_view(), 2);
        assert!(find_checkerboard(&img, (7, 5), &DetectParams::default()).is_err());
        assert!(find_checkerboard(&img, (10, 6), &DetectParams::default()).is_err());
    }

    /// A deterministic pseudo-random number in `[-1, 1)`.
    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Blurs by `blur_sigma_px` (none at 0), adds uniform noise of `noise_amp` grey levels and
    /// maps the grey levels linearly so that 30 → `dark` and 225 → `bright`.
    fn degrade(
        img: &GrayImage,
        blur_sigma_px: f64,
        noise_amp: f64,
        dark: f64,
        bright: f64,
    ) -> GrayImage {
        let plane = Plane::from_gray(img);
        let plane = if blur_sigma_px > 0.0 {
            gaussian_blur(&plane, blur_sigma_px)
        } else {
            plane
        };
        let mut seed = 11;
        let data = plane
            .data
            .iter()
            .map(|&v| {
                let v = dark + (f64::from(v) - 30.0) * (bright - dark) / 195.0;
                (v + noise_amp * noise(&mut seed)).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GrayImage::from_raw(img.width(), img.height(), data).expect("size")
    }

    /// RMS distance of the found corners to the truth (`image_from_plane` of the board).
    fn corner_rms(found: &BoardCorners, truth: impl Fn([f64; 2]) -> [f64; 2], square: f64) -> f64 {
        let pts = crate::calibration::board_points_mm(found.cols, found.rows, square);
        let sum_sq: f64 = found
            .corners
            .iter()
            .zip(&pts)
            .map(|(p, t)| {
                let q = truth(*t);
                (p.x - q[0]).powi(2) + (p.y - q[1]).powi(2)
            })
            .sum();
        (sum_sq / pts.len() as f64).sqrt()
    }

    #[test]
    fn survives_noise_blur_and_low_contrast() {
        let h = tilted_view();
        let clean = render_board(640, 480, 9, 6, 30.0, &h, 2);
        for (blur, noise_amp, dark, bright, max_rms) in [
            (1.5, 8.0, 30.0, 225.0, 0.15),
            (0.0, 4.0, 100.0, 150.0, 0.15),
            (2.5, 3.0, 60.0, 200.0, 0.15),
        ] {
            let img = degrade(&clean, blur, noise_amp, dark, bright);
            let found =
                find_checkerboard(&img, (9, 6), &DetectParams::default()).unwrap_or_else(|e| {
                    panic!("blur {blur}, noise {noise_amp}, contrast {dark}-{bright}: {e}")
                });
            let rms = corner_rms(&found, |t| h.apply(t).expect("finite"), 30.0);
            println!("blur {blur} px, noise ±{noise_amp}, grey {dark}-{bright}: RMS {rms:.3} px");
            assert!(rms < max_rms, "RMS {rms}");
        }
    }

    #[test]
    fn finds_small_and_steeply_tilted_boards() {
        // Squares about 11 px wide.
        let small = Homography::new([[0.95, 0.1, 200.0], [-0.08, 0.9, 150.0], [2e-4, 1e-4, 1.0]]);
        // A board tilted away sharply: squares shrink from 66 px to 16 px wide across it.
        let steep = Homography::new([[2.2, 0.0, 100.0], [0.3, 1.6, 80.0], [3.5e-3, 0.0, 1.0]]);
        for (name, hom, square) in [("small", small, 12.0), ("steep", steep, 30.0)] {
            let img = render_board(640, 480, 9, 6, square, &hom, 6);
            let found = find_checkerboard(&img, (9, 6), &DetectParams::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let rms = corner_rms(&found, |t| hom.apply(t).expect("finite"), square);
            println!("{name} board: RMS {rms:.3} px");
            assert!(rms < 0.1, "{name}: RMS {rms}");
        }
    }

    #[test]
    fn ignores_a_cluttered_background() {
        // Dark and bright rectangles all over the background, some touching the board margin.
        let h = tilted_view();
        let mut img = render_board(640, 480, 9, 6, 30.0, &h, 2);
        let plane_from_image = h.inverse().expect("invertible");
        let mut seed = 5;
        let mut rects = Vec::new();
        for _ in 0..60 {
            let x = (320.0 + 320.0 * noise(&mut seed)) as i64;
            let y = (240.0 + 240.0 * noise(&mut seed)) as i64;
            let w = (25.0 + 20.0 * noise(&mut seed)) as i64;
            let hgt = (25.0 + 20.0 * noise(&mut seed)) as i64;
            let v = if noise(&mut seed) > 0.0 { 20u8 } else { 240u8 };
            rects.push((x, y, w, hgt, v));
        }
        for (px, py, pixel) in img.enumerate_pixels_mut() {
            let p = plane_from_image
                .apply([f64::from(px), f64::from(py)])
                .expect("finite");
            // Leave the board and its margin as they are.
            if p[0] > -70.0 && p[0] < 8.0 * 30.0 + 70.0 && p[1] > -70.0 && p[1] < 5.0 * 30.0 + 70.0
            {
                continue;
            }
            for &(x, y, w, hgt, v) in &rects {
                if (x..x + w).contains(&i64::from(px)) && (y..y + hgt).contains(&i64::from(py)) {
                    pixel.0[0] = v;
                }
            }
        }
        let found = find_checkerboard(&img, (9, 6), &DetectParams::default()).expect("board found");
        let rms = corner_rms(&found, |t| h.apply(t).expect("finite"), 30.0);
        println!("cluttered background: RMS {rms:.3} px");
        assert!(rms < 0.1, "RMS {rms}");
    }

    #[test]
    fn order_survives_an_illumination_gradient() {
        // Light falls off tenfold from the board's left edge (x ≈ 190) to its right edge
        // (x ≈ 380), so the dark squares on the left are brighter than the bright squares on
        // the right: comparing the first and last cells directly would turn the order round.
        let h = tilted_view();
        let mut img = render_board(640, 480, 9, 6, 30.0, &h, 2);
        for (x, _, p) in img.enumerate_pixels_mut() {
            let gain = 0.85 * (-(f64::from(x) - 190.0) * 10f64.ln() / 190.0).exp();
            p.0[0] = (f64::from(p.0[0]) * gain).round().clamp(0.0, 255.0) as u8;
        }
        let params = DetectParams {
            min_contrast: 10.0,
            ..DetectParams::default()
        };
        let found = find_checkerboard(&img, (9, 6), &params).expect("board found");
        let rms = corner_rms(&found, |t| h.apply(t).expect("finite"), 30.0);
        assert!(rms < 0.15, "order or corners wrong: RMS {rms} px");
    }
}
