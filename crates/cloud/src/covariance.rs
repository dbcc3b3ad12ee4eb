//! Per-point covariances from k nearest neighbours (the input of GICP, paper eq. 3-4),
//! with surface normals as a by-product.

use crate::cloud::Point;
use crate::eigen3::symmetric_eigen;
use crate::error::{Error, Result};
use crate::kdtree::NearestNeighbors;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// How a raw neighbourhood covariance is conditioned before use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Regularization {
    /// The sample covariance as measured.
    None,
    /// Segal et al.'s plane-to-plane GICP: eigenvalues replaced by `(epsilon, 1, 1)`, so
    /// every point is a unit disc with thickness `epsilon` along its normal.
    Plane {
        /// Relative variance along the normal (small_gicp and Segal et al. use 1e-3).
        epsilon: f64,
    },
}

/// Settings of [`estimate_covariances`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CovarianceOptions {
    /// Neighbours per point, the point itself included (small_gicp's default: 20).
    pub k: usize,
    /// Conditioning of the result.
    pub regularization: Regularization,
}

impl Default for CovarianceOptions {
    fn default() -> Self {
        CovarianceOptions { k: 20, regularization: Regularization::Plane { epsilon: 1e-3 } }
    }
}

/// Covariance and normal of every point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LocalGeometry {
    /// One 3x3 covariance per point (m², or unitless after plane regularization).
    pub covariances: Vec<Matrix3<f32>>,
    /// Unit normal per point (eigenvector of the smallest eigenvalue), oriented towards
    /// the cloud frame's origin (the sensor, for a scan).
    pub normals: Vec<Point>,
}

/// Estimates the covariance of each of `points` from its `k` nearest neighbours, found
/// in `index`, which must have been built over `points`; in parallel.
///
/// Errors when `k < 3` or when there are fewer than `k` points.
pub fn estimate_covariances(
    points: &[Point],
    index: &(impl NearestNeighbors + ?Sized),
    options: &CovarianceOptions,
) -> Result<LocalGeometry> {
    let k = options.k;
    if k < 3 {
        return Err(Error::InvalidParameter { name: "k", value: k.to_string(), expected: "at least 3 neighbours" });
    }
    if points.len() < k {
        return Err(Error::TooFewPoints { what: "covariance estimation", needed: k, got: points.len() });
    }
    let (covariances, normals) = points
        .par_iter()
        .map_init(
            || Vec::with_capacity(k),
            |buf, p| {
                index.knn(p, k, buf);
                local_geometry(p, buf.iter().map(|n| n.index as usize), points, options)
            },
        )
        .unzip();
    Ok(LocalGeometry { covariances, normals })
}

fn local_geometry(
    p: &Point,
    neighbours: impl Iterator<Item = usize>,
    pts: &[Point],
    options: &CovarianceOptions,
) -> (Matrix3<f32>, Point) {
    let mut sum = Vector3::<f64>::zeros();
    let mut cross = Matrix3::<f64>::zeros();
    let mut n = 0usize;
    for i in neighbours {
        let q = Vector3::new(pts[i][0] as f64, pts[i][1] as f64, pts[i][2] as f64);
        sum += q;
        cross += q * q.transpose();
        n += 1;
    }
    let nf = n.max(1) as f64;
    let mean = sum / nf;
    let cov = cross / nf - mean * mean.transpose();
    let (_, vecs) = symmetric_eigen(&cov);
    let mut normal = vecs.column(0).into_owned();
    let to_origin = -Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    if normal.dot(&to_origin) < 0.0 {
        normal = -normal;
    }
    let out = match options.regularization {
        Regularization::None => cov,
        // U diag(ε, 1, 1) Uᵀ = I - (1 - ε) n nᵀ: only the normal is needed.
        Regularization::Plane { epsilon } => Matrix3::identity() - normal * normal.transpose() * (1.0 - epsilon),
    };
    (out.cast::<f32>(), [normal.x as f32, normal.y as f32, normal.z as f32])
}
