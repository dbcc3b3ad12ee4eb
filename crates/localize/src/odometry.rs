//! NDT LiDAR odometry (seed paper Fig. 5): each scan registered by NDT onto the one
//! before, the step used as the prediction of the scan-to-map registration.
//!
//! [`NdtOdometry`] keeps the previous scan's grid, so a scan costs one voxelisation, one
//! registration and one grid, and the grid of the new scan (the next one's target) is
//! built while the registration runs. [`ndt_odometry`] is one step from two raw scans.

use nalgebra::Isometry3;
use storey_cloud::{Point, voxel_downsample};
use storey_register::{Error, NdtMap, NdtMapOptions, NdtOptions, Registration, VoxelNeighbors, align_ndt};

/// The NDT grid odometry registers onto: the 1 m cells and one coarse layer (consecutive
/// scans start inside its basin), a point scored in its own cell on both (ndt_omp's
/// `DIRECT1`), and no fitness tree (odometry reads the transform only). Seven cells on
/// both cost 15 % more per scan for nothing measurable: the localizer's simulated drive in
/// building A has no rejected scan either way, and a robot standing still jitters 1.1 cm
/// between scans with one cell, 1.6 cm with seven. (One cell had looked worse while the
/// localizer fed odometry deskewed scans, whose feedback made any error grow.)
pub fn odometry_map_options(resolution_m: f64) -> NdtMapOptions {
    NdtMapOptions {
        resolution_m,
        coarse_layers: 1,
        neighbors: VoxelNeighbors::One,
        coarse_neighbors: VoxelNeighbors::One,
        fitness_tree: false,
        ..NdtMapOptions::default()
    }
}

/// The NDT settings odometry registers with: PCL's, with the coarse layer scoring the
/// scan thinned to a third of its cell edge ([`NdtOptions::coarse_thinning`]; a scan is
/// wide, and the fine layer scores every point).
pub fn odometry_options() -> NdtOptions {
    NdtOptions { coarse_thinning: 3.0, ..NdtOptions::default() }
}

/// Scan-to-scan NDT odometry with a constant-velocity prediction.
#[derive(Clone, Debug)]
pub struct NdtOdometry {
    map: NdtMapOptions,
    ndt: NdtOptions,
    previous: Option<NdtMap>,
    velocity: Isometry3<f64>,
}

impl NdtOdometry {
    /// Odometry on grids built with `map` and registered with `ndt`.
    pub fn new(map: NdtMapOptions, ndt: NdtOptions) -> Self {
        NdtOdometry { map, ndt, previous: None, velocity: Isometry3::identity() }
    }

    /// Registers the downsampled `scan` (sensor frame) onto the previous scan's grid from
    /// `guess` (`None`: the last measured step, i.e. constant velocity) and makes `target`
    /// (`None`: `scan` itself) the grid the next scan is registered onto; the two run side
    /// by side. Returns `T_prev←cur`, or `Ok(None)` when there is no previous grid (the first
    /// scan, or one too sparse for any distribution). A step that did not converge is
    /// returned as is, but not taken as the next prediction.
    pub fn push(
        &mut self,
        scan: &[Point],
        target: Option<&[Point]>,
        guess: Option<&Isometry3<f64>>,
    ) -> Result<Option<Registration>, Error> {
        let guess = *guess.unwrap_or(&self.velocity);
        let grid = target.unwrap_or(scan);
        let (step, next) = match &self.previous {
            Some(prev) => {
                let (r, next) =
                    rayon::join(|| align_ndt(prev, scan, &guess, &self.ndt), || NdtMap::new(grid, &self.map));
                (Some(r), next)
            }
            None => (None, NdtMap::new(grid, &self.map)),
        };
        self.previous = next.ok();
        let step = step.transpose()?;
        if let Some(r) = step.as_ref().filter(|r| r.converged) {
            self.velocity = r.transform;
        }
        Ok(step)
    }

    /// Starts over from `scan` (downsampled, sensor frame): forgets the previous scan and
    /// the velocity and builds `scan`'s grid, the next scan's target.
    pub fn restart(&mut self, scan: &[Point]) {
        self.velocity = Isometry3::identity();
        self.previous = NdtMap::new(scan, &self.map).ok();
    }

    /// Whether the next [`push`](Self::push) has a grid to register onto.
    pub fn has_previous(&self) -> bool {
        self.previous.is_some()
    }

    /// Forgets the previous scan and the velocity (after a jump, or a change of floor).
    pub fn reset(&mut self) {
        self.previous = None;
        self.velocity = Isometry3::identity();
    }
}

/// One step of NDT LiDAR odometry, stand-alone: `T_prev←cur` of `cur` registered onto
/// `prev` (both already filtered; voxelised here at `voxel_m`, side by side) from `guess`,
/// on the [`odometry_map_options`] grid of `resolution_m` with the [`odometry_options`].
pub fn ndt_odometry(
    prev: &[Point],
    cur: &[Point],
    guess: &Isometry3<f64>,
    voxel_m: f32,
    resolution_m: f64,
) -> Result<Registration, Error> {
    let v = |p: &[Point]| voxel_downsample(p, voxel_m).map_err(|e| Error::Cloud { what: "scan", source: e });
    let (target, source) = rayon::join(|| v(prev), || v(cur));
    let (target, source) = (target?, source?);
    let map = NdtMap::new(&target, &odometry_map_options(resolution_m))?;
    align_ndt(&map, &source, guess, &odometry_options())
}
