//! VGICP (Koide et al., ICRA 2021), the "FAST-GICP" of paper section IV.A.3: the target
//! is a voxel map of aggregated distributions (mean of the points, mean of their
//! covariances), so a correspondence is a hash lookup instead of a tree search.

use crate::error::{Error, Result};
use crate::gicp::{GaussianCloud, mahalanobis_terms, to_v};
use crate::kernel::{RobustKernel, Weigher};
use crate::near::FitIndex;
use crate::optimize::{Objective, OptimizerOptions, Pose, Terms, optimize};
use crate::result::{Registration, finish};
use crate::sym::{self, Sym3};
use crate::voxelmap::{VoxelIndex, VoxelNeighbors, assign};
use nalgebra::{Isometry3, Matrix3, Vector3};

/// The VGICP target: Gaussian voxels over a [`GaussianCloud`], whose points it keeps
/// (with their tree and a bucket grid in front of it) for the fit measures.
#[derive(Clone, Debug)]
pub struct GaussianVoxelMap {
    index: VoxelIndex,
    means: Vec<Vector3<f64>>,
    covariances: Vec<Sym3>,
    fit: FitIndex,
}

impl GaussianVoxelMap {
    /// Aggregates `cloud` into voxels of `resolution_m` metres.
    pub fn new(cloud: GaussianCloud, resolution_m: f64) -> Result<Self> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(Error::InvalidSetting {
                name: "resolution",
                value: resolution_m.to_string(),
                expected: "a positive voxel size in metres",
            });
        }
        let mut index = VoxelIndex::new(resolution_m);
        let pts: Vec<Vector3<f64>> = cloud.points.iter().map(to_v).collect();
        let (ids, n) = assign(&mut index, pts.iter());
        let mut means = vec![Vector3::zeros(); n];
        let mut covariances = vec![Matrix3::zeros(); n];
        let mut counts = vec![0usize; n];
        for ((id, p), c) in ids.iter().zip(&pts).zip(&cloud.covariances) {
            if let Some(id) = *id {
                let k = id as usize;
                means[k] += p;
                covariances[k] += c.cast::<f64>();
                counts[k] += 1;
            }
        }
        for k in 0..n {
            means[k] /= counts[k] as f64;
            covariances[k] /= counts[k] as f64;
        }
        let covariances = covariances.iter().map(sym::upper).collect();
        let fit = FitIndex::new(&cloud.points, cloud.tree);
        Ok(GaussianVoxelMap { index, means, covariances, fit })
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.means.len()
    }

    /// True when no voxel holds a point.
    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }
}

/// VGICP settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VgicpOptions {
    /// Voxels a source point is matched with (small_gicp: one; fast_gicp: seven).
    pub neighbors: VoxelNeighbors,
    /// Down-weighting of large residuals.
    pub kernel: RobustKernel,
    /// Iteration settings.
    pub optimizer: OptimizerOptions,
    /// Measure [`Registration::fitness`], `overlap` and `inlier_rmse_m` after the align
    /// (one exact nearest-neighbour query per source point, mostly answered by the map's
    /// bucket grid: on the real pair a quarter of the align's instructions; small_gicp's
    /// align has no such pass); off, they are NaN.
    pub fit_measures: bool,
}

impl Default for VgicpOptions {
    fn default() -> Self {
        VgicpOptions {
            neighbors: VoxelNeighbors::One,
            kernel: RobustKernel::None,
            optimizer: OptimizerOptions::default(),
            fit_measures: true,
        }
    }
}

struct VgicpObjective<'a> {
    map: &'a GaussianVoxelMap,
    source: &'a GaussianCloud,
    neighbors: VoxelNeighbors,
    kernel: Weigher,
}

impl Objective for VgicpObjective<'_> {
    fn len(&self) -> usize {
        self.source.len()
    }

    fn accumulate(&self, i: usize, t: &Pose, derivatives: bool, acc: &mut Terms) {
        let x = t.apply(&to_v(&self.source.points[i]));
        let c = self.map.index.coord(&x);
        let rcr = sym::rotated(&t.rot, &self.source.covariances[i]);
        for o in self.neighbors.offsets() {
            let Some(v) = self.map.index.get([c[0] + o[0], c[1] + o[1], c[2] + o[2]]) else { continue };
            let v = v as usize;
            let Some(m) = sym::inverse(&sym::add(&self.map.covariances[v], &rcr)) else { continue };
            let r = self.map.means[v] - x;
            mahalanobis_terms(&x, &m, &r, &self.kernel, derivatives, acc);
        }
    }
}

/// Registers `source` onto the voxel map by VGICP from `guess`.
pub fn align_vgicp(
    target: &GaussianVoxelMap,
    source: &GaussianCloud,
    guess: &Isometry3<f64>,
    options: &VgicpOptions,
) -> Result<Registration> {
    crate::result::check_guess(guess)?;
    let obj = VgicpObjective { map: target, source, neighbors: options.neighbors, kernel: options.kernel.weigher() };
    let out = optimize(&obj, guess, &options.optimizer);
    finish(out, options.fit_measures.then_some(&target.fit), &source.points, target.index.resolution, None)
}
