//! Point clouds for storey: the [`PointCloud`] type, PCD and PLY files, filters, the
//! voxel grid, the KD-tree and per-point covariances that registration, maps,
//! localization and the simulator all stand on.
//!
//! Data flow: [`read`] a file → [`remove_invalid`] / [`crop_radius`] →
//! [`voxel_downsample`] → [`KdTree::build`] → [`estimate_covariances`] (GICP's input,
//! paper eq. 3-4) → registration (`storey-register`).
//!
//! ```
//! use storey_cloud::{KdTree, NearestNeighbors, PointCloud, voxel_downsample};
//! let cloud = PointCloud::from_points(vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [2.0, 0.0, 0.0]]);
//! let down = voxel_downsample(cloud.points(), 1.0).unwrap();
//! assert_eq!(down.len(), 2);
//! let tree = KdTree::build(&down);
//! assert_eq!(tree.nearest(&[1.9, 0.0, 0.0], 1.0).unwrap().index, 1);
//! ```

mod cloud;
mod codec;
mod covariance;
mod eigen3;
mod error;
mod filter;
mod io;
mod kdtree;
pub mod lzf;
mod pcd;
mod ply;
pub mod pose;
mod voxel;

pub use cloud::{Field, FieldData, Point, PointCloud, ScalarType, Viewpoint, is_valid};
pub use covariance::{CovarianceOptions, LocalGeometry, Regularization, estimate_covariances};
pub use eigen3::symmetric_eigen;
pub use error::{Error, Result};
pub use filter::{crop_box, crop_radius, keep, remove_invalid};
pub use io::{Encoding, Format, MAX_TEXT_BYTES, encode, read, read_detect, read_text, write, write_atomic};
pub use kdtree::{BruteForce, KdTree, LEAF_SIZE, NearestNeighbors, Neighbor};
pub use pcd::{PcdEncoding, read_pcd, write_pcd};
pub use ply::{PlyEncoding, read_ply, write_ply};
pub use voxel::{
    VOXEL_KEY_LIMIT, VoxelKeyHasher, VoxelKeyMap, floor_i64, voxel_centroids, voxel_centroids_where, voxel_downsample,
    voxel_key,
};
