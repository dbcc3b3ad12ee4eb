//! The sliding window of the current floor's map (seed paper IV.A.3): the prepared map's
//! points within `r` of the robot, ready for registration, built on demand or ahead on a
//! thread of its own.

use crate::error::{Error, Result};
use crate::options::{LocalizerOptions, MapMethod};
use nalgebra::Vector3;
use std::collections::HashSet;
use storey_cloud::Point;
use storey_register::{GaussianCloud, GaussianVoxelMap};

pub(crate) struct Window {
    pub(crate) center: Vector3<f64>,
    pub(crate) vgicp: Option<GaussianVoxelMap>,
    pub(crate) gicp: Option<GaussianCloud>,
    pub(crate) occupied: HashSet<[i32; 3]>,
}

/// A window is prefetched once the robot is this share of `window_rebuild_m` from the
/// current one's centre.
pub(crate) const PREFETCH_SHARE: f64 = 0.5;

/// A window being built on its own thread.
pub(crate) struct Pending {
    pub(crate) floor: usize,
    pub(crate) center: Vector3<f64>,
    pub(crate) handle: std::thread::JoinHandle<Result<Window>>,
}

/// The points of a prepared floor map within `window_radius_m` of `center`, ready for
/// registration.
pub(crate) fn make_window(
    all: &GaussianCloud,
    name: &str,
    center: Vector3<f64>,
    o: &LocalizerOptions,
) -> Result<Window> {
    let r2 = o.window_radius_m * o.window_radius_m;
    let keep: Vec<usize> = (0..all.points.len())
        .filter(|&i| {
            let p = all.points[i];
            (p[0] as f64 - center.x).powi(2) + (p[1] as f64 - center.y).powi(2) <= r2
        })
        .collect();
    if keep.len() < 50 {
        return Err(Error::Map(format!(
            "floor {name}: the window at ({:.1}, {:.1}) holds {} points",
            center.x,
            center.y,
            keep.len()
        )));
    }
    let pts: Vec<Point> = keep.iter().map(|&i| all.points[i]).collect();
    let covariances = keep.iter().map(|&i| all.covariances[i]).collect();
    let occupied = pts.iter().map(|p| cell(&to_v(p), o.resolution_m)).collect();
    let tree = storey_cloud::KdTree::build(&pts);
    let cloud = GaussianCloud { points: pts, covariances, tree };
    let (vgicp, gicp) = match o.method {
        MapMethod::Vgicp => {
            (Some(GaussianVoxelMap::new(cloud, o.resolution_m).map_err(|e| Error::Map(e.to_string()))?), None)
        }
        MapMethod::Gicp => (None, Some(cloud)),
    };
    Ok(Window { center, vgicp, gicp, occupied })
}

pub(crate) fn to_v(p: &Point) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

pub(crate) use storey_cloud::pose::planar;

pub(crate) fn cell(p: &Vector3<f64>, r: f64) -> [i32; 3] {
    [(p.x / r).floor() as i32, (p.y / r).floor() as i32, (p.z / r).floor() as i32]
}
