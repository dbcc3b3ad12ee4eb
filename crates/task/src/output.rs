//! What one step returns: the velocity command, requests to the outside world, the task
//! state and diagnostics.

use crate::pose::Pose2;
use crate::state::{Reason, StateKind, TaskState};
use storey_localize::{Confidence, StageTimes};
use storey_map::FloorId;

/// A velocity command for a differential-drive base.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Velocity {
    /// Linear (m/s, forward positive).
    pub v_mps: f64,
    /// Angular (rad/s, counter-clockwise positive).
    pub w_rps: f64,
}

/// A ride the route asks for: from the hall of `from` to `to` by bank `bank`.
#[derive(Clone, Debug, PartialEq)]
pub struct ElevatorRequest {
    /// The ride's number (1, 2, … per robot).
    pub id: u64,
    /// The bank (the route's choice).
    pub bank: String,
    /// The boarding floor.
    pub from: FloorId,
    /// The destination floor.
    pub to: FloorId,
    /// The elevator node boarded at (graph node index).
    pub entry: usize,
    /// The elevator node left at.
    pub exit: usize,
}

/// What the robot asks of its docking station.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StationRequest {
    /// Docked with the box's cover open: load the parcels waiting for the robot.
    Load,
}

/// What the robot asks of its parcel box.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BoxRequest {
    /// Open the cover for the recipient of `parcel` ([`crate::BoxEvent::Taken`] answers).
    Open {
        /// The parcel.
        parcel: String,
    },
}

/// A request to the outside world (sent once, when first made).
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// A message to the docking station.
    Station(StationRequest),
    /// A request to the parcel box.
    ParcelBox(BoxRequest),
    /// A message to the elevator API: `id` numbers it (unique per robot; replies name
    /// it), `group` is the elevator group (`groupId`) it goes to. The transport (the
    /// elevator client, or a harness) frames it with [`storey_elevator::message::encode`].
    Elevator {
        /// Request id.
        id: u64,
        /// Group id.
        group: String,
        /// The request.
        request: storey_elevator::Request,
    },
}

/// The robot's base pose on a floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorPose {
    /// The floor.
    pub floor: FloorId,
    /// `[x, y, yaw]` of the base in the floor's map frame `M_k` (m, rad).
    pub pose: Pose2,
    /// The time it holds for (s).
    pub stamp: f64,
}

/// The outcome of localizing one sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Localization {
    /// The base's pose at the sweep's start, as registered.
    pub at_sweep: FloorPose,
    /// The scan-to-map registration was accepted.
    pub accepted: bool,
    /// How far to trust it.
    pub confidence: Confidence,
    /// The localizer is lost.
    pub lost: bool,
    /// Share of scan points near the map.
    pub overlap: f64,
    /// The localizer's events.
    pub events: Vec<storey_localize::Event>,
    /// Its stage times (ms; diagnostics only, nothing decides on them).
    pub times: StageTimes,
}

/// Something that happened in a step.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotEvent {
    /// The task state changed.
    Transition {
        /// From ...
        from: StateKind,
        /// ... to ...
        to: StateKind,
        /// ... because.
        reason: Reason,
    },
    /// An initialisation from the given guess found no pose that fits the sweep (tried
    /// again on the next).
    InitialisationFailed,
    /// The controller stopped the base: something is in its stopping box.
    ObstacleAhead,
    /// An event from outside that did not fit: an answer to a request never made.
    Unexpected(crate::InEvent),
    /// `step` was called with a time that is not finite: the frame was not used and the
    /// base told to stand.
    NonFiniteTime,
    /// The elevator detection at a hall ([`crate::BoardingAim::Camera`]): where the front
    /// camera's labels and the LiDAR put the door (`P_elev`), the robot's reflection
    /// (`P_reflected_robot`) and the two together (the whole door), map frame, and
    /// whether the mirror rule accepted them.
    ElevatorSeen {
        /// `P_elev`.
        p_elev: Option<[f64; 2]>,
        /// `P_reflected_robot`.
        p_reflected_robot: Option<[f64; 2]>,
        /// The door's and the reflection's returns as one surface.
        door: Option<[f64; 2]>,
        /// The mirror rule held.
        accepted: bool,
    },
}

/// A station marker seen in a camera image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerSighting {
    /// The camera.
    pub camera: crate::CameraId,
    /// The tag's id.
    pub id: u32,
    /// Its centre in the base frame's plane at the image's time (m).
    pub base_xy: [f64; 2],
    /// Its horizontal distance from the base centre (m).
    pub distance_m: f64,
    /// The image's time (s).
    pub stamp: f64,
}

/// Diagnostics of one step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// The station's markers seen in this step's images.
    pub markers: Vec<MarkerSighting>,
    /// The base's pose now (the estimate propagated to the step's time), once localized.
    pub pose: Option<FloorPose>,
    /// The localization of this step's sweep, if one came.
    pub localization: Option<Localization>,
    /// What happened.
    pub events: Vec<RobotEvent>,
}

/// The result of one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    /// The command for the base until the next step.
    pub command: Velocity,
    /// Requests made in this step.
    pub requests: Vec<Request>,
    /// The cameras whose images the next frame should bring (empty: none needed).
    pub cameras: Vec<crate::CameraId>,
    /// Whether the next frame should bring a LiDAR sweep (`false`: the robot would not
    /// register it, see `task.drive_register_s`; a sweep sent anyway is dead-reckoned over).
    pub lidar: bool,
    /// Frames for the control center's link (JSON, in order; see
    /// [`crate::Robot::connect_center`]).
    pub center: Vec<String>,
    /// The state after this step.
    pub state: TaskState,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
}
