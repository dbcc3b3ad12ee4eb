//! GICP (Segal et al., RSS 2009; paper eq. 2-4): each source point `p` with covariance
//! `C_s` is matched to its nearest target point `q` with `C_t`, and the residual
//! `d = q - T p` is weighted by `(C_t + R C_s Rᵀ)⁻¹` (eq. 4).

use crate::error::{Error, Result};
use crate::kernel::{RobustKernel, Weigher};
use crate::optimize::{Objective, OptimizerOptions, Pose, Terms, optimize};
use crate::result::{Registration, finish};
use crate::sym::{self, Sym3};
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

/// The terms of one Mahalanobis residual `r` of the transformed point `x` with weight `m`
/// (eq. 4; target frame; `m` symmetric, its upper triangle).
pub(crate) fn mahalanobis_terms(
    x: &Vector3<f64>,
    m: &Sym3,
    r: &Vector3<f64>,
    kernel: &Weigher,
    derivatives: bool,
    acc: &mut Terms,
) {
    let mr = sym::mul(m, r);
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
    kernel: Weigher,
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
        let ct = sym::upper(&self.target.covariances[j].cast::<f64>());
        let Some(m) = sym::inverse(&sym::add(&ct, &sym::rotated(&t.rot, &self.source.covariances[i]))) else { return };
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
    let obj = GicpObjective { target, source, max_sq: (max * max) as f32, kernel: options.kernel.weigher() };
    let out = optimize(&obj, guess, &options.optimizer);
    finish(out, options.fit_measures.then_some(&target.tree), &source.points, max, None)
}
