//! storey-localize: map-based localization across floors (seed paper IV.A.3, Fig. 5).
//!
//! A [`Localizer`] holds the integrated navigation map's floors and, for each voxelised
//! scan, predicts the pose by NDT LiDAR odometry against the previous scan (seeded by wheel
//! odometry when given), then registers the scan by VGICP (or GICP) against the **current
//! floor only**, restricted to a sliding window of radius `r` around the robot. A
//! registration that fails the acceptance test (convergence, overlap, fitness, Hessian,
//! jump from the prediction) is replaced by the prediction and counted; after
//! `lost_after` in a row the localizer declares itself lost and re-initialises by a
//! search over position and yaw around the last good pose.

mod deskew;
mod error;
mod event;
mod localizer;
mod odometry;
mod options;
mod window;

pub use deskew::{Twist, deskew};
pub use error::{Error, Result};
pub use event::{BadScan, Confidence, Estimate, Event, Rejection, StageTimes};
pub use localizer::{FloorMap, Localizer, ScanInput};
pub use odometry::{NdtOdometry, ndt_odometry, odometry_map_options, odometry_options};
pub use options::{LocalizerOptions, MapMethod};
