//! Recordings for storey.
//!
//! * [`foxglove::Recorder`]: a run (simulated or replayed) written as an MCAP file with
//!   Foxglove's well-known schemas, to scrub through in Foxglove or any MCAP reader.
//! * [`bag::Bag`]: ROS 2 bags read without a ROS install, in both rosbag2 storages (MCAP,
//!   sqlite3), and [`cdr`]: `sensor_msgs/msg/PointCloud2` (any field layout), `Imu` and
//!   `nav_msgs/msg/Odometry` decoded from their CDR bytes.
//!
//! ```no_run
//! let bag = storey_record::Bag::open(std::path::Path::new("run_bag")).unwrap();
//! for m in bag.messages("/ouster/points", storey_record::POINT_CLOUD2).unwrap() {
//!     let cloud = storey_record::cdr::point_cloud2(&m.data).unwrap();
//!     println!("{} points at {} s", cloud.cloud.len(), cloud.stamp);
//! }
//! ```

pub mod bag;
pub mod cdr;
pub mod error;
pub mod foxglove;

pub use bag::{Bag, Message, StorageId, Topic};
pub use error::{Error, Result};
pub use foxglove::{Level, Lines, RecordOptions, Recorder, Written};

/// `sensor_msgs/msg/PointCloud2`.
pub const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
/// `sensor_msgs/msg/Imu`.
pub const IMU: &str = "sensor_msgs/msg/Imu";
/// `nav_msgs/msg/Odometry`.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
