//! Binary-image operations the hybrid protocol is built from: Otsu on a masked histogram,
//! connected-component labelling, Zhang–Suen thinning, Roberts edges, convex hulls, total
//! least-squares line fits and curve–circle / curve–curve intersections.
//!
//! Masks are [`GrayImage`]s with 0 for "off" and any non-zero value (255 by convention) for
//! "on". Pixel coordinates follow `shared/spec/session-format.md`: the centre of the top-left
//! pixel is (0, 0), x right, y down.

use image::{GrayImage, Luma};

use crate::geometry::{ImagePoint, ImageVector};
use crate::segmentation::runs::{label_runs, Run};

/// The value of an "on" pixel in the masks this module returns.
pub const ON: u8 = 255;

/// Offsets of the 8 neighbours, clockwise from north (Zhang–Suen's P2 … P9).
const NEIGHBOURS_8: [(i64, i64); 8] = [
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
];

/// Otsu's threshold over the pixels of `gray` where `mask` is on.
///
/// Returns `t` such that the bright class is `value > t`; `None` when the mask selects no
/// pixel or a single grey level (nothing to separate). Where empty levels between the two
/// classes all split them equally well, the middle of those levels: the first of them is
/// the dark class's brightest pixel (on the white level of a sharp frame, skin at 0 to 19
/// and garments at 236 gave 19: any neutral grey, a shadow, would have been "garment").
///
/// # Panics
/// If `gray` and `mask` differ in size.
pub fn otsu_threshold_masked(gray: &GrayImage, mask: &GrayImage) -> Option<u8> {
    assert_eq!(gray.dimensions(), mask.dimensions(), "gray and mask sizes");
    let mut hist = [0u64; 256];
    for (g, m) in gray.as_raw().iter().zip(mask.as_raw()) {
        if *m != 0 {
            hist[usize::from(*g)] += 1;
        }
    }
    otsu_from_histogram(&hist)
}

/// Otsu's threshold of a 256-bin histogram (see [`otsu_threshold_masked`]).
pub fn otsu_from_histogram(hist: &[u64; 256]) -> Option<u8> {
    let total: u64 = hist.iter().sum();
    if total == 0 || hist.iter().filter(|&&c| c > 0).count() < 2 {
        return None;
    }
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(v, &c)| v as f64 * c as f64)
        .sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    // The best split and the last level that splits as well with no pixel on the way.
    let (mut best, mut first, mut last) = (f64::MIN, 0usize, 0usize);
    for (t, &c) in hist.iter().enumerate().take(255) {
        w0 += c as f64;
        sum0 += t as f64 * c as f64;
        let w1 = total as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            (best, first, last) = (between, t, t);
        } else if c == 0 && last + 1 == t && between == best {
            last = t;
        }
    }
    Some(((first + last) / 2) as u8)
}

/// The valley below a histogram's main mode that sets off a clear darker population (the
/// far leg in the shade of the near one), or `None` when there is none.
///
/// The histogram is smoothed over `2 × smooth_bins + 1` bins; its highest bin is the main
/// mode. The valley is the level below it that lies deepest under the highest bin darker
/// than itself, that bin (the darker mode) being at least `min_separation` levels below the
/// main mode; of valleys equally deep, the brightest. It counts when it is at most
/// `max_valley_ratio` times the darker mode's height and at least `min_share` of the pixels
/// are at or below it. Brighter outliers (a light wall inside the mask) do not matter.
pub fn darker_mode_valley(
    hist: &[u64; 256],
    smooth_bins: usize,
    min_separation: usize,
    max_valley_ratio: f64,
    min_share: f64,
) -> Option<u8> {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return None;
    }
    let mut smooth = [0.0f64; 256];
    for (i, v) in smooth.iter_mut().enumerate() {
        let (a, b) = (i.saturating_sub(smooth_bins), (i + smooth_bins).min(255));
        *v = hist[a..=b].iter().sum::<u64>() as f64 / (b - a + 1) as f64;
    }
    let main = (0..256).max_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))?;
    // For every level v below the main mode: the highest bin darker than v (prefix maximum)
    // and how deep v lies under it.
    // Only levels with at least `min_share` of the pixels at or below them: a few stray
    // dark pixels (an edge, a speck) leave an empty, hence deepest, valley above them that
    // would hide the real one.
    let mut best: Option<(f64, usize)> = None;
    let (mut peak, mut peak_at) = (0.0f64, 0usize);
    let mut below_v = hist[0];
    for v in 1..main {
        below_v += hist[v];
        if smooth[v - 1] > peak {
            peak = smooth[v - 1];
            peak_at = v - 1;
        }
        if peak <= 0.0
            || peak_at + min_separation > main
            || (below_v as f64) < min_share * total as f64
        {
            continue;
        }
        // Of valleys equally deep (empty ones, typically) the brightest: everything darker
        // than the main population goes, not only the darkest of the others.
        let depth = smooth[v] / peak;
        if best.is_none_or(|b| depth <= b.0) {
            best = Some((depth, v));
        }
    }
    let (depth, valley) = best?;
    if depth > max_valley_ratio {
        return None;
    }
    let below: u64 = hist[..=valley].iter().sum();
    (below as f64 >= min_share * total as f64).then_some(valley as u8)
}

/// One 8-connected component of a mask.
#[derive(Clone, Debug, PartialEq)]
pub struct Blob {
    /// Its label in [`Labels::labels`] (from 1).
    pub label: u32,
    /// Number of pixels.
    pub area_px: usize,
    /// Mean of its pixel centres.
    pub centroid: ImagePoint,
    /// Bounding box, inclusive: `[min_x, min_y, max_x, max_y]` in pixels.
    pub bbox_px: [u32; 4],
}

/// Connected components of a mask: a label per pixel (0 = off) and the components' summaries.
#[derive(Clone, Debug)]
pub struct Labels {
    /// Width of the labelled image, pixels.
    pub width: u32,
    /// Height of the labelled image, pixels.
    pub height: u32,
    /// Row-major label of every pixel, 0 for "off".
    pub labels: Vec<u32>,
    /// Components in order of their first pixel in row-major order; `blobs[i].label == i + 1`.
    pub blobs: Vec<Blob>,
}

impl Labels {
    /// The pixels `(x, y)` of the component `label`, row-major.
    pub fn pixels(&self, label: u32) -> Vec<(u32, u32)> {
        let w = self.width as usize;
        self.labels
            .iter()
            .enumerate()
            .filter(|(_, &l)| l == label)
            .map(|(i, _)| ((i % w) as u32, (i / w) as u32))
            .collect()
    }

    /// A mask (0/255) of the components whose label is in `labels`.
    pub fn mask_of(&self, labels: &[u32]) -> GrayImage {
        let mut out = GrayImage::new(self.width, self.height);
        for (dst, &l) in out.iter_mut().zip(&self.labels) {
            if l != 0 && labels.contains(&l) {
                *dst = ON;
            }
        }
        out
    }
}

/// Labels the 8-connected components of `mask` (its "on" pixels), by runs
/// (`segmentation::runs`), numbered by their first pixel in row-major order.
pub fn label_components(mask: &GrayImage) -> Labels {
    let (w, h) = mask.dimensions();
    let labelled = label_runs(mask, |v| v != 0, true);
    let mut labels = vec![0u32; w as usize * h as usize];
    let mut blobs: Vec<Blob> = (0..labelled.count)
        .map(|i| Blob {
            label: i as u32 + 1,
            area_px: 0,
            centroid: ImagePoint::new(0.0, 0.0),
            bbox_px: [u32::MAX, u32::MAX, 0, 0],
        })
        .collect();
    let mut sums = vec![(0u64, 0u64); labelled.count];
    for (run, &c) in labelled.runs.iter().zip(&labelled.component) {
        let Run { y, x0, x1 } = *run;
        let start = y as usize * w as usize;
        labels[start + x0 as usize..start + x1 as usize].fill(c + 1);
        let n = u64::from(x1 - x0);
        let b = &mut blobs[c as usize];
        b.area_px += n as usize;
        b.bbox_px = [
            b.bbox_px[0].min(x0),
            b.bbox_px[1].min(y),
            b.bbox_px[2].max(x1 - 1),
            b.bbox_px[3].max(y),
        ];
        let s = &mut sums[c as usize];
        s.0 += (u64::from(x0) + u64::from(x1 - 1)) * n / 2;
        s.1 += u64::from(y) * n;
    }
    for (b, &(sx, sy)) in blobs.iter_mut().zip(&sums) {
        let n = b.area_px as f64;
        b.centroid = ImagePoint::new(sx as f64 / n, sy as f64 / n);
    }
    Labels {
        width: w,
        height: h,
        labels,
        blobs,
    }
}

/// Zhang–Suen thinning of a mask to a one-pixel-wide, 8-connected skeleton (0/255).
///
/// Pixels on the image border are treated as having "off" neighbours outside the image.
/// Only border pixels can be deleted (a pixel with eight "on" neighbours never is), so each
/// sub-iteration visits the current border only: the pixels next to one deleted before.
pub fn zhang_suen_thin(mask: &GrayImage) -> GrayImage {
    let (w, h) = mask.dimensions();
    // A padded copy so that every pixel has 8 neighbours.
    let (pw, ph) = (w as usize + 2, h as usize + 2);
    let mut grid = vec![0u8; pw * ph];
    for (i, &v) in mask.as_raw().iter().enumerate() {
        if v != 0 {
            let (x, y) = (i % w as usize + 1, i / w as usize + 1);
            grid[y * pw + x] = 1;
        }
    }
    let offsets: [isize; 8] = std::array::from_fn(|k| {
        NEIGHBOURS_8[k].1 as isize * pw as isize + NEIGHBOURS_8[k].0 as isize
    });
    let neighbours = |grid: &[u8], i: usize| -> [u8; 8] {
        std::array::from_fn(|k| grid[(i as isize + offsets[k]) as usize])
    };
    // The border: "on" pixels with an "off" 8-neighbour.
    let mut queued = vec![false; pw * ph];
    let mut border: Vec<usize> = Vec::new();
    for i in 0..pw * ph {
        if grid[i] != 0 && neighbours(&grid, i).contains(&0) {
            border.push(i);
            queued[i] = true;
        }
    }
    let mut to_delete = Vec::new();
    loop {
        let mut changed = false;
        for step in 0..2 {
            to_delete.clear();
            for &i in &border {
                let p = neighbours(&grid, i);
                let b: u8 = p.iter().sum();
                if !(2..=6).contains(&b) {
                    continue;
                }
                let a = (0..8).filter(|&k| p[k] == 0 && p[(k + 1) % 8] == 1).count();
                if a != 1 {
                    continue;
                }
                // p[0] = P2 (north), p[2] = P4 (east), p[4] = P6 (south), p[6] = P8 (west).
                let keep = if step == 0 {
                    p[0] * p[2] * p[4] != 0 || p[2] * p[4] * p[6] != 0
                } else {
                    p[0] * p[2] * p[6] != 0 || p[0] * p[4] * p[6] != 0
                };
                if !keep {
                    to_delete.push(i);
                }
            }
            if to_delete.is_empty() {
                continue;
            }
            changed = true;
            for &i in &to_delete {
                grid[i] = 0;
            }
            // The border now: what is left of it, and the "on" neighbours of deleted pixels.
            border.retain(|&i| {
                let alive = grid[i] != 0;
                queued[i] = alive;
                alive
            });
            for &i in &to_delete {
                for &o in &offsets {
                    let j = (i as isize + o) as usize;
                    if grid[j] != 0 && !queued[j] {
                        queued[j] = true;
                        border.push(j);
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    let mut out = GrayImage::new(w, h);
    for y in 1..ph - 1 {
        for x in 1..pw - 1 {
            if grid[y * pw + x] != 0 {
                out.put_pixel((x - 1) as u32, (y - 1) as u32, Luma([ON]));
            }
        }
    }
    out
}

/// Roberts cross edge magnitude, `|I(x,y) − I(x+1,y+1)| + |I(x+1,y) − I(x,y+1)|` (saturated).
///
/// The last column and row reuse their neighbours inside the image (edge replication).
/// On a 0/255 mask every pixel whose 2 × 2 block is mixed is non-zero: a one-pixel boundary.
pub fn roberts_edges(gray: &GrayImage) -> GrayImage {
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    let mut out = vec![0u8; w * h];
    if w == 0 || h == 0 {
        return gray.clone();
    }
    let src = gray.as_raw();
    let cross = |a: u8, b: u8, c: u8, d: u8| {
        (u16::from(a.abs_diff(d)) + u16::from(b.abs_diff(c))).min(255) as u8
    };
    for y in 0..h {
        let r0 = &src[y * w..(y + 1) * w];
        let y1 = (y + 1).min(h - 1);
        let r1 = &src[y1 * w..(y1 + 1) * w];
        let o = &mut out[y * w..(y + 1) * w];
        // Interior columns, branch-free: a b over c d.
        for ((((o, &a), &b), &c), &d) in o[..w - 1]
            .iter_mut()
            .zip(&r0[..w - 1])
            .zip(&r0[1..])
            .zip(&r1[..w - 1])
            .zip(&r1[1..])
        {
            *o = cross(a, b, c, d);
        }
        // The last column repeats itself.
        o[w - 1] = cross(r0[w - 1], r0[w - 1], r1[w - 1], r1[w - 1]);
    }
    GrayImage::from_raw(w as u32, h as u32, out).unwrap_or_else(|| gray.clone())
}

/// The pixels of a mask's boundary by [`roberts_edges`] that lie inside the mask, `(x, y)`.
///
/// A mask pixel is on the boundary when one of the four 2 × 2 blocks that hold it is mixed.
pub fn inner_boundary(mask: &GrayImage) -> Vec<(u32, u32)> {
    let (w, h) = mask.dimensions();
    let wu = w as usize;
    let edges = roberts_edges(mask);
    let (m, e) = (mask.as_raw(), edges.as_raw());
    let mut out = Vec::new();
    for y in 0..h {
        let row = y as usize * wu;
        for x in 0..w {
            let i = row + x as usize;
            if m[i] == 0 {
                continue;
            }
            // The 2 x 2 blocks with this pixel at their top-left, top-right, bottom-left and
            // bottom-right corner.
            let on_edge = e[i] != 0
                || (x > 0 && e[i - 1] != 0)
                || (y > 0 && e[i - wu] != 0)
                || (x > 0 && y > 0 && e[i - wu - 1] != 0);
            let at_border = x == 0 || y == 0 || x == w - 1 || y == h - 1;
            if on_edge || at_border {
                out.push((x, y));
            }
        }
    }
    out
}

/// Convex hull of integer points (Andrew's monotone chain), counter-clockwise on screen
/// as seen with y up (clockwise with y down), without collinear points; the input order is
/// irrelevant. Fewer than three distinct points come back as they are (deduplicated).
pub fn convex_hull(points: &[(i64, i64)]) -> Vec<(i64, i64)> {
    let mut pts = points.to_vec();
    pts.sort_unstable();
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (i64, i64), a: (i64, i64), b: (i64, i64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(i64, i64)> = Vec::with_capacity(2 * pts.len());
    for &p in pts.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower_len = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// A mask (0/255) of every pixel centre inside or on a convex polygon from [`convex_hull`].
///
/// One or two vertices fill those points or the segment between them.
pub fn fill_convex_polygon(width: u32, height: u32, hull: &[(i64, i64)]) -> GrayImage {
    let mut out = GrayImage::new(width, height);
    if hull.is_empty() {
        return out;
    }
    let min_x = hull.iter().map(|p| p.0).min().unwrap_or(0).max(0);
    let max_x = hull
        .iter()
        .map(|p| p.0)
        .max()
        .unwrap_or(0)
        .min(width as i64 - 1);
    let min_y = hull.iter().map(|p| p.1).min().unwrap_or(0).max(0);
    let max_y = hull
        .iter()
        .map(|p| p.1)
        .max()
        .unwrap_or(0)
        .min(height as i64 - 1);
    let n = hull.len();
    for y in min_y..=max_y {
        for x in min_x..=max_x {
            let inside = if n < 3 {
                let (a, b) = (hull[0], hull[n - 1]);
                let cross = (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0);
                let dot = (x - a.0) * (b.0 - a.0) + (y - a.1) * (b.1 - a.1);
                let len2 = (b.0 - a.0).pow(2) + (b.1 - a.1).pow(2);
                cross == 0 && dot >= 0 && dot <= len2
            } else {
                (0..n).all(|i| {
                    let (a, b) = (hull[i], hull[(i + 1) % n]);
                    (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0) >= 0
                })
            };
            if inside {
                out.put_pixel(x as u32, y as u32, Luma([ON]));
            }
        }
    }
    out
}

/// A straight line fitted to points: through `point` along the unit vector `direction`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FittedLine {
    /// A point on the line (the centroid of the points used).
    pub point: ImagePoint,
    /// Unit direction, pixels; its sign is arbitrary (orient it yourself).
    pub direction: ImageVector,
    /// Root mean square perpendicular distance of the points used, pixels.
    pub rms_px: f64,
    /// Number of points used.
    pub points_used: usize,
}

impl FittedLine {
    /// Signed perpendicular distance of `p` from the line, pixels.
    pub fn distance_px(&self, p: ImagePoint) -> f64 {
        let v = self.point.to(p);
        v.dx * -self.direction.dy + v.dy * self.direction.dx
    }
}

/// Total least-squares (orthogonal) line fit; `None` for fewer than two distinct points.
pub fn fit_line(points: &[ImagePoint]) -> Option<FittedLine> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.x).sum::<f64>() / n;
    let my = points.iter().map(|p| p.y).sum::<f64>() / n;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - mx, p.y - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if sxx + syy == 0.0 {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (s, c) = angle.sin_cos();
    let mut line = FittedLine {
        point: ImagePoint::new(mx, my),
        direction: ImageVector { dx: c, dy: s },
        rms_px: 0.0,
        points_used: points.len(),
    };
    let ss: f64 = points.iter().map(|&p| line.distance_px(p).powi(2)).sum();
    line.rms_px = (ss / n).sqrt();
    Some(line)
}

/// [`fit_line`], then again without the points farther than `max(3 × rms, min_residual_px)`
/// from the first line (one round of outlier rejection).
pub fn fit_line_robust(points: &[ImagePoint], min_residual_px: f64) -> Option<FittedLine> {
    let first = fit_line(points)?;
    let limit = (3.0 * first.rms_px).max(min_residual_px);
    let kept: Vec<ImagePoint> = points
        .iter()
        .copied()
        .filter(|&p| first.distance_px(p).abs() <= limit)
        .collect();
    fit_line(&kept).or(Some(first))
}

/// The line through the most points within `inlier_px` of it (a consensus over lines
/// through pairs of the points at least a quarter of the span apart), refitted to those
/// points by [`fit_line`]: a straight edge with part of it hidden by something crossing it
/// (an arm over the underwear's upper edge). `None` for fewer than two distinct points.
pub fn fit_line_consensus(points: &[ImagePoint], inlier_px: f64) -> Option<FittedLine> {
    let n = points.len();
    if n < 3 {
        return fit_line(points);
    }
    let gap = (n / 4).max(1);
    // At most about 32 x 32 candidate pairs, whatever the number of points.
    let step = (n / 32).max(1);
    let mut best: Option<(usize, ImagePoint, ImageVector)> = None;
    for i in (0..n).step_by(step) {
        for j in (i + gap..n).step_by(step) {
            let (a, b) = (points[i], points[j]);
            let v = a.to(b);
            let len = v.length_px();
            if len == 0.0 {
                continue;
            }
            let d = ImageVector {
                dx: v.dx / len,
                dy: v.dy / len,
            };
            let inliers = points
                .iter()
                .filter(|p| {
                    let w = a.to(**p);
                    (w.dx * -d.dy + w.dy * d.dx).abs() <= inlier_px
                })
                .count();
            if best.is_none_or(|b| inliers > b.0) {
                best = Some((inliers, a, d));
            }
        }
    }
    let Some((_, a, d)) = best else {
        return fit_line(points);
    };
    let kept: Vec<ImagePoint> = points
        .iter()
        .copied()
        .filter(|p| {
            let w = a.to(*p);
            (w.dx * -d.dy + w.dy * d.dx).abs() <= inlier_px
        })
        .collect();
    fit_line(&kept).or_else(|| fit_line(points))
}

/// Groups points closer than `link_px` to each other (single linkage) and returns each
/// group's mean, in order of the groups' first points.
pub fn cluster_points(points: &[ImagePoint], link_px: f64) -> Vec<ImagePoint> {
    let n = points.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            if points[i].to(points[j]).length_px() <= link_px {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut sums: Vec<(usize, f64, f64, usize)> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let r = root(&mut parent, i);
        match sums.iter_mut().find(|s| s.0 == r) {
            Some(s) => {
                s.1 += p.x;
                s.2 += p.y;
                s.3 += 1;
            }
            None => sums.push((r, p.x, p.y, 1)),
        }
    }
    sums.iter()
        .map(|&(_, sx, sy, k)| ImagePoint::new(sx / k as f64, sy / k as f64))
        .collect()
}

/// Where a one-pixel curve (a mask such as a skeleton) crosses the circle of `radius_px`
/// about `center`, sub-pixel.
///
/// Every pair of 8-neighbouring curve pixels whose distances to the centre lie on either
/// side of the radius gives a crossing, linearly interpolated; crossings closer than
/// `link_px` are merged into their mean.
pub fn circle_curve_intersections(
    curve: &GrayImage,
    center: ImagePoint,
    radius_px: f64,
    link_px: f64,
) -> Vec<ImagePoint> {
    let (w, h) = curve.dimensions();
    let x0 = (center.x - radius_px - 2.0).floor().max(0.0) as u32;
    let y0 = (center.y - radius_px - 2.0).floor().max(0.0) as u32;
    let x1 = ((center.x + radius_px + 2.0).ceil() as i64).clamp(0, w as i64 - 1) as u32;
    let y1 = ((center.y + radius_px + 2.0).ceil() as i64).clamp(0, h as i64 - 1) as u32;
    let f = |x: u32, y: u32| (x as f64 - center.x).hypot(y as f64 - center.y) - radius_px;
    let mut crossings = Vec::new();
    if w == 0 || h == 0 || x0 > x1 || y0 > y1 {
        return crossings;
    }
    for y in y0..=y1 {
        for x in x0..=x1 {
            if curve.get_pixel(x, y)[0] == 0 {
                continue;
            }
            let fp = f(x, y);
            if fp == 0.0 {
                crossings.push(ImagePoint::new(x as f64, y as f64));
                continue;
            }
            // Forward neighbours only, so that each pair is seen once.
            for (dx, dy) in [(1i64, 0i64), (1, 1), (0, 1), (-1, 1)] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                if curve.get_pixel(nx as u32, ny as u32)[0] == 0 {
                    continue;
                }
                let fq = f(nx as u32, ny as u32);
                if fq != 0.0 && (fp < 0.0) != (fq < 0.0) {
                    let t = fp / (fp - fq);
                    crossings.push(ImagePoint::new(
                        x as f64 + t * dx as f64,
                        y as f64 + t * dy as f64,
                    ));
                }
            }
        }
    }
    cluster_points(&crossings, link_px)
}

/// The points at distance `r0` from `c0` and `r1` from `c1`: none, one (tangent) or two.
pub fn circle_circle_intersections(
    c0: ImagePoint,
    r0: f64,
    c1: ImagePoint,
    r1: f64,
) -> Vec<ImagePoint> {
    let v = c0.to(c1);
    let d = v.length_px();
    if d == 0.0 || d > r0 + r1 || d < (r0 - r1).abs() {
        return Vec::new();
    }
    let a = (r0 * r0 - r1 * r1 + d * d) / (2.0 * d);
    let h = (r0 * r0 - a * a).max(0.0).sqrt();
    let (ux, uy) = (v.dx / d, v.dy / d);
    let base = ImagePoint::new(c0.x + a * ux, c0.y + a * uy);
    if h == 0.0 {
        return vec![base];
    }
    vec![
        ImagePoint::new(base.x - h * uy, base.y + h * ux),
        ImagePoint::new(base.x + h * uy, base.y - h * ux),
    ]
}

/// Where the pixels `edge` touch the curve mask (a curve pixel in their 3 × 3 neighbourhood),
/// merged into clusters closer than `link_px`: the intersections of an edge and a skeleton.
pub fn touching_points(edge: &[(u32, u32)], curve: &GrayImage, link_px: f64) -> Vec<ImagePoint> {
    let (w, h) = curve.dimensions();
    let hits: Vec<ImagePoint> = edge
        .iter()
        .filter(|&&(x, y)| {
            (-1i64..=1).any(|dy| {
                (-1i64..=1).any(|dx| {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    nx >= 0
                        && ny >= 0
                        && nx < w as i64
                        && ny < h as i64
                        && curve.get_pixel(nx as u32, ny as u32)[0] != 0
                })
            })
        })
        .map(|&(x, y)| ImagePoint::new(f64::from(x), f64::from(y)))
        .collect();
    cluster_points(&hits, link_px)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask_from_rows(rows: &[&str]) -> GrayImage {
        let h = rows.len() as u32;
        let w = rows[0].len() as u32;
        GrayImage::from_fn(w, h, |x, y| {
            Luma([if rows[y as usize].as_bytes()[x as usize] == b'#' {
                ON
            } else {
                0
            }])
        })
    }

    fn rect_mask(w: u32, h: u32, r: [u32; 4]) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            Luma([if x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3] {
                ON
            } else {
                0
            }])
        })
    }

    #[test]
    fn otsu_splits_two_levels_and_ignores_pixels_outside_the_mask() {
        // Left half dark (60), right half bright (220), a very bright strip outside the mask.
        let gray = GrayImage::from_fn(20, 10, |x, _| {
            Luma([match x {
                0..=8 => 60,
                9..=17 => 220,
                _ => 255,
            }])
        });
        let mask = rect_mask(20, 10, [0, 0, 17, 9]);
        let t = otsu_threshold_masked(&gray, &mask).expect("two levels");
        // Every level from 60 to 219 splits them alike: the middle of those, not 60, the
        // dark class's own level.
        assert_eq!(t, 139);
        let empty = GrayImage::new(20, 10);
        assert_eq!(otsu_threshold_masked(&gray, &empty), None);
        let flat = GrayImage::from_pixel(4, 4, Luma([7]));
        assert_eq!(
            otsu_threshold_masked(&flat, &rect_mask(4, 4, [0, 0, 3, 3])),
            None
        );
    }

    #[test]
    fn darker_mode_valley_finds_the_far_leg_and_ignores_bright_outliers() {
        // The far leg at 75 (20 %), the near leg at 93 (60 %), a light wall at 200 (20 %).
        let bell = |v: usize, m: f64, n: f64| n * (-((v as f64 - m) / 3.0).powi(2) / 2.0).exp();
        let hist = |f: &dyn Fn(usize) -> f64| -> [u64; 256] {
            std::array::from_fn(|v| f(v).round() as u64)
        };
        let three = hist(&|v| bell(v, 75.0, 200.0) + bell(v, 93.0, 600.0) + bell(v, 200.0, 200.0));
        let valley = darker_mode_valley(&three, 2, 8, 0.5, 0.02).expect("darker mode");
        assert!((80..=88).contains(&valley), "{valley}");
        // One population, with or without a brighter one: nothing darker to take out.
        let one = hist(&|v| bell(v, 90.0, 1000.0));
        assert_eq!(darker_mode_valley(&one, 2, 8, 0.5, 0.02), None);
        let near_and_wall = hist(&|v| bell(v, 90.0, 1000.0) + bell(v, 200.0, 300.0));
        assert_eq!(darker_mode_valley(&near_and_wall, 2, 8, 0.5, 0.02), None);
        // Two stray dark pixels below a real darker population (noise-free spikes): the
        // valley is the one between the populations, not the empty levels above the strays.
        let mut spikes = [0u64; 256];
        spikes[49] = 2;
        spikes[74] = 3959;
        spikes[86] = 1;
        spikes[89] = 16089;
        let valley = darker_mode_valley(&spikes, 4, 10, 0.6, 0.02).expect("darker mode");
        assert!((75..=84).contains(&valley), "{valley}");
        // Two darker populations, each behind an empty valley (a sock's shaded rim at 195,
        // the far sock at 215-222, the near sock at 250-255, as in a rendered frame): the
        // valley is the brighter one, so that both go, not only the darkest.
        let mut socks = [0u64; 256];
        for (v, n) in [
            (194, 70),
            (195, 47),
            (213, 191),
            (219, 95),
            (220, 272),
            (221, 144),
        ] {
            socks[v] = n;
        }
        for (v, n) in [(251, 172), (252, 486), (253, 869), (254, 672), (255, 208)] {
            socks[v] = n;
        }
        let valley = darker_mode_valley(&socks, 4, 12, 0.6, 0.02).expect("darker mode");
        assert!((226..=246).contains(&valley), "{valley}");
        // Too few dark pixels to be a population.
        let mut rare = one;
        rare[40] = 10;
        assert_eq!(darker_mode_valley(&rare, 2, 8, 0.5, 0.02), None);
        assert_eq!(darker_mode_valley(&[0; 256], 2, 8, 0.5, 0.02), None);
    }

    /// Roberts' cross by its definition, pixel by pixel (clamped at the last row and column).
    fn roberts_reference(gray: &GrayImage) -> GrayImage {
        let (w, h) = gray.dimensions();
        GrayImage::from_fn(w, h, |x, y| {
            let (x1, y1) = ((x + 1).min(w - 1), (y + 1).min(h - 1));
            let p = |x, y| i32::from(gray.get_pixel(x, y)[0]);
            let m = (p(x, y) - p(x1, y1)).abs() + (p(x1, y) - p(x, y1)).abs();
            Luma([m.min(255) as u8])
        })
    }

    #[test]
    fn fast_roberts_equals_the_definition() {
        let mut state = 0x1234_5678_9abc_def1u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..200 {
            let w = 1 + (next() % 30) as u32;
            let h = 1 + (next() % 30) as u32;
            let img = GrayImage::from_fn(w, h, |_, _| Luma([(next() % 256) as u8]));
            assert_eq!(roberts_edges(&img), roberts_reference(&img), "case {case}");
        }
    }

    /// The obvious flood fill, pixel by pixel, for checking [`label_components`].
    fn label_components_by_flood_fill(mask: &GrayImage) -> Labels {
        let (w, h) = mask.dimensions();
        let (wu, hu) = (w as usize, h as usize);
        let raw = mask.as_raw();
        let mut labels = vec![0u32; wu * hu];
        let mut blobs = Vec::new();
        let mut stack = Vec::new();
        for start in 0..wu * hu {
            if raw[start] == 0 || labels[start] != 0 {
                continue;
            }
            let label = blobs.len() as u32 + 1;
            labels[start] = label;
            stack.push(start);
            let (mut n, mut sx, mut sy) = (0usize, 0f64, 0f64);
            let mut bbox = [u32::MAX, u32::MAX, 0, 0];
            while let Some(i) = stack.pop() {
                let (x, y) = (i % wu, i / wu);
                n += 1;
                sx += x as f64;
                sy += y as f64;
                bbox = [
                    bbox[0].min(x as u32),
                    bbox[1].min(y as u32),
                    bbox[2].max(x as u32),
                    bbox[3].max(y as u32),
                ];
                for (dx, dy) in NEIGHBOURS_8 {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * wu + nx as usize;
                    if raw[j] != 0 && labels[j] == 0 {
                        labels[j] = label;
                        stack.push(j);
                    }
                }
            }
            blobs.push(Blob {
                label,
                area_px: n,
                centroid: ImagePoint::new(sx / n as f64, sy / n as f64),
                bbox_px: bbox,
            });
        }
        Labels {
            width: w,
            height: h,
            labels,
            blobs,
        }
    }

    /// Random masks of every density, sizes from 1 x 1: the run-based labelling gives the
    /// flood fill's labels and blobs exactly.
    #[test]
    fn run_labelling_equals_the_flood_fill() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..400 {
            let w = 1 + (next() % 40) as u32;
            let h = 1 + (next() % 30) as u32;
            let density = next() % 100;
            let mask = GrayImage::from_fn(w, h, |_, _| {
                Luma([if next() % 100 < density { ON } else { 0 }])
            });
            let fast = label_components(&mask);
            let slow = label_components_by_flood_fill(&mask);
            assert_eq!(fast.labels, slow.labels, "case {case}: {w}x{h}");
            assert_eq!(fast.blobs, slow.blobs, "case {case}: {w}x{h}");
        }
    }

    #[test]
    fn labelling_counts_areas_and_joins_diagonals() {
        let mask = mask_from_rows(&[
            "##....#", //
            "##...#.", //
            ".....#.", //
            "#......", //
        ]);
        let labels = label_components(&mask);
        assert_eq!(labels.blobs.len(), 3);
        assert_eq!(labels.blobs[0].area_px, 4);
        assert_eq!(labels.blobs[0].centroid, ImagePoint::new(0.5, 0.5));
        assert_eq!(labels.blobs[0].bbox_px, [0, 0, 1, 1]);
        // The diagonal pair at the top right is one 8-connected component of 3.
        assert_eq!(labels.blobs[1].area_px, 3);
        assert_eq!(labels.blobs[1].bbox_px, [5, 0, 6, 2]);
        assert_eq!(labels.blobs[2].area_px, 1);
        assert_eq!(labels.pixels(3), vec![(0, 3)]);
        let m = labels.mask_of(&[2]);
        assert_eq!(m.get_pixel(6, 0)[0], ON);
        assert_eq!(m.get_pixel(0, 0)[0], 0);
    }

    #[test]
    fn thinning_a_bar_gives_its_centre_line() {
        // A 31 x 7 bar (rows 5..=11): the skeleton is the middle row, one pixel thick.
        let mask = rect_mask(41, 17, [5, 5, 35, 11]);
        let skel = zhang_suen_thin(&mask);
        let pixels: Vec<(u32, u32)> = skel
            .enumerate_pixels()
            .filter(|p| p.2[0] != 0)
            .map(|p| (p.0, p.1))
            .collect();
        assert!(pixels.len() >= 20, "{} pixels", pixels.len());
        for &(x, y) in &pixels {
            if (10..=30).contains(&x) {
                assert_eq!(y, 8, "pixel ({x}, {y}) off the centre row");
            }
        }
        // One pixel per column in the middle, and one connected piece.
        for x in 10..=30 {
            assert_eq!(pixels.iter().filter(|p| p.0 == x).count(), 1);
        }
        assert_eq!(label_components(&skel).blobs.len(), 1);
        // Already thin input is left alone.
        assert_eq!(zhang_suen_thin(&skel), skel);
    }

    #[test]
    fn thinning_a_disc_keeps_its_centre_and_an_l_stays_connected() {
        let disc = GrayImage::from_fn(21, 21, |x, y| {
            let d = (x as f64 - 10.0).hypot(y as f64 - 10.0);
            Luma([if d <= 6.0 { ON } else { 0 }])
        });
        let skel = zhang_suen_thin(&disc);
        let n = skel.pixels().filter(|p| p[0] != 0).count();
        assert!((1..=4).contains(&n), "{n} pixels");
        for (x, y, p) in skel.enumerate_pixels() {
            if p[0] != 0 {
                assert!((x as i64 - 10).abs() <= 1 && (y as i64 - 10).abs() <= 1);
            }
        }
        let mut l = rect_mask(40, 40, [5, 5, 11, 34]);
        for (x, y, p) in rect_mask(40, 40, [5, 28, 34, 34]).enumerate_pixels() {
            if p[0] != 0 {
                l.put_pixel(x, y, Luma([ON]));
            }
        }
        let skel = zhang_suen_thin(&l);
        assert_eq!(label_components(&skel).blobs.len(), 1);
        assert_eq!(skel.get_pixel(8, 15)[0], ON);
        assert_eq!(skel.get_pixel(20, 31)[0], ON);
    }

    #[test]
    fn roberts_marks_the_boundary_of_a_square() {
        let mask = rect_mask(10, 10, [3, 3, 6, 6]);
        let edges = roberts_edges(&mask);
        // Inside and far outside: zero. Top-left corner block (2,2)-(3,3): 255.
        assert_eq!(edges.get_pixel(4, 4)[0], 0);
        assert_eq!(edges.get_pixel(0, 0)[0], 0);
        assert_eq!(edges.get_pixel(2, 2)[0], 255);
        assert_eq!(edges.get_pixel(6, 4)[0], 255);
        // The inner boundary of a 4 x 4 square is its 12 border pixels.
        let b = inner_boundary(&mask);
        assert_eq!(b.len(), 12);
        assert!(!b.contains(&(4, 4)) && b.contains(&(3, 3)) && b.contains(&(6, 5)));
    }

    #[test]
    fn convex_hull_of_a_square_with_inner_points() {
        let pts = [
            (0, 0),
            (4, 0),
            (4, 4),
            (0, 4),
            (2, 2),
            (1, 3),
            (2, 0),
            (4, 2),
        ];
        let hull = convex_hull(&pts);
        assert_eq!(hull.len(), 4);
        for corner in [(0, 0), (4, 0), (4, 4), (0, 4)] {
            assert!(hull.contains(&corner));
        }
        let filled = fill_convex_polygon(6, 6, &hull);
        assert_eq!(filled.pixels().filter(|p| p[0] != 0).count(), 25);
        // Two blobs merged: the hull of two separate squares fills the gap between them.
        let two = [
            (0, 0),
            (2, 0),
            (2, 2),
            (0, 2),
            (7, 0),
            (9, 0),
            (9, 2),
            (7, 2),
        ];
        let merged = fill_convex_polygon(10, 3, &convex_hull(&two));
        assert_eq!(merged.pixels().filter(|p| p[0] != 0).count(), 30);
        assert_eq!(convex_hull(&[(1, 1), (1, 1)]), vec![(1, 1)]);
        let seg = fill_convex_polygon(5, 5, &convex_hull(&[(0, 0), (4, 4)]));
        assert_eq!(seg.pixels().filter(|p| p[0] != 0).count(), 5);
    }

    #[test]
    fn line_fit_recovers_a_known_line_and_rejects_an_outlier() {
        // y = 0.5 x + 3, exact, plus one far point.
        let mut pts: Vec<ImagePoint> = (0..20)
            .map(|i| ImagePoint::new(i as f64, 0.5 * i as f64 + 3.0))
            .collect();
        let exact = fit_line(&pts).expect("line");
        assert!((exact.direction.dy / exact.direction.dx - 0.5).abs() < 1e-12);
        assert!(exact.rms_px < 1e-9);
        pts.push(ImagePoint::new(10.0, 30.0));
        let robust = fit_line_robust(&pts, 1.0).expect("line");
        assert!((robust.direction.dy / robust.direction.dx - 0.5).abs() < 1e-9);
        assert_eq!(robust.points_used, 20);
        // A vertical line.
        let v: Vec<ImagePoint> = (0..5).map(|i| ImagePoint::new(2.0, i as f64)).collect();
        let l = fit_line(&v).expect("line");
        assert!(l.direction.dx.abs() < 1e-12);
        assert_eq!(fit_line(&v[..1]), None);
    }

    #[test]
    fn consensus_line_ignores_a_third_of_points_on_another_edge() {
        // 40 points on y = 10 + 0.1 x, then 20 points sloping down steeply (an arm's edge).
        let mut pts: Vec<ImagePoint> = (0..40)
            .map(|x| ImagePoint::new(f64::from(x), 10.0 + 0.1 * f64::from(x)))
            .collect();
        pts.extend((0..20).map(|k| ImagePoint::new(40.0 + f64::from(k), 18.0 + f64::from(k))));
        let line = fit_line_consensus(&pts, 1.0).expect("line");
        let slope = line.direction.dy / line.direction.dx;
        assert!((slope - 0.1).abs() < 1e-6, "slope {slope}");
        assert_eq!(line.points_used, 40);
        // The plain fit is pulled away by the other edge.
        let plain = fit_line(&pts).expect("line");
        assert!((plain.direction.dy / plain.direction.dx - 0.1).abs() > 0.1);
    }

    #[test]
    fn circle_meets_a_straight_curve_where_expected() {
        // A horizontal line y = 20 and a circle about (30, 20) of radius 12.5:
        // crossings at x = 17.5 and x = 42.5.
        let mut curve = GrayImage::new(60, 40);
        for x in 0..60 {
            curve.put_pixel(x, 20, Luma([ON]));
        }
        let mut hits = circle_curve_intersections(&curve, ImagePoint::new(30.0, 20.0), 12.5, 2.0);
        hits.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_eq!(hits.len(), 2);
        assert!((hits[0].x - 17.5).abs() < 1e-9 && (hits[0].y - 20.0).abs() < 1e-9);
        assert!((hits[1].x - 42.5).abs() < 1e-9);
        // A diagonal staircase line through the centre: crossings at distance r along it.
        let mut diag = GrayImage::new(60, 60);
        for i in 0..60 {
            diag.put_pixel(i, i, Luma([ON]));
        }
        let hits = circle_curve_intersections(&diag, ImagePoint::new(30.0, 30.0), 10.0, 2.0);
        assert_eq!(hits.len(), 2);
        for h in hits {
            let d = (h.x - 30.0).hypot(h.y - 30.0);
            assert!((d - 10.0).abs() < 0.3, "{h:?}");
        }
        // No crossing when the circle misses the curve.
        assert!(
            circle_curve_intersections(&curve, ImagePoint::new(30.0, 5.0), 5.0, 2.0).is_empty()
        );
    }

    #[test]
    fn two_circles_meet_in_a_3_4_5_triangle() {
        let mut pts = circle_circle_intersections(
            ImagePoint::new(0.0, 0.0),
            5.0,
            ImagePoint::new(5.0, 0.0),
            5.0f64.hypot(0.0).min(25f64.sqrt()),
        );
        pts.sort_by(|a, b| a.y.total_cmp(&b.y));
        assert_eq!(pts.len(), 2);
        assert!((pts[0].x - 2.5).abs() < 1e-12 && (pts[0].y + 4.330127018922193).abs() < 1e-12);
        // Radii 3 and 4 about points 5 apart: the right angle at (1.8, ±2.4).
        let p = circle_circle_intersections(
            ImagePoint::new(0.0, 0.0),
            3.0,
            ImagePoint::new(5.0, 0.0),
            4.0,
        );
        assert_eq!(p.len(), 2);
        for q in p {
            assert!((q.x - 1.8).abs() < 1e-12 && (q.y.abs() - 2.4).abs() < 1e-12);
        }
        assert!(circle_circle_intersections(
            ImagePoint::new(0.0, 0.0),
            1.0,
            ImagePoint::new(5.0, 0.0),
            1.0
        )
        .is_empty());
    }

    #[test]
    fn an_edge_meets_a_skeleton_once() {
        let mut skel = GrayImage::new(20, 20);
        for y in 0..20 {
            skel.put_pixel(10, y, Luma([ON]));
        }
        let edge: Vec<(u32, u32)> = (0..20).map(|x| (x, 7)).collect();
        let hits = touching_points(&edge, &skel, 3.0);
        assert_eq!(hits, vec![ImagePoint::new(10.0, 7.0)]);
    }
}
