//! The one result type of every method.

use crate::error::{Error, Result};
use crate::gicp::{to_p, to_v};
use crate::optimize::Outcome;
use nalgebra::{Isometry3, Matrix6, Point3};
use rayon::prelude::*;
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
    /// PCL, ndt_omp and the seed paper (eq. 1). NaN (as are `overlap` and
    /// `inlier_rmse_m`) when not measured: an NDT map built without its fitness tree, or
    /// GICP / VGICP with `fit_measures` off.
    pub fitness: f64,
    /// Share of source points within the correspondence distance of a target point.
    pub overlap: f64,
    /// Root mean square distance (m) of those overlapping points to their nearest target
    /// point: how tight the fit is where it fits (outliers such as people or far points
    /// beyond the target do not swamp it, unlike `fitness`).
    pub inlier_rmse_m: f64,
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
    let (f, o, _) = fit_measures(target, source, t, max_correspondence_m);
    (f, o)
}

/// Fitness, overlap and inlier RMSE (m) in one pass.
fn fit_measures(
    target: &impl NearestNeighbors,
    source: &[Point],
    t: &Isometry3<f64>,
    max_correspondence_m: f64,
) -> (f64, f64, f64) {
    let max_sq = max_correspondence_m * max_correspondence_m;
    // Nearest neighbours in parallel, summed per fixed chunk in order: the same figures on
    // any number of threads.
    let parts: Vec<(f64, usize, usize, f64)> = source
        .par_chunks(256)
        .map(|chunk| {
            let (mut sum, mut n, mut inside, mut inside_sum) = (0.0, 0usize, 0usize, 0.0);
            for p in chunk {
                let x = t * Point3::from(to_v(p));
                if let Some(nn) = target.nearest(&to_p(&x), f32::INFINITY) {
                    let d = nn.sq_dist as f64;
                    sum += d;
                    n += 1;
                    if d <= max_sq {
                        inside += 1;
                        inside_sum += d;
                    }
                }
            }
            (sum, n, inside, inside_sum)
        })
        .collect();
    let (sum, n, inside, inside_sum) =
        parts.iter().fold((0.0, 0, 0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3));
    if n == 0 {
        return (f64::INFINITY, 0.0, f64::INFINITY);
    }
    let rmse = if inside > 0 { (inside_sum / inside as f64).sqrt() } else { f64::INFINITY };
    (sum / n as f64, inside as f64 / source.len().max(1) as f64, rmse)
}

/// The registration of `out`; the fit measures are NaN without a `target` tree.
pub(crate) fn finish(
    out: Outcome,
    target: Option<&impl NearestNeighbors>,
    source: &[Point],
    max_correspondence_m: f64,
    transformation_probability: Option<f64>,
) -> Result<Registration> {
    if out.last.inliers == 0 {
        return Err(Error::NoCorrespondences { max_distance_m: max_correspondence_m });
    }
    let (fitness, overlap, inlier_rmse_m) = match target {
        Some(tree) => fit_measures(tree, source, &out.transform, max_correspondence_m),
        None => (f64::NAN, f64::NAN, f64::NAN),
    };
    Ok(Registration {
        transform: out.transform,
        converged: out.converged,
        iterations: out.iterations,
        num_inliers: out.last.inliers,
        error: out.last.error,
        fitness,
        overlap,
        inlier_rmse_m,
        transformation_probability,
        information: out.last.h,
        degenerate: out.degenerate,
    })
}
