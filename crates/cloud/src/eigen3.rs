//! Closed-form eigen-decomposition of a symmetric 3x3 matrix.
//!
//! Eigenvalues from the roots of the characteristic cubic (trigonometric form, on the
//! matrix scaled to unit magnitude); eigenvectors as the kernel of `A - λI` from cross
//! products of its columns, the best-separated eigenvalue first. About 20x faster than an
//! iterative solver, which matters when every point of a cloud needs one (normals and
//! GICP covariances).

use nalgebra::{Matrix3, Vector3};

/// Eigenvalues in ascending order and the matching unit eigenvectors (columns).
pub fn symmetric_eigen(m: &Matrix3<f64>) -> ([f64; 3], Matrix3<f64>) {
    let scale = m.amax();
    if scale == 0.0 || !scale.is_finite() {
        return ([0.0; 3], Matrix3::identity());
    }
    let a = m / scale;
    let roots = cubic_roots(&a);
    let eps = f64::EPSILON;
    if roots[2] - roots[0] <= eps {
        return (roots.map(|r| r * scale), Matrix3::identity());
    }
    let d0 = roots[2] - roots[1];
    let d1 = roots[1] - roots[0];
    // k: the eigenvalue farther from the other two; l: the opposite end.
    let (k, l) = if d0 > d1 { (2, 0) } else { (0, 2) };
    let mut vecs = Matrix3::zeros();
    let vk = kernel(&(a - Matrix3::from_diagonal_element(roots[k])));
    vecs.set_column(k, &vk);
    let vl = if d0.min(d1) <= 2.0 * eps * d0.max(d1) {
        any_orthogonal(&vk)
    } else {
        let v = kernel(&(a - Matrix3::from_diagonal_element(roots[l])));
        (v - vk * vk.dot(&v)).normalize()
    };
    vecs.set_column(l, &vl);
    let v1 = vecs.column(2).cross(&vecs.column(0)).normalize();
    vecs.set_column(1, &v1);
    (roots.map(|r| r * scale), vecs)
}

/// Roots of `det(A - λI) = 0`, ascending.
fn cubic_roots(m: &Matrix3<f64>) -> [f64; 3] {
    let shift = m.trace() / 3.0;
    let b = m - Matrix3::from_diagonal_element(shift);
    let (m00, m01, m02, m11, m12, m22) = (b[(0, 0)], b[(0, 1)], b[(0, 2)], b[(1, 1)], b[(1, 2)], b[(2, 2)]);
    let c0 = m00 * m11 * m22 + 2.0 * m01 * m02 * m12 - m00 * m12 * m12 - m11 * m02 * m02 - m22 * m01 * m01;
    let c1 = m00 * m11 - m01 * m01 + m00 * m22 - m02 * m02 + m11 * m22 - m12 * m12;
    let c2 = m00 + m11 + m22;
    let c2_3 = c2 / 3.0;
    let a_3 = ((c2 * c2_3 - c1) / 3.0).max(0.0);
    let half_b = 0.5 * (c0 + c2_3 * (2.0 * c2_3 * c2_3 - c1));
    let q = (a_3 * a_3 * a_3 - half_b * half_b).max(0.0);
    let rho = a_3.sqrt();
    let theta = q.sqrt().atan2(half_b) / 3.0;
    let (s, c) = theta.sin_cos();
    let sqrt3 = 3f64.sqrt();
    let mut r = [c2_3 - rho * (c + sqrt3 * s), c2_3 - rho * (c - sqrt3 * s), c2_3 + 2.0 * rho * c];
    r.sort_by(f64::total_cmp);
    r.map(|x| x + shift)
}

/// A unit vector in the kernel of a rank-2 (or less) symmetric matrix.
fn kernel(m: &Matrix3<f64>) -> Vector3<f64> {
    let i0 = (0..3).max_by(|&i, &j| m[(i, i)].abs().total_cmp(&m[(j, j)].abs())).unwrap_or(0);
    let c0 = m.column(i0).into_owned();
    let n0 = c0.cross(&m.column((i0 + 1) % 3));
    let n1 = c0.cross(&m.column((i0 + 2) % 3));
    let best = if n0.norm_squared() > n1.norm_squared() { n0 } else { n1 };
    let norm = best.norm();
    if norm > 0.0 && norm.is_finite() {
        best / norm
    } else if c0.norm_squared() > 0.0 {
        // Rank one: any vector orthogonal to the column spans part of the kernel.
        any_orthogonal(&c0.normalize())
    } else {
        Vector3::z()
    }
}

/// A unit vector orthogonal to the unit vector `v`.
fn any_orthogonal(v: &Vector3<f64>) -> Vector3<f64> {
    let other = if v.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    v.cross(&other).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(m: Matrix3<f64>) {
        let (vals, vecs) = symmetric_eigen(&m);
        let mut reference: Vec<f64> = nalgebra::SymmetricEigen::new(m).eigenvalues.iter().copied().collect();
        reference.sort_by(f64::total_cmp);
        let tol = 1e-7 * m.amax().max(1e-300);
        for i in 0..3 {
            assert!((vals[i] - reference[i]).abs() <= tol, "{m} eigenvalues {vals:?} vs {reference:?}");
            let v = vecs.column(i);
            assert!((v.norm() - 1.0).abs() < 1e-9);
            let resid = (m * v - v * vals[i]).norm();
            assert!(resid <= 1e-6 * m.amax().max(1e-300), "{m} residual {resid} for {i}");
        }
        assert!((vecs.transpose() * vecs - Matrix3::identity()).amax() < 1e-7);
    }

    #[test]
    fn agrees_with_the_iterative_solver() {
        let mut s = 1u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..2000 {
            let a = Matrix3::from_fn(|_, _| r());
            check(a * a.transpose());
        }
    }

    #[test]
    fn degenerate_cases() {
        check(Matrix3::zeros());
        check(Matrix3::identity());
        check(Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1e-3)));
        check(Matrix3::from_diagonal(&Vector3::new(5.0, 0.0, 0.0)));
        let v = Vector3::new(1.0, 2.0, 3.0).normalize();
        check(v * v.transpose()); // a line: rank one
        check(Matrix3::identity() - v * v.transpose() * 0.999); // a plane
    }
}
