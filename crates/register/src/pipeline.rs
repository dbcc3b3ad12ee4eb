//! One call from two raw clouds to a registration: filter, downsample, prepare, align,
//! with each stage timed (the CLI prints them; localization calls the parts directly so
//! a target is prepared once).

use crate::error::{Error, Result};
use crate::gicp::{GaussianCloud, GicpOptions, align_gicp};
use crate::ndt::{NdtMap, NdtMapOptions, NdtOptions, align_ndt};
use crate::result::Registration;
use crate::vgicp::{GaussianVoxelMap, VgicpOptions, align_vgicp};
use nalgebra::Isometry3;
use std::time::{Duration, Instant};
use storey_cloud::{CovarianceOptions, Point, voxel_centroids_where};

/// The registration method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MethodKind {
    /// Point-to-point-distribution GICP with a KD-tree target.
    Gicp,
    /// Voxelized GICP.
    #[default]
    Vgicp,
    /// Normal distributions transform.
    Ndt,
}

/// The stages [`register`] reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Dropping non-finite points and returns closer than `min_range_m` (for a cloud that
    /// is downsampled, done in the downsampling pass: its time is counted there).
    Filter,
    /// Voxel-grid downsampling of both clouds.
    Downsample,
    /// KD-trees and covariances (GICP/VGICP), Gaussian voxels or NDT cells.
    Prepare,
    /// The optimization.
    Align,
}

impl Stage {
    /// The stage's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Filter => "filter",
            Stage::Downsample => "downsample",
            Stage::Prepare => "prepare",
            Stage::Align => "align",
        }
    }
}

/// Everything [`register`] needs (defaults: small_gicp's pipeline, VGICP at 1 m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Method.
    pub method: MethodKind,
    /// Returns closer than this are dropped, and exact zeros always (m).
    pub min_range_m: f32,
    /// Voxel-grid leaf for the source, and the target unless `target_downsample_m` is set
    /// (m); 0 keeps every point.
    pub downsample_m: f32,
    /// Voxel-grid leaf for the target when it differs (NDT: a finer target gives its
    /// cells enough points).
    pub target_downsample_m: Option<f32>,
    /// VGICP voxel / NDT cell size (m).
    pub resolution_m: f64,
    /// Covariance estimation (GICP, VGICP). Default k = 10, as small_gicp's one-call
    /// `align` (its `preprocess_points`); on the real pair it gives small_gicp's
    /// estimate to 0.1 mm, where k = 20 drifts 0.35° in roll.
    pub covariance: CovarianceOptions,
    /// GICP settings.
    pub gicp: GicpOptions,
    /// VGICP settings.
    pub vgicp: VgicpOptions,
    /// NDT cell settings (its resolution is `resolution_m`).
    pub ndt_map: NdtMapOptions,
    /// NDT settings (default: PCL's, with the coarse layers scoring a thinned source,
    /// [`NdtOptions::coarse_thinning`] 3, as these are whole scans).
    pub ndt: NdtOptions,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            method: MethodKind::default(),
            min_range_m: 0.0,
            downsample_m: 0.25,
            target_downsample_m: None,
            resolution_m: 1.0,
            covariance: CovarianceOptions { k: 10, ..CovarianceOptions::default() },
            gicp: GicpOptions::default(),
            vgicp: VgicpOptions::default(),
            ndt_map: NdtMapOptions::default(),
            ndt: NdtOptions { coarse_thinning: 3.0, ..NdtOptions::default() },
        }
    }
}

/// Registers `source` onto `target` (raw points in their own frames) from `guess`,
/// calling `timer` after each stage.
pub fn register(
    target: &[Point],
    source: &[Point],
    guess: &Isometry3<f64>,
    s: &Settings,
    timer: &mut dyn FnMut(Stage, Duration),
) -> Result<Registration> {
    let mut clock = Instant::now();
    let mut lap = |stage: Stage, timer: &mut dyn FnMut(Stage, Duration)| {
        let now = Instant::now();
        timer(stage, now - clock);
        clock = now;
    };
    // Target and source are independent until the alignment: each stage runs them side by
    // side. A cloud that is downsampled is filtered in the same pass (no copy).
    let min2 = s.min_range_m * s.min_range_m;
    let keep = |p: &Point| storey_cloud::is_valid(p) && p[0] * p[0] + p[1] * p[1] + p[2] * p[2] >= min2;
    let target_leaf = s.target_downsample_m.unwrap_or(s.downsample_m);
    let filter = |pts: &[Point], leaf: f32| (leaf == 0.0).then(|| pts.iter().filter(|p| keep(p)).copied().collect());
    let (t, src): (Option<Vec<Point>>, Option<Vec<Point>>) =
        rayon::join(|| filter(target, target_leaf), || filter(source, s.downsample_m));
    lap(Stage::Filter, timer);
    let down = |raw: &[Point], filtered: Option<Vec<Point>>, leaf: f32, what| -> Result<Vec<Point>> {
        match filtered {
            Some(pts) => Ok(pts),
            None => {
                voxel_centroids_where(raw, leaf, keep).map(|(p, _)| p).map_err(|source| Error::Cloud { what, source })
            }
        }
    };
    let (t, src) =
        rayon::join(|| down(target, t, target_leaf, "target"), || down(source, src, s.downsample_m, "source"));
    let (t, src) = (t?, src?);
    lap(Stage::Downsample, timer);
    match s.method {
        MethodKind::Gicp | MethodKind::Vgicp => {
            let (target, source) = rayon::join(
                || GaussianCloud::new(t, &s.covariance, "target"),
                || GaussianCloud::new(src, &s.covariance, "source"),
            );
            let (target, source) = (target?, source?);
            if s.method == MethodKind::Gicp {
                lap(Stage::Prepare, timer);
                let r = align_gicp(&target, &source, guess, &s.gicp);
                lap(Stage::Align, timer);
                r
            } else {
                let map = GaussianVoxelMap::new(target, s.resolution_m)?;
                lap(Stage::Prepare, timer);
                let r = align_vgicp(&map, &source, guess, &s.vgicp);
                lap(Stage::Align, timer);
                r
            }
        }
        MethodKind::Ndt => {
            let map = NdtMap::new(&t, &NdtMapOptions { resolution_m: s.resolution_m, ..s.ndt_map })?;
            lap(Stage::Prepare, timer);
            let r = align_ndt(&map, &src, guess, &s.ndt);
            lap(Stage::Align, timer);
            r
        }
    }
}
