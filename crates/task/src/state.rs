//! The robot's task state and the reasons it changes. Every transition is logged (a
//! `tracing` line and a [`crate::RobotEvent::Transition`] in the step's output).

use crate::output::ElevatorRequest;

/// What the robot is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskState {
    /// Localized, with no goal.
    Idle,
    /// Following a route to `goal`, on leg `leg` of `legs` (its floor legs and rides).
    Driving {
        /// The goal as given (room number, node name).
        goal: String,
        /// The current leg (0-based) ...
        leg: usize,
        /// ... of this many.
        legs: usize,
    },
    /// Riding an elevator (seed paper Fig. 9): `phase` of the ride `ride`.
    Elevator {
        /// Where in the ride.
        phase: RidePhase,
        /// The ride.
        ride: ElevatorRequest,
        /// The goal the ride is part of.
        goal: String,
    },
    /// Docking at the station by its markers (seed paper Table 1): `phase`. After the
    /// departure, driving on to `goal` if one was given.
    Docking {
        /// Where in the docking.
        phase: DockPhase,
        /// The goal to drive to once out of the station.
        goal: Option<String>,
    },
    /// At a tour stop's door with `parcel` (seed paper IV.D.3): waiting for the control
    /// center's answer, or for the recipient to take it.
    Delivering {
        /// The parcel.
        parcel: String,
        /// Where in the handover.
        phase: DeliveryPhase,
    },
    /// Within the goal tolerance of `goal`, stopped.
    Arrived {
        /// The goal reached.
        goal: String,
    },
    /// Cannot go on towards `goal`: stopped until given a goal again.
    Blocked {
        /// The goal.
        goal: String,
        /// Why.
        reason: BlockReason,
    },
    /// The localizer does not know where the robot is (not yet initialised, or lost):
    /// stopped until it does.
    Lost,
}

/// The handover of a parcel at its door.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum DeliveryPhase {
    /// The arrival is reported: waiting for the center (recipient at the door, or absent).
    AtDoor,
    /// The recipient is at the door: the box is open until the parcel is taken.
    BoxOpen,
}

/// Why a robot is [`TaskState::Blocked`].
#[derive(Clone, Debug, PartialEq)]
pub enum BlockReason {
    /// No route from the robot's pose to the goal.
    NoRoute(storey_plan::PlanError),
    /// The leg took longer than its patience: `left_m` of a `path_m` path were left.
    Stuck {
        /// Distance left to the leg's end (m).
        left_m: f64,
        /// The leg's length (m).
        path_m: f64,
    },
    /// The elevator ride failed.
    Elevator(ElevatorFailure),
    /// Docking failed.
    Dock(DockFailure),
}

/// The states of docking, Table 1 of the seed paper (its numbers 1-7), and the search
/// before state 1 and the way back to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum DockPhase {
    /// Algorithm 2's line 2: on the station's axis where the outside marker should be in
    /// view, looking for it (backing off a little more each time).
    Searching,
    /// State 1: the outside marker seen within α: to the entrance, facing the gate (α_f),
    /// then in through the gate until the inside marker is seen.
    ApproachFar,
    /// State 2: the inside marker seen farther than β: to the docking point, steering by
    /// it (α_s).
    ApproachNear,
    /// State 3: at the docking point: standing `dock.stop_s`.
    Stopping,
    /// State 4: turning 180° for loading; the rear camera looks for the inside marker.
    Turning,
    /// State 5: the rear camera has seen the inside marker for γ: the cover open, waiting
    /// for the parcels (docked).
    Loading,
    /// State 6: loaded (or sent off): out through the gate until the rear camera has seen
    /// the outside marker for γ.
    Departing,
    /// State 7: out of the station: the localizer registers again (or re-initialises)
    /// before driving.
    ToDriving,
    /// A marker lost during the approach: stopped, backing out to the entrance, looking.
    BackingOff,
}

/// Why docking failed (the robot stands where it is).
#[derive(Clone, Debug, PartialEq)]
pub enum DockFailure {
    /// The map has no dock node, or the route's dock has no neighbour to give its axis.
    NoStation,
    /// The outside marker was not found in `dock.max_searches` searches.
    MarkerNotFound {
        /// Searches made.
        searches: usize,
    },
    /// Something stood in the way (a person in the entrance) for `dock.blocked_timeout_s`.
    Blocked {
        /// Seconds waited.
        waited_s: f64,
    },
    /// Out of the station, the localizer did not register with confidence, not even
    /// after a re-initialisation there.
    NotLocalized,
}

/// The phases of an elevator ride, in order (Fig. 9), and the one way back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum RidePhase {
    /// At the hall: reading the bank's configuration, calling (a destination call from
    /// this floor's area to the target's), or waiting to call again.
    Calling,
    /// The call is accepted: waiting for the allocated car (at its hall, facing it).
    Waiting,
    /// The car stands open here and its doors are held: driving in to the boarding goal
    /// (the drivable region's point nearest the car's centre).
    Boarding,
    /// Inside, the hold released: waiting for the boarded test (`r_max < γ`: aboard with
    /// the door closed).
    Aboard,
    /// Carried: no map registration in the car (mirror walls); the pose is odometry's.
    Riding,
    /// At the target floor with the doors held: backing out to the car's hall there.
    Exiting,
    /// At the hall of the new floor, standing: the localizer converges (else the robot
    /// re-initialises) before driving on.
    Settling,
    /// Boarding failed (the way in blocked, the door closing): back to the hall, then
    /// call again.
    Backing,
}

/// Why an elevator ride failed (the robot stands where it is, at a hall or inside).
#[derive(Clone, Debug, PartialEq)]
pub enum ElevatorFailure {
    /// The bank's configuration has no group for the route's bank, or no floor or car of
    /// the map's names.
    NotInBank(String),
    /// The bank refused the call (status and its reason).
    Refused {
        /// HTTP-style status.
        status: u16,
        /// The bank's message.
        message: String,
    },
    /// No car came within `elevator.wait_timeout_s`.
    NoCar {
        /// Seconds waited.
        waited_s: f64,
    },
    /// Called this many times (cars full, the way blocked, calls cancelled) without a ride.
    TooManyCalls(usize),
    /// The call was cancelled while the robot was inside the car.
    CancelledAboard(String),
    /// Aboard with the door closed for `elevator.ride_timeout_s` without arriving.
    RideTimeout {
        /// Seconds since the door closed.
        riding_s: f64,
    },
    /// A move out of the car (the exit, or backing out) was blocked for
    /// `elevator.exit_timeout_s`; the robot let the doors go and stands in the car.
    ExitBlocked {
        /// Seconds since the move began.
        waited_s: f64,
    },
    /// The elevator client gave up (credentials, connection).
    Link(String),
    /// Out of the car, the localizer did not register with confidence, not even after a
    /// re-initialisation around the hall.
    NotLocalized,
}

/// A state's name, for logs and transitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateKind {
    /// [`TaskState::Idle`].
    Idle,
    /// [`TaskState::Driving`].
    Driving,
    /// [`TaskState::Elevator`] in this phase.
    Elevator(RidePhase),
    /// [`TaskState::Docking`] in this phase.
    Docking(DockPhase),
    /// [`TaskState::Delivering`].
    Delivering(DeliveryPhase),
    /// [`TaskState::Arrived`].
    Arrived,
    /// [`TaskState::Blocked`].
    Blocked,
    /// [`TaskState::Lost`].
    Lost,
}

impl TaskState {
    /// The state's name.
    pub fn kind(&self) -> StateKind {
        match self {
            TaskState::Idle => StateKind::Idle,
            TaskState::Driving { .. } => StateKind::Driving,
            TaskState::Elevator { phase, .. } => StateKind::Elevator(*phase),
            TaskState::Docking { phase, .. } => StateKind::Docking(*phase),
            TaskState::Delivering { phase, .. } => StateKind::Delivering(*phase),
            TaskState::Arrived { .. } => StateKind::Arrived,
            TaskState::Blocked { .. } => StateKind::Blocked,
            TaskState::Lost => StateKind::Lost,
        }
    }
}

/// Why the state changed.
#[derive(Clone, Debug, PartialEq)]
pub enum Reason {
    /// The localizer found the robot (initialised or re-initialised).
    Localized,
    /// At a tour stop's door: the arrival reported.
    AtDoor,
    /// The center says the recipient is at the door.
    RecipientHere,
    /// The recipient took the parcel.
    ParcelTaken,
    /// The center says the recipient is absent: the parcel stays aboard.
    RecipientAbsent,
    /// The localizer declared itself lost.
    LocalizationLost,
    /// A goal was given.
    GoalSet,
    /// The goal was cancelled.
    Cancelled,
    /// A floor leg ended at an elevator's hall.
    ElevatorReached,
    /// The bank accepted the call.
    CallAccepted,
    /// The allocated car stands open at this floor.
    CarOpen,
    /// The base reached the boarding goal inside the car.
    Inside,
    /// The boarded test passed: aboard with the door closed.
    DoorsClosed,
    /// The call is served: the car stands open at the target floor.
    TargetReached,
    /// Out of the car at the new floor's hall.
    Exited,
    /// The elevator carried the robot to the next floor and it has settled there.
    Carried,
    /// No way into the car (full, a person in the way) within `elevator.blocked_s`.
    WayBlocked,
    /// The car's door started closing before the robot was inside.
    DoorClosing,
    /// The call was cancelled or refused by the bank: called again after a backoff.
    CallCancelled,
    /// Back at the hall after a failed boarding.
    BackedOut,
    /// Inside the car, its door did not close within `elevator.aboard_timeout_s`.
    DoorHeldOpen,
    /// A phase that needs the allocated car had none: called again.
    CarLost,
    /// Every car of the route's bank is out of service (`lift_mode` -1): the robot drives
    /// on through another bank, closed to its planner for the rest of this goal.
    BankOutOfService,
    /// The localizer did not register with confidence after the exit: re-initialising.
    NotConfident,
    /// The elevator ride failed.
    ElevatorFailed,
    /// A floor leg ended at the station's front: docking by markers begins.
    StationReached,
    /// The outside marker seen within α (state 1).
    OutsideMarkerSeen,
    /// The inside marker seen by the front camera (state 2).
    InsideMarkerSeen,
    /// At the docking point: the inside marker within β (state 3).
    DockPointReached,
    /// Stood `dock.stop_s` at the docking point (state 4).
    Stood,
    /// The rear camera has seen the inside marker for γ (state 5).
    InsideMarkerBehind,
    /// The parcels are loaded, or a goal was given while docked (state 6).
    Loaded,
    /// The rear camera has seen the outside marker for γ (state 7).
    OutsideMarkerBehind,
    /// The marker the approach steers by was not seen for `dock.look_s`.
    MarkerLost,
    /// Backing off from a lost marker ended: searching again.
    SearchAgain,
    /// Docking failed.
    DockFailed,
    /// Out of the station with the localizer registering: driving.
    Undocked,
    /// Within tolerance of the goal.
    GoalReached,
    /// No route.
    NoRoute,
    /// Out of patience on a leg.
    Stuck,
}
