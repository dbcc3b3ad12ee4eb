//! Point-cloud registration for storey: GICP (paper eq. 2-4), VGICP (the "FAST-GICP" of
//! section IV.A.3) and NDT (floor stacking, eq. 1, and LiDAR odometry, Fig. 5).
//!
//! A target is prepared once ([`GaussianCloud`], [`GaussianVoxelMap`], [`NdtMap`]) and
//! reused for many sources; every method returns one [`Registration`] (transform,
//! fitness, converged, iterations, inliers, information matrix, degenerate flag). All share
//! one SE(3) optimizer ([`OptimizerOptions`]) and a parallel reduction over points.
//! Data flow: raw points → [`register`] (filter → downsample → prepare → align).
//!
//! ```
//! use storey_register::{MethodKind, Settings, register};
//! let wall = |x0: f32| (0..40).flat_map(move |i| (0..40).map(move |j| [x0, i as f32 * 0.1, j as f32 * 0.1]));
//! let cloud: Vec<[f32; 3]> = wall(0.0).chain(wall(3.0)).map(|p| [p[0], p[1], p[2]]).collect();
//! let s = Settings { method: MethodKind::Gicp, downsample_m: 0.0, ..Default::default() };
//! let r = register(&cloud, &cloud, &nalgebra::Isometry3::identity(), &s, &mut |_, _| {}).unwrap();
//! assert!(r.transform.translation.vector.norm() < 1e-3);
//! ```

mod error;
mod gicp;
mod kernel;
mod ndt;
mod near;
mod optimize;
mod pipeline;
mod result;
pub mod se3;
mod sym;
mod vgicp;
mod voxelmap;

pub use error::{Error, Result};
pub use gicp::{GaussianCloud, GicpOptions, align_gicp};
pub use kernel::RobustKernel;
pub use ndt::{NdtMap, NdtMapOptions, NdtOptions, align_ndt, gauss_constants};
pub use optimize::{Method, OptimizerOptions};
pub use pipeline::{MethodKind, Settings, Stage, register};
pub use result::{Registration, fitness};
pub use vgicp::{GaussianVoxelMap, VgicpOptions, align_vgicp};
pub use voxelmap::VoxelNeighbors;
