//! NDT (Biber & Straßer 2003; Magnusson's point-to-distribution form as in PCL and
//! ndt_omp): the target is a voxel grid of normal distributions, and the score of a
//! source point `x = T p` in a cell `(μ, Σ)` is `-d1·exp(-d2/2 · (x-μ)ᵀΣ⁻¹(x-μ))`, the
//! Gaussian-plus-uniform mixture approximation (Magnusson 2009, eq. 6.8). Stacking floor
//! maps (paper eq. 1) and LiDAR odometry (Fig. 5) use it.
//!
//! We minimise `f = Σ d1·exp(…)` (= -score) with the analytic Hessian, including the
//! second derivative of the rotated point, by damped Newton steps.

use crate::error::{Error, Result};
use crate::gicp::to_v;
use crate::optimize::{Method, Objective, OptimizerOptions, Pose, Terms, optimize};
use crate::result::{Registration, finish};
use crate::sym::{self, Sym3};
use crate::voxelmap::{Neighborhoods, VoxelIndex, VoxelNeighbors, assign};
use nalgebra::{Isometry3, Matrix3, Vector3};
use rayon::prelude::*;
use storey_cloud::{KdTree, Point, symmetric_eigen, voxel_centroids};

/// How the NDT target grids are built (PCL's defaults, plus coarse layers).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NdtMapOptions {
    /// Voxel edge of the finest grid (m).
    pub resolution_m: f64,
    /// Coarser grids aligned first, each twice the edge of the next (multi-layered NDT,
    /// Ulas & Temeltas, the seed paper's [36]): 2 gives 4r, 2r, r. With one 1 m grid,
    /// NDT from a 0.5 m-off guess stops in a local minimum on the real scan pair.
    pub coarse_layers: usize,
    /// Fewer points give no distribution (PCL: 6).
    pub min_points_per_voxel: usize,
    /// Eigenvalues below this share of the largest are raised to it (PCL: 0.01).
    pub min_eigen_ratio: f64,
    /// Cells a point is scored in on the finest grid. 27 is close to PCL's radius search
    /// of one cell; ndt_omp's fastest modes use 7 or 1.
    pub neighbors: VoxelNeighbors,
    /// Cells a point is scored in on the coarse grids. A coarse cell is wide, so its own
    /// cell stands for a point's neighbourhood well enough: on the real scan pair 1 cell
    /// (instead of 27) takes the align from 30 to 14 iterations and half the time, with
    /// the same estimate and no failure among 602 perturbed starts and 151 synthetic
    /// motions (with [`NdtOptions::resweep_deg`]; without it and with `coarse_thinning` 3,
    /// 0 and 3 fail, where 7 cells fail 5 and 5 and 27 cells 9 and 4).
    pub coarse_neighbors: VoxelNeighbors,
    /// Build the KD-tree that [`Registration::fitness`], `overlap` and `inlier_rmse_m`
    /// are measured on (PCL's fitness: one nearest-neighbour query per source point after
    /// the align). Without it those three are NaN: LiDAR odometry only needs the
    /// transform, and the tree and the queries are a fifth of its time.
    pub fitness_tree: bool,
}

impl Default for NdtMapOptions {
    fn default() -> Self {
        NdtMapOptions {
            resolution_m: 1.0,
            coarse_layers: 3,
            min_points_per_voxel: 6,
            min_eigen_ratio: 0.01,
            neighbors: VoxelNeighbors::TwentySeven,
            coarse_neighbors: VoxelNeighbors::One,
            fitness_tree: true,
        }
    }
}

/// One normal distribution: its mean and inverse covariance, one record of 72 bytes.
#[derive(Clone, Copy, Debug)]
struct Cell {
    mean: [f64; 3],
    inv: Sym3,
}

/// One grid of normal distributions.
#[derive(Clone, Debug)]
struct NdtLayer {
    resolution: f64,
    near: Neighborhoods,
    cells: Vec<Cell>,
}

/// The NDT target: grids of per-voxel mean and inverse covariance, coarsest first, and
/// (unless [`NdtMapOptions::fitness_tree`] is off) a tree for the fitness.
#[derive(Clone, Debug)]
pub struct NdtMap {
    layers: Vec<NdtLayer>,
    tree: Option<KdTree>,
}

impl NdtMap {
    /// Builds the distributions of `points` (non-finite points are skipped).
    pub fn new(points: &[Point], o: &NdtMapOptions) -> Result<Self> {
        if !(o.resolution_m.is_finite() && o.resolution_m > 0.0) {
            return Err(Error::InvalidSetting {
                name: "resolution",
                value: o.resolution_m.to_string(),
                expected: "a positive voxel size in metres",
            });
        }
        let finite: Vec<Point> = points.iter().filter(|p| p.iter().all(|c| c.is_finite())).copied().collect();
        if finite.is_empty() {
            return Err(Error::Empty("target"));
        }
        let pts: Vec<Vector3<f64>> = finite.iter().map(to_v).collect();
        // The grids and the fitness tree are independent: built side by side.
        let resolutions: Vec<f64> =
            (0..=o.coarse_layers.min(8)).rev().map(|k| o.resolution_m * (1u32 << k) as f64).collect();
        let (built, tree) = rayon::join(
            || {
                resolutions
                    .par_iter()
                    .map(|&res| {
                        let near = if res > o.resolution_m { o.coarse_neighbors } else { o.neighbors };
                        NdtLayer::new(&pts, res, near, o)
                    })
                    .collect::<Vec<_>>()
            },
            || o.fitness_tree.then(|| KdTree::build(&finite)),
        );
        if built.last().is_none_or(|finest| finest.is_none()) {
            return Err(Error::NoDistributions { min_points: o.min_points_per_voxel, resolution_m: o.resolution_m });
        }
        Ok(NdtMap { layers: built.into_iter().flatten().collect(), tree })
    }

    /// Number of distributions in the finest grid.
    pub fn len(&self) -> usize {
        self.layers.last().map_or(0, |l| l.cells.len())
    }

    /// True when there are none (never, for a map built by [`NdtMap::new`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cell edge of the finest grid (m).
    pub fn resolution_m(&self) -> f64 {
        self.layers.last().map_or(0.0, |l| l.resolution)
    }
}

impl NdtLayer {
    /// `None` when no voxel holds enough points.
    fn new(pts: &[Vector3<f64>], resolution: f64, neighbors: VoxelNeighbors, o: &NdtMapOptions) -> Option<Self> {
        let mut index = VoxelIndex::new(resolution);
        let (ids, n) = assign(&mut index, pts.iter());
        let mut sum = vec![Vector3::zeros(); n];
        let mut cross = vec![Matrix3::zeros(); n];
        let mut count = vec![0usize; n];
        let mut first = vec![Vector3::zeros(); n];
        for (id, p) in ids.iter().zip(pts) {
            if let Some(id) = *id {
                let k = id as usize;
                first[k] = *p;
                sum[k] += p;
                cross[k] += p * p.transpose();
                count[k] += 1;
            }
        }
        let (mut cells, mut coords) = (Vec::new(), Vec::new());
        for k in 0..n {
            if count[k] < o.min_points_per_voxel.max(3) {
                continue;
            }
            let c = count[k] as f64;
            let mean = sum[k] / c;
            let cov = (cross[k] - mean * sum[k].transpose()) / (c - 1.0);
            let (mut vals, vecs) = symmetric_eigen(&cov);
            if vals[2].is_nan() || vals[2] <= 0.0 {
                continue;
            }
            let floor = o.min_eigen_ratio * vals[2];
            for v in &mut vals[..2] {
                *v = v.max(floor);
            }
            let inv = vecs
                * Matrix3::from_diagonal(&Vector3::new(1.0 / vals[0], 1.0 / vals[1], 1.0 / vals[2]))
                * vecs.transpose();
            coords.push(index.coord(&first[k]));
            cells.push(Cell { mean: [mean.x, mean.y, mean.z], inv: sym::upper(&inv) });
        }
        if cells.is_empty() {
            return None;
        }
        let near = Neighborhoods::new(resolution, &coords, neighbors.offsets());
        Some(NdtLayer { resolution, near, cells })
    }
}

/// NDT settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NdtOptions {
    /// Share of outliers in the mixture (PCL: 0.55).
    pub outlier_ratio: f64,
    /// On a coarse layer (all but the finest; cell edge R) the source is voxelised at
    /// R / this, each centroid weighted by the number of points it stands for; 0 (the
    /// default) scores every point on every layer. For wide scans: on the real scan pair
    /// 3 (the [`crate::Settings`] default) has the 8, 4 and 2 m layers score a tenth, a
    /// quarter and 60 % of the points and the align take half the time, with the same
    /// basin (see `resweep_deg` for the counts). Not for small areas:
    /// stacking building B's floors on a stairwell's few square metres, it leaves a floor
    /// 0.4-2 m and 1-11° off (depending on the other settings).
    pub coarse_thinning: f64,
    /// When one coarse-to-fine sweep turns the pose by more than this (degrees), the
    /// sweep is run once more from its result; 0 never. The coarse layers fix the rotation
    /// and the translation together, and a translation found under the wrong rotation can
    /// leave the fine layers in a local minimum along the direction of travel. On the real
    /// scan pair, of 602 starts perturbed up to 0.5 m / 10° (forwards and inverse) and 151
    /// known synthetic motions as large, none fail with it; without it 1 and 3 (with the
    /// 27-cell coarse grids of before, 5 and 5). Such starts take about twice the time;
    /// starts that need no large turn (odometry, the identity guess on the pair) pay
    /// nothing.
    pub resweep_deg: f64,
    /// Iterations (PCL's peer run: 35 at most) and the damped-Newton step rule. In a file,
    /// the fields given replace these defaults' (not [`OptimizerOptions::default`]'s).
    #[serde(deserialize_with = "ndt_optimizer")]
    pub optimizer: OptimizerOptions,
}

fn ndt_optimizer<'de, D: serde::Deserializer<'de>>(d: D) -> Result<OptimizerOptions, D::Error> {
    use serde::Deserialize;
    Ok(crate::optimize::OptimizerPatch::deserialize(d)?.over(NdtOptions::default().optimizer))
}

impl Default for NdtOptions {
    fn default() -> Self {
        NdtOptions {
            outlier_ratio: 0.55,
            coarse_thinning: 0.0,
            resweep_deg: 1.0,
            optimizer: OptimizerOptions {
                max_iterations: 35,
                method: Method::LevenbergMarquardt { initial_lambda: 1e-4 },
                ..OptimizerOptions::default()
            },
        }
    }
}

/// The mixture constants `(d1, d2)` (Magnusson 2009, eq. 6.8; PCL's `gauss_d1/d2`).
pub fn gauss_constants(resolution_m: f64, outlier_ratio: f64) -> (f64, f64) {
    let c1 = 10.0 * (1.0 - outlier_ratio);
    let c2 = outlier_ratio / resolution_m.powi(3);
    let d3 = -c2.ln();
    let d1 = -(c1 + c2).ln() - d3;
    let d2 = -2.0 * ((-(c1 * (-0.5f64).exp() + c2).ln() - d3) / d1).ln();
    (d1, d2)
}

/// `d2/2 · q` above which a cell's term is dropped.
const NEGLIGIBLE_EXPONENT: f64 = 16.0;

struct NdtObjective<'a> {
    map: &'a NdtLayer,
    source: &'a [Point],
    /// Points each source point stands for (a thinned source), else one each.
    weights: Option<&'a [u32]>,
    d1: f64,
    d2: f64,
}

impl Objective for NdtObjective<'_> {
    fn len(&self) -> usize {
        self.source.len()
    }

    fn accumulate(&self, i: usize, t: &Pose, derivatives: bool, acc: &mut Terms) {
        let x = t.apply(&to_v(&self.source[i]));
        // The point's Jacobian J = [-[x]×, I] is the same in every cell, so the cells'
        // terms are summed in 3-space first and lifted to 6x6 once per point:
        //   Σ k (JᵀCJ − d2 JᵀCx̃ x̃ᵀCJ) = Jᵀ M J,  M = Σ k (C − d2 y yᵀ),  y = Cx̃,
        //   Σ k JᵀCx̃ = Jᵀ Y,  Y = Σ k y,  and the second-derivative term is linear in Y.
        let (mut m, mut y_sum) = ([0f64; 6], Vector3::zeros());
        let mut used = false;
        // Every term is linear in d1: a point standing for w points scales it by w.
        let (d1, d2) = (self.d1 * self.weights.map_or(1.0, |w| w[i] as f64), self.d2);
        for &v in self.map.near.near(&x) {
            let Cell { mean, inv: c } = &self.map.cells[v as usize];
            let (dx, dy, dz) = (x.x - mean[0], x.y - mean[1], x.z - mean[2]);
            let y = sym::mul(c, &Vector3::new(dx, dy, dz)); // y = C x̃
            let expo = 0.5 * d2 * (dx * y[0] + dy * y[1] + dz * y[2]);
            // Beyond ~5.5 sigma a cell adds less than 1e-7 of a point's score: skip it (and NaN).
            if expo.is_nan() || expo >= NEGLIGIBLE_EXPONENT {
                continue;
            }
            let e = (-expo).exp();
            used = true;
            acc.error += d1 * e;
            if derivatives {
                let k = -d1 * d2 * e; // > 0: d1 < 0 < d2
                let kd = d2 * k;
                m[0] += k * c[0] - kd * y[0] * y[0];
                m[1] += k * c[1] - kd * y[0] * y[1];
                m[2] += k * c[2] - kd * y[0] * y[2];
                m[3] += k * c[3] - kd * y[1] * y[1];
                m[4] += k * c[4] - kd * y[1] * y[2];
                m[5] += k * c[5] - kd * y[2] * y[2];
                y_sum += k * y;
            }
        }
        if used && derivatives {
            acc.add_gradient(&x, &y_sum, 1.0);
            acc.add_hessian(&x, &m, 1.0);
            // x̃ᵀ C ∂²x/∂ωᵢ∂ωⱼ summed: ½(Yⱼxᵢ + Yᵢxⱼ) − δᵢⱼ Y·x.
            let yx = y_sum.dot(&x);
            let s = |i: usize, j: usize| 0.5 * (y_sum[j] * x[i] + y_sum[i] * x[j]);
            acc.add_rotation_block(&[s(0, 0) - yx, s(0, 1), s(0, 2), s(1, 1) - yx, s(1, 2), s(2, 2) - yx]);
        }
        acc.inliers += used as usize;
    }
}

/// Registers `source` onto `target` by NDT from `guess`. `transformation_probability`
/// is PCL's (score over source points); `fitness` PCL's `getFitnessScore()`.
pub fn align_ndt(
    target: &NdtMap,
    source: &[Point],
    guess: &Isometry3<f64>,
    options: &NdtOptions,
) -> Result<Registration> {
    crate::result::check_guess(guess)?;
    if source.is_empty() {
        return Err(Error::Empty("source"));
    }
    let mut pose = *guess;
    let mut iterations = 0;
    let mut last = None;
    let finest = target.resolution_m();
    let thinning = options.coarse_thinning.is_finite() && options.coarse_thinning > 0.0;
    let sources: Vec<Option<(Vec<Point>, Vec<u32>)>> = target
        .layers
        .iter()
        .map(|layer| {
            (thinning && layer.resolution > finest)
                .then(|| voxel_centroids(source, (layer.resolution / options.coarse_thinning) as f32).ok())
                .flatten()
                // Not worth it when it saves less than a quarter of the points.
                .filter(|(p, _)| p.len() * 4 < source.len() * 3)
        })
        .collect();
    // A sweep that turned the pose a lot placed the coarse layers' translation under the
    // wrong rotation: one more sweep from its result, now with the rotation right (with
    // one grid only, that would repeat a converged run).
    let again = options.resweep_deg.is_finite() && options.resweep_deg > 0.0 && target.layers.len() > 1;
    for sweep in 0..1 + again as usize {
        let start = pose;
        for (layer, thinned) in target.layers.iter().zip(&sources) {
            let (d1, d2) = gauss_constants(layer.resolution, options.outlier_ratio);
            let obj = match thinned {
                Some((p, w)) => NdtObjective { map: layer, source: p, weights: Some(w), d1, d2 },
                None => NdtObjective { map: layer, source, weights: None, d1, d2 },
            };
            // A coarse layer only has to bring the finer one into its basin: looser stops.
            let scale = layer.resolution / finest;
            let o = OptimizerOptions {
                rotation_eps_rad: options.optimizer.rotation_eps_rad * scale,
                translation_eps_m: options.optimizer.translation_eps_m * scale,
                ..options.optimizer
            };
            let out = optimize(&obj, &pose, &o);
            iterations += out.iterations;
            pose = out.transform;
            last = Some(out);
        }
        if sweep == 0 && (start.inverse() * pose).rotation.angle().to_degrees() <= options.resweep_deg {
            break;
        }
    }
    let Some(mut out) = last else { return Err(Error::Empty("target")) };
    out.iterations = iterations;
    let probability = -out.last.error / source.len() as f64;
    finish(out, target.tree.as_ref(), source, target.resolution_m(), Some(probability))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::se3::retract;
    use nalgebra::Vector6;

    /// PCL's constants for resolution 1.0 and outlier ratio 0.55.
    #[test]
    fn constants_match_pcl() {
        let (d1, d2) = gauss_constants(1.0, 0.55);
        // By hand: c1 = 4.5, c2 = 0.55, d3 = -ln c2.
        assert!((d1 - -2.2172).abs() < 1e-3 && (d2 - 0.4332).abs() < 1e-3, "{d1} {d2}");
    }

    /// Gradient and Hessian of one point's term against finite differences of the cost.
    #[test]
    fn derivatives_match_finite_differences() {
        let pts: Vec<Point> = (0..400)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin() * 0.4 + 0.5, (f * 0.71).cos() * 0.45 + 0.5, (f * 0.13).sin() * 0.1 + 0.5]
            })
            .collect();
        let map = NdtMap::new(&pts, &NdtMapOptions { coarse_layers: 0, ..Default::default() }).unwrap();
        let (d1, d2) = gauss_constants(1.0, 0.55);
        let src = [[0.62f32, 0.41, 0.55]];
        let obj = NdtObjective { map: &map.layers[0], source: &src, weights: None, d1, d2 };
        let t = Isometry3::new(Vector3::new(0.02, -0.03, 0.01), Vector3::new(0.05, -0.02, 0.1));
        let cost = |d: &Vector6<f64>| {
            let mut a = Terms::zero();
            obj.accumulate(0, &Pose::new(&retract(&t, d)), false, &mut a);
            a.error
        };
        let mut acc = Terms::zero();
        obj.accumulate(0, &Pose::new(&t), true, &mut acc);
        let lin = acc.linearized();
        let h = 1e-5;
        for i in 0..6 {
            let mut di = Vector6::zeros();
            di[i] = h;
            let g = (cost(&di) - cost(&-di)) / (2.0 * h);
            assert!((g - lin.b[i]).abs() < 1e-6, "gradient {i}: {g} vs {}", lin.b[i]);
            for j in 0..6 {
                let mut dj = Vector6::zeros();
                dj[j] = h;
                let hij = (cost(&(di + dj)) - cost(&(di - dj)) - cost(&(dj - di)) + cost(&(-di - dj))) / (4.0 * h * h);
                assert!((hij - lin.h[(i, j)]).abs() < 1e-4, "H[{i},{j}]: {hij} vs {}", lin.h[(i, j)]);
            }
        }
    }
}
