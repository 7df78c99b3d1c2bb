//! Plane-to-plane homographies (normalised DLT refined by Levenberg–Marquardt) and the
//! calibration of a board lying in the walking plane: image → plane in mm, and `mm_per_px`.

use serde::{Deserialize, Serialize};

use super::checkerboard::BoardCorners;
use super::linalg::{inverse3, levenberg_marquardt, mul3, null_vector, LeastSquares, Mat3};
use super::CalibError;
use crate::geometry::ImagePoint;

/// A projective map of the plane, `(x, y) ↦ (u, v)` with `(u w, v w, w) = matrix · (x, y, 1)`.
///
/// Serialised as its 3×3 matrix, row-major (`[[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Homography {
    /// The 3×3 matrix, row-major, normalised so that its last element is 1 where it can be.
    pub matrix: [[f64; 3]; 3],
}

impl Homography {
    /// A homography from its matrix, scaled so that `matrix[2][2]` is 1 when it is not ~0.
    pub fn new(matrix: [[f64; 3]; 3]) -> Self {
        let h22 = matrix[2][2];
        let scale = matrix.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        if h22.abs() > 1e-12 * scale {
            let mut m = matrix;
            m.iter_mut().flatten().for_each(|v| *v /= h22);
            Self { matrix: m }
        } else {
            Self { matrix }
        }
    }

    /// The image of the point `p`, or `None` when it maps to infinity.
    pub fn apply(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let m = &self.matrix;
        let w = m[2][0] * p[0] + m[2][1] * p[1] + m[2][2];
        if w.abs() < 1e-300 || !w.is_finite() {
            return None;
        }
        Some([
            (m[0][0] * p[0] + m[0][1] * p[1] + m[0][2]) / w,
            (m[1][0] * p[0] + m[1][1] * p[1] + m[1][2]) / w,
        ])
    }

    /// The inverse map, or `None` when the matrix is singular.
    pub fn inverse(&self) -> Option<Self> {
        inverse3(&self.matrix).map(Self::new)
    }

    /// The 2×2 Jacobian `∂(u, v)/∂(x, y)` at `p`, row-major, or `None` at infinity.
    pub fn jacobian(&self, p: [f64; 2]) -> Option<[[f64; 2]; 2]> {
        let m = &self.matrix;
        let w = m[2][0] * p[0] + m[2][1] * p[1] + m[2][2];
        let [u, v] = self.apply(p)?;
        Some([
            [(m[0][0] - u * m[2][0]) / w, (m[0][1] - u * m[2][1]) / w],
            [(m[1][0] - v * m[2][0]) / w, (m[1][1] - v * m[2][1]) / w],
        ])
    }
}

/// The similarity that moves `points` to their centroid and scales their mean distance to
/// the origin to √2 (Hartley's normalisation), or `None` when the points coincide.
fn normalising_transform(points: &[[f64; 2]]) -> Option<Mat3> {
    let n = points.len() as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let mean_dist = points
        .iter()
        .map(|p| (p[0] - cx).hypot(p[1] - cy))
        .sum::<f64>()
        / n;
    if mean_dist.is_nan() || mean_dist <= 1e-12 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some([[s, 0.0, -s * cx], [0.0, s, -s * cy], [0.0, 0.0, 1.0]])
}

fn transform(t: &Mat3, p: [f64; 2]) -> [f64; 2] {
    [
        t[0][0] * p[0] + t[0][1] * p[1] + t[0][2],
        t[1][0] * p[0] + t[1][1] * p[1] + t[1][2],
    ]
}

/// Geometric error of a homography in normalised coordinates, `h33` fixed to 1.
struct HomographyFit<'a> {
    from: &'a [[f64; 2]],
    to: &'a [[f64; 2]],
}

impl HomographyFit<'_> {
    /// Residuals and, if asked, their Jacobian rows for one point.
    fn point(h: &[f64], p: [f64; 2], q: [f64; 2]) -> Option<([f64; 2], [[f64; 8]; 2])> {
        let w = h[6] * p[0] + h[7] * p[1] + 1.0;
        if w.abs() < 1e-12 {
            return None;
        }
        let u = (h[0] * p[0] + h[1] * p[1] + h[2]) / w;
        let v = (h[3] * p[0] + h[4] * p[1] + h[5]) / w;
        let (x, y) = (p[0] / w, p[1] / w);
        let ju = [x, y, 1.0 / w, 0.0, 0.0, 0.0, -u * x, -u * y];
        let jv = [0.0, 0.0, 0.0, x, y, 1.0 / w, -v * x, -v * y];
        Some(([u - q[0], v - q[1]], [ju, jv]))
    }
}

impl LeastSquares for HomographyFit<'_> {
    fn cost(&self, h: &[f64]) -> Option<f64> {
        let mut cost = 0.0;
        for (&p, &q) in self.from.iter().zip(self.to) {
            let (r, _) = Self::point(h, p, q)?;
            cost += 0.5 * (r[0] * r[0] + r[1] * r[1]);
        }
        Some(cost)
    }

    fn normal_equations(&self, h: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        let mut jtj = vec![0.0; 64];
        let mut jtr = vec![0.0; 8];
        for (&p, &q) in self.from.iter().zip(self.to) {
            let (r, rows) = Self::point(h, p, q)?;
            for (row, ri) in rows.iter().zip(r) {
                for a in 0..8 {
                    jtr[a] += row[a] * ri;
                    for b in 0..8 {
                        jtj[a * 8 + b] += row[a] * row[b];
                    }
                }
            }
        }
        Some((jtj, jtr))
    }
}

/// The homography `to_from_from` mapping each `from[i]` onto `to[i]`: normalised DLT, then
/// Levenberg–Marquardt on the geometric error measured in the `to` plane.
///
/// # Errors
/// [`CalibError::Degenerate`] with fewer than four pairs, or when the points are collinear or
/// coincide.
pub fn fit_homography(from: &[[f64; 2]], to: &[[f64; 2]]) -> Result<Homography, CalibError> {
    let degenerate = || CalibError::Degenerate {
        what: "homography (fewer than 4 points, or points collinear)",
    };
    if from.len() != to.len() || from.len() < 4 {
        return Err(degenerate());
    }
    let t_from = normalising_transform(from).ok_or_else(degenerate)?;
    let t_to = normalising_transform(to).ok_or_else(degenerate)?;
    let from_n: Vec<[f64; 2]> = from.iter().map(|&p| transform(&t_from, p)).collect();
    let to_n: Vec<[f64; 2]> = to.iter().map(|&p| transform(&t_to, p)).collect();

    let mut ata = vec![0.0; 81];
    for (p, q) in from_n.iter().zip(&to_n) {
        let (x, y, u, v) = (p[0], p[1], q[0], q[1]);
        let rows = [
            [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
            [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
        ];
        for row in &rows {
            for a in 0..9 {
                for b in 0..9 {
                    ata[a * 9 + b] += row[a] * row[b];
                }
            }
        }
    }
    let h = null_vector(&ata, 9);
    if h.len() != 9 || h[8].abs() < 1e-10 {
        return Err(degenerate());
    }
    let mut params: Vec<f64> = h[..8].iter().map(|v| v / h[8]).collect();
    levenberg_marquardt(
        &HomographyFit {
            from: &from_n,
            to: &to_n,
        },
        &mut params,
        50,
    )
    .ok_or_else(degenerate)?;

    let hn = [
        [params[0], params[1], params[2]],
        [params[3], params[4], params[5]],
        [params[6], params[7], 1.0],
    ];
    let t_to_inv = inverse3(&t_to).ok_or_else(degenerate)?;
    let m = mul3(&mul3(&t_to_inv, &hn), &t_from);
    if inverse3(&m).is_none() || m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(degenerate());
    }
    Ok(Homography::new(m))
}

/// The inner corners of a `cols`×`rows` board in its own plane, in mm, row-major:
/// corner `(row i, column j)` is at `(j · square_mm, i · square_mm)`.
pub fn board_points_mm(cols: u32, rows: u32, square_mm: f64) -> Vec<[f64; 2]> {
    (0..rows)
        .flat_map(|i| (0..cols).map(move |j| [f64::from(j) * square_mm, f64::from(i) * square_mm]))
        .collect()
}

/// A board seen in the walking plane: how image pixels map to millimetres in that plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneCalibration {
    /// Image pixels → plane mm; the plane's `x` runs along the board's rows (corner 0 to
    /// corner 1), `y` down its columns, origin at corner 0.
    pub plane_from_image: Homography,
    /// Plane mm → image pixels (the inverse of `plane_from_image`).
    pub image_from_plane: Homography,
    /// Scale at the board's centre: the square root of the area scale of `plane_from_image`
    /// there, in mm per pixel.
    pub mm_per_px: f64,
    /// Where the centre of the board is in the image, pixels.
    pub board_centre: ImagePoint,
    /// RMS distance between the detected corners and the board's corners mapped through
    /// `image_from_plane`, in pixels.
    pub rms_px: f64,
}

/// The plane calibration from one view of a board: `corners` (as found by
/// [`find_checkerboard`](super::find_checkerboard), undistorted first where the lens
/// distortion is known) and the board's `square_mm`.
///
/// # Errors
/// [`CalibError::InvalidSquareSize`] unless `square_mm` is positive and finite;
/// [`CalibError::Degenerate`] when no homography fits.
pub fn calibrate_plane(
    corners: &BoardCorners,
    square_mm: f64,
) -> Result<PlaneCalibration, CalibError> {
    if !(square_mm > 0.0 && square_mm.is_finite()) {
        return Err(CalibError::InvalidSquareSize { square_mm });
    }
    let plane = board_points_mm(corners.cols, corners.rows, square_mm);
    let image: Vec<[f64; 2]> = corners.corners.iter().map(|p| [p.x, p.y]).collect();
    let image_from_plane = fit_homography(&plane, &image)?;
    let plane_from_image = image_from_plane.inverse().ok_or(CalibError::Degenerate {
        what: "homography (singular)",
    })?;
    let centre_mm = [
        f64::from(corners.cols - 1) * square_mm / 2.0,
        f64::from(corners.rows - 1) * square_mm / 2.0,
    ];
    let degenerate = || CalibError::Degenerate {
        what: "homography (board centre at infinity)",
    };
    let centre_px = image_from_plane.apply(centre_mm).ok_or_else(degenerate)?;
    let j = plane_from_image
        .jacobian(centre_px)
        .ok_or_else(degenerate)?;
    let mm_per_px = (j[0][0] * j[1][1] - j[0][1] * j[1][0]).abs().sqrt();
    let mut sum_sq = 0.0;
    for (p, q) in plane.iter().zip(&image) {
        let r = image_from_plane.apply(*p).ok_or_else(degenerate)?;
        sum_sq += (r[0] - q[0]).powi(2) + (r[1] - q[1]).powi(2);
    }
    Ok(PlaneCalibration {
        plane_from_image,
        image_from_plane,
        mm_per_px,
        board_centre: ImagePoint::new(centre_px[0], centre_px[1]),
        rms_px: (sum_sq / image.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_homography_from_exact_points() {
        let truth = Homography::new([[1.2, 0.1, 30.0], [-0.05, 0.9, 40.0], [1e-4, -2e-4, 1.0]]);
        let from: Vec<[f64; 2]> = board_points_mm(9, 6, 25.0);
        let to: Vec<[f64; 2]> = from
            .iter()
            .map(|&p| truth.apply(p).expect("finite"))
            .collect();
        let fit = fit_homography(&from, &to).expect("fits");
        for (p, q) in from.iter().zip(&to) {
            let r = fit.apply(*p).expect("finite");
            assert!((r[0] - q[0]).abs() < 1e-8 && (r[1] - q[1]).abs() < 1e-8);
        }
    }

    #[test]
    fn collinear_points_are_degenerate() {
        let from: Vec<[f64; 2]> = (0..6).map(|i| [f64::from(i), 0.0]).collect();
        assert!(matches!(
            fit_homography(&from, &from),
            Err(CalibError::Degenerate { .. })
        ));
    }

    #[test]
    fn fronto_parallel_board_gives_its_scale() {
        // A board seen straight on at 4 px per mm: 0.25 mm per px everywhere.
        let corners = BoardCorners {
            cols: 4,
            rows: 3,
            corners: board_points_mm(4, 3, 10.0)
                .iter()
                .map(|p| ImagePoint::new(100.0 + 4.0 * p[0], 50.0 + 4.0 * p[1]))
                .collect(),
        };
        let plane = calibrate_plane(&corners, 10.0).expect("calibrates");
        assert!((plane.mm_per_px - 0.25).abs() < 1e-9, "{}", plane.mm_per_px);
        assert!(plane.rms_px < 1e-9);
        let back = plane.plane_from_image.apply([140.0, 90.0]).expect("finite");
        assert!((back[0] - 10.0).abs() < 1e-9 && (back[1] - 10.0).abs() < 1e-9);
    }
}
