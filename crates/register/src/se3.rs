//! SE(3) helpers: the perturbation all three methods linearize in.
//!
//! A step `δ = [ω, v]` (rotation first, as small_gicp orders it) updates a pose on the
//! left, in the target frame: `δ ⊕ T = (exp(ω)·R, exp(ω)·t + v)`. A transformed point
//! `x = T p` then moves as `x(δ) = exp(ω)·x + v`, with the Jacobian `∂x/∂δ = [-[x]×, I]`
//! and (for NDT's Hessian) `∂²x/∂ωᵢ∂ωⱼ = ½([eᵢ]×[eⱼ]× + [eⱼ]×[eᵢ]×)·x`: everything is
//! computed from the world point, with no per-point rotation of covariances.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// The cross-product matrix `[v]×`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `δ ⊕ T`: rotation `exp(ω)` and translation `v` applied in the target frame.
pub fn retract(t: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let w = delta.fixed_rows::<3>(0).into_owned();
    let v = delta.fixed_rows::<3>(3).into_owned();
    let q = UnitQuaternion::from_scaled_axis(w);
    Isometry3::from_parts(Translation3::from(q * t.translation.vector + v), q * t.rotation)
}

/// Translation (m) and rotation angle (rad) of `a⁻¹·b`.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic Jacobian of `x(δ)` against central differences.
    #[test]
    fn jacobian_matches_finite_differences() {
        let t = Isometry3::new(Vector3::new(0.3, -1.0, 2.0), Vector3::new(0.2, -0.4, 0.9));
        let p = Vector3::new(1.5, -0.7, 0.25);
        let c = Matrix3::new(2.0, 0.3, 0.1, 0.3, 1.0, -0.2, 0.1, -0.2, 0.5);
        let r = Vector3::new(0.1, 0.2, -0.3);
        // Cost ½ rᵀ M r with r(δ) = target - x(δ); M in the target frame.
        let m = c;
        let target = t * nalgebra::Point3::from(p) + r;
        let cost = |d: &Vector6<f64>| {
            let x = retract(&t, d) * nalgebra::Point3::from(p);
            let e = target - x;
            0.5 * e.dot(&(m * e))
        };
        let x = (t * nalgebra::Point3::from(p)).coords;
        let mut acc = crate::optimize::Terms::zero();
        acc.add_hessian(&x, &crate::sym::upper(&m), 1.0);
        acc.add_gradient(&x, &(m * r), 1.0);
        let lin = acc.linearized();
        let (h, aty) = (lin.h, lin.b);
        let grad = -aty; // b = Jᵣᵀ M r = -Aᵀ y
        for i in 0..6 {
            let mut d = Vector6::zeros();
            d[i] = 1e-6;
            let num = (cost(&d) - cost(&-d)) / 2e-6;
            assert!((num - grad[i]).abs() < 1e-6, "gradient {i}: {num} vs {}", grad[i]);
        }
        // Gauss-Newton H is Jᵀ M J: check it against the Jacobian by differences.
        let mut jac = nalgebra::Matrix3x6::zeros();
        for i in 0..6 {
            let mut d = Vector6::zeros();
            d[i] = 1e-6;
            let col =
                (retract(&t, &d) * nalgebra::Point3::from(p) - retract(&t, &-d) * nalgebra::Point3::from(p)) / 2e-6;
            jac.set_column(i, &col);
        }
        let h_num = jac.transpose() * m * jac;
        assert!((h - h_num).amax() < 1e-5, "{h} vs {h_num}");
    }
}
