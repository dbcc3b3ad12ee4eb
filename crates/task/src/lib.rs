//! storey-task: the robot's mind (seed paper IV.D, Fig. 2) as a plain value.
//!
//! A [`Robot`] is built from a map [`storey_map::Bundle`] and a [`RobotConfig`] (TOML,
//! the paper's values as defaults). [`Robot::step`] takes a [`SensorFrame`] (a LiDAR
//! sweep, laser scans, wheel odometry, IMU, events from outside) and returns an
//! [`Output`]: a [`Velocity`], [`Request`]s (an elevator ride), the [`TaskState`] and
//! diagnostics. It never blocks and never reads a clock. Data flow per step: odometry
//! into the [`pose::MotionTrack`] → the sweep localized on the current floor → the
//! estimate propagated to `now` → the task state → the [`Controller`] on the floor leg.
//!
//! ```
//! let config = storey_task::RobotConfig::from_toml("[lidar]\nx_m = 0.3\n", "robot.toml").unwrap();
//! assert_eq!(config.lidar.sweep_s(), 0.1);
//! assert!(storey_task::RobotConfig::from_toml("[base]\nv_max_mps = 0\n", "robot.toml").is_err());
//! ```

mod config;
mod controller;
mod error;
mod frame;
mod output;
pub mod pose;
mod robot;
mod state;
mod teb_controller;

pub use config::{
    BaseConfig, BoardingAim, CameraMount, ControllerKind, DockOptions, ElevatorOptions, LaserMount, LidarMount,
    MarkerConfig, PursuitOptions, RobotConfig, SegmenterSource, TaskOptions,
};
pub use controller::{Controller, LocalContext, PurePursuit, Stop};
pub use error::{Error, Result};
pub use frame::{
    BoxEvent, CameraId, CameraImage, CenterEvent, ImuSample, InEvent, LaserScan, LidarSweep, SensorFrame, StationEvent,
    WheelOdometry,
};
pub use output::{
    BoxRequest, Diagnostics, ElevatorRequest, FloorPose, Localization, MarkerSighting, Output, Request, RobotEvent,
    StationRequest, Velocity,
};
pub use robot::Robot;
pub use robot::{Deliveries, HEARTBEAT_S, Tour};
pub use state::{
    BlockReason, DeliveryPhase, DockFailure, DockPhase, ElevatorFailure, Reason, RidePhase, StateKind, TaskState,
};
pub use teb_controller::TebController;
