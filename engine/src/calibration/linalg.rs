//! Small dense linear algebra for the calibration solvers.
//!
//! The problems here have tens of unknowns (a homography has 8, a camera with 13 views 87),
//! so plain row-major `Vec<f64>` matrices, Jacobi eigen-decomposition and Cholesky solves are
//! enough and keep the engine free of a linear-algebra dependency.

/// A 3×3 matrix, row-major.
pub(crate) type Mat3 = [[f64; 3]; 3];

/// `a * b`.
pub(crate) fn mul3(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// `a * v`.
pub(crate) fn mul3_vec(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// The transpose of `a`.
pub(crate) fn transpose3(a: &Mat3) -> Mat3 {
    let mut t = [[0.0; 3]; 3];
    for (i, row) in a.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            t[j][i] = v;
        }
    }
    t
}

/// The determinant of `a`.
pub(crate) fn det3(a: &Mat3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// The inverse of `a`, or `None` when it is (numerically) singular.
pub(crate) fn inverse3(a: &Mat3) -> Option<Mat3> {
    let det = det3(a);
    let scale = a.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if !det.is_finite() || scale == 0.0 || det.abs() <= 1e-14 * scale.powi(3) {
        return None;
    }
    let inv_det = 1.0 / det;
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
    Some([
        [
            c(1, 1, 2, 2) * inv_det,
            -c(0, 1, 2, 2) * inv_det,
            c(0, 1, 1, 2) * inv_det,
        ],
        [
            -c(1, 0, 2, 2) * inv_det,
            c(0, 0, 2, 2) * inv_det,
            -c(0, 0, 1, 2) * inv_det,
        ],
        [
            c(1, 0, 2, 1) * inv_det,
            -c(0, 0, 2, 1) * inv_det,
            c(0, 0, 1, 1) * inv_det,
        ],
    ])
}

/// The cross product `a × b`.
pub(crate) fn cross3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The Euclidean norm of `v`.
pub(crate) fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Eigen-decomposition of the symmetric `n`×`n` matrix `a` (row-major) by cyclic Jacobi
/// rotations. Returns the eigenvalues in ascending order and the matching unit eigenvectors.
pub(crate) fn symmetric_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    debug_assert_eq!(a.len(), n * n);
    let mut m = a.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let total: f64 = m.iter().map(|x| x * x).sum::<f64>().sqrt();
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * n + j] * m[i * n + j])
            .sum::<f64>()
            .sqrt();
        if off <= 1e-15 * total || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in (p + 1)..n {
                let apq = m[p * n + q];
                if apq.abs() <= f64::MIN_POSITIVE {
                    continue;
                }
                let app = m[p * n + p];
                let aqq = m[q * n + q];
                let theta = (aqq - app) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let mkp = m[k * n + p];
                    let mkq = m[k * n + q];
                    m[k * n + p] = c * mkp - s * mkq;
                    m[k * n + q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let mpk = m[p * n + k];
                    let mqk = m[q * n + k];
                    m[p * n + k] = c * mpk - s * mqk;
                    m[q * n + k] = s * mpk + c * mqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| m[i * n + i].total_cmp(&m[j * n + j]));
    let values = order.iter().map(|&i| m[i * n + i]).collect();
    let vectors = order
        .iter()
        .map(|&j| (0..n).map(|k| v[k * n + j]).collect())
        .collect();
    (values, vectors)
}

/// The unit vector `x` minimising `|A x|` for the rows of `A` given as `ata = AᵀA`.
pub(crate) fn null_vector(ata: &[f64], n: usize) -> Vec<f64> {
    let (_, vectors) = symmetric_eigen(ata, n);
    vectors.into_iter().next().unwrap_or_default()
}

/// Solves `a x = b` for a symmetric positive definite `n`×`n` matrix `a` (row-major) by
/// Cholesky decomposition; `None` when `a` is not positive definite.
pub(crate) fn solve_spd(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut sum = a[i * n + j];
            for k in 0..j {
                sum -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if sum <= 0.0 || !sum.is_finite() {
                    return None;
                }
                l[i * n + i] = sum.sqrt();
            } else {
                l[i * n + j] = sum / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut sum = b[i];
        for k in 0..i {
            sum -= l[i * n + k] * y[k];
        }
        y[i] = sum / l[i * n + i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let mut sum = y[i];
        for k in (i + 1)..n {
            sum -= l[k * n + i] * x[k];
        }
        x[i] = sum / l[i * n + i];
    }
    Some(x)
}

/// The rotation matrix of the rotation vector `r` (axis times angle in radians, Rodrigues).
pub(crate) fn rotation_from_vector(r: [f64; 3]) -> Mat3 {
    let theta = norm3(r);
    if theta < 1e-12 {
        // First order: I + [r]x.
        return [[1.0, -r[2], r[1]], [r[2], 1.0, -r[0]], [-r[1], r[0], 1.0]];
    }
    let k = [r[0] / theta, r[1] / theta, r[2] / theta];
    let (s, c) = theta.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}

/// The rotation vector of the rotation matrix `rot` (inverse of [`rotation_from_vector`]).
pub(crate) fn vector_from_rotation(rot: &Mat3) -> [f64; 3] {
    let trace = rot[0][0] + rot[1][1] + rot[2][2];
    let cos = ((trace - 1.0) / 2.0).clamp(-1.0, 1.0);
    let theta = cos.acos();
    let w = [
        rot[2][1] - rot[1][2],
        rot[0][2] - rot[2][0],
        rot[1][0] - rot[0][1],
    ];
    if theta < 1e-9 {
        return [w[0] / 2.0, w[1] / 2.0, w[2] / 2.0];
    }
    if std::f64::consts::PI - theta > 1e-3 {
        let f = theta / (2.0 * theta.sin());
        return [w[0] * f, w[1] * f, w[2] * f];
    }
    // Near π, sin θ is too small to divide by: R = cos θ I + (1 − cos θ) k kᵀ + sin θ [k]×,
    // so the axis comes from the symmetric part, its sign from `w = 2 sin θ k`.
    let one_minus_cos = 1.0 - cos;
    let sq = [
        ((rot[0][0] - cos) / one_minus_cos).max(0.0),
        ((rot[1][1] - cos) / one_minus_cos).max(0.0),
        ((rot[2][2] - cos) / one_minus_cos).max(0.0),
    ];
    let i = (0..3).max_by(|&a, &b| sq[a].total_cmp(&sq[b])).unwrap_or(0);
    let ki = sq[i].sqrt();
    let mut k = [0.0; 3];
    k[i] = ki;
    for j in 0..3 {
        if j != i {
            k[j] = (rot[i][j] + rot[j][i]) / (2.0 * one_minus_cos * ki);
        }
    }
    if k[0] * w[0] + k[1] * w[1] + k[2] * w[2] < 0.0 {
        k = [-k[0], -k[1], -k[2]];
    }
    let nk = norm3(k);
    [k[0] / nk * theta, k[1] / nk * theta, k[2] / nk * theta]
}

/// The rotation nearest to `m` in the Frobenius sense: `m (mᵀm)^(-1/2)`.
pub(crate) fn nearest_rotation(m: &Mat3) -> Option<Mat3> {
    let mtm = mul3(&transpose3(m), m);
    let flat: Vec<f64> = mtm.iter().flatten().copied().collect();
    let (values, vectors) = symmetric_eigen(&flat, 3);
    if values.iter().any(|&l| l <= 1e-15) {
        return None;
    }
    let mut inv_sqrt = [[0.0; 3]; 3];
    for (l, v) in values.iter().zip(&vectors) {
        let f = 1.0 / l.sqrt();
        for i in 0..3 {
            for j in 0..3 {
                inv_sqrt[i][j] += f * v[i] * v[j];
            }
        }
    }
    let r = mul3(m, &inv_sqrt);
    (det3(&r) > 0.0).then_some(r)
}

/// A nonlinear least-squares problem for [`levenberg_marquardt`].
pub(crate) trait LeastSquares {
    /// Half the sum of squared residuals at `params`, or `None` where they are undefined.
    fn cost(&self, params: &[f64]) -> Option<f64>;

    /// The Gauss–Newton normal equations at `params`: `JᵀJ` (row-major, n×n) and `Jᵀr`,
    /// where `r` are the residuals and `J` their Jacobian.
    fn normal_equations(&self, params: &[f64]) -> Option<(Vec<f64>, Vec<f64>)>;
}

/// Minimises `problem` from `params` (updated in place) by Levenberg–Marquardt with
/// Marquardt's diagonal scaling. Returns the final cost.
pub(crate) fn levenberg_marquardt(
    problem: &impl LeastSquares,
    params: &mut [f64],
    max_iterations: u32,
) -> Option<f64> {
    let n = params.len();
    let mut cost = problem.cost(params)?;
    let mut lambda = 1e-3;
    let mut trial = vec![0.0; n];
    for _ in 0..max_iterations {
        let Some((jtj, jtr)) = problem.normal_equations(params) else {
            break;
        };
        let mut improved = false;
        while lambda < 1e12 {
            let mut a = jtj.clone();
            for i in 0..n {
                let d = jtj[i * n + i].max(1e-12);
                a[i * n + i] += lambda * d;
            }
            let neg: Vec<f64> = jtr.iter().map(|g| -g).collect();
            let Some(step) = solve_spd(&a, &neg, n) else {
                lambda *= 10.0;
                continue;
            };
            for i in 0..n {
                trial[i] = params[i] + step[i];
            }
            match problem.cost(&trial) {
                Some(c) if c < cost => {
                    let decrease = cost - c;
                    params.copy_from_slice(&trial);
                    cost = c;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    let step_norm: f64 = step.iter().map(|s| s * s).sum::<f64>().sqrt();
                    let param_norm: f64 = params.iter().map(|s| s * s).sum::<f64>().sqrt();
                    if decrease <= 1e-14 * cost.max(1e-30)
                        || step_norm <= 1e-12 * (param_norm + 1e-12)
                    {
                        return Some(cost);
                    }
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    Some(cost)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_of_a_known_symmetric_matrix() {
        // Eigenvalues of [[2, 1], [1, 2]] are 1 and 3.
        let (values, vectors) = symmetric_eigen(&[2.0, 1.0, 1.0, 2.0], 2);
        assert!((values[0] - 1.0).abs() < 1e-12 && (values[1] - 3.0).abs() < 1e-12);
        assert!((vectors[0][0] + vectors[0][1]).abs() < 1e-12);
    }

    #[test]
    fn cholesky_solves_a_known_system() {
        let a = [4.0, 2.0, 2.0, 3.0];
        let x = solve_spd(&a, &[2.0, 1.0], 2).expect("positive definite");
        assert!((x[0] - 0.5).abs() < 1e-12 && x[1].abs() < 1e-12);
    }

    #[test]
    fn rotation_vector_round_trips() {
        for r in [
            [0.1, -0.2, 0.3],
            [0.0, 0.0, 0.0],
            [3.0, 0.5, -0.2],
            [0.0, std::f64::consts::PI - 1e-4, 0.0],
            [0.3, 0.0, -3.125],
        ] {
            let back = vector_from_rotation(&rotation_from_vector(r));
            let rot_a = rotation_from_vector(r);
            let rot_b = rotation_from_vector(back);
            for i in 0..3 {
                for j in 0..3 {
                    assert!(
                        (rot_a[i][j] - rot_b[i][j]).abs() < 1e-9,
                        "{r:?} -> {back:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn inverse_times_matrix_is_identity() {
        let m = [[2.0, 0.5, 1.0], [0.1, 3.0, -1.0], [0.0, 0.2, 1.0]];
        let p = mul3(&m, &inverse3(&m).expect("invertible"));
        for (i, row) in p.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }
}
