//! storey-perceive: what the robot's sensors say about the space around it (seed paper
//! IV.C). Today: the drivable region of IV.C.2 (Fig. 8, Fig. 14) from the 2D laser scans,
//! a [`Tracker`] that follows people in them for the local planner, the elevator's position
//! from a camera's segmentation fused with the LiDAR ([`elevator`], eq. 9-10, with the
//! mirror rule) with the labels of a segmentation network run from ONNX by [`onnx`] (storey's
//! own, [`OnnxSegmenter::builtin`]), and the docking markers of IV.D.4: [`apriltag`] detection (tag36h11) and
//! pose.
//!
//! [`DrivableOptions`] (the paper's 5 m × 5 m grid of 0.05 m cells) → [`drivable_region`]
//! registers the laser returns (base frame) as obstacle cells, expands each by eq. (11)
//! into a cost map ([`CostGrid`]), and walks rays from the robot's centre to every border
//! cell until they meet the expanded area: the [`DrivableRegion`] (cells, boundary, `r_max`),
//! whose [`DrivableRegion::boarded`] is the paper's "aboard and door closed" test and whose
//! [`DrivableRegion::nearest`] gives the boarding goal.
//!
//! ```
//! use storey_perceive::{DrivableOptions, drivable_region};
//! // A wall 1 m ahead, the rest open: the region stops short of it.
//! let wall: Vec<[f64; 2]> = (-20..=20).map(|i| [1.0, i as f64 * 0.05]).collect();
//! let r = drivable_region(&wall, &DrivableOptions::default()).unwrap();
//! assert!(r.contains([0.5, 0.0]) && !r.contains([1.2, 0.0]));
//! ```

pub mod apriltag;
mod drivable;
pub mod elevator;
mod error;
pub mod onnx;
pub mod segment;
mod track;

pub use drivable::{CostGrid, DrivableOptions, DrivableRegion, drivable_region};
pub use error::{Error, Result};
pub use onnx::OnnxSegmenter;
pub use segment::Segmenter;
pub use track::{Track, Tracker, TrackerOptions};
