//! What reaches the robot between two steps: sensor data with its own time stamps, and
//! events from the outside world (the elevator, later the control center). A driver, a
//! bag player or the simulator's harness fills a [`SensorFrame`]; the robot never asks
//! for anything.

use storey_cloud::Point;

/// One 3D LiDAR revolution as the sensor gave it: points in the sensor frame at their
/// own firing times (not deskewed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarSweep {
    /// Time of the sweep's first firing (s).
    pub stamp: f64,
    /// Returns, sensor frame (m; x forward, z up).
    pub points: Vec<Point>,
    /// Time of each return from `stamp` (s), as long as `points`.
    pub t: Vec<f32>,
}

/// One planar laser scan, as ROS's `sensor_msgs/LaserScan`: beam `i` at
/// `angle_min + i · angle_increment` in the scanner's frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserScan {
    /// Time of the scan (s).
    pub stamp: f64,
    /// First beam's angle (rad).
    pub angle_min: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Ranges (m); non-finite where nothing was seen.
    pub ranges: Vec<f32>,
}

impl LaserScan {
    /// The returns as points in the base frame, given the scanner's mount.
    pub fn points_in_base(&self, mount: &crate::LaserMount) -> Vec<[f64; 2]> {
        let (s, c) = mount.yaw_rad.sin_cos();
        self.ranges
            .iter()
            .enumerate()
            .filter(|(_, r)| r.is_finite() && **r > 0.0)
            .map(|(i, &r)| {
                let a = self.angle_min + i as f64 * self.angle_increment;
                let (x, y) = (r as f64 * a.cos(), r as f64 * a.sin());
                [mount.x_m + c * x - s * y, mount.y_m + s * x + c * y]
            })
            .collect()
    }
}

/// One wheel-odometry message: the base's pose in the odometry frame (which drifts) and
/// its measured velocities.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelOdometry {
    /// Time (s).
    pub stamp: f64,
    /// `[x, y, yaw]` of the base in the odometry frame (m, rad).
    pub pose: [f64; 3],
    /// Linear velocity (m/s).
    pub v: f64,
    /// Angular velocity (rad/s).
    pub w: f64,
}

/// One IMU message (the part a planar base uses).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuSample {
    /// Time (s).
    pub stamp: f64,
    /// Yaw rate about the base's z axis (rad/s), bias included.
    pub gyro_z: f64,
}

/// The robot's cameras (the paper's four; docking uses the front and the rear one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CameraId {
    /// Looking ahead.
    Front,
    /// Looking back.
    Rear,
}

/// One 8-bit grayscale image, row-major, as a camera driver gives it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraImage {
    /// Time of the exposure (s).
    pub stamp: f64,
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// `width × height` intensities.
    pub pixels: Vec<u8>,
}

/// What the docking station tells the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum StationEvent {
    /// The manipulator has put `parcels` into the box and closed its cover (the answer to
    /// [`crate::StationRequest::Load`]).
    Loaded {
        /// Parcels put in.
        parcels: usize,
    },
}

/// What the transport of the control-center link tells the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum CenterEvent {
    /// A connection is up: the robot's next output says hello and resends what was not
    /// acknowledged.
    Connected,
    /// The connection is gone (what the robot sends meanwhile waits for the next).
    Disconnected,
    /// A frame from the center (JSON, [`storey_center::link::CenterMsg`]).
    Frame(String),
}

/// What the parcel box tells the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum BoxEvent {
    /// The box was opened for `parcel` ([`crate::BoxRequest::Open`]) and the parcel taken
    /// out; the cover is closed again.
    Taken {
        /// The parcel.
        parcel: String,
    },
}

/// Something the outside world tells the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum InEvent {
    /// A message from the elevator API, as its client (or a harness that carries the
    /// frames to a bank in the same process) read it: a reply to a
    /// [`crate::Request::Elevator`] (by its id), a refusal, a call-state or lift event.
    Elevator(storey_elevator::Event),
    /// A message from the docking station.
    Station(StationEvent),
    /// The control center's link.
    Center(CenterEvent),
    /// The parcel box.
    ParcelBox(BoxEvent),
}

/// Everything that arrived since the previous step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorFrame {
    /// A completed LiDAR sweep, if one ended.
    pub lidar: Option<LidarSweep>,
    /// The newest front laser scan.
    pub front_laser: Option<LaserScan>,
    /// The newest rear laser scan.
    pub rear_laser: Option<LaserScan>,
    /// Wheel odometry messages, oldest first.
    pub odometry: Vec<WheelOdometry>,
    /// IMU messages, oldest first.
    pub imu: Vec<ImuSample>,
    /// Camera images asked for by the previous step's [`crate::Output::cameras`]
    /// (only those: a camera not asked for sends nothing).
    pub cameras: Vec<(CameraId, CameraImage)>,
    /// Events from outside, in the order they arrived.
    pub events: Vec<InEvent>,
}
