//! The elevator task (seed paper IV.D.2, Fig. 9) as phases of [`TaskState::Elevator`]:
//! call → wait for the allocated car → board (doors held, the drivable region's point
//! nearest the car's centre as the goal) → the boarded test (`r_max < γ`) → ride on
//! odometry (no registration in a mirror-walled car) → the call served at the target
//! floor → back out with the doors held → settle (or re-initialise) → drive on.
//!
//! The robot speaks only the elevator API's messages ([`storey_elevator::Request`] out,
//! [`storey_elevator::Event`] in); the bank's ids come from its `config` and `actions`
//! replies ([`Directory`]). Recovery: a car that is full or a way in that stays blocked
//! for `elevator.blocked_s` is let go (the call deleted, the robot back at the hall) and
//! called again; so is a door that starts closing before the robot is in; a cancelled or
//! refused call is made again after `elevator.retry_backoff_s`; aboard with the door open
//! for `elevator.aboard_timeout_s` (a person holding it), the robot backs out and calls
//! again (backing out, it holds the doors itself until it is at the hall); past
//! `elevator.max_calls` calls, `elevator.wait_timeout_s` without a car or
//! `elevator.ride_timeout_s` aboard with the door closed and no arrival, the ride fails
//! with a typed [`ElevatorFailure`]. When every car of the bank reports itself out of
//! service before the robot boards, the robot asks its planner for a route with that bank
//! closed: with one, it drives on through another bank (the bank stays closed until the
//! next goal); with none, it waits here as above.

use super::Robot;
use super::motion::{Drive, Move, Settle, Settled, straight, turn_to};
use crate::config::BoardingAim;
use crate::controller::{LocalContext, Stop};
use crate::output::{ElevatorRequest, Request, Velocity};
use crate::pose::{Pose2, flatten, planar, wrap};
use crate::state::{BlockReason, ElevatorFailure, Reason, RidePhase, TaskState};
use serde_json::Value;
use std::collections::BTreeSet;
use storey_elevator::{CUT_SHORT_S, Directory, Event, LiftEvent, Request as Api, SUBSCRIPTION_S};
use storey_map::FloorId;

/// Subscriptions a ride needs (the bank's events for every car and call).
const TOPICS: [&str; 4] = ["call_state/+/+", "lift_+/doors", "lift_+/position", "lift_+/status"];
/// A subscription is renewed this long before its 300 s run out (s).
const RESUBSCRIBE_S: f64 = 240.0;
/// A `config`/`actions` request unanswered this long is sent again (s).
const RESEND_S: f64 = 10.0;
/// The group the bank's directory is read from before it is known.
const FIRST_GROUP: &str = "1";
/// A move into or out of a car by the local controller ends this close to its goal (m),
/// or the phase's tolerance when that is larger: the band's goal tolerance in the Fig. 15
/// scenes.
const DOOR_MOVE_TOLERANCE_M: f64 = 0.1;

/// What the robot knows of the bank: its directory once read, and the requests for it.
#[derive(Default)]
pub(super) struct Book {
    directory: Option<Directory>,
    config: Option<Value>,
    actions: Option<Value>,
    /// Ids of the `config` and `actions` requests in flight, and when they went.
    asked: Option<(u64, u64, f64)>,
    /// The group whose topics are subscribed, and when.
    subscribed: Option<(String, f64)>,
}

/// The car a call was given: its names and the graph positions the ride drives between.
#[derive(Clone, Debug)]
struct Car {
    lift_id: u64,
    deck: u64,
    /// Hall node at the boarding floor, the car's centre there, hall node at the target.
    hall: [f64; 2],
    centre: [f64; 2],
    exit_hall: [f64; 2],
}

/// One ride in progress.
pub(super) struct Ride {
    request: ElevatorRequest,
    goal: String,
    phase: RidePhase,
    started: f64,
    calls: usize,
    /// The call request in flight, and the call's session once accepted.
    call_id: Option<u64>,
    session: Option<u64>,
    car: Option<Car>,
    /// The car stands open at the boarding floor (`being_served`).
    open: bool,
    /// Its door started closing at the boarding floor.
    closing: bool,
    hold_until: f64,
    /// When the current phase began (s).
    since: f64,
    retry_at: f64,
    blocked_since: Option<f64>,
    target: Option<[f64; 2]>,
    /// Settling in at the new floor.
    settle: Settle,
    /// Lift ids of the bank that report themselves out of service (`lift/status`).
    down: BTreeSet<u64>,
    /// The whole bank was down and the planner had no way round it: waiting here.
    no_way_round: bool,
    /// Where it waits for the allocated car (its hall node, or the look point before
    /// it), facing the car.
    at_door: bool,
    /// Front images asked for to look at the door, and whether the look is over.
    look_tries: usize,
    looked: bool,
    /// What the boarding goal is nearest to (map frame): the look's [`camera_aim`], or
    /// `None` for the map's car centre.
    aim: Option<[f64; 2]>,
    /// The goal and direction the local controller's path was last set to in a move
    /// into or out of the car ([`Robot::door_move`]).
    local: Option<([f64; 2], bool)>,
}

impl Robot {
    /// Whether sweeps are registered to the map now: not from boarding until out of the
    /// car again (the car is not in the map and its walls mirror).
    pub(super) fn registering(&self) -> bool {
        !self.docking_blind()
            && !self.ride.as_ref().is_some_and(|r| {
                matches!(
                    r.phase,
                    RidePhase::Boarding
                        | RidePhase::Aboard
                        | RidePhase::Riding
                        | RidePhase::Exiting
                        | RidePhase::Backing
                )
            })
    }

    /// Called by a sweep while settling after a ride: counts it down and the accepted
    /// registrations in a row.
    pub(super) fn settle_sweep(&mut self, accepted: bool) {
        self.dock_settle_sweep(accepted);
        if let Some(r) = self.ride.as_mut().filter(|r| r.phase == RidePhase::Settling) {
            r.settle.sweep(accepted);
        }
    }

    /// Starts the ride of `request` (the floor leg ended at its hall).
    pub(super) fn begin_ride(&mut self, request: ElevatorRequest, goal: String, now: f64) {
        self.prefetch_floor(request.from, request.to);
        let settle = Settle::new(self.config.elevator.settle_scans);
        self.ride = Some(Ride {
            request: request.clone(),
            goal: goal.clone(),
            phase: RidePhase::Calling,
            started: now,
            calls: 0,
            call_id: None,
            session: None,
            car: None,
            open: false,
            closing: false,
            hold_until: f64::NEG_INFINITY,
            since: now,
            retry_at: now,
            blocked_since: None,
            target: None,
            settle,
            down: BTreeSet::new(),
            no_way_round: false,
            at_door: false,
            look_tries: 0,
            looked: false,
            aim: None,
            local: None,
        });
        let state = TaskState::Elevator { phase: RidePhase::Calling, ride: request, goal };
        self.transition(state, Reason::ElevatorReached);
    }

    fn phase(&mut self, phase: RidePhase, reason: Reason, now: f64) {
        let Some(r) = self.ride.as_mut() else { return };
        r.phase = phase;
        r.since = now;
        let state = TaskState::Elevator { phase, ride: r.request.clone(), goal: r.goal.clone() };
        self.transition(state, reason);
    }

    fn api(&mut self, requests: &mut Vec<Request>, group: &str, request: Api) -> u64 {
        let id = self.next_api;
        self.next_api += 1;
        requests.push(Request::Elevator { id, group: group.to_owned(), request });
        id
    }

    fn group_id(&self) -> Option<String> {
        let r = self.ride.as_ref()?;
        Some(self.book.directory.as_ref()?.group(&r.request.bank)?.id.clone())
    }

    fn floor_name(&self, floor: FloorId) -> String {
        self.graph.floors.get(floor.0 as usize).map(|f| f.name.clone()).unwrap_or_default()
    }

    fn fail(&mut self, failure: ElevatorFailure) {
        let Some(r) = self.ride.take() else { return };
        tracing::warn!(?failure, "elevator ride failed");
        self.active = None;
        let state = TaskState::Blocked { goal: r.goal, reason: BlockReason::Elevator(failure) };
        self.transition(state, Reason::ElevatorFailed);
    }

    /// Gives up the current call (deleted at the bank, its hold released) and calls again
    /// after the backoff, from the hall (backing out first when not there).
    fn let_go(&mut self, now: f64, reason: Reason, requests: &mut Vec<Request>) {
        let backoff = self.config.elevator.retry_backoff_s;
        let Some(phase) = self.ride.as_ref().map(|r| r.phase) else { return };
        // Backing out of the doorway or the car, the doors stay held (renewed while
        // backing, released at the hall); waiting at the hall, they are let go now.
        self.drop_call(requests, phase == RidePhase::Waiting);
        let Some(r) = self.ride.as_mut() else { return };
        tracing::debug!(now, since = ?r.blocked_since, ?reason, "letting the car go");
        r.open = false;
        r.closing = false;
        r.target = None;
        r.blocked_since = None;
        r.retry_at = now + backoff;
        let back = if matches!(phase, RidePhase::Boarding | RidePhase::Aboard) {
            // Held again at once: the doors may be closing (a hold that someone ended).
            if let Some(r) = self.ride.as_mut() {
                r.hold_until = f64::NEG_INFINITY;
            }
            RidePhase::Backing
        } else {
            RidePhase::Calling
        };
        self.phase(back, reason, now);
    }

    /// Deletes the call at the bank (once accepted) and, with `release`, ends the hold on
    /// the allocated car's doors.
    fn drop_call(&mut self, requests: &mut Vec<Request>, release: bool) {
        let group = self.group_id().unwrap_or_else(|| FIRST_GROUP.to_owned());
        let Some(r) = self.ride.as_mut() else { return };
        let (session, car) = (r.session.take(), r.car.clone());
        r.call_id = None;
        if let Some(session_id) = session {
            self.api(requests, &group, Api::Delete { session_id });
        }
        if let Some(c) = car.filter(|_| release) {
            self.release(requests, &c);
        }
    }

    fn hold(&mut self, requests: &mut Vec<Request>, now: f64, area: u64) {
        let (Some(group), Some(deck)) =
            (self.group_id(), self.ride.as_ref().and_then(|r| r.car.as_ref().map(|c| c.deck)))
        else {
            return;
        };
        let hard_s = self.config.elevator.hold_s;
        self.api(requests, &group, Api::HoldOpen { lift_deck: deck, served_area: area, hard_s, soft_s: 0.0 });
        if let Some(r) = self.ride.as_mut() {
            r.hold_until = now + hard_s;
        }
    }

    fn renew_hold(&mut self, requests: &mut Vec<Request>, now: f64, area: u64) {
        if self.ride.as_ref().is_some_and(|r| r.hold_until - now < self.config.elevator.hold_renew_s) {
            self.hold(requests, now, area);
        }
    }

    /// Ends the robot's hold of the car's doors at the boarding floor.
    fn release(&mut self, requests: &mut Vec<Request>, car: &Car) {
        let Some(area) = self.ride.as_ref().and_then(|r| self.area(r.request.from)) else { return };
        self.release_at(requests, car, area);
    }

    /// Ends the robot's hold of the car's doors at `area` (a hold of 0 s).
    fn release_at(&mut self, requests: &mut Vec<Request>, car: &Car, area: u64) {
        let Some(group) = self.group_id() else { return };
        let hold = Api::HoldOpen { lift_deck: car.deck, served_area: area, hard_s: 0.0, soft_s: 0.0 };
        self.api(requests, &group, hold);
        if let Some(r) = self.ride.as_mut() {
            r.hold_until = f64::NEG_INFINITY;
        }
    }

    fn area(&self, floor: FloorId) -> Option<u64> {
        self.book.directory.as_ref()?.area(&self.floor_name(floor))
    }

    /// The graph positions of car `car`'s stop on `floor` and of its hall (the map's data:
    /// the elevator node of that car, and its nearest neighbour on the floor).
    fn car_nodes(&self, car: &str, floor: FloorId) -> Result<([f64; 2], [f64; 2]), String> {
        let name = self.floor_name(floor);
        let stop = self
            .graph
            .car_stop(car, floor)
            .ok_or_else(|| format!("the map has no stop of car {car} on floor {name}"))?;
        let hall = self
            .graph
            .hall_of(stop)
            .ok_or_else(|| format!("car {car}'s stop on floor {name} has no hall (no neighbour on the floor)"))?;
        Ok((self.graph.nodes[stop].position, self.graph.nodes[hall].position))
    }

    /// An elevator API event.
    pub(super) fn on_elevator(&mut self, e: &Event, now: f64) {
        if let Event::Reply { request_id, .. } | Event::Refused { request_id, .. } | Event::Timeout { request_id } = e
            && *request_id >= self.next_api
        {
            // An answer to a request this robot never made.
            self.events.push(crate::output::RobotEvent::Unexpected(crate::InEvent::Elevator(e.clone())));
            return;
        }
        match e {
            Event::Reply { request_id, call_type: Some(ct), data, .. } => {
                if let Some((c, a, _)) = self.book.asked {
                    if *request_id == c && ct == "config" {
                        self.book.config = Some(data.clone());
                    } else if *request_id == a && ct == "actions" {
                        self.book.actions = Some(data.clone());
                    }
                    if let (Some(c), Some(a)) = (&self.book.config, &self.book.actions) {
                        match Directory::read(c, a) {
                            Ok(d) => self.book.directory = Some(d),
                            Err(m) => self.fail(ElevatorFailure::NotInBank(m)),
                        }
                        self.book.asked = None;
                    }
                    return;
                }
                let Some(r) = self.ride.as_mut().filter(|r| r.call_id == Some(*request_id) && ct == "action") else {
                    return;
                };
                match data["session_id"].as_u64() {
                    Some(s) => {
                        r.session = Some(s);
                        self.phase(RidePhase::Waiting, Reason::CallAccepted, now);
                    }
                    None => {
                        r.call_id = None;
                        r.retry_at = now + self.config.elevator.retry_backoff_s;
                    }
                }
            }
            Event::Refused { request_id, status, message } => {
                let Some(r) = self.ride.as_mut().filter(|r| r.call_id == Some(*request_id)) else { return };
                r.call_id = None;
                if matches!(status, 400 | 401 | 403 | 404) {
                    self.fail(ElevatorFailure::Refused { status: *status, message: message.clone() });
                } else {
                    r.retry_at = now + self.config.elevator.retry_backoff_s;
                }
            }
            Event::Timeout { request_id } => {
                if let Some(r) = self.ride.as_mut().filter(|r| r.call_id == Some(*request_id)) {
                    r.call_id = None;
                    r.retry_at = now;
                }
                if self.book.asked.is_some_and(|(c, a, _)| c == *request_id || a == *request_id) {
                    self.book.asked = None;
                }
            }
            Event::CallState { session_id, state, lift_deck, cancel_reason, .. } => {
                if self.ride.as_ref().and_then(|r| r.session) != Some(*session_id) {
                    return;
                }
                self.on_call_state(state, *lift_deck, cancel_reason.as_deref(), now);
            }
            Event::Lift { lift_id, event: LiftEvent::Doors { landing, state }, .. } => {
                let from = self.ride.as_ref().and_then(|r| self.area(r.request.from));
                if let Some(r) = self.ride.as_mut()
                    && r.car.as_ref().is_some_and(|c| c.lift_id == *lift_id)
                    && Some(*landing) == from
                    && matches!(state.as_str(), "CLOSING" | "NUDGING")
                {
                    r.closing = true;
                }
            }
            Event::Lift { lift_id, event: LiftEvent::Status { lift_mode, .. }, .. } => {
                if let Some(r) = self.ride.as_mut() {
                    if *lift_mode < 0 {
                        r.down.insert(*lift_id);
                    } else {
                        r.down.remove(lift_id);
                    }
                }
            }
            Event::Failed { reason } => self.fail(ElevatorFailure::Link(reason.clone())),
            _ => {}
        }
    }

    fn on_call_state(&mut self, state: &str, deck: Option<u64>, cancel: Option<&str>, now: f64) {
        match state {
            "fixed" => {
                let Some(deck) = deck else { return };
                match self.car_of(deck) {
                    Ok(car) => {
                        if let Some(r) = self.ride.as_mut() {
                            r.car = Some(car);
                        }
                    }
                    Err(m) => self.fail(ElevatorFailure::NotInBank(m)),
                }
            }
            "being_served" => {
                if let Some(r) = self.ride.as_mut() {
                    r.open = true;
                    r.closing = false;
                }
            }
            "served"
                if self.ride.as_ref().is_some_and(|r| matches!(r.phase, RidePhase::Aboard | RidePhase::Riding)) =>
            {
                let r = self.ride.as_ref().map(|r| (r.request.from, r.request.to));
                if let Some((from, to)) = r
                    && let Err(e) = self.carry_anchor(from, to)
                {
                    self.fail(ElevatorFailure::NotInBank(e.to_string()));
                    return;
                }
                // The doors are held from the next step on (the hold request needs the group).
                if let Some(r) = self.ride.as_mut() {
                    r.hold_until = f64::NEG_INFINITY;
                    r.blocked_since = None;
                }
                self.phase(RidePhase::Exiting, Reason::TargetReached, now);
            }
            "cancelled" => {
                let why = cancel.unwrap_or("unknown").to_owned();
                let phase = self.ride.as_ref().map(|r| r.phase);
                match phase {
                    Some(RidePhase::Aboard | RidePhase::Riding | RidePhase::Exiting) => {
                        self.fail(ElevatorFailure::CancelledAboard(why));
                    }
                    Some(_) => {
                        let backoff = self.config.elevator.retry_backoff_s;
                        let Some(r) = self.ride.as_mut() else { return };
                        let boarding = r.phase == RidePhase::Boarding;
                        r.session = None;
                        r.call_id = None;
                        r.open = false;
                        r.retry_at = now + backoff;
                        let back = if boarding { RidePhase::Backing } else { RidePhase::Calling };
                        self.phase(back, Reason::CallCancelled, now);
                    }
                    None => {}
                }
            }
            _ => {}
        }
    }

    /// The car of deck area `deck`: its names from the bank's directory, its nodes from
    /// the map (the stop of the car the API names, its hall in front of the door).
    fn car_of(&self, deck: u64) -> Result<Car, String> {
        let r = self.ride.as_ref().ok_or("no ride")?;
        let lift = self
            .book
            .directory
            .as_ref()
            .and_then(|d| d.lift_of_deck(deck))
            .ok_or_else(|| format!("the bank's config has no car with deck {deck}"))?;
        let (centre, hall) = self.car_nodes(&lift.name, r.request.from)?;
        let (_, exit_hall) = self.car_nodes(&lift.name, r.request.to)?;
        Ok(Car { lift_id: lift.lift_id, deck, hall, centre, exit_hall })
    }

    /// Moves the pose held by the anchor (odometry's, in the car) onto floor `to` through
    /// the building frame, and puts the localizer there (an elevator does not turn the
    /// robot).
    fn carry_anchor(&mut self, from: FloorId, to: FloorId) -> crate::Result<()> {
        let (a, b) = (self.loc_index(from)?, self.loc_index(to)?);
        let Some(anchor) = self.anchor.as_mut() else { return Ok(()) };
        let carried = self.localizer.carry(a, b, &(planar(anchor.base, 0.0) * self.t_base_lidar))?;
        anchor.floor = to;
        anchor.base = flatten(&(carried * self.t_base_lidar.inverse()));
        anchor.velocity = (0.0, 0.0);
        let stamp = anchor.stamp;
        self.put_localizer(b, carried, stamp)?;
        Ok(())
    }

    /// Ensures the bank's directory is asked for and the ride's topics subscribed.
    fn prepare(&mut self, requests: &mut Vec<Request>, now: f64) -> bool {
        if self.book.directory.is_none() {
            if self.book.asked.is_none_or(|(_, _, t)| now - t > RESEND_S) {
                self.book.config = None;
                self.book.actions = None;
                let c = self.api(requests, FIRST_GROUP, Api::Config);
                let a = self.api(requests, FIRST_GROUP, Api::Actions);
                self.book.asked = Some((c, a, now));
            }
            return false;
        }
        let Some(group) = self.group_id() else {
            let bank = self.ride.as_ref().map(|r| r.request.bank.clone()).unwrap_or_default();
            self.fail(ElevatorFailure::NotInBank(format!("the bank's config has no group named {bank}")));
            return false;
        };
        let subtopics: Vec<String> = TOPICS.iter().map(|t| t.to_string()).collect();
        match self.book.subscribed.take() {
            Some((g, t)) if g == group && now - t <= RESUBSCRIBE_S => self.book.subscribed = Some((g, t)),
            old => {
                // Another bank's topics name its lifts by the same ids (`lift_1`): that
                // subscription is cut short before this one is made.
                if let Some((g, _)) = old.filter(|(g, _)| *g != group) {
                    self.api(requests, &g, Api::Monitor { subtopics: subtopics.clone(), duration_s: CUT_SHORT_S });
                }
                self.api(requests, &group, Api::Monitor { subtopics, duration_s: SUBSCRIPTION_S });
                self.book.subscribed = Some((group, now));
            }
        }
        true
    }

    /// One step of the ride: the command, and the requests it makes.
    pub(super) fn ride_step(
        &mut self,
        pose: Pose2,
        lasers: (&[[f64; 2]], &[[f64; 2]]),
        now: f64,
        dt: f64,
        requests: &mut Vec<Request>,
    ) -> Velocity {
        let Some(phase) = self.ride.as_ref().map(|r| r.phase) else { return Velocity::default() };
        if !self.prepare(requests, now) {
            return Velocity::default();
        }
        let o = self.config.elevator.clone();
        let (front, rear) = lasers;
        let Some(r) = self.ride.as_ref() else { return Velocity::default() };
        let (from, to) = (r.request.from, r.request.to);
        // Bound once: the phases below read these and write the ride back through
        // `self.ride.as_mut()`, so no arm can find the ride (or its car) gone.
        let (call_id, retry_at, calls, since, target) = (r.call_id, r.retry_at, r.calls, r.since, r.target);
        let (open, closing, car) = (r.open, r.closing, r.car.clone());
        let bank = r.request.bank.clone();
        let (Some(from_area), Some(to_area)) = (self.area(from), self.area(to)) else {
            let names = format!("floors {} and {}", self.floor_name(from), self.floor_name(to));
            self.fail(ElevatorFailure::NotInBank(format!("the bank's config does not name {names}")));
            return Velocity::default();
        };
        let waiting = matches!(phase, RidePhase::Calling | RidePhase::Waiting);
        if waiting && self.bank_down() && self.go_round(pose, now, requests) {
            return Velocity::default();
        }
        let Some(r) = self.ride.as_ref() else { return Velocity::default() };
        if waiting && now - r.started > o.wait_timeout_s {
            self.fail(ElevatorFailure::NoCar { waited_s: now - r.started });
            return Velocity::default();
        }
        if phase == RidePhase::Riding && now - r.since > o.ride_timeout_s {
            self.fail(ElevatorFailure::RideTimeout { riding_s: now - r.since });
            return Velocity::default();
        }
        if matches!(phase, RidePhase::Exiting | RidePhase::Backing) && now - r.since > o.exit_timeout_s {
            // The doors this move holds go first: a robot that cannot get out must not
            // keep the car from everyone else.
            let waited_s = now - r.since;
            if let Some(car) = car.as_ref() {
                self.release_at(requests, car, if phase == RidePhase::Exiting { to_area } else { from_area });
            }
            self.fail(ElevatorFailure::ExitBlocked { waited_s });
            return Velocity::default();
        }
        match phase {
            RidePhase::Calling => {
                if call_id.is_some() || now < retry_at {
                    return Velocity::default();
                }
                if calls >= o.max_calls {
                    self.fail(ElevatorFailure::TooManyCalls(calls));
                    return Velocity::default();
                }
                let Some((group, g)) =
                    self.group_id().zip(self.book.directory.as_ref().and_then(|d| d.group(&bank).cloned()))
                else {
                    return Velocity::default();
                };
                let action = self.book.directory.as_ref().map_or(0, |d| d.action);
                let call = Api::Call { area: from_area, destination: to_area, action, terminal: g.terminal };
                let id = self.api(requests, &group, call);
                if let Some(r) = self.ride.as_mut() {
                    r.call_id = Some(id);
                    r.calls += 1;
                }
                Velocity::default()
            }
            RidePhase::Waiting => {
                let Some(car) = car else { return Velocity::default() };
                if open {
                    // Held from the moment the car opens, while the robot gets to its door.
                    if closing {
                        self.let_go(now, Reason::DoorClosing, requests);
                        return Velocity::default();
                    }
                    self.renew_hold(requests, now, from_area);
                }
                // To the allocated car's hall, then face its centre; boarding by the
                // camera, first to where the front camera sees the whole shut door.
                // (A way that was blocked and is free again starts the wait afresh.)
                let stand = if self.wants_look() { look_point(&car, o.look_back_m) } else { car.hall };
                match self.straight(pose, stand, false, front, 0.08) {
                    Move::Go(v) => {
                        self.unblocked();
                        self.set_at_door(false);
                        return v;
                    }
                    Move::Blocked if open => return self.wait_blocked(now, requests, "the hall"),
                    Move::Blocked => return Velocity::default(),
                    Move::Arrived => self.unblocked(),
                }
                let face = (car.centre[1] - pose[1]).atan2(car.centre[0] - pose[0]);
                if let Some(turn) = turn_to(pose, face, o.align_rps, 0.05) {
                    self.set_at_door(false);
                    return turn;
                }
                self.set_at_door(true);
                if self.looking() {
                    // The next frame brings the front image (and a sweep) to look with.
                    self.cameras_wanted.push(crate::frame::CameraId::Front);
                    if let Some(r) = self.ride.as_mut() {
                        r.look_tries += 1;
                    }
                    return Velocity::default();
                }
                if open {
                    self.phase(RidePhase::Boarding, Reason::CarOpen, now);
                }
                Velocity::default()
            }
            RidePhase::Boarding => {
                let Some(car) = car else { return self.car_lost(now) };
                self.renew_hold(requests, now, from_area);
                // A door that starts closing: back out while less than half way in; past
                // that, go on in (the door sensor sees the base in the doorway, and the
                // boarded test decides once it stands inside).
                if closing && along_axis(&car, pose) < 0.5 {
                    self.let_go(now, Reason::DoorClosing, requests);
                    return Velocity::default();
                }
                // People get out first; the boarding goal is read after that.
                if now - since < o.let_out_s {
                    return Velocity::default();
                }
                let target = match target {
                    Some(t) => Some(t),
                    None => self.boarding_goal(pose, &car, front, rear),
                };
                let Some(target) = target else {
                    return self.wait_blocked(now, requests, "no room in the car");
                };
                if let Some(r) = self.ride.as_mut() {
                    r.target = Some(target);
                }
                match self.door_move(pose, target, false, lasers, dt, 0.05) {
                    Move::Go(v) => {
                        self.unblocked();
                        v
                    }
                    Move::Blocked => self.wait_blocked(now, requests, "something on the way in"),
                    Move::Arrived => {
                        self.release(requests, &car);
                        self.phase(RidePhase::Aboard, Reason::Inside, now);
                        Velocity::default()
                    }
                }
            }
            RidePhase::Aboard => {
                if now - since > o.aboard_timeout_s {
                    self.let_go(now, Reason::DoorHeldOpen, requests);
                    return Velocity::default();
                }
                let mut points = front.to_vec();
                points.extend_from_slice(rear);
                if storey_perceive::drivable_region(&points, &self.config.drivable).is_ok_and(|d| d.boarded()) {
                    self.phase(RidePhase::Riding, Reason::DoorsClosed, now);
                }
                Velocity::default()
            }
            RidePhase::Riding | RidePhase::Settling => {
                if phase == RidePhase::Settling {
                    self.settle();
                }
                Velocity::default()
            }
            RidePhase::Exiting => {
                let Some(car) = car else { return self.car_lost(now) };
                self.renew_hold(requests, now, to_area);
                // The way it faces decides (the same move out of a car it drove into or
                // through): the direction is fixed when the move starts.
                let behind = match self.ride.as_ref().and_then(|r| r.local) {
                    Some((to, reverse)) if to == car.exit_hall => reverse,
                    _ => {
                        wrap((car.exit_hall[1] - pose[1]).atan2(car.exit_hall[0] - pose[0]) - pose[2]).abs()
                            > std::f64::consts::FRAC_PI_2
                    }
                };
                match self.door_move(pose, car.exit_hall, behind, lasers, dt, 0.08) {
                    Move::Go(v) => v,
                    Move::Blocked => Velocity::default(),
                    Move::Arrived => {
                        self.release_at(requests, &car, to_area);
                        self.resume_registration(pose, now);
                        self.phase(RidePhase::Settling, Reason::Exited, now);
                        Velocity::default()
                    }
                }
            }
            RidePhase::Backing => {
                let Some(car) = car else {
                    self.phase(RidePhase::Calling, Reason::BackedOut, now);
                    return Velocity::default();
                };
                // The doors held while the base is in the doorway (a car that has left
                // refuses the hold, and there is no door to close on it).
                self.renew_hold(requests, now, from_area);
                match self.door_move(pose, car.hall, true, lasers, dt, 0.08) {
                    Move::Go(v) => v,
                    Move::Blocked => Velocity::default(),
                    Move::Arrived => {
                        self.release(requests, &car);
                        if let Some(r) = self.ride.as_mut() {
                            r.car = None;
                        }
                        self.phase(RidePhase::Calling, Reason::BackedOut, now);
                        Velocity::default()
                    }
                }
            }
        }
    }

    /// Whether every car of the ride's bank has said it is out of service (and the
    /// planner has not been asked about it yet).
    fn bank_down(&self) -> bool {
        let Some(r) = self.ride.as_ref().filter(|r| !r.no_way_round) else { return false };
        let lifts = self.book.directory.as_ref().and_then(|d| d.group(&r.request.bank)).map(|g| &g.lifts);
        lifts.is_some_and(|l| !l.is_empty() && l.iter().all(|l| r.down.contains(&l.lift_id)))
    }

    /// The ride's bank is down: with a route round it (the bank closed to the planner),
    /// the call is deleted and the robot drives on; without one it waits (`false`).
    fn go_round(&mut self, pose: Pose2, now: f64, requests: &mut Vec<Request>) -> bool {
        let Some((bank, floor)) = self.ride.as_ref().map(|r| (r.request.bank.clone(), r.request.from)) else {
            return false;
        };
        let Some(goal_node) = self.active.as_ref().map(|a| a.goal_node) else { return false };
        if self.planner.set_bank_closed(&bank, true).is_err() {
            return false;
        }
        let snap = self.config.task.max_snap_m;
        if let Err(e) = self.planner.route_from_pose(floor, [pose[0], pose[1]], snap, goal_node) {
            tracing::info!(%bank, %e, "the bank is out of service and there is no way round it: waiting");
            let _ = self.planner.set_bank_closed(&bank, false);
            if let Some(r) = self.ride.as_mut() {
                r.no_way_round = true;
            }
            return false;
        }
        tracing::info!(%bank, now, "the bank is out of service: driving on through another");
        self.drop_call(requests, true);
        let Some(r) = self.ride.take() else { return false };
        self.closed_banks.push(bank);
        self.resume_route(r.goal, Reason::BankOutOfService);
        true
    }

    /// A phase that needs the allocated car found none: forget the call and call again.
    fn car_lost(&mut self, now: f64) -> Velocity {
        if let Some(r) = self.ride.as_mut() {
            r.call_id = None;
            r.target = None;
        }
        self.phase(RidePhase::Calling, Reason::CarLost, now);
        Velocity::default()
    }

    /// The way in is free (again): a later block waits `elevator.blocked_s` afresh.
    fn unblocked(&mut self) {
        if let Some(r) = self.ride.as_mut() {
            r.blocked_since = None;
        }
    }

    /// Stands while the way in is blocked; lets the car go after `elevator.blocked_s`.
    fn wait_blocked(&mut self, now: f64, requests: &mut Vec<Request>, why: &'static str) -> Velocity {
        let limit = self.config.elevator.blocked_s;
        let Some(r) = self.ride.as_mut() else { return Velocity::default() };
        if r.blocked_since.is_none() {
            tracing::debug!(why, now, "the way into the car is blocked");
        }
        let since = *r.blocked_since.get_or_insert(now);
        if now - since > limit {
            self.let_go(now, Reason::WayBlocked, requests);
        }
        Velocity::default()
    }

    /// The boarding goal: the drivable region's cell nearest the car's centre, when it is
    /// inside the car (far enough past the hall towards the centre); `None` when the car
    /// has no room for the robot.
    fn boarding_goal(&self, pose: Pose2, car: &Car, front: &[[f64; 2]], rear: &[[f64; 2]]) -> Option<[f64; 2]> {
        let mut points = front.to_vec();
        points.extend_from_slice(rear);
        let region = storey_perceive::drivable_region(&points, &self.config.drivable).ok()?;
        let (s, c) = pose[2].sin_cos();
        let to_base = |p: [f64; 2]| {
            let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
            [c * dx + s * dy, -s * dx + c * dy]
        };
        let aim = self.ride.as_ref().and_then(|r| r.aim).unwrap_or(car.centre);
        let g = region.nearest(to_base(aim))?;
        let goal = [pose[0] + c * g[0] - s * g[1], pose[1] + s * g[0] + c * g[1]];
        (along_axis(car, [goal[0], goal[1], 0.0]) >= self.config.elevator.inside_share).then_some(goal)
    }

    fn set_at_door(&mut self, at: bool) {
        if let Some(r) = self.ride.as_mut() {
            r.at_door = at;
        }
    }

    /// Whether the robot is to look at the allocated car's door before it boards:
    /// boarding by the camera (`elevator.aim`) with a segmenter, not done yet, and the
    /// door still shut (the mirror the robot sees itself in). A car that stands open by
    /// the time the robot faces it is boarded by the map.
    fn wants_look(&self) -> bool {
        self.config.elevator.aim == BoardingAim::Camera
            && self.segmenter.is_some()
            && self.ride.as_ref().is_some_and(|r| r.phase == RidePhase::Waiting && !r.looked && !r.open)
    }

    /// Whether the robot is looking at the allocated car's door now: it wants to, and
    /// stands facing it.
    pub(super) fn looking(&self) -> bool {
        self.wants_look() && self.ride.as_ref().is_some_and(|r| r.at_door)
    }

    /// The look at the door (seed paper IV.C.1-2, Fig. 6): the front image's labels fused
    /// with this frame's LiDAR sweep give `P_elev`, `P_reflected_robot` and the whole door.
    /// When the mirror rule accepts them (the mirror near an elevator node of the map),
    /// the boarding goal aims at [`camera_aim`]. Without the image or the sweep, it waits
    /// for the next frame, up to `elevator.look_tries` images; then, or with nothing
    /// accepted, the boarding goal aims at the map's centre.
    pub(super) fn look(&mut self, frame: &crate::frame::SensorFrame, pose: Pose2) {
        if !self.looking() {
            return;
        }
        let tries = self.config.elevator.look_tries;
        let image = frame.cameras.iter().find(|(c, _)| *c == crate::frame::CameraId::Front).map(|(_, i)| i);
        let (Some(image), Some(sweep), Some(r)) = (image, frame.lidar.as_ref(), self.ride.as_ref()) else {
            if let Some(r) = self.ride.as_mut().filter(|r| r.look_tries >= tries) {
                tracing::warn!(tries, "no front image with a sweep at the hall: boarding by the map");
                r.looked = true;
            }
            return;
        };
        let (floor, target) = (r.request.from, r.car.as_ref().map(|c| c.centre));
        let found = self.detect(image, sweep, pose, floor, target);
        let Some(r) = self.ride.as_mut() else { return };
        r.looked = true;
        match found {
            Ok(Look { p_elev, p_reflected_robot, door, accepted }) => {
                if accepted && let Some(centre) = target {
                    r.aim = Some(camera_aim(door, p_reflected_robot, [pose[0], pose[1]], centre));
                }
                tracing::debug!(?p_elev, ?p_reflected_robot, ?door, accepted, "looked at the car's door");
                self.events.push(crate::output::RobotEvent::ElevatorSeen { p_elev, p_reflected_robot, door, accepted });
            }
            Err(e) => tracing::warn!(%e, "elevator detection at the hall: boarding by the map"),
        }
    }

    /// [`storey_perceive::elevator::detect_elevator`] on one front image and sweep, the
    /// robot at `pose` on `floor`, and the door as one surface with what it mirrors.
    fn detect(
        &mut self,
        image: &crate::frame::CameraImage,
        sweep: &crate::frame::LidarSweep,
        pose: Pose2,
        floor: FloorId,
        target: Option<[f64; 2]>,
    ) -> Result<Look, String> {
        use storey_perceive::elevator::{
            FovCamera, LABEL_ELEVATOR_DOOR, LABEL_ROBOT, MapContext, detect_elevator, locate,
        };
        let segmenter = self.segmenter.as_mut().ok_or("no segmenter")?;
        let gray = storey_perceive::apriltag::GrayImage::new(image.width, image.height, &image.pixels)
            .map_err(|e| e.to_string())?;
        let labels = segmenter.segment(&gray).map_err(|e| e.to_string())?;
        let m = &self.config.front_camera;
        let cam = FovCamera::pinhole(image.width, image.height, m.fx, m.fy, [m.x_m, m.y_m, m.z_m], m.yaw_rad);
        let points: Vec<[f64; 3]> = sweep
            .points
            .iter()
            .map(|p| {
                let q = self.t_base_lidar * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                [q.x, q.y, q.z]
            })
            .collect();
        let map = MapContext {
            base_in_map: pose,
            elevator_nodes: self.graph.elevator_positions(floor),
            mirror_radius_m: self.config.elevator.mirror_radius_m,
            target,
        };
        let fusion = &self.config.elevator.fusion;
        let det = detect_elevator(&points, &labels, &cam, fusion, &map).map_err(|e| e.to_string())?;
        // The door with the robot it mirrors is one surface: its returns as one region,
        // where the door's own pixels alone fall apart on either side of the reflection.
        let whole: Vec<u8> = labels.iter().map(|&l| if l == LABEL_ROBOT { LABEL_ELEVATOR_DOOR } else { l }).collect();
        let (s, c) = pose[2].sin_cos();
        let near = target.map(|t| {
            let (dx, dy) = (t[0] - pose[0], t[1] - pose[1]);
            [c * dx + s * dy, -s * dx + c * dy]
        });
        let door = locate(&points, &whole, &cam, LABEL_ELEVATOR_DOOR, fusion, near).map_err(|e| e.to_string())?;
        let in_map = |p: [f64; 3]| [pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1]];
        Ok(Look {
            p_elev: det.p_elev.map(|l| in_map(l.centre)),
            p_reflected_robot: det.p_reflected_robot.map(|l| in_map(l.centre)),
            door: door.map(|l| in_map(l.centre)),
            accepted: det.accepted,
        })
    }

    /// A move into or out of the car to `to`, in reverse when `reverse`. With a local
    /// controller that drives backwards too (the timed elastic band, the default) it is
    /// that controller's, along the straight line from where the move starts (seed paper
    /// Fig. 15: boarding past people in the car, the exit in reverse), within
    /// `max(tolerance_m, 0.1 m)` of the goal; with another, [`straight`] at the door
    /// speed. Blocked: something in the way that the band cannot pass.
    fn door_move(
        &mut self,
        pose: Pose2,
        to: [f64; 2],
        reverse: bool,
        lasers: (&[[f64; 2]], &[[f64; 2]]),
        dt: f64,
        tolerance_m: f64,
    ) -> Move {
        let (front, rear) = lasers;
        let Some(local) = self.ride.as_ref().map(|r| r.local) else { return Move::Blocked };
        if local != Some((to, reverse)) {
            if !self.controller.set_reverse(reverse) {
                return self.straight(pose, to, reverse, if reverse { rear } else { front }, tolerance_m);
            }
            self.controller.set_path(&storey_plan::teb::densify(&[[pose[0], pose[1]], to], 0.1));
            if let Some(r) = self.ride.as_mut() {
                r.local = Some((to, reverse));
            }
        }
        let ctx = LocalContext { pose, front, rear, dt, goal_tolerance_m: tolerance_m.max(DOOR_MOVE_TOLERANCE_M) };
        match self.controller.compute(&ctx) {
            Ok(v) => Move::Go(v),
            Err(Stop::Obstacle) => Move::Blocked,
            Err(Stop::GoalReached | Stop::NoPath) => {
                self.controller.set_reverse(false);
                if let Some(r) = self.ride.as_mut() {
                    r.local = None;
                }
                Move::Arrived
            }
        }
    }

    /// [`straight`] at the elevator's door speed and turn rate.
    fn straight(&self, pose: Pose2, to: [f64; 2], reverse: bool, ahead: &[[f64; 2]], tolerance_m: f64) -> Move {
        let o = &self.config.elevator;
        let drive = Drive { speed_mps: o.door_mps, turn_rps: o.align_rps, clearance_m: o.clearance_m };
        straight(&self.config.base, &drive, pose, to, reverse, ahead, tolerance_m)
    }

    /// Out of the car: registration resumes from the odometry pose on the new floor.
    pub(super) fn resume_registration(&mut self, pose: Pose2, now: f64) {
        self.registered = None;
        let Some(anchor) = self.anchor.as_mut() else { return };
        anchor.base = pose;
        anchor.stamp = now;
        let floor = anchor.floor;
        if let Ok(k) = self.loc_index(floor)
            && let Err(e) = self.put_localizer(k, planar(pose, 0.0) * self.t_base_lidar, now)
        {
            tracing::warn!(%e, "resuming registration after the ride");
        }
    }

    /// Settling at the new floor's hall: on once `elevator.settle_scans` sweeps in a row
    /// registered (accepted); without that, re-initialise around the hall once, then fail
    /// ([`Settle`]).
    fn settle(&mut self) {
        let n = self.config.elevator.settle_scans;
        let Some(r) = self.ride.as_mut() else { return };
        let verdict = r.settle.verdict(n);
        let (goal, floor, hall) = (r.goal.clone(), r.request.to, r.car.as_ref().map(|c| c.exit_hall));
        match verdict {
            Settled::Wait => {}
            Settled::Yes => {
                self.ride = None;
                self.resume_route(goal, Reason::Carried);
            }
            Settled::Reinitialise if hall.is_some_and(|h| self.set_initial_guess(floor, h, None).is_ok()) => {
                self.before_lost = Some(self.state.clone());
                self.transition(TaskState::Lost, Reason::NotConfident);
            }
            Settled::Reinitialise | Settled::Failed => self.fail(ElevatorFailure::NotLocalized),
        }
    }
}

/// What a look at the car's door found (map frame).
struct Look {
    /// The door's pixels fused with the LiDAR (eq. 9-10).
    p_elev: Option<[f64; 2]>,
    /// The robot's pixels (its reflection) fused with the LiDAR.
    p_reflected_robot: Option<[f64; 2]>,
    /// The door's and the reflection's pixels together: the whole door.
    door: Option<[f64; 2]>,
    /// The mirror rule held.
    accepted: bool,
}

/// What the boarding goal aims at after a look at the car (map frame, the robot at
/// `robot`, the map's car centre `centre`). The door's fused position `door` says where
/// along the landing the doorway is; the robot's own reflection `p_reflected` lies on the
/// mirror's normal through the robot, so it says which way is in (square to the door,
/// wherever along it the robot stands); the map says how deep the car is. The aim is
/// the doorway's point (or, without one, the robot's) moved in along that normal to the
/// depth of the map's centre. A survey error along the door then does not carry into the
/// goal, as it does when aiming at the map's centre.
fn camera_aim(door: Option<[f64; 2]>, p_reflected: Option<[f64; 2]>, robot: [f64; 2], centre: [f64; 2]) -> [f64; 2] {
    let unit = |p: [f64; 2]| {
        let n = [p[0] - robot[0], p[1] - robot[1]];
        let len = n[0].hypot(n[1]);
        (len > 1e-6).then(|| [n[0] / len, n[1] / len])
    };
    let Some(n) = p_reflected.and_then(unit).or_else(|| door.and_then(unit)) else { return centre };
    let from = door.unwrap_or(robot);
    let depth = (centre[0] - from[0]) * n[0] + (centre[1] - from[1]) * n[1];
    [from[0] + n[0] * depth, from[1] + n[1] * depth]
}

/// Where the robot looks at `car`'s shut door from: `back_m` farther from it than the
/// hall node, on the line from the car's centre through the hall node.
fn look_point(car: &Car, back_m: f64) -> [f64; 2] {
    let d = [car.hall[0] - car.centre[0], car.hall[1] - car.centre[1]];
    let len = d[0].hypot(d[1]).max(1e-9);
    [car.hall[0] + d[0] / len * back_m, car.hall[1] + d[1] / len * back_m]
}

/// How far `p` lies from the car's hall node towards its centre, as a share of that
/// distance (0 at the hall, 1 at the centre).
fn along_axis(car: &Car, p: Pose2) -> f64 {
    let axis = [car.centre[0] - car.hall[0], car.centre[1] - car.hall[1]];
    let len2 = axis[0] * axis[0] + axis[1] * axis[1];
    ((p[0] - car.hall[0]) * axis[0] + (p[1] - car.hall[1]) * axis[1]) / len2.max(1e-9)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A door along x at y = 0 with the car behind it (centre 1.1 m in), the robot 1.2 m
    /// before it, 0.1 m left of the door's centre and turned 10°; the map's centre 0.4 m
    /// off along the door. The aim keeps the door's place along the landing and the map's
    /// depth.
    #[test]
    fn the_camera_aim_takes_the_doors_place_and_the_maps_depth() {
        let robot = [0.1, 1.2];
        let door = Some([0.0, 0.0]);
        // The reflection: straight through the mirror from the robot.
        let reflected = Some([0.1, 0.0]);
        let map_centre = [0.4, -1.1];
        let aim = camera_aim(door, reflected, robot, map_centre);
        assert!((aim[0] - 0.0).abs() < 1e-12 && (aim[1] + 1.1).abs() < 1e-12, "{aim:?}");
        // No reflection: square to the door is from the robot to the door's centre.
        let aim = camera_aim(door, None, robot, map_centre);
        assert!(aim[1] < -1.0 && aim[0] < 0.0, "{aim:?}");
        // Nothing seen: the map's centre.
        assert_eq!(camera_aim(None, None, robot, map_centre), map_centre);
        // The reflection alone: straight in from where the robot stands.
        let aim = camera_aim(None, reflected, robot, map_centre);
        assert!((aim[0] - 0.1).abs() < 1e-12 && (aim[1] + 1.1).abs() < 1e-12, "{aim:?}");
    }
}
