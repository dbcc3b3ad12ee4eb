//! Symmetric 3x3 matrices as their upper triangle `[xx, xy, xz, yy, yz, zz]`: the
//! covariances and weights of every method, and the blocks of the Hessian sums.

use nalgebra::{Matrix3, Vector3};

/// A symmetric 3x3 matrix: `[xx, xy, xz, yy, yz, zz]`.
pub(crate) type Sym3 = [f64; 6];

/// The upper triangle of `m` (assumed symmetric).
#[inline]
pub(crate) fn upper(m: &Matrix3<f64>) -> Sym3 {
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(1, 2)], m[(2, 2)]]
}

/// The full matrix.
#[inline]
pub(crate) fn full(s: &Sym3) -> Matrix3<f64> {
    Matrix3::new(s[0], s[1], s[2], s[1], s[3], s[4], s[2], s[4], s[5])
}

/// `a + b`.
#[inline]
pub(crate) fn add(a: &Sym3, b: &Sym3) -> Sym3 {
    std::array::from_fn(|k| a[k] + b[k])
}

/// `S v`.
#[inline]
pub(crate) fn mul(s: &Sym3, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        s[0] * v.x + s[1] * v.y + s[2] * v.z,
        s[1] * v.x + s[3] * v.y + s[4] * v.z,
        s[2] * v.x + s[4] * v.y + s[5] * v.z,
    )
}

/// `R C Rᵀ`: a covariance rotated into the target frame (six entries instead of two full
/// 3x3 products).
#[inline]
pub(crate) fn rotated(rot: &Matrix3<f64>, c: &Matrix3<f32>) -> Sym3 {
    let rc = rot * c.cast::<f64>();
    let e = |i: usize, j: usize| rc[(i, 0)] * rot[(j, 0)] + rc[(i, 1)] * rot[(j, 1)] + rc[(i, 2)] * rot[(j, 2)];
    [e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2)]
}

/// The inverse by cofactors; `None` when singular (a zero or non-finite determinant), as
/// `try_inverse`.
#[inline]
pub(crate) fn inverse(a: &Sym3) -> Option<Sym3> {
    let [a00, a01, a02, a11, a12, a22] = *a;
    let c00 = a11 * a22 - a12 * a12;
    let c01 = a02 * a12 - a01 * a22;
    let c02 = a01 * a12 - a02 * a11;
    let det = a00 * c00 + a01 * c01 + a02 * c02;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let c11 = a00 * a22 - a02 * a02;
    let c12 = a01 * a02 - a00 * a12;
    let c22 = a00 * a11 - a01 * a01;
    Some([c00 * inv, c01 * inv, c02 * inv, c11 * inv, c12 * inv, c22 * inv])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// The symmetric helpers against nalgebra's general products and inverse.
    #[test]
    fn symmetric_rotation_and_inverse_match_nalgebra() {
        let rot = Rotation3::from_euler_angles(0.3, -1.1, 2.4).into_inner();
        let a = Matrix3::new(2.0f32, 0.3, -0.1, 0.3, 1.0, 0.2, -0.1, 0.2, 0.05);
        let m = rot * a.cast::<f64>() * rot.transpose();
        let r = rotated(&rot, &a);
        assert!(r.iter().zip(upper(&m)).all(|(x, y)| (x - y).abs() < 1e-12), "{r:?} vs {m}");
        assert!((full(&r) - m).amax() < 1e-12);
        let v = Vector3::new(0.4, -1.3, 2.2);
        assert!((mul(&r, &v) - m * v).amax() < 1e-12);
        let inv = inverse(&r).expect("positive definite");
        let expect = m.try_inverse().expect("invertible");
        assert!(inv.iter().zip(upper(&expect)).all(|(x, y)| (x - y).abs() < 1e-9 * y.abs().max(1.0)));
        assert_eq!(inverse(&[1.0, 1.0, 0.0, 1.0, 0.0, 1.0]), None, "a singular matrix");
        assert_eq!(inverse(&[f64::NAN, 0.0, 0.0, 1.0, 0.0, 1.0]), None);
    }
}
