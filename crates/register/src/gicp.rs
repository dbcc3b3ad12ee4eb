//! GICP (Segal et al., RSS 2009; paper eq. 2-4): each source point `p` with covariance
//! `C_s` is matched to its nearest target point `q` with `C_t`, and the residual
//! `d = q - T p` is weighted by `(C_t + R C_s Rᵀ)⁻¹` (eq. 4).

use crate::error::{Error, Result};
use crate::kernel::RobustKernel;
use crate::optimize::{Objective, OptimizerOptions, Pose, Terms, optimize};
use crate::result::{Registration, finish};
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use storey_cloud::{CovarianceOptions, KdTree, NearestNeighbors, Point, estimate_covariances};

/// A cloud ready for GICP-family registration: finite points, their KD-tree and their
/// (regularized) covariances. Built once and reused, as a target or as a source.
#[derive(Clone, Debug)]
pub struct GaussianCloud {
    /// The points (non-finite ones removed).
    pub points: Vec<Point>,
    /// One covariance per point.
    pub covariances: Vec<Matrix3<f32>>,
    /// KD-tree over `points`.
    pub tree: KdTree,
}

impl GaussianCloud {
    /// Builds the tree and the covariances of `points` (`what` names the cloud in errors).
    pub fn new(mut points: Vec<Point>, covariance: &CovarianceOptions, what: &'static str) -> Result<Self> {
        points.retain(|p| p.iter().all(|c| c.is_finite()));
        if points.is_empty() {
            return Err(Error::Empty(what));
        }
        let tree = KdTree::build(&points);
        let covariances =
            estimate_covariances(&points, &tree, covariance).map_err(|source| Error::Cloud { what, source })?;
        Ok(GaussianCloud { points, covariances: covariances.covariances, tree })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when empty (never, for a cloud built by [`GaussianCloud::new`]).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// GICP settings (defaults as small_gicp's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GicpOptions {
    /// Correspondences farther than this are ignored (m).
    pub max_correspondence_m: f64,
    /// Down-weighting of large residuals.
    pub kernel: RobustKernel,
    /// Iteration settings.
    pub optimizer: OptimizerOptions,
    /// Measure [`Registration::fitness`], `overlap` and `inlier_rmse_m` after the align
    /// (one nearest-neighbour query per source point); off, they are NaN.
    pub fit_measures: bool,
}

impl Default for GicpOptions {
    fn default() -> Self {
        GicpOptions {
            max_correspondence_m: 1.0,
            kernel: RobustKernel::None,
            optimizer: OptimizerOptions::default(),
            fit_measures: true,
        }
    }
}

pub(crate) fn to_v(p: &Point) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

pub(crate) fn to_p(v: &Point3<f64>) -> Point {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The upper triangle (xx, xy, xz, yy, yz, zz) of `R C Rᵀ`: a covariance rotated into
/// the target frame, symmetric, so six entries instead of two full 3x3 products.
#[inline]
pub(crate) fn rotated(rot: &Matrix3<f64>, c: &Matrix3<f32>) -> [f64; 6] {
    let c = c.cast::<f64>();
    let rc = rot * c;
    let e = |i: usize, j: usize| rc[(i, 0)] * rot[(j, 0)] + rc[(i, 1)] * rot[(j, 1)] + rc[(i, 2)] * rot[(j, 2)];
    [e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2)]
}

/// The upper triangle of a 3x3 matrix.
#[inline]
pub(crate) fn upper(m: &Matrix3<f64>) -> [f64; 6] {
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(1, 2)], m[(2, 2)]]
}

/// `a + b` for two upper triangles.
#[inline]
pub(crate) fn add_upper(a: &[f64; 6], b: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|k| a[k] + b[k])
}

/// The inverse of a symmetric 3x3 matrix by its cofactors (upper triangles); `None` when
/// it is singular (a zero or non-finite determinant), as `try_inverse`.
#[inline]
pub(crate) fn inverse_upper(a: &[f64; 6]) -> Option<[f64; 6]> {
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

/// The terms of one Mahalanobis residual `r` of the transformed point `x` with weight `m`
/// (eq. 4; target frame; `m` symmetric, its upper triangle).
pub(crate) fn mahalanobis_terms(
    x: &Vector3<f64>,
    m: &[f64; 6],
    r: &Vector3<f64>,
    kernel: &RobustKernel,
    derivatives: bool,
    acc: &mut Terms,
) {
    let [m00, m01, m02, m11, m12, m22] = *m;
    let mr = Vector3::new(
        m00 * r.x + m01 * r.y + m02 * r.z,
        m01 * r.x + m11 * r.y + m12 * r.z,
        m02 * r.x + m12 * r.y + m22 * r.z,
    );
    let e2 = r.dot(&mr);
    let (w, rho) = kernel.weigh(e2);
    acc.error += rho;
    acc.inliers += 1;
    if derivatives {
        acc.add_hessian(x, m, w);
        acc.add_gradient(x, &mr, -w);
    }
}

struct GicpObjective<'a> {
    target: &'a GaussianCloud,
    source: &'a GaussianCloud,
    max_sq: f32,
    kernel: RobustKernel,
}

impl Objective for GicpObjective<'_> {
    fn len(&self) -> usize {
        self.source.len()
    }

    fn accumulate(&self, i: usize, t: &Pose, derivatives: bool, acc: &mut Terms) {
        let x = t.apply(&to_v(&self.source.points[i]));
        let Some(nn) = self.target.tree.nearest(&[x.x as f32, x.y as f32, x.z as f32], self.max_sq) else { return };
        let j = nn.index as usize;
        // eq. (3): C_t + R C_s Rᵀ
        let fused =
            add_upper(&upper(&self.target.covariances[j].cast::<f64>()), &rotated(&t.rot, &self.source.covariances[i]));
        let Some(m) = inverse_upper(&fused) else { return };
        let r = to_v(&self.target.points[j]) - x; // eq. (2)
        mahalanobis_terms(&x, &m, &r, &self.kernel, derivatives, acc);
    }
}

/// Registers `source` onto `target` by GICP from `guess`; the result maps source points
/// into the target frame.
pub fn align_gicp(
    target: &GaussianCloud,
    source: &GaussianCloud,
    guess: &Isometry3<f64>,
    options: &GicpOptions,
) -> Result<Registration> {
    crate::result::check_guess(guess)?;
    let max = options.max_correspondence_m;
    let obj = GicpObjective { target, source, max_sq: (max * max) as f32, kernel: options.kernel };
    let out = optimize(&obj, guess, &options.optimizer);
    finish(out, options.fit_measures.then_some(&target.tree), &source.points, max, None)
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
        let full = rot * a.cast::<f64>() * rot.transpose();
        let r = rotated(&rot, &a);
        assert!(r.iter().zip(upper(&full)).all(|(x, y)| (x - y).abs() < 1e-12), "{r:?} vs {full}");
        let inv = inverse_upper(&r).expect("positive definite");
        let expect = full.try_inverse().expect("invertible");
        assert!(inv.iter().zip(upper(&expect)).all(|(x, y)| (x - y).abs() < 1e-9 * y.abs().max(1.0)));
        assert_eq!(inverse_upper(&[1.0, 1.0, 0.0, 1.0, 0.0, 1.0]), None, "a singular matrix");
        assert_eq!(inverse_upper(&[f64::NAN, 0.0, 0.0, 1.0, 0.0, 1.0]), None);
    }
}
