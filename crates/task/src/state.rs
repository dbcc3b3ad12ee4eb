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
    /// At an elevator's hall, stopped: `request` went out and the robot waits for the
    /// event that the car carried it to the target floor.
    WaitingForElevator {
        /// The request sent.
        request: ElevatorRequest,
        /// The goal the ride is part of.
        goal: String,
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
    /// The elevator refused or failed the ride.
    Elevator(String),
}

/// A state's name, for logs and transitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateKind {
    /// [`TaskState::Idle`].
    Idle,
    /// [`TaskState::Driving`].
    Driving,
    /// [`TaskState::WaitingForElevator`].
    WaitingForElevator,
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
            TaskState::WaitingForElevator { .. } => StateKind::WaitingForElevator,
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
    /// The localizer declared itself lost.
    LocalizationLost,
    /// A goal was given.
    GoalSet,
    /// The goal was cancelled.
    Cancelled,
    /// A floor leg ended at an elevator's hall.
    ElevatorReached,
    /// The elevator carried the robot to the next floor and it has settled there.
    Carried,
    /// The elevator failed the request.
    ElevatorFailed,
    /// Within tolerance of the goal.
    GoalReached,
    /// No route.
    NoRoute,
    /// Out of patience on a leg.
    Stuck,
}
