//! The robot's configuration: its base, where each sensor sits on it, and every stage's
//! settings. A TOML file names only what differs from the defaults (the values the paper
//! gives, else those measured in the simulator); [`RobotConfig::from_toml`] parses and
//! validates once, naming the field of any bad value.
//!
//! ```toml
//! [base]
//! v_max_mps = 1.0
//! [lidar]
//! x_m = 0.3        # 0.3 m ahead of the axle
//! [follower]
//! cruise_mps = 0.8
//! [localizer]
//! window_radius_m = 20.0
//! ```

use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::Path;
use storey_localize::LocalizerOptions;
use storey_perceive::{DrivableOptions, TrackerOptions};
use storey_plan::PlannerOptions;
use storey_plan::teb::TebOptions;

/// Everything a [`crate::Robot`] is built from besides its map.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The differential-drive base.
    pub base: BaseConfig,
    /// The 3D LiDAR's mount and sweep.
    pub lidar: LidarMount,
    /// The front 2D laser's mount.
    pub front_laser: LaserMount,
    /// The rear 2D laser's mount.
    pub rear_laser: LaserMount,
    /// Which local controller drives: the timed elastic band (default) or pure pursuit.
    pub controller: ControllerKind,
    /// The pure-pursuit follower (the first [`crate::Controller`]).
    pub follower: PursuitOptions,
    /// The timed-elastic-band local planner (seed paper IV.B.2, Algorithm 1). Its speed
    /// and acceleration limits are the base's unless the file sets them here.
    pub teb: TebOptions,
    /// The people tracker that gives the band its moving obstacles.
    pub tracker: TrackerOptions,
    /// The task level: goals, patience, elevator rides.
    pub task: TaskOptions,
    /// Scan-to-map localization (seed paper IV.A.3).
    pub localizer: LocalizerOptions,
    /// Global routes (seed paper IV.B.1). Its `speed_mps` is the follower's cruise speed
    /// unless the file sets it.
    pub planner: PlannerOptions,
    /// The elevator task (seed paper IV.D.2, Fig. 9): calls, door holds, boarding and
    /// exiting, recovery.
    pub elevator: ElevatorOptions,
    /// The drivable region from the 2D lasers (seed paper IV.C.2, eq. 11): the boarding
    /// goal and the "aboard and door closed" test.
    pub drivable: DrivableOptions,
    /// The front camera (docking: the markers ahead).
    pub front_camera: CameraMount,
    /// The rear camera (docking: the markers behind, after the 180° turn).
    pub rear_camera: CameraMount,
    /// Docking at the station by its two AprilTag markers (seed paper IV.D.4, Table 1,
    /// Algorithm 2).
    pub dock: DockOptions,
}

/// A level camera on the base: where it sits and its pinhole intrinsics (pixels, the
/// centre of pixel (x, y) at (x + 0.5, y + 0.5)). A file that gives a camera's table
/// gives every field.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Ahead of the axle centre (m).
    pub x_m: f64,
    /// To its left (m).
    pub y_m: f64,
    /// Above the floor (m).
    pub z_m: f64,
    /// Yaw of its optical axis from the base's x axis (rad): π for one looking back.
    pub yaw_rad: f64,
    /// Focal lengths and principal point (px).
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
}

impl CameraMount {
    /// The paper's front camera: 640 × 480 with a 90° horizontal field of view, 0.8 m up
    /// at the front of a 0.7 m body.
    pub fn front() -> CameraMount {
        CameraMount { x_m: 0.36, y_m: 0.0, z_m: 0.8, yaw_rad: 0.0, fx: 320.0, fy: 320.0, cx: 320.0, cy: 240.0 }
    }

    /// The same at the back, looking back.
    pub fn rear() -> CameraMount {
        CameraMount { x_m: -0.36, yaw_rad: std::f64::consts::PI, ..CameraMount::front() }
    }

    /// The intrinsics as the tag pose wants them.
    pub fn intrinsics(&self) -> storey_perceive::apriltag::Intrinsics {
        storey_perceive::apriltag::Intrinsics { fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy }
    }

    /// A point of the camera frame (x right, y down, z forward) in the base frame's
    /// plane (m): the camera is level.
    pub fn to_base(&self, p: [f64; 3]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let (ahead, left) = (p[2], -p[0]);
        [self.x_m + c * ahead - s * left, self.y_m + s * ahead + c * left]
    }
}

/// One of the station's markers: its tag36h11 id, its edge length and where it is in the
/// station's frame (origin at the docking point, x along the station's axis into it,
/// y to the left; m).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerConfig {
    /// Tag id (tag36h11).
    pub id: u32,
    /// Edge length of the tag's black square (m).
    pub size_m: f64,
    /// Its centre in the station frame (m).
    pub xy: [f64; 2],
    /// Its centre's height above the floor (m), if known. With both markers' heights
    /// known and both below the level cameras, no camera row above the horizon is
    /// searched for them (half the image).
    #[serde(default)]
    pub z_m: Option<f64>,
}

/// Docking by markers (seed paper IV.D.4, Table 1, Algorithm 2). The station's geometry
/// (the defaults: building B's rooftop station) is given in its own frame: origin at the
/// docking point, x along the axis into the station, y to the left. The map gives the
/// axis's direction (the dock node and the node before it) as the prior; the markers fix
/// the station's position: first the outside marker, then the inside one.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DockOptions {
    /// The large marker outside, beside the gate.
    pub outside_marker: MarkerConfig,
    /// The marker inside, on the station's back wall.
    pub inside_marker: MarkerConfig,
    /// The gate's centre (station frame, m).
    pub gate_xy: [f64; 2],
    /// α: state 1 begins when the front camera sees the outside marker this close (m).
    pub alpha_m: f64,
    /// β: state 3 (the docking point) when the front camera sees the inside marker this
    /// close to the base centre (m; 1.38 m at building B's station).
    pub beta_m: f64,
    /// γ: a marker seen by the rear camera this long counts (s): the inside one before
    /// loading, the outside one to leave docking.
    pub gamma_s: f64,
    /// Standing time at the docking point before the 180° turn (s; the paper's 3 s).
    pub stop_s: f64,
    /// Speed of every docking move (m/s).
    pub approach_mps: f64,
    /// Turn rate of every docking turn (rad/s).
    pub turn_rps: f64,
    /// The entrance point, this far in front of the gate on the axis (m).
    pub entrance_m: f64,
    /// Departing, the base drives at most this far out of the gate while the rear camera
    /// looks for the outside marker (m).
    pub exit_m: f64,
    /// Searching, the base stands on the axis where the outside marker is this far off
    /// the front camera's axis (degrees) ...
    pub view_bearing_deg: f64,
    /// ... and looks this long before it backs off `back_off_m` and looks again (s); a
    /// marker expected in view and unseen this long is lost.
    pub look_s: f64,
    /// Each further search backs off this much more (m).
    pub back_off_m: f64,
    /// Searches before the docking fails (a typed failure).
    pub max_searches: usize,
    /// Position tolerance of the docking point (m).
    pub tolerance_m: f64,
    /// Something in the way (a person in the entrance) this long: a typed failure (s).
    pub blocked_timeout_s: f64,
    /// Images are asked for this often while a camera is needed (s).
    pub camera_period_s: f64,
}

impl Default for DockOptions {
    fn default() -> Self {
        DockOptions {
            outside_marker: MarkerConfig { id: 0, size_m: 0.3, xy: [-5.62, -1.6], z_m: Some(0.6) },
            inside_marker: MarkerConfig { id: 1, size_m: 0.3, xy: [1.38, 0.0], z_m: Some(0.5) },
            gate_xy: [-5.6, 0.0],
            alpha_m: 4.0,
            beta_m: 1.38,
            gamma_s: 1.0,
            stop_s: 3.0,
            approach_mps: 0.3,
            turn_rps: 0.6,
            entrance_m: 0.6,
            exit_m: 2.8,
            view_bearing_deg: 36.0,
            look_s: 2.0,
            back_off_m: 0.4,
            max_searches: 3,
            tolerance_m: 0.03,
            blocked_timeout_s: 300.0,
            camera_period_s: 0.2,
        }
    }
}

/// How the robot rides elevators.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElevatorOptions {
    /// Seconds of each door hold asked for while boarding and exiting (the API allows up
    /// to 10); renewed while the robot is in the doorway.
    pub hold_s: f64,
    /// A hold is renewed when this many seconds of it are left.
    pub hold_renew_s: f64,
    /// Once the car stands open, the robot waits this long before it moves in: people
    /// get out first (s).
    pub let_out_s: f64,
    /// Speed through a car door, in and out (m/s), when the robot makes those moves
    /// straight itself: with a controller that cannot drive backwards (pure pursuit).
    /// The timed elastic band drives them within its own limits (`[teb]`).
    pub door_mps: f64,
    /// Turn rate while aligning with the door (rad/s).
    pub align_rps: f64,
    /// Clearance kept ahead of the base's footprint in the doorway (m), in the straight
    /// moves (`door_mps`).
    pub clearance_m: f64,
    /// The way into the car may be blocked this long (a person stepping out) before the
    /// robot lets the car go and calls again (s).
    pub blocked_s: f64,
    /// No car standing open at the hall this long after the call: a typed failure (s).
    pub wait_timeout_s: f64,
    /// Inside the car with its door still open this long (a person holding it, a door
    /// that will not close): the robot backs out and calls again (s).
    pub aboard_timeout_s: f64,
    /// Aboard with the door closed this long without the car opening at the target floor
    /// (a car stuck between floors): a typed failure, for an operator (s).
    pub ride_timeout_s: f64,
    /// A move out of a car (the exit at the target floor, backing out at the start) may
    /// take this long (a person standing in the way) before the robot releases the
    /// car's doors, so it is not held from everyone else, and reports a typed failure
    /// for an operator (s).
    pub exit_timeout_s: f64,
    /// Seconds before calling again after a cancelled call or a car let go.
    pub retry_backoff_s: f64,
    /// Calls per ride before the robot gives up (a typed failure).
    pub max_calls: usize,
    /// A boarding goal is inside the car when it is at least this far past the hall node
    /// towards the car's centre, as a share of that distance.
    pub inside_share: f64,
    /// Sweeps in a row the localizer must register (accepted) at the new floor's hall
    /// before the robot drives on; without them within four times as many, it
    /// re-initialises around the hall.
    pub settle_scans: usize,
    /// What the boarding goal (the drivable region's nearest point) is nearest to.
    pub aim: BoardingAim,
    /// [`BoardingAim::Camera`]: the elevator detection's fusion of the front camera's
    /// labels with the LiDAR (eq. 9-10).
    pub fusion: storey_perceive::elevator::FusionOptions,
    /// The mirror rule: a reflection of the robot counts as an elevator's door when the
    /// mirror it is seen in lies within this distance of an elevator node of the map (m).
    pub mirror_radius_m: f64,
    /// [`BoardingAim::Camera`]: images asked for at the hall before the robot boards by
    /// the map's centre instead.
    pub look_tries: usize,
    /// [`BoardingAim::Camera`]: how much farther from the door than the hall node the
    /// robot looks from (m). From the hall node (0.6 m before the door) the front camera,
    /// 0.35 m ahead of the base, sees only the middle half metre of a 1 m door; from 0.6 m
    /// farther back, all of it.
    pub look_back_m: f64,
    /// [`BoardingAim::Camera`]: the segmentation the front camera is read with.
    pub segmenter: SegmenterSource,
}

/// Where the robot's segmentation network comes from (`elevator.segmenter`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmenterSource {
    /// storey's own network (`storey_perceive::OnnxSegmenter::builtin`), trained on the
    /// simulator's views.
    #[default]
    Builtin,
    /// An ONNX network of the user's, by `storey_perceive::OnnxSegmenter`'s contract
    /// (`segmenter = { model = "seg.onnx" }`).
    Model(std::path::PathBuf),
    /// Whatever the integration sets with [`crate::Robot::set_segmenter`]: in storey's
    /// simulator harness, the simulator's true masks with a network's error model.
    External,
}

/// What the robot aims at when it boards: the boarding goal is the drivable region's
/// point nearest to it (seed paper IV.C.2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoardingAim {
    /// The car's centre, the map's elevator node.
    Map,
    /// The paper's way: before the car opens, `look_back_m` behind the hall node, the
    /// front camera's segmentation (`segmenter`: storey's own network unless set) fused
    /// with a LiDAR sweep gives the shut mirror door and the robot's own reflection in it
    /// (`P_reflected_robot`), accepted by the mirror rule near the car's node. The aim is
    /// the door's centre moved in square to the mirror (the reflection lies on its normal
    /// through the robot) to the depth of the map's centre. Without an accepted look (no
    /// segmenter, the car already open, nothing seen), the map's centre. The default.
    #[default]
    Camera,
}

impl Default for ElevatorOptions {
    fn default() -> Self {
        ElevatorOptions {
            hold_s: 8.0,
            hold_renew_s: 3.0,
            let_out_s: 2.0,
            door_mps: 0.3,
            align_rps: 0.8,
            clearance_m: 0.05,
            blocked_s: 8.0,
            wait_timeout_s: 600.0,
            aboard_timeout_s: 30.0,
            ride_timeout_s: 300.0,
            exit_timeout_s: 120.0,
            retry_backoff_s: 5.0,
            max_calls: 10,
            inside_share: 0.7,
            settle_scans: 5,
            aim: BoardingAim::Camera,
            fusion: storey_perceive::elevator::FusionOptions::default(),
            mirror_radius_m: 2.0,
            look_tries: 5,
            look_back_m: 0.6,
            segmenter: SegmenterSource::Builtin,
        }
    }
}

/// A planner setting out of range as the robot config's error naming its field.
/// The largest robot file [`RobotConfig::load`] reads (1 MiB; the defaults in full are a
/// few kB).
pub const MAX_ROBOT_FILE_BYTES: u64 = 1 << 20;

pub(crate) fn config_error(e: storey_plan::PlanError) -> Error {
    match e {
        storey_plan::PlanError::Setting { name, value, expected } => Error::Config { field: name, value, expected },
        other => Error::Plan(other),
    }
}

/// The band turns at most this fast unless `[teb] w_max_rps` says otherwise (rad/s): at
/// the base's 1.5 rad/s the localizer lost track after an elevator ride on simulated day
/// 15 (51 failed scans); at 1.2 it did not (at 1.0, pure pursuit's turn rate, the band
/// passed people in the corridor scene less well: 3 runs of 20 with a contact).
pub const BAND_TURN_RPS: f64 = 1.2;

/// The local controller behind [`crate::Controller`] (`controller = "pure-pursuit"` in
/// the file for the old follower).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// [`crate::TebController`]: the timed elastic band with people tracked (seed paper
    /// IV.B.2). On the simulated days 1 and 2 it touches nobody, nor does pure pursuit
    /// since its footprint is swept along the command's arc (before that, pure pursuit
    /// touched people 3 and 9 times, the band 0 and 1).
    #[default]
    Teb,
    /// [`crate::PurePursuit`] with Nav2's collision-monitor zones.
    PurePursuit,
}

/// The base: its outline and limits.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaseConfig {
    /// Footprint polygon in the base frame (m; x forward, y left, the axle centre at the
    /// origin), counter-clockwise. Default: a 0.6 m square.
    pub footprint: Vec<[f64; 2]>,
    /// Top speed (m/s).
    pub v_max_mps: f64,
    /// Top turn rate (rad/s).
    pub w_max_rps: f64,
    /// Linear acceleration (m/s²).
    pub a_max_mps2: f64,
    /// Angular acceleration (rad/s²).
    pub alpha_max_rps2: f64,
}

impl Default for BaseConfig {
    fn default() -> Self {
        BaseConfig {
            footprint: vec![[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]],
            v_max_mps: 1.2,
            w_max_rps: 1.5,
            a_max_mps2: 0.8,
            alpha_max_rps2: 2.0,
        }
    }
}

impl BaseConfig {
    /// `teb` with this base's speed and acceleration limits, its turn rate at most
    /// [`BAND_TURN_RPS`].
    pub fn teb_limits(&self, teb: TebOptions) -> TebOptions {
        TebOptions {
            v_max_mps: self.v_max_mps,
            w_max_rps: self.w_max_rps.min(BAND_TURN_RPS),
            a_max_mps2: self.a_max_mps2,
            alpha_max_rps2: self.alpha_max_rps2,
            ..teb
        }
    }

    /// How far the footprint reaches ahead of the axle (m).
    pub fn front_m(&self) -> f64 {
        self.footprint.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max)
    }

    /// How far it reaches behind it (m, positive).
    pub fn rear_m(&self) -> f64 {
        -self.footprint.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min)
    }

    /// Half its width (m).
    pub fn half_width_m(&self) -> f64 {
        self.footprint.iter().map(|p| p[1].abs()).fold(0.0, f64::max)
    }
}

/// Where the 3D LiDAR sits on the base and how fast it spins.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarMount {
    /// Ahead of the axle centre (m).
    pub x_m: f64,
    /// To its left (m).
    pub y_m: f64,
    /// Above the floor (m). Default: an Ouster OS1 on the paper's robot, 0.65 m.
    pub z_m: f64,
    /// Yaw of the sensor's x axis from the base's (rad).
    pub yaw_rad: f64,
    /// Revolutions per second (Hz): the sweep lasts `1 / rate_hz`. Default 10 (OS1).
    pub rate_hz: f64,
}

impl Default for LidarMount {
    fn default() -> Self {
        LidarMount { x_m: 0.0, y_m: 0.0, z_m: 0.65, yaw_rad: 0.0, rate_hz: 10.0 }
    }
}

impl LidarMount {
    /// The duration of one sweep (s).
    pub fn sweep_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// Where a 2D laser sits on the base (its scan plane is horizontal). A file that gives a
/// laser's table gives all three fields.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserMount {
    /// Ahead of the axle centre (m).
    pub x_m: f64,
    /// To its left (m).
    pub y_m: f64,
    /// Yaw of its zero beam from the base's x axis (rad): π for one facing back.
    pub yaw_rad: f64,
}

impl LaserMount {
    /// The front RPLIDAR A2 of the paper's robot, 0.25 m ahead of the axle.
    pub fn front() -> LaserMount {
        LaserMount { x_m: 0.25, y_m: 0.0, yaw_rad: 0.0 }
    }

    /// The rear laser: 0.25 m behind the axle, facing back.
    pub fn rear() -> LaserMount {
        LaserMount { x_m: -0.25, y_m: 0.0, yaw_rad: std::f64::consts::PI }
    }
}

/// Pure pursuit with a slowdown zone and a stopping box (Nav2's collision monitor).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PursuitOptions {
    /// Cruise speed (m/s).
    pub cruise_mps: f64,
    /// Look-ahead distance along the path (m).
    pub lookahead_m: f64,
    /// Speed cap (m/s) while the front laser sees something in the slowdown zone (0:
    /// stop there; the cruise speed or more: no slowdown).
    pub slow_mps: f64,
    /// The slowdown zone, base frame: up to this far ahead of the axle (m) ...
    pub slow_zone_ahead_m: f64,
    /// ... and this far either side of the centre line (m).
    pub slow_zone_half_width_m: f64,
    /// The stopping box reaches this far ahead of the axle (m), and never past the goal.
    pub stop_reach_m: f64,
    /// ... and is the footprint's width plus this on each side (m).
    pub stop_margin_m: f64,
    /// Heading error (rad) above which the robot turns on the spot.
    pub turn_in_place_rad: f64,
    /// Waiting this long (s) in front of something in the stopping box, the robot backs
    /// up (Nav2's back-up recovery) ...
    pub wait_before_backing_s: f64,
    /// ... for this long (s) ...
    pub backing_s: f64,
    /// ... at this speed (m/s), if the rear laser sees this far behind the base clear.
    pub backing_mps: f64,
    /// The rear check reaches this far behind the footprint (m).
    pub rear_clear_m: f64,
}

impl Default for PursuitOptions {
    fn default() -> Self {
        PursuitOptions {
            cruise_mps: 1.0,
            lookahead_m: 0.9,
            slow_mps: 0.35,
            slow_zone_ahead_m: 2.5,
            slow_zone_half_width_m: 0.75,
            stop_reach_m: 1.1,
            stop_margin_m: 0.08,
            turn_in_place_rad: 0.9,
            wait_before_backing_s: 3.0,
            backing_s: 1.0,
            backing_mps: 0.2,
            rear_clear_m: 0.4,
        }
    }
}

/// The task level.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskOptions {
    /// A goal is reached within this distance (m).
    pub goal_tolerance_m: f64,
    /// A start or goal pose is snapped onto the graph within this distance (m).
    pub max_snap_m: f64,
    /// A leg counts as stuck (state `Blocked`) after this many seconds per metre of its
    /// path ...
    pub patience_s_per_m: f64,
    /// ... plus this many (s).
    pub patience_extra_s: f64,
    /// Position search radius (m) of an initialisation from a coarse guess.
    pub init_radius_m: f64,
    /// Odometry and IMU samples older than this (s) are dropped from the robot's buffer.
    pub odometry_history_s: f64,
    /// Standing still (waiting at a door, idle), a sweep is registered against
    /// the map only once the base has moved this far since the last registered sweep (m)
    /// ... (as AMCL's `update_min_d`; the pose moves on by odometry meanwhile)
    pub update_min_d_m: f64,
    /// ... or turned this much (degrees; AMCL's `update_min_a`) ...
    pub update_min_a_deg: f64,
    /// ... or this long after it (s; 0: every sweep is registered).
    pub update_max_s: f64,
    /// Driving a floor leg with wheel odometry after an accepted registration, a sweep is
    /// registered at most this often (s): the robot declines the sweeps between (it says
    /// so in [`crate::Output::lidar`]) and its pose runs on by odometry, as AMCL updates
    /// only every `update_min_d` of travel. 0 (or one sweep period): every sweep.
    pub drive_register_s: f64,
}

impl Default for TaskOptions {
    fn default() -> Self {
        TaskOptions {
            goal_tolerance_m: 0.2,
            max_snap_m: 3.0,
            patience_s_per_m: 6.0,
            patience_extra_s: 60.0,
            init_radius_m: 1.5,
            odometry_history_s: 2.0,
            update_min_d_m: 0.02,
            update_min_a_deg: 1.0,
            update_max_s: 1.0,
            drive_register_s: 0.2,
        }
    }
}

impl Default for RobotConfig {
    /// The paper's robot: a 0.6 m base, an OS1 on the axle at 0.65 m, RPLIDARs front and
    /// back, the planner at the follower's cruise speed.
    fn default() -> Self {
        let follower = PursuitOptions::default();
        let base = BaseConfig::default();
        RobotConfig {
            controller: ControllerKind::default(),
            teb: base.teb_limits(TebOptions::default()),
            tracker: TrackerOptions::default(),
            base,
            lidar: LidarMount::default(),
            front_laser: LaserMount::front(),
            rear_laser: LaserMount::rear(),
            planner: PlannerOptions { speed_mps: follower.cruise_mps, ..PlannerOptions::default() },
            follower,
            task: TaskOptions::default(),
            localizer: LocalizerOptions::default(),
            elevator: ElevatorOptions::default(),
            drivable: DrivableOptions::default(),
            front_camera: CameraMount::front(),
            rear_camera: CameraMount::rear(),
            dock: DockOptions::default(),
        }
    }
}

impl RobotConfig {
    /// Parses and validates a TOML text (`origin` names it in errors).
    pub fn from_toml(text: &str, origin: &str) -> Result<RobotConfig> {
        RobotConfig::parse(text, origin, None)
    }

    /// [`RobotConfig::from_toml`], with a relative `elevator.segmenter.model` taken from
    /// `dir` (the file's folder).
    fn parse(text: &str, origin: &str, dir: Option<&Path>) -> Result<RobotConfig> {
        let parse = |e: toml::de::Error| Error::Parse { path: origin.to_owned(), message: e.to_string() };
        let mut c: RobotConfig = toml::from_str(text).map_err(parse)?;
        let table: toml::Table = toml::from_str(text).map_err(parse)?;
        if table.get("planner").and_then(|p| p.get("speed_mps")).is_none() {
            c.planner.speed_mps = c.follower.cruise_mps;
        }
        // The band's limits are the base's unless [teb] sets them.
        let teb = table.get("teb");
        let limits = c.base.teb_limits(c.teb.clone());
        let set = |k: &str| teb.and_then(|t| t.get(k)).is_some();
        if !set("v_max_mps") {
            c.teb.v_max_mps = limits.v_max_mps;
        }
        if !set("w_max_rps") {
            c.teb.w_max_rps = limits.w_max_rps;
        }
        if !set("a_max_mps2") {
            c.teb.a_max_mps2 = limits.a_max_mps2;
        }
        if !set("alpha_max_rps2") {
            c.teb.alpha_max_rps2 = limits.alpha_max_rps2;
        }
        if let (SegmenterSource::Model(model), Some(dir)) = (&mut c.elevator.segmenter, dir)
            && model.is_relative()
        {
            *model = dir.join(&*model);
        }
        c.validate()?;
        Ok(c)
    }

    /// Reads, parses and validates a TOML file of at most [`MAX_ROBOT_FILE_BYTES`]. A
    /// relative `elevator.segmenter.model` is taken from the file's folder.
    pub fn load(path: &Path) -> Result<RobotConfig> {
        let text = storey_cloud::read_text(path, MAX_ROBOT_FILE_BYTES)
            .map_err(|source| Error::Io { path: path.display().to_string(), source })?;
        RobotConfig::parse(&text, &path.display().to_string(), path.parent())
    }

    /// Checks every value; the error names the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: f64, expected: &'static str| {
            // 1e308 as written, not its 309 digits.
            let shown = if value != 0.0 && !(1e-4..1e9).contains(&value.abs()) {
                format!("{value:e}")
            } else {
                value.to_string()
            };
            Err(Error::Config { field: field.to_owned(), value: shown, expected })
        };
        let positive = [
            ("base.v_max_mps", self.base.v_max_mps),
            ("base.w_max_rps", self.base.w_max_rps),
            ("base.a_max_mps2", self.base.a_max_mps2),
            ("base.alpha_max_rps2", self.base.alpha_max_rps2),
            ("lidar.rate_hz", self.lidar.rate_hz),
            ("follower.cruise_mps", self.follower.cruise_mps),
            ("follower.lookahead_m", self.follower.lookahead_m),
            ("follower.stop_reach_m", self.follower.stop_reach_m),
            ("task.goal_tolerance_m", self.task.goal_tolerance_m),
            ("task.max_snap_m", self.task.max_snap_m),
            ("task.patience_s_per_m", self.task.patience_s_per_m),
            ("task.init_radius_m", self.task.init_radius_m),
            ("task.odometry_history_s", self.task.odometry_history_s),
            ("planner.speed_mps", self.planner.speed_mps),
            ("elevator.hold_s", self.elevator.hold_s),
            ("elevator.door_mps", self.elevator.door_mps),
            ("elevator.align_rps", self.elevator.align_rps),
            ("elevator.wait_timeout_s", self.elevator.wait_timeout_s),
            ("elevator.aboard_timeout_s", self.elevator.aboard_timeout_s),
            ("elevator.ride_timeout_s", self.elevator.ride_timeout_s),
            ("elevator.exit_timeout_s", self.elevator.exit_timeout_s),
            ("elevator.inside_share", self.elevator.inside_share),
            ("dock.outside_marker.size_m", self.dock.outside_marker.size_m),
            ("dock.inside_marker.size_m", self.dock.inside_marker.size_m),
            ("dock.alpha_m", self.dock.alpha_m),
            ("dock.beta_m", self.dock.beta_m),
            ("dock.approach_mps", self.dock.approach_mps),
            ("dock.turn_rps", self.dock.turn_rps),
            ("dock.exit_m", self.dock.exit_m),
            ("dock.view_bearing_deg", self.dock.view_bearing_deg),
            ("dock.look_s", self.dock.look_s),
            ("dock.tolerance_m", self.dock.tolerance_m),
            ("dock.blocked_timeout_s", self.dock.blocked_timeout_s),
            ("dock.camera_period_s", self.dock.camera_period_s),
            ("front_camera.fx", self.front_camera.fx),
            ("front_camera.fy", self.front_camera.fy),
            ("rear_camera.fx", self.rear_camera.fx),
            ("rear_camera.fy", self.rear_camera.fy),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "a positive, finite number");
            }
        }
        // What a wheeled indoor robot and its sensors can be: a number past these is a typo
        // (1e308 m/s, a LiDAR at 1e-300 Hz), and would overflow the planners' arithmetic.
        let physical = [
            ("base.v_max_mps", self.base.v_max_mps, 0.01, 5.0, "in [0.01, 5] m/s"),
            ("base.w_max_rps", self.base.w_max_rps, 0.01, 10.0, "in [0.01, 10] rad/s"),
            ("base.a_max_mps2", self.base.a_max_mps2, 0.01, 20.0, "in [0.01, 20] m/s²"),
            ("base.alpha_max_rps2", self.base.alpha_max_rps2, 0.01, 50.0, "in [0.01, 50] rad/s²"),
            ("lidar.rate_hz", self.lidar.rate_hz, 0.5, 100.0, "in [0.5, 100] Hz"),
            ("follower.cruise_mps", self.follower.cruise_mps, 0.01, 5.0, "in [0.01, 5] m/s"),
            ("planner.speed_mps", self.planner.speed_mps, 0.01, 5.0, "in [0.01, 5] m/s"),
            ("dock.approach_mps", self.dock.approach_mps, 0.001, 5.0, "in [0.001, 5] m/s"),
            ("elevator.door_mps", self.elevator.door_mps, 0.001, 5.0, "in [0.001, 5] m/s"),
        ];
        for (field, v, lo, hi, expected) in physical {
            if !(lo..=hi).contains(&v) {
                return bad(field, v, expected);
            }
        }
        let durations = [
            ("elevator.wait_timeout_s", self.elevator.wait_timeout_s),
            ("elevator.aboard_timeout_s", self.elevator.aboard_timeout_s),
            ("elevator.ride_timeout_s", self.elevator.ride_timeout_s),
            ("elevator.exit_timeout_s", self.elevator.exit_timeout_s),
            ("elevator.hold_s", self.elevator.hold_s),
            ("dock.blocked_timeout_s", self.dock.blocked_timeout_s),
            ("task.odometry_history_s", self.task.odometry_history_s),
            ("task.patience_s_per_m", self.task.patience_s_per_m),
        ];
        for (field, v) in durations {
            if v > 86_400.0 {
                return bad(field, v, "at most a day (86400 s)");
            }
        }
        let non_negative = [
            ("follower.slow_mps", self.follower.slow_mps),
            ("follower.slow_zone_ahead_m", self.follower.slow_zone_ahead_m),
            ("follower.slow_zone_half_width_m", self.follower.slow_zone_half_width_m),
            ("follower.stop_margin_m", self.follower.stop_margin_m),
            ("follower.turn_in_place_rad", self.follower.turn_in_place_rad),
            ("follower.wait_before_backing_s", self.follower.wait_before_backing_s),
            ("follower.backing_s", self.follower.backing_s),
            ("follower.backing_mps", self.follower.backing_mps),
            ("follower.rear_clear_m", self.follower.rear_clear_m),
            ("task.patience_extra_s", self.task.patience_extra_s),
            ("task.update_min_d_m", self.task.update_min_d_m),
            ("task.update_min_a_deg", self.task.update_min_a_deg),
            ("task.update_max_s", self.task.update_max_s),
            ("task.drive_register_s", self.task.drive_register_s),
            ("elevator.hold_renew_s", self.elevator.hold_renew_s),
            ("elevator.clearance_m", self.elevator.clearance_m),
            ("elevator.let_out_s", self.elevator.let_out_s),
            ("elevator.blocked_s", self.elevator.blocked_s),
            ("elevator.retry_backoff_s", self.elevator.retry_backoff_s),
            ("dock.gamma_s", self.dock.gamma_s),
            ("dock.stop_s", self.dock.stop_s),
            ("dock.entrance_m", self.dock.entrance_m),
            ("dock.back_off_m", self.dock.back_off_m),
        ];
        if let (BoardingAim::Camera, SegmenterSource::Model(path)) = (&self.elevator.aim, &self.elevator.segmenter)
            && !path.is_file()
        {
            return Err(Error::Config {
                field: "elevator.segmenter.model".into(),
                value: path.display().to_string(),
                expected: "an ONNX file (no such file)",
            });
        }
        let heights = [
            ("dock.outside_marker.z_m", self.dock.outside_marker.z_m),
            ("dock.inside_marker.z_m", self.dock.inside_marker.z_m),
        ];
        for (field, v) in non_negative.into_iter().chain(heights.into_iter().filter_map(|(f, z)| z.map(|z| (f, z)))) {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "a finite number, 0 or more");
            }
        }
        let finite = [
            ("lidar.x_m", self.lidar.x_m),
            ("lidar.y_m", self.lidar.y_m),
            ("lidar.z_m", self.lidar.z_m),
            ("lidar.yaw_rad", self.lidar.yaw_rad),
            ("front_laser.x_m", self.front_laser.x_m),
            ("front_laser.y_m", self.front_laser.y_m),
            ("front_laser.yaw_rad", self.front_laser.yaw_rad),
            ("rear_laser.x_m", self.rear_laser.x_m),
            ("rear_laser.y_m", self.rear_laser.y_m),
            ("rear_laser.yaw_rad", self.rear_laser.yaw_rad),
            ("front_camera.x_m", self.front_camera.x_m),
            ("front_camera.y_m", self.front_camera.y_m),
            ("front_camera.z_m", self.front_camera.z_m),
            ("front_camera.yaw_rad", self.front_camera.yaw_rad),
            ("front_camera.cx", self.front_camera.cx),
            ("front_camera.cy", self.front_camera.cy),
            ("rear_camera.x_m", self.rear_camera.x_m),
            ("rear_camera.y_m", self.rear_camera.y_m),
            ("rear_camera.z_m", self.rear_camera.z_m),
            ("rear_camera.yaw_rad", self.rear_camera.yaw_rad),
            ("rear_camera.cx", self.rear_camera.cx),
            ("rear_camera.cy", self.rear_camera.cy),
            ("dock.outside_marker.xy[0]", self.dock.outside_marker.xy[0]),
            ("dock.outside_marker.xy[1]", self.dock.outside_marker.xy[1]),
            ("dock.inside_marker.xy[0]", self.dock.inside_marker.xy[0]),
            ("dock.inside_marker.xy[1]", self.dock.inside_marker.xy[1]),
            ("dock.gate_xy[0]", self.dock.gate_xy[0]),
            ("dock.gate_xy[1]", self.dock.gate_xy[1]),
        ];
        for (field, v) in finite {
            if !v.is_finite() {
                return bad(field, v, "a finite number");
            }
        }
        self.teb.validate().map_err(config_error)?;
        let fp = &self.base.footprint;
        if fp.len() < 3 {
            return bad("base.footprint", fp.len() as f64, "a polygon of 3 or more [x, y] vertices");
        }
        if let Some(p) = fp.iter().find(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return bad("base.footprint", if p[0].is_finite() { p[1] } else { p[0] }, "finite vertices");
        }
        // Signed area: counter-clockwise, not degenerate, and around the axle.
        let area: f64 = (0..fp.len())
            .map(|i| {
                let (a, b) = (fp[i], fp[(i + 1) % fp.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            / 2.0;
        if area <= 1e-4 {
            return bad("base.footprint", area, "a counter-clockwise polygon with an area (m²)");
        }
        if !(self.base.front_m() > 0.0 && self.base.rear_m() > 0.0 && self.base.half_width_m() > 0.0) {
            return bad("base.footprint", self.base.front_m(), "a polygon around the axle centre (the origin)");
        }
        if self.follower.stop_reach_m <= self.base.front_m() {
            return bad("follower.stop_reach_m", self.follower.stop_reach_m, "beyond the footprint's front");
        }
        if self.elevator.hold_s > 10.0 {
            return bad("elevator.hold_s", self.elevator.hold_s, "at most 10 s (the API's hard_time)");
        }
        if self.elevator.hold_renew_s >= self.elevator.hold_s {
            return bad("elevator.hold_renew_s", self.elevator.hold_renew_s, "less than elevator.hold_s");
        }
        if self.elevator.inside_share > 1.0 {
            return bad("elevator.inside_share", self.elevator.inside_share, "a share from 0 to 1");
        }
        if self.elevator.max_calls == 0 || self.elevator.max_calls > 1000 {
            return bad("elevator.max_calls", self.elevator.max_calls as f64, "1 to 1000 calls");
        }
        if self.elevator.settle_scans > 1000 {
            return bad("elevator.settle_scans", self.elevator.settle_scans as f64, "at most 1000 scans");
        }
        if self.dock.view_bearing_deg >= 89.0 {
            return bad("dock.view_bearing_deg", self.dock.view_bearing_deg, "less than 89 degrees");
        }
        if self.dock.max_searches == 0 || self.dock.max_searches > 100 {
            return bad("dock.max_searches", self.dock.max_searches as f64, "1 to 100 searches");
        }
        if self.dock.outside_marker.id == self.dock.inside_marker.id {
            return bad(
                "dock.inside_marker.id",
                self.dock.inside_marker.id as f64,
                "a tag id other than the outside marker's",
            );
        }
        for (field, id) in [
            ("dock.outside_marker.id", self.dock.outside_marker.id),
            ("dock.inside_marker.id", self.dock.inside_marker.id),
        ] {
            if storey_perceive::apriltag::tag_bitmap(id).is_err() {
                return bad(field, id as f64, "a tag36h11 id (0-586)");
            }
        }
        if self.dock.gate_xy[0] >= 0.0 {
            return bad("dock.gate_xy[0]", self.dock.gate_xy[0], "behind the docking point (negative x)");
        }
        if let Err(storey_perceive::Error::Setting { name, value, expected }) = self.drivable.validate() {
            return Err(Error::Config { field: format!("drivable.{name}"), value, expected });
        }
        if let Err(storey_perceive::Error::Setting { name, value, expected }) = self.elevator.fusion.validate() {
            return Err(Error::Config { field: format!("elevator.fusion.{name}"), value, expected });
        }
        if !(self.elevator.mirror_radius_m.is_finite() && self.elevator.mirror_radius_m > 0.0) {
            return bad("elevator.mirror_radius_m", self.elevator.mirror_radius_m, "a positive distance");
        }
        if !(self.elevator.look_back_m.is_finite() && (0.0..=3.0).contains(&self.elevator.look_back_m)) {
            return bad("elevator.look_back_m", self.elevator.look_back_m, "0 to 3 m");
        }
        if self.elevator.look_tries == 0 || self.elevator.look_tries > 100 {
            return bad("elevator.look_tries", self.elevator.look_tries as f64, "1 to 100 images");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_the_defaults() {
        let c = RobotConfig::from_toml("", "empty").expect("defaults");
        assert_eq!(c.base, BaseConfig::default());
        assert_eq!(c.lidar.sweep_s(), 0.1);
        assert_eq!(c.planner.speed_mps, c.follower.cruise_mps);
        RobotConfig::default().validate().expect("the paper's robot");
        assert_eq!(c.rear_laser, LaserMount::rear());
        assert_eq!(c.rear_camera, CameraMount::rear());
    }

    #[test]
    fn a_camera_point_ahead_is_ahead_of_the_base() {
        // 2 m along the front camera's axis, 0.5 m to its right.
        let f = CameraMount::front().to_base([0.5, 0.3, 2.0]);
        assert!((f[0] - 2.36).abs() < 1e-12 && (f[1] + 0.5).abs() < 1e-12, "{f:?}");
        // The same seen by the rear camera is behind the base, to its left.
        let r = CameraMount::rear().to_base([0.5, 0.3, 2.0]);
        assert!((r[0] + 2.36).abs() < 1e-12 && (r[1] - 0.5).abs() < 1e-12, "{r:?}");
    }

    /// Numbers no wheeled indoor robot has are refused with the field (1e308 m/s and a
    /// LiDAR at 1e-300 Hz were accepted); so is a robot file over MAX_ROBOT_FILE_BYTES.
    #[test]
    fn settings_past_what_a_robot_can_be_are_refused_with_the_field() {
        for (text, field) in [
            ("[base]\nv_max_mps = 1e308", "base.v_max_mps"),
            ("[lidar]\nrate_hz = 1e-300", "lidar.rate_hz"),
            ("[base]\nw_max_rps = 100.0", "base.w_max_rps"),
            ("[elevator]\nwait_timeout_s = 1e9", "elevator.wait_timeout_s"),
        ] {
            let e = RobotConfig::from_toml(text, "r.toml").unwrap_err().to_string();
            assert!(e.contains(field) && e.len() < 200, "{text}: {e}");
        }
        assert!(RobotConfig::from_toml("[base]\nv_max_mps = 2.0\n[lidar]\nrate_hz = 20.0", "r.toml").is_ok());
        let dir = std::env::temp_dir().join(format!("storey-robot-cap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("robot.toml");
        std::fs::write(&big, format!("# {}\n", "x".repeat(MAX_ROBOT_FILE_BYTES as usize))).unwrap();
        let e = RobotConfig::load(&big).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(e.contains("robot.toml") && e.contains("bytes"), "{e}");
    }

    #[test]
    fn a_file_changes_only_what_it_names() {
        let c = RobotConfig::from_toml(
            "[lidar]\nx_m = 0.3\n[localizer]\nwindow_radius_m = 20.0\nmethod = \"gicp\"\n[follower]\ncruise_mps = 0.8\n",
            "t.toml",
        )
        .expect("parses");
        assert_eq!(c.lidar.x_m, 0.3);
        assert_eq!(c.lidar.z_m, 0.65);
        assert_eq!(c.localizer.window_radius_m, 20.0);
        assert_eq!(c.localizer.method, storey_localize::MapMethod::Gicp);
        assert_eq!(c.localizer.scan_voxel_m, LocalizerOptions::default().scan_voxel_m);
        assert_eq!(c.planner.speed_mps, 0.8);
    }

    #[test]
    fn the_segmenter_is_storeys_network_a_users_file_or_external() {
        let e = |t: &str| RobotConfig::from_toml(&format!("[elevator]\n{t}\n"), "r.toml").map(|c| c.elevator.segmenter);
        assert_eq!(e("").expect("default"), SegmenterSource::Builtin);
        assert_eq!(e("segmenter = \"external\"").expect("external"), SegmenterSource::External);
        let dir = tempfile::tempdir().expect("dir");
        let file = dir.path().join("seg.onnx");
        std::fs::write(&file, b"").expect("write");
        let given = format!("aim = \"camera\"\nsegmenter = {{ model = {:?} }}", file.display().to_string());
        assert_eq!(e(&given).expect("a file"), SegmenterSource::Model(file.clone()));
        let err = e("segmenter = \"tract\"").expect_err("unknown").to_string();
        assert!(err.starts_with("r.toml: ") && err.contains("segmenter"), "{err}");
        // In a file, a relative model is beside it.
        let robot = dir.path().join("robot.toml");
        std::fs::write(&robot, "[elevator]\naim = \"camera\"\nsegmenter = { model = \"seg.onnx\" }\n").expect("write");
        assert_eq!(RobotConfig::load(&robot).expect("beside").elevator.segmenter, SegmenterSource::Model(file));
        // A missing file is named when the camera is to use it, before the robot starts.
        let err =
            e("aim = \"camera\"\nsegmenter = { model = \"/nowhere/seg.onnx\" }").expect_err("missing").to_string();
        assert!(err.contains("elevator.segmenter.model = /nowhere/seg.onnx"), "{err}");
    }

    #[test]
    fn a_file_loads_and_a_missing_one_is_named() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("robot.toml");
        std::fs::write(&path, "[task]\ngoal_tolerance_m = 0.1\n").expect("write");
        assert_eq!(RobotConfig::load(&path).expect("loads").task.goal_tolerance_m, 0.1);
        let missing = dir.path().join("nope.toml");
        let e = RobotConfig::load(&missing).unwrap_err().to_string();
        assert!(e.contains("nope.toml"), "{e}");
        std::fs::write(&path, "[task]\ngoal_tolerance_m = 0.0\n").expect("write");
        assert!(RobotConfig::load(&path).unwrap_err().to_string().contains("task.goal_tolerance_m"));
    }

    #[test]
    fn bad_values_name_their_field() {
        let err = |t: &str| RobotConfig::from_toml(t, "robot.toml").unwrap_err().to_string();
        assert!(err("[base]\nv_max_mps = -1.0\n").contains("base.v_max_mps"), "{}", err("[base]\nv_max_mps = -1.0\n"));
        assert!(err("[lidar]\nrate_hz = 0.0\n").contains("lidar.rate_hz"));
        assert!(err("[base]\nfootprint = [[0.3, 0.3], [-0.3, 0.3]]\n").contains("base.footprint"));
        // Clockwise.
        assert!(err("[base]\nfootprint = [[0.3, 0.3], [0.3, -0.3], [-0.3, -0.3], [-0.3, 0.3]]\n").contains("counter"));
        assert!(err("[follower]\nstop_reach_m = 0.2\n").contains("follower.stop_reach_m"));
        // Unknown fields and wrong types come from toml with the key and line.
        let e = err("[base]\nvmax = 1.0\n");
        assert!(e.contains("robot.toml") && e.contains("vmax"), "{e}");
        let e = err("[lidar]\nx_m = \"ahead\"\n");
        assert!(e.contains("robot.toml") && e.contains("line 2"), "{e}");
        assert!(err("[localizer]\nscan_voxel = 1\n").contains("scan_voxel"));
        // A laser's table gives every field.
        assert!(err("[rear_laser]\nx_m = -0.3\n").contains("y_m"));
        // Docking and the cameras.
        assert!(err("[dock]\nalpha_m = 0.0\n").contains("dock.alpha_m"));
        assert!(err("[dock]\ngamma_s = -1.0\n").contains("dock.gamma_s"));
        let e = err("[dock]\noutside_marker = { id = 0, size_m = 0.16, xy = [0.0, 0.0], z_m = -0.6 }\n");
        assert!(e.contains("dock.outside_marker.z_m"), "{e}");
        // A marker given without its height is searched for in the whole image.
        let ok = RobotConfig::from_toml("[dock]\ninside_marker = { id = 1, size_m = 0.16, xy = [1.0, 0.0] }\n", "r");
        assert_eq!(ok.expect("loads").dock.inside_marker.z_m, None);
        assert!(err("[dock]\nview_bearing_deg = 90.0\n").contains("dock.view_bearing_deg"));
        assert!(err("[dock]\nmax_searches = 0\n").contains("dock.max_searches"));
        assert!(err("[dock]\ngate_xy = [1.0, 0.0]\n").contains("dock.gate_xy[0]"));
        assert!(
            err("[dock.inside_marker]\nid = 0\nsize_m = 0.16\nxy = [1.38, 0.0]\n").contains("dock.inside_marker.id")
        );
        assert!(err("[dock.outside_marker]\nid = 600\nsize_m = 0.16\nxy = [-5.6, -1.6]\n").contains("0-586"));
        assert!(err("[front_camera]\nx_m = 0.3\n").contains("y_m"));
        let e = err(
            "[rear_camera]\nx_m = -0.3\ny_m = 0.0\nz_m = 0.8\nyaw_rad = 3.1\nfx = 0.0\nfy = 320.0\ncx = 320.0\ncy = 240.0\n",
        );
        assert!(e.contains("rear_camera.fx"), "{e}");
    }
}
