//! The one result type of every method.

use crate::error::{Error, Result};
use crate::gicp::{to_p, to_v};
use crate::optimize::Outcome;
use nalgebra::{Isometry3, Matrix6, Point3};
use storey_cloud::{KdTree, NearestNeighbors, Point};

/// A registration's estimate and diagnostics.
#[derive(Clone, Copy, Debug)]
pub struct Registration {
    /// `T_target_source`: maps source points into the target frame.
    pub transform: Isometry3<f64>,
    /// The last step was below the convergence thresholds.
    pub converged: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Source points with a correspondence (GICP/VGICP) or a distribution (NDT) at the end.
    pub num_inliers: usize,
    /// Final cost of the method's objective (GICP/VGICP: ½Σ eᵀMe; NDT: -score).
    pub error: f64,
    /// PCL's `getFitnessScore()`: mean squared distance (m²) from each transformed source
    /// point to its nearest target point, so a "score < 0.2" test means what it means in
    /// PCL, ndt_omp and the seed paper (eq. 1).
    pub fitness: f64,
    /// Share of source points within the correspondence distance of a target point.
    pub overlap: f64,
    /// NDT only: PCL's transformation probability (score / source points).
    pub transformation_probability: Option<f64>,
    /// The final (Gauss-)Newton Hessian in `[ω, v]` order: the information matrix of the
    /// estimate.
    pub information: Matrix6<f64>,
    /// A direction of the Hessian was nearly unconstrained (a plane, a line, a corridor):
    /// the estimate along it is the initial guess, not a measurement.
    pub degenerate: bool,
}

pub(crate) fn check_guess(guess: &Isometry3<f64>) -> Result<()> {
    let ok =
        guess.translation.vector.iter().all(|v| v.is_finite()) && guess.rotation.coords.iter().all(|v| v.is_finite());
    if ok { Ok(()) } else { Err(Error::NonFiniteGuess) }
}

/// Fitness and overlap of `source` under `t` against `target` (PCL's definition).
pub fn fitness(target: &KdTree, source: &[Point], t: &Isometry3<f64>, max_correspondence_m: f64) -> (f64, f64) {
    let max_sq = max_correspondence_m * max_correspondence_m;
    let (mut sum, mut n, mut inside) = (0.0, 0usize, 0usize);
    for p in source {
        let x = t * Point3::from(to_v(p));
        if let Some(nn) = target.nearest(&to_p(&x), f32::INFINITY) {
            let d = nn.sq_dist as f64;
            sum += d;
            n += 1;
            inside += (d <= max_sq) as usize;
        }
    }
    if n == 0 { (f64::INFINITY, 0.0) } else { (sum / n as f64, inside as f64 / source.len().max(1) as f64) }
}

pub(crate) fn finish(
    out: Outcome,
    target: &KdTree,
    source: &[Point],
    max_correspondence_m: f64,
    transformation_probability: Option<f64>,
) -> Result<Registration> {
    if out.last.inliers == 0 {
        return Err(Error::NoCorrespondences { max_distance_m: max_correspondence_m });
    }
    let (fitness, overlap) = fitness(target, source, &out.transform, max_correspondence_m);
    Ok(Registration {
        transform: out.transform,
        converged: out.converged,
        iterations: out.iterations,
        num_inliers: out.last.inliers,
        error: out.last.error,
        fitness,
        overlap,
        transformation_probability,
        information: out.last.h,
        degenerate: out.degenerate,
    })
}
