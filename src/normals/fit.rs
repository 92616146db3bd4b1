//! Plane fits of neighbourhoods: the covariance of the neighbours' positions and its
//! eigenvector of smallest eigenvalue (in closed form, with a Jacobi solver for 3 x 3
//! symmetric matrices for nearly repeated eigenvalues), a normal with a confidence from the
//! eigenvalues. Shared by the grid search (`grid.rs`, which fits as it finds neighbours) and
//! the neighbour graph (`estimate.rs`), below both.

use std::cmp::Ordering;

use glam::DVec3;

/// The plane fit of one neighbourhood (first entry: the point itself): normal and confidence.
pub fn plane_fit(positions: &[DVec3], neighbours: &[u32]) -> (DVec3, f64) {
    fit_by(neighbours.len(), |t| positions[neighbours[t] as usize])
}

/// The plane fit of the neighbour positions `points` (canonical order, the point itself
/// first): the same arithmetic, so the same bits, as `plane_fit` on their indices.
pub(crate) fn fit_points(points: &[DVec3]) -> (DVec3, f64) {
    fit_by(points.len(), |t| points[t])
}

/// The plane fit of `count` neighbour positions, the `t`-th given by `at(t)`.
#[inline]
fn fit_by(count: usize, at: impl Fn(usize) -> DVec3) -> (DVec3, f64) {
    if count < 3 {
        return (DVec3::Z, 0.0);
    }
    // Coordinates relative to the point itself keep the sums well conditioned far from the
    // origin (LiDAR coordinates in the millions).
    let origin = at(0);
    let mut mean = DVec3::ZERO;
    for t in 0..count {
        mean += at(t) - origin;
    }
    mean /= count as f64;
    let mut c = [0.0f64; 6]; // xx xy xz yy yz zz
    for t in 0..count {
        let d = at(t) - origin - mean;
        c[0] += d.x * d.x;
        c[1] += d.x * d.y;
        c[2] += d.x * d.z;
        c[3] += d.y * d.y;
        c[4] += d.y * d.z;
        c[5] += d.z * d.z;
    }
    let matrix = [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]];
    let total = c[0] + c[3] + c[5];
    let Some((smallest, normal)) = smallest_eigenpair(matrix) else {
        return (DVec3::Z, 0.0);
    };
    if total.partial_cmp(&0.0) != Some(Ordering::Greater) || !normal.is_finite() {
        return (DVec3::Z, 0.0);
    }
    let variation = smallest.max(0.0) / total;
    let confidence = (1.0 - 3.0 * variation).clamp(0.0, 1.0);
    (canonical_sign(normal), confidence)
}

/// The smallest eigenvalue of a symmetric 3 x 3 matrix and a unit eigenvector of it, in
/// closed form: the eigenvalues by the trigonometric solution of the characteristic cubic
/// (Smith 1961), the eigenvector as the largest cross product of two rows of `m - λ I`. Falls
/// back to the Jacobi solver when the two smallest eigenvalues are too close for the cross
/// product to be accurate; `None` when the matrix is a multiple of the identity (every
/// direction is an eigenvector: no plane) or not finite.
pub fn smallest_eigenpair(m: [[f64; 3]; 3]) -> Option<(f64, DVec3)> {
    let off = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let (d0, d1, d2) = (m[0][0] - q, m[1][1] - q, m[2][2] - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off;
    if !p2.is_finite() || p2 <= 0.0 {
        return None;
    }
    let p = (p2 / 6.0).sqrt();
    let b = [
        [d0 / p, m[0][1] / p, m[0][2] / p],
        [m[1][0] / p, d1 / p, m[1][2] / p],
        [m[2][0] / p, m[2][1] / p, d2 / p],
    ];
    let det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1])
        - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
        + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    // The cross product loses accuracy as the gap to the middle eigenvalue closes.
    if middle - smallest < 1e-6 * (largest - smallest) {
        let (values, vectors) = symmetric_eigen3(m);
        return Some((values[0], vectors[0]));
    }
    let row = |i: usize| {
        DVec3::new(m[i][0], m[i][1], m[i][2])
            - DVec3::new(
                f64::from(u8::from(i == 0)),
                f64::from(u8::from(i == 1)),
                f64::from(u8::from(i == 2)),
            ) * smallest
    };
    let (r0, r1, r2) = (row(0), row(1), row(2));
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = candidates
        .iter()
        .copied()
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .unwrap_or(DVec3::ZERO);
    let length = best.length();
    if !(length.is_finite() && length > 0.0) {
        let (values, vectors) = symmetric_eigen3(m);
        return Some((values[0], vectors[0]));
    }
    Some((smallest, best / length))
}

/// Flips `n` so that its component of largest magnitude is positive (a deterministic sign
/// before orientation).
pub fn canonical_sign(n: DVec3) -> DVec3 {
    let a = n.abs();
    let major = if a.x >= a.y && a.x >= a.z {
        n.x
    } else if a.y >= a.z {
        n.y
    } else {
        n.z
    };
    if major < 0.0 {
        -n
    } else {
        n
    }
}

/// Eigen decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations: eigenvalues in
/// increasing order and their unit eigenvectors.
pub fn symmetric_eigen3(m: [[f64; 3]; 3]) -> ([f64; 3], [DVec3; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..32 {
        if a[0][1] == 0.0 && a[0][2] == 0.0 && a[1][2] == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            rotate(&mut a, &mut v, p, q);
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]).then(i.cmp(&j)));
    let column = |c: usize| DVec3::new(v[0][c], v[1][c], v[2][c]);
    (
        [
            a[order[0]][order[0]],
            a[order[1]][order[1]],
            a[order[2]][order[2]],
        ],
        [column(order[0]), column(order[1]), column(order[2])],
    )
}

/// One Jacobi rotation zeroing `a[p][q]`, accumulated into the eigenvector columns `v`.
fn rotate(a: &mut [[f64; 3]; 3], v: &mut [[f64; 3]; 3], p: usize, q: usize) {
    let apq = a[p][q];
    // An off-diagonal entry below the rounding of its diagonal pair is zero for good (this
    // is what ends the sweeps).
    if apq.abs() <= 0.5 * f64::EPSILON * (a[p][p].abs() + a[q][q].abs()) {
        a[p][q] = 0.0;
        a[q][p] = 0.0;
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    a[p][p] -= t * apq;
    a[q][q] += t * apq;
    a[p][q] = 0.0;
    a[q][p] = 0.0;
    let r = 3 - p - q;
    let (arp, arq) = (a[r][p], a[r][q]);
    a[r][p] = c * arp - s * arq;
    a[p][r] = a[r][p];
    a[r][q] = s * arp + c * arq;
    a[q][r] = a[r][q];
    for row in v.iter_mut() {
        let (vp, vq) = (row[p], row[q]);
        row[p] = c * vp - s * vq;
        row[q] = s * vp + c * vq;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat_vec(m: &[[f64; 3]; 3], v: DVec3) -> DVec3 {
        DVec3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }

    #[test]
    fn jacobi_recovers_eigenpairs_of_random_symmetric_matrices() {
        let mut rng = crate::sample::Rng::new(7);
        for _ in 0..200 {
            let mut m = [[0.0; 3]; 3];
            for (i, j) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)] {
                m[i][j] = rng.range(-2.0, 2.0);
                m[j][i] = m[i][j];
            }
            let (values, vectors) = symmetric_eigen3(m);
            assert!(values[0] <= values[1] && values[1] <= values[2]);
            for (lambda, v) in values.iter().zip(&vectors) {
                assert!((v.length() - 1.0).abs() < 1e-12);
                let residual = mat_vec(&m, *v) - *v * *lambda;
                assert!(residual.length() < 1e-10, "residual {residual:?}");
            }
            assert!(vectors[0].dot(vectors[1]).abs() < 1e-10);
            let trace = m[0][0] + m[1][1] + m[2][2];
            assert!((values.iter().sum::<f64>() - trace).abs() < 1e-10);
        }
    }

    #[test]
    fn closed_form_smallest_eigenpair_matches_jacobi() {
        let mut rng = crate::sample::Rng::new(8);
        for round in 0..500 {
            // Flat covariances (a plane with some thickness) and arbitrary ones.
            let thickness = if round % 2 == 0 { 1e-4 } else { 1.0 };
            let axes = [
                DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ),
                DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ),
            ];
            let normal = axes[0].cross(axes[1]).normalize();
            let u = axes[0].normalize();
            let w = normal.cross(u);
            let (lu, lw, ln) = (
                rng.range(1.0, 3.0),
                rng.range(0.5, 2.0),
                thickness * rng.range(0.0, 0.4),
            );
            let mut m = [[0.0; 3]; 3];
            for (l, v) in [(lu, u), (lw, w), (ln, normal)] {
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] += l * v[i] * v[j];
                    }
                }
            }
            let (value, vector) = smallest_eigenpair(m).expect("not isotropic");
            let (values, vectors) = symmetric_eigen3(m);
            assert!((value - values[0]).abs() < 1e-9, "{value} vs {}", values[0]);
            assert!(
                vector.dot(vectors[0]).abs() > 1.0 - 1e-9,
                "{vector} vs {}",
                vectors[0]
            );
            let residual = mat_vec(&m, vector) - vector * value;
            assert!(residual.length() < 1e-9);
        }
        assert!(smallest_eigenpair([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]).is_none());
        let (value, vector) =
            smallest_eigenpair([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]).expect("diag");
        assert!((value - 1.0).abs() < 1e-12 && vector.y.abs() > 1.0 - 1e-12);
    }

    #[test]
    fn jacobi_handles_diagonal_and_repeated_eigenvalues() {
        let (values, vectors) =
            symmetric_eigen3([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(values, [1.0, 2.0, 3.0]);
        assert_eq!(vectors[0], DVec3::Y);
        let (values, _) = symmetric_eigen3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(values, [1.0, 1.0, 1.0]);
    }
}
